//! The autonomy stack both apps run: wheel odometry, VIO, the EKF and the NMPC, fed by sensor
//! callbacks and asked for a drive command at the control rate.
//!
//! ```text
//! encoder counts (200 Hz) ─► wheel-odom ─► odom0 (twist) ─┐
//! IMU (100 Hz) ─┬──────────────────────────► imu0 (yaw rate) ─┤
//!               └─► msckf ◄── stereo (20 Hz)                   ├─► ekf-fusion ─► nmpc (10 Hz) ─► DriveCommand
//!                     └─► pose0 (x, y, yaw), twist0 (vx, vy) ──┘   (odom frame)   (map frame)
//! ```
//!
//! The EKF works in `odom`, which is the car's start pose (REP-105); the course and the NMPC
//! work in `map`; `map → odom` is the start pose, fixed (there is no GNSS to correct it). VIO
//! results reach the EKF `vio_latency` seconds after their frame's time — as a real front end's
//! would — and the EKF's lagged-data smoothing fuses them at their own time.

use std::collections::VecDeque;
use std::time::Instant;

use ekf_fusion::{Estimate, Estimator, Input, PoseData, SensorId, TwistData};
use image::GrayImage;
use msckf::{
    FeatureFrame, FrontEnd, FrontEndConfig, MsckfConfig, PinholeCamera, RadialTangential,
    StereoRig, Vio,
};
use nmpc::reference::{ProfiledPath, SpeedLimits};
use nmpc::{Controller, ControllerOptions, KinematicBicycle, Ocp, RiccatiSqp, SolveOptions};
use std::sync::{Arc, Mutex};
use vehicle_hal::command::DriveCommand;
use wheel_odom::{Odometer, OdometerConfig, TickSample, Update};

use crate::AppError;
use crate::course::Course;
use crate::glue::{self, Planar};

/// The camera model both apps use.
pub type Camera = PinholeCamera<RadialTangential>;

/// The EKF configuration shipped for this car (`examples/config/ekf_car.yaml`).
pub const EKF_CAR_YAML: &str = include_str!("../config/ekf_car.yaml");

/// How the stack is set up.
#[derive(Debug, Clone)]
pub struct StackConfig {
    /// The course, in `map`.
    pub course: Course,
    /// robot_localization-style YAML of the EKF (sensors `odom0`, `pose0`, `twist0`, `imu0`).
    pub ekf_yaml: String,
    /// Name of the YAML (for messages).
    pub ekf_yaml_name: String,
    /// The odometer (geometry, error model).
    pub odometer: OdometerConfig,
    /// The two cameras and `T_cam1_cam0`.
    pub cameras: (Camera, Camera, nalgebra::Isometry3<f64>),
    /// The MSCKF's configuration.
    pub filter: MsckfConfig,
    /// The front end's configuration (images mode).
    pub frontend: FrontEndConfig,
    /// Time from a frame to its VIO result reaching the EKF, s.
    pub vio_latency: f64,
    /// Factor on the MSCKF's pose covariance given to the EKF (the MSCKF's poses are
    /// correlated in time; the EKF treats each as independent).
    pub vio_pose_scale: f64,
    /// Factor on the MSCKF's velocity covariance given to the EKF.
    pub vio_twist_scale: f64,
    /// Gyro variance given to the EKF, (rad/s)².
    pub gyro_variance: f64,
    /// Accelerometer variance given to the EKF, (m/s²)².
    pub accel_variance: f64,
    /// The NMPC problem.
    pub ocp: Ocp<KinematicBicycle>,
    /// Options of each NMPC solve.
    pub solve: SolveOptions,
    /// Cruise speed of the course, m/s.
    pub speed: f64,
    /// Lateral acceleration limit of the speed profile, m/s².
    pub max_lateral_acceleration: f64,
}

