//! What the odometer reports: planar pose and twist, and the 6-DoF form a fusion filter eats.

use nalgebra::{Matrix2, Matrix3, Matrix6, RealField, Vector6};

/// A planar pose in the odometry frame (REP-105 `odom`): x forward and y left at the start,
/// yaw counter-clockwise.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(
        default,
        deny_unknown_fields,
        bound(
            serialize = "T: serde::Serialize",
            deserialize = "T: serde::Deserialize<'de>"
        )
    )
)]
pub struct Pose2<T: RealField + Copy = f64> {
    /// Position x, m.
    pub x: T,
    /// Position y, m.
    pub y: T,
    /// Heading, rad, wrapped to (−π, π].
    pub yaw: T,
}

impl<T: RealField + Copy> Pose2<T> {
    /// A pose from its three components (the heading is wrapped).
    pub fn new(x: T, y: T, yaw: T) -> Self {
        Self {
            x,
            y,
            yaw: wrap_angle(yaw),
        }
    }
}

impl<T: RealField + Copy> Default for Pose2<T> {
    /// The origin, heading 0.
    fn default() -> Self {
        Self {
            x: T::zero(),
            y: T::zero(),
            yaw: T::zero(),
        }
    }
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle<T: RealField + Copy>(a: T) -> T {
    if !a.is_finite() {
        return a;
    }
    let (pi, two_pi) = (T::pi(), T::two_pi());
    if a > -pi && a <= pi {
        return a;
    }
    // a − 2π·⌊a/2π⌋ ∈ [0, 2π); shift the upper half down.
    let mut w = a - two_pi * (a / two_pi).floor();
    if w > pi {
        w -= two_pi;
    }
    if w <= -pi {
        w += two_pi;
    }
    if w > -pi && w <= pi {
        return w;
    }
    // |a| so large that the reduction above lost all precision: fall back on atan2, whose
    // result is in [−π, π]; −π is the same angle as π.
    let w = a.sin().atan2(a.cos());
    if w <= -pi { pi } else { w }
}

/// Body-frame speed of the axle centre and yaw rate, estimated over the velocity window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Twist2<T: RealField + Copy = f64> {
    /// Forward speed, m/s (negative when reversing).
    pub v: T,
    /// Yaw rate, rad/s.
    pub omega: T,
    /// Covariance of `(v, ω)`: (m/s)², (m/s)(rad/s), (rad/s)².
    pub covariance: Matrix2<T>,
    /// The time baseline the estimate was taken over, s; 0 until two samples at least 1 µs
    /// apart exist, in which case `v = ω = 0` and the covariance is [`UNOBSERVED_VARIANCE`] on
    /// the diagonal.
    pub baseline: f64,
}

/// The variance written for an axis the odometer does not observe (m², rad², (m/s)² …).
///
/// Large enough that any filter gives it no weight, finite so that it never poisons a matrix
/// inversion. The `*_observed` masks of [`Odometry6`] say the same thing as booleans.
pub const UNOBSERVED_VARIANCE: f64 = 1e6;

/// Odometry in the form a 6-DoF fusion filter consumes directly (as `nav_msgs/Odometry`).
///
/// Orderings follow ROS: pose `(x, y, z, roll, pitch, yaw)` in the odometry frame, twist
/// `(v_x, v_y, v_z, ω_x, ω_y, ω_z)` in the body frame (`base_link` at the axle centre).
/// A planar odometer observes x, y, yaw and v_x, ω_z; v_y = 0 is the non-holonomic constraint
/// (no side slip) with the error model's lateral standard deviation. z, roll, pitch, v_z, ω_x
/// and ω_y are not observed: their values are 0, their variances [`UNOBSERVED_VARIANCE`], their
/// covariances 0 and their `*_observed` flags `false` — configure a filter to ignore them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Odometry6<T: RealField + Copy = f64> {
    /// Time of validity, s (the stamp of the last accepted sample).
    pub stamp: f64,
    /// `(x, y, z, roll, pitch, yaw)`: m and rad.
    pub pose: Vector6<T>,
    /// Covariance of `pose`, same ordering.
    pub pose_covariance: Matrix6<T>,
    /// Which components of `pose` are observed.
    pub pose_observed: [bool; 6],
    /// `(v_x, v_y, v_z, ω_x, ω_y, ω_z)`: m/s and rad/s, body frame.
    pub twist: Vector6<T>,
    /// Covariance of `twist`, same ordering.
    pub twist_covariance: Matrix6<T>,
    /// Which components of `twist` are observed.
    pub twist_observed: [bool; 6],
}

/// Pose indices (x, y, yaw) of the planar covariance inside the 6-DoF ordering.
const POSE_AXES: [usize; 3] = [0, 1, 5];

impl<T: RealField + Copy> Odometry6<T> {
    /// Lays a planar pose and twist out in the 6-DoF form.
    pub(crate) fn from_planar(
        stamp: f64,
        pose: Pose2<T>,
        pose_cov: &Matrix3<T>,
        twist: &Twist2<T>,
        lateral_variance: T,
    ) -> Self {
        let unobserved: T = nalgebra::convert(UNOBSERVED_VARIANCE);
        let mut pose_covariance = Matrix6::from_diagonal_element(unobserved);
        for (i, &a) in POSE_AXES.iter().enumerate() {
            for (j, &b) in POSE_AXES.iter().enumerate() {
                pose_covariance[(a, b)] = pose_cov[(i, j)];
            }
        }
        let mut twist_covariance = Matrix6::from_diagonal_element(unobserved);
        // (v_x, ω_z) block; v_y is the independent lateral constraint.
        twist_covariance[(0, 0)] = twist.covariance[(0, 0)];
        twist_covariance[(0, 5)] = twist.covariance[(0, 1)];
        twist_covariance[(5, 0)] = twist.covariance[(1, 0)];
        twist_covariance[(5, 5)] = twist.covariance[(1, 1)];
        twist_covariance[(1, 1)] = lateral_variance;
        let zero = T::zero();
        Self {
            stamp,
            pose: Vector6::new(pose.x, pose.y, zero, zero, zero, pose.yaw),
            pose_covariance,
            pose_observed: [true, true, false, false, false, true],
            twist: Vector6::new(twist.v, zero, zero, zero, zero, twist.omega),
            twist_covariance,
            twist_observed: [true, true, false, false, false, true],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    #[test]
    fn wraps_into_the_half_open_interval() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(3.0 * PI).abs() - PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5 - 4.0 * PI) + 0.5).abs() < 1e-12);
        assert_eq!(wrap_angle(0.25), 0.25);
        for a in [1.3e17, 1e18, -7.7e300, 2.5e15] {
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI, "wrap({a}) = {w}");
        }
        for k in -50..50 {
            let w = wrap_angle(0.1 * k as f64 + 0.05);
            assert!(w > -PI && w <= PI);
        }
    }
}
