//! # evkit-apps — the paper's car, whole
//!
//! The apps that compose evkit's five crates into the system of Barzegar et al. (2021): rear
//! wheel encoders → [`wheel_odom`]; stereo camera + IMU → [`msckf`]; both and the IMU →
//! [`ekf_fusion`]; the fused estimate → [`nmpc`]; its commands → [`vehicle_hal`]'s PCU driver →
//! the platform control unit → CAN → the actuators. No GNSS anywhere.
//!
//! * `full-stack-sim` (the README's main command): the closed loop on the simulated car in a
//!   rendered underground car park, with fault injection, a summary, a run folder and plots.
//! * `ev-drive`: the vehicle's own program — the same composition on the real serial ports.
//!
//! The library holds what both share: the [`course`], the [`car`]'s numbers, the
//! [`glue`] between the crates' types, the autonomy [`stack`], the simulated world ([`sim`]),
//! the [`faults`], the run [`record`] and its [`plots`]. `docs/apps.md` describes the
//! composition, rates and frames.
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod car;
pub mod course;
pub mod drive;
pub mod faults;
pub mod glue;
pub mod plots;
pub mod record;
pub mod rosbag;
pub mod sim;
pub mod stack;

/// Errors of the apps: each names the file, flag or key and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A course file is malformed.
    #[error("{file}:{line}: {reason}")]
    Path {
        /// The file.
        file: String,
        /// The line (1-based; 0 for the whole file).
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A fault flag's value is malformed.
    #[error("--{flag} {value}: {reason}")]
    Fault {
        /// The flag.
        flag: String,
        /// Its value.
        value: String,
        /// What is wrong.
        reason: String,
    },
    /// A configuration file is malformed.
    #[error("{file}: {reason}")]
    Config {
        /// The file.
        file: String,
        /// What is wrong (the key, the value, why).
        reason: String,
    },
    /// The run's ROS 2 bag could not be written (the error names the file).
    #[error("{0}")]
    Bag(#[from] ros2_bag::BagError),
    /// A component refused its set-up.
    #[error("{component}: {reason}")]
    Setup {
        /// The component (crate or device).
        component: &'static str,
        /// Why.
        reason: String,
    },
    /// A device failed while running.
    #[error("{device}: {reason}")]
    Device {
        /// The device.
        device: String,
        /// What happened.
        reason: String,
    },
}

impl AppError {
    /// A set-up error from any displayable cause.
    pub fn setup(component: &'static str, cause: impl std::fmt::Display) -> Self {
        AppError::Setup {
            component,
            reason: cause.to_string(),
        }
    }
}
