//! Absolute and relative trajectory error of an estimate against a reference, both TUM files
//! (`t x y z qx qy qz qw`) or EuRoC ground truth (`.csv`), as the `evo` package computes them.
//!
//! ```text
//! cargo run --release -p msckf --example ate -- reference.tum estimate.tum [--align se3|sim3|none] [--max-diff 0.01] [--rpe-delta 10] [--strict]
//! ```
//!
//! Poses are associated by stamp (nearest within `--max-diff` seconds, as `evo`), the
//! estimate aligned by Umeyama's method, and the position RMSE (ATE), mean, median, maximum,
//! the rotation RMSE and the relative pose error printed. A degenerate alignment (a static or
//! straight-line run, whose rotation the positions do not fix: `msckf::eval::Conditioning`) is
//! warned about on stderr. Bad rows are reported on stderr and skipped (`--strict`: exit 2).

#[path = "common/cli.rs"]
mod cli;

use clap::{Parser, ValueEnum};
use cli::Failure;
use msckf::eval::{Align, ape, rpe};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Clone, Copy, ValueEnum)]
enum AlignArg {
    /// No alignment.
    None,
    /// Rotation and translation (`evo_ape -a`).
    Se3,
    /// Rotation, translation and scale (`evo_ape -as`).
    Sim3,
}

/// ATE/RPE of a trajectory estimate.
#[derive(Parser, Debug)]
#[command(
    version,
    about = "Absolute (ATE) and relative (RPE) trajectory error of an estimate against a reference, as evo computes them.",
    long_about = "Absolute (ATE) and relative (RPE) trajectory error of an estimate against a \
reference, as evo computes them: poses associated by stamp, the estimate aligned by Umeyama's \
method (SE(3) or Sim(3)), position and rotation errors printed. Inputs are TUM files \
(`t x y z qx qy qz qw`) or EuRoC ground truth (`.csv`: `ns, px, py, pz, qw, qx, qy, qz, …`). \
A degenerate alignment (static or straight-line run) is warned about on stderr; bad rows are \
reported on stderr and skipped, or stop the tool with exit code 2 under --strict.

Example:
  ate mav0/state_groundtruth_estimate0/data.csv traj.tum --align se3"
)]
struct Args {
    /// Reference trajectory (TUM, or EuRoC ground truth `.csv`).
    reference: PathBuf,
    /// Estimated trajectory (TUM, or EuRoC ground truth `.csv`).
    estimate: PathBuf,
    /// Alignment of the estimate before the absolute error.
    #[arg(long, value_enum, default_value = "se3")]
    align: AlignArg,
    /// Largest stamp difference of associated poses, seconds.
    #[arg(long, default_value_t = 0.01)]
    max_diff: f64,
    /// Relative pose error over this many associated poses.
    #[arg(long, default_value_t = 1)]
    rpe_delta: usize,
    /// Stop at the first bad row (exit code 2) instead of skipping it.
    #[arg(long)]
    strict: bool,
}

fn run(args: &Args) -> Result<(), Failure> {
    let reference = cli::load_trajectory("ate", &args.reference, args.strict)?;
    let estimate = cli::load_trajectory("ate", &args.estimate, args.strict)?;
    let align = match args.align {
        AlignArg::None => Align::None,
        AlignArg::Se3 => Align::Se3,
        AlignArg::Sim3 => Align::Sim3,
    };
    let a = ape(&reference, &estimate, align, args.max_diff).map_err(|e| e.to_string())?;
    if let Some(c) = a.conditioning.filter(|c| c.is_degenerate()) {
        let s = c.singular_values.map(f64::sqrt);
        cli::say(&format!(
            "ate: warning: the alignment is degenerate (a static or straight-line run?): the \
             positions spread {:.4} m and {:.4} m along their two main directions against an \
             ATE of {:.4} m, so the rotation about the first is left to noise and the rotation \
             error below says nothing about the estimate",
            s.x, s.y, c.rmse
        ));
    }
    let mut out = cli::stdout();
    writeln!(out, "pairs           {}", a.pairs)?;
    writeln!(out, "ATE rmse        {:.6} m", a.rmse)?;
    writeln!(out, "ATE mean        {:.6} m", a.mean)?;
    writeln!(out, "ATE median      {:.6} m", a.median)?;
    writeln!(out, "ATE max         {:.6} m", a.max)?;
    writeln!(
        out,
        "rotation rmse   {:.4} deg",
        a.rotation_rmse.to_degrees()
    )?;
    writeln!(out, "scale           {:.6}", a.alignment.scale)?;
    match rpe(&reference, &estimate, args.rpe_delta, args.max_diff) {
        Ok(r) => {
            writeln!(
                out,
                "RPE pairs       {} (delta {})",
                r.pairs, args.rpe_delta
            )?;
            writeln!(out, "RPE translation {:.6} m", r.translation_rmse)?;
            writeln!(
                out,
                "RPE rotation    {:.4} deg",
                r.rotation_rmse.to_degrees()
            )?;
        }
        Err(e) => cli::say(&format!("note: no RPE: {e}")),
    }
    cli::flush(&mut out)
}

fn main() -> ExitCode {
    let args = Args::parse();
    cli::finish("ate", run(&args))
}
