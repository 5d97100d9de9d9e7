//! Camera models against independent answers: OpenCV's `projectPoints` and
//! `fisheye::projectPoints`, round trips, finite-difference Jacobians, the EuRoC calibration.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use approx::assert_relative_eq;
use msckf::{
    CalibrationError, Camera, CameraError, CameraModel, Equidistant, Intrinsics, PinholeCamera,
    RadialTangential, StereoRig, load_euroc_camera, parse_euroc_camera,
};
use nalgebra::{Isometry3, Matrix2, Matrix2x3, Vector2, Vector3};
use proptest::prelude::*;
use std::path::Path;
use std::sync::LazyLock;

fn data(rel: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

fn euroc_cam0() -> PinholeCamera<RadialTangential> {
    let k = Intrinsics::new(458.654, 457.296, 367.215, 248.375).unwrap();
    let d = RadialTangential::new(-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05).unwrap();
    PinholeCamera::new(k, d, 752, 480).unwrap()
}

/// TUM-VI cam0 (Kalibr equidistant), 512×512.
fn fisheye() -> PinholeCamera<Equidistant> {
    let k = Intrinsics::new(190.978477, 190.973307, 254.931706, 256.897442).unwrap();
    let d = Equidistant::new([
        0.0034823894022493434,
        0.0007150348452162257,
        -0.0020532361418706202,
        0.00020293673591811182,
    ])
    .unwrap();
    PinholeCamera::new(k, d, 512, 512).unwrap()
}

/// A synthetic radtan camera with strong tangential and k3 terms, to exercise every term.
fn radtan_k3() -> PinholeCamera<RadialTangential> {
    let k = Intrinsics::new(700.0, 690.0, 640.0, 360.0).unwrap();
    let d = RadialTangential::with_k3(-0.12, 0.03, 0.002, -0.0015, -0.004).unwrap();
    PinholeCamera::new(k, d, 1280, 720).unwrap()
}

#[test]
fn projection_matches_opencv() {
    let text = std::fs::read_to_string(data("camera/opencv_projections.csv")).unwrap();
    let (radtan, fish) = (euroc_cam0(), fisheye());
    let mut worst = [0.0f64; 2];
    let mut count = [0usize; 2];
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let v: Vec<f64> = f[1..].iter().map(|s| s.parse().unwrap()).collect();
        let p = Vector3::new(v[0], v[1], v[2]);
        let expected = Vector2::new(v[3], v[4]);
        let (i, px) = match f[0] {
            "radtan" => (0, radtan.project(&p).unwrap()),
            "equidistant" => (1, fish.project(&p).unwrap()),
            other => panic!("unknown model {other}"),
        };
        worst[i] = worst[i].max((px - expected).norm());
        count[i] += 1;
    }
    println!(
        "max |ours − OpenCV|: radtan {:.3e} px, equidistant {:.3e} px",
        worst[0], worst[1]
    );
    assert_eq!(count, [200, 200]);
    assert!(worst[0] < 1e-9 && worst[1] < 1e-9, "{worst:?}");
}

/// Max round-trip error pixel → normalised → pixel over a grid covering the whole image (for the
/// fisheye: the part of it less than 85° off the axis; the TUM-VI lens sees 195°).
fn round_trip_px(cam: &impl CameraModel, step: f64) -> f64 {
    let (w, h) = cam.resolution();
    let mut worst = 0.0f64;
    let mut v = 0.0;
    while v <= f64::from(h) - 1.0 {
        let mut u = 0.0;
        while u <= f64::from(w) - 1.0 {
            let px = Vector2::new(u, v);
            match cam.pixel_to_normalized(&px) {
                Ok(xn) => worst = worst.max((cam.normalized_to_pixel(&xn) - px).norm()),
                // Only beyond 85° (θ_d > 1.49 rad for this lens) may a pixel have no inverse.
                Err(CameraError::OutsideValidRegion { .. })
                    if fisheye_angle(&px) > 85f64.to_radians() => {}
                Err(e) => panic!("{px:?}: {e}"),
            }
            u += step;
        }
        v += step;
    }
    worst
}

