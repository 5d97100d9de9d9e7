//! Drivers of the vehicle's devices.
//!
//! * [`PcuDriver`]: the platform control unit over RS232 (protocol 1), host side.
//! * [`EncoderBoard`]: the encoder board over USB serial (protocol 2), host side.
//! * [`CanDevices`]: the ASM, brake driver and EPS over CAN (protocol 3), PCU side, generic over
//!   `embedded_can::nb::Can` (a `socketcan` socket in production, [`MemoryCanBus`](crate::memory_can::MemoryCanBus) in tests).

mod can_devices;
mod connector;
mod encoder_board;
mod link;
mod pcu;
#[cfg(feature = "socketcan")]
pub mod socketcan;

pub use can_devices::{
    ActuatorSetpoints, CanDevices, CanDevicesConfig, CanDevicesError, CanDevicesStats,
    DeviceFeedback, Measured,
};
pub use connector::{Connector, SerialConnector};
pub use encoder_board::{EncoderBoard, EncoderBoardConfig, EncoderBoardStats, EncoderError};
pub(crate) use link::Link;
pub use link::LinkStats;
pub use pcu::{LinkState, PcuConfig, PcuDriver, PcuDriverStats, PcuError};
