//! A waypoint path with a drivable speed profile and stops ([`ProfiledPath`]).

use std::f64::consts::FRAC_PI_2;

use super::{Reference, check_shapes, distinct_waypoints, write_sample};
use crate::Error;
use crate::bicycle::KinematicBicycle;
use crate::model::{PathSample, PathTracking};
use crate::ocp::{Ocp, Preview, wrap_angle};

/// Most profile nodes a path may have (memory bound: three `f64` per node).
const MAX_NODES: usize = 2_000_000;
/// Sum of two node speeds below which an interval counts as standing still.
const STANDSTILL: f64 = 1e-12;

/// The vehicle limits and tuning of a [`ProfiledPath`]'s speed profile (SI units: m, s, rad).
///
/// Acceleration, deceleration, lateral acceleration and steering-rate limits may be `+∞`
/// (no limit); everything else must be finite.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct SpeedLimits {
    /// Top speed `v_max` (m/s, > 0).
    pub max_speed: f64,
    /// Creep speed `v_min` (m/s, 0 < v_min ≤ v_max): the profile never asks for less away from
    /// stops and the ends' braking and acceleration ramps.
    pub min_speed: f64,
    /// Lateral acceleration limit `a_lat` (m/s², > 0): `v ≤ √(a_lat / |κ|)`.
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_util::limit"))]
    pub max_lateral_acceleration: f64,
    /// Longitudinal acceleration limit `a_acc` (m/s², > 0).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_util::limit"))]
    pub max_acceleration: f64,
    /// Deceleration limit `a_dec` (m/s², > 0, a magnitude).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_util::limit"))]
    pub max_deceleration: f64,
    /// Wheelbase `L` (m, > 0) of the bicycle: steering `δ = atan(L κ)`.
    pub wheelbase: f64,
    /// Steering angle limit `δ_max` (rad, in (0, π/2)); steering beyond it is clamped.
    pub max_steering_angle: f64,
    /// Steering rate limit `δ̇_max` (rad/s, > 0).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_util::limit"))]
    pub max_steering_rate: f64,
    /// Half-width `w` of the curvature smoothing kernel (m, > 0). A curvature step becomes a
    /// ramp of length `2w`; `2w ≈ v_max δ_max / δ̇_max` (the distance the wheel needs to reach
    /// full lock at top speed) worked best in closed loop.
    pub curvature_window: f64,
    /// Largest spacing of the profile's nodes (m, > 0; the spacing used is at most `w/4`).
    pub resolution: f64,
    /// Time constant `T_stop` of the final approach to a stop (s, finite, ≥ 0; 0 = none):
    /// `v ≤ d / T_stop` at distance `d` before it. About three times the speed loop's lag.
    pub stop_approach_time: f64,
}

impl SpeedLimits {
    /// The paper's car (NOTES table): `v_max = 1 m/s`, `L = 1 m`, `δ_max = 0.6 rad`,
    /// `δ̇_max = 0.42 rad/s`; and this crate's choices `a_lat = 0.5 m/s²`,
    /// `a_acc = a_dec = 0.5 m/s²` (gentle enough for a speed loop with a 0.5 s lag),
    /// `v_min = 0.05 m/s`, `w = 0.75 m`, nodes every 0.05 m, `T_stop = 1.5 s` (three times the
    /// 0.5 s lag of the car's speed loop).
    pub fn paper() -> Self {
        Self {
            max_speed: 1.0,
            min_speed: 0.05,
            max_lateral_acceleration: 0.5,
            max_acceleration: 0.5,
            max_deceleration: 0.5,
            wheelbase: 1.0,
            max_steering_angle: 0.6,
            max_steering_rate: 0.42,
            curvature_window: 0.75,
            resolution: 0.05,
            stop_approach_time: 1.5,
        }
    }

    /// The limits of a kinematic-bicycle problem: top speed `u_max[0]`, steering limit
    /// `min(−u_min[1], u_max[1])`, steering rate `rate_max[1]` (`+∞` if none) and the model's
    /// wheelbase; the other fields as in [`SpeedLimits::paper`].
    ///
    /// # Errors
    /// [`Error::Invalid`] if the problem's bounds give an invalid limit (an infinite top
    /// speed, a steering box that does not contain 0 strictly, …).
    pub fn from_ocp(ocp: &Ocp<KinematicBicycle>) -> Result<Self, Error> {
        let b = &ocp.config().bounds;
        let limits = Self {
            max_speed: b.u_max[0],
            min_speed: Self::paper().min_speed.min(b.u_max[0]),
            wheelbase: ocp.model().wheelbase(),
            max_steering_angle: (-b.u_min[1]).min(b.u_max[1]).min(1.5),
            max_steering_rate: b.rate_max[1].unwrap_or(f64::INFINITY),
            ..Self::paper()
        };
        limits.validate()?;
        Ok(limits)
    }

