//! Frames (REP-105) and static transforms.
//!
//! The filter's pose is in the world frame, `odom` (continuous, drifting) or `map` (globally
//! consistent). Sensors are mounted on `base_link` through static transforms
//! `base_link → sensor`; a pose sensor may report in its own reference frame, related to the world
//! by a static transform `world → reference`. ROS would take these from tf; here they are given in
//! the configuration.

use crate::error::{Error, Result};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

/// Names of the REP-105 frames.
#[derive(Debug, Clone, PartialEq, Eq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct Frames {
    /// `map_frame` (default `map`).
    pub map: String,
    /// `odom_frame` (default `odom`).
    pub odom: String,
    /// `base_link_frame` (default `base_link`).
    pub base_link: String,
    /// `world_frame`: `odom` or `map` (default: the odom frame).
    pub world: String,
}

impl Default for Frames {
    fn default() -> Self {
        Self {
            map: "map".into(),
            odom: "odom".into(),
            base_link: "base_link".into(),
            world: "odom".into(),
        }
    }
}

impl Frames {
    /// Checks that the three frames are distinct and the world frame is the map or odom frame.
    pub fn validate(&self) -> Result<()> {
        let names = [
            ("map_frame", &self.map),
            ("odom_frame", &self.odom),
            ("base_link_frame", &self.base_link),
        ];
        for (key, name) in names {
            if name.is_empty() {
                return Err(Error::Config {
                    key: key.into(),
                    reason: "frame name is empty".into(),
                });
            }
        }
        if self.map == self.odom || self.map == self.base_link || self.odom == self.base_link {
            return Err(Error::Config {
                key: "map_frame/odom_frame/base_link_frame".into(),
                reason: format!(
                    "frames must be distinct (map `{}`, odom `{}`, base_link `{}`)",
                    self.map, self.odom, self.base_link
                ),
            });
        }
        if self.world != self.map && self.world != self.odom {
            return Err(Error::Config {
                key: "world_frame".into(),
                reason: format!(
                    "`{}` is neither the map frame `{}` nor the odom frame `{}`",
                    self.world, self.map, self.odom
                ),
            });
        }
        Ok(())
    }

    /// Whether the filter runs in the map frame (then it provides `map → odom`, see
    /// [`map_to_odom`]).
    pub fn world_is_map(&self) -> bool {
        self.world == self.map
    }
}

/// The `map → odom` transform a `map`-frame filter publishes (REP-105):
/// `T_map_odom = T_map_base · T_odom_base⁻¹`, where `T_odom_base` comes from the odom-frame
/// estimator (or any odometry source).
pub fn map_to_odom(map_to_base: &Isometry3<f64>, odom_to_base: &Isometry3<f64>) -> Isometry3<f64> {
    map_to_base * odom_to_base.inverse()
}

/// A static transform `parent → child`: a point `p_child` in the child frame is
/// `transform · p_child` in the parent frame.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(deny_unknown_fields)
)]
pub struct StaticTransform {
    /// Parent frame.
    pub parent: String,
    /// Child frame.
    pub child: String,
    /// Pose of the child frame in the parent frame.
    pub transform: Isometry3<f64>,
}

impl StaticTransform {
    /// A transform from a translation (m) and roll, pitch, yaw (rad, `Rz(yaw)·Ry(pitch)·Rx(roll)`).
    pub fn from_xyz_rpy(parent: &str, child: &str, xyz: [f64; 3], rpy: [f64; 3]) -> Result<Self> {
        if xyz.iter().chain(rpy.iter()).any(|v| !v.is_finite()) {
            return Err(Error::Config {
                key: format!("static transform {parent} → {child}"),
                reason: "translation and angles must be finite".into(),
            });
        }
        Ok(Self {
            parent: parent.into(),
            child: child.into(),
            transform: Isometry3::from_parts(
                Translation3::new(xyz[0], xyz[1], xyz[2]),
                UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
            ),
        })
    }
}

/// Looks up `parent → child` through a chain of static transforms (in either direction).
/// Identity when both names are equal.
pub fn lookup(transforms: &[StaticTransform], parent: &str, child: &str) -> Result<Isometry3<f64>> {
    if parent == child {
        return Ok(Isometry3::identity());
    }
    // Breadth-first search over frames; set-up time only.
    let mut frontier: Vec<(String, Isometry3<f64>)> =
        vec![(parent.to_string(), Isometry3::identity())];
    let mut seen: Vec<String> = vec![parent.to_string()];
    while let Some((frame, pose)) = frontier.pop() {
        for t in transforms {
            let next = if t.parent == frame {
                Some((t.child.clone(), pose * t.transform))
            } else if t.child == frame {
                Some((t.parent.clone(), pose * t.transform.inverse()))
            } else {
                None
            };
            if let Some((name, p)) = next {
                if name == child {
                    return Ok(p);
                }
                if !seen.contains(&name) {
                    seen.push(name.clone());
                    frontier.insert(0, (name, p));
                }
            }
        }
    }
    Err(Error::MissingTransform {
        parent: parent.into(),
        child: child.into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn lookup_chains_and_inverts() {
        let a =
            StaticTransform::from_xyz_rpy("base_link", "mast", [0.0, 0.0, 1.0], [0.0, 0.0, 0.5])
                .unwrap();
        let b =
            StaticTransform::from_xyz_rpy("mast", "imu", [1.0, 0.0, 0.0], [0.2, 0.0, 0.0]).unwrap();
        let ts = [a.clone(), b.clone()];
        let t = lookup(&ts, "base_link", "imu").unwrap();
        let expect = a.transform * b.transform;
        assert!((t.to_homogeneous() - expect.to_homogeneous()).abs().max() < 1e-12);
        let back = lookup(&ts, "imu", "base_link").unwrap();
        assert!(
            (back.to_homogeneous() - expect.inverse().to_homogeneous())
                .abs()
                .max()
                < 1e-12
        );
        assert!(lookup(&ts, "base_link", "gps").is_err());
    }

    #[test]
    fn map_to_odom_composes() {
        let odom_base = Isometry3::new(Vector3::new(1.0, 2.0, 0.0), Vector3::new(0.0, 0.0, 0.3));
        let map_odom = Isometry3::new(Vector3::new(-5.0, 0.5, 0.0), Vector3::new(0.0, 0.0, -1.0));
        let map_base = map_odom * odom_base;
        let got = map_to_odom(&map_base, &odom_base);
        assert!(
            (got.to_homogeneous() - map_odom.to_homogeneous())
                .abs()
                .max()
                < 1e-12
        );
    }

    #[test]
    fn frames_validation() {
        assert!(Frames::default().validate().is_ok());
        let f = Frames {
            world: "earth".into(),
            ..Frames::default()
        };
        assert!(f.validate().is_err());
    }
}
