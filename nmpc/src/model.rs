//! The model seam: discrete dynamics `x⁺ = f(x, u, dt)` and their Jacobians.
//!
//! A model writes its step once, generically over [`Scalar`]. The solvers then get
//! * the value by calling it with `f64`;
//! * the Jacobians from [`Model::linearize`]: analytic if the model overrides it, otherwise by
//!   forward-mode automatic differentiation with [`Dual`] numbers ([`linearize_forward_ad`]),
//!   exact to rounding.
//!
//! Finite differences are only a check ([`jacobian_error`]): every shipped model is tested
//! against them.

use crate::scalar::{Dual, HyperDual, Scalar};

/// How continuous dynamics `ẋ = g(x, u)` are turned into a discrete step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Integrator {
    /// Explicit Euler, `x⁺ = x + dt·g(x, u)` (the paper's eqs. 40–42).
    #[default]
    Euler,
    /// Classical fourth-order Runge–Kutta with the input held over the step.
    Rk4,
}

impl Integrator {
    /// Integrates `ẋ = g(x)` over `dt` from `x`, for models of fixed dimension `N`.
    pub fn integrate<T: Scalar, const N: usize>(
        self,
        x: [T; N],
        dt: f64,
        g: impl Fn(&[T; N]) -> [T; N],
    ) -> [T; N] {
        let h = T::cst(dt);
        let axpy = |a: &[T; N], k: &[T; N], s: T| -> [T; N] {
            let mut out = *a;
            for i in 0..N {
                out[i] = a[i] + s * k[i];
            }
            out
        };
        match self {
            Integrator::Euler => axpy(&x, &g(&x), h),
            Integrator::Rk4 => {
                let half = T::cst(0.5 * dt);
                let k1 = g(&x);
                let k2 = g(&axpy(&x, &k1, half));
                let k3 = g(&axpy(&x, &k2, half));
                let k4 = g(&axpy(&x, &k3, h));
                let mut out = x;
                let sixth = T::cst(dt / 6.0);
                for i in 0..N {
                    out[i] =
                        x[i] + sixth * (k1[i] + T::cst(2.0) * k2[i] + T::cst(2.0) * k3[i] + k4[i]);
                }
                out
            }
        }
    }
}

/// Scratch space for forward-mode differentiation, allocated once by each solver.
#[derive(Debug, Clone)]
pub struct AdWorkspace {
    x: Vec<Dual>,
    u: Vec<Dual>,
    out: Vec<Dual>,
    hx: Vec<HyperDual>,
    hu: Vec<HyperDual>,
    hout: Vec<HyperDual>,
}

impl AdWorkspace {
    /// Scratch space for a model with `nx` states and `nu` inputs.
    pub fn new(nx: usize, nu: usize) -> Self {
        Self {
            x: vec![Dual::default(); nx],
            u: vec![Dual::default(); nu],
            out: vec![Dual::default(); nx],
            hx: vec![HyperDual::default(); nx],
            hu: vec![HyperDual::default(); nu],
            hout: vec![HyperDual::default(); nx],
        }
    }
}

/// A discrete-time dynamic model `x⁺ = f(x, u, dt)`.
///
/// Slices passed to the methods have exactly [`Model::nx`] and [`Model::nu`] entries; the
/// solvers guarantee this. Implementations may panic on shorter slices (as slice indexing does)
/// and must not panic for any finite values.
pub trait Model {
    /// Number of states.
    fn nx(&self) -> usize;
    /// Number of inputs.
    fn nu(&self) -> usize;
    /// Indices of the states that are angles: their tracking errors are wrapped to (−π, π].
    fn angle_states(&self) -> &[usize] {
        &[]
    }
    /// The discrete step: writes `f(x, u, dt)` to `next`.
    fn step<T: Scalar>(&self, x: &[T], u: &[T], dt: f64, next: &mut [T]);
    /// The step and its Jacobians: writes `f(x, u, dt)` to `next`, `∂f/∂x` to `a` (nx × nx,
    /// row-major) and `∂f/∂u` to `b` (nx × nu, row-major).
    ///
    /// The default uses forward-mode automatic differentiation ([`linearize_forward_ad`]);
    /// override it with analytic Jacobians where the model gives them.
    fn linearize(
        &self,
        x: &[f64],
        u: &[f64],
        dt: f64,
        next: &mut [f64],
        a: &mut [f64],
        b: &mut [f64],
        ws: &mut AdWorkspace,
    ) where
        Self: Sized,
    {
        linearize_forward_ad(self, x, u, dt, next, a, b, ws);
    }
    /// The curvature of the step weighted by `w` (one weight per state): writes
    /// `Σ_i w_i ∇²f_i(x, u, dt)` to `out`, an (nx + nu) × (nx + nu) row-major symmetric matrix
    /// over the variables `(x, u)`. The exact-Hessian SQP ([`crate::Hessian::Exact`]) calls it
    /// with the dynamics multipliers as weights.
    ///
    /// The default uses hyper-dual numbers ([`weighted_hessian_forward_ad`]), exact to rounding;
    /// override it with analytic second derivatives where the model gives them.
    fn weighted_hessian(
        &self,
        x: &[f64],
        u: &[f64],
        dt: f64,
        w: &[f64],
        out: &mut [f64],
        ws: &mut AdWorkspace,
    ) where
        Self: Sized,
    {
        weighted_hessian_forward_ad(self, x, u, dt, w, out, ws);
    }
    /// The input that brings the system to a controlled stop from state `x` (the controller
    /// moves towards it within the input box and rate limits when it has no usable plan). The
    /// default holds the last input.
    fn stop_input(&self, _x: &[f64], u_prev: &[f64], out: &mut [f64]) {
        out.copy_from_slice(u_prev);
    }
}

