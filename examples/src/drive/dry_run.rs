//! `ev-drive --dry-run`: the vehicle's program against an emulated car on real
//! pseudo-terminals, with a replayed camera.
//!
//! ```text
//!  ev-drive (run::run, unchanged)                     emulator thread (real time, MonotonicClock)
//!  PcuDriver ── /dev/pts/A ═══ pty ═══ master ── PcuEmulator ── memory CAN ── SimulatedCanDevices ─┐
//!  EncoderBoard ── /dev/pts/B ═══ pty ═══ master ── EncoderBoardEmulator ◄── counts (200 Hz) ─ SimulatedVehicle
//!  EurocReplay ◄── a EuRoC folder in a temp dir, written first: stereo images rendered by msckf::sim
//!                  along the planned path at the planned speed, IMU from vehicle-hal's Ellipse2-N model
//! ```
//!
//! The camera's trajectory is planned before the run: a simulated car of the configuration's
//! geometry, at rest for the start delay, then driven along the path by the same stack's NMPC
//! on the car's ideal wheel counts. It matches the emulated car's motion as closely as the run
//! engages at the same moment and the fused estimate follows the car: a dry run checks the
//! program's plumbing, timing and safety behaviour, not its accuracy — `full-stack-sim` does
//! that, against ground truth.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use image::GrayImage;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serialport::{SerialPort, TTYPort};
use vehicle_hal::clock::{Clock, MonotonicClock, to_duration};
use vehicle_hal::command::DriveCommand;
use vehicle_hal::driver::{CanDevices, CanDevicesConfig};
use vehicle_hal::emulator::{EncoderBoardEmulator, PcuEmulator, PcuEmulatorConfig};
use vehicle_hal::hardware::{Actuators, Imu};
use vehicle_hal::memory_can::MemoryCanBus;
use vehicle_hal::protocol::can_map::CanMap;
use vehicle_hal::protocol::pcu::Mode;
use vehicle_hal::sim::{
    EncoderErrors, ImuNoise, SimulatedCanDevices, SimulatedVehicle, SimulatedVehicleConfig,
    VehicleParams,
};

use super::config::{CameraSource, DriveConfig, ImuChoice, Port};
use super::run::{DriveOptions, DriveReport, run};
use crate::AppError;
use crate::course::Course;
use crate::glue::Planar;
use crate::stack::Camera;

/// Camera rate of the replayed folder, Hz (half the ZED's usual 20 Hz: the folder is written
/// and the front end runs in real time on a shared machine).
pub const DATASET_RATE: f64 = 10.0;
/// Longest dry run, s (it normally ends when the car has stopped at the path's end).
pub const DRY_RUN_LIMIT: f64 = 45.0;

/// The dry run's path: 6 m straight, then a gentle left turn of 30° on a 5 m radius (8.6 m).
pub fn dry_run_course() -> Course {
    let mut csv = String::from("x,y\n");
    for k in 0..=6 {
        csv.push_str(&format!("{},0\n", k as f64));
    }
    let (r, angle) = (5.0f64, 30f64.to_radians());
    let n = (r * angle / 0.25).ceil() as usize;
    for k in 1..=n {
        let a = angle * k as f64 / n as f64;
        csv.push_str(&format!(
            "{:.5},{:.5}\n",
            6.0 + r * a.sin(),
            r * (1.0 - a.cos())
        ));
    }
    // The text is built above from finite numbers and distinct points.
    Course::from_csv(&csv, "dry-run path").unwrap_or_else(|_| Course::builtin())
}

/// What the emulated car did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmulatorReport {
    /// Distance the emulated car drove, m.
    pub distance_m: f64,
    /// Its highest speed, m/s.
    pub max_speed: f64,
    /// Its speed at the end, m/s.
    pub final_speed: f64,
    /// Its brake position at the end, 0..1.
    pub final_brake: f64,
    /// Distance of its final position from the path's end, m.
    pub final_to_end_m: f64,
    /// Largest distance of its true path from the path, m.
    pub max_off_path_m: f64,
    /// Whether the PCU emulator was ever in autonomous mode.
    pub engaged: bool,
    /// Time from the program's end to the car at rest (or 3 s, given up), s.
    pub rest_after_s: f64,
    /// The PCU emulator's mode at the end.
    pub final_mode: Mode,
    /// Host messages the PCU emulator handled.
    pub pcu_messages: u64,
    /// Encoder frames sent.
    pub encoder_frames: u64,
    /// Emulated time, s.
    pub duration_s: f64,
}

