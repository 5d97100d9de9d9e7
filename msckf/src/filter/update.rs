//! The batched MSCKF update: per feature triangulation, stacked Jacobians, nullspace
//! projection and χ² gating; then one EKF update for the whole batch.

use super::*;

impl Msckf {
    /// Triangulates, stacks, projects, gates and accumulates the given tracks, then applies
    /// one EKF update. With `only_removed`, only observations in the clones listed in
    /// `ws.removed` enter the residual.
    pub(super) fn update_features(&mut self, cand: &[usize], only_removed: bool) -> BatchStats {
        let mut st = BatchStats::default();
        if cand.is_empty() {
            return st;
        }
        let mc = self.dim - IMU_DIM;
        {
            let ws = &mut self.ws;
            ws.a.view_mut((0, 0), (mc, mc)).fill(0.0);
            ws.b[..mc].fill(0.0);
        }
        let r_bc = self.q_bc.to_rotation_matrix().into_inner();
        let r_10 = self
            .cfg
            .t_cam1_cam0
            .rotation
            .to_rotation_matrix()
            .into_inner();
        let t_10 = self.cfg.t_cam1_cam0.translation.vector;
        // Per-clone rotations and camera poses, once per batch.
        self.ws.frames.clear();
        for c in &self.clones {
            let r_wb = c.orientation.to_rotation_matrix().into_inner();
            let r_c0w: Matrix3<f64> = (r_wb * r_bc).transpose();
            let t_c0w = -(r_c0w * (c.position + r_wb * self.p_bc));
            self.ws.frames.push(CloneFrame {
                r_wb,
                r_c0w,
                t_c0w,
                r_c1w: r_10 * r_c0w,
                t_c1w: r_10 * t_c0w + t_10,
            });
        }
        let geo = BatchGeometry { r_bc, r_10, t_10 };
        for &ti in cand {
            let Some((rows, k, m_obs)) = self.stack_feature(ti, only_removed, &geo) else {
                st.untriangulated += 1;
                continue;
            };
            match self.gate_and_accumulate(rows, k, m_obs) {
                Gate::Accepted(pr) => {
                    st.used += 1;
                    st.rows += pr;
                }
                Gate::Rejected => st.gated += 1,
                Gate::Empty => {}
            }
        }
        if st.used > 0 {
            // Columns before the first observed one (old clones no feature of this batch saw)
            // have zero rows and columns in A: restrict the update to the rest.
            let off = {
                let ws = &mut self.ws;
                let off = (0..mc).find(|&i| ws.a[(i, i)] != 0.0).unwrap_or(0);
                if off > 0 {
                    let m = mc - off;
                    let lda = ws.a.nrows();
                    let asl = ws.a.as_mut_slice();
                    for c in 0..m {
                        for r in 0..m {
                            asl[r + c * lda] = asl[r + off + (c + off) * lda];
                        }
                    }
                    ws.b.copy_within(off..mc, 0);
                }
                off
            };
            match self.apply_update(mc - off, IMU_DIM + off) {
                Ok(()) => {
                    st.applied = true;
                    st.relinearized = self.relinearize_if_stale();
                }
                Err(_) => st.discarded = true,
            }
        }
        st
    }

