//! Scalars that models are written in: `f64`, and dual numbers for forward-mode automatic
//! differentiation.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// The arithmetic a model's dynamics may use. Implemented by `f64` and by [`Dual`], so one generic
/// implementation of [`crate::Model::step`] gives both the value and, through dual numbers, its
/// exact derivatives.
pub trait Scalar:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// A constant (zero derivative).
    fn cst(value: f64) -> Self;
    /// The value part.
    fn value(self) -> f64;
    /// Sine.
    fn sin(self) -> Self;
    /// Cosine.
    fn cos(self) -> Self;
    /// Tangent.
    fn tan(self) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Exponential.
    fn exp(self) -> Self;
    /// Arc tangent.
    fn atan(self) -> Self;
}

impl Scalar for f64 {
    fn cst(value: f64) -> Self {
        value
    }
    fn value(self) -> f64 {
        self
    }
    fn sin(self) -> Self {
        f64::sin(self)
    }
    fn cos(self) -> Self {
        f64::cos(self)
    }
    fn tan(self) -> Self {
        f64::tan(self)
    }
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    fn exp(self) -> Self {
        f64::exp(self)
    }
    fn atan(self) -> Self {
        f64::atan(self)
    }
}

/// A dual number `re + du·ε` with `ε² = 0`: evaluating a function on `x + ε` gives `f(x)` and
/// `f'(x)` exactly (forward-mode automatic differentiation, one direction at a time).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Dual {
    /// Value.
    pub re: f64,
    /// Directional derivative.
    pub du: f64,
}

impl Dual {
    /// A dual number with value `re` and derivative `du`.
    pub const fn new(re: f64, du: f64) -> Self {
        Self { re, du }
    }
}

impl Add for Dual {
    type Output = Dual;
    fn add(self, o: Dual) -> Dual {
        Dual::new(self.re + o.re, self.du + o.du)
    }
}
impl Sub for Dual {
    type Output = Dual;
    fn sub(self, o: Dual) -> Dual {
        Dual::new(self.re - o.re, self.du - o.du)
    }
}
impl Mul for Dual {
    type Output = Dual;
    fn mul(self, o: Dual) -> Dual {
        Dual::new(self.re * o.re, self.du * o.re + self.re * o.du)
    }
}
impl Div for Dual {
    type Output = Dual;
    fn div(self, o: Dual) -> Dual {
        Dual::new(
            self.re / o.re,
            (self.du * o.re - self.re * o.du) / (o.re * o.re),
        )
    }
}
impl Neg for Dual {
    type Output = Dual;
    fn neg(self) -> Dual {
        Dual::new(-self.re, -self.du)
    }
}

impl Scalar for Dual {
    fn cst(value: f64) -> Self {
        Dual::new(value, 0.0)
    }
    fn value(self) -> f64 {
        self.re
    }
    fn sin(self) -> Self {
        Dual::new(self.re.sin(), self.du * self.re.cos())
    }
    fn cos(self) -> Self {
        Dual::new(self.re.cos(), -self.du * self.re.sin())
    }
    fn tan(self) -> Self {
        let t = self.re.tan();
        Dual::new(t, self.du * (1.0 + t * t))
    }
    fn sqrt(self) -> Self {
        let s = self.re.sqrt();
        Dual::new(s, self.du / (2.0 * s))
    }
    fn exp(self) -> Self {
        let e = self.re.exp();
        Dual::new(e, self.du * e)
    }
    fn atan(self) -> Self {
        Dual::new(self.re.atan(), self.du / (1.0 + self.re * self.re))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dual_derivatives_match_closed_forms() {
        let x = Dual::new(0.7, 1.0);
        let f = (x * x).sin() / x.exp() + x.tan().atan() - x.sqrt();
        let v = 0.7_f64;
        let df = 2.0 * v * (v * v).cos() / v.exp() - (v * v).sin() / v.exp() + 1.0 - 0.5 / v.sqrt();
        assert!((f.re - ((v * v).sin() / v.exp() + v - v.sqrt())).abs() < 1e-14);
        assert!((f.du - df).abs() < 1e-13);
    }
}
