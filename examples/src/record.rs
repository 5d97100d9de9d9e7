//! What a run leaves behind: one row per control step (`log.csv`), the summary
//! (`summary.json` and the table), and the data of the plots.
//!
//! Error figures compare estimates with the simulator's truth, all in the `map` frame:
//! * **tracking**: the distance from the true rear-axle position to the nearest point of the
//!   reference path (a lateral error by construction), signed left-positive in `log.csv`;
//! * **localisation**: the horizontal distance between an estimate and the true position, for
//!   the fused estimate, wheel odometry alone and VIO alone; RMSE over the control steps and the
//!   final value, in metres and as a percentage of the distance driven;
//! * **heading**: the wrapped difference of the headings.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

use serde::Serialize;

use crate::AppError;
use crate::faults::Fault;
use crate::glue::{Planar, wrap};
use crate::stack::{Module, StackCounters, Timings};

/// One control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// Time, s.
    pub t: f64,
    /// True pose (`map`).
    pub truth: Planar,
    /// True speed, m/s.
    pub true_speed: f64,
    /// True steering angle, rad.
    pub true_steering: f64,
    /// Fused estimate (`map`); NaN before the EKF's first message.
    pub fused: Planar,
    /// Standard deviations of the fused x, y (m) and heading (rad).
    pub fused_sigma: [f64; 3],
    /// Wheel odometry alone (`map`).
    pub wheel: Planar,
    /// VIO alone (`map`); NaN before it initialised.
    pub vio: Planar,
    /// Reference at the NMPC's progress: x, y, heading, speed.
    pub reference: (f64, f64, f64, f64),
    /// Command sent to the PCU (after the driver's limiter): speed, steering, brake; NaN when
    /// none was sent this step.
    pub command: (f64, f64, f64),
    /// PCU mode reported (`standby`, `autonomous`, `emergency_stop`, `none`).
    pub pcu_mode: &'static str,
    /// PCU status flags (bits, protocol 1).
    pub pcu_flags: u8,
    /// NMPC command status.
    pub solver_status: &'static str,
    /// NMPC solve time, ms.
    pub solve_ms: f64,
    /// Signed lateral distance of the truth from the reference path, m.
    pub tracking_error: f64,
}

impl Row {
    /// Horizontal error of the fused estimate, m.
    pub fn fused_error(&self) -> f64 {
        self.fused.distance(&self.truth)
    }
    /// Horizontal error of the wheel odometry, m.
    pub fn wheel_error(&self) -> f64 {
        self.wheel.distance(&self.truth)
    }
    /// Horizontal error of the VIO (NaN before it initialised), m.
    pub fn vio_error(&self) -> f64 {
        self.vio.distance(&self.truth)
    }
}

/// The header of `log.csv`.
pub const LOG_HEADER: &str = "t,true_x,true_y,true_yaw,true_speed,true_steering,\
fused_x,fused_y,fused_yaw,fused_sigma_x,fused_sigma_y,fused_sigma_yaw,\
wheel_x,wheel_y,wheel_yaw,vio_x,vio_y,vio_yaw,\
ref_x,ref_y,ref_yaw,ref_speed,cmd_speed,cmd_steering,cmd_brake,\
pcu_mode,pcu_flags,solver_status,solve_ms,tracking_error,fused_error,wheel_error,vio_error";

/// Something that happened to a fault and how the stack handled it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultReport {
    /// The fault, as written on the command line (`--vio-outage 40:10`).
    pub fault: String,
    /// What it is.
    pub description: String,
    /// How the stack handled it, with the figures that show it.
    pub outcome: String,
    /// Whether the stack met the goal for it.
    pub handled: bool,
}

/// p50 / p99 / max of a module's compute time, ms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TimingSummary {
    /// Calls.
    pub calls: usize,
    /// Median, ms.
    pub p50_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// Largest, ms.
    pub max_ms: f64,
    /// Total, s.
    pub total_s: f64,
}

