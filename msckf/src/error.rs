//! Error types of the crate, one enum per concern.

use thiserror::Error;

/// Errors of the camera models and the stereo rig.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum CameraError {
    /// An input coordinate or a point was NaN or infinite.
    #[error("{what} is not finite")]
    NonFinite {
        /// Which input was not finite.
        what: &'static str,
    },
    /// A 3-D point is on or behind the image plane (`z ≤ min depth`), so it has no projection.
    #[error("point at depth z = {z} m is not in front of the camera")]
    BehindCamera {
        /// Depth of the point along the optical axis, metres.
        z: f64,
    },
    /// Iterative undistortion did not converge for this pixel.
    #[error("undistortion of pixel ({u}, {v}) did not converge in {iterations} iterations")]
    NoConvergence {
        /// Pixel column.
        u: f64,
        /// Pixel row.
        v: f64,
        /// Iterations spent.
        iterations: usize,
    },
    /// The pixel maps to a point where the distortion model folds over (its Jacobian is not
    /// positive definite), so it has no unique undistorted position.
    #[error("pixel ({u}, {v}) lies outside the region where the distortion model is invertible")]
    OutsideValidRegion {
        /// Pixel column.
        u: f64,
        /// Pixel row.
        v: f64,
    },
    /// A calibration parameter is invalid.
    #[error("invalid camera parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// The two rays of a stereo match do not intersect in front of both cameras.
    #[error("stereo rays do not meet in front of both cameras (depths {depth0} m and {depth1} m)")]
    NoTriangulation {
        /// Depth along the cam0 ray, metres (NaN when the rays are parallel).
        depth0: f64,
        /// Depth along the cam1 ray, metres (NaN when the rays are parallel).
        depth1: f64,
    },
}

/// Errors when loading a calibration file.
#[derive(Debug, Error)]
pub enum CalibrationError {
    /// The file could not be read.
    #[error("cannot read calibration file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The text is not valid YAML.
    #[error("calibration is not valid YAML: {0}")]
    Yaml(String),
    /// A required field is missing.
    #[error("calibration field `{0}` is missing")]
    MissingField(&'static str),
    /// A field is present but has the wrong type, length or value.
    #[error("calibration field `{field}` is invalid: {reason}")]
    BadField {
        /// The field.
        field: &'static str,
        /// Why it is rejected.
        reason: String,
    },
    /// The camera or distortion model is not supported.
    #[error("unsupported {field} `{value}` (supported: {supported})")]
    Unsupported {
        /// The field.
        field: &'static str,
        /// Its value in the file.
        value: String,
        /// What is supported.
        supported: &'static str,
    },
    /// The parameters were read but do not form a valid camera.
    #[error("invalid camera in calibration: {0}")]
    Camera(#[from] CameraError),
}

/// Errors of the image kernels (pyramid, corner detection).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ImageError {
    /// The image does not have the size the kernel was set up for.
    #[error(
        "image is {got_width}×{got_height} px but the kernel was set up for {width}×{height} px"
    )]
    SizeMismatch {
        /// Width the kernel was set up for.
        width: u32,
        /// Height the kernel was set up for.
        height: u32,
        /// Width of the image given.
        got_width: u32,
        /// Height of the image given.
        got_height: u32,
    },
    /// The requested size is unusable (zero, or too large for the kernel's 16-bit coordinates).
    #[error("invalid image size {width}×{height} px: {reason}")]
    InvalidSize {
        /// Requested width.
        width: u32,
        /// Requested height.
        height: u32,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A selection grid needs at least one row, column and feature per cell, and no more cells
    /// than pixels.
    #[error("invalid selection grid {rows}×{cols} with {per_cell} features per cell")]
    InvalidGrid {
        /// Rows requested.
        rows: u32,
        /// Columns requested.
        cols: u32,
        /// Features per cell requested.
        per_cell: u32,
    },
    /// More candidates than the selector was set up for.
    #[error("{got} candidates but the selector was set up for at most {capacity}")]
    TooManyCandidates {
        /// Candidates given.
        got: usize,
        /// Set-up capacity.
        capacity: usize,
    },
    /// A pyramid needs at least one level, and a tracker as many as its configuration uses.
    #[error(
        "a pyramid with {0} levels is not usable here (at least one, and as many as the tracker's max_level + 1)"
    )]
    InvalidLevels(usize),
    /// A tracker configuration is unusable.
    #[error("invalid tracker configuration: {reason}")]
    InvalidTrackerConfig {
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A stereo-matching configuration is unusable.
    #[error("invalid stereo configuration: {reason}")]
    InvalidStereoConfig {
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A RANSAC configuration is unusable.
    #[error("invalid RANSAC configuration: {reason}")]
    InvalidRansacConfig {
        /// Why it is rejected.
        reason: &'static str,
    },
    /// Two inputs that go together have different lengths.
    #[error("expected {expected} entries (one per point), got {got}")]
    LengthMismatch {
        /// Length required.
        expected: usize,
        /// Length given.
        got: usize,
    },
}
