//! The host's driver of the platform control unit (protocol 1).

use std::io;
use std::time::Duration;

use super::{Connector, Link, LinkStats};
use crate::clock::{Clock, now_duration};
use crate::command::{CommandError, CommandLimiter, CommandLimits, DriveCommand};
use crate::hardware::Actuators;
use crate::lifecycle::HardwareInterface;
use crate::protocol::MessageError;
use crate::protocol::frame::{DEFAULT_INTER_BYTE_TIMEOUT, DecoderStats, MAX_FRAME, RawFrame};
use crate::protocol::pcu::{
    Ack, AckResult, HostMessage, Mode, PcuMessage, PcuStatus, StatusFlags, quantize,
};
use crate::{ErrorKind, HalError};

/// Configuration of a [`PcuDriver`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct PcuConfig {
    /// Period of the heartbeat the driver sends (and of the status replies it expects).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_impl::seconds"))]
    pub heartbeat_period: Duration,
    /// Silence after which the link is reported lost; two heartbeat periods by default.
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_impl::seconds"))]
    pub link_timeout: Duration,
    /// Minimum time between two reconnection attempts.
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_impl::seconds"))]
    pub reconnect_interval: Duration,
    /// Close and reopen a port that has been silent this long (1 s by default; `None` never).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_impl::optional_seconds"))]
    pub reopen_after: Option<Duration>,
    /// Limits every command is clamped to before it is sent.
    pub limits: CommandLimits,
    /// A partial reply with no byte for this long is given up (20 ms by default; `None` never),
    /// see [`FrameDecoder::expire`](crate::protocol::frame::FrameDecoder::expire).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_impl::optional_seconds"))]
    pub inter_byte_timeout: Option<Duration>,
}

impl Default for PcuConfig {
    fn default() -> Self {
        Self {
            heartbeat_period: Duration::from_millis(100),
            link_timeout: Duration::from_millis(200),
            reconnect_interval: Duration::from_millis(250),
            reopen_after: Some(Duration::from_secs(1)),
            limits: CommandLimits::default(),
            inter_byte_timeout: Some(DEFAULT_INTER_BYTE_TIMEOUT),
        }
    }
}

/// State of the link to the PCU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum LinkState {
    /// No port is open.
    Disconnected,
    /// The port is open and the PCU has not answered yet (for less than the link timeout).
    Connecting,
    /// The PCU answered within the link timeout.
    Up,
    /// The port is open but the PCU has been silent for at least the link timeout.
    Lost,
}

