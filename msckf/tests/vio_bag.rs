//! The VIO runner's ROS 2 bag input and output (`examples/euroc.rs`, `examples/vio/`) on a short
//! rendered stereo sequence written both as a EuRoC folder and as bags:
//!
//! - a `mono8` bag gives exactly the trajectory the folder gives;
//! - `rgb8`, `bgr8`, `rgba8`, `bgra8`, `mono16` (both byte orders) and PNG-compressed images
//!   of the same gray pixels give exactly the `mono8` trajectory; the conversions match their
//!   closed forms;
//! - a truncated bag gives the full run's trajectory up to the damage, and says where it is;
//! - an unknown encoding or type names the topic and the encoding or type; images of the wrong
//!   size are refused naming the frame; out-of-order stamps are refused as in a folder;
//! - stereo pairing within the tolerance, unpaired images reported;
//! - the output bag holds the trajectory (`/odometry/vio`, `/tf`), `/tf_static`, `/imu` and,
//!   when asked, the images.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[allow(dead_code)]
#[path = "../examples/vio/bag_input.rs"]
mod bag_input;
#[allow(dead_code)]
#[path = "../examples/vio/bag_output.rs"]
mod bag_output;
#[allow(dead_code)]
#[path = "../examples/vio/runner.rs"]
mod runner;

use bag_input::{ConvertError, Topics, compressed_to_gray, image_to_gray, luma, open_bag};
use bag_output::BagOutput;
use image::GrayImage;
use msckf::dataset::load_euroc_sequence;
use msckf::sim::{CorridorConfig, RenderConfig, Scene, StereoRenderer};
use msckf::{
    CameraModel, FrontEndConfig, ImuSample, Intrinsics, MsckfConfig, PinholeCamera,
    RadialTangential,
};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
use ros2_bag::bag::{BagWriter, read_bag};
use ros2_bag::msg::{CompressedImage, Header, Image, Imu, Odometry, TfMessage, Time};
use runner::{Calibration, FolderFrames, Sink, StereoVio, build_vio, folder_imu, load_calibration};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const WIDTH: u32 = 240;
const HEIGHT: u32 = 160;
const T0: i64 = 1_403_715_273_262_142_976;
const FRAME_NS: i64 = 50_000_000;
const IMU_NS: i64 = 5_000_000;
const FRAMES: usize = 36;
const GRAVITY: f64 = 9.81;

/// The rendered sequence: a still stereo rig 1.2 m above the floor of a car park, looking down
/// the aisle; the IMU reads gravity with a little deterministic noise.
struct Sequence {
    /// `(ns, left, right)`.
    frames: Vec<(i64, GrayImage, GrayImage)>,
    imu: Vec<(i64, ImuSample)>,
    yaml: [String; 2],
}

/// Body: x forward, y left, z up; cameras: z forward, x right, y down.
fn t_body_cam(y: f64) -> Isometry3<f64> {
    let r = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    Isometry3::from_parts(
        Translation3::new(0.05, y, 0.0),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    )
}

fn camera(cx: f64) -> PinholeCamera<RadialTangential> {
    PinholeCamera::new(
        Intrinsics::new(150.0, 150.0, cx, 79.5).unwrap(),
        RadialTangential::new(-0.05, 0.01, 0.0, 0.0).unwrap(),
        WIDTH,
        HEIGHT,
    )
    .unwrap()
}

fn sensor_yaml(t: &Isometry3<f64>, cx: f64) -> String {
    let m = t.to_homogeneous();
    let data: Vec<String> = (0..4)
        .flat_map(|r| (0..4).map(move |c| (r, c)))
        .map(|(r, c)| format!("{:?}", m[(r, c)]))
        .collect();
    format!(
        "%YAML:1.0\nsensor_type: camera\nT_BS:\n  cols: 4\n  rows: 4\n  data: [{}]\nrate_hz: 20\n\
         resolution: [{WIDTH}, {HEIGHT}]\ncamera_model: pinhole\nintrinsics: [150.0, 150.0, {cx:?}, 79.5]\n\
         distortion_model: radial-tangential\ndistortion_coefficients: [-0.05, 0.01, 0.0, 0.0]\n",
        data.join(", ")
    )
}

