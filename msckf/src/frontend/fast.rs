//! FAST-9 corner detection on the 16-pixel Bresenham circle of radius 3, with OpenCV's corner
//! score and 3×3 non-maximum suppression.
//!
//! A pixel `p` with intensity `I_p` is a corner at threshold `t` when at least 9 contiguous
//! pixels of the circle are all brighter than `I_p + t` or all darker than `I_p − t` (strict).
//! Its score is the largest `t` at which it is still a corner:
//! `max over the 16 arcs A of 9 contiguous circle pixels of max(min_A (I − I_p), min_A (I_p − I)) − 1`.
//! With suppression, a corner survives only if its score is strictly greater than the scores of
//! its 8 neighbours (non-corners score 0). Pixels closer than 3 to the border are never corners.
//! This is OpenCV's `FAST(…, TYPE_9_16)` definition, so the corner sets coincide.

use crate::error::ImageError;
use image::GrayImage;

/// The circle, `(dx, dy)` in order around the centre (OpenCV's order).
const CIRCLE: [(isize, isize); 16] = [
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

/// Distance from the border inside which no corner is reported.
pub const BORDER: u32 = 3;

/// A detected corner: pixel position and FAST score.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Corner {
    /// Column, pixels.
    pub x: u16,
    /// Row, pixels.
    pub y: u16,
    /// OpenCV's FAST score: the largest threshold at which the pixel is still a corner.
    pub score: u8,
}

/// A rectangle of pixels, `x0 ≤ x < x1` and `y0 ≤ y < y1` (a grid cell, for
/// [`FastDetector::detect_in`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Region {
    /// First column.
    pub x0: u32,
    /// First row.
    pub y0: u32,
    /// One past the last column.
    pub x1: u32,
    /// One past the last row.
    pub y1: u32,
}

impl Region {
    /// Whether pixel `(x, y)` lies in the rectangle.
    pub fn contains(&self, x: u32, y: u32) -> bool {
        self.x0 <= x && x < self.x1 && self.y0 <= y && y < self.y1
    }
}

/// Parameters of a detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct FastConfig {
    /// Intensity difference threshold `t` (OpenCV's `threshold`; msckf_vio uses 10).
    pub threshold: u8,
    /// Keep only corners whose score beats their 8 neighbours.
    pub nonmax_suppression: bool,
}

impl Default for FastConfig {
    /// OpenCV's `FastFeatureDetector` defaults: threshold 10, suppression on.
    fn default() -> Self {
        Self {
            threshold: 10,
            nonmax_suppression: true,
        }
    }
}

/// A FAST detector for images of one size; all buffers are allocated by [`FastDetector::new`] and
/// reused, so [`FastDetector::detect`] allocates nothing, and [`FastDetector::detect_in`] nothing
/// either once its span buffer has grown to the most regions covering one row (64 reserved).
#[derive(Debug, Clone)]
pub struct FastDetector {
    width: u32,
    height: u32,
    /// Score of every pixel of the last detection (0 = not a corner).
    scores: Vec<u8>,
    corners: Vec<Corner>,
    /// Per-row result of the compass pre-test.
    row_flags: Vec<u8>,
    /// The column spans of one row that [`FastDetector::detect_in`] scans.
    spans: Vec<(usize, usize)>,
}

impl FastDetector {
    /// A detector for `width × height` images. Reserves room for every possible corner
    /// (6 bytes per interior pixel) and one score byte per pixel.
    ///
    /// # Errors
    /// [`ImageError::InvalidSize`] for a zero size or a side longer than 65 535 pixels.
    pub fn new(width: u32, height: u32) -> Result<Self, ImageError> {
        if width == 0 || height == 0 {
            return Err(ImageError::InvalidSize {
                width,
                height,
                reason: "the image must have at least one pixel",
            });
        }
        if width > u32::from(u16::MAX) || height > u32::from(u16::MAX) {
            return Err(ImageError::InvalidSize {
                width,
                height,
                reason: "sides longer than 65535 pixels are not supported",
            });
        }
        let interior = (width.saturating_sub(2 * BORDER) as usize)
            * (height.saturating_sub(2 * BORDER) as usize);
        Ok(Self {
            width,
            height,
            scores: vec![0; width as usize * height as usize],
            corners: Vec::with_capacity(interior),
            row_flags: vec![0; width as usize],
            spans: Vec::with_capacity(64),
        })
    }

