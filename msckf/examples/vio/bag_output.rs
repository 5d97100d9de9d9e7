//! The runner's ROS 2 bag output (rosbag2 MCAP), frames as REP-105 names them: the filter's
//! world frame is `odom` (gravity-aligned, z up, continuous, drifting), the body is the IMU.
//!
//! | topic | type | frame |
//! | --- | --- | --- |
//! | `/odometry/vio` | `nav_msgs/Odometry` | `odom` → child body; pose and twist covariance from the filter |
//! | `/tf` | `tf2_msgs/TFMessage` | `odom` → body, one per estimate |
//! | `/tf_static` | `tf2_msgs/TFMessage` (latched QoS) | body → `cam0`, body → `cam1` (`T_BS` of the `sensor.yaml` files; camera optical frames: z forward, x right, y down) |
//! | `/imu` | `sensor_msgs/Imu` | body; every IMU sample the filter accepted, no orientation |
//! | `/cam0/image_raw`, `/cam1/image_raw` | `sensor_msgs/Image` `mono8` | `cam0`, `cam1` (only when asked) |
//!
//! Stamps are the input's (ns); an estimate is stamped with its frame's time.

use image::GrayImage;
use msckf::filter::{ImuNoise, state};
use msckf::{ImuSample, Msckf};
use nalgebra::{Isometry3, Matrix3, SMatrix, Vector3};
use ros2_bag::bag::{BagWriter, LATCHED_QOS};
use ros2_bag::msg::{
    Header, Image, Imu, Odometry, TfMessage, Time, TransformStamped, Vector3 as RosVector3,
};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// The odometry topic.
pub const ODOMETRY_TOPIC: &str = "/odometry/vio";
/// The IMU topic.
pub const IMU_TOPIC: &str = "/imu";
/// The transforms.
pub const TF_TOPIC: &str = "/tf";
/// The static transforms (latched).
pub const TF_STATIC_TOPIC: &str = "/tf_static";
/// The cameras' image topics.
pub const IMAGE_TOPICS: [&str; 2] = ["/cam0/image_raw", "/cam1/image_raw"];
/// The odometry's parent frame.
pub const ODOM_FRAME: &str = "odom";
/// The cameras' frames.
pub const CAMERA_FRAMES: [&str; 2] = ["cam0", "cam1"];

fn vector(v: &Vector3<f64>) -> RosVector3 {
    (*v).into()
}

