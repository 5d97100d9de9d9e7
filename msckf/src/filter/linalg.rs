//! Dense kernels on pre-allocated buffers: matrix product, blocked Cholesky, triangular solves
//! and the Householder left-nullspace projection, on the column-major slices of `DMatrix`
//! buffers. Nothing here allocates (nalgebra's dynamic `gemm` would: `matrixmultiply` allocates
//! its packing buffers on every call).

use super::state::IMU_DIM;
use nalgebra::DMatrix;

/// Block size of the blocked kernels.
pub(crate) const NB: usize = 32;

/// `Σ aᵢ bᵢ` over the common length, in four interleaved partial sums so the additions do not
/// wait on one another (a plain `sum()` of a `zip` is one serial chain, several times slower).
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let (a4, a_tail) = a.as_chunks::<4>();
    let (b4, b_tail) = b.as_chunks::<4>();
    let mut acc = [0.0f64; 4];
    for (x, y) in a4.iter().zip(b4) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let tail: f64 = a_tail.iter().zip(b_tail).map(|(x, y)| x * y).sum();
    (acc[0] + acc[2]) + (acc[1] + acc[3]) + tail
}

/// A read-only column-major operand: the slice starts at its (0, 0) element.
#[derive(Clone, Copy)]
pub(crate) struct Mat<'a> {
    s: &'a [f64],
    ld: usize,
}

/// The operand starting at `(r, c)` of `m`.
pub(crate) fn at(m: &DMatrix<f64>, r: usize, c: usize) -> Mat<'_> {
    let ld = m.nrows();
    Mat {
        s: &m.as_slice()[r + c * ld..],
        ld,
    }
}

/// A column-major operand from its slice and leading dimension (a static matrix's storage).
pub(crate) fn mat(s: &[f64], ld: usize) -> Mat<'_> {
    Mat { s, ld }
}

/// The mutable slice starting at `(r, c)` of `m` and its leading dimension.
pub(crate) fn at_mut(m: &mut DMatrix<f64>, r: usize, c: usize) -> (&mut [f64], usize) {
    let ld = m.nrows();
    (&mut m.as_mut_slice()[r + c * ld..], ld)
}

/// Known zero structure of a product's operands, to skip the zeros.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Structure {
    /// Dense operands.
    Dense,
    /// `B` is lower triangular (`B[p, j] = 0` for `p < j`; those entries are not read).
    LowerB,
    /// `A` is upper triangular (`A[i, p] = 0` for `i > p`).
    UpperA,
}

/// `C ← α A B + β C` with `A` of `rows × inner`, `B` of `inner × cols` (column-major, the
/// inner loop is a contiguous axpy that the compiler vectorises).
pub(crate) fn gemm(
    alpha: f64,
    a: Mat<'_>,
    b: Mat<'_>,
    beta: f64,
    c: (&mut [f64], usize),
    dims: (usize, usize, usize),
) {
    gemm_structured(alpha, a, b, beta, c, dims, Structure::Dense);
}

