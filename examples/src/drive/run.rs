//! The vehicle's real-time loop: the [`Stack`] of the simulation on the real serial ports.
//!
//! ```text
//! every 5 ms (host monotonic clock, sleeping to the next deadline, overruns counted):
//!   PcuDriver::poll            heartbeat, replies, reconnection
//!   EncoderBoard::read_counts  board time → host time (BoardClock) → Stack::on_encoder
//!   IMU source                 every sample due → Stack::on_imu
//!   Stack::poll                VIO results whose latency has passed → the EKF
//!   every 0.1 s (10 Hz):       Stack::control → PcuDriver::drive, one log row
//!   camera source              the newest pair due → Stack::on_stereo (only with an IMU), if
//!                              its front end fits before the next control step
//! ```
//!
//! **Start-up**: the configuration, the stack (EKF YAML, NMPC), both serial ports and the camera
//! are set up before anything moves; a port that cannot be opened is refused at once with its
//! path and the OS error. **Engaging**: once the PCU link is up, the encoder board streams, the
//! EKF has an estimate, `run.start_delay` has passed and the VIO has initialised — or, with no
//! IMU or after `run.vio_timeout`, without the VIO (said on the message stream). **Driving**:
//! the NMPC's command at 10 Hz; a watchdog trip reported by the PCU is re-engaged. **Fatal**:
//! the PCU link not up within `run.link_timeout` or lost for `run.link_lost` while driving; no
//! encoder frame within `run.encoder_timeout` or none for `run.encoder_stale` while driving; an
//! emergency stop or remote override reported by the PCU; the NMPC refusing the state; the
//! camera failing. **Stopping** (at the path's end, at `run.duration`, on the stop flag — Ctrl-C
//! — or a fatal error): STOP (zero speed, full brake), disengage, and poll until the PCU
//! acknowledges the disengage or `run.stop_timeout` passes; the outcome is said on the message
//! stream. Whatever happens after the ports are open, the stop is sent and the run folder is
//! written.

use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::Serialize;
use serialport::SerialPort;
use vehicle_hal::clock::{Clock, MonotonicClock, to_duration};
use vehicle_hal::command::DriveCommand;
use vehicle_hal::driver::{
    Connector, EncoderBoard, EncoderBoardConfig, LinkState, PcuConfig, PcuDriver, SerialConnector,
};
use vehicle_hal::hardware::{Actuators, ImuReading, WheelEncoders};
use vehicle_hal::protocol::pcu::{AckResult, Mode, StatusFlags, kind};
use wheel_odom::TickSample;

use super::board_clock::BoardClock;
use super::config::{CameraSource, DriveConfig, ImuChoice, Port};
use super::source::{EurocReplay, ImuSource, NoImu, StereoSource};
use crate::AppError;
use crate::glue::Planar;
use crate::record::{self, CountersSummary, Row, TimingSummary};
use crate::stack::{ControlOutput, Stack};

/// The loop's period, s.
pub const CYCLE: f64 = 0.005;
/// The control period, s (10 Hz).
pub const CONTROL_PERIOD: f64 = 0.1;

/// How a run is driven from outside.
#[derive(Debug, Clone)]
pub struct DriveOptions {
    /// Set (by a Ctrl-C handler, say) to stop the car and end the run.
    pub stop: Arc<AtomicBool>,
    /// Seconds between status lines on the message stream (`None`: none).
    pub status_every: Option<f64>,
    /// `drive` or `dry-run`, recorded in `summary.json`.
    pub mode: &'static str,
    /// Also write the run as a ROS 2 bag here (see [`crate::rosbag`]).
    pub bag: Option<std::path::PathBuf>,
    /// Put the camera images in the bag.
    pub bag_images: bool,
}

impl Default for DriveOptions {
    fn default() -> Self {
        Self {
            stop: Arc::new(AtomicBool::new(false)),
            status_every: Some(5.0),
            mode: "drive",
            bag: None,
            bag_images: false,
        }
    }
}

/// Why the run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum EndReason {
    /// The car reached the path's end and stopped there.
    Completed,
    /// `run.duration` passed.
    Duration,
    /// The stop flag was set (Ctrl-C).
    Interrupted,
    /// A fatal error (the message).
    Fatal(String),
}

impl EndReason {
    /// `completed`, `duration`, `interrupted` or `fatal`.
    pub fn as_str(&self) -> &'static str {
        match self {
            EndReason::Completed => "completed",
            EndReason::Duration => "duration",
            EndReason::Interrupted => "interrupted",
            EndReason::Fatal(_) => "fatal",
        }
    }
}

/// What the stop at the end achieved.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StopReport {
    /// STOP and disengage were written to the PCU.
    pub sent: bool,
    /// The PCU acknowledged the disengage (or reported standby) before the timeout.
    pub acknowledged: bool,
    /// Time from sending to the acknowledgement (or to giving up), s.
    pub after_s: f64,
    /// The PCU's last reported mode.
    pub pcu_mode: String,
    /// The PCU's last reported speed, m/s (NaN without a status).
    pub pcu_speed: f64,
}

