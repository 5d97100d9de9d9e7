//! Test helpers: a hand-played PCU over the public in-memory link
//! ([`vehicle_hal::memory_link`]), and frame helpers.
#![allow(dead_code)]

use std::io::{Read, Write};
use std::time::Duration;

use vehicle_hal::clock::{Clock, ManualClock};
use vehicle_hal::driver::{CanDevices, CanDevicesConfig};
use vehicle_hal::emulator::{PcuEmulator, PcuEmulatorConfig};
use vehicle_hal::memory_can::{MemoryCanBus, MemoryCanPort};
use vehicle_hal::memory_link::{MemoryLink, Side};
use vehicle_hal::protocol::can_map::CanMap;
use vehicle_hal::protocol::frame::{FrameDecoder, MAX_FRAME, RawFrame, encode_frame};
use vehicle_hal::protocol::pcu::{HostMessage, PcuMessage};
use vehicle_hal::sim::{
    ImuNoise, SimulatedCanDevices, SimulatedVehicle, SimulatedVehicleConfig, VehicleParams,
};

#[allow(unused_imports)]
pub use vehicle_hal::memory_link::{LinkEnd, pair};

/// Plays the PCU by hand: reads the host's messages, writes replies.
pub struct FakePcu {
    pub end: LinkEnd,
    decoder: FrameDecoder,
    seq: u8,
}

impl FakePcu {
    pub fn new(end: LinkEnd) -> Self {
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

/// The PCU emulator with healthy simulated CAN devices and a vehicle, over a memory link of
/// 64 KiB each way, warmed up for 50 ms. The clock moves only through [`advance`](Self::advance).
pub struct EmulatorRig {
    pub emu: PcuEmulator<LinkEnd, MemoryCanPort, ManualClock>,
    pub host: LinkEnd,
    pub clock: ManualClock,
    pub devices: SimulatedCanDevices<MemoryCanPort>,
    pub car: SimulatedVehicle,
    decoder: FrameDecoder,
}

impl EmulatorRig {
    pub fn new() -> Self {
        Self::with_config(PcuEmulatorConfig::default())
    }

    pub fn with_config(config: PcuEmulatorConfig) -> Self {
        let clock = ManualClock::new();
        let link = MemoryLink::with_capacity(1 << 16);
        let bus = MemoryCanBus::default();
        let can = CanDevices::new(bus.port(), CanDevicesConfig::default()).unwrap();
        let emu = PcuEmulator::new(link.device_end(), can, clock.clone(), config);
        let devices = SimulatedCanDevices::new(bus.port(), CanMap::default()).unwrap();
        let sim = SimulatedVehicleConfig {
            imu: ImuNoise::none(),
            ..SimulatedVehicleConfig::default()
        };
        let car = SimulatedVehicle::new(VehicleParams::default(), sim).unwrap();
        let mut rig = Self {
            emu,
            host: link.host_end(),
            clock,
            devices,
            car,
            decoder: FrameDecoder::new(),
        };
        for _ in 0..5 {
            rig.advance(Duration::from_millis(10));
        }
        assert!(rig.emu.controller().faults().is_empty(), "healthy devices");
        rig
    }

    /// Moves time on by `dt`: devices, emulator, vehicle.
    pub fn advance(&mut self, dt: Duration) {
        self.clock.advance(dt);
        self.devices.poll(self.clock.now(), &mut self.car);
        self.emu.poll().unwrap();
        self.car.step(dt.as_secs_f64()).unwrap();
    }

    /// Polls (without moving time) until everything written has been read.
    pub fn drain(&mut self) {
        while self.host.link().queued_for(Side::Device) > 0 {
            self.emu.poll().unwrap();
        }
        self.emu.poll().unwrap();
    }

    /// Writes a frame of any type and payload.
    pub fn send_raw(&mut self, kind: u8, seq: u8, payload: &[u8]) {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode_frame(kind, seq, payload, &mut buf).unwrap();
        self.host.write_all(&buf[..n]).unwrap();
    }

    /// Writes a host message.
    pub fn send(&mut self, m: HostMessage, seq: u8) {
        let mut buf = [0u8; MAX_FRAME];
        let n = m.encode(seq, &mut buf).unwrap();
        self.host.write_all(&buf[..n]).unwrap();
    }

    /// Every reply received so far and not returned before.
    pub fn replies(&mut self) -> Vec<PcuMessage> {
        let mut out = Vec::new();
        let mut buf = [0u8; 512];
        while let Ok(n) = self.host.read(&mut buf) {
            self.decoder
                .decode(&buf[..n], |f| out.push(PcuMessage::decode(&f).unwrap()));
        }
        out
    }

    /// Sends `m`, lets the emulator handle it, and returns the single reply.
    pub fn request(&mut self, m: HostMessage, seq: u8) -> PcuMessage {
        self.send(m, seq);
        self.drain();
        let r = self.replies();
        assert_eq!(r.len(), 1, "one reply to {m:?}: {r:?}");
        r[0]
    }
}
