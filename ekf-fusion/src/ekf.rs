//! The extended Kalman filter: robot_localization's `Ekf::predict` / `Ekf::correct`, with
//! fixed-size storage and no allocation.
//!
//! Correction of the `m` selected variables (`H` picks them from the state):
//!
//! ```text
//! S  = H P Hᵀ + R              (Cholesky, S = L Lᵀ)
//! Kᵀ = S⁻¹ (H P)               K = P Hᵀ S⁻¹
//! ν  = z − H x                 angles wrapped to (−π, π]
//! d² = νᵀ S⁻¹ ν                rejected when d² ≥ threshold²
//! x' = x + K ν
//! P' = (I − K H) P (I − K H)ᵀ + K R Kᵀ      Joseph form, then symmetrised
//! ```
// Index loops over the selected block read like the equations above.
#![allow(clippy::needless_range_loop)]

use crate::control::ControlAcceleration;
use crate::error::{Error, Result};
use crate::filter::{Correction, Filter, Outcome, ProcessNoise};
use crate::linalg::{
    Cholesky, axpy, columns, columns_mut, has_valid_correlations, is_positive_semidefinite,
};
use crate::measurement::Measurement;
use crate::model::{JACOBIAN_PATTERN, SparseStep};
use crate::state::{
    ANGULAR_VELOCITY, LINEAR_ACCELERATION, STATE_SIZE, StateIndex, StateMask, StateMatrix,
    StateVector, wrap_angle, wrap_state_angles,
};

const N: usize = STATE_SIZE;

/// A step `P' = A P Aᵀ + (PSD term)` is positive semi-definite in exact arithmetic; its round-off
/// is about `ε·g²·max Pᵢᵢ` with `g = 1 + 15·max|A − I|`. When that can exceed a 10⁻⁶ share of the
/// tolerance `10⁻¹⁰·max P'ᵢᵢ` of [`is_positive_semidefinite`] (ε ≈ 10⁻¹⁶), the new covariance is
/// checked with a Cholesky factorisation; otherwise it is positive semi-definite by construction.
fn round_off_suspect(gain: f64, p_before: &StateMatrix, p_after: &StateMatrix) -> bool {
    let max_diag = |p: &StateMatrix| (0..N).map(|i| p[(i, i)]).fold(0.0, f64::max);
    let g = 1.0 + 15.0 * gain;
    // NaN compares false: treated as suspect.
    let safe = g * g * max_diag(p_before) <= 1e5 * max_diag(p_after);
    !safe
}

/// The 15-state extended Kalman filter.
#[derive(Debug, Clone, PartialEq)]
pub struct Ekf {
    x: StateVector,
    p: StateMatrix,
    noise: ProcessNoise,
}

impl Ekf {
    /// A filter at `state` with covariance `covariance` and the given process noise.
    pub fn new(state: StateVector, covariance: StateMatrix, noise: ProcessNoise) -> Self {
        Self {
            x: state,
            p: covariance,
            noise,
        }
    }

    /// The process noise in use.
    pub fn process_noise(&self) -> &ProcessNoise {
        &self.noise
    }
}

impl Filter for Ekf {
    fn state(&self) -> &StateVector {
        &self.x
    }

    fn covariance(&self) -> &StateMatrix {
        &self.p
    }

    fn set_estimate(&mut self, state: StateVector, covariance: StateMatrix) {
        self.x = state;
        self.p = covariance;
    }

    fn predict(&mut self, dt: f64, control: &ControlAcceleration) -> Result<()> {
        if !dt.is_finite() {
            return Err(Error::NonFiniteTime { value: dt });
        }
        if dt < 0.0 {
            return Err(Error::NegativeTimeStep { dt });
        }
        // F, J and Q from the state at the start of the step (as robot_localization).
        let step = SparseStep::at(&self.x, dt);
        let mut x = self.x;
        for k in 0..3 {
            if control.axes[k] {
                x[LINEAR_ACCELERATION + k] = control.values[k];
            }
            if control.axes[3 + k] {
                x[ANGULAR_VELOCITY + k] += control.values[3 + k] * dt;
            }
        }
        let mut x = step.transition_times(&x);
        wrap_state_angles(&mut x);
        let mut p = sandwich(&step, &self.p);
        let add_scaled = |p: &mut StateMatrix, q: &StateMatrix| {
            for (a, b) in p.as_mut_slice().iter_mut().zip(q.as_slice()) {
                *a += dt * b;
            }
        };
        if self.noise.dynamic {
            add_scaled(&mut p, &self.noise.at(&self.x));
        } else {
            add_scaled(&mut p, &self.noise.covariance);
        }
        symmetrize(&mut p);
        check_result("prediction", &x, &p)?;
        let suspect = round_off_suspect(step.max_abs(), &self.p, &p);
        if suspect && !is_positive_semidefinite(&p, N) {
            return Err(Error::IndefiniteCovariance { step: "prediction" });
        }
        self.x = x;
        self.p = p;
        Ok(())
    }

