//! Pyramid against `cv2.pyrDown`, and the image kernels on bad input (wrong size, uniform,
//! tiny, random images): typed errors or empty sets, never a panic.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use image::{GrayImage, Luma};
use msckf::{FastConfig, FastDetector, ImageError, Pyramid, Region};
use proptest::prelude::*;
use std::path::Path;

fn load(rel: &str) -> GrayImage {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel);
    image::open(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_luma8()
}

#[test]
fn pyramid_levels_equal_opencv_pyrdown() {
    for name in ["even", "odd"] {
        let base = load(&format!("pyramid/{name}_0.png"));
        let mut pyr = Pyramid::new(base.width(), base.height(), 4).unwrap();
        pyr.build(&base).unwrap();
        assert_eq!(pyr.len(), 4);
        for l in 0..4 {
            let expected = load(&format!("pyramid/{name}_{l}.png"));
            let ours = pyr.level(l).unwrap();
            assert_eq!(ours.dimensions(), expected.dimensions(), "{name} level {l}");
            let differing = ours
                .pixels()
                .zip(expected.pixels())
                .filter(|(a, b)| a != b)
                .count();
            assert_eq!(
                differing, 0,
                "{name} level {l}: {differing} pixels differ from cv2.pyrDown"
            );
        }
    }
}

#[test]
fn pyramid_rejects_bad_set_up_and_wrong_sizes() {
    assert_eq!(
        Pyramid::new(10, 10, 0).unwrap_err(),
        ImageError::InvalidLevels(0)
    );
    assert!(matches!(
        Pyramid::new(0, 10, 3),
        Err(ImageError::InvalidSize { .. })
    ));
    let mut pyr = Pyramid::new(32, 24, 3).unwrap();
    assert_eq!(
        pyr.build(&GrayImage::new(24, 32)),
        Err(ImageError::SizeMismatch {
            width: 32,
            height: 24,
            got_width: 24,
            got_height: 32
        })
    );
    // A 1×1 image halves to 1×1.
    let mut tiny = Pyramid::new(1, 1, 3).unwrap();
    tiny.build(&GrayImage::from_pixel(1, 1, Luma([77])))
        .unwrap();
    assert_eq!(tiny.level(2).unwrap().get_pixel(0, 0), &Luma([77]));
}

#[test]
fn uniform_images_have_no_corners() {
    let mut fast = FastDetector::new(64, 48).unwrap();
    for value in [0u8, 128, 255] {
        let img = GrayImage::from_pixel(64, 48, Luma([value]));
        for (threshold, nms) in [(0, false), (0, true), (10, true)] {
            let config = FastConfig {
                threshold,
                nonmax_suppression: nms,
            };
            assert!(
                fast.detect(&img, &config).unwrap().is_empty(),
                "value {value}"
            );
        }
    }
}

#[test]
fn fast_rejects_wrong_sizes_and_handles_tiny_images() {
    let mut fast = FastDetector::new(64, 48).unwrap();
    assert_eq!(
        fast.detect(&GrayImage::new(48, 64), &FastConfig::default()),
        Err(ImageError::SizeMismatch {
            width: 64,
            height: 48,
            got_width: 48,
            got_height: 64
        })
    );
    assert!(matches!(
        FastDetector::new(0, 5),
        Err(ImageError::InvalidSize { .. })
    ));
    assert!(matches!(
        FastDetector::new(70_000, 5),
        Err(ImageError::InvalidSize { .. })
    ));
    // Below 7×7 no pixel has a full circle.
    let mut small = FastDetector::new(6, 6).unwrap();
    let mut img = GrayImage::new(6, 6);
    img.put_pixel(3, 3, Luma([255]));
    assert!(
        small
            .detect(
                &img,
                &FastConfig {
                    threshold: 0,
                    nonmax_suppression: false
                }
            )
            .unwrap()
            .is_empty()
    );
}

