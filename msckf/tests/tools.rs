//! The tools as a user meets them, run as built by `cargo test` (`target/<profile>/examples/`):
//! `--help` says what each does, each survives `| head` (a closed stdout ends it quietly with
//! exit 0), bad CSV rows are reported with file, line and reason and skipped (`--strict`: exit
//! 2), `ate` warns on a degenerate alignment, the `euroc` runner runs on the committed sample
//! sequence (checked against its ground truth), and `render_euroc` makes a window of the
//! semi-real V1_01 sequence from the shared EuRoC data whose files are the real ones and whose
//! images agree with the written poses and calibration.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod real_data;

mod example_bin;

use example_bin::tool;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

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

/// The stdout of a run that must have succeeded (its stdout and stderr shown if it did not).
fn succeeded(out: &Output) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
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
        ("render_euroc", "Makes a semi-real stereo-inertial sequence"),
        ("consistency", "Position/rotation NEES"),
        ("track_check", "False tracks of the stereo front end"),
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
    // The warnings and the error with stderr closed (as under `ate … 2>&1 | head`): the same
    // exits, no panic (which would exit 101). The pipe's reader is closed before the tool
    // starts, so every write to stderr fails.
    for (args, code) in [(vec![g, b], 0), (vec![g, b, "--strict"], 2)] {
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let status = Command::new(&ate)
            .args(&args)
            .stdout(Stdio::null())
            .stderr(writer)
            .status()
            .unwrap();
        assert_eq!(status.code(), Some(code), "{args:?}");
    }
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