    /// Image size `(width, height)` the detector was set up for.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Detects the corners of `image`, in row-major order (as OpenCV returns them).
    ///
    /// Images smaller than 7×7 pixels, uniform images (all black, saturated) and images without
    /// contrast above the threshold give an empty set.
    ///
    /// # Errors
    /// [`ImageError::SizeMismatch`] when the image is not the size the detector was built for.
    pub fn detect(
        &mut self,
        image: &GrayImage,
        config: &FastConfig,
    ) -> Result<&[Corner], ImageError> {
        let whole = [Region {
            x0: 0,
            y0: 0,
            x1: self.width,
            y1: self.height,
        }];
        self.detect_in(image, config, &whole)
    }

    /// The corners [`FastDetector::detect`] finds in `image` that lie in one of `regions`,
    /// with the same scores and in the same (row-major) order, found by scanning only the
    /// regions. With suppression each region is scored with a one-pixel margin, so a corner on
    /// its edge is compared with the same neighbours as in a whole-image detection. Regions may
    /// overlap or reach beyond the image (they are clipped); an inverted or empty rectangle
    /// covers nothing, and an empty list finds nothing.
    /// [`FastDetector::scores`] then holds the scores of the scanned pixels only.
    ///
    /// A front end that only needs corners in the grid cells with room for a feature scans
    /// those ([`crate::GridSelector::cell_bounds`]) and skips the full ones.
    ///
    /// # Errors
    /// [`ImageError::SizeMismatch`] when the image is not the size the detector was built for.
    pub fn detect_in(
        &mut self,
        image: &GrayImage,
        config: &FastConfig,
        regions: &[Region],
    ) -> Result<&[Corner], ImageError> {
        if image.dimensions() != (self.width, self.height) {
            return Err(ImageError::SizeMismatch {
                width: self.width,
                height: self.height,
                got_width: image.width(),
                got_height: image.height(),
            });
        }
        self.corners.clear();
        self.scores.fill(0);
        let w = self.width as usize;
        let h = self.height as usize;
        let b = BORDER as usize;
        if w < 2 * b + 1 || h < 2 * b + 1 {
            return Ok(&self.corners);
        }
        let data = image.as_raw();
        let t = config.threshold;
        let offsets: [isize; 16] = std::array::from_fn(|k| CIRCLE[k].1 * w as isize + CIRCLE[k].0);
        // The margin scored around each region: the suppression compares a corner with its 8
        // neighbours.
        let margin = usize::from(config.nonmax_suppression);
        // Taken out of `self` for the loop (no allocation) so corners can be pushed meanwhile.
        let mut row_flags = std::mem::take(&mut self.row_flags);
        let mut spans = std::mem::take(&mut self.spans);
        for y in b..h - b {
            row_spans(regions, y, margin, (b, w - b), &mut spans);
            for &(xa, xb) in &spans {
                self.scan(data, y, (xa, xb), &offsets, t, &mut row_flags);
            }
        }
        self.row_flags = row_flags;
        if config.nonmax_suppression {
            let scores = &self.scores;
            self.corners.retain(|c| {
                let (x, y) = (c.x as usize, c.y as usize);
                let s = c.score;
                let above = &scores[(y - 1) * w + x - 1..(y - 1) * w + x + 2];
                let same = &scores[y * w + x - 1..y * w + x + 2];
                let below = &scores[(y + 1) * w + x - 1..(y + 1) * w + x + 2];
                above.iter().all(|&n| s > n)
                    && below.iter().all(|&n| s > n)
                    && s > same[0]
                    && s > same[2]
            });
        }
        if margin > 0 {
            // The corners of each row (contiguous, row-major) against that row's regions.
            let mut row = usize::MAX;
            self.corners.retain(|c| {
                let (x, y) = (usize::from(c.x), usize::from(c.y));
                if y != row {
                    row = y;
                    row_spans(regions, y, 0, (0, w), &mut spans);
                }
                spans.iter().any(|&(xa, xb)| xa <= x && x < xb)
            });
        }
        self.spans = spans;
        Ok(&self.corners)
    }

