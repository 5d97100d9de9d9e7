//! The ground-vehicle configuration (`MsckfConfig::ground_vehicle`) on the paper's car:
//! consistency and accuracy on planar car motion, static initialisation at rest, IMU gaps
//! (`max_imu_gap`) and the refusal of mirrored extrinsics.
//!
//! The car: a planar course on a flat floor (constant height, roll = pitch = 0, heading along
//! the direction of travel) at ≤ 1 m/s with turns of 2–5 m radius and a stop; base_link is the
//! body (x forward, z up, so the trajectory's body offset is the identity); the SBG Ellipse2-N
//! at 100 Hz (white noise at its datasheet densities, x/y accelerometer 100 µg/√Hz and z
//! 150 µg/√Hz; bias random walks at the filter's densities); a forward ZED at 672×376,
//! f = 350 px, 120 mm baseline, 5° nose-down, 1.2 m above the floor, 20 Hz, 1 px noise.
//! Numbers: `docs/msckf.md`, *Ground vehicle*.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{RunResult, anees_bounds, on_two_threads, run_filter};
use msckf::camera::{Intrinsics, PinholeCamera, RadialTangential};
use msckf::filter::config::{STANDARD_GRAVITY, isometry_from_row_major};
use msckf::filter::{ImuNoise, ImuState, Msckf, MsckfConfig};
use msckf::sim::{BSplineTrajectory, Gaussian, Simulation, SimulationConfig};
use msckf::{FeatureFrame, FilterError, FrontEnd, FrontEndConfig, ImuSample, StereoRig, Vio};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// IMU rate, Hz (Ellipse2-N as configured on the car).
const IMU_RATE: f64 = 100.0;
/// Camera rate, Hz (the apps run the VIO at 20 Hz).
const CAMERA_RATE: f64 = 20.0;
/// base_link height above the floor (rear-axle height), m.
const BASE_HEIGHT: f64 = 0.27;
/// Cruise speed, m/s.
const SPEED: f64 = 1.0;
/// Length of a consistency run, s.
const DURATION: f64 = 45.0;
/// Seeds of the consistency test.
const SEEDS: [u64; 10] = [31, 32, 33, 34, 35, 36, 37, 38, 39, 40];

/// The camera mount of the car: `T_body_cam0` and `T_cam1_cam0`.
fn mount() -> (Isometry3<f64>, Isometry3<f64>) {
    // Columns: camera x → body −y, camera y → body −z, camera z → body x.
    let base = UnitQuaternion::from_basis_unchecked(&[-Vector3::y(), -Vector3::z(), Vector3::x()]);
    let pitch = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 5f64.to_radians());
    (
        Isometry3::from_parts(Translation3::new(1.1, 0.06, 0.93), pitch * base),
        Isometry3::translation(-0.12, 0.0, 0.0),
    )
}

/// ZED-like pinhole cameras at 672×376.
fn zed() -> (
    PinholeCamera<RadialTangential>,
    PinholeCamera<RadialTangential>,
) {
    let cam = || {
        PinholeCamera::new(
            Intrinsics::new(350.0, 350.0, 336.0, 188.0).expect("intrinsics"),
            RadialTangential::new(-0.17, 0.025, 0.0, 0.0).expect("distortion"),
            672,
            376,
        )
        .expect("camera")
    };
    (cam(), cam())
}

#[test]
fn the_mount_looks_forward_and_five_degrees_down() {
    let (b0, c1c0) = mount();
    let axis = b0.rotation * Vector3::z();
    let down = 5f64.to_radians();
    assert!((axis - Vector3::new(down.cos(), 0.0, -down.sin())).norm() < 1e-12);
    assert!(
        (b0.rotation * Vector3::x() + Vector3::y()).norm() < 1e-12,
        "camera x is body −y"
    );
    // The camera 1.2 m above the floor with base_link at 0.27 m.
    assert!((b0.translation.z + BASE_HEIGHT - 1.2).abs() < 1e-12);
    // cam1 is 12 cm to the right of cam0 (camera +x), so cam0 points are 12 cm to its left.
    assert!((c1c0.inverse().translation.vector - Vector3::new(0.12, 0.0, 0.0)).norm() < 1e-12);
}

