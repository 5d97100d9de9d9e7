//! A scene of planar textured surfaces in a world frame with `z` up: an infinite floor, an
//! optional infinite ceiling, and rectangles (walls, the faces of boxes and pillars, floor
//! markings), with a uniform 2-D grid so ray casts and culling only visit nearby surfaces.

use super::Gaussian;
use super::texture::TextureSet;
use crate::error::SimulationError;
use nalgebra::{Vector2, Vector3};
use std::sync::{Arc, OnceLock};

/// What a surface is; each class has its own texture in a [`TextureSet`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SurfaceClass {
    /// The floor plane.
    Floor,
    /// The ceiling plane.
    Ceiling,
    /// A vertical wall.
    Wall,
    /// A face of a pillar.
    Pillar,
    /// A face of a box (a parked car, a crate).
    Box,
    /// A painted floor marking (bay lines), a decal 3 mm above the floor.
    Marking,
}

impl SurfaceClass {
    /// Every class, in [`SurfaceClass::index`] order.
    pub const ALL: [SurfaceClass; 6] = [
        SurfaceClass::Floor,
        SurfaceClass::Ceiling,
        SurfaceClass::Wall,
        SurfaceClass::Pillar,
        SurfaceClass::Box,
        SurfaceClass::Marking,
    ];

    /// Position of the class in [`SurfaceClass::ALL`].
    pub fn index(self) -> usize {
        match self {
            SurfaceClass::Floor => 0,
            SurfaceClass::Ceiling => 1,
            SurfaceClass::Wall => 2,
            SurfaceClass::Pillar => 3,
            SurfaceClass::Box => 4,
            SurfaceClass::Marking => 5,
        }
    }
}

/// Height of floor markings above the floor, m.
pub const MARKING_HEIGHT: f64 = 0.003;

/// Largest coordinate or size accepted for scene geometry, landmarks and paths, m.
pub const MAX_COORDINATE: f64 = 1e7;

/// A surface closer than this to the target of [`Scene::is_visible`] does not hide it, m.
pub const VISIBILITY_TOLERANCE: f64 = 1e-3;

/// Longest edge of a stored rectangle, m; longer ones are split into panels (tighter culling).
const MAX_PANEL: f64 = 3.0;

/// Most grid cells; the cell grows for very large scenes.
const MAX_CELLS: usize = 1 << 20;

/// A planar surface: the rectangle `origin + s·axis_u + t·axis_v`, `0 ≤ s ≤ size.x`,
/// `0 ≤ t ≤ size.y` (the floor and ceiling are unbounded), textured at
/// `(s, t) + texture_offset` metres with its class's texture scaled by `albedo`.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct Surface {
    /// What the surface is.
    pub class: SurfaceClass,
    /// A corner (for the floor and ceiling, a point of the plane), world frame, m.
    pub origin: Vector3<f64>,
    /// Unit direction of the first edge (texture `s`).
    pub axis_u: Vector3<f64>,
    /// Unit direction of the second edge (texture `t`), perpendicular to `axis_u`.
    pub axis_v: Vector3<f64>,
    /// `axis_u × axis_v`; for the faces of boxes and pillars it points outwards.
    pub normal: Vector3<f64>,
    /// Edge lengths along `axis_u` and `axis_v`, m (infinite for the floor and ceiling).
    pub size: Vector2<f64>,
    /// Added to `(s, t)` before the texture lookup, m.
    pub texture_offset: Vector2<f64>,
    /// Brightness scale of the texture.
    pub albedo: f64,
    /// Whether the surface is seen from both sides; faces of closed solids and floor markings
    /// are seen only from the side their normal points to.
    pub two_sided: bool,
}

impl Surface {
    /// Whether the surface is a bounded rectangle (everything but the floor and ceiling).
    pub fn is_bounded(&self) -> bool {
        self.size.x.is_finite() && self.size.y.is_finite()
    }

    /// The smallest `t > 0` with `origin + t·dir` on the surface (either side), if any. `dir`
    /// need not be a unit vector (`t` is in units of `‖dir‖`).
    pub fn intersect(&self, origin: &Vector3<f64>, dir: &Vector3<f64>) -> Option<f64> {
        let denom = self.normal.dot(dir);
        if denom == 0.0 || !denom.is_finite() {
            return None;
        }
        let t = self.normal.dot(&(self.origin - origin)) / denom;
        if !(t > 1e-12 && t.is_finite()) {
            return None;
        }
        if self.is_bounded() {
            let q = origin + dir * t - self.origin;
            let (s, v) = (q.dot(&self.axis_u), q.dot(&self.axis_v));
            if !(s >= 0.0 && s <= self.size.x && v >= 0.0 && v <= self.size.y) {
                return None;
            }
        }
        Some(t)
    }

