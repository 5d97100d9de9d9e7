//! The per-wheel error model that drives the pose covariance.

use nalgebra::RealField;

use crate::Error;
use crate::scalar::{non_negative_finite, to_scalar};

/// Per-wheel odometry error model.
///
/// For each wheel `i ∈ {l, r}`, the error of the distance it has rolled in total, `D_i`
/// (the sum of `|d_i|` over all steps), has variance
///
/// ```text
/// σ_i²(D_i) = k_i · D_i + (ε_i · D_i)²
/// ```
///
/// * `k_i` (m²/m = m): the **random** part — slip, surface roughness, tick quantisation —
///   a random walk whose variance grows linearly with the distance rolled.
/// * `ε_i` (dimensionless): the **systematic** part — the relative uncertainty of the wheel's
///   effective rolling radius (tyre pressure, load, wear) — whose standard deviation grows
///   linearly with the distance rolled.
///
/// Each step adds the *increment* of that variance, `σ_i²(D_i + |d_i|) − σ_i²(D_i)`, as
/// independent noise on the step's wheel distances; the odometer propagates it to the pose
/// through the step's Jacobians. The per-wheel distance variance is then exactly that of a
/// constant radius error, but the cross-step correlation of such an error is not carried: on a
/// long straight the lateral variance is two thirds of a constant error's, and on a retraced
/// path the error is never allowed to cancel. In exchange no step ever removes uncertainty.
/// `docs/wheel-odom.md` gives the derivation and tuning advice.
///
/// Construct with [`ErrorModel::try_from`] an [`ErrorModelParams`]; with the `serde` feature an
/// `ErrorModel` deserialises from the same fields, through the same check.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(
        try_from = "ErrorModelParams<T>",
        into = "ErrorModelParams<T>",
        bound(
            serialize = "T: serde::Serialize",
            deserialize = "T: serde::Deserialize<'de>"
        )
    )
)]
pub struct ErrorModel<T: RealField + Copy = f64> {
    left_variance_per_metre: T,
    right_variance_per_metre: T,
    left_scale_std: T,
    right_scale_std: T,
    lateral_velocity_std: T,
}

/// The five numbers of an [`ErrorModel`], by name, unchecked: fill them in and convert with
/// [`ErrorModel::try_from`], which validates them. The default is [`ErrorModel::default`]'s.
///
/// ```
/// use wheel_odom::{ErrorModel, ErrorModelParams};
///
/// let model = ErrorModel::try_from(ErrorModelParams {
///     left_variance_per_metre: 4e-6,
///     right_variance_per_metre: 4e-6,
///     ..ErrorModelParams::default()
/// })?;
/// assert_eq!(model.left_scale_std(), 0.002);
/// # Ok::<(), wheel_odom::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct ErrorModelParams<T: RealField + Copy = f64> {
    /// `k_l`, m²/m: the random part of the left wheel's distance error.
    pub left_variance_per_metre: T,
    /// `k_r`, m²/m.
    pub right_variance_per_metre: T,
    /// `ε_l`, relative (0.002 = 0.2 %): the systematic part (rolling radius uncertainty).
    pub left_scale_std: T,
    /// `ε_r`, relative.
    pub right_scale_std: T,
    /// Standard deviation, m/s, of the non-holonomic constraint `v_y = 0` reported in the
    /// fusion output (side slip).
    pub lateral_velocity_std: T,
}

impl<T: RealField + Copy> Default for ErrorModelParams<T> {
    fn default() -> Self {
        ErrorModel::default().params()
    }
}

impl<T: RealField + Copy> TryFrom<ErrorModelParams<T>> for ErrorModel<T> {
    type Error = Error;

    /// Builds an error model; every value must be finite and non-negative.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first bad value.
    fn try_from(p: ErrorModelParams<T>) -> Result<Self, Error> {
        Ok(Self {
            left_variance_per_metre: non_negative_finite(
                "left_variance_per_metre",
                p.left_variance_per_metre,
            )?,
            right_variance_per_metre: non_negative_finite(
                "right_variance_per_metre",
                p.right_variance_per_metre,
            )?,
            left_scale_std: non_negative_finite("left_scale_std", p.left_scale_std)?,
            right_scale_std: non_negative_finite("right_scale_std", p.right_scale_std)?,
            lateral_velocity_std: non_negative_finite(
                "lateral_velocity_std",
                p.lateral_velocity_std,
            )?,
        })
    }
}

impl<T: RealField + Copy> From<ErrorModel<T>> for ErrorModelParams<T> {
    fn from(m: ErrorModel<T>) -> Self {
        m.params()
    }
}

impl<T: RealField + Copy> ErrorModel<T> {
    /// The five numbers, by name.
    pub fn params(&self) -> ErrorModelParams<T> {
        ErrorModelParams {
            left_variance_per_metre: self.left_variance_per_metre,
            right_variance_per_metre: self.right_variance_per_metre,
            left_scale_std: self.left_scale_std,
            right_scale_std: self.right_scale_std,
            lateral_velocity_std: self.lateral_velocity_std,
        }
    }

    /// A model with no error at all: the covariance stays at its initial value.
    pub fn exact() -> Self {
        Self {
            left_variance_per_metre: T::zero(),
            right_variance_per_metre: T::zero(),
            left_scale_std: T::zero(),
            right_scale_std: T::zero(),
            lateral_velocity_std: T::zero(),
        }
    }

    /// `k_l`, m²/m.
    pub fn left_variance_per_metre(&self) -> T {
        self.left_variance_per_metre
    }
    /// `k_r`, m²/m.
    pub fn right_variance_per_metre(&self) -> T {
        self.right_variance_per_metre
    }
    /// `ε_l`, relative.
    pub fn left_scale_std(&self) -> T {
        self.left_scale_std
    }
    /// `ε_r`, relative.
    pub fn right_scale_std(&self) -> T {
        self.right_scale_std
    }
    /// Standard deviation of the lateral velocity constraint, m/s.
    pub fn lateral_velocity_std(&self) -> T {
        self.lateral_velocity_std
    }

    /// The variances `(σ_l², σ_r²)` (m²) to add for a step in which the wheels roll `d_left`,
    /// `d_right` after having rolled `rolled_left`, `rolled_right` metres in total.
    pub fn step_variances(&self, rolled_left: T, rolled_right: T, d_left: T, d_right: T) -> (T, T) {
        // σ²(D + |d|) − σ²(D) = k·|d| + ε²·(2·D·|d| + d²), written without the cancellation.
        let inc = |k: T, eps: T, rolled: T, d: T| {
            let a = d.abs();
            k * a + eps * eps * (to_scalar::<T>(2.0) * rolled + a) * a
        };
        (
            inc(
                self.left_variance_per_metre,
                self.left_scale_std,
                rolled_left,
                d_left,
            ),
            inc(
                self.right_variance_per_metre,
                self.right_scale_std,
                rolled_right,
                d_right,
            ),
        )
    }
}

impl<T: RealField + Copy> Default for ErrorModel<T> {
    /// `k = 1·10⁻⁴ m²/m` (1 cm standard deviation per wheel after 1 m), `ε = 0.2 %`,
    /// lateral velocity 0.05 m/s: a car tyre on pavement, to be tuned per vehicle.
    fn default() -> Self {
        Self {
            left_variance_per_metre: to_scalar(1e-4),
            right_variance_per_metre: to_scalar(1e-4),
            left_scale_std: to_scalar(0.002),
            right_scale_std: to_scalar(0.002),
            lateral_velocity_std: to_scalar(0.05),
        }
    }
}
