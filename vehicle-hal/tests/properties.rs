//! Properties that must hold for all inputs: round trips of every message, parsers that never
//! panic and always resynchronise, clamping that always lands inside the limits.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use proptest::prelude::*;
use std::time::Duration;
use vehicle_hal::command::{CommandLimiter, CommandLimits, DriveCommand};
use vehicle_hal::protocol::can_map::{ByteOrder, CanMap, CanMessage, SignalSpec, Width};
use vehicle_hal::protocol::encoder::EncoderFrame;
use vehicle_hal::protocol::frame::{FrameDecoder, MAX_FRAME, MAX_PAYLOAD, RawFrame, encode_frame};
use vehicle_hal::protocol::pcu::{
    Ack, AckResult, FaultFlags, HostMessage, Mode, PcuMessage, PcuStatus, StatusFlags, quantize,
};

fn decode_all(bytes: &[u8]) -> Vec<RawFrame> {
    let mut dec = FrameDecoder::new();
    let mut out = Vec::new();
    dec.decode(bytes, |f| out.push(f));
    out
}

fn command() -> impl Strategy<Value = DriveCommand> {
    (-32.0..32.0f64, -1.57..1.57f64, 0.0..=1.0f64).prop_map(|(v, d, b)| DriveCommand::new(v, d, b))
}

fn host_message() -> impl Strategy<Value = HostMessage> {
    prop_oneof![
        command().prop_map(HostMessage::Drive),
        Just(HostMessage::Heartbeat),
        Just(HostMessage::Engage),
        Just(HostMessage::Disengage),
        Just(HostMessage::EmergencyStop),
        Just(HostMessage::ClearEmergencyStop),
    ]
}

