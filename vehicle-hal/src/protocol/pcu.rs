//! Protocol 1: computer ↔ platform control unit (PCU) over RS232.
//!
//! Messages ride on the [`frame`](super::frame) link layer. Physical values travel as scaled
//! little-endian integers:
//!
//! | quantity | wire type | LSB | valid range |
//! |---|---|---|---|
//! | speed | `i16` | 0.001 m/s | ±32.767 m/s |
//! | steering angle | `i16` | 0.0001 rad | ±1.5708 rad (±15708) |
//! | brake | `u16` | 0.0001 of full force | 0..=10000 |
//!
//! Scaled fields are rounded half away from zero: `raw = round(value / LSB)` in IEEE double
//! (C's `lround`, Rust's `f64::round`; not banker's rounding, not truncation), so 0.0025 m/s is
//! raw 3 and −0.00025 rad is raw −3.
//!
//! Host → PCU: [`HostMessage`] (drive, heartbeat, engage, disengage, emergency stop, clear).
//! PCU → host: [`PcuMessage`] (a status in reply to every heartbeat, an ack for every other
//! message, a NACK — an ack with a rejecting result — for every intact but malformed one).

use super::frame::{MAX_FRAME, RawFrame, encode_frame};
use super::{MessageError, expect_len, to_raw};
use crate::command::DriveCommand;

/// Message type bytes of protocol 1.
pub mod kind {
    /// Host → PCU: drive set-point.
    pub const DRIVE: u8 = 0x01;
    /// Host → PCU: heartbeat (empty payload); answered by a status.
    pub const HEARTBEAT: u8 = 0x02;
    /// Host → PCU: request autonomous mode.
    pub const ENGAGE: u8 = 0x03;
    /// Host → PCU: leave autonomous mode.
    pub const DISENGAGE: u8 = 0x04;
    /// Host → PCU: emergency stop (latched).
    pub const EMERGENCY_STOP: u8 = 0x05;
    /// Host → PCU: clear a latched emergency stop.
    pub const CLEAR_EMERGENCY_STOP: u8 = 0x06;
    /// PCU → host: status.
    pub const STATUS: u8 = 0x81;
    /// PCU → host: acknowledgement.
    pub const ACK: u8 = 0x82;

    /// Whether `kind` is a reply type (0x80 and above: PCU → host). The PCU never answers a
    /// frame of a reply type, so a looped-back line cannot ping-pong.
    pub const fn is_reply(kind: u8) -> bool {
        kind >= 0x80
    }
}

/// Speed LSB, m/s.
pub const SPEED_LSB: f64 = 0.001;
/// Steering-angle LSB, rad.
pub const ANGLE_LSB: f64 = 1e-4;
/// Brake LSB, fraction of full force.
pub const BRAKE_LSB: f64 = 1e-4;
/// Largest steering-angle magnitude on the wire, in LSB (π/2 rad).
pub const ANGLE_MAX_RAW: i64 = 15708;
/// Full brake on the wire, in LSB.
pub const BRAKE_MAX_RAW: i64 = 10000;

fn encode_drive_fields(c: &DriveCommand) -> Result<[u8; 6], MessageError> {
    let v = to_raw(
        "speed",
        c.speed,
        SPEED_LSB,
        i16::MIN.into(),
        i16::MAX.into(),
        "|v| ≤ 32.767 m/s, finite",
    )?;
    let d = to_raw(
        "steering_angle",
        c.steering_angle,
        ANGLE_LSB,
        -ANGLE_MAX_RAW,
        ANGLE_MAX_RAW,
        "|δ| ≤ π/2 rad, finite",
    )?;
    let b = to_raw(
        "brake",
        c.brake,
        BRAKE_LSB,
        0,
        BRAKE_MAX_RAW,
        "0 ≤ brake ≤ 1, finite",
    )?;
    let mut p = [0u8; 6];
    p[0..2].copy_from_slice(&(v as i16).to_le_bytes());
    p[2..4].copy_from_slice(&(d as i16).to_le_bytes());
    p[4..6].copy_from_slice(&(b as u16).to_le_bytes());
    Ok(p)
}

