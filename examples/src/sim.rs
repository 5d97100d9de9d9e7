//! The simulated world of `full-stack-sim`: the paper's car in a rendered car park, its
//! sensors, its PCU and CAN devices, the faults — and the closed loop around the [`Stack`].
//!
//! Everything runs in one thread on one simulated clock, in 5 ms ticks:
//!
//! ```text
//! Stack ─ DriveCommand ─► PcuDriver ══ memory link ══► PcuEmulator ─ CAN (memory bus) ─► simulated ASM / brake / EPS ─► SimulatedVehicle
//!   ▲  ▲  ▲                (host)        (bytes)          (PCU)                                                        │
//!   │  │  └── EncoderBoard ◄══ memory link ══ EncoderBoardEmulator ◄── quantised counts (200 Hz) ─────────────────────┤
//!   │  └───── IMU samples (Ellipse2-N noise, 100 Hz) ◄─────────────────────────────────────────────────────────────────┤
//!   └──────── stereo images rendered along the true camera pose, or the scene's landmarks projected (20 Hz) ◄─────────┘
//! ```

use std::time::Instant;

use image::GrayImage;
use msckf::FeatureFrame;
use msckf::sim::{
    CorridorConfig, ObserverConfig, RenderConfig, Scene, StereoObserver, StereoRenderer,
};
use nalgebra::{Isometry3, Vector2, Vector3};
use vehicle_hal::clock::{Clock, ManualClock, to_duration};
use vehicle_hal::command::DriveCommand;
use vehicle_hal::driver::{
    CanDevices, CanDevicesConfig, EncoderBoard, EncoderBoardConfig, LinkState, PcuConfig, PcuDriver,
};
use vehicle_hal::emulator::{EncoderBoardEmulator, PcuEmulator, PcuEmulatorConfig};
use vehicle_hal::hardware::{Actuators, WheelEncoders};
use vehicle_hal::memory_can::{MemoryCanBus, MemoryCanPort};
use vehicle_hal::memory_link::{LinkEnd, MemoryConnector, MemoryLink};
use vehicle_hal::protocol::can_map::CanMap;
use vehicle_hal::protocol::pcu::{Mode, StatusFlags};
use vehicle_hal::sim::{
    EncoderErrors, ImuNoise, SimulatedCanDevices, SimulatedVehicle, SimulatedVehicleConfig,
};
use wheel_odom::TickSample;

use crate::AppError;
use crate::car;
use crate::course::Course;
use crate::faults::{Fault, FaultSchedule};
use crate::glue::{Planar, wrap};
use crate::record::{self, FaultReport, Row, RunRecord, Summary};
use crate::stack::{Camera, Stack, StackConfig};

/// The simulation's tick, s: the encoder board's period.
pub const TICK: f64 = 0.005;
/// Ticks per control step (10 Hz).
const CONTROL_TICKS: u64 = 20;
/// Ticks per camera frame (20 Hz).
const CAMERA_TICKS: u64 = 10;

/// How the camera is simulated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VisionMode {
    /// Stereo images rendered along the true camera poses; msckf's real front end runs on them.
    Images,
    /// The scene's landmarks projected with pixel noise and track losses, straight into the
    /// filter (no images): the fast mode.
    Features,
}

impl VisionMode {
    /// `images` or `features`.
    pub fn as_str(self) -> &'static str {
        match self {
            VisionMode::Images => "images",
            VisionMode::Features => "features",
        }
    }
}

/// Everything a run is set up with.
#[derive(Debug, Clone)]
pub struct SimOptions {
    /// The course (`map` frame).
    pub course: Course,
    /// Seed of every random stream (IMU, encoders, scene, textures, pixel noise).
    pub seed: u64,
    /// Longest simulated time, s (`None`: until the car has stopped at the course's end).
    pub duration: Option<f64>,
    /// How the camera is simulated.
    pub vision: VisionMode,
    /// Faults to inject.
    pub faults: Vec<Fault>,
    /// The stack's configuration (the course in it is replaced by `course`).
    pub stack: StackConfig,
    /// Time at rest before the car engages (the VIO initialises from still IMU data), s.
    pub start_delay: f64,
    /// Write the run as a ROS 2 bag here (see [`crate::rosbag`]).
    pub bag: Option<std::path::PathBuf>,
    /// Put the camera images in the bag (images mode only; they are large).
    pub bag_images: bool,
}

