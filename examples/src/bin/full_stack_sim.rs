//! `full-stack-sim`: the paper's car drives a course through an underground car park with no
//! GNSS — wheel odometry, stereo VIO and an IMU fused by an EKF, an NMPC tracking the course,
//! its commands through the PCU driver, the PCU emulator and CAN to the simulated actuators —
//! and reports how well it tracked and localised, with a run folder and plots.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use evkit_apps::AppError;
use evkit_apps::course::{BadRows, Course};
use evkit_apps::faults::{Fault, parse_flags, parse_scenario};
use evkit_apps::plots::{FaultWindow, ModuleTiming, RunPlotData, write_run_plots};
use evkit_apps::record::{self, RunRecord};
use evkit_apps::sim::{self, SimOptions, VisionMode};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Vision {
    /// Render stereo images along the true camera poses and run msckf's real front end.
    Images,
    /// Project the scene's landmarks with pixel noise straight into the filter (fast).
    Features,
}

/// The GNSS-denied full-stack closed-loop simulation of the paper's car.
///
/// The car (kinematic bicycle with actuator lags, quantised encoders, an Ellipse2-N IMU, a ZED
/// stereo camera) drives a course through a rendered underground car park. Encoders → wheel-odom,
/// stereo + IMU → msckf, both + IMU → ekf-fusion, the estimate → nmpc at 10 Hz, its commands →
/// vehicle-hal's PCU driver → a byte link → the PCU emulator → CAN → the simulated actuators.
/// Prints a summary table and writes a run folder: log.csv, summary.json and plots (PNG, SVG).
#[derive(Debug, Parser)]
#[command(name = "full-stack-sim", version, about, long_about)]
struct Args {
    /// Course: a CSV with a header `x,y` (metres); the car starts at the first waypoint heading
    /// along the first segment. Default: the built-in 131 m car-park course (see
    /// examples/config/sample_course.csv).
    #[arg(long, value_name = "waypoints.csv")]
    path: Option<PathBuf>,
    /// Seed of every random stream (sensor noise, scene, textures).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Stop after this many simulated seconds (default: when the car has stopped at the end).
    #[arg(long, value_name = "SECONDS")]
    duration: Option<f64>,
    /// How the camera is simulated. `features` is the default, the quick demo (about 10 s);
    /// `images` takes about a minute for the default course on a 2-core machine (56–65 s:
    /// 11–13 ms to render and 6 ms to track each stereo pair).
    #[arg(long, value_enum, default_value_t = Vision::Features)]
    vision: Vision,
    /// Camera dark from T0 for DT seconds. Repeatable.
    #[arg(long = "vio-outage", value_name = "T0:DT")]
    vio_outage: Vec<String>,
    /// Wheel slip: a factor on the counted travel of one or both wheels. Repeatable.
    #[arg(long = "wheel-slip", value_name = "T0:DT:FACTOR[:left|right]")]
    wheel_slip: Vec<String>,
    /// A step in the IMU's gyro z bias (rad/s) and accel x bias (m/s²) at T. Repeatable.
    #[arg(long = "imu-bias-step", value_name = "T:GYRO_Z[:ACCEL_X]")]
    imu_bias_step: Vec<String>,
    /// The encoder board goes silent from T0 for DT seconds. Repeatable.
    #[arg(long = "encoder-dropout", value_name = "T0:DT")]
    encoder_dropout: Vec<String>,
    /// The host sends no drive commands from T0 for DT seconds (the PCU watchdog must brake).
    /// Repeatable.
    #[arg(long = "command-gap", value_name = "T0:DT")]
    command_gap: Vec<String>,
    /// A scenario file (TOML) with fault lists, e.g. examples/config/sample_scenario.toml.
    #[arg(long, value_name = "scenario.toml")]
    scenario: Option<PathBuf>,
    /// The run folder (created; files in it are overwritten).
    #[arg(long, value_name = "DIR", default_value = "full-stack-run")]
    out: PathBuf,
    /// Time from a camera frame to its VIO result reaching the EKF, s.
    #[arg(long, default_value_t = 0.05, value_name = "SECONDS")]
    vio_latency: f64,
    /// Do not draw the plots.
    #[arg(long)]
    no_plots: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Write the built-in course as CSV to this file and exit.
    #[arg(long, value_name = "FILE")]
    write_course: Option<PathBuf>,
    /// Also write the run as a ROS 2 bag (rosbag2 MCAP, for Foxglove, PlotJuggler or `ros2 bag
    /// play`): fused, wheel and VIO odometry, ground truth, IMU, tf, the NMPC's predicted path
    /// and commands, diagnostics. See docs/ros2.md.
    #[arg(long, value_name = "OUT.mcap")]
    bag: Option<PathBuf>,
    /// Put the rendered stereo images in the bag too (`--vision images`; about 6 MB/s).
    #[arg(long, requires = "bag")]
    bag_images: bool,
    /// Stop at the first row of the --path CSV that cannot be read (exit 2), instead of
    /// reporting it on stderr with its line and skipping it.
    #[arg(long)]
    strict: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(code) => code,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "full-stack-sim: {e}");
            ExitCode::from(2)
        }
    }
}

