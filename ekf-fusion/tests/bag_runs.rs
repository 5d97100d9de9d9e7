//! robot_localization's own integration tests (test1: Husky, test2: Jackal), replayed through
//! the YAML loader with each run's `ekf.yaml` unchanged. The expected final positions and
//! tolerances are those of robot_localization's pose tester (in the same files); the second bound
//! is the issue's, at least as close as the independent numpy re-implementation
//! (`../shared/peers/robot-localization-port`: 0.0105 m and 0.229 m).

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
// The references publish rounded constants (1.570796327 for π/2, fuse's 17-digit results).
#![allow(clippy::approx_constant, clippy::excessive_precision)]

mod common;

use ekf_fusion::recording::{assign_frames, merged};
use ekf_fusion::{Estimator, OrientationMount, StaticTransform, yaml};
use nalgebra::Vector3;

fn replay(
    run: &str,
    odom_csv: &str,
    mount: Option<StaticTransform>,
    orientation: OrientationMount,
) -> Vector3<f64> {
    let loaded = yaml::from_ros_yaml(&common::read(run, "ekf.yaml"), None).unwrap();
    // The runs' files set no gate: the loader's one warning says so, and nothing else.
    let expected: Vec<String> = yaml::ungated_warning(&loaded.config).into_iter().collect();
    assert_eq!(expected.len(), 1);
    assert_eq!(loaded.warnings, expected);
    let mut config = loaded.config;
    config.transforms.extend(mount);
    for s in &mut config.sensors {
        s.orientation_mount = orientation;
    }
    let streams = common::streams(run, odom_csv);
    assign_frames(&mut config, &streams);
    let mut est = Estimator::new(config.clone()).unwrap();
    let ids: Vec<_> = streams
        .iter()
        .map(|s| est.sensor_id(&s.sensor).unwrap())
        .collect();
    let kinds = common::kinds(&config, &streams);
    for (k, r) in merged(&streams) {
        let input = r.input_for(kinds[k]).unwrap();
        let report = est.process(ids[k], r.stamp, &input).unwrap();
        assert!(
            report.fused() > 0,
            "{} at {}: {report:?}",
            streams[k].sensor,
            r.stamp
        );
    }
    est.estimate().unwrap().position()
}

#[test]
fn test2_jackal_final_position() {
    let got = replay(
        "test2",
        "jackal_velocity_controller_odom.csv",
        None,
        OrientationMount::Exact,
    );
    let expected = Vector3::new(1.0206, 3.4292, 0.7419);
    let err = (got - expected).norm();
    println!("test2 final {got:?}, error {err:.4} m (tolerance 0.1383, numpy port 0.0105)");
    assert!(err < 0.1383, "outside robot_localization's tolerance");
    assert!(err <= 0.02, "further than the issue's bound");
}

fn husky_mount() -> StaticTransform {
    // ROS 1 test launch file: `static_transform_publisher 0 -0.3 0.52 -1.570796327 0 1.570796327
    // base_link imu_link` (x y z yaw pitch roll).
    StaticTransform::from_xyz_rpy(
        "base_link",
        "imu_link",
        [0.0, -0.3, 0.52],
        [1.570796327, 0.0, -1.570796327],
    )
    .unwrap()
}

#[test]
fn test1_husky_final_position() {
    let expected = Vector3::new(-40.0454, -76.9988, -2.6974);
    let odom = "husky_velocity_controller_odom.csv";
    let got = replay("test1", odom, Some(husky_mount()), OrientationMount::Exact);
    let err = (got - expected).norm();
    println!("test1 final {got:?}, error {err:.4} m (tolerance 1.0452, numpy port 0.229)");
    assert!(err < 1.0452, "outside robot_localization's tolerance");
    assert!(err <= 0.3, "further than the issue's bound");
    // With robot_localization's own (yaw-only) removal of the IMU mount from its orientation,
    // the filter lands on the independent numpy port's answer.
    let rl = replay(
        "test1",
        odom,
        Some(husky_mount()),
        OrientationMount::RobotLocalization,
    );
    let port = Vector3::new(-39.8725, -77.0276, -2.5495);
    println!(
        "test1 (robot_localization orientation mount) final {rl:?}, {:.4} m from the port",
        (rl - port).norm()
    );
    assert!((rl - port).norm() < 2e-4, "{rl:?}");
    assert!((rl - expected).norm() <= 0.2295);
}

/// The example configurations shipped with the replay tool are the runs' files plus the mount.
#[test]
fn example_configs_are_the_runs_plus_the_mount() {
    let example = |name: &str| {
        let p = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("examples/replay")
            .join(name);
        yaml::from_ros_yaml(&std::fs::read_to_string(p).unwrap(), None)
            .unwrap()
            .config
    };
    let run2 = yaml::from_ros_yaml(&common::read("test2", "ekf.yaml"), None)
        .unwrap()
        .config;
    assert_eq!(example("test2-jackal.yaml"), run2);
    let ex1 = example("test1-husky.yaml");
    let mut run1 = yaml::from_ros_yaml(&common::read("test1", "ekf.yaml"), None)
        .unwrap()
        .config;
    run1.transforms.push(husky_mount());
    if let Some(s) = run1.sensors.iter_mut().find(|s| s.name == "imu0") {
        s.frame = Some("imu_link".into());
    }
    assert_eq!(ex1, run1);
}
