//! Runs the stereo VIO (front end + MSCKF) on a EuRoC MAV folder or a ROS 2 bag and writes the
//! body (IMU) trajectory as TUM and/or as a ROS 2 bag.
//!
//! ```text
//! cargo run --release -p msckf --example euroc -- path/to/mav0 --out traj.tum [--config msckf.yaml] [--max-frames N]
//! cargo run --release -p msckf --example euroc -- path/to/mav0 --out traj.tum --bag run.mcap
//! cargo run --release -p msckf --example euroc -- --bag recorded.mcap --calibration path/to/mav0 \
//!     [--left-topic /cam0/image_raw --right-topic /cam1/image_raw --imu-topic /imu0] \
//!     --out traj.tum [--bag-out run.mcap [--bag-images]]
//! ```
//!
//! A EuRoC folder: reads `cam0/`, `cam1/`, `imu0/` and the two `sensor.yaml`. A ROS 2 bag
//! (rosbag2 MCAP, `--bag` without a folder): reads two image topics (`sensor_msgs/Image` in
//! `mono8`, `8UC1`, `mono16`, `16UC1`, `rgb8`, `bgr8`, `rgba8`, `bgra8`, or
//! `sensor_msgs/CompressedImage` jpeg/png) and a `sensor_msgs/Imu` topic by their header stamps,
//! pairing left and right images within `--stereo-tolerance-ms`; the cameras come from the
//! EuRoC-style `sensor.yaml` files of `--calibration DIR` (`DIR/cam0/sensor.yaml` and
//! `DIR/cam1/sensor.yaml`, `DIR` a `mav0` folder or a folder laid out like one). A truncated
//! bag is used up to the damage, which is reported.
//!
//! The filter initialises itself from the first still second of IMU data; poses are written
//! from then on, one per stereo frame (`t x y z qx qy qz qw`, world z up). Prints the
//! per-frame time (median, p99) of the front end and of the filter and the mean number of
//! tracked features.
//!
//! The bag output (`--bag-out FILE`, or `--bag FILE` after a EuRoC folder) holds
//! `/odometry/vio` (`nav_msgs/Odometry`, `odom` → body, with the filter's covariances), `/tf`
//! (`odom` → body), `/tf_static` (body → `cam0`, body → `cam1`, latched), `/imu`
//! (`sensor_msgs/Imu`) and, with `--bag-images`, `/cam0/image_raw` and `/cam1/image_raw`
//! (`mono8`).
//!
//! `--config` takes a YAML file with an optional `frontend:` map (see
//! `FrontEndConfig::from_yaml_str`) and an optional `filter:` map (see
//! `MsckfConfig::from_yaml_str`); a file with neither is read as a filter configuration
//! (`VioConfig::from_yaml_str`; a bad key is reported with its path, e.g.
//! `filter.triangulation.max_depth`). `msckf/examples/config/euroc.yaml` is a commented sample.
//! The camera–IMU extrinsics always come from the `sensor.yaml` files.
//!
//! Camera failures can be simulated on any input (`--outage START_S:DURATION_S`,
//! `--drop-frames START_S:COUNT`, `--blank-frame START_S`; seconds after the first frame), and
//! `--frames-out FILE` writes a CSV row per frame with the features, the times and the filter's
//! pose and position/rotation covariances (see `--help`; `docs/benchmarks.md`, "Robustness
//! runs", uses them with the `consistency` tool).

#[path = "vio/bag_input.rs"]
mod bag_input;
#[path = "vio/bag_output.rs"]
mod bag_output;
#[path = "common/cli.rs"]
mod cli;
#[path = "vio/runner.rs"]
mod runner;

use bag_input::{Topics, open_bag};
use bag_output::BagOutput;
use clap::Parser;
use cli::{Failure, stats_ms};
use indicatif::{ProgressBar, ProgressStyle};
use msckf::CameraModel;
use msckf::dataset::{DatasetError, load_euroc_sequence_with};
use nalgebra::Vector3;
use runner::{
    Calibration, Events, FolderFrames, FrameRecord, FrameSource, Sink, StereoVio, build_vio,
    folder_imu, load_calibration,
};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

