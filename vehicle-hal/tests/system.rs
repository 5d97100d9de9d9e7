//! This vehicle's PCU and encoder board under one lifecycle, over in-memory links with the
//! injected clock.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use std::time::Duration;

use common::{FakePcu, LinkEnd, pair};
use vehicle_hal::clock::{Clock, ManualClock};
use vehicle_hal::command::DriveCommand;
use vehicle_hal::driver::{EncoderBoard, EncoderBoardConfig, EncoderError, PcuConfig, PcuDriver};
use vehicle_hal::emulator::EncoderBoardEmulator;
use vehicle_hal::lifecycle::{Lifecycle, LifecycleError, LifecycleState};
use vehicle_hal::protocol::pcu::{
    FaultFlags, HostMessage, Mode, PcuMessage, PcuStatus, StatusFlags,
};
use vehicle_hal::system::{SystemError, VehicleSystem};

const MS: Duration = Duration::from_millis(1);

fn single(p: LinkEnd) -> impl FnMut() -> std::io::Result<LinkEnd> {
    let mut slot = Some(p);
    move || {
        slot.take()
            .ok_or_else(|| std::io::ErrorKind::NotFound.into())
    }
}

fn status() -> PcuMessage {
    PcuMessage::Status(PcuStatus {
        mode: Mode::Autonomous,
        flags: StatusFlags::default(),
        speed: 0.0,
        steering_angle: 0.0,
        brake: 0.0,
        faults: FaultFlags::default(),
    })
}

#[test]
fn configure_activate_cycle_and_fail_safe_when_the_encoders_fall_silent() {
    let clock = ManualClock::new();
    let (host_pcu, pcu_end) = pair();
    let (host_enc, enc_end) = pair();
    let pcu = PcuDriver::new(single(host_pcu), clock.clone(), PcuConfig::default()).unwrap();
    let enc = EncoderBoard::new(
        single(host_enc),
        clock.clone(),
        EncoderBoardConfig::default(),
    );
    let mut fake_pcu = FakePcu::new(pcu_end);
    let mut board = EncoderBoardEmulator::new(enc_end);
    let mut lc = Lifecycle::new(VehicleSystem::new(pcu, enc));

    lc.configure().unwrap();
    fake_pcu.send(status());
    lc.read(clock.now(), 0.010).unwrap(); // a silent encoder board is fine while inactive
    // Not streaming yet: activation is refused and the system goes through on_error.
    let err = lc.activate().unwrap_err();
    assert!(matches!(
        err,
        LifecycleError::Hardware {
            source: SystemError::Encoders(EncoderError::NoData),
            ..
        }
    ));
    assert_eq!(lc.state(), LifecycleState::Unconfigured);

    // Try again, this time with the board streaming.
    lc.configure().unwrap();
    let mut t_us = 0u32;
    let mut counts = 0i32;
    board.send(t_us, 0, 0).unwrap();
    fake_pcu.send(status());
    lc.read(clock.now(), 0.010).unwrap();
    lc.activate().unwrap();
    assert!(
        fake_pcu
            .receive()
            .iter()
            .any(|(_, m)| *m == HostMessage::Engage)
    );

    for _ in 0..20 {
        clock.advance(10 * MS);
        for _ in 0..2 {
            t_us += 5000;
            counts += 3;
            board.send(t_us, counts, counts + 1).unwrap();
        }
        fake_pcu.send(status());
        lc.read(clock.now(), 0.010).unwrap();
        lc.hardware_mut()
            .unwrap()
            .set_command(DriveCommand::new(0.5, 0.0, 0.0));
        lc.write(clock.now(), 0.010).unwrap();
    }
    let counts_now = lc.hardware().counts().unwrap();
    assert_eq!((counts_now.left, counts_now.right), (120, 121));
    let drives = fake_pcu
        .receive()
        .iter()
        .filter(|(_, m)| matches!(m, HostMessage::Drive(_)))
        .count();
    assert_eq!(drives, 20);

    // The encoder board falls silent for 50 ms while active: odometry is blind, stop.
    clock.advance(50 * MS);
    fake_pcu.send(status());
    let err = lc.read(clock.now(), 0.010).unwrap_err();
    assert!(matches!(
        err,
        LifecycleError::Hardware {
            source: SystemError::Encoders(EncoderError::Stale { .. }),
            ..
        }
    ));
    assert_eq!(lc.state(), LifecycleState::Unconfigured);
    assert!(
        fake_pcu
            .receive()
            .iter()
            .any(|(_, m)| *m == HostMessage::Disengage)
    );
}
