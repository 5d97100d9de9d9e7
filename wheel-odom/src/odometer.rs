//! The odometer: validated tick samples in, pose, twist and covariance out.

use nalgebra::{Matrix2, Matrix3, RealField, Vector3};

use crate::arc::{ArcStep, StepDisplacement};
use crate::pose::{Odometry6, Pose2, Twist2, UNOBSERVED_VARIANCE, wrap_angle};
use crate::scalar::{to_f64, to_scalar};
use crate::velocity::{VelocityWindow, WindowSample};
use crate::{CounterWidth, Error, ErrorModel, Geometry, Wheel};

/// One reading of the encoder board: a timestamp and the two cumulative counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickSample {
    /// Time of the reading, s, on a clock that never goes backwards.
    pub stamp: f64,
    /// Cumulative count of the left encoder, as the counter reports it.
    pub left: i64,
    /// Cumulative count of the right encoder, as the counter reports it.
    pub right: i64,
}

impl TickSample {
    /// A reading at `stamp` seconds with cumulative counts `left`, `right`.
    pub fn new(stamp: f64, left: i64, right: i64) -> Self {
        Self { stamp, left, right }
    }
}

/// The largest velocity history an odometer accepts (samples).
const MAX_VELOCITY_CAPACITY: usize = 1 << 16;

/// Everything an [`Odometer`] is configured with.
///
/// [`OdometerConfig::default`] is the paper's vehicle with a 32-bit counter.
///
/// With the `serde` feature it (de)serialises field by field, every field optional (the default
/// fills in), unknown fields refused; the geometry, error model and counter width are checked as
/// they are read, the rest by [`Odometer::new`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(
        default,
        deny_unknown_fields,
        bound(
            serialize = "T: serde::Serialize",
            deserialize = "T: serde::Deserialize<'de>"
        )
    )
)]
pub struct OdometerConfig<T: RealField + Copy = f64> {
    /// Wheel and encoder geometry.
    pub geometry: Geometry<T>,
    /// Width of the encoder counters.
    pub counter: CounterWidth,
    /// The highest believable wheel speed, m/s; a delta implying more is rejected as a jump.
    /// `f64::INFINITY` disables the check.
    pub max_wheel_speed: f64,
    /// The shortest time baseline for the velocity estimate, s.
    pub velocity_window: f64,
    /// How many samples the velocity window can hold (allocated once; 2 to 65 536). At a 5 ms
    /// sample period, 0.25 s needs 51.
    pub velocity_capacity: usize,
    /// The error model driving the covariance.
    pub error_model: ErrorModel<T>,
    /// The pose the odometer starts at.
    pub initial_pose: Pose2<T>,
    /// The covariance of `initial_pose`, over (x, y, yaw).
    pub initial_covariance: Matrix3<T>,
}

impl<T: RealField + Copy> Default for OdometerConfig<T> {
    fn default() -> Self {
        Self {
            geometry: Geometry::paper_vehicle(),
            counter: CounterWidth::BITS_32,
            max_wheel_speed: 5.0,
            velocity_window: 0.25,
            velocity_capacity: 256,
            error_model: ErrorModel::default(),
            initial_pose: Pose2::default(),
            initial_covariance: Matrix3::zeros(),
        }
    }
}

/// `P' = F P Fᵀ + G diag(σ_l², σ_r²) Gᵀ`, written out for the shear structure of `F`
/// (`F = I` but for `F[0][2] = −Δy`, `F[1][2] = Δx`) so that the result is exactly symmetric.
fn propagate<T: RealField + Copy>(
    p: &Matrix3<T>,
    m: &StepDisplacement<T>,
    var_l: T,
    var_r: T,
) -> Matrix3<T> {
    let (a, b) = (m.jacobian_pose[(0, 2)], m.jacobian_pose[(1, 2)]);
    let g = &m.jacobian_wheels;
    let two: T = to_scalar(2.0);
    let noise = |i: usize, j: usize| var_l * g[(i, 0)] * g[(j, 0)] + var_r * g[(i, 1)] * g[(j, 1)];
    let (p00, p01, p02) = (p[(0, 0)], p[(0, 1)], p[(0, 2)]);
    let (p11, p12, p22) = (p[(1, 1)], p[(1, 2)], p[(2, 2)]);
    let q00 = p00 + two * a * p02 + a * a * p22 + noise(0, 0);
    let q01 = p01 + a * p12 + b * (p02 + a * p22) + noise(0, 1);
    let q02 = p02 + a * p22 + noise(0, 2);
    let q11 = p11 + two * b * p12 + b * b * p22 + noise(1, 1);
    let q12 = p12 + b * p22 + noise(1, 2);
    let q22 = p22 + noise(2, 2);
    Matrix3::new(q00, q01, q02, q01, q11, q12, q02, q12, q22)
}

