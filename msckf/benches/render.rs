//! `msckf::sim`: one rendered stereo pair along a realistic aisle pose of a 200 m car-park
//! course (ZED 672×376, goal ≤ ~6 ms; EuRoC 752×480), with anisotropic and isotropic texture
//! filtering; one streaming-observer frame of 5000 landmarks in the same scene with and without
//! occlusion (goal ≤ ~0.3 ms); and ray casts.

// Benchmark set-up: a failed unwrap is a broken benchmark.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
use criterion::{Criterion, criterion_group, criterion_main};
use msckf::MsckfConfig;
use msckf::sim::{
    CorridorConfig, ObserverConfig, RenderConfig, Scene, StereoObserver, StereoRenderer,
    euroc_cameras, zed_vga_cameras,
};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
use std::hint::black_box;

/// A 200 m course: four 45 m legs joined by U-turns of 6 m radius.
fn course() -> Vec<Vector2<f64>> {
    let mut path = Vec::new();
    let (mut x, mut y, mut dir) = (0.0, 0.0, 1.0f64);
    for leg in 0..4 {
        for k in 0..180 {
            path.push(Vector2::new(x + dir * 0.25 * k as f64, y));
        }
        x += dir * 45.0;
        if leg < 3 {
            for k in 0..38 {
                let a = std::f64::consts::PI * k as f64 / 38.0;
                path.push(Vector2::new(
                    x + dir * 6.0 * a.sin(),
                    y + 6.0 * (1.0 - a.cos()),
                ));
            }
            y += 12.0;
            dir = -dir;
        }
    }
    path
}

/// The camera 1.2 m high, looking along +x (camera z forward, x right, y down), slightly off
/// the aisle's centre line and turned a little.
fn pose(x: f64) -> Isometry3<f64> {
    let base = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    let r = Rotation3::from_euler_angles(0.0, 0.02, 0.05) * Rotation3::from_matrix_unchecked(base);
    Isometry3::from_parts(
        Translation3::new(x, 0.2, 1.2),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

fn bench(c: &mut Criterion) {
    let Ok(scene) = Scene::around_path(&course(), &CorridorConfig::default(), 1) else {
        panic!("scene");
    };
    let _ = scene.textures();
    let Ok((z0, z1, zt)) = zed_vga_cameras() else {
        panic!("ZED cameras");
    };
    let Ok((e0, e1)) = euroc_cameras() else {
        panic!("EuRoC cameras");
    };
    let (_, et) = MsckfConfig::euroc_extrinsics();
    let at = pose(12.0);
    for anisotropic in [true, false] {
        let config = RenderConfig {
            anisotropic,
            ..RenderConfig::default()
        };
        let name = if anisotropic { "aniso" } else { "iso" };
        let Ok(mut zed) = StereoRenderer::new(z0, z1, zt, config) else {
            panic!("ZED renderer");
        };
        let (mut l, mut r) = zed.new_images();
        let mut k = 0u64;
        c.bench_function(&format!("render/zed-672x376/{name}"), |b| {
            b.iter(|| {
                k += 1;
                zed.render(&scene, black_box(&at), k, &mut l, &mut r)
            })
        });
        let Ok(mut euroc) = StereoRenderer::new(e0, e1, et, config) else {
            panic!("EuRoC renderer");
        };
        let (mut l, mut r) = euroc.new_images();
        c.bench_function(&format!("render/euroc-752x480/{name}"), |b| {
            b.iter(|| {
                k += 1;
                euroc.render(&scene, black_box(&at), k, &mut l, &mut r)
            })
        });
    }

    // 5000 landmarks spread over the whole scene.
    let Ok(all) = scene.sample_landmarks(1.0, 2) else {
        panic!("landmarks");
    };
    let step = (all.len() / 5000).max(1);
    let landmarks: Vec<Vector3<f64>> = all.into_iter().step_by(step).take(5000).collect();
    for (name, occluders) in [("occluded", Some(&scene)), ("open", None)] {
        let Ok(mut obs) =
            StereoObserver::new(z0, z1, zt, landmarks.clone(), ObserverConfig::default())
        else {
            panic!("observer");
        };
        let mut k = 0u64;
        c.bench_function(&format!("observer/5000-landmarks/{name}"), |b| {
            b.iter(|| {
                k += 1;
                // Drive along the first leg at 1 m/s, 20 frames per second, and back.
                let x = 5.0 + (k % 600) as f64 * 0.05;
                obs.observe(&pose(x), k as f64 * 0.05, occluders)
                    .map(|f| f.observations.len())
            })
        });
    }

    let o = Vector3::new(12.0, 0.2, 1.2);
    let mut k = 0u32;
    c.bench_function("scene/raycast", |b| {
        b.iter(|| {
            k = k.wrapping_add(1);
            let a = f64::from(k % 360).to_radians();
            scene.raycast(&o, &Vector3::new(a.cos(), a.sin(), -0.1))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