const ABOUT: &str = "Stereo visual-inertial odometry (FAST/KLT front end + MSCKF) on a EuRoC MAV \
folder or a ROS 2 bag (rosbag2 MCAP); writes the IMU (body) trajectory as TUM and/or as a ROS 2 bag.";

const LONG_ABOUT: &str = "Stereo visual-inertial odometry (FAST/KLT front end + MSCKF) on a EuRoC MAV \
folder or a ROS 2 bag (rosbag2 MCAP); writes the IMU (body) trajectory as TUM (`t x y z qx qy qz \
qw`, world z up, one pose per stereo frame once the filter has initialised from a still second \
of IMU data) and/or as a ROS 2 bag.

Input, one of:
  MAV0                 a EuRoC `mav0` folder (cam0/, cam1/, imu0/, cam0/sensor.yaml, cam1/sensor.yaml)
  --bag IN.mcap        a ROS 2 bag with two image topics (sensor_msgs/Image: mono8, 8UC1, mono16,
                       16UC1, rgb8, bgr8, rgba8, bgra8; or sensor_msgs/CompressedImage: jpeg, png)
                       and a sensor_msgs/Imu topic, read by header stamp; left and right images are
                       paired within --stereo-tolerance-ms. Needs --calibration DIR: the cameras
                       (intrinsics, distortion, resolution, T_BS) come from the EuRoC-style
                       DIR/cam0/sensor.yaml and DIR/cam1/sensor.yaml (DIR a `mav0` folder, its parent,
                       or any folder laid out so); the IMU noise comes from --config and
                       --imu-noise-scale, as for a folder.

