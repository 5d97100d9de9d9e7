//! The PCU's decision logic, free of I/O: modes, watchdog, emergency-stop latch, remote override.

use std::time::Duration;

use crate::command::{CommandLimits, DriveCommand};
use crate::driver::ActuatorSetpoints;
use crate::protocol::pcu::{
    ANGLE_LSB, AckResult, BRAKE_LSB, FaultFlags, HostMessage, Mode, SPEED_LSB, StatusFlags,
};

/// Configuration of the PCU's logic.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct ControllerConfig {
    /// In autonomous mode, the PCU stops the vehicle (speed 0, full brake) and drops to standby
    /// if no valid drive command arrived for this long (200 ms by default).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_impl::seconds"))]
    pub watchdog_timeout: Duration,
    /// Commands outside these limits are refused with [`AckResult::OutOfRange`] (the host clamps
    /// first; this is the second line of defence).
    pub limits: CommandLimits,
    /// Brake applied in standby, 0..1.
    pub standby_brake: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            watchdog_timeout: Duration::from_millis(200),
            limits: CommandLimits::default(),
            standby_brake: 1.0,
        }
    }
}

/// The PCU's state machine. Feed it the host's messages with [`handle`](Self::handle), the
/// remote transceiver with [`set_remote`](Self::set_remote), device faults with
/// [`set_faults`](Self::set_faults), and ask it for the actuator set-points with
/// [`tick`](Self::tick).
///
/// * Standby → Autonomous on `Engage` (refused while the e-stop is latched, the remote
///   transceiver is active, or a device is faulty or silent).
/// * Autonomous → Standby on `Disengage`, on a device fault, or when the watchdog trips.
/// * Any mode → EmergencyStop on `EmergencyStop`; it stays latched until `ClearEmergencyStop`,
///   which returns to Standby (autonomy must be engaged again).
/// * The remote transceiver overrides autonomy: while active its commands drive the vehicle and
///   the host's are refused; when it releases, the PCU returns to Standby. The emergency stop
///   beats the remote transceiver.
#[derive(Debug, Clone)]
pub struct PcuController {
    config: ControllerConfig,
    autonomous: bool,
    estop: bool,
    watchdog_tripped: bool,
    remote: Option<DriveCommand>,
    last_drive: Option<DriveCommand>,
    fed_at: Duration,
    faults: FaultFlags,
    held_steering: f64,
}

