//! Sensors: their configuration, their inputs, and how an input becomes state-space
//! [`Measurement`]s (robot_localization's `preparePose`, `prepareTwist`, `prepareAcceleration`).
//!
//! Flags and covariances are given in the sensor's frame and rotated into the filter's frames:
//! a flag of the target frame is set when a set sensor flag feeds it (`|R_ij| ≥ 1e-6`), the
//! covariance becomes `R C Rᵀ`. A NaN or infinite input component makes only the target
//! components it feeds unusable; those are dropped and reported by the filter.

use crate::error::{Error, Result};
use crate::measurement::{Measurement, MeasurementKind};
use crate::state::{
    ANGULAR_VELOCITY, LINEAR_ACCELERATION, LINEAR_VELOCITY, ORIENTATION, POSITION, StateMask,
    StateMatrix, StateVector,
};
use nalgebra::{Isometry3, Matrix3, Matrix6, Quaternion, Rotation3, UnitQuaternion, Vector3};

/// What a sensor sends (robot_localization's `odomN`, `poseN`, `twistN`, `imuN`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SensorKind {
    /// Pose and twist (`nav_msgs/Odometry`).
    Odometry,
    /// Pose with covariance.
    Pose,
    /// Twist with covariance.
    Twist,
    /// Orientation, angular velocity and linear acceleration (`sensor_msgs/Imu`).
    Imu,
    /// Linear acceleration with covariance.
    Acceleration,
}

/// Configuration of one sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorConfig {
    /// Name (the parameter prefix, e.g. `odom0`).
    pub name: String,
    /// Input type.
    pub kind: SensorKind,
    /// The 15 flags (`<name>_config`), in the sensor's frame.
    pub flags: StateMask,
    /// Pose inputs turned into velocities from consecutive messages (`_differential`).
    pub differential: bool,
    /// Pose inputs taken relative to the sensor's first message (`_relative`).
    pub relative: bool,
    /// Mahalanobis threshold for pose parts, in standard deviations (`f64::INFINITY`: off).
    pub pose_threshold: f64,
    /// Mahalanobis threshold for twist parts.
    pub twist_threshold: f64,
    /// Mahalanobis threshold for linear-acceleration parts.
    pub acceleration_threshold: f64,
    /// IMU: subtract gravity (in the IMU frame, from the measured orientation) before use
    /// (`_remove_gravitational_acceleration`).
    pub remove_gravity: bool,
    /// Frame of the sensor (IMU frame, odometry child frame); `None`: `base_link`.
    pub frame: Option<String>,
    /// Frame a pose is expressed in (odometry `frame_id`); `None`: the world frame.
    pub reference_frame: Option<String>,
    /// How an IMU's mount rotation is removed from its orientation.
    pub orientation_mount: OrientationMount,
    /// Physical limits a measured value must respect; a part beyond them is refused with
    /// [`Error::Implausible`]. [`SensorConfig::new`] sets [`Plausibility::default`];
    /// [`crate::yaml::from_ros_yaml`] sets [`Plausibility::NONE`] (robot_localization has none).
    pub plausibility: Plausibility,
}

/// Physical limits of a sensor's measurements, checked after they are rotated into the filter's
/// frames and before they reach the filter. Each limit bounds the norm of the measured
/// components only (a sensor fusing `vx` alone is checked on `|vx|`); `f64::INFINITY` turns a
/// limit off.
///
/// These catch the finite but absurd message a Mahalanobis gate cannot: with no gate configured
/// (robot_localization's default) one odometry message with `vx = 10⁶` m/s moves the estimate by
/// kilometres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plausibility {
    /// Largest linear speed (m/s).
    pub max_speed: f64,
    /// Largest angular rate (rad/s).
    pub max_angular_rate: f64,
    /// Largest linear acceleration (m/s²; an IMU's specific force when gravity is not removed).
    pub max_acceleration: f64,
    /// Largest distance between a measured position and the filter's position (m).
    pub max_position_jump: f64,
}

impl Plausibility {
    /// No limits (robot_localization's behaviour).
    pub const NONE: Plausibility = Plausibility {
        max_speed: f64::INFINITY,
        max_angular_rate: f64::INFINITY,
        max_acceleration: f64::INFINITY,
        max_position_jump: f64::INFINITY,
    };

