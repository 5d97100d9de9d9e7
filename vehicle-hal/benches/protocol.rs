//! Encode + decode throughput of the three protocols.

// Benchmark set-up: a failed unwrap is a broken benchmark.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use vehicle_hal::command::DriveCommand;
use vehicle_hal::protocol::can_map::{CanMap, CanMessage};
use vehicle_hal::protocol::encoder::EncoderFrame;
use vehicle_hal::protocol::frame::{FrameDecoder, MAX_FRAME};
use vehicle_hal::protocol::pcu::{
    FaultFlags, HostMessage, Mode, PcuMessage, PcuStatus, StatusFlags,
};

const N: usize = 1000;

fn pcu(c: &mut Criterion) {
    let mut g = c.benchmark_group("protocol1");
    g.throughput(Throughput::Elements(N as u64));
    g.bench_function("drive encode+decode", |b| {
        let mut buf = [0u8; MAX_FRAME];
        let mut dec = FrameDecoder::new();
        b.iter(|| {
            let mut sum = 0.0;
            for i in 0..N {
                let m = HostMessage::Drive(DriveCommand::new(0.5, (i % 100) as f64 * 1e-3, 0.0));
                let n = m.encode(i as u8, &mut buf).unwrap();
                dec.decode(black_box(&buf[..n]), |f| {
                    if let Ok(HostMessage::Drive(c)) = HostMessage::decode(&f) {
                        sum += c.steering_angle;
                    }
                });
            }
            black_box(sum)
        })
    });
    g.bench_function("status encode+decode", |b| {
        let mut buf = [0u8; MAX_FRAME];
        let mut dec = FrameDecoder::new();
        let status = PcuMessage::Status(PcuStatus {
            mode: Mode::Autonomous,
            flags: StatusFlags::default(),
            speed: 0.8,
            steering_angle: 0.1,
            brake: 0.0,
            faults: FaultFlags::default(),
        });
        b.iter(|| {
            let mut count = 0u32;
            for i in 0..N {
                let n = status.encode(i as u8, &mut buf).unwrap();
                dec.decode(black_box(&buf[..n]), |f| {
                    count += PcuMessage::decode(&f).is_ok() as u32
                });
            }
            black_box(count)
        })
    });
    g.finish();
}

fn encoder(c: &mut Criterion) {
    let mut g = c.benchmark_group("protocol2");
    g.throughput(Throughput::Elements(N as u64));
    g.bench_function("encoder frame encode+decode", |b| {
        let mut stream = vec![0u8; 20 * N];
        let mut dec = FrameDecoder::new();
        b.iter(|| {
            for i in 0..N {
                let f = EncoderFrame {
                    seq: i as u8,
                    board_time_us: i as u32 * 5000,
                    left: i as i32,
                    right: -(i as i32),
                };
                f.encode(&mut stream[20 * i..20 * (i + 1)]).unwrap();
            }
            let mut sum = 0i64;
            dec.decode(black_box(&stream), |f| {
                if let Ok(e) = EncoderFrame::decode(&f) {
                    sum += i64::from(e.left);
                }
            });
            black_box(sum)
        })
    });
    g.finish();
}

fn can(c: &mut Criterion) {
    let mut g = c.benchmark_group("protocol3");
    g.throughput(Throughput::Elements(3 * N as u64));
    let map = CanMap::default();
    g.bench_function("command frames encode+decode", |b| {
        b.iter(|| {
            let mut sum = 0.0;
            for i in 0..N {
                let v = (i % 500) as f64 * 1e-3;
                for m in [
                    CanMessage::AsmCommand,
                    CanMessage::BrakeCommand,
                    CanMessage::EpsCommand,
                ] {
                    let p = map.encode(m, black_box(v), 1).unwrap();
                    sum += map.decode(m, p.data()).unwrap().0;
                }
            }
            black_box(sum)
        })
    });
    g.finish();
}

fn sim(c: &mut Criterion) {
    use vehicle_hal::driver::ActuatorSetpoints;
    use vehicle_hal::hardware::Imu;
    use vehicle_hal::sim::{SimulatedVehicle, SimulatedVehicleConfig, VehicleParams};
    let mut g = c.benchmark_group("sim");
    g.throughput(Throughput::Elements(1));
    let mut car =
        SimulatedVehicle::new(VehicleParams::default(), SimulatedVehicleConfig::default()).unwrap();
    car.set_setpoints(ActuatorSetpoints {
        speed: 0.8,
        steering_angle: 0.2,
        brake: 0.0,
        enable: true,
    });
    g.bench_function("vehicle step 10 ms (10 sub-steps, 1 IMU sample)", |b| {
        b.iter(|| {
            car.step(0.01).unwrap();
            black_box(car.read_imu().unwrap())
        })
    });
    g.finish();
}

fn emulator(c: &mut Criterion) {
    use std::io::{Read, Write};
    use vehicle_hal::clock::ManualClock;
    use vehicle_hal::driver::{CanDevices, CanDevicesConfig};
    use vehicle_hal::emulator::{PcuEmulator, PcuEmulatorConfig};
    use vehicle_hal::memory_can::MemoryCanBus;
    use vehicle_hal::memory_link::MemoryLink;
    let mut g = c.benchmark_group("emulator");
    const FRAMES: usize = 100;
    g.throughput(Throughput::Elements(FRAMES as u64));
    let link = MemoryLink::new();
    let bus = MemoryCanBus::default();
    let devices = CanDevices::new(bus.port(), CanDevicesConfig::default()).unwrap();
    let mut emu = PcuEmulator::new(
        link.device_end(),
        devices,
        ManualClock::new(),
        PcuEmulatorConfig::default(),
    );
    let mut host = link.host_end();
    let mut burst = Vec::new();
    let mut buf = [0u8; MAX_FRAME];
    for seq in 0..FRAMES {
        let n = HostMessage::Heartbeat.encode(seq as u8, &mut buf).unwrap();
        burst.extend_from_slice(&buf[..n]);
    }
    let mut replies = vec![0u8; 4096];
    g.bench_function("poll: 100 heartbeats in one write, 100 statuses", |b| {
        b.iter(|| {
            host.write_all(&burst).unwrap();
            let _ = emu.poll();
            let n = host.read(&mut replies).unwrap();
            assert_eq!(n, FRAMES * 18);
            black_box(n)
        })
    });
    g.finish();
}

criterion_group!(benches, pcu, encoder, can, sim, emulator);
criterion_main!(benches);
