//! The whole front end on one 752×480 EuRoC stereo frame (goal ≤ 5 ms): both pyramids,
//! temporal tracking of the features with the backward check, stereo matching of the tracked
//! features, two-point RANSAC in both cameras, FAST detection and grid refill, and stereo
//! matching of the new features.
//!
//! - `frontend/752x480-stereo`: four consecutive real EuRoC frames (the vehicle still, ~70
//!   features), processed in a cycle.
//! - `frontend/752x480-moving`: a moving camera, as many features as a moving sequence has
//!   (150–250): 40 stereo frames rendered through the EuRoC calibration in a procedural car
//!   park (`msckf::sim`), the camera swinging ±0.5 m along the aisle, ±0.15 m across it and
//!   panning ±20° in yaw with a 2 s period (up to 1.6 m/s and 1.1 rad/s: the rotation alone
//!   moves the image by up to 25 px per frame), so the cycle closes on itself and new content
//!   enters at the borders; also with the former symmetric backward check
//!   (`-symmetric-check`) for the ratio.

// Benchmark set-up: a failed unwrap is a broken benchmark.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
use criterion::{Criterion, criterion_group, criterion_main};
use image::GrayImage;
use msckf::sim::{CorridorConfig, RenderConfig, Scene, StereoRenderer, euroc_cameras};
use msckf::{CameraModel, FrontEnd, FrontEndConfig, StereoRig, load_euroc_camera};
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

/// A stereo pair and the left camera's rotation since the previous frame (the gyro's
/// prediction).
type Frame = (GrayImage, GrayImage, Rotation3<f64>);

/// Benchmarks `fe` on `frames` processed in a cycle, after `warm_up` cycles to fill the grid
/// and reach steady tracks; prints the features per frame over one more cycle.
fn cycle<C0: CameraModel, C1: CameraModel>(
    c: &mut Criterion,
    name: &str,
    mut fe: FrontEnd<C0, C1>,
    frames: &[Frame],
    warm_up: usize,
) {
    let mut k = 0usize;
    let mut step = || {
        let (l, r, rotation) = &frames[k % frames.len()];
        k += 1;
        fe.process(k as f64 * 0.05, black_box(l), black_box(r), Some(rotation))
            .map(|f| f.observations.len())
    };
    for _ in 0..warm_up * frames.len() {
        step().unwrap();
    }
    let features: usize = (0..frames.len()).map(|_| step().unwrap()).sum();
    eprintln!(
        "{name}: {:.0} features per frame",
        features as f64 / frames.len() as f64
    );
    c.bench_function(name, |b| b.iter(&mut step));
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
    let Ok(fe) = FrontEnd::new(rig, FrontEndConfig::default()) else {
        panic!("front end");
    };
    let frames: Vec<Frame> = STAMPS
        .iter()
        .map(|s| {
            (
                load(&format!("euroc/cam0/{s}.png")),
                load(&format!("euroc/cam1/{s}.png")),
                Rotation3::identity(),
            )
        })
        .collect();
    cycle(c, "frontend/752x480-stereo", fe, &frames, 1);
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
    let frames: Vec<Frame> = (0..MOVING_FRAMES)
        .map(|k| {
            let (mut l, mut r) = renderer.new_images();
            renderer
                .render(&scene, &moving_pose(k), k as u64, &mut l, &mut r)
                .unwrap();
            let prev = moving_pose((k + MOVING_FRAMES - 1) % MOVING_FRAMES);
            let r_cur_prev = moving_pose(k).rotation.inverse() * prev.rotation;
            (l, r, r_cur_prev.to_rotation_matrix())
        })
        .collect();
    // The default front end, and the same with the former default check: symmetric, over the
    // forward track's levels, 1 px.
    let symmetric = FrontEndConfig::from_yaml_str(
        "forward_backward: 1.0\nbackward_start: symmetric\nbackward_max_level: 3",
    )
    .unwrap();
    for (name, config) in [
        ("frontend/752x480-moving", FrontEndConfig::default()),
        ("frontend/752x480-moving-symmetric-check", symmetric),
    ] {
        let rig = StereoRig::new(cam0, cam1, t_c1_c0).unwrap();
        cycle(c, name, FrontEnd::new(rig, config).unwrap(), &frames, 2);
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
