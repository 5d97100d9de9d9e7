//! The extended Kalman filter: robot_localization's `Ekf::predict` / `Ekf::correct`, with
//! fixed-size storage and no allocation.
//!
//! Correction of the `m` selected variables (`H` picks them from the state):
//!
//! ```text
//! S  = H P Hᵀ + R              (Cholesky, S = L Lᵀ)
//! ν  = z − H x                 angles wrapped to (−π, π]
//! d² = νᵀ S⁻¹ ν = ‖L⁻¹ ν‖²      rejected when d² ≥ threshold²
//! M  = P Hᵀ L⁻ᵀ                 so K = P Hᵀ S⁻¹ = M L⁻¹
//! x' = x + K ν = x + M (L⁻¹ ν)
//! P' = P − M Mᵀ                 Cholesky form, exactly symmetric
//! ```
//!
//! and, where a variance shrinks below 10⁻⁶ of its prior value (the Cholesky form's round-off
//! is of the size of `P`), the Joseph form `P' = (I − K H) P (I − K H)ᵀ + K R Kᵀ`, symmetrised.
// Index loops over the selected block read like the equations above.
#![allow(clippy::needless_range_loop)]

use crate::control::ControlAcceleration;
use crate::error::{Error, Result};
use crate::filter::{Correction, Filter, Outcome, ProcessNoise};
use crate::linalg::{
    Cholesky, Columns, axpy, columns, columns_mut, has_valid_correlations, is_positive_semidefinite,
};
use crate::measurement::{Findings, Measurement, Selection};
use crate::model::{JACOBIAN_PATTERN, JACOBIAN_ROWS, SparseStep};
use crate::state::{
    ANGULAR_VELOCITY, LINEAR_ACCELERATION, STATE_SIZE, StateIndex, StateMask, StateMatrix,
    StateVector, wrap_angle, wrap_state_angles,
};

const N: usize = STATE_SIZE;

/// Whether a step's covariance `after` needs the Cholesky test of [`is_positive_semidefinite`]:
/// the step is positive semi-definite in exact arithmetic, and its round-off is about
/// `ε·growth·max Pᵢᵢ` (`before`). Below a 10⁻⁶-share bound of that test's tolerance
/// `10⁻¹⁰·max P'ᵢᵢ` (ε ≈ 10⁻¹⁶), i.e. `growth·max Pᵢᵢ ≤ 10⁵·max P'ᵢᵢ`, the result is positive
/// semi-definite by construction. The growth factors:
///
/// * `J P Jᵀ + QΔ` and the Joseph form `A P Aᵀ + K R Kᵀ`: `(1 + 15·max|A − I|)²`
///   ([`sandwich_growth`]);
/// * the Cholesky form `P − M Mᵀ` of `m` variables: `m²`.
fn round_off_suspect(growth: f64, before: &StateMatrix, after: &StateMatrix) -> bool {
    let max_variance = |p: &StateMatrix| {
        (0..N)
            .map(|i| p[(i, i)])
            .fold(0.0, |m, v| if v > m { v } else { m })
    };
    // NaN compares false: treated as suspect.
    let safe = growth * max_variance(before) <= 1e5 * max_variance(after);
    !safe
}

/// The round-off growth of `A P Aᵀ` for `A` with `max|A − I| = gain` (see [`round_off_suspect`]).
fn sandwich_growth(gain: f64) -> f64 {
    let g = 1.0 + 15.0 * gain;
    g * g
}

/// The 15-state extended Kalman filter.
// `repr(C)`: the fields every step touches first, in this order, and the correction's scratch
// after them. In the order the compiler chose once the scratch was added, the benchmark's
// predict (a 2 KB `set_estimate` copy, then the step) took 0.57–0.66 µs at every address
// instead of 0.27–0.33 µs: the layout moved the covariance buffers against the copy's stores.
#[derive(Clone)]
#[repr(C)]
pub struct Ekf {
    x: StateVector,
    /// The covariance `p[current]`, and the buffer the next step writes (the two swap roles when
    /// a step succeeds, so no step copies a covariance).
    p: [StateMatrix; 2],
    current: usize,
    noise: ProcessNoise,
    /// Whether `noise.covariance` is diagonal (then the prediction adds 15 numbers, not 225).
    noise_diagonal: bool,
    /// The measurements of the correction under way.
    stack: Stack,
    /// `M = P Hᵀ L⁻ᵀ` of the correction under way (its first `m` columns).
    gain: Columns,
    /// `S = L Lᵀ` of the correction under way.
    chol: Cholesky,
}

/// The measurements of one correction, stacked: their selections one after the other, their
/// values, and their covariances as the diagonal blocks of `R` (zero between parts). Kept in
/// the filter and written only where a correction reads it (the first `m` rows and columns), so
/// no correction zeroes or copies a 15×15 block.
#[derive(Clone)]
struct Stack {
    selection: Selection,
    values: StateVector,
    r: StateMatrix,
    parts: [Part; 3],
    count: usize,
}

/// One gated part of a stack: its rows `start..end`, its gate.
#[derive(Clone, Copy)]
struct Part {
    start: usize,
    end: usize,
    threshold: f64,
}

impl Stack {
    fn new() -> Self {
        Self {
            selection: Selection::default(),
            values: StateVector::zeros(),
            r: StateMatrix::zeros(),
            parts: [Part {
                start: 0,
                end: 0,
                threshold: f64::INFINITY,
            }; 3],
            count: 0,
        }
    }

    fn clear(&mut self) {
        self.selection = Selection::default();
        self.count = 0;
    }

    /// Sanitises `m` onto the stack as its next part; `R`'s blocks between it and the parts
    /// before are zeroed.
    fn push(&mut self, m: &Measurement) -> Findings {
        let start = self.selection.len();
        let found = m.sanitize_append(&mut self.selection, &mut self.values, &mut self.r);
        let end = self.selection.len();
        for a in start..end {
            for b in 0..start {
                self.r[(a, b)] = 0.0;
                self.r[(b, a)] = 0.0;
            }
        }
        if let Some(part) = self.parts.get_mut(self.count) {
            *part = Part {
                start,
                end,
                threshold: m.mahalanobis_threshold,
            };
            self.count += 1;
        }
        found
    }