Output, any of:
  --out FILE           the TUM trajectory
  --bag-out OUT.mcap   a ROS 2 bag: /odometry/vio (nav_msgs/Odometry, odom -> body frame, with the
                       filter's pose and twist covariance), /tf (odom -> body), /tf_static (body ->
                       cam0, body -> cam1 from the calibration, latched), /imu (sensor_msgs/Imu),
                       and with --bag-images /cam0/image_raw and /cam1/image_raw (mono8)
  --bag OUT.mcap       after a MAV0 folder, --bag names the bag to write (the same as --bag-out)
  --frames-out F.csv   one row per frame: t_ns, event (keep, drop, blank), processed (0/1), features,
                       tracked (kept from the previous frame), used (by the filter's updates),
                       front_ms, filter_ms, then once initialised the filter's t_state (s), position,
                       orientation (qw qx qy qz) and the upper triangles of its 3x3 position and
                       rotation covariances (m², rad², world frame) after the frame

Simulated camera failures, on any input (times in seconds after the first frame's stamp; each may
be repeated):
  --outage START_S:DURATION_S   drop every frame in [START_S, START_S + DURATION_S): no images,
                                the IMU samples are kept (the filter propagates through them)
  --drop-frames START_S:COUNT   drop COUNT consecutive frames from the first at or after START_S
  --blank-frame START_S         replace both images of the first frame at or after START_S by a
                                uniform gray image (level 128), a frame with no features
A dropped frame gets no pose in the TUM file or the bag; its --frames-out row holds the filter
propagated to the frame's last IMU sample. The runner prints how many frames were dropped and
blanked.";

const AFTER_HELP: &str = "Examples:
  euroc mav0 --out traj.tum
  euroc mav0 --out traj.tum --bag run.mcap
  euroc mav0 --out traj.tum --outage 40:10 --blank-frame 70 --drop-frames 90:10 --frames-out frames.csv
  euroc --bag recorded.mcap --calibration mav0 --left-topic /cam0/image_raw \
        --right-topic /cam1/image_raw --imu-topic /imu0 --out traj.tum --bag-out run.mcap";

/// Stereo VIO on a EuRoC sequence or a ROS 2 bag.
#[derive(Parser, Debug)]
#[command(version, about = ABOUT, long_about = LONG_ABOUT, after_help = AFTER_HELP)]
struct Args {
    /// The `mav0` folder of a EuRoC sequence (omit it to read a bag given with --bag).
    mav0: Option<PathBuf>,
    /// Output trajectory (TUM).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Without MAV0: the ROS 2 bag (MCAP) to read. After MAV0: the bag to write (as --bag-out).
    #[arg(long, value_name = "FILE")]
    bag: Option<PathBuf>,
    /// Write the run as a ROS 2 bag (MCAP).
    #[arg(long, value_name = "FILE")]
    bag_out: Option<PathBuf>,
    /// Also write the camera images (mono8) to the output bag (large).
    #[arg(long)]
    bag_images: bool,
    /// Frame of the body (the IMU) in the output bag: `imu`, or `base_link` when the IMU is
    /// the robot's base frame.
    #[arg(long, value_name = "NAME", default_value = "imu")]
    body_frame: String,
    /// Bag input: the folder holding cam0/sensor.yaml and cam1/sensor.yaml (EuRoC/Kalibr
    /// format), e.g. the sequence's `mav0`.
    #[arg(long, value_name = "DIR")]
    calibration: Option<PathBuf>,
    /// Bag input: the left (cam0) image topic.
    #[arg(long, value_name = "TOPIC", default_value = "/cam0/image_raw")]
    left_topic: String,
    /// Bag input: the right (cam1) image topic.
    #[arg(long, value_name = "TOPIC", default_value = "/cam1/image_raw")]
    right_topic: String,
    /// Bag input: the IMU topic.
    #[arg(long, value_name = "TOPIC", default_value = "/imu0")]
    imu_topic: String,
    /// Bag input: the largest stamp difference of a left and a right image taken together, ms.
    #[arg(long, value_name = "MS", default_value_t = 3.0)]
    stereo_tolerance_ms: f64,
    /// YAML configuration (`frontend:` and `filter:` sections).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Multiplies the IMU noise densities and random walks (the ADIS16448 datasheet values by
    /// default, or those of --config) by K. A real flight's IMU has errors the datasheet's
    /// white-noise figures leave out; on the semi-real V1_01 renders (real IMU) 10 gives a
    /// position NEES of 8-9 instead of 59-120 and a third to a half less ATE. Use 1 for
    /// simulated data whose IMU noise is exactly the configured one.
    #[arg(long, value_name = "K", default_value_t = 10.0, value_parser = parse_scale)]
    imu_noise_scale: f64,
    /// Process at most this many stereo frames.
    #[arg(long)]
    max_frames: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Stop at the first bad CSV row of the folder (exit code 2) instead of skipping it.
    #[arg(long)]
    strict: bool,
    /// Simulate a camera outage: drop every frame from START_S for DURATION_S seconds (after
    /// the first frame's stamp); the IMU samples are kept. May be repeated.
    #[arg(long, value_name = "START_S:DURATION_S", value_parser = parse_outage)]
    outage: Vec<(f64, f64)>,
    /// Drop a burst of COUNT consecutive frames from the first at or after START_S seconds
    /// (after the first frame's stamp); the IMU samples are kept. May be repeated.
    #[arg(long, value_name = "START_S:COUNT", value_parser = parse_drop)]
    drop_frames: Vec<(f64, usize)>,
    /// Replace both images of the first frame at or after START_S seconds (after the first
    /// frame's stamp) by a uniform gray image (level 128): a frame with no features. May be
    /// repeated.
    #[arg(long, value_name = "START_S", value_parser = parse_start)]
    blank_frame: Vec<f64>,
    /// Write one CSV row per frame (processed, dropped or blanked): its stamp, what was done
    /// to it, the features, the times, and the filter's pose and 3x3 position and rotation
    /// covariances after it (for a dropped frame: propagated through its IMU samples).
    #[arg(long, value_name = "FILE")]
    frames_out: Option<PathBuf>,
}

/// A positive, finite factor.
fn parse_scale(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("`{text}` is not a positive factor")),
    }
}

/// A non-negative number of seconds.
fn parse_start(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("`{text}` is not a non-negative number of seconds")),
    }
}

/// `START_S:DURATION_S`, both non-negative seconds, the duration positive.
fn parse_outage(text: &str) -> Result<(f64, f64), String> {
    let (a, b) = text
        .split_once(':')
        .ok_or_else(|| format!("`{text}` is not START_S:DURATION_S (e.g. 30:10)"))?;
    let start = parse_start(a)?;
    match b.trim().parse::<f64>() {
        Ok(d) if d.is_finite() && d > 0.0 => Ok((start, d)),
        _ => Err(format!(
            "`{text}`: the duration `{b}` is not a positive number of seconds"
        )),
    }
}

