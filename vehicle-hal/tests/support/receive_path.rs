//! The PCU emulator's whole receive path under arbitrary input, shared by the bounded
//! fuzz-like property test (`tests/fuzz_like.rs`, run by `cargo test`) and the cargo-fuzz target
//! `emulator` (`fuzz/fuzz_targets/emulator.rs`). Uses only the crate's public API.
//!
//! Input layout: byte 0 gives the number `k = 1 + b₀ mod 8` of chunk-size bytes that follow
//! (each `1 + b mod 64`, used cyclically); the rest is the byte stream a host sends. [`check`]
//! panics if a property is violated:
//!
//! 1. nothing panics, whatever the bytes and however they are split;
//! 2. with the clock held still, the stream written at once and written chunk by chunk (a poll
//!    after each chunk) gives byte-identical replies and the same final state;
//! 3. with the clock moving (0–24 ms per chunk, so the 20 ms inter-byte timeout fires), every
//!    reply is a valid PCU message, and the PCU answers every intact host frame exactly once:
//!    replies = frames decoded − reply-type frames ignored.

use std::io::{Read, Write};
use std::time::Duration;

use vehicle_hal::clock::{Clock, ManualClock};
use vehicle_hal::driver::{CanDevices, CanDevicesConfig};
use vehicle_hal::emulator::{PcuEmulator, PcuEmulatorConfig};
use vehicle_hal::memory_can::{MemoryCanBus, MemoryCanPort};
use vehicle_hal::memory_link::{LinkEnd, MemoryLink, Side};
use vehicle_hal::protocol::can_map::CanMap;
use vehicle_hal::protocol::frame::FrameDecoder;
use vehicle_hal::protocol::pcu::PcuMessage;
use vehicle_hal::sim::{
    ImuNoise, SimulatedCanDevices, SimulatedVehicle, SimulatedVehicleConfig, VehicleParams,
};

struct Rig {
    clock: ManualClock,
    emu: PcuEmulator<LinkEnd, MemoryCanPort, ManualClock>,
    devices: SimulatedCanDevices<MemoryCanPort>,
    car: SimulatedVehicle,
    host: LinkEnd,
}

impl Rig {
    fn new() -> Self {
        let clock = ManualClock::new();
        let link = MemoryLink::with_capacity(1 << 16);
        let bus = MemoryCanBus::default();
        let can = CanDevices::new(bus.port(), CanDevicesConfig::default()).expect("valid map");
        let emu = PcuEmulator::new(
            link.device_end(),
            can,
            clock.clone(),
            PcuEmulatorConfig::default(),
        );
        let devices = SimulatedCanDevices::new(bus.port(), CanMap::default()).expect("valid map");
        let sim = SimulatedVehicleConfig {
            imu: ImuNoise::none(),
            ..SimulatedVehicleConfig::default()
        };
        let car = SimulatedVehicle::new(VehicleParams::default(), sim).expect("valid vehicle");
        let mut rig = Self {
            clock,
            emu,
            devices,
            car,
            host: link.host_end(),
        };
        for _ in 0..5 {
            rig.advance(Duration::from_millis(10));
        }
        rig
    }

    fn advance(&mut self, dt: Duration) {
        if !dt.is_zero() {
            self.clock.advance(dt);
            self.car.step(dt.as_secs_f64()).expect("a positive step");
        }
        self.devices.poll(self.clock.now(), &mut self.car);
        self.emu.poll().expect("the memory link never fails here");
    }

    fn drain(&mut self) {
        while self.host.link().queued_for(Side::Device) > 0 {
            self.advance(Duration::ZERO);
        }
        self.advance(Duration::ZERO);
    }

    fn replies(&mut self) -> Vec<u8> {
        let mut out = Vec::new();
        let mut buf = [0u8; 1024];
        while let Ok(n) = self.host.read(&mut buf) {
            out.extend_from_slice(&buf[..n]);
        }
        out
    }

    fn state(&self) -> String {
        let c = self.emu.controller();
        format!(
            "{:?} {:?} {:?} {:?}",
            c.mode(),
            c.flags(),
            self.emu.stats(),
            self.emu.decoder_stats()
        )
    }
}

fn split<'a>(stream: &'a [u8], sizes: &'a [usize]) -> impl Iterator<Item = &'a [u8]> + 'a {
    let mut rest = stream;
    let mut i = 0;
    std::iter::from_fn(move || {
        if rest.is_empty() {
            return None;
        }
        let n = sizes[i % sizes.len()].min(rest.len());
        i += 1;
        let (a, b) = rest.split_at(n);
        rest = b;
        Some(a)
    })
}

/// Runs the properties of the [module docs](self) on `data`.
pub fn check(data: &[u8]) {
    let Some((&b0, rest)) = data.split_first() else {
        return;
    };
    let k = (1 + usize::from(b0) % 8).min(rest.len());
    let (size_bytes, stream) = rest.split_at(k);
    let sizes: Vec<usize> = if size_bytes.is_empty() {
        vec![1]
    } else {
        size_bytes
            .iter()
            .map(|&b| 1 + usize::from(b) % 64)
            .collect()
    };

    // 2. Chunking changes nothing (clock still).
    let mut whole = Rig::new();
    whole.host.write_all(stream).expect("fits the link");
    whole.drain();
    let mut chunked = Rig::new();
    for c in split(stream, &sizes) {
        chunked.host.write_all(c).expect("fits the link");
        chunked.advance(Duration::ZERO);
    }
    chunked.drain();
    assert_eq!(whole.replies(), chunked.replies(), "replies differ");
    assert_eq!(whole.state(), chunked.state(), "final state differs");

    // 3. With time moving: one valid reply per intact host frame.
    let mut timed = Rig::new();
    for c in split(stream, &sizes) {
        timed.host.write_all(c).expect("fits the link");
        timed.advance(Duration::from_millis((c.len() % 25) as u64));
    }
    timed.drain();
    timed.advance(Duration::from_millis(20)); // gives up any partial frame
    let bytes = timed.replies();
    let mut decoder = FrameDecoder::new();
    let mut replies = 0u64;
    decoder.decode(&bytes, |f| {
        PcuMessage::decode(&f).expect("every reply is a valid PCU message");
        replies += 1;
    });
    assert_eq!(decoder.pending(), 0, "a partial reply");
    let (stats, dec) = (timed.emu.stats(), timed.emu.decoder_stats());
    assert_eq!(replies, stats.replies);
    assert_eq!(stats.replies, dec.frames - stats.ignored_replies);
}
