//! The scene (ray casts against brute force, the corridor builder's clearance around random
//! paths), the streaming stereo observer (visibility and occlusion against brute force, seeds,
//! feature-id semantics, errors) and the batch simulator's gravity.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use msckf::sim::{
    BSplineTrajectory, CorridorConfig, Gaussian, ObserverConfig, Scene, Simulation,
    SimulationConfig, StereoObserver, Surface, SurfaceClass, VISIBILITY_TOLERANCE, euroc_cameras,
    zed_vga_cameras,
};
use msckf::{CameraModel, MsckfConfig, SimulationError};
use nalgebra::{
    Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3,
};
use proptest::prelude::*;
use std::collections::{HashMap, HashSet};

fn camera_pose(p: Vector3<f64>, yaw: f64, pitch: f64) -> Isometry3<f64> {
    let base = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    let r = Rotation3::from_euler_angles(0.0, 0.0, yaw)
        * Rotation3::from_euler_angles(0.0, pitch, 0.0)
        * Rotation3::from_matrix_unchecked(base);
    Isometry3::from_parts(
        Translation3::from(p),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// A 60 m course: straight, a tight left turn (1.5 m radius), straight again.
fn course() -> Vec<Vector2<f64>> {
    let mut path = Vec::new();
    for k in 0..=100 {
        path.push(Vector2::new(-5.0 + 0.25 * k as f64, 0.0));
    }
    for k in 1..=30 {
        let a = std::f64::consts::PI * k as f64 / 30.0;
        path.push(Vector2::new(20.0 + 1.5 * a.sin(), 1.5 * (1.0 - a.cos())));
    }
    for k in 1..=100 {
        path.push(Vector2::new(20.0 - 0.25 * k as f64, 3.0));
    }
    path
}

/// Nearest hit over every surface, by brute force.
fn brute_cast(scene: &Scene, o: &Vector3<f64>, d: &Vector3<f64>, max: f64) -> Option<(f64, usize)> {
    scene
        .surfaces()
        .iter()
        .enumerate()
        .filter_map(|(i, s)| s.intersect(o, d).map(|t| (t, i)))
        .filter(|(t, _)| *t < max)
        .min_by(|a, b| a.0.total_cmp(&b.0))
}

#[test]
fn raycasts_match_brute_force() {
    let scene = Scene::around_path(&course(), &CorridorConfig::default(), 5).unwrap();
    assert!(scene.surfaces().len() > 150);
    let mut g = Gaussian::new(3);
    let mut hits = 0;
    for _ in 0..3000 {
        let o = Vector3::new(
            -10.0 + 40.0 * g.uniform(),
            -12.0 + 27.0 * g.uniform(),
            0.1 + 2.6 * g.uniform(),
        );
        let d = Vector3::new(g.normal(), g.normal(), 0.3 * g.normal()).normalize();
        let fast = scene.raycast(&o, &d);
        let slow = brute_cast(&scene, &o, &d, f64::INFINITY);
        match (fast, slow) {
            (Some(h), Some((t, i))) => {
                hits += 1;
                // The same intersection, up to the renormalisation of the direction.
                assert!((h.distance - t).abs() <= 1e-12 * t.max(1.0));
                assert!(
                    h.surface == i
                        || (brute_cast(&scene, &o, &d, f64::INFINITY).unwrap().0 - h.distance)
                            .abs()
                            < 1e-9
                );
                assert!((h.point - (o + d * t)).norm() < 1e-9);
                assert_eq!(h.class, scene.surfaces()[h.surface].class);
            }
            (None, None) => {}
            (a, b) => panic!("grid {a:?} vs brute force {b:?} for ray {o:?} {d:?}"),
        }
    }
    assert!(hits > 2500);
    // Visibility agrees with the brute-force segment test.
    for _ in 0..2000 {
        let a = Vector3::new(
            -5.0 + 30.0 * g.uniform(),
            -10.0 + 23.0 * g.uniform(),
            0.1 + 2.6 * g.uniform(),
        );
        let b = Vector3::new(
            -5.0 + 30.0 * g.uniform(),
            -10.0 + 23.0 * g.uniform(),
            0.1 + 2.6 * g.uniform(),
        );
        let dist = (b - a).norm();
        let slow = brute_cast(&scene, &a, &((b - a) / dist), dist - VISIBILITY_TOLERANCE).is_none();
        assert_eq!(scene.is_visible(&a, &b), slow);
    }
    // Degenerate rays.
    assert!(
        scene
            .raycast(&Vector3::zeros(), &Vector3::zeros())
            .is_none()
    );
    assert!(
        scene
            .raycast(&Vector3::repeat(f64::NAN), &Vector3::x())
            .is_none()
    );
    assert!(!scene.is_visible(&Vector3::repeat(f64::NAN), &Vector3::x()));
}

/// Distance between two 2-D segments (brute force, sampled endpoints and crossings).
fn seg_dist(a: Vector2<f64>, b: Vector2<f64>, c: Vector2<f64>, d: Vector2<f64>) -> f64 {
    let pt = |p: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>| {
        let ab = b - a;
        let h = if ab.norm_squared() > 0.0 {
            ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (p - (a + ab * h)).norm()
    };
    let cr = |u: Vector2<f64>, v: Vector2<f64>| u.x * v.y - u.y * v.x;
    let (r, s) = (b - a, d - c);
    let den = cr(r, s);
    if den != 0.0 {
        let t = cr(c - a, s) / den;
        let u = cr(c - a, r) / den;
        if (0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u) {
            return 0.0;
        }
    }
    pt(a, c, d)
        .min(pt(b, c, d))
        .min(pt(c, a, b))
        .min(pt(d, a, b))
}

/// Plan distance from a surface to the path.
fn surface_to_path(s: &Surface, path: &[Vector2<f64>]) -> f64 {
    let corners = s.corners().unwrap().map(|c| c.xy());
    let mut d = f64::INFINITY;
    for w in path.windows(2) {
        for k in 0..4 {
            d = d.min(seg_dist(corners[k], corners[(k + 1) % 4], w[0], w[1]));
        }
    }
    // A horizontal rectangle containing a path point.
    if s.normal.z.abs() > 0.5 {
        let inside = |p: &Vector2<f64>| {
            let q = Vector3::new(p.x, p.y, s.origin.z) - s.origin;
            let (u, v) = (q.dot(&s.axis_u), q.dot(&s.axis_v));
            u >= 0.0 && v >= 0.0 && u <= s.size.x && v <= s.size.y
        };
        if path.iter().any(inside) {
            d = 0.0;
        }
    }
    d
}

/// A random course: segments straight or turning (radius down to 1.5 m), sampled every 0.25 m,
/// often looping back or crossing itself.
fn random_course(steps: &[(f64, f64, f64)]) -> Vec<Vector2<f64>> {
    let mut p = Vector2::zeros();
    let mut heading: f64 = 0.0;
    let mut path = vec![p];
    for &(kind, length, radius) in steps {
        let n = (length / 0.25).ceil().max(1.0) as usize;
        // kind < 0.35: straight; otherwise an arc of `radius`, left or right.
        let curvature = if kind < 0.35 {
            0.0
        } else if kind < 0.68 {
            1.0 / radius
        } else {
            -1.0 / radius
        };
        for _ in 0..n {
            let ds = length / n as f64;
            heading += curvature * ds;
            p += Vector2::new(heading.cos(), heading.sin()) * ds;
            path.push(p);
        }
    }
    path
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    /// Nothing within the clearances of the path, and the path is free at car height, for
    /// courses with tight turns, loops and crossings.
    #[test]
    fn nothing_is_placed_within_the_clearance(
        steps in prop::collection::vec((0.0f64..1.0, 2.0f64..14.0, 1.5f64..6.0), 2..8),
        seed in 0u64..1000,
    ) {
        let path = random_course(&steps);
        let cfg = CorridorConfig::default();
        let scene = Scene::around_path(&path, &cfg, seed).unwrap();
        for s in scene.surfaces().iter().filter(|s| s.is_bounded()) {
            let d = surface_to_path(s, &path);
            let need = if s.class == SurfaceClass::Wall { cfg.wall_clearance } else { cfg.obstacle_clearance };
            prop_assert!(d >= need - 1e-9, "{:?} at {} m from the path (needs {})", s.class, d, need);
        }
        for w in path.windows(2) {
            let d = w[1] - w[0];
            for z in [0.3, 1.0, 1.5] {
                let o = Vector3::new(w[0].x, w[0].y, z);
                let hit = scene.raycast_within(&o, &Vector3::new(d.x, d.y, 0.0), d.norm());
                prop_assert!(hit.is_none(), "path occluded at {:?}: {:?}", o, hit);
            }
        }
    }
}

#[test]
fn corridor_has_walls_pillars_boxes_and_markings() {
    let path = course();
    let scene = Scene::around_path(&path, &CorridorConfig::default(), 2).unwrap();
    let count = |c| scene.surfaces().iter().filter(|s| s.class == c).count();
    eprintln!(
        "corridor: {} surfaces (walls {}, pillars {}, boxes {}, markings {}), {} plan segments",
        scene.surfaces().len(),
        count(SurfaceClass::Wall),
        count(SurfaceClass::Pillar),
        count(SurfaceClass::Box),
        count(SurfaceClass::Marking),
        scene.footprints().len()
    );
    for c in [
        SurfaceClass::Wall,
        SurfaceClass::Pillar,
        SurfaceClass::Box,
        SurfaceClass::Marking,
    ] {
        assert!(count(c) > 5, "{c:?}");
    }
    assert_eq!(scene.floor_z(), 0.0);
    assert_eq!(scene.ceiling_z(), Some(2.8));
    // Errors.
    assert!(matches!(
        Scene::around_path(&[Vector2::zeros()], &CorridorConfig::default(), 0),
        Err(SimulationError::DegenerateGeometry { .. })
    ));
    assert!(matches!(
        Scene::around_path(
            &[Vector2::zeros(), Vector2::new(f64::NAN, 1.0)],
            &CorridorConfig::default(),
            0
        ),
        Err(SimulationError::NonFinite { .. })
    ));
    let bad = CorridorConfig {
        bay_occupancy: 2.0,
        ..CorridorConfig::default()
    };
    assert!(Scene::around_path(&path, &bad, 0).is_err());
    let mut s = Scene::new(0.0, None).unwrap();
    assert!(matches!(
        s.add_wall(Vector2::zeros(), Vector2::zeros(), 0.0, 1.0),
        Err(SimulationError::DegenerateGeometry { .. })
    ));
    assert!(
        s.add_box(
            Vector2::zeros(),
            Vector2::new(1.0, f64::INFINITY),
            0.0,
            0.0,
            1.0
        )
        .is_err()
    );
    assert!(
        s.add_quad(
            Vector3::zeros(),
            Vector3::x(),
            Vector3::new(1.0, 1.0, 0.0),
            SurfaceClass::Wall
        )
        .is_err()
    );
    assert!(Scene::new(0.0, Some(-1.0)).is_err());
    // Coordinates far beyond any car park (1e7 m) are rejected rather than building huge grids.
    assert!(matches!(
        s.add_wall(Vector2::new(1e9, 0.0), Vector2::new(1e9, 5.0), 0.0, 1.0),
        Err(SimulationError::DegenerateGeometry { .. })
    ));
    assert!(
        Scene::around_path(
            &[Vector2::zeros(), Vector2::new(1e300, 0.0)],
            &CorridorConfig::default(),
            0
        )
        .is_err()
    );
    // Landmarks lie on surfaces.
    let lm = scene.sample_landmarks(0.5, 3).unwrap();
    assert!(lm.len() > 500);
    for p in lm.iter().take(2000) {
        let d = scene
            .surfaces()
            .iter()
            .map(|s| s.distance_to(p))
            .fold(f64::INFINITY, f64::min);
        assert!(d < 1e-9, "landmark {p:?} {d} m off every surface");
    }
    assert_eq!(lm, scene.sample_landmarks(0.5, 3).unwrap());
    assert!(scene.sample_landmarks(-1.0, 0).is_err());
}

type Cams = (
    msckf::PinholeCamera<msckf::RadialTangential>,
    msckf::PinholeCamera<msckf::RadialTangential>,
    Isometry3<f64>,
);

/// Landmarks visible in both cameras from `pose`, by brute force: depth, projection inside
/// both images, and no surface between the landmark and either camera centre.
fn brute_visible(
    cams: &Cams,
    scene: &Scene,
    lm: &[Vector3<f64>],
    pose: &Isometry3<f64>,
    cfg: &ObserverConfig,
) -> HashSet<usize> {
    let (c0, c1, t10) = cams;
    let t_c0_w = pose.inverse();
    let centres = [
        pose.translation.vector,
        (pose * t10.inverse()).translation.vector,
    ];
    let mut out = HashSet::new();
    for (i, p) in lm.iter().enumerate() {
        let p0 = t_c0_w * Point3::from(*p);
        let p1 = t10 * p0;
        if !(p0.z > cfg.min_depth && p0.z < cfg.max_depth && p1.z > cfg.min_depth) {
            continue;
        }
        let (Ok(a), Ok(b)) = (c0.project(&p0.coords), c1.project(&p1.coords)) else {
            continue;
        };
        if !(c0.contains(&a) && c1.contains(&b)) {
            continue;
        }
        let hidden = centres.iter().any(|c| {
            let d = p - c;
            let dist = d.norm();
            brute_cast(scene, c, &(d / dist), dist - VISIBILITY_TOLERANCE).is_some()
        });
        if !hidden {
            out.insert(i);
        }
    }
    out
}

#[test]
fn observed_landmarks_are_the_visible_ones() {
    let cams = zed_vga_cameras().unwrap();
    let (c0, c1, t10) = cams;
    let scene = Scene::around_path(&course(), &CorridorConfig::default(), 8).unwrap();
    let lm = scene.sample_landmarks(1.0, 4).unwrap();
    let cfg = ObserverConfig {
        pixel_sigma: 0.0,
        max_features_per_frame: usize::MAX,
        max_track_length: usize::MAX,
        track_loss_probability: 0.0,
        ..ObserverConfig::default()
    };
    let mut obs = StereoObserver::new(c0, c1, t10, lm.clone(), cfg).unwrap();
    let poses = [
        camera_pose(Vector3::new(0.0, 0.0, 1.2), 0.0, 0.0),
        camera_pose(Vector3::new(8.0, 0.3, 1.1), 0.4, 0.05),
        camera_pose(Vector3::new(19.0, 0.5, 1.3), 1.2, -0.05),
        camera_pose(Vector3::new(21.0, 2.5, 1.2), 2.8, 0.0),
        camera_pose(Vector3::new(12.0, 3.0, 1.0), -3.0, 0.1),
    ];
    for (k, pose) in poses.iter().enumerate() {
        let frame = obs.observe(pose, k as f64, Some(&scene)).unwrap();
        let got: HashSet<usize> = frame
            .observations
            .iter()
            .map(|o| obs.landmark_of_feature(o.id).unwrap())
            .collect();
        let want = brute_visible(&cams, &scene, &lm, pose, &cfg);
        eprintln!("pose {k}: {} visible landmarks", want.len());
        assert!(want.len() > 100);
        assert_eq!(got, want);
        // Noise-free observations are the landmarks' normalised coordinates.
        let t_c0_w = pose.inverse();
        for o in &frame.observations {
            let p0 = t_c0_w * Point3::from(lm[obs.landmark_of_feature(o.id).unwrap()]);
            let p1 = t10 * p0;
            assert!((o.u0 - p0.x / p0.z).abs() < 1e-9 && (o.v0 - p0.y / p0.z).abs() < 1e-9);
            assert!((o.u1 - p1.x / p1.z).abs() < 1e-9 && (o.v1 - p1.y / p1.z).abs() < 1e-9);
        }
    }
    // Without occluders: everything in view, hidden or not.
    let mut open = StereoObserver::new(c0, c1, t10, lm.clone(), cfg).unwrap();
    let all = open
        .observe(&poses[0], 0.0, None)
        .unwrap()
        .observations
        .len();
    let mut closed = StereoObserver::new(c0, c1, t10, lm, cfg).unwrap();
    let seen = closed
        .observe(&poses[0], 0.0, Some(&scene))
        .unwrap()
        .observations
        .len();
    assert!(all > seen);
}

/// A slow drive down the course's first straight.
fn drive(k: usize) -> (f64, Isometry3<f64>) {
    let t = k as f64 * 0.05;
    (
        t,
        camera_pose(
            Vector3::new(-2.0 + 0.8 * t, 0.2 * (0.5 * t).sin(), 1.2),
            0.1 * t.sin(),
            0.0,
        ),
    )
}

#[test]
fn seeds_ids_and_tracks() {
    let (c0, c1, t10) = zed_vga_cameras().unwrap();
    let scene = Scene::around_path(&course(), &CorridorConfig::default(), 8).unwrap();
    let lm = scene.sample_landmarks(1.0, 4).unwrap();
    let cfg = ObserverConfig {
        max_features_per_frame: 120,
        max_track_length: 10,
        track_loss_probability: 0.05,
        seed: 3,
        ..ObserverConfig::default()
    };
    let run = |cfg: ObserverConfig| {
        let mut o = StereoObserver::new(c0, c1, t10, lm.clone(), cfg).unwrap();
        let frames: Vec<_> = (0..60)
            .map(|k| {
                let (t, pose) = drive(k);
                o.observe(&pose, t, Some(&scene)).unwrap()
            })
            .collect();
        (frames, o.feature_landmarks().to_vec())
    };
    let (a, la) = run(cfg);
    let (b, lb) = run(cfg);
    assert_eq!(a, b);
    assert_eq!(la, lb);
    let (c, _) = run(ObserverConfig { seed: 4, ..cfg });
    assert_ne!(a, c);

    // Id semantics: landmarks reported in the previous frame come first, each with its
    // previous id (tracks shorter than max_track_length) or a new one (cut or lost); new ids
    // are the next integers in order of appearance.
    let mut age: HashMap<u64, usize> = HashMap::new();
    let mut last: HashMap<usize, u64> = HashMap::new();
    let mut next_new = 0u64;
    let (mut continued, mut renewed) = (0usize, 0usize);
    for f in &a {
        assert!(f.observations.len() <= cfg.max_features_per_frame);
        let mut now = HashMap::new();
        let mut in_new_block = false;
        for o in &f.observations {
            let landmark = la[o.id as usize];
            assert!(
                now.insert(landmark, o.id).is_none(),
                "a landmark twice in a frame"
            );
            match last.get(&landmark) {
                Some(&prev) => {
                    assert!(!in_new_block, "a tracked landmark after a new one");
                    if o.id == prev {
                        *age.get_mut(&o.id).unwrap() += 1;
                        assert!(age[&o.id] <= cfg.max_track_length);
                        continued += 1;
                    } else {
                        renewed += 1;
                    }
                }
                None => in_new_block = true,
            }
            if o.id >= next_new {
                assert_eq!(o.id, next_new);
                next_new += 1;
                age.insert(o.id, 1);
            }
        }
        last = now;
    }
    eprintln!("tracks: {continued} continued, {renewed} cut or lost, {next_new} ids");
    assert!(renewed > 50);
    assert_eq!(next_new as usize, la.len());
    assert!(continued > 3000);
    // Every id's landmark projects where it was observed (1 px noise).
    let t_c0_w = drive(30).1.inverse();
    for o in &a[30].observations {
        let p = t_c0_w * Point3::from(lm[la[o.id as usize]]);
        let px = c0.project(&p.coords).unwrap();
        let seen = c0.normalized_to_pixel(&Vector2::new(o.u0, o.v0));
        assert!((px - seen).norm() < 6.0);
    }
    // Tracks are cut at max_track_length: with no random loss, every landmark in view
    // changes id every 10 frames.
    let steady = ObserverConfig {
        track_loss_probability: 0.0,
        max_features_per_frame: usize::MAX,
        ..cfg
    };
    let mut o = StereoObserver::new(c0, c1, t10, lm.clone(), steady).unwrap();
    let pose = drive(0).1;
    let mut ids = Vec::new();
    let mut followed = None;
    for k in 0..25 {
        let f = o.observe(&pose, k as f64, None).unwrap();
        let l = *followed.get_or_insert(o.landmark_of_feature(f.observations[0].id).unwrap());
        let id = f
            .observations
            .iter()
            .find(|x| o.landmark_of_feature(x.id) == Some(l))
            .unwrap()
            .id;
        ids.push(id);
    }
    assert!(ids[..10].iter().all(|&i| i == ids[0]));
    assert_ne!(ids[10], ids[9]);
    assert!(ids[10..20].iter().all(|&i| i == ids[10]));
    assert_ne!(ids[20], ids[19]);
}

#[test]
fn observer_rejects_bad_input() {
    let (c0, c1, t10) = zed_vga_cameras().unwrap();
    let lm = vec![Vector3::new(5.0, 0.0, 1.0)];
    let mut o = StereoObserver::new(c0, c1, t10, lm.clone(), ObserverConfig::default()).unwrap();
    let pose = camera_pose(Vector3::new(0.0, 0.0, 1.0), 0.0, 0.0);
    assert_eq!(o.observe(&pose, 1.0, None).unwrap().observations.len(), 1);
    assert!(matches!(
        o.observe(&pose, 1.0, None),
        Err(SimulationError::Timestamp { .. })
    ));
    assert!(matches!(
        o.observe(&pose, 0.5, None),
        Err(SimulationError::Timestamp { .. })
    ));
    assert!(matches!(
        o.observe(&pose, f64::NAN, None),
        Err(SimulationError::Timestamp { .. })
    ));
    let nan = Isometry3::from_parts(
        Translation3::new(f64::NAN, 0.0, 0.0),
        UnitQuaternion::identity(),
    );
    assert!(matches!(
        o.observe(&nan, 2.0, None),
        Err(SimulationError::NonFinite { .. })
    ));
    // The failed calls changed nothing: the next frame continues the track.
    assert_eq!(o.observe(&pose, 2.0, None).unwrap().observations[0].id, 0);
    assert!(o.landmark_of_feature(1).is_none());
    assert!(matches!(
        StereoObserver::new(
            c0,
            c1,
            t10,
            vec![Vector3::new(f64::NAN, 0.0, 0.0)],
            ObserverConfig::default()
        ),
        Err(SimulationError::NonFinite { .. })
    ));
    assert!(matches!(
        StereoObserver::new(
            c0,
            c1,
            t10,
            vec![Vector3::new(1e12, 0.0, 0.0)],
            ObserverConfig::default()
        ),
        Err(SimulationError::DegenerateGeometry { .. })
    ));
    for bad in [
        ObserverConfig {
            pixel_sigma: -1.0,
            ..ObserverConfig::default()
        },
        ObserverConfig {
            min_depth: 0.0,
            ..ObserverConfig::default()
        },
        ObserverConfig {
            max_depth: 0.1,
            ..ObserverConfig::default()
        },
        ObserverConfig {
            track_loss_probability: 1.5,
            ..ObserverConfig::default()
        },
        ObserverConfig {
            cell_size: 0.0,
            ..ObserverConfig::default()
        },
    ] {
        assert!(matches!(
            StereoObserver::new(c0, c1, t10, lm.clone(), bad),
            Err(SimulationError::InvalidParameter { .. })
        ));
    }
    // No landmarks at all: empty frames.
    let mut empty =
        StereoObserver::new(c0, c1, t10, Vec::new(), ObserverConfig::default()).unwrap();
    assert!(
        empty
            .observe(&pose, 0.0, None)
            .unwrap()
            .observations
            .is_empty()
    );
}

#[test]
fn batch_simulation_uses_the_configured_gravity() {
    let (c0, c1) = euroc_cameras().unwrap();
    let (t_b_c0, t_c1_c0) = MsckfConfig::euroc_extrinsics();
    let traj = || {
        let mut g = Gaussian::new(5);
        msckf::sim::LoopConfig::default()
            .build(3.0, &mut g)
            .unwrap()
    };
    let run = |gravity: f64, traj: BSplineTrajectory| {
        let cfg = SimulationConfig {
            duration: 2.0,
            gravity,
            ..SimulationConfig::default()
        };
        Simulation::run_with(&cfg, traj, &c0, &c1, t_b_c0, t_c1_c0).unwrap()
    };
    let a = run(9.81, traj());
    let b = run(9.80665, traj());
    assert_eq!(a.frames, b.frames);
    // Same noise draws: the accelerometer readings differ by R_wbᵀ (0, 0, Δg).
    for (sa, (sb, gt)) in a.imu.iter().zip(b.imu.iter().zip(&a.truth)).step_by(37) {
        let expected = gt.orientation.inverse() * Vector3::new(0.0, 0.0, 9.81 - 9.80665);
        assert!((sa.linear_acceleration - sb.linear_acceleration - expected).norm() < 1e-12);
        assert_eq!(sa.angular_velocity, sb.angular_velocity);
    }
    assert_eq!(SimulationConfig::default().gravity, 9.81);
    assert!(
        Simulation::run(&SimulationConfig {
            gravity: f64::NAN,
            ..SimulationConfig::default()
        })
        .is_err()
    );
}