/// Distorted angle θ_d of a pixel of the fisheye (≈ θ for this nearly ideal lens); 0 for the
/// pinhole test cameras, whose whole image must invert.
fn fisheye_angle(px: &Vector2<f64>) -> f64 {
    let Camera::Equidistant(cam) = &CAMERAS[1] else {
        unreachable!("CAMERAS[1] is the fisheye")
    };
    let k = cam.intrinsics();
    Vector2::new((px.x - k.cx) / k.fx, (px.y - k.cy) / k.fy).norm()
}

#[test]
fn undistort_distort_round_trip_below_1e_6_px() {
    let errors = [
        round_trip_px(&euroc_cam0(), 7.3),
        round_trip_px(&fisheye(), 5.3),
        round_trip_px(&radtan_k3(), 11.1),
    ];
    println!(
        "round trip max error (px): euroc radtan {:.2e}, fisheye {:.2e}, radtan+k3 {:.2e}",
        errors[0], errors[1], errors[2]
    );
    for e in errors {
        assert!(e < 1e-6, "{errors:?}");
    }
}

/// Central differences of `f` at `x` (2 inputs).
fn fd2(f: impl Fn(&Vector2<f64>) -> Vector2<f64>, x: &Vector2<f64>, h: f64) -> Matrix2<f64> {
    let mut j = Matrix2::zeros();
    for k in 0..2 {
        let mut e = Vector2::zeros();
        e[k] = h;
        j.set_column(k, &((f(&(x + e)) - f(&(x - e))) / (2.0 * h)));
    }
    j
}

fn fd3(f: impl Fn(&Vector3<f64>) -> Vector2<f64>, x: &Vector3<f64>, h: f64) -> Matrix2x3<f64> {
    let mut j = Matrix2x3::zeros();
    for k in 0..3 {
        let mut e = Vector3::zeros();
        e[k] = h;
        j.set_column(k, &((f(&(x + e)) - f(&(x - e))) / (2.0 * h)));
    }
    j
}

/// Relative difference `‖A − B‖ / max(‖B‖, 1)`.
fn rel<const C: usize>(a: &nalgebra::SMatrix<f64, 2, C>, b: &nalgebra::SMatrix<f64, 2, C>) -> f64 {
    (a - b).norm() / b.norm().max(1.0)
}

fn jacobian_errors(cam: &impl CameraModel, p: &Vector3<f64>) -> [f64; 3] {
    let (_, j_proj) = cam.project_with_jacobian(p).unwrap();
    let fd_proj = fd3(|q| cam.project(q).unwrap(), p, 1e-6 * p.z);
    let xn = Vector2::new(p.x / p.z, p.y / p.z);
    let (_, j_dist) = cam.normalized_to_pixel_with_jacobian(&xn);
    let fd_dist = fd2(|q| cam.normalized_to_pixel(q), &xn, 1e-7);
    let px = cam.project(p).unwrap();
    let (_, j_undist) = cam.pixel_to_normalized_with_jacobian(&px).unwrap();
    let fd_undist = fd2(|q| cam.pixel_to_normalized(q).unwrap(), &px, 1e-4);
    [
        rel(&j_proj, &fd_proj),
        rel(&j_dist, &fd_dist),
        rel(&j_undist, &fd_undist),
    ]
}

#[test]
fn jacobians_match_finite_differences() {
    let cams: [(&str, Camera); 3] = [
        ("euroc radtan", Camera::RadialTangential(euroc_cam0())),
        ("fisheye", Camera::Equidistant(fisheye())),
        ("radtan+k3", Camera::RadialTangential(radtan_k3())),
    ];
    for (name, cam) in &cams {
        let mut worst = [0.0f64; 3];
        // Points whose pixels cover the image, at 1–10 m, plus the optical axis itself.
        let (w, h) = cam.resolution();
        for i in 0..=10 {
            for j in 0..=10 {
                let px = Vector2::new(
                    f64::from(w - 1) * i as f64 / 10.0,
                    f64::from(h - 1) * j as f64 / 10.0,
                );
                let Ok(bearing) = cam.unproject(&px) else {
                    assert!(
                        matches!(cam, Camera::Equidistant(_)) && fisheye_angle(&px) > 1.4,
                        "{name} {px:?}"
                    );
                    continue;
                };
                let depth = 1.0 + 0.9 * ((i * 11 + j) % 11) as f64;
                let p = bearing.into_inner() * depth;
                let e = jacobian_errors(cam, &p);
                for k in 0..3 {
                    worst[k] = worst[k].max(e[k]);
                }
            }
        }
        let e = jacobian_errors(cam, &Vector3::new(0.0, 0.0, 2.0));
        for k in 0..3 {
            worst[k] = worst[k].max(e[k]);
        }
        println!(
            "{name}: max relative Jacobian error project {:.2e}, distort {:.2e}, undistort {:.2e}",
            worst[0], worst[1], worst[2]
        );
        assert!(worst.iter().all(|&e| e < 1e-6), "{name}: {worst:?}");
    }
}

