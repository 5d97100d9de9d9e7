//! One bad message never ruins the estimate: robot_localization's test2 run (Jackal, 61 s,
//! 3061 odometry and 3061 IMU messages) with a single message corrupted — any field, any finite
//! value, any stamp — fed in its arrival order as a live system would see it.
//!
//! Each row of the table is a unit test; the proptest covers the rest: whenever the
//! corrupted message is refused the final estimate stays within a few centimetres of the clean
//! run, and every corruption that is accepted and moves it further is one the configuration
//! allowed (a stamp within the time-jump limit, a value within the physical limits that passed
//! the Mahalanobis gate).

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use ekf_fusion::recording::{Record, RecordData, Stream, assign_frames, merged};
use ekf_fusion::{
    Error, Estimator, EstimatorConfig, Health, Outcome, PartResult, Report, SensorKind, yaml,
};
use nalgebra::Vector3;
use proptest::prelude::*;
use std::sync::OnceLock;

fn data(file: &str) -> String {
    common::read("test2", file)
}

/// test2's `ekf.yaml` with `params` added to its node and `extras` as an `ekf_fusion` section.
fn config(params: &[&str], extras: &str) -> EstimatorConfig {
    let mut text = data("ekf.yaml");
    let anchor = "    ros__parameters:\n";
    let at = text.find(anchor).expect("node") + anchor.len();
    let added: String = params.iter().map(|p| format!("        {p}\n")).collect();
    text.insert_str(at, &added);
    if !extras.is_empty() {
        text.push_str("\nekf_fusion:\n");
        text.push_str(extras);
    }
    yaml::from_ros_yaml(&text, Some("test_ekf_localization_node_bag2_ekf"))
        .unwrap()
        .config
}

/// The run's files, read once.
fn streams() -> &'static Vec<Stream> {
    static S: OnceLock<Vec<Stream>> = OnceLock::new();
    S.get_or_init(|| common::streams("test2", "jackal_velocity_controller_odom.csv"))
}

/// Arrival order of the clean run: (stream, index in stream).
fn order() -> &'static Vec<(usize, usize)> {
    static O: OnceLock<Vec<(usize, usize)>> = OnceLock::new();
    O.get_or_init(|| {
        let s = streams();
        merged(s)
            .into_iter()
            .map(|(k, r)| {
                let i = s[k]
                    .records
                    .iter()
                    .position(|x| std::ptr::eq(x, r))
                    .unwrap();
                (k, i)
            })
            .collect()
    })
}

/// The numbers of a record, in CSV column order (`stamp` first).
fn field_mut(r: &mut Record, k: usize) -> &mut f64 {
    if k == 0 {
        return &mut r.stamp;
    }
    match &mut r.data {
        RecordData::Odometry(p, t) => match k {
            1..=3 => &mut p.position[k - 1],
            4 => &mut p.orientation.coords[0],
            5 => &mut p.orientation.coords[1],
            6 => &mut p.orientation.coords[2],
            7 => &mut p.orientation.coords[3],
            8..=10 => &mut t.linear[k - 8],
            11..=13 => &mut t.angular[k - 11],
            14..=19 => &mut p.covariance[(k - 14, k - 14)],
            _ => &mut t.covariance[((k - 20) % 6, (k - 20) % 6)],
        },
        RecordData::Imu(i) => match k {
            1..=4 => &mut i.orientation.coords[k - 1],
            5..=7 => &mut i.angular_velocity[k - 5],
            8..=10 => &mut i.linear_acceleration[k - 8],
            11..=13 => &mut i.orientation_covariance[(k - 11, k - 11)],
            14..=16 => &mut i.angular_velocity_covariance[(k - 14, k - 14)],
            _ => &mut i.linear_acceleration_covariance[((k - 17) % 3, (k - 17) % 3)],
        },
    }
}

/// Numbers per record: odometry 26 (stamp, 13 values, 12 variances), IMU 20.
const FIELDS: [usize; 2] = [26, 20];

#[derive(Debug, Clone, Copy)]
struct Corruption {
    /// Position in the arrival order.
    at: usize,
    field: usize,
    value: f64,
}

