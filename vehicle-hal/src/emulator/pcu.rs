//! The PCU emulator: protocol 1 on a byte stream, protocol 3 on a CAN bus.

use std::io::{self, ErrorKind as Io, Read, Write};
use std::time::Duration;

use super::controller::{ControllerConfig, PcuController};
use crate::clock::{Clock, now_duration};
use crate::command::DriveCommand;
use crate::driver::{CanDevices, CanDevicesError};
use crate::protocol::MessageError;
use crate::protocol::frame::{
    DEFAULT_INTER_BYTE_TIMEOUT, DecoderStats, FrameDecoder, MAX_FRAME, RawFrame,
};
use crate::protocol::pcu::{Ack, AckResult, FaultFlags, HostMessage, PcuMessage, PcuStatus, kind};
use crate::{ErrorKind, HalError};

/// Configuration of a [`PcuEmulator`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct PcuEmulatorConfig {
    /// The decision logic (watchdog, limits).
    pub controller: ControllerConfig,
    /// Period of the CAN command frames (10 ms by default).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_impl::seconds"))]
    pub can_period: Duration,
    /// A partial host frame with no byte for this long is given up (20 ms by default; `None`
    /// never), see [`FrameDecoder::expire`].
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_impl::optional_seconds"))]
    pub inter_byte_timeout: Option<Duration>,
}

impl Default for PcuEmulatorConfig {
    fn default() -> Self {
        Self {
            controller: ControllerConfig::default(),
            can_period: Duration::from_millis(10),
            inter_byte_timeout: Some(DEFAULT_INTER_BYTE_TIMEOUT),
        }
    }
}