/// What [`Odometer::update`] did with an accepted reading.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Update {
    /// The first reading (or the first after [`Odometer::reset`]): it fixes the reference counts.
    Reference,
    /// The reading was integrated (possibly a step of zero ticks).
    Integrated,
    /// The reading repeats the last one exactly and changed nothing.
    Duplicate,
}

/// A candidate state after one step, checked before it is committed.
struct Stepped<T: RealField + Copy> {
    x: T,
    y: T,
    yaw_total: T,
    covariance: Matrix3<T>,
    rolled: (T, T),
    heading: (T, T),
    heading_age: u32,
}

/// How many steps the cached heading cosine and sine are rotated along before they are
/// recomputed from the heading (each rotation adds at most a few ulps).
const HEADING_REFRESH_STEPS: u32 = 64;

impl<T: RealField + Copy> Stepped<T> {
    /// Whether every value is finite: `v·0` is 0 for a finite `v` and NaN otherwise, so the sum
    /// is 0 exactly when all are finite (one branch instead of fourteen).
    fn is_finite(&self) -> bool {
        let zero = T::zero();
        let c = &self.covariance;
        let sum = [
            self.x,
            self.y,
            self.yaw_total,
            self.rolled.0,
            self.rolled.1,
            c[(0, 0)],
            c[(0, 1)],
            c[(0, 2)],
            c[(1, 1)],
            c[(1, 2)],
            c[(2, 2)],
        ]
        .iter()
        .fold(zero, |acc, &v| acc + v * zero);
        sum == zero
    }
}

/// The last accepted reading, as the counter reported it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct LastReading {
    t: f64,
    left: i64,
    right: i64,
}

/// A differential-arc odometer for two incremental wheel encoders.
///
/// Feed it [`TickSample`]s with [`Odometer::update`]; read [`Odometer::pose`],
/// [`Odometer::twist`], [`Odometer::covariance`] or the fusion-ready [`Odometer::odometry`].
/// The first sample only fixes the reference counts. Integration is exact for motion of
/// constant curvature between samples. Nothing allocates after construction.
#[derive(Debug, Clone)]
pub struct Odometer<T: RealField + Copy = f64> {
    config: OdometerConfig<T>,
    metres_per_tick: (T, T),
    /// The same in `f64`, for the speed check.
    metres_per_tick_f64: (f64, f64),
    /// Heading change per tick of each wheel, `q/W`, rad.
    yaw_per_tick: (T, T),
    /// `1/W`, 1/m.
    inverse_track_width: T,
    /// `(cos ψ, sin ψ)` of the current heading, rotated along with each step.
    heading: (T, T),
    /// Steps since `heading` was last computed from ψ itself.
    heading_age: u32,
    last: Option<LastReading>,
    /// Unwrapped tick totals since the first sample.
    ticks: (i64, i64),
    /// Total distance each wheel has rolled, `Σ|d|`, m (drives the error model).
    rolled: (T, T),
    x: T,
    y: T,
    yaw_total: T,
    covariance: Matrix3<T>,
    window: VelocityWindow,
}

