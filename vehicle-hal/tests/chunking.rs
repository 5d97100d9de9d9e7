//! Issue 13, defect 1: no frame is ever dropped. Every receiver of the crate — the PCU emulator,
//! the PCU driver, the encoder board driver — acts on every valid frame in arrival order however
//! the bytes are chunked: the same byte stream written all at once and split at random points
//! gives the same actions and replies. The emulator's acknowledgements are also checked against
//! an independent oracle: the PCU's logic fed the same messages directly.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::EmulatorRig;
use std::io::Write;
use std::time::Duration;

use proptest::prelude::*;
use vehicle_hal::clock::ManualClock;
use vehicle_hal::command::DriveCommand;
use vehicle_hal::driver::{EncoderBoard, EncoderBoardConfig};
use vehicle_hal::driver::{PcuConfig, PcuDriver};
use vehicle_hal::emulator::{EncoderBoardEmulator, PcuController};
use vehicle_hal::hardware::WheelEncoders;
use vehicle_hal::memory_link::{MemoryConnector, MemoryLink, Side};
use vehicle_hal::protocol::frame::{MAX_FRAME, RawFrame, encode_frame};
use vehicle_hal::protocol::pcu::{
    Ack, AckResult, FaultFlags, HostMessage, Mode, PcuMessage, PcuStatus, StatusFlags,
};

const MS: Duration = Duration::from_millis(1);
/// Large enough for any stream a test writes at once.
const BIG: usize = 1 << 16;

/// One item of a host's byte stream.
#[derive(Debug, Clone)]
enum Item {
    Message(HostMessage),
    /// An intact frame of any host type with a random payload: mostly not a valid host message
    /// (unknown type, bad length, bad field).
    Malformed {
        kind: u8,
        payload: Vec<u8>,
    },
    /// Bytes that are not a frame.
    Garbage(Vec<u8>),
}

fn item() -> impl Strategy<Value = Item> {
    let command = (0.0..=1.0f64, -0.6..=0.6f64, 0.0..=1.0f64)
        .prop_map(|(v, d, b)| DriveCommand::new(v, d, b));
    prop_oneof![
        6 => command.prop_map(|c| Item::Message(HostMessage::Drive(c))),
        3 => Just(Item::Message(HostMessage::Heartbeat)),
        2 => Just(Item::Message(HostMessage::Engage)),
        1 => Just(Item::Message(HostMessage::Disengage)),
        1 => Just(Item::Message(HostMessage::EmergencyStop)),
        1 => Just(Item::Message(HostMessage::ClearEmergencyStop)),
        1 => (1u8..0x80, proptest::collection::vec(any::<u8>(), 0..8))
            .prop_map(|(kind, payload)| Item::Malformed { kind, payload }),
        1 => proptest::collection::vec(0u8..0x40, 0..12).prop_map(Item::Garbage),
    ]
}

/// A host frame sent: type, sequence number, and the message if it is a valid one.
type Sent = (u8, u8, Result<HostMessage, ()>);

/// The bytes of `items` (sequence numbers 0, 1, …) and the host frames among them.
fn stream(items: &[Item]) -> (Vec<u8>, Vec<Sent>) {
    let mut bytes = Vec::new();
    let mut frames = Vec::new();
    let mut seq = 0u8;
    let mut buf = [0u8; MAX_FRAME];
    for it in items {
        match it {
            Item::Message(m) => {
                let n = m.encode(seq, &mut buf).unwrap();
                bytes.extend_from_slice(&buf[..n]);
                frames.push((m.kind(), seq, Ok(*m)));
                seq = seq.wrapping_add(1);
            }
            Item::Malformed { kind, payload } => {
                let n = encode_frame(*kind, seq, payload, &mut buf).unwrap();
                bytes.extend_from_slice(&buf[..n]);
                // A random payload of a known type may happen to be valid.
                let frame = RawFrame::new(*kind, seq, payload).unwrap();
                frames.push((*kind, seq, HostMessage::decode(&frame).map_err(drop)));
                seq = seq.wrapping_add(1);
            }
            Item::Garbage(g) => bytes.extend_from_slice(g),
        }
    }
    (bytes, frames)
}

/// Splits `bytes` into chunks of the given sizes, cycling through them.
fn chunks<'a>(bytes: &'a [u8], sizes: &'a [usize]) -> impl Iterator<Item = &'a [u8]> + 'a {
    let mut rest = bytes;
    let mut i = 0;
    std::iter::from_fn(move || {
        if rest.is_empty() {
            return None;
        }
        let n = sizes[i % sizes.len()].clamp(1, rest.len());
        i += 1;
        let (a, b) = rest.split_at(n);
        rest = b;
        Some(a)
    })
}

