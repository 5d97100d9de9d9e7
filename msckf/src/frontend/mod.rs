//! The stereo front end: per stereo frame, track the features of the previous frame (KLT with a
//! gyro prediction and a forward–backward check), match them into the right image, reject
//! temporal outliers by two-point RANSAC in both cameras, refill the grid with new FAST corners,
//! and report every feature as a [`StereoObservation`] in undistorted normalised coordinates.
//!
//! Feature ids are unique for the life of the [`FrontEnd`]; a feature keeps its id for as long
//! as it is tracked and matched, and its track length counts the frames it has been seen in.
//!
//! Its stages, each usable on its own:
//!
//! - [`pyramid`]: Gaussian image pyramids with OpenCV's `pyrDown` arithmetic, buffers reused.
//! - [`fast`]: FAST-9 (16-pixel circle) with OpenCV's score and 3×3 non-maximum suppression;
//!   the same corner set as OpenCV's `FastFeatureDetector` (`TYPE_9_16`).
//! - [`grid`]: grid-based selection of new features (best per cell, minimum distance, tracked
//!   features kept), as the S-MSCKF front end refills its grid.
//! - [`klt`]: pyramidal Lucas–Kanade tracking with a gyro-predicted position and deformation,
//!   photometric compensation and a forward–backward check.
//! - [`matching`]: stereo matching seeded at infinite depth with epipolar and depth checks.
//! - [`ransac`]: gyro-aided two-point RANSAC.

pub mod fast;
pub mod grid;
pub mod klt;
pub mod matching;
pub mod pyramid;
pub mod ransac;

use crate::camera::{CameraModel, StereoRig};
use crate::error::ImageError;
use crate::frontend::fast::{FastConfig, FastDetector, Region};
use crate::frontend::grid::{GridConfig, GridSelector};
use crate::frontend::klt::{
    BackwardStart, FlowPyramid, KltConfig, KltTracker, Prediction, Track, predict_from_rotation,
};
use crate::frontend::matching::{StereoConfig, StereoMatch, StereoMatcher, focal};
use crate::frontend::ransac::{RansacConfig, TwoPointRansac};
use crate::observation::{FeatureFrame, StereoObservation};
use image::GrayImage;
use nalgebra::{Rotation3, Vector2};
use thiserror::Error;

/// Frames for which a corner whose stereo match failed keeps new candidates away.
const FAILED_MEMORY: u32 = 8;

/// The default [`FrontEndConfig::max_features`].
const MAX_FEATURES: usize = 230;

/// The temporal tracker's default coarsest level ([`FrontEndConfig::klt`]): with the gyro
/// prediction, what is left of a feature's motion is the parallax of the translation, 2 px in
/// the median and under 9 px for 99 % of the tracks at 20 Hz on the EuRoC and car runs, which
/// levels 0–2 cover (a 15 px window spans 60 px at level 2). Level 3 as well costs 11 % more
/// front-end work for no accuracy measurable over the runs' scatter except on a repeated
/// texture (`temporal_max_level: 3` there); levels 0–1 alone lock onto the wrong period of
/// one (`docs/benchmarks.md`).
const TEMPORAL_MAX_LEVEL: usize = 2;

/// The seeded stereo tracker's default coarsest level ([`FrontEndConfig::stereo_refine_klt`]):
/// its seed is the previous match moved by the left image's motion, within a pixel or two, so
/// the finest level suffices; a feature whose seeded match fails is matched again from
/// infinite depth over the stereo tracker's four levels.
const REFINE_MAX_LEVEL: usize = 0;

/// New corners tried per free place in a grid cell (the stereo match fails for many).
const CANDIDATES_PER_SLOT: u32 = 3;

