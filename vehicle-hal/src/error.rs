//! Portable error classification, in the style of embedded-hal.
//!
//! Every driver in this crate has its own precise `thiserror` error type, and every such type
//! implements [`Error`], which maps it to an [`ErrorKind`]. Generic code (a supervisor, the
//! [`Lifecycle`](crate::lifecycle::Lifecycle) manager, an application's main loop) can react to
//! "the link is lost" or "the emergency stop is latched" without knowing which device said so.

/// What went wrong, independent of the device that reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// No device is connected (the port is closed, the device vanished, reconnection pending).
    Disconnected,
    /// The device is connected but has been silent for longer than its timeout.
    LinkLost,
    /// An operation did not complete in time.
    Timeout,
    /// The bytes received are corrupt (bad CRC, bad framing, truncated payload).
    Corrupt,
    /// A value is out of the range the protocol or the configuration allows (including NaN/inf).
    OutOfRange,
    /// The request is not allowed in the current state (lifecycle transition, not engaged).
    InvalidState,
    /// The emergency stop is latched; only clearing it is accepted.
    EmergencyStop,
    /// A remote transceiver has taken over; autonomy commands are refused.
    RemoteOverride,
    /// A device reported a fault.
    DeviceFault,
    /// The configuration is inconsistent.
    Config,
    /// An operating-system I/O error that none of the kinds above describes.
    Io,
    /// Anything else.
    Other,
}

impl ErrorKind {
    /// A short human-readable description of the kind.
    pub fn description(self) -> &'static str {
        match self {
            ErrorKind::Disconnected => "device disconnected",
            ErrorKind::LinkLost => "link lost",
            ErrorKind::Timeout => "timeout",
            ErrorKind::Corrupt => "corrupt data",
            ErrorKind::OutOfRange => "value out of range",
            ErrorKind::InvalidState => "invalid state",
            ErrorKind::EmergencyStop => "emergency stop latched",
            ErrorKind::RemoteOverride => "remote override active",
            ErrorKind::DeviceFault => "device fault",
            ErrorKind::Config => "invalid configuration",
            ErrorKind::Io => "I/O error",
            ErrorKind::Other => "other error",
        }
    }
}

impl core::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.description())
    }
}

/// An error that can be classified portably.
pub trait Error: std::error::Error {
    /// The portable kind of this error.
    fn kind(&self) -> ErrorKind;
}

impl Error for ErrorKind {
    fn kind(&self) -> ErrorKind {
        *self
    }
}

impl std::error::Error for ErrorKind {}

/// Classifies an I/O error from a serial port.
///
/// Timeouts stay timeouts; "device gone" errors (broken pipe, `EIO` on a vanished USB adapter or
/// a closed pseudo-terminal, not found, not connected) map to [`ErrorKind::Disconnected`].
pub fn io_error_kind(error: &std::io::Error) -> ErrorKind {
    use std::io::ErrorKind as Io;
    match error.kind() {
        Io::TimedOut | Io::WouldBlock => ErrorKind::Timeout,
        Io::BrokenPipe
        | Io::NotFound
        | Io::NotConnected
        | Io::ConnectionReset
        | Io::ConnectionAborted
        | Io::UnexpectedEof
        | Io::PermissionDenied => ErrorKind::Disconnected,
        _ => {
            // EIO (5) is what Linux returns on a tty whose device (USB adapter, pty peer) is gone.
            if error.raw_os_error() == Some(5) {
                ErrorKind::Disconnected
            } else {
                ErrorKind::Io
            }
        }
    }
}