    /// The variables of part `k`.
    fn mask(&self, k: usize) -> StateMask {
        let mut mask = StateMask::NONE;
        let part = self.parts[k];
        for &i in &self.selection.indices()[part.start..part.end] {
            mask.set(i, true);
        }
        mask
    }
}

/// What [`Ekf::update`] did.
enum Update {
    Fused,
    /// A part's gate rejected it; the filter is unchanged.
    Gated,
}

/// A report with the sanitising's findings and nothing fused yet.
fn report_of(f: &Findings) -> Correction {
    Correction {
        outcome: Outcome::Empty,
        fused: StateMask::NONE,
        dropped_non_finite: f.dropped_non_finite,
        floored_variance: f.floored_variance,
        covariance_repaired: f.covariance_repaired,
    }
}

/// Whether the parts of one message can be fused as one stack with the result of fusing them
/// one by one: their variables are disjoint (a variable measured twice would be one row twice)
/// and only the first has angles (a later part's angle innovation would be re-wrapped after the
/// parts before it).
fn stackable(parts: &[Option<&Measurement>; 3]) -> bool {
    let mut used = StateMask::NONE;
    for (n, m) in parts.iter().flatten().enumerate() {
        for i in 0..N {
            if m.mask.contains(i) {
                if used.contains(i) || (n > 0 && StateIndex::ALL[i].is_angle()) {
                    return false;
                }
                used.set(i, true);
            }
        }
    }
    true
}

impl std::fmt::Debug for Ekf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ekf")
            .field("x", &self.x)
            .field("p", self.covariance())
            .field("noise", &self.noise)
            .finish()
    }
}

/// Two filters are equal when their state, covariance and process noise are.
impl PartialEq for Ekf {
    fn eq(&self, other: &Self) -> bool {
        self.x == other.x && self.covariance() == other.covariance() && self.noise == other.noise
    }
}

impl Ekf {
    /// A filter at `state` with covariance `covariance` and the given process noise.
    pub fn new(state: StateVector, covariance: StateMatrix, noise: ProcessNoise) -> Self {
        let q = columns(&noise.covariance);
        let noise_diagonal = (0..N).all(|j| (0..N).all(|i| i == j || q[j][i] == 0.0));
        Self {
            x: state,
            p: [covariance, covariance],
            current: 0,
            noise,
            noise_diagonal,
            stack: Stack::new(),
            gain: [[0.0; N]; N],
            chol: Cholesky::new(),
        }
    }

    /// The covariance (columns), and the buffer the next step writes.
    fn buffers(p: &mut [StateMatrix; 2], current: usize) -> (&Columns, &mut Columns) {
        let [a, b] = p;
        let (src, dst) = if current == 0 { (a, b) } else { (b, a) };
        (columns(src), columns_mut(dst))
    }

    /// The process noise in use.
    pub fn process_noise(&self) -> &ProcessNoise {
        &self.noise
    }
}

impl Filter for Ekf {
    fn state(&self) -> &StateVector {
        &self.x
    }

    fn covariance(&self) -> &StateMatrix {
        &self.p[self.current]
    }

    fn set_estimate(&mut self, state: StateVector, covariance: StateMatrix) {
        self.x = state;
        self.p[self.current] = covariance;
    }

    fn predict(&mut self, dt: f64, control: &ControlAcceleration) -> Result<()> {
        if !dt.is_finite() {
            return Err(Error::NonFiniteTime { value: dt });
        }
        if dt < 0.0 {
            return Err(Error::NegativeTimeStep { dt });
        }
        // F, J and Q from the state at the start of the step (as robot_localization).
        let step = SparseStep::at(&self.x, dt);
        let mut x = self.x;
        for k in 0..3 {
            if control.axes[k] {
                x[LINEAR_ACCELERATION + k] = control.values[k];
            }
            if control.axes[3 + k] {
                x[ANGULAR_VELOCITY + k] += control.values[3 + k] * dt;
            }
        }
        let mut x = step.transition_times(&x);
        wrap_state_angles(&mut x);
        let (src, pc) = Self::buffers(&mut self.p, self.current);
        sandwich(&step, src, pc);
        // + Q(x)·Δ (`ProcessNoise::at`): its diagonal alone when `Q` is diagonal.
        let s2 = self.noise.pose_scale(&self.x);
        if self.noise_diagonal {
            for (i, col) in pc.iter_mut().enumerate() {
                col[i] += dt * self.noise.entry(i, i, s2);
            }
        } else {
            for (j, col) in pc.iter_mut().enumerate() {
                for (i, v) in col.iter_mut().enumerate() {
                    *v += dt * self.noise.entry(i, j, s2);
                }
            }
        }
        let next = 1 - self.current;
        let (before, after) = (&self.p[self.current], &self.p[next]);
        check_result("prediction", &x, after)?;
        let suspect = round_off_suspect(sandwich_growth(step.max_abs()), before, after);
        if suspect && !is_positive_semidefinite(after, N) {
            return Err(Error::IndefiniteCovariance { step: "prediction" });
        }
        self.x = x;
        self.current = next;
        Ok(())
    }

    fn correct(&mut self, measurement: &Measurement) -> Result<Correction> {
        self.stack.clear();
        let found = self.stack.push(measurement);
        let mut report = report_of(&found);
        if self.stack.selection.is_empty() {
            return Ok(report);
        }
        let mut d2 = [0.0; 3];
        report.outcome = match self.update(&mut d2)? {
            Update::Gated => Outcome::Gated {
                mahalanobis_squared: d2[0],
                threshold: measurement.mahalanobis_threshold,
            },
            Update::Fused => {
                report.fused = self.stack.mask(0);
                Outcome::Fused {
                    mahalanobis_squared: d2[0],
                }
            }
        };
        Ok(report)
    }

