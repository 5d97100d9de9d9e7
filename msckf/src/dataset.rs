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
    #[error("{path} line {line}: {reason}")]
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
    /// Timestamps are not strictly increasing.
    #[error("{path} line {line}: stamp {got} ns is not after {previous} ns")]
    OutOfOrder {
        /// The file.
        path: String,
        /// 1-based line number.
        line: usize,
        /// The previous timestamp.
        previous: u64,
        /// This one.
        got: u64,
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
    /// Stereo frames.
    pub frames: Vec<StereoFrame>,
    /// Rows of the camera lists whose image is missing (skipped).
    pub missing_images: usize,
}

/// Reads a EuRoC `mav0` folder.
///
/// # Errors
/// [`DatasetError`] naming the file (and line) that cannot be read or parsed.
pub fn load_euroc_sequence(mav0: impl AsRef<Path>) -> Result<EurocSequence, DatasetError> {
    let mav0 = mav0.as_ref();
    let calib = |cam: &str| {
        let path = mav0.join(cam).join("sensor.yaml");
        load_euroc_camera(&path).map_err(|source| DatasetError::Calibration {
            path: path.display().to_string(),
            source,
        })
    };
    let (cam0, cam1) = (calib("cam0")?, calib("cam1")?);
    let imu_path = mav0.join("imu0/data.csv");
    let mut imu = Vec::new();
    let mut last = None;
    for (line, fields) in csv_rows(&imu_path)? {
        let parse_err = |reason: String| DatasetError::Parse {
            path: imu_path.display().to_string(),
            line,
            reason,
        };
        if fields.len() != 7 {
            return Err(parse_err(format!(
                "expected 7 columns, got {}",
                fields.len()
            )));
        }
        let t: u64 = fields[0]
            .parse()
            .map_err(|e| parse_err(format!("stamp `{}`: {e}", fields[0])))?;
        let v: Vec<f64> = fields[1..]
            .iter()
            .map(|f| {
                f.parse::<f64>()
                    .map_err(|e| parse_err(format!("`{f}`: {e}")))
            })
            .collect::<Result<_, _>>()?;
        if let Some(prev) = last
            && t <= prev
        {
            return Err(DatasetError::OutOfOrder {
                path: imu_path.display().to_string(),
                line,
                previous: prev,
                got: t,
            });
        }
        last = Some(t);
        imu.push(ImuSample::new(
            t as f64 * 1e-9,
            Vector3::new(v[0], v[1], v[2]),
            Vector3::new(v[3], v[4], v[5]),
        ));
    }
    let list = |cam: &str| -> Result<Vec<(u64, PathBuf)>, DatasetError> {
        let path = mav0.join(cam).join("data.csv");
        let mut out = Vec::new();
        for (line, fields) in csv_rows(&path)? {
            let parse_err = |reason: String| DatasetError::Parse {
                path: path.display().to_string(),
                line,
                reason,
            };
            if fields.len() != 2 {
                return Err(parse_err(format!(
                    "expected 2 columns, got {}",
                    fields.len()
                )));
            }
            let t: u64 = fields[0]
                .parse()
                .map_err(|e| parse_err(format!("stamp `{}`: {e}", fields[0])))?;
            if let Some(&(prev, _)) = out.last()
                && t <= prev
            {
                return Err(DatasetError::OutOfOrder {
                    path: path.display().to_string(),
                    line,
                    previous: prev,
                    got: t,
                });
            }
            out.push((t, mav0.join(cam).join("data").join(fields[1].trim())));
        }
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
        frames,
        missing_images,
    })
}

/// `(line number, fields)` of the data rows of a CSV file (`#` header and blank lines skipped).
fn csv_rows(path: &Path) -> Result<Vec<(usize, Vec<String>)>, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|source| DatasetError::Io {
        path: path.display().to_string(),
        source,
    })?;
    Ok(text
        .lines()
        .enumerate()
        .filter_map(|(n, l)| {
            let l = l.trim_start_matches('\u{feff}').trim();
            (!l.is_empty() && !l.starts_with('#'))
                .then(|| (n + 1, l.split(',').map(|f| f.trim().to_string()).collect()))
        })
        .collect())
}
