//! The closed-loop controller: warm-started solves, safe commands, fallbacks.

use std::time::Duration;

use crate::Error;
use crate::error::check_vector;
use crate::model::{Coordinates, Model, TypedModel};
use crate::ocp::{MAX_DIM, Ocp, Preview, Trajectory};
use crate::reference::Reference;
use crate::sqp::{SolveOptions, SolveStatus, Solver};

/// Where a command came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum CommandStatus {
    /// From a solve that converged.
    Converged,
    /// From one real-time iteration.
    RealTimeIteration,
    /// From a solve stopped at its iteration limit.
    IterationLimit,
    /// From a solve stopped at its time limit (after at least one iteration).
    TimeLimit,
    /// The solve failed: the next input of the previous plan.
    Fallback,
    /// No usable plan left: moving towards the model's stop input within the limits.
    Stopping,
}

impl CommandStatus {
    /// The name used in logs (`converged`, `rti`, `iteration_limit`, `time_limit`, `fallback`,
    /// `stopping`).
    pub fn as_str(self) -> &'static str {
        match self {
            CommandStatus::Converged => "converged",
            CommandStatus::RealTimeIteration => "rti",
            CommandStatus::IterationLimit => "iteration_limit",
            CommandStatus::TimeLimit => "time_limit",
            CommandStatus::Fallback => "fallback",
            CommandStatus::Stopping => "stopping",
        }
    }
}

/// One control command: the input to apply now and how it was obtained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    input: [f64; MAX_DIM],
    nu: usize,
    /// Where the input came from.
    pub status: CommandStatus,
    /// SQP iterations of this step's solve.
    pub iterations: usize,
    /// QP (interior-point) iterations of this step's solve.
    pub qp_iterations: usize,
    /// Wall-clock compute time of this step's solve (see [`crate::SolveReport::solve_time`]).
    pub solve_time: Duration,
    /// Cost of the plan the solve returned (NaN if it failed).
    pub cost: f64,
}

impl Command {
    /// The input to apply: finite, inside the input box and within the rate limits of the
    /// previous command.
    pub fn input(&self) -> &[f64] {
        &self.input[..self.nu]
    }
}

/// Options of the controller.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct ControllerOptions {
    /// Options of each solve (mode, iteration and time limits).
    pub solve: SolveOptions,
}

/// What a [`Controller`] is made of, by name (`Controller::new(ControllerSetup { .. })` or
/// `ControllerSetup { .. }.build()`).
pub struct ControllerSetup<M: Model> {
    /// The problem.
    pub ocp: Ocp<M>,
    /// The solver, set up for `ocp` (e.g. [`crate::RiccatiSqp::new`]).
    pub solver: Box<dyn Solver<M>>,
    /// The reference the preview is filled from.
    pub reference: Box<dyn Reference<M>>,
    /// The input applied before the first step (nu entries, inside the input box).
    pub initial_input: Vec<f64>,
    /// Options of each solve.
    pub options: ControllerOptions,
}

impl<M: Model> ControllerSetup<M> {
    /// The controller: [`Controller::new`].
    ///
    /// # Errors
    /// As [`Controller::new`].
    pub fn build(self) -> Result<Controller<M>, Error> {
        Controller::new(self)
    }
}

impl<M: Model> std::fmt::Debug for ControllerSetup<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControllerSetup")
            .field("solver", &self.solver.name())
            .field("initial_input", &self.initial_input)
            .field("options", &self.options)
            .finish()
    }
}

impl<M: Model> TryFrom<ControllerSetup<M>> for Controller<M> {
    type Error = Error;
    fn try_from(setup: ControllerSetup<M>) -> Result<Self, Error> {
        Controller::new(setup)
    }
}

/// A [`Command`] of a [`TypedModel`] with its input named (from [`Controller::step_typed`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TypedCommand<I> {
    /// The input to apply (the same values as `command.input()`).
    pub input: I,
    /// The command: status, iterations, solve time, cost.
    pub command: Command,
}

