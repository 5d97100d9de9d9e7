//! Grid selection against a brute-force greedy reference, on random and real (EuRoC) corners.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use msckf::{Corner, FastConfig, FastDetector, GridConfig, GridSelector, ImageError, Region};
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
    let mut room = vec![cfg.per_cell; (cfg.rows * cfg.cols) as usize];
    for (x, y) in tracked_pixels(w, h, tracked) {
        let k = cell(w, h, cfg, x as u32, y as u32);
        room[k] = room[k].saturating_sub(1);
    }
    reference_with_room(w, h, cfg, candidates, tracked, &room)
}

/// Cell index of a pixel, from the definition (row-major cells of equal share of the image).
fn cell(w: u32, h: u32, cfg: &GridConfig, x: u32, y: u32) -> usize {
    ((y as u64 * cfg.rows as u64 / h as u64) * cfg.cols as u64
        + x as u64 * cfg.cols as u64 / w as u64) as usize
}

/// The tracked positions that count: finite, rounded, inside the image.
fn tracked_pixels(w: u32, h: u32, tracked: &[(f32, f32)]) -> Vec<(i64, i64)> {
    let mut out = Vec::new();
    for &(u, v) in tracked {
        if u.is_finite() && v.is_finite() {
            let (x, y) = (u.round(), v.round());
            if x >= 0.0 && y >= 0.0 && x < w as f32 && y < h as f32 {
                out.push((x as i64, y as i64));
            }
        }
    }
    out
}

/// The same with each cell's room given: tracked features only keep candidates away.
fn reference_with_room(
    w: u32,
    h: u32,
    cfg: &GridConfig,
    candidates: &[Corner],
    tracked: &[(f32, f32)],
    room: &[u32],
) -> Vec<Corner> {
    let mut room = room.to_vec();
    let mut taken = tracked_pixels(w, h, tracked);
    let mut sorted: Vec<Corner> = candidates
        .iter()
        .copied()
        .filter(|c| (c.x as u32) < w && (c.y as u32) < h)
        .collect();
    sorted.sort_by(|a, b| b.score.cmp(&a.score).then((a.y, a.x).cmp(&(b.y, b.x))));
    let mut out = Vec::new();
    for c in sorted {
        let k = cell(w, h, cfg, c.x as u32, c.y as u32);
        let far = taken.iter().all(|&(x, y)| {
            (x - c.x as i64).abs().max((y - c.y as i64).abs()) >= cfg.min_distance as i64
        });
        if room[k] > 0 && far {
            room[k] -= 1;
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
        rooms in proptest::collection::vec(0u32..7, 36),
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
        // Any room per cell: the reference with that room; with the room `select` derives
        // from the tracked features, the same as `select`.
        let cells = (cfg.rows * cfg.cols) as usize;
        let room = &rooms[..cells];
        let ours = grid.select_with_room(&row_major, &tracked, room).unwrap().to_vec();
        prop_assert_eq!(ours, reference_with_room(w, h, &cfg, &row_major, &tracked, room));
        let mut derived = vec![per_cell; cells];
        for (x, y) in tracked_pixels(w, h, &tracked) {
            let k = grid.cell_of(x as u32, y as u32);
            derived[k] = derived[k].saturating_sub(1);
        }
        let with_room = grid.select_with_room(&row_major, &tracked, &derived).unwrap().to_vec();
        prop_assert_eq!(with_room, grid.select(&row_major, &tracked).unwrap().to_vec());
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    /// A cell's bounds hold exactly the pixels `cell_of` puts in it, and the cells tile the
    /// image.
    #[test]
    fn cell_bounds_hold_the_cells_pixels(w in 1u32..200, h in 1u32..150, rows in 1u32..9, cols in 1u32..9) {
        let cfg = GridConfig { rows: rows.min(h), cols: cols.min(w), per_cell: 1, min_distance: 0 };
        let grid = GridSelector::new(w, h, cfg, 0).unwrap();
        let cells = (cfg.rows * cfg.cols) as usize;
        let mut area = 0u64;
        for k in 0..cells {
            let b = grid.cell_bounds(k);
            prop_assert!(b.x0 < b.x1 && b.y0 < b.y1 && b.x1 <= w && b.y1 <= h);
            area += u64::from(b.x1 - b.x0) * u64::from(b.y1 - b.y0);
            for (x, y) in [(b.x0, b.y0), (b.x1 - 1, b.y1 - 1), (b.x0, b.y1 - 1), (b.x1 - 1, b.y0)] {
                prop_assert_eq!(grid.cell_of(x, y), k);
            }
        }
        prop_assert_eq!(area, u64::from(w) * u64::from(h));
        for y in 0..h {
            for x in 0..w {
                prop_assert!(grid.cell_bounds(grid.cell_of(x, y)).contains(x, y));
            }
        }
        prop_assert_eq!(grid.cell_bounds(cells), Region { x0: 0, y0: 0, x1: 0, y1: 0 });
    }
}

#[test]
fn a_room_list_of_the_wrong_length_is_an_error() {
    let cfg = GridConfig {
        rows: 2,
        cols: 3,
        per_cell: 2,
        min_distance: 0,
    };
    let mut grid = GridSelector::new(30, 20, cfg, 4).unwrap();
    let c = Corner {
        x: 1,
        y: 1,
        score: 9,
    };
    assert_eq!(
        grid.select_with_room(&[c], &[], &[1; 5]),
        Err(ImageError::RoomMismatch { got: 5, cells: 6 })
    );
    assert_eq!(grid.select_with_room(&[c], &[], &[1; 6]).unwrap(), &[c]);
    assert_eq!(
        grid.select_with_room(&[c], &[], &[0; 6]).unwrap(),
        &[] as &[Corner]
    );
}
