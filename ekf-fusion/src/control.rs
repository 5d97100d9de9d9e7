//! Control input: commanded body velocities that shape the prediction (robot_localization's
//! `use_control`).
//!
//! For each enabled axis `k` (vx vy vz vroll vpitch vyaw), with command `u` and state velocity
//! `v`: `e = u − v`; the set-point is `u` when `|e| ≤ |u| + 0.01`, else 0; the axis decelerates when
//! `|set-point| < |v|`; the acceleration is `clamp(gain·e, −limit, limit)` with the deceleration gain
//! and limit when decelerating. A command older than `timeout` counts as zero. Linear axes replace
//! the acceleration state, angular axes add `a·Δ` to the angular velocity.

use crate::error::{Error, Result};
use crate::state::{LINEAR_VELOCITY, StateVector};
use nalgebra::Vector6;

/// Control settings (`use_control`, `control_config`, limits, gains, `control_timeout`).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct ControlConfig {
    /// Axes the command acts on: vx vy vz vroll vpitch vyaw (`control_config`).
    pub axes: [bool; 6],
    /// A command older than this (s) is treated as zero (`control_timeout`). robot_localization's
    /// code default is 0.0, which makes every command time out at once; ours is 0.2 s, the value
    /// its documentation gives.
    pub timeout: f64,
    /// Acceleration limits per axis (m/s², rad/s²), ≥ 0.
    pub acceleration_limits: [f64; 6],
    /// Deceleration limits per axis, ≥ 0.
    pub deceleration_limits: [f64; 6],
    /// Acceleration gains per axis (1/s), ≥ 0.
    pub acceleration_gains: [f64; 6],
    /// Deceleration gains per axis (1/s), ≥ 0.
    pub deceleration_gains: [f64; 6],
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            axes: [false; 6],
            timeout: 0.2,
            acceleration_limits: [1.0; 6],
            deceleration_limits: [1.0; 6],
            acceleration_gains: [1.0; 6],
            deceleration_gains: [1.0; 6],
        }
    }
}

impl ControlConfig {
    /// Checks that limits, gains and the timeout are finite and non-negative.
    pub fn validate(&self) -> Result<()> {
        let groups = [
            ("acceleration_limits", self.acceleration_limits),
            ("deceleration_limits", self.deceleration_limits),
            ("acceleration_gains", self.acceleration_gains),
            ("deceleration_gains", self.deceleration_gains),
        ];
        for (key, values) in groups {
            if let Some(v) = values.iter().find(|v| !v.is_finite() || **v < 0.0) {
                return Err(Error::Config {
                    key: key.into(),
                    reason: format!("{v} is not a finite, non-negative number"),
                });
            }
        }
        if !self.timeout.is_finite() || self.timeout < 0.0 {
            return Err(Error::Config {
                key: "control_timeout".into(),
                reason: format!("{} is not a finite, non-negative time", self.timeout),
            });
        }
        Ok(())
    }

    /// The acceleration the command produces for the current state, at time `now`.
    ///
    /// `command` is `None` when no command was ever received; `disabled` masks axes that another
    /// input measures (an IMU fusing that linear acceleration).
    pub fn acceleration(
        &self,
        state: &StateVector,
        command: Option<&VelocityCommand>,
        now: f64,
        disabled: [bool; 6],
    ) -> ControlAcceleration {
        let mut out = ControlAcceleration::NONE;
        let timed_out = command.is_none_or(|c| now - c.stamp >= self.timeout);
        for k in 0..6 {
            if !self.axes[k] || disabled[k] {
                continue;
            }
            let u = if timed_out {
                0.0
            } else {
                command.map_or(0.0, |c| c.velocity[k])
            };
            let v = state[LINEAR_VELOCITY + k];
            let error = u - v;
            let set_point = if error.abs() <= u.abs() + 0.01 {
                u
            } else {
                0.0
            };
            let (gain, limit) = if set_point.abs() < v.abs() {
                (self.deceleration_gains[k], self.deceleration_limits[k])
            } else {
                (self.acceleration_gains[k], self.acceleration_limits[k])
            };
            out.axes[k] = true;
            out.values[k] = (gain * error).clamp(-limit, limit);
        }
        out
    }
}

/// A commanded body velocity (`cmd_vel`): vx vy vz (m/s), vroll vpitch vyaw (rad/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityCommand {
    /// Time the command was issued (s).
    pub stamp: f64,
    /// Commanded velocities.
    pub velocity: Vector6<f64>,
}

/// Accelerations applied by the control input during one prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlAcceleration {
    /// Axes with a control acceleration: vx vy vz vroll vpitch vyaw.
    pub axes: [bool; 6],
    /// The accelerations (m/s², rad/s²).
    pub values: [f64; 6],
}

impl ControlAcceleration {
    /// No control.
    pub const NONE: ControlAcceleration = ControlAcceleration {
        axes: [false; 6],
        values: [0.0; 6],
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accelerates_towards_command_with_limit() {
        let cfg = ControlConfig {
            axes: [true, false, false, false, false, true],
            acceleration_limits: [1.0, 1.0, 1.0, 1.0, 1.0, 0.5],
            acceleration_gains: [2.0; 6],
            ..ControlConfig::default()
        };
        let x = StateVector::zeros();
        let cmd = VelocityCommand {
            stamp: 0.0,
            velocity: Vector6::new(0.3, 0.0, 0.0, 0.0, 0.0, 1.0),
        };
        let a = cfg.acceleration(&x, Some(&cmd), 0.1, [false; 6]);
        assert_eq!(a.axes, [true, false, false, false, false, true]);
        assert!((a.values[0] - 0.6).abs() < 1e-12);
        assert!((a.values[5] - 0.5).abs() < 1e-12);
        // Timed out: decelerate to zero with the deceleration gain.
        let mut moving = StateVector::zeros();
        moving[LINEAR_VELOCITY] = 1.0;
        let a = cfg.acceleration(&moving, Some(&cmd), 1.0, [false; 6]);
        assert!((a.values[0] + 1.0).abs() < 1e-12);
        // Disabled axis (measured by an IMU).
        let a = cfg.acceleration(
            &x,
            Some(&cmd),
            0.1,
            [true, false, false, false, false, false],
        );
        assert!(!a.axes[0]);
    }
}