fn transform(ns: i64, parent: &str, child: &str, t: &Isometry3<f64>) -> TransformStamped {
    // Stamped to the nanosecond of the input (ros2_bag::na::transform takes seconds).
    let mut m = ros2_bag::na::transform(0.0, parent, child, t);
    m.header.stamp = Time::from_nanos(ns);
    m
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The filter's estimate as `nav_msgs/Odometry` at `ns`: pose of the body in `odom` with the
/// covariance of (position, world-frame rotation error); twist in the body frame (velocity
/// `R_wbᵀ v`, angular velocity `gyro − b_g`) with its covariance propagated from the filter's
/// (velocity, rotation, gyro bias) block plus the gyro's white noise over one IMU period
/// (`imu_period` s; 0 leaves it out).
pub fn odometry_message(
    ns: i64,
    body_frame: &str,
    filter: &Msckf,
    gyro: &Vector3<f64>,
    imu_period: f64,
) -> Odometry {
    let pose = filter.pose();
    let p = filter.imu_covariance();
    let r_t = pose.rotation.to_rotation_matrix().matrix().transpose();
    let v_w = filter.velocity();
    // Pose: (x, y, z, rot x, rot y, rot z) ← error-state indices.
    let idx = [
        state::POS,
        state::POS + 1,
        state::POS + 2,
        state::THETA,
        state::THETA + 1,
        state::THETA + 2,
    ];
    let mut pose_cov = [0.0; 36];
    for (i, &a) in idx.iter().enumerate() {
        for (j, &b) in idx.iter().enumerate() {
            pose_cov[6 * i + j] = 0.5 * (p[(a, b)] + p[(b, a)]);
        }
    }
    // Twist Jacobian: δv_b = Rᵀ δv + Rᵀ [v]× δθ, δω = −δb_g.
    let mut jac = SMatrix::<f64, 6, 15>::zeros();
    jac.fixed_view_mut::<3, 3>(0, state::VEL).copy_from(&r_t);
    jac.fixed_view_mut::<3, 3>(0, state::THETA)
        .copy_from(&(r_t * skew(&v_w)));
    jac.fixed_view_mut::<3, 3>(3, state::BG)
        .copy_from(&(-Matrix3::identity()));
    let mut twist = jac * p * jac.transpose();
    if imu_period > 0.0 {
        let var = filter.config().noise.gyro_noise_density.powi(2) / imu_period;
        for k in 3..6 {
            twist[(k, k)] += var;
        }
    }
    let mut twist_cov = [0.0; 36];
    for i in 0..6 {
        for j in 0..6 {
            // Symmetric by construction; average away round-off.
            twist_cov[6 * i + j] = 0.5 * (twist[(i, j)] + twist[(j, i)]);
        }
    }
    let mut m = Odometry {
        header: Header {
            stamp: Time::from_nanos(ns),
            frame_id: ODOM_FRAME.into(),
        },
        child_frame_id: body_frame.into(),
        ..Odometry::default()
    };
    m.pose.pose = pose.into();
    m.pose.covariance = pose_cov;
    m.twist.twist.linear = vector(&(r_t * v_w));
    m.twist.twist.angular = vector(&(gyro - filter.gyro_bias()));
    m.twist.covariance = twist_cov;
    m
}

/// Writes the run as a ROS 2 bag.
pub struct BagOutput {
    writer: BagWriter<BufWriter<File>>,
    body_frame: String,
    /// `T_BS` of cam0 and cam1.
    cameras: [Isometry3<f64>; 2],
    images: bool,
    static_written: bool,
    last_imu: Option<f64>,
    /// The latest IMU sampling period, s.
    imu_period: f64,
    /// Counts per topic: odometry, imu, images.
    pub counts: [usize; 3],
}

impl BagOutput {
    /// Creates the bag at `path`; `cameras` are cam0's and cam1's `T_BS`; `images`: also
    /// write the camera images.
    pub fn create(
        path: &Path,
        body_frame: &str,
        cameras: [Isometry3<f64>; 2],
        images: bool,
    ) -> Result<Self, String> {
        let mut writer = BagWriter::create(path).map_err(|e| e.to_string())?;
        writer
            .declare::<TfMessage>(TF_STATIC_TOPIC, Some(LATCHED_QOS))
            .map_err(|e| e.to_string())?;
        Ok(Self {
            writer,
            body_frame: body_frame.into(),
            cameras,
            images,
            static_written: false,
            last_imu: None,
            imu_period: 0.0,
            counts: [0; 3],
        })
    }

    /// `/tf_static`, once, stamped with the first time written.
    fn ensure_static(&mut self, ns: i64) -> Result<(), String> {
        if self.static_written {
            return Ok(());
        }
        self.static_written = true;
        let transforms = self
            .cameras
            .iter()
            .zip(CAMERA_FRAMES)
            .map(|(t, child)| transform(ns, &self.body_frame, child, t))
            .collect();
        self.writer
            .write(TF_STATIC_TOPIC, ns as f64 * 1e-9, &TfMessage { transforms })
            .map_err(|e| e.to_string())
    }

    /// One accepted IMU sample on `/imu`, its covariances the filter's noise densities over the
    /// sampling period (unknown, all 0, for the first sample).
    pub fn imu(&mut self, ns: i64, s: &ImuSample, noise: &ImuNoise) -> Result<(), String> {
        self.ensure_static(ns)?;
        let dt = self.last_imu.map_or(0.0, |t| s.stamp - t);
        self.last_imu = Some(s.stamp);
        let mut m = Imu {
            header: Header {
                stamp: Time::from_nanos(ns),
                frame_id: self.body_frame.clone(),
            },
            angular_velocity: vector(&s.angular_velocity),
            linear_acceleration: vector(&s.linear_acceleration),
            ..Imu::default()
        };
        m.orientation_covariance[0] = -1.0;
        if dt > 0.0 && dt.is_finite() {
            self.imu_period = dt;
            let (g, a) = (
                noise.gyro_noise_density.powi(2) / dt,
                noise.accel_noise_density.powi(2) / dt,
            );
            for k in [0, 4, 8] {
                m.angular_velocity_covariance[k] = g;
                m.linear_acceleration_covariance[k] = a;
            }
        }
        self.counts[1] += 1;
        self.writer
            .write(IMU_TOPIC, s.stamp, &m)
            .map_err(|e| e.to_string())
    }

    /// A stereo frame's images (when asked for) as `mono8`.
    pub fn images(&mut self, ns: i64, left: &GrayImage, right: &GrayImage) -> Result<(), String> {
        if !self.images {
            return Ok(());
        }
        self.ensure_static(ns)?;
        for ((topic, frame), img) in IMAGE_TOPICS.iter().zip(CAMERA_FRAMES).zip([left, right]) {
            let m = Image {
                header: Header {
                    stamp: Time::from_nanos(ns),
                    frame_id: frame.into(),
                },
                height: img.height(),
                width: img.width(),
                encoding: "mono8".into(),
                is_bigendian: 0,
                step: img.width(),
                data: img.as_raw().clone(),
            };
            self.writer
                .write(topic, ns as f64 * 1e-9, &m)
                .map_err(|e| e.to_string())?;
        }
        self.counts[2] += 1;
        Ok(())
    }

    /// The estimate after the frame at `ns`: `/odometry/vio` and `/tf`.
    pub fn estimate(&mut self, ns: i64, filter: &Msckf, gyro: &Vector3<f64>) -> Result<(), String> {
        self.ensure_static(ns)?;
        let t = ns as f64 * 1e-9;
        let odom = odometry_message(ns, &self.body_frame, filter, gyro, self.imu_period);
        self.writer
            .write(ODOMETRY_TOPIC, t, &odom)
            .map_err(|e| e.to_string())?;
        let tf = TfMessage {
            transforms: vec![transform(ns, ODOM_FRAME, &self.body_frame, &filter.pose())],
        };
        self.writer
            .write(TF_TOPIC, t, &tf)
            .map_err(|e| e.to_string())?;
        self.counts[0] += 1;
        Ok(())
    }

    /// Writes the index and closes the file.
    pub fn finish(self) -> Result<(), String> {
        self.writer.finish().map_err(|e| e.to_string())
    }
}
