//! robot_localization's unit-test scenarios (test_ekf.cpp, test_se_node_interfaces.cpp) and
//! fuse's published prediction, as deterministic tests with tolerances at least as tight,
//! checked against closed forms where there is one.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
// The references publish rounded constants (1.570796327 for π/2, fuse's 17-digit results).
#![allow(clippy::approx_constant, clippy::excessive_precision)]

use ekf_fusion::filter::Filter;
use ekf_fusion::state::{StateIndex as S, StateMask, StateMatrix, StateVector};
use ekf_fusion::{
    Ekf, Estimate, Estimator, EstimatorConfig, ImuData, Input, Measurement, MeasurementKind,
    Outcome, PartResult, PoseData, ProcessNoise, SensorConfig, SensorKind, TwistData, model,
};
use nalgebra::{Matrix3, Matrix6, Quaternion, UnitQuaternion, Vector3, Vector6};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

/// Q of test_se_node_interfaces.yaml.
fn se_node_noise() -> ProcessNoise {
    let d = [
        1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 0.025, 0.025, 0.05, 0.002, 0.002, 0.004, 0.01, 0.01,
        0.01,
    ];
    ProcessNoise {
        covariance: StateMatrix::from_diagonal(&StateVector::from_column_slice(&d)),
        dynamic: false,
    }
}

fn twist_estimator() -> Estimator {
    let velocities = StateMask::of(&[S::Vx, S::Vy, S::Vz, S::Vroll, S::Vpitch, S::Vyaw]);
    let config = EstimatorConfig::default()
        .with_process_noise(se_node_noise())
        .with_sensor(SensorConfig::new("twist0", SensorKind::Twist).with_flags(velocities));
    Estimator::new(config).unwrap()
}

fn twist(v: [f64; 6], var: f64) -> Input {
    Input::Twist(TwistData {
        linear: Vector3::new(v[0], v[1], v[2]),
        angular: Vector3::new(v[3], v[4], v[5]),
        covariance: Matrix6::identity() * var,
    })
}

/// Feeds `n` twist messages at 20 Hz starting at `t0`; returns the time after the last period.
fn feed_twist(est: &mut Estimator, t0: f64, n: usize, v: [f64; 6]) -> f64 {
    let id = est.sensor_id("twist0").unwrap();
    for k in 0..n {
        let t = t0 + k as f64 * 0.05;
        let r = est.process(id, t, &twist(v, 1e-6)).unwrap();
        assert_eq!(r.fused(), 1, "{r:?}");
    }
    t0 + n as f64 * 0.05
}

/// test_ekf.cpp `Measurements`: the first measurement initialises state and covariance
/// exactly; a second one with tiny variance is reached (robot_localization: within 1e-3).
#[test]
fn first_measurement_initialises_exactly() {
    let config = EstimatorConfig::default().with_initial_covariance(StateMatrix::identity() * 0.5);
    let mut est = Estimator::new(config).unwrap();
    let z = StateVector::from_fn(|i, _| i as f64 * 0.01 * 15.0);
    let r = StateMatrix::identity() * 1e-9;
    let m = Measurement::new(1000e-9, MeasurementKind::Pose, z, r, StateMask::ALL);
    let c = est.process_measurement(&m).unwrap();
    assert_eq!(c.outcome, Outcome::Initialised);
    let e = est.estimate().unwrap();
    assert_eq!(e.state, z);
    assert_eq!(e.covariance, r);

    // Second step on the filter itself, P reset to 0.5·I as in the original test.
    let mut ekf = Ekf::new(
        z,
        StateMatrix::identity() * 0.5,
        ProcessNoise::robot_localization_default(),
    );
    let z2 = z * 2.0;
    ekf.predict(1e-9, &ekf_fusion::control::ControlAcceleration::NONE)
        .unwrap();
    let m2 = Measurement::new(1002e-9, MeasurementKind::Pose, z2, r, StateMask::ALL);
    ekf.correct(&m2).unwrap();
    let worst = (ekf.state() - z2).abs().max();
    assert!(worst < 1e-6, "max |z2 − x| = {worst}");
}

