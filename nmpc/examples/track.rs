//! Closed loop on a nominal plant (the model itself) along a reference, with a log, SVG plots
//! and a summary — the paper's Figures 12–14.
//!
//! ```text
//! cargo run --release -p nmpc --example track -- --reference nmpc/examples/data/waypoints.csv
//!     [--solver riccati|clarabel|condensed] [--horizon N] [--dt S] [--speed V] [--out DIR]
//!     [--wheelbase L] [--max-speed V] [--max-acceleration A] [--max-steering D]
//!     [--max-steering-rate W] [--strict]
//! cargo run --release -p nmpc --example track -- --paper a|b
//! ```
//!
//! `ref.csv` holds either `t,x,y,psi` rows (a time-indexed trajectory) or `x,y` rows
//! (waypoints, followed at `--speed`); a header line is optional. A bad row is reported on
//! stderr (file, line, reason) and skipped; `--strict` stops at it with exit 2. Writes
//! `DIR/log.csv` (`t,x,y,psi,v,delta,ref_x,ref_y,ref_psi,solve_us,iterations,status,lateral`),
//! `DIR/path.svg` (equal axis scale), `DIR/lateral_error.svg`, `DIR/heading_error.svg` and
//! `DIR/inputs.svg` (speed, acceleration, steering and steering rate, each on its own axis with
//! its limits), and prints the distance covered against the reference's length, the position
//! RMSE, the lateral error and solve-time percentiles. When the run cannot follow its reference
//! (a reference faster than `--max-speed`, or a run that ends short of the reference's end) it
//! warns on stderr and in the summary.

mod tool_io;
use tool_io::outln;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use nmpc::reference::{
    Curve, CurveReference, HeadingReference, PaperTrajectoryA, PaperTrajectoryB, PolylineReference,
    Reference, SampledCurve,
};
use nmpc::{
    BicycleInput, BicycleState, ClarabelSqp, CondensedSqp, Controller, ControllerOptions,
    ControllerSetup, Integrator, KinematicBicycle, Ocp, RiccatiSqp, SolveOptions, Solver,
    TypedModel, paper_preset, wrap_angle,
};
use plotters::coord::Shift;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

