//! The optimal control problem: horizons, cost weights, bounds, the reference preview and the
//! state/input trajectories the solvers work on.
//!
//! With `e_k = x_k − r_k` (angle components wrapped to (−π, π]), `u_{−1}` the input applied at
//! the previous control step and inputs after the control horizon `Hc` held (`u_k = u_{Hc−1}`):
//!
//! ```text
//! J = Σ_{k=0}^{N−1} ‖e_k‖²_Qe + ‖e_N‖²_Qf
//!   + Σ_{j=0}^{Hc−1} ( ‖u_j − u_ref,j‖²_Qu + ‖u_j − u_{j−1}‖²_Qrate )
//!   + Σ_{k=1}^{N} Σ_i ( l1_i s_{k,i} + l2_i s_{k,i}² )          (soft state bounds)
//! s.t. x_0 = x̂,  x_{k+1} = f(x_k, u_k, dt),
//!      u_min ≤ u_j ≤ u_max,  |u_j − u_{j−1}| ≤ rate_max·dt,
//!      x_min − s_k ≤ x_k ≤ x_max + s_k,  s_k ≥ 0
//! ```
//!
//! where `‖e‖²_W = Σ_i W_i e_i²`. With `Hc = N` this is exactly the cost of the `ocp_solve`
//! tool's problem files.

use crate::Error;
use crate::bicycle::KinematicBicycle;
use crate::error::{check_finite, check_vector};
use crate::model::Model;

/// Diagonal cost weights (all finite and ≥ 0).
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Weights {
    /// State-error weights `Qe` (nx) on stages 0…N−1.
    pub state: Vec<f64>,
    /// Input weights `Qu` (nu) on `u_j − u_ref,j`.
    pub input: Vec<f64>,
    /// Input-rate weights `Qrate` (nu) on `u_j − u_{j−1}` (per step, not per second).
    pub rate: Vec<f64>,
    /// Terminal state-error weights `Qf` (nx) on stage N.
    pub terminal: Vec<f64>,
}

/// Soft state bounds: violating them costs `l1·s + l2·s²` per component and stage, so the problem
/// stays feasible whatever the measured state. Use ±∞ for a side that is absent.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct SoftStateBounds {
    /// Lower bounds (nx, may be −∞).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_util::lower"))]
    pub lower: Vec<f64>,
    /// Upper bounds (nx, may be +∞).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_util::upper"))]
    pub upper: Vec<f64>,
    /// Linear (L1) penalty per unit of violation (nx, ≥ 0). An L1 weight larger than the
    /// constraint's multiplier makes the soft bound exact when it can be met.
    pub l1: Vec<f64>,
    /// Quadratic (L2) penalty (nx, ≥ 0).
    pub l2: Vec<f64>,
}

/// Input box, input-rate box and optional soft state bounds.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Bounds {
    /// Lower input bounds (nu, may be −∞).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_util::lower"))]
    pub u_min: Vec<f64>,
    /// Upper input bounds (nu, may be +∞).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_util::upper"))]
    pub u_max: Vec<f64>,
    /// Rate limits in input units per second (nu); `None` = unbounded. The first move is limited
    /// against the last applied input.
    pub rate_max: Vec<Option<f64>>,
    /// Soft state bounds, if any.
    #[cfg_attr(feature = "serde", serde(default))]
    pub state: Option<SoftStateBounds>,
}

/// Everything that defines the problem apart from the model.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct OcpConfig {
    /// Shooting interval (s, > 0).
    pub dt: f64,
    /// Prediction horizon N (≥ 1 steps).
    pub horizon: usize,
    /// Control horizon Hc (1…N); inputs after it are held. `None` = N.
    #[cfg_attr(feature = "serde", serde(default))]
    pub control_horizon: Option<usize>,
    /// Cost weights.
    pub weights: Weights,
    /// Bounds.
    pub bounds: Bounds,
}

