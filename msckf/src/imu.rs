//! IMU samples as the filter consumes them.

use nalgebra::Vector3;

/// One IMU reading in the IMU (body) frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Sample time, seconds, on the same clock as the camera frames.
    pub timestamp: f64,
    /// Angular rate, rad/s, body frame.
    pub gyro: Vector3<f64>,
    /// Specific force (acceleration minus gravity, what an accelerometer measures), m/s², body
    /// frame. At rest with `z` up it reads about `(0, 0, +9.81)`.
    pub accel: Vector3<f64>,
}

impl ImuSample {
    /// A sample from its parts.
    pub fn new(timestamp: f64, gyro: Vector3<f64>, accel: Vector3<f64>) -> Self {
        Self {
            timestamp,
            gyro,
            accel,
        }
    }

    /// Whether the timestamp and all six readings are finite.
    pub fn is_finite(&self) -> bool {
        self.timestamp.is_finite()
            && self.gyro.iter().all(|x| x.is_finite())
            && self.accel.iter().all(|x| x.is_finite())
    }
}
