//! KLT tracker: sub-pixel shifts of a rendered image against their closed form, gyro
//! predictions against finite differences, and bad input.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use msckf::{
    BackwardStart, FlowPyramid, ImageError, KltConfig, KltTracker, PinholeCamera, Prediction,
    RadialTangential, Track, TrackStatus, predict_from_rotation,
};
use nalgebra::{Rotation3, Vector3};
use proptest::prelude::*;

const W: u32 = 160;
const H: u32 = 120;

/// A smooth textured scene (Gaussian blobs on a gradient), rendered at offset `(dx, dy)`:
/// pixel `(u, v)` shows scene point `(u − dx, v − dy)`, so scene content moves by `+(dx, dy)`.
fn render(dx: f64, dy: f64, gain: f64, bias: f64) -> image::GrayImage {
    let blobs = [
        (30.0, 25.0, 6.0, 120.0),
        (80.0, 60.0, 4.0, -90.0),
        (120.0, 30.0, 5.0, 100.0),
        (50.0, 90.0, 7.0, 80.0),
        (110.0, 95.0, 3.5, -70.0),
        (70.0, 20.0, 3.0, 90.0),
    ];
    image::GrayImage::from_fn(W, H, |u, v| {
        let (x, y) = (f64::from(u) - dx, f64::from(v) - dy);
        let mut val = 100.0 + 0.2 * x - 0.1 * y;
        for (cx, cy, s, a) in blobs {
            val += a * (-((x - cx).powi(2) + (y - cy).powi(2)) / (2.0 * s * s)).exp();
        }
        image::Luma([(gain * val + bias).round().clamp(0.0, 255.0) as u8])
    })
}

fn pyramid(img: &image::GrayImage) -> FlowPyramid {
    let mut p = FlowPyramid::new(img.width(), img.height(), 4).expect("pyramid");
    p.build(img).expect("build");
    p
}

fn track(
    config: KltConfig,
    a: &image::GrayImage,
    b: &image::GrayImage,
    pts: &[(f32, f32)],
) -> Vec<Track> {
    let mut t = KltTracker::new(config).expect("tracker");
    let mut out = Vec::new();
    t.track(&pyramid(a), &pyramid(b), pts, None, &mut out)
        .expect("track");
    out
}

const BLOB_POINTS: [(f32, f32); 4] = [(30.0, 25.0), (80.0, 60.0), (120.0, 30.0), (50.0, 90.0)];

#[test]
fn sub_pixel_shifts_are_recovered() {
    let a = render(0.0, 0.0, 1.0, 0.0);
    for (dx, dy) in [(0.3, -0.2), (2.75, 1.5), (-6.4, 4.1), (11.3, -7.7)] {
        let b = render(dx, dy, 1.0, 0.0);
        for t in BLOB_POINTS
            .iter()
            .zip(track(KltConfig::default(), &a, &b, &BLOB_POINTS))
        {
            let ((x, y), tr) = t;
            assert_eq!(
                tr.status,
                TrackStatus::Tracked,
                "shift ({dx}, {dy}) at ({x}, {y})"
            );
            let err = (f64::from(tr.x) - (f64::from(*x) + dx))
                .hypot(f64::from(tr.y) - (f64::from(*y) + dy));
            assert!(
                err < 0.05,
                "shift ({dx}, {dy}) at ({x}, {y}): error {err} px"
            );
        }
    }
}

#[test]
fn brightness_and_contrast_changes_are_compensated() {
    let a = render(0.0, 0.0, 1.0, 0.0);
    let b = render(1.6, -2.3, 0.7, 40.0);
    for ((x, y), tr) in BLOB_POINTS
        .iter()
        .zip(track(KltConfig::default(), &a, &b, &BLOB_POINTS))
    {
        assert!(tr.is_tracked());
        let err = (f64::from(tr.x) - (f64::from(*x) + 1.6))
            .hypot(f64::from(tr.y) - (f64::from(*y) - 2.3));
        assert!(err < 0.05, "({x}, {y}): error {err} px");
    }
}

#[test]
fn points_that_leave_the_image_are_rejected() {
    let a = render(0.0, 0.0, 1.0, 0.0);
    // Content moves 45 px right: the blob at x = 120 leaves the 160 px wide image.
    let b = render(45.0, 0.0, 1.0, 0.0);
    let out = track(
        KltConfig {
            max_level: 3,
            ..KltConfig::default()
        },
        &a,
        &b,
        &[(120.0, 30.0)],
    );
    assert!(!out[0].is_tracked(), "{:?}", out[0]);
}

