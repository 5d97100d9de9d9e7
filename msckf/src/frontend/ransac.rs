//! Temporal outlier rejection by gyro-aided two-point RANSAC (as the S-MSCKF front end).
//!
//! With the camera's rotation between frames known from the gyro, `x1 ≅ R x0 + t`, the epipolar
//! constraint `x1ᵀ [t]× R x0 = 0` is linear in the translation direction:
//! `aᵢ · t = 0` with `aᵢ = (R x0ᵢ) × x1ᵢ`. Two correspondences give `t = a₁ × a₂`; a
//! correspondence is an inlier when its epipolar distance `|x1ᵀ E x0| / ‖(E x0)₁,₂‖` (normalised
//! units, `E = [t]× R`) is below the threshold. When the median rotation-compensated motion is
//! below the threshold the translation is unobservable (standing still or rotating in place)
//! and every correspondence within the threshold of its rotated position is an inlier.
//! Iterations adapt to the inlier ratio for the requested confidence; the best model's
//! translation is then refined on its consensus set (least squares on `aᵢ · t = 0`).

use crate::error::ImageError;
use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};
use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Parameters of the RANSAC.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct RansacConfig {
    /// Inlier threshold, normalised units (pixels / focal length).
    pub threshold: f64,
    /// Probability of drawing at least one all-inlier sample.
    pub confidence: f64,
    /// Upper bound of the iterations.
    pub max_iterations: u32,
    /// Seed of the sample generator (the result is deterministic for a seed).
    pub seed: u64,
}

impl Default for RansacConfig {
    /// 1 px at a 460 px focal length, 99 % confidence, at most 200 iterations.
    fn default() -> Self {
        Self {
            threshold: 1.0 / 460.0,
            confidence: 0.99,
            max_iterations: 200,
            seed: 0x5eed,
        }
    }
}

/// Two-point RANSAC with buffers reused between calls.
#[derive(Debug, Clone)]
pub struct TwoPointRansac {
    config: RansacConfig,
    rng: Xoshiro256PlusPlus,
    rotated: Vec<Vector3<f64>>,
    constraints: Vec<Vector3<f64>>,
    best: Vec<bool>,
    scratch: Vec<f64>,
}

