//! The general QP back end: the stacked OCP-QP handed to Clarabel (interior point, sparse
//! LDLᵀ). The sparsity pattern is built once; each solve overwrites the values in place
//! (`update_P/A/q/b`, presolve off, structural zeros kept).
//!
//! Variables `[Δx_0…Δx_N, Δu_0…Δu_{Hc−1}, σ]`; equality rows (`ZeroCone`) for the initial state
//! and the linearised dynamics, then one `Nonnegative` row per inequality of the
//! [`QpShape`] and one per slack (`σ ≥ 0`).

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use crate::Error;
use crate::qp::{OcpQp, QpBackend, QpShape, QpSolution, QpStatus, RowKind};
use crate::riccati::RiccatiQp;

/// Receives matrix entries in a fixed order: first to learn the pattern, then to write values.
trait EntrySink {
    fn entry(&mut self, row: usize, col: usize, value: f64);
}

struct PatternSink(Vec<(usize, usize)>);
impl EntrySink for PatternSink {
    fn entry(&mut self, row: usize, col: usize, _value: f64) {
        self.0.push((row, col));
    }
}

struct ValueSink<'a> {
    position: &'a [usize],
    values: &'a mut [f64],
    next: usize,
}
impl EntrySink for ValueSink<'_> {
    fn entry(&mut self, _row: usize, _col: usize, value: f64) {
        // Entries emitted more than once (a variable in two stages' blocks) add up; the values
        // are zeroed before each fill.
        self.values[self.position[self.next]] += value;
        self.next += 1;
    }
}

/// A CSC pattern and, for each emitted entry, its position in `nzval` (repeated entries share
/// one position).
fn csc_pattern(m: usize, n: usize, entries: &[(usize, usize)]) -> (CscMatrix<f64>, Vec<usize>) {
    let mut order: Vec<usize> = (0..entries.len()).collect();
    order.sort_by_key(|&e| (entries[e].1, entries[e].0));
    let mut position = vec![0; entries.len()];
    let mut colptr = vec![0; n + 1];
    let mut rowval = Vec::with_capacity(entries.len());
    let mut last = None;
    for &e in &order {
        if last != Some(entries[e]) {
            rowval.push(entries[e].0);
            colptr[entries[e].1 + 1] += 1;
            last = Some(entries[e]);
        }
        position[e] = rowval.len() - 1;
    }
    for c in 0..n {
        colptr[c + 1] += colptr[c];
    }
    let nnz = rowval.len();
    (
        CscMatrix::new(m, n, colptr, rowval, vec![0.0; nnz]),
        position,
    )
}

/// Index helpers for the stacked variable vector.
#[derive(Debug, Clone)]
struct Layout {
    nx: usize,
    nu: usize,
    n: usize,
    hc: usize,
    u0: usize,
    s0: usize,
    nvar: usize,
    neq: usize,
    nrow: usize,
}

impl Layout {
    fn x(&self, k: usize, i: usize) -> usize {
        k * self.nx + i
    }
    fn u(&self, j: usize, i: usize) -> usize {
        self.u0 + j * self.nu + i
    }
}

/// Emits the constraint matrix A (rows: equalities, then inequalities, then `−σ ≤ 0`).
fn emit_a(l: &Layout, shape: &QpShape, qp: &OcpQp, sink: &mut impl EntrySink) {
    let (nx, nu) = (l.nx, l.nu);
    for i in 0..nx {
        sink.entry(i, l.x(0, i), 1.0);
    }
    for k in 0..l.n {
        let j = shape.input_of_stage(k);
        for r in 0..nx {
            let row = (k + 1) * nx + r;
            sink.entry(row, l.x(k + 1, r), 1.0);
            for c in 0..nx {
                sink.entry(row, l.x(k, c), -qp.a[k * nx * nx + r * nx + c]);
            }
            for c in 0..nu {
                sink.entry(row, l.u(j, c), -qp.b[k * nx * nu + r * nu + c]);
            }
        }
    }
    let mut soft = 0;
    for (r, spec) in shape.rows.iter().enumerate() {
        let row = l.neq + r;
        let (j, i) = (spec.stage, spec.component);
        match spec.kind {
            RowKind::InputLower => sink.entry(row, l.u(j, i), -1.0),
            RowKind::InputUpper => sink.entry(row, l.u(j, i), 1.0),
            RowKind::RateLower | RowKind::RateUpper => {
                let s = if spec.kind == RowKind::RateUpper {
                    1.0
                } else {
                    -1.0
                };
                if j >= 1 {
                    sink.entry(row, l.u(j - 1, i), -s);
                }
                sink.entry(row, l.u(j, i), s);
            }
            RowKind::StateLower | RowKind::StateUpper => {
                let s = if spec.kind == RowKind::StateUpper {
                    1.0
                } else {
                    -1.0
                };
                sink.entry(row, l.x(j, i), s);
                sink.entry(row, l.s0 + soft, -1.0);
                soft += 1;
            }
        }
    }
    for s in 0..soft {
        sink.entry(l.neq + shape.rows.len() + s, l.s0 + s, -1.0);
    }
}

