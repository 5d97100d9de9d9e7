//! Trajectory evaluation against closed forms and against `evo` on real data.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod real_data;

use msckf::eval::{Align, EvalError, Trajectory, ape, associate, rpe, umeyama};
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// A wiggly 3-D path, one pose every 0.1 s.
fn path(n: usize) -> Trajectory {
    let t: Vec<f64> = (0..n).map(|k| k as f64 * 0.1).collect();
    let poses = t
        .iter()
        .map(|&s| {
            Isometry3::from_parts(
                Translation3::new(2.0 * s.cos(), s.sin() * 3.0, 0.3 * s),
                UnitQuaternion::from_euler_angles(0.1 * s.sin(), 0.05 * s, 0.7 * s),
            )
        })
        .collect();
    Trajectory::new(t, poses).expect("trajectory")
}

fn transformed(t: &Trajectory, g: &Isometry3<f64>, scale: f64) -> Trajectory {
    let poses = t
        .poses()
        .iter()
        .map(|p| {
            let q = g * p;
            Isometry3::from_parts(Translation3::from(q.translation.vector * scale), q.rotation)
        })
        .collect();
    Trajectory::new(t.timestamps().to_vec(), poses).expect("trajectory")
}

#[test]
fn umeyama_recovers_a_known_similarity() {
    let src: Vec<Vector3<f64>> = path(50)
        .poses()
        .iter()
        .map(|p| p.translation.vector)
        .collect();
    let r = Rotation3::from_euler_angles(0.3, -1.1, 2.0);
    let t = Vector3::new(4.0, -1.0, 0.5);
    for (scale, with_scale) in [(1.0, false), (2.5, true), (0.3, true)] {
        let dst: Vec<_> = src.iter().map(|p| scale * (r * p) + t).collect();
        let a = umeyama(&src, &dst, with_scale).expect("alignment");
        assert!((a.rotation.matrix() - r.matrix()).norm() < 1e-9);
        assert!((a.translation - t).norm() < 1e-9);
        assert!((a.scale - scale).abs() < 1e-9);
        assert!(a.rmse(&src, &dst) < 1e-9);
        // Against the identity the RMSE is the RMS distance between the two sets.
        let rms = (src
            .iter()
            .zip(&dst)
            .map(|(s, d)| (d - s).norm_squared())
            .sum::<f64>()
            / src.len() as f64)
            .sqrt();
        assert!((msckf::eval::Alignment::identity().rmse(&src, &dst) - rms).abs() < 1e-12);
    }
    // A reflection is never returned: mirrored data gives a proper rotation.
    let mirrored: Vec<_> = src.iter().map(|p| Vector3::new(-p.x, p.y, p.z)).collect();
    let a = umeyama(&src, &mirrored, false).expect("alignment");
    assert!((a.rotation.matrix().determinant() - 1.0).abs() < 1e-9);
    assert!(matches!(
        umeyama(&src[..2], &src[..2], false),
        Err(EvalError::TooFewPairs { .. })
    ));
    let same = vec![Vector3::new(1.0, 2.0, 3.0); 5];
    assert!(matches!(
        umeyama(&same, &same, false),
        Err(EvalError::Degenerate(_))
    ));
}

#[test]
fn ape_and_rpe_of_transformed_copies() {
    let reference = path(80);
    let g = Isometry3::from_parts(
        Translation3::new(1.0, 2.0, -3.0),
        UnitQuaternion::from_euler_angles(0.2, 0.1, -0.7),
    );
    let moved = transformed(&reference, &g, 1.0);
    assert!(ape(&reference, &moved, Align::Se3, 0.01).expect("ape").rmse < 1e-9);
    assert!(
        ape(&reference, &moved, Align::None, 0.01)
            .expect("ape")
            .rmse
            > 1.0
    );
    // Relative motion is invariant to a global transform.
    let r = rpe(&reference, &moved, 5, 0.01).expect("rpe");
    assert!(r.translation_rmse < 1e-9 && r.rotation_rmse < 1e-9);
    // Sim(3) removes a scale that SE(3) cannot.
    let scaled = transformed(&reference, &g, 1.7);
    let se3 = ape(&reference, &scaled, Align::Se3, 0.01).expect("ape");
    let sim3 = ape(&reference, &scaled, Align::Sim3, 0.01).expect("ape");
    assert!(se3.rmse > 0.1 && sim3.rmse < 1e-9);
    assert!((sim3.alignment.scale - 1.0 / 1.7).abs() < 1e-9);
    // A constant 5 cm offset along x after alignment-free comparison: RMSE exactly 0.05.
    let offset = transformed(&reference, &Isometry3::translation(0.05, 0.0, 0.0), 1.0);
    let a = ape(&reference, &offset, Align::None, 0.01).expect("ape");
    assert!((a.rmse - 0.05).abs() < 1e-12 && (a.median - 0.05).abs() < 1e-12);
}

