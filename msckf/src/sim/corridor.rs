//! A car park built around a 2-D course: an aisle along the path with bays of parked boxes on
//! both sides, pillars between bays, painted bay lines and walls behind the bays, every element
//! kept a clearance away from every point of the path.
//!
//! Rules (all distances in the plan, metres):
//!
//! 1. The path is a polyline; stations are taken every `bay_width` of arclength, with the
//!    tangent from the path 1 m either side and the left normal `n`.
//! 2. Walls follow the path at `± wall_distance · n`, sampled every 0.5 m (and more finely where
//!    the normal turns quickly); each 0.5 m piece is kept only if its distance to every segment
//!    of the path is at least `max(wall_clearance, wall_distance − 0.1 m)` — so a wall stands
//!    only where its own stretch of path is the nearest (not in the aisle or bays of another
//!    stretch, not on the inside of a turn tighter than `wall_distance`); kept collinear pieces
//!    are merged, and the texture runs on along the wall.
//! 3. Optional end walls across the path `end_wall_distance` beyond each end (when that end is
//!    open), pieces filtered the same way.
//! 4. On each side, a pillar every `pillar_every` stations at `aisle_half_width` (its aisle
//!    face), parked boxes in the other bays with probability `bay_occupancy` (nose
//!    `bay_setback` behind the aisle edge, random size, small yaw and lateral jitter), and a
//!    painted line at every station; each is kept only if its footprint stays `obstacle_clearance`
//!    away from every segment of the path, 0.1 m away from every box, pillar and wall placed
//!    before it, and (lines) does not cross them.
//!
//! So a path that turns tightly, loops back or crosses itself keeps a free aisle: whatever
//! another part of the path would place across it is dropped.

use super::Gaussian;
use super::scene::{Scene, in_range};
use crate::error::SimulationError;
use nalgebra::Vector2;

/// Parameters of [`Scene::around_path`] (defaults: a car park with perpendicular bays).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct CorridorConfig {
    /// Floor height, m.
    pub floor_z: f64,
    /// Ceiling height, m (`None`: open sky, drawn as the fog level).
    pub ceiling_z: Option<f64>,
    /// Height of the walls above the floor, m.
    pub wall_height: f64,
    /// Lateral distance of the walls from the path, m.
    pub wall_distance: f64,
    /// No wall comes closer than this to any point of the path, m.
    pub wall_clearance: f64,
    /// No pillar, box or marking comes closer than this to any point of the path, m.
    pub obstacle_clearance: f64,
    /// Lateral distance from the path to the aisle edge (the front of the bays), m.
    pub aisle_half_width: f64,
    /// Width of a bay along the aisle (the station spacing), m.
    pub bay_width: f64,
    /// Depth of a bay across the aisle (the length of the bay lines), m.
    pub bay_depth: f64,
    /// Distance from the aisle edge to a parked box's nose, m.
    pub bay_setback: f64,
    /// Probability that a bay holds a box.
    pub bay_occupancy: f64,
    /// Nominal box size (length across the aisle, width along it, height), m; each box varies
    /// by up to ±10 %.
    pub box_size: (f64, f64, f64),
    /// A pillar every this many stations (0: no pillars).
    pub pillar_every: usize,
    /// Pillar footprint (along the aisle, across it), m; pillars reach the ceiling (or the wall
    /// height without one).
    pub pillar_size: (f64, f64),
    /// Painted bay lines.
    pub markings: bool,
    /// Walls across the path beyond its ends.
    pub end_walls: bool,
    /// Distance of the end walls beyond the path's ends, m.
    pub end_wall_distance: f64,
}

impl Default for CorridorConfig {
    /// Floor 0, ceiling and walls 2.8 m, walls 7.8 m from the path (never closer than 1.6 m),
    /// obstacles never closer than 1.3 m, aisle half width 2.2 m, bays 2.5 × 5 m with boxes
    /// of about 4.4 × 1.8 × 1.5 m in 65 % of them 0.3 m behind the aisle edge, 0.5 × 0.5 m
    /// pillars every third station, bay lines, end walls 3 m beyond the ends.
    fn default() -> Self {
        Self {
            floor_z: 0.0,
            ceiling_z: Some(2.8),
            wall_height: 2.8,
            wall_distance: 7.8,
            wall_clearance: 1.6,
            obstacle_clearance: 1.3,
            aisle_half_width: 2.2,
            bay_width: 2.5,
            bay_depth: 5.0,
            bay_setback: 0.3,
            bay_occupancy: 0.65,
            box_size: (4.4, 1.8, 1.5),
            pillar_every: 3,
            pillar_size: (0.5, 0.5),
            markings: true,
            end_walls: true,
            end_wall_distance: 3.0,
        }
    }
}

