//! Pyramidal Lucas–Kanade feature tracking with sub-pixel bilinear sampling, photometric
//! (gain and bias) compensation, an initial guess predicted from the gyro's rotation, and a
//! forward–backward check.
//!
//! For a point `p` of the previous image `I` the tracker finds the displacement that makes the
//! `w × w` window of the next image `J` around `q` look like the window of `I` around `p`,
//! coarse to fine over a Gaussian pyramid. At each level it solves, Gauss–Newton style,
//!
//! ```text
//! G d = b,   G = Σ ∇I ∇Iᵀ,   b = Σ r ∇I,   r = (I − μ_I) − (σ_I / σ_J)(J(q) − μ_J),   q ← q + d
//! ```
//!
//! over the window (the inverse-compositional form: `∇I` and `G` are computed once per level),
//! until `‖d‖ < ε`. With [`KltConfig::photometric`] off, `r = I − J(q)` as in OpenCV's
//! `calcOpticalFlowPyrLK`. Gradients are Scharr derivatives `/ 32`, like OpenCV's.
//!
//! A track fails when the window has too little texture (smallest eigenvalue of `G / w²` below
//! [`KltConfig::min_eigenvalue`] at the finest level), when it leaves the image, and — with
//! [`KltConfig::forward_backward`] — when tracking the result back to the previous image lands
//! farther than the threshold from where it started. See `docs/msckf-frontend.md`.

use crate::camera::CameraModel;
use crate::error::ImageError;
use crate::pyramid::Pyramid;
use image::GrayImage;
use nalgebra::{Rotation3, Vector2, Vector3};

/// Parameters of the tracker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KltConfig {
    /// Window side, pixels (odd, 3–63).
    pub window: u32,
    /// Coarsest pyramid level used (0 = no pyramid); OpenCV's `maxLevel`. The pyramids given to
    /// [`KltTracker::track`] need at least `max_level + 1` levels.
    pub max_level: usize,
    /// Gauss–Newton iterations per level at most.
    pub max_iterations: u32,
    /// Convergence: stop when the update is shorter than this, pixels of the level.
    pub epsilon: f32,
    /// Smallest eigenvalue of `G / w²` (mean squared gradient, (gray level / px)²) below which
    /// the window is too flat to track. OpenCV's default `minEigThreshold = 1e-4` is `0.1024`
    /// in these units.
    pub min_eigenvalue: f32,
    /// Forward–backward check: reject a track whose backward track ends farther than this from
    /// its starting point, pixels. `None` turns the check off.
    pub forward_backward: Option<f32>,
    /// Compensate a change of brightness and contrast between the two windows at the finest
    /// level (zero-mean, variance-normalised residual).
    pub photometric: bool,
    /// On the coarse levels, down-weight outlying residuals (Tukey's biweight at 4.685 × the RMS
    /// residual, at least 20 gray levels), so occlusions and image borders do not drag the
    /// window. The finest level is plain least squares, for accuracy.
    pub robust: bool,
}

impl Default for KltConfig {
    /// A 21 × 21 window over levels 0–3, 30 iterations to 0.002 px, OpenCV's eigenvalue
    /// threshold, a 1 px forward–backward check, photometric compensation and robust weights.
    fn default() -> Self {
        Self {
            window: 21,
            max_level: 3,
            max_iterations: 30,
            epsilon: 0.002,
            min_eigenvalue: 0.1024,
            forward_backward: Some(1.0),
            photometric: true,
            robust: true,
        }
    }
}

/// Outcome of tracking one point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackStatus {
    /// The point was tracked.
    Tracked,
    /// The start point, its guess or the tracked point is not inside the image.
    OutOfImage,
    /// The window is too flat (or, with photometric compensation, the target window is flat).
    LowTexture,
    /// The forward–backward check failed.
    ForwardBackward,
    /// The start point or its guess is NaN or infinite.
    NonFinite,
}

/// A tracked point: its position in the next image and whether it is valid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    /// Column of the point in the next image, pixels (the last estimate when not tracked).
    pub x: f32,
    /// Row of the point in the next image, pixels.
    pub y: f32,
    /// Whether and why not the point was tracked.
    pub status: TrackStatus,
}

