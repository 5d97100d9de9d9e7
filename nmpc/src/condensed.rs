//! The condensed QP back end for short horizons: the states eliminated through the linearised
//! dynamics (full condensing), the dense QP in the inputs alone solved by the dual active-set
//! method of Goldfarb and Idnani.
//!
//! With `Δx_k = e_k + G_k U`, `U = (Δu_0, …, Δu_{Hc−1})` (forward through the dynamics:
//! `e_0 = dx0`, `G_0 = 0`, `e_{k+1} = A_k e_k + c_k`, `G_{k+1} = A_k G_k + B_k E_{j(k)}`), the
//! stage-wise QP of [`crate::qp`] becomes `min ½ Uᵀ H U + gᵀ U` subject to the input box and
//! rate rows, which act on `U` directly. The dual method starts from the unconstrained minimum
//! `−H⁻¹g` and adds the most violated row until none is violated, dropping a row whose
//! multiplier would turn negative (Goldfarb & Idnani 1983, "A numerically stable dual method for
//! solving strictly convex quadratic programs"; the factors `J = L⁻ᵀ Q` and `R` updated by
//! Givens rotations). Its work is set by the rows that end active, not by a path to the
//! solution: a QP with no active row costs one Cholesky factorisation, and each active row one
//! `O(n²)` update, `n = Hc·n_u`. Condensing costs `O(N n_x n²)`, so this back end is for short
//! horizons (acados's own fastest setting at N = 10 is full condensing); the Riccati interior
//! point ([`crate::RiccatiQp`]) is linear in N.
//!
//! Soft state bounds would add a slack per row and a state row per stage, which condensing
//! makes dense; the back end rejects shapes with them ([`crate::Error::QpSetup`]).
//!
//! With [`OcpQp::use_curvature`] the stage curvature enters with the weight β and the rows at
//! their bound with the penalty ρ of `docs/nmpc.md` §3, chosen the same way: the largest
//! β ∈ {1, ½, ¼, ⅛, 1/16}, each with ρ = 10² then 10⁴, for which the condensed Hessian is
//! positive definite (its Cholesky pivots at least 10⁻⁸ of its largest diagonal entry), else
//! Gauss–Newton. The equations are in `docs/nmpc.md` §6.

use std::time::Instant;

use crate::Error;
use crate::qp::{
    ACTIVE_SLACK, Convexification, OcpQp, QpBackend, QpShape, QpSolution, QpStatus, RowKind,
};

/// One inequality row `nᵀU ≥ b` in the dual method's form: `sign·(U[col] − U[prev])` with
/// `prev` the previous input's column for a rate row.
#[derive(Debug, Clone, Copy)]
struct Row {
    /// Whether the row bounds a rate (else an input).
    rate: bool,
    /// Column of `Δu_j,i` in `U`.
    col: usize,
    /// Column of `Δu_{j−1},i` for a rate row with `j ≥ 1`.
    prev: Option<usize>,
    /// +1 for a lower bound, −1 for an upper bound.
    sign: f64,
}

impl Row {
    /// `nᵀv`.
    fn dot(&self, v: &[f64]) -> f64 {
        let p = self.prev.map_or(0.0, |p| v[p]);
        self.sign * (v[self.col] - p)
    }

    /// `b` of `nᵀU ≥ b` in `qp`.
    fn rhs(&self, qp: &OcpQp) -> f64 {
        let c = self.col;
        match (self.rate, self.sign > 0.0) {
            (false, true) => qp.u_lo[c],
            (false, false) => -qp.u_hi[c],
            (true, true) => qp.r_lo[c],
            (true, false) => -qp.r_hi[c],
        }
    }
}

