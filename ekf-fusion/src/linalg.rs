//! Small dense kernels on the top-left `m×m` block of a 15×15 matrix (no allocation).
// Index loops read like the textbook algorithms.
#![allow(clippy::needless_range_loop)]

use crate::state::{StateMatrix, StateVector};

/// Lower Cholesky factor of the top-left `m×m` block; `Err(k)` when pivot `k` is not positive.
pub(crate) fn cholesky(s: &StateMatrix, m: usize) -> std::result::Result<StateMatrix, usize> {
    let mut l = StateMatrix::zeros();
    for j in 0..m {
        let mut d = s[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        if !(d > 0.0 && d.is_finite()) {
            return Err(j);
        }
        let ljj = d.sqrt();
        l[(j, j)] = ljj;
        for i in (j + 1)..m {
            let mut v = s[(i, j)];
            for k in 0..j {
                v -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = v / ljj;
        }
    }
    Ok(l)
}

/// Solves `L y = b` in place (first `m` entries).
pub(crate) fn forward_substitute(l: &StateMatrix, m: usize, b: &mut StateVector) {
    for i in 0..m {
        let mut v = b[i];
        for k in 0..i {
            v -= l[(i, k)] * b[k];
        }
        b[i] = v / l[(i, i)];
    }
}

/// Solves `Lᵀ x = y` in place (first `m` entries).
pub(crate) fn back_substitute(l: &StateMatrix, m: usize, b: &mut StateVector) {
    for i in (0..m).rev() {
        let mut v = b[i];
        for k in (i + 1)..m {
            v -= l[(k, i)] * b[k];
        }
        b[i] = v / l[(i, i)];
    }
}

/// Whether `P + τI` has a Cholesky factor, `τ = 1e-10 · max Pᵢᵢ` (top-left `m×m` block): rejects covariances with an
/// eigenvalue below about `−τ` (round-off on extreme inputs) and accepts singular ones.
pub(crate) fn is_positive_semidefinite(p: &StateMatrix, m: usize) -> bool {
    let scale = (0..m).map(|i| p[(i, i)]).fold(0.0, f64::max);
    let tau = 1e-10 * scale.max(f64::MIN_POSITIVE);
    let mut shifted = *p;
    for i in 0..m {
        shifted[(i, i)] += tau;
    }
    cholesky(&shifted, m).is_ok()
}