struct Run {
    final_position: Vector3<f64>,
    /// What the estimator did with the corrupted message, and its clock just before it.
    corrupted: Option<(Result<Report, Error>, f64)>,
    /// The estimate's health right after the corrupted message.
    health_after: Option<Health>,
    /// Messages whose stamp re-anchored the clock.
    clock_jumps: usize,
    /// The estimate's health at the end.
    final_health: Health,
}

fn run(config: &EstimatorConfig, corruption: Option<Corruption>) -> Run {
    let s = streams();
    let mut config = config.clone();
    assign_frames(&mut config, s);
    let mut est = Estimator::new(config.clone()).unwrap();
    let ids = [
        est.sensor_id("odom0").unwrap(),
        est.sensor_id("imu0").unwrap(),
    ];
    let kinds = [SensorKind::Odometry, SensorKind::Imu];
    let (mut corrupted, mut health_after, mut clock_jumps) = (None, None, 0);
    for (n, &(k, i)) in order().iter().enumerate() {
        let mut record = s[k].records[i].clone();
        let hit = corruption.filter(|c| c.at == n);
        if let Some(c) = hit {
            *field_mut(&mut record, c.field) = c.value;
        }
        let input = record.input_for(kinds[k]).unwrap();
        let clock = est.time().unwrap_or(f64::NAN);
        let result = est.process(ids[k], record.stamp, &input);
        if let Ok(r) = &result
            && r.clock_jump.is_some()
        {
            clock_jumps += 1;
        }
        if hit.is_some() {
            corrupted = Some((result, clock));
            health_after = Some(est.health());
        }
        if let Some(e) = est.estimate() {
            assert!(e.state.iter().all(|v| v.is_finite()), "state {:?}", e.state);
            assert!(e.covariance.iter().all(|v| v.is_finite()));
        }
    }
    let e = est.estimate().unwrap();
    Run {
        final_position: e.position(),
        corrupted,
        health_after,
        clock_jumps,
        final_health: e.health,
    }
}

fn clean(config: &EstimatorConfig) -> Vector3<f64> {
    run(config, None).final_position
}

/// robot_localization's file, unchanged: no gate, no limit.
fn unchanged() -> EstimatorConfig {
    config(&[], "")
}

/// With evkit's physical limits on both sensors.
fn limited() -> EstimatorConfig {
    config(
        &[],
        "  plausibility:\n    odom0: default\n    imu0: default\n",
    )
}

/// Gates wide enough that the clean run never trips them (its largest innovations: odometry
/// twist 14 σ, IMU orientation 0.4 σ, rate 53 σ, acceleration 510 σ — the file's covariances are
/// far from calibrated), and evkit's physical limits.
fn guarded() -> EstimatorConfig {
    config(
        &[
            "odom0_twist_rejection_threshold: 20.0",
            "imu0_pose_rejection_threshold: 5.0",
            "imu0_twist_rejection_threshold: 80.0",
            "imu0_linear_acceleration_rejection_threshold: 1000.0",
        ],
        "  plausibility:\n    odom0: default\n    imu0: default\n",
    )
}

fn odom(i: usize) -> usize {
    at(0, i)
}

fn imu(i: usize) -> usize {
    at(1, i)
}

/// Column numbers (see [`field_mut`]).
const STAMP: usize = 0;
const ODOM_VX: usize = 8;
const IMU_AZ: usize = 10;

fn moved(config: &EstimatorConfig, c: Corruption) -> (f64, Run) {
    let r = run(config, Some(c));
    ((r.final_position - clean(config)).norm(), r)
}

fn part_failed(r: &Option<PartResult>) -> bool {
    match r {
        Some(PartResult::Failed(_)) => true,
        Some(PartResult::Processed(c)) => matches!(c.outcome, Outcome::Gated { .. }),
        _ => false,
    }
}

#[test]
fn odometry_stamp_far_in_the_future_is_refused() {
    let cfg = unchanged();
    let k = odom(1500);
    let stamp = streams()[0].records[1500].stamp;
    let (d, r) = moved(
        &cfg,
        Corruption {
            at: k,
            field: STAMP,
            value: stamp + 1e6,
        },
    );
    let (result, _) = r.corrupted.unwrap();
    assert!(matches!(result, Err(Error::TimeJump { .. })), "{result:?}");
    assert!(d < 0.01, "final moved {d} m");
    assert_eq!(r.clock_jumps, 0);
}