/// A module of the stack, for timing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Module {
    /// Wheel odometry.
    WheelOdom,
    /// The visual front end (images mode).
    FrontEnd,
    /// The MSCKF (propagation + update).
    Msckf,
    /// The EKF (all its inputs).
    Ekf,
    /// The NMPC solve.
    Nmpc,
}

impl Module {
    /// Every module, in table order.
    pub const ALL: [Module; 5] = [
        Module::WheelOdom,
        Module::FrontEnd,
        Module::Msckf,
        Module::Ekf,
        Module::Nmpc,
    ];

    /// Its name in tables and the summary's keys.
    pub fn name(self) -> &'static str {
        match self {
            Module::WheelOdom => "wheel_odom",
            Module::FrontEnd => "frontend",
            Module::Msckf => "msckf",
            Module::Ekf => "ekf",
            Module::Nmpc => "nmpc",
        }
    }
}

/// Compute-time samples per module, seconds per call.
#[derive(Debug, Clone, Default)]
pub struct Timings {
    samples: [Vec<f64>; 5],
}

impl Timings {
    fn push(&mut self, m: Module, since: Instant) {
        self.samples[m as usize].push(since.elapsed().as_secs_f64());
    }

    /// Adds one sample of `seconds` for `m`.
    pub fn record(&mut self, m: Module, seconds: f64) {
        self.samples[m as usize].push(seconds);
    }

    /// The samples of `m`, s.
    pub fn samples(&self, m: Module) -> &[f64] {
        &self.samples[m as usize]
    }

    /// Total time of `m`, s.
    pub fn total(&self, m: Module) -> f64 {
        self.samples(m).iter().sum()
    }
}

/// Counters of what the stack refused or could not use.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StackCounters {
    /// Encoder samples the odometer refused.
    pub encoder_refused: u64,
    /// Times the odometer took a new reference after three discontinuous samples in a row.
    pub encoder_resyncs: u64,
    /// IMU samples msckf refused.
    pub imu_refused: u64,
    /// Frames the VIO refused (front end or filter errors).
    pub frames_refused: u64,
    /// EKF messages refused as a whole.
    pub ekf_refused: u64,
    /// EKF message parts rejected by a Mahalanobis gate, per sensor: odom0, pose0, twist0, imu0.
    pub gated: [u64; 4],
    /// EKF message parts fused, per sensor.
    pub fused: [u64; 4],
    /// VIO zero-velocity updates applied.
    pub zero_velocity_updates: u64,
    /// NMPC steps that fell back (previous plan or controlled stop).
    pub nmpc_fallbacks: u64,
    /// EKF message parts refused (beyond a physical limit, a non-finite or absurd result…).
    pub ekf_parts_refused: u64,
    /// Control steps at which the EKF reported `Diverged` and the car was braked instead.
    pub ekf_diverged_steps: u64,
}

/// What one control step decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// The command for the PCU (before the PCU driver's own limiter).
    pub command: DriveCommand,
    /// Where the NMPC's command came from (`converged`, `rti`, `fallback`, …).
    pub status: &'static str,
    /// NMPC solve time, s.
    pub solve_time: f64,
    /// SQP iterations.
    pub iterations: usize,
    /// The reference at the current progress (`map`): x, y, heading, speed.
    pub reference: (f64, f64, f64, f64),
    /// The state the NMPC was given (`map`).
    pub state: Planar,
    /// Whether the reference holds the car at a stop (dwell or the end).
    pub stopped: bool,
}

/// A VIO result waiting for its latency to pass.
#[derive(Debug, Clone, Copy)]
struct PendingVio {
    available_at: f64,
    stamp: f64,
    pose: PoseData,
    twist: TwistData,
}

