//! Replays recorded sensor CSVs, or a ROS 2 bag, through the filter configured by a
//! robot_localization YAML file.
//!
//! ```text
//! cargo run --release -p ekf-fusion --example replay -- --config ekf.yaml \
//!     --input odom0=odom.csv --input imu0=imu.csv [--tum out.tum] > filtered.csv
//! cargo run --release -p ekf-fusion --example replay -- --config ekf.yaml \
//!     --bag run.mcap [--bag-out filtered.mcap] > filtered.csv
//! ```
//!
//! With `--bag`, each sensor is fed from the topic the YAML binds it to (`odom0:
//! /wheel/odometry`), exactly as robot_localization binds it: `odomN` reads `nav_msgs/Odometry`,
//! `poseN` `geometry_msgs/PoseWithCovarianceStamped`, `twistN`
//! `geometry_msgs/TwistWithCovarianceStamped`, `imuN` `sensor_msgs/Imu`; static transforms come
//! from `/tf_static`; messages are stamped by their headers. `--bag-out` writes the output as a
//! bag (`/odometry/filtered`, `/tf`, `/tf_static`, `/diagnostics`).
//!
//! Prints one row per fused measurement (a sensor message of which at least one part — pose,
//! twist, acceleration — was fused; the state after the message):
//! `t,x,y,z,roll,pitch,yaw,vx,vy,vz,vroll,vpitch,vyaw,ax,ay,az`. Warnings, each refused message
//! or message part (file, line, stamp and why), and a summary with the filter's health go to
//! stderr. The CSV formats are described in the crate README.

mod bag;

use clap::Parser;
use ekf_fusion::recording::{BadRows, Stream, assign_frames, merged, read_csv_with};
use ekf_fusion::{Estimate, Estimator, Health, Outcome, PartResult, Plausibility, yaml};
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser, Debug)]
// The sensors come from CSVs (`--input`, repeatable) or from one bag (`--bag`), not both.
#[command(group = clap::ArgGroup::new("source").required(true).multiple(false))]
#[command(
    about = "Replay recorded sensor CSVs through ekf-fusion's EKF",
    long_about = "Replay recorded sensor CSVs (robot_localization's converted test bags: nav_msgs/Odometry \
                  and sensor_msgs/Imu rows) through ekf-fusion's EKF, configured by a robot_localization \
                  YAML file, and print the fused state after every message as CSV. With --bag the \
                  sensors are read from a ROS 2 bag (MCAP) on the topics the YAML binds them to. \
                  Refused messages (time jumps, implausible values, gated parts) are reported on \
                  stderr with their file and line (or topic and message number)."
)]
struct Args {
    /// robot_localization YAML parameter file (ROS 1 or ROS 2 layout).
    #[arg(long)]
    config: PathBuf,
    /// Sensor input as NAME=FILE.csv (NAME as in the YAML: odom0, imu0, …); repeatable.
    #[arg(long = "input", value_name = "NAME=FILE", group = "source")]
    inputs: Vec<String>,
    /// A ROS 2 bag (rosbag2 MCAP) holding the sensors' topics, instead of CSVs.
    #[arg(long, value_name = "BAG.mcap", group = "source")]
    bag: Option<PathBuf>,
    /// Also write the output as a ROS 2 bag: /odometry/filtered, /tf, /tf_static, /diagnostics.
    #[arg(long, value_name = "OUT.mcap")]
    bag_out: Option<PathBuf>,
    /// Also write the trajectory in TUM format (`t x y z qx qy qz qw`).
    #[arg(long)]
    tum: Option<PathBuf>,
    /// Node of the YAML file to use (default: the one with filter parameters).
    #[arg(long)]
    node: Option<String>,
    /// Another YAML file whose `ekf_fusion` section (static transforms, sensor frames) applies.
    #[arg(long)]
    transforms: Option<PathBuf>,
    /// Write the CSV here instead of stdout.
    #[arg(long)]
    output: Option<PathBuf>,
    /// Apply evkit's physical limits (100 m/s, 35 rad/s, 160 m/s², 100 m position jump) to every
    /// sensor; robot_localization's YAML has none.
    #[arg(long)]
    plausibility: bool,
    /// Largest gap (s) between a stamp and the filter's clock (default: from the YAML's
    /// sensor_timeout and frequency, max(10 · sensor_timeout, 50 / frequency)).
    #[arg(long, value_name = "SECONDS")]
    max_time_jump: Option<f64>,
    /// Stop at the first CSV row that cannot be read (exit 2), instead of reporting it on stderr
    /// with its file and line and skipping it.
    #[arg(long)]
    strict: bool,
}

/// Why a replay stopped early.
enum Stop {
    /// An input or output could not be used (exit 1).
    Failed(String),
    /// `--strict`: a CSV row could not be read (exit 2).
    BadRow(String),
    /// The reader of the output went away (`replay … | head`): a quiet, successful end.
    ClosedPipe,
}