/// Parameters of the front end.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct FrontEndConfig {
    /// Temporal tracking (previous → current left image).
    pub klt: KltConfig,
    /// Stereo tracking (left → right) of new features, seeded at infinite depth, with its own
    /// forward–backward check: between the two cameras the floor and other slanted surfaces
    /// deform the window, and the check removes most of the resulting false matches before the
    /// epipolar one.
    pub stereo_klt: KltConfig,
    /// Stereo tracking of features already tracked, seeded at their previous right-image
    /// position moved by their left-image motion, so a shallow pyramid suffices. A feature
    /// whose seeded match fails is matched again from infinite depth with `stereo_klt`.
    pub stereo_refine_klt: KltConfig,
    /// At most this many new corners are stereo-matched per frame (the best-scored first), so
    /// the cost of refilling the grid stays bounded where matches keep failing. A frame in
    /// which tracking collapsed (the first; after an outage or a blank frame: fewer than a
    /// quarter of the previous frame's features survive) is not limited.
    pub max_new_per_frame: usize,
    /// New features are added only while the front end tracks fewer than this many (0: none
    /// is ever added): in a rich scene the grid's cells overfill as features move (tracked
    /// features are never dropped), and the cost of a frame grows with its features. Tracked
    /// features are never dropped for it. (OpenVINS's `num_pts`, per camera.)
    pub max_features: usize,
    /// Stereo epipolar and depth checks.
    pub stereo: StereoConfig,
    /// Corner detection for new features.
    pub fast: FastConfig,
    /// Grid selection of new features.
    pub grid: GridConfig,
    /// Temporal RANSAC; its threshold is in pixels here (converted with each camera's focal
    /// length).
    pub ransac_threshold_px: f64,
    /// Confidence, iteration bound and seed of the RANSAC.
    pub ransac: RansacConfig,
}

impl Default for FrontEndConfig {
    /// msckf_vio's 15 × 15 window and at most 10 iterations per level (a track that has not
    /// converged by then is almost always a failure, and failures would otherwise cost the full
    /// 30) for the temporal and new-stereo tracks, over levels 0–2 for the temporal track (its
    /// gyro prediction leaves only the translation's parallax to find) and 0–3 for the new
    /// stereo matches (seeded at infinite depth, so a near feature's whole disparity);
    /// every tracker's forward–backward check started at the origin, at level 0 only, with a
    /// 0.25 px threshold ([`BackwardStart::Origin`]: fewer false tracks than the symmetric check
    /// at 1 px except on a repeated pattern, for 40 % fewer iterations, `docs/benchmarks.md`);
    /// the plain retry of a rejected track for the temporal tracks only;
    /// level 0 only for the seeded stereo track (its seed is within a pixel or two; it keeps
    /// the backward check, and the epipolar check and RANSAC follow); at most 60 new corners per
    /// frame; FAST
    /// threshold 10 (msckf_vio's); a 1 px RANSAC threshold; the other stages' defaults.
    fn default() -> Self {
        let klt = KltConfig {
            window: 15,
            max_iterations: 10,
            forward_backward: Some(0.25),
            backward_start: BackwardStart::Origin,
            backward_max_level: Some(0),
            ..KltConfig::default()
        };
        Self {
            klt: KltConfig {
                max_level: TEMPORAL_MAX_LEVEL,
                ..klt
            },
            // Between the cameras the backward check rejects most of what fails (slanted
            // surfaces deform the window), and a second try rarely helps.
            stereo_klt: KltConfig {
                retry_plain: false,
                ..klt
            },
            stereo_refine_klt: KltConfig {
                max_level: REFINE_MAX_LEVEL,
                retry_plain: false,
                ..klt
            },
            max_new_per_frame: 60,
            max_features: MAX_FEATURES,
            stereo: StereoConfig::default(),
            fast: FastConfig {
                threshold: 10,
                nonmax_suppression: true,
            },
            grid: GridConfig::default(),
            ransac_threshold_px: 1.0,
            ransac: RansacConfig::default(),
        }
    }
}