/// Receding-horizon controller: at each [`Controller::step`] it fills the reference preview,
/// solves from the shifted previous plan, and returns a command that is always finite and
/// inside the input box and rate limits. When a solve fails it applies the next input of the
/// previous plan; when that plan is used up it brings the system to a controlled stop
/// ([`Model::stop_input`], approached at the rate limits).
pub struct Controller<M: Model> {
    ocp: Ocp<M>,
    solver: Box<dyn Solver<M>>,
    reference: Box<dyn Reference<M>>,
    options: ControllerOptions,
    preview: Preview,
    plan: Trajectory,
    backup: Trajectory,
    plan_valid: bool,
    plan_age: usize,
    u_last: [f64; MAX_DIM],
    last_time: Option<f64>,
}

impl<M: Model> std::fmt::Debug for Controller<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("solver", &self.solver.name())
            .field("plan_valid", &self.plan_valid)
            .field("u_last", &&self.u_last[..self.ocp.nu()])
            .finish()
    }
}

impl<M: Model> Controller<M> {
    /// The controller `setup` describes (see [`ControllerSetup`]).
    ///
    /// # Errors
    /// [`Error`] if `setup.initial_input` has the wrong length, is not finite or is outside
    /// the input box (the error names `initial_input` and the value).
    pub fn new(setup: ControllerSetup<M>) -> Result<Self, Error> {
        let ControllerSetup {
            ocp,
            solver,
            reference,
            initial_input,
            options,
        } = setup;
        let nu = ocp.nu();
        check_vector("initial_input", &initial_input, nu)?;
        let b = &ocp.config().bounds;
        for i in 0..nu {
            if initial_input[i] < b.u_min[i] || initial_input[i] > b.u_max[i] {
                return Err(Error::Invalid {
                    name: "initial_input",
                    value: initial_input[i],
                    reason: "must lie inside the input box",
                });
            }
        }
        let mut u_last = [0.0; MAX_DIM];
        u_last[..nu].copy_from_slice(&initial_input);
        Ok(Self {
            preview: Preview::for_ocp(&ocp),
            plan: Trajectory::for_ocp(&ocp),
            backup: Trajectory::for_ocp(&ocp),
            plan_valid: false,
            plan_age: 0,
            u_last,
            last_time: None,
            ocp,
            solver,
            reference,
            options,
        })
    }

    /// The problem.
    pub fn ocp(&self) -> &Ocp<M> {
        &self.ocp
    }
    /// The current plan (after a step: already shifted for the next one).
    pub fn plan(&self) -> &Trajectory {
        &self.plan
    }
    /// The preview used by the last step.
    pub fn preview(&self) -> &Preview {
        &self.preview
    }
    /// The last command's input.
    pub fn last_input(&self) -> &[f64] {
        &self.u_last[..self.ocp.nu()]
    }

