//! OMG CDR (XCDR version 1), the encoding ROS 2 puts on the wire and rosbag2 in its bags.
//!
//! A message is a 4-byte encapsulation header — `00 01 00 00` for little-endian (what every ROS 2
//! middleware writes), `00 00 00 00` for big-endian — then its fields in order. Each primitive is
//! aligned to its own size (1, 2, 4 or 8 bytes) counted from the end of the header. A string is
//! a `uint32` length including its terminating NUL, the bytes and the NUL; a sequence `T[]` is a
//! `uint32` count then its elements; a fixed array `T[N]` is its `N` elements; a nested message
//! is its fields, with no padding of its own.

use crate::error::CdrError;

/// The encapsulation header of little-endian CDR.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Writes one CDR message (little-endian).
#[derive(Debug, Clone)]
pub struct Writer {
    buf: Vec<u8>,
}

impl Default for Writer {
    fn default() -> Self {
        Self::new()
    }
}

impl Writer {
    /// An empty message: the encapsulation header only.
    pub fn new() -> Self {
        Self::with_capacity(64)
    }

    /// An empty message with room for `capacity` bytes.
    pub fn with_capacity(capacity: usize) -> Self {
        let mut buf = Vec::with_capacity(capacity.max(4));
        buf.extend_from_slice(&CDR_LE);
        Self { buf }
    }

    fn align(&mut self, n: usize) {
        let offset = self.buf.len() - 4;
        let pad = (n - offset % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// `uint8`, `byte`, `char`.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// `bool` (one byte, 0 or 1).
    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    /// `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// `float32`.
    pub fn f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A sequence's element count. A sequence of more than 2³² − 1 elements cannot be encoded:
    /// the largest count is written and a decoder reports the message truncated.
    pub fn sequence_len(&mut self, n: usize) {
        self.u32(u32::try_from(n).unwrap_or(u32::MAX));
    }

    /// `string` (UTF-8, NUL-terminated).
    pub fn string(&mut self, s: &str) {
        self.sequence_len(s.len() + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// `uint8[]`.
    pub fn bytes(&mut self, data: &[u8]) {
        self.sequence_len(data.len());
        self.buf.extend_from_slice(data);
    }

    /// `float64[N]` (no count).
    pub fn f64_array(&mut self, v: &[f64]) {
        for x in v {
            self.f64(*x);
        }
    }

    /// `float64[]` (count, then the elements).
    pub fn f64_seq(&mut self, v: &[f64]) {
        self.sequence_len(v.len());
        self.f64_array(v);
    }

    /// The encoded message.
    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }
}

/// Reads one CDR message (either byte order).
#[derive(Debug, Clone)]
pub struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> Reader<'a> {
    /// A reader over a whole message, encapsulation header included.
    ///
    /// # Errors
    /// [`CdrError`] when the message is shorter than the header or its encapsulation is not
    /// plain CDR.
    pub fn new(data: &'a [u8]) -> Result<Self, CdrError> {
        let Some(&[e0, e1, _, _]) = data.first_chunk::<4>() else {
            return Err(CdrError::new(
                0,
                "shorter than the 4-byte encapsulation header",
            ));
        };
        let little = match (e0, e1) {
            (0x00, 0x01) => true,
            (0x00, 0x00) => false,
            (a, b) => {
                return Err(CdrError::new(
                    0,
                    format!("encapsulation {a:02x} {b:02x} is not plain CDR (00 00 or 00 01)"),
                ));
            }
        };
        Ok(Self {
            data,
            pos: 4,
            little,
        })
    }

    /// The read position (bytes from the start of the message, header included).
    pub fn position(&self) -> usize {
        self.pos
    }

    /// Bytes left after the read position.
    pub fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    fn align(&mut self, n: usize) {
        let offset = self.pos - 4;
        self.pos += (n - offset % n) % n;
    }

    fn take<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], CdrError> {
        self.align(N);
        let end = self.pos + N;
        let bytes = self
            .data
            .get(self.pos..end)
            .ok_or_else(|| CdrError::new(self.pos, format!("truncated in a {what}")))?;
        self.pos = end;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    /// `uint8`.
    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take::<1>("uint8")?[0])
    }

