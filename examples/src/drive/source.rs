//! Camera and IMU sources of `ev-drive`, behind two traits, every timestamp on the host's
//! monotonic clock (seconds since the run's [`MonotonicClock`](vehicle_hal::clock::MonotonicClock)
//! epoch).
//!
//! * [`StereoSource`]: the next stereo pair, non-blocking; a source may also carry an IMU
//!   ([`StereoSource::take_imu`]).
//!   * [`EurocReplay`]: a EuRoC-layout folder (`mav0/cam0`, `cam1`, `imu0`) read with msckf's
//!     [`dataset`](msckf::dataset) reader; its timestamps are mapped onto the host clock at
//!     start (the first sample of the folder at the given host time) and frames and IMU samples
//!     are released when the host clock reaches them, as a live sensor would give them. A
//!     thread decodes the images ahead of time.
//!   * `UvcStereo` (cargo feature `uvc`): a side-by-side UVC stereo camera such as the ZED.
//! * [`ImuSource`]: IMU samples in time order. The EuRoC folder's `imu0` is one; [`NoImu`] is
//!   the absence of one (the VIO is then off and the EKF runs on the wheels). The SBG
//!   Ellipse2-N's own serial protocol is not implemented.
//!
//! ```no_run
//! use evkit_apps::drive::source::{EurocReplay, StereoSource};
//!
//! let mut replay = EurocReplay::open(std::path::Path::new("mav0"), 1.0, (672, 376))?;
//! let mut imu = replay.take_imu().expect("a EuRoC folder carries its IMU");
//! let mut samples = Vec::new();
//! imu.poll(1.5, &mut samples)?;
//! if let Some(frame) = replay.poll(1.5)? {
//!     assert!(frame.stamp <= 1.5);
//! }
//! # Ok::<(), evkit_apps::AppError>(())
//! ```

use std::path::Path;
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};
use std::thread::JoinHandle;

use image::GrayImage;
use vehicle_hal::hardware::ImuReading;

use crate::AppError;

/// One stereo pair.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoFrame {
    /// Exposure time, s (host clock).
    pub stamp: f64,
    /// Left image (cam0).
    pub left: GrayImage,
    /// Right image (cam1).
    pub right: GrayImage,
}

/// A source of stereo pairs. See the module documentation.
pub trait StereoSource {
    /// What the source is, for messages (`EuRoC replay of …`, `UVC /dev/video0`).
    fn describe(&self) -> String;

    /// The newest frame not returned before whose time is at or before `now` (s, host
    /// clock), without blocking; `Ok(None)` when there is none yet. Older frames that are due
    /// too are dropped (and counted): a loop that fell behind catches up.
    ///
    /// # Errors
    /// [`AppError::Device`] when the source has failed for good (a file that cannot be
    /// decoded, a camera that vanished).
    fn poll(&mut self, now: f64) -> Result<Option<StereoFrame>, AppError>;

    /// Hands a frame back once it has been used, so the source can reuse its buffers.
    fn recycle(&mut self, frame: StereoFrame) {
        let _ = frame;
    }

    /// The IMU the source carries, if any. Returns it once; later calls return `None`.
    fn take_imu(&mut self) -> Option<Box<dyn ImuSource>> {
        None
    }

    /// Frames dropped because a newer one was due (or the consumer was behind).
    fn dropped(&self) -> u64 {
        0
    }

    /// Whether the source will give no more frames (the end of a replay).
    fn finished(&self) -> bool {
        false
    }
}

/// A source of IMU samples (body frame = `base_link`, REP-103).
pub trait ImuSource {
    /// What the source is, for messages.
    fn describe(&self) -> String;

    /// Appends to `out`, in time order, every sample not returned before whose time is at or
    /// before `now` (s, host clock).
    ///
    /// # Errors
    /// [`AppError::Device`] when the IMU has failed for good.
    fn poll(&mut self, now: f64, out: &mut Vec<ImuReading>) -> Result<(), AppError>;
}

/// No IMU at all.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoImu;

impl ImuSource for NoImu {
    fn describe(&self) -> String {
        "none".into()
    }

    fn poll(&mut self, _now: f64, _out: &mut Vec<ImuReading>) -> Result<(), AppError> {
        Ok(())
    }
}

