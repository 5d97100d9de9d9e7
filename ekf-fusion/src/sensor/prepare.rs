//! The preparation pipeline: a message becomes state-space [`Measurement`]s
//! (robot_localization's `preparePose`, `prepareTwist`, `prepareAcceleration`).

use super::rotation::{block_diag, rotate, rotate_cov3, rotate_cov6, rotate_flags, unit};
use super::{Input, OrientationMount, PoseData, SensorConfig, SensorKind, TwistData};
use crate::error::{Error, Result};
use crate::measurement::{Measurement, MeasurementKind};
use crate::state::{
    ANGULAR_VELOCITY, LINEAR_ACCELERATION, LINEAR_VELOCITY, ORIENTATION, POSITION, StateMask,
    StateMatrix, StateVector,
};
use nalgebra::{
    Isometry3, Matrix3, Matrix6, Rotation3, SMatrix, SVector, UnitQuaternion, Vector3, Vector6,
};

/// A sensor with its resolved transforms and per-sensor memory (relative origin, previous pose
/// for differential mode).
#[derive(Debug, Clone)]
pub(crate) struct Sensor {
    pub config: SensorConfig,
    /// `base_link → sensor`.
    pub mount: Isometry3<f64>,
    /// `world → reference frame`.
    pub reference: Isometry3<f64>,
    pub relative_origin: Option<Isometry3<f64>>,
    pub previous: Option<WorldPose>,
    pub last_stamp: Option<f64>,
}

/// A base pose in the world with its covariance (world axes).
#[derive(Debug, Clone, Copy)]
pub(crate) struct WorldPose {
    stamp: f64,
    rotation: Rotation3<f64>,
    position: Vector3<f64>,
    covariance: Matrix6<f64>,
}

/// The measurements one message produced (pose, twist, acceleration), and which parts the
/// message marked absent.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Prepared {
    pub parts: [Option<Measurement>; 3],
    pub absent: [bool; 3],
}

/// Context of preparation: the filter's angular velocity (lever arms) and gravity.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Context {
    pub angular_velocity: Vector3<f64>,
    pub gravity: f64,
    pub two_d_mode: bool,
}

impl Sensor {
    pub fn new(config: SensorConfig, mount: Isometry3<f64>, reference: Isometry3<f64>) -> Self {
        Self {
            config,
            mount,
            reference,
            relative_origin: None,
            previous: None,
            last_stamp: None,
        }
    }