    /// Whether every limit is off.
    pub fn is_none(&self) -> bool {
        [
            self.max_speed,
            self.max_angular_rate,
            self.max_acceleration,
            self.max_position_jump,
        ]
        .iter()
        .all(|v| *v == f64::INFINITY)
    }

    fn validate(&self, sensor: &str) -> Result<()> {
        for (key, v) in [
            ("max_speed", self.max_speed),
            ("max_angular_rate", self.max_angular_rate),
            ("max_acceleration", self.max_acceleration),
            ("max_position_jump", self.max_position_jump),
        ] {
            if v.is_nan() || v <= 0.0 {
                return Err(Error::Config {
                    key: format!("{sensor}_{key}"),
                    reason: format!("{v} is not a positive limit"),
                });
            }
        }
        Ok(())
    }

    /// Checks a prepared measurement; `position` is the filter's position (for the jump).
    pub(crate) fn check(
        &self,
        sensor: &str,
        m: &Measurement,
        position: Option<&Vector3<f64>>,
    ) -> Result<()> {
        let norm = |start: usize, centre: Option<&Vector3<f64>>| {
            let mut sq = 0.0;
            for k in 0..3 {
                let v = m.values[start + k];
                if m.mask.contains(start + k) && v.is_finite() {
                    let d = v - centre.map_or(0.0, |c| c[k]);
                    sq += d * d;
                }
            }
            sq.sqrt()
        };
        let limits = [
            (LINEAR_VELOCITY, self.max_speed, "speed (m/s)", None),
            (
                ANGULAR_VELOCITY,
                self.max_angular_rate,
                "angular rate (rad/s)",
                None,
            ),
            (
                LINEAR_ACCELERATION,
                self.max_acceleration,
                "acceleration (m/s²)",
                None,
            ),
            (
                POSITION,
                self.max_position_jump,
                "position jump (m)",
                Some(position),
            ),
        ];
        for (start, limit, quantity, centre) in limits {
            if limit == f64::INFINITY {
                continue;
            }
            let centre = match centre {
                Some(Some(c)) => Some(c),
                Some(None) => continue, // no position yet: nothing to jump from
                None => None,
            };
            let value = norm(start, centre);
            if value > limit {
                return Err(Error::Implausible {
                    sensor: sensor.into(),
                    quantity,
                    value,
                    limit,
                });
            }
        }
        Ok(())
    }
}

impl Default for Plausibility {
    /// Limits no road or indoor robot reaches and no working sensor reports: 100 m/s,
    /// 35 rad/s (a 2000 °/s gyro's full scale), 160 m/s² (a 16 g accelerometer's full scale) and a
    /// 100 m position jump.
    fn default() -> Self {
        Self {
            max_speed: 100.0,
            max_angular_rate: 35.0,
            max_acceleration: 160.0,
            max_position_jump: 100.0,
        }
    }
}

/// How the mount rotation `R_bs` of an IMU is removed from its measured orientation `R_ws`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OrientationMount {
    /// `R_wb = R_ws · R_bsᵀ`: exact for any mount.
    #[default]
    Exact,
    /// robot_localization's approximation: the mount's roll, pitch and yaw are subtracted from
    /// the measured ones and the result is rotated by the mount's yaw only. Right for yaw-only
    /// mounts, approximate for others (its issue #757); offered to reproduce its results.
    RobotLocalization,
}

impl SensorConfig {
    /// A sensor with no flags set, no special mode and no gates.
    pub fn new(name: &str, kind: SensorKind) -> Self {
        Self {
            name: name.into(),
            kind,
            flags: StateMask::NONE,
            differential: false,
            relative: false,
            pose_threshold: f64::INFINITY,
            twist_threshold: f64::INFINITY,
            acceleration_threshold: f64::INFINITY,
            remove_gravity: false,
            frame: None,
            reference_frame: None,
            orientation_mount: OrientationMount::Exact,
            plausibility: Plausibility::default(),
        }
    }

    /// Sets the physical limits ([`Plausibility::NONE`] to opt out).
    pub fn with_plausibility(mut self, limits: Plausibility) -> Self {
        self.plausibility = limits;
        self
    }

    /// Sets the 15 flags.
    pub fn with_flags(mut self, flags: StateMask) -> Self {
        self.flags = flags;
        self
    }

