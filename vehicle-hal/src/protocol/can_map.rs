//! Protocol 3: PCU ↔ CAN devices — a configurable frame map.
//!
//! The PCU talks to three devices: the speed controller of the BLDC motor (ASM), the brake motor
//! driver and the electric power steering (EPS). Each has a command frame (PCU → device) and a
//! status frame (device → PCU). Each frame carries one physical value and one flags byte:
//!
//! * command frames: the set-point and an enable flag (bit 0; a disabled device holds its safe
//!   state: ASM torque off, EPS holds its angle, brake applies the commanded position anyway);
//! * status frames: the measured value and a fault code (0 = healthy).
//!
//! Identifiers, byte positions, widths, byte order, scaling and valid ranges are all fields of
//! [`CanMap`]; [`CanMap::default`] is the documented default map (see `docs/protocols.md`).
//! Every value is checked against its range on encoding *and* decoding.

use embedded_can::{ExtendedId, Id, StandardId};

/// Byte order of a multi-byte signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum ByteOrder {
    /// Least significant byte first ("Intel").
    LittleEndian,
    /// Most significant byte first ("Motorola").
    BigEndian,
}

/// Integer type of a signal on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Width {
    /// Unsigned 8 bits.
    U8,
    /// Signed 8 bits.
    I8,
    /// Unsigned 16 bits.
    U16,
    /// Signed 16 bits.
    I16,
    /// Unsigned 32 bits.
    U32,
    /// Signed 32 bits.
    I32,
}

impl Width {
    /// Bytes occupied.
    pub fn bytes(self) -> usize {
        match self {
            Width::U8 | Width::I8 => 1,
            Width::U16 | Width::I16 => 2,
            Width::U32 | Width::I32 => 4,
        }
    }

    /// Smallest and largest raw value.
    pub fn raw_range(self) -> (i64, i64) {
        match self {
            Width::U8 => (0, u8::MAX.into()),
            Width::I8 => (i8::MIN.into(), i8::MAX.into()),
            Width::U16 => (0, u16::MAX.into()),
            Width::I16 => (i16::MIN.into(), i16::MAX.into()),
            Width::U32 => (0, u32::MAX.into()),
            Width::I32 => (i32::MIN.into(), i32::MAX.into()),
        }
    }

    fn signed(self) -> bool {
        matches!(self, Width::I8 | Width::I16 | Width::I32)
    }
}

/// Where and how one signal sits in a frame: `physical = raw · scale + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct SignalSpec {
    /// First byte of the signal in the data field.
    pub start: u8,
    /// Integer type.
    pub width: Width,
    /// Byte order.
    pub order: ByteOrder,
    /// Physical units per LSB (non-zero).
    pub scale: f64,
    /// Physical value of raw 0.
    pub offset: f64,
    /// Smallest valid physical value.
    pub min: f64,
    /// Largest valid physical value.
    pub max: f64,
}

impl SignalSpec {
    /// A flags byte at `start` (raw = physical, 0..=255).
    pub const fn flags(start: u8) -> Self {
        Self {
            start,
            width: Width::U8,
            order: ByteOrder::LittleEndian,
            scale: 1.0,
            offset: 0.0,
            min: 0.0,
            max: 255.0,
        }
    }

    fn end(&self) -> usize {
        usize::from(self.start) + self.width.bytes()
    }

    /// The valid range in raw units, both ends included: `round((min − offset) / scale)` and
    /// `round((max − offset) / scale)`, ordered (a negative scale swaps them).
    fn raw_bounds(&self) -> (f64, f64) {
        let a = ((self.min - self.offset) / self.scale).round();
        let b = ((self.max - self.offset) / self.scale).round();
        (a.min(b), a.max(b))
    }

