//! The encoder board driver over the in-memory link with the injected clock: unwrapping, lost
//! frames, duplicates, board resets, staleness and disconnection.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use std::time::Duration;

use common::{LinkEnd, pair};
use vehicle_hal::clock::{ManualClock, to_duration};
use vehicle_hal::driver::{EncoderBoard, EncoderBoardConfig, EncoderError};
use vehicle_hal::emulator::EncoderBoardEmulator;
use vehicle_hal::hardware::WheelEncoders;

const MS: Duration = Duration::from_millis(1);

fn setup() -> (
    EncoderBoard<impl FnMut() -> std::io::Result<LinkEnd>, ManualClock>,
    EncoderBoardEmulator<LinkEnd>,
    ManualClock,
) {
    let clock = ManualClock::new();
    let (host, board) = pair();
    let mut slot = Some(host);
    let connector = move || {
        slot.take()
            .ok_or_else(|| std::io::ErrorKind::NotFound.into())
    };
    let enc = EncoderBoard::new(connector, clock.clone(), EncoderBoardConfig::default());
    (enc, EncoderBoardEmulator::new(board), clock)
}

#[test]
fn board_time_and_counts_unwrap_across_their_wrap() {
    let (mut enc, mut board, clock) = setup();
    let t0 = u32::MAX - 4999; // wraps on the second frame
    board.send(t0, i32::MAX, i32::MIN).unwrap();
    let first = enc.read_counts().unwrap().unwrap();
    board
        .send(
            t0.wrapping_add(5000),
            i32::MAX.wrapping_add(10),
            i32::MIN.wrapping_sub(10),
        )
        .unwrap();
    clock.advance(5 * MS);
    let second = enc.read_counts().unwrap().unwrap();
    assert_eq!(
        to_duration(second.board_stamp) - to_duration(first.board_stamp),
        Duration::from_micros(5000)
    );
    assert_eq!(second.left - first.left, 10);
    assert_eq!(second.right - first.right, -10);
    assert_eq!(second.stamp, (5 * MS).as_secs_f64());
    assert_eq!(enc.read_counts().unwrap(), None, "no new sample");
}

#[test]
fn duplicates_are_ignored_and_gaps_counted() {
    let (mut enc, mut board, _clock) = setup();
    board.send(0, 0, 0).unwrap();
    board.send(5000, 1, 1).unwrap();
    // The same reading again (same board time): a duplicate.
    board.send(5000, 1, 1).unwrap();
    board.send(30_000, 6, 6).unwrap(); // 4 frames missing
    enc.poll();
    let s = enc.stats();
    assert_eq!((s.frames, s.duplicates, s.dropped_frames), (3, 1, 4));
    assert_eq!(enc.latest().unwrap().left, 6);
}

#[test]
fn a_board_reset_keeps_the_totals_continuous() {
    let (mut enc, mut board, clock) = setup();
    board.send(1_000_000, 500, 480).unwrap();
    enc.poll();
    clock.advance(1500 * MS);
    // The Uno rebooted (DTR): time and counts restart near zero.
    board.send(2_000, 3, 2).unwrap();
    enc.poll();
    board.send(7_000, 13, 12).unwrap();
    enc.poll();
    let s = enc.latest().unwrap();
    assert_eq!(enc.stats().resets, 1);
    assert_eq!((s.left, s.right), (510, 490));
    assert_eq!(
        s.board_stamp,
        (Duration::from_micros(1_000_000) + 1500 * MS + Duration::from_micros(5000)).as_secs_f64()
    );
}

#[test]
fn silence_is_reported_as_stale_and_unplugging_as_disconnected() {
    let (mut enc, mut board, clock) = setup();
    board.send(0, 0, 0).unwrap();
    assert!(enc.read_counts().unwrap().is_some());
    clock.advance(49 * MS);
    assert_eq!(enc.read_counts(), Ok(None));
    clock.advance(MS);
    assert_eq!(
        enc.read_counts(),
        Err(EncoderError::Stale {
            silent_for: 50 * MS
        })
    );
    board.port_mut().close();
    assert_eq!(enc.read_counts(), Err(EncoderError::Disconnected));
}

#[test]
fn garbage_between_frames_is_skipped() {
    let (mut enc, mut board, _clock) = setup();
    use std::io::Write;
    board.send(0, 0, 0).unwrap();
    board
        .port_mut()
        .write_all(&[0xA5, 0xA5, 0x5A, 0x01, 0x0C, 0x10, 0x00, 1, 2, 3])
        .unwrap();
    board.send(5000, 1, 2).unwrap();
    enc.poll();
    assert_eq!(enc.stats().frames, 2);
    assert_eq!(enc.latest().unwrap().right, 2);
    assert!(enc.decoder_stats().skipped_bytes > 0);
}