fn sequence() -> &'static Sequence {
    static SEQ: OnceLock<Sequence> = OnceLock::new();
    SEQ.get_or_init(|| {
        let (b0, b1) = (t_body_cam(0.06), t_body_cam(-0.06));
        let (cx0, cx1) = (119.5, 118.0);
        let path: Vec<Vector2<f64>> = (0..=20).map(|k| Vector2::new(k as f64, 0.0)).collect();
        let scene = Scene::around_path(&path, &CorridorConfig::default(), 3).unwrap();
        let mut renderer = StereoRenderer::new(
            camera(cx0),
            camera(cx1),
            b1.inverse() * b0,
            RenderConfig::default(),
        )
        .unwrap();
        let body = Isometry3::translation(0.0, 0.0, 1.2);
        let mut frames = Vec::new();
        for k in 0..FRAMES {
            let (mut l, mut r) = renderer.new_images();
            renderer
                .render(&scene, &(body * b0), k as u64, &mut l, &mut r)
                .unwrap();
            frames.push((T0 + k as i64 * FRAME_NS, l, r));
        }
        // IMU from 50 ms before the first frame to the last, a little hashed noise.
        let noise = |j: i64, axis: i64| {
            let h = (j * 7919 + axis * 104_729).wrapping_mul(2_654_435_761) % 1000;
            (h as f64 / 1000.0 - 0.5) * 2e-3
        };
        let imu = (0..=(FRAMES as i64 - 1) * 10 + 10)
            .map(|j| {
                let ns = T0 - 10 * IMU_NS + j * IMU_NS;
                let gyro = Vector3::new(noise(j, 0), noise(j, 1), noise(j, 2)) * 0.1;
                let accel = Vector3::new(noise(j, 3), noise(j, 4), GRAVITY + noise(j, 5));
                (ns, ImuSample::new(ns as f64 * 1e-9, gyro, accel))
            })
            .collect();
        Sequence {
            frames,
            imu,
            yaml: [sensor_yaml(&b0, cx0), sensor_yaml(&b1, cx1)],
        }
    })
}