/// `START_S:COUNT`, the count a positive whole number.
fn parse_drop(text: &str) -> Result<(f64, usize), String> {
    let (a, b) = text
        .split_once(':')
        .ok_or_else(|| format!("`{text}` is not START_S:COUNT (e.g. 40:10)"))?;
    let start = parse_start(a)?;
    match b.trim().parse::<usize>() {
        Ok(n) if n > 0 => Ok((start, n)),
        _ => Err(format!(
            "`{text}`: the count `{b}` is not a positive whole number of frames"
        )),
    }
}

/// Header of `--frames-out`.
const FRAMES_HEADER: &str = "#t_ns,event,processed,features,tracked,used,front_ms,filter_ms,\
t_state,px,py,pz,qw,qx,qy,qz,p_xx,p_xy,p_xz,p_yy,p_yz,p_zz,r_xx,r_xy,r_xz,r_yy,r_yz,r_zz\n";

/// Where the run goes: the TUM file, the bag, the per-frame CSV, the progress bar.
struct CliSink {
    tum: Option<(PathBuf, std::io::BufWriter<std::fs::File>)>,
    bag: Option<BagOutput>,
    frames: Option<(PathBuf, std::io::BufWriter<std::fs::File>)>,
    bar: ProgressBar,
}

impl Sink for CliSink {
    fn warn(&mut self, message: &str) {
        self.bar.suspend(|| cli::say(message));
    }
    fn imu(&mut self, ns: i64, s: &msckf::ImuSample, vio: &StereoVio) -> Result<(), String> {
        match &mut self.bag {
            Some(b) => b.imu(ns, s, &vio.filter().config().noise),
            None => Ok(()),
        }
    }
    fn images(
        &mut self,
        ns: i64,
        left: &image::GrayImage,
        right: &image::GrayImage,
    ) -> Result<(), String> {
        match &mut self.bag {
            Some(b) => b.images(ns, left, right),
            None => Ok(()),
        }
    }
    fn estimate(&mut self, ns: i64, vio: &StereoVio, gyro: &Vector3<f64>) -> Result<(), String> {
        let f = vio.filter();
        if let Some((path, out)) = &mut self.tum {
            let t = ns as f64 * 1e-9;
            let p = f.pose();
            let (v, q) = (p.translation.vector, p.rotation.coords);
            writeln!(
                out,
                "{t:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
                v.x, v.y, v.z, q.x, q.y, q.z, q.w
            )
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        }
        match &mut self.bag {
            Some(b) => b.estimate(ns, f, gyro),
            None => Ok(()),
        }
    }
    fn frame(&mut self, r: &FrameRecord, vio: &StereoVio) -> Result<(), String> {
        let Some((path, out)) = &mut self.frames else {
            return Ok(());
        };
        let mut line = format!(
            "{},{},{},{},{},{},{:.3},{:.3}",
            r.ns,
            r.event.name(),
            u8::from(r.processed),
            r.features,
            r.tracked,
            r.used,
            r.t_front * 1e3,
            r.t_filter * 1e3
        );
        let f = vio.filter();
        if f.is_initialized() {
            let (p, q, c) = (f.position(), f.orientation(), f.pose_covariance());
            use std::fmt::Write as _;
            let _ = write!(
                line,
                ",{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9}",
                f.stamp(),
                p.x,
                p.y,
                p.z,
                q.w,
                q.i,
                q.j,
                q.k
            );
            for b in [0, 3] {
                for (i, j) in [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)] {
                    let _ = write!(line, ",{:.6e}", c[(b + i, b + j)]);
                }
            }
        } else {
            line.push_str(&",".repeat(20));
        }
        writeln!(out, "{line}").map_err(|e| format!("cannot write {}: {e}", path.display()))
    }
    fn progress(&mut self, features: usize) {
        self.bar.set_message(format!("{features} features"));
        self.bar.inc(1);
    }
}

/// The input and output the arguments name.
struct Plan {
    /// A bag to read (else the `mav0` folder).
    bag_in: Option<PathBuf>,
    bag_out: Option<PathBuf>,
}

