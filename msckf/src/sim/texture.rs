//! Seeded procedural textures in metric units, stored as square tiles of gray levels with a full
//! mip chain for trilinear filtering.
//!
//! A [`Texture`] is a periodic tile of `2ᵏ × 2ᵏ` texels of `texel_size` metres, so a surface
//! looks up the gray level at its metric texture coordinates `(s, t)` modulo the tile. Level `l`
//! of the mip chain is level 0 box-filtered by `2ˡ` (texel centres at `(i + ½)·2ˡ·texel_size`),
//! down to one texel, the tile's mean. [`TextureSet`] holds one texture per [`SurfaceClass`]:
//! [`TextureSet::car_park`] draws them procedurally from a seed (concrete at several scales,
//! pits, stains, formwork joints and tie holes, painted bands, signs and posters, hazard stripes,
//! light fixtures, car panels), [`TextureSet::checkerboard`] gives checkerboards for tests.

use super::Gaussian;
use super::scene::SurfaceClass;
use crate::error::SimulationError;
use image::GrayImage;

/// Number of surface classes, hence textures in a [`TextureSet`].
pub(crate) const CLASS_COUNT: usize = 6;

/// Largest tile side accepted, texels.
const MAX_LOG2: u32 = 11;

/// A square, periodic gray-level tile with its mip chain (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    /// Level `l` is `(side >> l)²` texels, row-major.
    levels: Vec<Vec<u8>>,
    log2: u32,
    texel_size: f64,
    mean: f64,
}

/// `⌊x⌋` for finite `x` in the `i32` range, without a libm call.
#[inline(always)]
pub(crate) fn floor_i32(x: f32) -> i32 {
    let i = x as i32;
    i - i32::from((i as f32) > x)
}

impl Texture {
    /// A texture from a square image whose side is a power of two (1 to 2048 texels), each
    /// texel `texel_size` metres; the mip chain is computed by 2 × 2 box filtering.
    ///
    /// # Errors
    /// [`SimulationError::InvalidParameter`] for a non-square image, a side that is not a power of two
    /// or is too large, or a texel size that is not finite and positive.
    pub fn from_image(image: &GrayImage, texel_size: f64) -> Result<Self, SimulationError> {
        let (w, h) = image.dimensions();
        if w != h || !w.is_power_of_two() || w.trailing_zeros() > MAX_LOG2 {
            return Err(SimulationError::InvalidParameter {
                name: "texture size",
                value: f64::from(w),
                reason: "a texture must be square with a power-of-two side of at most 2048",
            });
        }
        let data: Vec<f32> = image.as_raw().iter().map(|&v| f32::from(v)).collect();
        Self::from_levels(data, w.trailing_zeros(), texel_size)
    }

    /// The texture of a level-0 array of `(2^log2)²` gray levels (0–255).
    fn from_levels(
        mut data: Vec<f32>,
        log2: u32,
        texel_size: f64,
    ) -> Result<Self, SimulationError> {
        if !(texel_size.is_finite() && texel_size > 0.0) {
            return Err(SimulationError::InvalidParameter {
                name: "texel_size",
                value: texel_size,
                reason: "must be finite and positive",
            });
        }
        let quantize = |d: &[f32]| d.iter().map(|&v| (v + 0.5) as u8).collect::<Vec<u8>>();
        let mut levels = vec![quantize(&data)];
        let mut n = 1usize << log2;
        while n > 1 {
            let m = n / 2;
            let mut next = vec![0f32; m * m];
            for y in 0..m {
                for x in 0..m {
                    let i = 2 * y * n + 2 * x;
                    next[y * m + x] =
                        0.25 * (data[i] + data[i + 1] + data[i + n] + data[i + n + 1]);
                }
            }
            levels.push(quantize(&next));
            data = next;
            n = m;
        }
        let mean = f64::from(data[0]);
        Ok(Self {
            levels,
            log2,
            texel_size,
            mean,
        })
    }

    /// Side of level 0, texels.
    pub fn size(&self) -> u32 {
        1 << self.log2
    }

    /// Edge of a level-0 texel, metres.
    pub fn texel_size(&self) -> f64 {
        self.texel_size
    }

    /// Period of the tile, metres (`size · texel_size`).
    pub fn period(&self) -> f64 {
        f64::from(self.size()) * self.texel_size
    }

    /// Mip levels, level 0 (full resolution) included.
    pub fn level_count(&self) -> usize {
        self.levels.len()
    }

    /// Mean gray level of the tile.
    pub fn mean(&self) -> f64 {
        self.mean
    }

    /// Level `level` as an image (for inspection), `None` past the last level.
    pub fn level_image(&self, level: usize) -> Option<GrayImage> {
        let data = self.levels.get(level)?;
        let n = self.size() >> level;
        GrayImage::from_raw(n, n, data.clone())
    }

    /// The trilinearly filtered gray level at metric texture coordinates `(s, t)` for a filter
    /// footprint of `footprint` metres: level `λ = log₂(footprint / texel_size)`, clamped to
    /// the chain, blended between `⌊λ⌋` and `⌊λ⌋ + 1`, each sampled bilinearly (periodic).
    /// Non-finite input gives NaN.
    pub fn sample(&self, s: f64, t: f64, footprint: f64) -> f64 {
        if !(s.is_finite() && t.is_finite() && footprint.is_finite()) {
            return f64::NAN;
        }
        let inv = 1.0 / self.texel_size;
        // Reduce to one period first so the f32 texel coordinates stay exact.
        let p = self.period();
        let (s, t) = (s.rem_euclid(p), t.rem_euclid(p));
        let lambda = (footprint.max(1e-300) * inv).log2();
        f64::from(self.trilinear((s * inv) as f32, (t * inv) as f32, lambda as f32))
    }