/// The test cameras, built once for the property tests.
static CAMERAS: LazyLock<[Camera; 3]> = LazyLock::new(|| {
    [
        Camera::RadialTangential(euroc_cam0()),
        Camera::Equidistant(fisheye()),
        Camera::RadialTangential(radtan_k3()),
    ]
});

proptest! {
    #[test]
    fn distortion_jacobians_match_finite_differences(x in -0.9f64..0.9, y in -0.6f64..0.6) {
        let xn = Vector2::new(x, y);
        for cam in CAMERAS.iter() {
            let (_, j) = cam.normalized_to_pixel_with_jacobian(&xn);
            let fd = fd2(|q| cam.normalized_to_pixel(q), &xn, 1e-7);
            prop_assert!(rel(&j, &fd) < 1e-6, "{:?} {} {}", cam, j, fd);
        }
    }

    #[test]
    fn undistortion_never_panics(u in -1e6f64..1e6, v in -1e6f64..1e6) {
        // Far outside the image the model may not be invertible: an error, never a panic, and a
        // successful answer is always a true inverse.
        let cam = &CAMERAS[0];
        let px = Vector2::new(u, v);
        if let Ok(xn) = cam.pixel_to_normalized(&px) {
            prop_assert!((cam.normalized_to_pixel(&xn) - px).norm() < 1e-6 * (1.0 + px.norm()));
        }
    }
}

#[test]
fn bad_input_gives_typed_errors() {
    let cam = euroc_cam0();
    assert!(matches!(
        cam.project(&Vector3::new(0.1, 0.2, -1.0)),
        Err(CameraError::BehindCamera { .. })
    ));
    assert!(matches!(
        cam.project(&Vector3::new(0.1, 0.2, 0.0)),
        Err(CameraError::BehindCamera { .. })
    ));
    assert!(matches!(
        cam.project(&Vector3::new(f64::NAN, 0.2, 1.0)),
        Err(CameraError::NonFinite { .. })
    ));
    assert!(matches!(
        cam.pixel_to_normalized(&Vector2::new(f64::INFINITY, 1.0)),
        Err(CameraError::NonFinite { .. })
    ));
    // A strong barrel distortion (k1 = −0.5) folds at r = √(2/3): its distorted radius never
    // exceeds 0.544, and pixels beyond that have no undistorted position.
    let folding = PinholeCamera::new(
        Intrinsics::new(400.0, 400.0, 320.0, 240.0).unwrap(),
        RadialTangential::new(-0.5, 0.0, 0.0, 0.0).unwrap(),
        640,
        480,
    )
    .unwrap();
    assert_relative_eq!(
        folding.valid_radius(),
        (2.0f64 / 3.0).sqrt(),
        epsilon = 1e-9
    );
    let beyond = Vector2::new(320.0 + 400.0 * 0.6, 240.0);
    assert!(matches!(
        folding.pixel_to_normalized(&beyond),
        Err(CameraError::OutsideValidRegion { .. })
    ));
    let inside = Vector2::new(320.0 + 400.0 * 0.5, 240.0);
    let xn = folding.pixel_to_normalized(&inside).unwrap();
    assert!(
        xn.norm() < folding.valid_radius()
            && (folding.normalized_to_pixel(&xn) - inside).norm() < 1e-9
    );
    // The EuRoC lens does not fold (9 k1² < 20 k2): even far pixels invert, on the right branch.
    assert!(cam.valid_radius() >= 49.9);
    // Behind a fisheye (θ > 90°) there is no normalised point.
    assert!(matches!(
        fisheye().pixel_to_normalized(&Vector2::new(0.0, 0.0)),
        Err(CameraError::OutsideValidRegion { .. })
    ));
    assert!(matches!(
        Intrinsics::new(0.0, 1.0, 0.0, 0.0),
        Err(CameraError::InvalidParameter { name: "fx", .. })
    ));
    assert!(RadialTangential::new(f64::NAN, 0.0, 0.0, 0.0).is_err());
    assert!(Equidistant::new([0.0, f64::INFINITY, 0.0, 0.0]).is_err());
}