    /// Checks every field (see the field docs).
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the first bad field.
    pub fn validate(&self) -> Result<(), Error> {
        let positive_finite = [
            ("max_speed", self.max_speed),
            ("min_speed", self.min_speed),
            ("wheelbase", self.wheelbase),
            ("max_steering_angle", self.max_steering_angle),
            ("curvature_window", self.curvature_window),
            ("resolution", self.resolution),
        ];
        for (name, value) in positive_finite {
            if !(value.is_finite() && value > 0.0) {
                return Err(Error::Invalid {
                    name,
                    value,
                    reason: "must be finite and positive",
                });
            }
        }
        let positive = [
            ("max_lateral_acceleration", self.max_lateral_acceleration),
            ("max_acceleration", self.max_acceleration),
            ("max_deceleration", self.max_deceleration),
            ("max_steering_rate", self.max_steering_rate),
        ];
        for (name, value) in positive {
            if value.is_nan() || value <= 0.0 {
                return Err(Error::Invalid {
                    name,
                    value,
                    reason: "must be positive (+∞ for no limit)",
                });
            }
        }
        if !(self.stop_approach_time.is_finite() && self.stop_approach_time >= 0.0) {
            return Err(Error::Invalid {
                name: "stop_approach_time",
                value: self.stop_approach_time,
                reason: "must be finite and ≥ 0",
            });
        }
        if self.min_speed > self.max_speed {
            return Err(Error::Invalid {
                name: "min_speed",
                value: self.min_speed,
                reason: "must not exceed max_speed",
            });
        }
        if self.max_steering_angle >= FRAC_PI_2 {
            return Err(Error::Invalid {
                name: "max_steering_angle",
                value: self.max_steering_angle,
                reason: "must be below π/2",
            });
        }
        Ok(())
    }

    /// The clamped steering angle `clamp(atan(L κ), ±δ_max)` that drives curvature `κ`.
    pub fn steering_for(&self, curvature: f64) -> f64 {
        (self.wheelbase * curvature)
            .atan()
            .clamp(-self.max_steering_angle, self.max_steering_angle)
    }
}

impl Default for SpeedLimits {
    fn default() -> Self {
        Self::paper()
    }
}

/// A stop on a [`ProfiledPath`]: the profile brings the vehicle to rest at `arc_length` and it
/// waits `dwell` seconds there once it has arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Stop {
    /// Where (m of arc length from the first waypoint).
    pub arc_length: f64,
    /// How long to wait after arriving (s of controller time).
    pub dwell: f64,
}

/// When a vehicle counts as arrived at a stop.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct ArrivalTolerance {
    /// Its progress is at least the stop's arc length minus this (m, ≥ 0); a vehicle past the
    /// stop counts too.
    pub distance: f64,
    /// Its speed, estimated from the poses of successive [`Reference::fill`] calls, is at most
    /// this (m/s, > 0).
    pub speed: f64,
}

impl Default for ArrivalTolerance {
    /// 0.3 m and 0.01 m/s.
    fn default() -> Self {
        Self {
            distance: 0.3,
            speed: 0.01,
        }
    }
}

/// Where a [`ProfiledPath`] is in its course.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum PathState {
    /// Following the profile towards the next stop (or the end).
    Driving,
    /// Waiting at stop `stop` (index into [`ProfiledPath::stops`]) since controller time
    /// `since` (s).
    Dwelling {
        /// Index of the stop.
        stop: usize,
        /// Controller time of arrival (s).
        since: f64,
    },
    /// Arrived at the end of the path: the preview holds the vehicle where it is.
    Finished,
}