    /// Triangulates track `ti` and stacks its whitened residual `r`, `H_x` (involved clone
    /// columns, listed in `ws.cols`) and `H_f` into the workspace. Returns `(rows, columns,
    /// observations)`, or `None` when the feature cannot be used.
    pub(super) fn stack_feature(
        &mut self,
        ti: usize,
        only_removed: bool,
        geo: &BatchGeometry,
    ) -> Option<(usize, usize, usize)> {
        let sigma = self.cfg.observation_sigma;
        let gdir = Vector3::z();
        let (r_bc, r_10, t_10) = (geo.r_bc, geo.r_10, geo.t_10);
        let ext = self.imu_dim > IMU_DIM;
        // Views for triangulation: cam0 and cam1 of every observation.
        self.ws.views.clear();
        let mut ok = true;
        for o in &self.tracks[ti].obs {
            let Ok(ci) = self.clones.binary_search_by_key(&o.clone, |c| c.id) else {
                ok = false;
                break;
            };
            let fr = &self.ws.frames[ci];
            self.ws.views.push(CameraView {
                r_cw: fr.r_c0w,
                t_cw: fr.t_c0w,
                obs: Vector2::new(o.z[0], o.z[1]),
            });
            self.ws.views.push(CameraView {
                r_cw: fr.r_c1w,
                t_cw: fr.t_c1w,
                obs: Vector2::new(o.z[2], o.z[3]),
            });
        }
        if !ok {
            return None;
        }
        let tri = self.triangulator.triangulate(&self.ws.views, 0).ok()?;
        let pf = tri.position;
        // Stack the involved observations.
        let m_obs = self.tracks[ti]
            .obs
            .iter()
            .filter(|o| !only_removed || self.ws.removed.contains(&o.clone))
            .count();
        let rows = 4 * m_obs;
        let k = CLONE_DIM * m_obs + if ext { 6 } else { 0 };
        let ws = &mut self.ws;
        ws.hx.view_mut((0, 0), (rows, k)).fill(0.0);
        ws.cols.clear();
        let mut j = 0;
        let mut bad = false;
        for o in &self.tracks[ti].obs {
            if only_removed && !ws.removed.contains(&o.clone) {
                continue;
            }
            let Ok(ci) = self.clones.binary_search_by_key(&o.clone, |c| c.id) else {
                bad = true;
                break;
            };
            let c = &self.clones[ci];
            let Some(mut jac) = stereo_jacobian(
                &ws.frames[ci].r_wb,
                &c.position,
                &r_bc,
                &self.p_bc,
                &r_10,
                &t_10,
                &pf,
            ) else {
                bad = true;
                break;
            };
            if self.cfg.observability_constraint {
                constrain_measurement(&mut jac, &gdir, &pf, &c.position_null);
            }
            for rr in 0..4 {
                ws.r[4 * j + rr] = (o.z[rr] - jac.predicted[rr]) / sigma;
                for cc in 0..3 {
                    ws.hx[(4 * j + rr, 6 * j + cc)] = jac.h_theta[(rr, cc)] / sigma;
                    ws.hx[(4 * j + rr, 6 * j + 3 + cc)] = jac.h_position[(rr, cc)] / sigma;
                    ws.hf[(4 * j + rr, cc)] = jac.h_feature[(rr, cc)] / sigma;
                    if ext {
                        ws.hx[(4 * j + rr, 6 * m_obs + cc)] += jac.h_ext_theta[(rr, cc)] / sigma;
                        ws.hx[(4 * j + rr, 6 * m_obs + 3 + cc)] +=
                            jac.h_ext_position[(rr, cc)] / sigma;
                    }
                }
            }
            for a in 0..CLONE_DIM {
                ws.cols.push(self.imu_dim + CLONE_DIM * ci + a);
            }
            j += 1;
        }
        if bad || m_obs < 2 {
            return None;
        }
        if ext {
            for a in 0..6 {
                ws.cols.push(EXT_THETA + a);
            }
        }
        Some((rows, k, m_obs))
    }