/// `--imu-noise-scale`: a larger IMU noise leaves the filter less certain of its position (the
/// posterior covariance of a Kalman filter grows with its process noise), and a factor that is
/// not positive and finite is refused before anything runs.
#[test]
fn the_imu_noise_scale_widens_the_position_covariance() {
    let Some(euroc) = tool("euroc") else {
        return;
    };
    let dir = temp("noise-scale");
    let mav0 = sample();
    let last_position_variance = |scale: &str| -> f64 {
        let frames = dir.join(format!("frames-{scale}.csv"));
        let out = run(
            &euroc,
            &[
                mav0.to_str().unwrap(),
                "--imu-noise-scale",
                scale,
                "--out",
                dir.join(format!("traj-{scale}.tum")).to_str().unwrap(),
                "--frames-out",
                frames.to_str().unwrap(),
                "--quiet",
            ],
        );
        succeeded(&out);
        let text = std::fs::read_to_string(&frames).unwrap();
        let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
        let col = header.iter().position(|h| *h == "p_xx").unwrap();
        let last = text.lines().last().unwrap();
        last.split(',').nth(col).unwrap().parse().unwrap()
    };
    let (one, ten) = (last_position_variance("1"), last_position_variance("10"));
    assert!(ten > one, "p_xx {ten} with the noise x 10, {one} with x 1");
    for bad in ["0", "-1", "nan", "inf"] {
        let arg = format!("--imu-noise-scale={bad}");
        let out = run(&euroc, &[mav0.to_str().unwrap(), &arg]);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("is not a positive factor"),
            "{bad}"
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
    let stdout = succeeded(&out);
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

/// The data lines (no `#` header) of a text file.
fn data_lines(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(str::to_string)
        .collect()
}

/// The leading ns stamp of a CSV line.
fn stamp(line: &str) -> u64 {
    line.split(',').next().unwrap().trim().parse().unwrap()
}

/// A ground truth at a higher rate than the cameras (the committed sample's 200 Hz estimate
/// for its 10 Hz cameras, whose stamps it contains) is refused, not rendered at 200 Hz.
#[test]
fn render_euroc_refuses_a_ground_truth_between_the_camera_times() {
    let Some(render) = tool("render_euroc") else {
        return;
    };
    let dir = temp("render-200hz");
    let out = run(
        &render,
        &[
            "--euroc",
            sample().to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
            "--quiet",
        ],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("209 of its rows fall between the 12 cam0 stamps"),
        "{stderr}"
    );
    assert!(!dir.join("mav0/cam0/data.csv").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn render_euroc_makes_a_semi_real_window_consistent_with_its_files() {
    use msckf::eval::{Format, Trajectory};
    use msckf::{BadRowPolicy, CameraModel, FrontEnd, FrontEndConfig, StereoRig};
    use msckf::{dataset::load_euroc_sequence, load_euroc_camera};
    use nalgebra::{Point3, Vector2};
    use std::collections::HashMap;
    let Some(shared) = real_data::shared_euroc() else {
        return;
    };
    let Some(render) = tool("render_euroc") else {
        return;
    };
    // Two seconds in flight (V1_01 takes off at about 5 s).
    let (start, duration) = (20.0, 2.0);
    let dir = temp("render-euroc");
    let out = run(
        &render,
        &[
            "--euroc",
            shared.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
            "--start",
            &start.to_string(),
            "--duration",
            &duration.to_string(),
            "--quiet",
        ],
    );
    let stdout = succeeded(&out);
    assert!(
        stdout.contains("41 stereo pairs of 752 x 480 at 20 Hz"),
        "{stdout}"
    );
    let mav0 = dir.join("mav0");

    // The ground truth and IMU rows are the shared ones of the window, unchanged.
    let truth_src = data_lines(&shared.join("groundtruth/V1_01_easy.csv"));
    let t0 = stamp(&truth_src[0]);
    let (from, to) = (t0 + 20_000_000_000, t0 + 22_000_000_000);
    let in_window = |lines: Vec<String>| -> Vec<String> {
        lines
            .into_iter()
            .filter(|l| (from..=to).contains(&stamp(l)))
            .collect()
    };
    let truth = data_lines(&mav0.join("state_groundtruth_estimate0/data.csv"));
    assert_eq!(truth, in_window(truth_src));
    assert_eq!(truth.len(), 41);
    let imu = data_lines(&mav0.join("imu0/data.csv"));
    assert_eq!(
        imu,
        in_window(data_lines(&shared.join("mav0/imu0/data.csv")))
    );
    assert_eq!(imu.len(), 401);
    let tum = Trajectory::load_tum(dir.join("groundtruth.tum")).unwrap();
    let (euroc_truth, _) = Trajectory::load(
        mav0.join("state_groundtruth_estimate0/data.csv"),
        Format::EurocGroundTruth,
        BadRowPolicy::Strict,
    )
    .unwrap();
    assert_eq!(tum.len(), 41);
    for (a, b) in tum.poses().iter().zip(euroc_truth.poses()) {
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-8);
        assert!(a.rotation.angle_to(&b.rotation) < 1e-8);
    }

    // The written calibration reads back as the real one.
    for cam in ["cam0", "cam1"] {
        let real = load_euroc_camera(shared.join("mav0").join(cam).join("sensor.yaml")).unwrap();
        let written = load_euroc_camera(mav0.join(cam).join("sensor.yaml")).unwrap();
        assert_eq!(written.camera, real.camera, "{cam}");
        let d = written.t_body_sensor.inverse() * real.t_body_sensor;
        assert!(
            d.translation.vector.norm() < 1e-11 && d.rotation.angle() < 1e-11,
            "{cam}"
        );
        assert_eq!(written.rate_hz, 20.0);
    }

    // The images agree with the written poses, stamps and calibration: features tracked by the
    // crate's front end, triangulated from their stereo observation in frame k and moved with the
    // ground-truth poses into frame k + 5, land on their tracks.
    let seq = load_euroc_sequence(&mav0).unwrap();
    assert_eq!(seq.frames.len(), 41);
    assert_eq!(seq.imu.len(), 401);
    let t_c1_c0 = seq.cam1.t_body_sensor.inverse() * seq.cam0.t_body_sensor;
    let rig = StereoRig::new(seq.cam0.camera, seq.cam1.camera, t_c1_c0).unwrap();
    let mut front = FrontEnd::new(rig.clone(), FrontEndConfig::default()).unwrap();
    let mut poses = Vec::new();
    let (mut observed, mut tracked) = (Vec::new(), Vec::<HashMap<u64, (f32, f32)>>::new());
    for (k, frame) in seq.frames.iter().enumerate() {
        assert_eq!(frame.timestamp_ns, stamp(&truth[k]));
        // T_world_cam0 from the written ground truth and T_BS.
        let pose = euroc_truth.poses()[k] * seq.cam0.t_body_sensor;
        let load = |p: &PathBuf| image::open(p).unwrap().into_luma8();
        let r_cur_prev = poses.last().map(|prev: &nalgebra::Isometry3<f64>| {
            (pose.rotation.inverse() * prev.rotation).to_rotation_matrix()
        });
        let obs = front
            .process(
                frame.stamp(),
                &load(&frame.left),
                &load(&frame.right),
                r_cur_prev.as_ref(),
            )
            .unwrap();
        tracked.push(front.features().iter().map(|f| (f.id, f.px0)).collect());
        observed.push(obs);
        poses.push(pose);
    }
    // With the poses `shift` frames off the images, to show the check would see a time error.
    let reprojection = |gap: usize, shift: usize| {
        let mut errors = Vec::new();
        for k in 0..poses.len() - gap - shift {
            let (t_w_k, t_later_w) = (poses[k + shift], poses[k + gap + shift].inverse());
            for o in &observed[k].observations {
                let (Some(&(u, v)), Ok(p)) = (
                    tracked[k + gap].get(&o.id),
                    rig.triangulate(&Vector2::new(o.u0, o.v0), &Vector2::new(o.u1, o.v1)),
                ) else {
                    continue;
                };
                let q = t_later_w * (t_w_k * Point3::from(p));
                if let Ok(px) = seq.cam0.camera.project(&q.coords) {
                    errors.push((px - Vector2::new(f64::from(u), f64::from(v))).norm());
                }
            }
        }
        errors.sort_by(f64::total_cmp);
        (
            errors[errors.len() / 2],
            errors[errors.len() * 9 / 10],
            errors.len(),
        )
    };
    let (median, p90, n) = reprojection(5, 0);
    let (median_off, _, _) = reprojection(5, 1);
    let features = observed.iter().map(|o| o.observations.len()).sum::<usize>() / observed.len();
    println!(
        "render_euroc, V1_01 {start}–{} s: {features} features per frame, {n} reprojections over 5 frames: median {median:.3} px, 90th percentile {p90:.3} px; poses one frame off: median {median_off:.3} px",
        start + duration
    );
    assert!(features >= 120, "{features} features per frame");
    assert!(n > 1000, "{n} reprojections");
    assert!(median < 0.5, "median {median} px");
    assert!(p90 < 1.5, "90th percentile {p90} px");
    assert!(median_off > 3.0 * median, "one frame off: {median_off} px");

    // The first line of its report and a closed pipe: exit 0.
    let (status, stderr) = head(
        &render,
        &[
            "--euroc",
            shared.to_str().unwrap(),
            "--out",
            dir.join("head").to_str().unwrap(),
            "--duration",
            "0.2",
            "--quiet",
        ],
        true,
    );
    assert!(status.success() && !stderr.contains("panicked"), "{stderr}");
}

/// `fast_corners --region`: the whole-image corners inside the rectangles (here two
/// overlapping ones and one reaching past the image), and a malformed rectangle refused with
/// exit 2 naming it.
#[test]
fn fast_corners_in_regions_are_the_whole_image_corners_inside_them() {
    let Some(bin) = tool("fast_corners") else {
        return;
    };
    let camera = root().join("tests/data/other/camera.png");
    let camera = camera.to_str().unwrap();
    let rows = |out: &str| -> Vec<(u32, u32, String)> {
        out.lines()
            .skip(1)
            .map(|l| {
                let v: Vec<&str> = l.split(',').collect();
                (v[0].parse().unwrap(), v[1].parse().unwrap(), l.to_string())
            })
            .collect()
    };
    let whole = rows(&succeeded(&run(&bin, &[camera, "-t", "20"])));
    let rects = [
        (40, 30, 200, 160),
        (150, 100, 260, 300),
        (400, 420, 900, 900),
    ];
    let mut args = vec![camera.to_string(), "-t".into(), "20".into()];
    for (x0, y0, x1, y1) in rects {
        args.extend(["--region".to_string(), format!("{x0},{y0},{x1},{y1}")]);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let got: Vec<String> = rows(&succeeded(&run(&bin, &args)))
        .into_iter()
        .map(|r| r.2)
        .collect();
    let expected: Vec<String> = whole
        .into_iter()
        .filter(|&(x, y, _)| {
            rects
                .iter()
                .any(|&(x0, y0, x1, y1)| x0 <= x && x < x1 && y0 <= y && y < y1)
        })
        .map(|r| r.2)
        .collect();
    assert!(expected.len() > 50, "{}", expected.len());
    assert_eq!(got, expected);
    for bad in ["1,2,3", "5,5,5,9", "a,0,4,4"] {
        let out = run(&bin, &[camera, "-t", "20", "--region", bad]);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        assert!(String::from_utf8_lossy(&out.stderr).contains(bad), "{bad}");
    }
}