#[derive(Debug, Clone, Copy, ValueEnum)]
enum SolverName {
    /// Structure-exploiting Riccati interior-point QPs (fast; linear in the horizon).
    Riccati,
    /// Clarabel QPs (general reference).
    Clarabel,
    /// Condensed dense QPs, dual active set (fastest up to N ≈ 20; no soft state bounds).
    Condensed,
}

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq)]
enum Paper {
    /// Trajectory (a) of the paper (its period, peak speed `--speed`).
    A,
    /// Trajectory (b) of the paper (100 s).
    B,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum HeadingMode {
    /// Path tangent.
    Tangent,
    /// The paper's ψ_des = 0 (trajectory b only; unreachable).
    Zero,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Mode {
    /// SQP to convergence at every step.
    Converged,
    /// One real-time iteration per step.
    Rti,
}

const ABOUT: &str = "Run the NMPC in closed loop on a nominal kinematic bicycle along a reference \
CSV or one of the paper's trajectories; write a log, SVG plots and a tracking summary.";

/// Closed-loop path tracking with the paper's NMPC on a nominal kinematic bicycle.
#[derive(Debug, Parser)]
#[command(
    version,
    about = ABOUT,
    long_about = concat!(
        "Run the NMPC in closed loop on a nominal kinematic bicycle along a reference CSV or one of \
the paper's trajectories; write a log, SVG plots and a tracking summary. The reference CSV holds \
t,x,y,psi rows (time-indexed) or x,y rows (waypoints driven at --speed); bad rows are reported and \
skipped (--strict: exit 2). The run warns when it cannot follow its reference (a reference faster \
than --max-speed, or a run that ends short of the reference's end).\n\n",
        "Examples (from the repository root):\n",
        "  cargo run --release -p nmpc --example track -- --reference nmpc/examples/data/waypoints.csv --out track-out\n",
        "  cargo run --release -p nmpc --example track -- --paper a --mode rti"
    )
)]
struct Args {
    /// Reference CSV: `t,x,y,psi` (time-indexed) or `x,y` (waypoints).
    #[arg(long, required_unless_present = "paper")]
    reference: Option<PathBuf>,
    /// Run one of the paper's trajectories instead.
    #[arg(long, value_enum, conflicts_with = "reference")]
    paper: Option<Paper>,
    /// Heading reference for trajectory b.
    #[arg(long, value_enum, default_value = "tangent")]
    psi_ref: HeadingMode,
    /// QP solver.
    #[arg(long, value_enum, default_value = "riccati")]
    solver: SolverName,
    /// Converged SQP or one real-time iteration per step.
    #[arg(long, value_enum, default_value = "converged")]
    mode: Mode,
    /// Prediction horizon N.
    #[arg(long, default_value_t = 10)]
    horizon: usize,
    /// Time step (s).
    #[arg(long, default_value_t = 0.1)]
    dt: f64,
    /// Speed along waypoints (m/s); peak speed of trajectory a.
    #[arg(long, default_value_t = 0.8)]
    speed: f64,
    /// Use the reference speed as input reference (NOTES item 4) instead of the paper's 0.
    #[arg(long)]
    speed_reference: bool,
    /// Progress by nearest point instead of time (time-indexed references).
    #[arg(long)]
    nearest: bool,
    /// Duration (s); default: the reference's own length.
    #[arg(long)]
    duration: Option<f64>,
    /// Wheelbase L of the bicycle (m).
    #[arg(long, default_value_t = 1.0)]
    wheelbase: f64,
    /// Speed limit (m/s): the input box is 0 ≤ v ≤ this.
    #[arg(long, default_value_t = 1.0)]
    max_speed: f64,
    /// Acceleration limit (m/s², the rate limit of the speed input); default: none.
    #[arg(long)]
    max_acceleration: Option<f64>,
    /// Steering angle limit (rad): |δ| ≤ this.
    #[arg(long, default_value_t = 0.6)]
    max_steering: f64,
    /// Steering rate limit (rad/s): |δ̇| ≤ this.
    #[arg(long, default_value_t = 0.42)]
    max_steering_rate: f64,
    /// Converged mode's tolerance: the ∞-norm of the QP step and the largest shooting gap
    /// (default: the solver's, 1e-9).
    #[arg(long)]
    tol: Option<f64>,
    /// Converged mode's SQP iteration limit (default: the solver's, 50).
    #[arg(long)]
    max_iter: Option<usize>,
    /// Stop at the first bad row of the reference CSV (exit 2) instead of skipping it.
    #[arg(long)]
    strict: bool,
    /// Output directory.
    #[arg(long, default_value = "track-out")]
    out: PathBuf,
}

struct Row {
    t: f64,
    x: BicycleState,
    u: BicycleInput,
    r: [f64; 3],
    solve_us: f64,
    iterations: usize,
    status: &'static str,
    lateral: f64,
}

/// Reference, the path as a function of its parameter, the parameter's start and end, the
/// start time and duration of the run, the start pose and the reference's peak speed.
struct Setup {
    reference: Box<dyn Reference<KinematicBicycle>>,
    shape: Box<dyn Fn(f64) -> [f64; 3]>,
    shape_span: (f64, f64),
    t0: f64,
    duration: f64,
    start: BicycleState,
    peak_speed: f64,
}

/// Largest speed of curve `c` over `[t0, t0 + duration]` (sampled every 10 ms).
fn peak_speed(c: &impl Curve, t0: f64, duration: f64) -> f64 {
    let m = ((duration / 0.01).ceil() as usize).clamp(1, 1_000_000);
    (0..=m)
        .map(|i| c.sample(t0 + duration * i as f64 / m as f64).speed)
        .fold(0.0_f64, f64::max)
}