    fn correct(&mut self, measurement: &Measurement) -> Result<Correction> {
        let s = measurement.sanitize();
        let mut report = Correction {
            outcome: Outcome::Empty,
            fused: StateMask::NONE,
            dropped_non_finite: s.dropped_non_finite,
            floored_variance: s.floored_variance,
            covariance_repaired: s.covariance_repaired,
        };
        let idx = s.selection.indices();
        let m = idx.len();
        if m == 0 {
            return Ok(report);
        }
        let p = &self.p;
        let r = &s.covariance;
        // S = H P Hᵀ + R (m×m), factorised S = L Lᵀ.
        let chol = Cholesky::of(m, |a, b| p[(idx[a], idx[b])] + r[(a, b)])
            .map_err(|k| Error::InnovationNotPositiveDefinite { index: idx[k] })?;
        // Innovation, angles wrapped.
        let mut nu = StateVector::zeros();
        for a in 0..m {
            let d = s.values[a] - self.x[idx[a]];
            nu[a] = if StateIndex::ALL[idx[a]].is_angle() {
                wrap_angle(d)
            } else {
                d
            };
        }
        let d2 = mahalanobis_squared(&chol, &nu, m);
        let threshold = measurement.mahalanobis_threshold;
        // Fail closed: a NaN distance never passes a gate. An infinite threshold is no gate.
        if threshold.is_finite() && (d2.is_nan() || d2 >= threshold * threshold) {
            report.outcome = Outcome::Gated {
                mahalanobis_squared: d2,
                threshold,
            };
            return Ok(report);
        }
        // K = P Hᵀ S⁻¹ from K L Lᵀ = G, G = P Hᵀ (the columns idx of P), by two triangular
        // solves over columns: M Lᵀ = G forward, then K L = M backward.
        let pc = columns(p);
        let mut k = [[0.0; N]; N];
        for c in 0..m {
            let mut col = pc[idx[c]];
            for b in 0..c {
                axpy(&mut col, -chol.l(c, b), &k[b]);
            }
            k[c] = col.map(|v| v * chol.inv_diag(c));
        }
        for c in (0..m).rev() {
            let mut col = k[c];
            for b in (c + 1)..m {
                axpy(&mut col, -chol.l(b, c), &k[b]);
            }
            k[c] = col.map(|v| v * chol.inv_diag(c));
        }
        // x' = x + K ν.
        let mut x = self.x;
        {
            let xs = x.as_mut_slice().as_chunks_mut::<N>().0;
            for b in 0..m {
                axpy(&mut xs[0], nu[b], &k[b]);
            }
        }
        wrap_state_angles(&mut x);
        // Joseph form: A P = P − K (H P), column c: P[:, c] − Σₐ K[:, a]·P[idx_a, c].
        let mut p_new = *p;
        let apc = columns_mut(&mut p_new);
        for (c, col) in apc.iter_mut().enumerate() {
            for a in 0..m {
                axpy(col, -pc[c][idx[a]], &k[a]);
            }
        }
        // W = K R − A P Hᵀ (m columns).
        let mut w = [[0.0; N]; N];
        for b in 0..m {
            let mut col = apc[idx[b]].map(|v| -v);
            for a in 0..m {
                axpy(&mut col, r[(a, b)], &k[a]);
            }
            w[b] = col;
        }
        // P' = A P + W Kᵀ, column c: A P[:, c] + Σ_b W[:, b]·K[c, b].
        for (c, col) in apc.iter_mut().enumerate() {
            for b in 0..m {
                axpy(col, k[b][c], &w[b]);
            }
        }
        symmetrize(&mut p_new);
        check_result("correction", &x, &p_new)?;
        let k_max = k[..m].iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
        let suspect = round_off_suspect(k_max, p, &p_new);
        if suspect && !is_positive_semidefinite(&p_new, N) {
            return Err(Error::IndefiniteCovariance { step: "correction" });
        }
        self.x = x;
        self.p = p_new;
        report.fused = s.selection.mask();
        report.outcome = Outcome::Fused {
            mahalanobis_squared: d2,
        };
        Ok(report)
    }
}

