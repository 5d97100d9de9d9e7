//! Typed configuration of an [`crate::Estimator`] (a builder with robot_localization's defaults,
//! except where these are defects — see `docs/ekf-fusion.md`).

use crate::control::ControlConfig;
use crate::error::{Error, Result};
use crate::filter::ProcessNoise;
use crate::frames::{Frames, StaticTransform};
use crate::sensor::SensorConfig;
use crate::state::{StateMatrix, StateVector};

/// What to do with a measurement older than the filter's last update.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum LateMeasurements {
    /// Refuse it with [`Error::OutOfOrder`].
    Reject,
    /// `smooth_lagged_data`: roll back to the last saved state before it and replay the saved
    /// measurements after it, keeping `history_length` seconds (at most `capacity` measurements).
    Smooth {
        /// Seconds of history kept (`history_length`).
        history_length: f64,
        /// Most measurements kept; the buffer is allocated once, at construction.
        capacity: usize,
    },
}

/// How far a measurement's stamp may be from the filter's clock (robot_localization has no such
/// check: one odometry stamp 10⁶ s in the future makes it integrate the velocity for 10⁶ s).
///
/// A measurement, [`crate::Estimator::predict_to`] or [`crate::Estimator::advance_to`] more than
/// the limit ahead of the filter's clock, or a measurement more than the limit behind it, is
/// refused with [`Error::TimeJump`]. A real jump of the time base (a bag that loops, a clock
/// resynchronised, a data gap longer than the limit) is told from a glitch by agreement:
/// `confirmations` consecutive refused stamps within `limit` of each other re-anchor the clock
/// at the last of them (see [`crate::Estimator::process`]).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct TimeGuard {
    /// The largest gap (s); `None`: `max(10 · sensor_timeout, 50 / frequency)` (1 s at
    /// robot_localization's usual 50 Hz and 0.1 s timeout). `f64::INFINITY` turns the check off.
    pub max_jump: Option<f64>,
    /// Consecutive agreeing refusals that prove a jump real (at least 2; default 3).
    pub confirmations: usize,
}

impl Default for TimeGuard {
    fn default() -> Self {
        Self {
            max_jump: None,
            confirmations: 3,
        }
    }
}

/// Settings of the per-sensor innovation-consistency monitor (see [`crate::Health`]).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct HealthConfig {
    /// Number of recent measurement parts per sensor the monitor looks at (default 50).
    pub window: usize,
    /// Fewest parts in the window before a sensor can be judged (default 10).
    pub min_samples: usize,
    /// Share of refused or gated parts in the window above which the sensor is `Degraded`
    /// (default 0.2).
    pub degraded_rejections: f64,
    /// Share of refused or gated parts above which the filter has `Diverged` from the sensor
    /// (default 0.5).
    pub diverged_rejections: f64,
    /// Normalised NIS (`Σ d² / Σ dof` over the window) above which the sensor is `Diverged`
    /// (default 10⁶: innovations a thousand standard deviations out on average). Real sensors'
    /// covariances are often far from calibrated — robot_localization's own test2 run reaches a
    /// window NIS of 7·10³ on its IMU, clean — so this only catches the absurd.
    pub diverged_nis: f64,
}

impl Default for HealthConfig {
    fn default() -> Self {
        Self {
            window: 50,
            min_samples: 10,
            degraded_rejections: 0.2,
            diverged_rejections: 0.5,
            diverged_nis: 1e6,
        }
    }
}

/// Everything an [`crate::Estimator`] needs.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct EstimatorConfig {
    /// `frequency` (Hz): rate of a periodic [`crate::Estimator::advance_to`] call. Informational
    /// (the estimator processes each measurement as it comes); also the default sensor timeout.
    pub frequency: f64,
    /// `sensor_timeout` (s): without measurements for this long, `advance_to` predicts.
    pub sensor_timeout: f64,
    /// `two_d_mode`: pin z, roll, pitch and their rates and az to zero.
    pub two_d_mode: bool,
    /// Frame names.
    pub frames: Frames,
    /// `process_noise_covariance` and `dynamic_process_noise_covariance`.
    pub process_noise: ProcessNoise,
    /// `initial_estimate_covariance` (robot_localization's default 1e-9·I, kept for
    /// compatibility; it makes the filter trust its zero initial state for unmeasured variables).
    pub initial_covariance: StateMatrix,
    /// `initial_state`: when set, the filter starts there at the first measurement's time instead
    /// of being initialised by the first measurement.
    pub initial_state: Option<StateVector>,
    /// Handling of out-of-order measurements (`smooth_lagged_data`, `history_length`).
    pub late_measurements: LateMeasurements,
    /// `use_control` and its settings.
    pub control: Option<ControlConfig>,
    /// `gravitational_acceleration` (m/s²).
    pub gravity: f64,
    /// Limits on time jumps.
    pub time_guard: TimeGuard,
    /// The innovation-consistency monitor.
    pub health: HealthConfig,
    /// The sensors.
    pub sensors: Vec<SensorConfig>,
    /// Static transforms (`base_link → sensor`, `world → reference frame`).
    pub transforms: Vec<StaticTransform>,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            frequency: 30.0,
            sensor_timeout: 1.0 / 30.0,
            two_d_mode: false,
            frames: Frames::default(),
            process_noise: ProcessNoise::robot_localization_default(),
            initial_covariance: StateMatrix::identity() * 1e-9,
            initial_state: None,
            late_measurements: LateMeasurements::Reject,
            control: None,
            gravity: 9.80665,
            time_guard: TimeGuard::default(),
            health: HealthConfig::default(),
            sensors: Vec::new(),
            transforms: Vec::new(),
        }
    }
}

