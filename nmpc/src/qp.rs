//! The stage-wise QP that each SQP iteration solves, and the seam for QP back ends.
//!
//! In deviations `Δx_k`, `Δu_j` from the linearisation point (inputs after Hc held, so stage k
//! uses input `j(k) = min(k, Hc − 1)`):
//!
//! ```text
//! min  Σ_k ½ Δx_kᵀ diag(hx_k) Δx_k + gx_kᵀ Δx_k
//!    + Σ_j ½ Δu_jᵀ diag(hu) Δu_j + gu_jᵀ Δu_j
//!    + Σ_j ½ ρ_jᵀ diag(hr) ρ_j + gr_jᵀ ρ_j          ρ_j = Δu_j − Δu_{j−1}, Δu_{−1} = 0
//!    + Σ l1ᵀ σ + ½ σᵀ diag(2 l2) σ
//! s.t. Δx_0 = dx0,  Δx_{k+1} = A_k Δx_k + B_k Δu_{j(k)} + c_k,
//!      u_lo_j ≤ Δu_j ≤ u_hi_j,  r_lo_j ≤ ρ_j ≤ r_hi_j,
//!      x_lo_k − σ ≤ Δx_k ≤ x_hi_k + σ,  σ ≥ 0   (k ≥ 1, one σ per finite side)
//! ```
//!
//! With [`OcpQp::use_curvature`] each stage also carries the curvature of the Lagrangian
//! `½ [Δx_k; Δu_{j(k)}]ᵀ C_k [Δx_k; Δu_{j(k)}]` (the exact-Hessian SQP's
//! `C_k = Σ_i μ_{k+1,i} ∇²f_{k,i}`), which may be indefinite. The back ends then solve the QP
//! made convex on its feasible set by [`crate::qp`]'s convexification (see `docs/nmpc.md`): where
//! the reduced Hessian is positive definite it is the same QP, elsewhere the input block of the
//! offending stages is shifted by the least multiple of the identity that makes it so.
//!
//! Which bounds exist is fixed when the solver is built ([`QpShape`]); their values change every
//! iteration ([`OcpQp`]).

use std::time::Instant;

use crate::model::Model;
use crate::ocp::Ocp;

/// A hard row whose slack at the linearisation point is at most this counts as active (at its
/// bound) in the curvature QP's convexification (`docs/nmpc.md` §3).
pub const ACTIVE_SLACK: f64 = 1e-6;

/// The curvature weights β tried in turn, largest first (`docs/nmpc.md` §3).
const CURVATURE_WEIGHTS: [f64; 5] = [1.0, 0.5, 0.25, 0.125, 0.0625];
/// The penalty weights ρ of the active rows tried for each β, relative to the row's stage's
/// largest Hessian diagonal: a reduced Hessian positive definite on the active rows' null space
/// is made positive definite on the whole space by a large enough ρ (Finsler's lemma), but the
/// larger ρ, the worse the QP's conditioning, so the small one first.
const ACTIVE_PENALTIES: [f64; 2] = [1e2, 1e4];

/// How a QP with curvature is convexified (`docs/nmpc.md` §3): the weight β of the curvature and
/// the weight ρ of the active rows' penalties (both 0: the Gauss–Newton QP). Shared by the back
/// ends, which differ only in their test of convexity.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Convexification {
    pub(crate) beta: f64,
    pub(crate) rho: f64,
}

impl Convexification {
    /// The first (β, ρ) of the schedule — the largest β ∈ {1, ½, ¼, ⅛, 1/16}, each with
    /// ρ = 10² then 10⁴ — for which `convex(β, ρ)` holds; Gauss–Newton if none does.
    pub(crate) fn select(mut convex: impl FnMut(f64, f64) -> bool) -> Self {
        for beta in CURVATURE_WEIGHTS {
            for rho in ACTIVE_PENALTIES {
                if convex(beta, rho) {
                    return Self { beta, rho };
                }
            }
        }
        Self::default()
    }

    /// Whether the curvature is in and the active rows carry the larger penalty
    /// ([`QpBackend::strongly_penalised`]).
    pub(crate) fn strongly_penalised(self) -> bool {
        self.beta > 0.0 && self.rho > ACTIVE_PENALTIES[0]
    }
}

/// Which inequality a row of the QP is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowKind {
    /// `−Δu_i ≤ −u_lo`.
    InputLower,
    /// `Δu_i ≤ u_hi`.
    InputUpper,
    /// `−ρ_i ≤ −r_lo`.
    RateLower,
    /// `ρ_i ≤ r_hi`.
    RateUpper,
    /// `−Δx_i − σ ≤ −x_lo` (soft).
    StateLower,
    /// `Δx_i − σ ≤ x_hi` (soft).
    StateUpper,
}

/// One inequality row: its kind, stage (input index `j` for input rows, state stage `k` for
/// state rows) and component.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RowSpec {
    /// Kind.
    pub kind: RowKind,
    /// Stage.
    pub stage: usize,
    /// Component.
    pub component: usize,
}

