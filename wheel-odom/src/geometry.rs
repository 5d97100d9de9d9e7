//! Wheel and encoder geometry.

use nalgebra::RealField;

use crate::Error;
use crate::scalar::{positive_finite, to_f64, to_scalar};

/// The five numbers of a [`Geometry`], by name, unchecked: fill them in and convert with
/// [`Geometry::try_from`], which validates them.
///
/// ```
/// use wheel_odom::{Geometry, GeometryParams};
///
/// let geometry = Geometry::try_from(GeometryParams {
///     left_radius: 0.27,
///     right_radius: 0.2702,
///     ..GeometryParams::default()
/// })?;
/// assert_eq!(geometry.track_width(), 0.975);
/// # Ok::<(), wheel_odom::Error>(())
/// ```
///
/// The default is the paper's vehicle ([`Geometry::paper_vehicle`]).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct GeometryParams<T: RealField + Copy = f64> {
    /// Rolling radius of the left wheel, m.
    pub left_radius: T,
    /// Rolling radius of the right wheel, m.
    pub right_radius: T,
    /// Distance between the two wheels' contact points, m.
    pub track_width: T,
    /// Counts per revolution of the *encoder* shaft (after quadrature decoding, if any).
    pub ticks_per_rev: T,
    /// Encoder revolutions per wheel revolution (1 when coupled 1:1).
    pub gear_ratio: T,
}

impl<T: RealField + Copy> Default for GeometryParams<T> {
    fn default() -> Self {
        Geometry::paper_vehicle().params()
    }
}

/// The geometry of two incremental encoders on the two wheels of a differential axle.
///
/// | field | unit | meaning |
/// |---|---|---|
/// | `left_radius`, `right_radius` | m | rolling radius of each wheel |
/// | `track_width` | m | distance between the two wheels' contact points |
/// | `ticks_per_rev` | ticks | counts per revolution of the *encoder* shaft (after quadrature decoding, if any) |
/// | `gear_ratio` | – | encoder revolutions per wheel revolution (1 when coupled 1:1) |
///
/// One tick of the left wheel is `2π · left_radius / (ticks_per_rev · gear_ratio)` metres
/// (the paper's eqs. 23–24 with the gear ratio added).
///
/// Construct with [`Geometry::try_from`] a [`GeometryParams`], which refuses zero, negative and
/// non-finite values; with the `serde` feature a `Geometry` deserialises from the same fields,
/// through the same check.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(
        try_from = "GeometryParams<T>",
        into = "GeometryParams<T>",
        bound(
            serialize = "T: serde::Serialize",
            deserialize = "T: serde::Deserialize<'de>"
        )
    )
)]
pub struct Geometry<T: RealField + Copy = f64> {
    left_radius: T,
    right_radius: T,
    track_width: T,
    ticks_per_rev: T,
    gear_ratio: T,
}

impl<T: RealField + Copy> TryFrom<GeometryParams<T>> for Geometry<T> {
    type Error = Error;

    /// Builds a geometry, refusing any value that is zero, negative, NaN or infinite.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first bad value, or the derived distance per tick
    /// (or heading change per tick) when that overflows or underflows.
    fn try_from(p: GeometryParams<T>) -> Result<Self, Error> {
        let g = Self {
            left_radius: positive_finite("left_radius", p.left_radius)?,
            right_radius: positive_finite("right_radius", p.right_radius)?,
            track_width: positive_finite("track_width", p.track_width)?,
            ticks_per_rev: positive_finite("ticks_per_rev", p.ticks_per_rev)?,
            gear_ratio: positive_finite("gear_ratio", p.gear_ratio)?,
        };
        // Each value can be fine on its own and the derived ones still overflow or vanish.
        for (parameter, value) in [
            ("left_metres_per_tick", g.left_metres_per_tick()),
            ("right_metres_per_tick", g.right_metres_per_tick()),
            (
                "left_metres_per_tick / track_width",
                g.left_metres_per_tick() / g.track_width,
            ),
            (
                "right_metres_per_tick / track_width",
                g.right_metres_per_tick() / g.track_width,
            ),
        ] {
            let v = to_f64(value);
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::InvalidParameter {
                    parameter,
                    value: v,
                    reason: "derived from the geometry, must be finite and greater than zero",
                });
            }
        }
        Ok(g)
    }
}

impl<T: RealField + Copy> From<Geometry<T>> for GeometryParams<T> {
    fn from(g: Geometry<T>) -> Self {
        g.params()
    }
}

impl<T: RealField + Copy> Geometry<T> {
    /// The five numbers, by name (feed them back through [`Geometry::try_from`] after a change).
    pub fn params(&self) -> GeometryParams<T> {
        GeometryParams {
            left_radius: self.left_radius,
            right_radius: self.right_radius,
            track_width: self.track_width,
            ticks_per_rev: self.ticks_per_rev,
            gear_ratio: self.gear_ratio,
        }
    }

    /// The paper's vehicle: rear wheels of 0.27 m radius, 0.975 m apart, encoders of 100 ticks
    /// per revolution coupled 1:1.
    pub fn paper_vehicle() -> Self {
        Self {
            left_radius: to_scalar(0.27),
            right_radius: to_scalar(0.27),
            track_width: to_scalar(0.975),
            ticks_per_rev: to_scalar(100.0),
            gear_ratio: T::one(),
        }
    }

    /// Rolling radius of the left wheel, m.
    pub fn left_radius(&self) -> T {
        self.left_radius
    }
    /// Rolling radius of the right wheel, m.
    pub fn right_radius(&self) -> T {
        self.right_radius
    }
    /// Distance between the wheels, m.
    pub fn track_width(&self) -> T {
        self.track_width
    }
    /// Encoder counts per encoder revolution.
    pub fn ticks_per_rev(&self) -> T {
        self.ticks_per_rev
    }
    /// Encoder revolutions per wheel revolution.
    pub fn gear_ratio(&self) -> T {
        self.gear_ratio
    }
    /// Distance rolled by the left wheel for one tick, m.
    pub fn left_metres_per_tick(&self) -> T {
        T::two_pi() * self.left_radius / (self.ticks_per_rev * self.gear_ratio)
    }
    /// Distance rolled by the right wheel for one tick, m.
    pub fn right_metres_per_tick(&self) -> T {
        T::two_pi() * self.right_radius / (self.ticks_per_rev * self.gear_ratio)
    }
}

impl<T: RealField + Copy> Default for Geometry<T> {
    /// The paper's vehicle ([`Geometry::paper_vehicle`]).
    fn default() -> Self {
        Self::paper_vehicle()
    }
}
