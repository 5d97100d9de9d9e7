//! The VIO runner's core, shared by the EuRoC folder and the ROS 2 bag inputs: the calibration,
//! the VIO built from it, and the loop that feeds IMU samples and stereo frames in time order
//! and hands every estimate to a [`Sink`].

use image::GrayImage;
use msckf::dataset::EurocSequence;
use msckf::{
    Camera, EurocCamera, FrontEnd, FrontEndConfig, ImuSample, Msckf, MsckfConfig, StereoRig, Vio,
    load_euroc_camera,
};
use nalgebra::Vector3;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The VIO over the cameras of `sensor.yaml` files.
pub type StereoVio = Vio<Camera, Camera>;

/// The two cameras of a EuRoC-style calibration.
#[derive(Debug, Clone)]
pub struct Calibration {
    /// cam0 (left): model and `T_BS`.
    pub cam0: EurocCamera,
    /// cam1 (right).
    pub cam1: EurocCamera,
}

/// Reads `cam0/sensor.yaml` and `cam1/sensor.yaml` from `dir`, or from `dir/mav0` when `dir`
/// is a EuRoC sequence's root. (`imu0/sensor.yaml` is not read: the IMU noise comes from
/// `--config`, as for a EuRoC folder.)
pub fn load_calibration(dir: &Path) -> Result<Calibration, String> {
    let base: PathBuf = if dir.join("cam0/sensor.yaml").is_file() {
        dir.to_path_buf()
    } else if dir.join("mav0/cam0/sensor.yaml").is_file() {
        dir.join("mav0")
    } else {
        return Err(format!(
            "calibration {}: no cam0/sensor.yaml (nor mav0/cam0/sensor.yaml) there",
            dir.display()
        ));
    };
    let cam = |name: &str| {
        let path = base.join(name).join("sensor.yaml");
        load_euroc_camera(&path).map_err(|e| format!("calibration {}: {e}", path.display()))
    };
    Ok(Calibration {
        cam0: cam("cam0")?,
        cam1: cam("cam1")?,
    })
}

/// The front end and filter for `cal`, with the extrinsics of its `sensor.yaml` files.
pub fn build_vio(
    cal: &Calibration,
    frontend_cfg: FrontEndConfig,
    mut filter_cfg: MsckfConfig,
) -> Result<StereoVio, String> {
    let t_c1_c0 = cal.cam1.t_body_sensor.inverse() * cal.cam0.t_body_sensor;
    filter_cfg.t_body_cam0 = cal.cam0.t_body_sensor;
    filter_cfg.t_cam1_cam0 = t_c1_c0;
    let rig =
        StereoRig::new(cal.cam0.camera, cal.cam1.camera, t_c1_c0).map_err(|e| e.to_string())?;
    let frontend = FrontEnd::new(rig, frontend_cfg).map_err(|e| e.to_string())?;
    let filter = Msckf::new(filter_cfg).map_err(|e| e.to_string())?;
    Ok(Vio::new(frontend, filter))
}

/// Why a frame's images could not be had.
#[derive(Debug, Clone, PartialEq)]
pub enum LoadError {
    /// This frame is skipped (reported), the run goes on.
    Skip(String),
    /// The run stops.
    Fatal(String),
}

/// Stereo frames in time order, their images loaded on demand.
pub trait FrameSource {
    /// Number of frames.
    fn len(&self) -> usize;
    /// Exposure time of frame `i`, ns.
    fn timestamp_ns(&self, i: usize) -> i64;
    /// The left and right images of frame `i`, 8-bit gray.
    fn load(&mut self, i: usize) -> Result<(GrayImage, GrayImage), LoadError>;
}

/// The frames of a EuRoC folder (PNG files).
pub struct FolderFrames<'a>(pub &'a EurocSequence);

impl FrameSource for FolderFrames<'_> {
    fn len(&self) -> usize {
        self.0.frames.len()
    }
    fn timestamp_ns(&self, i: usize) -> i64 {
        i64::try_from(self.0.frames[i].timestamp_ns).unwrap_or(i64::MAX)
    }
    fn load(&mut self, i: usize) -> Result<(GrayImage, GrayImage), LoadError> {
        let read = |p: &PathBuf| {
            image::open(p)
                .map(|i| i.into_luma8())
                .map_err(|e| LoadError::Fatal(format!("cannot read {}: {e}", p.display())))
        };
        let frame = &self.0.frames[i];
        Ok((read(&frame.left)?, read(&frame.right)?))
    }
}

