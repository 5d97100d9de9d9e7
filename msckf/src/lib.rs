//! # msckf — stereo visual-inertial odometry: an MSCKF with OC-EKF and its visual front end
//!
//! The stereo multi-state-constraint Kalman filter of the paper (the S-MSCKF of Sun et al.),
//! from images and IMU samples to a pose, with every stage checked against OpenCV, closed
//! forms or real data:
//!
//! - [`camera`]: the [`CameraModel`] trait, pinhole cameras with
//!   [`RadialTangential`] or [`Equidistant`] distortion (project, iterative unproject, analytic
//!   Jacobians), a calibrated [`StereoRig`] with its epipolar geometry, and a loader for EuRoC's
//!   `sensor.yaml` ([`load_euroc_camera`]).
//! - [`frontend`]: the visual front end — the stereo [`FrontEnd`] with feature ids and tracks,
//!   producing [`FeatureFrame`]s of undistorted normalised `(u0, v0, u1, v1)` (the filter's
//!   input, [`observation`]), and its stages: [`frontend::pyramid`] (Gaussian pyramids with
//!   OpenCV's `pyrDown` arithmetic), [`frontend::fast`] (FAST-9 with OpenCV's score and 3×3
//!   non-maximum suppression: the same corner set as OpenCV's `FastFeatureDetector`),
//!   [`frontend::grid`] (grid selection of new features), [`frontend::klt`] (pyramidal
//!   Lucas–Kanade with a gyro-predicted position and deformation, photometric compensation and
//!   a forward–backward check), [`frontend::matching`] (stereo matching seeded at infinite
//!   depth with epipolar and depth checks) and [`frontend::ransac`] (gyro-aided two-point
//!   RANSAC).
//! - The estimator: [`filter`], the MSCKF ([`Msckf`]) with OC-EKF, static initialisation,
//!   zero-velocity updates and online reset, and its IMU samples ([`ImuSample`],
//!   [`filter::imu`]); [`vio`]: front end and filter wired together.
//! - Tooling: [`sim`], a seeded stereo-inertial simulator, a textured car-park scene built
//!   around any course, a fast stereo renderer through the camera models (for the image front
//!   end) and a streaming stereo observer (landmarks with noise, occlusion and tracks, for the
//!   filter); [`eval`]: ATE/RPE with Umeyama alignment; [`dataset`]: the EuRoC folder reader;
//!   [`rows`]: the one bad-row policy of their CSV readers.
//! - [`Error`]: every error of the crate converts into it (`?`); the per-concern errors are in
//!   [`error`] and beside their modules.
//!
//! Equations, parameters and the comparisons: `docs/msckf-frontend.md` (front end) and
//! `docs/msckf.md` (filter).
//!
//! ```
//! use msckf::{CameraModel, Intrinsics, PinholeCamera, RadialTangential};
//! use nalgebra::{Vector2, Vector3};
//!
//! // EuRoC cam0.
//! let k = Intrinsics::new(458.654, 457.296, 367.215, 248.375)?;
//! let d = RadialTangential::new(-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05)?;
//! let cam = PinholeCamera::new(k, d, 752, 480)?;
//! let px = cam.project(&Vector3::new(0.4, -0.3, 2.0))?;
//! let back = cam.pixel_to_normalized(&px)?;
//! assert!((back - Vector2::new(0.2, -0.15)).norm() < 1e-12);
//!
//! // FAST on a synthetic image: isolated bright dots on black are corners, scored by contrast.
//! let mut img = image::GrayImage::new(64, 48);
//! img.put_pixel(10, 12, image::Luma([200]));
//! img.put_pixel(40, 30, image::Luma([90]));
//! let mut fast = msckf::FastDetector::new(64, 48)?; // allocate once, reuse per frame
//! let corners = fast.detect(&img, &msckf::FastConfig { threshold: 20, nonmax_suppression: true })?;
//! let found: Vec<_> = corners.iter().map(|c| (c.x, c.y, c.score)).collect();
//! assert_eq!(found, [(10, 12, 199), (40, 30, 89)]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod camera;
pub mod dataset;
pub mod error;
pub mod eval;
pub mod filter;
pub mod frontend;
pub mod observation;
pub mod rows;
pub mod sim;
pub mod vio;
mod yaml;

/// The nalgebra this crate is built with: its vectors, poses and covariances are in every
/// signature, so depend on this one (`msckf::nalgebra`) to never pair two majors.
pub use nalgebra;

pub use camera::{
    Camera, CameraModel, Distortion, Equidistant, EurocCamera, Intrinsics, PinholeCamera,
    RadialTangential, StereoRig, load_euroc_camera, parse_euroc_camera,
};
pub use dataset::DatasetError;
pub use error::{
    CalibrationError, CameraError, Error, FilterError, ImageError, Result, SimulationError,
};
pub use eval::EvalError;
pub use filter::imu::ImuSample;
pub use filter::{Msckf, MsckfConfig, UpdateReport};
pub use frontend::fast::{Corner, FastConfig, FastDetector, Region};
pub use frontend::grid::{GridConfig, GridSelector};
pub use frontend::klt::{
    BackwardStart, FlowPyramid, KltConfig, KltTracker, Prediction, Track, TrackStatus,
    predict_from_rotation,
};
pub use frontend::matching::{MatchStatus, StereoConfig, StereoMatch, StereoMatcher};
pub use frontend::pyramid::Pyramid;
pub use frontend::ransac::{RansacConfig, TwoPointRansac};
pub use frontend::{Feature, FrameStats, FrontEnd, FrontEndConfig, FrontEndError};
pub use observation::{FeatureFrame, StereoObservation};
pub use rows::{BadRow, BadRowPolicy};
pub use vio::{Vio, VioConfig, VioReport, ZeroVelocityConfig};

/// The README's examples, compiled (and run where they can be) as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
