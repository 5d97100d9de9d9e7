//! Bad input is refused with a typed error and leaves the odometer exactly as it was.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use wheel_odom::{
    CounterWidth, Error, ErrorModel, ErrorModelParams, Geometry, GeometryParams, Odometer,
    OdometerConfig, TickSample, Update, Wheel,
};

/// Everything about an odometer, internal state included (its `Debug` form), for
/// before/after comparisons.
fn snapshot(o: &Odometer) -> String {
    format!("{o:?}")
}

fn running() -> Odometer {
    let mut o = Odometer::new(OdometerConfig {
        counter: CounterWidth::BITS_16,
        ..OdometerConfig::default()
    })
    .unwrap();
    for k in 0..=100i64 {
        o.update(TickSample::new(k as f64 * 0.005, k / 3, k / 2))
            .unwrap();
    }
    o
}

/// The five geometry numbers in their documented order, by name.
fn geometry(v: [f64; 5]) -> Result<Geometry, Error> {
    Geometry::try_from(GeometryParams {
        left_radius: v[0],
        right_radius: v[1],
        track_width: v[2],
        ticks_per_rev: v[3],
        gear_ratio: v[4],
    })
}

#[test]
fn geometry_refuses_zero_negative_and_non_finite_values() {
    let ok = geometry([0.27, 0.27, 0.975, 100.0, 1.0]);
    assert_eq!(ok, Ok(Geometry::paper_vehicle()));
    assert_eq!(ok.unwrap().params(), GeometryParams::default());
    let cases: [(&str, [f64; 5]); 6] = [
        ("left_radius", [0.0, 0.27, 0.975, 100.0, 1.0]),
        ("right_radius", [0.27, -0.27, 0.975, 100.0, 1.0]),
        ("track_width", [0.27, 0.27, f64::NAN, 100.0, 1.0]),
        ("ticks_per_rev", [0.27, 0.27, 0.975, f64::INFINITY, 1.0]),
        ("gear_ratio", [0.27, 0.27, 0.975, 100.0, 0.0]),
        ("track_width", [0.27, 0.27, -0.0, 100.0, 1.0]),
    ];
    for (name, v) in cases {
        match geometry(v) {
            Err(e @ Error::InvalidParameter { parameter, .. }) => {
                assert_eq!(parameter, name);
                assert!(e.to_string().contains(name), "{e}");
            }
            other => panic!("{name}: expected an error, got {other:?}"),
        }
    }
    let model = |p: ErrorModelParams| ErrorModel::try_from(p);
    assert_eq!(
        model(ErrorModelParams::default()),
        Ok(ErrorModel::default())
    );
    match model(ErrorModelParams {
        right_variance_per_metre: -1e-4,
        ..ErrorModelParams::default()
    }) {
        Err(Error::InvalidParameter {
            parameter, value, ..
        }) => assert_eq!((parameter, value), ("right_variance_per_metre", -1e-4)),
        other => panic!("expected an error, got {other:?}"),
    }
    match model(ErrorModelParams {
        left_scale_std: f64::NAN,
        ..ErrorModelParams::default()
    }) {
        Err(Error::InvalidParameter { parameter, .. }) => assert_eq!(parameter, "left_scale_std"),
        other => panic!("expected an error, got {other:?}"),
    }
    for bad in [
        OdometerConfig {
            velocity_window: 0.0,
            ..OdometerConfig::default()
        },
        OdometerConfig {
            max_wheel_speed: f64::NAN,
            ..OdometerConfig::default()
        },
        OdometerConfig {
            velocity_capacity: 1,
            ..OdometerConfig::default()
        },
        OdometerConfig {
            initial_covariance: nalgebra::Matrix3::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0),
            ..OdometerConfig::default()
        },
    ] {
        assert!(matches!(
            Odometer::<f64>::new(bad),
            Err(Error::InvalidParameter { .. })
        ));
    }
}

#[test]
fn each_bad_sample_is_a_typed_error_that_changes_nothing() {
    let mut o = running();
    let before = snapshot(&o);
    let t = o.time().unwrap();
    let cases = [
        (TickSample::new(f64::NAN, 33, 50), "non-finite"),
        (TickSample::new(f64::INFINITY, 33, 50), "non-finite"),
        (TickSample::new(t - 0.001, 33, 50), "backwards"),
        (TickSample::new(t, 34, 50), "repeat"),
        (TickSample::new(t + 0.005, 33 + 10, 50), "jump"),
        (TickSample::new(t + 0.005, 33, 70_000), "range"),
        (TickSample::new(t + 0.005, -40_000, 50), "range"),
    ];
    for (sample, what) in cases {
        let err = o.update(sample).expect_err(what);
        let ok = match (what, &err) {
            ("non-finite", Error::NonFiniteTimestamp { .. }) => true,
            ("backwards", Error::TimeWentBackwards { previous, t: got }) => {
                *previous == t && *got == t - 0.001
            }
            ("repeat", Error::ConflictingRepeat { left, .. }) => *left == 34,
            ("jump", Error::ImplausibleJump { wheel, ticks, .. }) => {
                *wheel == Wheel::Left && *ticks == 10
            }
            ("range", Error::CountOutOfRange { bits, .. }) => *bits == 16,
            _ => false,
        };
        assert!(ok, "{what}: unexpected {err:?}");
        assert!(!err.to_string().is_empty());
        assert_eq!(snapshot(&o), before, "{what} changed the state");
    }
    // An exact duplicate is accepted and changes nothing either.
    o.update(TickSample::new(t, 33, 50)).unwrap();
    assert_eq!(snapshot(&o), before);
    // And the odometer carries on normally afterwards.
    o.update(TickSample::new(t + 0.005, 34, 50)).unwrap();
    assert_ne!(snapshot(&o), before);
}