/// The condensed dense QP back end (module docs). Built once per [`QpShape`]; `solve` does not
/// allocate.
#[derive(Debug, Clone)]
pub struct CondensedQp {
    nx: usize,
    nu: usize,
    n: usize,
    hc: usize,
    /// Number of inputs in `U` (`Hc·n_u`).
    nv: usize,
    rows: Vec<Row>,
    /// `G_k`, (N + 1) blocks of nx × nv, and `e_k`, (N + 1) × nx.
    g: Vec<f64>,
    e: Vec<f64>,
    /// The Gauss–Newton Hessian and gradient, the curvature's parts, the active rows' penalty
    /// (nv × nv each, nv).
    h_gn: Vec<f64>,
    q_gn: Vec<f64>,
    h_curv: Vec<f64>,
    q_curv: Vec<f64>,
    h_pen: Vec<f64>,
    /// The Hessian and gradient solved, their Cholesky factor (lower, row-major).
    h: Vec<f64>,
    q: Vec<f64>,
    l: Vec<f64>,
    /// The dual method's state: `J` (nv × nv, column-major), `R` (upper triangular,
    /// column-major over the active rows), the active rows, their multipliers, the primal
    /// iterate and scratch.
    j: Vec<f64>,
    r: Vec<f64>,
    active: Vec<usize>,
    mult: Vec<f64>,
    x: Vec<f64>,
    d: Vec<f64>,
    z: Vec<f64>,
    rr: Vec<f64>,
    /// Rows' right-hand sides `b` of `nᵀU ≥ b`.
    b: Vec<f64>,
    /// Curvature scratch: `C_xx G_k` (nx × nv) and `C_ux G_k` (nu × nv).
    t: Vec<f64>,
    v: Vec<f64>,
    /// The curvature's weight and the active rows' penalty of the last QP.
    weights: Convexification,
    /// Iterations of the last dual active-set solve.
    iterations: usize,
}

/// The condensed Hessian counts as positive definite when every Cholesky pivot is at least this
/// times its largest diagonal entry (or 1).
const PIVOT_TOL: f64 = 1e-8;
/// A row counts as violated when `nᵀU − b` is below this times `max(1, |b|)`.
const FEAS_TOL: f64 = 1e-12;

impl QpBackend for CondensedQp {
    const NAME: &'static str = "condensed";

    fn new(shape: &QpShape) -> Result<Self, Error> {
        let (nx, nu, n, hc) = (shape.nx, shape.nu, shape.n, shape.hc);
        if shape.n_soft() > 0 {
            return Err(Error::QpSetup(
                "the condensed QP back end does not take soft state bounds (use riccati or \
                 clarabel)"
                    .into(),
            ));
        }
        let nv = hc * nu;
        let rows = shape
            .rows
            .iter()
            .map(|spec| {
                let col = spec.stage * nu + spec.component;
                let rate = matches!(spec.kind, RowKind::RateLower | RowKind::RateUpper);
                Row {
                    rate,
                    col,
                    prev: (rate && spec.stage >= 1).then(|| col - nu),
                    sign: match spec.kind {
                        RowKind::InputLower | RowKind::RateLower => 1.0,
                        _ => -1.0,
                    },
                }
            })
            .collect::<Vec<_>>();
        let m = rows.len();
        let sq = nv * nv;
        Ok(Self {
            nx,
            nu,
            n,
            hc,
            nv,
            rows,
            g: vec![0.0; (n + 1) * nx * nv],
            e: vec![0.0; (n + 1) * nx],
            h_gn: vec![0.0; sq],
            q_gn: vec![0.0; nv],
            h_curv: vec![0.0; sq],
            q_curv: vec![0.0; nv],
            h_pen: vec![0.0; sq],
            h: vec![0.0; sq],
            q: vec![0.0; nv],
            l: vec![0.0; sq],
            j: vec![0.0; sq],
            r: vec![0.0; sq],
            active: Vec::with_capacity(nv),
            mult: vec![0.0; nv],
            x: vec![0.0; nv],
            d: vec![0.0; nv],
            z: vec![0.0; nv],
            rr: vec![0.0; nv],
            b: vec![0.0; m],
            t: vec![0.0; nx * nv],
            v: vec![0.0; nu * nv],
            weights: Convexification::default(),
            iterations: 0,
        })
    }