impl FrontEndConfig {
    /// Reads a configuration from YAML: a map with any of `fast_threshold`, `window`,
    /// `max_level`, `temporal_max_level`, `stereo_max_level`, `refine_max_level`,
    /// `forward_backward` (px, or `null`/`false` for off), `backward_start` (`origin` or
    /// `symmetric`, [`BackwardStart`]), `backward_max_level`, `max_new_per_frame`,
    /// `max_features`, `grid_rows`, `grid_cols`, `grid_per_cell`, `grid_min_distance`,
    /// `ransac_threshold_px`, `max_epipolar_px`, `min_depth`, `max_depth`; the rest keep their
    /// defaults. `max_level` sets the coarsest level of the temporal and the new-feature stereo
    /// tracker both; `temporal_max_level`, `stereo_max_level` and `refine_max_level` set one
    /// tracker's each ([`FrontEndConfig::klt`], [`FrontEndConfig::stereo_klt`],
    /// [`FrontEndConfig::stereo_refine_klt`]) and take precedence over `max_level`; `window`,
    /// `forward_backward`, `backward_start` and `backward_max_level` apply to all three.
    ///
    /// # Errors
    /// [`FrontEndError::Yaml`] for malformed YAML, unknown keys or wrongly typed or
    /// out-of-range values.
    pub fn from_yaml_str(text: &str) -> Result<Self, FrontEndError> {
        let file: Option<FrontEndFile> = crate::yaml::parse(text).map_err(FrontEndError::Yaml)?;
        file.map_or(Ok(Self::default()), FrontEndFile::apply)
    }

    /// [`FrontEndConfig::from_yaml_str`] of a section of a larger YAML document, errors naming
    /// the path after `prefix`.
    pub(crate) fn from_yaml_value(
        value: serde_norway::Value,
        prefix: &str,
    ) -> Result<Self, FrontEndError> {
        if value.is_null() {
            return Ok(Self::default());
        }
        let file: FrontEndFile =
            crate::yaml::from_value(value, prefix).map_err(FrontEndError::Yaml)?;
        file.apply()
    }
}

/// The YAML shape of the front end's tuning keys ([`FrontEndConfig::from_yaml_str`]); each key
/// sets one or more fields of the defaults.
#[derive(Debug, Default, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
struct FrontEndFile {
    fast_threshold: Option<u8>,
    window: Option<u32>,
    max_level: Option<usize>,
    temporal_max_level: Option<usize>,
    stereo_max_level: Option<usize>,
    refine_max_level: Option<usize>,
    /// Missing: the default; `null` or `false`: off; a number: the threshold, px.
    #[serde(deserialize_with = "present")]
    forward_backward: Option<Option<ForwardBackward>>,
    backward_max_level: Option<usize>,
    backward_start: Option<BackwardStartKey>,
    max_new_per_frame: Option<u32>,
    max_features: Option<u32>,
    grid_rows: Option<u32>,
    grid_cols: Option<u32>,
    grid_per_cell: Option<u32>,
    grid_min_distance: Option<u32>,
    ransac_threshold_px: Option<f64>,
    max_epipolar_px: Option<f64>,
    min_depth: Option<f64>,
    max_depth: Option<f64>,
}

/// `backward_start`: `symmetric` or `origin` ([`BackwardStart`]).
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
enum BackwardStartKey {
    Symmetric,
    Origin,
}

/// `forward_backward`: `false` (off) or a threshold in pixels.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(untagged)]
enum ForwardBackward {
    /// Only `false` is accepted.
    Switch(bool),
    /// Threshold, px.
    Pixels(f64),
}

/// A present key as `Some`, so that `null` (`Some(None)`) differs from a missing key (`None`).
fn present<'de, D, T>(d: D) -> Result<Option<T>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de>,
{
    T::deserialize(d).map(Some)
}

