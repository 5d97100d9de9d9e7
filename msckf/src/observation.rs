//! What a front end hands to the filter: per-frame stereo observations of tracked features.
//!
//! The contract between the front end  and the filter is deliberately small
//! so either side can be replaced: a frame time and, per feature, a stable id and its undistorted
//! normalised coordinates in both cameras, `(u0, v0)` in cam0 and `(u1, v1)` in cam1
//! (`x/z, y/z` in each camera's own frame, computer-vision axes, no units).

/// One feature seen in both cameras of a stereo frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoObservation {
    /// Feature id, unique for the lifetime of the front end; the same id in two frames is the
    /// same landmark.
    pub id: u64,
    /// Undistorted normalised `x/z` in cam0.
    pub u0: f64,
    /// Undistorted normalised `y/z` in cam0.
    pub v0: f64,
    /// Undistorted normalised `x/z` in cam1.
    pub u1: f64,
    /// Undistorted normalised `y/z` in cam1.
    pub v1: f64,
}

impl StereoObservation {
    /// Whether all four coordinates are finite.
    pub fn is_finite(&self) -> bool {
        self.u0.is_finite() && self.v0.is_finite() && self.u1.is_finite() && self.v1.is_finite()
    }
}

/// All stereo observations of one frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FeatureFrame {
    /// Frame time, seconds, on the same clock as the IMU samples.
    pub stamp: f64,
    /// The observations, at most one per id.
    pub observations: Vec<StereoObservation>,
}