/// Follows a waypoint polyline with a speed profile limited by top speed, lateral acceleration,
/// steering rate, acceleration and deceleration, stopping at the end and at optional stops with
/// a dwell.
///
/// Everything is computed by [`ProfiledPath::new`] and the `with_*` builders;
/// [`Reference::fill`] allocates nothing.
///
/// # Geometry
///
/// Positions lie on the polyline through the waypoints (repeated points dropped). The turn
/// angle `θ_i ∈ [−π, π]` at each interior vertex (arc length `s_i`, segments `l_{i−1}`, `l_i`
/// either side) is spread uniformly over the box `[a_i, b_i] = [s_i − min(l_{i−1}/2, w/2),
/// s_i + min(l_i/2, w/2)]`, and the result smoothed by a hat kernel of half-width `w`
/// ([`SpeedLimits::curvature_window`]):
///
/// ```text
/// κ_raw(s) = θ_i / (b_i − a_i)  on [a_i, b_i],        K(u) = (1/w) · max(0, 1 − |u|/w),
/// κ(s) = (κ_raw ∗ K)(s),        ψ(s) = ψ_0 + ∫_0^s κ  (closed form, piecewise cubic)
/// ```
///
/// so heading and curvature are continuous and consistent (`dψ/ds = κ`), and each vertex's
/// turn is spread over at most `2w` of arc length around it. A densified arc of radius R with
/// points at most `w` apart tiles its boxes, so `κ_raw = θ_i / ((l_{i−1} + l_i)/2) = 1/R` and
/// `κ = 1/R` exactly away from its ends (the kernel turns the curvature step at each end into a
/// ramp of length `2w`); a sharp corner gives a finite curvature `≈ 0.75 θ / w`.
///
/// # Speed profile
///
/// On nodes `s_j` (a uniform grid of spacing `min(resolution, w/4)` plus the box edges
/// `a_i, b_i` and the kinks `a_i ± w`, `b_i ± w` of the smoothed curvature, and the stops), in SI
/// units, with `d_j` the distance to the next stop (or the end):
///
/// ```text
/// v_lim(s_j) = min(max(v_min, min(v_max, √(a_lat / |κ_j|), v_δ,j)),  d_j / T_stop)
/// v_δ,j      = min over the node's two intervals of  δ̇_max · Δs / |Δδ|,
///              δ = clamp(atan(L κ), −δ_max, δ_max)
/// v(stop) = 0,  v(end) = 0,  v(0) = min(v_lim(0), v_start)
/// backward:  v_j ← min(v_j, √(v_{j+1}² + 2 a_dec Δs))
/// forward:   v_{j+1} ← min(v_{j+1}, √(v_j² + 2 a_acc Δs))
/// ```
///
/// Between nodes `v²` is linear in `s` (constant acceleration), so driving an interval takes
/// `Δt = 2Δs / (v_j + v_{j+1})` ≥ `|Δδ| / δ̇_max`: the wheel can follow the curvature at its rate
/// limit. `v_min` is a creep speed that keeps a pathological path (a sharp zig-zag) drivable.
/// `T_stop` ([`SpeedLimits::stop_approach_time`]) makes the last metres before a stop an
/// exponential approach `ḋ = −d / T_stop`, so a car whose speed loop lags the command (a
/// first-order lag τ) does not overshoot the stop: with τ = 0.5 s and `a_dec = 0.5 m/s²` the
/// car of `tests/reference_profile.rs` ends 0.03 m from the end with `T_stop = 1.5 s`, 0.12 m
/// with 1 s and 0.28 m with none.
///
/// # Following it
///
/// Progress is the nearest point on the polyline, searched around the previous one, so a vehicle
/// that falls behind is not dragged. The preview starts there and advances along the profile by
/// exact integration of `ds/dt = v(s)` (the schedule `T(s) = ∫ ds / v`): `s_k = S(T(s_0) + k·dt)`,
/// with the reference speed `v(s_k)` and curvature `κ(s_k)` handed to the model's
/// [`PathTracking::path_reference`]. The preview never passes the next pending stop: its points
/// pile up there with speed 0. Once the vehicle has arrived (progress within
/// [`ArrivalTolerance::distance`] of the stop or past it, and speed — estimated from successive
/// poses — at most [`ArrivalTolerance::speed`]) it dwells: the preview holds it where it is with
/// speed 0 for the stop's dwell in controller time, then the next stop becomes pending. The end of
/// the path is the final stop: after arriving there the path is [`PathState::Finished`].
///
/// # Example
///
/// ```
/// use nmpc::reference::{ProfiledPath, SpeedLimits, Reference};
/// use nmpc::{paper_preset, Preview};
///
/// let path = ProfiledPath::new(&[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]], SpeedLimits::paper())?
///     .with_stop(5.0, 2.0)?;
/// // Slow at the sharp corner, zero at the stop and the end.
/// assert!(path.speed_at(10.0) < 0.6 && path.speed_at(7.0) > 0.9);
/// assert_eq!(path.speed_at(5.0), 0.0);
/// assert_eq!(path.speed_at(path.length()), 0.0);
///
/// let ocp = paper_preset();
/// let mut preview = Preview::for_ocp(&ocp);
/// let mut path = path;
/// path.fill(ocp.model(), 0.0, &[2.0, 0.1, 0.0], 0.1, &mut preview)?;
/// assert!((path.progress() - 2.0).abs() < 1e-9);
/// assert!((path.lateral_error() - 0.1).abs() < 1e-9);
/// // The preview advances at the profile's speed, u_ref = (v, 0).
/// assert!(preview.state(10)[0] > 2.5 && preview.input(0)[0] > 0.5);
/// # Ok::<(), nmpc::Error>(())
/// ```
#[derive(Debug, Clone)]
pub struct ProfiledPath {
    // Geometry.
    xy: Vec<[f64; 2]>,
    s: Vec<f64>,
    heading0: f64,
    box_a: Vec<f64>,
    box_b: Vec<f64>,
    box_turn: Vec<f64>,
    turn_prefix: Vec<f64>,
    // Profile.
    limits: SpeedLimits,
    start_speed: f64,
    stops: Vec<Stop>,
    tolerance: ArrivalTolerance,
    node_s: Vec<f64>,
    node_v: Vec<f64>,
    node_t: Vec<f64>,
    fixed_input: Option<Vec<f64>>,
    // Run-time state.
    progress: f64,
    next_stop: usize,
    state: PathState,
    last_pose: Option<([f64; 2], f64)>,
    speed_estimate: f64,
    current: PathSample,
    lateral_error: f64,
}

