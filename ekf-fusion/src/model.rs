//! The omnidirectional motion model of robot_localization (`Ekf::predict`).
//!
//! One explicit Euler step of length `Δ` from the current state (see `docs/ekf-fusion.md`):
//!
//! ```text
//! p'  = p + R(φ,θ,ψ)·(v·Δ + ½·a·Δ²)        R = Rz(ψ)·Ry(θ)·Rx(φ), body → world
//! Θ'  = Θ + T(φ,θ)·ω·Δ                      Euler-rate kinematics
//! v'  = v + a·Δ,   ω' = ω,   a' = a
//! ```
//!
//! written as `x' = F(x, Δ)·x`, with the analytic Jacobian `J = ∂x'/∂x` used for the covariance:
//! `P' = J·P·Jᵀ + Q·Δ` (Q is a rate, per second).

use crate::state::{StateIndex as S, StateMatrix, StateVector, wrap_state_angles};

/// Entries `(i, k)` where `J − I` can be non-zero, row by row and, within a row, by column
/// (see [`jacobian`]). `F − I` is non-zero on the subset whose column is not an orientation.
#[rustfmt::skip]
pub(crate) const JACOBIAN_PATTERN: [(usize, usize); 42] = [
    // Position rows: orientation, velocity and acceleration columns.
    (0, 3), (0, 4), (0, 5), (0, 6), (0, 7), (0, 8), (0, 12), (0, 13), (0, 14),
    (1, 3), (1, 4), (1, 5), (1, 6), (1, 7), (1, 8), (1, 12), (1, 13), (1, 14),
    (2, 3), (2, 4), (2, 5), (2, 6), (2, 7), (2, 8), (2, 12), (2, 13), (2, 14),
    // Orientation rows: roll/pitch and angular-velocity columns.
    (3, 3), (3, 4), (3, 9), (3, 10), (3, 11),
    (4, 3), (4, 10), (4, 11),
    (5, 3), (5, 4), (5, 10), (5, 11),
    // Velocity rows: acceleration columns.
    (6, 12), (7, 13), (8, 14),
];

/// The rows of `J − I` that can be non-zero, each with its span `start..end` of
/// [`JACOBIAN_PATTERN`] (the pattern is sorted by row): `(row, start, end)`.
pub(crate) const JACOBIAN_ROWS: [(usize, usize, usize); 9] = jacobian_rows();

const fn jacobian_rows() -> [(usize, usize, usize); 9] {
    let mut rows = [(0, 0, 0); 9];
    let mut n = 0;
    let mut r = 0;
    while n < JACOBIAN_PATTERN.len() {
        let row = JACOBIAN_PATTERN[n].0;
        let start = n;
        while n < JACOBIAN_PATTERN.len() && JACOBIAN_PATTERN[n].0 == row {
            n += 1;
        }
        rows[r] = (row, start, n);
        r += 1;
    }
    rows
}

/// One step's linearisation in sparse form: `D = J − I` on [`JACOBIAN_PATTERN`], in its order.
/// `F − I` equals `D` on the entries whose column is not an orientation and is zero elsewhere,
/// so one set of numbers gives the step `F·x` and the covariance's `J P Jᵀ`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SparseStep {
    /// `J − I` at `JACOBIAN_PATTERN[n]`.
    pub(crate) d: [f64; 42],
}

