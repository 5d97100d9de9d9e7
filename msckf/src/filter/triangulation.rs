//! Feature triangulation: Gauss–Newton with Levenberg–Marquardt damping on the anchored inverse
//! depth `(α, β, ρ) = (x/z, y/z, 1/z)` of the point in the anchor camera, over every camera
//! (cam0 and cam1 of every clone) that observed it, followed by sanity checks.
//!
//! In camera `i` with `p_i = R_iA p_A + t_iA`, the scaled point is
//! `h_i = R_iA (α, β, 1)ᵀ + ρ t_iA` and the prediction is `(h_x/h_z, h_y/h_z)`.

use super::config::TriangulationConfig;
use nalgebra::{Matrix2x3, Matrix3, Vector2, Vector3};

/// One camera observing the feature: its pose and the measured normalised coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraView {
    /// Rotation world → camera (`p_c = r_cw p_w + t_cw`).
    pub r_cw: Matrix3<f64>,
    /// Translation world → camera, m.
    pub t_cw: Vector3<f64>,
    /// Measured undistorted normalised coordinates `(x/z, y/z)`.
    pub obs: Vector2<f64>,
}

/// A triangulated feature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Triangulated {
    /// Position in the world frame, m.
    pub position: Vector3<f64>,
    /// RMS reprojection residual over all views, normalised units.
    pub rms_residual: f64,
    /// Levenberg–Marquardt iterations used.
    pub iterations: usize,
}

/// Why a feature could not be triangulated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum TriangulationFailure {
    /// Fewer than two views, or an observation is not finite.
    NotEnoughViews,
    /// The estimate is behind or too close to (or too far from) an observing camera.
    BadDepth,
    /// The camera centres are too close for the depth (too little parallax).
    SmallBaseline,
    /// The reprojection residual is too large (an outlier track).
    LargeResidual,
    /// The normal equations were singular or the solution not finite.
    Degenerate,
}

/// Prediction `(h_x/h_z, h_y/h_z)` and its Jacobian with respect to `(α, β, ρ)` for a camera at
/// `(r_ia, t_ia)` relative to the anchor. `None` when `h_z ≤ 0`.
pub fn inverse_depth_projection(
    r_ia: &Matrix3<f64>,
    t_ia: &Vector3<f64>,
    x: &Vector3<f64>,
) -> Option<(Vector2<f64>, Matrix2x3<f64>)> {
    let h = r_ia * Vector3::new(x.x, x.y, 1.0) + t_ia * x.z;
    if h.z.is_nan() || h.z <= 0.0 {
        return None;
    }
    let iz = 1.0 / h.z;
    let pred = Vector2::new(h.x * iz, h.y * iz);
    let dpi = Matrix2x3::new(iz, 0.0, -h.x * iz * iz, 0.0, iz, -h.y * iz * iz);
    let mut dh = Matrix3::zeros();
    dh.set_column(0, &r_ia.column(0));
    dh.set_column(1, &r_ia.column(1));
    dh.set_column(2, t_ia);
    Some((pred, dpi * dh))
}

/// Relative pose of a view w.r.t. the anchor, `[R_iA (column-major 9), t_iA (3)]`, and its
/// observation.
type Rel = ([f64; 12], [f64; 2]);

/// Scaled point `h`, prediction residual and Jacobian rows of one view (scalar code: this is
/// the innermost loop of the update).
#[inline]
fn residual_and_jacobian(rel: &Rel, x: &[f64; 3]) -> Option<([f64; 2], [[f64; 3]; 2])> {
    let (m, z) = rel;
    let h = [
        m[0] * x[0] + m[3] * x[1] + m[6] + m[9] * x[2],
        m[1] * x[0] + m[4] * x[1] + m[7] + m[10] * x[2],
        m[2] * x[0] + m[5] * x[1] + m[8] + m[11] * x[2],
    ];
    if h[2].is_nan() || h[2] <= 0.0 {
        return None;
    }
    let iz = 1.0 / h[2];
    let (u, v) = (h[0] * iz, h[1] * iz);
    let cols = [[m[0], m[1], m[2]], [m[3], m[4], m[5]], [m[9], m[10], m[11]]];
    let mut j = [[0.0; 3]; 2];
    for (k, c) in cols.iter().enumerate() {
        j[0][k] = (c[0] - u * c[2]) * iz;
        j[1][k] = (c[1] - v * c[2]) * iz;
    }
    Some(([z[0] - u, z[1] - v], j))
}

/// Gauss–Newton / Levenberg–Marquardt triangulation with its scratch space (allocated once).
#[derive(Debug, Clone)]
pub struct Triangulator {
    cfg: TriangulationConfig,
    rel: Vec<Rel>,
}

impl Triangulator {
    /// A triangulator for features seen by up to `max_views` cameras.
    pub fn new(cfg: TriangulationConfig, max_views: usize) -> Self {
        Self {
            cfg,
            rel: Vec::with_capacity(max_views),
        }
    }

    fn cost(&self, x: &[f64; 3]) -> Option<f64> {
        let mut c = 0.0;
        for r in &self.rel {
            let (e, _) = residual_and_jacobian(r, x)?;
            c += e[0] * e[0] + e[1] * e[1];
        }
        Some(c)
    }