/// Errors of the emulator's I/O.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EmulatorError<E: embedded_can::Error> {
    /// The serial port failed.
    #[error("PCU emulator serial I/O: {0}")]
    Io(#[from] io::Error),
    /// A reply could not be encoded.
    #[error(transparent)]
    Message(#[from] MessageError),
    /// The CAN bus failed.
    #[error(transparent)]
    Can(#[from] CanDevicesError<E>),
}

impl<E: embedded_can::Error> HalError for EmulatorError<E> {
    fn kind(&self) -> ErrorKind {
        match self {
            EmulatorError::Io(e) => crate::error::io_error_kind(e),
            EmulatorError::Message(e) => e.kind(),
            EmulatorError::Can(e) => e.kind(),
        }
    }
}

/// Counters of the emulator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EmulatorStats {
    /// Host messages handled.
    pub messages: u64,
    /// Intact frames that were not valid host messages.
    pub message_errors: u64,
    /// Replies sent.
    pub replies: u64,
    /// CAN set-point cycles sent.
    pub can_cycles: u64,
    /// CAN transmissions that failed.
    pub can_errors: u64,
    /// Malformed host frames answered with a NACK (an [`Ack`] with a rejecting result).
    pub nacks: u64,
    /// Frames of a reply type (0x80 and above) received and ignored (a looped-back line).
    pub ignored_replies: u64,
    /// Host frames whose sequence number was not the previous one + 1 (lost frames, duplicates,
    /// or a host restart). Every one of them is acted on all the same.
    pub seq_gaps: u64,
}

/// Reads per poll are bounded so a babbling host cannot starve the CAN cycle; what is left
/// stays in the port for the next poll (nothing is dropped).
const MAX_READS_PER_POLL: usize = 16;
const READ_CHUNK: usize = 256;

/// Emulates the platform control unit: answers protocol 1 on `port`, runs
/// [`PcuController`], and drives the CAN devices every [`PcuEmulatorConfig::can_period`].
/// Call [`poll`](Self::poll) often (every millisecond or two when real time matters).
pub struct PcuEmulator<P: Read + Write, B: embedded_can::nb::Can, C: Clock> {
    port: P,
    decoder: FrameDecoder,
    devices: CanDevices<B>,
    clock: C,
    config: PcuEmulatorConfig,
    controller: PcuController,
    last_can: Option<Duration>,
    can_failing: bool,
    seq: u8,
    last_host_seq: Option<u8>,
    stats: EmulatorStats,
}

impl<P: Read + Write, B: embedded_can::nb::Can, C: Clock> PcuEmulator<P, B, C>
where
    B::Error: embedded_can::Error,
{
    /// An emulator in standby.
    pub fn new(port: P, devices: CanDevices<B>, clock: C, config: PcuEmulatorConfig) -> Self {
        Self {
            port,
            decoder: FrameDecoder::new().with_inter_byte_timeout(config.inter_byte_timeout),
            devices,
            clock,
            config,
            controller: PcuController::new(config.controller),
            last_can: None,
            can_failing: false,
            seq: 0,
            last_host_seq: None,
            stats: EmulatorStats::default(),
        }
    }

    /// The PCU's logic.
    pub fn controller(&self) -> &PcuController {
        &self.controller
    }

    /// The remote transceiver takes over with `command`, or releases with `None`.
    pub fn set_remote_override(&mut self, command: Option<DriveCommand>) {
        self.controller.set_remote(command);
    }

    /// The CAN devices.
    pub fn devices(&self) -> &CanDevices<B> {
        &self.devices
    }

    /// Counters.
    pub fn stats(&self) -> EmulatorStats {
        self.stats
    }

    /// Counters of the frame decoder.
    pub fn decoder_stats(&self) -> DecoderStats {
        self.decoder.stats()
    }

    /// The status the emulator reports now.
    pub fn status(&self) -> PcuStatus {
        let fb = self.devices.feedback();
        PcuStatus {
            mode: self.controller.mode(),
            flags: self.controller.flags(),
            speed: fb.asm.map_or(0.0, |m| m.value),
            steering_angle: fb.eps.map_or(0.0, |m| m.value),
            brake: fb.brake.map_or(0.0, |m| m.value),
            faults: self.controller.faults(),
        }
    }

    /// Reads and answers the host, runs the watchdog, and sends the CAN set-points when due.
    ///
    /// Every valid frame is acted on, in arrival order, however the bytes were chunked: each is
    /// handled as the decoder completes it. Up to 16 reads of 256 bytes per poll; more stays in
    /// the port for the next poll. A partial frame with no byte for the decoder's inter-byte
    /// timeout is given up (see [`FrameDecoder::expire`]).
    ///
    /// A serial timeout is not an error; any other serial error is returned (the emulator stays
    /// usable: a host that reopens its port is served again). The frames already read are
    /// handled and the CAN cycle runs even when a reply cannot be sent; the first error is
    /// returned.
    pub fn poll(&mut self) -> Result<(), EmulatorError<B::Error>> {
        let now = now_duration(&self.clock);
        self.devices.poll(now.as_secs_f64());
        self.update_faults(now);
        let mut buf = [0u8; READ_CHUNK];
        let mut result = Ok(());
        // The decoder is moved out for the duration so that each frame is handled from its
        // callback (no per-poll frame buffer to overflow, no allocation).
        let mut decoder = std::mem::take(&mut self.decoder);
        let mut keep_first = |r: Result<(), EmulatorError<B::Error>>| {
            if let Err(e) = r
                && result.is_ok()
            {
                result = Err(e);
            }
        };
        for _ in 0..MAX_READS_PER_POLL {
            let n = match self.port.read(&mut buf) {
                Ok(n) => n,
                Err(e) if matches!(e.kind(), Io::TimedOut | Io::WouldBlock) => 0,
                Err(e) if e.kind() == Io::Interrupted => continue,
                Err(e) => {
                    keep_first(Err(EmulatorError::Io(e)));
                    0
                }
            };
            if n == 0 {
                break;
            }
            decoder.decode_at(&buf[..n], now, |f| keep_first(self.handle(f, now)));
            if n < buf.len() {
                break;
            }
        }
        decoder.expire(now, |f| keep_first(self.handle(f, now)));
        self.decoder = decoder;
        let due = self
            .last_can
            .is_none_or(|t| now.saturating_sub(t) >= self.config.can_period);
        if due {
            self.last_can = Some(now);
            if let Some(eps) = self.devices.feedback().eps {
                self.controller.set_measured_steering(eps.value);
            }
            let setpoints = self.controller.tick(now);
            self.stats.can_cycles += 1;
            let sent = self.devices.send(setpoints);
            self.can_failing = sent.is_err();
            if let Err(e) = sent {
                self.stats.can_errors += 1;
                if result.is_ok() {
                    result = Err(EmulatorError::Can(e));
                }
            }
        }
        result
    }

    fn update_faults(&mut self, now: Duration) {
        let mut faults = self.devices.faults(now.as_secs_f64());
        faults.set(FaultFlags::CAN_BUS, self.can_failing);
        self.controller.set_faults(faults);
    }

    fn handle(&mut self, frame: RawFrame, now: Duration) -> Result<(), EmulatorError<B::Error>> {
        if kind::is_reply(frame.kind) {
            // Never answer a reply: a looped-back line must not ping-pong.
            self.stats.ignored_replies += 1;
            return Ok(());
        }
        if self
            .last_host_seq
            .is_some_and(|s| frame.seq != s.wrapping_add(1))
        {
            self.stats.seq_gaps += 1;
        }
        self.last_host_seq = Some(frame.seq);
        let reply = match HostMessage::decode(&frame) {
            Ok(message) => {
                self.stats.messages += 1;
                match self.controller.handle(&message, now) {
                    None => PcuMessage::Status(self.status()),
                    Some(result) => PcuMessage::Ack(Ack {
                        kind: frame.kind,
                        seq: frame.seq,
                        result,
                    }),
                }
            }
            Err(e) => {
                self.stats.message_errors += 1;
                self.stats.nacks += 1;
                PcuMessage::Ack(Ack {
                    kind: frame.kind,
                    seq: frame.seq,
                    result: AckResult::for_error(&e),
                })
            }
        };
        let mut out = [0u8; MAX_FRAME];
        let n = reply.encode(self.seq, &mut out)?;
        self.seq = self.seq.wrapping_add(1);
        self.port.write_all(&out[..n])?;
        self.port.flush()?;
        self.stats.replies += 1;
        Ok(())
    }
}