fn setup(args: &Args) -> Result<Setup, String> {
    let u_ref_zero = [0.0, 0.0];
    macro_rules! curve_setup {
        ($curve:expr, $t0:expr, $dur:expr) => {{
            let c = $curve;
            let t0: f64 = $t0;
            let s0 = c.sample(t0);
            let base = if args.nearest {
                CurveReference::nearest_point(c.clone())
            } else {
                CurveReference::time_indexed(c.clone())
            };
            let base = if args.speed_reference {
                base
            } else {
                base.with_input_reference(&u_ref_zero)
            };
            let r: Box<dyn Reference<KinematicBicycle>> = Box::new(base);
            let duration = args.duration.unwrap_or($dur);
            let peak = peak_speed(&c, t0, duration);
            let f: Box<dyn Fn(f64) -> [f64; 3]> = Box::new(move |t| {
                let s = c.sample(t);
                [s.x, s.y, s.psi]
            });
            Ok(Setup {
                reference: r,
                shape: f,
                shape_span: (t0, t0 + duration),
                t0,
                duration,
                start: BicycleState::new(s0.x, s0.y, s0.psi),
                peak_speed: peak,
            })
        }};
    }
    if let Some(p) = args.paper {
        return match p {
            Paper::A => {
                let c = PaperTrajectoryA::new(args.speed).map_err(|e| e.to_string())?;
                let period = c.period();
                curve_setup!(c, 0.0, period)
            }
            Paper::B => {
                let heading = match args.psi_ref {
                    HeadingMode::Tangent => HeadingReference::Tangent,
                    HeadingMode::Zero => HeadingReference::Zero,
                };
                curve_setup!(
                    PaperTrajectoryB { heading },
                    0.0,
                    PaperTrajectoryB::DURATION
                )
            }
        };
    }
    let path = args.reference.as_ref().ok_or("no reference given")?;
    let (rows, _skipped) =
        tool_io::read_numeric_csv(path, &[2, 4], args.strict).map_err(|e| e.to_string())?;
    if rows[0].len() == 4 {
        let samples: Vec<[f64; 4]> = rows.iter().map(|r| [r[0], r[1], r[2], r[3]]).collect();
        let c = SampledCurve::new(&samples).map_err(|e| format!("{}: {e}", path.display()))?;
        let (t0, t1) = c.span();
        curve_setup!(c, t0, t1 - t0)
    } else {
        let pts: Vec<[f64; 2]> = rows.iter().map(|r| [r[0], r[1]]).collect();
        let mut poly = PolylineReference::new(&pts, args.speed)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        if !args.speed_reference {
            poly = poly.with_input_reference(&u_ref_zero);
        }
        let s0 = poly.sample(0.0);
        let len = poly.length();
        let shape = poly.clone();
        let f: Box<dyn Fn(f64) -> [f64; 3]> = Box::new(move |s| {
            let p = shape.sample(s);
            [p.x, p.y, p.psi]
        });
        let duration = args.duration.unwrap_or(len / args.speed + 5.0);
        Ok(Setup {
            reference: Box::new(poly),
            shape: f,
            shape_span: (0.0, len),
            t0: 0.0,
            duration,
            start: BicycleState::new(s0.x, s0.y, s0.psi),
            peak_speed: args.speed,
        })
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

/// A positive, finite flag value, or an error naming the flag.
fn positive(flag: &str, v: f64) -> Result<f64, String> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(format!("{flag} = {v}: must be finite and positive"))
    }
}

/// The problem: the paper's, with the horizon, step, wheelbase and limits of the flags.
fn problem(args: &Args) -> Result<Ocp<KinematicBicycle>, String> {
    positive("--dt", args.dt)?;
    let wheelbase = positive("--wheelbase", args.wheelbase)?;
    let v_max = positive("--max-speed", args.max_speed)?;
    let d_max = positive("--max-steering", args.max_steering)?;
    let w_max = positive("--max-steering-rate", args.max_steering_rate)?;
    let a_max = match args.max_acceleration {
        Some(a) => Some(positive("--max-acceleration", a)?),
        None => None,
    };
    let model = KinematicBicycle::new(wheelbase, Integrator::Euler)
        .map_err(|e| format!("--wheelbase: {e}"))?;
    let mut cfg = paper_preset().config().clone();
    cfg.horizon = args.horizon;
    cfg.dt = args.dt;
    cfg.bounds.u_min = vec![0.0, -d_max];
    cfg.bounds.u_max = vec![v_max, d_max];
    cfg.bounds.rate_max = vec![a_max, Some(w_max)];
    Ocp::new(model, cfg).map_err(|e| e.to_string())
}

