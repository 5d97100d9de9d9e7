//! Property tests: random measurement streams — NaN, infinities, huge values, zero and negative
//! variances, out-of-order stamps — never panic, and the state and covariance stay finite,
//! symmetric and positive semi-definite.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use ekf_fusion::state::{StateIndex as S, StateMask};
use ekf_fusion::{
    Estimator, EstimatorConfig, ImuData, Input, LateMeasurements, PoseData, SensorConfig,
    SensorKind, StaticTransform, TwistData,
};
use nalgebra::{Matrix3, Matrix6, Quaternion, Vector3, Vector6};
use proptest::prelude::*;

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -50.0..50.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(1e300),
        1 => Just(-1e12),
        1 => Just(0.0),
    ]
}

fn variance() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => 1e-6..10.0f64,
        1 => Just(0.0),
        1 => -1.0..0.0f64,
        1 => Just(f64::NAN),
        1 => Just(1e300),
        1 => Just(1e-300),
    ]
}

#[derive(Debug, Clone)]
struct Message {
    sensor: usize,
    dt: f64,
    values: [f64; 13],
    variances: [f64; 6],
}

fn message() -> impl Strategy<Value = Message> {
    (
        0..4usize,
        prop_oneof![4 => 0.0..0.2f64, 1 => -0.5..0.0f64, 1 => Just(0.0), 1 => Just(f64::NAN)],
        proptest::array::uniform13(value()),
        proptest::array::uniform6(variance()),
    )
        .prop_map(|(sensor, dt, values, variances)| Message {
            sensor,
            dt,
            values,
            variances,
        })
}

fn config(smooth: bool, two_d: bool) -> EstimatorConfig {
    let all = StateMask::ALL;
    let mount =
        StaticTransform::from_xyz_rpy("base_link", "imu", [0.1, -0.2, 0.3], [0.3, -0.2, 1.0])
            .unwrap();
    let mut c = EstimatorConfig::default()
        .with_two_d_mode(two_d)
        .with_transform(mount)
        .with_sensor(
            SensorConfig::new("odom0", SensorKind::Odometry)
                .with_flags(all)
                .with_thresholds(5.0, 3.0, 2.0),
        )
        .with_sensor(
            SensorConfig::new("pose0", SensorKind::Pose)
                .with_flags(all)
                .with_differential(true),
        )
        .with_sensor(
            SensorConfig::new("imu0", SensorKind::Imu)
                .with_flags(StateMask::of(&[
                    S::Roll,
                    S::Pitch,
                    S::Yaw,
                    S::Vroll,
                    S::Vyaw,
                    S::Ax,
                    S::Ay,
                    S::Az,
                ]))
                .with_gravity_removal(true)
                .with_frame("imu"),
        )
        .with_sensor(SensorConfig::new("twist0", SensorKind::Twist).with_flags(all));
    if smooth {
        c = c.with_late_measurements(LateMeasurements::Smooth {
            history_length: 0.5,
            capacity: 16,
        });
    }
    c
}

fn input(m: &Message) -> Input {
    let v = &m.values;
    let cov6 = Matrix6::from_diagonal(&Vector6::from_column_slice(&m.variances));
    let cov3 = Matrix3::from_diagonal(&Vector3::new(
        m.variances[0],
        m.variances[1],
        m.variances[2],
    ));
    let pose = PoseData {
        position: Vector3::new(v[0], v[1], v[2]),
        orientation: Quaternion::new(v[3], v[4], v[5], v[6]),
        covariance: cov6,
    };
    let twist = TwistData {
        linear: Vector3::new(v[7], v[8], v[9]),
        angular: Vector3::new(v[10], v[11], v[12]),
        covariance: cov6,
    };
    match m.sensor {
        0 => Input::Odometry(pose, twist),
        1 => Input::Pose(pose),
        2 => Input::Imu(ImuData {
            orientation: pose.orientation,
            orientation_covariance: cov3,
            angular_velocity: twist.angular,
            angular_velocity_covariance: cov3,
            linear_acceleration: twist.linear,
            linear_acceleration_covariance: cov3,
        }),
        _ => Input::Twist(twist),
    }
}

fn check(est: &Estimator) -> Result<(), TestCaseError> {
    let Some(e) = est.estimate() else {
        return Ok(());
    };
    prop_assert!(e.state.iter().all(|v| v.is_finite()), "state {:?}", e.state);
    let p = e.covariance;
    prop_assert!(p.iter().all(|v| v.is_finite()), "covariance not finite");
    prop_assert!(p == p.transpose(), "covariance not symmetric");
    // PSD up to round-off: nalgebra's Cholesky of the scaled matrix plus 1e-9·I (eigenvalue
    // solvers lose convergence on the extreme matrices these streams can produce).
    let scale = p.abs().max().max(1.0);
    let shifted = p / scale + nalgebra::SMatrix::<f64, 15, 15>::identity() * 1e-9;
    prop_assert!(
        shifted.cholesky().is_some(),
        "covariance not PSD (scale {scale:e}): {p}"
    );
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn random_streams_keep_the_estimate_sane(
        msgs in proptest::collection::vec(message(), 1..40),
        smooth in any::<bool>(),
        two_d in any::<bool>(),
    ) {
        let mut est = Estimator::new(config(smooth, two_d)).unwrap();
        let names = ["odom0", "pose0", "imu0", "twist0"];
        let ids: Vec<_> = names.iter().map(|n| est.sensor_id(n).unwrap()).collect();
        let mut t = 100.0;
        for m in &msgs {
            t += m.dt;
            let numbers = |e: Option<ekf_fusion::Estimate>| e.map(|e| (e.stamp, e.state, e.covariance));
            let before = numbers(est.estimate());
            match est.process(ids[m.sensor], t, &input(m)) {
                Ok(_) => {}
                // A refused message leaves the estimate exactly as it was (only the sensor's
                // innovation monitor counts the refusal).
                Err(_) => prop_assert_eq!(numbers(est.estimate()), before),
            }
            check(&est)?;
            if let Ok(e) = est.predict_to(t + 0.3) {
                prop_assert!(e.state.iter().all(|v| v.is_finite()));
            }
            check(&est)?;
        }
    }
}
