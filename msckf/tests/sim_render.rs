//! The stereo renderer against the camera models (checkerboard corners land on their
//! projections), its noise and determinism, and msckf's front end on a rendered sequence
//! (stereo-triangulated features reproject onto their tracks).

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use image::GrayImage;
use msckf::sim::{
    CorridorConfig, RenderConfig, Scene, StereoRenderer, SurfaceClass, Texture, TextureSet,
    euroc_cameras, zed_vga_cameras,
};
use msckf::{CameraModel, FrontEnd, FrontEndConfig, GridSelector, SimulationError, StereoRig};
use nalgebra::{
    Isometry3, Matrix2, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3,
};
use std::collections::HashMap;
use std::sync::Arc;

/// A camera at `p` looking along the world heading `yaw` (camera z forward, x right, y down;
/// world z up), pitched down by `pitch` and rolled by `roll`.
fn camera_pose(p: Vector3<f64>, yaw: f64, pitch: f64, roll: f64) -> Isometry3<f64> {
    let base = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    let r = Rotation3::from_euler_angles(0.0, 0.0, yaw)
        * Rotation3::from_euler_angles(0.0, pitch, 0.0)
        * Rotation3::from_euler_angles(roll, 0.0, 0.0)
        * Rotation3::from_matrix_unchecked(base);
    Isometry3::from_parts(
        Translation3::from(p),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

fn quiet() -> RenderConfig {
    RenderConfig {
        noise_sigma: 0.0,
        vignetting: 0.0,
        ..RenderConfig::default()
    }
}

/// Förstner / `cornerSubPix`-style refinement: the point `c` minimising
/// `Σ w (g_qᵀ (q − c))²` over a window of image gradients `g_q`, iterated.
fn refine_corner(img: &GrayImage, guess: Vector2<f64>) -> Option<Vector2<f64>> {
    let (w, h) = img.dimensions();
    let at = |x: i64, y: i64| f64::from(img.get_pixel(x as u32, y as u32).0[0]);
    let mut c = guess;
    for _ in 0..20 {
        let (cx, cy) = (c.x.round() as i64, c.y.round() as i64);
        let r = 5i64;
        if cx - r - 1 < 0 || cy - r - 1 < 0 || cx + r + 1 >= w as i64 || cy + r + 1 >= h as i64 {
            return None;
        }
        let (mut a, mut b) = (Matrix2::zeros(), Vector2::zeros());
        for dy in -r..=r {
            for dx in -r..=r {
                let (x, y) = (cx + dx, cy + dy);
                let g = Vector2::new(
                    0.5 * (at(x + 1, y) - at(x - 1, y)),
                    0.5 * (at(x, y + 1) - at(x, y - 1)),
                );
                let q = Vector2::new(x as f64, y as f64);
                let wgt = (-(q - c).norm_squared() / (2.0 * 3.0 * 3.0)).exp();
                let ggt = g * g.transpose() * wgt;
                a += ggt;
                b += ggt * q;
            }
        }
        let next = a.try_inverse()? * b;
        let step = (next - c).norm();
        c = next;
        if step < 1e-5 {
            break;
        }
    }
    Some(c)
}

#[test]
fn checkerboard_corners_land_on_their_projections() {
    let (cam0, cam1, t10) = zed_vga_cameras().unwrap();
    let square = 0.1;
    // A vertical wall across the view: corner (3, −4, 0), edges along +y and +z.
    let corner = Vector3::new(3.0, -4.0, 0.0);
    let (eu, ev) = (Vector3::new(0.0, 8.0, 0.0), Vector3::new(0.0, 0.0, 3.0));
    let mut scene = Scene::new(-0.5, None).unwrap();
    scene.add_quad(corner, eu, ev, SurfaceClass::Wall).unwrap();
    scene.set_textures(Arc::new(TextureSet::checkerboard(square).unwrap()));
    let mut renderer = StereoRenderer::new(cam0, cam1, t10, quiet()).unwrap();
    let (mut left, mut right) = renderer.new_images();
    let poses = [
        camera_pose(Vector3::new(0.5, 0.0, 1.5), 0.0, 0.0, 0.0),
        camera_pose(Vector3::new(1.0, 0.3, 1.2), 0.25, 0.08, 0.05),
        camera_pose(Vector3::new(0.0, -0.4, 1.6), -0.35, -0.1, -0.08),
        camera_pose(Vector3::new(1.4, 0.1, 1.0), 0.1, 0.15, 0.12),
    ];
    let (mut worst, mut sum, mut count) = (0.0f64, 0.0, 0usize);
    let mut near_border = 0;
    for (k, pose) in poses.iter().enumerate() {
        renderer
            .render(&scene, pose, k as u64, &mut left, &mut right)
            .unwrap();
        let t_c0_w = pose.inverse();
        // Interior corners of the checkerboard: s = i·square, t = j·square.
        for i in 2..79 {
            for j in 2..29 {
                let p = corner
                    + eu.normalize() * (i as f64 * square)
                    + ev.normalize() * (j as f64 * square);
                let p0 = t_c0_w * Point3::from(p);
                let p1 = t10 * p0;
                for (img, cam, pc) in [
                    (&left, &cam0 as &dyn CameraModel, p0.coords),
                    (&right, &cam1 as &dyn CameraModel, p1.coords),
                ] {
                    let Ok(px) = cam.project(&pc) else { continue };
                    // The refinement window (±5 px) must hold this corner's edges only:
                    // skip corners whose neighbours project closer than 13 px.
                    let to_cam = |q: Vector3<f64>| {
                        let q0 = t_c0_w * Point3::from(q);
                        if std::ptr::eq(img, &left) {
                            q0.coords
                        } else {
                            (t10 * q0).coords
                        }
                    };
                    let crowded = [(-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0)]
                        .iter()
                        .any(|(a, b)| {
                            let q =
                                p + eu.normalize() * (a * square) + ev.normalize() * (b * square);
                            cam.project(&to_cam(q))
                                .map_or(true, |n| (n - px).norm() < 13.0)
                        });
                    if crowded {
                        continue;
                    }
                    let (w, h) = cam.resolution();
                    if px.x < 12.0
                        || px.y < 12.0
                        || px.x > w as f64 - 13.0
                        || px.y > h as f64 - 13.0
                    {
                        continue;
                    }
                    let Some(found) = refine_corner(img, px) else {
                        continue;
                    };
                    let e = (found - px).norm();
                    worst = worst.max(e);
                    sum += e;
                    count += 1;
                    if px.x < 60.0 || px.x > w as f64 - 60.0 {
                        near_border += 1;
                    }
                }
            }
        }
    }
    eprintln!(
        "checkerboard corners: {count} (of which {near_border} within 60 px of the left/right border), mean error {:.3} px, max {:.3} px",
        sum / count as f64,
        worst
    );
    assert!(count > 400, "only {count} corners checked");
    assert!(near_border > 40);
    assert!(worst < 0.3, "worst corner error {worst} px");
}

#[test]
fn rendering_is_deterministic_and_noise_has_the_configured_sigma() {
    let (cam0, cam1, t10) = zed_vga_cameras().unwrap();
    // A uniform texture of gray 100 everywhere: the image is gain · 100 + noise.
    let flat = GrayImage::from_pixel(4, 4, image::Luma([100]));
    let mut textures = TextureSet::checkerboard(0.1).unwrap();
    for c in SurfaceClass::ALL {
        textures.set(c, Texture::from_image(&flat, 0.01).unwrap());
    }
    let mut scene = Scene::new(0.0, Some(3.0)).unwrap();
    scene
        .add_wall(Vector2::new(4.0, -10.0), Vector2::new(4.0, 10.0), 0.0, 3.0)
        .unwrap();
    scene.set_textures(Arc::new(textures));
    let config = RenderConfig {
        noise_sigma: 3.0,
        gain: 1.2,
        offset: 5.0,
        vignetting: 0.0,
        seed: 9,
        ..RenderConfig::default()
    };
    let mut renderer = StereoRenderer::new(cam0, cam1, t10, config).unwrap();
    let pose = camera_pose(Vector3::new(0.0, 0.0, 1.4), 0.0, 0.0, 0.0);
    let (mut a0, mut a1) = renderer.new_images();
    let (mut b0, mut b1) = renderer.new_images();
    renderer.render(&scene, &pose, 3, &mut a0, &mut a1).unwrap();
    renderer.render(&scene, &pose, 3, &mut b0, &mut b1).unwrap();
    assert_eq!(a0, b0);
    assert_eq!(a1, b1);
    // A second renderer with the same configuration gives the same bytes.
    let mut other = StereoRenderer::new(cam0, cam1, t10, config).unwrap();
    other.render(&scene, &pose, 3, &mut b0, &mut b1).unwrap();
    assert_eq!(a0, b0);
    // Another frame index: other noise, same mean.
    other.render(&scene, &pose, 4, &mut b0, &mut b1).unwrap();
    assert_ne!(a0, b0);
    let expected = 1.2 * 100.0 + 5.0;
    for img in [&a0, &a1, &b0] {
        let v: Vec<f64> = img.as_raw().iter().map(|&p| f64::from(p)).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let std = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        eprintln!(
            "flat scene: mean {mean:.3} (expected {expected}), std {std:.3} (σ 3 plus rounding)"
        );
        assert!((mean - expected).abs() < 0.05, "mean {mean}");
        // Rounding adds 1/12 gray² of variance.
        let sigma = (3.0f64 * 3.0 + 1.0 / 12.0).sqrt();
        assert!((std - sigma).abs() < 0.05, "std {std} vs {sigma}");
    }
    // Noise of neighbouring pixels is uncorrelated.
    let v: Vec<f64> = a0
        .as_raw()
        .iter()
        .map(|&p| f64::from(p) - expected)
        .collect();
    let lag1: f64 =
        v.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / v.iter().map(|x| x * x).sum::<f64>();
    assert!(lag1.abs() < 0.01, "lag-1 correlation {lag1}");
}

#[test]
fn renderer_rejects_bad_input() {
    let (cam0, cam1, t10) = zed_vga_cameras().unwrap();
    let scene = Scene::new(0.0, Some(2.8)).unwrap();
    let bad = RenderConfig {
        noise_sigma: -1.0,
        ..RenderConfig::default()
    };
    assert!(matches!(
        StereoRenderer::new(cam0, cam1, t10, bad),
        Err(SimulationError::InvalidParameter {
            name: "noise_sigma",
            ..
        })
    ));
    let bad = RenderConfig {
        fog_start: 50.0,
        ..RenderConfig::default()
    };
    assert!(StereoRenderer::new(cam0, cam1, t10, bad).is_err());
    let nan = Isometry3::from_parts(
        Translation3::new(f64::NAN, 0.0, 0.0),
        UnitQuaternion::identity(),
    );
    assert!(matches!(
        StereoRenderer::new(cam0, cam1, nan, RenderConfig::default()),
        Err(SimulationError::NonFinite { .. })
    ));
    let mut r = StereoRenderer::new(cam0, cam1, t10, RenderConfig::default()).unwrap();
    let (mut l, mut rr) = r.new_images();
    let mut small = GrayImage::new(10, 10);
    let pose = camera_pose(Vector3::new(0.0, 0.0, 1.2), 0.0, 0.0, 0.0);
    assert!(matches!(
        r.render(&scene, &pose, 0, &mut small, &mut rr),
        Err(SimulationError::ImageSize { got_width: 10, .. })
    ));
    assert!(matches!(
        r.render(&scene, &nan, 0, &mut l, &mut rr),
        Err(SimulationError::NonFinite { .. })
    ));
    // A scene with nothing but a floor and ceiling renders (fog beyond the planes' range).
    r.render(&scene, &pose, 0, &mut l, &mut rr).unwrap();
    // The EuRoC cameras (752 × 480, stronger distortion) work as well.
    let (e0, e1) = euroc_cameras().unwrap();
    let (_, te) = msckf::MsckfConfig::euroc_extrinsics();
    let mut re = StereoRenderer::new(e0, e1, te, RenderConfig::default()).unwrap();
    let (mut l, mut rr) = re.new_images();
    assert_eq!(l.dimensions(), (752, 480));
    re.render(&scene, &pose, 0, &mut l, &mut rr).unwrap();
}

/// The test's drive: 2 s along the aisle at 1 m/s with a gentle weave, camera 1.2 m high.
fn drive(t: f64) -> Isometry3<f64> {
    let x = 2.0 + t;
    let y = 0.15 * (0.8 * t).sin();
    let yaw = 0.12 * (0.8 * t).cos();
    camera_pose(Vector3::new(x, y, 1.2), yaw, 0.03, 0.0)
}

#[test]
fn front_end_tracks_of_a_rendered_aisle_reproject() {
    let (cam0, cam1, t10) = zed_vga_cameras().unwrap();
    // The course: 40 m straight, then a left turn of 6 m radius.
    let path: Vec<Vector2<f64>> = (0..=70)
        .map(|k| {
            let s = k as f64 - 5.0;
            if s < 35.0 {
                Vector2::new(s, 0.0)
            } else {
                let a = (s - 35.0) / 6.0;
                Vector2::new(35.0 + 6.0 * a.sin(), 6.0 * (1.0 - a.cos()))
            }
        })
        .collect();
    let scene = Scene::around_path(&path, &CorridorConfig::default(), 11).unwrap();
    let mut renderer = StereoRenderer::new(cam0, cam1, t10, RenderConfig::default()).unwrap();
    let rig = StereoRig::new(cam0, cam1, t10).unwrap();
    let mut front = FrontEnd::new(rig.clone(), FrontEndConfig::default()).unwrap();
    let (mut left, mut right) = renderer.new_images();
    let rate = 20.0;
    let frames = 41;
    let mut poses = Vec::new();
    let mut tracked: Vec<HashMap<u64, (f32, f32)>> = Vec::new();
    let mut observed = Vec::new();
    let mut counts = Vec::new();
    for k in 0..frames {
        let t = k as f64 / rate;
        let pose = drive(t);
        renderer
            .render(&scene, &pose, k as u64, &mut left, &mut right)
            .unwrap();
        let r_cur_prev = poses.last().map(|prev: &Isometry3<f64>| {
            (pose.rotation.inverse() * prev.rotation).to_rotation_matrix()
        });
        let frame = front
            .process(t, &left, &right, r_cur_prev.as_ref())
            .unwrap();
        counts.push(frame.observations.len());
        tracked.push(front.features().iter().map(|f| (f.id, f.px0)).collect());
        observed.push(frame);
        poses.push(pose);
    }
    // Triangulate each feature from its stereo observation in frame k, move it with the true
    // poses into frame k + 5, project it and compare with where the front end tracked it.
    let gap = 5;
    let mut errors = Vec::new();
    for k in 0..frames - gap {
        let t_w_k = poses[k];
        let t_later_w = poses[k + gap].inverse();
        for o in &observed[k].observations {
            let Some(&(u, v)) = tracked[k + gap].get(&o.id) else {
                continue;
            };
            let Ok(p) = rig.triangulate(&Vector2::new(o.u0, o.v0), &Vector2::new(o.u1, o.v1))
            else {
                continue;
            };
            let q = t_later_w * (t_w_k * Point3::from(p));
            let Ok(px) = cam0.project(&q.coords) else {
                continue;
            };
            errors.push((px - Vector2::new(f64::from(u), f64::from(v))).norm());
        }
    }
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    let p90 = errors[errors.len() * 9 / 10];
    let mean_count = counts[1..].iter().sum::<usize>() as f64 / (frames - 1) as f64;
    eprintln!(
        "rendered aisle: {} features per frame on average (min {}), {} reprojections over {gap} frames: median {median:.3} px, 90th percentile {p90:.3} px",
        mean_count,
        counts[1..].iter().min().unwrap(),
        errors.len()
    );
    assert!(errors.len() > 1000);
    assert!(median < 0.5, "median {median} px");
    assert!(p90 < 1.5, "90th percentile {p90} px");
    assert!(mean_count >= 120.0, "{mean_count} features per frame");
}

/// After a camera outage the few tracks that survive must not hold the grid's refill to
/// `max_new_per_frame`: a frame keeping fewer than a quarter of the previous frame's features
/// refills at once, a frame that keeps most of them is limited. The outage: frame 1 is seen
/// 8 m further down the aisle (the camera "was away"), except its top-left corner, pasted
/// from frame 0 in both images, where a few tracks survive.
#[test]
fn a_frame_whose_tracking_collapsed_refills_at_once() {
    let (scene, mut renderer, rig) = aisle();
    let limit = 10;
    let config = FrontEndConfig {
        max_new_per_frame: limit,
        ..FrontEndConfig::default()
    };
    let mut front = FrontEnd::new(rig, config).unwrap();
    let render =
        |renderer: &mut StereoRenderer<Zed, Zed>, t: f64, k: u64| render_at(&scene, renderer, t, k);
    let (l0, r0) = render(&mut renderer, 0.0, 0);
    front.process(0.0, &l0, &r0, None).unwrap();
    let first = front.stats();
    assert!(first.after > 100, "{first:?}");
    // Frame 1: 8 s later along the drive, but the top-left 200 × 120 px as in frame 0.
    let (mut l1, mut r1) = render(&mut renderer, 8.0, 1);
    for v in 0..120 {
        for u in 0..200 {
            l1.put_pixel(u, v, *l0.get_pixel(u, v));
            r1.put_pixel(u, v, *r0.get_pixel(u, v));
        }
    }
    let r_10 = (drive(8.0).rotation.inverse() * drive(0.0).rotation).to_rotation_matrix();
    front.process(0.05, &l1, &r1, Some(&r_10)).unwrap();
    let collapsed = front.stats();
    let survivors = collapsed.after - collapsed.added;
    eprintln!("after the jump: {collapsed:?}");
    assert!(
        survivors > 0 && survivors * 4 < collapsed.before,
        "the test needs a few survivors: {collapsed:?}"
    );
    assert!(
        collapsed.added > 5 * limit,
        "refilled by {} only: {collapsed:?}",
        collapsed.added
    );
    // Frame 2, 50 ms on: most tracks survive, the refill is limited again.
    let (l2, r2) = render(&mut renderer, 8.05, 2);
    let r_21 = (drive(8.05).rotation.inverse() * drive(8.0).rotation).to_rotation_matrix();
    front.process(0.1, &l2, &r2, Some(&r_21)).unwrap();
    let normal = front.stats();
    assert!(
        normal.after - normal.added > normal.before / 2,
        "{normal:?}"
    );
    assert!(normal.added <= limit, "{normal:?}");
}

/// The refill offers at most three candidates per free place of a cell (none to a full cell)
/// and per feature below `max_features`, and stops at `max_features`.
#[test]
fn the_refill_offers_three_candidates_per_free_place_and_stops_at_max_features() {
    let (scene, mut renderer, rig) = aisle();
    let (w, h) = rig.cam0.resolution();
    let render =
        |renderer: &mut StereoRenderer<Zed, Zed>, t: f64, k: u64| render_at(&scene, renderer, t, k);
    let frames: Vec<_> = (0..6)
        .map(|k| render(&mut renderer, 0.05 * k as f64, k))
        .collect();
    let rotation = |k: usize| {
        let (a, b) = (drive(0.05 * (k - 1) as f64), drive(0.05 * k as f64));
        (b.rotation.inverse() * a.rotation).to_rotation_matrix()
    };
    let defaults = FrontEndConfig::default();
    let capped_config = FrontEndConfig {
        max_features: 100,
        ..defaults
    };
    let grid = GridSelector::new(w, h, defaults.grid, 1).unwrap();
    let cells = (defaults.grid.rows * defaults.grid.cols) as usize;
    let per_cell = defaults.grid.per_cell as usize;
    for config in [defaults, capped_config] {
        let mut front = FrontEnd::new(rig.clone(), config).unwrap();
        let mut offered = 0;
        for (k, (l, r)) in frames.iter().enumerate() {
            let rot = (k > 0).then(|| rotation(k));
            let before: Vec<u64> = front.features().iter().map(|f| f.id).collect();
            front.process(0.05 * k as f64, l, r, rot.as_ref()).unwrap();
            let stats = front.stats();
            // The survivors per cell, as the refill saw them.
            let mut old = vec![0usize; cells];
            for f in front.features().iter().filter(|f| before.contains(&f.id)) {
                old[grid.cell_of(f.px0.0 as u32, f.px0.1 as u32)] += 1;
            }
            let free: usize = old.iter().map(|&n| per_cell.saturating_sub(n)).sum();
            let survivors: usize = old.iter().sum();
            let below_cap = config.max_features.saturating_sub(survivors);
            assert!(
                stats.candidates <= 3 * free.min(below_cap),
                "frame {k}: {} candidates for {free} free places, {below_cap} below the cap",
                stats.candidates
            );
            assert!(
                front.features().len() <= config.max_features,
                "frame {k}: {stats:?}"
            );
            assert!(stats.added <= stats.candidates, "{stats:?}");
            offered += stats.candidates;
        }
        assert!(offered > 0);
        let n = front.features().len();
        if config.max_features == 100 {
            assert!(n > 80, "capped: {n}");
        } else {
            assert!(n > 130, "uncapped: {n}");
        }
    }
}

/// The ZED rig, its renderer and a 45 m aisle of the corridor scene, for the refill tests.
fn aisle() -> (Scene, StereoRenderer<Zed, Zed>, StereoRig<Zed, Zed>) {
    let (cam0, cam1, t10) = zed_vga_cameras().unwrap();
    let path: Vec<Vector2<f64>> = (0..=40)
        .map(|k| Vector2::new(k as f64 - 5.0, 0.0))
        .collect();
    let scene = Scene::around_path(&path, &CorridorConfig::default(), 5).unwrap();
    let renderer = StereoRenderer::new(cam0, cam1, t10, RenderConfig::default()).unwrap();
    let rig = StereoRig::new(cam0, cam1, t10).unwrap();
    (scene, renderer, rig)
}

/// The ZED camera model.
type Zed = msckf::PinholeCamera<msckf::RadialTangential>;

/// Frame `k` of the test's drive at time `t`, left and right.
fn render_at(
    scene: &Scene,
    renderer: &mut StereoRenderer<Zed, Zed>,
    t: f64,
    k: u64,
) -> (GrayImage, GrayImage) {
    let (mut l, mut r) = renderer.new_images();
    renderer
        .render(scene, &drive(t), k, &mut l, &mut r)
        .unwrap();
    (l, r)
}