/// The loop's timing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoopSummary {
    /// Period, ms.
    pub period_ms: f64,
    /// Cycles run.
    pub cycles: u64,
    /// Cycles whose work ended after their deadline.
    pub overruns: u64,
    /// Deadlines skipped after falling more than a period behind.
    pub skipped: u64,
    /// Median work per cycle, ms.
    pub p50_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// Longest, ms.
    pub max_ms: f64,
}

/// Counters of the serial links.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LinkSummary {
    /// PCU: status replies received.
    pub pcu_statuses: u64,
    /// PCU: acknowledgements received.
    pub pcu_acks: u64,
    /// PCU: requests it refused.
    pub pcu_refused: u64,
    /// PCU: frames sent.
    pub pcu_frames_sent: u64,
    /// PCU: frames with a bad CRC.
    pub pcu_crc_errors: u64,
    /// PCU: port (re)connections.
    pub pcu_connects: u64,
    /// Encoder board: frames received.
    pub encoder_frames: u64,
    /// Encoder board: frames lost on the line.
    pub encoder_dropped: u64,
    /// Encoder board: resets seen.
    pub encoder_resets: u64,
    /// Encoder board: frames with a bad CRC.
    pub encoder_crc_errors: u64,
}

/// `summary.json` of a drive: what can be measured without ground truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DriveSummary {
    /// `drive` or `dry-run`.
    pub mode: String,
    /// The configuration file.
    pub config: String,
    /// Why the run ended (`completed`, `duration`, `interrupted`, `fatal`).
    pub end: String,
    /// The fatal error, if any.
    pub fatal_error: Option<String>,
    /// Length of the fused estimate's path, m.
    pub distance_m: f64,
    /// Length of the wheel odometry's path, m.
    pub wheel_distance_m: f64,
    /// Length of the path, m.
    pub course_length_m: f64,
    /// The car reached the path's end and stopped.
    pub completed: bool,
    /// Run time, s.
    pub duration_s: f64,
    /// When the PCU link came up, s after start.
    pub link_up_s: Option<f64>,
    /// When the VIO initialised, s.
    pub vio_ready_s: Option<f64>,
    /// When the PCU first reported autonomous mode, s.
    pub engaged_s: Option<f64>,
    /// Whether the car engaged without the VIO (no IMU, or `run.vio_timeout`).
    pub engaged_without_vio: bool,
    /// Drive commands the PCU driver sent.
    pub commands_sent: u64,
    /// Every sent command stayed inside the vehicle's speed, steering and rate limits.
    pub commands_in_bounds: bool,
    /// Largest steering rate between consecutive commands, rad/s.
    pub max_command_steering_rate: f64,
    /// Watchdog trips the PCU reported (each re-engaged).
    pub watchdog_trips: u64,
    /// RMSE of the fused estimate's lateral distance from the path while driving, m.
    pub estimated_tracking_rmse_m: f64,
    /// Largest such distance, m.
    pub estimated_tracking_max_m: f64,
    /// Final distance between the fused estimate and wheel odometry alone, m.
    pub fused_minus_wheel_final_m: f64,
    /// Final distance between the fused estimate and the VIO alone, m (NaN without VIO).
    pub fused_minus_vio_final_m: f64,
    /// Final 1-σ horizontal position uncertainty of the fused estimate, m.
    pub final_sigma_m: f64,
    /// Fused estimates per second (the EKF's output rate), Hz.
    pub ekf_output_hz: f64,
    /// Stereo frames received from the camera source.
    pub camera_frames: u64,
    /// Frames the source dropped because a newer one was due (the loop was behind).
    pub camera_frames_dropped: u64,
    /// Of which given to the VIO.
    pub camera_frames_used: u64,
    /// IMU samples received.
    pub imu_samples: u64,
    /// Mean stereo features per frame given to the filter.
    pub features_per_frame: f64,
    /// The loop's timing.
    pub loop_timing: LoopSummary,
    /// Counters of the serial links.
    pub links: LinkSummary,
    /// The stop at the end.
    pub stop: StopReport,
    /// Compute time per module.
    pub timing: std::collections::BTreeMap<String, TimingSummary>,
    /// Counters of refused and gated inputs.
    pub counters: CountersSummary,
}

/// A finished drive.
#[derive(Debug, Clone)]
pub struct DriveReport {
    /// Why it ended.
    pub end: EndReason,
    /// The summary (also in `summary.json`).
    pub summary: DriveSummary,
    /// One row per control step (also in `log.csv`).
    pub rows: Vec<Row>,
    /// The run folder.
    pub out: PathBuf,
    /// Files written in it.
    pub files: Vec<String>,
}

/// A connector that hands out a port opened at start-up first, then reopens by path.
struct PreOpened {
    port: Option<Box<dyn SerialPort>>,
    inner: SerialConnector,
}

impl Connector for PreOpened {
    type Port = Box<dyn SerialPort>;

    fn connect(&mut self) -> std::io::Result<Self::Port> {
        match self.port.take() {
            Some(p) => Ok(p),
            None => self.inner.connect(),
        }
    }
}