    fn validate(
        &self,
        message: CanMessage,
        signal: &'static str,
        dlc: u8,
    ) -> Result<(), CanMapError> {
        let bad = |reason| {
            Err(CanMapError::InvalidMap {
                message,
                signal,
                reason,
            })
        };
        if self.end() > usize::from(dlc) {
            return bad("signal extends past the frame's DLC");
        }
        if !(self.scale.is_finite() && self.scale != 0.0 && self.offset.is_finite()) {
            return bad("scale must be finite and non-zero, offset finite");
        }
        if !(self.min.is_finite() && self.max.is_finite() && self.min <= self.max) {
            return bad("range must be finite with min ≤ max");
        }
        let (lo, hi) = self.width.raw_range();
        for v in [self.min, self.max] {
            let raw = ((v - self.offset) / self.scale).round();
            if raw < lo as f64 || raw > hi as f64 {
                return bad("the valid range does not fit the signal's width");
            }
        }
        Ok(())
    }

    fn encode(
        &self,
        message: CanMessage,
        signal: &'static str,
        value: f64,
        data: &mut [u8; 8],
    ) -> Result<(), CanMapError> {
        // Compared in raw units, ends included, so both ends of every range are exact.
        let raw = ((value - self.offset) / self.scale).round();
        let (raw_min, raw_max) = self.raw_bounds();
        if !(value.is_finite() && raw >= raw_min && raw <= raw_max) {
            return Err(CanMapError::OutOfRange {
                message,
                signal,
                value,
                min: self.min,
                max: self.max,
            });
        }
        let (lo, hi) = self.width.raw_range();
        let raw = (raw as i64).clamp(lo, hi);
        let n = self.width.bytes();
        let bytes = raw.to_le_bytes();
        // `validate` guarantees the signal fits; an unvalidated map gets an error, not a panic.
        let dst =
            data.get_mut(usize::from(self.start)..self.end())
                .ok_or(CanMapError::InvalidMap {
                    message,
                    signal,
                    reason: "signal extends past 8 bytes",
                })?;
        for (i, d) in dst.iter_mut().enumerate() {
            *d = match self.order {
                ByteOrder::LittleEndian => bytes[i],
                ByteOrder::BigEndian => bytes[n - 1 - i],
            };
        }
        Ok(())
    }

    fn decode(
        &self,
        message: CanMessage,
        signal: &'static str,
        data: &[u8],
    ) -> Result<f64, CanMapError> {
        let src = data
            .get(usize::from(self.start)..self.end())
            .ok_or(CanMapError::Truncated {
                message,
                needed: self.end(),
                actual: data.len(),
            })?;
        let n = self.width.bytes();
        let mut raw: u64 = 0;
        for i in 0..n {
            let b = match self.order {
                ByteOrder::LittleEndian => src[n - 1 - i],
                ByteOrder::BigEndian => src[i],
            };
            raw = (raw << 8) | u64::from(b);
        }
        let bits = 8 * n as u32;
        let raw = if self.width.signed() && raw >> (bits - 1) & 1 == 1 {
            raw as i64 - (1i64 << bits)
        } else {
            raw as i64
        };
        let value = raw as f64 * self.scale + self.offset;
        let (raw_min, raw_max) = self.raw_bounds();
        if !(raw as f64 >= raw_min && raw as f64 <= raw_max) {
            return Err(CanMapError::OutOfRange {
                message,
                signal,
                value,
                min: self.min,
                max: self.max,
            });
        }
        // Within the raw range; the clamp only removes the product's rounding at the ends.
        Ok(value.max(self.min).min(self.max))
    }
}

/// One frame of the map: identifier, data length, a value signal and a flags signal.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct MessageLayout {
    /// CAN identifier.
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_impl::can_id"))]
    pub id: Id,
    /// Data length code (bytes sent, 1..=8).
    pub dlc: u8,
    /// The physical value (set-point or measurement).
    pub value: SignalSpec,
    /// The flags byte (enable bit for commands, fault code for statuses).
    pub flags: SignalSpec,
}

/// A frame's identifier and data, ready for any CAN driver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CanPayload {
    /// Identifier.
    pub id: Id,
    data: [u8; 8],
    dlc: u8,
}

impl CanPayload {
    /// The data bytes (`dlc` of them).
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.dlc)]
    }
}

/// The six frames of protocol 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CanMessage {
    /// PCU → ASM: speed set-point, m/s.
    AsmCommand,
    /// ASM → PCU: measured speed, m/s.
    AsmStatus,
    /// PCU → brake driver: brake position 0..1.
    BrakeCommand,
    /// Brake driver → PCU: measured brake position 0..1.
    BrakeStatus,
    /// PCU → EPS: steering angle set-point, rad.
    EpsCommand,
    /// EPS → PCU: measured steering angle, rad.
    EpsStatus,
}