fn faults(args: &Args) -> Result<Vec<Fault>, AppError> {
    let mut out = parse_flags(&[
        ("vio-outage", &args.vio_outage),
        ("wheel-slip", &args.wheel_slip),
        ("imu-bias-step", &args.imu_bias_step),
        ("encoder-dropout", &args.encoder_dropout),
        ("command-gap", &args.command_gap),
    ])?;
    if let Some(p) = &args.scenario {
        let text = std::fs::read_to_string(p).map_err(|e| AppError::Io {
            path: p.display().to_string(),
            source: e,
        })?;
        out.extend(parse_scenario(&text, &p.display().to_string())?);
    }
    Ok(out)
}

fn run(args: &Args) -> Result<ExitCode, AppError> {
    if let Some(p) = &args.write_course {
        std::fs::write(p, Course::builtin().to_csv()).map_err(|e| AppError::Io {
            path: p.display().to_string(),
            source: e,
        })?;
        return Ok(ExitCode::SUCCESS);
    }
    let course = match &args.path {
        Some(p) => {
            let policy = if args.strict {
                BadRows::Stop
            } else {
                BadRows::Skip
            };
            let (course, skipped) = Course::load_with(p, policy)?;
            for row in skipped {
                eprintln!("full-stack-sim: warning: {row}; waypoint skipped");
            }
            course
        }
        None => Course::builtin(),
    };
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        return Err(AppError::Config {
            file: "--duration".into(),
            reason: format!("{d} is not a positive number of seconds"),
        });
    }
    if !(args.vio_latency.is_finite() && (0.0..=1.0).contains(&args.vio_latency)) {
        return Err(AppError::Config {
            file: "--vio-latency".into(),
            reason: format!("{} must be in [0, 1] s", args.vio_latency),
        });
    }
    let vision = match args.vision {
        Vision::Images => VisionMode::Images,
        Vision::Features => VisionMode::Features,
    };
    let mut options = SimOptions::new(course, args.seed, vision)?;
    options.duration = args.duration;
    options.faults = faults(args)?;
    options.stack.vio_latency = args.vio_latency;
    options.bag = args.bag.clone();
    options.bag_images = args.bag_images;
    std::fs::create_dir_all(&args.out).map_err(|e| AppError::Io {
        path: args.out.display().to_string(),
        source: e,
    })?;

    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::with_draw_target(Some(1000), ProgressDrawTarget::stderr());
        b.set_style(
            ProgressStyle::with_template("{spinner} {msg} [{bar:40}] {percent}% {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        b
    };
    let mut progress = |t: f64, f: f64| {
        bar.set_position((1000.0 * f) as u64);
        bar.set_message(format!("t = {t:6.1} s"));
    };
    let record = sim::run(&options, &mut progress)?;
    bar.finish_and_clear();

    record::write_log(&record.rows, &args.out.join("log.csv"))?;
    record::write_summary(&record.summary, &args.out.join("summary.json"))?;
    std::fs::write(args.out.join("course.csv"), options.course.to_csv()).map_err(|e| {
        AppError::Io {
            path: args.out.join("course.csv").display().to_string(),
            source: e,
        }
    })?;
    let mut written = vec![
        "log.csv".to_string(),
        "summary.json".into(),
        "course.csv".into(),
    ];
    if !args.no_plots {
        for p in plots(&record, &args.out)? {
            written.push(p);
        }
    }
    if let Some(b) = &args.bag {
        written.push(format!("bag {}", b.display()));
    }
    let mut out = std::io::stdout().lock();
    let text = format!(
        "{}run folder {}: {}\n",
        record::summary_table(&record.summary),
        args.out.display(),
        written.join(", ")
    );
    // A closed pipe (`| head`) is not an error.
    let _ = out.write_all(text.as_bytes());
    let _ = out.flush();
    Ok(ExitCode::SUCCESS)
}

