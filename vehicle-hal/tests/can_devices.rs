//! The PCU's CAN driver against the simulated ASM, brake driver and EPS on the in-memory bus:
//! set-points arrive scaled and quantised, measurements come back, silent and faulty devices are
//! flagged at exactly their timeout, and the devices go safe when commands stop.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::time::Duration;

use vehicle_hal::driver::{ActuatorSetpoints, CanDevices, CanDevicesConfig, CanDevicesError};
use vehicle_hal::memory_can::{MemoryCanBus, MemoryCanPort};
use vehicle_hal::protocol::can_map::CanMap;
use vehicle_hal::protocol::pcu::FaultFlags;
use vehicle_hal::sim::{
    Device, ImuNoise, SimulatedCanDevices, SimulatedVehicle, SimulatedVehicleConfig, VehicleParams,
};
use vehicle_hal::{ErrorKind, HalError};

const MS: Duration = Duration::from_millis(1);

struct Bench {
    bus: MemoryCanBus,
    pcu: CanDevices<MemoryCanPort>,
    devices: SimulatedCanDevices<MemoryCanPort>,
    car: SimulatedVehicle,
    now: Duration,
}

impl Bench {
    fn new() -> Self {
        let bus = MemoryCanBus::default();
        let pcu = CanDevices::new(bus.port(), CanDevicesConfig::default()).unwrap();
        let devices = SimulatedCanDevices::new(bus.port(), CanMap::default()).unwrap();
        let config = SimulatedVehicleConfig {
            imu: ImuNoise::none(),
            ..SimulatedVehicleConfig::default()
        };
        let car = SimulatedVehicle::new(VehicleParams::default(), config).unwrap();
        Self {
            bus,
            pcu,
            devices,
            car,
            now: Duration::ZERO,
        }
    }

    /// One 10 ms cycle; `setpoints` are sent by the PCU if given.
    fn cycle(&mut self, setpoints: Option<ActuatorSetpoints>) {
        if let Some(sp) = setpoints {
            self.pcu.send(sp).unwrap();
        }
        self.devices.poll(self.now.as_secs_f64(), &mut self.car);
        self.pcu.poll(self.now.as_secs_f64());
        self.car.step((10 * MS).as_secs_f64()).unwrap();
        self.now += 10 * MS;
    }
}

const GO: ActuatorSetpoints = ActuatorSetpoints {
    speed: 0.61234,
    steering_angle: -0.31234,
    brake: 0.0,
    enable: true,
};

#[test]
fn setpoints_arrive_quantised_and_measurements_come_back() {
    let mut b = Bench::new();
    b.cycle(Some(GO));
    let sp = b.car.setpoints();
    assert!(
        (sp.speed - 0.612).abs() < 1e-12,
        "0.001 m/s LSB: {}",
        sp.speed
    );
    assert!(
        (sp.steering_angle + 0.3123).abs() < 1e-12,
        "1e-4 rad LSB: {}",
        sp.steering_angle
    );
    assert!(sp.enable);
    for _ in 0..300 {
        b.cycle(Some(GO));
    }
    let fb = b.pcu.feedback();
    let s = b.car.state();
    assert!((fb.asm.unwrap().value - s.speed).abs() < 0.002);
    assert!((fb.eps.unwrap().value - s.steering_angle).abs() < 0.005);
    assert!(fb.brake.unwrap().value < 1e-3);
    assert!(b.pcu.faults((b.now).as_secs_f64()).is_empty());
    assert_eq!(b.pcu.stats().decode_errors, 0);
}

#[test]
fn a_silent_device_times_out_at_exactly_its_timeout_and_a_fault_code_is_reported() {
    let mut b = Bench::new();
    b.cycle(Some(GO)); // statuses sent at t = 0
    assert!(b.pcu.faults((b.now).as_secs_f64()).is_empty());
    b.devices.set_silent(Device::Eps, true);
    b.devices.set_fault(Device::Brake, 7);
    for _ in 0..9 {
        b.cycle(Some(GO));
    }
    // The EPS's last status arrived at t = 0; now = 100 ms.
    assert_eq!(b.now, 100 * MS);
    assert!(
        b.pcu
            .faults((99 * MS).as_secs_f64())
            .contains(FaultFlags::BRAKE_FAULT)
    );
    assert!(
        !b.pcu
            .faults((99 * MS).as_secs_f64())
            .contains(FaultFlags::EPS_TIMEOUT)
    );
    assert!(
        b.pcu
            .faults((100 * MS).as_secs_f64())
            .contains(FaultFlags::EPS_TIMEOUT)
    );
    assert!(
        !b.pcu
            .faults((100 * MS).as_secs_f64())
            .contains(FaultFlags::ASM_TIMEOUT)
    );
    assert_eq!(b.pcu.feedback().brake.unwrap().fault, 7);
}

#[test]
fn the_devices_go_safe_when_commands_stop() {
    let mut b = Bench::new();
    for _ in 0..200 {
        b.cycle(Some(GO));
    }
    assert!(b.car.state().speed > 0.5);
    // The PCU stops sending; its last command went out at t0 − 10 ms.
    let t0 = b.now;
    while b.now < t0 + 90 * MS {
        b.cycle(None);
        assert!(
            b.car.setpoints().enable,
            "still within the 100 ms command timeout"
        );
    }
    b.cycle(None); // 100 ms after the last command (sent at t0 − 10 ms): the devices give up
    b.cycle(None);
    let sp = b.car.setpoints();
    assert_eq!((sp.speed, sp.brake, sp.enable), (0.0, 1.0, false));
    assert_eq!(b.devices.stats().command_timeouts, 1);
    for _ in 0..100 {
        b.cycle(None);
    }
    assert_eq!(b.car.state().speed, 0.0);
}

#[test]
fn out_of_range_setpoints_send_nothing_and_bus_off_is_an_error() {
    let mut b = Bench::new();
    let too_far = ActuatorSetpoints {
        steering_angle: 0.9,
        ..GO
    }; // the EPS frame holds ±0.8 rad
    let err = b.pcu.send(too_far).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::OutOfRange);
    assert_eq!(b.bus.frames_transmitted(), 0, "no partial set of frames");
    let nan = ActuatorSetpoints {
        speed: f64::NAN,
        ..GO
    };
    assert!(matches!(b.pcu.send(nan), Err(CanDevicesError::Map(_))));
    b.bus.set_bus_off(true);
    let err = b.pcu.send(GO).unwrap_err();
    assert!(matches!(err, CanDevicesError::Bus(_)));
    assert_eq!(err.kind(), ErrorKind::Io);
    b.bus.set_bus_off(false);
    b.pcu.send(GO).unwrap();
    assert_eq!(b.bus.frames_transmitted(), 3);
}