/// A dry run's outcome.
#[derive(Debug, Clone)]
pub struct DryRunReport {
    /// The vehicle program's report.
    pub drive: DriveReport,
    /// The emulated car's.
    pub emulator: EmulatorReport,
    /// The PCU's pseudo-terminal.
    pub pcu_port: String,
    /// The encoder board's pseudo-terminal.
    pub encoder_port: String,
    /// The replayed folder: frames, rendering and writing time.
    pub dataset: DatasetStats,
}

/// A temp folder removed when dropped.
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> AppError + '_ {
    move |e| AppError::Io {
        path: path.display().to_string(),
        source: e,
    }
}

/// The simulated car of the configuration's geometry (the rest as vehicle-hal's defaults).
pub fn vehicle_params(config: &DriveConfig) -> VehicleParams {
    let v = &config.vehicle;
    VehicleParams {
        wheelbase: v.wheelbase,
        track: v.track,
        wheel_radius: 0.5 * (v.wheel_radius_left + v.wheel_radius_right),
        counts_per_rev: v.counts_per_rev,
        max_steering_angle: v.max_steering_angle,
        max_steering_rate: v.max_steering_rate,
        ..VehicleParams::default()
    }
}

fn sim_error(what: &'static str) -> impl Fn(vehicle_hal::sim::SimulatedVehicleError) -> AppError {
    move |e| AppError::setup(what, e)
}

fn write_sensor_yaml(
    path: &Path,
    cam: &Camera,
    t_base_cam: &Isometry3<f64>,
) -> Result<(), AppError> {
    let k = cam.intrinsics();
    let d = cam.distortion();
    let (w, h) = msckf::CameraModel::resolution(cam);
    let m = t_base_cam.to_homogeneous();
    let data: Vec<String> = (0..4)
        .flat_map(|r| (0..4).map(move |c| (r, c)))
        .map(|(r, c)| format!("{:.12}", m[(r, c)]))
        .collect();
    let text = format!(
        "%YAML:1.0\n# Written by ev-drive --dry-run.\nsensor_type: camera\ncomment: rendered by msckf::sim\nT_BS:\n  cols: 4\n  rows: 4\n  data: [{}]\nrate_hz: {DATASET_RATE}\nresolution: [{w}, {h}]\ncamera_model: pinhole\nintrinsics: [{}, {}, {}, {}]\ndistortion_model: radial-tangential\ndistortion_coefficients: [{}, {}, {}, {}, {}]\n",
        data.join(", "),
        k.fx,
        k.fy,
        k.cx,
        k.cy,
        d.k1,
        d.k2,
        d.p1,
        d.p2,
        d.k3
    );
    std::fs::write(path, text).map_err(io_err(path))
}

