//! ROS 2 bags for the replay tool: the sensors of a robot_localization YAML fed from the topics
//! it binds them to, and the filter's output written as a bag.

use ekf_fusion::recording::{Record, RecordData, Stream};
use ekf_fusion::sensor::{ImuData, PoseData, TwistData};
use ekf_fusion::{Estimate, EstimatorConfig, Health, SensorKind, StaticTransform};
use nalgebra::{Isometry3, Matrix3, Matrix6, Quaternion, Translation3, UnitQuaternion, Vector3};
use ros2_bag::bag::{Bag, BagWriter, LATCHED_QOS};
use ros2_bag::msg::{self, Header};
use ros2_bag::na::{from_row_major, row_major, transform};
use std::fs::File;
use std::io::BufWriter;

fn m6(c: &[f64; 36]) -> Matrix6<f64> {
    from_row_major(c)
}

fn m3(c: &[f64; 9]) -> Matrix3<f64> {
    from_row_major(c)
}

fn q(q: &msg::Quaternion) -> Quaternion<f64> {
    (*q).into()
}

fn v(v: &msg::Vector3) -> Vector3<f64> {
    (*v).into()
}

fn pose_data(p: &msg::PoseWithCovariance) -> PoseData {
    PoseData {
        position: v(&p.pose.position),
        orientation: q(&p.pose.orientation),
        covariance: m6(&p.covariance),
    }
}

fn twist_data(t: &msg::TwistWithCovariance) -> TwistData {
    TwistData {
        linear: v(&t.twist.linear),
        angular: v(&t.twist.angular),
        covariance: m6(&t.covariance),
    }
}

fn record(
    header: &Header,
    child: Option<String>,
    data: RecordData,
    index: usize,
    world: &str,
) -> Record {
    Record {
        stamp: header.stamp.as_secs_f64(),
        // The message's index in its topic, 1-based: what a refusal names.
        line: index + 1,
        frame_id: if header.frame_id.is_empty() {
            world.to_string()
        } else {
            header.frame_id.clone()
        },
        child_frame_id: child,
        data,
    }
}

/// One stream per sensor the YAML binds to a topic of the bag, stamped by the messages'
/// headers (as robot_localization does), and the static transforms of `/tf_static`. A sensor
/// whose topic is not in the bag is left out with a warning on stderr (robot_localization would
/// wait for it).
///
/// # Errors
/// A bound topic of the wrong type for its sensor or with an undecodable message; no sensor's
/// topic in the bag.
pub fn read_streams(
    bag: &Bag,
    config: &EstimatorConfig,
    topics: &std::collections::BTreeMap<String, String>,
) -> Result<(Vec<Stream>, Vec<StaticTransform>), String> {
    let world = config.frames.world.as_str();
    let mut streams = Vec::new();
    for s in &config.sensors {
        let Some(topic) = topics.get(&s.name) else {
            eprintln!(
                "replay: warning: sensor `{}` has no topic in the YAML",
                s.name
            );
            continue;
        };
        if let Err(e) = bag.topic(topic) {
            eprintln!("replay: warning: sensor `{}` gets no data: {e}", s.name);
            continue;
        }
        let e = |e: ros2_bag::BagError| format!("sensor `{}`: {e}", s.name);
        let records: Vec<Record> = match s.kind {
            SensorKind::Odometry => bag
                .decode::<msg::Odometry>(topic)
                .map_err(e)?
                .into_iter()
                .enumerate()
                .map(|(i, (_, m))| {
                    record(
                        &m.header,
                        Some(m.child_frame_id.clone()),
                        RecordData::Odometry(pose_data(&m.pose), twist_data(&m.twist)),
                        i,
                        world,
                    )
                })
                .collect(),
            SensorKind::Pose => bag
                .decode::<msg::PoseWithCovarianceStamped>(topic)
                .map_err(e)?
                .into_iter()
                .enumerate()
                .map(|(i, (_, m))| {
                    let zero = TwistData {
                        linear: Vector3::zeros(),
                        angular: Vector3::zeros(),
                        covariance: Matrix6::zeros(),
                    };
                    record(
                        &m.header,
                        None,
                        RecordData::Odometry(pose_data(&m.pose), zero),
                        i,
                        world,
                    )
                })
                .collect(),
            SensorKind::Twist => bag
                .decode::<msg::TwistWithCovarianceStamped>(topic)
                .map_err(e)?
                .into_iter()
                .enumerate()
                .map(|(i, (_, m))| {
                    // The twist is in the header's frame: the sensor's frame.
                    let zero = PoseData {
                        position: Vector3::zeros(),
                        orientation: Quaternion::identity(),
                        covariance: Matrix6::zeros(),
                    };
                    let mut h = m.header.clone();
                    let child = std::mem::replace(&mut h.frame_id, world.to_string());
                    record(
                        &h,
                        Some(child),
                        RecordData::Odometry(zero, twist_data(&m.twist)),
                        i,
                        world,
                    )
                })
                .collect(),
            SensorKind::Imu => bag
                .decode::<msg::Imu>(topic)
                .map_err(e)?
                .into_iter()
                .enumerate()
                .map(|(i, (_, m))| {
                    let data = ImuData {
                        orientation: q(&m.orientation),
                        orientation_covariance: m3(&m.orientation_covariance),
                        angular_velocity: v(&m.angular_velocity),
                        angular_velocity_covariance: m3(&m.angular_velocity_covariance),
                        linear_acceleration: v(&m.linear_acceleration),
                        linear_acceleration_covariance: m3(&m.linear_acceleration_covariance),
                    };
                    record(&m.header, None, RecordData::Imu(data), i, world)
                })
                .collect(),
            SensorKind::Acceleration => {
                return Err(format!(
                    "sensor `{}`: acceleration sensors are not read from bags",
                    s.name
                ));
            }
        };
        streams.push(Stream {
            sensor: s.name.clone(),
            records,
        });
    }
    if streams.is_empty() {
        return Err(format!(
            "{}: none of the YAML's sensor topics is in the bag",
            bag.path
        ));
    }
    let mut transforms = Vec::new();
    if bag.topic("/tf_static").is_ok() {
        let tf = bag
            .decode::<msg::TfMessage>("/tf_static")
            .map_err(|e| e.to_string())?;
        for (_, m) in tf {
            for t in m.transforms {
                let rot = q(&t.rotation);
                if rot.coords.iter().any(|c| !c.is_finite()) || rot.norm() == 0.0 {
                    return Err(format!(
                        "/tf_static {} → {}: quaternion {:?} is not a rotation",
                        t.header.frame_id, t.child_frame_id, t.rotation
                    ));
                }
                transforms.push(StaticTransform {
                    parent: t.header.frame_id.clone(),
                    child: t.child_frame_id.clone(),
                    transform: Isometry3::from_parts(
                        Translation3::from(v(&t.translation)),
                        UnitQuaternion::from_quaternion(rot),
                    ),
                });
            }
        }
    }
    Ok((streams, transforms))
}

