//! The estimator fuses the parts of one message (an IMU's orientation, angular velocity and
//! acceleration) with one prediction and one stacked correction. Checked against the same
//! estimator given each part as a message of its own (the other two marked absent, covariance
//! `(0, 0)` = −1, so each goes alone through the one-by-one path), on robot_localization's
//! recorded runs, in the configurations that change how parts are fused: as recorded, with
//! gates that reject some parts, with `two_d_mode` (a pinned variable in every part, so no
//! stacking), and with late messages smoothed by roll-back and replay. Every message's report
//! and every estimate must agree: outcomes and fused variables exactly, distances to 10⁻⁹, state
//! and covariance to 10⁻¹² of their scale.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
// robot_localization's launch file gives π/2 rounded.
#![allow(clippy::approx_constant)]

mod common;

use ekf_fusion::filter::{Correction, Outcome};
use ekf_fusion::recording::{assign_frames, merged};
use ekf_fusion::{
    Error, Estimator, EstimatorConfig, Input, LateMeasurements, OrientationMount, PartResult,
    Report, SensorId, StaticTransform, yaml,
};
use nalgebra::Matrix3;

/// An IMU message as three, each with one part (the others marked absent); other messages as
/// they are.
fn split(input: &Input) -> Vec<Input> {
    let Input::Imu(imu) = input else {
        return vec![*input];
    };
    let absent = Matrix3::from_element(-1.0);
    let mut parts = vec![*imu, *imu, *imu];
    parts[0].angular_velocity_covariance = absent;
    parts[0].linear_acceleration_covariance = absent;
    parts[1].orientation_covariance = absent;
    parts[1].linear_acceleration_covariance = absent;
    parts[2].orientation_covariance = absent;
    parts[2].angular_velocity_covariance = absent;
    parts.into_iter().map(Input::Imu).collect()
}

/// The message through `est` split, its reports merged: part `k` from the `k`-th message.
fn process_split(
    est: &mut Estimator,
    id: SensorId,
    stamp: f64,
    input: &Input,
) -> ekf_fusion::Result<Report> {
    let inputs = split(input);
    if inputs.len() == 1 {
        return est.process(id, stamp, input);
    }
    let mut merged = Report::default();
    for (k, input) in inputs.iter().enumerate() {
        let r = est.process(id, stamp, input)?;
        merged.replayed += r.replayed;
        merged.clock_jump = merged.clock_jump.or(r.clock_jump);
        match k {
            0 => merged.pose = r.pose,
            1 => merged.twist = r.twist,
            _ => merged.acceleration = r.acceleration,
        }
    }
    Ok(merged)
}

/// test1's IMU mount (robot_localization's launch file), rotation only: a message's parts are all
/// prepared with the filter's angular velocity from before the message, and the split message's
/// later parts would see it after the earlier parts, which moves the lever arm's terms.
fn husky_rotation() -> StaticTransform {
    StaticTransform::from_xyz_rpy(
        "base_link",
        "imu_link",
        [0.0, 0.0, 0.0],
        [1.570796327, 0.0, -1.570796327],
    )
    .unwrap()
}

fn same_correction(a: &Correction, b: &Correction, at: &str) {
    assert_eq!(a.fused, b.fused, "{at}");
    assert_eq!(a.dropped_non_finite, b.dropped_non_finite, "{at}");
    assert_eq!(a.floored_variance, b.floored_variance, "{at}");
    assert_eq!(a.covariance_repaired, b.covariance_repaired, "{at}");
    match (a.outcome, b.outcome) {
        (
            Outcome::Fused {
                mahalanobis_squared: x,
            },
            Outcome::Fused {
                mahalanobis_squared: y,
            },
        )
        | (
            Outcome::Gated {
                mahalanobis_squared: x,
                ..
            },
            Outcome::Gated {
                mahalanobis_squared: y,
                ..
            },
        ) => assert!(
            (x - y).abs() <= 1e-9 * y.abs().max(1.0),
            "{at}: {x} against {y}"
        ),
        (x, y) => assert_eq!(x, y, "{at}"),
    }
}

/// The same error; an absurd value (computed from states that agree to round-off) to 10⁻⁹.
fn same_error(a: &Error, b: &Error, at: &str) {
    match (a, b) {
        (
            Error::AbsurdResult {
                step: s,
                index: i,
                value: x,
            },
            Error::AbsurdResult {
                step: t,
                index: j,
                value: y,
            },
        ) => {
            assert_eq!((s, i), (t, j), "{at}");
            assert!((x - y).abs() <= 1e-9 * y.abs(), "{at}: {x:e} against {y:e}");
        }
        (a, b) => assert_eq!(a, b, "{at}"),
    }
}

fn same_report(a: &Report, b: &Report, at: &str) {
    assert_eq!(a.replayed, b.replayed, "{at}");
    for (x, y) in [
        (&a.pose, &b.pose),
        (&a.twist, &b.twist),
        (&a.acceleration, &b.acceleration),
    ] {
        match (x, y) {
            (Some(PartResult::Processed(x)), Some(PartResult::Processed(y))) => {
                same_correction(x, y, at)
            }
            (Some(PartResult::Failed(x)), Some(PartResult::Failed(y))) => same_error(x, y, at),
            (x, y) => assert_eq!(x, y, "{at}"),
        }
    }
}

