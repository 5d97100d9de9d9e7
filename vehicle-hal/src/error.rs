//! The crate's errors: one top-level [`Error`], and a portable classification in the style of
//! embedded-hal.
//!
//! Every driver in this crate has its own precise `thiserror` error type, and every such type
//! implements [`HalError`], which maps it to an [`ErrorKind`]. Generic code (a supervisor, the
//! [`Lifecycle`](crate::lifecycle::Lifecycle) manager, an application's main loop) can react to
//! "the link is lost" or "the emergency stop is latched" without knowing which device said so.
//!
//! Every one of those errors also converts (`?`) into the crate's [`Error`], so an application
//! that calls several parts of the crate has one error type to handle.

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

/// An error that can be classified portably: the bound of the hardware traits'
/// associated `Error` types (implement it for your own driver's error).
pub trait HalError: std::error::Error {
    /// The portable kind of this error.
    fn kind(&self) -> ErrorKind;
}

impl HalError for ErrorKind {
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

/// Any error of this crate, with the precise error kept in each variant (`?` converts every
/// sub-error into it) and its portable [`ErrorKind`] from [`HalError::kind`].
///
/// The errors generic over a CAN driver's error type ([`CanDevicesError`], [`EmulatorError`],
/// [`LifecycleError`]) are kept boxed in [`Error::Other`], with their kind.
///
/// [`CanDevicesError`]: crate::driver::CanDevicesError
/// [`EmulatorError`]: crate::emulator::EmulatorError
/// [`LifecycleError`]: crate::lifecycle::LifecycleError
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A drive command or the command limits are invalid.
    #[error(transparent)]
    Command(#[from] crate::command::CommandError),
    /// The PCU driver failed.
    #[error(transparent)]
    Pcu(#[from] crate::driver::PcuError),
    /// The encoder board driver failed.
    #[error(transparent)]
    Encoder(#[from] crate::driver::EncoderError),
    /// The composed PCU and encoder board system failed.
    #[error(transparent)]
    System(#[from] crate::system::SystemError),
    /// The simulated vehicle refused a parameter, a step or a command.
    #[error(transparent)]
    SimulatedVehicle(#[from] crate::sim::SimulatedVehicleError),
    /// The CAN frame map is invalid or a value does not fit its frame.
    #[error(transparent)]
    CanMap(#[from] crate::protocol::can_map::CanMapError),
    /// A protocol message is malformed or out of range.
    #[error(transparent)]
    Message(#[from] crate::protocol::MessageError),
    /// A protocol frame is malformed.
    #[error(transparent)]
    Frame(#[from] crate::protocol::frame::FrameError),
    /// The in-memory CAN bus failed.
    #[error(transparent)]
    MemoryCan(#[from] crate::memory_can::MemoryCanError),
    /// The SocketCAN interface failed.
    #[cfg(feature = "socketcan")]
    #[error(transparent)]
    SocketCan(#[from] crate::driver::socketcan::SocketCanError),
    /// An error generic over a driver's error type (CAN devices, the PCU emulator, the
    /// lifecycle manager), boxed.
    #[error("{source}")]
    Other {
        /// Its portable kind.
        kind: ErrorKind,
        /// The error itself.
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
}

/// `Result` with the crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    fn other<E: HalError + Send + Sync + 'static>(e: E) -> Self {
        Error::Other {
            kind: e.kind(),
            source: Box::new(e),
        }
    }
}

impl HalError for Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Error::Command(e) => e.kind(),
            Error::Pcu(e) => e.kind(),
            Error::Encoder(e) => e.kind(),
            Error::System(e) => e.kind(),
            Error::SimulatedVehicle(e) => e.kind(),
            Error::CanMap(e) => e.kind(),
            Error::Message(e) => e.kind(),
            Error::Frame(e) => e.kind(),
            Error::MemoryCan(crate::memory_can::MemoryCanError::Overrun { .. }) => {
                ErrorKind::Corrupt
            }
            Error::MemoryCan(_) => ErrorKind::Io,
            #[cfg(feature = "socketcan")]
            Error::SocketCan(e) => e.kind(),
            Error::Other { kind, .. } => *kind,
        }
    }
}

impl<E> From<crate::driver::CanDevicesError<E>> for Error
where
    E: embedded_can::Error + Send + Sync + 'static,
{
    fn from(e: crate::driver::CanDevicesError<E>) -> Self {
        Error::other(e)
    }
}

impl<E> From<crate::emulator::EmulatorError<E>> for Error
where
    E: embedded_can::Error + Send + Sync + 'static,
{
    fn from(e: crate::emulator::EmulatorError<E>) -> Self {
        Error::other(e)
    }
}

impl<E> From<crate::lifecycle::LifecycleError<E>> for Error
where
    E: HalError + Send + Sync + 'static,
{
    fn from(e: crate::lifecycle::LifecycleError<E>) -> Self {
        Error::other(e)
    }
}