/// Opens `port` now, so a missing device is refused at start-up with its path and OS error.
fn open_port(what: &str, port: &Port) -> Result<PreOpened, AppError> {
    // Reads return at once when nothing is there: the loop polls every 5 ms.
    let mut inner = SerialConnector::new(port.path.clone())
        .baud_rate(port.baud)
        .timeout(Duration::ZERO);
    let opened = inner.connect().map_err(|e| AppError::Device {
        device: format!("{what} port {}", port.path),
        reason: format!("cannot open it: {e}"),
    })?;
    Ok(PreOpened {
        port: Some(opened),
        inner,
    })
}

fn mode_name(mode: Option<Mode>) -> &'static str {
    match mode {
        Some(Mode::Standby) => "standby",
        Some(Mode::Autonomous) => "autonomous",
        Some(Mode::EmergencyStop) => "emergency_stop",
        Some(Mode::RemoteOverride) => "remote_override",
        None => "none",
    }
}

/// Opens the configured camera; its first sample is released at `host_start`.
///
/// # Errors
/// [`AppError::Setup`] naming the folder or device.
pub fn open_camera(
    config: &DriveConfig,
    clock: MonotonicClock,
    host_start: f64,
) -> Result<Box<dyn StereoSource>, AppError> {
    let resolution = msckf::CameraModel::resolution(&config.cameras.0);
    match &config.camera {
        CameraSource::Euroc { folder } => {
            Ok(Box::new(EurocReplay::open(folder, host_start, resolution)?))
        }
        #[cfg(feature = "uvc")]
        CameraSource::Uvc {
            device,
            width,
            height,
            fps,
            max_rate,
            latency,
        } => {
            let c = super::uvc::UvcConfig {
                device: device.clone(),
                width: *width,
                height: *height,
                fps: *fps,
                max_rate: *max_rate,
                latency: *latency,
            };
            Ok(Box::new(super::uvc::UvcStereo::open(&c, clock)?))
        }
        #[cfg(not(feature = "uvc"))]
        CameraSource::Uvc { .. } => {
            let _ = clock;
            Err(AppError::setup(
                "camera (UVC)",
                "this ev-drive was built without the `uvc` feature",
            ))
        }
    }
}

/// Phase of the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Starting,
    Driving,
}

/// Everything the loop keeps between cycles.
struct Loop<'a> {
    config: &'a DriveConfig,
    clock: MonotonicClock,
    stack: Stack,
    pcu: PcuDriver<PreOpened, MonotonicClock>,
    encoders: EncoderBoard<PreOpened, MonotonicClock>,
    board_clock: BoardClock,
    camera: Box<dyn StereoSource>,
    imu: Box<dyn ImuSource>,
    vio_on: bool,
    imu_buf: Vec<ImuReading>,
    rows: Vec<Row>,
    cycle_times: Vec<f64>,
    hal_times: Vec<f64>,
    phase: Phase,
    link_up_at: Option<f64>,
    engaged_at: Option<f64>,
    vio_ready_at: Option<f64>,
    engaged_without_vio: bool,
    first_encoder_at: Option<f64>,
    last_encoder_at: Option<f64>,
    link_bad_since: Option<f64>,
    stopped_since: Option<f64>,
    watchdog_trips: u64,
    watchdog_latched: bool,
    commands_sent: u64,
    camera_frames: u64,
    camera_used: u64,
    imu_samples: u64,
    ekf_outputs: u64,
    last_estimate: f64,
    camera_end_said: bool,
    frame_cost: f64,
    bag: Option<crate::rosbag::RunBag>,
    /// Why the recording stopped early, if it did.
    bag_error: Option<String>,
}

