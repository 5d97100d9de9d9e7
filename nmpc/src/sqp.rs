//! The solver seam and the SQP that drives both QP back ends.
//!
//! Each SQP iteration linearises the dynamics at the current trajectory (multiple shooting: the
//! gaps `f(x̄_k, ū_k) − x̄_{k+1}` enter the QP), builds the Hessian, solves the stage-wise QP of
//! [`crate::qp`] and steps.
//!
//! * [`SolveMode::RealTimeIteration`]: exactly one full step with the Gauss–Newton Hessian of
//!   the least-squares cost (the weights, doubled) from the (shifted) previous solution.
//! * [`SolveMode::Converged`]: a globalised SQP. The Hessian is the exact Hessian of the
//!   Lagrangian ([`Hessian::Exact`], the default: Gauss–Newton plus the dynamics' curvature
//!   weighted by the QP's multipliers, made convex on the QP's feasible set where it is not) or
//!   Gauss–Newton ([`Hessian::GaussNewton`]). The step is accepted by an Armijo backtracking line
//!   search on the ℓ1 merit `φ = J + ν (Σ_k ‖c_k‖₁ + v)` (`v` the hard input bounds'
//!   violation) with the penalty `ν` kept above the multipliers, trying a second-order
//!   correction and the simulated step (the step's inputs with the states they simulate to)
//!   before shortening; iterations stop when the full QP step and the largest gap are below the
//!   tolerance. The equations are in `docs/nmpc.md` (§3).
//!
//! Before each linearisation an angle state whose gap exceeds π is moved by a multiple of 2π
//! towards its prediction (when the model's step is equivariant under that shift and the angle
//! has no soft bound): this changes neither the cost nor the dynamics, but a reference or warm
//! start with headings a turn apart no longer asks the QP to close a gap of 2π.

use std::time::{Duration, Instant};

use crate::Error;
use crate::error::check_vector;
use crate::model::{AdWorkspace, Model};
use crate::ocp::{Ocp, Preview, Trajectory};
use crate::qp::{OcpQp, QpBackend, QpShape, QpSolution, QpStatus};

/// How far to iterate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum SolveMode {
    /// SQP iterations until the step is below the tolerance.
    #[default]
    Converged,
    /// One QP per call (real-time iteration).
    RealTimeIteration,
}

/// The Hessian of the converged-mode SQP (real-time iterations always use Gauss–Newton).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Hessian {
    /// The Hessian of the Lagrangian: the cost's (Gauss–Newton) part plus the dynamics'
    /// curvature `Σ_k Σ_i μ_{k+1,i} ∇²f_{k,i}` with the last QP's multipliers (none in the first
    /// iteration), made convex on the QP's feasible set where it is not (`docs/nmpc.md` §3).
    /// Converges quadratically near a solution, also when the cost's residuals are large (a
    /// reference far away), where Gauss–Newton converges slowly or not at all.
    #[default]
    Exact,
    /// The Gauss–Newton Hessian of the least-squares cost only.
    GaussNewton,
}

/// Options of one solve.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct SolveOptions {
    /// Converged SQP or real-time iteration. Default: [`SolveMode::Converged`].
    pub mode: SolveMode,
    /// Maximum SQP iterations in converged mode. Default: 50.
    pub max_iter: usize,
    /// Converged mode stops when the ∞-norm of the full QP step and the largest shooting gap
    /// are at most `tol` (the gap test at most `max(tol, 1e-9)`). Default: 1e-9.
    pub tol: f64,
    /// Wall-clock budget of the solve in seconds (finite, > 0), if any. Default: none.
    pub time_limit: Option<f64>,
    /// The Hessian in converged mode. Default: [`Hessian::Exact`].
    pub hessian: Hessian,
}