/// [`gemm`] skipping the known zeros of a triangular operand. On long columns four columns of
/// `C` are updated per pass over a column of `A`, so each `A` element loaded serves four
/// multiply-adds.
pub(crate) fn gemm_structured(
    alpha: f64,
    a: Mat<'_>,
    b: Mat<'_>,
    beta: f64,
    (c, ldc): (&mut [f64], usize),
    (rows, cols, inner): (usize, usize, usize),
    structure: Structure,
) {
    for j in 0..cols {
        let cj = &mut c[j * ldc..j * ldc + rows];
        if beta == 0.0 {
            cj.fill(0.0);
        } else if beta != 1.0 {
            for x in cj.iter_mut() {
                *x *= beta;
            }
        }
    }
    // First inner index with a non-zero `B[p, j]` (for a lower-triangular `B`, `p ≥ j`), and
    // the rows of `A`'s column `p` that can be non-zero (for an upper-triangular `A`, `i ≤ p`).
    let first = |j: usize| {
        if structure == Structure::LowerB {
            j.min(inner)
        } else {
            0
        }
    };
    let len = |p: usize| {
        if structure == Structure::UpperA {
            (p + 1).min(rows)
        } else {
            rows
        }
    };
    // Four columns per pass pay off on long columns (the update's n × mc products); on the
    // propagation's 15-row blocks the single-column loop is faster.
    let quads = if rows >= 32 { cols / 4 } else { 0 };
    for q in 0..quads {
        let j = 4 * q;
        let block = &mut c[j * ldc..];
        let (c0, block) = block.split_at_mut(ldc);
        let (c1, block) = block.split_at_mut(ldc);
        let (c2, c3) = block.split_at_mut(ldc);
        for p in first(j)..inner {
            // Entries above a lower-triangular B's diagonal count as zero (not read).
            let f: [f64; 4] = std::array::from_fn(|l| {
                if structure == Structure::LowerB && p < j + l {
                    0.0
                } else {
                    alpha * b.s[p + (j + l) * b.ld]
                }
            });
            if f == [0.0; 4] {
                continue;
            }
            let n = len(p);
            let ap = &a.s[p * a.ld..p * a.ld + n];
            let cols4 = c0[..n]
                .iter_mut()
                .zip(&mut c1[..n])
                .zip(&mut c2[..n])
                .zip(&mut c3[..n]);
            for ((((y0, y1), y2), y3), x) in cols4.zip(ap) {
                *y0 += f[0] * x;
                *y1 += f[1] * x;
                *y2 += f[2] * x;
                *y3 += f[3] * x;
            }
        }
    }
    for j in 4 * quads..cols {
        let cj = &mut c[j * ldc..j * ldc + rows];
        for p in first(j)..inner {
            let f = alpha * b.s[p + j * b.ld];
            if f == 0.0 {
                continue;
            }
            let n = len(p);
            let ap = &a.s[p * a.ld..p * a.ld + n];
            for (y, x) in cj[..n].iter_mut().zip(ap) {
                *y += f * x;
            }
        }
    }
}

/// `C ← C − V Vᵀ` on the leading `n × n` block of `c`, computing the lower triangle and
/// mirroring it (the result is exactly symmetric). `V` is `n × k`.
pub(crate) fn syrk_sub_mirror(v: &DMatrix<f64>, n: usize, k: usize, c: &mut DMatrix<f64>) {
    let ldv = v.nrows();
    let sv = v.as_slice();
    let ldc = c.nrows();
    let sc = c.as_mut_slice();
    for j in 0..n {
        let cj = &mut sc[j * ldc + j..j * ldc + n];
        for p in 0..k {
            let f = sv[j + p * ldv];
            if f == 0.0 {
                continue;
            }
            let vp = &sv[p * ldv + j..p * ldv + n];
            for (x, y) in cj.iter_mut().zip(vp) {
                *x -= f * y;
            }
        }
    }
    for j in 0..n {
        for i in j + 1..n {
            sc[j + i * ldc] = sc[i + j * ldc];
        }
    }
}

/// When [`cholesky_lower`] treats a pivot as zero.
pub(crate) struct PivotTolerance<'a> {
    /// Pivots at or below this are zero.
    pub absolute: f64,
    /// Pivots at or below this times their column's diagonal are zero (0: no relative test).
    pub relative: f64,
    /// Scratch for the scaled diagonal, at least `m` values when `relative > 0`.
    pub diagonal: &'a mut [f64],
}

impl PivotTolerance<'_> {
    /// Only exact (or negative) zero pivots: for matrices known to be positive definite.
    pub(crate) fn positive_definite() -> PivotTolerance<'static> {
        PivotTolerance {
            absolute: 0.0,
            relative: 0.0,
            diagonal: &mut [],
        }
    }
}