impl SimOptions {
    /// The default run on `course`: features or images, the shipped EKF and NMPC settings.
    ///
    /// # Errors
    /// [`AppError::Setup`] if a crate refuses its built-in configuration.
    pub fn new(course: Course, seed: u64, vision: VisionMode) -> Result<Self, AppError> {
        Ok(Self {
            stack: default_stack_config(&course)?,
            course,
            seed,
            duration: None,
            vision,
            faults: Vec::new(),
            start_delay: 2.0,
            bag: None,
            bag_images: false,
        })
    }
}

/// Factor on the MSCKF's bias random walks over the Ellipse2-N's datasheet (see
/// [`default_stack_config`]).
pub const BIAS_WALK_SCALE: f64 = 30.0;

/// The stack's configuration for the simulated car.
///
/// # Errors
/// [`AppError::Setup`] if a crate refuses its built-in configuration.
pub fn default_stack_config(course: &Course) -> Result<StackConfig, AppError> {
    let params = car::vehicle_params();
    let geometry = car::odometer_geometry(&params).map_err(|e| AppError::setup("wheel-odom", e))?;
    let odometer = wheel_odom::OdometerConfig {
        geometry,
        // Each wheel's travel: 2 mm/√m random error (what the simulator draws), and a scale
        // uncertainty of 0.2 % (the radius calibration).
        error_model: wheel_odom::ErrorModel::try_from(wheel_odom::ErrorModelParams {
            left_variance_per_metre: 4e-6,
            right_variance_per_metre: 4e-6,
            left_scale_std: 2e-3,
            right_scale_std: 2e-3,
            lateral_velocity_std: 0.01,
        })
        .map_err(|e| AppError::setup("wheel-odom", e))?,
        velocity_window: 0.25,
        ..wheel_odom::OdometerConfig::default()
    };
    let cameras = msckf::sim::zed_vga_cameras().map_err(|e| AppError::setup("msckf camera", e))?;
    let mut filter =
        msckf::MsckfConfig::ground_vehicle(car::camera_mount(), car::stereo_extrinsics());
    // The datasheet's bias drift (8 °/h, 20 µg over τ = 100 s) is what a healthy IMU does, and
    // the filter is consistent with it; but a filter that believes it cannot follow a bias that
    // steps (a knock, a temperature jump): its visual updates then fight the gyro and get gated.
    // The stack lets the biases walk 30× faster — measured on the default course (features
    // mode, seeds 1–3): 0.02–0.04 % RMSE when healthy; after a 0.01 rad/s gyro and 0.05 m/s²
    // accelerometer step 0.33 % at the end of a 50 s run instead of 4 % at 1×.
    filter.noise.gyro_random_walk *= BIAS_WALK_SCALE;
    filter.noise.accel_random_walk *= BIAS_WALK_SCALE;
    let noise = ImuNoise::ellipse2_n();
    let rate = 100.0f64;
    let gyro_sd = noise.gyro_noise_density[2] * rate.sqrt() + noise.gyro_bias_instability;
    let accel_sd = noise.accel_noise_density[0] * rate.sqrt() + noise.accel_bias_instability;
    Ok(StackConfig {
        course: course.clone(),
        ekf_yaml: crate::stack::EKF_CAR_YAML.to_string(),
        ekf_yaml_name: "examples/config/ekf_car.yaml".into(),
        odometer,
        cameras,
        filter,
        frontend: msckf::FrontEndConfig::default(),
        vio_latency: 0.05,
        vio_pose_scale: 10.0,
        vio_twist_scale: 4.0,
        gyro_variance: gyro_sd * gyro_sd,
        accel_variance: accel_sd * accel_sd,
        ocp: nmpc::paper_preset(),
        solve: nmpc::SolveOptions {
            tol: 1e-6,
            max_iter: 20,
            time_limit: Some(0.05),
            ..nmpc::SolveOptions::default()
        },
        speed: 1.0,
        max_lateral_acceleration: 0.5,
    })
}

/// The car park around a course, in `map` (floor at the axle height below `base_link`'s
/// start, z = −0.27 m).
///
/// # Errors
/// [`AppError::Setup`] if msckf refuses the course.
pub fn scene_for(course: &Course, seed: u64) -> Result<Scene, AppError> {
    let path: Vec<Vector2<f64>> = course
        .waypoints
        .iter()
        .map(|p| Vector2::new(p[0], p[1]))
        .collect();
    let config = CorridorConfig {
        floor_z: -car::AXLE_HEIGHT,
        ceiling_z: Some(2.8 - car::AXLE_HEIGHT),
        ..CorridorConfig::default()
    };
    Scene::around_path(&path, &config, seed).map_err(|e| AppError::setup("msckf scene", e))
}

