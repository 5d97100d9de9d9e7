//! The tools as a user meets them, run as built by `cargo test` (`target/<profile>/examples/`):
//! `--help` says what each does, each survives `| head` (a closed stdout ends it quietly with
//! exit 0), bad CSV rows are reported with file, line and reason and skipped (`--strict`: exit
//! 2), `ate` warns on a degenerate alignment, and the `euroc` runner runs on the committed sample
//! sequence (checked against its ground truth).

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

/// `target/<profile>/examples/<name>`, or `None` after saying why (only a custom runner that
/// did not build the examples gets there, never CI).
fn tool(name: &str) -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let bin = exe
        .parent()?
        .parent()?
        .join("examples")
        .join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    if !bin.exists() {
        assert!(std::env::var_os("CI").is_none(), "{name} example not built");
        println!("skipped: the {name} example was not built by this test run");
        return None;
    }
    Some(bin)
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn sample() -> PathBuf {
    root().join("examples/data/sim/mav0")
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("msckf-tools-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(bin: &Path, args: &[&str]) -> Output {
    Command::new(bin).args(args).output().unwrap()
}

/// Starts `bin`, reads the first line of its stdout (or none with `first_line == false`),
/// closes the pipe, and returns the exit status and stderr.
fn head(bin: &Path, args: &[&str], first_line: bool) -> (std::process::ExitStatus, String) {
    let mut child = Command::new(bin)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    if first_line {
        let mut line = String::new();
        BufReader::new(stdout).read_line(&mut line).unwrap();
        assert!(!line.is_empty(), "{}: no output", bin.display());
    } else {
        drop(stdout);
    }
    let out = child.wait_with_output().unwrap();
    (
        out.status,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn help_says_what_each_tool_does() {
    let crate_description = "an MSCKF with observability-constrained EKF";
    for (name, phrase) in [
        ("ate", "trajectory error of an estimate against a reference"),
        (
            "euroc",
            "Stereo visual-inertial odometry (FAST/KLT front end + MSCKF)",
        ),
        ("fast_corners", "corners of a"),
        ("klt_track", "to the next"),
        (
            "sample_sequence",
            "Renders a small moving stereo-inertial sequence",
        ),
    ] {
        let Some(bin) = tool(name) else { continue };
        for flag in ["-h", "--help"] {
            let out = run(&bin, &[flag]);
            let text = String::from_utf8_lossy(&out.stdout);
            assert!(out.status.success(), "{name} {flag}");
            assert!(text.contains(phrase), "{name} {flag}: {text}");
            assert!(!text.contains(crate_description), "{name} {flag}: {text}");
        }
        let long = String::from_utf8_lossy(&run(&bin, &["--help"]).stdout).into_owned();
        assert!(
            long.contains("Example"),
            "{name}: no usage example in --help"
        );
    }
}

/// Writes a TUM file of `poses` `(t, x, y, z)` with identity rotation.
fn tum(path: &Path, poses: impl Iterator<Item = (f64, f64, f64, f64)>) {
    let mut f = std::fs::File::create(path).unwrap();
    for (t, x, y, z) in poses {
        writeln!(f, "{t:.6} {x:.9} {y:.9} {z:.9} 0 0 0 1").unwrap();
    }
}

#[test]
fn tools_survive_a_closed_pipe() {
    let data = root().join("tests/data");
    let gt = sample().join("state_groundtruth_estimate0/data.csv");
    let gt = gt.to_str().unwrap();
    let camera = data.join("other/camera.png");
    let (prev, next, points) = (
        data.join("klt/prev.png"),
        data.join("klt/affine.png"),
        data.join("klt/affine.csv"),
    );
    let cases: Vec<(&str, Vec<&str>)> = vec![
        ("ate", vec![gt, gt]),
        (
            "fast_corners",
            vec![camera.to_str().unwrap(), "--threshold", "5", "--no-nms"],
        ),
        (
            "klt_track",
            vec![
                prev.to_str().unwrap(),
                next.to_str().unwrap(),
                points.to_str().unwrap(),
            ],
        ),
    ];
    for (name, args) in &cases {
        let Some(bin) = tool(name) else { continue };
        for first_line in [true, false] {
            let (status, stderr) = head(&bin, args, first_line);
            assert!(
                status.success(),
                "{name} (first line read: {first_line}): {status}, {stderr}"
            );
            assert!(!stderr.contains("panicked"), "{name}: {stderr}");
            assert!(!stderr.contains("Broken pipe"), "{name}: {stderr}");
        }
    }
}

#[test]
fn bad_rows_are_reported_and_skipped_or_stop_under_strict() {
    let Some(ate) = tool("ate") else { return };
    let dir = temp("bad-rows");
    let good = dir.join("good.tum");
    tum(
        &good,
        (0..20).map(|k| (k as f64, k as f64, (k as f64).sin(), 0.0)),
    );
    let bad = dir.join("bad.tum");
    let text = std::fs::read_to_string(&good).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines.insert(2, "3.5 1.0 oops 0 0 0 0 1");
    std::fs::write(&bad, lines.join("\n") + "\n").unwrap();
    let (g, b) = (good.to_str().unwrap(), bad.to_str().unwrap());
    let out = run(&ate, &[g, b]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("{b}:3:")) && stderr.contains("`oops` is not a number"),
        "{stderr}"
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("pairs           20"));
    let strict = run(&ate, &[g, b, "--strict"]);
    assert_eq!(strict.status.code(), Some(2), "{strict:?}");
    assert!(String::from_utf8_lossy(&strict.stderr).contains(":3:"));
}

#[test]
fn ate_warns_when_the_alignment_is_degenerate() {
    let Some(ate) = tool("ate") else { return };
    let dir = temp("degenerate");
    let noise = |k: usize, s: f64| 1e-3 * ((k as f64 * s).sin());
    let cases = [
        // A static run: the reference still (ground-truth jitter), the estimate drifting.
        (
            "static",
            (0..200)
                .map(|k| (k as f64 * 0.05, noise(k, 1.3), noise(k, 2.1), noise(k, 0.7)))
                .collect::<Vec<_>>(),
            (0..200)
                .map(|k| (k as f64 * 0.05, 2e-4 * k as f64, -1e-4 * k as f64, 0.0))
                .collect::<Vec<_>>(),
            true,
        ),
        // A straight line: the rotation about it is left to noise.
        (
            "line",
            (0..200)
                .map(|k| (k as f64 * 0.05, 0.05 * k as f64, 0.0, 0.0))
                .collect(),
            (0..200)
                .map(|k| {
                    (
                        k as f64 * 0.05,
                        0.05 * k as f64,
                        noise(k, 1.7),
                        noise(k, 0.9),
                    )
                })
                .collect(),
            true,
        ),
        // A loop: well determined.
        (
            "loop",
            (0..200)
                .map(|k| {
                    let a = k as f64 * 0.03;
                    (k as f64 * 0.05, 3.0 * a.cos(), 2.0 * a.sin(), 0.0)
                })
                .collect(),
            (0..200)
                .map(|k| {
                    let a = k as f64 * 0.03;
                    (
                        k as f64 * 0.05,
                        3.0 * a.cos() + noise(k, 1.1),
                        2.0 * a.sin(),
                        noise(k, 0.3),
                    )
                })
                .collect(),
            false,
        ),
    ];
    for (name, reference, estimate, degenerate) in cases {
        let (r, e) = (
            dir.join(format!("{name}-ref.tum")),
            dir.join(format!("{name}-est.tum")),
        );
        tum(&r, reference.into_iter());
        tum(&e, estimate.into_iter());
        let out = run(&ate, &[r.to_str().unwrap(), e.to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{name}: {stderr}");
        assert_eq!(
            stderr.contains("degenerate"),
            degenerate,
            "{name}: {stderr}"
        );
    }
}

#[test]
fn the_euroc_runner_runs_on_the_sample_sequence() {
    let (Some(euroc), Some(ate)) = (tool("euroc"), tool("ate")) else {
        return;
    };
    let dir = temp("sample");
    let traj = dir.join("traj.tum");
    let mav0 = sample();
    // As the README prints it (with the sample config).
    let out = run(
        &euroc,
        &[
            mav0.to_str().unwrap(),
            "--out",
            traj.to_str().unwrap(),
            "--config",
            root().join("examples/config/euroc.yaml").to_str().unwrap(),
            "--quiet",
        ],
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("12 processed, 12 poses written"),
        "{stdout}"
    );
    // Checked against the sequence's ground truth. A straight drive: the alignment's rotation
    // about it is left to noise, and `ate` says so.
    let gt = mav0.join("state_groundtruth_estimate0/data.csv");
    let out = run(&ate, &[gt.to_str().unwrap(), traj.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("degenerate"));
    let report = String::from_utf8_lossy(&out.stdout);
    let rmse: f64 = report
        .lines()
        .find_map(|l| l.strip_prefix("ATE rmse"))
        .and_then(|l| l.trim().trim_end_matches(" m").parse().ok())
        .unwrap_or_else(|| panic!("{report}"));
    assert!(rmse < 0.02, "ATE {rmse} m over the 0.36 m drive\n{report}");
    // The first line and a closed pipe: still exit 0.
    let (status, stderr) = head(
        &euroc,
        &[
            mav0.to_str().unwrap(),
            "--out",
            dir.join("head.tum").to_str().unwrap(),
            "--quiet",
            "--max-frames",
            "3",
        ],
        true,
    );
    assert!(status.success() && !stderr.contains("panicked"), "{stderr}");
}

#[test]
fn the_dataset_reader_skips_bad_rows_or_stops_under_strict() {
    use msckf::BadRowPolicy;
    use msckf::dataset::{DatasetError, load_euroc_sequence_with};
    let dir = temp("dataset");
    let mav0 = dir.join("mav0");
    for sub in ["cam0", "cam1", "imu0"] {
        std::fs::create_dir_all(mav0.join(sub)).unwrap();
    }
    for f in [
        "cam0/sensor.yaml",
        "cam1/sensor.yaml",
        "cam0/data.csv",
        "cam1/data.csv",
    ] {
        std::fs::copy(sample().join(f), mav0.join(f)).unwrap();
    }
    let imu = std::fs::read_to_string(sample().join("imu0/data.csv")).unwrap();
    let mut lines: Vec<String> = imu.lines().map(str::to_string).collect();
    let n = lines.len() - 1;
    lines[5] = lines[5].replacen(',', ",x", 2); // line 6: a field that is not a number
    lines.insert(10, "12,0,0,0,0,0,9.8".into()); // line 11: a stamp before the previous one
    std::fs::write(mav0.join("imu0/data.csv"), lines.join("\n")).unwrap();
    let seq = load_euroc_sequence_with(&mav0, BadRowPolicy::Skip).unwrap();
    let skipped: Vec<(u64, &str)> = seq
        .skipped_rows
        .iter()
        .map(|b| (b.line, b.reason.as_str()))
        .collect();
    assert_eq!(skipped.len(), 2, "{skipped:?}");
    assert_eq!(skipped[0].0, 6);
    assert!(skipped[0].1.contains("not a number"), "{skipped:?}");
    assert_eq!(skipped[1].0, 11);
    assert!(skipped[1].1.contains("not after"), "{skipped:?}");
    assert!(seq.skipped_rows[0].file.ends_with("imu0/data.csv"));
    assert_eq!(seq.imu.len(), n - 1);
    assert_eq!(seq.imu_stamps_ns.len(), seq.imu.len());
    // Images not shipped in this copy are counted, not errors.
    assert_eq!((seq.frames.len(), seq.missing_images), (0, 12));
    match load_euroc_sequence_with(&mav0, BadRowPolicy::Strict) {
        Err(DatasetError::Parse { line: 6, path, .. }) => assert!(path.ends_with("data.csv")),
        other => panic!("{other:?}"),
    }
}
