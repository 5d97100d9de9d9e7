//! A UVC side-by-side stereo camera (cargo feature `uvc`): the ZED presents itself as one V4L2
//! device delivering a `2W × H` YUYV image, the left camera's view in the left half. A capture
//! thread dequeues each buffer as it arrives, keeps the luma of each half as the left and right
//! gray images ([`split_side_by_side_yuyv`]) and hands the pair to the loop through a short
//! queue; the loop hands used pairs back so their buffers are reused.
//!
//! V4L2 is reached through the `linuxvideo` crate: pure Rust (no libv4l, no bindgen, no
//! libclang), so it builds anywhere the workspace builds. It exposes no buffer timestamps, so a
//! frame's time is its arrival on the host clock minus the configured latency
//! (`camera.uvc.latency`). A UVC camera carries no IMU.
//!
//! ```no_run
//! use evkit_apps::drive::source::StereoSource;
//! use evkit_apps::drive::uvc::{UvcConfig, UvcStereo};
//! use vehicle_hal::clock::{Clock, MonotonicClock};
//!
//! let clock = MonotonicClock::new();
//! let config = UvcConfig { device: "/dev/video0".into(), width: 1344, height: 376, fps: 30, max_rate: 20.0, latency: 0.033 };
//! let mut camera = UvcStereo::open(&config, clock)?;
//! let frame = camera.poll(clock.now())?;
//! # Ok::<(), evkit_apps::AppError>(())
//! ```

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError, sync_channel};

use image::GrayImage;
use linuxvideo::format::{PixFormat, PixelFormat};
use linuxvideo::{Device, Fract};
use vehicle_hal::clock::{Clock, MonotonicClock};

use super::source::{StereoFrame, StereoSource, split_side_by_side_yuyv};
use crate::AppError;

/// How to open the camera.
#[derive(Debug, Clone, PartialEq)]
pub struct UvcConfig {
    /// The V4L2 device.
    pub device: PathBuf,
    /// Width of the side-by-side image, px (even).
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Frame rate asked of the camera, Hz.
    pub fps: u32,
    /// Highest rate frames are passed on, Hz (the others are dropped in the capture thread).
    pub max_rate: f64,
    /// Exposure-to-arrival latency subtracted from the arrival time, s.
    pub latency: f64,
}

type Captured = Result<StereoFrame, AppError>;

/// The camera. See the module documentation.
#[derive(Debug)]
pub struct UvcStereo {
    name: String,
    rx: Receiver<Captured>,
    recycle: SyncSender<StereoFrame>,
    stop: Arc<AtomicBool>,
    dropped: Arc<AtomicU64>,
    failed: bool,
}