/// A fresh temporary folder for `name`.
fn temp(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("vio-bag-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The sequence as a EuRoC `mav0` folder.
fn write_folder(dir: &Path) -> PathBuf {
    let seq = sequence();
    let mav0 = dir.join("mav0");
    for (k, cam) in ["cam0", "cam1"].iter().enumerate() {
        std::fs::create_dir_all(mav0.join(cam).join("data")).unwrap();
        std::fs::write(mav0.join(cam).join("sensor.yaml"), &seq.yaml[k]).unwrap();
        let mut list = String::from("#stamp [ns],filename\n");
        for (ns, l, r) in &seq.frames {
            let img = if k == 0 { l } else { r };
            img.save(mav0.join(cam).join("data").join(format!("{ns}.png")))
                .unwrap();
            list.push_str(&format!("{ns},{ns}.png\n"));
        }
        std::fs::write(mav0.join(cam).join("data.csv"), list).unwrap();
    }
    std::fs::create_dir_all(mav0.join("imu0")).unwrap();
    let mut csv = String::from("#stamp [ns],wx,wy,wz,ax,ay,az\n");
    for (ns, s) in &seq.imu {
        let (w, a) = (s.angular_velocity, s.linear_acceleration);
        csv.push_str(&format!(
            "{ns},{:?},{:?},{:?},{:?},{:?},{:?}\n",
            w.x, w.y, w.z, a.x, a.y, a.z
        ));
    }
    std::fs::write(mav0.join("imu0/data.csv"), csv).unwrap();
    mav0
}

/// How a test bag's images are written.
#[derive(Clone, Copy, PartialEq)]
enum Encoding {
    Raw(&'static str, bool),
    Png,
}

/// A gray image as a `sensor_msgs/Image` of `encoding` (gray replicated into the colour
/// channels, 16-bit as `v · 257`), rows padded by 3 bytes.
fn raw_image(ns: i64, frame: &str, img: &GrayImage, encoding: &str, big_endian: bool) -> Image {
    let px = |v: u8| -> Vec<u8> {
        match encoding {
            "rgb8" | "bgr8" => vec![v, v, v],
            "rgba8" | "bgra8" => vec![v, v, v, 255],
            "mono16" | "16UC1" => {
                let w = u16::from(v) * 257;
                if big_endian {
                    w.to_be_bytes().to_vec()
                } else {
                    w.to_le_bytes().to_vec()
                }
            }
            _ => vec![v],
        }
    };
    let bpp = px(0).len() as u32;
    let step = img.width() * bpp + 3;
    let mut data = Vec::new();
    for row in img.rows() {
        data.extend(row.flat_map(|p| px(p.0[0])));
        data.extend([0, 0, 0]);
    }
    Image {
        header: Header {
            stamp: Time::from_nanos(ns),
            frame_id: frame.into(),
        },
        height: img.height(),
        width: img.width(),
        encoding: encoding.into(),
        is_bigendian: u8::from(big_endian),
        step,
        data,
    }
}

fn png(ns: i64, frame: &str, img: &GrayImage) -> CompressedImage {
    let mut data = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut data),
        image::ImageFormat::Png,
    )
    .unwrap();
    CompressedImage {
        header: Header {
            stamp: Time::from_nanos(ns),
            frame_id: frame.into(),
        },
        format: "png".into(),
        data,
    }
}

/// Changes to a test bag.
#[derive(Clone, Copy)]
struct BagSpec {
    encoding: Encoding,
    /// Added to the right images' stamps, ns.
    right_offset: i64,
    /// Frame whose right image is left out.
    drop_right: Option<usize>,
    /// Frame whose left image is half size.
    small_left: Option<usize>,
    /// IMU sample whose stamp is swapped with the next.
    swap_imu: Option<usize>,
}

const MONO8: BagSpec = BagSpec {
    encoding: Encoding::Raw("mono8", false),
    right_offset: 0,
    drop_right: None,
    small_left: None,
    swap_imu: None,
};

/// The sequence as a bag, in recording order: the IMU up to each frame, then its images.
fn write_bag(path: &Path, spec: BagSpec) {
    let seq = sequence();
    let mut bag = BagWriter::create(path).unwrap();
    let mut imu = seq.imu.iter().enumerate().peekable();
    for (k, (ns, l, r)) in seq.frames.iter().enumerate() {
        while let Some((j, (ins, s))) = imu.next_if(|(_, (ins, _))| ins <= ns) {
            let stamp = match spec.swap_imu {
                Some(i) if i == j => seq.imu[j + 1].0,
                Some(i) if i + 1 == j => seq.imu[j - 1].0,
                _ => *ins,
            };
            let m = Imu {
                header: Header {
                    stamp: Time::from_nanos(stamp),
                    frame_id: "imu4".into(),
                },
                angular_velocity: ros2_bag::msg::Vector3::new(
                    s.angular_velocity.x,
                    s.angular_velocity.y,
                    s.angular_velocity.z,
                ),
                linear_acceleration: ros2_bag::msg::Vector3::new(
                    s.linear_acceleration.x,
                    s.linear_acceleration.y,
                    s.linear_acceleration.z,
                ),
                ..Imu::default()
            };
            bag.write("/imu0", *ins as f64 * 1e-9, &m).unwrap();
        }
        let small = image::imageops::thumbnail(l, WIDTH / 2, HEIGHT / 2);
        let left = if spec.small_left == Some(k) {
            &small
        } else {
            l
        };
        let rns = ns + spec.right_offset;
        for (topic, frame, img, stamp, skip) in [
            ("/cam0/image_raw", "cam0", left, *ns, false),
            (
                "/cam1/image_raw",
                "cam1",
                r,
                rns,
                spec.drop_right == Some(k),
            ),
        ] {
            if skip {
                continue;
            }
            let t = stamp as f64 * 1e-9;
            match spec.encoding {
                Encoding::Raw(enc, be) => bag
                    .write(topic, t, &raw_image(stamp, frame, img, enc, be))
                    .unwrap(),
                Encoding::Png => bag.write(topic, t, &png(stamp, frame, img)).unwrap(),
            }
        }
    }
    bag.finish().unwrap();
}

/// Collects the estimates (and writes an output bag when given one).
#[derive(Default)]
struct Collect {
    poses: Vec<(i64, [f64; 7])>,
    warnings: Vec<String>,
    imu: usize,
    bag: Option<BagOutput>,
}

impl Sink for Collect {
    fn warn(&mut self, message: &str) {
        self.warnings.push(message.to_string());
    }
    fn imu(&mut self, ns: i64, s: &ImuSample, vio: &StereoVio) -> Result<(), String> {
        self.imu += 1;
        match &mut self.bag {
            Some(b) => b.imu(ns, s, &vio.filter().config().noise),
            None => Ok(()),
        }
    }
    fn images(&mut self, ns: i64, l: &GrayImage, r: &GrayImage) -> Result<(), String> {
        match &mut self.bag {
            Some(b) => b.images(ns, l, r),
            None => Ok(()),
        }
    }
    fn estimate(&mut self, ns: i64, vio: &StereoVio, gyro: &Vector3<f64>) -> Result<(), String> {
        let p = vio.filter().pose();
        let (v, q) = (p.translation.vector, p.rotation.coords);
        self.poses.push((ns, [v.x, v.y, v.z, q.x, q.y, q.z, q.w]));
        match &mut self.bag {
            Some(b) => b.estimate(ns, vio.filter(), gyro),
            None => Ok(()),
        }
    }
}

fn vio(cal: &Calibration) -> StereoVio {
    build_vio(cal, FrontEndConfig::default(), MsckfConfig::default()).unwrap()
}

fn sizes(cal: &Calibration) -> [(u32, u32); 2] {
    [cal.cam0.camera.resolution(), cal.cam1.camera.resolution()]
}

/// The runner on a EuRoC folder, as `euroc MAV0` runs it.
fn run_folder(mav0: &Path) -> Collect {
    let seq = load_euroc_sequence(mav0).unwrap();
    let cal = Calibration {
        cam0: seq.cam0.clone(),
        cam1: seq.cam1.clone(),
    };
    let mut sink = Collect::default();
    runner::run(
        &mut vio(&cal),
        &folder_imu(&seq),
        &mut FolderFrames(&seq),
        None,
        &[],
        &mut sink,
    )
    .unwrap();
    sink
}

/// The runner on a bag, as `euroc --bag BAG --calibration MAV0` runs it.
fn run_bag(
    bag: &Path,
    mav0: &Path,
    tolerance_ns: i64,
    mut sink: Collect,
) -> Result<Collect, String> {
    let cal = load_calibration(mav0)?;
    let seq = open_bag(bag, &Topics::default(), tolerance_ns, sizes(&cal))?;
    sink.warnings
        .extend(seq.notes.iter().map(|n| format!("note: {n}")));
    let mut frames = seq.frames;
    runner::run(&mut vio(&cal), &seq.imu, &mut frames, None, &[], &mut sink)?;
    Ok(sink)
}

/// The folder path's trajectory and messages.
struct Trajectory {
    poses: Vec<(i64, [f64; 7])>,
    warnings: Vec<String>,
}

/// The folder and its trajectory, computed once.
fn reference() -> &'static (PathBuf, Trajectory) {
    static REF: OnceLock<(PathBuf, Trajectory)> = OnceLock::new();
    REF.get_or_init(|| {
        let mav0 = write_folder(&temp("folder"));
        let run = run_folder(&mav0);
        let t = Trajectory {
            poses: run.poses,
            warnings: run.warnings,
        };
        (mav0, t)
    })
}