/// Errors of the [`PcuDriver`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PcuError {
    /// No port is open (the device is absent or vanished; the driver keeps trying).
    #[error("PCU not connected")]
    Disconnected,
    /// The PCU has been silent for `silent_for`.
    #[error("PCU link lost: no valid frame for {silent_for:?}")]
    LinkLost {
        /// Time since the last valid frame (or since connecting).
        silent_for: Duration,
    },
    /// The emergency stop is latched (by this host or reported by the PCU).
    #[error("emergency stop latched; clear it first")]
    EmergencyStopLatched,
    /// The remote transceiver has overridden autonomy.
    #[error("the remote transceiver has overridden autonomy")]
    RemoteOverride,
    /// The command was invalid (NaN or infinite).
    #[error(transparent)]
    Command(#[from] CommandError),
    /// A message could not be encoded.
    #[error(transparent)]
    Message(#[from] MessageError),
    /// Opening or writing to the port failed; a port that failed is closed and reopened.
    #[error("PCU serial port: {0}")]
    Io(#[from] io::Error),
    /// The configuration is inconsistent.
    #[error("invalid PCU driver configuration: {0}")]
    Config(&'static str),
}

impl HalError for PcuError {
    fn kind(&self) -> ErrorKind {
        match self {
            PcuError::Disconnected => ErrorKind::Disconnected,
            PcuError::LinkLost { .. } => ErrorKind::LinkLost,
            PcuError::EmergencyStopLatched => ErrorKind::EmergencyStop,
            PcuError::RemoteOverride => ErrorKind::RemoteOverride,
            PcuError::Command(e) => e.kind(),
            PcuError::Message(e) => e.kind(),
            PcuError::Io(e) => crate::error::io_error_kind(e),
            PcuError::Config(_) => ErrorKind::Config,
        }
    }
}

/// Counters of the driver beyond those of the link and the decoder.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PcuDriverStats {
    /// Intact frames that were not valid messages (unknown type, bad length, out of range).
    pub message_errors: u64,
    /// Acknowledgements that refused a request.
    pub refused: u64,
    /// Status replies received.
    pub statuses: u64,
    /// Acknowledgements received.
    pub acks: u64,
    /// Frames sent.
    pub sent: u64,
    /// Acknowledgements that rejected a frame as malformed (NACKs, also counted in `refused`).
    pub nacks: u64,
    /// Received frames whose sequence number was not the previous one + 1 (lost replies, or a
    /// PCU restart). Every intact frame is processed all the same.
    pub seq_gaps: u64,
}

/// What the driver has learnt from the PCU's replies.
#[derive(Debug, Default)]
struct Replies {
    last_rx: Option<Duration>,
    status: Option<PcuStatus>,
    last_ack: Option<Ack>,
    last_seq: Option<u8>,
    stats: PcuDriverStats,
}

impl Replies {
    fn handle(&mut self, frame: RawFrame, now: Duration) {
        if self
            .last_seq
            .is_some_and(|s| frame.seq != s.wrapping_add(1))
        {
            self.stats.seq_gaps += 1;
        }
        self.last_seq = Some(frame.seq);
        match PcuMessage::decode(&frame) {
            Ok(PcuMessage::Status(s)) => {
                self.last_rx = Some(now);
                self.stats.statuses += 1;
                self.status = Some(s);
            }
            Ok(PcuMessage::Ack(a)) => {
                self.last_rx = Some(now);
                self.stats.acks += 1;
                if a.result != AckResult::Accepted {
                    self.stats.refused += 1;
                }
                if a.result.is_nack() {
                    self.stats.nacks += 1;
                }
                self.last_ack = Some(a);
            }
            Err(_) => self.stats.message_errors += 1,
        }
    }
}

/// Drives the PCU over any byte stream (a serial port in production).
///
/// Call [`poll`](Self::poll) every control cycle (≥ 20 Hz): it reconnects when needed, reads the
/// PCU's replies, and sends the heartbeat when due. Commands go through [`Actuators`]; each is
/// clamped to [`PcuConfig::limits`] (including the steering rate) before it is encoded.
pub struct PcuDriver<K: Connector, C: Clock> {
    link: Link<K>,
    clock: C,
    config: PcuConfig,
    limiter: CommandLimiter,
    seq: u8,
    rx: Replies,
    last_heartbeat: Option<Duration>,
    estop_latched: bool,
    pending: Option<DriveCommand>,
}

impl<K: Connector, C: Clock> PcuDriver<K, C> {
    /// A driver that will open its port through `connector` on the first [`poll`](Self::poll).
    pub fn new(connector: K, clock: C, config: PcuConfig) -> Result<Self, PcuError> {
        if config.heartbeat_period.is_zero() {
            return Err(PcuError::Config("heartbeat_period must be > 0"));
        }
        if config.link_timeout < config.heartbeat_period {
            return Err(PcuError::Config("link_timeout must be ≥ heartbeat_period"));
        }
        let limiter = CommandLimiter::new(config.limits)?;
        Ok(Self {
            link: Link::new(
                connector,
                config.reconnect_interval,
                config.inter_byte_timeout,
            ),
            clock,
            config,
            limiter,
            seq: 0,
            rx: Replies::default(),
            last_heartbeat: None,
            estop_latched: false,
            pending: None,
        })
    }

    /// Reconnects if needed, processes received replies and sends a heartbeat when due.
    pub fn poll(&mut self) -> LinkState {
        let now = now_duration(&self.clock);
        let was_connected = self.link.is_connected();
        self.link.maintain(now);
        if self.link.is_connected() && !was_connected {
            self.rx.last_rx = None;
            self.rx.last_seq = None;
            self.last_heartbeat = None;
        }
        let had_status = self.rx.status.is_some();
        let rx = &mut self.rx;
        self.link.receive(now, |f| rx.handle(f, now));
        if let (false, Some(s)) = (had_status, self.rx.status) {
            self.limiter
                .reset(Some(s.steering_angle), now.as_secs_f64());
        }
        // Checked after reading, so replies buffered during a long gap between polls count.
        self.link
            .reopen_if_silent(now, self.rx.last_rx, self.config.reopen_after);
        if self.link.is_connected()
            && self
                .last_heartbeat
                .is_none_or(|t| now.saturating_sub(t) >= self.config.heartbeat_period)
        {
            self.last_heartbeat = Some(now);
            let _ = self.send(HostMessage::Heartbeat);
        }
        self.link_state()
    }

    /// The link's state now.
    pub fn link_state(&self) -> LinkState {
        let now = now_duration(&self.clock);
        let Some(since) = self.rx.last_rx.or(self.link.connected_at()) else {
            return LinkState::Disconnected;
        };
        if !self.link.is_connected() {
            LinkState::Disconnected
        } else if now.saturating_sub(since) >= self.config.link_timeout {
            LinkState::Lost
        } else if self.rx.last_rx.is_some() {
            LinkState::Up
        } else {
            LinkState::Connecting
        }
    }

    fn check_link(&self) -> Result<(), PcuError> {
        match self.link_state() {
            LinkState::Disconnected => Err(PcuError::Disconnected),
            LinkState::Lost => Err(PcuError::LinkLost {
                silent_for: now_duration(&self.clock).saturating_sub(
                    self.rx
                        .last_rx
                        .or(self.link.connected_at())
                        .unwrap_or_default(),
                ),
            }),
            LinkState::Connecting | LinkState::Up => Ok(()),
        }
    }

    /// The latest status reported by the PCU.
    pub fn status(&self) -> Option<PcuStatus> {
        self.rx.status
    }

    /// The latest acknowledgement received.
    pub fn last_ack(&self) -> Option<Ack> {
        self.rx.last_ack
    }

    /// Whether the emergency stop is latched on this host or reported latched by the PCU.
    pub fn emergency_stop_latched(&self) -> bool {
        self.estop_latched
            || self.rx.status.is_some_and(|s| {
                s.mode == Mode::EmergencyStop
                    || s.flags.contains(StatusFlags::EMERGENCY_STOP_LATCHED)
            })
    }

    /// Counters of the serial link.
    pub fn link_stats(&self) -> LinkStats {
        self.link.stats()
    }

    /// Counters of the frame decoder (CRC errors, resynchronisations).
    pub fn decoder_stats(&self) -> DecoderStats {
        self.link.decoder_stats()
    }

    /// Counters of the driver.
    pub fn stats(&self) -> PcuDriverStats {
        self.rx.stats
    }

    /// The kind of the last I/O error seen on the link.
    pub fn last_io_error(&self) -> Option<io::ErrorKind> {
        self.link.last_error()
    }

    /// Sets the command [`HardwareInterface::write`] sends each cycle.
    pub fn set_command(&mut self, command: DriveCommand) {
        self.pending = Some(command);
    }

    fn send(&mut self, message: HostMessage) -> Result<u8, PcuError> {
        let mut buf = [0u8; MAX_FRAME];
        let seq = self.seq;
        let n = message.encode(seq, &mut buf)?;
        self.link.send(&buf[..n])?;
        self.seq = self.seq.wrapping_add(1);
        self.rx.stats.sent += 1;
        Ok(seq)
    }
}

impl<K: Connector, C: Clock> Actuators for PcuDriver<K, C> {
    type Error = PcuError;

    fn drive(&mut self, command: DriveCommand) -> Result<DriveCommand, PcuError> {
        if self.emergency_stop_latched() {
            return Err(PcuError::EmergencyStopLatched);
        }
        if self.rx.status.is_some_and(|s| s.remote_override()) {
            return Err(PcuError::RemoteOverride);
        }
        self.check_link()?;
        let limited = self.limiter.limit(command, self.clock.now())?;
        self.send(HostMessage::Drive(limited))?;
        Ok(quantize(limited))
    }

    fn engage(&mut self) -> Result<(), PcuError> {
        if self.emergency_stop_latched() {
            return Err(PcuError::EmergencyStopLatched);
        }
        self.check_link()?;
        self.send(HostMessage::Engage).map(drop)
    }

    fn disengage(&mut self) -> Result<(), PcuError> {
        self.pending = None;
        self.send(HostMessage::Disengage).map(drop)
    }

    fn emergency_stop(&mut self) -> Result<(), PcuError> {
        self.estop_latched = true;
        self.pending = None;
        self.send(HostMessage::EmergencyStop).map(drop)
    }

    fn clear_emergency_stop(&mut self) -> Result<(), PcuError> {
        self.send(HostMessage::ClearEmergencyStop)?;
        self.estop_latched = false;
        Ok(())
    }
}

/// The PCU as a lifecycle-managed component: configure opens the port, activate engages,
/// read polls (and fails on link loss), write sends the command set by
/// [`set_command`](PcuDriver::set_command), deactivate disengages. On error the driver sends a
/// disengage if it still can; if it cannot, the PCU's own watchdog brakes the vehicle.
impl<K: Connector, C: Clock> HardwareInterface for PcuDriver<K, C> {
    type Error = PcuError;

    fn on_configure(&mut self) -> Result<(), PcuError> {
        let now = now_duration(&self.clock);
        if !self.link.is_connected() {
            self.link.connect_now(now)?;
        }
        self.poll();
        Ok(())
    }

    fn on_activate(&mut self) -> Result<(), PcuError> {
        self.engage()
    }

    fn on_deactivate(&mut self) -> Result<(), PcuError> {
        self.disengage()
    }

    fn on_cleanup(&mut self) -> Result<(), PcuError> {
        self.link.disconnect(None);
        self.rx.status = None;
        self.rx.last_rx = None;
        Ok(())
    }

    fn on_error(&mut self) -> Result<(), PcuError> {
        let _ = self.disengage();
        Ok(())
    }

    fn read(&mut self, _now: f64, _period: f64) -> Result<(), PcuError> {
        self.poll();
        self.check_link()
    }

    fn write(&mut self, _now: f64, _period: f64) -> Result<(), PcuError> {
        match self.pending {
            Some(c) => self.drive(c).map(drop),
            None => Ok(()),
        }
    }
}