impl RowSpec {
    /// Whether the row is a soft state bound (has its own slack σ).
    pub fn is_soft(&self) -> bool {
        matches!(self.kind, RowKind::StateLower | RowKind::StateUpper)
    }
}

/// The fixed structure of the QPs of one [`Ocp`].
#[derive(Debug, Clone, PartialEq)]
pub struct QpShape {
    /// States.
    pub nx: usize,
    /// Inputs.
    pub nu: usize,
    /// Prediction horizon N.
    pub n: usize,
    /// Control horizon Hc.
    pub hc: usize,
    /// Every inequality row, grouped by stage (input rows of input j before the state rows of
    /// stage j).
    pub rows: Vec<RowSpec>,
}

impl QpShape {
    /// The structure of `ocp`'s QPs.
    pub fn of<M: Model>(ocp: &Ocp<M>) -> Self {
        let mut rows = Vec::new();
        for_each_row(ocp, |r| rows.push(r));
        Self {
            nx: ocp.nx(),
            nu: ocp.nu(),
            n: ocp.horizon(),
            hc: ocp.control_horizon(),
            rows,
        }
    }
    /// Whether `ocp` has exactly this structure (checked without allocating).
    pub fn matches<M: Model>(&self, ocp: &Ocp<M>) -> bool {
        if (self.nx, self.nu, self.n, self.hc)
            != (ocp.nx(), ocp.nu(), ocp.horizon(), ocp.control_horizon())
        {
            return false;
        }
        let mut i = 0;
        let mut same = true;
        for_each_row(ocp, |r| {
            same &= self.rows.get(i) == Some(&r);
            i += 1;
        });
        same && i == self.rows.len()
    }
    /// Number of soft rows.
    pub fn n_soft(&self) -> usize {
        self.rows.iter().filter(|r| r.is_soft()).count()
    }
    /// Input index used by stage `k`.
    pub fn input_of_stage(&self, k: usize) -> usize {
        k.min(self.hc - 1)
    }
}

fn for_each_row<M: Model>(ocp: &Ocp<M>, mut f: impl FnMut(RowSpec)) {
    let (nx, nu, n, hc) = (ocp.nx(), ocp.nu(), ocp.horizon(), ocp.control_horizon());
    let b = &ocp.config().bounds;
    for k in 0..=n {
        let row = |kind, component| RowSpec {
            kind,
            stage: k,
            component,
        };
        if k < hc {
            for i in 0..nu {
                if b.u_min[i].is_finite() {
                    f(row(RowKind::InputLower, i));
                }
                if b.u_max[i].is_finite() {
                    f(row(RowKind::InputUpper, i));
                }
                if b.rate_max[i].is_some() {
                    f(row(RowKind::RateLower, i));
                    f(row(RowKind::RateUpper, i));
                }
            }
        }
        if let (Some(s), true) = (&b.state, k >= 1) {
            for i in 0..nx {
                if s.lower[i].is_finite() {
                    f(row(RowKind::StateLower, i));
                }
                if s.upper[i].is_finite() {
                    f(row(RowKind::StateUpper, i));
                }
            }
        }
    }
}

/// The values of one QP (see the module docs for the symbols). Matrices are row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct OcpQp {
    /// Initial state deviation (nx).
    pub dx0: Vec<f64>,
    /// `A_k`, N blocks of nx × nx.
    pub a: Vec<f64>,
    /// `B_k`, N blocks of nx × nu.
    pub b: Vec<f64>,
    /// `c_k`, N blocks of nx (the shooting gaps `f(x̄_k, ū_k) − x̄_{k+1}`).
    pub c: Vec<f64>,
    /// State Hessian diagonals, (N + 1) × nx.
    pub hx: Vec<f64>,
    /// State gradients, (N + 1) × nx.
    pub gx: Vec<f64>,
    /// Input Hessian diagonal (nu).
    pub hu: Vec<f64>,
    /// Input gradients, Hc × nu.
    pub gu: Vec<f64>,
    /// Rate Hessian diagonal (nu).
    pub hr: Vec<f64>,
    /// Rate gradients, Hc × nu.
    pub gr: Vec<f64>,
    /// Input box, Hc × nu each.
    pub u_lo: Vec<f64>,
    /// Upper input bound.
    pub u_hi: Vec<f64>,
    /// Rate box, Hc × nu each.
    pub r_lo: Vec<f64>,
    /// Upper rate bound.
    pub r_hi: Vec<f64>,
    /// Soft state box, (N + 1) × nx each.
    pub x_lo: Vec<f64>,
    /// Upper soft state bound.
    pub x_hi: Vec<f64>,
    /// L1 slack penalty (nx).
    pub l1: Vec<f64>,
    /// L2 slack penalty (nx): the cost is `l2·σ²`.
    pub l2: Vec<f64>,
    /// Whether the stage curvature blocks [`OcpQp::curvature`] are part of the QP (false: the
    /// Gauss–Newton QP of the diagonal terms only).
    pub use_curvature: bool,
    /// Curvature `C_k`, N blocks of (nx + nu) × (nx + nu), row-major and symmetric, over
    /// `(Δx_k, Δu_{j(k)})`; read only with [`OcpQp::use_curvature`].
    pub curvature: Vec<f64>,
}