const TOL: i64 = 3_000_000;

#[test]
fn a_mono8_bag_gives_the_folder_trajectory() {
    let (mav0, folder) = reference();
    assert!(
        folder.poses.len() >= FRAMES / 3,
        "only {} poses: {:?}",
        folder.poses.len(),
        folder.warnings
    );
    let path = temp("mono8").join("run.mcap");
    write_bag(&path, MONO8);
    let bag = run_bag(&path, mav0, TOL, Collect::default()).unwrap();
    assert_eq!(bag.poses, folder.poses);
    assert!(bag.warnings.is_empty(), "{:?}", bag.warnings);
    assert_eq!(bag.imu, sequence().imu.len(), "every sample is fed");
    println!(
        "{FRAMES} frames, {} poses, equal bit for bit",
        bag.poses.len()
    );
}

#[test]
fn colour_16_bit_and_png_images_give_the_mono8_trajectory() {
    let (mav0, folder) = reference();
    let dir = temp("encodings");
    for (name, encoding) in [
        ("rgb8", Encoding::Raw("rgb8", false)),
        ("bgr8", Encoding::Raw("bgr8", false)),
        ("rgba8", Encoding::Raw("rgba8", false)),
        ("bgra8", Encoding::Raw("bgra8", false)),
        ("mono16-le", Encoding::Raw("mono16", false)),
        ("16UC1-be", Encoding::Raw("16UC1", true)),
        ("png", Encoding::Png),
    ] {
        let path = dir.join(format!("{name}.mcap"));
        write_bag(&path, BagSpec { encoding, ..MONO8 });
        let bag = run_bag(&path, mav0, TOL, Collect::default()).unwrap();
        assert_eq!(bag.poses, folder.poses, "{name}");
    }
}

