//! The stereo multi-state-constraint Kalman filter (S-MSCKF of Sun et al., the paper's
//! eqs. 1–22) with the observability-constrained EKF (OC-EKF) of Hesch et al.
//!
//! - State ([`state`]): IMU orientation `R_wb` (Hamilton quaternion, world-from-body, world `z`
//!   up), gyro bias, velocity, accel bias, position, optionally the body–cam0 extrinsics; a
//!   sliding window of IMU-pose clones, one per stereo frame.
//! - Propagation ([`propagation`]): RK4 mean, Φ by the same RK4 on `Φ̇ = FΦ`, `Q_d` from the
//!   continuous densities, accumulated between frames and applied once per frame.
//! - Update: features are triangulated ([`triangulation`]) when their track ends or when a
//!   clone that saw them is pruned; their stacked stereo residuals ([`measurement`]) are
//!   projected onto the left nullspace of `H_f` (Householder), gated by χ² at the 95 %
//!   quantile ([`chi2`]), compressed to one square system and applied in one EKF update.
//!
//! Equations and their numbering in the paper: `docs/msckf.md`.
//!
//! ```
//! use msckf::filter::{Msckf, MsckfConfig};
//! use msckf::sim::{SimulationConfig, Simulation};
//!
//! // Two seconds of a simulated stereo-inertial run (EuRoC-like rig, 1 px noise).
//! let sim = Simulation::run(&SimulationConfig { duration: 2.0, ..SimulationConfig::default() })?;
//! let mut cfg = MsckfConfig::default();
//! cfg.t_body_cam0 = sim.t_body_cam0;
//! cfg.t_cam1_cam0 = sim.t_cam1_cam0;
//! let mut filter = Msckf::new(cfg)?;
//! filter.initialize(sim.start_time, sim.initial_state)?;
//! let mut imu = sim.imu.iter().peekable();
//! for frame in &sim.frames {
//!     while let Some(s) = imu.next_if(|s| s.stamp <= frame.stamp) {
//!         filter.process_imu(s)?;
//!     }
//!     filter.process_frame(frame)?;
//! }
//! let truth = sim.ground_truth_at(filter.stamp()).expect("inside the run");
//! assert!((filter.position() - truth.position).norm() < 0.05);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod chi2;
pub mod config;
mod linalg;
pub mod measurement;
pub mod propagation;
pub mod state;
pub mod triangulation;

pub use config::{ImuNoise, InitialStd, MsckfConfig, StaticInitConfig, TriangulationConfig};
pub use state::{CloneState, ImuState};

use crate::error::FilterError;
use crate::imu::ImuSample;
use crate::observation::FeatureFrame;
use linalg::{
    PivotTolerance, Structure, at, at_mut, cholesky_lower, dot, forward_substitute, gemm,
    gemm_structured, householder_left, reflect_two_sided, right_solve_lower_transpose,
    syrk_sub_mirror,
};
use measurement::{constrain_measurement, stereo_jacobian};
use nalgebra::{
    DMatrix, DMatrixView, Isometry3, Matrix3, SMatrix, SVector, Translation3, UnitQuaternion,
    Vector2, Vector3,
};
use propagation::{ImuInterval, constrain_transition, continuous_noise_diagonal, rk4_step};
use state::{BA, BG, CLONE_DIM, EXT_POS, EXT_THETA, IMU_DIM, POS, THETA, VEL};
use std::collections::{HashMap, VecDeque};
use triangulation::{CameraView, Triangulator};

/// What one call of [`Msckf::process_frame`] did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateReport {
    /// Frame time, s.
    pub stamp: f64,
    /// Whether the filter was initialised (otherwise the frame was ignored).
    pub initialized: bool,
    /// Clones in the window after the frame.
    pub clones: usize,
    /// Observations accepted into feature tracks.
    pub observations: usize,
    /// Observations ignored: non-finite coordinates, a repeated id in the frame, or a full
    /// feature store.
    pub observations_rejected: usize,
    /// Features used in updates.
    pub features_used: usize,
    /// Features rejected by the χ² gate.
    pub features_gated: usize,
    /// Features whose triangulation failed its checks.
    pub features_untriangulated: usize,
    /// Residual rows (after nullspace projection) used in updates.
    pub residual_rows: usize,
    /// Number of EKF updates applied (0, 1 or 2: lost features, pruned clones).
    pub updates: usize,
    /// Updates discarded because they would have made the state non-finite.
    pub updates_discarded: usize,
    /// Whether the position uncertainty triggered an online reset.
    pub online_reset: bool,
}

#[derive(Debug, Clone, Copy)]
struct Obs {
    clone: u64,
    z: [f64; 4],
}

#[derive(Debug)]
struct Track {
    id: u64,
    obs: Vec<Obs>,
    seen: bool,
}

/// Rotation and camera poses of one clone, computed once per update batch.
#[derive(Debug, Clone, Copy)]
struct CloneFrame {
    r_wb: Matrix3<f64>,
    r_c0w: Matrix3<f64>,
    t_c0w: Vector3<f64>,
    r_c1w: Matrix3<f64>,
    t_c1w: Vector3<f64>,
}

/// Pre-allocated buffers of the update and the propagation.
#[derive(Debug)]
struct Workspace {
    hx: DMatrix<f64>,
    hf: DMatrix<f64>,
    r: Vec<f64>,
    rr: Vec<f64>,
    cols: Vec<usize>,
    psub: DMatrix<f64>,
    /// One feature's projected rows, row-major (`rows × k`).
    hp_rows: Vec<f64>,
    s: DMatrix<f64>,
    a: DMatrix<f64>,
    b: Vec<f64>,
    mm2: DMatrix<f64>,
    w: DMatrix<f64>,
    wt: DMatrix<f64>,
    scratch1: DMatrix<f64>,
    scratch2: DMatrix<f64>,
    dx: Vec<f64>,
    views: Vec<CameraView>,
    frames: Vec<CloneFrame>,
    candidates: Vec<usize>,
    removed: Vec<u64>,
    phi: DMatrix<f64>,
    phi_t: DMatrix<f64>,
    phi_acc: DMatrix<f64>,
    q_acc: DMatrix<f64>,
    t15: DMatrix<f64>,
    t15n: DMatrix<f64>,
    pending: bool,
}

impl Workspace {
    fn new(max_clones: usize, imu_dim: usize, max_features: usize) -> Self {
        let nc = max_clones + 1;
        let rows = 4 * nc;
        let k = CLONE_DIM * nc + 6;
        let cap = imu_dim + CLONE_DIM * nc;
        let mc = cap - IMU_DIM;
        let nb = 32;
        Self {
            hx: DMatrix::zeros(rows, k),
            hf: DMatrix::zeros(rows, 3),
            r: vec![0.0; rows],
            rr: vec![0.0; rows],
            cols: Vec::with_capacity(k),
            psub: DMatrix::zeros(k, k),
            hp_rows: vec![0.0; rows * k],
            s: DMatrix::zeros(rows, rows),
            a: DMatrix::zeros(mc, mc),
            b: vec![0.0; mc],
            mm2: DMatrix::zeros(mc, mc),
            w: DMatrix::zeros(cap, mc),
            wt: DMatrix::zeros(mc, cap),
            scratch1: DMatrix::zeros(cap.max(rows), nb),
            scratch2: DMatrix::zeros(nb.max(cap), cap.max(rows)),
            dx: vec![0.0; cap],
            views: Vec::with_capacity(2 * nc),
            frames: Vec::with_capacity(nc),
            candidates: Vec::with_capacity(max_features),
            removed: Vec::with_capacity(4),
            phi: DMatrix::zeros(IMU_DIM, IMU_DIM),
            phi_t: DMatrix::zeros(IMU_DIM, IMU_DIM),
            phi_acc: DMatrix::identity(IMU_DIM, IMU_DIM),
            q_acc: DMatrix::zeros(IMU_DIM, IMU_DIM),
            t15: DMatrix::zeros(IMU_DIM, IMU_DIM),
            t15n: DMatrix::zeros(IMU_DIM, cap),
            pending: false,
        }
    }
}

/// Camera rotations and the stereo transform, fixed during one batch.
struct BatchGeometry {
    r_bc: Matrix3<f64>,
    r_10: Matrix3<f64>,
    t_10: Vector3<f64>,
}

/// What the gate did with one feature.
enum Gate {
    /// Used, with this many projected rows.
    Accepted(usize),
    /// Rejected by the χ² test.
    Rejected,
    /// No rows left after the projection.
    Empty,
}

/// Result of one batch of feature updates.
#[derive(Debug, Default, Clone, Copy)]
struct BatchStats {
    used: usize,
    gated: usize,
    untriangulated: usize,
    rows: usize,
    applied: bool,
    discarded: bool,
}

/// The stereo MSCKF. See the [module documentation](self).
#[derive(Debug)]
pub struct Msckf {
    cfg: MsckfConfig,
    gravity: Vector3<f64>,
    noise_diag: SMatrix<f64, 15, 1>,
    chi2_table: Vec<f64>,
    initialized: bool,
    time: f64,
    state: ImuState,
    v_null: Vector3<f64>,
    p_null: Vector3<f64>,
    q_bc: UnitQuaternion<f64>,
    p_bc: Vector3<f64>,
    imu_dim: usize,
    clones: Vec<CloneState>,
    cov: DMatrix<f64>,
    dim: usize,
    imu_buf: VecDeque<ImuSample>,
    last_imu_time: Option<f64>,
    reading: Option<(Vector3<f64>, Vector3<f64>)>,
    tracks: Vec<Track>,
    index: HashMap<u64, usize>,
    spare: Vec<Vec<Obs>>,
    frame_count: u64,
    last_frame_time: Option<f64>,
    tracking_rate: f64,
    ws: Workspace,
    triangulator: Triangulator,
}

