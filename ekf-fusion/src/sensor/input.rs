//! What a sensor's message carries, in the sensor's frame (the ROS message fields).

use super::SensorKind;
use nalgebra::{Matrix3, Matrix6, Quaternion, Vector3};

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
