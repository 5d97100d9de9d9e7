//! The link layer shared by the PCU protocol (1) and the encoder-board protocol (2).
//!
//! ```text
//! offset  size  field
//! 0       2     sync       0xA5 0x5A
//! 2       1     version    PROTOCOL_VERSION (1)
//! 3       1     length N   payload bytes, 0..=MAX_PAYLOAD (32)
//! 4       1     type       message type
//! 5       1     seq        sequence number, +1 per frame sent, wraps at 256
//! 6       N     payload    little-endian fields
//! 6+N     2     crc        CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of bytes 2..6+N, little-endian
//! ```
//!
//! [`FrameDecoder`] is a streaming parser: it accepts any byte sequence, never panics, skips
//! garbage until the next sync pattern, and after a CRC failure resumes the search one byte after
//! the rejected sync (so a real frame hidden inside a corrupt one is still found). It hands every
//! valid frame to the caller, in arrival order, however the bytes are chunked. It counts what it
//! rejects in [`DecoderStats`]. It allocates nothing.
//!
//! **Inter-byte timeout.** A partial frame is held until its announced length has arrived. Fed
//! through [`FrameDecoder::decode_at`] and [`FrameDecoder::expire`] (as the drivers and the PCU
//! emulator do), a partial frame that has received no byte for the
//! [inter-byte timeout](DEFAULT_INTER_BYTE_TIMEOUT) (20 ms) is given up: its sync is rejected and
//! the bytes after it are searched again, so a real frame that a stray header swallowed is
//! delivered at most 20 ms late instead of waiting for more bytes.

use std::time::Duration;

/// The two sync bytes that start every frame.
pub const SYNC: [u8; 2] = [0xA5, 0x5A];
/// The protocol version this crate speaks.
pub const PROTOCOL_VERSION: u8 = 1;
/// Largest payload.
pub const MAX_PAYLOAD: usize = 32;
/// Header bytes before the payload.
pub const HEADER_LEN: usize = 6;
/// CRC bytes after the payload.
pub const CRC_LEN: usize = 2;
/// Largest frame on the wire.
pub const MAX_FRAME: usize = HEADER_LEN + MAX_PAYLOAD + CRC_LEN;

/// A partial frame that has received no byte for this long is given up (see the
/// [module docs](self)). Longer than a USB-serial adapter's latency timer (16 ms on FTDI chips),
/// which can split a frame in two, and much shorter than the 100 ms heartbeat.
pub const DEFAULT_INTER_BYTE_TIMEOUT: Duration = Duration::from_millis(20);

const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

/// CRC-16/CCITT-FALSE (also catalogued as CRC-16/IBM-3740) of `bytes`.
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC16.checksum(bytes)
}

/// A frame received intact: header fields and payload (copied, fixed size, `Copy`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawFrame {
    /// Message type.
    pub kind: u8,
    /// Sequence number.
    pub seq: u8,
    len: u8,
    payload: [u8; MAX_PAYLOAD],
}

impl RawFrame {
    /// A frame from its parts; `None` if the payload is longer than [`MAX_PAYLOAD`].
    pub fn new(kind: u8, seq: u8, payload: &[u8]) -> Option<Self> {
        if payload.len() > MAX_PAYLOAD {
            return None;
        }
        let mut buf = [0u8; MAX_PAYLOAD];
        buf[..payload.len()].copy_from_slice(payload);
        Some(Self {
            kind,
            seq,
            len: payload.len() as u8,
            payload: buf,
        })
    }

    /// The payload bytes.
    pub fn payload(&self) -> &[u8] {
        &self.payload[..usize::from(self.len)]
    }

    /// Writes the frame into `out`; returns the number of bytes written.
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, FrameError> {
        encode_frame(self.kind, self.seq, self.payload(), out)
    }
}

/// Errors of frame encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    /// The payload does not fit a frame.
    #[error("payload of {len} bytes exceeds the maximum of {MAX_PAYLOAD}")]
    PayloadTooLong {
        /// Its length.
        len: usize,
    },
    /// The output buffer is too small.
    #[error("output buffer of {available} bytes cannot hold a {needed}-byte frame")]
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
        /// Bytes available.
        available: usize,
    },
}

impl crate::HalError for FrameError {
    fn kind(&self) -> crate::ErrorKind {
        crate::ErrorKind::OutOfRange
    }
}

/// Encodes one frame into `out`; returns its length (`8 + payload.len()`).
pub fn encode_frame(
    kind: u8,
    seq: u8,
    payload: &[u8],
    out: &mut [u8],
) -> Result<usize, FrameError> {
    if payload.len() > MAX_PAYLOAD {
        return Err(FrameError::PayloadTooLong { len: payload.len() });
    }
    let n = HEADER_LEN + payload.len() + CRC_LEN;
    if out.len() < n {
        return Err(FrameError::BufferTooSmall {
            needed: n,
            available: out.len(),
        });
    }
    out[..2].copy_from_slice(&SYNC);
    out[2] = PROTOCOL_VERSION;
    out[3] = payload.len() as u8;
    out[4] = kind;
    out[5] = seq;
    out[HEADER_LEN..HEADER_LEN + payload.len()].copy_from_slice(payload);
    let crc = crc16(&out[2..HEADER_LEN + payload.len()]);
    out[n - CRC_LEN..n].copy_from_slice(&crc.to_le_bytes());
    Ok(n)
}

