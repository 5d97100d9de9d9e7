//! Gaussian image pyramids with OpenCV's `pyrDown` arithmetic.
//!
//! Level `l + 1` is level `l` blurred by the separable 5-tap binomial kernel
//! `[1 4 6 4 1] / 16` (reflect-101 borders) and subsampled by 2:
//! `I_{l+1}(x, y) = ⌊(Σᵢⱼ kᵢ kⱼ I_l(2x + i − 2, 2y + j − 2) + 128) / 256⌋`, of size
//! `(⌈w/2⌉, ⌈h/2⌉)`. Integer arithmetic throughout, so levels equal `cv::pyrDown` exactly.

use crate::error::ImageError;
use image::GrayImage;

/// An image pyramid whose levels are allocated once by [`Pyramid::new`] and refilled by
/// [`Pyramid::build`] without allocating.
#[derive(Debug, Clone)]
pub struct Pyramid {
    levels: Vec<GrayImage>,
    /// One row of `pyrDown`'s vertical pass, with two reflected columns on each side.
    scratch: Vec<u16>,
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
        let scratch = width as usize + 4;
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

/// One `pyrDown` step from `src` into `dst` (of size `⌈w/2⌉ × ⌈h/2⌉`): for each output row the
/// vertical 5-tap sums of its source rows over the whole width (contiguous, vectorised), then
/// the horizontal 5-tap sums at the even columns. Sums stay below 2¹⁶ (`255 · 256 + 128`), so
/// both passes run in `u16`. `scratch` holds `src width + 4` values.
fn pyr_down(src: &GrayImage, dst: &mut GrayImage, scratch: &mut [u16]) {
    let (sw, sh) = (src.width() as usize, src.height() as usize);
    let (dw, dh) = (dst.width() as usize, dst.height() as usize);
    let s = src.as_raw();
    let d = &mut **dst;
    let column = &mut scratch[..sw + 4];
    for (y, out) in d.chunks_exact_mut(dw).take(dh).enumerate() {
        let rows: [&[u8]; 5] = std::array::from_fn(|j| {
            let r = reflect101(2 * y as isize + j as isize - 2, sh);
            &s[r * sw..(r + 1) * sw]
        });
        let inner = &mut column[2..2 + sw];
        for (x, v) in inner.iter_mut().enumerate() {
            *v = u16::from(rows[0][x])
                + 4 * u16::from(rows[1][x])
                + 6 * u16::from(rows[2][x])
                + 4 * u16::from(rows[3][x])
                + u16::from(rows[4][x]);
        }
        // Reflected columns −2, −1, sw and sw + 1.
        for (pad, src_col) in [
            (0, -2),
            (1, -1),
            (sw + 2, sw as isize),
            (sw + 3, sw as isize + 1),
        ] {
            column[pad] = column[2 + reflect101(src_col, sw)];
        }
        for (x, o) in out.iter_mut().enumerate() {
            let c = &column[2 * x..2 * x + 5];
            let sum = c[0] + 4 * c[1] + 6 * c[2] + 4 * c[3] + c[4];
            // sum ≤ 255·256, so the result fits a byte.
            *o = ((sum + 128) >> 8) as u8;
        }
    }
}