impl Msckf {
    /// A filter with the given configuration, not yet initialised. All buffers are allocated
    /// here.
    ///
    /// # Errors
    /// [`FilterError::InvalidConfig`] when the configuration does not validate.
    pub fn new(cfg: MsckfConfig) -> Result<Self, FilterError> {
        cfg.validate()?;
        let imu_dim = if cfg.estimate_extrinsics {
            IMU_DIM + 6
        } else {
            IMU_DIM
        };
        let cap = imu_dim + CLONE_DIM * (cfg.max_clones + 1);
        let max_rows = 4 * (cfg.max_clones + 1);
        let chi2_table = (0..=max_rows)
            .map(|k| chi2::chi2_quantile(cfg.chi2_probability, k))
            .collect();
        let obs_cap = cfg.max_clones + 2;
        Ok(Self {
            gravity: Vector3::new(0.0, 0.0, -cfg.gravity),
            noise_diag: continuous_noise_diagonal(&cfg.noise),
            chi2_table,
            initialized: false,
            time: 0.0,
            state: ImuState::default(),
            v_null: Vector3::zeros(),
            p_null: Vector3::zeros(),
            q_bc: cfg.t_body_cam0.rotation,
            p_bc: cfg.t_body_cam0.translation.vector,
            imu_dim,
            clones: Vec::with_capacity(cfg.max_clones + 1),
            cov: DMatrix::zeros(cap, cap),
            dim: imu_dim,
            imu_buf: VecDeque::with_capacity(cfg.imu_buffer_capacity),
            last_imu_time: None,
            reading: None,
            tracks: Vec::with_capacity(cfg.max_features),
            index: HashMap::with_capacity(cfg.max_features),
            spare: (0..cfg.max_features)
                .map(|_| Vec::with_capacity(obs_cap))
                .collect(),
            frame_count: 0,
            last_frame_time: None,
            tracking_rate: 0.0,
            ws: Workspace::new(cfg.max_clones, imu_dim, cfg.max_features),
            triangulator: Triangulator::new(cfg.triangulation, 2 * (cfg.max_clones + 1)),
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MsckfConfig {
        &self.cfg
    }

    /// Whether the filter has been initialised.
    pub fn is_initialized(&self) -> bool {
        self.initialized
    }

    /// Time of the state, s (the last frame, or the last IMU sample after
    /// [`Msckf::propagate_buffered`]).
    pub fn stamp(&self) -> f64 {
        self.time
    }

    /// The IMU state.
    pub fn state(&self) -> &ImuState {
        &self.state
    }

    /// World-from-body pose of the IMU.
    pub fn pose(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.state.position),
            self.state.orientation,
        )
    }

    /// IMU position in the world frame, m.
    pub fn position(&self) -> Vector3<f64> {
        self.state.position
    }

    /// `R_wb` as a Hamilton quaternion.
    pub fn orientation(&self) -> UnitQuaternion<f64> {
        self.state.orientation
    }

    /// Velocity in the world frame, m/s.
    pub fn velocity(&self) -> Vector3<f64> {
        self.state.velocity
    }

    /// Gyroscope bias, rad/s.
    pub fn gyro_bias(&self) -> Vector3<f64> {
        self.state.gyro_bias
    }

    /// Accelerometer bias, m/s².
    pub fn accel_bias(&self) -> Vector3<f64> {
        self.state.accel_bias
    }

    /// Current body–cam0 extrinsics (`T_BS` of cam0; estimated when
    /// [`MsckfConfig::estimate_extrinsics`] is on).
    pub fn body_cam0(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.p_bc), self.q_bc)
    }

    /// The clones of the sliding window, oldest first.
    pub fn clones(&self) -> &[CloneState] {
        &self.clones
    }

    /// The full error-state covariance (IMU block, then extrinsics if estimated, then 6 per
    /// clone), at [`Msckf::stamp`].
    pub fn covariance(&self) -> DMatrixView<'_, f64> {
        self.cov.view((0, 0), (self.dim, self.dim))
    }

    /// The 15×15 IMU block of the covariance (order δθ, δb_g, δv, δb_a, δp).
    pub fn imu_covariance(&self) -> SMatrix<f64, 15, 15> {
        SMatrix::<f64, 15, 15>::from_fn(|r, c| self.cov[(r, c)])
    }

    /// Initialises the filter with a known state at `stamp` and the configured initial
    /// covariance (e.g. from ground truth in simulation, or from another estimator). Clones and
    /// feature tracks are dropped, buffered IMU samples up to `stamp` are discarded, and
    /// IMU gaps ([`MsckfConfig::max_imu_gap`]) are measured from `stamp` on: this is how an
    /// application recovers after [`FilterError::ImuGap`].
    ///
    /// # Errors
    /// [`FilterError::NonFinite`] for a non-finite time or state.
    pub fn initialize(&mut self, stamp: f64, state: ImuState) -> Result<(), FilterError> {
        if !stamp.is_finite() {
            return Err(FilterError::NonFinite {
                what: "initial stamp",
            });
        }
        if !state.is_finite() {
            return Err(FilterError::NonFinite {
                what: "initial state",
            });
        }
        self.state = state;
        self.time = stamp;
        self.v_null = state.velocity;
        self.p_null = state.position;
        self.clones.clear();
        self.clear_tracks();
        self.reset_covariance();
        self.imu_buf.retain(|s| s.stamp > stamp);
        // The IMU data restart at the new state time: the latest IMU time is that of the
        // buffered samples after it, or the state time's own sample, or none (so that after an
        // `ImuGap` the next sample is measured from the new state time). A reading from
        // another time is not the reading at the state time.
        let at_state_time = self.last_imu_time == Some(stamp);
        if !at_state_time {
            self.reading = None;
        }
        self.last_imu_time = self
            .imu_buf
            .back()
            .map(|s| s.stamp)
            .or(at_state_time.then_some(stamp));
        self.initialized = true;
        self.last_frame_time = None;
        Ok(())
    }

    /// Static initialisation from IMU samples of a still sensor: roll and pitch from the mean
    /// specific force (gravity direction), gyro bias from the mean rate, zero velocity,
    /// accelerometer bias and position, yaw zero. The state time is the last sample's.
    ///
    /// # Errors
    /// [`FilterError::NonFinite`] or [`FilterError::ImuOutOfOrder`] for bad samples,
    /// [`FilterError::NotEnoughImuData`] when they span less than the configured window,
    /// [`FilterError::NotStatic`] when the sensor moved.
    pub fn initialize_static(&mut self, samples: &[ImuSample]) -> Result<(), FilterError> {
        let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
            return Err(FilterError::NotEnoughImuData {
                needed: self.cfg.static_init.duration,
                got: 0.0,
            });
        };
        for w in samples.windows(2) {
            if w[1].stamp.is_nan() || w[1].stamp <= w[0].stamp {
                return Err(FilterError::ImuOutOfOrder {
                    previous: w[0].stamp,
                    got: w[1].stamp,
                });
            }
        }
        if samples.iter().any(|s| !s.is_finite()) {
            return Err(FilterError::NonFinite { what: "IMU sample" });
        }
        let n = samples.len() as f64;
        let span = last.stamp - first.stamp;
        let mean_dt = if samples.len() > 1 {
            span / (n - 1.0)
        } else {
            0.0
        };
        if span + mean_dt < self.cfg.static_init.duration * (1.0 - 1e-9) {
            return Err(FilterError::NotEnoughImuData {
                needed: self.cfg.static_init.duration,
                got: span + mean_dt,
            });
        }
        let acc_mean = samples
            .iter()
            .map(|s| s.linear_acceleration)
            .sum::<Vector3<f64>>()
            / n;
        let gyr_mean = samples
            .iter()
            .map(|s| s.angular_velocity)
            .sum::<Vector3<f64>>()
            / n;
        let var = |f: &dyn Fn(&ImuSample) -> Vector3<f64>, m: &Vector3<f64>| {
            (samples
                .iter()
                .map(|s| (f(s) - m).component_mul(&(f(s) - m)))
                .sum::<Vector3<f64>>()
                / n)
                .sum()
                .sqrt()
        };
        let accel_std = var(&|s| s.linear_acceleration, &acc_mean);
        let gyro_std = var(&|s| s.angular_velocity, &gyr_mean);
        if accel_std > self.cfg.static_init.max_accel_std
            || gyro_std > self.cfg.static_init.max_gyro_std
            || acc_mean.norm() < 0.5 * self.cfg.gravity
            || acc_mean.norm() > 1.5 * self.cfg.gravity
        {
            return Err(FilterError::NotStatic {
                accel_std,
                gyro_std,
            });
        }
        // R_wb maps the measured up direction onto world z.
        let q = UnitQuaternion::rotation_between(&acc_mean, &Vector3::z()).unwrap_or_else(|| {
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        });
        let state = ImuState {
            orientation: q,
            gyro_bias: gyr_mean,
            ..ImuState::default()
        };
        self.initialize(last.stamp, state)?;
        self.reading = Some((last.angular_velocity, last.linear_acceleration));
        self.last_imu_time = Some(self.last_imu_time.map_or(last.stamp, |t| t.max(last.stamp)));
        Ok(())
    }

    /// Accepts one IMU sample. Samples are buffered and integrated when the next frame arrives
    /// (or on [`Msckf::propagate_buffered`]). Before initialisation, with automatic static
    /// initialisation on, the first still window initialises the filter.
    ///
    /// Gaps up to [`MsckfConfig::max_imu_gap`] are integrated with linear interpolation in
    /// steps of at most [`MsckfConfig::max_propagation_step`]; the covariance grows with the
    /// gap. Longer gaps are refused. Before initialisation there is no state to protect: a
    /// longer gap instead restarts the static-initialisation window at the new sample (the
    /// window must be contiguous).
    ///
    /// # Errors
    /// [`FilterError::NonFinite`] for NaN/inf values, [`FilterError::ImuOutOfOrder`] for a
    /// sample not after the previous one (duplicates included), [`FilterError::ImuGap`] for a
    /// sample more than `max_imu_gap` after the previous one (or after the state time when
    /// there was none since initialisation). The sample is then ignored and the state is
    /// unchanged; after an `ImuGap` every later input is refused too, until the filter is
    /// re-initialised ([`Msckf::initialize`]).
    pub fn process_imu(&mut self, sample: &ImuSample) -> Result<(), FilterError> {
        if !sample.is_finite() {
            return Err(FilterError::NonFinite { what: "IMU sample" });
        }
        if let Some(prev) = self.last_imu_time
            && sample.stamp <= prev
        {
            return Err(FilterError::ImuOutOfOrder {
                previous: prev,
                got: sample.stamp,
            });
        }
        if self.initialized && sample.stamp < self.time {
            return Err(FilterError::ImuOutOfOrder {
                previous: self.time,
                got: sample.stamp,
            });
        }
        let limit = self.cfg.max_imu_gap;
        if self.initialized {
            let previous = self.last_imu_time.unwrap_or(self.time);
            let gap = sample.stamp - previous;
            if gap > limit {
                return Err(FilterError::ImuGap {
                    what: "IMU sample",
                    previous,
                    got: sample.stamp,
                    gap,
                    limit,
                });
            }
        } else if self
            .last_imu_time
            .is_some_and(|prev| sample.stamp - prev > limit)
        {
            // Not initialised: the still window must not span the gap.
            self.imu_buf.clear();
        }
        if self.initialized && sample.stamp == self.time {
            // The reading at the state time itself: the start of the next interval.
            self.reading = Some((sample.angular_velocity, sample.linear_acceleration));
            self.last_imu_time = Some(sample.stamp);
            return Ok(());
        }
        if self.imu_buf.len() >= self.cfg.imu_buffer_capacity {
            if self.initialized {
                // Frames stopped: integrate the older half now (IMU-only propagation).
                let t = self.imu_buf[self.imu_buf.len() / 2].stamp;
                self.propagate_to(t);
            } else {
                self.imu_buf.pop_front();
            }
        }
        self.imu_buf.push_back(*sample);
        self.last_imu_time = Some(sample.stamp);
        if !self.initialized && self.cfg.static_init.automatic {
            self.try_static_init();
        }
        Ok(())
    }

    fn try_static_init(&mut self) {
        let (Some(front), Some(back)) = (self.imu_buf.front(), self.imu_buf.back()) else {
            return;
        };
        let duration = self.cfg.static_init.duration;
        let n = self.imu_buf.len() as f64;
        let mean_dt = if n > 1.0 {
            (back.stamp - front.stamp) / (n - 1.0)
        } else {
            0.0
        };
        if back.stamp - front.stamp + mean_dt < duration {
            return;
        }
        let t0 = back.stamp - duration + 0.5 * mean_dt;
        while self.imu_buf.front().is_some_and(|s| s.stamp < t0) {
            self.imu_buf.pop_front();
        }
        let window: Vec<ImuSample> = self.imu_buf.iter().copied().collect();
        if self.initialize_static(&window).is_err() {
            // Not still yet: drop the oldest sample and wait for more.
            self.imu_buf.pop_front();
        }
    }

    /// Integrates all buffered IMU samples now, so that the state and covariance refer to the
    /// last sample's time (for a high-rate pose between frames).
    pub fn propagate_buffered(&mut self) {
        if !self.initialized {
            return;
        }
        if let Some(t) = self.imu_buf.back().map(|s| s.stamp) {
            self.propagate_to(t);
        }
    }

    /// Processes one stereo frame: propagation to its time with the buffered IMU samples,
    /// augmentation with a new clone (eqs. 16–18), updates with the features whose tracks
    /// ended and, when the window is full, with the features of the two pruned clones, then
    /// the online-reset check.
    ///
    /// Non-finite observations and repeated ids are skipped and counted in the report. Before
    /// initialisation the frame is ignored (`report.initialized == false`).
    ///
    /// # Errors
    /// [`FilterError::NonFinite`] for a non-finite timestamp, [`FilterError::FrameOutOfOrder`]
    /// for a frame not after the previous frame and the state time, [`FilterError::ImuGap`] for
    /// a frame more than [`MsckfConfig::max_imu_gap`] after the latest IMU sample (with no IMU
    /// data at all — constant-velocity prediction — after the state time). The state is then
    /// unchanged.
    pub fn process_frame(&mut self, frame: &FeatureFrame) -> Result<UpdateReport, FilterError> {
        let t = frame.stamp;
        if !t.is_finite() {
            return Err(FilterError::NonFinite {
                what: "frame stamp",
            });
        }
        let mut report = UpdateReport {
            stamp: t,
            ..UpdateReport::default()
        };
        if !self.initialized {
            return Ok(report);
        }
        report.initialized = true;
        let behind_frame = self.last_frame_time.is_some_and(|lf| t <= lf);
        if behind_frame || t < self.time {
            return Err(FilterError::FrameOutOfOrder {
                previous: self
                    .last_frame_time
                    .map_or(self.time, |lf| lf.max(self.time)),
                got: t,
            });
        }
        let previous = self.last_imu_time.unwrap_or(self.time);
        let gap = t - previous;
        if gap > self.cfg.max_imu_gap {
            return Err(FilterError::ImuGap {
                what: "frame",
                previous,
                got: t,
                gap,
                limit: self.cfg.max_imu_gap,
            });
        }
        self.propagate_to(t);
        self.last_frame_time = Some(t);
        self.augment();
        self.ingest(frame, &mut report);

        // Features whose track ended.
        let mut cand = std::mem::take(&mut self.ws.candidates);
        cand.clear();
        cand.extend(
            self.tracks
                .iter()
                .enumerate()
                .filter(|(_, tr)| {
                    !tr.seen && tr.obs.len() >= self.cfg.triangulation.min_observations
                })
                .map(|(i, _)| i),
        );
        let stats = self.update_features(&cand, false);
        self.ws.candidates = cand;
        self.add_stats(&mut report, &stats);
        let mut i = 0;
        while i < self.tracks.len() {
            if self.tracks[i].seen {
                i += 1;
            } else {
                self.remove_track(i);
            }
        }

        if self.clones.len() > self.cfg.max_clones {
            self.prune(&mut report);
        }
        report.online_reset = self.check_reset();
        report.clones = self.clones.len();
        Ok(report)
    }

    fn add_stats(&self, report: &mut UpdateReport, s: &BatchStats) {
        report.features_used += s.used;
        report.features_gated += s.gated;
        report.features_untriangulated += s.untriangulated;
        report.residual_rows += s.rows;
        report.updates += usize::from(s.applied);
        report.updates_discarded += usize::from(s.discarded);
    }

    fn clear_tracks(&mut self) {
        while !self.tracks.is_empty() {
            self.remove_track(self.tracks.len() - 1);
        }
    }

    fn remove_track(&mut self, i: usize) {
        let mut tr = self.tracks.swap_remove(i);
        self.index.remove(&tr.id);
        if let Some(moved) = self.tracks.get(i) {
            self.index.insert(moved.id, i);
        }
        tr.obs.clear();
        self.spare.push(tr.obs);
    }

    fn reset_covariance(&mut self) {
        let s = &self.cfg.initial_std;
        self.cov.fill(0.0);
        self.dim = self.imu_dim;
        let mut set = |i: usize, sd: f64| self.cov[(i, i)] = sd * sd;
        set(THETA, s.roll_pitch);
        set(THETA + 1, s.roll_pitch);
        set(THETA + 2, s.yaw);
        for k in 0..3 {
            set(BG + k, s.gyro_bias);
            set(VEL + k, s.velocity);
            set(BA + k, s.accel_bias);
            set(POS + k, s.position);
        }
        if self.imu_dim > IMU_DIM {
            for k in 0..3 {
                set(EXT_THETA + k, s.extrinsic_rotation);
                set(EXT_POS + k, s.extrinsic_translation);
            }
        }
        self.ws.phi_acc.fill_with_identity();
        self.ws.q_acc.fill(0.0);
        self.ws.pending = false;
    }

    /// Integrates from the state time to `t`, using buffered samples up to `t` and
    /// interpolating to `t` with the next one (or holding the last reading).
    fn propagate_to(&mut self, t: f64) {
        while let Some(s) = self.imu_buf.front().copied() {
            if s.stamp > t {
                break;
            }
            self.imu_buf.pop_front();
            if s.stamp <= self.time {
                self.reading = Some((s.angular_velocity, s.linear_acceleration));
                continue;
            }
            let start = self.reading_or_hold();
            self.integrate(s.stamp, start, (s.angular_velocity, s.linear_acceleration));
            self.reading = Some((s.angular_velocity, s.linear_acceleration));
        }
        if t > self.time {
            let start = self.reading_or_hold();
            let end = match self.imu_buf.front() {
                Some(n) if n.stamp > self.time => {
                    let f = (t - self.time) / (n.stamp - self.time);
                    (
                        start.0 + (n.angular_velocity - start.0) * f,
                        start.1 + (n.linear_acceleration - start.1) * f,
                    )
                }
                _ => start,
            };
            self.integrate(t, start, end);
            self.reading = Some(end);
        }
        self.flush_covariance();
    }

    /// The reading at the state time, or, with no IMU data yet, the one of constant velocity.
    fn reading_or_hold(&self) -> (Vector3<f64>, Vector3<f64>) {
        self.reading.unwrap_or_else(|| {
            (
                self.state.gyro_bias,
                self.state.orientation.inverse() * (-self.gravity) + self.state.accel_bias,
            )
        })
    }

    fn integrate(
        &mut self,
        t_end: f64,
        start: (Vector3<f64>, Vector3<f64>),
        end: (Vector3<f64>, Vector3<f64>),
    ) {
        let total = t_end - self.time;
        if total.is_nan() || total <= 0.0 {
            return;
        }
        let steps = (total / self.cfg.max_propagation_step)
            .ceil()
            .clamp(1.0, 1e6) as usize;
        let h = total / steps as f64;
        let lerp = |f: f64| {
            (
                start.0 + (end.0 - start.0) * f,
                start.1 + (end.1 - start.1) * f,
            )
        };
        for k in 0..steps {
            let (g0, a0) = lerp(k as f64 / steps as f64);
            let (g1, a1) = lerp((k + 1) as f64 / steps as f64);
            let input = ImuInterval {
                dt: h,
                gyro0: g0,
                gyro1: g1,
                accel0: a0,
                accel1: a1,
            };
            let (new, mut phi) = rk4_step(&self.state, &self.gravity, &input);
            if !new.is_finite() {
                // Cannot happen with finite input and a finite state; keep the state.
                continue;
            }
            if self.cfg.observability_constraint {
                constrain_transition(
                    &mut phi,
                    &self.gravity,
                    h,
                    &self.v_null,
                    &self.p_null,
                    &new.velocity,
                    &new.position,
                );
            }
            self.v_null = new.velocity;
            self.p_null = new.position;
            let ws = &mut self.ws;
            ws.phi.as_mut_slice().copy_from_slice(phi.as_slice());
            transpose_into(&ws.phi, IMU_DIM, IMU_DIM, &mut ws.phi_t);
            // Φ_acc ← Φ Φ_acc; Q_acc ← Φ Q_acc Φᵀ + Q_d with Q_d = ½h (Φ D Φᵀ + D) (eq. 14,
            // the formula of `propagation::discrete_noise`, in gemm form).
            let d15 = (IMU_DIM, IMU_DIM, IMU_DIM);
            gemm(
                1.0,
                at(&ws.phi, 0, 0),
                at(&ws.phi_acc, 0, 0),
                0.0,
                at_mut(&mut ws.t15, 0, 0),
                d15,
            );
            ws.phi_acc.copy_from(&ws.t15);
            sandwich_imu(&ws.phi, &ws.phi_t, &mut ws.q_acc, &mut ws.t15);
            {
                let d = self.noise_diag.as_slice();
                let src = ws.phi.as_slice();
                let t = ws.t15.as_mut_slice();
                for c in 0..IMU_DIM {
                    for r in 0..IMU_DIM {
                        t[r + c * IMU_DIM] = src[r + c * IMU_DIM] * d[c];
                    }
                }
            }
            gemm(
                0.5 * h,
                at(&ws.t15, 0, 0),
                at(&ws.phi_t, 0, 0),
                1.0,
                at_mut(&mut ws.q_acc, 0, 0),
                d15,
            );
            for i in 0..IMU_DIM {
                ws.q_acc[(i, i)] += 0.5 * h * self.noise_diag[i];
            }
            ws.pending = true;
            self.state = new;
            self.time += h;
        }
        self.time = t_end;
    }

    /// Applies the accumulated Φ and Q to the covariance (eqs. 13–15).
    fn flush_covariance(&mut self) {
        if !self.ws.pending {
            return;
        }
        let ws = &mut self.ws;
        let n = self.dim;
        // P_II ← Φ P_II Φᵀ + Q.
        transpose_into(&ws.phi_acc, IMU_DIM, IMU_DIM, &mut ws.phi_t);
        sandwich_imu(&ws.phi_acc, &ws.phi_t, &mut self.cov, &mut ws.t15);
        let mut pii = self.cov.view_mut((0, 0), (IMU_DIM, IMU_DIM));
        pii += &ws.q_acc;
        // P_IO ← Φ P_IO.
        let no = n - IMU_DIM;
        if no > 0 {
            gemm(
                1.0,
                at(&ws.phi_acc, 0, 0),
                at(&self.cov, 0, IMU_DIM),
                0.0,
                at_mut(&mut ws.t15n, 0, 0),
                (IMU_DIM, no, IMU_DIM),
            );
            let ld = self.cov.nrows();
            let lt = ws.t15n.nrows();
            let t = ws.t15n.as_slice();
            let p = self.cov.as_mut_slice();
            for c in 0..no {
                for r in 0..IMU_DIM {
                    let v = t[r + c * lt];
                    p[r + (IMU_DIM + c) * ld] = v;
                    p[IMU_DIM + c + r * ld] = v;
                }
            }
        }
        symmetrize(&mut self.cov, n);
        ws.phi_acc.fill_with_identity();
        ws.q_acc.fill(0.0);
        ws.pending = false;
    }

    /// Adds a clone of the IMU pose (eqs. 16–18 with the clone Jacobian selecting δθ and δp).
    fn augment(&mut self) {
        let n = self.dim;
        let src = [THETA, THETA + 1, THETA + 2, POS, POS + 1, POS + 2];
        let ld = self.cov.nrows();
        let p = self.cov.as_mut_slice();
        for (a, &sa) in src.iter().enumerate() {
            for j in 0..n {
                let v = p[j + sa * ld];
                p[n + a + j * ld] = v;
                p[j + (n + a) * ld] = v;
            }
        }
        for (a, &sa) in src.iter().enumerate() {
            for (b, &sb) in src.iter().enumerate() {
                self.cov[(n + a, n + b)] = self.cov[(sa, sb)];
            }
        }
        self.dim = n + CLONE_DIM;
        self.frame_count += 1;
        self.clones.push(CloneState {
            id: self.frame_count,
            stamp: self.time,
            orientation: self.state.orientation,
            position: self.state.position,
            position_null: self.state.position,
        });
    }

    fn ingest(&mut self, frame: &FeatureFrame, report: &mut UpdateReport) {
        let clone = self.frame_count;
        for tr in &mut self.tracks {
            tr.seen = false;
        }
        let (mut tracked, mut valid) = (0usize, 0usize);
        for o in &frame.observations {
            if !o.is_finite() {
                report.observations_rejected += 1;
                continue;
            }
            let obs = Obs {
                clone,
                z: [o.u0, o.v0, o.u1, o.v1],
            };
            match self.index.get(&o.id) {
                Some(&k) => {
                    let tr = &mut self.tracks[k];
                    if tr.seen {
                        report.observations_rejected += 1;
                        continue;
                    }
                    tr.obs.push(obs);
                    tr.seen = true;
                    tracked += 1;
                    valid += 1;
                }
                None => {
                    if self.tracks.len() >= self.cfg.max_features {
                        report.observations_rejected += 1;
                        continue;
                    }
                    let mut v = self
                        .spare
                        .pop()
                        .unwrap_or_else(|| Vec::with_capacity(self.cfg.max_clones + 2));
                    v.push(obs);
                    self.index.insert(o.id, self.tracks.len());
                    self.tracks.push(Track {
                        id: o.id,
                        obs: v,
                        seen: true,
                    });
                    valid += 1;
                }
            }
        }
        report.observations = valid;
        self.tracking_rate = if valid > 0 {
            tracked as f64 / valid as f64
        } else {
            0.0
        };
    }

    fn clone_index(&self, id: u64) -> Option<usize> {
        self.clones.binary_search_by_key(&id, |c| c.id).ok()
    }

    /// Picks two clones to drop (S-MSCKF rule): the two after the key clone (fourth newest)
    /// go if they are close to it in rotation and translation while tracking is good;
    /// otherwise the oldest clones go.
    fn select_redundant(&mut self) {
        let n = self.clones.len();
        self.ws.removed.clear();
        if n < 5 {
            return;
        }
        let key = &self.clones[n - 4];
        let mut oldest = 0;
        for c in [n - 3, n - 2] {
            let cl = &self.clones[c];
            let angle = key.orientation.angle_to(&cl.orientation);
            let dist = (key.position - cl.position).norm();
            if angle < self.cfg.rotation_threshold
                && dist < self.cfg.translation_threshold
                && self.tracking_rate > self.cfg.tracking_rate_threshold
            {
                self.ws.removed.push(cl.id);
            } else {
                self.ws.removed.push(self.clones[oldest].id);
                oldest += 1;
            }
        }
        self.ws.removed.sort_unstable();
        self.ws.removed.dedup();
    }

    fn prune(&mut self, report: &mut UpdateReport) {
        self.select_redundant();
        let removed = std::mem::take(&mut self.ws.removed);
        let mut cand = std::mem::take(&mut self.ws.candidates);
        cand.clear();
        for (i, tr) in self.tracks.iter().enumerate() {
            let involved = tr.obs.iter().filter(|o| removed.contains(&o.clone)).count();
            if involved >= 2 {
                cand.push(i);
            }
        }
        self.ws.removed = removed;
        let stats = self.update_features(&cand, true);
        self.ws.candidates = cand;
        self.add_stats(report, &stats);
        let removed = std::mem::take(&mut self.ws.removed);
        for tr in &mut self.tracks {
            tr.obs.retain(|o| !removed.contains(&o.clone));
        }
        // Remove clones from the newest to the oldest so indices stay valid.
        for &id in removed.iter().rev() {
            if let Some(ci) = self.clone_index(id) {
                let start = self.imu_dim + CLONE_DIM * ci;
                remove_block(&mut self.cov, self.dim, start, CLONE_DIM);
                self.dim -= CLONE_DIM;
                self.clones.remove(ci);
            }
        }
        self.ws.removed = removed;
        let mut i = 0;
        while i < self.tracks.len() {
            if self.tracks[i].obs.is_empty() {
                self.remove_track(i);
            } else {
                i += 1;
            }
        }
    }

    fn check_reset(&mut self) -> bool {
        let thr = self.cfg.position_std_threshold;
        if thr <= 0.0 {
            return false;
        }
        let worst = (0..3)
            .map(|k| self.cov[(POS + k, POS + k)])
            .fold(0.0f64, f64::max)
            .sqrt();
        if worst <= thr {
            return false;
        }
        self.clones.clear();
        self.clear_tracks();
        self.reset_covariance();
        true
    }

    /// Triangulates, stacks, projects, gates and accumulates the given tracks, then applies
    /// one EKF update. With `only_removed`, only observations in the clones listed in
    /// `ws.removed` enter the residual.
    fn update_features(&mut self, cand: &[usize], only_removed: bool) -> BatchStats {
        let mut st = BatchStats::default();
        if cand.is_empty() {
            return st;
        }
        let mc = self.dim - IMU_DIM;
        {
            let ws = &mut self.ws;
            ws.a.view_mut((0, 0), (mc, mc)).fill(0.0);
            ws.b[..mc].fill(0.0);
        }
        let r_bc = self.q_bc.to_rotation_matrix().into_inner();
        let r_10 = self
            .cfg
            .t_cam1_cam0
            .rotation
            .to_rotation_matrix()
            .into_inner();
        let t_10 = self.cfg.t_cam1_cam0.translation.vector;
        // Per-clone rotations and camera poses, once per batch.
        self.ws.frames.clear();
        for c in &self.clones {
            let r_wb = c.orientation.to_rotation_matrix().into_inner();
            let r_c0w: Matrix3<f64> = (r_wb * r_bc).transpose();
            let t_c0w = -(r_c0w * (c.position + r_wb * self.p_bc));
            self.ws.frames.push(CloneFrame {
                r_wb,
                r_c0w,
                t_c0w,
                r_c1w: r_10 * r_c0w,
                t_c1w: r_10 * t_c0w + t_10,
            });
        }
        let geo = BatchGeometry { r_bc, r_10, t_10 };
        for &ti in cand {
            let Some((rows, k, m_obs)) = self.stack_feature(ti, only_removed, &geo) else {
                st.untriangulated += 1;
                continue;
            };
            match self.gate_and_accumulate(rows, k, m_obs) {
                Gate::Accepted(pr) => {
                    st.used += 1;
                    st.rows += pr;
                }
                Gate::Rejected => st.gated += 1,
                Gate::Empty => {}
            }
        }
        if st.used > 0 {
            // Columns before the first observed one (old clones no feature of this batch saw)
            // have zero rows and columns in A: restrict the update to the rest.
            let off = {
                let ws = &mut self.ws;
                let off = (0..mc).find(|&i| ws.a[(i, i)] != 0.0).unwrap_or(0);
                if off > 0 {
                    let m = mc - off;
                    let lda = ws.a.nrows();
                    let asl = ws.a.as_mut_slice();
                    for c in 0..m {
                        for r in 0..m {
                            asl[r + c * lda] = asl[r + off + (c + off) * lda];
                        }
                    }
                    ws.b.copy_within(off..mc, 0);
                }
                off
            };
            match self.apply_update(mc - off, IMU_DIM + off) {
                Ok(()) => st.applied = true,
                Err(_) => st.discarded = true,
            }
        }
        st
    }

    /// Triangulates track `ti` and stacks its whitened residual `r`, `H_x` (involved clone
    /// columns, listed in `ws.cols`) and `H_f` into the workspace. Returns `(rows, columns,
    /// observations)`, or `None` when the feature cannot be used.
    fn stack_feature(
        &mut self,
        ti: usize,
        only_removed: bool,
        geo: &BatchGeometry,
    ) -> Option<(usize, usize, usize)> {
        let sigma = self.cfg.observation_sigma;
        let gdir = Vector3::z();
        let (r_bc, r_10, t_10) = (geo.r_bc, geo.r_10, geo.t_10);
        let ext = self.imu_dim > IMU_DIM;
        // Views for triangulation: cam0 and cam1 of every observation.
        self.ws.views.clear();
        let mut ok = true;
        for o in &self.tracks[ti].obs {
            let Ok(ci) = self.clones.binary_search_by_key(&o.clone, |c| c.id) else {
                ok = false;
                break;
            };
            let fr = &self.ws.frames[ci];
            self.ws.views.push(CameraView {
                r_cw: fr.r_c0w,
                t_cw: fr.t_c0w,
                obs: Vector2::new(o.z[0], o.z[1]),
            });
            self.ws.views.push(CameraView {
                r_cw: fr.r_c1w,
                t_cw: fr.t_c1w,
                obs: Vector2::new(o.z[2], o.z[3]),
            });
        }
        if !ok {
            return None;
        }
        let tri = self.triangulator.triangulate(&self.ws.views, 0).ok()?;
        let pf = tri.position;
        // Stack the involved observations.
        let m_obs = self.tracks[ti]
            .obs
            .iter()
            .filter(|o| !only_removed || self.ws.removed.contains(&o.clone))
            .count();
        let rows = 4 * m_obs;
        let k = CLONE_DIM * m_obs + if ext { 6 } else { 0 };
        let ws = &mut self.ws;
        ws.hx.view_mut((0, 0), (rows, k)).fill(0.0);
        ws.cols.clear();
        let mut j = 0;
        let mut bad = false;
        for o in &self.tracks[ti].obs {
            if only_removed && !ws.removed.contains(&o.clone) {
                continue;
            }
            let Ok(ci) = self.clones.binary_search_by_key(&o.clone, |c| c.id) else {
                bad = true;
                break;
            };
            let c = &self.clones[ci];
            let Some(mut jac) = stereo_jacobian(
                &ws.frames[ci].r_wb,
                &c.position,
                &r_bc,
                &self.p_bc,
                &r_10,
                &t_10,
                &pf,
            ) else {
                bad = true;
                break;
            };
            if self.cfg.observability_constraint {
                constrain_measurement(&mut jac, &gdir, &pf, &c.position_null);
            }
            for rr in 0..4 {
                ws.r[4 * j + rr] = (o.z[rr] - jac.predicted[rr]) / sigma;
                for cc in 0..3 {
                    ws.hx[(4 * j + rr, 6 * j + cc)] = jac.h_theta[(rr, cc)] / sigma;
                    ws.hx[(4 * j + rr, 6 * j + 3 + cc)] = jac.h_position[(rr, cc)] / sigma;
                    ws.hf[(4 * j + rr, cc)] = jac.h_feature[(rr, cc)] / sigma;
                    if ext {
                        ws.hx[(4 * j + rr, 6 * m_obs + cc)] += jac.h_ext_theta[(rr, cc)] / sigma;
                        ws.hx[(4 * j + rr, 6 * m_obs + 3 + cc)] +=
                            jac.h_ext_position[(rr, cc)] / sigma;
                    }
                }
            }
            for a in 0..CLONE_DIM {
                ws.cols.push(self.imu_dim + CLONE_DIM * ci + a);
            }
            j += 1;
        }
        if bad || m_obs < 2 {
            return None;
        }
        if ext {
            for a in 0..6 {
                ws.cols.push(EXT_THETA + a);
            }
        }
        Some((rows, k, m_obs))
    }

    /// Left-nullspace projection, χ² gate and accumulation into the normal equations of the
    /// feature stacked by [`Msckf::stack_feature`].
    fn gate_and_accumulate(&mut self, rows: usize, k: usize, m_obs: usize) -> Gate {
        if rows <= 3 {
            return Gate::Empty;
        }
        let pr = rows - 3;
        // Gate: γ = r_pᵀ S_p⁻¹ r_p against the χ² quantile with pr dof.
        let gamma = self.project_feature(rows, k, m_obs);
        let limit = self.chi2_table.get(pr).copied().unwrap_or(f64::INFINITY);
        if gamma.is_nan() || gamma > limit {
            return Gate::Rejected;
        }
        let ws = &mut self.ws;
        // Accumulate the normal equations of the projected rows 3..rows (columns offset by
        // IMU_DIM) as their Gram products, A += H_pᵀ H_p and b += H_pᵀ r_p. (Forming them as
        // HᵀH − (Q₁ᵀH)ᵀ(Q₁ᵀH) is cheaper but cancels: its round-off, relative to the larger
        // unprojected HᵀH, left pivots of ~1e-13 of the largest in A's null space, which the
        // update then took as measurements in arbitrary directions, yaw included.) Only the
        // lower triangle of A is kept: the update reads no more (`cholesky_lower`).
        {
            let ldh = ws.hx.nrows();
            let hs = ws.hx.as_slice();
            // The projected rows, row-major (`pr × k`), and H_pᵀ r_p.
            let hp = &mut ws.hp_rows[..pr * k];
            for (i, row) in hp.chunks_exact_mut(k).enumerate() {
                for (a, v) in row.iter_mut().enumerate() {
                    *v = hs[3 + i + a * ldh];
                }
            }
            let hp = &ws.hp_rows[..pr * k];
            // `cols` is a list of 6-column blocks with consecutive state indices (a clone, the
            // extrinsics), so A is updated by 6 × 6 blocks: block (a, b) = Σᵢ uᵢ vᵢᵀ over the
            // projected rows, uᵢ and vᵢ the row's entries in the two blocks.
            let lda = ws.a.nrows();
            let asl = ws.a.as_mut_slice();
            let blocks = ws.cols.len() / CLONE_DIM;
            for bb in 0..blocks {
                let gb0 = ws.cols[CLONE_DIM * bb] - IMU_DIM;
                let mut hr = [0.0f64; CLONE_DIM];
                for (row, &ri) in hp.chunks_exact(k).zip(&ws.r[3..rows]) {
                    for (y, x) in hr.iter_mut().zip(&row[CLONE_DIM * bb..]) {
                        *y += ri * x;
                    }
                }
                for (c, v) in hr.iter().enumerate() {
                    ws.b[gb0 + c] += v;
                }
                for ba in 0..blocks {
                    let ga0 = ws.cols[CLONE_DIM * ba] - IMU_DIM;
                    if ga0 < gb0 {
                        continue;
                    }
                    let mut acc = [[0.0f64; CLONE_DIM]; CLONE_DIM];
                    for row in hp.chunks_exact(k) {
                        let (Some(u), Some(v)) = (
                            row[CLONE_DIM * ba..].first_chunk::<CLONE_DIM>(),
                            row[CLONE_DIM * bb..].first_chunk::<CLONE_DIM>(),
                        ) else {
                            continue;
                        };
                        for (col, vc) in acc.iter_mut().zip(v) {
                            for (y, ur) in col.iter_mut().zip(u) {
                                *y += vc * ur;
                            }
                        }
                    }
                    for (c, col) in acc.iter().enumerate() {
                        let dst = &mut asl[ga0 + (gb0 + c) * lda..][..CLONE_DIM];
                        for (y, x) in dst.iter_mut().zip(col) {
                            *y += x;
                        }
                    }
                }
            }
        }
        Gate::Accepted(pr)
    }

    /// The projection half of [`Msckf::gate_and_accumulate`] for a stacked feature with
    /// `rows > 3`: the left-nullspace projection of `H_x`, `r` (in place) and the χ² statistic `γ = r_pᵀ (H_p P H_pᵀ + I)⁻¹ r_p`
    /// of the projected rows, which it returns.
    fn project_feature(&mut self, rows: usize, k: usize, m_obs: usize) -> f64 {
        let ext = self.imu_dim > IMU_DIM;
        let ws = &mut self.ws;
        let pr = rows - 3;
        // Block sparsity of H: the rows of observation j touch the 6 columns of its clone
        // (and the 6 extrinsic columns), `feature_column`.
        {
            let ld = self.cov.nrows();
            let lds = ws.psub.nrows();
            let p = self.cov.as_slice();
            let ps = ws.psub.as_mut_slice();
            // By 6-row runs: `cols` holds 6-column blocks of consecutive state indices.
            for (b, &gb) in ws.cols.iter().enumerate() {
                for (ba, ga0) in ws.cols.iter().step_by(CLONE_DIM).enumerate() {
                    ps[CLONE_DIM * ba + b * lds..][..CLONE_DIM]
                        .copy_from_slice(&p[ga0 + gb * ld..][..CLONE_DIM]);
                }
            }
        }
        {
            // H P Hᵀ of the unprojected rows, exploiting the sparsity.
            let ldh = ws.hx.nrows();
            let hs = ws.hx.as_slice();
            let lds = ws.s.nrows();
            let ps = (ws.psub.as_slice(), ws.psub.nrows());
            let sm = (ws.s.as_mut_slice(), lds);
            if ext {
                feature_hpht::<12>((hs, ldh), ps, m_obs, sm);
            } else {
                feature_hpht::<6>((hs, ldh), ps, m_obs, sm);
            }
        }
        // Left-nullspace projection (eq. 22): Qᵀ applied to H and r, and to both sides of
        // H P Hᵀ; rows 3.. are the projection, rows 0..3 its complement along H_f.
        let betas = householder_left(&mut ws.hf, &mut ws.hx, &mut ws.r, rows, k);
        reflect_two_sided(&ws.hf, &betas, &mut ws.s, rows, &mut ws.rr);
        {
            // S_p = A_fᵀ H P Hᵀ A_f + I, moved to the top-left corner.
            let lds = ws.s.nrows();
            let sm = ws.s.as_mut_slice();
            for c in 0..pr {
                for r1 in 0..pr {
                    sm[r1 + c * lds] = sm[r1 + 3 + (c + 3) * lds];
                }
                sm[c + c * lds] += 1.0;
            }
        }
        cholesky_lower(
            &mut ws.s,
            pr,
            PivotTolerance::positive_definite(),
            &mut ws.scratch1,
            &mut ws.scratch2,
        );
        ws.rr[..pr].copy_from_slice(&ws.r[3..rows]);
        forward_substitute(&ws.s, pr, &mut ws.rr[..pr]);
        dot(&ws.rr[..pr], &ws.rr[..pr])
    }

    /// The EKF update from the accumulated normal equations `A = HᵀH`, `b = Hᵀr` (whitened):
    /// `A = L_A L_Aᵀ` gives the compressed measurement `H_c = L_Aᵀ`, `r_c = L_A⁻¹ b` (the
    /// same square system as QR compression, `R_QR = L_Aᵀ` up to row signs); then
    /// `S = I + H_c P_cc H_cᵀ = L_S L_Sᵀ`, `V = P_c H_cᵀ L_S⁻ᵀ`, `δx = V L_S⁻¹ r_c`,
    /// `P ← P − V Vᵀ` (eq. for `K S Kᵀ`), then symmetrisation.
    /// `A` and `b` are the leading `mc × mc` block and `mc` entries of the buffers and belong to
    /// the state columns `col0..col0 + mc` (`col0 + mc` = the state dimension).
    fn apply_update(&mut self, mc: usize, col0: usize) -> Result<(), FilterError> {
        let n = self.dim;
        let ws = &mut self.ws;
        let max_diag = (0..mc).map(|i| ws.a[(i, i)]).fold(0.0f64, f64::max);
        if !(max_diag > 0.0 && max_diag.is_finite()) {
            return Err(FilterError::NonFiniteUpdate {
                what: "measurement",
            });
        }
        // A = HᵀH of a batch is rank-deficient (the unobservable directions, old clones few
        // features saw): columns dependent up to round-off are dropped (see
        // `RELATIVE_PIVOT`), as are zero columns.
        cholesky_lower(
            &mut ws.a,
            mc,
            PivotTolerance {
                absolute: max_diag * 1e-13,
                relative: RELATIVE_PIVOT,
                diagonal: &mut ws.dx[..mc],
            },
            &mut ws.scratch1,
            &mut ws.scratch2,
        );
        {
            let lda = ws.a.nrows();
            let asl = ws.a.as_mut_slice();
            for c in 0..mc {
                asl[c * lda..c * lda + c].fill(0.0);
            }
        }
        forward_substitute(&ws.a, mc, &mut ws.b[..mc]);
        // W = P_c L_A (L_A lower triangular); its last mc rows are P_cc L_A.
        gemm_structured(
            1.0,
            at(&self.cov, 0, col0),
            at(&ws.a, 0, 0),
            0.0,
            at_mut(&mut ws.w, 0, 0),
            (n, mc, mc),
            Structure::LowerB,
        );
        // S = I + L_Aᵀ (P_cc L_A), L_Aᵀ upper triangular.
        transpose_into(&ws.a, mc, mc, &mut ws.wt);
        gemm_structured(
            1.0,
            at(&ws.wt, 0, 0),
            at(&ws.w, col0, 0),
            0.0,
            at_mut(&mut ws.mm2, 0, 0),
            (mc, mc, mc),
            Structure::UpperA,
        );
        for i in 0..mc {
            ws.mm2[(i, i)] += 1.0;
        }
        symmetrize(&mut ws.mm2, mc);
        cholesky_lower(
            &mut ws.mm2,
            mc,
            PivotTolerance::positive_definite(),
            &mut ws.scratch1,
            &mut ws.scratch2,
        );
        // V = W L_S⁻ᵀ.
        right_solve_lower_transpose(&mut ws.w, n, &ws.mm2, mc, &mut ws.scratch2);
        forward_substitute(&ws.mm2, mc, &mut ws.b[..mc]);
        ws.dx[..n].fill(0.0);
        {
            let ldw = ws.w.nrows();
            let sw = ws.w.as_slice();
            for p in 0..mc {
                let bp = ws.b[p];
                for (d, v) in ws.dx[..n].iter_mut().zip(&sw[p * ldw..p * ldw + n]) {
                    *d += v * bp;
                }
            }
        }
        let finite_v = {
            let ldw = ws.w.nrows();
            let sw = ws.w.as_slice();
            (0..mc).all(|c| sw[c * ldw..c * ldw + n].iter().all(|x| x.is_finite()))
        };
        if !finite_v || !ws.dx[..n].iter().all(|x| x.is_finite()) {
            return Err(FilterError::NonFiniteUpdate { what: "covariance" });
        }
        // P ← P − V Vᵀ, lower triangle mirrored (exactly symmetric).
        syrk_sub_mirror(&ws.w, n, mc, &mut self.cov);
        self.inject();
        Ok(())
    }

    /// Adds the correction in `ws.dx` to the state and the clones.
    fn inject(&mut self) {
        let dx = &self.ws.dx;
        self.state = self.state.boxplus(&dx[..IMU_DIM]);
        let v3 = |i: usize| Vector3::new(dx[i], dx[i + 1], dx[i + 2]);
        if self.imu_dim > IMU_DIM {
            self.q_bc = UnitQuaternion::from_scaled_axis(v3(EXT_THETA)) * self.q_bc;
            self.p_bc += v3(EXT_POS);
        }
        for (i, c) in self.clones.iter_mut().enumerate() {
            let o = self.imu_dim + CLONE_DIM * i;
            c.orientation = UnitQuaternion::from_scaled_axis(v3(o)) * c.orientation;
            c.position += v3(o + 3);
        }
    }

    /// Zero-velocity update: the measurement `v = 0` with standard deviation `sigma` (m/s) per
    /// axis, for when the platform is known to stand still (a parked vehicle; the front end's
    /// features not moving). Gated by χ² (3 dof) at the configured probability: a rejected
    /// measurement — the platform was moving after all — changes nothing and returns
    /// `Ok(false)`. Before initialisation it does nothing.
    ///
    /// # Errors
    /// [`FilterError::InvalidConfig`] for a `sigma` that is not positive and finite,
    /// [`FilterError::NonFiniteUpdate`] when the update would make the state non-finite
    /// (nothing is changed).
    pub fn zero_velocity_update(&mut self, sigma: f64) -> Result<bool, FilterError> {
        positive("zero-velocity sigma", sigma)?;
        let r = -self.state.velocity;
        self.selection_update([VEL, VEL + 1, VEL + 2], r, Vector3::repeat(sigma * sigma))
    }

    /// Zero-motion update of a platform standing still: `v = 0` (standard deviation
    /// `velocity_sigma`, m/s) and, since the body does not turn, the gyro reads its bias:
    /// `ω̄ = b_g` for the mean rate `mean_gyro` of the interval, with standard deviation
    /// `gyro_sigma` (rad/s per axis — the standard error of that mean, which on a vibrating
    /// platform is far above the datasheet's white noise). Gated by χ² (6 dof); a rejected
    /// measurement changes nothing and returns `Ok(false)`.
    ///
    /// # Errors
    /// As [`Msckf::zero_velocity_update`], and for non-finite `mean_gyro` or a non-positive
    /// `gyro_sigma`.
    pub fn zero_motion_update(
        &mut self,
        velocity_sigma: f64,
        mean_gyro: &Vector3<f64>,
        gyro_sigma: &Vector3<f64>,
    ) -> Result<bool, FilterError> {
        positive("zero-velocity sigma", velocity_sigma)?;
        for k in 0..3 {
            positive("zero-rate sigma", gyro_sigma[k])?;
            if !mean_gyro[k].is_finite() {
                return Err(FilterError::NonFinite {
                    what: "mean gyro rate",
                });
            }
        }
        let v = -self.state.velocity;
        let g = mean_gyro - self.state.gyro_bias;
        let var_v = velocity_sigma * velocity_sigma;
        self.selection_update(
            [VEL, VEL + 1, VEL + 2, BG, BG + 1, BG + 2],
            SVector::<f64, 6>::new(v.x, v.y, v.z, g.x, g.y, g.z),
            SVector::<f64, 6>::new(
                var_v,
                var_v,
                var_v,
                gyro_sigma.x.powi(2),
                gyro_sigma.y.powi(2),
                gyro_sigma.z.powi(2),
            ),
        )
    }

    /// EKF update with a measurement that selects `K` state entries: `H = [e_cols]`, residual
    /// `r`, independent noise variances `var`. `S = P_cc + diag(var)`, `K = P[:, c] S⁻¹`,
    /// `δx = K r`, `P ← P − K P[c, :]`, symmetrised; χ² gate with `K` dof.
    fn selection_update<const K: usize>(
        &mut self,
        cols: [usize; K],
        r: SVector<f64, K>,
        var: SVector<f64, K>,
    ) -> Result<bool, FilterError> {
        if !self.initialized {
            return Ok(false);
        }
        self.flush_covariance();
        let n = self.dim;
        let s = SMatrix::<f64, K, K>::from_fn(|i, j| self.cov[(cols[i], cols[j])])
            + SMatrix::<f64, K, K>::from_diagonal(&var);
        let Some(chol) = s.cholesky() else {
            return Err(FilterError::NonFiniteUpdate {
                what: "innovation covariance",
            });
        };
        let m = r.dot(&chol.solve(&r));
        let limit = self.chi2_table.get(K).copied().unwrap_or(f64::INFINITY);
        if m.is_nan() || m > limit {
            return Ok(false);
        }
        let s_inv = chol.inverse();
        let alpha = s_inv * r;
        // ws.w holds K = P[:, c] S⁻¹ (n × K) and ws.wt the rows P[c, :].
        let ws = &mut self.ws;
        for i in 0..n {
            let pc = SVector::<f64, K>::from_fn(|c, _| self.cov[(i, cols[c])]);
            let k = s_inv * pc;
            ws.dx[i] = pc.dot(&alpha);
            for c in 0..K {
                ws.w[(i, c)] = k[c];
                ws.wt[(c, i)] = pc[c];
            }
        }
        if !ws.dx[..n].iter().all(|x| x.is_finite()) {
            return Err(FilterError::NonFiniteUpdate { what: "state" });
        }
        for j in 0..n {
            for i in 0..n {
                let mut acc = 0.0;
                for c in 0..K {
                    acc += ws.w[(i, c)] * ws.wt[(c, j)];
                }
                self.cov[(i, j)] -= acc;
            }
        }
        symmetrize(&mut self.cov, n);
        self.inject();
        Ok(true)
    }
}

