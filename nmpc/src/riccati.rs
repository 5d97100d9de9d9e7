//! A QP solver written for the stage-wise structure: a primal-dual interior-point method
//! (Mehrotra predictor-corrector) whose Newton systems are solved by a Riccati recursion, O(N)
//! per iteration and allocation-free after set-up.
//!
//! The rate terms couple `u_j` with `u_{j−1}`, which breaks the stage structure; the solver
//! therefore works on the augmented state `ξ_k = (Δx_k, Δp_k)` with `p_k = u_{k−1}`:
//! `ξ_{k+1} = (A_k Δx_k + B_k Δu_k + c_k, Δu_k)` for `k < Hc` and
//! `ξ_{k+1} = (A_k Δx_k + B_k Δp_k + c_k, Δp_k)` after the control horizon (no input: the held
//! input lives in the state). `ξ_0 = (dx0, 0)` is fixed. Every inequality row then involves one
//! stage only. Soft-bound slacks σ are eliminated row by row before the recursion, so the
//! recursion only sees the stage input.

use std::time::Instant;

use crate::qp::{
    ACTIVE_SLACK, Convexification as Weights, OcpQp, QpBackend, QpShape, QpSolution, QpStatus,
    RowKind,
};

/// Iteration limit and tolerances of [`RiccatiQp`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct IpmSettings {
    /// Maximum interior-point iterations.
    pub max_iter: usize,
    /// Tolerance on the primal and dual residuals (∞-norm).
    pub tol_residual: f64,
    /// Tolerance on the average complementarity `tᵀλ / m`.
    pub tol_mu: f64,
    /// Smallest initial slack `t` of an inequality row.
    pub initial_slack: f64,
    /// Initial complementarity `t·λ` of each row (sets the initial multipliers).
    pub initial_complementarity: f64,
    /// Neighbourhood of the central path the iterates keep: the step is shortened until every
    /// complementarity product `t_i λ_i` is at least `neighborhood` times their average (the
    /// wide neighbourhood N₋∞(γ)), or at least half the current iterate's ratio where that is
    /// already smaller (an iterate outside the neighbourhood, which no step would otherwise
    /// leave); 0 turns the safeguard off. Default: 1e-2.
    pub neighborhood: f64,
    /// Steps shorter than 0.1 in a row after which the iteration restarts once from Mehrotra's
    /// starting point (the default start is made for warm QPs near their solution; a QP far
    /// from it can creep along the boundary). Default: 3.
    pub restart_after: usize,
}

