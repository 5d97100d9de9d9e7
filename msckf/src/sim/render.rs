//! A fast stereo renderer of a [`Scene`] through real camera models.
//!
//! At construction every pixel centre of each camera is unprojected once with the camera's own
//! model ([`CameraModel::pixel_to_normalized`], distortion included) into a ray `r = (x, y, 1)`
//! in the camera frame, stored by 16 × 16-pixel tiles together with `β = α ‖r‖²`, `α` the
//! square root of the pixel's solid angle. Per frame and camera, the surfaces near the camera
//! are moved into the camera frame; each tile keeps those whose bounding cone meets the tile's
//! cone of rays; per pixel the nearest hit is `t = d / (n·r)` (the depth along the optical
//! axis) for the plane `n·p = d`, inside the rectangle's `(s, t)` bounds; the texture is looked
//! up trilinearly at the level `λ = log₂(|d| β / (n·r)² / texel)` (the pixel's footprint along
//! its long axis), with two taps along the long axis at grazing incidence. Contrast fades into a
//! fog level between `fog_start` and `max_depth`, then gain, vignetting, offset and seeded
//! sensor noise are applied. [`StereoRenderer::render_exposure`] renders a motion-blurred frame:
//! the mean of noise-free sub-frames at poses along the exposure ([`interpolate_pose`]), the
//! noise added once. See `docs/msckf-sim.md`.

use super::scene::Scene;
use super::texture::{ATLAS_LEVELS, Atlas, TextureSet};
use crate::camera::CameraModel;
use crate::error::SimulationError;
use image::GrayImage;
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector2, Vector3};

/// `1.5 · 2²³`: adding it rounds an `f32` below 2²² in magnitude to an integer held in the
/// low mantissa bits.
const MAGIC: f32 = 12_582_912.0;

/// Tile side, pixels.
const TILE: usize = 16;
const TILE_PIXELS: usize = TILE * TILE;
/// Super-tile side, tiles.
const SUPER: usize = 4;
/// "No surface" in the per-pixel surface index.
const NONE: u32 = u32::MAX;
/// A surface whose angular radius seen from the camera exceeds this is tested in every tile.
const MAX_CONE: f64 = 1.45;

/// Rendering parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct RenderConfig {
    /// Standard deviation of the sensor noise, gray levels (approximately Gaussian: the sum of
    /// four uniform bytes, truncated at ±3.5 σ).
    pub noise_sigma: f64,
    /// Gain (exposure) applied to the scene's gray levels.
    pub gain: f64,
    /// Offset added after the gain, gray levels.
    pub offset: f64,
    /// Vignetting: brightness falls by `vignetting · (x² + y²)` at the normalised image point
    /// `(x, y)`.
    pub vignetting: f64,
    /// Depth along the optical axis beyond which nothing is drawn (fog), m.
    pub max_depth: f64,
    /// Depth at which the contrast starts fading linearly into the fog, m.
    pub fog_start: f64,
    /// Gray level of the fog and of rays that hit nothing; `None`: the textures' mean.
    pub fog_level: Option<f64>,
    /// Two texture taps along the footprint's long axis at grazing incidence (sharper floors
    /// and far walls without aliasing); otherwise one isotropic tap.
    pub anisotropic: bool,
    /// Added to the mip level (positive: blurrier).
    pub lod_bias: f64,
    /// Seed of the sensor noise (the noise of a frame depends on the seed, the frame index and
    /// the camera only).
    pub seed: u64,
}

impl Default for RenderConfig {
    /// σ = 2 gray levels, gain 1, offset 0, vignetting 0.1, fog from 18 m to 30 m, the
    /// textures' mean as fog, anisotropic taps, no bias, seed 1.
    fn default() -> Self {
        Self {
            noise_sigma: 2.0,
            gain: 1.0,
            offset: 0.0,
            vignetting: 0.1,
            max_depth: 30.0,
            fog_start: 18.0,
            fog_level: None,
            anisotropic: true,
            lod_bias: 0.0,
            seed: 1,
        }
    }
}

/// A cone of directions: unit axis and the cosine and sine of its half angle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Cone {
    axis: [f32; 3],
    cos: f32,
    sin: f32,
}

impl Cone {
    fn from_dirs(dirs: &[Vector3<f64>]) -> Option<Self> {
        let sum: Vector3<f64> = dirs.iter().sum();
        let n = sum.norm();
        if dirs.is_empty() || n.is_nan() || n <= 1e-9 {
            return None;
        }
        let axis = sum / n;
        let half = dirs
            .iter()
            .map(|d| axis.dot(d).clamp(-1.0, 1.0).acos())
            .fold(0.0, f64::max);
        Some(Self::new(axis, half))
    }

    fn new(axis: Vector3<f64>, half: f64) -> Self {
        let half = (half + 1e-4).min(std::f64::consts::PI);
        Self {
            axis: [axis.x as f32, axis.y as f32, axis.z as f32],
            cos: half.cos() as f32,
            sin: half.sin() as f32,
        }
    }

    fn half(&self) -> f64 {
        f64::from(self.cos).clamp(-1.0, 1.0).acos()
    }

    fn axis(&self) -> Vector3<f64> {
        Vector3::new(
            f64::from(self.axis[0]),
            f64::from(self.axis[1]),
            f64::from(self.axis[2]),
        )
    }

    fn dot(&self, v: &[f32; 3]) -> f32 {
        self.axis[0] * v[0] + self.axis[1] * v[1] + self.axis[2] * v[2]
    }

    /// Whether two cones share a direction.
    #[inline]
    fn meets(&self, other: &Cone) -> bool {
        // angle < β₁ + β₂ ⇔ cos(angle) > cos β₁ cos β₂ − sin β₁ sin β₂ (when β₁ + β₂ < π).
        let c = self.cos * other.cos - self.sin * other.sin;
        let wide = self.cos * other.sin + self.sin * other.cos < 0.0 && c < 0.0;
        wide || self.dot(&other.axis) >= c
    }

    /// Whether a direction `r` of the cone has `m·r > 0` (`m` unit).
    #[inline]
    fn meets_halfspace(&self, m: &[f32; 3]) -> bool {
        self.dot(m) > -self.sin
    }
}

/// One camera's precomputed rays, tiled.
#[derive(Debug, Clone)]
struct View {
    width: usize,
    height: usize,
    tiles_x: usize,
    tiles_y: usize,
    /// Per tile, `TILE_PIXELS` entries each (NaN outside the image or the camera's valid
    /// region).
    xs: Vec<f32>,
    ys: Vec<f32>,
    betas: Vec<f32>,
    tile_cones: Vec<Option<Cone>>,
    /// Rays `(x, y)` of the four points one pixel outside each tile's corners (for occlusion
    /// culling), if the camera can unproject them.
    tile_corners: Vec<Option<[[f32; 4]; 2]>>,
    super_cones: Vec<Option<Cone>>,
    image_cone: Cone,
    /// Largest `‖r‖` (depth → distance).
    max_norm: f64,
}

