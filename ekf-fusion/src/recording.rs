//! Reading recorded runs: the CSV formats of robot_localization's converted test bags.
//!
//! Columns are found by their header name (any order, extra columns ignored):
//!
//! * odometry (`nav_msgs/Odometry`): `stamp` (s), `frame_id`, `child_frame_id`, pose
//!   `px py pz qx qy qz qw`, twist `vx vy vz wx wy wz`, diagonal variances `pose_var0..5` and
//!   `twist_var0..5` (x y z roll pitch yaw order);
//! * IMU (`sensor_msgs/Imu`): `stamp`, `frame_id`, orientation `qx qy qz qw`, angular velocity
//!   `wx wy wz` (rad/s), specific force `ax ay az` (m/s², gravity included), diagonal variances
//!   `q_var0..2`, `w_var0..2`, `a_var0..2` (a first variance of −1 marks the block absent).
//!
//! Numbers may be `nan` or `inf`; the filter drops and reports such components.

use crate::error::{Error, Result};
use crate::sensor::{ImuData, Input, PoseData, SensorKind, TwistData};
use nalgebra::{Matrix3, Matrix6, Quaternion, Vector3};

/// One row of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Time stamp (s).
    pub stamp: f64,
    /// 1-based line of the file the record came from (for messages about it).
    pub line: usize,
    /// `frame_id` column (reference frame of a pose; frame of an IMU).
    pub frame_id: String,
    /// `child_frame_id` column (odometry only): frame of the twist.
    pub child_frame_id: Option<String>,
    /// The data.
    pub data: RecordData,
}

/// The data of one row.
// Rows are stored once and handed out by reference; boxing would only add allocations.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RecordData {
    /// An odometry row.
    Odometry(PoseData, TwistData),
    /// An IMU row.
    Imu(ImuData),
}

impl Record {
    /// The input for a sensor of kind `kind`: odometry rows feed odometry, pose and twist sensors;
    /// IMU rows feed IMU sensors. `None` when the row cannot feed that kind.
    pub fn input_for(&self, kind: SensorKind) -> Option<Input> {
        match (&self.data, kind) {
            (RecordData::Odometry(p, t), SensorKind::Odometry) => Some(Input::Odometry(*p, *t)),
            (RecordData::Odometry(p, _), SensorKind::Pose) => Some(Input::Pose(*p)),
            (RecordData::Odometry(_, t), SensorKind::Twist) => Some(Input::Twist(*t)),
            (RecordData::Imu(i), SensorKind::Imu) => Some(Input::Imu(*i)),
            _ => None,
        }
    }
}

const ODOM: &[&str] = &[
    "stamp", "px", "py", "pz", "qx", "qy", "qz", "qw", "vx", "vy", "vz", "wx", "wy", "wz",
];
const IMU: &[&str] = &[
    "stamp", "qx", "qy", "qz", "qw", "wx", "wy", "wz", "ax", "ay", "az",
];

/// Reads a recording (odometry or IMU, told apart by the header). `name` is used in errors.
///
/// # Errors
/// [`Error::Csv`] with the line and the column that is missing or not a number.
pub fn read_csv(name: &str, text: &str) -> Result<Vec<Record>> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(csv_err(name, 1, "empty file"));
    };
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |c: &str| cols.iter().position(|h| *h == c);
    let is_imu = find("ax").is_some() && find("px").is_none();
    let wanted: &[&str] = if is_imu { IMU } else { ODOM };
    let mut idx = Vec::with_capacity(wanted.len());
    for c in wanted {
        idx.push(find(c).ok_or_else(|| csv_err(name, 1, format!("missing column `{c}`")))?);
    }
    let var_names: Vec<String> = if is_imu {
        ["q_var", "w_var", "a_var"]
            .iter()
            .flat_map(|p| (0..3).map(move |k| format!("{p}{k}")))
            .collect()
    } else {
        ["pose_var", "twist_var"]
            .iter()
            .flat_map(|p| (0..6).map(move |k| format!("{p}{k}")))
            .collect()
    };
    let mut var_idx = Vec::with_capacity(var_names.len());
    for c in &var_names {
        var_idx.push(find(c).ok_or_else(|| csv_err(name, 1, format!("missing column `{c}`")))?);
    }
    let frame_col = find("frame_id");
    let child_col = find("child_frame_id");
    let mut out = Vec::new();
    for (n, line) in lines {
        let line_no = n + 1;
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |col: usize, label: &str| -> Result<f64> {
            let s = fields
                .get(col)
                .ok_or_else(|| csv_err(name, line_no, format!("missing field `{label}`")))?;
            s.parse::<f64>()
                .map_err(|_| csv_err(name, line_no, format!("`{label}` = `{s}` is not a number")))
        };
        let v: Vec<f64> = idx
            .iter()
            .zip(wanted)
            .map(|(&c, l)| num(c, l))
            .collect::<Result<_>>()?;
        let var: Vec<f64> = var_idx
            .iter()
            .zip(&var_names)
            .map(|(&c, l)| num(c, l))
            .collect::<Result<_>>()?;
        let text_col = |c: Option<usize>| c.and_then(|c| fields.get(c)).map(|s| s.to_string());
        let data = if is_imu {
            let d3 =
                |k: usize| Matrix3::from_diagonal(&Vector3::new(var[k], var[k + 1], var[k + 2]));
            RecordData::Imu(ImuData {
                orientation: Quaternion::new(v[4], v[1], v[2], v[3]),
                orientation_covariance: d3(0),
                angular_velocity: Vector3::new(v[5], v[6], v[7]),
                angular_velocity_covariance: d3(3),
                linear_acceleration: Vector3::new(v[8], v[9], v[10]),
                linear_acceleration_covariance: d3(6),
            })
        } else {
            let d6 = |k: usize| {
                Matrix6::from_diagonal(&nalgebra::Vector6::from_column_slice(&var[k..k + 6]))
            };
            RecordData::Odometry(
                PoseData {
                    position: Vector3::new(v[1], v[2], v[3]),
                    orientation: Quaternion::new(v[7], v[4], v[5], v[6]),
                    covariance: d6(0),
                },
                TwistData {
                    linear: Vector3::new(v[8], v[9], v[10]),
                    angular: Vector3::new(v[11], v[12], v[13]),
                    covariance: d6(6),
                },
            )
        };
        out.push(Record {
            stamp: v[0],
            line: line_no,
            frame_id: text_col(frame_col).unwrap_or_default(),
            child_frame_id: text_col(child_col),
            data,
        });
    }
    Ok(out)
}

