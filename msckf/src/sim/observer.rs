//! A streaming stereo observer: landmarks projected through two camera models with pixel noise,
//! occlusion by a [`Scene`], and feature ids with tracks — a front end's output without images,
//! one frame per call along any trajectory.
//!
//! Per frame (pose `T_world_cam0`, increasing timestamps):
//!
//! 1. candidates: the landmarks of the grid cells (2 m) whose bounding spheres meet the
//!    camera's viewing cone within `max_depth`, in index order;
//! 2. visible in both cameras: depth in `(min_depth, max_depth)` in cam0 and above `min_depth`
//!    in cam1, inside the cone of the image's undistorted extent, projected by each camera
//!    inside its image (`0 ≤ u ≤ w − 1`, `0 ≤ v ≤ h − 1`);
//! 3. for each (index order), Gaussian pixel noise `σ` on the four pixel coordinates;
//! 4. landmarks tracked in the previous frame first (in index order), then the others in a
//!    seeded random order; unless occluded (a surface of the scene between the landmark and
//!    either camera centre) or its noisy pixels cannot be undistorted (each camera's
//!    `pixel_to_normalized`), a landmark is reported until `max_features_per_frame` are; a
//!    landmark keeps its feature id while reported in consecutive frames, and gets a new one
//!    when it was not reported in the previous frame, when its track has reached
//!    `max_track_length` frames, or at random with `track_loss_probability` per frame;
//! 5. ids are `0, 1, 2, …` in order of first report; [`StereoObserver::landmark_of_feature`]
//!    maps them back.

use super::Gaussian;
use super::scene::{Scene, in_range};
use crate::camera::CameraModel;
use crate::error::{CameraError, SimulationError};
use crate::observation::{FeatureFrame, StereoObservation};
use nalgebra::{Isometry3, Matrix2, Matrix2x3, Point3, Unit, Vector2, Vector3};

/// Parameters of the [`StereoObserver`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct ObserverConfig {
    /// Pixel noise standard deviation, px (each coordinate, each camera).
    pub pixel_sigma: f64,
    /// Nearest depth at which a landmark is observed (both cameras), m.
    pub min_depth: f64,
    /// Largest cam0 depth at which a landmark is observed, m.
    pub max_depth: f64,
    /// Most features reported per frame (tracked ones first).
    pub max_features_per_frame: usize,
    /// Frames after which a track is cut and its landmark gets a new id.
    pub max_track_length: usize,
    /// Probability per frame that a track is lost early.
    pub track_loss_probability: f64,
    /// Random seed (noise, order of new features, track losses).
    pub seed: u64,
    /// Edge of the landmark grid's cells, m.
    pub cell_size: f64,
}

impl Default for ObserverConfig {
    /// 1 px noise, depths 0.2–25 m, 150 features per frame, tracks of at most 15 frames,
    /// 3 % track loss per frame, seed 1, 2 m cells (the batch simulator's values).
    fn default() -> Self {
        Self {
            pixel_sigma: 1.0,
            min_depth: 0.2,
            max_depth: 25.0,
            max_features_per_frame: 150,
            max_track_length: 15,
            track_loss_probability: 0.03,
            seed: 1,
            cell_size: 2.0,
        }
    }
}

/// Track state of one landmark.
#[derive(Debug, Clone, Copy)]
struct Track {
    id: u64,
    age: usize,
    tracked: bool,
}

/// Landmarks bucketed by a uniform 2-D grid (compressed rows).
#[derive(Debug, Clone)]
struct LandmarkGrid {
    x0: f64,
    y0: f64,
    cell: f64,
    nx: usize,
    ny: usize,
    /// Landmarks of cell `c`: `items[start[c]..start[c + 1]]`.
    start: Vec<u32>,
    items: Vec<u32>,
    /// Bounding sphere of each cell's landmarks (centre, radius); radius < 0 when empty.
    spheres: Vec<(Vector3<f64>, f64)>,
}

