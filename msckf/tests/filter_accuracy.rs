//! Accuracy in simulation: ATE RMSE after SE(3) (Umeyama) alignment on a 100 m+ trajectory
//! with 1 px stereo noise and EuRoC's real calibration (loaded from its `sensor.yaml` files),
//! at most 0.2 % of the distance travelled.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{config_for, run_filter};
use msckf::load_euroc_camera;
use msckf::sim::{Gaussian, LoopConfig, Simulation, SimulationConfig};

#[test]
fn ate_is_below_0p2_percent_of_distance_on_a_100m_run() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/euroc");
    let cam0 = load_euroc_camera(format!("{dir}/cam0/sensor.yaml")).expect("cam0 calibration");
    let cam1 = load_euroc_camera(format!("{dir}/cam1/sensor.yaml")).expect("cam1 calibration");
    let sc = SimulationConfig {
        seed: 42,
        duration: 60.0,
        camera_rate: 10.0,
        max_features_per_frame: 100,
        landmarks: 1000,
        trajectory: LoopConfig {
            speed: 2.0,
            ..LoopConfig::default()
        },
        ..SimulationConfig::default()
    };
    let traj = sc
        .trajectory
        .build(sc.duration, &mut Gaussian::new(sc.seed))
        .expect("trajectory");
    let t_c1_c0 = cam1.t_body_sensor.inverse() * cam0.t_body_sensor;
    let sim = Simulation::run_with(
        &sc,
        traj,
        &cam0.camera,
        &cam1.camera,
        cam0.t_body_sensor,
        t_c1_c0,
    )
    .expect("simulation");
    let dist = sim.distance_travelled();
    let mut cfg = config_for(&sim, &sc, true);
    cfg.max_clones = 12;
    let run = run_filter(&sim, cfg, sc.seed);
    // SE(3)-aligned ATE with the crate's evaluation module (checked against evo in eval.rs).
    let al = msckf::eval::umeyama(&run.est, &run.truth, false).expect("alignment");
    let ate = al.rmse(&run.est, &run.truth);
    eprintln!(
        "distance {dist:.1} m, ATE RMSE {ate:.4} m = {:.3} % of distance",
        100.0 * ate / dist
    );
    assert!(dist >= 100.0, "trajectory too short: {dist} m");
    assert!(ate <= 0.002 * dist, "ATE {ate} m > 0.2 % of {dist} m");
}
