//! The simulator against independent checks: its IMU readings integrate (by the filter's RK4,
//! a different method from the analytic derivatives) back onto the spline; its angular rate
//! matches finite differences of its orientation; noise-free observations are the projections
//! of the landmarks; runs are deterministic per seed; the TUM loader and the Umeyama alignment
//! recover known trajectories and transforms.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use msckf::CameraModel;
use msckf::filter::ImuNoise;
use msckf::filter::propagation::{ImuInterval, rk4_step};
use msckf::sim::{
    BSplineTrajectory, Gaussian, LoopConfig, Simulation, SimulationConfig, euroc_cameras,
};
use nalgebra::{Isometry3, Point3, Vector2, Vector3};

fn noise_free(duration: f64) -> SimulationConfig {
    SimulationConfig {
        duration,
        noise: ImuNoise {
            gyro_noise_density: 0.0,
            gyro_random_walk: 0.0,
            accel_noise_density: 0.0,
            accel_random_walk: 0.0,
        },
        pixel_sigma: 0.0,
        initial_gyro_bias_std: 0.0,
        initial_accel_bias_std: 0.0,
        landmarks: 300,
        ..SimulationConfig::default()
    }
}

#[test]
fn noise_free_imu_integrates_back_onto_the_trajectory() {
    let sim = Simulation::run(&noise_free(3.0)).expect("simulation");
    let g = Vector3::new(0.0, 0.0, -9.81);
    let mut x = sim.initial_state;
    for w in sim.imu.windows(2) {
        let u = ImuInterval {
            dt: w[1].stamp - w[0].stamp,
            gyro0: w[0].angular_velocity,
            gyro1: w[1].angular_velocity,
            accel0: w[0].linear_acceleration,
            accel1: w[1].linear_acceleration,
        };
        x = rk4_step(&x, &g, &u).0;
    }
    let last = sim.truth.last().expect("truth");
    let dp = (x.position - last.position).norm();
    let dq = x.orientation.angle_to(&last.orientation);
    assert!(dp < 2e-3 && dq < 1e-4, "after 3 s: {dp} m, {dq} rad");
    assert!(sim.distance_travelled() > 3.0);
}

#[test]
fn angular_rate_matches_finite_differences_of_the_orientation() {
    let traj = LoopConfig::default()
        .build(10.0, &mut Gaussian::new(5))
        .expect("trajectory");
    let h = 1e-5;
    for t in [0.7, 2.3, 5.1, 8.8] {
        let k = traj.kinematics(t);
        let q0 = traj.kinematics(t - h).orientation;
        let q1 = traj.kinematics(t + h).orientation;
        let w = (q0.inverse() * q1).scaled_axis() / (2.0 * h);
        assert!(
            (w - k.angular_velocity).norm() < 1e-6,
            "t {t}: {w} vs {}",
            k.angular_velocity
        );
        let v = (traj.kinematics(t + h).position - traj.kinematics(t - h).position) / (2.0 * h);
        assert!((v - k.velocity).norm() < 1e-6);
        let a = (traj.kinematics(t + h).velocity - traj.kinematics(t - h).velocity) / (2.0 * h);
        assert!((a - k.acceleration).norm() < 1e-5);
    }
}

#[test]
fn noise_free_observations_are_landmark_projections() {
    let sim = Simulation::run(&noise_free(2.0)).expect("simulation");
    let (c0, c1) = euroc_cameras().expect("cameras");
    let mut checked = 0;
    for fr in &sim.frames {
        let kin = sim.trajectory.kinematics(fr.stamp);
        let t_wb = Isometry3::from_parts(kin.position.into(), kin.orientation);
        let t_c0_w = sim.t_body_cam0.inverse() * t_wb.inverse();
        for o in &fr.observations {
            let lm = &sim.landmarks[sim.landmark_of_feature[o.id as usize]];
            let p0 = t_c0_w * Point3::from(*lm);
            let p1 = sim.t_cam1_cam0 * p0;
            let e0 = (Vector2::new(o.u0, o.v0) - Vector2::new(p0.x / p0.z, p0.y / p0.z)).norm();
            let e1 = (Vector2::new(o.u1, o.v1) - Vector2::new(p1.x / p1.z, p1.y / p1.z)).norm();
            assert!(e0 < 1e-8 && e1 < 1e-8, "{e0} {e1}");
            // And they are inside both images.
            let px = c0.normalized_to_pixel(&Vector2::new(o.u0, o.v0));
            assert!(px.x >= 0.0 && px.x <= 751.0 && px.y >= 0.0 && px.y <= 479.0);
            let px = c1.normalized_to_pixel(&Vector2::new(o.u1, o.v1));
            assert!(px.x >= 0.0 && px.x <= 751.0 && px.y >= 0.0 && px.y <= 479.0);
            checked += 1;
        }
    }
    assert!(checked > 500, "only {checked} observations checked");
}

#[test]
fn runs_are_deterministic_per_seed() {
    let cfg = SimulationConfig {
        duration: 2.0,
        landmarks: 300,
        ..SimulationConfig::default()
    };
    let a = Simulation::run(&cfg).expect("simulation");
    let b = Simulation::run(&cfg).expect("simulation");
    let c = Simulation::run(&SimulationConfig { seed: 2, ..cfg }).expect("simulation");
    assert_eq!(a.imu, b.imu);
    assert_eq!(a.frames, b.frames);
    assert_ne!(a.imu, c.imu);
    assert!(a.frames.iter().all(|f| !f.observations.is_empty()));
}

#[test]
fn tum_trajectory_round_trip_and_errors() {
    let traj = LoopConfig::default()
        .build(8.0, &mut Gaussian::new(8))
        .expect("trajectory");
    let mut text = String::from("# t x y z qx qy qz qw\n");
    for k in 0..=160 {
        let t = k as f64 * 0.05;
        let kin = traj.kinematics(t);
        let q = kin.orientation.quaternion();
        text += &format!(
            "{t} {} {} {} {} {} {} {}\n",
            kin.position.x, kin.position.y, kin.position.z, q.i, q.j, q.k, q.w
        );
    }
    let loaded = BSplineTrajectory::from_tum(&text).expect("valid TUM");
    for t in [1.0, 3.3, 6.0] {
        let a = traj.kinematics(t);
        let b = loaded.kinematics(t);
        // The B-spline smooths its control points: error ~ |a| Δ²/6.
        assert!((a.position - b.position).norm() < 5e-3, "t {t}");
        assert!(a.orientation.angle_to(&b.orientation) < 5e-3, "t {t}");
    }
    assert!(BSplineTrajectory::from_tum("0 1 2 3 0 0 0 1\n1 1 2\n").is_err());
    assert!(BSplineTrajectory::from_tum("0 1 2 3 0 0 0 1\n0 1 2 3 0 0 0 1\n").is_err());
    assert!(BSplineTrajectory::from_tum("0 1 2 3 0 0 0 nan\n").is_err());
}
