//! robot_localization's recorded runs (`tests/data/<run>`), read the same way by every test that
//! replays them.

// Each test binary uses the part it needs.
#![allow(dead_code)]

use ekf_fusion::recording::{Stream, read_csv};
use ekf_fusion::{EstimatorConfig, SensorKind};
use std::path::PathBuf;

/// The text of `tests/data/<run>/<file>`.
pub fn read(run: &str, file: &str) -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(run)
        .join(file);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The run's two sensors as the YAML names them: `odom0` from `odom_csv`, `imu0` from
/// `imu_data.csv`.
pub fn streams(run: &str, odom_csv: &str) -> Vec<Stream> {
    vec![
        Stream {
            sensor: "odom0".into(),
            records: read_csv(odom_csv, &read(run, odom_csv)).unwrap(),
        },
        Stream {
            sensor: "imu0".into(),
            records: read_csv("imu_data.csv", &read(run, "imu_data.csv")).unwrap(),
        },
    ]
}

/// The configured kind of each stream's sensor.
pub fn kinds(config: &EstimatorConfig, streams: &[Stream]) -> Vec<SensorKind> {
    streams
        .iter()
        .map(|s| {
            config
                .sensors
                .iter()
                .find(|c| c.name == s.sensor)
                .unwrap()
                .kind
        })
        .collect()
}
