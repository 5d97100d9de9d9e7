//! Simulation for the filter and the front end.
//!
//! - A batch stereo-inertial simulator that feeds the filter directly (no images), in the
//!   spirit of OpenVINS's simulator ([`Simulation`]): a smooth B-spline ground truth
//!   ([`BSplineTrajectory`], from control points or a TUM file), landmarks on the walls and
//!   floor of a room around it, stereo observations from a [`StereoObserver`], and IMU readings
//!   derived analytically from the spline with white noise and bias random walks at the given
//!   densities.
//! - A [`Scene`] of textured planar surfaces (floor, ceiling, walls, boxes, pillars, floor
//!   markings) with seeded procedural car-park textures ([`TextureSet`]) and fast ray casts;
//!   [`Scene::around_path`] builds a car park around any 2-D course ([`CorridorConfig`]),
//!   keeping a clearance around every point of it.
//! - A [`StereoRenderer`] that renders stereo images of a scene through real camera models
//!   (distortion included) for the image front end (motion blur:
//!   [`StereoRenderer::render_exposure`]), and a streaming [`StereoObserver`] that
//!   projects landmarks with pixel noise, occlusion and feature tracks straight into
//!   [`FeatureFrame`]s, one frame per call along any trajectory.
//! - Built-in cameras: [`euroc_cameras`], [`zed_vga_cameras`].
//!
//! Everything is seeded (xoshiro256++, integer hashes for image noise) and deterministic. To
//! score a run against the ground truth, use [`crate::eval`] (Umeyama alignment, ATE, RPE).
//! Equations and rules: `docs/msckf-sim.md`.
//!
//! ```
//! use msckf::sim::{CorridorConfig, ObserverConfig, RenderConfig, Scene, StereoObserver, StereoRenderer};
//! use msckf::{Intrinsics, PinholeCamera, RadialTangential};
//! use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
//!
//! // A car park around a 20 m course with a left turn.
//! let path: Vec<Vector2<f64>> = (0..=40)
//!     .map(|k| {
//!         let s = k as f64 * 0.5;
//!         if s < 10.0 { Vector2::new(s, 0.0) } else {
//!             let a = (s - 10.0) / 6.0;
//!             Vector2::new(10.0 + 6.0 * a.sin(), 6.0 * (1.0 - a.cos()))
//!         }
//!     })
//!     .collect();
//! let scene = Scene::around_path(&path, &CorridorConfig::default(), 7)?;
//!
//! // The camera 1.2 m above the start, looking along +x (camera z forward, x right, y down).
//! let r = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
//! let pose = Isometry3::from_parts(
//!     Translation3::new(0.0, 0.0, 1.2),
//!     UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
//! );
//! // A small stereo pair keeps this example quick; `zed_vga_cameras()` gives a 672 × 376 ZED.
//! let cam = |cx| -> Result<_, msckf::CameraError> {
//!     PinholeCamera::new(Intrinsics::new(85.0, 85.0, cx, 60.0)?, RadialTangential::new(-0.17, 0.025, 0.0, 0.0)?, 168, 120)
//! };
//! let (cam0, cam1) = (cam(84.0)?, cam(83.0)?);
//! let t_cam1_cam0 = Isometry3::translation(-0.12, 0.0, 0.0);
//!
//! // One rendered stereo pair.
//! let mut renderer = StereoRenderer::new(cam0, cam1, t_cam1_cam0, RenderConfig::default())?;
//! let (mut left, mut right) = renderer.new_images();
//! renderer.render(&scene, &pose, 0, &mut left, &mut right)?;
//! assert_eq!(left.dimensions(), (168, 120));
//! assert!(left.as_raw().iter().any(|&v| v > 200) && left.as_raw().iter().any(|&v| v < 60));
//!
//! // One observed frame of landmarks on the scene's surfaces, occluded by the scene.
//! let landmarks = scene.sample_landmarks(2.0, 1)?;
//! let mut observer =
//!     StereoObserver::new(cam0, cam1, t_cam1_cam0, landmarks, ObserverConfig::default())?;
//! let frame = observer.observe(&pose, 0.0, Some(&scene))?;
//! assert!(frame.observations.len() > 20);
//! let id = frame.observations[0].id;
//! let index = observer.landmark_of_feature(id).ok_or("an id without a landmark")?;
//! let landmark = observer.landmarks()[index];
//! assert!((landmark - Vector3::new(0.0, 0.0, 1.2)).norm() < 25.0 * 1.5);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod corridor;
mod observer;
mod render;
mod scene;
mod spline;
mod texture;

