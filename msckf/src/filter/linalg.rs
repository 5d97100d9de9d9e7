//! Dense kernels on pre-allocated buffers: blocked Cholesky, triangular solves and the
//! Householder left-nullspace projection. Large products go through nalgebra's `gemm` (which
//! uses `matrixmultiply` for dynamic sizes); nothing here allocates.

use nalgebra::DMatrix;

/// Block size of the blocked kernels.
const NB: usize = 32;

/// In-place lower Cholesky `A = L Lᵀ` of the leading `m × m` block of `a` (lower triangle read
/// and written; the strict upper triangle is left untouched).
///
/// Pivots at or below `tol` are treated as rank deficiency: the column of `L` is set to zero
/// (so the factor is that of the projection of `A` onto its numerically non-singular part).
/// `t1` and `t2` are scratch buffers of at least `m × NB` and `NB × m`. Returns the rank.
pub(crate) fn cholesky_lower(
    a: &mut DMatrix<f64>,
    m: usize,
    tol: f64,
    t1: &mut DMatrix<f64>,
    t2: &mut DMatrix<f64>,
) -> usize {
    let mut rank = 0;
    let mut k0 = 0;
    while k0 < m {
        let kb = NB.min(m - k0);
        for j in k0..k0 + kb {
            let mut d = a[(j, j)];
            for p in k0..j {
                d -= a[(j, p)] * a[(j, p)];
            }
            if !(d > tol) {
                for i in j..m {
                    a[(i, j)] = 0.0;
                }
                continue;
            }
            rank += 1;
            let l = d.sqrt();
            a[(j, j)] = l;
            for i in j + 1..m {
                let mut s = a[(i, j)];
                for p in k0..j {
                    s -= a[(i, p)] * a[(j, p)];
                }
                a[(i, j)] = s / l;
            }
        }
        let r0 = k0 + kb;
        let r = m - r0;
        if r > 0 {
            // A22 -= L21 L21ᵀ.
            for c in 0..kb {
                for i in 0..r {
                    let v = a[(r0 + i, k0 + c)];
                    t1[(i, c)] = v;
                    t2[(c, i)] = v;
                }
            }
            let l21 = t1.view((0, 0), (r, kb));
            let l21t = t2.view((0, 0), (kb, r));
            a.view_mut((r0, r0), (r, r)).gemm(-1.0, &l21, &l21t, 1.0);
        }
        k0 += kb;
    }
    rank
}

/// Solves `L x = b` in place (`x` overwrites the first `m` entries of `b`), `L` the lower
/// factor from [`cholesky_lower`]; zero pivots give zero components.
pub(crate) fn forward_substitute(l: &DMatrix<f64>, m: usize, b: &mut [f64]) {
    for i in 0..m {
        let d = l[(i, i)];
        if d == 0.0 {
            b[i] = 0.0;
            continue;
        }
        let mut s = b[i];
        for (p, bp) in b.iter().enumerate().take(i) {
            s -= l[(i, p)] * bp;
        }
        b[i] = s / d;
    }
}

/// In place `W ← W L⁻ᵀ` for the leading `n × m` block of `w` (solves `V Lᵀ = W`), `L` the
/// lower factor from [`cholesky_lower`]; columns with a zero pivot become zero.
/// `t` is a scratch buffer of at least `m × NB`.
pub(crate) fn right_solve_lower_transpose(
    w: &mut DMatrix<f64>,
    n: usize,
    l: &DMatrix<f64>,
    m: usize,
    t: &mut DMatrix<f64>,
) {
    let mut k0 = 0;
    while k0 < m {
        let kb = NB.min(m - k0);
        if k0 > 0 {
            // W[:, blk] -= V[:, 0..k0] L[blk, 0..k0]ᵀ.
            for c in 0..kb {
                for p in 0..k0 {
                    t[(p, c)] = l[(k0 + c, p)];
                }
            }
            let (done, mut rest) = w.columns_range_pair_mut(0..k0, k0..k0 + kb);
            let lt = t.view((0, 0), (k0, kb));
            rest.rows_mut(0, n).gemm(-1.0, &done.rows(0, n), &lt, 1.0);
        }
        for j in k0..k0 + kb {
            let d = l[(j, j)];
            if d == 0.0 {
                for i in 0..n {
                    w[(i, j)] = 0.0;
                }
                continue;
            }
            for p in k0..j {
                let lp = l[(j, p)];
                if lp != 0.0 {
                    for i in 0..n {
                        let v = w[(i, p)];
                        w[(i, j)] -= v * lp;
                    }
                }
            }
            for i in 0..n {
                w[(i, j)] /= d;
            }
        }
        k0 += kb;
    }
}

/// Left-nullspace projection (paper eq. 22) by Householder reflections on the three columns of
/// `H_f`: applies `Qᵀ` of the QR factorisation of the leading `rows × 3` block of `hf` to the
/// leading `rows × cols` block of `hx` and to `r`, then shifts rows `3..rows` up, so the first
/// `rows − 3` rows of `hx`/`r` hold `A_fᵀ H_x` and `A_fᵀ r` with `A_fᵀ H_f = 0`.
///
/// Returns `rows − 3` (0 when `rows ≤ 3`).
pub(crate) fn nullspace_project(
    hf: &mut DMatrix<f64>,
    hx: &mut DMatrix<f64>,
    r: &mut [f64],
    rows: usize,
    cols: usize,
) -> usize {
    if rows <= 3 {
        return 0;
    }
    for k in 0..3 {
        // Householder vector for column k below the diagonal.
        let mut norm2 = 0.0;
        for i in k..rows {
            norm2 += hf[(i, k)] * hf[(i, k)];
        }
        let norm = norm2.sqrt();
        if norm == 0.0 {
            continue;
        }
        let x0 = hf[(k, k)];
        let alpha = if x0 > 0.0 { -norm } else { norm };
        // v = x − α e_k, stored in hf[k.., k]; vᵀv = 2 (norm² − α x0).
        hf[(k, k)] = x0 - alpha;
        let vtv = 2.0 * (norm2 - alpha * x0);
        if vtv <= 0.0 {
            continue;
        }
        let beta = 2.0 / vtv;
        // Remaining H_f columns.
        for c in k + 1..3 {
            let mut s = 0.0;
            for i in k..rows {
                s += hf[(i, k)] * hf[(i, c)];
            }
            let s = s * beta;
            for i in k..rows {
                let v = hf[(i, k)];
                hf[(i, c)] -= s * v;
            }
        }
        for c in 0..cols {
            let mut s = 0.0;
            for i in k..rows {
                s += hf[(i, k)] * hx[(i, c)];
            }
            if s == 0.0 {
                continue;
            }
            let s = s * beta;
            for i in k..rows {
                let v = hf[(i, k)];
                hx[(i, c)] -= s * v;
            }
        }
        let mut s = 0.0;
        for i in k..rows {
            s += hf[(i, k)] * r[i];
        }
        let s = s * beta;
        for i in k..rows {
            r[i] -= s * hf[(i, k)];
        }
    }
    let out = rows - 3;
    for i in 0..out {
        for c in 0..cols {
            hx[(i, c)] = hx[(i + 3, c)];
        }
        r[i] = r[i + 3];
    }
    out
}
