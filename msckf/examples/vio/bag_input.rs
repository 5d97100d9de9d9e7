//! The runner's ROS 2 bag input: a rosbag2 (MCAP) recording with two image topics
//! (`sensor_msgs/Image` or `sensor_msgs/CompressedImage`) and a `sensor_msgs/Imu` topic, as
//! OpenVINS users record them.
//!
//! Times are the messages' header stamps. Within a topic they must increase strictly (as the
//! rows of a EuRoC folder must); left and right images are paired by stamp within a tolerance,
//! and a frame takes the left image's stamp. Raw images are converted to 8-bit gray: `mono8` and
//! `8UC1` as they are, `mono16`/`16UC1` scaled (`round(v / 257)`, so 0 → 0 and 65535 → 255),
//! `rgb8`, `bgr8`, `rgba8`, `bgra8` with the BT.601 weights (0.299 R + 0.587 G + 0.114 B, in
//! 14-bit fixed point, rounded; alpha ignored). Compressed images (`jpeg`, `png`) are decoded
//! and converted the same way.

use crate::runner::{FrameSource, LoadError};
use image::{DynamicImage, GrayImage, ImageFormat};
use msckf::ImuSample;
use nalgebra::Vector3;
use ros2_bag::bag::{Bag, read_bag};
use ros2_bag::cdr::Reader;
use ros2_bag::msg::{Cdr, CompressedImage, Header, Image, Imu, Message};
use std::path::Path;

/// The topics to read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topics {
    /// Left camera (cam0).
    pub left: String,
    /// Right camera (cam1).
    pub right: String,
    /// IMU.
    pub imu: String,
}

impl Default for Topics {
    fn default() -> Self {
        Self {
            left: "/cam0/image_raw".into(),
            right: "/cam1/image_raw".into(),
            imu: "/imu0".into(),
        }
    }
}

/// How an image topic is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Raw,
    Compressed,
}

/// An image topic of the bag.
#[derive(Debug, Clone)]
struct ImageTopic {
    name: String,
    kind: Kind,
    /// The calibration's `(width, height)`.
    size: (u32, u32),
}

/// One image message: its stamp, index in the bag's messages, index in its topic.
#[derive(Debug, Clone, Copy)]
struct Stamped {
    ns: i64,
    message: usize,
    index: usize,
}

/// A bag opened for the runner: its IMU samples and its stereo frames.
pub struct BagSequence {
    /// IMU samples (body frame) with their stamps, ns.
    pub imu: Vec<(i64, ImuSample)>,
    /// The stereo frames.
    pub frames: BagFrames,
    /// What was skipped or damaged, for the user.
    pub notes: Vec<String>,
}

/// The stereo frames of a bag, decoded on demand.
pub struct BagFrames {
    bag: Bag,
    left: ImageTopic,
    right: ImageTopic,
    /// `(left, right)` pairs in time order.
    pairs: Vec<(Stamped, Stamped)>,
}

/// Opens `path`: checks the topics' types, reads the IMU, pairs the images. `sizes` are the
/// calibration's `(width, height)` of cam0 and cam1; `tolerance_ns` the largest stamp
/// difference of a stereo pair.
pub fn open_bag(
    path: &Path,
    topics: &Topics,
    tolerance_ns: i64,
    sizes: [(u32, u32); 2],
) -> Result<BagSequence, String> {
    let bag = read_bag(path).map_err(|e| e.to_string())?;
    let mut notes = Vec::new();
    if let Some(damage) = &bag.damage {
        notes.push(format!(
            "{damage}; the {} messages before the damage are used",
            bag.messages.len()
        ));
    }
    let imu = read_imu(&bag, &topics.imu)?;
    let left = image_topic(&bag, &topics.left, sizes[0])?;
    let right = image_topic(&bag, &topics.right, sizes[1])?;
    let l = stamps(&bag, &left)?;
    let r = stamps(&bag, &right)?;
    // An encoding the runner does not read stops it before anything is processed.
    for (topic, first) in [(&left, l.first()), (&right, r.first())] {
        if let Some(s) = first
            && let Err(ConvertError::Unsupported(why)) = decode_image(&bag, topic, s)
        {
            return Err(format!("topic `{}`: {why}", topic.name));
        }
    }
    let (pairs, unpaired_left, unpaired_right) = pair(&l, &r, tolerance_ns);
    for (side, topic, list) in [
        ("left", &left.name, &unpaired_left),
        ("right", &right.name, &unpaired_right),
    ] {
        if !list.is_empty() {
            let shown: Vec<String> = list.iter().take(5).map(|s| format!("{s}")).collect();
            notes.push(format!(
                "{} {side} images ({topic}) have no partner within {:.3} ms; skipped (stamps {}{} ns)",
                list.len(),
                tolerance_ns as f64 * 1e-6,
                shown.join(", "),
                if list.len() > 5 { ", …" } else { "" }
            ));
        }
    }
    Ok(BagSequence {
        imu,
        frames: BagFrames {
            bag,
            left,
            right,
            pairs,
        },
        notes,
    })
}

