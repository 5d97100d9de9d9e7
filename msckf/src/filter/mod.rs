//! The stereo multi-state-constraint Kalman filter (S-MSCKF of Sun et al., the paper's
//! eqs. 1–22) with the observability-constrained EKF (OC-EKF) of Hesch et al.
//!
//! - State ([`state`]): IMU orientation `R_wb` (Hamilton quaternion, world-from-body, world `z`
//!   up), gyro bias, velocity, accel bias, position, optionally the body–cam0 extrinsics; a
//!   sliding window of IMU-pose clones, one per stereo frame.
//! - Propagation ([`propagation`]): RK4 mean, Φ by the same RK4 on `Φ̇ = FΦ`, `Q_d` from the
//!   continuous densities, accumulated between frames and applied once per frame.
//! - Update: features are triangulated ([`triangulation`]) when their track ends or when a
//!   clone that saw them is pruned; their stacked stereo residuals ([`measurement`]) are
//!   projected onto the left nullspace of `H_f` (Householder), gated by χ² at the 95 %
//!   quantile ([`chi2`]), compressed to one square system and applied in one EKF update.
//!
//! Equations and their numbering in the paper: `docs/msckf.md`.
//!
//! ```
//! use msckf::filter::{Msckf, MsckfConfig};
//! use msckf::sim::{SimulationConfig, Simulation};
//!
//! // Two seconds of a simulated stereo-inertial run (EuRoC-like rig, 1 px noise).
//! let sim = Simulation::run(&SimulationConfig { duration: 2.0, ..SimulationConfig::default() })?;
//! let mut cfg = MsckfConfig::default();
//! cfg.t_body_cam0 = sim.t_body_cam0;
//! cfg.t_cam1_cam0 = sim.t_cam1_cam0;
//! let mut filter = Msckf::new(cfg)?;
//! filter.initialize(sim.start_time, sim.initial_state)?;
//! let mut imu = sim.imu.iter().peekable();
//! for frame in &sim.frames {
//!     while let Some(s) = imu.next_if(|s| s.stamp <= frame.stamp) {
//!         filter.process_imu(s)?;
//!     }
//!     filter.process_frame(frame)?;
//! }
//! let truth = sim.ground_truth_at(filter.stamp()).expect("inside the run");
//! assert!((filter.position() - truth.position).norm() < 0.05);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod chi2;
pub mod config;
mod first_estimates;
pub mod imu;
mod lifecycle;
mod linalg;
pub mod measurement;
pub mod propagation;
pub mod state;
pub mod triangulation;
mod update;
mod window;
mod zero_velocity;

pub use config::{ImuNoise, InitialStd, MsckfConfig, StaticInitConfig, TriangulationConfig};
pub use state::{CloneState, ImuState};

use crate::error::FilterError;
use crate::filter::imu::ImuSample;
use crate::observation::FeatureFrame;
use linalg::{
    PivotTolerance, Structure, at, at_mut, cholesky_lower, dot, forward_substitute, gemm,
    gemm_structured, householder_left, reflect_two_sided, remove_block,
    right_solve_lower_transpose, sandwich_imu, symmetrize, syrk_sub_mirror, transpose_into,
};
use measurement::{constrain_measurement, stereo_jacobian};
use nalgebra::{
    DMatrix, DMatrixView, Isometry3, Matrix3, SMatrix, SVector, Translation3, UnitQuaternion,
    Vector2, Vector3,
};
use propagation::continuous_noise_diagonal;
use state::{BA, BG, CLONE_DIM, EXT_POS, EXT_THETA, IMU_DIM, POS, THETA, VEL};
use std::collections::{HashMap, VecDeque};
use triangulation::{CameraView, Triangulator};

/// What one call of [`Msckf::process_frame`] did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateReport {
    /// Frame time, s.
    pub stamp: f64,
    /// Whether the filter was initialised (otherwise the frame was ignored).
    pub initialized: bool,
    /// Clones in the window after the frame.
    pub clones: usize,
    /// Observations accepted into feature tracks.
    pub observations: usize,
    /// Observations ignored: non-finite coordinates, a repeated id in the frame, or a full
    /// feature store.
    pub observations_rejected: usize,
    /// Features used in updates.
    pub features_used: usize,
    /// Features rejected by the χ² gate.
    pub features_gated: usize,
    /// Features whose triangulation failed its checks.
    pub features_untriangulated: usize,
    /// Residual rows (after nullspace projection) used in updates.
    pub residual_rows: usize,
    /// Number of EKF updates applied (0, 1 or 2: lost features, pruned clones).
    pub updates: usize,
    /// Updates discarded because they would have made the state non-finite.
    pub updates_discarded: usize,
    /// Whether the position uncertainty triggered an online reset.
    pub online_reset: bool,
    /// Whether an update moved the OC-EKF's first estimates to the current estimates
    /// ([`MsckfConfig::relinearize_distance`]).
    pub relinearized: bool,
}