impl SparseStep {
    /// The linearisation at `x` for a step of `dt` seconds.
    pub(crate) fn at(x: &StateVector, dt: f64) -> Self {
        let (sr, cr) = x[S::Roll as usize].sin_cos();
        let (sp, cp) = x[S::Pitch as usize].sin_cos();
        let (sy, cy) = x[S::Yaw as usize].sin_cos();
        // At pitch = ±π/2 these divide by zero and the entries become non-finite; the filter
        // then refuses the step (see [`crate::Ekf`]).
        let cpi = 1.0 / cp;
        let tp = sp * cpi;
        let v = [x[S::Vx as usize], x[S::Vy as usize], x[S::Vz as usize]];
        let a = [x[S::Ax as usize], x[S::Ay as usize], x[S::Az as usize]];
        let (vp, vy) = (x[S::Vpitch as usize], x[S::Vyaw as usize]);
        let h = 0.5 * dt * dt;
        // Body-frame velocity rotated into the world frame, R = Rz(yaw)·Ry(pitch)·Rx(roll).
        let r = [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ];
        // ∂p'/∂angle = (∂R/∂angle)·u, u = v·Δ + ½·a·Δ² (the body-frame displacement); each row
        // below is one row of ∂R/∂angle.
        let u = [0, 1, 2].map(|k| v[k] * dt + a[k] * h);
        let dot = |c: [f64; 3]| c[0] * u[0] + c[1] * u[1] + c[2] * u[2];
        let dr_droll = [
            [0.0, cy * sp * cr + sy * sr, -cy * sp * sr + sy * cr],
            [0.0, sy * sp * cr - cy * sr, -sy * sp * sr - cy * cr],
            [0.0, cp * cr, -cp * sr],
        ];
        let dr_dpitch = [
            [-cy * sp, cy * cp * sr, cy * cp * cr],
            [-sy * sp, sy * cp * sr, sy * cp * cr],
            [-cp, -sp * sr, -sp * cr],
        ];
        let dr_dyaw = [
            [-sy * cp, -sy * sp * sr - cy * cr, -sy * sp * cr + cy * sr],
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [0.0, 0.0, 0.0],
        ];
        let mut d = [0.0; 42];
        for row in 0..3 {
            let e = &mut d[9 * row..9 * row + 9];
            e[0] = dot(dr_droll[row]);
            e[1] = dot(dr_dpitch[row]);
            e[2] = dot(dr_dyaw[row]);
            for col in 0..3 {
                e[3 + col] = r[row][col] * dt;
                e[6 + col] = 0.5 * r[row][col] * dt * dt;
            }
        }
        // Euler-rate kinematics Θ̇ = T(φ, θ)·ω, and its derivatives in roll and pitch.
        d[27..42].copy_from_slice(&[
            // Roll row: (3,3) (3,4) (3,9) (3,10) (3,11).
            (cr * tp * vp - sr * tp * vy) * dt,
            (cpi * cpi * sr * vp + cpi * cpi * cr * vy) * dt,
            dt,
            sr * tp * dt,
            cr * tp * dt,
            // Pitch row: (4,3) (4,10) (4,11).
            (-sr * vp - cr * vy) * dt,
            cr * dt,
            -sr * dt,
            // Yaw row: (5,3) (5,4) (5,10) (5,11).
            (cr * cpi * vp - sr * cpi * vy) * dt,
            (sr * tp * cpi * vp + cr * tp * cpi * vy) * dt,
            sr * cpi * dt,
            cr * cpi * dt,
            // Constant linear acceleration: (6,12) (7,13) (8,14).
            dt,
            dt,
            dt,
        ]);
        Self { d }
    }

    /// `F·x` (angles not wrapped), summed in the dense product's order.
    pub(crate) fn transition_times(&self, x: &StateVector) -> StateVector {
        let mut y = *x;
        // One accumulator per row (in a register), over the row's constant span of the pattern.
        macro_rules! rows {
            ($($r:literal)*) => {
                $(y[$r] = self.row_times::<{ JACOBIAN_ROWS[$r].1 }, { JACOBIAN_ROWS[$r].2 }>(
                    x[$r], x,
                );)*
            };
        }
        rows!(0 1 2 3 4 5 6 7 8);
        y
    }

    /// `base + Σ (F − I)[i, k]·x[k]` over the pattern's entries `S..E` (one row `i`).
    #[inline(always)]
    fn row_times<const S: usize, const E: usize>(&self, base: f64, x: &StateVector) -> f64 {
        let mut acc = base;
        for (&(_, k), &d) in JACOBIAN_PATTERN[S..E].iter().zip(&self.d[S..E]) {
            if !is_orientation(k) {
                acc += d * x[k];
            }
        }
        acc
    }