/// Cosine ramp from 0 to 1 over `u ∈ [0, 1]`.
fn ramp(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    0.5 * (1.0 - (std::f64::consts::PI * u).cos())
}

/// The speed schedule: still for `start` s, a 2 s ramp to [`SPEED`], a 2 s ramp down at
/// `stop_at`, `stop` s still, a 2 s ramp back up, cruise to the end.
fn speed(t: f64, start: f64, stop_at: f64, stop: f64) -> f64 {
    let up1 = ramp((t - start) / 2.0);
    let down = 1.0 - ramp((t - stop_at) / 2.0);
    let up2 = ramp((t - stop_at - 2.0 - stop) / 2.0);
    SPEED * if t < stop_at { up1 } else { down.max(up2) }
}

/// A planar car course for `duration` s: straight legs of 2–5 m and alternating turns of
/// 2–5 m radius by 60–180° (drawn from `seed`), driven with the speed schedule of [`speed`]
/// (still start of `start` s, a stop of 4 s at 40 % of the run). Control points every 0.1 s:
/// positions at constant height, angles `(0, 0, heading)`, identity body offset (the body is
/// base_link, x forward, z up).
fn course(seed: u64, duration: f64, start: f64) -> BSplineTrajectory {
    let mut g = Gaussian::new(seed ^ 0xca5);
    let stop_at = start + 0.4 * (duration - start);
    let stop = 4.0;
    // Curvature as a function of arc length: (length, curvature) legs.
    let mut legs = Vec::new();
    let mut total = 0.0;
    let mut left = g.uniform() < 0.5;
    while total < duration * SPEED + 10.0 {
        let straight = 2.0 + 3.0 * g.uniform();
        let radius = 2.0 + 3.0 * g.uniform();
        let angle = (60.0 + 120.0 * g.uniform()).to_radians();
        let k = if left { 1.0 / radius } else { -1.0 / radius };
        legs.push((straight, 0.0));
        legs.push((angle * radius, k));
        total += straight + angle * radius;
        left = !left;
    }
    let heading0 = std::f64::consts::TAU * g.uniform();
    // Arc length → (x, y, heading), integrated at 1 mm (midpoint heading: exact on arcs to
    // far below the spline's own smoothing).
    let ds = 1e-3;
    let mut path = Vec::with_capacity((total / ds) as usize + 2);
    let (mut x, mut y, mut psi) = (0.0, 0.0, heading0);
    path.push((x, y, psi));
    for &(len, k) in &legs {
        for _ in 0..(len / ds).round() as usize {
            let mid = psi + 0.5 * k * ds;
            x += ds * mid.cos();
            y += ds * mid.sin();
            psi += k * ds;
            path.push((x, y, psi));
        }
    }
    // Time → arc length by the trapezoidal rule at 1 ms.
    let dt = 1e-3;
    let h = 0.1;
    let n = (duration / h).ceil() as usize + 4;
    let mut positions = Vec::with_capacity(n);
    let mut angles = Vec::with_capacity(n);
    let (mut t, mut s) = (0.0, 0.0);
    for k in 0..n {
        // Control point k sits at time (k − 1) h.
        let tk = (k as f64 - 1.0) * h;
        while t + dt <= tk + 1e-12 {
            s += 0.5 * dt * (speed(t, start, stop_at, stop) + speed(t + dt, start, stop_at, stop));
            t += dt;
        }
        let i = ((s / ds).round() as usize).min(path.len() - 1);
        let (px, py, ph) = path[i];
        positions.push(Vector3::new(px, py, BASE_HEIGHT));
        angles.push(Vector3::new(0.0, 0.0, ph));
    }
    BSplineTrajectory::new(0.0, h, positions, angles, UnitQuaternion::identity())
        .expect("valid course")
}