/// Column of a stacked feature's `H_x` (`m` observations) holding entry `c` of observation
/// `j`'s non-zero part: its clone's 6 columns, then the 6 extrinsic columns after all clones.
fn feature_column(m: usize, j: usize, c: usize) -> usize {
    if c < CLONE_DIM {
        CLONE_DIM * j + c
    } else {
        CLONE_DIM * m + c - CLONE_DIM
    }
}

/// The `4 × N` non-zero part of observation `j`'s rows of a stacked feature's `H_x`
/// (column-major `(slice, ld)`, `m` observations; `N` = 6, or 12 with the extrinsics).
fn observation_block<const N: usize>(
    (h, ldh): (&[f64], usize),
    m: usize,
    j: usize,
) -> SMatrix<f64, 4, N> {
    SMatrix::from_fn(|r, c| h[4 * j + r + feature_column(m, j, c) * ldh])
}

/// `S = H P Hᵀ` of one stacked feature (`4 m × 4 m`, column-major `(slice, ld)`), by the
/// 4 × 4 blocks of its observations: `S_{j₁j₂} = H_{j₁} P_{j₁j₂} H_{j₂}ᵀ` with `H_j` the `4 × N`
/// non-zero part of observation `j`'s rows — its clone's 6 columns `6 j…`, then (`N = 12`) the
/// 6 extrinsic columns `6 m…` — and `P_{j₁j₂}` the matching `N × N` block of `P_sub`
/// (`k × k`). Lower blocks computed, upper mirrored.
fn feature_hpht<const N: usize>(
    (h, ldh): (&[f64], usize),
    (p, ldp): (&[f64], usize),
    m: usize,
    (s, lds): (&mut [f64], usize),
) {
    let col = |j: usize, c: usize| feature_column(m, j, c);
    let h_block = |j: usize| observation_block::<N>((h, ldh), m, j);
    for j2 in 0..m {
        let h2t = h_block(j2).transpose();
        for j1 in j2..m {
            let p12 = SMatrix::<f64, N, N>::from_fn(|r, c| p[col(j1, r) + col(j2, c) * ldp]);
            let s12 = h_block(j1) * (p12 * h2t);
            for c in 0..4 {
                for r in 0..4 {
                    s[4 * j1 + r + (4 * j2 + c) * lds] = s12[(r, c)];
                }
            }
        }
    }
    let rows = 4 * m;
    for c in 0..rows {
        for r in c + 1..rows {
            s[c + r * lds] = s[r + c * lds];
        }
    }
}