    fn strongly_penalised(&self) -> bool {
        self.weights.strongly_penalised()
    }

    fn solve(&mut self, qp: &OcpQp, sol: &mut QpSolution, deadline: Option<Instant>) -> QpStatus {
        self.condense(qp);
        self.weights = Convexification::default();
        if qp.use_curvature {
            self.condense_curvature(qp);
            self.penalise_active(qp);
            self.weights = Convexification::select(|beta, rho| {
                self.assemble(beta, rho);
                self.factor()
            });
        }
        if self.weights.beta == 0.0 {
            self.assemble(0.0, 0.0);
            if !self.factor() {
                return QpStatus::Failed;
            }
        }
        for (b, row) in self.b.iter_mut().zip(&self.rows) {
            *b = row.rhs(qp);
        }
        let status = self.dual_active_set(deadline);
        if matches!(status, QpStatus::Failed) {
            return status;
        }
        self.expand(qp, sol);
        if !sol.dx.iter().chain(&sol.du).all(|v| v.is_finite()) {
            return QpStatus::Failed;
        }
        status
    }
}

impl CondensedQp {
    /// `G_k`, `e_k` and the Gauss–Newton Hessian and gradient (module docs).
    fn condense(&mut self, qp: &OcpQp) {
        let (nx, nu, n, nv) = (self.nx, self.nu, self.n, self.nv);
        let blk = nx * nv;
        self.g[..blk].fill(0.0);
        self.e[..nx].copy_from_slice(&qp.dx0);
        for k in 0..n {
            let (done, next) = self.g.split_at_mut((k + 1) * blk);
            let (gk, gn) = (&done[k * blk..], &mut next[..blk]);
            let a = &qp.a[k * nx * nx..(k + 1) * nx * nx];
            let bm = &qp.b[k * nx * nu..(k + 1) * nx * nu];
            let j = k.min(self.hc - 1);
            // Columns of inputs 0..=j can be non-zero in G_{k+1}.
            let cols = (j + 1) * nu;
            for r in 0..nx {
                let row = &mut gn[r * nv..(r + 1) * nv];
                row.fill(0.0);
                for s in 0..nx {
                    let ars = a[r * nx + s];
                    if ars != 0.0 {
                        for (o, v) in row[..cols].iter_mut().zip(&gk[s * nv..s * nv + cols]) {
                            *o += ars * v;
                        }
                    }
                }
                for i in 0..nu {
                    row[j * nu + i] += bm[r * nu + i];
                }
                let mut s = qp.c[k * nx + r];
                for t in 0..nx {
                    s += a[r * nx + t] * self.e[k * nx + t];
                }
                self.e[(k + 1) * nx + r] = s;
            }
        }
        // H = Σ_k G_kᵀ diag(hx_k) G_k + input and rate terms; g likewise.
        self.h_gn.fill(0.0);
        self.q_gn.fill(0.0);
        for k in 1..=n {
            let cols = (k.min(self.hc)) * nu;
            for r in 0..nx {
                let w = qp.hx[k * nx + r];
                let gr = &self.g[k * blk + r * nv..k * blk + r * nv + cols];
                let lin = w * self.e[k * nx + r] + qp.gx[k * nx + r];
                for (c, gc) in gr.iter().enumerate() {
                    self.q_gn[c] += lin * gc;
                    if w != 0.0 && *gc != 0.0 {
                        let wg = w * gc;
                        for (h, gd) in self.h_gn[c * nv..c * nv + cols].iter_mut().zip(gr) {
                            *h += wg * gd;
                        }
                    }
                }
            }
        }
        for jj in 0..self.hc {
            for i in 0..nu {
                let c = jj * nu + i;
                self.h_gn[c * nv + c] += qp.hu[i] + qp.hr[i];
                self.q_gn[c] += qp.gu[c] + qp.gr[c];
                if jj >= 1 {
                    let p = c - nu;
                    self.h_gn[p * nv + p] += qp.hr[i];
                    self.h_gn[c * nv + p] -= qp.hr[i];
                    self.h_gn[p * nv + c] -= qp.hr[i];
                    self.q_gn[p] -= qp.gr[c];
                }
            }
        }
    }