#[test]
fn conversions_follow_their_closed_forms() {
    let img = |encoding: &str, data: Vec<u8>, step: u32, be: u8| Image {
        height: 1,
        width: 2,
        encoding: encoding.into(),
        is_bigendian: be,
        step,
        data,
        ..Image::default()
    };
    // BT.601: 0.299 R + 0.587 G + 0.114 B, rounded.
    for (r, g, b) in [
        (255, 0, 0),
        (0, 255, 0),
        (0, 0, 255),
        (10, 200, 30),
        (255, 255, 255),
    ] {
        let y = (0.299 * r as f64 + 0.587 * g as f64 + 0.114 * b as f64).round() as u8;
        assert!(
            luma(r, g, b).abs_diff(y) <= 1,
            "{r} {g} {b}: {} vs {y}",
            luma(r, g, b)
        );
        let rgb = image_to_gray(&img("rgb8", vec![r, g, b, 0, 0, 0], 6, 0)).unwrap();
        let bgr = image_to_gray(&img("bgr8", vec![b, g, r, 0, 0, 0], 6, 0)).unwrap();
        let bgra = image_to_gray(&img("bgra8", vec![b, g, r, 7, 0, 0, 0, 0], 8, 0)).unwrap();
        assert_eq!(rgb.as_raw()[0], luma(r, g, b));
        assert_eq!(bgr.as_raw()[0], luma(r, g, b));
        assert_eq!(bgra.as_raw()[0], luma(r, g, b));
    }
    // 16 bit: round(v / 257), in both byte orders.
    for v in [0u16, 1, 128, 129, 257, 40_000, 65_535] {
        let want = (f64::from(v) / 257.0).round() as u8;
        let mut le = v.to_le_bytes().to_vec();
        le.extend([0, 0]);
        let mut be = v.to_be_bytes().to_vec();
        be.extend([0, 0]);
        assert_eq!(
            image_to_gray(&img("mono16", le, 4, 0)).unwrap().as_raw()[0],
            want
        );
        assert_eq!(
            image_to_gray(&img("mono16", be, 4, 1)).unwrap().as_raw()[0],
            want
        );
    }
    // Too little data, a step shorter than a row, an unknown encoding.
    assert!(matches!(
        image_to_gray(&img("mono8", vec![1], 2, 0)),
        Err(ConvertError::Malformed(_))
    ));
    assert!(matches!(
        image_to_gray(&img("rgb8", vec![0; 6], 3, 0)),
        Err(ConvertError::Malformed(_))
    ));
    match image_to_gray(&img("yuv422", vec![0; 4], 4, 0)) {
        Err(ConvertError::Unsupported(why)) => assert!(why.contains("`yuv422`"), "{why}"),
        other => panic!("{other:?}"),
    }
    // PNG exactly, JPEG within its compression error.
    let (_, left, _) = &sequence().frames[0];
    assert_eq!(&compressed_to_gray(&png(0, "cam0", left)).unwrap(), left);
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
        .encode_image(left)
        .unwrap();
    let decoded = compressed_to_gray(&CompressedImage {
        format: "mono8; jpeg compressed mono8".into(),
        data: jpeg,
        ..CompressedImage::default()
    })
    .unwrap();
    let mean_error = decoded
        .as_raw()
        .iter()
        .zip(left.as_raw())
        .map(|(a, b)| f64::from(a.abs_diff(*b)))
        .sum::<f64>()
        / left.as_raw().len() as f64;
    assert!(mean_error < 2.0, "JPEG mean error {mean_error}");
    match compressed_to_gray(&CompressedImage {
        format: "tiff".into(),
        data: vec![1, 2, 3],
        ..CompressedImage::default()
    }) {
        Err(ConvertError::Unsupported(why)) => assert!(why.contains("`tiff`"), "{why}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_truncated_bag_gives_the_trajectory_up_to_the_damage() {
    let (mav0, folder) = reference();
    let dir = temp("truncated");
    let full = dir.join("full.mcap");
    write_bag(&full, MONO8);
    let bytes = std::fs::read(&full).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 7 / 10]).unwrap();
    let bag = run_bag(&cut, mav0, TOL, Collect::default()).unwrap();
    let damage = bag
        .warnings
        .iter()
        .find(|w| w.contains("broken after"))
        .unwrap_or_else(|| panic!("no damage reported: {:?}", bag.warnings));
    assert!(damage.contains("cut.mcap"), "{damage}");
    let n = bag.poses.len();
    assert!(
        n > 0 && n < folder.poses.len(),
        "{n} of {}",
        folder.poses.len()
    );
    assert_eq!(bag.poses[..], folder.poses[..n]);
}