impl View {
    fn new<C: CameraModel>(cam: &C) -> Result<Self, SimulationError> {
        let (w, h) = cam.resolution();
        let (w, h) = (w as usize, h as usize);
        // Unit rays of every pixel centre (None outside the valid region).
        let rays: Vec<Option<Vector3<f64>>> = (0..w * h)
            .map(|i| {
                let px = Vector2::new((i % w) as f64, (i / w) as f64);
                cam.pixel_to_normalized(&px)
                    .ok()
                    .filter(|x| x.x.is_finite() && x.y.is_finite())
                    .map(|x| Vector3::new(x.x, x.y, 1.0))
            })
            .collect();
        let centre = Vector2::new(w as f64 / 2.0, h as f64 / 2.0);
        // A rough focal length for pixels without neighbours.
        let xc = cam.pixel_to_normalized(&centre)?;
        let xr = cam.pixel_to_normalized(&(centre + Vector2::new(1.0, 0.0)))?;
        let fallback = (xr - xc).norm();
        let unit = |i: usize| rays[i].map(|r| r.normalize());
        let (tiles_x, tiles_y) = (w.div_ceil(TILE), h.div_ceil(TILE));
        let n = tiles_x * tiles_y * TILE_PIXELS;
        let (mut xs, mut ys, mut betas) = (vec![f32::NAN; n], vec![f32::NAN; n], vec![0f32; n]);
        let mut tile_cones = vec![None; tiles_x * tiles_y];
        let mut tile_corners = vec![None; tiles_x * tiles_y];
        let mut max_norm = 1.0f64;
        let mut dirs = Vec::with_capacity(TILE_PIXELS);
        for ty in 0..tiles_y {
            for tx in 0..tiles_x {
                let tile = ty * tiles_x + tx;
                dirs.clear();
                for r in 0..TILE {
                    for c in 0..TILE {
                        let (u, v) = (tx * TILE + c, ty * TILE + r);
                        if u >= w || v >= h {
                            continue;
                        }
                        let i = v * w + u;
                        let Some(ray) = rays[i] else { continue };
                        let Some(e) = unit(i) else { continue };
                        // Solid angle from central differences of the unit rays.
                        let diff = |a: Option<usize>, b: Option<usize>| -> Option<Vector3<f64>> {
                            match (a.and_then(unit), b.and_then(unit)) {
                                (Some(p), Some(q)) => Some((q - p) * 0.5),
                                (None, Some(q)) => Some(q - e),
                                (Some(p), None) => Some(e - p),
                                _ => None,
                            }
                        };
                        let du = diff((u > 0).then(|| i - 1), (u + 1 < w).then(|| i + 1));
                        let dv = diff((v > 0).then(|| i - w), (v + 1 < h).then(|| i + w));
                        let alpha = match (du, dv) {
                            (Some(a), Some(b)) => a.cross(&b).norm().sqrt(),
                            _ => fallback,
                        };
                        let k = tile * TILE_PIXELS + r * TILE + c;
                        let norm2 = ray.norm_squared();
                        xs[k] = ray.x as f32;
                        ys[k] = ray.y as f32;
                        betas[k] = (alpha * norm2) as f32;
                        max_norm = max_norm.max(norm2.sqrt());
                        dirs.push(e);
                    }
                }
                tile_cones[tile] = Cone::from_dirs(&dirs);
                let (x0, y0) = (tx * TILE, ty * TILE);
                let (x1, y1) = ((x0 + TILE).min(w), (y0 + TILE).min(h));
                let corners = [
                    (x0 as f64 - 1.0, y0 as f64 - 1.0),
                    (x1 as f64, y0 as f64 - 1.0),
                    (x1 as f64, y1 as f64),
                    (x0 as f64 - 1.0, y1 as f64),
                ]
                .map(|(u, v)| {
                    cam.pixel_to_normalized(&Vector2::new(u, v))
                        .ok()
                        .filter(|x| x.x.is_finite() && x.y.is_finite())
                        .map(|x| [x.x as f32, x.y as f32])
                });
                tile_corners[tile] = match corners {
                    [Some(a), Some(b), Some(c), Some(d)] => {
                        Some([[a[0], b[0], c[0], d[0]], [a[1], b[1], c[1], d[1]]])
                    }
                    _ => None,
                };
            }
        }
        let (sx, sy) = (tiles_x.div_ceil(SUPER), tiles_y.div_ceil(SUPER));
        let mut super_cones = vec![None; sx * sy];
        let mut all = Vec::new();
        for j in 0..sy {
            for i in 0..sx {
                let members: Vec<Cone> = (0..SUPER * SUPER)
                    .filter_map(|k| {
                        let (tx, ty) = (i * SUPER + k % SUPER, j * SUPER + k / SUPER);
                        (tx < tiles_x && ty < tiles_y)
                            .then(|| tile_cones[ty * tiles_x + tx])
                            .flatten()
                    })
                    .collect();
                super_cones[j * sx + i] = enclosing(&members);
                all.extend(super_cones[j * sx + i]);
            }
        }
        let image_cone = enclosing(&all).ok_or(SimulationError::InvalidParameter {
            name: "camera",
            value: f64::NAN,
            reason: "no pixel of the camera can be unprojected",
        })?;
        Ok(Self {
            width: w,
            height: h,
            tiles_x,
            tiles_y,
            xs,
            ys,
            betas,
            tile_cones,
            tile_corners,
            super_cones,
            image_cone,
            max_norm,
        })
    }
}

/// A cone containing cones.
fn enclosing(cones: &[Cone]) -> Option<Cone> {
    let axes: Vec<Vector3<f64>> = cones.iter().map(Cone::axis).collect();
    let sum: Vector3<f64> = axes.iter().sum();
    let n = sum.norm();
    if cones.is_empty() || n.is_nan() || n <= 1e-9 {
        return None;
    }
    let axis = sum / n;
    let half = cones
        .iter()
        .zip(&axes)
        .map(|(c, a)| axis.dot(a).clamp(-1.0, 1.0).acos() + c.half())
        .fold(0.0, f64::max);
    Some(Cone::new(axis, half))
}

/// A surface in the camera frame, f32, for one frame: the plane `n·p = d`, the texture axes
/// scaled to texels (`xt = t (U·r) − OU`, `yt = t (V·r) − OV` for the point `t r`) and the
/// texel bounds of the rectangle.
#[derive(Debug, Clone, Copy, Default)]
struct Params {
    n: [f32; 3],
    d: f32,
    u: [f32; 3],
    ou: f32,
    v: [f32; 3],
    ov: f32,
    s_lo: f32,
    s_hi: f32,
    q_lo: f32,
    q_hi: f32,
    /// `|d| / texel`: the footprint in texels is `lod · β / (n·r)²`.
    lod: f32,
    albedo: f32,
    class: u8,
    /// Unbounded plane: tiles are tested against the half space `m·r > 0`.
    plane: bool,
    everywhere: bool,
    m: [f32; 3],
    cone: Cone,
    /// Smallest depth of the rectangle's corners (−∞ for planes).
    zmin: f32,
}