    /// Turns a message into measurements in `out` (written in place: the estimator keeps the
    /// 6 KB of measurements where they are instead of moving them out of a `Result`); updates the
    /// relative origin and differential memory.
    pub fn prepare_into(
        &mut self,
        stamp: f64,
        input: &Input,
        ctx: &Context,
        out: &mut Prepared,
    ) -> Result<()> {
        out.parts = [None, None, None];
        out.absent = [false; 3];
        if input.kind() != self.config.kind {
            return Err(Error::Sensor {
                sensor: self.config.name.clone(),
                reason: format!(
                    "is configured as {:?} but was given {:?} input",
                    self.config.kind,
                    input.kind()
                ),
            });
        }
        match input {
            Input::Odometry(pose, twist) => {
                let [pose_part, twist_part, _] = &mut out.parts;
                self.prepare_pose(stamp, pose, None, ctx, pose_part)?;
                self.prepare_twist(stamp, twist, ctx, twist_part);
            }
            Input::Pose(pose) => self.prepare_pose(stamp, pose, None, ctx, &mut out.parts[0])?,
            Input::Twist(twist) => self.prepare_twist(stamp, twist, ctx, &mut out.parts[1]),
            Input::Acceleration(acc) => self.prepare_acceleration(
                stamp,
                &acc.linear,
                &acc.covariance,
                ctx,
                &mut out.parts[2],
            ),
            Input::Imu(imu) => {
                let absent = |c: &Matrix3<f64>| c[(0, 0)] == -1.0;
                out.absent = [
                    absent(&imu.orientation_covariance),
                    absent(&imu.angular_velocity_covariance),
                    absent(&imu.linear_acceleration_covariance),
                ];
                if !out.absent[0] {
                    let pose = PoseData {
                        position: Vector3::zeros(),
                        orientation: imu.orientation,
                        covariance: block_diag(&Matrix3::zeros(), &imu.orientation_covariance),
                    };
                    self.prepare_pose(stamp, &pose, Some(()), ctx, &mut out.parts[0])?;
                }
                if !out.absent[1] {
                    let twist = TwistData {
                        linear: Vector3::zeros(),
                        angular: imu.angular_velocity,
                        covariance: block_diag(&Matrix3::zeros(), &imu.angular_velocity_covariance),
                    };
                    self.prepare_twist(stamp, &twist, ctx, &mut out.parts[1]);
                }
                if !out.absent[2] {
                    let mut a = imu.linear_acceleration;
                    if self.config.remove_gravity {
                        match unit(&imu.orientation) {
                            // a − R_imuᵀ·g, in the IMU frame, before the mount rotation.
                            Some(q) => a -= q.inverse() * Vector3::new(0.0, 0.0, ctx.gravity),
                            None => a = Vector3::repeat(f64::NAN),
                        }
                    }
                    self.prepare_acceleration(
                        stamp,
                        &a,
                        &imu.linear_acceleration_covariance,
                        ctx,
                        &mut out.parts[2],
                    );
                }
            }
        }
        self.last_stamp = Some(stamp);
        Ok(())
    }

    /// Pose part, into `slot`. `imu` marks an IMU orientation: the pose of the IMU frame in the
    /// world, mount rotation removed (`R_wb = R_wi·R_biᵀ`), flags and covariance rotated from the
    /// IMU frame.
    fn prepare_pose(
        &mut self,
        stamp: f64,
        pose: &PoseData,
        imu: Option<()>,
        ctx: &Context,
        slot: &mut Option<Measurement>,
    ) -> Result<()> {
        let flags = self.config.flags.only_blocks(&[POSITION, ORIENTATION]);
        if flags.is_empty() {
            return Ok(());
        }
        let orientation = unit(&pose.orientation);
        let position_ok = pose.position.iter().all(|v| v.is_finite());
        let mut sensor_pose = Isometry3::from_parts(
            pose.position
                .map(|v| if v.is_finite() { v } else { 0.0 })
                .into(),
            orientation.unwrap_or_else(UnitQuaternion::identity),
        );
        if self.config.relative {
            let origin = *self.relative_origin.get_or_insert(sensor_pose);
            sensor_pose = origin.inverse() * sensor_pose;
        }
        // Base pose in the world: T_wb = T_w,ref · T_ref,s · T_bs⁻¹.
        let base = self.reference * sensor_pose * self.mount.inverse();
        let frame_rot = if imu.is_some() {
            self.mount.rotation.to_rotation_matrix()
        } else {
            self.reference.rotation.to_rotation_matrix()
        };
        let mut rotated = StateMask::NONE;
        rotated.set_block(POSITION, rotate_flags(&frame_rot, flags.block(POSITION)));
        rotated.set_block(
            ORIENTATION,
            rotate_flags(&frame_rot, flags.block(ORIENTATION)),
        );
        if imu.is_some() {
            rotated.set_block(POSITION, [false; 3]);
        }
        let covariance = rotate_cov6(&frame_rot, &pose.covariance);
        let rotation = base.rotation.to_rotation_matrix();
        let mut position = base.translation.vector;
        let lever = self.mount.translation.vector.norm() > 0.0 || self.config.relative;
        if !position_ok || (orientation.is_none() && lever) {
            position = Vector3::repeat(f64::NAN);
        }
        let (roll, pitch, yaw) = match (imu, self.config.orientation_mount) {
            (Some(()), OrientationMount::RobotLocalization) => {
                let (r, p, y) = sensor_pose.rotation.euler_angles();
                let (mr, mp, my) = self.mount.rotation.euler_angles();
                let v = Rotation3::from_euler_angles(0.0, 0.0, my)
                    * Vector3::new(r - mr, p - mp, y - my);
                UnitQuaternion::from_euler_angles(v.x, v.y, v.z).euler_angles()
            }
            _ => rotation.euler_angles(),
        };
        let mut angles = Vector3::new(roll, pitch, yaw);
        if orientation.is_none() {
            angles = Vector3::repeat(f64::NAN);
        }
        let pose = WorldPose {
            stamp,
            rotation,
            position,
            covariance,
        };
        if self.config.differential {
            return self.differentiate(pose, angles, rotated, ctx, slot);
        }
        let values = join(&position, &angles);
        let block = Block {
            kind: MeasurementKind::Pose,
            start: POSITION,
            values: &values,
            covariance: &covariance,
        };
        block.write(stamp, rotated, self.config.pose_threshold, ctx, slot);
        Ok(())
    }

