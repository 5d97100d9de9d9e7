//! The simulated vehicle: kinematic bicycle with actuator dynamics, encoders and an IMU.

use std::collections::VecDeque;
use std::f64::consts::PI;
use std::time::Duration;

use crate::clock::to_duration;
use nalgebra::Vector3;

use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;

use super::imu::{G, ImuErrors, ImuNoise};
use crate::command::{CommandError, CommandLimiter, CommandLimits, DriveCommand};
use crate::driver::ActuatorSetpoints;
use crate::hardware::{Actuators, EncoderSample, Imu, ImuReading, WheelEncoders};
use crate::{ErrorKind, HalError};

/// Physical parameters. Defaults are this vehicle's numbers (NOTES); the wheelbase, actuator
/// time constants and brake deceleration are not given by the paper and are assumptions.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct VehicleParams {
    /// Wheelbase L, m (not given: 1.0).
    pub wheelbase: f64,
    /// Rear track (distance between the rear wheels), m.
    pub track: f64,
    /// Rear wheel radius, m.
    pub wheel_radius: f64,
    /// Encoder counts per wheel revolution.
    pub counts_per_rev: f64,
    /// Time constant τ of the speed controller's first-order lag, s: `v̇ = (v_cmd − v)/τ`.
    pub speed_time_constant: f64,
    /// Steering-angle limit of the EPS, rad.
    pub max_steering_angle: f64,
    /// Steering-rate limit of the EPS, rad/s.
    pub max_steering_rate: f64,
    /// Deceleration at full brake, m/s².
    pub brake_deceleration: f64,
    /// Time constant of the brake actuator, s.
    pub brake_time_constant: f64,
    /// Rolling-resistance deceleration when the motor is disabled, m/s² (0 by default).
    pub rolling_deceleration: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            wheelbase: 1.0,
            track: 0.975,
            wheel_radius: 0.27,
            counts_per_rev: 100.0,
            speed_time_constant: 0.5,
            max_steering_angle: 0.6,
            max_steering_rate: 0.42,
            brake_deceleration: 3.0,
            brake_time_constant: 0.1,
            rolling_deceleration: 0.0,
        }
    }
}

/// Encoder imperfections: `θ̇_wheel = (1 + slip) · v_wheel / r`, plus a random walk of the
/// wheel's travelled distance with standard deviation `distance_noise · √|Δs|`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct EncoderErrors {
    /// Fractional slip of the left wheel (0.02 = the wheel turns 2 % more than it travels).
    pub slip_left: f64,
    /// Fractional slip of the right wheel.
    pub slip_right: f64,
    /// Distance noise, m/√m.
    pub distance_noise: f64,
}

/// Simulation settings.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct SimulatedVehicleConfig {
    /// Seed of every random stream; the same seed gives the same run, bit for bit.
    pub seed: u64,
    /// Encoder imperfections.
    pub encoder: EncoderErrors,
    /// IMU noise (Ellipse2-N by default).
    pub imu: ImuNoise,
    /// IMU sample rate, Hz (100).
    pub imu_rate: f64,
    /// Largest integration sub-step, s (1 ms).
    pub max_substep: f64,
    /// Limits applied to commands given through [`Actuators`].
    pub limits: CommandLimits,
}

impl Default for SimulatedVehicleConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            encoder: EncoderErrors::default(),
            imu: ImuNoise::default(),
            imu_rate: 100.0,
            max_substep: 1e-3,
            limits: CommandLimits::default(),
        }
    }
}

/// The true state of the simulated vehicle (REP-105: x, y in the start frame, yaw from x).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VehicleState {
    /// Simulated time since start, s.
    pub stamp: f64,
    /// Rear-axle position x, m.
    pub x: f64,
    /// Rear-axle position y, m.
    pub y: f64,
    /// Heading ψ, rad (unwrapped).
    pub yaw: f64,
    /// Speed of the rear axle, m/s.
    pub speed: f64,
    /// Steering angle δ, rad.
    pub steering_angle: f64,
    /// Brake position, 0..1.
    pub brake: f64,
    /// Yaw rate ψ̇ = v tan δ / L, rad/s.
    pub yaw_rate: f64,
    /// Longitudinal acceleration, m/s².
    pub acceleration: f64,
}