/// The autonomy stack. See the module documentation.
pub struct Stack {
    odometer: Odometer,
    vio: Vio<Camera, Camera>,
    estimator: Estimator,
    ids: [SensorId; 4],
    controller: Controller<KinematicBicycle>,
    reference: Arc<Mutex<ProfiledPath>>,
    map_from_odom: Planar,
    pending: VecDeque<PendingVio>,
    config: StackConfig,
    timings: Timings,
    counters: StackCounters,
    last_encoder: Option<f64>,
    frames: u64,
    observations: u64,
    progress: f64,
    finished: bool,
    /// Encoder samples refused in a row as a discontinuity (see [`Stack::on_encoder`]).
    encoder_discontinuities: u32,
    /// The latest VIO estimate (stamp, pose, twist), before its latency.
    latest_vio: Option<(f64, PoseData, TwistData)>,
}

impl std::fmt::Debug for Stack {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Stack")
            .field("map_from_odom", &self.map_from_odom)
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

/// Index of each EKF sensor in [`StackCounters::gated`].
const ODOM0: usize = 0;
const POSE0: usize = 1;
const TWIST0: usize = 2;
const IMU0: usize = 3;

/// The NMPC's reference for `course`: the waypoints with a speed profile the car can drive
/// (top speed `speed`, lateral acceleration, steering angle and rate from the problem), and the
/// course's stops.
///
/// # Errors
/// [`AppError::Setup`] when nmpc refuses the course or the limits.
pub fn course_reference(
    course: &Course,
    ocp: &Ocp<KinematicBicycle>,
    speed: f64,
    max_lateral_acceleration: f64,
) -> Result<ProfiledPath, AppError> {
    let mut limits =
        SpeedLimits::from_ocp(ocp).map_err(|e| AppError::setup("nmpc speed limits", e))?;
    limits.max_speed = speed.min(limits.max_speed);
    limits.max_lateral_acceleration = max_lateral_acceleration;
    // A user's course may have sharp corners: a corner of angle θ smoothed over the window w
    // peaks at κ ≈ 0.75 θ / w, and a 90° one stays within the car's tan(0.6)/L = 0.68 1/m only
    // for w ≥ 1.7 m (with nmpc's 0.75 m default the car overshoots a square corner and stalls).
    limits.curvature_window = 1.8;
    let mut path = ProfiledPath::new(&course.waypoints, limits)
        .map_err(|e| AppError::setup("nmpc reference", e))?;
    for &(s, dwell) in &course.stops {
        path = path
            .with_stop(s, dwell)
            .map_err(|e| AppError::setup("nmpc reference stop", e))?;
    }
    Ok(path)
}

impl Stack {
    /// Builds the stack; the car is at the course's start, at rest.
    ///
    /// # Errors
    /// [`AppError::Config`] for a bad EKF YAML (the key and why), [`AppError::Setup`] when a
    /// crate refuses its configuration.
    pub fn new(config: StackConfig) -> Result<Self, AppError> {
        let odometer =
            Odometer::new(config.odometer).map_err(|e| AppError::setup("wheel-odom", e))?;
        let (cam0, cam1, t_c1_c0) = config.cameras;
        let rig = StereoRig::new(cam0, cam1, t_c1_c0)
            .map_err(|e| AppError::setup("msckf camera rig", e))?;
        let frontend = FrontEnd::new(rig, config.frontend)
            .map_err(|e| AppError::setup("msckf front end", e))?;
        let filter = msckf::Msckf::new(config.filter.clone())
            .map_err(|e| AppError::setup("msckf filter", e))?;
        let vio = Vio::new(frontend, filter);
        let loaded = ekf_fusion::yaml::from_ros_yaml(&config.ekf_yaml, None).map_err(|e| {
            AppError::Config {
                file: config.ekf_yaml_name.clone(),
                reason: e.to_string(),
            }
        })?;
        if let Some(w) = loaded.warnings.first() {
            return Err(AppError::Config {
                file: config.ekf_yaml_name.clone(),
                reason: w.clone(),
            });
        }
        let estimator = Estimator::new(loaded.config).map_err(|e| AppError::Config {
            file: config.ekf_yaml_name.clone(),
            reason: e.to_string(),
        })?;
        let mut ids = Vec::with_capacity(4);
        for name in ["odom0", "pose0", "twist0", "imu0"] {
            ids.push(estimator.sensor_id(name).ok_or_else(|| AppError::Config {
                file: config.ekf_yaml_name.clone(),
                reason: format!("sensor `{name}` is not configured (the stack feeds odom0 = wheel odometry, pose0 = VIO pose, twist0 = VIO twist, imu0 = IMU)"),
            })?);
        }
        let ids = [ids[0], ids[1], ids[2], ids[3]];
        let ocp = config.ocp.clone();
        let solver = RiccatiSqp::new(&ocp).map_err(|e| AppError::setup("nmpc solver", e))?;
        let reference = Arc::new(Mutex::new(course_reference(
            &config.course,
            &ocp,
            config.speed,
            config.max_lateral_acceleration,
        )?));
        let controller = Controller::new(
            ocp,
            Box::new(solver),
            Box::new(Arc::clone(&reference)),
            &[0.0, 0.0],
            ControllerOptions {
                solve: config.solve,
            },
        )
        .map_err(|e| AppError::setup("nmpc controller", e))?;
        let (x0, y0, yaw0) = config.course.start_pose();
        Ok(Self {
            odometer,
            vio,
            estimator,
            ids,
            controller,
            reference,
            map_from_odom: Planar::new(x0, y0, yaw0),
            pending: VecDeque::with_capacity(16),
            config,
            timings: Timings::default(),
            counters: StackCounters::default(),
            last_encoder: None,
            frames: 0,
            observations: 0,
            progress: 0.0,
            finished: false,
            encoder_discontinuities: 0,
            latest_vio: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &StackConfig {
        &self.config
    }

    /// `map → odom`: the car's start pose.
    pub fn map_from_odom(&self) -> Planar {
        self.map_from_odom
    }

    /// Compute times so far.
    pub fn timings(&self) -> &Timings {
        &self.timings
    }

    /// Records compute time of a module run outside the stack (the renderer, say).
    pub fn timings_mut(&mut self) -> &mut Timings {
        &mut self.timings
    }

    /// Counters so far.
    pub fn counters(&self) -> StackCounters {
        self.counters
    }

    /// The VIO.
    pub fn vio(&self) -> &Vio<Camera, Camera> {
        &self.vio
    }

    /// The EKF.
    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    /// The NMPC controller.
    pub fn controller(&self) -> &Controller<KinematicBicycle> {
        &self.controller
    }

    /// Arc length of the reference's progress along the course, m.
    pub fn progress(&self) -> f64 {
        self.progress
    }

    /// Whether the reference has brought the car to the end of the course.
    pub fn finished(&self) -> bool {
        self.finished
    }

    /// Mean number of stereo observations per frame given to the filter.
    pub fn mean_features_per_frame(&self) -> f64 {
        self.observations as f64 / self.frames.max(1) as f64
    }

    /// Time of the last encoder sample the odometer accepted, s.
    pub fn last_encoder_time(&self) -> Option<f64> {
        self.last_encoder
    }

    fn count(&mut self, sensor: usize, result: ekf_fusion::Result<ekf_fusion::Report>) {
        match result {
            Ok(report) => {
                for part in [&report.pose, &report.twist, &report.acceleration]
                    .into_iter()
                    .flatten()
                {
                    match part {
                        ekf_fusion::PartResult::Processed(c) => match c.outcome {
                            ekf_fusion::Outcome::Fused { .. }
                            | ekf_fusion::Outcome::Initialised => self.counters.fused[sensor] += 1,
                            ekf_fusion::Outcome::Gated { .. } => self.counters.gated[sensor] += 1,
                            _ => {}
                        },
                        ekf_fusion::PartResult::Failed(_) => self.counters.ekf_parts_refused += 1,
                        ekf_fusion::PartResult::Absent => {}
                    }
                }
            }
            Err(_) => self.counters.ekf_refused += 1,
        }
    }

    /// One encoder reading: cumulative counts at `t` (s, host clock). After three refused
    /// readings in a row that are jumps, time going back or conflicting repeats, the odometer
    /// takes the latest as its new reference ([`StackCounters::encoder_resyncs`]).
    pub fn on_encoder(&mut self, sample: TickSample) {
        let start = Instant::now();
        let update = self.odometer.update(sample);
        self.timings.push(Module::WheelOdom, start);
        match update {
            Ok(Update::Integrated) => {
                self.last_encoder = Some(sample.t);
                let input = glue::wheel_odometry_for_ekf(&self.odometer.odometry());
                let start = Instant::now();
                let r = self.estimator.process(self.ids[ODOM0], sample.t, &input);
                self.timings.push(Module::Ekf, start);
                self.count(ODOM0, r);
            }
            Ok(Update::Reference) => self.last_encoder = Some(sample.t),
            Ok(Update::Duplicate) => {}
            Err(e) => {
                self.counters.encoder_refused += 1;
                // A count or clock discontinuity (a corrupted frame the checksum missed, the
                // board restarted) makes every later sample a jump from the old reference: after
                // three in a row, take the latest as the new reference. The travel across the
                // discontinuity is lost; a single bad frame is just dropped.
                let discontinuity = matches!(
                    e,
                    wheel_odom::OdometryError::ImplausibleJump { .. }
                        | wheel_odom::OdometryError::TimeWentBackwards { .. }
                        | wheel_odom::OdometryError::ConflictingRepeat { .. }
                );
                self.encoder_discontinuities = if discontinuity {
                    self.encoder_discontinuities + 1
                } else {
                    0
                };
                if self.encoder_discontinuities >= 3 && self.odometer.resync(sample).is_ok() {
                    self.encoder_discontinuities = 0;
                    self.counters.encoder_resyncs += 1;
                    self.last_encoder = Some(sample.t);
                }
                return;
            }
        }
        self.encoder_discontinuities = 0;
    }

    /// One IMU reading.
    pub fn on_imu(&mut self, s: &vehicle_hal::hardware::ImuSample) {
        let start = Instant::now();
        if self.vio.process_imu(&glue::imu_for_msckf(s)).is_err() {
            self.counters.imu_refused += 1;
        }
        self.timings.push(Module::Msckf, start);
        let data = glue::imu_for_ekf(s, self.config.gyro_variance, self.config.accel_variance);
        let start = Instant::now();
        let r = self
            .estimator
            .process(self.ids[IMU0], s.time.as_secs_f64(), &Input::Imu(data));
        self.timings.push(Module::Ekf, start);
        self.count(IMU0, r);
    }

    /// A stereo pair taken at `t`: the front end, then the filter. Call after the IMU has
    /// reached `t`.
    pub fn on_stereo(&mut self, t: f64, left: &GrayImage, right: &GrayImage) {
        let start = Instant::now();
        let frame = self.vio.track(t, left, right);
        self.timings.push(Module::FrontEnd, start);
        match frame {
            Ok(frame) => self.on_features(&frame),
            Err(_) => self.counters.frames_refused += 1,
        }
    }

    /// A frame of stereo features (from the front end, or straight from a simulator).
    pub fn on_features(&mut self, frame: &FeatureFrame) {
        self.frames += 1;
        self.observations += frame.observations.len() as u64;
        let start = Instant::now();
        let report = self.vio.update(frame);
        self.timings.push(Module::Msckf, start);
        match report {
            Ok(r) => {
                if r.zero_velocity {
                    self.counters.zero_velocity_updates += 1;
                }
                if r.filter.initialized && self.vio.filter().is_initialized() {
                    let f = self.vio.filter();
                    let p = PendingVio {
                        available_at: frame.stamp + self.config.vio_latency,
                        stamp: f.stamp(),
                        pose: glue::vio_pose_for_ekf(f, self.config.vio_pose_scale),
                        twist: glue::vio_twist_for_ekf(f, self.config.vio_twist_scale),
                    };
                    self.latest_vio = Some((p.stamp, p.pose, p.twist));
                    self.pending.push_back(p);
                }
            }
            Err(_) => self.counters.frames_refused += 1,
        }
    }

    /// Hands the EKF every VIO result whose latency has passed by `now`.
    pub fn poll(&mut self, now: f64) {
        while self.pending.front().is_some_and(|p| p.available_at <= now) {
            let Some(p) = self.pending.pop_front() else {
                break;
            };
            let start = Instant::now();
            let r = self
                .estimator
                .process(self.ids[POSE0], p.stamp, &Input::Pose(p.pose));
            self.count(POSE0, r);
            let r = self
                .estimator
                .process(self.ids[TWIST0], p.stamp, &Input::Twist(p.twist));
            self.count(TWIST0, r);
            self.timings.push(Module::Ekf, start);
        }
    }

    /// The fused estimate at `t` (odom frame), `None` before the EKF's first message.
    pub fn estimate(&self, t: f64) -> Option<Estimate> {
        self.estimator.predict_to(t).ok()
    }

    /// The fused pose at `t` in `map`, with the standard deviations of x, y (map axes) and
    /// heading.
    pub fn fused_pose(&self, t: f64) -> Option<(Planar, [f64; 3])> {
        self.estimate(t).map(|e| self.in_map(&e))
    }

    /// An estimate's pose in `map`, with the standard deviations of x, y (map axes) and heading.
    fn in_map(&self, e: &Estimate) -> (Planar, [f64; 3]) {
        let p = e.position();
        let rpy = e.orientation_rpy();
        let pose = self.map_from_odom.compose(&Planar::new(p.x, p.y, rpy.z));
        let c = e.pose_covariance();
        let xy = nalgebra::Matrix2::new(c[(0, 0)], c[(0, 1)], c[(1, 0)], c[(1, 1)]);
        let xy = self.map_from_odom.rotate_covariance(&xy);
        (
            pose,
            [
                xy[(0, 0)].max(0.0).sqrt(),
                xy[(1, 1)].max(0.0).sqrt(),
                c[(5, 5)].max(0.0).sqrt(),
            ],
        )
    }

    /// The latest VIO estimate as the EKF receives it (stamp s, pose in `vio_odom` = `odom`
    /// and body twist, with their inflated covariances), before its latency has passed.
    pub fn latest_vio(&self) -> Option<(f64, PoseData, TwistData)> {
        self.latest_vio
    }

    /// The wheel odometry as the EKF receives it (stamp of the last encoder sample, pose in
    /// `odom`, body twist), `None` before the first integrated sample.
    pub fn wheel_odometry(&self) -> Option<(f64, PoseData, TwistData)> {
        let o = self.odometer.odometry();
        match (self.last_encoder, glue::wheel_odometry_for_ekf(&o)) {
            (Some(_), Input::Odometry(p, t)) => Some((o.t, p, t)),
            _ => None,
        }
    }

    /// The wheel odometer's own pose in `map`.
    pub fn wheel_pose(&self) -> Planar {
        let p = self.odometer.pose();
        self.map_from_odom
            .compose(&Planar::new(p.x, p.y, self.odometer.yaw_unwrapped()))
    }

    /// The VIO's own pose in `map` (its world frame is `odom`), `None` before it initialised.
    pub fn vio_pose(&self) -> Option<Planar> {
        let f = self.vio.filter();
        if !f.is_initialized() {
            return None;
        }
        let p = f.position();
        Some(
            self.map_from_odom
                .compose(&Planar::new(p.x, p.y, glue::vio_yaw(f))),
        )
    }

    /// Whether the VIO has initialised.
    pub fn vio_ready(&self) -> bool {
        self.vio.filter().is_initialized()
    }

    /// The reference's current point, whether it dwells, whether it is finished, and the
    /// progress along it.
    fn reference_state(&self) -> Result<(nmpc::PathSample, bool, bool, f64), AppError> {
        let r = self.reference.lock().map_err(|_| AppError::Device {
            device: "nmpc reference".into(),
            reason: "the reference's lock is poisoned".into(),
        })?;
        Ok((
            r.reference_point(),
            r.is_dwelling(),
            r.is_finished(),
            r.progress(),
        ))
    }

    /// One NMPC step at `t` from the fused estimate.
    ///
    /// # Errors
    /// [`AppError::Device`] when there is no estimate yet or the controller refuses the state.
    ///
    /// When the EKF reports [`ekf_fusion::Health::Diverged`] (its estimate disagrees with its
    /// pose sensors or absurd innovations were fused) the NMPC is not asked: the car is braked
    /// to a stop with the wheels as they are, status `ekf-diverged`.
    pub fn control(&mut self, t: f64) -> Result<ControlOutput, AppError> {
        let estimate = self.estimate(t).ok_or_else(|| AppError::Device {
            device: "ekf".into(),
            reason: "no estimate yet".into(),
        })?;
        let (state, _) = self.in_map(&estimate);
        if estimate.health == ekf_fusion::Health::Diverged {
            self.counters.ekf_diverged_steps += 1;
            let (point, ..) = self.reference_state()?;
            return Ok(ControlOutput {
                command: DriveCommand::new(0.0, self.controller.last_input()[1], 1.0),
                status: "ekf-diverged",
                solve_time: 0.0,
                iterations: 0,
                reference: (point.x, point.y, point.psi, point.speed),
                state,
                stopped: true,
            });
        }
        let start = Instant::now();
        let command = self
            .controller
            .step(&[state.x, state.y, state.yaw], t)
            .map_err(|e| AppError::Device {
                device: "nmpc".into(),
                reason: e.to_string(),
            })?;
        self.timings.push(Module::Nmpc, start);
        if matches!(
            command.status,
            nmpc::CommandStatus::Fallback | nmpc::CommandStatus::Stopping
        ) {
            self.counters.nmpc_fallbacks += 1;
        }
        let u = command.input();
        let (point, dwelling, finished, progress) = self.reference_state()?;
        let stopped = dwelling || finished;
        // Hold the car with the brake where the reference stops it.
        let brake = if stopped && u[0] < 0.05 { 1.0 } else { 0.0 };
        self.progress = progress;
        self.finished = finished;
        Ok(ControlOutput {
            command: DriveCommand::new(u[0], u[1], brake),
            status: command.status.as_str(),
            solve_time: command.solve_time.as_secs_f64(),
            iterations: command.iterations,
            reference: (point.x, point.y, point.psi, point.speed),
            state,
            stopped,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::course::Course;
    use std::time::Duration;

    fn at_rest(stack: &mut Stack, from: f64, to: f64) {
        let mut t = from;
        while t < to {
            stack.on_encoder(TickSample::new(t, 0, 0));
            if ((t * 1000.0).round() as i64) % 10 == 0 {
                stack.on_imu(&vehicle_hal::hardware::ImuSample {
                    time: Duration::from_secs_f64(t),
                    angular_velocity: [0.0; 3],
                    linear_acceleration: [0.0, 0.0, 9.80665],
                });
            }
            t += 0.005;
        }
    }

    /// The shipped YAML without its physical limits and without the gyro's gate: the other
    /// sensors keep theirs, so it loads, but a gyro glitch reaches the filter.
    fn unguarded_gyro_yaml() -> String {
        let text = EKF_CAR_YAML;
        let cut = text.find("  # Physical limits").unwrap();
        text[..cut]
            .lines()
            .filter(|l| !l.starts_with("    imu0_twist_rejection_threshold"))
            .collect::<Vec<_>>()
            .join("\n")
    }

    fn stack(yaml: Option<String>) -> Stack {
        let course = Course::builtin();
        let mut config = crate::sim::default_stack_config(&course).unwrap();
        if let Some(y) = yaml {
            config.ekf_yaml = y;
        }
        let mut stack = Stack::new(config).unwrap();
        at_rest(&mut stack, 0.0, 1.0);
        let out = stack.control(1.0).unwrap();
        assert_ne!(out.status, "ekf-diverged");
        assert_eq!(stack.estimator().health(), ekf_fusion::Health::Healthy);
        stack
    }

    fn gyro(stack: &mut Stack, t: f64, yaw_rate: f64) {
        stack.on_imu(&vehicle_hal::hardware::ImuSample {
            time: Duration::from_secs_f64(t),
            angular_velocity: [0.0, 0.0, yaw_rate],
            linear_acceleration: [0.0, 0.0, 9.80665],
        });
    }

    /// A gyro glitch the configuration lets through is fused; its innovation is absurd, the EKF
    /// reports `Diverged`, and the car is braked instead of driven on the heading it left behind.
    #[test]
    fn a_diverged_estimate_brakes_the_car() {
        let mut stack = stack(Some(unguarded_gyro_yaml()));
        gyro(&mut stack, 1.002, 1000.0);
        at_rest(&mut stack, 1.005, 1.5);
        assert_eq!(
            stack.estimator().health(),
            ekf_fusion::Health::Diverged,
            "{:?}",
            stack.counters()
        );
        let out = stack.control(1.5).unwrap();
        assert_eq!(out.status, "ekf-diverged");
        assert_eq!(out.command.brake, 1.0);
        assert_eq!(out.command.speed, 0.0);
        assert_eq!(stack.counters().ekf_diverged_steps, 1);
    }

    /// An EKF configuration with no gate and no limit at all is refused at start.
    #[test]
    fn an_ungated_ekf_configuration_is_refused() {
        let text = EKF_CAR_YAML;
        let cut = text.find("  # Physical limits").unwrap();
        let ungated: String = text[..cut]
            .lines()
            .filter(|l| !l.contains("rejection_threshold"))
            .collect::<Vec<_>>()
            .join("\n");
        let mut config = crate::sim::default_stack_config(&Course::builtin()).unwrap();
        config.ekf_yaml = ungated;
        match Stack::new(config) {
            Err(AppError::Config { reason, .. }) => {
                assert!(
                    reason.contains("no sensor has a rejection threshold"),
                    "{reason}"
                )
            }
            other => panic!("{other:?}"),
        }
    }

    /// With the shipped YAML a gyro glitch under the IMU's physical limit is gated, and an
    /// encoder frame 20 000 counts out (the counts carry on from there) is refused until the
    /// odometer takes a new reference; the estimate does not move and the car drives on.
    #[test]
    fn the_shipped_configuration_keeps_glitches_out() {
        let mut stack = stack(None);
        let before = stack.estimate(1.0).unwrap();
        gyro(&mut stack, 1.002, 30.0);
        let mut t = 1.005;
        while t < 1.5 {
            stack.on_encoder(TickSample::new(t, 20_000, 20_000));
            if ((t * 1000.0).round() as i64) % 10 == 0 {
                gyro(&mut stack, t, 0.0);
            }
            t += 0.005;
        }
        let c = stack.counters();
        assert_eq!(c.gated[IMU0], 1, "{c:?}");
        assert_eq!(c.encoder_resyncs, 1, "{c:?}");
        assert_eq!(c.encoder_refused, 3, "{c:?}");
        assert_ne!(stack.estimator().health(), ekf_fusion::Health::Diverged);
        let after = stack.estimate(1.5).unwrap();
        let moved = (after.position() - before.position()).norm();
        assert!(moved < 0.01, "moved {moved} m");
        let turned = (after.orientation_rpy().z - before.orientation_rpy().z).abs();
        assert!(turned < 0.01, "turned {turned} rad");
        assert_ne!(stack.control(1.5).unwrap().status, "ekf-diverged");
    }
}