    /// Scores the pixels `xa..xb` of row `y` (inside the border) and records their corners.
    fn scan(
        &mut self,
        data: &[u8],
        y: usize,
        (xa, xb): (usize, usize),
        offsets: &[isize; 16],
        t: u8,
        row_flags: &mut [u8],
    ) {
        let w = self.width as usize;
        let n = xb - xa;
        let row = |dy: isize| &data[(y as isize + dy) as usize * w..][..w];
        let (r_m3, r_m2, centre, r_p2, r_p3) = (row(-3), row(-2), row(0), row(2), row(3));
        // Pass 1: any 9-arc of the 16 covers at least 4 cyclically consecutive of the 8
        // even circle pixels (0, 2, …, 14); saturating u8 arithmetic keeps the comparisons
        // exact. Equal-length slices let the loop vectorise.
        let flags = &mut row_flags[..n];
        let c = &centre[xa..xb];
        let even: [&[u8]; 8] = [
            &r_p3[xa..xb],           // 0: (0, 3)
            &r_p2[xa + 2..xb + 2],   // 2: (2, 2)
            &centre[xa + 3..xb + 3], // 4: (3, 0)
            &r_m2[xa + 2..xb + 2],   // 6: (2, −2)
            &r_m3[xa..xb],           // 8: (0, −3)
            &r_m2[xa - 2..xb - 2],   // 10: (−2, −2)
            &centre[xa - 3..xb - 3], // 12: (−3, 0)
            &r_p2[xa - 2..xb - 2],   // 14: (−2, 2)
        ];
        for i in 0..n {
            let v = c[i];
            let (hi, lo) = (v.saturating_add(t), v.saturating_sub(t));
            let (mut bright, mut dark) = (0u8, 0u8);
            for (k, e) in even.iter().enumerate() {
                bright |= u8::from(e[i] > hi) << k;
                dark |= u8::from(e[i] < lo) << k;
            }
            flags[i] = u8::from(has_run4(bright) || has_run4(dark));
        }
        // Pass 2: the full segment test, 16 pixels at a time, on every block of 16 that
        // holds a survivor of pass 1; the last, partial block pixel by pixel.
        let (blocks, tail) = flags.as_chunks::<CHUNK>();
        for (k, block) in blocks.iter().enumerate() {
            if u128::from_ne_bytes(*block) == 0 {
                continue;
            }
            let x0 = xa + CHUNK * k;
            let mut hits = segment_test_block(data, y * w + x0, offsets, t);
            if hits == 0 {
                continue;
            }
            let scores = block_scores(data, y * w + x0, offsets);
            while hits != 0 {
                let j = hits.trailing_zeros() as usize / 8;
                hits &= hits - 1;
                self.record(x0 + j, y, scores[j]);
            }
        }
        let x_tail = xa + CHUNK * blocks.len();
        for (j, _) in tail.iter().enumerate().filter(|(_, f)| **f != 0) {
            let x = x_tail + j;
            if is_corner(data, y * w + x, offsets, t) {
                self.push_corner(data, offsets, x, y);
            }
        }
    }

    /// Scores the corner at `(x, y)`, records its score and appends it to the corner list.
    fn push_corner(&mut self, data: &[u8], offsets: &[isize; 16], x: usize, y: usize) {
        let i = y * self.width as usize + x;
        let v = i16::from(data[i]);
        let diff: [i16; 16] =
            std::array::from_fn(|k| i16::from(data[(i as isize + offsets[k]) as usize]) - v);
        self.record(x, y, corner_score(&diff));
    }

    /// Records the score of the corner at `(x, y)` and appends it to the corner list.
    fn record(&mut self, x: usize, y: usize, score: u8) {
        self.scores[y * self.width as usize + x] = score;
        // In range: x < w ≤ 65535 and y < h ≤ 65535 (checked in `new`).
        self.corners.push(Corner {
            x: x as u16,
            y: y as u16,
            score,
        });
    }

    /// The FAST score of every pixel in the last detection, row-major (0 for non-corners).
    pub fn scores(&self) -> &[u8] {
        &self.scores
    }
}

/// The column spans of row `y` covered by `regions` grown by `margin` pixels on every side,
/// clipped to `lo..hi`, in increasing order with overlapping and touching spans merged, into
/// `out` (cleared first).
fn row_spans(
    regions: &[Region],
    y: usize,
    margin: usize,
    (lo, hi): (usize, usize),
    out: &mut Vec<(usize, usize)>,
) {
    out.clear();
    for r in regions {
        let (y0, y1) = (r.y0 as usize, r.y1 as usize);
        if y + margin < y0 || y >= y1.saturating_add(margin) || r.x0 >= r.x1 {
            continue;
        }
        let xa = (r.x0 as usize).saturating_sub(margin).max(lo);
        let xb = (r.x1 as usize).saturating_add(margin).min(hi);
        if xa < xb {
            out.push((xa, xb));
        }
    }
    out.sort_unstable();
    let mut merged = 0;
    for k in 0..out.len() {
        let (xa, xb) = out[k];
        if merged > 0 && xa <= out[merged - 1].1 {
            out[merged - 1].1 = out[merged - 1].1.max(xb);
        } else {
            out[merged] = (xa, xb);
            merged += 1;
        }
    }
    out.truncate(merged);
}

