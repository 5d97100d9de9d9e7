//! The OC-EKF's first estimates — the points at which the unobservable yaw direction is
//! evaluated — and when they move to the current estimates.
//!
//! The OC-EKF keeps each state's first estimate (the IMU's previous prediction `v_null`,
//! `p_null`; each clone's position at augmentation, `position_null`) and constrains Φ and H so
//! that the yaw direction at those points stays unobservable. Its Jacobians are then those of
//! the first estimates, not of the current ones: the lever `p_f − p_null` of a clone's `H`
//! is off by the clone's correction since it was made. In normal running the corrections are
//! millimetres; when the images return after an outage, the first updates move the whole
//! window by metres, and the constrained `H` of the clones made before them is then far from
//! the true one (a metre against a feature a few metres away: tens of per cent). On the
//! semi-real EuRoC V1_01 renders this left the attitude confidently wrong (rotation NEES
//! beyond 3σ on 37–97 % of the next 10 s) after six of twelve 10 s outage runs; moving the
//! first estimates as below, after none (`docs/benchmarks.md`, *Stale first estimates*).
//!
//! Moving every first estimate to the current estimate at once keeps the construction
//! consistent (one linearisation point per state), but changes the unobservable direction from
//! `N` to `N'`, and the filter's information along `N'` can exceed that along `N`: the change
//! would then invent yaw information, which the OC-EKF exists to prevent. So the first
//! estimates move only when both hold:
//!
//! - some first estimate is more than [`MsckfConfig::relinearize_distance`] from its estimate
//!   (the Jacobians are stale), and
//! - `N'ᵀ P⁻¹ N' ≤ (1 + g) Nᵀ P⁻¹ N` with `g` = [`MsckfConfig::relinearize_max_gain`]: the yaw
//!   information after the move is at most `g` above the one before.
//!
//! After an outage the corrections are in directions the filter knows poorly (metres of
//! position σ), so `N'` carries no more information than `N`; a correction of the heading
//! with a well-known trajectory (the case the OC-EKF is for) changes `N` in well-known
//! directions and is refused.

use super::*;

/// Relative pivot below which the factor of `P` treats a direction as dependent (a clone made
/// at the current time duplicates the IMU pose exactly until the next propagation).
const PIVOT: f64 = 1e-12;

impl Msckf {
    /// Largest distance from a position estimate (IMU or clone) to its first estimate, m.
    fn first_estimate_distance(&self) -> f64 {
        self.clones
            .iter()
            .map(|c| (c.position - c.position_null).norm())
            .fold((self.state.position - self.p_null).norm(), f64::max)
    }

    /// After an update: moves the first estimates to the current estimates when they are
    /// stale and the move adds no yaw information (module documentation). Returns whether
    /// they moved.
    pub(super) fn relinearize_if_stale(&mut self) -> bool {
        if !self.cfg.observability_constraint
            || self.first_estimate_distance() <= self.cfg.relinearize_distance
        {
            return false;
        }
        let n = self.dim;
        // The yaw direction at the first estimates (column 0) and at the estimates (column 1).
        {
            let e = Vector3::z();
            let d = &mut self.ws.dirs;
            d.view_mut((0, 0), (n, 2)).fill(0.0);
            let mut put = |col: usize, at: usize, v: &Vector3<f64>| {
                for k in 0..3 {
                    d[(at + k, col)] = v[k];
                }
            };
            for col in 0..2 {
                let (v, p) = if col == 0 {
                    (self.v_null, self.p_null)
                } else {
                    (self.state.velocity, self.state.position)
                };
                put(col, THETA, &e);
                put(col, VEL, &-v.cross(&e));
                put(col, POS, &-p.cross(&e));
                for (i, c) in self.clones.iter().enumerate() {
                    let o = self.imu_dim + CLONE_DIM * i;
                    let p = if col == 0 {
                        c.position_null
                    } else {
                        c.position
                    };
                    put(col, o, &e);
                    put(col, o + 3, &-p.cross(&e));
                }
            }
        }
        let ws = &mut self.ws;
        let [before, after] = information_along(
            &self.cov,
            n,
            &mut ws.dirs,
            &mut ws.pfac,
            &mut ws.dx,
            (&mut ws.scratch1, &mut ws.scratch2),
        );
        if !(before.is_finite() && after.is_finite())
            || after > before * (1.0 + self.cfg.relinearize_max_gain)
        {
            return false;
        }
        self.reset_first_estimates();
        true
    }

