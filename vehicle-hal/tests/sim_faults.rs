//! Fault injection on the simulated vehicle, changed mid-run, against closed forms and against
//! an identical vehicle without the fault: encoder slip as a factor on the counted travel, an IMU
//! bias step, and an encoder dropout that loses no counts.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::f64::consts::PI;
use vehicle_hal::nalgebra::Vector3;

use approx::assert_relative_eq;
use vehicle_hal::driver::ActuatorSetpoints;
use vehicle_hal::hardware::{Imu, WheelEncoders};
use vehicle_hal::sim::{
    EncoderErrors, G, ImuNoise, SimulatedVehicle, SimulatedVehicleConfig, SimulatedVehicleError,
    VehicleParams,
};

/// The control period, s.
const DT: f64 = 0.01;

fn straight(v: f64) -> ActuatorSetpoints {
    ActuatorSetpoints {
        speed: v,
        steering_angle: 0.0,
        brake: 0.0,
        enable: true,
    }
}

fn run(car: &mut SimulatedVehicle, ticks: usize) {
    for _ in 0..ticks {
        car.step(DT).unwrap();
    }
}

#[test]
fn slip_set_mid_run_scales_the_counted_travel_by_its_factor() {
    let p = VehicleParams::default();
    let quiet = SimulatedVehicleConfig {
        imu: ImuNoise::none(),
        ..SimulatedVehicleConfig::default()
    };
    let mut car = SimulatedVehicle::new(p, quiet).unwrap();
    car.set_setpoints(straight(1.0));
    run(&mut car, 300);
    let metres_per_count = 2.0 * PI * p.wheel_radius / p.counts_per_rev;
    for (slip_left, slip_right) in [(0.1, -0.05), (0.0, 0.0), (-0.2, 0.3)] {
        car.set_encoder_errors(EncoderErrors {
            slip_left,
            slip_right,
            distance_noise: 0.0,
        })
        .unwrap();
        let (x0, (l0, r0)) = (car.state().x, car.encoder_counts());
        run(&mut car, 500);
        let distance = car.state().x - x0; // straight along x: x is the travelled distance
        let (l1, r1) = car.encoder_counts();
        for (counts, factor) in [(l1 - l0, 1.0 + slip_left), (r1 - r0, 1.0 + slip_right)] {
            let counted = counts as f64 * metres_per_count;
            // Counts are floored: the counted travel is within one count of f × distance.
            assert!(
                (counted - factor * distance).abs() <= metres_per_count,
                "factor {factor}: counted {counted} m for {distance} m"
            );
        }
    }
    assert_eq!(car.encoder_errors().slip_right, 0.3);
}

#[test]
fn invalid_encoder_errors_and_bias_offsets_are_refused_and_change_nothing() {
    let mut car =
        SimulatedVehicle::new(VehicleParams::default(), SimulatedVehicleConfig::default()).unwrap();
    let before = car.encoder_errors();
    for bad in [
        EncoderErrors {
            slip_left: -1.0,
            ..EncoderErrors::default()
        },
        EncoderErrors {
            slip_right: f64::NAN,
            ..EncoderErrors::default()
        },
        EncoderErrors {
            distance_noise: -0.1,
            ..EncoderErrors::default()
        },
    ] {
        assert!(matches!(
            car.set_encoder_errors(bad),
            Err(SimulatedVehicleError::InvalidParameter { .. })
        ));
    }
    assert_eq!(car.encoder_errors(), before);
    assert!(
        car.set_imu_bias_offset(Vector3::new(0.0, f64::INFINITY, 0.0), Vector3::zeros())
            .is_err()
    );
    assert!(
        car.set_imu_bias_offset(Vector3::zeros(), Vector3::new(f64::NAN, 0.0, 0.0))
            .is_err()
    );
    assert_eq!(car.imu_bias_offset(), (Vector3::zeros(), Vector3::zeros()));
}

