//! The whole pipeline (front end + filter) on the real EuRoC V1_01 frames in `../shared`, where
//! the vehicle stands still: the estimate stays within 2 cm of where it started and the
//! estimated gyro bias matches the ground-truth bias within 0.002 rad/s per axis.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod real_data;

use msckf::dataset::load_euroc_sequence;
use msckf::{FrontEnd, FrontEndConfig, Msckf, MsckfConfig, StereoRig, Vio};
use nalgebra::Vector3;
use std::path::PathBuf;

/// Ground-truth gyro bias `(bwx, bwy, bwz)` at the row nearest `t` of `V1_01_easy.csv`.
fn true_gyro_bias(dir: &std::path::Path, t: f64) -> Vector3<f64> {
    let text =
        std::fs::read_to_string(dir.join("groundtruth/V1_01_easy.csv")).expect("ground truth");
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            l.split(',')
                .map(|v| v.trim().parse::<f64>().expect("number"))
                .collect::<Vec<_>>()
        })
        .min_by(|a, b| (a[0] * 1e-9 - t).abs().total_cmp(&(b[0] * 1e-9 - t).abs()))
        .map(|r| Vector3::new(r[11], r[12], r[13]))
        .expect("rows")
}

#[test]
fn standing_still_on_real_data() {
    let Some(dir) = real_data::shared_euroc() else {
        return;
    };
    let seq = load_euroc_sequence(dir.join("mav0")).expect("sequence");
    assert_eq!(seq.frames.len(), 95);
    let t_c1_c0 = seq.cam1.t_body_sensor.inverse() * seq.cam0.t_body_sensor;
    let cfg = MsckfConfig {
        t_body_cam0: seq.cam0.t_body_sensor,
        t_cam1_cam0: t_c1_c0,
        ..MsckfConfig::default()
    };
    let rig = StereoRig::new(seq.cam0.camera, seq.cam1.camera, t_c1_c0).expect("rig");
    let mut vio = Vio::new(
        FrontEnd::new(rig, FrontEndConfig::default()).expect("front end"),
        Msckf::new(cfg).expect("filter"),
    );
    let mut imu = seq.imu.iter().peekable();
    let (mut start, mut worst, mut fused) = (None, 0.0f64, 0);
    for frame in &seq.frames {
        let t = frame.stamp();
        while let Some(s) = imu.next_if(|s| s.stamp <= t) {
            vio.process_imu(s).expect("imu");
        }
        let load = |p: &PathBuf| image::open(p).expect("image").into_luma8();
        let obs = vio
            .track(t, &load(&frame.left), &load(&frame.right))
            .expect("front end");
        assert!(!obs.observations.is_empty());
        if vio.update(&obs).expect("filter").filter.initialized {
            let p = vio.filter().position();
            let p0 = *start.get_or_insert(p);
            worst = worst.max((p - p0).norm());
            fused += 1;
        }
    }
    let f = vio.filter();
    let truth = true_gyro_bias(&dir, f.stamp());
    let err = f.gyro_bias() - truth;
    println!(
        "{fused} frames fused; largest distance from the start {:.4} m; gyro bias {:?} vs {:?} (error {:?})",
        worst,
        f.gyro_bias().as_slice(),
        truth.as_slice(),
        err.as_slice()
    );
    assert!(fused >= 40, "only {fused} frames after initialisation");
    assert!(worst < 0.02, "moved {worst} m while standing still");
    for k in 0..3 {
        assert!(
            err[k].abs() < 0.002,
            "gyro bias axis {k}: error {} rad/s",
            err[k]
        );
    }
}