/// A validated optimal control problem for model `M`. With the `serde` feature it is written as
/// `{"model": …, "config": …}` and read back through [`Ocp::new`]'s validation.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(
        try_from = "OcpFields<M>",
        into = "OcpFields<M>",
        bound(
            serialize = "M: Clone + serde::Serialize",
            deserialize = "M: Model + serde::Deserialize<'de>"
        )
    )
)]
pub struct Ocp<M> {
    model: M,
    config: OcpConfig,
    hc: usize,
}

/// The serialised form of an [`Ocp`].
#[cfg(feature = "serde")]
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct OcpFields<M> {
    model: M,
    config: OcpConfig,
}

#[cfg(feature = "serde")]
impl<M: Model> TryFrom<OcpFields<M>> for Ocp<M> {
    type Error = Error;
    fn try_from(f: OcpFields<M>) -> Result<Self, Error> {
        Ocp::new(f.model, f.config)
    }
}

#[cfg(feature = "serde")]
impl<M> From<Ocp<M>> for OcpFields<M> {
    fn from(o: Ocp<M>) -> Self {
        Self {
            model: o.model,
            config: o.config,
        }
    }
}

fn check_nonneg(name: &'static str, v: &[f64], n: usize) -> Result<(), Error> {
    check_vector(name, v, n)?;
    if let Some(&w) = v.iter().find(|w| **w < 0.0) {
        return Err(Error::Invalid {
            name,
            value: w,
            reason: "weights and penalties must be ≥ 0",
        });
    }
    Ok(())
}

fn check_box(
    lo_name: &'static str,
    lo: &[f64],
    hi_name: &'static str,
    hi: &[f64],
    n: usize,
) -> Result<(), Error> {
    for (name, v) in [(lo_name, lo), (hi_name, hi)] {
        if v.len() != n {
            return Err(Error::Dimension {
                name,
                expected: n,
                actual: v.len(),
            });
        }
        if let Some(i) = v.iter().position(|x| x.is_nan()) {
            return Err(Error::NotFinite {
                name,
                index: i,
                value: v[i],
            });
        }
    }
    for i in 0..n {
        if lo[i] > hi[i] || lo[i] == f64::INFINITY || hi[i] == f64::NEG_INFINITY {
            return Err(Error::Invalid {
                name: lo_name,
                value: lo[i],
                reason: "lower bound must be below the upper bound and not +∞",
            });
        }
    }
    Ok(())
}

