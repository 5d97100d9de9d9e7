//! The `ev-drive` binary as a user runs it: the dry run over real pseudo-terminals, and the
//! refusals to start (a port that does not exist, a misspelt key, a bad value), `--help`, and
//! output into a closed pipe.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::io::{BufRead, Read};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use evkit_apps::drive::dry_run::{EmulatedCar, dry_run_course};
use vehicle_hal::protocol::pcu::Mode;

const EV_DRIVE: &str = env!("CARGO_BIN_EXE_ev-drive");
const SAMPLE: &str = include_str!("../config/ev-drive.toml");

/// A temp folder of this test, removed at the end.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        let p = std::env::temp_dir().join(format!("ev-drive-test-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }

    /// Writes the sample configuration with `from` replaced by `to`.
    fn config(&self, from: &str, to: &str) -> PathBuf {
        assert!(SAMPLE.contains(from), "the sample has `{from}`");
        let p = self.0.join("ev-drive.toml");
        std::fs::write(&p, SAMPLE.replacen(from, to, 1)).unwrap();
        p
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A EuRoC folder of two black ZED-VGA stereo frames and no IMU samples: enough to open.
fn still_euroc(dir: &Path) -> PathBuf {
    let mav0 = dir.join("mav0");
    let yaml = "%YAML:1.0\nT_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]\nrate_hz: 10\nresolution: [672, 376]\ncamera_model: pinhole\nintrinsics: [350.0, 350.0, 336.0, 188.0]\ndistortion_model: radial-tangential\ndistortion_coefficients: [0.0, 0.0, 0.0, 0.0]\n";
    let list = "#timestamp [ns],filename\n1000000000,a.png\n1100000000,b.png\n";
    for cam in ["cam0", "cam1"] {
        let data = mav0.join(cam).join("data");
        std::fs::create_dir_all(&data).unwrap();
        std::fs::write(mav0.join(cam).join("sensor.yaml"), yaml).unwrap();
        std::fs::write(mav0.join(cam).join("data.csv"), list).unwrap();
        for f in ["a.png", "b.png"] {
            image::GrayImage::new(672, 376).save(data.join(f)).unwrap();
        }
    }
    std::fs::create_dir_all(mav0.join("imu0")).unwrap();
    std::fs::write(
        mav0.join("imu0/data.csv"),
        "#timestamp [ns],wx,wy,wz,ax,ay,az\n",
    )
    .unwrap();
    mav0
}

/// A configuration for the emulated car's ports, the still folder, no IMU, a short start, and
/// the sample's line `from` replaced by `to`.
fn emulated_config(dir: &Scratch, car: &EmulatedCar, (from, to): (&str, &str)) -> PathBuf {
    assert!(SAMPLE.contains(from), "the sample has `{from}`");
    let mav0 = still_euroc(&dir.0);
    let text = SAMPLE
        .replacen(
            "port = \"/dev/ttyUSB0\"",
            &format!("port = \"{}\"", car.pcu_port()),
            1,
        )
        .replacen(
            "port = \"/dev/ttyACM0\"",
            &format!("port = \"{}\"", car.encoder_port()),
            1,
        )
        .replacen(
            "folder = \"/data/ev-drive/mav0\"",
            &format!("folder = \"{}\"", mav0.display()),
            1,
        )
        .replacen("source = \"auto\"", "source = \"none\"", 1)
        .replacen(from, to, 1)
        .replacen(
            "out = \"ev-drive-run\"",
            &format!("out = \"{}\"", dir.0.join("run").display()),
            1,
        )
        .replacen("start_delay = 2.0", "start_delay = 0.5", 1)
        .replacen("vio_timeout = 10.0", "vio_timeout = 0.5", 1);
    let p = dir.0.join("ev-drive.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn ev_drive(args: &[&str]) -> (Output, Duration) {
    let start = Instant::now();
    let out = Command::new(EV_DRIVE)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("ev-drive runs");
    (out, start.elapsed())
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// The number after `word` in `s` (`drove 8.70 m` → 8.70).
fn number_after(s: &str, word: &str) -> f64 {
    let i = s.find(word).unwrap_or_else(|| panic!("`{word}` in:\n{s}")) + word.len();
    s[i..]
        .split_whitespace()
        .next()
        .and_then(|w| w.parse().ok())
        .unwrap_or_else(|| panic!("a number after `{word}` in:\n{s}"))
}

#[test]
fn the_dry_run_engages_drives_and_stops_over_real_pseudo_terminals() {
    let dir = Scratch::new("dry-run");
    let out_dir = dir.0.join("run");
    let bag = dir.0.join("run.mcap");
    let (out, _) = ev_drive(&[
        "--dry-run",
        "--quiet",
        "--out",
        out_dir.to_str().unwrap(),
        "--bag",
        bag.to_str().unwrap(),
    ]);
    let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
    assert!(
        out.status.success(),
        "exit {:?}\nstdout:\n{stdout}\nstderr:\n{stderr}",
        out.status
    );
    // The report: over pseudo-terminals, engaged, drove most of the 8.6 m path, stopped.
    assert!(
        stdout.contains("over pseudo-terminals: PCU /dev/pts/"),
        "{stdout}"
    );
    assert!(stdout.contains("engaged at"), "{stdout}");
    let driven = number_after(&stdout, "drove");
    assert!(
        driven > 5.0,
        "the emulated car drove {driven} m:\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("stopped and disengaged"), "{stdout}");
    assert!(stdout.contains("the emulated car at rest"), "{stdout}");
    assert!(stderr.contains("PCU link up"), "{stderr}");
    // The run folder, as the simulation writes it.
    let log = std::fs::read_to_string(out_dir.join("log.csv")).expect("log.csv");
    let mut lines = log.lines();
    assert_eq!(lines.next(), Some(evkit_apps::record::LOG_HEADER));
    assert!(lines.count() > 50, "a row per control step");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
            .expect("summary.json is JSON");
    assert_eq!(summary["mode"], "dry-run");
    assert_eq!(summary["end"], "completed");
    assert_eq!(summary["commands_in_bounds"], true);
    assert!(summary["commands_sent"].as_u64().unwrap() > 30);
    assert_eq!(summary["stop"]["acknowledged"], true);
    assert!(summary["distance_m"].as_f64().unwrap() > 5.0);
    assert!(
        summary["timing"]["frontend"]["calls"].as_u64().unwrap() > 10,
        "the VIO ran"
    );
    // The run as a ROS 2 bag: every topic of a real drive (no ground truth), decodable.
    let bag = ros2_bag::read_bag(&bag).expect("the bag");
    assert!(bag.damage.is_none(), "{:?}", bag.damage);
    use ros2_bag::msg;
    let filtered: Vec<(f64, msg::Odometry)> = bag.decode("/odometry/filtered").unwrap();
    assert!(filtered.len() > 100, "{}", filtered.len());
    assert!(filtered.windows(2).all(|w| w[0].0 <= w[1].0));
    assert_eq!(filtered[0].1.header.frame_id, "odom");
    let cmds: Vec<(f64, msg::AckermannDriveStamped)> = bag.decode("/cmd").unwrap();
    assert!(cmds.iter().any(|(_, c)| c.speed > 0.1));
    assert!(
        bag.decode::<msg::Odometry>("/odometry/wheel")
            .unwrap()
            .len()
            > 100
    );
    assert!(
        !bag.decode::<msg::Odometry>("/odometry/vio")
            .unwrap()
            .is_empty()
    );
    assert!(!bag.decode::<msg::Imu>("/imu").unwrap().is_empty());
    assert!(
        !bag.decode::<msg::Path>("/nmpc/predicted_path")
            .unwrap()
            .is_empty()
    );
    let diag: Vec<(f64, msg::DiagnosticArray)> = bag.decode("/diagnostics").unwrap();
    assert!(diag.iter().any(|(_, d)| {
        d.status
            .iter()
            .any(|s| s.name == "pcu" && s.message == "autonomous")
    }));
    assert!(
        bag.topic("/ground_truth").is_err(),
        "no truth on a real drive"
    );
}

#[test]
fn a_port_that_does_not_exist_is_refused_at_once_naming_it() {
    let dir = Scratch::new("bad-port");
    let config = dir.config("port = \"/dev/ttyUSB0\"", "port = \"/dev/does-not-exist\"");
    let (out, took) = ev_drive(&["--config", config.to_str().unwrap(), "--quiet"]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("/dev/does-not-exist"), "{stderr}");
    assert!(stderr.contains("PCU port"), "{stderr}");
    assert!(
        stderr.to_lowercase().contains("no such file"),
        "the OS error: {stderr}"
    );
    assert!(took < Duration::from_secs(3), "refused after {took:?}");
}

#[test]
fn a_fatal_error_stops_and_disengages_before_exiting() {
    // The PCU answers; the encoder board stays silent: fatal after run.encoder_timeout.
    let car = EmulatedCar::start(Default::default(), dry_run_course(), 3, false).unwrap();
    let dir = Scratch::new("fatal");
    let config = emulated_config(
        &dir,
        &car,
        ("encoder_timeout = 3.0", "encoder_timeout = 1.0"),
    );
    let (out, took) = ev_drive(&["--config", config.to_str().unwrap(), "--quiet"]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("VIO is off"),
        "no IMU, said at start-up: {stderr}"
    );
    assert!(stderr.contains("PCU link up"), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "fatal: encoder board port {}: no frame within 1 s",
            car.encoder_port()
        )),
        "{stderr}"
    );
    assert!(
        stderr.contains("STOP sent, disengaged: the PCU acknowledged"),
        "{stderr}"
    );
    assert!(took < Duration::from_secs(10), "{took:?}");
    let summary = std::fs::read_to_string(dir.0.join("run/summary.json")).unwrap();
    assert!(summary.contains("\"end\": \"fatal\""), "{summary}");
    let report = car.finish().unwrap();
    assert!(!report.engaged, "it never engaged without odometry");
    assert_eq!(report.final_mode, Mode::Standby);
    assert!(
        report.pcu_messages > 3,
        "heartbeats, STOP and disengage reached the PCU"
    );
}

#[test]
fn ctrl_c_stops_and_disengages_the_moving_car() {
    let car = EmulatedCar::start(Default::default(), dry_run_course(), 4, true).unwrap();
    let dir = Scratch::new("ctrl-c");
    let config = emulated_config(&dir, &car, ("# duration = 120.0", "duration = 60.0"));
    let mut child = Command::new(EV_DRIVE)
        .args(["--config", config.to_str().unwrap(), "--quiet"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Read stderr until the car has engaged, let it drive, then press Ctrl-C.
    let (tx, rx) = std::sync::mpsc::channel();
    let stderr = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut all = String::new();
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            if line.contains("engaged at") {
                let _ = tx.send(());
            }
            all.push_str(&line);
            all.push('\n');
        }
        all
    });
    let engaged = rx.recv_timeout(Duration::from_secs(15)).is_ok();
    // The speed profile starts gently: after 2.5 s the car is rolling.
    std::thread::sleep(Duration::from_millis(2500));
    let pid = child.id().to_string();
    let killed = Command::new("kill").args(["-INT", &pid]).status().unwrap();
    let status = child.wait().unwrap();
    let stderr = reader.join().unwrap();
    assert!(engaged && killed.success(), "{stderr}");
    assert_eq!(status.code(), Some(130), "{stderr}");
    assert!(
        stderr.contains("interrupted (Ctrl-C): sending STOP and disengaging"),
        "{stderr}"
    );
    assert!(
        stderr.contains("STOP sent, disengaged: the PCU acknowledged"),
        "{stderr}"
    );
    let report = car.finish().unwrap();
    assert!(
        report.engaged && report.distance_m > 0.05,
        "it drove: {report:?}"
    );
    assert_eq!(report.final_mode, Mode::Standby);
    assert!(
        report.final_speed.abs() < 0.005,
        "at rest after the stop: {report:?}"
    );
    let summary = std::fs::read_to_string(dir.0.join("run/summary.json")).unwrap();
    assert!(summary.contains("\"end\": \"interrupted\""), "{summary}");
}

#[test]
fn a_misspelt_key_and_a_bad_value_are_refused_naming_the_key() {
    let dir = Scratch::new("bad-config");
    let config = dir.config("wheel_radius_left = 0.27", "whel_radius_left = 0.27");
    let (out, _) = ev_drive(&["--config", config.to_str().unwrap()]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("whel_radius_left"), "{stderr}");
    assert!(stderr.contains("unknown field"), "{stderr}");

    let config = dir.config("wheel_radius_left = 0.27", "wheel_radius_left = -0.27");
    let (out, _) = ev_drive(&["--config", config.to_str().unwrap()]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("`vehicle.wheel_radius_left` = -0.27"),
        "{stderr}"
    );
    assert!(stderr.contains("must be"), "why: {stderr}");

    let config = dir.config("source = \"auto\"", "source = \"ellipse2-n\"");
    let (out, _) = ev_drive(&["--config", config.to_str().unwrap()]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("imu.source") && stderr.contains("not implemented"),
        "{stderr}"
    );
}

#[test]
fn the_shipped_sample_configuration_is_valid() {
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/ev-drive.toml");
    let (out, _) = ev_drive(&["--check", "--config", sample.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("configuration OK"));
    let (out, _) = ev_drive(&[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("--config"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn help_says_what_it_does_and_output_survives_a_closed_pipe() {
    let (out, _) = ev_drive(&["--help"]);
    let help = text(&out.stdout);
    assert!(out.status.success());
    for words in [
        "Drives the paper's car",
        "--dry-run",
        "--config",
        "STOP",
        "Exit status",
    ] {
        assert!(help.contains(words), "`{words}` in:\n{help}");
    }
    // `ev-drive --help | head -1`, and the same for --check: the reader goes away first.
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/ev-drive.toml");
    for args in [
        vec!["--help"],
        vec!["--check", "--config", sample.to_str().unwrap()],
    ] {
        let mut child = Command::new(EV_DRIVE)
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let status = child.wait().unwrap();
        let mut stderr = String::new();
        child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut stderr)
            .unwrap();
        assert!(status.success(), "{args:?}: {status:?} {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}