    /// Metric texture coordinates `(s, t) + texture_offset` of a point of the surface's plane.
    pub fn texture_coordinates(&self, p: &Vector3<f64>) -> Vector2<f64> {
        let q = p - self.origin;
        Vector2::new(q.dot(&self.axis_u), q.dot(&self.axis_v)) + self.texture_offset
    }

    /// The four corners (`origin`, `+u`, `+u+v`, `+v`), `None` for the floor and ceiling.
    pub fn corners(&self) -> Option<[Vector3<f64>; 4]> {
        if !self.is_bounded() {
            return None;
        }
        let (u, v) = (self.axis_u * self.size.x, self.axis_v * self.size.y);
        Some([
            self.origin,
            self.origin + u,
            self.origin + u + v,
            self.origin + v,
        ])
    }

    /// Area, m² (infinite for the floor and ceiling).
    pub fn area(&self) -> f64 {
        self.size.x * self.size.y
    }

    /// Distance from a point to the surface, m.
    pub fn distance_to(&self, p: &Vector3<f64>) -> f64 {
        let q = p - self.origin;
        let n = q.dot(&self.normal);
        if !self.is_bounded() {
            return n.abs();
        }
        let (s, t) = (q.dot(&self.axis_u), q.dot(&self.axis_v));
        let ds = (-s).max(s - self.size.x).max(0.0);
        let dt = (-t).max(t - self.size.y).max(0.0);
        (n * n + ds * ds + dt * dt).sqrt()
    }
}

/// A ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance from the ray's origin, m.
    pub distance: f64,
    /// Index of the surface in [`Scene::surfaces`].
    pub surface: usize,
    /// Its class.
    pub class: SurfaceClass,
    /// The hit point, world frame, m.
    pub point: Vector3<f64>,
}

/// A 2-D segment of the scene's plan (a wall, an edge of a box, pillar or marking), for plots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FootprintSegment {
    /// What it belongs to.
    pub class: SurfaceClass,
    /// First end, world `(x, y)`, m.
    pub a: Vector2<f64>,
    /// Second end, m.
    pub b: Vector2<f64>,
}

/// A box, pillar or marking footprint (for keeping floor landmarks out of solids).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Solid {
    pub(crate) class: SurfaceClass,
    pub(crate) center: Vector2<f64>,
    pub(crate) half_size: Vector2<f64>,
    pub(crate) yaw: (f64, f64),
    pub(crate) bottom: f64,
    pub(crate) top: f64,
}

impl Solid {
    fn contains_xy(&self, p: &Vector2<f64>) -> bool {
        let d = p - self.center;
        let (c, s) = self.yaw;
        let (x, y) = (c * d.x + s * d.y, -s * d.x + c * d.y);
        x.abs() <= self.half_size.x && y.abs() <= self.half_size.y
    }
}

/// Bounds of a bounded surface, for the grid and for culling.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Bounds {
    pub(crate) min: Vector3<f64>,
    pub(crate) max: Vector3<f64>,
    pub(crate) center: Vector3<f64>,
    pub(crate) radius: f64,
}

/// A uniform 2-D grid of surface indices.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Grid {
    pub(crate) x0: f64,
    pub(crate) y0: f64,
    pub(crate) cell: f64,
    pub(crate) nx: usize,
    pub(crate) ny: usize,
    pub(crate) cells: Vec<Vec<u32>>,
}

impl Grid {
    fn covers(&self, b: &Bounds) -> bool {
        self.nx > 0
            && b.min.x >= self.x0
            && b.min.y >= self.y0
            && b.max.x <= self.x0 + self.nx as f64 * self.cell
            && b.max.y <= self.y0 + self.ny as f64 * self.cell
    }

    /// Cell index range `[i0, i1] × [j0, j1]` overlapping `[lo, hi]`, clamped to the grid.
    pub(crate) fn range(
        &self,
        lo: (f64, f64),
        hi: (f64, f64),
    ) -> Option<(usize, usize, usize, usize)> {
        if self.nx == 0 {
            return None;
        }
        let fx = |x: f64| ((x - self.x0) / self.cell).floor();
        let fy = |y: f64| ((y - self.y0) / self.cell).floor();
        let (a, b, c, d) = (fx(lo.0), fx(hi.0), fy(lo.1), fy(hi.1));
        if !(b >= 0.0 && d >= 0.0 && a < self.nx as f64 && c < self.ny as f64) {
            return None;
        }
        let cl = |v: f64, n: usize| v.clamp(0.0, (n - 1) as f64) as usize;
        Some((
            cl(a, self.nx),
            cl(b, self.nx),
            cl(c, self.ny),
            cl(d, self.ny),
        ))
    }

