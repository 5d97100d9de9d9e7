//! ROS 2 bags for the replay: wheel encoders read from `sensor_msgs/JointState` (as ros2_control's
//! joint_state_broadcaster publishes them) and the odometry written as `nav_msgs/Odometry` and
//! `/tf`.
//!
//! A joint position (rad) becomes a count as `round(position · ticks_per_rev · gear_ratio /
//! 2π)`, taken modulo 2^counter_bits as a counter of that width would report it; the time of a
//! message is its header stamp (s).

use std::f64::consts::TAU;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use ros2_bag::bag::{BagWriter, read_bag};
use ros2_bag::msg::{
    Header, JointState, Message, Odometry, Quaternion, TfMessage, Time, TransformStamped, Vector3,
};
use wheel_odom::{Odometer, TickSample};

/// The odometry topic written.
pub const ODOMETRY_TOPIC: &str = "/odometry/wheel";
/// The transforms topic written.
pub const TF_TOPIC: &str = "/tf";
/// The odometry's parent frame (REP-105).
pub const ODOM_FRAME: &str = "odom";

/// A message's stamp in seconds: exactly the nearest `f64` to `sec.nanosec` when the stamp is
/// within 2⁵³ ns of 0 (104 days), so a CSV time with up to 9 decimals and its stamp give the
/// same number.
pub fn stamp_seconds(t: Time) -> f64 {
    let ns = t.as_nanos();
    if ns.unsigned_abs() <= 1 << 53 {
        ns as f64 / 1e9
    } else {
        f64::from(t.sec) + f64::from(t.nanosec) / 1e9
    }
}

/// How joint positions become counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conversion {
    /// Encoder counts per wheel radian: `ticks_per_rev · gear_ratio / 2π`.
    pub counts_per_radian: f64,
    /// Counter width, bits.
    pub counter_bits: u32,
}

impl Conversion {
    /// For `ticks_per_rev` counts per encoder revolution, `gear_ratio` encoder revolutions per
    /// wheel revolution and a counter of `counter_bits`.
    pub fn new(ticks_per_rev: f64, gear_ratio: f64, counter_bits: u32) -> Self {
        Self {
            counts_per_radian: ticks_per_rev * gear_ratio / TAU,
            counter_bits,
        }
    }

    /// The count of a wheel at `position` rad.
    pub fn count(&self, joint: &str, position: f64) -> Result<i64, String> {
        let c = (position * self.counts_per_radian).round();
        // i64's range, with margin for the conversion.
        if !(c.is_finite() && c.abs() < 9.0e18) {
            return Err(format!(
                "joint `{joint}` position {position} rad is not a finite count"
            ));
        }
        let c = c as i64;
        Ok(if self.counter_bits < 64 {
            c.rem_euclid(1i64 << self.counter_bits)
        } else {
            c
        })
    }
}

/// The wheel joints' samples of a bag.
pub struct JointRows {
    /// `(message number from 1, sample or why the message is bad)`, in file order.
    pub rows: Vec<(usize, Result<TickSample, String>)>,
    /// Each message's stamp, by message number − 1.
    pub stamps: Vec<Time>,
    /// Where and why the file is damaged (the messages before it are in `rows`).
    pub damage: Option<String>,
}

/// Reads `topic` (`sensor_msgs/JointState`) of the bag at `path`, picking the joints named
/// `left` and `right`.
///
/// # Errors
/// A file that cannot be read, a missing topic (the bag's topics are listed), a topic of
/// another type. Bad messages are rows with an `Err`, for the replay's bad-row policy.
pub fn joint_rows(
    path: &Path,
    topic: &str,
    left: &str,
    right: &str,
    conversion: Conversion,
) -> Result<JointRows, String> {
    let bag = read_bag(path).map_err(|e| e.to_string())?;
    let k = bag.check::<JointState>(topic).map_err(|e| e.to_string())?;
    let mut rows = Vec::new();
    let mut stamps = Vec::new();
    for (i, m) in bag.messages.iter().filter(|m| m.topic == k).enumerate() {
        let number = i + 1;
        let (stamp, row) = match JointState::from_cdr(&m.data) {
            Err(e) => (
                Time::default(),
                Err(format!("not a readable {}: {e}", JointState::TYPE)),
            ),
            Ok(js) => (js.header.stamp, sample(&js, left, right, conversion)),
        };
        stamps.push(stamp);
        rows.push((number, row));
    }
    let damage = bag.damage.map(|d| {
        format!(
            "{d}; the {} `{topic}` messages before the damage were read",
            rows.len()
        )
    });
    Ok(JointRows {
        rows,
        stamps,
        damage,
    })
}