/// The IMU topic's samples; stamps must increase strictly.
fn read_imu(bag: &Bag, topic: &str) -> Result<Vec<(i64, ImuSample)>, String> {
    let messages = bag.decode::<Imu>(topic).map_err(|e| e.to_string())?;
    let mut out: Vec<(i64, ImuSample)> = Vec::with_capacity(messages.len());
    for (i, (_, m)) in messages.iter().enumerate() {
        let ns = m.header.stamp.as_nanos();
        if let Some(&(prev, _)) = out.last()
            && ns <= prev
        {
            return Err(out_of_order(topic, i, ns, prev));
        }
        let (w, a) = (&m.angular_velocity, &m.linear_acceleration);
        out.push((
            ns,
            ImuSample::new(
                ns as f64 * 1e-9,
                Vector3::new(w.x, w.y, w.z),
                Vector3::new(a.x, a.y, a.z),
            ),
        ));
    }
    Ok(out)
}

fn out_of_order(topic: &str, index: usize, ns: i64, prev: i64) -> String {
    format!(
        "topic `{topic}` message {index}: stamp {ns} ns is not after {prev} ns (stamps must \
         increase, as in a EuRoC folder)"
    )
}

/// Checks that `topic` is an image topic of a supported type.
fn image_topic(bag: &Bag, topic: &str, size: (u32, u32)) -> Result<ImageTopic, String> {
    let k = bag.topic(topic).map_err(|e| e.to_string())?;
    let kind = match bag.topics[k].type_name.as_str() {
        t if t == Image::TYPE => Kind::Raw,
        t if t == CompressedImage::TYPE => Kind::Compressed,
        other => {
            return Err(format!(
                "topic `{topic}` carries `{other}`: an image topic must be `{}` or `{}`",
                Image::TYPE,
                CompressedImage::TYPE
            ));
        }
    };
    // Checks the encoding too.
    match kind {
        Kind::Raw => bag.check::<Image>(topic),
        Kind::Compressed => bag.check::<CompressedImage>(topic),
    }
    .map_err(|e| e.to_string())?;
    Ok(ImageTopic {
        name: topic.into(),
        kind,
        size,
    })
}

/// The stamps of a topic's messages (header only), strictly increasing.
fn stamps(bag: &Bag, topic: &ImageTopic) -> Result<Vec<Stamped>, String> {
    let k = bag.topic(&topic.name).map_err(|e| e.to_string())?;
    let mut out: Vec<Stamped> = Vec::new();
    for (message, m) in bag
        .messages
        .iter()
        .enumerate()
        .filter(|(_, m)| m.topic == k)
    {
        let index = out.len();
        let header = Reader::new(&m.data)
            .and_then(|mut r| Header::decode(&mut r))
            .map_err(|e| format!("topic `{}` message {index}: {e}", topic.name))?;
        let ns = header.stamp.as_nanos();
        if let Some(prev) = out.last()
            && ns <= prev.ns
        {
            return Err(out_of_order(&topic.name, index, ns, prev.ns));
        }
        out.push(Stamped { ns, message, index });
    }
    Ok(out)
}

