//! The serial path over real pseudo-terminals (`serialport::TTYPort::pair`): the host's PCU
//! driver against the PCU emulator, the encoder board driver against the board emulator, and
//! reconnection when the device node disappears and comes back.
//!
//! Time is injected (a `ManualClock`), so protocol timing is exact; only the wait for bytes to
//! cross the kernel's pty is real, and every such wait is bounded (5 s, generous for a loaded
//! machine; a healthy run needs microseconds).

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use serialport::{SerialPort, TTYPort};
use vehicle_hal::clock::{Clock, ManualClock};
use vehicle_hal::command::DriveCommand;
use vehicle_hal::driver::{
    CanDevices, CanDevicesConfig, EncoderBoard, EncoderBoardConfig, LinkState, PcuConfig,
    PcuDriver, SerialConnector,
};
use vehicle_hal::emulator::{EncoderBoardEmulator, PcuEmulator, PcuEmulatorConfig};
use vehicle_hal::hardware::{Actuators, WheelEncoders};
use vehicle_hal::memory_can::MemoryCanBus;
use vehicle_hal::protocol::can_map::CanMap;
use vehicle_hal::protocol::pcu::{AckResult, Mode};
use vehicle_hal::sim::{
    SimulatedCanDevices, SimulatedVehicle, SimulatedVehicleConfig, VehicleParams,
};

const MS: Duration = Duration::from_millis(1);
const WAIT: Duration = Duration::from_secs(5);

fn pty_pair() -> (TTYPort, TTYPort) {
    let (mut master, mut slave) = TTYPort::pair().expect("pseudo-terminals are available");
    master.set_timeout(2 * MS).unwrap();
    slave.set_timeout(2 * MS).unwrap();
    (master, slave)
}

/// Repeats `step` until it returns true or `WAIT` of real time passes.
fn wait_for(what: &str, mut step: impl FnMut() -> bool) {
    let start = Instant::now();
    while start.elapsed() < WAIT {
        if step() {
            return;
        }
    }
    panic!("timed out after {WAIT:?} waiting for {what}");
}

fn single_use(port: TTYPort) -> impl FnMut() -> std::io::Result<TTYPort> {
    let mut slot = Some(port);
    move || {
        slot.take()
            .ok_or_else(|| std::io::ErrorKind::NotFound.into())
    }
}

#[test]
fn pcu_driver_talks_to_the_emulator_over_a_pty() {
    let clock = ManualClock::new();
    let (master, slave) = pty_pair();
    let mut garbage_in = master.try_clone_native().unwrap();
    let bus = MemoryCanBus::default();
    let devices = CanDevices::new(bus.port(), CanDevicesConfig::default()).unwrap();
    let mut emu = PcuEmulator::new(master, devices, clock.clone(), PcuEmulatorConfig::default());
    let mut sim_devices = SimulatedCanDevices::new(bus.port(), CanMap::default()).unwrap();
    let mut car =
        SimulatedVehicle::new(VehicleParams::default(), SimulatedVehicleConfig::default()).unwrap();
    let mut host = PcuDriver::new(single_use(slave), clock.clone(), PcuConfig::default()).unwrap();

    // Let the devices report once so the PCU sees them healthy.
    for _ in 0..3 {
        clock.advance(10 * MS);
        sim_devices.poll(clock.now(), &mut car);
        emu.poll().unwrap();
    }
    host.poll();
    wait_for("the status reply", || {
        emu.poll().unwrap();
        host.poll() == LinkState::Up
    });
    assert_eq!(host.status().unwrap().mode, Mode::Standby);

    // Noise on the line before the next reply: counted and skipped.
    garbage_in
        .write_all(&[
            0xA5, 0x5A, 0x01, 0x02, 0x82, 0x00, 0x00, 0x00, 0xBE, 0xEF, 0x00, 0x13,
        ])
        .unwrap();
    host.engage().unwrap();
    wait_for("the engage ack", || {
        emu.poll().unwrap();
        host.poll();
        host.last_ack()
            .is_some_and(|a| a.result == AckResult::Accepted)
    });
    assert_eq!(emu.controller().mode(), Mode::Autonomous);
    assert!(host.decoder_stats().crc_errors >= 1);

    let acks = host.stats().acks;
    host.drive(DriveCommand::new(0.5, 0.0, 0.0)).unwrap();
    wait_for("the drive ack", || {
        emu.poll().unwrap();
        host.poll();
        host.stats().acks > acks
    });
    assert_eq!(host.last_ack().unwrap().result, AckResult::Accepted);
    assert_eq!(emu.decoder_stats().crc_errors, 0);
}