/// The per-pixel constants of a surface for shading.
#[derive(Debug, Clone, Copy, Default)]
struct Shade {
    lod: f32,
    albedo: f32,
    /// Last mip level.
    top: f32,
    log2: u32,
    base: u32,
}

/// Per-tile scratch (structure of arrays, so the stages vectorise).
#[derive(Debug, Clone)]
struct TileScratch {
    // Nearest hit per pixel.
    t: [f32; TILE_PIXELS],
    xt: [f32; TILE_PIXELS],
    yt: [f32; TILE_PIXELS],
    nr: [f32; TILE_PIXELS],
    ur: [f32; TILE_PIXELS],
    vr: [f32; TILE_PIXELS],
    id: [u32; TILE_PIXELS],
    // Per-pixel surface constants.
    lod: [f32; TILE_PIXELS],
    albedo: [f32; TILE_PIXELS],
    top: [f32; TILE_PIXELS],
    /// Atlas offset of the class's level 0.
    base: [u32; TILE_PIXELS],
    /// log₂ of the class's level-0 side.
    log2: [u32; TILE_PIXELS],
    // Filter set-up.
    ox: [f32; TILE_PIXELS],
    oy: [f32; TILE_PIXELS],
    l0: [u32; TILE_PIXELS],
    l1: [u32; TILE_PIXELS],
    fl: [f32; TILE_PIXELS],
    // One fetch.
    idx: [u32; TILE_PIXELS],
    // One level.
    scale: [f32; TILE_PIXELS],
    side: [f32; TILE_PIXELS],
    mask: [u32; TILE_PIXELS],
    level_base: [u32; TILE_PIXELS],
    wl: [f32; TILE_PIXELS],
    fx: [f32; TILE_PIXELS],
    fy: [f32; TILE_PIXELS],
    q: [u32; TILE_PIXELS],
    acc: [f32; TILE_PIXELS],
    out: [u8; TILE_PIXELS],
    /// `gain · vignetting · value + offset` before noise and quantisation (exposure renders);
    /// −∞ outside the camera's valid region.
    raw: [f32; TILE_PIXELS],
}

impl TileScratch {
    fn new() -> Box<Self> {
        Box::new(Self {
            t: [0.0; TILE_PIXELS],
            xt: [0.0; TILE_PIXELS],
            yt: [0.0; TILE_PIXELS],
            nr: [0.0; TILE_PIXELS],
            ur: [0.0; TILE_PIXELS],
            vr: [0.0; TILE_PIXELS],
            id: [NONE; TILE_PIXELS],
            lod: [0.0; TILE_PIXELS],
            albedo: [0.0; TILE_PIXELS],
            top: [0.0; TILE_PIXELS],
            base: [0; TILE_PIXELS],
            log2: [0; TILE_PIXELS],
            ox: [0.0; TILE_PIXELS],
            oy: [0.0; TILE_PIXELS],
            l0: [0; TILE_PIXELS],
            l1: [0; TILE_PIXELS],
            fl: [0.0; TILE_PIXELS],
            idx: [0; TILE_PIXELS],
            scale: [0.0; TILE_PIXELS],
            side: [0.0; TILE_PIXELS],
            mask: [0; TILE_PIXELS],
            level_base: [0; TILE_PIXELS],
            wl: [0.0; TILE_PIXELS],
            fx: [0.0; TILE_PIXELS],
            fy: [0.0; TILE_PIXELS],
            q: [0; TILE_PIXELS],
            acc: [0.0; TILE_PIXELS],
            out: [0; TILE_PIXELS],
            raw: [0.0; TILE_PIXELS],
        })
    }
}

/// A stereo renderer (see the module documentation). Allocates only in [`StereoRenderer::new`]
/// and when a scene, or a view, holds more surfaces than any before (and a scene's textures are
/// drawn on its first render unless [`Scene::textures`] was called before).
///
/// The per-frame code is compiled in this crate; construction unprojects every pixel through
/// the camera models, which are generic, so build the calling crate with optimisation (about
/// 0.2 s per 672 × 376 pair optimised, seconds without).
#[derive(Debug, Clone)]
pub struct StereoRenderer<C0, C1> {
    cam0: C0,
    cam1: C1,
    core: RenderCore,
}

/// Everything of the renderer but the camera models (so the per-frame code is not generic and
/// is compiled once, optimised, in this crate).
#[derive(Debug, Clone)]
struct RenderCore {
    t_cam1_cam0: Isometry3<f64>,
    config: RenderConfig,
    views: [View; 2],
    // Scratch.
    stamps: Vec<u32>,
    stamp: u32,
    candidates: Vec<u32>,
    params: Vec<Params>,
    shades: Vec<Shade>,
    super_list: Vec<u32>,
    tile_list: Vec<u32>,
    /// Per tile-list entry: the largest depth over the tile if the surface covers the whole
    /// tile (else ∞), and the smallest depth over the tile.
    depths: Vec<(f32, f32)>,
    scratch: Box<TileScratch>,
    /// Per camera, the sum of the sub-frames of an exposure before noise (row-major; NaN where
    /// no tile is shaded). Allocated by the first [`StereoRenderer::render_exposure`].
    accum: [Vec<f64>; 2],
}

