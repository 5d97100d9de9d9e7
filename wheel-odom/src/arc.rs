//! The exact constant-curvature step of a differential axle, in chord form, with its Jacobians.
//!
//! Between two samples each wheel rolls `d_l`, `d_r` metres. If the curvature is constant over
//! the step, the axle centre moves along an arc of length `Δs = (d_l + d_r)/2` while the heading
//! turns by `Δψ = (d_r − d_l)/W`. The chord of that arc has length `Δs · sinc(Δψ/2)` and points
//! along the mean heading `ψ + Δψ/2`:
//!
//! ```text
//! Δx = Δs · sinc(Δψ/2) · cos(ψ + Δψ/2)
//! Δy = Δs · sinc(Δψ/2) · sin(ψ + Δψ/2)
//! ```
//!
//! This equals the paper's `R_c`-form eqs. (29)–(30) — with eq. (30)'s sign corrected — for
//! every `Δψ ≠ 0`, and stays exact and finite at `Δψ = 0` (straight motion, `R_c → ∞`).
//! See `docs/wheel-odom.md` for the derivation.

use nalgebra::{Matrix3, Matrix3x2, RealField, Vector2};

use crate::scalar::to_scalar;

/// `sin(u)/u`, with `sinc(0) = 1`, accurate to rounding for every finite `u`.
///
/// Below |u| = 0.1 (every realistic odometry step) it is the Taylor series to u⁸, whose
/// truncation error u¹⁰/39 916 800 is under 3·10⁻¹⁸: no trigonometric call on the hot path.
pub fn sinc<T: RealField + Copy>(u: T) -> T {
    if u.abs() < to_scalar(0.1) {
        let u2 = u * u;
        // Reciprocals as constants: multiplications, not divisions, on the hot path.
        let (c6, c20, c42, c72): (T, T, T, T) = (
            to_scalar(1.0 / 6.0),
            to_scalar(1.0 / 20.0),
            to_scalar(1.0 / 42.0),
            to_scalar(1.0 / 72.0),
        );
        T::one() - u2 * c6 * (T::one() - u2 * c20 * (T::one() - u2 * c42 * (T::one() - u2 * c72)))
    } else {
        u.sin() / u
    }
}

/// `d sinc(u) / du = (u cos u − sin u)/u²`, with the series used near zero where the closed form
/// cancels.
pub fn sinc_derivative<T: RealField + Copy>(u: T) -> T {
    if u.abs() < to_scalar(0.1) {
        let u2 = u * u;
        // −u/3 + u³/30 − u⁵/840 + u⁷/45360; truncation error below u⁹/4·10⁶.
        let (c3, c30, c840, c45360): (T, T, T, T) = (
            to_scalar(1.0 / 3.0),
            to_scalar(1.0 / 30.0),
            to_scalar(1.0 / 840.0),
            to_scalar(1.0 / 45_360.0),
        );
        u * (-c3 + u2 * (c30 + u2 * (-c840 + u2 * c45360)))
    } else {
        (u * u.cos() - u.sin()) / (u * u)
    }
}

/// The motion of the axle centre over one step, in the vehicle's own terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcStep<T: RealField + Copy = f64> {
    /// Arc length travelled by the axle centre, m (negative when reversing).
    pub ds: T,
    /// Change of heading, rad (positive counter-clockwise, REP-103).
    pub dyaw: T,
    /// `1 / W`, the inverse of the track width the step was computed with, 1/m.
    pub inverse_track_width: T,
}

/// The world-frame displacement of one step and its Jacobians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepDisplacement<T: RealField + Copy = f64> {
    /// World-frame displacement `(Δx, Δy)`, m.
    pub delta: Vector2<T>,
    /// `(cos, sin)` of the heading at the end of the step.
    pub heading_after: (T, T),
    /// `∂(x', y', ψ')/∂(x, y, ψ)`.
    pub jacobian_pose: Matrix3<T>,
    /// `∂(x', y', ψ')/∂(d_l, d_r)`, the Jacobian with respect to the two wheel distances.
    pub jacobian_wheels: Matrix3x2<T>,
}

impl<T: RealField + Copy> ArcStep<T> {
    /// The step for wheel distances `d_left`, `d_right` (m) on an axle of `track_width` (m).
    pub fn from_wheels(d_left: T, d_right: T, track_width: T) -> Self {
        Self::with_inverse_track_width(d_left, d_right, T::one() / track_width)
    }

    /// As [`ArcStep::from_wheels`], given `1 / track_width` (saves a division per step).
    pub fn with_inverse_track_width(d_left: T, d_right: T, inverse_track_width: T) -> Self {
        Self {
            ds: (d_left + d_right) * to_scalar(0.5),
            dyaw: (d_right - d_left) * inverse_track_width,
            inverse_track_width,
        }
    }

    /// The displacement in the world frame from heading `yaw` (rad, at the start of the step),
    /// with the Jacobians used to propagate the covariance.
    pub fn displace(&self, yaw: T) -> StepDisplacement<T> {
        let (s, c) = yaw.sin_cos();
        self.displace_from(c, s)
    }

