//! The run's ROS 2 bag, decoded by a reader nobody here wrote — Foxglove's Python
//! `mcap-ros2-support`, through `ros2-bag/tests/peer/decode.py`, which parses the bag's own
//! schemas — and compared with the run's own log: every topic decodes, and the ground truth,
//! the fused and wheel estimates (through `/tf_static`'s `map → odom`), the commands and the PCU
//! mode say what `log.csv` says at the same stamps.
//!
//! Needs `EVKIT_PYTHON` (set by `.ci/run`, which makes the virtual environment); without it the
//! test fails under CI and prints one line elsewhere.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use evkit_apps::course::Course;
use evkit_apps::sim::{self, SimOptions, VisionMode};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::PathBuf;

fn python() -> Option<String> {
    match std::env::var("EVKIT_PYTHON") {
        Ok(p) if !p.is_empty() => Some(p),
        _ => {
            assert!(
                std::env::var_os("CI").is_none(),
                "EVKIT_PYTHON is not set: .ci/run makes the Python peer's virtual environment"
            );
            println!(
                "skipped: set EVKIT_PYTHON to a Python with mcap-ros2-support to decode the run's bag"
            );
            None
        }
    }
}

fn yaw(q: &Value) -> f64 {
    let f = |k: &str| q[k].as_f64().unwrap();
    (2.0 * (f("w") * f("z") + f("x") * f("y")))
        .atan2(1.0 - 2.0 * (f("y") * f("y") + f("z") * f("z")))
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

#[test]
fn a_python_reader_decodes_the_run_and_agrees_with_its_log() {
    let Some(py) = python() else { return };
    let dir = std::env::temp_dir().join(format!("evkit-bag-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bag = dir.join("run.mcap");
    let mut options = SimOptions::new(Course::builtin(), 3, VisionMode::Features).unwrap();
    options.duration = Some(15.0);
    options.bag = Some(bag.clone());
    let record = sim::run(&options, &mut |_, _| {}).unwrap();
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../ros2-bag/tests/peer/decode.py");
    let out = std::process::Command::new(&py)
        .arg(script)
        .arg(&bag)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut topics: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    for line in String::from_utf8(out.stdout).unwrap().lines() {
        let v: Value = serde_json::from_str(line).unwrap();
        topics
            .entry(v["topic"].as_str().unwrap().to_string())
            .or_default()
            .push(v);
    }
    for t in [
        "/odometry/filtered",
        "/odometry/wheel",
        "/odometry/vio",
        "/ground_truth",
        "/imu",
        "/tf",
        "/tf_static",
        "/nmpc/predicted_path",
        "/cmd",
        "/diagnostics",
    ] {
        assert!(topics.get(t).is_some_and(|m| !m.is_empty()), "no {t}");
    }
    let stamp = |m: &Value| {
        let s = &m["msg"]["header"]["stamp"];
        s["sec"].as_f64().unwrap() + 1e-9 * s["nanosec"].as_f64().unwrap()
    };
    let at = |topic: &str, t: f64| -> Option<&Value> {
        topics[topic].iter().find(|m| (stamp(m) - t).abs() < 1e-6)
    };
    // map → odom from /tf_static.
    let statics = &topics["/tf_static"][0]["msg"]["transforms"];
    let map_odom = statics
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["header"]["frame_id"] == "map" && t["child_frame_id"] == "odom")
        .expect("map → odom");
    let (ox, oy, oyaw) = (
        map_odom["transform"]["translation"]["x"].as_f64().unwrap(),
        map_odom["transform"]["translation"]["y"].as_f64().unwrap(),
        yaw(&map_odom["transform"]["rotation"]),
    );
    let to_map = |x: f64, y: f64, a: f64| {
        let (s, c) = oyaw.sin_cos();
        (ox + c * x - s * y, oy + s * x + c * y, wrap(oyaw + a))
    };
    let (mut truths, mut fused, mut wheels, mut cmds) = (0, 0, 0, 0);
    for row in &record.rows {
        if let Some(m) = at("/ground_truth", row.t) {
            let p = &m["msg"]["pose"]["pose"];
            assert_eq!(m["msg"]["header"]["frame_id"], "map");
            assert!((p["position"]["x"].as_f64().unwrap() - row.truth.x).abs() < 1e-9);
            assert!((p["position"]["y"].as_f64().unwrap() - row.truth.y).abs() < 1e-9);
            assert!(wrap(yaw(&p["orientation"]) - row.truth.yaw).abs() < 1e-9);
            truths += 1;
        }
        if row.fused.x.is_finite()
            && let Some(m) = at("/odometry/filtered", row.t)
        {
            let p = &m["msg"]["pose"]["pose"];
            assert_eq!(m["msg"]["header"]["frame_id"], "odom");
            assert_eq!(m["msg"]["child_frame_id"], "base_link");
            let (x, y, a) = to_map(
                p["position"]["x"].as_f64().unwrap(),
                p["position"]["y"].as_f64().unwrap(),
                yaw(&p["orientation"]),
            );
            assert!(
                (x - row.fused.x).abs() < 1e-6,
                "t {}: {x} vs {}",
                row.t,
                row.fused.x
            );
            assert!((y - row.fused.y).abs() < 1e-6);
            assert!(wrap(a - row.fused.yaw).abs() < 1e-6);
            let cov = &m["msg"]["pose"]["covariance"];
            assert!(cov[0].as_f64().unwrap() > 0.0 && cov[35].as_f64().unwrap() > 0.0);
            fused += 1;
        }
        if let Some(m) = topics["/odometry/wheel"]
            .iter()
            .rev()
            .find(|m| stamp(m) <= row.t + 1e-9)
            && (stamp(m) - row.t).abs() < 1e-6
        {
            let p = &m["msg"]["pose"]["pose"];
            let (x, y, _) = to_map(
                p["position"]["x"].as_f64().unwrap(),
                p["position"]["y"].as_f64().unwrap(),
                0.0,
            );
            assert!((x - row.wheel.x).abs() < 1e-6 && (y - row.wheel.y).abs() < 1e-6);
            wheels += 1;
        }
        if row.command.0.is_finite() {
            let m = at("/cmd", row.t).expect("a command at every step that sent one");
            let d = &m["msg"]["drive"];
            assert!((d["speed"].as_f64().unwrap() - row.command.0).abs() < 1e-6);
            assert!((d["steering_angle"].as_f64().unwrap() - row.command.1).abs() < 1e-6);
            cmds += 1;
        }
        if let Some(m) = at("/diagnostics", row.t) {
            let pcu = m["msg"]["status"]
                .as_array()
                .unwrap()
                .iter()
                .find(|s| s["name"] == "pcu");
            if let Some(pcu) = pcu {
                assert_eq!(pcu["message"], row.pcu_mode, "t {}", row.t);
            }
        }
    }
    assert!(
        truths >= record.rows.len() - 1,
        "{truths} of {}",
        record.rows.len()
    );
    assert!(
        fused > 100 && wheels > 100 && cmds > 80,
        "{fused} {wheels} {cmds}"
    );
    // The IMU at 100 Hz with its frame; the path in map with the horizon's 11 poses.
    let imu = &topics["/imu"];
    assert!(imu.len() >= 1400, "{}", imu.len());
    assert_eq!(imu[0]["msg"]["header"]["frame_id"], "imu_link");
    assert_eq!(
        imu[0]["msg"]["orientation_covariance"][0].as_f64(),
        Some(-1.0)
    );
    let path = &topics["/nmpc/predicted_path"][0]["msg"];
    assert_eq!(path["header"]["frame_id"], "map");
    assert_eq!(path["poses"].as_array().unwrap().len(), 11);
    std::fs::remove_dir_all(&dir).ok();
}
