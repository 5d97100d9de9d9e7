//! The host's PCU driver against a hand-played PCU over the in-memory link, with the injected
//! clock: heartbeat timing, link-loss detection, clamping, e-stop latching, reconnection.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use std::sync::mpsc;
use std::time::Duration;

use common::{FakePcu, LinkEnd, pair};
use vehicle_hal::clock::{Clock, ManualClock};
use vehicle_hal::command::DriveCommand;
use vehicle_hal::driver::{LinkState, PcuConfig, PcuDriver, PcuError};
use vehicle_hal::hardware::Actuators;
use vehicle_hal::protocol::pcu::{
    FaultFlags, HostMessage, Mode, PcuMessage, PcuStatus, StatusFlags,
};
use vehicle_hal::{ErrorKind, HalError};

const MS: Duration = Duration::from_millis(1);

fn status(mode: Mode, flags: StatusFlags) -> PcuMessage {
    PcuMessage::Status(PcuStatus {
        mode,
        flags,
        speed: 0.0,
        steering_angle: 0.0,
        brake: 1.0,
        faults: FaultFlags::default(),
    })
}

type Driver = PcuDriver<Box<dyn FnMut() -> std::io::Result<LinkEnd>>, ManualClock>;

fn setup() -> (Driver, FakePcu, ManualClock) {
    let clock = ManualClock::new();
    let (host, pcu) = pair();
    let mut slot = Some(host);
    let connector: Box<dyn FnMut() -> std::io::Result<LinkEnd>> = Box::new(move || {
        slot.take()
            .ok_or_else(|| std::io::ErrorKind::NotFound.into())
    });
    let driver = PcuDriver::new(connector, clock.clone(), PcuConfig::default()).unwrap();
    (driver, FakePcu::new(pcu), clock)
}

/// A connector that opens the ports queued on the returned sender, in order, and reports
/// `NotFound` (no device) while the queue is empty.
fn queued_ports() -> (
    mpsc::Sender<LinkEnd>,
    impl FnMut() -> std::io::Result<LinkEnd>,
) {
    let (tx, rx) = mpsc::channel::<LinkEnd>();
    let connector = move || {
        rx.try_recv()
            .map_err(|_| std::io::Error::from(std::io::ErrorKind::NotFound))
    };
    (tx, connector)
}

fn heartbeats(pcu: &mut FakePcu) -> usize {
    pcu.receive()
        .iter()
        .filter(|(_, m)| *m == HostMessage::Heartbeat)
        .count()
}

#[test]
fn heartbeats_go_out_every_period() {
    let (mut d, mut pcu, clock) = setup();
    assert_eq!(d.poll(), LinkState::Connecting);
    assert_eq!(heartbeats(&mut pcu), 1);
    clock.advance(99 * MS);
    d.poll();
    assert_eq!(heartbeats(&mut pcu), 0);
    clock.advance(MS);
    d.poll();
    assert_eq!(heartbeats(&mut pcu), 1);
    for _ in 0..10 {
        clock.advance(10 * MS);
        d.poll();
    }
    assert_eq!(heartbeats(&mut pcu), 1);
}

#[test]
fn link_loss_is_reported_within_two_heartbeat_periods() {
    let (mut d, mut pcu, clock) = setup();
    d.poll();
    pcu.send(status(Mode::Standby, StatusFlags::default()));
    assert_eq!(d.poll(), LinkState::Up);
    // The PCU falls silent now (t = 0). Heartbeats keep going out unanswered.
    clock.advance(199 * MS);
    assert_eq!(d.poll(), LinkState::Up);
    assert!(d.drive(DriveCommand::new(0.1, 0.0, 0.0)).is_ok());
    clock.advance(MS);
    assert_eq!(d.poll(), LinkState::Lost);
    let err = d.drive(DriveCommand::new(0.1, 0.0, 0.0)).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::LinkLost);
    assert!(matches!(err, PcuError::LinkLost { silent_for } if silent_for == 200 * MS));
    // A reply brings it back.
    pcu.send(status(Mode::Standby, StatusFlags::default()));
    assert_eq!(d.poll(), LinkState::Up);
}