#[test]
fn the_speed_limit_is_configurable() {
    // 10 ticks in 5 ms is 34 m/s: rejected by default, accepted with a higher limit.
    let sample = TickSample::new(0.005, 10, 10);
    let mut strict: Odometer = Odometer::new(OdometerConfig::default()).unwrap();
    strict.update(TickSample::new(0.0, 0, 0)).unwrap();
    assert!(strict.update(sample).is_err());
    let mut lax: Odometer = Odometer::new(OdometerConfig {
        max_wheel_speed: 50.0,
        ..OdometerConfig::default()
    })
    .unwrap();
    lax.update(TickSample::new(0.0, 0, 0)).unwrap();
    assert!(lax.update(sample).is_ok());
}

#[test]
fn reset_returns_to_the_initial_state() {
    let mut o = running();
    o.reset();
    let fresh: Odometer = Odometer::new(*o.config()).unwrap();
    assert_eq!(snapshot(&o), snapshot(&fresh));
}

#[test]
fn fusion_output_marks_unobserved_axes() {
    let o = running();
    let f = o.odometry();
    assert_eq!(f.pose_observed, [true, true, false, false, false, true]);
    assert_eq!(f.twist_observed, [true, true, false, false, false, true]);
    for i in [2, 3, 4] {
        assert_eq!(f.pose_covariance[(i, i)], wheel_odom::UNOBSERVED_VARIANCE);
        assert_eq!(f.twist_covariance[(i, i)], wheel_odom::UNOBSERVED_VARIANCE);
    }
    let p = o.covariance();
    assert_eq!(f.pose_covariance[(0, 5)], p[(0, 2)]);
    assert_eq!(f.pose_covariance[(5, 5)], p[(2, 2)]);
    assert_eq!(f.pose[5], o.pose().yaw);
    assert_eq!(f.twist[0], o.twist().v);
    assert_eq!(f.stamp, o.time().unwrap());
    assert_eq!(f.pose_covariance, f.pose_covariance.transpose());
}

#[test]
fn geometry_whose_derived_values_overflow_is_refused() {
    for (args, name) in [
        ([1e308, 1e308, 0.975, 100.0, 1.0], "left_metres_per_tick"),
        ([0.27, 0.27, 0.975, 1e-310, 1.0], "left_metres_per_tick"),
        (
            [0.27, 0.27, 1e-320, 100.0, 1.0],
            "left_metres_per_tick / track_width",
        ),
    ] {
        match geometry(args) {
            Err(Error::InvalidParameter { parameter, .. }) => assert_eq!(parameter, name),
            other => panic!("{args:?}: expected an error, got {other:?}"),
        }
    }
}

#[test]
fn a_time_gap_that_overflows_is_refused() {
    let mut o: Odometer = Odometer::new(OdometerConfig::default()).unwrap();
    o.update(TickSample::new(-1e308, 0, 0)).unwrap();
    let before = snapshot(&o);
    assert!(matches!(
        o.update(TickSample::new(1e308, 0, 0)),
        Err(Error::TimeGapTooLarge { .. })
    ));
    assert_eq!(snapshot(&o), before);
}

#[test]
fn the_jump_check_grants_one_tick_of_quantisation() {
    // One tick 2.5 ms after the last sample is 6.8 m/s on paper, but a single tick can arrive
    // at any time: accepted. Three ticks (two beyond quantisation: 13.6 m/s) are not.
    let mut o: Odometer = Odometer::new(OdometerConfig::default()).unwrap();
    assert_eq!(o.update(TickSample::new(0.0, 0, 0)), Ok(Update::Reference));
    assert_eq!(
        o.update(TickSample::new(0.0025, 1, 1)),
        Ok(Update::Integrated)
    );
    assert!(matches!(
        o.update(TickSample::new(0.005, 4, 1)),
        Err(Error::ImplausibleJump {
            wheel: Wheel::Left,
            ticks: 3,
            ..
        })
    ));
    assert_eq!(
        o.update(TickSample::new(0.0025, 1, 1)),
        Ok(Update::Duplicate)
    );
}

#[test]
fn resync_recovers_from_a_board_restart_and_a_clock_jump() {
    let mut o: Odometer = Odometer::new(OdometerConfig::default()).unwrap();
    for k in 0..=200i64 {
        o.update(TickSample::new(k as f64 * 0.005, k / 4, k / 4))
            .unwrap();
    }
    let pose = o.pose();
    // The board restarts: its counts are back at 0, a jump of −50 ticks in 5 ms.
    assert!(o.update(TickSample::new(1.005, 0, 0)).is_err());
    o.resync(TickSample::new(1.005, 0, 0)).unwrap();
    assert_eq!(o.pose(), pose);
    o.update(TickSample::new(1.010, 1, 1)).unwrap();
    assert!(o.pose().x > pose.x);
    // The clock is set back: time went backwards, then resync at the new time.
    assert!(o.update(TickSample::new(0.5, 1, 1)).is_err());
    o.resync(TickSample::new(0.5, 1, 1)).unwrap();
    o.update(TickSample::new(0.505, 2, 2)).unwrap();
    // The velocity history restarted at the resync: the baseline is one sample.
    assert!((o.twist().baseline - 0.005).abs() < 1e-12);
    // resync validates its sample too.
    let before = snapshot(&o);
    assert!(o.resync(TickSample::new(f64::NAN, 2, 2)).is_err());
    assert!(o.resync(TickSample::new(1.0, i64::MAX, 2)).is_err());
    assert_eq!(snapshot(&o), before);
}
