//! The YAML configuration loaders through serde: the committed sample `--config` of the `euroc`
//! runner is the defaults, bad keys and values are refused naming their field path, and (with
//! the `serde` feature) every configuration type round-trips.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use msckf::{BackwardStart, FilterError, FrontEndConfig, MsckfConfig, VioConfig};

const SAMPLE: &str = include_str!("../examples/config/euroc.yaml");

#[test]
fn the_sample_config_is_the_defaults() {
    let cfg = VioConfig::from_yaml_str(SAMPLE).unwrap();
    assert_eq!(cfg, VioConfig::default());
    assert_eq!(cfg.frontend, FrontEndConfig::default());
    assert_eq!(cfg.filter, MsckfConfig::default());
}

#[test]
fn errors_name_the_field_path() {
    let cases = [
        (
            "filter: {triangulation: {max_dept: 40}}",
            "filter.triangulation",
        ),
        ("filter:\n  max_clones: many\n", "filter.max_clones"),
        ("frontend: {window: [15]}", "frontend.window"),
        ("frontend: {fast_threshold: 300}", "frontend.fast_threshold"),
        (
            "filter: {static_init: {automatic: 3}}",
            "filter.static_init.automatic",
        ),
        ("frontend: {}\nbackend: {}", "backend"),
    ];
    for (text, path) in cases {
        let e = VioConfig::from_yaml_str(text).unwrap_err().to_string();
        assert!(e.contains(path), "{text:?}: {e}");
    }
    // The filter's own loader names the path from its top level.
    match MsckfConfig::from_yaml_str("initial_std: {velocity: fast}") {
        Err(FilterError::Yaml(m)) => assert!(m.contains("initial_std.velocity"), "{m}"),
        other => panic!("accepted: {other:?}"),
    }
    match FrontEndConfig::from_yaml_str("%YAML:1.0\ngrid_rows: -1") {
        Err(msckf::FrontEndError::Yaml(m)) => assert!(m.contains("grid_rows"), "{m}"),
        other => panic!("accepted: {other:?}"),
    }
    // Values are still validated after deserialisation.
    assert!(matches!(
        VioConfig::from_yaml_str("filter: {chi2_probability: 1.5}"),
        Err(msckf::Error::Filter(FilterError::InvalidConfig {
            name: "chi2_probability",
            ..
        }))
    ));
}