    /// Trilinear lookup at level-0 texel coordinates `(x, y)` (texel centres at `i + ½`) and
    /// level `lambda` (NaN or negative: level 0). `|x|, |y|` must stay well inside the `i32`
    /// range.
    #[inline(always)]
    pub(crate) fn trilinear(&self, x: f32, y: f32, lambda: f32) -> f32 {
        let top = (self.levels.len() - 1) as f32;
        let l = if lambda > 0.0 { lambda.min(top) } else { 0.0 };
        let l0 = l as usize;
        let f = l - l0 as f32;
        let a = self.bilinear(l0, x, y);
        if f > 0.0 {
            let b = self.bilinear(l0 + 1, x, y);
            a + (b - a) * f
        } else {
            a
        }
    }

    /// Bilinear lookup in level `level` at level-0 texel coordinates, periodic.
    #[inline(always)]
    fn bilinear(&self, level: usize, x: f32, y: f32) -> f32 {
        let Some(data) = self.levels.get(level) else {
            return f32::NAN;
        };
        let scale = 1.0 / (1u32 << level) as f32;
        let xs = x * scale - 0.5;
        let ys = y * scale - 0.5;
        let xi = floor_i32(xs);
        let yi = floor_i32(ys);
        let fx = xs - xi as f32;
        let fy = ys - yi as f32;
        let shift = self.log2 - level as u32;
        let mask = (1i32 << shift) - 1;
        let (x0, x1) = ((xi & mask) as usize, ((xi + 1) & mask) as usize);
        let (r0, r1) = (
            ((yi & mask) as usize) << shift,
            (((yi + 1) & mask) as usize) << shift,
        );
        let at = |i: usize| data.get(i).map_or(0.0, |&v| f32::from(v));
        let top = at(r0 + x0) + (at(r0 + x1) - at(r0 + x0)) * fx;
        let bottom = at(r1 + x0) + (at(r1 + x1) - at(r1 + x0)) * fx;
        top + (bottom - top) * fy
    }
}

/// One texture per [`SurfaceClass`].
#[derive(Debug, Clone, PartialEq)]
pub struct TextureSet {
    textures: Vec<Texture>,
    atlas: Atlas,
}

/// Levels per class in the atlas table.
pub(crate) const ATLAS_LEVELS: usize = 16;

/// Every level of every class as packed 2 × 2 quads (`t(x, y)`, `t(x+1, y)`, `t(x, y+1)`,
/// `t(x+1, y+1)` in the bytes of a `u32`, periodic), so one load gives a bilinear
/// neighbourhood; for the renderer.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Atlas {
    pub(crate) quads: Vec<u32>,
    /// `(base, mask, shift)` of level `l` of class `c` at `c · ATLAS_LEVELS + l`.
    pub(crate) table: Vec<(u32, u32, u32)>,
    /// Last level of each class.
    pub(crate) top: [f32; CLASS_COUNT],
}

impl Atlas {
    fn new(textures: &[Texture]) -> Self {
        let mut quads = Vec::new();
        let mut table = Vec::with_capacity(CLASS_COUNT * ATLAS_LEVELS);
        let mut top = [0f32; CLASS_COUNT];
        for (c, t) in textures.iter().enumerate() {
            let mut last = (0, 0, 0);
            for (l, data) in t.levels.iter().enumerate() {
                let shift = t.log2 - l as u32;
                let n = 1usize << shift;
                let m = n - 1;
                let base = quads.len() as u32;
                for y in 0..n {
                    let (r0, r1) = (y * n, ((y + 1) & m) * n);
                    for x in 0..n {
                        let x1 = (x + 1) & m;
                        quads.push(
                            u32::from(data[r0 + x])
                                | u32::from(data[r0 + x1]) << 8
                                | u32::from(data[r1 + x]) << 16
                                | u32::from(data[r1 + x1]) << 24,
                        );
                    }
                }
                last = (base, m as u32, shift);
                table.push(last);
            }
            for _ in t.levels.len()..ATLAS_LEVELS {
                table.push(last);
            }
            top[c] = (t.levels.len() - 1) as f32;
        }
        Self { quads, table, top }
    }
}

impl TextureSet {
    /// The procedural car-park textures drawn from `seed` (1024² texels each; texel sizes: wall
    /// 5 mm, floor 6 mm, ceiling 8 mm, pillar 4 mm, box 4 mm, marking 8 mm). Deterministic per
    /// seed; takes a few hundred milliseconds.
    pub fn car_park(seed: u64) -> Self {
        let textures: Vec<Texture> = SurfaceClass::ALL
            .iter()
            .map(|&class| car_park_texture(class, seed))
            .collect();
        let atlas = Atlas::new(&textures);
        Self { textures, atlas }
    }

