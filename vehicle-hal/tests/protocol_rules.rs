//! The rules of protocol 1 that docs/protocols.md fixes (issue 13): the PCU's limits compared
//! in wire units, the result of every message in every mode, a NACK for every intact but
//! malformed frame, sequence numbers that never cause a frame to be dropped, and the inter-byte
//! timeout that gives up a partial frame (also across a reconnection).

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use std::io::Write;
use std::time::Duration;

use common::{EmulatorRig, FakePcu};
use vehicle_hal::clock::ManualClock;
use vehicle_hal::command::DriveCommand;
use vehicle_hal::driver::{LinkState, PcuConfig, PcuDriver};
use vehicle_hal::emulator::{ControllerConfig, PcuController};
use vehicle_hal::memory_link::MemoryLink;
use vehicle_hal::protocol::pcu::{
    Ack, AckResult, FaultFlags, HostMessage, Mode, PcuMessage, PcuStatus, StatusFlags, kind,
};

const MS: Duration = Duration::from_millis(1);

fn drive_payload(speed: i16, steering: i16, brake: u16) -> Vec<u8> {
    let mut p = Vec::new();
    p.extend_from_slice(&speed.to_le_bytes());
    p.extend_from_slice(&steering.to_le_bytes());
    p.extend_from_slice(&brake.to_le_bytes());
    p
}

fn ack_result(m: PcuMessage) -> AckResult {
    match m {
        PcuMessage::Ack(a) => a.result,
        other => panic!("expected an ack, got {other:?}"),
    }
}

#[test]
fn the_pcu_allows_exactly_one_lsb_beyond_each_limit_in_wire_units() {
    // Limits 0 ≤ v ≤ 1 m/s (raw 0..1000), |δ| ≤ 0.6 rad (raw 6000), brake ≤ 1 (raw 10000).
    let mut rig = EmulatorRig::new();
    assert_eq!(
        ack_result(rig.request(HostMessage::Engage, 0)),
        AckResult::Accepted
    );
    let cases: [((i16, i16, u16), AckResult); 12] = [
        ((1000, 0, 0), AckResult::Accepted),
        ((1001, 0, 0), AckResult::Accepted),
        ((1002, 0, 0), AckResult::OutOfRange),
        ((-1, 0, 0), AckResult::Accepted),
        ((-2, 0, 0), AckResult::OutOfRange),
        ((0, 6001, 0), AckResult::Accepted),
        ((0, -6001, 0), AckResult::Accepted),
        ((0, 6002, 0), AckResult::OutOfRange),
        ((0, -6002, 0), AckResult::OutOfRange),
        ((0, 0, 10000), AckResult::Accepted),
        // Beyond the wire's own range (full brake): malformed, a NACK.
        ((0, 0, 10001), AckResult::InvalidField),
        ((0, 15709, 0), AckResult::InvalidField),
    ];
    for (i, ((v, d, b), expected)) in cases.into_iter().enumerate() {
        let seq = i as u8 + 1;
        rig.send_raw(kind::DRIVE, seq, &drive_payload(v, d, b));
        rig.drain();
        let replies = rig.replies();
        assert_eq!(
            replies,
            vec![PcuMessage::Ack(Ack {
                kind: kind::DRIVE,
                seq,
                result: expected
            })],
            "raw ({v}, {d}, {b})"
        );
    }
    // The same rule in the PCU's logic with limits off the LSB grid: 0.60004 rad is raw 6000.
    let mut c = PcuController::new(ControllerConfig {
        limits: vehicle_hal::command::CommandLimits {
            max_steering_angle: 0.60004,
            ..Default::default()
        },
        ..ControllerConfig::default()
    });
    c.handle(&HostMessage::Engage, Duration::ZERO);
    for (d, ok) in [(0.6001, true), (0.6002, false), (-0.6001, true)] {
        let r = c.handle(&HostMessage::Drive(DriveCommand::new(0.0, d, 0.0)), MS);
        assert_eq!(r == Some(AckResult::Accepted), ok, "{d}");
    }
    let nan = DriveCommand::new(f64::NAN, 0.0, 0.0);
    assert_eq!(
        c.handle(&HostMessage::Drive(nan), MS),
        Some(AckResult::OutOfRange)
    );
}

