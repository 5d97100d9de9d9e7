//! Trajectory evaluation: TUM files, timestamp association, Umeyama alignment (SE(3) or Sim(3)),
//! absolute (APE/ATE) and relative (RPE) pose errors — the quantities the `evo` package reports.
//!
//! Association follows `evo`: for every pose of the shorter trajectory, the pose of the longer
//! one closest in time, kept if within `max_diff` seconds. The alignment is Umeyama's
//! closed-form least squares `min Σ ‖p_ref − (s R p_est + t)‖²` over the associated positions.
//!
//! ```
//! use msckf::eval::{Align, Trajectory, ape};
//! use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
//!
//! let reference = Trajectory::from_tum_str("0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 2 1 0 0 0 0 1\n")?;
//! // The same path, shifted and turned by 90° about z: SE(3) alignment removes it exactly.
//! let shift = Isometry3::from_parts(
//!     Translation3::new(5.0, -2.0, 1.0),
//!     UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.5707963267948966),
//! );
//! let estimate = Trajectory::new(
//!     reference.timestamps().to_vec(),
//!     reference.poses().iter().map(|p| shift * p).collect(),
//! )?;
//! let result = ape(&reference, &estimate, Align::Se3, 0.01)?;
//! assert!(result.rmse < 1e-9);
//! # Ok::<(), msckf::eval::EvalError>(())
//! ```

use crate::rows::{BadRow, BadRowPolicy, ReadError, Separator, for_each_row_of, numbers};
use nalgebra::{Isometry3, Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3};
use std::path::Path;
use thiserror::Error;

/// Errors of trajectory evaluation.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum EvalError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A line of a TUM file is malformed.
    #[error("line {line}: {reason}")]
    Parse {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// Timestamps and poses differ in number, or timestamps are not strictly increasing.
    #[error("invalid trajectory: {0}")]
    Invalid(String),
    /// Too few associated poses for the requested computation.
    #[error("{got} associated poses, at least {needed} needed")]
    TooFewPairs {
        /// Pairs found.
        got: usize,
        /// Pairs needed.
        needed: usize,
    },
    /// The associated positions do not determine an alignment (all equal, or collinear when a
    /// rotation is sought).
    #[error("the positions do not determine an alignment: {0}")]
    Degenerate(&'static str),
}

/// A trajectory file's layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Format {
    /// TUM: `t x y z qx qy qz qw`, seconds, whitespace separated.
    Tum,
    /// EuRoC `state_groundtruth_estimate0/data.csv`: `ns, px, py, pz, qw, qx, qy, qz, …`.
    EurocGroundTruth,
}

impl Format {
    /// EuRoC ground truth for a `.csv` file, TUM otherwise.
    pub fn from_path(path: &Path) -> Self {
        match path.extension().and_then(|e| e.to_str()) {
            Some(e) if e.eq_ignore_ascii_case("csv") => Self::EurocGroundTruth,
            _ => Self::Tum,
        }
    }
}

/// A trajectory: strictly increasing timestamps (seconds) and poses `T_world_body`.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    timestamps: Vec<f64>,
    poses: Vec<Isometry3<f64>>,
}

impl Trajectory {
    /// A trajectory from its parts.
    ///
    /// # Errors
    /// [`EvalError::Invalid`] when the lengths differ, a value is not finite or the timestamps
    /// are not strictly increasing.
    pub fn new(timestamps: Vec<f64>, poses: Vec<Isometry3<f64>>) -> Result<Self, EvalError> {
        if timestamps.len() != poses.len() {
            return Err(EvalError::Invalid(format!(
                "{} timestamps but {} poses",
                timestamps.len(),
                poses.len()
            )));
        }
        if let Some(k) = (1..timestamps.len()).find(|&k| {
            timestamps[k].partial_cmp(&timestamps[k - 1]) != Some(std::cmp::Ordering::Greater)
        }) {
            return Err(EvalError::Invalid(format!(
                "stamp {} at index {k} is not after {}",
                timestamps[k],
                timestamps[k - 1]
            )));
        }
        let finite = |p: &Isometry3<f64>| {
            p.translation.vector.iter().all(|v| v.is_finite())
                && p.rotation.coords.iter().all(|v| v.is_finite())
        };
        if let Some(k) =
            (0..poses.len()).find(|&k| !timestamps[k].is_finite() || !finite(&poses[k]))
        {
            return Err(EvalError::Invalid(format!("pose {k} is not finite")));
        }
        Ok(Self { timestamps, poses })
    }

