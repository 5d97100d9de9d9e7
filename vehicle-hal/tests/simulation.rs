//! The simulated vehicle against closed forms: first-order speed response, steering-rate
//! limit, circle radius L / tan δ, encoder counts of the rear wheels on that circle, braking
//! distance, IMU noise statistics, and bit-for-bit determinism per seed.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::f64::consts::PI;

use approx::assert_relative_eq;
use vehicle_hal::command::DriveCommand;
use vehicle_hal::driver::ActuatorSetpoints;
use vehicle_hal::hardware::{Actuators, Imu, WheelEncoders};
use vehicle_hal::sim::{
    EncoderErrors, G, ImuNoise, SimulatedVehicle, SimulatedVehicleConfig, SimulatedVehicleError,
    VehicleParams,
};

/// The control period, s.
const DT: f64 = 0.01;

fn quiet() -> SimulatedVehicleConfig {
    SimulatedVehicleConfig {
        imu: ImuNoise::none(),
        ..SimulatedVehicleConfig::default()
    }
}

fn drive(v: f64, delta: f64) -> ActuatorSetpoints {
    ActuatorSetpoints {
        speed: v,
        steering_angle: delta,
        brake: 0.0,
        enable: true,
    }
}

fn run(car: &mut SimulatedVehicle, seconds: f64) {
    for _ in 0..(seconds / DT).round() as usize {
        car.step(DT).unwrap();
    }
}

#[test]
fn speed_follows_a_first_order_lag() {
    let p = VehicleParams {
        brake_time_constant: 1e-3,
        ..VehicleParams::default()
    };
    let mut car = SimulatedVehicle::new(p, quiet()).unwrap();
    car.set_setpoints(drive(0.8, 0.0));
    // The brake releases within ~10 τ_b = 10 ms; compare after that with v = v_c (1 − e^{−t/τ}).
    run(&mut car, 1.0);
    let t = 1.0;
    let expected = 0.8 * (1.0 - (-t / p.speed_time_constant).exp());
    assert_relative_eq!(car.state().speed, expected, max_relative = 0.02);
    run(&mut car, 4.0);
    assert_relative_eq!(car.state().speed, 0.8, max_relative = 1e-3);
    // Straight line: y stays 0, x = ∫ v dt.
    assert_eq!(car.state().y, 0.0);
}

#[test]
fn steering_moves_at_the_rate_limit() {
    let mut car = SimulatedVehicle::new(VehicleParams::default(), quiet()).unwrap();
    car.set_setpoints(drive(0.0, 0.6));
    run(&mut car, 1.0);
    assert_relative_eq!(car.state().steering_angle, 0.42, epsilon = 1e-9);
    run(&mut car, 1.0);
    assert_relative_eq!(car.state().steering_angle, 0.6, epsilon = 1e-12);
    car.set_setpoints(drive(0.0, -5.0)); // beyond the EPS limit
    run(&mut car, 5.0);
    assert_relative_eq!(car.state().steering_angle, -0.6, epsilon = 1e-12);
}

#[test]
fn constant_steering_drives_a_circle_of_radius_l_over_tan_delta() {
    let p = VehicleParams::default();
    let mut car = SimulatedVehicle::new(p, quiet()).unwrap();
    let delta: f64 = 0.3;
    car.set_setpoints(drive(0.8, delta));
    run(&mut car, 10.0); // speed and steering settled
    let s0 = car.state();
    let (l0, r0) = car.encoder_counts();
    let radius = p.wheelbase / delta.tan();
    // Centre of the circle, left of the rear axle.
    let (cx, cy) = (s0.x - radius * s0.yaw.sin(), s0.y + radius * s0.yaw.cos());
    run(&mut car, 20.0);
    let s1 = car.state();
    for s in [s0, s1] {
        assert_relative_eq!(
            ((s.x - cx).powi(2) + (s.y - cy).powi(2)).sqrt(),
            radius,
            max_relative = 1e-6
        );
    }
    assert_relative_eq!(
        s1.yaw_rate,
        0.8 * delta.tan() / p.wheelbase,
        max_relative = 1e-6
    );
    // Rear wheels on radii R ∓ t/2: counts = arc / (2π r) · cpr (± 1 count of quantisation).
    let dpsi = s1.yaw - s0.yaw;
    let (l1, r1) = car.encoder_counts();
    let per_metre = p.counts_per_rev / (2.0 * PI * p.wheel_radius);
    let left = (radius - p.track / 2.0) * dpsi * per_metre;
    let right = (radius + p.track / 2.0) * dpsi * per_metre;
    assert!(
        ((l1 - l0) as f64 - left).abs() <= 1.0,
        "left {} vs {left}",
        l1 - l0
    );
    assert!(
        ((r1 - r0) as f64 - right).abs() <= 1.0,
        "right {} vs {right}",
        r1 - r0
    );
}

#[test]
fn full_brake_stops_within_the_closed_form_distance() {
    let p = VehicleParams {
        brake_time_constant: 1e-3,
        ..VehicleParams::default()
    };
    let mut car = SimulatedVehicle::new(p, quiet()).unwrap();
    car.set_setpoints(drive(1.0, 0.0));
    run(&mut car, 8.0);
    let x0 = car.state().x;
    let v0 = car.state().speed;
    car.set_setpoints(ActuatorSetpoints::safe(0.0));
    run(&mut car, 2.0);
    assert_eq!(car.state().speed, 0.0);
    // v²/(2a) with a = 3 m/s², plus the brake lag (< 1 cm here).
    assert_relative_eq!(
        car.state().x - x0,
        v0 * v0 / (2.0 * p.brake_deceleration),
        epsilon = 0.01
    );
    run(&mut car, 1.0);
    assert_eq!(car.state().speed, 0.0, "braking never reverses the vehicle");
}