/// Signed distance from `p` to the polyline `dense` (positive left of it) and the arc length
/// of the nearest point; `arc[i]` is the arc length at `dense[i]`. Searches segments `range`.
fn project(
    dense: &[[f64; 3]],
    arc: &[f64],
    p: (f64, f64),
    range: std::ops::Range<usize>,
) -> (f64, f64) {
    let mut best = (f64::INFINITY, 0.0, 0.0);
    for i in range {
        let (a, b) = (dense[i], dense[i + 1]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let l2 = (dx * dx + dy * dy).max(1e-18);
        let f = (((p.0 - a[0]) * dx + (p.1 - a[1]) * dy) / l2).clamp(0.0, 1.0);
        let (ex, ey) = (p.0 - (a[0] + f * dx), p.1 - (a[1] + f * dy));
        let d = ex.hypot(ey);
        if d < best.0 {
            let side = if dx * ey - dy * ex >= 0.0 { 1.0 } else { -1.0 };
            best = (d, side * d, arc[i] + f * (arc[i + 1] - arc[i]));
        }
    }
    (best.1, best.2)
}

/// One plotted line: label, points, colour.
type Series<'a> = (&'a str, Vec<(f64, f64)>, RGBColor);

fn bounds_of(series: &[Series], limits: &[f64]) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in series.iter().flat_map(|s| s.1.iter()) {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    for &l in limits {
        y0 = y0.min(l);
        y1 = y1.max(l);
    }
    if !(x0.is_finite() && x1.is_finite() && y0.is_finite() && y1.is_finite()) {
        return (0.0, 1.0, 0.0, 1.0);
    }
    let pad = |a: f64, b: f64| {
        let p = ((b - a) * 0.05).max(1e-6);
        (a - p, b + p)
    };
    let (x0, x1) = pad(x0, x1);
    let (y0, y1) = pad(y0, y1);
    (x0, x1, y0, y1)
}

type PlotResult = Result<(), Box<dyn std::error::Error>>;

/// The corner of the chart `(x0, x1, y0, y1)` with the fewest of the series' points in its
/// quarter-width, quarter-height box: where the legend hides the least data (upper right first
/// on a tie).
fn legend_corner(series: &[Series], (x0, x1, y0, y1): (f64, f64, f64, f64)) -> SeriesLabelPosition {
    let (w, h) = ((x1 - x0) * 0.25, (y1 - y0) * 0.25);
    let corners = [
        (SeriesLabelPosition::UpperRight, x1 - w, x1, y1 - h, y1),
        (SeriesLabelPosition::UpperLeft, x0, x0 + w, y1 - h, y1),
        (SeriesLabelPosition::LowerRight, x1 - w, x1, y0, y0 + h),
        (SeriesLabelPosition::LowerLeft, x0, x0 + w, y0, y0 + h),
    ];
    let mut best = (SeriesLabelPosition::UpperRight, usize::MAX);
    for (position, a, b, c, d) in corners {
        let inside = series
            .iter()
            .flat_map(|s| s.1.iter())
            .filter(|&&(x, y)| (a..=b).contains(&x) && (c..=d).contains(&y))
            .count();
        if inside < best.1 {
            best = (position, inside);
        }
    }
    best.0
}

/// One quantity over one axis on `area`, with its `limits` drawn as dashed black lines.
fn panel(
    area: &DrawingArea<SVGBackend, Shift>,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
    limits: &[f64],
) -> PlotResult {
    let (x0, x1, y0, y1) = bounds_of(series, limits);
    let corner = legend_corner(series, (x0, x1, y0, y1));
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .draw()?;
    draw_series(&mut chart, series)?;
    for (i, &l) in limits.iter().enumerate() {
        let style = BLACK.stroke_width(1);
        let dashes = DashedLineSeries::new([(x0, l), (x1, l)], 6, 4, style);
        let s = chart.draw_series(dashes)?;
        if i == 0 {
            s.label("limit").legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(1))
            });
        }
    }
    chart
        .configure_series_labels()
        .position(corner)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// A tick label as plotters prints it, except that a value that prints as zero is "0.0", never
