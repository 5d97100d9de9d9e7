//! `ev-drive`'s configuration: a TOML file, every key known (an unknown or misspelt key is
//! refused, naming it) and every value checked (the key, the value and why it is refused).
//!
//! `examples/config/ev-drive.toml` is the documented sample. Relative paths in the file are
//! relative to the file's own folder.
//!
//! ```
//! use evkit_apps::drive::config::DriveConfig;
//!
//! let text = r#"
//! [pcu]
//! port = "/dev/ttyUSB0"
//! [encoder_board]
//! port = "/dev/ttyACM0"
//! [vehicle]
//! wheel_radius_left = 0.27
//! wheel_radius_right = 0.27
//! track = 0.975
//! counts_per_rev = 100
//! wheelbase = 1.0
//! [camera]
//! source = "euroc"
//! [camera.euroc]
//! folder = "/data/run1/mav0"
//! [path]
//! waypoints = [[0.0, 0.0], [8.0, 0.0]]
//! "#;
//! let config = DriveConfig::from_toml(text, "ev-drive.toml", std::path::Path::new("."))?;
//! assert_eq!(config.pcu.baud, 115_200);
//!
//! let bad = text.replace("wheel_radius_left = 0.27", "wheel_radius_left = -0.27");
//! let e = DriveConfig::from_toml(&bad, "ev-drive.toml", std::path::Path::new(".")).unwrap_err();
//! assert!(e.to_string().contains("vehicle.wheel_radius_left"), "{e}");
//! # Ok::<(), evkit_apps::AppError>(())
//! ```

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use serde::Deserialize;

use crate::AppError;
use crate::course::Course;
use crate::stack::{Camera, EKF_CAR_YAML, StackConfig};