/// Errors of the simulated vehicle.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SimulatedVehicleError {
    /// A parameter is invalid.
    #[error("invalid simulation parameter {name}: {reason}")]
    InvalidParameter {
        /// The parameter.
        name: &'static str,
        /// Why.
        reason: &'static str,
    },
    /// A time step is not finite, negative or zero.
    #[error("invalid time step {0:?} s")]
    InvalidStep(f64),
    /// A command is invalid.
    #[error(transparent)]
    Command(#[from] CommandError),
    /// The emergency stop is latched.
    #[error("emergency stop latched")]
    EmergencyStopLatched,
    /// A drive command while not engaged.
    #[error("not engaged")]
    NotEngaged,
}

impl HalError for SimulatedVehicleError {
    fn kind(&self) -> ErrorKind {
        match self {
            SimulatedVehicleError::InvalidParameter { .. } => ErrorKind::Config,
            SimulatedVehicleError::InvalidStep(_) => ErrorKind::OutOfRange,
            SimulatedVehicleError::Command(e) => e.kind(),
            SimulatedVehicleError::EmergencyStopLatched => ErrorKind::EmergencyStop,
            SimulatedVehicleError::NotEngaged => ErrorKind::InvalidState,
        }
    }
}

const IMU_QUEUE: usize = 256;

/// A seeded, deterministic simulated vehicle.
///
/// * Kinematics (rear axle): `ẋ = v cos ψ`, `ẏ = v sin ψ`, `ψ̇ = v tan δ / L`, integrated per
///   sub-step along the exact constant-curvature arc.
/// * Speed: first-order lag to the set-point while the drive is enabled, minus the brake's
///   deceleration `b · a_brake`; braking never reverses the vehicle.
/// * Steering: moves toward the set-point at no more than the steering-rate limit.
/// * Rear encoders: wheel travel `Δs (1 ∓ κ t / 2)` → wheel angle → `floor` to counts.
/// * IMU at the rear axle: `ω = (0, 0, ψ̇)`, `f = (v̇, v ψ̇, g)` plus [`ImuNoise`].
///
/// It is also a complete mock vehicle: it implements [`Actuators`], [`WheelEncoders`] and
/// [`Imu`] with ideal links (see the crate example).
pub struct SimulatedVehicle {
    params: VehicleParams,
    config: SimulatedVehicleConfig,
    state: VehicleState,
    setpoints: ActuatorSetpoints,
    wheel_angle: [f64; 2],
    imu: ImuErrors,
    imu_queue: VecDeque<ImuReading>,
    next_imu: Duration,
    imu_period: Duration,
    enc_rng: Xoshiro256PlusPlus,
    // Mock-vehicle behaviour behind `Actuators`.
    limiter: CommandLimiter,
    engaged: bool,
    estop: bool,
    last_read: Option<Duration>,
    /// Simulated time since start, in whole nanoseconds ([`VehicleState::stamp`] is this in s).
    time: Duration,
    reads: u8,
    // Fault injection.
    encoder_dropout: bool,
}

fn check(
    name: &'static str,
    value: f64,
    ok: bool,
    reason: &'static str,
) -> Result<(), SimulatedVehicleError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(SimulatedVehicleError::InvalidParameter { name, reason })
    }
}

fn validate_encoder(e: &EncoderErrors) -> Result<(), SimulatedVehicleError> {
    check(
        "encoder.slip_left",
        e.slip_left,
        e.slip_left > -1.0,
        "must be > -1",
    )?;
    check(
        "encoder.slip_right",
        e.slip_right,
        e.slip_right > -1.0,
        "must be > -1",
    )?;
    check(
        "encoder.distance_noise",
        e.distance_noise,
        e.distance_noise >= 0.0,
        "must be ≥ 0",
    )
}

