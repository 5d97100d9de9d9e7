//! Criterion benchmarks: one RTI step and one converged SQP solve of the paper's problem for
//! the three QP back ends, and scaling with the horizon N = 10, 20, 50, 100.
//!
//! Each measurement starts from the state, reference and shifted warm start of a closed loop
//! on trajectory (a) after 40 s (past the start-up transient, in the bend of the trajectory).

// Benchmark set-up: a failed unwrap is a broken benchmark.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nmpc::reference::{Curve, CurveReference, PaperTrajectoryA, Reference};
use nmpc::{
    ClarabelSqp, CondensedSqp, KinematicBicycle, Model, Ocp, Preview, RiccatiSqp, SolveOptions,
    Solver, Trajectory, paper_preset,
};

struct Snapshot {
    ocp: Ocp<KinematicBicycle>,
    x: [f64; 3],
    u_prev: [f64; 2],
    preview: Preview,
    warm: Trajectory,
}

/// Runs the closed loop for 40 s with horizon `n` and returns the next step's data.
fn snapshot(n: usize) -> Snapshot {
    let base = paper_preset();
    let mut cfg = base.config().clone();
    cfg.horizon = n;
    let ocp = Ocp::new(*base.model(), cfg).unwrap();
    let model = *ocp.model();
    let curve = PaperTrajectoryA::new(0.8).unwrap();
    let mut reference = CurveReference::time_indexed(curve).with_input_reference(&[0.0, 0.0]);
    let mut solver = RiccatiSqp::new(&ocp).unwrap();
    let s0 = curve.sample(0.0);
    let mut x = [s0.x, s0.y, s0.psi];
    let mut u_prev = [0.0, 0.0];
    let mut preview = Preview::for_ocp(&ocp);
    let mut traj = Trajectory::for_ocp(&ocp);
    for j in 0..400 {
        reference
            .fill(&model, j as f64 * 0.1, &x, 0.1, &mut preview)
            .unwrap();
        if j == 0 {
            traj = Trajectory::from_reference(&x, &preview, &[0.5, 0.0]);
        }
        solver
            .solve(
                &ocp,
                &x,
                &u_prev,
                &preview,
                &mut traj,
                &SolveOptions::default(),
            )
            .unwrap();
        let u = [traj.input(0)[0], traj.input(0)[1]];
        let mut next = [0.0; 3];
        model.step(&x, &u, 0.1, &mut next);
        x = next;
        u_prev = u;
        traj.shift(&ocp);
    }
    reference.fill(&model, 40.0, &x, 0.1, &mut preview).unwrap();
    Snapshot {
        ocp,
        x,
        u_prev,
        preview,
        warm: traj,
    }
}

fn bench_solver(
    c: &mut Criterion,
    group: &str,
    id: &str,
    snap: &Snapshot,
    solver: &mut dyn Solver<KinematicBicycle>,
    options: SolveOptions,
) {
    let mut solve = |traj: &mut _| {
        solver
            .solve(
                &snap.ocp,
                &snap.x,
                &snap.u_prev,
                &snap.preview,
                traj,
                &options,
            )
            .unwrap()
    };
    let mut traj = snap.warm.clone();
    let r = solve(&mut traj);
    eprintln!(
        "{group}/{id}: {:?}, {} SQP iterations, {} QP iterations",
        r.status, r.iterations, r.qp_iterations
    );
    let mut g = c.benchmark_group(group);
    g.bench_function(BenchmarkId::from_parameter(id), |b| {
        b.iter(|| {
            traj.clone_from(&snap.warm);
            let r = solve(&mut traj);
            black_box(r.cost)
        })
    });
    g.finish();
}

/// The three back ends' SQPs for `snap`, by name.
fn backends(snap: &Snapshot) -> [(&'static str, Box<dyn Solver<KinematicBicycle>>); 3] {
    [
        ("riccati", Box::new(RiccatiSqp::new(&snap.ocp).unwrap())),
        ("clarabel", Box::new(ClarabelSqp::new(&snap.ocp).unwrap())),
        ("condensed", Box::new(CondensedSqp::new(&snap.ocp).unwrap())),
    ]
}

fn paper_problem(c: &mut Criterion) {
    let snap = snapshot(10);
    // "converged_tol1e-6" stops at the CasADi peer's sqpmethod tolerances (1e-6); "converged"
    // at the crate's default 1e-9.
    let peer_tol = SolveOptions {
        tol: 1e-6,
        ..SolveOptions::default()
    };
    for (mode, options) in [
        ("rti", SolveOptions::rti()),
        ("converged", SolveOptions::default()),
        ("converged_tol1e-6", peer_tol),
    ] {
        for (name, mut solver) in backends(&snap) {
            let id = format!("{name}/{mode}");
            bench_solver(c, "paper_n10", &id, &snap, solver.as_mut(), options);
        }
    }
}

fn scaling(c: &mut Criterion) {
    for n in [10, 20, 50, 100] {
        let snap = snapshot(n);
        for (mode, options) in [
            ("rti", SolveOptions::rti()),
            ("converged", SolveOptions::default()),
        ] {
            for (name, mut solver) in backends(&snap) {
                let group = format!("scaling_{name}_{mode}");
                bench_solver(c, &group, &n.to_string(), &snap, solver.as_mut(), options);
            }
        }
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(40)
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2));
    targets = paper_problem, scaling
}
criterion_main!(benches);
