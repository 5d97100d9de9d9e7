//! Conversions between the messages' geometry and nalgebra's (feature `nalgebra`).
//!
//! ROS covariances are row-major arrays; nalgebra matrices are column-major in memory, so the
//! conversions go element by element.

use crate::msg::{self, Header, Quaternion, TransformStamped, Vector3};
use nalgebra as na;

impl From<na::Vector3<f64>> for Vector3 {
    fn from(v: na::Vector3<f64>) -> Self {
        Self::new(v.x, v.y, v.z)
    }
}

impl From<Vector3> for na::Vector3<f64> {
    fn from(v: Vector3) -> Self {
        na::Vector3::new(v.x, v.y, v.z)
    }
}

impl From<na::UnitQuaternion<f64>> for Quaternion {
    fn from(q: na::UnitQuaternion<f64>) -> Self {
        Self {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }
    }
}

impl From<na::Quaternion<f64>> for Quaternion {
    fn from(q: na::Quaternion<f64>) -> Self {
        Self {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }
    }
}

impl From<Quaternion> for na::Quaternion<f64> {
    /// The raw quaternion (not normalised: a message may carry any).
    fn from(q: Quaternion) -> Self {
        na::Quaternion::new(q.w, q.x, q.y, q.z)
    }
}

impl From<na::Isometry3<f64>> for msg::Pose {
    fn from(p: na::Isometry3<f64>) -> Self {
        Self {
            position: p.translation.vector.into(),
            orientation: p.rotation.into(),
        }
    }
}

/// An `N×N` matrix as a row-major array (a message's covariance). `NN` must be `N·N` (checked
/// at compile time).
pub fn row_major<const N: usize, const NN: usize>(m: &na::SMatrix<f64, N, N>) -> [f64; NN] {
    const { assert!(NN == N * N, "NN must be N·N") };
    let mut out = [0.0; NN];
    for (k, v) in out.iter_mut().enumerate() {
        *v = m[(k / N, k % N)];
    }
    out
}

/// A row-major array (a message's covariance) as an `N×N` matrix. `NN` must be `N·N` (checked
/// at compile time).
pub fn from_row_major<const N: usize, const NN: usize>(c: &[f64; NN]) -> na::SMatrix<f64, N, N> {
    const { assert!(NN == N * N, "NN must be N·N") };
    na::SMatrix::<f64, N, N>::from_fn(|r, k| c.get(r * N + k).copied().unwrap_or(0.0))
}

/// `/tf` or `/tf_static` entry: the pose of `child` in `parent` at `t` seconds.
pub fn transform(t: f64, parent: &str, child: &str, pose: &na::Isometry3<f64>) -> TransformStamped {
    TransformStamped {
        header: Header::new(t, parent),
        child_frame_id: child.into(),
        translation: pose.translation.vector.into(),
        rotation: pose.rotation.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips() {
        let m = na::Matrix6::from_fn(|r, c| (r * 6 + c) as f64);
        let a: [f64; 36] = row_major(&m);
        assert_eq!(a[7], 7.0, "row 1, column 1");
        assert_eq!(from_row_major::<6, 36>(&a), m);
        let q = na::UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
        let back: na::Quaternion<f64> = Quaternion::from(q).into();
        assert_eq!(back, *q.quaternion());
        let p = na::Isometry3::new(na::Vector3::new(1.0, 2.0, 3.0), na::Vector3::z() * 0.5);
        let t = transform(1.0, "odom", "base_link", &p);
        assert_eq!(t.translation, Vector3::new(1.0, 2.0, 3.0));
        assert!((t.rotation.yaw() - 0.5).abs() < 1e-12);
    }
}