/// A first message beyond any physical value (a corrupted 10³⁰⁰ m/s, finite so not dropped, on
/// a sensor without plausibility limits, as robot_localization's YAML gives) is refused as a
/// step's result would be, and leaves the estimator uninitialised: the next sane message
/// initialises it.
#[test]
fn absurd_first_message_does_not_initialise() {
    let velocities = StateMask::of(&[S::Vx, S::Vy, S::Vz, S::Vroll, S::Vpitch, S::Vyaw]);
    let sensor = SensorConfig::new("twist0", SensorKind::Twist)
        .with_flags(velocities)
        .with_plausibility(ekf_fusion::Plausibility::NONE);
    let mut est = Estimator::new(EstimatorConfig::default().with_sensor(sensor)).unwrap();
    let id = est.sensor_id("twist0").unwrap();
    let r = est
        .process(id, 1.0, &twist([1e300, 0.0, 0.0, 0.0, 0.0, 0.0], 1e-3))
        .unwrap();
    assert!(
        matches!(
            r.twist,
            Some(PartResult::Failed(ekf_fusion::Error::AbsurdResult {
                step: "initialisation",
                index: 6,
                ..
            }))
        ),
        "{r:?}"
    );
    assert!(!est.is_initialized());
    let r = est
        .process(id, 1.05, &twist([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], 1e-3))
        .unwrap();
    assert_eq!(r.fused(), 1, "{r:?}");
    assert_eq!(est.estimate().unwrap().state[S::Vx as usize], 1.0);
}

/// test_se_node_interfaces `TwistBasicIO`: vx = 5 m/s for 20 s lands at x = 100 m (robot_localization
/// tolerance 2 m); same for vy → y and vz → z.
#[test]
fn constant_velocity_for_twenty_seconds() {
    for axis in 0..3 {
        let mut est = twist_estimator();
        let mut v = [0.0; 6];
        v[axis] = 5.0;
        let end = feed_twist(&mut est, 0.0, 400, v);
        let e = est.predict_to(end).unwrap();
        assert!((e.linear_velocity()[axis] - 5.0).abs() < 1e-9);
        let mut expected = Vector3::zeros();
        expected[axis] = 100.0;
        let err = (e.position() - expected).norm();
        assert!(err < 1e-9, "axis {axis}: {:?}", e.position());
    }
}

/// vx = 1 m/s, ωz = π/10 rad/s for 5 s: a quarter circle of radius 10/π. robot_localization checks
/// |x − y| < 0.5; we check the model's discrete sum to 1e-9 and the exact arc to 3 cm.
#[test]
fn quarter_circle() {
    let mut est = twist_estimator();
    let w = PI / 10.0;
    let end = feed_twist(&mut est, 0.0, 100, [1.0, 0.0, 0.0, 0.0, 0.0, w]);
    let e = est.predict_to(end).unwrap();
    // The motion model is an Euler step with the heading at the start of each step.
    let (dt, n) = (0.05, 100);
    let (mut x, mut y) = (0.0, 0.0);
    for k in 0..n {
        let yaw = k as f64 * w * dt;
        x += dt * yaw.cos();
        y += dt * yaw.sin();
    }
    let p = e.position();
    assert!(
        (p.x - x).abs() < 1e-9 && (p.y - y).abs() < 1e-9,
        "{p:?} vs ({x}, {y})"
    );
    assert!((e.orientation_rpy().z - FRAC_PI_2).abs() < 1e-9);
    let radius = 1.0 / w;
    assert!(
        (p.x - radius).abs() < 0.03 && (p.y - radius).abs() < 0.03,
        "{p:?}"
    );
    assert!((p.x - p.y).abs() < 0.06);
}

