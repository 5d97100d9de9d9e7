//! A vehicle lifecycle modelled on ros2_control's hardware interface.
//!
//! ```text
//!                 configure            activate
//!  Unconfigured ───────────▶ Inactive ──────────▶ Active ──┐ read / write loop
//!       ▲        ◀─────────      ▲    ◀──────────    │  ◀──┘
//!       │          cleanup       │     deactivate    │
//!       │                        └─── read ──┘       │ error in any callback
//!       │  on_error succeeds                         ▼
//!       └──────────────────────────────────────── ErrorState ── on_error fails ──▶ Finalized
//! ```
//!
//! * `configure`: open ports, check the devices answer; states may be read, no command is sent.
//! * `activate`: engage the vehicle (brakes released by the vehicle, commands follow).
//! * `read` / `write`: the cyclic loop; `write` only while active.
//! * `deactivate`: disengage, the vehicle stops and holds its brake.
//! * Any failing callback moves to the error state and calls [`HardwareInterface::on_error`],
//!   which must bring the hardware to a safe state; if that works the manager returns to
//!   `Unconfigured` (the device can be configured again), otherwise it is `Finalized`.

/// Where a managed piece of hardware is in its lifecycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum LifecycleState {
    /// Created, no communication yet.
    Unconfigured,
    /// Communicating; states readable, commands not sent.
    Inactive,
    /// Commands are sent.
    Active,
    /// A callback failed; [`HardwareInterface::on_error`] is running.
    ErrorState,
    /// Unrecoverable: `on_error` failed too.
    Finalized,
}

/// The transitions a [`Lifecycle`] accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Transition {
    /// Unconfigured → Inactive.
    Configure,
    /// Inactive → Active.
    Activate,
    /// Active → Inactive.
    Deactivate,
    /// Inactive → Unconfigured.
    Cleanup,
    /// A cyclic read (Inactive or Active).
    Read,
    /// A cyclic write (Active only).
    Write,
}

/// The callbacks a piece of hardware implements to be managed by a [`Lifecycle`].
pub trait HardwareInterface {
    /// The hardware's error.
    type Error: crate::HalError;

    /// Establishes communication (Unconfigured → Inactive).
    fn on_configure(&mut self) -> Result<(), Self::Error>;
    /// Starts accepting commands (Inactive → Active).
    fn on_activate(&mut self) -> Result<(), Self::Error>;
    /// Stops accepting commands, leaving the hardware safe (Active → Inactive).
    fn on_deactivate(&mut self) -> Result<(), Self::Error>;
    /// Releases communication (Inactive → Unconfigured).
    fn on_cleanup(&mut self) -> Result<(), Self::Error>;
    /// Brings the hardware to a safe state after a failure.
    fn on_error(&mut self) -> Result<(), Self::Error>;
    /// Reads the hardware's states; `now` is the current time, s, `period` the time since the
    /// last cycle, s.
    fn read(&mut self, now: f64, period: f64) -> Result<(), Self::Error>;
    /// Writes the commands.
    fn write(&mut self, now: f64, period: f64) -> Result<(), Self::Error>;
}

/// Errors of a [`Lifecycle`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LifecycleError<E: std::error::Error + 'static> {
    /// The transition is not allowed from the current state.
    #[error("{transition:?} is not allowed in state {state:?}")]
    InvalidTransition {
        /// The state the manager was in.
        state: LifecycleState,
        /// The transition requested.
        transition: Transition,
    },
    /// A callback failed; the manager is now in `state` (after `on_error`).
    #[error("{transition:?} failed, now {state:?}: {source}")]
    Hardware {
        /// The callback that failed.
        transition: Transition,
        /// The state after error handling (`Unconfigured` or `Finalized`).
        state: LifecycleState,
        /// The hardware's error.
        #[source]
        source: E,
    },
}

impl<E: crate::HalError + 'static> crate::HalError for LifecycleError<E> {
    fn kind(&self) -> crate::ErrorKind {
        match self {
            LifecycleError::InvalidTransition { .. } => crate::ErrorKind::InvalidState,
            LifecycleError::Hardware { source, .. } => source.kind(),
        }
    }
}

