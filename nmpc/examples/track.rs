//! Closed loop on a nominal plant (the model itself) along a reference, with a log, SVG plots
//! and a summary — the paper's Figures 12–14.
//!
//! ```text
//! cargo run --release -p nmpc --example track -- --reference ref.csv [--solver riccati|clarabel]
//!     [--horizon N] [--dt S] [--out DIR]
//! cargo run --release -p nmpc --example track -- --paper a|b
//! ```
//!
//! `ref.csv` holds either `t,x,y,psi` rows (a time-indexed trajectory) or `x,y` rows
//! (waypoints, followed at `--speed`); a header line is optional. Writes `DIR/log.csv`
//! (`t,x,y,psi,v,delta,ref_x,ref_y,ref_psi,solve_us,iterations,status`), `DIR/path.svg`,
//! `DIR/heading_error.svg` and `DIR/inputs.svg`, and prints the position RMSE, the lateral
//! error and solve-time percentiles.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use nmpc::ControllerSetup;
use nmpc::reference::{
    Curve, CurveReference, HeadingReference, PaperTrajectoryA, PaperTrajectoryB, PolylineReference,
    Reference, SampledCurve,
};
use nmpc::{
    ClarabelSqp, Controller, ControllerOptions, KinematicBicycle, Model, Ocp, RiccatiSqp,
    SolveOptions, Solver, paper_preset, wrap_angle,
};
use plotters::prelude::*;

#[derive(Debug, Clone, Copy, ValueEnum)]
enum SolverName {
    Riccati,
    Clarabel,
}

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq)]
enum Paper {
    A,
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
    Converged,
    Rti,
}

/// Closed-loop path tracking with the paper's NMPC on a nominal kinematic bicycle.
#[derive(Debug, Parser)]
#[command(version, about)]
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
    /// Output directory.
    #[arg(long, default_value = "track-out")]
    out: PathBuf,
}

struct Row {
    t: f64,
    x: [f64; 3],
    u: [f64; 2],
    r: [f64; 3],
    solve_us: f64,
    iterations: usize,
    status: &'static str,
}

fn read_csv(path: &Path) -> Result<Vec<Vec<f64>>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Result<Vec<f64>, _> =
            line.split(',').map(|f| f.trim().parse::<f64>()).collect();
        match fields {
            Ok(v) => rows.push(v),
            Err(_) if rows.is_empty() && i == 0 => continue, // header
            Err(_) => {
                return Err(format!(
                    "{}:{}: not a row of numbers: {line}",
                    path.display(),
                    i + 1
                ));
            }
        }
    }
    let width = rows.first().map_or(0, Vec::len);
    if !(width == 2 || width == 4) || rows.iter().any(|r| r.len() != width) {
        return Err(format!(
            "{}: expected rows of t,x,y,psi or x,y",
            path.display()
        ));
    }
    Ok(rows)
}