#[test]
fn unknown_encodings_and_types_name_the_topic() {
    let (mav0, _) = reference();
    let cal = load_calibration(mav0).unwrap();
    let dir = temp("unknown");
    let bayer = dir.join("bayer.mcap");
    write_bag(
        &bayer,
        BagSpec {
            encoding: Encoding::Raw("bayer_rggb8", false),
            ..MONO8
        },
    );
    let err = open_bag(&bayer, &Topics::default(), TOL, sizes(&cal))
        .err()
        .unwrap();
    assert!(
        err.contains("/cam0/image_raw") && err.contains("`bayer_rggb8`"),
        "{err}"
    );
    let good = dir.join("good.mcap");
    write_bag(&good, MONO8);
    // An image topic that carries IMU messages, an IMU topic that carries images.
    for (topics, topic, ty) in [
        (
            Topics {
                left: "/imu0".into(),
                ..Topics::default()
            },
            "/imu0",
            "sensor_msgs/msg/Imu",
        ),
        (
            Topics {
                imu: "/cam1/image_raw".into(),
                ..Topics::default()
            },
            "/cam1/image_raw",
            "sensor_msgs/msg/Image",
        ),
    ] {
        let err = open_bag(&good, &topics, TOL, sizes(&cal)).err().unwrap();
        assert!(err.contains(topic) && err.contains(ty), "{err}");
    }
    let topics = Topics {
        right: "/stereo/right".into(),
        ..Topics::default()
    };
    let err = open_bag(&good, &topics, TOL, sizes(&cal)).err().unwrap();
    assert!(
        err.contains("/stereo/right") && err.contains("/cam1/image_raw (sensor_msgs/msg/Image)"),
        "{err}"
    );
}

#[test]
fn images_of_the_wrong_size_are_refused_naming_the_frame() {
    let (mav0, folder) = reference();
    let path = temp("size").join("run.mcap");
    let k = FRAMES - 5;
    write_bag(
        &path,
        BagSpec {
            small_left: Some(k),
            ..MONO8
        },
    );
    let bag = run_bag(&path, mav0, TOL, Collect::default()).unwrap();
    let ns = sequence().frames[k].0;
    assert_eq!(bag.warnings.len(), 1, "{:?}", bag.warnings);
    let w = &bag.warnings[0];
    assert!(
        w.starts_with(&format!(
            "frame {ns} skipped: left image (/cam0/image_raw message {k}) is 120×80"
        )) && w.contains("240×160"),
        "{w}"
    );
    // The frames before are untouched, and the run goes on after it.
    let before = folder.poses.iter().take_while(|p| p.0 < ns).count();
    assert_eq!(bag.poses[..before], folder.poses[..before]);
    assert_eq!(bag.poses.len(), folder.poses.len() - 1);
    assert!(bag.poses.iter().all(|p| p.0 != ns));
}