impl From<String> for Stop {
    fn from(e: String) -> Self {
        Stop::Failed(e)
    }
}

/// An output error: a closed pipe ends the replay quietly, anything else fails it.
fn output_error(e: std::io::Error) -> Stop {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        Stop::ClosedPipe
    } else {
        Stop::Failed(e.to_string())
    }
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) | Err(Stop::ClosedPipe) => ExitCode::SUCCESS,
        Err(Stop::Failed(e)) => {
            eprintln!("replay: {e}");
            ExitCode::FAILURE
        }
        Err(Stop::BadRow(e)) => {
            eprintln!("replay: {e} (--strict)");
            ExitCode::from(2)
        }
    }
}

fn read(path: &PathBuf) -> Result<String, String> {
    std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))
}

fn run(args: Args) -> Result<(), Stop> {
    let loaded = yaml::from_ros_yaml(&read(&args.config)?, args.node.as_deref())
        .map_err(|e| format!("{}: {e}", args.config.display()))?;
    // The loader's no-gate warning is judged again on the configuration as the flags leave it.
    let loaded_ungated = yaml::ungated_warning(&loaded.config);
    let mut config = loaded.config;
    if let Some(t) = &args.transforms {
        yaml::apply_extras_from_str(&mut config, &read(t)?)
            .map_err(|e| format!("{}: {e}", t.display()))?;
    }
    if args.plausibility {
        for s in &mut config.sensors {
            s.plausibility = Plausibility::default();
        }
    }
    if let Some(j) = args.max_time_jump {
        config.time_guard.max_jump = Some(j);
    }
    let warnings = loaded
        .warnings
        .iter()
        .filter(|w| Some(*w) != loaded_ungated.as_ref())
        .cloned()
        .chain(yaml::ungated_warning(&config));
    for w in warnings {
        eprintln!("replay: warning: {}: {w}", args.config.display());
    }
    let mut streams = Vec::new();
    // What a refusal names: (file, separator before the number) — `FILE:LINE` for a CSV's
    // lines, `BAG TOPIC message N` for a bag topic's messages.
    let mut files: Vec<(String, &str)> = Vec::new();
    if let Some(path) = &args.bag {
        let bag = ros2_bag::read_bag(path).map_err(|e| e.to_string())?;
        if let Some(d) = &bag.damage {
            eprintln!("replay: warning: {d}; replaying the messages before it");
        }
        let (s, transforms) = bag::read_streams(&bag, &config, &loaded.topics)?;
        config.transforms.extend(transforms);
        for stream in &s {
            let topic = loaded
                .topics
                .get(&stream.sensor)
                .cloned()
                .unwrap_or_default();
            files.push((format!("{} {topic}", path.display()), " message "));
        }
        streams = s;
    }
    for spec in &args.inputs {
        let (name, file) = spec
            .split_once('=')
            .ok_or_else(|| format!("--input `{spec}`: expected NAME=FILE"))?;
        if !config.sensors.iter().any(|s| s.name == name) {
            let known: Vec<_> = config.sensors.iter().map(|s| s.name.as_str()).collect();
            return Err(format!(
                "--input `{spec}`: no sensor `{name}` in the configuration (sensors: {})",
                known.join(", ")
            )
            .into());
        }
        let path = PathBuf::from(file);
        let policy = if args.strict {
            BadRows::Stop
        } else {
            BadRows::Skip
        };
        let read = read_csv_with(file, &read(&path)?, policy).map_err(|e| match e {
            ekf_fusion::Error::Csv { line, .. } if args.strict && line > 1 => {
                Stop::BadRow(e.to_string())
            }
            e => Stop::Failed(e.to_string()),
        })?;
        for bad in &read.skipped {
            eprintln!("replay: warning: {bad}; row skipped");
        }
        let records = read.records;
        files.push((file.to_string(), ":"));
        streams.push(Stream {
            sensor: name.to_string(),
            records,
        });
    }
    assign_frames(&mut config, &streams);
    let mut est = Estimator::new(config.clone()).map_err(|e| e.to_string())?;
    let mut targets = Vec::new();
    for s in &streams {
        let id = est
            .sensor_id(&s.sensor)
            .ok_or_else(|| format!("no sensor `{}`", s.sensor))?;
        let kind = config
            .sensors
            .iter()
            .find(|c| c.name == s.sensor)
            .map(|c| c.kind)
            .ok_or_else(|| format!("no sensor `{}`", s.sensor))?;
        targets.push((id, kind));
    }

    let mut bag_out = match &args.bag_out {
        Some(p) => Some(bag::OutputBag::create(p, &config)?),
        None => None,
    };
    let stdout = std::io::stdout();
    let mut out: Box<dyn Write> = match &args.output {
        Some(p) => Box::new(BufWriter::new(
            std::fs::File::create(p).map_err(|e| format!("{}: {e}", p.display()))?,
        )),
        None => Box::new(BufWriter::new(stdout.lock())),
    };
    let mut tum = match &args.tum {
        Some(p) => Some(BufWriter::new(
            std::fs::File::create(p).map_err(|e| format!("{}: {e}", p.display()))?,
        )),
        None => None,
    };
    writeln!(
        out,
        "t,x,y,z,roll,pitch,yaw,vx,vy,vz,vroll,vpitch,vyaw,ax,ay,az"
    )
    .map_err(output_error)?;

    let (mut rows, mut refused, mut failed_parts, mut gated) = (0usize, 0usize, 0usize, 0usize);
    let mut jumps = 0usize;
    // Messages after which the estimate read `Diverged`, and the stamp of the first.
    let (mut diverged, mut first_diverged) = (0usize, None::<f64>);
    for (k, record) in merged(&streams) {
        let (id, kind) = targets[k];
        let Some(input) = record.input_for(kind) else {
            return Err(format!(
                "{}: its file holds rows that cannot feed a {kind:?} sensor",
                streams[k].sensor
            )
            .into());
        };
        let whence = format!(
            "{} ({}{}{}) at {}",
            streams[k].sensor, files[k].0, files[k].1, record.line, record.stamp
        );
        let result = est.process(id, record.stamp, &input);
        if est.health() == Health::Diverged {
            diverged += 1;
            first_diverged.get_or_insert(record.stamp);
        }
        match result {
            Ok(report) => {
                if let Some(j) = report.clock_jump {
                    jumps += 1;
                    eprintln!("replay: {whence}: clock re-anchored, time base jumped by {j} s");
                }
                let parts = [
                    ("pose", &report.pose),
                    ("twist", &report.twist),
                    ("acceleration", &report.acceleration),
                ];
                for (name, part) in parts {
                    match part {
                        Some(PartResult::Failed(e)) => {
                            failed_parts += 1;
                            eprintln!("replay: {whence}: {name} refused: {e}");
                        }
                        Some(PartResult::Processed(c)) => {
                            if let Outcome::Gated {
                                mahalanobis_squared,
                                threshold,
                            } = c.outcome
                            {
                                gated += 1;
                                eprintln!(
                                    "replay: {whence}: {name} gated: Mahalanobis distance {:.3e} ≥ {threshold}",
                                    mahalanobis_squared.sqrt()
                                );
                            }
                        }
                        _ => {}
                    }
                }
                if report.fused() > 0
                    && let Some(e) = est.estimate()
                {
                    write_row(&mut out, &e).map_err(output_error)?;
                    if let Some(b) = bag_out.as_mut() {
                        b.write(&e)?;
                    }
                    if let Some(t) = tum.as_mut() {
                        write_tum(t, &e).map_err(output_error)?;
                    }
                    rows += 1;
                }
            }
            Err(e) => {
                refused += 1;
                eprintln!("replay: {whence}: refused: {e}");
            }
        }
    }
    out.flush().map_err(output_error)?;
    if let Some(b) = bag_out {
        b.finish()?;
    }
    if let Some(t) = tum.as_mut() {
        t.flush().map_err(output_error)?;
    }
    match est.estimate() {
        Some(e) => eprintln!(
            "replay: {rows} fused measurements, {refused} messages refused, {failed_parts} message parts refused, {gated} gated, {jumps} clock jumps; final position ({:.4}, {:.4}, {:.4}) at t = {}; health {:?}",
            e.state[0], e.state[1], e.state[2], e.stamp, e.health
        ),
        None => eprintln!("replay: no measurement could initialise the filter"),
    }
    if let Some(t) = first_diverged {
        eprintln!(
            "replay: the estimate read Diverged after {diverged} messages, first at t = {t}: do not trust it there"
        );
    }
    for s in &streams {
        if let Some(h) = est
            .sensor_id(&s.sensor)
            .and_then(|id| est.sensor_health(id))
        {
            eprintln!(
                "replay: {}: {:?} (last {} parts: {:.0} % refused or gated, NIS {:.3} against a 0.999 bound of {:.3})",
                s.sensor,
                h.health,
                h.samples,
                100.0 * h.rejected_share,
                h.normalised_nis,
                h.nis_bound
            );
        }
    }
    Ok(())
}

fn write_row(out: &mut dyn Write, e: &Estimate) -> std::io::Result<()> {
    write!(out, "{:.9}", e.stamp)?;
    for v in e.state.iter() {
        write!(out, ",{v}")?;
    }
    writeln!(out)
}

fn write_tum(out: &mut dyn Write, e: &Estimate) -> std::io::Result<()> {
    let pose = e.pose();
    let t = pose.translation.vector;
    let q = pose.rotation.coords; // (x, y, z, w)
    writeln!(
        out,
        "{:.9} {} {} {} {} {} {} {}",
        e.stamp, t.x, t.y, t.z, q.x, q.y, q.z, q.w
    )
}
