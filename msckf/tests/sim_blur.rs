//! Motion blur of the stereo renderer (`StereoRenderer::render_exposure`): a camera that does
//! not move during the exposure gives exactly the unblurred bytes, and the blur of a sharp edge
//! under a known pure rotation spreads over the closed-form image motion `f · ω · t_exp`;
//! `pixel_motion` and `interpolate_pose` against their closed forms.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use image::GrayImage;
use msckf::sim::{
    RenderConfig, Scene, StereoRenderer, SurfaceClass, Texture, TextureSet, interpolate_pose,
    zed_vga_cameras,
};
use msckf::{CameraModel, Intrinsics, PinholeCamera, RadialTangential, SimulationError};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
use std::sync::Arc;

/// A camera at `p` looking along the world heading `yaw` (camera z forward, x right, y down;
/// world z up).
fn camera_pose(p: Vector3<f64>, yaw: f64) -> Isometry3<f64> {
    let base = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    let r = Rotation3::from_euler_angles(0.0, 0.0, yaw) * Rotation3::from_matrix_unchecked(base);
    Isometry3::from_parts(
        Translation3::from(p),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

const F: f64 = 300.0;
const W: u32 = 320;
const H: u32 = 240;

fn pinhole() -> PinholeCamera<RadialTangential> {
    PinholeCamera::new(
        Intrinsics::new(F, F, 160.0, 120.0).unwrap(),
        RadialTangential::new(0.0, 0.0, 0.0, 0.0).unwrap(),
        W,
        H,
    )
    .unwrap()
}

/// A wall 5 m ahead of the origin (plane x = 5) whose texture is dark (40) for y > 0 and
/// bright (210) for y < 0: one vertical edge at y = 0 in view (the texture's other edges,
/// at y = ±4 m, are outside the image); the floor far below.
fn edge_scene() -> Scene {
    let n = 1024;
    let img = GrayImage::from_fn(n, n, |x, _| image::Luma([if x < n / 2 { 40 } else { 210 }]));
    let mut textures = TextureSet::checkerboard(1.0).unwrap();
    textures.set(
        SurfaceClass::Wall,
        Texture::from_image(&img, 8.0 / f64::from(n)).unwrap(),
    );
    let mut scene = Scene::new(-20.0, None).unwrap();
    // s runs from y = 4 to y = −4 (to the right in the image), t upwards.
    scene
        .add_quad(
            Vector3::new(5.0, 4.0, -5.0),
            Vector3::new(0.0, -8.0, 0.0),
            Vector3::new(0.0, 0.0, 12.0),
            SurfaceClass::Wall,
        )
        .unwrap();
    scene.set_textures(Arc::new(textures));
    scene
}

/// The sub-pixel column where the middle row's normalised profile first crosses `level`.
fn crossing(profile: &[f64], level: f64) -> f64 {
    for u in 1..profile.len() {
        let (a, b) = (profile[u - 1], profile[u]);
        if a < level && b >= level {
            return (u - 1) as f64 + (level - a) / (b - a);
        }
    }
    panic!("the profile never crosses {level}");
}

#[test]
fn a_static_camera_gives_the_unblurred_bytes() {
    let (cam0, cam1, t10) = zed_vga_cameras().unwrap();
    let mut scene = Scene::new(0.0, Some(3.0)).unwrap();
    scene
        .add_wall(Vector2::new(4.0, -10.0), Vector2::new(4.0, 10.0), 0.0, 3.0)
        .unwrap();
    scene
        .add_box(
            Vector2::new(3.0, 0.8),
            Vector2::new(0.3, 0.4),
            0.3,
            0.0,
            1.0,
        )
        .unwrap();
    scene.set_textures(Arc::new(TextureSet::car_park(4)));
    // Noise, gain, offset and vignetting on: every stage of the shading is compared.
    let config = RenderConfig {
        noise_sigma: 2.0,
        gain: 1.1,
        offset: 3.0,
        vignetting: 0.2,
        seed: 5,
        ..RenderConfig::default()
    };
    let mut renderer = StereoRenderer::new(cam0, cam1, t10, config).unwrap();
    let pose = camera_pose(Vector3::new(0.0, 0.2, 1.3), 0.1);
    let (mut a0, mut a1) = renderer.new_images();
    renderer.render(&scene, &pose, 7, &mut a0, &mut a1).unwrap();
    for n in [1, 2, 7, 16] {
        let (mut b0, mut b1) = renderer.new_images();
        renderer
            .render_exposure(&scene, &vec![pose; n], 7, &mut b0, &mut b1)
            .unwrap();
        assert!(
            a0 == b0 && a1 == b1,
            "{n} equal sub-frames differ from render"
        );
    }
    // The noise is the frame's, added once: another frame index differs.
    let (mut b0, mut b1) = renderer.new_images();
    renderer
        .render_exposure(&scene, &[pose; 4], 8, &mut b0, &mut b1)
        .unwrap();
    assert_ne!(a0, b0);
    // A moving camera blurs: the image differs from the sharp one.
    let moved = camera_pose(Vector3::new(0.0, 0.2, 1.3), 0.13);
    let poses: Vec<_> = (0..8)
        .map(|i| interpolate_pose(&pose, &moved, f64::from(i) / 7.0))
        .collect();
    renderer
        .render_exposure(&scene, &poses, 7, &mut b0, &mut b1)
        .unwrap();
    assert_ne!(a0, b0);
}

#[test]
fn blur_of_an_edge_under_a_pure_rotation_spans_f_omega_t() {
    let cam = pinhole();
    let config = RenderConfig {
        noise_sigma: 0.0,
        vignetting: 0.0,
        ..RenderConfig::default()
    };
    let mut renderer =
        StereoRenderer::new(cam, cam, Isometry3::translation(-0.1, 0.0, 0.0), config).unwrap();
    let scene = edge_scene();
    let centre = Vector3::new(0.0, 0.0, 1.0);
    let profile = |img: &GrayImage| -> Vec<f64> {
        (0..W)
            .map(|u| (f64::from(img.get_pixel(u, H / 2).0[0]) - 40.0) / 170.0)
            .collect()
    };
    // The sharp edge: at the projection of the world edge, about a pixel wide.
    let (mut sharp, mut right) = renderer.new_images();
    renderer
        .render(&scene, &camera_pose(centre, 0.0), 0, &mut sharp, &mut right)
        .unwrap();
    let p = profile(&sharp);
    let edge_u = {
        let q = camera_pose(centre, 0.0).inverse() * nalgebra::Point3::new(5.0, 0.0, 1.0);
        cam.project(&q.coords).unwrap().x
    };
    let sharp_width = (crossing(&p, 0.9) - crossing(&p, 0.1)) / 0.8;
    eprintln!(
        "sharp edge: 50 % at {:.3} px (projection {edge_u:.3}), 10-90 % width / 0.8 = {sharp_width:.3} px",
        crossing(&p, 0.5)
    );
    assert!((crossing(&p, 0.5) - edge_u).abs() < 0.3);
    assert!(sharp_width <= 2.5, "sharp edge {sharp_width} px");

    // ω = 3 rad/s about the camera's vertical axis for a 20 ms exposure: 0.06 rad, f·ω·t = 18 px.
    for (omega, t_exp) in [(3.0, 0.02), (1.0, 0.015)] {
        let theta: f64 = omega * t_exp;
        let n = 48;
        let poses: Vec<_> = (0..n)
            .map(|i| camera_pose(centre, theta * ((f64::from(i) + 0.5) / f64::from(n) - 0.5)))
            .collect();
        let (mut blurred, mut right) = renderer.new_images();
        renderer
            .render_exposure(&scene, &poses, 0, &mut blurred, &mut right)
            .unwrap();
        let p = profile(&blurred);
        let width = (crossing(&p, 0.9) - crossing(&p, 0.1)) / 0.8;
        let expected = F * omega * t_exp;
        eprintln!(
            "ω {omega} rad/s, {:.0} ms: blur {width:.3} px (10-90 % / 0.8), f·ω·t = {expected:.3} px, 50 % at {:.3} px",
            t_exp * 1e3,
            crossing(&p, 0.5)
        );
        assert!(
            (width - expected).abs() < 1.0,
            "blur {width} px vs {expected} px"
        );
        // A symmetric exposure keeps the edge's middle where the mid-exposure pose sees it.
        assert!((crossing(&p, 0.5) - edge_u).abs() < 0.5);
        // The blur is a linear ramp: the 25 % and 75 % crossings are a quarter in from its ends.
        let quarter = crossing(&p, 0.75) - crossing(&p, 0.25);
        assert!(
            (quarter - 0.5 * expected).abs() < 0.75,
            "25-75 % {quarter} px"
        );
    }
}

#[test]
fn pixel_motion_matches_the_closed_forms() {
    let cam = pinhole();
    let renderer = StereoRenderer::new(
        cam,
        cam,
        Isometry3::translation(-0.1, 0.0, 0.0),
        RenderConfig::default(),
    )
    .unwrap();
    let a = camera_pose(Vector3::new(1.0, 2.0, 1.0), 0.3);
    // A sideways translation (camera x) of 0.1 m at 2 m depth: f·0.1/2 = 15 px everywhere.
    let b = a * Isometry3::translation(0.1, 0.0, 0.0);
    let m = renderer.pixel_motion(&a, &b, 2.0).unwrap();
    assert!((m - 15.0).abs() < 1e-9, "{m}");
    // A rotation by θ about the camera's y axis: f·θ at the centre, more towards the sides
    // (f·(tan(α + θ) − tan α) at the image's edge α = atan(160 / f)).
    let theta: f64 = 0.02;
    let c = a * Isometry3::rotation(Vector3::new(0.0, theta, 0.0));
    let m = renderer.pixel_motion(&a, &c, 1.0).unwrap();
    let alpha = (160.0 / F).atan();
    let edge = F * ((alpha + theta).tan() - alpha.tan());
    assert!(
        m >= F * theta && m <= edge * 1.05 + 0.5,
        "{m} vs {} .. {edge}",
        F * theta
    );
    // No motion, no blur; bad input named.
    assert_eq!(renderer.pixel_motion(&a, &a, 1.0).unwrap(), 0.0);
    assert!(matches!(
        renderer.pixel_motion(&a, &b, 0.0),
        Err(SimulationError::InvalidParameter { name: "depth", .. })
    ));
    assert!(matches!(
        renderer.pixel_motion(&a, &b, f64::NAN),
        Err(SimulationError::NonFinite { .. })
    ));
}

#[test]
fn interpolate_pose_is_linear_in_translation_and_angle() {
    let a = camera_pose(Vector3::new(1.0, -2.0, 0.5), 0.4);
    let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
    let step = Isometry3::from_parts(
        Translation3::new(0.4, 0.2, -0.6),
        UnitQuaternion::from_scaled_axis(axis * 0.9),
    );
    let b = a * step;
    let at = |s: f64| interpolate_pose(&a, &b, s);
    assert!((at(0.0).to_homogeneous() - a.to_homogeneous()).abs().max() < 1e-12);
    assert!((at(1.0).to_homogeneous() - b.to_homogeneous()).abs().max() < 1e-12);
    for s in [0.25, 0.5, 0.8] {
        let p = at(s);
        let t = a.translation.vector + (b.translation.vector - a.translation.vector) * s;
        assert!((p.translation.vector - t).norm() < 1e-12);
        // a⁻¹ p is the rotation by s·0.9 about the same axis.
        let rel = a.rotation.inverse() * p.rotation;
        assert!((rel.scaled_axis() - axis * 0.9 * s).norm() < 1e-12);
    }
    // The same end rotation given by the opposite quaternion: still the short way round.
    let flipped = Isometry3::from_parts(
        b.translation,
        UnitQuaternion::new_unchecked(-b.rotation.into_inner()),
    );
    let p = interpolate_pose(&a, &flipped, 0.5);
    assert!(p.rotation.angle_to(&at(0.5).rotation) < 1e-12);
}

#[test]
fn render_exposure_rejects_bad_input() {
    let cam = pinhole();
    let mut renderer = StereoRenderer::new(
        cam,
        cam,
        Isometry3::translation(-0.1, 0.0, 0.0),
        RenderConfig::default(),
    )
    .unwrap();
    let scene = edge_scene();
    let (mut l, mut r) = renderer.new_images();
    assert!(matches!(
        renderer.render_exposure(&scene, &[], 0, &mut l, &mut r),
        Err(SimulationError::InvalidParameter { .. })
    ));
    let good = camera_pose(Vector3::new(0.0, 0.0, 1.0), 0.0);
    let mut bad = good;
    bad.translation.vector.x = f64::NAN;
    assert!(matches!(
        renderer.render_exposure(&scene, &[good, bad], 0, &mut l, &mut r),
        Err(SimulationError::NonFinite { .. })
    ));
    let mut small = GrayImage::new(10, 10);
    assert!(matches!(
        renderer.render_exposure(&scene, &[good, good], 0, &mut small, &mut r),
        Err(SimulationError::ImageSize { .. })
    ));
}
