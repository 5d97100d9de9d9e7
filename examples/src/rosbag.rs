//! A run as a ROS 2 bag (`--bag out.mcap`): what Foxglove, PlotJuggler, rviz and `ros2 bag play`
//! need to show it, with REP-105 frames.
//!
//! | topic | type | frame → child | rate |
//! |---|---|---|---|
//! | `/odometry/filtered` | `nav_msgs/Odometry` | `odom` → `base_link` | 50 Hz (the EKF's `frequency`) |
//! | `/odometry/wheel` | `nav_msgs/Odometry` | `odom` → `base_link` | 50 Hz |
//! | `/odometry/vio` | `nav_msgs/Odometry` | `odom` → `base_link` | each VIO estimate (20 Hz) |
//! | `/ground_truth` | `nav_msgs/Odometry` | `map` → `base_link` | 10 Hz, simulation only |
//! | `/imu` | `sensor_msgs/Imu` | `imu_link` | 100 Hz (orientation absent) |
//! | `/camera/left/image_raw`, `/camera/right/image_raw` | `sensor_msgs/Image` mono8 | `cam0`, `cam1` | 20 Hz, with `--bag-images` |
//! | `/tf` | `tf2_msgs/TFMessage` | `odom` → `base_link` | with `/odometry/filtered` |
//! | `/tf_static` | `tf2_msgs/TFMessage` | `map` → `odom`, `base_link` → `imu_link`, `cam0`; `cam0` → `cam1` | once, latched |
//! | `/nmpc/predicted_path` | `nav_msgs/Path` | `map` | 10 Hz |
//! | `/cmd` | `ackermann_msgs/AckermannDriveStamped` | `base_link` | 10 Hz |
//! | `/diagnostics` | `diagnostic_msgs/DiagnosticArray` | — | 10 Hz: `pcu` (mode, flags), `nmpc` (status, iterations, solve time), `ekf` (health and each sensor's) |
//!
//! Stamps are the run's clock (simulated time from 0, or ev-drive's monotonic clock from its
//! start); covariances are the estimators' own, row-major in the messages' field order.

use crate::AppError;
use crate::glue::Planar;
use crate::stack::{ControlOutput, Stack};
use ekf_fusion::sensor::{PoseData, TwistData};
use image::GrayImage;
use nalgebra::{Isometry3, UnitQuaternion};
use ros2_bag::bag::{BagWriter, LATCHED_QOS};
use ros2_bag::msg::{self, Header};
use ros2_bag::na::{row_major, transform};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// Frame names.
pub const MAP: &str = "map";
/// The odometry frame (the EKF's world frame).
pub const ODOM: &str = "odom";
/// The car's body frame (rear axle centre).
pub const BASE: &str = "base_link";

/// The run's bag.
pub struct RunBag {
    writer: BagWriter<BufWriter<File>>,
    path: String,
    images: bool,
    next_filtered: f64,
    last_vio: Option<f64>,
}

impl std::fmt::Debug for RunBag {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunBag").field("path", &self.path).finish()
    }
}

/// `nav_msgs/Odometry` from ekf-fusion's pose and twist with covariance.
pub fn odometry(t: f64, frame: &str, pose: &PoseData, twist: &TwistData) -> msg::Odometry {
    let q = UnitQuaternion::from_quaternion(pose.orientation);
    let mut m = msg::Odometry {
        header: Header::new(t, frame),
        child_frame_id: BASE.into(),
        ..Default::default()
    };
    m.pose.pose.position = pose.position.into();
    m.pose.pose.orientation = q.into();
    m.pose.covariance = row_major(&pose.covariance);
    m.twist.twist.linear = twist.linear.into();
    m.twist.twist.angular = twist.angular.into();
    m.twist.covariance = row_major(&twist.covariance);
    m
}

impl RunBag {
    /// Creates the bag and writes `/tf_static`: `map → odom` (the car's start pose),
    /// `base_link → imu_link`, `base_link → cam0` (the camera mount), `cam0 → cam1`.
    ///
    /// # Errors
    /// [`AppError::Bag`] when the file cannot be created.
    pub fn create(path: &Path, stack: &Stack, images: bool) -> Result<Self, AppError> {
        let mut writer = BagWriter::create(path)?;
        writer.declare::<msg::TfMessage>("/tf_static", Some(LATCHED_QOS))?;
        let cam0 = crate::car::camera_mount();
        // cam1's pose in cam0 is the inverse of the cam0 → cam1 point transform.
        let cam1 = crate::car::stereo_extrinsics().inverse();
        let statics = msg::TfMessage {
            transforms: vec![
                transform(0.0, MAP, ODOM, &stack.map_from_odom().isometry()),
                transform(0.0, BASE, "imu_link", &Isometry3::identity()),
                transform(0.0, BASE, "cam0", &cam0),
                transform(0.0, "cam0", "cam1", &cam1),
            ],
        };
        writer.write("/tf_static", 0.0, &statics)?;
        Ok(Self {
            writer,
            path: path.display().to_string(),
            images,
            next_filtered: 0.0,
            last_vio: None,
        })
    }