#[test]
fn overflowing_velocity_cannot_pass_the_gate() {
    let cfg = config(&["odom0_twist_rejection_threshold: 5.0"], "");
    let (d, r) = moved(
        &cfg,
        Corruption {
            at: odom(1500),
            field: ODOM_VX,
            value: 1e308,
        },
    );
    let (result, _) = r.corrupted.unwrap();
    let report = result.unwrap();
    match &report.twist {
        Some(PartResult::Processed(c)) => {
            assert!(matches!(c.outcome, Outcome::Gated { .. }), "{c:?}")
        }
        other => panic!("{other:?}"),
    }
    assert!(d < 0.01, "final moved {d} m");
}

/// With robot_localization's file unchanged (no gate) an absurd velocity is fused, as the
/// configuration asks — and the estimate says it has diverged. evkit's physical limits refuse it.
#[test]
fn absurd_velocity_is_flagged_or_refused() {
    let c = Corruption {
        at: odom(1500),
        field: ODOM_VX,
        value: 1e6,
    };
    let (d, r) = moved(&unchanged(), c);
    assert!(d > 100.0, "fused as configured: {d} m");
    assert_eq!(r.health_after, Some(Health::Diverged));
    // The velocity recovers at the next messages, the position does not: the verdict stays.
    assert_eq!(r.final_health, Health::Diverged);
    let (d, r) = moved(&limited(), c);
    assert_ne!(r.final_health, Health::Diverged);
    let report = r.corrupted.unwrap().0.unwrap();
    assert!(
        matches!(
            report.twist,
            Some(PartResult::Failed(Error::Implausible { .. }))
        ),
        "{report:?}"
    );
    assert!(d < 0.01, "final moved {d} m");
}

#[test]
fn absurd_acceleration_is_flagged_or_refused() {
    let c = Corruption {
        at: imu(1500),
        field: IMU_AZ,
        value: -1e6,
    };
    let (d, r) = moved(&unchanged(), c);
    assert!(d > 1.0, "fused as configured: {d} m");
    assert_eq!(r.health_after, Some(Health::Diverged));
    assert_eq!(r.final_health, Health::Diverged);
    let (d, r) = moved(&limited(), c);
    let report = r.corrupted.unwrap().0.unwrap();
    assert!(part_failed(&report.acceleration), "{report:?}");
    assert!(d < 0.01, "final moved {d} m");
}

#[test]
fn imu_stamp_far_in_the_past_is_refused() {
    let cfg = unchanged();
    let stamp = streams()[1].records[1500].stamp;
    let (d, r) = moved(
        &cfg,
        Corruption {
            at: imu(1500),
            field: STAMP,
            value: stamp - 100.0,
        },
    );
    assert!(matches!(
        r.corrupted.unwrap().0,
        Err(Error::TimeJump { .. })
    ));
    assert!(d < 0.01, "final moved {d} m");
}

/// The very first message with a bad stamp sets the clock; the messages after it agree with each
/// other, not with it, and re-anchor the clock after three.
#[test]
fn bad_first_stamp_is_outvoted() {
    let cfg = unchanged();
    let first = order()[0];
    let stamp = streams()[first.0].records[first.1].stamp;
    let (d, r) = moved(
        &cfg,
        Corruption {
            at: 0,
            field: STAMP,
            value: stamp - 100.0,
        },
    );
    assert!(r.corrupted.unwrap().0.is_ok());
    assert_eq!(r.clock_jumps, 1);
    assert!(d < 0.03, "final moved {d} m");
}

