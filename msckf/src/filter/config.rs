//! Filter parameters, their defaults (EuRoC: ADIS16448 datasheet densities, VI-Sensor
//! extrinsics) and a YAML loader.

use crate::error::FilterError;
use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// Continuous-time IMU noise densities (Kalibr / datasheet convention).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct ImuNoise {
    /// Gyroscope white noise density σ_g, rad/s/√Hz.
    pub gyro_noise_density: f64,
    /// Gyroscope bias random walk σ_bg, rad/s²/√Hz.
    pub gyro_random_walk: f64,
    /// Accelerometer white noise density σ_a, m/s²/√Hz.
    pub accel_noise_density: f64,
    /// Accelerometer bias random walk σ_ba, m/s³/√Hz.
    pub accel_random_walk: f64,
}

impl Default for ImuNoise {
    /// EuRoC's ADIS16448 values (`mav0/imu0/sensor.yaml`), not inflated.
    fn default() -> Self {
        Self {
            gyro_noise_density: 1.6968e-4,
            gyro_random_walk: 1.9393e-5,
            accel_noise_density: 2.0e-3,
            accel_random_walk: 3.0e-3,
        }
    }
}

/// Standard gravity, m/s² (the value IMU datasheets convert `g` with).
pub const STANDARD_GRAVITY: f64 = 9.80665;

const DEG: f64 = std::f64::consts::PI / 180.0;

/// Correlation time assumed for the SBG Ellipse2-N's in-run biases, s (not on the datasheet;
/// the same as the car's simulated IMU in `vehicle-hal`).
pub const ELLIPSE2_N_BIAS_CORRELATION_TIME: f64 = 100.0;

impl ImuNoise {
    /// All four densities multiplied by `factor`. Datasheet densities describe a still IMU's
    /// white noise; on a moving vehicle vibration, scale-factor and axis-misalignment errors
    /// add to them, which a filter given the bare datasheet values does not expect (it becomes
    /// overconfident). On the semi-real EuRoC V1_01 renders (the real ADIS16448 stream) the
    /// datasheet values × 10 made the MSCKF consistent to a position NEES of 8–9 (59–120 with
    /// the bare values) and cut its ATE by 35–55 % (`docs/benchmarks.md`, issue 16).
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            gyro_noise_density: self.gyro_noise_density * factor,
            gyro_random_walk: self.gyro_random_walk * factor,
            accel_noise_density: self.accel_noise_density * factor,
            accel_random_walk: self.accel_random_walk * factor,
        }
    }

    /// The SBG Ellipse2-N (the car's IMU, `NOTES.md`): gyro angle random walk 0.16 °/√h,
    /// in-run bias 8 °/h; accelerometer velocity random walk 100 µg/√Hz (x, y) and 150 µg/√Hz
    /// (z), in-run bias 20 µg; the in-run biases taken as first-order Gauss–Markov processes
    /// with correlation time [`ELLIPSE2_N_BIAS_CORRELATION_TIME`] (the datasheet gives none;
    /// the car's simulator in `vehicle-hal` assumes the same).
    ///
    /// - `gyro_noise_density` = 0.16 °/√h = 0.16 · (π/180) / 60 = 4.654e-5 rad/s/√Hz;
    /// - `accel_noise_density` = 150 µg/√Hz = 1.471e-3 m/s²/√Hz: the filter has one density
    ///   for all three axes and takes the largest (z), so that no axis is modelled as quieter
    ///   than it is (x and y are over-modelled by 1.5×, which only makes the filter slightly
    ///   conservative; an under-modelled axis would make it overconfident);
    /// - the random walks by [`ImuNoise::gauss_markov_random_walk`]: gyro 8 °/h = 3.879e-5
    ///   rad/s → 5.485e-6 rad/s²/√Hz, accel 20 µg = 1.961e-4 m/s² → 2.774e-5 m/s³/√Hz.
    ///
    /// `g` = [`STANDARD_GRAVITY`].
    pub fn ellipse2_n() -> Self {
        let ug = 1e-6 * STANDARD_GRAVITY;
        let tau = ELLIPSE2_N_BIAS_CORRELATION_TIME;
        Self {
            gyro_noise_density: 0.16 * DEG / 60.0,
            gyro_random_walk: 8.0 * DEG / 3600.0 * (2.0 / tau).sqrt(),
            accel_noise_density: 150.0 * ug,
            accel_random_walk: 20.0 * ug * (2.0 / tau).sqrt(),
        }
    }

    /// The random-walk density (unit of `bias_instability` per √s) of the bias model the
    /// filter uses (`ḃ = n`, a random walk) that matches a first-order Gauss–Markov bias
    /// `ḃ = −b/τ + w` of stationary standard deviation `bias_instability` (σ_b) and correlation
    /// time `correlation_time` (τ, s): `σ_rw = σ_b √(2/τ)`.
    ///
    /// The Gauss–Markov increment over `t` has variance `2 σ_b² (1 − e^{−t/τ})`, which is
    /// `σ_rw² t` for `t ≪ τ` and never more than it: the random walk equals the drift over the
    /// filter's sliding window (seconds) and over-bounds it over long runs (where the
    /// Gauss–Markov variance levels off at `2 σ_b²`), so the filter is never overconfident
    /// about the bias. Returns `None` unless `bias_instability ≥ 0` and `τ > 0` are finite.
    pub fn gauss_markov_random_walk(bias_instability: f64, correlation_time: f64) -> Option<f64> {
        (bias_instability.is_finite()
            && bias_instability >= 0.0
            && correlation_time.is_finite()
            && correlation_time > 0.0)
            .then(|| bias_instability * (2.0 / correlation_time).sqrt())
    }
}

