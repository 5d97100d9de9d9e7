//! Robustness of the VIO to camera failures, through the tools as built by `cargo test`: the
//! runner's failure schedule (`--outage`, `--drop-frames`, `--blank-frame`) picks the frames it
//! says, and on a 12 s semi-real V1_01 window (`render_euroc`, from the shared EuRoC data) a
//! 1 s camera outage and a blank frame neither make the filter diverge nor stop the tracking
//! for more than a second, while the filter's position uncertainty grows through the outage.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod real_data;

#[allow(dead_code)]
#[path = "../examples/vio/runner.rs"]
mod runner;

use image::GrayImage;
use msckf::BadRowPolicy;
use msckf::eval::{Align, Format, Trajectory, ape};
use runner::{Events, FrameEvent, FrameSource, LoadError};
use std::path::{Path, PathBuf};
use std::process::Command;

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

/// The stdout of a run that must succeed.
fn succeed(bin: &Path, args: &[&str]) -> String {
    let out = Command::new(bin).args(args).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{} {args:?}\n{stdout}\n{}",
        bin.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// Frames at 20 Hz from 0 s (no images: the schedule needs only the stamps).
struct Stamps(usize);

impl FrameSource for Stamps {
    fn len(&self) -> usize {
        self.0
    }
    fn timestamp_ns(&self, i: usize) -> i64 {
        1_000_000_000_000 + i as i64 * 50_000_000
    }
    fn load(&mut self, _: usize) -> Result<(GrayImage, GrayImage), LoadError> {
        Err(LoadError::Fatal("no images".into()))
    }
}

#[test]
fn the_failure_schedule_drops_and_blanks_the_frames_it_names() {
    let events = Events {
        // [1.0, 1.5) s: frames 20..=29.
        outages: vec![(1.0, 0.5)],
        // 3 frames from the first at or after 2.01 s: 41, 42, 43.
        drops: vec![(2.01, 3)],
        // The first frame at or after 0.52 s: frame 11 (0.55 s); 1.2 s falls in the outage.
        blanks: vec![0.52, 1.2],
    };
    let plan = events.plan(&Stamps(60));
    let of = |e: FrameEvent| -> Vec<usize> {
        plan.iter()
            .enumerate()
            .filter(|(_, x)| **x == e)
            .map(|(i, _)| i)
            .collect()
    };
    let mut dropped: Vec<usize> = (20..30).collect();
    dropped.extend([41, 42, 43]);
    assert_eq!(of(FrameEvent::Drop), dropped);
    assert_eq!(of(FrameEvent::Blank), vec![11]);
    assert!(Events::default().is_empty());
    assert!(
        Events::default()
            .plan(&Stamps(5))
            .iter()
            .all(|&e| e == FrameEvent::Keep)
    );
    // A schedule past the end changes nothing.
    let late = Events {
        outages: vec![(10.0, 1.0)],
        drops: vec![(10.0, 2)],
        blanks: vec![10.0],
    };
    assert!(
        late.plan(&Stamps(60))
            .iter()
            .all(|&e| e == FrameEvent::Keep)
    );
}

/// One row of `euroc --frames-out`: stamp (s), event, processed, tracked, used, and the trace
/// of the position covariance (m², when initialised).
struct Row {
    t: f64,
    event: String,
    processed: bool,
    tracked: usize,
    used: usize,
    position_var: Option<f64>,
}

fn frames_csv(path: &Path) -> Vec<Row> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 28, "{l}");
            let var = (!f[8].is_empty()).then(|| {
                [16, 19, 21]
                    .iter()
                    .map(|&k| f[k].parse::<f64>().unwrap())
                    .sum()
            });
            Row {
                t: f[0].parse::<f64>().unwrap() * 1e-9,
                event: f[1].to_string(),
                processed: f[2] == "1",
                tracked: f[4].parse().unwrap(),
                used: f[5].parse().unwrap(),
                position_var: var,
            }
        })
        .collect()
}

#[test]
fn an_outage_and_a_blank_frame_on_semi_real_v1_01_are_survived_within_a_second() {
    let Some(shared) = real_data::shared_euroc() else {
        return;
    };
    let (Some(render), Some(euroc)) = (tool("render_euroc"), tool("euroc")) else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("msckf-robustness-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // The first 12 s: still for 5 s (the filter initialises), then in flight.
    succeed(
        &render,
        &[
            "--euroc",
            shared.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
            "--duration",
            "12",
            "--quiet",
        ],
    );
    let mav0 = dir.join("mav0");
    let (csv, tum) = (dir.join("frames.csv"), dir.join("est.tum"));
    let stdout = succeed(
        &euroc,
        &[
            mav0.to_str().unwrap(),
            "--out",
            tum.to_str().unwrap(),
            "--frames-out",
            csv.to_str().unwrap(),
            "--outage",
            "7:1",
            "--blank-frame",
            "10",
            "--quiet",
        ],
    );
    assert!(
        stdout.contains("events          20 frames dropped, 1 blanked"),
        "{stdout}"
    );
    let rows = frames_csv(&csv);
    assert_eq!(rows.len(), 241);
    let t0 = rows[0].t;
    let at = |s: f64| rows.iter().position(|r| r.t - t0 >= s - 1e-6).unwrap();
    let (start, back, blank) = (at(7.0), at(8.0), at(10.0));
    assert!(
        rows[start..back]
            .iter()
            .all(|r| r.event == "drop" && !r.processed)
    );
    assert_eq!(rows[blank].event, "blank");
    assert!(rows[blank].processed && rows[blank].tracked == 0);
    // No pose for a dropped frame.
    let poses = Trajectory::load_tum(&tum).unwrap();
    let written = rows
        .iter()
        .filter(|r| r.processed && r.position_var.is_some())
        .count();
    assert_eq!(poses.len(), written);

    // The filter propagates through the outage: its position uncertainty grows.
    let var = |i: usize| rows[i].position_var.unwrap();
    eprintln!(
        "position σ (trace): {:.4} m before the outage, {:.4} m at its end",
        var(start - 1).sqrt(),
        var(back - 1).sqrt()
    );
    assert!(var(back - 1) > 4.0 * var(start - 1));

    // Tracking is back within a second of each event: more than half the features tracked in
    // the second before it, and an update with features.
    for (name, first, resume) in [("outage", start, back), ("blank", blank, blank + 1)] {
        let mut before: Vec<usize> = rows[first - 20..first].iter().map(|r| r.tracked).collect();
        before.sort_unstable();
        let median = before[10];
        let within = &rows[resume..resume + 20];
        let tracked = within.iter().position(|r| 2 * r.tracked > median);
        let used = within.iter().position(|r| r.used > 0);
        eprintln!(
            "{name}: median {median} tracked before; back above half after {tracked:?} frames, first update after {used:?}"
        );
        assert!(
            tracked.is_some() && used.is_some(),
            "{name}: not recovered in 1 s"
        );
    }

    // No divergence: the trajectory stays within centimetres of the truth.
    let (truth, _) = Trajectory::load(
        mav0.join("state_groundtruth_estimate0/data.csv"),
        Format::EurocGroundTruth,
        BadRowPolicy::Strict,
    )
    .unwrap();
    let a = ape(&truth, &poses, Align::Se3, 0.01).unwrap();
    eprintln!("ATE {:.4} m over {} poses", a.rmse, a.pairs);
    assert!(
        a.rmse < 0.1 && a.max < 0.3,
        "ATE {} m, max {} m",
        a.rmse,
        a.max
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
