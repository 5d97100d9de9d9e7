//! The crate's tools as a user meets them: `--help` says what each does, both survive `| head`
//! (a closed stdout ends them with exit 0, no panic), the bad-row policy of `track`'s CSV reader
//! (report and skip; `--strict`: exit 2), and `track`'s warning when a run cannot follow its
//! reference.
//!
//! The tools are the crate's examples, which `cargo test -p nmpc` builds next to this test.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn tool(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap().join("examples");
    let path = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        path.exists(),
        "{} is missing: run `cargo test -p nmpc` (it builds the examples)",
        path.display()
    );
    path
}

fn data(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/data")
        .join(file)
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nmpc-tools-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(name: &str, args: &[&str]) -> Output {
    Command::new(tool(name)).args(args).output().unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn help_says_what_each_tool_does() {
    let out = run("ocp_solve", &["--help"]);
    assert!(out.status.success());
    let help = text(&out.stdout);
    assert!(
        help.contains("Solve one open-loop NMPC problem file"),
        "{help}"
    );
    assert!(help.contains("nmpc/examples/data/problem.json"), "{help}");
    let out = run("track", &["--help"]);
    assert!(out.status.success());
    let help = text(&out.stdout);
    assert!(help.contains("closed loop"), "{help}");
    assert!(
        help.contains("--max-steering-rate") && help.contains("--strict"),
        "{help}"
    );
}

/// Runs `name` with stdout piped, reads `lines` lines (0: none), closes the pipe, and checks
/// the tool then ends with exit 0 and no panic.
fn survives_a_closed_pipe(name: &str, args: &[&str], lines: usize) {
    let mut child = Command::new(tool(name))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    if lines > 0 {
        let mut reader = BufReader::new(stdout);
        for _ in 0..lines {
            let mut line = String::new();
            reader.read_line(&mut line).unwrap();
            assert!(!line.is_empty(), "{name}: no output");
        }
        drop(reader);
    } else {
        drop(stdout);
    }
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    let status = child.wait().unwrap();
    assert!(!err.contains("panicked"), "{name}: {err}");
    assert_eq!(status.code(), Some(0), "{name}: {err}");
}

#[test]
fn both_tools_survive_head() {
    let problem = data("problem.json");
    let problem = problem.to_str().unwrap();
    survives_a_closed_pipe("ocp_solve", &[problem], 0);
    let out = scratch("head");
    let (csv, out) = (data("waypoints.csv"), out.to_str().unwrap().to_string());
    let args = [
        "--reference",
        csv.to_str().unwrap(),
        "--duration",
        "3",
        "--out",
        &out,
    ];
    survives_a_closed_pipe("track", &args, 0);
    // One line read, then the pipe closed: the summary's later lines (written after the plots)
    // hit the closed pipe.
    survives_a_closed_pipe("track", &args, 1);
}

#[test]
fn a_bad_csv_row_is_reported_and_skipped_or_stops_a_strict_run() {
    let dir = scratch("csv");
    let csv = dir.join("bad.csv");
    let mut rows = String::from("x,y\n");
    for i in 0..12 {
        rows.push_str(&format!("{},{}\n", 0.5 * i as f64, 0.0));
        if i == 4 {
            rows.push_str("2.25,oops\n"); // line 7
        }
    }
    std::fs::write(&csv, rows).unwrap();
    let (csv, out) = (csv.to_str().unwrap(), dir.to_str().unwrap());
    let args = ["--reference", csv, "--duration", "2", "--out", out];
    let o = run("track", &args);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains(&format!("{csv}:7:")) && err.contains("\"oops\"") && err.contains("skipped"),
        "{err}"
    );
    let mut strict = args.to_vec();
    strict.push("--strict");
    let o = run("track", &strict);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains(&format!("{csv}:7:")), "{err}");
}

#[test]
fn track_warns_when_the_run_cannot_follow_its_reference() {
    let dir = scratch("warn");
    let csv = data("waypoints.csv");
    let (csv, out) = (csv.to_str().unwrap(), dir.to_str().unwrap());
    let o = run("track", &["--reference", csv, "--speed", "2", "--out", out]);
    let (stdout, stderr) = (text(&o.stdout), text(&o.stderr));
    assert_eq!(o.status.code(), Some(0), "{stderr}");
    for s in [&stdout, &stderr] {
        assert!(
            s.contains("warning: the reference asks for up to 2.000 m/s"),
            "{s}"
        );
        assert!(
            s.contains("warning: the run ends short of its reference"),
            "{s}"
        );
    }
    assert!(
        stdout.contains("covered") && stdout.contains("of the reference's"),
        "{stdout}"
    );
    // Within the limits: no warning, the whole reference covered.
    let o = run("track", &["--reference", csv, "--out", out]);
    let (stdout, stderr) = (text(&o.stdout), text(&o.stderr));
    assert!(
        !stdout.contains("warning") && !stderr.contains("warning"),
        "{stdout}{stderr}"
    );
    assert!(stdout.contains("(100 %)"), "{stdout}");
    for plot in [
        "path.svg",
        "lateral_error.svg",
        "heading_error.svg",
        "inputs.svg",
    ] {
        assert!(dir.join(plot).exists(), "{plot}");
    }
    let (px, py) = pixels_per_metre(&std::fs::read_to_string(dir.join("path.svg")).unwrap());
    assert!(
        (px / py - 1.0).abs() < 0.02,
        "path.svg: {px} px/m in x, {py} px/m in y"
    );
}

