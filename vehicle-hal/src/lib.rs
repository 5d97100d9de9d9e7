//! # vehicle-hal
//!
//! The hardware seam of an autonomous vehicle: traits a controller is written against, drivers
//! for a platform control unit (PCU) on RS232, an encoder board on USB serial and CAN actuators,
//! an emulator of the PCU, and a seeded simulated vehicle — so the whole stack runs, and is
//! tested, with no hardware.
//!
//! * **Traits** ([`hardware`]): [`Actuators`](hardware::Actuators) (drive, engage, disengage,
//!   emergency stop), [`WheelEncoders`](hardware::WheelEncoders) (cumulative counts with
//!   timestamps), [`Imu`](hardware::Imu); a ros2_control-style [`lifecycle`]
//!   (configure → activate → read/write → deactivate, with an error state), with this vehicle's
//!   PCU and encoder board composed into one [`VehicleSystem`](system::VehicleSystem). Every
//!   error maps to a portable [`ErrorKind`] through [`HalError`], in the style of embedded-hal, and
//!   converts into the crate's one [`Error`].
//! * **Protocols** ([`protocol`], byte layouts in `docs/protocols.md`): 1. computer ↔ PCU,
//!   2. encoder board → computer (both framed, versioned, CRC-16), 3. PCU ↔ CAN devices
//!   (a configurable frame map).
//! * **Drivers** ([`driver`]): [`PcuDriver`](driver::PcuDriver) and
//!   [`EncoderBoard`](driver::EncoderBoard) over any byte stream (reconnecting when the device
//!   vanishes), [`CanDevices`](driver::CanDevices) over `embedded_can::nb::Can` (a `socketcan`
//!   socket with the `socketcan` feature; the [`memory_can`] bus in tests). The serial drivers
//!   and the emulators also run in one process over a [`memory_link`], a serial-port-like
//!   in-memory byte link with fault injection (unplug, full buffers).
//! * **Safety**: commands clamped to [`CommandLimits`](command::CommandLimits) (angle, rate,
//!   speed, brake) before they leave the host; the PCU's 200 ms command watchdog; link-loss
//!   detection within two heartbeat periods; a latched emergency stop; the remote transceiver
//!   overrides autonomy. Time is injected ([`clock`]), so all of it is tested exactly.
//! * **Emulation** ([`emulator`], [`sim`]): a PCU emulator speaking protocol 1 on a serial port
//!   or pseudo-terminal (the `pcu-emulator` binary, feature `cli`), simulated ASM, brake driver
//!   and EPS on the in-memory CAN bus, and a kinematic-bicycle vehicle with actuator dynamics,
//!   quantised encoders with optional slip and noise, and an IMU with the Ellipse2-N's noise.
//!
//! Units are SI, angles in radians, frames per REP-103 (x forward, y left, z up; positive
//! steering turns left).
//!
//! ## Example: a controller on the simulated vehicle
//!
//! ```
//! use vehicle_hal::command::DriveCommand;
//! use vehicle_hal::hardware::{Actuators, WheelEncoders};
//! use vehicle_hal::sim::{SimulatedVehicleConfig, SimulatedVehicle, VehicleParams};
//!
//! /// Any controller written against the traits runs on the real vehicle unchanged.
//! fn arc<A: Actuators>(vehicle: &mut A) -> Result<DriveCommand, A::Error> {
//!     vehicle.drive(DriveCommand::new(0.8, 0.2, 0.0))
//! }
//!
//! let config = SimulatedVehicleConfig { seed: 42, ..SimulatedVehicleConfig::default() };
//! let mut car = SimulatedVehicle::new(VehicleParams::default(), config)?;
//! car.engage()?;
//! for _ in 0..400 {
//!     arc(&mut car)?; // clamped: the steering ramps at 0.42 rad/s
//!     car.step(0.01)?; // seconds
//! }
//! let state = car.state();
//! assert!((state.speed - 0.8).abs() < 0.01);
//! assert!((state.steering_angle - 0.2).abs() < 1e-9);
//! assert!(state.yaw > 0.0, "turning left");
//! let counts = car.read_counts()?.expect("time has advanced");
//! assert!(counts.right > counts.left, "the outer wheel travels further");
//!
//! car.emergency_stop()?;
//! assert!(car.drive(DriveCommand::new(0.8, 0.0, 0.0)).is_err(), "latched");
//! # Ok::<(), vehicle_hal::sim::SimulatedVehicleError>(())
//! ```
//!
//! ## Example: the PCU's logic, with an injected clock
//!
//! ```
//! use std::time::Duration;
//! use vehicle_hal::command::DriveCommand;
//! use vehicle_hal::emulator::{ControllerConfig, PcuController};
//! use vehicle_hal::protocol::pcu::{HostMessage, Mode};
//!
//! let ms = Duration::from_millis;
//! let mut pcu = PcuController::new(ControllerConfig::default());
//! pcu.handle(&HostMessage::Engage, ms(0));
//! pcu.handle(&HostMessage::Drive(DriveCommand::new(0.5, 0.0, 0.0)), ms(10));
//! assert_eq!(pcu.tick(ms(209)).speed, 0.5);
//! // No valid command for 200 ms: speed zero, full brake, autonomy off.
//! let setpoints = pcu.tick(ms(210));
//! assert_eq!((setpoints.speed, setpoints.brake), (0.0, 1.0));
//! assert_eq!(pcu.mode(), Mode::Standby);
//! ```
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod clock;
pub mod command;
pub mod driver;
pub mod emulator;
pub mod error;
pub mod hardware;
pub mod lifecycle;
pub mod memory_can;
pub mod memory_link;
pub mod protocol;
#[cfg(feature = "serde")]
mod serde_impl;
pub mod sim;
pub mod system;

pub use error::{Error, ErrorKind, HalError, Result};
/// The nalgebra this crate was built with (its IMU vectors are `nalgebra::Vector3<f64>`).
pub use nalgebra;

/// The README's example, compiled and run as a doc test.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
