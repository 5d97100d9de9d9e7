//! Nonlinear model predictive control by direct multiple shooting.
//!
//! * **Models** implement [`Model`] — the discrete step `x⁺ = f(x, u, dt)` written once,
//!   generically over a [`Scalar`], with Jacobians analytic or by forward-mode automatic
//!   differentiation ([`Dual`] numbers). Shipped: the [`KinematicBicycle`] (rear axle, states
//!   `x y ψ`, inputs `v δ`, Euler or RK4) and the [`ActuatedBicycle`] (speed and steering as
//!   states, acceleration and steering rate as inputs). Their states and inputs also have named
//!   types ([`BicycleState`], [`BicycleInput`], [`ActuatedState`], [`ActuatedInput`], each
//!   converting to and from its nalgebra vector) through [`TypedModel`]; the slice path stays for
//!   any model.
//! * **The problem** ([`Ocp`]): prediction and control horizons, the least-squares cost on
//!   state error (heading wrapped), input against a reference input, input rate and terminal
//!   state; input boxes; input-rate boxes in units per second including the first move;
//!   optional soft state bounds with L1 and L2 slack penalties; a time-varying [`Preview`].
//!   [`paper_preset`] is the paper's vehicle problem.
//! * **Solvers** implement [`Solver`]. [`Sqp`] runs a globalised SQP to convergence (exact
//!   Hessian of the Lagrangian by default, see [`Hessian`]; ℓ1-merit line search) or one
//!   Gauss–Newton real-time iteration per step over a [`QpBackend`]: [`ClarabelQp`] (sparse interior point,
//!   pattern built once, values updated in place), [`RiccatiQp`] (an interior-point method
//!   whose Newton steps are a Riccati recursion: O(N), allocation-free — the fast one for long
//!   horizons) or [`CondensedQp`] (the states condensed out, the dense input QP solved by a dual
//!   active-set method: the fast one for short horizons without soft state bounds).
//! * **The [`Controller`]** (built from a named [`ControllerSetup`]) shifts the previous solution as warm start, and always returns a
//!   finite [`Command`] inside the input box and rate limits, falling back to the previous plan
//!   and then to a controlled stop.
//! * **References** ([`reference`](mod@reference)): time-parametrised curves or waypoint polylines, with
//!   progress by nearest point, and the paper's two trajectories;
//!   [`ProfiledPath`](reference::ProfiledPath) gives a polyline a speed profile a car can drive
//!   (curvature, steering-rate and acceleration limits) and stops with a dwell.
//!
//! The equations, the algorithms and the deviations from the paper are in `docs/nmpc.md` of
//! the repository.
//!
//! # Example
//!
//! Track trajectory (a) of the paper with the paper's problem and the Riccati solver:
//!
//! ```
//! use nmpc::reference::{CurveReference, PaperTrajectoryA, Curve};
//! use nmpc::{
//!     paper_preset, BicycleState, Controller, ControllerOptions, ControllerSetup, RiccatiSqp,
//!     TypedModel,
//! };
//!
//! # fn main() -> nmpc::Result<()> {
//! let ocp = paper_preset();
//! let solver = RiccatiSqp::new(&ocp)?;
//! let curve = PaperTrajectoryA::new(0.8)?;
//! let start = curve.sample(0.0);
//! let model = *ocp.model();
//! let mut controller = Controller::new(ControllerSetup {
//!     ocp,
//!     solver: Box::new(solver),
//!     reference: Box::new(CurveReference::time_indexed(curve)),
//!     initial_input: vec![0.0, 0.0],
//!     options: ControllerOptions::default(),
//! })?;
//! let mut x = BicycleState::new(start.x, start.y, start.psi);
//! for k in 0..50 {
//!     let command = controller.step_typed(&x, k as f64 * 0.1)?;
//!     let u = command.input; // a BicycleInput { speed, steering }
//!     assert!(u.speed >= 0.0 && u.speed <= 1.0 && u.steering.abs() <= 0.6);
//!     x = model.step_typed(&x, &u, 0.1);
//! }
//! let target = curve_point(5.0);
//! assert!((x.x - target[0]).hypot(x.y - target[1]) < 0.2);
//! # Ok(())
//! # }
//! # fn curve_point(t: f64) -> [f64; 2] {
//! #     let s = PaperTrajectoryA::new(0.8).unwrap().sample(t);
//! #     [s.x, s.y]
//! # }
//! ```
#![forbid(unsafe_code)]
#![deny(missing_docs)]
// Index loops mirror the stage-wise equations (k, i, j as in docs/nmpc.md); the model and
// QP seams pass the step, Jacobians and workspace explicitly so nothing allocates.
#![allow(clippy::needless_range_loop, clippy::too_many_arguments)]

mod bicycle;
mod clarabel_qp;
mod condensed;
mod controller;
mod error;
mod model;
mod ocp;
#[cfg(feature = "json")]
pub mod problem_file;
pub mod qp;
pub mod reference;
mod riccati;
mod scalar;
#[cfg(feature = "serde")]
mod serde_util;
mod sqp;

pub use bicycle::{
    ActuatedBicycle, ActuatedInput, ActuatedState, BicycleInput, BicycleState, KinematicBicycle,
};
pub use clarabel_qp::ClarabelQp;
pub use condensed::CondensedQp;
pub use controller::{
    Command, CommandStatus, Controller, ControllerOptions, ControllerSetup, TypedCommand,
};
pub use error::{Error, Result};
pub use model::{
    AdWorkspace, Coordinates, Integrator, Model, PathSample, PathTracking, TypedModel,
    jacobian_error, linearize_forward_ad, weighted_hessian_forward_ad,
};
/// The nalgebra this crate was built with (for the shipped models' typed states and inputs).
pub use nalgebra;
pub use ocp::{
    Bounds, MAX_DIM, Ocp, OcpConfig, Preview, SoftStateBounds, Trajectory, Weights, paper_preset,
    wrap_angle,
};
pub use qp::QpBackend;
pub use riccati::{IpmSettings, RiccatiQp};
pub use scalar::{Dual, Scalar};
pub use sqp::{
    ClarabelSqp, CondensedSqp, Hessian, RiccatiSqp, SolveMode, SolveOptions, SolveReport,
    SolveStatus, Solver, Sqp,
};

/// The README's examples, compiled (and run where they can be) as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