/// The IMU of a EuRoC folder (`imu0/data.csv`), released in real time.
#[derive(Debug)]
pub struct EurocImu {
    name: String,
    samples: Vec<ImuReading>,
    next: usize,
}

impl ImuSource for EurocImu {
    fn describe(&self) -> String {
        format!("{} ({} samples)", self.name, self.samples.len())
    }

    fn poll(&mut self, now: f64, out: &mut Vec<ImuReading>) -> Result<(), AppError> {
        while let Some(s) = self.samples.get(self.next) {
            if s.stamp > now {
                break;
            }
            out.push(*s);
            self.next += 1;
        }
        Ok(())
    }
}

/// Splits a side-by-side YUYV image (`2W × H`, rows `stride` bytes apart) into its left and
/// right halves as gray images (`W × H` each, the luma bytes): what a ZED delivers over UVC.
///
/// # Errors
/// A message when the images are not of equal size, or `buf` is too short for their size at
/// `stride` (which must hold `4W` bytes of a row).
///
/// ```
/// use evkit_apps::drive::source::split_side_by_side_yuyv;
/// use image::GrayImage;
///
/// // 4 × 1 pixels: Y0 U Y1 V | Y2 U Y3 V.
/// let buf = [10, 128, 20, 128, 30, 128, 40, 128];
/// let (mut l, mut r) = (GrayImage::new(2, 1), GrayImage::new(2, 1));
/// split_side_by_side_yuyv(&buf, 8, &mut l, &mut r)?;
/// assert_eq!(l.as_raw(), &[10, 20]);
/// assert_eq!(r.as_raw(), &[30, 40]);
/// # Ok::<(), String>(())
/// ```
pub fn split_side_by_side_yuyv(
    buf: &[u8],
    stride: usize,
    left: &mut GrayImage,
    right: &mut GrayImage,
) -> Result<(), String> {
    if left.dimensions() != right.dimensions() {
        return Err(format!(
            "left {:?} and right {:?} images differ in size",
            left.dimensions(),
            right.dimensions()
        ));
    }
    let (w, h) = (left.width() as usize, left.height() as usize);
    let row = 4 * w;
    if stride < row || h == 0 || buf.len() < stride * (h - 1) + row {
        return Err(format!(
            "a {}×{h} YUYV image needs rows of {row} bytes {stride} apart: got {} bytes",
            2 * w,
            buf.len()
        ));
    }
    let (l, r) = (left.as_mut(), right.as_mut());
    for y in 0..h {
        let src = &buf[y * stride..y * stride + row];
        let (sl, sr) = src.split_at(2 * w);
        for (d, s) in l[y * w..(y + 1) * w].iter_mut().zip(sl.chunks_exact(2)) {
            *d = s[0];
        }
        for (d, s) in r[y * w..(y + 1) * w].iter_mut().zip(sr.chunks_exact(2)) {
            *d = s[0];
        }
    }
    Ok(())
}

/// What the decoding thread sends.
type Decoded = Result<StereoFrame, AppError>;

/// A EuRoC-layout folder replayed in real time. See the module documentation.
#[derive(Debug)]
pub struct EurocReplay {
    name: String,
    frames: usize,
    imu: Option<EurocImu>,
    rx: Receiver<Decoded>,
    pending: Option<StereoFrame>,
    done: bool,
    dropped: u64,
    worker: Option<JoinHandle<()>>,
}

/// Host time of a dataset time.
fn host_time(t: f64, t0: f64, host_start: f64) -> f64 {
    host_start + (t - t0)
}

fn load_gray(path: &Path) -> Result<GrayImage, AppError> {
    image::open(path)
        .map(|i| i.to_luma8())
        .map_err(|e| AppError::Device {
            device: format!("EuRoC image {}", path.display()),
            reason: e.to_string(),
        })
}

impl EurocReplay {
    /// Moves the next decoded frame into `pending`; false when none is ready.
    fn fetch(&mut self) -> Result<bool, AppError> {
        if self.done {
            return Ok(false);
        }
        match self.rx.try_recv() {
            Ok(Ok(f)) => {
                self.pending = Some(f);
                Ok(true)
            }
            Ok(Err(e)) => {
                self.done = true;
                Err(e)
            }
            Err(TryRecvError::Empty) => Ok(false),
            Err(TryRecvError::Disconnected) => {
                self.done = true;
                Ok(false)
            }
        }
    }