#[test]
fn track_takes_the_solvers_tolerance_and_iteration_limit() {
    let dir = scratch("tol");
    let csv = data("waypoints.csv");
    let (csv, out) = (csv.to_str().unwrap(), dir.to_str().unwrap());
    let args = ["--reference", csv, "--duration", "3", "--out", out];
    let iterations = |extra: &[&str]| -> Vec<usize> {
        let mut a = args.to_vec();
        a.extend_from_slice(extra);
        let o = run("track", &a);
        assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
        let log = std::fs::read_to_string(dir.join("log.csv")).unwrap();
        let mut lines = log.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let col = header.iter().position(|h| *h == "iterations").unwrap();
        lines
            .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
            .collect()
    };
    let default = iterations(&[]);
    let loose = iterations(&["--tol", "1e-3"]);
    let capped = iterations(&["--max-iter", "1"]);
    assert!(capped.iter().all(|&n| n == 1), "{capped:?}");
    assert!(default.iter().any(|&n| n > 1));
    let total = |v: &[usize]| v.iter().sum::<usize>();
    assert!(total(&loose) < total(&default), "{loose:?} vs {default:?}");
    for bad in [["--tol", "0"], ["--tol", "nan"], ["--max-iter", "0"]] {
        let mut a = args.to_vec();
        a.extend_from_slice(&bad);
        let o = run("track", &a);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{bad:?}: {err}");
        assert!(err.contains(bad[0]), "{err}");
    }
}

#[test]
fn track_tick_labels_never_read_minus_zero() {
    // A zigzag whose error and steering axes straddle zero: plotters prints the tick a rounding
    // error below zero as "-0.0" unless the tool formats it.
    let dir = scratch("ticks");
    let csv = dir.join("zig.csv");
    std::fs::write(
        &csv,
        "x,y\n0.88,2.18\n1.75,2.49\n1.9,1.75\n0.95,0.5\n0.44,-0.44\n0.25,-0.5\n0.01,-0.94\n",
    )
    .unwrap();
    let (csv, out) = (csv.to_str().unwrap(), dir.to_str().unwrap());
    let o = run(
        "track",
        &[
            "--reference",
            csv,
            "--speed",
            "0.5",
            "--wheelbase",
            "0.3",
            "--out",
            out,
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    for plot in [
        "path.svg",
        "lateral_error.svg",
        "heading_error.svg",
        "inputs.svg",
    ] {
        let svg = std::fs::read_to_string(dir.join(plot)).unwrap();
        assert!(
            !svg.lines()
                .any(|l| l.trim() == "-0.0" || l.contains(">-0.0<")),
            "{plot} has a \"-0.0\" tick label"
        );
    }
}

/// Pixels per metre of the path plot's x and y axes, from its tick labels (`<text x y>value`):
/// the x labels are the bottom row, the y labels the left column.
fn pixels_per_metre(svg: &str) -> (f64, f64) {
    let mut labels = Vec::new();
    for part in svg.split("<text ").skip(1) {
        let attr = |name: &str| -> Option<f64> {
            let rest = &part[part.find(&format!("{name}=\""))? + name.len() + 2..];
            rest[..rest.find('"')?].parse().ok()
        };
        let body = &part[part.find('>').unwrap() + 1..part.find("</text>").unwrap()];
        if let (Some(x), Some(y), Ok(v)) = (attr("x"), attr("y"), body.trim().parse::<f64>()) {
            labels.push((x, y, v));
        }
    }
    let bottom = labels.iter().map(|l| l.1).fold(f64::MIN, f64::max);
    let left = labels.iter().map(|l| l.0).fold(f64::MAX, f64::min);
    let xs: Vec<_> = labels.iter().filter(|l| l.1 == bottom).collect();
    let ys: Vec<_> = labels.iter().filter(|l| l.0 == left).collect();
    assert!(xs.len() >= 2 && ys.len() >= 2, "tick labels not found");
    let (a, b) = (xs[0], xs[xs.len() - 1]);
    let (c, d) = (ys[0], ys[ys.len() - 1]);
    (
        ((b.0 - a.0) / (b.2 - a.2)).abs(),
        ((d.1 - c.1) / (d.2 - c.2)).abs(),
    )
}
