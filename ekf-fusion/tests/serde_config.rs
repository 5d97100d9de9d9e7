//! The `serde` feature: every configuration type round-trips through a user's own TOML, and a
//! misspelt key is refused with its path. (Enabled for this crate's tests by its self
//! dev-dependency with `features = ["serde"]`.)

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use ekf_fusion::{Estimator, EstimatorConfig, SensorConfig, SensorKind, StateMask};

fn test2_config() -> EstimatorConfig {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/test2/ekf.yaml"
    ))
    .unwrap();
    ekf_fusion::yaml::from_ros_yaml(&text, None).unwrap().config
}

#[test]
fn the_test2_configuration_round_trips_through_toml_to_the_same_value() {
    let config = test2_config();
    let text = toml::to_string(&config).unwrap();
    let back: EstimatorConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, config);
    // And builds the same estimator.
    Estimator::new(back).unwrap();
}

#[test]
fn omitted_keys_take_the_documented_defaults() {
    let text = r#"
        frequency = 50.0
        sensor_timeout = 0.1
        [[sensors]]
        name = "odom0"
        kind = "odometry"
    "#;
    let c: EstimatorConfig = toml::from_str(text).unwrap();
    let d = EstimatorConfig::default();
    assert_eq!(c.frequency, 50.0);
    assert_eq!(c.process_noise, d.process_noise);
    assert_eq!(c.health, d.health);
    assert_eq!(c.time_guard, d.time_guard);
    // A sensor read from a file is what `SensorConfig::new` builds.
    assert_eq!(
        c.sensors,
        vec![SensorConfig::new("odom0", SensorKind::Odometry)]
    );
    assert_eq!(c.sensors[0].flags, StateMask::NONE);
    assert!(c.sensors[0].twist_threshold.is_infinite());
}

#[test]
fn a_misspelt_key_is_refused_with_its_path() {
    let text = r#"
        [[sensors]]
        name = "odom0"
        kind = "odometry"
        twist_treshold = 5.0
    "#;
    let de = toml::Deserializer::parse(text).unwrap();
    let err = serde_path_to_error::deserialize::<_, EstimatorConfig>(de).unwrap_err();
    assert_eq!(err.path().to_string(), "sensors[0].twist_treshold");
    assert!(
        err.inner()
            .to_string()
            .contains("unknown field `twist_treshold`"),
        "{err}"
    );
}

#[test]
fn a_deserialised_configuration_is_still_validated() {
    let text = r#"
        frequency = 50.0
        [[sensors]]
        name = "odom0"
        kind = "odometry"
        pose_threshold = -1.0
    "#;
    let c: EstimatorConfig = toml::from_str(text).unwrap();
    let err = Estimator::new(c).unwrap_err().to_string();
    assert!(err.contains("odom0"), "{err}");
}