pub use corridor::CorridorConfig;
pub use observer::{ObserverConfig, StereoObserver};
pub use render::{RenderConfig, StereoRenderer, interpolate_pose};
pub use scene::{
    FootprintSegment, Hit, MARKING_HEIGHT, MAX_COORDINATE, Scene, Surface, SurfaceClass,
    VISIBILITY_TOLERANCE,
};
pub use spline::{BSplineTrajectory, Kinematics};
pub use texture::{Texture, TextureSet};

use crate::camera::{CameraModel, Intrinsics, PinholeCamera, RadialTangential};
use crate::error::SimulationError;
use crate::filter::imu::ImuSample;
use crate::filter::{ImuNoise, ImuState, MsckfConfig};
use crate::observation::FeatureFrame;
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use observer::Borrowed;
use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Seeded Gaussian samples (Box–Muller on xoshiro256++).
#[derive(Debug, Clone)]
pub struct Gaussian {
    rng: Xoshiro256PlusPlus,
    spare: Option<f64>,
}

impl Gaussian {
    /// A generator with the given seed.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            spare: None,
        }
    }

    /// A uniform sample in `(0, 1]`.
    pub fn uniform(&mut self) -> f64 {
        ((self.rng.next_u64() >> 11) as f64 + 1.0) * (1.0 / (1u64 << 53) as f64)
    }

    /// A standard normal sample.
    pub fn normal(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let u1 = self.uniform();
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }

    /// A vector of three independent normal samples with standard deviation `sigma`.
    pub fn vector(&mut self, sigma: f64) -> Vector3<f64> {
        Vector3::new(self.normal(), self.normal(), self.normal()) * sigma
    }
}

/// The default trajectory: laps of a jittered ellipse at about constant speed, looking along
/// the direction of travel, with gentle height, roll and pitch oscillations.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct LoopConfig {
    /// Semi-axes of the ellipse (x, y), m.
    pub semi_axes: (f64, f64),
    /// Mean height, m.
    pub height: f64,
    /// Height oscillation amplitude, m.
    pub height_amplitude: f64,
    /// Roll and pitch oscillation amplitude, rad.
    pub tilt_amplitude: f64,
    /// Random jitter of the control points, m.
    pub jitter: f64,
    /// Speed along the ellipse, m/s.
    pub speed: f64,
    /// Control-point spacing, s.
    pub knot_spacing: f64,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            semi_axes: (6.0, 4.0),
            height: 1.5,
            height_amplitude: 0.3,
            tilt_amplitude: 0.08,
            jitter: 0.15,
            speed: 1.5,
            knot_spacing: 0.5,
        }
    }
}

/// Simulation parameters.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct SimulationConfig {
    /// Random seed.
    pub seed: u64,
    /// Duration, s.
    pub duration: f64,
    /// IMU rate, Hz.
    pub imu_rate: f64,
    /// Camera rate, Hz.
    pub camera_rate: f64,
    /// IMU noise densities used to corrupt the readings.
    pub noise: ImuNoise,
    /// Pixel noise standard deviation, px (each coordinate, each camera).
    pub pixel_sigma: f64,
    /// Standard deviation of the initial gyro bias, rad/s.
    pub initial_gyro_bias_std: f64,
    /// Standard deviation of the initial accelerometer bias, m/s².
    pub initial_accel_bias_std: f64,
    /// Number of landmarks.
    pub landmarks: usize,
    /// Margin between the trajectory's bounding box and the room walls, m.
    pub room_margin: f64,
    /// Largest depth at which a landmark is observed, m.
    pub max_depth: f64,
    /// Most features reported per frame (tracked ones first).
    pub max_features_per_frame: usize,
    /// Frames after which a track is cut and its landmark gets a new id.
    pub max_track_length: usize,
    /// Probability per frame that a track is lost early.
    pub track_loss_probability: f64,
    /// The trajectory.
    pub trajectory: LoopConfig,
    /// Magnitude of gravity, m/s², along world `−z` (9.81 by default; 9.80665 is standard
    /// gravity).
    pub gravity: f64,
}

