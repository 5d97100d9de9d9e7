//! The open-loop problem-file format of the `ocp_solve` tool (feature `json`).
//!
//! ```json
//! {"model": {"kind": "kinematic_bicycle", "wheelbase": 1.0, "integrator": "euler"},
//!  "dt": 0.1, "horizon": 10, "x0": [0, 0, 0], "u_prev": [0, 0],
//!  "reference": [[0, 0, 0], …],                  // horizon + 1 rows r_0…r_N
//!  "u_ref": [0, 0],                              // or one row per stage
//!  "weights": {"state": [1, 1, 0.5], "input": [0.01, 0.01], "rate": [0.1, 1.0],
//!              "terminal": [1, 1, 0.5]},
//!  "bounds": {"u_min": [0, -0.6], "u_max": [1, 0.6], "rate_max": [null, 0.42]}}
//! ```
//!
//! Optional extensions: `"control_horizon": Hc`, `"model": {"kind": "actuated_bicycle", …}`
//! (states `x y ψ v δ`, inputs `a ω`), `"integrator": "rk4"`, `null` in `u_min`/`u_max` for an
//! unbounded side, and soft state bounds
//! `"bounds": {"state": {"lower": [...], "upper": [...], "l1": [...], "l2": [...]}}` (`null` =
//! no bound). Unknown fields are ignored. Errors name the offending field.

use serde_json::{Map, Value, json};

use crate::model::{AdWorkspace, Integrator, Model, PathSample, PathTracking};
use crate::ocp::{Bounds, Ocp, OcpConfig, Preview, SoftStateBounds, Trajectory, Weights};
use crate::scalar::Scalar;
use crate::sqp::{SolveReport, Solver};
use crate::{ActuatedBicycle, Error, KinematicBicycle};

/// Why a problem file was rejected (converts into [`crate::Error::ProblemFile`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ProblemFileError {
    /// Not JSON at all.
    #[error("not valid JSON: {0}")]
    Json(String),
    /// A field is missing or has the wrong type or length.
    #[error("field `{field}`: {reason}")]
    Field {
        /// Path of the field, e.g. `weights.state[2]`.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The values are well-formed but the problem is invalid.
    #[error("invalid problem: {0}")]
    Invalid(Box<Error>),
}

impl From<Error> for ProblemFileError {
    fn from(e: Error) -> Self {
        ProblemFileError::Invalid(Box::new(e))
    }
}

fn field_err(field: &str, reason: impl Into<String>) -> ProblemFileError {
    ProblemFileError::Field {
        field: field.to_string(),
        reason: reason.into(),
    }
}

fn get<'a>(
    obj: &'a Map<String, Value>,
    key: &str,
    path: &str,
) -> Result<&'a Value, ProblemFileError> {
    obj.get(key)
        .ok_or_else(|| field_err(&join(path, key), "missing"))
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

fn object<'a>(v: &'a Value, path: &str) -> Result<&'a Map<String, Value>, ProblemFileError> {
    v.as_object()
        .ok_or_else(|| field_err(path, "expected an object"))
}

fn number(v: &Value, path: &str) -> Result<f64, ProblemFileError> {
    let x = v
        .as_f64()
        .ok_or_else(|| field_err(path, "expected a number"))?;
    if !x.is_finite() {
        return Err(field_err(path, "must be finite"));
    }
    Ok(x)
}

fn count(v: &Value, path: &str) -> Result<usize, ProblemFileError> {
    v.as_u64()
        .and_then(|n| usize::try_from(n).ok())
        .ok_or_else(|| field_err(path, "expected a non-negative integer"))
}

/// A vector of `len` numbers (`null` allowed when `nullable`, giving `None`).
fn vector(
    v: &Value,
    path: &str,
    len: usize,
    nullable: bool,
) -> Result<Vec<Option<f64>>, ProblemFileError> {
    let a = v
        .as_array()
        .ok_or_else(|| field_err(path, format!("expected an array of {len} numbers")))?;
    if a.len() != len {
        return Err(field_err(
            path,
            format!("has {} entries, expected {len}", a.len()),
        ));
    }
    a.iter()
        .enumerate()
        .map(|(i, x)| {
            let p = format!("{path}[{i}]");
            if x.is_null() && nullable {
                Ok(None)
            } else {
                number(x, &p).map(Some)
            }
        })
        .collect()
}

fn numbers(v: &Value, path: &str, len: usize) -> Result<Vec<f64>, ProblemFileError> {
    Ok(vector(v, path, len, false)?.into_iter().flatten().collect())
}

fn rows(v: &Value, path: &str, n: usize, len: usize) -> Result<Vec<Vec<f64>>, ProblemFileError> {
    let a = v
        .as_array()
        .ok_or_else(|| field_err(path, format!("expected {n} rows of {len} numbers")))?;
    if a.len() != n {
        return Err(field_err(
            path,
            format!("has {} rows, expected {n}", a.len()),
        ));
    }
    a.iter()
        .enumerate()
        .map(|(k, r)| numbers(r, &format!("{path}[{k}]"), len))
        .collect()
}

