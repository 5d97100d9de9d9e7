//! Convergence on random feasible open-loop problems (issue 17): the kinematic bicycle with the
//! shipped input box and rate limits, N = 1…30, dt = 0.05…0.2 s, weights within a decade of 1,
//! references up to 10 m away with any heading, `u_prev` inside the box.
//!
//! * `*_matches_ipopt_on_random_problems`: 120 such problems solved by IPOPT
//!   (`tools/gen_random_fixtures.py`, kept when five IPOPT starts agree on the optimum). Both back
//!   ends must converge on every problem; their cost must equal IPOPT's to 1e-8 relative and the
//!   trajectory IPOPT's to 1e-5, except on the two problems listed in `OTHER_STATIONARY_POINTS`,
//!   where the SQP may end (both back ends alike, to 1e-8) at another KKT point of higher cost.
//! * `*_matches_ipopt_on_formerly_failing_problems`: the seven problems of this family (drawn by
//!   the property test's strategy with other seeds, 2024, 7 and 99, among 4,800) on which a back
//!   end did not converge before the SQP's merit counted bound violations, the active rows'
//!   penalty could grow, the simulated step was tried and the IPM's neighbourhood followed an
//!   iterate outside it (`docs/benchmarks.md`), with IPOPT's optimum
//!   (`tools/gen_random_fixtures.py --problems`, unique over its five starts); the same checks.
//! * `condensed_*`: the same two fixtures for the condensed dual active-set back end.
//! * `backends_agree_on_random_problems`: a seeded property test over the same family: the three
//!   back ends converge; Riccati and Clarabel reach the same cost (two independent QP methods
//!   with the same convexification), and the condensed back end the same cost or a stationary
//!   point where the Riccati SQP started stays.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nmpc::problem_file::{FileModel, Problem};
use nmpc::{
    Bounds, ClarabelSqp, CondensedSqp, Integrator, KinematicBicycle, Ocp, OcpConfig, Preview,
    RiccatiSqp, SolveOptions, SolveReport, SolveStatus, Solver, Trajectory, Weights,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use serde_json::Value;

mod common;

/// Problems of the fixture on which the SQP may converge to another stationary point than
/// IPOPT's optimum (both back ends to the same one): 16 to a distinct local minimum 8 % higher
/// (IPOPT started there stays), 23 — depending on rounding — to a KKT point 5e-5 higher where
/// the car stops one step early (IPOPT started there leaves it).
const OTHER_STATIONARY_POINTS: [usize; 2] = [16, 23];

fn options() -> SolveOptions {
    // The `ocp_solve` tool's defaults.
    SolveOptions {
        max_iter: 100,
        tol: 1e-10,
        ..SolveOptions::default()
    }
}

/// The SQP's QP back ends.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Backend {
    Riccati,
    Clarabel,
    Condensed,
}

fn solve_file(problem: &Problem, backend: Backend) -> (Trajectory, SolveReport) {
    let mut solver: Box<dyn Solver<FileModel>> = match backend {
        Backend::Riccati => Box::new(RiccatiSqp::new(&problem.ocp).unwrap()),
        Backend::Clarabel => Box::new(ClarabelSqp::new(&problem.ocp).unwrap()),
        Backend::Condensed => Box::new(CondensedSqp::new(&problem.ocp).unwrap()),
    };
    problem.solve(solver.as_mut(), &options()).unwrap()
}

fn rows(v: &Value) -> Vec<Vec<f64>> {
    serde_json::from_value(v.clone()).unwrap()
}

fn check_fixtures(name: &str, at_least: usize, backend: Backend) {
    let Some(problems) = common::fixtures(name) else {
        return;
    };
    assert!(problems.len() >= at_least);
    let (mut worst_cost, mut worst_traj, mut iterations) = (0.0_f64, 0.0_f64, 0);
    for (i, p) in problems.iter().enumerate() {
        let problem = Problem::from_value(p).unwrap();
        let (traj, report) = solve_file(&problem, backend);
        assert_eq!(
            report.status,
            SolveStatus::Converged,
            "problem {i}: {report:?}"
        );
        assert!(report.max_gap < 1e-9, "problem {i}: gap {}", report.max_gap);
        iterations += report.iterations;
        let ipopt = p["ipopt"]["cost"].as_f64().unwrap();
        let rel = (report.cost - ipopt) / ipopt.abs().max(1e-12);
        if name == RANDOM && OTHER_STATIONARY_POINTS.contains(&i) && rel > 1e-8 {
            // The other back end ends at the same (higher) point.
            let other_backend = if backend == Backend::Clarabel {
                Backend::Riccati
            } else {
                Backend::Clarabel
            };
            let (_, other) = solve_file(&problem, other_backend);
            assert!(
                (report.cost - other.cost).abs() <= 1e-8 * other.cost.abs(),
                "problem {i}: {} vs {}",
                report.cost,
                other.cost
            );
            continue;
        }
        worst_cost = worst_cost.max(rel.abs());
        assert!(
            rel.abs() <= 1e-8,
            "problem {i}: cost {} vs IPOPT {ipopt} (rel {rel:.2e})",
            report.cost
        );
        let (x, u) = (rows(&p["ipopt"]["x"]), rows(&p["ipopt"]["u"]));
        for k in 0..=problem.ocp.horizon() {
            for (a, b) in traj.state(k).iter().zip(&x[k]) {
                worst_traj = worst_traj.max((a - b).abs());
            }
            if k < problem.ocp.horizon() {
                for (a, b) in traj.input(k).iter().zip(&u[k]) {
                    worst_traj = worst_traj.max((a - b).abs());
                }
            }
        }
        assert!(
            worst_traj <= 1e-5,
            "problem {i}: trajectory off by {worst_traj:.2e}"
        );
    }
    println!(
        "{name}, {}: {} problems converged, {iterations} SQP iterations, worst relative cost difference to IPOPT {worst_cost:.2e}, worst trajectory difference {worst_traj:.2e}",
        format!("{backend:?}").to_lowercase(),
        problems.len()
    );
}

