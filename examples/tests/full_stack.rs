//! The composed stack in closed loop, shortened: each goal of the full-stack simulation asserted
//! on the simulator's true path and true pose (never on the stack's own estimate).

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use evkit_apps::course::Course;
use evkit_apps::faults::Fault;
use evkit_apps::record::RunRecord;
use evkit_apps::sim::{self, SimOptions, VisionMode};

fn run(vision: VisionMode, duration: f64, faults: &[(&str, &str)]) -> RunRecord {
    let mut options = SimOptions::new(Course::builtin(), 7, vision).expect("set-up");
    options.duration = Some(duration);
    options.faults = faults
        .iter()
        .map(|(f, v)| Fault::parse(f, v).expect("fault"))
        .collect();
    sim::run(&options, &mut |_, _| {}).expect("run")
}

/// The localisation goal: fused RMSE and final error within 1 % of the distance driven.
fn assert_localised_within_one_percent(s: &evkit_apps::record::Summary) {
    assert!(
        s.localisation_rmse_pct <= 1.0,
        "RMSE {} %",
        s.localisation_rmse_pct
    );
    assert!(
        s.localisation_final_pct <= 1.0,
        "final {} %",
        s.localisation_final_pct
    );
}

/// Horizontal error of the fused estimate at the row nearest `t`.
fn fused_error_at(r: &RunRecord, t: f64) -> f64 {
    r.rows
        .iter()
        .min_by(|a, b| (a.t - t).abs().total_cmp(&(b.t - t).abs()))
        .map_or(f64::NAN, |row| row.fused_error())
}

#[test]
fn nominal_run_localises_within_one_percent_and_tracks_the_course() {
    let r = run(VisionMode::Features, 70.0, &[]);
    let s = &r.summary;
    println!("{}", evkit_apps::record::summary_table(s));
    assert!(s.distance_m > 50.0, "drove {} m", s.distance_m);
    assert_localised_within_one_percent(s);
    assert!(
        s.tracking_rmse_m <= 0.15,
        "tracking RMSE {} m",
        s.tracking_rmse_m
    );
    assert!(
        s.commands_in_bounds,
        "max steering rate {}",
        s.max_command_steering_rate
    );
    // Every sent command is inside the box and within the rate limit of the one before.
    for w in r.rows.windows(2) {
        let (v, d, _) = w[1].command;
        if v.is_finite() {
            assert!((0.0..=1.0).contains(&v) && d.abs() <= 0.6 + 1e-9);
        }
    }
}

#[test]
fn a_ten_second_vio_outage_keeps_tracking_within_0_3_m() {
    let r = run(VisionMode::Features, 60.0, &[("vio-outage", "20:10")]);
    let s = &r.summary;
    println!("{}", evkit_apps::record::summary_table(s));
    assert!(
        s.tracking_rmse_m <= 0.3,
        "tracking RMSE {} m",
        s.tracking_rmse_m
    );
    assert!(
        s.localisation_rmse_pct <= 2.0,
        "RMSE {} %",
        s.localisation_rmse_pct
    );
    assert!(s.faults.iter().all(|f| f.handled), "{:?}", s.faults);
}

#[test]
fn wheel_slip_leaves_the_fused_error_below_wheel_odometry_alone() {
    let r = run(
        VisionMode::Features,
        45.0,
        &[("wheel-slip", "15:6:1.3:left")],
    );
    let s = &r.summary;
    println!("{}", evkit_apps::record::summary_table(s));
    let end = r
        .rows
        .iter()
        .find(|row| row.t >= 23.0)
        .expect("the run reaches 23 s");
    assert!(
        end.fused_error() < end.wheel_error(),
        "fused {} m, wheels {} m",
        end.fused_error(),
        end.wheel_error()
    );
    assert!(
        s.counters.wheel_gated > 0,
        "the slipping wheel's twists are gated"
    );
    assert!(s.faults.iter().all(|f| f.handled), "{:?}", s.faults);
}

#[test]
fn an_imu_bias_step_does_not_make_the_estimate_diverge() {
    let r = run(
        VisionMode::Features,
        50.0,
        &[("imu-bias-step", "15:0.01:0.05")],
    );
    let s = &r.summary;
    println!("{}", evkit_apps::record::summary_table(s));
    let worst = r
        .rows
        .iter()
        .filter(|row| row.t >= 15.0)
        .map(|row| row.fused_error())
        .fold(0.0, f64::max);
    assert!(worst < 0.5, "largest fused error after the step {worst} m");
    assert!(fused_error_at(&r, 50.0) < 0.02 * s.distance_m.max(10.0));
    assert!(s.faults.iter().all(|f| f.handled), "{:?}", s.faults);
}

#[test]
fn a_command_gap_trips_the_watchdog_brakes_in_time_and_the_run_goes_on() {
    let r = run(VisionMode::Features, 40.0, &[("command-gap", "15:1.5")]);
    let s = &r.summary;
    println!("{}", evkit_apps::record::summary_table(s));
    let gap = &s.faults[0];
    assert!(gap.handled, "{}", gap.outcome);
    // The PCU reported the trip, and the car was standing still before it drove on.
    assert!(
        r.rows
            .iter()
            .any(|row| row.t > 15.2 && row.t < 17.0 && row.pcu_flags & 0x04 != 0),
        "watchdog flag in the PCU status"
    );
    let stopped = r
        .rows
        .iter()
        .filter(|row| row.t > 15.0 && row.t < 17.0)
        .map(|row| row.true_speed)
        .fold(f64::INFINITY, f64::min);
    assert!(stopped < 0.05, "slowest during the gap {stopped} m/s");
    assert!(
        r.rows
            .iter()
            .any(|row| row.t > 20.0 && row.true_speed > 0.5),
        "drives again"
    );
    assert!(s.commands_in_bounds);
}

#[test]
fn a_short_run_on_rendered_images_localises_within_one_percent() {
    let r = run(VisionMode::Images, 25.0, &[]);
    let s = &r.summary;
    println!("{}", evkit_apps::record::summary_table(s));
    assert!(s.distance_m > 15.0, "drove {} m", s.distance_m);
    assert_localised_within_one_percent(s);
    assert!(
        s.vio_only_rmse_pct.is_finite(),
        "the VIO initialised on rendered images"
    );
}