/// The models a problem file can name.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FileModel {
    /// `"kinematic_bicycle"`.
    Kinematic(KinematicBicycle),
    /// `"actuated_bicycle"`.
    Actuated(ActuatedBicycle),
}

impl Model for FileModel {
    fn nx(&self) -> usize {
        match self {
            FileModel::Kinematic(m) => m.nx(),
            FileModel::Actuated(m) => m.nx(),
        }
    }
    fn nu(&self) -> usize {
        2
    }
    fn angle_states(&self) -> &[usize] {
        &[2]
    }
    fn step<T: Scalar>(&self, x: &[T], u: &[T], dt: f64, next: &mut [T]) {
        match self {
            FileModel::Kinematic(m) => m.step(x, u, dt, next),
            FileModel::Actuated(m) => m.step(x, u, dt, next),
        }
    }
    fn linearize(
        &self,
        x: &[f64],
        u: &[f64],
        dt: f64,
        next: &mut [f64],
        a: &mut [f64],
        b: &mut [f64],
        ws: &mut AdWorkspace,
    ) {
        match self {
            FileModel::Kinematic(m) => m.linearize(x, u, dt, next, a, b, ws),
            FileModel::Actuated(m) => m.linearize(x, u, dt, next, a, b, ws),
        }
    }
    fn stop_input(&self, x: &[f64], u_prev: &[f64], out: &mut [f64]) {
        match self {
            FileModel::Kinematic(m) => m.stop_input(x, u_prev, out),
            FileModel::Actuated(m) => m.stop_input(x, u_prev, out),
        }
    }
}

impl PathTracking for FileModel {
    fn path_reference(&self, s: &PathSample, state: &mut [f64], input: &mut [f64]) {
        match self {
            FileModel::Kinematic(m) => m.path_reference(s, state, input),
            FileModel::Actuated(m) => m.path_reference(s, state, input),
        }
    }
    fn pose(&self, x: &[f64]) -> [f64; 3] {
        [x[0], x[1], x[2]]
    }
}

/// A parsed open-loop problem.
#[derive(Debug, Clone)]
pub struct Problem {
    /// The optimal control problem.
    pub ocp: Ocp<FileModel>,
    /// Measured initial state.
    pub x0: Vec<f64>,
    /// Last applied input.
    pub u_prev: Vec<f64>,
    /// Reference preview.
    pub preview: Preview,
}

impl Problem {
    /// Parses a problem file (see the module docs).
    ///
    /// # Errors
    /// [`ProblemFileError`] naming the first bad field.
    pub fn from_json(text: &str) -> Result<Self, ProblemFileError> {
        let v: Value =
            serde_json::from_str(text).map_err(|e| ProblemFileError::Json(e.to_string()))?;
        Self::from_value(&v)
    }

