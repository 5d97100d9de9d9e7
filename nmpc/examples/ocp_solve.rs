//! Solves one open-loop problem file and prints the solution as JSON.
//!
//! ```text
//! cargo run --release -p nmpc --example ocp_solve -- nmpc/examples/data/problem.json
//!     [--solver clarabel|riccati|condensed] [--mode converged|rti] [--hessian exact|gauss-newton] > solution.json
//! ```
//!
//! Output: `{"status", "u", "x", "cost", "iterations", "solve_time_us", …}`. A malformed
//! problem prints an error naming the field's path and exits with code 2; a closed stdout
//! (`| head`) ends it quietly with exit 0.

// The tools share `tool_io`; this one reads no CSV.
#[allow(dead_code)]
mod tool_io;
use tool_io::outln;

use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use nmpc::problem_file::{FileModel, Problem, solution_json};
use nmpc::{ClarabelSqp, CondensedSqp, Hessian, RiccatiSqp, SolveMode, SolveOptions, Solver};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum SolverName {
    /// Structure-exploiting Riccati interior-point QPs (fast; linear in the horizon).
    Riccati,
    /// Clarabel QPs (general reference).
    Clarabel,
    /// Condensed dense QPs, dual active set (fastest up to N ≈ 20; no soft state bounds).
    Condensed,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum HessianName {
    /// Hessian of the Lagrangian (dynamics curvature included), convexified where needed.
    Exact,
    /// Gauss–Newton Hessian of the least-squares cost.
    GaussNewton,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Mode {
    /// SQP to convergence.
    Converged,
    /// One real-time iteration.
    Rti,
}

/// Solves one open-loop NMPC problem file (JSON) and prints the optimal inputs and states as JSON.
#[derive(Debug, Parser)]
#[command(
    version,
    about = "Solve one open-loop NMPC problem file (JSON) and print the optimal inputs and states as JSON.",
    long_about = "Solve one open-loop NMPC problem file (JSON) and print the optimal inputs and states as JSON: \
{\"status\", \"u\", \"x\", \"cost\", \"iterations\", \"solve_time_us\", ...}. The file format is the \
`problem_file` module's (docs/nmpc.md); a malformed file prints an error naming the field's path and exits with 2.\n\n\
Example (from the repository root):\n  \
cargo run --release -p nmpc --example ocp_solve -- nmpc/examples/data/problem.json --solver clarabel > solution.json"
)]
struct Args {
    /// Problem file (JSON).
    problem: std::path::PathBuf,
    /// QP solver.
    #[arg(long, value_enum, default_value = "riccati")]
    solver: SolverName,
    /// Converged SQP or one real-time iteration.
    #[arg(long, value_enum, default_value = "converged")]
    mode: Mode,
    /// SQP iteration limit (converged mode).
    #[arg(long, default_value_t = 100)]
    max_iter: usize,
    /// Step tolerance (converged mode).
    #[arg(long, default_value_t = 1e-10)]
    tol: f64,
    /// Hessian of the converged-mode SQP.
    #[arg(long, value_enum, default_value = "exact")]
    hessian: HessianName,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let text = match std::fs::read_to_string(&args.problem) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: cannot read {}: {e}", args.problem.display());
            return ExitCode::from(2);
        }
    };
    let problem = match Problem::from_json(&text) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {}: {e}", args.problem.display());
            return ExitCode::from(2);
        }
    };
    let solver: Result<Box<dyn Solver<FileModel>>, _> = match args.solver {
        SolverName::Riccati => RiccatiSqp::new(&problem.ocp).map(|s| Box::new(s) as _),
        SolverName::Clarabel => ClarabelSqp::new(&problem.ocp).map(|s| Box::new(s) as _),
        SolverName::Condensed => CondensedSqp::new(&problem.ocp).map(|s| Box::new(s) as _),
    };
    let mut solver = match solver {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let options = SolveOptions {
        mode: match args.mode {
            Mode::Converged => SolveMode::Converged,
            Mode::Rti => SolveMode::RealTimeIteration,
        },
        max_iter: args.max_iter,
        tol: args.tol,
        time_limit: None,
        hessian: match args.hessian {
            HessianName::Exact => Hessian::Exact,
            HessianName::GaussNewton => Hessian::GaussNewton,
        },
    };
    match problem.solve(solver.as_mut(), &options) {
        Ok((traj, report)) => {
            let (nx, nu) = (problem.ocp.nx(), problem.ocp.nu());
            outln!("{}", solution_json(solver.name(), &traj, &report, nx, nu));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
