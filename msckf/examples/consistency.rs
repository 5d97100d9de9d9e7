//! Consistency and recovery of a VIO run through simulated camera failures: reads the `euroc`
//! runner's per-frame CSV (`--frames-out`) and the ground truth, and prints, before, through
//! and after the run's events (its dropped and blanked frames), the position NEES, how long
//! the position error stays beyond the filter's 3σ, and how soon tracking recovers.
//!
//! ```text
//! cargo run --release -p msckf --example consistency -- mav0/state_groundtruth_estimate0/data.csv frames.csv [--after 10] [--baseline 5]
//! ```
//!
//! The truth is brought into the filter's world by the four directions the filter cannot
//! observe, fixed at its first estimate: the yaw that best maps the true orientation onto the
//! estimated one there, and the translation that makes the two positions equal there (roll and
//! pitch are not aligned: their error is the filter's, in its covariance). Truth poses are
//! interpolated at each row's filter time (`t_state`; linear position, slerp rotation).
//! Position NEES `eᵀ P⁻¹ e` with `e` the estimated minus the true position and `P` the
//! filter's 3×3 position covariance; a consistent filter has mean 3, and NEES above the χ²₃
//! 99.73 % quantile (14.16) means the error is beyond the 3σ ellipsoid. The rotation NEES
//! uses `δθ = Log(R_true R̂ᵀ)` (world frame, the filter's convention) and the rotation
//! covariance, same bound.
//!
//! Phases: `before` (first estimate to the first event frame), `during` (first to last event
//! frame), `after` (from the first kept frame after the events, for `--after` seconds), `rest`
//! (then to the end) and `all`. Recovery: the median of the tracked features (`tracked`, kept
//! from the previous frame) over the `--baseline` seconds before the events, and the time from
//! the first kept frame after them to the first frame tracking more than half of it; and to
//! the first filter update that uses features. `--compare` evaluates another run (e.g. the
//! same sequence without events) over the same phases, so a filter that is already
//! overconfident without events can be told apart from one an event makes so.

#[path = "common/cli.rs"]
mod cli;

use clap::Parser;
use cli::Failure;
use msckf::eval::Trajectory;
use msckf::filter::chi2::chi2_quantile;
use msckf::sim::interpolate_pose;
use nalgebra::{Isometry3, Matrix3, Quaternion, UnitQuaternion, Vector3};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Consistency and recovery of a VIO run through camera failures.
#[derive(Parser, Debug)]
#[command(
    version,
    about = "Position/rotation NEES, time beyond 3 sigma and tracking recovery of a VIO run \
(the euroc runner's --frames-out CSV) against its ground truth, before, through and after its \
dropped or blanked frames.",
    long_about = "Position/rotation NEES, time beyond 3 sigma and tracking recovery of a VIO run \
against its ground truth, before, through and after its dropped or blanked frames. FRAMES is the \
euroc runner's --frames-out CSV; REFERENCE a TUM file or EuRoC ground truth (.csv). The truth is \
aligned to the filter's first estimate by yaw and translation only (the directions a VIO cannot \
observe). NEES above the chi-square(3) 99.73 % quantile, 14.16, is an error beyond the filter's \
3-sigma ellipsoid.

Example:
  euroc mav0 --out est.tum --outage 40:10 --frames-out frames.csv && \\
consistency mav0/state_groundtruth_estimate0/data.csv frames.csv"
)]
struct Args {
    /// Ground truth (TUM, or EuRoC ground truth `.csv`).
    reference: PathBuf,
    /// The runner's per-frame CSV (`euroc --frames-out`).
    frames: PathBuf,
    /// Length of the `after` phase, seconds from the first kept frame after the events.
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    after: f64,
    /// The seconds before the events whose median of tracked features recovery is measured
    /// against.
    #[arg(long, value_name = "S", default_value_t = 5.0)]
    baseline: f64,
    /// Stop at the first bad row of the reference (exit code 2) instead of skipping it.
    #[arg(long)]
    strict: bool,
    /// Also write one CSV row per evaluated estimate: t (s after the first frame), the
    /// position error (m, x y z), the filter's position σ (m, x y z), the rotation error (rad,
    /// world frame x y z), the rotation σ, position NEES, rotation NEES.
    #[arg(long, value_name = "FILE")]
    series: Option<PathBuf>,
    /// Another run's per-frame CSV (e.g. the same sequence without events): each phase is
    /// also evaluated on it over the same times (`comp.` lines).
    #[arg(long, value_name = "FILE")]
    compare: Option<PathBuf>,
}

