//! The few lines between the crates' types, written once.
//!
//! The library crates do not depend on one another (`docs/architecture.md`), so each speaks its
//! own types at its seams; these functions convert between them. All take and give SI units,
//! REP-103 frames and ROS covariance orderings (pose `x y z roll pitch yaw`, twist
//! `vx vy vz ωx ωy ωz`).

use ekf_fusion::nalgebra as na;
use ekf_fusion::{ImuData, Input, PoseData, TwistData};
use na::{Matrix3, Matrix6, Vector3};

/// A planar pose `(x, y, yaw)`: m, m, rad.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Planar {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// Heading, rad (not wrapped).
    pub yaw: f64,
}

impl Planar {
    /// A pose from its parts.
    pub const fn new(x: f64, y: f64, yaw: f64) -> Self {
        Self { x, y, yaw }
    }

    /// `self ∘ other`: `other` expressed in `self`'s frame, brought into `self`'s parent.
    pub fn compose(&self, other: &Planar) -> Planar {
        let (s, c) = self.yaw.sin_cos();
        Planar {
            x: self.x + c * other.x - s * other.y,
            y: self.y + s * other.x + c * other.y,
            yaw: self.yaw + other.yaw,
        }
    }

    /// Rotates a covariance of `(x, y)` given in `self`'s child frame into its parent.
    pub fn rotate_covariance(&self, cov: &na::Matrix2<f64>) -> na::Matrix2<f64> {
        let r = na::Rotation2::new(self.yaw);
        r.matrix() * cov * r.matrix().transpose()
    }

    /// The pose as a 3-D isometry on the floor plane (z = 0, rotation about z).
    pub fn isometry(&self) -> na::Isometry3<f64> {
        na::Isometry3::from_parts(
            na::Translation3::new(self.x, self.y, 0.0),
            na::UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw),
        )
    }

    /// Distance between the positions of two poses, m.
    pub fn distance(&self, other: &Planar) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }
}

/// Wraps an angle to (−π, π].
pub fn wrap(a: f64) -> f64 {
    let w = a.sin().atan2(a.cos());
    if w <= -std::f64::consts::PI {
        std::f64::consts::PI
    } else {
        w
    }
}

/// A vehicle-hal IMU reading as msckf's [`msckf::ImuSample`] (time in seconds).
pub fn imu_for_msckf(s: &vehicle_hal::hardware::ImuReading) -> msckf::ImuSample {
    msckf::ImuSample::new(s.stamp, s.angular_velocity, s.linear_acceleration)
}

/// A vehicle-hal IMU reading as an ekf-fusion [`ImuData`] with no orientation (the Ellipse2-N
/// gives none without a magnetometer or GNSS), the angular velocity with variance `gyro_var`
/// (rad/s)² per axis and the acceleration with variance `accel_var` (m/s²)² per axis.
pub fn imu_for_ekf(
    s: &vehicle_hal::hardware::ImuReading,
    gyro_var: f64,
    accel_var: f64,
) -> ImuData {
    ImuData::without_orientation(
        s.angular_velocity,
        Matrix3::from_diagonal_element(gyro_var),
        s.linear_acceleration,
        Matrix3::from_diagonal_element(accel_var),
    )
}

/// Wheel odometry as an ekf-fusion odometry message (`nav_msgs/Odometry`): the planar pose in
/// the odometer's frame and the body twist, with their 6×6 covariances.
pub fn wheel_odometry_for_ekf(o: &wheel_odom::Odometry6) -> Input {
    Input::Odometry(
        PoseData::planar(o.pose[0], o.pose[1], o.pose[5], o.pose_covariance),
        TwistData::from_vector(&o.twist, o.twist_covariance),
    )
}

/// The MSCKF's pose of the body (IMU = `base_link`) in its world frame as an ekf-fusion pose,
/// with the filter's pose covariance ([`msckf::Msckf::pose_covariance`], ROS order) scaled by
/// `scale`.
pub fn vio_pose_for_ekf(f: &msckf::Msckf, scale: f64) -> PoseData {
    let mut pose = PoseData::from_isometry(&f.pose(), f.pose_covariance());
    pose.covariance *= scale;
    pose
}

/// The MSCKF's velocity in the body frame as an ekf-fusion twist, its covariance
/// ([`msckf::Msckf::body_velocity_covariance`]) scaled by `scale`; the angular part is not
/// measured (variance 1e6).
pub fn vio_twist_for_ekf(f: &msckf::Msckf, scale: f64) -> TwistData {
    let mut c = Matrix6::from_diagonal_element(1e6);
    c.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(f.body_velocity_covariance() * scale));
    TwistData {
        linear: f.body_velocity(),
        angular: Vector3::zeros(),
        covariance: c,
    }
}

/// The yaw of an MSCKF orientation `R_wb`, rad.
pub fn vio_yaw(f: &msckf::Msckf) -> f64 {
    f.orientation().euler_angles().2
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planar_composition_is_the_se2_product() {
        let a = Planar::new(1.0, 2.0, std::f64::consts::FRAC_PI_2);
        let b = Planar::new(3.0, 0.0, 0.1);
        let c = a.compose(&b);
        assert!((c.x - 1.0).abs() < 1e-12 && (c.y - 5.0).abs() < 1e-12);
        assert!((c.yaw - (std::f64::consts::FRAC_PI_2 + 0.1)).abs() < 1e-12);
        let cov = na::Matrix2::new(4.0, 0.0, 0.0, 1.0);
        let r = a.rotate_covariance(&cov);
        assert!((r[(0, 0)] - 1.0).abs() < 1e-12 && (r[(1, 1)] - 4.0).abs() < 1e-12);
        assert!((wrap(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-9);
    }

    #[test]
    fn wheel_odometry_keeps_its_covariances() {
        let mut odom: wheel_odom::Odometer = wheel_odom::Odometer::new(Default::default()).unwrap();
        odom.update(wheel_odom::TickSample::new(0.0, 0, 0)).unwrap();
        for k in 1..=50 {
            odom.update(wheel_odom::TickSample::new(k as f64 * 0.01, 2 * k, 3 * k))
                .unwrap();
        }
        let o = odom.odometry();
        let Input::Odometry(pose, twist) = wheel_odometry_for_ekf(&o) else {
            panic!("odometry input expected");
        };
        assert_eq!(pose.covariance, o.pose_covariance);
        assert_eq!(twist.covariance, o.twist_covariance);
        assert!((twist.linear.x - o.twist[0]).abs() < 1e-15);
        let yaw = na::UnitQuaternion::from_quaternion(pose.orientation)
            .euler_angles()
            .2;
        assert!((yaw - o.pose[5]).abs() < 1e-12);
    }
}