/// What a [`FrameDecoder`] has rejected so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecoderStats {
    /// Frames accepted.
    pub frames: u64,
    /// Bytes skipped while searching for a sync pattern (garbage, and the first byte of every
    /// rejected candidate frame).
    pub skipped_bytes: u64,
    /// Candidate frames whose CRC did not match.
    pub crc_errors: u64,
    /// Candidate frames with a version other than [`PROTOCOL_VERSION`].
    pub version_errors: u64,
    /// Candidate frames whose length field exceeds [`MAX_PAYLOAD`].
    pub length_errors: u64,
    /// Partial frames given up by the inter-byte timeout ([`FrameDecoder::expire`]).
    pub timeouts: u64,
}

const BUF: usize = 2 * MAX_FRAME;

/// Streaming frame parser; see the [module docs](self).
#[derive(Debug, Clone)]
pub struct FrameDecoder {
    buf: [u8; BUF],
    len: usize,
    stats: DecoderStats,
    timeout: Option<Duration>,
    last_byte_at: Option<Duration>,
}

impl Default for FrameDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameDecoder {
    /// An empty decoder with the [`DEFAULT_INTER_BYTE_TIMEOUT`].
    pub fn new() -> Self {
        Self {
            buf: [0; BUF],
            len: 0,
            stats: DecoderStats::default(),
            timeout: Some(DEFAULT_INTER_BYTE_TIMEOUT),
            last_byte_at: None,
        }
    }

    /// Sets the inter-byte timeout used by [`expire`](Self::expire) (`None`: partial frames are
    /// held until completed).
    pub fn with_inter_byte_timeout(mut self, timeout: Option<Duration>) -> Self {
        self.timeout = timeout;
        self
    }

    /// The inter-byte timeout.
    pub fn inter_byte_timeout(&self) -> Option<Duration> {
        self.timeout
    }

    /// Bytes held: a partial frame (or its prefix), always fewer than [`MAX_FRAME`].
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Counters of accepted and rejected input.
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// Forgets any partial frame (for example after a reconnection). Counters are kept.
    pub fn clear(&mut self) {
        self.len = 0;
        self.last_byte_at = None;
    }

    /// Like [`decode`](Self::decode), for bytes received at `now` (on the caller's clock), which
    /// starts the inter-byte timeout of what stays buffered.
    pub fn decode_at(&mut self, bytes: &[u8], now: Duration, on_frame: impl FnMut(RawFrame)) {
        if !bytes.is_empty() {
            self.last_byte_at = Some(now);
        }
        self.decode(bytes, on_frame);
    }

    /// Call when a read at `now` found no new byte: if a partial frame is held and its last byte
    /// arrived at least the inter-byte timeout before `now`, it is given up — its sync is
    /// rejected and every frame complete in the bytes after it is handed to `on_frame`, in
    /// order; nothing stays buffered. Returns whether it gave up a partial frame (counted in
    /// [`DecoderStats::timeouts`]).
    pub fn expire(&mut self, now: Duration, mut on_frame: impl FnMut(RawFrame)) -> bool {
        let (Some(timeout), Some(last)) = (self.timeout, self.last_byte_at) else {
            return false;
        };
        if self.len == 0 || now.saturating_sub(last) < timeout {
            return false;
        }
        self.stats.timeouts += 1;
        // Every byte held is older than the timeout, so every partial candidate is stale.
        while self.len > 0 {
            self.reject_candidate();
            while let Some(frame) = self.next_frame() {
                on_frame(frame);
            }
        }
        true
    }

    /// Feeds `bytes`, calling `on_frame` for every complete valid frame, in order.
    pub fn decode(&mut self, mut bytes: &[u8], mut on_frame: impl FnMut(RawFrame)) {
        while !bytes.is_empty() {
            let n = (BUF - self.len).min(bytes.len());
            self.buf[self.len..self.len + n].copy_from_slice(&bytes[..n]);
            self.len += n;
            bytes = &bytes[n..];
            while let Some(frame) = self.next_frame() {
                on_frame(frame);
            }
        }
    }

    fn drop_front(&mut self, n: usize) {
        self.buf.copy_within(n..self.len, 0);
        self.len -= n;
    }

