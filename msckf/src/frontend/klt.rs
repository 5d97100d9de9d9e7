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
use crate::frontend::pyramid::Pyramid;
use image::GrayImage;
use nalgebra::{Rotation3, Vector2, Vector3};

/// Parameters of the tracker.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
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
    /// level (zero-mean, variance-normalised residual), when their statistics show one (gain
    /// off by ≥ 5 % or means by ≥ 5 gray levels).
    pub photometric: bool,
    /// On the coarse levels, down-weight outlying residuals (Tukey's biweight at 4.685 × the RMS
    /// residual, at least 20 gray levels) and mask target pixels on border content, so
    /// occlusions and image borders do not drag the window. The finest level is plain least
    /// squares (its border content always masked), for accuracy. Off: the coarse levels are
    /// plain least squares over the whole window, as OpenCV's.
    pub robust: bool,
    /// With `robust` and the forward–backward check: a track the check rejects is tried once
    /// more with plain least squares on the coarse levels (border content kept, as OpenCV), and
    /// kept if it passes the check. Costs two more tracks per rejected point.
    pub retry_plain: bool,
    /// Coarsest pyramid level of the forward–backward check's backward track (at most
    /// `max_level`; `None`: `max_level`). Started at the origin ([`BackwardStart::Origin`]) a
    /// consistent backward track is already where it should end, so level 0 suffices; the
    /// symmetric start has to find the motion again and needs the forward track's levels.
    pub backward_max_level: Option<usize>,
    /// Where the backward track starts. See [`BackwardStart`].
    pub backward_start: BackwardStart,
}

/// Start of the forward–backward check's backward track.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum BackwardStart {
    /// `p + A⁻¹ (q − guess)`: the forward track's correction of its prediction carried back,
    /// so the backward track has to find the same motion again (without a prediction it starts
    /// where the forward one ended, the symmetric check of Kalal et al.).
    #[default]
    Symmetric,
    /// The starting point `p` itself, as VINS-Fusion's backward check: the track must stay
    /// where it started.
    Origin,
}

impl Default for KltConfig {
    /// A 21 × 21 window over levels 0–3, 30 iterations to 0.01 px, OpenCV's eigenvalue
    /// threshold, a 1 px forward–backward check with the plain retry, photometric compensation
    /// and robust weights.
    fn default() -> Self {
        Self {
            window: 21,
            max_level: 3,
            max_iterations: 30,
            epsilon: 0.01,
            min_eigenvalue: 0.1024,
            forward_backward: Some(1.0),
            photometric: true,
            robust: true,
            retry_plain: true,
            backward_max_level: None,
            backward_start: BackwardStart::Symmetric,
        }
    }
}

/// Outcome of tracking one point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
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

/// Border, pixels, around every level of a [`FlowPyramid`]: intensities reflected
/// (reflect-101, as OpenCV pads its pyramids), gradients zero. A window of up to 63 px whose
/// centre is at most half a window outside the image never leaves it, so the samplers need no
/// bounds logic.
const BORDER: usize = 64;

/// An image pyramid with the Scharr gradients of each level, built once per frame and used
/// both as the previous and as the next image of a track. Each level is stored with a
/// 64-pixel border. Buffers are allocated by [`FlowPyramid::new`] and refilled by
/// [`FlowPyramid::build`].
#[derive(Debug, Clone)]
pub struct FlowPyramid {
    pyramid: Pyramid,
    padded: Vec<Padded>,
}

/// One level with its border: intensities and the `∂x`, `∂y` Scharr responses (32 × the
/// gradient).
#[derive(Debug, Clone)]
struct Padded {
    width: usize,
    height: usize,
    stride: usize,
    pixels: Vec<u8>,
    gx: Vec<i16>,
    gy: Vec<i16>,
}

impl Padded {
    fn new(width: usize, height: usize) -> Self {
        let stride = width + 2 * BORDER;
        let len = stride * (height + 2 * BORDER);
        Self {
            width,
            height,
            stride,
            pixels: vec![0; len],
            gx: vec![0; len],
            gy: vec![0; len],
        }
    }

    /// Index of pixel `(x, y)`, `−BORDER ≤ x < width + BORDER` (same for `y`).
    fn index(&self, x: isize, y: isize) -> usize {
        (y + BORDER as isize) as usize * self.stride + (x + BORDER as isize) as usize
    }

    /// Whether the `(n + 1) × (n + 1)` block of samples from `(x0, y0)` is inside the border.
    fn holds(&self, x0: isize, y0: isize, n: usize) -> bool {
        let b = BORDER as isize;
        x0 >= -b
            && y0 >= -b
            && x0 + n as isize + 1 < self.width as isize + b
            && y0 + n as isize + 1 < self.height as isize + b
    }

    fn fill(&mut self, img: &GrayImage) {
        let (w, h, stride) = (self.width, self.height, self.stride);
        let src = img.as_raw();
        // Source columns of the left and right borders (reflect-101), once per level.
        let left: [usize; BORDER] =
            std::array::from_fn(|px| reflect101(px as isize - BORDER as isize, w));
        let right: [usize; BORDER] = std::array::from_fn(|px| reflect101((w + px) as isize, w));
        for y in 0..h {
            let row = &src[y * w..(y + 1) * w];
            let out = &mut self.pixels[(y + BORDER) * stride..(y + BORDER + 1) * stride];
            out[BORDER..BORDER + w].copy_from_slice(row);
            for px in 0..BORDER {
                out[px] = row[left[px]];
                out[BORDER + w + px] = row[right[px]];
            }
        }
        // Top and bottom borders: whole padded rows copied from the reflected rows.
        for py in (0..BORDER).chain(h + BORDER..h + 2 * BORDER) {
            let sy = reflect101(py as isize - BORDER as isize, h) + BORDER;
            self.pixels
                .copy_within(sy * stride..(sy + 1) * stride, py * stride);
        }
        scharr(img, &mut self.gx, &mut self.gy, stride);
    }
}

