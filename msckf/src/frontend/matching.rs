//! Stereo matching left → right: KLT seeded where the point would appear if it were infinitely
//! far, then a check against the calibrated epipolar geometry and a depth range.
//!
//! For a cam0 pixel `p0` the seed is `π1(R π0⁻¹(p0))` ([`StereoRig::predict_at_infinity`]); the
//! KLT tracker moves it along the (unknown) disparity. A match is kept when the epipolar
//! distance of the undistorted pair, `|x1ᵀ E x0| / ‖(E x0)₁,₂‖ · f1` (pixels of cam1), is at most
//! [`StereoConfig::max_epipolar_px`] and the triangulated depth is within
//! [`StereoConfig::min_depth`]–[`StereoConfig::max_depth`].

use crate::camera::{CameraModel, StereoRig};
use crate::error::ImageError;
use crate::frontend::klt::{FlowPyramid, KltTracker, Prediction, Track, TrackStatus};
use nalgebra::Vector2;

/// Parameters of the stereo check.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct StereoConfig {
    /// Largest epipolar distance of a match, pixels of cam1.
    pub max_epipolar_px: f64,
    /// Nearest accepted depth along cam0's optical axis, metres.
    pub min_depth: f64,
    /// Farthest accepted depth, metres (points farther than this carry no translation
    /// information for the filter, and disparities below a pixel are mostly noise).
    pub max_depth: f64,
}

impl Default for StereoConfig {
    /// 1 px epipolar distance, depths 0.2–100 m.
    fn default() -> Self {
        Self {
            max_epipolar_px: 1.0,
            min_depth: 0.2,
            max_depth: 100.0,
        }
    }
}

/// Outcome of matching one point.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum MatchStatus {
    /// A valid match.
    Matched,
    /// The cam0 point could not be undistorted or has no projection in cam1.
    NoSeed,
    /// The KLT track into cam1 failed.
    Track(TrackStatus),
    /// The match is farther from its epipolar line than allowed (distance in cam1 pixels).
    Epipolar(f64),
    /// The triangulated depth is outside the accepted range, or the rays do not meet (NaN).
    Depth(f64),
}

/// A stereo match: the cam1 pixel, the epipolar distance and the depth of the point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoMatch {
    /// Column in cam1, pixels.
    pub x: f32,
    /// Row in cam1, pixels.
    pub y: f32,
    /// Epipolar distance, cam1 pixels (NaN when not computed).
    pub epipolar_px: f64,
    /// Depth along cam0's optical axis, metres (NaN when not computed).
    pub depth: f64,
    /// Whether and why not the point was matched.
    pub status: MatchStatus,
}

impl StereoMatch {
    /// Whether the status is [`MatchStatus::Matched`].
    pub fn is_matched(&self) -> bool {
        self.status == MatchStatus::Matched
    }
}

/// Matches cam0 points into cam1; buffers are reused between calls.
#[derive(Debug, Clone)]
pub struct StereoMatcher {
    config: StereoConfig,
    seeds: Vec<Prediction>,
    tracks: Vec<Track>,
}