/// Reference, the path as a function of its parameter, the parameter's start and end, the
/// start time and duration of the run, and the start pose.
struct Setup {
    reference: Box<dyn Reference<KinematicBicycle>>,
    shape: Box<dyn Fn(f64) -> [f64; 3]>,
    shape_span: (f64, f64),
    t0: f64,
    duration: f64,
    start: [f64; 3],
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
            let f: Box<dyn Fn(f64) -> [f64; 3]> = Box::new(move |t| {
                let s = c.sample(t);
                [s.x, s.y, s.psi]
            });
            let duration = args.duration.unwrap_or($dur);
            Ok(Setup {
                reference: r,
                shape: f,
                shape_span: (t0, t0 + duration),
                t0,
                duration,
                start: [s0.x, s0.y, s0.psi],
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
    let rows = read_csv(path)?;
    if rows[0].len() == 4 {
        let samples: Vec<[f64; 4]> = rows.iter().map(|r| [r[0], r[1], r[2], r[3]]).collect();
        let c = SampledCurve::new(&samples).map_err(|e| e.to_string())?;
        let (t0, t1) = c.span();
        curve_setup!(c, t0, t1 - t0)
    } else {
        let pts: Vec<[f64; 2]> = rows.iter().map(|r| [r[0], r[1]]).collect();
        let mut poly = PolylineReference::new(&pts, args.speed).map_err(|e| e.to_string())?;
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
            start: [s0.x, s0.y, s0.psi],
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

/// One plotted line: label, points, colour.
type Series<'a> = (&'a str, Vec<(f64, f64)>, RGBColor);

fn plot_lines(
    file: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
    equal: bool,
) -> Result<(), Box<dyn std::error::Error>> {
    let root = SVGBackend::new(file, (900, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let pts = series.iter().flat_map(|s| s.1.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if equal {
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        let h = 0.5 * (x1 - x0).max(y1 - y0) * 1.05;
        (x0, x1, y0, y1) = (cx - h, cx + h, cy - h, cy + h);
    }
    let pad = |a: f64, b: f64| {
        let p = ((b - a) * 0.05).max(1e-6);
        (a - p, b + p)
    };
    let (x0, x1) = pad(x0, x1);
    let (y0, y1) = pad(y0, y1);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .draw()?;
    for (name, data, color) in series {
        let c = *color;
        chart
            .draw_series(LineSeries::new(data.iter().copied(), c.stroke_width(2)))?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

fn run(args: &Args) -> Result<(), String> {
    let base = paper_preset();
    let mut cfg = base.config().clone();
    cfg.horizon = args.horizon;
    cfg.dt = args.dt;
    let ocp = Ocp::new(*base.model(), cfg).map_err(|e| e.to_string())?;
    let model = *ocp.model();
    let solver: Box<dyn Solver<KinematicBicycle>> = match args.solver {
        SolverName::Riccati => Box::new(RiccatiSqp::new(&ocp).map_err(|e| e.to_string())?),
        SolverName::Clarabel => Box::new(ClarabelSqp::new(&ocp).map_err(|e| e.to_string())?),
    };
    let solve = match args.mode {
        Mode::Converged => SolveOptions::default(),
        Mode::Rti => SolveOptions::rti(),
    };
    let Setup {
        reference,
        shape,
        shape_span,
        t0,
        duration,
        start,
    } = setup(args)?;
    let dt = args.dt;
    let mut ctrl = Controller::new(ControllerSetup {
        ocp,
        solver,
        reference,
        initial_input: vec![0.0, 0.0],
        options: ControllerOptions { solve },
    })
    .map_err(|e| e.to_string())?;
    let steps = (duration / dt).round() as usize;
    let mut x = start;
    let mut log = Vec::with_capacity(steps);
    for j in 0..steps {
        let t = t0 + j as f64 * dt;
        let cmd = ctrl.step(&x, t).map_err(|e| format!("step {j}: {e}"))?;
        let r = ctrl.preview().state(0);
        let u = [cmd.input()[0], cmd.input()[1]];
        log.push(Row {
            t,
            x,
            u,
            r: [r[0], r[1], r[2]],
            solve_us: cmd.solve_time.as_secs_f64() * 1e6,
            iterations: cmd.iterations,
            status: cmd.status.as_str(),
        });
        let mut next = [0.0; 3];
        model.step(&x, &u, dt, &mut next);
        x = next;
    }
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let log_path = args.out.join("log.csv");
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(&log_path).map_err(|e| format!("{}: {e}", log_path.display()))?,
    );
    let io = |e: std::io::Error| e.to_string();
    writeln!(
        f,
        "t,x,y,psi,v,delta,ref_x,ref_y,ref_psi,solve_us,iterations,status"
    )
    .map_err(io)?;
    for r in &log {
        writeln!(
            f,
            "{:.3},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.1},{},{}",
            r.t,
            r.x[0],
            r.x[1],
            r.x[2],
            r.u[0],
            r.u[1],
            r.r[0],
            r.r[1],
            r.r[2],
            r.solve_us,
            r.iterations,
            r.status
        )
        .map_err(io)?;
    }
    f.flush().map_err(io)?;

    // Summary: position error against the preview's first point, lateral error against a
    // dense sampling of the reference path.
    let n = log.len().max(1) as f64;
    let rmse = (log
        .iter()
        .map(|r| (r.x[0] - r.r[0]).powi(2) + (r.x[1] - r.r[1]).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let dense: Vec<[f64; 3]> = {
        let m = 20 * log.len().max(10) + 1;
        let (a, b) = shape_span;
        (0..m)
            .map(|i| shape(a + i as f64 * (b - a) / (m - 1) as f64))
            .collect()
    };
    let lateral: Vec<f64> = log
        .iter()
        .map(|r| {
            dense.windows(2).fold(f64::INFINITY, |best, w| {
                let (a, b) = (w[0], w[1]);
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let l2 = (dx * dx + dy * dy).max(1e-18);
                let f = (((r.x[0] - a[0]) * dx + (r.x[1] - a[1]) * dy) / l2).clamp(0.0, 1.0);
                best.min((a[0] + f * dx - r.x[0]).hypot(a[1] + f * dy - r.x[1]))
            })
        })
        .collect();
    let lat_rmse = (lateral.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
    let lat_max = lateral.iter().fold(0.0_f64, |m, v| m.max(*v));
    let mut times: Vec<f64> = log.iter().map(|r| r.solve_us).collect();
    times.sort_by(f64::total_cmp);
    let not_converged = log
        .iter()
        .filter(|r| r.status != "converged" && r.status != "rti")
        .count();
    println!("steps                 {}", log.len());
    println!("position RMSE         {rmse:.4} m");
    println!("lateral RMSE / max    {lat_rmse:.4} / {lat_max:.4} m");
    println!(
        "solve time p50/p90/p99/max  {:.1} / {:.1} / {:.1} / {:.1} µs",
        percentile(&times, 0.5),
        percentile(&times, 0.9),
        percentile(&times, 0.99),
        times.last().copied().unwrap_or(f64::NAN)
    );
    println!("steps not converged   {not_converged}");
    println!("wrote {}", log_path.display());

    let path_ref: Vec<(f64, f64)> = dense.iter().map(|p| (p[0], p[1])).collect();
    let path_act: Vec<(f64, f64)> = log.iter().map(|r| (r.x[0], r.x[1])).collect();
    let herr: Vec<(f64, f64)> = log
        .iter()
        .map(|r| (r.t, wrap_angle(r.x[2] - r.r[2])))
        .collect();
    let v: Vec<(f64, f64)> = log.iter().map(|r| (r.t, r.u[0])).collect();
    let d: Vec<(f64, f64)> = log.iter().map(|r| (r.t, r.u[1])).collect();
    let plot = |name: &str, res: Result<(), Box<dyn std::error::Error>>| {
        res.map_err(|e| format!("{name}: {e}"))
    };
    plot(
        "path.svg",
        plot_lines(
            &args.out.join("path.svg"),
            "Path",
            "x (m)",
            "y (m)",
            &[("reference", path_ref, BLUE), ("vehicle", path_act, RED)],
            true,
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
            false,
        ),
    )?;
    plot(
        "inputs.svg",
        plot_lines(
            &args.out.join("inputs.svg"),
            "Inputs",
            "t (s)",
            "v (m/s), δ (rad)",
            &[("speed v", v, BLUE), ("steering δ", d, RED)],
            false,
        ),
    )?;
    println!(
        "wrote path.svg, heading_error.svg, inputs.svg in {}",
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
