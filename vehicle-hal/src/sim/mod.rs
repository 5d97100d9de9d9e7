//! A simulated vehicle and simulated CAN devices, seeded and deterministic.

mod can_devices;
mod imu;
mod vehicle;

pub use can_devices::{Device, SimulatedCanDevices, SimulatedDevicesStats};
pub use imu::{G, ImuNoise};
pub use vehicle::{
    EncoderErrors, SimulatedVehicle, SimulatedVehicleConfig, SimulatedVehicleError, VehicleParams,
    VehicleState,
};