    fn put<M: ros2_bag::Message>(&mut self, topic: &str, t: f64, m: &M) -> Result<(), AppError> {
        Ok(self.writer.write(topic, t, m)?)
    }

    /// Called every tick at `t`: the filtered and wheel odometry and `/tf` at 50 Hz, and each
    /// new VIO estimate.
    ///
    /// # Errors
    /// [`AppError::Bag`] when the bag cannot be written.
    pub fn on_tick(&mut self, t: f64, stack: &Stack) -> Result<(), AppError> {
        if t + 1e-9 >= self.next_filtered {
            self.next_filtered = (t / 0.02).round() * 0.02 + 0.02;
            if let Some(e) = stack.estimate(t) {
                let pose = PoseData {
                    position: e.position(),
                    orientation: *e.pose().rotation.quaternion(),
                    covariance: e.pose_covariance(),
                };
                let twist = TwistData {
                    linear: e.linear_velocity(),
                    angular: e.angular_velocity(),
                    covariance: e.twist_covariance(),
                };
                let m = odometry(e.stamp, ODOM, &pose, &twist);
                let tf = msg::TfMessage {
                    transforms: vec![transform(e.stamp, ODOM, BASE, &e.pose())],
                };
                self.put("/odometry/filtered", e.stamp, &m)?;
                self.put("/tf", e.stamp, &tf)?;
            }
            if let Some((stamp, pose, twist)) = stack.wheel_odometry() {
                self.put(
                    "/odometry/wheel",
                    stamp,
                    &odometry(stamp, ODOM, &pose, &twist),
                )?;
            }
        }
        if let Some((stamp, pose, twist)) = stack.latest_vio()
            && self.last_vio.is_none_or(|s| stamp > s)
        {
            self.last_vio = Some(stamp);
            self.put(
                "/odometry/vio",
                stamp,
                &odometry(stamp, ODOM, &pose, &twist),
            )?;
        }
        Ok(())
    }

    /// One IMU sample (orientation absent: covariance −1).
    ///
    /// # Errors
    /// [`AppError::Bag`].
    pub fn on_imu(
        &mut self,
        s: &vehicle_hal::hardware::ImuReading,
        gyro_variance: f64,
        accel_variance: f64,
    ) -> Result<(), AppError> {
        let t = s.stamp;
        let diag = |v: f64| [v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, v];
        let mut absent = [0.0; 9];
        absent[0] = -1.0;
        let m = msg::Imu {
            header: Header::new(t, "imu_link"),
            orientation: msg::Quaternion::IDENTITY,
            orientation_covariance: absent,
            angular_velocity: msg::Vector3::new(
                s.angular_velocity[0],
                s.angular_velocity[1],
                s.angular_velocity[2],
            ),
            angular_velocity_covariance: diag(gyro_variance),
            linear_acceleration: msg::Vector3::new(
                s.linear_acceleration[0],
                s.linear_acceleration[1],
                s.linear_acceleration[2],
            ),
            linear_acceleration_covariance: diag(accel_variance),
        };
        self.put("/imu", t, &m)
    }

    /// A stereo pair, written only with `--bag-images`.
    ///
    /// # Errors
    /// [`AppError::Bag`].
    pub fn on_images(
        &mut self,
        t: f64,
        left: &GrayImage,
        right: &GrayImage,
    ) -> Result<(), AppError> {
        if !self.images {
            return Ok(());
        }
        for (topic, frame, img) in [
            ("/camera/left/image_raw", "cam0", left),
            ("/camera/right/image_raw", "cam1", right),
        ] {
            let m = msg::Image {
                header: Header::new(t, frame),
                height: img.height(),
                width: img.width(),
                encoding: "mono8".into(),
                is_bigendian: 0,
                step: img.width(),
                data: img.as_raw().clone(),
            };
            self.put(topic, t, &m)?;
        }
        Ok(())
    }

    /// The true pose and speed (`map`), simulation only.
    ///
    /// # Errors
    /// [`AppError::Bag`].
    pub fn on_truth(&mut self, t: f64, truth: &Planar, speed: f64) -> Result<(), AppError> {
        let mut m = msg::Odometry {
            header: Header::new(t, MAP),
            child_frame_id: BASE.into(),
            ..Default::default()
        };
        m.pose.pose.position = msg::Vector3::new(truth.x, truth.y, 0.0);
        m.pose.pose.orientation = msg::Quaternion::from_yaw(truth.yaw);
        m.twist.twist.linear.x = speed;
        self.put("/ground_truth", t, &m)
    }

