//! Replays a log of cumulative encoder counts through the odometer.
//!
//! ```text
//! cargo run --release -p wheel-odom --example wheel_replay -- --input wheel-odom/examples/replay/ticks.csv > poses.csv
//! cargo run --release -p wheel-odom --example wheel_replay -- --sample --output poses.csv
//! cargo run --release -p wheel-odom --example wheel_replay -- --bag run.mcap --topic /joint_states \
//!     --left-joint left_wheel_joint --right-joint right_wheel_joint [--bag-out odom.mcap] > poses.csv
//! ```
//!
//! Input: CSV with a header naming the columns `t,left,right` (seconds; cumulative counts as
//! the counters report them); other columns are ignored. Or (`--bag`) a ROS 2 bag (rosbag2
//! MCAP) whose `sensor_msgs/JointState` topic holds the wheel joints' positions in radians, as
//! ros2_control's joint_state_broadcaster publishes them: each message is a row, its header
//! stamp the time, each wheel's position `round(rad · ticks_per_rev · gear_ratio / 2π)` counts.
//! Output: CSV with the header
//! `t,x,y,yaw,v,omega,cov_xx,cov_xy,cov_xyaw,cov_yy,cov_yyaw,cov_yawyaw`, one row per accepted
//! input row. A bad row (message) is reported on stderr as `FILE: line N: reason` (`message N`
//! of a bag); with `--strict` the run stops there (exit code 2), otherwise the row is skipped. A
//! truncated bag is replayed up to the damage, which is reported (with `--strict`, exit code 2).
//! `--bag-out` also writes the odometry as a ROS 2 bag: `/odometry/wheel` (`nav_msgs/Odometry`,
//! `odom` → `--base-frame`, with the odometer's covariances) and `/tf`.

mod bag;
mod sample;