/// The 120 random problems.
const RANDOM: &str = "ipopt_random.json";
/// The seven formerly failing ones.
const HARD: &str = "ipopt_hard.json";

#[test]
fn riccati_sqp_matches_ipopt_on_random_problems() {
    check_fixtures(RANDOM, 100, Backend::Riccati);
}

#[test]
fn clarabel_sqp_matches_ipopt_on_random_problems() {
    check_fixtures(RANDOM, 100, Backend::Clarabel);
}

#[test]
fn condensed_sqp_matches_ipopt_on_random_problems() {
    check_fixtures(RANDOM, 100, Backend::Condensed);
}

#[test]
fn condensed_sqp_matches_ipopt_on_formerly_failing_problems() {
    check_fixtures(HARD, 7, Backend::Condensed);
}

#[test]
fn riccati_sqp_matches_ipopt_on_formerly_failing_problems() {
    check_fixtures(HARD, 7, Backend::Riccati);
}

#[test]
fn clarabel_sqp_matches_ipopt_on_formerly_failing_problems() {
    check_fixtures(HARD, 7, Backend::Clarabel);
}

/// One random problem of the family (module docs).
#[derive(Debug, Clone)]
struct Case {
    horizon: usize,
    hc: Option<usize>,
    dt: f64,
    wheelbase: f64,
    rk4: bool,
    v_max: f64,
    d_max: f64,
    rate: [Option<f64>; 2],
    /// log10 of the ten weights (state, input, rate, terminal).
    log_weights: [f64; 10],
    x0: [f64; 3],
    /// Distance, bearing and heading of the reference start.
    target: [f64; 3],
    /// 0: a goal pose, 1: a line, 2: an arc; speed fraction and curvature.
    kind: u8,
    speed: f64,
    curvature: f64,
    u_prev: [f64; 2],
    u_ref: [f64; 2],
}

fn case() -> impl Strategy<Value = Case> {
    (
        (
            1usize..=30,
            0.0..1.0f64,
            0.05..0.2f64,
            0.8..2.0f64,
            any::<bool>(),
        ),
        (
            0.4..1.2f64,
            0.25..0.6f64,
            prop::option::of(0.5..2.0f64),
            0.15..0.6f64,
        ),
        prop::array::uniform10(-1.0..1.0f64),
        (
            prop::array::uniform3(-1.0..1.0f64),
            0.0..10.0f64,
            -3.2..3.2f64,
            -6.3..6.3f64,
        ),
        (0u8..3, 0.0..1.0f64, -1.0..1.0f64),
        prop::array::uniform4(0.0..1.0f64),
    )
        .prop_map(
            |(
                (horizon, hc, dt, wheelbase, rk4),
                (v_max, d_max, rate_v, rate_d),
                log_weights,
                (x0, dist, bearing, heading),
                (kind, speed, curvature),
                frac,
            )| {
                let hc = (horizon >= 3 && hc < 0.25)
                    .then(|| 1 + (hc * 4.0 * (horizon - 1) as f64) as usize);
                Case {
                    horizon,
                    hc: hc.map(|h| h.min(horizon)),
                    dt,
                    wheelbase,
                    rk4,
                    v_max,
                    d_max,
                    rate: [rate_v, Some(rate_d)],
                    log_weights,
                    x0: [5.0 * x0[0], 5.0 * x0[1], std::f64::consts::PI * x0[2]],
                    target: [dist, bearing, heading],
                    kind,
                    speed,
                    curvature,
                    u_prev: [frac[0] * v_max, (2.0 * frac[1] - 1.0) * d_max],
                    u_ref: [frac[2] * v_max, (2.0 * frac[3] - 1.0) * d_max],
                }
            },
        )
}