    /// Opens the `mav0` folder; its first sample (IMU or frame) will be released at
    /// `host_start` (s, host clock). Every image must be `resolution` (the calibration's).
    ///
    /// # Errors
    /// [`AppError::Setup`] naming the file when the folder cannot be read, has no stereo
    /// frames, or its images do not have the calibration's size.
    pub fn open(mav0: &Path, host_start: f64, resolution: (u32, u32)) -> Result<Self, AppError> {
        let name = format!("EuRoC replay of {}", mav0.display());
        let seq = msckf::dataset::load_euroc_sequence(mav0)
            .map_err(|e| AppError::setup("camera (EuRoC folder)", e))?;
        let first = seq.frames.first().ok_or_else(|| {
            AppError::setup(
                "camera (EuRoC folder)",
                format!(
                    "{}: no stereo frame (cam0 and cam1 list no common image)",
                    mav0.display()
                ),
            )
        })?;
        for p in [&first.left, &first.right] {
            let dims = image::image_dimensions(p).map_err(|e| {
                AppError::setup("camera (EuRoC folder)", format!("{}: {e}", p.display()))
            })?;
            if dims != resolution {
                return Err(AppError::setup(
                    "camera (EuRoC folder)",
                    format!(
                        "{}: the image is {}×{}, the calibration's cameras are {}×{}",
                        p.display(),
                        dims.0,
                        dims.1,
                        resolution.0,
                        resolution.1
                    ),
                ));
            }
        }
        let t0 = seq
            .imu
            .first()
            .map_or(f64::INFINITY, |s| s.stamp)
            .min(first.stamp());
        let imu = EurocImu {
            name: format!("imu0 of {}", mav0.display()),
            samples: seq
                .imu
                .iter()
                .map(|s| ImuReading {
                    stamp: host_time(s.stamp, t0, host_start).max(0.0),
                    angular_velocity: s.angular_velocity,
                    linear_acceleration: s.linear_acceleration,
                })
                .collect(),
            next: 0,
        };
        let frames: Vec<(f64, std::path::PathBuf, std::path::PathBuf)> = seq
            .frames
            .iter()
            .map(|f| {
                (
                    host_time(f.stamp(), t0, host_start),
                    f.left.clone(),
                    f.right.clone(),
                )
            })
            .collect();
        let count = frames.len();
        // A few frames ahead: decoding never holds up the loop, and memory stays bounded.
        let (tx, rx): (SyncSender<Decoded>, Receiver<Decoded>) = sync_channel(4);
        let worker = std::thread::Builder::new()
            .name("euroc-replay".into())
            .spawn(move || {
                for (t, l, r) in frames {
                    let decoded = load_gray(&l).and_then(|left| {
                        let right = load_gray(&r)?;
                        if left.dimensions() != resolution || right.dimensions() != resolution {
                            return Err(AppError::Device {
                                device: format!("EuRoC image {}", l.display()),
                                reason: format!(
                                    "the pair is {:?} and {:?}, the calibration's cameras are {resolution:?}",
                                    left.dimensions(),
                                    right.dimensions()
                                ),
                            });
                        }
                        Ok(StereoFrame {
                            stamp: t,
                            left,
                            right,
                        })
                    });
                    let failed = decoded.is_err();
                    if tx.send(decoded).is_err() || failed {
                        return;
                    }
                }
            })
            .map_err(|e| AppError::setup("camera (EuRoC folder)", e))?;
        Ok(Self {
            name,
            frames: count,
            imu: Some(imu),
            rx,
            pending: None,
            done: false,
            dropped: 0,
            worker: Some(worker),
        })
    }

    /// Stereo frames in the folder.
    pub fn len(&self) -> usize {
        self.frames
    }

    /// Whether the folder has no stereo frame (never: [`EurocReplay::open`] refuses it).
    pub fn is_empty(&self) -> bool {
        self.frames == 0
    }
}

impl StereoSource for EurocReplay {
    fn describe(&self) -> String {
        format!("{} ({} stereo frames)", self.name, self.frames)
    }

    fn poll(&mut self, now: f64) -> Result<Option<StereoFrame>, AppError> {
        loop {
            if self.pending.is_none() && !self.fetch()? {
                return Ok(None);
            }
            if !self.pending.as_ref().is_some_and(|f| f.stamp <= now) {
                return Ok(None);
            }
            let due = self.pending.take();
            // A newer frame that is due too makes this one stale: the loop fell behind.
            if self.fetch()? && self.pending.as_ref().is_some_and(|f| f.stamp <= now) {
                self.dropped += 1;
                continue;
            }
            return Ok(due);
        }
    }

