//! Gaussian image pyramids with OpenCV's `pyrDown` arithmetic.
//!
//! Level `l + 1` is level `l` blurred by the separable 5-tap binomial kernel
//! `[1 4 6 4 1] / 16` (reflect-101 borders) and subsampled by 2:
//! `I_{l+1}(x, y) = ⌊(Σᵢⱼ kᵢ kⱼ I_l(2x + i − 2, 2y + j − 2) + 128) / 256⌋`, of size
//! `(⌈w/2⌉, ⌈h/2⌉)`. Integer arithmetic throughout, so levels equal `cv::pyrDown` exactly.

use crate::error::ImageError;
use image::GrayImage;

const KERNEL: [u32; 5] = [1, 4, 6, 4, 1];

/// An image pyramid whose levels are allocated once by [`Pyramid::new`] and refilled by
/// [`Pyramid::build`] without allocating.
#[derive(Debug, Clone)]
pub struct Pyramid {
    levels: Vec<GrayImage>,
    /// Horizontal pass of `pyrDown`: `src height × dst width` sums.
    scratch: Vec<u32>,
}

impl Pyramid {
    /// A pyramid of `levels` images (level 0 is the full `width × height` image).
    ///
    /// # Errors
    /// [`ImageError::InvalidLevels`] for `levels == 0`, [`ImageError::InvalidSize`] for a zero
    /// size.
    pub fn new(width: u32, height: u32, levels: usize) -> Result<Self, ImageError> {
        if levels == 0 {
            return Err(ImageError::InvalidLevels(levels));
        }
        if width == 0 || height == 0 {
            return Err(ImageError::InvalidSize {
                width,
                height,
                reason: "the image must have at least one pixel",
            });
        }
        let mut sizes = Vec::with_capacity(levels);
        let (mut w, mut h) = (width, height);
        for _ in 0..levels {
            sizes.push((w, h));
            w = w.div_ceil(2);
            h = h.div_ceil(2);
        }
        let scratch = sizes
            .windows(2)
            .map(|s| s[0].1 as usize * s[1].0 as usize)
            .max()
            .unwrap_or(0);
        Ok(Self {
            levels: sizes.iter().map(|&(w, h)| GrayImage::new(w, h)).collect(),
            scratch: vec![0; scratch],
        })
    }

    /// Fills the pyramid from `image`.
    ///
    /// # Errors
    /// [`ImageError::SizeMismatch`] when `image` is not the size of level 0.
    pub fn build(&mut self, image: &GrayImage) -> Result<(), ImageError> {
        let (width, height) = self.levels[0].dimensions();
        if image.dimensions() != (width, height) {
            return Err(ImageError::SizeMismatch {
                width,
                height,
                got_width: image.width(),
                got_height: image.height(),
            });
        }
        self.levels[0].copy_from_slice(image.as_raw());
        for l in 1..self.levels.len() {
            let (done, rest) = self.levels.split_at_mut(l);
            pyr_down(&done[l - 1], &mut rest[0], &mut self.scratch);
        }
        Ok(())
    }

    /// Number of levels.
    pub fn len(&self) -> usize {
        self.levels.len()
    }

    /// Always false: a pyramid has at least one level.
    pub fn is_empty(&self) -> bool {
        self.levels.is_empty()
    }

    /// Level `l` (0 = full resolution), if it exists.
    pub fn level(&self, l: usize) -> Option<&GrayImage> {
        self.levels.get(l)
    }

    /// All levels, finest first.
    pub fn levels(&self) -> &[GrayImage] {
        &self.levels
    }
}

/// Reflect-101 index (`… 2 1 | 0 1 2 … n−1 | n−2 …`), for `−2 ≤ i ≤ n + 1`.
fn reflect101(i: isize, n: usize) -> usize {
    if n == 1 {
        return 0;
    }
    let n = n as isize;
    let r = if i < 0 {
        -i
    } else if i >= n {
        2 * n - 2 - i
    } else {
        i
    };
    r.clamp(0, n - 1) as usize
}

/// One `pyrDown` step from `src` into `dst` (of size `⌈w/2⌉ × ⌈h/2⌉`).
fn pyr_down(src: &GrayImage, dst: &mut GrayImage, scratch: &mut [u32]) {
    let (sw, sh) = (src.width() as usize, src.height() as usize);
    let (dw, dh) = (dst.width() as usize, dst.height() as usize);
    let s = src.as_raw();
    for y in 0..sh {
        let row = &s[y * sw..(y + 1) * sw];
        let out = &mut scratch[y * dw..(y + 1) * dw];
        for (x, o) in out.iter_mut().enumerate() {
            let cx = 2 * x as isize;
            *o = if cx >= 2 && cx + 2 < sw as isize {
                let c = cx as usize;
                u32::from(row[c - 2])
                    + 4 * u32::from(row[c - 1])
                    + 6 * u32::from(row[c])
                    + 4 * u32::from(row[c + 1])
                    + u32::from(row[c + 2])
            } else {
                KERNEL
                    .iter()
                    .enumerate()
                    .map(|(i, k)| k * u32::from(row[reflect101(cx + i as isize - 2, sw)]))
                    .sum()
            };
        }
    }
    let d = &mut **dst;
    for y in 0..dh {
        let cy = 2 * y as isize;
        let r: [usize; 5] = std::array::from_fn(|j| reflect101(cy + j as isize - 2, sh) * dw);
        for x in 0..dw {
            let sum: u32 = KERNEL
                .iter()
                .zip(r)
                .map(|(k, off)| k * scratch[off + x])
                .sum();
            // sum ≤ 255·256, so the result fits a byte.
            d[y * dw + x] = ((sum + 128) >> 8) as u8;
        }
    }
}
