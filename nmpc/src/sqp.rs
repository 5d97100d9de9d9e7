//! The solver seam and the SQP that drives both QP back ends.
//!
//! Each SQP iteration linearises the dynamics at the current trajectory (multiple shooting: the
//! gaps `f(x̄_k, ū_k) − x̄_{k+1}` enter the QP), takes the Gauss–Newton Hessian of the
//! least-squares cost (the weights, doubled), solves the stage-wise QP of [`crate::qp`] and
//! steps. In [`SolveMode::Converged`] the step is safeguarded by a backtracking line search on
//! the ℓ1 merit `J + ν Σ‖gaps‖₁` and iterations continue until the step is below the tolerance;
//! in [`SolveMode::RealTimeIteration`] exactly one full step is taken from the (shifted)
//! previous solution.

use std::time::{Duration, Instant};

use crate::NmpcError;
use crate::error::check_vector;
use crate::model::{AdWorkspace, Model};
use crate::ocp::{Ocp, Preview, Trajectory};
use crate::qp::{OcpQp, QpBackend, QpShape, QpSolution, QpStatus};

/// How far to iterate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SolveMode {
    /// SQP iterations until the step is below the tolerance.
    #[default]
    Converged,
    /// One QP per call (real-time iteration).
    RealTimeIteration,
}

/// Options of one solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveOptions {
    /// Converged SQP or real-time iteration.
    pub mode: SolveMode,
    /// Maximum SQP iterations in converged mode.
    pub max_iter: usize,
    /// Step tolerance (∞-norm of the accepted step) and gap tolerance in converged mode.
    pub tol: f64,
    /// Wall-clock budget of the solve, if any.
    pub time_limit: Option<Duration>,
}

impl Default for SolveOptions {
    fn default() -> Self {
        Self {
            mode: SolveMode::Converged,
            max_iter: 50,
            tol: 1e-9,
            time_limit: None,
        }
    }
}

impl SolveOptions {
    /// Options for one real-time iteration per call.
    pub fn rti() -> Self {
        Self {
            mode: SolveMode::RealTimeIteration,
            ..Self::default()
        }
    }
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolveStatus {
    /// Converged to the tolerance.
    Converged,
    /// One real-time iteration was taken (its QP solved).
    RealTimeIteration,
    /// The SQP iteration limit was reached (or a QP stopped at its own limit).
    IterationLimit,
    /// The time limit was reached; the trajectory holds the last accepted iterate.
    TimeLimit,
    /// A QP failed; the trajectory holds the last accepted iterate.
    Failed,
}

impl SolveStatus {
    /// The name used by the tools (`converged`, `rti`, `iteration_limit`, `time_limit`,
    /// `failed`).
    pub fn as_str(self) -> &'static str {
        match self {
            SolveStatus::Converged => "converged",
            SolveStatus::RealTimeIteration => "rti",
            SolveStatus::IterationLimit => "iteration_limit",
            SolveStatus::TimeLimit => "time_limit",
            SolveStatus::Failed => "failed",
        }
    }
}

/// What a solve reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveReport {
    /// Outcome.
    pub status: SolveStatus,
    /// SQP iterations (QPs solved).
    pub iterations: usize,
    /// Interior-point iterations summed over the QPs.
    pub qp_iterations: usize,
    /// Wall-clock time of the solve.
    pub solve_time: Duration,
    /// Cost `J` of the returned trajectory.
    pub cost: f64,
    /// Largest shooting gap `|f(x_k, u_k) − x_{k+1}|` of the returned trajectory.
    pub max_gap: f64,
}

/// An optimal-control solver: improves `traj` (the warm start, overwritten with the solution)
/// for the problem `ocp` with measured state `x0`, last applied input `u_prev` and reference
/// `preview`.
pub trait Solver<M: Model> {
    /// Short name (`clarabel`, `riccati`).
    fn name(&self) -> &'static str;
    /// Solves; see the trait docs.
    ///
    /// # Errors
    /// [`NmpcError`] for inputs of the wrong shape or non-finite inputs; numerical trouble is a
    /// [`SolveStatus`] instead.
    fn solve(
        &mut self,
        ocp: &Ocp<M>,
        x0: &[f64],
        u_prev: &[f64],
        preview: &Preview,
        traj: &mut Trajectory,
        options: &SolveOptions,
    ) -> Result<SolveReport, NmpcError>;
}