#[test]
fn a_pcu_that_never_answers_is_lost_after_the_timeout() {
    let (mut d, _pcu, clock) = setup();
    assert_eq!(d.poll(), LinkState::Connecting);
    clock.advance(200 * MS);
    assert_eq!(d.poll(), LinkState::Lost);
}

#[test]
fn commands_are_clamped_before_they_leave() {
    let (mut d, mut pcu, clock) = setup();
    d.poll();
    pcu.send(status(Mode::Autonomous, StatusFlags::default()));
    d.poll();
    pcu.receive();
    clock.advance(100 * MS);
    let sent = d.drive(DriveCommand::new(3.0, 1.0, 2.0)).unwrap();
    let on_wire = pcu.receive();
    let HostMessage::Drive(c) = on_wire.last().unwrap().1 else {
        panic!("no drive frame: {on_wire:?}")
    };
    assert_eq!(c, sent);
    assert_eq!(c.speed, 1.0);
    assert_eq!(c.brake, 1.0);
    // Rate limit from the measured 0 rad: 0.42 rad/s × 0.1 s.
    assert!((c.steering_angle - 0.042).abs() < 1e-9);
    clock.advance(2000 * MS);
    pcu.send(status(Mode::Autonomous, StatusFlags::default()));
    d.poll();
    let c = d.drive(DriveCommand::new(-1.0, -1.0, -1.0)).unwrap();
    assert_eq!((c.speed, c.steering_angle, c.brake), (0.0, -0.6, 0.0));
    // NaN is refused, nothing is sent.
    let err = d.drive(DriveCommand::new(f64::NAN, 0.0, 0.0)).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::OutOfRange);
    assert!(
        pcu.receive()
            .iter()
            .all(|(_, m)| !matches!(m, HostMessage::Drive(c) if c.speed.is_nan()))
    );
}

#[test]
fn emergency_stop_is_latched_on_the_host_until_cleared() {
    let (mut d, mut pcu, _clock) = setup();
    d.poll();
    pcu.send(status(Mode::Autonomous, StatusFlags::default()));
    d.poll();
    d.emergency_stop().unwrap();
    assert!(
        pcu.receive()
            .iter()
            .any(|(_, m)| *m == HostMessage::EmergencyStop)
    );
    assert_eq!(
        d.drive(DriveCommand::new(0.5, 0.0, 0.0))
            .unwrap_err()
            .kind(),
        ErrorKind::EmergencyStop
    );
    assert_eq!(d.engage().unwrap_err().kind(), ErrorKind::EmergencyStop);
    d.clear_emergency_stop().unwrap();
    assert!(
        pcu.receive()
            .iter()
            .any(|(_, m)| *m == HostMessage::ClearEmergencyStop)
    );
    assert!(d.drive(DriveCommand::new(0.5, 0.0, 0.0)).is_ok());
}

#[test]
fn the_pcus_own_latch_and_the_remote_override_refuse_commands() {
    let (mut d, mut pcu, _clock) = setup();
    d.poll();
    pcu.send(status(
        Mode::EmergencyStop,
        StatusFlags::EMERGENCY_STOP_LATCHED,
    ));
    d.poll();
    assert_eq!(
        d.drive(DriveCommand::new(0.5, 0.0, 0.0))
            .unwrap_err()
            .kind(),
        ErrorKind::EmergencyStop
    );
    pcu.send(status(Mode::RemoteOverride, StatusFlags::REMOTE_OVERRIDE));
    d.poll();
    assert_eq!(
        d.drive(DriveCommand::new(0.5, 0.0, 0.0))
            .unwrap_err()
            .kind(),
        ErrorKind::RemoteOverride
    );
    assert!(d.status().unwrap().remote_override());
}

#[test]
fn garbage_and_corrupt_replies_are_counted_and_skipped() {
    let (mut d, mut pcu, _clock) = setup();
    d.poll();
    use std::io::Write;
    pcu.end
        .write_all(&[
            0x00, 0xA5, 0x5A, 0x01, 0x03, 0x82, 0x00, 0x01, 0x02, 0x03, 0xFF, 0xFF, 0x13,
        ])
        .unwrap();
    pcu.send(status(Mode::Standby, StatusFlags::default()));
    assert_eq!(d.poll(), LinkState::Up);
    assert_eq!(d.decoder_stats().crc_errors, 1);
    assert_eq!(d.stats().statuses, 1);
}

