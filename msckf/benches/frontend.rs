//! The whole front end on one 752×480 EuRoC stereo frame (goal ≤ 5 ms): both pyramids,
//! temporal tracking of the features with the backward check, stereo matching of the tracked
//! features, two-point RANSAC in both cameras, FAST detection and grid refill, and stereo
//! matching of the new features.
//!
//! - `frontend/752x480-stereo`: four consecutive real EuRoC frames (the vehicle still, ~70
//!   features), processed in a cycle.
//! - `frontend/752x480-moving`: a moving camera, as many features as a moving sequence has
//!   (150–250): 40 stereo frames rendered through the EuRoC calibration in a procedural car
//!   park (`msckf::sim`), the camera swinging ±0.5 m along the aisle and panning ±20° in yaw
//!   with a 2 s period (up to 1.6 m/s and 0.63 rad/s), so the cycle closes on itself and every
//!   frame sees tracks moving by up to ~15 px and new content entering at the borders; also
//!   with the symmetric backward check (`-symmetric-check`) for the ratio.

// Benchmark set-up: a failed unwrap is a broken benchmark.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
use criterion::{Criterion, criterion_group, criterion_main};
use msckf::sim::{CorridorConfig, RenderConfig, Scene, StereoRenderer, euroc_cameras};
use msckf::{BackwardStart, FrontEnd, FrontEndConfig, StereoRig, load_euroc_camera};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector2};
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
    moving(c, t_c1_c0);
}

/// Frames of one period of the moving camera.
const MOVING_FRAMES: usize = 40;

/// cam0's pose (world from camera) at frame `k` of the periodic motion.
fn moving_pose(k: usize) -> Isometry3<f64> {
    let phase = std::f64::consts::TAU * k as f64 / MOVING_FRAMES as f64;
    // Camera axes z forward, x right, y down, looking along world +x from 1.2 m up.
    let base = Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
    ));
    let yaw = Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), 0.35 * (phase + 1.0).sin());
    Isometry3::from_parts(
        Translation3::new(4.0 + 0.5 * phase.sin(), 0.15 * (2.0 * phase).sin(), 1.2),
        UnitQuaternion::from_rotation_matrix(&(yaw * base)),
    )
}

fn moving(c: &mut Criterion, t_c1_c0: Isometry3<f64>) {
    let path: Vec<Vector2<f64>> = (0..=24)
        .map(|k| Vector2::new(0.5 * k as f64, 0.0))
        .collect();
    let scene = Scene::around_path(&path, &CorridorConfig::default(), 3).unwrap();
    let (cam0, cam1) = euroc_cameras().unwrap();
    let mut renderer = StereoRenderer::new(cam0, cam1, t_c1_c0, RenderConfig::default()).unwrap();
    let frames: Vec<_> = (0..MOVING_FRAMES)
        .map(|k| {
            let (mut l, mut r) = renderer.new_images();
            renderer
                .render(&scene, &moving_pose(k), k as u64, &mut l, &mut r)
                .unwrap();
            // The left camera's rotation since the previous frame (the gyro's prediction).
            let prev = moving_pose((k + MOVING_FRAMES - 1) % MOVING_FRAMES);
            let r_cur_prev = moving_pose(k).rotation.inverse() * prev.rotation;
            (l, r, r_cur_prev.to_rotation_matrix())
        })
        .collect();
    // The default front end, and the same with the tracker's own symmetric backward check
    // (levels 0–3, 1 px), the front end's default before the check from the origin.
    let symmetric = {
        let mut c = FrontEndConfig::default();
        for k in [&mut c.klt, &mut c.stereo_klt, &mut c.stereo_refine_klt] {
            k.forward_backward = Some(1.0);
            k.backward_start = BackwardStart::Symmetric;
            k.backward_max_level = None;
        }
        c
    };
    for (name, config) in [
        ("frontend/752x480-moving", FrontEndConfig::default()),
        ("frontend/752x480-moving-symmetric-check", symmetric),
    ] {
        let rig = StereoRig::new(cam0, cam1, t_c1_c0).unwrap();
        let mut fe = FrontEnd::new(rig, config).unwrap();
        let mut k = 0usize;
        let mut step = || {
            let (l, r, rotation) = &frames[k % MOVING_FRAMES];
            k += 1;
            fe.process(k as f64 * 0.05, black_box(l), black_box(r), Some(rotation))
                .map(|f| f.observations.len())
        };
        // Two periods to fill the grid and reach steady tracks, a third to count the features.
        for _ in 0..2 * MOVING_FRAMES {
            step().unwrap();
        }
        let features: usize = (0..MOVING_FRAMES).map(|_| step().unwrap()).sum();
        eprintln!(
            "{name}: {:.0} features per frame",
            features as f64 / MOVING_FRAMES as f64
        );
        c.bench_function(name, |b| b.iter(&mut step));
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
