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

use crate::qp::{OcpQp, QpBackend, QpShape, QpSolution, QpStatus, RowKind};

/// Iteration limit and tolerances of [`RiccatiQp`].
#[derive(Debug, Clone, Copy, PartialEq)]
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
}

impl Default for IpmSettings {
    fn default() -> Self {
        Self {
            max_iter: 50,
            tol_residual: 1e-9,
            tol_mu: 1e-10,
            initial_slack: 0.01,
            initial_complementarity: 0.01,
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
#[derive(Debug, Clone)]
pub struct RiccatiQp {
    settings: IpmSettings,
    nx: usize,
    nu: usize,
    na: usize,
    n: usize,
    nv: Vec<usize>,
    z_off: Vec<usize>,
    rows: Vec<IpmRow>,
    specs: Vec<crate::qp::RowSpec>,
    n_soft: usize,
    // problem data, augmented form
    amat: Vec<f64>,
    /// `A_kᵀ` (nz × na per stage), so columns of A are contiguous.
    amat_t: Vec<f64>,
    /// Columns of each stage's A that are not structurally zero, ascending.
    act: Vec<usize>,
    act_off: Vec<usize>,
    ap: Vec<f64>,
    caug: Vec<f64>,
    hbase: Vec<f64>,
    gbase: Vec<f64>,
    rhs: Vec<f64>,
    l1: Vec<f64>,
    l2h: Vec<f64>,
    // iterate
    z: Vec<f64>,
    mu: Vec<f64>,
    t: Vec<f64>,
    lam: Vec<f64>,
    sig: Vec<f64>,
    t2: Vec<f64>,
    lam2: Vec<f64>,
    // residuals
    rd: Vec<f64>,
    rdyn: Vec<f64>,
    rp: Vec<f64>,
    rp2: Vec<f64>,
    rsig: Vec<f64>,
    // Newton system
    e1: Vec<f64>,
    /// `1/t` and `1/t₂` of the current iterate (set by `factor`).
    inv_t: Vec<f64>,
    inv_t2: Vec<f64>,
    e2: Vec<f64>,
    hbar: Vec<f64>,
    qbar: Vec<f64>,
    pmat: Vec<f64>,
    pvec: Vec<f64>,
    lchol: Vec<f64>,
    kmat: Vec<f64>,
    kff: Vec<f64>,
    mmat: Vec<f64>,
    wvec: Vec<f64>,
    mvec: Vec<f64>,
    dz: Vec<f64>,
    dmu: Vec<f64>,
    aff: RowStep,
    step: RowStep,
}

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
            (self.na, self.nu)
        } else {
            debug_assert_eq!((NA, NU), (self.na, self.nu));
            (NA, NU)
        }
    }