/// Emits the upper triangle of P.
fn emit_p(l: &Layout, shape: &QpShape, qp: &OcpQp, sink: &mut impl EntrySink) {
    for k in 0..=l.n {
        for i in 0..l.nx {
            sink.entry(l.x(k, i), l.x(k, i), qp.hx[k * l.nx + i]);
        }
    }
    for j in 0..l.hc {
        for i in 0..l.nu {
            if j >= 1 {
                sink.entry(l.u(j - 1, i), l.u(j, i), -qp.hr[i]);
            }
            let next = if j + 1 < l.hc { qp.hr[i] } else { 0.0 };
            sink.entry(l.u(j, i), l.u(j, i), qp.hu[i] + qp.hr[i] + next);
        }
    }
    let mut soft = 0;
    for spec in &shape.rows {
        if spec.is_soft() {
            sink.entry(l.s0 + soft, l.s0 + soft, 2.0 * qp.l2[spec.component]);
            soft += 1;
        }
    }
}

/// The Gauss–Newton QP's linear term of the inputs and states.
fn fill_q_gn(l: &Layout, q: &mut [f64], qp: &OcpQp) {
    q[..(l.n + 1) * l.nx].copy_from_slice(&qp.gx);
    for j in 0..l.hc {
        for i in 0..l.nu {
            let next = if j + 1 < l.hc {
                qp.gr[(j + 1) * l.nu + i]
            } else {
                0.0
            };
            q[l.u(j, i)] = qp.gu[j * l.nu + i] + qp.gr[j * l.nu + i] - next;
        }
    }
}

/// The variable of entry `a` of stage k's augmented vector `(Δx_k, Δp_k, Δu_k)` (None for the
/// fixed `Δp_0 = 0`).
fn stage_var(l: &Layout, k: usize, a: usize) -> Option<usize> {
    let na = l.nx + l.nu;
    if a < l.nx {
        Some(l.x(k, a))
    } else if a < na {
        (k >= 1).then(|| l.u((k - 1).min(l.hc - 1), a - l.nx))
    } else {
        Some(l.u(k, a - na))
    }
}

/// Emits the upper triangle of P from the (convexified) augmented stage blocks of `aug`.
fn emit_p_stages(
    l: &Layout,
    shape: &QpShape,
    aug: &RiccatiQp,
    qp: &OcpQp,
    sink: &mut impl EntrySink,
) {
    let na = l.nx + l.nu;
    let nzm = na + l.nu;
    for k in 0..=l.n {
        let nz = if k < l.hc { nzm } else { na };
        let (h, _) = aug.stage(k);
        for a in 0..nz {
            let Some(va) = stage_var(l, k, a) else {
                continue;
            };
            for b in a..nz {
                let Some(vb) = stage_var(l, k, b) else {
                    continue;
                };
                sink.entry(va.min(vb), va.max(vb), h[a * nzm + b]);
            }
        }
    }
    let mut soft = 0;
    for spec in &shape.rows {
        if spec.is_soft() {
            sink.entry(l.s0 + soft, l.s0 + soft, 2.0 * qp.l2[spec.component]);
            soft += 1;
        }
    }
}

/// One Clarabel instance (pattern and value buffers for P).
struct Instance {
    solver: DefaultSolver<f64>,
    p_pos: Vec<usize>,
    p_val: Vec<f64>,
}

