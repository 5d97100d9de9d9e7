//! References: turning a path into the preview `r_0…r_N`, `u_ref,0…u_ref,N−1`.
//!
//! * [`CurveReference`] samples a time-parametrised [`Curve`] — either at `t + k·dt` (time
//!   indexed, like the paper and the CasADi peer) or from the curve parameter of the point
//!   nearest to the vehicle ([`Progress::NearestPoint`]), so a vehicle that falls behind is
//!   guided along the path rather than dragged toward a target that ran away.
//! * [`PolylineReference`] follows waypoints at a constant speed, with progress measured by the
//!   nearest point on the polyline.
//! * [`ProfiledPath`] follows waypoints with a speed profile a car can drive (top speed, lateral
//!   acceleration, steering rate, acceleration and deceleration limits from [`SpeedLimits`]),
//!   stopping at the end and at [`Stop`]s with a dwell.
//! * [`PaperTrajectoryA`] and [`PaperTrajectoryB`] are the paper's two test trajectories
//!   (NOTES items 6–7).
//!
//! Reference headings are unwrapped to within π of the vehicle's heading, so logs stay
//! continuous; the cost wraps heading errors anyway.

use std::f64::consts::PI;

use crate::Error;
use crate::model::{PathSample, PathTracking};
use crate::ocp::{MAX_DIM, Preview};

mod profiled;
pub use profiled::{ArrivalTolerance, PathState, ProfiledPath, SpeedLimits, Stop};

/// Fills the preview at each control step.
pub trait Reference<M> {
    /// Writes the preview for time `time` (s), measured state `state` and shooting interval
    /// `dt`.
    ///
    /// # Errors
    /// [`Error::Reference`] if the reference cannot be evaluated (for example it gives a
    /// non-finite point).
    fn fill(
        &mut self,
        model: &M,
        time: f64,
        state: &[f64],
        dt: f64,
        preview: &mut Preview,
    ) -> Result<(), Error>;
}

/// A reference shared with the caller: the controller owns one handle, the caller keeps
/// another to read the reference's state between steps (e.g. [`ProfiledPath::progress`]).
///
/// # Errors
/// As the inner reference's, and [`Error::Reference`] if the reference is borrowed
/// elsewhere during the fill.
impl<M, R: Reference<M>> Reference<M> for std::rc::Rc<std::cell::RefCell<R>> {
    fn fill(
        &mut self,
        model: &M,
        time: f64,
        state: &[f64],
        dt: f64,
        preview: &mut Preview,
    ) -> Result<(), Error> {
        self.try_borrow_mut()
            .map_err(|_| Error::Reference("the shared reference is borrowed elsewhere"))?
            .fill(model, time, state, dt, preview)
    }
}

/// As for `Rc<RefCell<R>>`, across threads.
///
/// # Errors
/// As the inner reference's, and [`Error::Reference`] if the mutex is poisoned.
impl<M, R: Reference<M>> Reference<M> for std::sync::Arc<std::sync::Mutex<R>> {
    fn fill(
        &mut self,
        model: &M,
        time: f64,
        state: &[f64],
        dt: f64,
        preview: &mut Preview,
    ) -> Result<(), Error> {
        self.lock()
            .map_err(|_| Error::Reference("the shared reference's mutex is poisoned"))?
            .fill(model, time, state, dt, preview)
    }
}

/// A time-parametrised planar curve.
pub trait Curve {
    /// Pose, speed and curvature at time `t`.
    fn sample(&self, t: f64) -> PathSample;
}

/// How progress along a [`CurveReference`] is measured.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Progress {
    /// The preview starts at the current time: `r_k = c(t + k·dt)`.
    TimeIndexed,
    /// The preview starts at the curve time of the point nearest to the vehicle, searched in
    /// `[τ − back, τ + ahead]` around the previous one (s of curve time).
    NearestPoint {
        /// How far back to search (s).
        back: f64,
        /// How far ahead to search (s).
        ahead: f64,
    },
}