/// Initial standard deviations of the error state (used at initialisation and online reset).
///
/// Serialisable whether or not the `serde` feature is on: it is a section of the YAML file that
/// [`MsckfConfig::from_yaml_str`] reads (`default`, unknown fields refused).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InitialStd {
    /// Roll and pitch, rad.
    pub roll_pitch: f64,
    /// Yaw, rad (unobservable: only the initial uncertainty of the world frame's heading).
    pub yaw: f64,
    /// Gyro bias, rad/s.
    pub gyro_bias: f64,
    /// Velocity, m/s.
    pub velocity: f64,
    /// Accelerometer bias, m/s².
    pub accel_bias: f64,
    /// Position, m.
    pub position: f64,
    /// Extrinsic rotation (when estimated), rad.
    pub extrinsic_rotation: f64,
    /// Extrinsic translation (when estimated), m.
    pub extrinsic_translation: f64,
}

impl Default for InitialStd {
    fn default() -> Self {
        Self {
            roll_pitch: 0.01,
            yaw: 1e-4,
            gyro_bias: 0.01,
            velocity: 0.1,
            accel_bias: 0.1,
            position: 1e-4,
            extrinsic_rotation: 0.0175,
            extrinsic_translation: 0.005,
        }
    }
}

/// Feature triangulation (Levenberg–Marquardt on anchored inverse depth) and its sanity checks.
///
/// Serialisable whether or not the `serde` feature is on: it is a section of the YAML file that
/// [`MsckfConfig::from_yaml_str`] reads (`default`, unknown fields refused).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TriangulationConfig {
    /// Minimum depth in every observing camera, m.
    pub min_depth: f64,
    /// Maximum depth in the anchor camera, m.
    pub max_depth: f64,
    /// Maximum ratio of anchor depth to the largest distance between observing camera centres
    /// (large ratios mean too little parallax).
    pub max_depth_baseline_ratio: f64,
    /// Maximum RMS reprojection residual over all observations, normalised image units.
    pub max_rms_residual: f64,
    /// Maximum Levenberg–Marquardt iterations.
    pub max_iterations: usize,
    /// Minimum number of clones observing a lost feature before it is used.
    pub min_observations: usize,
}

impl Default for TriangulationConfig {
    fn default() -> Self {
        Self {
            min_depth: 0.1,
            max_depth: 60.0,
            max_depth_baseline_ratio: 400.0,
            max_rms_residual: 4.0 / 458.0,
            max_iterations: 10,
            min_observations: 3,
        }
    }
}

/// Static initialisation from the IMU.
///
/// Serialisable whether or not the `serde` feature is on: it is a section of the YAML file that
/// [`MsckfConfig::from_yaml_str`] reads (`default`, unknown fields refused).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StaticInitConfig {
    /// Initialise automatically from the first `duration` seconds of still IMU data.
    pub automatic: bool,
    /// Length of the still window, s.
    pub duration: f64,
    /// Largest accelerometer standard deviation (norm of the per-axis std) of a still window, m/s².
    pub max_accel_std: f64,
    /// Largest gyroscope standard deviation (norm of the per-axis std) of a still window, rad/s.
    pub max_gyro_std: f64,
}

