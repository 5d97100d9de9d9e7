//! The filter's life cycle: construction, accessors, initialisation (known state or static),
//! the per-frame pipeline and covariance reset.

use super::*;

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

    /// The 6×6 covariance of [`Msckf::pose`] in the order of ROS's
    /// `geometry_msgs/PoseWithCovariance`: position `δp` (m, world frame) then rotation `δθ`
    /// (rad, about the world's fixed axes, `R_wb = Exp(δθ) R̂_wb`), with their cross terms.
    pub fn pose_covariance(&self) -> SMatrix<f64, 6, 6> {
        let block = [POS, THETA];
        SMatrix::<f64, 6, 6>::from_fn(|r, c| self.cov[(block[r / 3] + r % 3, block[c / 3] + c % 3)])
    }

    /// Velocity in the body (IMU) frame, `v_b = R_wbᵀ v_w`, m/s.
    pub fn body_velocity(&self) -> Vector3<f64> {
        self.state
            .orientation
            .inverse_transform_vector(&self.state.velocity)
    }

    /// The 3×3 covariance of [`Msckf::body_velocity`], (m/s)², propagated to first order from
    /// the world-frame velocity *and* the rotation error: with `R_wb = Exp(δθ) R̂_wb`,
    /// `δv_b = R̂ᵀ [v_w]× δθ + R̂ᵀ δv`, so `Σ_b = J P J^T` over the `(δθ, δv)` block
    /// `J = [R̂ᵀ [v_w]×, R̂ᵀ]`.
    pub fn body_velocity_covariance(&self) -> Matrix3<f64> {
        let rt = self
            .state
            .orientation
            .to_rotation_matrix()
            .matrix()
            .transpose();
        let j_theta = rt * state::skew(&self.state.velocity);
        let block = |a: usize, b: usize| Matrix3::from_fn(|r, c| self.cov[(a + r, b + c)]);
        let (tt, tv, vv) = (block(THETA, THETA), block(THETA, VEL), block(VEL, VEL));
        let cross = j_theta * tv * rt.transpose();
        let sigma = j_theta * tt * j_theta.transpose()
            + cross
            + cross.transpose()
            + rt * vv * rt.transpose();
        (sigma + sigma.transpose()) * 0.5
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

    pub(super) fn add_stats(&self, report: &mut UpdateReport, s: &BatchStats) {
        report.features_used += s.used;
        report.features_gated += s.gated;
        report.features_untriangulated += s.untriangulated;
        report.residual_rows += s.rows;
        report.updates += usize::from(s.applied);
        report.updates_discarded += usize::from(s.discarded);
        report.relinearized |= s.relinearized;
    }

    pub(super) fn clear_tracks(&mut self) {
        while !self.tracks.is_empty() {
            self.remove_track(self.tracks.len() - 1);
        }
    }

    pub(super) fn remove_track(&mut self, i: usize) {
        let mut tr = self.tracks.swap_remove(i);
        self.index.remove(&tr.id);
        if let Some(moved) = self.tracks.get(i) {
            self.index.insert(moved.id, i);
        }
        tr.obs.clear();
        self.spare.push(tr.obs);
    }

    pub(super) fn reset_covariance(&mut self) {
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
}
