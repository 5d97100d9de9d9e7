//! The YAML configuration loader, and the online extrinsic calibration (21-dimensional IMU
//! error state) recovering a perturbed body–camera transform in simulation.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use msckf::FilterError;
use msckf::filter::{Msckf, MsckfConfig};
use msckf::sim::{Simulation, SimulationConfig};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

#[test]
fn yaml_overrides_defaults_and_rejects_typos_and_bad_values() {
    let text = "%YAML:1.0\n\
        gyro_noise_density: 2.0e-4\n\
        max_clones: 12\n\
        observability_constraint: false\n\
        T_body_cam0:\n  rows: 4\n  cols: 4\n  data: [1, 0, 0, 0.1,  0, 1, 0, 0.2,  0, 0, 1, 0.3,  0, 0, 0, 1]\n\
        triangulation:\n  max_depth: 40\n\
        initial_std: {velocity: 0.2}\n\
        static_init: {automatic: false}\n";
    let cfg = MsckfConfig::from_yaml_str(text).expect("valid YAML");
    let d = MsckfConfig::default();
    assert_eq!(cfg.noise.gyro_noise_density, 2.0e-4);
    assert_eq!(cfg.noise.accel_noise_density, d.noise.accel_noise_density);
    assert_eq!(cfg.max_clones, 12);
    assert!(!cfg.observability_constraint);
    assert_eq!(
        cfg.t_body_cam0.translation.vector,
        Vector3::new(0.1, 0.2, 0.3)
    );
    assert_eq!(cfg.triangulation.max_depth, 40.0);
    assert_eq!(cfg.initial_std.velocity, 0.2);
    assert!(!cfg.static_init.automatic);
    assert_eq!(cfg.t_cam1_cam0, d.t_cam1_cam0);
    assert!(matches!(
        MsckfConfig::from_yaml_str("max_clone: 3"),
        Err(FilterError::Yaml(_))
    ));
    assert!(matches!(
        MsckfConfig::from_yaml_str("max_clones: -3"),
        Err(FilterError::Yaml(_))
    ));
    assert!(matches!(
        MsckfConfig::from_yaml_str("observation_sigma: -1.0"),
        Err(FilterError::InvalidConfig {
            name: "observation_sigma",
            ..
        })
    ));
    // The OC-EKF's first estimates: `.inf` never moves them; a distance must be positive, a
    // gain finite and not negative.
    let never = MsckfConfig::from_yaml_str("relinearize_distance: .inf").unwrap();
    assert_eq!(never.relinearize_distance, f64::INFINITY);
    assert_eq!(d.relinearize_distance, 0.05);
    for (text, name) in [
        ("relinearize_distance: 0", "relinearize_distance"),
        ("relinearize_distance: .nan", "relinearize_distance"),
        ("relinearize_max_gain: -0.1", "relinearize_max_gain"),
        ("relinearize_max_gain: .inf", "relinearize_max_gain"),
    ] {
        assert!(
            matches!(
                MsckfConfig::from_yaml_str(text),
                Err(FilterError::InvalidConfig { name: n, .. }) if n == name
            ),
            "{text}"
        );
    }
    assert!(matches!(
        MsckfConfig::from_yaml_str("T_cam1_cam0: [1, 2, 3]"),
        Err(FilterError::Yaml(_))
    ));
    assert!(matches!(
        MsckfConfig::from_yaml_str("gravity: [1"),
        Err(FilterError::Yaml(_))
    ));
}

#[test]
fn defaults_are_the_euroc_datasheet_densities() {
    let d = MsckfConfig::default();
    assert_eq!(d.noise.gyro_noise_density, 1.6968e-4);
    assert_eq!(d.noise.gyro_random_walk, 1.9393e-5);
    assert_eq!(d.noise.accel_noise_density, 2.0e-3);
    assert_eq!(d.noise.accel_random_walk, 3.0e-3);
    assert_eq!(d.max_clones, 20);
    assert_eq!(d.chi2_probability, 0.95);
    // EuRoC's stereo baseline is 11 cm.
    assert!((d.t_cam1_cam0.translation.vector.norm() - 0.110).abs() < 1e-3);
    assert!(Msckf::new(d).is_ok());
}

#[test]
fn online_extrinsic_calibration_learns_the_rotation_and_stays_consistent() {
    let sc = SimulationConfig {
        seed: 77,
        duration: 20.0,
        camera_rate: 10.0,
        max_features_per_frame: 60,
        landmarks: 600,
        ..SimulationConfig::default()
    };
    let sim = Simulation::run(&sc).expect("simulation");
    let mut cfg = common::config_for(&sim, &sc, true);
    cfg.estimate_extrinsics = true;
    cfg.initial_std.extrinsic_rotation = 0.01;
    cfg.initial_std.extrinsic_translation = 0.02;
    let delta = Isometry3::from_parts(
        Translation3::new(0.015, -0.01, 0.012),
        UnitQuaternion::from_euler_angles(0.006, -0.005, 0.007),
    );
    cfg.t_body_cam0 = delta * sim.t_body_cam0;
    let err = |t: &Isometry3<f64>| {
        let e = t.inverse() * sim.t_body_cam0;
        (e.translation.vector.norm(), e.rotation.angle())
    };
    let (t0, r0) = err(&cfg.t_body_cam0);
    let f = common::drive(&sim, cfg, sim.initial_state, |_, _| {});
    let (t1, r1) = err(&f.body_cam0());
    let p = f.covariance();
    let sd_t = (p[(18, 18)] + p[(19, 19)] + p[(20, 20)]).sqrt();
    let sd_r = (p[(15, 15)] + p[(16, 16)] + p[(17, 17)]).sqrt();
    eprintln!(
        "extrinsic error: {t0:.4} m, {r0:.4} rad → {t1:.4} m (σ {sd_t:.4}), {r1:.4} rad (σ {sd_r:.4})"
    );
    // The rotation is well excited by the loop and is learned; the translation (lever arm)
    // needs richer rotation than this planar loop gives, so it is only required to stay
    // consistent with its own uncertainty.
    assert!(
        r1 < 0.5 * r0 && sd_r < 0.5 * 0.01 * 3f64.sqrt(),
        "{r0} → {r1} rad (σ {sd_r})"
    );
    assert!(t1 < 3.0 * sd_t, "{t0} → {t1} m with σ {sd_t}");
    assert_eq!(f.covariance().nrows(), 21 + 6 * f.clones().len());
    let truth = sim.ground_truth_at(f.stamp()).expect("inside");
    assert!((truth.position - f.position()).norm() < 0.2);
}