    /// Left-nullspace projection, χ² gate and accumulation into the normal equations of the
    /// feature stacked by [`Msckf::stack_feature`].
    pub(super) fn gate_and_accumulate(&mut self, rows: usize, k: usize, m_obs: usize) -> Gate {
        if rows <= 3 {
            return Gate::Empty;
        }
        let pr = rows - 3;
        // Gate: γ = r_pᵀ S_p⁻¹ r_p against the χ² quantile with pr dof.
        let gamma = self.project_feature(rows, k, m_obs);
        let limit = self.chi2_table.get(pr).copied().unwrap_or(f64::INFINITY);
        if gamma.is_nan() || gamma > limit {
            return Gate::Rejected;
        }
        let ws = &mut self.ws;
        // Accumulate the normal equations of the projected rows 3..rows (columns offset by
        // IMU_DIM) as their Gram products, A += H_pᵀ H_p and b += H_pᵀ r_p. (Forming them as
        // HᵀH − (Q₁ᵀH)ᵀ(Q₁ᵀH) is cheaper but cancels: its round-off, relative to the larger
        // unprojected HᵀH, left pivots of ~1e-13 of the largest in A's null space, which the
        // update then took as measurements in arbitrary directions, yaw included.) Only the
        // lower triangle of A is kept: the update reads no more (`cholesky_lower`).
        {
            let ldh = ws.hx.nrows();
            let hs = ws.hx.as_slice();
            // The projected rows, row-major (`pr × k`), and H_pᵀ r_p.
            let hp = &mut ws.hp_rows[..pr * k];
            for (i, row) in hp.chunks_exact_mut(k).enumerate() {
                for (a, v) in row.iter_mut().enumerate() {
                    *v = hs[3 + i + a * ldh];
                }
            }
            let hp = &ws.hp_rows[..pr * k];
            // `cols` is a list of 6-column blocks with consecutive state indices (a clone, the
            // extrinsics), so A is updated by 6 × 6 blocks: block (a, b) = Σᵢ uᵢ vᵢᵀ over the
            // projected rows, uᵢ and vᵢ the row's entries in the two blocks.
            let lda = ws.a.nrows();
            let asl = ws.a.as_mut_slice();
            let blocks = ws.cols.len() / CLONE_DIM;
            for bb in 0..blocks {
                let gb0 = ws.cols[CLONE_DIM * bb] - IMU_DIM;
                let mut hr = [0.0f64; CLONE_DIM];
                for (row, &ri) in hp.chunks_exact(k).zip(&ws.r[3..rows]) {
                    for (y, x) in hr.iter_mut().zip(&row[CLONE_DIM * bb..]) {
                        *y += ri * x;
                    }
                }
                for (c, v) in hr.iter().enumerate() {
                    ws.b[gb0 + c] += v;
                }
                for ba in 0..blocks {
                    let ga0 = ws.cols[CLONE_DIM * ba] - IMU_DIM;
                    if ga0 < gb0 {
                        continue;
                    }
                    let mut acc = [[0.0f64; CLONE_DIM]; CLONE_DIM];
                    for row in hp.chunks_exact(k) {
                        let (Some(u), Some(v)) = (
                            row[CLONE_DIM * ba..].first_chunk::<CLONE_DIM>(),
                            row[CLONE_DIM * bb..].first_chunk::<CLONE_DIM>(),
                        ) else {
                            continue;
                        };
                        for (col, vc) in acc.iter_mut().zip(v) {
                            for (y, ur) in col.iter_mut().zip(u) {
                                *y += vc * ur;
                            }
                        }
                    }
                    for (c, col) in acc.iter().enumerate() {
                        let dst = &mut asl[ga0 + (gb0 + c) * lda..][..CLONE_DIM];
                        for (y, x) in dst.iter_mut().zip(col) {
                            *y += x;
                        }
                    }
                }
            }
        }
        Gate::Accepted(pr)
    }

    /// The projection half of [`Msckf::gate_and_accumulate`] for a stacked feature with
    /// `rows > 3`: the left-nullspace projection of `H_x`, `r` (in place) and the χ² statistic `γ = r_pᵀ (H_p P H_pᵀ + I)⁻¹ r_p`
    /// of the projected rows, which it returns.
    pub(super) fn project_feature(&mut self, rows: usize, k: usize, m_obs: usize) -> f64 {
        let ext = self.imu_dim > IMU_DIM;
        let ws = &mut self.ws;
        let pr = rows - 3;
        // Block sparsity of H: the rows of observation j touch the 6 columns of its clone
        // (and the 6 extrinsic columns), `feature_column`.
        {
            let ld = self.cov.nrows();
            let lds = ws.psub.nrows();
            let p = self.cov.as_slice();
            let ps = ws.psub.as_mut_slice();
            // By 6-row runs: `cols` holds 6-column blocks of consecutive state indices.
            for (b, &gb) in ws.cols.iter().enumerate() {
                for (ba, ga0) in ws.cols.iter().step_by(CLONE_DIM).enumerate() {
                    ps[CLONE_DIM * ba + b * lds..][..CLONE_DIM]
                        .copy_from_slice(&p[ga0 + gb * ld..][..CLONE_DIM]);
                }
            }
        }
        {
            // H P Hᵀ of the unprojected rows, exploiting the sparsity.
            let ldh = ws.hx.nrows();
            let hs = ws.hx.as_slice();
            let lds = ws.s.nrows();
            let ps = (ws.psub.as_slice(), ws.psub.nrows());
            let sm = (ws.s.as_mut_slice(), lds);
            if ext {
                feature_hpht::<12>((hs, ldh), ps, m_obs, sm);
            } else {
                feature_hpht::<6>((hs, ldh), ps, m_obs, sm);
            }
        }
        // Left-nullspace projection (eq. 22): Qᵀ applied to H and r, and to both sides of
        // H P Hᵀ; rows 3.. are the projection, rows 0..3 its complement along H_f.
        let betas = householder_left(&mut ws.hf, &mut ws.hx, &mut ws.r, rows, k);
        reflect_two_sided(&ws.hf, &betas, &mut ws.s, rows, &mut ws.rr);
        {
            // S_p = A_fᵀ H P Hᵀ A_f + I, moved to the top-left corner.
            let lds = ws.s.nrows();
            let sm = ws.s.as_mut_slice();
            for c in 0..pr {
                for r1 in 0..pr {
                    sm[r1 + c * lds] = sm[r1 + 3 + (c + 3) * lds];
                }
                sm[c + c * lds] += 1.0;
            }
        }
        cholesky_lower(
            &mut ws.s,
            pr,
            PivotTolerance::positive_definite(),
            &mut ws.scratch1,
            &mut ws.scratch2,
        );
        ws.rr[..pr].copy_from_slice(&ws.r[3..rows]);
        forward_substitute(&ws.s, pr, &mut ws.rr[..pr]);
        dot(&ws.rr[..pr], &ws.rr[..pr])
    }