    /// `bool`.
    pub fn bool(&mut self) -> Result<bool, CdrError> {
        let at = self.pos;
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(CdrError::new(at, format!("bool {v} is neither 0 nor 1"))),
        }
    }

    /// `uint32`.
    pub fn u32(&mut self) -> Result<u32, CdrError> {
        let b = self.take::<4>("uint32")?;
        Ok(if self.little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    /// `int32`.
    pub fn i32(&mut self) -> Result<i32, CdrError> {
        let b = self.take::<4>("int32")?;
        Ok(if self.little {
            i32::from_le_bytes(b)
        } else {
            i32::from_be_bytes(b)
        })
    }

    /// `float32`.
    pub fn f32(&mut self) -> Result<f32, CdrError> {
        let b = self.take::<4>("float32")?;
        Ok(if self.little {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        })
    }

    /// `float64`.
    pub fn f64(&mut self) -> Result<f64, CdrError> {
        let b = self.take::<8>("float64")?;
        Ok(if self.little {
            f64::from_le_bytes(b)
        } else {
            f64::from_be_bytes(b)
        })
    }

    /// A sequence's element count, checked against the bytes left (each element takes at
    /// least `min_size` bytes), so a corrupt count cannot ask for gigabytes.
    pub fn sequence_len(&mut self, min_size: usize) -> Result<usize, CdrError> {
        let at = self.pos;
        let n = self.u32()? as usize;
        if n.saturating_mul(min_size.max(1)) > self.remaining() + 8 {
            return Err(CdrError::new(
                at,
                format!(
                    "sequence of {n} elements does not fit in the {} bytes left",
                    self.remaining()
                ),
            ));
        }
        Ok(n)
    }

    /// `string`.
    pub fn string(&mut self) -> Result<String, CdrError> {
        let at = self.pos;
        let n = self.sequence_len(1)?;
        if n == 0 {
            // Some writers encode the empty string with no terminator.
            return Ok(String::new());
        }
        let bytes = self
            .data
            .get(self.pos..self.pos + n)
            .ok_or_else(|| CdrError::new(at, "truncated in a string"))?;
        self.pos += n;
        let text = bytes.strip_suffix(&[0]).unwrap_or(bytes);
        String::from_utf8(text.to_vec())
            .map_err(|_| CdrError::new(at, "string is not UTF-8".to_string()))
    }

    /// `uint8[]`.
    pub fn bytes(&mut self) -> Result<Vec<u8>, CdrError> {
        let at = self.pos;
        let n = self.sequence_len(1)?;
        let bytes = self
            .data
            .get(self.pos..self.pos + n)
            .ok_or_else(|| CdrError::new(at, "truncated in a byte sequence"))?;
        self.pos += n;
        Ok(bytes.to_vec())
    }

    /// `float64[N]`.
    pub fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64()?;
        }
        Ok(out)
    }

    /// `float64[]`.
    pub fn f64_seq(&mut self) -> Result<Vec<f64>, CdrError> {
        let n = self.sequence_len(8)?;
        (0..n).map(|_| self.f64()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Alignment counts from the end of the header: a uint8 then a float64 pads 7 bytes.
    #[test]
    fn alignment_is_relative_to_the_payload() {
        let mut w = Writer::new();
        w.u8(7);
        w.f64(1.5);
        w.string("ab");
        w.u32(9);
        let b = w.into_bytes();
        assert_eq!(&b[..4], &CDR_LE);
        assert_eq!(b[4], 7);
        assert_eq!(&b[5..12], &[0; 7]);
        assert_eq!(&b[12..20], &1.5f64.to_le_bytes());
        assert_eq!(&b[20..24], &3u32.to_le_bytes());
        assert_eq!(&b[24..27], b"ab\0");
        assert_eq!(b[27], 0, "padding to 4");
        assert_eq!(&b[28..32], &9u32.to_le_bytes());
        let mut r = Reader::new(&b).unwrap();
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.f64().unwrap(), 1.5);
        assert_eq!(r.string().unwrap(), "ab");
        assert_eq!(r.u32().unwrap(), 9);
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn big_endian_is_read() {
        let mut b = vec![0, 0, 0, 0];
        b.extend_from_slice(&[0, 0, 0, 5]);
        b.extend_from_slice(&[0; 4]);
        b.extend_from_slice(&2.0f64.to_be_bytes());
        let mut r = Reader::new(&b).unwrap();
        assert_eq!(r.u32().unwrap(), 5);
        assert_eq!(r.f64().unwrap(), 2.0);
    }

    #[test]
    fn corrupt_input_is_an_error() {
        assert!(Reader::new(&[0, 1]).is_err());
        assert!(Reader::new(&[0, 9, 0, 0]).is_err());
        // A sequence claiming 4 billion elements.
        let mut b = CDR_LE.to_vec();
        b.extend_from_slice(&u32::MAX.to_le_bytes());
        let mut r = Reader::new(&b).unwrap();
        let e = r.bytes().unwrap_err();
        assert!(e.to_string().contains("does not fit"), "{e}");
        // Truncated float.
        let mut r = Reader::new(&[0, 1, 0, 0, 1, 2, 3]).unwrap();
        assert!(r.f64().is_err());
    }
}