impl UvcStereo {
    /// Opens the device, negotiates `width × height` YUYV at `fps` and starts capturing.
    ///
    /// # Errors
    /// [`AppError::Setup`] naming the device and the OS error when it cannot be opened, or when
    /// it does not deliver YUYV at the asked size.
    pub fn open(config: &UvcConfig, clock: MonotonicClock) -> Result<Self, AppError> {
        let dev = config.device.display().to_string();
        let fail = |what: &str, e: std::io::Error| {
            AppError::setup("camera (UVC)", format!("{dev}: {what}: {e}"))
        };
        let device = Device::open(&config.device).map_err(|e| fail("cannot open", e))?;
        let capture = device
            .video_capture(PixFormat::new(
                config.width,
                config.height,
                PixelFormat::YUYV,
            ))
            .map_err(|e| fail("cannot set the capture format", e))?;
        let format = capture.format();
        if format.pixel_format() != PixelFormat::YUYV
            || format.width() != config.width
            || format.height() != config.height
        {
            return Err(AppError::setup(
                "camera (UVC)",
                format!(
                    "{dev}: asked for {}×{} YUYV, the camera offers {}×{} {}",
                    config.width,
                    config.height,
                    format.width(),
                    format.height(),
                    format.pixel_format()
                ),
            ));
        }
        let stride = format.bytes_per_line() as usize;
        // A camera that refuses the rate keeps its own: the time stamps follow either way.
        let _ = capture.set_frame_interval(Fract::new(1, config.fps.max(1)));
        let mut stream = capture
            .into_stream()
            .map_err(|e| fail("cannot start streaming", e))?;
        let (tx, rx): (SyncSender<Captured>, Receiver<Captured>) = sync_channel(2);
        let (recycle, pool): (SyncSender<StereoFrame>, Receiver<StereoFrame>) = sync_channel(4);
        let stop = Arc::new(AtomicBool::new(false));
        let dropped = Arc::new(AtomicU64::new(0));
        let (w, h) = (config.width / 2, config.height);
        let (min_gap, latency) = (0.9 / config.max_rate, config.latency);
        let (stop_c, dropped_c, dev_c) = (stop.clone(), dropped.clone(), dev.clone());
        std::thread::Builder::new()
            .name("uvc-capture".into())
            .spawn(move || {
                let mut last = f64::NEG_INFINITY;
                while !stop_c.load(Ordering::Relaxed) {
                    let mut frame = match pool.try_recv() {
                        Ok(f) => f,
                        Err(_) => StereoFrame {
                            stamp: 0.0,
                            left: GrayImage::new(w, h),
                            right: GrayImage::new(w, h),
                        },
                    };
                    let result = stream.dequeue(|buf| {
                        let t = clock.now() - latency;
                        if t - last < min_gap {
                            return Ok(false);
                        }
                        if buf.is_error() {
                            return Ok(false);
                        }
                        split_side_by_side_yuyv(
                            &buf[..],
                            stride,
                            &mut frame.left,
                            &mut frame.right,
                        )
                        .map_err(std::io::Error::other)?;
                        frame.stamp = t;
                        last = t;
                        Ok(true)
                    });
                    match result {
                        Ok(true) => match tx.try_send(Ok(frame)) {
                            Ok(()) => {}
                            Err(TrySendError::Full(_)) => {
                                dropped_c.fetch_add(1, Ordering::Relaxed);
                            }
                            Err(TrySendError::Disconnected(_)) => return,
                        },
                        Ok(false) => {
                            dropped_c.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                        Err(e) => {
                            let _ = tx.send(Err(AppError::Device {
                                device: format!("camera {dev_c}"),
                                reason: e.to_string(),
                            }));
                            return;
                        }
                    }
                }
            })
            .map_err(|e| AppError::setup("camera (UVC)", e))?;
        Ok(Self {
            name: format!(
                "UVC side-by-side stereo camera {dev} ({}×{} YUYV → two {w}×{h} gray images, ≤ {} Hz)",
                config.width, config.height, config.max_rate
            ),
            rx,
            recycle,
            stop,
            dropped,
            failed: false,
        })
    }
}

impl StereoSource for UvcStereo {
    fn describe(&self) -> String {
        self.name.clone()
    }

    fn poll(&mut self, now: f64) -> Result<Option<StereoFrame>, AppError> {
        let _ = now;
        match self.rx.try_recv() {
            Ok(Ok(f)) => Ok(Some(f)),
            Ok(Err(e)) => {
                self.failed = true;
                Err(e)
            }
            Err(TryRecvError::Empty) => Ok(None),
            Err(TryRecvError::Disconnected) => {
                self.failed = true;
                Ok(None)
            }
        }
    }

    /// Frames the capture thread dropped (over `max_rate`, flagged bad, or the loop behind).
    fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    fn recycle(&mut self, frame: StereoFrame) {
        let _ = self.recycle.try_send(frame);
    }

    fn finished(&self) -> bool {
        self.failed
    }
}

impl Drop for UvcStereo {
    fn drop(&mut self) {
        // The thread sees the flag after its current dequeue (one frame period) and ends; it is
        // not joined, so a stalled camera cannot hold up the exit.
        self.stop.store(true, Ordering::Relaxed);
    }
}