impl LandmarkGrid {
    fn new(points: &[Vector3<f64>], cell: f64) -> Self {
        let (mut lo, mut hi) = (
            Vector2::repeat(f64::INFINITY),
            Vector2::repeat(f64::NEG_INFINITY),
        );
        for p in points {
            lo = lo.inf(&p.xy());
            hi = hi.sup(&p.xy());
        }
        if points.is_empty() {
            lo = Vector2::zeros();
            hi = Vector2::zeros();
        }
        let mut cell = cell;
        let dims = |c: f64| {
            (
                ((hi.x - lo.x) / c).floor() as usize + 1,
                ((hi.y - lo.y) / c).floor() as usize + 1,
            )
        };
        while {
            let (a, b) = dims(cell);
            a.saturating_mul(b) > 1 << 22
        } {
            cell *= 2.0;
        }
        let (nx, ny) = dims(cell);
        let cell_of = |p: &Vector3<f64>| {
            let i = (((p.x - lo.x) / cell) as usize).min(nx - 1);
            let j = (((p.y - lo.y) / cell) as usize).min(ny - 1);
            j * nx + i
        };
        let mut start = vec![0u32; nx * ny + 1];
        for p in points {
            start[cell_of(p) + 1] += 1;
        }
        for c in 0..nx * ny {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut items = vec![0u32; points.len()];
        for (k, p) in points.iter().enumerate() {
            let c = cell_of(p);
            items[fill[c] as usize] = k as u32;
            fill[c] += 1;
        }
        let spheres = (0..nx * ny)
            .map(|c| {
                let members = &items[start[c] as usize..start[c + 1] as usize];
                if members.is_empty() {
                    return (Vector3::zeros(), -1.0);
                }
                let (mut a, mut b) = (
                    Vector3::repeat(f64::INFINITY),
                    Vector3::repeat(f64::NEG_INFINITY),
                );
                for &m in members {
                    a = a.inf(&points[m as usize]);
                    b = b.sup(&points[m as usize]);
                }
                (0.5 * (a + b), 0.5 * (b - a).norm())
            })
            .collect();
        Self {
            x0: lo.x,
            y0: lo.y,
            cell,
            nx,
            ny,
            start,
            items,
            spheres,
        }
    }
}

/// Largest `|x/z|` and `|y/z|` over a camera's image (its border every pixel and its inside
/// every 8 pixels, undistorted), with a small margin.
fn image_extent<C: CameraModel>(cam: &C) -> Result<(f64, f64), SimulationError> {
    let (w, h) = cam.resolution();
    let (mut bx, mut by, mut any) = (0.0f64, 0.0f64, false);
    let mut visit = |u: u32, v: u32| {
        if let Ok(x) = cam.pixel_to_normalized(&Vector2::new(f64::from(u), f64::from(v)))
            && x.x.is_finite()
            && x.y.is_finite()
        {
            bx = bx.max(x.x.abs());
            by = by.max(x.y.abs());
            any = true;
        }
    };
    for u in 0..w {
        visit(u, 0);
        visit(u, h - 1);
    }
    for v in 0..h {
        visit(0, v);
        visit(w - 1, v);
    }
    for v in (0..h).step_by(8) {
        for u in (0..w).step_by(8) {
            visit(u, v);
        }
    }
    if !any {
        return Err(SimulationError::InvalidParameter {
            name: "camera",
            value: f64::NAN,
            reason: "no pixel of the camera can be unprojected",
        });
    }
    Ok((bx * 1.01 + 1e-6, by * 1.01 + 1e-6))
}

/// The streaming stereo observer (see the module documentation).
#[derive(Debug, Clone)]
pub struct StereoObserver<C0, C1> {
    cam0: C0,
    cam1: C1,
    t_cam1_cam0: Isometry3<f64>,
    config: ObserverConfig,
    landmarks: Vec<Vector3<f64>>,
    grid: LandmarkGrid,
    extent0: (f64, f64),
    extent1: (f64, f64),
    tracks: Vec<Track>,
    seen: Vec<u32>,
    frame: u32,
    active: Vec<u32>,
    next_active: Vec<u32>,
    rng: Gaussian,
    next_id: u64,
    landmark_of_feature: Vec<usize>,
    last_time: Option<f64>,
    candidates: Vec<u32>,
    /// Sort key, landmark, noisy pixels `(u0, v0, u1, v1)`.
    visible: Vec<(f64, u32, [f64; 4])>,
}

impl<C0: CameraModel, C1: CameraModel> StereoObserver<C0, C1> {
    /// An observer of `landmarks` (world frame, m) through two cameras; `t_cam1_cam0` maps cam0
    /// points into cam1.
    ///
    /// # Errors
    /// [`SimulationError::NonFinite`] for a non-finite landmark or transform,
    /// [`SimulationError::DegenerateGeometry`] for a landmark beyond ±1e7 m,
    /// [`SimulationError::InvalidParameter`] for unusable configuration values (negative noise,
    /// `min_depth` not in `(0, max_depth)`, a probability outside `[0, 1]`, a non-positive cell
    /// size) or a camera that cannot unproject any pixel, or more than 2³² − 1 landmarks.
    pub fn new(
        cam0: C0,
        cam1: C1,
        t_cam1_cam0: Isometry3<f64>,
        landmarks: Vec<Vector3<f64>>,
        config: ObserverConfig,
    ) -> Result<Self, SimulationError> {
        let rng = Gaussian::new(config.seed);
        Self::with_rng(cam0, cam1, t_cam1_cam0, landmarks, config, rng)
    }