impl Track {
    /// Whether the status is [`TrackStatus::Tracked`].
    pub fn is_tracked(&self) -> bool {
        self.status == TrackStatus::Tracked
    }
}

/// Where a point is predicted to be in the next image, and how the image is predicted to
/// deform around it (for instance from the gyro's rotation, [`predict_from_rotation`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Predicted column, pixels.
    pub x: f32,
    /// Predicted row, pixels.
    pub y: f32,
    /// Local affine map of the predicted motion, `∂(x′, y′)/∂(x, y)` row-major
    /// `[a11, a12, a21, a22]`; the reference window is warped by it before matching, so a
    /// predicted in-plane rotation does not degrade the track. Identity when only the position
    /// is known.
    pub jacobian: [f32; 4],
}

impl Prediction {
    /// A predicted position with no predicted deformation.
    pub fn at(x: f32, y: f32) -> Self {
        Self {
            x,
            y,
            jacobian: IDENTITY,
        }
    }
}

const IDENTITY: [f32; 4] = [1.0, 0.0, 0.0, 1.0];

/// Inverse of a row-major 2×2 matrix, if it is well conditioned.
fn invert2(a: [f32; 4]) -> Option<[f32; 4]> {
    let det = a[0] * a[3] - a[1] * a[2];
    let norm = a.iter().map(|v| v * v).sum::<f32>();
    if !(det.is_finite() && det.abs() > 1e-3 * norm) {
        return None;
    }
    Some([a[3] / det, -a[1] / det, -a[2] / det, a[0] / det])
}

/// An image pyramid with the Scharr gradients of each level, built once per frame and used
/// both as the previous and as the next image of a track. Buffers are allocated by
/// [`FlowPyramid::new`] and refilled by [`FlowPyramid::build`].
#[derive(Debug, Clone)]
pub struct FlowPyramid {
    pyramid: Pyramid,
    /// Per level, interleaved `(∂x, ∂y)` Scharr responses (32 × the gradient), replicated
    /// borders.
    gradients: Vec<Vec<i16>>,
}

impl FlowPyramid {
    /// A pyramid of `levels` levels for `width × height` images.
    ///
    /// # Errors
    /// As [`Pyramid::new`].
    pub fn new(width: u32, height: u32, levels: usize) -> Result<Self, ImageError> {
        let pyramid = Pyramid::new(width, height, levels)?;
        let gradients = pyramid
            .levels()
            .iter()
            .map(|l| vec![0; 2 * l.width() as usize * l.height() as usize])
            .collect();
        Ok(Self { pyramid, gradients })
    }

    /// Builds the levels and their gradients from `image`.
    ///
    /// # Errors
    /// [`ImageError::SizeMismatch`] when `image` is not the size of level 0.
    pub fn build(&mut self, image: &GrayImage) -> Result<(), ImageError> {
        self.pyramid.build(image)?;
        for (level, grad) in self.pyramid.levels().iter().zip(&mut self.gradients) {
            scharr(level, grad);
        }
        Ok(())
    }

    /// Number of levels.
    pub fn levels(&self) -> usize {
        self.pyramid.len()
    }

    /// The image pyramid.
    pub fn pyramid(&self) -> &Pyramid {
        &self.pyramid
    }

    /// Size of level 0.
    pub fn size(&self) -> (u32, u32) {
        self.pyramid.levels()[0].dimensions()
    }

    fn level(&self, l: usize) -> (&GrayImage, &[i16]) {
        (&self.pyramid.levels()[l], &self.gradients[l])
    }
}

/// Scharr derivatives `(∂x, ∂y)` of `img` into `out` (interleaved), replicated borders.
fn scharr(img: &GrayImage, out: &mut [i16]) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let p = img.as_raw();
    let at = |x: usize, y: usize| i16::from(p[y * w + x]);
    for y in 0..h {
        let (ym, yp) = (y.saturating_sub(1), (y + 1).min(h - 1));
        for x in 0..w {
            let (xm, xp) = (x.saturating_sub(1), (x + 1).min(w - 1));
            let gx = 3 * (at(xp, ym) - at(xm, ym))
                + 10 * (at(xp, y) - at(xm, y))
                + 3 * (at(xp, yp) - at(xm, yp));
            let gy = 3 * (at(xm, yp) - at(xm, ym))
                + 10 * (at(x, yp) - at(x, ym))
                + 3 * (at(xp, yp) - at(xp, ym));
            out[2 * (y * w + x)] = gx;
            out[2 * (y * w + x) + 1] = gy;
        }
    }
}

