//! The filter's hot path allocates nothing after set-up: robot_localization's whole test2 run
//! (odometry and IMU in arrival order, with gates and physical limits on) goes through an
//! estimator built beforehand, and a test-only counting allocator (`allocation-counter`, per
//! thread) sees no allocation. A first pass warms the estimator; the counted pass repeats the
//! run after `reset`.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use ekf_fusion::recording::{assign_frames, merged};
use ekf_fusion::{Estimator, Input, SensorId, yaml};

fn data(file: &str) -> String {
    common::read("test2", file)
}

/// The run as the estimator sees it: (sensor, stamp, input), arrival order.
fn messages(est_config: &mut ekf_fusion::EstimatorConfig) -> Vec<(String, f64, Input)> {
    let streams = common::streams("test2", "jackal_velocity_controller_odom.csv");
    assign_frames(est_config, &streams);
    let kinds = common::kinds(est_config, &streams);
    merged(&streams)
        .into_iter()
        .map(|(k, r)| {
            (
                streams[k].sensor.clone(),
                r.stamp,
                r.input_for(kinds[k]).unwrap(),
            )
        })
        .collect()
}

#[test]
fn the_whole_test2_run_allocates_nothing_after_set_up() {
    check(false);
}

/// With `smooth_lagged_data`, and every 40th message swapped with the next one so that the
/// late one is rolled back and replayed.
#[test]
fn rolling_back_and_replaying_late_messages_allocates_nothing_after_set_up() {
    check(true);
}

fn check(late: bool) {
    let mut config = yaml::from_ros_yaml(&data("ekf.yaml"), None).unwrap().config;
    if late {
        config.late_measurements = ekf_fusion::LateMeasurements::Smooth {
            history_length: 1.0,
            capacity: 512,
        };
    }
    // Gates and limits on, so that gated and refused parts are on the counted path too.
    for s in &mut config.sensors {
        s.twist_threshold = 3.0;
        s.pose_threshold = 3.0;
        s.plausibility = ekf_fusion::Plausibility::default();
    }
    let msgs = messages(&mut config);
    let ids: Vec<(String, SensorId)> = {
        let est = Estimator::new(config.clone()).unwrap();
        config
            .sensors
            .iter()
            .map(|s| (s.name.clone(), est.sensor_id(&s.name).unwrap()))
            .collect()
    };
    let id = |name: &str| ids.iter().find(|(n, _)| n == name).unwrap().1;
    let mut routed: Vec<(SensorId, f64, Input)> =
        msgs.iter().map(|(n, t, i)| (id(n), *t, *i)).collect();
    if late {
        for k in (0..routed.len() - 1).step_by(40) {
            routed.swap(k, k + 1);
        }
    }
    let mut outcomes = Vec::with_capacity(2 * routed.len());

    let run = |est: &mut Estimator, outcomes: &mut Vec<bool>| {
        for (id, stamp, input) in &routed {
            outcomes.push(est.process(*id, *stamp, input).is_ok());
            let _ = est.advance_to(*stamp);
            outcomes.push(est.estimate().is_some());
        }
    };
    // The counter is live in this binary: it sees one allocation.
    assert_eq!(
        allocation_counter::measure(|| drop(std::hint::black_box(vec![0u8; 16]))).count_total,
        1
    );
    let mut est = Estimator::new(config.clone()).unwrap();
    run(&mut est, &mut outcomes);
    let warm_end = est.estimate().unwrap().stamp;
    est.reset();
    outcomes.clear();
    let info = allocation_counter::measure(|| run(&mut est, &mut outcomes));
    assert_eq!(
        info.count_total,
        0,
        "{} allocations ({} bytes) over {} messages",
        info.count_total,
        info.bytes_total,
        routed.len()
    );
    // The counted pass did the real work: every message reached the filter, and it ended where
    // the warm-up pass did.
    assert!(outcomes.iter().filter(|&&ok| ok).count() > routed.len());
    if late {
        // Late messages were smoothed in, not refused.
        assert!(outcomes.iter().step_by(2).all(|&ok| ok));
    }
    assert_eq!(est.estimate().unwrap().stamp, warm_end);
}
