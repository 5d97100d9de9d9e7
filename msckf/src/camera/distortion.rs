//! Lens distortion models acting on normalised image coordinates.
//!
//! A distortion maps an ideal (undistorted) normalised point `x = (X/Z, Y/Z)` to the distorted
//! normalised point `x_d`; the intrinsics then map `x_d` to pixels. Equations and conventions are
//! in `docs/msckf-frontend.md` (they match OpenCV's `projectPoints` and `fisheye::projectPoints`,
//! and Kalibr's `radtan` and `equidistant`).

use crate::error::CameraError;
use nalgebra::{Matrix2, Vector2};

/// A lens distortion on the normalised image plane.
pub trait Distortion {
    /// Distorted normalised point `x_d = d(x)`.
    fn distort(&self, x: &Vector2<f64>) -> Vector2<f64>;
    /// `d(x)` and its Jacobian `∂x_d/∂x` (2×2).
    fn distort_with_jacobian(&self, x: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>);
}

/// Radial-tangential ("plumb bob", OpenCV's default, Kalibr's `radtan`) distortion with
/// coefficients `k1, k2, k3` (radial) and `p1, p2` (tangential):
///
/// `x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)`,
/// `y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y`, with `r² = x² + y²`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadialTangential {
    /// First radial coefficient.
    pub k1: f64,
    /// Second radial coefficient.
    pub k2: f64,
    /// First tangential coefficient.
    pub p1: f64,
    /// Second tangential coefficient.
    pub p2: f64,
    /// Third radial coefficient (0 for the 4-coefficient model EuRoC uses).
    pub k3: f64,
}

impl RadialTangential {
    /// The four-coefficient model `[k1, k2, p1, p2]` (EuRoC, Kalibr); `k3 = 0`.
    pub fn new(k1: f64, k2: f64, p1: f64, p2: f64) -> Result<Self, CameraError> {
        Self::with_k3(k1, k2, p1, p2, 0.0)
    }

    /// The five-coefficient model in OpenCV's order `[k1, k2, p1, p2, k3]`.
    pub fn with_k3(k1: f64, k2: f64, p1: f64, p2: f64, k3: f64) -> Result<Self, CameraError> {
        for (name, value) in [("k1", k1), ("k2", k2), ("p1", p1), ("p2", p2), ("k3", k3)] {
            if !value.is_finite() {
                return Err(CameraError::InvalidParameter {
                    name,
                    value,
                    reason: "distortion coefficients must be finite",
                });
            }
        }
        Ok(Self { k1, k2, p1, p2, k3 })
    }
}

impl Distortion for RadialTangential {
    fn distort(&self, x: &Vector2<f64>) -> Vector2<f64> {
        let (u, v) = (x.x, x.y);
        let r2 = u * u + v * v;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        Vector2::new(
            u * radial + 2.0 * self.p1 * u * v + self.p2 * (r2 + 2.0 * u * u),
            v * radial + self.p1 * (r2 + 2.0 * v * v) + 2.0 * self.p2 * u * v,
        )
    }

    fn distort_with_jacobian(&self, x: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let (u, v) = (x.x, x.y);
        let r2 = u * u + v * v;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // ∂radial/∂r² ; ∂radial/∂u = 2u·g, ∂radial/∂v = 2v·g.
        let g = self.k1 + r2 * (2.0 * self.k2 + 3.0 * self.k3 * r2);
        let cross = 2.0 * u * v * g + 2.0 * self.p1 * u + 2.0 * self.p2 * v;
        let jac = Matrix2::new(
            radial + 2.0 * u * u * g + 2.0 * self.p1 * v + 6.0 * self.p2 * u,
            cross,
            cross,
            radial + 2.0 * v * v * g + 6.0 * self.p1 * v + 2.0 * self.p2 * u,
        );
        (self.distort(x), jac)
    }
}

/// Equidistant fisheye distortion (Kannala–Brandt with four coefficients; OpenCV's `fisheye`,
/// Kalibr's `equidistant`): with `r = ‖x‖` and `θ = atan r`,
/// `θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)` and `x_d = (θ_d / r) x`.
///
/// Points are given on the normalised plane, so the model covers fields of view below 180°.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Equidistant {
    /// Coefficients `[k1, k2, k3, k4]`.
    pub k: [f64; 4],
}

impl Equidistant {
    /// A model with coefficients `[k1, k2, k3, k4]`.
    pub fn new(k: [f64; 4]) -> Result<Self, CameraError> {
        for (name, value) in ["k1", "k2", "k3", "k4"].into_iter().zip(k) {
            if !value.is_finite() {
                return Err(CameraError::InvalidParameter {
                    name,
                    value,
                    reason: "distortion coefficients must be finite",
                });
            }
        }
        Ok(Self { k })
    }

    /// `θ_d(θ)` and `dθ_d/dθ`.
    fn theta_d(&self, theta: f64) -> (f64, f64) {
        let [k1, k2, k3, k4] = self.k;
        let t2 = theta * theta;
        let poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)));
        let dpoly = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
        (theta * poly, dpoly)
    }
}

/// Below this radius the equidistant model is the identity to within 1e-16.
const EQUIDISTANT_SMALL_R: f64 = 1e-8;

impl Distortion for Equidistant {
    fn distort(&self, x: &Vector2<f64>) -> Vector2<f64> {
        let r = x.norm();
        if r < EQUIDISTANT_SMALL_R {
            return *x;
        }
        let (theta_d, _) = self.theta_d(r.atan());
        x * (theta_d / r)
    }

    fn distort_with_jacobian(&self, x: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let r = x.norm();
        if r < EQUIDISTANT_SMALL_R {
            return (*x, Matrix2::identity());
        }
        let theta = r.atan();
        let (theta_d, dtheta_d) = self.theta_d(theta);
        let s = theta_d / r;
        // ds/dr = (θ_d'(θ)·dθ/dr·r − θ_d) / r², dθ/dr = 1/(1 + r²).
        let ds_dr = (dtheta_d / (1.0 + r * r) * r - theta_d) / (r * r);
        // ∂(s x)/∂x = s I + x (ds/dr) xᵀ / r.
        let jac = Matrix2::identity() * s + (x * x.transpose()) * (ds_dr / r);
        (x * s, jac)
    }
}