/// The reference window of one level: intensities and gradients of the previous image.
#[derive(Debug, Clone)]
struct Patch {
    i: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
    /// Samples of the target window.
    j: Vec<f32>,
}

/// Pyramidal Lucas–Kanade tracker; its buffers are allocated by [`KltTracker::new`], so
/// [`KltTracker::track`] allocates only when `out` has to grow.
#[derive(Debug, Clone)]
pub struct KltTracker {
    config: KltConfig,
    patch: Patch,
}

impl KltTracker {
    /// A tracker with `config`.
    ///
    /// # Errors
    /// [`ImageError::InvalidTrackerConfig`] for an even window or one outside 3–63 px, more than
    /// 8 levels, zero iterations, or a negative or non-finite threshold.
    pub fn new(config: KltConfig) -> Result<Self, ImageError> {
        let bad = |reason| Err(ImageError::InvalidTrackerConfig { reason });
        if config.window.is_multiple_of(2) || !(3..=63).contains(&config.window) {
            return bad("the window must be odd and 3–63 px");
        }
        if config.max_level > 8 {
            return bad("at most 8 pyramid levels above the image");
        }
        if config.max_iterations == 0 {
            return bad("at least one iteration per level");
        }
        if !(config.epsilon.is_finite() && config.epsilon > 0.0) {
            return bad("epsilon must be positive and finite");
        }
        if !(config.min_eigenvalue.is_finite() && config.min_eigenvalue >= 0.0) {
            return bad("the eigenvalue threshold must be non-negative and finite");
        }
        if let Some(fb) = config.forward_backward
            && !(fb.is_finite() && fb > 0.0)
        {
            return bad("the forward-backward threshold must be positive and finite");
        }
        let n = (config.window * config.window) as usize;
        Ok(Self {
            config,
            patch: Patch {
                i: vec![0.0; n],
                gx: vec![0.0; n],
                gy: vec![0.0; n],
                j: vec![0.0; n],
            },
        })
    }

    /// The configuration.
    pub fn config(&self) -> &KltConfig {
        &self.config
    }

    /// Tracks `points` from `prev` to `next`, one [`Track`] per point in `out` (cleared first).
    /// `predictions`, when given, are the predicted positions in `next` and the predicted local
    /// deformation (for instance from [`predict_from_rotation`]); otherwise the search starts
    /// at the points themselves with no deformation.
    ///
    /// # Errors
    /// [`ImageError::SizeMismatch`] when the pyramids differ in size,
    /// [`ImageError::InvalidLevels`] when one has fewer than `max_level + 1` levels,
    /// [`ImageError::LengthMismatch`] when `predictions` is not as long as `points`.
    pub fn track(
        &mut self,
        prev: &FlowPyramid,
        next: &FlowPyramid,
        points: &[(f32, f32)],
        predictions: Option<&[Prediction]>,
        out: &mut Vec<Track>,
    ) -> Result<(), ImageError> {
        let (w, h) = prev.size();
        if next.size() != (w, h) {
            let (gw, gh) = next.size();
            return Err(ImageError::SizeMismatch {
                width: w,
                height: h,
                got_width: gw,
                got_height: gh,
            });
        }
        if prev.levels().min(next.levels()) <= self.config.max_level {
            return Err(ImageError::InvalidLevels(prev.levels().min(next.levels())));
        }
        if let Some(g) = predictions
            && g.len() != points.len()
        {
            return Err(ImageError::LengthMismatch {
                expected: points.len(),
                got: g.len(),
            });
        }
        out.clear();
        for (k, &p) in points.iter().enumerate() {
            let pred = predictions.map_or(Prediction::at(p.0, p.1), |g| g[k]);
            // A singular or non-finite deformation is ignored.
            let (fwd, bwd) = match invert2(pred.jacobian) {
                Some(inv) if pred.jacobian.iter().all(|v| v.is_finite()) => (pred.jacobian, inv),
                _ => (IDENTITY, IDENTITY),
            };
            let mut t = self.track_point(prev, next, p, (pred.x, pred.y), fwd);
            if t.is_tracked()
                && let Some(threshold) = self.config.forward_backward
            {
                // Undo the prediction: the backward search starts at p + A⁻¹ (q − guess), so with
                // no prediction it starts where the forward one ended (zero motion).
                let (ex, ey) = (t.x - pred.x, t.y - pred.y);
                let back_guess = (
                    p.0 + bwd[0] * ex + bwd[1] * ey,
                    p.1 + bwd[2] * ex + bwd[3] * ey,
                );
                let back = self.track_point(next, prev, (t.x, t.y), back_guess, bwd);
                let err = (back.x - p.0).hypot(back.y - p.1);
                if !back.is_tracked() || err.is_nan() || err > threshold {
                    t.status = TrackStatus::ForwardBackward;
                }
            }
            out.push(t);
        }
        Ok(())
    }

