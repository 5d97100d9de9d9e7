//! The estimator: sensors, time ordering, lagged-data smoothing, control and output around a
//! [`Filter`] (robot_localization's `RosFilter`, without ROS).

use std::collections::VecDeque;

use crate::config::{EstimatorConfig, LateMeasurements};
use crate::control::{ControlAcceleration, VelocityCommand};
use crate::ekf::Ekf;
use crate::error::{Error, Result};
use crate::filter::{Correction, Filter, Outcome};
use crate::frames::{self, Frames};
use crate::health::{Health, Monitor, SensorHealth};
use crate::measurement::Measurement;
use crate::output::Estimate;
use crate::sensor::{Context, Input, Prepared, Sensor};
use crate::state::{
    ANGULAR_VELOCITY, ORIENTATION, POSITION, StateMask, StateMatrix, StateVector, wrap_state_angles,
};
use nalgebra::{Isometry3, Matrix6, Vector3};

/// Handle of a configured sensor (see [`Estimator::sensor_id`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SensorId(usize);

/// What happened to one part (pose, twist or acceleration) of a message.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum PartResult {
    /// The part reached the filter.
    Processed(Correction),
    /// The message marked it absent (IMU covariance `(0, 0)` = −1) and it was ignored.
    Absent,
    /// The filter refused it; the estimate is as it was before this part.
    Failed(Error),
}

/// What [`Estimator::process`] did with one message.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Report {
    /// Pose part (position/orientation), if the sensor has one configured.
    pub pose: Option<PartResult>,
    /// Twist part (velocities; also a differential pose).
    pub twist: Option<PartResult>,
    /// Linear-acceleration part.
    pub acceleration: Option<PartResult>,
    /// Saved measurements replayed after rolling back for this (late) message.
    pub replayed: usize,
    /// The clock was re-anchored before this message: the gap (s, negative for a jump back) that
    /// [`crate::TimeGuard::confirmations`] agreeing messages proved real.
    pub clock_jump: Option<f64>,
}

impl Report {
    /// The parts that reached the filter.
    pub fn corrections(&self) -> impl Iterator<Item = &Correction> {
        [&self.pose, &self.twist, &self.acceleration]
            .into_iter()
            .filter_map(|p| match p {
                Some(PartResult::Processed(c)) => Some(c),
                _ => None,
            })
    }

    /// Number of parts fused into the state (or initialising it).
    pub fn fused(&self) -> usize {
        self.corrections()
            .filter(|c| matches!(c.outcome, Outcome::Fused { .. } | Outcome::Initialised))
            .count()
    }
}

/// Filter state saved for roll-back.
#[derive(Debug, Clone, Copy)]
struct Snapshot {
    state: StateVector,
    covariance: StateMatrix,
    time: Option<f64>,
    initialized: bool,
}

/// Refused stamps that agree with each other (a time-base jump being confirmed).
#[derive(Debug, Clone, Copy)]
struct PendingJump {
    first: f64,
    last: f64,
    count: usize,
}

/// A processed measurement and the filter state after it.
#[derive(Debug, Clone, Copy)]
struct Entry {
    measurement: Measurement,
    command: Option<VelocityCommand>,
    after: Snapshot,
}

/// The fusion engine: give it sensor messages, read the estimate.
///
/// Measurements are processed in timestamp order: each one predicts the filter from the last
/// update to its stamp, then corrects. A message older than the last update is refused or, with
/// [`LateMeasurements::Smooth`], fused by rolling back and replaying the saved history.
#[derive(Debug, Clone)]
pub struct Estimator<F: Filter = Ekf> {
    filter: F,
    config: EstimatorConfig,
    sensors: Vec<Sensor>,
    initialized: bool,
    time: Option<f64>,
    command: Option<VelocityCommand>,
    control_disabled: [bool; 6],
    history: VecDeque<Entry>,
    history_capacity: usize,
    /// State before the oldest history entry.
    history_base: Snapshot,
    /// The time-jump limit in force (s).
    max_jump: f64,
    pending_jump: Option<PendingJump>,
    /// One innovation monitor per sensor, in sensor order.
    monitors: Vec<Monitor>,
    /// Stamp of the first fused part whose innovation was absurd (`d²/m` above
    /// [`crate::HealthConfig::diverged_nis`]): the estimate is `Diverged` until a reset.
    absurd_fused: Option<f64>,
}

