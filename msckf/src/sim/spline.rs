//! Smooth ground-truth trajectories: uniform cubic B-splines on position and on ZYX Euler
//! angles, with analytic velocity, acceleration and body angular rate.

use crate::error::SimulationError;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Pose and derivatives of the body at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    /// Body position in the world, m.
    pub position: Vector3<f64>,
    /// Velocity in the world, m/s.
    pub velocity: Vector3<f64>,
    /// Acceleration in the world, m/s².
    pub acceleration: Vector3<f64>,
    /// `R_wb`, world-from-body.
    pub orientation: UnitQuaternion<f64>,
    /// Angular rate in the body frame, rad/s.
    pub angular_velocity: Vector3<f64>,
}

/// A uniform cubic B-spline trajectory. Control points `P_i` (position) and `E_i = (roll,
/// pitch, yaw)` are spaced `knot_spacing` seconds apart; the orientation is
/// `R_wb = Rz(yaw) Ry(pitch) Rx(roll) · body_offset`. The spline approximates (does not
/// interpolate) the control points and is C² in position and angles.
#[derive(Debug, Clone, PartialEq)]
pub struct BSplineTrajectory {
    start_time: f64,
    knot_spacing: f64,
    positions: Vec<Vector3<f64>>,
    angles: Vec<Vector3<f64>>,
    body_offset: UnitQuaternion<f64>,
}

fn basis(u: f64) -> ([f64; 4], [f64; 4], [f64; 4]) {
    let u2 = u * u;
    let u3 = u2 * u;
    let w = 1.0 - u;
    (
        [
            w * w * w / 6.0,
            (3.0 * u3 - 6.0 * u2 + 4.0) / 6.0,
            (-3.0 * u3 + 3.0 * u2 + 3.0 * u + 1.0) / 6.0,
            u3 / 6.0,
        ],
        [
            -w * w / 2.0,
            (3.0 * u2 - 4.0 * u) / 2.0,
            (-3.0 * u2 + 2.0 * u + 1.0) / 2.0,
            u2 / 2.0,
        ],
        [w, 3.0 * u - 2.0, -3.0 * u + 1.0, u],
    )
}

impl BSplineTrajectory {
    /// A spline from control points (at least 4, equally many positions and angles).
    ///
    /// # Errors
    /// [`SimulationError::InvalidParameter`] for too few or mismatched control points, a non-positive
    /// spacing or non-finite values.
    pub fn new(
        start_time: f64,
        knot_spacing: f64,
        positions: Vec<Vector3<f64>>,
        angles: Vec<Vector3<f64>>,
        body_offset: UnitQuaternion<f64>,
    ) -> Result<Self, SimulationError> {
        if positions.len() < 4 || positions.len() != angles.len() {
            return Err(SimulationError::InvalidParameter {
                name: "control points",
                value: positions.len() as f64,
                reason: "need at least 4, as many angles as positions",
            });
        }
        if !(knot_spacing > 0.0 && knot_spacing.is_finite() && start_time.is_finite()) {
            return Err(SimulationError::InvalidParameter {
                name: "knot_spacing",
                value: knot_spacing,
                reason: "must be finite and positive",
            });
        }
        if positions
            .iter()
            .chain(angles.iter())
            .any(|v| !v.iter().all(|x| x.is_finite()))
        {
            return Err(SimulationError::InvalidParameter {
                name: "control points",
                value: f64::NAN,
                reason: "must be finite",
            });
        }
        Ok(Self {
            start_time,
            knot_spacing,
            positions,
            angles,
            body_offset,
        })
    }

