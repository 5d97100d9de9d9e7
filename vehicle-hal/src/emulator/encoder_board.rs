//! The encoder board's side of protocol 2, for emulation and as the reference the firmware
//! follows.

use std::io::{self, Write};

use crate::protocol::encoder::{ENCODER_FRAME_LEN, EncoderFrame};

/// Streams encoder frames to a byte stream, numbering them like the firmware does.
#[derive(Debug)]
pub struct EncoderBoardEmulator<P: Write> {
    port: P,
    seq: u8,
}

impl<P: Write> EncoderBoardEmulator<P> {
    /// An emulator writing to `port`, starting at sequence number 0.
    pub fn new(port: P) -> Self {
        Self { port, seq: 0 }
    }

    /// Sends one frame with board time `board_time_us` and cumulative counts.
    pub fn send(&mut self, board_time_us: u32, left: i32, right: i32) -> io::Result<()> {
        let frame = EncoderFrame {
            seq: self.seq,
            board_time_us,
            left,
            right,
        };
        let mut buf = [0u8; ENCODER_FRAME_LEN];
        let n = frame
            .encode(&mut buf)
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
        self.port.write_all(&buf[..n])?;
        self.port.flush()?;
        self.seq = self.seq.wrapping_add(1);
        Ok(())
    }

    /// The port.
    pub fn port_mut(&mut self) -> &mut P {
        &mut self.port
    }
}