#[test]
fn flat_black_and_saturated_images_give_no_tracks() {
    let pts = [(40.0, 40.0), (80.0, 60.0)];
    for v in [0u8, 255, 128] {
        let flat = image::GrayImage::from_pixel(W, H, image::Luma([v]));
        for t in track(KltConfig::default(), &flat, &flat, &pts) {
            assert_eq!(t.status, TrackStatus::LowTexture);
        }
    }
    // Textured previous image, black next image.
    let a = render(0.0, 0.0, 1.0, 0.0);
    let black = image::GrayImage::new(W, H);
    for t in track(KltConfig::default(), &a, &black, &BLOB_POINTS) {
        assert!(!t.is_tracked(), "{t:?}");
    }
}

#[test]
fn bad_points_and_sizes_are_reported() {
    let a = render(0.0, 0.0, 1.0, 0.0);
    let out = track(
        KltConfig::default(),
        &a,
        &a,
        &[
            (f32::NAN, 3.0),
            (3.0, f32::INFINITY),
            (-1.0, 5.0),
            (5.0, 1e30),
        ],
    );
    assert_eq!(out[0].status, TrackStatus::NonFinite);
    assert_eq!(out[1].status, TrackStatus::NonFinite);
    assert_eq!(out[2].status, TrackStatus::OutOfImage);
    assert_eq!(out[3].status, TrackStatus::OutOfImage);

    let mut t = KltTracker::new(KltConfig::default()).expect("tracker");
    let small = FlowPyramid::new(80, 60, 4).expect("pyramid");
    let mut out = Vec::new();
    assert!(matches!(
        t.track(&pyramid(&a), &small, &[(1.0, 1.0)], None, &mut out),
        Err(ImageError::SizeMismatch { .. })
    ));
    let shallow = FlowPyramid::new(W, H, 2).expect("pyramid");
    assert!(matches!(
        t.track(&shallow, &shallow, &[(1.0, 1.0)], None, &mut out),
        Err(ImageError::InvalidLevels(2))
    ));
    let p = pyramid(&a);
    assert!(matches!(
        t.track(&p, &p, &[(1.0, 1.0)], Some(&[]), &mut out),
        Err(ImageError::LengthMismatch {
            expected: 1,
            got: 0
        })
    ));
    for bad in [
        KltConfig {
            window: 20,
            ..KltConfig::default()
        },
        KltConfig {
            window: 1,
            ..KltConfig::default()
        },
        KltConfig {
            max_iterations: 0,
            ..KltConfig::default()
        },
        KltConfig {
            epsilon: f32::NAN,
            ..KltConfig::default()
        },
        KltConfig {
            min_eigenvalue: -1.0,
            ..KltConfig::default()
        },
        KltConfig {
            forward_backward: Some(0.0),
            ..KltConfig::default()
        },
        KltConfig {
            max_level: 9,
            ..KltConfig::default()
        },
    ] {
        assert!(
            matches!(
                KltTracker::new(bad),
                Err(ImageError::InvalidTrackerConfig { .. })
            ),
            "{bad:?}"
        );
    }
}

/// The forward–backward check in its cheap form (the backward track started at the origin, at
/// the finest level only) and in the symmetric one: both keep every correct track of a
/// sub-pixel shift, and both reject a track whose window was covered by other content in the
/// next image, which the forward track alone accepts.
#[test]
fn both_backward_checks_keep_true_tracks_and_reject_an_occluded_one() {
    let checks = [
        (BackwardStart::Symmetric, None, 1.0),
        (BackwardStart::Origin, Some(0), 0.25),
        (BackwardStart::Origin, Some(1), 0.5),
    ];
    let config = |(start, level, px): (BackwardStart, Option<usize>, f32)| KltConfig {
        backward_start: start,
        backward_max_level: level,
        forward_backward: Some(px),
        ..KltConfig::default()
    };
    let a = render(0.0, 0.0, 1.0, 0.0);
    for (dx, dy) in [(0.3, -0.2), (2.75, 1.5), (-6.4, 4.1), (11.3, -7.7)] {
        let b = render(dx, dy, 1.0, 0.0);
        for check in checks {
            for ((x, y), tr) in BLOB_POINTS
                .iter()
                .zip(track(config(check), &a, &b, &BLOB_POINTS))
            {
                assert!(
                    tr.is_tracked(),
                    "{check:?}, shift ({dx}, {dy}) at ({x}, {y})"
                );
                let err = (f64::from(tr.x) - (f64::from(*x) + dx))
                    .hypot(f64::from(tr.y) - (f64::from(*y) + dy));
                assert!(err < 0.05, "{check:?}, shift ({dx}, {dy}): error {err} px");
            }
        }
    }
    // The next image moved by (2, 1), the blob at (80, 60) covered by a grating that leaves
    // the window textured: the forward track settles somewhere on the grating.
    let mut b = render(2.0, 1.0, 1.0, 0.0);
    for v in 48..76 {
        for u in 68..96 {
            let g = 128.0 + 70.0 * (0.9 * f64::from(u) + 0.4 * f64::from(v)).sin();
            b.put_pixel(u, v, image::Luma([g as u8]));
        }
    }
    let occluded = [(80.0, 60.0)];
    let unchecked = KltConfig {
        forward_backward: None,
        ..KltConfig::default()
    };
    let forward = track(unchecked, &a, &b, &occluded)[0];
    assert!(forward.is_tracked(), "{forward:?}");
    for check in checks {
        let t = track(config(check), &a, &b, &occluded)[0];
        assert_eq!(t.status, TrackStatus::ForwardBackward, "{check:?}: {t:?}");
    }
}

