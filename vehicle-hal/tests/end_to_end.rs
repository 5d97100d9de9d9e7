//! End to end: host driver → pseudo-terminal → PCU emulator → in-memory CAN → simulated ASM,
//! brake driver and EPS → the simulated vehicle. The vehicle moves as commanded, and stops when
//! the commands stop (the PCU's watchdog) or when the emergency stop is pressed.
//!
//! One injected clock drives every component; the simulation advances in 10 ms ticks. After
//! each host action the test waits (bounded, real time) until the bytes have crossed the pty, so
//! the run is deterministic however loaded the machine is.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::time::{Duration, Instant};

use serialport::{SerialPort, TTYPort};
use vehicle_hal::clock::{Clock, ManualClock, to_duration};
use vehicle_hal::command::DriveCommand;
use vehicle_hal::driver::{
    ActuatorSetpoints, CanDevices, CanDevicesConfig, LinkState, PcuConfig, PcuDriver,
};
use vehicle_hal::emulator::{PcuEmulator, PcuEmulatorConfig};
use vehicle_hal::hardware::Actuators;
use vehicle_hal::memory_can::{MemoryCanBus, MemoryCanPort};
use vehicle_hal::protocol::can_map::CanMap;
use vehicle_hal::protocol::pcu::{AckResult, Mode, StatusFlags};
use vehicle_hal::sim::{
    ImuNoise, SimulatedCanDevices, SimulatedVehicle, SimulatedVehicleConfig, VehicleParams,
};

const TICK: Duration = Duration::from_millis(10);
const WAIT: Duration = Duration::from_secs(5);

type Host = PcuDriver<Box<dyn FnMut() -> std::io::Result<TTYPort>>, ManualClock>;

struct Rig {
    clock: ManualClock,
    host: Host,
    emu: PcuEmulator<TTYPort, MemoryCanPort, ManualClock>,
    devices: SimulatedCanDevices<MemoryCanPort>,
    car: SimulatedVehicle,
    /// The same vehicle commanded directly (no host, pty, PCU or CAN in between).
    reference: SimulatedVehicle,
    /// When set, the encoder board's 5 ms samples (board time µs, left, right) of the last tick.
    encoder_samples: Option<Vec<(u32, i32, i32)>>,
}

impl Rig {
    fn new() -> Self {
        let clock = ManualClock::new();
        let (mut master, mut slave) = TTYPort::pair().expect("pseudo-terminals are available");
        master.set_timeout(Duration::from_millis(2)).unwrap();
        slave.set_timeout(Duration::from_millis(2)).unwrap();
        let bus = MemoryCanBus::default();
        let pcu_can = CanDevices::new(bus.port(), CanDevicesConfig::default()).unwrap();
        let emu = PcuEmulator::new(master, pcu_can, clock.clone(), PcuEmulatorConfig::default());
        let devices = SimulatedCanDevices::new(bus.port(), CanMap::default()).unwrap();
        let config = SimulatedVehicleConfig {
            imu: ImuNoise::none(),
            ..SimulatedVehicleConfig::default()
        };
        let car = SimulatedVehicle::new(VehicleParams::default(), config).unwrap();
        let reference = SimulatedVehicle::new(VehicleParams::default(), config).unwrap();
        let mut slot = Some(slave);
        let connector: Box<dyn FnMut() -> std::io::Result<TTYPort>> = Box::new(move || {
            slot.take()
                .ok_or_else(|| std::io::ErrorKind::NotFound.into())
        });
        let host = PcuDriver::new(connector, clock.clone(), PcuConfig::default()).unwrap();
        Self {
            clock,
            host,
            emu,
            devices,
            car,
            reference,
            encoder_samples: None,
        }
    }

    /// Waits until every frame the host sent has reached the emulator and every reply has
    /// reached the host.
    fn sync(&mut self) {
        let start = Instant::now();
        loop {
            self.emu.poll().unwrap();
            self.host.poll();
            let delivered = self.emu.decoder_stats().frames == self.host.stats().sent;
            let answered =
                self.host.stats().acks + self.host.stats().statuses == self.emu.stats().replies;
            if delivered && answered {
                return;
            }
            assert!(
                start.elapsed() < WAIT,
                "bytes did not cross the pty within {WAIT:?}"
            );
        }
    }

