//! Two-point RANSAC on synthetic correspondences with known motion and known outliers.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use msckf::{ImageError, RansacConfig, TwoPointRansac};
use nalgebra::{Rotation3, Vector2, Vector3};
use rand_core::SeedableRng;
use rand_distr::{Distribution, Normal, Uniform};
use rand_xoshiro::Xoshiro256PlusPlus;

const F: f64 = 460.0;

/// `(prev, cur, is_outlier)`: points 2–10 m ahead seen before and after the motion
/// `x_cur = R x_prev + t`, with 0.5 px noise; `outliers` of them displaced by 5–40 px.
fn scene(
    r: &Rotation3<f64>,
    t: Vector3<f64>,
    n: usize,
    outliers: usize,
    seed: u64,
) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>, Vec<bool>) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let (xy, z) = (
        Uniform::new(-0.6, 0.6).expect("range"),
        Uniform::new(2.0, 10.0).expect("range"),
    );
    let noise = Normal::new(0.0, 0.5 / F).expect("normal");
    let jump = Uniform::new(5.0 / F, 40.0 / F).expect("range");
    let sign = Uniform::new(0.0, 1.0).expect("range");
    let (mut prev, mut cur, mut bad) = (Vec::new(), Vec::new(), Vec::new());
    while prev.len() < n {
        let zz = z.sample(&mut rng);
        let p = Vector3::new(xy.sample(&mut rng) * zz, xy.sample(&mut rng) * zz, zz);
        let q = r * p + t;
        if q.z < 0.5 {
            continue;
        }
        let mut c = Vector2::new(q.x / q.z, q.y / q.z)
            + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng));
        let outlier = prev.len() < outliers;
        if outlier {
            let (dx, dy) = (jump.sample(&mut rng), jump.sample(&mut rng));
            let (sx, sy) = (sign.sample(&mut rng), sign.sample(&mut rng));
            let s = |v: f64, u: f64| if u < 0.5 { -v } else { v };
            c += Vector2::new(s(dx, sx), s(dy, sy));
        }
        prev.push(
            Vector2::new(p.x / p.z, p.y / p.z)
                + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng)),
        );
        cur.push(c);
        bad.push(outlier);
    }
    (prev, cur, bad)
}

fn config() -> RansacConfig {
    RansacConfig {
        threshold: 2.0 / F,
        ..RansacConfig::default()
    }
}

#[test]
fn outliers_are_found_under_translation_and_rotation() {
    let r = Rotation3::from_scaled_axis(Vector3::new(0.03, -0.08, 0.02));
    for (k, t) in [
        Vector3::new(0.2, 0.0, 0.05),
        Vector3::new(0.0, 0.05, 0.3),
        Vector3::new(-0.1, 0.1, -0.2),
    ]
    .into_iter()
    .enumerate()
    {
        let (prev, cur, bad) = scene(&r, t, 300, 60, k as u64);
        let mut ransac = TwoPointRansac::new(config()).expect("ransac");
        let mut inliers = Vec::new();
        ransac
            .classify(&prev, &cur, &r, &mut inliers)
            .expect("classify");
        let caught = bad
            .iter()
            .zip(&inliers)
            .filter(|(b, i)| **b && !**i)
            .count();
        let lost = bad
            .iter()
            .zip(&inliers)
            .filter(|(b, i)| !**b && !**i)
            .count();
        assert!(
            caught >= 57,
            "translation {t:?}: {caught} of 60 outliers caught"
        );
        assert!(lost <= 6, "translation {t:?}: {lost} of 240 inliers lost");
        // Deterministic.
        let mut again = Vec::new();
        ransac
            .classify(&prev, &cur, &r, &mut again)
            .expect("classify");
        assert_eq!(inliers, again);
    }
}

#[test]
fn standing_still_or_rotating_in_place_keeps_the_inliers() {
    for r in [
        Rotation3::identity(),
        Rotation3::from_scaled_axis(Vector3::new(0.0, 0.1, 0.05)),
    ] {
        let (prev, cur, bad) = scene(&r, Vector3::zeros(), 200, 30, 7);
        let mut ransac = TwoPointRansac::new(config()).expect("ransac");
        let mut inliers = Vec::new();
        ransac
            .classify(&prev, &cur, &r, &mut inliers)
            .expect("classify");
        for (b, i) in bad.iter().zip(&inliers) {
            assert_eq!(*b, !*i);
        }
    }
}

#[test]
fn bad_input_is_handled() {
    let mut ransac = TwoPointRansac::new(config()).expect("ransac");
    let mut inliers = Vec::new();
    let r = Rotation3::identity();
    let p = vec![Vector2::new(0.1, 0.2); 2];
    // Too few to test: kept.
    ransac.classify(&p, &p, &r, &mut inliers).expect("classify");
    assert_eq!(inliers, [true, true]);
    // NaN correspondences are outliers, the rest still classified.
    let (mut prev, mut cur, _) = scene(&r, Vector3::new(0.1, 0.0, 0.0), 50, 0, 3);
    prev[3].x = f64::NAN;
    cur[7].y = f64::INFINITY;
    ransac
        .classify(&prev, &cur, &r, &mut inliers)
        .expect("classify");
    assert!(!inliers[3] && !inliers[7]);
    assert!(inliers.iter().filter(|&&i| i).count() >= 45);
    assert!(matches!(
        ransac.classify(&prev, &cur[..3], &r, &mut inliers),
        Err(ImageError::LengthMismatch { .. })
    ));
    for bad in [
        RansacConfig {
            threshold: 0.0,
            ..config()
        },
        RansacConfig {
            confidence: 1.0,
            ..config()
        },
        RansacConfig {
            max_iterations: 0,
            ..config()
        },
    ] {
        assert!(TwoPointRansac::new(bad).is_err());
    }
}