#[test]
fn an_isolated_bright_pixel_is_a_corner_with_score_of_its_contrast() {
    // 7×7 is the smallest image with a corner: its centre.
    let mut img = GrayImage::from_pixel(7, 7, Luma([40]));
    img.put_pixel(3, 3, Luma([140]));
    let mut fast = FastDetector::new(7, 7).unwrap();
    let c = fast
        .detect(
            &img,
            &FastConfig {
                threshold: 50,
                nonmax_suppression: true,
            },
        )
        .unwrap();
    assert_eq!(c.len(), 1);
    assert_eq!((c[0].x, c[0].y, c[0].score), (3, 3, 99));
    // At the score the pixel is still a corner, one above it is not.
    assert_eq!(
        fast.detect(
            &img,
            &FastConfig {
                threshold: 99,
                nonmax_suppression: false
            }
        )
        .unwrap()
        .len(),
        1
    );
    assert!(
        fast.detect(
            &img,
            &FastConfig {
                threshold: 100,
                nonmax_suppression: false
            }
        )
        .unwrap()
        .is_empty()
    );
}

/// A seeded random image (xorshift); with `levels > 1` quantised to that many gray levels
/// (0 … 255 evenly), which creates plateaus and ties.
fn random_image(w: u32, h: u32, seed: u64, levels: u32) -> GrayImage {
    let mut state = seed | 1;
    GrayImage::from_fn(w, h, |_, _| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let v = (state >> 32) as u8;
        let q = if levels <= 1 {
            v
        } else {
            let step = 256 / levels;
            ((u32::from(v) / step).min(levels - 1) * (255 / (levels - 1))) as u8
        };
        Luma([q])
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// On any image: no panic, corners inside the border, scores ≥ threshold, the suppressed set
    /// is a subset of the raw set and every survivor beats its 8 neighbours.
    #[test]
    fn fast_invariants_hold_on_random_images(
        w in 1u32..40, h in 1u32..40, seed in any::<u64>(), threshold in any::<u8>(), levels in 1u32..4
    ) {
        let img = random_image(w, h, seed, levels);
        let mut fast = FastDetector::new(w, h).unwrap();
        let raw: Vec<_> = fast.detect(&img, &FastConfig { threshold, nonmax_suppression: false }).unwrap().to_vec();
        let scores = fast.scores().to_vec();
        let nms: Vec<_> = fast.detect(&img, &FastConfig { threshold, nonmax_suppression: true }).unwrap().to_vec();
        for c in &raw {
            prop_assert!(c.x >= 3 && c.y >= 3 && u32::from(c.x) + 3 < w && u32::from(c.y) + 3 < h);
            prop_assert!(c.score >= threshold);
        }
        for c in &nms {
            prop_assert!(raw.contains(c));
            let (x, y) = (c.x as usize, c.y as usize);
            for (dx, dy) in [(-1isize, -1isize), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)] {
                let n = scores[(y as isize + dy) as usize * w as usize + (x as isize + dx) as usize];
                prop_assert!(c.score > n);
            }
        }
        let mut pyr = Pyramid::new(w, h, 3).unwrap();
        prop_assert!(pyr.build(&img).is_ok());
    }
}

