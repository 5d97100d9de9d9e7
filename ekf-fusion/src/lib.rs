//! A 15-state omnidirectional extended Kalman filter fusing odometry, pose, twist, acceleration
//! and IMU measurements: robot_localization's `ekf_localization_node` as a library, without ROS,
//! with its known defects fixed.
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod config;
pub mod control;
pub mod ekf;
pub mod error;
pub mod estimator;
pub mod filter;
pub mod frames;
mod linalg;
pub mod measurement;
pub mod model;
pub mod output;
pub mod recording;
pub mod sensor;
pub mod state;
pub mod yaml;

pub use config::{EstimatorConfig, LateMeasurements};
pub use control::{Command, ControlConfig};
pub use ekf::Ekf;
pub use error::{Error, Result};
pub use estimator::{Estimator, PartResult, Report, SensorId};
pub use filter::{Correction, Filter, Outcome, ProcessNoise};
pub use frames::{Frames, StaticTransform, map_to_odom};
pub use measurement::{Measurement, MeasurementKind};
pub use output::Estimate;
pub use sensor::{AccelerationData, ImuData, Input, PoseData, SensorConfig, SensorKind, TwistData};
pub use state::{StateIndex, StateMask, StateMatrix, StateVector};
