//! IMU propagation: the mean by fourth-order Runge–Kutta, the error-state transition Φ by the
//! same Runge–Kutta scheme applied to `Φ̇ = F Φ` (paper eqs. 9–12), and the discrete process
//! noise `Q_d` from the continuous densities (eq. 14).
//!
//! Continuous error dynamics with the world-frame orientation error (see [`super::state`]),
//! `â = a_m − b̂_a`:
//!
//! ```text
//! δθ̇ = −R̂ δb_g − R̂ n_g        δḃ_g = n_bg
//! δv̇ = −[R̂ â]× δθ − R̂ δb_a − R̂ n_a     δḃ_a = n_ba      δṗ = δv
//! ```

use super::state::{BA, BG, ImuState, Matrix15, POS, THETA, VEL, skew};
use crate::filter::config::ImuNoise;
use nalgebra::{Matrix3, Quaternion, SMatrix, UnitQuaternion, Vector3};

/// Bias-corrected IMU readings at the two ends of one integration interval (linearly
/// interpolated in between).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuInterval {
    /// Interval length, s (> 0).
    pub dt: f64,
    /// Angular rate at the start, rad/s (raw, biases are subtracted inside).
    pub gyro0: Vector3<f64>,
    /// Angular rate at the end, rad/s.
    pub gyro1: Vector3<f64>,
    /// Specific force at the start, m/s².
    pub accel0: Vector3<f64>,
    /// Specific force at the end, m/s².
    pub accel1: Vector3<f64>,
}

/// Blocks of Φ that are not 0, I or `dt·I`.
#[derive(Clone, Copy)]
struct PhiBlocks {
    th_bg: Matrix3<f64>,
    v_th: Matrix3<f64>,
    v_bg: Matrix3<f64>,
    v_ba: Matrix3<f64>,
    p_th: Matrix3<f64>,
    p_bg: Matrix3<f64>,
    p_ba: Matrix3<f64>,
}

impl PhiBlocks {
    fn zero() -> Self {
        let z = Matrix3::zeros();
        Self {
            th_bg: z,
            v_th: z,
            v_bg: z,
            v_ba: z,
            p_th: z,
            p_bg: z,
            p_ba: z,
        }
    }
    /// Time derivative `F(R, â) Φ` restricted to the blocks.
    fn deriv(&self, r: &Matrix3<f64>, a: &Vector3<f64>) -> Self {
        let ra = skew(&(r * a));
        Self {
            th_bg: -r,
            v_th: -ra,
            v_bg: -ra * self.th_bg,
            v_ba: -r,
            p_th: self.v_th,
            p_bg: self.v_bg,
            p_ba: self.v_ba,
        }
    }
    fn axpy(&self, h: f64, d: &Self) -> Self {
        Self {
            th_bg: self.th_bg + d.th_bg * h,
            v_th: self.v_th + d.v_th * h,
            v_bg: self.v_bg + d.v_bg * h,
            v_ba: self.v_ba + d.v_ba * h,
            p_th: self.p_th + d.p_th * h,
            p_bg: self.p_bg + d.p_bg * h,
            p_ba: self.p_ba + d.p_ba * h,
        }
    }
}

fn quat_deriv(q: &Quaternion<f64>, w: &Vector3<f64>) -> Quaternion<f64> {
    // q̇ = ½ q ⊗ (0, ω) for R_wb with body angular rate ω.
    q * Quaternion::from_parts(0.0, *w) * 0.5
}

fn rot(q: &Quaternion<f64>) -> Matrix3<f64> {
    UnitQuaternion::from_quaternion(*q)
        .to_rotation_matrix()
        .into_inner()
}