fn f3(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// `log₂ x` for positive finite `x`, piecewise linear between powers of two (error < 0.09,
/// continuous and monotonic, so mip levels change smoothly).
#[inline(always)]
fn fast_log2(x: f32) -> f32 {
    (x.to_bits() as i32) as f32 * (1.0 / (1u32 << 23) as f32) - 127.0
}

/// `⌊x⌋` (or `x − 1` at exact integers, which bilinear weights make equivalent) and the
/// fraction in `[0, 1]`, for `|x| < 2²²`, branch-free.
#[inline(always)]
fn floor_frac(x: f32) -> (i32, f32) {
    let r = (x - 0.5) + MAGIC;
    let i = (r.to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32);
    (i, x - (r - MAGIC))
}

/// A 32-bit integer hash (Chris Wellons' lowbias32).
#[inline(always)]
fn hash32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The integer value of an integer-valued `f32` in `[0, 2²³)`, branch-free.
#[inline(always)]
fn to_int(v: f32) -> u32 {
    const TWO23: f32 = 8_388_608.0;
    (v + TWO23).to_bits().wrapping_sub(TWO23.to_bits())
}

#[inline(always)]
fn select(m: u32, a: f32, b: f32) -> f32 {
    f32::from_bits((a.to_bits() & m) | (b.to_bits() & !m))
}

#[inline(always)]
fn mask(b: bool) -> u32 {
    0u32.wrapping_sub(u32::from(b))
}

impl<C0: CameraModel, C1: CameraModel> StereoRenderer<C0, C1> {
    /// A renderer for two cameras; `t_cam1_cam0` maps cam0 points into cam1. Unprojects every
    /// pixel of both cameras once.
    ///
    /// # Errors
    /// [`SimulationError::NonFinite`] for a non-finite transform, [`SimulationError::InvalidParameter`] for
    /// unusable configuration values (negative noise, gain or vignetting, `fog_start` not in
    /// `[0, max_depth)`) or a camera that cannot unproject any pixel, [`SimulationError::Camera`] when
    /// a camera cannot unproject its image centre.
    pub fn new(
        cam0: C0,
        cam1: C1,
        t_cam1_cam0: Isometry3<f64>,
        config: RenderConfig,
    ) -> Result<Self, SimulationError> {
        let t = &t_cam1_cam0;
        if !(t.translation.vector.iter().all(|v| v.is_finite())
            && t.rotation.coords.iter().all(|v| v.is_finite()))
        {
            return Err(SimulationError::NonFinite {
                what: "t_cam1_cam0",
            });
        }
        for (name, v) in [
            ("noise_sigma", config.noise_sigma),
            ("gain", config.gain),
            ("vignetting", config.vignetting),
            ("fog_start", config.fog_start),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(SimulationError::InvalidParameter {
                    name,
                    value: v,
                    reason: "must be finite and non-negative",
                });
            }
        }
        for (name, v) in [
            ("offset", config.offset),
            ("lod_bias", config.lod_bias),
            ("fog_level", config.fog_level.unwrap_or(0.0)),
        ] {
            if !v.is_finite() {
                return Err(SimulationError::InvalidParameter {
                    name,
                    value: v,
                    reason: "must be finite",
                });
            }
        }
        if !(config.max_depth.is_finite() && config.max_depth > config.fog_start) {
            return Err(SimulationError::InvalidParameter {
                name: "max_depth",
                value: config.max_depth,
                reason: "must be finite and larger than fog_start",
            });
        }
        let views = [View::new(&cam0)?, View::new(&cam1)?];
        let core = RenderCore {
            t_cam1_cam0,
            config,
            views,
            stamps: Vec::new(),
            stamp: 0,
            candidates: Vec::with_capacity(4096),
            params: Vec::with_capacity(4096),
            shades: Vec::with_capacity(4096),
            super_list: Vec::with_capacity(4096),
            tile_list: Vec::with_capacity(4096),
            depths: Vec::with_capacity(4096),
            scratch: TileScratch::new(),
            accum: [Vec::new(), Vec::new()],
        };
        Ok(Self { cam0, cam1, core })
    }

    /// The configuration.
    pub fn config(&self) -> &RenderConfig {
        &self.core.config
    }

    /// The left camera.
    pub fn cam0(&self) -> &C0 {
        &self.cam0
    }

    /// The right camera.
    pub fn cam1(&self) -> &C1 {
        &self.cam1
    }

    /// Two black images of the cameras' sizes, to render into.
    pub fn new_images(&self) -> (GrayImage, GrayImage) {
        let [a, b] = &self.core.views;
        (
            GrayImage::new(a.width as u32, a.height as u32),
            GrayImage::new(b.width as u32, b.height as u32),
        )
    }

    /// Renders the stereo pair seen from `t_world_cam0` (maps cam0 points to the world; camera
    /// axes `z` forward, `x` right, `y` down). `frame_index` selects the sensor noise: the same
    /// scene, pose, index and configuration give the same bytes.
    ///
    /// # Errors
    /// [`SimulationError::NonFinite`] for a non-finite pose, [`SimulationError::ImageSize`] when an image
    /// does not have its camera's size.
    pub fn render(
        &mut self,
        scene: &Scene,
        t_world_cam0: &Isometry3<f64>,
        frame_index: u64,
        left: &mut GrayImage,
        right: &mut GrayImage,
    ) -> Result<(), SimulationError> {
        self.core
            .render(scene, t_world_cam0, frame_index, left, right)
    }

    /// Renders the stereo pair of an exposure during which cam0 moves through `t_world_cam0`
    /// (motion blur): each pose gives a noise-free sub-frame (the same shading as
    /// [`StereoRenderer::render`] up to the gain, vignetting and offset), the sub-frames are
    /// averaged with equal weights (in f64), and the sensor noise of `frame_index` is added
    /// once to the average before it is rounded and clamped as [`StereoRenderer::render`]
    /// does. So the noise does not shrink with the number of sub-frames, one pose gives
    /// exactly [`StereoRenderer::render`]'s bytes, and so do any number of equal poses. The
    /// poses are usually taken at the midpoints of equal parts of the exposure time along the
    /// trajectory ([`interpolate_pose`]), enough of them that consecutive sub-frames move by
    /// about a pixel ([`StereoRenderer::pixel_motion`]). The first call allocates a sum buffer
    /// of `f64` per pixel of each camera. The cost is one render per pose.
    ///
    /// # Errors
    /// [`SimulationError::InvalidParameter`] for no pose, and as [`StereoRenderer::render`].
    pub fn render_exposure(
        &mut self,
        scene: &Scene,
        t_world_cam0: &[Isometry3<f64>],
        frame_index: u64,
        left: &mut GrayImage,
        right: &mut GrayImage,
    ) -> Result<(), SimulationError> {
        match t_world_cam0 {
            [] => Err(SimulationError::InvalidParameter {
                name: "exposure poses",
                value: 0.0,
                reason: "at least one pose is needed",
            }),
            [pose] => self.core.render(scene, pose, frame_index, left, right),
            poses => self
                .core
                .render_exposure(scene, poses, frame_index, left, right),
        }
    }

    /// The largest image motion of cam0, pixels, between the poses `from` and `to` (both
    /// `t_world_cam0`) of points at `depth` metres along the optical axis: the pixels of a
    /// 9 × 9 grid over the image (corners and centre included) are unprojected at that depth
    /// from `from` and projected into `to` with the camera's own model; points that leave the
    /// image or fall behind the camera count with the distance to where they would project
    /// without distortion bounds (so the motion is never under-estimated from a lost point).
    /// It sizes the number of sub-frames of [`StereoRenderer::render_exposure`]: a pure
    /// rotation by `θ` moves the centre by about `f θ`, a translation `t` about `f t / depth`.
    ///
    /// # Errors
    /// [`SimulationError::NonFinite`] for a non-finite pose or depth, [`SimulationError::InvalidParameter`]
    /// for a non-positive depth.
    pub fn pixel_motion(
        &self,
        from: &Isometry3<f64>,
        to: &Isometry3<f64>,
        depth: f64,
    ) -> Result<f64, SimulationError> {
        finite_pose(from)?;
        finite_pose(to)?;
        if !depth.is_finite() {
            return Err(SimulationError::NonFinite { what: "depth" });
        }
        if depth <= 0.0 {
            return Err(SimulationError::InvalidParameter {
                name: "depth",
                value: depth,
                reason: "must be positive",
            });
        }
        let (w, h) = self.cam0.resolution();
        let to_from = to.inverse() * from;
        let mut motion: f64 = 0.0;
        for j in 0..9 {
            for i in 0..9 {
                let px = Vector2::new(
                    f64::from(w.saturating_sub(1)) * f64::from(i) / 8.0,
                    f64::from(h.saturating_sub(1)) * f64::from(j) / 8.0,
                );
                let Ok(xn) = self.cam0.pixel_to_normalized(&px) else {
                    continue;
                };
                let q = to_from * Point3::new(xn.x * depth, xn.y * depth, depth);
                let moved = match self.cam0.project(&q.coords) {
                    Ok(p) if q.z > 0.0 => (p - px).norm(),
                    // Behind the camera or not projectable: at least the image's diagonal.
                    _ => f64::from(w).hypot(f64::from(h)),
                };
                motion = motion.max(moved);
            }
        }
        Ok(motion)
    }
}

