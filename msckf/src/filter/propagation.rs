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
// The filter's own types and kernels, for its propagation methods below.
use super::linalg::mat;
use super::*;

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
/// `Q_d = ½ Δt (Φ D Φᵀ + D)` with `D = G Q_c Gᵀ` from [`continuous_noise_diagonal`] — the
/// filter's only `Q_d` (through `add_discrete_noise`, which [`super::Msckf`] calls on its
/// buffers for every propagation sub-step).
pub fn discrete_noise(phi: &Matrix15, d: &SMatrix<f64, 15, 1>, dt: f64) -> Matrix15 {
    let phi_t = phi.transpose();
    let mut scratch = Matrix15::zeros();
    let mut q = Matrix15::zeros();
    add_discrete_noise(
        phi.as_slice(),
        phi_t.as_slice(),
        d,
        dt,
        scratch.as_mut_slice(),
        q.as_mut_slice(),
    );
    q
}

/// `Q ← Q + Q_d` ([`discrete_noise`]) on column-major 15 × 15 slices: `Φ` and `Φᵀ` given,
/// `scratch` (225 values) receives `Φ D`, then `Q += ½ Δt (Φ D) Φᵀ` by the filter's vectorised
/// product and `½ Δt D` on the diagonal. Slices shorter than 225 values leave `Q` unchanged.
pub(crate) fn add_discrete_noise(
    phi: &[f64],
    phi_t: &[f64],
    d: &SMatrix<f64, 15, 1>,
    dt: f64,
    scratch: &mut [f64],
    q: &mut [f64],
) {
    const N: usize = 15;
    if [phi.len(), phi_t.len(), scratch.len(), q.len()]
        .iter()
        .any(|&l| l < N * N)
    {
        return;
    }
    for c in 0..N {
        for r in 0..N {
            scratch[r + c * N] = phi[r + c * N] * d[c];
        }
    }
    gemm(
        0.5 * dt,
        mat(scratch, N),
        mat(phi_t, N),
        1.0,
        (&mut *q, N),
        (N, N, N),
    );
    for i in 0..N {
        q[i + i * N] += 0.5 * dt * d[i];
    }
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

/// The filter's propagation: IMU buffering and static initialisation, then the mean by
/// [`rk4_step`] and the covariance by Φ and [`discrete_noise`] accumulated over the
/// sub-steps.
impl Msckf {
    /// Accepts one IMU sample. Samples are buffered and integrated when the next frame arrives
    /// (or on [`Msckf::propagate_buffered`]). Before initialisation, with automatic static
    /// initialisation on, the first still window initialises the filter.
    ///
    /// Gaps up to [`MsckfConfig::max_imu_gap`] are integrated with linear interpolation in
    /// steps of at most [`MsckfConfig::max_propagation_step`]; the covariance grows with the
    /// gap. Longer gaps are refused. Before initialisation there is no state to protect: a
    /// longer gap instead restarts the static-initialisation window at the new sample (the
    /// window must be contiguous).
    ///
    /// # Errors
    /// [`FilterError::NonFinite`] for NaN/inf values, [`FilterError::ImuOutOfOrder`] for a
    /// sample not after the previous one (duplicates included), [`FilterError::ImuGap`] for a
    /// sample more than `max_imu_gap` after the previous one (or after the state time when
    /// there was none since initialisation). The sample is then ignored and the state is
    /// unchanged; after an `ImuGap` every later input is refused too, until the filter is
    /// re-initialised ([`Msckf::initialize`]).
    pub fn process_imu(&mut self, sample: &ImuSample) -> Result<(), FilterError> {
        if !sample.is_finite() {
            return Err(FilterError::NonFinite { what: "IMU sample" });
        }
        if let Some(prev) = self.last_imu_time
            && sample.stamp <= prev
        {
            return Err(FilterError::ImuOutOfOrder {
                previous: prev,
                got: sample.stamp,
            });
        }
        if self.initialized && sample.stamp < self.time {
            return Err(FilterError::ImuOutOfOrder {
                previous: self.time,
                got: sample.stamp,
            });
        }
        let limit = self.cfg.max_imu_gap;
        if self.initialized {
            let previous = self.last_imu_time.unwrap_or(self.time);
            let gap = sample.stamp - previous;
            if gap > limit {
                return Err(FilterError::ImuGap {
                    what: "IMU sample",
                    previous,
                    got: sample.stamp,
                    gap,
                    limit,
                });
            }
        } else if self
            .last_imu_time
            .is_some_and(|prev| sample.stamp - prev > limit)
        {
            // Not initialised: the still window must not span the gap.
            self.imu_buf.clear();
        }
        if self.initialized && sample.stamp == self.time {
            // The reading at the state time itself: the start of the next interval.
            self.reading = Some((sample.angular_velocity, sample.linear_acceleration));
            self.last_imu_time = Some(sample.stamp);
            return Ok(());
        }
        if self.imu_buf.len() >= self.cfg.imu_buffer_capacity {
            if self.initialized {
                // Frames stopped: integrate the older half now (IMU-only propagation).
                let t = self.imu_buf[self.imu_buf.len() / 2].stamp;
                self.propagate_to(t);
            } else {
                self.imu_buf.pop_front();
            }
        }
        self.imu_buf.push_back(*sample);
        self.last_imu_time = Some(sample.stamp);
        if !self.initialized && self.cfg.static_init.automatic {
            self.try_static_init();
        }
        Ok(())
    }

    pub(super) fn try_static_init(&mut self) {
        let (Some(front), Some(back)) = (self.imu_buf.front(), self.imu_buf.back()) else {
            return;
        };
        let duration = self.cfg.static_init.duration;
        let n = self.imu_buf.len() as f64;
        let mean_dt = if n > 1.0 {
            (back.stamp - front.stamp) / (n - 1.0)
        } else {
            0.0
        };
        if back.stamp - front.stamp + mean_dt < duration {
            return;
        }
        let t0 = back.stamp - duration + 0.5 * mean_dt;
        while self.imu_buf.front().is_some_and(|s| s.stamp < t0) {
            self.imu_buf.pop_front();
        }
        let window: Vec<ImuSample> = self.imu_buf.iter().copied().collect();
        if self.initialize_static(&window).is_err() {
            // Not still yet: drop the oldest sample and wait for more.
            self.imu_buf.pop_front();
        }
    }

    /// Integrates all buffered IMU samples now, so that the state and covariance refer to the
    /// last sample's time (for a high-rate pose between frames).
    pub fn propagate_buffered(&mut self) {
        if !self.initialized {
            return;
        }
        if let Some(t) = self.imu_buf.back().map(|s| s.stamp) {
            self.propagate_to(t);
        }
    }

    /// Integrates from the state time to `t`, using buffered samples up to `t` and
    /// interpolating to `t` with the next one (or holding the last reading).
    pub(super) fn propagate_to(&mut self, t: f64) {
        while let Some(s) = self.imu_buf.front().copied() {
            if s.stamp > t {
                break;
            }
            self.imu_buf.pop_front();
            if s.stamp <= self.time {
                self.reading = Some((s.angular_velocity, s.linear_acceleration));
                continue;
            }
            let start = self.reading_or_hold();
            self.integrate(s.stamp, start, (s.angular_velocity, s.linear_acceleration));
            self.reading = Some((s.angular_velocity, s.linear_acceleration));
        }
        if t > self.time {
            let start = self.reading_or_hold();
            let end = match self.imu_buf.front() {
                Some(n) if n.stamp > self.time => {
                    let f = (t - self.time) / (n.stamp - self.time);
                    (
                        start.0 + (n.angular_velocity - start.0) * f,
                        start.1 + (n.linear_acceleration - start.1) * f,
                    )
                }
                _ => start,
            };
            self.integrate(t, start, end);
            self.reading = Some(end);
        }
        self.flush_covariance();
    }

    /// The reading at the state time, or, with no IMU data yet, the one of constant velocity.
    pub(super) fn reading_or_hold(&self) -> (Vector3<f64>, Vector3<f64>) {
        self.reading.unwrap_or_else(|| {
            (
                self.state.gyro_bias,
                self.state.orientation.inverse() * (-self.gravity) + self.state.accel_bias,
            )
        })
    }

    pub(super) fn integrate(
        &mut self,
        t_end: f64,
        start: (Vector3<f64>, Vector3<f64>),
        end: (Vector3<f64>, Vector3<f64>),
    ) {
        let total = t_end - self.time;
        if total.is_nan() || total <= 0.0 {
            return;
        }
        let steps = (total / self.cfg.max_propagation_step)
            .ceil()
            .clamp(1.0, 1e6) as usize;
        let h = total / steps as f64;
        let lerp = |f: f64| {
            (
                start.0 + (end.0 - start.0) * f,
                start.1 + (end.1 - start.1) * f,
            )
        };
        for k in 0..steps {
            let (g0, a0) = lerp(k as f64 / steps as f64);
            let (g1, a1) = lerp((k + 1) as f64 / steps as f64);
            let input = ImuInterval {
                dt: h,
                gyro0: g0,
                gyro1: g1,
                accel0: a0,
                accel1: a1,
            };
            let (new, mut phi) = rk4_step(&self.state, &self.gravity, &input);
            if !new.is_finite() {
                // Cannot happen with finite input and a finite state; keep the state.
                continue;
            }
            if self.cfg.observability_constraint {
                constrain_transition(
                    &mut phi,
                    &self.gravity,
                    h,
                    &self.v_null,
                    &self.p_null,
                    &new.velocity,
                    &new.position,
                );
            }
            self.v_null = new.velocity;
            self.p_null = new.position;
            let ws = &mut self.ws;
            ws.phi.as_mut_slice().copy_from_slice(phi.as_slice());
            transpose_into(&ws.phi, IMU_DIM, IMU_DIM, &mut ws.phi_t);
            // Φ_acc ← Φ Φ_acc; Q_acc ← Φ Q_acc Φᵀ + Q_d with Q_d from `discrete_noise` (eq. 14).
            let d15 = (IMU_DIM, IMU_DIM, IMU_DIM);
            gemm(
                1.0,
                at(&ws.phi, 0, 0),
                at(&ws.phi_acc, 0, 0),
                0.0,
                at_mut(&mut ws.t15, 0, 0),
                d15,
            );
            ws.phi_acc.copy_from(&ws.t15);
            sandwich_imu(&ws.phi, &ws.phi_t, &mut ws.q_acc, &mut ws.t15);
            add_discrete_noise(
                ws.phi.as_slice(),
                ws.phi_t.as_slice(),
                &self.noise_diag,
                h,
                ws.t15.as_mut_slice(),
                ws.q_acc.as_mut_slice(),
            );
            ws.pending = true;
            self.state = new;
            self.time += h;
        }
        self.time = t_end;
    }

    /// Applies the accumulated Φ and Q to the covariance (eqs. 13–15).
    pub(super) fn flush_covariance(&mut self) {
        if !self.ws.pending {
            return;
        }
        let ws = &mut self.ws;
        let n = self.dim;
        // P_II ← Φ P_II Φᵀ + Q.
        transpose_into(&ws.phi_acc, IMU_DIM, IMU_DIM, &mut ws.phi_t);
        sandwich_imu(&ws.phi_acc, &ws.phi_t, &mut self.cov, &mut ws.t15);
        let mut pii = self.cov.view_mut((0, 0), (IMU_DIM, IMU_DIM));
        pii += &ws.q_acc;
        // P_IO ← Φ P_IO.
        let no = n - IMU_DIM;
        if no > 0 {
            gemm(
                1.0,
                at(&ws.phi_acc, 0, 0),
                at(&self.cov, 0, IMU_DIM),
                0.0,
                at_mut(&mut ws.t15n, 0, 0),
                (IMU_DIM, no, IMU_DIM),
            );
            let ld = self.cov.nrows();
            let lt = ws.t15n.nrows();
            let t = ws.t15n.as_slice();
            let p = self.cov.as_mut_slice();
            for c in 0..no {
                for r in 0..IMU_DIM {
                    let v = t[r + c * lt];
                    p[r + (IMU_DIM + c) * ld] = v;
                    p[IMU_DIM + c + r * ld] = v;
                }
            }
        }
        symmetrize(&mut self.cov, n);
        ws.phi_acc.fill_with_identity();
        ws.q_acc.fill(0.0);
        ws.pending = false;
    }
}