/// The filter's output as a bag: `/odometry/filtered` (nav_msgs/Odometry, pose in the world
/// frame, twist in base_link, covariances), `/tf` (world → base_link), `/tf_static` (the
/// configuration's static transforms) and `/diagnostics` (the filter's health, once per
/// second and on every change).
pub struct OutputBag {
    bag: BagWriter<BufWriter<File>>,
    world: String,
    base: String,
    last_health: Option<(Health, f64)>,
}

impl OutputBag {
    /// Creates the bag and writes `/tf_static`.
    pub fn create(path: &std::path::Path, config: &EstimatorConfig) -> Result<Self, String> {
        let mut bag = BagWriter::create(path).map_err(|e| e.to_string())?;
        bag.declare::<msg::TfMessage>("/tf_static", Some(LATCHED_QOS))
            .map_err(|e| e.to_string())?;
        let transforms = config
            .transforms
            .iter()
            .map(|t| transform(0.0, &t.parent, &t.child, &t.transform))
            .collect();
        bag.write("/tf_static", 0.0, &msg::TfMessage { transforms })
            .map_err(|e| e.to_string())?;
        Ok(Self {
            bag,
            world: config.frames.world.clone(),
            base: config.frames.base_link.clone(),
            last_health: None,
        })
    }

    /// One estimate.
    pub fn write(&mut self, e: &Estimate) -> Result<(), String> {
        let pose = e.pose();
        let mut odom = msg::Odometry {
            header: Header::new(e.stamp, &self.world),
            child_frame_id: self.base.clone(),
            ..Default::default()
        };
        odom.pose.pose = pose.into();
        odom.pose.covariance = row_major(&e.pose_covariance());
        odom.twist.twist.linear = e.linear_velocity().into();
        odom.twist.twist.angular = e.angular_velocity().into();
        odom.twist.covariance = row_major(&e.twist_covariance());
        let err = |e: ros2_bag::BagError| e.to_string();
        self.bag
            .write("/odometry/filtered", e.stamp, &odom)
            .map_err(err)?;
        let tf = msg::TfMessage {
            transforms: vec![transform(e.stamp, &self.world, &self.base, &pose)],
        };
        self.bag.write("/tf", e.stamp, &tf).map_err(err)?;
        let due = match self.last_health {
            None => true,
            Some((h, t)) => h != e.health || e.stamp - t >= 1.0,
        };
        if due {
            self.last_health = Some((e.health, e.stamp));
            let (level, word) = match e.health {
                Health::Healthy => (msg::Level::Ok, "healthy"),
                Health::Degraded => (msg::Level::Warn, "degraded"),
                _ => (msg::Level::Error, "diverged"),
            };
            let diag = msg::DiagnosticArray {
                header: Header::new(e.stamp, ""),
                status: vec![msg::DiagnosticStatus {
                    level,
                    name: "ekf_fusion".into(),
                    message: format!("filter {word}"),
                    hardware_id: String::new(),
                    values: vec![("health".into(), word.into())],
                }],
            };
            self.bag
                .write("/diagnostics", e.stamp, &diag)
                .map_err(err)?;
        }
        Ok(())
    }

    /// Writes the index and closes the file.
    pub fn finish(self) -> Result<(), String> {
        self.bag.finish().map_err(|e| e.to_string())
    }
}