/// Writes the EuRoC folder the dry run replays: the car at rest for `still` seconds, then
/// following `course` at `speed`, then at rest again; returns the `mav0` folder and the number
/// of stereo frames.
fn write_dataset(
    dir: &Path,
    config: &DriveConfig,
    still: f64,
    speed: f64,
    seed: u64,
) -> Result<(PathBuf, DatasetStats), AppError> {
    let course = &config.course;
    let mav0 = dir.join("mav0");
    for sub in ["cam0/data", "cam1/data", "imu0"] {
        let p = mav0.join(sub);
        std::fs::create_dir_all(&p).map_err(io_err(&p))?;
    }
    let (cam0, cam1, t_c1_c0) = config.cameras;
    write_sensor_yaml(&mav0.join("cam0/sensor.yaml"), &cam0, &config.t_base_cam0)?;
    write_sensor_yaml(
        &mav0.join("cam1/sensor.yaml"),
        &cam1,
        &(config.t_base_cam0 * t_c1_c0.inverse()),
    )?;

    // The plan: a car of the configuration's geometry, its IMU, and the camera poses.
    let params = vehicle_params(config);
    let mut car = SimulatedVehicle::new(
        params,
        SimulatedVehicleConfig {
            seed,
            imu: ImuNoise::ellipse2_n(),
            ..SimulatedVehicleConfig::default()
        },
    )
    .map_err(sim_error("dry-run planner"))?;
    car.engage().map_err(sim_error("dry-run planner"))?;
    let (x0, y0, yaw0) = course.start_pose();
    let map_from_odom = Planar::new(x0, y0, yaw0);
    const TICK: f64 = 0.005;
    let frame_ticks = (1.0 / (DATASET_RATE * TICK)).round() as u64;
    let base_ns: u64 = 1_000_000_000;
    let ns = |t: f64| base_ns + to_duration(t).as_nanos() as u64;
    let mut imu_csv = String::from(
        "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n",
    );
    let mut cam_csv = String::from("#timestamp [ns],filename\n");
    let mut shots: Vec<(u64, u64, Isometry3<f64>)> = Vec::new();
    // The same stack as the run's, on the planner car's ideal wheel counts: its NMPC drives the
    // plan as it will drive the emulated car.
    let mut planner = crate::stack::Stack::new(config.stack_config()?)?;
    let last = course.waypoints[course.waypoints.len() - 1];
    let mut command = DriveCommand::STOP;
    let mut stopped_since: Option<f64> = None;
    let mut arrived_at: Option<f64> = None;
    let limit = still + 3.0 * course.length() / speed + 10.0;
    let mut k = 0u64;
    loop {
        let t = k as f64 * TICK;
        if t > limit || arrived_at.is_some_and(|a| t - a > 2.0) {
            break;
        }
        let s = car.state();
        let pose = map_from_odom.compose(&Planar::new(s.x, s.y, s.yaw));
        let (l, r) = car.encoder_counts();
        planner.on_encoder(wheel_odom::TickSample::new(t, l, r));
        if k.is_multiple_of(20) {
            command = if t < still || arrived_at.is_some() {
                DriveCommand::STOP
            } else {
                let out = planner.control(t)?;
                let at_end = out.stopped && (pose.x - last[0]).hypot(pose.y - last[1]) < 1.0;
                if at_end && s.speed.abs() < 0.01 {
                    if stopped_since.is_some_and(|a| t - a >= 1.0) {
                        arrived_at = Some(t);
                    }
                    stopped_since.get_or_insert(t);
                } else {
                    stopped_since = None;
                }
                out.command
            };
        }
        car.drive(command).map_err(sim_error("dry-run planner"))?;
        if k.is_multiple_of(frame_ticks) {
            let t_map_base = Isometry3::from_parts(
                Translation3::new(pose.x, pose.y, 0.0),
                UnitQuaternion::from_euler_angles(0.0, 0.0, pose.yaw),
            );
            let stamp = ns(s.stamp);
            shots.push((k, stamp, t_map_base * config.t_base_cam0));
            cam_csv.push_str(&format!("{stamp},{stamp}.png\n"));
        }
        car.step(TICK).map_err(sim_error("dry-run planner"))?;
        while let Ok(Some(m)) = car.read_imu() {
            let w = m.angular_velocity;
            let a = m.linear_acceleration;
            imu_csv.push_str(&format!(
                "{},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9}\n",
                ns(m.stamp),
                w[0],
                w[1],
                w[2],
                a[0],
                a[1],
                a[2]
            ));
        }
        k += 1;
    }
    for (p, text) in [
        (mav0.join("imu0/data.csv"), &imu_csv),
        (mav0.join("cam0/data.csv"), &cam_csv),
        (mav0.join("cam1/data.csv"), &cam_csv),
    ] {
        std::fs::write(&p, text).map_err(io_err(&p))?;
    }

    // A car at rest sees the same picture: render each distinct pose once, copy the rest.
    let mut unique: Vec<(u64, u64, Isometry3<f64>)> = Vec::with_capacity(shots.len());
    let mut copies: Vec<(u64, u64)> = Vec::new();
    for &(index, stamp, pose) in &shots {
        match unique.last() {
            Some(&(_, first, p))
                if (p.translation.vector - pose.translation.vector).norm() < 1e-6
                    && p.rotation.angle_to(&pose.rotation) < 1e-6 =>
            {
                copies.push((first, stamp));
            }
            _ => unique.push((index, stamp, pose)),
        }
    }
    let shots = unique;

    // The images, on every core: each worker renders every n-th frame with its own renderer.
    let scene = crate::sim::scene_for(course, seed)?;
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, 4);
    let render_config = msckf::sim::RenderConfig {
        seed,
        ..msckf::sim::RenderConfig::default()
    };
    let results: Vec<Result<DatasetStats, AppError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                let (scene, shots, mav0) = (&scene, &shots, &mav0);
                scope.spawn(move || -> Result<DatasetStats, AppError> {
                    let mut renderer =
                        msckf::sim::StereoRenderer::new(cam0, cam1, t_c1_c0, render_config)
                            .map_err(|e| AppError::setup("msckf renderer", e))?;
                    let (mut left, mut right): (GrayImage, GrayImage) = renderer.new_images();
                    let mut stats = DatasetStats::default();
                    for (index, stamp, t_map_cam0) in shots.iter().skip(w).step_by(workers) {
                        let start = Instant::now();
                        renderer
                            .render(scene, t_map_cam0, *index, &mut left, &mut right)
                            .map_err(|e| AppError::setup("msckf renderer", e))?;
                        stats.render_s += start.elapsed().as_secs_f64();
                        let start = Instant::now();
                        for (img, cam) in [(&left, "cam0"), (&right, "cam1")] {
                            write_png(
                                &mav0.join(cam).join("data").join(format!("{stamp}.png")),
                                img,
                            )?;
                        }
                        stats.write_s += start.elapsed().as_secs_f64();
                        stats.frames += 1;
                    }
                    Ok(stats)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(AppError::setup("msckf renderer", "a worker panicked")))
            })
            .collect()
    });
    let mut stats = DatasetStats {
        workers,
        ..DatasetStats::default()
    };
    for r in results {
        let r = r?;
        stats.frames += r.frames;
        stats.render_s += r.render_s;
        stats.write_s += r.write_s;
    }
    for (from, to) in copies {
        for cam in ["cam0", "cam1"] {
            let data = mav0.join(cam).join("data");
            let target = data.join(format!("{to}.png"));
            std::fs::copy(data.join(format!("{from}.png")), &target).map_err(io_err(&target))?;
        }
        stats.frames += 1;
    }
    Ok((mav0, stats))
}