impl Estimator<Ekf> {
    /// An EKF estimator. Validates the configuration and resolves every sensor's transforms.
    ///
    /// # Errors
    /// [`Error::Config`] naming the bad parameter, [`Error::MissingTransform`] for a sensor frame
    /// with no static transform.
    pub fn new(config: EstimatorConfig) -> Result<Self> {
        let ekf = Ekf::new(
            StateVector::zeros(),
            config.initial_covariance,
            config.process_noise,
        );
        Self::with_filter(config, ekf)
    }
}

impl<F: Filter> Estimator<F> {
    /// An estimator around any [`Filter`] (its estimate is reset to zero and the configured
    /// initial covariance).
    ///
    /// # Errors
    /// As [`Estimator::new`].
    pub fn with_filter(config: EstimatorConfig, mut filter: F) -> Result<Self> {
        config.validate()?;
        let mut sensors = Vec::with_capacity(config.sensors.len());
        for s in &config.sensors {
            let base = &config.frames.base_link;
            let mount = match &s.frame {
                Some(frame) => frames::lookup(&config.transforms, base, frame)?,
                None => nalgebra::Isometry3::identity(),
            };
            let reference = match &s.reference_frame {
                Some(frame) => frames::lookup(&config.transforms, &config.frames.world, frame)?,
                None => nalgebra::Isometry3::identity(),
            };
            sensors.push(Sensor::new(s.clone(), mount, reference));
        }
        let mut control_disabled = [false; 6];
        for s in &sensors {
            for (k, on) in s.measured_acceleration_axes().into_iter().enumerate() {
                control_disabled[k] |= on;
            }
        }
        let capacity = match config.late_measurements {
            LateMeasurements::Smooth { capacity, .. } => capacity,
            LateMeasurements::Reject => 0,
        };
        filter.set_estimate(StateVector::zeros(), config.initial_covariance);
        let base = Snapshot {
            state: StateVector::zeros(),
            covariance: config.initial_covariance,
            time: None,
            initialized: false,
        };
        Ok(Self {
            filter,
            sensors,
            initialized: false,
            time: None,
            command: None,
            control_disabled,
            history: VecDeque::with_capacity(capacity),
            history_capacity: capacity,
            history_base: base,
            max_jump: config.max_time_jump(),
            pending_jump: None,
            monitors: config
                .sensors
                .iter()
                .map(|s| {
                    // A differential pose becomes a twist: only an absolute pose checks the pose.
                    let pose = !s.differential
                        && !s.flags.only_blocks(&[POSITION, ORIENTATION]).is_empty();
                    Monitor::new(config.health.window, pose)
                })
                .collect(),
            absurd_fused: None,
            config,
        })
    }

    /// Back to the state before the first measurement: estimate, history, command and each
    /// sensor's memory (relative origin, previous differential pose) are cleared; the
    /// configuration is kept. A way out after a run of refused steps.
    pub fn reset(&mut self) {
        self.filter
            .set_estimate(StateVector::zeros(), self.config.initial_covariance);
        self.initialized = false;
        self.time = None;
        self.command = None;
        self.history.clear();
        self.history_base = Snapshot {
            state: StateVector::zeros(),
            covariance: self.config.initial_covariance,
            time: None,
            initialized: false,
        };
        for s in &mut self.sensors {
            s.relative_origin = None;
            s.previous = None;
            s.last_stamp = None;
        }
        self.pending_jump = None;
        self.monitors.iter_mut().for_each(Monitor::clear);
        self.absurd_fused = None;
    }

