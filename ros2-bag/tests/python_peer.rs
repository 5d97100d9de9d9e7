//! ros2-bag against implementations nobody here wrote: a bag written by the Python `rosbags`
//! library (committed, `tests/peer/write_rosbags.py`) read back by ours, and a bag of every
//! message type written by ours decoded by Foxglove's Python reader (`mcap-ros2-support`,
//! `tests/peer/decode.py`), which parses the bag's own schemas.
//!
//! The second needs Python with `mcap-ros2-support`: `.ci/run` makes a virtual environment and
//! sets `EVKIT_PYTHON` to its interpreter. Without it the test fails under CI and prints one
//! line saying what it skipped elsewhere.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use ros2_bag::bag::{BagWriter, read_bag};
use ros2_bag::msg::*;
use serde_json::Value;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * (1.0 + b.abs())
}

#[test]
fn reads_a_bag_written_by_rosbags() {
    let dir = root().join("tests/data/rosbags");
    let expected: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("expected.json")).unwrap()).unwrap();
    let bag = read_bag(dir.join("rosbags.mcap")).unwrap();
    assert!(bag.damage.is_none(), "{:?}", bag.damage);
    let odom: Vec<(f64, Odometry)> = bag.decode("/wheel/odometry").unwrap();
    let want = expected["odom"].as_array().unwrap();
    assert_eq!(odom.len(), want.len());
    for ((t, o), w) in odom.iter().zip(want) {
        let f = |k: &str| w[k].as_f64().unwrap();
        assert!(close(*t, f("t")) && close(o.header.stamp.as_secs_f64(), f("t")));
        assert_eq!(o.header.frame_id, "odom");
        assert_eq!(o.child_frame_id, "base_link");
        assert!(close(o.pose.pose.position.x, f("x")) && close(o.pose.pose.position.y, f("y")));
        assert!(close(o.pose.pose.orientation.z, f("qz")));
        assert!(close(o.twist.twist.linear.x, f("vx")) && close(o.twist.twist.angular.z, f("wz")));
        let cov: Vec<f64> = w["cov"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        for (k, c) in cov.iter().enumerate() {
            assert!(close(o.pose.covariance[k], *c));
            assert!(close(o.twist.covariance[k], 2.0 * c));
        }
    }
    let imu: Vec<(f64, Imu)> = bag.decode("/imu/data").unwrap();
    for ((_, m), w) in imu.iter().zip(expected["imu"].as_array().unwrap()) {
        assert!(close(
            m.header.stamp.as_secs_f64(),
            w["t"].as_f64().unwrap()
        ));
        assert!(close(m.angular_velocity.z, w["wz"].as_f64().unwrap()));
        assert!(close(m.linear_acceleration.z, w["az"].as_f64().unwrap()));
        assert_eq!(m.orientation_covariance[0], -1.0, "orientation absent");
        assert_eq!(m.header.frame_id, "imu_link");
    }
    let joints: Vec<(f64, JointState)> = bag.decode("/joint_states").unwrap();
    for ((_, j), w) in joints.iter().zip(expected["joints"].as_array().unwrap()) {
        assert_eq!(j.name, ["left_wheel", "right_wheel"]);
        assert!(close(j.position[0], w[0].as_f64().unwrap()));
        assert!(close(j.position[1], w[1].as_f64().unwrap()));
        assert!(j.velocity.is_empty() && j.effort.is_empty());
    }
    let tf: Vec<(f64, TfMessage)> = bag.decode("/tf_static").unwrap();
    let t = &tf[0].1.transforms[0];
    let w = &expected["tf_static"][0];
    assert_eq!(
        (t.header.frame_id.as_str(), t.child_frame_id.as_str()),
        ("base_link", "imu_link")
    );
    let got = [
        t.translation.x,
        t.translation.y,
        t.translation.z,
        t.rotation.x,
        t.rotation.y,
        t.rotation.z,
        t.rotation.w,
    ];
    for (k, g) in got.iter().enumerate() {
        assert!(close(*g, w[k].as_f64().unwrap()));
    }
    // Asking for the wrong type names both.
    let e = bag
        .decode::<Imu>("/wheel/odometry")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("nav_msgs/msg/Odometry") && e.contains("sensor_msgs/msg/Imu"),
        "{e}"
    );
}

