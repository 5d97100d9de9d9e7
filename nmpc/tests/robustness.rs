//! Property tests: random states, references, weights and bounds never make the controller
//! panic, and its commands are always finite and inside the input box and rate limits. Bad
//! inputs give errors and leave the controller usable.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nmpc::ControllerSetup;
use nmpc::reference::{CurveReference, PaperTrajectoryA, PolylineReference, Reference};
use nmpc::{
    Bounds, ClarabelSqp, Controller, ControllerOptions, Integrator, KinematicBicycle, Ocp,
    OcpConfig, RiccatiSqp, SoftStateBounds, SolveOptions, Solver, Weights,
};
use proptest::prelude::*;

#[derive(Debug, Clone)]
struct Case {
    wheelbase: f64,
    rk4: bool,
    horizon: usize,
    hc: usize,
    weights: [f64; 10],
    v_max: f64,
    d_max: f64,
    rate: [Option<f64>; 2],
    soft_y: Option<f64>,
    states: Vec<[f64; 3]>,
    waypoints: Vec<[f64; 2]>,
    clarabel: bool,
    rti: bool,
    time_limit_us: Option<u64>,
}

fn case() -> impl Strategy<Value = Case> {
    (
        (0.3..3.0f64, any::<bool>(), 2usize..15, 1usize..15),
        prop::array::uniform10(0.0..10.0f64),
        (0.1..3.0f64, 0.05..1.0f64),
        (
            prop::option::of(0.05..5.0f64),
            prop::option::of(0.01..2.0f64),
            prop::option::of(0.01..5.0f64),
        ),
        prop::collection::vec(prop::array::uniform3(-1e3..1e3f64), 1..6),
        prop::collection::vec(prop::array::uniform2(-50.0..50.0f64), 2..6),
        (any::<bool>(), any::<bool>(), prop::option::of(1u64..300)),
    )
        .prop_map(
            |(
                (wheelbase, rk4, horizon, hc),
                weights,
                (v_max, d_max),
                (r0, r1, soft_y),
                states,
                waypoints,
                (clarabel, rti, time_limit_us),
            )| Case {
                wheelbase,
                rk4,
                horizon,
                hc: hc.min(horizon),
                weights,
                v_max,
                d_max,
                rate: [r0, r1],
                soft_y,
                states,
                waypoints,
                clarabel,
                rti,
                time_limit_us,
            },
        )
}

fn build(c: &Case) -> Ocp<KinematicBicycle> {
    let w = &c.weights;
    let integ = if c.rk4 {
        Integrator::Rk4
    } else {
        Integrator::Euler
    };
    Ocp::new(
        KinematicBicycle::new(c.wheelbase, integ).unwrap(),
        OcpConfig {
            dt: 0.1,
            horizon: c.horizon,
            control_horizon: Some(c.hc),
            weights: Weights {
                state: vec![w[0], w[1], w[2]],
                input: vec![w[3], w[4]],
                rate: vec![w[5], w[6]],
                terminal: vec![w[7], w[8], w[9]],
            },
            bounds: Bounds {
                u_min: vec![0.0, -c.d_max],
                u_max: vec![c.v_max, c.d_max],
                rate_max: c.rate.to_vec(),
                state: c.soft_y.map(|y| SoftStateBounds {
                    lower: vec![f64::NEG_INFINITY, -y, f64::NEG_INFINITY],
                    upper: vec![f64::INFINITY, y, f64::INFINITY],
                    l1: vec![0.0, 10.0, 0.0],
                    l2: vec![0.0, 1.0, 0.0],
                }),
            },
        },
    )
    .unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn commands_are_finite_and_inside_the_bounds(c in case()) {
        let ocp = build(&c);
        let solver: Box<dyn Solver<KinematicBicycle>> = if c.clarabel {
            Box::new(ClarabelSqp::new(&ocp).unwrap())
        } else {
            Box::new(RiccatiSqp::new(&ocp).unwrap())
        };
        let reference: Box<dyn Reference<KinematicBicycle>> = match PolylineReference::new(&c.waypoints, 0.8) {
            Ok(r) => Box::new(r),
            Err(_) => Box::new(CurveReference::nearest_point(PaperTrajectoryA::new(0.8).unwrap())),
        };
        let mut solve = if c.rti { SolveOptions::rti() } else { SolveOptions::default() };
        solve.max_iter = 20;
        solve.time_limit = c.time_limit_us.map(|us| us as f64 * 1e-6);
        let mut ctrl = Controller::new(ControllerSetup { ocp, solver, reference, initial_input: vec![0.0, 0.0], options: ControllerOptions { solve } }).unwrap();
        let mut u_prev = [0.0, 0.0];
        for (j, x) in c.states.iter().enumerate() {
            let cmd = ctrl.step(x, j as f64 * 0.1).unwrap();
            let u = cmd.input();
            prop_assert!(u.iter().all(|v| v.is_finite()));
            prop_assert!(u[0] >= 0.0 && u[0] <= c.v_max, "{u:?}");
            prop_assert!(u[1] >= -c.d_max && u[1] <= c.d_max, "{u:?}");
            for i in 0..2 {
                if let Some(r) = c.rate[i] {
                    prop_assert!((u[i] - u_prev[i]).abs() <= r * 0.1 + 1e-12, "rate {i}: {u:?} after {u_prev:?}");
                }
            }
            u_prev = [u[0], u[1]];
        }
        // Bad inputs are errors and do not corrupt the controller.
        prop_assert!(ctrl.step(&[f64::NAN, 0.0, 0.0], 100.0).is_err());
        prop_assert!(ctrl.step(&[0.0, 0.0], 100.0).is_err());
        prop_assert!(ctrl.step(&c.states[0], -1.0).is_err());
        prop_assert!(ctrl.step(&c.states[0], f64::INFINITY).is_err());
        let cmd = ctrl.step(&c.states[0], 100.0).unwrap();
        prop_assert!(cmd.input().iter().all(|v| v.is_finite()));
    }
}