impl FrontEndFile {
    fn apply(self) -> Result<FrontEndConfig, FrontEndError> {
        let bad = |m: String| FrontEndError::Yaml(m);
        let limit = |key: &str, v: u64, max: u64| {
            if v <= max {
                Ok(v)
            } else {
                Err(bad(format!(
                    "`{key}` must be an integer in 0..={max}, got {v}"
                )))
            }
        };
        let mut c = FrontEndConfig::default();
        if let Some(t) = self.fast_threshold {
            c.fast.threshold = t;
        }
        if let Some(w) = self.window {
            let w = limit("window", u64::from(w), 63)? as u32;
            c.klt.window = w;
            c.stereo_klt.window = w;
            c.stereo_refine_klt.window = w;
        }
        if let Some(l) = self.max_level {
            let l = limit("max_level", l as u64, 8)? as usize;
            c.klt.max_level = l;
            c.stereo_klt.max_level = l;
        }
        let levels = [
            ("temporal_max_level", self.temporal_max_level, &mut c.klt),
            ("stereo_max_level", self.stereo_max_level, &mut c.stereo_klt),
            (
                "refine_max_level",
                self.refine_max_level,
                &mut c.stereo_refine_klt,
            ),
        ];
        for (key, l, klt) in levels {
            if let Some(l) = l {
                klt.max_level = limit(key, l as u64, 8)? as usize;
            }
        }
        if let Some(fb) = self.forward_backward {
            let fb = match fb {
                None | Some(ForwardBackward::Switch(false)) => None,
                Some(ForwardBackward::Pixels(px)) => Some(px as f32),
                Some(ForwardBackward::Switch(true)) => {
                    return Err(bad(
                        "`forward_backward` must be a threshold in pixels, or null/false for off"
                            .into(),
                    ));
                }
            };
            c.klt.forward_backward = fb;
            c.stereo_klt.forward_backward = fb;
            c.stereo_refine_klt.forward_backward = fb;
        }
        if let Some(l) = self.backward_max_level {
            let l = limit("backward_max_level", l as u64, 8)? as usize;
            for k in [&mut c.klt, &mut c.stereo_klt, &mut c.stereo_refine_klt] {
                k.backward_max_level = Some(l);
            }
        }
        if let Some(b) = self.backward_start {
            let b = match b {
                BackwardStartKey::Symmetric => BackwardStart::Symmetric,
                BackwardStartKey::Origin => BackwardStart::Origin,
            };
            for k in [&mut c.klt, &mut c.stereo_klt, &mut c.stereo_refine_klt] {
                k.backward_start = b;
            }
        }
        if let Some(n) = self.max_new_per_frame {
            c.max_new_per_frame = n as usize;
        }
        if let Some(n) = self.max_features {
            c.max_features = n as usize;
        }
        let grid = [
            ("grid_rows", self.grid_rows, &mut c.grid.rows),
            ("grid_cols", self.grid_cols, &mut c.grid.cols),
            ("grid_per_cell", self.grid_per_cell, &mut c.grid.per_cell),
            (
                "grid_min_distance",
                self.grid_min_distance,
                &mut c.grid.min_distance,
            ),
        ];
        for (key, v, slot) in grid {
            if let Some(v) = v {
                *slot = limit(key, u64::from(v), 1 << 16)? as u32;
            }
        }
        let numbers = [
            (self.ransac_threshold_px, &mut c.ransac_threshold_px),
            (self.max_epipolar_px, &mut c.stereo.max_epipolar_px),
            (self.min_depth, &mut c.stereo.min_depth),
            (self.max_depth, &mut c.stereo.max_depth),
        ];
        for (v, slot) in numbers {
            if let Some(v) = v {
                *slot = v;
            }
        }
        Ok(c)
    }
}

/// Errors of the front end.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum FrontEndError {
    /// An image or a kernel could not be used.
    #[error(transparent)]
    Image(#[from] ImageError),
    /// The frame time is NaN/infinite or not after the previous frame.
    #[error("frame time {got} s is not finite or not after the previous frame at {previous} s")]
    Timestamp {
        /// The frame time given.
        got: f64,
        /// The previous frame time.
        previous: f64,
    },
    /// A parameter is unusable.
    #[error("invalid front-end configuration: {0}")]
    Config(&'static str),
    /// A YAML configuration could not be read.
    #[error("front-end configuration: {0}")]
    Yaml(String),
}

/// A feature currently tracked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feature {
    /// Unique id.
    pub id: u64,
    /// Left-image pixel in the current frame.
    pub px0: (f32, f32),
    /// Right-image pixel in the current frame.
    pub px1: (f32, f32),
    /// Frames this feature has been seen in, the current one included.
    pub track_length: u32,
}

/// What happened to the features in the last frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrameStats {
    /// Median distance, pixels, between where the temporal tracks ended and where the gyro
    /// predicted them: the image motion not explained by rotation (NaN without tracks). Near
    /// zero when the platform stands still.
    pub median_disparity: f32,
    /// Features of the previous frame.
    pub before: usize,
    /// Lost by the temporal KLT track.
    pub lost_tracking: usize,
    /// Lost by the stereo match.
    pub lost_stereo: usize,
    /// Rejected by the temporal RANSAC.
    pub lost_ransac: usize,
    /// New corners offered to the stereo match: at most three per free place of a grid cell
    /// and per feature below `max_features`, and at most `max_new_per_frame` unless tracking
    /// collapsed.
    pub candidates: usize,
    /// New features added.
    pub added: usize,
    /// Features after the frame.
    pub after: usize,
}