    /// The curvature's condensed Hessian `Σ_k W_kᵀ C_k W_k` and gradient `Σ_k W_kᵀ C_k w_k`,
    /// `W_k = [G_k; E_{j(k)}]`, `w_k = [e_k; 0]`: with `C_k = [C_xx C_xu; C_ux C_uu]`,
    /// `G_kᵀ C_xx G_k`, the cross terms `(C_ux G_k)` in the rows and columns of input `j(k)`, and
    /// `C_uu` on its diagonal block.
    fn condense_curvature(&mut self, qp: &OcpQp) {
        let (nx, nu, nv) = (self.nx, self.nu, self.nv);
        let nz = nx + nu;
        let blk = nx * nv;
        self.h_curv.fill(0.0);
        self.q_curv.fill(0.0);
        for k in 0..self.n {
            let c = &qp.curvature[k * nz * nz..(k + 1) * nz * nz];
            let g = &self.g[k * blk..(k + 1) * blk];
            let e = &self.e[k * nx..(k + 1) * nx];
            let ju = k.min(self.hc - 1) * nu;
            // Inputs 0..k can act on Δx_k.
            let cols = k.min(self.hc) * nu;
            // T = C_xx G_k (nx × cols), V = C_ux G_k (nu × cols).
            for a in 0..nz {
                let out = if a < nx {
                    &mut self.t[a * nv..a * nv + cols]
                } else {
                    &mut self.v[(a - nx) * nv..(a - nx) * nv + cols]
                };
                out.fill(0.0);
                for s2 in 0..nx {
                    let cas = c[a * nz + s2];
                    if cas != 0.0 {
                        for (o, gv) in out.iter_mut().zip(&g[s2 * nv..s2 * nv + cols]) {
                            *o += cas * gv;
                        }
                    }
                }
            }
            for s2 in 0..nx {
                let gr = &g[s2 * nv..s2 * nv + cols];
                let tr = &self.t[s2 * nv..s2 * nv + cols];
                for (row, gv) in gr.iter().enumerate() {
                    if *gv != 0.0 {
                        for (h, tv) in self.h_curv[row * nv..row * nv + cols].iter_mut().zip(tr) {
                            *h += gv * tv;
                        }
                    }
                }
            }
            for a in 0..nu {
                for col in 0..cols {
                    let v = self.v[a * nv + col];
                    self.h_curv[(ju + a) * nv + col] += v;
                    self.h_curv[col * nv + ju + a] += v;
                }
                for b2 in 0..nu {
                    self.h_curv[(ju + a) * nv + ju + b2] += c[(nx + a) * nz + nx + b2];
                }
            }
            for a in 0..nz {
                let mut s2 = 0.0;
                for t2 in 0..nx {
                    s2 += c[a * nz + t2] * e[t2];
                }
                if a < nx {
                    for (q, gv) in self.q_curv[..cols]
                        .iter_mut()
                        .zip(&g[a * nv..a * nv + cols])
                    {
                        *q += s2 * gv;
                    }
                } else {
                    self.q_curv[ju + a - nx] += s2;
                }
            }
        }
    }

    /// `R = s Σ n nᵀ` over the rows at their bound at the linearisation point (slack at most
    /// `ACTIVE_SLACK`), `s` the Gauss–Newton Hessian's largest diagonal entry (or 1).
    fn penalise_active(&mut self, qp: &OcpQp) {
        let nv = self.nv;
        let mut s: f64 = 1.0;
        for c in 0..nv {
            s = s.max(self.h_gn[c * nv + c].abs());
        }
        self.h_pen.fill(0.0);
        for row in &self.rows {
            // At U = 0 the slack of nᵀU ≥ b is −b.
            if -row.rhs(qp) > ACTIVE_SLACK {
                continue;
            }
            let mut add = |a: usize, c: usize, v: f64| self.h_pen[a * nv + c] += s * v;
            add(row.col, row.col, 1.0);
            if let Some(p) = row.prev {
                add(p, p, 1.0);
                add(row.col, p, -1.0);
                add(p, row.col, -1.0);
            }
        }
    }