/// The IMU samples of a EuRoC sequence with their stamps in ns, as `imu0/data.csv` lists them.
pub fn folder_imu(seq: &EurocSequence) -> Vec<(i64, ImuSample)> {
    seq.imu_stamps_ns
        .iter()
        .zip(&seq.imu)
        .map(|(&ns, s)| (i64::try_from(ns).unwrap_or(i64::MAX), *s))
        .collect()
}

/// Receives what the run does. Every method but [`Sink::estimate`] defaults to nothing.
pub trait Sink {
    /// A frame skipped or not fused, an IMU sample refused.
    fn warn(&mut self, message: &str);
    /// An IMU sample the filter accepted (`ns`: its stamp).
    fn imu(&mut self, _ns: i64, _sample: &ImuSample, _vio: &StereoVio) -> Result<(), String> {
        Ok(())
    }
    /// The images of a frame about to be tracked.
    fn images(&mut self, _ns: i64, _left: &GrayImage, _right: &GrayImage) -> Result<(), String> {
        Ok(())
    }
    /// The filter's estimate after the frame at `ns` (only once it is initialised); `gyro` is
    /// the last accepted gyro reading (rad/s, body frame, bias not removed).
    fn estimate(&mut self, ns: i64, vio: &StereoVio, gyro: &Vector3<f64>) -> Result<(), String>;
    /// A frame is done (tracked or skipped); `features` tracked in it.
    fn progress(&mut self, _features: usize) {}
    /// Everything about a frame once it is done (tracked, dropped, blanked or skipped), with
    /// the filter after it (for a dropped frame: propagated to its last IMU sample).
    fn frame(&mut self, _record: &FrameRecord, _vio: &StereoVio) -> Result<(), String> {
        Ok(())
    }
}

/// What the run does to a frame's images (`euroc --outage`, `--drop-frames`, `--blank-frame`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FrameEvent {
    /// Tracked as read.
    #[default]
    Keep,
    /// Not given to the VIO (a camera outage or a dropped frame); its IMU samples are.
    Drop,
    /// Both images replaced by a uniform gray image (`BLANK_LEVEL`).
    Blank,
}

impl FrameEvent {
    /// The name written to the per-frame CSV.
    pub fn name(self) -> &'static str {
        match self {
            Self::Keep => "keep",
            Self::Drop => "drop",
            Self::Blank => "blank",
        }
    }
}

/// Gray level of a blanked frame.
pub const BLANK_LEVEL: u8 = 128;

/// Simulated camera failures, in seconds after the first frame's stamp.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Events {
    /// `(start, duration)`: every frame in `[start, start + duration)` is dropped.
    pub outages: Vec<(f64, f64)>,
    /// `(start, count)`: the `count` frames from the first at or after `start` are dropped.
    pub drops: Vec<(f64, usize)>,
    /// The first frame at or after each of these gets blank images.
    pub blanks: Vec<f64>,
}

impl Events {
    /// Whether there is nothing to simulate.
    pub fn is_empty(&self) -> bool {
        self.outages.is_empty() && self.drops.is_empty() && self.blanks.is_empty()
    }

    /// What happens to each frame of `frames` (a dropped frame stays dropped when a blank
    /// falls on it too).
    pub fn plan(&self, frames: &dyn FrameSource) -> Vec<FrameEvent> {
        let n = frames.len();
        let mut plan = vec![FrameEvent::Keep; n];
        if n == 0 {
            return plan;
        }
        let t0 = frames.timestamp_ns(0);
        let secs: Vec<f64> = (0..n)
            .map(|i| (frames.timestamp_ns(i) - t0) as f64 * 1e-9)
            .collect();
        let first_from = |s: f64| secs.partition_point(|&t| t < s - 1e-6);
        for &s in &self.blanks {
            if let Some(e) = plan.get_mut(first_from(s)) {
                *e = FrameEvent::Blank;
            }
        }
        for &(s, d) in &self.outages {
            for (e, &t) in plan.iter_mut().zip(&secs) {
                if t >= s - 1e-6 && t < s + d - 1e-6 {
                    *e = FrameEvent::Drop;
                }
            }
        }
        for &(s, count) in &self.drops {
            let k = first_from(s);
            for e in plan.iter_mut().skip(k).take(count) {
                *e = FrameEvent::Drop;
            }
        }
        plan
    }
}

/// One frame of a run, for [`Sink::frame`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameRecord {
    /// Frame stamp, ns.
    pub ns: i64,
    /// What was done to its images.
    pub event: FrameEvent,
    /// Whether the front end and the filter took it (false: dropped, or refused).
    pub processed: bool,
    /// Features in the frame's observations (0 when not processed).
    pub features: usize,
    /// Of them, tracked from the previous frame (the front end's `after − added`).
    pub tracked: usize,
    /// Features the filter used in its updates after this frame.
    pub used: usize,
    /// Front-end time, s (0 when not processed).
    pub t_front: f64,
    /// Filter time, s (0 when not processed).
    pub t_filter: f64,
}

