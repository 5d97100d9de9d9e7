//! Sensors: their configuration, their inputs, and how an input becomes state-space
//! [`Measurement`](crate::Measurement)s (robot_localization's `preparePose`, `prepareTwist`, `prepareAcceleration`).
//!
//! Flags and covariances are given in the sensor's frame and rotated into the filter's frames:
//! a flag of the target frame is set when a set sensor flag feeds it (`|R_ij| ≥ 1e-6`), the
//! covariance becomes `R C Rᵀ`. A NaN or infinite input component makes only the target
//! components it feeds unusable; those are dropped and reported by the filter.
//!
//! - [`config`]: [`SensorConfig`], [`SensorKind`], [`Plausibility`], [`OrientationMount`];
//! - [`input`]: the message payloads [`Input`], [`PoseData`], [`TwistData`], [`ImuData`],
//!   [`AccelerationData`];
//! - `prepare`: the pipeline from a message to measurements (crate-internal);
//! - `rotation`: flag, vector and covariance rotations (crate-internal).

pub mod config;
pub mod input;
mod prepare;
mod rotation;

pub use config::{OrientationMount, Plausibility, SensorConfig, SensorKind};
pub use input::{AccelerationData, ImuData, Input, PoseData, TwistData};
pub(crate) use prepare::{Context, Prepared, Sensor};
