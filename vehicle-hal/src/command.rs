//! Drive commands and the limits every command is clamped to before it leaves the host.

use std::time::Duration;

use crate::clock::to_duration;

/// A drive command in physical units (REP-103: positive steering turns left).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveCommand {
    /// Longitudinal speed set-point of the rear axle, m/s (negative = reverse).
    pub speed: f64,
    /// Front-wheel steering angle δ, rad (positive = left).
    pub steering_angle: f64,
    /// Brake demand as a fraction of full brake force, 0 (released) to 1 (full).
    pub brake: f64,
}

impl DriveCommand {
    /// A command from its three components.
    pub const fn new(speed: f64, steering_angle: f64, brake: f64) -> Self {
        Self {
            speed,
            steering_angle,
            brake,
        }
    }

    /// Zero speed, straight wheels, full brake: what every safety reaction sends.
    pub const STOP: DriveCommand = DriveCommand::new(0.0, 0.0, 1.0);
}

/// Which component of a command was invalid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CommandField {
    /// [`DriveCommand::speed`].
    Speed,
    /// [`DriveCommand::steering_angle`].
    SteeringAngle,
    /// [`DriveCommand::brake`].
    Brake,
}

impl core::fmt::Display for CommandField {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            CommandField::Speed => "speed",
            CommandField::SteeringAngle => "steering angle",
            CommandField::Brake => "brake",
        })
    }
}

/// Errors of command validation.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CommandError {
    /// A component is NaN or infinite; such a command is never clamped into something "valid".
    #[error("{field} is {value}, not a finite number")]
    NotFinite {
        /// The component.
        field: CommandField,
        /// Its value.
        value: f64,
    },
    /// The limits themselves are inconsistent.
    #[error("invalid limit {name} = {value}: {reason}")]
    InvalidLimit {
        /// Name of the limit.
        name: &'static str,
        /// Its value.
        value: f64,
        /// Why it is invalid.
        reason: &'static str,
    },
}

impl crate::HalError for CommandError {
    fn kind(&self) -> crate::ErrorKind {
        match self {
            CommandError::NotFinite { .. } => crate::ErrorKind::OutOfRange,
            CommandError::InvalidLimit { .. } => crate::ErrorKind::Config,
        }
    }
}

/// The envelope a command must stay in. Defaults are this vehicle's numbers (NOTES):
/// 0 ≤ v ≤ 1 m/s, |δ| ≤ 0.6 rad, |δ̇| ≤ 0.42 rad/s, brake 0..1.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct CommandLimits {
    /// Lowest speed set-point, m/s (0 forbids reversing).
    pub min_speed: f64,
    /// Highest speed set-point, m/s.
    pub max_speed: f64,
    /// Largest steering angle magnitude, rad.
    pub max_steering_angle: f64,
    /// Largest steering rate magnitude, rad/s (the paper's 0.42, whose unit it omits).
    pub max_steering_rate: f64,
    /// Largest brake demand, fraction of full force (≤ 1).
    pub max_brake: f64,
}

impl Default for CommandLimits {
    fn default() -> Self {
        Self {
            min_speed: 0.0,
            max_speed: 1.0,
            max_steering_angle: 0.6,
            max_steering_rate: 0.42,
            max_brake: 1.0,
        }
    }
}

impl CommandLimits {
    /// Checks that the limits are finite and ordered.
    pub fn validate(&self) -> Result<(), CommandError> {
        let check = |name, value: f64, ok: bool, reason| {
            if value.is_finite() && ok {
                Ok(())
            } else {
                Err(CommandError::InvalidLimit {
                    name,
                    value,
                    reason,
                })
            }
        };
        check(
            "min_speed",
            self.min_speed,
            self.min_speed <= self.max_speed,
            "must be finite and ≤ max_speed",
        )?;
        check("max_speed", self.max_speed, true, "must be finite")?;
        check(
            "max_steering_angle",
            self.max_steering_angle,
            self.max_steering_angle >= 0.0,
            "must be finite and ≥ 0",
        )?;
        check(
            "max_steering_rate",
            self.max_steering_rate,
            self.max_steering_rate > 0.0,
            "must be finite and > 0",
        )?;
        check(
            "max_brake",
            self.max_brake,
            (0.0..=1.0).contains(&self.max_brake),
            "must lie in [0, 1]",
        )
    }

    /// Rejects non-finite components, then clamps each component into the envelope
    /// (the steering rate is not applied here: it needs time, see [`CommandLimiter`]).
    ///
    /// ## Errors
    /// [`CommandError::NotFinite`] for a NaN or infinite component, [`CommandError::InvalidLimit`]
    /// if the limits themselves are invalid.
    pub fn clamp(&self, command: DriveCommand) -> Result<DriveCommand, CommandError> {
        self.validate()?;
        check_finite(command)?;
        Ok(DriveCommand {
            speed: command.speed.clamp(self.min_speed, self.max_speed),
            steering_angle: command
                .steering_angle
                .clamp(-self.max_steering_angle, self.max_steering_angle),
            brake: command.brake.clamp(0.0, self.max_brake),
        })
    }
}

