//! FAST-9 corners of an 8-bit gray PNG as CSV `x,y,score` on stdout.
//!
//! ```text
//! cargo run --release -p msckf --example fast_corners -- image.png --threshold T [--no-nms]
//! ```
//!
//! Rows are in row-major order (by `y`, then `x`); `score` is OpenCV's FAST score. Colour or
//! 16-bit images are converted to 8-bit luma with a note on stderr.
#[path = "common/cli.rs"]
mod cli;

use clap::Parser;
use cli::Failure;
use msckf::{FastConfig, FastDetector};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// FAST-9 (16-pixel circle) corners with OpenCV's score and 3×3 non-maximum suppression.
#[derive(Parser, Debug)]
#[command(
    version,
    about = "FAST-9 corners of a gray image (OpenCV's corner set and score) as CSV x,y,score on stdout.",
    long_about = "FAST-9 (16-pixel circle) corners of an 8-bit gray PNG with OpenCV's score and 3×3 non-maximum suppression — the corner set of OpenCV's FastFeatureDetector (TYPE_9_16) — as CSV `x,y,score` on stdout, row-major order.\n\nExample:\n  fast_corners msckf/tests/data/other/camera.png --threshold 20 | head"
)]
struct Args {
    /// The image (8-bit gray PNG).
    image: PathBuf,
    /// Intensity threshold, 0–255.
    #[arg(long, short)]
    threshold: u8,
    /// Report every corner instead of only the 3×3 local maxima of the score.
    #[arg(long)]
    no_nms: bool,
}

fn run(args: &Args) -> Result<(), Failure> {
    let decoded = image::open(&args.image)
        .map_err(|e| format!("cannot read image {}: {e}", args.image.display()))?;
    if decoded.color() != image::ColorType::L8 {
        cli::say(&format!(
            "note: {} is {:?}, not 8-bit gray; converting to 8-bit luma",
            args.image.display(),
            decoded.color()
        ));
    }
    let gray = decoded.into_luma8();
    let (w, h) = gray.dimensions();
    let mut detector = FastDetector::new(w, h).map_err(|e| e.to_string())?;
    let config = FastConfig {
        threshold: args.threshold,
        nonmax_suppression: !args.no_nms,
    };
    let corners = detector.detect(&gray, &config).map_err(|e| e.to_string())?;
    let mut out = cli::stdout();
    writeln!(out, "x,y,score")?;
    for c in corners {
        writeln!(out, "{},{},{}", c.x, c.y, c.score)?;
    }
    cli::flush(&mut out)
}

fn main() -> ExitCode {
    let args = Args::parse();
    cli::finish("fast_corners", run(&args))
}