impl CanMessage {
    /// All six, in map order.
    pub const ALL: [CanMessage; 6] = [
        CanMessage::AsmCommand,
        CanMessage::AsmStatus,
        CanMessage::BrakeCommand,
        CanMessage::BrakeStatus,
        CanMessage::EpsCommand,
        CanMessage::EpsStatus,
    ];
}

/// Errors of the CAN frame map.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CanMapError {
    /// A value outside its signal's valid range (or NaN).
    #[error("{message:?}.{signal} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// The frame.
        message: CanMessage,
        /// The signal (`value` or `flags`).
        signal: &'static str,
        /// The offending physical value.
        value: f64,
        /// Range minimum.
        min: f64,
        /// Range maximum.
        max: f64,
    },
    /// A received frame is too short for its signals.
    #[error("{message:?} needs {needed} data bytes, got {actual}")]
    Truncated {
        /// The frame.
        message: CanMessage,
        /// Bytes needed.
        needed: usize,
        /// Bytes received.
        actual: usize,
    },
    /// The map is inconsistent.
    #[error("invalid CAN map entry {message:?}.{signal}: {reason}")]
    InvalidMap {
        /// The frame.
        message: CanMessage,
        /// The signal or field.
        signal: &'static str,
        /// Why.
        reason: &'static str,
    },
}

impl crate::HalError for CanMapError {
    fn kind(&self) -> crate::ErrorKind {
        match self {
            CanMapError::OutOfRange { .. } => crate::ErrorKind::OutOfRange,
            CanMapError::Truncated { .. } => crate::ErrorKind::Corrupt,
            CanMapError::InvalidMap { .. } => crate::ErrorKind::Config,
        }
    }
}

/// The configurable frame map of protocol 3.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct CanMap {
    /// PCU → ASM.
    pub asm_command: MessageLayout,
    /// ASM → PCU.
    pub asm_status: MessageLayout,
    /// PCU → brake driver.
    pub brake_command: MessageLayout,
    /// Brake driver → PCU.
    pub brake_status: MessageLayout,
    /// PCU → EPS.
    pub eps_command: MessageLayout,
    /// EPS → PCU.
    pub eps_status: MessageLayout,
}

/// A standard (11-bit) identifier from a constant; `id` must be ≤ 0x7FF.
pub const fn standard_id(id: u16) -> Id {
    match StandardId::new(id) {
        Some(s) => Id::Standard(s),
        None => Id::Standard(StandardId::MAX),
    }
}

/// An extended (29-bit) identifier; `None` above 0x1FFF_FFFF.
pub fn extended_id(id: u32) -> Option<Id> {
    ExtendedId::new(id).map(Id::Extended)
}

fn layout(id: u16, value: SignalSpec) -> MessageLayout {
    MessageLayout {
        id: standard_id(id),
        dlc: 4,
        value,
        flags: SignalSpec::flags(2),
    }
}

const fn signal(width: Width, order: ByteOrder, scale: f64, min: f64, max: f64) -> SignalSpec {
    SignalSpec {
        start: 0,
        width,
        order,
        scale,
        offset: 0.0,
        min,
        max,
    }
}