/// Checks that `preview`, `state` and the fixed input reference (if any) are shaped for `model`.
fn check_shapes<M: PathTracking>(
    model: &M,
    state: &[f64],
    preview: &Preview,
    fixed_input: Option<&[f64]>,
) -> Result<(), Error> {
    if let Some(u) = fixed_input
        && u.len() != model.nu()
    {
        return Err(Error::Dimension {
            name: "input reference",
            expected: model.nu(),
            actual: u.len(),
        });
    }
    let pairs = [
        ("state", state.len(), model.nx()),
        ("preview state", preview.state(0).len(), model.nx()),
    ];
    for (name, actual, expected) in pairs {
        if actual != expected {
            return Err(Error::Dimension {
                name,
                expected,
                actual,
            });
        }
    }
    if preview.horizon() > 0 && preview.input(0).len() != model.nu() {
        return Err(Error::Dimension {
            name: "preview input",
            expected: model.nu(),
            actual: preview.input(0).len(),
        });
    }
    Ok(())
}

/// The waypoints with repeated consecutive points dropped.
///
/// # Errors
/// [`Error::Reference`] for a non-finite coordinate or fewer than two distinct points.
fn distinct_waypoints(waypoints: &[[f64; 2]]) -> Result<Vec<[f64; 2]>, Error> {
    let mut xy: Vec<[f64; 2]> = Vec::with_capacity(waypoints.len());
    for p in waypoints {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return Err(Error::Reference("a waypoint is not finite"));
        }
        if xy
            .last()
            .is_none_or(|q| (q[0] - p[0]).hypot(q[1] - p[1]) > 1e-9)
        {
            xy.push(*p);
        }
    }
    if xy.len() < 2 {
        return Err(Error::Reference(
            "a polyline needs at least two distinct waypoints",
        ));
    }
    Ok(xy)
}

fn unwrap_near(angle: f64, near: f64) -> f64 {
    angle + 2.0 * PI * ((near - angle) / (2.0 * PI)).round()
}

fn write_sample<M: PathTracking>(
    model: &M,
    s: &PathSample,
    k: usize,
    psi_prev: &mut f64,
    fixed_input: Option<&[f64]>,
    preview: &mut Preview,
) -> Result<(), Error> {
    if ![s.x, s.y, s.psi, s.speed, s.curvature]
        .iter()
        .all(|v| v.is_finite())
    {
        return Err(Error::Reference("the curve gave a non-finite point"));
    }
    let mut s = *s;
    s.psi = unwrap_near(s.psi, *psi_prev);
    *psi_prev = s.psi;
    let mut input = [0.0; MAX_DIM];
    let nu = model.nu();
    model.path_reference(&s, preview.state_mut(k), &mut input[..nu]);
    if k < preview.horizon() {
        match fixed_input {
            Some(u) => preview.input_mut(k).copy_from_slice(u),
            None => preview.input_mut(k).copy_from_slice(&input[..nu]),
        }
    }
    Ok(())
}

/// Samples a [`Curve`] into the preview (see the module docs).
#[derive(Debug, Clone)]
pub struct CurveReference<C> {
    curve: C,
    progress: Progress,
    tau: Option<f64>,
    fixed_input: Option<Vec<f64>>,
}

impl<C: Curve> CurveReference<C> {
    /// A time-indexed reference.
    pub fn time_indexed(curve: C) -> Self {
        Self {
            curve,
            progress: Progress::TimeIndexed,
            tau: None,
            fixed_input: None,
        }
    }
    /// A reference whose progress is the nearest point on the curve.
    pub fn nearest_point(curve: C) -> Self {
        Self {
            curve,
            progress: Progress::NearestPoint {
                back: 1.0,
                ahead: 5.0,
            },
            tau: None,
            fixed_input: None,
        }
    }
    /// Uses `u_ref` as the reference input at every stage instead of the model's
    /// [`PathTracking::path_reference`] input (e.g. `[0, 0]` as in the paper).
    pub fn with_input_reference(mut self, u_ref: &[f64]) -> Self {
        self.fixed_input = Some(u_ref.to_vec());
        self
    }
    /// The curve.
    pub fn curve(&self) -> &C {
        &self.curve
    }
    /// The curve time the last preview started at.
    pub fn progress(&self) -> Option<f64> {
        self.tau
    }

    fn nearest(&self, around: f64, back: f64, ahead: f64, x: f64, y: f64) -> f64 {
        let d2 = |t: f64| {
            let s = self.curve.sample(t);
            (s.x - x).powi(2) + (s.y - y).powi(2)
        };
        const GRID: usize = 60;
        let (lo, hi) = (around - back, around + ahead);
        let h = (hi - lo) / GRID as f64;
        let mut best = (around, d2(around));
        for i in 0..=GRID {
            let t = lo + h * i as f64;
            let d = d2(t);
            if d.is_finite() && d < best.1 {
                best = (t, d);
            }
        }
        // Golden-section refinement in the neighbouring grid cells.
        let (mut a, mut b) = (best.0 - h, best.0 + h);
        let g = 0.5 * (5.0_f64.sqrt() - 1.0);
        for _ in 0..40 {
            let c = b - g * (b - a);
            let d = a + g * (b - a);
            if d2(c) < d2(d) {
                b = d;
            } else {
                a = c;
            }
        }
        let t = 0.5 * (a + b);
        if d2(t) <= best.1 { t } else { best.0 }
    }
}