    /// `H = H_GN + β H_C + ρ R`, `g = g_GN + β g_C`.
    fn assemble(&mut self, beta: f64, rho: f64) {
        for (((h, gn), c), p) in self
            .h
            .iter_mut()
            .zip(&self.h_gn)
            .zip(&self.h_curv)
            .zip(&self.h_pen)
        {
            *h = if beta == 0.0 {
                *gn
            } else {
                gn + beta * c + rho * p
            };
        }
        for ((q, gn), c) in self.q.iter_mut().zip(&self.q_gn).zip(&self.q_curv) {
            *q = if beta == 0.0 { *gn } else { gn + beta * c };
        }
    }

    /// Cholesky factor `L` of `H` and the unconstrained minimum `U = −H⁻¹g`. False if a pivot is
    /// below `PIVOT_TOL` times the largest diagonal entry (or 1) or not finite.
    fn factor(&mut self) -> bool {
        let nv = self.nv;
        let mut scale: f64 = 1.0;
        for c in 0..nv {
            scale = scale.max(self.h[c * nv + c].abs());
        }
        // Row by row (Cholesky–Banachiewicz); only the lower triangle of L is read.
        let (h, l) = (&self.h, &mut self.l);
        for i in 0..nv {
            for c in 0..=i {
                let (li, lc) = (&l[i * nv..i * nv + c], &l[c * nv..c * nv + c]);
                let s = h[i * nv + c] - dot(li, lc);
                if c == i {
                    // Not positive definite enough, or not a number.
                    if s.is_nan() || s < PIVOT_TOL * scale {
                        return false;
                    }
                    l[i * nv + i] = s.sqrt();
                } else {
                    l[i * nv + c] = s / l[c * nv + c];
                }
            }
        }
        // U = −H⁻¹g = −L⁻ᵀ L⁻¹ g: forward, then backward substitution.
        for i in 0..nv {
            let s = self.q[i] - dot(&l[i * nv..i * nv + i], &self.d[..i]);
            self.d[i] = s / l[i * nv + i];
        }
        for i in (0..nv).rev() {
            let mut s = self.d[i];
            for r in i + 1..nv {
                s -= l[r * nv + i] * self.x[r];
            }
            self.x[i] = s / l[i * nv + i];
        }
        for x in &mut self.x {
            *x = -*x;
        }
        true
    }

    /// `J = L⁻ᵀ` (upper triangular: row c of J is column c of L⁻¹, by forward substitution),
    /// the dual method's start; only needed once a row is violated. `J` is kept by columns (the
    /// rotations and the primal direction run along them).
    fn start_dual(&mut self) {
        let nv = self.nv;
        let (l, j, y) = (&self.l, &mut self.j, &mut self.z);
        j.fill(0.0);
        for c in 0..nv {
            for i in c..nv {
                let s = if i == c { 1.0 } else { 0.0 } - dot(&l[i * nv + c..i * nv + i], &y[c..i]);
                y[i] = s / l[i * nv + i];
                j[i * nv + c] = y[i];
            }
        }
    }

    /// `d = Jᵀ n` for row `p`.
    fn project(&mut self, p: usize) {
        let nv = self.nv;
        let row = self.rows[p];
        for (c, d) in self.d.iter_mut().enumerate() {
            let col = &self.j[c * nv..(c + 1) * nv];
            let pv = row.prev.map_or(0.0, |p| col[p]);
            *d = row.sign * (col[row.col] - pv);
        }
    }