/// One row of the runner's per-frame CSV.
#[derive(Debug, Clone)]
struct Row {
    /// Frame stamp, s.
    t: f64,
    /// `keep`, `drop` or `blank`.
    event: String,
    processed: bool,
    tracked: usize,
    used: usize,
    /// The filter after the frame: time, pose, position and rotation covariance.
    state: Option<State>,
}

/// The filter after a frame: its time (s), pose, position covariance (m²) and rotation
/// covariance (rad²).
type State = (f64, Isometry3<f64>, Matrix3<f64>, Matrix3<f64>);

fn parse_rows(path: &Path) -> Result<Vec<Row>, Failure> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Failure::Error(format!("cannot read {}: {e}", path.display())))?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        // Not a `--strict` matter: a run's rows are all read or the file is refused.
        let bad = |why: String| Failure::Error(format!("{}:{}: {why}", path.display(), i + 1));
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 28 {
            return Err(bad(format!("expected 28 columns, got {}", f.len())));
        }
        let num = |k: usize| {
            f[k].parse::<f64>()
                .map_err(|_| bad(format!("column {}: `{}` is not a number", k + 1, f[k])))
        };
        let whole = |k: usize| {
            f[k].parse::<usize>()
                .map_err(|_| bad(format!("column {}: `{}` is not a count", k + 1, f[k])))
        };
        let ns = f[0]
            .parse::<i64>()
            .map_err(|_| bad(format!("`{}` is not a stamp in ns", f[0])))?;
        let state = if f[8].is_empty() {
            None
        } else {
            let v: Vec<f64> = (8..28).map(num).collect::<Result<_, _>>()?;
            let q = Quaternion::new(v[4], v[5], v[6], v[7]);
            if !(q.norm() > 0.5 && v.iter().all(|x| x.is_finite())) {
                return Err(bad("a non-finite state or a bad quaternion".into()));
            }
            let sym = |o: usize| {
                Matrix3::new(
                    v[o],
                    v[o + 1],
                    v[o + 2],
                    v[o + 1],
                    v[o + 3],
                    v[o + 4],
                    v[o + 2],
                    v[o + 4],
                    v[o + 5],
                )
            };
            let pose = Isometry3::from_parts(
                Vector3::new(v[1], v[2], v[3]).into(),
                UnitQuaternion::from_quaternion(q),
            );
            Some((v[0], pose, sym(8), sym(14)))
        };
        rows.push(Row {
            t: ns as f64 * 1e-9,
            event: f[1].to_string(),
            processed: whole(2)? == 1,
            tracked: whole(4)?,
            used: whole(5)?,
            state,
        });
    }
    Ok(rows)
}

/// The reference pose at `t`, interpolated; `None` outside it.
fn truth_at(reference: &Trajectory, t: f64) -> Option<Isometry3<f64>> {
    let ts = reference.timestamps();
    let k = ts.partition_point(|&s| s <= t);
    if k == 0 || k >= ts.len() {
        return (ts.last() == Some(&t)).then(|| reference.poses()[ts.len() - 1]);
    }
    let (a, b) = (ts[k - 1], ts[k]);
    Some(interpolate_pose(
        &reference.poses()[k - 1],
        &reference.poses()[k],
        (t - a) / (b - a),
    ))
}

/// NEES `xᵀ P⁻¹ x`, `None` when `P` is not positive definite.
fn nees(x: &Vector3<f64>, p: &Matrix3<f64>) -> Option<f64> {
    let c = p.cholesky()?;
    Some(x.dot(&c.solve(x)))
}

/// One evaluated row.
struct Eval {
    t: f64,
    pos_nees: f64,
    rot_nees: f64,
    error: f64,
}

/// The evaluated estimates with frame times in `[lo, hi)`.
fn pick(evals: &[Eval], lo: f64, hi: f64) -> Vec<&Eval> {
    evals.iter().filter(|e| e.t >= lo && e.t < hi).collect()
}