/// Writes a gray image as a quickly compressed PNG.
fn write_png(path: &Path, img: &GrayImage) -> Result<(), AppError> {
    use image::ImageEncoder;
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    let file = std::fs::File::create(path).map_err(io_err(path))?;
    let encoder = PngEncoder::new_with_quality(
        std::io::BufWriter::new(file),
        CompressionType::Fast,
        FilterType::Sub,
    );
    encoder
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::L8,
        )
        .map_err(|e| AppError::Io {
            path: path.display().to_string(),
            source: std::io::Error::other(e),
        })
}

/// What writing the replayed folder took.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DatasetStats {
    /// Stereo frames written.
    pub frames: usize,
    /// Threads that rendered them.
    pub workers: usize,
    /// Time rendering them, s (summed over the threads).
    pub render_s: f64,
    /// Time encoding and writing them, s (summed over the threads).
    pub write_s: f64,
}

fn pty_pair() -> Result<(TTYPort, TTYPort, String), AppError> {
    let (mut master, slave) = TTYPort::pair().map_err(|e| AppError::setup("pseudo-terminal", e))?;
    master
        .set_timeout(Duration::ZERO)
        .map_err(|e| AppError::setup("pseudo-terminal", e))?;
    let name = slave
        .name()
        .ok_or_else(|| AppError::setup("pseudo-terminal", "the slave end has no name"))?;
    Ok((master, slave, name))
}

