//! ROS 2 bags without ROS: rosbag2's MCAP files (its default storage since Iron) read and
//! written with CDR-encoded messages and their `ros2msg` schemas, so runs open in Foxglove,
//! PlotJuggler and `ros2 bag play`, and a user's recordings feed a program that has no ROS.
//!
//! * [`cdr`]: the CDR (XCDR1) encoding, both byte orders read, little-endian written;
//! * [`msg`]: the messages of a mobile robot's run — `nav_msgs` Odometry and Path,
//!   `geometry_msgs` poses, twists and transforms with covariance, `sensor_msgs` Imu, Image,
//!   CompressedImage and JointState, `tf2_msgs/TFMessage`, `ackermann_msgs/AckermannDriveStamped`,
//!   `diagnostic_msgs/DiagnosticArray` — each with its schema text;
//! * [`bag`]: [`bag::BagWriter`] and [`bag::read_bag`] over Foxglove's `mcap` crate (zstd and
//!   lz4 chunks). A truncated or corrupt file keeps every message before the damage and says
//!   where it is;
//! * `na` (feature `nalgebra`): conversions between the messages' vectors, quaternions, poses and
//!   covariances and nalgebra's types.
//!
//! # Example
//!
//! ```
//! use ros2_bag::bag::{BagWriter, read_bag};
//! use ros2_bag::msg::{Header, Imu, Message, Vector3};
//!
//! let path = std::env::temp_dir().join(format!("ros2-bag-lib-{}.mcap", std::process::id()));
//! let mut bag = BagWriter::create(&path)?;
//! for k in 0..10 {
//!     let t = k as f64 * 0.01;
//!     let imu = Imu {
//!         header: Header::new(t, "imu_link"),
//!         angular_velocity: Vector3::new(0.0, 0.0, 0.1),
//!         linear_acceleration: Vector3::new(0.0, 0.0, 9.81),
//!         ..Imu::default()
//!     };
//!     bag.write("/imu", t, &imu)?;
//! }
//! bag.finish()?;
//!
//! let bag = read_bag(&path)?;
//! assert_eq!(bag.topics[0].type_name, Imu::TYPE);
//! let imu: Vec<(f64, Imu)> = bag.decode("/imu")?;
//! assert_eq!(imu.len(), 10);
//! assert_eq!(imu[3].1.header.stamp, ros2_bag::msg::Time::from_secs_f64(0.03));
//! # std::fs::remove_file(&path).ok();
//! # Ok::<(), ros2_bag::BagError>(())
//! ```
#![forbid(unsafe_code)]
// It parses untrusted bytes: no index or slice that can panic, outside tests.
#![cfg_attr(not(test), deny(clippy::indexing_slicing))]
#![deny(missing_docs)]

pub mod bag;
pub mod cdr;
pub mod error;
pub mod msg;
#[cfg(feature = "nalgebra")]
pub mod na;

/// The nalgebra the `na` conversions are written against (feature `nalgebra`).
#[cfg(feature = "nalgebra")]
pub use nalgebra;

pub use bag::{Bag, BagWriter, read_bag};
pub use error::{BagError, CdrError, Error, Result};
pub use msg::Message;

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctest;