#[test]
fn slip_inflates_the_counts_by_its_ratio() {
    let cfg = SimulatedVehicleConfig {
        encoder: EncoderErrors {
            slip_left: 0.05,
            ..EncoderErrors::default()
        },
        ..quiet()
    };
    let mut car = SimulatedVehicle::new(VehicleParams::default(), cfg).unwrap();
    car.set_setpoints(drive(1.0, 0.0));
    run(&mut car, 20.0);
    let (l, r) = car.encoder_counts();
    assert_relative_eq!(l as f64 / r as f64, 1.05, max_relative = 2e-3);
}

#[test]
fn imu_noise_matches_the_ellipse2_n_figures() {
    // At rest: gyro z reads bias + white noise with σ = N_g √f_s.
    let cfg = SimulatedVehicleConfig {
        seed: 11,
        ..SimulatedVehicleConfig::default()
    };
    let mut car = SimulatedVehicle::new(VehicleParams::default(), cfg).unwrap();
    let noise = ImuNoise::ellipse2_n();
    let mut gz = Vec::new();
    let mut az = Vec::new();
    for _ in 0..200 {
        car.step(1.0).unwrap();
        while let Some(s) = car.read_imu().unwrap() {
            gz.push(s.angular_velocity[2]);
            az.push(s.linear_acceleration[2]);
        }
    }
    assert_eq!(gz.len(), 20_000, "100 Hz");
    let std = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
    };
    let sigma_g = noise.gyro_noise_density[2] * 10.0;
    let sigma_a = noise.accel_noise_density[2] * 10.0;
    // The bias adds < 1e-3 relative variance over 200 s; the sample σ of 20 000 draws is within 2 %.
    assert_relative_eq!(std(&gz), sigma_g, max_relative = 0.03);
    assert_relative_eq!(std(&az), sigma_a, max_relative = 0.03);
    let mean_az = az.iter().sum::<f64>() / az.len() as f64;
    assert_relative_eq!(
        mean_az,
        G,
        epsilon = 5.0 * noise.accel_bias_instability + 4.0 * sigma_a / (az.len() as f64).sqrt()
    );
}

#[test]
fn the_same_seed_gives_the_same_run_and_another_seed_another() {
    let cfg = |seed| SimulatedVehicleConfig {
        seed,
        encoder: EncoderErrors {
            slip_left: 0.01,
            slip_right: 0.0,
            distance_noise: 0.01,
        },
        ..SimulatedVehicleConfig::default()
    };
    let trace = |seed| {
        let mut car = SimulatedVehicle::new(VehicleParams::default(), cfg(seed)).unwrap();
        car.set_setpoints(drive(0.7, 0.2));
        let mut out = Vec::new();
        for _ in 0..300 {
            car.step(DT).unwrap();
            let imu = car.read_imu().unwrap().unwrap();
            out.push((
                car.encoder_counts(),
                imu.angular_velocity,
                imu.linear_acceleration,
            ));
        }
        out
    };
    assert_eq!(trace(7), trace(7));
    assert_ne!(trace(7), trace(8));
}

#[test]
fn the_mock_vehicle_follows_the_actuator_rules() {
    let mut car = SimulatedVehicle::new(VehicleParams::default(), quiet()).unwrap();
    assert!(matches!(
        car.drive(DriveCommand::new(0.5, 0.0, 0.0)),
        Err(SimulatedVehicleError::NotEngaged)
    ));
    car.engage().unwrap();
    let c = car.drive(DriveCommand::new(5.0, 0.0, 0.0)).unwrap();
    assert_eq!(c.speed, 1.0, "clamped to the limits");
    run(&mut car, 3.0);
    assert!(car.state().speed > 0.9);
    car.emergency_stop().unwrap();
    assert!(matches!(
        car.drive(DriveCommand::new(0.5, 0.0, 0.0)),
        Err(SimulatedVehicleError::EmergencyStopLatched)
    ));
    assert!(car.engage().is_err());
    run(&mut car, 2.0);
    assert_eq!(car.state().speed, 0.0);
    car.clear_emergency_stop().unwrap();
    car.engage().unwrap();
    assert!(car.read_counts().unwrap().is_some());
    assert!(
        car.read_counts().unwrap().is_none(),
        "no new sample without time passing"
    );
}

#[test]
fn invalid_parameters_and_steps_are_rejected() {
    let bad = VehicleParams {
        wheelbase: 0.0,
        ..VehicleParams::default()
    };
    assert!(matches!(
        SimulatedVehicle::new(bad, quiet()),
        Err(SimulatedVehicleError::InvalidParameter {
            name: "wheelbase",
            ..
        })
    ));
    let bad = VehicleParams {
        track: f64::NAN,
        ..VehicleParams::default()
    };
    assert!(SimulatedVehicle::new(bad, quiet()).is_err());
    let mut car = SimulatedVehicle::new(VehicleParams::default(), quiet()).unwrap();
    assert!(matches!(
        car.step(f64::NAN),
        Err(SimulatedVehicleError::InvalidStep(_))
    ));
    assert!(matches!(
        car.step(0.0),
        Err(SimulatedVehicleError::InvalidStep(_))
    ));
    // NaN set-points fall back to safe values instead of corrupting the state.
    car.set_setpoints(ActuatorSetpoints {
        speed: f64::NAN,
        steering_angle: f64::INFINITY,
        brake: f64::NAN,
        enable: true,
    });
    run(&mut car, 1.0);
    assert!(car.state().x.is_finite() && car.state().speed == 0.0);
}
