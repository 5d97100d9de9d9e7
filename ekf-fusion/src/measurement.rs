//! A measurement in state space, and its sanitising (shared by every [`crate::Filter`]).
//!
//! Sensor inputs ([`crate::sensor`]) are turned into a [`Measurement`]: a 15-D value vector, a
//! 15×15 covariance and a [`StateMask`] saying which entries are measured, already expressed in
//! the filter's frames (pose in the world frame, twist and acceleration in `base_link`).

use crate::linalg::is_positive_semidefinite_block;
use crate::state::{STATE_SIZE, StateMask, StateMatrix, StateVector};

/// Smallest variance a measured variable may have (robot_localization's floor, `1e-9`).
pub const VARIANCE_FLOOR: f64 = 1e-9;

/// Which Mahalanobis gate of a sensor a measurement goes through.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MeasurementKind {
    /// Position and/or orientation.
    Pose,
    /// Linear and/or angular velocity.
    Twist,
    /// Linear acceleration.
    Acceleration,
}

/// A measurement of some state variables, expressed in state space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Time of validity (s).
    pub stamp: f64,
    /// Measured values, in state order; entries outside `mask` are ignored.
    pub values: StateVector,
    /// Covariance of `values`; rows and columns outside `mask` are ignored.
    pub covariance: StateMatrix,
    /// The variables this measurement updates.
    pub mask: StateMask,
    /// Which gate of its sensor it went through.
    pub kind: MeasurementKind,
    /// Mahalanobis rejection threshold in standard deviations: rejected when
    /// `νᵀ S⁻¹ ν ≥ threshold²`. `f64::INFINITY` disables the gate.
    pub mahalanobis_threshold: f64,
}

impl Measurement {
    /// A measurement of `mask` with the given values and covariance and no gate.
    pub fn new(
        stamp: f64,
        kind: MeasurementKind,
        values: StateVector,
        covariance: StateMatrix,
        mask: StateMask,
    ) -> Self {
        Self {
            stamp,
            values,
            covariance,
            mask,
            kind,
            mahalanobis_threshold: f64::INFINITY,
        }
    }

    /// Selects the usable entries: measured, finite value, finite covariance row; floors the
    /// variances (negative → absolute value, below [`VARIANCE_FLOOR`] → the floor) as
    /// robot_localization does, and reports what it dropped and floored.
    #[inline]
    pub fn sanitize(&self) -> Sanitized {
        let mut out = Sanitized {
            selection: Selection::default(),
            values: StateVector::zeros(),
            covariance: StateMatrix::zeros(),
            dropped_non_finite: StateMask::NONE,
            floored_variance: StateMask::NONE,
            covariance_repaired: false,
        };
        let f = self.sanitize_append(&mut out.selection, &mut out.values, &mut out.covariance);
        out.dropped_non_finite = f.dropped_non_finite;
        out.floored_variance = f.floored_variance;
        out.covariance_repaired = f.covariance_repaired;
        out
    }

    /// [`Measurement::sanitize`] appended to a stack of measurements: with `o` the length of
    /// `selection` on entry, the selected indices are pushed onto `selection`, their values
    /// written to `values[o..o + m]` and their covariance block to rows and columns `o..o + m`
    /// of `covariance`. Nothing else is written (so a stack needs no zeroing).
    #[inline]
    pub(crate) fn sanitize_append(
        &self,
        selection: &mut Selection,
        values: &mut StateVector,
        covariance: &mut StateMatrix,
    ) -> Findings {
        let mut out = Findings {
            dropped_non_finite: StateMask::NONE,
            floored_variance: StateMask::NONE,
            covariance_repaired: false,
        };
        let c = &self.covariance;
        // Candidates: measured, with a finite value and variance.
        let mut candidates = [0usize; STATE_SIZE];
        let mut n = 0;
        for (i, &measured) in self.mask.0.iter().enumerate() {
            if !measured {
                continue;
            }
            if self.values[i].is_finite() && c[(i, i)].is_finite() {
                candidates[n] = i;
                n += 1;
            } else {
                out.dropped_non_finite.0[i] = true;
            }
        }
        // A non-finite cross-covariance between two candidates drops both.
        let mut bad = [false; STATE_SIZE];
        for a in 0..n {
            for b in (a + 1)..n {
                let (i, j) = (candidates[a], candidates[b]);
                if !(c[(i, j)].is_finite() && c[(j, i)].is_finite()) {
                    bad[a] = true;
                    bad[b] = true;
                }
            }
        }
        let o = selection.len();
        for (&i, &bad) in candidates[..n].iter().zip(&bad) {
            if bad {
                out.dropped_non_finite.0[i] = true;
            } else {
                selection.push(i);
            }
        }
        // The symmetric part of the selected block, its variances floored.
        let idx = &selection.indices()[o..];
        let m = idx.len();
        let r = covariance;
        let mut diagonal = true;
        for (a, &i) in idx.iter().enumerate() {
            for (b, &j) in idx[..a].iter().enumerate() {
                let v = 0.5 * (c[(i, j)] + c[(j, i)]);
                r[(o + a, o + b)] = v;
                r[(o + b, o + a)] = v;
                diagonal &= v == 0.0;
            }
            // The off-diagonal formula on the diagonal: `c[(i, i)]`, or ∞ where it overflows.
            let v = 0.5 * (c[(i, i)] + c[(i, i)]);
            let fixed = v.abs().max(VARIANCE_FLOOR);
            r[(o + a, o + a)] = fixed;
            if fixed != v {
                out.floored_variance.0[i] = true;
            }
            values[o + a] = self.values[i];
        }
        // An indefinite covariance (e.g. a negative variance rotated into other axes) keeps only
        // its floored diagonal, which is positive definite. A diagonal block (the usual case)
        // needs no factorisation.
        if !diagonal && !is_positive_semidefinite_block(r, o, m) {
            out.covariance_repaired = true;
            for a in 0..m {
                for b in 0..m {
                    if a != b {
                        r[(o + a, o + b)] = 0.0;
                    }
                }
            }
        }
        out
    }
}

