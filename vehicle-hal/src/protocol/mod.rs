//! The three protocols this crate defines (see `docs/protocols.md` for the byte layouts).
//!
//! 1. [`pcu`]: computer ↔ platform control unit over RS232, on the [`frame`] link layer.
//! 2. [`encoder`]: encoder board → computer, a frame every 5 ms on the same link layer.
//! 3. [`can_map`]: PCU ↔ CAN devices (speed controller, brake driver, EPS), a configurable frame
//!    map.

pub mod can_map;
pub mod encoder;
pub mod frame;
pub mod pcu;

/// Errors decoding or encoding a message of protocol 1 or 2.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MessageError {
    /// The frame's type byte is not a message of this protocol.
    #[error("unknown message type 0x{kind:02X}")]
    UnknownType {
        /// The type byte.
        kind: u8,
    },
    /// The payload length does not match the message type.
    #[error("message type 0x{kind:02X} needs a {expected}-byte payload, got {actual}")]
    PayloadLength {
        /// The type byte.
        kind: u8,
        /// Length the type requires.
        expected: usize,
        /// Length received.
        actual: usize,
    },
    /// A field holds a value outside its documented range.
    #[error("field {field} = {value} is out of range: {reason}")]
    OutOfRange {
        /// The field's name as in `docs/protocols.md`.
        field: &'static str,
        /// The offending value (physical unit or raw integer, as received).
        value: f64,
        /// The valid range.
        reason: &'static str,
    },
    /// The frame could not be built.
    #[error(transparent)]
    Frame(#[from] frame::FrameError),
}

impl crate::HalError for MessageError {
    fn kind(&self) -> crate::ErrorKind {
        match self {
            MessageError::UnknownType { .. } | MessageError::PayloadLength { .. } => {
                crate::ErrorKind::Corrupt
            }
            MessageError::OutOfRange { .. } | MessageError::Frame(_) => {
                crate::ErrorKind::OutOfRange
            }
        }
    }
}

/// Converts a physical value to a scaled wire integer in `[min_raw, max_raw]`.
pub(crate) fn to_raw(
    field: &'static str,
    value: f64,
    scale: f64,
    min_raw: i64,
    max_raw: i64,
    reason: &'static str,
) -> Result<i64, MessageError> {
    let raw = (value / scale).round();
    if !raw.is_finite() || raw < min_raw as f64 || raw > max_raw as f64 {
        return Err(MessageError::OutOfRange {
            field,
            value,
            reason,
        });
    }
    Ok(raw as i64)
}

/// Checks the payload length of a frame.
pub(crate) fn expect_len(frame: &frame::RawFrame, expected: usize) -> Result<&[u8], MessageError> {
    let p = frame.payload();
    if p.len() != expected {
        return Err(MessageError::PayloadLength {
            kind: frame.kind,
            expected,
            actual: p.len(),
        });
    }
    Ok(p)
}