    /// As [`StereoObserver::new`], drawing from `rng` instead of a generator seeded with
    /// `config.seed`.
    pub(crate) fn with_rng(
        cam0: C0,
        cam1: C1,
        t_cam1_cam0: Isometry3<f64>,
        landmarks: Vec<Vector3<f64>>,
        config: ObserverConfig,
        rng: Gaussian,
    ) -> Result<Self, SimulationError> {
        let t = &t_cam1_cam0;
        if !(t.translation.vector.iter().all(|v| v.is_finite())
            && t.rotation.coords.iter().all(|v| v.is_finite()))
        {
            return Err(SimulationError::NonFinite {
                what: "t_cam1_cam0",
            });
        }
        for p in &landmarks {
            in_range(p.as_slice(), "landmark")?;
        }
        let c = &config;
        let bad = |name, value, reason| {
            Err(SimulationError::InvalidParameter {
                name,
                value,
                reason,
            })
        };
        if !(c.pixel_sigma >= 0.0 && c.pixel_sigma.is_finite()) {
            return bad(
                "pixel_sigma",
                c.pixel_sigma,
                "must be finite and non-negative",
            );
        }
        if !(c.max_depth.is_finite() && c.min_depth > 0.0 && c.min_depth < c.max_depth) {
            return bad(
                "min_depth",
                c.min_depth,
                "need 0 < min_depth < max_depth < ∞",
            );
        }
        if !(0.0..=1.0).contains(&c.track_loss_probability) {
            return bad(
                "track_loss_probability",
                c.track_loss_probability,
                "must be in [0, 1]",
            );
        }
        if !(c.cell_size > 0.0 && c.cell_size.is_finite()) {
            return bad("cell_size", c.cell_size, "must be finite and positive");
        }
        if landmarks.len() >= u32::MAX as usize {
            return bad(
                "landmarks",
                landmarks.len() as f64,
                "at most 2^32 - 2 landmarks",
            );
        }
        let extent0 = image_extent(&cam0)?;
        let extent1 = image_extent(&cam1)?;
        let grid = LandmarkGrid::new(&landmarks, config.cell_size);
        let n = landmarks.len();
        Ok(Self {
            cam0,
            cam1,
            t_cam1_cam0,
            config,
            grid,
            extent0,
            extent1,
            tracks: (0..n)
                .map(|_| Track {
                    id: 0,
                    age: 0,
                    tracked: false,
                })
                .collect(),
            seen: vec![0; n],
            frame: 0,
            active: Vec::new(),
            next_active: Vec::new(),
            rng,
            next_id: 0,
            landmark_of_feature: Vec::new(),
            last_time: None,
            candidates: Vec::new(),
            visible: Vec::new(),
            landmarks,
        })
    }

    /// The landmarks, world frame, m.
    pub fn landmarks(&self) -> &[Vector3<f64>] {
        &self.landmarks
    }

    /// The configuration.
    pub fn config(&self) -> &ObserverConfig {
        &self.config
    }

    /// Index in [`StereoObserver::landmarks`] of the landmark a feature id was given to.
    pub fn landmark_of_feature(&self, id: u64) -> Option<usize> {
        usize::try_from(id)
            .ok()
            .and_then(|i| self.landmark_of_feature.get(i))
            .copied()
    }

    /// The landmark of every feature id so far (`[id]`).
    pub fn feature_landmarks(&self) -> &[usize] {
        &self.landmark_of_feature
    }

    /// The landmark of every feature id, consuming the observer.
    pub fn into_feature_landmarks(self) -> Vec<usize> {
        self.landmark_of_feature
    }