    /// Differential mode, into `slot`: consecutive base poses → body twist, covariance
    /// `(C₁ + C₂)/Δt²`.
    fn differentiate(
        &mut self,
        current: WorldPose,
        angles: Vector3<f64>,
        flags: StateMask,
        ctx: &Context,
        slot: &mut Option<Measurement>,
    ) -> Result<()> {
        let WorldPose {
            stamp,
            rotation,
            position,
            ..
        } = current;
        let Some(prev) = self.previous else {
            self.previous = Some(current);
            return Ok(());
        };
        let dt = stamp - prev.stamp;
        if dt.is_nan() || dt <= 0.0 {
            return Err(Error::DifferentialNotNewer {
                sensor: self.config.name.clone(),
                stamp,
                previous: prev.stamp,
            });
        }
        self.previous = Some(current);
        // Δ = T_prev⁻¹ · T_cur, expressed in the previous body frame.
        let r_prev_t = prev.rotation.transpose();
        let dp = r_prev_t * (position - prev.position);
        let (dr, dpch, dy) = (r_prev_t * rotation).euler_angles();
        let mut dangles = Vector3::new(dr, dpch, dy);
        if angles.iter().any(|v| !v.is_finite())
            || prev.rotation.matrix().iter().any(|v| !v.is_finite())
        {
            dangles = Vector3::repeat(f64::NAN);
        }
        let values = join(&(dp / dt), &(dangles / dt));
        // Pose flags (world axes) rotated into the body frame, moved to the twist slots.
        let mut twist_flags = StateMask::NONE;
        twist_flags.set_block(
            LINEAR_VELOCITY,
            rotate_flags(&r_prev_t, flags.block(POSITION)),
        );
        twist_flags.set_block(ANGULAR_VELOCITY, flags.block(ORIENTATION));
        let sum = rotate_cov6(&r_prev_t, &(prev.covariance + current.covariance)) / (dt * dt);
        let block = Block {
            kind: MeasurementKind::Twist,
            start: LINEAR_VELOCITY,
            values: &values,
            covariance: &sum,
        };
        block.write(stamp, twist_flags, self.config.pose_threshold, ctx, slot);
        Ok(())
    }

