//! The 15-D state: layout, types and angle wrapping.
//!
//! `x = [x y z roll pitch yaw | vx vy vz vroll vpitch vyaw | ax ay az]`: position and Euler angles
//! (ZYX, `R = Rz(yaw)·Ry(pitch)·Rx(roll)`) in the world frame, linear and angular velocity and
//! linear acceleration in the body frame (`base_link`). SI units, radians (REP-103).

use nalgebra::{SMatrix, SVector};

/// Number of state variables.
pub const STATE_SIZE: usize = 15;

/// The state vector `x` (see the [module docs](self) for the layout).
pub type StateVector = SVector<f64, STATE_SIZE>;

/// A 15×15 matrix: the state covariance `P`, the process noise `Q`, a Jacobian.
pub type StateMatrix = SMatrix<f64, STATE_SIZE, STATE_SIZE>;

/// Index of each state variable in [`StateVector`] (robot_localization's `StateMembers`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(usize)]
pub enum StateIndex {
    /// Position x in the world frame (m).
    X = 0,
    /// Position y in the world frame (m).
    Y,
    /// Position z in the world frame (m).
    Z,
    /// Roll, rotation about x (rad).
    Roll,
    /// Pitch, rotation about y (rad).
    Pitch,
    /// Yaw, rotation about z (rad).
    Yaw,
    /// Body-frame linear velocity x (m/s).
    Vx,
    /// Body-frame linear velocity y (m/s).
    Vy,
    /// Body-frame linear velocity z (m/s).
    Vz,
    /// Body-frame angular velocity about x (rad/s).
    Vroll,
    /// Body-frame angular velocity about y (rad/s).
    Vpitch,
    /// Body-frame angular velocity about z (rad/s).
    Vyaw,
    /// Body-frame linear acceleration x (m/s²).
    Ax,
    /// Body-frame linear acceleration y (m/s²).
    Ay,
    /// Body-frame linear acceleration z (m/s²).
    Az,
}

impl StateIndex {
    /// All indices in state order.
    pub const ALL: [StateIndex; STATE_SIZE] = [
        Self::X,
        Self::Y,
        Self::Z,
        Self::Roll,
        Self::Pitch,
        Self::Yaw,
        Self::Vx,
        Self::Vy,
        Self::Vz,
        Self::Vroll,
        Self::Vpitch,
        Self::Vyaw,
        Self::Ax,
        Self::Ay,
        Self::Az,
    ];

    /// Position of this variable in the state vector.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Whether this variable is an angle (wrapped to (−π, π]).
    pub const fn is_angle(self) -> bool {
        matches!(self, Self::Roll | Self::Pitch | Self::Yaw)
    }
}

/// First index of the position block (x, y, z).
pub const POSITION: usize = 0;
/// First index of the orientation block (roll, pitch, yaw).
pub const ORIENTATION: usize = 3;
/// First index of the linear velocity block (vx, vy, vz).
pub const LINEAR_VELOCITY: usize = 6;
/// First index of the angular velocity block (vroll, vpitch, vyaw).
pub const ANGULAR_VELOCITY: usize = 9;
/// First index of the linear acceleration block (ax, ay, az).
pub const LINEAR_ACCELERATION: usize = 12;

/// Which state variables a measurement or sensor touches: robot_localization's 15-flag vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct StateMask(pub [bool; STATE_SIZE]);

impl StateMask {
    /// No variable.
    pub const NONE: StateMask = StateMask([false; STATE_SIZE]);
    /// Every variable.
    pub const ALL: StateMask = StateMask([true; STATE_SIZE]);

    /// A mask with the given variables set.
    pub fn of(indices: &[StateIndex]) -> Self {
        let mut mask = Self::NONE;
        for &i in indices {
            mask.0[i.index()] = true;
        }
        mask
    }

    /// Whether variable `i` is set.
    pub fn contains(&self, i: usize) -> bool {
        self.0.get(i).copied().unwrap_or(false)
    }

    /// Sets or clears variable `i` (ignored when `i` ≥ 15).
    pub fn set(&mut self, i: usize, on: bool) {
        if let Some(flag) = self.0.get_mut(i) {
            *flag = on;
        }
    }

    /// Number of variables set.
    pub fn count(&self) -> usize {
        self.0.iter().filter(|&&f| f).count()
    }

    /// Whether no variable is set.
    pub fn is_empty(&self) -> bool {
        self.count() == 0
    }

    /// The three flags of the block starting at `start`.
    pub fn block(&self, start: usize) -> [bool; 3] {
        [
            self.contains(start),
            self.contains(start + 1),
            self.contains(start + 2),
        ]
    }

    /// Replaces the three flags of the block starting at `start`.
    pub fn set_block(&mut self, start: usize, flags: [bool; 3]) {
        for (k, f) in flags.into_iter().enumerate() {
            self.set(start + k, f);
        }
    }

    /// The flags set in both masks.
    pub fn and(&self, other: &StateMask) -> StateMask {
        let mut out = *self;
        for (o, b) in out.0.iter_mut().zip(other.0) {
            *o = *o && b;
        }
        out
    }

    /// Only the flags of the blocks starting at the given indices (3 flags each).
    pub fn only_blocks(&self, starts: &[usize]) -> StateMask {
        let mut out = StateMask::NONE;
        for &s in starts {
            out.set_block(s, self.block(s));
        }
        out
    }
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if a > -PI && a <= PI {
        return a;
    }
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI { w + TAU } else { w }
}

/// Wraps roll, pitch and yaw of a state vector to (−π, π].
pub fn wrap_state_angles(x: &mut StateVector) {
    for i in ORIENTATION..ORIENTATION + 3 {
        x[i] = wrap_angle(x[i]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrap_angle_range() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(-7.0 * PI) - PI).abs() < 1e-12);
        assert_eq!(wrap_angle(0.3), 0.3);
    }

    #[test]
    fn mask_blocks() {
        let m = StateMask::of(&[StateIndex::Vx, StateIndex::Vyaw]);
        assert_eq!(m.block(LINEAR_VELOCITY), [true, false, false]);
        assert_eq!(m.block(ANGULAR_VELOCITY), [false, false, true]);
        assert_eq!(m.count(), 2);
        assert!(!m.contains(99));
    }
}
