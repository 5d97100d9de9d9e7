//! Visual-inertial odometry: the stereo [`FrontEnd`] and the MSCKF [`Msckf`] wired together,
//! with the gyro's rotation between frames handed to the front end as its KLT prediction.
//!
//! Feed IMU samples with [`Vio::process_imu`] as they arrive and each stereo frame, once the IMU
//! has reached its time, with [`Vio::track`] (front end) then [`Vio::update`] (filter) — two
//! calls so an application can time or schedule them separately.

use crate::camera::CameraModel;
use crate::error::FilterError;
use crate::filter::imu::ImuSample;
use crate::filter::{ImuState, Msckf, MsckfConfig, UpdateReport};
use crate::frontend::{FrontEnd, FrontEndConfig, FrontEndError};
use crate::observation::FeatureFrame;
use image::GrayImage;
use nalgebra::{Rotation3, Vector3};

/// Zero-motion updates: when the features have not moved (beyond what the gyro's rotation
/// explains) the filter is told the velocity is zero and that the gyro's mean reading over the
/// frame interval is its bias (with that mean's standard error as noise). A stopped vehicle otherwise drifts: a
/// still scene loses no features, so the MSCKF gets few updates, and vibration (a running
/// motor, rotors) is far above the IMU's datasheet noise.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct ZeroVelocityConfig {
    /// Largest median rotation-compensated feature motion of a still frame, pixels.
    pub max_disparity_px: f32,
    /// Fewest tracked features for the motion test to count.
    pub min_features: usize,
    /// Standard deviation of the zero-velocity measurement, m/s per axis.
    pub velocity_sigma: f64,
}

impl Default for ZeroVelocityConfig {
    /// 0.3 px, 10 features, 0.01 m/s.
    fn default() -> Self {
        Self {
            max_disparity_px: 0.3,
            min_features: 10,
            velocity_sigma: 0.05,
        }
    }
}

/// The configuration of a VIO run in one YAML file: an optional `frontend:` section (the keys
/// of [`FrontEndConfig::from_yaml_str`]) and an optional `filter:` section (the keys of
/// [`MsckfConfig::from_yaml_str`]). A file with neither section is read as a filter
/// configuration. `msckf/examples/config/euroc.yaml` is a commented sample.
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct VioConfig {
    /// The front end's parameters.
    pub frontend: FrontEndConfig,
    /// The filter's parameters.
    pub filter: MsckfConfig,
}

impl VioConfig {
    /// Reads both sections from YAML text; keys not given keep their defaults.
    ///
    /// ```
    /// let cfg = msckf::VioConfig::from_yaml_str("frontend: {fast_threshold: 15}\nfilter: {max_clones: 12}")?;
    /// assert_eq!((cfg.frontend.fast.threshold, cfg.filter.max_clones), (15, 12));
    /// let typo = msckf::VioConfig::from_yaml_str("filter: {triangulation: {max_dept: 40}}");
    /// assert!(typo.unwrap_err().to_string().contains("filter.triangulation"));
    /// # Ok::<(), msckf::Error>(())
    /// ```
    ///
    /// # Errors
    /// [`crate::Error::Config`] for malformed YAML or an unknown section,
    /// [`crate::Error::FrontEnd`] and [`crate::Error::Filter`] for the sections' keys and values
    /// (each naming the field path, e.g. `filter.triangulation.max_depth`).
    pub fn from_yaml_str(text: &str) -> Result<Self, crate::Error> {
        let value = crate::yaml::value(text).map_err(crate::Error::Config)?;
        let serde_norway::Value::Mapping(mut map) = value else {
            return if value.is_null() {
                Ok(Self::default())
            } else {
                Err(crate::Error::Config("the top level must be a map".into()))
            };
        };
        let (fe, fi) = (map.remove("frontend"), map.remove("filter"));
        if fe.is_none() && fi.is_none() {
            return Ok(Self {
                frontend: FrontEndConfig::default(),
                filter: MsckfConfig::from_yaml_str(text)?,
            });
        }
        if let Some((k, _)) = map.into_iter().next() {
            return Err(crate::Error::Config(format!(
                "unknown section {} (expected `frontend` and `filter`)",
                serde_norway::to_string(&k).unwrap_or_default().trim()
            )));
        }
        Ok(Self {
            frontend: match fe {
                Some(v) => FrontEndConfig::from_yaml_value(v, "frontend")?,
                None => FrontEndConfig::default(),
            },
            filter: match fi {
                Some(v) => MsckfConfig::from_yaml_value(v, "filter")?,
                None => MsckfConfig::default(),
            },
        })
    }
}