    /// One control step: the command, the NMPC's predicted path, and the diagnostics of the PCU,
    /// the NMPC and the EKF.
    ///
    /// # Errors
    /// [`AppError::Bag`].
    pub fn on_control(
        &mut self,
        t: f64,
        stack: &Stack,
        output: Option<&ControlOutput>,
        sent: (f64, f64, f64),
        pcu: Option<vehicle_hal::protocol::pcu::PcuStatus>,
    ) -> Result<(), AppError> {
        if sent.0.is_finite() {
            let cmd = msg::AckermannDriveStamped {
                header: Header::new(t, BASE),
                steering_angle: sent.1 as f32,
                steering_angle_velocity: 0.0,
                speed: sent.0 as f32,
                acceleration: 0.0,
                jerk: 0.0,
            };
            self.put("/cmd", t, &cmd)?;
        }
        if let Some(o) = output
            && o.status != "ekf-diverged"
        {
            let plan = stack.controller().plan();
            let poses = (0..=plan.horizon())
                .map(|k| {
                    let x = plan.state(k);
                    msg::PoseStamped {
                        header: Header::new(t, MAP),
                        pose: msg::Pose {
                            position: msg::Vector3::new(x[0], x[1], 0.0),
                            orientation: msg::Quaternion::from_yaw(x[2]),
                        },
                    }
                })
                .collect();
            let path = msg::Path {
                header: Header::new(t, MAP),
                poses,
            };
            self.put("/nmpc/predicted_path", t, &path)?;
        }
        let mut status = Vec::new();
        if let Some(s) = pcu {
            let mode = crate::sim::pcu_mode_name(s.mode).to_string();
            let level = match s.mode {
                vehicle_hal::protocol::pcu::Mode::Autonomous
                | vehicle_hal::protocol::pcu::Mode::Standby => msg::Level::Ok,
                _ => msg::Level::Error,
            };
            status.push(msg::DiagnosticStatus {
                level,
                name: "pcu".into(),
                message: mode.clone(),
                hardware_id: "platform control unit".into(),
                values: vec![
                    ("mode".into(), mode),
                    ("flags".into(), format!("{:#04x}", s.flags.0)),
                    ("speed".into(), format!("{}", s.speed)),
                    ("steering_angle".into(), format!("{}", s.steering_angle)),
                    ("brake".into(), format!("{}", s.brake)),
                ],
            });
        }
        if let Some(o) = output {
            let level = match o.status {
                "converged" | "rti" => msg::Level::Ok,
                "ekf-diverged" => msg::Level::Error,
                _ => msg::Level::Warn,
            };
            status.push(msg::DiagnosticStatus {
                level,
                name: "nmpc".into(),
                message: o.status.into(),
                hardware_id: String::new(),
                values: vec![
                    ("status".into(), o.status.into()),
                    ("iterations".into(), o.iterations.to_string()),
                    ("solve_time_ms".into(), format!("{:.3}", 1e3 * o.solve_time)),
                    ("brake".into(), format!("{}", sent.2)),
                ],
            });
        }
        let est = stack.estimator();
        let health = est.health();
        let word = |h: ekf_fusion::Health| format!("{h:?}").to_lowercase();
        let mut values = vec![("health".into(), word(health))];
        for name in ["odom0", "pose0", "twist0", "imu0"] {
            if let Some(h) = est.sensor_id(name).and_then(|id| est.sensor_health(id)) {
                values.push((
                    name.into(),
                    format!(
                        "{} (refused {:.0} %, NIS {:.2})",
                        word(h.health),
                        100.0 * h.rejected_share,
                        h.normalised_nis
                    ),
                ));
            }
        }
        status.push(msg::DiagnosticStatus {
            level: match health {
                ekf_fusion::Health::Healthy => msg::Level::Ok,
                ekf_fusion::Health::Degraded => msg::Level::Warn,
                _ => msg::Level::Error,
            },
            name: "ekf".into(),
            message: word(health),
            hardware_id: String::new(),
            values,
        });
        let diag = msg::DiagnosticArray {
            header: Header::new(t, ""),
            status,
        };
        self.put("/diagnostics", t, &diag)
    }

    /// Writes the index and closes the file.
    ///
    /// # Errors
    /// [`AppError::Bag`].
    pub fn finish(self) -> Result<(), AppError> {
        Ok(self.writer.finish()?)
    }
}