    fn insert(&mut self, index: u32, b: &Bounds) {
        let eps = 1e-9;
        if let Some((i0, i1, j0, j1)) = self.range(
            (b.min.x - eps, b.min.y - eps),
            (b.max.x + eps, b.max.y + eps),
        ) {
            for j in j0..=j1 {
                for i in i0..=i1 {
                    self.cells[j * self.nx + i].push(index);
                }
            }
        }
    }
}

/// A scene of textured planar surfaces, world frame `z` up (see the module documentation).
///
/// Surfaces are added with [`Scene::add_wall`], [`Scene::add_box`], [`Scene::add_pillar`],
/// [`Scene::add_marking`] and [`Scene::add_quad`]; rectangles longer than 3 m are stored as
/// several panels. The textures are drawn on first use ([`Scene::textures`]).
#[derive(Debug, Clone)]
pub struct Scene {
    floor_z: f64,
    ceiling_z: Option<f64>,
    surfaces: Vec<Surface>,
    bounds: Vec<Bounds>,
    unbounded: Vec<usize>,
    footprints: Vec<FootprintSegment>,
    solids: Vec<Solid>,
    grid: Grid,
    cell_size: f64,
    z_range: (f64, f64),
    rng: Gaussian,
    texture_seed: u64,
    textures: OnceLock<Arc<TextureSet>>,
}

fn check(ok: bool, what: &'static str) -> Result<(), SimulationError> {
    if ok {
        Ok(())
    } else {
        Err(SimulationError::NonFinite { what })
    }
}

/// Finite values within [`MAX_COORDINATE`] (so grids and f32 arithmetic stay meaningful).
pub(crate) fn in_range(values: &[f64], what: &'static str) -> Result<(), SimulationError> {
    check(values.iter().all(|v| v.is_finite()), what)?;
    if values.iter().all(|v| v.abs() <= MAX_COORDINATE) {
        Ok(())
    } else {
        Err(SimulationError::DegenerateGeometry {
            what,
            reason: "coordinates and sizes must stay within ±1e7 m",
        })
    }
}

impl Scene {
    /// An empty scene with the floor at `z = floor_z` and, if given, the ceiling at
    /// `z = ceiling_z`; car-park textures from seed 0 (see [`Scene::set_texture_seed`]).
    ///
    /// # Errors
    /// [`SimulationError::NonFinite`] for non-finite heights, [`SimulationError::DegenerateGeometry`] for a
    /// ceiling not above the floor or heights beyond [`MAX_COORDINATE`].
    pub fn new(floor_z: f64, ceiling_z: Option<f64>) -> Result<Self, SimulationError> {
        in_range(&[floor_z], "floor height")?;
        if let Some(c) = ceiling_z {
            in_range(&[c], "ceiling height")?;
            if c <= floor_z {
                return Err(SimulationError::DegenerateGeometry {
                    what: "ceiling",
                    reason: "the ceiling must be above the floor",
                });
            }
        }
        let plane = |class, z: f64| Surface {
            class,
            origin: Vector3::new(0.0, 0.0, z),
            axis_u: Vector3::x(),
            axis_v: Vector3::y(),
            normal: Vector3::z(),
            size: Vector2::repeat(f64::INFINITY),
            texture_offset: Vector2::zeros(),
            albedo: 1.0,
            two_sided: true,
        };
        let mut surfaces = vec![plane(SurfaceClass::Floor, floor_z)];
        if let Some(c) = ceiling_z {
            surfaces.push(plane(SurfaceClass::Ceiling, c));
        }
        let unbounded = (0..surfaces.len()).collect();
        let inf = Bounds {
            min: Vector3::repeat(f64::NEG_INFINITY),
            max: Vector3::repeat(f64::INFINITY),
            center: Vector3::zeros(),
            radius: f64::INFINITY,
        };
        Ok(Self {
            floor_z,
            ceiling_z,
            bounds: vec![inf; surfaces.len()],
            surfaces,
            unbounded,
            footprints: Vec::new(),
            solids: Vec::new(),
            grid: Grid::default(),
            cell_size: 2.0,
            z_range: (f64::INFINITY, f64::NEG_INFINITY),
            rng: Gaussian::new(0x5ce4e),
            texture_seed: 0,
            textures: OnceLock::new(),
        })
    }

    /// Height of the floor, m.
    pub fn floor_z(&self) -> f64 {
        self.floor_z
    }

    /// Height of the ceiling, m, if any.
    pub fn ceiling_z(&self) -> Option<f64> {
        self.ceiling_z
    }