/// The records of one sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct Stream {
    /// Sensor name (e.g. `odom0`).
    pub sensor: String,
    /// Its records, in file order.
    pub records: Vec<Record>,
}

/// Takes each sensor's frames from its first record, where the configuration leaves them
/// unset: an IMU's `frame_id` is its frame; an odometry's `child_frame_id` is its frame and its
/// `frame_id` its reference frame (unless it is the world frame). `base_link` means no transform.
pub fn assign_frames(config: &mut crate::EstimatorConfig, streams: &[Stream]) {
    let base = config.frames.base_link.clone();
    let world = config.frames.world.clone();
    let useful = |f: &str, skip: &str| (!f.is_empty() && f != skip).then(|| f.to_string());
    for stream in streams {
        let Some(first) = stream.records.first() else {
            continue;
        };
        let Some(s) = config.sensors.iter_mut().find(|s| s.name == stream.sensor) else {
            continue;
        };
        match &first.data {
            RecordData::Imu(_) => {
                if s.frame.is_none() {
                    s.frame = useful(&first.frame_id, &base);
                }
            }
            RecordData::Odometry(..) => {
                if s.frame.is_none() {
                    s.frame = first
                        .child_frame_id
                        .as_deref()
                        .and_then(|f| useful(f, &base));
                }
                if s.reference_frame.is_none() {
                    s.reference_frame = useful(&first.frame_id, &world);
                }
            }
        }
    }
}

/// All records of all streams in timestamp order; ties keep stream order, then file order.
/// Each item is (stream index, record).
pub fn merged(streams: &[Stream]) -> Vec<(usize, &Record)> {
    let mut all: Vec<(usize, &Record)> = streams
        .iter()
        .enumerate()
        .flat_map(|(k, s)| s.records.iter().map(move |r| (k, r)))
        .collect();
    // total_cmp: NaN stamps sort last and are refused by the estimator.
    all.sort_by(|a, b| a.1.stamp.total_cmp(&b.1.stamp));
    all
}

fn csv_err(file: &str, line: usize, reason: impl Into<String>) -> Error {
    Error::Csv {
        file: file.into(),
        line,
        reason: reason.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_imu_and_reports_bad_fields() {
        let text = "stamp,frame_id,qx,qy,qz,qw,wx,wy,wz,ax,ay,az,q_var0,q_var1,q_var2,w_var0,w_var1,w_var2,a_var0,a_var1,a_var2\n\
                    1.5,imu_link,0,0,0,1,0.1,0.2,0.3,0,0,9.8,-1,0,0,1,1,1,2,2,2\n";
        let r = read_csv("imu.csv", text).unwrap();
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].frame_id, "imu_link");
        let RecordData::Imu(i) = r[0].data else {
            panic!()
        };
        assert_eq!(i.orientation_covariance[(0, 0)], -1.0);
        assert_eq!(i.angular_velocity.z, 0.3);
        let bad = text.replace("0.2,0.3", "x,0.3");
        match read_csv("imu.csv", &bad) {
            Err(Error::Csv { line, reason, .. }) => {
                assert_eq!(line, 2);
                assert!(reason.contains("`wy`"));
            }
            other => panic!("{other:?}"),
        }
        assert!(read_csv("x.csv", "stamp,px\n").is_err());
    }
}
