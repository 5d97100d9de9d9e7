//! Test helpers: an in-memory duplex byte pipe that behaves like a serial port (reads time out
//! when empty, fail with `BrokenPipe` once closed) and frame helpers.
#![allow(dead_code)]

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::sync::{Arc, Mutex};

use vehicle_hal::protocol::frame::{FrameDecoder, MAX_FRAME, RawFrame};
use vehicle_hal::protocol::pcu::{HostMessage, PcuMessage};

#[derive(Default)]
struct Shared {
    a_to_b: VecDeque<u8>,
    b_to_a: VecDeque<u8>,
    closed: bool,
}

/// One end of a [`pipe`].
pub struct PipeEnd {
    shared: Arc<Mutex<Shared>>,
    is_a: bool,
}

/// A connected pair of pipe ends.
pub fn pipe() -> (PipeEnd, PipeEnd) {
    let shared = Arc::new(Mutex::new(Shared::default()));
    (
        PipeEnd {
            shared: Arc::clone(&shared),
            is_a: true,
        },
        PipeEnd {
            shared,
            is_a: false,
        },
    )
}

impl PipeEnd {
    /// Makes both ends fail from now on, like an unplugged USB adapter.
    pub fn close(&self) {
        self.shared.lock().unwrap().closed = true;
    }
}

impl Read for PipeEnd {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let mut s = self.shared.lock().unwrap();
        if s.closed {
            return Err(io::ErrorKind::BrokenPipe.into());
        }
        let q = if self.is_a {
            &mut s.b_to_a
        } else {
            &mut s.a_to_b
        };
        if q.is_empty() {
            return Err(io::ErrorKind::TimedOut.into());
        }
        let n = buf.len().min(q.len());
        for (d, s) in buf.iter_mut().zip(q.drain(..n)) {
            *d = s;
        }
        Ok(n)
    }
}

impl Write for PipeEnd {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let mut s = self.shared.lock().unwrap();
        if s.closed {
            return Err(io::ErrorKind::BrokenPipe.into());
        }
        let q = if self.is_a {
            &mut s.a_to_b
        } else {
            &mut s.b_to_a
        };
        q.extend(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// Plays the PCU by hand: reads the host's messages, writes replies.
pub struct FakePcu {
    pub end: PipeEnd,
    decoder: FrameDecoder,
    seq: u8,
}

impl FakePcu {
    pub fn new(end: PipeEnd) -> Self {
        Self {
            end,
            decoder: FrameDecoder::new(),
            seq: 0,
        }
    }

    /// Every host message received so far (with its frame).
    pub fn receive(&mut self) -> Vec<(RawFrame, HostMessage)> {
        let mut bytes = Vec::new();
        let mut buf = [0u8; 256];
        while let Ok(n) = self.end.read(&mut buf) {
            bytes.extend_from_slice(&buf[..n]);
        }
        let mut out = Vec::new();
        self.decoder
            .decode(&bytes, |f| out.push((f, HostMessage::decode(&f).unwrap())));
        out
    }

    pub fn send(&mut self, m: PcuMessage) {
        let mut buf = [0u8; MAX_FRAME];
        let n = m.encode(self.seq, &mut buf).unwrap();
        self.seq = self.seq.wrapping_add(1);
        self.end.write_all(&buf[..n]).unwrap();
    }
}