/// `T_map_base` of a planar pose (z = 0 at the axle).
/// The plant: the car, its PCU and CAN devices, the encoder board, over in-memory links.
struct Plant {
    clock: ManualClock,
    car: SimulatedVehicle,
    devices: SimulatedCanDevices<MemoryCanPort>,
    emulator: PcuEmulator<LinkEnd, MemoryCanPort, ManualClock>,
    pcu: PcuDriver<MemoryConnector, ManualClock>,
    board: EncoderBoardEmulator<LinkEnd>,
    encoders: EncoderBoard<MemoryConnector, ManualClock>,
    base_errors: EncoderErrors,
}

impl Plant {
    fn new(seed: u64) -> Result<Self, AppError> {
        let clock = ManualClock::new();
        let pcu_link = MemoryLink::new();
        let bus = MemoryCanBus::default();
        let pcu_can = CanDevices::new(bus.port(), CanDevicesConfig::default())
            .map_err(|e| AppError::setup("vehicle-hal CAN devices", e))?;
        let emulator = PcuEmulator::new(
            pcu_link.device_end(),
            pcu_can,
            clock.clone(),
            PcuEmulatorConfig::default(),
        );
        let devices = SimulatedCanDevices::new(bus.port(), CanMap::default())
            .map_err(|e| AppError::setup("vehicle-hal simulated devices", e))?;
        let base_errors = car::encoder_errors();
        let config = SimulatedVehicleConfig {
            seed,
            encoder: base_errors,
            imu: ImuNoise::ellipse2_n(),
            ..SimulatedVehicleConfig::default()
        };
        let car = SimulatedVehicle::new(car::vehicle_params(), config)
            .map_err(|e| AppError::setup("vehicle-hal simulated vehicle", e))?;
        let pcu = PcuDriver::new(pcu_link.connector(), clock.clone(), PcuConfig::default())
            .map_err(|e| AppError::setup("vehicle-hal PCU driver", e))?;
        let encoder_link = MemoryLink::new();
        let board = EncoderBoardEmulator::new(encoder_link.device_end());
        let encoders = EncoderBoard::new(
            encoder_link.connector(),
            clock.clone(),
            EncoderBoardConfig::default(),
        );
        Ok(Self {
            clock,
            car,
            devices,
            emulator,
            pcu,
            board,
            encoders,
            base_errors,
        })
    }

    fn now(&self) -> f64 {
        self.clock.now()
    }

    /// Applies the faults active at `t` to the car.
    fn apply_faults(&mut self, faults: &FaultSchedule, t: f64) -> Result<(), AppError> {
        let refused = |e: vehicle_hal::sim::SimulatedVehicleError| AppError::Device {
            device: "simulated vehicle".into(),
            reason: format!("fault refused: {e}"),
        };
        let (kl, kr) = faults.slip_factors(t);
        let e = self.base_errors;
        self.car
            .set_encoder_errors(EncoderErrors {
                slip_left: (1.0 + e.slip_left) * kl - 1.0,
                slip_right: (1.0 + e.slip_right) * kr - 1.0,
                distance_noise: e.distance_noise,
            })
            .map_err(refused)?;
        let (gz, ax) = faults.imu_bias_step(t);
        self.car
            .set_imu_bias_offset(Vector3::new(0.0, 0.0, gz), Vector3::new(ax, 0.0, 0.0))
            .map_err(refused)?;
        self.car.set_encoder_dropout(faults.encoder_dropout(t));
        Ok(())
    }

    /// The PCU side of one tick at the current time: the emulator reads the host's frames and
    /// drives the CAN bus, the devices apply the set-points.
    fn pcu_side(&mut self) -> Result<(), AppError> {
        let now = self.clock.now();
        self.emulator.poll().map_err(|e| AppError::Device {
            device: "PCU emulator".into(),
            reason: e.to_string(),
        })?;
        self.devices.poll(now, &mut self.car);
        Ok(())
    }

    /// Advances the car by one tick and the clock with it.
    fn step(&mut self) -> Result<(), AppError> {
        self.car.step(TICK).map_err(|e| AppError::Device {
            device: "simulated vehicle".into(),
            reason: e.to_string(),
        })?;
        self.clock.set(to_duration(self.car.state().stamp));
        Ok(())
    }

    /// The encoder board's frame of this tick, through its link, as the host driver reads it.
    fn encoder_sample(&mut self) -> Option<TickSample> {
        let counts = self.car.read_counts().ok().flatten()?;
        let us = u32::try_from(to_duration(counts.board_stamp).as_micros() % (1u128 << 32)).ok()?;
        self.board
            .send(us, counts.left as i32, counts.right as i32)
            .ok()?;
        self.encoders.poll();
        let s = self.encoders.read_counts().ok().flatten()?;
        Some(TickSample::new(s.board_stamp, s.left, s.right))
    }
}