    /// The dual active-set iteration from the unconstrained minimum in `x` (module docs).
    fn dual_active_set(&mut self, deadline: Option<Instant>) -> QpStatus {
        let nv = self.nv;
        self.active.clear();
        let max_iter = 3 * (self.rows.len() + nv) + 10;
        self.iterations = 0;
        loop {
            // The most violated row not active.
            let mut worst = None;
            let mut worst_s = 0.0;
            for (p, row) in self.rows.iter().enumerate() {
                let b = self.b[p];
                let s = row.dot(&self.x) - b;
                if s < -FEAS_TOL * b.abs().max(1.0) && s < worst_s && !self.active.contains(&p) {
                    worst = Some(p);
                    worst_s = s;
                }
            }
            let Some(p) = worst else {
                return QpStatus::Solved;
            };
            if self.iterations == 0 {
                self.start_dual();
            }
            let mut s_p = worst_s;
            let mut u_new = 0.0;
            loop {
                self.iterations += 1;
                if self.iterations > max_iter {
                    return QpStatus::IterationLimit;
                }
                if deadline.is_some_and(|d| Instant::now() >= d) {
                    return QpStatus::TimeLimit;
                }
                let q = self.active.len();
                self.project(p);
                // z = J₂ d₂ (the primal direction), r = R⁻¹ d₁ (the dual one).
                let mut d2 = 0.0;
                let mut dn = 0.0;
                for (c, dc) in self.d.iter().enumerate() {
                    dn += dc * dc;
                    if c >= q {
                        d2 += dc * dc;
                    }
                }
                self.z.fill(0.0);
                for c in q..nv {
                    let dc = self.d[c];
                    for (z, jv) in self.z.iter_mut().zip(&self.j[c * nv..(c + 1) * nv]) {
                        *z += dc * jv;
                    }
                }
                for i in (0..q).rev() {
                    let mut s = self.d[i];
                    for c in i + 1..q {
                        s -= self.r[c * nv + i] * self.rr[c];
                    }
                    self.rr[i] = s / self.r[i * nv + i];
                }
                // The partial step (a row leaves) and the full step (row p becomes active).
                let mut t1 = f64::INFINITY;
                let mut drop = 0;
                for k in 0..q {
                    if self.rr[k] > 0.0 {
                        let t = self.mult[k] / self.rr[k];
                        if t < t1 {
                            t1 = t;
                            drop = k;
                        }
                    }
                }
                let primal = d2 > 1e-20 * dn;
                let t2 = if primal { -s_p / d2 } else { f64::INFINITY };
                let t = t1.min(t2);
                if !t.is_finite() {
                    // No step in either space: the rows are inconsistent.
                    return QpStatus::Failed;
                }
                for k in 0..q {
                    self.mult[k] -= t * self.rr[k];
                }
                u_new += t;
                if primal {
                    for (x, z) in self.x.iter_mut().zip(&self.z) {
                        *x += t * z;
                    }
                    s_p += t * d2;
                }
                if t == t2 {
                    self.add_row(p, u_new);
                    break;
                }
                self.drop_row(drop);
            }
        }
    }

    /// Appends row `p` (whose `d = Jᵀn` is current) to the active set with multiplier `u`:
    /// Givens rotations turn `d₂` into `‖d₂‖ e₁`, and `d₁…d_{q+1}` becomes `R`'s new column.
    fn add_row(&mut self, p: usize, u: f64) {
        let nv = self.nv;
        let q = self.active.len();
        for c in (q + 1..nv).rev() {
            let (a, b) = (self.d[c - 1], self.d[c]);
            if b == 0.0 {
                continue;
            }
            let h = a.hypot(b);
            let (cs, sn) = (a / h, b / h);
            self.d[c - 1] = h;
            self.d[c] = 0.0;
            rotate_columns(&mut self.j, nv, c - 1, cs, sn);
        }
        for i in 0..=q {
            self.r[q * nv + i] = self.d[i];
        }
        self.mult[q] = u;
        self.active.push(p);
    }

