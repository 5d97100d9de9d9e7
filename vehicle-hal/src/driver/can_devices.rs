//! The PCU's driver of the CAN devices (protocol 3): ASM, brake driver, EPS.

use std::time::Duration;

use embedded_can::Frame;

use crate::clock::to_duration;

use crate::protocol::can_map::{CanMap, CanMapError, CanMessage, CanPayload};
use crate::protocol::pcu::FaultFlags;
use crate::{ErrorKind, HalError};

/// Set-points for the three devices, in physical units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorSetpoints {
    /// Speed set-point of the ASM, m/s.
    pub speed: f64,
    /// Steering-angle set-point of the EPS, rad.
    pub steering_angle: f64,
    /// Brake position of the brake driver, 0..1.
    pub brake: f64,
    /// Enable flag sent to the ASM and EPS (the brake driver is always enabled).
    pub enable: bool,
}

impl ActuatorSetpoints {
    /// Zero speed, full brake, drive disabled, steering held at `steering_angle`.
    pub fn safe(steering_angle: f64) -> Self {
        Self {
            speed: 0.0,
            steering_angle,
            brake: 1.0,
            enable: false,
        }
    }
}

/// A measurement reported by one device.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    /// The value (m/s, rad or brake fraction).
    pub value: f64,
    /// The device's fault code (0 = healthy).
    pub fault: u8,
    /// When it arrived (the `now` given to [`CanDevices::poll`]), s.
    pub stamp: f64,
}

/// The latest measurements from the three devices.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DeviceFeedback {
    /// ASM: measured speed.
    pub asm: Option<Measured>,
    /// Brake driver: measured brake position.
    pub brake: Option<Measured>,
    /// EPS: measured steering angle.
    pub eps: Option<Measured>,
}

/// Configuration of [`CanDevices`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct CanDevicesConfig {
    /// The frame map.
    pub map: CanMap,
    /// A device whose last status is older than this is reported as timed out.
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_impl::seconds"))]
    pub status_timeout: Duration,
}

impl Default for CanDevicesConfig {
    fn default() -> Self {
        Self {
            map: CanMap::default(),
            status_timeout: Duration::from_millis(100),
        }
    }
}

/// Errors of [`CanDevices`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CanDevicesError<E: embedded_can::Error> {
    /// A set-point is outside its frame's range, or the map is invalid.
    #[error(transparent)]
    Map(#[from] CanMapError),
    /// The CAN driver failed.
    #[error("CAN bus error: {0:?}")]
    Bus(E),
    /// The transmit queue is full.
    #[error("CAN transmit queue full")]
    TxBusy,
    /// The driver's frame type cannot carry the frame (should not happen with a valid map).
    #[error("the CAN driver cannot build a frame with id {0:?}")]
    UnsupportedFrame(embedded_can::Id),
}

impl<E: embedded_can::Error> HalError for CanDevicesError<E> {
    fn kind(&self) -> ErrorKind {
        match self {
            CanDevicesError::Map(e) => e.kind(),
            CanDevicesError::Bus(e) => match e.kind() {
                embedded_can::ErrorKind::Overrun => ErrorKind::Corrupt,
                _ => ErrorKind::Io,
            },
            CanDevicesError::TxBusy => ErrorKind::Timeout,
            CanDevicesError::UnsupportedFrame(_) => ErrorKind::Config,
        }
    }
}

/// Counters of [`CanDevices`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CanDevicesStats {
    /// Frames transmitted.
    pub sent: u64,
    /// Status frames decoded.
    pub received: u64,
    /// Frames with identifiers outside the map's status frames (ignored).
    pub ignored: u64,
    /// Status frames rejected (truncated, out of range).
    pub decode_errors: u64,
    /// Receive errors reported by the CAN driver (overruns, error frames).
    pub bus_errors: u64,
}

/// Most frames drained per poll (a bus at 500 kbit/s carries about 4 frames per ms).
const MAX_FRAMES_PER_POLL: usize = 64;

/// Sends set-points to, and collects measurements from, the ASM, the brake driver and the EPS
/// over any `embedded_can::nb::Can` implementation.
pub struct CanDevices<B: embedded_can::nb::Can> {
    bus: B,
    config: CanDevicesConfig,
    feedback: DeviceFeedback,
    stats: CanDevicesStats,
}

