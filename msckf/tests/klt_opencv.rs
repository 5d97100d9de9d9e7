//! KLT against ground truth and against OpenCV's `calcOpticalFlowPyrLK` on real EuRoC frames
//! warped by known shifts, rotations, affine maps and homographies (some with a brightness and
//! contrast change). The fixtures in `tests/data/klt/` (a cam0 frame) and `tests/data/klt_cam1/`
//! (the cam1 frame of the same instant, a hold-out first run after the tracker's rules were set) were
//! written by `tools/gen_klt_fixtures.py` with opencv-python: a 640 × 400 crop of the frame, the same
//! crop of the warped frame (new content enters at the borders), the exact image of every corner
//! under the warp, the gyro's prediction (the rotational part of the warp: its position and
//! local Jacobian) and OpenCV's tracks (21 × 21 window, levels 0–3) without and with that
//! position as initial flow.
//!
//! Our tracker gets the prediction, as in the front end (the identity for shifts and affine
//! maps, which a gyro does not see); OpenCV cannot use the deformation, so it is scored both
//! ways and ours must beat both.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use msckf::{FlowPyramid, KltConfig, KltTracker, Prediction, Track};
use std::path::{Path, PathBuf};

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

fn gray(path: &Path) -> image::GrayImage {
    image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_luma8()
}

struct Row {
    p: (f32, f32),
    gt: (f64, f64),
    prediction: Prediction,
    cv: (f64, f64),
    cv_ok: bool,
    cv_guess: (f64, f64),
    cv_guess_ok: bool,
}