use std::fs::File;
use std::io::{self, BufReader, BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use wheel_odom::{
    CounterWidth, Error, ErrorModel, ErrorModelParams, Geometry, GeometryParams, Odometer,
    OdometerConfig, TickSample,
};

const ABOUT: &str = "Replays wheel encoder counts through the differential-arc odometer: a \
`t,left,right` CSV on stdin, or the wheel joints of a ROS 2 bag (--bag); the poses go to stdout \
as CSV, and with --bag-out to a ROS 2 bag.";

const LONG_ABOUT: &str = "Replays wheel encoder counts through the differential-arc odometer.

Input, one of:
  stdin            CSV with a header naming the columns t,left,right (seconds; cumulative counts
                   as the counters report them; other columns are ignored)
  --bag IN.mcap    a ROS 2 bag (rosbag2 MCAP): the sensor_msgs/JointState messages of --topic, as
                   ros2_control's joint_state_broadcaster publishes them. The wheels are the joints
                   --left-joint and --right-joint; a position of p rad is
                   round(p * ticks_per_rev * gear_ratio / 2 pi) counts (modulo 2^counter_bits), the
                   time is the header stamp. Each message is a row; a truncated bag is replayed up
                   to the damage, which is reported
  --sample         the built-in sample drive

Output: CSV on stdout (or --output), header
t,x,y,yaw,v,omega,cov_xx,cov_xy,cov_xyaw,cov_yy,cov_yyaw,cov_yawyaw, one row per accepted input
row; a summary on stderr. --bag-out OUT.mcap also writes /odometry/wheel (nav_msgs/Odometry,
odom -> --base-frame, with the odometer's 6x6 pose and twist covariances) and /tf (odom ->
--base-frame), one of each per accepted row.

A bad row (message) is reported on stderr as `warning: FILE:LINE: reason; row skipped` (`FILE: message N` in a bag) and
skipped; with --strict the run stops there with exit code 2. Writing into a closed pipe (`| head`)
drops the rest of the poses quietly; the run still ends with exit code 0.

Example:
  wheel_replay --input wheel-odom/examples/replay/ticks.csv | head -3";

/// Replay wheel encoder counts through the differential-arc odometer.
#[derive(Debug, Parser)]
#[command(version, about = ABOUT, long_about = LONG_ABOUT)]
struct Args {
    /// Left wheel rolling radius, m.
    #[arg(long, default_value_t = 0.27)]
    left_radius: f64,
    /// Right wheel rolling radius, m.
    #[arg(long, default_value_t = 0.27)]
    right_radius: f64,
    /// Distance between the wheels, m.
    #[arg(long, default_value_t = 0.975)]
    track_width: f64,
    /// Encoder counts per encoder revolution.
    #[arg(long, default_value_t = 100.0)]
    ticks_per_rev: f64,
    /// Encoder revolutions per wheel revolution.
    #[arg(long, default_value_t = 1.0)]
    gear_ratio: f64,
    /// Width of the hardware counters, bits (2–64).
    #[arg(long, default_value_t = 32)]
    counter_bits: u32,
    /// Highest believable wheel speed, m/s; faster jumps are rejected.
    #[arg(long, default_value_t = 5.0)]
    max_wheel_speed: f64,
    /// Shortest baseline of the velocity estimate, s.
    #[arg(long, default_value_t = 0.25)]
    velocity_window: f64,
    /// Random error variance per metre rolled, left wheel, m²/m.
    #[arg(long, default_value_t = 1e-4)]
    left_variance_per_metre: f64,
    /// Random error variance per metre rolled, right wheel, m²/m.
    #[arg(long, default_value_t = 1e-4)]
    right_variance_per_metre: f64,
    /// Systematic relative error of the left wheel's radius (0.002 = 0.2 %).
    #[arg(long, default_value_t = 0.002)]
    left_scale_std: f64,
    /// Systematic relative error of the right wheel's radius.
    #[arg(long, default_value_t = 0.002)]
    right_scale_std: f64,
    /// Stop at the first bad row (exit code 2) instead of skipping it.
    #[arg(long)]
    strict: bool,
    /// After this many consecutive rows refused as jumps or as going back in time, take the
    /// next such row as a new reference (an encoder board restart, a clock reset) instead of
    /// refusing the rest of the log; 0 never does.
    #[arg(long, default_value_t = 0, value_name = "N")]
    resync_after: u32,
    /// Replay the built-in sample drive instead of reading stdin, and compare the end pose with
    /// the drive's known end.
    #[arg(long)]
    sample: bool,
    /// Write the built-in sample's `t,left,right` rows to this file and exit.
    #[arg(long, value_name = "FILE")]
    write_sample_ticks: Option<PathBuf>,
    /// Read the `t,left,right` CSV from this file instead of stdin.
    #[arg(long, short, value_name = "FILE", conflicts_with_all = ["sample", "bag"])]
    input: Option<PathBuf>,
    /// Write the poses to this file instead of stdout.
    #[arg(long, short, value_name = "FILE")]
    output: Option<PathBuf>,
    /// Read the wheels from this ROS 2 bag (rosbag2 MCAP; sensor_msgs/JointState, positions in
    /// rad, times from the header stamps) instead of CSV on stdin.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["sample", "write_sample_ticks"])]
    bag: Option<PathBuf>,
    /// The bag's sensor_msgs/JointState topic.
    #[arg(long, value_name = "TOPIC", default_value = "/joint_states")]
    topic: String,
    /// The left wheel's joint name in the JointState messages.
    #[arg(long, value_name = "NAME", default_value = "left_wheel_joint")]
    left_joint: String,
    /// The right wheel's joint name in the JointState messages.
    #[arg(long, value_name = "NAME", default_value = "right_wheel_joint")]
    right_joint: String,
    /// Also write the odometry to this ROS 2 bag: /odometry/wheel (nav_msgs/Odometry, odom →
    /// the base frame, with the odometer's covariances) and /tf (odom → the base frame).
    #[arg(long, value_name = "FILE")]
    bag_out: Option<PathBuf>,
    /// Child frame of the written odometry and transforms.
    #[arg(long, value_name = "NAME", default_value = "base_link")]
    base_frame: String,
}

impl Args {
    fn config(&self) -> Result<OdometerConfig, Error> {
        Ok(OdometerConfig {
            geometry: Geometry::try_from(GeometryParams {
                left_radius: self.left_radius,
                right_radius: self.right_radius,
                track_width: self.track_width,
                ticks_per_rev: self.ticks_per_rev,
                gear_ratio: self.gear_ratio,
            })?,
            counter: CounterWidth::new(self.counter_bits)?,
            max_wheel_speed: self.max_wheel_speed,
            velocity_window: self.velocity_window,
            error_model: ErrorModel::try_from(ErrorModelParams {
                left_variance_per_metre: self.left_variance_per_metre,
                right_variance_per_metre: self.right_variance_per_metre,
                left_scale_std: self.left_scale_std,
                right_scale_std: self.right_scale_std,
                ..ErrorModelParams::default()
            })?,
            ..OdometerConfig::default()
        })
    }
}

/// Why a row was refused.
#[derive(Debug, PartialEq)]
enum RowError {
    Parse(String),
    Odometry(Error),
}

impl std::fmt::Display for RowError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RowError::Parse(why) => f.write_str(why),
            RowError::Odometry(e) => write!(f, "{e}"),
        }
    }
}

