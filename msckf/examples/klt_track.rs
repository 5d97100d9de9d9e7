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
#[path = "common/cli.rs"]
mod cli;

use clap::Parser;
use cli::Failure;
use msckf::rows::{ReadError, Separator, for_each_row, numbers};
use msckf::{BackwardStart, FlowPyramid, KltConfig, KltTracker, Track};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Pyramidal Lucas–Kanade tracking with photometric compensation and a forward–backward check.
#[derive(Parser, Debug)]
#[command(
    version,
    about = "Tracks points from one gray image to the next with pyramidal KLT; CSV x,y,status on stdout.",
    long_about = "Tracks the points of a CSV (`x,y` pixels) from one 8-bit gray PNG to the next with the pyramidal Lucas–Kanade tracker (photometric compensation, forward–backward check); CSV `x,y,status` on stdout, one row per input point. Bad rows of the points file are reported on stderr and skipped (--strict: exit code 2).\n\nExample:\n  klt_track prev.png next.png points.csv --reason"
)]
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
    /// Start the backward track at the start point (VINS-Fusion's check, as the msckf front
    /// end does) instead of carrying the forward motion back (the symmetric check).
    #[arg(long)]
    fb_from_origin: bool,
    /// Coarsest pyramid level of the backward track (default, and at most: --max-level).
    #[arg(long)]
    fb_max_level: Option<usize>,
    /// Turn photometric (gain and bias) compensation off.
    #[arg(long)]
    no_photometric: bool,
    /// Do not retry tracks the forward–backward check rejects (with plain coarse levels).
    #[arg(long)]
    no_retry: bool,
    /// Add a `reason` column.
    #[arg(long)]
    reason: bool,
    /// Stop at the first bad row of the points file (exit code 2) instead of skipping it.
    #[arg(long)]
    strict: bool,
}

fn read_gray(path: &Path) -> Result<image::GrayImage, String> {
    let img =
        image::open(path).map_err(|e| format!("cannot read image {}: {e}", path.display()))?;
    if img.color() != image::ColorType::L8 {
        cli::say(&format!(
            "note: {} is {:?}, not 8-bit gray; converting to 8-bit luma",
            path.display(),
            img.color()
        ));
    }
    Ok(img.into_luma8())
}

/// Points of a CSV `x,y[,…]`; a first row that is not numeric is a header. Bad rows by the
/// crate's policy (reported and skipped, or exit code 2 under `--strict`).
fn read_points(path: &Path, strict: bool) -> Result<Vec<(f32, f32)>, Failure> {
    let mut points = Vec::new();
    let mut skipped = Vec::new();
    let mut first = true;
    let result = for_each_row(
        path,
        Separator::Comma,
        cli::policy(strict),
        &mut skipped,
        |fields| {
            let header = std::mem::replace(&mut first, false);
            match numbers::<2>(fields) {
                Ok([x, y]) => {
                    points.push((x as f32, y as f32));
                    Ok(())
                }
                Err(_) if header => Ok(()),
                Err(e) => Err(format!("expected `x,y`: {e}")),
            }
        },
    );
    cli::report_skipped("klt_track", &skipped);
    match result {
        Ok(()) => Ok(points),
        Err(ReadError::Bad(b)) => Err(Failure::BadRow(b.to_string())),
        Err(e) => Err(Failure::Error(format!(
            "cannot read points {}: {e}",
            path.display()
        ))),
    }
}

fn run(args: &Args) -> Result<(), Failure> {
    let prev = read_gray(&args.prev)?;
    let next = read_gray(&args.next)?;
    if prev.dimensions() != next.dimensions() {
        return Err(Failure::Error(format!(
            "the images differ in size: {:?} and {:?}",
            prev.dimensions(),
            next.dimensions()
        )));
    }
    let points = read_points(&args.points, args.strict)?;
    let config = KltConfig {
        window: args.window,
        max_level: args.max_level,
        forward_backward: (!args.no_fb).then_some(args.fb_threshold),
        photometric: !args.no_photometric,
        retry_plain: !args.no_retry,
        backward_start: if args.fb_from_origin {
            BackwardStart::Origin
        } else {
            BackwardStart::Symmetric
        },
        backward_max_level: args.fb_max_level,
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
    let mut out = cli::stdout();
    writeln!(
        out,
        "x,y,status{}",
        if args.reason { ",reason" } else { "" }
    )?;
    for t in &tracks {
        write!(out, "{},{},{}", t.x, t.y, u8::from(t.is_tracked()))?;
        if args.reason {
            write!(out, ",{:?}", t.status)?;
        }
        writeln!(out)?;
    }
    cli::flush(&mut out)
}

fn main() -> ExitCode {
    let args = Args::parse();
    cli::finish("klt_track", run(&args))
}
