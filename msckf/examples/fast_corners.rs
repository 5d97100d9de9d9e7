//! FAST-9 corners of an 8-bit gray PNG as CSV `x,y,score` on stdout.
//!
//! ```text
//! cargo run --release -p msckf --example fast_corners -- image.png --threshold T [--no-nms] \
//!     [--region X0,Y0,X1,Y1 ...]
//! ```
//!
//! Rows are in row-major order (by `y`, then `x`); `score` is OpenCV's FAST score. Colour or
//! 16-bit images are converted to 8-bit luma with a note on stderr. With `--region`, only the
//! corners inside the given rectangles, found by scanning them alone
//! (`FastDetector::detect_in`): the same as OpenCV's detection with a mask of the rectangles.
#[path = "common/cli.rs"]
mod cli;

use clap::Parser;
use cli::Failure;
use msckf::{FastConfig, FastDetector, Region};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// FAST-9 (16-pixel circle) corners with OpenCV's score and 3×3 non-maximum suppression.
#[derive(Parser, Debug)]
#[command(
    version,
    about = "FAST-9 corners of a gray image (OpenCV's corner set and score) as CSV x,y,score on stdout.",
    long_about = "FAST-9 (16-pixel circle) corners of an 8-bit gray PNG with OpenCV's score and 3×3 non-maximum suppression — the corner set of OpenCV's FastFeatureDetector (TYPE_9_16) — as CSV `x,y,score` on stdout, row-major order. With --region, only the corners inside the rectangles, found by scanning them alone (OpenCV's detection with a mask of the rectangles).\n\nExample:\n  fast_corners msckf/tests/data/other/camera.png --threshold 20 | head\n  fast_corners msckf/tests/data/other/camera.png -t 20 --region 0,0,256,256 --region 300,300,400,512"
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
    /// Only the corners in this rectangle of pixels, `x0 ≤ x < x1`, `y0 ≤ y < y1` (repeat for
    /// several; rectangles may overlap or reach beyond the image).
    #[arg(long, value_name = "X0,Y0,X1,Y1", value_parser = parse_region)]
    region: Vec<Region>,
}

/// `X0,Y0,X1,Y1`: four non-negative integers, `X0 < X1` and `Y0 < Y1`.
fn parse_region(s: &str) -> Result<Region, String> {
    let v: Vec<u32> = s
        .split(',')
        .map(|p| p.trim().parse::<u32>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("`{s}`: expected X0,Y0,X1,Y1 (non-negative integers): {e}"))?;
    let [x0, y0, x1, y1] = v[..] else {
        return Err(format!(
            "`{s}`: expected four numbers X0,Y0,X1,Y1, got {}",
            v.len()
        ));
    };
    if x0 >= x1 || y0 >= y1 {
        return Err(format!(
            "`{s}`: the rectangle is empty (needs X0 < X1 and Y0 < Y1)"
        ));
    }
    Ok(Region { x0, y0, x1, y1 })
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
    let corners = if args.region.is_empty() {
        detector.detect(&gray, &config)
    } else {
        detector.detect_in(&gray, &config, &args.region)
    }
    .map_err(|e| e.to_string())?;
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