fn euroc_rig() -> StereoRig<Camera, Camera> {
    let c0 = load_euroc_camera(data("euroc/cam0/sensor.yaml")).unwrap();
    let c1 = load_euroc_camera(data("euroc/cam1/sensor.yaml")).unwrap();
    let t_c1_c0 = c1.t_body_sensor.inverse() * c0.t_body_sensor;
    StereoRig::new(c0.camera, c1.camera, t_c1_c0).unwrap()
}

#[test]
fn euroc_calibration_loads() {
    let c0 = load_euroc_camera(data("euroc/cam0/sensor.yaml")).unwrap();
    assert_eq!(c0.camera.resolution(), (752, 480));
    assert_eq!(c0.rate_hz, 20.0);
    let k = c0.camera.intrinsics();
    assert_eq!(
        (k.fx, k.fy, k.cx, k.cy),
        (458.654, 457.296, 367.215, 248.375)
    );
    let Camera::RadialTangential(cam) = c0.camera else {
        panic!("radtan expected")
    };
    assert_eq!(
        *cam.distortion(),
        RadialTangential::new(-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05).unwrap()
    );
    assert_relative_eq!(
        c0.t_body_sensor.translation.vector,
        Vector3::new(-0.0216401454975, -0.064676986768, 0.00981073058949),
        epsilon = 1e-15
    );
    // The rotation is re-orthonormalised but stays within 1e-9 of the file's.
    let r = c0.t_body_sensor.rotation.to_rotation_matrix();
    assert_relative_eq!(r[(0, 1)], -0.999880929698, epsilon = 1e-9);
    assert_relative_eq!(r[(2, 2)], 0.999660727178, epsilon = 1e-9);
}

#[test]
fn euroc_stereo_geometry() {
    let rig = euroc_rig();
    // Kalibr's published T_cn_cnm1 for EuRoC has a baseline of 0.1101 m along −x of cam1.
    assert_relative_eq!(rig.baseline(), 0.110078, epsilon = 1e-5);
    let t = rig.t_c1_c0().translation.vector;
    assert!(
        t.x < -0.109 && t.y.abs() < 0.001 && t.z.abs() < 0.001,
        "{t}"
    );
    let mut worst_epi: f64 = 0.0;
    let mut worst_tri: f64 = 0.0;
    for i in 0..50 {
        let p0 = Vector3::new(
            -1.5 + 0.06 * i as f64,
            1.0 - 0.04 * i as f64,
            1.0 + 0.18 * i as f64,
        );
        let p1 = rig.t_c1_c0() * nalgebra::Point3::from(p0);
        let px0 = rig.cam0.project(&p0).unwrap();
        let px1 = rig.cam1.project(&p1.coords).unwrap();
        worst_epi = worst_epi.max(rig.epipolar_distance_px(&px0, &px1).unwrap());
        let xn0 = rig.cam0.pixel_to_normalized(&px0).unwrap();
        let xn1 = rig.cam1.pixel_to_normalized(&px1).unwrap();
        worst_tri = worst_tri.max((rig.triangulate(&xn0, &xn1).unwrap() - p0).norm());
        // Moving the match by δ along the line's normal n moves it δ off the line.
        let l = rig.essential() * Vector3::new(xn0.x, xn0.y, 1.0);
        let n = Vector2::new(l.x, l.y).normalize();
        let d = rig.epipolar_distance(&xn0, &(xn1 + n * 0.003));
        assert_relative_eq!(d, 0.003, epsilon = 1e-12);
    }
    assert!(worst_epi < 1e-10, "{worst_epi}");
    assert!(worst_tri < 1e-9, "{worst_tri}");
    // At infinite depth the prediction is the projection of a very far point.
    let px0 = Vector2::new(400.0, 250.0);
    let far = rig.cam0.unproject(&px0).unwrap().into_inner() * 1e9;
    let expected = rig
        .cam1
        .project(&(rig.t_c1_c0() * nalgebra::Point3::from(far)).coords)
        .unwrap();
    assert!((rig.predict_at_infinity(&px0).unwrap() - expected).norm() < 1e-6);
    // Parallel rays cannot be triangulated.
    let xn0 = Vector2::new(0.1, 0.05);
    let r = rig.t_c1_c0().rotation * Vector3::new(xn0.x, xn0.y, 1.0);
    let xn1 = Vector2::new(r.x / r.z, r.y / r.z);
    assert!(matches!(
        rig.triangulate(&xn0, &xn1),
        Err(CameraError::NoTriangulation { .. })
    ));
}