/// The emulator thread: the PCU, its CAN devices, the car and the encoder board in real time.
fn emulate(
    pcu_master: TTYPort,
    encoder_master: TTYPort,
    params: VehicleParams,
    course: Course,
    seed: u64,
    encoder_board: bool,
    stop: Arc<AtomicBool>,
) -> Result<EmulatorReport, AppError> {
    let clock = MonotonicClock::new();
    let bus = MemoryCanBus::default();
    let devices = CanDevices::new(bus.port(), CanDevicesConfig::default())
        .map_err(|e| AppError::setup("vehicle-hal CAN devices", e))?;
    let mut emu = PcuEmulator::new(pcu_master, devices, clock, PcuEmulatorConfig::default());
    let mut sim_devices = SimulatedCanDevices::new(bus.port(), CanMap::default())
        .map_err(|e| AppError::setup("vehicle-hal simulated devices", e))?;
    let mut car = SimulatedVehicle::new(
        params,
        SimulatedVehicleConfig {
            seed: seed ^ 0xd1e,
            encoder: EncoderErrors {
                slip_left: 0.001,
                slip_right: 0.0,
                distance_noise: 0.002,
            },
            ..SimulatedVehicleConfig::default()
        },
    )
    .map_err(sim_error("emulated car"))?;
    let mut board = EncoderBoardEmulator::new(encoder_master);
    let (x0, y0, yaw0) = course.start_pose();
    let map_from_odom = Planar::new(x0, y0, yaw0);
    let mut next_encoder = Duration::ZERO;
    let mut report = EmulatorReport {
        distance_m: 0.0,
        max_speed: 0.0,
        final_speed: 0.0,
        final_brake: 1.0,
        final_to_end_m: f64::NAN,
        max_off_path_m: 0.0,
        engaged: false,
        rest_after_s: f64::NAN,
        final_mode: Mode::Standby,
        pcu_messages: 0,
        encoder_frames: 0,
        duration_s: 0.0,
    };
    let (mut last_x, mut last_y) = (0.0, 0.0);
    // After the host is done, the car runs on until it is at rest (at most 3 s).
    let mut host_done: Option<Duration> = None;
    loop {
        let now = to_duration(clock.now());
        if host_done.is_none() && stop.load(Ordering::Relaxed) {
            host_done = Some(now);
        }
        if let Some(d) = host_done {
            let s = car.state();
            if (s.speed.abs() < 0.005 && s.brake > 0.9) || now - d > Duration::from_secs(3) {
                report.rest_after_s = (now - d).as_secs_f64();
                break;
            }
        }
        sim_devices.poll(now.as_secs_f64(), &mut car);
        // Serial errors (the host not connected yet, a full buffer) are the host's business.
        let _ = emu.poll();
        let sim_time = to_duration(car.state().stamp);
        if now > sim_time {
            car.step((now - sim_time).as_secs_f64())
                .map_err(sim_error("emulated car"))?;
        }
        if encoder_board && now >= next_encoder {
            // Like the firmware: a fixed 5 ms sampling period on the board's clock, whatever the
            // thread's scheduling (a thread late by more than 50 ms skips the samples missed).
            if now - next_encoder > Duration::from_millis(50) {
                next_encoder = now;
            }
            let (l, r) = car.encoder_counts();
            let t_us = (next_encoder.as_micros() % (1u128 << 32)) as u32;
            // The board's counters are 32-bit and wrap, like the firmware's.
            if board.send(t_us, l as i32, r as i32).is_ok() {
                report.encoder_frames += 1;
            }
            next_encoder += Duration::from_micros(5000);
        }
        let s = car.state();
        report.distance_m += (s.x - last_x).hypot(s.y - last_y);
        (last_x, last_y) = (s.x, s.y);
        report.max_speed = report.max_speed.max(s.speed);
        report.engaged |= emu.controller().mode() == Mode::Autonomous;
        if s.speed > 0.05 {
            let p = map_from_odom.compose(&Planar::new(s.x, s.y, s.yaw));
            report.max_off_path_m = report.max_off_path_m.max(course.distance_to(p.x, p.y));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let s = car.state();
    let p = map_from_odom.compose(&Planar::new(s.x, s.y, s.yaw));
    let end = course.waypoints[course.waypoints.len() - 1];
    report.final_speed = s.speed;
    report.final_brake = s.brake;
    report.final_to_end_m = (p.x - end[0]).hypot(p.y - end[1]);
    report.final_mode = emu.controller().mode();
    report.pcu_messages = emu.stats().messages;
    report.duration_s = clock.now();
    Ok(report)
}

/// The emulated car of the dry run, running: the PCU emulator on one pseudo-terminal and the
/// encoder board emulator on another, with the CAN devices and the simulated car, on a thread
/// at real time. The slave ends are kept open so the masters never see a hang-up while the host
/// (re)opens its ports by name.
///
/// ```no_run
/// use evkit_apps::course::Course;
/// use evkit_apps::drive::dry_run::EmulatedCar;
///
/// let car = EmulatedCar::start(Default::default(), Course::builtin(), 1, true)?;
/// println!("PCU on {}, encoder board on {}", car.pcu_port(), car.encoder_port());
/// let report = car.finish()?;
/// # Ok::<(), evkit_apps::AppError>(())
/// ```
pub struct EmulatedCar {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<EmulatorReport, AppError>>>,
    ports: [String; 2],
    _slaves: [TTYPort; 2],
}

impl std::fmt::Debug for EmulatedCar {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EmulatedCar")
            .field("ports", &self.ports)
            .finish_non_exhaustive()
    }
}

impl EmulatedCar {
    /// Starts a car of `params` at the start of `course` (noise seeded by `seed`); with
    /// `encoder_board` false the encoder board's port stays silent.
    ///
    /// # Errors
    /// [`AppError::Setup`] when a pseudo-terminal or the emulator cannot be set up.
    pub fn start(
        params: VehicleParams,
        course: Course,
        seed: u64,
        encoder_board: bool,
    ) -> Result<Self, AppError> {
        let (pcu_master, pcu_slave, pcu_name) = pty_pair()?;
        let (enc_master, enc_slave, enc_name) = pty_pair()?;
        let stop = Arc::new(AtomicBool::new(false));
        let stop_c = stop.clone();
        let thread = std::thread::Builder::new()
            .name("dry-run-emulator".into())
            .spawn(move || {
                emulate(
                    pcu_master,
                    enc_master,
                    params,
                    course,
                    seed,
                    encoder_board,
                    stop_c,
                )
            })
            .map_err(|e| AppError::setup("dry-run emulator", e))?;
        Ok(Self {
            stop,
            thread: Some(thread),
            ports: [pcu_name, enc_name],
            _slaves: [pcu_slave, enc_slave],
        })
    }

    /// The PCU's pseudo-terminal (the slave end's path).
    pub fn pcu_port(&self) -> &str {
        &self.ports[0]
    }

    /// The encoder board's pseudo-terminal.
    pub fn encoder_port(&self) -> &str {
        &self.ports[1]
    }

    /// Lets the car come to rest (at most 3 s), stops the emulator and reports.
    ///
    /// # Errors
    /// The emulator's own failure, if it had one.
    pub fn finish(mut self) -> Result<EmulatorReport, AppError> {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(AppError::setup("dry-run emulator", "its thread panicked")),
            None => Err(AppError::setup("dry-run emulator", "not running")),
        }
    }
}