    /// The EKF update from the accumulated normal equations `A = HᵀH`, `b = Hᵀr` (whitened):
    /// `A = L_A L_Aᵀ` gives the compressed measurement `H_c = L_Aᵀ`, `r_c = L_A⁻¹ b` (the
    /// same square system as QR compression, `R_QR = L_Aᵀ` up to row signs); then
    /// `S = I + H_c P_cc H_cᵀ = L_S L_Sᵀ`, `V = P_c H_cᵀ L_S⁻ᵀ`, `δx = V L_S⁻¹ r_c`,
    /// `P ← P − V Vᵀ` (eq. for `K S Kᵀ`), then symmetrisation.
    /// `A` and `b` are the leading `mc × mc` block and `mc` entries of the buffers and belong to
    /// the state columns `col0..col0 + mc` (`col0 + mc` = the state dimension).
    pub(super) fn apply_update(&mut self, mc: usize, col0: usize) -> Result<(), FilterError> {
        let n = self.dim;
        let ws = &mut self.ws;
        let max_diag = (0..mc).map(|i| ws.a[(i, i)]).fold(0.0f64, f64::max);
        if !(max_diag > 0.0 && max_diag.is_finite()) {
            return Err(FilterError::NonFiniteUpdate {
                what: "measurement",
            });
        }
        // A = HᵀH of a batch is rank-deficient (the unobservable directions, old clones few
        // features saw): columns dependent up to round-off are dropped (see
        // `RELATIVE_PIVOT`), as are zero columns.
        cholesky_lower(
            &mut ws.a,
            mc,
            PivotTolerance {
                absolute: max_diag * 1e-13,
                relative: RELATIVE_PIVOT,
                diagonal: &mut ws.dx[..mc],
            },
            &mut ws.scratch1,
            &mut ws.scratch2,
        );
        {
            let lda = ws.a.nrows();
            let asl = ws.a.as_mut_slice();
            for c in 0..mc {
                asl[c * lda..c * lda + c].fill(0.0);
            }
        }
        forward_substitute(&ws.a, mc, &mut ws.b[..mc]);
        // W = P_c L_A (L_A lower triangular); its last mc rows are P_cc L_A.
        gemm_structured(
            1.0,
            at(&self.cov, 0, col0),
            at(&ws.a, 0, 0),
            0.0,
            at_mut(&mut ws.w, 0, 0),
            (n, mc, mc),
            Structure::LowerB,
        );
        // S = I + L_Aᵀ (P_cc L_A), L_Aᵀ upper triangular.
        transpose_into(&ws.a, mc, mc, &mut ws.wt);
        gemm_structured(
            1.0,
            at(&ws.wt, 0, 0),
            at(&ws.w, col0, 0),
            0.0,
            at_mut(&mut ws.mm2, 0, 0),
            (mc, mc, mc),
            Structure::UpperA,
        );
        for i in 0..mc {
            ws.mm2[(i, i)] += 1.0;
        }
        symmetrize(&mut ws.mm2, mc);
        cholesky_lower(
            &mut ws.mm2,
            mc,
            PivotTolerance::positive_definite(),
            &mut ws.scratch1,
            &mut ws.scratch2,
        );
        // V = W L_S⁻ᵀ.
        right_solve_lower_transpose(&mut ws.w, n, &ws.mm2, mc, &mut ws.scratch2);
        forward_substitute(&ws.mm2, mc, &mut ws.b[..mc]);
        ws.dx[..n].fill(0.0);
        {
            let ldw = ws.w.nrows();
            let sw = ws.w.as_slice();
            for p in 0..mc {
                let bp = ws.b[p];
                for (d, v) in ws.dx[..n].iter_mut().zip(&sw[p * ldw..p * ldw + n]) {
                    *d += v * bp;
                }
            }
        }
        let finite_v = {
            let ldw = ws.w.nrows();
            let sw = ws.w.as_slice();
            (0..mc).all(|c| sw[c * ldw..c * ldw + n].iter().all(|x| x.is_finite()))
        };
        if !finite_v || !ws.dx[..n].iter().all(|x| x.is_finite()) {
            return Err(FilterError::NonFiniteUpdate { what: "covariance" });
        }
        // P ← P − V Vᵀ, lower triangle mirrored (exactly symmetric).
        syrk_sub_mirror(&ws.w, n, mc, &mut self.cov);
        self.inject();
        Ok(())
    }

