//! The whole front end on one 752×480 EuRoC stereo frame (goal ≤ 5 ms): both pyramids,
//! temporal tracking of the features with the backward check, stereo matching of the tracked
//! features, two-point RANSAC in both cameras, FAST detection and grid refill, and stereo
//! matching of the new features. Four consecutive real frames, processed in a cycle.

// Benchmark set-up: a failed unwrap is a broken benchmark.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
use criterion::{Criterion, criterion_group, criterion_main};
use msckf::{FrontEnd, FrontEndConfig, StereoRig, load_euroc_camera};
use nalgebra::Rotation3;
use std::hint::black_box;

const STAMPS: [&str; 4] = [
    "1403715273262142976",
    "1403715273312143104",
    "1403715273362142976",
    "1403715273412143104",
];

fn path(rel: &str) -> String {
    format!("{}/tests/data/{rel}", env!("CARGO_MANIFEST_DIR"))
}

fn load(rel: &str) -> image::GrayImage {
    match image::open(path(rel)) {
        Ok(img) => img.into_luma8(),
        Err(e) => panic!("benchmark image {rel}: {e}"),
    }
}

fn bench(c: &mut Criterion) {
    let (Ok(c0), Ok(c1)) = (
        load_euroc_camera(path("euroc/cam0/sensor.yaml")),
        load_euroc_camera(path("euroc/cam1/sensor.yaml")),
    ) else {
        panic!("EuRoC calibration");
    };
    let t_c1_c0 = c1.t_body_sensor.inverse() * c0.t_body_sensor;
    let Ok(rig) = StereoRig::new(c0.camera, c1.camera, t_c1_c0) else {
        panic!("stereo rig");
    };
    let Ok(mut fe) = FrontEnd::new(rig, FrontEndConfig::default()) else {
        panic!("front end");
    };
    let frames: Vec<_> = STAMPS
        .iter()
        .map(|s| {
            (
                load(&format!("euroc/cam0/{s}.png")),
                load(&format!("euroc/cam1/{s}.png")),
            )
        })
        .collect();
    let mut k = 0usize;
    let rotation = Rotation3::identity();
    let mut step = || {
        let (l, r) = &frames[k % frames.len()];
        k += 1;
        fe.process(k as f64 * 0.05, black_box(l), black_box(r), Some(&rotation))
            .map(|f| f.observations.len())
    };
    // Warm the tracks up.
    for _ in 0..4 {
        let _ = step();
    }
    c.bench_function("frontend/752x480-stereo", |b| b.iter(&mut step));
}

criterion_group!(benches, bench);
criterion_main!(benches);
