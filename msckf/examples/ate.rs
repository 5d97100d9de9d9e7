//! Absolute and relative trajectory error of an estimate against a reference, both TUM files
//! (`t x y z qx qy qz qw`), as the `evo` package computes them.
//!
//! ```text
//! cargo run --release -p msckf --example ate -- reference.tum estimate.tum [--align se3|sim3|none] [--max-diff 0.01] [--rpe-delta 10]
//! ```
//!
//! Poses are associated by timestamp (nearest within `--max-diff` seconds, as `evo`), the
//! estimate aligned by Umeyama's method, and the position RMSE (ATE), mean, median, maximum,
//! the rotation RMSE and the relative pose error printed.
use clap::{Parser, ValueEnum};
use msckf::eval::{Align, Trajectory, ape, rpe};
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
#[command(version, about)]
struct Args {
    /// Reference trajectory (TUM).
    reference: PathBuf,
    /// Estimated trajectory (TUM).
    estimate: PathBuf,
    /// Alignment of the estimate before the absolute error.
    #[arg(long, value_enum, default_value = "se3")]
    align: AlignArg,
    /// Largest timestamp difference of associated poses, seconds.
    #[arg(long, default_value_t = 0.01)]
    max_diff: f64,
    /// Relative pose error over this many associated poses.
    #[arg(long, default_value_t = 1)]
    rpe_delta: usize,
}

fn run(args: &Args) -> Result<(), String> {
    let reference = Trajectory::load_tum(&args.reference).map_err(|e| e.to_string())?;
    let estimate = Trajectory::load_tum(&args.estimate).map_err(|e| e.to_string())?;
    let align = match args.align {
        AlignArg::None => Align::None,
        AlignArg::Se3 => Align::Se3,
        AlignArg::Sim3 => Align::Sim3,
    };
    let a = ape(&reference, &estimate, align, args.max_diff).map_err(|e| e.to_string())?;
    println!("pairs           {}", a.pairs);
    println!("ATE rmse        {:.6} m", a.rmse);
    println!("ATE mean        {:.6} m", a.mean);
    println!("ATE median      {:.6} m", a.median);
    println!("ATE max         {:.6} m", a.max);
    println!("rotation rmse   {:.4} deg", a.rotation_rmse.to_degrees());
    println!("scale           {:.6}", a.alignment.scale);
    match rpe(&reference, &estimate, args.rpe_delta, args.max_diff) {
        Ok(r) => {
            println!("RPE pairs       {} (delta {})", r.pairs, args.rpe_delta);
            println!("RPE translation {:.6} m", r.translation_rmse);
            println!("RPE rotation    {:.4} deg", r.rotation_rmse.to_degrees());
        }
        Err(e) => eprintln!("note: no RPE: {e}"),
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ate: {e}");
            ExitCode::FAILURE
        }
    }
}