#[derive(Debug, Clone, Copy)]
struct Obs {
    clone: u64,
    z: [f64; 4],
}

#[derive(Debug)]
struct Track {
    id: u64,
    obs: Vec<Obs>,
    seen: bool,
}

/// Rotation and camera poses of one clone, computed once per update batch.
#[derive(Debug, Clone, Copy)]
struct CloneFrame {
    r_wb: Matrix3<f64>,
    r_c0w: Matrix3<f64>,
    t_c0w: Vector3<f64>,
    r_c1w: Matrix3<f64>,
    t_c1w: Vector3<f64>,
}

/// Pre-allocated buffers of the update and the propagation.
#[derive(Debug)]
struct Workspace {
    hx: DMatrix<f64>,
    hf: DMatrix<f64>,
    r: Vec<f64>,
    rr: Vec<f64>,
    cols: Vec<usize>,
    psub: DMatrix<f64>,
    /// One feature's projected rows, row-major (`rows × k`).
    hp_rows: Vec<f64>,
    s: DMatrix<f64>,
    a: DMatrix<f64>,
    b: Vec<f64>,
    mm2: DMatrix<f64>,
    w: DMatrix<f64>,
    wt: DMatrix<f64>,
    scratch1: DMatrix<f64>,
    scratch2: DMatrix<f64>,
    dx: Vec<f64>,
    views: Vec<CameraView>,
    frames: Vec<CloneFrame>,
    candidates: Vec<usize>,
    removed: Vec<u64>,
    phi: DMatrix<f64>,
    phi_t: DMatrix<f64>,
    phi_acc: DMatrix<f64>,
    q_acc: DMatrix<f64>,
    t15: DMatrix<f64>,
    t15n: DMatrix<f64>,
    /// The yaw direction at the first and at the current estimates (`first_estimates`).
    dirs: DMatrix<f64>,
    /// The Cholesky factor of `P` (`first_estimates`).
    pfac: DMatrix<f64>,
    pending: bool,
}

impl Workspace {
    fn new(max_clones: usize, imu_dim: usize, max_features: usize) -> Self {
        let nc = max_clones + 1;
        let rows = 4 * nc;
        let k = CLONE_DIM * nc + 6;
        let cap = imu_dim + CLONE_DIM * nc;
        let mc = cap - IMU_DIM;
        let nb = 32;
        Self {
            hx: DMatrix::zeros(rows, k),
            hf: DMatrix::zeros(rows, 3),
            r: vec![0.0; rows],
            rr: vec![0.0; rows],
            cols: Vec::with_capacity(k),
            psub: DMatrix::zeros(k, k),
            hp_rows: vec![0.0; rows * k],
            s: DMatrix::zeros(rows, rows),
            a: DMatrix::zeros(mc, mc),
            b: vec![0.0; mc],
            mm2: DMatrix::zeros(mc, mc),
            w: DMatrix::zeros(cap, mc),
            wt: DMatrix::zeros(mc, cap),
            scratch1: DMatrix::zeros(cap.max(rows), nb),
            scratch2: DMatrix::zeros(nb.max(cap), cap.max(rows)),
            dx: vec![0.0; cap],
            views: Vec::with_capacity(2 * nc),
            frames: Vec::with_capacity(nc),
            candidates: Vec::with_capacity(max_features),
            removed: Vec::with_capacity(4),
            phi: DMatrix::zeros(IMU_DIM, IMU_DIM),
            phi_t: DMatrix::zeros(IMU_DIM, IMU_DIM),
            phi_acc: DMatrix::identity(IMU_DIM, IMU_DIM),
            q_acc: DMatrix::zeros(IMU_DIM, IMU_DIM),
            t15: DMatrix::zeros(IMU_DIM, IMU_DIM),
            t15n: DMatrix::zeros(IMU_DIM, cap),
            dirs: DMatrix::zeros(cap, 2),
            pfac: DMatrix::zeros(cap, cap),
            pending: false,
        }
    }
}