/// One RK4 step of the mean over `input` and the 15×15 error-state transition Φ of that step.
///
/// `gravity` is the world gravity vector (`(0, 0, −9.81)`).
pub fn rk4_step(
    state: &ImuState,
    gravity: &Vector3<f64>,
    input: &ImuInterval,
) -> (ImuState, Matrix15) {
    let dt = input.dt;
    let w0 = input.gyro0 - state.gyro_bias;
    let w1 = input.gyro1 - state.gyro_bias;
    let a0 = input.accel0 - state.accel_bias;
    let a1 = input.accel1 - state.accel_bias;
    let wm = (w0 + w1) * 0.5;
    let am = (a0 + a1) * 0.5;

    let q0 = *state.orientation.quaternion();
    let v0 = state.velocity;
    let p0 = state.position;

    // Stage 1.
    let r1 = rot(&q0);
    let kq1 = quat_deriv(&q0, &w0);
    let kv1 = r1 * a0 + gravity;
    let kp1 = v0;
    // Stage 2.
    let q2 = q0 + kq1 * (0.5 * dt);
    let r2 = rot(&q2);
    let kq2 = quat_deriv(&q2, &wm);
    let kv2 = r2 * am + gravity;
    let kp2 = v0 + kv1 * (0.5 * dt);
    // Stage 3.
    let q3 = q0 + kq2 * (0.5 * dt);
    let r3 = rot(&q3);
    let kq3 = quat_deriv(&q3, &wm);
    let kv3 = r3 * am + gravity;
    let kp3 = v0 + kv2 * (0.5 * dt);
    // Stage 4.
    let q4 = q0 + kq3 * dt;
    let r4 = rot(&q4);
    let kq4 = quat_deriv(&q4, &w1);
    let kv4 = r4 * a1 + gravity;
    let kp4 = v0 + kv3 * dt;

    let h6 = dt / 6.0;
    let q_new = q0 + (kq1 + kq2 * 2.0 + kq3 * 2.0 + kq4) * h6;
    let new = ImuState {
        orientation: UnitQuaternion::from_quaternion(q_new),
        gyro_bias: state.gyro_bias,
        velocity: v0 + (kv1 + kv2 * 2.0 + kv3 * 2.0 + kv4) * h6,
        accel_bias: state.accel_bias,
        position: p0 + (kp1 + kp2 * 2.0 + kp3 * 2.0 + kp4) * h6,
    };

    // The variational equation by the same RK4 stages.
    let x0 = PhiBlocks::zero();
    let d1 = x0.deriv(&r1, &a0);
    let d2 = x0.axpy(0.5 * dt, &d1).deriv(&r2, &am);
    let d3 = x0.axpy(0.5 * dt, &d2).deriv(&r3, &am);
    let d4 = x0.axpy(dt, &d3).deriv(&r4, &a1);
    let b = x0
        .axpy(h6, &d1)
        .axpy(2.0 * h6, &d2)
        .axpy(2.0 * h6, &d3)
        .axpy(h6, &d4);

    let mut phi = Matrix15::identity();
    let i3 = Matrix3::identity();
    let mut put = |r: usize, c: usize, m: &Matrix3<f64>| {
        phi.fixed_view_mut::<3, 3>(r, c).copy_from(m);
    };
    put(THETA, BG, &b.th_bg);
    put(VEL, THETA, &b.v_th);
    put(VEL, BG, &b.v_bg);
    put(VEL, BA, &b.v_ba);
    put(POS, THETA, &b.p_th);
    put(POS, BG, &b.p_bg);
    put(POS, VEL, &(i3 * dt));
    put(POS, BA, &b.p_ba);
    (new, phi)
}

/// The continuous noise `G Q_c Gᵀ` of the error state: `diag(σ_g², σ_bg², σ_a², σ_ba², 0)` per
/// axis (the rotations in `G` cancel because the densities are isotropic).
pub fn continuous_noise_diagonal(noise: &ImuNoise) -> SMatrix<f64, 15, 1> {
    let mut d = SMatrix::<f64, 15, 1>::zeros();
    for i in 0..3 {
        d[THETA + i] = noise.gyro_noise_density.powi(2);
        d[BG + i] = noise.gyro_random_walk.powi(2);
        d[VEL + i] = noise.accel_noise_density.powi(2);
        d[BA + i] = noise.accel_random_walk.powi(2);
    }
    d
}

/// Discrete process noise of one step (eq. 14 by the trapezoidal rule):
/// `Q_d = ½ Δt (Φ D Φᵀ + D)` with `D = G Q_c Gᵀ` from [`continuous_noise_diagonal`].
pub fn discrete_noise(phi: &Matrix15, d: &SMatrix<f64, 15, 1>, dt: f64) -> Matrix15 {
    let mut phi_d = *phi;
    for c in 0..15 {
        let s = d[c];
        for r in 0..15 {
            phi_d[(r, c)] *= s;
        }
    }
    let mut q = phi_d * phi.transpose();
    for i in 0..15 {
        q[(i, i)] += d[i];
    }
    q *= 0.5 * dt;
    q
}

/// Observability-constrained Φ (Hesch et al. 2014; the S-MSCKF rule, here with the world-frame
/// orientation error): change the velocity and position rows' orientation blocks minimally so
/// that Φ maps the yaw direction of the unobservable subspace at the previous first estimates
/// `(v_null, p_null)` onto the one at the new estimates `(v_new, p_new)`:
///
/// `Φ_vθ u = −[v_new − v_null]× u`, `Φ_pθ u = −[p_new − p_null − Δt v_null]× u`, `u = g/‖g‖`.
///
/// `Φ_θθ = I` already maps `u` onto itself in this formulation.
pub fn constrain_transition(
    phi: &mut Matrix15,
    gravity: &Vector3<f64>,
    dt: f64,
    v_null: &Vector3<f64>,
    p_null: &Vector3<f64>,
    v_new: &Vector3<f64>,
    p_new: &Vector3<f64>,
) {
    let n = gravity.norm();
    if n <= 0.0 {
        return;
    }
    let u = gravity / n;
    let fix =
        |a: Matrix3<f64>, w: Vector3<f64>| -> Matrix3<f64> { a - (a * u - w) * u.transpose() };
    let w1 = -(v_new - v_null).cross(&u);
    let w2 = -(p_new - p_null - v_null * dt).cross(&u);
    let a1 = phi.fixed_view::<3, 3>(VEL, THETA).into_owned();
    let a2 = phi.fixed_view::<3, 3>(POS, THETA).into_owned();
    phi.fixed_view_mut::<3, 3>(VEL, THETA)
        .copy_from(&fix(a1, w1));
    phi.fixed_view_mut::<3, 3>(POS, THETA)
        .copy_from(&fix(a2, w2));
}
