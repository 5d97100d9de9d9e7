//! The figures of the ekf-fusion issues: one predict + correct with a 6-D twist measurement
//! (goal ≤ 1 µs), predict alone (≤ 0.4 µs), and the replay of robot_localization's whole test2
//! run (≤ 10 ms).

// Benchmark set-up: a failed unwrap is a broken benchmark.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use criterion::{Criterion, criterion_group, criterion_main};
use ekf_fusion::control::ControlAcceleration;
use ekf_fusion::filter::Filter;
use ekf_fusion::recording::{Stream, assign_frames, merged, read_csv};
use ekf_fusion::state::{StateIndex as S, StateMask, StateMatrix, StateVector};
use ekf_fusion::{Ekf, Estimator, Measurement, MeasurementKind, ProcessNoise, yaml};
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

fn predict_correct(c: &mut Criterion) {
    // A filter in a generic moving state with a full covariance.
    let mut x = StateVector::zeros();
    x[S::Roll as usize] = 0.05;
    x[S::Pitch as usize] = -0.03;
    x[S::Yaw as usize] = 0.8;
    x[S::Vx as usize] = 1.0;
    x[S::Vyaw as usize] = 0.2;
    let a = StateMatrix::from_fn(|i, j| ((i * 7 + j * 3) % 11) as f64 * 1e-3);
    let p0 = a * a.transpose() + StateMatrix::identity() * 1e-3;
    let ekf = Ekf::new(x, p0, ProcessNoise::robot_localization_default());
    let mut z = StateVector::zeros();
    z[S::Vx as usize] = 1.0;
    z[S::Vyaw as usize] = 0.2;
    let mut r = StateMatrix::zeros();
    for i in 6..12 {
        r[(i, i)] = 1e-3;
    }
    let twist = StateMask::of(&[S::Vx, S::Vy, S::Vz, S::Vroll, S::Vpitch, S::Vyaw]);
    let m = Measurement::new(0.0, MeasurementKind::Twist, z, r, twist);
    // One filter, hot in cache as in a control loop, reset to the same estimate before each
    // iteration (a 1.9 KB copy, a few per cent of the time): every iteration runs the same
    // step. (Stepped on without a reset, the unobserved orientation's variance grows without
    // bound until the filter refuses it, as it should.)
    let mut group = c.benchmark_group("step");
    let (x0, p0) = (*ekf.state(), *ekf.covariance());
    group.bench_function("predict + correct (6-D twist)", |b| {
        let mut f = ekf.clone();
        b.iter(|| {
            f.set_estimate(x0, p0);
            f.predict(black_box(0.02), &ControlAcceleration::NONE)
                .unwrap();
            black_box(f.correct(black_box(&m)).unwrap());
        })
    });
    group.bench_function("predict", |b| {
        let mut f = ekf.clone();
        b.iter(|| {
            f.set_estimate(x0, p0);
            f.predict(black_box(0.02), &ControlAcceleration::NONE)
                .unwrap();
        })
    });
    group.bench_function("correct (6-D twist)", |b| {
        let mut f = ekf.clone();
        b.iter(|| {
            f.set_estimate(x0, p0);
            black_box(f.correct(black_box(&m)).unwrap())
        })
    });
    group.finish();
}

fn replay_test2(c: &mut Criterion) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/test2");
    let read = |f: &str| {
        std::fs::read_to_string(dir.join(f))
            .unwrap_or_else(|e| panic!("{}: {e}", dir.join(f).display()))
    };
    let mut config = yaml::from_ros_yaml(&read("ekf.yaml"), None).unwrap().config;
    let odom = "jackal_velocity_controller_odom.csv";
    let streams = [
        Stream {
            sensor: "odom0".into(),
            records: read_csv(odom, &read(odom)).unwrap(),
        },
        Stream {
            sensor: "imu0".into(),
            records: read_csv("imu_data.csv", &read("imu_data.csv")).unwrap(),
        },
    ];
    assign_frames(&mut config, &streams);
    let order = merged(&streams);
    let template = Estimator::new(config.clone()).unwrap();
    let targets: Vec<_> = streams
        .iter()
        .map(|s| {
            let kind = config
                .sensors
                .iter()
                .find(|c| c.name == s.sensor)
                .unwrap()
                .kind;
            (template.sensor_id(&s.sensor).unwrap(), kind)
        })
        .collect();
    let inputs: Vec<_> = order
        .iter()
        .map(|(k, r)| (targets[*k].0, r.stamp, r.input_for(targets[*k].1).unwrap()))
        .collect();
    let mut group = c.benchmark_group("replay");
    group
        .sample_size(20)
        .measurement_time(Duration::from_secs(8));
    group.bench_function("test2 run (6121 messages, 12243 corrections)", |b| {
        b.iter(|| {
            let mut est = template.clone();
            for (id, stamp, input) in &inputs {
                black_box(est.process(*id, *stamp, input).unwrap());
            }
            black_box(est.estimate().unwrap().position())
        })
    });
    group.finish();
}

criterion_group!(benches, predict_correct, replay_test2);
criterion_main!(benches);