impl<M: Model> Ocp<M> {
    /// Validates `config` against `model`.
    ///
    /// # Errors
    /// An [`Error`] naming the first bad field: wrong lengths, NaN, negative weights, empty
    /// boxes, non-positive rate limits or time step, horizons out of range.
    pub fn new(model: M, config: OcpConfig) -> Result<Self, Error> {
        let (nx, nu) = (model.nx(), model.nu());
        for (name, n) in [("model.nx", nx), ("model.nu", nu)] {
            if n == 0 || n > MAX_DIM {
                return Err(Error::Invalid {
                    name,
                    value: n as f64,
                    reason: "dimensions must be between 1 and MAX_DIM (16)",
                });
            }
        }
        check_finite("dt", &[config.dt])?;
        if config.dt <= 0.0 {
            return Err(Error::Invalid {
                name: "dt",
                value: config.dt,
                reason: "must be positive",
            });
        }
        if config.horizon == 0 {
            return Err(Error::Invalid {
                name: "horizon",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        let hc = config.control_horizon.unwrap_or(config.horizon);
        if hc == 0 || hc > config.horizon {
            return Err(Error::Invalid {
                name: "control_horizon",
                value: hc as f64,
                reason: "must be between 1 and the prediction horizon",
            });
        }
        let w = &config.weights;
        check_nonneg("weights.state", &w.state, nx)?;
        check_nonneg("weights.input", &w.input, nu)?;
        check_nonneg("weights.rate", &w.rate, nu)?;
        check_nonneg("weights.terminal", &w.terminal, nx)?;
        let b = &config.bounds;
        check_box("bounds.u_min", &b.u_min, "bounds.u_max", &b.u_max, nu)?;
        if b.rate_max.len() != nu {
            return Err(Error::Dimension {
                name: "bounds.rate_max",
                expected: nu,
                actual: b.rate_max.len(),
            });
        }
        for r in b.rate_max.iter().flatten() {
            if !(r.is_finite() && *r > 0.0) {
                return Err(Error::Invalid {
                    name: "bounds.rate_max",
                    value: *r,
                    reason: "rate limits must be finite and positive (use null for none)",
                });
            }
        }
        if let Some(s) = &b.state {
            check_box(
                "bounds.state.lower",
                &s.lower,
                "bounds.state.upper",
                &s.upper,
                nx,
            )?;
            check_nonneg("bounds.state.l1", &s.l1, nx)?;
            check_nonneg("bounds.state.l2", &s.l2, nx)?;
            for i in 0..nx {
                let finite_side = s.lower[i].is_finite() || s.upper[i].is_finite();
                if finite_side && s.l1[i] == 0.0 && s.l2[i] == 0.0 {
                    return Err(Error::Invalid {
                        name: "bounds.state.l1",
                        value: 0.0,
                        reason: "a bounded state needs a positive l1 or l2 penalty",
                    });
                }
            }
        }
        Ok(Self { model, config, hc })
    }

    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }
    /// The configuration.
    pub fn config(&self) -> &OcpConfig {
        &self.config
    }
    /// Number of states.
    pub fn nx(&self) -> usize {
        self.model.nx()
    }
    /// Number of inputs.
    pub fn nu(&self) -> usize {
        self.model.nu()
    }
    /// Prediction horizon N.
    pub fn horizon(&self) -> usize {
        self.config.horizon
    }
    /// Control horizon Hc.
    pub fn control_horizon(&self) -> usize {
        self.hc
    }
    /// Shooting interval (s).
    pub fn dt(&self) -> f64 {
        self.config.dt
    }

    /// Rate limit of input `i` per step (`rate_max·dt`), if any.
    pub fn rate_per_step(&self, i: usize) -> Option<f64> {
        self.config.bounds.rate_max[i].map(|r| r * self.config.dt)
    }

    /// Tracking error `x − r` with angle states wrapped, written to `e`.
    ///
    /// # Panics
    /// If `x` or `r` is shorter than `e`, or `e` is shorter than an angle state's index.
    pub fn state_error(&self, x: &[f64], r: &[f64], e: &mut [f64]) {
        for i in 0..e.len() {
            e[i] = x[i] - r[i];
        }
        for &i in self.model.angle_states() {
            e[i] = wrap_angle(e[i]);
        }
    }

    /// The cost `J` of a trajectory (see the module docs), with `u_prev = u_{−1}`. The soft
    /// state penalties are evaluated exactly (`s = max(0, violation)`).
    ///
    /// # Panics
    /// If `traj`, `u_prev` or `preview` are not shaped for this problem.
    pub fn cost(&self, traj: &Trajectory, u_prev: &[f64], preview: &Preview) -> f64 {
        let (nx, n) = (self.nx(), self.horizon());
        let w = &self.config.weights;
        let mut e = [0.0; MAX_DIM];
        let mut j = 0.0;
        for k in 0..=n {
            let e = &mut e[..nx];
            self.state_error(traj.state(k), preview.state(k), e);
            let q = if k < n { &w.state } else { &w.terminal };
            j += e.iter().zip(q).map(|(e, q)| q * e * e).sum::<f64>();
            if k >= 1 {
                j += self.soft_penalty(traj.state(k));
            }
        }
        for k in 0..self.hc {
            let u = traj.input(k);
            let up = if k == 0 { u_prev } else { traj.input(k - 1) };
            let ur = preview.input(k);
            for i in 0..self.nu() {
                j += w.input[i] * (u[i] - ur[i]).powi(2) + w.rate[i] * (u[i] - up[i]).powi(2);
            }
        }
        j
    }

    /// The ℓ1 violation of the hard input bounds by `traj` with `u_prev = u_{−1}`:
    /// `Σ_j Σ_i max(0, u_min,i − u_j,i, u_j,i − u_max,i) + max(0, |u_j,i − u_{j−1},i| − r_i·dt)`
    /// over the control horizon (0 for a trajectory inside its bounds).
    ///
    /// # Panics
    /// If `traj` or `u_prev` is not shaped for this problem.
    pub fn bound_violation(&self, traj: &Trajectory, u_prev: &[f64]) -> f64 {
        let b = &self.config.bounds;
        let mut v = 0.0;
        for j in 0..self.hc {
            let u = traj.input(j);
            let up = if j == 0 { u_prev } else { traj.input(j - 1) };
            for i in 0..self.nu() {
                v += (b.u_min[i] - u[i]).max(u[i] - b.u_max[i]).max(0.0);
                if let Some(r) = self.rate_per_step(i) {
                    v += ((u[i] - up[i]).abs() - r).max(0.0);
                }
            }
        }
        v
    }

    /// The soft-bound penalty `Σ_i l1_i s_i + l2_i s_i²` of one state.
    pub fn soft_penalty(&self, x: &[f64]) -> f64 {
        let Some(s) = &self.config.bounds.state else {
            return 0.0;
        };
        let mut p = 0.0;
        for i in 0..x.len() {
            let v = (s.lower[i] - x[i]).max(x[i] - s.upper[i]).max(0.0);
            p += s.l1[i] * v + s.l2[i] * v * v;
        }
        p
    }
}

/// Largest state or input dimension the crate's fixed-size scratch buffers hold.
pub const MAX_DIM: usize = 16;

/// Wraps an angle to [−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    a - std::f64::consts::TAU * (a / std::f64::consts::TAU).round()
}

/// The paper's problem (the vehicle preset, NOTES items 2 and 4–5): kinematic bicycle with
/// `L = 1 m`, explicit Euler, `dt = 0.1 s`, `N = Hc = 10`, `Qe = Qf = diag(1, 1, 0.5)`,
/// `Qu = diag(0.01, 0.01)`, `Qrate = diag(0.1, 1)`, `0 ≤ v ≤ 1 m/s`, `|δ| ≤ 0.6 rad`,
/// `|δ̇| ≤ 0.42 rad/s`.
pub fn paper_preset() -> Ocp<KinematicBicycle> {
    let model = KinematicBicycle::paper();
    let config = OcpConfig {
        dt: 0.1,
        horizon: 10,
        control_horizon: None,
        weights: Weights {
            state: vec![1.0, 1.0, 0.5],
            input: vec![0.01, 0.01],
            rate: vec![0.1, 1.0],
            terminal: vec![1.0, 1.0, 0.5],
        },
        bounds: Bounds {
            u_min: vec![0.0, -0.6],
            u_max: vec![1.0, 0.6],
            rate_max: vec![None, Some(0.42)],
            state: None,
        },
    };
    // The preset's values are valid by construction.
    Ocp {
        model,
        config,
        hc: 10,
    }
}

/// The reference preview over the horizon: states `r_0…r_N` and reference inputs
/// `u_ref,0…u_ref,N−1`.
#[derive(Debug, Clone, PartialEq)]
pub struct Preview {
    nx: usize,
    nu: usize,
    n: usize,
    states: Vec<f64>,
    inputs: Vec<f64>,
}

impl Preview {
    /// A zero preview for `nx` states, `nu` inputs and horizon `n`.
    pub fn new(nx: usize, nu: usize, n: usize) -> Self {
        Self {
            nx,
            nu,
            n,
            states: vec![0.0; (n + 1) * nx],
            inputs: vec![0.0; n * nu],
        }
    }
    /// A zero preview shaped for `ocp`.
    pub fn for_ocp<M: Model>(ocp: &Ocp<M>) -> Self {
        Self::new(ocp.nx(), ocp.nu(), ocp.horizon())
    }
    /// Horizon N.
    pub fn horizon(&self) -> usize {
        self.n
    }
    /// Reference state `r_k`, k = 0…N.
    ///
    /// # Panics
    /// If `k` is beyond the horizon (as slice indexing does).
    pub fn state(&self, k: usize) -> &[f64] {
        &self.states[k * self.nx..(k + 1) * self.nx]
    }
    /// Mutable reference state `r_k`.
    pub fn state_mut(&mut self, k: usize) -> &mut [f64] {
        &mut self.states[k * self.nx..(k + 1) * self.nx]
    }
    /// Reference input `u_ref,k`, k = 0…N−1.
    ///
    /// # Panics
    /// If `k` is beyond the horizon (as slice indexing does).
    pub fn input(&self, k: usize) -> &[f64] {
        &self.inputs[k * self.nu..(k + 1) * self.nu]
    }
    /// Mutable reference input `u_ref,k`.
    pub fn input_mut(&mut self, k: usize) -> &mut [f64] {
        &mut self.inputs[k * self.nu..(k + 1) * self.nu]
    }
    /// Sets every reference input to `u_ref`.
    pub fn set_all_inputs(&mut self, u_ref: &[f64]) {
        for k in 0..self.n {
            self.input_mut(k).copy_from_slice(u_ref);
        }
    }
    pub(crate) fn check<M: Model>(&self, ocp: &Ocp<M>) -> Result<(), Error> {
        if self.nx != ocp.nx() || self.nu != ocp.nu() || self.n != ocp.horizon() {
            return Err(Error::ShapeMismatch {
                expected: format!("nx={} nu={} N={}", ocp.nx(), ocp.nu(), ocp.horizon()),
                actual: format!("nx={} nu={} N={}", self.nx, self.nu, self.n),
            });
        }
        check_finite("preview.states", &self.states)?;
        check_finite("preview.inputs", &self.inputs)
    }
}

/// A state and input trajectory `x_0…x_N`, `u_0…u_{N−1}` (inputs after Hc equal `u_{Hc−1}`).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    nx: usize,
    nu: usize,
    n: usize,
    x: Vec<f64>,
    u: Vec<f64>,
}

