//! Closed loop on the paper's trajectories with the paper's problem, against the CasADi/IPOPT
//! peer's figures (`../shared/peers/casadi-nmpc/README.md`).

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nmpc::ControllerSetup;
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
    let mut c = Controller::new(ControllerSetup {
        ocp,
        solver,
        reference,
        initial_input: vec![0.0, 0.0],
        options: ControllerOptions { solve: options },
    })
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
const PEER_RMSE_B_TANGENT: f64 = 0.27632; // casadi_nmpc.py --traj b --psi-ref tangent --solver ipopt
const PEER_RMSE_B_PAPER: f64 = 0.69143; // casadi_nmpc.py --traj b --solver ipopt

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
fn trajectory_a_matches_ipopt_rmse() {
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
fn clarabel_and_riccati_apply_the_same_commands() {
    // The two solvers are independent methods for the same QPs: over the first 40 s of
    // trajectory (a) (start, the sharpest bend and a stretch of the rate limit) their applied
    // commands agree.
    let ocp = paper_preset();
    let model = *ocp.model();
    let curve = PaperTrajectoryA::new(0.8).unwrap();
    let mk = |solver: Box<dyn Solver<KinematicBicycle>>| {
        Controller::new(ControllerSetup {
            ocp: paper_preset(),
            solver,
            reference: Box::new(
                CurveReference::time_indexed(curve).with_input_reference(&[0.0, 0.0]),
            ),
            initial_input: vec![0.0, 0.0],
            options: ControllerOptions::default(),
        })
        .unwrap()
    };
    let mut a = mk(Box::new(ClarabelSqp::new(&ocp).unwrap()));
    let mut b = mk(Box::new(RiccatiSqp::new(&ocp).unwrap()));
    let s0 = curve.sample(0.0);
    let mut x = [s0.x, s0.y, s0.psi];
    for j in 0..400 {
        let t = j as f64 * 0.1;
        let ua = a.step(&x, t).unwrap();
        let ub = b.step(&x, t).unwrap();
        assert_eq!(ua.status, CommandStatus::Converged);
        for i in 0..2 {
            assert!(
                (ua.input()[i] - ub.input()[i]).abs() < 1e-7,
                "step {j}: {:?} vs {:?}",
                ua.input(),
                ub.input()
            );
        }
        let mut next = [0.0; 3];
        model.step(&x, ua.input(), 0.1, &mut next);
        x = next;
    }
}

#[test]
fn trajectory_a_rti_tracks_like_the_peer_rti() {
    // The peer's RTI (one QP per step) reaches 0.0555 m.
    let r = trajectory_a("riccati", SolveOptions::rti());
    eprintln!("riccati rti: rmse {:.5} m", r.rmse);
    assert!(r.rmse < 0.0555 * 1.05, "rmse {}", r.rmse);
    assert!(r.worst_bound <= 1e-9, "bound violation {}", r.worst_bound);
}

fn trajectory_b(heading: HeadingReference) -> Run {
    let ocp = paper_preset();
    let curve = PaperTrajectoryB { heading };
    let steps = (PaperTrajectoryB::DURATION / ocp.dt()).round() as usize;
    let reference = Box::new(CurveReference::time_indexed(curve).with_input_reference(&[0.0, 0.0]));
    run(
        curve,
        steps,
        Box::new(RiccatiSqp::new(&ocp).unwrap()),
        reference,
        SolveOptions::default(),
    )
}

#[test]
fn trajectory_b_tangent_heading_regression() {
    // The path's curvature (up to 1 1/m) exceeds what |δ| ≤ 0.6 allows at L = 1 m, so the
    // error cannot vanish; the CasADi/IPOPT peer reaches PEER_RMSE_B_TANGENT m.
    let r = trajectory_b(HeadingReference::Tangent);
    eprintln!("trajectory b (tangent): rmse {:.5} m", r.rmse);
    assert!(r.statuses_ok);
    assert!(
        (r.rmse - PEER_RMSE_B_TANGENT).abs() <= 0.02 * PEER_RMSE_B_TANGENT,
        "rmse {}",
        r.rmse
    );
    assert!(r.worst_bound <= 1e-9, "bound violation {}", r.worst_bound);
}

#[test]
fn trajectory_b_paper_heading_is_unreachable() {
    // ψ_ref = 0 fights the path heading: the peer's IPOPT gets PEER_RMSE_B_PAPER m.
    let r = trajectory_b(HeadingReference::Zero);
    eprintln!("trajectory b (psi_ref = 0): rmse {:.5} m", r.rmse);
    assert!(
        (r.rmse - PEER_RMSE_B_PAPER).abs() <= 0.02 * PEER_RMSE_B_PAPER,
        "rmse {}",
        r.rmse
    );
    assert!(r.worst_bound <= 1e-9, "bound violation {}", r.worst_bound);
}

#[test]
fn the_typed_controller_applies_the_slice_controllers_commands() {
    // `step_typed` with a `BicycleState` is `step` with `[x, y, ψ]`: same inputs, bit for bit.
    use nmpc::{BicycleState, TypedModel};
    let ocp = paper_preset();
    let model = *ocp.model();
    let curve = PaperTrajectoryA::new(0.8).unwrap();
    let mk = || {
        ControllerSetup {
            ocp: paper_preset(),
            solver: Box::new(RiccatiSqp::new(&ocp).unwrap()),
            reference: Box::new(CurveReference::time_indexed(curve)),
            initial_input: vec![0.0, 0.0],
            options: ControllerOptions::default(),
        }
        .build()
        .unwrap()
    };
    let (mut a, mut b) = (mk(), mk());
    let s0 = curve.sample(0.0);
    let mut x = BicycleState::new(s0.x, s0.y, s0.psi);
    for j in 0..60 {
        let t = j as f64 * 0.1;
        let typed = a.step_typed(&x, t).unwrap();
        let plain = b.step(&[x.x, x.y, x.yaw], t).unwrap();
        assert_eq!(
            [typed.input.speed, typed.input.steering],
            plain.input(),
            "step {j}"
        );
        assert_eq!(typed.command.status, plain.status);
        assert_eq!(a.last_input_typed(), typed.input);
        x = model.step_typed(&x, &typed.input, 0.1);
    }
}

#[test]
fn a_bad_initial_input_is_named() {
    let ocp = paper_preset();
    let solver = Box::new(RiccatiSqp::new(&ocp).unwrap());
    let e = Controller::new(ControllerSetup {
        ocp,
        solver,
        reference: Box::new(CurveReference::time_indexed(
            PaperTrajectoryA::new(0.8).unwrap(),
        )),
        initial_input: vec![2.0, 0.0],
        options: ControllerOptions::default(),
    })
    .unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("initial_input") && text.contains('2'),
        "{text}"
    );
}