/// The controller in each mode, by a route a PCU can really take.
fn in_mode(mode: Mode) -> PcuController {
    let mut c = PcuController::new(ControllerConfig::default());
    match mode {
        Mode::Standby => {}
        Mode::Autonomous => {
            c.handle(&HostMessage::Engage, Duration::ZERO);
        }
        Mode::EmergencyStop => {
            c.handle(&HostMessage::Engage, Duration::ZERO);
            c.handle(&HostMessage::EmergencyStop, Duration::ZERO);
        }
        Mode::RemoteOverride => c.set_remote(Some(DriveCommand::new(0.2, 0.0, 0.0))),
    }
    assert_eq!(c.mode(), mode);
    c
}

#[test]
fn every_message_in_every_mode_gets_the_documented_result() {
    use AckResult as R;
    use Mode as M;
    let go = HostMessage::Drive(DriveCommand::new(0.5, 0.0, 0.0));
    let too_fast = HostMessage::Drive(DriveCommand::new(3.0, 0.0, 0.0));
    let (engage, disengage) = (HostMessage::Engage, HostMessage::Disengage);
    let (stop, clear) = (HostMessage::EmergencyStop, HostMessage::ClearEmergencyStop);
    // (message, mode before) → (result, mode after): the table of docs/protocols.md.
    let table = [
        (go, M::Standby, R::NotEngaged, M::Standby),
        (go, M::Autonomous, R::Accepted, M::Autonomous),
        (too_fast, M::Autonomous, R::OutOfRange, M::Autonomous),
        (
            go,
            M::EmergencyStop,
            R::EmergencyStopLatched,
            M::EmergencyStop,
        ),
        (go, M::RemoteOverride, R::RemoteOverride, M::RemoteOverride),
        (engage, M::Standby, R::Accepted, M::Autonomous),
        (engage, M::Autonomous, R::Accepted, M::Autonomous),
        (
            engage,
            M::EmergencyStop,
            R::EmergencyStopLatched,
            M::EmergencyStop,
        ),
        (
            engage,
            M::RemoteOverride,
            R::RemoteOverride,
            M::RemoteOverride,
        ),
        (disengage, M::Standby, R::Accepted, M::Standby),
        (disengage, M::Autonomous, R::Accepted, M::Standby),
        (disengage, M::EmergencyStop, R::Accepted, M::EmergencyStop),
        (disengage, M::RemoteOverride, R::Accepted, M::RemoteOverride),
        (stop, M::Standby, R::Accepted, M::EmergencyStop),
        (stop, M::Autonomous, R::Accepted, M::EmergencyStop),
        (stop, M::EmergencyStop, R::Accepted, M::EmergencyStop),
        (stop, M::RemoteOverride, R::Accepted, M::EmergencyStop),
        (clear, M::Standby, R::Accepted, M::Standby),
        (clear, M::Autonomous, R::Accepted, M::Autonomous),
        (clear, M::EmergencyStop, R::Accepted, M::Standby),
        (clear, M::RemoteOverride, R::Accepted, M::RemoteOverride),
    ];
    for (message, before, result, after) in table {
        let mut c = in_mode(before);
        assert_eq!(
            c.handle(&message, MS),
            Some(result),
            "{message:?} in {before:?}"
        );
        assert_eq!(c.mode(), after, "{message:?} in {before:?}");
    }
    // Heartbeats are answered by a status in every mode, and change nothing.
    for mode in [
        M::Standby,
        M::Autonomous,
        M::EmergencyStop,
        M::RemoteOverride,
    ] {
        let mut c = in_mode(mode);
        assert_eq!(c.handle(&HostMessage::Heartbeat, MS), None);
        assert_eq!(c.mode(), mode);
    }
    // Engage is refused while a device is faulty.
    let mut c = in_mode(M::Standby);
    c.set_faults(FaultFlags::ASM_TIMEOUT);
    assert_eq!(c.handle(&engage, MS), Some(R::DeviceFault));
    // A clear with the remote transceiver active returns to remote override, not standby.
    let mut c = in_mode(M::RemoteOverride);
    c.handle(&stop, MS);
    c.handle(&clear, MS);
    assert_eq!(c.mode(), M::RemoteOverride);
}