impl Trajectory {
    /// A zero trajectory for `nx` states, `nu` inputs and horizon `n`.
    pub fn new(nx: usize, nu: usize, n: usize) -> Self {
        Self {
            nx,
            nu,
            n,
            x: vec![0.0; (n + 1) * nx],
            u: vec![0.0; n * nu],
        }
    }
    /// A zero trajectory shaped for `ocp`.
    pub fn for_ocp<M: Model>(ocp: &Ocp<M>) -> Self {
        Self::new(ocp.nx(), ocp.nu(), ocp.horizon())
    }
    /// An initial guess: the reference states (with `x_0 = x0`) and every input `u`.
    pub fn from_reference(x0: &[f64], preview: &Preview, u: &[f64]) -> Self {
        let mut t = Self::new(preview.nx, preview.nu, preview.n);
        for k in 0..=t.n {
            let src = if k == 0 { x0 } else { preview.state(k) };
            t.state_mut(k).copy_from_slice(src);
        }
        for k in 0..t.n {
            t.input_mut(k).copy_from_slice(u);
        }
        t
    }
    /// An initial guess by simulating `model` from `x0` with every input equal to `u`.
    pub fn from_rollout<M: Model>(ocp: &Ocp<M>, x0: &[f64], u: &[f64]) -> Self {
        let mut t = Self::for_ocp(ocp);
        t.state_mut(0).copy_from_slice(x0);
        for k in 0..t.n {
            t.input_mut(k).copy_from_slice(u);
            let (head, tail) = t.x.split_at_mut((k + 1) * t.nx);
            ocp.model()
                .step(&head[k * t.nx..], u, ocp.dt(), &mut tail[..t.nx]);
        }
        t
    }
    /// Horizon N.
    pub fn horizon(&self) -> usize {
        self.n
    }
    /// State `x_k`, k = 0…N.
    ///
    /// # Panics
    /// If `k` is beyond the horizon (as slice indexing does).
    pub fn state(&self, k: usize) -> &[f64] {
        &self.x[k * self.nx..(k + 1) * self.nx]
    }
    /// Mutable state `x_k`.
    pub fn state_mut(&mut self, k: usize) -> &mut [f64] {
        &mut self.x[k * self.nx..(k + 1) * self.nx]
    }
    /// Input `u_k`, k = 0…N−1.
    ///
    /// # Panics
    /// If `k` is beyond the horizon (as slice indexing does).
    pub fn input(&self, k: usize) -> &[f64] {
        &self.u[k * self.nu..(k + 1) * self.nu]
    }
    /// Mutable input `u_k`.
    pub fn input_mut(&mut self, k: usize) -> &mut [f64] {
        &mut self.u[k * self.nu..(k + 1) * self.nu]
    }
    /// All states, stage after stage.
    pub fn states(&self) -> &[f64] {
        &self.x
    }
    /// All inputs, stage after stage.
    pub fn inputs(&self) -> &[f64] {
        &self.u
    }
    /// Whether every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.x.iter().chain(&self.u).all(|v| v.is_finite())
    }
    /// Shifts by one step for warm starting: `x_k ← x_{k+1}`, `u_k ← u_{k+1}`; the last input
    /// is repeated and the last state propagated with it.
    pub fn shift<M: Model>(&mut self, ocp: &Ocp<M>) {
        let (nx, nu, n) = (self.nx, self.nu, self.n);
        self.x.copy_within(nx.., 0);
        self.u.copy_within(nu.., 0);
        if n >= 2 {
            let (a, b) = self.u.split_at_mut((n - 1) * nu);
            b.copy_from_slice(&a[(n - 2) * nu..]);
        }
        let mut last = [0.0; MAX_DIM];
        ocp.model().step(
            self.state(n - 1),
            self.input(n - 1),
            ocp.dt(),
            &mut last[..nx],
        );
        self.state_mut(n).copy_from_slice(&last[..nx]);
    }
    pub(crate) fn shape_matches<M: Model>(&self, ocp: &Ocp<M>) -> bool {
        self.nx == ocp.nx() && self.nu == ocp.nu() && self.n == ocp.horizon()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bound_violation_sums_every_box_and_rate_excess() {
        // The paper's bounds: 0 ≤ v ≤ 1, |δ| ≤ 0.6, |δ_j − δ_{j−1}| ≤ 0.042 per step.
        let ocp = paper_preset();
        let u_prev = [0.5, 0.0];
        let mut traj = Trajectory::for_ocp(&ocp);
        for k in 0..ocp.horizon() {
            traj.input_mut(k).copy_from_slice(&u_prev);
        }
        assert_eq!(ocp.bound_violation(&traj, &u_prev), 0.0);
        // v 0.2 above its box at stage 3; δ 0.1 below its box at stage 7, which also steps
        // 0.7 − 0.042 from stage 6 and 0.7 − 0.042 back to stage 8; u_prev itself is not checked
        // against the box, only the rate from it.
        traj.input_mut(3)[0] = 1.2;
        traj.input_mut(7)[1] = -0.7;
        let expected = 0.2 + 0.1 + 2.0 * (0.7 - 0.042);
        let v = ocp.bound_violation(&traj, &u_prev);
        assert!((v - expected).abs() < 1e-12, "{v} vs {expected}");
        // A rate step from u_prev at stage 0.
        let mut traj = Trajectory::for_ocp(&ocp);
        for k in 0..ocp.horizon() {
            traj.input_mut(k).copy_from_slice(&[0.5, 0.1]);
        }
        let v = ocp.bound_violation(&traj, &u_prev);
        assert!((v - (0.1 - 0.042)).abs() < 1e-12, "{v}");
    }
}