impl Default for SimulationConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            duration: 30.0,
            imu_rate: 200.0,
            camera_rate: 20.0,
            noise: ImuNoise::default(),
            pixel_sigma: 1.0,
            initial_gyro_bias_std: 2e-3,
            initial_accel_bias_std: 2e-2,
            landmarks: 1200,
            room_margin: 4.0,
            max_depth: 25.0,
            max_features_per_frame: 150,
            max_track_length: 15,
            track_loss_probability: 0.03,
            trajectory: LoopConfig::default(),
            gravity: 9.81,
        }
    }
}

/// The true state at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruth {
    /// Time, s.
    pub stamp: f64,
    /// Body position, world frame, m.
    pub position: Vector3<f64>,
    /// `R_wb`.
    pub orientation: UnitQuaternion<f64>,
    /// Velocity, world frame, m/s.
    pub velocity: Vector3<f64>,
    /// Gyro bias, rad/s.
    pub gyro_bias: Vector3<f64>,
    /// Accelerometer bias, m/s².
    pub accel_bias: Vector3<f64>,
}

/// A simulated run: sensor data and ground truth.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// IMU samples, time-ordered.
    pub imu: Vec<ImuSample>,
    /// Stereo feature frames, time-ordered.
    pub frames: Vec<FeatureFrame>,
    /// Ground truth at every IMU sample time.
    pub truth: Vec<GroundTruth>,
    /// Landmark positions, world frame, m.
    pub landmarks: Vec<Vector3<f64>>,
    /// `T_BS` of cam0 used.
    pub t_body_cam0: Isometry3<f64>,
    /// cam0 → cam1 transform used.
    pub t_cam1_cam0: Isometry3<f64>,
    /// Start time, s (the first IMU sample's).
    pub start_time: f64,
    /// The true IMU state at the start time.
    pub initial_state: ImuState,
    /// The trajectory.
    pub trajectory: BSplineTrajectory,
    /// Landmark index of every feature id (ids are `0, 1, 2, …` in order of first sight; a
    /// landmark gets a new id each time its track restarts).
    pub landmark_of_feature: Vec<usize>,
}

/// EuRoC cam0 and cam1 (VI-Sensor MT9M034), built in so the default simulation needs no files.
///
/// # Errors
/// Never for these constants; the result type follows the camera constructors.
pub fn euroc_cameras() -> Result<
    (
        PinholeCamera<RadialTangential>,
        PinholeCamera<RadialTangential>,
    ),
    crate::error::CameraError,
> {
    let c0 = PinholeCamera::new(
        Intrinsics::new(458.654, 457.296, 367.215, 248.375)?,
        RadialTangential::new(-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05)?,
        752,
        480,
    )?;
    let c1 = PinholeCamera::new(
        Intrinsics::new(457.587, 456.134, 379.999, 255.238)?,
        RadialTangential::new(-0.28368365, 0.07451284, -0.00010473, -3.55590700e-05)?,
        752,
        480,
    )?;
    Ok((c0, c1))
}

/// A typical ZED stereo camera at 672 × 376 (VGA mode): typical values, not a specific
/// unit's calibration. cam0 (left): `fx = 349.8`, `fy = 349.5`, `cx = 334.6`, `cy = 187.3` px,
/// radial-tangential `k1 = −0.170`, `k2 = 0.026`, `p1 = 3e-4`, `p2 = −2e-4`; cam1 (right):
/// `fx = 350.4`, `fy = 350.1`, `cx = 337.9`, `cy = 189.0` px, `k1 = −0.172`, `k2 = 0.027`,
/// `p1 = −2e-4`, `p2 = 1e-4`; 120 mm baseline, parallel axes: `t_cam1_cam0` is the translation
/// `(−0.12, 0, 0)` m (a cam0 point is 12 cm further left, `x` smaller, in cam1).
///
/// # Errors
/// Never for these constants; the result type follows the camera constructors.
#[allow(clippy::type_complexity)]
pub fn zed_vga_cameras() -> Result<
    (
        PinholeCamera<RadialTangential>,
        PinholeCamera<RadialTangential>,
        Isometry3<f64>,
    ),
    crate::error::CameraError,