#[test]
fn malformed_frames_get_a_nack_with_the_reason_and_replies_are_never_answered() {
    let mut rig = EmulatorRig::new();
    let cases: [(u8, Vec<u8>, AckResult); 5] = [
        (0x7E, vec![], AckResult::UnknownType),
        (0x00, vec![1, 2], AckResult::UnknownType),
        (kind::HEARTBEAT, vec![0], AckResult::BadLength),
        (kind::DRIVE, vec![0; 5], AckResult::BadLength),
        (
            kind::DRIVE,
            drive_payload(0, 0, 10001),
            AckResult::InvalidField,
        ),
    ];
    for (i, (k, payload, result)) in cases.into_iter().enumerate() {
        rig.send_raw(k, i as u8, &payload);
        rig.drain();
        let r = rig.replies();
        assert_eq!(
            r,
            vec![PcuMessage::Ack(Ack {
                kind: k,
                seq: i as u8,
                result
            })],
            "type 0x{k:02X}"
        );
        assert!(result.is_nack());
    }
    assert_eq!(rig.emu.stats().nacks, 5);
    // A looped-back line: the PCU's own reply types are ignored, never answered.
    rig.send_raw(kind::STATUS, 9, &[0; 10]);
    rig.send_raw(kind::ACK, 10, &[1, 2, 6]);
    rig.send_raw(0xFF, 11, &[]);
    rig.drain();
    assert!(rig.replies().is_empty());
    assert_eq!(rig.emu.stats().ignored_replies, 3);
    // A corrupted frame cannot be answered (its type and number are not trustworthy).
    let mut bytes = [0u8; 8];
    HostMessage::Heartbeat.encode(12, &mut bytes).unwrap();
    bytes[7] ^= 0x01;
    rig.host.write_all(&bytes).unwrap();
    rig.drain();
    assert!(rig.replies().is_empty());
    assert_eq!(rig.emu.decoder_stats().crc_errors, 1);
    assert_eq!(rig.emu.stats().nacks, 5);
}

#[test]
fn the_host_driver_counts_nacks_as_refusals() {
    let clock = ManualClock::new();
    let link = MemoryLink::new();
    let mut d = PcuDriver::new(link.connector(), clock, PcuConfig::default()).unwrap();
    d.poll();
    let mut pcu = FakePcu::new(link.device_end());
    pcu.send(PcuMessage::Ack(Ack {
        kind: 0x7E,
        seq: 0,
        result: AckResult::UnknownType,
    }));
    d.poll();
    let s = d.stats();
    assert_eq!((s.acks, s.refused, s.nacks), (1, 1, 1));
    assert_eq!(d.last_ack().unwrap().result, AckResult::UnknownType);
}

#[test]
fn sequence_numbers_never_cause_a_frame_to_be_dropped() {
    let mut rig = EmulatorRig::new();
    // In order, then a repeated number, then a number going backwards (a restarted host), then
    // a jump: all acted on, all answered with the number they carried; the discontinuities
    // are counted.
    let steps: [(HostMessage, u8, Mode); 5] = [
        (HostMessage::Engage, 7, Mode::Autonomous),
        (HostMessage::Disengage, 8, Mode::Standby),
        (HostMessage::Engage, 8, Mode::Autonomous),
        (HostMessage::EmergencyStop, 0, Mode::EmergencyStop),
        (HostMessage::ClearEmergencyStop, 200, Mode::Standby),
    ];
    for (m, seq, mode) in steps {
        let r = rig.request(m, seq);
        assert_eq!(
            r,
            PcuMessage::Ack(Ack {
                kind: m.kind(),
                seq,
                result: AckResult::Accepted
            })
        );
        assert_eq!(rig.emu.controller().mode(), mode, "{m:?} #{seq}");
    }
    assert_eq!(rig.emu.stats().seq_gaps, 3);
    // The PCU numbers its own frames +1 per frame sent, NACKs included.
    rig.send_raw(0x7E, 201, &[]);
    rig.send(HostMessage::Heartbeat, 202);
    rig.drain();
    let _ = rig.replies();
    assert_eq!(rig.emu.stats().replies, 7);
}