/// The rows of a `t,left,right` CSV (`csv` crate: quoting, CRLF, a byte-order mark, blank lines;
/// columns found by name in the header, others ignored, fields trimmed), each numbered by its line.
/// A row that cannot be read (wrong number of fields, not a number, not UTF-8) is an `Err` with
/// the reason, for the one bad-row policy of [`replay`].
///
/// # Errors
/// The header is missing or lacks one of the three columns.
fn csv_rows<R: io::Read>(mut input: R) -> Result<impl Iterator<Item = Row>, String> {
    // Read whole, so that a row's line number can be taken past the blank lines (and the `\n` of
    // a `\r\n`) that the csv reader skips before the record it reports the start of.
    let mut data = Vec::new();
    input
        .read_to_end(&mut data)
        .map_err(|e| format!("read error: {e}"))?;
    let data: std::rc::Rc<[u8]> = data.into();
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(io::Cursor::new(data.clone()));
    let header = reader
        .byte_headers()
        .map_err(|e| format!("header: {e}"))?
        .clone();
    if header.is_empty() {
        return Err("empty input: expected a header `t,left,right`".into());
    }
    let find = |name: &str| {
        header
            .iter()
            .position(|h| h == name.as_bytes())
            .ok_or_else(|| format!("the header has no column `{name}` (expected t,left,right)"))
    };
    let columns = [find("t")?, find("left")?, find("right")?];
    let line_of = move |p: Option<&csv::Position>| {
        let Some(p) = p else { return 0 };
        let mut line = p.line();
        let start = usize::try_from(p.byte()).unwrap_or(usize::MAX);
        for &b in data.get(start..).unwrap_or_default() {
            match b {
                b'\n' => line += 1,
                b'\r' => {}
                _ => break,
            }
        }
        usize::try_from(line).unwrap_or(usize::MAX)
    };
    let mut record = csv::ByteRecord::new();
    Ok(std::iter::from_fn(move || {
        match reader.read_byte_record(&mut record) {
            Ok(false) => None,
            Ok(true) => Some((line_of(record.position()), parse_row(&record, columns))),
            Err(e) => {
                let why = match e.kind() {
                    csv::ErrorKind::UnequalLengths {
                        expected_len, len, ..
                    } => format!("expected {expected_len} fields, found {len}"),
                    _ => e.to_string(),
                };
                Some((line_of(e.position()), Err(why)))
            }
        }
    }))
}

/// One record's sample from its `t`, `left` and `right` fields.
fn parse_row(record: &csv::ByteRecord, [t, left, right]: [usize; 3]) -> Result<TickSample, String> {
    let field = |name: &str, i: usize| {
        let bytes = record.get(i).unwrap_or_default();
        std::str::from_utf8(bytes)
            .map_err(|e| format!("{name} is not valid UTF-8 (byte {})", e.valid_up_to() + 1))
    };
    let stamp = field("t", t)?;
    let stamp: f64 = stamp
        .parse()
        .map_err(|_| format!("t = `{stamp}` is not a number"))?;
    let count = |name: &str, i: usize| {
        let text = field(name, i)?;
        text.parse::<i64>()
            .map_err(|_| format!("{name} = `{text}` is not an integer count"))
    };
    Ok(TickSample::new(
        stamp,
        count("left", left)?,
        count("right", right)?,
    ))
}