/// What the emulator did with a stream: its replies, final mode and flags, and counters.
fn run_emulator(
    bytes: &[u8],
    split: Option<&[usize]>,
) -> (Vec<PcuMessage>, Mode, StatusFlags, u64) {
    let mut rig = EmulatorRig::new();
    match split {
        None => rig.host.write_all(bytes).unwrap(),
        Some(sizes) => {
            for c in chunks(bytes, sizes) {
                rig.host.write_all(c).unwrap();
                rig.emu.poll().unwrap();
            }
        }
    }
    rig.drain();
    let replies = rig.replies();
    let c = rig.emu.controller();
    (replies, c.mode(), c.flags(), rig.emu.stats().replies)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn the_emulator_acts_on_every_frame_however_the_stream_is_chunked(
        items in proptest::collection::vec(item(), 1..120),
        sizes in proptest::collection::vec(1usize..300, 1..8),
    ) {
        let (bytes, frames) = stream(&items);
        let whole = run_emulator(&bytes, None);
        let split = run_emulator(&bytes, Some(&sizes));
        prop_assert_eq!(&whole, &split);

        // The oracle: one reply per host frame, in order; the acknowledgements are what the
        // PCU's logic returns for the same messages.
        let (replies, mode, flags, _) = whole;
        prop_assert_eq!(replies.len(), frames.len());
        let mut oracle: PcuController = EmulatorRig::new().emu.controller().clone();
        let now = 50 * MS;
        for ((kind, seq, message), reply) in frames.iter().zip(&replies) {
            match (message, reply) {
                (Ok(m), reply) => match oracle.handle(m, now) {
                    None => prop_assert!(matches!(reply, PcuMessage::Status(_))),
                    Some(result) => prop_assert_eq!(
                        *reply,
                        PcuMessage::Ack(Ack { kind: *kind, seq: *seq, result })
                    ),
                },
                (Err(()), PcuMessage::Ack(a)) => {
                    prop_assert_eq!((a.kind, a.seq), (*kind, *seq));
                    prop_assert!(a.result.is_nack(), "{:?}", a);
                }
                (Err(()), other) => prop_assert!(false, "malformed frame answered by {:?}", other),
            }
        }
        prop_assert_eq!((mode, flags), (oracle.mode(), oracle.flags()));
    }
}

#[test]
fn an_emergency_stop_after_sixteen_drives_in_one_write_is_acted_on() {
    let mut items: Vec<Item> = vec![Item::Message(HostMessage::Engage)];
    items.extend(
        (0..16).map(|_| Item::Message(HostMessage::Drive(DriveCommand::new(0.5, 0.0, 0.0)))),
    );
    items.push(Item::Message(HostMessage::EmergencyStop));
    let (bytes, _) = stream(&items);
    let (replies, mode, flags, _) = run_emulator(&bytes, None);
    assert_eq!(mode, Mode::EmergencyStop);
    assert!(flags.contains(StatusFlags::EMERGENCY_STOP_LATCHED));
    assert_eq!(replies.len(), 18);
    assert!(
        replies
            .iter()
            .all(|r| matches!(r, PcuMessage::Ack(a) if a.result == AckResult::Accepted))
    );
}

#[test]
fn every_one_of_a_hundred_heartbeats_in_one_write_gets_a_status() {
    let items = vec![Item::Message(HostMessage::Heartbeat); 100];
    let (bytes, _) = stream(&items);
    assert_eq!(bytes.len(), 800);
    let (replies, ..) = run_emulator(&bytes, None);
    assert_eq!(replies.len(), 100);
    assert!(replies.iter().all(|r| matches!(r, PcuMessage::Status(_))));
}

// Host side: the PCU driver and the encoder board driver.

fn pcu_message() -> impl Strategy<Value = PcuMessage> {
    let status = (
        0u8..4,
        0u8..8,
        -1.0..1.0f64,
        -0.6..0.6f64,
        0.0..1.0f64,
        0u16..0x80,
    )
        .prop_map(|(mode, flags, v, d, b, faults)| {
            PcuMessage::Status(PcuStatus {
                mode: [
                    Mode::Standby,
                    Mode::Autonomous,
                    Mode::EmergencyStop,
                    Mode::RemoteOverride,
                ][usize::from(mode)],
                flags: StatusFlags(flags),
                speed: v,
                steering_angle: d,
                brake: b,
                faults: FaultFlags(faults),
            })
        });
    let ack = (1u8..7, any::<u8>(), 0u8..6).prop_map(|(kind, seq, r)| {
        PcuMessage::Ack(Ack {
            kind,
            seq,
            result: [
                AckResult::Accepted,
                AckResult::NotEngaged,
                AckResult::EmergencyStopLatched,
                AckResult::RemoteOverride,
                AckResult::OutOfRange,
                AckResult::DeviceFault,
            ][usize::from(r)],
        })
    });
    prop_oneof![status, ack]
}