impl Default for IpmSettings {
    fn default() -> Self {
        Self {
            max_iter: 50,
            tol_residual: 1e-9,
            tol_mu: 1e-10,
            initial_slack: 0.01,
            initial_complementarity: 0.01,
            neighborhood: 1e-2,
            restart_after: 3,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct IpmRow {
    stage: usize,
    idx: [usize; 2],
    coef: [f64; 2],
    nnz: usize,
    /// Index into the soft arrays, for soft rows.
    soft: Option<usize>,
}

impl IpmRow {
    fn dot(&self, z: &[f64]) -> f64 {
        let mut s = 0.0;
        for e in 0..self.nnz {
            s += self.coef[e] * z[self.idx[e]];
        }
        s
    }
    fn axpy(&self, alpha: f64, out: &mut [f64]) {
        for e in 0..self.nnz {
            out[self.idx[e]] += alpha * self.coef[e];
        }
    }
}

/// Per-row step (affine or combined).
#[derive(Debug, Clone, Default)]
struct RowStep {
    dt: Vec<f64>,
    dlam: Vec<f64>,
    dsig: Vec<f64>,
    dt2: Vec<f64>,
    dlam2: Vec<f64>,
}

impl RowStep {
    fn new(m: usize, ms: usize) -> Self {
        Self {
            dt: vec![0.0; m],
            dlam: vec![0.0; m],
            dsig: vec![0.0; ms],
            dt2: vec![0.0; ms],
            dlam2: vec![0.0; ms],
        }
    }
}

/// The structure-exploiting interior-point QP solver (see the module docs).
///
/// Its workspace, all allocated by [`QpBackend::new`], in named parts: the QP's layout, the
/// loaded stage data, the interior-point iterate and its residuals, the Riccati factor kept per
/// stage, the recursion's scratch, the Newton direction, and the convexification of QPs with
/// curvature.
#[derive(Debug, Clone)]
pub struct RiccatiQp {
    settings: IpmSettings,
    layout: Layout,
    data: StageData,
    it: Iterate,
    res: Residuals,
    fac: Factor,
    rec: Recursion,
    dir: Direction,
    conv: Convexification,
}

/// The QP's structure in the augmented stage form: fixed at set-up.
#[derive(Debug, Clone)]
struct Layout {
    nx: usize,
    nu: usize,
    /// Augmented state dimension `nx + nu`.
    na: usize,
    n: usize,
    /// Inputs of each stage (nu before Hc, 0 after).
    nv: Vec<usize>,
    /// Offset of stage k's `(ξ_k, v_k)` in the stacked primal vector.
    z_off: Vec<usize>,
    rows: Vec<IpmRow>,
    specs: Vec<crate::qp::RowSpec>,
    n_soft: usize,
    /// Columns of each stage's A that are not structurally zero, ascending.
    act: Vec<usize>,
    act_off: Vec<usize>,
}

/// The loaded QP in the augmented stage form.
#[derive(Debug, Clone)]
struct StageData {
    amat: Vec<f64>,
    /// `A_kᵀ` (nz × na per stage), so columns of A are contiguous.
    amat_t: Vec<f64>,
    caug: Vec<f64>,
    hbase: Vec<f64>,
    gbase: Vec<f64>,
    rhs: Vec<f64>,
    l1: Vec<f64>,
    l2h: Vec<f64>,
    /// `max(1, ‖g‖∞, ‖c‖∞)` of the loaded QP: the accuracy floor's scale.
    scale: f64,
}

/// The primal-dual iterate: primal `z`, dynamics multipliers `mu`, row slacks `t` and
/// multipliers `lam`, soft slacks `sig` with their bound's slack `t2` and multiplier `lam2`.
#[derive(Debug, Clone)]
struct Iterate {
    z: Vec<f64>,
    mu: Vec<f64>,
    t: Vec<f64>,
    lam: Vec<f64>,
    sig: Vec<f64>,
    t2: Vec<f64>,
    lam2: Vec<f64>,
}

/// Residuals of the KKT conditions at the iterate: stationarity `rd`, dynamics `rdyn`, rows
/// `rp`, soft rows `rp2`, soft stationarity `rsig`.
#[derive(Debug, Clone)]
struct Residuals {
    rd: Vec<f64>,
    rdyn: Vec<f64>,
    rp: Vec<f64>,
    rp2: Vec<f64>,
    rsig: Vec<f64>,
}

/// The Riccati factorisation, per stage: barrier-weighted Hessians `hbar`, cost-to-go `pmat`,
/// input-block Cholesky factors `lchol` and feedback gains `kmat`; the barrier weights `1/t`,
/// `1/t₂` of the factorised iterate.
#[derive(Debug, Clone)]
struct Factor {
    hbar: Vec<f64>,
    pmat: Vec<f64>,
    lchol: Vec<f64>,
    kmat: Vec<f64>,
    inv_t: Vec<f64>,
    inv_t2: Vec<f64>,
}

/// Scratch of the recursion: one stage's `Aᵀ P` and `M`, the linear terms `qbar`, cost-to-go
/// vectors `pvec`, feed-forwards `kff`, the backward pass's vectors and the rows' eliminated
/// complementarity terms `e1`, `e2`.
#[derive(Debug, Clone)]
struct Recursion {
    ap: Vec<f64>,
    mmat: Vec<f64>,
    qbar: Vec<f64>,
    pvec: Vec<f64>,
    kff: Vec<f64>,
    wvec: Vec<f64>,
    mvec: Vec<f64>,
    e1: Vec<f64>,
    e2: Vec<f64>,
}

/// The Newton direction: primal `dz`, multipliers `dmu`, and the rows' affine (`aff`) and
/// combined (`step`) steps.
#[derive(Debug, Clone)]
struct Direction {
    dz: Vec<f64>,
    dmu: Vec<f64>,
    aff: RowStep,
    step: RowStep,
}

/// The convexification of a QP with curvature (`docs/nmpc.md` §3).
#[derive(Debug, Clone)]
struct Convexification {
    /// Whether the loaded QP was convexified (`hbase`, `gbase` hold the transformed stages).
    convexified: bool,
    /// The convexification's cost-to-go matrices `P_0…P_N` (na × na each).
    pconv: Vec<f64>,
    /// Scratch: `Aᵀ P` (nzm × na) and `M` (nzm × nzm) of one stage.
    ap_conv: Vec<f64>,
    m_conv: Vec<f64>,
    /// The curvature blocks in the augmented stage layout (N × nzm × nzm).
    hcurv: Vec<f64>,
    /// The curvature's weight β and the active rows' penalty ρ of the loaded QP.
    weights: Weights,
    /// The Hessian `R_k` (N × nzm × nzm) of the penalties `½ s (aᵀz)²` of the hard rows at their
    /// bound, `s` the row's stage's largest Hessian diagonal (or 1), entering with the weight ρ.
    hpen: Vec<f64>,
}

/// Smallest eigenvalue of the symmetric n × n row-major matrix `a` (cyclic Jacobi; n ≤ MAX_DIM).
fn min_eigenvalue(a: &[f64], n: usize) -> f64 {
    let mut m = [0.0; crate::ocp::MAX_DIM * crate::ocp::MAX_DIM];
    m[..n * n].copy_from_slice(&a[..n * n]);
    for _sweep in 0..50 {
        let mut off = 0.0;
        for i in 0..n {
            for j in i + 1..n {
                off += m[i * n + j] * m[i * n + j];
            }
        }
        if off.sqrt() <= 1e-15 * (1.0 + (0..n).map(|i| m[i * n + i].abs()).fold(0.0, f64::max)) {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = m[p * n + q];
                if apq == 0.0 {
                    continue;
                }
                let theta = (m[q * n + q] - m[p * n + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (akp, akq) = (m[k * n + p], m[k * n + q]);
                    m[k * n + p] = c * akp - s * akq;
                    m[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (m[p * n + k], m[q * n + k]);
                    m[p * n + k] = c * apk - s * aqk;
                    m[q * n + k] = s * apk + c * aqk;
                }
            }
        }
    }
    (0..n).map(|i| m[i * n + i]).fold(f64::INFINITY, f64::min)
}

/// The reduced Hessian counts as positive definite when the smallest eigenvalue of every stage's
/// input block is at least this times the block's largest diagonal entry (or 1).
const CONVEX_TOL: f64 = 1e-6;
const REGULARIZATION: f64 = 1e-10;

impl RiccatiQp {
    /// Replaces the iteration limit and tolerances.
    pub fn set_settings(&mut self, settings: IpmSettings) {
        self.settings = settings;
    }
    /// The settings in use.
    pub fn settings(&self) -> IpmSettings {
        self.settings
    }

    /// The augmented-state and input dimensions `(na, nu)`: the const parameters when they are
    /// non-zero (a size-specialised instance), the runtime values otherwise.
    #[inline(always)]
    fn dims<const NA: usize, const NU: usize>(&self) -> (usize, usize) {
        if NA == 0 {
            (self.layout.na, self.layout.nu)
        } else {
            debug_assert_eq!((NA, NU), (self.layout.na, self.layout.nu));
            (NA, NU)
        }
    }

    /// Loads `qp` into the augmented stage matrices.
    fn load<const NA: usize, const NU: usize>(&mut self, qp: &OcpQp) {
        let (na, nu) = self.dims::<NA, NU>();
        let (nx, nzm, n) = (na - nu, na + nu, self.layout.n);
        for k in 0..n {
            let a = &mut self.data.amat[k * na * nzm..(k + 1) * na * nzm];
            a.fill(0.0);
            let has_input = self.layout.nv[k] > 0;
            let bcol = if has_input { na } else { nx };
            for r in 0..nx {
                for c in 0..nx {
                    a[r * nzm + c] = qp.a[k * nx * nx + r * nx + c];
                }
                for c in 0..nu {
                    a[r * nzm + bcol + c] = qp.b[k * nx * nu + r * nu + c];
                }
            }
            for i in 0..nu {
                a[(nx + i) * nzm + bcol + i] = 1.0;
            }
            let at = &mut self.data.amat_t[k * na * nzm..(k + 1) * na * nzm];
            for r in 0..na {
                for c in 0..nzm {
                    at[c * na + r] = a[r * nzm + c];
                }
            }
            let ca = &mut self.data.caug[k * na..(k + 1) * na];
            ca.fill(0.0);
            ca[..nx].copy_from_slice(&qp.c[k * nx..(k + 1) * nx]);
        }
        for k in 0..=n {
            let h = &mut self.data.hbase[k * nzm * nzm..(k + 1) * nzm * nzm];
            let g = &mut self.data.gbase[k * nzm..(k + 1) * nzm];
            h.fill(0.0);
            g.fill(0.0);
            for i in 0..nx {
                h[i * nzm + i] = qp.hx[k * nx + i];
                g[i] = qp.gx[k * nx + i];
            }
            if self.layout.nv[k] > 0 {
                for i in 0..nu {
                    let (p, u) = (nx + i, na + i);
                    let hr = qp.hr[i];
                    h[p * nzm + p] = hr;
                    h[u * nzm + u] = qp.hu[i] + hr;
                    h[p * nzm + u] = -hr;
                    h[u * nzm + p] = -hr;
                    let gr = qp.gr[k * nu + i];
                    g[p] = -gr;
                    g[u] = qp.gu[k * nu + i] + gr;
                }
            }
        }
        for (r, spec) in self.data.rhs.iter_mut().zip(&self.layout.specs) {
            *r = qp.row_rhs(spec, nx, nu);
        }
        self.data.scale = self
            .data
            .gbase
            .iter()
            .chain(&self.data.caug)
            .fold(1.0_f64, |m, v| m.max(v.abs()));
        for (row, spec) in self.layout.rows.iter().zip(&self.layout.specs) {
            if let Some(s) = row.soft {
                self.data.l1[s] = qp.l1[spec.component];
                self.data.l2h[s] = 2.0 * qp.l2[spec.component];
            }
        }
    }

    fn initialize(&mut self, qp: &OcpQp) {
        self.it.z.fill(0.0);
        self.it.z[..self.layout.nx].copy_from_slice(&qp.dx0);
        self.it.mu.fill(0.0);
        let (t0, l0) = (
            self.settings.initial_slack,
            self.settings.initial_complementarity,
        );
        for (r, row) in self.layout.rows.iter().enumerate() {
            let slack = self.data.rhs[r] - row.dot(&self.it.z[self.layout.z_off[row.stage]..]);
            match row.soft {
                None => {
                    self.it.t[r] = slack.max(t0);
                    self.it.lam[r] = l0 / self.it.t[r];
                }
                Some(s) => {
                    self.it.sig[s] = (-slack).max(0.0) + t0;
                    self.it.t[r] = slack + self.it.sig[s];
                    self.it.t2[s] = self.it.sig[s];
                    self.it.lam[r] = l0 / self.it.t[r];
                    self.it.lam2[s] = l0 / self.it.t2[s];
                }
            }
        }
    }

    /// Maps the stage curvature blocks of `qp` into the augmented stage layout (`hcurv`; the
    /// input of a stage after the control horizon is the held input `p`).
    fn load_curvature(&mut self, qp: &OcpQp) {
        let (nx, nu, na) = (self.layout.nx, self.layout.nu, self.layout.na);
        let (nzm, nv) = (na + nu, nx + nu);
        self.conv.hcurv.fill(0.0);
        for k in 0..self.layout.n {
            let c = &qp.curvature[k * nv * nv..(k + 1) * nv * nv];
            let ucol = if self.layout.nv[k] > 0 { na } else { nx };
            let map = |i: usize| if i < nx { i } else { ucol + i - nx };
            let h = &mut self.conv.hcurv[k * nzm * nzm..(k + 1) * nzm * nzm];
            for i in 0..nv {
                for j in 0..nv {
                    h[map(i) * nzm + map(j)] += c[i * nv + j];
                }
            }
        }
        // Hard rows at their bound: curvature s a aᵀ along the row (weighted by ρ). A Hessian
        // modification keeps the SQP's fixed points, and while the row stays active it does not
        // change the QP's solution at all (docs/nmpc.md §3).
        self.conv.hpen.fill(0.0);
        for (r, row) in self.layout.rows.iter().enumerate() {
            let b = self.data.rhs[r];
            if row.soft.is_some() || b > ACTIVE_SLACK {
                continue;
            }
            let k = row.stage;
            let (h, hc) = (
                &self.data.hbase[k * nzm * nzm..(k + 1) * nzm * nzm],
                &self.conv.hcurv[k * nzm * nzm..(k + 1) * nzm * nzm],
            );
            let mut scale: f64 = 1.0;
            for i in 0..nzm {
                scale = scale.max(h[i * nzm + i].abs()).max(hc[i * nzm + i].abs());
            }
            let hp = &mut self.conv.hpen[k * nzm * nzm..(k + 1) * nzm * nzm];
            for e in 0..row.nnz {
                for f in 0..row.nnz {
                    hp[row.idx[e] * nzm + row.idx[f]] += scale * row.coef[e] * row.coef[f];
                }
            }
        }
    }

    /// Adds the curvature (`docs/nmpc.md` §3): the largest weight β ∈ {1, ½, ¼, ⅛, 1/16}, with
    /// the active rows' penalty ρ = 10² or else 10⁴, for which the QP with stage Hessians
    /// `H_k + ρ R_k + β C_k` has a positive definite reduced Hessian, then the QP made convex on
    /// its feasible set without changing its solution. With none of them the QP stays the
    /// Gauss–Newton one (β = 0).
    fn select_curvature(&mut self) {
        self.conv.weights = Weights::select(|beta, rho| self.cost_to_go(beta, rho, false));
    }

    /// The QP with curvature weight [`RiccatiQp::select_curvature`] chose, as it is (what the
    /// interior-point iteration solves: its reduced Hessian is positive definite).
    fn apply_curvature(&mut self) {
        let Weights { beta, rho } = self.conv.weights;
        if beta == 0.0 {
            return;
        }
        for ((h, p), c) in self
            .data
            .hbase
            .iter_mut()
            .zip(&self.conv.hpen)
            .zip(&self.conv.hcurv)
        {
            *h += rho * p + beta * c;
        }
    }

    /// The same QP made convex on its feasible set (`cost_to_go` with `write`), for Clarabel.
    fn convexify(&mut self) {
        self.conv.convexified = false;
        let Weights { beta, rho } = self.conv.weights;
        if beta > 0.0 {
            self.cost_to_go(beta, rho, true);
            self.conv.convexified = true;
        }
    }

    /// The Riccati recursion of the dynamics without the inequalities for the stage Hessians
    /// `H_k + ρ R_k + β C_k`: `P_N = H_N`, `M = H_k + ρ R_k + β C_k + A_kᵀ P_{k+1} A_k`,
    /// `P_k = M_ξξ − M_ξu M_uu⁻¹ M_uξ` into `pconv`. False as soon as an input block `M_uu` is not
    /// positive definite (smallest eigenvalue below `CONVEX_TOL` times its largest diagonal
    /// entry or 1). With `write`, each stage's Hessian becomes `M − diag(P_k, 0)` and its
    /// gradient `g_k + A_kᵀ P_{k+1} c_k`: the stage cost `ℓ_k + ½ ξ̂ᵀ P_{k+1} ξ̂ − ½ ξ_kᵀ P_k ξ_k`,
    /// `ξ̂ = A_k z_k + c_k`, which differs from the original only by a constant on the dynamics
    /// and is positive semidefinite.
    fn cost_to_go(&mut self, beta: f64, rho: f64, write: bool) -> bool {
        let (na, nu, n) = (self.layout.na, self.layout.nu, self.layout.n);
        let nzm = na + nu;
        {
            let pn = &mut self.conv.pconv[n * na * na..(n + 1) * na * na];
            let hn = &mut self.data.hbase[n * nzm * nzm..(n + 1) * nzm * nzm];
            for i in 0..na {
                for j in 0..na {
                    pn[i * na + j] = hn[i * nzm + j];
                    if write {
                        hn[i * nzm + j] = 0.0;
                    }
                }
            }
        }
        for k in (0..n).rev() {
            let nz = if self.layout.nv[k] > 0 { nzm } else { na };
            let a = &self.data.amat[k * na * nzm..(k + 1) * na * nzm];
            let (head, tail) = self.conv.pconv.split_at_mut((k + 1) * na * na);
            let p = &tail[..na * na];
            for c in 0..nz {
                for i in 0..na {
                    let mut s = 0.0;
                    for r in 0..na {
                        s += a[r * nzm + c] * p[r * na + i];
                    }
                    self.conv.ap_conv[c * na + i] = s;
                }
            }
            let h = &mut self.data.hbase[k * nzm * nzm..(k + 1) * nzm * nzm];
            let hc = &self.conv.hcurv[k * nzm * nzm..(k + 1) * nzm * nzm];
            let hp = &self.conv.hpen[k * nzm * nzm..(k + 1) * nzm * nzm];
            let m = &mut self.conv.m_conv;
            for c in 0..nz {
                for d in 0..nz {
                    let mut s = h[c * nzm + d] + rho * hp[c * nzm + d] + beta * hc[c * nzm + d];
                    for i in 0..na {
                        s += self.conv.ap_conv[c * na + i] * a[i * nzm + d];
                    }
                    m[c * nzm + d] = s;
                }
            }
            for c in 0..nz {
                for d in c + 1..nz {
                    let v = 0.5 * (m[c * nzm + d] + m[d * nzm + c]);
                    m[c * nzm + d] = v;
                    m[d * nzm + c] = v;
                }
            }
            let pk = &mut head[k * na * na..];
            if self.layout.nv[k] > 0 {
                let mut l = [0.0; crate::ocp::MAX_DIM * crate::ocp::MAX_DIM];
                let mut scale: f64 = 1.0;
                for i in 0..nu {
                    for j in 0..nu {
                        l[i * nu + j] = m[(na + i) * nzm + na + j];
                    }
                    scale = scale.max(l[i * nu + i].abs());
                }
                let lmin = min_eigenvalue(&l, nu);
                let definite = lmin.is_finite() && lmin >= CONVEX_TOL * scale;
                if !definite || !cholesky(&mut l[..nu * nu], nu) {
                    return false;
                }
                for c in 0..na {
                    let mut y = [0.0; crate::ocp::MAX_DIM];
                    for v in 0..nu {
                        y[v] = m[(na + v) * nzm + c];
                    }
                    cholesky_solve(&l[..nu * nu], nu, &mut y[..nu]);
                    for i in 0..na {
                        let mut s = m[i * nzm + c];
                        for v in 0..nu {
                            s -= m[i * nzm + na + v] * y[v];
                        }
                        pk[i * na + c] = s;
                    }
                }
            } else {
                for i in 0..na {
                    for c in 0..na {
                        pk[i * na + c] = m[i * nzm + c];
                    }
                }
            }
            for i in 0..na {
                for c in i + 1..na {
                    let v = 0.5 * (pk[i * na + c] + pk[c * na + i]);
                    pk[i * na + c] = v;
                    pk[c * na + i] = v;
                }
            }
            if write {
                let g = &mut self.data.gbase[k * nzm..(k + 1) * nzm];
                let cv = &self.data.caug[k * na..(k + 1) * na];
                for c in 0..nz {
                    let mut s = 0.0;
                    for i in 0..na {
                        s += self.conv.ap_conv[c * na + i] * cv[i];
                    }
                    g[c] += s;
                    for d in 0..nz {
                        let pv = if c < na && d < na {
                            pk[c * na + d]
                        } else {
                            0.0
                        };
                        h[c * nzm + d] = m[c * nzm + d] - pv;
                    }
                }
            }
        }
        true
    }

    /// Writes the dynamics multipliers of the QP as given (undoing the convexification:
    /// `μ_k = μ̃_k + P_k ξ_k`) to `sol.mu`; returns their largest magnitude.
    fn multipliers(&self, sol: &mut QpSolution) -> f64 {
        let (nx, na) = (self.layout.nx, self.layout.na);
        let mut mm: f64 = 0.0;
        for k in 1..=self.layout.n {
            let zo = self.layout.z_off[k];
            for i in 0..nx {
                let mut v = self.it.mu[k * na + i];
                if self.conv.convexified {
                    let p = &self.conv.pconv[k * na * na + i * na..k * na * na + (i + 1) * na];
                    v += dot(p, &self.it.z[zo..zo + na]);
                }
                sol.mu[(k - 1) * nx + i] = v;
                mm = mm.max(v.abs());
            }
        }
        mm
    }

    /// Loads `qp` and, with curvature, convexifies it (the same transformation the IPM solves),
    /// for [`crate::ClarabelQp`].
    pub(crate) fn load_for_clarabel(&mut self, qp: &OcpQp) {
        self.load::<0, 0>(qp);
        self.conv.convexified = false;
        self.conv.weights = Weights::default();
        if qp.use_curvature {
            self.load_curvature(qp);
            self.select_curvature();
            self.convexify();
        }
    }

    /// Stage k's Hessian block (nzm × nzm over `(Δx_k, Δp_k, Δu_k)`, `Δp_k = Δu_{k−1}`) and
    /// gradient after [`RiccatiQp::load_for_clarabel`].
    pub(crate) fn stage(&self, k: usize) -> (&[f64], &[f64]) {
        let nzm = self.layout.na + self.layout.nu;
        (
            &self.data.hbase[k * nzm * nzm..(k + 1) * nzm * nzm],
            &self.data.gbase[k * nzm..(k + 1) * nzm],
        )
    }

    /// Recovers the given QP's dynamics multipliers from Clarabel's (`mu_x` holds the
    /// transformed QP's `μ̃_{k+1}`, N × nx, overwritten) and the primal step.
    pub(crate) fn recover_multipliers(&self, dx: &[f64], du: &[f64], mu_x: &mut [f64]) -> f64 {
        let (nx, nu, na) = (self.layout.nx, self.layout.nu, self.layout.na);
        let hc = self.layout.nv.iter().filter(|v| **v > 0).count();
        let mut mm: f64 = 0.0;
        for k in 1..=self.layout.n {
            for i in 0..nx {
                let mut v = mu_x[(k - 1) * nx + i];
                if self.conv.convexified {
                    let p = &self.conv.pconv[k * na * na + i * na..k * na * na + (i + 1) * na];
                    let j = (k - 1).min(hc - 1);
                    v += dot(&p[..nx], &dx[k * nx..(k + 1) * nx])
                        + dot(&p[nx..], &du[j * nu..(j + 1) * nu]);
                }
                mu_x[(k - 1) * nx + i] = v;
                mm = mm.max(v.abs());
            }
        }
        mm
    }

    /// Mehrotra's starting point: from `t = λ = 1` (and σ = 1 for soft rows) one affine Newton
    /// step, then the slacks and multipliers shifted to be positive and centred. False if the
    /// factorisation fails (the caller keeps the current iterate).
    fn initialize_mehrotra<const NA: usize, const NU: usize, const NZ: usize>(
        &mut self,
        qp: &OcpQp,
    ) -> bool {
        self.it.z.fill(0.0);
        self.it.z[..self.layout.nx].copy_from_slice(&qp.dx0);
        self.it.mu.fill(0.0);
        self.it.t.fill(1.0);
        self.it.lam.fill(1.0);
        self.it.sig.fill(1.0);
        self.it.t2.fill(1.0);
        self.it.lam2.fill(1.0);
        let _ = self.residuals::<NA, NU, NZ>();
        if !self.factor::<NA, NU, NZ>() {
            return false;
        }
        self.newton_step::<NA, NU, NZ>(Some((0.0, 0.0)));
        if !self
            .dir
            .dz
            .iter()
            .chain(&self.dir.dmu)
            .all(|v| v.is_finite())
        {
            return false;
        }
        for (z, dz) in self.it.z.iter_mut().zip(&self.dir.dz) {
            *z += dz;
        }
        for (v, dv) in self.it.mu.iter_mut().zip(&self.dir.dmu) {
            *v += dv;
        }
        let (mut t_min, mut l_min) = (f64::INFINITY, f64::INFINITY);
        for r in 0..self.layout.rows.len() {
            self.it.t[r] += self.dir.step.dt[r];
            self.it.lam[r] += self.dir.step.dlam[r];
            t_min = t_min.min(self.it.t[r]);
            l_min = l_min.min(self.it.lam[r]);
        }
        for s in 0..self.layout.n_soft {
            self.it.sig[s] += self.dir.step.dsig[s];
            self.it.t2[s] += self.dir.step.dt2[s];
            self.it.lam2[s] += self.dir.step.dlam2[s];
            t_min = t_min.min(self.it.t2[s]);
            l_min = l_min.min(self.it.lam2[s]);
        }
        let dt = (-1.5 * t_min).max(0.0);
        let dl = (-1.5 * l_min).max(0.0);
        let (mut prod, mut st, mut sl) = (0.0, 0.0, 0.0);
        let pairs = self
            .it
            .t
            .iter_mut()
            .zip(self.it.lam.iter_mut())
            .chain(self.it.t2.iter_mut().zip(self.it.lam2.iter_mut()));
        for (t, l) in pairs {
            *t += dt;
            *l += dl;
            prod += *t * *l;
            st += *t;
            sl += *l;
        }
        let (dt2, dl2) = if sl > 0.0 && st > 0.0 {
            (0.5 * prod / sl, 0.5 * prod / st)
        } else {
            (1.0, 1.0)
        };
        let pairs = self
            .it
            .t
            .iter_mut()
            .zip(self.it.lam.iter_mut())
            .chain(self.it.t2.iter_mut().zip(self.it.lam2.iter_mut()));
        for (t, l) in pairs {
            *t = (*t + dt2).max(1e-8);
            *l = (*l + dl2).max(1e-8);
        }
        true
    }

    /// The largest `α' ≤ alpha` (shortened by 0.7 at a time, at most 20 times) whose iterate
    /// keeps every complementarity product at least `γ` times their average: `γ` is the
    /// `neighborhood` setting, or half the current iterate's own ratio where that is smaller.
    fn neighborhood_step(&self, mut alpha: f64) -> f64 {
        let gamma = self.settings.neighborhood;
        let m = self.layout.rows.len() + self.layout.n_soft;
        if gamma <= 0.0 || m == 0 {
            return alpha;
        }
        // (smallest product, average product) at step a.
        let products = |a: f64| {
            let (mut sum, mut min) = (0.0, f64::INFINITY);
            for r in 0..self.layout.rows.len() {
                let p = (self.it.t[r] + a * self.dir.step.dt[r])
                    * (self.it.lam[r] + a * self.dir.step.dlam[r]);
                sum += p;
                min = min.min(p);
            }
            for s in 0..self.layout.n_soft {
                let p = (self.it.t2[s] + a * self.dir.step.dt2[s])
                    * (self.it.lam2[s] + a * self.dir.step.dlam2[s]);
                sum += p;
                min = min.min(p);
            }
            (min, sum / m as f64)
        };
        let (min, avg) = products(alpha);
        if min >= gamma * avg {
            return alpha;
        }
        // An iterate already outside the neighbourhood (after a restart, or a step that left it)
        // only has to keep half its own ratio: otherwise no step is long enough and the
        // iteration stalls where it is.
        let (min0, avg0) = products(0.0);
        let gamma = if avg0 > 0.0 {
            gamma.min(0.5 * min0 / avg0)
        } else {
            gamma
        };
        for _ in 0..20 {
            let (min, avg) = products(alpha);
            if min >= gamma * avg {
                break;
            }
            alpha *= 0.7;
        }
        alpha
    }

    /// Residuals at the current iterate; returns (max residual, average complementarity).
    fn residuals<const NA: usize, const NU: usize, const NZ: usize>(&mut self) -> (f64, f64) {
        let (na, nu) = self.dims::<NA, NU>();
        let (nzm, n) = (na + nu, self.layout.n);
        let mut worst: f64 = 0.0;
        for k in 0..=n {
            let nz = if self.layout.nv[k] > 0 { nzm } else { na };
            let zo = self.layout.z_off[k];
            let h = &self.data.hbase[k * nzm * nzm..];
            let z = &self.it.z[zo..zo + nz];
            for i in 0..nz {
                self.res.rd[zo + i] =
                    self.data.gbase[k * nzm + i] + dot2::<NA, NZ>(&h[i * nzm..i * nzm + nz], z);
            }
            if k < n {
                let a = &self.data.amat[k * na * nzm..];
                let at = &self.data.amat_t[k * na * nzm..];
                let mu_next = &self.it.mu[(k + 1) * na..(k + 2) * na];
                for &j in &self.layout.act[self.layout.act_off[k]..self.layout.act_off[k + 1]] {
                    self.res.rd[zo + j] += dot2::<NA, NZ>(&at[j * na..(j + 1) * na], mu_next);
                }
                let zn = self.layout.z_off[k + 1];
                for r in 0..na {
                    let s =
                        self.data.caug[k * na + r] + dot2::<NA, NZ>(&a[r * nzm..r * nzm + nz], z);
                    let v = s - self.it.z[zn + r];
                    self.res.rdyn[k * na + r] = v;
                    worst = worst.max(v.abs());
                }
            }
            if k >= 1 {
                for r in 0..na {
                    self.res.rd[zo + r] -= self.it.mu[k * na + r];
                }
            }
        }
        let mut comp = 0.0;
        for (r, row) in self.layout.rows.iter().enumerate() {
            let zo = self.layout.z_off[row.stage];
            row.axpy(self.it.lam[r], &mut self.res.rd[zo..]);
            let az = row.dot(&self.it.z[zo..]);
            comp += self.it.t[r] * self.it.lam[r];
            match row.soft {
                None => self.res.rp[r] = az + self.it.t[r] - self.data.rhs[r],
                Some(s) => {
                    self.res.rp[r] = az - self.it.sig[s] + self.it.t[r] - self.data.rhs[r];
                    self.res.rp2[s] = self.it.t2[s] - self.it.sig[s];
                    self.res.rsig[s] = self.data.l1[s] + self.data.l2h[s] * self.it.sig[s]
                        - self.it.lam[r]
                        - self.it.lam2[s];
                    comp += self.it.t2[s] * self.it.lam2[s];
                    worst = worst.max(self.res.rp2[s].abs()).max(self.res.rsig[s].abs());
                }
            }
            worst = worst.max(self.res.rp[r].abs());
        }
        // Stage 0's ξ is fixed: its stationarity rows are not conditions.
        for (i, v) in self.res.rd.iter().enumerate() {
            if i >= self.layout.na {
                worst = worst.max(v.abs());
            }
        }
        let m = self.layout.rows.len() + self.layout.n_soft;
        let mu_avg = if m > 0 { comp / m as f64 } else { 0.0 };
        (worst, mu_avg)
    }

    /// Barrier weights and the Riccati factorisation; false if a pivot is not positive.
    fn factor<const NA: usize, const NU: usize, const NZ: usize>(&mut self) -> bool {
        let (na, nu) = self.dims::<NA, NU>();
        let (nzm, n) = (na + nu, self.layout.n);
        self.fac.hbar.copy_from_slice(&self.data.hbase);
        for (r, row) in self.layout.rows.iter().enumerate() {
            self.fac.inv_t[r] = 1.0 / self.it.t[r];
            let w1 = self.it.lam[r] * self.fac.inv_t[r];
            let w = match row.soft {
                None => w1,
                Some(s) => {
                    self.fac.inv_t2[s] = 1.0 / self.it.t2[s];
                    let w2 = self.it.lam2[s] * self.fac.inv_t2[s];
                    w1 * (w2 + self.data.l2h[s]) / (self.data.l2h[s] + w1 + w2)
                }
            };
            let h = &mut self.fac.hbar[row.stage * nzm * nzm..];
            for a in 0..row.nnz {
                for b in 0..row.nnz {
                    h[row.idx[a] * nzm + row.idx[b]] += w * row.coef[a] * row.coef[b];
                }
            }
        }
        // P_N
        for i in 0..na {
            for j in 0..na {
                self.fac.pmat[n * na * na + i * na + j] =
                    self.fac.hbar[n * nzm * nzm + i * nzm + j];
            }
        }
        for k in (0..n).rev() {
            let nz = if self.layout.nv[k] > 0 { nzm } else { na };
            let nv = self.layout.nv[k];
            let at = &self.data.amat_t[k * na * nzm..(k + 1) * na * nzm];
            let p = &self.fac.pmat[(k + 1) * na * na..(k + 2) * na * na];
            let act = &self.layout.act[self.layout.act_off[k]..self.layout.act_off[k + 1]];
            // ap = Aᵀ P on the active columns (P symmetric: rows of P are its columns).
            for &j in act {
                let atj = &at[j * na..(j + 1) * na];
                for i in 0..na {
                    self.rec.ap[j * na + i] = dot2::<NA, NZ>(atj, &p[i * na..(i + 1) * na]);
                }
            }
            // M = H̃ + Aᵀ P A
            let h = &self.fac.hbar[k * nzm * nzm..];
            for i in 0..nz {
                self.rec.mmat[i * nzm..i * nzm + nz].copy_from_slice(&h[i * nzm..i * nzm + nz]);
            }
            for (ai, &i) in act.iter().enumerate() {
                let ati = &at[i * na..(i + 1) * na];
                for &j in &act[ai..] {
                    let v = dot2::<NA, NZ>(ati, &self.rec.ap[j * na..(j + 1) * na]);
                    self.rec.mmat[i * nzm + j] += v;
                    if i != j {
                        self.rec.mmat[j * nzm + i] += v;
                    }
                }
            }
            let pk = &mut self.fac.pmat[k * na * na..(k + 1) * na * na];
            if nv == 0 {
                for i in 0..na {
                    for j in 0..na {
                        pk[i * na + j] = self.rec.mmat[i * nzm + j];
                    }
                }
                continue;
            }
            let l = &mut self.fac.lchol[k * nu * nu..(k + 1) * nu * nu];
            for i in 0..nu {
                for j in 0..nu {
                    l[i * nu + j] = self.rec.mmat[(na + i) * nzm + na + j];
                }
                l[i * nu + i] += REGULARIZATION;
            }
            if !cholesky(l, nu) {
                return false;
            }
            // K = −R̂⁻¹ Ŝ, Ŝ = M[v, ξ] (solves with the factor: explicit inverses lose accuracy
            // when the barrier weights grow).
            let kk = &mut self.fac.kmat[k * nu * na..(k + 1) * nu * na];
            for c in 0..na {
                let mut col = [0.0; crate::ocp::MAX_DIM];
                for i in 0..nu {
                    col[i] = self.rec.mmat[(na + i) * nzm + c];
                }
                cholesky_solve(l, nu, &mut col[..nu]);
                for i in 0..nu {
                    kk[i * na + c] = -col[i];
                }
            }
            // P_k = M[ξ,ξ] + Ŝᵀ K
            for i in 0..na {
                for j in i..na {
                    let mut s = self.rec.mmat[i * nzm + j];
                    for v in 0..nu {
                        s += self.rec.mmat[(na + v) * nzm + i] * kk[v * na + j];
                    }
                    pk[i * na + j] = s;
                    pk[j * na + i] = s;
                }
            }
        }
        true
    }

    /// Linear terms of the Newton system for complementarity targets `rc` (given per row by
    /// `target`), then the Riccati solve and the recovery of the row steps into `out`.
    fn newton_step<const NA: usize, const NU: usize, const NZ: usize>(
        &mut self,
        corrector: Option<(f64, f64)>,
    ) {
        let (na, nu) = self.dims::<NA, NU>();
        let (nzm, n) = (na + nu, self.layout.n);
        self.rec.qbar.fill(0.0);
        for k in 0..=n {
            let nz = if self.layout.nv[k] > 0 { nzm } else { na };
            let zo = self.layout.z_off[k];
            self.rec.qbar[k * nzm..k * nzm + nz].copy_from_slice(&self.res.rd[zo..zo + nz]);
        }
        for (r, row) in self.layout.rows.iter().enumerate() {
            let rc1 = match corrector {
                None => self.it.t[r] * self.it.lam[r],
                Some((target, so)) if so != 0.0 => {
                    self.it.t[r] * self.it.lam[r] + so * self.dir.aff.dt[r] * self.dir.aff.dlam[r]
                        - target
                }
                Some((target, _)) => self.it.t[r] * self.it.lam[r] - target,
            };
            let e1 = (self.it.lam[r] * self.res.rp[r] - rc1) * self.fac.inv_t[r];
            self.rec.e1[r] = e1;
            let ee = match row.soft {
                None => e1,
                Some(s) => {
                    let rc2 = match corrector {
                        None => self.it.t2[s] * self.it.lam2[s],
                        Some((target, so)) if so != 0.0 => {
                            self.it.t2[s] * self.it.lam2[s]
                                + so * self.dir.aff.dt2[s] * self.dir.aff.dlam2[s]
                                - target
                        }
                        Some((target, _)) => self.it.t2[s] * self.it.lam2[s] - target,
                    };
                    let e2 = (self.it.lam2[s] * self.res.rp2[s] - rc2) * self.fac.inv_t2[s];
                    self.rec.e2[s] = e2;
                    let w1 = self.it.lam[r] * self.fac.inv_t[r];
                    let w2 = self.it.lam2[s] * self.fac.inv_t2[s];
                    let d = self.data.l2h[s] + w1 + w2;
                    e1 - w1 * (e1 + e2 - self.res.rsig[s]) / d
                }
            };
            row.axpy(ee, &mut self.rec.qbar[row.stage * nzm..]);
        }
        // Backward vector pass.
        for i in 0..na {
            self.rec.pvec[n * na + i] = self.rec.qbar[n * nzm + i];
        }
        for k in (0..n).rev() {
            let nz = if self.layout.nv[k] > 0 { nzm } else { na };
            let nv = self.layout.nv[k];
            let p = &self.fac.pmat[(k + 1) * na * na..];
            let b = &self.res.rdyn[k * na..(k + 1) * na];
            for i in 0..na {
                self.rec.wvec[i] =
                    self.rec.pvec[(k + 1) * na + i] + dot2::<NA, NZ>(&p[i * na..(i + 1) * na], b);
            }
            self.rec.mvec[..nz].copy_from_slice(&self.rec.qbar[k * nzm..k * nzm + nz]);
            let at = &self.data.amat_t[k * na * nzm..];
            for &j in &self.layout.act[self.layout.act_off[k]..self.layout.act_off[k + 1]] {
                self.rec.mvec[j] += dot2::<NA, NZ>(&at[j * na..(j + 1) * na], &self.rec.wvec[..na]);
            }
            if nv > 0 {
                let mut kf = [0.0; crate::ocp::MAX_DIM];
                kf[..nu].copy_from_slice(&self.rec.mvec[na..na + nu]);
                cholesky_solve(
                    &self.fac.lchol[k * nu * nu..(k + 1) * nu * nu],
                    nu,
                    &mut kf[..nu],
                );
                for i in 0..nu {
                    self.rec.kff[k * nu + i] = -kf[i];
                }
                let kk = &self.fac.kmat[k * nu * na..];
                for i in 0..na {
                    let mut s = self.rec.mvec[i];
                    for v in 0..nu {
                        s += kk[v * na + i] * self.rec.mvec[na + v];
                    }
                    self.rec.pvec[k * na + i] = s;
                }
            } else {
                self.rec.pvec[k * na..(k + 1) * na].copy_from_slice(&self.rec.mvec[..na]);
            }
        }
        // Forward pass.
        self.dir.dz[..na].fill(0.0);
        for k in 0..n {
            let nz = if self.layout.nv[k] > 0 { nzm } else { na };
            let nv = self.layout.nv[k];
            let zo = self.layout.z_off[k];
            if nv > 0 {
                let kk = &self.fac.kmat[k * nu * na..];
                for i in 0..nu {
                    let s = self.rec.kff[k * nu + i]
                        + dot2::<NA, NZ>(&kk[i * na..(i + 1) * na], &self.dir.dz[zo..zo + na]);
                    self.dir.dz[zo + na + i] = s;
                }
            }
            let a = &self.data.amat[k * na * nzm..];
            let zn = self.layout.z_off[k + 1];
            for r in 0..na {
                let s = self.res.rdyn[k * na + r]
                    + dot2::<NA, NZ>(&a[r * nzm..r * nzm + nz], &self.dir.dz[zo..zo + nz]);
                self.dir.dz[zn + r] = s;
            }
            // The dynamics multipliers only move with the combined step; the predictor needs
            // just the primal and row steps.
            if corrector.is_some() {
                let p = &self.fac.pmat[(k + 1) * na * na..];
                for r in 0..na {
                    let s = self.rec.pvec[(k + 1) * na + r]
                        + dot2::<NA, NZ>(&p[r * na..(r + 1) * na], &self.dir.dz[zn..zn + na]);
                    self.dir.dmu[(k + 1) * na + r] = s;
                }
            }
        }
        // Row steps.
        let out = if corrector.is_some() {
            &mut self.dir.step
        } else {
            &mut self.dir.aff
        };
        for (r, row) in self.layout.rows.iter().enumerate() {
            let adz = row.dot(&self.dir.dz[self.layout.z_off[row.stage]..]);
            let w1 = self.it.lam[r] * self.fac.inv_t[r];
            match row.soft {
                None => {
                    out.dt[r] = -self.res.rp[r] - adz;
                    out.dlam[r] = self.rec.e1[r] + w1 * adz;
                }
                Some(s) => {
                    let w2 = self.it.lam2[s] * self.fac.inv_t2[s];
                    let d = self.data.l2h[s] + w1 + w2;
                    let ds = (-self.res.rsig[s] + self.rec.e1[r] + self.rec.e2[s] + w1 * adz) / d;
                    out.dsig[s] = ds;
                    out.dt[r] = -self.res.rp[r] - adz + ds;
                    out.dlam[r] = self.rec.e1[r] + w1 * (adz - ds);
                    out.dt2[s] = -self.res.rp2[s] + ds;
                    out.dlam2[s] = self.rec.e2[s] - w2 * ds;
                }
            }
        }
    }

    fn max_step(&self, st: &RowStep) -> f64 {
        let mut alpha: f64 = 1.0;
        let mut limit = |v: f64, dv: f64| {
            if dv < 0.0 {
                alpha = alpha.min(-v / dv);
            }
        };
        for r in 0..self.layout.rows.len() {
            limit(self.it.t[r], st.dt[r]);
            limit(self.it.lam[r], st.dlam[r]);
        }
        for s in 0..self.layout.n_soft {
            limit(self.it.t2[s], st.dt2[s]);
            limit(self.it.lam2[s], st.dlam2[s]);
        }
        alpha
    }
}

/// `aᵀb` over the common length, unrolled when that length is one of the const sizes `A`, `B`
/// (0 = none).
#[inline(always)]
fn dot2<const A: usize, const B: usize>(a: &[f64], b: &[f64]) -> f64 {
    let len = a.len().min(b.len());
    if A > 0 && len == A {
        return dot_fixed::<A>(a, b);
    }
    if B > 0 && len == B {
        return dot_fixed::<B>(a, b);
    }
    dot(a, b)
}

#[inline(always)]
fn dot_fixed<const L: usize>(a: &[f64], b: &[f64]) -> f64 {
    match (a.first_chunk::<L>(), b.first_chunk::<L>()) {
        (Some(a), Some(b)) => {
            let mut s = 0.0;
            for i in 0..L {
                s += a[i] * b[i];
            }
            s
        }
        _ => dot(a, b),
    }
}

#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// In-place Cholesky factorisation `A = L Lᵀ` of an n × n row-major matrix (lower triangle
/// written); false if a pivot is not positive.
#[inline(always)]
fn cholesky(a: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if d.is_nan() || d <= 0.0 || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    true
}

/// Solves `L Lᵀ x = b` in place with the factor from [`cholesky`].
#[inline(always)]
fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
    if n == 2 {
        // The common case (two inputs), in registers.
        let (l00, l10, l11) = (l[0], l[2], l[3]);
        let y0 = b[0] / l00;
        let y1 = (b[1] - l10 * y0) / l11;
        let x1 = y1 / l11;
        b[0] = (y0 - l10 * x1) / l00;
        b[1] = x1;
        return;
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

impl QpBackend for RiccatiQp {
    const NAME: &'static str = "riccati";

    fn new(shape: &QpShape) -> Result<Self, crate::Error> {
        let (nx, nu, n, hc) = (shape.nx, shape.nu, shape.n, shape.hc);
        let na = nx + nu;
        let nzm = na + nu;
        let nv: Vec<usize> = (0..=n).map(|k| if k < hc { nu } else { 0 }).collect();
        let mut z_off = Vec::with_capacity(n + 2);
        let mut off = 0;
        for &v in &nv {
            z_off.push(off);
            off += na + v;
        }
        let nzt = off;
        // For k < Hc the augmented A has zero columns for p_k (the next state does not depend
        // on the previous input); afterwards every column of ξ is used.
        let mut act = Vec::new();
        let mut act_off = vec![0];
        for k in 0..=n {
            if k < n && nv[k] > 0 {
                act.extend(0..nx);
                act.extend(na..na + nu);
            } else {
                act.extend(0..na);
            }
            act_off.push(act.len());
        }
        let mut rows = Vec::with_capacity(shape.rows.len());
        let mut n_soft = 0;
        for spec in &shape.rows {
            let i = spec.component;
            let (idx, coef, nnz) = match spec.kind {
                RowKind::InputLower => ([na + i, 0], [-1.0, 0.0], 1),
                RowKind::InputUpper => ([na + i, 0], [1.0, 0.0], 1),
                RowKind::RateLower => ([na + i, nx + i], [-1.0, 1.0], 2),
                RowKind::RateUpper => ([na + i, nx + i], [1.0, -1.0], 2),
                RowKind::StateLower => ([i, 0], [-1.0, 0.0], 1),
                RowKind::StateUpper => ([i, 0], [1.0, 0.0], 1),
            };
            let soft = if spec.is_soft() {
                n_soft += 1;
                Some(n_soft - 1)
            } else {
                None
            };
            rows.push(IpmRow {
                stage: spec.stage,
                idx,
                coef,
                nnz,
                soft,
            });
        }
        let m = rows.len();
        // Allocated in the order of the flat workspace this was grouped from (the heap layout,
        // and with it the cache behaviour of the hot loops, stays as measured).
        let specs = shape.rows.clone();
        let amat = vec![0.0; n * na * nzm];
        let amat_t = vec![0.0; n * na * nzm];
        let ap = vec![0.0; nzm * na];
        let caug = vec![0.0; n * na];
        let hbase = vec![0.0; (n + 1) * nzm * nzm];
        let gbase = vec![0.0; (n + 1) * nzm];
        let rhs = vec![0.0; m];
        let l1 = vec![0.0; n_soft];
        let l2h = vec![0.0; n_soft];
        let scale = 1.0;
        let z = vec![0.0; nzt];
        let mu = vec![0.0; (n + 1) * na];
        let t = vec![0.0; m];
        let lam = vec![0.0; m];
        let sig = vec![0.0; n_soft];
        let t2 = vec![0.0; n_soft];
        let lam2 = vec![0.0; n_soft];
        let rd = vec![0.0; nzt];
        let rdyn = vec![0.0; n * na];
        let rp = vec![0.0; m];
        let rp2 = vec![0.0; n_soft];
        let rsig = vec![0.0; n_soft];
        let e1 = vec![0.0; m];
        let inv_t = vec![0.0; m];
        let inv_t2 = vec![0.0; n_soft];
        let e2 = vec![0.0; n_soft];
        let hbar = vec![0.0; (n + 1) * nzm * nzm];
        let qbar = vec![0.0; (n + 1) * nzm];
        let pmat = vec![0.0; (n + 1) * na * na];
        let pvec = vec![0.0; (n + 1) * na];
        let lchol = vec![0.0; n * nu * nu];
        let kmat = vec![0.0; n * nu * na];
        let kff = vec![0.0; n * nu];
        let mmat = vec![0.0; nzm * nzm];
        let wvec = vec![0.0; na];
        let mvec = vec![0.0; nzm];
        let dz = vec![0.0; nzt];
        let dmu = vec![0.0; (n + 1) * na];
        let aff = RowStep::new(m, n_soft);
        let step = RowStep::new(m, n_soft);
        let convexified = false;
        let pconv = vec![0.0; (n + 1) * na * na];
        let ap_conv = vec![0.0; nzm * na];
        let m_conv = vec![0.0; nzm * nzm];
        let hcurv = vec![0.0; (n + 1) * nzm * nzm];
        let hpen = vec![0.0; (n + 1) * nzm * nzm];
        Ok(Self {
            settings: IpmSettings::default(),
            layout: Layout {
                nx,
                nu,
                na,
                n,
                nv,
                z_off,
                rows,
                specs,
                n_soft,
                act,
                act_off,
            },
            data: StageData {
                amat,
                amat_t,
                caug,
                hbase,
                gbase,
                rhs,
                l1,
                l2h,
                scale,
            },
            it: Iterate {
                z,
                mu,
                t,
                lam,
                sig,
                t2,
                lam2,
            },
            res: Residuals {
                rd,
                rdyn,
                rp,
                rp2,
                rsig,
            },
            fac: Factor {
                hbar,
                pmat,
                lchol,
                kmat,
                inv_t,
                inv_t2,
            },
            rec: Recursion {
                ap,
                mmat,
                qbar,
                pvec,
                kff,
                wvec,
                mvec,
                e1,
                e2,
            },
            dir: Direction { dz, dmu, aff, step },
            conv: Convexification {
                convexified,
                pconv,
                ap_conv,
                m_conv,
                hcurv,
                weights: Weights::default(),
                hpen,
            },
        })
    }

    fn strongly_penalised(&self) -> bool {
        self.conv.weights.strongly_penalised()
    }

    fn solve(&mut self, qp: &OcpQp, sol: &mut QpSolution, deadline: Option<Instant>) -> QpStatus {
        // Size-specialised instances for the shipped models (kinematic bicycle: nx = 3, nu = 2;
        // actuated bicycle: nx = 5, nu = 2): the same code with the stage dimensions known at
        // compile time, so the small loops unroll. Any other size runs the generic instance.
        match (self.layout.na, self.layout.nu) {
            (5, 2) => self.run::<5, 2, 7>(qp, sol, deadline),
            (7, 2) => self.run::<7, 2, 9>(qp, sol, deadline),
            _ => self.run::<0, 0, 0>(qp, sol, deadline),
        }
    }
}

impl RiccatiQp {
    /// The interior-point iteration; `NA`, `NU` as in [`RiccatiQp::dims`], `NZ = NA + NU`
    /// (all 0 for the generic instance).
    fn run<const NA: usize, const NU: usize, const NZ: usize>(
        &mut self,
        qp: &OcpQp,
        sol: &mut QpSolution,
        deadline: Option<Instant>,
    ) -> QpStatus {
        self.load::<NA, NU>(qp);
        self.conv.convexified = false;
        self.conv.weights = Weights::default();
        if qp.use_curvature {
            self.load_curvature(qp);
            self.select_curvature();
            self.apply_curvature();
        }
        self.initialize(qp);
        let m = (self.layout.rows.len() + self.layout.n_soft) as f64;
        let mut status = QpStatus::IterationLimit;
        let mut iterations = 0;
        let (mut short_steps, mut restarted) = (0, false);
        let (mut best_res, mut since_best) = (f64::INFINITY, 0);
        for it in 0..=self.settings.max_iter {
            let (res, mu_avg) = self.residuals::<NA, NU, NZ>();
            if !res.is_finite() || !mu_avg.is_finite() {
                status = QpStatus::Failed;
                break;
            }
            if res <= self.settings.tol_residual && mu_avg <= self.settings.tol_mu {
                status = QpStatus::Solved;
                break;
            }
            // Once the complementarity is converged, the residual can stall at the rounding
            // floor of the data's scale: stop when it has not halved for five iterations.
            if mu_avg <= self.settings.tol_mu {
                if res < 0.5 * best_res {
                    best_res = res;
                    since_best = 0;
                } else {
                    since_best += 1;
                }
                if since_best >= 5 {
                    if res <= 1e3 * self.settings.tol_residual {
                        status = QpStatus::Solved;
                    }
                    break;
                }
            }
            if it == self.settings.max_iter {
                break;
            }
            if deadline.is_some_and(|d| Instant::now() >= d) {
                status = QpStatus::TimeLimit;
                break;
            }
            iterations += 1;
            if !self.factor::<NA, NU, NZ>() {
                // Near the solution the barrier weights overflow the pivots; an iterate that is
                // already accurate is kept.
                status = if res <= 1e2 * self.settings.tol_residual && mu_avg <= 1e-9 {
                    QpStatus::Solved
                } else {
                    QpStatus::Failed
                };
                break;
            }
            // Predictor (affine scaling) step.
            self.newton_step::<NA, NU, NZ>(None);
            let alpha_aff = self.max_step(&self.dir.aff);
            let mut comp_aff = 0.0;
            for r in 0..self.layout.rows.len() {
                comp_aff += (self.it.t[r] + alpha_aff * self.dir.aff.dt[r])
                    * (self.it.lam[r] + alpha_aff * self.dir.aff.dlam[r]);
            }
            for s in 0..self.layout.n_soft {
                comp_aff += (self.it.t2[s] + alpha_aff * self.dir.aff.dt2[s])
                    * (self.it.lam2[s] + alpha_aff * self.dir.aff.dlam2[s]);
            }
            let target = if m > 0.0 && mu_avg > 0.0 {
                let mu_aff = comp_aff / m;
                let sigma = (mu_aff / mu_avg).clamp(0.0, 1.0).powi(3);
                sigma * mu_avg
            } else {
                0.0
            };
            // Corrector.
            self.newton_step::<NA, NU, NZ>(Some((target, 1.0)));
            // Fraction to the boundary τ = max(0.995, 1 − μ): near the solution the steps become
            // (almost) full, so μ falls superlinearly and weakly active rows end accurate.
            let tau = 0.995_f64.max(1.0 - mu_avg);
            let alpha = (tau * self.max_step(&self.dir.step)).min(1.0);
            let alpha = self.neighborhood_step(alpha);
            short_steps = if alpha < 0.1 { short_steps + 1 } else { 0 };
            if !restarted && short_steps >= self.settings.restart_after.max(1) {
                restarted = true;
                short_steps = 0;
                if self.initialize_mehrotra::<NA, NU, NZ>(qp) {
                    continue;
                }
                self.initialize(qp);
                continue;
            }
            if !alpha.is_finite() || !self.dir.dz.iter().all(|v| v.is_finite()) {
                status = if res <= 1e2 * self.settings.tol_residual && mu_avg <= 1e-9 {
                    QpStatus::Solved
                } else {
                    QpStatus::Failed
                };
                break;
            }
            for (z, dz) in self.it.z.iter_mut().zip(&self.dir.dz) {
                *z += alpha * dz;
            }
            for (v, dv) in self.it.mu.iter_mut().zip(&self.dir.dmu) {
                *v += alpha * dv;
            }
            for r in 0..self.layout.rows.len() {
                self.it.t[r] += alpha * self.dir.step.dt[r];
                self.it.lam[r] += alpha * self.dir.step.dlam[r];
            }
            for s in 0..self.layout.n_soft {
                self.it.sig[s] += alpha * self.dir.step.dsig[s];
                self.it.t2[s] += alpha * self.dir.step.dt2[s];
                self.it.lam2[s] += alpha * self.dir.step.dlam2[s];
            }
        }
        let (nx, nu, na) = (self.layout.nx, self.layout.nu, self.layout.na);
        for k in 0..=self.layout.n {
            let zo = self.layout.z_off[k];
            sol.dx[k * nx..(k + 1) * nx].copy_from_slice(&self.it.z[zo..zo + nx]);
            if self.layout.nv[k] > 0 {
                sol.du[k * nu..(k + 1) * nu].copy_from_slice(&self.it.z[zo + na..zo + na + nu]);
            }
        }
        sol.max_multiplier = self.multipliers(sol);
        sol.iterations = iterations;
        if status != QpStatus::Failed && !(sol.dx.iter().chain(&sol.du).all(|v| v.is_finite())) {
            status = QpStatus::Failed;
        }
        status
    }
}