impl PcuController {
    /// A controller in standby.
    pub fn new(config: ControllerConfig) -> Self {
        Self {
            config,
            autonomous: false,
            estop: false,
            watchdog_tripped: false,
            remote: None,
            last_drive: None,
            fed_at: Duration::ZERO,
            faults: FaultFlags::default(),
            held_steering: 0.0,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        if self.estop {
            Mode::EmergencyStop
        } else if self.remote.is_some() {
            Mode::RemoteOverride
        } else if self.autonomous {
            Mode::Autonomous
        } else {
            Mode::Standby
        }
    }

    /// The status flags.
    pub fn flags(&self) -> StatusFlags {
        let mut f = StatusFlags::default();
        f.set(StatusFlags::EMERGENCY_STOP_LATCHED, self.estop);
        f.set(StatusFlags::REMOTE_OVERRIDE, self.remote.is_some());
        f.set(StatusFlags::WATCHDOG_TRIPPED, self.watchdog_tripped);
        f
    }

    /// The device faults last reported.
    pub fn faults(&self) -> FaultFlags {
        self.faults
    }

    /// Whether `c` is within the limits plus one LSB of slack, compared in the wire's integer
    /// units (`round(value / LSB)` of both the command and the limit), so the slack is exactly
    /// one LSB at both ends of every range.
    fn within_limits(&self, c: &DriveCommand) -> bool {
        let l = &self.config.limits;
        // Integer-valued doubles: exact comparisons.
        let raw = |v: f64, lsb: f64| (v / lsb).round();
        let within = |v: f64, lsb: f64, lo: f64, hi: f64| {
            v.is_finite() && raw(v, lsb) >= raw(lo, lsb) - 1.0 && raw(v, lsb) <= raw(hi, lsb) + 1.0
        };
        within(c.speed, SPEED_LSB, l.min_speed, l.max_speed)
            && within(
                c.steering_angle,
                ANGLE_LSB,
                -l.max_steering_angle,
                l.max_steering_angle,
            )
            && within(c.brake, BRAKE_LSB, 0.0, l.max_brake)
    }

    /// Handles one host message received at `now`; returns the acknowledgement result, or `None`
    /// for a heartbeat (answered by a status).
    ///
    /// Results, by message and mode (requests are idempotent, so a host may repeat one whose
    /// acknowledgement was lost):
    ///
    /// | message | standby | autonomous | emergency stop | remote override |
    /// |---|---|---|---|---|
    /// | `Drive` | not engaged | accepted, or out of range | e-stop latched | remote override |
    /// | `Engage` | accepted (→ autonomous), or device fault | accepted (no change; the watchdog is not fed) | e-stop latched | remote override |
    /// | `Disengage` | accepted (no change) | accepted (→ standby) | accepted (no change) | accepted (no change) |
    /// | `EmergencyStop` | accepted (→ e-stop) | accepted (→ e-stop) | accepted (stays latched) | accepted (→ e-stop) |
    /// | `ClearEmergencyStop` | accepted (no change) | accepted (no change) | accepted (→ standby, or remote override if the transceiver is active) | accepted (no change) |
    ///
    /// Requests that can only make the vehicle safer (disengage, emergency stop) are never
    /// refused.
    pub fn handle(&mut self, message: &HostMessage, now: Duration) -> Option<AckResult> {
        self.run_watchdog(now);
        let result = match message {
            HostMessage::Heartbeat => return None,
            HostMessage::EmergencyStop => {
                self.estop = true;
                self.autonomous = false;
                AckResult::Accepted
            }
            HostMessage::ClearEmergencyStop => {
                self.estop = false;
                AckResult::Accepted
            }
            HostMessage::Disengage => {
                self.autonomous = false;
                AckResult::Accepted
            }
            _ if self.estop => AckResult::EmergencyStopLatched,
            _ if self.remote.is_some() => AckResult::RemoteOverride,
            HostMessage::Engage => {
                if !self.faults.is_empty() {
                    AckResult::DeviceFault
                } else {
                    if !self.autonomous {
                        self.autonomous = true;
                        self.watchdog_tripped = false;
                        self.last_drive = None;
                        self.fed_at = now;
                    }
                    AckResult::Accepted
                }
            }
            HostMessage::Drive(c) => {
                if !self.autonomous {
                    AckResult::NotEngaged
                } else if !self.within_limits(c) {
                    AckResult::OutOfRange
                } else {
                    self.last_drive = Some(*c);
                    self.fed_at = now;
                    AckResult::Accepted
                }
            }
        };
        Some(result)
    }

    /// The remote transceiver takes over (`Some(command)`, updated as it changes) or releases
    /// (`None`).
    pub fn set_remote(&mut self, command: Option<DriveCommand>) {
        if command.is_some() {
            self.autonomous = false;
        }
        self.remote = command;
    }

    /// Updates the device faults; a fault in autonomous mode drops to standby.
    pub fn set_faults(&mut self, faults: FaultFlags) {
        self.faults = faults;
        if !faults.is_empty() {
            self.autonomous = false;
        }
    }

    /// Records the steering angle measured by the EPS (held when not driving).
    pub fn set_measured_steering(&mut self, angle: f64) {
        if angle.is_finite() {
            self.held_steering = angle;
        }
    }

    fn run_watchdog(&mut self, now: Duration) {
        if self.mode() == Mode::Autonomous
            && now.saturating_sub(self.fed_at) >= self.config.watchdog_timeout
        {
            self.autonomous = false;
            self.watchdog_tripped = true;
            self.last_drive = None;
        }
    }

    /// Runs the watchdog and returns the set-points for the devices at `now`.
    pub fn tick(&mut self, now: Duration) -> ActuatorSetpoints {
        self.run_watchdog(now);
        let limits = self.config.limits;
        // max/min rather than clamp: a misconfigured limit must not panic the PCU.
        let clamp = |c: DriveCommand| ActuatorSetpoints {
            speed: c.speed.max(limits.min_speed).min(limits.max_speed),
            steering_angle: c
                .steering_angle
                .max(-limits.max_steering_angle)
                .min(limits.max_steering_angle),
            brake: c.brake.max(0.0).min(limits.max_brake),
            enable: true,
        };
        match self.mode() {
            Mode::EmergencyStop => ActuatorSetpoints::safe(self.held_steering),
            Mode::RemoteOverride => self
                .remote
                .map(clamp)
                .unwrap_or(ActuatorSetpoints::safe(self.held_steering)),
            Mode::Autonomous => match self.last_drive {
                Some(c) => clamp(c),
                // Engaged but no command yet: hold still, brake released only by a command.
                None => ActuatorSetpoints {
                    enable: true,
                    ..ActuatorSetpoints::safe(self.held_steering)
                },
            },
            Mode::Standby => ActuatorSetpoints {
                brake: if self.watchdog_tripped {
                    1.0
                } else {
                    self.config.standby_brake
                },
                ..ActuatorSetpoints::safe(self.held_steering)
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    fn engaged() -> PcuController {
        let mut c = PcuController::new(ControllerConfig::default());
        assert_eq!(
            c.handle(&HostMessage::Engage, Duration::ZERO),
            Some(AckResult::Accepted)
        );
        c
    }

    #[test]
    fn watchdog_trips_exactly_at_the_timeout() {
        let mut c = engaged();
        let go = DriveCommand::new(0.8, 0.1, 0.0);
        assert_eq!(
            c.handle(&HostMessage::Drive(go), 10 * MS),
            Some(AckResult::Accepted)
        );
        let sp = c.tick(209 * MS);
        assert_eq!(c.mode(), Mode::Autonomous);
        assert_eq!(sp.speed, 0.8);
        // 200 ms after the last valid command: stop.
        let sp = c.tick(210 * MS);
        assert_eq!(c.mode(), Mode::Standby);
        assert!(c.flags().contains(StatusFlags::WATCHDOG_TRIPPED));
        assert_eq!((sp.speed, sp.brake, sp.enable), (0.0, 1.0, false));
        // Commands after the trip are refused until re-engaged.
        assert_eq!(
            c.handle(&HostMessage::Drive(go), 211 * MS),
            Some(AckResult::NotEngaged)
        );
    }

    #[test]
    fn watchdog_counts_from_engage_when_no_command_arrives() {
        let mut c = engaged();
        c.tick(199 * MS);
        assert_eq!(c.mode(), Mode::Autonomous);
        c.tick(200 * MS);
        assert_eq!(c.mode(), Mode::Standby);
    }

    #[test]
    fn refused_commands_do_not_feed_the_watchdog() {
        let mut c = engaged();
        let bad = DriveCommand::new(5.0, 0.0, 0.0);
        assert_eq!(
            c.handle(&HostMessage::Drive(bad), 100 * MS),
            Some(AckResult::OutOfRange)
        );
        c.tick(200 * MS);
        assert_eq!(c.mode(), Mode::Standby);
    }

    #[test]
    fn emergency_stop_is_latched_until_cleared() {
        let mut c = engaged();
        c.handle(&HostMessage::Drive(DriveCommand::new(1.0, 0.0, 0.0)), MS);
        c.handle(&HostMessage::EmergencyStop, 2 * MS);
        for msg in [
            HostMessage::Engage,
            HostMessage::Drive(DriveCommand::new(1.0, 0.0, 0.0)),
        ] {
            assert_eq!(
                c.handle(&msg, 3 * MS),
                Some(AckResult::EmergencyStopLatched)
            );
            let sp = c.tick(3 * MS);
            assert_eq!((sp.speed, sp.brake), (0.0, 1.0));
        }
        // A disengage can only make the vehicle safer: accepted, and the stop stays latched.
        assert_eq!(
            c.handle(&HostMessage::Disengage, 3 * MS),
            Some(AckResult::Accepted)
        );
        assert_eq!(c.mode(), Mode::EmergencyStop);
        assert_eq!(
            c.handle(&HostMessage::ClearEmergencyStop, 4 * MS),
            Some(AckResult::Accepted)
        );
        assert_eq!(c.mode(), Mode::Standby);
        assert_eq!(
            c.handle(&HostMessage::Engage, 5 * MS),
            Some(AckResult::Accepted)
        );
    }

    #[test]
    fn the_remote_transceiver_overrides_autonomy() {
        let mut c = engaged();
        c.handle(&HostMessage::Drive(DriveCommand::new(1.0, 0.0, 0.0)), MS);
        c.set_remote(Some(DriveCommand::new(0.3, -0.2, 0.0)));
        assert_eq!(c.mode(), Mode::RemoteOverride);
        assert_eq!(
            c.handle(
                &HostMessage::Drive(DriveCommand::new(1.0, 0.0, 0.0)),
                2 * MS
            ),
            Some(AckResult::RemoteOverride)
        );
        let sp = c.tick(500 * MS); // no watchdog on the remote's commands
        assert_eq!((sp.speed, sp.steering_angle), (0.3, -0.2));
        c.handle(&HostMessage::EmergencyStop, 501 * MS);
        assert_eq!(c.tick(502 * MS).speed, 0.0);
        c.handle(&HostMessage::ClearEmergencyStop, 503 * MS);
        assert_eq!(c.mode(), Mode::RemoteOverride);
        c.set_remote(None);
        assert_eq!(c.mode(), Mode::Standby);
    }

    #[test]
    fn device_faults_refuse_and_end_autonomy() {
        let mut c = engaged();
        c.set_faults(FaultFlags::EPS_TIMEOUT);
        assert_eq!(c.mode(), Mode::Standby);
        assert_eq!(
            c.handle(&HostMessage::Engage, MS),
            Some(AckResult::DeviceFault)
        );
        c.set_faults(FaultFlags::default());
        assert_eq!(
            c.handle(&HostMessage::Engage, 2 * MS),
            Some(AckResult::Accepted)
        );
    }
}