/// What the run has seen of a command gap.
#[derive(Debug, Clone, Copy, Default)]
struct GapWatch {
    last_command: Option<f64>,
    braking_at: Option<f64>,
    /// Time from the last command before the (first) gap to the brake set-point, s.
    latency: Option<f64>,
    tripped_seen: bool,
    reengaged_at: Option<f64>,
}

/// Phase of the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// At rest, waiting for the link and the VIO.
    Starting,
    /// Engaged, following the course.
    Driving,
    /// At the end of the course, stopped.
    Done,
}

/// Runs the closed loop. `progress(t, fraction)` is called about ten times per simulated
/// second.
///
/// # Errors
/// [`AppError`] when a component cannot be set up or a device fails in a way the stack cannot
/// handle.
pub fn run(
    options: &SimOptions,
    progress: &mut dyn FnMut(f64, f64),
) -> Result<RunRecord, AppError> {
    let wall = Instant::now();
    let course = &options.course;
    let faults = FaultSchedule::new(options.faults.clone());
    let mut stack_config = options.stack.clone();
    stack_config.course = course.clone();
    let mut stack = Stack::new(stack_config)?;
    let map_from_odom = stack.map_from_odom();
    let mut plant = Plant::new(options.seed)?;
    let scene = scene_for(course, options.seed)?;
    let (cam0, cam1, t_c1_c0) = options.stack.cameras;
    let (w, h) = msckf::CameraModel::resolution(&cam0);
    let mut vision = Vision::new(
        options.vision,
        &scene,
        cam0,
        cam1,
        t_c1_c0,
        options.seed,
        w,
        h,
    )?;
    let mount = car::camera_mount();
    let mut bag = match &options.bag {
        Some(p) => Some(crate::rosbag::RunBag::create(
            p,
            &stack,
            options.bag_images,
        )?),
        None => None,
    };

    let (v_max, steering_max, rate_max) = (1.0, 0.6, 0.42);
    let limit = options
        .duration
        .unwrap_or(options.start_delay + 3.0 * course.length() / 0.5 + 60.0);
    let n_ticks = (limit / TICK).round() as u64;
    let mut rows: Vec<Row> = Vec::with_capacity((limit * 10.0) as usize + 16);
    let mut phase = Phase::Starting;
    let mut gap = GapWatch::default();
    let mut render_times = Vec::with_capacity((limit * 20.0) as usize + 16);
    let mut plant_times = Vec::with_capacity(n_ticks as usize + 16);
    let mut stopped_since: Option<f64> = None;
    let mut ekf_outputs = 0u64;
    let mut last_estimate_stamp = f64::NEG_INFINITY;

    for k in 0..n_ticks {
        let t = k as f64 * TICK;
        let plant_start = Instant::now();
        plant.apply_faults(&faults, t)?;
        let link = plant.pcu.poll();
        plant_times.push(plant_start.elapsed().as_secs_f64());

        // Control at 10 Hz.
        if k % CONTROL_TICKS == 0 {
            let mut sent = (f64::NAN, f64::NAN, f64::NAN);
            let mut output = None;
            match phase {
                Phase::Starting => {
                    // Engage once the link is up and the VIO has initialised from the still
                    // start (or, without VIO, 5 s later); the first control step follows.
                    let waited = t >= options.start_delay && stack.vio_ready();
                    if link == LinkState::Up && (waited || t >= options.start_delay + 5.0) {
                        phase = Phase::Driving;
                    }
                }
                Phase::Driving => {
                    let out = stack.control(t)?;
                    let status = plant.pcu.status();
                    let autonomous = status.is_some_and(|s| s.mode == Mode::Autonomous);
                    if let Some(s) = status
                        && s.flags.contains(StatusFlags::WATCHDOG_TRIPPED)
                    {
                        gap.tripped_seen = true;
                    }
                    if faults.command_gap(t) {
                        // The host withholds its drive commands (heartbeats go on).
                    } else {
                        if !autonomous {
                            // Before the first status, and after a watchdog trip: engage, then
                            // drive at once (the PCU acts on its frames in order, and its
                            // watchdog starts at the engage).
                            if plant.pcu.engage().is_ok()
                                && gap.tripped_seen
                                && gap.reengaged_at.is_none()
                                && gap.last_command.is_some()
                            {
                                gap.reengaged_at = Some(t);
                            }
                        }
                        if let Ok(c) = plant.pcu.drive(out.command) {
                            sent = (c.speed, c.steering_angle, c.brake);
                            gap.last_command = Some(t);
                        }
                    }
                    if out.stopped && plant.car.state().speed.abs() < 0.01 {
                        stopped_since.get_or_insert(t);
                    } else {
                        stopped_since = None;
                    }
                    // The course is done when the reference has stopped the car at its end.
                    let at_end = stack.finished();
                    if at_end && stopped_since.is_some_and(|s| t - s >= 1.0) {
                        let _ = plant.pcu.drive(DriveCommand::STOP);
                        let _ = plant.pcu.disengage();
                        phase = Phase::Done;
                    }
                    output = Some(out);
                }
                Phase::Done => {}
            }
            rows.push(make_row(
                t,
                &plant,
                &stack,
                map_from_odom,
                output.as_ref(),
                sent,
                course,
            ));
            if let Some(b) = bag.as_mut() {
                let s = plant.car.state();
                let truth = map_from_odom.compose(&Planar::new(s.x, s.y, s.yaw));
                b.on_truth(t, &truth, s.speed)?;
                b.on_control(t, &stack, output.as_ref(), sent, plant.pcu.status())?;
            }
            progress(t, (k as f64 / n_ticks as f64).min(1.0));
            if phase == Phase::Done {
                break;
            }
        }

        // The PCU, the CAN devices and the car.
        let plant_start = Instant::now();
        plant.pcu_side()?;
        if gap.last_command.is_some() && faults.command_gap(t) && gap.braking_at.is_none() {
            let sp = plant.car.setpoints();
            if !sp.enable && sp.brake >= 0.99 {
                gap.braking_at = Some(t);
                gap.latency = gap.last_command.map(|c| t - c);
            }
        }
        plant.step()?;
        let t1 = plant.now();
        // Sensors: the encoder board's frame, the IMU's samples.
        let encoder = plant.encoder_sample();
        plant_times.push(plant_start.elapsed().as_secs_f64());
        if let Some(s) = encoder {
            stack.on_encoder(s);
        }
        while let Ok(Some(s)) = vehicle_hal::hardware::Imu::read_imu(&mut plant.car) {
            stack.on_imu(&s);
            if let Some(b) = bag.as_mut() {
                let c = stack.config();
                b.on_imu(&s, c.gyro_variance, c.accel_variance)?;
            }
        }
        // The camera at 20 Hz, at the IMU's sample times.
        if (k + 1) % CAMERA_TICKS == 0 {
            let truth = map_from_odom.compose(&Planar::new(
                plant.car.state().x,
                plant.car.state().y,
                plant.car.state().yaw,
            ));
            let t_map_cam0 = truth.isometry() * mount;
            let dark = faults.vio_dark(t1);
            vision.frame(&mut stack, &scene, &t_map_cam0, t1, dark, &mut render_times)?;
            if let (Some(b), Vision::Images { left, right, .. }) = (bag.as_mut(), &vision) {
                b.on_images(t1, left, right)?;
            }
        }
        stack.poll(t1);
        if let Some(b) = bag.as_mut() {
            b.on_tick(t1, &stack)?;
        }
        if let Some(e) = stack.estimator().time()
            && e > last_estimate_stamp
        {
            last_estimate_stamp = e;
            ekf_outputs += 1;
        }
    }

    if let Some(b) = bag {
        b.finish()?;
    }
    let wall_time = wall.elapsed().as_secs_f64();
    let completed = phase == Phase::Done;
    let summary = summarise(SummaryInputs {
        rows: &rows,
        course,
        faults: faults.faults(),
        gap,
        stack: &stack,
        render_times: &render_times,
        plant_times: &plant_times,
        wall_time,
        completed,
        vision: options.vision,
        seed: options.seed,
        ekf_outputs,
        limits: (v_max, steering_max, rate_max),
        features_per_frame: vision.features_per_frame(),
    });
    Ok(RunRecord {
        reference: course.waypoints.clone(),
        walls: scene
            .footprints()
            .iter()
            .map(|s| [(s.a.x, s.a.y), (s.b.x, s.b.y)])
            .collect(),
        faults: faults.faults().to_vec(),
        timings: stack.timings().clone(),
        counters: stack.counters(),
        rows,
        summary,
    })
}

