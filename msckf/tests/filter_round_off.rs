//! Numerical robustness of the update: perturbing the observation noise by a few units in the
//! last place (σ·(1 + 10⁻¹⁵)) must not change a run's result beyond round-off. A filter that
//! takes round-off pivots of its rank-deficient normal equations as measurements fails this:
//! those pivots, and the "information" they carry in arbitrary directions (yaw included),
//! change with every rounding, and the estimate jumps by centimetres and tens of milliradians
//! (the defect described in `docs/msckf.md`, OC-EKF). Scenario: the OC test's
//! (`filter_oc_vs_ekf.rs`: 60 s, uncertain initial heading and velocity), on seeds where the
//! defect showed.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{config_for, perturbed_initial};
use msckf::filter::MsckfConfig;
use msckf::sim::{Simulation, SimulationConfig};
use nalgebra::{UnitQuaternion, Vector3};

fn final_estimate(
    sim: &Simulation,
    cfg: MsckfConfig,
    seed: u64,
) -> (Vector3<f64>, UnitQuaternion<f64>, f64) {
    let init = perturbed_initial(sim, &cfg, seed);
    let f = common::drive(sim, cfg, init, |_, _| {});
    (f.position(), f.orientation(), f.imu_covariance()[(2, 2)])
}

#[test]
fn a_few_ulp_of_observation_noise_change_nothing_beyond_round_off() {
    let seeds = [7011u64, 8008, 8018, 8019];
    let results = common::on_two_threads(&seeds, |seed| {
        let sc = SimulationConfig {
            seed,
            duration: 60.0,
            camera_rate: 10.0,
            max_features_per_frame: 50,
            landmarks: 500,
            ..SimulationConfig::default()
        };
        let sim = Simulation::run(&sc).expect("valid simulation");
        let mut cfg = config_for(&sim, &sc, true);
        cfg.initial_std.yaw = 0.1;
        cfg.initial_std.velocity = 0.075;
        let mut nudged = cfg.clone();
        nudged.observation_sigma *= 1.0 + 1e-15;
        let (p0, q0, v0) = final_estimate(&sim, cfg, seed);
        let (p1, q1, v1) = final_estimate(&sim, nudged, seed);
        (
            (p1 - p0).norm(),
            q0.angle_to(&q1),
            (v1.sqrt() - v0.sqrt()).abs() / v0.sqrt(),
        )
    });
    for (seed, (dp, dq, dsigma)) in seeds.iter().zip(&results) {
        eprintln!(
            "seed {seed}: Δposition {dp:.2e} m, Δorientation {dq:.2e} rad, Δσ_yaw {dsigma:.2e}"
        );
    }
    // A pivot that sits at the rank threshold may flip with the perturbation and move the
    // result by up to ~0.2 mm; the defect moved it by 1–28 mm on these seeds.
    assert!(
        results.iter().any(|(dp, _, _)| *dp > 0.0),
        "the perturbation reached the results"
    );
    for (seed, (dp, dq, dsigma)) in seeds.iter().zip(&results) {
        assert!(
            *dp < 1e-3 && *dq < 2.5e-4 && *dsigma < 1e-3,
            "seed {seed}: a change of σ by a few ulp moved the result by {dp:e} m, {dq:e} rad, yaw σ by {dsigma:e}"
        );
    }
}
