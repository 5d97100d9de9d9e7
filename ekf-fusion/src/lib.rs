//! A 15-state omnidirectional extended Kalman filter fusing odometry, pose, twist, acceleration
//! and IMU measurements: ROS robot_localization's `ekf_localization_node` as a library, without
//! ROS, with its known defects fixed, and checked against robot_localization's own test runs.
//!
//! * **State** ([`state`]): `x y z roll pitch yaw` in the world frame (`odom` or `map`, REP-105),
//!   `vx vy vz vroll vpitch vyaw` and `ax ay az` in `base_link`. SI units, radians.
//! * **Model** ([`model`]): robot_localization's omnidirectional constant-acceleration model with
//!   its analytic Jacobian; `P ← J P Jᵀ + Q·Δt` ([`ProcessNoise`], optionally scaled with speed).
//! * **Filter** ([`Ekf`], behind the [`Filter`] trait): correction of any subset of the state in
//!   the Cholesky form `P − M Mᵀ` (the Joseph form where a variance shrinks below 10⁻⁶ of its
//!   prior), angle innovations wrapped, Mahalanobis gate, NaN/inf components dropped and
//!   reported, variances floored and reported, and any step that would make the estimate
//!   non-finite or its covariance indefinite refused, leaving the filter as it was. Fixed-size
//!   matrices; nothing allocates in predict or correct.
//! * **Sensors** ([`sensor`]): odometry, pose, twist, acceleration and IMU inputs with
//!   robot_localization's 15-flag configuration in the sensor's frame, static mounts with lever
//!   arms ([`frames`]), differential mode with the corrected covariance `(C₁ + C₂)/Δt²`,
//!   relative mode, `two_d_mode`, and gravity removed in the IMU frame before the mount rotation.
//! * **Estimator** ([`Estimator`]): timestamp order, lagged-data smoothing by roll-back and replay
//!   or typed rejection ([`LateMeasurements`]), control input ([`ControlConfig`]), prediction to
//!   any time, sensor timeouts, and the estimate as an isometry with twist and covariances
//!   ([`Estimate`]).
//! * **Configuration**: the [`EstimatorConfig`] builder, or [`yaml::from_ros_yaml`] for an
//!   existing robot_localization `ekf.yaml`; readers for recorded runs in [`recording`].
//!
//! # Example
//!
//! Wheel odometry giving forward speed and yaw rate, fused at 50 Hz:
//!
//! ```
//! use ekf_fusion::nalgebra::{Matrix6, Vector3};
//! use ekf_fusion::state::{StateIndex as S, StateMask};
//! use ekf_fusion::{Estimator, EstimatorConfig, Input, SensorConfig, SensorKind, TwistData};
//!
//! let wheels = SensorConfig::new("odom0", SensorKind::Twist)
//!     .with_flags(StateMask::of(&[S::Vx, S::Vy, S::Vyaw]));
//! let config = EstimatorConfig::default().with_two_d_mode(true).with_sensor(wheels);
//! let mut est = Estimator::new(config)?;
//! let odom = est.sensor_id("odom0").expect("configured above");
//! for k in 0..50 {
//!     let twist = TwistData {
//!         linear: Vector3::new(1.0, 0.0, 0.0),  // m/s, in base_link
//!         angular: Vector3::new(0.0, 0.0, 0.0), // rad/s
//!         covariance: Matrix6::identity() * 1e-4,
//!     };
//!     let report = est.process(odom, k as f64 * 0.02, &Input::Twist(twist))?;
//!     assert_eq!(report.fused(), 1);
//! }
//! // One second after the first message the vehicle has driven 1 m forward.
//! let estimate = est.predict_to(1.0)?;
//! assert!((estimate.position().x - 1.0).abs() < 1e-9);
//! assert!(estimate.pose_covariance()[(0, 0)] > 0.0);
//! # Ok::<(), ekf_fusion::Error>(())
//! ```
//!
//! The same filter from a robot_localization parameter file:
//!
//! ```
//! let text = r#"
//! ekf_filter_node:
//!   ros__parameters:
//!     frequency: 50.0
//!     two_d_mode: true
//!     odom0: /wheel/odometry
//!     odom0_config: [false, false, false,  false, false, false,
//!                    true,  true,  false,  false, false, true,
//!                    false, false, false]
//!     odom0_queue_size: 10
//!     odom0_twist_rejection_threshold: 5.0
//! "#;
//! let loaded = ekf_fusion::yaml::from_ros_yaml(text, None)?;
//! assert_eq!(loaded.node, "ekf_filter_node");
//! assert!(loaded.warnings.is_empty());
//! let est = ekf_fusion::Estimator::new(loaded.config)?;
//! assert!(est.sensor_id("odom0").is_some());
//! # Ok::<(), ekf_fusion::Error>(())
//! ```
//!
//! The equations, frames and every difference from robot_localization are written up in the
//! repository's `docs/ekf-fusion.md`.
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod config;
pub mod control;
pub mod ekf;
pub mod error;
pub mod estimator;
pub mod filter;
pub mod frames;
pub mod health;
mod linalg;
pub mod measurement;
pub mod model;
pub mod output;
pub mod recording;
pub mod sensor;
pub mod state;
pub mod yaml;

/// The nalgebra this crate's types come from.
pub use nalgebra;

pub use config::{EstimatorConfig, HealthConfig, LateMeasurements, TimeGuard};
pub use control::{ControlConfig, VelocityCommand};
pub use ekf::Ekf;
pub use error::{Error, Result};
pub use estimator::{Estimator, PartResult, Report, SensorId};
pub use filter::{Correction, Filter, Outcome, ProcessNoise};
pub use frames::{Frames, StaticTransform, map_to_odom};
pub use health::{Health, SensorHealth};
pub use measurement::{Measurement, MeasurementKind};
pub use output::Estimate;
pub use sensor::{
    AccelerationData, ImuData, Input, OrientationMount, Plausibility, PoseData, SensorConfig,
    SensorKind, TwistData,
};
pub use state::{StateIndex, StateMask, StateMatrix, StateVector};

/// The README's examples, compiled (and run where they can be) as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
