//! The pinhole camera with a pluggable lens distortion.

use super::{CameraModel, Distortion, Equidistant, RadialTangential};
use crate::error::CameraError;
use nalgebra::{Matrix2, Vector2};

/// Pinhole intrinsics: focal lengths and principal point in pixels, no skew.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length along `u`, pixels.
    pub fx: f64,
    /// Focal length along `v`, pixels.
    pub fy: f64,
    /// Principal point `u`, pixels.
    pub cx: f64,
    /// Principal point `v`, pixels.
    pub cy: f64,
}

impl Intrinsics {
    /// Intrinsics `[fu, fv, cu, cv]` as EuRoC and Kalibr list them.
    ///
    /// # Errors
    /// [`CameraError::InvalidParameter`] unless the focal lengths are finite and positive and the
    /// principal point is finite.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Result<Self, CameraError> {
        for (name, value) in [("fx", fx), ("fy", fy)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(CameraError::InvalidParameter {
                    name,
                    value,
                    reason: "focal lengths must be finite and positive",
                });
            }
        }
        for (name, value) in [("cx", cx), ("cy", cy)] {
            if !value.is_finite() {
                return Err(CameraError::InvalidParameter {
                    name,
                    value,
                    reason: "the principal point must be finite",
                });
            }
        }
        Ok(Self { fx, fy, cx, cy })
    }
}

/// Iterations of the Newton undistortion before [`CameraError::NoConvergence`].
const UNDISTORT_MAX_ITERATIONS: usize = 40;
/// Newton stops when the distorted residual is below this (normalised units, ≈ 1e-10 px).
const UNDISTORT_TOLERANCE: f64 = 1e-13;

/// A pinhole camera with intrinsics, a distortion model `D` and an image size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeCamera<D> {
    intrinsics: Intrinsics,
    distortion: D,
    width: u32,
    height: u32,
    /// Undistorted radius `‖x‖` beyond which the distortion may fold (see [`valid_radius`]).
    valid_radius: f64,
    /// Smallest and largest distorted radius reached at `valid_radius` over the sampled
    /// directions.
    reach: (f64, f64),
}

/// Largest undistorted radius searched for a fold (`atan 50` ≈ 88.9° off the axis).
const MAX_RADIUS: f64 = 50.0;

/// The radius of the first fold of a distortion: the smallest `r` where the distorted radius
/// `ρ(r) = ‖d(r e)‖` stops increasing, over 16 directions `e` (capped at [`MAX_RADIUS`]),
/// and the smallest and largest `ρ` at that radius. Inside it the model is one-to-one; beyond it the
/// undistortion would have spurious solutions.
fn valid_radius<D: Distortion>(d: &D) -> (f64, (f64, f64)) {
    let slope = |r: f64, e: &Vector2<f64>| {
        let (xd, j) = d.distort_with_jacobian(&(e * r));
        let n = xd.norm();
        if n == 0.0 {
            1.0
        } else {
            (xd / n).dot(&(j * e))
        }
    };
    let dirs: [Vector2<f64>; 16] = std::array::from_fn(|i| {
        let a = i as f64 * std::f64::consts::PI / 8.0;
        Vector2::new(a.cos(), a.sin())
    });
    let mut radius = MAX_RADIUS;
    for e in &dirs {
        let mut r = 1e-3;
        while r < radius {
            let next = (r * 1.02).min(radius);
            if slope(next, e) <= 0.0 {
                // Bisect the sign change of dρ/dr in (r, next].
                let (mut lo, mut hi) = (r, next);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if slope(mid, e) > 0.0 {
                        lo = mid
                    } else {
                        hi = mid
                    }
                }
                radius = lo;
                break;
            }
            r = next;
        }
    }
    let reach = dirs
        .iter()
        .map(|e| d.distort(&(e * radius)).norm())
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), r| {
            (lo.min(r), hi.max(r))
        });
    (radius, reach)
}

impl<D: Distortion> PinholeCamera<D> {
    /// A camera of `width × height` pixels.
    ///
    /// # Errors
    /// [`CameraError::InvalidParameter`] for a zero width or height.
    pub fn new(
        intrinsics: Intrinsics,
        distortion: D,
        width: u32,
        height: u32,
    ) -> Result<Self, CameraError> {
        for (name, value) in [("width", width), ("height", height)] {
            if value == 0 {
                return Err(CameraError::InvalidParameter {
                    name,
                    value: 0.0,
                    reason: "the image size must be positive",
                });
            }
        }
        let (valid_radius, reach) = valid_radius(&distortion);
        Ok(Self {
            intrinsics,
            distortion,
            width,
            height,
            valid_radius,
            reach,
        })
    }

    /// The intrinsics.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// The distortion model.
    pub fn distortion(&self) -> &D {
        &self.distortion
    }

    /// Undistorted normalised radius up to which the distortion is one-to-one (the first fold of
    /// the radial profile, at most 50 ≈ 88.9° off the axis); [`CameraModel::pixel_to_normalized`]
    /// rejects pixels that would undistort beyond it.
    pub fn valid_radius(&self) -> f64 {
        self.valid_radius
    }
}