/// The FAST definition evaluated literally, pixel by pixel: the circle, "9 contiguous pixels all
/// brighter than `I_p + t` or all darker than `I_p − t`", and the score as the largest such `t`.
fn fast_brute_force(img: &GrayImage, threshold: u8) -> Vec<(u16, u16, u8)> {
    const CIRCLE: [(i32, i32); 16] = [
        (0, 3),
        (1, 3),
        (2, 2),
        (3, 1),
        (3, 0),
        (3, -1),
        (2, -2),
        (1, -3),
        (0, -3),
        (-1, -3),
        (-2, -2),
        (-3, -1),
        (-3, 0),
        (-3, 1),
        (-2, 2),
        (-1, 3),
    ];
    let (w, h) = (img.width() as i32, img.height() as i32);
    let mut out = Vec::new();
    for y in 3..h - 3 {
        for x in 3..w - 3 {
            let p = i32::from(img.get_pixel(x as u32, y as u32)[0]);
            let circle: Vec<i32> = CIRCLE
                .iter()
                .map(|(dx, dy)| i32::from(img.get_pixel((x + dx) as u32, (y + dy) as u32)[0]))
                .collect();
            let corner_at = |t: i32| {
                (0..16).any(|s| (0..9).all(|k| circle[(s + k) % 16] > p + t))
                    || (0..16).any(|s| (0..9).all(|k| circle[(s + k) % 16] < p - t))
            };
            if corner_at(i32::from(threshold)) {
                let score = (i32::from(threshold)..=255).rev().find(|&t| corner_at(t));
                out.push((x as u16, y as u16, score.unwrap_or(0) as u8));
            }
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// The blocked, vectorised segment test finds exactly the corners (and scores) of the literal
    /// definition, on images wide enough for several 16-pixel blocks and a partial last block.
    #[test]
    fn fast_equals_the_literal_definition(
        w in 7u32..90, h in 7u32..24, seed in any::<u64>(), threshold in 0u8..60, levels in 1u32..4
    ) {
        let img = random_image(w, h, seed, levels);
        let mut fast = FastDetector::new(w, h).unwrap();
        let got: Vec<_> = fast
            .detect(&img, &FastConfig { threshold, nonmax_suppression: false })
            .unwrap()
            .iter()
            .map(|c| (c.x, c.y, c.score))
            .collect();
        prop_assert_eq!(got, fast_brute_force(&img, threshold));
    }
}

/// A rectangle coordinate: mostly inside or near a small image, sometimes at the ends of `u32`.
fn coordinate() -> impl Strategy<Value = u32> {
    prop_oneof![
        8 => 0u32..100,
        1 => Just(u32::MAX),
        1 => Just(u32::MAX - 1),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 160, ..ProptestConfig::default() })]

    /// Scanning regions finds exactly the whole-image corners (and scores) that lie in them,
    /// with suppression on or off, for regions that overlap, touch, lie at the border or reach
    /// beyond the image.
    #[test]
    fn detection_in_regions_equals_the_whole_image_detection_clipped(
        w in 7u32..90, h in 7u32..40, seed in any::<u64>(), threshold in 0u8..60, levels in 1u32..4,
        nonmax_suppression in any::<bool>(),
        raw in proptest::collection::vec((coordinate(), coordinate(), coordinate(), coordinate()), 0..6),
    ) {
        let img = random_image(w, h, seed, levels);
        let config = FastConfig { threshold, nonmax_suppression };
        // Corners in any order: inverted rectangles cover nothing.
        let regions: Vec<Region> = raw
            .iter()
            .map(|&(x0, y0, x1, y1)| Region { x0, y0, x1, y1 })
            .collect();
        let mut fast = FastDetector::new(w, h).unwrap();
        let whole: Vec<_> = fast.detect(&img, &config).unwrap().to_vec();
        let expected: Vec<_> = whole
            .iter()
            .filter(|c| regions.iter().any(|r| r.contains(u32::from(c.x), u32::from(c.y))))
            .copied()
            .collect();
        let got = fast.detect_in(&img, &config, &regions).unwrap().to_vec();
        prop_assert_eq!(got, expected);
    }
}

#[test]
fn detection_in_no_region_finds_nothing_and_wrong_sizes_are_errors() {
    let img = random_image(40, 30, 7, 1);
    let mut fast = FastDetector::new(40, 30).unwrap();
    let config = FastConfig::default();
    assert!(!fast.detect(&img, &config).unwrap().is_empty());
    assert!(fast.detect_in(&img, &config, &[]).unwrap().is_empty());
    let whole = Region {
        x0: 0,
        y0: 0,
        x1: 40,
        y1: 30,
    };
    let all = fast.detect(&img, &config).unwrap().to_vec();
    assert_eq!(fast.detect_in(&img, &config, &[whole]).unwrap(), &all[..]);
    let other = GrayImage::new(30, 30);
    assert!(matches!(
        fast.detect_in(&other, &config, &[whole]),
        Err(ImageError::SizeMismatch { .. })
    ));
}
