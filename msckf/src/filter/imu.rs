//! IMU samples as the filter consumes them.

use nalgebra::Vector3;

/// One IMU reading in the IMU (body) frame.
///
/// The field names are vehicle-hal's `ImuReading`'s, so a reading converts field by field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Sample time, seconds, on the same clock as the camera frames.
    pub stamp: f64,
    /// Angular rate, rad/s, body frame.
    pub angular_velocity: Vector3<f64>,
    /// Specific force (acceleration minus gravity, what an accelerometer measures), m/s², body
    /// frame. At rest with `z` up it reads about `(0, 0, +9.81)`.
    pub linear_acceleration: Vector3<f64>,
}

impl ImuSample {
    /// A sample from its parts: time (s), angular rate (rad/s), specific force (m/s²).
    pub fn new(
        stamp: f64,
        angular_velocity: Vector3<f64>,
        linear_acceleration: Vector3<f64>,
    ) -> Self {
        Self {
            stamp,
            angular_velocity,
            linear_acceleration,
        }
    }

    /// Whether the stamp and all six readings are finite.
    pub fn is_finite(&self) -> bool {
        self.stamp.is_finite()
            && self.angular_velocity.iter().all(|x| x.is_finite())
            && self.linear_acceleration.iter().all(|x| x.is_finite())
    }
}
