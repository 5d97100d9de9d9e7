//! The stereo measurement model of one feature in one clone (paper eqs. 19–21) and its
//! Jacobians, with the OC-EKF modification of `H` (Hesch et al. 2014).
//!
//! With the clone pose `(R_wb, p_wb)`, body–cam0 extrinsics `(R_bc, p_bc)` and cam0 → cam1
//! transform `(R_10, t_10)`:
//!
//! ```text
//! p_b  = R_wbᵀ (p_f − p_wb)      p_c0 = R_bcᵀ (p_b − p_bc)      p_c1 = R_10 p_c0 + t_10
//! z    = (x_c0/z_c0, y_c0/z_c0, x_c1/z_c1, y_c1/z_c1)
//! ∂p_c0/∂δθ = R_bcᵀ R_wbᵀ [p_f − p_wb]×    ∂p_c0/∂δp = −R_bcᵀ R_wbᵀ    ∂p_c0/∂p_f = R_bcᵀ R_wbᵀ
//! ∂p_c0/∂δθ_e = R_bcᵀ [p_b − p_bc]×       ∂p_c0/∂δp_e = −R_bcᵀ
//! ```

use super::state::skew;
use nalgebra::{Matrix2x3, Matrix3, Matrix4x3, SMatrix, Vector3, Vector4};

/// Residual and Jacobians of one stereo observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoJacobian {
    /// Predicted measurement `(u0, v0, u1, v1)`.
    pub predicted: Vector4<f64>,
    /// With respect to the clone's orientation error (world frame).
    pub h_theta: Matrix4x3<f64>,
    /// With respect to the clone's position error.
    pub h_position: Matrix4x3<f64>,
    /// With respect to the feature position.
    pub h_feature: Matrix4x3<f64>,
    /// With respect to the extrinsic rotation error (body frame).
    pub h_ext_theta: Matrix4x3<f64>,
    /// With respect to the extrinsic translation error (body frame).
    pub h_ext_position: Matrix4x3<f64>,
}

fn projection_jacobian(p: &Vector3<f64>) -> Matrix2x3<f64> {
    let iz = 1.0 / p.z;
    Matrix2x3::new(iz, 0.0, -p.x * iz * iz, 0.0, iz, -p.y * iz * iz)
}

/// Prediction and Jacobians of the stereo observation of the world point `p_f` from the clone
/// `(r_wb, p_wb)` (rotation matrices: `r_bc` of the body–cam0 extrinsics, `r_10`/`t_10` of
/// cam0 → cam1). `None` when the point is not in front of both cameras (depth ≤ 1e-6 m).
pub fn stereo_jacobian(
    r_wb: &Matrix3<f64>,
    p_wb: &Vector3<f64>,
    r_bc: &Matrix3<f64>,
    p_bc: &Vector3<f64>,
    r_10: &Matrix3<f64>,
    t_10: &Vector3<f64>,
    p_f: &Vector3<f64>,
) -> Option<StereoJacobian> {
    let d = p_f - p_wb;
    let p_b = r_wb.tr_mul(&d);
    let e = p_b - p_bc;
    let p_c0 = r_bc.tr_mul(&e);
    let p_c1 = r_10 * p_c0 + t_10;
    if !(p_c0.z > 1e-6 && p_c1.z > 1e-6) {
        return None;
    }
    // Stacked 4×3 projection Jacobian w.r.t. p_c0: [∂π(p_c0); ∂π(p_c1) R_10].
    let mut jp = Matrix4x3::zeros();
    jp.fixed_view_mut::<2, 3>(0, 0)
        .copy_from(&projection_jacobian(&p_c0));
    jp.fixed_view_mut::<2, 3>(2, 0)
        .copy_from(&(projection_jacobian(&p_c1) * r_10));
    // ∂p_c0/∂p_f = R_bcᵀ R_wbᵀ; ∂p_c0/∂δθ_e = R_bcᵀ [p_b − p_bc]×.
    let j_cb = jp * r_bc.transpose();
    let h_feature = j_cb * r_wb.transpose();
    Some(StereoJacobian {
        predicted: Vector4::new(
            p_c0.x / p_c0.z,
            p_c0.y / p_c0.z,
            p_c1.x / p_c1.z,
            p_c1.y / p_c1.z,
        ),
        h_theta: h_feature * skew(&d),
        h_position: -h_feature,
        h_feature,
        h_ext_theta: j_cb * skew(&e),
        h_ext_position: -j_cb,
    })
}

/// OC-EKF modification of one clone's measurement Jacobian: the smallest change of
/// `A = [H_θ H_p]` with `A u = 0` for the yaw direction of the unobservable subspace at the
/// clone's first-estimate position, `u = (e_g, (p_f − p_null) × e_g)` with `e_g` the gravity
/// direction; then `H_f = −H_p` so that global translation stays unobservable too.
pub fn constrain_measurement(
    jac: &mut StereoJacobian,
    gravity_dir: &Vector3<f64>,
    p_f: &Vector3<f64>,
    p_null: &Vector3<f64>,
) {
    let mut u = SMatrix::<f64, 6, 1>::zeros();
    u.fixed_rows_mut::<3>(0).copy_from(gravity_dir);
    u.fixed_rows_mut::<3>(3)
        .copy_from(&(p_f - p_null).cross(gravity_dir));
    let uu = u.norm_squared();
    if uu <= 0.0 {
        return;
    }
    let mut a = SMatrix::<f64, 4, 6>::zeros();
    a.fixed_view_mut::<4, 3>(0, 0).copy_from(&jac.h_theta);
    a.fixed_view_mut::<4, 3>(0, 3).copy_from(&jac.h_position);
    let au = a * u;
    a -= au * (u.transpose() / uu);
    jac.h_theta = a.fixed_view::<4, 3>(0, 0).into_owned();
    jac.h_position = a.fixed_view::<4, 3>(0, 3).into_owned();
    jac.h_feature = -jac.h_position;
}
