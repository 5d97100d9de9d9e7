use nmpc::reference::{Curve, CurveReference, PaperTrajectoryA, Reference};
use nmpc::*;
#[test]
fn iters() {
    let ocp = paper_preset();
    let model = *ocp.model();
    let curve = PaperTrajectoryA::new(0.8).unwrap();
    let mut reference = CurveReference::time_indexed(curve).with_input_reference(&[0.0, 0.0]);
    let mut solver = RiccatiSqp::new(&ocp).unwrap();
    let s0 = curve.sample(0.0);
    let mut x = [s0.x, s0.y, s0.psi];
    let mut u_prev = [0.0, 0.0];
    let mut preview = Preview::for_ocp(&ocp);
    let mut traj = Trajectory::for_ocp(&ocp);
    let (mut it, mut qit, mut cnt) = (0, 0, 0);
    for j in 0..600 {
        reference
            .fill(&model, j as f64 * 0.1, &x, 0.1, &mut preview)
            .unwrap();
        if j == 0 {
            traj = Trajectory::from_reference(&x, &preview, &[0.5, 0.0]);
        }
        let mut w = traj.clone();
        let r = solver
            .solve(&ocp, &x, &u_prev, &preview, &mut w, &SolveOptions::rti())
            .unwrap();
        let r2 = solver
            .solve(
                &ocp,
                &x,
                &u_prev,
                &preview,
                &mut traj,
                &SolveOptions::default(),
            )
            .unwrap();
        if j >= 100 {
            it += r2.iterations;
            qit += r.qp_iterations;
            cnt += 1;
        }
        if j == 400 {
            eprintln!(
                "j400 rti qp_it {} conv it {} qp {}",
                r.qp_iterations, r2.iterations, r2.qp_iterations
            );
        }
        let u = [traj.input(0)[0], traj.input(0)[1]];
        let mut next = [0.0; 3];
        model.step(&x, &u, 0.1, &mut next);
        x = next;
        u_prev = u;
        traj.shift(&ocp);
    }
    eprintln!(
        "avg sqp it {:.2} avg rti ipm it {:.2}",
        it as f64 / cnt as f64,
        qit as f64 / cnt as f64
    );
}