/// The wheels' sample of one message.
fn sample(
    js: &JointState,
    left: &str,
    right: &str,
    conversion: Conversion,
) -> Result<TickSample, String> {
    let position = |joint: &str| {
        let Some(j) = js.name.iter().position(|n| n == joint) else {
            return Err(format!(
                "no joint `{joint}` (joints: {})",
                js.name.join(", ")
            ));
        };
        let p = js.position.get(j).copied().ok_or_else(|| {
            format!(
                "joint `{joint}` has no position ({} positions for {} joints)",
                js.position.len(),
                js.name.len()
            )
        })?;
        conversion.count(joint, p)
    };
    Ok(TickSample::new(
        stamp_seconds(js.header.stamp),
        position(left)?,
        position(right)?,
    ))
}

/// Writes the odometry as a ROS 2 bag: `/odometry/wheel` (`nav_msgs/Odometry`, `odom` →
/// `base_frame`, the odometer's 6×6 pose and twist covariances) and `/tf` (`odom` →
/// `base_frame`), one of each per accepted sample.
pub struct OdometryBag {
    writer: BagWriter<BufWriter<File>>,
    base_frame: String,
    /// Messages written on each topic.
    pub written: usize,
}

impl OdometryBag {
    /// Creates the bag at `path`.
    pub fn create(path: &Path, base_frame: &str) -> Result<Self, String> {
        Ok(Self {
            writer: BagWriter::create(path).map_err(|e| e.to_string())?,
            base_frame: base_frame.into(),
            written: 0,
        })
    }

    /// The odometer's state, stamped `stamp`.
    pub fn write(&mut self, stamp: Time, odom: &Odometer) -> Result<(), String> {
        let o = odom_message(stamp, &self.base_frame, odom);
        let t = stamp.as_secs_f64();
        self.writer
            .write(ODOMETRY_TOPIC, t, &o)
            .map_err(|e| e.to_string())?;
        let tf = TfMessage {
            transforms: vec![TransformStamped {
                header: o.header.clone(),
                child_frame_id: o.child_frame_id.clone(),
                translation: o.pose.pose.position,
                rotation: o.pose.pose.orientation,
            }],
        };
        self.writer
            .write(TF_TOPIC, t, &tf)
            .map_err(|e| e.to_string())?;
        self.written += 1;
        Ok(())
    }

    /// Writes the index and closes the file.
    pub fn finish(self) -> Result<(), String> {
        self.writer.finish().map_err(|e| e.to_string())
    }
}

