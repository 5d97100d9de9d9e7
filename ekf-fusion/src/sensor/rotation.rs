//! Rotating flags, vectors and covariances from a sensor's frame into the filter's, with a
//! non-finite input component spoiling only the outputs it feeds.

use nalgebra::{Matrix3, Matrix6, Quaternion, Rotation3, SMatrix, UnitQuaternion, Vector3};

pub(super) fn unit(q: &Quaternion<f64>) -> Option<UnitQuaternion<f64>> {
    let n = q.norm();
    if n.is_finite() && n > 1e-12 {
        Some(UnitQuaternion::from_quaternion(*q))
    } else {
        None
    }
}

pub(super) fn block_diag(a: &Matrix3<f64>, b: &Matrix3<f64>) -> Matrix6<f64> {
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(a);
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(b);
    m
}

/// `|R_ij| ≥ 1e-6`: target axis `i` depends on source axis `j`.
pub(super) fn feeds(r: &Rotation3<f64>, i: usize, j: usize) -> bool {
    r[(i, j)].abs() >= 1e-6
}

/// Rotates sensor flags into the target frame (robot_localization's mask rotation).
pub(super) fn rotate_flags(r: &Rotation3<f64>, flags: [bool; 3]) -> [bool; 3] {
    let mut out = [false; 3];
    for (i, o) in out.iter_mut().enumerate() {
        *o = (0..3).any(|j| flags[j] && feeds(r, i, j));
    }
    out
}

/// `R v`, with a non-finite input component spoiling only the outputs it feeds.
pub(super) fn rotate(r: &Rotation3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
    if all_finite(v.as_slice()) {
        // The usual input: nothing to clean or spoil.
        return if is_identity(r) { *v } else { r * v };
    }
    let clean = v.map(|c| if c.is_finite() { c } else { 0.0 });
    let mut out = r * clean;
    for i in 0..3 {
        if (0..3).any(|j| !v[j].is_finite() && feeds(r, i, j)) {
            out[i] = f64::NAN;
        }
    }
    out
}

/// `R C Rᵀ` for a 3×3 covariance (see [`rotate_cov`]).
pub(super) fn rotate_cov3(r: &Rotation3<f64>, c: &Matrix3<f64>) -> Matrix3<f64> {
    rotate_cov(is_identity(r), r.matrix(), c)
}

/// `R₆ C R₆ᵀ`, `R₆ = diag(R, R)`, for a 6×6 (pose or twist) covariance (see [`rotate_cov`]).
pub(super) fn rotate_cov6(r: &Rotation3<f64>, c: &Matrix6<f64>) -> Matrix6<f64> {
    rotate_cov(is_identity(r), &block_diag(r.matrix(), r.matrix()), c)
}

/// `R C Rᵀ` with non-finite entries: a row or column of `C` holding one spoils (NaN) the variance
/// of every output it feeds (`|Rᵢₖ| ≥ 1e-6`), the rest is rotated as if it were 0. `identity`
/// (`R` exactly the identity) skips the products of an all-finite `C`, bit for bit the same.
fn rotate_cov<const D: usize>(
    identity: bool,
    rr: &SMatrix<f64, D, D>,
    c: &SMatrix<f64, D, D>,
) -> SMatrix<f64, D, D> {
    if all_finite(c.as_slice()) {
        // The usual input: nothing to clean or spoil.
        return if identity {
            *c
        } else {
            rr * c * rr.transpose()
        };
    }
    let bad: [bool; D] =
        std::array::from_fn(|k| (0..D).any(|l| !c[(k, l)].is_finite() || !c[(l, k)].is_finite()));
    let clean = c.map(|v| if v.is_finite() { v } else { 0.0 });
    let mut out = rr * clean * rr.transpose();
    for i in 0..D {
        if (0..D).any(|k| bad[k] && rr[(i, k)].abs() >= 1e-6) {
            out[(i, i)] = f64::NAN;
        }
    }
    out
}

/// Whether every entry is finite (one pass, no chain of dependent tests).
fn all_finite(v: &[f64]) -> bool {
    v.iter().fold(true, |ok, x| ok & x.is_finite())
}

/// Whether `r` is exactly the identity (a sensor mounted in `base_link`'s axes, the usual case):
/// the rotations above then reduce to their result without the products, bit for bit.
fn is_identity(r: &Rotation3<f64>) -> bool {
    *r.matrix() == Matrix3::identity()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The identity's shortcut gives what the products give, bit for bit, NaN marking included.
    #[test]
    fn identity_shortcut_equals_the_products() {
        let mut c6 = Matrix6::from_fn(|i, j| {
            0.1 * (i + 2 * j) as f64 - 0.3 + if i == j { 1.0 } else { 0.0 }
        });
        c6[(2, 4)] = f64::INFINITY;
        c6[(5, 5)] = f64::NAN;
        let clean = c6.map(|v| if v.is_finite() { v } else { 0.0 });
        let rr = Matrix6::<f64>::identity();
        let mut want: Matrix6<f64> = rr * clean * rr.transpose();
        for i in [2, 4, 5] {
            want[(i, i)] = f64::NAN;
        }
        let got = rotate_cov6(&Rotation3::identity(), &c6);
        let same = |a: f64, b: f64| a == b || (a.is_nan() && b.is_nan());
        assert!(
            got.iter().zip(want.iter()).all(|(a, b)| same(*a, *b)),
            "{got} vs {want}"
        );
        let mut c3 = c6.fixed_view::<3, 3>(0, 0).into_owned();
        c3[(0, 2)] = f64::NEG_INFINITY;
        let clean3 = c3.map(|v| if v.is_finite() { v } else { 0.0 });
        let mut want3 = clean3;
        want3[(0, 0)] = f64::NAN;
        want3[(2, 2)] = f64::NAN;
        let got3 = rotate_cov3(&Rotation3::identity(), &c3);
        assert!(got3.iter().zip(want3.iter()).all(|(a, b)| same(*a, *b)));
        let v = Vector3::new(1.0, f64::INFINITY, -2.0);
        let r = rotate(&Rotation3::identity(), &v);
        assert_eq!((r[0], r[2]), (1.0, -2.0));
        assert!(r[1].is_nan());
    }
}