/// The statistics of a phase.
fn phase(name: &str, rows: &[&Eval], bound: f64, dt: f64) -> String {
    if rows.is_empty() {
        return format!("{name:<7} no estimates");
    }
    let mut nees: Vec<f64> = rows.iter().map(|r| r.pos_nees).collect();
    nees.sort_by(f64::total_cmp);
    let mean = nees.iter().sum::<f64>() / nees.len() as f64;
    let over = rows.iter().filter(|r| r.pos_nees > bound).count();
    let rot_over = rows.iter().filter(|r| r.rot_nees > bound).count();
    // Longest stretch of consecutive rows beyond the bound, seconds.
    let (mut longest, mut start): (f64, Option<f64>) = (0.0, None);
    for r in rows {
        if r.pos_nees > bound {
            let s = *start.get_or_insert(r.t);
            longest = longest.max(r.t - s + dt);
        } else {
            start = None;
        }
    }
    let max_err = rows.iter().map(|r| r.error).fold(0.0, f64::max);
    format!(
        "{name:<7} {:>5} rows  pos NEES mean {mean:8.2} median {:8.2} max {:9.2}  beyond 3σ {:5.1} % (longest {longest:5.2} s)  rot NEES beyond 3σ {:5.1} %  max error {max_err:.3} m",
        rows.len(),
        nees[nees.len() / 2],
        nees[nees.len() - 1],
        100.0 * over as f64 / rows.len() as f64,
        100.0 * rot_over as f64 / rows.len() as f64,
    )
}

/// The evaluated estimates of `rows` (truth aligned at the first estimate), the alignment's
/// yaw (rad) and the first estimate's time; the per-row series appended to `series`.
fn evaluate(
    rows: &[Row],
    reference: &Trajectory,
    mut series: Option<&mut String>,
) -> Result<(Vec<Eval>, f64, f64), Failure> {
    let first = rows
        .iter()
        .find_map(|r| r.state.map(|s| (r, s)))
        .ok_or("the run has no estimate (the filter never initialised)")?;
    let (t1, est1, _, _) = first.1;
    let truth1 = truth_at(reference, t1)
        .ok_or_else(|| format!("the reference does not cover the first estimate at {t1:.3} s"))?;
    // Yaw of R̂ R_trueᵀ (least squares over the rotation's xy block), then the translation.
    let m = (est1.rotation * truth1.rotation.inverse()).to_rotation_matrix();
    let m = m.matrix();
    let yaw = (m[(1, 0)] - m[(0, 1)]).atan2(m[(0, 0)] + m[(1, 1)]);
    let r_align = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    let align = |p: &Isometry3<f64>| {
        let t =
            r_align * (p.translation.vector - truth1.translation.vector) + est1.translation.vector;
        Isometry3::from_parts(t.into(), r_align * p.rotation)
    };
    let t0 = rows.first().map_or(0.0, |r| r.t);
    let mut evals = Vec::new();
    let mut uncovered = 0;
    for r in rows {
        let Some((t, est, p_cov, r_cov)) = r.state else {
            continue;
        };
        let Some(truth) = truth_at(reference, t).map(|p| align(&p)) else {
            uncovered += 1;
            continue;
        };
        let e = est.translation.vector - truth.translation.vector;
        let dtheta = (truth.rotation * est.rotation.inverse()).scaled_axis();
        let (Some(pn), Some(rn)) = (nees(&e, &p_cov), nees(&dtheta, &r_cov)) else {
            return Err(
                format!("row at {t:.3} s: a covariance that is not positive definite").into(),
            );
        };
        if let Some(out) = series.as_deref_mut() {
            use std::fmt::Write as _;
            let sd = |c: &Matrix3<f64>, i: usize| c[(i, i)].sqrt();
            let _ = writeln!(
                out,
                "{:.3},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{pn:.3},{rn:.3}",
                r.t - t0,
                e.x,
                e.y,
                e.z,
                sd(&p_cov, 0),
                sd(&p_cov, 1),
                sd(&p_cov, 2),
                dtheta.x,
                dtheta.y,
                dtheta.z,
                sd(&r_cov, 0),
                sd(&r_cov, 1),
                sd(&r_cov, 2)
            );
        }
        evals.push(Eval {
            t: r.t,
            pos_nees: pn,
            rot_nees: rn,
            error: e.norm(),
        });
    }
    if uncovered > 0 {
        cli::say(&format!(
            "consistency: note: {uncovered} estimates outside the reference, not evaluated"
        ));
    }
    Ok((evals, yaw, t1))
}

