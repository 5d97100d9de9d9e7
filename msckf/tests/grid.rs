//! Grid selection against a brute-force greedy reference, on random and real (EuRoC) corners.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use msckf::{Corner, FastConfig, FastDetector, GridConfig, GridSelector, ImageError};
use proptest::prelude::*;

/// The specification written out in O(n²): by decreasing score (ties by row, column), keep a
/// candidate when its cell has room (tracked features count) and every tracked or kept feature
/// is at Chebyshev distance ≥ min_distance.
fn reference(
    w: u32,
    h: u32,
    cfg: &GridConfig,
    candidates: &[Corner],
    tracked: &[(f32, f32)],
) -> Vec<Corner> {
    let cell = |x: u32, y: u32| {
        ((y as u64 * cfg.rows as u64 / h as u64) * cfg.cols as u64
            + x as u64 * cfg.cols as u64 / w as u64) as usize
    };
    let mut counts = vec![0u32; (cfg.rows * cfg.cols) as usize];
    let mut taken: Vec<(i64, i64)> = Vec::new();
    for &(u, v) in tracked {
        if u.is_finite() && v.is_finite() {
            let (x, y) = (u.round(), v.round());
            if x >= 0.0 && y >= 0.0 && x < w as f32 && y < h as f32 {
                counts[cell(x as u32, y as u32)] += 1;
                taken.push((x as i64, y as i64));
            }
        }
    }
    let mut sorted: Vec<Corner> = candidates
        .iter()
        .copied()
        .filter(|c| (c.x as u32) < w && (c.y as u32) < h)
        .collect();
    sorted.sort_by(|a, b| b.score.cmp(&a.score).then((a.y, a.x).cmp(&(b.y, b.x))));
    let mut out = Vec::new();
    for c in sorted {
        let k = cell(c.x as u32, c.y as u32);
        let far = taken.iter().all(|&(x, y)| {
            (x - c.x as i64).abs().max((y - c.y as i64).abs()) >= cfg.min_distance as i64
        });
        if counts[k] < cfg.per_cell && far {
            counts[k] += 1;
            taken.push((c.x as i64, c.y as i64));
            out.push(c);
        }
    }
    out
}

#[test]
fn selection_on_a_real_frame_matches_the_reference_and_fills_the_grid() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/euroc/cam0/1403715273262142976.png"
    );
    let img = image::open(path).unwrap().into_luma8();
    let (w, h) = img.dimensions();
    let mut fast = FastDetector::new(w, h).unwrap();
    let corners = fast.detect(&img, &FastConfig::default()).unwrap().to_vec();
    let cfg = GridConfig::default();
    let mut grid = GridSelector::new(w, h, cfg, corners.len()).unwrap();
    // Without tracks, then with 60 tracked features on a diagonal band.
    let tracked: Vec<(f32, f32)> = (0..60)
        .map(|i| (12.0 * i as f32 + 3.3, 7.9 * i as f32))
        .collect();
    for tracks in [&[][..], &tracked[..]] {
        let ours = grid.select(&corners, tracks).unwrap().to_vec();
        assert_eq!(ours, reference(w, h, &cfg, &corners, tracks));
        println!(
            "{} tracked, {} candidates → {} selected",
            tracks.len(),
            corners.len(),
            ours.len()
        );
        // The EuRoC room is textured everywhere: at least 90 % of the 192 slots are filled.
        let slots = (cfg.rows * cfg.cols * cfg.per_cell) as usize;
        assert!(
            ours.len() + tracks.len() >= slots * 9 / 10,
            "{}",
            ours.len()
        );
    }
}

#[test]
fn bad_set_up_and_oversized_input_are_errors() {
    let cfg = GridConfig {
        rows: 0,
        ..GridConfig::default()
    };
    assert!(matches!(
        GridSelector::new(100, 100, cfg, 10),
        Err(ImageError::InvalidGrid { .. })
    ));
    let cfg = GridConfig {
        cols: 101,
        ..GridConfig::default()
    };
    assert!(matches!(
        GridSelector::new(100, 100, cfg, 10),
        Err(ImageError::InvalidGrid { .. })
    ));
    assert!(matches!(
        GridSelector::new(0, 100, GridConfig::default(), 10),
        Err(ImageError::InvalidSize { .. })
    ));
    assert_eq!(
        GridSelector::new(10, 10, GridConfig::default(), usize::MAX).unwrap_err(),
        ImageError::TooManyCandidates {
            got: usize::MAX,
            capacity: 100
        }
    );
    let mut grid = GridSelector::new(100, 100, GridConfig::default(), 1).unwrap();
    let c = Corner {
        x: 5,
        y: 5,
        score: 9,
    };
    assert_eq!(
        grid.select(&[c, c], &[]),
        Err(ImageError::TooManyCandidates {
            got: 2,
            capacity: 1
        })
    );
    // A huge minimum distance occupies the whole image without overflow.
    let cfg = GridConfig {
        min_distance: u32::MAX,
        ..GridConfig::default()
    };
    let mut wide = GridSelector::new(100, 100, cfg, 2).unwrap();
    let other = Corner {
        x: 90,
        y: 90,
        score: 1,
    };
    assert_eq!(wide.select(&[c, other], &[]).unwrap(), &[c]);
    // Non-finite and off-image tracks are ignored, off-image candidates dropped.
    let far = Corner {
        x: 500,
        y: 5,
        score: 200,
    };
    let got = grid
        .select(&[far], &[(f32::NAN, 1.0), (-4.0, 1e9)])
        .unwrap();
    assert!(got.is_empty());
    assert_eq!(grid.select(&[c], &[(f32::INFINITY, 0.0)]).unwrap(), &[c]);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn selection_equals_the_brute_force_reference(
        w in 1u32..120, h in 1u32..90, rows in 1u32..6, cols in 1u32..6, per_cell in 1u32..5,
        min_distance in 0u32..15,
        raw in proptest::collection::vec((0u16..130, 0u16..100, any::<u8>()), 0..200),
        tracked in proptest::collection::vec((-10.0f32..130.0, -10.0f32..100.0), 0..20),
    ) {
        let cfg = GridConfig { rows: rows.min(h), cols: cols.min(w), per_cell, min_distance };
        // A detector gives at most one corner per pixel.
        let candidates: Vec<Corner> = raw
            .iter()
            .take((w * h) as usize)
            .map(|&(x, y, score)| Corner { x, y, score })
            .collect();
        let mut grid = GridSelector::new(w, h, cfg, candidates.len()).unwrap();
        let ours = grid.select(&candidates, &tracked).unwrap().to_vec();
        prop_assert_eq!(ours, reference(w, h, &cfg, &candidates, &tracked));
        // The same candidates in row-major order (as a detector reports them) take the
        // counting-sort path: same answer.
        let mut row_major = candidates.clone();
        row_major.sort_by_key(|c| (c.y, c.x));
        let ours = grid.select(&row_major, &tracked).unwrap().to_vec();
        prop_assert_eq!(ours, reference(w, h, &cfg, &row_major, &tracked));
    }
}