/// The Clarabel back end (see the module docs).
pub struct ClarabelQp {
    shape: QpShape,
    layout: Layout,
    /// Gauss–Newton QPs (diagonal stage Hessians).
    gn: Instance,
    /// QPs with curvature: the convexified dense stage blocks.
    dense: Instance,
    /// Loads and convexifies QPs with curvature (the Riccati solver's transformation).
    aug: RiccatiQp,
    a_pos: Vec<usize>,
    a_val: Vec<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    time_limit: f64,
}

impl std::fmt::Debug for ClarabelQp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClarabelQp")
            .field("variables", &self.layout.nvar)
            .field("rows", &self.layout.nrow)
            .finish()
    }
}

fn settings(time_limit: f64) -> Result<DefaultSettings<f64>, Error> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .max_iter(100)
        .time_limit(time_limit)
        .tol_gap_abs(1e-10)
        .tol_gap_rel(1e-10)
        .tol_feas(1e-10)
        .build()
        .map_err(|e| Error::QpSetup(e.to_string()))
}

impl ClarabelQp {
    fn fill(&mut self, qp: &OcpQp) {
        let l = &self.layout;
        self.a_val.fill(0.0);
        let mut sink = ValueSink {
            position: &self.a_pos,
            values: &mut self.a_val,
            next: 0,
        };
        emit_a(l, &self.shape, qp, &mut sink);
        if qp.use_curvature {
            self.aug.load_for_clarabel(qp);
            let inst = &mut self.dense;
            inst.p_val.fill(0.0);
            let mut sink = ValueSink {
                position: &inst.p_pos,
                values: &mut inst.p_val,
                next: 0,
            };
            emit_p_stages(l, &self.shape, &self.aug, qp, &mut sink);
            self.q.fill(0.0);
            let na = l.nx + l.nu;
            for k in 0..=l.n {
                let nz = if k < l.hc { na + l.nu } else { na };
                let (_, g) = self.aug.stage(k);
                for a in 0..nz {
                    if let Some(v) = stage_var(l, k, a) {
                        self.q[v] += g[a];
                    }
                }
            }
        } else {
            let inst = &mut self.gn;
            inst.p_val.fill(0.0);
            let mut sink = ValueSink {
                position: &inst.p_pos,
                values: &mut inst.p_val,
                next: 0,
            };
            emit_p(l, &self.shape, qp, &mut sink);
            self.q.fill(0.0);
            fill_q_gn(l, &mut self.q, qp);
        }
        let mut soft = 0;
        for spec in &self.shape.rows {
            if spec.is_soft() {
                self.q[l.s0 + soft] = qp.l1[spec.component];
                soft += 1;
            }
        }
        self.b.fill(0.0);
        self.b[..l.nx].copy_from_slice(&qp.dx0);
        self.b[l.nx..l.neq].copy_from_slice(&qp.c);
        for (r, spec) in self.shape.rows.iter().enumerate() {
            self.b[l.neq + r] = qp.row_rhs(spec, l.nx, l.nu);
        }
    }

    /// Sets Clarabel's own time limit (s) for each QP (default: none).
    ///
    /// # Errors
    /// [`Error::QpSetup`] if Clarabel rejects the setting.
    pub fn set_time_limit(&mut self, seconds: f64) -> Result<(), Error> {
        if seconds != self.time_limit {
            for inst in [&mut self.gn, &mut self.dense] {
                inst.solver
                    .update_settings(settings(seconds)?)
                    .map_err(|e| Error::QpSetup(e.to_string()))?;
            }
            self.time_limit = seconds;
        }
        Ok(())
    }
}

impl QpBackend for ClarabelQp {
    const NAME: &'static str = "clarabel";

    fn strongly_penalised(&self) -> bool {
        // The QP is the Riccati solver's convexification.
        self.aug.strongly_penalised()
    }