/// Gauss–Newton SQP / RTI over a QP back end `B`.
#[derive(Debug)]
pub struct Sqp<B> {
    shape: QpShape,
    backend: B,
    qp: OcpQp,
    sol: QpSolution,
    ad: AdWorkspace,
    trial: Trajectory,
    next: Vec<f64>,
}

/// SQP with Clarabel QPs: the robust general reference.
pub type ClarabelSqp = Sqp<crate::clarabel_qp::ClarabelQp>;
/// SQP with the structure-exploiting Riccati interior-point QP solver: the fast one.
pub type RiccatiSqp = Sqp<crate::riccati::RiccatiQp>;

impl<B: QpBackend> Sqp<B> {
    /// Sets the solver up for `ocp` (all memory is allocated here).
    ///
    /// # Errors
    /// [`NmpcError::QpSetup`] if the back end rejects the structure.
    pub fn new<M: Model>(ocp: &Ocp<M>) -> Result<Self, NmpcError> {
        let shape = QpShape::of(ocp);
        let backend = B::new(&shape)?;
        Ok(Self {
            qp: OcpQp::new(&shape),
            sol: QpSolution::new(&shape),
            ad: AdWorkspace::new(ocp.nx(), ocp.nu()),
            trial: Trajectory::for_ocp(ocp),
            next: vec![0.0; ocp.nx()],
            backend,
            shape,
        })
    }

    /// The QP of the last iteration (for inspection).
    pub fn last_qp(&self) -> &OcpQp {
        &self.qp
    }

    /// The QP back end (for its settings).
    pub fn backend_mut(&mut self) -> &mut B {
        &mut self.backend
    }

    /// Fills the QP at the linearisation point `traj`.
    fn linearize<M: Model>(
        &mut self,
        ocp: &Ocp<M>,
        x0: &[f64],
        u_prev: &[f64],
        preview: &Preview,
        traj: &Trajectory,
    ) {
        let (nx, nu, n, hc) = (ocp.nx(), ocp.nu(), ocp.horizon(), ocp.control_horizon());
        let cfg = ocp.config();
        let w = &cfg.weights;
        let qp = &mut self.qp;
        for i in 0..nx {
            qp.dx0[i] = x0[i] - traj.state(0)[i];
        }
        for k in 0..n {
            ocp.model().linearize(
                traj.state(k),
                traj.input(k),
                ocp.dt(),
                &mut self.next,
                &mut qp.a[k * nx * nx..(k + 1) * nx * nx],
                &mut qp.b[k * nx * nu..(k + 1) * nx * nu],
                &mut self.ad,
            );
            let xn = traj.state(k + 1);
            for i in 0..nx {
                qp.c[k * nx + i] = self.next[i] - xn[i];
            }
        }
        for k in 0..=n {
            let e = &mut qp.gx[k * nx..(k + 1) * nx];
            ocp.state_error(traj.state(k), preview.state(k), e);
            let q = if k < n { &w.state } else { &w.terminal };
            for i in 0..nx {
                qp.hx[k * nx + i] = 2.0 * q[i];
                e[i] *= 2.0 * q[i];
            }
        }
        for i in 0..nu {
            qp.hu[i] = 2.0 * w.input[i];
            qp.hr[i] = 2.0 * w.rate[i];
        }
        let b = &cfg.bounds;
        for j in 0..hc {
            let u = traj.input(j);
            let up = if j == 0 { u_prev } else { traj.input(j - 1) };
            let ur = preview.input(j);
            for i in 0..nu {
                let ji = j * nu + i;
                let du = u[i] - up[i];
                qp.gu[ji] = 2.0 * w.input[i] * (u[i] - ur[i]);
                qp.gr[ji] = 2.0 * w.rate[i] * du;
                qp.u_lo[ji] = b.u_min[i] - u[i];
                qp.u_hi[ji] = b.u_max[i] - u[i];
                let r = ocp.rate_per_step(i).unwrap_or(f64::INFINITY);
                qp.r_lo[ji] = -r - du;
                qp.r_hi[ji] = r - du;
            }
        }
        if let Some(s) = &b.state {
            for k in 0..=n {
                let x = traj.state(k);
                for i in 0..nx {
                    qp.x_lo[k * nx + i] = s.lower[i] - x[i];
                    qp.x_hi[k * nx + i] = s.upper[i] - x[i];
                }
            }
            qp.l1.copy_from_slice(&s.l1);
            qp.l2.copy_from_slice(&s.l2);
        }
    }