    /// Parses TUM text: `t x y z qx qy qz qw` per line, whitespace separated; `#` comments and
    /// blank lines are skipped. Quaternions are normalised. The first bad line is an error.
    ///
    /// # Errors
    /// [`EvalError::Parse`] naming the line; [`EvalError::Invalid`] as [`Trajectory::new`].
    pub fn from_tum_str(text: &str) -> Result<Self, EvalError> {
        Self::read(
            text.as_bytes(),
            "TUM text",
            Format::Tum,
            BadRowPolicy::Strict,
        )
        .map(|(t, _)| t)
    }

    /// Reads a TUM file; the first bad line is an error.
    ///
    /// # Errors
    /// [`EvalError::Io`], then as [`Trajectory::from_tum_str`].
    pub fn load_tum(path: impl AsRef<Path>) -> Result<Self, EvalError> {
        Self::load(path, Format::Tum, BadRowPolicy::Strict).map(|(t, _)| t)
    }

    /// Reads a trajectory file in `format`, bad rows handled by `policy`; returns the
    /// trajectory and the rows skipped (always none with [`BadRowPolicy::Strict`]). With
    /// [`BadRowPolicy::Skip`] a row whose stamp is not after the previous kept one is skipped
    /// too.
    ///
    /// # Errors
    /// [`EvalError::Io`], [`EvalError::Parse`] (strict) naming the line, [`EvalError::Invalid`]
    /// as [`Trajectory::new`].
    pub fn load(
        path: impl AsRef<Path>,
        format: Format,
        policy: BadRowPolicy,
    ) -> Result<(Self, Vec<BadRow>), EvalError> {
        let path = path.as_ref();
        let io = |source| EvalError::Io {
            path: path.display().to_string(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        Self::read(file, &path.display().to_string(), format, policy)
    }

    fn read(
        source: impl std::io::Read,
        name: &str,
        format: Format,
        policy: BadRowPolicy,
    ) -> Result<(Self, Vec<BadRow>), EvalError> {
        let (mut timestamps, mut poses) = (Vec::new(), Vec::new());
        let mut skipped = Vec::new();
        let separator = match format {
            Format::Tum => Separator::Whitespace,
            Format::EurocGroundTruth => Separator::Comma,
        };
        for_each_row_of(source, name, separator, policy, &mut skipped, |f| {
            let (t, [x, y, z], [qw, qx, qy, qz]) = match format {
                Format::Tum => {
                    if f.len() != 8 {
                        return Err(format!("expected 8 values, got {}", f.len()));
                    }
                    let [t, x, y, z, qx, qy, qz, qw] = numbers::<8>(f)?;
                    (t, [x, y, z], [qw, qx, qy, qz])
                }
                Format::EurocGroundTruth => {
                    let ns: u64 = f.first().ok_or("empty row")?.parse().map_err(|e| {
                        format!("stamp `{}` is not a whole number of ns: {e}", f[0])
                    })?;
                    let [x, y, z, qw, qx, qy, qz] = numbers::<7>(&f[1..])?;
                    (ns as f64 * 1e-9, [x, y, z], [qw, qx, qy, qz])
                }
            };
            if policy == BadRowPolicy::Skip
                && let Some(&prev) = timestamps.last()
                && t <= prev
            {
                return Err(format!("stamp {t} s is not after the previous {prev} s"));
            }
            let q = Quaternion::new(qw, qx, qy, qz);
            let norm = q.norm();
            if !(norm.is_finite() && norm > 1e-6) {
                return Err(format!("quaternion norm {norm} cannot be normalised"));
            }
            timestamps.push(t);
            poses.push(Isometry3::from_parts(
                Translation3::new(x, y, z),
                UnitQuaternion::from_quaternion(q),
            ));
            Ok(())
        })
        .map_err(|e| match e {
            ReadError::Io(source) => EvalError::Io {
                path: name.to_string(),
                source,
            },
            ReadError::Bad(b) => EvalError::Parse {
                line: b.line as usize,
                reason: b.reason,
            },
        })?;
        Ok((Self::new(timestamps, poses)?, skipped))
    }

    /// The trajectory as TUM text (`t x y z qx qy qz qw`, one pose per line).
    pub fn to_tum_string(&self) -> String {
        let mut out = String::new();
        for (t, p) in self.timestamps.iter().zip(&self.poses) {
            let (v, q) = (p.translation.vector, p.rotation.coords);
            out += &format!(
                "{t:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}\n",
                v.x, v.y, v.z, q.x, q.y, q.z, q.w
            );
        }
        out
    }

    /// Timestamps, seconds.
    pub fn timestamps(&self) -> &[f64] {
        &self.timestamps
    }

    /// Poses `T_world_body`.
    pub fn poses(&self) -> &[Isometry3<f64>] {
        &self.poses
    }

    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether there is no pose.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Length of the path through the positions, metres.
    pub fn path_length(&self) -> f64 {
        self.poses
            .windows(2)
            .map(|w| (w[1].translation.vector - w[0].translation.vector).norm())
            .sum()
    }
}

/// Index pairs `(reference, estimate)` of poses closest in time, as `evo` associates them: each
/// pose of the shorter trajectory with the nearest pose of the longer one, if at most
/// `max_diff` seconds apart.
pub fn associate(
    reference: &Trajectory,
    estimate: &Trajectory,
    max_diff: f64,
) -> Vec<(usize, usize)> {
    let ref_short = reference.len() <= estimate.len();
    let (short, long) = if ref_short {
        (reference.timestamps(), estimate.timestamps())
    } else {
        (estimate.timestamps(), reference.timestamps())
    };
    let mut pairs = Vec::new();
    for (i, &t) in short.iter().enumerate() {
        // First index with long[j] ≥ t; the nearest is it or its predecessor.
        let j = long.partition_point(|&s| s < t);
        let best = [j.checked_sub(1), (j < long.len()).then_some(j)]
            .into_iter()
            .flatten()
            .min_by(|&a, &b| (long[a] - t).abs().total_cmp(&(long[b] - t).abs()));
        if let Some(j) = best
            && (long[j] - t).abs() <= max_diff
        {
            pairs.push(if ref_short { (i, j) } else { (j, i) });
        }
    }
    pairs
}

/// A similarity `p ↦ s R p + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    /// Rotation.
    pub rotation: Rotation3<f64>,
    /// Translation, metres.
    pub translation: Vector3<f64>,
    /// Scale (1 for SE(3)).
    pub scale: f64,
}

impl Alignment {
    /// The identity.
    pub fn identity() -> Self {
        Self {
            rotation: Rotation3::identity(),
            translation: Vector3::zeros(),
            scale: 1.0,
        }
    }