/// The pose a fraction `s` of the way from `a` to `b` (`s` in `[0, 1]`; other values
/// extrapolate): the translation interpolated linearly and the rotation along the shortest
/// arc at a constant rate (slerp), i.e. interpolation on SO(3) × R³ (for the short intervals
/// between a trajectory's rows this equals the SE(3) geodesic to second order).
pub fn interpolate_pose(a: &Isometry3<f64>, b: &Isometry3<f64>, s: f64) -> Isometry3<f64> {
    let t = a.translation.vector + (b.translation.vector - a.translation.vector) * s;
    // `a⁻¹ b` as an axis-angle, the shorter way round.
    let delta = a.rotation.inverse() * b.rotation;
    let r = a.rotation * UnitQuaternion::from_scaled_axis(delta.scaled_axis() * s);
    Isometry3::from_parts(t.into(), r)
}

/// Refuses a camera pose with a non-finite translation or rotation.
fn finite_pose(t: &Isometry3<f64>) -> Result<(), SimulationError> {
    if t.translation.vector.iter().all(|v| v.is_finite())
        && t.rotation.coords.iter().all(|v| v.is_finite())
    {
        Ok(())
    } else {
        Err(SimulationError::NonFinite {
            what: "camera pose",
        })
    }
}

impl RenderCore {
    /// Refuses output images whose size is not their camera's.
    fn check_images(&self, left: &GrayImage, right: &GrayImage) -> Result<(), SimulationError> {
        for (view, img) in self.views.iter().zip([left, right]) {
            if img.dimensions() != (view.width as u32, view.height as u32) {
                return Err(SimulationError::ImageSize {
                    width: view.width as u32,
                    height: view.height as u32,
                    got_width: img.width(),
                    got_height: img.height(),
                });
            }
        }
        Ok(())
    }

    /// See [`StereoRenderer::render`].
    fn render(
        &mut self,
        scene: &Scene,
        t_world_cam0: &Isometry3<f64>,
        frame_index: u64,
        left: &mut GrayImage,
        right: &mut GrayImage,
    ) -> Result<(), SimulationError> {
        finite_pose(t_world_cam0)?;
        self.check_images(left, right)?;
        let textures = scene.textures();
        let t_world_cam1 = t_world_cam0 * self.t_cam1_cam0.inverse();
        // Surfaces near either camera, once for both.
        let reach = self.config.max_depth * self.views[0].max_norm.max(self.views[1].max_norm)
            + self.t_cam1_cam0.translation.vector.norm();
        self.gather(scene, &t_world_cam0.translation.vector, reach);
        let key = splitmix64(self.config.seed ^ splitmix64(frame_index));
        self.render_view::<false>(
            scene,
            textures,
            0,
            &t_world_cam0.inverse(),
            key,
            left,
            false,
        );
        self.render_view::<false>(
            scene,
            textures,
            1,
            &t_world_cam1.inverse(),
            splitmix64(key),
            right,
            false,
        );
        Ok(())
    }

    /// See [`StereoRenderer::render_exposure`] (two or more poses). `max`/`min` as in
    /// `shade_tile`, so the bytes are the same.
    #[allow(clippy::manual_clamp)]
    fn render_exposure(
        &mut self,
        scene: &Scene,
        poses: &[Isometry3<f64>],
        frame_index: u64,
        left: &mut GrayImage,
        right: &mut GrayImage,
    ) -> Result<(), SimulationError> {
        for t in poses {
            finite_pose(t)?;
        }
        self.check_images(left, right)?;
        for (k, view) in self.views.iter().enumerate() {
            let n = view.width * view.height;
            self.accum[k].clear();
            self.accum[k].resize(n, f64::NAN);
        }
        let textures = scene.textures();
        let reach = self.config.max_depth * self.views[0].max_norm.max(self.views[1].max_norm)
            + self.t_cam1_cam0.translation.vector.norm();
        for (i, t_world_cam0) in poses.iter().enumerate() {
            let t_world_cam1 = t_world_cam0 * self.t_cam1_cam0.inverse();
            self.gather(scene, &t_world_cam0.translation.vector, reach);
            let first = i == 0;
            self.render_view::<true>(scene, textures, 0, &t_world_cam0.inverse(), 0, left, first);
            self.render_view::<true>(scene, textures, 1, &t_world_cam1.inverse(), 0, right, first);
        }
        let key = splitmix64(self.config.seed ^ splitmix64(frame_index));
        let n = poses.len() as f64;
        let noise_scale = (self.config.noise_sigma / 147.8) as f32;
        for (k, (img, key)) in [left, right]
            .into_iter()
            .zip([key, splitmix64(key)])
            .enumerate()
        {
            let key = (key ^ (key >> 32)) as u32;
            let buf: &mut [u8] = img;
            for (pix, (out, &sum)) in buf.iter_mut().zip(&self.accum[k]).enumerate() {
                if sum.is_nan() {
                    continue; // not shaded (as `render` leaves it)
                }
                // The mean of equal f32 values is exactly that value.
                let base = (sum / n) as f32;
                let h = hash32((pix as u32) ^ key);
                let bytes = (h & 0xff) + ((h >> 8) & 0xff) + ((h >> 16) & 0xff) + (h >> 24);
                let noise = (bytes as i32 - 510) as f32 * noise_scale;
                let level = (base + noise).max(0.0).min(255.0);
                *out = ((level + MAGIC).to_bits() & 0xff) as u8;
            }
        }
        Ok(())
    }

