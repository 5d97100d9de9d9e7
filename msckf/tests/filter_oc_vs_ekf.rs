//! The OC-EKF against the plain EKF on the same seeded simulated runs (issue 7): with the
//! observability constraint the averaged NEES of position and orientation stays inside the
//! 95 % χ² bounds, without it the yaw NEES is clearly worse, and — without looking at the
//! truth — the plain EKF's yaw standard deviation shrinks although yaw is unobservable.
//!
//! The scenario is the consistency test's (`filter_consistency.rs`: 10 Hz stereo, 200 Hz
//! EuRoC IMU, 1 px, at most 50 features per frame) with two changes that make the effect
//! measurable, see `docs/msckf.md` (OC-EKF): runs of 60 s instead of 20 s, and an uncertain
//! initial heading (σ 0.1 rad, a magnetometer-grade world yaw) and velocity (σ 0.075 m/s), both
//! drawn from the filter's own initial distribution. The plain EKF's spurious yaw information
//! only shows next to a large yaw variance: with the consistency test's nearly known heading
//! (σ 1e-3 rad) it is far below the run-to-run scatter.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{RunResult, config_for, run_filter};
use msckf::filter::MsckfConfig;
use msckf::sim::{Simulation, SimulationConfig};

const RUNS: usize = 20;
/// A seed block of its own (the consistency test uses 1000–1019). `MSCKF_OC_FIRST_SEED=N` runs
/// the block `N..N + 20` instead (to measure the scatter between blocks; the bounds are then
/// those of that block's draws and may fail).
const FIRST_SEED: u64 = 2000;
const DURATION: f64 = 60.0;
const CAMERA_RATE: f64 = 10.0;
/// Initial heading standard deviation, rad.
const YAW_STD: f64 = 0.1;
/// Initial velocity standard deviation, m/s.
const VELOCITY_STD: f64 = 0.075;
/// Time by which the start transient is over, s: in the first seconds the visual updates turn
/// the velocity prior into heading information (the true velocity is drawn around the world
/// frame's, so its direction tells the heading), and the yaw σ falls from 0.1 to ~0.055 rad with
/// either filter. After that yaw is unobservable.
const SETTLED: f64 = 5.0;

fn sim_config(seed: u64) -> SimulationConfig {
    SimulationConfig {
        seed,
        duration: DURATION,
        camera_rate: CAMERA_RATE,
        max_features_per_frame: 50,
        landmarks: 500,
        ..SimulationConfig::default()
    }
}

fn filter_config(sim: &Simulation, sc: &SimulationConfig, oc: bool) -> MsckfConfig {
    let mut cfg = config_for(sim, sc, oc);
    cfg.initial_std.yaw = YAW_STD;
    cfg.initial_std.velocity = VELOCITY_STD;
    cfg
}

/// Every seed with OC on and off, on two threads.
fn run_all() -> Vec<(RunResult, RunResult)> {
    let first = std::env::var("MSCKF_OC_FIRST_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(FIRST_SEED);
    let seeds: Vec<u64> = (0..RUNS as u64).map(|k| first + k).collect();
    common::on_two_threads(&seeds, |seed| {
        let sc = sim_config(seed);
        let sim = Simulation::run(&sc).expect("valid simulation");
        let on = run_filter(&sim, filter_config(&sim, &sc, true), seed);
        let off = run_filter(&sim, filter_config(&sim, &sc, false), seed);
        (on, off)
    })
}

/// ANEES at each frame (mean over the runs), then its mean over the frames.
fn anees<'a>(
    runs: impl Iterator<Item = &'a RunResult> + Clone,
    f: fn(&RunResult) -> &[f64],
) -> f64 {
    let k = runs.clone().next().map_or(0, |r| f(r).len());
    let n = runs.clone().count() as f64;
    (0..k)
        .map(|i| runs.clone().map(|r| f(r)[i]).sum::<f64>() / n)
        .sum::<f64>()
        / k as f64
}

struct Summary {
    position: f64,
    orientation: f64,
    yaw: f64,
    /// Per run: yaw σ at the end over yaw σ at [`SETTLED`].
    sigma_growth: Vec<f64>,
    /// Per run: yaw σ at the end, rad.
    sigma_end: Vec<f64>,
}

fn summarize<'a>(runs: impl Iterator<Item = &'a RunResult> + Clone) -> Summary {
    let settled = (SETTLED * CAMERA_RATE) as usize;
    Summary {
        position: anees(runs.clone(), |r| &r.nees_position),
        orientation: anees(runs.clone(), |r| &r.nees_orientation),
        yaw: anees(runs.clone(), |r| &r.nees_yaw),
        sigma_growth: runs
            .clone()
            .map(|r| {
                let v = &r.yaw_variance;
                (v[v.len() - 1] / v[settled]).sqrt()
            })
            .collect(),
        sigma_end: runs
            .map(|r| r.yaw_variance.last().expect("frames").sqrt())
            .collect(),
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn range(v: &[f64]) -> (f64, f64) {
    v.iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        })
}