/// One message of every type, with values that exercise alignment (strings of every length
/// mod 4, empty sequences, f32 after strings).
fn write_every_type(path: &std::path::Path) {
    let mut bag = BagWriter::create(path).unwrap();
    let mut odom = Odometry {
        header: Header::new(1.25, "odom"),
        child_frame_id: "base".into(),
        ..Odometry::default()
    };
    odom.pose.pose.position = Vector3::new(1.0, -2.0, 0.5);
    odom.pose.pose.orientation = Quaternion::from_yaw(0.3);
    odom.twist.twist.linear.x = 0.75;
    odom.twist.twist.angular.z = -0.1;
    for (k, (p, t)) in odom
        .pose
        .covariance
        .iter_mut()
        .zip(odom.twist.covariance.iter_mut())
        .enumerate()
    {
        *p = k as f64 * 0.5;
        *t = -(k as f64);
    }
    bag.write("/odometry/filtered", 1.25, &odom).unwrap();
    let mut pose = PoseWithCovarianceStamped {
        header: Header::new(1.5, "map"),
        ..Default::default()
    };
    pose.pose.pose.position.x = 3.0;
    pose.pose.covariance[7] = 0.25;
    bag.write("/vio/pose", 1.5, &pose).unwrap();
    let mut twist = TwistWithCovarianceStamped {
        header: Header::new(1.5, "ab"),
        ..Default::default()
    };
    twist.twist.twist.linear.y = 0.125;
    twist.twist.covariance[35] = 9.0;
    bag.write("/vio/twist", 1.5, &twist).unwrap();
    let imu = Imu {
        header: Header::new(1.75, "imu_link"),
        orientation: Quaternion::from_yaw(-0.5),
        orientation_covariance: [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        angular_velocity: Vector3::new(0.1, 0.2, 0.3),
        angular_velocity_covariance: [1e-4; 9],
        linear_acceleration: Vector3::new(0.0, 0.0, 9.81),
        linear_acceleration_covariance: [1e-2; 9],
    };
    bag.write("/imu", 1.75, &imu).unwrap();
    let image = Image {
        header: Header::new(2.0, "cam0"),
        height: 2,
        width: 3,
        encoding: "mono8".into(),
        is_bigendian: 0,
        step: 3,
        data: vec![1, 2, 3, 4, 5, 255],
    };
    bag.write("/cam0/image_raw", 2.0, &image).unwrap();
    let jpeg = CompressedImage {
        header: Header::new(2.0, "cam0"),
        format: "jpeg".into(),
        data: vec![0xff, 0xd8, 0xff],
    };
    bag.write("/cam0/image_raw/compressed", 2.0, &jpeg).unwrap();
    let joints = JointState {
        header: Header::new(2.25, ""),
        name: vec!["left".into(), "right_wheel".into()],
        position: vec![1.5, -2.5],
        velocity: vec![],
        effort: vec![0.5],
    };
    bag.write("/joint_states", 2.25, &joints).unwrap();
    let tf = TfMessage {
        transforms: vec![
            TransformStamped {
                header: Header::new(2.5, "odom"),
                child_frame_id: "base_link".into(),
                translation: Vector3::new(1.0, 2.0, 0.0),
                rotation: Quaternion::from_yaw(1.0),
            },
            TransformStamped {
                header: Header::new(2.5, "map"),
                child_frame_id: "odom".into(),
                ..Default::default()
            },
        ],
    };
    bag.declare::<TfMessage>("/tf_static", Some(ros2_bag::bag::LATCHED_QOS))
        .unwrap();
    bag.write("/tf_static", 2.5, &tf).unwrap();
    let path_msg = Path {
        header: Header::new(2.75, "map"),
        poses: (0..3)
            .map(|k| PoseStamped {
                header: Header::new(2.75 + 0.1 * k as f64, "map"),
                pose: Pose {
                    position: Vector3::new(k as f64, 0.0, 0.0),
                    orientation: Quaternion::IDENTITY,
                },
            })
            .collect(),
    };
    bag.write("/nmpc/predicted_path", 2.75, &path_msg).unwrap();
    let cmd = AckermannDriveStamped {
        header: Header::new(3.0, "base_link"),
        steering_angle: 0.25,
        steering_angle_velocity: -0.5,
        speed: 0.75,
        acceleration: 0.0,
        jerk: 0.0,
    };
    bag.write("/cmd", 3.0, &cmd).unwrap();
    let diag = DiagnosticArray {
        header: Header::new(3.25, ""),
        status: vec![DiagnosticStatus {
            level: Level::Warn,
            name: "ekf".into(),
            message: "degraded".into(),
            hardware_id: "".into(),
            values: vec![
                ("health".into(), "degraded".into()),
                ("nis".into(), "3.5".into()),
            ],
        }],
    };
    bag.write("/diagnostics", 3.25, &diag).unwrap();
    bag.finish().unwrap();
}

fn python() -> Option<String> {
    match std::env::var("EVKIT_PYTHON") {
        Ok(p) if !p.is_empty() => Some(p),
        _ => {
            assert!(
                std::env::var_os("CI").is_none(),
                "EVKIT_PYTHON is not set: .ci/run makes the Python peer's virtual environment"
            );
            println!(
                "skipped: set EVKIT_PYTHON to a Python with mcap-ros2-support to decode with the Python peer"
            );
            None
        }
    }
}

#[test]
fn python_reader_decodes_every_type() {
    let Some(py) = python() else { return };
    let path = std::env::temp_dir().join(format!("ros2-bag-peer-{}.mcap", std::process::id()));
    write_every_type(&path);
    let out = std::process::Command::new(&py)
        .arg(root().join("tests/peer/decode.py"))
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 11, "every message decoded");
    let by = |topic: &str| {
        lines
            .iter()
            .find(|l| l["topic"] == topic)
            .unwrap_or_else(|| panic!("{topic}"))
    };
    let f = |v: &Value| v.as_f64().unwrap();
    let o = &by("/odometry/filtered");
    assert_eq!(o["type"], "nav_msgs/msg/Odometry");
    assert_eq!(o["log_time"], 1_250_000_000u64);
    let m = &o["msg"];
    assert_eq!(m["header"]["stamp"]["sec"], 1);
    assert_eq!(m["header"]["stamp"]["nanosec"], 250_000_000);
    assert_eq!(m["header"]["frame_id"], "odom");
    assert_eq!(m["child_frame_id"], "base");
    assert_eq!(f(&m["pose"]["pose"]["position"]["y"]), -2.0);
    assert!(close(
        f(&m["pose"]["pose"]["orientation"]["z"]),
        (0.15f64).sin()
    ));
    assert_eq!(f(&m["pose"]["covariance"][35]), 17.5);
    assert_eq!(f(&m["twist"]["covariance"][1]), -1.0);
    assert_eq!(f(&m["twist"]["twist"]["angular"]["z"]), -0.1);
    assert_eq!(f(&by("/vio/pose")["msg"]["pose"]["covariance"][7]), 0.25);
    assert_eq!(by("/vio/twist")["msg"]["header"]["frame_id"], "ab");
    assert_eq!(f(&by("/vio/twist")["msg"]["twist"]["covariance"][35]), 9.0);
    let imu = &by("/imu")["msg"];
    assert_eq!(f(&imu["orientation_covariance"][0]), -1.0);
    assert_eq!(f(&imu["angular_velocity"]["z"]), 0.3);
    assert_eq!(f(&imu["linear_acceleration_covariance"][8]), 1e-2);
    let img = &by("/cam0/image_raw")["msg"];
    assert_eq!(
        (
            img["height"].as_u64(),
            img["width"].as_u64(),
            img["step"].as_u64()
        ),
        (Some(2), Some(3), Some(3))
    );
    assert_eq!(img["encoding"], "mono8");
    assert_eq!(img["data"], serde_json::json!([1, 2, 3, 4, 5, 255]));
    assert_eq!(by("/cam0/image_raw/compressed")["msg"]["format"], "jpeg");
    let js = &by("/joint_states")["msg"];
    assert_eq!(js["name"], serde_json::json!(["left", "right_wheel"]));
    assert_eq!(js["position"], serde_json::json!([1.5, -2.5]));
    assert_eq!(js["effort"], serde_json::json!([0.5]));
    let tf = &by("/tf_static")["msg"]["transforms"];
    assert_eq!(tf[1]["child_frame_id"], "odom");
    assert!(close(
        f(&tf[0]["transform"]["rotation"]["w"]),
        (0.5f64).cos()
    ));
    assert_eq!(f(&tf[0]["transform"]["translation"]["y"]), 2.0);
    let path_msg = &by("/nmpc/predicted_path")["msg"];
    assert_eq!(path_msg["poses"].as_array().unwrap().len(), 3);
    assert_eq!(f(&path_msg["poses"][2]["pose"]["position"]["x"]), 2.0);
    let cmd = &by("/cmd")["msg"];
    assert_eq!(f(&cmd["drive"]["steering_angle"]), 0.25);
    assert_eq!(f(&cmd["drive"]["steering_angle_velocity"]), -0.5);
    assert_eq!(f(&cmd["drive"]["speed"]), 0.75);
    let d = &by("/diagnostics")["msg"]["status"][0];
    assert_eq!(d["level"].as_u64(), Some(1));
    assert_eq!(d["name"], "ekf");
    assert_eq!(d["values"][1]["key"], "nis");
    assert_eq!(d["values"][1]["value"], "3.5");
    std::fs::remove_file(&path).ok();
}