    /// `s R p + t`.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.scale * (self.rotation * p) + self.translation
    }

    /// RMS of `‖dst_i − (s R src_i + t)‖` over the pairs (0 for none): the ATE of
    /// positions this alignment maps onto their references.
    pub fn rmse(&self, src: &[Vector3<f64>], dst: &[Vector3<f64>]) -> f64 {
        let n = src.len().min(dst.len());
        if n == 0 {
            return 0.0;
        }
        let sum: f64 = src
            .iter()
            .zip(dst)
            .map(|(s, d)| (d - self.apply(s)).norm_squared())
            .sum();
        (sum / n as f64).sqrt()
    }
}

/// Umeyama's least-squares similarity taking `src` onto `dst`: minimises
/// `Σ ‖dst_i − (s R src_i + t)‖²`, with `s = 1` unless `with_scale`.
///
/// # Errors
/// [`EvalError::TooFewPairs`] for fewer than 3 points or different lengths;
/// [`EvalError::Degenerate`] when the source points coincide.
pub fn umeyama(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    with_scale: bool,
) -> Result<Alignment, EvalError> {
    if src.len() != dst.len() || src.len() < 3 {
        return Err(EvalError::TooFewPairs {
            got: src.len().min(dst.len()),
            needed: 3,
        });
    }
    let n = src.len() as f64;
    let mean = |v: &[Vector3<f64>]| v.iter().sum::<Vector3<f64>>() / n;
    let (ms, md) = (mean(src), mean(dst));
    let mut cov = Matrix3::zeros();
    let mut var = 0.0;
    for (s, d) in src.iter().zip(dst) {
        let (sc, dc) = (s - ms, d - md);
        cov += dc * sc.transpose();
        var += sc.norm_squared();
    }
    cov /= n;
    var /= n;
    if var.is_nan() || var <= 1e-18 {
        return Err(EvalError::Degenerate("all source positions coincide"));
    }
    let svd = cov.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(EvalError::Degenerate("SVD failed"));
    };
    let mut s = Vector3::new(1.0, 1.0, 1.0);
    if u.determinant() * v_t.determinant() < 0.0 {
        s.z = -1.0;
    }
    let r = u * Matrix3::from_diagonal(&s) * v_t;
    let scale = if with_scale {
        svd.singular_values.component_mul(&s).sum() / var
    } else {
        1.0
    };
    let rotation = Rotation3::from_matrix_unchecked(r);
    Ok(Alignment {
        rotation,
        translation: md - scale * (rotation * ms),
        scale,
    })
}