/// The car's filter configuration.
fn car_config() -> MsckfConfig {
    let (b0, c1c0) = mount();
    MsckfConfig::ground_vehicle(b0, c1c0)
}

/// The simulation of one car run: Ellipse2-N noise (x/y accelerometer at 100 µg/√Hz from the
/// simulator, z topped up to 150 µg/√Hz here), initial biases from the filter's prior, the
/// filter's gravity. Tracks are cut after 60 frames (3 s; the simulator's default of 15 frames
/// is for a fast MAV: ahead of a car at ≤ 1 m/s, and at a stop, a tracker keeps its features for
/// seconds), or lost with probability 0.03 per frame.
fn simulate(
    seed: u64,
    duration: f64,
    start: f64,
    cfg: &MsckfConfig,
) -> (Simulation, SimulationConfig) {
    let ug = 1e-6 * STANDARD_GRAVITY;
    let sc = SimulationConfig {
        seed,
        duration,
        imu_rate: IMU_RATE,
        camera_rate: CAMERA_RATE,
        noise: ImuNoise {
            accel_noise_density: 100.0 * ug,
            ..cfg.noise
        },
        pixel_sigma: 1.0,
        initial_gyro_bias_std: cfg.initial_std.gyro_bias,
        initial_accel_bias_std: cfg.initial_std.accel_bias,
        landmarks: 1500,
        max_features_per_frame: 60,
        max_track_length: 60,
        gravity: cfg.gravity,
        ..SimulationConfig::default()
    };
    let (c0, c1) = zed();
    let (b0, c1c0) = mount();
    let mut sim = Simulation::run_with(&sc, course(seed, duration, start), &c0, &c1, b0, c1c0)
        .expect("simulation");
    // The z accelerometer's extra white noise: √(150² − 100²) µg/√Hz.
    let extra = (150.0f64.powi(2) - 100.0f64.powi(2)).sqrt() * ug * IMU_RATE.sqrt();
    let mut g = Gaussian::new(seed ^ 0x2a2a);
    for s in &mut sim.imu {
        s.linear_acceleration.z += extra * g.normal();
    }
    (sim, sc)
}

/// ANEES at each frame (mean over the runs), then its mean over the frames.
fn anees(runs: &[RunResult], f: fn(&RunResult) -> &[f64]) -> f64 {
    let k = runs.iter().map(|r| f(r).len()).min().unwrap_or(0);
    (0..k)
        .map(|i| runs.iter().map(|r| f(r)[i]).sum::<f64>() / runs.len() as f64)
        .sum::<f64>()
        / k as f64
}