> {
    let c0 = PinholeCamera::new(
        Intrinsics::new(349.8, 349.5, 334.6, 187.3)?,
        RadialTangential::new(-0.170, 0.026, 3e-4, -2e-4)?,
        672,
        376,
    )?;
    let c1 = PinholeCamera::new(
        Intrinsics::new(350.4, 350.1, 337.9, 189.0)?,
        RadialTangential::new(-0.172, 0.027, -2e-4, 1e-4)?,
        672,
        376,
    )?;
    let t = Isometry3::from_parts(
        Translation3::new(-0.12, 0.0, 0.0),
        UnitQuaternion::identity(),
    );
    Ok((c0, c1, t))
}

impl LoopConfig {
    /// The trajectory for `duration` seconds (jitter drawn from `rng`), with the EuRoC body
    /// convention (body `x` up, cameras looking along body `z`).
    ///
    /// # Errors
    /// [`SimulationError::InvalidParameter`] for non-positive sizes, speed or spacing.
    pub fn build(
        &self,
        duration: f64,
        rng: &mut Gaussian,
    ) -> Result<BSplineTrajectory, SimulationError> {
        let (a, b) = self.semi_axes;
        for (name, v) in [
            ("semi_axes", a.min(b)),
            ("speed", self.speed),
            ("knot_spacing", self.knot_spacing),
            ("duration", duration),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(SimulationError::InvalidParameter {
                    name,
                    value: v,
                    reason: "must be finite and positive",
                });
            }
        }
        // Mean angular rate from the ellipse perimeter (Ramanujan).
        let h = ((a - b) / (a + b)).powi(2);
        let perimeter =
            std::f64::consts::PI * (a + b) * (1.0 + 3.0 * h / (10.0 + (4.0 - 3.0 * h).sqrt()));
        let omega = std::f64::consts::TAU * self.speed / perimeter;
        let n = (duration / self.knot_spacing).ceil() as usize + 4;
        let mut positions = Vec::with_capacity(n);
        let mut angles: Vec<Vector3<f64>> = Vec::with_capacity(n);
        for k in 0..n {
            // Knot k influences times around (k − 1) Δ.
            let t = (k as f64 - 1.0) * self.knot_spacing;
            let th = omega * t;
            let p = Vector3::new(
                a * th.cos(),
                b * th.sin(),
                self.height + self.height_amplitude * (0.7 * th).sin(),
            ) + rng.vector(self.jitter);
            let mut yaw = (b * th.cos()).atan2(-a * th.sin());
            if let Some(prev) = angles.last() {
                yaw += ((prev.z - yaw) / std::f64::consts::TAU).round() * std::f64::consts::TAU;
            }
            let roll = self.tilt_amplitude * (1.3 * th).sin();
            let pitch = self.tilt_amplitude * (0.9 * th + 0.5).cos();
            positions.push(p);
            angles.push(Vector3::new(roll, pitch, yaw));
        }
        // Body x up, body z forward (EuRoC): R_base = [e_z, −e_y, e_x] as columns.
        let base = Matrix3::new(0.0, 0.0, 1.0, 0.0, -1.0, 0.0, 1.0, 0.0, 0.0);
        let offset = UnitQuaternion::from_matrix(&base);
        BSplineTrajectory::new(0.0, self.knot_spacing, positions, angles, offset)
    }
}