    /// One point, one direction.
    fn track_point(
        &mut self,
        prev: &FlowPyramid,
        next: &FlowPyramid,
        p: (f32, f32),
        guess: (f32, f32),
        affine: [f32; 4],
    ) -> Track {
        let fail = |status| Track {
            x: guess.0,
            y: guess.1,
            status,
        };
        if !(p.0.is_finite() && p.1.is_finite() && guess.0.is_finite() && guess.1.is_finite()) {
            return fail(TrackStatus::NonFinite);
        }
        let (w, h) = prev.size();
        let inside =
            |x: f32, y: f32| x >= 0.0 && y >= 0.0 && x <= (w - 1) as f32 && y <= (h - 1) as f32;
        if !inside(p.0, p.1) || !inside(guess.0, guess.1) {
            return fail(TrackStatus::OutOfImage);
        }
        let top = self.config.max_level;
        let half = (self.config.window / 2) as f32;
        let n = (self.config.window * self.config.window) as f32;
        let scale_top = 1.0 / (1u32 << top) as f32;
        let mut q = (guess.0 * scale_top, guess.1 * scale_top);
        for level in (0..=top).rev() {
            if level < top {
                q = (2.0 * q.0, 2.0 * q.1);
            }
            let s = 1.0 / (1u32 << level) as f32;
            let pl = (p.0 * s, p.1 * s);
            let (img_i, grad_i) = prev.level(level);
            let (img_j, _) = next.level(level);
            let (lw, lh) = (img_j.width() as f32, img_j.height() as f32);
            sample_reference(
                &mut self.patch,
                (img_i, grad_i),
                pl,
                affine,
                self.config.window,
            );
            let (mut a11, mut a12, mut a22) = (0.0f32, 0.0f32, 0.0f32);
            let (mut si, mut sii) = (0.0f32, 0.0f32);
            for ((&i, &gx), &gy) in self.patch.i.iter().zip(&self.patch.gx).zip(&self.patch.gy) {
                a11 += gx * gx;
                a12 += gx * gy;
                a22 += gy * gy;
                si += i;
                sii += i * i;
            }
            let det = a11 * a22 - a12 * a12;
            let min_eig = (a11 + a22 - ((a11 - a22).powi(2) + 4.0 * a12 * a12).sqrt()) / (2.0 * n);
            if min_eig < self.config.min_eigenvalue || det <= f32::EPSILON * (a11 + a22).powi(2) {
                if level == 0 {
                    return fail(TrackStatus::LowTexture);
                }
                continue;
            }
            let mean_i = si / n;
            let sigma_i = (sii / n - mean_i * mean_i).max(0.0).sqrt();
            let mut last = (0.0f32, 0.0f32);
            let level_start = q;
            // Tukey scale: unbounded on the first iteration, then from the last residual.
            let mut scale = f32::INFINITY;
            for it in 0..self.config.max_iterations {
                if !(q.0 >= -half
                    && q.1 >= -half
                    && q.0 <= lw - 1.0 + half
                    && q.1 <= lh - 1.0 + half)
                {
                    // A coarse level that runs off the image is ignored (its start kept); the
                    // finest one fails.
                    if level == 0 {
                        return fail(TrackStatus::OutOfImage);
                    }
                    q = level_start;
                    break;
                }
                let (sj, sjj) = sample_target(
                    &mut self.patch,
                    img_j,
                    q.0 - half,
                    q.1 - half,
                    self.config.window,
                );
                // Residual r = a + c·J: photometric (I − μ_I) − g (J − μ_J), or I − J.
                // Photometric compensation at the finest level only: on the coarse levels the
                // windows are blurred over large areas and image borders, where the gain
                // estimate is unreliable, and the robust weights absorb brightness changes.
                let (offset, gain) = if self.config.photometric && level == 0 {
                    let mean_j = sj / n;
                    let var_j = sjj / n - mean_j * mean_j;
                    if var_j <= 1e-6 {
                        return fail(TrackStatus::LowTexture);
                    }
                    let g = sigma_i / var_j.sqrt();
                    (-mean_i + g * mean_j, -g)
                } else {
                    (0.0, -1.0)
                };
                let step = robust_step(&self.patch, offset, gain, scale);
                if self.config.robust && level > 0 {
                    scale = (ROBUST_SCALE * step.rms).max(MIN_ROBUST_SCALE);
                }
                let det = step.a11 * step.a22 - step.a12 * step.a12;
                if det <= f32::EPSILON * (step.a11 + step.a22).powi(2) {
                    if level == 0 {
                        return fail(TrackStatus::LowTexture);
                    }
                    break;
                }
                let d = (
                    (step.a22 * step.bx - step.a12 * step.by) / det,
                    (step.a11 * step.by - step.a12 * step.bx) / det,
                );
                if !(d.0.is_finite() && d.1.is_finite()) {
                    return fail(TrackStatus::NonFinite);
                }
                q = (q.0 + d.0, q.1 + d.1);
                if d.0 * d.0 + d.1 * d.1 <= self.config.epsilon * self.config.epsilon {
                    break;
                }
                // Oscillating between two positions: settle in the middle.
                if it > 0 && (d.0 + last.0).abs() < 0.01 && (d.1 + last.1).abs() < 0.01 {
                    q = (q.0 - 0.5 * d.0, q.1 - 0.5 * d.1);
                    break;
                }
                last = d;
            }
        }
        if !inside(q.0, q.1) {
            return Track {
                x: q.0,
                y: q.1,
                status: TrackStatus::OutOfImage,
            };
        }
        Track {
            x: q.0,
            y: q.1,
            status: TrackStatus::Tracked,
        }
    }
}