impl Default for SolveOptions {
    fn default() -> Self {
        Self {
            mode: SolveMode::Converged,
            max_iter: 50,
            tol: 1e-9,
            time_limit: None,
            hessian: Hessian::Exact,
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
#[non_exhaustive]
pub enum SolveStatus {
    /// Converged to the tolerance.
    Converged,
    /// One real-time iteration was taken (its QP solved).
    RealTimeIteration,
    /// The SQP iteration limit was reached (or the last QP stopped at its own limit).
    IterationLimit,
    /// The time limit was reached; the trajectory holds the last accepted iterate.
    TimeLimit,
    /// A QP failed, or the line search found no acceptable step; the trajectory holds the
    /// last accepted iterate.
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
    /// Wall-clock compute time of the solve. The crate's only `Duration`: it measures compute
    /// time; points in time and intervals (the time limit included) are `f64` seconds.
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
    /// [`Error`] for inputs of the wrong shape or non-finite inputs; numerical trouble is a
    /// [`SolveStatus`] instead.
    fn solve(
        &mut self,
        ocp: &Ocp<M>,
        x0: &[f64],
        u_prev: &[f64],
        preview: &Preview,
        traj: &mut Trajectory,
        options: &SolveOptions,
    ) -> Result<SolveReport, Error>;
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
    /// Multiplier estimates `μ_1…μ_N` of the dynamics (the last QP's), N × nx.
    mult: Vec<f64>,
    /// Scratch for the equivariance check of the angle alignment.
    probe: Vec<f64>,
    /// The second-order correction's QP step and the saved gaps.
    sol_soc: QpSolution,
    c_save: Vec<f64>,
}

/// SQP with Clarabel QPs: the robust general reference.
pub type ClarabelSqp = Sqp<crate::clarabel_qp::ClarabelQp>;
/// SQP with the structure-exploiting Riccati interior-point QP solver: the fast one.
pub type RiccatiSqp = Sqp<crate::riccati::RiccatiQp>;

/// SQP with the condensed dense active-set QP solver ([`crate::CondensedQp`]): for short
/// horizons without soft state bounds.
pub type CondensedSqp = Sqp<crate::condensed::CondensedQp>;

impl<B: QpBackend> Sqp<B> {
    /// Sets the solver up for `ocp` (all memory is allocated here).
    ///
    /// # Errors
    /// [`Error::QpSetup`] if the back end rejects the structure.
    pub fn new<M: Model>(ocp: &Ocp<M>) -> Result<Self, Error> {
        let shape = QpShape::of(ocp);
        let backend = B::new(&shape)?;
        Ok(Self {
            qp: OcpQp::new(&shape),
            sol: QpSolution::new(&shape),
            ad: AdWorkspace::new(ocp.nx(), ocp.nu()),
            trial: Trajectory::for_ocp(ocp),
            next: vec![0.0; ocp.nx()],
            mult: vec![0.0; ocp.horizon() * ocp.nx()],
            probe: vec![0.0; 3 * ocp.nx()],
            sol_soc: QpSolution::new(&shape),
            c_save: vec![0.0; ocp.horizon() * ocp.nx()],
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

    /// Fills the QP (Gauss–Newton part) at the linearisation point `traj`, after aligning its
    /// angle states (module docs).
    fn linearize<M: Model>(
        &mut self,
        ocp: &Ocp<M>,
        x0: &[f64],
        u_prev: &[f64],
        preview: &Preview,
        traj: &mut Trajectory,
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
            for &a in ocp.model().angle_states() {
                let g = self.next[a] - traj.state(k + 1)[a];
                if g.abs() > std::f64::consts::PI {
                    align_angle(ocp, traj, k + 1, a, g, &mut self.probe);
                }
            }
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

    /// Writes the curvature blocks `C_k = Σ_i μ_{k+1,i} ∇²f_{k,i}(x_k, u_{j(k)})` of the
    /// multiplier estimates into the QP.
    fn fill_curvature<M: Model>(&mut self, ocp: &Ocp<M>, traj: &Trajectory) {
        let (nx, nu, n, hc) = (ocp.nx(), ocp.nu(), ocp.horizon(), ocp.control_horizon());
        let nv = nx + nu;
        for k in 0..n {
            ocp.model().weighted_hessian(
                traj.state(k),
                traj.input(k.min(hc - 1)),
                ocp.dt(),
                &self.mult[k * nx..(k + 1) * nx],
                &mut self.qp.curvature[k * nv * nv..(k + 1) * nv * nv],
                &mut self.ad,
            );
        }
    }

    /// The second-order correction of a rejected full step `self.trial`: the QP at the same
    /// point with its gaps `c_k` replaced by `c_k + c_k(trial)` (the trial's own gaps, which the
    /// linearisation does not see), its step from `traj` into `self.trial` if the merit there is
    /// at most `bound`. True if accepted (`self.trial` then holds the corrected iterate).
    fn second_order_correction<M: Model>(
        &mut self,
        ocp: &Ocp<M>,
        u_prev: &[f64],
        preview: &Preview,
        traj: &Trajectory,
        penalty: f64,
        bound: f64,
        deadline: Option<Instant>,
    ) -> bool {
        let nx = ocp.nx();
        self.c_save.copy_from_slice(&self.qp.c);
        for k in 0..ocp.horizon() {
            ocp.model().step(
                self.trial.state(k),
                self.trial.input(k),
                ocp.dt(),
                &mut self.next,
            );
            for i in 0..nx {
                self.qp.c[k * nx + i] += self.next[i] - self.trial.state(k + 1)[i];
            }
        }
        let status = self.backend.solve(&self.qp, &mut self.sol_soc, deadline);
        self.qp.c.copy_from_slice(&self.c_save);
        if !matches!(status, QpStatus::Solved | QpStatus::IterationLimit) {
            return false;
        }
        take_step(ocp, traj, &self.sol_soc, 1.0, &mut self.trial);
        let phi = Self::merit(&mut self.next, ocp, &self.trial, u_prev, preview, penalty);
        if phi.is_finite() && phi <= bound {
            return true;
        }
        take_step(ocp, traj, &self.sol, 1.0, &mut self.trial);
        false
    }

    /// The simulated step: the states of the trial `self.trial` replaced by the simulation of
    /// its inputs from `x̄_0`, which has no gaps. True if its merit is at most `bound` (then
    /// `self.trial` holds it). Where the dynamics curve away from their linearisation, the
    /// straight step through the shooting nodes picks up second-order gaps that the ℓ1 merit
    /// charges at the penalty ν, and a second-order correction does not always remove them; the
    /// inputs of the step then still make progress (docs/nmpc.md §3).
    fn simulated_step<M: Model>(
        &mut self,
        ocp: &Ocp<M>,
        u_prev: &[f64],
        preview: &Preview,
        penalty: f64,
        bound: f64,
    ) -> bool {
        for k in 0..ocp.horizon() {
            ocp.model().step(
                self.trial.state(k),
                self.trial.input(k),
                ocp.dt(),
                &mut self.next,
            );
            self.trial.state_mut(k + 1).copy_from_slice(&self.next);
        }
        let phi = Self::merit(&mut self.next, ocp, &self.trial, u_prev, preview, penalty);
        phi.is_finite() && phi <= bound
    }

    /// The ℓ1 merit `φ = J + ν (Σ_k ‖c_k‖₁ + v)` of `traj`, `v` its violation of the hard input
    /// bounds ([`Ocp::bound_violation`]).
    fn merit<M: Model>(
        next: &mut [f64],
        ocp: &Ocp<M>,
        traj: &Trajectory,
        u_prev: &[f64],
        preview: &Preview,
        penalty: f64,
    ) -> f64 {
        let (g, _) = Self::gaps(next, ocp, traj);
        ocp.cost(traj, u_prev, preview) + penalty * (g + ocp.bound_violation(traj, u_prev))
    }

    /// `∇Jᵀd` of the QP step (the QP's gradients; soft penalties excluded).
    fn gradient_dot_step(&self) -> f64 {
        let (qp, sol) = (&self.qp, &self.sol);
        let mut s: f64 = qp.gx.iter().zip(&sol.dx).map(|(g, d)| g * d).sum();
        let nu = qp.hu.len();
        for j in 0..qp.gu.len() / nu.max(1) {
            for i in 0..nu {
                let du = sol.du[j * nu + i];
                let prev = if j == 0 {
                    0.0
                } else {
                    sol.du[(j - 1) * nu + i]
                };
                s += qp.gu[j * nu + i] * du + qp.gr[j * nu + i] * (du - prev);
            }
        }
        s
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

/// Moves angle state `a` of `x_k` by the multiple of 2π nearest to its gap `g` when that
/// changes neither the cost nor the dynamics: the angle has no soft bound and the model's step
/// from `x_k` is equivariant under the shift (checked, to 1e-9 relative). `probe` holds 3 nx.
fn align_angle<M: Model>(
    ocp: &Ocp<M>,
    traj: &mut Trajectory,
    k: usize,
    a: usize,
    g: f64,
    probe: &mut [f64],
) {
    let nx = ocp.nx();
    if let Some(s) = &ocp.config().bounds.state
        && (s.lower[a].is_finite() || s.upper[a].is_finite())
    {
        return;
    }
    let shift = std::f64::consts::TAU * (g / std::f64::consts::TAU).round();
    if k < ocp.horizon() {
        let hc = ocp.control_horizon();
        let (x, f, fs) = {
            let (x, rest) = probe.split_at_mut(nx);
            let (f, fs) = rest.split_at_mut(nx);
            (x, f, fs)
        };
        x.copy_from_slice(traj.state(k));
        let u = traj.input(k.min(hc - 1));
        ocp.model().step(x, u, ocp.dt(), f);
        x[a] += shift;
        ocp.model().step(x, u, ocp.dt(), fs);
        f[a] += shift;
        let equivariant = f
            .iter()
            .zip(fs.iter())
            .all(|(p, q)| (p - q).abs() <= 1e-9 * (1.0 + p.abs()));
        if !equivariant {
            return;
        }
    }
    // The next stage's gap then differs by the same multiple of 2π and is aligned in turn.
    traj.state_mut(k)[a] += shift;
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
    ) -> Result<SolveReport, Error> {
        let start = Instant::now();
        if !self.shape.matches(ocp) || !traj.shape_matches(ocp) {
            return Err(Error::ShapeMismatch {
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
            return Err(Error::Invalid {
                name: "options.tol",
                value: options.tol,
                reason: "must be positive",
            });
        }
        let budget = match options.time_limit {
            None => None,
            Some(limit) => match Duration::try_from_secs_f64(limit) {
                Ok(d) if limit > 0.0 => Some(d),
                _ => {
                    return Err(Error::Invalid {
                        name: "options.time_limit",
                        value: limit,
                        reason: "must be a finite, positive number of seconds",
                    });
                }
            },
        };
        if !traj.is_finite() {
            rollout(ocp, x0, u_prev, traj);
        }
        traj.state_mut(0).copy_from_slice(x0);
        hold_inputs(ocp, traj);

        let deadline = budget.and_then(|d| start.checked_add(d));
        let converged_mode = options.mode == SolveMode::Converged;
        let max_iter = if converged_mode {
            options.max_iter.max(1)
        } else {
            1
        };
        let exact = converged_mode && options.hessian == Hessian::Exact;
        let mut have_mult = false;
        let mut status = SolveStatus::IterationLimit;
        let mut iterations = 0;
        let mut qp_iterations = 0;
        let mut penalty: f64 = 0.0;
        for it in 0..max_iter {
            if it > 0 && deadline.is_some_and(|d| Instant::now() >= d) {
                status = SolveStatus::TimeLimit;
                break;
            }
            self.linearize(ocp, x0, u_prev, preview, traj);
            let mut curvature = exact && have_mult;
            // Whether the QP is the Gauss–Newton one confirming a short curvature step.
            let mut confirming = false;
            if curvature {
                self.fill_curvature(ocp, traj);
            }
            // The merit's terms at the iterate (converged mode): the gaps (sum, largest), the
            // bound violation and the soft penalties.
            let (g0, worst0, v0, soft0) = if converged_mode {
                let (g0, worst0) = Self::gaps(&mut self.next, ocp, traj);
                let soft0: f64 = (1..=ocp.horizon())
                    .map(|k| ocp.soft_penalty(traj.state(k)))
                    .sum();
                (g0, worst0, ocp.bound_violation(traj, u_prev), soft0)
            } else {
                (0.0, 0.0, 0.0, 0.0)
            };
            // A QP with curvature that fails or stops at its iteration limit, or whose step is no
            // descent direction of the merit (an inaccurate solve), is solved again with the
            // Gauss–Newton Hessian.
            let (qp_status, step_norm, slope) = loop {
                self.qp.use_curvature = curvature;
                let qp_status = self.backend.solve(&self.qp, &mut self.sol, deadline);
                qp_iterations += self.sol.iterations;
                let step_norm = self
                    .sol
                    .dx
                    .iter()
                    .chain(&self.sol.du)
                    .fold(0.0_f64, |m, v| m.max(v.abs()));
                if !converged_mode
                    || !matches!(qp_status, QpStatus::Solved | QpStatus::IterationLimit)
                {
                    if curvature && qp_status == QpStatus::Failed {
                        curvature = false;
                        continue;
                    }
                    break (qp_status, step_norm, 0.0);
                }
                if curvature && qp_status == QpStatus::IterationLimit {
                    curvature = false;
                    continue;
                }
                penalty = penalty.max(1.5 * self.sol.max_multiplier + 1e-3);
                take_step(ocp, traj, &self.sol, 1.0, &mut self.trial);
                let soft: f64 = (1..=ocp.horizon())
                    .map(|k| ocp.soft_penalty(self.trial.state(k)))
                    .sum::<f64>()
                    - soft0;
                let violation = ocp.bound_violation(&self.trial, u_prev) - v0;
                let slope = self.gradient_dot_step() + soft + penalty * (violation - g0);
                if curvature && slope >= 0.0 && step_norm > options.tol.sqrt() {
                    curvature = false;
                    continue;
                }
                // A step this short ends the solve. A curvature QP that held the rows at their
                // bound with the larger penalty also damps a step off a bound that a row should
                // leave; the Gauss–Newton QP, unmodified, confirms the stop (docs/nmpc.md §3).
                if curvature && step_norm <= options.tol.sqrt() && self.backend.strongly_penalised()
                {
                    curvature = false;
                    confirming = true;
                    continue;
                }
                break (qp_status, step_norm, slope);
            };
            let qp_inexact = match qp_status {
                QpStatus::Solved => false,
                QpStatus::IterationLimit => true,
                QpStatus::TimeLimit => {
                    status = SolveStatus::TimeLimit;
                    break;
                }
                QpStatus::Failed => {
                    status = SolveStatus::Failed;
                    break;
                }
            };
            iterations += 1;
            if !converged_mode {
                take_step(ocp, traj, &self.sol, 1.0, &mut self.trial);
                std::mem::swap(traj, &mut self.trial);
                status = if qp_inexact {
                    SolveStatus::IterationLimit
                } else {
                    SolveStatus::RealTimeIteration
                };
                break;
            }
            // Armijo backtracking on the ℓ1 merit φ = J + ν (Σ‖c_k‖₁ + v) (docs/nmpc.md §3); the
            // trial of α = 1 is in `self.trial`.
            let phi0 = ocp.cost(traj, u_prev, preview) + penalty * (g0 + v0);
            // No descent direction (within rounding) and a short step: the iterate is stationary
            // to the QP's accuracy (an interior-point QP leaves a weakly active row about √μ from
            // its bound, so its step cannot fall below that).
            let flat = slope >= -SLOPE_NOISE * phi0.abs().max(1.0);
            // The confirming Gauss–Newton QP may take a longer step than the curvature QP did
            // (its Hessian is flatter), but without descent it confirms the stop.
            let short = step_norm <= options.tol.sqrt() || confirming;
            if flat && short && worst0 <= options.tol.max(1e-9) {
                status = if qp_inexact {
                    SolveStatus::IterationLimit
                } else {
                    SolveStatus::Converged
                };
                break;
            }
            let mut alpha = 1.0;
            let mut accepted = step_norm <= options.tol;
            for _ in 0..LINE_SEARCH_STEPS {
                if accepted {
                    break;
                }
                if alpha < 1.0 {
                    take_step(ocp, traj, &self.sol, alpha, &mut self.trial);
                }
                let phi = Self::merit(&mut self.next, ocp, &self.trial, u_prev, preview, penalty);
                let noise = 1e-13 * phi0.abs().max(1.0);
                let bound = phi0 + ARMIJO * alpha * slope.min(0.0) + noise;
                accepted = (phi.is_finite() && phi <= bound)
                    // The full step was rejected for its second-order gaps (the Maratos effect):
                    // the corrected step (docs/nmpc.md §3).
                    || (alpha == 1.0
                        && self.second_order_correction(
                            ocp, u_prev, preview, traj, penalty, bound, deadline,
                        ))
                    || self.simulated_step(ocp, u_prev, preview, penalty, bound);
                if !accepted {
                    alpha *= 0.5;
                }
            }
            if !accepted {
                status = SolveStatus::Failed;
                break;
            }
            std::mem::swap(traj, &mut self.trial);
            self.mult.copy_from_slice(&self.sol.mu);
            have_mult = true;
            if step_norm <= options.tol {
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

/// Armijo constant of the line search: a step is accepted when
/// `φ(α) ≤ φ(0) + ARMIJO·α·Dφ`.
const ARMIJO: f64 = 1e-4;
/// A step no longer than `√tol` whose merit slope is above `−SLOPE_NOISE·max(1, |φ|)` ends the
/// converged-mode SQP as converged (the QP's accuracy floor).
const SLOPE_NOISE: f64 = 1e-12;
/// Halvings of the line search before the solve gives up ([`SolveStatus::Failed`]).
const LINE_SEARCH_STEPS: usize = 40;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ocp::paper_preset;

    #[test]
    fn a_time_limit_that_is_not_a_positive_number_of_seconds_is_rejected_by_name() {
        let ocp = paper_preset();
        let mut solver = crate::RiccatiSqp::new(&ocp).unwrap();
        let preview = Preview::for_ocp(&ocp);
        let x0 = [0.0; 3];
        let u = [0.0; 2];
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let mut traj = Trajectory::from_reference(&x0, &preview, &u);
            let options = SolveOptions {
                time_limit: Some(bad),
                ..SolveOptions::default()
            };
            let e = solver
                .solve(&ocp, &x0, &u, &preview, &mut traj, &options)
                .unwrap_err();
            assert!(
                matches!(
                    e,
                    Error::Invalid {
                        name: "options.time_limit",
                        ..
                    }
                ),
                "{bad}: {e}"
            );
        }
        // A generous budget (seconds) changes nothing on this easy problem.
        let mut a = Trajectory::from_reference(&x0, &preview, &u);
        let mut b = a.clone();
        let limited = SolveOptions {
            time_limit: Some(60.0),
            ..SolveOptions::default()
        };
        let ra = solver
            .solve(&ocp, &x0, &u, &preview, &mut a, &limited)
            .unwrap();
        let rb = solver
            .solve(&ocp, &x0, &u, &preview, &mut b, &SolveOptions::default())
            .unwrap();
        assert_eq!(ra.status, rb.status);
        assert_eq!(a, b);
    }
}
