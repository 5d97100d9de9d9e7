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

mod example_bin;

use example_bin::tool;
use image::GrayImage;
use msckf::BadRowPolicy;
use msckf::eval::{Align, Format, Trajectory, ape};
use runner::{Events, FrameEvent, FrameSource, LoadError};
use std::path::Path;
use std::process::Command;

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

/// `consistency` on a made-up run whose NEES is known: the truth moves along x at 1 m/s, the
/// estimate equals it (NEES 0) but for 5 cm along x and 0.05 rad of yaw over the 10 dropped
/// frames (σ 1 cm and 0.01 rad: NEES 25, beyond the 14.16 bound) and 2 cm after them (NEES 4);
/// 100 features tracked before the
/// events, 40 for the first 5 frames back, then 80.
#[test]
fn consistency_reports_the_nees_and_recovery_of_a_known_run() {
    let Some(bin) = tool("consistency") else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("msckf-consistency-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let t = |i: usize| 100.0 + i as f64 * 0.05;
    let truth: String = (0..60)
        .map(|i| format!("{:.3} {:.3} 0 1 0 0 0 1\n", t(i), t(i) - 100.0))
        .collect();
    std::fs::write(dir.join("truth.tum"), truth).unwrap();
    let mut csv = String::from("#header\n");
    for i in 0..60 {
        let (event, processed, tracked, error) = match i {
            20..=29 => ("drop", 0, 0, 0.05),
            30..=34 => ("keep", 1, 40, 0.02),
            35.. => ("keep", 1, 80, 0.02),
            _ => ("keep", 1, 100, 0.0),
        };
        let cov = "1e-4,0,0,1e-4,0,1e-4";
        // The dropped frames' orientation also 0.05 rad off about z (σ 0.01 rad: NEES 25).
        let half: f64 = if event == "drop" { 0.025 } else { 0.0 };
        csv += &format!(
            "{},{event},{processed},{tracked},{tracked},{},1.0,1.0,{:.3},{:.3},0,1,{:.12},0,0,{:.12},{cov},{cov}\n",
            (t(i) * 1e9).round() as i64,
            usize::from(processed == 1),
            t(i),
            t(i) - 100.0 + error,
            half.cos(),
            half.sin(),
        );
    }
    std::fs::write(dir.join("frames.csv"), csv).unwrap();
    let out = succeed(
        &bin,
        &[
            dir.join("truth.tum").to_str().unwrap(),
            dir.join("frames.csv").to_str().unwrap(),
            "--after",
            "0.5",
        ],
    );
    let line = |name: &str| -> String {
        out.lines()
            .find(|l| l.starts_with(name))
            .unwrap_or_else(|| panic!("no {name} line: {out}"))
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ")
    };
    assert!(
        line("events").contains(
            "10 frames from 1.00 to 1.45 s (10 dropped, 0 blanked); images back at 1.50 s"
        )
    );
    assert!(line("before").contains("20 rows pos NEES mean 0.00"));
    assert!(line("during").contains("10 rows pos NEES mean 25.00 median 25.00 max 25.00 beyond 3σ 100.0 % (longest 0.50 s) rot NEES beyond 3σ 100.0 %"));
    assert!(line("after").contains("10 rows pos NEES mean 4.00 median 4.00 max 4.00 beyond 3σ 0.0 % (longest 0.00 s) rot NEES beyond 3σ 0.0 %"));
    assert!(line("rest").contains("20 rows pos NEES mean 4.00"));
    assert!(line("recovery").contains("tracked > 50 (half the median 100 before): 0.25 s after the images return; first update with features: 0.00 s"));
    // A file that is not a per-frame CSV (the truth given twice) is refused, naming its line.
    let truth = dir.join("truth.tum");
    let wrong = Command::new(&bin)
        .args([truth.to_str().unwrap(), truth.to_str().unwrap()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&wrong.stderr);
    assert_eq!(wrong.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("truth.tum:1: expected 28 columns, got 1"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_outage_and_a_blank_frame_on_semi_real_v1_01_are_survived_within_a_second() {
    let Some(shared) = real_data::shared_euroc() else {
        return;
    };
    let (Some(render), Some(euroc), Some(check)) =
        (tool("render_euroc"), tool("euroc"), tool("track_check"))
    else {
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

    // `track_check` on the same render (7 s of it in flight): the front end's tracks land on
    // the true points (poses one frame off the images would put them pixels away).
    let report = succeed(&check, &[mav0.to_str().unwrap(), "--gap", "5"]);
    let number = |key: &str| -> f64 {
        let rest = &report[report.find(key).unwrap_or_else(|| panic!("{report}")) + key.len()..];
        rest.trim_start()
            .split(|c: char| !(c.is_ascii_digit() || c == '.'))
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    eprint!("track_check: {report}");
    assert!(number("median") < 0.3, "{report}");
    assert!(number("p90") < 0.6, "{report}");
    assert!(number("5 px:") < 0.5, "{report}");
    std::fs::remove_dir_all(&dir).unwrap();
}