/// Largest magnitude a state component may reach (m, rad, m/s, rad/s, m/s²): anything beyond is
/// a corrupted input integrated, not an estimate.
pub const ABSURD_STATE: f64 = 1e9;

/// Largest variance a state component may reach (σ = 10⁹).
pub const ABSURD_VARIANCE: f64 = 1e18;

/// Refuses a step whose state or covariance is non-finite or absurd ([`check_sane`]) or whose
/// covariance has a negative variance or a correlation beyond ±1 ([`has_valid_correlations`]).
/// `p` is symmetric (the steps symmetrise it), so one pass over its lower triangle makes every
/// test at once; only a failure runs the two checks again to name what failed.
fn check_result(step: &'static str, x: &StateVector, p: &StateMatrix) -> Result<()> {
    let pc = columns(p);
    let mut ok = x.as_slice().iter().all(|v| v.abs() <= ABSURD_STATE);
    let mut sd = [0.0; N];
    for (j, col) in pc.iter().enumerate() {
        // NaN fails the range test.
        ok &= (0.0..=ABSURD_VARIANCE).contains(&col[j]);
        sd[j] = col[j].sqrt();
    }
    if ok {
        for (j, col) in pc.iter().enumerate() {
            // A NaN or infinite correlation fails the comparison (σᵢσⱼ ≤ 10¹⁸ is finite).
            for i in (j + 1)..N {
                ok &= col[i].abs() <= sd[i] * sd[j] * (1.0 + 1e-9);
            }
        }
    }
    if ok {
        return Ok(());
    }
    check_sane(step, x, p)?;
    if !has_valid_correlations(p) {
        return Err(Error::IndefiniteCovariance { step });
    }
    Ok(())
}

/// Refuses a step whose state or covariance is non-finite or absurd.
fn check_sane(step: &'static str, x: &StateVector, p: &StateMatrix) -> Result<()> {
    // One comparison per entry on the hot path (NaN fails it), over the contiguous storage
    // (nalgebra's element iterator handles strides and costs several times more); the error is
    // worked out after.
    let xs = x.as_slice();
    let ps = p.as_slice();
    let x_ok = xs.iter().all(|v| v.abs() <= ABSURD_STATE);
    let p_ok =
        ps.iter().all(|v| v.is_finite()) && ps.iter().step_by(N + 1).all(|v| *v <= ABSURD_VARIANCE);
    if x_ok && p_ok {
        return Ok(());
    }
    if !x.iter().all(|v| v.is_finite()) {
        return Err(Error::NonFiniteResult {
            step,
            what: "state",
        });
    }
    if !p.iter().all(|v| v.is_finite()) {
        return Err(Error::NonFiniteResult {
            step,
            what: "covariance",
        });
    }
    let (index, value) = match x.iter().position(|v| v.abs() > ABSURD_STATE) {
        Some(i) => (i, x[i]),
        None => {
            let i = (0..N).find(|&i| p[(i, i)] > ABSURD_VARIANCE).unwrap_or(0);
            (i, p[(i, i)])
        }
    };
    Err(Error::AbsurdResult { step, index, value })
}

/// `νᵀ S⁻¹ ν = ‖L⁻¹ ν‖²`, computed on `ν / max|νₐ|` and scaled back, so that no finite innovation
/// overflows inside the solve (an overflowing distance is `+∞`, never NaN).
fn mahalanobis_squared(chol: &crate::linalg::Cholesky, nu: &StateVector, m: usize) -> f64 {
    let scale = nu.as_slice()[..m]
        .iter()
        .fold(0.0f64, |a, v| a.max(v.abs()));
    if scale == 0.0 {
        return 0.0;
    }
    if !scale.is_finite() {
        return f64::NAN;
    }
    let inv = 1.0 / scale;
    let mut w = *nu;
    for v in &mut w.as_mut_slice()[..m] {
        *v *= inv;
    }
    chol.forward_substitute(&mut w);
    let unit: f64 = (0..m).map(|a| w[a] * w[a]).sum();
    // `unit` is finite: L's diagonal is at least √(variance floor), so |wₐ| stays below ~10⁵·m.
    scale * scale * unit
}