/// `H(u) = ∫_{−∞}^{u} K`: the integral of the unit-mass hat kernel of half-width `w`.
fn hat_integral(u: f64, w: f64) -> f64 {
    if u <= -w {
        0.0
    } else if u <= 0.0 {
        (u + w).powi(2) / (2.0 * w * w)
    } else if u < w {
        1.0 - (w - u).powi(2) / (2.0 * w * w)
    } else {
        1.0
    }
}

/// `G(u) = ∫_{−∞}^{u} H`: 0 before `−w`, `u` after `w`.
fn hat_integral2(u: f64, w: f64) -> f64 {
    if u <= -w {
        0.0
    } else if u <= 0.0 {
        (u + w).powi(3) / (6.0 * w * w)
    } else if u < w {
        u + (w - u).powi(3) / (6.0 * w * w)
    } else {
        u
    }
}

impl ProfiledPath {
    /// A path through `waypoints` (at least two distinct points; repeated consecutive points
    /// are dropped) with a profile for `limits`, starting from rest, stopping at the end.
    ///
    /// # Errors
    /// [`Error::Reference`] for fewer than two distinct points or non-finite coordinates,
    /// [`Error::Invalid`] for bad limits (see [`SpeedLimits::validate`]) or a path too long
    /// for the resolution (more than 2 000 000 nodes).
    pub fn new(waypoints: &[[f64; 2]], limits: SpeedLimits) -> Result<Self, Error> {
        limits.validate()?;
        let xy = distinct_waypoints(waypoints)?;
        let mut s = Vec::with_capacity(xy.len());
        s.push(0.0);
        let mut headings = Vec::with_capacity(xy.len() - 1);
        for w in xy.windows(2) {
            let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
            s.push(s[s.len() - 1] + dx.hypot(dy));
            headings.push(dy.atan2(dx));
        }
        if !s[s.len() - 1].is_finite() {
            return Err(Error::Reference("the path length is not finite"));
        }
        let half = 0.5 * limits.curvature_window;
        let mut box_a = Vec::with_capacity(xy.len() - 2);
        let mut box_b = Vec::with_capacity(xy.len() - 2);
        let mut box_turn = Vec::with_capacity(xy.len() - 2);
        let mut turn_prefix = Vec::with_capacity(xy.len() - 1);
        turn_prefix.push(0.0);
        for i in 1..headings.len() {
            let turn = wrap_angle(headings[i] - headings[i - 1]);
            let (before, after) = (s[i] - s[i - 1], s[i + 1] - s[i]);
            box_a.push(s[i] - (0.5 * before).min(half));
            box_b.push(s[i] + (0.5 * after).min(half));
            box_turn.push(turn);
            turn_prefix.push(turn_prefix[turn_prefix.len() - 1] + turn);
        }
        let mut path = Self {
            heading0: headings[0],
            xy,
            s,
            box_a,
            box_b,
            box_turn,
            turn_prefix,
            limits,
            start_speed: 0.0,
            stops: Vec::new(),
            tolerance: ArrivalTolerance::default(),
            node_s: Vec::new(),
            node_v: Vec::new(),
            node_t: Vec::new(),
            fixed_input: None,
            progress: 0.0,
            next_stop: 0,
            state: PathState::Driving,
            last_pose: None,
            speed_estimate: f64::INFINITY,
            current: PathSample::default(),
            lateral_error: 0.0,
        };
        path.build_profile()?;
        Ok(path)
    }

    /// Adds a stop at arc length `arc_length` (m, in `[0, length]`) with a dwell of `dwell`
    /// seconds (finite, ≥ 0). Stops at the same place are waited for one after the other.
    /// Rebuilds the profile and resets the run-time state.
    ///
    /// # Errors
    /// [`Error::Invalid`] for an arc length outside the path or a bad dwell.
    pub fn with_stop(mut self, arc_length: f64, dwell: f64) -> Result<Self, Error> {
        if !(arc_length >= 0.0 && arc_length <= self.length()) {
            return Err(Error::Invalid {
                name: "arc_length",
                value: arc_length,
                reason: "a stop must lie on the path (0 ≤ s ≤ length)",
            });
        }
        if !(dwell.is_finite() && dwell >= 0.0) {
            return Err(Error::Invalid {
                name: "dwell",
                value: dwell,
                reason: "must be finite and ≥ 0",
            });
        }
        let at = self.stops.partition_point(|p| p.arc_length <= arc_length);
        self.stops.insert(at, Stop { arc_length, dwell });
        self.build_profile()?;
        Ok(self)
    }