/// How to align the estimate before computing the absolute error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Align {
    /// No alignment.
    None,
    /// Rotation and translation (`evo_ape -a`).
    Se3,
    /// Rotation, translation and scale (`evo_ape -as`).
    Sim3,
}

/// Absolute pose error after alignment.
#[derive(Debug, Clone, PartialEq)]
pub struct ApeResult {
    /// Associated pose pairs.
    pub pairs: usize,
    /// The alignment applied to the estimate.
    pub alignment: Alignment,
    /// RMS position error, metres (what `evo_ape` reports by default).
    pub rmse: f64,
    /// Mean position error, metres.
    pub mean: f64,
    /// Median position error, metres.
    pub median: f64,
    /// Largest position error, metres.
    pub max: f64,
    /// RMS rotation error `∠(R_ref⁻¹ R R_est)`, radians.
    pub rotation_rmse: f64,
    /// How well the associated positions determine the alignment's rotation (`None` without
    /// alignment).
    pub conditioning: Option<Conditioning>,
}

/// How well associated positions determine an alignment's rotation, from the singular values
/// `σ₁ ≥ σ₂ ≥ σ₃` of the cross-covariance `Σ (dᵢ − d̄)(sᵢ − s̄)ᵀ / n` that Umeyama's method
/// decomposes.
///
/// The rotation is fixed by two independent directions of motion: along the first, `√σ₁` is
/// about the extent of the run; the second, `√σ₂`, is what pins the rotation about the first.
/// A static run (positions spread only by noise and drift) or a straight line (`σ₂ ≈ 0`)
/// leaves it to the noise: the "rotation error" is then whatever that rotation happens to be
/// (63° on a static EuRoC-like run). The alignment is called degenerate when
/// `σ₂ ≤ 10⁻⁶ σ₁` (collinear or coincident to round-off) or `√σ₂ < 10 × ATE` (the second
/// direction's spread is not well above the position errors the alignment has to absorb).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conditioning {
    /// `(σ₁, σ₂, σ₃)`, descending, m².
    pub singular_values: Vector3<f64>,
    /// RMS distance of the reference positions from their mean, m.
    pub spread: f64,
    /// The ATE (position RMSE after alignment) the spread is compared with, m.
    pub rmse: f64,
}

impl Conditioning {
    /// The conditioning of aligning `src` onto `dst` (equal lengths, at least one pair) with
    /// position RMSE `rmse` after the alignment.
    pub fn of(src: &[Vector3<f64>], dst: &[Vector3<f64>], rmse: f64) -> Self {
        let n = src.len().min(dst.len()).max(1) as f64;
        let mean = |v: &[Vector3<f64>]| v.iter().sum::<Vector3<f64>>() / n;
        let (ms, md) = (mean(src), mean(dst));
        let mut cov = Matrix3::zeros();
        let mut var = 0.0;
        for (s, d) in src.iter().zip(dst) {
            cov += (d - md) * (s - ms).transpose();
            var += (d - md).norm_squared();
        }
        cov /= n;
        let mut sv: Vec<f64> = cov.singular_values().iter().copied().collect();
        sv.sort_by(|a, b| b.total_cmp(a));
        Self {
            singular_values: Vector3::new(sv[0], sv[1], sv[2]),
            spread: (var / n).sqrt(),
            rmse,
        }
    }

    /// Whether the rotation is left to noise (see the type's documentation); a degenerate
    /// alignment's rotation error says nothing about the estimate.
    pub fn is_degenerate(&self) -> bool {
        let (s1, s2) = (self.singular_values.x, self.singular_values.y);
        // NaN singular values (non-finite positions) count as degenerate.
        let determined = s2 > 1e-6 * s1 && s2.sqrt() >= 10.0 * self.rmse;
        !determined
    }
}