    /// Collects the bounded surfaces whose bounding sphere comes within `reach` of `centre`.
    fn gather(&mut self, scene: &Scene, centre: &Vector3<f64>, reach: f64) {
        let n = scene.surfaces().len();
        if self.stamps.len() < n {
            self.stamps.resize(n, 0);
        }
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.stamps.fill(0);
            self.stamp = 1;
        }
        self.candidates.clear();
        let grid = scene.grid();
        let bounds = scene.bounds();
        let Some((i0, i1, j0, j1)) = grid.range(
            (centre.x - reach, centre.y - reach),
            (centre.x + reach, centre.y + reach),
        ) else {
            return;
        };
        for j in j0..=j1 {
            for i in i0..=i1 {
                for &s in &grid.cells[j * grid.nx + i] {
                    let k = s as usize;
                    if self.stamps[k] == self.stamp {
                        continue;
                    }
                    self.stamps[k] = self.stamp;
                    let b = &bounds[k];
                    if (b.center - centre).norm() - b.radius <= reach {
                        self.candidates.push(s);
                    }
                }
            }
        }
    }

    /// Camera-frame parameters of the candidates visible from this camera, into `self.params`.
    fn prepare(
        &mut self,
        scene: &Scene,
        textures: &TextureSet,
        view: usize,
        t_cam_world: &Isometry3<f64>,
    ) {
        let cfg = &self.config;
        let v = &self.views[view];
        let reach = cfg.max_depth * v.max_norm;
        self.params.clear();
        self.shades.clear();
        let rot = t_cam_world.rotation;
        let surfaces = scene.surfaces();
        let bounds = scene.bounds();
        let ids = scene
            .unbounded()
            .iter()
            .copied()
            .chain(self.candidates.iter().map(|&s| s as usize));
        for k in ids {
            let s = &surfaces[k];
            let tex = textures.get(s.class);
            let n = rot * s.normal;
            let mut o = t_cam_world * Point3::from(s.origin);
            let (u, vv) = (rot * s.axis_u, rot * s.axis_v);
            let mut d = n.dot(&o.coords);
            if (!s.two_sided && d >= 0.0) || d == 0.0 {
                continue;
            }
            let mut offset = s.texture_offset;
            let period = tex.period();
            let k_tex = 1.0 / tex.texel_size();
            let mut p = Params {
                class: s.class.index() as u8,
                albedo: s.albedo as f32,
                ..Params::default()
            };
            let (lo, hi);
            if s.is_bounded() {
                let b = &bounds[k];
                let c = t_cam_world * Point3::from(b.center);
                if c.coords.norm() - b.radius > reach {
                    continue;
                }
                let Some(corners) = s.corners() else { continue };
                let dirs: [Vector3<f64>; 4] =
                    corners.map(|q| (t_cam_world * Point3::from(q)).coords);
                if dirs.iter().all(|q| q.z <= 0.0) {
                    continue;
                }
                p.zmin = dirs.iter().map(|q| q.z).fold(f64::INFINITY, f64::min) as f32;
                let near = dirs.iter().any(|q| q.norm() < 1e-6);
                let unit = dirs.map(|q| q.normalize());
                match Cone::from_dirs(&unit) {
                    Some(cone) if !near && cone.half() < MAX_CONE => {
                        if !cone.meets(&v.image_cone) {
                            continue;
                        }
                        p.cone = cone;
                    }
                    _ => p.everywhere = true,
                }
                lo = (0.0, 0.0);
                hi = (s.size.x, s.size.y);
            } else {
                // Move the origin to the foot of the camera on the plane; keep the texture.
                let foot = n * d;
                let q = foot - o.coords;
                offset += Vector2::new(q.dot(&u), q.dot(&vv));
                o = Point3::from(foot);
                d = n.dot(&o.coords);
                p.plane = true;
                p.zmin = f32::NEG_INFINITY;
                p.m = f3(&(n * d.signum()));
                lo = (f64::NEG_INFINITY, f64::NEG_INFINITY);
                hi = (f64::INFINITY, f64::INFINITY);
            }
            let off = (offset.x.rem_euclid(period), offset.y.rem_euclid(period));
            p.n = f3(&n);
            p.d = d as f32;
            p.lod = (d.abs() * k_tex) as f32;
            p.u = f3(&(u * k_tex));
            p.v = f3(&(vv * k_tex));
            p.ou = ((u.dot(&o.coords) - off.0) * k_tex) as f32;
            p.ov = ((vv.dot(&o.coords) - off.1) * k_tex) as f32;
            p.s_lo = ((lo.0 + off.0) * k_tex) as f32;
            p.s_hi = ((hi.0 + off.0) * k_tex) as f32;
            p.q_lo = ((lo.1 + off.1) * k_tex) as f32;
            p.q_hi = ((hi.1 + off.1) * k_tex) as f32;
            let atlas = textures.atlas();
            let c = usize::from(p.class);
            let (base, _, log2) = atlas
                .table
                .get(c * ATLAS_LEVELS)
                .copied()
                .unwrap_or((0, 0, 0));
            self.shades.push(Shade {
                lod: p.lod,
                albedo: p.albedo,
                top: atlas.top.get(c).copied().unwrap_or(0.0),
                log2,
                base,
            });
            self.params.push(p);
        }
    }

    /// Renders one camera's view into `out`, or (`RAW`) its values before noise into
    /// `self.accum[view]` (written when `first`, else added).
    #[allow(clippy::too_many_arguments)]
    fn render_view<const RAW: bool>(
        &mut self,
        scene: &Scene,
        textures: &TextureSet,
        view: usize,
        t_cam_world: &Isometry3<f64>,
        key: u64,
        out: &mut GrayImage,
        first: bool,
    ) {
        let mut accum = if RAW {
            std::mem::take(&mut self.accum[view])
        } else {
            Vec::new()
        };
        self.prepare(scene, textures, view, t_cam_world);
        let cfg = self.config;
        let atlas = textures.atlas();
        let fog = cfg.fog_level.unwrap_or_else(|| textures.mean()) as f32;
        let key = (key ^ (key >> 32)) as u32;
        let v = &self.views[view];
        let (sx, sy) = (v.tiles_x.div_ceil(SUPER), v.tiles_y.div_ceil(SUPER));
        let buf: &mut [u8] = out;
        for sj in 0..sy {
            for si in 0..sx {
                let Some(sc) = v.super_cones[sj * sx + si] else {
                    continue;
                };
                self.super_list.clear();
                for (k, p) in self.params.iter().enumerate() {
                    let keep = if p.plane {
                        sc.meets_halfspace(&p.m)
                    } else {
                        p.everywhere || sc.meets(&p.cone)
                    };
                    if keep {
                        self.super_list.push(k as u32);
                    }
                }
                for k in 0..SUPER * SUPER {
                    let (tx, ty) = (si * SUPER + k % SUPER, sj * SUPER + k / SUPER);
                    if tx >= v.tiles_x || ty >= v.tiles_y {
                        continue;
                    }
                    let tile = ty * v.tiles_x + tx;
                    let base = tile * TILE_PIXELS;
                    let (Ok(xs), Ok(ys), Ok(betas)) = (
                        <&[f32; TILE_PIXELS]>::try_from(&v.xs[base..base + TILE_PIXELS]),
                        <&[f32; TILE_PIXELS]>::try_from(&v.ys[base..base + TILE_PIXELS]),
                        <&[f32; TILE_PIXELS]>::try_from(&v.betas[base..base + TILE_PIXELS]),
                    ) else {
                        continue;
                    };
                    let sc = &mut *self.scratch;
                    sc.t.fill(cfg.max_depth as f32);
                    sc.id.fill(NONE);
                    if let Some(tc) = v.tile_cones[tile] {
                        self.tile_list.clear();
                        for &k in &self.super_list {
                            let p = &self.params[k as usize];
                            let keep = if p.plane {
                                tc.meets_halfspace(&p.m)
                            } else {
                                p.everywhere || tc.meets(&p.cone)
                            };
                            if keep {
                                self.tile_list.push(k);
                            }
                        }
                        if let Some(corners) = &v.tile_corners[tile] {
                            cull_occluded(
                                &self.params,
                                corners,
                                cfg.max_depth as f32,
                                &mut self.tile_list,
                                &mut self.depths,
                            );
                        }
                        for (j, &k) in self.tile_list.iter().enumerate() {
                            if j == 0 {
                                intersect::<true>(xs, ys, &self.params[k as usize], k, sc);
                            } else {
                                intersect::<false>(xs, ys, &self.params[k as usize], k, sc);
                            }
                        }
                    }
                    let (x0, y0) = (tx * TILE, ty * TILE);
                    shade_tile::<RAW>(
                        sc,
                        &self.shades,
                        atlas,
                        xs,
                        ys,
                        betas,
                        &cfg,
                        fog,
                        key,
                        x0,
                        y0,
                        v.width,
                    );
                    let tw = TILE.min(v.width - x0);
                    let th = TILE.min(v.height - y0);
                    if RAW {
                        for r in 0..th {
                            let row = (y0 + r) * v.width + x0;
                            let src = &sc.raw[r * TILE..r * TILE + tw];
                            if let Some(dst) = accum.get_mut(row..row + tw) {
                                for (d, &s) in dst.iter_mut().zip(src) {
                                    *d = if first {
                                        f64::from(s)
                                    } else {
                                        *d + f64::from(s)
                                    };
                                }
                            }
                        }
                        continue;
                    }
                    for r in 0..th {
                        let row = (y0 + r) * v.width + x0;
                        let src = &sc.out[r * TILE..(r + 1) * TILE];
                        if tw == TILE {
                            // A constant length: an inline move, not a memcpy call.
                            if let Some(dst) = buf.get_mut(row..row + TILE) {
                                dst.copy_from_slice(src);
                            }
                        } else if let Some(dst) = buf.get_mut(row..row + tw) {
                            dst.copy_from_slice(&src[..tw]);
                        }
                    }
                }
            }
        }
        if RAW {
            self.accum[view] = accum;
        }
    }
}