    /// Every surface: the floor first, then the ceiling if any, then the panels in the order
    /// they were added.
    pub fn surfaces(&self) -> &[Surface] {
        &self.surfaces
    }

    /// The plan of the scene: walls, and the outlines of boxes, pillars and markings.
    pub fn footprints(&self) -> &[FootprintSegment] {
        &self.footprints
    }

    /// Uses the car-park textures of `seed` (drawn on first use). Resets textures set with
    /// [`Scene::set_textures`].
    pub fn set_texture_seed(&mut self, seed: u64) {
        self.texture_seed = seed;
        self.textures = OnceLock::new();
    }

    /// Uses the given textures (e.g. [`TextureSet::checkerboard`], or a set shared between
    /// scenes).
    pub fn set_textures(&mut self, textures: Arc<TextureSet>) {
        self.textures = OnceLock::from(textures);
    }

    /// The textures, drawn from the texture seed on the first call (a few hundred
    /// milliseconds) unless set with [`Scene::set_textures`].
    pub fn textures(&self) -> &TextureSet {
        self.textures
            .get_or_init(|| Arc::new(TextureSet::car_park(self.texture_seed)))
    }

    /// A vertical wall from `a` to `b` (world `(x, y)`, m) between heights `bottom` and `top`;
    /// its texture runs along the wall from `a·(b − a)/‖b − a‖` (so collinear walls continue
    /// each other's texture) with `t` the height above `bottom`. Seen from both sides.
    ///
    /// # Errors
    /// [`SimulationError::NonFinite`] for non-finite input, [`SimulationError::DegenerateGeometry`] for a
    /// wall shorter than 1 mm, `top ≤ bottom` or coordinates beyond [`MAX_COORDINATE`].
    pub fn add_wall(
        &mut self,
        a: Vector2<f64>,
        b: Vector2<f64>,
        bottom: f64,
        top: f64,
    ) -> Result<(), SimulationError> {
        let d = b - a;
        let offset = if d.norm() > 0.0 {
            a.dot(&d) / d.norm()
        } else {
            0.0
        };
        self.add_wall_with_offset(a, b, bottom, top, offset)
    }

    /// As [`Scene::add_wall`], with the texture starting at `s = texture_offset` metres.
    ///
    /// # Errors
    /// As [`Scene::add_wall`].
    pub fn add_wall_with_offset(
        &mut self,
        a: Vector2<f64>,
        b: Vector2<f64>,
        bottom: f64,
        top: f64,
        texture_offset: f64,
    ) -> Result<(), SimulationError> {
        in_range(&[a.x, a.y, b.x, b.y, bottom, top], "wall")?;
        in_range(&[texture_offset], "wall texture offset")?;
        let d = b - a;
        if d.norm() < 1e-3 || top <= bottom {
            return Err(SimulationError::DegenerateGeometry {
                what: "wall",
                reason: "a wall needs a length of at least 1 mm and top above bottom",
            });
        }
        let corner = Vector3::new(a.x, a.y, bottom);
        let u = Vector3::new(d.x, d.y, 0.0);
        let v = Vector3::new(0.0, 0.0, top - bottom);
        self.push_rect(
            SurfaceClass::Wall,
            corner,
            u,
            v,
            Vector2::new(texture_offset, 0.0),
            1.0,
            true,
        );
        self.footprints.push(FootprintSegment {
            class: SurfaceClass::Wall,
            a,
            b,
        });
        Ok(())
    }

    /// A box standing on its `bottom`: footprint centred at `center` with half sizes
    /// `half_size` along its own axes, turned by `yaw` (rad) about `z`; four vertical faces and
    /// the top (no bottom face), seen from outside. For parked cars and crates.
    ///
    /// # Errors
    /// [`SimulationError::NonFinite`] for non-finite input, [`SimulationError::DegenerateGeometry`] for a
    /// half size below 0.5 mm, `top ≤ bottom` or coordinates beyond [`MAX_COORDINATE`].
    pub fn add_box(
        &mut self,
        center: Vector2<f64>,
        half_size: Vector2<f64>,
        yaw: f64,
        bottom: f64,
        top: f64,
    ) -> Result<(), SimulationError> {
        let albedo = 0.55 + 0.75 * self.rng.uniform();
        self.add_solid(
            SurfaceClass::Box,
            center,
            half_size,
            yaw,
            bottom,
            top,
            albedo,
        )
    }

    /// A pillar: as [`Scene::add_box`] with the pillar texture.
    ///
    /// # Errors
    /// As [`Scene::add_box`].
    pub fn add_pillar(
        &mut self,
        center: Vector2<f64>,
        half_size: Vector2<f64>,
        yaw: f64,
        bottom: f64,
        top: f64,
    ) -> Result<(), SimulationError> {
        self.add_solid(
            SurfaceClass::Pillar,
            center,
            half_size,
            yaw,
            bottom,
            top,
            1.0,
        )
    }

