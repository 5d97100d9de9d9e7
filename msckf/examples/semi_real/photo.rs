//! Photographic textures for `msckf::sim` from a sequence's own camera images: one square crop
//! per surface class (the floor with its tape strips, the mattresses on the walls, the
//! checkerboard, the play mat, ...), resized to a 512² tile, made periodic by cross-fading its
//! borders, and contrast-stretched.

use crate::cli::Failure;
use image::imageops::{self, FilterType};
use image::{GrayImage, Luma};
use msckf::sim::{SurfaceClass, Texture, TextureSet};
use std::path::{Path, PathBuf};

/// Side of a tile, texels.
const TILE: u32 = 512;
/// Width of the cross-faded border that makes a tile periodic, texels.
const BAND: u32 = 64;
/// Smallest image side accepted, pixels.
const MIN_SIDE: u32 = 64;
/// Largest shift of a crop drawn from the seed, pixels.
const JITTER: f64 = 12.0;

/// Where a class's texture comes from: a square crop of one camera's images.
struct Crop {
    class: SurfaceClass,
    /// `cam0` or `cam1`.
    camera: &'static str,
    /// Which image of the camera, as a fraction of the list (0 first, 1 last).
    pick: f64,
    /// Top-left corner as fractions of the image width and height.
    x: f64,
    y: f64,
    /// Side as a fraction of the image height.
    side: f64,
    /// Edge of a texel of the tile, m.
    texel: f64,
}

/// The crops, chosen on EuRoC V1_01's first frames (752 × 480, the platform standing on the
/// floor of the Vicon room) and given as fractions so other image sizes work too.
const CROPS: [Crop; 6] = [
    // The grey floor with a black tape strip.
    Crop {
        class: SurfaceClass::Floor,
        camera: "cam0",
        pick: 0.1,
        x: 60.0 / 752.0,
        y: 250.0 / 480.0,
        side: 230.0 / 480.0,
        texel: 0.005,
    },
    // The middle mattress (plain fabric, a few folds).
    Crop {
        class: SurfaceClass::Ceiling,
        camera: "cam1",
        pick: 0.3,
        x: 195.0 / 752.0,
        y: 88.0 / 480.0,
        side: 160.0 / 480.0,
        texel: 0.008,
    },
    // The mattresses leaning on the left wall, the floor below them.
    Crop {
        class: SurfaceClass::Wall,
        camera: "cam1",
        pick: 0.5,
        x: 0.0,
        y: 0.0,
        side: 250.0 / 480.0,
        texel: 0.006,
    },
    // The right mattresses with the checkerboard.
    Crop {
        class: SurfaceClass::Pillar,
        camera: "cam0",
        pick: 0.7,
        x: 540.0 / 752.0,
        y: 60.0 / 480.0,
        side: 210.0 / 480.0,
        texel: 0.003,
    },
    // The play mat (roads, houses, symbols).
    Crop {
        class: SurfaceClass::Box,
        camera: "cam0",
        pick: 0.9,
        x: 470.0 / 752.0,
        y: 262.0 / 480.0,
        side: 170.0 / 480.0,
        texel: 0.003,
    },
    // A tape strip crossing the floor towards the play mat.
    Crop {
        class: SurfaceClass::Marking,
        camera: "cam0",
        pick: 0.2,
        x: 330.0 / 752.0,
        y: 240.0 / 480.0,
        side: 240.0 / 480.0,
        texel: 0.003,
    },
];

/// The `.png` files of `mav0/<camera>/data`, sorted.
fn images(mav0: &Path, camera: &str) -> Result<Vec<PathBuf>, Failure> {
    let dir = mav0.join(camera).join("data");
    let entries = std::fs::read_dir(&dir).map_err(|e| {
        Failure::Error(format!(
            "cannot list {} for photographic textures: {e} (or use --textures procedural)",
            dir.display()
        ))
    })?;
    let mut out: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
        .collect();
    out.sort();
    if out.is_empty() {
        return Err(Failure::Error(format!(
            "no .png images in {} for photographic textures (or use --textures procedural)",
            dir.display()
        )));
    }
    Ok(out)
}