    /// A spline whose control points are the poses of a TUM trajectory (`t x y z qx qy qz qw`
    /// per line, `#` comments), resampled by linear interpolation (slerp for rotations) onto a
    /// uniform grid of the median sample spacing. The spline is defined from the second to the
    /// second-to-last resampled time.
    ///
    /// # Errors
    /// [`SimulationError::BadTum`] for unparsable lines, fewer than 4 poses or non-increasing times.
    pub fn from_tum(text: &str) -> Result<Self, SimulationError> {
        let mut poses: Vec<(f64, Vector3<f64>, UnitQuaternion<f64>)> = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let l = line.trim();
            if l.is_empty() || l.starts_with('#') {
                continue;
            }
            let vals: Result<Vec<f64>, _> = l.split_whitespace().map(str::parse::<f64>).collect();
            let vals = vals.map_err(|e| SimulationError::BadTum {
                line: i + 1,
                reason: e.to_string(),
            })?;
            if vals.len() != 8 || vals.iter().any(|v| !v.is_finite()) {
                return Err(SimulationError::BadTum {
                    line: i + 1,
                    reason: "expected 8 finite numbers: t x y z qx qy qz qw".into(),
                });
            }
            let q = nalgebra::Quaternion::new(vals[7], vals[4], vals[5], vals[6]);
            if q.norm() < 1e-9 {
                return Err(SimulationError::BadTum {
                    line: i + 1,
                    reason: "zero quaternion".into(),
                });
            }
            if let Some(last) = poses.last()
                && vals[0] <= last.0
            {
                return Err(SimulationError::BadTum {
                    line: i + 1,
                    reason: "timestamps must increase".into(),
                });
            }
            poses.push((
                vals[0],
                Vector3::new(vals[1], vals[2], vals[3]),
                UnitQuaternion::from_quaternion(q),
            ));
        }
        if poses.len() < 4 {
            return Err(SimulationError::BadTum {
                line: 0,
                reason: format!("need at least 4 poses, got {}", poses.len()),
            });
        }
        let mut dts: Vec<f64> = poses.windows(2).map(|w| w[1].0 - w[0].0).collect();
        dts.sort_by(f64::total_cmp);
        let dt = dts[dts.len() / 2];
        let t0 = poses[0].0;
        let t_end = poses[poses.len() - 1].0;
        let span = ((t_end - t0) / dt).floor();
        if span.is_nan() || span >= 1e7 {
            return Err(SimulationError::BadTum {
                line: 0,
                reason: format!("{span} resampled poses (median spacing {dt} s) is too many"),
            });
        }
        let n = span as usize + 1;
        let mut positions = Vec::with_capacity(n);
        let mut angles: Vec<Vector3<f64>> = Vec::with_capacity(n);
        let mut j = 0;
        for k in 0..n {
            let t = t0 + k as f64 * dt;
            while j + 2 < poses.len() && poses[j + 1].0 < t {
                j += 1;
            }
            let (ta, pa, qa) = poses[j];
            let (tb, pb, qb) = poses[j + 1];
            let f = ((t - ta) / (tb - ta)).clamp(0.0, 1.0);
            positions.push(pa + (pb - pa) * f);
            let q = qa.try_slerp(&qb, f, 1e-12).unwrap_or(qa);
            let (r, p, y) = q.euler_angles();
            let mut e = Vector3::new(r, p, y);
            if let Some(prev) = angles.last() {
                // Unwrap roll and yaw.
                for i in [0, 2] {
                    let tau = std::f64::consts::TAU;
                    e[i] += ((prev[i] - e[i]) / tau).round() * tau;
                }
            }
            angles.push(e);
        }
        // The spline value at the start of segment i is (P_i + 4 P_{i+1} + P_{i+2}) / 6, centred
        // on P_{i+1}: start one sample late so that control point k sits at time t0 + k dt.
        Self::new(t0 + dt, dt, positions, angles, UnitQuaternion::identity())
    }

    /// Time range `[start, end]` where the spline is defined, s.
    pub fn time_range(&self) -> (f64, f64) {
        (
            self.start_time,
            self.start_time + (self.positions.len() - 3) as f64 * self.knot_spacing,
        )
    }

    /// Pose and derivatives at `t` (clamped to [`BSplineTrajectory::time_range`]).
    pub fn kinematics(&self, t: f64) -> Kinematics {
        let (t0, t1) = self.time_range();
        let t = t.clamp(t0, t1);
        let s = (t - t0) / self.knot_spacing;
        let seg = (s.floor() as usize).min(self.positions.len() - 4);
        let u = s - seg as f64;
        let (b, db, ddb) = basis(u);
        let h = self.knot_spacing;
        let mut p = Vector3::zeros();
        let mut v = Vector3::zeros();
        let mut a = Vector3::zeros();
        let mut e = Vector3::zeros();
        let mut de = Vector3::zeros();
        for k in 0..4 {
            let cp = &self.positions[seg + k];
            let ce = &self.angles[seg + k];
            p += cp * b[k];
            v += cp * (db[k] / h);
            a += cp * (ddb[k] / (h * h));
            e += ce * b[k];
            de += ce * (db[k] / h);
        }
        let (roll, pitch, yaw) = (e.x, e.y, e.z);
        let r_e = Rotation3::from_euler_angles(roll, pitch, yaw);
        let (sr, cr) = roll.sin_cos();
        let (sp, cp) = pitch.sin_cos();
        // Body rates of R = Rz(ψ) Ry(θ) Rx(φ).
        let w_e = Vector3::new(
            de.x - sp * de.z,
            cr * de.y + sr * cp * de.z,
            -sr * de.y + cr * cp * de.z,
        );
        let off: Matrix3<f64> = self.body_offset.to_rotation_matrix().into_inner();
        let q = UnitQuaternion::from_rotation_matrix(&r_e) * self.body_offset;
        Kinematics {
            position: p,
            velocity: v,
            acceleration: a,
            orientation: q,
            angular_velocity: off.transpose() * w_e,
        }
    }
}