#[test]
fn out_of_order_stamps_are_refused_as_in_a_folder() {
    let (mav0, _) = reference();
    let cal = load_calibration(mav0).unwrap();
    let dir = temp("order");
    let path = dir.join("run.mcap");
    write_bag(
        &path,
        BagSpec {
            swap_imu: Some(40),
            ..MONO8
        },
    );
    let err = open_bag(&path, &Topics::default(), TOL, sizes(&cal))
        .err()
        .unwrap();
    let imu = &sequence().imu;
    assert!(
        err.contains(&format!(
            "topic `/imu0` message 41: stamp {} ns is not after {} ns",
            imu[40].0, imu[41].0
        )),
        "{err}"
    );
    // The folder refuses the same rows.
    let csv = mav0.join("imu0/data.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines.swap(41, 42);
    let copy = write_folder(&dir);
    std::fs::write(copy.join("imu0/data.csv"), lines.join("\n")).unwrap();
    let err = load_euroc_sequence(&copy).err().unwrap().to_string();
    assert!(err.contains("is not after"), "{err}");
}

#[test]
fn stereo_images_are_paired_within_the_tolerance() {
    let (mav0, folder) = reference();
    let dir = temp("pairing");
    // Right images 1 ms late: paired, the trajectory is the folder's (frames take the left
    // stamp).
    let late = dir.join("late.mcap");
    write_bag(
        &late,
        BagSpec {
            right_offset: 1_000_000,
            ..MONO8
        },
    );
    let bag = run_bag(&late, mav0, TOL, Collect::default()).unwrap();
    assert_eq!(bag.poses, folder.poses);
    // With a tolerance under the offset, nothing pairs and every image is reported.
    let bag = run_bag(&late, mav0, 500_000, Collect::default()).unwrap();
    assert!(bag.poses.is_empty());
    let notes: Vec<&String> = bag
        .warnings
        .iter()
        .filter(|w| w.contains("no partner"))
        .collect();
    assert_eq!(notes.len(), 2, "{:?}", bag.warnings);
    assert!(notes[0].starts_with(&format!("note: {FRAMES} left images (/cam0/image_raw)")));
    assert!(notes[1].starts_with(&format!("note: {FRAMES} right images (/cam1/image_raw)")));
    // A missing right image: its left image is reported by stamp.
    let k = FRAMES - 3;
    let dropped = dir.join("dropped.mcap");
    write_bag(
        &dropped,
        BagSpec {
            drop_right: Some(k),
            ..MONO8
        },
    );
    let bag = run_bag(&dropped, mav0, TOL, Collect::default()).unwrap();
    let ns = sequence().frames[k].0;
    assert_eq!(bag.warnings.len(), 1, "{:?}", bag.warnings);
    assert!(
        bag.warnings[0].starts_with("note: 1 left images (/cam0/image_raw) have no partner")
            && bag.warnings[0].contains(&format!("stamps {ns} ns")),
        "{}",
        bag.warnings[0]
    );
    assert_eq!(bag.poses.len(), folder.poses.len() - 1);
}

#[test]
fn the_output_bag_holds_the_trajectory_transforms_and_imu() {
    let (mav0, _) = reference();
    let cal = load_calibration(mav0).unwrap();
    let dir = temp("output");
    let input = dir.join("in.mcap");
    write_bag(&input, MONO8);
    for images in [false, true] {
        let out = dir.join(format!("out-{images}.mcap"));
        let sink = Collect {
            bag: Some(
                BagOutput::create(
                    &out,
                    "imu",
                    [cal.cam0.t_body_sensor, cal.cam1.t_body_sensor],
                    images,
                )
                .unwrap(),
            ),
            ..Collect::default()
        };
        let mut run = run_bag(&input, mav0, TOL, sink).unwrap();
        run.bag.take().unwrap().finish().unwrap();
        let bag = read_bag(&out).unwrap();
        assert!(bag.damage.is_none());
        let mut names: Vec<(&str, &str)> = bag
            .topics
            .iter()
            .map(|t| (t.name.as_str(), t.type_name.as_str()))
            .collect();
        names.sort();
        let mut want = vec![
            ("/imu", "sensor_msgs/msg/Imu"),
            ("/odometry/vio", "nav_msgs/msg/Odometry"),
            ("/tf", "tf2_msgs/msg/TFMessage"),
            ("/tf_static", "tf2_msgs/msg/TFMessage"),
        ];
        if images {
            want.extend([
                ("/cam0/image_raw", "sensor_msgs/msg/Image"),
                ("/cam1/image_raw", "sensor_msgs/msg/Image"),
            ]);
            want.sort();
        }
        assert_eq!(names, want);

        let odom: Vec<(f64, Odometry)> = bag.decode("/odometry/vio").unwrap();
        let tf: Vec<(f64, TfMessage)> = bag.decode("/tf").unwrap();
        assert_eq!(odom.len(), run.poses.len());
        assert_eq!(tf.len(), run.poses.len());
        for (((_, o), (_, t)), (ns, p)) in odom.iter().zip(&tf).zip(&run.poses) {
            assert_eq!(o.header.stamp, Time::from_nanos(*ns));
            assert_eq!(
                (o.header.frame_id.as_str(), o.child_frame_id.as_str()),
                ("odom", "imu")
            );
            let q = &o.pose.pose.orientation;
            let pp = &o.pose.pose.position;
            assert_eq!([pp.x, pp.y, pp.z, q.x, q.y, q.z, q.w], *p);
            let t = &t.transforms[0];
            assert_eq!(
                (t.header.frame_id.as_str(), t.child_frame_id.as_str()),
                ("odom", "imu")
            );
            assert_eq!(t.header.stamp, o.header.stamp);
            assert_eq!(
                [t.translation.x, t.translation.y, t.translation.z],
                [pp.x, pp.y, pp.z]
            );
            for cov in [&o.pose.covariance, &o.twist.covariance] {
                let m = nalgebra::Matrix6::from_row_slice(cov);
                assert_eq!(m, m.transpose());
                let eig = m.symmetric_eigenvalues();
                assert!(eig.iter().all(|&e| e > -1e-12 * eig.max()), "{eig:?}");
                assert!((0..6).all(|k| m[(k, k)] > 0.0));
            }
            // Still: the body velocity is small, and is the world velocity rotated.
            let v = &o.twist.twist.linear;
            assert!((v.x.powi(2) + v.y.powi(2) + v.z.powi(2)).sqrt() < 0.1);
        }

        let statics: Vec<(f64, TfMessage)> = bag.decode("/tf_static").unwrap();
        assert_eq!(statics.len(), 1);
        for (t, (cam, child)) in statics[0]
            .1
            .transforms
            .iter()
            .zip([(&cal.cam0, "cam0"), (&cal.cam1, "cam1")])
        {
            assert_eq!(
                (t.header.frame_id.as_str(), t.child_frame_id.as_str()),
                ("imu", child)
            );
            let want = cam.t_body_sensor.translation.vector;
            assert_eq!(
                [t.translation.x, t.translation.y, t.translation.z],
                [want.x, want.y, want.z]
            );
        }

        let imu: Vec<(f64, Imu)> = bag.decode("/imu").unwrap();
        assert_eq!(imu.len(), run.imu);
        for ((_, m), (ns, s)) in imu.iter().zip(&sequence().imu) {
            assert_eq!(m.header.stamp, Time::from_nanos(*ns));
            assert_eq!(m.header.frame_id, "imu");
            assert_eq!(m.orientation_covariance[0], -1.0);
            assert_eq!(m.linear_acceleration.z, s.linear_acceleration.z);
        }
        if images {
            let left: Vec<(f64, Image)> = bag.decode("/cam0/image_raw").unwrap();
            assert_eq!(left.len(), FRAMES);
            for ((_, m), (ns, l, _)) in left.iter().zip(&sequence().frames) {
                assert_eq!(m.header.stamp, Time::from_nanos(*ns));
                assert_eq!(
                    (m.header.frame_id.as_str(), m.encoding.as_str()),
                    ("cam0", "mono8")
                );
                assert_eq!(&image_to_gray(m).unwrap(), l);
            }
        }
    }
}

#[test]
fn a_bag_written_from_the_folder_reads_back_to_the_same_trajectory() {
    let (mav0, folder) = reference();
    let seq = load_euroc_sequence(mav0).unwrap();
    let cal = Calibration {
        cam0: seq.cam0.clone(),
        cam1: seq.cam1.clone(),
    };
    let out = temp("round-trip").join("run.mcap");
    let mut sink = Collect {
        bag: Some(
            BagOutput::create(
                &out,
                "base_link",
                [cal.cam0.t_body_sensor, cal.cam1.t_body_sensor],
                true,
            )
            .unwrap(),
        ),
        ..Collect::default()
    };
    runner::run(
        &mut vio(&cal),
        &folder_imu(&seq),
        &mut FolderFrames(&seq),
        None,
        &[],
        &mut sink,
    )
    .unwrap();
    sink.bag.take().unwrap().finish().unwrap();
    assert_eq!(sink.poses, folder.poses);
    // The written bag as input: its /imu and images give the run again.
    let topics = Topics {
        imu: "/imu".into(),
        ..Topics::default()
    };
    let again = open_bag(&out, &topics, 0, sizes(&cal)).unwrap();
    assert!(again.notes.is_empty(), "{:?}", again.notes);
    let mut frames = again.frames;
    let mut replay = Collect::default();
    runner::run(
        &mut vio(&cal),
        &again.imu,
        &mut frames,
        None,
        &[],
        &mut replay,
    )
    .unwrap();
    assert_eq!(replay.poses, folder.poses);
    let odom: Vec<(f64, Odometry)> = read_bag(&out).unwrap().decode("/odometry/vio").unwrap();
    assert!(odom.iter().all(|(_, o)| o.child_frame_id == "base_link"));
}