    /// One 10 ms tick: devices, PCU, host, physics. `command` is sent by the host if given.
    fn tick(&mut self, command: Option<DriveCommand>) {
        self.clock.advance(TICK);
        let now = self.clock.now();
        self.devices.poll(now, &mut self.car);
        self.host.poll();
        if let Some(c) = command {
            let sent = self.host.drive(c).unwrap();
            self.reference.set_setpoints(ActuatorSetpoints {
                speed: sent.speed,
                steering_angle: sent.steering_angle,
                brake: sent.brake,
                enable: true,
            });
        }
        self.sync();
        // Two 5 ms halves, sampled like the encoder board.
        for _ in 0..2 {
            self.car.step((TICK / 2).as_secs_f64()).unwrap();
            if let Some(samples) = self.encoder_samples.as_mut() {
                let (l, r) = self.car.encoder_counts();
                let t = to_duration(self.car.state().stamp).as_micros() as u32;
                samples.push((t, l as i32, r as i32));
            }
        }
        self.reference.step(TICK.as_secs_f64()).unwrap();
    }

    fn run(&mut self, seconds: f64, command: Option<DriveCommand>) {
        for _ in 0..(seconds / TICK.as_secs_f64()).round() as usize {
            self.tick(command);
        }
    }

    fn engage(&mut self) {
        self.run(0.05, None); // the devices report, the link comes up
        assert_eq!(self.host.link_state(), LinkState::Up);
        self.host.engage().unwrap();
        self.sync();
        assert_eq!(self.host.last_ack().unwrap().result, AckResult::Accepted);
    }
}

#[test]
fn the_vehicle_moves_as_commanded_and_stops_when_the_commands_stop() {
    let mut rig = Rig::new();
    rig.engage();

    // Straight ahead at 0.8 m/s for 4 s.
    rig.run(4.0, Some(DriveCommand::new(0.8, 0.0, 0.0)));
    let s = rig.car.state();
    assert!((s.speed - 0.8).abs() < 0.02, "speed {}", s.speed);
    assert!(s.y.abs() < 1e-9 && s.yaw.abs() < 1e-9);
    // The chain adds at most two CAN periods of latency to the directly commanded vehicle.
    let r = rig.reference.state();
    assert!(
        s.x <= r.x && s.x > r.x - 0.8 * 0.02 - 1e-9,
        "x = {} vs direct {}",
        s.x,
        r.x
    );
    let status = rig.host.status().unwrap();
    assert_eq!(status.mode, Mode::Autonomous);
    assert!(
        (status.speed - 0.8).abs() < 0.02,
        "measured speed reported back to the host"
    );

    // Steer 0.3 rad (asks for more than the rate limit allows: the host clamps to 0.42 rad/s).
    rig.run(3.0, Some(DriveCommand::new(0.8, 0.3, 0.0)));
    let s = rig.car.state();
    assert!(
        (s.steering_angle - 0.3).abs() < 1e-3,
        "δ = {}",
        s.steering_angle
    );
    assert!((s.yaw_rate - s.speed * 0.3f64.tan()).abs() < 1e-3);
    assert!((rig.host.status().unwrap().steering_angle - 0.3).abs() < 2e-3);
    let r = rig.reference.state();
    let gap = ((s.x - r.x).powi(2) + (s.y - r.y).powi(2)).sqrt();
    assert!(
        gap < 0.8 * 0.02 + 1e-3,
        "{gap} m from the directly commanded vehicle"
    );

    // The commands stop (the host keeps its heartbeat): within the 200 ms watchdog plus the
    // braking time the vehicle stands still, braked, and autonomy is off.
    rig.run(2.0, None);
    let s = rig.car.state();
    assert_eq!(s.speed, 0.0);
    assert!(s.brake > 0.99);
    let status = rig.host.status().unwrap();
    assert_eq!(status.mode, Mode::Standby);
    assert!(status.flags.contains(StatusFlags::WATCHDOG_TRIPPED));
    let x = s.x;
    rig.run(1.0, None);
    assert_eq!(rig.car.state().x, x, "it stays stopped");
    // Drive commands are now refused until autonomy is engaged again.
    rig.host.drive(DriveCommand::new(0.8, 0.0, 0.0)).unwrap();
    rig.sync();
    assert_eq!(rig.host.last_ack().unwrap().result, AckResult::NotEngaged);
}

#[test]
fn the_emergency_stop_stops_the_vehicle_and_stays_latched() {
    let mut rig = Rig::new();
    rig.engage();
    rig.run(3.0, Some(DriveCommand::new(1.0, 0.0, 0.0)));
    assert!(rig.car.state().speed > 0.9);
    rig.host.emergency_stop().unwrap();
    rig.sync();
    // v²/(2a) = 1/6 m at full brake, plus ≤ 20 ms of CAN delay and the brake's lag.
    let x0 = rig.car.state().x;
    rig.run(1.5, None);
    assert_eq!(rig.car.state().speed, 0.0);
    assert!(rig.car.state().x - x0 < 0.3);
    assert_eq!(rig.host.status().unwrap().mode, Mode::EmergencyStop);
    assert!(rig.host.drive(DriveCommand::new(1.0, 0.0, 0.0)).is_err());
    rig.host.clear_emergency_stop().unwrap();
    rig.sync();
    rig.run(0.2, None);
    assert_eq!(rig.host.status().unwrap().mode, Mode::Standby);
    rig.engage();
    rig.run(1.0, Some(DriveCommand::new(0.5, 0.0, 0.0)));
    assert!(
        rig.car.state().speed > 0.3,
        "drives again after clear + engage"
    );
}