impl SimulatedVehicle {
    /// A vehicle at rest at the origin, heading along x, brake applied.
    pub fn new(
        params: VehicleParams,
        config: SimulatedVehicleConfig,
    ) -> Result<Self, SimulatedVehicleError> {
        let p = &params;
        check("wheelbase", p.wheelbase, p.wheelbase > 0.0, "must be > 0")?;
        check("track", p.track, p.track > 0.0, "must be > 0")?;
        check(
            "wheel_radius",
            p.wheel_radius,
            p.wheel_radius > 0.0,
            "must be > 0",
        )?;
        check(
            "counts_per_rev",
            p.counts_per_rev,
            p.counts_per_rev > 0.0,
            "must be > 0",
        )?;
        check(
            "speed_time_constant",
            p.speed_time_constant,
            p.speed_time_constant > 0.0,
            "must be > 0",
        )?;
        check(
            "max_steering_angle",
            p.max_steering_angle,
            (0.0..PI / 2.0).contains(&p.max_steering_angle),
            "must be in [0, π/2)",
        )?;
        check(
            "max_steering_rate",
            p.max_steering_rate,
            p.max_steering_rate > 0.0,
            "must be > 0",
        )?;
        check(
            "brake_deceleration",
            p.brake_deceleration,
            p.brake_deceleration >= 0.0,
            "must be ≥ 0",
        )?;
        check(
            "brake_time_constant",
            p.brake_time_constant,
            p.brake_time_constant > 0.0,
            "must be > 0",
        )?;
        check(
            "rolling_deceleration",
            p.rolling_deceleration,
            p.rolling_deceleration >= 0.0,
            "must be ≥ 0",
        )?;
        validate_encoder(&config.encoder)?;
        check(
            "imu_rate",
            config.imu_rate,
            config.imu_rate > 0.0 && config.imu_rate <= 10_000.0,
            "must be in (0, 10000] Hz",
        )?;
        check(
            "max_substep",
            config.max_substep,
            config.max_substep > 0.0 && config.max_substep <= 0.1,
            "must be in (0, 0.1] s",
        )?;
        config
            .imu
            .validate()
            .map_err(|reason| SimulatedVehicleError::InvalidParameter {
                name: "imu",
                reason,
            })?;
        let limiter = CommandLimiter::new(config.limits)?;
        let imu_period = Duration::from_secs_f64(1.0 / config.imu_rate);
        // Independent streams: enabling encoder noise does not change the IMU's noise.
        let imu_rng = Xoshiro256PlusPlus::seed_from_u64(config.seed ^ 0x1A2B_3C4D_5E6F_7081);
        let enc_rng = Xoshiro256PlusPlus::seed_from_u64(config.seed ^ 0x0E0C_0DE5_0000_0001);
        Ok(Self {
            params,
            config,
            state: VehicleState {
                brake: 1.0,
                ..VehicleState::default()
            },
            setpoints: ActuatorSetpoints::safe(0.0),
            wheel_angle: [0.0; 2],
            imu: ImuErrors::new(config.imu, imu_period.as_secs_f64(), imu_rng),
            imu_queue: VecDeque::with_capacity(IMU_QUEUE),
            next_imu: imu_period,
            imu_period,
            enc_rng,
            limiter,
            engaged: false,
            estop: false,
            last_read: None,
            reads: 0,
            encoder_dropout: false,
            time: Duration::ZERO,
        })
    }

    /// The physical parameters.
    pub fn params(&self) -> &VehicleParams {
        &self.params
    }

    /// The true state.
    pub fn state(&self) -> VehicleState {
        self.state
    }

    /// Sets the actuator set-points directly (what the CAN devices receive).
    pub fn set_setpoints(&mut self, setpoints: ActuatorSetpoints) {
        let finite = |v: f64, default: f64| if v.is_finite() { v } else { default };
        self.setpoints = ActuatorSetpoints {
            speed: finite(setpoints.speed, 0.0),
            steering_angle: finite(setpoints.steering_angle, self.state.steering_angle),
            brake: finite(setpoints.brake, 1.0).clamp(0.0, 1.0),
            enable: setpoints.enable,
        };
    }

    /// The set-points in force.
    pub fn setpoints(&self) -> ActuatorSetpoints {
        self.setpoints
    }

    /// The quantised cumulative encoder counts `(left, right)`.
    pub fn encoder_counts(&self) -> (i64, i64) {
        let c = self.params.counts_per_rev / (2.0 * PI);
        let q = |a: f64| (a * c).floor().clamp(i64::MIN as f64, i64::MAX as f64) as i64;
        (q(self.wheel_angle[0]), q(self.wheel_angle[1]))
    }

    /// The current IMU biases (gyro rad/s, accelerometer m/s²), for tests of estimators: the
    /// Gauss–Markov bias plus the offset set by [`set_imu_bias_offset`](Self::set_imu_bias_offset).
    pub fn imu_biases(&self) -> (Vector3<f64>, Vector3<f64>) {
        let (g, a) = self.imu.biases();
        (g.into(), a.into())
    }

    /// Fault injection: replaces the encoder imperfections from now on (the counts already
    /// accumulated stay). With slip `s` on a wheel, the counted travel of every later sub-step is
    /// `(1 + s)` times the wheel's true travel. Rejected (and nothing changes) unless each slip is
    /// finite and `> −1` and the distance noise finite and `≥ 0`.
    pub fn set_encoder_errors(
        &mut self,
        errors: EncoderErrors,
    ) -> Result<(), SimulatedVehicleError> {
        validate_encoder(&errors)?;
        self.config.encoder = errors;
        Ok(())
    }

    /// The encoder imperfections in force.
    pub fn encoder_errors(&self) -> EncoderErrors {
        self.config.encoder
    }