/// Drops from `list` the surfaces that lie entirely behind a surface covering the whole tile
/// (the four points just outside the tile's corners hit it): a covering surface's largest
/// depth over the tile is at a corner, and a surface whose smallest depth (over its corners,
/// or for a plane over the tile's corners) exceeds it is hidden.
fn cull_occluded(
    params: &[Params],
    corners: &[[f32; 4]; 2],
    max_depth: f32,
    list: &mut Vec<u32>,
    depths: &mut Vec<(f32, f32)>,
) {
    depths.clear();
    let mut front = max_depth;
    let [cx, cy] = corners;
    for &k in list.iter() {
        let p = &params[k as usize];
        // The four corners side by side (vectorised).
        let mut t = [0f32; 4];
        let mut inside = [false; 4];
        for j in 0..4 {
            let (x, y) = (cx[j], cy[j]);
            let nr = p.n[0] * x + p.n[1] * y + p.n[2];
            t[j] = p.d / nr;
            let s = t[j] * (p.u[0] * x + p.u[1] * y + p.u[2]) - p.ou;
            let q = t[j] * (p.v[0] * x + p.v[1] * y + p.v[2]) - p.ov;
            inside[j] =
                (t[j] > 0.0) & (s >= p.s_lo) & (s <= p.s_hi) & (q >= p.q_lo) & (q <= p.q_hi);
        }
        let covers = inside.iter().all(|&h| h);
        let positive = t.map(|v| if v > 0.0 { v } else { f32::INFINITY });
        let tmin = positive.iter().copied().fold(f32::INFINITY, f32::min);
        let tmax = t.iter().copied().fold(0.0, f32::max);
        // The plane's depth over the tile is smallest at a corner (n·r is linear); no corner
        // in front: the plane is not hit anywhere in the tile.
        let near = if p.plane { tmin } else { tmin.max(p.zmin) };
        let far = if covers { tmax } else { f32::INFINITY };
        front = front.min(far);
        depths.push((far, near));
    }
    let mut i = 0;
    list.retain(|_| {
        let keep = depths[i].1 <= front;
        i += 1;
        keep
    });
}

/// The nearest hits of a tile's pixels with one surface (branch-free: the selects are bit
/// masks, so the loop vectorises across pixels).
/// `FIRST`: the tile's first surface, compared with `max_depth` and written over the
/// initial values without reading them.
#[allow(clippy::needless_range_loop)]
#[inline(always)]
fn intersect<const FIRST: bool>(
    xs: &[f32; TILE_PIXELS],
    ys: &[f32; TILE_PIXELS],
    p: &Params,
    k: u32,
    h: &mut TileScratch,
) {
    let (n0, n1, n2, d) = (p.n[0], p.n[1], p.n[2], p.d);
    let (u0, u1, u2, ou) = (p.u[0], p.u[1], p.u[2], p.ou);
    let (v0, v1, v2, ov) = (p.v[0], p.v[1], p.v[2], p.ov);
    let (s_lo, s_hi, q_lo, q_hi) = (p.s_lo, p.s_hi, p.q_lo, p.q_hi);
    for i in 0..TILE_PIXELS {
        let (x, y) = (xs[i], ys[i]);
        let nr = n0 * x + n1 * y + n2;
        let t = d / nr;
        let ur = u0 * x + u1 * y + u2;
        let vr = v0 * x + v1 * y + v2;
        let s = t * ur - ou;
        let q = t * vr - ov;
        let hit = (t > 0.0) & (t < h.t[i]) & (s >= s_lo) & (s <= s_hi) & (q >= q_lo) & (q <= q_hi);
        let m = mask(hit);
        if FIRST {
            h.t[i] = select(m, t, h.t[i]);
            h.xt[i] = s;
            h.yt[i] = q;
            h.nr[i] = nr;
            h.ur[i] = ur;
            h.vr[i] = vr;
            h.id[i] = (k & m) | (NONE & !m);
        } else {
            h.t[i] = select(m, t, h.t[i]);
            h.xt[i] = select(m, s, h.xt[i]);
            h.yt[i] = select(m, q, h.yt[i]);
            h.nr[i] = select(m, nr, h.nr[i]);
            h.ur[i] = select(m, ur, h.ur[i]);
            h.vr[i] = select(m, vr, h.vr[i]);
            h.id[i] = (k & m) | (h.id[i] & !m);
        }
    }
}