    /// Sets differential mode.
    pub fn with_differential(mut self, on: bool) -> Self {
        self.differential = on;
        self
    }

    /// Sets relative mode.
    pub fn with_relative(mut self, on: bool) -> Self {
        self.relative = on;
        self
    }

    /// Sets the three Mahalanobis thresholds (pose, twist, acceleration).
    pub fn with_thresholds(mut self, pose: f64, twist: f64, acceleration: f64) -> Self {
        self.pose_threshold = pose;
        self.twist_threshold = twist;
        self.acceleration_threshold = acceleration;
        self
    }

    /// Sets gravity removal (IMU).
    pub fn with_gravity_removal(mut self, on: bool) -> Self {
        self.remove_gravity = on;
        self
    }

    /// Sets the sensor's frame (looked up as `base_link → frame`).
    pub fn with_frame(mut self, frame: &str) -> Self {
        self.frame = Some(frame.into());
        self
    }

    /// Sets how an IMU's mount rotation is removed from its orientation.
    pub fn with_orientation_mount(mut self, mount: OrientationMount) -> Self {
        self.orientation_mount = mount;
        self
    }

    /// Sets the frame poses are given in (looked up as `world → frame`).
    pub fn with_reference_frame(mut self, frame: &str) -> Self {
        self.reference_frame = Some(frame.into());
        self
    }

    /// Checks thresholds and mode combinations.
    pub fn validate(&self) -> Result<()> {
        for (suffix, v) in [
            ("pose_rejection_threshold", self.pose_threshold),
            ("twist_rejection_threshold", self.twist_threshold),
            (
                "linear_acceleration_rejection_threshold",
                self.acceleration_threshold,
            ),
        ] {
            if v.is_nan() || v <= 0.0 {
                return Err(Error::Config {
                    key: format!("{}_{suffix}", self.name),
                    reason: format!("{v} is not a positive number of standard deviations"),
                });
            }
        }
        self.plausibility.validate(&self.name)?;
        if self.differential && self.relative {
            return Err(Error::Config {
                key: format!("{}_differential", self.name),
                reason: "differential and relative are exclusive".into(),
            });
        }
        Ok(())
    }
}

/// A pose with covariance: position (m), orientation quaternion (any norm; normalised, a zero or
/// non-finite one makes the orientation unusable), 6×6 covariance (x y z roll pitch yaw).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseData {
    /// Position.
    pub position: Vector3<f64>,
    /// Orientation (need not be normalised).
    pub orientation: Quaternion<f64>,
    /// Covariance of (x, y, z, roll, pitch, yaw).
    pub covariance: Matrix6<f64>,
}

/// A twist with covariance, in the sensor's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwistData {
    /// Linear velocity (m/s).
    pub linear: Vector3<f64>,
    /// Angular velocity (rad/s).
    pub angular: Vector3<f64>,
    /// Covariance of (vx, vy, vz, vroll, vpitch, vyaw).
    pub covariance: Matrix6<f64>,
}

/// An IMU sample in the IMU frame. A covariance whose `(0, 0)` entry is −1 marks that part as
/// absent (`sensor_msgs/Imu` convention).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuData {
    /// Orientation of the IMU frame in the world.
    pub orientation: Quaternion<f64>,
    /// Covariance of the orientation (roll, pitch, yaw).
    pub orientation_covariance: Matrix3<f64>,
    /// Angular velocity (rad/s).
    pub angular_velocity: Vector3<f64>,
    /// Covariance of the angular velocity.
    pub angular_velocity_covariance: Matrix3<f64>,
    /// Specific force (m/s², gravity included: +g on the axis pointing up).
    pub linear_acceleration: Vector3<f64>,
    /// Covariance of the acceleration.
    pub linear_acceleration_covariance: Matrix3<f64>,
}

/// A linear acceleration with covariance, in the sensor's frame (gravity already removed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelerationData {
    /// Linear acceleration (m/s²).
    pub linear: Vector3<f64>,
    /// Its covariance.
    pub covariance: Matrix3<f64>,
}