#[test]
fn a_failing_solver_falls_back_then_stops() {
    // A solver that always fails: the controller must use the shifted plan of the last good
    // solve, then bring the speed to zero at the rate limits.
    struct Failing(RiccatiSqp, usize);
    impl Solver<KinematicBicycle> for Failing {
        fn name(&self) -> &'static str {
            "failing"
        }
        fn solve(
            &mut self,
            ocp: &Ocp<KinematicBicycle>,
            x0: &[f64],
            u_prev: &[f64],
            preview: &nmpc::Preview,
            traj: &mut nmpc::Trajectory,
            options: &SolveOptions,
        ) -> Result<nmpc::SolveReport, nmpc::Error> {
            self.1 += 1;
            let mut r = self.0.solve(ocp, x0, u_prev, preview, traj, options)?;
            if self.1 > 30 {
                r.status = nmpc::SolveStatus::Failed;
                traj.state_mut(3)[0] = f64::NAN;
            }
            Ok(r)
        }
    }
    let mut base = nmpc::paper_preset().config().clone();
    base.bounds.rate_max = vec![Some(1.0), Some(0.42)];
    let ocp = Ocp::new(KinematicBicycle::paper(), base).unwrap();
    let solver = Failing(RiccatiSqp::new(&ocp).unwrap(), 0);
    let curve = PaperTrajectoryA::new(0.8).unwrap();
    let model = *ocp.model();
    let mut ctrl = Controller::new(ControllerSetup {
        ocp,
        solver: Box::new(solver),
        reference: Box::new(CurveReference::time_indexed(curve)),
        initial_input: vec![0.0, 0.0],
        options: ControllerOptions::default(),
    })
    .unwrap();
    let s0 = nmpc::reference::Curve::sample(&curve, 0.0);
    let mut x = [s0.x, s0.y, s0.psi];
    let mut statuses = Vec::new();
    let mut speeds = Vec::new();
    for j in 0..60 {
        let cmd = ctrl.step(&x, j as f64 * 0.1).unwrap();
        statuses.push(cmd.status);
        speeds.push(cmd.input()[0]);
        let mut n = [0.0; 3];
        nmpc::Model::step(&model, &x, cmd.input(), 0.1, &mut n);
        x = n;
    }
    use nmpc::CommandStatus::*;
    assert!(statuses[..30].iter().all(|s| *s == Converged));
    // N − 1 = 9 fallback steps from the shifted plan, then stopping.
    assert!(
        statuses[30..39].iter().all(|s| *s == Fallback),
        "{statuses:?}"
    );
    assert!(
        statuses[39..].iter().all(|s| *s == Stopping),
        "{statuses:?}"
    );
    // Stopping decelerates at the rate limit (1 m/s² → 0.1 m/s per step) down to zero.
    for w in speeds[39..].windows(2) {
        assert!(w[1] <= w[0] && w[0] - w[1] <= 0.1 + 1e-12);
    }
    assert_eq!(*speeds.last().unwrap(), 0.0);
}