// ---------------------------------------------------------------------------------------------
// The file, as written (serde). Every table refuses keys it does not know.
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileConfig {
    pcu: PortFile,
    encoder_board: PortFile,
    vehicle: VehicleFile,
    #[serde(default)]
    calibration: CalibrationFile,
    camera: CameraFile,
    #[serde(default)]
    imu: ImuFile,
    #[serde(default)]
    ekf: EkfFile,
    #[serde(default)]
    nmpc: NmpcFile,
    path: PathFile,
    #[serde(default)]
    run: RunFile,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PortFile {
    port: String,
    #[serde(default = "default_baud")]
    baud: i64,
}

fn default_baud() -> i64 {
    115_200
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct VehicleFile {
    wheel_radius_left: f64,
    wheel_radius_right: f64,
    track: f64,
    counts_per_rev: f64,
    wheelbase: f64,
    #[serde(default = "default_max_speed")]
    max_speed: f64,
    #[serde(default = "default_max_steering_angle")]
    max_steering_angle: f64,
    #[serde(default = "default_max_steering_rate")]
    max_steering_rate: f64,
}

fn default_max_speed() -> f64 {
    1.0
}
fn default_max_steering_angle() -> f64 {
    0.6
}
fn default_max_steering_rate() -> f64 {
    0.42
}

#[derive(Debug, Default, Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
enum CamerasKind {
    #[default]
    ZedVga,
    SensorYaml,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationFile {
    #[serde(default)]
    cameras: CamerasKind,
    cam0: Option<PathBuf>,
    cam1: Option<PathBuf>,
}

#[derive(Debug, Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
enum SourceKind {
    Euroc,
    Uvc,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraFile {
    source: SourceKind,
    euroc: Option<EurocFile>,
    uvc: Option<UvcFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EurocFile {
    folder: PathBuf,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct UvcFile {
    device: PathBuf,
    #[serde(default = "default_uvc_width")]
    width: i64,
    #[serde(default = "default_uvc_height")]
    height: i64,
    #[serde(default = "default_uvc_fps")]
    fps: i64,
    #[serde(default = "default_max_rate")]
    max_rate: f64,
    latency: Option<f64>,
}

fn default_uvc_width() -> i64 {
    1344
}
fn default_uvc_height() -> i64 {
    376
}
fn default_uvc_fps() -> i64 {
    30
}
fn default_max_rate() -> f64 {
    20.0
}

#[derive(Debug, Default, Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
enum ImuKind {
    #[default]
    Auto,
    Camera,
    None,
    #[serde(rename = "ellipse2-n")]
    Ellipse2N,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ImuFile {
    #[serde(default)]
    source: ImuKind,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct EkfFile {
    yaml: Option<PathBuf>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct NmpcFile {
    #[serde(default = "default_speed")]
    speed: f64,
    #[serde(default = "default_lateral")]
    max_lateral_acceleration: f64,
    #[serde(default = "default_horizon")]
    horizon: i64,
    #[serde(default = "default_state_weights")]
    state_weights: Vec<f64>,
    #[serde(default = "default_input_weights")]
    input_weights: Vec<f64>,
    #[serde(default = "default_rate_weights")]
    rate_weights: Vec<f64>,
    #[serde(default = "default_terminal_weights")]
    terminal_weights: Vec<f64>,
    #[serde(default = "default_max_iterations")]
    max_iterations: i64,
    #[serde(default = "default_time_limit")]
    time_limit: f64,
}

impl Default for NmpcFile {
    fn default() -> Self {
        Self {
            speed: default_speed(),
            max_lateral_acceleration: default_lateral(),
            horizon: default_horizon(),
            state_weights: default_state_weights(),
            input_weights: default_input_weights(),
            rate_weights: default_rate_weights(),
            terminal_weights: default_terminal_weights(),
            max_iterations: default_max_iterations(),
            time_limit: default_time_limit(),
        }
    }
}

fn default_speed() -> f64 {
    1.0
}
fn default_lateral() -> f64 {
    0.5
}
fn default_horizon() -> i64 {
    10
}
fn default_state_weights() -> Vec<f64> {
    vec![1.0, 1.0, 0.5]
}
fn default_input_weights() -> Vec<f64> {
    vec![0.01, 0.01]
}
fn default_rate_weights() -> Vec<f64> {
    vec![0.1, 1.0]
}
fn default_terminal_weights() -> Vec<f64> {
    vec![1.0, 1.0, 0.5]
}
fn default_max_iterations() -> i64 {
    20
}
fn default_time_limit() -> f64 {
    0.05
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PathFile {
    file: Option<PathBuf>,
    waypoints: Option<Vec<Vec<f64>>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RunFile {
    #[serde(default = "default_out")]
    out: PathBuf,
    #[serde(default = "default_start_delay")]
    start_delay: f64,
    #[serde(default = "default_vio_timeout")]
    vio_timeout: f64,
    #[serde(default = "default_link_timeout")]
    link_timeout: f64,
    #[serde(default = "default_encoder_timeout")]
    encoder_timeout: f64,
    #[serde(default = "default_encoder_stale")]
    encoder_stale: f64,
    #[serde(default = "default_link_lost")]
    link_lost: f64,
    #[serde(default = "default_stop_timeout")]
    stop_timeout: f64,
    duration: Option<f64>,
}

impl Default for RunFile {
    fn default() -> Self {
        Self {
            out: default_out(),
            start_delay: default_start_delay(),
            vio_timeout: default_vio_timeout(),
            link_timeout: default_link_timeout(),
            encoder_timeout: default_encoder_timeout(),
            encoder_stale: default_encoder_stale(),
            link_lost: default_link_lost(),
            stop_timeout: default_stop_timeout(),
            duration: None,
        }
    }
}

fn default_out() -> PathBuf {
    PathBuf::from("ev-drive-run")
}
fn default_start_delay() -> f64 {
    2.0
}
fn default_vio_timeout() -> f64 {
    10.0
}
fn default_link_timeout() -> f64 {
    3.0
}
fn default_encoder_timeout() -> f64 {
    3.0
}
fn default_encoder_stale() -> f64 {
    0.5
}
fn default_link_lost() -> f64 {
    0.5
}
fn default_stop_timeout() -> f64 {
    0.5
}

// ---------------------------------------------------------------------------------------------
// The validated configuration.
// ---------------------------------------------------------------------------------------------

/// A serial port: its device path and baud rate.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Port {
    /// Device path (`/dev/ttyUSB0`, a `/dev/serial/by-id/…` link, or a pseudo-terminal).
    pub path: String,
    /// Baud rate.
    pub baud: u32,
}

/// The car's geometry and the envelope of its commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vehicle {
    /// Left rear wheel radius, m.
    pub wheel_radius_left: f64,
    /// Right rear wheel radius, m.
    pub wheel_radius_right: f64,
    /// Rear track (distance between the rear wheels' contact points), m.
    pub track: f64,
    /// Encoder counts per wheel revolution.
    pub counts_per_rev: f64,
    /// Wheelbase, m (the NMPC's bicycle model).
    pub wheelbase: f64,
    /// Highest speed command, m/s.
    pub max_speed: f64,
    /// Largest steering angle, rad.
    pub max_steering_angle: f64,
    /// Largest steering rate, rad/s.
    pub max_steering_rate: f64,
}

/// The camera source.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraSource {
    /// A EuRoC-layout folder (`mav0/` with `cam0/`, `cam1/`, `imu0/`), replayed in real time.
    Euroc {
        /// The `mav0` folder.
        folder: PathBuf,
    },
    /// A UVC side-by-side stereo camera (the ZED): one V4L2 device, a `2W × H` YUYV image.
    Uvc {
        /// The V4L2 device (`/dev/video0`).
        device: PathBuf,
        /// Width of the side-by-side image (both cameras), px.
        width: u32,
        /// Height, px.
        height: u32,
        /// Frame rate asked of the camera, Hz.
        fps: u32,
        /// Highest rate frames are handed to the VIO, Hz (faster frames are dropped).
        max_rate: f64,
        /// Time from a frame's exposure to its arrival on the host, s (subtracted from the
        /// arrival time: the V4L2 crate exposes no buffer timestamps).
        latency: f64,
    },
}

/// Where IMU samples come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImuChoice {
    /// The camera source's own IMU (a EuRoC folder's `imu0`).
    Camera,
    /// No IMU: the VIO is off and the EKF runs on the wheels alone.
    None,
}

/// The NMPC's tuning, as far as the stack exposes it.
#[derive(Debug, Clone, PartialEq)]
pub struct NmpcTuning {
    /// Cruise speed of the path, m/s.
    pub speed: f64,
    /// Lateral acceleration limit of the speed profile, m/s².
    pub max_lateral_acceleration: f64,
    /// Prediction horizon, steps of 0.1 s.
    pub horizon: usize,
    /// Weights of the x, y and heading errors.
    pub state_weights: [f64; 3],
    /// Weights of the speed and steering inputs against their reference.
    pub input_weights: [f64; 2],
    /// Weights of the speed and steering changes per step.
    pub rate_weights: [f64; 2],
    /// Terminal weights of the x, y and heading errors.
    pub terminal_weights: [f64; 3],
    /// SQP iterations per solve.
    pub max_iterations: usize,
    /// Time limit of one solve, s.
    pub time_limit: f64,
}

/// Timeouts and limits of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSettings {
    /// The run folder.
    pub out: PathBuf,
    /// Time at rest after start-up before engaging (the VIO initialises from still IMU data), s.
    pub start_delay: f64,
    /// Engage without the VIO when it has not initialised this long after start-up, s.
    pub vio_timeout: f64,
    /// Fatal when the PCU link is not up this long after start-up, s.
    pub link_timeout: f64,
    /// Fatal when no encoder frame arrived this long after start-up, s.
    pub encoder_timeout: f64,
    /// Fatal when the encoder board is silent this long while driving, s.
    pub encoder_stale: f64,
    /// Fatal when the PCU link is lost this long while driving, s.
    pub link_lost: f64,
    /// How long to wait for the PCU to acknowledge the stop, s.
    pub stop_timeout: f64,
    /// End the run after this many seconds (`None`: at the path's end).
    pub duration: Option<f64>,
}

/// The validated configuration of `ev-drive`.
#[derive(Debug, Clone)]
pub struct DriveConfig {
    /// Name of the configuration file (for messages).
    pub name: String,
    /// The PCU's serial port.
    pub pcu: Port,
    /// The encoder board's serial port.
    pub encoder_board: Port,
    /// Geometry and command envelope.
    pub vehicle: Vehicle,
    /// The two cameras and `T_cam1_cam0`.
    pub cameras: (Camera, Camera, Isometry3<f64>),
    /// `T_base_cam0`: maps cam0 points into `base_link` (= the IMU frame).
    pub t_base_cam0: Isometry3<f64>,
    /// Where the calibration came from (for the start-up message).
    pub calibration_name: String,
    /// The camera source.
    pub camera: CameraSource,
    /// The IMU source.
    pub imu: ImuChoice,
    /// The EKF's YAML text.
    pub ekf_yaml: String,
    /// Its name (file path or `built-in`).
    pub ekf_yaml_name: String,
    /// The NMPC tuning.
    pub nmpc: NmpcTuning,
    /// The path to drive.
    pub course: Course,
    /// Where the path came from.
    pub course_name: String,
    /// Run settings.
    pub run: RunSettings,
}

/// A refused value: `key` = `value`: `why`.
fn bad(file: &str, key: &str, value: impl std::fmt::Display, why: &str) -> AppError {
    AppError::Config {
        file: file.to_string(),
        reason: format!("`{key}` = {value}: {why}"),
    }
}

/// Checks `lo < v ≤ hi` (or `lo ≤ v` when `inclusive_lo`), finite.
fn in_range(
    file: &str,
    key: &str,
    v: f64,
    lo: f64,
    hi: f64,
    inclusive_lo: bool,
    unit: &str,
) -> Result<f64, AppError> {
    let ok = v.is_finite() && (if inclusive_lo { v >= lo } else { v > lo }) && v <= hi;
    if ok {
        Ok(v)
    } else {
        let lo_s = if inclusive_lo { "≥" } else { ">" };
        Err(bad(
            file,
            key,
            v,
            &format!("must be a finite number {lo_s} {lo} and ≤ {hi} {unit}"),
        ))
    }
}

fn resolve(base: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

fn port(file: &str, table: &str, p: &PortFile) -> Result<Port, AppError> {
    if p.port.trim().is_empty() {
        return Err(bad(
            file,
            &format!("{table}.port"),
            "\"\"",
            "must name a serial device",
        ));
    }
    if !(1200..=4_000_000).contains(&p.baud) {
        return Err(bad(
            file,
            &format!("{table}.baud"),
            p.baud,
            "must be a baud rate from 1200 to 4000000",
        ));
    }
    Ok(Port {
        path: p.port.clone(),
        baud: p.baud as u32,
    })
}

fn weights<const N: usize>(file: &str, key: &str, v: &[f64]) -> Result<[f64; N], AppError> {
    let shown = format!("{v:?}");
    if v.len() != N {
        return Err(bad(file, key, shown, &format!("must list {N} weights")));
    }
    let mut out = [0.0; N];
    for (o, w) in out.iter_mut().zip(v) {
        if !(w.is_finite() && *w >= 0.0) {
            return Err(bad(file, key, shown, "weights must be finite and ≥ 0"));
        }
        *o = *w;
    }
    Ok(out)
}

fn load_sensor_yaml(
    file: &str,
    key: &str,
    path: &Path,
) -> Result<(Camera, Isometry3<f64>), AppError> {
    let cam = msckf::load_euroc_camera(path)
        .map_err(|e| bad(file, key, format!("\"{}\"", path.display()), &e.to_string()))?;
    match cam.camera {
        msckf::Camera::RadialTangential(c) => Ok((c, cam.t_body_sensor)),
        msckf::Camera::Equidistant(_) => Err(bad(
            file,
            key,
            format!("\"{}\"", path.display()),
            "an equidistant (fisheye) camera: the stack's front end takes radial-tangential (pinhole) calibrations",
        )),
    }
}

impl DriveConfig {
    /// Reads and validates a configuration file.
    ///
    /// # Errors
    /// [`AppError::Io`] when the file cannot be read; otherwise as [`DriveConfig::from_toml`].
    pub fn load(path: &Path) -> Result<Self, AppError> {
        let text = std::fs::read_to_string(path).map_err(|e| AppError::Io {
            path: path.display().to_string(),
            source: e,
        })?;
        let base = path
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        Self::from_toml(&text, &path.display().to_string(), &base)
    }

    /// Parses and validates configuration text named `name`; relative paths are resolved
    /// against `base`. Files it names (calibration, EKF YAML, path) are read now.
    ///
    /// # Errors
    /// [`AppError::Config`] naming the key for an unknown key, a missing key, a value of the
    /// wrong type or out of range (the key, the value, why); [`AppError::Io`] or
    /// [`AppError::Path`] naming the file when a file it names cannot be read or parsed.
    pub fn from_toml(text: &str, name: &str, base: &Path) -> Result<Self, AppError> {
        let f: FileConfig = toml::from_str(text).map_err(|e| AppError::Config {
            file: name.to_string(),
            reason: e.to_string().trim_end().to_string(),
        })?;
        let file = name;
        let pcu = port(file, "pcu", &f.pcu)?;
        let encoder_board = port(file, "encoder_board", &f.encoder_board)?;

        let v = &f.vehicle;
        let vehicle = Vehicle {
            wheel_radius_left: in_range(
                file,
                "vehicle.wheel_radius_left",
                v.wheel_radius_left,
                0.0,
                2.0,
                false,
                "m",
            )?,
            wheel_radius_right: in_range(
                file,
                "vehicle.wheel_radius_right",
                v.wheel_radius_right,
                0.0,
                2.0,
                false,
                "m",
            )?,
            track: in_range(file, "vehicle.track", v.track, 0.0, 5.0, false, "m")?,
            counts_per_rev: in_range(
                file,
                "vehicle.counts_per_rev",
                v.counts_per_rev,
                0.0,
                1e7,
                false,
                "counts",
            )?,
            wheelbase: in_range(
                file,
                "vehicle.wheelbase",
                v.wheelbase,
                0.0,
                10.0,
                false,
                "m",
            )?,
            max_speed: in_range(
                file,
                "vehicle.max_speed",
                v.max_speed,
                0.0,
                10.0,
                false,
                "m/s",
            )?,
            max_steering_angle: in_range(
                file,
                "vehicle.max_steering_angle",
                v.max_steering_angle,
                0.0,
                1.2,
                false,
                "rad",
            )?,
            max_steering_rate: in_range(
                file,
                "vehicle.max_steering_rate",
                v.max_steering_rate,
                0.0,
                10.0,
                false,
                "rad/s",
            )?,
        };

        // Cameras.
        let c = &f.calibration;
        let (cameras, t_base_cam0, calibration_name) = match c.cameras {
            CamerasKind::ZedVga => {
                for (key, p) in [("calibration.cam0", &c.cam0), ("calibration.cam1", &c.cam1)] {
                    if let Some(p) = p {
                        return Err(bad(
                            file,
                            key,
                            format!("\"{}\"", p.display()),
                            "is only read with `calibration.cameras` = \"sensor-yaml\" (it is \"zed-vga\")",
                        ));
                    }
                }
                let cams = msckf::sim::zed_vga_cameras()
                    .map_err(|e| AppError::setup("msckf camera", e))?;
                (
                    cams,
                    crate::car::camera_mount(),
                    "built-in ZED VGA (672×376)".to_string(),
                )
            }
            CamerasKind::SensorYaml => {
                let mut got = Vec::with_capacity(2);
                for (key, p) in [("calibration.cam0", &c.cam0), ("calibration.cam1", &c.cam1)] {
                    let Some(p) = p else {
                        return Err(AppError::Config {
                            file: file.to_string(),
                            reason: format!(
                                "`{key}` is missing: `calibration.cameras` = \"sensor-yaml\" needs the paths of cam0's and cam1's sensor.yaml"
                            ),
                        });
                    };
                    got.push(load_sensor_yaml(file, key, &resolve(base, p))?);
                }
                let (c1, t_b_c1) = got
                    .pop()
                    .ok_or_else(|| AppError::setup("calibration", "cam1"))?;
                let (c0, t_b_c0) = got
                    .pop()
                    .ok_or_else(|| AppError::setup("calibration", "cam0"))?;
                if msckf::CameraModel::resolution(&c0) != msckf::CameraModel::resolution(&c1) {
                    return Err(bad(
                        file,
                        "calibration.cam1",
                        format!("{:?}", msckf::CameraModel::resolution(&c1)),
                        &format!(
                            "its resolution differs from cam0's {:?}",
                            msckf::CameraModel::resolution(&c0)
                        ),
                    ));
                }
                let t_c1_c0 = t_b_c1.inverse() * t_b_c0;
                let name = format!(
                    "{} and {}",
                    c.cam0
                        .as_ref()
                        .map_or(String::new(), |p| p.display().to_string()),
                    c.cam1
                        .as_ref()
                        .map_or(String::new(), |p| p.display().to_string())
                );
                ((c0, c1, t_c1_c0), t_b_c0, name)
            }
        };

        // Camera source.
        let camera = match f.camera.source {
            SourceKind::Euroc => {
                if f.camera.uvc.is_some() {
                    return Err(AppError::Config {
                        file: file.to_string(),
                        reason: "`camera.uvc` is given but `camera.source` = \"euroc\": remove one"
                            .into(),
                    });
                }
                let e = f.camera.euroc.as_ref().ok_or_else(|| AppError::Config {
                    file: file.to_string(),
                    reason:
                        "`camera.source` = \"euroc\" needs a `[camera.euroc]` table with `folder`"
                            .into(),
                })?;
                CameraSource::Euroc {
                    folder: resolve(base, &e.folder),
                }
            }
            SourceKind::Uvc => {
                if f.camera.euroc.is_some() {
                    return Err(AppError::Config {
                        file: file.to_string(),
                        reason: "`camera.euroc` is given but `camera.source` = \"uvc\": remove one"
                            .into(),
                    });
                }
                let u = f.camera.uvc.as_ref().ok_or_else(|| AppError::Config {
                    file: file.to_string(),
                    reason: "`camera.source` = \"uvc\" needs a `[camera.uvc]` table with `device`"
                        .into(),
                })?;
                if !cfg!(feature = "uvc") {
                    return Err(bad(
                        file,
                        "camera.source",
                        "\"uvc\"",
                        "this ev-drive was built without the `uvc` feature (cargo build -p evkit-apps --features uvc)",
                    ));
                }
                if !(2..=8192).contains(&u.width) || u.width % 2 != 0 {
                    return Err(bad(
                        file,
                        "camera.uvc.width",
                        u.width,
                        "must be an even number of pixels from 2 to 8192 (both images side by side)",
                    ));
                }
                if !(1..=8192).contains(&u.height) {
                    return Err(bad(
                        file,
                        "camera.uvc.height",
                        u.height,
                        "must be from 1 to 8192 pixels",
                    ));
                }
                if !(1..=1000).contains(&u.fps) {
                    return Err(bad(
                        file,
                        "camera.uvc.fps",
                        u.fps,
                        "must be from 1 to 1000 Hz",
                    ));
                }
                let max_rate = in_range(
                    file,
                    "camera.uvc.max_rate",
                    u.max_rate,
                    0.0,
                    1000.0,
                    false,
                    "Hz",
                )?;
                let latency = match u.latency {
                    Some(l) => in_range(file, "camera.uvc.latency", l, 0.0, 1.0, true, "s")?,
                    None => 1.0 / u.fps as f64,
                };
                let (w, h) = msckf::CameraModel::resolution(&cameras.0);
                if (u.width as u32 / 2, u.height as u32) != (w, h) {
                    return Err(bad(
                        file,
                        "camera.uvc.width",
                        u.width,
                        &format!(
                            "each half ({}×{}) must match the calibration's {w}×{h}",
                            u.width / 2,
                            u.height
                        ),
                    ));
                }
                CameraSource::Uvc {
                    device: u.device.clone(),
                    width: u.width as u32,
                    height: u.height as u32,
                    fps: u.fps as u32,
                    max_rate,
                    latency,
                }
            }
        };

        let imu = match (f.imu.source, &camera) {
            (ImuKind::Ellipse2N, _) => {
                return Err(bad(
                    file,
                    "imu.source",
                    "\"ellipse2-n\"",
                    "the SBG Ellipse2-N's serial protocol is not implemented in vehicle-hal; use \"camera\" (a EuRoC folder's imu0) or \"none\"",
                ));
            }
            (ImuKind::Camera, CameraSource::Uvc { .. }) => {
                return Err(bad(
                    file,
                    "imu.source",
                    "\"camera\"",
                    "a UVC camera carries no IMU; use \"none\" (the VIO is then off and the EKF runs on the wheels)",
                ));
            }
            (ImuKind::Auto | ImuKind::Camera, CameraSource::Euroc { .. }) => ImuChoice::Camera,
            (ImuKind::Auto, CameraSource::Uvc { .. }) | (ImuKind::None, _) => ImuChoice::None,
        };

        let (ekf_yaml, ekf_yaml_name) = match &f.ekf.yaml {
            Some(p) => {
                let p = resolve(base, p);
                let text = std::fs::read_to_string(&p).map_err(|e| {
                    bad(
                        file,
                        "ekf.yaml",
                        format!("\"{}\"", p.display()),
                        &e.to_string(),
                    )
                })?;
                (text, p.display().to_string())
            }
            None => (
                EKF_CAR_YAML.to_string(),
                "built-in examples/config/ekf_car.yaml".to_string(),
            ),
        };

        let n = &f.nmpc;
        let nmpc = NmpcTuning {
            speed: in_range(
                file,
                "nmpc.speed",
                n.speed,
                0.0,
                vehicle.max_speed,
                false,
                "m/s (vehicle.max_speed)",
            )?,
            max_lateral_acceleration: in_range(
                file,
                "nmpc.max_lateral_acceleration",
                n.max_lateral_acceleration,
                0.0,
                10.0,
                false,
                "m/s²",
            )?,
            horizon: if (1..=100).contains(&n.horizon) {
                n.horizon as usize
            } else {
                return Err(bad(
                    file,
                    "nmpc.horizon",
                    n.horizon,
                    "must be from 1 to 100 steps of 0.1 s",
                ));
            },
            state_weights: weights(file, "nmpc.state_weights", &n.state_weights)?,
            input_weights: weights(file, "nmpc.input_weights", &n.input_weights)?,
            rate_weights: weights(file, "nmpc.rate_weights", &n.rate_weights)?,
            terminal_weights: weights(file, "nmpc.terminal_weights", &n.terminal_weights)?,
            max_iterations: if (1..=1000).contains(&n.max_iterations) {
                n.max_iterations as usize
            } else {
                return Err(bad(
                    file,
                    "nmpc.max_iterations",
                    n.max_iterations,
                    "must be from 1 to 1000",
                ));
            },
            time_limit: in_range(
                file,
                "nmpc.time_limit",
                n.time_limit,
                0.0,
                0.1,
                false,
                "s (the control period)",
            )?,
        };

        let (course, course_name) = match (&f.path.file, &f.path.waypoints) {
            (Some(_), Some(_)) => {
                return Err(AppError::Config {
                    file: file.to_string(),
                    reason: "`path.file` and `path.waypoints` are both given: keep one".into(),
                });
            }
            (None, None) => {
                return Err(AppError::Config {
                    file: file.to_string(),
                    reason:
                        "`path` needs `file` (a CSV with a header x,y) or `waypoints` ([[x, y], …])"
                            .into(),
                });
            }
            (Some(p), None) => {
                let p = resolve(base, p);
                (Course::load(&p)?, p.display().to_string())
            }
            (None, Some(w)) => {
                let mut csv = String::from("x,y\n");
                for (i, p) in w.iter().enumerate() {
                    if p.len() != 2 || !p.iter().all(|v| v.is_finite()) {
                        return Err(bad(
                            file,
                            &format!("path.waypoints[{i}]"),
                            format!("{p:?}"),
                            "must be [x, y] in metres, finite",
                        ));
                    }
                    csv.push_str(&format!("{},{}\n", p[0], p[1]));
                }
                let c =
                    Course::from_csv(&csv, &format!("{file}: path.waypoints")).map_err(|e| {
                        AppError::Config {
                            file: file.to_string(),
                            reason: format!("`path.waypoints`: {e}"),
                        }
                    })?;
                (c, "path.waypoints".to_string())
            }
        };

        let r = &f.run;
        let run = RunSettings {
            out: resolve(base, &r.out),
            start_delay: in_range(file, "run.start_delay", r.start_delay, 0.0, 60.0, true, "s")?,
            vio_timeout: in_range(
                file,
                "run.vio_timeout",
                r.vio_timeout,
                0.0,
                600.0,
                true,
                "s",
            )?,
            link_timeout: in_range(
                file,
                "run.link_timeout",
                r.link_timeout,
                0.0,
                60.0,
                false,
                "s",
            )?,
            encoder_timeout: in_range(
                file,
                "run.encoder_timeout",
                r.encoder_timeout,
                0.0,
                60.0,
                false,
                "s",
            )?,
            encoder_stale: in_range(
                file,
                "run.encoder_stale",
                r.encoder_stale,
                0.0,
                5.0,
                false,
                "s",
            )?,
            link_lost: in_range(file, "run.link_lost", r.link_lost, 0.0, 5.0, false, "s")?,
            stop_timeout: in_range(
                file,
                "run.stop_timeout",
                r.stop_timeout,
                0.0,
                10.0,
                false,
                "s",
            )?,
            duration: match r.duration {
                Some(d) => Some(in_range(
                    file,
                    "run.duration",
                    d,
                    0.0,
                    86_400.0,
                    false,
                    "s",
                )?),
                None => None,
            },
        };
        if run.vio_timeout < run.start_delay {
            return Err(bad(
                file,
                "run.vio_timeout",
                run.vio_timeout,
                &format!("must be ≥ `run.start_delay` = {}", run.start_delay),
            ));
        }

        Ok(Self {
            name: name.to_string(),
            pcu,
            encoder_board,
            vehicle,
            cameras,
            t_base_cam0,
            calibration_name,
            camera,
            imu,
            ekf_yaml,
            ekf_yaml_name,
            nmpc,
            course,
            course_name,
            run,
        })
    }

    /// The command envelope of the PCU driver.
    pub fn command_limits(&self) -> vehicle_hal::command::CommandLimits {
        vehicle_hal::command::CommandLimits {
            min_speed: 0.0,
            max_speed: self.vehicle.max_speed,
            max_steering_angle: self.vehicle.max_steering_angle,
            max_steering_rate: self.vehicle.max_steering_rate,
            max_brake: 1.0,
        }
    }

    /// The stack's configuration: the simulation's ([`crate::sim::default_stack_config`]) with
    /// this file's geometry, cameras, EKF YAML, NMPC tuning and path.
    ///
    /// # Errors
    /// [`AppError::Config`] when a crate refuses a value the file gave (naming the key).
    pub fn stack_config(&self) -> Result<StackConfig, AppError> {
        let file = self.name.as_str();
        let mut s = crate::sim::default_stack_config(&self.course)?;
        let v = &self.vehicle;
        s.odometer.geometry = wheel_odom::Geometry::try_from(wheel_odom::GeometryParams {
            left_radius: v.wheel_radius_left,
            right_radius: v.wheel_radius_right,
            track_width: v.track,
            ticks_per_rev: v.counts_per_rev,
            gear_ratio: 1.0,
        })
        .map_err(|e| AppError::Config {
            file: file.to_string(),
            reason: format!("`vehicle`: {e}"),
        })?;
        s.cameras = self.cameras;
        s.filter = msckf::MsckfConfig::ground_vehicle(self.t_base_cam0, self.cameras.2);
        s.ekf_yaml = self.ekf_yaml.clone();
        s.ekf_yaml_name = self.ekf_yaml_name.clone();
        let n = &self.nmpc;
        let model =
            nmpc::KinematicBicycle::new(v.wheelbase, nmpc::Integrator::Euler).map_err(|e| {
                AppError::Config {
                    file: file.to_string(),
                    reason: format!("`vehicle.wheelbase`: {e}"),
                }
            })?;
        let config = nmpc::OcpConfig {
            dt: 0.1,
            horizon: n.horizon,
            control_horizon: None,
            weights: nmpc::Weights {
                state: n.state_weights.to_vec(),
                input: n.input_weights.to_vec(),
                rate: n.rate_weights.to_vec(),
                terminal: n.terminal_weights.to_vec(),
            },
            bounds: nmpc::Bounds {
                u_min: vec![0.0, -v.max_steering_angle],
                u_max: vec![v.max_speed, v.max_steering_angle],
                rate_max: vec![None, Some(v.max_steering_rate)],
                state: None,
            },
        };
        s.ocp = nmpc::Ocp::new(model, config).map_err(|e| AppError::Config {
            file: file.to_string(),
            reason: format!("`nmpc`: {e}"),
        })?;
        s.solve.max_iter = n.max_iterations;
        s.solve.time_limit = Some(n.time_limit);
        s.speed = n.speed;
        s.max_lateral_acceleration = n.max_lateral_acceleration;
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
[pcu]
port = "/dev/ttyUSB0"
[encoder_board]
port = "/dev/ttyACM0"
baud = 57600
[vehicle]
wheel_radius_left = 0.27
wheel_radius_right = 0.271
track = 0.975
counts_per_rev = 100
wheelbase = 1.0
[camera]
source = "euroc"
[camera.euroc]
folder = "mav0"
[path]
waypoints = [[0.0, 0.0], [8.0, 0.0], [12.0, 2.0]]
"#;

    fn parse(text: &str) -> Result<DriveConfig, AppError> {
        DriveConfig::from_toml(text, "t.toml", Path::new("/base"))
    }

    fn err(text: &str) -> String {
        parse(text).expect_err("refused").to_string()
    }

    #[test]
    fn a_minimal_file_gets_the_documented_defaults() {
        let c = parse(MINIMAL).unwrap();
        assert_eq!(
            c.pcu,
            Port {
                path: "/dev/ttyUSB0".into(),
                baud: 115_200
            }
        );
        assert_eq!(c.encoder_board.baud, 57_600);
        assert_eq!(
            c.camera,
            CameraSource::Euroc {
                folder: PathBuf::from("/base/mav0")
            }
        );
        assert_eq!(c.imu, ImuChoice::Camera);
        assert_eq!(c.run.out, PathBuf::from("/base/ev-drive-run"));
        assert_eq!(c.nmpc.horizon, 10);
        assert_eq!(c.course.waypoints.len(), 3);
        assert_eq!(c.vehicle.max_steering_rate, 0.42);
        let s = c.stack_config().unwrap();
        assert_eq!(s.odometer.geometry.right_radius(), 0.271);
        assert_eq!(s.ocp.horizon(), 10);
        assert_eq!(s.solve.time_limit, Some(0.05));
    }

    #[test]
    fn an_unknown_key_is_named() {
        let e = err(&MINIMAL.replace("track = 0.975", "trak = 0.975"));
        assert!(e.contains("trak"), "{e}");
        let e = err(&format!("{MINIMAL}\n[run]\nstart_dealy = 1.0\n"));
        assert!(e.contains("start_dealy"), "{e}");
        let e = err(&format!("{MINIMAL}\n[gnss]\nport = \"x\"\n"));
        assert!(e.contains("gnss"), "{e}");
    }

    #[test]
    fn bad_values_name_the_key_the_value_and_why() {
        for (from, to, key) in [
            (
                "wheel_radius_left = 0.27",
                "wheel_radius_left = -0.27",
                "vehicle.wheel_radius_left",
            ),
            ("track = 0.975", "track = nan", "vehicle.track"),
            (
                "counts_per_rev = 100",
                "counts_per_rev = 0",
                "vehicle.counts_per_rev",
            ),
            ("baud = 57600", "baud = 12", "encoder_board.baud"),
            ("port = \"/dev/ttyUSB0\"", "port = \"\"", "pcu.port"),
        ] {
            let e = err(&MINIMAL.replace(from, to));
            assert!(e.contains(key), "{key}: {e}");
            assert!(e.contains("must"), "{key}: {e}");
        }
        let e = err(&format!("{MINIMAL}\n[nmpc]\nspeed = 3.0\n"));
        assert!(e.contains("nmpc.speed") && e.contains("3"), "{e}");
        let e = err(&format!("{MINIMAL}\n[nmpc]\nstate_weights = [1.0, 2.0]\n"));
        assert!(
            e.contains("nmpc.state_weights") && e.contains("3 weights"),
            "{e}"
        );
        let e = err(&format!("{MINIMAL}\n[nmpc]\ntime_limit = 0.5\n"));
        assert!(e.contains("nmpc.time_limit"), "{e}");
        let e = err(&format!(
            "{MINIMAL}\n[run]\nvio_timeout = 1.0\nstart_delay = 2.0\n"
        ));
        assert!(e.contains("run.vio_timeout"), "{e}");
        let e = err(&MINIMAL.replace("[8.0, 0.0]", "[8.0]"));
        assert!(e.contains("path.waypoints[1]"), "{e}");
        let e = err(&MINIMAL.replace("wheelbase = 1.0", "wheelbase = \"long\""));
        assert!(e.contains("wheelbase"), "{e}");
    }

    #[test]
    fn choices_that_do_not_fit_together_are_explained() {
        let e = err(&format!("{MINIMAL}\n[imu]\nsource = \"ellipse2-n\"\n"));
        assert!(
            e.contains("imu.source") && e.contains("not implemented"),
            "{e}"
        );
        let e = err(&format!("{MINIMAL}\n[calibration]\ncam0 = \"a.yaml\"\n"));
        assert!(
            e.contains("calibration.cam0") && e.contains("sensor-yaml"),
            "{e}"
        );
        let e = err(&format!(
            "{MINIMAL}\n[calibration]\ncameras = \"sensor-yaml\"\n"
        ));
        assert!(
            e.contains("calibration.cam0") && e.contains("missing"),
            "{e}"
        );
        let e = err(&format!(
            "{MINIMAL}\n[calibration]\ncameras = \"sensor-yaml\"\ncam0 = \"/nope/cam0.yaml\"\ncam1 = \"/nope/cam1.yaml\"\n"
        ));
        assert!(
            e.contains("calibration.cam0") && e.contains("/nope/cam0.yaml"),
            "{e}"
        );
        let e = err(&MINIMAL.replace("source = \"euroc\"", "source = \"usb\""));
        assert!(e.contains("usb"), "{e}");
        let e = err(&MINIMAL.replace("[camera.euroc]\nfolder = \"mav0\"", ""));
        assert!(e.contains("[camera.euroc]"), "{e}");
        let e = err(&format!("{MINIMAL}\n[ekf]\nyaml = \"/nope/ekf.yaml\"\n"));
        assert!(
            e.contains("ekf.yaml") && e.contains("/nope/ekf.yaml"),
            "{e}"
        );
        let e = err(&MINIMAL.replace(
            "waypoints = [[0.0, 0.0], [8.0, 0.0], [12.0, 2.0]]",
            "file = \"/nope/course.csv\"",
        ));
        assert!(e.contains("/nope/course.csv"), "{e}");
    }

    #[test]
    fn uvc_needs_its_feature_and_no_camera_imu() {
        let uvc = MINIMAL.replace(
            "source = \"euroc\"\n[camera.euroc]\nfolder = \"mav0\"",
            "source = \"uvc\"\n[camera.uvc]\ndevice = \"/dev/video0\"",
        );
        if cfg!(feature = "uvc") {
            let c = parse(&uvc).unwrap();
            assert_eq!(c.imu, ImuChoice::None);
            assert!(matches!(
                c.camera,
                CameraSource::Uvc {
                    width: 1344,
                    height: 376,
                    ..
                }
            ));
            let e = err(&format!("{uvc}\n[imu]\nsource = \"camera\"\n"));
            assert!(e.contains("imu.source") && e.contains("no IMU"), "{e}");
            let e = err(&uvc.replace(
                "device = \"/dev/video0\"",
                "device = \"/dev/video0\"\nwidth = 1343",
            ));
            assert!(e.contains("camera.uvc.width"), "{e}");
        } else {
            let e = err(&uvc);
            assert!(e.contains("camera.source") && e.contains("uvc"), "{e}");
        }
    }
}