fn pcu_message() -> impl Strategy<Value = PcuMessage> {
    let mode = prop_oneof![
        Just(Mode::Standby),
        Just(Mode::Autonomous),
        Just(Mode::EmergencyStop),
        Just(Mode::RemoteOverride)
    ];
    let result = prop_oneof![
        Just(AckResult::Accepted),
        Just(AckResult::NotEngaged),
        Just(AckResult::EmergencyStopLatched),
        Just(AckResult::RemoteOverride),
        Just(AckResult::OutOfRange),
        Just(AckResult::DeviceFault),
    ];
    prop_oneof![
        (mode, 0..8u8, command(), 0..128u16).prop_map(|(mode, flags, c, faults)| {
            let c = quantize(c);
            PcuMessage::Status(PcuStatus {
                mode,
                flags: StatusFlags(flags & StatusFlags::ALL.0),
                speed: c.speed,
                steering_angle: c.steering_angle,
                brake: c.brake,
                faults: FaultFlags(faults & FaultFlags::ALL.0),
            })
        }),
        (any::<u8>(), any::<u8>(), result).prop_map(|(kind, seq, result)| PcuMessage::Ack(Ack {
            kind,
            seq,
            result
        })),
    ]
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn host_messages_round_trip(m in host_message(), seq in any::<u8>()) {
        let mut buf = [0u8; MAX_FRAME];
        let n = m.encode(seq, &mut buf).unwrap();
        let frames = decode_all(&buf[..n]);
        prop_assert_eq!(frames.len(), 1);
        prop_assert_eq!(frames[0].seq, seq);
        let back = HostMessage::decode(&frames[0]).unwrap();
        match (m, back) {
            (HostMessage::Drive(a), HostMessage::Drive(b)) => {
                prop_assert!(close(a.speed, b.speed, 0.0005 + 1e-12));
                prop_assert!(close(a.steering_angle, b.steering_angle, 0.00005 + 1e-12));
                prop_assert!(close(a.brake, b.brake, 0.00005 + 1e-12));
                prop_assert_eq!(quantize(a), b);
            }
            (a, b) => prop_assert_eq!(a, b),
        }
    }

    #[test]
    fn pcu_messages_round_trip(m in pcu_message(), seq in any::<u8>()) {
        let mut buf = [0u8; MAX_FRAME];
        let n = m.encode(seq, &mut buf).unwrap();
        let frames = decode_all(&buf[..n]);
        prop_assert_eq!(frames.len(), 1);
        let back = PcuMessage::decode(&frames[0]).unwrap();
        match (m, back) {
            (PcuMessage::Status(a), PcuMessage::Status(b)) => {
                prop_assert_eq!((a.mode, a.flags, a.faults), (b.mode, b.flags, b.faults));
                prop_assert!(close(a.speed, b.speed, 1e-9));
                prop_assert!(close(a.steering_angle, b.steering_angle, 1e-9));
                prop_assert!(close(a.brake, b.brake, 1e-9));
            }
            (a, b) => prop_assert_eq!(a, b),
        }
    }

    #[test]
    fn encoder_frames_round_trip(seq in any::<u8>(), t in any::<u32>(), l in any::<i32>(), r in any::<i32>()) {
        let f = EncoderFrame { seq, board_time_us: t, left: l, right: r };
        let mut buf = [0u8; 20];
        let n = f.encode(&mut buf).unwrap();
        prop_assert_eq!(n, 20);
        let frames = decode_all(&buf);
        prop_assert_eq!(EncoderFrame::decode(&frames[0]).unwrap(), f);
    }

    #[test]
    fn the_decoder_never_panics_and_every_frame_it_returns_is_intact(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        for f in decode_all(&bytes) {
            // Whatever it found must re-encode to a frame that is present in the input.
            let mut buf = [0u8; MAX_FRAME];
            let n = f.encode(&mut buf).unwrap();
            prop_assert!(bytes.windows(n).any(|w| w == &buf[..n]));
            let _ = HostMessage::decode(&f);
            let _ = PcuMessage::decode(&f);
            let _ = EncoderFrame::decode(&f);
        }
    }

    #[test]
    fn the_decoder_resynchronises_after_any_garbage(
        garbage in proptest::collection::vec(any::<u8>(), 0..256),
        payloads in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..=MAX_PAYLOAD), 1..6),
        chunk in 1usize..64,
    ) {
        let mut stream = garbage.clone();
        let mut expected = Vec::new();
        let mut buf = [0u8; MAX_FRAME];
        for (i, p) in payloads.iter().enumerate() {
            let n = encode_frame(0x42, i as u8, p, &mut buf).unwrap();
            stream.extend_from_slice(&buf[..n]);
            expected.push(RawFrame::new(0x42, i as u8, p).unwrap());
        }
        // Fed in arbitrary chunks.
        let mut dec = FrameDecoder::new();
        let mut got = Vec::new();
        for c in stream.chunks(chunk) {
            dec.decode(c, |f| got.push(f));
        }
        prop_assert!(got.len() >= expected.len());
        prop_assert_eq!(&got[got.len() - expected.len()..], expected.as_slice());
    }

    #[test]
    fn a_corrupted_byte_is_never_accepted_silently(p in proptest::collection::vec(any::<u8>(), 0..=MAX_PAYLOAD), pos in any::<prop::sample::Index>(), flip in 1u8..=255) {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode_frame(0x42, 1, &p, &mut buf).unwrap();
        let i = 2 + pos.index(n - 2); // corrupt anything after the sync bytes
        buf[i] ^= flip;
        let frames = decode_all(&buf[..n]);
        let original = RawFrame::new(0x42, 1, &p).unwrap();
        prop_assert!(frames.iter().all(|f| *f != original));
    }

    #[test]
    fn clamped_commands_stay_inside_the_limits(
        cmds in proptest::collection::vec((-10.0..10.0f64, -3.0..3.0f64, -2.0..2.0f64, 0u64..200), 1..50)
    ) {
        let limits = CommandLimits::default();
        let mut lim = CommandLimiter::new(limits).unwrap();
        let mut t = Duration::ZERO;
        let mut prev: Option<f64> = None;
        for (v, d, b, dt_ms) in cmds {
            t += Duration::from_millis(dt_ms);
            let c = lim.limit(DriveCommand::new(v, d, b), t.as_secs_f64()).unwrap();
            prop_assert!(c.speed >= limits.min_speed && c.speed <= limits.max_speed);
            prop_assert!(c.steering_angle.abs() <= limits.max_steering_angle);
            prop_assert!((0.0..=limits.max_brake).contains(&c.brake));
            if let Some(p) = prev {
                prop_assert!((c.steering_angle - p).abs() <= limits.max_steering_rate * dt_ms as f64 / 1000.0 + 1e-12);
            }
            prev = Some(c.steering_angle);
        }
    }

    #[test]
    fn can_frames_round_trip_for_any_valid_layout(
        width in prop_oneof![Just(Width::I16), Just(Width::U16), Just(Width::I32), Just(Width::U32), Just(Width::I8), Just(Width::U8)],
        big in any::<bool>(),
        start in 0u8..4,
        scale_exp in -4i32..0,
        frac in 0.0..=1.0f64,
        flags in any::<u8>(),
    ) {
        let scale = 10f64.powi(scale_exp);
        let (lo, hi) = width.raw_range();
        // A range that fits the width.
        let (min, max) = (lo as f64 * scale * 0.9, hi as f64 * scale * 0.9);
        let mut map = CanMap::default();
        let signal = SignalSpec {
            start,
            width,
            order: if big { ByteOrder::BigEndian } else { ByteOrder::LittleEndian },
            scale,
            offset: 0.0,
            min,
            max,
        };
        map.asm_status.value = signal;
        map.asm_status.dlc = 8;
        map.asm_status.flags = SignalSpec::flags(7);
        map.validate().unwrap();
        let value = min + frac * (max - min);
        let p = map.encode(CanMessage::AsmStatus, value, flags).unwrap();
        let (v, f) = map.decode(CanMessage::AsmStatus, p.data()).unwrap();
        prop_assert!((v - value).abs() <= scale * 0.5 + 1e-9 * value.abs());
        prop_assert_eq!(f, flags);
    }

    #[test]
    fn can_decoding_never_panics(data in proptest::collection::vec(any::<u8>(), 0..=8)) {
        let map = CanMap::default();
        for m in CanMessage::ALL {
            let _ = map.decode(m, &data);
        }
    }
}
