//! The `serde` feature: configurations from files, validated as they are read.
#![cfg(feature = "serde")]
// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use wheel_odom::{CounterWidth, Geometry, Odometer, OdometerConfig};

#[test]
fn the_default_config_round_trips_and_a_partial_file_fills_in_the_defaults() {
    let c = OdometerConfig::<f64>::default();
    let text = serde_json::to_string(&c).unwrap();
    assert_eq!(serde_json::from_str::<OdometerConfig>(&text).unwrap(), c);

    let c: OdometerConfig =
        serde_json::from_str(r#"{"geometry": {"track_width": 1.2}, "counter": 16}"#).unwrap();
    assert_eq!(c.geometry.track_width(), 1.2);
    assert_eq!(
        c.geometry.left_radius(),
        Geometry::<f64>::paper_vehicle().left_radius()
    );
    assert_eq!(c.counter, CounterWidth::BITS_16);
    assert_eq!(
        c.velocity_window,
        OdometerConfig::<f64>::default().velocity_window
    );
    assert!(Odometer::new(c).is_ok());
}

#[test]
fn unknown_fields_and_bad_values_are_refused_by_name() {
    let err = |text: &str| {
        serde_json::from_str::<OdometerConfig>(text)
            .unwrap_err()
            .to_string()
    };
    let e = err(r#"{"geometri": {}}"#);
    assert!(e.contains("geometri"), "{e}");
    let e = err(r#"{"geometry": {"left_radius": -0.27}}"#);
    assert!(e.contains("left_radius") && e.contains("-0.27"), "{e}");
    let e = err(r#"{"error_model": {"left_scale_std": -1.0}}"#);
    assert!(e.contains("left_scale_std"), "{e}");
    let e = err(r#"{"counter": 1}"#);
    assert!(e.contains("counter width 1"), "{e}");
    // A value only the odometer can judge is refused when the odometer is built.
    let c: OdometerConfig = serde_json::from_str(r#"{"velocity_window": -1.0}"#).unwrap();
    assert!(Odometer::new(c).is_err());
}