/// `J P Jᵀ` with `J = I + D`, `D` sparse, as column updates (nalgebra stores columns
/// contiguously). Returns `(J P Jᵀ)ᵀ`, equal up to round-off; the caller symmetrises.
fn sandwich(step: &SparseStep, p: &StateMatrix) -> StateMatrix {
    // Y = P Jᵀ: Y[:, i] = P[:, i] + Σₖ D[i, k]·P[:, k].
    let mut y = *p;
    column_updates(step, columns(p), columns_mut(&mut y));
    // (J Y)ᵀ = Yᵀ Jᵀ: the same column update on Z = Yᵀ.
    let z = y.transpose();
    let mut out = z;
    column_updates(step, columns(&z), columns_mut(&mut out));
    out
}

/// `out[:, i] += D[i, k]·src[:, k]` over the pattern (`out` starts as a copy of `src`).
fn column_updates(step: &SparseStep, src: &[[f64; N]], out: &mut [[f64; N]]) {
    for (&(i, k), &d) in JACOBIAN_PATTERN.iter().zip(&step.d) {
        if d != 0.0 {
            axpy(&mut out[i], d, &src[k]);
        }
    }
}

fn symmetrize(p: &mut StateMatrix) {
    for i in 0..N {
        for j in (i + 1)..N {
            let v = 0.5 * (p[(i, j)] + p[(j, i)]);
            p[(i, j)] = v;
            p[(j, i)] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measurement::MeasurementKind;

    fn filter() -> Ekf {
        Ekf::new(
            StateVector::zeros(),
            StateMatrix::identity() * 0.5,
            ProcessNoise::robot_localization_default(),
        )
    }

    /// `JACOBIAN_PATTERN` holds every entry where `J` can differ from the identity.
    #[test]
    fn jacobian_pattern_is_complete() {
        let x = StateVector::from_fn(|i, _| 0.37 * i as f64 - 1.3);
        let j = crate::model::jacobian(&x, 0.1);
        for i in 0..N {
            for k in 0..N {
                let off = j[(i, k)] - if i == k { 1.0 } else { 0.0 };
                if off != 0.0 {
                    assert!(JACOBIAN_PATTERN.contains(&(i, k)), "({i}, {k}) = {off}");
                }
            }
        }
    }

    /// The structured `J P Jᵀ` equals the dense product.
    #[test]
    fn sandwich_matches_dense() {
        let x = StateVector::from_fn(|i, _| 0.1 * i as f64 - 0.4);
        let j = crate::model::jacobian(&x, 0.05);
        let a = StateMatrix::from_fn(|i, k| ((i * 7 + k * 3) % 11) as f64 * 0.1);
        let p = a * a.transpose();
        let dense = j * p * j.transpose();
        let step = SparseStep::at(&x, 0.05);
        assert!((sandwich(&step, &p) - dense).abs().max() < 1e-12);
    }

    /// The selected-block Joseph update equals the textbook dense formulas.
    #[test]
    fn correction_matches_dense_formulas() {
        let mut f = filter();
        let a = StateMatrix::from_fn(|i, k| ((i * 5 + k * 2) % 7) as f64 * 0.05);
        let p0 = a * a.transpose() + StateMatrix::identity() * 0.1;
        let x0 = StateVector::from_fn(|i, _| 0.05 * i as f64);
        f.set_estimate(x0, p0);
        let mask = StateMask::of(&[StateIndex::Vx, StateIndex::Vyaw, StateIndex::Ax]);
        let mut z = StateVector::zeros();
        z[6] = 1.0;
        z[11] = -0.2;
        z[12] = 0.3;
        let r_full = StateMatrix::identity() * 0.01;
        let meas = Measurement::new(0.0, MeasurementKind::Twist, z, r_full, mask);
        let c = f.correct(&meas).unwrap();
        assert!(matches!(c.outcome, Outcome::Fused { .. }));
        // Dense reference.
        let idx = [6, 11, 12];
        let mut h = nalgebra::SMatrix::<f64, 3, 15>::zeros();
        for (a, &i) in idx.iter().enumerate() {
            h[(a, i)] = 1.0;
        }
        let r = nalgebra::SMatrix::<f64, 3, 3>::identity() * 0.01;
        let s = h * p0 * h.transpose() + r;
        let k = p0 * h.transpose() * s.try_inverse().unwrap();
        let nu = nalgebra::Vector3::new(z[6] - x0[6], z[11] - x0[11], z[12] - x0[12]);
        let x = x0 + k * nu;
        let g = StateMatrix::identity() - k * h;
        let p = g * p0 * g.transpose() + k * r * k.transpose();
        assert!((f.state() - x).abs().max() < 1e-12);
        assert!((f.covariance() - p).abs().max() < 1e-12);
    }

    /// The scaled distance equals the dense `νᵀ S⁻¹ ν` over 600 decades of innovation size, and
    /// is `+∞` (never NaN) where that overflows.
    #[test]
    fn mahalanobis_is_scaled() {
        let a = StateMatrix::from_fn(|i, k| ((i * 3 + k * 5) % 7) as f64 * 0.1);
        let s = a * a.transpose() + StateMatrix::identity() * 1e-3;
        let m = 4;
        let chol = Cholesky::of(m, |a, b| s[(a, b)]).unwrap();
        let s4 = s.fixed_view::<4, 4>(0, 0).into_owned();
        let s4_inv = s4.try_inverse().unwrap();
        for p in (-300..=300).step_by(25) {
            let scale = 10f64.powi(p);
            let mut nu = StateVector::zeros();
            for k in 0..m {
                nu[k] = scale * (0.3 + k as f64) * if k % 2 == 0 { 1.0 } else { -1.0 };
            }
            let got = mahalanobis_squared(&chol, &nu, m);
            // Dense reference on the unit vector, scaled back.
            let u = nalgebra::Vector4::new(nu[0], nu[1], nu[2], nu[3]) / scale;
            let want = scale * scale * (u.transpose() * s4_inv * u)[0];
            assert!(!got.is_nan(), "NaN at 10^{p}");
            if want.is_finite() {
                assert!((got - want).abs() <= 1e-9 * want, "10^{p}: {got} vs {want}");
            } else {
                assert_eq!(got, f64::INFINITY);
            }
        }
        // An innovation at the edge of f64 is gated, not let through as NaN.
        let mut f = filter();
        let mut z = StateVector::zeros();
        z[6] = 1e308;
        z[7] = -1e308;
        let mask = StateMask::of(&[StateIndex::Vx, StateIndex::Vy]);
        let mut meas = Measurement::new(
            0.0,
            MeasurementKind::Twist,
            z,
            StateMatrix::identity() * 1e-3,
            mask,
        );
        meas.mahalanobis_threshold = 5.0;
        let before = f.clone();
        let c = f.correct(&meas).unwrap();
        assert!(matches!(c.outcome, Outcome::Gated { .. }), "{c:?}");
        assert_eq!(f, before);
        // Without a gate the same measurement is refused as absurd rather than applied.
        meas.mahalanobis_threshold = f64::INFINITY;
        let err = f.correct(&meas);
        assert!(
            matches!(
                err,
                Err(Error::AbsurdResult {
                    step: "correction",
                    ..
                })
            ),
            "{err:?}"
        );
        assert_eq!(f, before);
    }

    #[test]
    fn failed_steps_leave_filter_unchanged() {
        let mut g = filter();
        let before = g.clone();
        let err = g.predict(f64::NAN, &ControlAcceleration::NONE);
        assert!(matches!(err, Err(Error::NonFiniteTime { .. })));
        assert_eq!(g, before);
        let err = g.predict(-1.0, &ControlAcceleration::NONE);
        assert!(matches!(err, Err(Error::NegativeTimeStep { .. })));
        assert_eq!(g, before);
        // Position overflow in the prediction.
        let mut x = StateVector::zeros();
        x[0] = 1.7e308;
        x[6] = 1e308;
        let mut h = Ekf::new(
            x,
            StateMatrix::identity(),
            ProcessNoise::robot_localization_default(),
        );
        let before = h.clone();
        let err = h.predict(10.0, &ControlAcceleration::NONE);
        assert!(matches!(
            err,
            Err(Error::NonFiniteResult {
                step: "prediction",
                what: "state"
            })
        ));
        assert_eq!(h, before);
        // Covariance overflow in the correction.
        let p = StateMatrix::from_element(1e308);
        let mut k = Ekf::new(
            StateVector::zeros(),
            p,
            ProcessNoise::robot_localization_default(),
        );
        let before = k.clone();
        let meas = Measurement::new(
            0.0,
            MeasurementKind::Twist,
            StateVector::zeros(),
            StateMatrix::identity(),
            StateMask::of(&[StateIndex::Vx, StateIndex::Vy, StateIndex::Vz]),
        );
        let err = k.correct(&meas);
        assert!(
            matches!(
                err,
                Err(Error::NonFiniteResult {
                    step: "correction",
                    ..
                }) | Err(Error::InnovationNotPositiveDefinite { .. })
            ),
            "{err:?}"
        );
        assert_eq!(k, before);
    }
}