fn euroc_cam0() -> PinholeCamera<RadialTangential> {
    let k = msckf::Intrinsics::new(458.654, 457.296, 367.215, 248.375).expect("intrinsics");
    let d = RadialTangential::new(-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05)
        .expect("distortion");
    PinholeCamera::new(k, d, 752, 480).expect("camera")
}

#[test]
fn rotation_prediction_and_its_jacobian_match_finite_differences() {
    let cam = euroc_cam0();
    let r = Rotation3::from_scaled_axis(Vector3::new(0.02, -0.05, 0.1));
    let pts = [(100.0f32, 80.0f32), (376.0, 240.0), (650.0, 400.0)];
    let mut out = Vec::new();
    predict_from_rotation(&cam, &r, &pts, &mut out);
    // The identity rotation predicts no motion and no deformation.
    let mut still = Vec::new();
    predict_from_rotation(&cam, &Rotation3::identity(), &pts, &mut still);
    for (p, s) in pts.iter().zip(&still) {
        assert!((s.x - p.0).abs() < 1e-3 && (s.y - p.1).abs() < 1e-3);
        for (a, b) in s.jacobian.iter().zip([1.0, 0.0, 0.0, 1.0]) {
            assert!((a - b).abs() < 1e-4);
        }
    }
    // Jacobian against central differences of the predicted position.
    let h = 0.5f32;
    for (p, pred) in pts.iter().zip(&out) {
        let mut probe = Vec::new();
        predict_from_rotation(
            &cam,
            &r,
            &[
                (p.0 + h, p.1),
                (p.0 - h, p.1),
                (p.0, p.1 + h),
                (p.0, p.1 - h),
            ],
            &mut probe,
        );
        let num = [
            (probe[0].x - probe[1].x) / (2.0 * h),
            (probe[2].x - probe[3].x) / (2.0 * h),
            (probe[0].y - probe[1].y) / (2.0 * h),
            (probe[2].y - probe[3].y) / (2.0 * h),
        ];
        for (a, b) in pred.jacobian.iter().zip(num) {
            assert!((a - b).abs() < 2e-3, "{:?} vs {num:?}", pred.jacobian);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// No point, prediction or deformation panics, and every tracked point is inside the image.
    #[test]
    fn any_input_is_safe(
        pts in prop::collection::vec((prop::num::f32::ANY, prop::num::f32::ANY), 1..6),
        offs in prop::collection::vec((-50.0f32..50.0, -50.0f32..50.0), 6),
        jac in prop::array::uniform4(prop::num::f32::ANY),
    ) {
        let a = render(0.0, 0.0, 1.0, 0.0);
        let b = render(3.0, -2.0, 1.0, 0.0);
        let (pa, pb) = (pyramid(&a), pyramid(&b));
        let mut t = KltTracker::new(KltConfig::default()).expect("tracker");
        let preds: Vec<Prediction> = pts.iter().zip(&offs).map(|(p, o)| Prediction { x: p.0 + o.0, y: p.1 + o.1, jacobian: jac }).collect();
        let mut out = Vec::new();
        t.track(&pa, &pb, &pts, Some(&preds), &mut out).expect("track");
        prop_assert_eq!(out.len(), pts.len());
        for tr in out.iter().filter(|t| t.is_tracked()) {
            prop_assert!(tr.x >= 0.0 && tr.y >= 0.0 && tr.x <= (W - 1) as f32 && tr.y <= (H - 1) as f32);
        }
    }
}