    /// Parts on disjoint variables, with angles in the first part only (as a pose, twist and
    /// acceleration are), are fused in one correction of their stack: with `S = L Lᵀ`
    /// factorised over the stacked selection, the blocks of the whitened innovation `L⁻¹ ν` are
    /// the innovations each part would have, whitened, had the parts before it been fused first
    /// (`L`'s diagonal blocks factorise the Schur complements), so each part's `νᵀ S⁻¹ ν`, its
    /// gate and the update are those of fusing the parts one by one, in exact arithmetic. Other
    /// parts, and any stack a gate, the factorisation or the result check refuses, go one by
    /// one.
    fn correct_parts(
        &mut self,
        parts: [Option<&Measurement>; 3],
    ) -> [Option<Result<Correction>>; 3] {
        if stackable(&parts) {
            self.stack.clear();
            let found = parts.map(|p| p.map(|m| self.stack.push(m)));
            let mut d2 = [0.0; 3];
            let fused = self.stack.selection.is_empty()
                || matches!(self.update(&mut d2), Ok(Update::Fused));
            if fused {
                let mut k = 0;
                return found.map(|f| {
                    f.map(|f| {
                        let mut report = report_of(&f);
                        let part = self.stack.parts[k];
                        if part.end > part.start {
                            report.fused = self.stack.mask(k);
                            report.outcome = Outcome::Fused {
                                mahalanobis_squared: d2[k],
                            };
                        }
                        k += 1;
                        Ok(report)
                    })
                });
            }
        }
        parts.map(|part| part.map(|m| self.correct(m)))
    }
}

impl Ekf {
    /// The correction of the stack (`m ≥ 1` rows), its parts' `νᵀ S⁻¹ ν` in `d2`. On error or a
    /// gate's rejection the filter is unchanged.
    fn update(&mut self, d2: &mut [f64; 3]) -> Result<Update> {
        let Self {
            x: state,
            p: buffers,
            current,
            stack,
            gain: mc,
            chol,
            ..
        } = self;
        let idx = stack.selection.indices();
        let m = idx.len();
        let p = &buffers[*current];
        let r = |a: usize, b: usize| stack.r[(a, b)];
        // S = H P Hᵀ + R (m×m), factorised S = L Lᵀ.
        chol.factor(m, |a, b| p[(idx[a], idx[b])] + r(a, b))
            .map_err(|k| Error::InnovationNotPositiveDefinite { index: idx[k] })?;
        let chol = &*chol;
        // Innovation, angles wrapped.
        let mut nu = StateVector::zeros();
        for a in 0..m {
            let d = stack.values[a] - state[idx[a]];
            nu[a] = if StateIndex::ALL[idx[a]].is_angle() {
                wrap_angle(d)
            } else {
                d
            };
        }
        let white = Whitened::of(chol, &nu, m);
        let mut gated = false;
        for (part, d2) in stack.parts[..stack.count].iter().zip(d2.iter_mut()) {
            *d2 = white.squared_norm(part.start, part.end);
            // Fail closed: a NaN distance never passes a gate. An infinite threshold is no gate.
            let t = part.threshold;
            gated |= t.is_finite() && (d2.is_nan() || *d2 >= t * t);
        }
        if gated {
            return Ok(Update::Gated);
        }
        // M = P Hᵀ L⁻ᵀ by forward substitution over columns, M Lᵀ = P Hᵀ (the columns idx of
        // P). Then K = M L⁻¹, K ν = M (L⁻¹ ν) and K S Kᵀ = M Mᵀ.
        let pc = columns(p);
        for c in 0..m {
            let mut col = pc[idx[c]];
            for b in 0..c {
                axpy(&mut col, -chol.l(c, b), &mc[b]);
            }
            mc[c] = col.map(|v| v * chol.inv_diag(c));
        }
        // x' = x + M w·scale, w·scale = L⁻¹ ν.
        let mut dx = [0.0; N];
        for b in 0..m {
            axpy(&mut dx, white.unit[b], &mc[b]);
        }
        let mut x = *state;
        for (xi, d) in x.iter_mut().zip(dx) {
            *xi += white.scale * d;
        }
        wrap_state_angles(&mut x);
        // P' = P − M Mᵀ, column c: P[:, c] − Σ_b M[c, b]·M[:, b]. Exactly symmetric: entry (i, c)
        // sums the same products in the same order as entry (c, i).
        let (pc, out) = Self::buffers(buffers, *current);
        for (c, (col, src)) in out.iter_mut().zip(pc).enumerate() {
            let mut acc = *src;
            for mb in &mc[..m] {
                axpy(&mut acc, -mb[c], mb);
            }
            *col = acc;
        }
        // Joseph form where the Cholesky form could lose the digits of a shrunk variance.
        let growth = if shrank_too_far(pc, out) {
            sandwich_growth(joseph(chol, pc, mc, idx, &r, out))
        } else {
            (m * m) as f64
        };
        let next = 1 - *current;
        let (p, p_new) = (&buffers[*current], &buffers[next]);
        check_result("correction", &x, p_new)?;
        if round_off_suspect(growth, p, p_new) && !is_positive_semidefinite(p_new, N) {
            return Err(Error::IndefiniteCovariance { step: "correction" });
        }
        *state = x;
        *current = next;
        Ok(Update::Fused)
    }
}

/// Largest magnitude a state component may reach (m, rad, m/s, rad/s, m/s²): anything beyond is
/// a corrupted input integrated, not an estimate.
pub const ABSURD_STATE: f64 = 1e9;

/// Largest variance a state component may reach (σ = 10⁹).
pub const ABSURD_VARIANCE: f64 = 1e18;

