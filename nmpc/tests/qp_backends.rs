//! The QP back ends solve the same stage-wise QPs: the Riccati interior-point solver and the
//! condensed dual active-set solver (shapes without soft rows) against Clarabel (an independent
//! general-purpose conic solver).

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nmpc::qp::{OcpQp, QpShape, QpSolution, QpStatus, RowKind, RowSpec};
use nmpc::{
    Bounds, ClarabelQp, CondensedQp, Error, Integrator, KinematicBicycle, Ocp, OcpConfig,
    QpBackend, RiccatiQp, SoftStateBounds, Weights,
};

/// A small deterministic generator (xorshift) so the test needs no extra dependency.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.next()
    }
}

fn problem(hc: Option<usize>, soft: bool) -> Ocp<KinematicBicycle> {
    Ocp::new(
        KinematicBicycle::new(1.0, Integrator::Euler).unwrap(),
        OcpConfig {
            dt: 0.1,
            horizon: 8,
            control_horizon: hc,
            weights: Weights {
                state: vec![1.0, 2.0, 0.5],
                input: vec![0.01, 0.02],
                rate: vec![0.1, 1.0],
                terminal: vec![3.0, 3.0, 1.0],
            },
            bounds: Bounds {
                u_min: vec![0.0, -0.6],
                u_max: vec![1.0, 0.6],
                rate_max: vec![Some(2.0), Some(0.42)],
                state: soft.then(|| SoftStateBounds {
                    lower: vec![f64::NEG_INFINITY, -0.05, f64::NEG_INFINITY],
                    upper: vec![f64::INFINITY, 0.05, f64::INFINITY],
                    l1: vec![0.0, 5.0, 0.0],
                    l2: vec![0.0, 10.0, 0.0],
                }),
            },
        },
    )
    .unwrap()
}

fn random_qp(shape: &QpShape, rng: &mut Rng) -> OcpQp {
    let mut qp = OcpQp::new(shape);
    let (nx, nu) = (shape.nx, shape.nu);
    for k in 0..shape.n {
        for r in 0..nx {
            for c in 0..nx {
                qp.a[k * nx * nx + r * nx + c] =
                    if r == c { 1.0 } else { 0.0 } + rng.range(-0.1, 0.1);
            }
            for c in 0..nu {
                qp.b[k * nx * nu + r * nu + c] = rng.range(-0.2, 0.2);
            }
            qp.c[k * nx + r] = rng.range(-0.05, 0.05);
        }
    }
    for v in qp.hx.iter_mut() {
        *v = rng.range(0.5, 3.0);
    }
    for v in qp.gx.iter_mut() {
        *v = rng.range(-1.0, 1.0);
    }
    for i in 0..nu {
        qp.hu[i] = rng.range(0.01, 0.1);
        qp.hr[i] = rng.range(0.1, 2.0);
    }
    for v in qp.gu.iter_mut().chain(qp.gr.iter_mut()) {
        *v = rng.range(-0.5, 0.5);
    }
    for j in 0..shape.hc * nu {
        // Boxes that contain Δu = 0, so every QP is feasible.
        qp.u_lo[j] = -rng.range(0.02, 0.3);
        qp.u_hi[j] = rng.range(0.02, 0.3);
        qp.r_lo[j] = -rng.range(0.01, 0.1);
        qp.r_hi[j] = rng.range(0.01, 0.1);
    }
    for k in 0..=shape.n {
        for i in 0..nx {
            qp.x_lo[k * nx + i] = rng.range(-0.1, 0.0);
            qp.x_hi[k * nx + i] = rng.range(0.0, 0.1);
        }
    }
    for i in 0..nx {
        qp.l1[i] = [1.0, 5.0, 1.0][i % 3];
        qp.l2[i] = [1.0, 10.0, 1.0][i % 3];
    }
    qp
}

fn objective(shape: &QpShape, qp: &OcpQp, sol: &QpSolution) -> f64 {
    let (nx, nu) = (shape.nx, shape.nu);
    let mut f = 0.0;
    for (i, dx) in sol.dx.iter().enumerate() {
        f += 0.5 * qp.hx[i] * dx * dx + qp.gx[i] * dx;
    }
    for j in 0..shape.hc {
        for i in 0..nu {
            let u = sol.du[j * nu + i];
            let up = if j == 0 {
                0.0
            } else {
                sol.du[(j - 1) * nu + i]
            };
            let r = u - up;
            f += 0.5 * qp.hu[i] * u * u + qp.gu[j * nu + i] * u;
            f += 0.5 * qp.hr[i] * r * r + qp.gr[j * nu + i] * r;
        }
    }
    for r in &shape.rows {
        if r.is_soft() {
            let x = sol.dx[r.stage * nx + r.component];
            let v = match r.kind {
                RowKind::StateLower => qp.x_lo[r.stage * nx + r.component] - x,
                _ => x - qp.x_hi[r.stage * nx + r.component],
            }
            .max(0.0);
            f += qp.l1[r.component] * v + qp.l2[r.component] * v * v;
        }
    }
    f
}

#[test]
fn riccati_and_clarabel_agree_on_random_qps() {
    let mut rng = Rng(0x9e3779b97f4a7c15);
    for (hc, soft) in [
        (None, false),
        (Some(3), false),
        (None, true),
        (Some(5), true),
    ] {
        let ocp = problem(hc, soft);
        compare_backends(
            &QpShape::of(&ocp),
            &mut rng,
            &format!("hc {hc:?} soft {soft}"),
        );
    }
}

