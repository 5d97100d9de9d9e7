//! This vehicle as one lifecycle-managed system: the PCU and the encoder board together, like a
//! ros2_control `SystemInterface` with command interfaces (speed, steering, brake) and state
//! interfaces (PCU status, wheel counts).
//!
//! It is also the template for another vehicle: compose its drivers, implement
//! [`HardwareInterface`] by delegating, and map each driver's error into one enum.

use crate::clock::Clock;
use crate::command::DriveCommand;
use crate::driver::{Connector, EncoderBoard, EncoderError, PcuDriver, PcuError};
use crate::hardware::{EncoderSample, WheelEncoders};
use crate::lifecycle::HardwareInterface;
use crate::protocol::pcu::PcuStatus;
use crate::{ErrorKind, HalError};

/// Errors of [`VehicleSystem`]: which device failed, and why.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SystemError {
    /// The PCU link failed.
    #[error("PCU: {0}")]
    Pcu(#[from] PcuError),
    /// The encoder board failed.
    #[error("encoder board: {0}")]
    Encoders(#[from] EncoderError),
}

impl HalError for SystemError {
    fn kind(&self) -> ErrorKind {
        match self {
            SystemError::Pcu(e) => e.kind(),
            SystemError::Encoders(e) => e.kind(),
        }
    }
}

/// The PCU and the encoder board under one lifecycle.
///
/// * `on_configure` opens both ports.
/// * `on_activate` requires the encoder board to be streaming (the Uno boots for 1–2 s after its
///   port is opened), then engages the PCU.
/// * `read` polls the PCU (fails on link loss) and takes the newest encoder sample; while active,
///   a silent encoder board is an error too (odometry would be blind).
/// * `write` sends the command set with [`set_command`](Self::set_command).
/// * `on_deactivate` and `on_error` disengage (the PCU brakes).
pub struct VehicleSystem<P: Connector, E: Connector, C: Clock> {
    pcu: PcuDriver<P, C>,
    encoders: EncoderBoard<E, C>,
    latest: Option<EncoderSample>,
    active: bool,
}

impl<P: Connector, E: Connector, C: Clock> VehicleSystem<P, E, C> {
    /// Composes the two drivers.
    pub fn new(pcu: PcuDriver<P, C>, encoders: EncoderBoard<E, C>) -> Self {
        Self {
            pcu,
            encoders,
            latest: None,
            active: false,
        }
    }

    /// Sets the command each `write` sends (the command interface).
    pub fn set_command(&mut self, command: DriveCommand) {
        self.pcu.set_command(command);
    }

    /// The PCU's latest status (a state interface).
    pub fn status(&self) -> Option<PcuStatus> {
        self.pcu.status()
    }

    /// The newest encoder sample read (a state interface).
    pub fn counts(&self) -> Option<EncoderSample> {
        self.latest
    }

    /// The PCU driver.
    pub fn pcu(&self) -> &PcuDriver<P, C> {
        &self.pcu
    }

    /// The encoder board driver.
    pub fn encoders(&self) -> &EncoderBoard<E, C> {
        &self.encoders
    }

    /// Polls both devices; true when the PCU link is up and the encoder board has streamed (the
    /// condition [`on_activate`](HardwareInterface::on_activate) requires).
    pub fn ready(&mut self) -> bool {
        let up = self.pcu.poll() == crate::driver::LinkState::Up;
        let streaming = self.read_encoders().is_ok() && self.latest.is_some();
        up && streaming
    }

    fn read_encoders(&mut self) -> Result<(), EncoderError> {
        if let Some(s) = self.encoders.read_counts()? {
            self.latest = Some(s);
        }
        Ok(())
    }
}

impl<P: Connector, E: Connector, C: Clock> HardwareInterface for VehicleSystem<P, E, C> {
    type Error = SystemError;

    fn on_configure(&mut self) -> Result<(), SystemError> {
        self.pcu.on_configure()?;
        self.encoders.connect()?;
        Ok(())
    }

    fn on_activate(&mut self) -> Result<(), SystemError> {
        self.read_encoders()?;
        if self.latest.is_none() {
            return Err(EncoderError::NoData.into());
        }
        self.pcu.on_activate()?;
        self.active = true;
        Ok(())
    }

    fn on_deactivate(&mut self) -> Result<(), SystemError> {
        self.active = false;
        self.pcu.on_deactivate()?;
        Ok(())
    }

    fn on_cleanup(&mut self) -> Result<(), SystemError> {
        self.pcu.on_cleanup()?;
        self.encoders.disconnect();
        self.latest = None;
        Ok(())
    }

    fn on_error(&mut self) -> Result<(), SystemError> {
        self.active = false;
        self.pcu.on_error()?;
        Ok(())
    }

    fn read(&mut self, now: f64, period: f64) -> Result<(), SystemError> {
        let pcu = self.pcu.read(now, period);
        let encoders = self.read_encoders();
        pcu?;
        if self.active {
            encoders?;
        }
        Ok(())
    }

    fn write(&mut self, now: f64, period: f64) -> Result<(), SystemError> {
        Ok(self.pcu.write(now, period)?)
    }
}