/// Rejects NaN and infinite components.
pub fn check_finite(command: DriveCommand) -> Result<(), CommandError> {
    for (field, value) in [
        (CommandField::Speed, command.speed),
        (CommandField::SteeringAngle, command.steering_angle),
        (CommandField::Brake, command.brake),
    ] {
        if !value.is_finite() {
            return Err(CommandError::NotFinite { field, value });
        }
    }
    Ok(())
}

/// Clamps commands to [`CommandLimits`], including the steering rate between consecutive
/// commands: `|δ_k − δ_{k−1}| ≤ δ̇_max · (t_k − t_{k−1})`.
#[derive(Debug, Clone)]
pub struct CommandLimiter {
    limits: CommandLimits,
    last: Option<(f64, Duration)>,
}

impl CommandLimiter {
    /// A limiter with no history (the first command is limited in angle only).
    pub fn new(limits: CommandLimits) -> Result<Self, CommandError> {
        limits.validate()?;
        Ok(Self { limits, last: None })
    }

    /// The limits in force.
    pub fn limits(&self) -> &CommandLimits {
        &self.limits
    }

    /// Sets the steering angle the next command's rate limit starts from (for example the
    /// measured angle reported by the vehicle), or forgets the history with `None`.
    /// `now` is in seconds.
    pub fn reset(&mut self, steering_angle: Option<f64>, now: f64) {
        let now = to_duration(now);
        self.last = steering_angle.filter(|a| a.is_finite()).map(|a| {
            (
                a.clamp(
                    -self.limits.max_steering_angle,
                    self.limits.max_steering_angle,
                ),
                now,
            )
        });
    }

    /// Clamps `command` issued at time `now` (s; rounded to whole nanoseconds, as every deadline
    /// in the crate). A command that does not move time forward (`now` ≤ the previous command's
    /// time) may not change the steering angle at all.
    pub fn limit(&mut self, command: DriveCommand, now: f64) -> Result<DriveCommand, CommandError> {
        let now = to_duration(now);
        let mut out = self.limits.clamp(command)?;
        if let Some((previous, t)) = self.last {
            let dt = now.saturating_sub(t).as_secs_f64();
            let step = self.limits.max_steering_rate * dt;
            out.steering_angle = out.steering_angle.clamp(previous - step, previous + step);
        }
        self.last = Some((
            out.steering_angle,
            now.max(self.last.map_or(now, |(_, t)| t)),
        ));
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamps_to_the_envelope_and_rejects_nan() {
        let l = CommandLimits::default();
        let c = l.clamp(DriveCommand::new(3.0, -1.0, 2.0)).unwrap();
        assert_eq!(c, DriveCommand::new(1.0, -0.6, 1.0));
        let c = l.clamp(DriveCommand::new(-0.5, 0.1, -1.0)).unwrap();
        assert_eq!(c, DriveCommand::new(0.0, 0.1, 0.0));
        assert!(matches!(
            l.clamp(DriveCommand::new(f64::NAN, 0.0, 0.0)),
            Err(CommandError::NotFinite {
                field: CommandField::Speed,
                ..
            })
        ));
        assert!(matches!(
            l.clamp(DriveCommand::new(0.0, 0.0, f64::INFINITY)),
            Err(CommandError::NotFinite {
                field: CommandField::Brake,
                ..
            })
        ));
    }

    #[test]
    fn steering_rate_is_limited_between_commands() {
        let mut lim = CommandLimiter::new(CommandLimits::default()).unwrap();
        let t0 = 1.0;
        let c = lim.limit(DriveCommand::new(0.5, 0.0, 0.0), t0).unwrap();
        assert_eq!(c.steering_angle, 0.0);
        // 100 ms later at most 0.042 rad.
        let c = lim
            .limit(DriveCommand::new(0.5, 0.6, 0.0), t0 + 0.1)
            .unwrap();
        assert!((c.steering_angle - 0.042).abs() < 1e-12);
        // Same instant: no change allowed.
        let c = lim
            .limit(DriveCommand::new(0.5, -0.6, 0.0), t0 + 0.1)
            .unwrap();
        assert!((c.steering_angle - 0.042).abs() < 1e-12);
    }

    #[test]
    fn invalid_limits_are_rejected() {
        let l = CommandLimits {
            max_brake: 1.5,
            ..CommandLimits::default()
        };
        assert!(matches!(
            CommandLimiter::new(l),
            Err(CommandError::InvalidLimit {
                name: "max_brake",
                ..
            })
        ));
        let l = CommandLimits {
            min_speed: 2.0,
            ..CommandLimits::default()
        };
        assert!(l.validate().is_err());
    }
}