    /// Restarts the filter at a known pose — the way back after [`Health::Diverged`], or to
    /// place the robot on a map (robot_localization's `set_pose` service).
    ///
    /// The state becomes `pose` (position and roll, pitch, yaw of `base_link` in the world
    /// frame) at time `stamp`, with velocities and accelerations zero; the covariance is the
    /// configured initial covariance with its pose block replaced by `covariance` (x y z roll
    /// pitch yaw). History, pending time jumps, the innovation monitors and each differential
    /// sensor's previous pose are cleared; relative sensors keep their origin.
    ///
    /// # Errors
    /// [`Error::NonFiniteTime`] for a bad stamp, [`Error::Config`] (key `set_pose`) for a
    /// non-finite pose or a covariance that is not symmetric positive semi-definite. The estimator
    /// is then unchanged.
    pub fn reset_to_pose(
        &mut self,
        stamp: f64,
        pose: &Isometry3<f64>,
        covariance: &Matrix6<f64>,
    ) -> Result<()> {
        if !stamp.is_finite() {
            return Err(Error::NonFiniteTime { value: stamp });
        }
        let bad = |reason: String| Error::Config {
            key: "set_pose".into(),
            reason,
        };
        let t = pose.translation.vector;
        let q = pose.rotation.coords;
        if t.iter().chain(q.iter()).any(|v| !v.is_finite()) {
            return Err(bad(format!("pose {t:?} {q:?} is not finite")));
        }
        let mut p = self.config.initial_covariance;
        for r in 0..6 {
            for c in 0..6 {
                p[(POSITION + r, POSITION + c)] = covariance[(r, c)];
            }
        }
        if covariance.iter().any(|v| !v.is_finite())
            || (covariance - covariance.transpose()).abs().max()
                > 1e-9 * covariance.abs().max().max(1e-300)
            || !crate::linalg::is_positive_semidefinite(&p, 15)
        {
            return Err(bad(
                "covariance is not finite, symmetric and positive semi-definite".into(),
            ));
        }
        let mut x = StateVector::zeros();
        x.fixed_rows_mut::<3>(POSITION).copy_from(&t);
        let (roll, pitch, yaw) = pose.rotation.euler_angles();
        x.fixed_rows_mut::<3>(ORIENTATION)
            .copy_from(&Vector3::new(roll, pitch, yaw));
        self.filter.set_estimate(x, p);
        self.initialized = true;
        self.time = Some(stamp);
        self.history.clear();
        self.history_base = self.snapshot();
        self.pending_jump = None;
        self.monitors.iter_mut().for_each(Monitor::clear);
        self.absurd_fused = None;
        for s in &mut self.sensors {
            s.previous = None;
        }
        Ok(())
    }

    /// Stamp of the first fused part with an absurd innovation since the last reset (see
    /// [`Estimator::health`]).
    pub fn absurd_innovation_at(&self) -> Option<f64> {
        self.absurd_fused
    }

    /// The innovation monitor's view of sensor `id` (see [`crate::health`]).
    pub fn sensor_health(&self, id: SensorId) -> Option<SensorHealth> {
        self.monitors
            .get(id.0)
            .map(|m| m.judge(&self.config.health))
    }

    /// Whether the estimate can be trusted, from its sensors' innovation monitors (see
    /// [`crate::health`]). Once a part with an absurd innovation (`d²/m` above
    /// [`crate::HealthConfig::diverged_nis`]) has been fused — possible only where no gate is
    /// set — the estimate stays `Diverged` until [`Estimator::reset`] or
    /// [`Estimator::reset_to_pose`]: the velocity recovers at the next messages, but the position
    /// it was integrated into does not.
    pub fn health(&self) -> Health {
        if self.absurd_fused.is_some() {
            return Health::Diverged;
        }
        crate::health::overall(
            self.monitors.iter().map(|m| m.judge(&self.config.health)),
            &self.config.health,
        )
    }

    /// The id of the sensor named `name`.
    pub fn sensor_id(&self, name: &str) -> Option<SensorId> {
        self.sensors
            .iter()
            .position(|s| s.config.name == name)
            .map(SensorId)
    }

    /// The configuration in use.
    pub fn config(&self) -> &EstimatorConfig {
        &self.config
    }

    /// Frame names (world frame `odom` or `map`).
    pub fn frames(&self) -> &Frames {
        &self.config.frames
    }

    /// The filter.
    pub fn filter(&self) -> &F {
        &self.filter
    }

