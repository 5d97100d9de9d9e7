//! The replay tool's command line and output format are a contract: run the built example on
//! robot_localization's test2 run and check its CSV and TUM output.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// `target/<profile>/examples/replay`, built by `cargo test` next to this test's executable.
fn replay_binary() -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let profile_dir = exe.parent()?.parent()?;
    let bin = profile_dir
        .join("examples")
        .join(format!("replay{}", std::env::consts::EXE_SUFFIX));
    bin.exists().then_some(bin)
}

/// The binary, or `None` after saying why not (`cargo test` builds examples; only a custom
/// runner would get here, and never under CI).
fn replay_or_skip() -> Option<PathBuf> {
    let bin = replay_binary();
    if bin.is_none() {
        assert!(std::env::var_os("CI").is_none(), "replay example not built");
        println!("skipped: the replay example binary was not built by this test run");
    }
    bin
}

#[test]
fn replay_tool_writes_the_documented_csv() {
    let Some(bin) = replay_or_skip() else { return };
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let data = root.join("tests/data/test2");
    let tum = std::env::temp_dir().join(format!("ekf-fusion-replay-{}.tum", std::process::id()));
    let out = test2_command(&bin, &data.join("imu_data.csv"))
        .arg("--tum")
        .arg(&tum)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = String::from_utf8(out.stdout).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("t,x,y,z,roll,pitch,yaw,vx,vy,vz,vroll,vpitch,vyaw,ax,ay,az")
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    // One row per message: 3060 odometry + 3061 IMU messages, all fused.
    assert_eq!(rows.len(), 6121);
    assert!(rows.iter().all(|r| r.len() == 16));
    assert!(
        rows.windows(2).all(|w| w[0][0] <= w[1][0]),
        "rows not in time order"
    );
    let last = rows.last().unwrap();
    let expected = [1.0206, 3.4292, 0.7419];
    let err = (0..3)
        .map(|k| (last[k + 1] - expected[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(err < 0.02, "final {:?}", &last[1..4]);
    let tum_text = std::fs::read_to_string(&tum).unwrap();
    let _ = std::fs::remove_file(&tum);
    let tum_rows: Vec<&str> = tum_text.lines().collect();
    assert_eq!(tum_rows.len(), 6121);
    let fields: Vec<f64> = tum_rows[6120]
        .split(' ')
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(fields.len(), 8);
    assert!((fields[1] - last[1]).abs() < 1e-12);
    let qnorm = (4..8).map(|k| fields[k] * fields[k]).sum::<f64>().sqrt();
    assert!((qnorm - 1.0).abs() < 1e-9);

    // A bad input name is refused with a message naming the sensors.
    let out = Command::new(replay_binary().unwrap())
        .arg("--config")
        .arg(root.join("examples/replay/test2-jackal.yaml"))
        .arg("--input")
        .arg("gps0=nothing.csv")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("odom0"));
}

/// One corrupted odometry row (a stamp 10⁶ s ahead) and one absurd velocity: the tool names the
/// file and line of each refusal, and the final position is the clean run's.
#[test]
fn replay_tool_reports_refusals_with_their_line() {
    let Some(bin) = replay_or_skip() else { return };
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let data = root.join("tests/data/test2");
    let odom_text =
        std::fs::read_to_string(data.join("jackal_velocity_controller_odom.csv")).unwrap();
    let mut lines: Vec<String> = odom_text.lines().map(String::from).collect();
    // Line 1001 (1-based): stamp + 10⁶ s. Line 2001: vx = 1e6.
    let mut f: Vec<String> = lines[1000].split(',').map(String::from).collect();
    let stamp: f64 = f[0].parse().unwrap();
    f[0] = format!("{}", stamp + 1e6);
    lines[1000] = f.join(",");
    let mut g: Vec<String> = lines[2000].split(',').map(String::from).collect();
    g[10] = "1e6".into();
    lines[2000] = g.join(",");
    let dir = std::env::temp_dir().join(format!("ekf-fusion-corrupt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("odom.csv");
    std::fs::write(&bad, lines.join("\n") + "\n").unwrap();
    let run = |odom: &PathBuf, extra: &[&str]| {
        let out = run_command(&bin, odom, &data.join("imu_data.csv"))
            .args(extra)
            .output()
            .unwrap();
        assert!(out.status.success());
        let csv = String::from_utf8(out.stdout).unwrap();
        let last: Vec<f64> = csv
            .lines()
            .last()
            .unwrap()
            .split(',')
            .map(|v| v.parse().unwrap())
            .collect();
        (
            nalgebra::Vector3::new(last[1], last[2], last[3]),
            String::from_utf8(out.stderr).unwrap(),
        )
    };
    let (clean, clean_err) = run(&data.join("jackal_velocity_controller_odom.csv"), &[]);
    assert!(clean_err.contains("0 messages refused"), "{clean_err}");
    assert!(
        clean_err.contains("warning"),
        "the file sets no gate: {clean_err}"
    );
    let (got, err) = run(&bad, &["--plausibility"]);
    let name = bad.display().to_string();
    assert!(
        err.contains(&format!("{name}:1001")) && err.contains("ahead of the filter time"),
        "{err}"
    );
    assert!(
        err.contains(&format!("{name}:2001")) && err.contains("speed (m/s) 1000000"),
        "{err}"
    );
    // Only the two corrupted messages are missing from the run.
    let d = (got - clean).norm();
    assert!(d < 0.01, "final position moved {d} m\n{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// The same run as a ROS 2 bag — test2's CSVs written as `nav_msgs/Odometry` and
/// `sensor_msgs/Imu` on the topics its YAML names — gives the CSV path's output exactly, and
/// `--bag-out` holds every row as `/odometry/filtered`.
#[test]
fn replay_tool_reads_a_bag_like_the_csvs() {
    use ekf_fusion::recording::{RecordData, read_csv};
    use ros2_bag::msg;
    let Some(bin) = replay_or_skip() else { return };
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let data = root.join("tests/data/test2");
    let dir = std::env::temp_dir().join(format!("ekf-fusion-bag-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bag_path = dir.join("test2.mcap");
    let mut bag = ros2_bag::BagWriter::create(&bag_path).unwrap();
    let row6 = |m: &nalgebra::Matrix6<f64>| {
        let mut c = [0.0; 36];
        for r in 0..6 {
            for k in 0..6 {
                c[r * 6 + k] = m[(r, k)];
            }
        }
        c
    };
    let row3 = |m: &nalgebra::Matrix3<f64>| {
        let mut c = [0.0; 9];
        for r in 0..3 {
            for k in 0..3 {
                c[r * 3 + k] = m[(r, k)];
            }
        }
        c
    };
    let v = |x: &nalgebra::Vector3<f64>| msg::Vector3::new(x.x, x.y, x.z);
    let q = |x: &nalgebra::Quaternion<f64>| msg::Quaternion {
        x: x.i,
        y: x.j,
        z: x.k,
        w: x.w,
    };
    let odom_csv = "jackal_velocity_controller_odom.csv";
    let text = std::fs::read_to_string(data.join(odom_csv)).unwrap();
    for r in read_csv(odom_csv, &text).unwrap() {
        let RecordData::Odometry(p, t) = r.data else {
            panic!()
        };
        let mut m = msg::Odometry {
            header: msg::Header::new(r.stamp, &r.frame_id),
            child_frame_id: r.child_frame_id.clone().unwrap_or_default(),
            ..Default::default()
        };
        m.pose.pose.position = v(&p.position);
        m.pose.pose.orientation = q(&p.orientation);
        m.pose.covariance = row6(&p.covariance);
        m.twist.twist.linear = v(&t.linear);
        m.twist.twist.angular = v(&t.angular);
        m.twist.covariance = row6(&t.covariance);
        bag.write("/jackal_velocity_controller/odom", r.stamp, &m)
            .unwrap();
    }
    let text = std::fs::read_to_string(data.join("imu_data.csv")).unwrap();
    for r in read_csv("imu_data.csv", &text).unwrap() {
        let RecordData::Imu(i) = r.data else { panic!() };
        let m = msg::Imu {
            header: msg::Header::new(r.stamp, &r.frame_id),
            orientation: q(&i.orientation),
            orientation_covariance: row3(&i.orientation_covariance),
            angular_velocity: v(&i.angular_velocity),
            angular_velocity_covariance: row3(&i.angular_velocity_covariance),
            linear_acceleration: v(&i.linear_acceleration),
            linear_acceleration_covariance: row3(&i.linear_acceleration_covariance),
        };
        bag.write("/imu/data", r.stamp, &m).unwrap();
    }
    bag.finish().unwrap();
    let config = root.join("examples/replay/test2-jackal.yaml");
    let csv = run_command(&bin, &data.join(odom_csv), &data.join("imu_data.csv"))
        .output()
        .unwrap();
    assert!(csv.status.success());
    let out_bag = dir.join("filtered.mcap");
    let from_bag = Command::new(&bin)
        .arg("--config")
        .arg(&config)
        .arg("--bag")
        .arg(&bag_path)
        .arg("--bag-out")
        .arg(&out_bag)
        .output()
        .unwrap();
    assert!(
        from_bag.status.success(),
        "{}",
        String::from_utf8_lossy(&from_bag.stderr)
    );
    assert!(!csv.stdout.is_empty());
    assert!(
        csv.stdout == from_bag.stdout,
        "the bag's output differs from the CSVs'"
    );
    // The output bag: one /odometry/filtered per CSV row, same stamps and positions.
    let rows: Vec<Vec<f64>> = String::from_utf8(csv.stdout)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    let out = ros2_bag::read_bag(&out_bag).unwrap();
    let odom: Vec<(f64, msg::Odometry)> = out.decode("/odometry/filtered").unwrap();
    assert_eq!(odom.len(), rows.len());
    for ((_, o), r) in odom.iter().zip(&rows) {
        assert!((o.header.stamp.as_secs_f64() - r[0]).abs() < 1e-9);
        assert_eq!(o.pose.pose.position.x, r[1]);
        assert_eq!(o.pose.pose.position.y, r[2]);
        assert_eq!(o.header.frame_id, "odom");
        assert_eq!(o.child_frame_id, "base_link");
        assert!(o.pose.covariance[0] > 0.0);
    }
    let tf: Vec<(f64, msg::TfMessage)> = out.decode("/tf").unwrap();
    assert_eq!(tf.len(), rows.len());
    assert!(out.topic("/diagnostics").is_ok() && out.topic("/tf_static").is_ok());
    // A topic of the wrong type is named.
    let bad = Command::new(&bin)
        .arg("--config")
        .arg(&config)
        .arg("--bag")
        .arg(&out_bag)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("none of the YAML's sensor topics"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// The test2 run's files.
fn test2(file: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/test2")
        .join(file)
}

/// The test2 command line (its configuration), odometry read from `odom`, the IMU from `imu`.
fn run_command(bin: &Path, odom: &Path, imu: &Path) -> Command {
    let mut c = Command::new(bin);
    c.arg("--config")
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/replay/test2-jackal.yaml"))
        .arg("--input")
        .arg(format!("odom0={}", odom.display()))
        .arg("--input")
        .arg(format!("imu0={}", imu.display()));
    c
}

/// The test2 command line with the recorded odometry and the IMU read from `imu`.
fn test2_command(bin: &Path, imu: &Path) -> Command {
    run_command(bin, &test2("jackal_velocity_controller_odom.csv"), imu)
}

#[test]
fn a_bad_csv_row_is_reported_and_skipped_and_strict_stops_at_it() {
    let Some(bin) = replay_or_skip() else { return };
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let clean = std::fs::read_to_string(root.join("tests/data/test2/imu_data.csv")).unwrap();
    // Line 5: a word where `qy` belongs; line 9: a row cut short.
    let mut lines: Vec<String> = clean.lines().map(str::to_string).collect();
    let mut f: Vec<&str> = lines[4].split(',').collect();
    f[3] = "oops";
    lines[4] = f.join(",");
    lines[8] = lines[8].split(',').take(4).collect::<Vec<_>>().join(",");
    let bad = std::env::temp_dir().join(format!("ekf-replay-bad-{}.csv", std::process::id()));
    std::fs::write(&bad, lines.join("\n")).unwrap();

    let out = test2_command(&bin, &bad).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let name = bad.display().to_string();
    assert!(
        err.contains(&format!(
            "{name}:5: `qy` = `oops` is not a number; row skipped"
        )),
        "{err}"
    );
    assert!(err.contains(&format!("{name}:9: missing field")), "{err}");
    // Every other row was fused: one output row per message, two fewer than the clean run.
    let clean_out = test2_command(&bin, &test2("imu_data.csv"))
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&clean_out.stdout).lines().count(),
        String::from_utf8_lossy(&out.stdout).lines().count() + 2
    );

    let strict = test2_command(&bin, &bad).arg("--strict").output().unwrap();
    assert_eq!(strict.status.code(), Some(2));
    let err = String::from_utf8_lossy(&strict.stderr);
    assert!(err.contains(":5:") && err.contains("--strict"), "{err}");
    std::fs::remove_file(&bad).ok();
}

#[test]
fn piping_into_head_ends_the_replay_quietly() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    let Some(bin) = replay_or_skip() else { return };
    let mut child = test2_command(&bin, &test2("imu_data.csv"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    {
        let mut reader = BufReader::new(child.stdout.take().unwrap());
        reader.read_line(&mut first).unwrap();
        // The reader is dropped here: the pipe closes with most of the output unread.
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(first.starts_with("t,x,y,z"), "{first}");
    assert!(out.status.success(), "{:?}: {err}", out.status);
    assert!(
        !err.contains("panicked") && !err.contains("Broken pipe"),
        "{err}"
    );
}