/// Every figure of the summary table (`summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Distance the car drove (true path length), m.
    pub distance_m: f64,
    /// RMSE of the truth's distance to the reference path, m.
    pub tracking_rmse_m: f64,
    /// Largest distance of the truth to the reference path, m.
    pub tracking_max_m: f64,
    /// Mean signed lateral offset (left positive), m.
    pub tracking_lateral_mean_m: f64,
    /// RMSE of the fused position error, m.
    pub localisation_rmse_m: f64,
    /// Fused position error at the end, m.
    pub localisation_final_m: f64,
    /// `localisation_rmse_m` as % of `distance_m`.
    pub localisation_rmse_pct: f64,
    /// `localisation_final_m` as % of `distance_m`.
    pub localisation_final_pct: f64,
    /// RMSE of the fused heading error, degrees.
    pub heading_rmse_deg: f64,
    /// Fused heading error at the end, degrees.
    pub heading_final_deg: f64,
    /// Wheel odometry alone: RMSE, m.
    pub wheel_only_rmse_m: f64,
    /// Wheel odometry alone: final, m.
    pub wheel_only_final_m: f64,
    /// Wheel odometry alone: RMSE as % of distance.
    pub wheel_only_rmse_pct: f64,
    /// Wheel odometry alone: heading RMSE, degrees.
    pub wheel_only_heading_rmse_deg: f64,
    /// VIO alone: RMSE, m (from its initialisation on).
    pub vio_only_rmse_m: f64,
    /// VIO alone: final, m.
    pub vio_only_final_m: f64,
    /// VIO alone: RMSE as % of distance.
    pub vio_only_rmse_pct: f64,
    /// VIO alone: heading RMSE, degrees.
    pub vio_only_heading_rmse_deg: f64,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Wall-clock time, s.
    pub wall_time_s: f64,
    /// Simulated time per wall-clock time.
    pub realtime_factor: f64,
    /// Every command sent was inside the speed, steering and steering-rate limits.
    pub commands_in_bounds: bool,
    /// Largest steering rate between two consecutive commands, rad/s.
    pub max_command_steering_rate: f64,
    /// The car reached the end of the course and stopped there.
    pub completed: bool,
    /// `images` or `features`.
    pub vision: String,
    /// The run's seed.
    pub seed: u64,
    /// Course length, m.
    pub course_length_m: f64,
    /// Fused estimates per second of simulated time (the EKF's output rate), Hz.
    pub ekf_output_hz: f64,
    /// Mean stereo features per frame given to the filter.
    pub features_per_frame: f64,
    /// Compute time per module.
    pub timing: std::collections::BTreeMap<String, TimingSummary>,
    /// Counters of refused and gated inputs.
    pub counters: CountersSummary,
    /// The faults injected and how each was handled.
    pub faults: Vec<FaultReport>,
}

/// [`StackCounters`] in the summary.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CountersSummary {
    /// Encoder samples refused by the odometer.
    pub encoder_refused: u64,
    /// Times the odometer took a new reference after a count or clock discontinuity.
    pub encoder_resyncs: u64,
    /// IMU samples refused by msckf.
    pub imu_refused: u64,
    /// Frames refused by the VIO.
    pub frames_refused: u64,
    /// EKF messages refused.
    pub ekf_refused: u64,
    /// Wheel twists rejected by the EKF's gate.
    pub wheel_gated: u64,
    /// VIO poses rejected by the gate.
    pub vio_pose_gated: u64,
    /// VIO twists rejected by the gate.
    pub vio_twist_gated: u64,
    /// VIO zero-velocity updates.
    pub zero_velocity_updates: u64,
    /// NMPC steps that fell back.
    pub nmpc_fallbacks: u64,
    /// EKF message parts refused (physical limits, non-finite or absurd results).
    pub ekf_parts_refused: u64,
    /// Control steps braked because the EKF reported `Diverged`.
    pub ekf_diverged_steps: u64,
}