fn run(args: &Args) -> Result<(), Failure> {
    for (name, v) in [("--after", args.after), ("--baseline", args.baseline)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(format!("{name} {v} must be a positive number of seconds").into());
        }
    }
    let reference = cli::load_trajectory("consistency", &args.reference, args.strict)?;
    let rows = parse_rows(&args.frames)?;
    let mut series = String::from("#t,ex,ey,ez,sx,sy,sz,rx,ry,rz,srx,sry,srz,pos_nees,rot_nees\n");
    let (evals, yaw, t1) = evaluate(&rows, &reference, args.series.as_ref().map(|_| &mut series))?;
    if let Some(path) = &args.series {
        std::fs::write(path, &series)
            .map_err(|e| Failure::Error(format!("cannot write {}: {e}", path.display())))?;
    }
    let compare = match &args.compare {
        Some(path) => Some(evaluate(&parse_rows(path)?, &reference, None)?.0),
        None => None,
    };
    let bound = chi2_quantile(0.9973, 3);
    let mut gaps: Vec<f64> = rows.windows(2).map(|w| w[1].t - w[0].t).collect();
    gaps.sort_by(f64::total_cmp);
    let dt = gaps.get(gaps.len() / 2).copied().unwrap_or(0.05);
    let t0 = rows.first().map_or(0.0, |r| r.t);

    let mut o = cli::stdout();
    writeln!(
        o,
        "run          {} frames, {} estimates evaluated from {:.2} s (aligned there: yaw {:.2}°, translation)",
        rows.len(),
        evals.len(),
        t1 - t0,
        yaw.to_degrees()
    )?;
    // A phase's line, and the comparison run's over the same times.
    let line = |o: &mut dyn Write, name: &str, lo: f64, hi: f64| -> Result<(), Failure> {
        writeln!(o, "{}", phase(name, &pick(&evals, lo, hi), bound, dt))?;
        if let Some(c) = &compare {
            writeln!(o, "{}", phase("  comp.", &pick(c, lo, hi), bound, dt))?;
        }
        Ok(())
    };
    let events: Vec<&Row> = rows.iter().filter(|r| r.event != "keep").collect();
    match (events.first(), events.last()) {
        (Some(a), Some(b)) => {
            let (start, end) = (a.t, b.t);
            let back = rows
                .iter()
                .find(|r| r.t > end && r.processed && r.event == "keep")
                .map_or(f64::INFINITY, |r| r.t);
            let dropped = events.iter().filter(|r| r.event == "drop").count();
            writeln!(
                o,
                "events       {} frames from {:.2} to {:.2} s ({dropped} dropped, {} blanked); images back at {:.2} s",
                events.len(),
                start - t0,
                end - t0,
                events.len() - dropped,
                back - t0
            )?;
            line(&mut o, "before", f64::NEG_INFINITY, start)?;
            line(&mut o, "during", start, back)?;
            line(&mut o, "after", back, back + args.after)?;
            line(&mut o, "rest", back + args.after, f64::INFINITY)?;
            line(&mut o, "all", f64::NEG_INFINITY, f64::INFINITY)?;
            let mut base: Vec<usize> = rows
                .iter()
                .filter(|r| r.t >= start - args.baseline && r.t < start && r.processed)
                .map(|r| r.tracked)
                .collect();
            base.sort_unstable();
            match base.get(base.len() / 2) {
                Some(&median) => {
                    let tracked = rows
                        .iter()
                        .find(|r| r.t >= back && r.processed && 2 * r.tracked > median)
                        .map(|r| r.t - back);
                    let used = rows
                        .iter()
                        .find(|r| r.t >= back && r.used > 0)
                        .map(|r| r.t - back);
                    let show = |v: Option<f64>| {
                        v.map_or_else(|| "never".to_string(), |s| format!("{s:.2} s"))
                    };
                    writeln!(
                        o,
                        "recovery     tracked > {} (half the median {median} before): {} after the images return; first update with features: {}",
                        median / 2,
                        show(tracked),
                        show(used)
                    )?;
                }
                None => writeln!(o, "recovery     no processed frames before the events")?,
            }
        }
        _ => {
            writeln!(o, "events       none")?;
            line(&mut o, "all", f64::NEG_INFINITY, f64::INFINITY)?;
        }
    }
    cli::flush(&mut o)
}

fn main() -> ExitCode {
    let args = Args::parse();
    cli::finish("consistency", run(&args))
}
