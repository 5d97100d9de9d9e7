//! Bicycle models of a car-like vehicle, referenced at the rear axle (REP-103: x forward, y left,
//! heading ψ counter-clockwise; SI units).

use nalgebra::{Vector2, Vector3, Vector5};

use crate::model::{
    AdWorkspace, Coordinates, Integrator, Model, PathSample, PathTracking, TypedModel,
};
use crate::ocp::MAX_DIM;
use crate::scalar::Scalar;
use crate::{Error, error::check_finite};

/// The state of a [`KinematicBicycle`]: the rear axle's planar pose (m, m, rad; REP-103).
/// Converts to and from the model's state vector `[x, y, ψ]` ([`Vector3`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct BicycleState {
    /// Position x (m).
    pub x: f64,
    /// Position y (m).
    pub y: f64,
    /// Heading ψ (rad, counter-clockwise from the x axis).
    pub yaw: f64,
}

impl BicycleState {
    /// The pose `(x, y, yaw)`.
    pub fn new(x: f64, y: f64, yaw: f64) -> Self {
        Self { x, y, yaw }
    }
}

/// The input of a [`KinematicBicycle`]: speed (m/s) and front steering angle (rad). Converts
/// to and from the model's input vector `[v, δ]` ([`Vector2`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct BicycleInput {
    /// Speed v (m/s).
    pub speed: f64,
    /// Front steering angle δ (rad, positive turning left).
    pub steering: f64,
}

/// The state of an [`ActuatedBicycle`]: the pose and the actuators. Converts to and from the
/// model's state vector `[x, y, ψ, v, δ]` ([`Vector5`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct ActuatedState {
    /// Position x (m).
    pub x: f64,
    /// Position y (m).
    pub y: f64,
    /// Heading ψ (rad).
    pub yaw: f64,
    /// Speed v (m/s).
    pub speed: f64,
    /// Front steering angle δ (rad).
    pub steering: f64,
}

/// The input of an [`ActuatedBicycle`]: longitudinal acceleration (m/s²) and steering rate
/// (rad/s). Converts to and from the model's input vector `[a, ω]` ([`Vector2`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct ActuatedInput {
    /// Acceleration a (m/s²).
    pub acceleration: f64,
    /// Steering rate ω (rad/s).
    pub steering_rate: f64,
}

/// `Coordinates` and the nalgebra conversions of a named vector type.
macro_rules! coordinates {
    ($ty:ident, $vec:ident, $dim:literal, [$($field:ident),+]) => {
        impl Coordinates for $ty {
            const DIM: usize = $dim;
            fn write(&self, out: &mut [f64; MAX_DIM]) {
                let v = [$(self.$field),+];
                out[..$dim].copy_from_slice(&v);
            }
            fn read(v: &[f64; MAX_DIM]) -> Self {
                let mut it = v.iter().copied();
                Self { $($field: it.next().unwrap_or(0.0)),+ }
            }
        }
        impl From<$vec<f64>> for $ty {
            fn from(v: $vec<f64>) -> Self {
                let mut it = v.iter().copied();
                Self { $($field: it.next().unwrap_or(0.0)),+ }
            }
        }
        impl From<$ty> for $vec<f64> {
            fn from(s: $ty) -> Self {
                $vec::new($(s.$field),+)
            }
        }
        impl $ty {
            /// As the model's vector (the order of its slices).
            pub fn to_vector(&self) -> $vec<f64> {
                (*self).into()
            }
            /// From the model's vector.
            pub fn from_vector(v: &$vec<f64>) -> Self {
                (*v).into()
            }
        }
    };
}

coordinates!(BicycleState, Vector3, 3, [x, y, yaw]);
coordinates!(BicycleInput, Vector2, 2, [speed, steering]);
coordinates!(ActuatedState, Vector5, 5, [x, y, yaw, speed, steering]);
coordinates!(ActuatedInput, Vector2, 2, [acceleration, steering_rate]);