/// Path length of a list of positions, m.
fn length(p: &[Vector3<f64>]) -> f64 {
    p.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

#[test]
fn planar_car_runs_are_consistent_and_accurate() {
    let results = on_two_threads(&SEEDS, |seed| {
        let cfg = car_config();
        let (sim, _) = simulate(seed, DURATION, 3.0, &cfg);
        let run = run_filter(&sim, cfg, seed);
        let al = msckf::eval::umeyama(&run.est, &run.truth, false).expect("alignment");
        let ate = al.rmse(&run.est, &run.truth);
        let dist = length(&run.truth);
        (run, ate, dist)
    });
    let (runs, scores): (Vec<RunResult>, Vec<(f64, f64)>) =
        results.into_iter().map(|(r, a, d)| (r, (a, d))).unzip();
    let ((lo3, hi3), _) = anees_bounds(runs.len());
    for ((seed, run), (ate, dist)) in SEEDS.iter().zip(&runs).zip(&scores) {
        let n = run.nees_position.len() as f64;
        eprintln!(
            "seed {seed}: {dist:.1} m, ATE {ate:.4} m = {:.3} %, NEES position {:.2} \
             orientation {:.2}, gated {:.1} %",
            100.0 * ate / dist,
            run.nees_position.iter().sum::<f64>() / n,
            run.nees_orientation.iter().sum::<f64>() / n,
            100.0 * run.gated as f64 / (run.used + run.gated).max(1) as f64
        );
    }
    let pos = anees(&runs, |r| &r.nees_position);
    let ori = anees(&runs, |r| &r.nees_orientation);
    eprintln!("ANEES position {pos:.3} orientation {ori:.3}, bounds [{lo3:.3}, {hi3:.3}]");
    assert!(
        (lo3..=hi3).contains(&pos),
        "position ANEES {pos} outside [{lo3}, {hi3}]"
    );
    assert!(
        (lo3..=hi3).contains(&ori),
        "orientation ANEES {ori} outside [{lo3}, {hi3}]"
    );
    for (seed, (ate, dist)) in SEEDS.iter().zip(&scores) {
        assert!(*dist > 25.0, "seed {seed}: course too short ({dist} m)");
        assert!(
            *ate < 0.005 * dist,
            "seed {seed}: ATE {ate} m above 0.5 % of {dist} m"
        );
    }
}

/// Static initialisation on the car: still for 3 s with the motor running (vibration on top of
/// the Ellipse2-N noise), then driving. The filter initialises itself from the still window
/// (no `initialize` call), within the still phase, with roll, pitch and gyro bias inside three
/// standard deviations of its configured prior, and then tracks the course.
#[test]
fn the_car_initialises_itself_at_rest_with_the_motor_running() {
    let cfg = car_config();
    let (mut sim, _) = simulate(77, 25.0, 3.0, &cfg);
    // Motor vibration: 0.05 m/s² at 23 Hz on every accelerometer axis, 0.003 rad/s at 31 Hz on
    // every gyro axis (both averaging out over the 2 s window).
    for s in &mut sim.imu {
        let t = s.stamp;
        s.linear_acceleration += Vector3::repeat(0.05 * (std::f64::consts::TAU * 23.0 * t).sin());
        s.angular_velocity +=
            Vector3::repeat(0.003 * (std::f64::consts::TAU * 31.0 * t + 0.4).sin());
    }
    let mut f = Msckf::new(cfg.clone()).expect("config");
    let mut imu = sim.imu.iter().peekable();
    let mut init_time = None;
    let (mut est, mut truth) = (Vec::new(), Vec::new());
    for fr in &sim.frames {
        while let Some(s) = imu.next_if(|s| s.stamp <= fr.stamp) {
            f.process_imu(s).expect("valid IMU");
            if init_time.is_none() && f.is_initialized() {
                init_time = Some(f.stamp());
                let gt = sim.ground_truth_at(f.stamp()).expect("inside the run");
                // Roll and pitch: the body's up direction.
                let up_est = f.orientation().inverse() * Vector3::z();
                let up_true = gt.orientation.inverse() * Vector3::z();
                let tilt = up_est.angle(&up_true);
                let bias = (f.gyro_bias() - gt.gyro_bias).amax();
                eprintln!(
                    "initialised at {:.2} s: tilt error {tilt:.5} rad, gyro bias error {bias:.2e} rad/s",
                    f.stamp()
                );
                // Tilt has two dof: 3σ of a 2-dof Rayleigh ~ 3.4σ.
                assert!(tilt < 3.4 * cfg.initial_std.roll_pitch, "tilt error {tilt}");
                assert!(
                    bias < 3.0 * cfg.initial_std.gyro_bias,
                    "gyro bias error {bias}"
                );
                assert!(f.velocity().norm() == 0.0);
            }
        }
        if f.process_frame(fr).expect("valid frame").initialized {
            est.push(f.position());
            truth.push(sim.ground_truth_at(f.stamp()).expect("inside").position);
        }
    }
    let t0 = init_time.expect("the filter initialised itself");
    assert!(
        (1.9..3.0).contains(&t0),
        "initialised at {t0} s, not in the still phase after a 2 s window"
    );
    // The estimate's world frame is the start's (yaw 0, position 0): score after alignment.
    let al = msckf::eval::umeyama(&est, &truth, false).expect("alignment");
    let ate = al.rmse(&est, &truth);
    let dist = length(&truth);
    eprintln!(
        "static start: {dist:.1} m, ATE {ate:.4} m = {:.3} %",
        100.0 * ate / dist
    );
    assert!(dist > 12.0, "course too short: {dist} m");
    assert!(ate < 0.005 * dist, "ATE {ate} m above 0.5 % of {dist} m");
}

/// A filter at rest at t = 10 s, with IMU samples at 100 Hz up to `t_end`.
fn resting_filter(t_end: f64) -> Msckf {
    let mut f = Msckf::new(car_config()).expect("config");
    f.initialize(10.0, ImuState::default()).expect("init");
    feed_rest(&mut f, 10.0, t_end);
    f
}

/// Still IMU samples every 10 ms in `[t0, t1]`.
fn feed_rest(f: &mut Msckf, t0: f64, t1: f64) {
    let n = ((t1 - t0) * IMU_RATE).round() as usize;
    for k in 0..=n {
        let t = t0 + k as f64 / IMU_RATE;
        f.process_imu(&rest_sample(t)).expect("regular sample");
    }
}

fn rest_sample(t: f64) -> ImuSample {
    ImuSample::new(
        t,
        Vector3::zeros(),
        Vector3::new(0.0, 0.0, STANDARD_GRAVITY),
    )
}

fn empty_frame(t: f64) -> FeatureFrame {
    FeatureFrame {
        stamp: t,
        observations: vec![],
    }
}

/// The state, covariance and time, to compare before and after a refused input.
fn snapshot(f: &Msckf) -> (ImuState, nalgebra::DMatrix<f64>, f64) {
    (*f.state(), f.covariance().into_owned(), f.stamp())
}

#[test]
fn an_imu_sample_after_a_gap_is_refused_and_changes_nothing() {
    let mut f = resting_filter(11.0);
    f.process_frame(&empty_frame(11.0)).expect("frame");
    let before = snapshot(&f);
    let limit = f.config().max_imu_gap;
    let late = 11.0 + limit + 0.01;
    match f.process_imu(&rest_sample(late)) {
        Err(FilterError::ImuGap {
            what,
            previous,
            got,
            gap,
            limit: l,
        }) => {
            assert_eq!(what, "IMU sample");
            assert_eq!((previous, got, l), (11.0, late, limit));
            assert!((gap - (limit + 0.01)).abs() < 1e-12);
        }
        other => panic!("expected ImuGap, got {other:?}"),
    }
    f.propagate_buffered();
    assert_eq!(
        snapshot(&f),
        before,
        "the refused sample changed the filter"
    );
    // The refused sample did not advance the IMU time: the next regular one is accepted.
    f.process_imu(&rest_sample(11.01)).expect("regular sample");
    // A gap just inside the limit is bridged.
    f.process_imu(&rest_sample(11.01 + 0.9 * limit))
        .expect("gap inside the limit");
}

#[test]
fn a_frame_long_after_the_last_imu_sample_is_refused() {
    let mut f = resting_filter(11.0);
    let limit = f.config().max_imu_gap;
    let before = snapshot(&f);
    let late = 11.0 + limit + 0.05;
    match f.process_frame(&empty_frame(late)) {
        Err(FilterError::ImuGap {
            what,
            previous,
            got,
            ..
        }) => assert_eq!((what, previous, got), ("frame", 11.0, late)),
        other => panic!("expected ImuGap, got {other:?}"),
    }
    assert_eq!(snapshot(&f), before);
    assert!(f.clones().is_empty());
    // Inside the limit the last reading is held to the frame.
    f.process_frame(&empty_frame(11.0 + 0.8 * limit))
        .expect("frame inside the limit");
    // The next frame is measured from the last IMU sample (11 s), not from the last frame.
    assert!(matches!(
        f.process_frame(&empty_frame(11.0 + 1.2 * limit)),
        Err(FilterError::ImuGap { what: "frame", .. })
    ));
}

#[test]
fn huge_gaps_are_refused_at_once() {
    for gap in [1e4, 1e9] {
        let mut f = resting_filter(11.0);
        f.propagate_buffered();
        let before = snapshot(&f);
        assert!(
            matches!(
                f.process_imu(&rest_sample(11.0 + gap)),
                Err(FilterError::ImuGap { .. })
            ),
            "IMU sample {gap} s late"
        );
        assert!(
            matches!(
                f.process_frame(&empty_frame(11.0 + gap)),
                Err(FilterError::ImuGap { .. })
            ),
            "frame {gap} s late"
        );
        f.propagate_buffered();
        assert_eq!(snapshot(&f), before);
        assert!(f.state().is_finite());
    }
}

/// After a refused gap every later input is refused too; re-initialising at the new time
/// (here with the filter's own last pose, at rest) recovers.
#[test]
fn the_filter_recovers_from_a_gap_by_reinitialising() {
    let mut f = resting_filter(11.0);
    let late = 20.0;
    assert!(f.process_imu(&rest_sample(late)).is_err());
    assert!(f.process_imu(&rest_sample(late + 0.01)).is_err());
    assert!(f.process_frame(&empty_frame(late + 0.02)).is_err());
    let state = ImuState {
        velocity: Vector3::zeros(),
        ..*f.state()
    };
    f.initialize(late, state).expect("re-initialise");
    feed_rest(&mut f, late, late + 1.0);
    f.process_frame(&empty_frame(late + 1.0))
        .expect("frame after recovery");
    assert!((f.stamp() - (late + 1.0)).abs() < 1e-12);
    assert!(f.position().norm() < 1e-6, "at rest: {}", f.position());
}

/// The same recovery through `Vio`, which the apps use.
#[test]
fn vio_recovers_from_a_gap_by_reinitialising() {
    let (c0, c1) = zed();
    let (_, c1c0) = mount();
    let rig = StereoRig::new(c0, c1, c1c0).expect("rig");
    let frontend = FrontEnd::new(rig, FrontEndConfig::default()).expect("front end");
    let mut f = Msckf::new(car_config()).expect("config");
    f.initialize(10.0, ImuState::default()).expect("init");
    let mut vio = Vio::new(frontend, f);
    for k in 0..=100 {
        vio.process_imu(&rest_sample(10.0 + k as f64 / IMU_RATE))
            .expect("regular sample");
    }
    assert!(matches!(
        vio.process_imu(&rest_sample(20.0)),
        Err(FilterError::ImuGap { .. })
    ));
    assert!(matches!(
        vio.update(&empty_frame(20.0)),
        Err(FilterError::ImuGap { what: "frame", .. })
    ));
    vio.initialize(20.0, *vio.filter().state())
        .expect("re-initialise");
    for k in 0..=20 {
        vio.process_imu(&rest_sample(20.0 + k as f64 / IMU_RATE))
            .expect("sample after recovery");
    }
    let r = vio
        .update(&empty_frame(20.2))
        .expect("frame after recovery");
    assert!(r.filter.initialized);
    assert_eq!(vio.filter().clones().len(), 1);
}

/// Before initialisation a gap restarts the static-initialisation window: the still window
/// must not span it.
#[test]
fn a_gap_before_initialisation_restarts_the_still_window() {
    let mut f = Msckf::new(car_config()).expect("config");
    let window = f.config().static_init.duration;
    // 1.5 s still, a 1 s gap, then still again.
    for k in 0..150 {
        f.process_imu(&rest_sample(k as f64 / IMU_RATE))
            .expect("sample");
    }
    let resume = 1.49 + 1.0;
    let mut t_init = None;
    for k in 0..300 {
        let t = resume + k as f64 / IMU_RATE;
        f.process_imu(&rest_sample(t)).expect("sample");
        if t_init.is_none() && f.is_initialized() {
            t_init = Some(t);
        }
    }
    let t_init = t_init.expect("initialised after the gap");
    assert!(
        t_init >= resume + window - 0.02,
        "initialised at {t_init} s from a window spanning the gap"
    );
}

/// A 10 s camera outage (frames stop, the IMU goes on) is bridged: every input is accepted,
/// frames resume and are used, and the estimate recovers.
#[test]
fn a_ten_second_camera_outage_is_bridged() {
    let cfg = car_config();
    let (mut sim, _) = simulate(91, 32.0, 3.0, &cfg);
    let (from, to) = (12.0, 22.0);
    sim.frames.retain(|fr| fr.stamp < from || fr.stamp > to);
    let mut f = Msckf::new(cfg).expect("config");
    f.initialize(sim.start_time, sim.initial_state)
        .expect("init");
    let mut imu = sim.imu.iter().peekable();
    let mut used_after = 0;
    let mut worst_after = 0.0f64;
    let mut first_after = None;
    for fr in &sim.frames {
        while let Some(s) = imu.next_if(|s| s.stamp <= fr.stamp) {
            f.process_imu(s).expect("IMU accepted during the outage");
        }
        let r = f
            .process_frame(fr)
            .expect("frame accepted after the outage");
        if fr.stamp > to {
            used_after += r.features_used;
            let gt = sim.ground_truth_at(f.stamp()).expect("inside");
            let e = gt.position - f.position();
            worst_after = worst_after.max(e.norm());
            if first_after.is_none() {
                let p = f.imu_covariance().fixed_view::<3, 3>(12, 12).into_owned();
                let nees = e.dot(&(p.try_inverse().expect("covariance") * e));
                first_after = Some((e.norm(), p.trace().sqrt(), nees));
            }
        }
    }
    let gt = sim.ground_truth_at(f.stamp()).expect("inside");
    let err = (gt.position - f.position()).norm();
    let (e0, s0, nees0) = first_after.expect("frames after the outage");
    eprintln!(
        "10 s outage: at the first frame after it position error {e0:.3} m, σ {s0:.3} m \
         (NEES {nees0:.2}); worst after it {worst_after:.3} m; final {err:.3} m, σ {:.3} m",
        f.imu_covariance().fixed_view::<3, 3>(12, 12).trace().sqrt()
    );
    assert!(
        used_after > 100,
        "features used after the outage: {used_after}"
    );
    assert!(f.state().is_finite());
    assert!(err < 1.0, "final position error {err} m");
}

/// A row-major 4×4 transform from a rotation matrix (rows) and a translation.
fn row_major(r: [[f64; 3]; 3], t: [f64; 3]) -> [f64; 16] {
    [
        r[0][0], r[0][1], r[0][2], t[0], r[1][0], r[1][1], r[1][2], t[1], r[2][0], r[2][1],
        r[2][2], t[2], 0.0, 0.0, 0.0, 1.0,
    ]
}

/// The car's camera rotation `R_base` (no pitch) with one axis flipped: camera y → body +z (a
/// sign typo), a reflection with orthonormal columns.
const MIRRORED: [[f64; 3]; 3] = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
const PROPER: [[f64; 3]; 3] = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]];