/// Floor of the zero-rate measurement's standard deviation, rad/s.
const MIN_RATE_SIGMA: f64 = 1e-5;

/// What [`Vio::update`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VioReport {
    /// The filter's frame update.
    pub filter: UpdateReport,
    /// Whether a zero-velocity update was applied.
    pub zero_velocity: bool,
}

/// Front end + filter.
#[derive(Debug)]
pub struct Vio<C0, C1> {
    frontend: FrontEnd<C0, C1>,
    filter: Msckf,
    zero_velocity: Option<ZeroVelocityConfig>,
    /// Rotation of cam0 in the body frame.
    r_body_cam0: Rotation3<f64>,
    /// Body rotation since the last frame, `R_prev_cur`, integrated from the gyro.
    delta: Rotation3<f64>,
    last_gyro: Option<(f64, Vector3<f64>)>,
    /// Gyro readings since the last frame: count, sum, sum of squares.
    gyro_stats: (usize, Vector3<f64>, Vector3<f64>),
    /// The same for the interval that ended at the last frame.
    frame_gyro: (usize, Vector3<f64>, Vector3<f64>),
}

impl<C0: CameraModel, C1: CameraModel> Vio<C0, C1> {
    /// Wires `frontend` and `filter`, with zero-velocity updates at their defaults; the cam0
    /// mounting is the filter's `t_body_cam0`.
    pub fn new(frontend: FrontEnd<C0, C1>, filter: Msckf) -> Self {
        Self::with_zero_velocity(frontend, filter, Some(ZeroVelocityConfig::default()))
    }

    /// As [`Vio::new`], with zero-velocity updates configured or (`None`) off.
    pub fn with_zero_velocity(
        frontend: FrontEnd<C0, C1>,
        filter: Msckf,
        zero_velocity: Option<ZeroVelocityConfig>,
    ) -> Self {
        let r_body_cam0 = filter.config().t_body_cam0.rotation.to_rotation_matrix();
        Self {
            frontend,
            filter,
            zero_velocity,
            r_body_cam0,
            delta: Rotation3::identity(),
            last_gyro: None,
            gyro_stats: (0, Vector3::zeros(), Vector3::zeros()),
            frame_gyro: (0, Vector3::zeros(), Vector3::zeros()),
        }
    }

    /// Re-initialises at `stamp` with `state` ([`Msckf::initialize`]: initial covariance,
    /// no clones, IMU gaps measured from `stamp`), and forgets the front end's tracks and
    /// the gyro rotation since the last frame. This is how an application recovers after
    /// [`FilterError::ImuGap`] — e.g. with the filter's last pose and the wheel odometry's
    /// velocity, or, for a car standing still, its last pose at zero velocity.
    ///
    /// # Errors
    /// As [`Msckf::initialize`]; then nothing changes.
    pub fn initialize(&mut self, stamp: f64, state: ImuState) -> Result<(), FilterError> {
        self.filter.initialize(stamp, state)?;
        self.frontend.reset();
        self.delta = Rotation3::identity();
        self.last_gyro = None;
        self.gyro_stats = (0, Vector3::zeros(), Vector3::zeros());
        self.frame_gyro = (0, Vector3::zeros(), Vector3::zeros());
        Ok(())
    }