#[test]
fn stereo_rig_rejects_bad_extrinsics() {
    let c = Camera::RadialTangential(euroc_cam0());
    assert!(StereoRig::new(c, c, Isometry3::identity()).is_err());
    let nan = Isometry3::translation(f64::NAN, 0.0, 0.0);
    assert!(matches!(
        StereoRig::new(c, c, nan),
        Err(CameraError::NonFinite { .. })
    ));
}

const EQUIDISTANT_YAML: &str = "%YAML:1.0
sensor_type: camera
T_BS:
  cols: 4
  rows: 4
  data: [1.0, 0.0, 0.0, 0.1, 0.0, 1.0, 0.0, 0.2, 0.0, 0.0, 1.0, 0.3, 0.0, 0.0, 0.0, 1.0]
rate_hz: 20
resolution: [512, 512]
camera_model: pinhole
intrinsics: [190.978477, 190.973307, 254.931706, 256.897442]
distortion_model: equidistant
distortion_coefficients: [0.0034823894022493434, 0.0007150348452162257, -0.0020532361418706202, 0.00020293673591811182]
";

#[test]
fn equidistant_yaml_loads() {
    let c = parse_euroc_camera(EQUIDISTANT_YAML).unwrap();
    assert_eq!(c.camera, Camera::Equidistant(fisheye()));
    assert_relative_eq!(
        c.t_body_sensor.translation.vector,
        Vector3::new(0.1, 0.2, 0.3)
    );
}

#[test]
fn malformed_calibrations_are_rejected_with_the_field_named() {
    let cases: [(&str, &str, &str); 8] = [
        (
            "intrinsics: [190.978477, 190.973307, 254.931706, 256.897442]",
            "intrinsics: [190.9, 190.9, 254.9]",
            "intrinsics",
        ),
        (
            "distortion_model: equidistant",
            "distortion_model: kannala",
            "distortion_model",
        ),
        (
            "camera_model: pinhole",
            "camera_model: omni",
            "camera_model",
        ),
        (
            "resolution: [512, 512]",
            "resolution: [512.5, 512]",
            "resolution",
        ),
        (
            "intrinsics: [190.978477, 190.973307, 254.931706, 256.897442]",
            "intrinsics: [-190.9, 190.9, 254.9, 256.8]",
            "fx",
        ),
        ("0.0, 1.0, 0.0, 0.2", "0.0, 2.0, 0.0, 0.2", "T_BS"),
        ("0.0, 0.0, 0.0, 1.0]", "0.0, 0.0, 1.0, 1.0]", "T_BS"),
        ("rate_hz: 20\n", "", "(optional)"),
    ];
    for (from, to, field) in cases {
        let text = EQUIDISTANT_YAML.replacen(from, to, 1);
        assert_ne!(
            text, EQUIDISTANT_YAML,
            "case {field} did not change the text"
        );
        match parse_euroc_camera(&text) {
            Err(e) => assert!(e.to_string().contains(field), "{field}: {e}"),
            Ok(c) => assert_eq!(field, "(optional)", "{field} accepted: {c:?}"),
        }
    }
    let missing = EQUIDISTANT_YAML.replacen("intrinsics:", "intrinsic:", 1);
    assert!(matches!(
        parse_euroc_camera(&missing),
        Err(CalibrationError::MissingField("intrinsics"))
    ));
    assert!(matches!(
        parse_euroc_camera("a: [1, 2"),
        Err(CalibrationError::Yaml(_))
    ));
    assert!(matches!(
        load_euroc_camera("/nonexistent/sensor.yaml"),
        Err(CalibrationError::Io { .. })
    ));
}