    /// Loads `qp` into the augmented stage matrices.
    fn load<const NA: usize, const NU: usize>(&mut self, qp: &OcpQp) {
        let (na, nu) = self.dims::<NA, NU>();
        let (nx, nzm, n) = (na - nu, na + nu, self.n);
        for k in 0..n {
            let a = &mut self.amat[k * na * nzm..(k + 1) * na * nzm];
            a.fill(0.0);
            let has_input = self.nv[k] > 0;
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
            let at = &mut self.amat_t[k * na * nzm..(k + 1) * na * nzm];
            for r in 0..na {
                for c in 0..nzm {
                    at[c * na + r] = a[r * nzm + c];
                }
            }
            let ca = &mut self.caug[k * na..(k + 1) * na];
            ca.fill(0.0);
            ca[..nx].copy_from_slice(&qp.c[k * nx..(k + 1) * nx]);
        }
        for k in 0..=n {
            let h = &mut self.hbase[k * nzm * nzm..(k + 1) * nzm * nzm];
            let g = &mut self.gbase[k * nzm..(k + 1) * nzm];
            h.fill(0.0);
            g.fill(0.0);
            for i in 0..nx {
                h[i * nzm + i] = qp.hx[k * nx + i];
                g[i] = qp.gx[k * nx + i];
            }
            if self.nv[k] > 0 {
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
        for (r, spec) in self.rhs.iter_mut().zip(&self.specs) {
            *r = qp.row_rhs(spec, nx, nu);
        }
        for (row, spec) in self.rows.iter().zip(&self.specs) {
            if let Some(s) = row.soft {
                self.l1[s] = qp.l1[spec.component];
                self.l2h[s] = 2.0 * qp.l2[spec.component];
            }
        }
    }

    fn initialize(&mut self, qp: &OcpQp) {
        self.z.fill(0.0);
        self.z[..self.nx].copy_from_slice(&qp.dx0);
        self.mu.fill(0.0);
        let (t0, l0) = (
            self.settings.initial_slack,
            self.settings.initial_complementarity,
        );
        for (r, row) in self.rows.iter().enumerate() {
            let slack = self.rhs[r] - row.dot(&self.z[self.z_off[row.stage]..]);
            match row.soft {
                None => {
                    self.t[r] = slack.max(t0);
                    self.lam[r] = l0 / self.t[r];
                }
                Some(s) => {
                    self.sig[s] = (-slack).max(0.0) + t0;
                    self.t[r] = slack + self.sig[s];
                    self.t2[s] = self.sig[s];
                    self.lam[r] = l0 / self.t[r];
                    self.lam2[s] = l0 / self.t2[s];
                }
            }
        }
    }

    /// Residuals at the current iterate; returns (max residual, average complementarity).
    fn residuals<const NA: usize, const NU: usize, const NZ: usize>(&mut self) -> (f64, f64) {
        let (na, nu) = self.dims::<NA, NU>();
        let (nzm, n) = (na + nu, self.n);
        let mut worst: f64 = 0.0;
        for k in 0..=n {
            let nz = if self.nv[k] > 0 { nzm } else { na };
            let zo = self.z_off[k];
            let h = &self.hbase[k * nzm * nzm..];
            let z = &self.z[zo..zo + nz];
            for i in 0..nz {
                self.rd[zo + i] =
                    self.gbase[k * nzm + i] + dot2::<NA, NZ>(&h[i * nzm..i * nzm + nz], z);
            }
            if k < n {
                let a = &self.amat[k * na * nzm..];
                let at = &self.amat_t[k * na * nzm..];
                let mu_next = &self.mu[(k + 1) * na..(k + 2) * na];
                for &j in &self.act[self.act_off[k]..self.act_off[k + 1]] {
                    self.rd[zo + j] += dot2::<NA, NZ>(&at[j * na..(j + 1) * na], mu_next);
                }
                let zn = self.z_off[k + 1];
                for r in 0..na {
                    let s = self.caug[k * na + r] + dot2::<NA, NZ>(&a[r * nzm..r * nzm + nz], z);
                    let v = s - self.z[zn + r];
                    self.rdyn[k * na + r] = v;
                    worst = worst.max(v.abs());
                }
            }
            if k >= 1 {
                for r in 0..na {
                    self.rd[zo + r] -= self.mu[k * na + r];
                }
            }
        }
        let mut comp = 0.0;
        for (r, row) in self.rows.iter().enumerate() {
            let zo = self.z_off[row.stage];
            row.axpy(self.lam[r], &mut self.rd[zo..]);
            let az = row.dot(&self.z[zo..]);
            comp += self.t[r] * self.lam[r];
            match row.soft {
                None => self.rp[r] = az + self.t[r] - self.rhs[r],
                Some(s) => {
                    self.rp[r] = az - self.sig[s] + self.t[r] - self.rhs[r];
                    self.rp2[s] = self.t2[s] - self.sig[s];
                    self.rsig[s] =
                        self.l1[s] + self.l2h[s] * self.sig[s] - self.lam[r] - self.lam2[s];
                    comp += self.t2[s] * self.lam2[s];
                    worst = worst.max(self.rp2[s].abs()).max(self.rsig[s].abs());
                }
            }
            worst = worst.max(self.rp[r].abs());
        }
        // Stage 0's ξ is fixed: its stationarity rows are not conditions.
        for (i, v) in self.rd.iter().enumerate() {
            if i >= self.na {
                worst = worst.max(v.abs());
            }
        }
        let m = self.rows.len() + self.n_soft;
        let mu_avg = if m > 0 { comp / m as f64 } else { 0.0 };
        (worst, mu_avg)
    }

    /// Barrier weights and the Riccati factorisation; false if a pivot is not positive.
    fn factor<const NA: usize, const NU: usize, const NZ: usize>(&mut self) -> bool {
        let (na, nu) = self.dims::<NA, NU>();
        let (nzm, n) = (na + nu, self.n);
        self.hbar.copy_from_slice(&self.hbase);
        for (r, row) in self.rows.iter().enumerate() {
            self.inv_t[r] = 1.0 / self.t[r];
            let w1 = self.lam[r] * self.inv_t[r];
            let w = match row.soft {
                None => w1,
                Some(s) => {
                    self.inv_t2[s] = 1.0 / self.t2[s];
                    let w2 = self.lam2[s] * self.inv_t2[s];
                    w1 * (w2 + self.l2h[s]) / (self.l2h[s] + w1 + w2)
                }
            };
            let h = &mut self.hbar[row.stage * nzm * nzm..];
            for a in 0..row.nnz {
                for b in 0..row.nnz {
                    h[row.idx[a] * nzm + row.idx[b]] += w * row.coef[a] * row.coef[b];
                }
            }
        }
        // P_N
        for i in 0..na {
            for j in 0..na {
                self.pmat[n * na * na + i * na + j] = self.hbar[n * nzm * nzm + i * nzm + j];
            }
        }
        for k in (0..n).rev() {
            let nz = if self.nv[k] > 0 { nzm } else { na };
            let nv = self.nv[k];
            let at = &self.amat_t[k * na * nzm..(k + 1) * na * nzm];
            let p = &self.pmat[(k + 1) * na * na..(k + 2) * na * na];
            let act = &self.act[self.act_off[k]..self.act_off[k + 1]];
            // ap = Aᵀ P on the active columns (P symmetric: rows of P are its columns).
            for &j in act {
                let atj = &at[j * na..(j + 1) * na];
                for i in 0..na {
                    self.ap[j * na + i] = dot2::<NA, NZ>(atj, &p[i * na..(i + 1) * na]);
                }
            }
            // M = H̃ + Aᵀ P A
            let h = &self.hbar[k * nzm * nzm..];
            for i in 0..nz {
                self.mmat[i * nzm..i * nzm + nz].copy_from_slice(&h[i * nzm..i * nzm + nz]);
            }
            for (ai, &i) in act.iter().enumerate() {
                let ati = &at[i * na..(i + 1) * na];
                for &j in &act[ai..] {
                    let v = dot2::<NA, NZ>(ati, &self.ap[j * na..(j + 1) * na]);
                    self.mmat[i * nzm + j] += v;
                    if i != j {
                        self.mmat[j * nzm + i] += v;
                    }
                }
            }
            let pk = &mut self.pmat[k * na * na..(k + 1) * na * na];
            if nv == 0 {
                for i in 0..na {
                    for j in 0..na {
                        pk[i * na + j] = self.mmat[i * nzm + j];
                    }
                }
                continue;
            }
            let l = &mut self.lchol[k * nu * nu..(k + 1) * nu * nu];
            for i in 0..nu {
                for j in 0..nu {
                    l[i * nu + j] = self.mmat[(na + i) * nzm + na + j];
                }
                l[i * nu + i] += REGULARIZATION;
            }
            if !cholesky(l, nu) {
                return false;
            }
            // K = −R̂⁻¹ Ŝ, Ŝ = M[v, ξ] (solves with the factor: explicit inverses lose accuracy
            // when the barrier weights grow).
            let kk = &mut self.kmat[k * nu * na..(k + 1) * nu * na];
            for c in 0..na {
                let mut col = [0.0; crate::ocp::MAX_DIM];
                for i in 0..nu {
                    col[i] = self.mmat[(na + i) * nzm + c];
                }
                cholesky_solve(l, nu, &mut col[..nu]);
                for i in 0..nu {
                    kk[i * na + c] = -col[i];
                }
            }
            // P_k = M[ξ,ξ] + Ŝᵀ K
            for i in 0..na {
                for j in i..na {
                    let mut s = self.mmat[i * nzm + j];
                    for v in 0..nu {
                        s += self.mmat[(na + v) * nzm + i] * kk[v * na + j];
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
        let (nzm, n) = (na + nu, self.n);
        self.qbar.fill(0.0);
        for k in 0..=n {
            let nz = if self.nv[k] > 0 { nzm } else { na };
            let zo = self.z_off[k];
            self.qbar[k * nzm..k * nzm + nz].copy_from_slice(&self.rd[zo..zo + nz]);
        }
        for (r, row) in self.rows.iter().enumerate() {
            let rc1 = match corrector {
                None => self.t[r] * self.lam[r],
                Some((target, so)) => {
                    self.t[r] * self.lam[r] + so * self.aff.dt[r] * self.aff.dlam[r] - target
                }
            };
            let e1 = (self.lam[r] * self.rp[r] - rc1) * self.inv_t[r];
            self.e1[r] = e1;
            let ee = match row.soft {
                None => e1,
                Some(s) => {
                    let rc2 = match corrector {
                        None => self.t2[s] * self.lam2[s],
                        Some((target, so)) => {
                            self.t2[s] * self.lam2[s] + so * self.aff.dt2[s] * self.aff.dlam2[s]
                                - target
                        }
                    };
                    let e2 = (self.lam2[s] * self.rp2[s] - rc2) * self.inv_t2[s];
                    self.e2[s] = e2;
                    let w1 = self.lam[r] * self.inv_t[r];
                    let w2 = self.lam2[s] * self.inv_t2[s];
                    let d = self.l2h[s] + w1 + w2;
                    e1 - w1 * (e1 + e2 - self.rsig[s]) / d
                }
            };
            row.axpy(ee, &mut self.qbar[row.stage * nzm..]);
        }
        // Backward vector pass.
        for i in 0..na {
            self.pvec[n * na + i] = self.qbar[n * nzm + i];
        }
        for k in (0..n).rev() {
            let nz = if self.nv[k] > 0 { nzm } else { na };
            let nv = self.nv[k];
            let p = &self.pmat[(k + 1) * na * na..];
            let b = &self.rdyn[k * na..(k + 1) * na];
            for i in 0..na {
                self.wvec[i] =
                    self.pvec[(k + 1) * na + i] + dot2::<NA, NZ>(&p[i * na..(i + 1) * na], b);
            }
            self.mvec[..nz].copy_from_slice(&self.qbar[k * nzm..k * nzm + nz]);
            let at = &self.amat_t[k * na * nzm..];
            for &j in &self.act[self.act_off[k]..self.act_off[k + 1]] {
                self.mvec[j] += dot2::<NA, NZ>(&at[j * na..(j + 1) * na], &self.wvec[..na]);
            }
            if nv > 0 {
                let mut kf = [0.0; crate::ocp::MAX_DIM];
                kf[..nu].copy_from_slice(&self.mvec[na..na + nu]);
                cholesky_solve(
                    &self.lchol[k * nu * nu..(k + 1) * nu * nu],
                    nu,
                    &mut kf[..nu],
                );
                for i in 0..nu {
                    self.kff[k * nu + i] = -kf[i];
                }
                let kk = &self.kmat[k * nu * na..];
                for i in 0..na {
                    let mut s = self.mvec[i];
                    for v in 0..nu {
                        s += kk[v * na + i] * self.mvec[na + v];
                    }
                    self.pvec[k * na + i] = s;
                }
            } else {
                self.pvec[k * na..(k + 1) * na].copy_from_slice(&self.mvec[..na]);
            }
        }
        // Forward pass.
        self.dz[..na].fill(0.0);
        for k in 0..n {
            let nz = if self.nv[k] > 0 { nzm } else { na };
            let nv = self.nv[k];
            let zo = self.z_off[k];
            if nv > 0 {
                let kk = &self.kmat[k * nu * na..];
                for i in 0..nu {
                    let s = self.kff[k * nu + i]
                        + dot2::<NA, NZ>(&kk[i * na..(i + 1) * na], &self.dz[zo..zo + na]);
                    self.dz[zo + na + i] = s;
                }
            }
            let a = &self.amat[k * na * nzm..];
            let zn = self.z_off[k + 1];
            for r in 0..na {
                let s = self.rdyn[k * na + r]
                    + dot2::<NA, NZ>(&a[r * nzm..r * nzm + nz], &self.dz[zo..zo + nz]);
                self.dz[zn + r] = s;
            }
            // The dynamics multipliers only move with the combined step; the predictor needs
            // just the primal and row steps.
            if corrector.is_some() {
                let p = &self.pmat[(k + 1) * na * na..];
                for r in 0..na {
                    let s = self.pvec[(k + 1) * na + r]
                        + dot2::<NA, NZ>(&p[r * na..(r + 1) * na], &self.dz[zn..zn + na]);
                    self.dmu[(k + 1) * na + r] = s;
                }
            }
        }
        // Row steps.
        let out = if corrector.is_some() {
            &mut self.step
        } else {
            &mut self.aff
        };
        for (r, row) in self.rows.iter().enumerate() {
            let adz = row.dot(&self.dz[self.z_off[row.stage]..]);
            let w1 = self.lam[r] * self.inv_t[r];
            match row.soft {
                None => {
                    out.dt[r] = -self.rp[r] - adz;
                    out.dlam[r] = self.e1[r] + w1 * adz;
                }
                Some(s) => {
                    let w2 = self.lam2[s] * self.inv_t2[s];
                    let d = self.l2h[s] + w1 + w2;
                    let ds = (-self.rsig[s] + self.e1[r] + self.e2[s] + w1 * adz) / d;
                    out.dsig[s] = ds;
                    out.dt[r] = -self.rp[r] - adz + ds;
                    out.dlam[r] = self.e1[r] + w1 * (adz - ds);
                    out.dt2[s] = -self.rp2[s] + ds;
                    out.dlam2[s] = self.e2[s] - w2 * ds;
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
        for r in 0..self.rows.len() {
            limit(self.t[r], st.dt[r]);
            limit(self.lam[r], st.dlam[r]);
        }
        for s in 0..self.n_soft {
            limit(self.t2[s], st.dt2[s]);
            limit(self.lam2[s], st.dlam2[s]);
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

    fn new(shape: &QpShape) -> Result<Self, crate::NmpcError> {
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
        Ok(Self {
            settings: IpmSettings::default(),
            nx,
            nu,
            na,
            n,
            nv,
            z_off,
            rows,
            specs: shape.rows.clone(),
            n_soft,
            amat: vec![0.0; n * na * nzm],
            amat_t: vec![0.0; n * na * nzm],
            act,
            act_off,
            ap: vec![0.0; nzm * na],
            caug: vec![0.0; n * na],
            hbase: vec![0.0; (n + 1) * nzm * nzm],
            gbase: vec![0.0; (n + 1) * nzm],
            rhs: vec![0.0; m],
            l1: vec![0.0; n_soft],
            l2h: vec![0.0; n_soft],
            z: vec![0.0; nzt],
            mu: vec![0.0; (n + 1) * na],
            t: vec![0.0; m],
            lam: vec![0.0; m],
            sig: vec![0.0; n_soft],
            t2: vec![0.0; n_soft],
            lam2: vec![0.0; n_soft],
            rd: vec![0.0; nzt],
            rdyn: vec![0.0; n * na],
            rp: vec![0.0; m],
            rp2: vec![0.0; n_soft],
            rsig: vec![0.0; n_soft],
            e1: vec![0.0; m],
            inv_t: vec![0.0; m],
            inv_t2: vec![0.0; n_soft],
            e2: vec![0.0; n_soft],
            hbar: vec![0.0; (n + 1) * nzm * nzm],
            qbar: vec![0.0; (n + 1) * nzm],
            pmat: vec![0.0; (n + 1) * na * na],
            pvec: vec![0.0; (n + 1) * na],
            lchol: vec![0.0; n * nu * nu],
            kmat: vec![0.0; n * nu * na],
            kff: vec![0.0; n * nu],
            mmat: vec![0.0; nzm * nzm],
            wvec: vec![0.0; na],
            mvec: vec![0.0; nzm],
            dz: vec![0.0; nzt],
            dmu: vec![0.0; (n + 1) * na],
            aff: RowStep::new(m, n_soft),
            step: RowStep::new(m, n_soft),
        })
    }

    fn solve(&mut self, qp: &OcpQp, sol: &mut QpSolution, deadline: Option<Instant>) -> QpStatus {
        // Size-specialised instances for the shipped models (kinematic bicycle: nx = 3, nu = 2;
        // actuated bicycle: nx = 5, nu = 2): the same code with the stage dimensions known at
        // compile time, so the small loops unroll. Any other size runs the generic instance.
        match (self.na, self.nu) {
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
        self.initialize(qp);
        let m = (self.rows.len() + self.n_soft) as f64;
        let mut status = QpStatus::IterationLimit;
        let mut iterations = 0;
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
            let alpha_aff = self.max_step(&self.aff);
            let mut comp_aff = 0.0;
            for r in 0..self.rows.len() {
                comp_aff += (self.t[r] + alpha_aff * self.aff.dt[r])
                    * (self.lam[r] + alpha_aff * self.aff.dlam[r]);
            }
            for s in 0..self.n_soft {
                comp_aff += (self.t2[s] + alpha_aff * self.aff.dt2[s])
                    * (self.lam2[s] + alpha_aff * self.aff.dlam2[s]);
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
            let alpha = (0.995 * self.max_step(&self.step)).min(1.0);
            if !alpha.is_finite() || !self.dz.iter().all(|v| v.is_finite()) {
                status = if res <= 1e2 * self.settings.tol_residual && mu_avg <= 1e-9 {
                    QpStatus::Solved
                } else {
                    QpStatus::Failed
                };
                break;
            }
            for (z, dz) in self.z.iter_mut().zip(&self.dz) {
                *z += alpha * dz;
            }
            for (v, dv) in self.mu.iter_mut().zip(&self.dmu) {
                *v += alpha * dv;
            }
            for r in 0..self.rows.len() {
                self.t[r] += alpha * self.step.dt[r];
                self.lam[r] += alpha * self.step.dlam[r];
            }
            for s in 0..self.n_soft {
                self.sig[s] += alpha * self.step.dsig[s];
                self.t2[s] += alpha * self.step.dt2[s];
                self.lam2[s] += alpha * self.step.dlam2[s];
            }
        }
        let (nx, nu, na) = (self.nx, self.nu, self.na);
        for k in 0..=self.n {
            let zo = self.z_off[k];
            sol.dx[k * nx..(k + 1) * nx].copy_from_slice(&self.z[zo..zo + nx]);
            if self.nv[k] > 0 {
                sol.du[k * nu..(k + 1) * nu].copy_from_slice(&self.z[zo + na..zo + na + nu]);
            }
        }
        let mut mm: f64 = 0.0;
        for k in 1..=self.n {
            for i in 0..nx {
                mm = mm.max(self.mu[k * na + i].abs());
            }
        }
        sol.max_multiplier = mm;
        sol.iterations = iterations;
        if status != QpStatus::Failed && !(sol.dx.iter().chain(&sol.du).all(|v| v.is_finite())) {
            status = QpStatus::Failed;
        }
        status
    }
}