impl Simulation {
    /// Runs the default simulation: [`LoopConfig`] trajectory, the built-in EuRoC cameras and
    /// extrinsics ([`euroc_cameras`], [`MsckfConfig::euroc_extrinsics`]).
    ///
    /// # Errors
    /// [`SimulationError::InvalidParameter`] for unusable parameters.
    pub fn run(cfg: &SimulationConfig) -> Result<Self, SimulationError> {
        let (c0, c1) = euroc_cameras().map_err(|_| SimulationError::InvalidParameter {
            name: "camera",
            value: f64::NAN,
            reason: "built-in EuRoC calibration rejected",
        })?;
        let (t_b_c0, t_c1_c0) = MsckfConfig::euroc_extrinsics();
        let mut rng = Gaussian::new(cfg.seed ^ 0x9e37_79b9_7f4a_7c15);
        let traj = cfg.trajectory.build(cfg.duration, &mut rng)?;
        Self::run_with(cfg, traj, &c0, &c1, t_b_c0, t_c1_c0)
    }

    /// Runs a simulation on a given trajectory with given cameras and extrinsics (`t_body_cam0`
    /// is cam0's `T_BS`, `t_cam1_cam0` maps cam0 points into cam1). The run covers
    /// `cfg.duration` seconds from the trajectory's start (or its whole range if shorter).
    ///
    /// # Errors
    /// [`SimulationError::InvalidParameter`] for unusable parameters.
    pub fn run_with<C0: CameraModel, C1: CameraModel>(
        cfg: &SimulationConfig,
        trajectory: BSplineTrajectory,
        cam0: &C0,
        cam1: &C1,
        t_body_cam0: Isometry3<f64>,
        t_cam1_cam0: Isometry3<f64>,
    ) -> Result<Self, SimulationError> {
        for (name, v) in [
            ("imu_rate", cfg.imu_rate),
            ("camera_rate", cfg.camera_rate),
            ("duration", cfg.duration),
            ("max_depth", cfg.max_depth),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(SimulationError::InvalidParameter {
                    name,
                    value: v,
                    reason: "must be finite and positive",
                });
            }
        }
        if !(cfg.gravity >= 0.0 && cfg.gravity.is_finite()) {
            return Err(SimulationError::InvalidParameter {
                name: "gravity",
                value: cfg.gravity,
                reason: "must be finite and non-negative",
            });
        }
        if !(cfg.pixel_sigma >= 0.0 && cfg.pixel_sigma.is_finite()) {
            return Err(SimulationError::InvalidParameter {
                name: "pixel_sigma",
                value: cfg.pixel_sigma,
                reason: "must be finite and non-negative",
            });
        }
        let mut rng = Gaussian::new(cfg.seed);
        let (t0, t_end_traj) = trajectory.time_range();
        let t_end = (t0 + cfg.duration).min(t_end_traj);
        let g = Vector3::new(0.0, 0.0, -cfg.gravity);

        // IMU.
        let dt = 1.0 / cfg.imu_rate;
        let n_imu = ((t_end - t0) / dt).floor() as usize + 1;
        let mut bg = rng.vector(cfg.initial_gyro_bias_std);
        let mut ba = rng.vector(cfg.initial_accel_bias_std);
        let sg = cfg.noise.gyro_noise_density / dt.sqrt();
        let sa = cfg.noise.accel_noise_density / dt.sqrt();
        let sbg = cfg.noise.gyro_random_walk * dt.sqrt();
        let sba = cfg.noise.accel_random_walk * dt.sqrt();
        let mut imu = Vec::with_capacity(n_imu);
        let mut truth = Vec::with_capacity(n_imu);
        for k in 0..n_imu {
            let t = t0 + k as f64 * dt;
            let kin = trajectory.kinematics(t);
            let f_b = kin.orientation.inverse() * (kin.acceleration - g);
            imu.push(ImuSample::new(
                t,
                kin.angular_velocity + bg + rng.vector(sg),
                f_b + ba + rng.vector(sa),
            ));
            truth.push(GroundTruth {
                stamp: t,
                position: kin.position,
                orientation: kin.orientation,
                velocity: kin.velocity,
                gyro_bias: bg,
                accel_bias: ba,
            });
            bg += rng.vector(sbg);
            ba += rng.vector(sba);
        }