/// "-0.0" (a tick a rounding error below zero).
fn tick(v: &f64) -> String {
    let s = <RangedCoordf64 as ValueFormatter<f64>>::format(v);
    if s.parse::<f64>() == Ok(0.0) {
        <RangedCoordf64 as ValueFormatter<f64>>::format(&0.0)
    } else {
        s
    }
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn draw_series<DB: DrawingBackend>(chart: &mut Chart<'_, DB>, series: &[Series]) -> PlotResult
where
    DB::ErrorType: 'static,
{
    for (name, data, color) in series {
        let c = *color;
        chart
            .draw_series(LineSeries::new(data.iter().copied(), c.stroke_width(2)))?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    Ok(())
}

/// A single-quantity plot in its own file.
/// The plots' text is laid out with the bundled DejaVu Sans (`examples/assets`, its licence
/// beside it), registered as the family every chart names: no system font is needed, and the
/// layout does not depend on which of plotters' font back ends the build enabled.
fn register_font() -> Result<(), String> {
    static FONT: &[u8] = include_bytes!("assets/DejaVuSans.ttf");
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
        .map_err(|_| "the bundled font examples/assets/DejaVuSans.ttf is not a font".to_string())
}

fn plot_lines(
    file: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
    limits: &[f64],
) -> PlotResult {
    let root = SVGBackend::new(file, (900, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    panel(&root, title, xlabel, ylabel, series, limits)?;
    root.present()?;
    Ok(())
}

/// The path plot with one metre the same length on both axes.
fn plot_path(file: &Path, series: &[Series]) -> PlotResult {
    let root = SVGBackend::new(file, (900, 800)).into_drawing_area();
    let builder = |root| {
        let mut b = ChartBuilder::on(root);
        b.caption("Path (equal axis scale)", ("sans-serif", 22))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(64);
        b
    };
    // The plotting area's size in pixels, from a provisional chart.
    let (w, h) = {
        root.fill(&WHITE)?;
        let chart = builder(&root).build_cartesian_2d(0.0..1.0, 0.0..1.0)?;
        chart.plotting_area().dim_in_pixel()
    };
    root.fill(&WHITE)?;
    let (x0, x1, y0, y1) = bounds_of(series, &[]);
    let (w, h) = (f64::from(w.max(1)), f64::from(h.max(1)));
    let per_pixel = ((x1 - x0) / w).max((y1 - y0) / h);
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let (hx, hy) = (0.5 * per_pixel * w, 0.5 * per_pixel * h);
    let mut chart = builder(&root).build_cartesian_2d(cx - hx..cx + hx, cy - hy..cy + hy)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .draw()?;
    draw_series(&mut chart, series)?;
    chart
        .configure_series_labels()
        .position(legend_corner(series, (cx - hx, cx + hx, cy - hy, cy + hy)))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// The commands, one quantity per axis, each with its limits.
fn plot_inputs(file: &Path, log: &[Row], ocp: &Ocp<KinematicBicycle>, dt: f64) -> PlotResult {
    let b = &ocp.config().bounds;
    let root = SVGBackend::new(file, (900, 1100)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((4, 1));
    let rate = |f: fn(&BicycleInput) -> f64| -> Vec<(f64, f64)> {
        log.windows(2)
            .map(|w| (w[1].t, (f(&w[1].u) - f(&w[0].u)) / dt))
            .collect()
    };
    let speed: Vec<(f64, f64)> = log.iter().map(|r| (r.t, r.u.speed)).collect();
    let steer: Vec<(f64, f64)> = log.iter().map(|r| (r.t, r.u.steering)).collect();
    let limits =
        |lo: f64, hi: f64| -> Vec<f64> { [lo, hi].into_iter().filter(|v| v.is_finite()).collect() };
    let acc_limit: Vec<f64> = b.rate_max[0].map_or(Vec::new(), |a| vec![-a, a]);
    let steer_rate_limit: Vec<f64> = b.rate_max[1].map_or(Vec::new(), |w| vec![-w, w]);
    panel(
        &areas[0],
        "Speed command",
        "t (s)",
        "v (m/s)",
        &[("speed v", speed, BLUE)],
        &limits(b.u_min[0], b.u_max[0]),
    )?;
    panel(
        &areas[1],
        "Acceleration (change of the speed command)",
        "t (s)",
        "dv/dt (m/s²)",
        &[("acceleration", rate(|u| u.speed), BLUE)],
        &acc_limit,
    )?;
    panel(
        &areas[2],
        "Steering command",
        "t (s)",
        "δ (rad)",
        &[("steering δ", steer, RED)],
        &limits(b.u_min[1], b.u_max[1]),
    )?;
    panel(
        &areas[3],
        "Steering rate",
        "t (s)",
        "dδ/dt (rad/s)",
        &[("steering rate", rate(|u| u.steering), RED)],
        &steer_rate_limit,
    )?;
    root.present()?;
    Ok(())
}

fn run(args: &Args) -> Result<(), String> {
    let ocp = problem(args)?;
    let model = *ocp.model();
    let solver: Box<dyn Solver<KinematicBicycle>> = match args.solver {
        SolverName::Riccati => Box::new(RiccatiSqp::new(&ocp).map_err(|e| e.to_string())?),
        SolverName::Clarabel => Box::new(ClarabelSqp::new(&ocp).map_err(|e| e.to_string())?),
        SolverName::Condensed => Box::new(CondensedSqp::new(&ocp).map_err(|e| e.to_string())?),
    };
    let mut solve = match args.mode {
        Mode::Converged => SolveOptions::default(),
        Mode::Rti => SolveOptions::rti(),
    };
    if let Some(tol) = args.tol {
        solve.tol = positive("--tol", tol)?;
    }
    if let Some(n) = args.max_iter {
        if n == 0 {
            return Err("--max-iter 0: at least one SQP iteration is needed".into());
        }
        solve.max_iter = n;
    }
    let Setup {
        reference,
        shape,
        shape_span,
        t0,
        duration,
        start,
        peak_speed,
    } = setup(args)?;
    let mut warnings: Vec<String> = Vec::new();
    let mut warn = |w: String| {
        eprintln!("warning: {w}");
        warnings.push(w);
    };
    let v_max = ocp.config().bounds.u_max[0];
    if peak_speed > v_max * (1.0 + 1e-9) {
        warn(format!(
            "the reference asks for up to {peak_speed:.3} m/s but the speed limit is {v_max} m/s \
             (--max-speed): the car cannot keep up with it"
        ));
    }
    let dt = args.dt;
    let plot_ocp = ocp.clone();
    let mut ctrl = Controller::new(ControllerSetup {
        ocp,
        solver,
        reference,
        initial_input: vec![0.0, 0.0],
        options: ControllerOptions { solve },
    })
    .map_err(|e| e.to_string())?;

    // The reference, densely sampled, with its arc length.
    let steps = (duration / dt).round() as usize;
    let dense: Vec<[f64; 3]> = {
        let m = 20 * steps.max(10) + 1;
        let (a, b) = shape_span;
        (0..m)
            .map(|i| shape(a + i as f64 * (b - a) / (m - 1) as f64))
            .collect()
    };
    let mut arc = vec![0.0; dense.len()];
    for i in 1..dense.len() {
        arc[i] = arc[i - 1] + (dense[i][0] - dense[i - 1][0]).hypot(dense[i][1] - dense[i - 1][1]);
    }
    let length = arc.last().copied().unwrap_or(0.0);
    let segments = dense.len().saturating_sub(1);

    let mut x = start;
    let mut log = Vec::with_capacity(steps);
    // Progress along the reference: the nearest point searched forwards from the previous one
    // (a loop's end is not mistaken for its start).
    let (mut seg, mut progress, mut driven) = (0usize, 0.0_f64, 0.0_f64);
    for j in 0..steps {
        let t = t0 + j as f64 * dt;
        let cmd = ctrl
            .step_typed(&x, t)
            .map_err(|e| format!("step {j}: {e}"))?;
        let r = ctrl.preview().state(0);
        let (lateral, _) = project(&dense, &arc, (x.x, x.y), 0..segments);
        let window = seg..(seg + 400).min(segments);
        if !window.is_empty() {
            let (_, s) = project(&dense, &arc, (x.x, x.y), window);
            if s >= progress {
                progress = s;
                seg = arc.partition_point(|a| *a <= s).saturating_sub(1);
            }
        }
        log.push(Row {
            t,
            x,
            u: cmd.input,
            r: [r[0], r[1], r[2]],
            solve_us: cmd.command.solve_time.as_secs_f64() * 1e6,
            iterations: cmd.command.iterations,
            status: cmd.command.status.as_str(),
            lateral,
        });
        let next = model.step_typed(&x, &cmd.input, dt);
        driven += (next.x - x.x).hypot(next.y - x.y);
        x = next;
    }
    let end_gap = (x.x - dense[dense.len() - 1][0]).hypot(x.y - dense[dense.len() - 1][1]);
    let covered = if end_gap < 0.3 { length } else { progress };
    if covered < 0.95 * length {
        warn(format!(
            "the run ends short of its reference: it covered {covered:.2} m of the reference's \
             {length:.2} m ({:.0} %); its RMSE describes a run that did not follow the reference",
            100.0 * covered / length.max(1e-9)
        ));
    }

    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let log_path = args.out.join("log.csv");
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(&log_path).map_err(|e| format!("{}: {e}", log_path.display()))?,
    );
    let io = |e: std::io::Error| format!("{}: {e}", log_path.display());
    writeln!(
        f,
        "t,x,y,psi,v,delta,ref_x,ref_y,ref_psi,solve_us,iterations,status,lateral"
    )
    .map_err(io)?;
    for r in &log {
        writeln!(
            f,
            "{:.3},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.1},{},{},{:.6}",
            r.t,
            r.x.x,
            r.x.y,
            r.x.yaw,
            r.u.speed,
            r.u.steering,
            r.r[0],
            r.r[1],
            r.r[2],
            r.solve_us,
            r.iterations,
            r.status,
            r.lateral
        )
        .map_err(io)?;
    }
    f.flush().map_err(io)?;

    // Summary: position error against the preview's first point, lateral error against the
    // densely sampled reference path.
    let n = log.len().max(1) as f64;
    let rmse = (log
        .iter()
        .map(|r| (r.x.x - r.r[0]).powi(2) + (r.x.y - r.r[1]).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let lat_rmse = (log.iter().map(|r| r.lateral * r.lateral).sum::<f64>() / n).sqrt();
    let lat_max = log.iter().fold(0.0_f64, |m, r| m.max(r.lateral.abs()));
    let mut times: Vec<f64> = log.iter().map(|r| r.solve_us).collect();
    times.sort_by(f64::total_cmp);
    let not_converged = log
        .iter()
        .filter(|r| r.status != "converged" && r.status != "rti")
        .count();
    outln!("steps                 {}", log.len());
    outln!(
        "covered               {covered:.2} m of the reference's {length:.2} m ({:.0} %), driven {driven:.2} m",
        100.0 * covered / length.max(1e-9)
    );
    outln!("position RMSE         {rmse:.4} m");
    outln!("lateral RMSE / max    {lat_rmse:.4} / {lat_max:.4} m");
    outln!(
        "solve time p50/p90/p99/max  {:.1} / {:.1} / {:.1} / {:.1} µs",
        percentile(&times, 0.5),
        percentile(&times, 0.9),
        percentile(&times, 0.99),
        times.last().copied().unwrap_or(f64::NAN)
    );
    outln!("steps not converged   {not_converged}");
    for w in &warnings {
        outln!("warning: {w}");
    }
    outln!("wrote {}", log_path.display());

    let path_ref: Vec<(f64, f64)> = dense.iter().map(|p| (p[0], p[1])).collect();
    let path_act: Vec<(f64, f64)> = log.iter().map(|r| (r.x.x, r.x.y)).collect();
    let herr: Vec<(f64, f64)> = log
        .iter()
        .map(|r| (r.t, wrap_angle(r.x.yaw - r.r[2])))
        .collect();
    let lat: Vec<(f64, f64)> = log.iter().map(|r| (r.t, r.lateral)).collect();
    register_font()?;
    let plot = |name: &str, res: PlotResult| res.map_err(|e| format!("{name}: {e}"));
    plot(
        "path.svg",
        plot_path(
            &args.out.join("path.svg"),
            &[("reference", path_ref, BLUE), ("vehicle", path_act, RED)],
        ),
    )?;
    plot(
        "lateral_error.svg",
        plot_lines(
            &args.out.join("lateral_error.svg"),
            "Lateral error (positive: left of the path)",
            "t (s)",
            "lateral error (m)",
            &[("lateral error", lat, RED)],
            &[],
        ),
    )?;
    plot(
        "heading_error.svg",
        plot_lines(
            &args.out.join("heading_error.svg"),
            "Heading error",
            "t (s)",
            "ψ − ψ_ref (rad)",
            &[("heading error", herr, RED)],
            &[],
        ),
    )?;
    plot(
        "inputs.svg",
        plot_inputs(&args.out.join("inputs.svg"), &log, &plot_ocp, dt),
    )?;
    outln!(
        "wrote path.svg, lateral_error.svg, heading_error.svg, inputs.svg in {}",
        args.out.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
