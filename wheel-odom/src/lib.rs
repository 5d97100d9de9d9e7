//! Differential-arc wheel odometry from two incremental encoders.
//!
//! `wheel-odom` turns the cumulative counts of two wheel encoders on one axle into a planar
//! pose, a speed and yaw rate, and their covariances, in the form a fusion filter consumes
//! directly. It implements eqs. (23)–(33) of Barzegar et al. (2021) with eq. (30)'s sign
//! corrected, in the singularity-free chord form that is exact for constant-curvature motion.
//!
//! * [`Geometry`]: wheel radii, track width, encoder resolution and gear ratio, validated from
//!   a [`GeometryParams`] by name; [`Geometry::paper_vehicle`] is the paper's car.
//! * [`CounterWidth`]: counter wraparound of any width from 2 to 64 bits.
//! * [`Odometer`]: validates each [`TickSample`] (time going backwards, conflicting repeats,
//!   implausible jumps, out-of-range counts are typed [`Error`]s that leave the state
//!   untouched) and integrates it.
//! * [`ErrorModel`]: per-wheel random and systematic error, propagated to the pose covariance.
//! * [`Odometry6`]: pose and twist with 6×6 covariances, unobserved axes flagged.
//!
//! Frames and units follow REP-103/105: the pose is in the odometry frame, x forward and y left
//! of the starting pose, yaw counter-clockwise in radians; SI units; timestamps in seconds as
//! `f64`. The equations, with their derivation, are in `docs/wheel-odom.md`.
//!
//! # Example
//!
//! A quarter circle to the left: the right wheel rolls further than the left one.
//!
//! ```
//! use wheel_odom::{Odometer, OdometerConfig, TickSample};
//!
//! # fn main() -> Result<(), wheel_odom::Error> {
//! let mut odom: Odometer = Odometer::new(OdometerConfig::default())?;
//! odom.update(TickSample::new(0.0, 0, 0))?; // the first reading is the reference
//!
//! // Every 20 ms: 2 ticks left, 3 ticks right; R_c = (W/2)(3+2)/(3−2) = 2.4375 m.
//! let (mut l, mut r, mut t) = (0, 0, 0.0);
//! for _ in 0..90 {
//!     l += 2;
//!     r += 3;
//!     t += 0.02;
//!     odom.update(TickSample::new(t, l, r))?;
//! }
//! let pose = odom.pose();
//! // 90 ticks of difference turn the car by 90 · 2π·0.27/100/0.975 = 1.566 rad.
//! let yaw = 90.0 * 2.0 * std::f64::consts::PI * 0.27 / 100.0 / 0.975;
//! let radius = 0.975 / 2.0 * 5.0;
//! assert!((pose.x - radius * yaw.sin()).abs() < 1e-12);
//! assert!((pose.y - radius * (1.0 - yaw.cos())).abs() < 1e-12);
//!
//! // Bad data is refused and changes nothing.
//! assert!(odom.update(TickSample::new(0.1, l, r)).is_err()); // time went backwards
//! assert_eq!(odom.pose(), pose);
//!
//! // Speed over the 0.25 s window: 2.5 ticks of 1.696 cm per 20 ms = 2.12 m/s.
//! let twist = odom.twist();
//! let tick = 2.0 * std::f64::consts::PI * 0.27 / 100.0;
//! assert!((twist.v - 2.5 * tick / 0.02).abs() < 1e-9);
//! assert!((twist.omega - tick / 0.975 / 0.02).abs() < 1e-9);
//! # Ok(())
//! # }
//! ```
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod arc;
mod counter;
mod error;
mod error_model;
mod geometry;
mod odometer;
mod pose;
mod scalar;
mod velocity;

/// The nalgebra this crate was built with (its covariances are `nalgebra::Matrix3`/`Matrix6`).
pub use nalgebra;

pub use counter::CounterWidth;
pub use error::{Error, Result, Wheel};
pub use error_model::{ErrorModel, ErrorModelParams};
pub use geometry::{Geometry, GeometryParams};
pub use odometer::{Odometer, OdometerConfig, TickSample, Update};
pub use pose::{Odometry6, Pose2, Twist2, UNOBSERVED_VARIANCE, wrap_angle};

/// The README's examples, compiled (and run where they can be) as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