/// Relative pivot threshold of the batch's normal equations: a clone column whose information
/// independent of the columns before it is below this fraction of its own (`d_j / a_jj`, the
/// squared sine of its angle to their span) is treated as dependent. Round-off leaves pivots of
/// 1e-13–1e-12 in the null space of `HᵀH`; taken as measurements they act in arbitrary
/// directions, yaw included, and made the estimate jump by centimetres when the noise changed
/// by a few units in the last place (`tests/filter_round_off.rs`). Genuine pivots of random
/// rank-deficient problems start near 1e-7
/// (`rank_deficient_normal_equations_give_the_textbook_update`).
const RELATIVE_PIVOT: f64 = 1e-8;

/// `Ok` for a positive finite parameter, else [`FilterError::InvalidConfig`].
fn positive(name: &'static str, value: f64) -> Result<(), FilterError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(FilterError::InvalidConfig {
            name,
            value,
            reason: "must be positive and finite",
        })
    }
}

/// `P ← (P + Pᵀ)/2` on the leading `n × n` block.
fn symmetrize(p: &mut DMatrix<f64>, n: usize) {
    let ld = p.nrows();
    let s = p.as_mut_slice();
    for c in 0..n {
        for r in c + 1..n {
            let v = 0.5 * (s[r + c * ld] + s[c + r * ld]);
            s[r + c * ld] = v;
            s[c + r * ld] = v;
        }
    }
}

