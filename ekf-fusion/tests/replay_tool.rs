//! The replay tool's command line and output format are a contract: run the built example on
//! robot_localization's test2 run and check its CSV and TUM output.

use std::path::PathBuf;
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

#[test]
fn replay_tool_writes_the_documented_csv() {
    let Some(bin) = replay_binary() else {
        // `cargo test` builds examples; only a custom runner would get here.
        assert!(std::env::var_os("CI").is_none(), "replay example not built");
        println!("skipped: the replay example binary was not built by this test run");
        return;
    };
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let data = root.join("tests/data/test2");
    let tum = std::env::temp_dir().join(format!("ekf-fusion-replay-{}.tum", std::process::id()));
    let out = Command::new(bin)
        .arg("--config")
        .arg(root.join("examples/replay/test2-jackal.yaml"))
        .arg("--input")
        .arg(format!(
            "odom0={}",
            data.join("jackal_velocity_controller_odom.csv").display()
        ))
        .arg("--input")
        .arg(format!("imu0={}", data.join("imu_data.csv").display()))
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
    let Some(bin) = replay_binary() else {
        assert!(std::env::var_os("CI").is_none(), "replay example not built");
        println!("skipped: the replay example binary was not built by this test run");
        return;
    };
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
        let out = Command::new(&bin)
            .arg("--config")
            .arg(root.join("examples/replay/test2-jackal.yaml"))
            .arg("--input")
            .arg(format!("odom0={}", odom.display()))
            .arg("--input")
            .arg(format!("imu0={}", data.join("imu_data.csv").display()))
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
        err.contains(&format!("{name} line 1001")) && err.contains("ahead of the filter time"),
        "{err}"
    );
    assert!(
        err.contains(&format!("{name} line 2001")) && err.contains("speed (m/s) 1000000"),
        "{err}"
    );
    // Only the two corrupted messages are missing from the run.
    let d = (got - clean).norm();
    assert!(d < 0.01, "final position moved {d} m\n{err}");
    std::fs::remove_dir_all(&dir).ok();
}