/// A real jump of the time base (every stamp from some point on shifted by 1000 s) is taken
/// after three agreeing messages, and the run goes on.
#[test]
fn real_clock_jump_is_followed() {
    let mut cfg = unchanged();
    assign_frames(&mut cfg, streams());
    let mut est = Estimator::new(cfg.clone()).unwrap();
    let ids = [
        est.sensor_id("odom0").unwrap(),
        est.sensor_id("imu0").unwrap(),
    ];
    let kinds = [SensorKind::Odometry, SensorKind::Imu];
    let (mut refused, mut jumps) = (0, Vec::new());
    for (n, &(k, i)) in order().iter().enumerate() {
        let r = &streams()[k].records[i];
        let shift = if n >= 3000 { 1000.0 } else { 0.0 };
        match est.process(ids[k], r.stamp + shift, &r.input_for(kinds[k]).unwrap()) {
            Ok(rep) => jumps.extend(rep.clock_jump),
            Err(Error::TimeJump { .. }) => refused += 1,
            Err(e) => panic!("{e}"),
        }
    }
    assert_eq!(refused, 2);
    assert_eq!(jumps.len(), 1);
    assert!((jumps[0] - 1000.0).abs() < 0.1, "{jumps:?}");
    let d = (est.estimate().unwrap().position() - clean(&unchanged())).norm();
    assert!(d < 0.05, "final moved {d} m");
}

/// After a divergence, resetting to a known pose puts the run back on track.
#[test]
fn reset_to_pose_recovers_from_divergence() {
    let mut cfg = unchanged();
    assign_frames(&mut cfg, streams());
    let run_to = |est: &mut Estimator, from: usize, to: usize, bad: Option<usize>| {
        let ids = [
            est.sensor_id("odom0").unwrap(),
            est.sensor_id("imu0").unwrap(),
        ];
        let kinds = [SensorKind::Odometry, SensorKind::Imu];
        for (n, &(k, i)) in order().iter().enumerate().take(to).skip(from) {
            let mut r = streams()[k].records[i].clone();
            if Some(n) == bad {
                *field_mut(&mut r, ODOM_VX) = 1e6;
            }
            let _ = est.process(ids[k], r.stamp, &r.input_for(kinds[k]).unwrap());
        }
    };
    let total = order().len();
    let mut reference = Estimator::new(cfg.clone()).unwrap();
    run_to(&mut reference, 0, 3100, None);
    let truth = reference.estimate().unwrap();
    let mut est = Estimator::new(cfg).unwrap();
    let bad = (3000..).find(|&n| order()[n].0 == 0).unwrap();
    run_to(&mut est, 0, 3100, Some(bad));
    let e = est.estimate().unwrap();
    assert_eq!(e.health, Health::Diverged);
    assert!((e.position() - truth.position()).norm() > 100.0);
    // Back to the pose the clean run had, with 1 cm and 0.01 rad of doubt.
    let mut cov = nalgebra::Matrix6::zeros();
    cov.fill_diagonal(1e-4);
    est.reset_to_pose(truth.stamp, &truth.pose(), &cov).unwrap();
    assert_eq!(est.health(), Health::Healthy);
    run_to(&mut est, 3100, total, None);
    run_to(&mut reference, 3100, total, None);
    let d = (est.estimate().unwrap().position() - reference.estimate().unwrap().position()).norm();
    assert!(
        d < 0.1,
        "after the reset the run ends {d} m from the clean one"
    );
}

#[test]
fn predictions_far_ahead_are_refused() {
    let mut cfg = unchanged();
    assign_frames(&mut cfg, streams());
    let mut est = Estimator::new(cfg).unwrap();
    let id = est.sensor_id("odom0").unwrap();
    let r = &streams()[0].records[0];
    est.process(id, r.stamp, &r.input_for(SensorKind::Odometry).unwrap())
        .unwrap();
    let limit = est.config().max_time_jump();
    assert_eq!(limit, 1.0, "max(10 · 0.1 s, 50 / 50 Hz)");
    assert!(est.predict_to(r.stamp + 0.9).is_ok());
    assert!(matches!(
        est.predict_to(r.stamp + 1e6),
        Err(Error::TimeJump { .. })
    ));
    let before = est.estimate().unwrap();
    assert!(matches!(
        est.advance_to(r.stamp + 1e6),
        Err(Error::TimeJump { .. })
    ));
    assert_eq!(est.estimate().unwrap().state, before.state);
    assert_eq!(est.advance_to(r.stamp + 0.5), Ok(true));
}

/// The arrival position of the `i`-th message of stream `k`.
fn at(k: usize, i: usize) -> usize {
    order().iter().position(|&o| o == (k, i)).unwrap()
}

