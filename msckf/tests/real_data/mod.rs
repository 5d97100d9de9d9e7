//! Shared helpers of the tests on real images: the committed test data, the EuRoC rig, and the
//! shared EuRoC folder next to the repository.
#![allow(dead_code)]

use msckf::{Camera, StereoRig, load_euroc_camera};
use nalgebra::Isometry3;
use std::path::{Path, PathBuf};

/// A file of `msckf/tests/data`.
pub fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

/// An 8-bit gray image of `msckf/tests/data`.
pub fn gray(rel: &str) -> image::GrayImage {
    image::open(data(rel)).expect("image").into_luma8()
}

/// The EuRoC stereo rig from the committed `sensor.yaml` files, and `T_c1_c0`.
pub fn euroc_rig() -> (StereoRig<Camera, Camera>, Isometry3<f64>) {
    let c0 = load_euroc_camera(data("euroc/cam0/sensor.yaml")).expect("cam0");
    let c1 = load_euroc_camera(data("euroc/cam1/sensor.yaml")).expect("cam1");
    let t_c1_c0 = c1.t_body_sensor.inverse() * c0.t_body_sensor;
    (
        StereoRig::new(c0.camera, c1.camera, t_c1_c0).expect("rig"),
        t_c1_c0,
    )
}

/// `../shared/data/euroc-v1-01` if present. Under CI (`CI` set) its absence fails the test;
/// elsewhere the test prints one line and is skipped.
pub fn shared_euroc() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/euroc-v1-01");
    if dir.join("mav0/imu0/data.csv").is_file() {
        return Some(dir);
    }
    assert!(
        std::env::var("CI").is_err(),
        "CI: {} is missing",
        dir.display()
    );
    println!(
        "skipped: {} not found (the shared EuRoC data is not next to this clone)",
        dir.display()
    );
    None
}
