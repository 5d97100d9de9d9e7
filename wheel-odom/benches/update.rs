//! One odometer update: validation, wraparound, arc step, covariance propagation and the
//! velocity window, on the paper's vehicle at its 5 ms encoder rate.
//!
//! * `update_moving`: every sample has ticks on both wheels (the full arc step each time).
//! * `update_stream_1mps`: a 1 m/s gentle curve sampled every 5 ms, as the encoder board sends
//!   it; about half of the samples carry no tick at all.

// Benchmark set-up: a failed unwrap is a broken benchmark.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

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

/// Benchmarks one update per iteration of `odom`, fed by `next` (sample index → counts).
fn bench_stream<T: nalgebra::RealField + Copy>(
    c: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    with_fusion_output: bool,
    next: fn(u64) -> (i64, i64),
) {
    let mut odom: Odometer<T> = odometer();
    let (mut k, mut l, mut r) = (0u64, 0i64, 0i64);
    c.bench_function(name, |b| {
        b.iter(|| {
            k += 1;
            let (dl, dr) = next(k);
            l += dl;
            r += dr;
            odom.update(black_box(TickSample::new(k as f64 * 0.005, l, r)))
                .expect("valid sample");
            if with_fusion_output {
                black_box(odom.odometry());
            }
        })
    });
}

/// Ticks on both wheels every sample, a gentle curve: the full arc step each time.
fn moving(k: u64) -> (i64, i64) {
    (2, 3 + i64::from(k.is_multiple_of(7)))
}

/// About 1 m/s on a gentle curve at 5 ms: a tick on some samples, none on about half.
fn stream_1mps(k: u64) -> (i64, i64) {
    (
        i64::from(k.is_multiple_of(4)),
        i64::from(k.is_multiple_of(3)),
    )
}

fn update(c: &mut Criterion) {
    let mut group = c.benchmark_group("wheel_odom");
    bench_stream::<f64>(&mut group, "update_moving", false, moving);
    bench_stream::<f64>(&mut group, "update_stream_1mps", false, stream_1mps);
    bench_stream::<f64>(&mut group, "update_moving_and_fusion_output", true, moving);
    bench_stream::<f32>(&mut group, "update_moving_f32", false, moving);
    group.finish();
}

criterion_group!(benches, update);
criterion_main!(benches);