/// One sensor message.
// Passed by reference on the hot path; boxing the large variant would allocate per message.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Input {
    /// For a [`SensorKind::Odometry`] sensor: pose (in the reference frame) and twist (in the
    /// sensor frame).
    Odometry(PoseData, TwistData),
    /// For a [`SensorKind::Pose`] sensor.
    Pose(PoseData),
    /// For a [`SensorKind::Twist`] sensor.
    Twist(TwistData),
    /// For a [`SensorKind::Imu`] sensor.
    Imu(ImuData),
    /// For a [`SensorKind::Acceleration`] sensor.
    Acceleration(AccelerationData),
}

impl Input {
    /// The sensor kind this input belongs to.
    pub fn kind(&self) -> SensorKind {
        match self {
            Input::Odometry(..) => SensorKind::Odometry,
            Input::Pose(_) => SensorKind::Pose,
            Input::Twist(_) => SensorKind::Twist,
            Input::Imu(_) => SensorKind::Imu,
            Input::Acceleration(_) => SensorKind::Acceleration,
        }
    }
}

/// A sensor with its resolved transforms and per-sensor memory (relative origin, previous pose
/// for differential mode).
#[derive(Debug, Clone)]
pub(crate) struct Sensor {
    pub config: SensorConfig,
    /// `base_link → sensor`.
    pub mount: Isometry3<f64>,
    /// `world → reference frame`.
    pub reference: Isometry3<f64>,
    pub relative_origin: Option<Isometry3<f64>>,
    pub previous: Option<WorldPose>,
    pub last_stamp: Option<f64>,
}

/// A base pose in the world with its covariance (world axes).
#[derive(Debug, Clone, Copy)]
pub(crate) struct WorldPose {
    stamp: f64,
    rotation: Rotation3<f64>,
    position: Vector3<f64>,
    covariance: Matrix6<f64>,
}

/// The measurements one message produced (pose, twist, acceleration), and which parts the
/// message marked absent.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Prepared {
    pub parts: [Option<Measurement>; 3],
    pub absent: [bool; 3],
}

/// Context of preparation: the filter's angular velocity (lever arms) and gravity.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Context {
    pub angular_velocity: Vector3<f64>,
    pub gravity: f64,
    pub two_d_mode: bool,
}

impl Sensor {
    pub fn new(config: SensorConfig, mount: Isometry3<f64>, reference: Isometry3<f64>) -> Self {
        Self {
            config,
            mount,
            reference,
            relative_origin: None,
            previous: None,
            last_stamp: None,
        }
    }

    /// Turns a message into measurements; updates the relative origin and differential memory.
    pub fn prepare(&mut self, stamp: f64, input: &Input, ctx: &Context) -> Result<Prepared> {
        if input.kind() != self.config.kind {
            return Err(Error::Sensor {
                sensor: self.config.name.clone(),
                reason: format!(
                    "is configured as {:?} but was given {:?} input",
                    self.config.kind,
                    input.kind()
                ),
            });
        }
        let mut out = Prepared::default();
        match input {
            Input::Odometry(pose, twist) => {
                out.parts[0] = self.prepare_pose(stamp, pose, None, ctx)?;
                out.parts[1] = self.prepare_twist(stamp, twist, ctx);
            }
            Input::Pose(pose) => out.parts[0] = self.prepare_pose(stamp, pose, None, ctx)?,
            Input::Twist(twist) => out.parts[1] = self.prepare_twist(stamp, twist, ctx),
            Input::Acceleration(acc) => {
                out.parts[2] = self.prepare_acceleration(stamp, &acc.linear, &acc.covariance, ctx)
            }
            Input::Imu(imu) => {
                let absent = |c: &Matrix3<f64>| c[(0, 0)] == -1.0;
                out.absent = [
                    absent(&imu.orientation_covariance),
                    absent(&imu.angular_velocity_covariance),
                    absent(&imu.linear_acceleration_covariance),
                ];
                if !out.absent[0] {
                    let pose = PoseData {
                        position: Vector3::zeros(),
                        orientation: imu.orientation,
                        covariance: block_diag(&Matrix3::zeros(), &imu.orientation_covariance),
                    };
                    out.parts[0] = self.prepare_pose(stamp, &pose, Some(()), ctx)?;
                }
                if !out.absent[1] {
                    let twist = TwistData {
                        linear: Vector3::zeros(),
                        angular: imu.angular_velocity,
                        covariance: block_diag(&Matrix3::zeros(), &imu.angular_velocity_covariance),
                    };
                    out.parts[1] = self.prepare_twist(stamp, &twist, ctx);
                }
                if !out.absent[2] {
                    let mut a = imu.linear_acceleration;
                    if self.config.remove_gravity {
                        match unit(&imu.orientation) {
                            // a − R_imuᵀ·g, in the IMU frame, before the mount rotation.
                            Some(q) => a -= q.inverse() * Vector3::new(0.0, 0.0, ctx.gravity),
                            None => a = Vector3::repeat(f64::NAN),
                        }
                    }
                    out.parts[2] = self.prepare_acceleration(
                        stamp,
                        &a,
                        &imu.linear_acceleration_covariance,
                        ctx,
                    );
                }
            }
        }
        self.last_stamp = Some(stamp);
        Ok(out)
    }

