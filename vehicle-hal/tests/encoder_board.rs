//! The encoder board driver over an in-memory pipe with the injected clock: unwrapping, lost
//! frames, duplicates, board resets, staleness and disconnection.

mod common;

use std::time::Duration;

use common::{PipeEnd, pipe};
use vehicle_hal::clock::ManualClock;
use vehicle_hal::driver::{EncoderBoard, EncoderBoardConfig, EncoderError};
use vehicle_hal::emulator::EncoderBoardEmulator;
use vehicle_hal::hardware::WheelEncoders;

const MS: Duration = Duration::from_millis(1);

fn setup() -> (
    EncoderBoard<impl FnMut() -> std::io::Result<PipeEnd>, ManualClock>,
    EncoderBoardEmulator<PipeEnd>,
    ManualClock,
) {
    let clock = ManualClock::new();
    let (host, board) = pipe();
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
        second.board_time - first.board_time,
        Duration::from_micros(5000)
    );
    assert_eq!(second.left - first.left, 10);
    assert_eq!(second.right - first.right, -10);
    assert_eq!(second.received_at, 5 * MS);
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
        s.board_time,
        Duration::from_micros(1_000_000) + 1500 * MS + Duration::from_micros(5000)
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