/// Whether an 8-bit cyclic mask holds a run of at least 4 set bits.
fn has_run4(m: u8) -> bool {
    let r2 = m & m.rotate_right(1);
    r2 & r2.rotate_right(2) != 0
}

/// Whether a 16-bit cyclic mask holds a run of at least 9 set bits.
fn has_arc9(m: u16) -> bool {
    arc9_ends(m) != 0
}

/// The positions at which a cyclic run of at least 9 set bits of `m` ends: bit `i` of `r_n` is
/// set when bits `i − n + 1 … i` (cyclically) all are.
fn arc9_ends(m: u16) -> u16 {
    let r2 = m & m.rotate_left(1);
    let r4 = r2 & r2.rotate_left(2);
    let r8 = r4 & r4.rotate_left(4);
    r8 & m.rotate_left(8)
}

/// Pixels per block of the vectorised segment test.
const CHUNK: usize = 16;

/// The full segment test of the pixels `start … start + 15` of `data` (row-major, circle
/// offsets `offsets`) at threshold `t`: byte `j` of the result is 1 when pixel `start + j` is a
/// corner, else 0. The circle masks are built in two 8-bit halves, 16 pixels per operation.
/// A block whose circle leaves `data` gives no corners (the caller keeps blocks inside; this
/// only guards the slicing).
fn segment_test_block(data: &[u8], start: usize, offsets: &[isize; 16], t: u8) -> u128 {
    let Some(c) = data.get(start..).and_then(<[u8]>::first_chunk::<CHUNK>) else {
        return 0;
    };
    let hi: [u8; CHUNK] = std::array::from_fn(|j| c[j].saturating_add(t));
    let lo: [u8; CHUNK] = std::array::from_fn(|j| c[j].saturating_sub(t));
    // Masks of circle pixels 0–7 and 8–15, brighter and darker.
    let mut masks = [[0u8; CHUNK]; 4];
    for (k, &off) in offsets.iter().enumerate() {
        let Some(e) = data
            .get((start as isize + off) as usize..)
            .and_then(<[u8]>::first_chunk::<CHUNK>)
        else {
            return 0;
        };
        let (half, bit) = (k / 8, 1u8 << (k % 8));
        for j in 0..CHUNK {
            masks[half][j] |= if e[j] > hi[j] { bit } else { 0 };
            masks[2 + half][j] |= if e[j] < lo[j] { bit } else { 0 };
        }
    }
    // One byte per pixel (0 or 1), so the loop stays in vector registers.
    let mut hits = [0u8; CHUNK];
    for j in 0..CHUNK {
        let bright = u16::from(masks[0][j]) | (u16::from(masks[1][j]) << 8);
        let dark = u16::from(masks[2][j]) | (u16::from(masks[3][j]) << 8);
        hits[j] = u8::from(arc9_ends(bright) | arc9_ends(dark) != 0);
    }
    u128::from_le_bytes(hits)
}

/// OpenCV's score of the 16 pixels `start … start + 15` (meaningful where they are corners; all
/// zero when a circle leaves `data`),
/// 16 pixels per operation in saturating `u8` arithmetic: with `b_k = (I_k − I_p)⁺` and
/// `d_k = (I_p − I_k)⁺`, the score is `max over 9-arcs of max(min b, min d) − 1`, the arc
/// minima by cyclic doubling (runs of 2, 4, 8, then 9). Clamping the differences at zero does
/// not change the maximum of a corner, which is at least `t + 1 ≥ 1`.
fn block_scores(data: &[u8], start: usize, offsets: &[isize; 16]) -> [u8; CHUNK] {
    let Some(c) = data.get(start..).and_then(<[u8]>::first_chunk::<CHUNK>) else {
        return [0; CHUNK];
    };
    let mut bright = [[0u8; CHUNK]; 16];
    let mut dark = [[0u8; CHUNK]; 16];
    for (k, &off) in offsets.iter().enumerate() {
        let Some(e) = data
            .get((start as isize + off) as usize..)
            .and_then(<[u8]>::first_chunk::<CHUNK>)
        else {
            return [0; CHUNK];
        };
        for j in 0..CHUNK {
            bright[k][j] = e[j].saturating_sub(c[j]);
            dark[k][j] = c[j].saturating_sub(e[j]);
        }
    }
    let mut best = [0u8; CHUNK];
    let (mut m2, mut m4, mut m8) = ([[0u8; CHUNK]; 16], [[0u8; CHUNK]; 16], [[0u8; CHUNK]; 16]);
    for d in [&bright, &dark] {
        min_rotated(&mut m2, d, d, 1);
        min_rotated(&mut m4, &m2, &m2, 2);
        min_rotated(&mut m8, &m4, &m4, 4);
        for k in 0..16 {
            for j in 0..CHUNK {
                best[j] = best[j].max(m8[k][j].min(d[(k + 8) % 16][j]));
            }
        }
    }
    best.map(|b| b.saturating_sub(1))
}