    /// Twist part, into `slot`: `ω_b = R ω_s`, `v_b = R v_s + t × ω` (ω: the filter's angular
    /// velocity).
    fn prepare_twist(
        &self,
        stamp: f64,
        twist: &TwistData,
        ctx: &Context,
        slot: &mut Option<Measurement>,
    ) {
        let flags = self
            .config
            .flags
            .only_blocks(&[LINEAR_VELOCITY, ANGULAR_VELOCITY]);
        if flags.is_empty() {
            return;
        }
        let r = self.mount.rotation.to_rotation_matrix();
        let t = self.mount.translation.vector;
        let angular = rotate(&r, &twist.angular);
        let linear = rotate(&r, &twist.linear) + t.cross(&ctx.angular_velocity);
        let mut rotated = StateMask::NONE;
        rotated.set_block(
            LINEAR_VELOCITY,
            rotate_flags(&r, flags.block(LINEAR_VELOCITY)),
        );
        rotated.set_block(
            ANGULAR_VELOCITY,
            rotate_flags(&r, flags.block(ANGULAR_VELOCITY)),
        );
        let values = join(&linear, &angular);
        let block = Block {
            kind: MeasurementKind::Twist,
            start: LINEAR_VELOCITY,
            values: &values,
            covariance: &rotate_cov6(&r, &twist.covariance),
        };
        block.write(stamp, rotated, self.config.twist_threshold, ctx, slot);
    }

    /// Acceleration part, into `slot`: `a_b = R a_s − (t × ω) × ω` (centripetal term of the
    /// lever arm).
    fn prepare_acceleration(
        &self,
        stamp: f64,
        linear: &Vector3<f64>,
        covariance: &Matrix3<f64>,
        ctx: &Context,
        slot: &mut Option<Measurement>,
    ) {
        let flags = self.config.flags.only_blocks(&[LINEAR_ACCELERATION]);
        if flags.is_empty() {
            return;
        }
        let r = self.mount.rotation.to_rotation_matrix();
        let t = self.mount.translation.vector;
        let w = ctx.angular_velocity;
        let a = rotate(&r, linear) - t.cross(&w).cross(&w);
        let mut rotated = StateMask::NONE;
        rotated.set_block(
            LINEAR_ACCELERATION,
            rotate_flags(&r, flags.block(LINEAR_ACCELERATION)),
        );
        let block = Block {
            kind: MeasurementKind::Acceleration,
            start: LINEAR_ACCELERATION,
            values: &a,
            covariance: &rotate_cov3(&r, covariance),
        };
        block.write(
            stamp,
            rotated,
            self.config.acceleration_threshold,
            ctx,
            slot,
        );
    }

    /// Linear-acceleration axes (x y z of `base_link`) this sensor measures.
    pub fn measured_acceleration_axes(&self) -> [bool; 3] {
        if self.config.kind != SensorKind::Imu && self.config.kind != SensorKind::Acceleration {
            return [false; 3];
        }
        let r = self.mount.rotation.to_rotation_matrix();
        rotate_flags(&r, self.config.flags.block(LINEAR_ACCELERATION))
    }
}

/// The 6-vector `(a, b)`: a pose's position and angles, a twist's linear and angular parts.
fn join(a: &Vector3<f64>, b: &Vector3<f64>) -> Vector6<f64> {
    Vector6::new(a.x, a.y, a.z, b.x, b.y, b.z)
}

/// A part's values and covariance: a `D`-block of the state from index `start`.
struct Block<'a, const D: usize> {
    kind: MeasurementKind,
    start: usize,
    values: &'a SVector<f64, D>,
    covariance: &'a SMatrix<f64, D, D>,
}

impl<const D: usize> Block<'_, D> {
    /// Writes the measurement of `mask` into `slot`, in place (a measurement is 2 KB: built
    /// where it stays rather than moved through return values), then applies `two_d_mode`.
    fn write(
        &self,
        stamp: f64,
        mask: StateMask,
        threshold: f64,
        ctx: &Context,
        slot: &mut Option<Measurement>,
    ) {
        let m = slot.insert(Measurement::new(
            stamp,
            self.kind,
            StateVector::zeros(),
            StateMatrix::zeros(),
            mask,
        ));
        m.values
            .fixed_rows_mut::<D>(self.start)
            .copy_from(self.values);
        m.covariance
            .fixed_view_mut::<D, D>(self.start, self.start)
            .copy_from(self.covariance);
        m.mahalanobis_threshold = threshold;
        finish(m, ctx);
    }
}