    /// Observes one frame from the pose `t_world_cam0` (maps cam0 points to the world) at
    /// `stamp`, with landmarks hidden behind the surfaces of `occluders` when given.
    /// Allocates the returned frame's observations, and otherwise only while the number of
    /// visible landmarks or of feature ids exceeds every earlier frame's.
    ///
    /// # Errors
    /// [`SimulationError::Timestamp`] for a time that is not finite or not after the previous frame,
    /// [`SimulationError::NonFinite`] for a non-finite pose. The state is unchanged on error.
    pub fn observe(
        &mut self,
        t_world_cam0: &Isometry3<f64>,
        stamp: f64,
        occluders: Option<&Scene>,
    ) -> Result<FeatureFrame, SimulationError> {
        let previous = self.last_time.unwrap_or(f64::NEG_INFINITY);
        if !(stamp.is_finite() && stamp > previous) {
            return Err(SimulationError::Timestamp {
                got: stamp,
                previous,
            });
        }
        let t = t_world_cam0;
        if !(t.translation.vector.iter().all(|v| v.is_finite())
            && t.rotation.coords.iter().all(|v| v.is_finite()))
        {
            return Err(SimulationError::NonFinite {
                what: "camera pose",
            });
        }
        self.last_time = Some(stamp);
        let cfg = self.config;
        let t_c0_w = t_world_cam0.inverse();
        let centre0 = t_world_cam0.translation.vector;
        let centre1 = (t_world_cam0 * self.t_cam1_cam0.inverse())
            .translation
            .vector;
        self.gather(t_world_cam0);

        // Visible in both images, with noise, in index order.
        self.visible.clear();
        let (e0, e1) = (self.extent0, self.extent1);
        for &i in &self.candidates {
            let p0 = t_c0_w * Point3::from(self.landmarks[i as usize]);
            if !(p0.z > cfg.min_depth && p0.z < cfg.max_depth)
                || p0.x.abs() > e0.0 * p0.z
                || p0.y.abs() > e0.1 * p0.z
            {
                continue;
            }
            let p1 = self.t_cam1_cam0 * p0;
            if p1.z.is_nan()
                || p1.z <= cfg.min_depth
                || p1.x.abs() > e1.0 * p1.z
                || p1.y.abs() > e1.1 * p1.z
            {
                continue;
            }
            let (Ok(px0), Ok(px1)) = (self.cam0.project(&p0.coords), self.cam1.project(&p1.coords))
            else {
                continue;
            };
            if !self.cam0.contains(&px0) || !self.cam1.contains(&px1) {
                continue;
            }
            let rng = &mut self.rng;
            let n0 = px0 + Vector2::new(rng.normal(), rng.normal()) * cfg.pixel_sigma;
            let n1 = px1 + Vector2::new(rng.normal(), rng.normal()) * cfg.pixel_sigma;
            self.visible.push((0.0, i, [n0.x, n0.y, n1.x, n1.y]));
        }
        // Tracked features first, then new ones in a seeded random order.
        for item in self.visible.iter_mut() {
            item.0 = if self.tracks[item.1 as usize].tracked {
                0.0
            } else {
                self.rng.uniform()
            };
        }
        self.visible.sort_by(|a, b| a.0.total_cmp(&b.0));
        self.frame = self.frame.wrapping_add(1);
        if self.frame == 0 {
            self.seen.fill(0);
            self.frame = 1;
        }
        let mut obs = Vec::with_capacity(cfg.max_features_per_frame.min(self.visible.len()));
        self.next_active.clear();
        for (_, i, o) in &self.visible {
            if obs.len() >= cfg.max_features_per_frame {
                break;
            }
            let lm = &self.landmarks[*i as usize];
            if let Some(scene) = occluders
                && !(scene.is_visible(&centre0, lm) && scene.is_visible(&centre1, lm))
            {
                continue;
            }
            // Undistortion only for what is reported (it draws nothing from the generator).
            let (Ok(x0), Ok(x1)) = (
                self.cam0.pixel_to_normalized(&Vector2::new(o[0], o[1])),
                self.cam1.pixel_to_normalized(&Vector2::new(o[2], o[3])),
            ) else {
                continue;
            };
            let tr = &mut self.tracks[*i as usize];
            let lost = tr.tracked
                && (tr.age >= cfg.max_track_length
                    || self.rng.uniform() < cfg.track_loss_probability);
            if !tr.tracked || lost {
                tr.id = self.next_id;
                self.next_id += 1;
                self.landmark_of_feature.push(*i as usize);
                tr.age = 0;
            }
            tr.tracked = true;
            tr.age += 1;
            self.seen[*i as usize] = self.frame;
            self.next_active.push(*i);
            obs.push(StereoObservation {
                id: tr.id,
                u0: x0.x,
                v0: x0.y,
                u1: x1.x,
                v1: x1.y,
            });
        }
        for &i in &self.active {
            if self.seen[i as usize] != self.frame {
                self.tracks[i as usize].tracked = false;
            }
        }
        std::mem::swap(&mut self.active, &mut self.next_active);
        Ok(FeatureFrame {
            stamp,
            observations: obs,
        })
    }