/// Writes the output header.
fn write_header(out: &mut impl Write) -> io::Result<()> {
    writeln!(
        out,
        "t,x,y,yaw,v,omega,cov_xx,cov_xy,cov_xyaw,cov_yy,cov_yyaw,cov_yawyaw"
    )
}

/// Writes the odometer's current state as one output row.
fn write_row(out: &mut impl Write, odom: &Odometer) -> io::Result<()> {
    let p = odom.pose();
    let tw = odom.twist();
    let c = odom.covariance();
    writeln!(
        out,
        "{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?}",
        odom.time().unwrap_or(0.0),
        p.x,
        p.y,
        p.yaw,
        tw.v,
        tw.omega,
        c[(0, 0)],
        c[(0, 1)],
        c[(0, 2)],
        c[(1, 1)],
        c[(1, 2)],
        c[(2, 2)]
    )
}

/// Counts of what a replay did.
#[derive(Debug, Default, PartialEq)]
struct Summary {
    rows: usize,
    accepted: usize,
    skipped: usize,
    resyncs: usize,
}

/// How bad rows are handled.
#[derive(Debug, Clone, Copy)]
struct Policy {
    strict: bool,
    resync_after: u32,
}

/// An input row: its number (line, or message of a bag) and its sample, or why it is bad.
type Row = (usize, Result<TickSample, String>);

/// Replays `rows`, each message prefixed by `unit` and the row's number (`FILE:`, `FILE: message `); `accepted` is told
/// of each accepted row after its output row is written. Returns the summary, or the number
/// and reason of the row that stopped a strict run.
fn replay(
    odom: &mut Odometer,
    rows: impl Iterator<Item = Row>,
    policy: Policy,
    unit: &str,
    out: &mut impl Write,
    errors: &mut impl Write,
    accepted: &mut dyn FnMut(usize, &Odometer) -> io::Result<()>,
) -> io::Result<Result<Summary, (usize, RowError)>> {
    let mut summary = Summary::default();
    let mut refused_in_a_row = 0u32;
    for (number, sample) in rows {
        summary.rows += 1;
        let sample = sample.map_err(RowError::Parse);
        let result = sample.and_then(|s| match odom.update(s) {
            Ok(_) => {
                refused_in_a_row = 0;
                Ok(())
            }
            Err(e @ (Error::ImplausibleJump { .. } | Error::TimeWentBackwards { .. }))
                if policy.resync_after > 0 && refused_in_a_row >= policy.resync_after =>
            {
                odom.resync(s).map_err(RowError::Odometry)?;
                refused_in_a_row = 0;
                summary.resyncs += 1;
                // Reported, but the row is accepted as the new reference.
                let _ = writeln!(errors, "{unit}{number}: resynchronised after {e}");
                Ok(())
            }
            Err(e) => {
                refused_in_a_row = refused_in_a_row.saturating_add(u32::from(matches!(
                    e,
                    Error::ImplausibleJump { .. } | Error::TimeWentBackwards { .. }
                )));
                Err(RowError::Odometry(e))
            }
        });
        match result {
            Ok(()) => {
                summary.accepted += 1;
                write_row(out, odom)?;
                accepted(number, odom)?;
            }
            Err(e) => {
                writeln!(errors, "warning: {unit}{number}: {e}; row skipped")?;
                if policy.strict {
                    return Ok(Err((number, e)));
                }
                summary.skipped += 1;
            }
        }
    }
    Ok(Ok(summary))
}

/// Standard output that survives a reader who stops early (`| head`): once the pipe is closed,
/// what is written is dropped and the run goes on (its summary is on stderr, a bag output is
/// still completed).
struct PipeSafe<W> {
    inner: W,
    closed: bool,
}

impl<W: Write> PipeSafe<W> {
    fn new(inner: W) -> Self {
        Self {
            inner,
            closed: false,
        }
    }

    fn guard(&mut self, r: io::Result<()>) -> io::Result<()> {
        match r {
            Err(e) if e.kind() == io::ErrorKind::BrokenPipe => {
                self.closed = true;
                Ok(())
            }
            r => r,
        }
    }
}