    /// Pose part. `imu` marks an IMU orientation: the pose of the IMU frame in the world, mount
    /// rotation removed (`R_wb = R_wi·R_biᵀ`), flags and covariance rotated from the IMU frame.
    fn prepare_pose(
        &mut self,
        stamp: f64,
        pose: &PoseData,
        imu: Option<()>,
        ctx: &Context,
    ) -> Result<Option<Measurement>> {
        let flags = self.config.flags.only_blocks(&[POSITION, ORIENTATION]);
        if flags.is_empty() {
            return Ok(None);
        }
        let orientation = unit(&pose.orientation);
        let position_ok = pose.position.iter().all(|v| v.is_finite());
        let mut sensor_pose = Isometry3::from_parts(
            pose.position
                .map(|v| if v.is_finite() { v } else { 0.0 })
                .into(),
            orientation.unwrap_or_else(UnitQuaternion::identity),
        );
        if self.config.relative {
            let origin = *self.relative_origin.get_or_insert(sensor_pose);
            sensor_pose = origin.inverse() * sensor_pose;
        }
        // Base pose in the world: T_wb = T_w,ref · T_ref,s · T_bs⁻¹.
        let base = self.reference * sensor_pose * self.mount.inverse();
        let frame_rot = if imu.is_some() {
            self.mount.rotation.to_rotation_matrix()
        } else {
            self.reference.rotation.to_rotation_matrix()
        };
        let mut rotated = StateMask::NONE;
        rotated.set_block(POSITION, rotate_flags(&frame_rot, flags.block(POSITION)));
        rotated.set_block(
            ORIENTATION,
            rotate_flags(&frame_rot, flags.block(ORIENTATION)),
        );
        if imu.is_some() {
            rotated.set_block(POSITION, [false; 3]);
        }
        let covariance = rotate_cov6(&frame_rot, &pose.covariance);
        let rotation = base.rotation.to_rotation_matrix();
        let mut position = base.translation.vector;
        let lever = self.mount.translation.vector.norm() > 0.0 || self.config.relative;
        if !position_ok || (orientation.is_none() && lever) {
            position = Vector3::repeat(f64::NAN);
        }
        let (roll, pitch, yaw) = match (imu, self.config.orientation_mount) {
            (Some(()), OrientationMount::RobotLocalization) => {
                let (r, p, y) = sensor_pose.rotation.euler_angles();
                let (mr, mp, my) = self.mount.rotation.euler_angles();
                let v = Rotation3::from_euler_angles(0.0, 0.0, my)
                    * Vector3::new(r - mr, p - mp, y - my);
                UnitQuaternion::from_euler_angles(v.x, v.y, v.z).euler_angles()
            }
            _ => rotation.euler_angles(),
        };
        let mut angles = Vector3::new(roll, pitch, yaw);
        if orientation.is_none() {
            angles = Vector3::repeat(f64::NAN);
        }
        if self.config.differential {
            return self.differentiate(stamp, rotation, position, angles, covariance, rotated, ctx);
        }
        let mut values = StateVector::zeros();
        values.fixed_rows_mut::<3>(POSITION).copy_from(&position);
        values.fixed_rows_mut::<3>(ORIENTATION).copy_from(&angles);
        let mut cov = StateMatrix::zeros();
        cov.fixed_view_mut::<6, 6>(POSITION, POSITION)
            .copy_from(&covariance);
        let mut m = Measurement::new(stamp, MeasurementKind::Pose, values, cov, rotated);
        m.mahalanobis_threshold = self.config.pose_threshold;
        finish(&mut m, ctx);
        Ok(Some(m))
    }