impl Default for StaticInitConfig {
    fn default() -> Self {
        Self {
            automatic: true,
            duration: 1.0,
            max_accel_std: 0.25,
            max_gyro_std: 0.05,
        }
    }
}

/// All parameters of [`super::Msckf`].
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(try_from = "MsckfConfigFile", into = "MsckfConfigFile")
)]
pub struct MsckfConfig {
    /// Gravity magnitude, m/s² (world gravity is `(0, 0, −gravity)`, world `z` up).
    pub gravity: f64,
    /// IMU noise densities.
    pub noise: ImuNoise,
    /// Standard deviation of one normalised image coordinate (`x/z`, `y/z`) of an observation;
    /// pixel noise divided by the focal length (default 1 px at EuRoC's f ≈ 458 px).
    pub observation_sigma: f64,
    /// `T_BS` of cam0: maps cam0 points into the body (IMU) frame.
    pub t_body_cam0: Isometry3<f64>,
    /// Maps cam0 points into cam1 (`StereoRig::t_c1_c0`).
    pub t_cam1_cam0: Isometry3<f64>,
    /// Estimate the body–cam0 extrinsics online (error state of 21 instead of 15).
    pub estimate_extrinsics: bool,
    /// Observability-constrained EKF (OC-EKF) modification of Φ and H.
    pub observability_constraint: bool,
    /// OC-EKF: after an update that leaves a first estimate (the IMU's, or a clone's position
    /// at augmentation) farther than this from its estimate, m, the first estimates all move to
    /// the current estimates — if that adds at most [`MsckfConfig::relinearize_max_gain`] of
    /// yaw information (`first_estimates`; `docs/msckf.md`, *Stale first estimates*).
    /// `f64::INFINITY` never moves them (the OC-EKF of Hesch et al. as published).
    pub relinearize_distance: f64,
    /// OC-EKF: the largest relative increase of the information along the unobservable yaw
    /// direction, `N'ᵀP⁻¹N' / NᵀP⁻¹N − 1`, that moving the first estimates may cause (≥ 0).
    pub relinearize_max_gain: f64,
    /// Sliding-window size (number of camera clones).
    pub max_clones: usize,
    /// Pruning: clones closer than this rotation to the key clone are redundant, rad.
    pub rotation_threshold: f64,
    /// Pruning: clones closer than this distance to the key clone are redundant, m.
    pub translation_threshold: f64,
    /// Pruning: clones are redundant only while more than this fraction of features is tracked.
    pub tracking_rate_threshold: f64,
    /// Capacity of the feature store (feature tracks kept at once).
    pub max_features: usize,
    /// Probability of the χ² gate (0.95: reject the 5 % most unlikely residuals).
    pub chi2_probability: f64,
    /// Triangulation parameters.
    pub triangulation: TriangulationConfig,
    /// Initial standard deviations.
    pub initial_std: InitialStd,
    /// Static initialisation parameters.
    pub static_init: StaticInitConfig,
    /// Online reset (msckf_vio's `onlineReset`) when a position standard deviation exceeds
    /// this, m; ≤ 0 disables it, the default. The reset drops the window and restarts the
    /// covariance at [`MsckfConfig::initial_std`] around the current state, so the pose it
    /// reports is centimetre-certain although the filter was metres unsure a frame before —
    /// a confident wrong pose unless the consumer takes
    /// [`UpdateReport::online_reset`](super::UpdateReport::online_reset) as the
    /// start of a new odometry frame (`docs/msckf.md`, *Initialisation and reset*).
    pub position_std_threshold: f64,
    /// Longest single propagation step, s; longer IMU intervals (gaps) are sub-stepped.
    pub max_propagation_step: f64,
    /// Longest IMU gap the filter bridges, s. An IMU sample more than this after the previous
    /// sample (or, with none since initialisation, after the state time), or a frame more than
    /// this after the latest IMU sample (or, with no IMU data at all, after the state time), is
    /// refused with [`FilterError::ImuGap`] and the state is left unchanged. Default 1.0 s
    /// ([`MsckfConfig::ground_vehicle`]: 0.5 s); `docs/msckf.md` (IMU gaps) has the rationale
    /// and how an application recovers.
    pub max_imu_gap: f64,
    /// IMU samples buffered between frames.
    pub imu_buffer_capacity: usize,
}

