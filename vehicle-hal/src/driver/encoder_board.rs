//! The host's driver of the encoder board (protocol 2).

use std::time::Duration;

use super::{Connector, Link, LinkStats};
use crate::clock::{Clock, now_duration};
use crate::hardware::{EncoderSample, WheelEncoders};
use crate::protocol::encoder::{EncoderFrame, SAMPLE_PERIOD_US};
use crate::protocol::frame::{DEFAULT_INTER_BYTE_TIMEOUT, DecoderStats, RawFrame};
use crate::{ErrorKind, HalError};

/// Configuration of an [`EncoderBoard`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct EncoderBoardConfig {
    /// Silence after which [`WheelEncoders::read_counts`] fails with [`EncoderError::Stale`]
    /// (10 board periods by default).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_impl::seconds"))]
    pub stale_after: Duration,
    /// Minimum time between two reconnection attempts.
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_impl::seconds"))]
    pub reconnect_interval: Duration,
    /// Close and reopen a port that has been silent this long (3 s by default, longer than the
    /// Uno's boot after the port is opened; `None` never).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_impl::optional_seconds"))]
    pub reopen_after: Option<Duration>,
    /// A partial frame with no byte for this long is given up (20 ms by default; `None` never),
    /// see [`FrameDecoder::expire`](crate::protocol::frame::FrameDecoder::expire).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_impl::optional_seconds"))]
    pub inter_byte_timeout: Option<Duration>,
    /// A forward step of the board's clock longer than the host's own clock saw elapse plus this
    /// slack is a board reset, not a gap (1 s by default): see [`EncoderBoard`].
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_impl::seconds"))]
    pub reset_slack: Duration,
}

impl Default for EncoderBoardConfig {
    fn default() -> Self {
        Self {
            stale_after: Duration::from_millis(50),
            reconnect_interval: Duration::from_millis(250),
            reopen_after: Some(Duration::from_secs(3)),
            inter_byte_timeout: Some(DEFAULT_INTER_BYTE_TIMEOUT),
            reset_slack: Duration::from_secs(1),
        }
    }
}

/// Errors of the [`EncoderBoard`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum EncoderError {
    /// No port is open (the driver keeps trying to reopen it).
    #[error("encoder board not connected")]
    Disconnected,
    /// No frame has arrived since the port was opened (the Uno boots for 1–2 s after opening).
    #[error("no frame from the encoder board yet")]
    NoData,
    /// The board has been silent for `silent_for`.
    #[error("encoder board silent for {silent_for:?}")]
    Stale {
        /// Time since the last valid frame (or since connecting).
        silent_for: Duration,
    },
}

impl HalError for EncoderError {
    fn kind(&self) -> ErrorKind {
        match self {
            EncoderError::Disconnected => ErrorKind::Disconnected,
            EncoderError::Stale { .. } | EncoderError::NoData => ErrorKind::LinkLost,
        }
    }
}

/// Counters of the encoder board driver.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EncoderBoardStats {
    /// Valid encoder frames received.
    pub frames: u64,
    /// Frames missing between received ones (from the board-time gap).
    pub dropped_frames: u64,
    /// Duplicated frames ignored (same board time as the previous one).
    pub duplicates: u64,
    /// Board resets detected (board time went backwards, e.g. the Uno's auto-reset on DTR).
    pub resets: u64,
    /// Intact frames that were not encoder frames.
    pub message_errors: u64,
    /// Forward steps whose sequence number disagrees with the board-time gap (the sequence
    /// number should advance by the number of 5 ms periods, mod 256). A diagnostic: the board
    /// time decides.
    pub seq_mismatches: u64,
}

/// The unwrapped state behind the newest sample, in whole nanoseconds and `i64` totals.
#[derive(Debug, Clone, Copy)]
struct Unwrapped {
    seq: u8,
    board_time: Duration,
    received_at: Duration,
    left: i64,
    right: i64,
}

impl Unwrapped {
    fn sample(&self) -> EncoderSample {
        EncoderSample {
            seq: self.seq,
            stamp: self.received_at.as_secs_f64(),
            board_stamp: self.board_time.as_secs_f64(),
            left: self.left,
            right: self.right,
        }
    }
}

#[derive(Debug, Default)]
struct Unwrapper {
    last: Option<(EncoderFrame, Duration)>,
    sample: Option<Unwrapped>,
    fresh: bool,
    last_rx: Option<Duration>,
    reset_slack: Duration,
    stats: EncoderBoardStats,
}

