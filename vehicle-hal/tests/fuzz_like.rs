//! A short, bounded fuzz run of the PCU emulator's whole receive path inside `cargo test`: the
//! properties of `tests/support/receive_path.rs` (shared with the cargo-fuzz target `emulator`)
//! on streams built from valid, malformed, corrupted and truncated frames and garbage (random
//! bytes alone rarely form a frame).

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "support/receive_path.rs"]
mod receive_path;

use proptest::prelude::*;
use vehicle_hal::command::DriveCommand;
use vehicle_hal::protocol::frame::{MAX_FRAME, encode_frame};
use vehicle_hal::protocol::pcu::HostMessage;

fn piece() -> impl Strategy<Value = Vec<u8>> {
    let message = prop_oneof![
        (-2.0..2.0f64, -1.0..1.0f64, 0.0..1.0f64)
            .prop_map(|(v, d, b)| HostMessage::Drive(DriveCommand::new(v, d, b))),
        Just(HostMessage::Heartbeat),
        Just(HostMessage::Engage),
        Just(HostMessage::Disengage),
        Just(HostMessage::EmergencyStop),
        Just(HostMessage::ClearEmergencyStop),
    ];
    let frame = |kind: u8, seq: u8, payload: &[u8]| {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode_frame(kind, seq, payload, &mut buf).unwrap();
        buf[..n].to_vec()
    };
    prop_oneof![
        6 => (message, any::<u8>()).prop_map(|(m, seq)| {
            let mut buf = [0u8; MAX_FRAME];
            let n = m.encode(seq, &mut buf).unwrap();
            buf[..n].to_vec()
        }),
        // Any type, any payload: unknown types, bad lengths, bad fields, reply types.
        2 => (any::<u8>(), any::<u8>(), proptest::collection::vec(any::<u8>(), 0..=32))
            .prop_map(move |(k, seq, p)| frame(k, seq, &p)),
        // A valid frame with one byte changed, or cut short.
        2 => (any::<u8>(), any::<prop::sample::Index>(), 1u8..=255, any::<bool>()).prop_map(
            move |(seq, at, flip, cut)| {
                let mut f = frame(0x02, seq, &[]);
                let i = at.index(f.len());
                if cut { f.truncate(i) } else { f[i] ^= flip }
                f
            }
        ),
        1 => proptest::collection::vec(any::<u8>(), 0..24),
        1 => Just(vec![0xA5, 0x5A, 0x01, 0x20]),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn the_emulators_receive_path_holds_its_properties_on_any_stream(
        header in proptest::collection::vec(any::<u8>(), 1..9),
        pieces in proptest::collection::vec(piece(), 0..60),
    ) {
        let mut data = header;
        for p in pieces {
            data.extend_from_slice(&p);
        }
        receive_path::check(&data);
    }

    #[test]
    fn the_emulators_receive_path_survives_random_bytes(
        data in proptest::collection::vec(any::<u8>(), 0..512),
    ) {
        receive_path::check(&data);
    }
}