/// Shades a tile from its nearest hits into `sc.out` (see the module documentation). The
/// index loops over the tile are deliberate (they vectorise); `max`/`min` rather than `clamp`
/// send NaN to the bound.
#[allow(
    clippy::too_many_arguments,
    clippy::needless_range_loop,
    clippy::manual_clamp
)]
#[inline(always)]
fn shade_tile<const RAW: bool>(
    sc: &mut TileScratch,
    shades: &[Shade],
    atlas: &Atlas,
    xs: &[f32; TILE_PIXELS],
    ys: &[f32; TILE_PIXELS],
    betas: &[f32; TILE_PIXELS],
    cfg: &RenderConfig,
    fog: f32,
    key: u32,
    x0: usize,
    y0: usize,
    width: usize,
) {
    // Surface constants per pixel (a gather).
    for i in 0..TILE_PIXELS {
        let c = shades.get(sc.id[i] as usize).copied().unwrap_or_default();
        sc.lod[i] = c.lod;
        sc.albedo[i] = c.albedo;
        sc.top[i] = c.top;
        sc.log2[i] = c.log2;
        sc.base[i] = c.base;
    }
    // Footprint, mip levels and tap offsets (the branch outside the loops, so they vectorise).
    let aniso = cfg.anisotropic;
    let bias = cfg.lod_bias as f32;
    if aniso {
        for i in 0..TILE_PIXELS {
            let (x, y, nr) = (xs[i], ys[i], sc.nr[i]);
            let inv = 1.0 / nr;
            let major = sc.lod[i] * betas[i] * inv * inv;
            // `major` along the ray's in-plane direction (ur, vr), `major·cos θ` across.
            let cos = nr.abs() / (1.0 + x * x + y * y).sqrt();
            let w = (major * cos).max(0.5 * major);
            let spread = 0.5 * (major - w);
            let (ur, vr) = (sc.ur[i], sc.vr[i]);
            let g = spread / (ur * ur + vr * vr + 1e-30).sqrt();
            sc.ox[i] = g * ur;
            sc.oy[i] = g * vr;
            sc.fl[i] = w;
        }
    } else {
        for i in 0..TILE_PIXELS {
            let nr = sc.nr[i];
            let inv = 1.0 / nr;
            sc.fl[i] = sc.lod[i] * betas[i] * inv * inv;
        }
    }
    for i in 0..TILE_PIXELS {
        // Levels ⌊λ⌋ and ⌊λ⌋ + 1 (clamped to the chain) as integers held in f32 mantissas.
        let top = sc.top[i];
        let lambda = (fast_log2(sc.fl[i]) + bias).max(0.0).min(top);
        let r = (lambda - 0.5) + MAGIC;
        let l0 = r - MAGIC;
        let l1 = (l0 + 1.0).min(top) + MAGIC;
        sc.l0[i] = r.to_bits().wrapping_sub(MAGIC.to_bits());
        sc.l1[i] = l1.to_bits().wrapping_sub(MAGIC.to_bits());
        sc.fl[i] = (lambda - l0).max(0.0).min(1.0);
        sc.acc[i] = 0.0;
    }
    // Bilinear fetches: levels × taps.
    let taps: &[f32] = if aniso { &[1.0, -1.0] } else { &[0.0] };
    let tap_weight = 1.0 / taps.len() as f32;
    for upper in [false, true] {
        for i in 0..TILE_PIXELS {
            let l = if upper { sc.l1[i] } else { sc.l0[i] };
            let e = sc.log2[i].wrapping_sub(l);
            // 2^−l, 2^e (the level's side) and the level's offset in the class's chain,
            // Σ_{k<l} 4^(L−k) = (4^L − 4^e)·4/3, all exact in f32.
            let side = f32::from_bits((127 + e) << 23);
            let offset = (f32::from_bits((127 + 2 * sc.log2[i]) << 23)
                - f32::from_bits((127 + 2 * e) << 23))
                / 3.0
                * 4.0;
            sc.scale[i] = f32::from_bits((127 - l) << 23);
            sc.side[i] = side;
            sc.mask[i] = to_int(side - 1.0);
            sc.level_base[i] = sc.base[i].wrapping_add(to_int(offset));
            let wl = if upper { sc.fl[i] } else { 1.0 - sc.fl[i] };
            sc.wl[i] = tap_weight * wl;
        }
        for &sign in taps {
            for i in 0..TILE_PIXELS {
                let scale = sc.scale[i];
                let x = (sc.xt[i] + sign * sc.ox[i]) * scale - 0.5;
                let y = (sc.yt[i] + sign * sc.oy[i]) * scale - 0.5;
                let (xi, fx) = floor_frac(x);
                let (yi, fy) = floor_frac(y);
                let m = sc.mask[i] as i32;
                let (col, row) = ((xi & m) as f32, (yi & m) as f32);
                sc.idx[i] = sc.level_base[i].wrapping_add(to_int(row * sc.side[i] + col));
                sc.fx[i] = fx;
                sc.fy[i] = fy;
            }
            for i in 0..TILE_PIXELS {
                sc.q[i] = atlas.quads.get(sc.idx[i] as usize).copied().unwrap_or(0);
            }
            for i in 0..TILE_PIXELS {
                let q = sc.q[i];
                let a = (q & 0xff) as i32 as f32;
                let b = ((q >> 8) & 0xff) as i32 as f32;
                let c = ((q >> 16) & 0xff) as i32 as f32;
                let d = (q >> 24) as i32 as f32;
                let (fx, fy) = (sc.fx[i], sc.fy[i]);
                let top = a + (b - a) * fx;
                let bottom = c + (d - c) * fx;
                let bil = top + (bottom - top) * fy;
                sc.acc[i] += sc.wl[i] * bil;
            }
        }
    }
    // Fog, albedo, gain, vignetting, offset, noise; 0 outside the camera's valid region.
    let max_depth = cfg.max_depth as f32;
    let inv_fog = 1.0 / (cfg.max_depth - cfg.fog_start) as f32;
    let (gain, vig, offset) = (cfg.gain as f32, cfg.vignetting as f32, cfg.offset as f32);
    let noise_scale = (cfg.noise_sigma / 147.8) as f32;
    for i in 0..TILE_PIXELS {
        let (x, y) = (xs[i], ys[i]);
        let fade = ((max_depth - sc.t[i]) * inv_fog).min(1.0);
        let lit = fog + (sc.albedo[i] * sc.acc[i] - fog) * fade;
        let value = select(mask(sc.id[i] != NONE), lit, fog);
        let g = gain * (1.0 - vig * (x * x + y * y)).max(0.0);
        if RAW {
            // The same `g · value + offset` as below, −∞ (black after the clamp) where the
            // camera has no ray.
            sc.raw[i] = select(mask(x.is_nan()), f32::NEG_INFINITY, g * value + offset);
            continue;
        }
        let pix = (y0 as u32 + (i / TILE) as u32)
            .wrapping_mul(width as u32)
            .wrapping_add(x0 as u32 + (i % TILE) as u32);
        let h = hash32(pix ^ key);
        let bytes = (h & 0xff) + ((h >> 8) & 0xff) + ((h >> 16) & 0xff) + (h >> 24);
        let noise = (bytes as i32 - 510) as f32 * noise_scale;
        let level = (g * value + offset + noise).max(0.0).min(255.0);
        let byte = ((level + MAGIC).to_bits() & 0xff) as u8;
        sc.out[i] = (u32::from(byte) & !mask(x.is_nan())) as u8;
    }
}
