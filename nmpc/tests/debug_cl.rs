use nmpc::reference::{CurveReference, PaperTrajectoryA, Reference};
use nmpc::*;
#[test]
fn dbg() {
    let ocp = paper_preset();
    let model = *ocp.model();
    let curve = PaperTrajectoryA::new(0.8).unwrap();
    let mut r = CurveReference::time_indexed(curve).with_input_reference(&[0.0, 0.0]);
    let mut s1 = RiccatiSqp::new(&ocp).unwrap();
    let mut s2 = ClarabelSqp::new(&ocp).unwrap();
    let s0 = nmpc::reference::Curve::sample(&curve, 0.0);
    let mut x = [s0.x, s0.y, s0.psi];
    let mut up = [0.0, 0.0];
    let mut pv = Preview::for_ocp(&ocp);
    let mut t1 = Trajectory::for_ocp(&ocp);
    let mut t2 = Trajectory::for_ocp(&ocp);
    let mut worst = 0.0_f64;
    let mut tot = 0;
    let mut bad = 0;
    let steps: usize = std::env::var("STEPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(600);
    for j in 0..steps {
        r.fill(&model, j as f64 * 0.1, &x, 0.1, &mut pv).unwrap();
        if j == 0 {
            t1 = Trajectory::from_reference(&x, &pv, &[0.5, 0.0]);
            t2 = t1.clone();
        }
        let a = s1
            .solve(&ocp, &x, &up, &pv, &mut t1, &SolveOptions::default())
            .unwrap();
        let b = s2
            .solve(&ocp, &x, &up, &pv, &mut t2, &SolveOptions::default())
            .unwrap();
        if a.status != SolveStatus::Converged {
            bad += 1;
        }
        worst = worst.max((a.cost - b.cost).abs() / b.cost.abs().max(1e-12));
        tot += a.qp_iterations;
        let u = [t2.input(0)[0], t2.input(0)[1]];
        let mut n = [0.0; 3];
        model.step(&x, &u, 0.1, &mut n);
        x = n;
        up = u;
        t1.shift(&ocp);
        t2.shift(&ocp);
    }
    eprintln!("RESULT bad {bad} worst rel cost diff {worst:.3e} total ipm iterations {tot}");
}