/// What sanitising one measurement dropped, floored and repaired (as in [`Sanitized`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Findings {
    pub dropped_non_finite: StateMask,
    pub floored_variance: StateMask,
    pub covariance_repaired: bool,
}

/// The ordered list of state indices a measurement updates (at most 15, no allocation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Selection {
    idx: [usize; STATE_SIZE],
    len: usize,
}

impl Selection {
    fn push(&mut self, i: usize) {
        if self.len < STATE_SIZE {
            self.idx[self.len] = i;
            self.len += 1;
        }
    }

    /// The selected state indices, ascending.
    pub fn indices(&self) -> &[usize] {
        &self.idx[..self.len]
    }

    /// Number of selected entries `m`.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is selected.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The selection as a mask.
    pub fn mask(&self) -> StateMask {
        let mut m = StateMask::NONE;
        for &i in self.indices() {
            m.set(i, true);
        }
        m
    }
}

/// A measurement reduced to its usable entries (see [`Measurement::sanitize`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sanitized {
    /// The state indices updated, in order.
    pub selection: Selection,
    /// Measured values: entry `k` belongs to state index `selection.indices()[k]`.
    pub values: StateVector,
    /// Measurement covariance `R` in its top-left `m×m` block (zeros elsewhere), floored.
    pub covariance: StateMatrix,
    /// Measured entries dropped because a value or covariance was NaN or infinite.
    pub dropped_non_finite: StateMask,
    /// Measured entries whose variance was zero, negative or below the floor.
    pub floored_variance: StateMask,
    /// The covariance block was not positive semi-definite; its off-diagonal terms were dropped.
    pub covariance_repaired: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::is_positive_semidefinite;
    use crate::state::StateIndex;

    #[test]
    fn sanitize_drops_and_floors() {
        let mut values = StateVector::zeros();
        values[StateIndex::Vy as usize] = f64::NAN;
        let mut cov = StateMatrix::identity();
        cov[(6, 6)] = -0.5;
        cov[(11, 11)] = 0.0;
        let mask = StateMask::of(&[StateIndex::Vx, StateIndex::Vy, StateIndex::Vyaw]);
        let s = Measurement::new(0.0, MeasurementKind::Twist, values, cov, mask).sanitize();
        assert_eq!(s.selection.indices(), &[6, 11]);
        assert!(s.dropped_non_finite.contains(7));
        assert_eq!(s.covariance[(0, 0)], 0.5);
        assert_eq!(s.covariance[(1, 1)], VARIANCE_FLOOR);
        assert!(s.floored_variance.contains(6) && s.floored_variance.contains(11));
    }

    /// The documented rule, evaluated literally over the whole 15 × 15 matrix: a measured
    /// entry is kept when its value and variance are finite and its covariance with every
    /// other such entry is finite both ways; the kept block is the symmetric part, variances
    /// floored, reduced to its diagonal when it is not positive semi-definite.
    fn sanitize_by_definition(m: &Measurement) -> Sanitized {
        let c = &m.covariance;
        let n = STATE_SIZE;
        let candidate =
            |i: usize| m.mask.contains(i) && m.values[i].is_finite() && c[(i, i)].is_finite();
        let mut selection = Selection::default();
        let mut dropped = StateMask::NONE;
        for i in 0..n {
            let kept = candidate(i)
                && (0..n)
                    .filter(|&j| candidate(j))
                    .all(|j| c[(i, j)].is_finite() && c[(j, i)].is_finite());
            if kept {
                selection.push(i);
            } else if m.mask.contains(i) {
                dropped.set(i, true);
            }
        }
        let idx = selection.indices();
        let k = idx.len();
        let mut r = StateMatrix::zeros();
        let mut values = StateVector::zeros();
        let mut floored = StateMask::NONE;
        for (a, &i) in idx.iter().enumerate() {
            values[a] = m.values[i];
            for (b, &j) in idx.iter().enumerate() {
                r[(a, b)] = 0.5 * (c[(i, j)] + c[(j, i)]);
            }
            let v = r[(a, a)];
            r[(a, a)] = v.abs().max(VARIANCE_FLOOR);
            floored.set(i, r[(a, a)] != v);
        }
        let diagonal = (0..k).all(|a| (0..k).all(|b| a == b || r[(a, b)] == 0.0));
        let repaired = !diagonal && !is_positive_semidefinite(&r, k);
        if repaired {
            r = StateMatrix::from_fn(|a, b| if a == b { r[(a, a)] } else { 0.0 });
        }
        Sanitized {
            selection,
            values,
            covariance: r,
            dropped_non_finite: dropped,
            floored_variance: floored,
            covariance_repaired: repaired,
        }
    }

    /// A value that is usually ordinary and sometimes NaN, infinite, zero or negative.
    fn entry() -> impl proptest::strategy::Strategy<Value = f64> {
        use proptest::prelude::*;
        prop_oneof![
            6 => -1.0..1.0f64,
            1 => Just(0.0),
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(-2.0),
        ]
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(512))]

        /// `sanitize` equals the rule evaluated literally, on measurements with non-finite,
        /// negative, asymmetric and indefinite parts (bit for bit: same selection, values,
        /// block and reports), and so does `sanitize_append` at an offset of a stack.
        #[test]
        fn sanitize_follows_its_definition(
            mask in proptest::collection::vec(proptest::bool::ANY, STATE_SIZE),
            values in proptest::collection::vec(entry(), STATE_SIZE),
            cov in proptest::collection::vec(entry(), STATE_SIZE * STATE_SIZE),
            diagonal_only in proptest::bool::ANY,
        ) {
            let mut m = Measurement::new(
                0.0,
                MeasurementKind::Twist,
                StateVector::from_column_slice(&values),
                StateMatrix::from_column_slice(&cov),
                StateMask(std::array::from_fn(|i| mask[i])),
            );
            if diagonal_only {
                m.covariance = StateMatrix::from_fn(|i, j| if i == j { cov[i * 16] } else { 0.0 });
            }
            let got = m.sanitize();
            let want = sanitize_by_definition(&m);
            proptest::prop_assert_eq!(got.selection, want.selection);
            proptest::prop_assert_eq!(got.dropped_non_finite, want.dropped_non_finite);
            proptest::prop_assert_eq!(got.floored_variance, want.floored_variance);
            proptest::prop_assert_eq!(got.covariance_repaired, want.covariance_repaired);
            proptest::prop_assert_eq!(got.values, want.values);
            // Bitwise (NaN-free: only finite entries are selected).
            proptest::prop_assert_eq!(got.covariance, want.covariance);
            // Appended to a stack at offset o: the same block at rows and columns o..o + k,
            // nothing else written.
            let k = got.selection.len();
            let o = (STATE_SIZE - k) / 2;
            let mut selection = Selection::default();
            (0..o).for_each(|i| selection.push(i));
            let (mut values, mut cov) = (StateVector::repeat(7.0), StateMatrix::repeat(7.0));
            let found = m.sanitize_append(&mut selection, &mut values, &mut cov);
            proptest::prop_assert_eq!(&selection.indices()[o..], got.selection.indices());
            proptest::prop_assert_eq!(found.dropped_non_finite, got.dropped_non_finite);
            proptest::prop_assert_eq!(found.floored_variance, got.floored_variance);
            proptest::prop_assert_eq!(found.covariance_repaired, got.covariance_repaired);
            let inside = |i: usize| (o..o + k).contains(&i);
            for i in 0..STATE_SIZE {
                let v = if inside(i) { got.values[i - o] } else { 7.0 };
                proptest::prop_assert_eq!(values[i], v);
                for j in 0..STATE_SIZE {
                    let c = if inside(i) && inside(j) { got.covariance[(i - o, j - o)] } else { 7.0 };
                    proptest::prop_assert_eq!(cov[(i, j)], c);
                }
            }
        }
    }
}