#[test]
fn encoder_board_streams_over_a_pty() {
    let clock = ManualClock::new();
    let (master, slave) = pty_pair();
    let mut board = EncoderBoardEmulator::new(master);
    let mut enc = EncoderBoard::new(
        single_use(slave),
        clock.clone(),
        EncoderBoardConfig::default(),
    );
    enc.poll();
    // 40 frames, every 5 ms of board time, the left count crossing i32::MAX.
    for k in 0..40u32 {
        let left = (i32::MAX - 100).wrapping_add(k as i32 * 7);
        board.send(k * 5000, left, -(k as i32) * 3).unwrap();
    }
    let sent = 40;
    wait_for("40 frames", || {
        clock.advance(MS);
        enc.poll();
        enc.stats().frames == sent
    });
    let s = enc.latest().unwrap();
    assert_eq!(s.left, i64::from(i32::MAX - 100) + 39 * 7);
    assert_eq!(s.right, -39 * 3);
    assert_eq!(
        s.board_stamp,
        Duration::from_micros(39 * 5000).as_secs_f64()
    );
    assert_eq!(enc.stats().dropped_frames, 0);

    // A frame lost on the line: the next one arrives 10 ms of board time later.
    board.send(41 * 5000, 0, 0).unwrap();
    wait_for("the frame after the gap", || {
        clock.advance(MS);
        enc.poll();
        enc.stats().frames == sent + 1
    });
    assert_eq!(enc.stats().dropped_frames, 1);
    assert!(enc.read_counts().unwrap().is_some());
    assert_eq!(enc.read_counts().unwrap(), None);
}

struct TempLink(PathBuf);

impl Drop for TempLink {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn point(link: &TempLink, target: &str) {
    let tmp = link.0.with_extension("new");
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp).unwrap();
    std::fs::rename(&tmp, &link.0).unwrap();
}

#[test]
fn the_pcu_driver_reconnects_when_the_serial_device_disappears_and_comes_back() {
    // A stable device name (like /dev/serial/by-id/...) that points at the current pty.
    let link =
        TempLink(std::env::temp_dir().join(format!("vehicle-hal-pcu-{}", std::process::id())));
    let clock = ManualClock::new();
    let connector = SerialConnector::new(link.0.to_string_lossy()).timeout(2 * MS);
    let mut host = PcuDriver::new(connector, clock.clone(), PcuConfig::default()).unwrap();

    let serve = |master: TTYPort,
                 host: &mut PcuDriver<SerialConnector, ManualClock>,
                 clock: &ManualClock| {
        let bus = MemoryCanBus::default();
        let devices = CanDevices::new(bus.port(), CanDevicesConfig::default()).unwrap();
        let mut emu =
            PcuEmulator::new(master, devices, clock.clone(), PcuEmulatorConfig::default());
        wait_for("the link to come up", || {
            clock.advance(MS);
            host.poll();
            let _ = emu.poll();
            host.link_state() == LinkState::Up
        });
        emu
    };

    assert_eq!(host.poll(), LinkState::Disconnected);
    let (master, slave) = pty_pair();
    point(&link, slave.name().as_deref().unwrap());
    drop(slave);
    let emu = serve(master, &mut host, &clock);

    // The device vanishes.
    drop(emu);
    wait_for("the disconnection", || {
        clock.advance(MS);
        host.poll() == LinkState::Disconnected
    });
    assert_eq!(
        host.drive(DriveCommand::new(0.1, 0.0, 0.0))
            .unwrap_err()
            .to_string(),
        "PCU not connected"
    );

    // It comes back under the same name (another pty behind the link).
    let (master, slave) = pty_pair();
    point(&link, slave.name().as_deref().unwrap());
    drop(slave);
    let _emu = serve(master, &mut host, &clock);
    assert_eq!(host.link_stats().connects, 2);
    assert_eq!(host.link_stats().disconnects, 1);
}

#[test]
fn a_pcu_that_stops_reading_fills_the_line_without_dropping_the_port() {
    use vehicle_hal::{ErrorKind, HalError};
    let clock = ManualClock::new();
    let (mut master, slave) = pty_pair();
    let mut host = PcuDriver::new(single_use(slave), clock.clone(), PcuConfig::default()).unwrap();
    host.poll();
    // Nobody reads the master: the kernel's buffer fills, then writes time out.
    let mut error = None;
    for _ in 0..200_000 {
        if let Err(e) = host.drive(DriveCommand::new(0.1, 0.0, 0.0)) {
            error = Some(e);
            break;
        }
    }
    let error = error.expect("the pty buffer is finite");
    assert_eq!(error.kind(), ErrorKind::Timeout, "{error}");
    assert_ne!(host.link_state(), LinkState::Disconnected);
    assert_eq!(host.link_stats().disconnects, 0);
    // The PCU reads again: the line drains and commands flow.
    let mut buf = [0u8; 4096];
    wait_for("the buffer to drain", || {
        use std::io::Read;
        !matches!(master.read(&mut buf), Ok(n) if n > 0)
    });
    host.drive(DriveCommand::new(0.1, 0.0, 0.0)).unwrap();
}
