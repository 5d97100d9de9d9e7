//! Simulated ASM, brake driver and EPS on a CAN bus, moving a [`SimulatedVehicle`].

use std::time::Duration;

use crate::clock::to_duration;

use embedded_can::Frame;

use super::SimulatedVehicle;
use crate::driver::ActuatorSetpoints;
use crate::protocol::can_map::{CanMap, CanMapError, CanMessage};

/// One of the three CAN devices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Device {
    /// Speed controller of the BLDC motor.
    Asm,
    /// Brake motor driver.
    Brake,
    /// Electric power steering.
    Eps,
}

impl Device {
    fn index(self) -> usize {
        match self {
            Device::Asm => 0,
            Device::Brake => 1,
            Device::Eps => 2,
        }
    }
}

/// Counters of the simulated devices.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SimulatedDevicesStats {
    /// Command frames decoded.
    pub commands: u64,
    /// Command frames rejected (truncated, out of range).
    pub rejected: u64,
    /// Status frames sent.
    pub statuses: u64,
    /// Times the devices fell back to their safe state because commands stopped.
    pub command_timeouts: u64,
}

/// The three devices as CAN nodes: they decode the PCU's command frames into the vehicle's
/// set-points and report the vehicle's measured speed, brake and steering angle every
/// `status_period`. Like real devices they fall back to a safe state (drive disabled, full
/// brake) when no command arrives for `command_timeout`. Faults and silence can be injected.
pub struct SimulatedCanDevices<B: embedded_can::nb::Can> {
    bus: B,
    map: CanMap,
    status_period: Duration,
    command_timeout: Duration,
    last_status: Option<Duration>,
    last_command: [Option<Duration>; 3],
    setpoints: ActuatorSetpoints,
    silent: [bool; 3],
    fault: [u8; 3],
    stats: SimulatedDevicesStats,
}

impl<B: embedded_can::nb::Can> SimulatedCanDevices<B> {
    /// Devices on `bus` using `map`, reporting every 10 ms, safe after 100 ms without commands.
    pub fn new(bus: B, map: CanMap) -> Result<Self, CanMapError> {
        map.validate()?;
        Ok(Self {
            bus,
            map,
            status_period: Duration::from_millis(10),
            command_timeout: Duration::from_millis(100),
            last_status: None,
            last_command: [None; 3],
            setpoints: ActuatorSetpoints::safe(0.0),
            silent: [false; 3],
            fault: [0; 3],
            stats: SimulatedDevicesStats::default(),
        })
    }

    /// Makes `device` stop sending status frames (a vanished node) or resume.
    pub fn set_silent(&mut self, device: Device, silent: bool) {
        self.silent[device.index()] = silent;
    }

    /// Makes `device` report fault `code` (0 = healthy).
    pub fn set_fault(&mut self, device: Device, code: u8) {
        self.fault[device.index()] = code;
    }

    /// Counters.
    pub fn stats(&self) -> SimulatedDevicesStats {
        self.stats
    }

    /// Receives commands, applies them (or the safe fallback) to `vehicle`, and sends the status
    /// frames when due. Call it before each [`SimulatedVehicle::step`]. `now` is the caller's
    /// clock, s (timeouts are compared in whole nanoseconds).
    pub fn poll(&mut self, now: f64, vehicle: &mut SimulatedVehicle) {
        let now = to_duration(now);
        for _ in 0..64 {
            let frame = match self.bus.receive() {
                Ok(f) => f,
                Err(nb::Error::WouldBlock) => break,
                Err(nb::Error::Other(_)) => continue,
            };
            let Some(message) = self.map.identify(frame.id()) else {
                continue;
            };
            let slot = match message {
                CanMessage::AsmCommand => 0,
                CanMessage::BrakeCommand => 1,
                CanMessage::EpsCommand => 2,
                _ => continue,
            };
            match self.map.decode(message, frame.data()) {
                Ok((value, flags)) => {
                    self.stats.commands += 1;
                    self.last_command[slot] = Some(now);
                    let enable = flags & 1 == 1;
                    match slot {
                        0 => {
                            self.setpoints.speed = value;
                            self.setpoints.enable = enable;
                        }
                        1 => self.setpoints.brake = value,
                        _ => self.setpoints.steering_angle = value,
                    }
                }
                Err(_) => self.stats.rejected += 1,
            }
        }
        let stale =
            |t: Option<Duration>| t.is_none_or(|t| now.saturating_sub(t) >= self.command_timeout);
        let mut applied = self.setpoints;
        if self.last_command.iter().any(|&t| stale(t)) {
            if self.last_command.iter().any(|t| t.is_some()) && self.setpoints.enable {
                self.stats.command_timeouts += 1;
            }
            applied = ActuatorSetpoints::safe(vehicle.state().steering_angle);
            self.setpoints.enable = false;
        }
        vehicle.set_setpoints(applied);
        let due = self
            .last_status
            .is_none_or(|t| now.saturating_sub(t) >= self.status_period);
        if due {
            self.last_status = Some(now);
            let s = vehicle.state();
            for (device, message, value) in [
                (Device::Asm, CanMessage::AsmStatus, s.speed),
                (Device::Brake, CanMessage::BrakeStatus, s.brake),
                (Device::Eps, CanMessage::EpsStatus, s.steering_angle),
            ] {
                if self.silent[device.index()] {
                    continue;
                }
                let layout = self.map.layout(message).value;
                let value = value.clamp(layout.min, layout.max);
                let Ok(payload) = self.map.encode(message, value, self.fault[device.index()])
                else {
                    continue;
                };
                if let Some(frame) = B::Frame::new(payload.id, payload.data())
                    && self.bus.transmit(&frame).is_ok()
                {
                    self.stats.statuses += 1;
                }
            }
        }
    }
}