    /// Checkerboards of `square` metres for every class (16 texels per square, 64 × 64
    /// squares per tile; dark 30 and light 220 gray), squares aligned with each surface's
    /// texture origin: a corner at every integer multiple of `square` in `(s, t)`.
    ///
    /// # Errors
    /// [`SimulationError::InvalidParameter`] unless `square` is finite and positive.
    pub fn checkerboard(square: f64) -> Result<Self, SimulationError> {
        if !(square.is_finite() && square > 0.0) {
            return Err(SimulationError::InvalidParameter {
                name: "square",
                value: square,
                reason: "the checkerboard square must be finite and positive",
            });
        }
        let log2 = 10;
        let n = 1usize << log2;
        let data: Vec<f32> = (0..n * n)
            .map(|i| {
                let (x, y) = (i % n / 16, i / n / 16);
                if (x + y) % 2 == 0 { 30.0 } else { 220.0 }
            })
            .collect();
        let t = Texture::from_levels(data, log2, square / 16.0)?;
        let textures = vec![t; CLASS_COUNT];
        let atlas = Atlas::new(&textures);
        Ok(Self { textures, atlas })
    }

    /// The texture of a class.
    pub fn get(&self, class: SurfaceClass) -> &Texture {
        // `textures` always holds CLASS_COUNT entries, indexed by the class.
        &self.textures[class.index()]
    }

    /// Replaces the texture of a class.
    pub fn set(&mut self, class: SurfaceClass, texture: Texture) {
        self.textures[class.index()] = texture;
        self.atlas = Atlas::new(&self.textures);
    }

    pub(crate) fn atlas(&self) -> &Atlas {
        &self.atlas
    }

    /// Mean gray level over the classes (the renderer's default fog level).
    pub fn mean(&self) -> f64 {
        self.textures.iter().map(Texture::mean).sum::<f64>() / self.textures.len() as f64
    }
}

// ---------------------------------------------------------------------------------------------
// Procedural drawing.

/// A periodic f32 canvas in metric units, with a seeded generator.
struct Canvas {
    n: usize,
    log2: u32,
    texel: f64,
    data: Vec<f32>,
    rng: Gaussian,
}

/// How a shape changes the canvas under its coverage `c ∈ [0, 1]`.
#[derive(Clone, Copy)]
enum Ink {
    /// `v ← v + (value − v)·c·alpha`.
    Paint(f32, f32),
    /// `v ← v + delta·c`.
    Shade(f32),
}