type Driver = PcuDriver<MemoryConnector, ManualClock>;

fn run_driver(bytes: &[u8], split: Option<&[usize]>) -> String {
    let link = MemoryLink::with_capacity(BIG);
    let clock = ManualClock::new();
    let mut d: Driver = PcuDriver::new(link.connector(), clock, PcuConfig::default()).unwrap();
    d.poll();
    let mut pcu = link.device_end();
    match split {
        None => pcu.write_all(bytes).unwrap(),
        Some(sizes) => {
            for c in chunks(bytes, sizes) {
                pcu.write_all(c).unwrap();
                d.poll();
            }
        }
    }
    while link.queued_for(Side::Host) > 0 {
        d.poll();
    }
    // Everything the driver learnt, in one comparable value.
    format!(
        "{:?} {:?} {:?} {:?} {:?}",
        d.status(),
        d.last_ack(),
        d.stats(),
        d.decoder_stats(),
        d.emergency_stop_latched()
    )
}

fn run_board(frames: &[(u32, i32, i32)], split: Option<&[usize]>) -> String {
    let link = MemoryLink::with_capacity(BIG);
    let mut enc = EncoderBoard::new(
        link.connector(),
        ManualClock::new(),
        EncoderBoardConfig::default(),
    );
    enc.poll();
    let mut board = EncoderBoardEmulator::new(Vec::new());
    for &(t, l, r) in frames {
        board.send(t, l, r).unwrap();
    }
    let bytes = std::mem::take(board.port_mut());
    let mut dev = link.device_end();
    let mut seen = Vec::new();
    match split {
        None => dev.write_all(&bytes).unwrap(),
        Some(sizes) => {
            for c in chunks(&bytes, sizes) {
                dev.write_all(c).unwrap();
                enc.poll();
            }
        }
    }
    while link.queued_for(Side::Host) > 0 {
        enc.poll();
    }
    if let Ok(Some(s)) = enc.read_counts() {
        seen.push(s);
    }
    format!(
        "{:?} {:?} {:?} {:?}",
        enc.latest(),
        enc.stats(),
        enc.decoder_stats(),
        seen
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn the_pcu_driver_sees_the_same_replies_however_they_are_chunked(
        messages in proptest::collection::vec((pcu_message(), proptest::collection::vec(0u8..0x40, 0..4)), 1..150),
        sizes in proptest::collection::vec(1usize..300, 1..8),
    ) {
        let mut bytes = Vec::new();
        let mut buf = [0u8; MAX_FRAME];
        let statuses = messages.iter().filter(|(m, _)| matches!(m, PcuMessage::Status(_))).count();
        for (i, (m, garbage)) in messages.iter().enumerate() {
            let n = m.encode(i as u8, &mut buf).unwrap();
            bytes.extend_from_slice(&buf[..n]);
            bytes.extend_from_slice(garbage);
        }
        let whole = run_driver(&bytes, None);
        prop_assert_eq!(&whole, &run_driver(&bytes, Some(&sizes)));
        prop_assert!(whole.contains(&format!("statuses: {statuses},")), "{}", whole);
        prop_assert!(whole.contains(&format!("acks: {},", messages.len() - statuses)), "{}", whole);
    }

    #[test]
    fn the_encoder_board_driver_sees_the_same_samples_however_they_are_chunked(
        steps in proptest::collection::vec((1u32..4, -50i32..50, -50i32..50), 1..300),
        sizes in proptest::collection::vec(1usize..300, 1..8),
    ) {
        let mut t = u32::MAX - 100_000; // crosses the board clock's wrap
        let (mut l, mut r) = (i32::MAX - 2000, 0i32);
        let mut frames = Vec::new();
        for (periods, dl, dr) in steps {
            t = t.wrapping_add(periods * 5000);
            l = l.wrapping_add(dl);
            r = r.wrapping_add(dr);
            frames.push((t, l, r));
        }
        let whole = run_board(&frames, None);
        prop_assert_eq!(&whole, &run_board(&frames, Some(&sizes)));
        prop_assert!(whole.contains(&format!("frames: {},", frames.len())), "{}", whole);
    }
}