#[test]
fn the_driver_reconnects_when_the_device_comes_back() {
    let clock = ManualClock::new();
    let (tx, connector) = queued_ports();
    let mut d = PcuDriver::new(connector, clock.clone(), PcuConfig::default()).unwrap();
    assert_eq!(d.poll(), LinkState::Disconnected);
    let (host, pcu_end) = pair();
    tx.send(host).unwrap();
    clock.advance(250 * MS);
    d.poll();
    let mut pcu = FakePcu::new(pcu_end);
    pcu.send(status(Mode::Standby, StatusFlags::default()));
    assert_eq!(d.poll(), LinkState::Up);
    // Unplugged.
    pcu.end.close();
    d.poll();
    assert_eq!(d.poll(), LinkState::Disconnected);
    assert_eq!(
        d.drive(DriveCommand::new(0.1, 0.0, 0.0))
            .unwrap_err()
            .kind(),
        ErrorKind::Disconnected
    );
    // Plugged back in: picked up at the next attempt, no earlier than the reconnect interval.
    let (host, pcu_end) = pair();
    tx.send(host).unwrap();
    clock.advance(100 * MS);
    assert_eq!(d.poll(), LinkState::Disconnected);
    clock.advance(150 * MS);
    assert_eq!(d.poll(), LinkState::Connecting);
    let mut pcu = FakePcu::new(pcu_end);
    pcu.send(status(Mode::Standby, StatusFlags::default()));
    assert_eq!(d.poll(), LinkState::Up);
    assert_eq!(d.link_stats().connects, 2);
    assert_eq!(d.link_stats().disconnects, 1);
}

#[test]
fn the_driver_runs_under_the_lifecycle_manager() {
    use vehicle_hal::lifecycle::{Lifecycle, LifecycleState};
    let (d, mut pcu, clock) = setup();
    let mut lc = Lifecycle::new(d);
    lc.configure().unwrap();
    assert_eq!(lc.state(), LifecycleState::Inactive);
    pcu.send(status(Mode::Standby, StatusFlags::default()));
    lc.read(clock.now(), 0.010).unwrap();
    lc.activate().unwrap();
    assert!(pcu.receive().iter().any(|(_, m)| *m == HostMessage::Engage));
    lc.hardware_mut()
        .unwrap()
        .set_command(DriveCommand::new(0.4, 0.0, 0.0));
    lc.write(clock.now(), 0.010).unwrap();
    assert!(
        pcu.receive()
            .iter()
            .any(|(_, m)| matches!(m, HostMessage::Drive(c) if c.speed == 0.4))
    );
    // The PCU falls silent: the cyclic read fails, on_error disengages, back to Unconfigured.
    clock.advance(200 * MS);
    let err = lc.read(clock.now(), 0.010).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::LinkLost);
    assert_eq!(lc.state(), LifecycleState::Unconfigured);
    assert!(
        pcu.receive()
            .iter()
            .any(|(_, m)| *m == HostMessage::Disengage)
    );
}

#[test]
fn a_port_that_stays_silent_is_closed_and_reopened() {
    let clock = ManualClock::new();
    let (tx, connector) = queued_ports();
    let mut d = PcuDriver::new(connector, clock.clone(), PcuConfig::default()).unwrap();
    // The first port opens but nothing ever answers on it (a wedged adapter, no I/O error).
    let (stale, _silent_pcu) = pair();
    tx.send(stale).unwrap();
    assert_eq!(d.poll(), LinkState::Connecting);
    let (fresh, pcu_end) = pair();
    tx.send(fresh).unwrap();
    clock.advance(999 * MS);
    assert_eq!(d.poll(), LinkState::Lost);
    clock.advance(MS);
    assert_eq!(
        d.poll(),
        LinkState::Disconnected,
        "closed after 1 s of silence"
    );
    assert_eq!(d.poll(), LinkState::Connecting, "reopened");
    let mut pcu = FakePcu::new(pcu_end);
    pcu.send(status(Mode::Standby, StatusFlags::default()));
    assert_eq!(d.poll(), LinkState::Up);
    assert_eq!(d.link_stats().silent_reopens, 1);
}