/// EuRoC `cam0/sensor.yaml` `T_BS`, row-major.
const EUROC_T_BS_CAM0: [f64; 16] = [
    0.0148655429818,
    -0.999880929698,
    0.00414029679422,
    -0.0216401454975,
    0.999557249008,
    0.0149672133247,
    0.025715529948,
    -0.064676986768,
    -0.0257744366974,
    0.00375618835797,
    0.999660727178,
    0.00981073058949,
    0.0,
    0.0,
    0.0,
    1.0,
];
/// EuRoC `cam1/sensor.yaml` `T_BS`, row-major.
const EUROC_T_BS_CAM1: [f64; 16] = [
    0.0125552670891,
    -0.999755099723,
    0.0182237714554,
    -0.0198435579556,
    0.999598781151,
    0.0130119051815,
    0.0251588363115,
    0.0453689425024,
    -0.0253898008918,
    0.0179005838253,
    0.999517347078,
    0.00786212447038,
    0.0,
    0.0,
    0.0,
    1.0,
];

/// An isometry from a row-major 4×4 homogeneous matrix; the rotation is re-orthonormalised.
///
/// # Errors
/// [`FilterError::NonFinite`] when a value is not finite; [`FilterError::InvalidConfig`]
/// (named `transform`) when the last row is not `0 0 0 1`, the rotation block is not
/// orthonormal to 1e-6, or it is a reflection (determinant −1: a mirrored axis, e.g. a
/// left-handed camera frame or a sign typo), which no rigid mounting can be.
pub fn isometry_from_row_major(m: &[f64; 16]) -> Result<Isometry3<f64>, FilterError> {
    checked_isometry(m, "transform")
}