    /// Adds the correction in `ws.dx` to the state and the clones.
    pub(super) fn inject(&mut self) {
        let dx = &self.ws.dx;
        self.state = self.state.boxplus(&dx[..IMU_DIM]);
        let v3 = |i: usize| Vector3::new(dx[i], dx[i + 1], dx[i + 2]);
        if self.imu_dim > IMU_DIM {
            self.q_bc = UnitQuaternion::from_scaled_axis(v3(EXT_THETA)) * self.q_bc;
            self.p_bc += v3(EXT_POS);
        }
        for (i, c) in self.clones.iter_mut().enumerate() {
            let o = self.imu_dim + CLONE_DIM * i;
            c.orientation = UnitQuaternion::from_scaled_axis(v3(o)) * c.orientation;
            c.position += v3(o + 3);
        }
    }
}

/// Column of a stacked feature's `H_x` (`m` observations) holding entry `c` of observation
/// `j`'s non-zero part: its clone's 6 columns, then the 6 extrinsic columns after all clones.
fn feature_column(m: usize, j: usize, c: usize) -> usize {
    if c < CLONE_DIM {
        CLONE_DIM * j + c
    } else {
        CLONE_DIM * m + c - CLONE_DIM
    }
}

/// The `4 × N` non-zero part of observation `j`'s rows of a stacked feature's `H_x`
/// (column-major `(slice, ld)`, `m` observations; `N` = 6, or 12 with the extrinsics).
fn observation_block<const N: usize>(
    (h, ldh): (&[f64], usize),
    m: usize,
    j: usize,
) -> SMatrix<f64, 4, N> {
    SMatrix::from_fn(|r, c| h[4 * j + r + feature_column(m, j, c) * ldh])
}

/// `S = H P Hᵀ` of one stacked feature (`4 m × 4 m`, column-major `(slice, ld)`), by the
/// 4 × 4 blocks of its observations: `S_{j₁j₂} = H_{j₁} P_{j₁j₂} H_{j₂}ᵀ` with `H_j` the `4 × N`
/// non-zero part of observation `j`'s rows — its clone's 6 columns `6 j…`, then (`N = 12`) the
/// 6 extrinsic columns `6 m…` — and `P_{j₁j₂}` the matching `N × N` block of `P_sub`
/// (`k × k`). Lower blocks computed, upper mirrored.
fn feature_hpht<const N: usize>(
    (h, ldh): (&[f64], usize),
    (p, ldp): (&[f64], usize),
    m: usize,
    (s, lds): (&mut [f64], usize),
) {
    let col = |j: usize, c: usize| feature_column(m, j, c);
    let h_block = |j: usize| observation_block::<N>((h, ldh), m, j);
    for j2 in 0..m {
        let h2t = h_block(j2).transpose();
        for j1 in j2..m {
            let p12 = SMatrix::<f64, N, N>::from_fn(|r, c| p[col(j1, r) + col(j2, c) * ldp]);
            let s12 = h_block(j1) * (p12 * h2t);
            for c in 0..4 {
                for r in 0..4 {
                    s[4 * j1 + r + (4 * j2 + c) * lds] = s12[(r, c)];
                }
            }
        }
    }
    let rows = 4 * m;
    for c in 0..rows {
        for r in c + 1..rows {
            s[c + r * lds] = s[r + c * lds];
        }
    }
}

/// Relative pivot threshold of the batch's normal equations: a clone column whose information
/// independent of the columns before it is below this fraction of its own (`d_j / a_jj`, the
/// squared sine of its angle to their span) is treated as dependent. Round-off leaves pivots of
/// 1e-13–1e-12 in the null space of `HᵀH`; taken as measurements they act in arbitrary
/// directions, yaw included, and made the estimate jump by centimetres when the noise changed
/// by a few units in the last place (`tests/filter_round_off.rs`). Genuine pivots of random
/// rank-deficient problems start near 1e-7
/// (`rank_deficient_normal_equations_give_the_textbook_update`).
pub(super) const RELATIVE_PIVOT: f64 = 1e-8;
