//! Camera models behind the [`CameraModel`] trait, a calibrated [`StereoRig`], and a loader for
//! EuRoC's `sensor.yaml` calibration files.
//!
//! Frames: the camera frame has `z` along the optical axis, `x` to the right of the image and
//! `y` down it (the computer-vision convention used by every calibration tool); pixels are
//! `(u, v)` = (column, row) with the centre of the top-left pixel at `(0, 0)`. Lengths in metres.

mod distortion;
mod euroc;
mod pinhole;
mod stereo;

pub use distortion::{Distortion, Equidistant, RadialTangential};
pub use euroc::{EurocCamera, load_euroc_camera, parse_euroc_camera};
pub use pinhole::{Camera, Intrinsics, PinholeCamera};
pub use stereo::StereoRig;

use crate::error::CameraError;
use nalgebra::{Matrix2, Matrix2x3, Unit, Vector2, Vector3};

/// Points closer to the image plane than this (metres along `z`) have no projection.
pub const MIN_DEPTH: f64 = 1e-9;

/// A central camera: projection of 3-D points in the camera frame to pixels and back.
///
/// Implementors provide the map between normalised coordinates `(X/Z, Y/Z)` and pixels
/// (distortion + intrinsics) and its inverse; projection, unprojection and their Jacobians follow.
pub trait CameraModel {
    /// Image size `(width, height)` in pixels.
    fn resolution(&self) -> (u32, u32);

    /// Pixel of the undistorted normalised point `xn` (distortion, then intrinsics).
    fn normalized_to_pixel(&self, xn: &Vector2<f64>) -> Vector2<f64>;

    /// Pixel of `xn` and the Jacobian `∂pixel/∂xn` (2×2).
    fn normalized_to_pixel_with_jacobian(&self, xn: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>);

    /// Undistorted normalised point of a pixel (inverse intrinsics, then iterative undistortion).
    ///
    /// # Errors
    /// [`CameraError::NonFinite`] for NaN/inf input, [`CameraError::NoConvergence`] or
    /// [`CameraError::OutsideValidRegion`] where the distortion cannot be inverted.
    fn pixel_to_normalized(&self, px: &Vector2<f64>) -> Result<Vector2<f64>, CameraError>;

    /// Undistorted normalised point of a pixel and the Jacobian `∂xn/∂pixel` (2×2), the inverse
    /// of the forward Jacobian at the solution.
    ///
    /// # Errors
    /// As [`CameraModel::pixel_to_normalized`].
    fn pixel_to_normalized_with_jacobian(
        &self,
        px: &Vector2<f64>,
    ) -> Result<(Vector2<f64>, Matrix2<f64>), CameraError> {
        let xn = self.pixel_to_normalized(px)?;
        let (_, jac) = self.normalized_to_pixel_with_jacobian(&xn);
        let inv = jac
            .try_inverse()
            .ok_or(CameraError::OutsideValidRegion { u: px.x, v: px.y })?;
        Ok((xn, inv))
    }

    /// Pixel of the 3-D point `p_c` (camera frame, metres).
    ///
    /// # Errors
    /// [`CameraError::NonFinite`] for a non-finite point or when the distortion overflows (a
    /// point almost in the image plane), [`CameraError::BehindCamera`] when `z ≤ MIN_DEPTH`.
    fn project(&self, p_c: &Vector3<f64>) -> Result<Vector2<f64>, CameraError> {
        let xn = normalize(p_c)?;
        finite(self.normalized_to_pixel(&xn))
    }

    /// Pixel of `p_c` and the Jacobian `∂pixel/∂p_c` (2×3).
    ///
    /// # Errors
    /// As [`CameraModel::project`].
    fn project_with_jacobian(
        &self,
        p_c: &Vector3<f64>,
    ) -> Result<(Vector2<f64>, Matrix2x3<f64>), CameraError> {
        let xn = normalize(p_c)?;
        let (px, j_px_xn) = self.normalized_to_pixel_with_jacobian(&xn);
        let inv_z = 1.0 / p_c.z;
        // ∂(X/Z, Y/Z)/∂(X, Y, Z)
        let j_xn_p = Matrix2x3::new(inv_z, 0.0, -xn.x * inv_z, 0.0, inv_z, -xn.y * inv_z);
        let jac = j_px_xn * j_xn_p;
        if !jac.iter().all(|v| v.is_finite()) {
            return Err(CameraError::NonFinite { what: "projection" });
        }
        Ok((finite(px)?, jac))
    }

    /// Unit bearing vector (camera frame) of a pixel.
    ///
    /// # Errors
    /// As [`CameraModel::pixel_to_normalized`].
    fn unproject(&self, px: &Vector2<f64>) -> Result<Unit<Vector3<f64>>, CameraError> {
        let xn = self.pixel_to_normalized(px)?;
        Ok(Unit::new_normalize(Vector3::new(xn.x, xn.y, 1.0)))
    }

    /// Whether the pixel lies inside the image, `0 ≤ u ≤ width − 1` and `0 ≤ v ≤ height − 1`.
    fn contains(&self, px: &Vector2<f64>) -> bool {
        let (w, h) = self.resolution();
        px.x >= 0.0 && px.y >= 0.0 && px.x <= f64::from(w) - 1.0 && px.y <= f64::from(h) - 1.0
    }
}

/// A pixel, or [`CameraError::NonFinite`] when the model overflowed (points at grazing angles).
fn finite(px: Vector2<f64>) -> Result<Vector2<f64>, CameraError> {
    if px.x.is_finite() && px.y.is_finite() {
        Ok(px)
    } else {
        Err(CameraError::NonFinite { what: "projection" })
    }
}

/// `(X/Z, Y/Z)` of a point in front of the camera.
fn normalize(p_c: &Vector3<f64>) -> Result<Vector2<f64>, CameraError> {
    if !p_c.iter().all(|c| c.is_finite()) {
        return Err(CameraError::NonFinite { what: "3-D point" });
    }
    if p_c.z <= MIN_DEPTH {
        return Err(CameraError::BehindCamera { z: p_c.z });
    }
    Ok(Vector2::new(p_c.x / p_c.z, p_c.y / p_c.z))
}