/// The stereo front end; every buffer is allocated by [`FrontEnd::new`] (or grows once to the
/// feature count), so steady-state frames allocate nothing but the returned [`FeatureFrame`].
#[derive(Debug)]
pub struct FrontEnd<C0, C1> {
    rig: StereoRig<C0, C1>,
    config: FrontEndConfig,
    prev0: FlowPyramid,
    cur0: FlowPyramid,
    cur1: FlowPyramid,
    tracker: KltTracker,
    stereo_tracker: KltTracker,
    refine_tracker: KltTracker,
    matcher: StereoMatcher,
    ransac0: TwoPointRansac,
    ransac1: TwoPointRansac,
    fast: FastDetector,
    /// The configured grid, which picks the candidates.
    candidate_grid: GridSelector,
    /// Features per cell.
    cell_counts: Vec<u32>,
    /// Candidates each cell is offered: `CANDIDATES_PER_SLOT` per free place.
    cell_room: Vec<u32>,
    /// The cells with room for a new feature, searched for corners.
    rooms: Vec<Region>,
    features: Vec<Feature>,
    next_id: u64,
    last_time: Option<f64>,
    stats: FrameStats,
    // Scratch.
    points: Vec<(f32, f32)>,
    seeds: Vec<(f32, f32)>,
    retry: Vec<usize>,
    retry_matches: Vec<StereoMatch>,
    predictions: Vec<Prediction>,
    tracks: Vec<Track>,
    matches: Vec<StereoMatch>,
    /// Normalised points for the RANSACs: left previous, left current, right previous, right
    /// current.
    norm: [Vec<Vector2<f64>>; 4],
    inliers0: Vec<bool>,
    inliers1: Vec<bool>,
    kept: Vec<(Feature, (f32, f32))>,
    disparities: Vec<f32>,
    /// New corners whose stereo match failed recently, and how many frames ago.
    failed: Vec<((f32, f32), u32)>,
}

impl<C0: CameraModel, C1: CameraModel> FrontEnd<C0, C1> {
    /// A front end for `rig` (both cameras of the same resolution).
    ///
    /// # Errors
    /// [`FrontEndError::Config`] when the cameras differ in resolution or the RANSAC threshold
    /// is not positive; [`FrontEndError::Image`] for an invalid stage configuration.
    pub fn new(rig: StereoRig<C0, C1>, config: FrontEndConfig) -> Result<Self, FrontEndError> {
        let (w, h) = rig.cam0.resolution();
        if rig.cam1.resolution() != (w, h) {
            return Err(FrontEndError::Config(
                "both cameras must have the same resolution",
            ));
        }
        if !(config.ransac_threshold_px > 0.0 && config.ransac_threshold_px.is_finite()) {
            return Err(FrontEndError::Config(
                "the RANSAC threshold must be positive",
            ));
        }
        let levels = config
            .klt
            .max_level
            .max(config.stereo_klt.max_level)
            .max(config.stereo_refine_klt.max_level)
            + 1;
        let pyramid = FlowPyramid::new(w, h, levels)?;
        let ransac = |f: f64| {
            TwoPointRansac::new(RansacConfig {
                threshold: config.ransac_threshold_px / f,
                ..config.ransac
            })
        };
        let (f0, f1) = (focal(&rig.cam0), focal(&rig.cam1));
        let fast = FastDetector::new(w, h)?;
        let candidates = (w.saturating_sub(6) as usize) * (h.saturating_sub(6) as usize);
        let candidate_grid = GridSelector::new(w, h, config.grid, candidates.max(1))?;
        // In range: the selector accepted the grid (no more cells than pixels).
        let cells = config.grid.rows as usize * config.grid.cols as usize;
        Ok(Self {
            config,
            prev0: pyramid.clone(),
            cur0: pyramid.clone(),
            cur1: pyramid,
            tracker: KltTracker::new(config.klt)?,
            stereo_tracker: KltTracker::new(config.stereo_klt)?,
            refine_tracker: KltTracker::new(config.stereo_refine_klt)?,
            matcher: StereoMatcher::new(config.stereo)?,
            ransac0: ransac(f0)?,
            ransac1: ransac(f1)?,
            fast,
            candidate_grid,
            cell_counts: vec![0; cells],
            cell_room: vec![0; cells],
            rooms: Vec::with_capacity(cells),
            rig,
            features: Vec::new(),
            next_id: 0,
            last_time: None,
            stats: FrameStats::default(),
            points: Vec::new(),
            seeds: Vec::new(),
            retry: Vec::new(),
            retry_matches: Vec::new(),
            predictions: Vec::new(),
            tracks: Vec::new(),
            matches: Vec::new(),
            norm: Default::default(),
            inliers0: Vec::new(),
            inliers1: Vec::new(),
            kept: Vec::new(),
            disparities: Vec::new(),
            failed: Vec::new(),
        })
    }

