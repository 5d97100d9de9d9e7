//! Encoder counters of a fixed bit width and their wraparound.

use crate::{Error, Wheel};

/// The width of the hardware counter that produces the cumulative counts.
///
/// An `n`-bit counter wraps modulo 2ⁿ. The delta between two readings is taken modulo 2ⁿ and
/// read as a signed number in `[-2ⁿ⁻¹, 2ⁿ⁻¹)`, so a counter that wraps forwards or backwards
/// between two samples gives the true small delta. This is correct as long as a wheel moves
/// fewer than 2ⁿ⁻¹ ticks between two samples (32 767 ticks ≈ 556 m on the paper's vehicle
/// for a 16-bit counter).
///
/// Raw counts may be given as the counter's unsigned value (`0..2ⁿ`) or as its two's-complement
/// signed value (`-2ⁿ⁻¹..2ⁿ⁻¹`); both denote the same residue.
///
/// With the `serde` feature it is written as its number of bits, checked when read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(try_from = "u32", into = "u32"))]
pub struct CounterWidth {
    bits: u32,
    /// Smallest accepted raw count, −2ⁿ⁻¹.
    low: i64,
    /// Largest accepted raw count, 2ⁿ − 1 (capped at `i64::MAX`).
    high: i64,
}

impl CounterWidth {
    /// A 16-bit counter (e.g. an AVR timer or a `uint16_t` in firmware).
    pub const BITS_16: Self = Self::of(16);
    /// A 32-bit counter (e.g. an `int32_t` in firmware).
    pub const BITS_32: Self = Self::of(32);
    /// A 64-bit counter: in practice never wraps.
    pub const BITS_64: Self = Self::of(64);

    /// The counter of `bits` ∈ 2..=64 bits (checked by the callers).
    const fn of(bits: u32) -> Self {
        Self {
            bits,
            low: i64::MIN >> (64 - bits),
            high: if bits >= 63 {
                i64::MAX
            } else {
                (1i64 << bits) - 1
            },
        }
    }

    /// A counter of `bits` bits, 2 to 64 (a 1-bit counter cannot tell forwards from back).
    ///
    /// # Errors
    /// [`Error::InvalidCounterWidth`] outside 2..=64.
    pub fn new(bits: u32) -> Result<Self, Error> {
        if (2..=64).contains(&bits) {
            Ok(Self::of(bits))
        } else {
            Err(Error::InvalidCounterWidth { bits })
        }
    }

    /// The width in bits.
    pub fn bits(&self) -> u32 {
        self.bits
    }

    /// Checks that `count` can be a reading of this counter (unsigned or signed form).
    ///
    /// # Errors
    /// [`Error::CountOutOfRange`] when it cannot.
    pub fn check(&self, wheel: Wheel, count: i64) -> Result<(), Error> {
        if (self.low..=self.high).contains(&count) {
            Ok(())
        } else {
            Err(Error::CountOutOfRange {
                wheel,
                count,
                bits: self.bits,
            })
        }
    }

    /// The signed delta `new − old` modulo 2ⁿ, in `[-2ⁿ⁻¹, 2ⁿ⁻¹)`.
    ///
    /// Both readings are assumed to have passed [`CounterWidth::check`].
    pub fn delta(&self, old: i64, new: i64) -> i64 {
        // The difference modulo 2⁶⁴, then its low `bits` bits sign-extended: the residue
        // modulo 2ⁿ in [-2ⁿ⁻¹, 2ⁿ⁻¹).
        let shift = 64 - self.bits;
        (new.wrapping_sub(old) << shift) >> shift
    }
}

impl Default for CounterWidth {
    /// 32 bits.
    fn default() -> Self {
        Self::BITS_32
    }
}

impl TryFrom<u32> for CounterWidth {
    type Error = Error;

    /// [`CounterWidth::new`].
    fn try_from(bits: u32) -> Result<Self, Error> {
        Self::new(bits)
    }
}

impl From<CounterWidth> for u32 {
    fn from(c: CounterWidth) -> Self {
        c.bits()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_forward_and_backward_in_16_bits() {
        let c = CounterWidth::BITS_16;
        assert_eq!(c.delta(65_530, 4), 10);
        assert_eq!(c.delta(4, 65_530), -10);
        // The signed form denotes the same residue as the unsigned one.
        assert_eq!(c.delta(-6, 4), 10);
        assert_eq!(c.delta(32_767, -32_768), 1);
    }

    #[test]
    fn sixty_four_bits_wrap_like_i64() {
        let c = CounterWidth::BITS_64;
        assert_eq!(c.delta(i64::MAX, i64::MIN), 1);
        assert_eq!(c.delta(i64::MIN, i64::MAX), -1);
        assert_eq!(c.delta(0, i64::MIN), i64::MIN);
    }

    #[test]
    fn rejects_out_of_range_counts_and_widths() {
        let c = CounterWidth::BITS_16;
        assert!(c.check(Wheel::Left, 65_535).is_ok());
        assert!(c.check(Wheel::Left, -32_768).is_ok());
        assert!(c.check(Wheel::Right, 65_536).is_err());
        assert!(c.check(Wheel::Right, -32_769).is_err());
        assert!(CounterWidth::new(0).is_err());
        assert!(CounterWidth::new(65).is_err());
        let c63 = CounterWidth::new(63).unwrap();
        assert!(c63.check(Wheel::Left, i64::MAX).is_ok());
        assert!(c63.check(Wheel::Left, i64::MIN / 2).is_ok());
        assert!(c63.check(Wheel::Left, i64::MIN / 2 - 1).is_err());
        assert!(CounterWidth::new(1).is_err());
        let c2 = CounterWidth::new(2).unwrap();
        assert!(c2.check(Wheel::Left, -2).is_ok() && c2.check(Wheel::Left, 3).is_ok());
        assert!(c2.check(Wheel::Left, 4).is_err() && c2.check(Wheel::Left, -3).is_err());
        assert_eq!(c2.delta(3, 0), 1);
        assert!(CounterWidth::BITS_64.check(Wheel::Left, i64::MIN).is_ok());
    }
}