/// Roll rate −π/10 for 5 s, pitch rate +π/10 for 5 s, then vx = 3 m/s for 5 s: the vehicle lies on
/// its side facing −y and ends at y ≈ −15 (robot_localization tolerance 1 m).
#[test]
fn roll_then_pitch_then_drive() {
    let mut est = twist_estimator();
    let t = feed_twist(&mut est, 0.0, 100, [0.0, 0.0, 0.0, -PI / 10.0, 0.0, 0.0]);
    let t = feed_twist(&mut est, t, 100, [0.0, 0.0, 0.0, 0.0, PI / 10.0, 0.0]);
    let t = feed_twist(&mut est, t, 100, [3.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let e = est.predict_to(t).unwrap();
    let p = e.position();
    println!("roll/pitch/drive final {p:?}");
    assert!((p.y + 15.0).abs() < 0.2, "{p:?}");
    assert!(p.x.abs() < 0.5 && p.z.abs() < 0.5, "{p:?}");
}

fn pose(p: [f64; 3], rpy: [f64; 3], var: f64) -> PoseData {
    PoseData {
        position: Vector3::new(p[0], p[1], p[2]),
        orientation: UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]).into_inner(),
        covariance: Matrix6::identity() * var,
    }
}

fn odometry(p: [f64; 3], var: f64) -> Input {
    Input::Odometry(
        pose(p, [0.0; 3], var),
        TwistData {
            linear: Vector3::zeros(),
            angular: Vector3::zeros(),
            covariance: Matrix6::identity(),
        },
    )
}

/// `OdomDifferentialIO`: 10 messages at (20, 10, −40) keep the output at the origin, then 100
/// steps of (+0.01, +0.02, −0.03) end at (1, 2, −3) (robot_localization tolerance (0.2, 0.4, 0.6)).
#[test]
fn differential_pose_stream() {
    let flags = StateMask::of(&[S::X, S::Y, S::Z, S::Roll, S::Pitch, S::Yaw]);
    let config = EstimatorConfig::default()
        .with_process_noise(se_node_noise())
        .with_sensor(
            SensorConfig::new("odom0", SensorKind::Odometry)
                .with_flags(flags)
                .with_differential(true),
        );
    let mut est = Estimator::new(config).unwrap();
    let id = est.sensor_id("odom0").unwrap();
    let start = [20.0, 10.0, -40.0];
    for k in 0..10 {
        est.process(id, k as f64 * 0.05, &odometry(start, 2.0))
            .unwrap();
    }
    assert!(est.estimate().unwrap().position().norm() < 1e-9);
    let mut t = 0.45;
    for k in 1..=100 {
        t += 0.05;
        let s = k as f64;
        let p = [
            start[0] + 0.01 * s,
            start[1] + 0.02 * s,
            start[2] - 0.03 * s,
        ];
        let r = est.process(id, t, &odometry(p, 1e-6)).unwrap();
        assert_eq!(r.fused(), 1, "{r:?}");
    }
    let e = est.estimate().unwrap();
    let p = e.position();
    println!("differential final {p:?}");
    // Half robot_localization's tolerances (0.2, 0.4, 0.6): the velocity correction also moves
    // the position through their cross-covariance, as in robot_localization.
    let err = p - Vector3::new(1.0, 2.0, -3.0);
    assert!(
        err.x.abs() < 0.1 && err.y.abs() < 0.2 && err.z.abs() < 0.3,
        "{p:?}"
    );
    let v = e.linear_velocity() - Vector3::new(0.2, 0.4, -0.6);
    assert!(v.norm() < 1e-3, "{:?}", e.linear_velocity());
}

fn imu(rpy: [f64; 3], orientation_var00: f64) -> Input {
    let mut oc = Matrix3::identity() * 1e-6;
    oc[(0, 0)] = orientation_var00;
    Input::Imu(ImuData {
        orientation: UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]).into_inner(),
        orientation_covariance: oc,
        angular_velocity: Vector3::zeros(),
        angular_velocity_covariance: Matrix3::identity(),
        linear_acceleration: Vector3::zeros(),
        linear_acceleration_covariance: Matrix3::identity(),
    })
}

