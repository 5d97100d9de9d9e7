//! The `serde` feature: configurations from files, intervals in seconds, validated by the
//! constructors that take them.
#![cfg(feature = "serde")]
// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::time::Duration;

use vehicle_hal::driver::{CanDevicesConfig, EncoderBoardConfig, PcuConfig};
use vehicle_hal::emulator::ControllerConfig;
use vehicle_hal::sim::{SimulatedVehicle, SimulatedVehicleConfig, VehicleParams};

fn round_trip<T>(value: &T) -> T
where
    T: serde::Serialize + serde::de::DeserializeOwned,
{
    serde_json::from_str(&serde_json::to_string(value).unwrap()).unwrap()
}

#[test]
fn every_default_config_round_trips() {
    assert_eq!(round_trip(&PcuConfig::default()), PcuConfig::default());
    assert_eq!(
        round_trip(&EncoderBoardConfig::default()),
        EncoderBoardConfig::default()
    );
    assert_eq!(
        round_trip(&CanDevicesConfig::default()),
        CanDevicesConfig::default()
    );
    assert_eq!(
        round_trip(&ControllerConfig::default()),
        ControllerConfig::default()
    );
    assert_eq!(
        round_trip(&VehicleParams::default()),
        VehicleParams::default()
    );
    // serde_json parses the last digit of some floats one ulp off: the IMU figures within 1e-15.
    let (d, r) = (
        SimulatedVehicleConfig::default(),
        round_trip(&SimulatedVehicleConfig::default()),
    );
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-15 * b.abs();
    assert!(close(
        r.imu.accel_bias_instability,
        d.imu.accel_bias_instability
    ));
    assert!((0..3).all(|i| close(r.imu.accel_noise_density[i], d.imu.accel_noise_density[i])));
    assert!((0..3).all(|i| close(r.imu.gyro_noise_density[i], d.imu.gyro_noise_density[i])));
    assert_eq!(SimulatedVehicleConfig { imu: d.imu, ..r }, d);
}

#[test]
fn intervals_are_seconds_and_a_partial_file_fills_in_the_defaults() {
    let c: PcuConfig =
        serde_json::from_str(r#"{"heartbeat_period": 0.05, "reopen_after": null}"#).unwrap();
    assert_eq!(c.heartbeat_period, Duration::from_millis(50));
    assert_eq!(c.reopen_after, None);
    assert_eq!(c.link_timeout, PcuConfig::default().link_timeout);
    let json = serde_json::to_value(PcuConfig::default()).unwrap();
    assert_eq!(json["heartbeat_period"], 0.1);
    assert_eq!(json["limits"]["max_steering_angle"], 0.6);
}

#[test]
fn bad_values_and_unknown_fields_are_refused_by_name() {
    let err = |text: &str| {
        serde_json::from_str::<PcuConfig>(text)
            .unwrap_err()
            .to_string()
    };
    let e = err(r#"{"heartbeat_period": -1.0}"#);
    assert!(e.contains("-1 s"), "{e}");
    let e = err(r#"{"heartbeat": 0.1}"#);
    assert!(e.contains("heartbeat"), "{e}");
    let e = serde_json::from_str::<CanDevicesConfig>(
        r#"{"map": {"asm_status": {"id": {"standard": 4096}, "dlc": 3,
            "value": {"start": 0, "width": "U16", "order": "LittleEndian", "scale": 0.001,
                      "offset": 0.0, "min": 0.0, "max": 1.0},
            "flags": {"start": 2, "width": "U8", "order": "LittleEndian", "scale": 1.0,
                      "offset": 0.0, "min": 0.0, "max": 255.0}}}}"#,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("0x1000") && e.contains("11 bits"), "{e}");
    // A value only the constructor can judge is refused there, naming it.
    let c: SimulatedVehicleConfig = serde_json::from_str(r#"{"imu_rate": -100.0}"#).unwrap();
    let e = SimulatedVehicle::new(VehicleParams::default(), c)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("imu_rate"), "{e}");
}