impl FlowPyramid {
    /// A pyramid of `levels` levels for `width × height` images.
    ///
    /// # Errors
    /// As [`Pyramid::new`].
    pub fn new(width: u32, height: u32, levels: usize) -> Result<Self, ImageError> {
        let pyramid = Pyramid::new(width, height, levels)?;
        let padded = pyramid
            .levels()
            .iter()
            .map(|l| Padded::new(l.width() as usize, l.height() as usize))
            .collect();
        Ok(Self { pyramid, padded })
    }

    /// Builds the levels and their gradients from `image`.
    ///
    /// # Errors
    /// [`ImageError::SizeMismatch`] when `image` is not the size of level 0.
    pub fn build(&mut self, image: &GrayImage) -> Result<(), ImageError> {
        self.pyramid.build(image)?;
        for (level, padded) in self.pyramid.levels().iter().zip(&mut self.padded) {
            padded.fill(level);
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
}

/// Scharr derivatives `∂x`, `∂y` of `img` (replicated borders) into the interiors of two
/// padded planes of row stride `stride`; the borders keep their zeros.
fn scharr(img: &GrayImage, gx: &mut [i16], gy: &mut [i16], stride: usize) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let p = img.as_raw();
    let v = |r: &[u8], x: usize| i16::from(r[x]);
    for y in 0..h {
        let (ym, yp) = (y.saturating_sub(1), (y + 1).min(h - 1));
        let (a, b, c) = (&p[ym * w..][..w], &p[y * w..][..w], &p[yp * w..][..w]);
        let start = (y + BORDER) * stride + BORDER;
        let (ox, oy) = (&mut gx[start..start + w], &mut gy[start..start + w]);
        let mut edge = |x: usize, xm: usize, xp: usize| {
            ox[x] =
                3 * (v(a, xp) - v(a, xm)) + 10 * (v(b, xp) - v(b, xm)) + 3 * (v(c, xp) - v(c, xm));
            oy[x] =
                3 * (v(c, xm) - v(a, xm)) + 10 * (v(c, x) - v(a, x)) + 3 * (v(c, xp) - v(a, xp));
        };
        edge(0, 0, 1.min(w - 1));
        if w > 1 {
            edge(w - 1, w - 2, w - 1);
        }
        if w > 2 {
            let n = w - 2;
            let (a0, a1, a2) = (&a[..n], &a[1..=n], &a[2..]);
            let (b0, b2) = (&b[..n], &b[2..]);
            let (c0, c1, c2) = (&c[..n], &c[1..=n], &c[2..]);
            let (ox, oy) = (&mut ox[1..=n], &mut oy[1..=n]);
            for i in 0..n {
                let f = i16::from;
                ox[i] = 3 * (f(a2[i]) - f(a0[i]))
                    + 10 * (f(b2[i]) - f(b0[i]))
                    + 3 * (f(c2[i]) - f(c0[i]));
                oy[i] = 3 * (f(c0[i]) - f(a0[i]))
                    + 10 * (f(c1[i]) - f(a1[i]))
                    + 3 * (f(c2[i]) - f(a2[i]));
            }
        }
    }
}

/// The reference window of one level (intensities and gradients of the previous image) and the
/// samples of the target window, row-major, padded with zeros to a whole number of [`LANES`].
#[derive(Debug, Clone)]
struct Patch {
    i: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
    /// 1 where the reference sample lies inside the image, 0 where it is border (reflected)
    /// content: the photometric statistics use only the former.
    m: Vec<f32>,
    /// Samples of the target window.
    j: Vec<f32>,
    /// 1 where the target sample lies inside the image (filled only when the target window
    /// crosses the image border).
    mt: Vec<f32>,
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
        // Padded to whole lanes with zeros, which add nothing to any sum.
        let n = ((config.window * config.window) as usize).div_ceil(LANES) * LANES;
        Ok(Self {
            config,
            patch: Patch {
                i: vec![0.0; n],
                gx: vec![0.0; n],
                gy: vec![0.0; n],
                m: vec![0.0; n],
                j: vec![0.0; n],
                mt: vec![0.0; n],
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
            // A singular or non-finite deformation is ignored; one that moves no pixel of the
            // window by more than 0.05 px is the identity (and takes the fast sampling path).
            let half = (self.config.window / 2) as f32;
            let near_identity = pred
                .jacobian
                .iter()
                .zip(IDENTITY)
                .all(|(a, b)| (a - b).abs() * half <= 0.025);
            let (fwd, bwd) = match invert2(pred.jacobian) {
                Some(inv) if pred.jacobian.iter().all(|v| v.is_finite()) && !near_identity => {
                    (pred.jacobian, inv)
                }
                _ => (IDENTITY, IDENTITY),
            };
            let first = if self.config.robust {
                Coarse::Robust
            } else {
                Coarse::Plain
            };
            let mut t = self.checked_track(prev, next, p, &pred, (fwd, bwd), first);
            // A track that fails the backward check is tried once more with plain least squares
            // on the coarse levels (no Tukey weights, border content kept, as OpenCV tracks):
            // near the image border and under zoom the robust coarse levels occasionally settle
            // a few pixels off where the plain ones do not. The retry is kept only if it passes
            // the backward check itself.
            if self.config.retry_plain
                && t.status == TrackStatus::ForwardBackward
                && first == Coarse::Robust
            {
                let retry = self.checked_track(prev, next, p, &pred, (fwd, bwd), Coarse::Plain);
                if retry.is_tracked() {
                    t = retry;
                }
            }
            out.push(t);
        }
        Ok(())
    }

    /// The forward track of `p` from its prediction and, when configured, the backward check:
    /// the track back from the result into the previous image, started as
    /// [`KltConfig::backward_start`] says (`p + A⁻¹ (q − guess)`, or `p`) over the levels up to
    /// [`KltConfig::backward_max_level`], must end within the threshold of `p`, else the status
    /// is [`TrackStatus::ForwardBackward`].
    fn checked_track(
        &mut self,
        prev: &FlowPyramid,
        next: &FlowPyramid,
        p: (f32, f32),
        pred: &Prediction,
        (fwd, bwd): ([f32; 4], [f32; 4]),
        coarse: Coarse,
    ) -> Track {
        let top = self.config.max_level;
        let forward = Levels { top, coarse };
        let mut t = self.track_point(prev, next, p, (pred.x, pred.y), fwd, forward);
        if t.is_tracked()
            && let Some(threshold) = self.config.forward_backward
        {
            let (ex, ey) = (t.x - pred.x, t.y - pred.y);
            let back_guess = match self.config.backward_start {
                BackwardStart::Symmetric => (
                    p.0 + bwd[0] * ex + bwd[1] * ey,
                    p.1 + bwd[2] * ex + bwd[3] * ey,
                ),
                BackwardStart::Origin => p,
            };
            let backward = Levels {
                top: self.config.backward_max_level.map_or(top, |l| l.min(top)),
                coarse,
            };
            let back = self.track_point(next, prev, (t.x, t.y), back_guess, bwd, backward);
            let err = (back.x - p.0).hypot(back.y - p.1);
            if !back.is_tracked() || err.is_nan() || err > threshold {
                t.status = TrackStatus::ForwardBackward;
            }
        }
        t
    }

    /// One point, one direction.
    fn track_point(
        &mut self,
        prev: &FlowPyramid,
        next: &FlowPyramid,
        p: (f32, f32),
        guess: (f32, f32),
        affine: [f32; 4],
        Levels { top, coarse }: Levels,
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
            let (ref_level, target) = (&prev.padded[level], &next.padded[level]);
            let (lw, lh) = (target.width as f32, target.height as f32);
            if !sample_reference(&mut self.patch, ref_level, pl, affine, self.config.window) {
                // The warped window reaches beyond the border: skip a coarse level.
                if level == 0 {
                    return fail(TrackStatus::OutOfImage);
                }
                continue;
            }
            let [a11, a12, a22, si, sii, sgx, sgy, sigx, sigy, n_in] = reference_sums(&self.patch);
            let det = a11 * a22 - a12 * a12;
            let min_eig = (a11 + a22 - ((a11 - a22).powi(2) + 4.0 * a12 * a12).sqrt()) / (2.0 * n);
            if min_eig < self.config.min_eigenvalue || det <= f32::EPSILON * (a11 + a22).powi(2) {
                if level == 0 {
                    return fail(TrackStatus::LowTexture);
                }
                continue;
            }
            // Photometric statistics over the part of the window inside the image.
            let n_in = n_in.max(1.0);
            let mean_i = si / n_in;
            let sigma_i = (sii / n_in - mean_i * mean_i).max(0.0).sqrt();
            let mut last = (0.0f32, 0.0f32);
            let level_start = q;
            // Coarse levels only seed the next one: a looser tolerance there.
            let eps = if level == 0 {
                self.config.epsilon
            } else {
                COARSE_EPSILON.max(self.config.epsilon)
            };
            let eps2 = eps * eps;
            // Tukey scale: unbounded on the first iteration, then from the last residual.
            let mut scale = f32::INFINITY;
            for it in 0..self.config.max_iterations {
                let (tx, ty) = (floor(q.0 - half) as isize, floor(q.1 - half) as isize);
                if !(q.0 >= -half
                    && q.1 >= -half
                    && q.0 <= lw - 1.0 + half
                    && q.1 <= lh - 1.0 + half
                    && target.holds(tx, ty, self.config.window as usize))
                {
                    // A coarse level that runs off the image is ignored (its start kept); the
                    // finest one fails.
                    if level == 0 {
                        return fail(TrackStatus::OutOfImage);
                    }
                    q = level_start;
                    break;
                }
                // Border content of the target is masked at the finest level, and with robust
                // coarse levels on those too: the reflected pixels match nothing of the
                // reference, and on coarse levels, where a window covers much of the image,
                // they can pull it off course.
                let crosses = sample_target(
                    &mut self.patch,
                    target,
                    (q.0 - half, q.1 - half),
                    self.config.window,
                ) && (level == 0 || coarse == Coarse::Robust);
                let photometric = self.config.photometric && level == 0;
                let step = if scale.is_finite() || crosses {
                    // Coarse level after its first iteration (Tukey-weighted), or a target
                    // window that crosses the image border (its outside pixels masked).
                    if crosses {
                        let [sj, sjj, s_i, s_ii, sw] = masked_stats(&self.patch);
                        let oc = if photometric {
                            let sw = sw.max(1.0);
                            let (mi, mj) = (s_i / sw, sj / sw);
                            let var_j = sjj / sw - mj * mj;
                            if var_j <= 1e-6 {
                                return fail(TrackStatus::LowTexture);
                            }
                            let g = (s_ii / sw - mi * mi).max(0.0).sqrt() / var_j.sqrt();
                            if photometric_change(g, mi - mj) {
                                (-mi + g * mj, -g)
                            } else {
                                (0.0, -1.0)
                            }
                        } else {
                            (0.0, -1.0)
                        };
                        weighted_step::<true>(&self.patch, scale, oc, sw)
                    } else {
                        // Photometric compensation is at the finest level only, which is
                        // never Tukey-weighted.
                        weighted_step::<false>(&self.patch, scale, (0.0, -1.0), n_in)
                    }
                } else {
                    let [sj, sjj, sjgx, sjgy, sij] = target_sums(&self.patch);
                    // Residual r = I + o + c·J: photometric (I − μ_I) − g (J − μ_J), or I − J.
                    // Photometric compensation at the finest level only: on the coarse levels
                    // the windows are blurred over large areas and image borders, where the
                    // gain estimate is unreliable, and the robust weights absorb brightness
                    // changes.
                    let (o, c) = if photometric {
                        let mean_j = sj / n_in;
                        let var_j = sjj / n_in - mean_j * mean_j;
                        if var_j <= 1e-6 {
                            return fail(TrackStatus::LowTexture);
                        }
                        let g = sigma_i / var_j.sqrt();
                        if photometric_change(g, mean_i - mean_j) {
                            (-mean_i + g * mean_j, -g)
                        } else {
                            (0.0, -1.0)
                        }
                    } else {
                        (0.0, -1.0)
                    };
                    // RMS of the residual over the inside part.
                    let rr = sii
                        + n_in * o * o
                        + c * c * sjj
                        + 2.0 * o * si
                        + 2.0 * c * sij
                        + 2.0 * o * c * sj;
                    Step {
                        a11,
                        a12,
                        a22,
                        bx: sigx + o * sgx + c * sjgx,
                        by: sigy + o * sgy + c * sjgy,
                        rms: (rr.max(0.0) / n_in).sqrt(),
                    }
                };
                if coarse == Coarse::Robust && level > 0 {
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
                if d.0 * d.0 + d.1 * d.1 <= eps2 {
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

/// `⌊x⌋` for the finite, moderate values of window coordinates (truncation, corrected for
/// negatives; `f32::floor` is a library call on baseline x86-64).
fn floor(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x { t - 1.0 } else { t }
}

/// Bilinear weights and integer origin of a window whose top-left sample is at `(x, y)`.
fn bilinear(x: f32, y: f32) -> (isize, isize, [f32; 4]) {
    let (fx, fy) = (floor(x), floor(y));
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

/// Fills the reference window of a level around `centre`: sample `(c, r)` of the window
/// (offset `v = (c − h, r − h)` from the centre) is `I(centre + A⁻¹ v)`, bilinear, and its
/// gradient is `A⁻ᵀ ∇I` there, in gray levels per pixel — the window as it should appear in the
/// next image when the image deforms by `A`. Outside the image the gradient is zero — those
/// pixels carry no information about the displacement, as in OpenCV — and intensities are
/// reflected (the level's border). Returns false, leaving the window unusable, when the warped
/// window reaches beyond the border.
fn sample_reference(
    patch: &mut Patch,
    level: &Padded,
    centre: (f32, f32),
    affine: [f32; 4],
    win: u32,
) -> bool {
    let win = win as usize;
    let half = (win / 2) as f32;
    // A⁻¹ maps window offsets to reference offsets.
    let inv = invert2(affine).unwrap_or(IDENTITY);
    let g = 1.0 / 32.0;
    // The window's corners bound its samples.
    let fits = [(-half, -half), (half, -half), (-half, half), (half, half)]
        .iter()
        .all(|&(vx, vy)| {
            let sx = centre.0 + inv[0] * vx + inv[1] * vy;
            let sy = centre.1 + inv[2] * vx + inv[3] * vy;
            sx.is_finite()
                && sy.is_finite()
                && level.holds(floor(sx) as isize, floor(sy) as isize, 0)
        });
    if !fits {
        return false;
    }
    if inv == IDENTITY {
        // Constant bilinear weights: rows converted once, then blended.
        let (x0, y0, wt) = bilinear(centre.0 - half, centre.1 - half);
        let (lw, lh) = ((level.width - 1) as f32, (level.height - 1) as f32);
        let (x_lo, y_lo) = (centre.0 - half, centre.1 - half);
        let span = (win - 1) as f32;
        if x_lo >= 0.0 && y_lo >= 0.0 && x_lo + span <= lw && y_lo + span <= lh {
            patch.m[..win * win].fill(1.0);
        } else {
            for r in 0..win {
                let sy = y_lo + r as f32;
                for c in 0..win {
                    let sx = x_lo + c as f32;
                    patch.m[r * win + c] =
                        f32::from(u8::from(sx >= 0.0 && sy >= 0.0 && sx <= lw && sy <= lh));
                }
            }
        }
        // As in `sample_target`: the common windows with their row length fixed.
        match win {
            11 => sample_reference_rows::<11, 12>(patch, level, (x0, y0), wt, g),
            15 => sample_reference_rows::<15, 16>(patch, level, (x0, y0), wt, g),
            21 => sample_reference_rows::<21, 22>(patch, level, (x0, y0), wt, g),
            _ => sample_reference_general(patch, level, (x0, y0), wt, g, win),
        }
        return true;
    }
    sample_reference_warped(patch, level, centre, inv, g, win);
    true
}

/// [`sample_reference`]'s warped path: sample `(c, r)` at `centre + A⁻¹ v`, bilinear, one row
/// at a time. The coordinates, weights and masks of a row are computed as arrays (loops the
/// compiler vectorises) and only the four taps of each sample are gathered one by one; the
/// arithmetic is that of the sample-by-sample loop, so the samples are the same bit for bit.
fn sample_reference_warped(
    patch: &mut Patch,
    level: &Padded,
    centre: (f32, f32),
    inv: [f32; 4],
    g: f32,
    win: usize,
) {
    let (px, gxs, gys, stride) = (&level.pixels, &level.gx, &level.gy, level.stride);
    let (lw, lh) = ((level.width - 1) as f32, (level.height - 1) as f32);
    let half = (win / 2) as f32;
    let n = win.min(MAX_ROW);
    let mut vx = [0.0f32; MAX_ROW];
    for (c, v) in vx.iter_mut().enumerate() {
        *v = c as f32 - half;
    }
    let (mut sx, mut sy) = ([0.0f32; MAX_ROW], [0.0f32; MAX_ROW]);
    let (mut ax, mut ay) = ([0.0f32; MAX_ROW], [0.0f32; MAX_ROW]);
    let (mut fx, mut fy) = ([0.0f32; MAX_ROW], [0.0f32; MAX_ROW]);
    for r in 0..win {
        let vy = r as f32 - half;
        for c in 0..n {
            sx[c] = centre.0 + inv[0] * vx[c] + inv[1] * vy;
            sy[c] = centre.1 + inv[2] * vx[c] + inv[3] * vy;
            fx[c] = floor(sx[c]);
            fy[c] = floor(sy[c]);
            ax[c] = sx[c] - fx[c];
            ay[c] = sy[c] - fy[c];
        }
        let k0 = r * win;
        for c in 0..n {
            let inside = sx[c] >= 0.0 && sy[c] >= 0.0 && sx[c] <= lw && sy[c] <= lh;
            patch.m[k0 + c] = f32::from(u8::from(inside));
        }
        for c in 0..n {
            let (ax, ay) = (ax[c], ay[c]);
            let wt = [
                (1.0 - ax) * (1.0 - ay),
                ax * (1.0 - ay),
                (1.0 - ax) * ay,
                ax * ay,
            ];
            let a = level.index(fx[c] as isize, fy[c] as isize);
            let taps = [a, a + 1, a + stride, a + stride + 1];
            let (mut i, mut gx, mut gy) = (0.0f32, 0.0f32, 0.0f32);
            for (t, k) in taps.into_iter().enumerate() {
                i += wt[t] * f32::from(px[k]);
                gx += wt[t] * f32::from(gxs[k]);
                gy += wt[t] * f32::from(gys[k]);
            }
            let k = k0 + c;
            patch.i[k] = i;
            // ∇_v I(centre + A⁻¹ v) = A⁻ᵀ ∇I
            patch.gx[k] = (inv[0] * gx + inv[2] * gy) * g;
            patch.gy[k] = (inv[1] * gx + inv[3] * gy) * g;
        }
    }
}

/// [`sample_reference`]'s rows on its constant-weight path for any window `win`.
fn sample_reference_general(
    patch: &mut Patch,
    level: &Padded,
    (x0, y0): (isize, isize),
    wt: [f32; 4],
    g: f32,
    win: usize,
) {
    let (px, gxs, gys) = (&level.pixels, &level.gx, &level.gy);
    let n = win + 1;
    let mut rows = [[[0.0f32; MAX_ROW]; 3]; 2];
    let load = |row: &mut [[f32; MAX_ROW]; 3], y: isize| {
        let a = level.index(x0, y);
        widen(&px[a..a + n], &mut row[0][..n]);
        widen_scaled(&gxs[a..a + n], &mut row[1][..n], g);
        widen_scaled(&gys[a..a + n], &mut row[2][..n], g);
    };
    load(&mut rows[0], y0);
    for r in 0..win {
        let (top, bottom) = (r % 2, (r + 1) % 2);
        load(&mut rows[bottom], y0 + r as isize + 1);
        let k = r * win;
        for (ch, out) in [&mut patch.i, &mut patch.gx, &mut patch.gy]
            .into_iter()
            .enumerate()
        {
            blend(
                wt,
                &rows[top][ch][..n],
                &rows[bottom][ch][..n],
                &mut out[k..k + win],
            );
        }
    }
}

/// [`sample_reference`]'s rows on its constant-weight path for a window of `W` (`N = W + 1`
/// samples per row): intensities and the gradients scaled by `g`.
fn sample_reference_rows<const W: usize, const N: usize>(
    patch: &mut Patch,
    level: &Padded,
    (x0, y0): (isize, isize),
    wt: [f32; 4],
    g: f32,
) {
    let row = |y: isize| -> [[f32; N]; 3] {
        let a = level.index(x0, y);
        [
            widened(&level.pixels[a..a + N]),
            widened_scaled(&level.gx[a..a + N], g),
            widened_scaled(&level.gy[a..a + N], g),
        ]
    };
    let mut top = row(y0);
    for r in 0..W {
        let bottom = row(y0 + r as isize + 1);
        let k = r * W;
        for (ch, out) in [&mut patch.i, &mut patch.gx, &mut patch.gy]
            .into_iter()
            .enumerate()
        {
            blend_fixed::<W, N>(wt, &top[ch], &bottom[ch], &mut out[k..k + W]);
        }
        top = bottom;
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

/// Samples the target window of a level from top-left `(x, y)` into `patch.j`. The caller
/// keeps the window within the border (its centre at most half a window outside the image).
/// Returns whether the window crosses the image border, and then fills `patch.mt`.
fn sample_target(patch: &mut Patch, level: &Padded, (x, y): (f32, f32), win: u32) -> bool {
    let win = win as usize;
    let (x0, y0, [w00, w01, w10, w11]) = bilinear(x, y);
    let (lw, lh) = ((level.width - 1) as f32, (level.height - 1) as f32);
    let crosses = x < 0.0 || y < 0.0 || x + (win - 1) as f32 > lw || y + (win - 1) as f32 > lh;
    if crosses {
        for r in 0..win {
            let sy = y + r as f32;
            for c in 0..win {
                let sx = x + c as f32;
                patch.mt[r * win + c] =
                    f32::from(u8::from(sx >= 0.0 && sy >= 0.0 && sx <= lw && sy <= lh));
            }
        }
    }
    let wt = [w00, w01, w10, w11];
    // The common windows (the front end's 15, the tracker's default 21, and 11) with the row
    // length known to the compiler: the row loops unroll without bounds checks, with the same
    // arithmetic as the general loop below, so the samples are the same bit for bit.
    match win {
        11 => sample_target_rows::<11, 12>(&mut patch.j, level, (x0, y0), wt),
        15 => sample_target_rows::<15, 16>(&mut patch.j, level, (x0, y0), wt),
        21 => sample_target_rows::<21, 22>(&mut patch.j, level, (x0, y0), wt),
        _ => sample_target_general(&mut patch.j, level, (x0, y0), wt, win),
    }
    crosses
}

/// [`sample_target`]'s rows for any window `win`.
fn sample_target_general(
    j: &mut [f32],
    level: &Padded,
    (x0, y0): (isize, isize),
    wt: [f32; 4],
    win: usize,
) {
    let px = &level.pixels;
    let n = win + 1;
    let mut rows = [[0.0f32; MAX_ROW]; 2];
    let a = level.index(x0, y0);
    widen(&px[a..a + n], &mut rows[0][..n]);
    for r in 0..win {
        let (top, bottom) = (r % 2, (r + 1) % 2);
        let a = level.index(x0, y0 + r as isize + 1);
        widen(&px[a..a + n], &mut rows[bottom][..n]);
        blend(
            wt,
            &rows[top][..n],
            &rows[bottom][..n],
            &mut j[r * win..(r + 1) * win],
        );
    }
}

/// [`sample_target`]'s rows for a window of `W` (`N = W + 1` samples per row).
fn sample_target_rows<const W: usize, const N: usize>(
    j: &mut [f32],
    level: &Padded,
    (x0, y0): (isize, isize),
    wt: [f32; 4],
) {
    let row = |y: isize| -> [f32; N] {
        let a = level.index(x0, y);
        widened(&level.pixels[a..a + N])
    };
    let mut top = row(y0);
    for (r, out) in j.chunks_exact_mut(W).take(W).enumerate() {
        let bottom = row(y0 + r as isize + 1);
        blend_fixed::<W, N>(wt, &top, &bottom, out);
        top = bottom;
    }
}

/// [`widen`] for rows of a compile-time length: the first `N` entries of `src` as `f32`.
#[inline(always)]
fn widened<const N: usize>(src: &[u8]) -> [f32; N] {
    std::array::from_fn(|c| f32::from(src[c]))
}

/// [`widen_scaled`] for rows of a compile-time length: `scale · src[c]` for `c < N`.
#[inline(always)]
fn widened_scaled<const N: usize>(src: &[i16], scale: f32) -> [f32; N] {
    let src = &src[..N];
    let mut out = [0.0; N];
    for c in 0..N {
        out[c] = f32::from(src[c]) * scale;
    }
    out
}

/// [`blend`] for rows of a compile-time length: `out[c] = w00 t[c] + w01 t[c+1] + w10 b[c] +
/// w11 b[c+1]` for `c < W` (`N = W + 1`).
#[inline(always)]
fn blend_fixed<const W: usize, const N: usize>(
    [w00, w01, w10, w11]: [f32; 4],
    t: &[f32; N],
    b: &[f32; N],
    out: &mut [f32],
) {
    for c in 0..W {
        out[c] = w00 * t[c] + w01 * t[c + 1] + w10 * b[c] + w11 * b[c + 1];
    }
}

/// Longest window row plus its bilinear neighbour.
const MAX_ROW: usize = 64;

/// `out[c] = src[c]` as `f32`.
fn widen(src: &[u8], out: &mut [f32]) {
    for (o, &v) in out.iter_mut().zip(src) {
        *o = f32::from(v);
    }
}

/// `out[c] = scale · src[c]` as `f32`.
fn widen_scaled(src: &[i16], out: &mut [f32], scale: f32) {
    for (o, &v) in out.iter_mut().zip(src) {
        *o = f32::from(v) * scale;
    }
}

/// Bilinear blend of two sample rows: `out[c] = w00 t[c] + w01 t[c+1] + w10 b[c] + w11 b[c+1]`
/// (`t` and `b` one longer than `out`).
fn blend([w00, w01, w10, w11]: [f32; 4], t: &[f32], b: &[f32], out: &mut [f32]) {
    let n = out.len();
    let (t0, t1, b0, b1) = (&t[..n], &t[1..=n], &b[..n], &b[1..=n]);
    for c in 0..n {
        out[c] = w00 * t0[c] + w01 * t1[c] + w10 * b0[c] + w11 * b1[c];
    }
}

/// How the coarse levels (all but the finest) are solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Coarse {
    /// Tukey-weighted residuals, target pixels on border content masked out.
    Robust,
    /// Plain least squares over the whole window, border content included (OpenCV's way).
    Plain,
}

/// The levels a track searches: the coarsest, and how the coarse ones are solved.
#[derive(Debug, Clone, Copy)]
struct Levels {
    top: usize,
    coarse: Coarse,
}

/// Smallest gain change `|g − 1|` and mean difference (gray levels) between the two windows
/// for which the finest level compensates brightness and contrast. Below both, the windows show
/// no photometric change worth modelling: estimating a gain from windows that differ by their
/// deformation (zoom, shear) only adds noise, and the plain residual `I − J` is used.
const PHOTOMETRIC_MIN_GAIN_CHANGE: f32 = 0.05;
const PHOTOMETRIC_MIN_BIAS_CHANGE: f32 = 5.0;

/// Whether the window statistics (gain `g = σ_I / σ_J`, mean difference `μ_I − μ_J`) show a
/// brightness or contrast change to compensate. Decided at every iteration from the current
/// target window (deciding once per level measured slightly worse on the hold-out fixtures).
fn photometric_change(gain: f32, mean_difference: f32) -> bool {
    (gain - 1.0).abs() >= PHOTOMETRIC_MIN_GAIN_CHANGE
        || mean_difference.abs() >= PHOTOMETRIC_MIN_BIAS_CHANGE
}

/// Convergence tolerance of the coarse levels, pixels of the level (an error of this size is
/// corrected by the next level's first iteration).
const COARSE_EPSILON: f32 = 0.05;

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

/// Weighted normal equations for the residual `r = I + o + c·J`: Tukey biweights
/// `w = (1 − (r/s)²)²` for `|r| < s` (0 beyond; all 1 for an infinite `s`), so occluded pixels
/// and image borders do not drag the window, times the target mask `mt` when `MASKED` (pixels
/// whose target sample is border content carry no information). `count` is the number of
/// valid pixels the RMS residual is taken over.
fn weighted_step<const MASKED: bool>(
    patch: &Patch,
    scale: f32,
    (o, c): (f32, f32),
    count: f32,
) -> Step {
    let inv_c2 = if scale.is_finite() {
        1.0 / (scale * scale)
    } else {
        0.0
    };
    let mut acc = [[0.0f32; LANES]; 6];
    for (((((i, j), gx), gy), m), mt) in patch
        .i
        .as_chunks::<LANES>()
        .0
        .iter()
        .zip(patch.j.as_chunks::<LANES>().0.iter())
        .zip(patch.gx.as_chunks::<LANES>().0.iter())
        .zip(patch.gy.as_chunks::<LANES>().0.iter())
        .zip(patch.m.as_chunks::<LANES>().0.iter())
        .zip(patch.mt.as_chunks::<LANES>().0.iter())
    {
        for l in 0..LANES {
            let r = i[l] + o + c * j[l];
            let u = (r * r * inv_c2).min(1.0);
            let valid = if MASKED { mt[l] * m[l] } else { m[l] };
            let wgt = (1.0 - u) * (1.0 - u) * valid;
            let (wx, wy) = (wgt * gx[l], wgt * gy[l]);
            acc[0][l] += wx * gx[l];
            acc[1][l] += wx * gy[l];
            acc[2][l] += wy * gy[l];
            acc[3][l] += wx * r;
            acc[4][l] += wy * r;
            acc[5][l] += valid * r * r;
        }
    }
    let [a11, a12, a22, bx, by, rr] = acc.map(|a| a.iter().sum::<f32>());
    Step {
        a11,
        a12,
        a22,
        bx,
        by,
        rms: (rr / count.max(1.0)).sqrt(),
    }
}

/// `[ΣwJ, ΣwJ², ΣwI, ΣwI², Σw]` with `w = m · mt`: the photometric statistics of the pixels
/// inside the image in both windows.
fn masked_stats(patch: &Patch) -> [f32; 5] {
    let mut acc = [[0.0f32; LANES]; 5];
    for (((i, j), m), mt) in patch
        .i
        .as_chunks::<LANES>()
        .0
        .iter()
        .zip(patch.j.as_chunks::<LANES>().0.iter())
        .zip(patch.m.as_chunks::<LANES>().0.iter())
        .zip(patch.mt.as_chunks::<LANES>().0.iter())
    {
        for l in 0..LANES {
            let w = m[l] * mt[l];
            acc[0][l] += w * j[l];
            acc[1][l] += w * j[l] * j[l];
            acc[2][l] += w * i[l];
            acc[3][l] += w * i[l] * i[l];
            acc[4][l] += w;
        }
    }
    acc.map(|a| a.iter().sum())
}

/// Number of independent accumulators, so the compiler can vectorise the reductions.
const LANES: usize = 8;

/// `[Σgx², Σgx·gy, Σgy², ΣmI, ΣmI², Σgx, Σgy, ΣI·gx, ΣI·gy, Σm]` of the reference window
/// (`m` the inside-the-image mask).
fn reference_sums(patch: &Patch) -> [f32; 10] {
    let mut acc = [[0.0f32; LANES]; 10];
    for (((i, gx), gy), m) in patch
        .i
        .as_chunks::<LANES>()
        .0
        .iter()
        .zip(patch.gx.as_chunks::<LANES>().0.iter())
        .zip(patch.gy.as_chunks::<LANES>().0.iter())
        .zip(patch.m.as_chunks::<LANES>().0.iter())
    {
        for l in 0..LANES {
            acc[0][l] += gx[l] * gx[l];
            acc[1][l] += gx[l] * gy[l];
            acc[2][l] += gy[l] * gy[l];
            acc[3][l] += m[l] * i[l];
            acc[4][l] += m[l] * i[l] * i[l];
            acc[9][l] += m[l];
            acc[5][l] += gx[l];
            acc[6][l] += gy[l];
            acc[7][l] += i[l] * gx[l];
            acc[8][l] += i[l] * gy[l];
        }
    }
    acc.map(|a| a.iter().sum())
}

/// `[ΣmJ, ΣmJ², ΣJ·gx, ΣJ·gy, ΣmI·J]` of the target window.
fn target_sums(patch: &Patch) -> [f32; 5] {
    let mut acc = [[0.0f32; LANES]; 5];
    for ((((i, j), gx), gy), m) in patch
        .i
        .as_chunks::<LANES>()
        .0
        .iter()
        .zip(patch.j.as_chunks::<LANES>().0.iter())
        .zip(patch.gx.as_chunks::<LANES>().0.iter())
        .zip(patch.gy.as_chunks::<LANES>().0.iter())
        .zip(patch.m.as_chunks::<LANES>().0.iter())
    {
        for l in 0..LANES {
            let mj = m[l] * j[l];
            acc[0][l] += mj;
            acc[1][l] += mj * j[l];
            acc[2][l] += j[l] * gx[l];
            acc[3][l] += j[l] * gy[l];
            acc[4][l] += mj * i[l];
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A two-level pyramid of a 97 × 71 pattern with no repeat at window scale.
    fn pattern_pyramid() -> FlowPyramid {
        let (w, h) = (97u32, 71u32);
        let img = GrayImage::from_fn(w, h, |x, y| {
            image::Luma([((x * 37 + y * 91 + x * y * 7) % 251) as u8])
        });
        let mut pyramid = FlowPyramid::new(w, h, 2).unwrap_or_else(|e| panic!("{e}"));
        pyramid.build(&img).unwrap_or_else(|e| panic!("{e}"));
        pyramid
    }

    /// The warped reference window (row arrays, taps gathered per sample) equals each sample
    /// computed on its own as `docs/msckf-frontend.md` §6 writes it, bit for bit, under
    /// rotation, scale and shear, inside the image and over its border.
    #[test]
    fn warped_sampling_equals_the_sample_by_sample_formula() {
        let pyramid = pattern_pyramid();
        let affines = [
            [1.02f32, 0.03, -0.04, 0.99],
            [0.9659, -0.2588, 0.2588, 0.9659],
            [1.3, 0.2, 0.0, 0.8],
        ];
        let mut windows = 0;
        for win in [7usize, 15, 21] {
            let config = KltConfig {
                window: win as u32,
                ..KltConfig::default()
            };
            let mut tracker = KltTracker::new(config).unwrap_or_else(|e| panic!("{e}"));
            for level in &pyramid.padded {
                for &centre in &[(12.3f32, 14.8f32), (30.5, 20.25), (2.2, 3.7), (45.9, 30.1)] {
                    for affine in affines {
                        if !sample_reference(&mut tracker.patch, level, centre, affine, win as u32)
                        {
                            continue;
                        }
                        windows += 1;
                        let inv = invert2(affine).unwrap_or(IDENTITY);
                        let half = (win / 2) as f32;
                        let (lw, lh) = ((level.width - 1) as f32, (level.height - 1) as f32);
                        for r in 0..win {
                            for c in 0..win {
                                let (vx, vy) = (c as f32 - half, r as f32 - half);
                                let sx = centre.0 + inv[0] * vx + inv[1] * vy;
                                let sy = centre.1 + inv[2] * vx + inv[3] * vy;
                                let (x0, y0, wt) = bilinear(sx, sy);
                                let a = level.index(x0, y0);
                                let taps = [a, a + 1, a + level.stride, a + level.stride + 1];
                                let (mut i, mut gx, mut gy) = (0.0f32, 0.0f32, 0.0f32);
                                for (t, k) in taps.into_iter().enumerate() {
                                    i += wt[t] * f32::from(level.pixels[k]);
                                    gx += wt[t] * f32::from(level.gx[k]);
                                    gy += wt[t] * f32::from(level.gy[k]);
                                }
                                let inside = sx >= 0.0 && sy >= 0.0 && sx <= lw && sy <= lh;
                                let g = 1.0 / 32.0;
                                let expected = [
                                    i,
                                    (inv[0] * gx + inv[2] * gy) * g,
                                    (inv[1] * gx + inv[3] * gy) * g,
                                    f32::from(u8::from(inside)),
                                ];
                                let k = r * win + c;
                                let p = &tracker.patch;
                                let got = [p.i[k], p.gx[k], p.gy[k], p.m[k]];
                                for (e, g) in expected.iter().zip(got) {
                                    assert_eq!(e.to_bits(), g.to_bits(), "win {win} ({r}, {c})");
                                }
                            }
                        }
                    }
                }
            }
        }
        // Windows partly outside the image (the reflected border) are among them.
        assert!(windows >= 60, "{windows} windows sampled");
    }

    /// The fixed-width samplers give the general ones' samples bit for bit, at integer and
    /// fractional positions, inside the image and over its border.
    #[test]
    fn fixed_width_sampling_equals_the_general_loop() {
        let pyramid = pattern_pyramid();
        for win in [11usize, 15, 21] {
            let config = KltConfig {
                window: win as u32,
                ..KltConfig::default()
            };
            let mut fixed = KltTracker::new(config).unwrap_or_else(|e| panic!("{e}"));
            let mut general = fixed.clone();
            for level in &pyramid.padded {
                for &(x, y) in &[(3.0f32, 4.0f32), (20.25, 17.6), (-5.3, 2.9), (40.7, 33.1)] {
                    let (x0, y0, wt) = bilinear(x, y);
                    sample_target(&mut fixed.patch, level, (x, y), win as u32);
                    sample_target_general(&mut general.patch.j, level, (x0, y0), wt, win);
                    assert!(
                        fixed
                            .patch
                            .j
                            .iter()
                            .zip(&general.patch.j)
                            .all(|(a, b)| a.to_bits() == b.to_bits())
                    );
                    let half = (win / 2) as f32;
                    let centre = (x + half, y + half);
                    let (x0, y0, wt) = bilinear(centre.0 - half, centre.1 - half);
                    assert!(sample_reference(
                        &mut fixed.patch,
                        level,
                        centre,
                        IDENTITY,
                        win as u32
                    ));
                    sample_reference_general(
                        &mut general.patch,
                        level,
                        (x0, y0),
                        wt,
                        1.0 / 32.0,
                        win,
                    );
                    for (a, b) in [
                        (&fixed.patch.i, &general.patch.i),
                        (&fixed.patch.gx, &general.patch.gx),
                        (&fixed.patch.gy, &general.patch.gy),
                    ] {
                        assert!(
                            a[..win * win]
                                .iter()
                                .zip(&b[..win * win])
                                .all(|(p, q)| p.to_bits() == q.to_bits())
                        );
                    }
                }
            }
        }
    }
}
