//! Every Jacobian of the filter against central finite differences of the function it
//! linearises: the propagation Φ against the RK4 mean map, the stereo measurement Jacobians,
//! the inverse-depth triangulation Jacobian, and the OC-EKF constraints.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use msckf::filter::ImuState;
use msckf::filter::measurement::{constrain_measurement, stereo_jacobian};
use msckf::filter::propagation::{ImuInterval, constrain_transition, rk4_step};
use msckf::filter::state::{Matrix15, POS, THETA, VEL};
use msckf::filter::triangulation::inverse_depth_projection;
use nalgebra::{
    Isometry3, Matrix3, SMatrix, Translation3, UnitQuaternion, Vector2, Vector3, Vector4,
};

const EPS: f64 = 1e-6;

fn state() -> ImuState {
    ImuState {
        orientation: UnitQuaternion::from_euler_angles(0.3, -0.4, 1.1),
        gyro_bias: Vector3::new(0.01, -0.02, 0.015),
        velocity: Vector3::new(1.5, -0.7, 0.3),
        accel_bias: Vector3::new(0.1, -0.05, 0.2),
        position: Vector3::new(2.0, -1.0, 0.5),
    }
}

fn input(dt: f64) -> ImuInterval {
    ImuInterval {
        dt,
        gyro0: Vector3::new(0.8, -0.5, 1.2),
        gyro1: Vector3::new(0.9, -0.3, 1.0),
        accel0: Vector3::new(1.0, 2.0, 9.0),
        accel1: Vector3::new(1.5, 1.5, 10.0),
    }
}

/// `a ⊟ b` in the filter's error convention (world-frame rotation error, additive rest).
fn boxminus(a: &ImuState, b: &ImuState) -> SMatrix<f64, 15, 1> {
    let mut d = SMatrix::<f64, 15, 1>::zeros();
    let th = (a.orientation * b.orientation.inverse()).scaled_axis();
    d.fixed_rows_mut::<3>(0).copy_from(&th);
    d.fixed_rows_mut::<3>(3)
        .copy_from(&(a.gyro_bias - b.gyro_bias));
    d.fixed_rows_mut::<3>(6)
        .copy_from(&(a.velocity - b.velocity));
    d.fixed_rows_mut::<3>(9)
        .copy_from(&(a.accel_bias - b.accel_bias));
    d.fixed_rows_mut::<3>(12)
        .copy_from(&(a.position - b.position));
    d
}

fn numeric_phi(x: &ImuState, g: &Vector3<f64>, u: &ImuInterval) -> Matrix15 {
    let mut phi = Matrix15::zeros();
    for i in 0..15 {
        let mut dx = [0.0; 15];
        dx[i] = EPS;
        let (yp, _) = rk4_step(&x.boxplus(&dx), g, u);
        dx[i] = -EPS;
        let (ym, _) = rk4_step(&x.boxplus(&dx), g, u);
        let col = (boxminus(&yp, &ym)) / (2.0 * EPS);
        phi.set_column(i, &col);
    }
    phi
}

#[test]
fn propagation_transition_matches_finite_differences_of_rk4() {
    let g = Vector3::new(0.0, 0.0, -9.81);
    let x = state();
    for dt in [0.005, 0.02] {
        let u = input(dt);
        let (_, phi) = rk4_step(&x, &g, &u);
        let num = numeric_phi(&x, &g, &u);
        let err = (phi - num).abs().max();
        // Finite-difference error ~1e-10; a wrong block would be off by ≥ |a| dt² ~ 1e-4.
        assert!(
            err < 1e-8 * (1.0 + dt * 100.0),
            "dt {dt}: max |Φ − Φ_fd| = {err:e}\n{phi}\n{num}"
        );
        // The non-trivial blocks really are non-zero (the test is not comparing zeros).
        assert!(phi.fixed_view::<3, 3>(VEL, THETA).abs().max() > 1e-3);
        assert!(phi.fixed_view::<3, 3>(POS, 3).abs().max() > 1e-9);
    }
}

#[test]
fn oc_transition_maps_unobservable_subspace_onto_the_next_one() {
    let g = Vector3::new(0.0, 0.0, -9.81);
    let x = state();
    let u = input(0.01);
    let (y, mut phi) = rk4_step(&x, &g, &u);
    // First estimates that differ from the state (as after an update).
    let v_null = x.velocity + Vector3::new(0.02, -0.01, 0.005);
    let p_null = x.position + Vector3::new(-0.03, 0.02, 0.01);
    let unobs = |v: &Vector3<f64>, p: &Vector3<f64>| {
        let e = Vector3::z();
        let mut n = SMatrix::<f64, 15, 1>::zeros();
        n.fixed_rows_mut::<3>(THETA).copy_from(&e);
        n.fixed_rows_mut::<3>(VEL).copy_from(&(-v.cross(&e)));
        n.fixed_rows_mut::<3>(POS).copy_from(&(-p.cross(&e)));
        n
    };
    let before = (phi * unobs(&v_null, &p_null) - unobs(&y.velocity, &y.position)).norm();
    constrain_transition(
        &mut phi,
        &g,
        u.dt,
        &v_null,
        &p_null,
        &y.velocity,
        &y.position,
    );
    let after = (phi * unobs(&v_null, &p_null) - unobs(&y.velocity, &y.position)).norm();
    assert!(
        before > 1e-4,
        "the test needs first estimates that break the constraint"
    );
    assert!(after < 1e-12, "constrained Φ N_k − N_k+1 = {after:e}");
}

