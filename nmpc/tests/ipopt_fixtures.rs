//! Optimality against IPOPT: 60 generated open-loop problems (random starts near the path,
//! random references, weights and bounds, constraints that bind, control horizons, RK4, soft
//! state bounds, the actuated bicycle) solved once with CasADi/IPOPT by
//! `tools/gen_fixtures.py`. Each solver's converged cost must equal IPOPT's optimum to 1e-6
//! relative. The condensed back end, which refuses soft state bounds, is checked on the 40
//! problems without them.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nmpc::problem_file::{FileModel, Problem};
use nmpc::{ClarabelSqp, CondensedSqp, Model, RiccatiSqp, SolveOptions, SolveStatus, Solver};
use serde_json::Value;

mod common;

fn fixtures() -> Option<Vec<Value>> {
    common::fixtures("ipopt_problems.json")
}

/// Whether the IPOPT solution has an input or rate bound active, or a soft bound violated.
fn binds(p: &Value, ocp: &nmpc::Ocp<FileModel>) -> bool {
    let sol = &p["ipopt"];
    let b = &ocp.config().bounds;
    let dt = ocp.dt();
    let u: Vec<Vec<f64>> = serde_json::from_value(sol["u"].clone()).unwrap();
    let x: Vec<Vec<f64>> = serde_json::from_value(sol["x"].clone()).unwrap();
    let up: Vec<f64> = serde_json::from_value(p["u_prev"].clone()).unwrap();
    let tol = 1e-6;
    for (j, uj) in u.iter().enumerate().take(ocp.control_horizon()) {
        let prev = if j == 0 { &up } else { &u[j - 1] };
        for i in 0..ocp.nu() {
            if (uj[i] - b.u_min[i]).abs() < tol || (uj[i] - b.u_max[i]).abs() < tol {
                return true;
            }
            if let Some(r) = b.rate_max[i]
                && ((uj[i] - prev[i]).abs() - r * dt).abs() < tol
            {
                return true;
            }
        }
    }
    x.iter().skip(1).any(|xk| ocp.soft_penalty(xk) > 0.0)
}

fn check(solver_name: &str) {
    let Some(mut problems) = fixtures() else {
        return;
    };
    assert!(problems.len() >= 50);
    if solver_name == "condensed" {
        problems.retain(|p| p["bounds"]["state"].is_null());
        assert!(
            problems.len() >= 30,
            "{} without soft bounds",
            problems.len()
        );
    }
    let mut binding = 0;
    let mut worst: f64 = 0.0;
    for (i, p) in problems.iter().enumerate() {
        let problem = Problem::from_value(p).unwrap();
        let mut solver: Box<dyn Solver<FileModel>> = match solver_name {
            "clarabel" => Box::new(ClarabelSqp::new(&problem.ocp).unwrap()),
            "condensed" => Box::new(CondensedSqp::new(&problem.ocp).unwrap()),
            _ => Box::new(RiccatiSqp::new(&problem.ocp).unwrap()),
        };
        let options = SolveOptions {
            max_iter: 200,
            tol: 1e-10,
            ..SolveOptions::default()
        };
        let (traj, report) = problem.solve(solver.as_mut(), &options).unwrap();
        let ipopt = p["ipopt"]["cost"].as_f64().unwrap();
        let rel = (report.cost - ipopt).abs() / ipopt.abs().max(1e-12);
        worst = worst.max(rel);
        assert_eq!(
            report.status,
            SolveStatus::Converged,
            "problem {i} ({solver_name}): {report:?}"
        );
        assert!(
            rel <= 1e-6,
            "problem {i} ({solver_name}): cost {} vs IPOPT {ipopt} (rel {rel:.2e})",
            report.cost
        );
        // The solution satisfies the dynamics and the hard bounds.
        assert!(report.max_gap < 1e-8, "problem {i}: gap {}", report.max_gap);
        let b = &problem.ocp.config().bounds;
        for k in 0..problem.ocp.horizon() {
            let u = traj.input(k);
            let prev = if k == 0 {
                &problem.u_prev[..]
            } else {
                traj.input(k - 1)
            };
            for j in 0..problem.ocp.model().nu() {
                assert!(u[j] >= b.u_min[j] - 1e-9 && u[j] <= b.u_max[j] + 1e-9);
                if let Some(r) = problem.ocp.rate_per_step(j) {
                    assert!((u[j] - prev[j]).abs() <= r + 1e-9, "problem {i} rate");
                }
            }
        }
        binding += usize::from(binds(p, &problem.ocp));
    }
    println!(
        "{solver_name}: {} problems, worst relative cost difference to IPOPT {worst:.2e}, {binding} with binding constraints",
        problems.len()
    );
    assert!(
        binding * 2 >= problems.len(),
        "only {binding} problems bind"
    );
}

#[test]
fn clarabel_sqp_matches_ipopt_optimum() {
    check("clarabel");
}

#[test]
fn riccati_sqp_matches_ipopt_optimum() {
    check("riccati");
}

#[test]
fn condensed_sqp_matches_ipopt_optimum() {
    check("condensed");
}