/// `dst[0..cols, 0..rows] ← src[0..rows, 0..cols]ᵀ`.
/// `X ← Φ X Φᵀ` on the leading `IMU_DIM × IMU_DIM` block of `x`, with `Φᵀ` given and `tmp`
/// (`IMU_DIM × IMU_DIM`) holding `Φ X`.
fn sandwich_imu(
    phi: &DMatrix<f64>,
    phi_t: &DMatrix<f64>,
    x: &mut DMatrix<f64>,
    tmp: &mut DMatrix<f64>,
) {
    let d15 = (IMU_DIM, IMU_DIM, IMU_DIM);
    gemm(1.0, at(phi, 0, 0), at(x, 0, 0), 0.0, at_mut(tmp, 0, 0), d15);
    gemm(
        1.0,
        at(tmp, 0, 0),
        at(phi_t, 0, 0),
        0.0,
        at_mut(x, 0, 0),
        d15,
    );
}

/// The transpose of the leading `rows × cols` block of `src` into `dst`.
fn transpose_into(src: &DMatrix<f64>, rows: usize, cols: usize, dst: &mut DMatrix<f64>) {
    let lds = src.nrows();
    let ldd = dst.nrows();
    let s = src.as_slice();
    let d = dst.as_mut_slice();
    for c in 0..cols {
        for r in 0..rows {
            d[c + r * ldd] = s[r + c * lds];
        }
    }
}