impl From<StackCounters> for CountersSummary {
    fn from(c: StackCounters) -> Self {
        Self {
            encoder_refused: c.encoder_refused,
            encoder_resyncs: c.encoder_resyncs,
            imu_refused: c.imu_refused,
            frames_refused: c.frames_refused,
            ekf_refused: c.ekf_refused,
            wheel_gated: c.gated[0],
            vio_pose_gated: c.gated[1],
            vio_twist_gated: c.gated[2],
            zero_velocity_updates: c.zero_velocity_updates,
            nmpc_fallbacks: c.nmpc_fallbacks,
            ekf_parts_refused: c.ekf_parts_refused,
            ekf_diverged_steps: c.ekf_diverged_steps,
        }
    }
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct RunRecord {
    /// One row per control step.
    pub rows: Vec<Row>,
    /// The reference path (`map`).
    pub reference: Vec<[f64; 2]>,
    /// 2-D segments of the scene (walls, pillars, boxes), `map`.
    pub walls: Vec<[(f64, f64); 2]>,
    /// The faults injected.
    pub faults: Vec<Fault>,
    /// Compute times.
    pub timings: Timings,
    /// Counters.
    pub counters: StackCounters,
    /// The summary.
    pub summary: Summary,
}

/// Root mean square of the finite values (NaN when there are none).
pub fn rms(values: impl IntoIterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for v in values {
        if v.is_finite() {
            s += v * v;
            n += 1;
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

/// The `q`-quantile (0..1) of the samples by nearest rank (NaN when empty).
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[k]
}

/// The timing summary of each module that ran (and of the renderer, given separately).
pub fn timing_summary(
    timings: &Timings,
    extra: &[(&str, &[f64])],
) -> std::collections::BTreeMap<String, TimingSummary> {
    let mut out = std::collections::BTreeMap::new();
    let mut add = |name: &str, samples: &[f64]| {
        if samples.is_empty() {
            return;
        }
        let mut s: Vec<f64> = samples.to_vec();
        s.sort_by(f64::total_cmp);
        out.insert(
            name.to_string(),
            TimingSummary {
                calls: s.len(),
                p50_ms: 1e3 * quantile(&s, 0.5),
                p99_ms: 1e3 * quantile(&s, 0.99),
                max_ms: 1e3 * s[s.len() - 1],
                total_s: s.iter().sum(),
            },
        );
    };
    for m in Module::ALL {
        add(m.name(), timings.samples(m));
    }
    for (name, samples) in extra {
        add(name, samples);
    }
    out
}

/// Whether every sent command stays inside `[v_min, v_max]`, `|δ| ≤ δ_max` and
/// `|Δδ/Δt| ≤ rate_max` between consecutive sent commands (1e-6 tolerance for the wire's
/// quantisation); also returns the largest rate seen.
pub fn commands_in_bounds(
    rows: &[Row],
    speed: (f64, f64),
    steering: f64,
    rate: f64,
) -> (bool, f64) {
    let mut ok = true;
    let mut max_rate: f64 = 0.0;
    let mut last: Option<(f64, f64)> = None;
    for r in rows {
        let (v, d, _) = r.command;
        if !(v.is_finite() && d.is_finite()) {
            continue;
        }
        ok &= v >= speed.0 - 1e-6 && v <= speed.1 + 1e-6 && d.abs() <= steering + 1e-6;
        if let Some((t0, d0)) = last
            && r.t > t0
        {
            let rr = (d - d0).abs() / (r.t - t0);
            max_rate = max_rate.max(rr);
            // The wire quantises the angle to 1e-4 rad.
            ok &= (d - d0).abs() <= rate * (r.t - t0) + 2e-4;
        }
        last = Some((r.t, d));
    }
    (ok, max_rate)
}

/// Distance along the true path, m.
pub fn distance_driven(rows: &[Row]) -> f64 {
    rows.windows(2)
        .map(|w| w[1].truth.distance(&w[0].truth))
        .sum()
}

/// Writes `log.csv`.
///
/// # Errors
/// [`AppError::Io`] naming the file.
pub fn write_log(rows: &[Row], path: &Path) -> Result<(), AppError> {
    let io = |e| AppError::Io {
        path: path.display().to_string(),
        source: e,
    };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut w = std::io::BufWriter::new(file);
    writeln!(w, "{LOG_HEADER}").map_err(io)?;
    let mut line = String::with_capacity(512);
    for r in rows {
        line.clear();
        let f = |x: f64| -> String {
            if x.is_finite() {
                format!("{x:.6}")
            } else {
                String::new()
            }
        };
        let _ = write!(
            line,
            "{:.3},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.t,
            f(r.truth.x),
            f(r.truth.y),
            f(wrap(r.truth.yaw)),
            f(r.true_speed),
            f(r.true_steering),
            f(r.fused.x),
            f(r.fused.y),
            f(wrap(r.fused.yaw)),
            f(r.fused_sigma[0]),
            f(r.fused_sigma[1]),
            f(r.fused_sigma[2]),
            f(r.wheel.x),
            f(r.wheel.y),
            f(wrap(r.wheel.yaw)),
            f(r.vio.x),
            f(r.vio.y),
            f(wrap(r.vio.yaw)),
            f(r.reference.0),
            f(r.reference.1),
            f(wrap(r.reference.2)),
            f(r.reference.3),
            f(r.command.0),
            f(r.command.1),
            f(r.command.2),
            r.pcu_mode,
            r.pcu_flags,
            r.solver_status,
            f(r.solve_ms),
            f(r.tracking_error),
            f(r.fused_error()),
            f(r.wheel_error()),
            f(r.vio_error()),
        );
        writeln!(w, "{line}").map_err(io)?;
    }
    w.flush().map_err(io)
}

/// Writes `summary.json`.
///
/// # Errors
/// [`AppError::Io`] naming the file.
pub fn write_summary(summary: &Summary, path: &Path) -> Result<(), AppError> {
    let io = |e| AppError::Io {
        path: path.display().to_string(),
        source: e,
    };
    let text = serde_json::to_string_pretty(summary)
        .map_err(|e| io(std::io::Error::other(e.to_string())))?;
    std::fs::write(path, text + "\n").map_err(io)
}

/// The summary as a text table (what `full-stack-sim` prints).
pub fn summary_table(s: &Summary) -> String {
    let mut t = String::new();
    let pct = |m: f64| {
        if s.distance_m > 0.0 {
            100.0 * m / s.distance_m
        } else {
            f64::NAN
        }
    };
    let _ = writeln!(
        t,
        "run: {} vision, seed {}, {:.1} s simulated in {:.1} s (×{:.1} real time){}",
        s.vision,
        s.seed,
        s.sim_time_s,
        s.wall_time_s,
        s.realtime_factor,
        if s.completed {
            ", course completed"
        } else {
            ""
        }
    );
    let _ = writeln!(
        t,
        "distance driven            {:>8.2} m (course {:.1} m)",
        s.distance_m, s.course_length_m
    );
    let _ = writeln!(
        t,
        "tracking (truth vs path)   RMSE {:>6.3} m   max {:>6.3} m   mean lateral {:+.3} m",
        s.tracking_rmse_m, s.tracking_max_m, s.tracking_lateral_mean_m
    );
    let _ = writeln!(
        t,
        "localisation               RMSE            final           heading RMSE"
    );
    let _ = writeln!(
        t,
        "  fused (EKF)              {:>6.3} m {:>5.2} %  {:>6.3} m {:>5.2} %  {:>6.2}° (final {:.2}°)",
        s.localisation_rmse_m,
        s.localisation_rmse_pct,
        s.localisation_final_m,
        s.localisation_final_pct,
        s.heading_rmse_deg,
        s.heading_final_deg
    );
    let _ = writeln!(
        t,
        "  wheel odometry alone     {:>6.3} m {:>5.2} %  {:>6.3} m {:>5.2} %  {:>6.2}°",
        s.wheel_only_rmse_m,
        s.wheel_only_rmse_pct,
        s.wheel_only_final_m,
        pct(s.wheel_only_final_m),
        s.wheel_only_heading_rmse_deg
    );
    let _ = writeln!(
        t,
        "  VIO alone                {:>6.3} m {:>5.2} %  {:>6.3} m {:>5.2} %  {:>6.2}°",
        s.vio_only_rmse_m,
        s.vio_only_rmse_pct,
        s.vio_only_final_m,
        pct(s.vio_only_final_m),
        s.vio_only_heading_rmse_deg
    );
    let _ = writeln!(
        t,
        "commands in bounds         {} (max steering rate {:.3} rad/s)",
        if s.commands_in_bounds { "yes" } else { "NO" },
        s.max_command_steering_rate
    );
    let _ = writeln!(
        t,
        "EKF output {:.0} Hz; {:.0} features per frame; {} wheel twists and {} VIO poses gated",
        s.ekf_output_hz, s.features_per_frame, s.counters.wheel_gated, s.counters.vio_pose_gated
    );
    let _ = writeln!(
        t,
        "compute per call           p50        p99        max      total"
    );
    for (name, m) in &s.timing {
        let _ = writeln!(
            t,
            "  {:<22} {:>7.3} ms {:>7.3} ms {:>7.3} ms {:>7.2} s  ({} calls)",
            name, m.p50_ms, m.p99_ms, m.max_ms, m.total_s, m.calls
        );
    }
    if s.faults.is_empty() {
        let _ = writeln!(t, "faults                     none");
    } else {
        let _ = writeln!(t, "faults");
        for f in &s.faults {
            let _ = writeln!(
                t,
                "  [{}] {} — {}",
                if f.handled { "ok" } else { "FAIL" },
                f.description,
                f.outcome
            );
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rms_and_quantiles() {
        assert!((rms([3.0, 4.0, f64::NAN]) - (12.5f64).sqrt()).abs() < 1e-12);
        assert!(rms([f64::NAN]).is_nan());
        let s = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&s, 0.5), 2.0);
        assert_eq!(quantile(&s, 0.99), 4.0);
        assert_eq!(quantile(&s, 0.0), 1.0);
    }

    fn row(t: f64, cmd: (f64, f64, f64)) -> Row {
        Row {
            t,
            truth: Planar::default(),
            true_speed: 0.0,
            true_steering: 0.0,
            fused: Planar::default(),
            fused_sigma: [0.0; 3],
            wheel: Planar::default(),
            vio: Planar::new(f64::NAN, f64::NAN, f64::NAN),
            reference: (0.0, 0.0, 0.0, 0.0),
            command: cmd,
            pcu_mode: "autonomous",
            pcu_flags: 0,
            solver_status: "converged",
            solve_ms: 0.1,
            tracking_error: 0.0,
        }
    }

    #[test]
    fn command_bounds_check_every_limit() {
        let lim = ((0.0, 1.0), 0.6, 0.42);
        let good = [row(0.0, (0.5, 0.0, 0.0)), row(0.1, (0.6, 0.04, 0.0))];
        assert!(commands_in_bounds(&good, lim.0, lim.1, lim.2).0);
        let fast = [row(0.0, (0.5, 0.0, 0.0)), row(0.1, (0.6, 0.1, 0.0))];
        let (ok, rate) = commands_in_bounds(&fast, lim.0, lim.1, lim.2);
        assert!(!ok && (rate - 1.0).abs() < 1e-9);
        assert!(!commands_in_bounds(&[row(0.0, (1.2, 0.0, 0.0))], lim.0, lim.1, lim.2).0);
        assert!(!commands_in_bounds(&[row(0.0, (0.5, -0.7, 0.0))], lim.0, lim.1, lim.2).0);
        // Steps without a command are skipped, and the rate is taken over the real interval.
        let gap = [
            row(0.0, (0.5, 0.0, 0.0)),
            row(0.1, (f64::NAN, f64::NAN, f64::NAN)),
            row(1.0, (0.5, 0.4, 0.0)),
        ];
        assert!(commands_in_bounds(&gap, lim.0, lim.1, lim.2).0);
    }

    #[test]
    fn the_log_has_one_line_per_row_and_empty_cells_for_nan() {
        let dir = std::env::temp_dir().join(format!("evkit-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("log.csv");
        write_log(&[row(0.0, (0.5, 0.0, 0.0)), row(0.1, (0.5, 0.0, 0.0))], &p).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        let n = LOG_HEADER.split(',').count();
        for l in &lines {
            assert_eq!(l.split(',').count(), n);
        }
        assert!(
            lines[1].contains(",,,"),
            "VIO columns empty before it initialised"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