/// [`isometry_from_row_major`] with the parameter name used in errors.
fn checked_isometry(m: &[f64; 16], name: &'static str) -> Result<Isometry3<f64>, FilterError> {
    if m.iter().any(|x| !x.is_finite()) {
        return Err(FilterError::NonFinite {
            what: "transform matrix",
        });
    }
    let h = Matrix4::from_row_slice(m);
    let bottom = [h[(3, 0)], h[(3, 1)], h[(3, 2)], h[(3, 3)]];
    if bottom != [0.0, 0.0, 0.0, 1.0] {
        return Err(FilterError::InvalidConfig {
            name,
            value: h[(3, 3)],
            reason: "the last row must be 0 0 0 1",
        });
    }
    let r: Matrix3<f64> = h.fixed_view::<3, 3>(0, 0).into_owned();
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    if err > 1e-6 {
        return Err(FilterError::InvalidConfig {
            name,
            value: err,
            reason: "the rotation is not orthonormal to 1e-6",
        });
    }
    let det = r.determinant();
    if det <= 0.0 {
        return Err(FilterError::InvalidConfig {
            name,
            value: det,
            reason: "the rotation block is a reflection (determinant < 0), not a rotation",
        });
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    Ok(Isometry3::from_parts(
        Translation3::new(h[(0, 3)], h[(1, 3)], h[(2, 3)]),
        rot,
    ))
}

impl MsckfConfig {
    /// The configuration for the paper's car: a kinematic-bicycle vehicle on a flat floor at
    /// ≤ 1 m/s, the SBG Ellipse2-N at base_link (body `x` forward, `y` left, `z` up) and the ZED
    /// stereo camera at 672×376 (f ≈ 350 px) with the given mounting: `t_body_cam0` maps cam0
    /// points into the body frame, `t_cam1_cam0` cam0 points into cam1. The car starts at
    /// rest (automatic static initialisation). Every value and why: `docs/msckf.md`, *Ground
    /// vehicle*.
    ///
    /// | parameter | value |
    /// |---|---|
    /// | `gravity` | [`STANDARD_GRAVITY`] |
    /// | `noise` | [`ImuNoise::ellipse2_n`] (τ = 100 s) |
    /// | `observation_sigma` | 1.2 px / 350 px (1 px, stretched ×1.23 RMS by the lens' undistortion) |
    /// | `initial_std` | roll/pitch 0.003 rad, yaw 1e-3 rad, b_g 1e-3 rad/s, v 0.02 m/s, b_a 0.02 m/s², p 0.01 m |
    /// | `static_init` | automatic, 2 s, accel std ≤ 0.15 m/s², gyro std ≤ 0.02 rad/s |
    /// | `max_imu_gap` | 0.5 s |
    /// | `triangulation.max_rms_residual` | 4 px / 350 px |
    /// | everything else | as [`MsckfConfig::default`] (OC-EKF on, 20 clones, χ² at 95 %) |
    ///
    /// ```
    /// use msckf::filter::{Msckf, MsckfConfig};
    /// use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    ///
    /// // Camera axes (x right, y down, z forward) to base_link (x forward, y left, z up),
    /// // pitched 5° nose-down, 1.1 m ahead of the rear axle and 0.93 m above it.
    /// let base = UnitQuaternion::from_basis_unchecked(&[-Vector3::y(), -Vector3::z(), Vector3::x()]);
    /// let pitch = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 5f64.to_radians());
    /// let t_body_cam0 = Isometry3::from_parts(Translation3::new(1.1, 0.06, 0.93), pitch * base);
    /// let t_cam1_cam0 = Isometry3::translation(-0.12, 0.0, 0.0);
    /// let filter = Msckf::new(MsckfConfig::ground_vehicle(t_body_cam0, t_cam1_cam0))?;
    /// assert_eq!(filter.config().max_imu_gap, 0.5);
    /// # Ok::<(), msckf::FilterError>(())
    /// ```
    pub fn ground_vehicle(t_body_cam0: Isometry3<f64>, t_cam1_cam0: Isometry3<f64>) -> Self {
        /// ZED at 672×376, px.
        const FOCAL: f64 = 350.0;
        let d = Self::default();
        Self {
            gravity: STANDARD_GRAVITY,
            noise: ImuNoise::ellipse2_n(),
            observation_sigma: 1.2 / FOCAL,
            t_body_cam0,
            t_cam1_cam0,
            triangulation: TriangulationConfig {
                max_rms_residual: 4.0 / FOCAL,
                ..d.triangulation
            },
            initial_std: InitialStd {
                roll_pitch: 0.003,
                yaw: 1e-3,
                gyro_bias: 1e-3,
                velocity: 0.02,
                accel_bias: 0.02,
                position: 0.01,
                ..d.initial_std
            },
            static_init: StaticInitConfig {
                automatic: true,
                duration: 2.0,
                max_accel_std: 0.15,
                max_gyro_std: 0.02,
            },
            max_imu_gap: 0.5,
            ..d
        }
    }

    /// EuRoC's cam0 `T_BS` and cam0 → cam1 transform (`T_BS1⁻¹ T_BS0`).
    pub fn euroc_extrinsics() -> (Isometry3<f64>, Isometry3<f64>) {
        // The constants are valid transforms; fall back to identity only if they were not.
        let b0 =
            isometry_from_row_major(&EUROC_T_BS_CAM0).unwrap_or_else(|_| Isometry3::identity());
        let b1 =
            isometry_from_row_major(&EUROC_T_BS_CAM1).unwrap_or_else(|_| Isometry3::identity());
        (b0, b1.inverse() * b0)
    }

    /// Checks that every parameter is usable.
    ///
    /// # Errors
    /// [`FilterError::InvalidConfig`] naming the first bad parameter.
    pub fn validate(&self) -> Result<(), FilterError> {
        let positive = [
            ("gravity", self.gravity),
            ("gyro_noise_density", self.noise.gyro_noise_density),
            ("gyro_random_walk", self.noise.gyro_random_walk),
            ("accel_noise_density", self.noise.accel_noise_density),
            ("accel_random_walk", self.noise.accel_random_walk),
            ("observation_sigma", self.observation_sigma),
            ("initial_std.roll_pitch", self.initial_std.roll_pitch),
            ("initial_std.yaw", self.initial_std.yaw),
            ("initial_std.gyro_bias", self.initial_std.gyro_bias),
            ("initial_std.velocity", self.initial_std.velocity),
            ("initial_std.accel_bias", self.initial_std.accel_bias),
            ("initial_std.position", self.initial_std.position),
            (
                "initial_std.extrinsic_rotation",
                self.initial_std.extrinsic_rotation,
            ),
            (
                "initial_std.extrinsic_translation",
                self.initial_std.extrinsic_translation,
            ),
            ("triangulation.min_depth", self.triangulation.min_depth),
            ("triangulation.max_depth", self.triangulation.max_depth),
            (
                "triangulation.max_depth_baseline_ratio",
                self.triangulation.max_depth_baseline_ratio,
            ),
            (
                "triangulation.max_rms_residual",
                self.triangulation.max_rms_residual,
            ),
            ("static_init.duration", self.static_init.duration),
            ("static_init.max_accel_std", self.static_init.max_accel_std),
            ("static_init.max_gyro_std", self.static_init.max_gyro_std),
            ("max_propagation_step", self.max_propagation_step),
            ("max_imu_gap", self.max_imu_gap),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(FilterError::InvalidConfig {
                    name,
                    value,
                    reason: "must be finite and positive",
                });
            }
        }
        let finite = [
            ("rotation_threshold", self.rotation_threshold),
            ("translation_threshold", self.translation_threshold),
            ("tracking_rate_threshold", self.tracking_rate_threshold),
            ("position_std_threshold", self.position_std_threshold),
        ];
        for (name, value) in finite {
            if !value.is_finite() {
                return Err(FilterError::InvalidConfig {
                    name,
                    value,
                    reason: "must be finite",
                });
            }
        }
        if self.relinearize_distance.is_nan() || self.relinearize_distance <= 0.0 {
            return Err(FilterError::InvalidConfig {
                name: "relinearize_distance",
                value: self.relinearize_distance,
                reason: "must be positive (infinity: never)",
            });
        }
        if !(self.relinearize_max_gain >= 0.0 && self.relinearize_max_gain.is_finite()) {
            return Err(FilterError::InvalidConfig {
                name: "relinearize_max_gain",
                value: self.relinearize_max_gain,
                reason: "must be finite and not negative",
            });
        }
        if !(self.chi2_probability > 0.0 && self.chi2_probability < 1.0) {
            return Err(FilterError::InvalidConfig {
                name: "chi2_probability",
                value: self.chi2_probability,
                reason: "must be in (0, 1)",
            });
        }
        if self.triangulation.min_depth >= self.triangulation.max_depth {
            return Err(FilterError::InvalidConfig {
                name: "triangulation.min_depth",
                value: self.triangulation.min_depth,
                reason: "must be below triangulation.max_depth",
            });
        }
        let counts = [
            ("max_clones", self.max_clones, 4usize, 200usize),
            ("max_features", self.max_features, 1, 1_000_000),
            (
                "triangulation.max_iterations",
                self.triangulation.max_iterations,
                1,
                1000,
            ),
            (
                "triangulation.min_observations",
                self.triangulation.min_observations,
                2,
                1000,
            ),
            (
                "imu_buffer_capacity",
                self.imu_buffer_capacity,
                2,
                10_000_000,
            ),
        ];
        for (name, value, lo, hi) in counts {
            if value < lo || value > hi {
                return Err(FilterError::InvalidConfig {
                    name,
                    value: value as f64,
                    reason: "out of range (max_clones 4..=200, min_observations ≥ 2, others ≥ 1)",
                });
            }
        }
        for (name, t) in [
            ("t_body_cam0", &self.t_body_cam0),
            ("t_cam1_cam0", &self.t_cam1_cam0),
        ] {
            let v = t.translation.vector;
            let q = t.rotation.coords;
            if v.iter().chain(q.iter()).any(|x| !x.is_finite()) {
                return Err(FilterError::InvalidConfig {
                    name,
                    value: f64::NAN,
                    reason: "transform is not finite",
                });
            }
        }
        Ok(())
    }

    /// Reads a configuration from YAML text; keys not given keep their defaults.
    ///
    /// Flat keys (all optional): `gravity`, `gyro_noise_density`, `gyro_random_walk`,
    /// `accel_noise_density`, `accel_random_walk`, `observation_sigma`, `T_body_cam0` and
    /// `T_cam1_cam0` (16 numbers, row-major 4×4, or a Kalibr/EuRoC-style map with `data`),
    /// `estimate_extrinsics`, `observability_constraint`, `relinearize_distance` (a number or
    /// `.inf`), `relinearize_max_gain`, `max_clones`, `rotation_threshold`,
    /// `translation_threshold`, `tracking_rate_threshold`, `max_features`, `chi2_probability`,
    /// `position_std_threshold`, `max_propagation_step`, `max_imu_gap`, `imu_buffer_capacity`;
    /// grouped keys
    /// `triangulation: {min_depth, max_depth, max_depth_baseline_ratio, max_rms_residual,
    /// max_iterations, min_observations}`, `initial_std: {roll_pitch, yaw, gyro_bias, velocity,
    /// accel_bias, position, extrinsic_rotation, extrinsic_translation}`, `static_init:
    /// {automatic, duration, max_accel_std, max_gyro_std}`. Unknown keys are errors (typos
    /// would otherwise be silently ignored).
    ///
    /// # Errors
    /// [`FilterError::Yaml`] for malformed YAML, unknown keys or wrongly typed values,
    /// [`FilterError::InvalidConfig`] when the result does not validate.
    pub fn from_yaml_str(text: &str) -> Result<Self, FilterError> {
        let file: MsckfConfigFile =
            crate::yaml::parse_or_default(text).map_err(FilterError::Yaml)?;
        Self::try_from(file)
    }

    /// [`MsckfConfig::from_yaml_str`] of a section of a larger YAML document, errors naming the
    /// path after `prefix`.
    pub(crate) fn from_yaml_value(
        value: serde_norway::Value,
        prefix: &str,
    ) -> Result<Self, FilterError> {
        if value.is_null() {
            return Ok(Self::default());
        }
        let file: MsckfConfigFile =
            crate::yaml::from_value(value, prefix).map_err(FilterError::Yaml)?;
        Self::try_from(file)
    }
}