#[test]
fn an_imu_bias_step_shifts_every_later_reading_by_exactly_the_step() {
    // Two vehicles with the same seed and the Ellipse2-N's noise; one gets a bias step at 1 s.
    // The offset draws no random numbers, so every later reading differs by exactly the step
    // (hence so does the mean), and the reported total bias by the same amount.
    let cfg = SimulatedVehicleConfig {
        seed: 5,
        ..SimulatedVehicleConfig::default()
    };
    let mut car = SimulatedVehicle::new(VehicleParams::default(), cfg).unwrap();
    let mut reference = SimulatedVehicle::new(VehicleParams::default(), cfg).unwrap();
    for c in [&mut car, &mut reference] {
        c.set_setpoints(straight(0.8));
        run(c, 100);
        while c.read_imu().unwrap().is_some() {}
    }
    let gyro_step = Vector3::new(1e-3, -2e-3, 5e-3);
    let accel_step = Vector3::new(0.05, 0.0, -0.1);
    car.set_imu_bias_offset(gyro_step, accel_step).unwrap();
    let (gb, ab) = car.imu_biases();
    let (gr, ar) = reference.imu_biases();
    for i in 0..3 {
        assert_relative_eq!(gb[i] - gr[i], gyro_step[i], epsilon = 1e-15);
        assert_relative_eq!(ab[i] - ar[i], accel_step[i], epsilon = 1e-15);
    }
    let mut n = 0;
    let mut mean_shift = [0.0; 3];
    for _ in 0..200 {
        car.step(DT).unwrap();
        reference.step(DT).unwrap();
        while let Some(s) = car.read_imu().unwrap() {
            let r = reference.read_imu().unwrap().unwrap();
            assert_eq!(s.stamp, r.stamp);
            for i in 0..3 {
                let dg = s.angular_velocity[i] - r.angular_velocity[i];
                let da = s.linear_acceleration[i] - r.linear_acceleration[i];
                assert_relative_eq!(dg, gyro_step[i], epsilon = 1e-12);
                assert_relative_eq!(da, accel_step[i], epsilon = 1e-12);
                mean_shift[i] += dg;
            }
            n += 1;
        }
    }
    assert_eq!(n, 200, "100 Hz for 2 s");
    for i in 0..3 {
        assert_relative_eq!(mean_shift[i] / n as f64, gyro_step[i], epsilon = 1e-12);
    }
    // Zeros remove the step.
    car.set_imu_bias_offset(Vector3::zeros(), Vector3::zeros())
        .unwrap();
    let quiet = SimulatedVehicleConfig {
        imu: ImuNoise::none(),
        ..SimulatedVehicleConfig::default()
    };
    let mut still = SimulatedVehicle::new(VehicleParams::default(), quiet).unwrap();
    still.set_imu_bias_offset(gyro_step, accel_step).unwrap();
    still.step(DT).unwrap();
    let s = still.read_imu().unwrap().unwrap();
    assert_eq!(s.angular_velocity, gyro_step);
    assert_eq!(
        s.linear_acceleration,
        Vector3::new(accel_step[0], accel_step[1], G + accel_step[2])
    );
}

#[test]
fn an_encoder_dropout_sends_nothing_and_the_counts_jump_on_recovery() {
    let quiet = SimulatedVehicleConfig {
        imu: ImuNoise::none(),
        ..SimulatedVehicleConfig::default()
    };
    let mut car = SimulatedVehicle::new(VehicleParams::default(), quiet).unwrap();
    let mut reference = SimulatedVehicle::new(VehicleParams::default(), quiet).unwrap();
    for c in [&mut car, &mut reference] {
        c.set_setpoints(straight(1.0));
        run(c, 200);
    }
    let before = car.read_counts().unwrap().unwrap();
    car.set_encoder_dropout(true);
    assert!(car.encoder_dropout());
    for _ in 0..50 {
        car.step(DT).unwrap();
        reference.step(DT).unwrap();
        reference.read_counts().unwrap();
        assert_eq!(car.read_counts().unwrap(), None, "the board sends nothing");
    }
    // The wheels kept turning and the board kept counting.
    assert!(car.encoder_counts().0 > before.left + 20);
    car.set_encoder_dropout(false);
    car.step(DT).unwrap();
    reference.step(DT).unwrap();
    let after = car.read_counts().unwrap().unwrap();
    let truth = reference.read_counts().unwrap().unwrap();
    assert_eq!((after.left, after.right), (truth.left, truth.right));
    assert_eq!((after.left, after.right), car.encoder_counts());
    assert_eq!(after.board_stamp, truth.board_stamp);
    assert_eq!(
        car.state(),
        reference.state(),
        "the fault changes no physics"
    );
}