fn extrinsics() -> (UnitQuaternion<f64>, Vector3<f64>, Isometry3<f64>) {
    (
        UnitQuaternion::from_euler_angles(-1.55, 0.02, -1.56),
        Vector3::new(-0.02, -0.06, 0.01),
        Isometry3::from_parts(
            Translation3::new(-0.11, 0.0004, -0.0009),
            UnitQuaternion::from_euler_angles(0.001, -0.002, 0.003),
        ),
    )
}

#[test]
fn stereo_measurement_jacobians_match_finite_differences() {
    let (q_bc, p_bc, t10) = extrinsics();
    let q = UnitQuaternion::from_euler_angles(0.1, 0.2, -0.3);
    let p = Vector3::new(0.5, -0.2, 1.0);
    // A point about 4 m in front of cam0.
    let r_wc = (q * q_bc).to_rotation_matrix();
    let pf = p + q * p_bc + r_wc * Vector3::new(0.4, -0.3, 4.0);
    let h = |q: &UnitQuaternion<f64>,
             p: &Vector3<f64>,
             qe: &UnitQuaternion<f64>,
             pe: &Vector3<f64>,
             f: &Vector3<f64>|
     -> Vector4<f64> { sj(q, p, qe, pe, f, &t10).expect("in front").predicted };
    let jac = sj(&q, &p, &q_bc, &p_bc, &pf, &t10).expect("in front");
    let exp = |i: usize, s: f64| UnitQuaternion::from_scaled_axis(Vector3::ith(i, s));
    let mut max_err: f64 = 0.0;
    for i in 0..3 {
        let e = Vector3::ith(i, EPS);
        let cols: [(Vector4<f64>, Vector4<f64>); 5] = [
            (
                (h(&(exp(i, EPS) * q), &p, &q_bc, &p_bc, &pf)
                    - h(&(exp(i, -EPS) * q), &p, &q_bc, &p_bc, &pf))
                    / (2.0 * EPS),
                jac.h_theta.column(i).into_owned(),
            ),
            (
                (h(&q, &(p + e), &q_bc, &p_bc, &pf) - h(&q, &(p - e), &q_bc, &p_bc, &pf))
                    / (2.0 * EPS),
                jac.h_position.column(i).into_owned(),
            ),
            (
                (h(&q, &p, &q_bc, &p_bc, &(pf + e)) - h(&q, &p, &q_bc, &p_bc, &(pf - e)))
                    / (2.0 * EPS),
                jac.h_feature.column(i).into_owned(),
            ),
            (
                (h(&q, &p, &(exp(i, EPS) * q_bc), &p_bc, &pf)
                    - h(&q, &p, &(exp(i, -EPS) * q_bc), &p_bc, &pf))
                    / (2.0 * EPS),
                jac.h_ext_theta.column(i).into_owned(),
            ),
            (
                (h(&q, &p, &q_bc, &(p_bc + e), &pf) - h(&q, &p, &q_bc, &(p_bc - e), &pf))
                    / (2.0 * EPS),
                jac.h_ext_position.column(i).into_owned(),
            ),
        ];
        for (num, ana) in cols {
            assert!(ana.norm() > 1e-3, "a Jacobian column is unexpectedly zero");
            max_err = max_err.max((num - ana).abs().max());
        }
    }
    assert!(max_err < 1e-8, "max |H − H_fd| = {max_err:e}");
}

#[test]
fn oc_measurement_jacobian_annihilates_unobservable_directions() {
    let (q_bc, p_bc, t10) = extrinsics();
    let q = UnitQuaternion::from_euler_angles(0.1, 0.2, -0.3);
    let p = Vector3::new(0.5, -0.2, 1.0);
    let pf = p + q * p_bc + (q * q_bc) * Vector3::new(0.4, -0.3, 4.0);
    let p_null = p + Vector3::new(0.05, -0.04, 0.02);
    let mut jac = stereo_jacobian(
        &q.to_rotation_matrix().into_inner(),
        &p,
        &q_bc.to_rotation_matrix().into_inner(),
        &p_bc,
        &t10.rotation.to_rotation_matrix().into_inner(),
        &t10.translation.vector,
        &pf,
    )
    .expect("in front");
    let e = Vector3::z();
    let u_th = e;
    let u_p = -p_null.cross(&e);
    let u_f = -pf.cross(&e);
    let yaw = |j: &msckf::filter::measurement::StereoJacobian| {
        (j.h_theta * u_th + j.h_position * u_p + j.h_feature * u_f).norm()
    };
    let before = yaw(&jac);
    constrain_measurement(&mut jac, &e, &pf, &p_null);
    let after = yaw(&jac);
    let translation = (jac.h_position + jac.h_feature).norm();
    assert!(
        before > 1e-4,
        "the first estimate must break the constraint for this test"
    );
    assert!(
        after < 1e-12 && translation < 1e-15,
        "yaw {after:e}, translation {translation:e}"
    );
}