    /// Shooting gaps of `traj`: (sum of |gap|, largest |gap|).
    fn gaps<M: Model>(next: &mut [f64], ocp: &Ocp<M>, traj: &Trajectory) -> (f64, f64) {
        let (mut sum, mut worst) = (0.0, 0.0_f64);
        for k in 0..ocp.horizon() {
            ocp.model()
                .step(traj.state(k), traj.input(k), ocp.dt(), next);
            for (a, b) in next.iter().zip(traj.state(k + 1)) {
                let g = (a - b).abs();
                sum += g;
                worst = worst.max(g);
            }
        }
        (sum, worst)
    }
}

/// Holds the inputs after the control horizon: `u_k = u_{Hc−1}` for `k ≥ Hc`.
fn hold_inputs<M: Model>(ocp: &Ocp<M>, traj: &mut Trajectory) {
    let hc = ocp.control_horizon();
    let mut held = [0.0; crate::ocp::MAX_DIM];
    let nu = ocp.nu();
    held[..nu].copy_from_slice(traj.input(hc - 1));
    for k in hc..ocp.horizon() {
        traj.input_mut(k).copy_from_slice(&held[..nu]);
    }
}

/// Resets `traj` to a simulation from `x0` holding `u` (for a non-finite warm start).
fn rollout<M: Model>(ocp: &Ocp<M>, x0: &[f64], u: &[f64], traj: &mut Trajectory) {
    let nx = ocp.nx();
    let mut cur = [0.0; crate::ocp::MAX_DIM];
    let mut nxt = [0.0; crate::ocp::MAX_DIM];
    cur[..nx].copy_from_slice(x0);
    traj.state_mut(0).copy_from_slice(x0);
    for k in 0..ocp.horizon() {
        traj.input_mut(k).copy_from_slice(u);
        ocp.model().step(&cur[..nx], u, ocp.dt(), &mut nxt[..nx]);
        if nxt[..nx].iter().all(|v| v.is_finite()) {
            cur[..nx].copy_from_slice(&nxt[..nx]);
        }
        traj.state_mut(k + 1).copy_from_slice(&cur[..nx]);
    }
}