#[test]
fn the_remote_transceiver_overrides_autonomy() {
    let mut rig = Rig::new();
    rig.engage();
    rig.run(1.0, Some(DriveCommand::new(0.8, 0.0, 0.0)));
    rig.emu
        .set_remote_override(Some(DriveCommand::new(0.2, 0.0, 0.0)));
    rig.run(0.2, None);
    assert!(rig.host.status().unwrap().remote_override());
    assert!(rig.host.drive(DriveCommand::new(0.8, 0.0, 0.0)).is_err());
    rig.run(4.0, None);
    assert!(
        (rig.car.state().speed - 0.2).abs() < 0.01,
        "the remote's speed, no watchdog stop"
    );
}

#[test]
fn the_vehicle_stops_when_the_host_program_dies() {
    let mut rig = Rig::new();
    rig.engage();
    rig.run(3.0, Some(DriveCommand::new(0.8, 0.1, 0.0)));
    assert!(rig.car.state().speed > 0.7);
    // The vehicle's program crashes: its port closes, nothing more arrives.
    let Rig {
        clock,
        host,
        mut emu,
        mut devices,
        mut car,
        ..
    } = rig;
    drop(host);
    for _ in 0..150 {
        clock.advance(TICK);
        devices.poll(clock.now(), &mut car);
        let _ = emu.poll(); // the pty reports the closed peer; the PCU keeps running
        car.step(TICK.as_secs_f64()).unwrap();
    }
    assert_eq!(car.state().speed, 0.0);
    assert_eq!(emu.controller().mode(), Mode::Standby);
    assert!(
        emu.controller()
            .flags()
            .contains(StatusFlags::WATCHDOG_TRIPPED)
    );
}

#[test]
fn the_encoder_counts_reach_the_host_over_their_own_pty() {
    use vehicle_hal::driver::{EncoderBoard, EncoderBoardConfig};
    use vehicle_hal::emulator::EncoderBoardEmulator;
    use vehicle_hal::hardware::WheelEncoders;

    let mut rig = Rig::new();
    let (mut master, mut slave) = TTYPort::pair().expect("pseudo-terminals are available");
    master.set_timeout(Duration::from_millis(2)).unwrap();
    slave.set_timeout(Duration::from_millis(2)).unwrap();
    let mut board = EncoderBoardEmulator::new(master);
    let mut slot = Some(slave);
    let connector = move || {
        slot.take()
            .ok_or_else(|| std::io::Error::from(std::io::ErrorKind::NotFound))
    };
    let mut encoders =
        EncoderBoard::new(connector, rig.clock.clone(), EncoderBoardConfig::default());
    encoders.poll();

    rig.engage();
    let mut sent = 0u64;
    for _ in 0..300 {
        rig.encoder_samples = Some(Vec::new());
        rig.tick(Some(DriveCommand::new(0.8, 0.25, 0.0)));
        for (t, l, r) in rig.encoder_samples.take().unwrap_or_default() {
            board.send(t, l, r).unwrap();
            sent += 1;
        }
        let start = Instant::now();
        while encoders.stats().frames < sent {
            encoders.poll();
            assert!(
                start.elapsed() < WAIT,
                "encoder frames did not cross the pty"
            );
        }
        let sample = encoders.read_counts().unwrap().unwrap();
        assert_eq!((sample.left, sample.right), rig.car.encoder_counts());
    }
    // Forward and turning left: both wheels count up, the right (outer) one faster, in the ratio
    // of the rear wheels' radii about the turn centre, (R + t/2) / (R − t/2), R = L / tan δ.
    let s = encoders.latest().unwrap();
    let p = VehicleParams::default();
    let radius = p.wheelbase / 0.25f64.tan();
    let ratio = (radius + p.track / 2.0) / (radius - p.track / 2.0);
    assert!(s.left > 0 && s.right > s.left);
    // The steering ramp (0.6 s at 0.42 rad/s) skews the ratio a little.
    assert!(
        (s.right as f64 / s.left as f64 - ratio).abs() < 0.03,
        "{} vs {ratio}",
        s.right as f64 / s.left as f64
    );
    assert_eq!(encoders.stats().dropped_frames, 0);
}