fn plan(args: &Args) -> Result<Plan, String> {
    let plan = match (&args.mav0, &args.bag, &args.bag_out) {
        (Some(_), Some(_), Some(_)) => {
            return Err(
                "after a EuRoC folder --bag names the output bag, as --bag-out does: \
                        give one of them"
                    .into(),
            );
        }
        (Some(_), bag, out) => Plan {
            bag_in: None,
            bag_out: bag.clone().or(out.clone()),
        },
        (None, Some(bag), out) => Plan {
            bag_in: Some(bag.clone()),
            bag_out: out.clone(),
        },
        (None, None, _) => {
            return Err("no input: give a EuRoC `mav0` folder or --bag IN.mcap".into());
        }
    };
    if args.mav0.is_some() && args.calibration.is_some() {
        return Err(
            "--calibration is for a bag input; a EuRoC folder has its own sensor.yaml".into(),
        );
    }
    if plan.bag_in.is_some() && args.calibration.is_none() {
        return Err(
            "a bag input needs --calibration DIR (cam0/sensor.yaml, cam1/sensor.yaml)".into(),
        );
    }
    if args.out.is_none() && plan.bag_out.is_none() {
        return Err("no output: give --out FILE (TUM) and/or --bag-out FILE (ROS 2 bag)".into());
    }
    if args.bag_images && plan.bag_out.is_none() {
        return Err("--bag-images needs an output bag (--bag-out)".into());
    }
    if !(args.stereo_tolerance_ms.is_finite() && args.stereo_tolerance_ms >= 0.0) {
        return Err(format!(
            "--stereo-tolerance-ms {} must be a non-negative number",
            args.stereo_tolerance_ms
        ));
    }
    Ok(plan)
}

/// Prints to stdout; a closed pipe (`| head`) ends the printing quietly.
fn print(text: &str) {
    let _ = std::io::stdout().lock().write_all(text.as_bytes());
}