/// The tile of `crop` cut from `image`: the square resized to `TILE + BAND`, its last `BAND`
/// columns and rows cross-faded into its first ones (so it wraps without a seam), the gray
/// levels stretched from their 1st–99th percentiles to 16–240.
fn tile(image: &GrayImage, crop: &Crop, shift: (f64, f64)) -> GrayImage {
    let (w, h) = image.dimensions();
    // `image` is at least MIN_SIDE a side.
    let side = ((crop.side * f64::from(h)).round() as u32).clamp(8, w.min(h));
    let place = |fraction: f64, shift: f64, size: u32| {
        ((fraction * f64::from(size) + shift).round().max(0.0) as u32).min(size - side)
    };
    let (x, y) = (place(crop.x, shift.0, w), place(crop.y, shift.1, h));
    let square = imageops::crop_imm(image, x, y, side, side).to_image();
    let n = TILE + BAND;
    let big = imageops::resize(&square, n, n, FilterType::CatmullRom);
    let at = |x: u32, y: u32| f64::from(big.get_pixel(x, y).0[0]);
    // Horizontal then vertical cross-fade: column i < BAND of the tile is the blend of columns
    // i and i + TILE of the square, the weight of the first rising from 0 to 1.
    let weight = |i: u32| (f64::from(i) + 0.5) / f64::from(BAND);
    let wrap_x = |x: u32, y: u32| {
        if x < BAND {
            let a = weight(x);
            a * at(x, y) + (1.0 - a) * at(x + TILE, y)
        } else {
            at(x, y)
        }
    };
    let mut values = Vec::with_capacity((TILE * TILE) as usize);
    for y in 0..TILE {
        for x in 0..TILE {
            values.push(if y < BAND {
                let a = weight(y);
                a * wrap_x(x, y) + (1.0 - a) * wrap_x(x, y + TILE)
            } else {
                wrap_x(x, y)
            });
        }
    }
    let mut sorted = values.clone();
    sorted.sort_by(f64::total_cmp);
    let q = |p: f64| sorted[((sorted.len() - 1) as f64 * p) as usize];
    let (lo, hi) = (q(0.01), q(0.99).max(q(0.01) + 1.0));
    GrayImage::from_fn(TILE, TILE, |x, y| {
        let v = values[(y * TILE + x) as usize];
        Luma([(16.0 + 224.0 * (v - lo) / (hi - lo))
            .round()
            .clamp(0.0, 255.0) as u8])
    })
}

/// The photographic texture set from the images of `mav0/cam0/data` and `mav0/cam1/data`,
/// the crops shifted by up to `JITTER` pixels drawn from `seed`.
pub fn photo_textures(mav0: &Path, seed: u64) -> Result<TextureSet, Failure> {
    let mut rng = msckf::sim::Gaussian::new(seed ^ 0x7e47_u64);
    let err = |e: &dyn std::fmt::Display| Failure::Error(e.to_string());
    let mut set = TextureSet::checkerboard(1.0).map_err(|e| err(&e))?;
    for crop in &CROPS {
        let list = images(mav0, crop.camera)?;
        let path = &list[((list.len() - 1) as f64 * crop.pick).round() as usize];
        let image = image::open(path)
            .map_err(|e| Failure::Error(format!("cannot read {}: {e}", path.display())))?
            .into_luma8();
        if image.width().min(image.height()) < MIN_SIDE {
            return Err(Failure::Error(format!(
                "{}: {} x {} is too small for a texture crop (at least {MIN_SIDE} px a side)",
                path.display(),
                image.width(),
                image.height()
            )));
        }
        let shift = (
            JITTER * (2.0 * rng.uniform() - 1.0),
            JITTER * (2.0 * rng.uniform() - 1.0),
        );
        let texture =
            Texture::from_image(&tile(&image, crop, shift), crop.texel).map_err(|e| err(&e))?;
        set.set(crop.class, texture);
    }
    Ok(set)
}

/// `texture` with its contrast scaled by `contrast` around its mean (a plain, low-contrast
/// surface), same texel size.
pub fn low_contrast(texture: &Texture, contrast: f64) -> Result<Texture, Failure> {
    let err = |e: &dyn std::fmt::Display| Failure::Error(e.to_string());
    let level = texture
        .level_image(0)
        .ok_or_else(|| Failure::Error("a texture without a level 0".to_string()))?;
    let mean = texture.mean();
    let plain = GrayImage::from_fn(level.width(), level.height(), |x, y| {
        let v = f64::from(level.get_pixel(x, y).0[0]);
        Luma([(mean + contrast * (v - mean)).round().clamp(0.0, 255.0) as u8])
    });
    Texture::from_image(&plain, texture.texel_size()).map_err(|e| err(&e))
}