    /// Whether the first measurement has arrived.
    pub fn is_initialized(&self) -> bool {
        self.initialized
    }

    /// Time of the last update (s), `None` before the first measurement.
    pub fn time(&self) -> Option<f64> {
        self.time
    }

    /// The current estimate, `None` before initialisation.
    pub fn estimate(&self) -> Option<Estimate> {
        let stamp = self.time?;
        self.initialized.then(|| Estimate {
            stamp,
            state: *self.filter.state(),
            covariance: *self.filter.covariance(),
            health: self.health(),
        })
    }

    /// Sets the latest velocity command (used only when the control input is configured).
    ///
    /// # Errors
    /// [`Error::NonFiniteTime`] for a bad stamp, [`Error::Config`] for a non-finite velocity.
    pub fn set_command(&mut self, command: VelocityCommand) -> Result<()> {
        if !command.stamp.is_finite() {
            return Err(Error::NonFiniteTime {
                value: command.stamp,
            });
        }
        if command.velocity.iter().any(|v| !v.is_finite()) {
            return Err(Error::Config {
                key: "cmd_vel".into(),
                reason: format!("velocity {:?} is not finite", command.velocity),
            });
        }
        self.command = Some(command);
        Ok(())
    }

    /// Processes one message of sensor `id` stamped `stamp` (s).
    ///
    /// The stamp is checked first ([`crate::TimeGuard`]): more than
    /// [`EstimatorConfig::max_time_jump`] ahead of or behind the filter's clock, the message is
    /// refused with [`Error::TimeJump`] before it touches anything (differential and relative
    /// memory included). When [`crate::TimeGuard::confirmations`] such refusals in a row agree
    /// with each other (each within the limit of the previous one), the jump is real: the clock
    /// is re-anchored at the first of their stamps (taken as the old clock's last time in the new
    /// base) — state kept, covariance grown by the process noise of one limit-long step
    /// (`P += Q · limit`), history and differential memory cleared — and the confirming message
    /// is fused, predicted from that anchor ([`Report::clock_jump`]). The refused messages before
    /// it are lost.
    ///
    /// Each part is then checked against the sensor's [`crate::Plausibility`] limits and
    /// refused ([`Error::Implausible`] in its [`PartResult::Failed`]) when beyond them.
    ///
    /// # Errors
    /// Message-level problems: [`Error::NonFiniteTime`], [`Error::TimeJump`], [`Error::Sensor`]
    /// (unknown id, wrong input type), [`Error::OutOfOrder`] (late message without smoothing),
    /// [`Error::DifferentialNotNewer`]. Problems of one part are in its [`PartResult::Failed`].
    /// On error the estimator is unchanged, except for the sensor's innovation monitor and the
    /// count of agreeing time-jump refusals.
    pub fn process(&mut self, id: SensorId, stamp: f64, input: &Input) -> Result<Report> {
        let result = self.process_inner(id, stamp, input);
        let absurd_limit = self.config.health.diverged_nis;
        let mut absurd = false;
        if let Some(m) = self.monitors.get_mut(id.0) {
            match &result {
                Ok(report) => {
                    let parts = [&report.pose, &report.twist, &report.acceleration];
                    for (k, part) in parts.into_iter().enumerate() {
                        let pose = k == 0;
                        match part {
                            Some(PartResult::Processed(c)) => match c.outcome {
                                Outcome::Fused {
                                    mahalanobis_squared,
                                } => {
                                    let dof = c.fused.count();
                                    m.fused(mahalanobis_squared, dof, pose);
                                    // NaN (no gate, overflowing distance) counts as absurd.
                                    absurd |= mahalanobis_squared.is_nan()
                                        || mahalanobis_squared > absurd_limit * dof as f64;
                                }
                                Outcome::Gated { .. } => m.rejected(pose),
                                Outcome::Empty | Outcome::Initialised => {}
                            },
                            Some(PartResult::Failed(_)) => m.rejected(pose),
                            Some(PartResult::Absent) | None => {}
                        }
                    }
                }
                Err(_) => m.rejected_message(),
            }
        }
        if absurd && self.absurd_fused.is_none() {
            self.absurd_fused = Some(stamp);
        }
        result
    }