fn decode_drive_fields(p: &[u8]) -> Result<DriveCommand, MessageError> {
    let v = i16::from_le_bytes([p[0], p[1]]);
    let d = i16::from_le_bytes([p[2], p[3]]);
    let b = u16::from_le_bytes([p[4], p[5]]);
    if i64::from(d).abs() > ANGLE_MAX_RAW {
        return Err(MessageError::OutOfRange {
            field: "steering_angle",
            value: f64::from(d),
            reason: "raw |δ| ≤ 15708",
        });
    }
    if i64::from(b) > BRAKE_MAX_RAW {
        return Err(MessageError::OutOfRange {
            field: "brake",
            value: f64::from(b),
            reason: "raw brake ≤ 10000",
        });
    }
    Ok(DriveCommand {
        speed: f64::from(v) * SPEED_LSB,
        steering_angle: f64::from(d) * ANGLE_LSB,
        brake: f64::from(b) * BRAKE_LSB,
    })
}

/// Rounds a command to what the wire can carry (the value the receiver decodes).
pub fn quantize(command: DriveCommand) -> DriveCommand {
    DriveCommand {
        speed: (command.speed / SPEED_LSB).round() * SPEED_LSB,
        steering_angle: (command.steering_angle / ANGLE_LSB).round() * ANGLE_LSB,
        brake: (command.brake / BRAKE_LSB).round() * BRAKE_LSB,
    }
}

/// A message from the host to the PCU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HostMessage {
    /// Drive set-point (payload 6 bytes: speed `i16`, steering `i16`, brake `u16`).
    Drive(DriveCommand),
    /// Keep-alive; the PCU answers with a [`PcuMessage::Status`].
    Heartbeat,
    /// Request autonomous mode.
    Engage,
    /// Leave autonomous mode.
    Disengage,
    /// Emergency stop, latched in the PCU.
    EmergencyStop,
    /// Clear the latched emergency stop.
    ClearEmergencyStop,
}

impl HostMessage {
    /// The message's type byte.
    pub fn kind(&self) -> u8 {
        match self {
            HostMessage::Drive(_) => kind::DRIVE,
            HostMessage::Heartbeat => kind::HEARTBEAT,
            HostMessage::Engage => kind::ENGAGE,
            HostMessage::Disengage => kind::DISENGAGE,
            HostMessage::EmergencyStop => kind::EMERGENCY_STOP,
            HostMessage::ClearEmergencyStop => kind::CLEAR_EMERGENCY_STOP,
        }
    }

    /// Encodes the message as a frame with sequence number `seq` into `out`
    /// (at least [`MAX_FRAME`] bytes is always enough); returns the frame length.
    pub fn encode(&self, seq: u8, out: &mut [u8]) -> Result<usize, MessageError> {
        let n = match self {
            HostMessage::Drive(c) => encode_frame(kind::DRIVE, seq, &encode_drive_fields(c)?, out)?,
            other => encode_frame(other.kind(), seq, &[], out)?,
        };
        Ok(n)
    }

    /// Decodes a received frame.
    pub fn decode(frame: &RawFrame) -> Result<Self, MessageError> {
        Ok(match frame.kind {
            kind::DRIVE => HostMessage::Drive(decode_drive_fields(expect_len(frame, 6)?)?),
            kind::HEARTBEAT => {
                expect_len(frame, 0)?;
                HostMessage::Heartbeat
            }
            kind::ENGAGE => {
                expect_len(frame, 0)?;
                HostMessage::Engage
            }
            kind::DISENGAGE => {
                expect_len(frame, 0)?;
                HostMessage::Disengage
            }
            kind::EMERGENCY_STOP => {
                expect_len(frame, 0)?;
                HostMessage::EmergencyStop
            }
            kind::CLEAR_EMERGENCY_STOP => {
                expect_len(frame, 0)?;
                HostMessage::ClearEmergencyStop
            }
            k => return Err(MessageError::UnknownType { kind: k }),
        })
    }
}

/// The PCU's operating mode. Exhaustive on purpose: it is a wire value of protocol 1 (a new mode
/// is a new protocol version), so a `match` over it stays complete.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    /// Not autonomous: zero speed, brake held, commands from the host refused.
    Standby = 0,
    /// Following the host's drive commands.
    Autonomous = 1,
    /// Emergency stop latched: zero speed, full brake.
    EmergencyStop = 2,
    /// The remote transceiver drives the vehicle; host commands refused.
    RemoteOverride = 3,
}

impl Mode {
    fn from_u8(v: u8) -> Result<Self, MessageError> {
        Ok(match v {
            0 => Mode::Standby,
            1 => Mode::Autonomous,
            2 => Mode::EmergencyStop,
            3 => Mode::RemoteOverride,
            _ => {
                return Err(MessageError::OutOfRange {
                    field: "mode",
                    value: f64::from(v),
                    reason: "mode is 0..=3",
                });
            }
        })
    }
}