    /// Builds a problem from a parsed JSON value.
    ///
    /// # Errors
    /// [`ProblemFileError`] naming the first bad field.
    pub fn from_value(v: &Value) -> Result<Self, ProblemFileError> {
        let root = object(v, "(root)")?;
        let m = object(get(root, "model", "")?, "model")?;
        let kind = get(m, "kind", "model")?
            .as_str()
            .ok_or_else(|| field_err("model.kind", "expected a string"))?;
        let wheelbase = number(get(m, "wheelbase", "model")?, "model.wheelbase")?;
        let integrator = match m.get("integrator") {
            None => Integrator::Euler,
            Some(i) => match i.as_str() {
                Some("euler") => Integrator::Euler,
                Some("rk4") => Integrator::Rk4,
                _ => {
                    return Err(field_err(
                        "model.integrator",
                        "expected \"euler\" or \"rk4\"",
                    ));
                }
            },
        };
        let model = match kind {
            "kinematic_bicycle" => FileModel::Kinematic(
                KinematicBicycle::new(wheelbase, integrator)
                    .map_err(|e| field_err("model.wheelbase", e.to_string()))?,
            ),
            "actuated_bicycle" => FileModel::Actuated(
                ActuatedBicycle::new(wheelbase, integrator)
                    .map_err(|e| field_err("model.wheelbase", e.to_string()))?,
            ),
            _ => {
                return Err(field_err(
                    "model.kind",
                    format!("unknown model {kind:?} (kinematic_bicycle, actuated_bicycle)"),
                ));
            }
        };
        let (nx, nu) = (model.nx(), model.nu());
        let dt = number(get(root, "dt", "")?, "dt")?;
        let n = count(get(root, "horizon", "")?, "horizon")?;
        if n == 0 {
            return Err(field_err("horizon", "must be at least 1"));
        }
        let control_horizon = match root.get("control_horizon") {
            None | Some(Value::Null) => None,
            Some(h) => Some(count(h, "control_horizon")?),
        };
        let x0 = numbers(get(root, "x0", "")?, "x0", nx)?;
        let u_prev = numbers(get(root, "u_prev", "")?, "u_prev", nu)?;
        let reference = rows(get(root, "reference", "")?, "reference", n + 1, nx)?;
        let u_ref_v = get(root, "u_ref", "")?;
        let u_ref = match u_ref_v.as_array().and_then(|a| a.first()) {
            Some(Value::Array(_)) => rows(u_ref_v, "u_ref", n, nu)?,
            _ => vec![numbers(u_ref_v, "u_ref", nu)?; n],
        };
        let w = object(get(root, "weights", "")?, "weights")?;
        let weights = Weights {
            state: numbers(get(w, "state", "weights")?, "weights.state", nx)?,
            input: numbers(get(w, "input", "weights")?, "weights.input", nu)?,
            rate: numbers(get(w, "rate", "weights")?, "weights.rate", nu)?,
            terminal: numbers(get(w, "terminal", "weights")?, "weights.terminal", nx)?,
        };
        let b = object(get(root, "bounds", "")?, "bounds")?;
        let side = |key: &str, default: f64| -> Result<Vec<f64>, ProblemFileError> {
            Ok(
                vector(get(b, key, "bounds")?, &format!("bounds.{key}"), nu, true)?
                    .into_iter()
                    .map(|v| v.unwrap_or(default))
                    .collect(),
            )
        };
        let u_min = side("u_min", f64::NEG_INFINITY)?;
        let u_max = side("u_max", f64::INFINITY)?;
        let rate_max = vector(get(b, "rate_max", "bounds")?, "bounds.rate_max", nu, true)?;
        let state = match b.get("state") {
            None | Some(Value::Null) => None,
            Some(s) => {
                let s = object(s, "bounds.state")?;
                let bound = |key: &str, default: f64| -> Result<Vec<f64>, ProblemFileError> {
                    Ok(vector(
                        get(s, key, "bounds.state")?,
                        &format!("bounds.state.{key}"),
                        nx,
                        true,
                    )?
                    .into_iter()
                    .map(|v| v.unwrap_or(default))
                    .collect())
                };
                Some(SoftStateBounds {
                    lower: bound("lower", f64::NEG_INFINITY)?,
                    upper: bound("upper", f64::INFINITY)?,
                    l1: numbers(get(s, "l1", "bounds.state")?, "bounds.state.l1", nx)?,
                    l2: numbers(get(s, "l2", "bounds.state")?, "bounds.state.l2", nx)?,
                })
            }
        };
        let ocp = Ocp::new(
            model,
            OcpConfig {
                dt,
                horizon: n,
                control_horizon,
                weights,
                bounds: Bounds {
                    u_min,
                    u_max,
                    rate_max,
                    state,
                },
            },
        )?;
        let mut preview = Preview::for_ocp(&ocp);
        for (k, r) in reference.iter().enumerate() {
            preview.state_mut(k).copy_from_slice(r);
        }
        for (k, u) in u_ref.iter().enumerate() {
            preview.input_mut(k).copy_from_slice(u);
        }
        Ok(Self {
            ocp,
            x0,
            u_prev,
            preview,
        })
    }

    /// The initial guess the tools use: the reference states (with `x_0 = x0`) and every
    /// input equal to `u_prev`.
    pub fn initial_guess(&self) -> Trajectory {
        Trajectory::from_reference(&self.x0, &self.preview, &self.u_prev)
    }

    /// Solves with `solver` from [`Problem::initial_guess`].
    ///
    /// # Errors
    /// As [`Solver::solve`].
    pub fn solve(
        &self,
        solver: &mut dyn Solver<FileModel>,
        options: &crate::SolveOptions,
    ) -> Result<(Trajectory, SolveReport), Error> {
        let mut traj = self.initial_guess();
        let report = solver.solve(
            &self.ocp,
            &self.x0,
            &self.u_prev,
            &self.preview,
            &mut traj,
            options,
        )?;
        Ok((traj, report))
    }
}

/// The solution object the `ocp_solve` tool prints:
/// `{"status", "u", "x", "cost", "iterations", "solve_time_us"}` (plus `"qp_iterations"`,
/// `"solver"` and `"max_gap"`).
pub fn solution_json(
    solver: &str,
    traj: &Trajectory,
    report: &SolveReport,
    nx: usize,
    nu: usize,
) -> Value {
    let n = traj.horizon();
    let u: Vec<&[f64]> = (0..n)
        .map(|k| &traj.inputs()[k * nu..(k + 1) * nu])
        .collect();
    let x: Vec<&[f64]> = (0..=n)
        .map(|k| &traj.states()[k * nx..(k + 1) * nx])
        .collect();
    json!({
        "status": report.status.as_str(),
        "u": u,
        "x": x,
        "cost": report.cost,
        "iterations": report.iterations,
        "qp_iterations": report.qp_iterations,
        "solve_time_us": report.solve_time.as_secs_f64() * 1e6,
        "max_gap": report.max_gap,
        "solver": solver,
    })
}
