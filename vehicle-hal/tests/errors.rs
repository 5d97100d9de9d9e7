//! The crate's one `Error`: every sub-error converts with `?` and keeps its portable kind.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use vehicle_hal::command::{CommandLimits, DriveCommand};
use vehicle_hal::driver::{CanDevices, CanDevicesConfig};
use vehicle_hal::hardware::Actuators;
use vehicle_hal::lifecycle::{HardwareInterface, Lifecycle, LifecycleError};
use vehicle_hal::memory_can::MemoryCanBus;
use vehicle_hal::protocol::can_map::CanMap;
use vehicle_hal::sim::{SimulatedVehicle, SimulatedVehicleConfig, VehicleParams};
use vehicle_hal::{Error, ErrorKind, HalError};

fn latched_drive() -> vehicle_hal::Result<DriveCommand> {
    let mut car =
        SimulatedVehicle::new(VehicleParams::default(), SimulatedVehicleConfig::default())?;
    car.emergency_stop()?;
    Ok(car.drive(DriveCommand::new(0.5, 0.0, 0.0))?)
}

fn bad_limits() -> vehicle_hal::Result<()> {
    let limits = CommandLimits {
        max_brake: 2.0,
        ..CommandLimits::default()
    };
    limits.clamp(DriveCommand::STOP)?;
    Ok(())
}

fn bad_map() -> vehicle_hal::Result<()> {
    let mut map = CanMap::default();
    map.eps_status = map.asm_status;
    CanDevices::new(
        MemoryCanBus::default().port(),
        CanDevicesConfig {
            map,
            ..Default::default()
        },
    )?;
    Ok(())
}

#[test]
fn every_sub_error_converts_and_keeps_its_kind() {
    let e = latched_drive().unwrap_err();
    assert!(matches!(e, Error::SimulatedVehicle(_)), "{e:?}");
    assert_eq!(e.kind(), ErrorKind::EmergencyStop);

    let e = bad_limits().unwrap_err();
    assert!(matches!(e, Error::Command(_)), "{e:?}");
    assert!(e.to_string().contains("max_brake"), "{e}");

    // A generic error (here over the in-memory bus's error type) is boxed with its kind.
    let e = bad_map().unwrap_err();
    assert!(matches!(e, Error::Other { .. }), "{e:?}");
    assert_eq!(e.kind(), ErrorKind::Config);

    let lifecycle: LifecycleError<ErrorKind> = Lifecycle::new(Idle).activate().unwrap_err();
    let e = Error::from(lifecycle);
    assert_eq!(e.kind(), ErrorKind::InvalidState);
}

/// Hardware that does nothing, for the lifecycle's own errors.
struct Idle;

impl HardwareInterface for Idle {
    type Error = ErrorKind;
    fn on_configure(&mut self) -> Result<(), ErrorKind> {
        Ok(())
    }
    fn on_activate(&mut self) -> Result<(), ErrorKind> {
        Ok(())
    }
    fn on_deactivate(&mut self) -> Result<(), ErrorKind> {
        Ok(())
    }
    fn on_cleanup(&mut self) -> Result<(), ErrorKind> {
        Ok(())
    }
    fn on_error(&mut self) -> Result<(), ErrorKind> {
        Ok(())
    }
    fn read(&mut self, _: f64, _: f64) -> Result<(), ErrorKind> {
        Ok(())
    }
    fn write(&mut self, _: f64, _: f64) -> Result<(), ErrorKind> {
        Ok(())
    }
}
