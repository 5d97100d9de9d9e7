//! Small dense kernels for the filter (no allocation): a Cholesky factorisation of an `m×m`
//! matrix packed row by row, and column updates of 15×15 matrices, whose columns nalgebra stores
//! contiguously.
// Index loops read like the textbook algorithms.
#![allow(clippy::needless_range_loop)]

use crate::state::{StateMatrix, StateVector};

/// Index of `Lᵢₖ` (`k ≤ i`) in a lower triangle packed row by row.
const fn packed(i: usize, k: usize) -> usize {
    i * (i + 1) / 2 + k
}

/// Entries of a packed 15×15 lower triangle.
const PACKED: usize = packed(15, 0);

/// A Cholesky factorisation `S = L Lᵀ` of an `m×m` matrix, `m ≤ 15`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Cholesky {
    /// `L`'s lower triangle, packed row by row ([`packed`]).
    l: [f64; PACKED],
    /// `1 / Lᵢᵢ`, so the solves multiply instead of divide.
    inv_diag: [f64; 15],
    m: usize,
}

/// Overwrites the packed lower triangle `l` of an `m×m` symmetric matrix with its Cholesky
/// factor and `inv_diag` with `1 / Lᵢᵢ` (`Err(i)` when pivot `i` is not positive and finite).
/// Dispatches to a version for each size, whose loops the compiler unrolls.
fn factor_packed(
    l: &mut [f64; PACKED],
    inv_diag: &mut [f64; 15],
    m: usize,
) -> std::result::Result<(), usize> {
    macro_rules! sizes {
        ($($n:literal)*) => {
            match m {
                $($n => factor_sized::<$n>(l, inv_diag),)*
                _ => factor_sized::<15>(l, inv_diag),
            }
        };
    }
    sizes!(0 1 2 3 4 5 6 7 8 9 10 11 12 13 14)
}

/// [`factor_packed`] for `m = M`, row by row (Cholesky–Banachiewicz: each entry is one dot
/// product of two contiguous row prefixes).
fn factor_sized<const M: usize>(
    l: &mut [f64; PACKED],
    inv_diag: &mut [f64; 15],
) -> std::result::Result<(), usize> {
    for i in 0..M {
        for j in 0..i {
            let mut dot = 0.0;
            for k in 0..j {
                dot += l[packed(i, k)] * l[packed(j, k)];
            }
            l[packed(i, j)] = (l[packed(i, j)] - dot) * inv_diag[j];
        }
        let mut dot = 0.0;
        for k in 0..i {
            dot += l[packed(i, k)] * l[packed(i, k)];
        }
        let d = l[packed(i, i)] - dot;
        if !(d > 0.0 && d.is_finite()) {
            return Err(i);
        }
        let lii = d.sqrt();
        l[packed(i, i)] = lii;
        inv_diag[i] = 1.0 / lii;
    }
    Ok(())
}

impl Cholesky {
    /// Factorises the `m×m` matrix `S` with lower-triangle entries `entry(a, b)`, `a ≥ b`
    /// (`Err(k)` when pivot `k` is not positive and finite).
    #[inline]
    pub(crate) fn of(
        m: usize,
        entry: impl Fn(usize, usize) -> f64,
    ) -> std::result::Result<Self, usize> {
        let mut c = Self::new();
        c.factor(m, entry)?;
        Ok(c)
    }

    /// An empty factorisation, to be filled by [`Cholesky::factor`].
    pub(crate) fn new() -> Self {
        Cholesky {
            l: [0.0; PACKED],
            inv_diag: [0.0; 15],
            m: 0,
        }
    }

    /// [`Cholesky::of`] in place (a filter keeps one, so no correction zeroes or moves its
    /// 1 KB). On `Err` the factor is unusable until the next success.
    #[inline]
    pub(crate) fn factor(
        &mut self,
        m: usize,
        entry: impl Fn(usize, usize) -> f64,
    ) -> std::result::Result<(), usize> {
        let m = m.min(15);
        self.m = m;
        for a in 0..m {
            for b in 0..=a {
                self.l[packed(a, b)] = entry(a, b);
            }
        }
        factor_packed(&mut self.l, &mut self.inv_diag, m)
    }

    /// `Lₐᵦ` (`a ≥ b`).
    pub(crate) fn l(&self, a: usize, b: usize) -> f64 {
        self.l[packed(a, b)]
    }

    /// `1 / Lₐₐ`.
    pub(crate) fn inv_diag(&self, a: usize) -> f64 {
        self.inv_diag[a]
    }

    /// Solves `L y = b` in place (first `m` entries), row by row.
    pub(crate) fn forward_substitute(&self, b: &mut StateVector) {
        let b = b.as_mut_slice();
        for k in 0..self.m {
            let row = &self.l[packed(k, 0)..packed(k, 0) + k];
            let dot: f64 = row.iter().zip(&b[..k]).map(|(l, y)| l * y).sum();
            b[k] = (b[k] - dot) * self.inv_diag[k];
        }
    }
}

/// A 15×15 matrix as its 15 columns, each a contiguous array (nalgebra's storage order).
pub(crate) type Columns = [[f64; 15]; 15];

/// The 15 columns of a state matrix.
pub(crate) fn columns(m: &StateMatrix) -> &Columns {
    &m.data.0
}

/// The 15 columns of a state matrix, mutable.
pub(crate) fn columns_mut(m: &mut StateMatrix) -> &mut Columns {
    &mut m.data.0
}

/// `y += a·x` on one column (fixed length: the compiler unrolls and vectorises it).
#[inline(always)]
pub(crate) fn axpy<const L: usize>(y: &mut [f64; L], a: f64, x: &[f64; L]) {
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
    is_positive_semidefinite_block(p, 0, m)
}

/// [`is_positive_semidefinite`] of the `m×m` block at rows and columns `o..o + m`.
pub(crate) fn is_positive_semidefinite_block(p: &StateMatrix, o: usize, m: usize) -> bool {
    let scale = (o..o + m).map(|i| p[(i, i)]).fold(0.0, f64::max);
    let tau = 1e-10 * scale.max(f64::MIN_POSITIVE);
    let entry = |a: usize, b: usize| p[(o + a, o + b)];
    Cholesky::of(m, |a, b| {
        if a == b {
            entry(a, a) + tau
        } else {
            entry(a, b)
        }
    })
    .is_ok()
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