#[test]
fn reflections_are_refused_as_extrinsics() {
    let good = isometry_from_row_major(&row_major(PROPER, [1.1, 0.06, 0.93])).expect("rotation");
    let (b0, _) = mount();
    let unpitched =
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -5f64.to_radians()) * b0.rotation;
    assert!(good.rotation.angle_to(&unpitched) < 1e-12);
    for r in [
        MIRRORED,
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
        [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
    ] {
        match isometry_from_row_major(&row_major(r, [0.0; 3])) {
            Err(FilterError::InvalidConfig { value, reason, .. }) => {
                assert!((value + 1.0).abs() < 1e-12, "determinant {value}");
                assert!(reason.contains("reflection"), "{reason}");
            }
            other => panic!("reflection accepted: {other:?}"),
        }
    }
    // The YAML loader refuses them for both transforms, naming the key.
    let list = |r| {
        let m = row_major(r, [0.1, 0.2, 0.3]);
        let v: Vec<String> = m.iter().map(|x| format!("{x:.1}")).collect();
        format!("[{}]", v.join(", "))
    };
    for key in ["T_body_cam0", "T_cam1_cam0"] {
        let ok = MsckfConfig::from_yaml_str(&format!("{key}: {}", list(PROPER)));
        assert!(ok.is_ok(), "{key}: {ok:?}");
        let flat = MsckfConfig::from_yaml_str(&format!("{key}: {}", list(MIRRORED)));
        let kalibr = MsckfConfig::from_yaml_str(&format!(
            "{key}:\n  rows: 4\n  cols: 4\n  data: {}\n",
            list(MIRRORED)
        ));
        for got in [flat, kalibr] {
            match got {
                Err(FilterError::InvalidConfig { name, reason, .. }) => {
                    assert_eq!(name, key);
                    assert!(reason.contains("reflection"));
                }
                other => panic!("{key}: reflection accepted: {other:?}"),
            }
        }
    }
}

