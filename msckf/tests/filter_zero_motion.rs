//! Zero-velocity and zero-motion updates against the closed-form Kalman update of the
//! selected states, and their gate and input checks.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use msckf::filter::ImuState;
use msckf::{FilterError, Msckf, MsckfConfig};
use nalgebra::Vector3;

fn filter_with(velocity: Vector3<f64>) -> Msckf {
    let mut f = Msckf::new(MsckfConfig::default()).expect("filter");
    let state = ImuState {
        velocity,
        gyro_bias: Vector3::new(0.01, -0.02, 0.03),
        ..ImuState::default()
    };
    f.initialize(10.0, state).expect("init");
    f
}

#[test]
fn zero_velocity_update_is_the_scalar_kalman_update_per_axis() {
    let v0 = Vector3::new(0.05, -0.08, 0.02);
    let mut f = filter_with(v0);
    // Initial velocity covariance is diagonal (initial_std.velocity = 0.1 m/s), uncorrelated
    // with the rest: each axis is a scalar update v ← v − P/(P + σ²) v.
    let p = f.imu_covariance()[(6, 6)];
    let sigma = 0.05;
    assert!(f.zero_velocity_update(sigma).expect("update"));
    let gain = p / (p + sigma * sigma);
    for k in 0..3 {
        assert!((f.velocity()[k] - (1.0 - gain) * v0[k]).abs() < 1e-12);
        let pk = f.imu_covariance()[(6 + k, 6 + k)];
        assert!((pk - p * sigma * sigma / (p + sigma * sigma)).abs() < 1e-15);
    }
    let cov = f.imu_covariance();
    assert!((cov - cov.transpose()).norm() < 1e-15);
    assert!(cov.symmetric_eigenvalues().min() > 0.0);
}

#[test]
fn a_moving_platform_is_gated_out() {
    let v0 = Vector3::new(2.0, 0.0, 0.0);
    let mut f = filter_with(v0);
    let before = f.imu_covariance();
    assert!(!f.zero_velocity_update(0.01).expect("update"));
    assert_eq!(f.velocity(), v0);
    assert_eq!(f.imu_covariance(), before);
}

#[test]
fn zero_motion_pulls_the_gyro_bias_to_the_mean_rate() {
    let mut f = filter_with(Vector3::zeros());
    let mean = Vector3::new(0.0102, -0.0199, 0.0301);
    let sigma = Vector3::repeat(1e-4);
    let p = f.imu_covariance()[(3, 3)];
    assert!(f.zero_motion_update(0.01, &mean, &sigma).expect("update"));
    let gain = p / (p + 1e-8);
    let b0 = Vector3::new(0.01, -0.02, 0.03);
    for k in 0..3 {
        let expect = b0[k] + gain * (mean[k] - b0[k]);
        assert!((f.gyro_bias()[k] - expect).abs() < 1e-12, "{k}");
    }
}

#[test]
fn bad_parameters_and_uninitialised_filters() {
    let mut f = Msckf::new(MsckfConfig::default()).expect("filter");
    assert!(!f.zero_velocity_update(0.01).expect("no-op"));
    let mut f = filter_with(Vector3::zeros());
    for s in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            f.zero_velocity_update(s),
            Err(FilterError::InvalidConfig { .. })
        ));
    }
    let nan = Vector3::new(f64::NAN, 0.0, 0.0);
    assert!(
        f.zero_motion_update(0.01, &nan, &Vector3::repeat(1e-3))
            .is_err()
    );
    assert!(
        f.zero_motion_update(0.01, &Vector3::zeros(), &Vector3::zeros())
            .is_err()
    );
}