/// The YAML shape of [`MsckfConfig`] (and its serde shape with the `serde` feature): the noise
/// densities flat, the transforms as 16 row-major numbers or a Kalibr map with `data`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub(crate) struct MsckfConfigFile {
    gravity: f64,
    gyro_noise_density: f64,
    gyro_random_walk: f64,
    accel_noise_density: f64,
    accel_random_walk: f64,
    observation_sigma: f64,
    /// `None` (not given) keeps the default transform exactly (not through a matrix).
    #[serde(rename = "T_body_cam0", skip_serializing_if = "Option::is_none")]
    t_body_cam0: Option<TransformFile>,
    #[serde(rename = "T_cam1_cam0", skip_serializing_if = "Option::is_none")]
    t_cam1_cam0: Option<TransformFile>,
    estimate_extrinsics: bool,
    observability_constraint: bool,
    relinearize_distance: f64,
    relinearize_max_gain: f64,
    max_clones: usize,
    rotation_threshold: f64,
    translation_threshold: f64,
    tracking_rate_threshold: f64,
    max_features: usize,
    chi2_probability: f64,
    position_std_threshold: f64,
    max_propagation_step: f64,
    max_imu_gap: f64,
    imu_buffer_capacity: usize,
    triangulation: TriangulationConfig,
    initial_std: InitialStd,
    static_init: StaticInitConfig,
}