impl<W: Write> Write for PipeSafe<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if !self.closed {
            let r = self.inner.write_all(buf);
            self.guard(r)?;
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        if self.closed {
            return Ok(());
        }
        let r = self.inner.flush();
        self.guard(r)
    }
}

/// The replay, writing the poses to `stdout` (unless `--output`) and the reports to `stderr`.
fn run(args: &Args, stdout: impl Write, stderr: impl Write) -> Result<ExitCode, String> {
    let mut stderr = PipeSafe::new(stderr);
    let config = args.config().map_err(|e| e.to_string())?;
    let g = config.geometry;
    let ticks = sample::ticks(
        g.track_width(),
        (g.left_metres_per_tick(), g.right_metres_per_tick()),
    );
    if let Some(path) = &args.write_sample_ticks {
        let mut w =
            BufWriter::new(File::create(path).map_err(|e| format!("{}: {e}", path.display()))?);
        let mut body = String::from("t,left,right\n");
        for (t, l, r) in &ticks {
            body.push_str(&format!("{t},{l},{r}\n"));
        }
        w.write_all(body.as_bytes()).map_err(|e| e.to_string())?;
        let _ = writeln!(stderr, "wrote {} rows to {}", ticks.len(), path.display());
        return Ok(ExitCode::SUCCESS);
    }

    let mut odom = Odometer::new(config).map_err(|e| e.to_string())?;
    let mut out: Box<dyn Write> = match &args.output {
        Some(path) => Box::new(BufWriter::new(
            File::create(path).map_err(|e| format!("{}: {e}", path.display()))?,
        )),
        None => Box::new(PipeSafe::new(BufWriter::new(stdout))),
    };

    let policy = Policy {
        strict: args.strict,
        resync_after: args.resync_after,
    };
    // The bag input is read whole before anything is written.
    let joints = match &args.bag {
        Some(path) => {
            let conversion =
                bag::Conversion::new(args.ticks_per_rev, args.gear_ratio, args.counter_bits);
            Some(bag::joint_rows(
                path,
                &args.topic,
                &args.left_joint,
                &args.right_joint,
                conversion,
            )?)
        }
        None => None,
    };
    let mut bag_out = match &args.bag_out {
        Some(path) => Some(bag::OdometryBag::create(path, &args.base_frame)?),
        None => None,
    };
    let stamps = joints.as_ref().map(|j| j.stamps.clone());
    let mut accepted = |number: usize, odom: &Odometer| -> io::Result<()> {
        let Some(b) = &mut bag_out else {
            return Ok(());
        };
        // A bag's own stamps; a CSV time rounded to the nanosecond.
        let stamp = match &stamps {
            Some(s) => s.get(number.wrapping_sub(1)).copied().unwrap_or_default(),
            None => ros2_bag::msg::Time::from_secs_f64(odom.time().unwrap_or(0.0)),
        };
        b.write(stamp, odom).map_err(io::Error::other)
    };
    // Each bad row is reported as `<file>:<line>: <reason>`, the evkit tools' one format
    // (`<file>: message <n>: <reason>` in a bag).
    let source = match (&args.bag, &args.input) {
        (Some(path), _) | (None, Some(path)) => path.display().to_string(),
        (None, None) if args.sample => "built-in sample".to_string(),
        (None, None) => "<stdin>".to_string(),
    };
    let unit = if args.bag.is_some() {
        format!("{source}: message ")
    } else {
        format!("{source}:")
    };
    let unit = unit.as_str();
    let mut damage = None;
    let outcome = if args.sample {
        write_header(&mut out).map_err(|e| e.to_string())?;
        let rows = ticks
            .iter()
            .enumerate()
            .map(|(i, &(t, l, r))| (i + 2, Ok(TickSample::new(t, l, r))));
        replay(
            &mut odom,
            rows,
            policy,
            unit,
            &mut out,
            &mut stderr,
            &mut accepted,
        )
    } else if let Some(joints) = joints {
        write_header(&mut out).map_err(|e| e.to_string())?;
        damage = joints.damage;
        replay(
            &mut odom,
            joints.rows.into_iter(),
            policy,
            unit,
            &mut out,
            &mut stderr,
            &mut accepted,
        )
    } else {
        let input: Box<dyn io::Read> = match &args.input {
            Some(path) => Box::new(BufReader::new(
                File::open(path).map_err(|e| format!("{}: {e}", path.display()))?,
            )),
            None => Box::new(io::stdin().lock()),
        };
        let rows = csv_rows(input).map_err(|e| format!("{source}: {e}"))?;
        write_header(&mut out).map_err(|e| e.to_string())?;
        replay(
            &mut odom,
            rows,
            policy,
            unit,
            &mut out,
            &mut stderr,
            &mut accepted,
        )
    }
    .map_err(|e| format!("writing output: {e}"))?;
    out.flush().map_err(|e| format!("writing output: {e}"))?;
    let written = match bag_out {
        Some(b) => {
            let n = b.written;
            b.finish()?;
            n
        }
        None => 0,
    };

    let summary = match outcome {
        Ok(s) => s,
        Err((line, _)) => {
            let _ = writeln!(stderr, "stopped at {unit}{line} (--strict)");
            return Ok(ExitCode::from(2));
        }
    };
    if let Some(damage) = damage {
        let _ = writeln!(stderr, "{damage}");
        if policy.strict {
            let _ = writeln!(stderr, "stopped at the damage (--strict)");
            return Ok(ExitCode::from(2));
        }
    }
    if let Some(path) = &args.bag_out {
        let _ = writeln!(
            stderr,
            "wrote {written} odometry messages ({}, {}) to {}",
            bag::ODOMETRY_TOPIC,
            bag::TF_TOPIC,
            path.display()
        );
    }
    let p = odom.pose();
    let (dl, dr) = odom.distance_rolled();
    let c = odom.covariance();
    if summary.rows > 0 && summary.accepted == 0 {
        let _ = writeln!(
            stderr,
            "error: none of the {} rows was accepted",
            summary.rows
        );
        return Ok(ExitCode::from(1));
    }
    let _ = writeln!(
        stderr,
        "{} rows: {} accepted, {} skipped, {} resynchronisations; end pose x = {:.4} m, y = {:.4} m, yaw = {:.4} rad \
         (unwrapped {:.4}); wheels rolled {:.2} m / {:.2} m; 1-sigma x {:.3} m, y {:.3} m, yaw {:.4} rad",
        summary.rows,
        summary.accepted,
        summary.skipped,
        summary.resyncs,
        p.x,
        p.y,
        p.yaw,
        odom.yaw_unwrapped(),
        dl,
        dr,
        c[(0, 0)].sqrt(),
        c[(1, 1)].sqrt(),
        c[(2, 2)].sqrt(),
    );
    if args.sample {
        let (x, y, _) = sample::EXPECTED_END;
        let miss = ((p.x - x).powi(2) + (p.y - y).powi(2)).sqrt();
        let _ = writeln!(
            stderr,
            "built-in sample: the drive ends at ({x:.3}, {y:.3}) m, heading turned {:.4} rad; \
             odometry is {miss:.4} m and {:.4} rad off (tick quantisation only)",
            sample::EXPECTED_YAW_UNWRAPPED,
            (odom.yaw_unwrapped() - sample::EXPECTED_YAW_UNWRAPPED).abs()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args, io::stdout().lock(), io::stderr().lock()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn replay_with(input: &[u8], policy: Policy) -> (String, String, Result<Summary, usize>) {
        let mut odom: Odometer = Odometer::new(OdometerConfig::default()).unwrap();
        let (mut out, mut err) = (Vec::new(), Vec::new());
        write_header(&mut out).unwrap();
        let r = replay(
            &mut odom,
            csv_rows(input).unwrap(),
            policy,
            "line ",
            &mut out,
            &mut err,
            &mut |_, _| Ok(()),
        )
        .unwrap();
        (
            String::from_utf8(out).unwrap(),
            String::from_utf8(err).unwrap(),
            r.map_err(|(line, _)| line),
        )
    }

    fn replay_text(input: &str, strict: bool) -> (String, String, Result<Summary, usize>) {
        replay_with(
            input.as_bytes(),
            Policy {
                strict,
                resync_after: 0,
            },
        )
    }

    const INPUT: &str = "t,left,right\n0,0,0\n0.005,1,1\nbad,1,1\n0.004,1,1\n0.01,2,x\n0.01,2,2\n";

    #[test]
    fn bad_rows_are_reported_with_line_numbers_and_skipped() {
        let (out, err, summary) = replay_text(INPUT, false);
        assert_eq!(
            summary,
            Ok(Summary {
                rows: 6,
                accepted: 3,
                skipped: 3,
                resyncs: 0
            })
        );
        let lines: Vec<&str> = err.lines().collect();
        assert_eq!(lines.len(), 3);
        assert!(
            lines[0].starts_with("warning: line 4: t = `bad`"),
            "{}",
            lines[0]
        );
        assert!(
            lines[1].starts_with("warning: line 5: time went backwards"),
            "{}",
            lines[1]
        );
        assert!(
            lines[2].starts_with("warning: line 6: right = `x`"),
            "{}",
            lines[2]
        );
        let rows: Vec<&str> = out.lines().collect();
        assert_eq!(
            rows[0],
            "t,x,y,yaw,v,omega,cov_xx,cov_xy,cov_xyaw,cov_yy,cov_yyaw,cov_yawyaw"
        );
        assert_eq!(rows.len(), 4);
        // Two ticks straight ahead by the last row.
        let last: Vec<f64> = rows[3].split(',').map(|v| v.parse().unwrap()).collect();
        assert_eq!(last.len(), 12);
        assert!((last[1] - 2.0 * 2.0 * std::f64::consts::PI * 0.27 / 100.0).abs() < 1e-12);
    }

    #[test]
    fn strict_mode_stops_at_the_first_bad_row() {
        let (out, err, summary) = replay_text(INPUT, true);
        assert_eq!(summary, Err(4));
        assert_eq!(err.lines().count(), 1);
        assert_eq!(out.lines().count(), 3);
    }

    #[test]
    fn crlf_bom_and_a_non_utf8_row_are_handled_row_by_row() {
        let mut input =
            b"\xef\xbb\xbft,left,right\r\n0,0,0\r\n0.005,1,\xff\r\n0.01,1,1\r\n".to_vec();
        input.extend_from_slice(b"\n");
        let (out, err, summary) = replay_with(
            &input,
            Policy {
                strict: false,
                resync_after: 0,
            },
        );
        assert_eq!(summary.unwrap().accepted, 2);
        assert!(
            err.starts_with("warning: line 3: right is not valid UTF-8"),
            "{err}"
        );
        assert_eq!(out.lines().count(), 3);
    }

    #[test]
    fn resync_after_n_refused_rows_recovers_from_a_board_restart() {
        let mut input = String::from("t,left,right\n");
        for k in 0..=100 {
            input.push_str(&format!(
                "{},{},{}\n",
                k as f64 * 0.005,
                1000 + k / 3,
                1000 + k / 3
            ));
        }
        // The board restarts at 0; five samples are refused, the next is the new reference.
        for k in 101..=120 {
            input.push_str(&format!(
                "{},{},{}\n",
                k as f64 * 0.005,
                (k - 101) / 3,
                (k - 101) / 3
            ));
        }
        let policy = Policy {
            strict: false,
            resync_after: 5,
        };
        let (_, err, summary) = replay_with(input.as_bytes(), policy);
        let summary = summary.unwrap();
        assert_eq!((summary.skipped, summary.resyncs), (5, 1), "{err}");
        assert!(err.lines().nth(5).unwrap().contains("resynchronised"));
        // Without the policy every later row is refused.
        let (_, _, strictless) = replay_text(&input, false);
        assert_eq!(strictless.unwrap().skipped, 20);
    }

    #[test]
    fn columns_are_found_by_name_and_counted() {
        let rows: Vec<Row> =
            csv_rows(&b"right, t ,extra,left\n5,0.1,z,7\n\n5,0.1,7\n\"5\",0.2,\"a,b\",8\n"[..])
                .unwrap()
                .collect();
        assert_eq!(rows[0], (2, Ok(TickSample::new(0.1, 7, 5))));
        assert_eq!(rows[1], (4, Err("expected 4 fields, found 3".into())));
        assert_eq!(
            rows[2],
            (5, Ok(TickSample::new(0.2, 8, 5))),
            "quoted fields"
        );
        assert_eq!(rows.len(), 3);
        assert!(csv_rows(&b"time,left,right\n"[..]).is_err());
        assert!(csv_rows(&b""[..]).is_err());
    }

    #[test]
    fn the_sample_drive_ends_where_it_was_built_to() {
        let g = Geometry::<f64>::paper_vehicle();
        let rows = sample::ticks(
            g.track_width(),
            (g.left_metres_per_tick(), g.right_metres_per_tick()),
        );
        let mut odom: Odometer = Odometer::new(OdometerConfig::default()).unwrap();
        for &(t, l, r) in &rows {
            odom.update(TickSample::new(t, l, r)).unwrap();
        }
        let p = odom.pose();
        let (x, y, _) = sample::EXPECTED_END;
        // Quantisation leaves under a tick per wheel at every sample: centimetres over 50 m.
        assert!(
            ((p.x - x).powi(2) + (p.y - y).powi(2)).sqrt() < 0.15,
            "{p:?}"
        );
        assert!((odom.yaw_unwrapped() - sample::EXPECTED_YAW_UNWRAPPED).abs() < 0.04);
    }

    fn args(extra: &[&str]) -> Args {
        Args::parse_from(std::iter::once("replay").chain(extra.iter().copied()))
    }

    fn temp_csv(name: &str, body: &str) -> PathBuf {
        let path =
            std::env::temp_dir().join(format!("wheel-odom-replay-{}-{name}", std::process::id()));
        std::fs::write(&path, body).unwrap();
        path
    }

    #[test]
    fn a_bad_row_is_reported_with_file_line_and_reason_and_strict_exits_2() {
        let path = temp_csv("bad.csv", INPUT);
        let input = path.to_str().unwrap();
        let (mut out, mut err) = (Vec::new(), Vec::new());
        let code = run(&args(&["--input", input]), &mut out, &mut err).unwrap();
        assert_eq!(code, ExitCode::SUCCESS);
        let err = String::from_utf8(err).unwrap();
        assert!(
            err.contains(&format!("{input}:4: t = `bad` is not a number")),
            "{err}"
        );
        assert_eq!(String::from_utf8(out).unwrap().lines().count(), 4);

        let (mut out, mut err) = (Vec::new(), Vec::new());
        let code = run(&args(&["--input", input, "--strict"]), &mut out, &mut err).unwrap();
        assert_eq!(code, ExitCode::from(2));
        let err = String::from_utf8(err).unwrap();
        assert!(
            err.contains(&format!("stopped at {input}:4 (--strict)")),
            "{err}"
        );
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn a_reader_that_stops_after_one_line_ends_the_run_quietly_with_success() {
        // `replay --sample | head -1`: read one line, close the pipe, the tool writes on.
        let (reader, writer) = io::pipe().unwrap();
        let run = std::thread::spawn(move || {
            let mut err = Vec::new();
            let code = run(&args(&["--sample"]), writer, &mut err);
            (code, String::from_utf8(err).unwrap())
        });
        let mut first = String::new();
        io::BufRead::read_line(&mut BufReader::new(reader), &mut first).unwrap();
        assert!(first.starts_with("t,x,y,yaw"), "{first}");
        let (code, err) = run.join().expect("no panic");
        assert_eq!(code, Ok(ExitCode::SUCCESS));
        assert!(!err.contains("error"), "{err}");
    }

    #[test]
    fn the_committed_sample_input_replays_without_a_bad_row() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/replay/ticks.csv");
        let (mut out, mut err) = (Vec::new(), Vec::new());
        let code = run(&args(&["--input", path, "--strict"]), &mut out, &mut err).unwrap();
        assert_eq!(code, ExitCode::SUCCESS, "{}", String::from_utf8_lossy(&err));
        assert_eq!(String::from_utf8(out).unwrap().lines().count(), 2001);
    }
}
