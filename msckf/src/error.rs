//! Error types of the crate, one enum per concern.

use thiserror::Error;

/// Errors of the camera models and the stereo rig.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[non_exhaustive]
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
#[non_exhaustive]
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
#[non_exhaustive]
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
    /// A per-cell room list whose length is not the selector's number of cells.
    #[error("{got} room entries for a selection grid of {cells} cells")]
    RoomMismatch {
        /// Entries given.
        got: usize,
        /// Cells of the grid.
        cells: usize,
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

/// Errors of the MSCKF filter ([`crate::filter::Msckf`]) and its configuration.
///
/// Every rejected input leaves the filter state unchanged.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum FilterError {
    /// An input value (IMU reading, timestamp, initial state) is NaN or infinite.
    #[error("{what} is not finite")]
    NonFinite {
        /// Which input was not finite.
        what: &'static str,
    },
    /// An IMU sample is not later than the previous one.
    #[error("IMU sample at t = {got} s is not after the previous one at t = {previous} s")]
    ImuOutOfOrder {
        /// Timestamp of the previous accepted sample, seconds.
        previous: f64,
        /// Timestamp of the rejected sample, seconds.
        got: f64,
    },
    /// A frame is not later than the previous frame (or than the state time).
    #[error("frame at t = {got} s is not after the filter time t = {previous} s")]
    FrameOutOfOrder {
        /// The filter's current time, seconds.
        previous: f64,
        /// Timestamp of the rejected frame, seconds.
        got: f64,
    },
    /// The IMU buffer is full (frames stopped arriving while IMU samples kept coming).
    #[error("IMU buffer full ({capacity} samples); process a frame or call `propagate_buffered`")]
    ImuBufferFull {
        /// Buffer capacity, samples.
        capacity: usize,
    },
    /// Static initialisation failed because the IMU was not still.
    #[error(
        "IMU not static during initialisation: accel std {accel_std} m/s², gyro std {gyro_std} rad/s"
    )]
    NotStatic {
        /// Standard deviation of the accelerometer over the window (norm of per-axis std), m/s².
        accel_std: f64,
        /// Standard deviation of the gyroscope over the window (norm of per-axis std), rad/s.
        gyro_std: f64,
    },
    /// Static initialisation needs more data.
    #[error("static initialisation needs {needed} s of IMU data, got {got} s")]
    NotEnoughImuData {
        /// Window duration required, seconds.
        needed: f64,
        /// Duration given, seconds.
        got: f64,
    },
    /// The filter has not been initialised yet.
    #[error("the filter is not initialised")]
    NotInitialized,
    /// A configuration value is invalid.
    #[error("invalid filter parameter {name} = {value}: {reason}")]
    InvalidConfig {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A YAML configuration could not be read.
    #[error("filter configuration: {0}")]
    Yaml(String),
    /// The update produced a non-finite state or covariance and was discarded.
    #[error("update discarded: it would make the {what} non-finite")]
    NonFiniteUpdate {
        /// State part that would have become non-finite.
        what: &'static str,
    },
    /// An IMU sample or a frame comes more than
    /// [`max_imu_gap`](crate::filter::MsckfConfig::max_imu_gap) after the latest IMU data:
    /// bridging the gap would integrate motion nobody measured. The input is refused and the
    /// state is unchanged; the filter stays refused until it is re-initialised
    /// ([`Msckf::initialize`](crate::filter::Msckf::initialize), `docs/msckf.md`, IMU gaps).
    #[error(
        "{what} at t = {got} s is {gap} s after the latest IMU data at t = {previous} s, more than max_imu_gap = {limit} s"
    )]
    ImuGap {
        /// What was refused: `"IMU sample"` or `"frame"`.
        what: &'static str,
        /// Time of the latest IMU sample (or the state time when there is none), s.
        previous: f64,
        /// Timestamp of the refused input, s.
        got: f64,
        /// `got − previous`, s.
        gap: f64,
        /// The configured `max_imu_gap`, s.
        limit: f64,
    },
}

/// Errors of the simulator ([`crate::sim`]).
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum SimulationError {
    /// A parameter is invalid.
    #[error("invalid simulation parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A TUM trajectory line could not be parsed.
    #[error("TUM trajectory line {line}: {reason}")]
    BadTum {
        /// One-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A geometric input (a point, a size, a pose) is NaN or infinite.
    #[error("{what} is not finite")]
    NonFinite {
        /// Which input was not finite.
        what: &'static str,
    },
    /// Scene geometry that has no area or no direction (a zero-length wall, an empty box, a
    /// quad whose edges are not perpendicular).
    #[error("degenerate {what}: {reason}")]
    DegenerateGeometry {
        /// Which element.
        what: &'static str,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// An output image does not have the camera's size.
    #[error("image is {got_width}×{got_height} px but the camera is {width}×{height} px")]
    ImageSize {
        /// The camera's width.
        width: u32,
        /// The camera's height.
        height: u32,
        /// Width of the image given.
        got_width: u32,
        /// Height of the image given.
        got_height: u32,
    },
    /// A frame time is not finite or not after the previous one.
    #[error("frame time {got} s is not finite or not after the previous frame at {previous} s")]
    Timestamp {
        /// The time given, s.
        got: f64,
        /// The previous frame's time, s.
        previous: f64,
    },
    /// A camera model rejected a set-up computation (e.g. it cannot unproject its own
    /// principal point).
    #[error("camera: {0}")]
    Camera(#[from] CameraError),
}

/// Any error of the crate: each concern's error converts into it with `?`, so an application
/// that calls several parts of the crate can return one type.
///
/// ```
/// fn run() -> msckf::Result<()> {
///     let _k = msckf::Intrinsics::new(458.654, 457.296, 367.215, 248.375)?; // CameraError
///     let _f = msckf::Msckf::new(msckf::MsckfConfig::default())?; // FilterError
///     Ok(())
/// }
/// run()?;
/// # Ok::<(), msckf::Error>(())
/// ```
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum Error {
    /// A camera model or the stereo rig ([`CameraError`]).
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// A calibration file ([`CalibrationError`]).
    #[error(transparent)]
    Calibration(#[from] CalibrationError),
    /// An image kernel or a front-end stage ([`ImageError`]).
    #[error(transparent)]
    Image(#[from] ImageError),
    /// The stereo front end ([`crate::frontend::FrontEndError`]).
    #[error(transparent)]
    FrontEnd(#[from] crate::frontend::FrontEndError),
    /// The MSCKF and its configuration ([`FilterError`]).
    #[error(transparent)]
    Filter(#[from] FilterError),
    /// The simulator ([`SimulationError`]).
    #[error(transparent)]
    Simulation(#[from] SimulationError),
    /// Trajectory evaluation ([`crate::eval::EvalError`]).
    #[error(transparent)]
    Eval(#[from] crate::eval::EvalError),
    /// A EuRoC dataset folder ([`crate::dataset::DatasetError`]).
    #[error(transparent)]
    Dataset(#[from] crate::dataset::DatasetError),
    /// A CSV file ([`crate::rows::ReadError`]).
    #[error(transparent)]
    Rows(#[from] crate::rows::ReadError),
    /// A configuration file that is not YAML, or has an unknown section
    /// ([`crate::VioConfig::from_yaml_str`]).
    #[error("configuration: {0}")]
    Config(String),
}

/// `Result` with the crate's [`Error`](enum@Error).
pub type Result<T> = std::result::Result<T, Error>;