/// A transform in a YAML file: 16 numbers (row-major 4×4) or a Kalibr/EuRoC map
/// `{rows: 4, cols: 4, data: [16 numbers]}`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(untagged)]
enum TransformFile {
    /// 16 numbers, row-major.
    List(Vec<f64>),
    /// Kalibr/EuRoC style.
    Map {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        rows: Option<usize>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        cols: Option<usize>,
        data: Vec<f64>,
    },
}

impl TransformFile {
    fn from_isometry(t: &Isometry3<f64>) -> Self {
        let m = t.to_homogeneous();
        Self::List((0..16).map(|k| m[(k / 4, k % 4)]).collect())
    }

    fn to_isometry(&self, key: &'static str) -> Result<Isometry3<f64>, FilterError> {
        let (Self::List(list) | Self::Map { data: list, .. }) = self;
        let m: [f64; 16] = list.as_slice().try_into().map_err(|_| {
            FilterError::Yaml(format!("`{key}` has {} numbers, expected 16", list.len()))
        })?;
        checked_isometry(&m, key)
    }
}

impl Default for MsckfConfigFile {
    /// The defaults, the transforms not given.
    fn default() -> Self {
        Self {
            t_body_cam0: None,
            t_cam1_cam0: None,
            ..MsckfConfig::default().into()
        }
    }
}

