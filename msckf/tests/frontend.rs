//! The whole front end on consecutive real EuRoC stereo frames (the vehicle stands still) and
//! on bad input.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod real_data;

use msckf::{Camera, CameraModel, FeatureFrame, FrontEnd, FrontEndConfig, FrontEndError};
use nalgebra::{Rotation3, Vector2};
use real_data::{euroc_rig, gray};
use std::collections::HashMap;

const STAMPS: [&str; 4] = [
    "1403715273262142976",
    "1403715273312143104",
    "1403715273362142976",
    "1403715273412143104",
];

fn front_end() -> FrontEnd<Camera, Camera> {
    FrontEnd::new(euroc_rig().0, FrontEndConfig::default()).expect("front end")
}

fn frame(k: usize) -> (f64, image::GrayImage, image::GrayImage) {
    let s = STAMPS[k];
    (
        s.parse::<f64>().expect("stamp") * 1e-9,
        gray(&format!("euroc/cam0/{s}.png")),
        gray(&format!("euroc/cam1/{s}.png")),
    )
}

/// Observations agree with the features' pixels and with the stereo calibration.
fn check_frame(fe: &FrontEnd<Camera, Camera>, out: &FeatureFrame) {
    let rig = fe.rig();
    assert_eq!(out.observations.len(), fe.features().len());
    let mut seen = std::collections::HashSet::new();
    for (o, f) in out.observations.iter().zip(fe.features()) {
        assert!(seen.insert(o.id), "duplicate id {}", o.id);
        assert_eq!(o.id, f.id);
        assert!(o.is_finite());
        let p0 = rig.cam0.normalized_to_pixel(&Vector2::new(o.u0, o.v0));
        let p1 = rig.cam1.normalized_to_pixel(&Vector2::new(o.u1, o.v1));
        assert!((p0 - Vector2::new(f64::from(f.px0.0), f64::from(f.px0.1))).norm() < 1e-6);
        assert!((p1 - Vector2::new(f64::from(f.px1.0), f64::from(f.px1.1))).norm() < 1e-6);
        let epi =
            rig.epipolar_distance(&Vector2::new(o.u0, o.v0), &Vector2::new(o.u1, o.v1)) * 457.0;
        assert!(epi <= 1.0 + 1e-9, "epipolar distance {epi} px");
    }
}

#[test]
fn features_keep_their_ids_over_consecutive_real_frames() {
    let mut fe = front_end();
    let mut lengths: HashMap<u64, u32> = HashMap::new();
    for k in 0..STAMPS.len() {
        let (t, l, r) = frame(k);
        let out = fe
            .process(t, &l, &r, Some(&Rotation3::identity()))
            .expect("frame");
        assert_eq!(out.stamp, t);
        check_frame(&fe, &out);
        let stats = fe.stats();
        println!("frame {k}: {stats:?}");
        if k == 0 {
            assert!(
                out.observations.len() >= 50,
                "{} features",
                out.observations.len()
            );
            assert_eq!(stats.added, out.observations.len());
        } else {
            // Standing still: almost every feature survives, and keeps its id.
            let survived =
                stats.before - stats.lost_tracking - stats.lost_stereo - stats.lost_ransac;
            assert!(survived as f64 >= 0.85 * stats.before as f64, "{stats:?}");
            for f in fe.features() {
                if let Some(&len) = lengths.get(&f.id) {
                    assert_eq!(f.track_length, len + 1, "feature {}", f.id);
                } else {
                    assert_eq!(f.track_length, 1);
                }
            }
        }
        lengths = fe
            .features()
            .iter()
            .map(|f| (f.id, f.track_length))
            .collect();
    }
}

#[test]
fn bad_frames_are_refused_or_give_no_features() {
    let mut fe = front_end();
    let (t, l, r) = frame(0);
    let first = fe.process(t, &l, &r, None).expect("frame");
    let before = fe.features().to_vec();
    // Wrong size, out of order, NaN time: errors, state unchanged.
    let small = image::GrayImage::new(320, 240);
    assert!(matches!(
        fe.process(t + 0.05, &small, &r, None),
        Err(FrontEndError::Image(_))
    ));
    assert!(matches!(
        fe.process(t, &l, &r, None),
        Err(FrontEndError::Timestamp { .. })
    ));
    assert!(matches!(
        fe.process(f64::NAN, &l, &r, None),
        Err(FrontEndError::Timestamp { .. })
    ));
    assert_eq!(fe.features(), &before[..]);
    // A NaN rotation is ignored.
    let nan = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_element(f64::NAN));
    let again = fe.process(t + 0.05, &l, &r, Some(&nan)).expect("frame");
    assert!(again.observations.len() >= first.observations.len() / 2);
    // Black and saturated frames: no features, no panic; then recovery.
    let (w, h) = l.dimensions();
    for (k, v) in [0u8, 255].into_iter().enumerate() {
        let flat = image::GrayImage::from_pixel(w, h, image::Luma([v]));
        let out = fe
            .process(t + 0.1 + 0.05 * k as f64, &flat, &flat, None)
            .expect("frame");
        assert!(out.observations.is_empty());
    }
    let back = fe.process(t + 0.3, &l, &r, None).expect("frame");
    assert!(back.observations.len() >= 50);
    assert!(
        back.observations
            .iter()
            .all(|o| o.id > before.iter().map(|f| f.id).max().unwrap_or(0))
    );
}