#[test]
fn max_imu_gap_is_read_from_yaml_and_validated() {
    let cfg = MsckfConfig::from_yaml_str("max_imu_gap: 0.25").expect("valid");
    assert_eq!(cfg.max_imu_gap, 0.25);
    assert_eq!(MsckfConfig::default().max_imu_gap, 1.0);
    for bad in ["0", "-1.0", ".nan", ".inf"] {
        assert!(
            matches!(
                MsckfConfig::from_yaml_str(&format!("max_imu_gap: {bad}")),
                Err(FilterError::InvalidConfig {
                    name: "max_imu_gap",
                    ..
                })
            ),
            "max_imu_gap: {bad}"
        );
    }
}

/// The Ellipse2-N densities from the datasheet units, and the Gauss–Markov conversion against
/// the closed-form increment variance of the process, `2 σ_b² (1 − e^{−t/τ})`.
#[test]
fn ellipse2_n_densities_and_the_gauss_markov_conversion() {
    let n = ImuNoise::ellipse2_n();
    let deg = std::f64::consts::PI / 180.0;
    // °/√h → rad/s/√Hz: divide by √3600 s.
    assert!((n.gyro_noise_density - 0.16 * deg / 3600f64.sqrt()).abs() < 1e-12);
    // 150 µg/√Hz.
    assert!((n.accel_noise_density - 150e-6 * 9.80665).abs() < 1e-12);
    let tau = 100.0;
    for (sigma_b, rw) in [
        (8.0 * deg / 3600.0, n.gyro_random_walk),
        (20e-6 * 9.80665, n.accel_random_walk),
    ] {
        let got = ImuNoise::gauss_markov_random_walk(sigma_b, tau).expect("valid");
        assert!((got - rw).abs() <= 1e-15 * rw, "{got} vs {rw}");
        for (t, tol) in [(0.01, 1e-4), (0.1, 1e-3), (1.0, 1e-2)] {
            let gm = 2.0 * sigma_b * sigma_b * (1.0 - (-t / tau).exp());
            let ratio = gm / (rw * rw * t);
            assert!(ratio <= 1.0 && ratio > 1.0 - tol, "t = {t}: ratio {ratio}");
        }
        // Over long runs the random walk over-bounds the levelled-off Gauss–Markov variance.
        let gm = 2.0 * sigma_b * sigma_b * (1.0 - (-1000.0f64 / tau).exp());
        assert!(rw * rw * 1000.0 > gm);
    }
    assert_eq!(ImuNoise::gauss_markov_random_walk(1.0, 0.0), None);
    assert_eq!(ImuNoise::gauss_markov_random_walk(-1.0, 1.0), None);
    assert_eq!(ImuNoise::gauss_markov_random_walk(f64::NAN, 1.0), None);
    let cfg = car_config();
    assert_eq!(cfg.noise, n);
    assert_eq!(cfg.gravity, STANDARD_GRAVITY);
    cfg.validate().expect("the car's configuration validates");
}