#[test]
fn a_stray_header_is_given_up_after_the_inter_byte_timeout() {
    let mut rig = EmulatorRig::new();
    // A stray header announcing a 32-byte payload swallows a real heartbeat...
    rig.host.write_all(&[0xA5, 0x5A, 0x01, 0x20]).unwrap();
    rig.send(HostMessage::Heartbeat, 0);
    rig.drain();
    assert!(rig.replies().is_empty(), "held: 12 of 40 bytes");
    rig.advance(19 * MS);
    assert!(rig.replies().is_empty());
    // ...until 20 ms without a byte: the candidate is given up and the heartbeat found in it.
    rig.advance(MS);
    let r = rig.replies();
    assert_eq!(r.len(), 1);
    assert!(matches!(r[0], PcuMessage::Status(_)));
    let s = rig.emu.decoder_stats();
    assert_eq!((s.timeouts, s.frames), (1, 1));
    // A frame whose halves are 15 ms apart (a USB adapter's latency timer) is still received.
    let mut bytes = [0u8; 8];
    HostMessage::Heartbeat.encode(1, &mut bytes).unwrap();
    rig.host.write_all(&bytes[..3]).unwrap();
    rig.advance(15 * MS);
    rig.host.write_all(&bytes[3..]).unwrap();
    rig.drain();
    assert_eq!(rig.replies().len(), 1);
    assert_eq!(rig.emu.decoder_stats().timeouts, 1);
}

#[test]
fn a_partial_frame_left_by_an_unplugged_host_does_not_hold_the_next_one() {
    let mut rig = EmulatorRig::new();
    let link = rig.host.link();
    // The host is unplugged halfway through a drive command: the PCU holds 6 of 14 bytes.
    rig.host
        .write_all(&[0xA5, 0x5A, 0x01, 0x06, 0x01, 0x00])
        .unwrap();
    rig.drain();
    link.close();
    let _ = rig.emu.poll(); // the broken port is reported, the partial frame kept
    link.reopen();
    // Plugged back in, the host's first heartbeat completes the stale header's 14 bytes and
    // fails its CRC; the search resumes after the stale sync and finds the heartbeat at once.
    rig.host = link.host_end();
    rig.send(HostMessage::Heartbeat, 0);
    rig.drain();
    let replies = rig.replies();
    assert_eq!(replies.len(), 1);
    assert!(matches!(replies[0], PcuMessage::Status(_)));
    // Unplugged right after a header announcing 32 bytes: the first heartbeat after the
    // reconnection is held by it for the inter-byte timeout, no longer.
    rig.host.write_all(&[0xA5, 0x5A, 0x01, 0x20]).unwrap();
    rig.drain();
    link.close();
    let _ = rig.emu.poll();
    link.reopen();
    rig.host = link.host_end();
    rig.advance(5 * MS);
    rig.send(HostMessage::Heartbeat, 1);
    rig.drain();
    rig.advance(19 * MS);
    assert!(rig.replies().is_empty());
    rig.advance(MS);
    let replies = rig.replies();
    assert_eq!(replies.len(), 1, "20 ms after the heartbeat's last byte");
    assert!(matches!(replies[0], PcuMessage::Status(_)));
}

#[test]
fn the_host_driver_gives_up_a_partial_reply_after_the_inter_byte_timeout_and_on_reconnect() {
    let clock = ManualClock::new();
    let link = MemoryLink::new();
    let mut d = PcuDriver::new(link.connector(), clock.clone(), PcuConfig::default()).unwrap();
    d.poll();
    let mut pcu = FakePcu::new(link.device_end());
    let status = PcuMessage::Status(PcuStatus {
        mode: Mode::Standby,
        flags: StatusFlags::default(),
        speed: 0.0,
        steering_angle: 0.0,
        brake: 1.0,
        faults: FaultFlags::default(),
    });
    pcu.end.write_all(&[0xA5, 0x5A, 0x01, 0x20]).unwrap();
    pcu.send(status);
    assert_eq!(d.poll(), LinkState::Connecting, "the status is held");
    clock.advance(20 * MS);
    assert_eq!(d.poll(), LinkState::Up, "given up after 20 ms of silence");
    assert_eq!(d.decoder_stats().timeouts, 1);
    // Unplugged mid-reply: the new port starts with an empty decoder.
    pcu.end.write_all(&[0xA5, 0x5A, 0x01, 0x20, 0x81]).unwrap();
    d.poll();
    link.close();
    d.poll();
    link.reopen();
    clock.advance(250 * MS);
    assert_eq!(d.poll(), LinkState::Connecting);
    pcu.send(status);
    assert_eq!(d.poll(), LinkState::Up, "not held by the old partial frame");
    assert_eq!(d.decoder_stats().timeouts, 1);
}
