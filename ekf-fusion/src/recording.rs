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

/// What to do with a row that cannot be read (a missing field, a value that is not a number).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum BadRows {
    /// The first bad row is an error ([`Error::Csv`] with its line and reason).
    #[default]
    Stop,
    /// Bad rows are skipped and listed in [`CsvRead::skipped`].
    Skip,
}

/// A row that was skipped under [`BadRows::Skip`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BadRow {
    /// The file's name, as given.
    pub file: String,
    /// 1-based line.
    pub line: usize,
    /// Why it was skipped: the column and the value.
    pub reason: String,
}

impl std::fmt::Display for BadRow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}: {}", self.file, self.line, self.reason)
    }
}

/// The rows of a recording that could be read, and those that were skipped.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CsvRead {
    /// The records, in file order.
    pub records: Vec<Record>,
    /// The rows skipped under [`BadRows::Skip`] (always empty under [`BadRows::Stop`]).
    pub skipped: Vec<BadRow>,
}

/// Reads a recording (odometry or IMU, told apart by the header). `name` is used in errors.
/// The first bad row is an error; [`read_csv_with`] can skip bad rows instead.
///
/// # Errors
/// [`Error::Csv`] with the line and the column that is missing or not a number.
pub fn read_csv(name: &str, text: &str) -> Result<Vec<Record>> {
    read_csv_with(name, text, BadRows::Stop).map(|r| r.records)
}

/// Reads a recording with a policy for rows that cannot be read. The header must be whole
/// under either policy: a missing column is an error.
///
/// # Errors
/// [`Error::Csv`] for an empty file, a missing column, or (under [`BadRows::Stop`]) the first
/// bad row, with its line and reason.
pub fn read_csv_with(name: &str, text: &str, policy: BadRows) -> Result<CsvRead> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(true)
        .from_reader(text.as_bytes());
    let header = reader
        .headers()
        .map_err(|e| csv_err(name, 1, e.to_string()))?
        .clone();
    if header.iter().all(str::is_empty) {
        return Err(csv_err(name, 1, "empty file"));
    }
    let header_line = 1 + text
        .bytes()
        .take_while(|b| b.is_ascii_whitespace())
        .filter(|&b| b == b'\n')
        .count();
    let find = |c: &str| header.iter().position(|h| h == c);
    let is_imu = find("ax").is_some() && find("px").is_none();
    let wanted: &[&str] = if is_imu { IMU } else { ODOM };
    let column = |c: &str| {
        find(c).ok_or_else(|| csv_err(name, header_line, format!("missing column `{c}`")))
    };
    let idx = wanted
        .iter()
        .map(|c| column(c))
        .collect::<Result<Vec<_>>>()?;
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
    let var_idx = var_names
        .iter()
        .map(|c| column(c))
        .collect::<Result<Vec<_>>>()?;
    let frame_col = find("frame_id");
    let child_col = find("child_frame_id");
    let mut out = CsvRead::default();
    let mut row = csv::StringRecord::new();
    // Lines are counted from byte offsets: the csv crate's own line count skips blank lines.
    let mut lines = LineCounter::new(text);
    loop {
        let at = reader.position().byte();
        let parsed = match reader.read_record(&mut row) {
            Ok(false) => break,
            Ok(true) => {
                let line_no = lines.line_at(row.position().map_or(at, csv::Position::byte));
                parse_row(&row, &idx, wanted, &var_idx, &var_names, is_imu)
                    .map(|data| Record {
                        stamp: data.0,
                        line: line_no,
                        frame_id: text_field(&row, frame_col).unwrap_or_default(),
                        child_frame_id: text_field(&row, child_col),
                        data: data.1,
                    })
                    .map_err(|reason| (line_no, reason))
            }
            // Invalid UTF-8 or an I/O error of the reader: the row is bad.
            Err(e) => Err((
                lines.line_at(e.position().map_or(at, csv::Position::byte)),
                e.to_string(),
            )),
        };
        match parsed {
            Ok(r) => out.records.push(r),
            Err((line, reason)) => match policy {
                BadRows::Stop => return Err(csv_err(name, line, reason)),
                BadRows::Skip => out.skipped.push(BadRow {
                    file: name.into(),
                    line,
                    reason,
                }),
            },
        }
    }
    Ok(out)
}