/// Bilinear weights and integer origin of a window whose top-left sample is at `(x, y)`.
fn bilinear(x: f32, y: f32) -> (isize, isize, [f32; 4]) {
    let (fx, fy) = (x.floor(), y.floor());
    let (ax, ay) = (x - fx, y - fy);
    (
        fx as isize,
        fy as isize,
        [
            (1.0 - ax) * (1.0 - ay),
            ax * (1.0 - ay),
            (1.0 - ax) * ay,
            ax * ay,
        ],
    )
}

/// Whether the `(win + 1)²` samples from `(x0, y0)` lie inside a `w × h` image.
fn window_inside(x0: isize, y0: isize, win: usize, w: usize, h: usize) -> bool {
    x0 >= 0 && y0 >= 0 && x0 as usize + win < w && y0 as usize + win < h
}

/// Fills the reference window of `img` around `centre`: sample `(c, r)` of the window (offset
/// `v = (c − h, r − h)` from the centre) is `I(centre + A⁻¹ v)`, bilinear, and its gradient is
/// `A⁻ᵀ ∇I` there, in gray levels per pixel — the window as it should appear in the next image
/// when the image deforms by `A`. Outside the image the gradient is zero — those pixels carry
/// no information about the displacement, as in OpenCV — and intensities are reflected
/// (reflect-101).
fn sample_reference(
    patch: &mut Patch,
    (img, grad): (&GrayImage, &[i16]),
    centre: (f32, f32),
    affine: [f32; 4],
    win: u32,
) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let win = win as usize;
    let half = (win / 2) as f32;
    // A⁻¹ maps window offsets to reference offsets; the identity keeps the common case exact.
    let inv = invert2(affine).unwrap_or(IDENTITY);
    let px = img.as_raw();
    let g = 1.0 / 32.0;
    for r in 0..win {
        for c in 0..win {
            let (vx, vy) = (c as f32 - half, r as f32 - half);
            let (sx, sy) = (
                centre.0 + inv[0] * vx + inv[1] * vy,
                centre.1 + inv[2] * vx + inv[3] * vy,
            );
            let (x0, y0, weights) = bilinear(sx, sy);
            let (mut i, mut gx, mut gy) = (0.0f32, 0.0f32, 0.0f32);
            for (t, wt) in weights.iter().enumerate() {
                let (yy, xx) = (y0 + (t / 2) as isize, x0 + (t % 2) as isize);
                i += wt * f32::from(px[reflect101(yy, h) * w + reflect101(xx, w)]);
                if yy >= 0 && xx >= 0 && (yy as usize) < h && (xx as usize) < w {
                    let k = 2 * (yy as usize * w + xx as usize);
                    gx += wt * f32::from(grad[k]);
                    gy += wt * f32::from(grad[k + 1]);
                }
            }
            let k = r * win + c;
            patch.i[k] = i;
            // ∇_v I(centre + A⁻¹ v) = A⁻ᵀ ∇I
            patch.gx[k] = (inv[0] * gx + inv[2] * gy) * g;
            patch.gy[k] = (inv[1] * gx + inv[3] * gy) * g;
        }
    }
}