macro_rules! bit_set {
    ($(#[$doc:meta])* $name:ident($t:ty) { $($(#[$bdoc:meta])* $bit:ident = $val:expr;)* }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
        pub struct $name(pub $t);
        impl $name {
            $($(#[$bdoc])* pub const $bit: $name = $name($val);)*
            /// Every defined bit.
            pub const ALL: $name = $name(0 $(| $val)*);
            /// Whether every bit of `other` is set.
            pub fn contains(self, other: $name) -> bool {
                self.0 & other.0 == other.0
            }
            /// Sets or clears the bits of `other`.
            pub fn set(&mut self, other: $name, on: bool) {
                if on { self.0 |= other.0 } else { self.0 &= !other.0 }
            }
            /// Whether no bit is set.
            pub fn is_empty(self) -> bool {
                self.0 == 0
            }
        }
    };
}

bit_set! {
    /// Status flags of the PCU (status byte 1).
    StatusFlags(u8) {
        /// The emergency stop is latched.
        EMERGENCY_STOP_LATCHED = 0x01;
        /// The remote transceiver has overridden autonomy.
        REMOTE_OVERRIDE = 0x02;
        /// The command watchdog tripped since the last engage.
        WATCHDOG_TRIPPED = 0x04;
    }
}

bit_set! {
    /// Device fault flags reported by the PCU (status bytes 8–9).
    FaultFlags(u16) {
        /// No status from the speed controller (ASM) within its timeout.
        ASM_TIMEOUT = 0x0001;
        /// No status from the brake driver within its timeout.
        BRAKE_TIMEOUT = 0x0002;
        /// No status from the EPS within its timeout.
        EPS_TIMEOUT = 0x0004;
        /// The ASM reports a fault.
        ASM_FAULT = 0x0008;
        /// The brake driver reports a fault.
        BRAKE_FAULT = 0x0010;
        /// The EPS reports a fault.
        EPS_FAULT = 0x0020;
        /// The CAN bus refused a frame (bus off, transmit queue full).
        CAN_BUS = 0x0040;
    }
}

/// The PCU's status (payload 10 bytes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PcuStatus {
    /// Operating mode.
    pub mode: Mode,
    /// Status flags.
    pub flags: StatusFlags,
    /// Measured speed reported by the ASM, m/s.
    pub speed: f64,
    /// Measured steering angle reported by the EPS, rad.
    pub steering_angle: f64,
    /// Measured brake position reported by the brake driver, 0..1.
    pub brake: f64,
    /// Device faults.
    pub faults: FaultFlags,
}

impl PcuStatus {
    /// Whether the remote transceiver has overridden autonomy.
    pub fn remote_override(&self) -> bool {
        self.flags.contains(StatusFlags::REMOTE_OVERRIDE)
    }
}

/// Outcome of a host request, carried by an [`Ack`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum AckResult {
    /// Accepted and applied.
    Accepted = 0,
    /// Refused: a drive command while not in autonomous mode.
    NotEngaged = 1,
    /// Refused: the emergency stop is latched.
    EmergencyStopLatched = 2,
    /// Refused: the remote transceiver has overridden autonomy.
    RemoteOverride = 3,
    /// Refused: a value outside the PCU's limits.
    OutOfRange = 4,
    /// Refused: a device fault prevents autonomy.
    DeviceFault = 5,
    /// Rejected: the frame was intact but its type is not a host message (NACK).
    UnknownType = 6,
    /// Rejected: the payload length does not match the message type (NACK).
    BadLength = 7,
    /// Rejected: a field is outside its wire range, e.g. steering raw beyond ±15708 or brake
    /// raw beyond 10000 (NACK).
    InvalidField = 8,
}

impl AckResult {
    /// The result a PCU sends for an intact frame that is not a valid host message.
    pub fn for_error(error: &MessageError) -> Self {
        match error {
            MessageError::UnknownType { .. } => AckResult::UnknownType,
            MessageError::PayloadLength { .. } => AckResult::BadLength,
            MessageError::OutOfRange { .. } | MessageError::Frame(_) => AckResult::InvalidField,
        }
    }

    /// Whether the message was rejected as malformed (a NACK: results 6, 7, 8) rather than
    /// refused by the PCU's state or limits (1 to 5).
    pub fn is_nack(self) -> bool {
        matches!(
            self,
            AckResult::UnknownType | AckResult::BadLength | AckResult::InvalidField
        )
    }

    fn from_u8(v: u8) -> Result<Self, MessageError> {
        Ok(match v {
            0 => AckResult::Accepted,
            1 => AckResult::NotEngaged,
            2 => AckResult::EmergencyStopLatched,
            3 => AckResult::RemoteOverride,
            4 => AckResult::OutOfRange,
            5 => AckResult::DeviceFault,
            6 => AckResult::UnknownType,
            7 => AckResult::BadLength,
            8 => AckResult::InvalidField,
            _ => {
                return Err(MessageError::OutOfRange {
                    field: "ack.result",
                    value: f64::from(v),
                    reason: "result is 0..=8",
                });
            }
        })
    }
}

/// Acknowledgement of a host message (payload 3 bytes). The PCU sends exactly one reply to
/// every intact frame of a host type (below 0x80): a [`PcuStatus`] for a valid heartbeat, an
/// `Ack` for everything else — including frames it rejects as malformed (a NACK, see
/// [`AckResult::is_nack`]), so a host can tell a rejected frame from a lost one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Ack {
    /// Type byte of the acknowledged message.
    pub kind: u8,
    /// Sequence number of the acknowledged message.
    pub seq: u8,
    /// What the PCU did with it.
    pub result: AckResult,
}

