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
//! no bound). Unknown fields at the root are ignored (a file may carry annotations, like the
//! fixtures' `ipopt` solution); inside `model`, `weights`, `bounds` and `bounds.state` they are
//! errors. The file is read with serde and `serde_path_to_error`: every error names the field's
//! path (`weights.state[2]`, `bounds.u_max`) and why.

use serde::Deserialize;
use serde_json::{Value, json};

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

/// The file as written: deserialised by serde (through `serde_path_to_error`, so a type error
/// names its field's path), then checked for lengths and finiteness against the model.
/// Unknown fields at the root are ignored (files may carry annotations, such as the fixtures'
/// `ipopt` solution); inside `model`, `weights` and `bounds` they are errors (a misspelt bound
/// would otherwise be dropped silently).
#[derive(Deserialize)]
struct RawProblem {
    model: RawModel,
    dt: f64,
    horizon: usize,
    #[serde(default)]
    control_horizon: Option<usize>,
    x0: Vec<f64>,
    u_prev: Vec<f64>,
    reference: Vec<Vec<f64>>,
    /// One row for every stage, or one row for all of them.
    u_ref: Value,
    weights: RawWeights,
    bounds: RawBounds,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawModel {
    kind: RawKind,
    wheelbase: f64,
    #[serde(default)]
    integrator: Option<RawIntegrator>,
}

#[derive(Deserialize)]
#[serde(rename_all = "snake_case")]
enum RawKind {
    KinematicBicycle,
    ActuatedBicycle,
}

#[derive(Deserialize)]
#[serde(rename_all = "snake_case")]
enum RawIntegrator {
    Euler,
    Rk4,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWeights {
    state: Vec<f64>,
    input: Vec<f64>,
    rate: Vec<f64>,
    terminal: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBounds {
    u_min: Vec<Option<f64>>,
    u_max: Vec<Option<f64>>,
    rate_max: Vec<Option<f64>>,
    #[serde(default)]
    state: Option<RawStateBounds>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStateBounds {
    lower: Vec<Option<f64>>,
    upper: Vec<Option<f64>>,
    l1: Vec<f64>,
    l2: Vec<f64>,
}

/// Deserialises `T` from `v`, an error naming the field path under `prefix`.
fn typed<T: serde::de::DeserializeOwned>(v: &Value, prefix: &str) -> Result<T, ProblemFileError> {
    serde_path_to_error::deserialize(v).map_err(|e| {
        let path = e.path().to_string();
        let field = match (prefix, path.as_str()) {
            ("", ".") => "(root)".to_string(),
            ("", p) => p.to_string(),
            (pre, ".") => pre.to_string(),
            (pre, p) if p.starts_with('[') => format!("{pre}{p}"),
            (pre, p) => format!("{pre}.{p}"),
        };
        field_err(&field, e.into_inner().to_string())
    })
}

/// Checks the length of `v` (`len` entries) and that its numbers are finite.
fn sized<T: Copy>(
    v: Vec<T>,
    path: &str,
    len: usize,
    value: impl Fn(T) -> Option<f64>,
) -> Result<Vec<T>, ProblemFileError> {
    if v.len() != len {
        return Err(field_err(
            path,
            format!("has {} entries, expected {len}", v.len()),
        ));
    }
    if let Some(i) = v
        .iter()
        .position(|x| value(*x).is_some_and(|x| !x.is_finite()))
    {
        return Err(field_err(&format!("{path}[{i}]"), "must be finite"));
    }
    Ok(v)
}

fn numbers(v: Vec<f64>, path: &str, len: usize) -> Result<Vec<f64>, ProblemFileError> {
    sized(v, path, len, Some)
}

fn rows(
    v: Vec<Vec<f64>>,
    path: &str,
    n: usize,
    len: usize,
) -> Result<Vec<Vec<f64>>, ProblemFileError> {
    if v.len() != n {
        return Err(field_err(
            path,
            format!("has {} rows, expected {n}", v.len()),
        ));
    }
    v.into_iter()
        .enumerate()
        .map(|(k, r)| numbers(r, &format!("{path}[{k}]"), len))
        .collect()
}

fn finite(x: f64, path: &str) -> Result<f64, ProblemFileError> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(field_err(path, "must be finite"))
    }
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
        let raw: RawProblem = typed(v, "")?;
        let wheelbase = finite(raw.model.wheelbase, "model.wheelbase")?;
        let integrator = match raw.model.integrator {
            None | Some(RawIntegrator::Euler) => Integrator::Euler,
            Some(RawIntegrator::Rk4) => Integrator::Rk4,
        };
        let model = match raw.model.kind {
            RawKind::KinematicBicycle => FileModel::Kinematic(
                KinematicBicycle::new(wheelbase, integrator)
                    .map_err(|e| field_err("model.wheelbase", e.to_string()))?,
            ),
            RawKind::ActuatedBicycle => FileModel::Actuated(
                ActuatedBicycle::new(wheelbase, integrator)
                    .map_err(|e| field_err("model.wheelbase", e.to_string()))?,
            ),
        };
        let (nx, nu) = (model.nx(), model.nu());
        let dt = finite(raw.dt, "dt")?;
        let n = raw.horizon;
        if n == 0 {
            return Err(field_err("horizon", "must be at least 1"));
        }
        let control_horizon = raw.control_horizon;
        let x0 = numbers(raw.x0, "x0", nx)?;
        let u_prev = numbers(raw.u_prev, "u_prev", nu)?;
        let reference = rows(raw.reference, "reference", n + 1, nx)?;
        let u_ref = match raw.u_ref.as_array().and_then(|a| a.first()) {
            Some(Value::Array(_)) => rows(typed(&raw.u_ref, "u_ref")?, "u_ref", n, nu)?,
            _ => vec![numbers(typed(&raw.u_ref, "u_ref")?, "u_ref", nu)?; n],
        };
        let w = raw.weights;
        let weights = Weights {
            state: numbers(w.state, "weights.state", nx)?,
            input: numbers(w.input, "weights.input", nu)?,
            rate: numbers(w.rate, "weights.rate", nu)?,
            terminal: numbers(w.terminal, "weights.terminal", nx)?,
        };
        let b = raw.bounds;
        let side = |v: Vec<Option<f64>>, path: &str, len: usize, default: f64| {
            Ok::<_, ProblemFileError>(
                sized(v, path, len, |x| x)?
                    .into_iter()
                    .map(|v| v.unwrap_or(default))
                    .collect::<Vec<f64>>(),
            )
        };
        let u_min = side(b.u_min, "bounds.u_min", nu, f64::NEG_INFINITY)?;
        let u_max = side(b.u_max, "bounds.u_max", nu, f64::INFINITY)?;
        let rate_max = sized(b.rate_max, "bounds.rate_max", nu, |x| x)?;
        let state = match b.state {
            None => None,
            Some(s) => Some(SoftStateBounds {
                lower: side(s.lower, "bounds.state.lower", nx, f64::NEG_INFINITY)?,
                upper: side(s.upper, "bounds.state.upper", nx, f64::INFINITY)?,
                l1: numbers(s.l1, "bounds.state.l1", nx)?,
                l2: numbers(s.l2, "bounds.state.l2", nx)?,
            }),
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

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = include_str!("../examples/data/problem.json");

    fn edited(edit: impl Fn(&mut Value)) -> Result<Problem, ProblemFileError> {
        let mut v: Value = serde_json::from_str(SAMPLE).unwrap();
        edit(&mut v);
        Problem::from_value(&v)
    }

    fn field_of(e: ProblemFileError) -> String {
        match e {
            ProblemFileError::Field { field, .. } => field,
            other => panic!("not a field error: {other}"),
        }
    }

    #[test]
    fn the_committed_sample_loads_and_root_annotations_are_ignored() {
        let p = Problem::from_json(SAMPLE).unwrap();
        assert_eq!((p.ocp.nx(), p.ocp.nu(), p.ocp.horizon()), (3, 2, 10));
        assert_eq!(p.x0, [0.0, -0.3, 0.0]);
        assert_eq!(p.ocp.config().bounds.rate_max, [None, Some(0.42)]);
        assert_eq!(p.preview.input(9), [0.8, 0.0]);
        assert!(edited(|v| v["note"] = json!({"anything": 1})).is_ok());
    }

    #[test]
    fn errors_name_the_field_path() {
        let e = edited(|v| v["weights"]["state"][1] = json!("one")).unwrap_err();
        assert_eq!(field_of(e), "weights.state[1]");
        let e = edited(|v| v["reference"][3] = json!([0.0, 0.0])).unwrap_err();
        assert_eq!(field_of(e), "reference[3]");
        let e = edited(|v| v["bounds"]["u_max"] = json!([1.0])).unwrap_err();
        assert_eq!(field_of(e), "bounds.u_max");
        let e = edited(|v| v["horizon"] = json!(-1)).unwrap_err();
        assert_eq!(field_of(e), "horizon");
        let e = edited(|v| v["model"]["kind"] = json!("unicycle")).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("model.kind") && text.contains("unicycle"),
            "{text}"
        );
        let e = edited(|v| {
            v.as_object_mut().unwrap().remove("dt");
        })
        .unwrap_err();
        assert!(e.to_string().contains("`dt`"), "{e}");
        // A misspelt bound inside `bounds` is an error, not silently dropped.
        let e = edited(|v| v["bounds"]["rate_maxx"] = json!([null, 1.0])).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("bounds") && text.contains("rate_maxx"),
            "{text}"
        );
        assert!(matches!(
            Problem::from_json("{\"dt\": "),
            Err(ProblemFileError::Json(_))
        ));
    }

    #[test]
    fn an_invalid_problem_is_named_and_converts_into_the_crate_error() {
        fn load(text: &str) -> crate::Result<Problem> {
            Ok(Problem::from_json(text)?)
        }
        let text = SAMPLE.replace("\"rate\": [0.1, 1.0]", "\"rate\": [0.1, -1.0]");
        let e = load(&text).unwrap_err();
        assert!(matches!(
            e,
            Error::ProblemFile(ProblemFileError::Invalid(_))
        ));
        assert!(e.to_string().contains("weights.rate"), "{e}");
    }
}