impl Unwrapper {
    fn handle(&mut self, frame: RawFrame, now: Duration) {
        let f = match EncoderFrame::decode(&frame) {
            Ok(f) => f,
            Err(_) => {
                self.stats.message_errors += 1;
                return;
            }
        };
        self.last_rx = Some(now);
        let next = match (self.last, self.sample) {
            (Some((prev, prev_rx)), Some(s)) => {
                let dt = f.board_time_us.wrapping_sub(prev.board_time_us) as i32;
                if dt == 0 {
                    self.stats.duplicates += 1;
                    return;
                }
                // The board's clock cannot run ahead of the host's by more than the receive
                // jitter: a longer forward step is a reset after more than 2³¹ µs of uptime.
                let host_elapsed = now.saturating_sub(prev_rx);
                let too_far = Duration::from_micros(dt.unsigned_abs().into())
                    > host_elapsed.saturating_add(self.reset_slack);
                if dt < 0 || too_far {
                    // The board restarted: its counts and clock began again at zero. Counts
                    // between the last frame and the reset are unknowable; keep the cumulative
                    // totals continuous and continue board time by the host-measured gap.
                    self.stats.resets += 1;
                    Unwrapped {
                        seq: f.seq,
                        board_time: s.board_time.saturating_add(now.saturating_sub(prev_rx)),
                        received_at: now,
                        left: s.left,
                        right: s.right,
                    }
                } else {
                    let periods = (i64::from(dt) + i64::from(SAMPLE_PERIOD_US) / 2)
                        / i64::from(SAMPLE_PERIOD_US);
                    self.stats.dropped_frames += u64::try_from(periods - 1).unwrap_or(0);
                    if f.seq != prev.seq.wrapping_add(periods as u8) {
                        self.stats.seq_mismatches += 1;
                    }
                    Unwrapped {
                        seq: f.seq,
                        board_time: s
                            .board_time
                            .saturating_add(Duration::from_micros(dt as u64)),
                        received_at: now,
                        left: s
                            .left
                            .saturating_add(i64::from(f.left.wrapping_sub(prev.left))),
                        right: s
                            .right
                            .saturating_add(i64::from(f.right.wrapping_sub(prev.right))),
                    }
                }
            }
            _ => Unwrapped {
                seq: f.seq,
                board_time: Duration::from_micros(f.board_time_us.into()),
                received_at: now,
                left: f.left.into(),
                right: f.right.into(),
            },
        };
        self.stats.frames += 1;
        self.last = Some((f, now));
        self.sample = Some(next);
        self.fresh = true;
    }
}

/// Reads the encoder board over any byte stream (the board's USB serial port in production).
///
/// Board time (`u32` µs) and counts (`i32`) are unwrapped into a monotonic board stamp (f64 s,
/// kept in whole microseconds internally) and `i64` totals, so they never wrap on the host. Lost frames are counted; a board reset keeps the
/// totals continuous (see [`EncoderBoardStats::resets`]).
///
/// Each frame's board-time step `dt = (t − t_prev) mod 2³²`, read as a signed 32-bit number,
/// decides: `dt = 0` is a duplicate (ignored); `dt < 0`, or a forward step longer than the host's
/// clock saw elapse between the two receptions plus [`EncoderBoardConfig::reset_slack`], is a
/// board reset; otherwise it is `n = round(dt / 5000 µs)` periods, `n − 1` frames lost. The
/// 32-bit wrap is therefore a small forward step like any other. (A reset within about a second
/// before the board clock wraps cannot be told from a gap by time alone.)
pub struct EncoderBoard<K: Connector, C: Clock> {
    link: Link<K>,
    clock: C,
    config: EncoderBoardConfig,
    rx: Unwrapper,
}

impl<K: Connector, C: Clock> EncoderBoard<K, C> {
    /// A driver that opens its port through `connector` on the first poll.
    pub fn new(connector: K, clock: C, config: EncoderBoardConfig) -> Self {
        Self {
            link: Link::new(
                connector,
                config.reconnect_interval,
                config.inter_byte_timeout,
            ),
            clock,
            config,
            rx: Unwrapper {
                reset_slack: config.reset_slack,
                ..Unwrapper::default()
            },
        }
    }

    /// Reconnects if needed and processes received frames; returns how many arrived.
    pub fn poll(&mut self) -> u64 {
        let now = now_duration(&self.clock);
        self.link.maintain(now);
        let before = self.rx.stats.frames;
        let rx = &mut self.rx;
        self.link.receive(now, |f| rx.handle(f, now));
        self.link
            .reopen_if_silent(now, self.rx.last_rx, self.config.reopen_after);
        self.rx.stats.frames - before
    }

    /// Opens the port now (regardless of the reconnect interval).
    pub fn connect(&mut self) -> Result<(), EncoderError> {
        let now = now_duration(&self.clock);
        if self.link.is_connected() {
            return Ok(());
        }
        self.link
            .connect_now(now)
            .map_err(|_| EncoderError::Disconnected)
    }

    /// Closes the port (it is reopened by the next poll after the reconnect interval).
    pub fn disconnect(&mut self) {
        self.link.disconnect(None);
    }

    /// The newest sample, whether or not it was returned before.
    pub fn latest(&self) -> Option<EncoderSample> {
        self.rx.sample.map(|s| s.sample())
    }

    /// Counters of the driver.
    pub fn stats(&self) -> EncoderBoardStats {
        self.rx.stats
    }

    /// Counters of the serial link.
    pub fn link_stats(&self) -> LinkStats {
        self.link.stats()
    }

    /// Counters of the frame decoder (CRC errors, resynchronisations).
    pub fn decoder_stats(&self) -> DecoderStats {
        self.link.decoder_stats()
    }

    /// The kind of the last I/O error seen on the link (for example `NotFound` when the port
    /// does not exist).
    pub fn last_io_error(&self) -> Option<std::io::ErrorKind> {
        self.link.last_error()
    }
}

impl<K: Connector, C: Clock> WheelEncoders for EncoderBoard<K, C> {
    type Error = EncoderError;

    fn read_counts(&mut self) -> Result<Option<EncoderSample>, EncoderError> {
        self.poll();
        if !self.link.is_connected() {
            return Err(EncoderError::Disconnected);
        }
        let now = now_duration(&self.clock);
        let since = self.rx.last_rx.max(self.link.connected_at()).unwrap_or(now);
        let silent_for = now.saturating_sub(since);
        if silent_for >= self.config.stale_after {
            return Err(EncoderError::Stale { silent_for });
        }
        Ok(if std::mem::take(&mut self.rx.fresh) {
            self.rx.sample.map(|s| s.sample())
        } else {
            None
        })
    }
}