/// `ImuPoseBasicIO`: an orientation is tracked (robot_localization: within 0.1 rad); a message
/// whose covariance starts with −1 is ignored.
#[test]
fn imu_orientation_and_minus_one_covariance() {
    let flags = StateMask::of(&[S::Roll, S::Pitch, S::Yaw]);
    let config = EstimatorConfig::default()
        .with_process_noise(se_node_noise())
        .with_sensor(SensorConfig::new("imu0", SensorKind::Imu).with_flags(flags));
    // A fresh filter given only "absent" orientations stays uninitialised.
    let mut fresh = Estimator::new(config.clone()).unwrap();
    let id = fresh.sensor_id("imu0").unwrap();
    let r = fresh.process(id, 0.0, &imu([1.0, 0.5, 0.2], -1.0)).unwrap();
    assert_eq!(r.pose, Some(PartResult::Absent));
    assert!(fresh.estimate().is_none());

    let mut est = Estimator::new(config).unwrap();
    let target = [FRAC_PI_4, -FRAC_PI_4, FRAC_PI_2];
    for k in 0..50 {
        est.process(id, k as f64 * 0.02, &imu(target, 1e-6))
            .unwrap();
    }
    let rpy = est.estimate().unwrap().orientation_rpy();
    for k in 0..3 {
        assert!((rpy[k] - target[k]).abs() < 1e-6, "{rpy:?}");
    }
    let before: Estimate = est.estimate().unwrap();
    let r = est.process(id, 1.0, &imu([0.0, 0.0, 0.0], -1.0)).unwrap();
    assert_eq!(r.pose, Some(PartResult::Absent));
    assert_eq!(est.estimate().unwrap(), before);
}

/// fuse_models' `Unicycle2D` prediction test, which reproduces robot_localization's model.
#[test]
fn motion_model_matches_fuse() {
    let mut x = StateVector::zeros();
    x[S::Vx as usize] = 1.0;
    x[S::Vyaw as usize] = 1.570796327;
    x[S::Ax as usize] = 1.0;
    let x1 = model::propagate(&x, 0.1);
    assert!((x1[0] - 0.105).abs() < 1e-12 && x1[1].abs() < 1e-12);
    assert!((x1[S::Yaw as usize] - 0.1570796327).abs() < 1e-12);
    assert!((x1[S::Vx as usize] - 1.1).abs() < 1e-12);
    let x2 = model::propagate(&x1, 0.1);
    assert!((x2[0] - 0.21858415916807189).abs() < 1e-12, "{}", x2[0]);
    assert!((x2[1] - 0.017989963481956205).abs() < 1e-12, "{}", x2[1]);
    assert!((x2[S::Yaw as usize] - 0.3141592654).abs() < 1e-12);
    assert!((x2[S::Vx as usize] - 1.2).abs() < 1e-12);
    // The filter's prediction gives the same mean.
    let mut ekf = Ekf::new(
        x,
        StateMatrix::identity(),
        ProcessNoise::robot_localization_default(),
    );
    for _ in 0..2 {
        ekf.predict(0.1, &ekf_fusion::control::ControlAcceleration::NONE)
            .unwrap();
    }
    assert!((ekf.state() - x2).abs().max() < 1e-15);
}