        // Landmarks on the walls and the floor of the room around the trajectory.
        let (mut lo, mut hi) = (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        );
        for gt in &truth {
            lo = lo.inf(&gt.position);
            hi = hi.sup(&gt.position);
        }
        let m = cfg.room_margin;
        let (x0, x1, y0, y1) = (lo.x - m, hi.x + m, lo.y - m, hi.y + m);
        let (z0, z1) = (lo.z - 1.5, hi.z + 2.5);
        let (wx, wy, wz) = (x1 - x0, y1 - y0, z1 - z0);
        let wall_area = 2.0 * (wx + wy) * wz;
        let floor_area = wx * wy;
        let mut landmarks = Vec::with_capacity(cfg.landmarks);
        for _ in 0..cfg.landmarks {
            let pick = rng.uniform() * (wall_area + floor_area);
            let (u, v) = (rng.uniform(), rng.uniform());
            let p = if pick < wall_area {
                let s = pick / wz; // position along the perimeter
                let z = z0 + v * wz;
                if s < wx {
                    Vector3::new(x0 + s, y0, z)
                } else if s < wx + wy {
                    Vector3::new(x1, y0 + (s - wx), z)
                } else if s < 2.0 * wx + wy {
                    Vector3::new(x1 - (s - wx - wy), y1, z)
                } else {
                    Vector3::new(x0, y1 - (s - 2.0 * wx - wy), z)
                }
            } else {
                Vector3::new(x0 + u * wx, y0 + v * wy, z0)
            };
            landmarks.push(p);
        }

        // Frames: the streaming observer, drawing from the same generator.
        let observer_config = ObserverConfig {
            pixel_sigma: cfg.pixel_sigma,
            min_depth: 0.2,
            max_depth: cfg.max_depth,
            max_features_per_frame: cfg.max_features_per_frame,
            max_track_length: cfg.max_track_length,
            track_loss_probability: cfg.track_loss_probability,
            seed: cfg.seed,
            ..ObserverConfig::default()
        };
        let mut observer = StereoObserver::with_rng(
            Borrowed(cam0),
            Borrowed(cam1),
            t_cam1_cam0,
            landmarks,
            observer_config,
            rng,
        )?;
        let cam_dt = 1.0 / cfg.camera_rate;
        let n_frames = ((t_end - t0) / cam_dt).floor() as usize;
        let mut frames = Vec::with_capacity(n_frames);
        for f in 1..=n_frames {
            let t = t0 + f as f64 * cam_dt;
            let kin = trajectory.kinematics(t);
            let t_wb = Isometry3::from_parts(kin.position.into(), kin.orientation);
            frames.push(observer.observe(&(t_wb * t_body_cam0), t, None)?);
        }
        let landmarks = observer.landmarks().to_vec();
        let landmark_of_feature = observer.into_feature_landmarks();
        let first = truth[0];
        Ok(Self {
            imu,
            frames,
            landmarks,
            t_body_cam0,
            t_cam1_cam0,
            start_time: first.stamp,
            initial_state: ImuState {
                orientation: first.orientation,
                gyro_bias: first.gyro_bias,
                velocity: first.velocity,
                accel_bias: first.accel_bias,
                position: first.position,
            },
            truth,
            trajectory,
            landmark_of_feature,
        })
    }

    /// The ground truth at time `t` (pose from the spline, biases from the last IMU sample at
    /// or before `t`); `None` outside the run.
    pub fn ground_truth_at(&self, t: f64) -> Option<GroundTruth> {
        let first = self.truth.first()?;
        let last = self.truth.last()?;
        if !(t >= first.stamp && t <= last.stamp + 1e-9) {
            return None;
        }
        let k = self.truth.partition_point(|g| g.stamp <= t + 1e-9);
        let b = self.truth[k.saturating_sub(1)];
        let kin = self.trajectory.kinematics(t);
        Some(GroundTruth {
            stamp: t,
            position: kin.position,
            orientation: kin.orientation,
            velocity: kin.velocity,
            gyro_bias: b.gyro_bias,
            accel_bias: b.accel_bias,
        })
    }

    /// Length of the ground-truth path, m.
    pub fn distance_travelled(&self) -> f64 {
        self.truth
            .windows(2)
            .map(|w| (w[1].position - w[0].position).norm())
            .sum()
    }
}