impl OcpQp {
    /// A zero QP of `shape`.
    pub fn new(shape: &QpShape) -> Self {
        let (nx, nu, n, hc) = (shape.nx, shape.nu, shape.n, shape.hc);
        Self {
            dx0: vec![0.0; nx],
            a: vec![0.0; n * nx * nx],
            b: vec![0.0; n * nx * nu],
            c: vec![0.0; n * nx],
            hx: vec![0.0; (n + 1) * nx],
            gx: vec![0.0; (n + 1) * nx],
            hu: vec![0.0; nu],
            gu: vec![0.0; hc * nu],
            hr: vec![0.0; nu],
            gr: vec![0.0; hc * nu],
            u_lo: vec![0.0; hc * nu],
            u_hi: vec![0.0; hc * nu],
            r_lo: vec![0.0; hc * nu],
            r_hi: vec![0.0; hc * nu],
            x_lo: vec![0.0; (n + 1) * nx],
            x_hi: vec![0.0; (n + 1) * nx],
            l1: vec![0.0; nx],
            l2: vec![0.0; nx],
            use_curvature: false,
            curvature: vec![0.0; n * (nx + nu) * (nx + nu)],
        }
    }

    /// Right-hand side `b` of row `r` written as `aᵀz ≤ b`.
    pub fn row_rhs(&self, r: &RowSpec, nx: usize, nu: usize) -> f64 {
        let ui = r.stage * nu + r.component;
        let xi = r.stage * nx + r.component;
        match r.kind {
            RowKind::InputLower => -self.u_lo[ui],
            RowKind::InputUpper => self.u_hi[ui],
            RowKind::RateLower => -self.r_lo[ui],
            RowKind::RateUpper => self.r_hi[ui],
            RowKind::StateLower => -self.x_lo[xi],
            RowKind::StateUpper => self.x_hi[xi],
        }
    }
}

/// How a QP solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum QpStatus {
    /// Solved to tolerance.
    Solved,
    /// Stopped at the iteration limit; the step may still be usable.
    IterationLimit,
    /// Stopped at the deadline.
    TimeLimit,
    /// Failed (numerical trouble, infeasibility certificate, non-finite result).
    Failed,
}

/// The primal step a QP back end returns.
#[derive(Debug, Clone, PartialEq)]
pub struct QpSolution {
    /// `Δx_0…Δx_N`, (N + 1) × nx.
    pub dx: Vec<f64>,
    /// `Δu_0…Δu_{Hc−1}`, Hc × nu.
    pub du: Vec<f64>,
    /// Multipliers `μ_1…μ_N` of the linearised dynamics, N × nx, for the Lagrangian
    /// `J + Σ_k μ_{k+1}ᵀ (A_k Δx_k + B_k Δu_{j(k)} + c_k − Δx_{k+1})` of the QP as given (before
    /// any convexification).
    pub mu: Vec<f64>,
    /// Largest magnitude of the dynamics multipliers (sets the SQP merit penalty).
    pub max_multiplier: f64,
    /// Iterations the back end took.
    pub iterations: usize,
}

impl QpSolution {
    /// A zero solution of `shape`.
    pub fn new(shape: &QpShape) -> Self {
        Self {
            dx: vec![0.0; (shape.n + 1) * shape.nx],
            du: vec![0.0; shape.hc * shape.nu],
            mu: vec![0.0; shape.n * shape.nx],
            max_multiplier: 0.0,
            iterations: 0,
        }
    }
}

/// A QP back end for the stage-wise QP. Built once per problem structure; `solve` must not
/// allocate.
pub trait QpBackend: Sized {
    /// Short name (used by the tools' `--solver`).
    const NAME: &'static str;
    /// Sets the back end up for QPs of `shape`.
    ///
    /// # Errors
    /// [`crate::Error::QpSetup`] if the back end rejects the structure.
    fn new(shape: &QpShape) -> Result<Self, crate::Error>;
    /// Solves `qp` into `sol`, stopping at `deadline` if given.
    fn solve(&mut self, qp: &OcpQp, sol: &mut QpSolution, deadline: Option<Instant>) -> QpStatus;
    /// Whether the last QP with curvature held the rows at their bound with the larger of the
    /// convexification's penalties (`docs/nmpc.md` §3). That penalty also damps a step off a
    /// bound that a row should leave, enough to make it look converged, so the SQP confirms a
    /// short step of such a QP with the Gauss–Newton QP. Default: false (no modification).
    fn strongly_penalised(&self) -> bool {
        false
    }
}