    /// Sets the speed at the first waypoint (m/s, finite, ≥ 0; default 0: starting from rest).
    /// Rebuilds the profile and resets the run-time state.
    ///
    /// # Errors
    /// [`Error::Invalid`] for a negative or non-finite speed.
    pub fn with_start_speed(mut self, speed: f64) -> Result<Self, Error> {
        if !(speed.is_finite() && speed >= 0.0) {
            return Err(Error::Invalid {
                name: "start_speed",
                value: speed,
                reason: "must be finite and ≥ 0",
            });
        }
        self.start_speed = speed;
        self.build_profile()?;
        Ok(self)
    }

    /// Sets when a vehicle counts as arrived at a stop (default
    /// [`ArrivalTolerance::default`]). Resets the run-time state.
    ///
    /// # Errors
    /// [`Error::Invalid`] for a negative or non-finite distance or a non-positive or
    /// non-finite speed.
    pub fn with_arrival_tolerance(mut self, tolerance: ArrivalTolerance) -> Result<Self, Error> {
        if !(tolerance.distance.is_finite() && tolerance.distance >= 0.0) {
            return Err(Error::Invalid {
                name: "tolerance.distance",
                value: tolerance.distance,
                reason: "must be finite and ≥ 0",
            });
        }
        if !(tolerance.speed.is_finite() && tolerance.speed > 0.0) {
            return Err(Error::Invalid {
                name: "tolerance.speed",
                value: tolerance.speed,
                reason: "must be finite and positive",
            });
        }
        self.tolerance = tolerance;
        self.reset();
        Ok(self)
    }

    /// Uses `u_ref` as the reference input at every stage instead of the model's
    /// [`PathTracking::path_reference`] input (see
    /// [`CurveReference::with_input_reference`](super::CurveReference::with_input_reference)).
    pub fn with_input_reference(mut self, u_ref: &[f64]) -> Self {
        self.fixed_input = Some(u_ref.to_vec());
        self
    }

    /// Back to the start: progress 0, no stop visited, speed estimate unknown.
    pub fn reset(&mut self) {
        self.progress = 0.0;
        self.next_stop = 0;
        self.state = PathState::Driving;
        self.last_pose = None;
        self.speed_estimate = f64::INFINITY;
        self.current = self.sample(0.0);
        self.lateral_error = 0.0;
    }