/// The PCU's mode as `log.csv` and the bag's diagnostics name it.
pub fn pcu_mode_name(mode: Mode) -> &'static str {
    match mode {
        Mode::Standby => "standby",
        Mode::Autonomous => "autonomous",
        Mode::EmergencyStop => "emergency_stop",
        Mode::RemoteOverride => "remote_override",
    }
}

fn make_row(
    t: f64,
    plant: &Plant,
    stack: &Stack,
    map_from_odom: Planar,
    output: Option<&crate::stack::ControlOutput>,
    sent: (f64, f64, f64),
    course: &Course,
) -> Row {
    let s = plant.car.state();
    let truth = map_from_odom.compose(&Planar::new(s.x, s.y, s.yaw));
    let nan = Planar::new(f64::NAN, f64::NAN, f64::NAN);
    let (fused, sigma) = stack.fused_pose(t).unwrap_or((nan, [f64::NAN; 3]));
    let status = plant.pcu.status();
    Row {
        t,
        truth,
        true_speed: s.speed,
        true_steering: s.steering_angle,
        fused,
        fused_sigma: sigma,
        wheel: stack.wheel_pose(),
        vio: stack.vio_pose().unwrap_or(nan),
        reference: output.map_or((f64::NAN, f64::NAN, f64::NAN, f64::NAN), |o| o.reference),
        command: sent,
        pcu_mode: status.map_or("none", |s| pcu_mode_name(s.mode)),
        pcu_flags: status.map_or(0, |s| s.flags.0),
        solver_status: output.map_or("idle", |o| o.status),
        solve_ms: output.map_or(f64::NAN, |o| 1e3 * o.solve_time),
        tracking_error: course.lateral_offset(truth.x, truth.y),
    }
}