impl<B: embedded_can::nb::Can> CanDevices<B>
where
    B::Error: embedded_can::Error,
{
    /// Validates the map and takes the bus.
    pub fn new(bus: B, config: CanDevicesConfig) -> Result<Self, CanDevicesError<B::Error>> {
        config.map.validate()?;
        Ok(Self {
            bus,
            config,
            feedback: DeviceFeedback::default(),
            stats: CanDevicesStats::default(),
        })
    }

    /// The frame map.
    pub fn map(&self) -> &CanMap {
        &self.config.map
    }

    /// Encodes all three command frames, then transmits them (nothing is sent if any set-point
    /// is out of range).
    pub fn send(&mut self, setpoints: ActuatorSetpoints) -> Result<(), CanDevicesError<B::Error>> {
        let map = &self.config.map;
        let enable = u8::from(setpoints.enable);
        let frames = [
            map.encode(CanMessage::AsmCommand, setpoints.speed, enable)?,
            map.encode(CanMessage::BrakeCommand, setpoints.brake, 1)?,
            map.encode(CanMessage::EpsCommand, setpoints.steering_angle, enable)?,
        ];
        for payload in &frames {
            self.transmit(payload)?;
        }
        Ok(())
    }

    fn transmit(&mut self, payload: &CanPayload) -> Result<(), CanDevicesError<B::Error>> {
        let frame = B::Frame::new(payload.id, payload.data())
            .ok_or(CanDevicesError::UnsupportedFrame(payload.id))?;
        match self.bus.transmit(&frame) {
            Ok(_) => {
                self.stats.sent += 1;
                Ok(())
            }
            Err(nb::Error::WouldBlock) => Err(CanDevicesError::TxBusy),
            Err(nb::Error::Other(e)) => Err(CanDevicesError::Bus(e)),
        }
    }

    /// Drains received frames and updates the feedback; returns the number of status frames
    /// decoded. Receive errors are counted, not returned: one bad frame must not stop the loop.
    ///
    /// `now` is the caller's clock, s; it becomes the [`Measured::stamp`] of every status decoded.
    pub fn poll(&mut self, now: f64) -> usize {
        let mut decoded = 0;
        for _ in 0..MAX_FRAMES_PER_POLL {
            let frame = match self.bus.receive() {
                Ok(f) => f,
                Err(nb::Error::WouldBlock) => break,
                Err(nb::Error::Other(_)) => {
                    self.stats.bus_errors += 1;
                    continue;
                }
            };
            if frame.is_remote_frame() {
                self.stats.ignored += 1;
                continue;
            }
            let slot = match self.config.map.identify(frame.id()) {
                Some(m @ CanMessage::AsmStatus) => (m, &mut self.feedback.asm),
                Some(m @ CanMessage::BrakeStatus) => (m, &mut self.feedback.brake),
                Some(m @ CanMessage::EpsStatus) => (m, &mut self.feedback.eps),
                _ => {
                    self.stats.ignored += 1;
                    continue;
                }
            };
            match self.config.map.decode(slot.0, frame.data()) {
                Ok((value, fault)) => {
                    *slot.1 = Some(Measured {
                        value,
                        fault,
                        stamp: now,
                    });
                    self.stats.received += 1;
                    decoded += 1;
                }
                Err(_) => self.stats.decode_errors += 1,
            }
        }
        decoded
    }

    /// The latest measurements.
    pub fn feedback(&self) -> DeviceFeedback {
        self.feedback
    }

    /// Timeouts and faults of the devices at time `now`, s (on the clock given to
    /// [`poll`](Self::poll); compared in whole nanoseconds).
    pub fn faults(&self, now: f64) -> FaultFlags {
        let now = to_duration(now);
        let mut flags = FaultFlags::default();
        let timeout = self.config.status_timeout;
        for (m, timeout_flag, fault_flag) in [
            (
                self.feedback.asm,
                FaultFlags::ASM_TIMEOUT,
                FaultFlags::ASM_FAULT,
            ),
            (
                self.feedback.brake,
                FaultFlags::BRAKE_TIMEOUT,
                FaultFlags::BRAKE_FAULT,
            ),
            (
                self.feedback.eps,
                FaultFlags::EPS_TIMEOUT,
                FaultFlags::EPS_FAULT,
            ),
        ] {
            match m {
                Some(m) if now.saturating_sub(to_duration(m.stamp)) < timeout => {
                    flags.set(fault_flag, m.fault != 0)
                }
                _ => flags.set(timeout_flag, true),
            }
        }
        flags
    }

    /// Counters.
    pub fn stats(&self) -> CanDevicesStats {
        self.stats
    }
}
