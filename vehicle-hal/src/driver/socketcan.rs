//! The production CAN transport: a thin adapter over the `socketcan` crate (feature `socketcan`).
//!
//! [`CanDevices`] is generic over `embedded_can::nb::Can`, which
//! `socketcan::CanSocket` implements directly, so this module only opens the socket in
//! non-blocking mode. It is compiled by CI (`--all-features`) but cannot be exercised here: the
//! kernel of this machine (and of CI) has no SocketCAN. Everything above the socket is tested on
//! [`MemoryCanBus`](crate::memory_can::MemoryCanBus) through the same traits.

use std::io;

use socketcan::Socket;

use super::{CanDevices, CanDevicesConfig, CanDevicesError};

/// Opens the SocketCAN interface `iface` (e.g. `"can0"`) in non-blocking mode.
pub fn open(iface: &str) -> io::Result<socketcan::CanSocket> {
    let socket = socketcan::CanSocket::open(iface)?;
    socket.set_nonblocking(true)?;
    Ok(socket)
}

/// Opens `iface` and wraps it in [`CanDevices`] with `config`.
pub fn open_devices(
    iface: &str,
    config: CanDevicesConfig,
) -> Result<CanDevices<socketcan::CanSocket>, SocketCanError> {
    let socket = open(iface)?;
    Ok(CanDevices::new(socket, config)?)
}

/// Errors opening the SocketCAN devices.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SocketCanError {
    /// The interface could not be opened (absent, down, no SocketCAN in the kernel).
    #[error("cannot open SocketCAN interface: {0}")]
    Open(#[from] io::Error),
    /// The frame map is invalid.
    #[error(transparent)]
    Devices(#[from] CanDevicesError<socketcan::Error>),
}

impl crate::HalError for SocketCanError {
    fn kind(&self) -> crate::ErrorKind {
        match self {
            SocketCanError::Open(e) => crate::error::io_error_kind(e),
            SocketCanError::Devices(e) => e.kind(),
        }
    }
}