#[test]
fn association_and_parsing_follow_evo() {
    let r = Trajectory::from_tum_str(
        "# t x y z qx qy qz qw\n0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 2 0 0 0 0 0 1\n",
    )
    .expect("tum");
    let e = Trajectory::from_tum_str(
        "0.004 0 0 0 0 0 0 1\n1.02 1 0 0 0 0 0 2\n1.995 2 0 0 0 0 0 1\n3 3 0 0 0 0 0 1\n",
    )
    .expect("tum");
    // The shorter (reference) drives; 1 vs 1.02 is beyond 10 ms.
    assert_eq!(associate(&r, &e, 0.01), [(0, 0), (2, 2)]);
    assert_eq!(associate(&r, &e, 0.05), [(0, 0), (1, 1), (2, 2)]);
    // The quaternion was normalised.
    assert!((e.poses()[1].rotation.coords.norm() - 1.0).abs() < 1e-12);
    for (bad, line) in [
        ("0 1 2\n", 1),
        ("0 0 0 0 0 0 0 1\nx 0 0 0 0 0 0 1\n", 2),
        ("0 0 0 0 0 0 0 0\n", 1),
    ] {
        match Trajectory::from_tum_str(bad) {
            Err(EvalError::Parse { line: l, .. }) => assert_eq!(l, line, "{bad:?}"),
            other => panic!("{bad:?}: {other:?}"),
        }
    }
    assert!(matches!(
        Trajectory::from_tum_str("1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n"),
        Err(EvalError::Invalid(_))
    ));
    // Round trip through TUM text.
    let p = path(10);
    let back = Trajectory::from_tum_str(&p.to_tum_string()).expect("tum");
    assert!(ape(&p, &back, Align::None, 1e-6).expect("ape").rmse < 1e-8);
}

#[test]
fn openvins_on_v1_01_gives_evos_ate() {
    let Some(dir) = real_data::shared_euroc() else {
        return;
    };
    let reference =
        Trajectory::load_tum(dir.join("groundtruth/V1_01_easy.txt")).expect("ground truth");
    let estimate =
        Trajectory::load_tum(dir.join("peers/openvins_V1_01_estimate.tum")).expect("estimate");
    let a = ape(&reference, &estimate, Align::Se3, 0.01).expect("ape");
    println!(
        "{} pairs, ATE {:.6} m, rotation {:.3} deg",
        a.pairs,
        a.rmse,
        a.rotation_rmse.to_degrees()
    );
    // evo_ape tum groundtruth/V1_01_easy.txt peers/openvins_V1_01_estimate.tum -a: 0.0521 m.
    assert!((a.rmse - 0.0521).abs() < 5e-5, "{}", a.rmse);
    assert_eq!(a.pairs, 2760);
}

/// `Conditioning` flags the alignments whose rotation the positions do not fix: on a straight
/// line, turning the estimate about the line changes neither the positions' fit nor the ATE
/// (checked independently here), so the rotation is arbitrary; a loop fixes it.
#[test]
fn degenerate_alignments_are_flagged() {
    let traj = |f: &dyn Fn(f64) -> Vector3<f64>, turn: f64| {
        let t: Vec<f64> = (0..100).map(|k| k as f64 * 0.1).collect();
        let poses = t
            .iter()
            .map(|&s| {
                let p = f(s);
                let r = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), turn);
                Isometry3::from_parts(Translation3::from(r * p), r)
            })
            .collect();
        Trajectory::new(t, poses).unwrap()
    };
    let wobble = |s: f64| 1e-3 * Vector3::new((3.1 * s).sin(), (1.7 * s).cos(), (2.3 * s).sin());
    let line = |s: f64| Vector3::new(s, 0.0, 0.0);
    let lap = |s: f64| Vector3::new(3.0 * (0.6 * s).cos(), 2.0 * (0.6 * s).sin(), 0.0);
    let still = |s: f64| wobble(s);
    let drift = |s: f64| Vector3::new(0.01 * s, -0.004 * s, 0.0);
    type Path<'a> = &'a dyn Fn(f64) -> Vector3<f64>;
    let cases: [(&str, Path, Path, bool); 3] = [
        ("static", &still, &drift, true),
        ("line", &line, &line, true),
        ("loop", &lap, &|s| lap(s) + wobble(s), false),
    ];
    for (name, reference, estimate, degenerate) in cases {
        let r = traj(reference, 0.0);
        let e = traj(estimate, 0.0);
        let a = ape(&r, &e, Align::Se3, 0.01).unwrap();
        let c = a.conditioning.unwrap();
        assert_eq!(c.is_degenerate(), degenerate, "{name}: {c:?}");
        // Independent: the estimate turned by 0.7 rad about the x axis (the line's direction).
        let turned = ape(&r, &traj(estimate, 0.7), Align::Se3, 0.01).unwrap();
        if name == "line" {
            assert!((turned.rmse - a.rmse).abs() < 1e-9);
            assert!((turned.rotation_rmse - a.rotation_rmse).abs() > 0.1);
        }
    }
    assert!(
        ape(&traj(&lap, 0.0), &traj(&lap, 0.0), Align::None, 0.01)
            .unwrap()
            .conditioning
            .is_none()
    );
}