fn read_case(set: &str, name: &str) -> Vec<Row> {
    let path = data().join(format!("{set}/{name}.csv"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some(
            "x,y,gt_x,gt_y,guess_x,guess_y,guess_a11,guess_a12,guess_a21,guess_a22,\
             cv_x,cv_y,cv_status,cvg_x,cvg_y,cvg_status"
        )
    );
    lines
        .map(|l| {
            let f: Vec<f64> = l.split(',').map(|v| v.parse().expect("number")).collect();
            Row {
                p: (f[0] as f32, f[1] as f32),
                gt: (f[2], f[3]),
                prediction: Prediction {
                    x: f[4] as f32,
                    y: f[5] as f32,
                    jacobian: [f[6] as f32, f[7] as f32, f[8] as f32, f[9] as f32],
                },
                cv: (f[10], f[11]),
                cv_ok: f[12] == 1.0,
                cv_guess: (f[13], f[14]),
                cv_guess_ok: f[15] == 1.0,
            }
        })
        .collect()
}

/// Correct tracks (error < 1 px, truth in the image), wrong points reported as tracked, and
/// the median error of the points reported as tracked.
#[derive(Debug, Clone, Copy)]
struct Score {
    correct: usize,
    wrong: usize,
    median: f64,
}

fn score(rows: &[Row], tracked: impl Fn(usize) -> Option<(f64, f64)>, w: f64, h: f64) -> Score {
    let mut errors = Vec::new();
    let (mut correct, mut wrong) = (0, 0);
    for (k, r) in rows.iter().enumerate() {
        let Some((x, y)) = tracked(k) else { continue };
        let inside = r.gt.0 >= 0.0 && r.gt.1 >= 0.0 && r.gt.0 <= w - 1.0 && r.gt.1 <= h - 1.0;
        let err = (x - r.gt.0).hypot(y - r.gt.1);
        errors.push(err);
        if inside && err < 1.0 {
            correct += 1;
        } else {
            wrong += 1;
        }
    }
    errors.sort_by(f64::total_cmp);
    let median = errors.get(errors.len() / 2).copied().unwrap_or(f64::NAN);
    Score {
        correct,
        wrong,
        median,
    }
}

/// Medians closer than this (pixels) are a tie: `cv2.warpPerspective` places its samples on a
/// 1/32 px grid (`INTER_BITS = 5`), so the ground truth itself is only good to ±1/64 px.
const MEDIAN_TIE: f64 = 1e-3;

const CASES: [&str; 9] = [
    "shift_small",
    "shift_large",
    "rotate_5",
    "rotate_15",
    "affine",
    "homography_mild",
    "homography_strong",
    "shift_brightness",
    "rotate_brightness",
];

/// The fixture sets: `klt` (a crop of a cam0 frame, on which the tracker's rules were
/// developed) and `klt_cam1` (the right camera's image of the same instant, generated after
/// them, as a hold-out).
const SETS: [&str; 2] = ["klt", "klt_cam1"];

/// Our scores and OpenCV's (no guess, guess) on every case of a set, with the printed table.
fn run_cases(set: &str) -> Vec<(&'static str, Score, Score, Score)> {
    let prev = gray(&data().join(format!("{set}/prev.png")));
    let (w, h) = prev.dimensions();
    let config = KltConfig::default();
    let mut tracker = KltTracker::new(config).expect("tracker");
    let mut p0 = FlowPyramid::new(w, h, config.max_level + 1).expect("pyramid");
    let mut p1 = p0.clone();
    p0.build(&prev).expect("build");
    let mut out: Vec<Track> = Vec::new();
    let mut results = Vec::new();
    for case in CASES {
        let rows = read_case(set, case);
        assert!(rows.len() >= 200, "{case}: {} corners", rows.len());
        p1.build(&gray(&data().join(format!("{set}/{case}.png"))))
            .expect("build");
        let points: Vec<(f32, f32)> = rows.iter().map(|r| r.p).collect();
        let predictions: Vec<Prediction> = rows.iter().map(|r| r.prediction).collect();
        tracker
            .track(&p0, &p1, &points, Some(&predictions), &mut out)
            .expect("track");
        assert_eq!(out.len(), rows.len());
        // Every point reported as tracked is inside the image.
        for t in out.iter().filter(|t| t.is_tracked()) {
            assert!(t.x >= 0.0 && t.y >= 0.0 && t.x <= (w - 1) as f32 && t.y <= (h - 1) as f32);
        }
        let (wf, hf) = (f64::from(w), f64::from(h));
        let ours = score(
            &rows,
            |k| {
                out[k]
                    .is_tracked()
                    .then(|| (f64::from(out[k].x), f64::from(out[k].y)))
            },
            wf,
            hf,
        );
        let cv = score(&rows, |k| rows[k].cv_ok.then_some(rows[k].cv), wf, hf);
        let cvg = score(
            &rows,
            |k| rows[k].cv_guess_ok.then_some(rows[k].cv_guess),
            wf,
            hf,
        );
        println!(
            "{set:8} {case:18} ours {:3} correct {:3} wrong median {:.4} px | OpenCV {:3} {:3} {:.4} | \
             OpenCV with guess {:3} {:3} {:.4}",
            ours.correct,
            ours.wrong,
            ours.median,
            cv.correct,
            cv.wrong,
            cv.median,
            cvg.correct,
            cvg.wrong,
            cvg.median
        );
        results.push((case, ours, cv, cvg));
    }
    results
}

/// Issue 6's criterion as written, on both sets: on every case at least as many correct tracks
/// as OpenCV (with and without the predicted position as its initial flow), no more wrong
/// points reported as tracked, and a median error no worse (up to `MEDIAN_TIE`).
#[test]
fn klt_is_at_least_as_good_as_opencv_on_every_warp() {
    let mut failures = Vec::new();
    for set in SETS {
        for (case, ours, cv, cvg) in run_cases(set) {
            for (name, peer) in [("OpenCV", cv), ("OpenCV with guess", cvg)] {
                let msg = format!("{set}/{case}: ours {ours:?}, {name} {peer:?}");
                if ours.correct < peer.correct {
                    failures.push(format!("fewer correct tracks: {msg}"));
                }
                if ours.wrong > peer.wrong {
                    failures.push(format!("more wrong tracks: {msg}"));
                }
                if ours.median > peer.median + MEDIAN_TIE {
                    failures.push(format!("larger median error: {msg}"));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