impl<M: PathTracking, C: Curve> Reference<M> for CurveReference<C> {
    fn fill(
        &mut self,
        model: &M,
        time: f64,
        state: &[f64],
        dt: f64,
        preview: &mut Preview,
    ) -> Result<(), Error> {
        check_shapes(model, state, preview, self.fixed_input.as_deref())?;
        let pose = model.pose(state);
        let tau = match self.progress {
            Progress::TimeIndexed => time,
            Progress::NearestPoint { back, ahead } => {
                let around = self.tau.unwrap_or(time);
                self.nearest(around, back, ahead, pose[0], pose[1])
            }
        };
        self.tau = Some(tau);
        let mut psi = pose[2];
        for k in 0..=preview.horizon() {
            let s = self.curve.sample(tau + k as f64 * dt);
            write_sample(model, &s, k, &mut psi, self.fixed_input.as_deref(), preview)?;
        }
        Ok(())
    }
}

/// Trajectory (a) of the paper, eqs. (55)–(57): `X = 10 e^{cos θ}`, `Y = 15 e^{sin θ}` with the
/// path parameter run as `θ = ω t`, ω chosen so the peak speed is `v_max` (NOTES item 6).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperTrajectoryA {
    omega: f64,
}

/// Peak of `|d/dθ (10 e^{cos θ}, 15 e^{sin θ})|` (at θ ≈ 0.7408).
pub const TRAJECTORY_A_PEAK_RATE: f64 = 25.918_262_569_055_87;

impl PaperTrajectoryA {
    /// Trajectory (a) with peak speed `v_max` (m/s, finite, > 0; the paper's runs use 0.8).
    ///
    /// # Errors
    /// [`Error::Invalid`] for a non-positive or non-finite speed.
    pub fn new(v_max: f64) -> Result<Self, Error> {
        if !(v_max.is_finite() && v_max > 0.0) {
            return Err(Error::Invalid {
                name: "v_max",
                value: v_max,
                reason: "must be finite and positive",
            });
        }
        Ok(Self {
            omega: v_max / TRAJECTORY_A_PEAK_RATE,
        })
    }
    /// Duration of one lap (s).
    pub fn period(&self) -> f64 {
        2.0 * PI / self.omega
    }
}

impl Curve for PaperTrajectoryA {
    fn sample(&self, t: f64) -> PathSample {
        let th = self.omega * t;
        let (s, c) = th.sin_cos();
        let (ec, es) = (c.exp(), s.exp());
        let (x, y) = (10.0 * ec, 15.0 * es);
        let (dx, dy) = (-10.0 * s * ec, 15.0 * c * es);
        let (ddx, ddy) = (10.0 * ec * (s * s - c), 15.0 * es * (c * c - s));
        let norm = (dx * dx + dy * dy).sqrt();
        PathSample {
            x,
            y,
            psi: dy.atan2(dx),
            speed: self.omega * norm,
            curvature: (dx * ddy - dy * ddx) / norm.powi(3),
        }
    }
}

/// Which heading trajectory (b) asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum HeadingReference {
    /// The path tangent `atan(cos(0.1 t))` (what we use; NOTES item 7).
    Tangent,
    /// The paper's `ψ_des = 0`, which contradicts the path and cannot be tracked.
    Zero,
}

/// Trajectory (b) of the paper, eqs. (58)–(60): `X = 1 + t/10`, `Y = sin(0.1 t)`, run for 100 s.
/// Its curvature (up to 1 1/m) exceeds what `|δ| ≤ 0.6` allows at `L = 1 m` (0.684 1/m), so it
/// cannot be tracked exactly.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PaperTrajectoryB {
    /// The heading reference.
    pub heading: HeadingReference,
}

impl PaperTrajectoryB {
    /// Duration of the paper's run (s).
    pub const DURATION: f64 = 100.0;
}