impl From<MsckfConfig> for MsckfConfigFile {
    fn from(c: MsckfConfig) -> Self {
        Self {
            gravity: c.gravity,
            gyro_noise_density: c.noise.gyro_noise_density,
            gyro_random_walk: c.noise.gyro_random_walk,
            accel_noise_density: c.noise.accel_noise_density,
            accel_random_walk: c.noise.accel_random_walk,
            observation_sigma: c.observation_sigma,
            t_body_cam0: Some(TransformFile::from_isometry(&c.t_body_cam0)),
            t_cam1_cam0: Some(TransformFile::from_isometry(&c.t_cam1_cam0)),
            estimate_extrinsics: c.estimate_extrinsics,
            observability_constraint: c.observability_constraint,
            relinearize_distance: c.relinearize_distance,
            relinearize_max_gain: c.relinearize_max_gain,
            max_clones: c.max_clones,
            rotation_threshold: c.rotation_threshold,
            translation_threshold: c.translation_threshold,
            tracking_rate_threshold: c.tracking_rate_threshold,
            max_features: c.max_features,
            chi2_probability: c.chi2_probability,
            position_std_threshold: c.position_std_threshold,
            max_propagation_step: c.max_propagation_step,
            max_imu_gap: c.max_imu_gap,
            imu_buffer_capacity: c.imu_buffer_capacity,
            triangulation: c.triangulation,
            initial_std: c.initial_std,
            static_init: c.static_init,
        }
    }
}

impl TryFrom<MsckfConfigFile> for MsckfConfig {
    type Error = FilterError;

    /// The configuration of a file, validated ([`MsckfConfig::validate`]).
    fn try_from(f: MsckfConfigFile) -> Result<Self, FilterError> {
        let d = Self::default();
        let transform = |t: &Option<TransformFile>, key, default| match t {
            Some(t) => t.to_isometry(key),
            None => Ok(default),
        };
        let cfg = Self {
            gravity: f.gravity,
            noise: ImuNoise {
                gyro_noise_density: f.gyro_noise_density,
                gyro_random_walk: f.gyro_random_walk,
                accel_noise_density: f.accel_noise_density,
                accel_random_walk: f.accel_random_walk,
            },
            observation_sigma: f.observation_sigma,
            t_body_cam0: transform(&f.t_body_cam0, "T_body_cam0", d.t_body_cam0)?,
            t_cam1_cam0: transform(&f.t_cam1_cam0, "T_cam1_cam0", d.t_cam1_cam0)?,
            estimate_extrinsics: f.estimate_extrinsics,
            observability_constraint: f.observability_constraint,
            relinearize_distance: f.relinearize_distance,
            relinearize_max_gain: f.relinearize_max_gain,
            max_clones: f.max_clones,
            rotation_threshold: f.rotation_threshold,
            translation_threshold: f.translation_threshold,
            tracking_rate_threshold: f.tracking_rate_threshold,
            max_features: f.max_features,
            chi2_probability: f.chi2_probability,
            triangulation: f.triangulation,
            initial_std: f.initial_std,
            static_init: f.static_init,
            position_std_threshold: f.position_std_threshold,
            max_propagation_step: f.max_propagation_step,
            max_imu_gap: f.max_imu_gap,
            imu_buffer_capacity: f.imu_buffer_capacity,
        };
        cfg.validate()?;
        Ok(cfg)
    }
}

impl Default for MsckfConfig {
    fn default() -> Self {
        let (t_body_cam0, t_cam1_cam0) = Self::euroc_extrinsics();
        Self {
            gravity: 9.81,
            noise: ImuNoise::default(),
            observation_sigma: 1.0 / 458.0,
            t_body_cam0,
            t_cam1_cam0,
            estimate_extrinsics: false,
            observability_constraint: true,
            relinearize_distance: 0.05,
            relinearize_max_gain: 0.1,
            max_clones: 20,
            rotation_threshold: 0.2618,
            translation_threshold: 0.4,
            tracking_rate_threshold: 0.5,
            max_features: 2000,
            chi2_probability: 0.95,
            triangulation: TriangulationConfig::default(),
            initial_std: InitialStd::default(),
            static_init: StaticInitConfig::default(),
            position_std_threshold: 0.0,
            max_propagation_step: 0.01,
            max_imu_gap: 1.0,
            imu_buffer_capacity: 20_000,
        }
    }
}