/// The camera: rendered images or projected landmarks.
enum Vision {
    Images {
        renderer: Box<StereoRenderer<Camera, Camera>>,
        left: GrayImage,
        right: GrayImage,
        index: u64,
    },
    Features {
        observer: Box<StereoObserver<Camera, Camera>>,
        frames: u64,
        observations: u64,
    },
}

impl Vision {
    #[allow(clippy::too_many_arguments)]
    fn new(
        mode: VisionMode,
        scene: &Scene,
        cam0: Camera,
        cam1: Camera,
        t_c1_c0: Isometry3<f64>,
        seed: u64,
        w: u32,
        h: u32,
    ) -> Result<Self, AppError> {
        Ok(match mode {
            VisionMode::Images => Vision::Images {
                renderer: Box::new(
                    StereoRenderer::new(
                        cam0,
                        cam1,
                        t_c1_c0,
                        RenderConfig {
                            seed,
                            ..RenderConfig::default()
                        },
                    )
                    .map_err(|e| AppError::setup("msckf renderer", e))?,
                ),
                left: GrayImage::new(w, h),
                right: GrayImage::new(w, h),
                index: 0,
            },
            VisionMode::Features => {
                let landmarks = scene
                    .sample_landmarks(0.5, seed ^ 0x5eed)
                    .map_err(|e| AppError::setup("msckf scene landmarks", e))?;
                // What msckf's KLT does on rendered images: sub-pixel tracks (its median error
                // on the OpenCV fixtures is 0.19 px; 0.5 px here) that last while the feature is
                // in view (capped at 1.5 s); the filter keeps assuming 1.2 px.
                let config = ObserverConfig {
                    seed,
                    pixel_sigma: 0.5,
                    max_track_length: 30,
                    ..ObserverConfig::default()
                };
                Vision::Features {
                    observer: Box::new(
                        StereoObserver::new(cam0, cam1, t_c1_c0, landmarks, config)
                            .map_err(|e| AppError::setup("msckf observer", e))?,
                    ),
                    frames: 0,
                    observations: 0,
                }
            }
        })
    }

    fn frame(
        &mut self,
        stack: &mut Stack,
        scene: &Scene,
        t_map_cam0: &Isometry3<f64>,
        t: f64,
        dark: bool,
        render_times: &mut Vec<f64>,
    ) -> Result<(), AppError> {
        match self {
            Vision::Images {
                renderer,
                left,
                right,
                index,
            } => {
                let start = Instant::now();
                if dark {
                    left.fill(0);
                    right.fill(0);
                } else {
                    renderer
                        .render(scene, t_map_cam0, *index, left, right)
                        .map_err(|e| AppError::Device {
                            device: "renderer".into(),
                            reason: e.to_string(),
                        })?;
                }
                render_times.push(start.elapsed().as_secs_f64());
                *index += 1;
                stack.on_stereo(t, left, right);
            }
            Vision::Features {
                observer,
                frames,
                observations,
            } => {
                let start = Instant::now();
                let frame = if dark {
                    FeatureFrame {
                        stamp: t,
                        observations: Vec::new(),
                    }
                } else {
                    observer
                        .observe(t_map_cam0, t, Some(scene))
                        .map_err(|e| AppError::Device {
                            device: "observer".into(),
                            reason: e.to_string(),
                        })?
                };
                render_times.push(start.elapsed().as_secs_f64());
                *frames += 1;
                *observations += frame.observations.len() as u64;
                stack.on_features(&frame);
            }
        }
        Ok(())
    }