/// Reflect-101 index (`… 2 1 | 0 1 2 … n−1 | n−2 …`), clamped for indices more than one image
/// away.
fn reflect101(i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    let r = if i < 0 {
        -i
    } else if i >= n {
        2 * n - 2 - i
    } else {
        i
    };
    r.clamp(0, n - 1) as usize
}

/// Samples the target window of `img` from top-left `(x, y)` into `patch.j` and returns
/// `(Σ J, Σ J²)`. Samples outside the image are reflected (reflect-101).
fn sample_target(patch: &mut Patch, img: &GrayImage, x: f32, y: f32, win: u32) -> (f32, f32) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let win = win as usize;
    let (x0, y0, [w00, w01, w10, w11]) = bilinear(x, y);
    let px = img.as_raw();
    let fast = window_inside(x0, y0, win, w, h);
    for r in 0..win {
        let row = &mut patch.j[r * win..(r + 1) * win];
        if fast {
            let a = (y0 as usize + r) * w + x0 as usize;
            let top = &px[a..a + win + 1];
            let bottom = &px[a + w..a + w + win + 1];
            for (c, out) in row.iter_mut().enumerate() {
                *out = w00 * f32::from(top[c])
                    + w01 * f32::from(top[c + 1])
                    + w10 * f32::from(bottom[c])
                    + w11 * f32::from(bottom[c + 1]);
            }
        } else {
            let ya = reflect101(y0 + r as isize, h) * w;
            let yb = reflect101(y0 + r as isize + 1, h) * w;
            for (c, out) in row.iter_mut().enumerate() {
                let xa = reflect101(x0 + c as isize, w);
                let xb = reflect101(x0 + c as isize + 1, w);
                *out = w00 * f32::from(px[ya + xa])
                    + w01 * f32::from(px[ya + xb])
                    + w10 * f32::from(px[yb + xa])
                    + w11 * f32::from(px[yb + xb]);
            }
        }
    }
    lanes(&patch.j, |acc, k, j| {
        acc[0][k] += j;
        acc[1][k] += j * j;
    })
    .into()
}

/// Tukey's biweight scale as a multiple of the RMS residual of the previous iteration.
const ROBUST_SCALE: f32 = 4.685;
/// Floor of the Tukey scale, gray levels: residuals below ≈ this are never down-weighted.
const MIN_ROBUST_SCALE: f32 = 20.0;