/// Owns a piece of hardware and enforces the lifecycle (unique ownership, as in ros2_control:
/// nothing else can talk to the hardware behind the manager's back).
#[derive(Debug)]
pub struct Lifecycle<H> {
    hardware: H,
    state: LifecycleState,
}

impl<H: HardwareInterface> Lifecycle<H>
where
    H::Error: 'static,
{
    /// Takes ownership of `hardware`, in state `Unconfigured`.
    pub fn new(hardware: H) -> Self {
        Self {
            hardware,
            state: LifecycleState::Unconfigured,
        }
    }

    /// The current state.
    pub fn state(&self) -> LifecycleState {
        self.state
    }

    /// Read access to the hardware (for its states).
    pub fn hardware(&self) -> &H {
        &self.hardware
    }

    /// Write access to the hardware, for setting commands before [`write`](Self::write).
    /// Returns `None` unless the hardware is active.
    pub fn hardware_mut(&mut self) -> Option<&mut H> {
        (self.state == LifecycleState::Active).then_some(&mut self.hardware)
    }

    /// Gives the hardware back.
    pub fn into_inner(self) -> H {
        self.hardware
    }

    /// Unconfigured → Inactive.
    pub fn configure(&mut self) -> Result<(), LifecycleError<H::Error>> {
        self.transition(
            Transition::Configure,
            LifecycleState::Unconfigured,
            LifecycleState::Inactive,
            H::on_configure,
        )
    }

    /// Inactive → Active.
    pub fn activate(&mut self) -> Result<(), LifecycleError<H::Error>> {
        self.transition(
            Transition::Activate,
            LifecycleState::Inactive,
            LifecycleState::Active,
            H::on_activate,
        )
    }

    /// Active → Inactive.
    pub fn deactivate(&mut self) -> Result<(), LifecycleError<H::Error>> {
        self.transition(
            Transition::Deactivate,
            LifecycleState::Active,
            LifecycleState::Inactive,
            H::on_deactivate,
        )
    }

    /// Inactive → Unconfigured.
    pub fn cleanup(&mut self) -> Result<(), LifecycleError<H::Error>> {
        self.transition(
            Transition::Cleanup,
            LifecycleState::Inactive,
            LifecycleState::Unconfigured,
            H::on_cleanup,
        )
    }

    /// One cyclic read (Inactive or Active).
    pub fn read(&mut self, now: f64, period: f64) -> Result<(), LifecycleError<H::Error>> {
        match self.state {
            LifecycleState::Inactive | LifecycleState::Active => {
                let result = self.hardware.read(now, period);
                self.settle(Transition::Read, self.state, result)
            }
            state => Err(LifecycleError::InvalidTransition {
                state,
                transition: Transition::Read,
            }),
        }
    }

    /// One cyclic write (Active only).
    pub fn write(&mut self, now: f64, period: f64) -> Result<(), LifecycleError<H::Error>> {
        if self.state != LifecycleState::Active {
            return Err(LifecycleError::InvalidTransition {
                state: self.state,
                transition: Transition::Write,
            });
        }
        let result = self.hardware.write(now, period);
        self.settle(Transition::Write, LifecycleState::Active, result)
    }

    fn transition(
        &mut self,
        transition: Transition,
        from: LifecycleState,
        to: LifecycleState,
        callback: fn(&mut H) -> Result<(), H::Error>,
    ) -> Result<(), LifecycleError<H::Error>> {
        if self.state != from {
            return Err(LifecycleError::InvalidTransition {
                state: self.state,
                transition,
            });
        }
        let result = callback(&mut self.hardware);
        self.settle(transition, to, result)
    }

    fn settle(
        &mut self,
        transition: Transition,
        on_success: LifecycleState,
        result: Result<(), H::Error>,
    ) -> Result<(), LifecycleError<H::Error>> {
        match result {
            Ok(()) => {
                self.state = on_success;
                Ok(())
            }
            Err(source) => {
                self.state = LifecycleState::ErrorState;
                self.state = match self.hardware.on_error() {
                    Ok(()) => LifecycleState::Unconfigured,
                    Err(_) => LifecycleState::Finalized,
                };
                Err(LifecycleError::Hardware {
                    transition,
                    state: self.state,
                    source,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ErrorKind;

    #[derive(Default)]
    struct Mock {
        calls: Vec<&'static str>,
        fail: Option<&'static str>,
        fail_on_error: bool,
    }

    impl Mock {
        fn call(&mut self, name: &'static str) -> Result<(), ErrorKind> {
            self.calls.push(name);
            if self.fail == Some(name) {
                Err(ErrorKind::LinkLost)
            } else {
                Ok(())
            }
        }
    }

    impl HardwareInterface for Mock {
        type Error = ErrorKind;
        fn on_configure(&mut self) -> Result<(), ErrorKind> {
            self.call("configure")
        }
        fn on_activate(&mut self) -> Result<(), ErrorKind> {
            self.call("activate")
        }
        fn on_deactivate(&mut self) -> Result<(), ErrorKind> {
            self.call("deactivate")
        }
        fn on_cleanup(&mut self) -> Result<(), ErrorKind> {
            self.call("cleanup")
        }
        fn on_error(&mut self) -> Result<(), ErrorKind> {
            self.calls.push("error");
            if self.fail_on_error {
                Err(ErrorKind::Io)
            } else {
                Ok(())
            }
        }
        fn read(&mut self, _: f64, _: f64) -> Result<(), ErrorKind> {
            self.call("read")
        }
        fn write(&mut self, _: f64, _: f64) -> Result<(), ErrorKind> {
            self.call("write")
        }
    }

    const T: f64 = 0.01;

    #[test]
    fn follows_the_ros2_control_state_machine() {
        let mut lc = Lifecycle::new(Mock::default());
        assert!(matches!(
            lc.write(T, T),
            Err(LifecycleError::InvalidTransition { .. })
        ));
        assert!(matches!(
            lc.activate(),
            Err(LifecycleError::InvalidTransition { .. })
        ));
        lc.configure().unwrap();
        assert_eq!(lc.state(), LifecycleState::Inactive);
        lc.read(T, T).unwrap();
        assert!(lc.hardware_mut().is_none());
        assert!(lc.write(T, T).is_err());
        lc.activate().unwrap();
        assert!(lc.hardware_mut().is_some());
        lc.read(T, T).unwrap();
        lc.write(T, T).unwrap();
        lc.deactivate().unwrap();
        lc.cleanup().unwrap();
        assert_eq!(lc.state(), LifecycleState::Unconfigured);
        assert_eq!(
            lc.hardware().calls,
            [
                "configure",
                "read",
                "activate",
                "read",
                "write",
                "deactivate",
                "cleanup"
            ]
        );
    }

    #[test]
    fn a_failed_read_goes_through_on_error() {
        let mut lc = Lifecycle::new(Mock::default());
        lc.configure().unwrap();
        lc.activate().unwrap();
        lc.hardware_mut().unwrap().fail = Some("read");
        let err = lc.read(T, T).unwrap_err();
        assert_eq!(crate::HalError::kind(&err), ErrorKind::LinkLost);
        assert_eq!(lc.state(), LifecycleState::Unconfigured);
        assert_eq!(lc.hardware().calls.last(), Some(&"error"));
    }

    #[test]
    fn a_failed_on_error_finalizes() {
        let mut lc = Lifecycle::new(Mock {
            fail: Some("configure"),
            fail_on_error: true,
            ..Mock::default()
        });
        assert!(matches!(
            lc.configure(),
            Err(LifecycleError::Hardware {
                state: LifecycleState::Finalized,
                ..
            })
        ));
        assert_eq!(lc.state(), LifecycleState::Finalized);
        assert!(lc.configure().is_err());
    }
}