    fn process_inner(&mut self, id: SensorId, stamp: f64, input: &Input) -> Result<Report> {
        if !stamp.is_finite() {
            return Err(Error::NonFiniteTime { value: stamp });
        }
        if id.0 >= self.sensors.len() {
            return Err(Error::Sensor {
                sensor: format!("#{}", id.0),
                reason: "no such sensor in this estimator".into(),
            });
        }
        let clock_jump = self.check_time(stamp)?;
        if let (Some(t), LateMeasurements::Reject) = (self.time, self.config.late_measurements)
            && stamp < t
        {
            return Err(Error::OutOfOrder {
                stamp,
                filter_time: t,
            });
        }
        let ctx = Context {
            angular_velocity: Vector3::from(self.filter.state().fixed_rows::<3>(ANGULAR_VELOCITY)),
            gravity: self.config.gravity,
            two_d_mode: self.config.two_d_mode,
        };
        let sensor = self.sensors.get_mut(id.0).ok_or_else(|| Error::Sensor {
            sensor: format!("#{}", id.0),
            reason: "no such sensor in this estimator".into(),
        })?;
        let mut prepared = Prepared::default();
        sensor.prepare_into(stamp, input, &ctx, &mut prepared)?;
        let limits = sensor.config.plausibility;
        let mut report = Report {
            clock_jump,
            ..Report::default()
        };
        // Together when they can be, else one by one, each checked against the limits first.
        let fused = match self.fuse_together(id, &limits, stamp, &prepared) {
            Some(together) => together,
            None => {
                let mut one_by_one = [None, None, None];
                for (slot, part) in one_by_one.iter_mut().zip(&prepared.parts) {
                    *slot = part.as_ref().map(|m| {
                        self.check_plausible(id, &limits, m)
                            .and_then(|()| self.fuse(m, &mut report.replayed))
                    });
                }
                one_by_one
            }
        };
        let mut results: [Option<PartResult>; 3] = [None, None, None];
        for (k, result) in fused.into_iter().enumerate() {
            results[k] = match result {
                Some(Ok(c)) => Some(PartResult::Processed(c)),
                Some(Err(e)) => Some(PartResult::Failed(e)),
                None if prepared.absent[k] => Some(PartResult::Absent),
                None => None,
            };
        }
        let [pose, twist, acceleration] = results;
        report.pose = pose;
        report.twist = twist;
        report.acceleration = acceleration;
        Ok(report)
    }

    /// Processes a measurement already in state space (no sensor preparation).
    ///
    /// # Errors
    /// As the parts of [`Estimator::process`], plus [`Error::NonFiniteTime`].
    pub fn process_measurement(&mut self, measurement: &Measurement) -> Result<Correction> {
        if !measurement.stamp.is_finite() {
            return Err(Error::NonFiniteTime {
                value: measurement.stamp,
            });
        }
        self.check_time(measurement.stamp)?;
        let mut replayed = 0;
        self.fuse(measurement, &mut replayed)
    }

    /// The time guard (see [`Estimator::process`]): `Ok(Some(gap))` when this stamp confirmed a
    /// jump and the clock was re-anchored.
    fn check_time(&mut self, stamp: f64) -> Result<Option<f64>> {
        let (Some(t), true) = (self.time, self.initialized) else {
            return Ok(None);
        };
        let gap = stamp - t;
        if gap.abs() <= self.max_jump {
            self.pending_jump = None;
            return Ok(None);
        }
        let (first, count) = match self.pending_jump {
            Some(p) if (stamp - p.last).abs() <= self.max_jump => (p.first, p.count + 1),
            _ => (stamp, 1),
        };
        if count < self.config.time_guard.confirmations {
            self.pending_jump = Some(PendingJump {
                first,
                last: stamp,
                count,
            });
            return Err(Error::TimeJump {
                stamp,
                filter_time: t,
                limit: self.max_jump,
            });
        }
        // Confirmed: the first agreeing stamp is taken as the old clock's time in the new base;
        // the state is kept and the covariance grown as one limit-long step would. This message
        // is then predicted from there as usual.
        self.pending_jump = None;
        let x = *self.filter.state();
        let q = self.config.process_noise.at(&x);
        let p = self.filter.covariance() + q * self.max_jump;
        self.filter.set_estimate(x, p);
        let anchor = if first <= stamp { first } else { stamp };
        self.time = Some(anchor);
        self.history.clear();
        self.history_base = self.snapshot();
        for s in &mut self.sensors {
            s.previous = None;
        }
        Ok(Some(anchor - t))
    }