    /// A painted floor marking: a rectangle [`MARKING_HEIGHT`] above the floor, centred at
    /// `center`, half sizes `half_size` along its axes, turned by `yaw`; seen from above.
    ///
    /// # Errors
    /// [`SimulationError::NonFinite`] for non-finite input, [`SimulationError::DegenerateGeometry`] for a
    /// half size below 0.5 mm or coordinates beyond [`MAX_COORDINATE`].
    pub fn add_marking(
        &mut self,
        center: Vector2<f64>,
        half_size: Vector2<f64>,
        yaw: f64,
    ) -> Result<(), SimulationError> {
        in_range(&[center.x, center.y, half_size.x, half_size.y], "marking")?;
        check(yaw.is_finite(), "marking")?;
        if half_size.min() < 5e-4 {
            return Err(SimulationError::DegenerateGeometry {
                what: "marking",
                reason: "half sizes must be at least 0.5 mm",
            });
        }
        let (c, s) = (yaw.cos(), yaw.sin());
        let ex = Vector2::new(c, s) * half_size.x;
        let ey = Vector2::new(-s, c) * half_size.y;
        let z = self.floor_z + MARKING_HEIGHT;
        let corner = center - ex - ey;
        let offset = Vector2::new(self.rng.uniform(), self.rng.uniform()) * 64.0;
        self.push_rect(
            SurfaceClass::Marking,
            Vector3::new(corner.x, corner.y, z),
            Vector3::new(2.0 * ex.x, 2.0 * ex.y, 0.0),
            Vector3::new(2.0 * ey.x, 2.0 * ey.y, 0.0),
            offset,
            1.0,
            false,
        );
        self.push_outline(SurfaceClass::Marking, center, ex, ey);
        self.solids.push(Solid {
            class: SurfaceClass::Marking,
            center,
            half_size,
            yaw: (c, s),
            bottom: self.floor_z,
            top: z,
        });
        Ok(())
    }