/// Absolute pose error of `estimate` against `reference`.
///
/// # Errors
/// [`EvalError::TooFewPairs`] for fewer than 3 associated poses (1 without alignment),
/// [`EvalError::Degenerate`] as [`umeyama`].
pub fn ape(
    reference: &Trajectory,
    estimate: &Trajectory,
    align: Align,
    max_diff: f64,
) -> Result<ApeResult, EvalError> {
    let pairs = associate(reference, estimate, max_diff);
    let needed = if align == Align::None { 1 } else { 3 };
    if pairs.len() < needed {
        return Err(EvalError::TooFewPairs {
            got: pairs.len(),
            needed,
        });
    }
    let pos = |t: &Trajectory, i: usize| t.poses()[i].translation.vector;
    let src: Vec<_> = pairs.iter().map(|&(_, j)| pos(estimate, j)).collect();
    let dst: Vec<_> = pairs.iter().map(|&(i, _)| pos(reference, i)).collect();
    let alignment = match align {
        Align::None => Alignment::identity(),
        Align::Se3 => umeyama(&src, &dst, false)?,
        Align::Sim3 => umeyama(&src, &dst, true)?,
    };
    let mut errors: Vec<f64> = src
        .iter()
        .zip(&dst)
        .map(|(s, d)| (d - alignment.apply(s)).norm())
        .collect();
    let rot_sq: f64 = pairs
        .iter()
        .map(|&(i, j)| {
            let r_ref = reference.poses()[i].rotation.to_rotation_matrix();
            let r_est = alignment.rotation * estimate.poses()[j].rotation.to_rotation_matrix();
            (r_ref.inverse() * r_est).angle().powi(2)
        })
        .sum();
    let n = errors.len() as f64;
    let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    let mean = errors.iter().sum::<f64>() / n;
    errors.sort_by(f64::total_cmp);
    let median = if errors.len() % 2 == 1 {
        errors[errors.len() / 2]
    } else {
        0.5 * (errors[errors.len() / 2 - 1] + errors[errors.len() / 2])
    };
    let conditioning = (align != Align::None).then(|| Conditioning::of(&src, &dst, rmse));
    Ok(ApeResult {
        pairs: pairs.len(),
        alignment,
        conditioning,
        rmse,
        mean,
        median,
        max: errors.last().copied().unwrap_or(0.0),
        rotation_rmse: (rot_sq / n).sqrt(),
    })
}

/// Relative pose error over pose pairs `delta` associated poses apart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RpeResult {
    /// Relative-pose pairs compared.
    pub pairs: usize,
    /// RMS translation error of the relative poses, metres.
    pub translation_rmse: f64,
    /// RMS rotation error of the relative poses, radians.
    pub rotation_rmse: f64,
}

/// Relative pose error: for associated poses `k` and `k + delta`, the error of the estimate's
/// relative motion `(T_k⁻¹ T_{k+δ})` against the reference's (no alignment needed).
///
/// # Errors
/// [`EvalError::TooFewPairs`] when no pair is `delta` apart (or `delta` is 0).
pub fn rpe(
    reference: &Trajectory,
    estimate: &Trajectory,
    delta: usize,
    max_diff: f64,
) -> Result<RpeResult, EvalError> {
    let pairs = associate(reference, estimate, max_diff);
    if delta == 0 || pairs.len() <= delta {
        return Err(EvalError::TooFewPairs {
            got: pairs.len(),
            needed: delta.max(1) + 1,
        });
    }
    let (mut tr, mut rot) = (0.0, 0.0);
    let count = pairs.len() - delta;
    for k in 0..count {
        let ((i0, j0), (i1, j1)) = (pairs[k], pairs[k + delta]);
        let d_ref = reference.poses()[i0].inverse() * reference.poses()[i1];
        let d_est = estimate.poses()[j0].inverse() * estimate.poses()[j1];
        let e = d_ref.inverse() * d_est;
        tr += e.translation.vector.norm_squared();
        rot += e.rotation.angle().powi(2);
    }
    Ok(RpeResult {
        pairs: count,
        translation_rmse: (tr / count as f64).sqrt(),
        rotation_rmse: (rot / count as f64).sqrt(),
    })
}
