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
use crate::linalg::{back_substitute, cholesky, forward_substitute, is_positive_semidefinite};
use crate::measurement::Measurement;
use crate::model;
use crate::state::{
    ANGULAR_VELOCITY, LINEAR_ACCELERATION, STATE_SIZE, StateIndex, StateMask, StateMatrix,
    StateVector, wrap_angle, wrap_state_angles,
};

const N: usize = STATE_SIZE;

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
        let (f, j) = model::linearize(&self.x, dt);
        let q = self.noise.at(&self.x);
        let mut x = self.x;
        for k in 0..3 {
            if control.axes[k] {
                x[LINEAR_ACCELERATION + k] = control.values[k];
            }
            if control.axes[3 + k] {
                x[ANGULAR_VELOCITY + k] += control.values[3 + k] * dt;
            }
        }
        let mut x = f * x;
        wrap_state_angles(&mut x);
        let mut p = sandwich(&j, &self.p);
        p += q * dt;
        symmetrize(&mut p);
        if !x.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFiniteResult {
                step: "prediction",
                what: "state",
            });
        }
        if !p.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFiniteResult {
                step: "prediction",
                what: "covariance",
            });
        }
        if !is_positive_semidefinite(&p, N) {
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
        // H P (rows 0..m) and S = H P Hᵀ + R (top-left m×m).
        let mut hp = StateMatrix::zeros();
        let mut innovation_cov = StateMatrix::zeros();
        for a in 0..m {
            for c in 0..N {
                hp[(a, c)] = p[(idx[a], c)];
            }
            for b in 0..m {
                innovation_cov[(a, b)] = p[(idx[a], idx[b])] + r[(a, b)];
            }
        }
        let l = cholesky(&innovation_cov, m)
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
        // Mahalanobis gate: d² = ‖L⁻¹ ν‖².
        let mut w = nu;
        forward_substitute(&l, m, &mut w);
        let d2: f64 = (0..m).map(|a| w[a] * w[a]).sum();
        let threshold = measurement.mahalanobis_threshold;
        if d2 >= threshold * threshold {
            report.outcome = Outcome::Gated {
                mahalanobis_squared: d2,
                threshold,
            };
            return Ok(report);
        }
        // Kᵀ = S⁻¹ (H P): rows 0..m.
        let mut kt = hp;
        for c in 0..N {
            let mut col = kt.column(c).into_owned();
            forward_substitute(&l, m, &mut col);
            back_substitute(&l, m, &mut col);
            kt.set_column(c, &col);
        }
        // x' = x + K ν.
        let mut x = self.x;
        for row in 0..N {
            let mut dx = 0.0;
            for a in 0..m {
                dx += kt[(a, row)] * nu[a];
            }
            x[row] += dx;
        }
        wrap_state_angles(&mut x);
        // Joseph form: A P = P − K (H P); P' = A P + (K R − A P Hᵀ) Kᵀ.
        let mut ap = *p;
        for row in 0..N {
            for c in 0..N {
                let mut acc = 0.0;
                for a in 0..m {
                    acc += kt[(a, row)] * hp[(a, c)];
                }
                ap[(row, c)] -= acc;
            }
        }
        let mut wk = StateMatrix::zeros();
        for row in 0..N {
            for b in 0..m {
                let mut acc = -ap[(row, idx[b])];
                for a in 0..m {
                    acc += kt[(a, row)] * r[(a, b)];
                }
                wk[(row, b)] = acc;
            }
        }
        let mut p_new = ap;
        for row in 0..N {
            for c in 0..N {
                let mut acc = 0.0;
                for b in 0..m {
                    acc += wk[(row, b)] * kt[(b, c)];
                }
                p_new[(row, c)] += acc;
            }
        }
        symmetrize(&mut p_new);
        if !x.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFiniteResult {
                step: "correction",
                what: "state",
            });
        }
        if !p_new.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFiniteResult {
                step: "correction",
                what: "covariance",
            });
        }
        if !is_positive_semidefinite(&p_new, N) {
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

/// `J P Jᵀ`, using that `J − I` is sparse (about 45 non-zeros).
fn sandwich(j: &StateMatrix, p: &StateMatrix) -> StateMatrix {
    // Y = P Jᵀ = P + P Dᵀ, column by column.
    let mut y = *p;
    for i in 0..N {
        for k in 0..N {
            let d = if i == k { j[(i, k)] - 1.0 } else { j[(i, k)] };
            if d != 0.0 {
                for row in 0..N {
                    y[(row, i)] += d * p[(row, k)];
                }
            }
        }
    }
    // J Y = Y + D Y, row by row.
    let mut out = y;
    for i in 0..N {
        for k in 0..N {
            let d = if i == k { j[(i, k)] - 1.0 } else { j[(i, k)] };
            if d != 0.0 {
                for c in 0..N {
                    out[(i, c)] += d * y[(k, c)];
                }
            }
        }
    }
    out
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

    /// The structured `J P Jᵀ` equals the dense product.
    #[test]
    fn sandwich_matches_dense() {
        let x = StateVector::from_fn(|i, _| 0.1 * i as f64 - 0.4);
        let j = model::jacobian(&x, 0.05);
        let a = StateMatrix::from_fn(|i, k| ((i * 7 + k * 3) % 11) as f64 * 0.1);
        let p = a * a.transpose();
        let dense = j * p * j.transpose();
        assert!((sandwich(&j, &p) - dense).abs().max() < 1e-12);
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
