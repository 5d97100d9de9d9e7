//! The traits at the hardware seam: actuators, wheel encoders and an IMU.
//!
//! A controller written against these traits runs unchanged on the real vehicle
//! ([`PcuDriver`](crate::driver::PcuDriver), [`EncoderBoard`](crate::driver::EncoderBoard)) and
//! on the [`SimulatedVehicle`](crate::sim::SimulatedVehicle).

use nalgebra::Vector3;

use crate::command::DriveCommand;

/// The vehicle's actuators, as seen by the autonomy stack.
///
/// ## Errors
/// Every method returns the implementation's error type, classified by
/// [`HalError::kind`](crate::HalError::kind): [`EmergencyStop`](crate::ErrorKind::EmergencyStop) while
/// the emergency stop is latched, [`LinkLost`](crate::ErrorKind::LinkLost) /
/// [`Disconnected`](crate::ErrorKind::Disconnected) when the command cannot reach the vehicle,
/// [`OutOfRange`](crate::ErrorKind::OutOfRange) for NaN or infinite components.
pub trait Actuators {
    /// The implementation's error.
    type Error: crate::HalError;

    /// Sends a drive command. The command is clamped to the configured limits first; the
    /// command actually sent is returned.
    fn drive(&mut self, command: DriveCommand) -> Result<DriveCommand, Self::Error>;

    /// Requests autonomous mode (the vehicle then follows [`drive`](Actuators::drive)).
    fn engage(&mut self) -> Result<(), Self::Error>;

    /// Leaves autonomous mode: the vehicle stops and holds its brake.
    fn disengage(&mut self) -> Result<(), Self::Error>;

    /// Emergency stop: zero speed, full brake, latched until
    /// [`clear_emergency_stop`](Actuators::clear_emergency_stop). Implementations latch the stop
    /// locally even when it cannot be delivered.
    fn emergency_stop(&mut self) -> Result<(), Self::Error>;

    /// Clears a latched emergency stop. The vehicle returns to standby; autonomy must be engaged
    /// again.
    fn clear_emergency_stop(&mut self) -> Result<(), Self::Error>;
}

/// One reading of the two rear-wheel encoders.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EncoderSample {
    /// The board's sequence number of this reading (wraps at 256).
    pub seq: u8,
    /// Time the host received the reading, on the driver's [`Clock`](crate::clock::Clock), s.
    pub stamp: f64,
    /// Time of the reading on the board's own clock, unwrapped, s (µs resolution; its epoch is
    /// the board's start, not the host's).
    pub board_stamp: f64,
    /// Cumulative signed count of the left wheel (forward = positive), unwrapped.
    pub left: i64,
    /// Cumulative signed count of the right wheel (forward = positive), unwrapped.
    pub right: i64,
}

/// Wheel encoders reporting cumulative counts with timestamps.
///
/// Counts are cumulative, so a consumer that only reads the newest sample loses no distance.
pub trait WheelEncoders {
    /// The implementation's error.
    type Error: crate::HalError;

    /// The newest sample not returned before, or `None` if none arrived since the last call.
    fn read_counts(&mut self) -> Result<Option<EncoderSample>, Self::Error>;
}

/// One IMU reading in the IMU's body frame (REP-103: x forward, y left, z up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuReading {
    /// Time of the reading, s.
    pub stamp: f64,
    /// Angular velocity, rad/s.
    pub angular_velocity: Vector3<f64>,
    /// Specific force (acceleration minus gravity; +9.81 m/s² on z at rest), m/s².
    pub linear_acceleration: Vector3<f64>,
}

/// An inertial measurement unit.
pub trait Imu {
    /// The implementation's error.
    type Error: crate::HalError;

    /// The oldest reading not returned before, or `None` if there is none. Readings are
    /// returned in time order, each once.
    fn read_imu(&mut self) -> Result<Option<ImuReading>, Self::Error>;
}
