//! `ev-drive`: the vehicle's own program — the autonomy stack of `full-stack-sim` (wheel
//! odometry, stereo VIO, EKF, NMPC) on the real car's serial ports: the PCU on RS232 and the
//! encoder board on USB serial, a stereo camera (a EuRoC-layout replay, or a UVC side-by-side
//! camera with the `uvc` feature). `--dry-run` drives a short path against the PCU and encoder
//! board emulators on pseudo-terminals with a rendered camera replay.
#![forbid(unsafe_code)]

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::Parser;
use evkit_apps::AppError;
use evkit_apps::drive::config::DriveConfig;
use evkit_apps::drive::dry_run::{dry_run, report_text};
use evkit_apps::drive::run::{DriveOptions, EndReason, run};

/// The sample configuration, used by `--dry-run` when no `--config` is given.
const SAMPLE: &str = include_str!("../../config/ev-drive.toml");

/// Drives the paper's car along a path with no GNSS.
///
/// Loads a TOML configuration (serial ports of the PCU and the encoder board, the vehicle's
/// geometry, the camera calibration, the EKF YAML, NMPC tuning, the path and the camera source;
/// see examples/config/ev-drive.toml), then runs wheel odometry, stereo VIO, the EKF and the
/// NMPC at fixed rates (5 ms loop, control at 10 Hz) and sends the drive commands to the PCU.
/// It engages once the PCU link is up and the VIO has initialised, and writes a run folder
/// (log.csv, summary.json, course.csv). On Ctrl-C or any fatal error it sends STOP, disengages
/// and waits for the PCU's acknowledgement before it exits.
///
/// Exit status: 0 when the path was completed (or run.duration reached), 130 after Ctrl-C,
/// 1 after a fatal error while running, 2 when it refused to start (a port that cannot be
/// opened, a configuration that is wrong).
#[derive(Debug, Parser)]
#[command(name = "ev-drive", version, about, long_about)]
struct Args {
    /// The configuration (TOML). Required unless --dry-run.
    #[arg(short, long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Drive a short path (8.6 m) against the PCU and encoder board emulators on
    /// pseudo-terminals, with a rendered EuRoC-layout camera replay; the configuration's ports,
    /// camera and path are replaced (the built-in sample configuration without --config).
    #[arg(long)]
    dry_run: bool,
    /// Check the configuration and exit.
    #[arg(long)]
    check: bool,
    /// The run folder (overrides run.out).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// End the run after this many seconds (overrides run.duration).
    #[arg(long, value_name = "SECONDS")]
    duration: Option<f64>,
    /// No status lines while driving.
    #[arg(long)]
    quiet: bool,
    /// Also write the run as a ROS 2 bag (rosbag2 MCAP): fused, wheel and VIO odometry, IMU, tf,
    /// the NMPC's predicted path and commands, diagnostics. See docs/ros2.md.
    #[arg(long, value_name = "OUT.mcap")]
    bag: Option<PathBuf>,
    /// Put the camera images in the bag too (about 6 MB/s).
    #[arg(long, requires = "bag")]
    bag_images: bool,
}

/// Writes to stdout; a closed pipe (`| head`) is not an error.
fn out(text: &str) {
    let mut o = std::io::stdout().lock();
    let _ = o.write_all(text.as_bytes());
    let _ = o.flush();
}

fn refuse(e: &AppError) -> ExitCode {
    let _ = writeln!(std::io::stderr(), "ev-drive: refusing to start: {e}");
    ExitCode::from(2)
}

fn load(args: &Args) -> Result<DriveConfig, AppError> {
    let mut config = match (&args.config, args.dry_run) {
        (Some(p), _) => DriveConfig::load(p)?,
        (None, true) => {
            let mut c = DriveConfig::from_toml(
                SAMPLE,
                "built-in sample configuration (examples/config/ev-drive.toml)",
                std::path::Path::new("."),
            )?;
            c.run.out = PathBuf::from("ev-drive-dry-run");
            c
        }
        (None, false) => {
            return Err(AppError::Config {
                file: "command line".into(),
                reason:
                    "--config FILE is required (or --dry-run); see examples/config/ev-drive.toml"
                        .into(),
            });
        }
    };
    if let Some(o) = &args.out {
        config.run.out = o.clone();
    }
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(AppError::Config {
                file: "--duration".into(),
                reason: format!("{d} is not a positive number of seconds"),
            });
        }
        config.run.duration = Some(d);
    }
    Ok(config)
}

fn main() -> ExitCode {
    let args = Args::parse();
    let config = match load(&args) {
        Ok(c) => c,
        Err(e) => return refuse(&e),
    };
    if args.check {
        if let Err(e) = config
            .stack_config()
            .and_then(evkit_apps::stack::Stack::new)
        {
            return refuse(&e);
        }
        out(&format!("{}: configuration OK\n", config.name));
        return ExitCode::SUCCESS;
    }
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)) {
        let _ = writeln!(
            std::io::stderr(),
            "ev-drive: warning: no Ctrl-C handler ({e}); stop the car with the remote"
        );
    }
    let options = DriveOptions {
        stop,
        status_every: if args.quiet { None } else { Some(5.0) },
        mode: if args.dry_run { "dry-run" } else { "drive" },
        bag: args.bag.clone(),
        bag_images: args.bag_images,
    };
    let mut msg = std::io::stderr();
    if args.dry_run {
        let report = match dry_run(config, &options, &mut msg) {
            Ok(r) => r,
            Err(e) => return refuse(&e),
        };
        out(&report_text(&report));
        let s = &report.drive.summary;
        let ok = report.drive.end == EndReason::Completed
            && s.engaged_s.is_some()
            && s.stop.acknowledged
            && report.emulator.distance_m > 1.0;
        return match report.drive.end {
            _ if ok => ExitCode::SUCCESS,
            EndReason::Interrupted => ExitCode::from(130),
            _ => ExitCode::from(1),
        };
    }
    let report = match run(&config, &options, &mut msg) {
        Ok(r) => r,
        Err(e) => return refuse(&e),
    };
    let s = &report.summary;
    out(&format!(
        "ev-drive: {}; {:.2} m driven (fused estimate), {} commands sent; stop {}; run folder {}: {}\n",
        match &report.end {
            EndReason::Completed => "path completed".to_string(),
            EndReason::Duration => "run.duration reached".to_string(),
            EndReason::Interrupted => "interrupted".to_string(),
            EndReason::Fatal(e) => format!("fatal error: {e}"),
        },
        s.distance_m,
        s.commands_sent,
        if s.stop.acknowledged {
            "acknowledged by the PCU"
        } else {
            "NOT acknowledged"
        },
        report.out.display(),
        report.files.join(", ")
    ));
    match report.end {
        EndReason::Completed | EndReason::Duration => ExitCode::SUCCESS,
        EndReason::Interrupted => ExitCode::from(130),
        EndReason::Fatal(_) => ExitCode::from(1),
    }
}
