//! Closed loop on the paper's trajectories with the paper's problem, against the CasADi/IPOPT
//! peer's figures (`../shared/peers/casadi-nmpc/README.md`).

use nmpc::reference::{
    Curve, CurveReference, HeadingReference, PaperTrajectoryA, PaperTrajectoryB, Reference,
};
use nmpc::{
    ClarabelSqp, CommandStatus, Controller, ControllerOptions, KinematicBicycle, Model, RiccatiSqp,
    SolveOptions, Solver, paper_preset,
};

struct Run {
    rmse: f64,
    max_rate: f64,
    worst_bound: f64,
    statuses_ok: bool,
}

/// Runs the paper's closed loop (nominal Euler plant, first input applied, previous solution
/// shifted) as the CasADi peer does, and measures position RMSE against the time-indexed
/// reference and the worst bound violation of the applied commands.
fn run<C: Curve + Clone + 'static>(
    curve: C,
    steps: usize,
    solver: Box<dyn Solver<KinematicBicycle>>,
    reference: Box<dyn Reference<KinematicBicycle>>,
    options: SolveOptions,
) -> Run {
    let ocp = paper_preset();
    let model = *ocp.model();
    let dt = ocp.dt();
    let mut c = Controller::new(
        ocp,
        solver,
        reference,
        &[0.0, 0.0],
        ControllerOptions { solve: options },
    )
    .unwrap();
    let s0 = curve.sample(0.0);
    let mut x = [s0.x, s0.y, s0.psi];
    let mut u_prev = [0.0, 0.0];
    let mut sq = (x[0] - s0.x).powi(2) + (x[1] - s0.y).powi(2);
    let (mut max_rate, mut worst_bound, mut statuses_ok) = (0.0_f64, 0.0_f64, true);
    for j in 0..steps {
        let cmd = c.step(&x, j as f64 * dt).unwrap();
        statuses_ok &= matches!(
            cmd.status,
            CommandStatus::Converged | CommandStatus::RealTimeIteration
        );
        let u = [cmd.input()[0], cmd.input()[1]];
        assert!(u.iter().all(|v| v.is_finite()));
        worst_bound = worst_bound
            .max(-u[0])
            .max(u[0] - 1.0)
            .max(u[1].abs() - 0.6)
            .max((u[1] - u_prev[1]).abs() - 0.42 * dt);
        if j > 0 {
            max_rate = max_rate.max((u[1] - u_prev[1]).abs() / dt);
        }
        let mut next = [0.0; 3];
        model.step(&x, &u, dt, &mut next);
        x = next;
        u_prev = u;
        let r = curve.sample((j + 1) as f64 * dt);
        sq += (x[0] - r.x).powi(2) + (x[1] - r.y).powi(2);
    }
    Run {
        rmse: (sq / (steps + 1) as f64).sqrt(),
        max_rate,
        worst_bound,
        statuses_ok,
    }
}

const PEER_RMSE_A: f64 = 0.0543;

fn trajectory_a(solver: &str, options: SolveOptions) -> Run {
    let ocp = paper_preset();
    let curve = PaperTrajectoryA::new(0.8).unwrap();
    let steps = (curve.period() / ocp.dt()).round() as usize;
    // The peer's cost has u_ref = 0 (the paper's); use the same problem to compare.
    let reference = Box::new(CurveReference::time_indexed(curve).with_input_reference(&[0.0, 0.0]));
    let solver: Box<dyn Solver<KinematicBicycle>> = match solver {
        "clarabel" => Box::new(ClarabelSqp::new(&ocp).unwrap()),
        _ => Box::new(RiccatiSqp::new(&ocp).unwrap()),
    };
    run(curve, steps, solver, reference, options)
}

#[test]
fn trajectory_a_riccati_matches_ipopt_rmse() {
    let r = trajectory_a("riccati", SolveOptions::default());
    eprintln!(
        "riccati converged: rmse {:.5} m, max |δ̇| {:.4} rad/s",
        r.rmse, r.max_rate
    );
    assert!(r.statuses_ok, "every step converges");
    assert!(
        (r.rmse - PEER_RMSE_A).abs() <= 0.02 * PEER_RMSE_A,
        "rmse {}",
        r.rmse
    );
    assert!(r.worst_bound <= 1e-9, "bound violation {}", r.worst_bound);
}

#[test]
fn trajectory_a_clarabel_matches_ipopt_rmse() {
    let r = trajectory_a("clarabel", SolveOptions::default());
    eprintln!("clarabel converged: rmse {:.5} m", r.rmse);
    assert!(r.statuses_ok, "every step converges");
    assert!(
        (r.rmse - PEER_RMSE_A).abs() <= 0.02 * PEER_RMSE_A,
        "rmse {}",
        r.rmse
    );
    assert!(r.worst_bound <= 1e-9, "bound violation {}", r.worst_bound);
}

#[test]
fn trajectory_a_rti_tracks_like_the_peer_rti() {
    // The peer's RTI (one QP per step) reaches 0.0555 m.
    let r = trajectory_a("riccati", SolveOptions::rti());
    eprintln!("riccati rti: rmse {:.5} m", r.rmse);
    assert!(r.rmse < 0.0555 * 1.05, "rmse {}", r.rmse);
    assert!(r.worst_bound <= 1e-9, "bound violation {}", r.worst_bound);
}
