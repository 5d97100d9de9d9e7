//! Filter benchmarks: one MSCKF update with a full 20-clone window and 150 features seen in
//! every clone (the worst case of the window: 150 × 80 stacked rows), and one IMU propagation
//! step with covariance, at the same window size.
//!
//! `cargo bench -p msckf --bench filter -- --warm-up-time 1 --measurement-time 3`

// Benchmark set-up: a failed unwrap is a broken benchmark.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use msckf::filter::{ImuState, Msckf, MsckfConfig};
use msckf::{FeatureFrame, ImuSample, StereoObservation};
use nalgebra::{Point3, Vector3};
use std::hint::black_box;

const FEATURES: usize = 150;
const CLONES: usize = 20;
const RATE: f64 = 10.0;
const SPEED: f64 = 0.5;

fn landmarks() -> Vec<Vector3<f64>> {
    // A grid in front of cam0 (which looks along body z), 4–8 m deep.
    (0..FEATURES)
        .map(|i| {
            let (u, v) = ((i % 15) as f64 / 14.0 - 0.5, (i / 15) as f64 / 9.0 - 0.5);
            let depth = 4.0 + (i % 7) as f64 * 0.6;
            Vector3::new(u * depth * 1.2, v * depth * 0.8, depth)
        })
        .collect()
}

/// Frame `k` (1-based) with the features whose track covers it: feature `i` is seen in the
/// last `len(i)` frames of the window.
fn frame(
    cfg: &MsckfConfig,
    k: usize,
    pts: &[Vector3<f64>],
    len: &dyn Fn(usize) -> usize,
) -> FeatureFrame {
    let t = k as f64 / RATE;
    let body = nalgebra::Isometry3::translation(SPEED * t, 0.0, 0.0);
    let t_c0_w = cfg.t_body_cam0.inverse() * body.inverse();
    let observations = pts
        .iter()
        .enumerate()
        .filter(|(i, _)| k + len(*i) > CLONES)
        .map(|(i, p)| {
            // Landmarks are given in the first cam0 frame.
            let p_w = body.inverse() * body * (cfg.t_body_cam0 * Point3::from(*p));
            let c0 = t_c0_w * p_w;
            let c1 = cfg.t_cam1_cam0 * c0;
            StereoObservation {
                id: i as u64,
                u0: c0.x / c0.z,
                v0: c0.y / c0.z,
                u1: c1.x / c1.z,
                v1: c1.y / c1.z,
            }
        })
        .collect();
    FeatureFrame {
        stamp: t,
        observations,
    }
}

fn imu_until(f: &mut Msckf, t0: f64, t1: f64) {
    let mut t = t0;
    while t < t1 - 1e-9 {
        t += 0.005;
        let _ = f.process_imu(&ImuSample::new(
            t,
            Vector3::zeros(),
            Vector3::new(0.0, 0.0, 9.81),
        ));
    }
}

/// A filter with a full window: `CLONES` frames in which every feature was tracked.
fn full_window(len: &dyn Fn(usize) -> usize) -> (Msckf, FeatureFrame) {
    let cfg = MsckfConfig {
        max_clones: CLONES,
        ..MsckfConfig::default()
    };
    let pts = landmarks();
    let frames: Vec<_> = (1..=CLONES).map(|k| frame(&cfg, k, &pts, len)).collect();
    let mut f = Msckf::new(cfg).expect("valid config");
    f.initialize(
        0.0,
        ImuState {
            velocity: Vector3::new(SPEED, 0.0, 0.0),
            ..ImuState::default()
        },
    )
    .expect("init");
    let mut t = 0.0;
    for fr in &frames {
        imu_until(&mut f, t, fr.stamp);
        t = fr.stamp;
        f.process_frame(fr).expect("frame");
    }
    imu_until(&mut f, t, t + 1.0 / RATE);
    // The next frame sees none of them: all 150 tracks end and are used in one update.
    let lost = FeatureFrame {
        stamp: t + 1.0 / RATE,
        observations: Vec::new(),
    };
    (f, lost)
}

fn bench(c: &mut Criterion) {
    // Worst case: every feature seen in all 20 clones. Typical: tracks of 3–10 frames.
    let all = |_: usize| CLONES;
    let typical = |i: usize| 3 + (i * 7) % 8;
    for (name, len) in [
        (
            "msckf update (20 clones, 150 features x 20 obs)",
            &all as &dyn Fn(usize) -> usize,
        ),
        (
            "msckf update (20 clones, 150 features x 3-10 obs)",
            &typical,
        ),
    ] {
        let (mut f, lost) = full_window(len);
        let report = f.process_frame(&lost).expect("update");
        assert_eq!(
            report.features_used + report.features_gated,
            FEATURES,
            "{report:?}"
        );
        eprintln!("{name}: {report:?}");
        c.bench_function(name, |b| {
            b.iter_batched(
                || full_window(len),
                |(mut f, lost)| black_box(f.process_frame(&lost).expect("update")),
                BatchSize::LargeInput,
            )
        });
    }

    let (mut f, _) = full_window(&all);
    let mut t = f.stamp();
    c.bench_function("imu propagation step (with 20-clone covariance)", |b| {
        b.iter(|| {
            t += 0.005;
            let _ = f.process_imu(&ImuSample::new(
                t,
                Vector3::new(0.01, -0.02, 0.03),
                Vector3::new(0.1, 0.0, 9.81),
            ));
            f.propagate_buffered();
            black_box(f.stamp())
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