impl<T: RealField + Copy> Odometer<T> {
    /// An odometer with `config`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a bad `max_wheel_speed`, `velocity_window`,
    /// `velocity_capacity`, initial pose or initial covariance (not finite, not symmetric, or not
    /// positive semi-definite). Geometry and error model are validated by their constructors.
    pub fn new(config: OdometerConfig<T>) -> Result<Self, Error> {
        let bad = |parameter, value, reason| {
            Err(Error::InvalidParameter {
                parameter,
                value,
                reason,
            })
        };
        if config.max_wheel_speed.is_nan() || config.max_wheel_speed <= 0.0 {
            return bad(
                "max_wheel_speed",
                config.max_wheel_speed,
                "must be greater than zero (infinity disables the check)",
            );
        }
        if !config.velocity_window.is_finite() || config.velocity_window <= 0.0 {
            return bad(
                "velocity_window",
                config.velocity_window,
                "must be finite and greater than zero",
            );
        }
        if !(2..=MAX_VELOCITY_CAPACITY).contains(&config.velocity_capacity) {
            return bad(
                "velocity_capacity",
                config.velocity_capacity as f64,
                "must be between 2 and 65536",
            );
        }
        let p = config.initial_pose;
        for (name, v) in [
            ("initial_pose.x", p.x),
            ("initial_pose.y", p.y),
            ("initial_pose.yaw", p.yaw),
        ] {
            if !v.is_finite() {
                return bad(name, to_f64(v), "must be finite");
            }
        }
        let c = config.initial_covariance;
        if c.iter().any(|v| !v.is_finite()) {
            return bad("initial_covariance", f64::NAN, "must be finite");
        }
        if (c - c.transpose()).amax() > T::default_epsilon().sqrt() * (T::one() + c.amax()) {
            return bad("initial_covariance", to_f64(c.amax()), "must be symmetric");
        }
        if c.symmetric_eigenvalues().min() < -T::default_epsilon().sqrt() * (T::one() + c.amax()) {
            return bad(
                "initial_covariance",
                to_f64(c.symmetric_eigenvalues().min()),
                "must be positive semi-definite (smallest eigenvalue shown)",
            );
        }
        let g = config.geometry;
        Ok(Self {
            metres_per_tick: (g.left_metres_per_tick(), g.right_metres_per_tick()),
            metres_per_tick_f64: (
                to_f64(g.left_metres_per_tick()),
                to_f64(g.right_metres_per_tick()),
            ),
            yaw_per_tick: (
                g.left_metres_per_tick() / g.track_width(),
                g.right_metres_per_tick() / g.track_width(),
            ),
            inverse_track_width: T::one() / g.track_width(),
            // Stale on purpose: the first step computes it from the heading.
            heading: (T::one(), T::zero()),
            heading_age: HEADING_REFRESH_STEPS,
            last: None,
            ticks: (0, 0),
            rolled: (T::zero(), T::zero()),
            x: p.x,
            y: p.y,
            yaw_total: p.yaw,
            covariance: c,
            window: VelocityWindow::new(config.velocity_window, config.velocity_capacity),
            config,
        })
    }

    /// The configuration this odometer runs with.
    pub fn config(&self) -> &OdometerConfig<T> {
        &self.config
    }

    /// Integrates one reading and says what it did.
    ///
    /// The first reading fixes the reference counts and moves nothing ([`Update::Reference`]).
    /// A reading that repeats the last timestamp with the same counts is accepted and changes
    /// nothing ([`Update::Duplicate`]).
    ///
    /// A delta is implausible when, even granting one tick of quantisation, it would mean a
    /// wheel faster than `max_wheel_speed`: `(|n| − 1)·q > v_max·Δt`.
    ///
    /// # Errors
    /// On any error the odometer is left exactly as it was:
    /// * [`Error::NonFiniteTimestamp`]: `t` is NaN or infinite;
    /// * [`Error::CountOutOfRange`]: a count cannot come from the configured counter;
    /// * [`Error::TimeWentBackwards`]: `t` is older than the last accepted reading;
    /// * [`Error::TimeGapTooLarge`]: the time since the last reading is not finite;
    /// * [`Error::ConflictingRepeat`]: same timestamp, different counts;
    /// * [`Error::ImplausibleJump`]: a wheel would have moved faster than
    ///   `max_wheel_speed`;
    /// * [`Error::CountOverflow`]: an unwrapped total would overflow `i64`;
    /// * [`Error::NonFiniteResult`]: the step would make the pose or covariance
    ///   non-finite (only reachable with absurd counts, e.g. in `f32`).
    ///
    /// After a discontinuity the caller knows about — the encoder board rebooted, the clock was
    /// set — call [`Odometer::resync`] to take a reading as the new reference.
    pub fn update(&mut self, sample: TickSample) -> Result<Update, Error> {
        let t = sample.stamp;
        if !t.is_finite() {
            return Err(Error::NonFiniteTimestamp { t });
        }
        let counter = self.config.counter;
        counter.check(Wheel::Left, sample.left)?;
        counter.check(Wheel::Right, sample.right)?;
        let Some(last) = self.last else {
            self.set_reference(sample);
            return Ok(Update::Reference);
        };
        let dt = t - last.t;
        if dt < 0.0 {
            return Err(Error::TimeWentBackwards {
                previous: last.t,
                t,
            });
        }
        if !dt.is_finite() {
            return Err(Error::TimeGapTooLarge {
                previous: last.t,
                t,
            });
        }
        let dticks_l = counter.delta(last.left, sample.left);
        let dticks_r = counter.delta(last.right, sample.right);
        if dt == 0.0 {
            return if dticks_l == 0 && dticks_r == 0 {
                Ok(Update::Duplicate)
            } else {
                Err(Error::ConflictingRepeat {
                    t,
                    previous_left: last.left,
                    previous_right: last.right,
                    left: sample.left,
                    right: sample.right,
                })
            };
        }

        let max_speed = self.config.max_wheel_speed;
        let (ql64, qr64) = self.metres_per_tick_f64;
        for (wheel, ticks, q) in [
            (Wheel::Left, dticks_l, ql64),
            (Wheel::Right, dticks_r, qr64),
        ] {
            let n = ticks.unsigned_abs() as f64;
            let (excess, allowed) = ((n - 1.0).max(0.0) * q, max_speed * dt);
            if excess > allowed || excess.is_nan() || allowed.is_nan() {
                return Err(Error::ImplausibleJump {
                    wheel,
                    ticks,
                    dt,
                    speed: n * q / dt,
                    max_speed,
                });
            }
        }
        let ticks_l = self
            .ticks
            .0
            .checked_add(dticks_l)
            .ok_or(Error::CountOverflow { wheel: Wheel::Left })?;
        let ticks_r = self
            .ticks
            .1
            .checked_add(dticks_r)
            .ok_or(Error::CountOverflow {
                wheel: Wheel::Right,
            })?;

        // A sample with no tick on either wheel (most samples at walking speed and 5 ms) moves
        // nothing and adds no noise.
        if dticks_l != 0 || dticks_r != 0 {
            let (q_l, q_r) = self.metres_per_tick;
            let d_l = to_scalar::<T>(dticks_l as f64) * q_l;
            let d_r = to_scalar::<T>(dticks_r as f64) * q_r;
            let step = self.integrate(d_l, d_r, (ticks_l, ticks_r));
            if !step.is_finite() {
                return Err(Error::NonFiniteResult);
            }
            // Every check has passed: commit.
            self.x = step.x;
            self.y = step.y;
            self.yaw_total = step.yaw_total;
            self.covariance = step.covariance;
            self.rolled = step.rolled;
            self.heading = step.heading;
            self.heading_age = step.heading_age;
        }
        self.ticks = (ticks_l, ticks_r);
        self.last = Some(LastReading {
            t,
            left: sample.left,
            right: sample.right,
        });
        self.window.push(WindowSample {
            t,
            left: ticks_l,
            right: ticks_r,
        });
        Ok(Update::Integrated)
    }