    /// The landmarks of the grid cells that may be in view, sorted by index, into
    /// `self.candidates`.
    fn gather(&mut self, t_world_cam0: &Isometry3<f64>) {
        self.candidates.clear();
        let g = &self.grid;
        if self.landmarks.is_empty() {
            return;
        }
        let c = t_world_cam0.translation.vector;
        let axis = t_world_cam0.rotation * Vector3::z();
        let baseline = self.t_cam1_cam0.translation.vector.norm();
        let (ex, ey) = self.extent0;
        let (fx, fy) = self.extent1;
        // The viewing cone of cam0 (the cam1 cone is covered by widening each sphere by the
        // baseline; both cameras look the same way up to their small relative rotation).
        let tan = ex.max(fx).hypot(ey.max(fy));
        let half = tan.atan() + self.t_cam1_cam0.rotation.angle();
        let reach = self.config.max_depth * (1.0 + tan * tan).sqrt() + baseline;
        let (cos_h, sin_h) = (
            half.min(std::f64::consts::PI).cos(),
            half.min(std::f64::consts::PI).sin(),
        );
        let cell = g.cell;
        let range = |v: f64, v0: f64, n: usize| {
            let a = ((v - reach - v0) / cell).floor().max(0.0);
            let b = ((v + reach - v0) / cell).floor();
            if b < 0.0 || a > (n - 1) as f64 {
                None
            } else {
                Some((a as usize, (b as usize).min(n - 1)))
            }
        };
        let (Some((i0, i1)), Some((j0, j1))) = (range(c.x, g.x0, g.nx), range(c.y, g.y0, g.ny))
        else {
            return;
        };
        for j in j0..=j1 {
            for i in i0..=i1 {
                let k = j * g.nx + i;
                let (centre, radius) = g.spheres[k];
                if radius < 0.0 {
                    continue;
                }
                let r = radius + baseline;
                let v = centre - c;
                let dist = v.norm();
                if dist - r > reach {
                    continue;
                }
                if dist > r {
                    // Angle between the axis and the sphere's centre against the cone's half
                    // angle plus the sphere's angular radius.
                    let cos_a = axis.dot(&v) / dist;
                    let sin_r = r / dist;
                    let cos_r = (1.0 - sin_r * sin_r).sqrt();
                    // cos(half + asin(r/dist))
                    let cos_lim = cos_h * cos_r - sin_h * sin_r;
                    if half + sin_r.asin() < std::f64::consts::PI && cos_a < cos_lim {
                        continue;
                    }
                }
                let members = &g.items[g.start[k] as usize..g.start[k + 1] as usize];
                self.candidates.extend_from_slice(members);
            }
        }
        self.candidates.sort_unstable();
    }
}

/// A borrowed camera as a [`CameraModel`] (so the batch simulator can lend its cameras).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Borrowed<'a, C>(pub(crate) &'a C);

impl<C: CameraModel> CameraModel for Borrowed<'_, C> {
    fn resolution(&self) -> (u32, u32) {
        self.0.resolution()
    }
    fn normalized_to_pixel(&self, xn: &Vector2<f64>) -> Vector2<f64> {
        self.0.normalized_to_pixel(xn)
    }
    fn normalized_to_pixel_with_jacobian(&self, xn: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        self.0.normalized_to_pixel_with_jacobian(xn)
    }
    fn pixel_to_normalized(&self, px: &Vector2<f64>) -> Result<Vector2<f64>, CameraError> {
        self.0.pixel_to_normalized(px)
    }
    fn pixel_to_normalized_with_jacobian(
        &self,
        px: &Vector2<f64>,
    ) -> Result<(Vector2<f64>, Matrix2<f64>), CameraError> {
        self.0.pixel_to_normalized_with_jacobian(px)
    }
    fn project(&self, p_c: &Vector3<f64>) -> Result<Vector2<f64>, CameraError> {
        self.0.project(p_c)
    }
    fn project_with_jacobian(
        &self,
        p_c: &Vector3<f64>,
    ) -> Result<(Vector2<f64>, Matrix2x3<f64>), CameraError> {
        self.0.project_with_jacobian(p_c)
    }
    fn unproject(&self, px: &Vector2<f64>) -> Result<Unit<Vector3<f64>>, CameraError> {
        self.0.unproject(px)
    }
    fn contains(&self, px: &Vector2<f64>) -> bool {
        self.0.contains(px)
    }
}