    /// The stereo rig.
    pub fn rig(&self) -> &StereoRig<C0, C1> {
        &self.rig
    }

    /// The configuration.
    pub fn config(&self) -> &FrontEndConfig {
        &self.config
    }

    /// The features after the last frame.
    pub fn features(&self) -> &[Feature] {
        &self.features
    }

    /// What happened in the last frame.
    pub fn stats(&self) -> FrameStats {
        self.stats
    }

    /// Forgets every feature (ids keep counting up), for instance after a long gap.
    pub fn reset(&mut self) {
        self.features.clear();
        self.failed.clear();
        self.last_time = None;
    }

    /// Processes one stereo frame taken at `stamp` (seconds). `r_cur_prev`, when known, is
    /// the rotation of the left camera since the previous frame (a direction `x` of the
    /// previous camera frame is `r_cur_prev · x` in the current one), integrated from the gyro.
    ///
    /// Images that are all black, saturated or without texture give an empty frame.
    ///
    /// # Errors
    /// [`FrontEndError::Image`] for images of the wrong size; [`FrontEndError::Timestamp`] for
    /// a time that is not finite or not after the previous frame. The state is unchanged on
    /// error.
    pub fn process(
        &mut self,
        stamp: f64,
        left: &GrayImage,
        right: &GrayImage,
        r_cur_prev: Option<&Rotation3<f64>>,
    ) -> Result<FeatureFrame, FrontEndError> {
        let previous = self.last_time.unwrap_or(f64::NEG_INFINITY);
        if !(stamp.is_finite() && stamp > previous) {
            return Err(FrontEndError::Timestamp {
                got: stamp,
                previous,
            });
        }
        let (w, h) = self.rig.cam0.resolution();
        for img in [left, right] {
            if img.dimensions() != (w, h) {
                return Err(ImageError::SizeMismatch {
                    width: w,
                    height: h,
                    got_width: img.width(),
                    got_height: img.height(),
                }
                .into());
            }
        }
        self.cur0.build(left)?;
        self.cur1.build(right)?;
        let rotation = r_cur_prev.copied().unwrap_or_else(Rotation3::identity);
        let rotation = if rotation.matrix().iter().all(|v| v.is_finite()) {
            rotation
        } else {
            Rotation3::identity()
        };
        self.stats = FrameStats {
            before: self.features.len(),
            median_disparity: f32::NAN,
            ..FrameStats::default()
        };
        if !self.features.is_empty() {
            self.track_features(&rotation)?;
        }
        self.add_features()?;
        self.stats.after = self.features.len();
        std::mem::swap(&mut self.prev0, &mut self.cur0);
        self.last_time = Some(stamp);
        Ok(self.observations(stamp))
    }