impl TwoPointRansac {
    /// A RANSAC with `config`.
    ///
    /// # Errors
    /// [`ImageError::InvalidRansacConfig`] for a non-positive threshold, a confidence outside
    /// (0, 1) or zero iterations.
    pub fn new(config: RansacConfig) -> Result<Self, ImageError> {
        let bad = |reason| Err(ImageError::InvalidRansacConfig { reason });
        if !(config.threshold > 0.0 && config.threshold.is_finite()) {
            return bad("the threshold must be positive and finite");
        }
        if !(config.confidence > 0.0 && config.confidence < 1.0) {
            return bad("the confidence must be in (0, 1)");
        }
        if config.max_iterations == 0 {
            return bad("at least one iteration");
        }
        Ok(Self {
            config,
            rng: Xoshiro256PlusPlus::seed_from_u64(config.seed),
            rotated: Vec::new(),
            constraints: Vec::new(),
            best: Vec::new(),
            scratch: Vec::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &RansacConfig {
        &self.config
    }

    /// Classifies the correspondences `(prev[i], cur[i])` (undistorted normalised coordinates)
    /// given the rotation `r_cur_prev` (a direction `x` of the previous camera frame is
    /// `r_cur_prev · x` in the current one): `inliers[i]` is set. Non-finite points are outliers.
    /// Fewer than 3 finite correspondences cannot be tested and are all inliers. The generator
    /// is re-seeded on every call, so equal input gives equal output.
    ///
    /// # Errors
    /// [`ImageError::LengthMismatch`] when the slices differ in length.
    pub fn classify(
        &mut self,
        prev: &[Vector2<f64>],
        cur: &[Vector2<f64>],
        r_cur_prev: &Rotation3<f64>,
        inliers: &mut Vec<bool>,
    ) -> Result<(), ImageError> {
        if prev.len() != cur.len() {
            return Err(ImageError::LengthMismatch {
                expected: prev.len(),
                got: cur.len(),
            });
        }
        self.rng = Xoshiro256PlusPlus::seed_from_u64(self.config.seed);
        let n = prev.len();
        inliers.clear();
        inliers.extend(
            prev.iter()
                .zip(cur)
                .map(|(a, b)| a.iter().chain(b.iter()).all(|v| v.is_finite())),
        );
        let finite: usize = inliers.iter().filter(|&&f| f).count();
        if finite < 3 {
            return Ok(());
        }
        let thr = self.config.threshold;
        self.rotated.clear();
        self.rotated.extend(
            prev.iter()
                .map(|p| r_cur_prev * Vector3::new(p.x, p.y, 1.0)),
        );
        // Rotation-compensated motion: tiny for every point means no observable translation.
        self.scratch.clear();
        for k in 0..n {
            if inliers[k] {
                let q = self.rotated[k];
                let d = (Vector2::new(q.x / q.z, q.y / q.z) - cur[k]).norm();
                self.scratch
                    .push(if d.is_finite() { d } else { f64::INFINITY });
            }
        }
        self.scratch.sort_by(f64::total_cmp);
        if self.scratch[self.scratch.len() / 2] < thr {
            for k in 0..n {
                if inliers[k] {
                    let q = self.rotated[k];
                    let d = (Vector2::new(q.x / q.z, q.y / q.z) - cur[k]).norm();
                    inliers[k] = d < 3.0 * thr;
                }
            }
            return Ok(());
        }
        self.constraints.clear();
        self.constraints.extend(
            self.rotated
                .iter()
                .zip(cur)
                .map(|(q, c)| q.cross(&Vector3::new(c.x, c.y, 1.0))),
        );
        self.best.clear();
        self.best.resize(n, false);
        let mut best_count = 0usize;
        let mut needed = self.config.max_iterations as f64;
        let mut it = 0u32;
        while f64::from(it) < needed.min(f64::from(self.config.max_iterations)) {
            it += 1;
            let (i, j) = (self.draw(n), self.draw(n));
            if i == j || !inliers[i] || !inliers[j] {
                continue;
            }
            let t = self.constraints[i].cross(&self.constraints[j]);
            let norm = t.norm();
            if norm.is_nan() || norm <= 1e-12 {
                continue;
            }
            let e = (t / norm).cross_matrix() * r_cur_prev.matrix();
            let count = (0..n)
                .filter(|&k| inliers[k] && epipolar_distance(&e, &prev[k], &cur[k]) < thr)
                .count();
            if count > best_count {
                best_count = count;
                for k in 0..n {
                    self.best[k] = inliers[k] && epipolar_distance(&e, &prev[k], &cur[k]) < thr;
                }
                let ratio = best_count as f64 / finite as f64;
                let p_good = ratio * ratio;
                needed = if p_good >= 1.0 {
                    0.0
                } else {
                    (1.0 - self.config.confidence).ln() / (1.0 - p_good).ln()
                };
            }
        }
        if best_count == 0 {
            // No sample produced a model (all constraints degenerate): keep the finite ones.
            return Ok(());
        }
        // Refine the translation on the consensus set (the direction minimising Σ (aᵢ·t)²,
        // the smallest eigenvector of Σ aᵢ aᵢᵀ) and classify again, twice.
        for _ in 0..2 {
            let mut m = Matrix3::zeros();
            for (a, _) in self.constraints.iter().zip(&self.best).filter(|(_, b)| **b) {
                let a = a.normalize();
                if a.iter().all(|v| v.is_finite()) {
                    m += a * a.transpose();
                }
            }
            let eig = m.symmetric_eigen();
            let (k, _) =
                eig.eigenvalues
                    .iter()
                    .enumerate()
                    .fold(
                        (0, f64::INFINITY),
                        |acc, (i, &v)| if v < acc.1 { (i, v) } else { acc },
                    );
            let t = eig.eigenvectors.column(k).into_owned();
            if !t.iter().all(|v| v.is_finite()) {
                break;
            }
            let e = t.cross_matrix() * r_cur_prev.matrix();
            let mut count = 0;
            for k in 0..n {
                self.best[k] = inliers[k] && epipolar_distance(&e, &prev[k], &cur[k]) < thr;
                count += usize::from(self.best[k]);
            }
            if count < 2 {
                break;
            }
        }
        inliers.copy_from_slice(&self.best);
        Ok(())
    }

    /// A uniform index below `n`.
    fn draw(&mut self, n: usize) -> usize {
        (self.rng.next_u64() % n as u64) as usize
    }
}

/// `|x1ᵀ E x0| / ‖(E x0)₁,₂‖`, normalised units.
fn epipolar_distance(e: &Matrix3<f64>, x0: &Vector2<f64>, x1: &Vector2<f64>) -> f64 {
    let line = e * Vector3::new(x0.x, x0.y, 1.0);
    let d = (line.x * x1.x + line.y * x1.y + line.z).abs() / line.xy().norm();
    if d.is_nan() { f64::INFINITY } else { d }
}