mod board_clock {
    use super::*;
    use proptest::prelude::*;
    use vehicle_hal::emulator::MAX_CATCH_UP;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// However irregularly the emulator runs, every frame is stamped on the board's 5 ms
        /// grid: the host sees steps of exactly 5000 µs, consecutive sequence numbers and no
        /// lost frames.
        #[test]
        fn board_time_stays_on_the_5_ms_grid_however_late_the_emulator_runs(
            steps_us in proptest::collection::vec(100u64..15_000, 1..150),
        ) {
            let (mut enc, mut board, clock) = setup();
            let mut now = Duration::ZERO;
            let mut samples = Vec::new();
            let mut sent = 0;
            for step in steps_us {
                now += Duration::from_micros(step);
                clock.set(now);
                sent += board.send_due(now, (now.as_micros() / 100) as i64, -7).unwrap();
                enc.poll();
                samples.push(enc.latest().unwrap());
            }
            prop_assert_eq!(sent, now.as_micros() as u64 / 5000 + 1);
            let s = enc.stats();
            prop_assert_eq!((s.frames, s.dropped_frames, s.duplicates), (sent, 0, 0));
            let last = enc.latest().unwrap();
            prop_assert_eq!(
                last.board_stamp,
                Duration::from_micros((sent - 1) * 5000).as_secs_f64()
            );
            prop_assert_eq!(last.seq, ((sent - 1) % 256) as u8);
            prop_assert_eq!(board.skipped(), 0);
        }
    }

    #[test]
    fn skipped_ticks_are_lost_frames_to_the_host_and_long_stalls_are_bounded() {
        let (mut enc, mut board, clock) = setup();
        assert_eq!(board.send_due(Duration::ZERO, 0, 0).unwrap(), 1);
        assert_eq!(
            board.send_due(12 * MS, 1, 1).unwrap(),
            2,
            "ticks at 5 and 10 ms"
        );
        assert_eq!(board.send_due(12 * MS, 1, 1).unwrap(), 0, "nothing new");
        assert_eq!(
            board.skip_due(31 * MS),
            4,
            "15, 20, 25, 30 ms lost on the wire"
        );
        assert_eq!(board.send_due(35 * MS, 9, 9).unwrap(), 1);
        clock.set(35 * MS);
        enc.poll();
        let s = enc.stats();
        assert_eq!((s.frames, s.dropped_frames), (4, 4));
        let last = enc.latest().unwrap();
        assert_eq!(
            (last.board_stamp, last.seq, last.left),
            ((35 * MS).as_secs_f64(), 7, 9)
        );
        // A 10 s stall: only the last MAX_CATCH_UP ticks are sent, the rest lost.
        let t = Duration::from_secs(10) + 35 * MS;
        assert_eq!(board.send_due(t, 10, 10).unwrap(), MAX_CATCH_UP);
        assert_eq!(board.skipped(), 4 + 2000 - MAX_CATCH_UP);
        assert_eq!(board.next_seq(), ((t.as_micros() / 5000 + 1) % 256) as u8);
    }
}

#[test]
fn a_reset_after_more_than_2_31_microseconds_of_uptime_is_not_read_as_a_gap() {
    let (mut enc, mut board, clock) = setup();
    // 40 min of uptime (2.4e9 µs > 2³¹): the Uno resets and comes back 1.5 s later. The signed
    // step (2000 − 2.4e9) mod 2³² is +1.89e9 µs = 31.5 min forward, far more than the 1.5 s the
    // host saw elapse: a reset, not 377 000 lost frames.
    board.send(2_400_000_000, 1000, 900).unwrap();
    enc.poll();
    clock.advance(1500 * MS);
    board.send(2_000, 3, 2).unwrap();
    enc.poll();
    let s = enc.stats();
    assert_eq!((s.resets, s.dropped_frames), (1, 0));
    let last = enc.latest().unwrap();
    assert_eq!((last.left, last.right), (1000, 900));
    // A 2 s gap while the host saw 2 s pass is a gap: 399 frames lost.
    clock.advance(2000 * MS);
    board.send(2_002_000, 13, 12).unwrap();
    enc.poll();
    let s = enc.stats();
    assert_eq!((s.resets, s.dropped_frames), (1, 399));
    assert_eq!(enc.latest().unwrap().left, 1010);
}

#[test]
fn a_gap_is_rounded_to_whole_periods_and_checked_against_the_sequence_number() {
    let (mut enc, mut board, _clock) = setup();
    board.send(0, 0, 0).unwrap();
    // 12.4 ms (jitter): 2 periods, 1 frame lost; the board's sequence number says 1 — but
    // this board numbered its frames consecutively: a mismatch, counted, the time decides.
    board.send(12_400, 1, 1).unwrap();
    board.send(25_000, 2, 2).unwrap(); // 12.6 ms: 3 periods, 2 lost
    enc.poll();
    let s = enc.stats();
    assert_eq!((s.frames, s.dropped_frames, s.seq_mismatches), (3, 3, 2));
    // Frames lost on the wire advance the board's sequence number too: no mismatch.
    let (mut enc, mut board, clock) = setup();
    board.send_due(Duration::ZERO, 0, 0).unwrap();
    board.skip_due(15 * MS);
    board.send_due(20 * MS, 4, 4).unwrap();
    clock.set(20 * MS);
    enc.poll();
    let s = enc.stats();
    assert_eq!((s.frames, s.dropped_frames, s.seq_mismatches), (2, 3, 0));
}