/// In-place lower Cholesky `A = L Lᵀ` of the leading `m × m` block of `a`: the lower triangle is
/// read and holds `L` afterwards; the strict upper triangle is not read, and the blocked
/// updates leave unspecified values there.
///
/// A pivot `d_j` (the Schur complement's diagonal) at or below `tol.absolute`, or at or below
/// `tol.relative` times the column's own diagonal `a_jj`, is treated as rank deficiency: the
/// column of `L` is set to zero (the factor of the numerically non-singular part). The relative
/// test is invariant to the columns' scales: `d_j / a_jj` is the squared sine of the angle
/// between column `j` and the span of the columns before it, so a column that is dependent up
/// to round-off is dropped instead of becoming a huge column of `L` that carries the
/// round-off into every later column. `tol.diagonal` holds at least `m` values (for the
/// original diagonal) when `tol.relative > 0`. `t1` and `t2` are scratch buffers of at least
/// `m × NB` and `NB × m`. Returns the rank.
pub(crate) fn cholesky_lower(
    a: &mut DMatrix<f64>,
    m: usize,
    tol: PivotTolerance<'_>,
    t1: &mut DMatrix<f64>,
    t2: &mut DMatrix<f64>,
) -> usize {
    let mut rank = 0;
    let mut k0 = 0;
    let ld = a.nrows();
    debug_assert!(
        tol.relative <= 0.0 || tol.diagonal.len() >= m,
        "the relative pivot test needs {m} scratch values"
    );
    let relative = tol.relative > 0.0 && tol.diagonal.len() >= m;
    if relative {
        let s = a.as_slice();
        for (j, d) in tol.diagonal[..m].iter_mut().enumerate() {
            *d = tol.relative * s[j + j * ld];
        }
    }
    while k0 < m {
        let kb = NB.min(m - k0);
        {
            let s = a.as_mut_slice();
            // Right-looking inside the panel: finish column j, then subtract its outer product
            // from the panel's later columns (contiguous column updates).
            for j in k0..k0 + kb {
                let d = s[j + j * ld];
                if d.is_nan() || d <= tol.absolute || (relative && d <= tol.diagonal[j]) {
                    s[j * ld + j..j * ld + m].fill(0.0);
                    continue;
                }
                rank += 1;
                let l = d.sqrt();
                s[j + j * ld] = l;
                let inv = 1.0 / l;
                for x in &mut s[j * ld + j + 1..j * ld + m] {
                    *x *= inv;
                }
                let (done, rest) = s.split_at_mut((j + 1) * ld);
                let lj = &done[j * ld..j * ld + m];
                for c in j + 1..k0 + kb {
                    let f = lj[c];
                    if f == 0.0 {
                        continue;
                    }
                    let col = &mut rest[(c - j - 1) * ld + c..(c - j - 1) * ld + m];
                    for (y, x) in col.iter_mut().zip(&lj[c..m]) {
                        *y -= f * x;
                    }
                }
            }
        }
        let r0 = k0 + kb;
        let r = m - r0;
        if r > 0 {
            // A22 -= L21 L21ᵀ.
            {
                let s = a.as_slice();
                let ld1 = t1.nrows();
                let ld2 = t2.nrows();
                let s1 = t1.as_mut_slice();
                for c in 0..kb {
                    for i in 0..r {
                        s1[i + c * ld1] = s[r0 + i + (k0 + c) * ld];
                    }
                }
                let s2 = t2.as_mut_slice();
                for i in 0..r {
                    for c in 0..kb {
                        s2[c + i * ld2] = s[r0 + i + (k0 + c) * ld];
                    }
                }
            }
            gemm(
                -1.0,
                at(t1, 0, 0),
                at(t2, 0, 0),
                1.0,
                at_mut(a, r0, r0),
                (r, r, kb),
            );
        }
        k0 += kb;
    }
    rank
}

