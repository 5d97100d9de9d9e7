//! What a sensor's message carries, in the sensor's frame (the ROS message fields).

use super::SensorKind;
use nalgebra::{Isometry3, Matrix3, Matrix6, Quaternion, UnitQuaternion, Vector3, Vector6};

/// A pose with covariance: position (m), orientation quaternion (any norm; normalised, a zero or
/// non-finite one makes the orientation unusable), 6×6 covariance (x y z roll pitch yaw).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseData {
    /// Position.
    pub position: Vector3<f64>,
    /// Orientation (need not be normalised).
    pub orientation: Quaternion<f64>,
    /// Covariance of (x, y, z, roll, pitch, yaw).
    pub covariance: Matrix6<f64>,
}

impl PoseData {
    /// A pose from a nalgebra isometry (the pose of the sensor's child frame in its reference
    /// frame) and its covariance (x y z roll pitch yaw).
    pub fn from_isometry(pose: &Isometry3<f64>, covariance: Matrix6<f64>) -> Self {
        Self {
            position: pose.translation.vector,
            orientation: *pose.rotation.quaternion(),
            covariance,
        }
    }

    /// A planar pose `(x, y, yaw)` on the floor (z = 0, level), with its 6×6 covariance.
    pub fn planar(x: f64, y: f64, yaw: f64, covariance: Matrix6<f64>) -> Self {
        Self {
            position: Vector3::new(x, y, 0.0),
            orientation: *UnitQuaternion::from_euler_angles(0.0, 0.0, yaw).quaternion(),
            covariance,
        }
    }
}

/// A twist with covariance, in the sensor's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwistData {
    /// Linear velocity (m/s).
    pub linear: Vector3<f64>,
    /// Angular velocity (rad/s).
    pub angular: Vector3<f64>,
    /// Covariance of (vx, vy, vz, vroll, vpitch, vyaw).
    pub covariance: Matrix6<f64>,
}

impl TwistData {
    /// A twist from its 6-vector `(vx, vy, vz, vroll, vpitch, vyaw)` (ROS order) and covariance.
    pub fn from_vector(twist: &Vector6<f64>, covariance: Matrix6<f64>) -> Self {
        Self {
            linear: twist.fixed_rows::<3>(0).into_owned(),
            angular: twist.fixed_rows::<3>(3).into_owned(),
            covariance,
        }
    }
}

/// An IMU sample in the IMU frame. A covariance whose `(0, 0)` entry is −1 marks that part as
/// absent (`sensor_msgs/Imu` convention).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuData {
    /// Orientation of the IMU frame in the world.
    pub orientation: Quaternion<f64>,
    /// Covariance of the orientation (roll, pitch, yaw).
    pub orientation_covariance: Matrix3<f64>,
    /// Angular velocity (rad/s).
    pub angular_velocity: Vector3<f64>,
    /// Covariance of the angular velocity.
    pub angular_velocity_covariance: Matrix3<f64>,
    /// Specific force (m/s², gravity included: +g on the axis pointing up).
    pub linear_acceleration: Vector3<f64>,
    /// Covariance of the acceleration.
    pub linear_acceleration_covariance: Matrix3<f64>,
}

impl ImuData {
    /// An IMU sample with no orientation (an IMU without a magnetometer or GNSS gives none): the
    /// orientation is marked absent, as `sensor_msgs/Imu` marks it (covariance `(0, 0)` = −1).
    pub fn without_orientation(
        angular_velocity: Vector3<f64>,
        angular_velocity_covariance: Matrix3<f64>,
        linear_acceleration: Vector3<f64>,
        linear_acceleration_covariance: Matrix3<f64>,
    ) -> Self {
        let mut absent = Matrix3::zeros();
        absent[(0, 0)] = -1.0;
        Self {
            orientation: Quaternion::identity(),
            orientation_covariance: absent,
            angular_velocity,
            angular_velocity_covariance,
            linear_acceleration,
            linear_acceleration_covariance,
        }
    }
}

/// A linear acceleration with covariance, in the sensor's frame (gravity already removed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelerationData {
    /// Linear acceleration (m/s²).
    pub linear: Vector3<f64>,
    /// Its covariance.
    pub covariance: Matrix3<f64>,
}

/// One sensor message.
// Passed by reference on the hot path; boxing the large variant would allocate per message.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Input {
    /// For a [`SensorKind::Odometry`] sensor: pose (in the reference frame) and twist (in the
    /// sensor frame).
    Odometry(PoseData, TwistData),
    /// For a [`SensorKind::Pose`] sensor.
    Pose(PoseData),
    /// For a [`SensorKind::Twist`] sensor.
    Twist(TwistData),
    /// For a [`SensorKind::Imu`] sensor.
    Imu(ImuData),
    /// For a [`SensorKind::Acceleration`] sensor.
    Acceleration(AccelerationData),
}

impl Input {
    /// The sensor kind this input belongs to.
    pub fn kind(&self) -> SensorKind {
        match self {
            Input::Odometry(..) => SensorKind::Odometry,
            Input::Pose(_) => SensorKind::Pose,
            Input::Twist(_) => SensorKind::Twist,
            Input::Imu(_) => SensorKind::Imu,
            Input::Acceleration(_) => SensorKind::Acceleration,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constructors_fill_the_message_fields_in_ros_order() {
        let c = Matrix6::from_fn(|i, j| (i * 6 + j) as f64);
        let iso = Isometry3::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.0, 0.0, 0.5));
        let p = PoseData::from_isometry(&iso, c);
        assert_eq!(p.position, Vector3::new(1.0, 2.0, 3.0));
        let yaw = UnitQuaternion::from_quaternion(p.orientation)
            .euler_angles()
            .2;
        assert!((yaw - 0.5).abs() < 1e-15);
        assert_eq!(p.covariance, c);
        let q = PoseData::planar(1.0, 2.0, 0.5, c);
        assert_eq!(q.position.z, 0.0);
        assert!((q.orientation.coords - p.orientation.coords).norm() < 1e-15);
        let t = TwistData::from_vector(&Vector6::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0), c);
        assert_eq!(
            (t.linear, t.angular),
            (Vector3::new(1.0, 2.0, 3.0), Vector3::new(4.0, 5.0, 6.0))
        );
        let i = ImuData::without_orientation(
            Vector3::x(),
            Matrix3::identity(),
            Vector3::z(),
            Matrix3::identity(),
        );
        assert_eq!(i.orientation_covariance[(0, 0)], -1.0);
    }
}
