//! The estimate as robotics types: pose isometry, twist, acceleration and their covariances.

use crate::health::Health;
use crate::state::{
    ANGULAR_VELOCITY, LINEAR_ACCELERATION, LINEAR_VELOCITY, ORIENTATION, POSITION, StateIndex,
    StateMatrix, StateVector,
};
use nalgebra::{Isometry3, Matrix3, Matrix6, Translation3, UnitQuaternion, Vector3};

/// The filter's estimate at one time (robot_localization's `odometry/filtered`, plus the
/// acceleration it publishes on `accel/filtered`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Time of validity (s).
    pub stamp: f64,
    /// The state vector.
    pub state: StateVector,
    /// Its covariance.
    pub covariance: StateMatrix,
    /// How well the filter agrees with its sensors when the estimate was taken (see
    /// [`crate::health`]): drive on it only while it is not [`Health::Diverged`].
    pub health: Health,
}

impl Estimate {
    /// Pose of `base_link` in the world frame.
    pub fn pose(&self) -> Isometry3<f64> {
        let x = &self.state;
        Isometry3::from_parts(
            Translation3::new(x[0], x[1], x[2]),
            UnitQuaternion::from_euler_angles(
                x[StateIndex::Roll as usize],
                x[StateIndex::Pitch as usize],
                x[StateIndex::Yaw as usize],
            ),
        )
    }

    /// Position (m, world frame).
    pub fn position(&self) -> Vector3<f64> {
        self.state.fixed_rows::<3>(POSITION).into_owned()
    }

    /// Roll, pitch, yaw (rad).
    pub fn orientation_rpy(&self) -> Vector3<f64> {
        self.state.fixed_rows::<3>(ORIENTATION).into_owned()
    }

    /// Covariance of (x, y, z, roll, pitch, yaw).
    pub fn pose_covariance(&self) -> Matrix6<f64> {
        self.covariance
            .fixed_view::<6, 6>(POSITION, POSITION)
            .into_owned()
    }

    /// Linear velocity (m/s, body frame).
    pub fn linear_velocity(&self) -> Vector3<f64> {
        self.state.fixed_rows::<3>(LINEAR_VELOCITY).into_owned()
    }

    /// Angular velocity (rad/s, body frame).
    pub fn angular_velocity(&self) -> Vector3<f64> {
        self.state.fixed_rows::<3>(ANGULAR_VELOCITY).into_owned()
    }

    /// Covariance of (vx, vy, vz, vroll, vpitch, vyaw).
    pub fn twist_covariance(&self) -> Matrix6<f64> {
        self.covariance
            .fixed_view::<6, 6>(LINEAR_VELOCITY, LINEAR_VELOCITY)
            .into_owned()
    }

    /// Linear acceleration (m/s², body frame, gravity removed).
    pub fn linear_acceleration(&self) -> Vector3<f64> {
        self.state.fixed_rows::<3>(LINEAR_ACCELERATION).into_owned()
    }

    /// Covariance of (ax, ay, az).
    pub fn acceleration_covariance(&self) -> Matrix3<f64> {
        self.covariance
            .fixed_view::<3, 3>(LINEAR_ACCELERATION, LINEAR_ACCELERATION)
            .into_owned()
    }
}
