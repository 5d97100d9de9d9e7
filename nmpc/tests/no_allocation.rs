//! The hot path allocates nothing after set-up: a test-only counting allocator
//! (`allocation-counter`, per thread) around each step sees no allocation.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nmpc::qp::{QpShape, QpSolution};
use nmpc::reference::{Curve, CurveReference, PaperTrajectoryA, Reference};
use nmpc::{
    CondensedQp, Preview, QpBackend, RiccatiQp, SolveOptions, Solver, Sqp, Trajectory, paper_preset,
};

#[test]
fn riccati_sqp_and_controller_inputs_do_not_allocate() {
    closed_loop_does_not_allocate::<RiccatiQp>();
}

#[test]
fn condensed_sqp_does_not_allocate() {
    closed_loop_does_not_allocate::<CondensedQp>();
}

/// 60 closed-loop steps on trajectory (a), converged and RTI alternating, each also solving its
/// last QP again with a second instance of the back end.
fn closed_loop_does_not_allocate<B: QpBackend>() {
    // The counter is live in this binary.
    assert_eq!(
        allocation_counter::measure(|| drop(std::hint::black_box(vec![0u8; 16]))).count_total,
        1
    );
    let ocp = paper_preset();
    let model = *ocp.model();
    let curve = PaperTrajectoryA::new(0.8).unwrap();
    let mut reference = CurveReference::time_indexed(curve).with_input_reference(&[0.0, 0.0]);
    let mut solver = Sqp::<B>::new(&ocp).unwrap();
    let mut qp_solver = B::new(&QpShape::of(&ocp)).unwrap();
    let mut qp_solution = QpSolution::new(&QpShape::of(&ocp));
    let s0 = curve.sample(0.0);
    let mut x = [s0.x, s0.y, s0.psi];
    let mut u_prev = [0.0, 0.0];
    let mut preview = Preview::for_ocp(&ocp);
    reference.fill(&model, 0.0, &x, 0.1, &mut preview).unwrap();
    let mut traj = Trajectory::from_reference(&x, &preview, &[0.5, 0.0]);
    let mut steps_checked = 0;
    for j in 0..60 {
        let mode = if j % 2 == 0 {
            SolveOptions::default()
        } else {
            SolveOptions::rti()
        };
        let mut outcome = None;
        let info = allocation_counter::measure(|| {
            reference
                .fill(&model, j as f64 * 0.1, &x, 0.1, &mut preview)
                .unwrap();
            let report = solver
                .solve(&ocp, &x, &u_prev, &preview, &mut traj, &mode)
                .unwrap();
            let status = qp_solver.solve(solver.last_qp(), &mut qp_solution, None);
            outcome = Some((report, status));
        });
        let (report, status) = outcome.unwrap();
        assert_eq!(
            info.count_total, 0,
            "step {j} allocated ({report:?}, {status:?})"
        );
        steps_checked += 1;
        let u = [traj.input(0)[0], traj.input(0)[1]];
        let mut next = [0.0; 3];
        nmpc::Model::step(&model, &x, &u, 0.1, &mut next);
        x = next;
        u_prev = u;
        traj.shift(&ocp);
    }
    assert_eq!(steps_checked, 60);
}

#[test]
fn profiled_path_fill_does_not_allocate() {
    use nmpc::reference::{ProfiledPath, SpeedLimits};
    let ocp = paper_preset();
    let model = *ocp.model();
    // A corner, an arc and a stop: every branch of the fill (driving, held at the stop,
    // dwelling, finished).
    let mut pts = vec![[0.0, 0.0], [3.0, 0.0]];
    for i in 1..=20 {
        let a = std::f64::consts::PI * i as f64 / 20.0;
        pts.push([3.0 + 1.5 * a.sin(), 1.5 - 1.5 * a.cos()]);
    }
    pts.push([0.0, 3.0]);
    let mut path = ProfiledPath::new(&pts, SpeedLimits::paper())
        .unwrap()
        .with_stop(2.0, 0.5)
        .unwrap();
    let mut preview = Preview::for_ocp(&ocp);
    let mut x = [0.0, 0.0, 0.0];
    let mut dwelled = false;
    for j in 0..400 {
        let info = allocation_counter::measure(|| {
            path.fill(&model, j as f64 * 0.1, &x, 0.1, &mut preview)
                .unwrap();
        });
        assert_eq!(info.count_total, 0, "step {j}");
        dwelled |= path.is_dwelling();
        let next = preview.state(1);
        x = [next[0], next[1], next[2]];
    }
    assert!(dwelled && path.is_finished());
}