impl EstimatorConfig {
    /// Adds a sensor.
    pub fn with_sensor(mut self, sensor: SensorConfig) -> Self {
        self.sensors.push(sensor);
        self
    }

    /// Adds a static transform.
    pub fn with_transform(mut self, transform: StaticTransform) -> Self {
        self.transforms.push(transform);
        self
    }

    /// Sets `two_d_mode`.
    pub fn with_two_d_mode(mut self, on: bool) -> Self {
        self.two_d_mode = on;
        self
    }

    /// Sets the process noise.
    pub fn with_process_noise(mut self, noise: ProcessNoise) -> Self {
        self.process_noise = noise;
        self
    }

    /// Sets the initial covariance.
    pub fn with_initial_covariance(mut self, p0: StateMatrix) -> Self {
        self.initial_covariance = p0;
        self
    }

    /// Sets the late-measurement policy.
    pub fn with_late_measurements(mut self, policy: LateMeasurements) -> Self {
        self.late_measurements = policy;
        self
    }

    /// Enables the control input.
    pub fn with_control(mut self, control: ControlConfig) -> Self {
        self.control = Some(control);
        self
    }

    /// Sets the sensor timeout.
    pub fn with_sensor_timeout(mut self, seconds: f64) -> Self {
        self.sensor_timeout = seconds;
        self
    }

    /// Sets the time-jump limits.
    pub fn with_time_guard(mut self, guard: TimeGuard) -> Self {
        self.time_guard = guard;
        self
    }

    /// The largest gap between a stamp and the filter's clock (s): [`TimeGuard::max_jump`], or
    /// `max(10 · sensor_timeout, 50 / frequency)` when that is `None`.
    pub fn max_time_jump(&self) -> f64 {
        self.time_guard
            .max_jump
            .unwrap_or_else(|| (10.0 * self.sensor_timeout).max(50.0 / self.frequency))
    }

    /// Checks every value; the error names the parameter.
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, reason: String| {
            Err(Error::Config {
                key: key.into(),
                reason,
            })
        };
        if !(self.frequency.is_finite() && self.frequency > 0.0) {
            return bad(
                "frequency",
                format!("{} is not a positive rate", self.frequency),
            );
        }
        if !(self.sensor_timeout.is_finite() && self.sensor_timeout >= 0.0) {
            return bad(
                "sensor_timeout",
                format!("{} is not a non-negative time", self.sensor_timeout),
            );
        }
        if !(self.gravity.is_finite()) {
            return bad(
                "gravitational_acceleration",
                format!("{} is not finite", self.gravity),
            );
        }
        if let Some(j) = self.time_guard.max_jump
            && (j.is_nan() || j <= 0.0)
        {
            return bad("max_time_jump", format!("{j} is not a positive time"));
        }
        if self.time_guard.confirmations < 2 {
            return bad(
                "time_jump_confirmations",
                format!(
                    "{} is below 2: one message cannot prove its own clock right",
                    self.time_guard.confirmations
                ),
            );
        }
        let h = &self.health;
        if h.window == 0 || h.min_samples == 0 || h.min_samples > h.window {
            return bad(
                "health.window",
                format!(
                    "window {} and min_samples {} must satisfy 1 ≤ min_samples ≤ window",
                    h.window, h.min_samples
                ),
            );
        }
        for (key, v) in [
            ("health.degraded_rejections", h.degraded_rejections),
            ("health.diverged_rejections", h.diverged_rejections),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(key, format!("{v} is not a share in [0, 1]"));
            }
        }
        if h.diverged_nis.is_nan() || h.diverged_nis <= 0.0 {
            return bad(
                "health.diverged_nis",
                format!("{} is not positive", h.diverged_nis),
            );
        }
        self.frames.validate()?;
        check_psd("process_noise_covariance", &self.process_noise.covariance)?;
        check_psd("initial_estimate_covariance", &self.initial_covariance)?;
        if let Some(x) = &self.initial_state
            && x.iter().any(|v| !v.is_finite())
        {
            return bad("initial_state", "values must be finite".into());
        }
        if let LateMeasurements::Smooth {
            history_length,
            capacity,
        } = self.late_measurements
        {
            if !(history_length.is_finite() && history_length >= 0.0) {
                return bad(
                    "history_length",
                    format!("{history_length} is not a non-negative time"),
                );
            }
            if capacity == 0 {
                return bad("history_capacity", "must be at least 1".into());
            }
        }
        if let Some(c) = &self.control {
            c.validate()?;
        }
        for (k, s) in self.sensors.iter().enumerate() {
            s.validate()?;
            if self.sensors[..k].iter().any(|o| o.name == s.name) {
                return bad(&s.name, "sensor name used twice".into());
            }
        }
        Ok(())
    }
}

/// Symmetric, finite, non-negative diagonal and positive semi-definite.
fn check_psd(key: &str, m: &StateMatrix) -> Result<()> {
    let err = |reason: String| Error::Config {
        key: key.into(),
        reason,
    };
    if m.iter().any(|v| !v.is_finite()) {
        return Err(err("entries must be finite".into()));
    }
    if (m - m.transpose()).abs().max() > 1e-12 * m.abs().max().max(1.0) {
        return Err(err("matrix is not symmetric".into()));
    }
    let min_eig = m.symmetric_eigenvalues().min();
    if min_eig < -1e-12 * m.abs().max().max(1.0) {
        return Err(err(format!(
            "matrix is not positive semi-definite (smallest eigenvalue {min_eig:e})"
        )));
    }
    Ok(())
}
