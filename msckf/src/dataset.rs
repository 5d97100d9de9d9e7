//! Reader of EuRoC MAV folders (`mav0/` with `cam0/`, `cam1/`, `imu0/`): calibration, the IMU
//! stream and the list of stereo frames.
//!
//! `imu0/data.csv` rows are `timestamp_ns, wx, wy, wz, ax, ay, az` (rad/s, m/s², IMU frame,
//! which is EuRoC's body frame); `camN/data.csv` rows are `timestamp_ns, filename`. A stereo
//! frame is a timestamp listed by both cameras whose two images exist (EuRoC lists some images
//! it does not ship). Timestamps become seconds as `ns · 10⁻⁹` (f64 keeps 0.2 µs at 2014's
//! epoch times, far below the 5 ms IMU period).

use crate::camera::{EurocCamera, load_euroc_camera};
use crate::error::CalibrationError;
use crate::filter::imu::ImuSample;
use crate::rows::{BadRow, BadRowPolicy, ReadError, Separator, for_each_row, numbers, stamp_ns};
use nalgebra::Vector3;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Errors reading a EuRoC folder.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A CSV row is malformed.
    #[error("{path}:{line}: {reason}")]
    Parse {
        /// The file.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A calibration file is invalid.
    #[error("calibration {path}: {source}")]
    Calibration {
        /// The file.
        path: String,
        /// The error.
        #[source]
        source: CalibrationError,
    },
}

/// A stereo frame of the sequence.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StereoFrame {
    /// Exposure time, nanoseconds.
    pub timestamp_ns: u64,
    /// Left (cam0) image.
    pub left: PathBuf,
    /// Right (cam1) image.
    pub right: PathBuf,
}

impl StereoFrame {
    /// Exposure time, seconds.
    pub fn stamp(&self) -> f64 {
        self.timestamp_ns as f64 * 1e-9
    }
}

/// A EuRoC sequence: calibration, IMU samples and stereo frames, in time order.
#[derive(Debug, Clone)]
pub struct EurocSequence {
    /// cam0 calibration (model and `T_BS`).
    pub cam0: EurocCamera,
    /// cam1 calibration.
    pub cam1: EurocCamera,
    /// IMU samples, body frame.
    pub imu: Vec<ImuSample>,
    /// The stamps of [`EurocSequence::imu`] as `imu0/data.csv` lists them, ns.
    pub imu_stamps_ns: Vec<u64>,
    /// Stereo frames.
    pub frames: Vec<StereoFrame>,
    /// Rows of the camera lists whose image is missing (skipped).
    pub missing_images: usize,
    /// Rows of the CSV files that could not be used and were skipped
    /// ([`BadRowPolicy::Skip`]; always empty with [`BadRowPolicy::Strict`]).
    pub skipped_rows: Vec<BadRow>,
}

/// Reads a EuRoC `mav0` folder; the first unusable CSV row is an error
/// ([`load_euroc_sequence_with`] and [`BadRowPolicy::Strict`]).
///
/// # Errors
/// [`DatasetError`] naming the file (and line) that cannot be read or parsed.
pub fn load_euroc_sequence(mav0: impl AsRef<Path>) -> Result<EurocSequence, DatasetError> {
    load_euroc_sequence_with(mav0, BadRowPolicy::Strict)
}

/// The error of a CSV file.
fn csv_error(path: &Path, e: ReadError) -> DatasetError {
    match e {
        ReadError::Io(source) => DatasetError::Io {
            path: path.display().to_string(),
            source,
        },
        ReadError::Bad(b) => DatasetError::Parse {
            path: b.file,
            line: b.line as usize,
            reason: b.reason,
        },
    }
}

/// Reads a EuRoC `mav0` folder, bad CSV rows handled by `policy` (skipped ones are listed in
/// [`EurocSequence::skipped_rows`]).
///
/// # Errors
/// [`DatasetError`] naming the file (and line) that cannot be read or parsed.
pub fn load_euroc_sequence_with(
    mav0: impl AsRef<Path>,
    policy: BadRowPolicy,
) -> Result<EurocSequence, DatasetError> {
    let mav0 = mav0.as_ref();
    let calib = |cam: &str| {
        let path = mav0.join(cam).join("sensor.yaml");
        load_euroc_camera(&path).map_err(|source| DatasetError::Calibration {
            path: path.display().to_string(),
            source,
        })
    };
    let (cam0, cam1) = (calib("cam0")?, calib("cam1")?);
    let mut skipped_rows = Vec::new();
    let imu_path = mav0.join("imu0/data.csv");
    let mut imu = Vec::new();
    let mut imu_stamps_ns = Vec::new();
    let mut last = None;
    for_each_row(
        &imu_path,
        Separator::Comma,
        policy,
        &mut skipped_rows,
        |f| {
            if f.len() != 7 {
                return Err(format!("expected 7 columns, got {}", f.len()));
            }
            let t = stamp_ns(f[0], last)?;
            let [wx, wy, wz, ax, ay, az] = numbers::<6>(&f[1..])?;
            last = Some(t);
            imu_stamps_ns.push(t);
            imu.push(ImuSample::new(
                t as f64 * 1e-9,
                Vector3::new(wx, wy, wz),
                Vector3::new(ax, ay, az),
            ));
            Ok(())
        },
    )
    .map_err(|e| csv_error(&imu_path, e))?;
    let mut list = |cam: &str| -> Result<Vec<(u64, PathBuf)>, DatasetError> {
        let path = mav0.join(cam).join("data.csv");
        let mut out: Vec<(u64, PathBuf)> = Vec::new();
        for_each_row(&path, Separator::Comma, policy, &mut skipped_rows, |f| {
            if f.len() != 2 {
                return Err(format!("expected 2 columns, got {}", f.len()));
            }
            let t = stamp_ns(f[0], out.last().map(|&(t, _)| t))?;
            if f[1].is_empty() {
                return Err("empty file name".into());
            }
            out.push((t, mav0.join(cam).join("data").join(f[1])));
            Ok(())
        })
        .map_err(|e| csv_error(&path, e))?;
        Ok(out)
    };
    let (left, right) = (list("cam0")?, list("cam1")?);
    let right: HashMap<u64, PathBuf> = right.into_iter().collect();
    let mut frames = Vec::new();
    let mut missing_images = 0;
    for (t, l) in left {
        match right.get(&t) {
            Some(r) if l.is_file() && r.is_file() => frames.push(StereoFrame {
                timestamp_ns: t,
                left: l,
                right: r.clone(),
            }),
            _ => missing_images += 1,
        }
    }
    Ok(EurocSequence {
        cam0,
        cam1,
        imu,
        imu_stamps_ns,
        frames,
        missing_images,
        skipped_rows,
    })
}
