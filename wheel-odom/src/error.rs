//! The crate's error type.

/// `Result` with the crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// Which rear wheel a value belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Wheel {
    /// The left rear wheel.
    Left,
    /// The right rear wheel.
    Right,
}

impl core::fmt::Display for Wheel {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Wheel::Left => "left",
            Wheel::Right => "right",
        })
    }
}

/// Everything that can go wrong in this crate: configuring or feeding an
/// [`Odometer`](crate::Odometer), building a [`Geometry`](crate::Geometry) or an
/// [`ErrorModel`](crate::ErrorModel).
///
/// Every variant names the offending value and the reason. When [`Odometer::update`]
/// returns an error the odometer's state is exactly what it was before the call.
///
/// [`Odometer::update`]: crate::Odometer::update
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration value is zero, negative, NaN or infinite where it must be a positive
    /// finite number (or otherwise out of its documented range).
    #[error("invalid {parameter} = {value}: {reason}")]
    InvalidParameter {
        /// The parameter's name, as in the API and the replay tool's flags.
        parameter: &'static str,
        /// The rejected value, converted to `f64` for reporting.
        value: f64,
        /// Why it was rejected.
        reason: &'static str,
    },
    /// The counter width is not in 2..=64 bits.
    #[error("invalid counter width {bits} bits: must be between 2 and 64")]
    InvalidCounterWidth {
        /// The rejected width.
        bits: u32,
    },
    /// A sample's timestamp is NaN or infinite.
    #[error("timestamp {t} s is not finite")]
    NonFiniteTimestamp {
        /// The rejected timestamp.
        t: f64,
    },
    /// A sample is older than the last accepted one.
    #[error("time went backwards: sample at {t} s after a sample at {previous} s")]
    TimeWentBackwards {
        /// The timestamp of the last accepted sample.
        previous: f64,
        /// The rejected timestamp.
        t: f64,
    },
    /// The time since the last accepted sample is not finite (both stamps are finite, but
    /// their difference overflows).
    #[error("time gap from {previous} s to {t} s is not finite")]
    TimeGapTooLarge {
        /// The timestamp of the last accepted sample.
        previous: f64,
        /// The rejected timestamp.
        t: f64,
    },
    /// A sample repeats the last accepted timestamp with different counts.
    #[error(
        "repeated timestamp {t} s with different counts: \
         last ({previous_left}, {previous_right}), now ({left}, {right})"
    )]
    ConflictingRepeat {
        /// The repeated timestamp.
        t: f64,
        /// Left count of the last accepted sample.
        previous_left: i64,
        /// Right count of the last accepted sample.
        previous_right: i64,
        /// Left count of the rejected sample.
        left: i64,
        /// Right count of the rejected sample.
        right: i64,
    },
    /// A raw count cannot come from a counter of the configured width.
    #[error(
        "{wheel} count {count} does not fit a {bits}-bit counter \
         (accepted: -2^{}..2^{bits}-1)", bits - 1
    )]
    CountOutOfRange {
        /// The wheel whose count was rejected.
        wheel: Wheel,
        /// The rejected raw count.
        count: i64,
        /// The configured counter width.
        bits: u32,
    },
    /// The tick delta since the last sample would mean a wheel speed above the configured
    /// maximum even granting one tick of quantisation: a corrupt count, a board restart or a
    /// glitch, not motion.
    #[error(
        "implausible {wheel} jump of {ticks} ticks in {dt} s: {speed} m/s exceeds the maximum {max_speed} m/s"
    )]
    ImplausibleJump {
        /// The wheel whose delta was rejected.
        wheel: Wheel,
        /// The tick delta (after wraparound handling).
        ticks: i64,
        /// The time since the last accepted sample, in seconds.
        dt: f64,
        /// The implied wheel speed, in m/s.
        speed: f64,
        /// The configured maximum wheel speed, in m/s.
        max_speed: f64,
    },
    /// Integrating the sample would make the pose or its covariance non-finite (absurdly large
    /// counts, typically in `f32`).
    #[error("the step would make the pose or its covariance non-finite")]
    NonFiniteResult,
    /// The unwrapped cumulative tick count of a wheel would overflow `i64`.
    #[error("{wheel} cumulative tick count overflows i64")]
    CountOverflow {
        /// The wheel whose cumulative count overflowed.
        wheel: Wheel,
    },
}