/// Refuses a step whose state or covariance is non-finite or absurd ([`check_sane`]) or whose
/// covariance has a negative variance or a correlation beyond ±1 ([`has_valid_correlations`]).
/// One pass makes every test at once; only a failure runs the two checks again to name what
/// failed.
fn check_result(step: &'static str, x: &StateVector, p: &StateMatrix) -> Result<()> {
    let pc = columns(p);
    let mut ok = x
        .as_slice()
        .iter()
        .fold(true, |ok, v| ok & (v.abs() <= ABSURD_STATE));
    // |Pᵢⱼ| ≤ σᵢσⱼ(1 + 10⁻⁹) tested as Pᵢⱼ² ≤ Pᵢᵢ(1 + 2·10⁻⁹)·Pⱼⱼ (no square roots). A
    // variance below 10⁻¹⁵⁰ could underflow the product: the exact test then decides.
    let mut bound = [0.0; N];
    let mut tiny = false;
    for (j, col) in pc.iter().enumerate() {
        // NaN fails the range test.
        ok &= (0.0..=ABSURD_VARIANCE).contains(&col[j]);
        tiny |= col[j] < 1e-150;
        bound[j] = col[j] * (1.0 + 2e-9);
    }
    if ok && !tiny {
        // Whole columns (each pair is tested twice, and the diagonal passes): fixed-length loops
        // the compiler vectorises, with no chain of dependent tests. A NaN entry fails the
        // comparison, an infinite or huge one overflows to +∞ and fails it. (The strict lower
        // triangle alone, with the covariance kept exactly symmetric, is half the
        // instructions but slower: the mirroring's scalar stores stall the next step's column
        // loads.)
        for (col, pjj) in pc.iter().zip(pc.iter().enumerate().map(|(j, c)| c[j])) {
            let mut column_ok = true;
            for (v, b) in col.iter().zip(&bound) {
                column_ok &= v * v <= b * pjj;
            }
            ok &= column_ok;
        }
    } else {
        ok = false;
    }
    if ok {
        return Ok(());
    }
    check_sane(step, x, p)?;
    if !has_valid_correlations(p) {
        return Err(Error::IndefiniteCovariance { step });
    }
    Ok(())
}

/// Refuses a step whose state or covariance is non-finite or absurd.
pub(crate) fn check_sane(step: &'static str, x: &StateVector, p: &StateMatrix) -> Result<()> {
    // One comparison per entry on the hot path (NaN fails it), over the contiguous storage
    // (nalgebra's element iterator handles strides and costs several times more); the error is
    // worked out after.
    let xs = x.as_slice();
    let ps = p.as_slice();
    let x_ok = xs.iter().all(|v| v.abs() <= ABSURD_STATE);
    let p_ok =
        ps.iter().all(|v| v.is_finite()) && ps.iter().step_by(N + 1).all(|v| *v <= ABSURD_VARIANCE);
    if x_ok && p_ok {
        return Ok(());
    }
    if !x.iter().all(|v| v.is_finite()) {
        return Err(Error::NonFiniteResult {
            step,
            what: "state",
        });
    }
    if !p.iter().all(|v| v.is_finite()) {
        return Err(Error::NonFiniteResult {
            step,
            what: "covariance",
        });
    }
    let (index, value) = match x.iter().position(|v| v.abs() > ABSURD_STATE) {
        Some(i) => (i, x[i]),
        None => {
            let i = (0..N).find(|&i| p[(i, i)] > ABSURD_VARIANCE).unwrap_or(0);
            (i, p[(i, i)])
        }
    };
    Err(Error::AbsurdResult { step, index, value })
}

/// The whitened innovation `L⁻¹ ν = scale·unit`, computed on `ν / max|νₐ|` so that no finite
/// innovation overflows inside the solve: `νᵀ S⁻¹ ν = scale²·‖unit‖²` is `+∞` when it
/// overflows, never NaN.
struct Whitened {
    scale: f64,
    unit: StateVector,
}

impl Whitened {
    fn of(chol: &Cholesky, nu: &StateVector, m: usize) -> Self {
        let scale = nu.as_slice()[..m]
            .iter()
            .fold(0.0f64, |a, v| a.max(v.abs()));
        if scale == 0.0 {
            return Self {
                scale: 0.0,
                unit: StateVector::zeros(),
            };
        }
        if !scale.is_finite() {
            // An overflowed innovation: no distance (NaN fails every finite gate), and an update
            // that makes the state non-finite, which the result check refuses.
            return Self {
                scale: f64::NAN,
                unit: *nu,
            };
        }
        let inv = 1.0 / scale;
        let mut unit = *nu;
        for v in &mut unit.as_mut_slice()[..m] {
            *v *= inv;
        }
        chol.forward_substitute(&mut unit);
        Self { scale, unit }
    }

    /// `νᵀ S⁻¹ ν`. `‖unit‖²` is finite: L's diagonal is at least √(variance floor), so
    /// |unitₐ| stays below ~10⁵·m.
    fn squared_norm(&self, start: usize, end: usize) -> f64 {
        let unit: f64 = self.unit.as_slice()[start..end].iter().map(|w| w * w).sum();
        self.scale * self.scale * unit
    }
}

/// The Cholesky form `P' = P − M Mᵀ` subtracts, and its round-off is of the size of `P`
/// (about `m²·ε·Pᵢᵢ` on a variance, `ε` the machine epsilon), not of `P'`: where a variance
/// shrinks to less than this share of its prior value in one correction, its relative error
/// could pass 10⁻⁹, and the correction is redone in the Joseph form, whose round-off is of the
/// size of `P'`.
const JOSEPH_SHRINK: f64 = 1e-6;

/// Whether a variance shrank from `before` to `after` below [`JOSEPH_SHRINK`] of its value (a NaN
/// counts).
fn shrank_too_far(before: &Columns, after: &Columns) -> bool {
    // NaN fails the comparison.
    (0..N).any(|i| {
        after[i][i]
            .partial_cmp(&(JOSEPH_SHRINK * before[i][i]))
            .is_none_or(|o| o.is_lt())
    })
}