/// Jacobians of [`Model::step`] by forward-mode automatic differentiation: one pass with dual
/// numbers per state and input direction.
#[allow(clippy::too_many_arguments)]
pub fn linearize_forward_ad<M: Model>(
    model: &M,
    x: &[f64],
    u: &[f64],
    dt: f64,
    next: &mut [f64],
    a: &mut [f64],
    b: &mut [f64],
    ws: &mut AdWorkspace,
) {
    let (nx, nu) = (model.nx(), model.nu());
    if ws.x.len() != nx || ws.u.len() != nu {
        *ws = AdWorkspace::new(nx, nu);
    }
    for dir in 0..nx + nu {
        for (i, d) in ws.x.iter_mut().enumerate() {
            *d = Dual::new(x[i], if i == dir { 1.0 } else { 0.0 });
        }
        for (j, d) in ws.u.iter_mut().enumerate() {
            *d = Dual::new(u[j], if nx + j == dir { 1.0 } else { 0.0 });
        }
        model.step(&ws.x, &ws.u, dt, &mut ws.out);
        for i in 0..nx {
            if dir < nx {
                a[i * nx + dir] = ws.out[i].du;
            } else {
                b[i * nu + (dir - nx)] = ws.out[i].du;
            }
        }
    }
    for i in 0..nx {
        next[i] = ws.out[i].re;
    }
}

/// `Σ_i w_i ∇²f_i(x, u, dt)` of [`Model::step`] by forward-mode automatic differentiation with
/// hyper-dual numbers: one pass per pair of variables (`(nx + nu)(nx + nu + 1)/2` passes), written
/// to `out` ((nx + nu)², row-major, symmetric).
pub fn weighted_hessian_forward_ad<M: Model>(
    model: &M,
    x: &[f64],
    u: &[f64],
    dt: f64,
    w: &[f64],
    out: &mut [f64],
    ws: &mut AdWorkspace,
) {
    let (nx, nu) = (model.nx(), model.nu());
    let nv = nx + nu;
    if ws.hx.len() != nx || ws.hu.len() != nu {
        *ws = AdWorkspace::new(nx, nu);
    }
    for i in 0..nv {
        for j in i..nv {
            let seed = |d: usize| {
                (
                    if d == i { 1.0 } else { 0.0 },
                    if d == j { 1.0 } else { 0.0 },
                )
            };
            for (d, h) in ws.hx.iter_mut().enumerate() {
                let (a, b) = seed(d);
                *h = HyperDual::new(x[d], a, b, 0.0);
            }
            for (d, h) in ws.hu.iter_mut().enumerate() {
                let (a, b) = seed(nx + d);
                *h = HyperDual::new(u[d], a, b, 0.0);
            }
            model.step(&ws.hx, &ws.hu, dt, &mut ws.hout);
            let v: f64 = ws.hout.iter().zip(w).map(|(o, w)| o.ab * w).sum();
            out[i * nv + j] = v;
            out[j * nv + i] = v;
        }
    }
}