/// Solves `L x = b` in place (`x` overwrites the first `m` entries of `b`), `L` the lower
/// factor from [`cholesky_lower`]; zero pivots give zero components.
pub(crate) fn forward_substitute(l: &DMatrix<f64>, m: usize, b: &mut [f64]) {
    let ld = l.nrows();
    let s = l.as_slice();
    for i in 0..m {
        let d = s[i + i * ld];
        if d == 0.0 {
            b[i] = 0.0;
            continue;
        }
        let mut acc = b[i];
        for p in 0..i {
            acc -= s[i + p * ld] * b[p];
        }
        b[i] = acc / d;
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
    let ldl = l.nrows();
    let ldw = w.nrows();
    let sl = l.as_slice();
    let mut k0 = 0;
    while k0 < m {
        let kb = NB.min(m - k0);
        if k0 > 0 {
            // W[:, blk] -= V[:, 0..k0] L[blk, 0..k0]ᵀ.
            let ldt = t.nrows();
            let st = t.as_mut_slice();
            for c in 0..kb {
                for p in 0..k0 {
                    st[p + c * ldt] = sl[k0 + c + p * ldl];
                }
            }
            let (done, rest) = w.as_mut_slice().split_at_mut(k0 * ldw);
            let v = Mat { s: done, ld: ldw };
            gemm(-1.0, v, at(t, 0, 0), 1.0, (rest, ldw), (n, kb, k0));
        }
        let sw = w.as_mut_slice();
        for j in k0..k0 + kb {
            let d = sl[j + j * ldl];
            if d == 0.0 {
                sw[j * ldw..j * ldw + n].fill(0.0);
                continue;
            }
            for p in k0..j {
                let lp = sl[j + p * ldl];
                if lp != 0.0 {
                    let (head, tail) = sw.split_at_mut(j * ldw);
                    let src = &head[p * ldw..p * ldw + n];
                    for (x, v) in tail[..n].iter_mut().zip(src) {
                        *x -= v * lp;
                    }
                }
            }
            let inv = 1.0 / d;
            for x in &mut sw[j * ldw..j * ldw + n] {
                *x *= inv;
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
#[cfg(test)]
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
    householder_left(hf, hx, r, rows, cols);
    let ldx = hx.nrows();
    let x = hx.as_mut_slice();
    for c in 0..cols {
        x.copy_within(c * ldx + 3..c * ldx + rows, c * ldx);
    }
    r.copy_within(3..rows, 0);
    rows - 3
}

/// Householder QR of the leading `rows × 3` block of `hf` (`rows > 3`), applying `Qᵀ` to the
/// leading `rows × cols` block of `hx` and to `r` in place: afterwards rows `0..3` hold
/// `Q₁ᵀ H_x`, `Q₁ᵀ r` (the part along `H_f`) and rows `3..rows` the left-nullspace projection
/// `A_fᵀ H_x`, `A_fᵀ r` (eq. 22). The reflectors stay in `hf` (column `k`, rows `k..rows`); the
/// returned `β_k` define `H_k = I − β_k v_k v_kᵀ` (0 for a skipped, zero column).
pub(crate) fn householder_left(
    hf: &mut DMatrix<f64>,
    hx: &mut DMatrix<f64>,
    r: &mut [f64],
    rows: usize,
    cols: usize,
) -> [f64; 3] {
    let mut betas = [0.0; 3];
    let ldf = hf.nrows();
    let ldx = hx.nrows();
    let f = hf.as_mut_slice();
    let x = hx.as_mut_slice();
    for k in 0..3 {
        let xk = &f[k * ldf + k..k * ldf + rows];
        let norm2 = dot(xk, xk);
        let norm = norm2.sqrt();
        if norm == 0.0 {
            continue;
        }
        let x0 = f[k + k * ldf];
        let alpha = if x0 > 0.0 { -norm } else { norm };
        // v = x − α e_k stored in column k; vᵀv = 2 (‖x‖² − α x0).
        f[k + k * ldf] = x0 - alpha;
        let vtv = 2.0 * (norm2 - alpha * x0);
        if vtv <= 0.0 {
            f[k + k * ldf] = x0;
            continue;
        }
        let beta = 2.0 / vtv;
        betas[k] = beta;
        let (vcol, rest) = f.split_at_mut((k + 1) * ldf);
        let v = &vcol[k * ldf + k..k * ldf + rows];
        for c in 0..(2 - k) {
            let col = &mut rest[c * ldf + k..c * ldf + rows];
            let s = dot(v, col) * beta;
            for (y, a) in col.iter_mut().zip(v) {
                *y -= s * a;
            }
        }
        for c in 0..cols {
            let col = &mut x[c * ldx + k..c * ldx + rows];
            let s = dot(v, col);
            if s == 0.0 {
                continue;
            }
            let s = s * beta;
            for (y, a) in col.iter_mut().zip(v) {
                *y -= s * a;
            }
        }
        let rc = &mut r[k..rows];
        let s = dot(v, rc) * beta;
        for (y, a) in rc.iter_mut().zip(v) {
            *y -= s * a;
        }
    }
    betas
}

/// `S ← Qᵀ S Q` for the leading `rows × rows` block of the symmetric `s`, with the reflectors
/// left in `hf` by [`householder_left`]; `work` holds at least `rows` values. Reflector `k`
/// acts on indices `k..`, and for `H = I − β v vᵀ` the symmetric two-sided product is a rank-2
/// update of the trailing block `T`: `p = β T v`, `w = p − (β vᵀp / 2) v`,
/// `T ← T − v wᵀ − w vᵀ`. Only the trailing blocks are kept up to date, so afterwards the
/// block from `(3, 3)` on is exact (the caller's `S_p`) and rows/columns `0..3` are not.
pub(crate) fn reflect_two_sided(
    hf: &DMatrix<f64>,
    betas: &[f64; 3],
    s: &mut DMatrix<f64>,
    rows: usize,
    work: &mut [f64],
) {
    let ldf = hf.nrows();
    let f = hf.as_slice();
    let ld = s.nrows();
    let m = s.as_mut_slice();
    for (k, &beta) in betas.iter().enumerate() {
        if beta == 0.0 {
            continue;
        }
        let n = rows - k;
        let v = &f[k * ldf + k..k * ldf + rows];
        let w = &mut work[..n];
        // p = β T v (T symmetric: column i of T is its row i).
        for (i, wi) in w.iter_mut().enumerate() {
            *wi = beta * dot(&m[(k + i) * ld + k..(k + i) * ld + rows], v);
        }
        let half_k = 0.5 * beta * dot(v, w);
        for (wi, vi) in w.iter_mut().zip(v) {
            *wi -= half_k * vi;
        }
        for c in 0..n {
            let (vc, wc) = (v[c], w[c]);
            let col = &mut m[(k + c) * ld + k..(k + c) * ld + rows];
            for ((y, vi), wi) in col.iter_mut().zip(v).zip(w.iter()) {
                *y -= vi * wc + wi * vc;
            }
        }
    }
}

/// `P ← (P + Pᵀ)/2` on the leading `n × n` block.
pub(crate) fn symmetrize(p: &mut DMatrix<f64>, n: usize) {
    let ld = p.nrows();
    let s = p.as_mut_slice();
    for c in 0..n {
        for r in c + 1..n {
            let v = 0.5 * (s[r + c * ld] + s[c + r * ld]);
            s[r + c * ld] = v;
            s[c + r * ld] = v;
        }
    }
}

/// `X ← Φ X Φᵀ` on the leading `IMU_DIM × IMU_DIM` block of `x`, with `Φᵀ` given and `tmp`
/// (`IMU_DIM × IMU_DIM`) holding `Φ X`.
pub(crate) fn sandwich_imu(
    phi: &DMatrix<f64>,
    phi_t: &DMatrix<f64>,
    x: &mut DMatrix<f64>,
    tmp: &mut DMatrix<f64>,
) {
    let d15 = (IMU_DIM, IMU_DIM, IMU_DIM);
    gemm(1.0, at(phi, 0, 0), at(x, 0, 0), 0.0, at_mut(tmp, 0, 0), d15);
    gemm(
        1.0,
        at(tmp, 0, 0),
        at(phi_t, 0, 0),
        0.0,
        at_mut(x, 0, 0),
        d15,
    );
}

/// The transpose of the leading `rows × cols` block of `src` into `dst`.
pub(crate) fn transpose_into(src: &DMatrix<f64>, rows: usize, cols: usize, dst: &mut DMatrix<f64>) {
    let lds = src.nrows();
    let ldd = dst.nrows();
    let s = src.as_slice();
    let d = dst.as_mut_slice();
    for c in 0..cols {
        for r in 0..rows {
            d[c + r * ldd] = s[r + c * lds];
        }
    }
}

/// Removes rows and columns `start..start+len` from the leading `n × n` block of `p`.
pub(crate) fn remove_block(p: &mut DMatrix<f64>, n: usize, start: usize, len: usize) {
    let ld = p.nrows();
    let s = p.as_mut_slice();
    for c in 0..n - len {
        let sc = if c < start { c } else { c + len };
        for r in 0..n - len {
            let sr = if r < start { r } else { r + len };
            if sr != r || sc != c {
                s[r + c * ld] = s[sr + sc * ld];
            }
        }
    }
    for c in 0..n {
        for r in n - len..n {
            s[r + c * ld] = 0.0;
            s[c + r * ld] = 0.0;
        }
    }
}