impl Loop<'_> {
    /// Writes to the bag, if there is one. A write that fails ends the recording, not the
    /// drive: the bag is dropped and the error kept for the end of the run.
    fn record(
        &mut self,
        write: impl FnOnce(&mut crate::rosbag::RunBag, &Stack) -> Result<(), AppError>,
    ) {
        if let Some(b) = self.bag.as_mut()
            && let Err(e) = write(b, &self.stack)
        {
            self.bag = None;
            self.bag_error = Some(e.to_string());
        }
    }

    fn now(&self) -> f64 {
        self.clock.now()
    }

    /// The sensors of one cycle.
    fn sense(&mut self, t: f64) -> Result<(), AppError> {
        let start = Instant::now();
        self.pcu.poll();
        let encoder = self.encoders.read_counts();
        self.hal_times.push(start.elapsed().as_secs_f64());
        // No new sample, or none at all (silent, not yet streaming, disconnected): the watchdog
        // decides what that means.
        if let Ok(Some(s)) = encoder {
            let tt = self.board_clock.map(s.board_stamp, s.stamp);
            self.first_encoder_at.get_or_insert(t);
            self.last_encoder_at = Some(t);
            self.stack.on_encoder(TickSample::new(tt, s.left, s.right));
        }
        self.imu_buf.clear();
        self.imu.poll(t, &mut self.imu_buf)?;
        for s in &self.imu_buf {
            self.stack.on_imu(s);
        }
        if self.bag.is_some() {
            let samples = std::mem::take(&mut self.imu_buf);
            let (gyro, accel) = (
                self.stack.config().gyro_variance,
                self.stack.config().accel_variance,
            );
            self.record(|b, _| samples.iter().try_for_each(|s| b.on_imu(s, gyro, accel)));
            self.imu_buf = samples;
        }
        self.imu_samples += self.imu_buf.len() as u64;
        self.stack.poll(t);
        self.count_estimates(t);
        self.record(|b, stack| b.on_tick(t, stack));
        Ok(())
    }

    /// The camera's next due frame, if there is time for it before the next control step: a
    /// frame costs the front end tens of milliseconds, so it is taken right after a control
    /// step, or when the time left before the next one exceeds twice the recent cost (the
    /// source keeps only the newest due frame, so a skipped frame is dropped, not queued).
    fn look(&mut self, t: f64, until_control: f64, just_controlled: bool) -> Result<(), AppError> {
        if self.vio_on && !just_controlled && until_control < 2.0 * self.frame_cost {
            return Ok(());
        }
        if let Some(frame) = self.camera.poll(t)? {
            self.camera_frames += 1;
            if self.vio_on {
                let start = Instant::now();
                self.stack.on_stereo(frame.stamp, &frame.left, &frame.right);
                self.camera_used += 1;
                self.record(|b, _| b.on_images(frame.stamp, &frame.left, &frame.right));
                let cost = start.elapsed().as_secs_f64();
                // The recent cost, rising at once and decaying slowly.
                self.frame_cost = cost.max(0.9 * self.frame_cost + 0.1 * cost);
            }
            self.camera.recycle(frame);
            self.stack.poll(self.now());
            self.count_estimates(t);
        }
        Ok(())
    }

    fn count_estimates(&mut self, t: f64) {
        if let Some(e) = self.stack.estimator().time()
            && e > self.last_estimate
        {
            self.last_estimate = e;
            self.ekf_outputs += 1;
        }
        if self.vio_ready_at.is_none() && self.stack.vio_ready() {
            self.vio_ready_at = Some(t);
        }
    }

    /// Checks the links; an error is fatal.
    fn watch(&mut self, t: f64, msg: &mut dyn Write) -> Result<(), AppError> {
        let r = &self.config.run;
        let link = self.pcu.link_state();
        if link == LinkState::Up {
            if self.link_up_at.is_none() {
                self.link_up_at = Some(t);
                say(msg, &format!("PCU link up after {t:.2} s"));
            }
            self.link_bad_since = None;
        } else if self.link_up_at.is_some() {
            let since = *self.link_bad_since.get_or_insert(t);
            let (limit, when) = match self.phase {
                Phase::Driving => (r.link_lost, "while driving"),
                Phase::Starting => (r.link_timeout, "before engaging"),
            };
            if t - since >= limit {
                return Err(AppError::Device {
                    device: format!("PCU port {}", self.config.pcu.path),
                    reason: format!("link {link:?} for {:.2} s {when}", t - since),
                });
            }
        }
        if self.link_up_at.is_none() && t >= r.link_timeout {
            return Err(AppError::Device {
                device: format!("PCU port {}", self.config.pcu.path),
                reason: format!(
                    "no answer within {} s (link {link:?}; is the PCU powered and on this port?)",
                    r.link_timeout
                ),
            });
        }
        match self.last_encoder_at {
            None if t >= r.encoder_timeout => {
                return Err(AppError::Device {
                    device: format!("encoder board port {}", self.config.encoder_board.path),
                    reason: format!("no frame within {} s", r.encoder_timeout),
                });
            }
            Some(last) if self.phase == Phase::Driving && t - last >= r.encoder_stale => {
                return Err(AppError::Device {
                    device: format!("encoder board port {}", self.config.encoder_board.path),
                    reason: format!("silent for {:.2} s while driving", t - last),
                });
            }
            _ => {}
        }
        if let Some(s) = self.pcu.status() {
            if s.mode == Mode::EmergencyStop
                || s.flags.contains(StatusFlags::EMERGENCY_STOP_LATCHED)
            {
                return Err(AppError::Device {
                    device: "PCU".into(),
                    reason: "emergency stop latched (clear it on the PCU before driving again)"
                        .into(),
                });
            }
            if s.remote_override() {
                return Err(AppError::Device {
                    device: "PCU".into(),
                    reason: "the remote transceiver has overridden autonomy".into(),
                });
            }
        }
        if self.camera.finished() && !self.camera_end_said {
            self.camera_end_said = true;
            if self.vio_on {
                say(
                    msg,
                    "camera: no more frames; the EKF goes on with the wheels and the IMU",
                );
            }
        }
        Ok(())
    }

    /// One control step at `t`; returns whether the path is done.
    fn control(&mut self, t: f64, msg: &mut dyn Write) -> Result<bool, AppError> {
        let r = &self.config.run;
        let mut sent = (f64::NAN, f64::NAN, f64::NAN);
        let mut output: Option<ControlOutput> = None;
        let mut done = false;
        match self.phase {
            Phase::Starting => {
                let link_up = self.pcu.link_state() == LinkState::Up;
                let encoders_fresh = self
                    .last_encoder_at
                    .is_some_and(|last| t - last < r.encoder_stale);
                let ready_inputs = encoders_fresh && self.stack.estimate(t).is_some();
                let vio_ok = !self.vio_on || self.stack.vio_ready();
                let vio_late = self.vio_on && !vio_ok && t >= r.vio_timeout;
                if link_up && ready_inputs && t >= r.start_delay && (vio_ok || vio_late) {
                    if vio_late && !self.engaged_without_vio {
                        say(
                            msg,
                            &format!(
                                "VIO not initialised after {} s (run.vio_timeout): engaging on the wheels and the IMU",
                                r.vio_timeout
                            ),
                        );
                    }
                    self.engaged_without_vio = !self.stack.vio_ready();
                    if self.pcu.engage().is_ok() {
                        self.phase = Phase::Driving;
                    }
                }
            }
            Phase::Driving => {
                let out = self.stack.control(t)?;
                let status = self.pcu.status();
                let autonomous = status.is_some_and(|s| s.mode == Mode::Autonomous);
                let tripped =
                    status.is_some_and(|s| s.flags.contains(StatusFlags::WATCHDOG_TRIPPED));
                if tripped && !self.watchdog_latched {
                    self.watchdog_trips += 1;
                    say(
                        msg,
                        &format!(
                            "t = {t:.2} s: the PCU's command watchdog tripped (it braked); engaging again"
                        ),
                    );
                }
                self.watchdog_latched = tripped;
                if autonomous {
                    if self.engaged_at.is_none() {
                        self.engaged_at = Some(t);
                        say(
                            msg,
                            &format!(
                                "engaged at {t:.2} s{}",
                                if self.engaged_without_vio {
                                    " (without the VIO)"
                                } else {
                                    ""
                                }
                            ),
                        );
                    }
                    if let Ok(c) = self.pcu.drive(out.command) {
                        sent = (c.speed, c.steering_angle, c.brake);
                        self.commands_sent += 1;
                    }
                } else {
                    // Not yet autonomous (the engage is in flight) or after a watchdog trip.
                    let _ = self.pcu.engage();
                }
                let speed = status.map_or(f64::NAN, |s| s.speed);
                if out.stopped && speed.abs() < 0.01 {
                    self.stopped_since.get_or_insert(t);
                } else {
                    self.stopped_since = None;
                }
                let last = self.config.course.waypoints[self.config.course.waypoints.len() - 1];
                let at_end =
                    out.stopped && (out.state.x - last[0]).hypot(out.state.y - last[1]) < 1.0;
                done = at_end && self.stopped_since.is_some_and(|s| t - s >= 1.0);
                output = Some(out);
            }
        }
        self.rows.push(self.row(t, output.as_ref(), sent));
        let pcu = self.pcu.status();
        self.record(|b, stack| b.on_control(t, stack, output.as_ref(), sent, pcu));
        Ok(done)
    }

    fn row(&self, t: f64, output: Option<&ControlOutput>, sent: (f64, f64, f64)) -> Row {
        let nan = Planar::new(f64::NAN, f64::NAN, f64::NAN);
        let (fused, sigma) = self.stack.fused_pose(t).unwrap_or((nan, [f64::NAN; 3]));
        let status = self.pcu.status();
        Row {
            t,
            truth: nan,
            true_speed: f64::NAN,
            true_steering: f64::NAN,
            fused,
            fused_sigma: sigma,
            wheel: self.stack.wheel_pose(),
            vio: self.stack.vio_pose().unwrap_or(nan),
            reference: output.map_or((f64::NAN, f64::NAN, f64::NAN, f64::NAN), |o| o.reference),
            command: sent,
            pcu_mode: mode_name(status.map(|s| s.mode)),
            pcu_flags: status.map_or(0, |s| s.flags.0),
            solver_status: output.map_or("idle", |o| o.status),
            solve_ms: output.map_or(f64::NAN, |o| 1e3 * o.solve_time),
            tracking_error: f64::NAN,
        }
    }

    /// STOP, disengage, and wait for the acknowledgement and a status out of autonomy.
    fn stop(&mut self) -> StopReport {
        let start = self.now();
        let stop_sent = self.pcu.drive(DriveCommand::STOP).is_ok();
        let disengage_sent = self.pcu.disengage().is_ok();
        let sent = stop_sent || disengage_sent;
        let statuses = self.pcu.stats().statuses;
        let mut acknowledged = false;
        let deadline = start + self.config.run.stop_timeout;
        if sent {
            while self.now() < deadline {
                self.pcu.poll();
                acknowledged |= self
                    .pcu
                    .last_ack()
                    .is_some_and(|a| a.kind == kind::DISENGAGE && a.result == AckResult::Accepted);
                let out_of_autonomy = self.pcu.stats().statuses > statuses
                    && self
                        .pcu
                        .status()
                        .is_some_and(|s| s.mode != Mode::Autonomous);
                if acknowledged && out_of_autonomy {
                    break;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        let status = self.pcu.status();
        StopReport {
            sent,
            acknowledged,
            after_s: self.now() - start,
            pcu_mode: mode_name(status.map(|s| s.mode)).to_string(),
            pcu_speed: status.map_or(f64::NAN, |s| s.speed),
        }
    }

    fn status_line(&self, t: f64) -> String {
        let s = self.pcu.status();
        let pose = self.stack.fused_pose(t);
        format!(
            "t = {t:6.1} s  {}  pcu {} v {:.2} m/s δ {:+.3} rad  fused {}  commands {}",
            match self.phase {
                Phase::Starting => "starting",
                Phase::Driving => "driving ",
            },
            mode_name(s.map(|s| s.mode)),
            s.map_or(f64::NAN, |s| s.speed),
            s.map_or(f64::NAN, |s| s.steering_angle),
            pose.map_or("none".to_string(), |(p, sd)| format!(
                "({:+.2}, {:+.2}) m {:+.1}° σ {:.2} m",
                p.x,
                p.y,
                p.yaw.to_degrees(),
                sd[0].hypot(sd[1])
            )),
            self.commands_sent
        )
    }
}

/// Writes one line to the message stream; a closed stream is not an error.
fn say(msg: &mut dyn Write, line: &str) {
    let _ = writeln!(msg, "ev-drive: {line}");
}

fn path_length(rows: &[Row], f: impl Fn(&Row) -> Planar) -> f64 {
    let mut total = 0.0;
    let mut last: Option<Planar> = None;
    for r in rows {
        let p = f(r);
        if !(p.x.is_finite() && p.y.is_finite()) {
            continue;
        }
        if let Some(q) = last {
            total += p.distance(&q);
        }
        last = Some(p);
    }
    total
}

fn last_finite(rows: &[Row], f: impl Fn(&Row) -> f64) -> f64 {
    rows.iter()
        .rev()
        .map(f)
        .find(|v| v.is_finite())
        .unwrap_or(f64::NAN)
}

/// Runs a drive: sets everything up, runs the loop, stops the car and writes the run folder.
/// Start-up and stop messages go to `msg` (stderr in the binary).
///
/// # Errors
/// [`AppError`] when the run cannot start: the stack refuses the configuration, a port cannot
/// be opened (its path and the OS error), the camera cannot be opened. Once the ports are open
/// every failure ends the run through the stop sequence and is reported in
/// [`DriveReport::end`]; only a failure to write the run folder is returned as an error then.
pub fn run(
    config: &DriveConfig,
    options: &DriveOptions,
    msg: &mut dyn Write,
) -> Result<DriveReport, AppError> {
    let wall = Instant::now();
    let clock = MonotonicClock::new();
    let stack = Stack::new(config.stack_config()?)?;
    let pcu_port = open_port("PCU", &config.pcu)?;
    let encoder_port = open_port("encoder board", &config.encoder_board)?;
    let pcu = PcuDriver::new(
        pcu_port,
        clock,
        PcuConfig {
            limits: config.command_limits(),
            ..PcuConfig::default()
        },
    )
    .map_err(|e| AppError::setup("vehicle-hal PCU driver", e))?;
    let encoders = EncoderBoard::new(encoder_port, clock, EncoderBoardConfig::default());
    let mut camera = open_camera(config, clock, clock.now())?;
    let imu: Box<dyn ImuSource> = match config.imu {
        ImuChoice::Camera => camera.take_imu().ok_or_else(|| {
            AppError::setup("IMU", format!("{} carries no IMU", camera.describe()))
        })?,
        ImuChoice::None => Box::new(NoImu),
    };
    let vio_on = config.imu == ImuChoice::Camera;
    std::fs::create_dir_all(&config.run.out).map_err(|e| AppError::Io {
        path: config.run.out.display().to_string(),
        source: e,
    })?;

    say(msg, &format!("configuration {}", config.name));
    say(
        msg,
        &format!(
            "PCU on {} at {} baud; encoder board on {} at {} baud",
            config.pcu.path, config.pcu.baud, config.encoder_board.path, config.encoder_board.baud
        ),
    );
    say(
        msg,
        &format!(
            "cameras: {}; source: {}",
            config.calibration_name,
            camera.describe()
        ),
    );
    if vio_on {
        say(msg, &format!("IMU: {}; VIO on", imu.describe()));
    } else {
        say(
            msg,
            "IMU: none — the VIO is off and the EKF runs on the wheels alone (the Ellipse2-N's serial driver is not implemented)",
        );
    }
    say(
        msg,
        &format!(
            "EKF: {}; path: {} ({:.1} m) at {:.2} m/s",
            config.ekf_yaml_name,
            config.course_name,
            config.course.length(),
            config.nmpc.speed
        ),
    );

    let mut lp = Loop {
        config,
        clock,
        stack,
        pcu,
        encoders,
        board_clock: BoardClock::new(0.01),
        camera,
        imu,
        vio_on,
        imu_buf: Vec::with_capacity(64),
        rows: Vec::with_capacity(36_000),
        cycle_times: Vec::with_capacity(720_000),
        hal_times: Vec::with_capacity(720_000),
        phase: Phase::Starting,
        link_up_at: None,
        engaged_at: None,
        vio_ready_at: None,
        engaged_without_vio: false,
        first_encoder_at: None,
        last_encoder_at: None,
        link_bad_since: None,
        stopped_since: None,
        watchdog_trips: 0,
        watchdog_latched: false,
        commands_sent: 0,
        camera_frames: 0,
        camera_used: 0,
        imu_samples: 0,
        ekf_outputs: 0,
        last_estimate: f64::NEG_INFINITY,
        camera_end_said: false,
        frame_cost: 0.02,
        bag: None,
        bag_error: None,
    };
    if let Some(p) = &options.bag {
        lp.bag = Some(crate::rosbag::RunBag::create(
            p,
            &lp.stack,
            options.bag_images,
        )?);
    }
    let _ = lp.encoders.connect();
    let _ = lp.pcu.poll();

    let period = Duration::from_secs_f64(CYCLE);
    let mut deadline = to_duration(clock.now());
    let (mut cycles, mut overruns, mut skipped) = (0u64, 0u64, 0u64);
    let mut next_status = options.status_every.unwrap_or(f64::INFINITY);
    let mut next_control = 0.0;
    let end = loop {
        let t = lp.now();
        let work = Instant::now();
        if options.stop.load(Ordering::Relaxed) {
            break EndReason::Interrupted;
        }
        if let Some(d) = config.run.duration
            && t >= d
        {
            break EndReason::Duration;
        }
        let mut controlled = false;
        let step = lp
            .sense(t)
            .and_then(|()| lp.watch(t, msg))
            .and_then(|()| {
                // 10 Hz on the clock, whatever a slow cycle (a camera frame) did to the cycle
                // count.
                if t >= next_control {
                    controlled = true;
                    next_control += CONTROL_PERIOD;
                    if t - next_control > CONTROL_PERIOD {
                        next_control = t + CONTROL_PERIOD;
                    }
                    lp.control(t, msg)
                } else {
                    Ok(false)
                }
            })
            .and_then(|done| {
                lp.look(t, next_control - lp.now(), controlled)?;
                Ok(done)
            });
        match step {
            Ok(true) => break EndReason::Completed,
            Ok(false) => {}
            Err(e) => break EndReason::Fatal(e.to_string()),
        }
        if t >= next_status {
            say(msg, &lp.status_line(t));
            next_status += options.status_every.unwrap_or(f64::INFINITY);
        }
        lp.cycle_times.push(work.elapsed().as_secs_f64());
        cycles += 1;
        deadline += period;
        let now = to_duration(clock.now());
        if now > deadline {
            overruns += 1;
            if now - deadline > period {
                // More than a period behind: start afresh rather than rush to catch up.
                let behind = (now - deadline).as_secs_f64();
                skipped += (behind / CYCLE) as u64;
                deadline = now;
            }
        } else {
            std::thread::sleep(deadline - now);
        }
    };

    // Stop the car, whatever ended the run.
    match &end {
        EndReason::Completed => say(msg, "path completed: stopping"),
        EndReason::Duration => say(msg, "run.duration reached: stopping"),
        EndReason::Interrupted => say(msg, "interrupted (Ctrl-C): sending STOP and disengaging"),
        EndReason::Fatal(e) => say(msg, &format!("fatal: {e} — sending STOP and disengaging")),
    }
    let stop = lp.stop();
    if stop.acknowledged {
        say(
            msg,
            &format!(
                "STOP sent, disengaged: the PCU acknowledged after {:.0} ms (mode {}, measured speed {:.2} m/s)",
                1e3 * stop.after_s,
                stop.pcu_mode,
                stop.pcu_speed
            ),
        );
    } else if stop.sent {
        say(
            msg,
            &format!(
                "STOP and disengage sent, no acknowledgement within {} s (mode {}): the PCU's watchdog brakes 200 ms after the last command",
                config.run.stop_timeout, stop.pcu_mode
            ),
        );
    } else {
        say(
            msg,
            "could not send STOP (no PCU link): the PCU's watchdog brakes 200 ms after the last command",
        );
    }

    let duration = wall.elapsed().as_secs_f64();
    let rows = std::mem::take(&mut lp.rows);
    let summary = summarise(
        &lp,
        &rows,
        &end,
        stop,
        duration,
        options,
        (cycles, overruns, skipped),
    );
    // A bag that cannot be written or finished does not cost the drive or the run folder.
    if let Some(e) = &lp.bag_error {
        say(msg, &format!("the bag stopped recording: {e}"));
    }
    if let Some(b) = lp.bag.take()
        && let Err(e) = b.finish()
    {
        say(msg, &format!("the bag could not be finished: {e}"));
    }
    let out = config.run.out.clone();
    record::write_log(&rows, &out.join("log.csv"))?;
    write_json(&summary, &out.join("summary.json"))?;
    let course_csv = out.join("course.csv");
    std::fs::write(&course_csv, config.course.to_csv()).map_err(|e| AppError::Io {
        path: course_csv.display().to_string(),
        source: e,
    })?;
    Ok(DriveReport {
        end,
        summary,
        rows,
        out,
        files: vec!["log.csv".into(), "summary.json".into(), "course.csv".into()],
    })
}

fn write_json(summary: &DriveSummary, path: &std::path::Path) -> Result<(), AppError> {
    let io = |e: std::io::Error| AppError::Io {
        path: path.display().to_string(),
        source: e,
    };
    let text = serde_json::to_string_pretty(summary).map_err(|e| io(std::io::Error::other(e)))?;
    std::fs::write(path, text + "\n").map_err(io)
}

fn summarise(
    lp: &Loop<'_>,
    rows: &[Row],
    end: &EndReason,
    stop: StopReport,
    duration: f64,
    options: &DriveOptions,
    (cycles, overruns, skipped): (u64, u64, u64),
) -> DriveSummary {
    let v = &lp.config.vehicle;
    let (in_bounds, max_rate) = record::commands_in_bounds(
        rows,
        (0.0, v.max_speed),
        v.max_steering_angle,
        v.max_steering_rate,
    );
    let course = &lp.config.course;
    let driving: Vec<&Row> = rows
        .iter()
        .filter(|r| r.solver_status != "idle" && r.fused.x.is_finite())
        .collect();
    let lateral: Vec<f64> = driving
        .iter()
        .map(|r| course.lateral_offset(r.fused.x, r.fused.y))
        .collect();
    let mut sorted = lp.cycle_times.clone();
    sorted.sort_by(f64::total_cmp);
    let pcu = lp.pcu.stats();
    let pcu_dec = lp.pcu.decoder_stats();
    let enc = lp.encoders.stats();
    let last = rows.last();
    let t_end = last.map_or(0.0, |r| r.t);
    DriveSummary {
        mode: options.mode.to_string(),
        config: lp.config.name.clone(),
        end: end.as_str().to_string(),
        fatal_error: match end {
            EndReason::Fatal(e) => Some(e.clone()),
            _ => None,
        },
        distance_m: path_length(rows, |r| r.fused),
        wheel_distance_m: path_length(rows, |r| r.wheel),
        course_length_m: course.length(),
        completed: *end == EndReason::Completed,
        duration_s: duration,
        link_up_s: lp.link_up_at,
        vio_ready_s: lp.vio_ready_at,
        engaged_s: lp.engaged_at,
        engaged_without_vio: lp.engaged_without_vio,
        commands_sent: lp.commands_sent,
        commands_in_bounds: in_bounds,
        max_command_steering_rate: max_rate,
        watchdog_trips: lp.watchdog_trips,
        estimated_tracking_rmse_m: record::rms(lateral.iter().copied()),
        estimated_tracking_max_m: lateral.iter().map(|v| v.abs()).fold(f64::NAN, f64::max),
        fused_minus_wheel_final_m: last.map_or(f64::NAN, |r| r.fused.distance(&r.wheel)),
        fused_minus_vio_final_m: last.map_or(f64::NAN, |r| r.fused.distance(&r.vio)),
        final_sigma_m: last_finite(rows, |r| r.fused_sigma[0].hypot(r.fused_sigma[1])),
        ekf_output_hz: if t_end > 0.0 {
            lp.ekf_outputs as f64 / t_end
        } else {
            f64::NAN
        },
        camera_frames: lp.camera_frames,
        camera_frames_dropped: lp.camera.dropped(),
        camera_frames_used: lp.camera_used,
        imu_samples: lp.imu_samples,
        features_per_frame: lp.stack.mean_features_per_frame(),
        loop_timing: LoopSummary {
            period_ms: 1e3 * CYCLE,
            cycles,
            overruns,
            skipped,
            p50_ms: 1e3 * record::quantile(&sorted, 0.5),
            p99_ms: 1e3 * record::quantile(&sorted, 0.99),
            max_ms: 1e3 * sorted.last().copied().unwrap_or(f64::NAN),
        },
        links: LinkSummary {
            pcu_statuses: pcu.statuses,
            pcu_acks: pcu.acks,
            pcu_refused: pcu.refused,
            pcu_frames_sent: pcu.sent,
            pcu_crc_errors: pcu_dec.crc_errors,
            pcu_connects: lp.pcu.link_stats().connects,
            encoder_frames: enc.frames,
            encoder_dropped: enc.dropped_frames,
            encoder_resets: enc.resets,
            encoder_crc_errors: lp.encoders.decoder_stats().crc_errors,
        },
        stop,
        timing: record::timing_summary(
            lp.stack.timings(),
            &[("loop_cycle", &lp.cycle_times), ("hal", &lp.hal_times)],
        ),
        counters: lp.stack.counters().into(),
    }
}
