//! The crate's error type.

/// Everything that can go wrong when setting up or running the NMPC: the one error of the crate
/// (every fallible call returns [`crate::Result`]).
///
/// Every variant names the offending value and says why it was rejected. Numerical trouble
/// *inside* a solve (a QP that fails, an iteration or time limit) is not an error: it is reported
/// through [`crate::SolveStatus`] and handled by the [`crate::Controller`]'s fallbacks.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A vector has the wrong number of entries.
    #[error("`{name}` has {actual} entries, expected {expected}")]
    Dimension {
        /// Which value.
        name: &'static str,
        /// How many entries were expected.
        expected: usize,
        /// How many were given.
        actual: usize,
    },
    /// A number is NaN or infinite where a finite value is required.
    #[error("`{name}`[{index}] = {value} is not finite")]
    NotFinite {
        /// Which value.
        name: &'static str,
        /// Index of the entry.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A parameter is outside its admissible range.
    #[error("`{name}` = {value} is invalid: {reason}")]
    Invalid {
        /// Which value.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// Times given to the controller or a reference went backwards.
    #[error("time {time} s is earlier than the previous time {previous} s")]
    TimeNotIncreasing {
        /// The time given now.
        time: f64,
        /// The time given before.
        previous: f64,
    },
    /// A reference (waypoint list or sampled curve) cannot be used.
    #[error("invalid reference: {0}")]
    Reference(&'static str),
    /// The QP back end could not be set up (for example Clarabel rejected the problem data).
    #[error("QP solver set-up failed: {0}")]
    QpSetup(String),
    /// A solver was given a problem of a different shape than the one it was built for.
    #[error("solver was built for {expected}, got {actual}")]
    ShapeMismatch {
        /// The shape the solver was built for.
        expected: String,
        /// The shape it was given.
        actual: String,
    },
    /// A problem file of the `ocp_solve` format was rejected (feature `json`).
    #[cfg(feature = "json")]
    #[error(transparent)]
    ProblemFile(#[from] crate::problem_file::ProblemFileError),
}

/// `Result` with the crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// Checks that `v` has `expected` entries, all finite.
pub(crate) fn check_vector(name: &'static str, v: &[f64], expected: usize) -> Result<()> {
    if v.len() != expected {
        return Err(Error::Dimension {
            name,
            expected,
            actual: v.len(),
        });
    }
    check_finite(name, v)
}

/// Checks that every entry of `v` is finite.
pub(crate) fn check_finite(name: &'static str, v: &[f64]) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(Error::NotFinite {
            name,
            index,
            value: v[index],
        }),
        None => Ok(()),
    }
}