/// The odometer's pose and twist as `nav_msgs/Odometry` ([`Odometer::odometry`]: z, roll,
/// pitch and the unobserved twist axes carry its large "unobserved" variance).
pub fn odom_message(stamp: Time, base_frame: &str, odom: &Odometer) -> Odometry {
    let o = odom.odometry();
    let row_major = ros2_bag::na::row_major::<6, 36>;
    let mut m = Odometry {
        header: Header {
            stamp,
            frame_id: ODOM_FRAME.into(),
        },
        child_frame_id: base_frame.into(),
        ..Odometry::default()
    };
    m.pose.pose.position = Vector3::new(o.pose[0], o.pose[1], o.pose[2]);
    m.pose.pose.orientation = Quaternion::from_yaw(o.pose[5]);
    m.pose.covariance = row_major(&o.pose_covariance);
    m.twist.twist.linear = Vector3::new(o.twist[0], o.twist[1], o.twist[2]);
    m.twist.twist.angular = Vector3::new(o.twist[3], o.twist[4], o.twist[5]);
    m.twist.covariance = row_major(&o.twist_covariance);
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Policy, csv_rows, replay, sample, write_header};
    use wheel_odom::{Geometry, OdometerConfig};

    const LEFT: &str = "left_wheel_joint";
    const RIGHT: &str = "right_wheel_joint";

    fn conversion() -> Conversion {
        let g = Geometry::<f64>::paper_vehicle();
        Conversion::new(g.ticks_per_rev(), g.gear_ratio(), 32)
    }

    fn temp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("replay-bag-{}-{name}", std::process::id()))
    }

    /// The built-in drive as CSV text (times to the millisecond) with two bad rows — a missing
    /// count at row 100 and a time that went backwards at row 200 — and the same drive as a
    /// bag of joint states (the wheels among other joints, in another order), the bad rows as
    /// a message without the left wheel and a message with the old stamp.
    fn drive(bag_path: &Path) -> String {
        let g = Geometry::<f64>::paper_vehicle();
        let ticks = sample::ticks(
            g.track_width(),
            (g.left_metres_per_tick(), g.right_metres_per_tick()),
        );
        let rad_per_count = 1.0 / conversion().counts_per_radian;
        let mut csv = String::from("t,left,right\n");
        let mut bag = BagWriter::create(bag_path).unwrap();
        for (k, &(t, l, r)) in ticks.iter().enumerate() {
            let time = if k == 200 { ticks[150].0 } else { t };
            let text = format!("{time:.3}");
            let t: f64 = text.parse().unwrap();
            let mut js = JointState {
                header: Header::new(t, ""),
                name: vec![RIGHT.into(), "caster_joint".into(), LEFT.into()],
                position: vec![r as f64 * rad_per_count, 0.25, l as f64 * rad_per_count],
                ..JointState::default()
            };
            if k == 100 {
                csv.push_str(&format!("{text},,{r}\n"));
                js.name.truncate(2);
                js.position.truncate(2);
            } else {
                csv.push_str(&format!("{text},{l},{r}\n"));
            }
            bag.write("/joint_states", t, &js).unwrap();
        }
        bag.finish().unwrap();
        csv
    }

    fn policy() -> Policy {
        Policy {
            strict: false,
            resync_after: 0,
        }
    }

    /// Output and error text of a replay of `rows`.
    fn run(
        rows: impl Iterator<Item = (usize, Result<TickSample, String>)>,
        unit: &str,
        accepted: &mut dyn FnMut(usize, &Odometer) -> std::io::Result<()>,
    ) -> (String, String) {
        let mut odom: Odometer = Odometer::new(OdometerConfig::default()).unwrap();
        let (mut out, mut err) = (Vec::new(), Vec::new());
        write_header(&mut out).unwrap();
        replay(
            &mut odom,
            rows,
            policy(),
            unit,
            &mut out,
            &mut err,
            accepted,
        )
        .unwrap()
        .unwrap();
        (
            String::from_utf8(out).unwrap(),
            String::from_utf8(err).unwrap(),
        )
    }

    fn run_csv(csv: &str) -> (String, String) {
        run(csv_rows(csv.as_bytes()).unwrap(), "line ", &mut |_, _| {
            Ok(())
        })
    }

    #[test]
    fn a_bag_of_joint_states_replays_as_its_csv() {
        let path = temp("drive.mcap");
        let csv = drive(&path);
        let (csv_out, csv_err) = run_csv(&csv);
        let joints = joint_rows(&path, "/joint_states", LEFT, RIGHT, conversion()).unwrap();
        assert!(joints.damage.is_none());
        let (bag_out, bag_err) = run(joints.rows.into_iter(), "message ", &mut |_, _| Ok(()));
        assert_eq!(bag_out, csv_out);
        assert!(csv_out.lines().count() > 10_000);
        // The same rows refused for the same reasons; lines count the CSV header.
        let (c, b): (Vec<&str>, Vec<&str>) = (csv_err.lines().collect(), bag_err.lines().collect());
        assert_eq!((c.len(), b.len()), (2, 2), "{csv_err}\n{bag_err}");
        assert!(c[0].starts_with("warning: line 102: left = ``"), "{}", c[0]);
        assert_eq!(
            b[0],
            "warning: message 101: no joint `left_wheel_joint` (joints: right_wheel_joint, caster_joint); row skipped"
        );
        assert_eq!(
            c[1].strip_prefix("warning: line 202"),
            b[1].strip_prefix("warning: message 201")
        );
        assert!(b[1].contains("time went backwards"), "{}", b[1]);
        std::fs::remove_file(&path).ok();
    }

    #[test]
    fn joint_positions_become_whole_counts() {
        let c = Conversion::new(100.0, 2.5, 32);
        // A wheel turn is ticks_per_rev · gear_ratio counts.
        assert_eq!(c.count(LEFT, TAU), Ok(250));
        assert_eq!(c.count(LEFT, 3.0 * TAU), Ok(750));
        // Rounded to the nearest count.
        let per_count = TAU / 250.0;
        assert_eq!(c.count(LEFT, 0.4 * per_count), Ok(0));
        assert_eq!(c.count(LEFT, 0.6 * per_count), Ok(1));
        assert_eq!(c.count(LEFT, 10.49 * per_count), Ok(10));
        // Negative positions as an unsigned 32-bit counter reports them.
        assert_eq!(c.count(LEFT, -per_count), Ok((1i64 << 32) - 1));
        assert_eq!(
            Conversion::new(100.0, 2.5, 64).count(LEFT, -per_count),
            Ok(-1)
        );
        // Not finite, or beyond any counter.
        for bad in [f64::NAN, f64::INFINITY, 1e30] {
            let e = c.count(RIGHT, bad).unwrap_err();
            assert!(e.starts_with("joint `right_wheel_joint` position"), "{e}");
        }
        // Stamps: the f64 a CSV time of the same digits parses to.
        for text in ["0.005", "12.345", "3599.999999999", "86399.123456789"] {
            let t: f64 = text.parse().unwrap();
            assert_eq!(stamp_seconds(Time::from_secs_f64(t)), t, "{text}");
        }
    }

    #[test]
    fn a_truncated_bag_replays_up_to_the_damage() {
        let path = temp("full.mcap");
        drive(&path);
        let bytes = std::fs::read(&path).unwrap();
        let cut = temp("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let full = joint_rows(&path, "/joint_states", LEFT, RIGHT, conversion()).unwrap();
        let part = joint_rows(&cut, "/joint_states", LEFT, RIGHT, conversion()).unwrap();
        let n = part.rows.len();
        assert!(n > 0 && n < full.rows.len(), "{n} of {}", full.rows.len());
        let damage = part.damage.unwrap();
        assert!(
            damage.contains("cut.mcap")
                && damage.contains("broken after")
                && damage.contains(&format!("the {n} `/joint_states` messages before")),
            "{damage}"
        );
        let (full_out, _) = run(full.rows.into_iter(), "message ", &mut |_, _| Ok(()));
        let (part_out, _) = run(part.rows.into_iter(), "message ", &mut |_, _| Ok(()));
        assert!(full_out.starts_with(&part_out));
        std::fs::remove_file(&path).ok();
        std::fs::remove_file(&cut).ok();
    }

    #[test]
    fn a_topic_of_another_type_or_a_missing_topic_is_named() {
        let path = temp("types.mcap");
        let mut bag = BagWriter::create(&path).unwrap();
        bag.write("/odom", 0.0, &Odometry::default()).unwrap();
        bag.finish().unwrap();
        let e = joint_rows(&path, "/odom", LEFT, RIGHT, conversion())
            .err()
            .unwrap();
        assert!(
            e.contains("/odom")
                && e.contains("nav_msgs/msg/Odometry")
                && e.contains(JointState::TYPE),
            "{e}"
        );
        let e = joint_rows(&path, "/joint_states", LEFT, RIGHT, conversion())
            .err()
            .unwrap();
        assert!(
            e.contains("/joint_states") && e.contains("/odom (nav_msgs/msg/Odometry)"),
            "{e}"
        );
        std::fs::remove_file(&path).ok();
    }

    #[test]
    fn the_odometry_bag_holds_the_csv_rows() {
        let input = temp("in.mcap");
        drive(&input);
        let output = temp("odom.mcap");
        let joints = joint_rows(&input, "/joint_states", LEFT, RIGHT, conversion()).unwrap();
        let stamps = joints.stamps.clone();
        let mut writer = OdometryBag::create(&output, "base_link").unwrap();
        let (out, _) = run(joints.rows.into_iter(), "message ", &mut |n, odom| {
            writer
                .write(stamps[n - 1], odom)
                .map_err(std::io::Error::other)
        });
        writer.finish().unwrap();
        let bag = read_bag(&output).unwrap();
        let odom: Vec<(f64, Odometry)> = bag.decode(ODOMETRY_TOPIC).unwrap();
        let tf: Vec<(f64, TfMessage)> = bag.decode(TF_TOPIC).unwrap();
        let rows: Vec<Vec<f64>> = out
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect();
        assert_eq!(odom.len(), rows.len());
        assert_eq!(tf.len(), rows.len());
        for (((_, o), (_, t)), row) in odom.iter().zip(&tf).zip(&rows) {
            assert_eq!(stamp_seconds(o.header.stamp), row[0]);
            assert_eq!(
                (o.header.frame_id.as_str(), o.child_frame_id.as_str()),
                ("odom", "base_link")
            );
            let p = &o.pose.pose;
            assert_eq!([p.position.x, p.position.y], [row[1], row[2]]);
            assert!((wheel_odom::wrap_angle(p.orientation.yaw() - row[3])).abs() < 1e-12);
            assert_eq!(
                [o.twist.twist.linear.x, o.twist.twist.angular.z],
                [row[4], row[5]]
            );
            let c = &o.pose.covariance;
            assert_eq!(
                [c[0], c[1], c[5], c[7], c[11], c[35]],
                [row[6], row[7], row[8], row[9], row[10], row[11]]
            );
            let t = &t.transforms[0];
            assert_eq!(
                (t.header.frame_id.as_str(), t.child_frame_id.as_str()),
                ("odom", "base_link")
            );
            assert_eq!(t.header.stamp, o.header.stamp);
            assert_eq!(t.translation, p.position);
            assert_eq!(t.rotation, p.orientation);
        }
        std::fs::remove_file(&input).ok();
        std::fs::remove_file(&output).ok();
    }
}