/// Removes rows and columns `start..start+len` from the leading `n × n` block of `p`.
fn remove_block(p: &mut DMatrix<f64>, n: usize, start: usize, len: usize) {
    let ld = p.nrows();
    let s = p.as_mut_slice();
    for c in 0..n - len {
        let sc = if c < start { c } else { c + len };
        for r in 0..n - len {
            let sr = if r < start { r } else { r + len };
            if sr != r || sc != c {
                s[r + c * ld] = s[sr + sc * ld];
            }
        }
    }
    for c in 0..n {
        for r in n - len..n {
            s[r + c * ld] = 0.0;
            s[c + r * ld] = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    /// A deterministic pseudo-random sequence for test matrices.
    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }

    /// Loads the normal equations of the whitened `H` (`rows × n`, zero on the IMU columns) and
    /// `r` into the filter, applies its update, and returns the textbook EKF update
    /// `K = P Hᵀ (H P Hᵀ + I)⁻¹`, `P⁺ = (I − K H) P` with the filter's differences from it:
    /// `(δx, P⁺, max |Δ P⁺|, max |Δ δx|)`.
    fn update_against_textbook(
        f: &mut Msckf,
        p: &DMatrix<f64>,
        h: &DMatrix<f64>,
        r: &DVector<f64>,
    ) -> (DVector<f64>, DMatrix<f64>, f64, f64) {
        let n = f.dim;
        let mc = n - IMU_DIM;
        let hc = h.columns(IMU_DIM, mc).into_owned();
        let a = hc.transpose() * &hc;
        let b = hc.transpose() * r;
        f.ws.a.view_mut((0, 0), (mc, mc)).copy_from(&a);
        f.ws.b[..mc].copy_from_slice(b.as_slice());
        f.apply_update(mc, IMU_DIM).expect("finite update");
        let rows = h.nrows();
        let s = h * p * h.transpose() + DMatrix::identity(rows, rows);
        let k = p * h.transpose() * s.try_inverse().expect("S invertible");
        let dx = &k * r;
        let p_ref = (DMatrix::identity(n, n) - &k * h) * p;
        let got = f.cov.view((0, 0), (n, n)).into_owned();
        let err_p = (&got - &p_ref).abs().max();
        let err_x = (DVector::from_column_slice(&f.ws.dx[..n]) - &dx)
            .abs()
            .max();
        (dx, p_ref, err_p, err_x)
    }

    /// A filter with `clones` clones and a random symmetric positive definite covariance,
    /// which it also returns.
    fn filter_with_random_covariance(
        cfg: MsckfConfig,
        clones: usize,
        seed: &mut u64,
    ) -> (Msckf, DMatrix<f64>) {
        let mut f = Msckf::new(cfg).expect("config");
        f.initialize(0.0, ImuState::default()).expect("init");
        for _ in 0..clones {
            f.augment();
        }
        let n = f.dim;
        let l = DMatrix::from_fn(n, n, |_, _| lcg(seed));
        let p = &l * l.transpose() * 0.01 + DMatrix::identity(n, n) * 1e-3;
        f.cov.view_mut((0, 0), (n, n)).copy_from(&p);
        (f, p)
    }

    /// The per-feature projection and χ² statistic (block-sparse `H P Hᵀ`, Householder on both
    /// sides) equal the dense formula `γ = r_pᵀ (A_fᵀ H P Hᵀ A_f + I)⁻¹ r_p` with `A_f` an
    /// orthonormal basis of the left nullspace of `H_f` (from an SVD), and the accumulated
    /// normal equations equal `H_pᵀ H_p` (lower triangle), `H_pᵀ r_p`; with and without online
    /// extrinsics.
    #[test]
    fn feature_projection_and_chi2_equal_the_dense_formula() {
        for estimate_extrinsics in [false, true] {
            let cfg = MsckfConfig {
                max_clones: 8,
                estimate_extrinsics,
                ..MsckfConfig::default()
            };
            let mut seed = 11u64;
            let (mut f, p) = filter_with_random_covariance(cfg, 7, &mut seed);
            let n = f.dim;
            // Observations in clones 0, 2, 3, 5, 6.
            let seen = [0usize, 2, 3, 5, 6];
            let m = seen.len();
            let rows = 4 * m;
            let k = CLONE_DIM * m + if estimate_extrinsics { 6 } else { 0 };
            let mut h = DMatrix::zeros(rows, n);
            f.ws.cols.clear();
            for (j, &ci) in seen.iter().enumerate() {
                for a in 0..CLONE_DIM {
                    f.ws.cols.push(f.imu_dim + CLONE_DIM * ci + a);
                }
                for rr in 0..4 {
                    for a in 0..CLONE_DIM {
                        h[(4 * j + rr, f.imu_dim + CLONE_DIM * ci + a)] = lcg(&mut seed) * 4.0;
                    }
                    if estimate_extrinsics {
                        for a in 0..6 {
                            h[(4 * j + rr, EXT_THETA + a)] = lcg(&mut seed);
                        }
                    }
                }
            }
            if estimate_extrinsics {
                f.ws.cols.extend(EXT_THETA..EXT_THETA + 6);
            }
            let hf = DMatrix::from_fn(rows, 3, |_, _| lcg(&mut seed) * 3.0);
            let r = DVector::from_fn(rows, |_, _| lcg(&mut seed) * 2.0);
            for (c, &g) in f.ws.cols.clone().iter().enumerate() {
                for rr in 0..rows {
                    f.ws.hx[(rr, c)] = h[(rr, g)];
                }
            }
            f.ws.hf.view_mut((0, 0), (rows, 3)).copy_from(&hf);
            f.ws.r[..rows].copy_from_slice(r.as_slice());
            let gamma = f.project_feature(rows, k, m);
            // Dense reference.
            let u = hf.clone().svd(true, false).u.expect("U");
            // Left nullspace: complete U (rows × 3) to an orthonormal basis by QR of [U | I].
            let mut basis = DMatrix::zeros(rows, rows);
            basis.view_mut((0, 0), (rows, 3)).copy_from(&u);
            basis
                .view_mut((0, 3), (rows, rows - 3))
                .copy_from(&DMatrix::identity(rows, rows - 3));
            let q = basis.qr().q();
            let af = q.columns(3, rows - 3).into_owned();
            assert!(
                (hf.transpose() * &af).abs().max() < 1e-12,
                "A_f spans the nullspace"
            );
            let hp = af.transpose() * &h;
            let rp = af.transpose() * &r;
            let s = &hp * &p * hp.transpose() + DMatrix::identity(rows - 3, rows - 3);
            let expected = (rp.transpose() * s.try_inverse().expect("S") * &rp)[(0, 0)];
            assert!(
                (gamma - expected).abs() < 1e-9 * expected.max(1.0),
                "extrinsics {estimate_extrinsics}: γ {gamma} vs dense {expected}"
            );
            // The normal equations it accumulates.
            let mc = n - IMU_DIM;
            f.ws.a.view_mut((0, 0), (mc, mc)).fill(0.0);
            f.ws.b[..mc].fill(0.0);
            f.ws.hx.view_mut((0, 0), (rows, k)).fill(0.0);
            for (c, &g) in f.ws.cols.clone().iter().enumerate() {
                for rr in 0..rows {
                    f.ws.hx[(rr, c)] = h[(rr, g)];
                }
            }
            f.ws.hf.view_mut((0, 0), (rows, 3)).copy_from(&hf);
            f.ws.r[..rows].copy_from_slice(r.as_slice());
            f.chi2_table.iter_mut().for_each(|x| *x = f64::INFINITY);
            assert!(matches!(
                f.gate_and_accumulate(rows, k, m),
                Gate::Accepted(_)
            ));
            let hpc = hp.columns(IMU_DIM, mc).into_owned();
            let a_ref = hpc.transpose() * &hpc;
            let b_ref = hpc.transpose() * &rp;
            // The lower triangle is accumulated (all the update reads).
            let a_got = f.ws.a.view((0, 0), (mc, mc)).lower_triangle();
            assert!((&a_got - a_ref.lower_triangle()).abs().max() < 1e-9, "HᵀH");
            let b_got = DVector::from_column_slice(&f.ws.b[..mc]);
            assert!((&b_got - &b_ref).abs().max() < 1e-9, "Hᵀr");
        }
    }

    /// A batch whose normal equations are rank-deficient in directions that are not zero
    /// columns (here `H = B C` of rank 21 on 42 columns with column scales 300 : 1, as when few
    /// features see many clones): the update still equals the textbook EKF update, so the rank
    /// test drops no genuine information (its threshold is far below these problems' smallest
    /// genuine pivots). The round-off side is `round_off_in_the_normal_equations_adds_no_information`.
    #[test]
    fn rank_deficient_normal_equations_give_the_textbook_update() {
        let cfg = MsckfConfig {
            max_clones: 8,
            ..MsckfConfig::default()
        };
        let mut worst = 0.0f64;
        for trial in 0..40u64 {
            let mut seed = 1000 + trial;
            let (mut f, p) = filter_with_random_covariance(cfg.clone(), 7, &mut seed);
            let n = f.dim;
            let mc = n - IMU_DIM;
            let rank = 21;
            let rows = 60;
            // Columns of very different scales, as angles and positions have.
            let b = DMatrix::from_fn(rows, rank, |_, _| lcg(&mut seed) * 30.0);
            let c = DMatrix::from_fn(rank, mc, |_, j| {
                lcg(&mut seed) * if j % 6 < 3 { 300.0 } else { 1.0 }
            });
            let hc = &b * &c;
            let mut h = DMatrix::zeros(rows, n);
            h.columns_mut(IMU_DIM, mc).copy_from(&hc);
            let r = DVector::from_fn(rows, |_, _| lcg(&mut seed));
            let (dx, p_ref, err_p, err_x) = update_against_textbook(&mut f, &p, &h, &r);
            let (err_p, err_x) = (err_p / p_ref.abs().max(), err_x / dx.abs().max());
            worst = worst.max(err_p).max(err_x);
        }
        assert!(worst < 1e-6, "worst relative error {worst:e}");
    }

    /// Round-off in the normal equations must not become information. `A = HᵀH + E` with `H`
    /// of rank 21 on 42 clone columns (scales 300 : 1) and `E` a symmetric perturbation of
    /// 1e-11 of each entry's scale `√(a_ii a_jj)` (what forming `A` in floating point can leave
    /// in its null space, with a margin): the update must leave
    /// the information `Nᵀ P⁻¹ N` along the null space `N` of `H` unchanged, as the exact update
    /// does. Accepting the perturbation's pivots as rank puts measurements there.
    #[test]
    fn round_off_in_the_normal_equations_adds_no_information() {
        let cfg = MsckfConfig {
            max_clones: 8,
            ..MsckfConfig::default()
        };
        let mut worst = 0.0f64;
        for trial in 0..20u64 {
            let mut seed = 5000 + trial;
            let (mut f, p) = filter_with_random_covariance(cfg.clone(), 7, &mut seed);
            let n = f.dim;
            let mc = n - IMU_DIM;
            let (rank, rows) = (21, 60);
            let b = DMatrix::from_fn(rows, rank, |_, _| lcg(&mut seed) * 30.0);
            let c = DMatrix::from_fn(rank, mc, |_, j| {
                lcg(&mut seed) * if j % 6 < 3 { 300.0 } else { 1.0 }
            });
            let hc = &b * &c;
            let r = DVector::from_fn(rows, |_, _| lcg(&mut seed));
            let mut a = hc.transpose() * &hc;
            // Round-off of a product is relative to its factors: |E_ij| ~ 1e-11 √(a_ii a_jj).
            let d: Vec<f64> = (0..mc).map(|i| a[(i, i)].sqrt()).collect();
            let e = DMatrix::from_fn(mc, mc, |i, j| lcg(&mut seed) * 1e-11 * d[i] * d[j]);
            a += (&e + e.transpose()) * 0.5;
            f.ws.a.view_mut((0, 0), (mc, mc)).copy_from(&a);
            f.ws.b[..mc].copy_from_slice((hc.transpose() * &r).as_slice());
            f.apply_update(mc, IMU_DIM).expect("finite update");
            // Null space of H (in the full state) from the SVD of its clone columns.
            let svd = hc.clone().svd(false, true);
            let vt = svd.v_t.expect("V");
            let mut null = DMatrix::zeros(n, mc - rank);
            for (k, i) in (rank..mc).enumerate() {
                for j in 0..mc {
                    null[(IMU_DIM + j, k)] = vt[(i, j)];
                }
            }
            let info = |cov: &DMatrix<f64>| {
                let inv = cov.clone().cholesky().expect("SPD").inverse();
                null.transpose() * inv * &null
            };
            let before = info(&p);
            let after = info(&f.cov.view((0, 0), (n, n)).into_owned());
            worst = worst.max((&after - &before).abs().max() / before.abs().max());
        }
        // With the rank test 1e-11; taking the perturbation's pivots as rank, 1e-6.
        assert!(
            worst < 1e-8,
            "information along null(H) changed by {worst:e} (relative)"
        );
    }

    /// The compressed normal-equation update equals the textbook EKF update
    /// `K = P Hᵀ (H P Hᵀ + I)⁻¹`, `P⁺ = (I − K H) P`, on a random problem with more rows than
    /// columns and a rank-deficient H (one clone unobserved).
    #[test]
    fn compressed_update_equals_dense_ekf_update() {
        let cfg = MsckfConfig {
            max_clones: 6,
            ..MsckfConfig::default()
        };
        let mut seed = 7u64;
        let (mut f, p) = filter_with_random_covariance(cfg, 5, &mut seed);
        let n = f.dim;
        let mc = n - IMU_DIM;
        let rows = 3 * mc;
        let mut h = DMatrix::zeros(rows, n);
        for r in 0..rows {
            // Leave the last clone (6 columns) unobserved.
            for c in IMU_DIM..n - 6 {
                h[(r, c)] = lcg(&mut seed) * 3.0;
            }
        }
        let r = DVector::from_fn(rows, |_, _| lcg(&mut seed));
        let (dx, p_ref, err_p, err_x) = update_against_textbook(&mut f, &p, &h, &r);
        assert!(err_p < 1e-10, "covariance differs by {err_p:e}");
        assert!(err_x < 1e-10, "correction differs by {err_x:e}");
        assert!(
            dx.norm() > 1e-3 && (&p - &p_ref).abs().max() > 1e-4,
            "a real update"
        );
    }

    /// The Householder projection annihilates H_f and keeps an orthonormal row basis.
    #[test]
    fn nullspace_projection_is_orthogonal_to_the_feature_jacobian() {
        let rows = 12;
        let cols = 7;
        let mut seed = 3u64;
        let hf0 = DMatrix::from_fn(rows, 3, |_, _| lcg(&mut seed));
        let hx0 = DMatrix::from_fn(rows, cols, |_, _| lcg(&mut seed));
        let r0: Vec<f64> = (0..rows).map(|_| lcg(&mut seed)).collect();
        // Projecting [H_x | H_f | r] together: the H_f block must vanish.
        let mut hx = DMatrix::zeros(rows, cols + 3);
        hx.columns_mut(0, cols).copy_from(&hx0);
        hx.columns_mut(cols, 3).copy_from(&hf0);
        let mut hf = hf0.clone();
        let mut r = r0.clone();
        let out = linalg::nullspace_project(&mut hf, &mut hx, &mut r, rows, cols + 3);
        assert_eq!(out, rows - 3);
        let projected_hf = hx.view((0, cols), (out, 3));
        assert!(projected_hf.abs().max() < 1e-14);
        // Gram matrices agree on the complement: ‖A_fᵀ y‖ = ‖(I − Π_f) y‖ for y = r.
        let rv = DVector::from_column_slice(&r0);
        let proj = &hf0 * (hf0.transpose() * &hf0).try_inverse().expect("rank 3") * hf0.transpose();
        let resid = (&rv - &proj * &rv).norm();
        let got = DVector::from_column_slice(&r[..out]).norm();
        assert!((resid - got).abs() < 1e-13, "{resid} vs {got}");
    }

    #[test]
    fn blocked_cholesky_and_right_solve_match_nalgebra() {
        let m = 70; // spans three blocks
        let mut seed = 11u64;
        let l0 = DMatrix::from_fn(m, m, |_, _| lcg(&mut seed));
        let a = &l0 * l0.transpose() + DMatrix::identity(m, m);
        let mut buf = a.clone();
        let mut t1 = DMatrix::zeros(m, linalg::NB);
        let mut t2 = DMatrix::zeros(linalg::NB.max(m), m);
        let rank = linalg::cholesky_lower(
            &mut buf,
            m,
            linalg::PivotTolerance::positive_definite(),
            &mut t1,
            &mut t2,
        );
        assert_eq!(rank, m);
        let reference = a.clone().cholesky().expect("SPD").l();
        let got = buf.lower_triangle();
        assert!((&got - &reference).abs().max() < 1e-10);
        let n = 9;
        let w0 = DMatrix::from_fn(n, m, |_, _| lcg(&mut seed));
        let mut w = w0.clone();
        linalg::right_solve_lower_transpose(&mut w, n, &buf, m, &mut t2);
        assert!((&w * reference.transpose() - &w0).abs().max() < 1e-10);
    }
}