    /// Differential mode: consecutive base poses → body twist, covariance `(C₁ + C₂)/Δt²`.
    #[allow(clippy::too_many_arguments)]
    fn differentiate(
        &mut self,
        stamp: f64,
        rotation: Rotation3<f64>,
        position: Vector3<f64>,
        angles: Vector3<f64>,
        covariance: Matrix6<f64>,
        flags: StateMask,
        ctx: &Context,
    ) -> Result<Option<Measurement>> {
        let current = WorldPose {
            stamp,
            rotation,
            position,
            covariance,
        };
        let Some(prev) = self.previous else {
            self.previous = Some(current);
            return Ok(None);
        };
        let dt = stamp - prev.stamp;
        if dt.is_nan() || dt <= 0.0 {
            return Err(Error::DifferentialNotNewer {
                sensor: self.config.name.clone(),
                stamp,
                previous: prev.stamp,
            });
        }
        self.previous = Some(current);
        // Δ = T_prev⁻¹ · T_cur, expressed in the previous body frame.
        let r_prev_t = prev.rotation.transpose();
        let dp = r_prev_t * (position - prev.position);
        let (dr, dpch, dy) = (r_prev_t * rotation).euler_angles();
        let mut dangles = Vector3::new(dr, dpch, dy);
        if angles.iter().any(|v| !v.is_finite())
            || prev.rotation.matrix().iter().any(|v| !v.is_finite())
        {
            dangles = Vector3::repeat(f64::NAN);
        }
        let mut values = StateVector::zeros();
        values
            .fixed_rows_mut::<3>(LINEAR_VELOCITY)
            .copy_from(&(dp / dt));
        values
            .fixed_rows_mut::<3>(ANGULAR_VELOCITY)
            .copy_from(&(dangles / dt));
        // Pose flags (world axes) rotated into the body frame, moved to the twist slots.
        let mut twist_flags = StateMask::NONE;
        twist_flags.set_block(
            LINEAR_VELOCITY,
            rotate_flags(&r_prev_t, flags.block(POSITION)),
        );
        twist_flags.set_block(ANGULAR_VELOCITY, flags.block(ORIENTATION));
        let sum = rotate_cov6(&r_prev_t, &(prev.covariance + current.covariance)) / (dt * dt);
        let mut cov = StateMatrix::zeros();
        cov.fixed_view_mut::<6, 6>(LINEAR_VELOCITY, LINEAR_VELOCITY)
            .copy_from(&sum);
        let mut m = Measurement::new(stamp, MeasurementKind::Twist, values, cov, twist_flags);
        m.mahalanobis_threshold = self.config.pose_threshold;
        finish(&mut m, ctx);
        Ok(Some(m))
    }

    /// Twist part: `ω_b = R ω_s`, `v_b = R v_s + t × ω` (ω: the filter's angular velocity).
    fn prepare_twist(&self, stamp: f64, twist: &TwistData, ctx: &Context) -> Option<Measurement> {
        let flags = self
            .config
            .flags
            .only_blocks(&[LINEAR_VELOCITY, ANGULAR_VELOCITY]);
        if flags.is_empty() {
            return None;
        }
        let r = self.mount.rotation.to_rotation_matrix();
        let t = self.mount.translation.vector;
        let angular = rotate(&r, &twist.angular);
        let linear = rotate(&r, &twist.linear) + t.cross(&ctx.angular_velocity);
        let mut rotated = StateMask::NONE;
        rotated.set_block(
            LINEAR_VELOCITY,
            rotate_flags(&r, flags.block(LINEAR_VELOCITY)),
        );
        rotated.set_block(
            ANGULAR_VELOCITY,
            rotate_flags(&r, flags.block(ANGULAR_VELOCITY)),
        );
        let mut values = StateVector::zeros();
        values
            .fixed_rows_mut::<3>(LINEAR_VELOCITY)
            .copy_from(&linear);
        values
            .fixed_rows_mut::<3>(ANGULAR_VELOCITY)
            .copy_from(&angular);
        let mut cov = StateMatrix::zeros();
        cov.fixed_view_mut::<6, 6>(LINEAR_VELOCITY, LINEAR_VELOCITY)
            .copy_from(&rotate_cov6(&r, &twist.covariance));
        let mut m = Measurement::new(stamp, MeasurementKind::Twist, values, cov, rotated);
        m.mahalanobis_threshold = self.config.twist_threshold;
        finish(&mut m, ctx);
        Some(m)
    }