/// A bag cut short keeps every message before the cut and says where the damage is.
#[test]
fn a_truncated_bag_keeps_what_came_before() {
    let path = std::env::temp_dir().join(format!("ros2-bag-cut-{}.mcap", std::process::id()));
    let mut bag = BagWriter::create(&path).unwrap();
    // 40 incompressible 64 KiB images: several MCAP chunks.
    let mut seed = 12345u64;
    for k in 0..40 {
        let t = k as f64 * 0.05;
        let data: Vec<u8> = (0..65536)
            .map(|_| {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (seed >> 56) as u8
            })
            .collect();
        let image = Image {
            header: Header::new(t, "cam0"),
            height: 256,
            width: 256,
            encoding: "mono8".into(),
            is_bigendian: 0,
            step: 256,
            data,
        };
        bag.write("/cam0/image_raw", t, &image).unwrap();
    }
    bag.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let whole = ros2_bag::bag::parse_bag(&bytes, "whole");
    assert!(whole.damage.is_none());
    assert_eq!(whole.messages.len(), 40);
    let mut counts = Vec::new();
    for cut in [20, bytes.len() / 4, bytes.len() / 2, bytes.len() * 3 / 4] {
        let part = ros2_bag::bag::parse_bag(&bytes[..cut], "cut");
        let damage = part.damage.as_ref().expect("damage reported");
        assert!(damage.to_string().contains("broken after"), "{damage}");
        // Whatever was read is a prefix of the whole run, unchanged.
        for (a, b) in part.messages.iter().zip(&whole.messages) {
            assert_eq!(a, b);
        }
        counts.push(part.messages.len());
    }
    assert_eq!(counts[0], 0);
    assert!(counts.windows(2).all(|w| w[0] <= w[1]), "{counts:?}");
    assert!(counts.iter().any(|&n| n > 0 && n < 40), "{counts:?}");
    std::fs::remove_file(&path).ok();
}
