//! The `serde` feature: configs round-trip through JSON (unbounded sides as `null`), omitted
//! fields take their defaults, unknown fields are errors, and deserialised configs are still
//! validated by their constructors.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nmpc::reference::SpeedLimits;
use nmpc::{
    BicycleState, ControllerOptions, Hessian, IpmSettings, Ocp, OcpConfig, SoftStateBounds,
    SolveMode, SolveOptions, paper_preset,
};

#[test]
fn configs_round_trip_through_json_with_unbounded_sides() {
    let mut config = paper_preset().config().clone();
    config.bounds.u_min[1] = f64::NEG_INFINITY;
    config.bounds.state = Some(SoftStateBounds {
        lower: vec![f64::NEG_INFINITY, -1.0, f64::NEG_INFINITY],
        upper: vec![f64::INFINITY, 1.0, f64::INFINITY],
        l1: vec![0.0, 10.0, 0.0],
        l2: vec![0.0, 1.0, 0.0],
    });
    let text = serde_json::to_string(&config).unwrap();
    assert!(text.contains("\"u_min\":[0.0,null]"), "{text}");
    let back: OcpConfig = serde_json::from_str(&text).unwrap();
    assert_eq!(back, config);
    let limits = SpeedLimits {
        max_acceleration: f64::INFINITY,
        ..SpeedLimits::default()
    };
    let back: SpeedLimits = serde_json::from_str(&serde_json::to_string(&limits).unwrap()).unwrap();
    assert_eq!(back, limits);
    let options = ControllerOptions {
        solve: SolveOptions {
            time_limit: Some(0.05),
            hessian: Hessian::GaussNewton,
            ..SolveOptions::rti()
        },
    };
    let back: ControllerOptions =
        serde_json::from_str(&serde_json::to_string(&options).unwrap()).unwrap();
    assert_eq!(back, options);
}

#[test]
fn omitted_fields_default_and_unknown_fields_are_errors() {
    let o: SolveOptions = serde_json::from_str(r#"{"mode": "real_time_iteration"}"#).unwrap();
    assert_eq!(o.mode, SolveMode::RealTimeIteration);
    assert_eq!(o.max_iter, SolveOptions::default().max_iter);
    let s: IpmSettings = serde_json::from_str(r#"{"max_iter": 7}"#).unwrap();
    assert_eq!(s.tol_mu, IpmSettings::default().tol_mu);
    let e = serde_json::from_str::<SolveOptions>(r#"{"time_limt": 0.1}"#).unwrap_err();
    assert!(e.to_string().contains("time_limt"), "{e}");
    let x: BicycleState = serde_json::from_str(r#"{"x": 1.0, "yaw": 0.5}"#).unwrap();
    assert_eq!(x, BicycleState::new(1.0, 0.0, 0.5));
}

#[test]
fn a_deserialised_config_is_still_validated() {
    let mut v = serde_json::to_value(paper_preset().config()).unwrap();
    v["weights"]["rate"][0] = serde_json::json!(-1.0);
    let config: OcpConfig = serde_json::from_value(v).unwrap();
    let e = Ocp::new(*paper_preset().model(), config).unwrap_err();
    assert!(e.to_string().contains("weights.rate"), "{e}");
}

#[test]
fn a_problem_round_trips_and_is_validated_on_the_way_back() {
    use nmpc::{ActuatedBicycle, Integrator, KinematicBicycle};
    let ocp = paper_preset();
    let text = serde_json::to_string(&ocp).unwrap();
    let back: Ocp<KinematicBicycle> = serde_json::from_str(&text).unwrap();
    assert_eq!(back.model(), ocp.model());
    assert_eq!(back.config(), ocp.config());
    let bad = text.replace("\"wheelbase\":1.0", "\"wheelbase\":-1.0");
    let e = serde_json::from_str::<Ocp<KinematicBicycle>>(&bad).unwrap_err();
    assert!(e.to_string().contains("wheelbase"), "{e}");
    let m: ActuatedBicycle =
        serde_json::from_str(r#"{"wheelbase": 2.0, "integrator": "rk4"}"#).unwrap();
    assert_eq!(m, ActuatedBicycle::new(2.0, Integrator::Rk4).unwrap());
    let e =
        serde_json::from_str::<ActuatedBicycle>(r#"{"wheelbase": 2.0, "stop_deceleration": 0}"#)
            .unwrap_err();
    assert!(e.to_string().contains("stop_deceleration"), "{e}");
}