/// The serialised form of a [`KinematicBicycle`] (validated by [`KinematicBicycle::new`]).
#[cfg(feature = "serde")]
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct KinematicBicycleFields {
    wheelbase: f64,
    #[serde(default)]
    integrator: Integrator,
    #[serde(default)]
    steering_feedforward: bool,
}

#[cfg(feature = "serde")]
impl TryFrom<KinematicBicycleFields> for KinematicBicycle {
    type Error = Error;
    fn try_from(f: KinematicBicycleFields) -> Result<Self, Error> {
        Ok(KinematicBicycle::new(f.wheelbase, f.integrator)?
            .with_steering_feedforward(f.steering_feedforward))
    }
}

#[cfg(feature = "serde")]
impl From<KinematicBicycle> for KinematicBicycleFields {
    fn from(m: KinematicBicycle) -> Self {
        Self {
            wheelbase: m.wheelbase,
            integrator: m.integrator,
            steering_feedforward: m.steering_feedforward,
        }
    }
}

/// The serialised form of an [`ActuatedBicycle`] (validated by its constructors).
#[cfg(feature = "serde")]
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ActuatedBicycleFields {
    wheelbase: f64,
    #[serde(default)]
    integrator: Integrator,
    #[serde(default = "default_stop_deceleration")]
    stop_deceleration: f64,
}

#[cfg(feature = "serde")]
fn default_stop_deceleration() -> f64 {
    1.0
}

#[cfg(feature = "serde")]
impl TryFrom<ActuatedBicycleFields> for ActuatedBicycle {
    type Error = Error;
    fn try_from(f: ActuatedBicycleFields) -> Result<Self, Error> {
        ActuatedBicycle::new(f.wheelbase, f.integrator)?.with_stop_deceleration(f.stop_deceleration)
    }
}

#[cfg(feature = "serde")]
impl From<ActuatedBicycle> for ActuatedBicycleFields {
    fn from(m: ActuatedBicycle) -> Self {
        Self {
            wheelbase: m.wheelbase,
            integrator: m.integrator,
            stop_deceleration: m.stop_deceleration,
        }
    }
}

impl TypedModel for KinematicBicycle {
    type State = BicycleState;
    type Input = BicycleInput;
}

impl TypedModel for ActuatedBicycle {
    type State = ActuatedState;
    type Input = ActuatedInput;
}

fn check_wheelbase(wheelbase: f64) -> Result<(), Error> {
    check_finite("wheelbase", &[wheelbase])?;
    if wheelbase <= 0.0 {
        return Err(Error::Invalid {
            name: "wheelbase",
            value: wheelbase,
            reason: "must be positive",
        });
    }
    Ok(())
}

/// The kinematic bicycle: states `[x, y, ψ]`, inputs `[v, δ]` (speed in m/s, front steering angle
/// in rad), `ẋ = v cos ψ`, `ẏ = v sin ψ`, `ψ̇ = (v / L) tan δ` (NOTES item 2).
///
/// Jacobians are analytic for [`Integrator::Euler`] and by automatic differentiation for
/// [`Integrator::Rk4`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(try_from = "KinematicBicycleFields", into = "KinematicBicycleFields")
)]
pub struct KinematicBicycle {
    wheelbase: f64,
    integrator: Integrator,
    steering_feedforward: bool,
}