/// The Joseph form `P' = (I − K H) P (I − K H)ᵀ + K R Kᵀ` from `M = P Hᵀ L⁻ᵀ`
/// (robot_localization's update), written to `out`: positive semi-definite for any gain up to
/// round-off of the size of `P'`, and insensitive to first-order errors in `K`. Returns
/// `max|K|`.
fn joseph(
    chol: &Cholesky,
    pc: &Columns,
    mc: &Columns,
    idx: &[usize],
    r: &impl Fn(usize, usize) -> f64,
    out: &mut Columns,
) -> f64 {
    let m = idx.len();
    // K L = M, backward over columns.
    let mut k = *mc;
    for c in (0..m).rev() {
        let mut col = k[c];
        for b in (c + 1)..m {
            axpy(&mut col, -chol.l(b, c), &k[b]);
        }
        k[c] = col.map(|v| v * chol.inv_diag(c));
    }
    // A P = P − K (H P), column c: P[:, c] − Σₐ K[:, a]·P[idx_a, c].
    *out = *pc;
    for (c, col) in out.iter_mut().enumerate() {
        for a in 0..m {
            axpy(col, -pc[c][idx[a]], &k[a]);
        }
    }
    // W = K R − A P Hᵀ (m columns).
    let mut w = [[0.0; N]; N];
    for b in 0..m {
        let mut col = out[idx[b]].map(|v| -v);
        for a in 0..m {
            axpy(&mut col, r(a, b), &k[a]);
        }
        w[b] = col;
    }
    // P' = A P + W Kᵀ, column c: A P[:, c] + Σ_b W[:, b]·K[c, b].
    for (c, col) in out.iter_mut().enumerate() {
        for b in 0..m {
            axpy(col, k[b][c], &w[b]);
        }
    }
    symmetrize(out);
    k[..m].iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()))
}

/// Number of rows of `J − I` that can be non-zero: the rows `0..ROWS` ([`JACOBIAN_ROWS`]).
const ROWS: usize = JACOBIAN_ROWS.len();

/// `J P Jᵀ` for a symmetric `P` with `J = I + D`, `D` sparse and non-zero only in its first
/// [`ROWS`] rows (the set `a`; `b` is the rest). With `Y = P Jᵀ`:
///
/// ```text
/// P'[b, b] = P[b, b]          (J's rows b are the identity's)
/// P'[b, a] = Y[b, a]          P'[a, b] = Y[b, a]ᵀ
/// P'[a, a] = (J Y)[a, a]      its lower triangle, mirrored
/// ```
///
/// `Y`'s columns `a` are column updates of fixed length 15 (nalgebra stores columns
/// contiguously), the lower triangle of `(J Y)[a, a]` scalar sums; every loop runs over the
/// constant pattern, so the compiler unrolls them. The result, written to every entry of `out`,
/// is exactly symmetric.
fn sandwich(step: &SparseStep, p: &Columns, out: &mut Columns) {
    // Y[:, i] = P[:, i] + Σₖ D[i, k]·P[:, k] for the rows i of D.
    macro_rules! y_columns {
        ($($r:literal)*) => {
            [$(row_combination::<{ JACOBIAN_ROWS[$r].1 }, { JACOBIAN_ROWS[$r].2 }>(
                &step.d, &p[$r], p,
            )),*]
        };
    }
    let y: [[f64; N]; ROWS] = y_columns!(0 1 2 3 4 5 6 7 8);
    // (J Y)[i, j] = Y[i, j] + Σₖ D[i, k]·Y[k, j] for j ≤ i in a.
    macro_rules! lower_rows {
        ($($r:literal)*) => {
            $(lower_row::<$r, { JACOBIAN_ROWS[$r].1 }, { JACOBIAN_ROWS[$r].2 }>(&step.d, &y, out);)*
        };
    }
    lower_rows!(0 1 2 3 4 5 6 7 8);
    for (col, yj) in out.iter_mut().zip(&y) {
        col[ROWS..].copy_from_slice(&yj[ROWS..]);
    }
    for (j, (col, src)) in out.iter_mut().zip(p).enumerate().skip(ROWS) {
        for (i, yi) in y.iter().enumerate() {
            col[i] = yi[j];
        }
        col[ROWS..].copy_from_slice(&src[ROWS..]);
    }
}

/// `base + Σ D[i, k]·src[:, k]` over the pattern's entries `S..E` (one row `i`), added in the
/// pattern's order into one accumulator, which stays in registers.
#[inline(always)]
fn row_combination<const S: usize, const E: usize>(
    d: &[f64; 42],
    base: &[f64; N],
    src: &Columns,
) -> [f64; N] {
    let mut acc = *base;
    for n in S..E {
        axpy(&mut acc, d[n], &src[JACOBIAN_PATTERN[n].1]);
    }
    acc
}

/// Row `I` of `(J Y)[a, a]` up to the diagonal, from `Y`'s columns `y` and the pattern's
/// entries `S..E` (row `I`), written to `(I, j)` and `(j, I)` of `out`.
#[inline(always)]
fn lower_row<const I: usize, const S: usize, const E: usize>(
    d: &[f64; 42],
    y: &[[f64; N]; ROWS],
    out: &mut Columns,
) {
    for (j, yj) in y.iter().enumerate().take(I + 1) {
        let mut v = yj[I];
        for n in S..E {
            v += d[n] * yj[JACOBIAN_PATTERN[n].1];
        }
        out[j][I] = v;
        out[I][j] = v;
    }
}

