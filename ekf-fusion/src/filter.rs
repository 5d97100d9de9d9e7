//! The seam between measurement handling and the estimation algorithm.
//!
//! [`crate::Estimator`] does everything that does not depend on the algorithm (frames, sensor
//! modes, time ordering, history, control); a [`Filter`] only predicts and corrects. The EKF is
//! [`crate::Ekf`]; an unscented filter would implement the same trait with
//! [`crate::model::propagate`] and [`Measurement::sanitize`] and need nothing else changed.

use crate::control::ControlAcceleration;
use crate::error::Result;
use crate::measurement::Measurement;
use crate::state::{
    ANGULAR_VELOCITY, LINEAR_VELOCITY, POSITION, StateMask, StateMatrix, StateVector,
};

/// A recursive state estimator over the 15-D state.
pub trait Filter {
    /// The state estimate `x`.
    fn state(&self) -> &StateVector;

    /// The state covariance `P`.
    fn covariance(&self) -> &StateMatrix;

    /// Replaces state and covariance (initialisation, roll-back). The caller guarantees they are
    /// finite and `P` is symmetric positive semi-definite.
    fn set_estimate(&mut self, state: StateVector, covariance: StateMatrix);

    /// Predicts `dt` seconds ahead (`dt ≥ 0`) with the motion model and control accelerations.
    ///
    /// # Errors
    /// [`crate::Error::NegativeTimeStep`], [`crate::Error::NonFiniteTime`],
    /// [`crate::Error::NonFiniteResult`] or [`crate::Error::IndefiniteCovariance`] — the estimate
    /// is then unchanged.
    fn predict(&mut self, dt: f64, control: &ControlAcceleration) -> Result<()>;

    /// Fuses one measurement.
    ///
    /// A measurement rejected by its Mahalanobis gate is not an error: it is reported in the
    /// returned [`Correction`].
    ///
    /// # Errors
    /// [`crate::Error::InnovationNotPositiveDefinite`], [`crate::Error::NonFiniteResult`] or
    /// [`crate::Error::IndefiniteCovariance`] — the estimate is then unchanged.
    fn correct(&mut self, measurement: &Measurement) -> Result<Correction>;

    /// Fuses the parts of one message (pose, twist, acceleration: one stamp), in that order:
    /// part `k`'s result in slot `k`, `None` where there is no part. Each part is fused or
    /// refused on its own, exactly as by calling [`Filter::correct`] on each in turn, which is
    /// what this default does.
    ///
    /// A filter may fuse them in one correction where that gives the same result in exact
    /// arithmetic ([`crate::Ekf`] does, for parts on disjoint variables: one covariance update
    /// instead of three).
    fn correct_parts(
        &mut self,
        parts: [Option<&Measurement>; 3],
    ) -> [Option<Result<Correction>>; 3] {
        parts.map(|part| part.map(|m| self.correct(m)))
    }
}

/// What a correction did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correction {
    /// What happened to the measurement.
    pub outcome: Outcome,
    /// The variables fused (empty unless `outcome` is [`Outcome::Fused`]).
    pub fused: StateMask,
    /// Measured variables dropped because their value or covariance was NaN or infinite.
    pub dropped_non_finite: StateMask,
    /// Measured variables whose variance was zero, negative or tiny and was floored.
    pub floored_variance: StateMask,
    /// The measurement covariance was not positive semi-definite; only its diagonal was used.
    pub covariance_repaired: bool,
}

/// Outcome of one correction.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Outcome {
    /// The measurement was fused; `mahalanobis_squared` is `νᵀ S⁻¹ ν`.
    Fused {
        /// Squared Mahalanobis distance of the innovation.
        mahalanobis_squared: f64,
    },
    /// The Mahalanobis gate rejected it: `mahalanobis_squared ≥ threshold²`.
    Gated {
        /// Squared Mahalanobis distance of the innovation.
        mahalanobis_squared: f64,
        /// The threshold (standard deviations).
        threshold: f64,
    },
    /// Nothing usable was left after dropping non-finite entries.
    Empty,
    /// It was the first measurement: it initialised the measured variables (robot_localization
    /// copies values and covariance, no correction).
    Initialised,
}

/// Process noise: `Q` per second, optionally scaled with speed.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(deny_unknown_fields)
)]
pub struct ProcessNoise {
    /// `Q` (a rate: the prediction adds `Q·Δ`), symmetric positive semi-definite.
    pub covariance: StateMatrix,
    /// robot_localization's `dynamic_process_noise_covariance`: the 6×6 pose block of `Q` is
    /// scaled by `s²`, `s = ‖(vx, vy, vz, vroll, vpitch, vyaw)‖` (m/s and rad/s mixed, as there), so
    /// a vehicle at rest gains no pose uncertainty.
    pub dynamic: bool,
}

impl ProcessNoise {
    /// robot_localization's default `Q` diagonal (`params/ekf.yaml`), static.
    pub fn robot_localization_default() -> Self {
        let d = [
            0.05, 0.05, 0.06, 0.03, 0.03, 0.06, 0.025, 0.025, 0.04, 0.01, 0.01, 0.02, 0.01, 0.01,
            0.015,
        ];
        Self {
            covariance: StateMatrix::from_diagonal(&StateVector::from_column_slice(&d)),
            dynamic: false,
        }
    }

    /// The `Q` to use at state `x`: [`ProcessNoise::covariance`] with its 6×6 pose block scaled
    /// by [`ProcessNoise::pose_scale`].
    pub fn at(&self, x: &StateVector) -> StateMatrix {
        let s2 = self.pose_scale(x);
        StateMatrix::from_fn(|i, j| self.entry(i, j, s2))
    }

    /// `Q(x)ᵢⱼ` given `pose_scale(x)`: scaled on the pose block when dynamic.
    pub(crate) fn entry(&self, i: usize, j: usize, pose_scale: f64) -> f64 {
        let q = self.covariance[(i, j)];
        let pose = |k: usize| (POSITION..LINEAR_VELOCITY).contains(&k);
        if self.dynamic && pose(i) && pose(j) {
            q * pose_scale
        } else {
            q
        }
    }

    /// The factor on `Q`'s pose block (rows and columns `0..6`) at state `x`: `s²` with
    /// `s = ‖(vx, vy, vz, vroll, vpitch, vyaw)‖` when [`ProcessNoise::dynamic`], else 1.
    pub fn pose_scale(&self, x: &StateVector) -> f64 {
        if self.dynamic {
            (LINEAR_VELOCITY..ANGULAR_VELOCITY + 3)
                .map(|i| x[i] * x[i])
                .sum::<f64>()
        } else {
            1.0
        }
    }
}