    /// The front end.
    pub fn frontend(&self) -> &FrontEnd<C0, C1> {
        &self.frontend
    }

    /// The filter.
    pub fn filter(&self) -> &Msckf {
        &self.filter
    }

    /// Integrates the buffered IMU samples now ([`Msckf::propagate_buffered`]): the filter's
    /// state and covariance then refer to the last sample's time, e.g. for a pose while no
    /// frames arrive (a camera outage). The rotation since the last frame, which predicts the
    /// next frame's features, is unaffected.
    pub fn propagate_buffered(&mut self) {
        self.filter.propagate_buffered();
    }

    /// One IMU sample: to the filter, and into the rotation since the last frame (trapezoidal
    /// rate minus the filter's gyro-bias estimate).
    ///
    /// # Errors
    /// As [`Msckf::process_imu`]; a refused sample changes nothing.
    pub fn process_imu(&mut self, sample: &ImuSample) -> Result<(), FilterError> {
        self.filter.process_imu(sample)?;
        if let Some((t0, w0)) = self.last_gyro {
            let dt = sample.stamp - t0;
            let w = 0.5 * (w0 + sample.angular_velocity) - self.filter.gyro_bias();
            self.delta *= Rotation3::from_scaled_axis(w * dt);
        }
        self.last_gyro = Some((sample.stamp, sample.angular_velocity));
        let (n, sum, sq) = &mut self.gyro_stats;
        *n += 1;
        *sum += sample.angular_velocity;
        *sq += sample
            .angular_velocity
            .component_mul(&sample.angular_velocity);
        Ok(())
    }

    /// Runs the front end on a stereo frame taken at `stamp`, predicting the features'
    /// motion from the gyro rotation since the previous frame.
    ///
    /// # Errors
    /// As [`FrontEnd::process`].
    pub fn track(
        &mut self,
        stamp: f64,
        left: &GrayImage,
        right: &GrayImage,
    ) -> Result<FeatureFrame, FrontEndError> {
        // A direction x in the previous cam0 frame is R_cb R_prev_curᵀ R_bc x in the current one.
        let r_cur_prev = self.r_body_cam0.inverse() * self.delta.inverse() * self.r_body_cam0;
        let frame = self
            .frontend
            .process(stamp, left, right, Some(&r_cur_prev))?;
        self.delta = Rotation3::identity();
        self.frame_gyro = std::mem::replace(
            &mut self.gyro_stats,
            (0, Vector3::zeros(), Vector3::zeros()),
        );
        Ok(frame)
    }

    /// Runs the filter on the front end's output, then, if the last frame was still, a
    /// zero-motion update ([`Msckf::zero_motion_update`]).
    ///
    /// # Errors
    /// As [`Msckf::process_frame`] and [`Msckf::zero_motion_update`].
    pub fn update(&mut self, frame: &FeatureFrame) -> Result<VioReport, FilterError> {
        let filter = self.filter.process_frame(frame)?;
        let stats = self.frontend.stats();
        let still = self.zero_velocity.filter(|z| {
            stats.before >= z.min_features && stats.median_disparity <= z.max_disparity_px
        });
        let (n, sum, sq) = self.frame_gyro;
        let zero_velocity = match still {
            Some(z) if filter.initialized && n >= 2 => {
                // The gyro's mean over the interval and its standard error.
                let nf = n as f64;
                let mean = sum / nf;
                let var =
                    (sq / nf - mean.component_mul(&mean)).map(|v| v.max(0.0)) * (nf / (nf - 1.0));
                let sigma = (var / nf).map(|v| v.sqrt().max(MIN_RATE_SIGMA));
                self.filter
                    .zero_motion_update(z.velocity_sigma, &mean, &sigma)?
            }
            Some(z) if filter.initialized => self.filter.zero_velocity_update(z.velocity_sigma)?,
            _ => false,
        };
        Ok(VioReport {
            filter,
            zero_velocity,
        })
    }
}