/// Replays `run` through both estimators, whole and split (messages `late` places out of order when given),
/// comparing after every message (every `corrupt`-th IMU message made absurd in its angular
/// velocity and acceleration); returns how many parts were gated, how many
/// measurements replayed and how many parts failed, to show that they happened.
fn compare(
    run: &str,
    odom_csv: &str,
    mount: Option<StaticTransform>,
    change: impl Fn(&mut EstimatorConfig),
    late: Option<usize>,
    corrupt: Option<usize>,
) -> (usize, usize, usize) {
    let mut config = yaml::from_ros_yaml(&common::read(run, "ekf.yaml"), None)
        .unwrap()
        .config;
    config.transforms.extend(mount);
    for s in &mut config.sensors {
        s.orientation_mount = OrientationMount::Exact;
    }
    let streams = common::streams(run, odom_csv);
    assign_frames(&mut config, &streams);
    change(&mut config);
    let mut stacked = Estimator::new(config.clone()).unwrap();
    let mut one_by_one = Estimator::new(config.clone()).unwrap();
    let kinds = common::kinds(&config, &streams);
    let mut order = merged(&streams);
    if let Some(every) = late {
        // Every `every`-th message arrives after the next one.
        for k in (every..order.len()).step_by(every) {
            order.swap(k - 1, k);
        }
    }
    let (mut gated, mut replayed, mut failed) = (0, 0, 0);
    let mut imu_messages = 0;
    for (n, (k, r)) in order.into_iter().enumerate() {
        let at = format!("{run}, message {n} ({} at {})", streams[k].sensor, r.stamp);
        let id = stacked.sensor_id(&streams[k].sensor).unwrap();
        let mut input = r.input_for(kinds[k]).unwrap();
        if let Input::Imu(_) = input {
            imu_messages += 1;
        }
        if let (Some(c), Input::Imu(imu)) = (corrupt, &mut input)
            && imu_messages % c == 0
        {
            imu.angular_velocity.x = 1e300;
            imu.linear_acceleration.y = -1e300;
        }
        let a = stacked.process(id, r.stamp, &input);
        let b = process_split(&mut one_by_one, id, r.stamp, &input);
        match (&a, &b) {
            (Ok(a), Ok(b)) => same_report(a, b, &at),
            (a, b) => assert_eq!(a, b, "{at}"),
        }
        if let Ok(a) = &a {
            failed += [&a.pose, &a.twist, &a.acceleration]
                .iter()
                .filter(|p| matches!(p, Some(PartResult::Failed(_))))
                .count();
            replayed += a.replayed;
            gated += a
                .corrections()
                .filter(|c| matches!(c.outcome, Outcome::Gated { .. }))
                .count();
        }
        let (Some(x), Some(y)) = (stacked.estimate(), one_by_one.estimate()) else {
            assert_eq!(
                stacked.is_initialized(),
                one_by_one.is_initialized(),
                "{at}"
            );
            continue;
        };
        let scale_x = y.state.abs().max().max(1.0);
        let scale_p = y.covariance.abs().max();
        let dx = (x.state - y.state).abs().max();
        let dp = (x.covariance - y.covariance).abs().max();
        assert!(dx <= 1e-12 * scale_x, "{at}: state differs by {dx:e}");
        assert!(dp <= 1e-12 * scale_p, "{at}: covariance differs by {dp:e}");
    }
    (gated, replayed, failed)
}

const RUNS: [(&str, &str); 2] = [
    ("test1", "husky_velocity_controller_odom.csv"),
    ("test2", "jackal_velocity_controller_odom.csv"),
];

fn mount(run: &str) -> Option<StaticTransform> {
    (run == "test1").then(husky_rotation)
}

#[test]
fn as_recorded() {
    for (run, odom) in RUNS {
        compare(run, odom, mount(run), |_| {}, None, None);
    }
}

#[test]
fn with_gates_that_reject_parts() {
    for (run, odom) in RUNS {
        let (gated, _, _) = compare(
            run,
            odom,
            mount(run),
            |c| {
                for s in &mut c.sensors {
                    *s = s.clone().with_thresholds(2.0, 2.0, 2.0);
                }
            },
            None,
            None,
        );
        assert!(gated > 0, "{run}: the gates rejected nothing");
    }
}

#[test]
fn in_two_d_mode() {
    for (run, odom) in RUNS {
        compare(run, odom, mount(run), |c| c.two_d_mode = true, None, None);
    }
}

#[test]
fn with_late_messages_smoothed() {
    for (run, odom) in RUNS {
        let (_, replayed, _) = compare(
            run,
            odom,
            mount(run),
            |c| {
                c.late_measurements = LateMeasurements::Smooth {
                    history_length: 1.0,
                    capacity: 200,
                }
            },
            Some(7),
            None,
        );
        assert!(replayed > 0, "{run}: nothing was replayed");
    }
}

/// Every part of a message refused by the filter (the IMU's angular velocity and acceleration,
/// with no orientation configured, overflowing the state): the prediction made for the message
/// is undone, as when its parts come one by one.
#[test]
fn with_every_part_refused() {
    for (run, odom) in RUNS {
        let (_, _, failed) = compare(
            run,
            odom,
            mount(run),
            |c| {
                for s in &mut c.sensors {
                    s.flags.set_block(3, [false; 3]);
                }
            },
            None,
            Some(50),
        );
        assert!(failed > 0, "{run}: no part failed");
    }
}