    /// Triangulates a feature seen in `views` with `views[anchor]` as the anchor camera.
    ///
    /// # Errors
    /// A [`TriangulationFailure`] naming the failed check.
    pub fn triangulate(
        &mut self,
        views: &[CameraView],
        anchor: usize,
    ) -> Result<Triangulated, TriangulationFailure> {
        let cfg = self.cfg;
        if views.len() < 2 || anchor >= views.len() {
            return Err(TriangulationFailure::NotEnoughViews);
        }
        if views
            .iter()
            .any(|v| !(v.obs.x.is_finite() && v.obs.y.is_finite()))
        {
            return Err(TriangulationFailure::NotEnoughViews);
        }
        let a = &views[anchor];
        let r_aw_t = a.r_cw.transpose();
        self.rel.clear();
        // Linear initial depth: b_i × (R_iA b_A d + t_iA) = 0 in least squares over all views.
        let b_a = Vector3::new(a.obs.x, a.obs.y, 1.0);
        let (mut num, mut den) = (0.0, 0.0);
        for v in views {
            let r = v.r_cw * r_aw_t;
            let t = v.t_cw - r * a.t_cw;
            let b = Vector3::new(v.obs.x, v.obs.y, 1.0);
            let c = b.cross(&(r * b_a));
            let e = b.cross(&t);
            num -= c.dot(&e);
            den += c.dot(&c);
            let mut m = [0.0; 12];
            m[..9].copy_from_slice(r.as_slice());
            m[9..].copy_from_slice(t.as_slice());
            self.rel.push((m, [v.obs.x, v.obs.y]));
        }
        let mut depth = if den > 0.0 { num / den } else { -1.0 };
        if !(depth.is_finite() && depth > cfg.min_depth) {
            depth = (cfg.min_depth * cfg.max_depth).sqrt().min(10.0);
        }
        let mut x = [a.obs.x, a.obs.y, 1.0 / depth];
        let mut cost = self.cost(&x).ok_or(TriangulationFailure::BadDepth)?;
        let mut lambda: f64 = 1e-3;
        let mut iterations = 0;
        for _ in 0..cfg.max_iterations {
            iterations += 1;
            let mut h = Matrix3::<f64>::zeros();
            let mut g = Vector3::<f64>::zeros();
            for r in &self.rel {
                let (e, j) = residual_and_jacobian(r, &x).ok_or(TriangulationFailure::BadDepth)?;
                for p in 0..3 {
                    g[p] += j[0][p] * e[0] + j[1][p] * e[1];
                    for q in 0..3 {
                        h[(p, q)] += j[0][p] * j[0][q] + j[1][p] * j[1][q];
                    }
                }
            }
            let mut step_taken = false;
            let mut converged = false;
            for _ in 0..10 {
                let mut hd = h;
                for i in 0..3 {
                    hd[(i, i)] += lambda * h[(i, i)].max(1e-12);
                }
                let Some(dx) = hd.cholesky().map(|c| c.solve(&g)) else {
                    lambda *= 10.0;
                    continue;
                };
                let xn = [x[0] + dx[0], x[1] + dx[1], x[2] + dx[2]];
                match self.cost(&xn) {
                    Some(cn) if cn <= cost => {
                        x = xn;
                        converged = dx.amax() < 1e-9 || cost - cn <= 1e-14 * cost;
                        cost = cn;
                        lambda = (lambda / 10.0).max(1e-10);
                        step_taken = true;
                        break;
                    }
                    _ => lambda = (lambda * 10.0).min(1e12),
                }
            }
            if !step_taken || converged {
                break;
            }
        }
        let x = Vector3::new(x[0], x[1], x[2]);
        if !x.iter().all(|v| v.is_finite()) {
            return Err(TriangulationFailure::Degenerate);
        }
        if x.z.is_nan() || x.z <= 0.0 {
            return Err(TriangulationFailure::BadDepth);
        }
        let depth = 1.0 / x.z;
        if depth < cfg.min_depth || depth > cfg.max_depth {
            return Err(TriangulationFailure::BadDepth);
        }
        let p_a = Vector3::new(x.x, x.y, 1.0) * depth;
        let p_w = r_aw_t * (p_a - a.t_cw);
        let mut max_baseline: f64 = 0.0;
        let c_a = -(r_aw_t * a.t_cw);
        for v in views {
            let pc = v.r_cw * p_w + v.t_cw;
            if pc.z < cfg.min_depth {
                return Err(TriangulationFailure::BadDepth);
            }
            let c = -(v.r_cw.transpose() * v.t_cw);
            max_baseline = max_baseline.max((c - c_a).norm());
        }
        if max_baseline * cfg.max_depth_baseline_ratio < depth {
            return Err(TriangulationFailure::SmallBaseline);
        }
        let rms = (cost / views.len() as f64 / 2.0).sqrt();
        if rms > cfg.max_rms_residual {
            return Err(TriangulationFailure::LargeResidual);
        }
        Ok(Triangulated {
            position: p_w,
            rms_residual: rms,
            iterations,
        })
    }
}
