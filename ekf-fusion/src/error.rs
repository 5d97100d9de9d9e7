//! The crate's error type.

use thiserror::Error;

/// Everything that can go wrong in `ekf-fusion`. Each variant names the bad value and why.
///
/// A filter step that fails leaves the estimator exactly as it was before the call (the one
/// exception is documented at [`Error::TimeJump`]).
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum Error {
    /// A time stamp or time step is NaN or infinite.
    #[error("time {value} s is not finite")]
    NonFiniteTime {
        /// The offending value.
        value: f64,
    },
    /// A prediction was asked for with a negative time step.
    #[error("cannot predict backwards: dt = {dt} s")]
    NegativeTimeStep {
        /// The offending time step.
        dt: f64,
    },
    /// A measurement is older than the filter's last update and lagged-data smoothing is off.
    #[error(
        "measurement at {stamp} s is older than the filter time {filter_time} s (smoothing is off)"
    )]
    OutOfOrder {
        /// Stamp of the measurement.
        stamp: f64,
        /// Time of the filter's last update.
        filter_time: f64,
    },
    /// A measurement (or a prediction) is further ahead of, or behind, the filter's clock than
    /// [`crate::TimeGuard`] allows: a clock glitch, not a measurement to integrate over. The
    /// estimator is unchanged except that it counts the refusal: after
    /// [`crate::TimeGuard::confirmations`] consecutive refusals that agree with each other, it
    /// takes the jump as real and re-anchors its clock (see [`crate::Estimator::process`]).
    #[error(
        "time {stamp} s is {} s {} the filter time {filter_time} s (limit {limit} s)",
        (stamp - filter_time).abs(),
        if *stamp > *filter_time { "ahead of" } else { "behind" }
    )]
    TimeJump {
        /// Stamp of the measurement or prediction target.
        stamp: f64,
        /// Time of the filter's last update.
        filter_time: f64,
        /// The largest gap allowed (s).
        limit: f64,
    },
    /// A measured value is outside the sensor's physical limits ([`crate::Plausibility`]).
    #[error("sensor `{sensor}`: {quantity} {value} is beyond the plausible limit {limit}")]
    Implausible {
        /// Sensor name.
        sensor: String,
        /// What was measured: `"speed (m/s)"`, `"angular rate (rad/s)"`,
        /// `"acceleration (m/s²)"` or `"position jump (m)"`.
        quantity: &'static str,
        /// The measured magnitude.
        value: f64,
        /// The limit it exceeds.
        limit: f64,
    },
    /// A measurement is older than the oldest saved state, so it cannot be replayed.
    #[error("measurement at {stamp} s is older than the saved history (oldest {oldest} s)")]
    OlderThanHistory {
        /// Stamp of the measurement.
        stamp: f64,
        /// Stamp of the oldest state still in the history.
        oldest: f64,
    },
    /// A differential sensor sent a message not newer than its previous one.
    #[error(
        "sensor `{sensor}`: differential message at {stamp} s is not newer than the previous one at {previous} s"
    )]
    DifferentialNotNewer {
        /// Sensor name.
        sensor: String,
        /// Stamp of the message.
        stamp: f64,
        /// Stamp of the sensor's previous message.
        previous: f64,
    },
    /// The innovation covariance `H P Hᵀ + R` is not positive definite (cannot be factorised).
    #[error("innovation covariance is not positive definite (state index {index})")]
    InnovationNotPositiveDefinite {
        /// First state index at which the factorisation failed.
        index: usize,
    },
    /// A step would have produced a NaN or infinite state or covariance; it was refused.
    #[error("{step} refused: it would make the {what} non-finite")]
    NonFiniteResult {
        /// `"prediction"` or `"correction"`.
        step: &'static str,
        /// `"state"` or `"covariance"`.
        what: &'static str,
    },
    /// A step would have produced an absurd state (`|xᵢ| > 10⁹`) or variance (`Pᵢᵢ > 10¹⁸`):
    /// finite, but no physical estimate; it was refused.
    #[error(
        "{step} refused: it would make state index {index} {value:e}, beyond any physical value"
    )]
    AbsurdResult {
        /// `"prediction"`, `"correction"` or `"initialisation"`.
        step: &'static str,
        /// The state index (a variance when `value` is a covariance diagonal entry).
        index: usize,
        /// The value.
        value: f64,
    },
    /// A step would have made the covariance indefinite (round-off on extreme inputs); it was
    /// refused.
    #[error("{step} refused: the covariance would not be positive semi-definite")]
    IndefiniteCovariance {
        /// `"prediction"` or `"correction"`.
        step: &'static str,
    },
    /// A quaternion cannot be turned into an orientation (zero or non-finite).
    #[error("quaternion ({x}, {y}, {z}, {w}) is not a usable orientation: {reason}")]
    BadQuaternion {
        /// x component.
        x: f64,
        /// y component.
        y: f64,
        /// z component.
        z: f64,
        /// w component.
        w: f64,
        /// Why it was refused.
        reason: &'static str,
    },
    /// A sensor id does not belong to this estimator, or a sensor was fed the wrong input type.
    #[error("sensor `{sensor}`: {reason}")]
    Sensor {
        /// Sensor name (or id).
        sensor: String,
        /// What is wrong.
        reason: String,
    },
    /// A configuration value is invalid.
    #[error("configuration `{key}`: {reason}")]
    Config {
        /// The parameter (robot_localization name where there is one).
        key: String,
        /// Why it was refused.
        reason: String,
    },
    /// A static transform needed by a sensor is missing.
    #[error("no static transform from `{parent}` to `{child}`")]
    MissingTransform {
        /// Parent frame.
        parent: String,
        /// Child frame.
        child: String,
    },
    /// A YAML document could not be parsed.
    #[error("YAML: {0}")]
    Yaml(String),
    /// A recorded-run CSV file could not be read.
    #[error("{file}:{line}: {reason}")]
    Csv {
        /// File (or input name).
        file: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
}

/// `Result` with this crate's [`Error`](enum@Error).
pub type Result<T> = std::result::Result<T, Error>;