    /// As [`ArcStep::displace`], from the cosine and sine of the start heading: the mean and end
    /// headings are reached by rotating through `Δψ/2` twice, with the half angle's sine and
    /// cosine from their Taylor series below 0.1 rad (no trigonometric call on that path).
    pub fn displace_from(&self, cos_yaw: T, sin_yaw: T) -> StepDisplacement<T> {
        let half = self.dyaw * to_scalar(0.5);
        let (sh, ch) = sin_cos_small(half);
        let (cm, sm) = (cos_yaw * ch - sin_yaw * sh, sin_yaw * ch + cos_yaw * sh);
        let heading_after = (cm * ch - sm * sh, sm * ch + cm * sh);
        let c = sinc(half);
        let dc = sinc_derivative(half);
        let chord = self.ds * c;
        let delta = Vector2::new(chord * cm, chord * sm);

        let mut jacobian_pose = Matrix3::identity();
        jacobian_pose[(0, 2)] = -delta.y;
        jacobian_pose[(1, 2)] = delta.x;

        // ∂(Δx, Δy)/∂Δs and ∂(Δx, Δy)/∂Δψ.
        let half_one: T = to_scalar(0.5);
        let d_ds = Vector2::new(c * cm, c * sm);
        let halfc = c * half_one;
        let halfdc = dc * half_one;
        let d_dyaw = Vector2::new(
            self.ds * (halfdc * cm - halfc * sm),
            self.ds * (halfdc * sm + halfc * cm),
        );
        let inv_w = self.inverse_track_width;
        let left = d_ds * half_one - d_dyaw * inv_w;
        let right = d_ds * half_one + d_dyaw * inv_w;
        let jacobian_wheels = Matrix3x2::new(
            left.x, right.x, //
            left.y, right.y, //
            -inv_w, inv_w,
        );
        StepDisplacement {
            delta,
            heading_after,
            jacobian_pose,
            jacobian_wheels,
        }
    }
}

/// `(sin u, cos u)`: Taylor series below |u| = 0.1 (truncation error below 10⁻¹⁸), libm above.
/// The sine is `u · sinc(u)`, which is the same series.
fn sin_cos_small<T: RealField + Copy>(u: T) -> (T, T) {
    if u.abs() < to_scalar(0.1) {
        let u2 = u * u;
        let (c2, c12, c30, c56): (T, T, T, T) = (
            to_scalar(0.5),
            to_scalar(1.0 / 12.0),
            to_scalar(1.0 / 30.0),
            to_scalar(1.0 / 56.0),
        );
        let one = T::one();
        let cos = one - u2 * c2 * (one - u2 * c12 * (one - u2 * c30 * (one - u2 * c56)));
        (u * sinc(u), cos)
    } else {
        u.sin_cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn sinc_matches_closed_form_across_the_series_threshold() {
        for &u in &[
            1e-6_f64, 1e-4, 1.3e-4, 0.01, 0.05, 0.099, 0.0999999, 0.101, 1.0, 3.0,
        ] {
            assert_relative_eq!(sinc(u), u.sin() / u, max_relative = 4e-16);
        }
        assert_eq!(sinc(0.0_f64), 1.0);
    }

    #[test]
    fn sinc_derivative_matches_a_central_difference() {
        for &u in &[1e-3_f64, 0.05, 0.0999, 0.1001, 0.5, 2.0] {
            let h = 1e-6;
            let numeric = (sinc(u + h) - sinc(u - h)) / (2.0 * h);
            assert_relative_eq!(sinc_derivative(u), numeric, max_relative = 1e-7);
        }
        assert_eq!(sinc_derivative(0.0_f64), 0.0);
    }

    #[test]
    fn small_angle_sine_and_cosine_match_libm() {
        for &u in &[
            0.0_f64, 1e-8, 1e-3, 0.05, -0.0999, 0.0999999, 0.1, 0.5, -2.0,
        ] {
            let (s, c) = sin_cos_small(u);
            assert!(
                (s - u.sin()).abs() <= 2e-16 && (c - u.cos()).abs() <= 2e-16,
                "u = {u}"
            );
        }
    }

    #[test]
    fn rotating_the_heading_matches_evaluating_it() {
        for &(dl, dr, yaw) in &[
            (0.1_f64, 0.12, 0.3_f64),
            (0.5, -0.5, -2.9),
            (0.0, 0.3, 3.1),
            (1.0, 1.0, 1.0),
        ] {
            let step = ArcStep::from_wheels(dl, dr, 0.975);
            let m = step.displace(yaw);
            let (s, c) = (yaw + step.dyaw).sin_cos();
            assert!((m.heading_after.0 - c).abs() < 1e-15 && (m.heading_after.1 - s).abs() < 1e-15);
            let chord = step.ds * sinc(step.dyaw / 2.0);
            let mean = yaw + step.dyaw / 2.0;
            assert_relative_eq!(m.delta.x, chord * mean.cos(), epsilon = 1e-15);
            assert_relative_eq!(m.delta.y, chord * mean.sin(), epsilon = 1e-15);
        }
    }

    #[test]
    fn jacobians_match_central_differences() {
        let w = 0.975;
        let (dl, dr, yaw) = (0.13, 0.31, 0.7);
        let d = ArcStep::from_wheels(dl, dr, w).displace(yaw);
        let h = 1e-6;
        let pose = |dl: f64, dr: f64, yaw: f64| {
            let s = ArcStep::from_wheels(dl, dr, w);
            let m = s.displace(yaw);
            nalgebra::Vector3::new(m.delta.x, m.delta.y, yaw + s.dyaw)
        };
        let num_l = (pose(dl + h, dr, yaw) - pose(dl - h, dr, yaw)) / (2.0 * h);
        let num_r = (pose(dl, dr + h, yaw) - pose(dl, dr - h, yaw)) / (2.0 * h);
        let num_yaw = (pose(dl, dr, yaw + h) - pose(dl, dr, yaw - h)) / (2.0 * h);
        for i in 0..3 {
            assert_relative_eq!(d.jacobian_wheels[(i, 0)], num_l[i], epsilon = 1e-8);
            assert_relative_eq!(d.jacobian_wheels[(i, 1)], num_r[i], epsilon = 1e-8);
            let expected = if i == 2 { 1.0 } else { num_yaw[i] };
            assert_relative_eq!(d.jacobian_pose[(i, 2)], expected, epsilon = 1e-8);
        }
    }
}