fn build(c: &Case) -> (Ocp<KinematicBicycle>, Preview) {
    let model = KinematicBicycle::new(
        c.wheelbase,
        if c.rk4 {
            Integrator::Rk4
        } else {
            Integrator::Euler
        },
    )
    .unwrap();
    let w: Vec<f64> = c.log_weights.iter().map(|l| 10f64.powf(*l)).collect();
    let ocp = Ocp::new(
        model,
        OcpConfig {
            dt: c.dt,
            horizon: c.horizon,
            control_horizon: c.hc,
            weights: Weights {
                state: w[0..3].to_vec(),
                input: w[3..5].to_vec(),
                rate: w[5..7].to_vec(),
                terminal: w[7..10].to_vec(),
            },
            bounds: Bounds {
                u_min: vec![0.0, -c.d_max],
                u_max: vec![c.v_max, c.d_max],
                rate_max: c.rate.to_vec(),
                state: None,
            },
        },
    )
    .unwrap();
    let mut preview = Preview::for_ocp(&ocp);
    let [dist, bearing, psi] = c.target;
    let (px, py) = (
        c.x0[0] + dist * bearing.cos(),
        c.x0[1] + dist * bearing.sin(),
    );
    let v = if c.kind == 0 { 0.0 } else { c.speed * c.v_max };
    let kappa = if c.kind == 2 {
        c.curvature / c.wheelbase
    } else {
        0.0
    };
    for k in 0..=c.horizon {
        let t = k as f64 * c.dt;
        let h = psi + v * kappa * t;
        let (x, y) = if kappa.abs() < 1e-9 {
            (px + v * t * psi.cos(), py + v * t * psi.sin())
        } else {
            (
                px + (h.sin() - psi.sin()) / kappa,
                py - (h.cos() - psi.cos()) / kappa,
            )
        };
        preview.state_mut(k).copy_from_slice(&[x, y, h]);
    }
    preview.set_all_inputs(&c.u_ref);
    (ocp, preview)
}

fn solve_case<S: Solver<KinematicBicycle>>(
    solver: &mut S,
    ocp: &Ocp<KinematicBicycle>,
    preview: &Preview,
    c: &Case,
) -> SolveReport {
    let mut traj = Trajectory::from_reference(&c.x0, preview, &c.u_prev);
    solver
        .solve(ocp, &c.x0, &c.u_prev, preview, &mut traj, &options())
        .unwrap()
}

proptest! {
    #![proptest_config(Config {
        cases: 512,
        rng_seed: RngSeed::Fixed(17),
        failure_persistence: None,
        ..Config::default()
    })]

    #[test]
    fn backends_agree_on_random_problems(c in case()) {
        let (ocp, preview) = build(&c);
        let r = solve_case(&mut RiccatiSqp::new(&ocp).unwrap(), &ocp, &preview, &c);
        let k = solve_case(&mut ClarabelSqp::new(&ocp).unwrap(), &ocp, &preview, &c);
        prop_assert_eq!(r.status, SolveStatus::Converged, "riccati {:?}", r);
        prop_assert_eq!(k.status, SolveStatus::Converged, "clarabel {:?}", k);
        prop_assert!(r.max_gap < 1e-9 && k.max_gap < 1e-9);
        let rel = (r.cost - k.cost).abs() / k.cost.abs().max(1e-12);
        prop_assert!(rel <= 1e-8, "costs {} vs {} (rel {:.2e})", r.cost, k.cost, rel);
        // The condensed back end picks the curvature weight by its own test (the condensed
        // Hessian's pivots, not the Riccati recursion's blocks), so on these nonconvex problems
        // it may end at another stationary point; the Riccati SQP started there must stay.
        let mut traj = Trajectory::from_reference(&c.x0, &preview, &c.u_prev);
        let d = CondensedSqp::new(&ocp)
            .unwrap()
            .solve(&ocp, &c.x0, &c.u_prev, &preview, &mut traj, &options())
            .unwrap();
        prop_assert_eq!(d.status, SolveStatus::Converged, "condensed {:?}", d);
        prop_assert!(d.max_gap < 1e-9);
        let rel = (d.cost - k.cost).abs() / k.cost.abs().max(1e-12);
        if rel > 1e-8 {
            let there = RiccatiSqp::new(&ocp)
                .unwrap()
                .solve(&ocp, &c.x0, &c.u_prev, &preview, &mut traj, &options())
                .unwrap();
            prop_assert_eq!(there.status, SolveStatus::Converged);
            let stay = (there.cost - d.cost).abs() / d.cost.abs().max(1e-12);
            prop_assert!(
                stay <= 1e-8,
                "condensed {} vs {} (rel {:.2e}), the Riccati SQP from there {}",
                d.cost,
                k.cost,
                rel,
                there.cost
            );
        }
    }
}