    /// Takes `sample` as the new reference without moving: the pose, its covariance and the
    /// distances rolled are kept, the velocity history is dropped.
    ///
    /// Use it after a discontinuity of the counts or of the clock that the caller has detected
    /// (the encoder board restarted, its sequence number jumped, the clock was reset), where
    /// [`Odometer::update`] would keep refusing samples as jumps or as going back in time.
    ///
    /// # Errors
    /// [`Error::NonFiniteTimestamp`] or [`Error::CountOutOfRange`]; the
    /// odometer is then left as it was.
    pub fn resync(&mut self, sample: TickSample) -> Result<(), Error> {
        if !sample.stamp.is_finite() {
            return Err(Error::NonFiniteTimestamp { t: sample.stamp });
        }
        self.config.counter.check(Wheel::Left, sample.left)?;
        self.config.counter.check(Wheel::Right, sample.right)?;
        self.window.clear();
        self.set_reference(sample);
        Ok(())
    }

    /// Makes `sample` the reading that the next deltas are taken from (validated by the caller).
    fn set_reference(&mut self, sample: TickSample) {
        self.last = Some(LastReading {
            t: sample.stamp,
            left: sample.left,
            right: sample.right,
        });
        self.window.push(WindowSample {
            t: sample.stamp,
            left: self.ticks.0,
            right: self.ticks.1,
        });
    }

    /// The state after moving along the step's arc, with the propagated covariance; nothing is
    /// committed here.
    ///
    /// The heading after the step is computed from the unwrapped tick totals, not summed step by
    /// step, so it carries no accumulated rounding: `ψ = ψ₀ + (q_r·N_r − q_l·N_l)/W`.
    fn integrate(&self, d_l: T, d_r: T, totals: (i64, i64)) -> Stepped<T> {
        let step = ArcStep::with_inverse_track_width(d_l, d_r, self.inverse_track_width);
        // The cached (cos ψ, sin ψ) is rotated along step by step; every
        // `HEADING_REFRESH_STEPS` it is recomputed from ψ so that rounding cannot accumulate.
        let (heading, age) = if self.heading_age >= HEADING_REFRESH_STEPS {
            let (s, c) = self.yaw_total.sin_cos();
            ((c, s), 0)
        } else {
            (self.heading, self.heading_age)
        };
        let m = step.displace_from(heading.0, heading.1);
        let (var_l, var_r) =
            self.config
                .error_model
                .step_variances(self.rolled.0, self.rolled.1, d_l, d_r);
        let (k_l, k_r) = self.yaw_per_tick;
        Stepped {
            x: self.x + m.delta.x,
            y: self.y + m.delta.y,
            yaw_total: self.config.initial_pose.yaw
                + (to_scalar::<T>(totals.1 as f64) * k_r - to_scalar::<T>(totals.0 as f64) * k_l),
            covariance: propagate(&self.covariance, &m, var_l, var_r),
            rolled: (self.rolled.0 + d_l.abs(), self.rolled.1 + d_r.abs()),
            heading: m.heading_after,
            heading_age: age + 1,
        }
    }