impl KinematicBicycle {
    /// A bicycle with wheelbase `wheelbase` (m, > 0).
    ///
    /// # Errors
    /// [`Error::Invalid`] or [`Error::NotFinite`] for a non-positive or non-finite
    /// wheelbase.
    pub fn new(wheelbase: f64, integrator: Integrator) -> Result<Self, Error> {
        check_wheelbase(wheelbase)?;
        Ok(Self {
            wheelbase,
            integrator,
            steering_feedforward: false,
        })
    }
    /// The paper's vehicle: `L = 1 m` (not given in the paper; NOTES), explicit Euler.
    pub fn paper() -> Self {
        Self {
            wheelbase: 1.0,
            integrator: Integrator::Euler,
            steering_feedforward: false,
        }
    }
    /// With `on`, [`PathTracking::path_reference`] asks for the steering `atan(L κ)` that
    /// drives the path's curvature instead of zero steering (the default, NOTES item 4). On the
    /// closed-loop course of `tests/reference_profile.rs` this lowers the largest lateral error
    /// by about 10 % (`docs/nmpc.md`).
    pub fn with_steering_feedforward(mut self, on: bool) -> Self {
        self.steering_feedforward = on;
        self
    }
    /// Whether the reference input carries the curvature's steering.
    pub fn steering_feedforward(&self) -> bool {
        self.steering_feedforward
    }
    /// Wheelbase L (m).
    pub fn wheelbase(&self) -> f64 {
        self.wheelbase
    }
    /// The integrator in use.
    pub fn integrator(&self) -> Integrator {
        self.integrator
    }
}

impl Model for KinematicBicycle {
    fn nx(&self) -> usize {
        3
    }
    fn nu(&self) -> usize {
        2
    }
    fn angle_states(&self) -> &[usize] {
        &[2]
    }
    fn step<T: Scalar>(&self, x: &[T], u: &[T], dt: f64, next: &mut [T]) {
        let (v, delta) = (u[0], u[1]);
        let yaw_rate = v * delta.tan() / T::cst(self.wheelbase);
        let out = self.integrator.integrate([x[0], x[1], x[2]], dt, |s| {
            [v * s[2].cos(), v * s[2].sin(), yaw_rate]
        });
        next[..3].copy_from_slice(&out);
    }
    fn linearize(
        &self,
        x: &[f64],
        u: &[f64],
        dt: f64,
        next: &mut [f64],
        a: &mut [f64],
        b: &mut [f64],
        ws: &mut AdWorkspace,
    ) {
        if self.integrator != Integrator::Euler {
            crate::model::linearize_forward_ad(self, x, u, dt, next, a, b, ws);
            return;
        }
        let (v, delta) = (u[0], u[1]);
        let (s, c) = x[2].sin_cos();
        let t = delta.tan();
        let l = self.wheelbase;
        next[0] = x[0] + dt * v * c;
        next[1] = x[1] + dt * v * s;
        next[2] = x[2] + dt * v * t / l;
        a.copy_from_slice(&[1.0, 0.0, -dt * v * s, 0.0, 1.0, dt * v * c, 0.0, 0.0, 1.0]);
        b.copy_from_slice(&[
            dt * c,
            0.0,
            dt * s,
            0.0,
            dt * t / l,
            dt * v * (1.0 + t * t) / l,
        ]);
    }
    /// Analytic for [`Integrator::Euler`] (the curvature of `v cos ψ`, `v sin ψ` and
    /// `v tan δ / L`), hyper-dual numbers for [`Integrator::Rk4`].
    fn weighted_hessian(
        &self,
        x: &[f64],
        u: &[f64],
        dt: f64,
        w: &[f64],
        out: &mut [f64],
        ws: &mut AdWorkspace,
    ) {
        if self.integrator != Integrator::Euler {
            crate::model::weighted_hessian_forward_ad(self, x, u, dt, w, out, ws);
            return;
        }
        let (v, delta) = (u[0], u[1]);
        let (s, c) = x[2].sin_cos();
        let t = delta.tan();
        let l = self.wheelbase;
        out[..25].fill(0.0);
        out[2 * 5 + 2] = -dt * v * (w[0] * c + w[1] * s);
        let psi_v = dt * (w[1] * c - w[0] * s);
        out[2 * 5 + 3] = psi_v;
        out[3 * 5 + 2] = psi_v;
        let v_delta = w[2] * dt * (1.0 + t * t) / l;
        out[3 * 5 + 4] = v_delta;
        out[4 * 5 + 3] = v_delta;
        out[4 * 5 + 4] = w[2] * dt * v * 2.0 * t * (1.0 + t * t) / l;
    }
    fn stop_input(&self, _x: &[f64], u_prev: &[f64], out: &mut [f64]) {
        out[0] = 0.0;
        out[1] = u_prev[1];
    }
}