    /// A part beyond the sensor's physical limits.
    fn check_plausible(
        &self,
        id: SensorId,
        limits: &crate::sensor::Plausibility,
        m: &Measurement,
    ) -> Result<()> {
        if limits.is_none() {
            return Ok(());
        }
        let position = self
            .initialized
            .then(|| Vector3::from(self.filter.state().fixed_rows::<3>(POSITION)));
        limits.check(&self.sensors[id.0].config.name, m, position.as_ref())
    }

    /// The estimate predicted to time `t` without changing the estimator (`t` before the last
    /// update returns the current estimate).
    ///
    /// # Errors
    /// [`Error::NonFiniteTime`]; [`Error::Sensor`] before initialisation; [`Error::TimeJump`]
    /// when `t` is more than [`EstimatorConfig::max_time_jump`] ahead; a refused prediction.
    pub fn predict_to(&self, t: f64) -> Result<Estimate>
    where
        F: Clone,
    {
        if !t.is_finite() {
            return Err(Error::NonFiniteTime { value: t });
        }
        let (Some(now), true) = (self.time, self.initialized) else {
            return Err(Error::Sensor {
                sensor: "estimator".into(),
                reason: "not initialised: no measurement yet".into(),
            });
        };
        if t - now > self.max_jump {
            return Err(Error::TimeJump {
                stamp: t,
                filter_time: now,
                limit: self.max_jump,
            });
        }
        let mut f = self.filter.clone();
        if t > now {
            let control = self.control_acceleration(self.command.as_ref(), t);
            f.predict(t - now, &control)?;
        }
        Ok(Estimate {
            stamp: t.max(now),
            state: *f.state(),
            covariance: *f.covariance(),
            health: self.health(),
        })
    }

    /// Periodic update at time `now`: when no measurement came for `sensor_timeout`, predicts
    /// the filter to `now` (robot_localization's behaviour). Returns whether it predicted.
    ///
    /// # Errors
    /// [`Error::NonFiniteTime`], [`Error::TimeJump`] when `now` is more than
    /// [`EstimatorConfig::max_time_jump`] ahead of the last update, or a refused prediction
    /// (estimator unchanged).
    pub fn advance_to(&mut self, now: f64) -> Result<bool> {
        if !now.is_finite() {
            return Err(Error::NonFiniteTime { value: now });
        }
        let (Some(t), true) = (self.time, self.initialized) else {
            return Ok(false);
        };
        if now - t < self.config.sensor_timeout || now <= t {
            return Ok(false);
        }
        if now - t > self.max_jump {
            return Err(Error::TimeJump {
                stamp: now,
                filter_time: t,
                limit: self.max_jump,
            });
        }
        let control = self.control_acceleration(self.command.as_ref(), now);
        self.filter.predict(now - t, &control)?;
        self.time = Some(now);
        Ok(true)
    }

    /// Names of the sensors that have not sent a message within `sensor_timeout` of `now`
    /// (including those that never did).
    pub fn timed_out_sensors(&self, now: f64) -> impl Iterator<Item = &str> {
        let timeout = self.config.sensor_timeout;
        self.sensors
            .iter()
            .filter(move |s| s.last_stamp.is_none_or(|t| now - t >= timeout))
            .map(|s| s.config.name.as_str())
    }

    fn control_acceleration(
        &self,
        command: Option<&VelocityCommand>,
        now: f64,
    ) -> ControlAcceleration {
        match &self.config.control {
            Some(c) => c.acceleration(self.filter.state(), command, now, self.control_disabled),
            None => ControlAcceleration::NONE,
        }
    }

