//! The room of a semi-real sequence, built around a recorded trajectory as the Vicon room is
//! around EuRoC's flights: four walls `WALL_MARGIN` outside the trajectory's bounding box, the
//! floor `FLOOR_MARGIN` below its lowest point and the ceiling `CEILING_MARGIN` above its highest
//! (both rounded outwards to 10 cm), crates and pillars placed from a seed wherever they stay
//! `OBSTACLE_CLEARANCE` from every point of the trajectory, and mats on the floor.

use crate::cli::Failure;
use msckf::sim::{Gaussian, Scene};
use nalgebra::{Vector2, Vector3};

/// Walls outside the trajectory's bounding box, m.
pub const WALL_MARGIN: f64 = 1.8;
/// Floor below the trajectory's lowest point, m (at least).
pub const FLOOR_MARGIN: f64 = 0.9;
/// Ceiling above the trajectory's highest point, m (at least).
pub const CEILING_MARGIN: f64 = 1.6;
/// Smallest distance from the trajectory to a crate or pillar, m.
pub const OBSTACLE_CLEARANCE: f64 = 1.0;
/// Crates, pillars and mats sought.
const CRATES: usize = 10;
const PILLARS: usize = 4;
const MATS: usize = 4;
/// Candidate placements drawn before giving up on the counts above.
const ATTEMPTS: usize = 4000;
/// Gap between two obstacles' footprints, and from an obstacle to a wall, m.
const GAP: f64 = 0.15;

/// A built room and what is in it.
pub struct Room {
    /// The scene (textures still to be set).
    pub scene: Scene,
    /// Corners of the walls' rectangle, world `(x, y)`, m.
    pub min: Vector2<f64>,
    pub max: Vector2<f64>,
    /// Floor and ceiling heights, m.
    pub floor: f64,
    pub ceiling: f64,
    /// Crates, pillars and mats placed.
    pub crates: usize,
    pub pillars: usize,
    pub mats: usize,
}

/// An upright box: footprint centre, half sizes along its axes, yaw, bottom and top.
#[derive(Clone, Copy)]
struct Solid {
    center: Vector2<f64>,
    half: Vector2<f64>,
    yaw: f64,
    bottom: f64,
    top: f64,
}

impl Solid {
    /// Distance from `p` to the solid (0 inside).
    fn distance(&self, p: &Vector3<f64>) -> f64 {
        let d = p.xy() - self.center;
        let (s, c) = self.yaw.sin_cos();
        let local = Vector2::new(c * d.x + s * d.y, -s * d.x + c * d.y);
        let dx = (local.x.abs() - self.half.x).max(0.0);
        let dy = (local.y.abs() - self.half.y).max(0.0);
        let dz = (self.bottom - p.z).max(p.z - self.top).max(0.0);
        (dx * dx + dy * dy + dz * dz).sqrt()
    }

    /// Radius of the footprint's circumscribed circle.
    fn radius(&self) -> f64 {
        self.half.norm()
    }
}

/// The room around `points` (the trajectory's body positions and camera centres), obstacles
/// drawn from `seed`.
pub fn build(points: &[Vector3<f64>], seed: u64) -> Result<Room, Failure> {
    let err = |e: &dyn std::fmt::Display| Failure::Error(format!("room: {e}"));
    let (lo, hi) = points.iter().fold(
        (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        ),
        |(lo, hi), p| (lo.inf(p), hi.sup(p)),
    );
    if !(lo.iter().chain(hi.iter()).all(|v| v.is_finite())) {
        return Err("room: the trajectory has no finite positions".into());
    }
    let min = lo.xy() - Vector2::repeat(WALL_MARGIN);
    let max = hi.xy() + Vector2::repeat(WALL_MARGIN);
    let floor = ((lo.z - FLOOR_MARGIN) * 10.0).floor() / 10.0;
    let ceiling = ((hi.z + CEILING_MARGIN) * 10.0).ceil() / 10.0;
    let mut scene = Scene::new(floor, Some(ceiling)).map_err(|e| err(&e))?;
    let corners = [
        min,
        Vector2::new(max.x, min.y),
        max,
        Vector2::new(min.x, max.y),
    ];
    for k in 0..4 {
        scene
            .add_wall(corners[k], corners[(k + 1) % 4], floor, ceiling)
            .map_err(|e| err(&e))?;
    }
    // Obstacles: candidates drawn in turn (crate, pillar, mat), each kept when it clears the
    // trajectory, the walls and every obstacle already placed.
    let mut rng = Gaussian::new(seed ^ 0x900d_0b57);
    let mut placed: Vec<Solid> = Vec::new();
    let (mut crates, mut pillars, mut mats) = (0, 0, 0);
    for attempt in 0..ATTEMPTS {
        if crates == CRATES && pillars == PILLARS && mats == MATS {
            break;
        }
        let mut u = |a: f64, b: f64| a + (b - a) * rng.uniform();
        let kind = attempt % 3;
        let (half, yaw, top) = match kind {
            0 if crates < CRATES => (
                Vector2::new(u(0.25, 0.6), u(0.25, 0.6)),
                u(-0.4, 0.4),
                floor + u(0.4, 1.5),
            ),
            1 if pillars < PILLARS => {
                let h = u(0.15, 0.3);
                (Vector2::new(h, h), 0.0, ceiling)
            }
            2 if mats < MATS => (
                Vector2::new(u(0.4, 0.9), u(0.3, 0.6)),
                u(-0.3, 0.3),
                floor + msckf::sim::MARKING_HEIGHT,
            ),
            _ => continue,
        };
        let r = half.norm() + GAP;
        if 2.0 * r >= (max - min).min() {
            continue;
        }
        let center = Vector2::new(u(min.x + r, max.x - r), u(min.y + r, max.y - r));
        let solid = Solid {
            center,
            half,
            yaw,
            bottom: floor,
            top,
        };
        let clear_of_others = placed
            .iter()
            .all(|o| (o.center - center).norm() > o.radius() + solid.radius() + GAP);
        // Mats lie on the floor, at least FLOOR_MARGIN below everything.
        let clear_of_path = kind == 2
            || points
                .iter()
                .all(|p| solid.distance(p) >= OBSTACLE_CLEARANCE);
        if !(clear_of_others && clear_of_path) {
            continue;
        }
        match kind {
            0 => {
                scene
                    .add_box(center, half, yaw, floor, top)
                    .map_err(|e| err(&e))?;
                crates += 1;
            }
            1 => {
                scene
                    .add_pillar(center, half, yaw, floor, top)
                    .map_err(|e| err(&e))?;
                pillars += 1;
            }
            _ => {
                scene.add_marking(center, half, yaw).map_err(|e| err(&e))?;
                mats += 1;
            }
        }
        placed.push(solid);
    }
    Ok(Room {
        scene,
        min,
        max,
        floor,
        ceiling,
        crates,
        pillars,
        mats,
    })
}

/// The smallest distance from any of `points` to any surface of `scene`, m, and the index of
/// that point.
pub fn clearance(scene: &Scene, points: &[Vector3<f64>]) -> (f64, usize) {
    points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let d = scene
                .surfaces()
                .iter()
                .map(|s| s.distance_to(p))
                .fold(f64::INFINITY, f64::min);
            (d, i)
        })
        .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a })
}