    /// Acceleration part: `a_b = R a_s − (t × ω) × ω` (centripetal term of the lever arm).
    fn prepare_acceleration(
        &self,
        stamp: f64,
        linear: &Vector3<f64>,
        covariance: &Matrix3<f64>,
        ctx: &Context,
    ) -> Option<Measurement> {
        let flags = self.config.flags.only_blocks(&[LINEAR_ACCELERATION]);
        if flags.is_empty() {
            return None;
        }
        let r = self.mount.rotation.to_rotation_matrix();
        let t = self.mount.translation.vector;
        let w = ctx.angular_velocity;
        let a = rotate(&r, linear) - t.cross(&w).cross(&w);
        let mut rotated = StateMask::NONE;
        rotated.set_block(
            LINEAR_ACCELERATION,
            rotate_flags(&r, flags.block(LINEAR_ACCELERATION)),
        );
        let mut values = StateVector::zeros();
        values
            .fixed_rows_mut::<3>(LINEAR_ACCELERATION)
            .copy_from(&a);
        let mut cov = StateMatrix::zeros();
        cov.fixed_view_mut::<3, 3>(LINEAR_ACCELERATION, LINEAR_ACCELERATION)
            .copy_from(&rotate_cov3(&r, covariance));
        let mut m = Measurement::new(stamp, MeasurementKind::Acceleration, values, cov, rotated);
        m.mahalanobis_threshold = self.config.acceleration_threshold;
        finish(&mut m, ctx);
        Some(m)
    }

    /// Linear-acceleration axes (x y z of `base_link`) this sensor measures.
    pub fn measured_acceleration_axes(&self) -> [bool; 3] {
        if self.config.kind != SensorKind::Imu && self.config.kind != SensorKind::Acceleration {
            return [false; 3];
        }
        let r = self.mount.rotation.to_rotation_matrix();
        rotate_flags(&r, self.config.flags.block(LINEAR_ACCELERATION))
    }
}

/// Variables pinned by `two_d_mode`: z, roll, pitch, vz, vroll, vpitch, az.
const TWO_D_PINNED: [usize; 7] = [2, 3, 4, 8, 9, 10, 14];

/// Applies `two_d_mode` (robot_localization's `forceTwoD`, plus zeroed cross-covariances of the
/// pinned variables, which robot_localization leaves in place — its issue #937).
fn finish(m: &mut Measurement, ctx: &Context) {
    if !ctx.two_d_mode {
        return;
    }
    for &i in &TWO_D_PINNED {
        m.values[i] = 0.0;
        for j in 0..15 {
            m.covariance[(i, j)] = 0.0;
            m.covariance[(j, i)] = 0.0;
        }
        m.covariance[(i, i)] = 1e-6;
        m.mask.set(i, true);
    }
}

fn unit(q: &Quaternion<f64>) -> Option<UnitQuaternion<f64>> {
    let n = q.norm();
    if n.is_finite() && n > 1e-12 {
        Some(UnitQuaternion::from_quaternion(*q))
    } else {
        None
    }
}

fn block_diag(a: &Matrix3<f64>, b: &Matrix3<f64>) -> Matrix6<f64> {
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(a);
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(b);
    m
}

/// `|R_ij| ≥ 1e-6`: target axis `i` depends on source axis `j`.
fn feeds(r: &Rotation3<f64>, i: usize, j: usize) -> bool {
    r[(i, j)].abs() >= 1e-6
}

/// Rotates sensor flags into the target frame (robot_localization's mask rotation).
fn rotate_flags(r: &Rotation3<f64>, flags: [bool; 3]) -> [bool; 3] {
    let mut out = [false; 3];
    for (i, o) in out.iter_mut().enumerate() {
        *o = (0..3).any(|j| flags[j] && feeds(r, i, j));
    }
    out
}

/// `R v`, with a non-finite input component spoiling only the outputs it feeds.
fn rotate(r: &Rotation3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
    let clean = v.map(|c| if c.is_finite() { c } else { 0.0 });
    let mut out = r * clean;
    for i in 0..3 {
        if (0..3).any(|j| !v[j].is_finite() && feeds(r, i, j)) {
            out[i] = f64::NAN;
        }
    }
    out
}