fn smoothstep(a: f32, b: f32, x: f32) -> f32 {
    let t = ((x - a) / (b - a)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Signed distance to an oriented box of half sizes `(hw, hh)` rotated by `angle`.
fn sd_box(dx: f64, dy: f64, hw: f64, hh: f64, (c, s): (f64, f64)) -> f64 {
    let (qx, qy) = ((c * dx + s * dy).abs() - hw, (-s * dx + c * dy).abs() - hh);
    let outside = qx.max(0.0).hypot(qy.max(0.0));
    outside + qx.max(qy).min(0.0)
}

/// Signed distance to the segment `a–b` thickened by `r`.
fn sd_capsule(px: f64, py: f64, a: (f64, f64), b: (f64, f64), r: f64) -> f64 {
    let (bax, bay) = (b.0 - a.0, b.1 - a.1);
    let (pax, pay) = (px - a.0, py - a.1);
    let l2 = bax * bax + bay * bay;
    let h = if l2 > 0.0 {
        ((pax * bax + pay * bay) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (pax - bax * h).hypot(pay - bay * h) - r
}

/// Signed distance (exact on the edges) to a convex polygon given counter-clockwise.
fn sd_convex(px: f64, py: f64, pts: &[(f64, f64)]) -> f64 {
    let mut d = f64::NEG_INFINITY;
    for i in 0..pts.len() {
        let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
        let (ex, ey) = (b.0 - a.0, b.1 - a.1);
        let l = ex.hypot(ey).max(1e-12);
        // Outward normal of a counter-clockwise edge.
        d = d.max(((px - a.0) * ey - (py - a.1) * ex) / l);
    }
    d
}

impl Canvas {
    fn new(log2: u32, texel: f64, base: f32, seed: u64) -> Self {
        let n = 1usize << log2;
        Self {
            n,
            log2,
            texel,
            data: vec![base; n * n],
            rng: Gaussian::new(seed),
        }
    }

    /// Tile period, metres.
    fn period(&self) -> f64 {
        self.n as f64 * self.texel
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.rng.uniform()
    }

    /// A periodic value-noise field in `[-1, 1]`-ish: octaves of (period along s, period along t,
    /// amplitude), periods in metres rounded to a power-of-two number of texels.
    fn noise(&mut self, octaves: &[(f64, f64, f32)]) -> Vec<f32> {
        let n = self.n;
        let mut field = vec![0f32; n * n];
        for &(ps, pt, amp) in octaves {
            let cells = |p: f64| {
                let texels = (p / self.texel).max(1.0).log2().round() as u32;
                1usize << texels.min(self.log2)
            };
            let (px, py) = (cells(ps), cells(pt));
            let (lx, ly) = (n / px, n / py);
            let lattice: Vec<f32> = (0..lx * ly)
                .map(|_| (2.0 * self.rng.uniform() - 1.0) as f32)
                .collect();
            let fade = |t: f32| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
            let (ix, iy) = (1.0 / px as f32, 1.0 / py as f32);
            let wx: Vec<(usize, usize, f32)> = (0..n)
                .map(|x| {
                    let g = (x as f32 + 0.5) * ix - 0.5;
                    let i = floor_i32(g);
                    let f = fade(g - i as f32);
                    let i0 = i.rem_euclid(lx as i32) as usize;
                    (i0, (i0 + 1) % lx, f)
                })
                .collect();
            for y in 0..n {
                let g = (y as f32 + 0.5) * iy - 0.5;
                let j = floor_i32(g);
                let fy = fade(g - j as f32);
                let j0 = j.rem_euclid(ly as i32) as usize;
                let j1 = (j0 + 1) % ly;
                let (r0, r1) = (
                    &lattice[j0 * lx..(j0 + 1) * lx],
                    &lattice[j1 * lx..(j1 + 1) * lx],
                );
                let row = &mut field[y * n..(y + 1) * n];
                for (v, &(i0, i1, fx)) in row.iter_mut().zip(&wx) {
                    let a = r0[i0] + (r0[i1] - r0[i0]) * fx;
                    let b = r1[i0] + (r1[i1] - r1[i0]) * fx;
                    *v += amp * (a + (b - a) * fy);
                }
            }
        }
        field
    }

    /// Adds `field · scale` to the canvas.
    fn add(&mut self, field: &[f32], scale: f32) {
        for (v, f) in self.data.iter_mut().zip(field) {
            *v += f * scale;
        }
    }

    /// Draws a shape centred at `(cx, cy)` (metres) within `reach` metres of it; `sd(dx, dy)` is
    /// its signed distance (metres) at the offset `(dx, dy)` from the centre. Coverage ramps
    /// over `soft` metres (at least one texel) across the boundary; the tile wraps.
    fn draw(
        &mut self,
        (cx, cy): (f64, f64),
        reach: f64,
        soft: f64,
        ink: Ink,
        sd: impl Fn(f64, f64) -> f64,
    ) {
        let inv = 1.0 / self.texel;
        let ramp = soft.max(self.texel);
        let reach = reach + ramp;
        let (x0, x1) = (
            ((cx - reach) * inv).floor() as i64,
            ((cx + reach) * inv).ceil() as i64,
        );
        let (y0, y1) = (
            ((cy - reach) * inv).floor() as i64,
            ((cy + reach) * inv).ceil() as i64,
        );
        let mask = (self.n - 1) as i64;
        // A shape wider than the tile is drawn once per texel.
        let n = self.n as i64;
        let (x1, y1) = (x1.min(x0 + n - 1), y1.min(y0 + n - 1));
        for y in y0..=y1 {
            let dy = (y as f64 + 0.5) * self.texel - cy;
            let row = ((y & mask) as usize) * self.n;
            for x in x0..=x1 {
                let dx = (x as f64 + 0.5) * self.texel - cx;
                let c = (0.5 - sd(dx, dy) / ramp).clamp(0.0, 1.0) as f32;
                if c > 0.0 {
                    let v = &mut self.data[row + (x & mask) as usize];
                    match ink {
                        Ink::Paint(value, alpha) => *v += (value - *v) * c * alpha,
                        Ink::Shade(delta) => *v += delta * c,
                    }
                }
            }
        }
    }

    fn disk(&mut self, c: (f64, f64), r: f64, ink: Ink) {
        self.draw(c, r, 0.0, ink, |dx, dy| dx.hypot(dy) - r);
    }

    fn rect(&mut self, c: (f64, f64), hw: f64, hh: f64, angle: f64, ink: Ink) {
        let cs = (angle.cos(), angle.sin());
        self.draw(c, hw.hypot(hh), 0.0, ink, |dx, dy| {
            sd_box(dx, dy, hw, hh, cs)
        });
    }

    fn capsule(&mut self, a: (f64, f64), b: (f64, f64), r: f64, ink: Ink) {
        let c = (0.5 * (a.0 + b.0), 0.5 * (a.1 + b.1));
        let reach = 0.5 * (b.0 - a.0).hypot(b.1 - a.1) + r;
        let (a, b) = ((a.0 - c.0, a.1 - c.1), (b.0 - c.0, b.1 - c.1));
        self.draw(c, reach, 0.0, ink, |dx, dy| sd_capsule(dx, dy, a, b, r));
    }

    /// A convex polygon (counter-clockwise, offsets from `c`).
    fn polygon(&mut self, c: (f64, f64), pts: &[(f64, f64)], ink: Ink) {
        let reach = pts.iter().map(|p| p.0.hypot(p.1)).fold(0.0, f64::max);
        self.draw(c, reach, 0.0, ink, |dx, dy| sd_convex(dx, dy, pts));
    }

    /// Small pits or aggregate: `count` disks of radius in `radius`, shaded by a delta drawn in
    /// `delta`, anywhere in `[0, P) × rows`.
    fn speckles(&mut self, count: usize, radius: (f64, f64), delta: (f64, f64), rows: (f64, f64)) {
        let p = self.period();
        for _ in 0..count {
            let c = (self.uniform(0.0, p), self.uniform(rows.0, rows.1));
            let r = self.uniform(radius.0, radius.1);
            let d = self.uniform(delta.0, delta.1) as f32;
            self.disk(c, r, Ink::Shade(d));
        }
    }

    /// Soft blotches (stains): clusters of overlapping soft disks.
    fn stains(&mut self, count: usize, radius: (f64, f64), delta: f32, rows: (f64, f64)) {
        let p = self.period();
        for _ in 0..count {
            let c = (self.uniform(0.0, p), self.uniform(rows.0, rows.1));
            let blobs = 3 + (self.rng.uniform() * 4.0) as usize;
            for _ in 0..blobs {
                let r = self.uniform(radius.0, radius.1);
                let o = (
                    c.0 + self.uniform(-1.0, 1.0) * r,
                    c.1 + self.uniform(-1.0, 1.0) * r,
                );
                let soft = 0.5 * r;
                self.draw(
                    o,
                    r,
                    soft,
                    Ink::Shade(delta / blobs as f32 * 2.0),
                    |dx, dy| dx.hypot(dy) - r,
                );
            }
        }
    }

    /// Cracks: random walks of thin dark capsules.
    fn cracks(&mut self, count: usize, steps: usize, step: f64, width: f64, delta: f32) {
        let p = self.period();
        for _ in 0..count {
            let mut at = (self.uniform(0.0, p), self.uniform(0.0, p));
            let mut heading = self.uniform(0.0, std::f64::consts::TAU);
            for _ in 0..steps {
                heading += self.uniform(-0.6, 0.6);
                let l = step * self.uniform(0.5, 1.5);
                let next = (at.0 + l * heading.cos(), at.1 + l * heading.sin());
                self.capsule(at, next, 0.5 * width, Ink::Shade(delta));
                at = next;
                if self.rng.uniform() < 0.05 {
                    // A branch.
                    heading += self.uniform(-1.2, 1.2);
                }
            }
        }
    }

    /// A letter-like glyph: strokes of a 2 × 4 segment grid (`w × h` metres), at least three.
    fn glyph(&mut self, c: (f64, f64), w: f64, h: f64, stroke: f64, ink: Ink) {
        // Segment end points in a unit box centred at 0 (x right, y along t).
        const SEGMENTS: [((f64, f64), (f64, f64)); 12] = [
            ((-0.5, -0.5), (0.5, -0.5)),
            ((-0.5, 0.0), (0.5, 0.0)),
            ((-0.5, 0.5), (0.5, 0.5)),
            ((-0.5, -0.5), (-0.5, 0.0)),
            ((-0.5, 0.0), (-0.5, 0.5)),
            ((0.5, -0.5), (0.5, 0.0)),
            ((0.5, 0.0), (0.5, 0.5)),
            ((-0.5, -0.5), (0.5, 0.5)),
            ((-0.5, 0.5), (0.5, -0.5)),
            ((0.0, -0.5), (0.0, 0.5)),
            ((-0.5, 0.5), (0.0, 0.0)),
            ((0.0, 0.0), (0.5, -0.5)),
        ];
        let mut drawn = 0;
        while drawn < 3 {
            for &(a, b) in &SEGMENTS {
                if self.rng.uniform() < 0.3 {
                    let pa = (c.0 + a.0 * w, c.1 + a.1 * h);
                    let pb = (c.0 + b.0 * w, c.1 + b.1 * h);
                    self.capsule(pa, pb, 0.5 * stroke, ink);
                    drawn += 1;
                }
            }
        }
    }

    /// A sign: a light or dark panel with a border and rows of glyphs, an arrow or a ringed
    /// letter.
    fn sign(&mut self, c: (f64, f64), hw: f64, hh: f64) {
        let dark = self.rng.uniform() < 0.4;
        let (bg, fg) = if dark { (45.0, 225.0) } else { (228.0, 35.0) };
        self.rect(c, hw + 0.012, hh + 0.012, 0.0, Ink::Paint(fg, 1.0));
        self.rect(c, hw, hh, 0.0, Ink::Paint(bg, 1.0));
        let kind = self.rng.uniform();
        let ink = Ink::Paint(fg, 1.0);
        if kind < 0.5 {
            // Rows of glyphs.
            let gh = (hh * 0.5).min(0.12);
            let rows = ((2.0 * hh) / (1.6 * gh)).floor().max(1.0) as usize;
            let gw = 0.6 * gh;
            let cols = ((2.0 * hw) / (1.5 * gw)).floor().max(1.0) as usize;
            for r in 0..rows {
                for k in 0..cols {
                    if self.rng.uniform() < 0.15 {
                        continue;
                    }
                    let x = c.0 - hw + (k as f64 + 0.5) * 2.0 * hw / cols as f64;
                    let y = c.1 - hh + (r as f64 + 0.5) * 2.0 * hh / rows as f64;
                    self.glyph((x, y), gw, gh, 0.18 * gw + 0.004, ink);
                }
            }
        } else if kind < 0.75 {
            // An arrow.
            let l = 0.8 * hw.min(2.0 * hh);
            let dir = if self.rng.uniform() < 0.5 { 1.0 } else { -1.0 };
            let head = [(0.0, -0.45 * l), (0.5 * l, 0.0), (0.0, 0.45 * l)];
            let head: Vec<(f64, f64)> = head.iter().map(|p| (p.0 * dir, p.1 * dir)).collect();
            self.polygon(c, &head, ink);
            self.rect((c.0 - dir * 0.35 * l, c.1), 0.35 * l, 0.15 * l, 0.0, ink);
        } else {
            // A ring with a letter.
            let r = 0.8 * hw.min(hh);
            self.disk(c, r, ink);
            self.disk(c, 0.8 * r, Ink::Paint(bg, 1.0));
            self.glyph(c, 0.7 * r, 1.0 * r, 0.15 * r, ink);
        }
    }
}

/// Concrete: a base gray with value noise at scales from metres to centimetres.
fn concrete(cv: &mut Canvas, amplitude: f32) {
    let field = cv.noise(&[
        (2.5, 2.5, 0.45),
        (0.64, 0.64, 0.3),
        (0.16, 0.16, 0.2),
        (0.04, 0.04, 0.16),
        (0.012, 0.012, 0.12),
    ]);
    cv.add(&field, amplitude);
}

fn car_park_texture(class: SurfaceClass, seed: u64) -> Texture {
    let seed = seed
        .wrapping_mul(0x9e37_79b9_7f4a_7c15)
        .wrapping_add(class.index() as u64 * 0x2545_f491_4f6c_dd1d);
    let (texel, base) = match class {
        SurfaceClass::Floor => (0.006, 108.0),
        SurfaceClass::Ceiling => (0.008, 150.0),
        SurfaceClass::Wall => (0.005, 150.0),
        SurfaceClass::Pillar => (0.004, 160.0),
        SurfaceClass::Box => (0.004, 130.0),
        SurfaceClass::Marking => (0.008, 205.0),
    };
    let mut cv = Canvas::new(10, texel, base, seed);
    let p = cv.period();
    match class {
        SurfaceClass::Wall => {
            concrete(&mut cv, 36.0);
            // Vertical water streaks and stains.
            let streaks = cv.noise(&[(0.16, 2.5, 1.0), (0.04, 0.64, 0.5)]);
            for (v, s) in cv.data.iter_mut().zip(&streaks) {
                *v -= 22.0 * s.max(0.0);
            }
            cv.stains(10, (0.1, 0.35), -22.0, (0.0, p));
            // Formwork panels 1.28 m wide, joints and tie holes.
            let panel = p / 4.0;
            for k in 0..4 {
                let x = k as f64 * panel;
                cv.rect((x, 0.5 * p), 0.002, 0.5 * p, 0.0, Ink::Shade(-40.0));
                for h in [1.28, 2.56] {
                    cv.rect(
                        (x + 0.5 * panel, h),
                        0.5 * panel,
                        0.002,
                        0.0,
                        Ink::Shade(-30.0),
                    );
                }
                for j in 0..8 {
                    for i in 0..2 {
                        let c = (
                            x + (0.25 + 0.5 * i as f64) * panel + cv.uniform(-0.01, 0.01),
                            (0.32 + 0.64 * j as f64) + cv.uniform(-0.01, 0.01),
                        );
                        cv.disk(c, 0.014, Ink::Paint(55.0, 1.0));
                        cv.disk(c, 0.006, Ink::Paint(25.0, 1.0));
                    }
                }
            }
            cv.speckles(3000, (0.0015, 0.005), (-45.0, -15.0), (0.0, p));
            cv.speckles(800, (0.002, 0.004), (10.0, 25.0), (0.0, p));
            // Bug holes and spalls (1–2.5 cm), patches and small stickers.
            cv.speckles(700, (0.006, 0.014), (-40.0, -15.0), (0.0, p));
            for _ in 0..50 {
                let c = (cv.uniform(0.0, p), cv.uniform(0.1, 2.7));
                let (hw, hh) = (cv.uniform(0.01, 0.05), cv.uniform(0.01, 0.04));
                let v = if cv.rng.uniform() < 0.5 { 60.0 } else { 215.0 };
                let a = cv.uniform(-0.3, 0.3);
                cv.rect(c, hw, hh, a, Ink::Paint(v, 0.9));
            }
            // Painted band at the bottom with a light stripe on top.
            let band = 0.9;
            let inv = 1.0 / cv.texel;
            let n = cv.n;
            for y in 0..n {
                let t = (y as f64 + 0.5) / inv;
                let w = smoothstep(band as f32 + 0.004, band as f32 - 0.004, t as f32);
                if w > 0.0 {
                    for v in &mut cv.data[y * n..(y + 1) * n] {
                        let painted = 92.0 + (*v - 150.0) * 0.45;
                        *v += (painted - *v) * w;
                    }
                }
            }
            cv.rect(
                (0.5 * p, band + 0.03),
                0.5 * p + 0.01,
                0.03,
                0.0,
                Ink::Paint(215.0, 1.0),
            );
            // Bumper scuffs.
            for _ in 0..40 {
                let a = (cv.uniform(0.0, p), cv.uniform(0.15, 0.6));
                let l = cv.uniform(0.05, 0.3);
                let b = (a.0 + l, a.1 + cv.uniform(-0.02, 0.02));
                let r = cv.uniform(0.002, 0.005);
                cv.capsule(a, b, r, Ink::Shade(-35.0));
            }
            // Signs and posters between 1.15 and 2.4 m.
            let mut x = cv.uniform(0.0, 0.8);
            while x < p - 0.5 {
                let hw = cv.uniform(0.15, 0.45);
                let hh = cv.uniform(0.12, 0.35);
                let y = cv.uniform(1.2 + hh, 2.4 - hh);
                cv.sign((x + hw, y), hw, hh);
                x += 2.0 * hw + cv.uniform(0.3, 1.2);
            }
        }
        SurfaceClass::Floor => {
            concrete(&mut cv, 30.0);
            cv.speckles(9000, (0.002, 0.006), (-35.0, -10.0), (0.0, p));
            cv.speckles(5000, (0.002, 0.005), (10.0, 30.0), (0.0, p));
            // Coarse aggregate, patches and drips (1–3 cm), visible from a few metres.
            cv.speckles(1800, (0.008, 0.02), (-35.0, -12.0), (0.0, p));
            cv.speckles(900, (0.006, 0.015), (12.0, 35.0), (0.0, p));
            cv.stains(14, (0.08, 0.4), -28.0, (0.0, p));
            // Tyre marks: soft dark arcs.
            for _ in 0..6 {
                let c = (cv.uniform(0.0, p), cv.uniform(0.0, p));
                let r = cv.uniform(1.5, 5.0);
                let a0 = cv.uniform(0.0, std::f64::consts::TAU);
                let span = cv.uniform(0.4, 1.2);
                let w = cv.uniform(0.06, 0.1);
                let steps = (r * span / 0.05).ceil() as usize;
                for k in 0..steps {
                    let (t0, t1) = (
                        a0 + span * k as f64 / steps as f64,
                        a0 + span * (k + 1) as f64 / steps as f64,
                    );
                    let pa = (c.0 + r * t0.cos(), c.1 + r * t0.sin());
                    let pb = (c.0 + r * t1.cos(), c.1 + r * t1.sin());
                    cv.capsule(pa, pb, w, Ink::Shade(-2.5));
                }
            }
            cv.cracks(12, 40, 0.03, 0.003, -30.0);
            // Worn paint: arrows and numbers.
            for _ in 0..3 {
                let c = (cv.uniform(0.0, p), cv.uniform(0.0, p));
                let l = cv.uniform(0.4, 0.8);
                let head = [(0.0, -0.3 * l), (0.4 * l, 0.0), (0.0, 0.3 * l)];
                cv.polygon(c, &head, Ink::Paint(200.0, 0.85));
                cv.rect(
                    (c.0 - 0.4 * l, c.1),
                    0.4 * l,
                    0.08 * l,
                    0.0,
                    Ink::Paint(200.0, 0.85),
                );
            }
            for _ in 0..4 {
                let c = (cv.uniform(0.0, p), cv.uniform(0.0, p));
                for k in 0..3 {
                    let g = (c.0 + k as f64 * 0.22, c.1);
                    cv.glyph(g, 0.16, 0.3, 0.035, Ink::Paint(200.0, 0.85));
                }
            }
            let wear = cv.noise(&[(0.08, 0.08, 1.0), (0.02, 0.02, 0.6)]);
            for (v, w) in cv.data.iter_mut().zip(&wear) {
                if *v > 160.0 {
                    *v -= 40.0 * w.max(0.0);
                }
            }
        }
        SurfaceClass::Ceiling => {
            concrete(&mut cv, 30.0);
            cv.stains(8, (0.2, 0.5), -20.0, (0.0, p));
            cv.speckles(2500, (0.003, 0.008), (-35.0, -12.0), (0.0, p));
            cv.speckles(900, (0.01, 0.025), (-35.0, -15.0), (0.0, p));
            // Pipes along s.
            for _ in 0..3 {
                let y = cv.uniform(0.0, p);
                let r = cv.uniform(0.02, 0.05);
                cv.rect((0.5 * p, y), 0.5 * p + 0.01, r, 0.0, Ink::Paint(75.0, 1.0));
                cv.rect(
                    (0.5 * p, y - 0.4 * r),
                    0.5 * p + 0.01,
                    0.2 * r,
                    0.0,
                    Ink::Paint(140.0, 1.0),
                );
                // Hangers.
                let mut x = cv.uniform(0.0, 0.5);
                while x < p {
                    cv.rect((x, y), 0.015, r + 0.02, 0.0, Ink::Paint(60.0, 1.0));
                    x += cv.uniform(0.8, 1.6);
                }
            }
            // Light fixtures in rows.
            for row in 0..2 {
                let y = (row as f64 + 0.5) * 0.5 * p + cv.uniform(-0.3, 0.3);
                for k in 0..4 {
                    let x = (k as f64 + 0.5) * 0.25 * p;
                    cv.rect((x, y), 0.62, 0.1, 0.0, Ink::Paint(85.0, 1.0));
                    cv.rect((x, y), 0.58, 0.06, 0.0, Ink::Paint(248.0, 1.0));
                    cv.rect((x, y), 0.005, 0.1, 0.0, Ink::Paint(85.0, 1.0));
                }
            }
            // Sprinkler heads.
            for _ in 0..30 {
                let c = (cv.uniform(0.0, p), cv.uniform(0.0, p));
                cv.disk(c, 0.025, Ink::Paint(200.0, 1.0));
                cv.disk(c, 0.01, Ink::Paint(40.0, 1.0));
            }
        }
        SurfaceClass::Pillar => {
            concrete(&mut cv, 34.0);
            cv.speckles(2500, (0.0015, 0.004), (-45.0, -15.0), (0.0, p));
            cv.stains(6, (0.08, 0.25), -20.0, (1.0, p));
            // Hazard stripes up to 1 m: 45° stripes of 0.128 m period.
            let period = p / 32.0;
            let n = cv.n;
            for y in 0..n {
                let t = (y as f64 + 0.5) * cv.texel;
                let band = smoothstep(1.004, 0.996, t as f32);
                if band <= 0.0 {
                    continue;
                }
                for x in 0..n {
                    let s = (x as f64 + 0.5) * cv.texel;
                    let phase = ((s + t) / period).rem_euclid(1.0);
                    // Distance to the nearest stripe edge, metres across the stripe.
                    let d = ((phase - 0.5).abs() - 0.25) * period / std::f64::consts::SQRT_2;
                    let light = (0.5 + d / cv.texel).clamp(0.0, 1.0) as f32;
                    let v = &mut cv.data[y * n + x];
                    let noise = (*v - 160.0) * 0.3;
                    let paint = 45.0 + 170.0 * light + noise;
                    *v += (paint - *v) * band;
                }
            }
            cv.rect(
                (0.5 * p, 1.02),
                0.5 * p + 0.01,
                0.02,
                0.0,
                Ink::Paint(40.0, 1.0),
            );
            // Number plates every 0.5 m around the pillar at 1.6 m.
            let mut x = 0.25;
            while x < p {
                cv.rect((x, 1.65), 0.13, 0.13, 0.0, Ink::Paint(230.0, 1.0));
                cv.glyph((x - 0.045, 1.65), 0.06, 0.14, 0.018, Ink::Paint(30.0, 1.0));
                cv.glyph((x + 0.045, 1.65), 0.06, 0.14, 0.018, Ink::Paint(30.0, 1.0));
                x += 0.5;
            }
        }
        SurfaceClass::Box => {
            let field = cv.noise(&[(1.0, 1.0, 0.5), (0.1, 0.1, 0.25), (0.016, 0.016, 0.25)]);
            cv.add(&field, 14.0);
            // Panels of slightly different shades with seams.
            for _ in 0..14 {
                let c = (cv.uniform(0.0, p), cv.uniform(0.0, p));
                let (hw, hh) = (cv.uniform(0.2, 0.7), cv.uniform(0.15, 0.5));
                let d = cv.uniform(-25.0, 25.0) as f32;
                cv.rect(c, hw, hh, 0.0, Ink::Shade(d));
                cv.rect((c.0 - hw, c.1), 0.002, hh, 0.0, Ink::Shade(-40.0));
            }
            // Windows with a reflection.
            for _ in 0..7 {
                let c = (cv.uniform(0.0, p), cv.uniform(0.0, p));
                let (hw, hh) = (cv.uniform(0.25, 0.6), cv.uniform(0.15, 0.25));
                cv.rect(c, hw + 0.02, hh + 0.02, 0.0, Ink::Paint(25.0, 1.0));
                cv.rect(c, hw, hh, 0.0, Ink::Paint(55.0, 1.0));
                cv.rect((c.0 + 0.3 * hw, c.1), 0.04, hh, 0.6, Ink::Shade(45.0));
            }
            // Wheels.
            for _ in 0..6 {
                let c = (cv.uniform(0.0, p), cv.uniform(0.0, p));
                cv.disk(c, 0.31, Ink::Paint(30.0, 1.0));
                cv.disk(c, 0.19, Ink::Paint(150.0, 1.0));
                for k in 0..5 {
                    let a = k as f64 * std::f64::consts::TAU / 5.0;
                    let e = (c.0 + 0.15 * a.cos(), c.1 + 0.15 * a.sin());
                    cv.capsule(c, e, 0.02, Ink::Paint(60.0, 1.0));
                }
                cv.disk(c, 0.04, Ink::Paint(200.0, 1.0));
            }
            // Number plates and lights.
            for _ in 0..5 {
                let c = (cv.uniform(0.0, p), cv.uniform(0.0, p));
                cv.rect(c, 0.26, 0.056, 0.0, Ink::Paint(235.0, 1.0));
                for k in 0..6 {
                    let g = (c.0 - 0.2 + k as f64 * 0.08, c.1);
                    cv.glyph(g, 0.04, 0.075, 0.011, Ink::Paint(25.0, 1.0));
                }
            }
            for _ in 0..8 {
                let c = (cv.uniform(0.0, p), cv.uniform(0.0, p));
                let bright = if cv.rng.uniform() < 0.5 { 235.0 } else { 70.0 };
                let (hw, hh) = (cv.uniform(0.06, 0.14), cv.uniform(0.03, 0.06));
                cv.rect(c, hw, hh, 0.0, Ink::Paint(bright, 1.0));
            }
            cv.speckles(2000, (0.0015, 0.004), (-40.0, 30.0), (0.0, p));
        }
        SurfaceClass::Marking => {
            let wear = cv.noise(&[(0.32, 0.32, 0.5), (0.064, 0.064, 0.3), (0.016, 0.016, 0.2)]);
            for (v, w) in cv.data.iter_mut().zip(&wear) {
                *v -= 60.0 * (w - 0.1).max(0.0);
            }
            cv.speckles(6000, (0.003, 0.008), (-90.0, -40.0), (0.0, p));
        }
    }
    for v in &mut cv.data {
        *v = v.clamp(0.0, 255.0);
    }
    let (data, log2, texel) = (cv.data, cv.log2, cv.texel);
    // Constants above: a texel size of 4–8 mm is always valid.
    Texture::from_levels(data, log2, texel).unwrap_or_else(|_| Texture {
        levels: vec![vec![128]],
        log2: 0,
        texel_size: 1.0,
        mean: 128.0,
    })
}