/// A message from the PCU to the host.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PcuMessage {
    /// Status, in reply to a heartbeat.
    Status(PcuStatus),
    /// Acknowledgement of any other message.
    Ack(Ack),
}

impl PcuMessage {
    /// Encodes the message as a frame with sequence number `seq` into `out`.
    pub fn encode(&self, seq: u8, out: &mut [u8]) -> Result<usize, MessageError> {
        match self {
            PcuMessage::Status(s) => {
                let fields =
                    encode_drive_fields(&DriveCommand::new(s.speed, s.steering_angle, s.brake))?;
                if s.flags.0 & !StatusFlags::ALL.0 != 0 || s.faults.0 & !FaultFlags::ALL.0 != 0 {
                    return Err(MessageError::OutOfRange {
                        field: "status.flags",
                        value: f64::from(s.flags.0),
                        reason: "undefined bits must be zero",
                    });
                }
                let mut p = [0u8; 10];
                p[0] = s.mode as u8;
                p[1] = s.flags.0;
                p[2..8].copy_from_slice(&fields);
                p[8..10].copy_from_slice(&s.faults.0.to_le_bytes());
                Ok(encode_frame(kind::STATUS, seq, &p, out)?)
            }
            PcuMessage::Ack(a) => Ok(encode_frame(
                kind::ACK,
                seq,
                &[a.kind, a.seq, a.result as u8],
                out,
            )?),
        }
    }

    /// Decodes a received frame.
    pub fn decode(frame: &RawFrame) -> Result<Self, MessageError> {
        match frame.kind {
            kind::STATUS => {
                let p = expect_len(frame, 10)?;
                let mode = Mode::from_u8(p[0])?;
                let flags = StatusFlags(p[1]);
                if flags.0 & !StatusFlags::ALL.0 != 0 {
                    return Err(MessageError::OutOfRange {
                        field: "status.flags",
                        value: f64::from(p[1]),
                        reason: "undefined bits must be zero",
                    });
                }
                let measured = decode_drive_fields(&p[2..8])?;
                let faults = FaultFlags(u16::from_le_bytes([p[8], p[9]]));
                if faults.0 & !FaultFlags::ALL.0 != 0 {
                    return Err(MessageError::OutOfRange {
                        field: "status.faults",
                        value: f64::from(faults.0),
                        reason: "undefined bits must be zero",
                    });
                }
                Ok(PcuMessage::Status(PcuStatus {
                    mode,
                    flags,
                    speed: measured.speed,
                    steering_angle: measured.steering_angle,
                    brake: measured.brake,
                    faults,
                }))
            }
            kind::ACK => {
                let p = expect_len(frame, 3)?;
                Ok(PcuMessage::Ack(Ack {
                    kind: p[0],
                    seq: p[1],
                    result: AckResult::from_u8(p[2])?,
                }))
            }
            k => Err(MessageError::UnknownType { kind: k }),
        }
    }
}

/// Buffer size sufficient for any message of protocol 1.
pub const FRAME_BUFFER: usize = MAX_FRAME;
