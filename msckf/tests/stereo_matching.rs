//! Stereo matching on the real EuRoC pairs: KLT matches against the calibrated epipolar
//! geometry and plausible depths (the room is 1–10 m deep), with the residuals and depths
//! computed here from the two `sensor.yaml` files, independently of the matcher.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod real_data;

use msckf::{
    Camera, CameraModel, FastConfig, FastDetector, FlowPyramid, GridConfig, GridSelector,
    KltConfig, KltTracker, StereoConfig, StereoMatcher, StereoRig,
};
use nalgebra::{Isometry3, Vector2, Vector3};
use real_data::{euroc_rig, gray};

const STAMPS: [&str; 5] = [
    "1403715273262142976",
    "1403715273312143104",
    "1403715273362142976",
    "1403715273412143104",
    "1403715276262142976",
];

struct Calib {
    rig: StereoRig<Camera, Camera>,
    t_c1_c0: Isometry3<f64>,
    f1: f64,
}

fn calib() -> Calib {
    let (rig, t_c1_c0) = euroc_rig();
    // EuRoC cam1 fu = 457.587, fv = 456.134: their mean.
    let f1 = 0.5 * (457.587 + 456.134);
    Calib { rig, t_c1_c0, f1 }
}

/// Distance (cam1 pixels) of the cam1 ray from the plane through both optical centres and the
/// cam0 ray, and the depth (cam0 z) of the midpoint of the two rays' closest points.
fn residual_and_depth(c: &Calib, xn0: Vector2<f64>, xn1: Vector2<f64>) -> (f64, f64) {
    let r = c.t_c1_c0.rotation.to_rotation_matrix();
    let t = c.t_c1_c0.translation.vector;
    // Everything in the cam1 frame: centre of cam0 at t, cam0 ray direction R x0.
    let d0 = r * Vector3::new(xn0.x, xn0.y, 1.0);
    let d1 = Vector3::new(xn1.x, xn1.y, 1.0);
    let normal = t.cross(&d0).normalize();
    // Epipolar line in the cam1 image plane: normal · (u, v, 1) = 0.
    let dist = normal.dot(&d1).abs() / normal.xy().norm();
    // Closest points of the rays t + a d0 and b d1.
    let w = t;
    let (aa, ab, bb) = (d0.dot(&d0), d0.dot(&d1), d1.dot(&d1));
    let (dw, ew) = (d0.dot(&w), d1.dot(&w));
    let den = aa * bb - ab * ab;
    let a = (ab * ew - bb * dw) / den;
    let b = (aa * ew - ab * dw) / den;
    let mid_c1 = 0.5 * ((w + a * d0) + b * d1);
    let mid_c0 = c.t_c1_c0.inverse_transform_point(&mid_c1.into());
    (dist * c.f1, mid_c0.z)
}

fn corners(img: &image::GrayImage) -> Vec<(f32, f32)> {
    let (w, h) = img.dimensions();
    let mut fast = FastDetector::new(w, h).expect("fast");
    let found = fast
        .detect(
            img,
            &FastConfig {
                threshold: 10,
                nonmax_suppression: true,
            },
        )
        .expect("detect")
        .to_vec();
    let mut grid = GridSelector::new(w, h, GridConfig::default(), found.len()).expect("grid");
    grid.select(&found, &[])
        .expect("select")
        .iter()
        .map(|c| (f32::from(c.x), f32::from(c.y)))
        .collect()
}

#[test]
fn stereo_matches_agree_with_the_calibration_and_have_plausible_depths() {
    let c = calib();
    let (w, h) = c.rig.cam0.resolution();
    // The front end's stereo tracker: the default, with its forward–backward check.
    let mut tracker = KltTracker::new(KltConfig::default()).expect("klt");
    let (mut p0, mut p1) = (
        FlowPyramid::new(w, h, 4).expect("p"),
        FlowPyramid::new(w, h, 4).expect("p"),
    );
    let unchecked = StereoConfig {
        max_epipolar_px: 1e9,
        min_depth: 1e-6,
        max_depth: 1e9,
    };
    let mut raw = StereoMatcher::new(unchecked).expect("matcher");
    let mut checked = StereoMatcher::new(StereoConfig::default()).expect("matcher");
    let mut out = Vec::new();
    for stamp in STAMPS {
        let (l, r) = (
            gray(&format!("euroc/cam0/{stamp}.png")),
            gray(&format!("euroc/cam1/{stamp}.png")),
        );
        p0.build(&l).expect("build");
        p1.build(&r).expect("build");
        let pts = corners(&l);
        assert!(pts.len() >= 150, "{stamp}: {} corners", pts.len());
        // KLT alone: how well do its matches agree with the calibration?
        raw.match_points(&c.rig, &mut tracker, &p0, &p1, &pts, &mut out)
            .expect("match");
        let mut residuals = Vec::new();
        let mut depths = Vec::new();
        for (p, m) in pts.iter().zip(&out).filter(|(_, m)| m.is_matched()) {
            let xn0 = c
                .rig
                .cam0
                .pixel_to_normalized(&Vector2::new(f64::from(p.0), f64::from(p.1)))
                .expect("xn0");
            let xn1 = c
                .rig
                .cam1
                .pixel_to_normalized(&Vector2::new(f64::from(m.x), f64::from(m.y)))
                .expect("xn1");
            let (res, depth) = residual_and_depth(&c, xn0, xn1);
            // The matcher's own epipolar distance agrees with this one.
            assert!(
                (res - m.epipolar_px).abs() < 0.01 * res.max(1.0),
                "{res} vs {}",
                m.epipolar_px
            );
            residuals.push(res);
            if res < 1.0 {
                depths.push(depth);
            }
        }
        residuals.sort_by(f64::total_cmp);
        let n = residuals.len();
        let under = residuals.iter().filter(|&&r| r < 1.0).count();
        let plausible = depths
            .iter()
            .filter(|&&d| (1.0..=10.0).contains(&d))
            .count();
        println!(
            "{stamp}: {n} KLT matches of {} corners, {under} under 1 px (median {:.3} px), {plausible} of {} at 1-10 m",
            pts.len(),
            residuals[n / 2],
            depths.len()
        );
        // Many grid corners lie on the floor, whose view differs between the cameras; the
        // backward check rejects most of those.
        assert!(
            n as f64 >= 0.3 * pts.len() as f64,
            "{stamp}: {n} of {}",
            pts.len()
        );
        assert!(
            under as f64 >= 0.9 * n as f64,
            "{stamp}: {under} of {n} under 1 px"
        );
        assert!(
            residuals[n / 2] < 0.3,
            "{stamp}: median {}",
            residuals[n / 2]
        );
        assert!(
            plausible as f64 >= 0.95 * depths.len() as f64,
            "{stamp}: {plausible} of {}",
            depths.len()
        );
        // With the checks on, every match is within 1 px and 0.2–100 m, and few are lost.
        checked
            .match_points(&c.rig, &mut tracker, &p0, &p1, &pts, &mut out)
            .expect("match");
        let kept = out.iter().filter(|m| m.is_matched()).count();
        for m in out.iter().filter(|m| m.is_matched()) {
            assert!(
                m.epipolar_px <= 1.0 && (0.2..=100.0).contains(&m.depth),
                "{m:?}"
            );
        }
        assert!(
            kept as f64 >= 0.85 * n as f64,
            "{stamp}: {kept} of {n} kept"
        );
    }
}
