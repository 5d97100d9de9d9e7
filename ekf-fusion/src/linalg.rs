//! Small dense kernels on the top-left `m×m` block of a 15×15 matrix (no allocation). Loops run
//! down columns, which nalgebra stores contiguously.
// Index loops read like the textbook algorithms.
#![allow(clippy::needless_range_loop)]

use crate::state::{StateMatrix, StateVector};

/// A Cholesky factorisation `S = L Lᵀ` of the top-left `m×m` block of a 15×15 matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Cholesky {
    /// `L` in the lower triangle of the top-left `m×m` block, zeros elsewhere.
    l: StateMatrix,
    /// `1 / Lᵢᵢ`, so the solves multiply instead of divide.
    inv_diag: StateVector,
    m: usize,
}

/// Overwrites the lower triangle of the top-left `m×m` block of `l` with its Cholesky factor
/// (only the lower triangle is read) and `inv_diag` with `1 / Lᵢᵢ`.
fn factor_in_place(
    l: &mut StateMatrix,
    inv_diag: &mut StateVector,
    m: usize,
) -> std::result::Result<(), usize> {
    const N: usize = 15;
    let data = l.as_mut_slice();
    for j in 0..m {
        let (left, right) = data.split_at_mut((j + 1) * N);
        let col_j = &mut left[j * N..];
        let d = col_j[j];
        if !(d > 0.0 && d.is_finite()) {
            return Err(j);
        }
        let ljj = d.sqrt();
        let inv = 1.0 / ljj;
        inv_diag[j] = inv;
        col_j[j] = ljj;
        for v in &mut col_j[j + 1..m] {
            *v *= inv;
        }
        // Right-looking update of the trailing columns: S[k.., k] −= L[k, j]·L[k.., j].
        let col_j = &left[j * N..];
        for (k, col_k) in right.chunks_exact_mut(N).enumerate().take(m - j - 1) {
            let k = j + 1 + k;
            let f = col_j[k];
            if f != 0.0 {
                for (a, b) in col_k[k..m].iter_mut().zip(&col_j[k..m]) {
                    *a -= f * b;
                }
            }
        }
    }
    Ok(())
}

impl Cholesky {
    /// Factorises the `m×m` matrix `S` with lower-triangle entries `entry(a, b)`, `a ≥ b`
    /// (`Err(k)` when pivot `k` is not positive and finite).
    pub(crate) fn of(
        m: usize,
        entry: impl Fn(usize, usize) -> f64,
    ) -> std::result::Result<Self, usize> {
        let mut c = Cholesky {
            l: StateMatrix::zeros(),
            inv_diag: StateVector::zeros(),
            m,
        };
        for b in 0..m {
            for a in b..m {
                c.l[(a, b)] = entry(a, b);
            }
        }
        factor_in_place(&mut c.l, &mut c.inv_diag, m)?;
        Ok(c)
    }

    /// `Lₐᵦ` (`a ≥ b`).
    pub(crate) fn l(&self, a: usize, b: usize) -> f64 {
        self.l[(a, b)]
    }

    /// `1 / Lₐₐ`.
    pub(crate) fn inv_diag(&self, a: usize) -> f64 {
        self.inv_diag[a]
    }

    /// Solves `L y = b` in place (first `m` entries).
    pub(crate) fn forward_substitute(&self, b: &mut StateVector) {
        let m = self.m;
        let l = self.l.as_slice();
        let b = b.as_mut_slice();
        for k in 0..m {
            let v = b[k] * self.inv_diag[k];
            b[k] = v;
            let col = &l[k * 15..k * 15 + m];
            for (bi, li) in b[k + 1..m].iter_mut().zip(&col[k + 1..]) {
                *bi -= li * v;
            }
        }
    }
}

/// The 15 columns of a state matrix, each a contiguous array (nalgebra's storage order).
pub(crate) fn columns(m: &StateMatrix) -> &[[f64; 15]] {
    m.as_slice().as_chunks::<15>().0
}

/// The 15 columns of a state matrix, mutable.
pub(crate) fn columns_mut(m: &mut StateMatrix) -> &mut [[f64; 15]] {
    m.as_mut_slice().as_chunks_mut::<15>().0
}

/// `y += a·x` on one column (fixed length: the compiler unrolls and vectorises it).
#[inline(always)]
pub(crate) fn axpy(y: &mut [f64; 15], a: f64, x: &[f64; 15]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

/// Cheap necessary conditions of positive semi-definiteness for a symmetric matrix: every
/// variance non-negative and every correlation within ±1 (up to round-off).
pub(crate) fn has_valid_correlations(p: &StateMatrix) -> bool {
    // Standard deviations, so that the comparison cannot overflow.
    let mut sd = StateVector::zeros();
    for j in 0..15 {
        let pjj = p[(j, j)];
        if pjj.is_nan() || pjj < 0.0 {
            return false;
        }
        sd[j] = pjj.sqrt();
    }
    for j in 0..15 {
        for i in (j + 1)..15 {
            if p[(i, j)].abs() > sd[i] * sd[j] * (1.0 + 1e-9) {
                return false;
            }
        }
    }
    true
}

/// Whether `P + τI` has a Cholesky factor, `τ = 1e-10 · max Pᵢᵢ` (top-left `m×m` block):
/// rejects covariances with an eigenvalue below about `−τ` (round-off on extreme inputs) and
/// accepts singular ones.
pub(crate) fn is_positive_semidefinite(p: &StateMatrix, m: usize) -> bool {
    let scale = (0..m).map(|i| p[(i, i)]).fold(0.0, f64::max);
    let tau = 1e-10 * scale.max(f64::MIN_POSITIVE);
    let mut shifted = *p;
    for i in 0..m {
        shifted[(i, i)] += tau;
    }
    factor_in_place(&mut shifted, &mut StateVector::zeros(), m).is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_factor_and_forward_solve() {
        let a = StateMatrix::from_fn(|i, k| ((i * 3 + k * 5) % 7) as f64 * 0.1);
        let s = a * a.transpose() + StateMatrix::identity();
        for m in [1, 6, 15] {
            let c = Cholesky::of(m, |a, b| s[(a, b)]).unwrap();
            let lower = StateMatrix::from_fn(|i, k| if k <= i && i < m { c.l(i, k) } else { 0.0 });
            let block = |x: &StateMatrix| x.view((0, 0), (m, m)).into_owned();
            assert!(
                (block(&(lower * lower.transpose())) - block(&s))
                    .abs()
                    .max()
                    < 1e-12
            );
            for i in 0..m {
                assert_eq!(c.inv_diag(i), 1.0 / c.l(i, i));
            }
            // L y = b, checked by multiplying back.
            let b = StateVector::from_fn(|i, _| if i < m { 0.3 * i as f64 - 1.0 } else { 0.0 });
            let mut y = b;
            c.forward_substitute(&mut y);
            assert!((lower * y - b).abs().max() < 1e-12);
        }
        assert!(is_positive_semidefinite(&s, 15));
        let mut bad = s;
        bad[(3, 3)] = -1.0;
        assert!(!is_positive_semidefinite(&bad, 15));
        assert_eq!(Cholesky::of(15, |a, b| bad[(a, b)]).err(), Some(3));
    }
}