    /// Scans the buffer; returns a frame if one is complete, otherwise leaves a (possibly empty)
    /// prefix of a frame in the buffer (always shorter than [`MAX_FRAME`]).
    fn next_frame(&mut self) -> Option<RawFrame> {
        loop {
            // Skip to the first possible sync start.
            let start = self.buf[..self.len]
                .iter()
                .position(|&b| b == SYNC[0])
                .unwrap_or(self.len);
            if start > 0 {
                self.stats.skipped_bytes += start as u64;
                self.drop_front(start);
            }
            if self.len < 2 {
                return None;
            }
            if self.buf[1] != SYNC[1] {
                self.reject_candidate();
                continue;
            }
            if self.len < HEADER_LEN {
                return None;
            }
            if self.buf[2] != PROTOCOL_VERSION {
                self.stats.version_errors += 1;
                self.reject_candidate();
                continue;
            }
            let payload_len = usize::from(self.buf[3]);
            if payload_len > MAX_PAYLOAD {
                self.stats.length_errors += 1;
                self.reject_candidate();
                continue;
            }
            let total = HEADER_LEN + payload_len + CRC_LEN;
            if self.len < total {
                return None;
            }
            let body_end = HEADER_LEN + payload_len;
            let received = u16::from_le_bytes([self.buf[body_end], self.buf[body_end + 1]]);
            if crc16(&self.buf[2..body_end]) != received {
                self.stats.crc_errors += 1;
                self.reject_candidate();
                continue;
            }
            let frame = RawFrame::new(self.buf[4], self.buf[5], &self.buf[HEADER_LEN..body_end]);
            self.drop_front(total);
            self.stats.frames += 1;
            return frame;
        }
    }

    /// The byte at the front started no valid frame: skip it and search again from the next.
    fn reject_candidate(&mut self) {
        self.stats.skipped_bytes += 1;
        self.drop_front(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn collect(dec: &mut FrameDecoder, bytes: &[u8]) -> Vec<RawFrame> {
        let mut v = Vec::new();
        dec.decode(bytes, |f| v.push(f));
        v
    }

    #[test]
    fn crc_matches_the_catalogue_check_value() {
        // The standard check value of CRC-16/CCITT-FALSE over "123456789".
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn golden_empty_frame() {
        let mut out = [0u8; MAX_FRAME];
        let n = encode_frame(0x02, 0x07, &[], &mut out).unwrap();
        assert_eq!(&out[..6], &[0xA5, 0x5A, 0x01, 0x00, 0x02, 0x07]);
        assert_eq!(
            u16::from_le_bytes([out[6], out[7]]),
            crc16(&[0x01, 0x00, 0x02, 0x07])
        );
        assert_eq!(n, 8);
    }

    #[test]
    fn resynchronises_after_garbage_and_crc_errors() {
        let mut out = [0u8; MAX_FRAME];
        let n = encode_frame(0x10, 3, &[1, 2, 3, 4], &mut out).unwrap();
        let good = &out[..n];
        let mut corrupt = good.to_vec();
        corrupt[7] ^= 0xFF;
        let mut stream = vec![0x00, 0xA5, 0xA5, 0x13];
        stream.extend_from_slice(&corrupt);
        stream.extend_from_slice(good);
        stream.extend_from_slice(&[0xA5, 0x5A, 0x02]); // wrong version
        stream.extend_from_slice(good);
        let mut dec = FrameDecoder::new();
        let frames = collect(&mut dec, &stream);
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[0].payload(), &[1, 2, 3, 4]);
        let s = dec.stats();
        assert_eq!(s.crc_errors, 1);
        assert_eq!(s.version_errors, 1);
        assert_eq!(s.frames, 2);
    }

    #[test]
    fn finds_a_frame_hidden_inside_a_corrupt_long_one() {
        let mut out = [0u8; MAX_FRAME];
        let n = encode_frame(0x02, 9, &[], &mut out).unwrap();
        // A bogus header announcing 20 payload bytes swallows the real frame.
        let mut stream = vec![0xA5, 0x5A, 0x01, 20, 0x01, 0x00];
        stream.extend_from_slice(&out[..n]);
        stream.extend_from_slice(&[0u8; 14]);
        let mut dec = FrameDecoder::new();
        let frames = collect(&mut dec, &stream);
        assert_eq!(frames.len(), 1);
        assert_eq!(frames[0].seq, 9);
        assert_eq!(dec.stats().crc_errors, 1);
    }

    #[test]
    fn byte_at_a_time_equals_all_at_once() {
        let mut out = [0u8; MAX_FRAME];
        let mut stream = Vec::new();
        for seq in 0..5u8 {
            let n = encode_frame(1, seq, &[seq; 6], &mut out).unwrap();
            stream.extend_from_slice(&out[..n]);
        }
        let mut a = FrameDecoder::new();
        let all = collect(&mut a, &stream);
        let mut b = FrameDecoder::new();
        let mut one = Vec::new();
        for byte in &stream {
            b.decode(std::slice::from_ref(byte), |f| one.push(f));
        }
        assert_eq!(all, one);
        assert_eq!(all.len(), 5);
    }

    #[test]
    fn rejects_oversized_payloads() {
        let mut out = [0u8; 64];
        assert_eq!(
            encode_frame(1, 0, &[0; 33], &mut out),
            Err(FrameError::PayloadTooLong { len: 33 })
        );
        assert!(matches!(
            encode_frame(1, 0, &[0; 4], &mut out[..5]),
            Err(FrameError::BufferTooSmall {
                needed: 12,
                available: 5
            })
        ));
    }
}