/// Which parts of a message (pose, twist, acceleration) field `k` of stream `s` feeds. An IMU's
/// orientation also feeds its acceleration (gravity is removed with it).
fn parts_of(s: usize, k: usize) -> [bool; 3] {
    match (s, k) {
        (_, STAMP) => [true; 3],
        (0, 1..=7 | 14..=19) => [true, false, false],
        (0, _) => [false, true, false],
        (1, 1..=4) => [true, false, true],
        (1, 11..=13) => [true, false, false],
        (1, 5..=7 | 14..=16) => [false, true, false],
        _ => [false, false, true],
    }
}

/// A finite value a corrupted field might hold: near the true one, decades away, or extreme.
fn corrupt_value(original: f64) -> impl Strategy<Value = f64> {
    prop_oneof![
        (-1.0..1.0f64).prop_map(move |e| original * (1.0 + e)),
        (-12i32..=308, any::<bool>()).prop_map(move |(p, neg)| {
            let d = 10f64.powi(p);
            if neg { original - d } else { original + d }
        }),
        (-308i32..=308, any::<bool>()).prop_map(|(p, neg)| if neg {
            -10f64.powi(p)
        } else {
            10f64.powi(p)
        }),
        Just(0.0),
        Just(f64::MAX),
        Just(f64::MIN),
        Just(f64::MIN_POSITIVE),
        Just(-1.0),
    ]
    .prop_filter("finite", |v| v.is_finite())
}

fn corruption() -> impl Strategy<Value = Corruption> {
    (0..order().len(), any::<proptest::sample::Index>()).prop_flat_map(|(at, f)| {
        let (s, i) = order()[at];
        let field = f.index(FIELDS[s]);
        let mut r = streams()[s].records[i].clone();
        let original = *field_mut(&mut r, field);
        // A stamp is corrupted by an offset (any decade up to 10⁹ s), a value anyhow.
        let value = if field == STAMP {
            (-3i32..=9, any::<bool>(), 1.0..10.0f64)
                .prop_map(move |(p, neg, m)| {
                    let d = m * 10f64.powi(p);
                    if neg { original - d } else { original + d }
                })
                .boxed()
        } else {
            corrupt_value(original).boxed()
        };
        value.prop_map(move |value| Corruption { at, field, value })
    })
}

/// How far the final position may move when the corrupted message is refused: the message is
/// lost, and a stamp glitch that confirmed nothing cost nothing else.
const TOLERANCE: f64 = 0.03;

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 128,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn one_corrupted_message_never_ruins_the_run(c in corruption()) {
        let cfg = guarded();
        static CLEAN: OnceLock<Vector3<f64>> = OnceLock::new();
        let reference = *CLEAN.get_or_init(|| clean(&guarded()));
        let r = run(&cfg, Some(c));
        let d = (r.final_position - reference).norm();
        let (s, _) = order()[c.at];
        let affected = parts_of(s, c.field);
        let (result, clock) = r.corrupted.expect("the corrupted message was fed");
        let accepted = match &result {
            Err(_) => false,
            Ok(report) => [&report.pose, &report.twist, &report.acceleration]
                .iter()
                .zip(affected)
                .any(|(p, hit)| hit && matches!(p, Some(PartResult::Processed(c))
                    if matches!(c.outcome, Outcome::Fused { .. } | Outcome::Initialised))),
        };
        if !accepted {
            prop_assert!(d < TOLERANCE, "refused, yet the final position moved {d} m: {c:?} {result:?}");
        } else if d >= TOLERANCE {
            // Accepted and it mattered: only a corruption the configuration allows may.
            let limit = cfg.max_time_jump();
            let limits = ekf_fusion::Plausibility::default();
            let v = c.value.abs();
            let allowed = match (s, c.field) {
                (_, STAMP) => (c.value - clock).abs() <= limit,
                (0, 8..=10) => v <= limits.max_speed,
                (0, 11..=13) | (1, 5..=7) => v <= limits.max_angular_rate,
                (1, 8..=10) => v <= limits.max_acceleration + 9.81,
                // Covariances and quaternions are not physical limits; the gate judged them.
                _ => true,
            };
            prop_assert!(allowed, "accepted beyond the configured limits, moved {d} m: {c:?} {result:?}");
        }
    }
}