/// Pairs each left image with the nearest right image within `tol` ns (each used once).
/// Returns the pairs and the stamps left without a partner on each side.
fn pair(l: &[Stamped], r: &[Stamped], tol: i64) -> (Vec<(Stamped, Stamped)>, Vec<i64>, Vec<i64>) {
    let (mut pairs, mut lone_l, mut lone_r) = (Vec::new(), Vec::new(), Vec::new());
    let mut j = 0;
    for a in l {
        while j < r.len() && r[j].ns < a.ns.saturating_sub(tol) {
            lone_r.push(r[j].ns);
            j += 1;
        }
        // The nearest of the candidates r[j], r[j+1] within tolerance.
        let best = (j..r.len().min(j + 2))
            .filter(|&k| r[k].ns.abs_diff(a.ns) <= tol.unsigned_abs())
            .min_by_key(|&k| r[k].ns.abs_diff(a.ns));
        match best {
            Some(k) => {
                lone_r.extend(r[j..k].iter().map(|s| s.ns));
                pairs.push((*a, r[k]));
                j = k + 1;
            }
            None => lone_l.push(a.ns),
        }
    }
    lone_r.extend(r[j..].iter().map(|s| s.ns));
    (pairs, lone_l, lone_r)
}

/// Why an image cannot be converted.
#[derive(Debug, Clone, PartialEq)]
pub enum ConvertError {
    /// An encoding or format the runner does not read (the run stops).
    Unsupported(String),
    /// This image is malformed (it is skipped).
    Malformed(String),
}

/// Encodings [`image_to_gray`] reads.
pub const ENCODINGS: &str = "mono8, 8UC1, mono16, 16UC1, rgb8, bgr8, rgba8, bgra8";

/// BT.601 luma of 8-bit R, G, B in 14-bit fixed point (weights 4899, 9617, 1868, summing to
/// 2¹⁴), rounded.
pub fn luma(r: u8, g: u8, b: u8) -> u8 {
    ((u32::from(r) * 4899 + u32::from(g) * 9617 + u32::from(b) * 1868 + 8192) >> 14) as u8
}

/// A `sensor_msgs/Image` as 8-bit gray.
pub fn image_to_gray(img: &Image) -> Result<GrayImage, ConvertError> {
    // (bytes per pixel, pixel → gray)
    type Px = fn(&[u8], bool) -> u8;
    let (bpp, px): (usize, Px) = match img.encoding.as_str() {
        "mono8" | "8UC1" => (1, |p, _| p[0]),
        "mono16" | "16UC1" => (2, |p, be| {
            let v = if be {
                u16::from_be_bytes([p[0], p[1]])
            } else {
                u16::from_le_bytes([p[0], p[1]])
            };
            ((u32::from(v) + 128) / 257) as u8
        }),
        "rgb8" => (3, |p, _| luma(p[0], p[1], p[2])),
        "bgr8" => (3, |p, _| luma(p[2], p[1], p[0])),
        "rgba8" => (4, |p, _| luma(p[0], p[1], p[2])),
        "bgra8" => (4, |p, _| luma(p[2], p[1], p[0])),
        other => {
            return Err(ConvertError::Unsupported(format!(
                "image encoding `{other}` is not supported (supported: {ENCODINGS})"
            )));
        }
    };
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    let row = w
        .checked_mul(bpp)
        .ok_or_else(|| ConvertError::Malformed(format!("width {w} is too large")))?;
    let needed = if h == 0 {
        0
    } else {
        step.checked_mul(h - 1)
            .and_then(|v| v.checked_add(row))
            .ok_or_else(|| ConvertError::Malformed(format!("step {step} is too large")))?
    };
    if step < row || img.data.len() < needed {
        return Err(ConvertError::Malformed(format!(
            "{w}×{h} {} image with step {step} needs {needed} bytes, has {} (step at least {row})",
            img.encoding,
            img.data.len()
        )));
    }
    let be = img.is_bigendian != 0;
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        let line = &img.data[y * step..y * step + row];
        out.extend(line.chunks_exact(bpp).map(|p| px(p, be)));
    }
    GrayImage::from_raw(img.width, img.height, out)
        .ok_or_else(|| ConvertError::Malformed("image size overflow".into()))
}