#[test]
fn plain_ekf_is_overconfident_in_yaw_where_the_oc_ekf_is_consistent() {
    let results = run_all();
    let on = summarize(results.iter().map(|r| &r.0));
    let off = summarize(results.iter().map(|r| &r.1));
    let ((lo3, hi3), (lo1, hi1)) = common::anees_bounds(RUNS);
    // Truth-free: the plain EKF's final yaw σ over the OC-EKF's, run by run.
    let sigma_ratio: Vec<f64> = off
        .sigma_end
        .iter()
        .zip(&on.sigma_end)
        .map(|(a, b)| a / b)
        .collect();
    for (name, s) in [("OC on ", &on), ("OC off", &off)] {
        let (g_lo, g_hi) = range(&s.sigma_growth);
        eprintln!(
            "{name}: ANEES position {:.3} orientation {:.3} yaw {:.3}; final yaw σ {:.4} rad \
             (mean), σ(end)/σ({SETTLED} s) {:.3} [{g_lo:.3}, {g_hi:.3}]",
            s.position,
            s.orientation,
            s.yaw,
            mean(&s.sigma_end),
            mean(&s.sigma_growth),
        );
    }
    let (r_lo, r_hi) = range(&sigma_ratio);
    eprintln!(
        "yaw ANEES off/on {:.3}; final yaw σ off/on {:.3} [{r_lo:.3}, {r_hi:.3}]",
        off.yaw / on.yaw,
        mean(&sigma_ratio)
    );
    eprintln!("bounds 3 dof [{lo3:.3}, {hi3:.3}], 1 dof [{lo1:.3}, {hi1:.3}]");

    // The OC-EKF is consistent.
    assert!(
        (lo3..=hi3).contains(&on.position),
        "OC on: position ANEES {} outside [{lo3}, {hi3}]",
        on.position
    );
    assert!(
        (lo3..=hi3).contains(&on.orientation),
        "OC on: orientation ANEES {} outside [{lo3}, {hi3}]",
        on.orientation
    );
    assert!(
        (lo1..=hi1).contains(&on.yaw),
        "OC on: yaw ANEES {} outside [{lo1}, {hi1}]",
        on.yaw
    );
    // The plain EKF is not, on the same runs. Over 15 blocks of 20 runs (1000–1019, 2000–2019,
    // …, 15000–15019; docs/msckf.md) the ratio was 1.54–2.98: 1.3 leaves a margin below the
    // smallest. (The yaw ANEES of a block is dominated by its 20 heading draws: OC-on's was
    // inside the 1-dof bounds in 12 of the 15 blocks, as befits a 95 % interval, OC-off's above
    // them in 11; both hold for this block.)
    assert!(
        off.yaw > hi1,
        "OC off: yaw ANEES {} inside the upper bound {hi1}",
        off.yaw
    );
    assert!(
        off.yaw > 1.3 * on.yaw,
        "yaw ANEES OC off {} not clearly above OC on {}",
        off.yaw,
        on.yaw
    );

    // Without the truth. Yaw is unobservable: once the start transient is over, the OC-EKF's
    // yaw σ must not shrink (it grows slowly with the gyro noise: σ(end)/σ(5 s) ≥ 1.000 in
    // each of the 300 runs of the 15 blocks, block means 1.018–1.021), while the plain EKF's
    // keeps shrinking (block means 0.78–0.81, ≤ 0.913 in every run) and ends below the
    // OC-EKF's in every run (ratio 0.43–0.87, block means 0.68–0.71).
    let (g_lo, _) = range(&on.sigma_growth);
    assert!(
        g_lo >= 0.99,
        "OC on: yaw σ shrank to {g_lo} of its value at {SETTLED} s in one run: the filter \
         gained information on an unobservable direction"
    );
    assert!(
        mean(&off.sigma_growth) < 0.9,
        "OC off: yaw σ shrank only to {} of its value at {SETTLED} s on average",
        mean(&off.sigma_growth)
    );
    assert!(
        r_hi < 1.0,
        "OC off: a run ends with a larger yaw σ than OC on (ratio {r_hi})"
    );
    assert!(
        mean(&sigma_ratio) < 0.8,
        "OC off: final yaw σ {} of OC on's on average, not below 0.8",
        mean(&sigma_ratio)
    );
}