    /// Total length (m).
    pub fn length(&self) -> f64 {
        self.s[self.s.len() - 1]
    }
    /// The limits the profile was built for.
    pub fn limits(&self) -> &SpeedLimits {
        &self.limits
    }
    /// The stops, by arc length (the end of the path is not among them).
    pub fn stops(&self) -> &[Stop] {
        &self.stops
    }
    /// The arrival tolerance.
    pub fn arrival_tolerance(&self) -> ArrivalTolerance {
        self.tolerance
    }
    /// The profile's nodes `(s_j, v_j)` (m, m/s), by arc length; `v` is linear in `s` squared
    /// between them.
    pub fn profile(&self) -> impl ExactSizeIterator<Item = (f64, f64)> + '_ {
        self.node_s.iter().copied().zip(self.node_v.iter().copied())
    }
    /// Time to drive the whole profile without waiting (s).
    pub fn drive_time(&self) -> f64 {
        self.node_t[self.node_t.len() - 1]
    }
    /// Time to drive the whole profile including every dwell (s).
    pub fn travel_time(&self) -> f64 {
        self.drive_time() + self.stops.iter().map(|p| p.dwell).sum::<f64>()
    }

    /// Arc length of the last preview's start, the nearest point to the vehicle (m).
    pub fn progress(&self) -> f64 {
        self.progress
    }
    /// The reference at the current progress: pose on the path and the speed asked for
    /// there (0 while dwelling, finished or held at a stop).
    pub fn reference_point(&self) -> PathSample {
        self.current
    }
    /// Signed distance of the vehicle from the path at the last fill (m, positive to the left
    /// of the path's direction).
    pub fn lateral_error(&self) -> f64 {
        self.lateral_error
    }
    /// The vehicle's speed as estimated from the last two fills (m/s; +∞ before the second).
    pub fn speed_estimate(&self) -> f64 {
        self.speed_estimate
    }
    /// Where the path is in its course.
    pub fn state(&self) -> PathState {
        self.state
    }
    /// Whether the vehicle is waiting at a stop.
    pub fn is_dwelling(&self) -> bool {
        matches!(self.state, PathState::Dwelling { .. })
    }
    /// Whether the vehicle has arrived at the end.
    pub fn is_finished(&self) -> bool {
        self.state == PathState::Finished
    }
    /// Index of the next stop to reach or being waited at (`stops().len()` for the end).
    pub fn next_stop(&self) -> usize {
        self.next_stop
    }

    /// The profile speed at arc length `s` (m/s; 0 outside `[0, length)` and at stops).
    pub fn speed_at(&self, s: f64) -> f64 {
        if !(s >= 0.0 && s <= self.length()) {
            return 0.0;
        }
        let j = self.node_interval(s);
        let (s0, s1) = (self.node_s[j], self.node_s[j + 1]);
        let (v0, v1) = (self.node_v[j], self.node_v[j + 1]);
        let f = ((s - s0) / (s1 - s0)).clamp(0.0, 1.0);
        (v0 * v0 + f * (v1 * v1 - v0 * v0)).max(0.0).sqrt()
    }

    /// The point at arc length `s` (clamped to the ends): position on the polyline, smoothed
    /// heading and curvature, and the profile speed.
    pub fn sample(&self, s: f64) -> PathSample {
        let sc = if s.is_nan() {
            0.0
        } else {
            s.clamp(0.0, self.length())
        };
        let [x, y] = self.position(sc);
        let (psi, curvature) = self.heading_curvature(sc);
        PathSample {
            x,
            y,
            psi,
            speed: self.speed_at(sc),
            curvature,
        }
    }

    /// Arc length of the point of the path nearest to `(x, y)` (m; the first of equally near
    /// ones), e.g. to place a stop at a position. 0 for non-finite input.
    pub fn arc_length_at(&self, x: f64, y: f64) -> f64 {
        if !(x.is_finite() && y.is_finite()) {
            return 0.0;
        }
        self.nearest(x, y, 0.0, self.length(), 0.0)
    }

    fn segment(&self, s: f64) -> usize {
        match self.s.partition_point(|&v| v <= s) {
            0 => 0,
            i => (i - 1).min(self.xy.len() - 2),
        }
    }

    fn node_interval(&self, s: f64) -> usize {
        match self.node_s.partition_point(|&v| v <= s) {
            0 => 0,
            i => (i - 1).min(self.node_s.len() - 2),
        }
    }

    fn position(&self, s: f64) -> [f64; 2] {
        let i = self.segment(s);
        let f = ((s - self.s[i]) / (self.s[i + 1] - self.s[i])).clamp(0.0, 1.0);
        let (a, b) = (self.xy[i], self.xy[i + 1]);
        [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
    }

    /// Smoothed heading ψ(s) and curvature κ(s) (see [`ProfiledPath`]).
    fn heading_curvature(&self, s: f64) -> (f64, f64) {
        let w = self.limits.curvature_window;
        let lo = self.box_b.partition_point(|&b| b + w <= s);
        let hi = self.box_a.partition_point(|&a| a - w < s);
        let mut psi = self.heading0 + self.turn_prefix[lo];
        let mut kappa = 0.0;
        for i in lo..hi {
            let (a, b) = (self.box_a[i], self.box_b[i]);
            let density = self.box_turn[i] / (b - a);
            psi += density * (hat_integral2(s - a, w) - hat_integral2(s - b, w));
            kappa += density * (hat_integral(s - a, w) - hat_integral(s - b, w));
        }
        (psi, kappa)
    }

    fn nearest(&self, x: f64, y: f64, lo: f64, hi: f64, fallback: f64) -> f64 {
        let mut best = (fallback, f64::INFINITY);
        for i in self.segment(lo)..=self.segment(hi) {
            let (a, b) = (self.xy[i], self.xy[i + 1]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let l2 = dx * dx + dy * dy;
            let f = (((x - a[0]) * dx + (y - a[1]) * dy) / l2).clamp(0.0, 1.0);
            let s = (self.s[i] + f * l2.sqrt()).clamp(lo, hi);
            let p = self.position(s);
            let d = (p[0] - x).powi(2) + (p[1] - y).powi(2);
            if d < best.1 {
                best = (s, d);
            }
        }
        best.0
    }

    /// Nodes, speed limits, passes and the time schedule; resets the run-time state.
    fn build_profile(&mut self) -> Result<(), Error> {
        let lim = self.limits;
        let len = self.length();
        let w = lim.curvature_window;
        let h = lim.resolution.min(0.25 * w);
        let uniform = (len / h).ceil();
        let extra = 6 * self.box_a.len() + self.stops.len();
        if !(uniform.is_finite() && uniform + (extra as f64) < MAX_NODES as f64) {
            return Err(Error::Invalid {
                name: "resolution",
                value: lim.resolution,
                reason: "gives more than 2 000 000 profile nodes for this path",
            });
        }
        let m = (uniform as usize).max(1);
        let mut nodes = Vec::with_capacity(m + 1 + extra);
        nodes.extend((0..=m).map(|j| len * j as f64 / m as f64));
        for (&a, &b) in self.box_a.iter().zip(&self.box_b) {
            for c in [a - w, a, a + w, b - w, b, b + w] {
                if c > 0.0 && c < len {
                    nodes.push(c);
                }
            }
        }
        nodes.extend(self.stops.iter().map(|p| p.arc_length));
        nodes.sort_by(f64::total_cmp);
        // Nodes closer than this are merged (keeps every interval well conditioned).
        let merge = 1e-9 * len.max(1.0);
        nodes.dedup_by(|b, a| *b - *a <= merge);
        if let Some(last) = nodes.last_mut() {
            *last = len;
        }
        if nodes.len() < 2 {
            nodes = vec![0.0, len];
        }
        // Put each stop exactly on its node (merging moved it by at most `merge`, keeping the
        // order); the last node stays at the end.
        for p in &self.stops {
            let j = nodes.partition_point(|&s| s < p.arc_length - merge);
            if j > 0 && j + 1 < nodes.len() {
                nodes[j] = p.arc_length;
            }
        }
        self.node_s = nodes;
        let n = self.node_s.len();

        // Pointwise limits.
        let mut v = Vec::with_capacity(n);
        let mut delta = Vec::with_capacity(n);
        for &s in &self.node_s {
            let kappa = self.heading_curvature(s).1;
            let lateral = if kappa == 0.0 {
                f64::INFINITY
            } else {
                (lim.max_lateral_acceleration / kappa.abs()).sqrt()
            };
            v.push(lim.max_speed.min(lateral));
            delta.push(lim.steering_for(kappa));
        }
        // Steering rate: each interval must last at least |Δδ| / δ̇_max.
        for j in 0..n - 1 {
            let dd = (delta[j + 1] - delta[j]).abs();
            if dd > 0.0 {
                let ds = self.node_s[j + 1] - self.node_s[j];
                let vs = lim.max_steering_rate * ds / dd;
                v[j] = v[j].min(vs);
                v[j + 1] = v[j + 1].min(vs);
            }
        }
        for vj in &mut v {
            *vj = vj.max(lim.min_speed);
        }
        // The final approach to each stop and to the end.
        if lim.stop_approach_time > 0.0 {
            let mut next = 0;
            for (j, vj) in v.iter_mut().enumerate() {
                let s = self.node_s[j];
                while next < self.stops.len() && self.stops[next].arc_length < s {
                    next += 1;
                }
                let target = self.stops.get(next).map_or(len, |p| p.arc_length);
                *vj = vj.min((target - s).max(0.0) / lim.stop_approach_time);
            }
        }
        // Boundary conditions and stops.
        v[0] = v[0].min(self.start_speed);
        v[n - 1] = 0.0;
        for p in &self.stops {
            let j = self.node_s.partition_point(|&s| s < p.arc_length - merge);
            v[j.min(n - 1)] = 0.0;
        }
        // Deceleration (backward) then acceleration (forward); the forward pass keeps the
        // backward pass's bound because it only lowers v_{j+1} to √(v_j² + 2 a Δs) ≥ v_j.
        for j in (0..n - 1).rev() {
            let ds = self.node_s[j + 1] - self.node_s[j];
            v[j] = v[j].min((v[j + 1] * v[j + 1] + 2.0 * lim.max_deceleration * ds).sqrt());
        }
        for j in 0..n - 1 {
            let ds = self.node_s[j + 1] - self.node_s[j];
            v[j + 1] = v[j + 1].min((v[j] * v[j] + 2.0 * lim.max_acceleration * ds).sqrt());
        }
        // Time schedule T(s_j) = ∫ ds / v, constant acceleration on each interval.
        let mut t = Vec::with_capacity(n);
        t.push(0.0);
        for j in 0..n - 1 {
            let ds = self.node_s[j + 1] - self.node_s[j];
            let sum = v[j] + v[j + 1];
            let dt = if sum > STANDSTILL {
                2.0 * ds / sum
            } else {
                ds / lim.min_speed
            };
            t.push(t[j] + dt);
        }
        self.node_v = v;
        self.node_t = t;
        self.reset();
        Ok(())
    }

    /// Schedule time `T(s)` of arc length `s` (exact for the constant-acceleration intervals).
    fn time_at(&self, s: f64) -> f64 {
        let j = self.node_interval(s);
        let (s0, s1) = (self.node_s[j], self.node_s[j + 1]);
        let (v0, v1) = (self.node_v[j], self.node_v[j + 1]);
        let d = (s - s0).clamp(0.0, s1 - s0);
        let tau = if v0 + v1 > STANDSTILL {
            let f = d / (s1 - s0);
            let v = (v0 * v0 + f * (v1 * v1 - v0 * v0)).max(0.0).sqrt();
            if v0 + v > 0.0 {
                2.0 * d / (v0 + v)
            } else {
                0.0
            }
        } else {
            d / self.limits.min_speed
        };
        self.node_t[j] + tau
    }

    /// Arc length `S(t)` reached at schedule time `t` (inverse of [`Self::time_at`]).
    fn position_at_time(&self, t: f64) -> f64 {
        let n = self.node_t.len();
        if t.is_nan() || t <= 0.0 {
            return 0.0;
        }
        if t >= self.node_t[n - 1] {
            return self.length();
        }
        let j = match self.node_t.partition_point(|&v| v <= t) {
            0 => 0,
            i => (i - 1).min(n - 2),
        };
        let (s0, s1) = (self.node_s[j], self.node_s[j + 1]);
        let (v0, v1) = (self.node_v[j], self.node_v[j + 1]);
        let dt = self.node_t[j + 1] - self.node_t[j];
        let tau = (t - self.node_t[j]).clamp(0.0, dt);
        let s = if v0 + v1 > STANDSTILL {
            let a = (v1 - v0) / dt;
            s0 + v0 * tau + 0.5 * a * tau * tau
        } else {
            s0 + (s1 - s0) * tau / dt
        };
        s.clamp(s0, s1)
    }

    /// Arrivals, dwells and departures for progress `self.progress` at `time`.
    fn update_stops(&mut self, time: f64) {
        for _ in 0..2 * self.stops.len() + 2 {
            match self.state {
                PathState::Finished => return,
                PathState::Driving => {
                    let target = self
                        .stops
                        .get(self.next_stop)
                        .map_or(self.length(), |p| p.arc_length);
                    let arrived = self.progress >= target - self.tolerance.distance
                        && self.speed_estimate <= self.tolerance.speed;
                    if !arrived {
                        return;
                    }
                    self.state = if self.next_stop < self.stops.len() {
                        PathState::Dwelling {
                            stop: self.next_stop,
                            since: time,
                        }
                    } else {
                        PathState::Finished
                    };
                }
                PathState::Dwelling { stop, since } => {
                    if time - since < self.stops[stop].dwell {
                        return;
                    }
                    self.next_stop = stop + 1;
                    self.state = PathState::Driving;
                }
            }
        }
    }
}

impl<M: PathTracking> Reference<M> for ProfiledPath {
    /// Updates progress, the speed estimate and the stop state from the vehicle's pose at
    /// `time`, then writes the preview (see [`ProfiledPath`]).
    ///
    /// # Errors
    /// [`Error::Dimension`] for mis-shaped inputs, [`Error::NotFinite`] for a
    /// non-finite time or pose, [`Error::TimeNotIncreasing`] for a time earlier than the
    /// previous call's; the path's state is unchanged then.
    fn fill(
        &mut self,
        model: &M,
        time: f64,
        state: &[f64],
        dt: f64,
        preview: &mut Preview,
    ) -> Result<(), Error> {
        check_shapes(model, state, preview, self.fixed_input.as_deref())?;
        if !time.is_finite() {
            return Err(Error::NotFinite {
                name: "time",
                index: 0,
                value: time,
            });
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::Invalid {
                name: "dt",
                value: dt,
                reason: "must be finite and positive",
            });
        }
        if let Some((_, previous)) = self.last_pose
            && time < previous
        {
            return Err(Error::TimeNotIncreasing { time, previous });
        }
        let pose = model.pose(state);
        if let Some(index) = pose.iter().position(|v| !v.is_finite()) {
            return Err(Error::NotFinite {
                name: "pose",
                index,
                value: pose[index],
            });
        }
        let n = preview.horizon();
        let window = self.limits.max_speed * dt * n as f64 + 2.0;
        let len = self.length();
        self.progress = self.nearest(
            pose[0],
            pose[1],
            (self.progress - 1.0).max(0.0),
            (self.progress + window).min(len),
            self.progress,
        );
        if let Some((p, t)) = self.last_pose
            && time > t
        {
            self.speed_estimate = (pose[0] - p[0]).hypot(pose[1] - p[1]) / (time - t);
        }
        self.last_pose = Some(([pose[0], pose[1]], time));
        self.update_stops(time);

        let i = self.segment(self.progress);
        let (a, b) = (self.xy[i], self.xy[i + 1]);
        let seg = (b[0] - a[0]).hypot(b[1] - a[1]);
        let p = self.position(self.progress);
        self.lateral_error =
            ((b[0] - a[0]) * (pose[1] - p[1]) - (b[1] - a[1]) * (pose[0] - p[0])) / seg;

        let hold = self.state != PathState::Driving;
        let limit = self.stops.get(self.next_stop).map_or(len, |p| p.arc_length);
        let t0 = self.time_at(self.progress);
        let mut psi = pose[2];
        for k in 0..=n {
            let (s, speed) = if hold {
                (self.progress, 0.0)
            } else {
                let s = self.position_at_time(t0 + k as f64 * dt);
                if s >= limit {
                    (limit.max(self.progress), 0.0)
                } else {
                    (s, self.speed_at(s))
                }
            };
            let [x, y] = self.position(s);
            let (heading, curvature) = self.heading_curvature(s);
            let sample = PathSample {
                x,
                y,
                psi: heading,
                speed,
                curvature,
            };
            if k == 0 {
                self.current = sample;
            }
            write_sample(
                model,
                &sample,
                k,
                &mut psi,
                self.fixed_input.as_deref(),
                preview,
            )?;
        }
        Ok(())
    }
}