    fn features_per_frame(&self) -> f64 {
        match self {
            Vision::Images { .. } => f64::NAN,
            Vision::Features {
                frames,
                observations,
                ..
            } => *observations as f64 / (*frames).max(1) as f64,
        }
    }
}

struct SummaryInputs<'a> {
    rows: &'a [Row],
    course: &'a Course,
    faults: &'a [Fault],
    gap: GapWatch,
    stack: &'a Stack,
    render_times: &'a [f64],
    plant_times: &'a [f64],
    wall_time: f64,
    completed: bool,
    vision: VisionMode,
    seed: u64,
    ekf_outputs: u64,
    limits: (f64, f64, f64),
    features_per_frame: f64,
}

fn summarise(i: SummaryInputs<'_>) -> Summary {
    let rows = i.rows;
    let distance = record::distance_driven(rows);
    let pct = |m: f64| {
        if distance > 0.0 {
            100.0 * m / distance
        } else {
            f64::NAN
        }
    };
    let last = rows.last();
    let deg = 180.0 / std::f64::consts::PI;
    let driving: Vec<&Row> = rows.iter().filter(|r| r.solver_status != "idle").collect();
    let tracking_rmse = record::rms(driving.iter().map(|r| r.tracking_error));
    let tracking_max = driving
        .iter()
        .map(|r| r.tracking_error.abs())
        .fold(0.0, f64::max);
    let tracking_mean = if driving.is_empty() {
        f64::NAN
    } else {
        driving.iter().map(|r| r.tracking_error).sum::<f64>() / driving.len() as f64
    };
    let loc_rmse = record::rms(rows.iter().map(Row::fused_error));
    let loc_final = last.map_or(f64::NAN, Row::fused_error);
    let wheel_rmse = record::rms(rows.iter().map(Row::wheel_error));
    let vio_rmse = record::rms(rows.iter().map(Row::vio_error));
    let (in_bounds, max_rate) =
        record::commands_in_bounds(rows, (0.0, i.limits.0), i.limits.1, i.limits.2);
    let sim_time = last.map_or(0.0, |r| r.t);
    let render_name = match i.vision {
        VisionMode::Images => "render",
        VisionMode::Features => "observe",
    };
    let timing = record::timing_summary(
        i.stack.timings(),
        &[
            (render_name, i.render_times),
            ("plant_and_hal", i.plant_times),
        ],
    );
    let heading =
        |f: &dyn Fn(&Row) -> f64| record::rms(rows.iter().map(|r| deg * wrap(f(r) - r.truth.yaw)));
    let faults = i
        .faults
        .iter()
        .map(|f| fault_report(f, rows, i.gap, distance, tracking_rmse))
        .collect();
    Summary {
        distance_m: distance,
        tracking_rmse_m: tracking_rmse,
        tracking_max_m: tracking_max,
        tracking_lateral_mean_m: tracking_mean,
        localisation_rmse_m: loc_rmse,
        localisation_final_m: loc_final,
        localisation_rmse_pct: pct(loc_rmse),
        localisation_final_pct: pct(loc_final),
        heading_rmse_deg: heading(&|r| r.fused.yaw),
        heading_final_deg: last.map_or(f64::NAN, |r| deg * wrap(r.fused.yaw - r.truth.yaw)),
        wheel_only_rmse_m: wheel_rmse,
        wheel_only_final_m: last.map_or(f64::NAN, Row::wheel_error),
        wheel_only_rmse_pct: pct(wheel_rmse),
        wheel_only_heading_rmse_deg: heading(&|r| r.wheel.yaw),
        vio_only_rmse_m: vio_rmse,
        vio_only_final_m: last.map_or(f64::NAN, Row::vio_error),
        vio_only_rmse_pct: pct(vio_rmse),
        vio_only_heading_rmse_deg: heading(&|r| r.vio.yaw),
        sim_time_s: sim_time,
        wall_time_s: i.wall_time,
        realtime_factor: if i.wall_time > 0.0 {
            sim_time / i.wall_time
        } else {
            f64::NAN
        },
        commands_in_bounds: in_bounds,
        max_command_steering_rate: max_rate,
        completed: i.completed,
        vision: i.vision.as_str().into(),
        seed: i.seed,
        course_length_m: i.course.length(),
        ekf_output_hz: if sim_time > 0.0 {
            i.ekf_outputs as f64 / sim_time
        } else {
            f64::NAN
        },
        features_per_frame: if i.features_per_frame.is_finite() {
            i.features_per_frame
        } else {
            i.stack.mean_features_per_frame()
        },
        timing,
        counters: i.stack.counters().into(),
        faults,
    }
}