    fn snapshot(&self) -> Snapshot {
        Snapshot {
            state: *self.filter.state(),
            covariance: *self.filter.covariance(),
            time: self.time,
            initialized: self.initialized,
        }
    }

    fn restore(&mut self, s: &Snapshot) {
        self.filter.set_estimate(s.state, s.covariance);
        self.time = s.time;
        self.initialized = s.initialized;
    }

    /// Fuses the parts of one message with one prediction and [`Filter::correct_parts`], which
    /// gives what fusing them one by one through [`Estimator::fuse`] gives: the filter is
    /// initialised, the message is not late, it has two parts or more and every part is within
    /// the sensor's plausibility limits (a part's check cannot then depend on the parts before
    /// it). `None`, with the estimator unchanged, otherwise or when the prediction fails: the
    /// parts then go one by one.
    fn fuse_together(
        &mut self,
        id: SensorId,
        limits: &crate::sensor::Plausibility,
        stamp: f64,
        prepared: &Prepared,
    ) -> Option<[Option<Result<Correction>>; 3]> {
        let parts = prepared.parts.each_ref().map(Option::as_ref);
        let t = self.time?;
        if !self.initialized || stamp < t || parts.iter().flatten().count() < 2 {
            return None;
        }
        if parts
            .iter()
            .flatten()
            .any(|m| self.check_plausible(id, limits, m).is_err())
        {
            return None;
        }
        let command = self.command;
        // As `apply`: a prediction undone when every part fails.
        let before = if stamp > t {
            let before = self.snapshot();
            let control = self.control_acceleration(command.as_ref(), stamp);
            self.filter.predict(stamp - t, &control).ok()?;
            Some(before)
        } else {
            None
        };
        let results = self.filter.correct_parts(parts);
        if !results.iter().flatten().any(Result::is_ok) {
            if let Some(b) = before {
                self.restore(&b);
            }
            return Some(results);
        }
        self.time = Some(stamp);
        if let LateMeasurements::Smooth { .. } = self.config.late_measurements {
            // Every part gets the state after all of them: only the last of a stamp's entries is
            // ever rolled back to (a late message goes after every entry of its stamp or older).
            let after = self.snapshot();
            for (part, result) in parts.iter().zip(&results) {
                if let (Some(m), Some(Ok(_))) = (part, result) {
                    self.record(m, command, after, None);
                }
            }
        }
        Some(results)
    }

    /// Fuses one measurement in time order (rolling back when it is late and smoothing is on).
    fn fuse(&mut self, m: &Measurement, replayed: &mut usize) -> Result<Correction> {
        let late = self.time.is_some_and(|t| m.stamp < t);
        match (late, self.config.late_measurements) {
            (true, LateMeasurements::Reject) => Err(Error::OutOfOrder {
                stamp: m.stamp,
                filter_time: self.time.unwrap_or(m.stamp),
            }),
            (true, LateMeasurements::Smooth { .. }) => self.fuse_late(m, replayed),
            (false, _) => {
                let command = self.command;
                let c = self.apply(m, command)?;
                if let LateMeasurements::Smooth { .. } = self.config.late_measurements {
                    self.record(m, command, self.snapshot(), None);
                }
                Ok(c)
            }
        }
    }

    /// Roll back to the newest saved state not after `m`, fuse `m`, replay what follows.
    fn fuse_late(&mut self, m: &Measurement, replayed: &mut usize) -> Result<Correction> {
        if self.history.len() >= self.history_capacity {
            self.drop_oldest();
        }
        let split = self
            .history
            .iter()
            .rposition(|e| e.measurement.stamp <= m.stamp)
            .map_or(0, |j| j + 1);
        let restore_to = if split == 0 {
            let base = self.history_base;
            if let Some(oldest) = base.time.filter(|&t| t > m.stamp) {
                return Err(Error::OlderThanHistory {
                    stamp: m.stamp,
                    oldest,
                });
            }
            base
        } else {
            self.history[split - 1].after
        };
        let current = self.snapshot();
        self.restore(&restore_to);
        let command = self.command;
        let correction = match self.apply(m, command) {
            Ok(c) => c,
            Err(e) => {
                self.restore(&current);
                return Err(e);
            }
        };
        self.record(m, command, self.snapshot(), Some(split));
        for k in (split + 1)..self.history.len() {
            let entry = self.history[k];
            // A measurement that was fused before is fused again; one that failed fails again
            // and leaves the state as it was, as the first time.
            let _ = self.apply(&entry.measurement, entry.command);
            self.history[k].after = self.snapshot();
            *replayed += 1;
        }
        self.trim();
        Ok(correction)
    }