/// Camera rotations and the stereo transform, fixed during one batch.
struct BatchGeometry {
    r_bc: Matrix3<f64>,
    r_10: Matrix3<f64>,
    t_10: Vector3<f64>,
}

/// What the gate did with one feature.
enum Gate {
    /// Used, with this many projected rows.
    Accepted(usize),
    /// Rejected by the χ² test.
    Rejected,
    /// No rows left after the projection.
    Empty,
}

/// Result of one batch of feature updates.
#[derive(Debug, Default, Clone, Copy)]
struct BatchStats {
    used: usize,
    gated: usize,
    untriangulated: usize,
    rows: usize,
    applied: bool,
    discarded: bool,
    relinearized: bool,
}

/// The stereo MSCKF. See the [module documentation](self).
#[derive(Debug)]
pub struct Msckf {
    cfg: MsckfConfig,
    gravity: Vector3<f64>,
    noise_diag: SMatrix<f64, 15, 1>,
    chi2_table: Vec<f64>,
    initialized: bool,
    time: f64,
    state: ImuState,
    v_null: Vector3<f64>,
    p_null: Vector3<f64>,
    q_bc: UnitQuaternion<f64>,
    p_bc: Vector3<f64>,
    imu_dim: usize,
    clones: Vec<CloneState>,
    cov: DMatrix<f64>,
    dim: usize,
    imu_buf: VecDeque<ImuSample>,
    last_imu_time: Option<f64>,
    reading: Option<(Vector3<f64>, Vector3<f64>)>,
    tracks: Vec<Track>,
    index: HashMap<u64, usize>,
    spare: Vec<Vec<Obs>>,
    frame_count: u64,
    last_frame_time: Option<f64>,
    tracking_rate: f64,
    ws: Workspace,
    triangulator: Triangulator,
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    /// A deterministic pseudo-random sequence for test matrices, in `[−0.5, 0.5)`.
    pub(super) fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }

    /// Loads the normal equations of the whitened `H` (`rows × n`, zero on the IMU columns) and
    /// `r` into the filter, applies its update, and returns the textbook EKF update
    /// `K = P Hᵀ (H P Hᵀ + I)⁻¹`, `P⁺ = (I − K H) P` with the filter's differences from it:
    /// `(δx, P⁺, max |Δ P⁺|, max |Δ δx|)`.
    fn update_against_textbook(
        f: &mut Msckf,
        p: &DMatrix<f64>,
        h: &DMatrix<f64>,
        r: &DVector<f64>,
    ) -> (DVector<f64>, DMatrix<f64>, f64, f64) {
        let n = f.dim;
        let mc = n - IMU_DIM;
        let hc = h.columns(IMU_DIM, mc).into_owned();
        let a = hc.transpose() * &hc;
        let b = hc.transpose() * r;
        f.ws.a.view_mut((0, 0), (mc, mc)).copy_from(&a);
        f.ws.b[..mc].copy_from_slice(b.as_slice());
        f.apply_update(mc, IMU_DIM).expect("finite update");
        let rows = h.nrows();
        let s = h * p * h.transpose() + DMatrix::identity(rows, rows);
        let k = p * h.transpose() * s.try_inverse().expect("S invertible");
        let dx = &k * r;
        let p_ref = (DMatrix::identity(n, n) - &k * h) * p;
        let got = f.cov.view((0, 0), (n, n)).into_owned();
        let err_p = (&got - &p_ref).abs().max();
        let err_x = (DVector::from_column_slice(&f.ws.dx[..n]) - &dx)
            .abs()
            .max();
        (dx, p_ref, err_p, err_x)
    }

    /// A filter with `clones` clones and a random symmetric positive definite covariance,
    /// which it also returns.
    fn filter_with_random_covariance(
        cfg: MsckfConfig,
        clones: usize,
        seed: &mut u64,
    ) -> (Msckf, DMatrix<f64>) {
        let mut f = Msckf::new(cfg).expect("config");
        f.initialize(0.0, ImuState::default()).expect("init");
        for _ in 0..clones {
            f.augment();
        }
        let n = f.dim;
        let l = DMatrix::from_fn(n, n, |_, _| lcg(seed));
        let p = &l * l.transpose() * 0.01 + DMatrix::identity(n, n) * 1e-3;
        f.cov.view_mut((0, 0), (n, n)).copy_from(&p);
        (f, p)
    }

    /// The per-feature projection and χ² statistic (block-sparse `H P Hᵀ`, Householder on both
    /// sides) equal the dense formula `γ = r_pᵀ (A_fᵀ H P Hᵀ A_f + I)⁻¹ r_p` with `A_f` an
    /// orthonormal basis of the left nullspace of `H_f` (from an SVD), and the accumulated
    /// normal equations equal `H_pᵀ H_p` (lower triangle), `H_pᵀ r_p`; with and without online
    /// extrinsics.
    #[test]
    fn feature_projection_and_chi2_equal_the_dense_formula() {
        for estimate_extrinsics in [false, true] {
            let cfg = MsckfConfig {
                max_clones: 8,
                estimate_extrinsics,
                ..MsckfConfig::default()
            };
            let mut seed = 11u64;
            let (mut f, p) = filter_with_random_covariance(cfg, 7, &mut seed);
            let n = f.dim;
            // Observations in clones 0, 2, 3, 5, 6.
            let seen = [0usize, 2, 3, 5, 6];
            let m = seen.len();
            let rows = 4 * m;
            let k = CLONE_DIM * m + if estimate_extrinsics { 6 } else { 0 };
            let mut h = DMatrix::zeros(rows, n);
            f.ws.cols.clear();
            for (j, &ci) in seen.iter().enumerate() {
                for a in 0..CLONE_DIM {
                    f.ws.cols.push(f.imu_dim + CLONE_DIM * ci + a);
                }
                for rr in 0..4 {
                    for a in 0..CLONE_DIM {
                        h[(4 * j + rr, f.imu_dim + CLONE_DIM * ci + a)] = lcg(&mut seed) * 4.0;
                    }
                    if estimate_extrinsics {
                        for a in 0..6 {
                            h[(4 * j + rr, EXT_THETA + a)] = lcg(&mut seed);
                        }
                    }
                }
            }
            if estimate_extrinsics {
                f.ws.cols.extend(EXT_THETA..EXT_THETA + 6);
            }
            let hf = DMatrix::from_fn(rows, 3, |_, _| lcg(&mut seed) * 3.0);
            let r = DVector::from_fn(rows, |_, _| lcg(&mut seed) * 2.0);
            for (c, &g) in f.ws.cols.clone().iter().enumerate() {
                for rr in 0..rows {
                    f.ws.hx[(rr, c)] = h[(rr, g)];
                }
            }
            f.ws.hf.view_mut((0, 0), (rows, 3)).copy_from(&hf);
            f.ws.r[..rows].copy_from_slice(r.as_slice());
            let gamma = f.project_feature(rows, k, m);
            // Dense reference.
            let u = hf.clone().svd(true, false).u.expect("U");
            // Left nullspace: complete U (rows × 3) to an orthonormal basis by QR of [U | I].
            let mut basis = DMatrix::zeros(rows, rows);
            basis.view_mut((0, 0), (rows, 3)).copy_from(&u);
            basis
                .view_mut((0, 3), (rows, rows - 3))
                .copy_from(&DMatrix::identity(rows, rows - 3));
            let q = basis.qr().q();
            let af = q.columns(3, rows - 3).into_owned();
            assert!(
                (hf.transpose() * &af).abs().max() < 1e-12,
                "A_f spans the nullspace"
            );
            let hp = af.transpose() * &h;
            let rp = af.transpose() * &r;
            let s = &hp * &p * hp.transpose() + DMatrix::identity(rows - 3, rows - 3);
            let expected = (rp.transpose() * s.try_inverse().expect("S") * &rp)[(0, 0)];
            assert!(
                (gamma - expected).abs() < 1e-9 * expected.max(1.0),
                "extrinsics {estimate_extrinsics}: γ {gamma} vs dense {expected}"
            );
            // The normal equations it accumulates.
            let mc = n - IMU_DIM;
            f.ws.a.view_mut((0, 0), (mc, mc)).fill(0.0);
            f.ws.b[..mc].fill(0.0);
            f.ws.hx.view_mut((0, 0), (rows, k)).fill(0.0);
            for (c, &g) in f.ws.cols.clone().iter().enumerate() {
                for rr in 0..rows {
                    f.ws.hx[(rr, c)] = h[(rr, g)];
                }
            }
            f.ws.hf.view_mut((0, 0), (rows, 3)).copy_from(&hf);
            f.ws.r[..rows].copy_from_slice(r.as_slice());
            f.chi2_table.iter_mut().for_each(|x| *x = f64::INFINITY);
            assert!(matches!(
                f.gate_and_accumulate(rows, k, m),
                Gate::Accepted(_)
            ));
            let hpc = hp.columns(IMU_DIM, mc).into_owned();
            let a_ref = hpc.transpose() * &hpc;
            let b_ref = hpc.transpose() * &rp;
            // The lower triangle is accumulated (all the update reads).
            let a_got = f.ws.a.view((0, 0), (mc, mc)).lower_triangle();
            assert!((&a_got - a_ref.lower_triangle()).abs().max() < 1e-9, "HᵀH");
            let b_got = DVector::from_column_slice(&f.ws.b[..mc]);
            assert!((&b_got - &b_ref).abs().max() < 1e-9, "Hᵀr");
        }
    }

    /// A batch whose normal equations are rank-deficient in directions that are not zero
    /// columns (here `H = B C` of rank 21 on 42 columns with column scales 300 : 1, as when few
    /// features see many clones): the update still equals the textbook EKF update, so the rank
    /// test drops no genuine information (its threshold is far below these problems' smallest
    /// genuine pivots). The round-off side is `round_off_in_the_normal_equations_adds_no_information`.
    #[test]
    fn rank_deficient_normal_equations_give_the_textbook_update() {
        let cfg = MsckfConfig {
            max_clones: 8,
            ..MsckfConfig::default()
        };
        let mut worst = 0.0f64;
        for trial in 0..40u64 {
            let mut seed = 1000 + trial;
            let (mut f, p) = filter_with_random_covariance(cfg.clone(), 7, &mut seed);
            let n = f.dim;
            let mc = n - IMU_DIM;
            let rank = 21;
            let rows = 60;
            // Columns of very different scales, as angles and positions have.
            let b = DMatrix::from_fn(rows, rank, |_, _| lcg(&mut seed) * 30.0);
            let c = DMatrix::from_fn(rank, mc, |_, j| {
                lcg(&mut seed) * if j % 6 < 3 { 300.0 } else { 1.0 }
            });
            let hc = &b * &c;
            let mut h = DMatrix::zeros(rows, n);
            h.columns_mut(IMU_DIM, mc).copy_from(&hc);
            let r = DVector::from_fn(rows, |_, _| lcg(&mut seed));
            let (dx, p_ref, err_p, err_x) = update_against_textbook(&mut f, &p, &h, &r);
            let (err_p, err_x) = (err_p / p_ref.abs().max(), err_x / dx.abs().max());
            worst = worst.max(err_p).max(err_x);
        }
        assert!(worst < 1e-6, "worst relative error {worst:e}");
    }

    /// Round-off in the normal equations must not become information. `A = HᵀH + E` with `H`
    /// of rank 21 on 42 clone columns (scales 300 : 1) and `E` a symmetric perturbation of
    /// 1e-11 of each entry's scale `√(a_ii a_jj)` (what forming `A` in floating point can leave
    /// in its null space, with a margin): the update must leave
    /// the information `Nᵀ P⁻¹ N` along the null space `N` of `H` unchanged, as the exact update
    /// does. Accepting the perturbation's pivots as rank puts measurements there.
    #[test]
    fn round_off_in_the_normal_equations_adds_no_information() {
        let cfg = MsckfConfig {
            max_clones: 8,
            ..MsckfConfig::default()
        };
        let mut worst = 0.0f64;
        for trial in 0..20u64 {
            let mut seed = 5000 + trial;
            let (mut f, p) = filter_with_random_covariance(cfg.clone(), 7, &mut seed);
            let n = f.dim;
            let mc = n - IMU_DIM;
            let (rank, rows) = (21, 60);
            let b = DMatrix::from_fn(rows, rank, |_, _| lcg(&mut seed) * 30.0);
            let c = DMatrix::from_fn(rank, mc, |_, j| {
                lcg(&mut seed) * if j % 6 < 3 { 300.0 } else { 1.0 }
            });
            let hc = &b * &c;
            let r = DVector::from_fn(rows, |_, _| lcg(&mut seed));
            let mut a = hc.transpose() * &hc;
            // Round-off of a product is relative to its factors: |E_ij| ~ 1e-11 √(a_ii a_jj).
            let d: Vec<f64> = (0..mc).map(|i| a[(i, i)].sqrt()).collect();
            let e = DMatrix::from_fn(mc, mc, |i, j| lcg(&mut seed) * 1e-11 * d[i] * d[j]);
            a += (&e + e.transpose()) * 0.5;
            f.ws.a.view_mut((0, 0), (mc, mc)).copy_from(&a);
            f.ws.b[..mc].copy_from_slice((hc.transpose() * &r).as_slice());
            f.apply_update(mc, IMU_DIM).expect("finite update");
            // Null space of H (in the full state) from the SVD of its clone columns.
            let svd = hc.clone().svd(false, true);
            let vt = svd.v_t.expect("V");
            let mut null = DMatrix::zeros(n, mc - rank);
            for (k, i) in (rank..mc).enumerate() {
                for j in 0..mc {
                    null[(IMU_DIM + j, k)] = vt[(i, j)];
                }
            }
            let info = |cov: &DMatrix<f64>| {
                let inv = cov.clone().cholesky().expect("SPD").inverse();
                null.transpose() * inv * &null
            };
            let before = info(&p);
            let after = info(&f.cov.view((0, 0), (n, n)).into_owned());
            worst = worst.max((&after - &before).abs().max() / before.abs().max());
        }
        // With the rank test 1e-11; taking the perturbation's pivots as rank, 1e-6.
        assert!(
            worst < 1e-8,
            "information along null(H) changed by {worst:e} (relative)"
        );
    }

    /// The compressed normal-equation update equals the textbook EKF update
    /// `K = P Hᵀ (H P Hᵀ + I)⁻¹`, `P⁺ = (I − K H) P`, on a random problem with more rows than
    /// columns and a rank-deficient H (one clone unobserved).
    #[test]
    fn compressed_update_equals_dense_ekf_update() {
        let cfg = MsckfConfig {
            max_clones: 6,
            ..MsckfConfig::default()
        };
        let mut seed = 7u64;
        let (mut f, p) = filter_with_random_covariance(cfg, 5, &mut seed);
        let n = f.dim;
        let mc = n - IMU_DIM;
        let rows = 3 * mc;
        let mut h = DMatrix::zeros(rows, n);
        for r in 0..rows {
            // Leave the last clone (6 columns) unobserved.
            for c in IMU_DIM..n - 6 {
                h[(r, c)] = lcg(&mut seed) * 3.0;
            }
        }
        let r = DVector::from_fn(rows, |_, _| lcg(&mut seed));
        let (dx, p_ref, err_p, err_x) = update_against_textbook(&mut f, &p, &h, &r);
        assert!(err_p < 1e-10, "covariance differs by {err_p:e}");
        assert!(err_x < 1e-10, "correction differs by {err_x:e}");
        assert!(
            dx.norm() > 1e-3 && (&p - &p_ref).abs().max() > 1e-4,
            "a real update"
        );
    }

    /// The Householder projection annihilates H_f and keeps an orthonormal row basis.
    #[test]
    fn nullspace_projection_is_orthogonal_to_the_feature_jacobian() {
        let rows = 12;
        let cols = 7;
        let mut seed = 3u64;
        let hf0 = DMatrix::from_fn(rows, 3, |_, _| lcg(&mut seed));
        let hx0 = DMatrix::from_fn(rows, cols, |_, _| lcg(&mut seed));
        let r0: Vec<f64> = (0..rows).map(|_| lcg(&mut seed)).collect();
        // Projecting [H_x | H_f | r] together: the H_f block must vanish.
        let mut hx = DMatrix::zeros(rows, cols + 3);
        hx.columns_mut(0, cols).copy_from(&hx0);
        hx.columns_mut(cols, 3).copy_from(&hf0);
        let mut hf = hf0.clone();
        let mut r = r0.clone();
        let out = linalg::nullspace_project(&mut hf, &mut hx, &mut r, rows, cols + 3);
        assert_eq!(out, rows - 3);
        let projected_hf = hx.view((0, cols), (out, 3));
        assert!(projected_hf.abs().max() < 1e-14);
        // Gram matrices agree on the complement: ‖A_fᵀ y‖ = ‖(I − Π_f) y‖ for y = r.
        let rv = DVector::from_column_slice(&r0);
        let proj = &hf0 * (hf0.transpose() * &hf0).try_inverse().expect("rank 3") * hf0.transpose();
        let resid = (&rv - &proj * &rv).norm();
        let got = DVector::from_column_slice(&r[..out]).norm();
        assert!((resid - got).abs() < 1e-13, "{resid} vs {got}");
    }

    #[test]
    fn blocked_cholesky_and_right_solve_match_nalgebra() {
        let m = 70; // spans three blocks
        let mut seed = 11u64;
        let l0 = DMatrix::from_fn(m, m, |_, _| lcg(&mut seed));
        let a = &l0 * l0.transpose() + DMatrix::identity(m, m);
        let mut buf = a.clone();
        let mut t1 = DMatrix::zeros(m, linalg::NB);
        let mut t2 = DMatrix::zeros(linalg::NB.max(m), m);
        let rank = linalg::cholesky_lower(
            &mut buf,
            m,
            linalg::PivotTolerance::positive_definite(),
            &mut t1,
            &mut t2,
        );
        assert_eq!(rank, m);
        let reference = a.clone().cholesky().expect("SPD").l();
        let got = buf.lower_triangle();
        assert!((&got - &reference).abs().max() < 1e-10);
        let n = 9;
        let w0 = DMatrix::from_fn(n, m, |_, _| lcg(&mut seed));
        let mut w = w0.clone();
        linalg::right_solve_lower_transpose(&mut w, n, &buf, m, &mut t2);
        assert!((&w * reference.transpose() - &w0).abs().max() < 1e-10);
    }

    /// `propagation::discrete_noise`, now the filter's only `Q_d`, equals the gemm form the
    /// filter used before (`½h (Φ D) Φᵀ` accumulated by `gemm`, then `½h D` on the diagonal)
    /// to 1e-15 relative on a real transition.
    #[test]
    fn discrete_noise_equals_the_former_gemm_form() {
        use super::propagation::{ImuInterval, discrete_noise, rk4_step};
        let state = ImuState {
            orientation: UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7),
            velocity: Vector3::new(0.5, -0.1, 0.02),
            ..ImuState::default()
        };
        let input = ImuInterval {
            dt: 0.005,
            gyro0: Vector3::new(0.01, -0.02, 0.3),
            gyro1: Vector3::new(0.02, -0.01, 0.31),
            accel0: Vector3::new(0.4, 0.1, 9.7),
            accel1: Vector3::new(0.35, 0.12, 9.9),
        };
        let (_, phi) = rk4_step(&state, &Vector3::new(0.0, 0.0, -9.81), &input);
        let d = continuous_noise_diagonal(&config::ImuNoise::default());
        let h = input.dt;
        let q = discrete_noise(&phi, &d, h);
        // The former code, on the filter's column-major buffers.
        let phi_m = DMatrix::from_column_slice(IMU_DIM, IMU_DIM, phi.as_slice());
        let mut phi_t = DMatrix::zeros(IMU_DIM, IMU_DIM);
        transpose_into(&phi_m, IMU_DIM, IMU_DIM, &mut phi_t);
        let mut t = DMatrix::zeros(IMU_DIM, IMU_DIM);
        for c in 0..IMU_DIM {
            for r in 0..IMU_DIM {
                t[(r, c)] = phi_m[(r, c)] * d[c];
            }
        }
        let mut former = DMatrix::zeros(IMU_DIM, IMU_DIM);
        let d15 = (IMU_DIM, IMU_DIM, IMU_DIM);
        gemm(
            0.5 * h,
            at(&t, 0, 0),
            at(&phi_t, 0, 0),
            1.0,
            at_mut(&mut former, 0, 0),
            d15,
        );
        for i in 0..IMU_DIM {
            former[(i, i)] += 0.5 * h * d[i];
        }
        let scale = former.abs().max();
        assert!(scale > 0.0);
        for (a, b) in q.iter().zip(former.iter()) {
            assert!((a - b).abs() <= 1e-15 * scale, "{a} vs {b}");
        }
    }
}