/// Largest absolute difference between the model's Jacobians ([`Model::linearize`]) and central
/// finite differences with step `h`, at `(x, u)`. The check that any model's Jacobians must pass.
pub fn jacobian_error<M: Model>(model: &M, x: &[f64], u: &[f64], dt: f64, h: f64) -> f64 {
    let (nx, nu) = (model.nx(), model.nu());
    let mut next = vec![0.0; nx];
    let mut a = vec![0.0; nx * nx];
    let mut b = vec![0.0; nx * nu];
    let mut ws = AdWorkspace::new(nx, nu);
    model.linearize(x, u, dt, &mut next, &mut a, &mut b, &mut ws);
    let mut plus = vec![0.0; nx];
    let mut minus = vec![0.0; nx];
    let mut worst: f64 = 0.0;
    let mut xp = x.to_vec();
    let mut up = u.to_vec();
    for dir in 0..nx + nu {
        let perturb = |xp: &mut [f64], up: &mut [f64], s: f64| {
            if dir < nx {
                xp[dir] = x[dir] + s;
            } else {
                up[dir - nx] = u[dir - nx] + s;
            }
        };
        perturb(&mut xp, &mut up, h);
        model.step(&xp, &up, dt, &mut plus);
        perturb(&mut xp, &mut up, -h);
        model.step(&xp, &up, dt, &mut minus);
        perturb(&mut xp, &mut up, 0.0);
        for i in 0..nx {
            let fd = (plus[i] - minus[i]) / (2.0 * h);
            let an = if dir < nx {
                a[i * nx + dir]
            } else {
                b[i * nu + dir - nx]
            };
            worst = worst.max((fd - an).abs());
        }
    }
    let mut value = vec![0.0; nx];
    model.step(x, u, dt, &mut value);
    for i in 0..nx {
        worst = worst.max((value[i] - next[i]).abs());
    }
    worst
}

/// One point of a planar path to follow: pose, speed along the path and curvature.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct PathSample {
    /// Position x (m, world frame, x forward/east).
    pub x: f64,
    /// Position y (m, world frame, y left/north).
    pub y: f64,
    /// Heading (rad, counter-clockwise from the x axis).
    pub psi: f64,
    /// Reference speed (m/s).
    pub speed: f64,
    /// Signed curvature (1/m, positive turning left).
    pub curvature: f64,
}

/// A model of a planar vehicle that can follow a [`PathSample`] reference: it says which state
/// and input a path point asks for, and where the vehicle is.
pub trait PathTracking: Model {
    /// Writes the reference state and reference input that path sample `s` asks for.
    fn path_reference(&self, s: &PathSample, state: &mut [f64], input: &mut [f64]);
    /// The planar pose `[x, y, ψ]` of state `x`.
    fn pose(&self, x: &[f64]) -> [f64; 3];
}

/// A fixed-size vector with named components: the typed form of a model's state or input
/// (for example [`crate::BicycleState`]), read from and written to the first [`Self::DIM`]
/// entries of a `[f64; MAX_DIM]` buffer in the order of the model's slices.
pub trait Coordinates: Copy + std::fmt::Debug {
    /// Number of components (≤ [`crate::MAX_DIM`]).
    const DIM: usize;
    /// Writes the components to `out[..DIM]`.
    fn write(&self, out: &mut [f64; crate::ocp::MAX_DIM]);
    /// Reads the components from `v[..DIM]`.
    fn read(v: &[f64; crate::ocp::MAX_DIM]) -> Self;
}

/// A model whose states and inputs have named, fixed-size types (the shipped bicycles), beside
/// the generic slice path of [`Model`]. The controller's [`crate::Controller::step_typed`] and
/// [`TypedModel::step_typed`] use them, so callers never index a state positionally.
pub trait TypedModel: Model {
    /// The state, named ([`Coordinates::DIM`] = [`Model::nx`]).
    type State: Coordinates;
    /// The input, named ([`Coordinates::DIM`] = [`Model::nu`]).
    type Input: Coordinates;
    /// The discrete step [`Model::step`] on named values.
    fn step_typed(&self, x: &Self::State, u: &Self::Input, dt: f64) -> Self::State
    where
        Self: Sized,
    {
        let (mut xs, mut us, mut next) = (
            [0.0; crate::ocp::MAX_DIM],
            [0.0; crate::ocp::MAX_DIM],
            [0.0; crate::ocp::MAX_DIM],
        );
        x.write(&mut xs);
        u.write(&mut us);
        let (nx, nu) = (
            Self::State::DIM.min(crate::ocp::MAX_DIM),
            Self::Input::DIM.min(crate::ocp::MAX_DIM),
        );
        self.step(&xs[..nx], &us[..nu], dt, &mut next[..nx]);
        Self::State::read(&next)
    }
}