    /// Temporal tracking, stereo matching and RANSAC of the existing features.
    fn track_features(&mut self, rotation: &Rotation3<f64>) -> Result<(), FrontEndError> {
        self.points.clear();
        self.points.extend(self.features.iter().map(|f| f.px0));
        predict_from_rotation(
            &self.rig.cam0,
            rotation,
            &self.points,
            &mut self.predictions,
        );
        self.tracker.track(
            &self.prev0,
            &self.cur0,
            &self.points,
            Some(&self.predictions),
            &mut self.tracks,
        )?;
        // Survivors of the temporal track: the previous feature and its new left pixel.
        self.kept.clear();
        self.disparities.clear();
        for ((f, t), p) in self
            .features
            .iter()
            .zip(&self.tracks)
            .zip(&self.predictions)
        {
            if t.is_tracked() {
                self.kept.push((*f, (t.x, t.y)));
                self.disparities.push((t.x - p.x).hypot(t.y - p.y));
            }
        }
        self.disparities.sort_by(f32::total_cmp);
        self.stats.median_disparity = self
            .disparities
            .get(self.disparities.len() / 2)
            .copied()
            .unwrap_or(f32::NAN);
        self.stats.lost_tracking = self.features.len() - self.kept.len();
        // Stereo matches of the survivors, seeded at their previous right-image position moved
        // by their left-image motion; failures are matched again from infinite depth.
        self.points.clear();
        self.points.extend(self.kept.iter().map(|k| k.1));
        self.seeds.clear();
        self.seeds.extend(
            self.kept
                .iter()
                .map(|(old, p)| (old.px1.0 + (p.0 - old.px0.0), old.px1.1 + (p.1 - old.px0.1))),
        );
        self.matcher.match_points_seeded(
            &self.rig,
            &mut self.refine_tracker,
            &self.cur0,
            &self.cur1,
            &self.points,
            &self.seeds,
            &mut self.matches,
        )?;
        self.retry.clear();
        self.retry
            .extend((0..self.matches.len()).filter(|&k| !self.matches[k].is_matched()));
        if !self.retry.is_empty() {
            self.seeds.clear();
            self.seeds
                .extend(self.retry.iter().map(|&k| self.points[k]));
            self.matcher.match_points(
                &self.rig,
                &mut self.stereo_tracker,
                &self.cur0,
                &self.cur1,
                &self.seeds,
                &mut self.retry_matches,
            )?;
            for (&k, m) in self.retry.iter().zip(&self.retry_matches) {
                self.matches[k] = *m;
            }
        }
        // RANSAC in the left camera (previous → current) and in the right one; unmatched
        // features enter as NaN (outliers) so the indices stay aligned.
        let nan = Vector2::new(f64::NAN, f64::NAN);
        let (cam0, cam1) = (&self.rig.cam0, &self.rig.cam1);
        for buf in &mut self.norm {
            buf.clear();
        }
        for ((old, px0), m) in self.kept.iter().zip(&self.matches) {
            let matched = m.is_matched();
            let pts = [
                normalized(cam0, old.px0).unwrap_or(nan),
                normalized(cam0, *px0).unwrap_or(nan),
                normalized(cam1, old.px1).unwrap_or(nan),
                normalized(cam1, (m.x, m.y)).unwrap_or(nan),
            ];
            for (buf, p) in self.norm.iter_mut().zip(pts) {
                buf.push(if matched { p } else { nan });
            }
        }
        // The right camera turns by R₁₀ R R₁₀ᵀ when the left one turns by R.
        let r10 = self.rig.t_c1_c0().rotation.to_rotation_matrix();
        let rotation1 = r10 * rotation * r10.inverse();
        let [prev0, cur0, prev1, cur1] = &self.norm;
        self.ransac0
            .classify(prev0, cur0, rotation, &mut self.inliers0)?;
        self.ransac1
            .classify(prev1, cur1, &rotation1, &mut self.inliers1)?;
        self.features.clear();
        for (k, ((old, px0), m)) in self.kept.iter().zip(&self.matches).enumerate() {
            if !m.is_matched() {
                self.stats.lost_stereo += 1;
            } else if !(self.inliers0[k] && self.inliers1[k]) {
                self.stats.lost_ransac += 1;
            } else {
                self.features.push(Feature {
                    px0: *px0,
                    px1: (m.x, m.y),
                    track_length: old.track_length.saturating_add(1),
                    ..*old
                });
            }
        }
        Ok(())
    }

