//! The IMU state, camera clones and the error-state layout (paper eqs. 1, 2 and 5).
//!
//! Conventions: Hamilton quaternions; `orientation` is `R_wb`, world-from-body; world `z` up,
//! gravity `(0, 0, −g)`. The orientation error is a rotation vector in the **world** frame,
//! `R_wb = Exp(δθ) R̂_wb`; every other error is additive (`x = x̂ + δx`).

use nalgebra::{Matrix3, SMatrix, UnitQuaternion, Vector3};

/// The 15×15 IMU error-state transition matrix type.
pub type Matrix15 = SMatrix<f64, 15, 15>;

/// Error-state index of the orientation error δθ (world frame, rad).
pub const THETA: usize = 0;
/// Error-state index of the gyro-bias error, rad/s.
pub const BG: usize = 3;
/// Error-state index of the velocity error (world frame), m/s.
pub const VEL: usize = 6;
/// Error-state index of the accelerometer-bias error, m/s².
pub const BA: usize = 9;
/// Error-state index of the position error (world frame), m.
pub const POS: usize = 12;
/// Dimension of the IMU error state without extrinsics.
pub const IMU_DIM: usize = 15;
/// Error-state index of the extrinsic rotation error (body frame, `R_bc = Exp(δθ_e) R̂_bc`).
pub const EXT_THETA: usize = 15;
/// Error-state index of the extrinsic translation error (body frame), m.
pub const EXT_POS: usize = 18;
/// Dimension of one camera clone's error state (δθ then δp, world frame).
pub const CLONE_DIM: usize = 6;

/// The IMU part of the state (paper eq. 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuState {
    /// `R_wb`: rotates body vectors into the world frame.
    pub orientation: UnitQuaternion<f64>,
    /// Gyroscope bias, rad/s (body frame).
    pub gyro_bias: Vector3<f64>,
    /// Velocity of the body in the world frame, m/s.
    pub velocity: Vector3<f64>,
    /// Accelerometer bias, m/s² (body frame).
    pub accel_bias: Vector3<f64>,
    /// Position of the body (IMU) in the world frame, m.
    pub position: Vector3<f64>,
}

impl Default for ImuState {
    fn default() -> Self {
        Self {
            orientation: UnitQuaternion::identity(),
            gyro_bias: Vector3::zeros(),
            velocity: Vector3::zeros(),
            accel_bias: Vector3::zeros(),
            position: Vector3::zeros(),
        }
    }
}

impl ImuState {
    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.orientation.coords.iter().all(|x| x.is_finite())
            && [
                self.gyro_bias,
                self.velocity,
                self.accel_bias,
                self.position,
            ]
            .iter()
            .all(|v| v.iter().all(|x| x.is_finite()))
    }

    /// The state with the 15-dimensional error `dx` (layout [`THETA`], [`BG`], [`VEL`], [`BA`],
    /// [`POS`]) applied.
    pub fn boxplus(&self, dx: &[f64]) -> Self {
        let v = |i: usize| Vector3::new(dx[i], dx[i + 1], dx[i + 2]);
        Self {
            orientation: UnitQuaternion::from_scaled_axis(v(THETA)) * self.orientation,
            gyro_bias: self.gyro_bias + v(BG),
            velocity: self.velocity + v(VEL),
            accel_bias: self.accel_bias + v(BA),
            position: self.position + v(POS),
        }
    }
}

/// A stochastic clone of the IMU pose at a frame time (paper eq. 5, with the IMU pose in place
/// of the camera pose; the camera pose follows from the extrinsics).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloneState {
    /// Frame counter of the frame that created the clone.
    pub id: u64,
    /// Frame time, s.
    pub stamp: f64,
    /// `R_wb` at the frame time.
    pub orientation: UnitQuaternion<f64>,
    /// Body position at the frame time, world frame, m.
    pub position: Vector3<f64>,
    /// Position at augmentation (first estimate), used by the OC-EKF.
    pub position_null: Vector3<f64>,
}

/// `[v]×`, the skew-symmetric matrix with `[v]× w = v × w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}
