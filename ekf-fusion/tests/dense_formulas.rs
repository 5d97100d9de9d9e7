//! Property tests of the filter's two steps against the textbook dense formulas, on random
//! states, covariances (condition numbers up to 10⁸), time steps, process noise (diagonal, full,
//! dynamic), measured subsets and noise levels down to the variance floor: the prediction
//! equals `J P Jᵀ + Q(x)·Δ`, the correction the Joseph form `(I − KH) P (I − KH)ᵀ + K R Kᵀ`
//! (whichever form the filter uses inside), and both covariances are exactly symmetric.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use ekf_fusion::control::ControlAcceleration;
use ekf_fusion::filter::{Filter, Outcome};
use ekf_fusion::model::{jacobian, transition};
use ekf_fusion::state::{StateMask, StateMatrix, StateVector};
use ekf_fusion::{Ekf, Measurement, MeasurementKind, ProcessNoise};
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

const N: usize = 15;

/// A random symmetric positive-definite matrix `A Aᵀ + εI` with entries of scale `scale`.
fn spd(seed: &[f64], scale: f64, floor: f64) -> StateMatrix {
    let a = StateMatrix::from_fn(|i, j| seed[(i * N + j) % seed.len()] * scale);
    a * a.transpose() + StateMatrix::identity() * floor
}

fn state() -> impl Strategy<Value = StateVector> {
    proptest::collection::vec(-1.2..1.2f64, N).prop_map(StateVector::from_vec)
}

fn relative(a: &StateMatrix, b: &StateMatrix) -> f64 {
    (a - b).abs().max() / b.abs().max().max(f64::MIN_POSITIVE)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn prediction_is_j_p_jt_plus_q(
        x in state(),
        seed in proptest::collection::vec(-1.0..1.0f64, 31),
        scale in prop_oneof![Just(1e-3), Just(1.0), Just(30.0)],
        dt in 0.0..0.3f64,
        noise_kind in 0..4usize,
    ) {
        let p0 = spd(&seed, scale, 1e-6 * scale * scale);
        let base = ProcessNoise::robot_localization_default();
        let full = ProcessNoise {
            covariance: spd(&seed[3..], 0.1, 0.0) + base.covariance,
            dynamic: false,
        };
        let noise = match noise_kind {
            0 => base,
            1 => full,
            2 => ProcessNoise { dynamic: true, ..base },
            _ => ProcessNoise { dynamic: true, ..full },
        };
        let mut f = Ekf::new(x, p0, noise);
        f.predict(dt, &ControlAcceleration::NONE).unwrap();
        let j = jacobian(&x, dt);
        let want = j * p0 * j.transpose() + noise.at(&x) * dt;
        let p = f.covariance();
        prop_assert!(relative(p, &want) < 1e-12, "{}", relative(p, &want));
        prop_assert_eq!(p, &p.transpose());
        // The state by the dense product F(x)·x, angles wrapped (the filter sums F·x per row).
        let mut want_x = transition(&x, dt) * x;
        ekf_fusion::state::wrap_state_angles(&mut want_x);
        prop_assert!((f.state() - want_x).abs().max() < 1e-12);
    }

    #[test]
    fn correction_is_the_joseph_form(
        x in state(),
        seed in proptest::collection::vec(-1.0..1.0f64, 37),
        scale in prop_oneof![Just(1e-2), Just(1.0), Just(1e2)],
        floor in prop_oneof![Just(1e-8), Just(1e-4), Just(1.0)],
        noise in prop_oneof![Just(1e-9), Just(1e-6), Just(1e-3), Just(1.0), Just(1e2)],
        mask_bits in 1u32..(1 << N),
        offsets in proptest::collection::vec(-0.5..0.5f64, N),
    ) {
        let p0 = spd(&seed, scale, floor * scale * scale);
        let mut mask = StateMask::NONE;
        let idx: Vec<usize> = (0..N).filter(|i| mask_bits & (1 << i) != 0).collect();
        for &i in &idx {
            mask.set(i, true);
        }
        let z = x + StateVector::from_vec(offsets);
        let r = StateMatrix::identity() * noise;
        let m = Measurement::new(0.0, MeasurementKind::Twist, z, r, mask);
        let mut f = Ekf::new(x, p0, ProcessNoise::robot_localization_default());
        let c = f.correct(&m).unwrap();
        let fused = matches!(c.outcome, Outcome::Fused { .. });
        prop_assert!(fused, "{:?}", c.outcome);
        // Dense Joseph form with H selecting idx (angles wrapped as the filter does).
        let k = idx.len();
        let mut h = DMatrix::<f64>::zeros(k, N);
        for (a, &i) in idx.iter().enumerate() {
            h[(a, i)] = 1.0;
        }
        let p = DMatrix::from_column_slice(N, N, p0.as_slice());
        let rm = DMatrix::<f64>::identity(k, k) * noise;
        let s = &h * &p * h.transpose() + &rm;
        let gain = &p * h.transpose() * s.clone().cholesky().unwrap().inverse();
        let nu = DVector::from_iterator(
            k,
            idx.iter().map(|&i| {
                let d = z[i] - x[i];
                if (3..6).contains(&i) { ekf_fusion::state::wrap_angle(d) } else { d }
            }),
        );
        let a = DMatrix::<f64>::identity(N, N) - &gain * &h;
        let pj = &a * &p * a.transpose() + &gain * &rm * gain.transpose();
        let want = StateMatrix::from_column_slice(pj.as_slice());
        let mut xw = x + StateVector::from_column_slice((&gain * nu).as_slice());
        ekf_fusion::state::wrap_state_angles(&mut xw);
        let got = f.covariance();
        prop_assert_eq!(got, &got.transpose());
        // Entry by entry, relative to the scale of its row and column (σᵢσⱼ of the prior), so
        // a variance that shrinks by 10¹⁰ is held to its own digits too.
        for i in 0..N {
            for j in 0..N {
                let sc = (p0[(i, i)] * p0[(j, j)]).sqrt();
                prop_assert!(
                    (got[(i, j)] - want[(i, j)]).abs() <= 1e-9 * sc,
                    "P'[{},{}] = {} vs {} (scale {})", i, j, got[(i, j)], want[(i, j)], sc
                );
            }
            // Every variance to its own digits (1e-8), however far it shrank.
            let v = want[(i, i)];
            prop_assert!((got[(i, i)] - v).abs() <= 1e-8 * v.abs(),
                "variance {}: {} vs {} (prior {})", i, got[(i, i)], v, p0[(i, i)]);
        }
        prop_assert!((f.state() - xw).abs().max() < 1e-9);
    }
}