impl<D: Distortion> CameraModel for PinholeCamera<D> {
    fn resolution(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    fn normalized_to_pixel(&self, xn: &Vector2<f64>) -> Vector2<f64> {
        let xd = self.distortion.distort(xn);
        let k = &self.intrinsics;
        Vector2::new(k.fx * xd.x + k.cx, k.fy * xd.y + k.cy)
    }

    fn normalized_to_pixel_with_jacobian(&self, xn: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let (xd, jd) = self.distortion.distort_with_jacobian(xn);
        let k = &self.intrinsics;
        let scale = Matrix2::new(k.fx, 0.0, 0.0, k.fy);
        (
            Vector2::new(k.fx * xd.x + k.cx, k.fy * xd.y + k.cy),
            scale * jd,
        )
    }

    /// Newton's method on `d(x) = x_d` starting at `x = x_d`, with step halving when a step does
    /// not reduce the residual. The solution must lie inside [`PinholeCamera::valid_radius`] and
    /// have a Jacobian with positive determinant, otherwise the pixel is outside the valid region
    /// (e.g. beyond 90° of a fisheye, or past the fold of a strong radial distortion).
    fn pixel_to_normalized(&self, px: &Vector2<f64>) -> Result<Vector2<f64>, CameraError> {
        if !(px.x.is_finite() && px.y.is_finite()) {
            return Err(CameraError::NonFinite { what: "pixel" });
        }
        let k = &self.intrinsics;
        let target = Vector2::new((px.x - k.cx) / k.fx, (px.y - k.cy) / k.fy);
        let outside = CameraError::OutsideValidRegion { u: px.x, v: px.y };
        // Far beyond what the valid region reaches (1 % margin between sampled directions).
        if target.norm() > 1.01 * self.reach.1 {
            return Err(outside);
        }
        let mut x = target;
        let (mut xd, mut jac) = self.distortion.distort_with_jacobian(&x);
        let mut residual = xd - target;
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            if residual.norm() < UNDISTORT_TOLERANCE {
                return if jac.determinant() > 0.0 && x.norm() <= self.valid_radius {
                    Ok(x)
                } else {
                    Err(outside)
                };
            }
            let step = jac.lu().solve(&residual).ok_or(outside)?;
            let mut alpha = 1.0;
            loop {
                let candidate = x - step * alpha;
                let (cd, cj) = self.distortion.distort_with_jacobian(&candidate);
                let cr = cd - target;
                if cr.norm() < residual.norm() || alpha < 1e-4 {
                    x = candidate;
                    xd = cd;
                    jac = cj;
                    residual = cr;
                    break;
                }
                alpha *= 0.5;
            }
            if !(x.x.is_finite() && x.y.is_finite() && xd.x.is_finite() && xd.y.is_finite()) {
                return Err(outside);
            }
        }
        if residual.norm() < UNDISTORT_TOLERANCE
            && jac.determinant() > 0.0
            && x.norm() <= self.valid_radius
        {
            Ok(x)
        } else if target.norm() >= self.reach.0 {
            Err(outside)
        } else {
            Err(CameraError::NoConvergence {
                u: px.x,
                v: px.y,
                iterations: UNDISTORT_MAX_ITERATIONS,
            })
        }
    }
}

/// A camera whose distortion model is chosen at run time (as a calibration file does).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Camera {
    /// Pinhole with radial-tangential distortion.
    RadialTangential(PinholeCamera<RadialTangential>),
    /// Pinhole with equidistant (fisheye) distortion.
    Equidistant(PinholeCamera<Equidistant>),
}

impl Camera {
    /// The intrinsics.
    pub fn intrinsics(&self) -> &Intrinsics {
        match self {
            Camera::RadialTangential(c) => c.intrinsics(),
            Camera::Equidistant(c) => c.intrinsics(),
        }
    }
}

impl CameraModel for Camera {
    fn resolution(&self) -> (u32, u32) {
        match self {
            Camera::RadialTangential(c) => c.resolution(),
            Camera::Equidistant(c) => c.resolution(),
        }
    }

    fn normalized_to_pixel(&self, xn: &Vector2<f64>) -> Vector2<f64> {
        match self {
            Camera::RadialTangential(c) => c.normalized_to_pixel(xn),
            Camera::Equidistant(c) => c.normalized_to_pixel(xn),
        }
    }

    fn normalized_to_pixel_with_jacobian(&self, xn: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        match self {
            Camera::RadialTangential(c) => c.normalized_to_pixel_with_jacobian(xn),
            Camera::Equidistant(c) => c.normalized_to_pixel_with_jacobian(xn),
        }
    }

    fn pixel_to_normalized(&self, px: &Vector2<f64>) -> Result<Vector2<f64>, CameraError> {
        match self {
            Camera::RadialTangential(c) => c.pixel_to_normalized(px),
            Camera::Equidistant(c) => c.pixel_to_normalized(px),
        }
    }
}