fn run(args: &Args) -> Result<(), Failure> {
    let plan = plan(args)?;
    let (frontend_cfg, mut filter_cfg) = cli::vio_config(args.config.as_deref())?;
    filter_cfg.noise = filter_cfg.noise.scaled(args.imu_noise_scale);
    // The input: calibration, IMU samples, frames.
    let folder;
    let mut folder_frames;
    let mut bag_frames;
    let (cal, imu, frames): (Calibration, _, &mut dyn FrameSource) = match &plan.bag_in {
        None => {
            let mav0 = args.mav0.as_ref().ok_or("no input")?;
            folder = match load_euroc_sequence_with(mav0, cli::policy(args.strict)) {
                Ok(f) => f,
                Err(e @ DatasetError::Parse { .. }) => return Err(Failure::BadRow(e.to_string())),
                Err(e) => return Err(Failure::Error(e.to_string())),
            };
            cli::report_skipped("euroc", &folder.skipped_rows);
            if folder.missing_images > 0 {
                cli::say(&format!(
                    "note: {} listed images are missing; skipped",
                    folder.missing_images
                ));
            }
            let cal = Calibration {
                cam0: folder.cam0.clone(),
                cam1: folder.cam1.clone(),
            };
            folder_frames = FolderFrames(&folder);
            (cal, folder_imu(&folder), &mut folder_frames)
        }
        Some(path) => {
            let dir = args.calibration.as_ref().ok_or("no calibration")?;
            let cal = load_calibration(dir)?;
            let topics = Topics {
                left: args.left_topic.clone(),
                right: args.right_topic.clone(),
                imu: args.imu_topic.clone(),
            };
            let tolerance = (args.stereo_tolerance_ms * 1e6).round() as i64;
            let seq = open_bag(
                path,
                &topics,
                tolerance,
                [cal.cam0.camera.resolution(), cal.cam1.camera.resolution()],
            )?;
            for n in &seq.notes {
                cli::say(&format!("note: {n}"));
            }
            bag_frames = seq.frames;
            (cal, seq.imu, &mut bag_frames)
        }
    };
    let mut vio = build_vio(&cal, frontend_cfg, filter_cfg)?;
    let n_frames = frames.len().min(args.max_frames.unwrap_or(usize::MAX));

    let tum = match &args.out {
        Some(path) => {
            let file = std::fs::File::create(path)
                .map_err(|e| format!("cannot create {}: {e}", path.display()))?;
            Some((path.clone(), std::io::BufWriter::new(file)))
        }
        None => None,
    };
    let bag = match &plan.bag_out {
        Some(path) => Some(BagOutput::create(
            path,
            &args.body_frame,
            [cal.cam0.t_body_sensor, cal.cam1.t_body_sensor],
            args.bag_images,
        )?),
        None => None,
    };
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(n_frames as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames {elapsed} {msg}")
            .map_err(|e| e.to_string())?,
    );
    let frames_csv = match &args.frames_out {
        Some(path) => {
            let file = std::fs::File::create(path)
                .map_err(|e| format!("cannot create {}: {e}", path.display()))?;
            let mut out = std::io::BufWriter::new(file);
            out.write_all(FRAMES_HEADER.as_bytes())
                .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
            Some((path.clone(), out))
        }
        None => None,
    };
    let events = Events {
        outages: args.outage.clone(),
        drops: args.drop_frames.clone(),
        blanks: args.blank_frame.clone(),
    };
    let plan_events = events.plan(frames);
    let mut sink = CliSink {
        tum,
        bag,
        frames: frames_csv,
        bar,
    };
    let mut stats = runner::run(
        &mut vio,
        &imu,
        frames,
        args.max_frames,
        &plan_events,
        &mut sink,
    )?;
    sink.bar.finish_and_clear();
    if let Some((path, mut out)) = sink.frames.take() {
        out.flush()
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    if let Some((path, mut out)) = sink.tum.take() {
        out.flush()
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    let bag_counts = match sink.bag.take() {
        Some(b) => {
            let counts = b.counts;
            b.finish()?;
            Some(counts)
        }
        None => None,
    };

    let n = stats.t_front.len();
    let written = stats.written;
    let (fm, f99) = stats_ms(&mut stats.t_front);
    let (km, k99) = stats_ms(&mut stats.t_filter);
    let mut report = String::new();
    use std::fmt::Write as _;
    let to = match (&args.out, &plan.bag_out) {
        (Some(out), _) => out.display().to_string(),
        (None, Some(bag)) => bag.display().to_string(),
        (None, None) => String::new(),
    };
    let _ = writeln!(
        report,
        "frames          {n} processed, {written} poses written to {to}"
    );
    if !events.is_empty() {
        let count = |e: runner::FrameEvent| {
            plan_events
                .iter()
                .take(n_frames)
                .filter(|&&x| x == e)
                .count()
        };
        let _ = writeln!(
            report,
            "events          {} frames dropped, {} blanked",
            count(runner::FrameEvent::Drop),
            count(runner::FrameEvent::Blank)
        );
    }
    let _ = writeln!(report, "front end       median {fm:.2} ms, p99 {f99:.2} ms");
    let _ = writeln!(report, "filter          median {km:.2} ms, p99 {k99:.2} ms");
    let _ = writeln!(
        report,
        "features        {:.1} tracked per frame (mean)",
        stats.features as f64 / n.max(1) as f64
    );
    let _ = writeln!(
        report,
        "first estimates moved after {} frames (OC-EKF, stale linearisation points)",
        stats.relinearized
    );
    if let (Some(path), Some([odom, imu, images])) = (&plan.bag_out, bag_counts) {
        let _ = writeln!(
            report,
            "bag             {}: {odom} odometry and tf, {imu} imu, {images} stereo images",
            path.display()
        );
    }
    let f = vio.filter();
    if f.is_initialized() {
        let (p, bg, ba) = (f.position(), f.gyro_bias(), f.accel_bias());
        let _ = writeln!(report, "final position  {:.4} {:.4} {:.4} m", p.x, p.y, p.z);
        let _ = writeln!(
            report,
            "gyro bias       {:.5} {:.5} {:.5} rad/s",
            bg.x, bg.y, bg.z
        );
        let _ = writeln!(
            report,
            "accel bias      {:.4} {:.4} {:.4} m/s²",
            ba.x, ba.y, ba.z
        );
    } else {
        let _ = writeln!(
            report,
            "the filter never initialised (no still second of IMU data)"
        );
    }
    print(&report);
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    cli::finish("euroc", run(&args))
}