/// How the stack handled one fault, judged against the issue's goals.
fn fault_report(
    f: &Fault,
    rows: &[Row],
    gap: GapWatch,
    distance: f64,
    tracking_rmse: f64,
) -> FaultReport {
    let (a, b) = f.window();
    let at = |t: f64| {
        rows.iter()
            .min_by(|x, y| (x.t - t).abs().total_cmp(&(y.t - t).abs()))
    };
    let after: Vec<&Row> = rows.iter().filter(|r| r.t >= a).collect();
    let max_fused_after = after.iter().map(|r| r.fused_error()).fold(0.0, f64::max);
    let (outcome, handled) = match *f {
        Fault::VioOutage { .. } => {
            let e0 = at(a).map_or(f64::NAN, Row::fused_error);
            let e1 = at(b).map_or(f64::NAN, Row::fused_error);
            (
                format!(
                    "fused error {e0:.3} m at its start, {e1:.3} m at its end (wheels and gyro carried the estimate); tracking RMSE over the run {tracking_rmse:.3} m (goal ≤ 0.3 m)"
                ),
                tracking_rmse <= 0.3,
            )
        }
        Fault::WheelSlip { .. } => {
            let end = b + 2.0;
            let r = at(end);
            let fused = r.map_or(f64::NAN, Row::fused_error);
            let wheel = r.map_or(f64::NAN, Row::wheel_error);
            (
                format!(
                    "2 s after it: fused error {fused:.3} m, wheel odometry alone {wheel:.3} m (goal: fused below wheels)"
                ),
                fused < wheel,
            )
        }
        Fault::ImuBiasStep { .. } => {
            let bound = (0.02 * distance).max(0.5);
            (
                format!(
                    "largest fused error after the step {max_fused_after:.3} m (no divergence: bound {bound:.2} m)"
                ),
                max_fused_after <= bound,
            )
        }
        Fault::EncoderDropout { .. } => {
            let e1 = at(b + 2.0).map_or(f64::NAN, Row::fused_error);
            (
                format!(
                    "fused error 2 s after the board came back {e1:.3} m (VIO and gyro carried the estimate)"
                ),
                e1.is_finite() && e1 <= (0.02 * distance).max(0.5),
            )
        }
        Fault::CommandGap { .. } => {
            let latency = gap.latency;
            let moved_after = rows
                .iter()
                .any(|r| r.t > b && r.command.0.is_finite() && r.true_speed > 0.1);
            match latency {
                Some(l) => (
                    format!(
                        "braking {:.0} ms after the last command (watchdog 200 ms + one 10 ms CAN cycle = 210 ms); watchdog trip {} in the PCU status; re-engaged at {}; {}",
                        1e3 * l,
                        if gap.tripped_seen { "seen" } else { "NOT seen" },
                        gap.reengaged_at
                            .map_or("never".to_string(), |t| format!("{t:.1} s")),
                        if moved_after {
                            "driving again after it"
                        } else {
                            "did NOT drive again"
                        }
                    ),
                    l <= 0.210 + 1e-9
                        && gap.tripped_seen
                        && gap.reengaged_at.is_some()
                        && moved_after,
                ),
                None => ("the car never braked during the gap".into(), false),
            }
        }
    };
    FaultReport {
        fault: format!("--{} {}", f.flag(), fault_value(f)),
        description: f.to_string(),
        outcome,
        handled,
    }
}

fn fault_value(f: &Fault) -> String {
    match *f {
        Fault::VioOutage { start, duration }
        | Fault::EncoderDropout { start, duration }
        | Fault::CommandGap { start, duration } => format!("{start}:{duration}"),
        Fault::WheelSlip {
            start,
            duration,
            factor,
            wheel,
        } => match wheel {
            crate::faults::Wheel::Both => format!("{start}:{duration}:{factor}"),
            crate::faults::Wheel::Left => format!("{start}:{duration}:{factor}:left"),
            crate::faults::Wheel::Right => format!("{start}:{duration}:{factor}:right"),
        },
        Fault::ImuBiasStep {
            time,
            gyro_z,
            accel_x,
        } => format!("{time}:{gyro_z}:{accel_x}"),
    }
}
