//! A calibrated stereo rig and its epipolar geometry.

use super::CameraModel;
use crate::error::CameraError;
use nalgebra::{Isometry3, Matrix2, Matrix3, Vector2, Vector3};

/// Two cameras and the rigid transform between them.
///
/// `t_c1_c0` maps a point from the cam0 frame into the cam1 frame: `p_c1 = R p_c0 + t`
/// (Kalibr's `T_cn_cnm1`). The essential matrix is `E = [t]× R`, so that `x1ᵀ E x0 = 0` for the
/// homogeneous undistorted normalised points `x0 = (u0, v0, 1)` and `x1 = (u1, v1, 1)`.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoRig<C0, C1> {
    /// The reference (left) camera.
    pub cam0: C0,
    /// The second (right) camera.
    pub cam1: C1,
    t_c1_c0: Isometry3<f64>,
    essential: Matrix3<f64>,
}

impl<C0: CameraModel, C1: CameraModel> StereoRig<C0, C1> {
    /// A rig from two cameras and the transform `t_c1_c0` (cam0 frame → cam1 frame).
    ///
    /// # Errors
    /// [`CameraError::NonFinite`] for a non-finite transform,
    /// [`CameraError::InvalidParameter`] for a baseline shorter than 1 mm.
    pub fn new(cam0: C0, cam1: C1, t_c1_c0: Isometry3<f64>) -> Result<Self, CameraError> {
        let t = t_c1_c0.translation.vector;
        let q = t_c1_c0.rotation.coords;
        if !(t.iter().all(|v| v.is_finite()) && q.iter().all(|v| v.is_finite())) {
            return Err(CameraError::NonFinite {
                what: "stereo extrinsics",
            });
        }
        let baseline = t.norm();
        if baseline < 1e-3 {
            return Err(CameraError::InvalidParameter {
                name: "baseline",
                value: baseline,
                reason: "a stereo rig needs a baseline of at least 1 mm",
            });
        }
        let essential = t.cross_matrix() * t_c1_c0.rotation.to_rotation_matrix().matrix();
        Ok(Self {
            cam0,
            cam1,
            t_c1_c0,
            essential,
        })
    }

    /// The transform from the cam0 frame to the cam1 frame.
    pub fn t_c1_c0(&self) -> &Isometry3<f64> {
        &self.t_c1_c0
    }

    /// Distance between the two optical centres, metres.
    pub fn baseline(&self) -> f64 {
        self.t_c1_c0.translation.vector.norm()
    }

    /// The essential matrix `E = [t]× R`.
    pub fn essential(&self) -> &Matrix3<f64> {
        &self.essential
    }

    /// Distance of the cam1 normalised point `xn1` from the epipolar line `E x0` of the cam0
    /// normalised point `xn0`, in normalised units of cam1 (multiply by cam1's focal length for
    /// approximate pixels): `|x1ᵀ E x0| / ‖(E x0)₁,₂‖`.
    pub fn epipolar_distance(&self, xn0: &Vector2<f64>, xn1: &Vector2<f64>) -> f64 {
        let line = self.essential * Vector3::new(xn0.x, xn0.y, 1.0);
        let num = (line.x * xn1.x + line.y * xn1.y + line.z).abs();
        num / line.xy().norm().max(f64::MIN_POSITIVE)
    }

    /// Epipolar distance of a pixel match `(px0, px1)`, undistorting both pixels first; in cam1
    /// normalised units.
    ///
    /// # Errors
    /// As [`CameraModel::pixel_to_normalized`].
    pub fn epipolar_distance_px(
        &self,
        px0: &Vector2<f64>,
        px1: &Vector2<f64>,
    ) -> Result<f64, CameraError> {
        let xn0 = self.cam0.pixel_to_normalized(px0)?;
        let xn1 = self.cam1.pixel_to_normalized(px1)?;
        Ok(self.epipolar_distance(&xn0, &xn1))
    }

    /// Where a cam0 pixel appears in cam1 if the point is infinitely far: undistort, rotate by
    /// `R`, project with cam1. This is the seed of stereo matching.
    ///
    /// # Errors
    /// As [`CameraModel::pixel_to_normalized`] and [`CameraModel::project`] (a direction that
    /// points behind cam1).
    pub fn predict_at_infinity(&self, px0: &Vector2<f64>) -> Result<Vector2<f64>, CameraError> {
        let xn0 = self.cam0.pixel_to_normalized(px0)?;
        let dir = self.t_c1_c0.rotation * Vector3::new(xn0.x, xn0.y, 1.0);
        self.cam1.project(&dir)
    }

    /// The 3-D point (cam0 frame, metres) of a match given in undistorted normalised coordinates,
    /// by least squares on the two rays: `λ0 R x0 − λ1 x1 = −t`.
    ///
    /// # Errors
    /// [`CameraError::NonFinite`] for non-finite input, [`CameraError::NoTriangulation`] when the
    /// rays are parallel or meet behind a camera.
    pub fn triangulate(
        &self,
        xn0: &Vector2<f64>,
        xn1: &Vector2<f64>,
    ) -> Result<Vector3<f64>, CameraError> {
        if !(xn0.iter().chain(xn1.iter()).all(|v| v.is_finite())) {
            return Err(CameraError::NonFinite {
                what: "stereo match",
            });
        }
        let a0 = self.t_c1_c0.rotation * Vector3::new(xn0.x, xn0.y, 1.0);
        let a1 = -Vector3::new(xn1.x, xn1.y, 1.0);
        let b = -self.t_c1_c0.translation.vector;
        let ata = Matrix2::new(a0.dot(&a0), a0.dot(&a1), a1.dot(&a0), a1.dot(&a1));
        let atb = Vector2::new(a0.dot(&b), a1.dot(&b));
        // Parallel rays make AᵀA singular; compare its determinant with its scale.
        let det = ata.determinant();
        if det.abs() <= 1e-12 * ata.m11 * ata.m22 {
            return Err(CameraError::NoTriangulation {
                depth0: f64::NAN,
                depth1: f64::NAN,
            });
        }
        let lambda =
            ata.try_inverse()
                .map(|inv| inv * atb)
                .ok_or(CameraError::NoTriangulation {
                    depth0: f64::NAN,
                    depth1: f64::NAN,
                })?;
        if !(lambda.x > 0.0 && lambda.y > 0.0) {
            return Err(CameraError::NoTriangulation {
                depth0: lambda.x,
                depth1: lambda.y,
            });
        }
        Ok(Vector3::new(xn0.x, xn0.y, 1.0) * lambda.x)
    }
}
