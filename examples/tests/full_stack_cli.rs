//! `full-stack-sim`'s command line as a user meets it: `--help`, a course CSV with a bad row
//! (reported and skipped, or `--strict`: exit 2), and its output piped into `head`.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

const SIM: &str = env!("CARGO_BIN_EXE_full-stack-sim");

fn temp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("evkit-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A 12 m straight with a word on line 4 where a number belongs.
fn bad_course(dir: &std::path::Path) -> std::path::PathBuf {
    let p = dir.join("course.csv");
    std::fs::write(&p, "x,y\n0,0\n4,0\nfour,0\n8,0\n12,0\n").unwrap();
    p
}

#[test]
fn help_says_what_the_tool_does() {
    let out = Command::new(SIM).arg("--help").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let first = text.lines().next().unwrap_or_default();
    assert!(first.contains("GNSS-denied"), "{first}");
    assert!(text.contains("--strict"), "{text}");
}

#[test]
fn a_bad_course_row_is_reported_and_skipped_or_stops_the_run_with_strict() {
    let dir = temp("bad");
    let course = bad_course(&dir);
    let strict = Command::new(SIM)
        .args(["--strict", "--no-plots", "--duration", "2", "--path"])
        .arg(&course)
        .arg("--out")
        .arg(dir.join("strict"))
        .output()
        .unwrap();
    assert_eq!(strict.status.code(), Some(2));
    let err = String::from_utf8_lossy(&strict.stderr);
    assert!(
        err.contains("course.csv:4") && err.contains("`x` = `four`"),
        "{err}"
    );

    let lenient = Command::new(SIM)
        .args(["--no-plots", "--duration", "2", "--path"])
        .arg(&course)
        .arg("--out")
        .arg(dir.join("run"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&lenient.stderr);
    assert!(lenient.status.success(), "{err}");
    assert!(
        err.contains("course.csv:4: `x` = `four` is not a number; waypoint skipped"),
        "{err}"
    );
    // The course the run drove is the file's, less the bad row.
    let driven = std::fs::read_to_string(dir.join("run/course.csv")).unwrap();
    assert_eq!(driven.lines().count(), 1 + 4, "{driven}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn piping_the_summary_into_head_ends_quietly() {
    let dir = temp("head");
    let mut child = Command::new(SIM)
        .args(["--no-plots", "--duration", "2", "--out"])
        .arg(dir.join("run"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {err}", out.status);
    assert!(!err.contains("panicked"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