impl Drop for EmulatedCar {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Runs the dry run with `config` (its vehicle, calibration, EKF, NMPC and run settings; its
/// ports, camera, IMU and path are replaced by the emulator's pseudo-terminals, a rendered EuRoC
/// folder and [`dry_run_course`]). Messages go to `msg`.
///
/// # Errors
/// As [`run`], and [`AppError::Setup`] when the pseudo-terminals or the emulator cannot be set
/// up, [`AppError::Io`] when the replayed folder cannot be written.
pub fn dry_run(
    mut config: DriveConfig,
    options: &DriveOptions,
    msg: &mut dyn std::io::Write,
) -> Result<DryRunReport, AppError> {
    let seed = 1;
    config.course = dry_run_course();
    config.course_name = "the dry run's path (6 m straight, 30° left on a 5 m radius)".into();
    config.run.duration = Some(
        config
            .run
            .duration
            .map_or(DRY_RUN_LIMIT, |d| d.min(DRY_RUN_LIMIT)),
    );
    let dir = TempDir(std::env::temp_dir().join(format!(
        "ev-drive-dry-run-{}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos())
    )));
    std::fs::create_dir_all(&dir.0).map_err(io_err(&dir.0))?;
    let started = Instant::now();
    // Engaging takes a control step or two after the start delay; the camera waits as long.
    let still = config.run.start_delay + 0.25;
    let (mav0, dataset) = write_dataset(&dir.0, &config, still, config.nmpc.speed, seed)?;
    let _ = writeln!(
        msg,
        "ev-drive: dry run: rendered {} stereo frames along the path into {} in {:.1} s on {} threads ({:.1} s rendering, {:.1} s writing PNGs)",
        dataset.frames,
        mav0.display(),
        started.elapsed().as_secs_f64(),
        dataset.workers,
        dataset.render_s,
        dataset.write_s
    );
    config.camera = CameraSource::Euroc { folder: mav0 };
    config.imu = ImuChoice::Camera;

    let car = EmulatedCar::start(vehicle_params(&config), config.course.clone(), seed, true)?;
    let (pcu_name, enc_name) = (car.pcu_port().to_string(), car.encoder_port().to_string());
    config.pcu = Port {
        path: pcu_name.clone(),
        baud: config.pcu.baud,
    };
    config.encoder_board = Port {
        path: enc_name.clone(),
        baud: config.encoder_board.baud,
    };
    let _ = writeln!(
        msg,
        "ev-drive: dry run: PCU emulator on {pcu_name}, encoder board emulator on {enc_name}"
    );
    let drive = run(&config, options, msg)?;
    let emulator = car.finish()?;
    Ok(DryRunReport {
        drive,
        emulator,
        pcu_port: pcu_name,
        encoder_port: enc_name,
        dataset,
    })
}

/// The dry run's report, as `ev-drive --dry-run` prints it.
pub fn report_text(r: &DryRunReport) -> String {
    let s = &r.drive.summary;
    let e = &r.emulator;
    let opt = |v: Option<f64>| v.map_or("never".to_string(), |t| format!("at {t:.2} s"));
    let mut t = String::new();
    t.push_str(&format!(
        "dry run over pseudo-terminals: PCU {}, encoder board {}; camera: {} replayed stereo frames with IMU\n",
        r.pcu_port, r.encoder_port, r.dataset.frames
    ));
    t.push_str(&format!(
        "link up {}; VIO ready {}; engaged {}{}\n",
        opt(s.link_up_s),
        opt(s.vio_ready_s),
        opt(s.engaged_s),
        if s.engaged_without_vio {
            " (without the VIO)"
        } else {
            ""
        }
    ));
    t.push_str(&format!(
        "drove {:.2} m (emulated car; fused estimate {:.2} m, wheel odometry {:.2} m) of the {:.2} m path, top speed {:.2} m/s; ended {:.2} m from the path's end, at most {:.2} m off the path\n",
        e.distance_m,
        s.distance_m,
        s.wheel_distance_m,
        s.course_length_m,
        e.max_speed,
        e.final_to_end_m,
        e.max_off_path_m
    ));
    t.push_str(&format!(
        "commands sent: {} ({}); PCU handled {} messages; {} encoder frames; {} camera frames to the VIO, {:.0} features per frame\n",
        s.commands_sent,
        if s.commands_in_bounds { "all inside the limits" } else { "SOME OUTSIDE THE LIMITS" },
        e.pcu_messages,
        s.links.encoder_frames,
        s.camera_frames_used,
        s.features_per_frame
    ));
    t.push_str(&format!(
        "loop: {} cycles of {:.0} ms, {} overruns, work p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms\n",
        s.loop_timing.cycles,
        s.loop_timing.period_ms,
        s.loop_timing.overruns,
        s.loop_timing.p50_ms,
        s.loop_timing.p99_ms,
        s.loop_timing.max_ms
    ));
    t.push_str(&format!(
        "end: {}{}; {} (PCU mode {}; the emulated car {} {:.2} s after the program ended: {:.2} m/s, brake {:.2})\n",
        s.end,
        s.fatal_error
            .as_ref()
            .map_or(String::new(), |e| format!(" ({e})")),
        if s.stop.acknowledged {
            format!(
                "STOP sent, stopped and disengaged, acknowledged after {:.0} ms",
                1e3 * s.stop.after_s
            )
        } else if s.stop.sent {
            "STOP and disengage sent, not acknowledged".to_string()
        } else {
            "STOP could not be sent".to_string()
        },
        match e.final_mode {
            Mode::Standby => "standby",
            Mode::Autonomous => "autonomous",
            Mode::EmergencyStop => "emergency_stop",
            Mode::RemoteOverride => "remote_override",
        },
        if e.final_speed.abs() < 0.005 {
            "at rest"
        } else {
            "STILL MOVING"
        },
        e.rest_after_s,
        e.final_speed,
        e.final_brake
    ));
    t.push_str(&format!(
        "run folder {}: {}\n",
        r.drive.out.display(),
        r.drive.files.join(", ")
    ));
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dry_run_path_is_a_straight_then_a_gentle_left_turn() {
        let c = dry_run_course();
        let len = c.length();
        assert!((8.0..9.5).contains(&len), "{len}");
        assert_eq!(c.start_pose(), (0.0, 0.0, 0.0));
        let last = c.waypoints[c.waypoints.len() - 1];
        // 30° on a 5 m radius: 2.5 m further along x, 0.67 m to the left.
        assert!(
            (last[0] - 8.5).abs() < 1e-3
                && (last[1] - 5.0 * (1.0 - 30f64.to_radians().cos())).abs() < 1e-3
        );
    }
}