    /// Fault injection: a step in the IMU's biases. From the next sample on, `gyro` (rad/s) and
    /// `accel` (m/s²) are added to every reading on top of the Gauss–Markov bias (which keeps
    /// drifting); a later call replaces the offset (zeros remove it). Rejected (and nothing
    /// changes) if a component is not finite.
    pub fn set_imu_bias_offset(
        &mut self,
        gyro: Vector3<f64>,
        accel: Vector3<f64>,
    ) -> Result<(), SimulatedVehicleError> {
        if !gyro.iter().chain(accel.iter()).all(|v| v.is_finite()) {
            return Err(SimulatedVehicleError::InvalidParameter {
                name: "imu_bias_offset",
                reason: "must be finite",
            });
        }
        self.imu.set_offset(gyro.into(), accel.into());
        Ok(())
    }

    /// The IMU bias offset in force (gyro rad/s, accelerometer m/s²).
    pub fn imu_bias_offset(&self) -> (Vector3<f64>, Vector3<f64>) {
        let (g, a) = self.imu.offset();
        (g.into(), a.into())
    }

    /// Fault injection: while `on`, the encoder board sends nothing —
    /// [`read_counts`](WheelEncoders::read_counts) returns `Ok(None)` — while the wheels keep
    /// turning and the board keeps counting, so the first sample after recovery jumps by the
    /// whole distance travelled meanwhile. [`encoder_counts`](Self::encoder_counts) (the board's
    /// own counters) is not affected.
    pub fn set_encoder_dropout(&mut self, on: bool) {
        self.encoder_dropout = on;
    }

    /// Whether the encoder dropout is on.
    pub fn encoder_dropout(&self) -> bool {
        self.encoder_dropout
    }

    /// Advances the simulation by `dt` seconds (sub-stepped at most
    /// [`SimulatedVehicleConfig::max_substep`]). Simulated time is kept in whole nanoseconds: `dt`
    /// is rounded to the nearest nanosecond, and a step that rounds to zero does nothing.
    ///
    /// ## Errors
    /// [`SimulatedVehicleError::InvalidStep`] unless `dt` is finite, > 0 and < 10⁹ s.
    pub fn step(&mut self, dt: f64) -> Result<(), SimulatedVehicleError> {
        if !(dt.is_finite() && dt > 0.0 && dt < 1e9) {
            return Err(SimulatedVehicleError::InvalidStep(dt));
        }
        let end = self
            .time
            .checked_add(to_duration(dt))
            .ok_or(SimulatedVehicleError::InvalidStep(dt))?;
        while self.time < end {
            let remaining = end - self.time;
            let h = remaining.min(Duration::from_secs_f64(self.config.max_substep));
            let h = h.min(
                self.next_imu
                    .saturating_sub(self.time)
                    .max(Duration::from_nanos(1)),
            );
            self.substep(h.as_secs_f64());
            self.time += h;
            self.state.stamp = self.time.as_secs_f64();
            if self.time >= self.next_imu {
                self.sample_imu();
                self.next_imu += self.imu_period;
            }
        }
        Ok(())
    }

    fn substep(&mut self, h: f64) {
        let p = self.params;
        let sp = self.setpoints;
        let s = &mut self.state;
        // Brake actuator: first-order lag.
        s.brake = sp.brake + (s.brake - sp.brake) * (-h / p.brake_time_constant).exp();
        // Steering: rate-limited toward the (angle-limited) set-point.
        let target = sp
            .steering_angle
            .clamp(-p.max_steering_angle, p.max_steering_angle);
        let delta0 = s.steering_angle;
        let step = p.max_steering_rate * h;
        s.steering_angle += (target - delta0).clamp(-step, step);
        // Speed: exact first-order response while enabled, then brake and rolling resistance.
        let v0 = s.speed;
        let mut v1 = if sp.enable {
            sp.speed + (v0 - sp.speed) * (-h / p.speed_time_constant).exp()
        } else {
            v0
        };
        let decel = s.brake * p.brake_deceleration
            + if sp.enable {
                0.0
            } else {
                p.rolling_deceleration
            };
        if v1 > 0.0 {
            v1 = (v1 - decel * h).max(0.0);
        } else if v1 < 0.0 {
            v1 = (v1 + decel * h).min(0.0);
        }
        s.speed = v1;
        s.acceleration = (v1 - v0) / h;
        // Pose: exact arc with the mean speed and mean steering over the sub-step.
        let kappa = (0.5 * (delta0 + s.steering_angle)).tan() / p.wheelbase;
        let ds = 0.5 * (v0 + v1) * h;
        let dpsi = ds * kappa;
        let half = 0.5 * dpsi;
        let sinc = if half.abs() < 1e-6 {
            1.0 - half * half / 6.0
        } else {
            half.sin() / half
        };
        let chord = ds * sinc;
        s.x += chord * (s.yaw + half).cos();
        s.y += chord * (s.yaw + half).sin();
        s.yaw += dpsi;
        s.yaw_rate = v1 * s.steering_angle.tan() / p.wheelbase;
        // Rear wheels.
        let e = self.config.encoder;
        let half_track = 0.5 * p.track;
        for (i, (side, slip)) in [(-1.0, e.slip_left), (1.0, e.slip_right)]
            .into_iter()
            .enumerate()
        {
            let mut travel = ds * (1.0 + side * kappa * half_track) * (1.0 + slip);
            if e.distance_noise > 0.0 {
                let w: f64 = StandardNormal.sample(&mut self.enc_rng);
                travel += e.distance_noise * travel.abs().sqrt() * w;
            }
            self.wheel_angle[i] += travel / p.wheel_radius;
        }
    }