impl Default for CanMap {
    /// The default map (500 kbit/s, standard identifiers):
    ///
    /// | frame | id | bytes 0–1 | byte 2 |
    /// |---|---|---|---|
    /// | ASM command | 0x110 | speed `i16` LE, 0.001 m/s, ±5 m/s | bit 0 enable |
    /// | ASM status | 0x111 | speed `i16` LE, 0.001 m/s, ±5 m/s | fault code |
    /// | brake command | 0x120 | position `u16` LE, 0.0001, 0..1 | bit 0 enable |
    /// | brake status | 0x121 | position `u16` LE, 0.0001, 0..1 | fault code |
    /// | EPS command | 0x130 | angle `i16` **BE**, 0.0001 rad, ±0.8 rad | bit 0 enable |
    /// | EPS status | 0x131 | angle `i16` **BE**, 0.0001 rad, ±0.8 rad | fault code |
    ///
    /// All frames have DLC 4 (byte 3 reserved, sent as 0).
    fn default() -> Self {
        let speed = signal(Width::I16, ByteOrder::LittleEndian, 0.001, -5.0, 5.0);
        let brake = signal(Width::U16, ByteOrder::LittleEndian, 1e-4, 0.0, 1.0);
        let angle = signal(Width::I16, ByteOrder::BigEndian, 1e-4, -0.8, 0.8);
        Self {
            asm_command: layout(0x110, speed),
            asm_status: layout(0x111, speed),
            brake_command: layout(0x120, brake),
            brake_status: layout(0x121, brake),
            eps_command: layout(0x130, angle),
            eps_status: layout(0x131, angle),
        }
    }
}

impl CanMap {
    /// The layout of one frame.
    pub fn layout(&self, message: CanMessage) -> &MessageLayout {
        match message {
            CanMessage::AsmCommand => &self.asm_command,
            CanMessage::AsmStatus => &self.asm_status,
            CanMessage::BrakeCommand => &self.brake_command,
            CanMessage::BrakeStatus => &self.brake_status,
            CanMessage::EpsCommand => &self.eps_command,
            CanMessage::EpsStatus => &self.eps_status,
        }
    }

    /// Which frame of the map has identifier `id`, if any.
    pub fn identify(&self, id: Id) -> Option<CanMessage> {
        CanMessage::ALL
            .into_iter()
            .find(|&m| self.layout(m).id == id)
    }

    /// Checks the map: signals inside their DLC and not overlapping, scales finite and non-zero,
    /// ranges representable, identifiers unique.
    pub fn validate(&self) -> Result<(), CanMapError> {
        for (i, &m) in CanMessage::ALL.iter().enumerate() {
            let l = self.layout(m);
            if l.dlc == 0 || l.dlc > 8 {
                return Err(CanMapError::InvalidMap {
                    message: m,
                    signal: "dlc",
                    reason: "DLC must be 1..=8",
                });
            }
            l.value.validate(m, "value", l.dlc)?;
            l.flags.validate(m, "flags", l.dlc)?;
            let (a, b) = (&l.value, &l.flags);
            if usize::from(a.start) < b.end() && usize::from(b.start) < a.end() {
                return Err(CanMapError::InvalidMap {
                    message: m,
                    signal: "flags",
                    reason: "overlaps the value signal",
                });
            }
            if CanMessage::ALL[..i]
                .iter()
                .any(|&o| self.layout(o).id == l.id)
            {
                return Err(CanMapError::InvalidMap {
                    message: m,
                    signal: "id",
                    reason: "identifier used by another frame",
                });
            }
        }
        Ok(())
    }

    /// Encodes frame `message` with its physical `value` and `flags`.
    pub fn encode(
        &self,
        message: CanMessage,
        value: f64,
        flags: u8,
    ) -> Result<CanPayload, CanMapError> {
        let l = self.layout(message);
        let mut data = [0u8; 8];
        l.value.encode(message, "value", value, &mut data)?;
        l.flags
            .encode(message, "flags", f64::from(flags), &mut data)?;
        Ok(CanPayload {
            id: l.id,
            data,
            dlc: l.dlc.min(8),
        })
    }