/// Segments of the path in a uniform grid, for distance queries.
struct PathIndex {
    segs: Vec<(Vector2<f64>, Vector2<f64>)>,
    x0: f64,
    y0: f64,
    cell: f64,
    nx: usize,
    ny: usize,
    cells: Vec<Vec<u32>>,
}

/// Distance from `p` to the segment `a–b`.
pub(crate) fn point_segment(p: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    let h = if l2 > 0.0 {
        ((p - a).dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * h)).norm()
}

fn cross(a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Distance between the segments `a–b` and `c–d` (0 when they cross).
pub(crate) fn segment_segment(
    a: &Vector2<f64>,
    b: &Vector2<f64>,
    c: &Vector2<f64>,
    d: &Vector2<f64>,
) -> f64 {
    let (r, s) = (b - a, d - c);
    let den = cross(&r, &s);
    if den != 0.0 {
        let t = cross(&(c - a), &s) / den;
        let u = cross(&(c - a), &r) / den;
        if (0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u) {
            return 0.0;
        }
    }
    point_segment(a, c, d)
        .min(point_segment(b, c, d))
        .min(point_segment(c, a, b))
        .min(point_segment(d, a, b))
}

/// Whether `p` is inside the convex polygon `poly` (counter-clockwise).
fn inside_convex(p: &Vector2<f64>, poly: &[Vector2<f64>]) -> bool {
    (0..poly.len()).all(|i| cross(&(poly[(i + 1) % poly.len()] - poly[i]), &(p - poly[i])) >= 0.0)
}

/// Distance between two convex polygons (0 when they overlap).
fn polygon_distance(a: &[Vector2<f64>], b: &[Vector2<f64>]) -> f64 {
    if a.iter().any(|p| inside_convex(p, b)) || b.iter().any(|p| inside_convex(p, a)) {
        return 0.0;
    }
    let mut d = f64::INFINITY;
    for i in 0..a.len() {
        for j in 0..b.len() {
            d = d.min(segment_segment(
                &a[i],
                &a[(i + 1) % a.len()],
                &b[j],
                &b[(j + 1) % b.len()],
            ));
        }
    }
    d
}

impl PathIndex {
    fn new(path: &[Vector2<f64>]) -> Self {
        let segs: Vec<_> = path.windows(2).map(|w| (w[0], w[1])).collect();
        let (mut lo, mut hi) = (path[0], path[0]);
        for p in path {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let mut cell = 2.0;
        while ((hi.x - lo.x) / cell + 1.0) * ((hi.y - lo.y) / cell + 1.0) > 1e6 {
            cell *= 2.0;
        }
        let nx = ((hi.x - lo.x) / cell).floor() as usize + 1;
        let ny = ((hi.y - lo.y) / cell).floor() as usize + 1;
        let mut index = Self {
            segs,
            x0: lo.x,
            y0: lo.y,
            cell,
            nx,
            ny,
            cells: vec![Vec::new(); nx * ny],
        };
        for k in 0..index.segs.len() {
            let (a, b) = index.segs[k];
            let (i0, i1, j0, j1) = index.range(&a.inf(&b), &a.sup(&b));
            for j in j0..=j1 {
                for i in i0..=i1 {
                    index.cells[j * nx + i].push(k as u32);
                }
            }
        }
        index
    }

    fn range(&self, lo: &Vector2<f64>, hi: &Vector2<f64>) -> (usize, usize, usize, usize) {
        let f = |v: f64, v0: f64, n: usize| {
            ((v - v0) / self.cell).floor().clamp(0.0, (n - 1) as f64) as usize
        };
        (
            f(lo.x, self.x0, self.nx),
            f(hi.x, self.x0, self.nx),
            f(lo.y, self.y0, self.ny),
            f(hi.y, self.y0, self.ny),
        )
    }

    /// Whether the convex polygon (or segment, two points) stays at least `clearance` from the
    /// path.
    fn clear_of(&self, poly: &[Vector2<f64>], clearance: f64) -> bool {
        let (mut lo, mut hi) = (poly[0], poly[0]);
        for p in poly {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let m = Vector2::repeat(clearance);
        let (lo, hi) = (lo - m, hi + m);
        // Cells beyond the path's box hold nothing; clamp only if the box overlaps it.
        let grid_hi = Vector2::new(
            self.x0 + self.nx as f64 * self.cell,
            self.y0 + self.ny as f64 * self.cell,
        );
        if hi.x < self.x0 || hi.y < self.y0 || lo.x > grid_hi.x || lo.y > grid_hi.y {
            return true;
        }
        let (i0, i1, j0, j1) = self.range(&lo, &hi);
        for j in j0..=j1 {
            for i in i0..=i1 {
                for &k in &self.cells[j * self.nx + i] {
                    let (a, b) = self.segs[k as usize];
                    if poly.len() > 2 && (inside_convex(&a, poly) || inside_convex(&b, poly)) {
                        return false;
                    }
                    for e in 0..poly.len() {
                        let (p, q) = (poly[e], poly[(e + 1) % poly.len()]);
                        if segment_segment(&p, &q, &a, &b) < clearance {
                            return false;
                        }
                        if poly.len() == 2 {
                            break;
                        }
                    }
                }
            }
        }
        true
    }
}

/// A path resampled by arclength.
struct Arclength<'a> {
    path: &'a [Vector2<f64>],
    cumulative: Vec<f64>,
}

impl<'a> Arclength<'a> {
    fn new(path: &'a [Vector2<f64>]) -> Self {
        let mut cumulative = vec![0.0];
        for w in path.windows(2) {
            let l = cumulative.last().copied().unwrap_or(0.0) + (w[1] - w[0]).norm();
            cumulative.push(l);
        }
        Self { path, cumulative }
    }

    fn length(&self) -> f64 {
        self.cumulative.last().copied().unwrap_or(0.0)
    }

    fn at(&self, s: f64) -> Vector2<f64> {
        let s = s.clamp(0.0, self.length());
        let k = self
            .cumulative
            .partition_point(|&c| c <= s)
            .clamp(1, self.path.len() - 1);
        let (c0, c1) = (self.cumulative[k - 1], self.cumulative[k]);
        let f = if c1 > c0 { (s - c0) / (c1 - c0) } else { 0.0 };
        self.path[k - 1] + (self.path[k] - self.path[k - 1]) * f
    }

    /// Unit tangent from the points 1 m either side (clamped at the ends).
    fn tangent(&self, s: f64) -> Vector2<f64> {
        for h in [1.0, 0.3, 0.05] {
            let d = self.at(s + h) - self.at(s - h);
            if d.norm() > 1e-6 {
                return d.normalize();
            }
        }
        let d = self.path[self.path.len() - 1] - self.path[0];
        if d.norm() > 0.0 {
            d.normalize()
        } else {
            Vector2::x()
        }
    }
}

fn rotated_rect(c: Vector2<f64>, half: Vector2<f64>, yaw: f64) -> [Vector2<f64>; 4] {
    let (co, si) = (yaw.cos(), yaw.sin());
    let ex = Vector2::new(co, si) * half.x;
    let ey = Vector2::new(-si, co) * half.y;
    [c - ex - ey, c + ex - ey, c + ex + ey, c - ex + ey]
}

fn left(t: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-t.y, t.x)
}

impl CorridorConfig {
    fn validate(&self) -> Result<(), SimulationError> {
        let bad = |name, value, reason| {
            Err(SimulationError::InvalidParameter {
                name,
                value,
                reason,
            })
        };
        for (name, v) in [
            ("wall_height", self.wall_height),
            ("wall_distance", self.wall_distance),
            ("bay_width", self.bay_width),
            ("pillar_size", self.pillar_size.0.min(self.pillar_size.1)),
            (
                "box_size",
                self.box_size.0.min(self.box_size.1).min(self.box_size.2),
            ),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return bad(name, v, "must be finite and positive");
            }
        }
        for (name, v) in [
            ("floor_z", self.floor_z),
            ("wall_clearance", self.wall_clearance),
            ("obstacle_clearance", self.obstacle_clearance),
            ("aisle_half_width", self.aisle_half_width),
            ("bay_depth", self.bay_depth),
            ("bay_setback", self.bay_setback),
            ("end_wall_distance", self.end_wall_distance),
        ] {
            if !v.is_finite() || (name != "floor_z" && v < 0.0) {
                return bad(name, v, "must be finite and non-negative");
            }
        }
        if !(0.0..=1.0).contains(&self.bay_occupancy) {
            return bad("bay_occupancy", self.bay_occupancy, "must be in [0, 1]");
        }
        if let Some(c) = self.ceiling_z
            && !(c.is_finite() && c > self.floor_z)
        {
            return bad("ceiling_z", c, "must be finite and above the floor");
        }
        Ok(())
    }
}