    /// The largest `|J − I|` entry.
    pub(crate) fn max_abs(&self) -> f64 {
        // A comparison (one `maxsd`) instead of `f64::max`, whose NaN handling costs three more
        // instructions per entry; both skip a NaN entry, which makes the step's covariance NaN,
        // and the result check refuses that.
        self.d
            .iter()
            .fold(0.0, |m, v| if v.abs() > m { v.abs() } else { m })
    }

    /// `I` plus this step's entries where `keep(column)`.
    fn dense(&self, keep: impl Fn(usize) -> bool) -> StateMatrix {
        let mut m = StateMatrix::identity();
        for (&(i, k), &d) in JACOBIAN_PATTERN.iter().zip(&self.d) {
            if keep(k) {
                m[(i, k)] += d;
            }
        }
        m
    }
}

fn is_orientation(column: usize) -> bool {
    (S::Roll as usize..=S::Yaw as usize).contains(&column)
}

/// The transition matrix `F(x, Δ)` such that one step is `x' = F·x` (angles wrapped after).
///
/// At pitch = ±π/2 the Euler-rate terms divide by `cos(pitch) = 0` and the entries become
/// non-finite; the filter then refuses the step (see [`crate::Ekf`]).
pub fn transition(x: &StateVector, dt: f64) -> StateMatrix {
    SparseStep::at(x, dt).dense(|k| !is_orientation(k))
}

/// The Jacobian `J = ∂(F(x)·x)/∂x`: `F` plus the derivatives of the rotation terms with respect
/// to roll, pitch and yaw.
pub fn jacobian(x: &StateVector, dt: f64) -> StateMatrix {
    SparseStep::at(x, dt).dense(|_| true)
}

/// Both `F(x, Δ)` and its Jacobian `J`, computed together.
pub fn linearize(x: &StateVector, dt: f64) -> (StateMatrix, StateMatrix) {
    let step = SparseStep::at(x, dt);
    (step.dense(|k| !is_orientation(k)), step.dense(|_| true))
}

/// One step of the motion model, `x' = F(x, Δ)·x` with angles wrapped.
pub fn propagate(x: &StateVector, dt: f64) -> StateVector {
    let mut next = SparseStep::at(x, dt).transition_times(x);
    wrap_state_angles(&mut next);
    next
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sparse step equals the dense product `F·x`, and the dense `F` and `J` carry the
    /// sparse entries: `F` the non-orientation columns, `J` all of them.
    #[test]
    fn sparse_step_matches_dense_matrices() {
        let x = StateVector::from_column_slice(&[
            1.0, -2.0, 0.5, 0.3, -0.4, 1.2, 1.5, -0.3, 0.2, 0.1, -0.2, 0.3, 0.4, -0.5, 0.6,
        ]);
        let step = SparseStep::at(&x, 0.1);
        let (f, j) = linearize(&x, 0.1);
        assert!((step.transition_times(&x) - f * x).abs().max() < 1e-15);
        for (n, &(r, c)) in JACOBIAN_PATTERN.iter().enumerate() {
            let identity = if r == c { 1.0 } else { 0.0 };
            assert_eq!(j[(r, c)], identity + step.d[n]);
            let in_f = if (3..6).contains(&c) {
                identity
            } else {
                identity + step.d[n]
            };
            assert_eq!(f[(r, c)], in_f);
        }
    }

    /// The Jacobian against central differences of `F(x)·x`, at a generic state.
    #[test]
    fn jacobian_matches_finite_differences() {
        let x = StateVector::from_column_slice(&[
            1.0, -2.0, 0.5, 0.3, -0.4, 1.2, 1.5, -0.3, 0.2, 0.1, -0.2, 0.3, 0.4, -0.5, 0.6,
        ]);
        let dt = 0.1;
        let j = jacobian(&x, dt);
        let f = |x: &StateVector| transition(x, dt) * x;
        for col in 0..15 {
            let h = 1e-6;
            let mut xp = x;
            let mut xm = x;
            xp[col] += h;
            xm[col] -= h;
            let d = (f(&xp) - f(&xm)) / (2.0 * h);
            for row in 0..15 {
                assert!(
                    (d[row] - j[(row, col)]).abs() < 1e-8,
                    "J[{row},{col}] = {} vs {}",
                    j[(row, col)],
                    d[row]
                );
            }
        }
    }
}
