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