fn plots(record: &RunRecord, dir: &std::path::Path) -> Result<Vec<String>, AppError> {
    let rows = &record.rows;
    let xy = |f: &dyn Fn(&record::Row) -> (f64, f64)| -> Vec<(f64, f64)> {
        rows.iter().map(f).collect()
    };
    let series = |f: &dyn Fn(&record::Row) -> f64| -> Vec<f64> { rows.iter().map(f).collect() };
    let reference: Vec<(f64, f64)> = record.reference.iter().map(|p| (p[0], p[1])).collect();
    let truth = xy(&|r| (r.truth.x, r.truth.y));
    let fused = xy(&|r| (r.fused.x, r.fused.y));
    let wheel = xy(&|r| (r.wheel.x, r.wheel.y));
    let vio = xy(&|r| (r.vio.x, r.vio.y));
    let time = series(&|r| r.t);
    let position_error = series(&|r| r.fused_error());
    let position_3sigma = series(&|r| 3.0 * r.fused_sigma[0].hypot(r.fused_sigma[1]));
    let wheel_error = series(&|r| r.wheel_error());
    let vio_error = series(&|r| r.vio_error());
    let heading_error = series(&|r| evkit_apps::glue::wrap(r.fused.yaw - r.truth.yaw));
    let heading_3sigma = series(&|r| 3.0 * r.fused_sigma[2]);
    let tracking = series(&|r| r.tracking_error);
    let speed_cmd = series(&|r| r.command.0);
    let speed_true = series(&|r| r.true_speed);
    let steer_cmd = series(&|r| r.command.1);
    let steer_true = series(&|r| r.true_steering);
    let faults: Vec<FaultWindow> = record
        .faults
        .iter()
        .map(|f| {
            let (a, b) = f.window();
            FaultWindow {
                start: a,
                end: b.min(time.last().copied().unwrap_or(a)),
                label: f.flag().to_string(),
            }
        })
        .collect();
    let mut timing: Vec<ModuleTiming> = Vec::new();
    for m in evkit_apps::stack::Module::ALL {
        let s = record.timings.samples(m);
        if !s.is_empty() {
            timing.push(ModuleTiming {
                name: m.name().to_string(),
                samples_ms: s.iter().map(|v| v * 1e3).collect(),
            });
        }
    }
    let title = format!(
        "full-stack-sim: {} vision, seed {}, {:.0} m",
        record.summary.vision, record.summary.seed, record.summary.distance_m
    );
    let data = RunPlotData {
        title: &title,
        walls: &record.walls,
        reference: &reference,
        truth: &truth,
        fused: &fused,
        wheel_only: &wheel,
        vio_only: &vio,
        time: &time,
        position_error: &position_error,
        position_3sigma: &position_3sigma,
        wheel_position_error: &wheel_error,
        vio_position_error: &vio_error,
        heading_error: &heading_error,
        heading_3sigma: &heading_3sigma,
        tracking_error: &tracking,
        faults: &faults,
        speed_command: &speed_cmd,
        speed_true: &speed_true,
        steering_command: &steer_cmd,
        steering_true: &steer_true,
        speed_limits: (0.0, 1.0),
        steering_limit: 0.6,
        steering_rate_limit: 0.42,
        timing: &timing,
    };
    let files = write_run_plots(&data, dir).map_err(|e| AppError::Device {
        device: "plots".into(),
        reason: e.to_string(),
    })?;
    Ok(files
        .iter()
        .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect())
}
