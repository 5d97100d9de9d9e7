//! Tracks points from one 8-bit gray PNG to the next with the pyramidal KLT tracker; CSV
//! `x,y,status` on stdout, one row per input point, in input order.
//!
//! ```text
//! cargo run --release -p msckf --example klt_track -- prev.png next.png points.csv
//! ```
//!
//! `points.csv` has the columns `x,y` (pixels; a header row and further columns are allowed).
//! `status` is 1 for a tracked point and 0 otherwise (`x,y` are then the last estimate, or the
//! input point); `--reason` adds a column naming why a point was not tracked.
use clap::Parser;
use msckf::{FlowPyramid, KltConfig, KltTracker, Track};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Pyramidal Lucas–Kanade tracking with photometric compensation and a forward–backward check.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// The previous image (8-bit gray PNG).
    prev: PathBuf,
    /// The next image, of the same size.
    next: PathBuf,
    /// CSV of the points to track, columns `x,y` in pixels of the previous image.
    points: PathBuf,
    /// Window side, pixels (odd).
    #[arg(long, default_value_t = KltConfig::default().window)]
    window: u32,
    /// Coarsest pyramid level (OpenCV's maxLevel).
    #[arg(long, default_value_t = KltConfig::default().max_level)]
    max_level: usize,
    /// Forward–backward threshold, pixels.
    #[arg(long, default_value_t = 1.0)]
    fb_threshold: f32,
    /// Turn the forward–backward check off.
    #[arg(long)]
    no_fb: bool,
    /// Turn photometric (gain and bias) compensation off.
    #[arg(long)]
    no_photometric: bool,
    /// Do not retry tracks the forward–backward check rejects (with plain coarse levels).
    #[arg(long)]
    no_retry: bool,
    /// Add a `reason` column.
    #[arg(long)]
    reason: bool,
}

fn read_gray(path: &Path) -> Result<image::GrayImage, String> {
    let img =
        image::open(path).map_err(|e| format!("cannot read image {}: {e}", path.display()))?;
    if img.color() != image::ColorType::L8 {
        eprintln!(
            "note: {} is {:?}, not 8-bit gray; converting to 8-bit luma",
            path.display(),
            img.color()
        );
    }
    Ok(img.into_luma8())
}

/// Points of a CSV `x,y[,…]`; a first row that is not numeric is a header.
fn read_points(path: &Path) -> Result<Vec<(f32, f32)>, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read points {}: {e}", path.display()))?;
    let mut points = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim_start_matches('\u{feff}').trim();
        if line.is_empty() {
            continue;
        }
        let mut fields = line.split(',').map(str::trim);
        let parsed = match (fields.next(), fields.next()) {
            (Some(x), Some(y)) => x.parse::<f32>().ok().zip(y.parse::<f32>().ok()),
            _ => None,
        };
        match parsed {
            Some(p) => points.push(p),
            None if n == 0 => {} // header
            None => {
                return Err(format!(
                    "{} line {}: expected `x,y`, got `{line}`",
                    path.display(),
                    n + 1
                ));
            }
        }
    }
    Ok(points)
}

fn run(args: &Args) -> Result<(), String> {
    let prev = read_gray(&args.prev)?;
    let next = read_gray(&args.next)?;
    if prev.dimensions() != next.dimensions() {
        return Err(format!(
            "the images differ in size: {:?} and {:?}",
            prev.dimensions(),
            next.dimensions()
        ));
    }
    let points = read_points(&args.points)?;
    let config = KltConfig {
        window: args.window,
        max_level: args.max_level,
        forward_backward: (!args.no_fb).then_some(args.fb_threshold),
        photometric: !args.no_photometric,
        retry_plain: !args.no_retry,
        ..KltConfig::default()
    };
    let mut tracker = KltTracker::new(config).map_err(|e| e.to_string())?;
    let (w, h) = prev.dimensions();
    let mut p0 = FlowPyramid::new(w, h, config.max_level + 1).map_err(|e| e.to_string())?;
    let mut p1 = p0.clone();
    p0.build(&prev).map_err(|e| e.to_string())?;
    p1.build(&next).map_err(|e| e.to_string())?;
    let mut tracks: Vec<Track> = Vec::with_capacity(points.len());
    tracker
        .track(&p0, &p1, &points, None, &mut tracks)
        .map_err(|e| e.to_string())?;
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    let write_err = |e: std::io::Error| format!("cannot write to stdout: {e}");
    writeln!(
        out,
        "x,y,status{}",
        if args.reason { ",reason" } else { "" }
    )
    .map_err(write_err)?;
    for t in &tracks {
        write!(out, "{},{},{}", t.x, t.y, u8::from(t.is_tracked())).map_err(write_err)?;
        if args.reason {
            write!(out, ",{:?}", t.status).map_err(write_err)?;
        }
        writeln!(out).map_err(write_err)?;
    }
    out.flush().map_err(write_err)
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("klt_track: {e}");
            ExitCode::FAILURE
        }
    }
}