impl PathTracking for KinematicBicycle {
    /// Reference state: the path pose; reference input: the path speed and zero steering
    /// (NOTES item 4), or `atan(L κ)` with
    /// [`steering feedforward`](KinematicBicycle::with_steering_feedforward).
    fn path_reference(&self, s: &PathSample, state: &mut [f64], input: &mut [f64]) {
        state.copy_from_slice(&[s.x, s.y, s.psi]);
        let steering = if self.steering_feedforward {
            (self.wheelbase * s.curvature).atan()
        } else {
            0.0
        };
        input.copy_from_slice(&[s.speed, steering]);
    }
    fn pose(&self, x: &[f64]) -> [f64; 3] {
        [x[0], x[1], x[2]]
    }
}

/// The bicycle with its actuators as states: states `[x, y, ψ, v, δ]`, inputs `[a, ω]`
/// (longitudinal acceleration in m/s², steering rate in rad/s): `v̇ = a`, `δ̇ = ω`, the rest as in
/// [`KinematicBicycle`]. Speed and steering limits become (soft) state bounds and the steering
/// rate limit an input bound — closer to the real actuators.
///
/// Jacobians come from automatic differentiation (the default of [`Model::linearize`]).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(try_from = "ActuatedBicycleFields", into = "ActuatedBicycleFields")
)]
pub struct ActuatedBicycle {
    wheelbase: f64,
    integrator: Integrator,
    /// Deceleration used for a controlled stop (m/s², > 0).
    stop_deceleration: f64,
}

impl ActuatedBicycle {
    /// A bicycle with wheelbase `wheelbase` (m, > 0); a controlled stop decelerates at
    /// 1 m/s² (see [`ActuatedBicycle::with_stop_deceleration`]).
    ///
    /// # Errors
    /// [`Error::Invalid`] or [`Error::NotFinite`] for a bad wheelbase.
    pub fn new(wheelbase: f64, integrator: Integrator) -> Result<Self, Error> {
        check_wheelbase(wheelbase)?;
        Ok(Self {
            wheelbase,
            integrator,
            stop_deceleration: 1.0,
        })
    }
    /// Sets the deceleration (m/s², finite, > 0) requested for a controlled stop.
    ///
    /// # Errors
    /// [`Error::Invalid`] for a non-positive or non-finite value.
    pub fn with_stop_deceleration(mut self, decel: f64) -> Result<Self, Error> {
        if !(decel.is_finite() && decel > 0.0) {
            return Err(Error::Invalid {
                name: "stop_deceleration",
                value: decel,
                reason: "must be finite and positive",
            });
        }
        self.stop_deceleration = decel;
        Ok(self)
    }
    /// Wheelbase L (m).
    pub fn wheelbase(&self) -> f64 {
        self.wheelbase
    }
}

impl Model for ActuatedBicycle {
    fn nx(&self) -> usize {
        5
    }
    fn nu(&self) -> usize {
        2
    }
    fn angle_states(&self) -> &[usize] {
        &[2]
    }
    fn step<T: Scalar>(&self, x: &[T], u: &[T], dt: f64, next: &mut [T]) {
        let (acc, omega) = (u[0], u[1]);
        let l = T::cst(self.wheelbase);
        let out = self
            .integrator
            .integrate([x[0], x[1], x[2], x[3], x[4]], dt, |s| {
                [
                    s[3] * s[2].cos(),
                    s[3] * s[2].sin(),
                    s[3] * s[4].tan() / l,
                    acc,
                    omega,
                ]
            });
        next[..5].copy_from_slice(&out);
    }
    fn stop_input(&self, x: &[f64], _u_prev: &[f64], out: &mut [f64]) {
        // Brake towards standstill, keep the wheel still.
        out[0] = if x[3] > 0.0 {
            -self.stop_deceleration
        } else if x[3] < 0.0 {
            self.stop_deceleration
        } else {
            0.0
        };
        out[1] = 0.0;
    }
}