/// `out[k] = min(a[k], b[(k + r) mod 16])`, lane by lane.
#[inline(always)]
fn min_rotated(
    out: &mut [[u8; CHUNK]; 16],
    a: &[[u8; CHUNK]; 16],
    b: &[[u8; CHUNK]; 16],
    r: usize,
) {
    for (k, o) in out.iter_mut().enumerate() {
        let bk = &b[(k + r) % 16];
        for j in 0..CHUNK {
            o[j] = a[k][j].min(bk[j]);
        }
    }
}

/// The full segment test of the single pixel `i` of `data` at threshold `t`.
fn is_corner(data: &[u8], i: usize, offsets: &[isize; 16], t: u8) -> bool {
    let v = data[i];
    let (hi, lo) = (v.saturating_add(t), v.saturating_sub(t));
    let (mut bright, mut dark) = (0u16, 0u16);
    for (k, &off) in offsets.iter().enumerate() {
        let p = data[(i as isize + off) as usize];
        bright |= u16::from(p > hi) << k;
        dark |= u16::from(p < lo) << k;
    }
    has_arc9(bright) || has_arc9(dark)
}

/// OpenCV's score of a corner from the circle differences `d_k = I_k − I_p`:
/// `max over 9-arcs of max(min d, min −d) − 1`.
fn corner_score(diff: &[i16; 16]) -> u8 {
    let ext: [i16; 24] = std::array::from_fn(|i| diff[i % 16]);
    let mut best = i16::MIN;
    for sign in [1i16, -1] {
        let e: [i16; 24] = std::array::from_fn(|i| sign * ext[i]);
        let m2: [i16; 23] = std::array::from_fn(|i| e[i].min(e[i + 1]));
        let m4: [i16; 21] = std::array::from_fn(|i| m2[i].min(m2[i + 2]));
        let m8: [i16; 17] = std::array::from_fn(|i| m4[i].min(m4[i + 4]));
        for i in 0..16 {
            best = best.max(m8[i].min(e[i + 8]));
        }
    }
    // For a corner, best ≥ t + 1 ≥ 1 and best ≤ 255.
    (best - 1).clamp(0, 255) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force: is there a run of 9 set bits among 16 cyclic positions?
    fn arc9_brute(m: u16) -> bool {
        (0..16).any(|s| (0..9).all(|k| m & (1 << ((s + k) % 16)) != 0))
    }

    #[test]
    fn arc_mask_matches_brute_force_for_every_mask() {
        for m in 0..=u16::MAX {
            assert_eq!(has_arc9(m), arc9_brute(m), "mask {m:016b}");
        }
    }

    #[test]
    fn even_pixel_pretest_never_rejects_an_arc() {
        // Every mask with a 9-arc must pass the test on its even pixels.
        for m in 0..=u16::MAX {
            if arc9_brute(m) {
                let even = (0..8).fold(0u8, |acc, i| acc | ((((m >> (2 * i)) & 1) as u8) << i));
                assert!(has_run4(even), "mask {m:016b}");
            }
        }
    }

    #[test]
    fn run4_matches_brute_force() {
        for m in 0..=255u8 {
            let brute = (0..8).any(|s| (0..4).all(|k| m & (1 << ((s + k) % 8)) != 0));
            assert_eq!(has_run4(m), brute, "{m:08b}");
        }
    }

    #[test]
    fn score_is_the_largest_threshold_that_keeps_the_corner() {
        // Brute force over thresholds on pseudo-random circles.
        let mut state = 12345u32;
        for _ in 0..2000 {
            let mut diff = [0i16; 16];
            for d in diff.iter_mut() {
                state = state.wrapping_mul(1_103_515_245).wrapping_add(12345);
                *d = ((state >> 16) % 200) as i16 - 60;
            }
            let corner_at = |t: i16| {
                let b = (0..16).fold(0u16, |m, k| m | (u16::from(diff[k] > t) << k));
                let d = (0..16).fold(0u16, |m, k| m | (u16::from(diff[k] < -t) << k));
                arc9_brute(b) || arc9_brute(d)
            };
            if !corner_at(0) {
                continue;
            }
            let largest = (0..=255).rev().find(|&t| corner_at(t)).unwrap_or(0);
            assert_eq!(i16::from(corner_score(&diff)), largest, "{diff:?}");
        }
    }
}