/// Sizes other than the shipped models' run the Riccati solver's generic (not
/// size-specialised) instance: it must agree with Clarabel too.
#[test]
fn riccati_generic_sizes_agree_with_clarabel() {
    let mut rng = Rng(0x2545f4914f6cdd1d);
    for (nx, nu, n, hc, soft) in [
        (2, 1, 7, 7, false),
        (2, 1, 9, 4, true),
        (4, 3, 6, 6, true),
        (4, 3, 8, 3, false),
    ] {
        let mut rows = Vec::new();
        for k in 0..=n {
            let row = |kind, component| RowSpec {
                kind,
                stage: k,
                component,
            };
            if k < hc {
                for i in 0..nu {
                    rows.push(row(RowKind::InputLower, i));
                    rows.push(row(RowKind::InputUpper, i));
                    rows.push(row(RowKind::RateLower, i));
                    rows.push(row(RowKind::RateUpper, i));
                }
            }
            if soft && k >= 1 {
                rows.push(row(RowKind::StateLower, 1));
                rows.push(row(RowKind::StateUpper, 1));
            }
        }
        let shape = QpShape {
            nx,
            nu,
            n,
            hc,
            rows,
        };
        compare_backends(
            &shape,
            &mut rng,
            &format!("nx {nx} nu {nu} hc {hc} soft {soft}"),
        );
    }
}

fn compare_backends(shape: &QpShape, rng: &mut Rng, case: &str) {
    let mut ric = RiccatiQp::new(shape).unwrap();
    let mut cla = ClarabelQp::new(shape).unwrap();
    let mut con = (shape.n_soft() == 0).then(|| CondensedQp::new(shape).unwrap());
    for trial in 0..10 {
        let qp = random_qp(shape, rng);
        let mut s1 = QpSolution::new(shape);
        let mut s2 = QpSolution::new(shape);
        let st1 = ric.solve(&qp, &mut s1, None);
        let st2 = cla.solve(&qp, &mut s2, None);
        assert_eq!(st2, QpStatus::Solved);
        assert_eq!(
            st1,
            QpStatus::Solved,
            "{case} trial {trial} it {}",
            s1.iterations
        );
        let (f1, f2) = (objective(shape, &qp, &s1), objective(shape, &qp, &s2));
        assert!(
            (f1 - f2).abs() <= 1e-7 * (1.0 + f2.abs()),
            "{case} trial {trial}: {f1} vs {f2}"
        );
        let dmax = s1
            .dx
            .iter()
            .chain(&s1.du)
            .zip(s2.dx.iter().chain(&s2.du))
            .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
        if dmax >= 1e-5 {
            eprintln!(
                "f1 {f1:.15} f2 {f2:.15} it {} {}",
                s1.iterations, s2.iterations
            );
            eprintln!("ric dx {:?}", &s1.dx);
            eprintln!("cla dx {:?}", &s2.dx);
        }
        assert!(dmax < 1e-5, "{case} trial {trial}: {dmax}");
        if let Some(con) = con.as_mut() {
            let mut s3 = QpSolution::new(shape);
            assert_eq!(
                con.solve(&qp, &mut s3, None),
                QpStatus::Solved,
                "{case} {trial}"
            );
            let f3 = objective(shape, &qp, &s3);
            assert!(
                (f3 - f2).abs() <= 1e-8 * (1.0 + f2.abs()),
                "{case} trial {trial}: condensed {f3} vs clarabel {f2}"
            );
            let gap = |a: &[f64], b: &[f64]| {
                a.iter()
                    .zip(b)
                    .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
            };
            let dz = gap(&s3.dx, &s2.dx).max(gap(&s3.du, &s2.du));
            assert!(
                dz < 1e-6,
                "{case} trial {trial}: condensed step off by {dz}"
            );
            let dmu = gap(&s3.mu, &s2.mu);
            assert!(
                dmu < 1e-5 * (1.0 + s2.max_multiplier),
                "{case} trial {trial}: condensed multipliers off by {dmu}"
            );
        }
    }
}

#[test]
fn the_condensed_back_end_refuses_soft_state_bounds_by_name() {
    let shape = QpShape::of(&problem(None, true));
    match CondensedQp::new(&shape) {
        Err(Error::QpSetup(why)) => assert!(why.contains("soft state bounds"), "{why}"),
        other => panic!("{other:?}"),
    }
}

/// Bad QPs given to the condensed back end directly: a non-finite gradient, and inconsistent
/// bounds (an empty box) end as `Failed`, never a panic or an endless loop, and the back end
/// then solves a good QP as before.
#[test]
fn the_condensed_back_end_fails_bad_qps_cleanly() {
    let shape = QpShape::of(&problem(None, false));
    let mut rng = Rng(0x1234_5678_9abc_def1);
    let good = random_qp(&shape, &mut rng);
    let mut con = CondensedQp::new(&shape).unwrap();
    let mut cla = ClarabelQp::new(&shape).unwrap();
    let mut sol = QpSolution::new(&shape);

    let mut nan = good.clone();
    nan.gu[3] = f64::NAN;
    assert_eq!(con.solve(&nan, &mut sol, None), QpStatus::Failed);

    let mut empty = good.clone();
    // 0.1 ≤ Δu ≤ −0.1 for input 0 at stage 2: no feasible point.
    empty.u_lo[4] = 0.1;
    empty.u_hi[4] = -0.1;
    assert_eq!(con.solve(&empty, &mut sol, None), QpStatus::Failed);

    let mut reference = QpSolution::new(&shape);
    assert_eq!(con.solve(&good, &mut sol, None), QpStatus::Solved);
    assert_eq!(cla.solve(&good, &mut reference, None), QpStatus::Solved);
    let (f1, f2) = (
        objective(&shape, &good, &sol),
        objective(&shape, &good, &reference),
    );
    assert!((f1 - f2).abs() <= 1e-8 * (1.0 + f2.abs()), "{f1} vs {f2}");
}