fn rotate_cov3(r: &Rotation3<f64>, c: &Matrix3<f64>) -> Matrix3<f64> {
    let bad: [bool; 3] =
        std::array::from_fn(|k| (0..3).any(|l| !c[(k, l)].is_finite() || !c[(l, k)].is_finite()));
    let clean = c.map(|v| if v.is_finite() { v } else { 0.0 });
    let mut out = r.matrix() * clean * r.matrix().transpose();
    for i in 0..3 {
        if (0..3).any(|k| bad[k] && feeds(r, i, k)) {
            out[(i, i)] = f64::NAN;
        }
    }
    out
}

fn rotate_cov6(r: &Rotation3<f64>, c: &Matrix6<f64>) -> Matrix6<f64> {
    let bad: [bool; 6] =
        std::array::from_fn(|k| (0..6).any(|l| !c[(k, l)].is_finite() || !c[(l, k)].is_finite()));
    let clean = c.map(|v| if v.is_finite() { v } else { 0.0 });
    let rr = block_diag(r.matrix(), r.matrix());
    let mut out = rr * clean * rr.transpose();
    for i in 0..6 {
        if (0..6).any(|k| bad[k] && rr[(i, k)].abs() >= 1e-6) {
            out[(i, i)] = f64::NAN;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn ctx() -> Context {
        Context {
            angular_velocity: Vector3::zeros(),
            gravity: 9.80665,
            two_d_mode: false,
        }
    }

    #[test]
    fn flags_follow_the_mount_rotation() {
        // IMU mount of robot_localization's bag 1: yaw −π/2, roll +π/2.
        let r = Rotation3::from_euler_angles(FRAC_PI_2, 0.0, -FRAC_PI_2);
        // IMU x → base −y, IMU y → base z, IMU z → base −x.
        assert_eq!(rotate_flags(&r, [true, false, false]), [false, true, false]);
        assert_eq!(rotate_flags(&r, [false, true, false]), [false, false, true]);
        assert_eq!(rotate_flags(&r, [true, true, false]), [false, true, true]);
    }

    #[test]
    fn nan_spoils_only_what_it_feeds() {
        let r = Rotation3::from_euler_angles(0.0, 0.0, FRAC_PI_2);
        let v = rotate(&r, &Vector3::new(f64::NAN, 1.0, 2.0));
        assert!(v[1].is_nan());
        assert!((v[0] + 1.0).abs() < 1e-12 && (v[2] - 2.0).abs() < 1e-12);
    }

    /// Gravity is removed in the IMU frame, then rotated: a level, resting vehicle with the bag-1
    /// mount reads zero acceleration in base_link.
    #[test]
    fn gravity_removed_before_mount_rotation() {
        let mount_q = UnitQuaternion::from_euler_angles(FRAC_PI_2, 0.0, -FRAC_PI_2);
        let mount = Isometry3::from_parts(Vector3::new(0.0, -0.3, 0.52).into(), mount_q);
        let cfg = SensorConfig::new("imu0", SensorKind::Imu)
            .with_flags(StateMask::of(&[
                crate::StateIndex::Ax,
                crate::StateIndex::Ay,
                crate::StateIndex::Az,
            ]))
            .with_gravity_removal(true);
        let mut s = Sensor::new(cfg, mount, Isometry3::identity());
        // Base level: R_wi = R_wb · R_bi = R_bi.
        let q = mount_q.into_inner();
        let g_imu = mount_q.inverse() * Vector3::new(0.0, 0.0, 9.80665);
        let imu = ImuData {
            orientation: q,
            orientation_covariance: Matrix3::identity(),
            angular_velocity: Vector3::zeros(),
            angular_velocity_covariance: Matrix3::identity(),
            linear_acceleration: g_imu,
            linear_acceleration_covariance: Matrix3::identity() * 0.01,
        };
        let p = s.prepare(0.0, &Input::Imu(imu), &ctx()).unwrap();
        let a = p.parts[2].unwrap().values;
        assert!(a.fixed_rows::<3>(LINEAR_ACCELERATION).norm() < 1e-12);
        // The orientation part gives a level base.
        assert!(p.parts[0].is_none(), "no orientation flags set");
    }
}