    /// A rectangle `corner + s·edge_u + t·edge_v` (`0 ≤ s, t ≤ 1`) of class `class`, seen from
    /// both sides; its texture origin is the corner.
    ///
    /// # Errors
    /// [`SimulationError::NonFinite`] for non-finite input, [`SimulationError::DegenerateGeometry`] for an
    /// edge shorter than 1 mm, edges that are not perpendicular (|cos| > 1e-6) or coordinates
    /// beyond [`MAX_COORDINATE`].
    pub fn add_quad(
        &mut self,
        corner: Vector3<f64>,
        edge_u: Vector3<f64>,
        edge_v: Vector3<f64>,
        class: SurfaceClass,
    ) -> Result<(), SimulationError> {
        let ends = [corner, corner + edge_u, corner + edge_u + edge_v];
        let all: Vec<f64> = ends.iter().flat_map(|p| p.iter().copied()).collect();
        in_range(&all, "quad")?;
        let (lu, lv) = (edge_u.norm(), edge_v.norm());
        if lu < 1e-3 || lv < 1e-3 || (edge_u.dot(&edge_v) / (lu * lv)).abs() > 1e-6 {
            return Err(SimulationError::DegenerateGeometry {
                what: "quad",
                reason: "edges must be at least 1 mm long and perpendicular",
            });
        }
        self.push_rect(class, corner, edge_u, edge_v, Vector2::zeros(), 1.0, true);
        let a = corner.xy();
        for (p, q) in [
            (a, a + edge_u.xy()),
            (a + edge_u.xy(), a + edge_u.xy() + edge_v.xy()),
        ] {
            if (q - p).norm() > 1e-9 {
                self.footprints.push(FootprintSegment { class, a: p, b: q });
            }
        }
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    fn add_solid(
        &mut self,
        class: SurfaceClass,
        center: Vector2<f64>,
        half_size: Vector2<f64>,
        yaw: f64,
        bottom: f64,
        top: f64,
        albedo: f64,
    ) -> Result<(), SimulationError> {
        let what = if class == SurfaceClass::Box {
            "box"
        } else {
            "pillar"
        };
        in_range(
            &[center.x, center.y, half_size.x, half_size.y, bottom, top],
            what,
        )?;
        check(yaw.is_finite(), what)?;
        if half_size.min() < 5e-4 || top <= bottom {
            return Err(SimulationError::DegenerateGeometry {
                what,
                reason: "half sizes must be at least 0.5 mm and top above bottom",
            });
        }
        let (c, s) = (yaw.cos(), yaw.sin());
        let ex = Vector2::new(c, s) * half_size.x;
        let ey = Vector2::new(-s, c) * half_size.y;
        // Counter-clockwise footprint: the face from p_k to p_k+1 has its outward normal on
        // the right, u × z.
        let pts = [
            center - ex - ey,
            center + ex - ey,
            center + ex + ey,
            center - ex + ey,
        ];
        let h = top - bottom;
        let mut s_offset = 64.0 * self.rng.uniform();
        let t_offset = 64.0 * self.rng.uniform();
        for k in 0..4 {
            let (p, q) = (pts[k], pts[(k + 1) % 4]);
            let e = q - p;
            self.push_rect(
                class,
                Vector3::new(p.x, p.y, bottom),
                Vector3::new(e.x, e.y, 0.0),
                Vector3::new(0.0, 0.0, h),
                Vector2::new(
                    s_offset,
                    if class == SurfaceClass::Box {
                        t_offset
                    } else {
                        0.0
                    },
                ),
                albedo,
                false,
            );
            s_offset += e.norm();
        }
        let top_offset = Vector2::new(64.0 * self.rng.uniform(), t_offset);
        self.push_rect(
            class,
            Vector3::new(pts[0].x, pts[0].y, top),
            Vector3::new(2.0 * ex.x, 2.0 * ex.y, 0.0),
            Vector3::new(2.0 * ey.x, 2.0 * ey.y, 0.0),
            top_offset,
            albedo,
            false,
        );
        self.push_outline(class, center, ex, ey);
        self.solids.push(Solid {
            class,
            center,
            half_size,
            yaw: (c, s),
            bottom,
            top,
        });
        Ok(())
    }

    fn push_outline(
        &mut self,
        class: SurfaceClass,
        c: Vector2<f64>,
        ex: Vector2<f64>,
        ey: Vector2<f64>,
    ) {
        let pts = [c - ex - ey, c + ex - ey, c + ex + ey, c - ex + ey];
        for k in 0..4 {
            self.footprints.push(FootprintSegment {
                class,
                a: pts[k],
                b: pts[(k + 1) % 4],
            });
        }
    }

    /// Stores the rectangle `corner + s·eu + t·ev` as panels of at most [`MAX_PANEL`].
    #[allow(clippy::too_many_arguments)]
    fn push_rect(
        &mut self,
        class: SurfaceClass,
        corner: Vector3<f64>,
        eu: Vector3<f64>,
        ev: Vector3<f64>,
        texture_offset: Vector2<f64>,
        albedo: f64,
        two_sided: bool,
    ) {
        let (lu, lv) = (eu.norm(), ev.norm());
        let (u, v) = (eu / lu, ev / lv);
        let normal = u.cross(&v);
        let (ku, kv) = (
            (lu / MAX_PANEL).ceil().max(1.0) as usize,
            (lv / MAX_PANEL).ceil().max(1.0) as usize,
        );
        let (pu, pv) = (lu / ku as f64, lv / kv as f64);
        for j in 0..kv {
            for i in 0..ku {
                let (s0, t0) = (i as f64 * pu, j as f64 * pv);
                let surface = Surface {
                    class,
                    origin: corner + u * s0 + v * t0,
                    axis_u: u,
                    axis_v: v,
                    normal,
                    size: Vector2::new(pu, pv),
                    texture_offset: texture_offset + Vector2::new(s0, t0),
                    albedo,
                    two_sided,
                };
                self.push_surface(surface);
            }
        }
    }

    fn push_surface(&mut self, surface: Surface) {
        let Some(corners) = surface.corners() else {
            return;
        };
        let mut min = corners[0];
        let mut max = corners[0];
        for c in &corners[1..] {
            min = min.inf(c);
            max = max.sup(c);
        }
        let center = 0.5 * (corners[0] + corners[2]);
        let bounds = Bounds {
            min,
            max,
            center,
            radius: 0.5 * (corners[2] - corners[0]).norm(),
        };
        self.z_range = (self.z_range.0.min(min.z), self.z_range.1.max(max.z));
        let index = self.surfaces.len() as u32;
        self.surfaces.push(surface);
        self.bounds.push(bounds);
        if !self.grid.covers(&bounds) {
            self.rebuild_grid(&bounds);
        } else {
            self.grid.insert(index, &bounds);
        }
    }

    /// A grid covering every bounded surface and `extra` with room to grow.
    fn rebuild_grid(&mut self, extra: &Bounds) {
        let (mut lo, mut hi) = ((extra.min.x, extra.min.y), (extra.max.x, extra.max.y));
        if self.grid.nx > 0 {
            lo = (lo.0.min(self.grid.x0), lo.1.min(self.grid.y0));
            hi = (
                hi.0.max(self.grid.x0 + self.grid.nx as f64 * self.grid.cell),
                hi.1.max(self.grid.y0 + self.grid.ny as f64 * self.grid.cell),
            );
        }
        let margin = (0.25 * (hi.0 - lo.0).max(hi.1 - lo.1)).max(10.0);
        let (lo, hi) = (
            (lo.0 - margin, lo.1 - margin),
            (hi.0 + margin, hi.1 + margin),
        );
        let mut cell = self.cell_size;
        let count = |cell: f64| {
            (((hi.0 - lo.0) / cell).ceil() as usize) * (((hi.1 - lo.1) / cell).ceil() as usize)
        };
        while count(cell) > MAX_CELLS {
            cell *= 2.0;
        }
        let nx = ((hi.0 - lo.0) / cell).ceil().max(1.0) as usize;
        let ny = ((hi.1 - lo.1) / cell).ceil().max(1.0) as usize;
        self.grid = Grid {
            x0: lo.0,
            y0: lo.1,
            cell,
            nx,
            ny,
            cells: vec![Vec::new(); nx * ny],
        };
        for (i, b) in self.bounds.iter().enumerate() {
            if self.surfaces[i].is_bounded() {
                self.grid.insert(i as u32, b);
            }
        }
    }

    pub(crate) fn grid(&self) -> &Grid {
        &self.grid
    }

    pub(crate) fn bounds(&self) -> &[Bounds] {
        &self.bounds
    }

    pub(crate) fn unbounded(&self) -> &[usize] {
        &self.unbounded
    }

    /// The first surface hit by the ray from `origin` along `dir` (any length), if any. `None`
    /// also for a non-finite origin or a zero or non-finite direction.
    pub fn raycast(&self, origin: &Vector3<f64>, dir: &Vector3<f64>) -> Option<Hit> {
        self.raycast_within(origin, dir, f64::INFINITY)
    }

    /// As [`Scene::raycast`], hits farther than `max_distance` metres ignored.
    pub fn raycast_within(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        max_distance: f64,
    ) -> Option<Hit> {
        let n = dir.norm();
        if !(n > 0.0 && n.is_finite() && origin.iter().all(|v| v.is_finite())) {
            return None;
        }
        if max_distance.is_nan() || max_distance <= 0.0 {
            return None;
        }
        let d = dir / n;
        let (t, surface) = self.cast(origin, &d, max_distance)?;
        Some(Hit {
            distance: t,
            surface,
            class: self.surfaces[surface].class,
            point: origin + d * t,
        })
    }

    /// Whether the segment from `from` to `to` is free of surfaces, ignoring those within
    /// [`VISIBILITY_TOLERANCE`] of `to` (a point on a surface is visible). `false` for
    /// non-finite input.
    pub fn is_visible(&self, from: &Vector3<f64>, to: &Vector3<f64>) -> bool {
        let d = to - from;
        let dist = d.norm();
        if !(dist.is_finite() && from.iter().all(|v| v.is_finite())) {
            return false;
        }
        if dist <= VISIBILITY_TOLERANCE {
            return true;
        }
        self.cast(from, &(d / dist), dist - VISIBILITY_TOLERANCE)
            .is_none()
    }

    /// Nearest hit `(t, surface)` with `t < t_max` of a ray with unit direction `d`: the
    /// unbounded planes, then a 2-D DDA through the grid that stops once the best hit lies
    /// before the current cell's exit.
    fn cast(&self, o: &Vector3<f64>, d: &Vector3<f64>, t_max: f64) -> Option<(f64, usize)> {
        let mut best_t = t_max;
        let mut best = None;
        for &i in &self.unbounded {
            if let Some(t) = self.surfaces[i].intersect(o, d)
                && t < best_t
            {
                best_t = t;
                best = Some(i);
            }
        }
        let g = &self.grid;
        if g.nx == 0 {
            return best.map(|i| (best_t, i));
        }
        // Clip to the grid's box and the surfaces' height range.
        let (mut t0, mut t1) = (0.0f64, best_t);
        let slabs = [
            (o.x, d.x, g.x0, g.x0 + g.nx as f64 * g.cell),
            (o.y, d.y, g.y0, g.y0 + g.ny as f64 * g.cell),
            (o.z, d.z, self.z_range.0 - 1e-9, self.z_range.1 + 1e-9),
        ];
        for (p, v, lo, hi) in slabs {
            if v == 0.0 {
                if p < lo || p > hi {
                    return best.map(|i| (best_t, i));
                }
            } else {
                let (a, b) = ((lo - p) / v, (hi - p) / v);
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
        }
        if t0 > t1 {
            return best.map(|i| (best_t, i));
        }
        let start = o + d * t0;
        let cell_of = |x: f64, x0: f64, n: usize| {
            (((x - x0) / g.cell).floor()).clamp(0.0, (n - 1) as f64) as i64
        };
        let (mut ix, mut iy) = (cell_of(start.x, g.x0, g.nx), cell_of(start.y, g.y0, g.ny));
        let axis = |dv: f64, i: i64, x0: f64, p: f64| -> (i64, f64, f64) {
            if dv > 0.0 {
                (1, (x0 + (i + 1) as f64 * g.cell - p) / dv, g.cell / dv)
            } else if dv < 0.0 {
                (-1, (x0 + i as f64 * g.cell - p) / dv, -g.cell / dv)
            } else {
                (0, f64::INFINITY, f64::INFINITY)
            }
        };
        let (sx, mut nx_t, dx_t) = axis(d.x, ix, g.x0, o.x);
        let (sy, mut ny_t, dy_t) = axis(d.y, iy, g.y0, o.y);
        loop {
            for &s in &g.cells[iy as usize * g.nx + ix as usize] {
                let s = s as usize;
                if let Some(t) = self.surfaces[s].intersect(o, d)
                    && t < best_t
                {
                    best_t = t;
                    best = Some(s);
                }
            }
            let exit = nx_t.min(ny_t);
            if best_t <= exit || exit > t1 {
                break;
            }
            if nx_t < ny_t {
                ix += sx;
                nx_t += dx_t;
                if ix < 0 || ix >= g.nx as i64 {
                    break;
                }
            } else {
                iy += sy;
                ny_t += dy_t;
                if iy < 0 || iy >= g.ny as i64 {
                    break;
                }
            }
        }
        best.map(|i| (best_t, i))
    }

    /// Random points on the surfaces, `per_square_metre` on average on every bounded surface
    /// (the count per surface is its area times the density, dithered), and on the floor and
    /// ceiling over the bounding rectangle of the bounded surfaces, outside boxes, pillars and
    /// markings. Deterministic per seed.
    ///
    /// # Errors
    /// [`SimulationError::InvalidParameter`] unless the density is finite and non-negative, or when
    /// it would give more than 10⁸ points.
    pub fn sample_landmarks(
        &self,
        per_square_metre: f64,
        seed: u64,
    ) -> Result<Vec<Vector3<f64>>, SimulationError> {
        if !(per_square_metre >= 0.0 && per_square_metre.is_finite()) {
            return Err(SimulationError::InvalidParameter {
                name: "per_square_metre",
                value: per_square_metre,
                reason: "the landmark density must be finite and non-negative",
            });
        }
        let mut rng = Gaussian::new(seed);
        let (mut lo, mut hi) = (
            Vector2::repeat(f64::INFINITY),
            Vector2::repeat(f64::NEG_INFINITY),
        );
        let mut total = 0.0;
        for (s, b) in self.surfaces.iter().zip(&self.bounds) {
            if s.is_bounded() {
                total += s.area();
                lo = lo.inf(&b.min.xy());
                hi = hi.sup(&b.max.xy());
            }
        }
        let plan = if lo.x <= hi.x {
            (hi.x - lo.x) * (hi.y - lo.y)
        } else {
            0.0
        };
        let expected = per_square_metre * (total + plan * self.unbounded.len() as f64);
        if expected > 1e8 {
            return Err(SimulationError::InvalidParameter {
                name: "per_square_metre",
                value: per_square_metre,
                reason: "more than 1e8 landmarks",
            });
        }
        let mut out = Vec::with_capacity(expected as usize + 16);
        for s in &self.surfaces {
            if s.is_bounded() {
                let n = (s.area() * per_square_metre + rng.uniform()).floor() as usize;
                for _ in 0..n {
                    let (a, b) = (rng.uniform() * s.size.x, rng.uniform() * s.size.y);
                    out.push(s.origin + s.axis_u * a + s.axis_v * b);
                }
            } else if plan > 0.0 {
                let n = (plan * per_square_metre + rng.uniform()).floor() as usize;
                for _ in 0..n {
                    let p = Vector2::new(
                        lo.x + rng.uniform() * (hi.x - lo.x),
                        lo.y + rng.uniform() * (hi.y - lo.y),
                    );
                    let z = s.origin.z;
                    let inside = self
                        .solids
                        .iter()
                        .any(|b| b.contains_xy(&p) && b.bottom <= z + 1e-6 && b.top >= z - 1e-6);
                    if !inside {
                        out.push(Vector3::new(p.x, p.y, z));
                    }
                }
            }
        }
        Ok(out)
    }
}