impl Curve for PaperTrajectoryB {
    fn sample(&self, t: f64) -> PathSample {
        let (s, c) = (0.1 * t).sin_cos();
        let (dx, dy) = (0.1, 0.1 * c);
        let (ddx, ddy) = (0.0, -0.01 * s);
        let norm = (dx * dx + dy * dy).sqrt();
        PathSample {
            x: 1.0 + 0.1 * t,
            y: s,
            psi: match self.heading {
                HeadingReference::Tangent => c.atan(),
                HeadingReference::Zero => 0.0,
            },
            speed: norm,
            curvature: (dx * ddy - dy * ddx) / norm.powi(3),
        }
    }
}

/// A curve given by time-stamped poses `(t, x, y, ψ)`, interpolated linearly (heading
/// unwrapped); speed and curvature come from finite differences. Outside the samples the
/// first or last pose is held with zero speed.
#[derive(Debug, Clone, PartialEq)]
pub struct SampledCurve {
    t: Vec<f64>,
    pose: Vec<[f64; 3]>,
}

impl SampledCurve {
    /// A curve through `samples` = `[t, x, y, ψ]` rows with strictly increasing `t`.
    ///
    /// # Errors
    /// [`Error::Reference`] for fewer than two samples or non-finite values,
    /// [`Error::TimeNotIncreasing`] for times that do not increase.
    pub fn new(samples: &[[f64; 4]]) -> Result<Self, Error> {
        if samples.len() < 2 {
            return Err(Error::Reference(
                "a sampled curve needs at least two samples",
            ));
        }
        let mut t = Vec::with_capacity(samples.len());
        let mut pose: Vec<[f64; 3]> = Vec::with_capacity(samples.len());
        for s in samples {
            if !s.iter().all(|v| v.is_finite()) {
                return Err(Error::Reference("a sample is not finite"));
            }
            if let Some(&prev) = t.last()
                && s[0] <= prev
            {
                return Err(Error::TimeNotIncreasing {
                    time: s[0],
                    previous: prev,
                });
            }
            let psi = match pose.last() {
                Some(p) => unwrap_near(s[3], p[2]),
                None => s[3],
            };
            t.push(s[0]);
            pose.push([s[1], s[2], psi]);
        }
        Ok(Self { t, pose })
    }
    /// First and last sample time (s).
    pub fn span(&self) -> (f64, f64) {
        (self.t[0], self.t[self.t.len() - 1])
    }
}

impl Curve for SampledCurve {
    fn sample(&self, t: f64) -> PathSample {
        let n = self.t.len();
        let (t0, t1) = self.span();
        let tc = t.clamp(t0, t1);
        let i = self.t.partition_point(|&v| v <= tc).clamp(1, n - 1) - 1;
        let h = self.t[i + 1] - self.t[i];
        let f = (tc - self.t[i]) / h;
        let (a, b) = (self.pose[i], self.pose[i + 1]);
        let (dx, dy) = ((b[0] - a[0]) / h, (b[1] - a[1]) / h);
        let speed = dx.hypot(dy);
        let yaw_rate = (b[2] - a[2]) / h;
        let outside = t < t0 || t > t1;
        PathSample {
            x: a[0] + f * (b[0] - a[0]),
            y: a[1] + f * (b[1] - a[1]),
            psi: a[2] + f * (b[2] - a[2]),
            speed: if outside { 0.0 } else { speed },
            curvature: if speed > 1e-9 { yaw_rate / speed } else { 0.0 },
        }
    }
}

/// Follows a waypoint polyline at constant speed; progress is the nearest point on the
/// polyline (searched from the previous progress), and the reference speed drops to zero at
/// the last waypoint.
#[derive(Debug, Clone)]
pub struct PolylineReference {
    xy: Vec<[f64; 2]>,
    s: Vec<f64>,
    heading: Vec<f64>,
    speed: f64,
    progress: f64,
    fixed_input: Option<Vec<f64>>,
}

