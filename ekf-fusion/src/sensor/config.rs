//! A sensor's configuration: what it sends, which variables it fuses, its gates and physical
//! limits, and how it is mounted.

use crate::error::{Error, Result};
use crate::measurement::Measurement;
use crate::state::{ANGULAR_VELOCITY, LINEAR_ACCELERATION, LINEAR_VELOCITY, POSITION, StateMask};
use nalgebra::Vector3;

/// What a sensor sends (robot_localization's `odomN`, `poseN`, `twistN`, `imuN`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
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
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(deny_unknown_fields)
)]
pub struct SensorConfig {
    /// Name (the parameter prefix, e.g. `odom0`).
    pub name: String,
    /// Input type.
    pub kind: SensorKind,
    /// The 15 flags (`<name>_config`), in the sensor's frame.
    #[cfg_attr(feature = "serde", serde(default))]
    pub flags: StateMask,
    /// Pose inputs turned into velocities from consecutive messages (`_differential`).
    #[cfg_attr(feature = "serde", serde(default))]
    pub differential: bool,
    /// Pose inputs taken relative to the sensor's first message (`_relative`).
    #[cfg_attr(feature = "serde", serde(default))]
    pub relative: bool,
    /// Mahalanobis threshold for pose parts, in standard deviations (`f64::INFINITY`: off).
    #[cfg_attr(feature = "serde", serde(default = "no_gate"))]
    pub pose_threshold: f64,
    /// Mahalanobis threshold for twist parts.
    #[cfg_attr(feature = "serde", serde(default = "no_gate"))]
    pub twist_threshold: f64,
    /// Mahalanobis threshold for linear-acceleration parts.
    #[cfg_attr(feature = "serde", serde(default = "no_gate"))]
    pub acceleration_threshold: f64,
    /// IMU: subtract gravity (in the IMU frame, from the measured orientation) before use
    /// (`_remove_gravitational_acceleration`).
    #[cfg_attr(feature = "serde", serde(default))]
    pub remove_gravity: bool,
    /// Frame of the sensor (IMU frame, odometry child frame); `None`: `base_link`.
    #[cfg_attr(feature = "serde", serde(default))]
    pub frame: Option<String>,
    /// Frame a pose is expressed in (odometry `frame_id`); `None`: the world frame.
    #[cfg_attr(feature = "serde", serde(default))]
    pub reference_frame: Option<String>,
    /// How an IMU's mount rotation is removed from its orientation.
    #[cfg_attr(feature = "serde", serde(default))]
    pub orientation_mount: OrientationMount,
    /// Physical limits a measured value must respect; a part beyond them is refused with
    /// [`Error::Implausible`]. [`SensorConfig::new`] sets [`Plausibility::default`];
    /// [`crate::yaml::from_ros_yaml`] sets [`Plausibility::NONE`] (robot_localization has none).
    #[cfg_attr(feature = "serde", serde(default))]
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
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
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
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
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

/// The default of a gate read from a config file: off.
#[cfg(feature = "serde")]
fn no_gate() -> f64 {
    f64::INFINITY
}