    /// One control step at `time` (s) with the measured state `state`.
    ///
    /// # Errors
    /// [`Error`] for a state of the wrong length or not finite, a time that is not finite
    /// or earlier than the previous one, or a reference that cannot be evaluated. The
    /// controller's state is unchanged on error.
    pub fn step(&mut self, state: &[f64], time: f64) -> Result<Command, Error> {
        let (nu, n) = (self.ocp.nu(), self.ocp.horizon());
        check_vector("state", state, self.ocp.nx())?;
        if !time.is_finite() {
            return Err(Error::NotFinite {
                name: "time",
                index: 0,
                value: time,
            });
        }
        if let Some(prev) = self.last_time
            && time < prev
        {
            return Err(Error::TimeNotIncreasing {
                time,
                previous: prev,
            });
        }
        let dt = self.ocp.dt();
        self.reference
            .fill(self.ocp.model(), time, state, dt, &mut self.preview)?;
        self.last_time = Some(time);
        let u_last = self.u_last;
        let u_prev = &u_last[..nu];
        if self.plan_valid {
            self.backup.clone_from(&self.plan);
        } else {
            for k in 0..=n {
                let src = if k == 0 { state } else { self.preview.state(k) };
                self.plan.state_mut(k).copy_from_slice(src);
            }
            for k in 0..n {
                self.plan.input_mut(k).copy_from_slice(u_prev);
            }
        }
        let report = self.solver.solve(
            &self.ocp,
            state,
            u_prev,
            &self.preview,
            &mut self.plan,
            &self.options.solve,
        )?;
        let usable = self.plan.is_finite()
            && match report.status {
                SolveStatus::Converged
                | SolveStatus::RealTimeIteration
                | SolveStatus::IterationLimit => true,
                SolveStatus::TimeLimit => report.iterations > 0,
                SolveStatus::Failed => false,
            };
        let mut u = [0.0; MAX_DIM];
        let status = if usable {
            self.plan_valid = true;
            self.plan_age = 0;
            u[..nu].copy_from_slice(self.plan.input(0));
            match report.status {
                SolveStatus::Converged => CommandStatus::Converged,
                SolveStatus::RealTimeIteration => CommandStatus::RealTimeIteration,
                SolveStatus::TimeLimit => CommandStatus::TimeLimit,
                _ => CommandStatus::IterationLimit,
            }
        } else if self.plan_valid && self.plan_age + 1 < n {
            // The backup is the previous plan, shifted: its first input is the planned one.
            self.plan.clone_from(&self.backup);
            self.plan_age += 1;
            u[..nu].copy_from_slice(self.plan.input(0));
            CommandStatus::Fallback
        } else {
            self.plan_valid = false;
            self.ocp.model().stop_input(state, u_prev, &mut u[..nu]);
            CommandStatus::Stopping
        };
        self.project(&mut u[..nu], u_prev, state);
        self.u_last[..nu].copy_from_slice(&u[..nu]);
        if self.plan_valid {
            self.plan.input_mut(0).copy_from_slice(&u[..nu]);
            self.plan.shift(&self.ocp);
            if !self.plan.is_finite() {
                self.plan_valid = false;
            }
        }
        Ok(Command {
            input: u,
            nu,
            status,
            iterations: report.iterations,
            qp_iterations: report.qp_iterations,
            solve_time: report.solve_time,
            cost: if usable { report.cost } else { f64::NAN },
        })
    }
}

impl<M: TypedModel> Controller<M> {
    /// [`Controller::step`] from a named state (e.g. [`crate::BicycleState`]); the command's
    /// input comes back named too.
    ///
    /// # Errors
    /// As [`Controller::step`].
    pub fn step_typed(
        &mut self,
        state: &M::State,
        time: f64,
    ) -> Result<TypedCommand<M::Input>, Error> {
        let mut x = [0.0; MAX_DIM];
        state.write(&mut x);
        let nx = M::State::DIM.min(MAX_DIM);
        let command = self.step(&x[..nx], time)?;
        Ok(TypedCommand {
            input: M::Input::read(&command.input),
            command,
        })
    }

    /// The last command's input, named (before the first step: the initial input).
    pub fn last_input_typed(&self) -> M::Input {
        M::Input::read(&self.u_last)
    }
}

impl<M: Model> Controller<M> {
    /// Clamps `u` into the input box and the rate box around `u_prev`; non-finite entries
    /// are replaced by the model's stop input first.
    fn project(&self, u: &mut [f64], u_prev: &[f64], state: &[f64]) {
        let nu = u.len();
        if u.iter().any(|v| !v.is_finite()) {
            self.ocp.model().stop_input(state, u_prev, u);
            if u.iter().any(|v| !v.is_finite()) {
                u.copy_from_slice(u_prev);
            }
        }
        let b = &self.ocp.config().bounds;
        for i in 0..nu {
            let (mut lo, mut hi) = (b.u_min[i], b.u_max[i]);
            if let Some(r) = self.ocp.rate_per_step(i) {
                lo = lo.max(u_prev[i] - r);
                hi = hi.min(u_prev[i] + r);
            }
            // u_prev is always inside the box, so lo ≤ hi.
            u[i] = u[i].max(lo).min(hi);
        }
    }
}