#[test]
fn inverse_depth_projection_jacobian_matches_finite_differences() {
    let r = UnitQuaternion::from_euler_angles(0.05, -0.1, 0.2)
        .to_rotation_matrix()
        .into_inner();
    let t = Vector3::new(0.3, -0.1, 0.05);
    let x = Vector3::new(0.1, -0.2, 0.25);
    let (_, j) = inverse_depth_projection(&r, &t, &x).expect("in front");
    let f = |x: &Vector3<f64>| -> Vector2<f64> {
        inverse_depth_projection(&r, &t, x).expect("in front").0
    };
    for i in 0..3 {
        let e = Vector3::ith(i, EPS);
        let num = (f(&(x + e)) - f(&(x - e))) / (2.0 * EPS);
        let err = (num - j.column(i)).abs().max();
        assert!(err < 1e-9, "column {i}: {err:e}");
    }
    // Behind the camera there is no projection.
    let behind: Matrix3<f64> = -Matrix3::identity();
    assert!(inverse_depth_projection(&behind, &Vector3::zeros(), &x).is_none());
}

/// The measurement model with quaternion arguments.
fn sj(
    q: &UnitQuaternion<f64>,
    p: &Vector3<f64>,
    qe: &UnitQuaternion<f64>,
    pe: &Vector3<f64>,
    f: &Vector3<f64>,
    t10: &Isometry3<f64>,
) -> Option<msckf::filter::measurement::StereoJacobian> {
    stereo_jacobian(
        &q.to_rotation_matrix().into_inner(),
        p,
        &qe.to_rotation_matrix().into_inner(),
        pe,
        &t10.rotation.to_rotation_matrix().into_inner(),
        &t10.translation.vector,
        f,
    )
}

/// A filter whose covariance has rotation–velocity–position cross terms: initialised at
/// [`state`] and propagated through a second of turning, accelerating IMU samples.
fn propagated_filter() -> msckf::Msckf {
    use msckf::ImuSample;
    use msckf::filter::{Msckf, MsckfConfig};
    let mut f = Msckf::new(MsckfConfig::default()).expect("default config");
    f.initialize(0.0, state()).expect("finite state");
    for k in 1..=200 {
        let t = k as f64 * 0.005;
        let s = ImuSample::new(
            t,
            Vector3::new(0.3 * t.sin(), -0.2, 0.6),
            Vector3::new(1.0 + t, -0.5, 9.7),
        );
        f.process_imu(&s).expect("valid sample");
    }
    f.propagate_buffered();
    f
}

#[test]
fn pose_covariance_is_the_position_then_rotation_blocks() {
    let f = propagated_filter();
    let p = f.imu_covariance();
    let c = f.pose_covariance();
    // The same quantity through the error convention: δpose = (δp, δθ) as a selection of the
    // 15-d error state, and Σ = S P Sᵀ.
    let mut s = SMatrix::<f64, 6, 15>::zeros();
    s.fixed_view_mut::<3, 3>(0, POS)
        .copy_from(&Matrix3::identity());
    s.fixed_view_mut::<3, 3>(3, THETA)
        .copy_from(&Matrix3::identity());
    let expected = s * p * s.transpose();
    assert!(
        expected[(0, 3)].abs() > 0.0,
        "the run must build cross terms"
    );
    assert!((c - expected).abs().max() < 1e-18, "{c} vs {expected}");
}

#[test]
fn body_velocity_covariance_matches_finite_differences() {
    let f = propagated_filter();
    let x = *f.state();
    let body_velocity = |s: &ImuState| s.orientation.inverse_transform_vector(&s.velocity);
    assert!((f.body_velocity() - body_velocity(&x)).norm() < 1e-15);
    // Jacobian of v_b over the whole 15-d error state by central differences of boxplus.
    let mut j = SMatrix::<f64, 3, 15>::zeros();
    for i in 0..15 {
        let mut plus = [0.0; 15];
        let mut minus = [0.0; 15];
        plus[i] = EPS;
        minus[i] = -EPS;
        let d =
            (body_velocity(&x.boxplus(&plus)) - body_velocity(&x.boxplus(&minus))) / (2.0 * EPS);
        j.set_column(i, &d);
    }
    assert!(
        j.fixed_columns::<3>(THETA).abs().max() > 0.1,
        "rotation must matter"
    );
    assert!(j.fixed_columns::<3>(VEL).abs().max() > 0.1);
    let expected = j * f.imu_covariance() * j.transpose();
    let got = f.body_velocity_covariance();
    let scale = expected.abs().max();
    assert!(
        (got - expected).abs().max() < 1e-7 * scale,
        "{got} vs {expected}"
    );
}