#[test]
fn front_end_keys_set_every_tracker() {
    let c =
        FrontEndConfig::from_yaml_str("window: 11\nforward_backward: null\nmax_level: 2").unwrap();
    assert_eq!(
        (
            c.klt.window,
            c.stereo_klt.window,
            c.stereo_refine_klt.window
        ),
        (11, 11, 11)
    );
    assert_eq!(
        (c.klt.forward_backward, c.stereo_refine_klt.forward_backward),
        (None, None)
    );
    let levels = |c: &FrontEndConfig| {
        (
            c.klt.max_level,
            c.stereo_klt.max_level,
            c.stereo_refine_klt.max_level,
        )
    };
    // `max_level` sets the temporal and new-stereo trackers; the default seeded stereo
    // tracker searches level 0 only.
    assert_eq!(levels(&c), (2, 2, 0));
    assert_eq!(levels(&FrontEndConfig::default()), (2, 3, 0));
    let one =
        FrontEndConfig::from_yaml_str("max_level: 4\ntemporal_max_level: 1\nrefine_max_level: 2")
            .unwrap();
    assert_eq!(
        levels(&one),
        (1, 4, 2),
        "the specific keys override max_level"
    );
    let stereo = FrontEndConfig::from_yaml_str("stereo_max_level: 5").unwrap();
    assert_eq!(levels(&stereo), (2, 5, 0));
    for key in ["temporal_max_level", "stereo_max_level", "refine_max_level"] {
        let err = FrontEndConfig::from_yaml_str(&format!("{key}: 9"))
            .unwrap_err()
            .to_string();
        assert!(err.contains(key) && err.contains("got 9"), "{err}");
        assert!(FrontEndConfig::from_yaml_str(&format!("{key}: -1")).is_err());
    }
    let off = FrontEndConfig::from_yaml_str("forward_backward: false").unwrap();
    assert_eq!(off.klt.forward_backward, None);
    let px = FrontEndConfig::from_yaml_str("forward_backward: 0.5").unwrap();
    assert_eq!(px.stereo_klt.forward_backward, Some(0.5));
    assert!(FrontEndConfig::from_yaml_str("forward_backward: true").is_err());
    let back =
        FrontEndConfig::from_yaml_str("backward_start: symmetric\nbackward_max_level: 3").unwrap();
    for k in [back.klt, back.stereo_klt, back.stereo_refine_klt] {
        assert_eq!(
            (k.backward_start, k.backward_max_level),
            (BackwardStart::Symmetric, Some(3))
        );
    }
    for bad in [
        "backward_start: both",
        "backward_start: 1",
        "backward_max_level: 9",
        "backward_max_level: -1",
    ] {
        assert!(FrontEndConfig::from_yaml_str(bad).is_err(), "{bad}");
    }
    let caps = FrontEndConfig::from_yaml_str("max_features: 150\nmax_new_per_frame: 20").unwrap();
    assert_eq!((caps.max_features, caps.max_new_per_frame), (150, 20));
    assert!(FrontEndConfig::from_yaml_str("max_features: -3").is_err());
    assert_eq!(
        FrontEndConfig::from_yaml_str("").unwrap(),
        FrontEndConfig::default()
    );
}

/// With the `serde` feature every configuration type serialises and reads back equal (the
/// transforms to 1e-12: they go through a row-major matrix).
#[cfg(feature = "serde")]
#[test]
fn configs_round_trip_through_serde() {
    use msckf::sim::{CorridorConfig, ObserverConfig, RenderConfig, SimulationConfig};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};
    fn round<T: serde::Serialize + serde::de::DeserializeOwned>(v: &T) -> T {
        let text = serde_norway::to_string(v).unwrap();
        serde_norway::from_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"))
    }
    let mount = Isometry3::from_parts(
        Translation3::new(1.1, 0.06, 0.93),
        UnitQuaternion::from_euler_angles(-1.5, 0.1, -1.6),
    );
    let filter = MsckfConfig::ground_vehicle(mount, Isometry3::translation(-0.12, 0.0, 0.0));
    let back = round(&filter);
    assert!(
        (back.t_body_cam0.to_homogeneous() - filter.t_body_cam0.to_homogeneous())
            .abs()
            .max()
            < 1e-12
    );
    assert_eq!(
        MsckfConfig {
            t_body_cam0: filter.t_body_cam0,
            ..back
        },
        filter
    );
    let fe = FrontEndConfig::default();
    assert_eq!(round(&fe), fe);
    let vio = VioConfig::default();
    assert_eq!(round(&vio).frontend, vio.frontend);
    assert_eq!(
        round(&msckf::ZeroVelocityConfig::default()),
        msckf::ZeroVelocityConfig::default()
    );
    assert_eq!(
        round(&SimulationConfig::default()),
        SimulationConfig::default()
    );
    assert_eq!(round(&RenderConfig::default()), RenderConfig::default());
    assert_eq!(round(&ObserverConfig::default()), ObserverConfig::default());
    assert_eq!(round(&CorridorConfig::default()), CorridorConfig::default());
    // `default` and `deny_unknown_fields`: a partial map keeps the defaults, a typo is refused.
    let partial: FrontEndConfig = serde_norway::from_str("fast: {threshold: 25}").unwrap();
    assert_eq!(partial.fast.threshold, 25);
    assert_eq!(partial.klt, fe.klt);
    assert!(serde_norway::from_str::<FrontEndConfig>("fats: {threshold: 25}").is_err());
}