    /// The current pose, yaw wrapped to (−π, π].
    pub fn pose(&self) -> Pose2<T> {
        Pose2 {
            x: self.x,
            y: self.y,
            yaw: wrap_angle(self.yaw_total),
        }
    }

    /// The heading without wrapping, rad: the total angle turned plus the initial heading.
    pub fn yaw_unwrapped(&self) -> T {
        self.yaw_total
    }

    /// The covariance of `(x, y, yaw)`: m², m·rad, rad².
    pub fn covariance(&self) -> Matrix3<T> {
        self.covariance
    }

    /// Total distance each wheel has rolled, `Σ|d|`, m, as `(left, right)`.
    pub fn distance_rolled(&self) -> (T, T) {
        self.rolled
    }

    /// The timestamp of the last accepted reading, s.
    pub fn time(&self) -> Option<f64> {
        self.last.map(|l| l.t)
    }

    /// The pose as a vector `(x, y, yaw)` with yaw unwrapped, for callers that do linear algebra.
    pub fn state(&self) -> Vector3<T> {
        Vector3::new(self.x, self.y, self.yaw_total)
    }

    /// Speed and yaw rate over the velocity window.
    ///
    /// The covariance combines the counts' quantisation (each end of the window is off by less
    /// than a tick: variance `q²/6` per wheel for the difference) with the error model's
    /// variance for the distance rolled over the window.
    pub fn twist(&self) -> Twist2<T> {
        let unobserved: T = to_scalar(UNOBSERVED_VARIANCE);
        let Some(d) = self.window.delta() else {
            return Twist2 {
                v: T::zero(),
                omega: T::zero(),
                covariance: Matrix2::from_diagonal_element(unobserved),
                baseline: 0.0,
            };
        };
        let (q_l, q_r) = self.metres_per_tick;
        let d_l = to_scalar::<T>(d.left as f64) * q_l;
        let d_r = to_scalar::<T>(d.right as f64) * q_r;
        let dt: T = to_scalar(d.dt);
        let w = self.config.geometry.track_width();
        let two: T = to_scalar(2.0);
        let six: T = to_scalar(6.0);
        let (model_l, model_r) =
            self.config
                .error_model
                .step_variances(T::zero(), T::zero(), d_l, d_r);
        let s_l = q_l * q_l / six + model_l;
        let s_r = q_r * q_r / six + model_r;
        let dt2 = dt * dt;
        let var_v = (s_l + s_r) / (two * two * dt2);
        let var_w = (s_l + s_r) / (w * w * dt2);
        let cov_vw = (s_r - s_l) / (two * w * dt2);
        Twist2 {
            v: (d_l + d_r) / (two * dt),
            omega: (d_r - d_l) / (w * dt),
            covariance: Matrix2::new(var_v, cov_vw, cov_vw, var_w),
            baseline: d.dt,
        }
    }

    /// Pose and twist with 6×6 covariances, ready for a 6-DoF fusion filter; see
    /// [`Odometry6`] for the orderings and which axes are marked unobserved.
    pub fn odometry(&self) -> Odometry6<T> {
        let lateral = self.config.error_model.lateral_velocity_std();
        Odometry6::from_planar(
            self.time().unwrap_or(0.0),
            self.pose(),
            &self.covariance,
            &self.twist(),
            lateral * lateral,
        )
    }

    /// Forgets every reading and returns to the initial pose and covariance; the next reading
    /// becomes the new reference.
    pub fn reset(&mut self) {
        let p = self.config.initial_pose;
        self.last = None;
        self.ticks = (0, 0);
        self.rolled = (T::zero(), T::zero());
        self.x = p.x;
        self.y = p.y;
        self.yaw_total = p.yaw;
        self.covariance = self.config.initial_covariance;
        self.heading = (T::one(), T::zero());
        self.heading_age = HEADING_REFRESH_STEPS;
        self.window.clear();
    }
}