/// Mahalanobis gate: an outlier twist beyond the threshold is reported and not fused.
#[test]
fn mahalanobis_gate_rejects_outliers() {
    let flags = StateMask::of(&[S::Vx]);
    let config = EstimatorConfig::default().with_sensor(
        SensorConfig::new("twist0", SensorKind::Twist)
            .with_flags(flags)
            .with_thresholds(f64::INFINITY, 3.0, f64::INFINITY),
    );
    let mut est = Estimator::new(config).unwrap();
    let id = est.sensor_id("twist0").unwrap();
    est.process(id, 0.0, &twist([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.01))
        .unwrap();
    est.process(id, 0.1, &twist([1.05, 0.0, 0.0, 0.0, 0.0, 0.0], 0.01))
        .unwrap();
    // A gated measurement leaves exactly the prediction to its stamp.
    let predicted = est.predict_to(0.2).unwrap();
    let r = est
        .process(id, 0.2, &twist([9.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.01))
        .unwrap();
    let Some(PartResult::Processed(c)) = r.twist else {
        panic!("{r:?}")
    };
    match c.outcome {
        Outcome::Gated {
            mahalanobis_squared,
            threshold,
        } => {
            assert_eq!(threshold, 3.0);
            assert!(mahalanobis_squared >= 9.0);
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(est.estimate().unwrap(), predicted);
}

/// `two_d_mode` pins z, roll, pitch and their rates even when a sensor reports them.
#[test]
fn two_d_mode_pins_out_of_plane_states() {
    let flags = StateMask::of(&[S::Vx, S::Vz, S::Vroll, S::Vyaw]);
    let config = EstimatorConfig::default()
        .with_two_d_mode(true)
        .with_process_noise(se_node_noise())
        .with_sensor(SensorConfig::new("twist0", SensorKind::Twist).with_flags(flags));
    let mut est = Estimator::new(config).unwrap();
    let end = feed_twist(&mut est, 0.0, 100, [1.0, 0.0, 0.7, 0.3, 0.0, 0.1]);
    let e = est.predict_to(end).unwrap();
    let x = e.state;
    for i in [S::Z, S::Roll, S::Pitch, S::Vz, S::Vroll, S::Vpitch, S::Az] {
        assert!(x[i as usize].abs() < 1e-3, "{i:?} = {}", x[i as usize]);
    }
    assert!((x[S::Vx as usize] - 1.0).abs() < 1e-6);
}

/// NaN components are dropped and reported; negative and zero variances are floored and
/// reported; the rest of the message is fused.
#[test]
fn bad_components_are_dropped_or_floored_and_reported() {
    let mut est = twist_estimator();
    let id = est.sensor_id("twist0").unwrap();
    est.process(id, 0.0, &twist([0.0; 6], 0.01)).unwrap();
    let mut cov = Matrix6::identity() * 0.01;
    cov[(2, 2)] = -0.5;
    cov[(3, 3)] = 0.0;
    let input = Input::Twist(TwistData {
        linear: Vector3::new(1.0, f64::NAN, 0.0),
        angular: Vector3::new(0.0, f64::INFINITY, 0.0),
        covariance: cov,
    });
    let r = est.process(id, 0.1, &input).unwrap();
    let Some(PartResult::Processed(c)) = r.twist else {
        panic!("{r:?}")
    };
    assert!(matches!(c.outcome, Outcome::Fused { .. }));
    assert!(c.dropped_non_finite.contains(S::Vy as usize));
    assert!(c.dropped_non_finite.contains(S::Vpitch as usize));
    assert_eq!(c.dropped_non_finite.count(), 2);
    assert!(c.floored_variance.contains(S::Vz as usize));
    assert!(c.floored_variance.contains(S::Vroll as usize));
    assert!(c.fused.contains(S::Vx as usize) && !c.fused.contains(S::Vy as usize));
    let x = est.estimate().unwrap().state;
    assert!(x.iter().all(|v| v.is_finite()));
    assert!(x[S::Vx as usize] > 0.5);
}

/// Out-of-order data with smoothing gives exactly the in-order result; without it, a late
/// message is refused and the estimator is unchanged.
#[test]
fn lagged_measurements_are_replayed_or_refused() {
    let flags = StateMask::of(&[S::Vx, S::Vyaw]);
    let base = EstimatorConfig::default()
        .with_process_noise(se_node_noise())
        .with_sensor(SensorConfig::new("twist0", SensorKind::Twist).with_flags(flags))
        .with_sensor(
            SensorConfig::new("imu0", SensorKind::Twist).with_flags(StateMask::of(&[S::Vyaw])),
        );
    let msgs: Vec<(usize, f64, [f64; 6])> = (0..60)
        .map(|k| {
            let t = k as f64 * 0.05;
            (
                k % 2,
                t,
                [
                    1.0 + 0.01 * k as f64,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.2 + 0.003 * k as f64,
                ],
            )
        })
        .collect();
    let run = |config: EstimatorConfig, order: &[usize]| {
        let mut est = Estimator::new(config).unwrap();
        let ids = [
            est.sensor_id("twist0").unwrap(),
            est.sensor_id("imu0").unwrap(),
        ];
        let mut replayed = 0;
        for &i in order {
            let (s, t, v) = msgs[i];
            let r = est.process(ids[s], t, &twist(v, 0.01)).unwrap();
            replayed += r.replayed;
        }
        (est.estimate().unwrap(), replayed)
    };
    let in_order: Vec<usize> = (0..msgs.len()).collect();
    // Every fifth message of the second sensor arrives 3 messages late.
    let mut shuffled = in_order.clone();
    for k in (5..msgs.len() - 3).step_by(10) {
        let m = shuffled.remove(k);
        shuffled.insert(k + 3, m);
    }
    assert_ne!(shuffled, in_order);
    let smooth = base
        .clone()
        .with_late_measurements(ekf_fusion::LateMeasurements::Smooth {
            history_length: 1.0,
            capacity: 64,
        });
    let (a, _) = run(smooth.clone(), &in_order);
    let (b, replayed) = run(smooth, &shuffled);
    assert!(replayed > 0);
    assert_eq!(a.stamp, b.stamp);
    assert!((a.state - b.state).abs().max() < 1e-12);
    assert!((a.covariance - b.covariance).abs().max() < 1e-12);

    let mut est = Estimator::new(base).unwrap();
    let id = est.sensor_id("twist0").unwrap();
    est.process(id, 1.0, &twist([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.01))
        .unwrap();
    est.process(id, 1.1, &twist([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.01))
        .unwrap();
    let before = est.estimate().unwrap();
    let err = est.process(id, 1.05, &twist([5.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.01));
    assert!(
        matches!(err, Err(ekf_fusion::Error::OutOfOrder { .. })),
        "{err:?}"
    );
    assert_eq!(est.estimate().unwrap(), before);
}

/// A measurement older than the kept history is refused with a typed error.
#[test]
fn older_than_history_is_refused() {
    let config = EstimatorConfig::default()
        .with_sensor(
            SensorConfig::new("twist0", SensorKind::Twist).with_flags(StateMask::of(&[S::Vx])),
        )
        .with_late_measurements(ekf_fusion::LateMeasurements::Smooth {
            history_length: 0.2,
            capacity: 16,
        })
        // Within the time-jump limit: the history, not the clock guard, refuses it.
        .with_time_guard(ekf_fusion::TimeGuard {
            max_jump: Some(10.0),
            ..Default::default()
        });
    let mut est = Estimator::new(config).unwrap();
    let id = est.sensor_id("twist0").unwrap();
    let end = feed_twist(&mut est, 0.0, 40, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert!(end > 1.0);
    let r = est
        .process(id, 0.1, &twist([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], 1e-6))
        .unwrap();
    assert!(
        matches!(
            r.twist,
            Some(PartResult::Failed(
                ekf_fusion::Error::OlderThanHistory { .. }
            ))
        ),
        "{r:?}"
    );
}

/// A rotated, offset twist sensor: its flags and values are rotated into base_link and the lever
/// arm `t × ω` removed. A sensor yawed by +90° and 1 m ahead, on a vehicle turning at ω about z
/// with forward speed v, sees `v_s = R_bsᵀ (v + ω × t)`.
#[test]
fn mounted_twist_sensor() {
    let mount = ekf_fusion::StaticTransform::from_xyz_rpy(
        "base_link",
        "flow",
        [1.0, 0.0, 0.0],
        [0.0, 0.0, FRAC_PI_2],
    )
    .unwrap();
    let flags = StateMask::of(&[S::Vx, S::Vy, S::Vyaw]);
    let config = EstimatorConfig::default()
        .with_transform(mount.clone())
        .with_sensor(SensorConfig::new("flow0", SensorKind::Twist).with_flags(flags).with_frame("flow"))
        // The mount maps sensor x → base y, sensor y → base −x: flags vx, vy stay vx, vy.
        ;
    let mut est = Estimator::new(config).unwrap();
    let id = est.sensor_id("flow0").unwrap();
    let (v, w) = (2.0, 0.5);
    let r_bs = mount.transform.rotation;
    let t = mount.transform.translation.vector;
    let omega = Vector3::new(0.0, 0.0, w);
    let v_s = r_bs.inverse() * (Vector3::new(v, 0.0, 0.0) + omega.cross(&t));
    let w_s = r_bs.inverse() * omega;
    let msg = Input::Twist(TwistData {
        linear: v_s,
        angular: w_s,
        covariance: Matrix6::from_diagonal(&Vector6::repeat(1e-6)),
    });
    for k in 0..40 {
        est.process(id, k as f64 * 0.05, &msg).unwrap();
    }
    let e = est.estimate().unwrap();
    assert!(
        (e.linear_velocity() - Vector3::new(v, 0.0, 0.0)).norm() < 1e-3,
        "{:?}",
        e.linear_velocity()
    );
    assert!((e.angular_velocity().z - w).abs() < 1e-6);
}

/// Relative mode: poses are taken relative to the sensor's first message.
#[test]
fn relative_pose() {
    let flags = StateMask::of(&[S::X, S::Y, S::Yaw]);
    let config = EstimatorConfig::default().with_sensor(
        SensorConfig::new("pose0", SensorKind::Pose)
            .with_flags(flags)
            .with_relative(true),
    );
    let mut est = Estimator::new(config).unwrap();
    let id = est.sensor_id("pose0").unwrap();
    est.process(
        id,
        0.0,
        &Input::Pose(pose([5.0, 5.0, 0.0], [0.0, 0.0, FRAC_PI_2], 1e-6)),
    )
    .unwrap();
    assert!(est.estimate().unwrap().position().norm() < 1e-9);
    // One metre forward along the sensor's initial heading (+y in its frame).
    for k in 1..20 {
        est.process(
            id,
            k as f64 * 0.05,
            &Input::Pose(pose([5.0, 6.0, 0.0], [0.0, 0.0, FRAC_PI_2], 1e-6)),
        )
        .unwrap();
    }
    let e = est.estimate().unwrap();
    assert!(
        (e.position() - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-3,
        "{:?}",
        e.position()
    );
    assert!(e.orientation_rpy().z.abs() < 1e-3);
}

/// Control input: a commanded vx accelerates the prediction at the configured limit; without a
/// fresh command (timeout) it decelerates back.
#[test]
fn control_shapes_the_prediction() {
    let control = ekf_fusion::ControlConfig {
        axes: [true, false, false, false, false, false],
        timeout: 0.5,
        acceleration_limits: [0.5; 6],
        acceleration_gains: [10.0; 6],
        deceleration_limits: [2.0; 6],
        deceleration_gains: [10.0; 6],
    };
    let config = EstimatorConfig::default()
        .with_control(control)
        .with_sensor(
            SensorConfig::new("twist0", SensorKind::Twist).with_flags(StateMask::of(&[S::Vyaw])),
        );
    let mut est = Estimator::new(config).unwrap();
    let id = est.sensor_id("twist0").unwrap();
    est.process(id, 0.0, &twist([0.0; 6], 1e-6)).unwrap();
    est.set_command(ekf_fusion::VelocityCommand {
        stamp: 0.0,
        velocity: ekf_fusion::nalgebra::Vector6::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    })
    .unwrap();
    let e = est.predict_to(0.1).unwrap();
    // One step: ax := clamp(10·(1 − 0), ±0.5) = 0.5, vx = 0.5·0.1.
    assert!((e.state[S::Ax as usize] - 0.5).abs() < 1e-12);
    assert!((e.linear_velocity().x - 0.05).abs() < 1e-12);
    // Long after the command timed out: zero command with the deceleration limit.
    let mut moving = est.clone();
    for k in 1..=4 {
        moving
            .process(id, k as f64 * 0.1, &twist([0.0; 6], 1e-6))
            .unwrap();
    }
    let vx_before = moving.estimate().unwrap().linear_velocity().x;
    assert!(vx_before > 0.15, "{vx_before}");
    let e = moving.predict_to(0.6).unwrap();
    assert!((e.state[S::Ax as usize] + 2.0).abs() < 1e-12);
}

/// Sensor timeouts: a quiet filter predicts on `advance_to`; stale sensors are listed.
#[test]
fn sensor_timeout_predicts_and_reports() {
    let mut est = twist_estimator();
    let id = est.sensor_id("twist0").unwrap();
    est.process(id, 0.0, &twist([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], 1e-6))
        .unwrap();
    assert_eq!(est.timed_out_sensors(0.01).count(), 0);
    assert!(!est.advance_to(0.01).unwrap());
    assert_eq!(est.timed_out_sensors(0.5).collect::<Vec<_>>(), ["twist0"]);
    assert!(est.advance_to(0.5).unwrap());
    assert_eq!(est.time(), Some(0.5));
    assert!((est.estimate().unwrap().position().x - 0.5).abs() < 1e-12);
    assert!(est.advance_to(f64::NAN).is_err());
}

/// The world frame may be `map`; `map_to_odom` composes with an odom-frame estimate.
#[test]
fn map_frame_configuration() {
    let mut config = EstimatorConfig::default();
    config.frames.world = "map".into();
    let est = Estimator::new(config.clone()).unwrap();
    assert!(est.frames().world_is_map());
    config.frames.world = "base_link".into();
    assert!(matches!(
        Estimator::new(config),
        Err(ekf_fusion::Error::Config { .. })
    ));
}

/// `reset` returns the estimator to its state before the first message.
#[test]
fn reset_starts_over() {
    let mut est = twist_estimator();
    let fresh = est.clone();
    feed_twist(&mut est, 0.0, 10, [1.0, 0.0, 0.0, 0.0, 0.0, 0.2]);
    assert!(est.is_initialized());
    est.reset();
    assert!(!est.is_initialized() && est.time().is_none() && est.estimate().is_none());
    // The same stream gives the same result as on a fresh estimator.
    let mut again = fresh;
    feed_twist(&mut again, 5.0, 10, [0.5, 0.0, 0.0, 0.0, 0.0, 0.1]);
    feed_twist(&mut est, 5.0, 10, [0.5, 0.0, 0.0, 0.0, 0.0, 0.1]);
    assert_eq!(est.estimate(), again.estimate());
}

/// Inputs of the wrong type and quaternions that cannot be orientations.
#[test]
fn wrong_input_and_bad_quaternion() {
    let mut est = twist_estimator();
    let id = est.sensor_id("twist0").unwrap();
    let bad = est.process(id, 0.0, &imu([0.0; 3], 1e-6));
    assert!(matches!(bad, Err(ekf_fusion::Error::Sensor { .. })));
    let config = EstimatorConfig::default().with_sensor(
        SensorConfig::new("imu0", SensorKind::Imu).with_flags(StateMask::of(&[S::Roll, S::Yaw])),
    );
    let mut est = Estimator::new(config).unwrap();
    let id = est.sensor_id("imu0").unwrap();
    let mut zero = imu([0.0; 3], 1e-6);
    if let Input::Imu(i) = &mut zero {
        i.orientation = Quaternion::new(0.0, 0.0, 0.0, 0.0);
    }
    let r = est.process(id, 0.0, &zero).unwrap();
    let Some(PartResult::Processed(c)) = r.pose else {
        panic!("{r:?}")
    };
    assert_eq!(c.outcome, Outcome::Empty);
    assert_eq!(c.dropped_non_finite.count(), 2);
    assert!(est.estimate().is_none());
}