fn symmetrize(p: &mut Columns) {
    for j in 0..N {
        for i in (j + 1)..N {
            let v = 0.5 * (p[j][i] + p[i][j]);
            p[j][i] = v;
            p[i][j] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measurement::MeasurementKind;

    fn filter() -> Ekf {
        Ekf::new(
            StateVector::zeros(),
            StateMatrix::identity() * 0.5,
            ProcessNoise::robot_localization_default(),
        )
    }

    /// `JACOBIAN_PATTERN` holds every entry where `J` can differ from the identity.
    #[test]
    fn jacobian_pattern_is_complete() {
        let x = StateVector::from_fn(|i, _| 0.37 * i as f64 - 1.3);
        let j = crate::model::jacobian(&x, 0.1);
        for i in 0..N {
            for k in 0..N {
                let off = j[(i, k)] - if i == k { 1.0 } else { 0.0 };
                if off != 0.0 {
                    assert!(JACOBIAN_PATTERN.contains(&(i, k)), "({i}, {k}) = {off}");
                }
            }
        }
    }

    /// The structured `J P Jᵀ` equals the dense product.
    #[test]
    fn sandwich_matches_dense() {
        let x = StateVector::from_fn(|i, _| 0.1 * i as f64 - 0.4);
        let j = crate::model::jacobian(&x, 0.05);
        let a = StateMatrix::from_fn(|i, k| ((i * 7 + k * 3) % 11) as f64 * 0.1);
        let p = a * a.transpose();
        let dense = j * p * j.transpose();
        let step = SparseStep::at(&x, 0.05);
        let mut got = StateMatrix::zeros();
        sandwich(&step, columns(&p), columns_mut(&mut got));
        assert!((got - dense).abs().max() < 1e-12);
    }

    /// The selected-block Joseph update equals the textbook dense formulas.
    #[test]
    fn correction_matches_dense_formulas() {
        let mut f = filter();
        let a = StateMatrix::from_fn(|i, k| ((i * 5 + k * 2) % 7) as f64 * 0.05);
        let p0 = a * a.transpose() + StateMatrix::identity() * 0.1;
        let x0 = StateVector::from_fn(|i, _| 0.05 * i as f64);
        f.set_estimate(x0, p0);
        let mask = StateMask::of(&[StateIndex::Vx, StateIndex::Vyaw, StateIndex::Ax]);
        let mut z = StateVector::zeros();
        z[6] = 1.0;
        z[11] = -0.2;
        z[12] = 0.3;
        let r_full = StateMatrix::identity() * 0.01;
        let meas = Measurement::new(0.0, MeasurementKind::Twist, z, r_full, mask);
        let c = f.correct(&meas).unwrap();
        assert!(matches!(c.outcome, Outcome::Fused { .. }));
        let (x, p) = dense_joseph(&p0, &x0, &z, &[6, 11, 12], 0.01);
        assert!((f.state() - x).abs().max() < 1e-12);
        assert!((f.covariance() - p).abs().max() < 1e-12);
    }

    /// The pattern's rows are `0..ROWS` in order, and their spans tile the pattern.
    #[test]
    fn jacobian_rows_tile_the_pattern() {
        let mut next = 0;
        for (r, &(row, start, end)) in JACOBIAN_ROWS.iter().enumerate() {
            assert_eq!((row, start), (r, next));
            assert!(end > start);
            assert!(JACOBIAN_PATTERN[start..end].iter().all(|&(i, _)| i == r));
            next = end;
        }
        assert_eq!(next, JACOBIAN_PATTERN.len());
    }

    /// The dense Joseph-form correction of the selected variables `idx` with diagonal noise `r`.
    fn dense_joseph(
        p0: &StateMatrix,
        x0: &StateVector,
        z: &StateVector,
        idx: &[usize],
        r: f64,
    ) -> (StateVector, StateMatrix) {
        let m = idx.len();
        let mut h = nalgebra::DMatrix::<f64>::zeros(m, N);
        for (a, &i) in idx.iter().enumerate() {
            h[(a, i)] = 1.0;
        }
        let p = nalgebra::DMatrix::from_column_slice(N, N, p0.as_slice());
        let rm = nalgebra::DMatrix::<f64>::identity(m, m) * r;
        let s = &h * &p * h.transpose() + &rm;
        let k = &p * h.transpose() * s.try_inverse().unwrap();
        let nu = nalgebra::DVector::from_iterator(m, idx.iter().map(|&i| z[i] - x0[i]));
        let x = nalgebra::DVector::from_column_slice(x0.as_slice()) + &k * nu;
        let g = nalgebra::DMatrix::<f64>::identity(N, N) - &k * &h;
        let pn = &g * &p * g.transpose() + &k * &rm * k.transpose();
        (
            StateVector::from_column_slice(x.as_slice()),
            StateMatrix::from_column_slice(pn.as_slice()),
        )
    }

    /// The Cholesky form `P − M Mᵀ` gives an exactly symmetric covariance equal to the Joseph
    /// form's, and a precise measurement (a variance shrinking by 10¹²) switches to the Joseph
    /// form, whose shrunk variance keeps its digits: `P' = P r / (P + r)` for an uncorrelated
    /// variable, to 1e-12 relative.
    #[test]
    fn cholesky_form_and_joseph_fallback() {
        let a = StateMatrix::from_fn(|i, k| ((i * 5 + k * 2) % 7) as f64 * 0.05);
        let x0 = StateVector::from_fn(|i, _| 0.05 * i as f64);
        let mut z = x0;
        z[6] += 0.3;
        z[11] -= 0.1;
        z[12] += 0.2;
        for (prior, r, shrinks) in [(0.1, 0.01, false), (1e3, 1e-9, true)] {
            let mut p0 = a * a.transpose() * 1e-3 + StateMatrix::identity() * prior;
            // An uncorrelated variable, measured alone below.
            for k in 0..N {
                if k != 12 {
                    p0[(12, k)] = 0.0;
                    p0[(k, 12)] = 0.0;
                }
            }
            let mut f = filter();
            f.set_estimate(x0, p0);
            let idx = [6, 11, 12];
            let mask = StateMask::of(&[StateIndex::Vx, StateIndex::Vyaw, StateIndex::Ax]);
            let meas = Measurement::new(
                0.0,
                MeasurementKind::Twist,
                z,
                StateMatrix::identity() * r,
                mask,
            );
            assert!(matches!(
                f.correct(&meas).unwrap().outcome,
                Outcome::Fused { .. }
            ));
            let p = f.covariance();
            assert_eq!(p, &p.transpose(), "exactly symmetric");
            assert_eq!(shrank_too_far(columns(&p0), columns(p)), shrinks);
            let (x, pj) = dense_joseph(&p0, &x0, &z, &idx, r);
            assert!((f.state() - x).abs().max() < 1e-12);
            assert!((p - pj).abs().max() <= 1e-12 * pj.abs().max().max(1.0));
            let exact = p0[(12, 12)] * r / (p0[(12, 12)] + r);
            assert!(
                (p[(12, 12)] - exact).abs() <= 1e-12 * exact,
                "{} vs {exact}",
                p[(12, 12)]
            );
        }
    }

    /// The scaled distance equals the dense `νᵀ S⁻¹ ν` over 600 decades of innovation size, and
    /// is `+∞` (never NaN) where that overflows.
    #[test]
    fn mahalanobis_is_scaled() {
        let a = StateMatrix::from_fn(|i, k| ((i * 3 + k * 5) % 7) as f64 * 0.1);
        let s = a * a.transpose() + StateMatrix::identity() * 1e-3;
        let m = 4;
        let chol = Cholesky::of(m, |a, b| s[(a, b)]).unwrap();
        let s4 = s.fixed_view::<4, 4>(0, 0).into_owned();
        let s4_inv = s4.try_inverse().unwrap();
        for p in (-300..=300).step_by(25) {
            let scale = 10f64.powi(p);
            let mut nu = StateVector::zeros();
            for k in 0..m {
                nu[k] = scale * (0.3 + k as f64) * if k % 2 == 0 { 1.0 } else { -1.0 };
            }
            let got = Whitened::of(&chol, &nu, m).squared_norm(0, m);
            // Dense reference on the unit vector, scaled back.
            let u = nalgebra::Vector4::new(nu[0], nu[1], nu[2], nu[3]) / scale;
            let want = scale * scale * (u.transpose() * s4_inv * u)[0];
            assert!(!got.is_nan(), "NaN at 10^{p}");
            if want.is_finite() {
                assert!((got - want).abs() <= 1e-9 * want, "10^{p}: {got} vs {want}");
            } else {
                assert_eq!(got, f64::INFINITY);
            }
        }
        // An innovation at the edge of f64 is gated, not let through as NaN.
        let mut f = filter();
        let mut z = StateVector::zeros();
        z[6] = 1e308;
        z[7] = -1e308;
        let mask = StateMask::of(&[StateIndex::Vx, StateIndex::Vy]);
        let mut meas = Measurement::new(
            0.0,
            MeasurementKind::Twist,
            z,
            StateMatrix::identity() * 1e-3,
            mask,
        );
        meas.mahalanobis_threshold = 5.0;
        let before = f.clone();
        let c = f.correct(&meas).unwrap();
        assert!(matches!(c.outcome, Outcome::Gated { .. }), "{c:?}");
        assert_eq!(f, before);
        // Without a gate the same measurement is refused as absurd rather than applied.
        meas.mahalanobis_threshold = f64::INFINITY;
        let err = f.correct(&meas);
        assert!(
            matches!(
                err,
                Err(Error::AbsurdResult {
                    step: "correction",
                    ..
                })
            ),
            "{err:?}"
        );
        assert_eq!(f, before);
    }

    #[test]
    fn failed_steps_leave_filter_unchanged() {
        let mut g = filter();
        let before = g.clone();
        let err = g.predict(f64::NAN, &ControlAcceleration::NONE);
        assert!(matches!(err, Err(Error::NonFiniteTime { .. })));
        assert_eq!(g, before);
        let err = g.predict(-1.0, &ControlAcceleration::NONE);
        assert!(matches!(err, Err(Error::NegativeTimeStep { .. })));
        assert_eq!(g, before);
        // Position overflow in the prediction.
        let mut x = StateVector::zeros();
        x[0] = 1.7e308;
        x[6] = 1e308;
        let mut h = Ekf::new(
            x,
            StateMatrix::identity(),
            ProcessNoise::robot_localization_default(),
        );
        let before = h.clone();
        let err = h.predict(10.0, &ControlAcceleration::NONE);
        assert!(matches!(
            err,
            Err(Error::NonFiniteResult {
                step: "prediction",
                what: "state"
            })
        ));
        assert_eq!(h, before);
        // Covariance overflow in the correction.
        let p = StateMatrix::from_element(1e308);
        let mut k = Ekf::new(
            StateVector::zeros(),
            p,
            ProcessNoise::robot_localization_default(),
        );
        let before = k.clone();
        let meas = Measurement::new(
            0.0,
            MeasurementKind::Twist,
            StateVector::zeros(),
            StateMatrix::identity(),
            StateMask::of(&[StateIndex::Vx, StateIndex::Vy, StateIndex::Vz]),
        );
        let err = k.correct(&meas);
        assert!(
            matches!(
                err,
                Err(Error::NonFiniteResult {
                    step: "correction",
                    ..
                }) | Err(Error::InnovationNotPositiveDefinite { .. })
            ),
            "{err:?}"
        );
        assert_eq!(k, before);
    }

    /// A random symmetric positive definite `n×n` block from `n·n` entries in `[-1, 1]`, scaled.
    fn spd(entries: &[f64], n: usize, scale: f64) -> nalgebra::DMatrix<f64> {
        let a = nalgebra::DMatrix::from_column_slice(n, n, &entries[..n * n]);
        (&a * a.transpose() + nalgebra::DMatrix::identity(n, n) * 0.05) * scale
    }

    /// One part of a message: the measured `block` (its indices), values and covariance.
    fn part(
        kind: MeasurementKind,
        block: std::ops::Range<usize>,
        chosen: &[bool],
        values: &[f64],
        cov: &[f64],
        scale: f64,
        threshold: f64,
    ) -> Option<Measurement> {
        let n = block.len();
        let r = spd(cov, n, scale);
        let mut mask = StateMask::NONE;
        let mut z = StateVector::zeros();
        let mut c = StateMatrix::zeros();
        for (a, i) in block.clone().enumerate() {
            mask.set(i, chosen[a]);
            // Angles near ±π so that innovations wrap.
            z[i] = if StateIndex::ALL[i].is_angle() {
                3.1 * values[a].signum() + 0.04 * values[a]
            } else {
                values[a]
            };
            for (b, j) in block.clone().enumerate() {
                c[(i, j)] = r[(a, b)];
            }
        }
        let mut m = Measurement::new(0.0, kind, z, c, mask);
        m.mahalanobis_threshold = threshold;
        mask.is_empty().then_some(()).map_or(Some(m), |()| None)
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]

        /// `correct_parts` (one stacked correction where the parts allow it) gives what
        /// correcting the parts one by one gives: the same outcomes, fused variables, findings
        /// and distances, and the same state and covariance to 10⁻¹² of their scale; bit for
        /// bit where it falls back to one by one (a gate rejects a part, or two parts share a
        /// variable). Angles are near ±π, so that their innovations wrap, and sometimes in the
        /// last part rather than the first.
        #[test]
        fn correct_parts_equals_one_by_one(
            p_entries in proptest::collection::vec(-1.0..1.0f64, N * N),
            x_entries in proptest::collection::vec(-3.0..3.0f64, N),
            chosen in proptest::collection::vec(proptest::bool::weighted(0.7), N),
            values in proptest::collection::vec(-2.0..2.0f64, N),
            r_entries in proptest::collection::vec(-1.0..1.0f64, 3 * 36),
            r_scale in proptest::sample::select(vec![1e-4, 1e-2, 1.0]),
            thresholds in proptest::collection::vec(
                proptest::sample::select(vec![f64::INFINITY, f64::INFINITY, 1.0, 3.0]), 3),
            shared in proptest::bool::weighted(0.15),
            absent in proptest::sample::select(vec![None, Some(0usize), Some(1), Some(2)]),
            reversed in proptest::bool::weighted(0.3),
        ) {
            let p = StateMatrix::from_column_slice(spd(&p_entries, N, 0.2).as_slice());
            let mut x = StateVector::from_column_slice(&x_entries);
            wrap_state_angles(&mut x);
            let mut parts = [
                part(MeasurementKind::Pose, 0..6, &chosen[0..6], &values[0..6],
                    &r_entries[0..36], r_scale, thresholds[0]),
                part(MeasurementKind::Twist, 6..12, &chosen[6..12], &values[6..12],
                    &r_entries[36..72], r_scale, thresholds[1]),
                part(MeasurementKind::Acceleration, 12..15, &chosen[12..15], &values[12..15],
                    &r_entries[72..81], r_scale, thresholds[2]),
            ];
            if let Some(k) = absent {
                parts[k] = None;
            }
            if reversed {
                // Angles in a later part: their innovations must be wrapped after the parts
                // before are fused.
                parts.reverse();
            }
            if shared {
                // A variable in two parts (as `two_d_mode` pins z in every part).
                for m in parts.iter_mut().flatten() {
                    m.mask.set(StateIndex::Z as usize, true);
                    m.covariance[(2, 2)] = 1e-6;
                }
            }
            let mut stacked = filter();
            stacked.set_estimate(x, p);
            let mut one_by_one = stacked.clone();
            let refs = parts.each_ref().map(Option::as_ref);
            let got = stacked.correct_parts(refs);
            let want = refs.map(|m| m.map(|m| one_by_one.correct(m)));
            for (g, w) in got.iter().zip(&want) {
                match (g, w) {
                    (None, None) => {}
                    (Some(Ok(g)), Some(Ok(w))) => {
                        proptest::prop_assert_eq!(g.fused, w.fused);
                        proptest::prop_assert_eq!(g.dropped_non_finite, w.dropped_non_finite);
                        proptest::prop_assert_eq!(g.floored_variance, w.floored_variance);
                        proptest::prop_assert_eq!(g.covariance_repaired, w.covariance_repaired);
                        match (g.outcome, w.outcome) {
                            (Outcome::Fused { mahalanobis_squared: a },
                             Outcome::Fused { mahalanobis_squared: b })
                            | (Outcome::Gated { mahalanobis_squared: a, .. },
                               Outcome::Gated { mahalanobis_squared: b, .. }) => {
                                proptest::prop_assert!((a - b).abs() <= 1e-9 * b.max(1.0),
                                    "distance {} against {}", a, b);
                            }
                            (a, b) => proptest::prop_assert_eq!(a, b),
                        }
                    }
                    (Some(Err(g)), Some(Err(w))) => proptest::prop_assert_eq!(g, w),
                    (g, w) => proptest::prop_assert!(false, "{:?} against {:?}", g, w),
                }
            }
            let scale_x = one_by_one.state().abs().max().max(1.0);
            // The posterior is `P − K S Kᵀ`: its round-off is relative to the prior's scale, which
            // precise measurements (`r_scale` 1e-4) put far above the posterior's.
            let scale_p = one_by_one.covariance().abs().max().max(p.abs().max());
            proptest::prop_assert!(
                (stacked.state() - one_by_one.state()).abs().max() <= 1e-12 * scale_x);
            proptest::prop_assert!(
                (stacked.covariance() - one_by_one.covariance()).abs().max() <= 1e-12 * scale_p,
                "covariance {:e} apart, of {:e}",
                (stacked.covariance() - one_by_one.covariance()).abs().max(),
                scale_p
            );
            let fell_back = shared
                || want.iter().flatten().any(|w| {
                    matches!(w, Ok(Correction { outcome: Outcome::Gated { .. }, .. }) | Err(_))
                });
            if fell_back {
                proptest::prop_assert_eq!(&stacked, &one_by_one);
            }
        }
    }
}