    fn record(
        &mut self,
        m: &Measurement,
        command: Option<VelocityCommand>,
        after: Snapshot,
        at: Option<usize>,
    ) {
        if let LateMeasurements::Smooth { .. } = self.config.late_measurements {
            if at.is_none() && self.history.len() >= self.history_capacity {
                self.drop_oldest();
            }
            let entry = Entry {
                measurement: *m,
                command,
                after,
            };
            match at {
                Some(i) => self.history.insert(i, entry),
                None => self.history.push_back(entry),
            }
            if at.is_none() {
                self.trim();
            }
        }
    }

    fn drop_oldest(&mut self) {
        if let Some(e) = self.history.pop_front() {
            self.history_base = e.after;
        }
    }

    /// Drops history older than `history_length` before the last update.
    fn trim(&mut self) {
        let (LateMeasurements::Smooth { history_length, .. }, Some(t)) =
            (self.config.late_measurements, self.time)
        else {
            return;
        };
        while self
            .history
            .front()
            .is_some_and(|e| e.measurement.stamp < t - history_length)
            && self.history.len() > 1
        {
            self.drop_oldest();
        }
    }

    /// Predict to the measurement's stamp, then correct (or initialise). On error the filter is
    /// exactly as before.
    fn apply(&mut self, m: &Measurement, command: Option<VelocityCommand>) -> Result<Correction> {
        if !self.initialized {
            match self.config.initial_state {
                Some(x0) => {
                    self.filter.set_estimate(x0, self.config.initial_covariance);
                    self.initialized = true;
                    self.time = Some(m.stamp);
                }
                None => return self.initialise(m),
            }
        }
        let t = self.time.unwrap_or(m.stamp);
        let dt = m.stamp - t;
        // A failed correction leaves the filter as it was; only a prediction needs undoing.
        let before = if dt > 0.0 {
            let before = self.snapshot();
            let control = self.control_acceleration(command.as_ref(), m.stamp);
            self.filter.predict(dt, &control)?;
            Some(before)
        } else {
            None
        };
        match self.filter.correct(m) {
            Ok(c) => {
                self.time = Some(t.max(m.stamp));
                Ok(c)
            }
            Err(e) => {
                if let Some(b) = before {
                    self.restore(&b);
                }
                Err(e)
            }
        }
    }

    /// First measurement: copy the measured values and their covariance block. Values or
    /// variances beyond any physical value are refused as a step's would be
    /// ([`Error::AbsurdResult`], step `"initialisation"`), and the estimator stays uninitialised.
    fn initialise(&mut self, m: &Measurement) -> Result<Correction> {
        let s = m.sanitize();
        let mut report = Correction {
            outcome: Outcome::Empty,
            fused: StateMask::NONE,
            dropped_non_finite: s.dropped_non_finite,
            floored_variance: s.floored_variance,
            covariance_repaired: s.covariance_repaired,
        };
        let idx = s.selection.indices();
        if idx.is_empty() {
            return Ok(report);
        }
        let mut x = *self.filter.state();
        let mut p = *self.filter.covariance();
        for (a, &i) in idx.iter().enumerate() {
            x[i] = s.values[a];
            for (b, &j) in idx.iter().enumerate() {
                p[(i, j)] = s.covariance[(a, b)];
            }
        }
        wrap_state_angles(&mut x);
        crate::ekf::check_sane("initialisation", &x, &p)?;
        self.filter.set_estimate(x, p);
        self.initialized = true;
        self.time = Some(m.stamp);
        report.fused = s.selection.mask();
        report.outcome = Outcome::Initialised;
        Ok(report)
    }
}