    /// Removes the active row at position `k`: `R` without column k is upper Hessenberg from
    /// column k on, made triangular again by Givens rotations of its rows (and of `J`'s columns).
    fn drop_row(&mut self, k: usize) {
        let nv = self.nv;
        let q = self.active.len();
        for c in k..q - 1 {
            for i in 0..=c + 1 {
                self.r[c * nv + i] = self.r[(c + 1) * nv + i];
            }
            self.mult[c] = self.mult[c + 1];
        }
        self.active.remove(k);
        let q = q - 1;
        for i in k..q {
            let (a, b) = (self.r[i * nv + i], self.r[i * nv + i + 1]);
            if b == 0.0 {
                continue;
            }
            let h = a.hypot(b);
            let (cs, sn) = (a / h, b / h);
            for c in i..q {
                let (ra, rb) = (self.r[c * nv + i], self.r[c * nv + i + 1]);
                self.r[c * nv + i] = cs * ra + sn * rb;
                self.r[c * nv + i + 1] = cs * rb - sn * ra;
            }
            rotate_columns(&mut self.j, nv, i, cs, sn);
        }
    }

    /// The step `Δu = U`, `Δx_k = e_k + G_k U`, and the dynamics multipliers of the QP solved
    /// (`μ_N = ∇_{x_N}`, `μ_k = ∇_{x_k} + A_kᵀ μ_{k+1}`, ∇ the stage cost's gradient at the
    /// step, with the curvature's part at the weight used).
    fn expand(&mut self, qp: &OcpQp, sol: &mut QpSolution) {
        let (nx, nu, n, nv) = (self.nx, self.nu, self.n, self.nv);
        let nz = nx + nu;
        let blk = nx * nv;
        sol.du.copy_from_slice(&self.x);
        for k in 0..=n {
            let cols = k.min(self.hc) * nu;
            for r in 0..nx {
                let g = &self.g[k * blk + r * nv..k * blk + r * nv + cols];
                let mut s = self.e[k * nx + r];
                for (gv, xv) in g.iter().zip(&self.x) {
                    s += gv * xv;
                }
                sol.dx[k * nx + r] = s;
            }
        }
        let mut next = [0.0; crate::ocp::MAX_DIM];
        let mut max: f64 = 0.0;
        for k in (1..=n).rev() {
            let mut mu = [0.0; crate::ocp::MAX_DIM];
            let dx = &sol.dx[k * nx..(k + 1) * nx];
            for i in 0..nx {
                mu[i] = qp.hx[k * nx + i] * dx[i] + qp.gx[k * nx + i];
            }
            if k < n {
                let a = &qp.a[k * nx * nx..(k + 1) * nx * nx];
                for i in 0..nx {
                    for r in 0..nx {
                        mu[i] += a[r * nx + i] * next[r];
                    }
                }
                if self.weights.beta != 0.0 {
                    let c = &qp.curvature[k * nz * nz..(k + 1) * nz * nz];
                    let du = &self.x[k.min(self.hc - 1) * nu..];
                    for i in 0..nx {
                        let mut s = 0.0;
                        for t in 0..nx {
                            s += c[i * nz + t] * dx[t];
                        }
                        for t in 0..nu {
                            s += c[i * nz + nx + t] * du[t];
                        }
                        mu[i] += self.weights.beta * s;
                    }
                }
            }
            sol.mu[(k - 1) * nx..k * nx].copy_from_slice(&mu[..nx]);
            for v in &mu[..nx] {
                max = max.max(v.abs());
            }
            next = mu;
        }
        sol.max_multiplier = max;
        sol.iterations = self.iterations;
    }
}

/// Columns `a` and `a + 1` of the column-major `n × n` matrix `j` turned by the Givens rotation
/// `(cs, sn)`: `(j_a, j_{a+1}) ← (cs j_a + sn j_{a+1}, cs j_{a+1} − sn j_a)`.
fn rotate_columns(j: &mut [f64], n: usize, a: usize, cs: f64, sn: f64) {
    let (left, right) = j[a * n..(a + 2) * n].split_at_mut(n);
    for (x, y) in left.iter_mut().zip(right) {
        let (u, v) = (*x, *y);
        *x = cs * u + sn * v;
        *y = cs * v - sn * u;
    }
}

/// `aᵀb` over the shorter of the two.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