impl Scene {
    /// The car park of `config` around the course `path` (world `(x, y)`, m), with the
    /// placement and the textures drawn from `seed`; see the module documentation of
    /// `msckf::sim::corridor` for the rules. Nothing is placed within the clearances of any
    /// point of the path.
    ///
    /// # Errors
    /// [`SimulationError::NonFinite`] for a non-finite path point, [`SimulationError::DegenerateGeometry`]
    /// for a path with fewer than two distinct points or points beyond ±1e7 m, [`SimulationError::InvalidParameter`] for
    /// unusable configuration values.
    pub fn around_path(
        path: &[Vector2<f64>],
        config: &CorridorConfig,
        seed: u64,
    ) -> Result<Scene, SimulationError> {
        config.validate()?;
        for p in path {
            in_range(&[p.x, p.y], "path point")?;
        }
        let mut pts: Vec<Vector2<f64>> = Vec::with_capacity(path.len());
        for p in path {
            if pts
                .last()
                .is_none_or(|q: &Vector2<f64>| (p - q).norm() > 1e-9)
            {
                pts.push(*p);
            }
        }
        if pts.len() < 2 {
            return Err(SimulationError::DegenerateGeometry {
                what: "path",
                reason: "a path needs at least two distinct points",
            });
        }
        let c = config;
        let mut scene = Scene::new(c.floor_z, c.ceiling_z)?;
        scene.set_texture_seed(seed);
        let mut rng = Gaussian::new(seed ^ 0xc0ff_ee00_d00d);
        let index = PathIndex::new(&pts);
        let arc = Arclength::new(&pts);
        let length = arc.length();
        let (floor, top) = (c.floor_z, c.floor_z + c.wall_height);
        let mut walls: Vec<(Vector2<f64>, Vector2<f64>)> = Vec::new();

        // Walls: offset curves, pieces filtered by the clearance, collinear pieces merged.
        let add_curve = |scene: &mut Scene,
                         walls: &mut Vec<(Vector2<f64>, Vector2<f64>)>,
                         curve: &[Vector2<f64>],
                         keep_off: f64|
         -> Result<(), SimulationError> {
            let mut run: Option<(Vector2<f64>, Vector2<f64>, f64)> = None;
            let mut offset = 0.0;
            let flush = |scene: &mut Scene,
                         walls: &mut Vec<(Vector2<f64>, Vector2<f64>)>,
                         run: &mut Option<(Vector2<f64>, Vector2<f64>, f64)>|
             -> Result<(), SimulationError> {
                if let Some((a, b, off)) = run.take() {
                    scene.add_wall_with_offset(a, b, floor, top, off)?;
                    walls.push((a, b));
                }
                Ok(())
            };
            for w in curve.windows(2) {
                let (a, b) = (w[0], w[1]);
                let l = (b - a).norm();
                if l < 1e-3 {
                    continue;
                }
                if !index.clear_of(&[a, b], keep_off) {
                    flush(scene, walls, &mut run)?;
                    offset += l;
                    continue;
                }
                match &mut run {
                    Some((ra, rb, _))
                        if (*rb - b).norm() > 0.0
                            && (*rb - a).norm() < 1e-9
                            && cross(&(*rb - *ra).normalize(), &(b - a).normalize()).abs()
                                < 2e-3
                            && (*rb - *ra).dot(&(b - a)) > 0.0 =>
                    {
                        *rb = b;
                    }
                    _ => {
                        flush(scene, walls, &mut run)?;
                        run = Some((a, b, offset));
                    }
                }
                offset += l;
            }
            flush(scene, walls, &mut run)
        };
        for side in [1.0, -1.0] {
            let mut curve = Vec::new();
            let step = 0.5;
            let n = (length / step).ceil().max(1.0) as usize;
            let mut prev: Option<(f64, Vector2<f64>)> = None;
            for k in 0..=n {
                let s = (k as f64 * step).min(length);
                let nrm = left(&arc.tangent(s)) * side;
                if let Some((s0, n0)) = prev {
                    // Subdivide where the normal turns by more than ~4°.
                    let angle = cross(&n0, &nrm).atan2(n0.dot(&nrm));
                    let parts = (angle.abs() / 0.07).ceil() as usize;
                    for j in 1..parts {
                        let f = j as f64 / parts as f64;
                        let a = angle * f;
                        let nj = Vector2::new(
                            n0.x * a.cos() - n0.y * a.sin(),
                            n0.x * a.sin() + n0.y * a.cos(),
                        );
                        curve.push(arc.at(s0 + (s - s0) * f) + nj * c.wall_distance);
                    }
                }
                curve.push(arc.at(s) + nrm * c.wall_distance);
                prev = Some((s, nrm));
            }
            // A side wall is kept only where its own part of the path is the nearest one (not
            // inside another part's aisle or bays): at least `wall_distance` − 0.1 m from all
            // of the path.
            let keep_off = c.wall_clearance.max(c.wall_distance - 0.1);
            add_curve(&mut scene, &mut walls, &curve, keep_off)?;
        }
        if c.end_walls {
            for (s, dir) in [(0.0, -1.0), (length, 1.0)] {
                let t = arc.tangent(s) * dir;
                let centre = arc.at(s) + t * c.end_wall_distance;
                if !index.clear_of(
                    &[centre, centre + t * 1e-3],
                    c.wall_distance.max(c.wall_clearance),
                ) {
                    continue;
                }
                let nrm = left(&t);
                let n = (2.0 * c.wall_distance / 0.5).ceil().max(1.0) as usize;
                let curve: Vec<_> = (0..=n)
                    .map(|k| centre + nrm * (c.wall_distance * (2.0 * k as f64 / n as f64 - 1.0)))
                    .collect();
                add_curve(&mut scene, &mut walls, &curve, c.wall_clearance)?;
            }
        }

        // Pillars, boxes and bay lines, station by station on both sides.
        let mut placed: Vec<[Vector2<f64>; 4]> = Vec::new();
        let fits = |poly: &[Vector2<f64>; 4],
                    placed: &[[Vector2<f64>; 4]],
                    walls: &[(Vector2<f64>, Vector2<f64>)],
                    margin: f64| {
            index.clear_of(poly, c.obstacle_clearance)
                && placed.iter().all(|q| polygon_distance(poly, q) >= margin)
                && walls.iter().all(|(a, b)| {
                    (0..4).all(|e| segment_segment(&poly[e], &poly[(e + 1) % 4], a, b) >= margin)
                })
        };
        let stations = (length / c.bay_width).floor() as usize;
        let z_pillar = c.ceiling_z.unwrap_or(top);
        for side in [1.0, -1.0] {
            for k in 0..=stations {
                let s = k as f64 * c.bay_width;
                let t = arc.tangent(s);
                let heading = t.y.atan2(t.x);
                let nrm = left(&t) * side;
                let p = arc.at(s);
                let pillar_here = c.pillar_every > 0 && k % c.pillar_every == 0;
                if pillar_here {
                    let half = Vector2::new(0.5 * c.pillar_size.0, 0.5 * c.pillar_size.1);
                    let centre = p + nrm * (c.aisle_half_width + half.y);
                    let poly = rotated_rect(centre, half, heading);
                    if fits(&poly, &placed, &walls, 0.1) {
                        scene.add_pillar(centre, half, heading, floor, z_pillar)?;
                        placed.push(poly);
                    }
                }
                // The bay between this station and the next.
                if k < stations {
                    let sb = s + 0.5 * c.bay_width;
                    let tb = arc.tangent(sb);
                    let nb = left(&tb) * side;
                    let occupied = rng.uniform() < c.bay_occupancy;
                    let jitter = |rng: &mut Gaussian, a: f64| a * (2.0 * rng.uniform() - 1.0);
                    let (l, w, h) = (
                        c.box_size.0 * (1.0 + jitter(&mut rng, 0.1)),
                        c.box_size.1 * (1.0 + jitter(&mut rng, 0.1)),
                        c.box_size.2 * (1.0 + jitter(&mut rng, 0.1)),
                    );
                    let lateral =
                        c.aisle_half_width + c.bay_setback + 0.5 * l + jitter(&mut rng, 0.15);
                    let yaw =
                        tb.y.atan2(tb.x) + std::f64::consts::FRAC_PI_2 + jitter(&mut rng, 0.03);
                    let centre = arc.at(sb) + nb * lateral;
                    let half = Vector2::new(0.5 * l, 0.5 * w);
                    let poly = rotated_rect(centre, half, yaw);
                    if occupied && fits(&poly, &placed, &walls, 0.1) {
                        scene.add_box(centre, half, yaw, floor, floor + h)?;
                        placed.push(poly);
                    }
                }
                if c.markings && c.bay_depth > 0.0 && !pillar_here {
                    let centre = p + nrm * (c.aisle_half_width + 0.5 * c.bay_depth);
                    let half = Vector2::new(0.5 * c.bay_depth, 0.05);
                    let yaw = heading + std::f64::consts::FRAC_PI_2;
                    let poly = rotated_rect(centre, half, yaw);
                    if fits(&poly, &placed, &walls, 0.02) {
                        scene.add_marking(centre, half, yaw)?;
                        placed.push(poly);
                    }
                }
            }
        }
        Ok(scene)
    }
}
