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

/// Sines and cosines of the Euler angles of a state.
#[derive(Debug, Clone, Copy)]
struct Trig {
    sr: f64,
    cr: f64,
    sp: f64,
    cp: f64,
    sy: f64,
    cy: f64,
}

impl Trig {
    fn of(x: &StateVector) -> Self {
        let (sr, cr) = x[S::Roll as usize].sin_cos();
        let (sp, cp) = x[S::Pitch as usize].sin_cos();
        let (sy, cy) = x[S::Yaw as usize].sin_cos();
        Self {
            sr,
            cr,
            sp,
            cp,
            sy,
            cy,
        }
    }
}

/// The transition matrix `F(x, Δ)` such that one step is `x' = F·x` (angles wrapped after).
///
/// At pitch = ±π/2 the Euler-rate terms divide by `cos(pitch) = 0` and the entries become
/// non-finite; the filter then refuses the step (see [`crate::Ekf`]).
pub fn transition(x: &StateVector, dt: f64) -> StateMatrix {
    let t = Trig::of(x);
    let (sr, cr, sp, cp, sy, cy) = (t.sr, t.cr, t.sp, t.cp, t.sy, t.cy);
    let cpi = 1.0 / cp;
    let tp = sp * cpi;
    let mut f = StateMatrix::identity();
    // Body-frame velocity rotated into the world frame, R = Rz(yaw)·Ry(pitch)·Rx(roll).
    let r = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ];
    for (row, r_row) in r.iter().enumerate() {
        for (col, &rc) in r_row.iter().enumerate() {
            f[(S::X as usize + row, S::Vx as usize + col)] = rc * dt;
            f[(S::X as usize + row, S::Ax as usize + col)] = 0.5 * rc * dt * dt;
        }
    }
    // Euler-rate kinematics: Θ̇ = T(φ, θ)·ω.
    f[(S::Roll as usize, S::Vroll as usize)] = dt;
    f[(S::Roll as usize, S::Vpitch as usize)] = sr * tp * dt;
    f[(S::Roll as usize, S::Vyaw as usize)] = cr * tp * dt;
    f[(S::Pitch as usize, S::Vpitch as usize)] = cr * dt;
    f[(S::Pitch as usize, S::Vyaw as usize)] = -sr * dt;
    f[(S::Yaw as usize, S::Vpitch as usize)] = sr * cpi * dt;
    f[(S::Yaw as usize, S::Vyaw as usize)] = cr * cpi * dt;
    // Constant linear acceleration.
    f[(S::Vx as usize, S::Ax as usize)] = dt;
    f[(S::Vy as usize, S::Ay as usize)] = dt;
    f[(S::Vz as usize, S::Az as usize)] = dt;
    f
}

/// The Jacobian `J = ∂(F(x)·x)/∂x`: `F` plus the derivatives of the rotation terms with respect
/// to roll, pitch and yaw.
pub fn jacobian(x: &StateVector, dt: f64) -> StateMatrix {
    linearize(x, dt).1
}

/// Both `F(x, Δ)` and its Jacobian `J`, computed together.
pub fn linearize(x: &StateVector, dt: f64) -> (StateMatrix, StateMatrix) {
    let f = transition(x, dt);
    let mut j = f;
    let t = Trig::of(x);
    let (sr, cr, sp, cp, sy, cy) = (t.sr, t.cr, t.sp, t.cp, t.sy, t.cy);
    let cpi = 1.0 / cp;
    let tp = sp * cpi;
    let v = [x[S::Vx as usize], x[S::Vy as usize], x[S::Vz as usize]];
    let a = [x[S::Ax as usize], x[S::Ay as usize], x[S::Az as usize]];
    let (vp, vy) = (x[S::Vpitch as usize], x[S::Vyaw as usize]);
    let h = 0.5 * dt * dt;
    // ∂p'/∂angle = (∂R/∂angle)·(v·Δ + ½·a·Δ²); each row below is one row of ∂R/∂angle.
    let dot = |c: [f64; 3]| {
        (c[0] * v[0] + c[1] * v[1] + c[2] * v[2]) * dt
            + (c[0] * a[0] + c[1] * a[1] + c[2] * a[2]) * h
    };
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
    for row in 0..3 {
        j[(S::X as usize + row, S::Roll as usize)] = dot(dr_droll[row]);
        j[(S::X as usize + row, S::Pitch as usize)] = dot(dr_dpitch[row]);
        j[(S::X as usize + row, S::Yaw as usize)] = dot(dr_dyaw[row]);
    }
    // ∂Θ'/∂(roll, pitch) of the Euler-rate terms.
    j[(S::Roll as usize, S::Roll as usize)] = 1.0 + (cr * tp * vp - sr * tp * vy) * dt;
    j[(S::Roll as usize, S::Pitch as usize)] = (cpi * cpi * sr * vp + cpi * cpi * cr * vy) * dt;
    j[(S::Pitch as usize, S::Roll as usize)] = (-sr * vp - cr * vy) * dt;
    j[(S::Yaw as usize, S::Roll as usize)] = (cr * cpi * vp - sr * cpi * vy) * dt;
    j[(S::Yaw as usize, S::Pitch as usize)] = (sr * tp * cpi * vp + cr * tp * cpi * vy) * dt;
    (f, j)
}

/// One step of the motion model, `x' = F(x, Δ)·x` with angles wrapped.
pub fn propagate(x: &StateVector, dt: f64) -> StateVector {
    let mut next = transition(x, dt) * x;
    wrap_state_angles(&mut next);
    next
}

#[cfg(test)]
mod tests {
    use super::*;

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