    fn new(shape: &QpShape) -> Result<Self, Error> {
        let (nx, nu, n, hc) = (shape.nx, shape.nu, shape.n, shape.hc);
        let n_soft = shape.n_soft();
        let u0 = (n + 1) * nx;
        let s0 = u0 + hc * nu;
        let layout = Layout {
            nx,
            nu,
            n,
            hc,
            u0,
            s0,
            nvar: s0 + n_soft,
            neq: (n + 1) * nx,
            nrow: (n + 1) * nx + shape.rows.len() + n_soft,
        };
        let qp = OcpQp::new(shape);
        let aug = <RiccatiQp as QpBackend>::new(shape)?;
        let mut pa = PatternSink(Vec::new());
        emit_a(&layout, shape, &qp, &mut pa);
        let (a, a_pos) = csc_pattern(layout.nrow, layout.nvar, &pa.0);
        let mut cones = vec![SupportedConeT::ZeroConeT(layout.neq)];
        if layout.nrow > layout.neq {
            cones.push(SupportedConeT::NonnegativeConeT(layout.nrow - layout.neq));
        }
        let q = vec![0.0; layout.nvar];
        let b = vec![0.0; layout.nrow];
        let mut a_init = a.clone();
        a_init.nzval.fill(1.0);
        let instance = |pattern: &[(usize, usize)]| -> Result<Instance, Error> {
            let (p, p_pos) = csc_pattern(layout.nvar, layout.nvar, pattern);
            // Set up with a positive diagonal so the set-up factorisation is well posed; the
            // values are overwritten before every solve.
            let mut p_init = p.clone();
            for c in 0..layout.nvar {
                for idx in p_init.colptr[c]..p_init.colptr[c + 1] {
                    p_init.nzval[idx] = if p_init.rowval[idx] == c { 1.0 } else { 0.0 };
                }
            }
            let solver =
                DefaultSolver::new(&p_init, &q, &a_init, &b, &cones, settings(f64::INFINITY)?)
                    .map_err(|e| Error::QpSetup(e.to_string()))?;
            Ok(Instance {
                solver,
                p_val: vec![0.0; p.nzval.len()],
                p_pos,
            })
        };
        let mut pp = PatternSink(Vec::new());
        emit_p(&layout, shape, &qp, &mut pp);
        let gn = instance(&pp.0)?;
        let mut pd = PatternSink(Vec::new());
        emit_p_stages(&layout, shape, &aug, &qp, &mut pd);
        let dense = instance(&pd.0)?;
        let a_nnz = a.nzval.len();
        Ok(Self {
            shape: shape.clone(),
            layout,
            gn,
            dense,
            aug,
            a_pos,
            a_val: vec![0.0; a_nnz],
            q,
            b,
            time_limit: f64::INFINITY,
        })
    }

    fn solve(&mut self, qp: &OcpQp, sol: &mut QpSolution, deadline: Option<Instant>) -> QpStatus {
        if let Some(d) = deadline {
            let left = d.saturating_duration_since(Instant::now()).as_secs_f64();
            if left <= 0.0 {
                return QpStatus::TimeLimit;
            }
        }
        self.fill(qp);
        let inst = if qp.use_curvature {
            &mut self.dense
        } else {
            &mut self.gn
        };
        let updated = inst
            .solver
            .update_P(&inst.p_val)
            .and_then(|_| inst.solver.update_A(&self.a_val))
            .and_then(|_| inst.solver.update_q(&self.q))
            .and_then(|_| inst.solver.update_b(&self.b));
        if updated.is_err() {
            return QpStatus::Failed;
        }
        inst.solver.solve();
        let s = &inst.solver.solution;
        let l = &self.layout;
        sol.iterations = s.iterations as usize;
        let status = match s.status {
            SolverStatus::Solved => QpStatus::Solved,
            SolverStatus::AlmostSolved | SolverStatus::MaxIterations => QpStatus::IterationLimit,
            SolverStatus::MaxTime => QpStatus::TimeLimit,
            _ => QpStatus::Failed,
        };

        if s.x.len() != l.nvar || s.z.len() != l.nrow {
            return QpStatus::Failed;
        }
        sol.dx.copy_from_slice(&s.x[..l.u0]);
        sol.du.copy_from_slice(&s.x[l.u0..l.s0]);
        // Clarabel's rows are `Δx_{k+1} − A_k Δx_k − B_k Δu = c_k`: μ = −z.
        for (m, z) in sol.mu.iter_mut().zip(&s.z[l.nx..l.neq]) {
            *m = -z;
        }
        sol.max_multiplier = if qp.use_curvature {
            self.aug.recover_multipliers(&sol.dx, &sol.du, &mut sol.mu)
        } else {
            sol.mu.iter().fold(0.0, |m, v| m.max(v.abs()))
        };
        if !(sol.dx.iter().chain(&sol.du).all(|v| v.is_finite())) {
            return QpStatus::Failed;
        }
        status
    }
}