/// Variables pinned by `two_d_mode`: z, roll, pitch, vz, vroll, vpitch, az.
const TWO_D_PINNED: [usize; 7] = [2, 3, 4, 8, 9, 10, 14];

/// Applies `two_d_mode` (robot_localization's `forceTwoD`, plus zeroed cross-covariances of the
/// pinned variables, which robot_localization leaves in place — its issue #937).
fn finish(m: &mut Measurement, ctx: &Context) {
    if !ctx.two_d_mode {
        return;
    }
    for &i in &TWO_D_PINNED {
        m.values[i] = 0.0;
        for j in 0..15 {
            m.covariance[(i, j)] = 0.0;
            m.covariance[(j, i)] = 0.0;
        }
        m.covariance[(i, i)] = 1e-6;
        m.mask.set(i, true);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::ImuData;
    use std::f64::consts::FRAC_PI_2;

    fn ctx() -> Context {
        Context {
            angular_velocity: Vector3::zeros(),
            gravity: 9.80665,
            two_d_mode: false,
        }
    }

    #[test]
    fn flags_follow_the_mount_rotation() {
        // IMU mount of robot_localization's bag 1: yaw −π/2, roll +π/2.
        let r = Rotation3::from_euler_angles(FRAC_PI_2, 0.0, -FRAC_PI_2);
        // IMU x → base −y, IMU y → base z, IMU z → base −x.
        assert_eq!(rotate_flags(&r, [true, false, false]), [false, true, false]);
        assert_eq!(rotate_flags(&r, [false, true, false]), [false, false, true]);
        assert_eq!(rotate_flags(&r, [true, true, false]), [false, true, true]);
    }

    #[test]
    fn nan_spoils_only_what_it_feeds() {
        let r = Rotation3::from_euler_angles(0.0, 0.0, FRAC_PI_2);
        let v = rotate(&r, &Vector3::new(f64::NAN, 1.0, 2.0));
        assert!(v[1].is_nan());
        assert!((v[0] + 1.0).abs() < 1e-12 && (v[2] - 2.0).abs() < 1e-12);
    }

    /// Gravity is removed in the IMU frame, then rotated: a level, resting vehicle with the bag-1
    /// mount reads zero acceleration in base_link.
    #[test]
    fn gravity_removed_before_mount_rotation() {
        let mount_q = UnitQuaternion::from_euler_angles(FRAC_PI_2, 0.0, -FRAC_PI_2);
        let mount = Isometry3::from_parts(Vector3::new(0.0, -0.3, 0.52).into(), mount_q);
        let cfg = SensorConfig::new("imu0", SensorKind::Imu)
            .with_flags(StateMask::of(&[
                crate::StateIndex::Ax,
                crate::StateIndex::Ay,
                crate::StateIndex::Az,
            ]))
            .with_gravity_removal(true);
        let mut s = Sensor::new(cfg, mount, Isometry3::identity());
        // Base level: R_wi = R_wb · R_bi = R_bi.
        let q = mount_q.into_inner();
        let g_imu = mount_q.inverse() * Vector3::new(0.0, 0.0, 9.80665);
        let imu = ImuData {
            orientation: q,
            orientation_covariance: Matrix3::identity(),
            angular_velocity: Vector3::zeros(),
            angular_velocity_covariance: Matrix3::identity(),
            linear_acceleration: g_imu,
            linear_acceleration_covariance: Matrix3::identity() * 0.01,
        };
        let mut p = Prepared::default();
        s.prepare_into(0.0, &Input::Imu(imu), &ctx(), &mut p)
            .unwrap();
        let a = p.parts[2].unwrap().values;
        assert!(a.fixed_rows::<3>(LINEAR_ACCELERATION).norm() < 1e-12);
        // The orientation part gives a level base.
        assert!(p.parts[0].is_none(), "no orientation flags set");
    }
}
