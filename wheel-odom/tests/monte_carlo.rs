//! The propagated covariance against a Monte Carlo simulation of the error model.
//!
//! The test perturbs every step's wheel distances with Gaussian noise of the variance the error
//! model prescribes (computed here from its formula, `k|d| + ε²(2D + |d|)|d|`), integrates each
//! perturbed run with its own implementation of the paper's arc equations (29)–(31) — eq. (30)
//! corrected, straight steps handled separately — and compares the scatter of the end poses
//! with the covariance the odometer reports for the noise-free ticks.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{TICK, TRACK, drive, odometer};
use nalgebra::{Matrix3, Vector3};

/// xorshift64* and Box–Muller: a small deterministic Gaussian source.
struct Gaussian(u64);

impl Gaussian {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let bits = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11;
        (bits as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn sample(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (2.0 * core::f64::consts::PI * u2).cos()
    }
}

/// One step of eqs. (26)–(31), with eq. (30)'s sign corrected.
fn arc_step(p: Vector3<f64>, dl: f64, dr: f64) -> Vector3<f64> {
    let dpsi = (dr - dl) / TRACK;
    if dpsi.abs() < 1e-12 {
        let ds = (dl + dr) / 2.0;
        return Vector3::new(p.x + ds * p.z.cos(), p.y + ds * p.z.sin(), p.z);
    }
    let rc = TRACK / 2.0 * (dr + dl) / (dr - dl);
    let (s, c) = p.z.sin_cos();
    Vector3::new(
        p.x + rc * (c * dpsi.sin() - s * (1.0 - dpsi.cos())),
        p.y + rc * (s * dpsi.sin() + c * (1.0 - dpsi.cos())),
        p.z + dpsi,
    )
}

#[test]
fn propagated_covariance_matches_the_scatter_of_simulated_runs() {
    // A 20 m drive: straight, left curve, right curve, turn on the spot, straight.
    let mut path = Vec::new();
    path.extend(std::iter::repeat_n((4, 4), 60));
    path.extend(std::iter::repeat_n((3, 5), 60));
    path.extend(std::iter::repeat_n((5, 2), 50));
    path.extend(std::iter::repeat_n((-2, 2), 20));
    path.extend(std::iter::repeat_n((4, 4), 60));

    let mut odom = odometer();
    drive(&mut odom, &path);
    let reported = odom.covariance();
    let model = odom.config().error_model;
    let (k, eps) = (model.left_variance_per_metre(), model.left_scale_std());
    assert_eq!(k, model.right_variance_per_metre());
    assert_eq!(eps, model.right_scale_std());

    let runs = 4000;
    let mut rng = Gaussian(0x9E37_79B9_7F4A_7C15);
    let mut ends = Vec::with_capacity(runs);
    for _ in 0..runs {
        let (mut p, mut rolled_l, mut rolled_r) = (Vector3::zeros(), 0.0, 0.0);
        for &(nl, nr) in &path {
            let (dl, dr) = (nl as f64 * TICK, nr as f64 * TICK);
            let var =
                |d: f64, rolled: f64| k * d.abs() + eps * eps * (2.0 * rolled + d.abs()) * d.abs();
            let noisy_l = dl + var(dl, rolled_l).sqrt() * rng.sample();
            let noisy_r = dr + var(dr, rolled_r).sqrt() * rng.sample();
            rolled_l += dl.abs();
            rolled_r += dr.abs();
            p = arc_step(p, noisy_l, noisy_r);
        }
        ends.push(p);
    }
    let mean = ends.iter().fold(Vector3::zeros(), |a, e| a + e) / runs as f64;
    let scatter = ends.iter().fold(Matrix3::zeros(), |a, e| {
        a + (e - mean) * (e - mean).transpose()
    }) / (runs - 1) as f64;

    // The noise-free end pose is the mean of the runs (to first order).
    let nominal = odom.state();
    for i in 0..3 {
        let sd = scatter[(i, i)].sqrt();
        assert!((mean[i] - nominal[i]).abs() < 4.0 * sd / (runs as f64).sqrt() + 0.02 * sd);
    }
    // Variances within 10 % (their sampling error is √(2/4000) ≈ 2.2 %), correlations within 0.05.
    for i in 0..3 {
        let ratio = reported[(i, i)] / scatter[(i, i)];
        assert!(
            (ratio - 1.0).abs() < 0.1,
            "variance {i}: reported/simulated = {ratio}"
        );
        for j in 0..i {
            let rho = |m: &Matrix3<f64>| m[(i, j)] / (m[(i, i)] * m[(j, j)]).sqrt();
            let (a, b) = (rho(&reported), rho(&scatter));
            assert!((a - b).abs() < 0.05, "correlation ({i},{j}): {a} vs {b}");
        }
    }
}
