//! How a driver (re)opens its byte stream.

use std::io::{self, Read, Write};
use std::time::Duration;

/// Opens the byte stream a driver talks over. Drivers call it again after the device vanished,
/// so a USB serial adapter that is unplugged and plugged back in is picked up automatically.
///
/// Any `FnMut() -> io::Result<P>` closure is a connector.
pub trait Connector {
    /// The stream.
    type Port: Read + Write;

    /// Opens the stream. The stream's reads should time out quickly (a few milliseconds): the
    /// drivers poll.
    fn connect(&mut self) -> io::Result<Self::Port>;
}

impl<P: Read + Write, F: FnMut() -> io::Result<P>> Connector for F {
    type Port = P;
    fn connect(&mut self) -> io::Result<P> {
        self()
    }
}

/// Opens a serial port with the `serialport` crate: 8N1, no flow control, DTR left alone.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SerialConnector {
    /// Device path, e.g. `/dev/ttyUSB0` or a stable `/dev/serial/by-id/...` link.
    pub path: String,
    /// Baud rate (115200 for both the PCU and the encoder board by default).
    pub baud_rate: u32,
    /// Read timeout of each poll.
    pub timeout: Duration,
}

impl SerialConnector {
    /// A connector for `path` at 115200 baud with a 2 ms read timeout.
    pub fn new(path: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            baud_rate: 115_200,
            timeout: Duration::from_millis(2),
        }
    }

    /// Sets the baud rate.
    pub fn baud_rate(mut self, baud_rate: u32) -> Self {
        self.baud_rate = baud_rate;
        self
    }

    /// Sets the read timeout.
    pub fn timeout(mut self, timeout: Duration) -> Self {
        self.timeout = timeout;
        self
    }
}

impl Connector for SerialConnector {
    type Port = Box<dyn serialport::SerialPort>;

    fn connect(&mut self) -> io::Result<Self::Port> {
        Ok(serialport::new(&self.path, self.baud_rate)
            .timeout(self.timeout)
            .open()?)
    }
}