    /// Sets every first estimate to the current estimate.
    pub(super) fn reset_first_estimates(&mut self) {
        self.v_null = self.state.velocity;
        self.p_null = self.state.position;
        for c in &mut self.clones {
            c.position_null = c.position;
        }
    }
}

/// `dᵀ P⁺ d` for the first two columns `d` of `dirs` (overwritten), `P` the leading `n × n`
/// block of `cov`: the information `P` holds along each direction. `P⁺` is through the
/// Cholesky factor with dependent directions dropped ([`PIVOT`]), which is the pseudo-inverse's
/// value for directions in the range of `P` (as the yaw directions are: a clone made at the
/// current time and the IMU pose move together in both). `fac` (`n × n`), `diag` (`n`) and the
/// two scratch matrices are overwritten.
fn information_along(
    cov: &DMatrix<f64>,
    n: usize,
    dirs: &mut DMatrix<f64>,
    fac: &mut DMatrix<f64>,
    diag: &mut [f64],
    scratch: (&mut DMatrix<f64>, &mut DMatrix<f64>),
) -> [f64; 2] {
    fac.view_mut((0, 0), (n, n))
        .copy_from(&cov.view((0, 0), (n, n)));
    cholesky_lower(
        fac,
        n,
        PivotTolerance {
            absolute: 0.0,
            relative: PIVOT,
            diagonal: &mut diag[..n],
        },
        scratch.0,
        scratch.1,
    );
    let ld = dirs.nrows();
    let mut information = [0.0; 2];
    for (col, info) in information.iter_mut().enumerate() {
        let y = &mut dirs.as_mut_slice()[col * ld..col * ld + n];
        forward_substitute(fac, n, y);
        *info = dot(y, y);
    }
    information
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reproducible matrix of numbers in [-1, 1).
    fn random(rows: usize, cols: usize, seed: &mut u64) -> DMatrix<f64> {
        DMatrix::from_fn(rows, cols, |_, _| 2.0 * crate::filter::tests::lcg(seed))
    }

    /// The information along two directions equals `dᵀ P⁻¹ d` by nalgebra's inverse for a
    /// regular `P`, and `dᵀ P⁺ d` by its pseudo-inverse when the last clone duplicates the IMU
    /// pose (singular `P`, directions in its range), at covariance scales from mm to metres.
    #[test]
    fn information_equals_the_inverse_and_the_pseudo_inverse() {
        let mut seed = 7;
        let n = IMU_DIM + 2 * CLONE_DIM;
        // The pose rows the last clone copies: δθ and δp.
        let pose = [THETA, THETA + 1, THETA + 2, POS, POS + 1, POS + 2];
        for case in 0..20 {
            let singular = case % 2 == 1;
            let m = if singular { n - CLONE_DIM } else { n };
            // P = J G Gᵀ Jᵀ with scaled rows: J copies the pose rows into the last clone.
            let scale = DMatrix::from_fn(m, 1, |i, _| 10f64.powi((i % 4) as i32 - 3));
            let g = random(m, m, &mut seed) + DMatrix::identity(m, m) * 0.5;
            let base = DMatrix::from_fn(m, m, |i, j| g[(i, j)] * scale[i]);
            let mut j = DMatrix::zeros(n, m);
            for i in 0..m {
                j[(i, i)] = 1.0;
            }
            if singular {
                for (a, &src) in pose.iter().enumerate() {
                    j[(m + a, src)] = 1.0;
                }
            }
            let p = &j * &base * base.transpose() * j.transpose();
            let d = &j * random(m, 2, &mut seed);
            let expected: Vec<f64> = if singular {
                let pinv = p.clone().pseudo_inverse(1e-12).unwrap();
                (0..2)
                    .map(|c| (d.column(c).transpose() * &pinv * d.column(c))[(0, 0)])
                    .collect()
            } else {
                let inv = p.clone().try_inverse().unwrap();
                (0..2)
                    .map(|c| (d.column(c).transpose() * &inv * d.column(c))[(0, 0)])
                    .collect()
            };
            let mut dirs = d.clone();
            let mut fac = DMatrix::zeros(n, n);
            let mut diag = vec![0.0; n];
            let (mut s1, mut s2) = (DMatrix::zeros(n, 32), DMatrix::zeros(32.max(n), n));
            let got = information_along(&p, n, &mut dirs, &mut fac, &mut diag, (&mut s1, &mut s2));
            for c in 0..2 {
                let rel = (got[c] - expected[c]).abs() / expected[c];
                assert!(
                    rel < 1e-6,
                    "case {case} (singular {singular}) direction {c}: {} against {}",
                    got[c],
                    expected[c]
                );
            }
        }
    }
}