/// Weighted normal equations of one Gauss–Newton step.
#[derive(Debug, Default, Clone, Copy)]
struct Step {
    a11: f32,
    a12: f32,
    a22: f32,
    bx: f32,
    by: f32,
    /// RMS of the residuals, gray levels.
    rms: f32,
}

/// Normal equations with Tukey biweights `w = (1 − (r/c)²)²` for `|r| < c` (0 beyond), so
/// occluded pixels and image borders do not drag the window; `r = I + offset + gain·J`.
fn robust_step(patch: &Patch, offset: f32, gain: f32, scale: f32) -> Step {
    let inv_c2 = if scale.is_finite() {
        1.0 / (scale * scale)
    } else {
        0.0
    };
    let n = patch.i.len();
    let [a11, a12, a22, bx, by, rr] = lanes6(n, |acc, l, k| {
        let r = patch.i[k] + offset + gain * patch.j[k];
        let u = (r * r * inv_c2).min(1.0);
        let wgt = (1.0 - u) * (1.0 - u);
        let (gx, gy) = (patch.gx[k], patch.gy[k]);
        acc[0][l] += wgt * gx * gx;
        acc[1][l] += wgt * gx * gy;
        acc[2][l] += wgt * gy * gy;
        acc[3][l] += wgt * r * gx;
        acc[4][l] += wgt * r * gy;
        acc[5][l] += r * r;
    });
    Step {
        a11,
        a12,
        a22,
        bx,
        by,
        rms: (rr / n as f32).sqrt(),
    }
}

/// Number of independent accumulators, so the compiler can vectorise the reductions.
const LANES: usize = 8;

/// Two sums over `v`, accumulated in [`LANES`] lanes by `f(acc, lane, value)`.
fn lanes(v: &[f32], f: impl Fn(&mut [[f32; LANES]; 2], usize, f32)) -> [f32; 2] {
    let mut acc = [[0.0f32; LANES]; 2];
    for (k, &x) in v.iter().enumerate() {
        f(&mut acc, k % LANES, x);
    }
    acc.map(|a| a.iter().sum())
}

/// Six sums over indices `0..n`, accumulated in [`LANES`] lanes by `f(acc, lane, index)`.
fn lanes6(n: usize, f: impl Fn(&mut [[f32; LANES]; 6], usize, usize)) -> [f32; 6] {
    let mut acc = [[0.0f32; LANES]; 6];
    for k in 0..n {
        f(&mut acc, k % LANES, k);
    }
    acc.map(|a| a.iter().sum())
}

/// Predictions for `points` after the camera rotated by `r_cur_prev` (a direction `x` in the
/// previous camera frame is `r_cur_prev · x` in the current one), as the S-MSCKF front end
/// predicts from the integrated gyro: the position is the rotated ray's pixel, the
/// deformation the Jacobian `∂px′/∂px` of that map through the camera model. A point that
/// cannot be unprojected or whose rotated ray does not project is predicted to stay where it
/// is. `out` is cleared first.
pub fn predict_from_rotation<C: CameraModel>(
    camera: &C,
    r_cur_prev: &Rotation3<f64>,
    points: &[(f32, f32)],
    out: &mut Vec<Prediction>,
) {
    out.clear();
    out.extend(points.iter().map(|&(x, y)| {
        let px = Vector2::new(f64::from(x), f64::from(y));
        let rotated = camera
            .pixel_to_normalized_with_jacobian(&px)
            .and_then(|(xn, j_xn_px)| {
                let (p, j_px_p) =
                    camera.project_with_jacobian(&(r_cur_prev * Vector3::new(xn.x, xn.y, 1.0)))?;
                let j = j_px_p * r_cur_prev.matrix().fixed_columns::<2>(0) * j_xn_px;
                Ok((p, j))
            });
        match rotated {
            Ok((p, j)) => Prediction {
                x: p.x as f32,
                y: p.y as f32,
                jacobian: [
                    j[(0, 0)] as f32,
                    j[(0, 1)] as f32,
                    j[(1, 0)] as f32,
                    j[(1, 1)] as f32,
                ],
            },
            Err(_) => Prediction::at(x, y),
        }
    }));
}