    fn sample_imu(&mut self) {
        let s = self.state;
        let gyro = [0.0, 0.0, s.yaw_rate];
        let accel = [s.acceleration, s.speed * s.yaw_rate, G];
        let (g, a) = self.imu.corrupt(gyro, accel);
        if self.imu_queue.len() >= IMU_QUEUE {
            self.imu_queue.pop_front();
        }
        self.imu_queue.push_back(ImuReading {
            stamp: self.time.as_secs_f64(),
            angular_velocity: g.into(),
            linear_acceleration: a.into(),
        });
    }

    fn apply_stop(&mut self) {
        self.set_setpoints(ActuatorSetpoints::safe(self.state.steering_angle));
    }
}

/// Ideal links: commands apply immediately (after the limiter), with the same engage /
/// e-stop rules as the PCU (no watchdog: there is no link to lose).
impl Actuators for SimulatedVehicle {
    type Error = SimulatedVehicleError;

    fn drive(&mut self, command: DriveCommand) -> Result<DriveCommand, SimulatedVehicleError> {
        if self.estop {
            return Err(SimulatedVehicleError::EmergencyStopLatched);
        }
        if !self.engaged {
            return Err(SimulatedVehicleError::NotEngaged);
        }
        let c = self.limiter.limit(command, self.state.stamp)?;
        self.set_setpoints(ActuatorSetpoints {
            speed: c.speed,
            steering_angle: c.steering_angle,
            brake: c.brake,
            enable: true,
        });
        Ok(c)
    }

    fn engage(&mut self) -> Result<(), SimulatedVehicleError> {
        if self.estop {
            return Err(SimulatedVehicleError::EmergencyStopLatched);
        }
        if !self.engaged {
            self.engaged = true;
            self.limiter
                .reset(Some(self.state.steering_angle), self.state.stamp);
        }
        Ok(())
    }

    fn disengage(&mut self) -> Result<(), SimulatedVehicleError> {
        self.engaged = false;
        self.apply_stop();
        Ok(())
    }

    fn emergency_stop(&mut self) -> Result<(), SimulatedVehicleError> {
        self.estop = true;
        self.engaged = false;
        self.apply_stop();
        Ok(())
    }

    fn clear_emergency_stop(&mut self) -> Result<(), SimulatedVehicleError> {
        self.estop = false;
        Ok(())
    }
}

impl WheelEncoders for SimulatedVehicle {
    type Error = SimulatedVehicleError;

    /// A sample whenever simulated time has advanced since the last call, except during an
    /// [encoder dropout](SimulatedVehicle::set_encoder_dropout).
    fn read_counts(&mut self) -> Result<Option<EncoderSample>, SimulatedVehicleError> {
        if self.encoder_dropout {
            return Ok(None);
        }
        let t = self.time;
        if self.last_read == Some(t) {
            return Ok(None);
        }
        self.last_read = Some(t);
        let (left, right) = self.encoder_counts();
        let seq = self.reads;
        self.reads = self.reads.wrapping_add(1);
        Ok(Some(EncoderSample {
            seq,
            stamp: t.as_secs_f64(),
            board_stamp: t.as_secs_f64(),
            left,
            right,
        }))
    }
}

impl Imu for SimulatedVehicle {
    type Error = SimulatedVehicleError;

    fn read_imu(&mut self) -> Result<Option<ImuReading>, SimulatedVehicleError> {
        Ok(self.imu_queue.pop_front())
    }
}