    fn dropped(&self) -> u64 {
        self.dropped
    }

    fn take_imu(&mut self) -> Option<Box<dyn ImuSource>> {
        self.imu.take().map(|i| Box::new(i) as Box<dyn ImuSource>)
    }

    fn finished(&self) -> bool {
        self.done && self.pending.is_none()
    }
}

impl Drop for EurocReplay {
    fn drop(&mut self) {
        // Unblock the decoder (its channel closes with `rx`), then wait for it.
        let (_, rx) = sync_channel(1);
        drop(std::mem::replace(&mut self.rx, rx));
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vehicle_hal::nalgebra::Vector3;

    #[test]
    fn yuyv_halves_keep_the_luma_of_each_camera() {
        // 6 × 2 side-by-side (3 px per camera), stride padded to 16 bytes.
        let (w, h, stride) = (3usize, 2usize, 16usize);
        let mut buf = vec![0u8; stride * h];
        for y in 0..h {
            for x in 0..2 * w {
                buf[y * stride + 2 * x] = (10 * y + x) as u8; // Y
                buf[y * stride + 2 * x + 1] = 200; // U or V
            }
        }
        let (mut l, mut r) = (GrayImage::new(3, 2), GrayImage::new(3, 2));
        split_side_by_side_yuyv(&buf, stride, &mut l, &mut r).unwrap();
        for y in 0..h as u32 {
            for x in 0..w as u32 {
                assert_eq!(l.get_pixel(x, y).0[0], (10 * y + x) as u8);
                assert_eq!(r.get_pixel(x, y).0[0], (10 * y + x + 3) as u8);
            }
        }
        assert!(split_side_by_side_yuyv(&buf[..20], stride, &mut l, &mut r).is_err());
        assert!(split_side_by_side_yuyv(&buf, 8, &mut l, &mut r).is_err());
        let mut small = GrayImage::new(2, 2);
        assert!(split_side_by_side_yuyv(&buf, stride, &mut l, &mut small).is_err());
    }

    /// A EuRoC folder of `n` 8 × 4 stereo frames at 10 Hz (left gray level = index, right =
    /// 100 + index) and IMU at 100 Hz, starting at 5 s of dataset time.
    fn tiny_euroc(name: &str, n: usize) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("evkit-euroc-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mav0 = dir.join("mav0");
        let yaml = "%YAML:1.0\nT_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]\nrate_hz: 10\nresolution: [8, 4]\ncamera_model: pinhole\nintrinsics: [5.0, 5.0, 4.0, 2.0]\ndistortion_model: radial-tangential\ndistortion_coefficients: [0.0, 0.0, 0.0, 0.0]\n";
        let mut list = String::from("#timestamp [ns],filename\n");
        for cam in ["cam0", "cam1"] {
            std::fs::create_dir_all(mav0.join(cam).join("data")).unwrap();
            std::fs::write(mav0.join(cam).join("sensor.yaml"), yaml).unwrap();
        }
        for k in 0..n {
            let ns = 5_000_000_000u64 + k as u64 * 100_000_000;
            list.push_str(&format!("{ns},{ns}.png\n"));
            GrayImage::from_pixel(8, 4, image::Luma([k as u8]))
                .save(mav0.join("cam0/data").join(format!("{ns}.png")))
                .unwrap();
            GrayImage::from_pixel(8, 4, image::Luma([100 + k as u8]))
                .save(mav0.join("cam1/data").join(format!("{ns}.png")))
                .unwrap();
        }
        std::fs::write(mav0.join("cam0/data.csv"), &list).unwrap();
        std::fs::write(mav0.join("cam1/data.csv"), &list).unwrap();
        std::fs::create_dir_all(mav0.join("imu0")).unwrap();
        let mut imu = String::from("#timestamp [ns],wx,wy,wz,ax,ay,az\n");
        for k in 0..10 * n {
            imu.push_str(&format!(
                "{},0,0,0.1,0,0,9.8\n",
                5_000_000_000u64 + k as u64 * 10_000_000
            ));
        }
        std::fs::write(mav0.join("imu0/data.csv"), imu).unwrap();
        mav0
    }

    /// Polls until the decoder thread has the frame due at `now` ready (bounded wait).
    fn poll_until(r: &mut EurocReplay, now: f64) -> Option<StereoFrame> {
        let start = std::time::Instant::now();
        while start.elapsed() < std::time::Duration::from_secs(5) {
            if let Some(f) = r.poll(now).unwrap() {
                return Some(f);
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        None
    }

    #[test]
    fn a_euroc_folder_is_replayed_on_the_host_clock_newest_frame_first() {
        let mav0 = tiny_euroc("replay", 5);
        let mut r = EurocReplay::open(&mav0, 20.0, (8, 4)).unwrap();
        assert_eq!(r.len(), 5);
        let mut imu = r.take_imu().unwrap();
        assert!(r.take_imu().is_none(), "the IMU is handed out once");
        // Dataset 5.0 s is host 20.0 s: nothing before, the first frame at 20.0 s.
        assert_eq!(r.poll(19.99).unwrap(), None);
        let f = poll_until(&mut r, 20.0).unwrap();
        assert_eq!(
            (
                f.stamp,
                f.left.get_pixel(0, 0).0[0],
                f.right.get_pixel(7, 3).0[0]
            ),
            (20.0, 0, 100)
        );
        let mut samples = Vec::new();
        imu.poll(20.05, &mut samples).unwrap();
        assert_eq!(samples.len(), 6);
        assert!((samples[5].stamp - 20.05).abs() < 1e-9);
        assert_eq!(samples[0].angular_velocity, Vector3::new(0.0, 0.0, 0.1));
        // The loop falls behind: at 20.35 s frames 1, 2 and 3 are due (all decoded: the four
        // left fit the queue); the newest comes, the older ones are dropped and counted.
        let start = std::time::Instant::now();
        while !r.worker.as_ref().is_some_and(|w| w.is_finished()) {
            assert!(
                start.elapsed() < std::time::Duration::from_secs(5),
                "the decoder finishes"
            );
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        let f = poll_until(&mut r, 20.35).unwrap();
        assert!((f.stamp - 20.3).abs() < 1e-9, "{}", f.stamp);
        assert_eq!(f.left.get_pixel(0, 0).0[0], 3);
        assert_eq!(r.dropped(), 2);
        let f = poll_until(&mut r, 30.0).unwrap();
        assert_eq!(f.left.get_pixel(0, 0).0[0], 4);
        assert!(r.poll(30.0).unwrap().is_none());
        assert!(r.finished());
        let _ = std::fs::remove_dir_all(mav0.parent().unwrap());
    }

    #[test]
    fn a_euroc_folder_of_the_wrong_size_is_refused_naming_the_image() {
        let mav0 = tiny_euroc("size", 1);
        let e = EurocReplay::open(&mav0, 0.0, (672, 376))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("8×4") && e.contains("672×376") && e.contains(".png"),
            "{e}"
        );
        let e = EurocReplay::open(&mav0.join("nope"), 0.0, (8, 4))
            .unwrap_err()
            .to_string();
        assert!(e.contains("nope"), "{e}");
        let _ = std::fs::remove_dir_all(mav0.parent().unwrap());
    }

    #[test]
    fn euroc_samples_are_released_when_the_host_clock_reaches_them() {
        let mut imu = EurocImu {
            name: "t".into(),
            samples: (0..10)
                .map(|k| ImuReading {
                    stamp: 0.1 + 0.01 * k as f64,
                    angular_velocity: Vector3::zeros(),
                    linear_acceleration: Vector3::new(0.0, 0.0, 9.8),
                })
                .collect(),
            next: 0,
        };
        let mut out = Vec::new();
        imu.poll(0.05, &mut out).unwrap();
        assert!(out.is_empty());
        imu.poll(0.125, &mut out).unwrap();
        assert_eq!(out.len(), 3);
        imu.poll(0.125, &mut out).unwrap();
        assert_eq!(out.len(), 3, "each sample once");
        imu.poll(10.0, &mut out).unwrap();
        assert_eq!(out.len(), 10);
        assert!(out.windows(2).all(|w| w[0].stamp < w[1].stamp));
        assert!((host_time(5.0, 4.0, 1.5) - 2.5).abs() < 1e-12);
    }
}