impl PathTracking for ActuatedBicycle {
    /// Reference state: the path pose, the path speed and the steering angle `atan(L κ)` that
    /// drives the path's curvature; reference input: zero acceleration and steering rate.
    fn path_reference(&self, s: &PathSample, state: &mut [f64], input: &mut [f64]) {
        state.copy_from_slice(&[
            s.x,
            s.y,
            s.psi,
            s.speed,
            (self.wheelbase * s.curvature).atan(),
        ]);
        input.copy_from_slice(&[0.0, 0.0]);
    }
    fn pose(&self, x: &[f64]) -> [f64; 3] {
        [x[0], x[1], x[2]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::jacobian_error;

    #[test]
    fn jacobians_match_finite_differences() {
        let x = [0.3, -1.2, 2.5];
        let u = [0.8, -0.35];
        for integ in [Integrator::Euler, Integrator::Rk4] {
            let m = KinematicBicycle::new(1.3, integ).unwrap();
            assert!(jacobian_error(&m, &x, &u, 0.1, 1e-6) < 1e-8, "{integ:?}");
            let m = ActuatedBicycle::new(1.3, integ).unwrap();
            let x5 = [0.3, -1.2, 2.5, 0.7, 0.2];
            assert!(jacobian_error(&m, &x5, &u, 0.1, 1e-6) < 1e-8, "{integ:?}");
        }
    }

    /// `linearize` of a model at `(x, u)`: writes the step and its Jacobians.
    type Linearize<'a> = dyn Fn(&[f64], &[f64], &mut [f64], &mut [f64], &mut [f64]) + 'a;

    #[test]
    fn weighted_hessians_match_finite_differences_of_the_jacobians() {
        // Σ_i w_i ∇²f_i by central differences of the (analytic) Jacobians, for the analytic
        // Euler Hessian and the hyper-dual one (RK4 and the actuated bicycle).
        let w = [0.7, -1.3, 2.1, 0.4, -0.9];
        let check = |m: &Linearize, h: &[f64], x: &[f64], u: &[f64]| {
            let (nx, nu) = (x.len(), u.len());
            let nv = nx + nu;
            let mut worst: f64 = 0.0;
            for d in 0..nv {
                let grad = |s: f64| {
                    let (mut xp, mut up) = (x.to_vec(), u.to_vec());
                    if d < nx {
                        xp[d] += s;
                    } else {
                        up[d - nx] += s;
                    }
                    let (mut n, mut a, mut b) =
                        (vec![0.0; nx], vec![0.0; nx * nx], vec![0.0; nx * nu]);
                    m(&xp, &up, &mut n, &mut a, &mut b);
                    let mut g = vec![0.0; nv];
                    for i in 0..nx {
                        for j in 0..nx {
                            g[j] += w[i] * a[i * nx + j];
                        }
                        for j in 0..nu {
                            g[nx + j] += w[i] * b[i * nu + j];
                        }
                    }
                    g
                };
                let (gp, gm) = (grad(1e-6), grad(-1e-6));
                for e in 0..nv {
                    worst = worst.max(((gp[e] - gm[e]) / 2e-6 - h[e * nv + d]).abs());
                }
            }
            worst
        };
        let u = [0.8, -0.35];
        for integ in [Integrator::Euler, Integrator::Rk4] {
            let m = KinematicBicycle::new(1.3, integ).unwrap();
            let x = [0.3, -1.2, 2.5];
            let mut h = [0.0; 25];
            let mut ws = AdWorkspace::new(3, 2);
            m.weighted_hessian(&x, &u, 0.1, &w[..3], &mut h, &mut ws);
            let lin = |x: &[f64], u: &[f64], n: &mut [f64], a: &mut [f64], b: &mut [f64]| {
                m.linearize(x, u, 0.1, n, a, b, &mut AdWorkspace::new(3, 2))
            };
            assert!(check(&lin, &h, &x, &u) < 1e-7, "{integ:?}");
            let m = ActuatedBicycle::new(1.3, integ).unwrap();
            let x5 = [0.3, -1.2, 2.5, 0.7, 0.2];
            let mut h = [0.0; 49];
            let mut ws = AdWorkspace::new(5, 2);
            m.weighted_hessian(&x5, &u, 0.1, &w, &mut h, &mut ws);
            let lin = |x: &[f64], u: &[f64], n: &mut [f64], a: &mut [f64], b: &mut [f64]| {
                m.linearize(x, u, 0.1, n, a, b, &mut AdWorkspace::new(5, 2))
            };
            assert!(check(&lin, &h, &x5, &u) < 1e-7, "actuated {integ:?}");
        }
    }

    #[test]
    fn constant_steering_follows_a_circle() {
        // Closed form: constant v and δ drive a circle of radius L / tan δ; RK4 at small steps
        // must land on it.
        let m = KinematicBicycle::new(1.0, Integrator::Rk4).unwrap();
        let (v, delta) = (1.0, 0.3_f64);
        let radius = 1.0 / delta.tan();
        let mut x = [0.0, 0.0, 0.0];
        let dt = 0.01;
        for _ in 0..500 {
            let mut n = [0.0; 3];
            m.step(&x, &[v, delta], dt, &mut n);
            x = n;
        }
        let t = 5.0;
        let psi = v * t / radius;
        assert!((x[0] - radius * psi.sin()).abs() < 1e-9);
        assert!((x[1] - radius * (1.0 - psi.cos())).abs() < 1e-9);
        assert!((x[2] - psi).abs() < 1e-12);
    }

    #[test]
    fn named_states_and_inputs_are_the_slices_in_order() {
        // The typed step is the slice step, component by component, and the nalgebra
        // conversions keep the model's order.
        let m = KinematicBicycle::new(1.3, Integrator::Rk4).unwrap();
        let x = BicycleState::new(0.3, -1.2, 2.5);
        let u = BicycleInput {
            speed: 0.8,
            steering: -0.35,
        };
        let mut next = [0.0; 3];
        m.step(&[0.3, -1.2, 2.5], &[0.8, -0.35], 0.1, &mut next);
        let typed = m.step_typed(&x, &u, 0.1);
        assert_eq!([typed.x, typed.y, typed.yaw], next);
        assert_eq!(x.to_vector(), Vector3::new(0.3, -1.2, 2.5));
        assert_eq!(BicycleState::from_vector(&x.to_vector()), x);
        assert_eq!(Vector2::from(u), Vector2::new(0.8, -0.35));
        let a = ActuatedBicycle::new(1.3, Integrator::Euler).unwrap();
        let xa = ActuatedState {
            x: 0.3,
            y: -1.2,
            yaw: 2.5,
            speed: 0.7,
            steering: 0.2,
        };
        let ua = ActuatedInput {
            acceleration: 0.5,
            steering_rate: -0.1,
        };
        let mut next = [0.0; 5];
        a.step(&[0.3, -1.2, 2.5, 0.7, 0.2], &[0.5, -0.1], 0.1, &mut next);
        let typed = a.step_typed(&xa, &ua, 0.1);
        assert_eq!(typed.to_vector(), Vector5::from_row_slice(&next));
        assert_eq!(ActuatedInput::from(Vector2::from(ua)), ua);
    }

    #[test]
    fn rejects_bad_wheelbase() {
        assert!(KinematicBicycle::new(0.0, Integrator::Euler).is_err());
        assert!(KinematicBicycle::new(f64::NAN, Integrator::Euler).is_err());
        assert!(ActuatedBicycle::new(-1.0, Integrator::Euler).is_err());
    }
}
