//! Visual-inertial odometry: the stereo [`FrontEnd`] and the MSCKF [`Filter`] wired together,
//! with the gyro's rotation between frames handed to the front end as its KLT prediction.
//!
//! Feed IMU samples with [`Vio::process_imu`] as they arrive and each stereo frame, once the IMU
//! has reached its time, with [`Vio::track`] (front end) then [`Vio::update`] (filter) — two
//! calls so an application can time or schedule them separately.

use crate::camera::CameraModel;
use crate::error::FilterError;
use crate::filter::{Filter, UpdateReport};
use crate::frontend::{FrontEnd, FrontEndError};
use crate::imu::ImuSample;
use crate::observation::FeatureFrame;
use image::GrayImage;
use nalgebra::{Rotation3, Vector3};

/// Front end + filter.
#[derive(Debug)]
pub struct Vio<C0, C1> {
    frontend: FrontEnd<C0, C1>,
    filter: Filter,
    /// Rotation of cam0 in the body frame.
    r_body_cam0: Rotation3<f64>,
    /// Body rotation since the last frame, `R_prev_cur`, integrated from the gyro.
    delta: Rotation3<f64>,
    last_gyro: Option<(f64, Vector3<f64>)>,
}

impl<C0: CameraModel, C1: CameraModel> Vio<C0, C1> {
    /// Wires `frontend` and `filter`; the cam0 mounting is the filter's `t_body_cam0`.
    pub fn new(frontend: FrontEnd<C0, C1>, filter: Filter) -> Self {
        let r_body_cam0 = filter.config().t_body_cam0.rotation.to_rotation_matrix();
        Self {
            frontend,
            filter,
            r_body_cam0,
            delta: Rotation3::identity(),
            last_gyro: None,
        }
    }

    /// The front end.
    pub fn frontend(&self) -> &FrontEnd<C0, C1> {
        &self.frontend
    }

    /// The filter.
    pub fn filter(&self) -> &Filter {
        &self.filter
    }

    /// One IMU sample: to the filter, and into the rotation since the last frame (trapezoidal
    /// rate minus the filter's gyro-bias estimate).
    ///
    /// # Errors
    /// As [`Filter::process_imu`]; a refused sample changes nothing.
    pub fn process_imu(&mut self, sample: &ImuSample) -> Result<(), FilterError> {
        self.filter.process_imu(sample)?;
        if let Some((t0, w0)) = self.last_gyro {
            let dt = sample.timestamp - t0;
            let w = 0.5 * (w0 + sample.gyro) - self.filter.gyro_bias();
            self.delta *= Rotation3::from_scaled_axis(w * dt);
        }
        self.last_gyro = Some((sample.timestamp, sample.gyro));
        Ok(())
    }

    /// Runs the front end on a stereo frame taken at `timestamp`, predicting the features'
    /// motion from the gyro rotation since the previous frame.
    ///
    /// # Errors
    /// As [`FrontEnd::process`].
    pub fn track(
        &mut self,
        timestamp: f64,
        left: &GrayImage,
        right: &GrayImage,
    ) -> Result<FeatureFrame, FrontEndError> {
        // A direction x in the previous cam0 frame is R_cb R_prev_curᵀ R_bc x in the current one.
        let r_cur_prev = self.r_body_cam0.inverse() * self.delta.inverse() * self.r_body_cam0;
        let frame = self
            .frontend
            .process(timestamp, left, right, Some(&r_cur_prev))?;
        self.delta = Rotation3::identity();
        Ok(frame)
    }

    /// Runs the filter on the front end's output.
    ///
    /// # Errors
    /// As [`Filter::process_frame`].
    pub fn update(&mut self, frame: &FeatureFrame) -> Result<UpdateReport, FilterError> {
        self.filter.process_frame(frame)
    }
}