/// 1-based line numbers of records' byte offsets, for offsets that only grow.
struct LineCounter<'a> {
    text: &'a [u8],
    offset: usize,
    line: usize,
}

impl<'a> LineCounter<'a> {
    fn new(text: &'a str) -> Self {
        Self {
            text: text.as_bytes(),
            offset: 0,
            line: 1,
        }
    }

    fn line_at(&mut self, byte: u64) -> usize {
        let mut to = usize::try_from(byte)
            .unwrap_or(usize::MAX)
            .min(self.text.len());
        // A record's position is where the reader started looking: skipped blank lines come first.
        while to < self.text.len() && matches!(self.text[to], b'\n' | b'\r') {
            to += 1;
        }
        if to > self.offset {
            self.line += self.text[self.offset..to]
                .iter()
                .filter(|&&b| b == b'\n')
                .count();
            self.offset = to;
        }
        self.line
    }
}

fn text_field(row: &csv::StringRecord, col: Option<usize>) -> Option<String> {
    col.and_then(|c| row.get(c)).map(str::to_string)
}

/// One data row: its stamp and data, or why it cannot be read.
fn parse_row(
    row: &csv::StringRecord,
    idx: &[usize],
    wanted: &[&str],
    var_idx: &[usize],
    var_names: &[String],
    is_imu: bool,
) -> std::result::Result<(f64, RecordData), String> {
    let num = |col: usize, label: &str| -> std::result::Result<f64, String> {
        let s = row
            .get(col)
            .ok_or_else(|| format!("missing field `{label}`"))?;
        s.parse::<f64>()
            .map_err(|_| format!("`{label}` = `{s}` is not a number"))
    };
    let v: Vec<f64> = idx
        .iter()
        .zip(wanted)
        .map(|(&c, l)| num(c, l))
        .collect::<std::result::Result<_, _>>()?;
    let var: Vec<f64> = var_idx
        .iter()
        .zip(var_names)
        .map(|(&c, l)| num(c, l))
        .collect::<std::result::Result<_, _>>()?;
    let data = if is_imu {
        let d3 = |k: usize| Matrix3::from_diagonal(&Vector3::new(var[k], var[k + 1], var[k + 2]));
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
    Ok((v[0], data))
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

    #[test]
    fn skipping_keeps_the_good_rows_and_names_each_bad_one() {
        let header = "stamp,frame_id,qx,qy,qz,qw,wx,wy,wz,ax,ay,az,q_var0,q_var1,q_var2,w_var0,w_var1,w_var2,a_var0,a_var1,a_var2";
        let good = |t: f64| format!("{t},imu_link,0,0,0,1,0.1,0.2,0.3,0,0,9.8,-1,0,0,1,1,1,2,2,2");
        // Line 3 has a word for a number, line 5 is cut short, line 6 is blank (skipped silently),
        // and the quoted frame name of line 7 holds a comma.
        let text = format!(
            "{header}\n{}\n{}\n{}\n1.3,imu_link,0,0\n\n{}\n",
            good(1.0),
            good(1.1).replace("0.2,0.3", "oops,0.3"),
            good(1.2),
            good(1.4).replace("imu_link", "\"imu,link\""),
        );
        let r = read_csv_with("imu.csv", &text, BadRows::Skip).unwrap();
        let stamps: Vec<f64> = r.records.iter().map(|r| r.stamp).collect();
        assert_eq!(stamps, [1.0, 1.2, 1.4]);
        assert_eq!(
            r.records.iter().map(|r| r.line).collect::<Vec<_>>(),
            [2, 4, 7]
        );
        assert_eq!(r.records[2].frame_id, "imu,link");
        let bad: Vec<(usize, &str)> = r
            .skipped
            .iter()
            .map(|b| (b.line, b.reason.as_str()))
            .collect();
        assert_eq!(bad.len(), 2, "{bad:?}");
        assert_eq!(bad[0].0, 3);
        assert!(bad[0].1.contains("`wy` = `oops`"), "{bad:?}");
        assert_eq!(bad[1].0, 5);
        assert!(bad[1].1.contains("missing field"), "{bad:?}");
        assert_eq!(r.skipped[0].to_string(), format!("imu.csv:3: {}", bad[0].1));
        // Stop: the same file fails at line 3.
        match read_csv("imu.csv", &text) {
            Err(Error::Csv { line, .. }) => assert_eq!(line, 3),
            other => panic!("{other:?}"),
        }
    }
}