    /// New FAST corners where the grid has room, matched into the right image.
    fn add_features(&mut self) -> Result<(), FrontEndError> {
        // A cell that holds `per_cell` features takes no new one: only the others are searched
        // for corners, so no stereo match is spent on a candidate that could not be kept, and
        // the per-frame limit goes to the cells with room.
        self.cell_counts.fill(0);
        for f in &self.features {
            if let Some(cell) = self.cell(f.px0) {
                self.cell_counts[cell] += 1;
            }
        }
        self.rooms.clear();
        for (cell, &n) in self.cell_counts.iter().enumerate() {
            let free = self.config.grid.per_cell.saturating_sub(n);
            self.cell_room[cell] = free.saturating_mul(CANDIDATES_PER_SLOT);
            if free > 0 {
                self.rooms.push(self.candidate_grid.cell_bounds(cell));
            }
        }
        let level0 = &self.cur0.pyramid().levels()[0];
        let corners = self
            .fast
            .detect_in(level0, &self.config.fast, &self.rooms)?;
        // The features, and the corners whose stereo match failed in the last few frames (a
        // still camera would otherwise retry the same corners every frame), keep candidates
        // away.
        self.points.clear();
        self.points.extend(self.features.iter().map(|f| f.px0));
        self.points.extend(self.failed.iter().map(|f| f.0));
        // Candidates: `CANDIDATES_PER_SLOT` per free place in a cell, best first, since many
        // fail the stereo match; then each cell takes the matched ones until full.
        let selected =
            self.candidate_grid
                .select_with_room(corners, &self.points, &self.cell_room)?;
        // A frame in which tracking collapsed (no feature, or fewer than a quarter of the
        // previous frame's, survived: the first frame, or the first after an outage or a
        // blank frame) refills at once.
        let per_frame = if self.features.len() * 4 < self.stats.before.max(1) {
            usize::MAX
        } else {
            self.config.max_new_per_frame
        };
        // Near `max_features`, no more candidates than `CANDIDATES_PER_SLOT` per feature still
        // to add (the cap itself is applied as they are added).
        let room = self.config.max_features.saturating_sub(self.features.len());
        let limit = per_frame.min(room.saturating_mul(CANDIDATES_PER_SLOT as usize));
        self.points.clear();
        self.points.extend(
            selected
                .iter()
                .take(limit)
                .map(|c| (f32::from(c.x), f32::from(c.y))),
        );
        self.stats.candidates = self.points.len();
        self.matcher.match_points(
            &self.rig,
            &mut self.stereo_tracker,
            &self.cur0,
            &self.cur1,
            &self.points,
            &mut self.matches,
        )?;
        // Failures are remembered for `FAILED_MEMORY` frames.
        self.failed.retain_mut(|f| {
            f.1 += 1;
            f.1 < FAILED_MEMORY
        });
        for (&p, m) in self.points.iter().zip(&self.matches) {
            if !m.is_matched() {
                self.failed.push((p, 0));
            }
            let Some(cell) = self.cell(p) else { continue };
            if m.is_matched()
                && self.cell_counts[cell] < self.config.grid.per_cell
                && self.features.len() < self.config.max_features
            {
                self.cell_counts[cell] += 1;
                self.features.push(Feature {
                    id: self.next_id,
                    px0: p,
                    px1: (m.x, m.y),
                    track_length: 1,
                });
                self.next_id += 1;
                self.stats.added += 1;
            }
        }
        Ok(())
    }

    /// Grid cell of a pixel inside the image.
    fn cell(&self, (x, y): (f32, f32)) -> Option<usize> {
        let (w, h) = self.rig.cam0.resolution();
        let inside = x >= 0.0 && y >= 0.0 && x < w as f32 && y < h as f32;
        inside.then(|| self.candidate_grid.cell_of(x as u32, y as u32))
    }

    /// The current features as normalised stereo observations.
    fn observations(&self, stamp: f64) -> FeatureFrame {
        FeatureFrame {
            stamp,
            observations: self
                .features
                .iter()
                .filter_map(|f| {
                    let a = normalized(&self.rig.cam0, f.px0)?;
                    let b = normalized(&self.rig.cam1, f.px1)?;
                    Some(StereoObservation {
                        id: f.id,
                        u0: a.x,
                        v0: a.y,
                        u1: b.x,
                        v1: b.y,
                    })
                })
                .collect(),
        }
    }
}

/// Undistorted normalised coordinates of a pixel, if the camera can undistort it.
fn normalized<C: CameraModel>(camera: &C, (x, y): (f32, f32)) -> Option<Vector2<f64>> {
    camera
        .pixel_to_normalized(&Vector2::new(f64::from(x), f64::from(y)))
        .ok()
}
