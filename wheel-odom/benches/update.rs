//! One odometer update: validation, wraparound, arc step, covariance propagation and the
//! velocity window, on the paper's vehicle at its 5 ms encoder rate.
//!
//! * `update_moving`: every sample has ticks on both wheels (the full arc step each time).
//! * `update_stream_1mps`: a 1 m/s gentle curve sampled every 5 ms, as the encoder board sends
//!   it; about half of the samples carry no tick at all.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use wheel_odom::{Odometer, OdometerConfig, TickSample};

/// A fresh odometer with its reference sample, and the counts and time it is at.
fn odometer<T: nalgebra::RealField + Copy>() -> Odometer<T> {
    let mut odom = Odometer::new(OdometerConfig {
        max_wheel_speed: f64::INFINITY,
        ..OdometerConfig::default()
    })
    .expect("valid config");
    odom.update(TickSample::new(0.0, 0, 0)).expect("reference");
    odom
}

fn update(c: &mut Criterion) {
    let mut group = c.benchmark_group("wheel_odom");

    let mut odom: Odometer = odometer();
    let (mut k, mut l, mut r) = (0u64, 0i64, 0i64);
    group.bench_function("update_moving", |b| {
        b.iter(|| {
            k += 1;
            l += 2;
            r += 3 + i64::from(k % 7 == 0);
            odom.update(black_box(TickSample::new(k as f64 * 0.005, l, r)))
                .expect("valid sample");
        })
    });

    let mut odom: Odometer = odometer();
    let (mut k, mut l, mut r) = (0u64, 0i64, 0i64);
    group.bench_function("update_stream_1mps", |b| {
        b.iter(|| {
            k += 1;
            l += i64::from(k % 4 == 0);
            r += i64::from(k % 3 == 0);
            odom.update(black_box(TickSample::new(k as f64 * 0.005, l, r)))
                .expect("valid sample");
        })
    });

    let mut odom: Odometer = odometer();
    let (mut k, mut l, mut r) = (0u64, 0i64, 0i64);
    group.bench_function("update_moving_and_fusion_output", |b| {
        b.iter(|| {
            k += 1;
            l += 2;
            r += 3 + i64::from(k % 7 == 0);
            odom.update(black_box(TickSample::new(k as f64 * 0.005, l, r)))
                .expect("valid sample");
            black_box(odom.odometry())
        })
    });

    let mut odom: Odometer<f32> = odometer();
    let (mut k, mut l, mut r) = (0u64, 0i64, 0i64);
    group.bench_function("update_moving_f32", |b| {
        b.iter(|| {
            k += 1;
            l += 2;
            r += 3 + i64::from(k % 7 == 0);
            odom.update(black_box(TickSample::new(k as f64 * 0.005, l, r)))
                .expect("valid sample");
        })
    });
    group.finish();
}

criterion_group!(benches, update);
criterion_main!(benches);
