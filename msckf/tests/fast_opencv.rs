//! FAST against OpenCV's `FastFeatureDetector` (TYPE_9_16) on real images: the fixtures in
//! `tests/data/fast/` were written by `tools/gen_fast_fixtures.py` with opencv-python.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use msckf::{FastConfig, FastDetector};
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

fn image_path(name: &str) -> PathBuf {
    let d = data();
    match name.strip_prefix("euroc_") {
        Some(rest) => {
            let (cam, stamp) = rest
                .split_once('_')
                .expect("fixture name euroc_<cam>_<stamp>");
            d.join(format!("euroc/{cam}/{stamp}.png"))
        }
        None => d.join(format!("other/{name}.png")),
    }
}

/// `(name, threshold, nms)` from `<name>_t<T>_<nms|raw>.csv`.
fn parse_name(file: &str) -> (String, u8, bool) {
    let stem = file.strip_suffix(".csv").expect("csv fixture");
    let (rest, mode) = stem.rsplit_once('_').expect("mode suffix");
    let (name, t) = rest.rsplit_once("_t").expect("threshold suffix");
    (
        name.to_string(),
        t.parse().expect("threshold"),
        mode == "nms",
    )
}

fn read_fixture(path: &Path) -> HashMap<(u16, u16), u8> {
    let text = std::fs::read_to_string(path).expect("fixture");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("x,y,score"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                (f[0].parse().expect("x"), f[1].parse().expect("y")),
                f[2].parse().expect("score"),
            )
        })
        .collect()
}

#[test]
fn fast_corner_sets_match_opencv_on_real_images() {
    let mut fixtures: Vec<PathBuf> = std::fs::read_dir(data().join("fast"))
        .expect("fixture directory")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "csv"))
        .collect();
    fixtures.sort();
    // 5 images (3 EuRoC, 2 others) × 5 (threshold, mode) pairs.
    assert_eq!(fixtures.len(), 25, "fixture set incomplete: {fixtures:?}");
    let mut images: HashMap<String, image::GrayImage> = HashMap::new();
    for fixture in &fixtures {
        let file = fixture.file_name().and_then(|f| f.to_str()).expect("name");
        let (name, threshold, nms) = parse_name(file);
        let img = images.entry(name.clone()).or_insert_with(|| {
            image::open(image_path(&name))
                .expect("test image")
                .into_luma8()
        });
        let expected = read_fixture(fixture);
        let (w, h) = img.dimensions();
        let mut fast = FastDetector::new(w, h).expect("detector");
        let config = FastConfig {
            threshold,
            nonmax_suppression: nms,
        };
        let ours: HashMap<(u16, u16), u8> = fast
            .detect(img, &config)
            .expect("detect")
            .iter()
            .map(|c| ((c.x, c.y), c.score))
            .collect();
        let a: HashSet<_> = ours.keys().collect();
        let b: HashSet<_> = expected.keys().collect();
        let common = a.intersection(&b).count();
        let union = a.union(&b).count();
        let identical = if union == 0 {
            1.0
        } else {
            common as f64 / union as f64
        };
        // OpenCV computes the response only with suppression on.
        let same_score = a
            .intersection(&b)
            .filter(|k| !nms || ours[**k] == expected[**k])
            .count();
        println!(
            "{file}: ours {} opencv {} common {common} identical {:.4} %, same score {same_score}/{common}",
            a.len(),
            b.len(),
            100.0 * identical
        );
        assert!(!expected.is_empty(), "{file}: empty fixture");
        assert!(
            identical >= 0.99,
            "{file}: only {:.2} % identical",
            100.0 * identical
        );
        assert!(
            same_score as f64 >= 0.99 * common as f64,
            "{file}: scores differ on {} corners",
            common - same_score
        );
    }
}