    /// Decodes the data of frame `message` into its physical value and flags.
    pub fn decode(&self, message: CanMessage, data: &[u8]) -> Result<(f64, u8), CanMapError> {
        let l = self.layout(message);
        let value = l.value.decode(message, "value", data)?;
        let flags = l.flags.decode(message, "flags", data)?;
        // The flags signal's range may be narrower than a byte but never wider (validated).
        Ok((value, flags.clamp(0.0, 255.0) as u8))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_map_is_valid() {
        CanMap::default().validate().unwrap();
    }

    #[test]
    fn eps_is_big_endian_and_asm_little_endian() {
        let map = CanMap::default();
        let p = map.encode(CanMessage::EpsCommand, -0.5, 1).unwrap();
        // -5000 = 0xEC78
        assert_eq!(p.data(), &[0xEC, 0x78, 0x01, 0x00]);
        let p = map.encode(CanMessage::AsmCommand, 1.0, 1).unwrap();
        assert_eq!(p.data(), &[0xE8, 0x03, 0x01, 0x00]);
        assert_eq!(
            map.decode(CanMessage::EpsStatus, &[0xEC, 0x78, 0x00, 0x00])
                .unwrap(),
            (-0.5, 0)
        );
    }

    #[test]
    fn out_of_range_and_truncated_frames_are_typed_errors() {
        let map = CanMap::default();
        assert!(matches!(
            map.encode(CanMessage::BrakeCommand, 1.2, 0),
            Err(CanMapError::OutOfRange { .. })
        ));
        assert!(matches!(
            map.encode(CanMessage::AsmCommand, f64::NAN, 0),
            Err(CanMapError::OutOfRange { .. })
        ));
        // 0x7FFF = 3.2767 rad > 0.8.
        assert!(matches!(
            map.decode(CanMessage::EpsStatus, &[0x7F, 0xFF, 0, 0]),
            Err(CanMapError::OutOfRange { .. })
        ));
        assert!(matches!(
            map.decode(CanMessage::AsmStatus, &[0x00, 0x00]),
            Err(CanMapError::Truncated { .. })
        ));
    }

    #[test]
    fn range_ends_are_inclusive_in_raw_units_and_reserved_bytes_are_ignored() {
        let map = CanMap::default();
        // EPS ±0.8 rad = raw ±8000: both ends accepted, one LSB beyond refused, both ways.
        for (raw, ok) in [
            (8000i16, true),
            (-8000, true),
            (8001, false),
            (-8001, false),
        ] {
            let data = [raw.to_be_bytes()[0], raw.to_be_bytes()[1], 0, 0];
            assert_eq!(
                map.decode(CanMessage::EpsStatus, &data).is_ok(),
                ok,
                "raw {raw}"
            );
            let value = f64::from(raw) * 1e-4;
            assert_eq!(
                map.encode(CanMessage::EpsCommand, value, 1).is_ok(),
                ok,
                "{value}"
            );
        }
        assert_eq!(
            map.decode(CanMessage::EpsStatus, &[0x1F, 0x40, 0, 0])
                .unwrap(),
            (0.8, 0),
            "the end decodes to the limit exactly"
        );
        // Byte 3 (reserved) and bytes past the DLC are ignored on receive.
        assert_eq!(
            map.decode(CanMessage::AsmStatus, &[0xE8, 0x03, 0x00, 0xFF, 0xAA])
                .unwrap(),
            (1.0, 0)
        );
        // A value within half an LSB of an end is the end.
        assert!(map.encode(CanMessage::AsmCommand, 5.0004, 1).is_ok());
        assert!(map.encode(CanMessage::AsmCommand, 5.0006, 1).is_err());
    }

    #[test]
    fn invalid_maps_are_rejected() {
        let mut map = CanMap::default();
        map.eps_status.id = map.asm_command.id;
        assert!(matches!(
            map.validate(),
            Err(CanMapError::InvalidMap { signal: "id", .. })
        ));
        let mut map = CanMap::default();
        map.asm_command.flags.start = 1;
        assert!(matches!(
            map.validate(),
            Err(CanMapError::InvalidMap {
                signal: "flags",
                ..
            })
        ));
        let mut map = CanMap::default();
        map.brake_command.value.max = 10.0; // 100000 LSB does not fit a u16
        assert!(map.validate().is_err());
        let mut map = CanMap::default();
        map.asm_status.value.start = 3;
        assert!(map.validate().is_err());
    }

    #[test]
    fn an_unvalidated_map_errors_instead_of_panicking() {
        let mut map = CanMap::default();
        map.asm_command.value.start = 7;
        map.asm_command.value.width = Width::I32;
        assert!(matches!(
            map.encode(CanMessage::AsmCommand, 0.5, 1),
            Err(CanMapError::InvalidMap { .. })
        ));
        assert!(matches!(
            map.decode(CanMessage::AsmCommand, &[0; 8]),
            Err(CanMapError::Truncated { .. })
        ));
    }
}
