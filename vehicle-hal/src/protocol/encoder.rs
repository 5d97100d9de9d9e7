//! Protocol 2: encoder board → computer.
//!
//! Every 5 ms the board sends one frame of type [`ENCODER_COUNTS`] on the
//! [`frame`](super::frame) link layer (20 bytes on the wire) with a 12-byte payload:
//!
//! | offset | type | field |
//! |---|---|---|
//! | 0 | `u32` LE | board time, µs since board reset (wraps after 71.6 min) |
//! | 4 | `i32` LE | left wheel cumulative signed count (forward positive) |
//! | 8 | `i32` LE | right wheel cumulative signed count (forward positive) |
//!
//! The frame's sequence number increments by one per frame, so the host can count lost frames.
//! The board computes nothing else (NOTES item 8): odometry lives on the host.

use super::frame::{RawFrame, encode_frame};
use super::{MessageError, expect_len};

/// Message type of an encoder frame.
pub const ENCODER_COUNTS: u8 = 0x10;
/// Length of an encoder frame on the wire.
pub const ENCODER_FRAME_LEN: usize = 20;
/// The board's sampling period, µs.
pub const SAMPLE_PERIOD_US: u32 = 5000;

/// One encoder-board frame as sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct EncoderFrame {
    /// Sequence number (wraps at 256).
    pub seq: u8,
    /// Board time, µs since reset (wraps at 2³²).
    pub board_time_us: u32,
    /// Left cumulative count.
    pub left: i32,
    /// Right cumulative count.
    pub right: i32,
}

impl EncoderFrame {
    /// Encodes the frame into `out` (≥ [`ENCODER_FRAME_LEN`] bytes); returns its length.
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, MessageError> {
        let mut p = [0u8; 12];
        p[0..4].copy_from_slice(&self.board_time_us.to_le_bytes());
        p[4..8].copy_from_slice(&self.left.to_le_bytes());
        p[8..12].copy_from_slice(&self.right.to_le_bytes());
        Ok(encode_frame(ENCODER_COUNTS, self.seq, &p, out)?)
    }

    /// Decodes a received frame.
    pub fn decode(frame: &RawFrame) -> Result<Self, MessageError> {
        if frame.kind != ENCODER_COUNTS {
            return Err(MessageError::UnknownType { kind: frame.kind });
        }
        let p = expect_len(frame, 12)?;
        Ok(Self {
            seq: frame.seq,
            board_time_us: u32::from_le_bytes([p[0], p[1], p[2], p[3]]),
            left: i32::from_le_bytes([p[4], p[5], p[6], p[7]]),
            right: i32::from_le_bytes([p[8], p[9], p[10], p[11]]),
        })
    }
}