impl<M: Model, B: QpBackend> Solver<M> for Sqp<B> {
    fn name(&self) -> &'static str {
        B::NAME
    }

    fn solve(
        &mut self,
        ocp: &Ocp<M>,
        x0: &[f64],
        u_prev: &[f64],
        preview: &Preview,
        traj: &mut Trajectory,
        options: &SolveOptions,
    ) -> Result<SolveReport, NmpcError> {
        let start = Instant::now();
        if !self.shape.matches(ocp) || !traj.shape_matches(ocp) {
            return Err(NmpcError::ShapeMismatch {
                expected: format!(
                    "nx={} nu={} N={} Hc={} with {} inequality rows",
                    self.shape.nx,
                    self.shape.nu,
                    self.shape.n,
                    self.shape.hc,
                    self.shape.rows.len()
                ),
                actual: format!(
                    "nx={} nu={} N={} Hc={}",
                    ocp.nx(),
                    ocp.nu(),
                    ocp.horizon(),
                    ocp.control_horizon()
                ),
            });
        }
        check_vector("x0", x0, ocp.nx())?;
        check_vector("u_prev", u_prev, ocp.nu())?;
        preview.check(ocp)?;
        if options.tol.is_nan() || options.tol <= 0.0 {
            return Err(NmpcError::Invalid {
                name: "options.tol",
                value: options.tol,
                reason: "must be positive",
            });
        }
        if !traj.is_finite() {
            rollout(ocp, x0, u_prev, traj);
        }
        traj.state_mut(0).copy_from_slice(x0);
        hold_inputs(ocp, traj);

        let deadline = options.time_limit.map(|d| start + d);
        let max_iter = match options.mode {
            SolveMode::Converged => options.max_iter.max(1),
            SolveMode::RealTimeIteration => 1,
        };
        let (nx, nu, hc) = (ocp.nx(), ocp.nu(), ocp.control_horizon());
        let mut status = SolveStatus::IterationLimit;
        let mut iterations = 0;
        let mut qp_iterations = 0;
        let mut penalty: f64 = 0.0;
        let mut qp_inexact = false;
        for it in 0..max_iter {
            if it > 0 && deadline.is_some_and(|d| Instant::now() >= d) {
                status = SolveStatus::TimeLimit;
                break;
            }
            self.linearize(ocp, x0, u_prev, preview, traj);
            let qp_status = self.backend.solve(&self.qp, &mut self.sol, deadline);
            qp_iterations += self.sol.iterations;
            match qp_status {
                QpStatus::Solved => {}
                QpStatus::IterationLimit => qp_inexact = true,
                QpStatus::TimeLimit => {
                    status = SolveStatus::TimeLimit;
                    break;
                }
                QpStatus::Failed => {
                    status = SolveStatus::Failed;
                    break;
                }
            }
            iterations += 1;
            let step_norm = self
                .sol
                .dx
                .iter()
                .chain(&self.sol.du)
                .fold(0.0_f64, |m, v| m.max(v.abs()));
            let mut alpha = 1.0;
            if options.mode == SolveMode::Converged {
                penalty = penalty.max(1.5 * self.sol.max_multiplier + 1e-3);
                let (g0, _) = Self::gaps(&mut self.next, ocp, traj);
                let phi0 = ocp.cost(traj, u_prev, preview) + penalty * g0;
                for _ in 0..20 {
                    take_step(ocp, traj, &self.sol, alpha, &mut self.trial);
                    let (g, _) = Self::gaps(&mut self.next, ocp, &self.trial);
                    let phi = ocp.cost(&self.trial, u_prev, preview) + penalty * g;
                    if phi.is_finite() && phi <= phi0 + 1e-12 * phi0.abs().max(1.0) {
                        break;
                    }
                    alpha *= 0.5;
                }
            }
            take_step(ocp, traj, &self.sol, alpha, &mut self.trial);
            std::mem::swap(traj, &mut self.trial);
            if options.mode == SolveMode::RealTimeIteration {
                status = if qp_inexact {
                    SolveStatus::IterationLimit
                } else {
                    SolveStatus::RealTimeIteration
                };
                break;
            }
            if alpha * step_norm <= options.tol {
                let (_, worst) = Self::gaps(&mut self.next, ocp, traj);
                if worst <= options.tol.max(1e-9) {
                    status = if qp_inexact {
                        SolveStatus::IterationLimit
                    } else {
                        SolveStatus::Converged
                    };
                    break;
                }
            }
        }
        let _ = (nx, nu, hc);
        let (_, max_gap) = Self::gaps(&mut self.next, ocp, traj);
        Ok(SolveReport {
            status,
            iterations,
            qp_iterations,
            solve_time: start.elapsed(),
            cost: ocp.cost(traj, u_prev, preview),
            max_gap,
        })
    }
}

/// `out = traj + α·step`, inputs after Hc held.
fn take_step<M: Model>(
    ocp: &Ocp<M>,
    traj: &Trajectory,
    sol: &QpSolution,
    alpha: f64,
    out: &mut Trajectory,
) {
    let (nx, nu, n, hc) = (ocp.nx(), ocp.nu(), ocp.horizon(), ocp.control_horizon());
    for k in 0..=n {
        let (x, o) = (traj.state(k), out.state_mut(k));
        for i in 0..nx {
            o[i] = x[i] + alpha * sol.dx[k * nx + i];
        }
    }
    for j in 0..hc {
        let (u, o) = (traj.input(j), out.input_mut(j));
        for i in 0..nu {
            o[i] = u[i] + alpha * sol.du[j * nu + i];
        }
    }
    hold_inputs(ocp, out);
}