/// What a run did.
#[derive(Debug, Default, Clone)]
pub struct RunStats {
    /// Front-end time per tracked frame, s.
    pub t_front: Vec<f64>,
    /// Filter time per tracked frame, s.
    pub t_filter: Vec<f64>,
    /// Features tracked, summed over the frames.
    pub features: usize,
    /// Estimates handed to [`Sink::estimate`].
    pub written: usize,
    /// Frames after which the filter moved its OC-EKF first estimates
    /// ([`UpdateReport::relinearized`](msckf::filter::UpdateReport::relinearized)).
    pub relinearized: usize,
}

/// Runs `vio` over the first `max_frames` frames of `frames`, feeding each frame the IMU
/// samples up to its time first, with simulated camera failures: `events[i]` says what happens
/// to frame `i` (frames past the end of `events`, all of them for `&[]`, are kept). A dropped
/// frame's IMU samples still reach the filter, which is propagated through them
/// ([`Vio::propagate_buffered`](msckf::Vio::propagate_buffered)) for [`Sink::frame`]; no
/// estimate is written for it. A blank frame is tracked on two uniform gray images.
pub fn run(
    vio: &mut StereoVio,
    imu: &[(i64, ImuSample)],
    frames: &mut dyn FrameSource,
    max_frames: Option<usize>,
    events: &[FrameEvent],
    sink: &mut dyn Sink,
) -> Result<RunStats, String> {
    let mut stats = RunStats::default();
    let mut imu = imu.iter().peekable();
    let mut gyro = Vector3::zeros();
    for i in 0..frames.len().min(max_frames.unwrap_or(usize::MAX)) {
        let ns = frames.timestamp_ns(i);
        let t = ns as f64 * 1e-9;
        while let Some((sns, s)) = imu.next_if(|(_, s)| s.stamp <= t) {
            match vio.process_imu(s) {
                Ok(()) => {
                    gyro = s.angular_velocity;
                    sink.imu(*sns, s, vio)?;
                }
                Err(e) => sink.warn(&format!("IMU sample at {:.6} s skipped: {e}", s.stamp)),
            }
        }
        let event = events.get(i).copied().unwrap_or_default();
        let mut record = FrameRecord {
            ns,
            event,
            processed: false,
            features: 0,
            tracked: 0,
            used: 0,
            t_front: 0.0,
            t_filter: 0.0,
        };
        if event == FrameEvent::Drop {
            vio.propagate_buffered();
            sink.frame(&record, vio)?;
            sink.progress(0);
            continue;
        }
        let loaded = match frames.load(i) {
            Ok(images) => images,
            Err(LoadError::Skip(why)) => {
                sink.warn(&format!("frame {ns} skipped: {why}"));
                sink.frame(&record, vio)?;
                sink.progress(0);
                continue;
            }
            Err(LoadError::Fatal(why)) => return Err(why),
        };
        let (left, right) = if event == FrameEvent::Blank {
            let blank = |img: &GrayImage| {
                GrayImage::from_pixel(img.width(), img.height(), image::Luma([BLANK_LEVEL]))
            };
            (blank(&loaded.0), blank(&loaded.1))
        } else {
            loaded
        };
        sink.images(ns, &left, &right)?;
        let start = Instant::now();
        let obs = match vio.track(t, &left, &right) {
            Ok(obs) => obs,
            Err(e) => {
                sink.warn(&format!("frame {ns} skipped: {e}"));
                sink.frame(&record, vio)?;
                sink.progress(0);
                continue;
            }
        };
        let mid = Instant::now();
        let report = vio.update(&obs);
        stats.t_front.push((mid - start).as_secs_f64());
        stats.t_filter.push(mid.elapsed().as_secs_f64());
        stats.features += obs.observations.len();
        let fs = vio.frontend().stats();
        record.processed = true;
        record.features = obs.observations.len();
        record.tracked = fs.after.saturating_sub(fs.added);
        record.t_front = stats.t_front.last().copied().unwrap_or(0.0);
        record.t_filter = stats.t_filter.last().copied().unwrap_or(0.0);
        match report {
            Ok(r) if r.filter.initialized => {
                record.used = r.filter.features_used;
                stats.relinearized += usize::from(r.filter.relinearized);
                sink.estimate(ns, vio, &gyro)?;
                stats.written += 1;
            }
            Ok(_) => {}
            Err(e) => sink.warn(&format!("frame {ns} not fused: {e}")),
        }
        sink.frame(&record, vio)?;
        sink.progress(obs.observations.len());
    }
    Ok(stats)
}