/// A `sensor_msgs/CompressedImage` (`jpeg` or `png`) as 8-bit gray.
pub fn compressed_to_gray(img: &CompressedImage) -> Result<GrayImage, ConvertError> {
    let format = img.format.to_ascii_lowercase();
    if format.contains("compresseddepth") {
        return Err(ConvertError::Unsupported(format!(
            "compressed image format `{}` is a depth image, not a camera image",
            img.format
        )));
    }
    let named = if format.contains("jpeg") || format.contains("jpg") {
        Some(ImageFormat::Jpeg)
    } else if format.contains("png") {
        Some(ImageFormat::Png)
    } else {
        None
    };
    let guessed = image::guess_format(&img.data)
        .ok()
        .filter(|f| matches!(f, ImageFormat::Jpeg | ImageFormat::Png));
    let Some(fmt) = guessed.or(named) else {
        return Err(ConvertError::Unsupported(format!(
            "compressed image format `{}` is not supported (jpeg or png)",
            img.format
        )));
    };
    let decoded = image::load_from_memory_with_format(&img.data, fmt).map_err(|e| {
        ConvertError::Malformed(format!("cannot decode `{}` image: {e}", img.format))
    })?;
    Ok(match decoded {
        DynamicImage::ImageLuma8(g) => g,
        DynamicImage::ImageLuma16(g) => {
            let (w, h) = g.dimensions();
            let data = g
                .into_raw()
                .into_iter()
                .map(|v| ((u32::from(v) + 128) / 257) as u8);
            GrayImage::from_raw(w, h, data.collect())
                .ok_or_else(|| ConvertError::Malformed("image size overflow".into()))?
        }
        other => {
            let rgb = other.into_rgb8();
            let (w, h) = rgb.dimensions();
            let data = rgb.pixels().map(|p| luma(p[0], p[1], p[2])).collect();
            GrayImage::from_raw(w, h, data)
                .ok_or_else(|| ConvertError::Malformed("image size overflow".into()))?
        }
    })
}

/// Decodes and converts one image message.
fn decode_image(bag: &Bag, topic: &ImageTopic, s: &Stamped) -> Result<GrayImage, ConvertError> {
    let data = &bag.messages[s.message].data;
    match topic.kind {
        Kind::Raw => Image::from_cdr(data)
            .map_err(|e| ConvertError::Malformed(e.to_string()))
            .and_then(|m| image_to_gray(&m)),
        Kind::Compressed => CompressedImage::from_cdr(data)
            .map_err(|e| ConvertError::Malformed(e.to_string()))
            .and_then(|m| compressed_to_gray(&m)),
    }
}

impl BagFrames {
    fn image(&self, topic: &ImageTopic, side: &str, s: &Stamped) -> Result<GrayImage, LoadError> {
        let what = || format!("{side} image ({} message {})", topic.name, s.index);
        let img = decode_image(&self.bag, topic, s).map_err(|e| match e {
            ConvertError::Unsupported(why) => {
                LoadError::Fatal(format!("topic `{}`: {why}", topic.name))
            }
            ConvertError::Malformed(why) => LoadError::Skip(format!("{}: {why}", what())),
        })?;
        if img.dimensions() != topic.size {
            return Err(LoadError::Skip(format!(
                "{} is {}×{}, the calibration says {}×{}",
                what(),
                img.width(),
                img.height(),
                topic.size.0,
                topic.size.1
            )));
        }
        Ok(img)
    }
}

impl FrameSource for BagFrames {
    fn len(&self) -> usize {
        self.pairs.len()
    }
    fn timestamp_ns(&self, i: usize) -> i64 {
        self.pairs[i].0.ns
    }
    fn load(&mut self, i: usize) -> Result<(GrayImage, GrayImage), LoadError> {
        let (l, r) = self.pairs[i];
        Ok((
            self.image(&self.left, "left", &l)?,
            self.image(&self.right, "right", &r)?,
        ))
    }
}