impl PolylineReference {
    /// A polyline through `waypoints` (at least two distinct points; repeated consecutive
    /// points are dropped) followed at `speed` m/s.
    ///
    /// # Errors
    /// [`Error::Reference`] for fewer than two distinct points or non-finite coordinates,
    /// [`Error::Invalid`] for a non-positive or non-finite speed.
    pub fn new(waypoints: &[[f64; 2]], speed: f64) -> Result<Self, Error> {
        if !(speed.is_finite() && speed > 0.0) {
            return Err(Error::Invalid {
                name: "speed",
                value: speed,
                reason: "must be finite and positive",
            });
        }
        let xy = distinct_waypoints(waypoints)?;
        let mut s = vec![0.0];
        let mut heading: Vec<f64> = Vec::with_capacity(xy.len() - 1);
        for w in xy.windows(2) {
            let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
            s.push(s[s.len() - 1] + dx.hypot(dy));
            let h = dy.atan2(dx);
            let h = match heading.last() {
                Some(&prev) => unwrap_near(h, prev),
                None => h,
            };
            heading.push(h);
        }
        Ok(Self {
            xy,
            s,
            heading,
            speed,
            progress: 0.0,
            fixed_input: None,
        })
    }
    /// Uses `u_ref` as the reference input at every stage (see
    /// [`CurveReference::with_input_reference`]).
    pub fn with_input_reference(mut self, u_ref: &[f64]) -> Self {
        self.fixed_input = Some(u_ref.to_vec());
        self
    }
    /// Total length (m).
    pub fn length(&self) -> f64 {
        self.s[self.s.len() - 1]
    }
    /// Arc length of the last preview's start (m).
    pub fn progress(&self) -> f64 {
        self.progress
    }

    fn segment(&self, s: f64) -> usize {
        match self.s.partition_point(|&v| v <= s) {
            0 => 0,
            i => (i - 1).min(self.xy.len() - 2),
        }
    }

    /// The point at arc length `s` (clamped to the ends).
    pub fn sample(&self, s: f64) -> PathSample {
        let len = self.length();
        let sc = s.clamp(0.0, len);
        let i = self.segment(sc);
        let seg = self.s[i + 1] - self.s[i];
        let f = ((sc - self.s[i]) / seg).clamp(0.0, 1.0);
        let (a, b) = (self.xy[i], self.xy[i + 1]);
        // Heading blends linearly between segment midpoints so it is continuous.
        let mid = self.s[i] + 0.5 * seg;
        let (psi, curvature) = if sc < mid && i > 0 {
            let prev_mid = 0.5 * (self.s[i - 1] + self.s[i]);
            let k = (self.heading[i] - self.heading[i - 1]) / (mid - prev_mid);
            (self.heading[i - 1] + k * (sc - prev_mid), k)
        } else if sc >= mid && i + 1 < self.heading.len() {
            let next_mid = 0.5 * (self.s[i + 1] + self.s[i + 2]);
            let k = (self.heading[i + 1] - self.heading[i]) / (next_mid - mid);
            (self.heading[i] + k * (sc - mid), k)
        } else {
            (self.heading[i], 0.0)
        };
        PathSample {
            x: a[0] + f * (b[0] - a[0]),
            y: a[1] + f * (b[1] - a[1]),
            psi,
            speed: if s < len { self.speed } else { 0.0 },
            curvature,
        }
    }

    fn nearest(&self, x: f64, y: f64, lo: f64, hi: f64) -> f64 {
        let mut best = (self.progress, f64::INFINITY);
        let (i0, i1) = (self.segment(lo), self.segment(hi));
        for i in i0..=i1 {
            let (a, b) = (self.xy[i], self.xy[i + 1]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let l2 = dx * dx + dy * dy;
            let f = (((x - a[0]) * dx + (y - a[1]) * dy) / l2).clamp(0.0, 1.0);
            let s = (self.s[i] + f * l2.sqrt()).clamp(lo, hi);
            let p = self.sample(s);
            let d = (p.x - x).powi(2) + (p.y - y).powi(2);
            if d < best.1 {
                best = (s, d);
            }
        }
        best.0
    }
}

impl<M: PathTracking> Reference<M> for PolylineReference {
    fn fill(
        &mut self,
        model: &M,
        _time: f64,
        state: &[f64],
        dt: f64,
        preview: &mut Preview,
    ) -> Result<(), Error> {
        check_shapes(model, state, preview, self.fixed_input.as_deref())?;
        let pose = model.pose(state);
        let n = preview.horizon();
        let window = self.speed * dt * n as f64 + 2.0;
        self.progress = self.nearest(
            pose[0],
            pose[1],
            (self.progress - 1.0).max(0.0),
            (self.progress + window).min(self.length()),
        );
        let mut psi = pose[2];
        for k in 0..=n {
            let s = self.sample(self.progress + k as f64 * self.speed * dt);
            write_sample(model, &s, k, &mut psi, self.fixed_input.as_deref(), preview)?;
        }
        Ok(())
    }
}