impl StereoMatcher {
    /// A matcher with `config`.
    ///
    /// # Errors
    /// [`ImageError::InvalidStereoConfig`] for a non-positive or NaN threshold or an empty or
    /// negative depth range.
    pub fn new(config: StereoConfig) -> Result<Self, ImageError> {
        let bad = |reason| Err(ImageError::InvalidStereoConfig { reason });
        if config.max_epipolar_px.is_nan() || config.max_epipolar_px <= 0.0 {
            return bad("the epipolar threshold must be positive");
        }
        if !(config.min_depth > 0.0 && config.max_depth > config.min_depth) {
            return bad("the depth range must be positive and non-empty");
        }
        Ok(Self {
            config,
            seeds: Vec::new(),
            tracks: Vec::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &StereoConfig {
        &self.config
    }

    /// Matches `points` (cam0 pixels) from the cam0 pyramid into the cam1 pyramid with
    /// `tracker`, each seeded at infinite depth; one [`StereoMatch`] per point in `out`
    /// (cleared first).
    ///
    /// # Errors
    /// As [`KltTracker::track`] (pyramids of different sizes or too few levels).
    pub fn match_points<C0: CameraModel, C1: CameraModel>(
        &mut self,
        rig: &StereoRig<C0, C1>,
        tracker: &mut KltTracker,
        cam0: &FlowPyramid,
        cam1: &FlowPyramid,
        points: &[(f32, f32)],
        out: &mut Vec<StereoMatch>,
    ) -> Result<(), ImageError> {
        self.seeds.clear();
        self.seeds.extend(points.iter().map(|&(x, y)| {
            let px = Vector2::new(f64::from(x), f64::from(y));
            match rig.predict_at_infinity(&px) {
                Ok(s) if s.x.is_finite() && s.y.is_finite() => {
                    Prediction::at(s.x as f32, s.y as f32)
                }
                _ => Prediction::at(f32::NAN, f32::NAN),
            }
        }));
        self.track_and_check(rig, tracker, cam0, cam1, points, out)
    }

    /// As [`StereoMatcher::match_points`] with the cam1 seeds given (for instance a tracked
    /// feature's previous right-image position moved by its left-image motion), so a
    /// shallow pyramid suffices. A non-finite seed gives [`MatchStatus::NoSeed`].
    ///
    /// # Errors
    /// As [`KltTracker::track`], and [`ImageError::LengthMismatch`] when `seeds` is not as
    /// long as `points`.
    #[allow(clippy::too_many_arguments)]
    pub fn match_points_seeded<C0: CameraModel, C1: CameraModel>(
        &mut self,
        rig: &StereoRig<C0, C1>,
        tracker: &mut KltTracker,
        cam0: &FlowPyramid,
        cam1: &FlowPyramid,
        points: &[(f32, f32)],
        seeds: &[(f32, f32)],
        out: &mut Vec<StereoMatch>,
    ) -> Result<(), ImageError> {
        if seeds.len() != points.len() {
            return Err(ImageError::LengthMismatch {
                expected: points.len(),
                got: seeds.len(),
            });
        }
        self.seeds.clear();
        self.seeds.extend(seeds.iter().map(|&(x, y)| {
            if x.is_finite() && y.is_finite() {
                Prediction::at(x, y)
            } else {
                Prediction::at(f32::NAN, f32::NAN)
            }
        }));
        self.track_and_check(rig, tracker, cam0, cam1, points, out)
    }

    /// Tracks from `self.seeds` and checks each match.
    fn track_and_check<C0: CameraModel, C1: CameraModel>(
        &mut self,
        rig: &StereoRig<C0, C1>,
        tracker: &mut KltTracker,
        cam0: &FlowPyramid,
        cam1: &FlowPyramid,
        points: &[(f32, f32)],
        out: &mut Vec<StereoMatch>,
    ) -> Result<(), ImageError> {
        tracker.track(cam0, cam1, points, Some(&self.seeds), &mut self.tracks)?;
        let f1 = focal(&rig.cam1);
        out.clear();
        for ((&(x0, y0), seed), t) in points.iter().zip(&self.seeds).zip(&self.tracks) {
            let mut m = StereoMatch {
                x: t.x,
                y: t.y,
                epipolar_px: f64::NAN,
                depth: f64::NAN,
                status: MatchStatus::Matched,
            };
            if seed.x.is_nan() {
                m.status = MatchStatus::NoSeed;
            } else if !t.is_tracked() {
                m.status = MatchStatus::Track(t.status);
            } else {
                m.status = self.check(rig, f1, (x0, y0), t, &mut m);
            }
            out.push(m);
        }
        Ok(())
    }

    /// Epipolar and depth checks of a tracked match; fills its distance and depth.
    fn check<C0: CameraModel, C1: CameraModel>(
        &self,
        rig: &StereoRig<C0, C1>,
        f1: f64,
        (x0, y0): (f32, f32),
        t: &Track,
        m: &mut StereoMatch,
    ) -> MatchStatus {
        let px0 = Vector2::new(f64::from(x0), f64::from(y0));
        let px1 = Vector2::new(f64::from(t.x), f64::from(t.y));
        let (Ok(xn0), Ok(xn1)) = (
            rig.cam0.pixel_to_normalized(&px0),
            rig.cam1.pixel_to_normalized(&px1),
        ) else {
            return MatchStatus::NoSeed;
        };
        m.epipolar_px = rig.epipolar_distance(&xn0, &xn1) * f1;
        if m.epipolar_px.is_nan() || m.epipolar_px > self.config.max_epipolar_px {
            return MatchStatus::Epipolar(m.epipolar_px);
        }
        m.depth = rig.triangulate(&xn0, &xn1).map_or(f64::NAN, |p| p.z);
        if !(m.depth >= self.config.min_depth && m.depth <= self.config.max_depth) {
            return MatchStatus::Depth(m.depth);
        }
        MatchStatus::Matched
    }
}

/// Mean focal length of a camera, pixels per normalised unit, from its projection Jacobian at
/// the optical axis.
pub(crate) fn focal<C: CameraModel>(camera: &C) -> f64 {
    let (_, j) = camera.normalized_to_pixel_with_jacobian(&Vector2::zeros());
    0.5 * (j[(0, 0)].abs() + j[(1, 1)].abs())
}
