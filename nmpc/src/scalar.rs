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

/// A hyper-dual number `re + a·ε₁ + b·ε₂ + ab·ε₁ε₂` with `ε₁² = ε₂² = 0`: evaluating a
/// function on `x + ε₁ e_i + ε₂ e_j` gives the second derivative `∂²f/∂x_i∂x_j` exactly in the
/// `ab` part (used for the Hessian of the Lagrangian, [`crate::Model::weighted_hessian`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct HyperDual {
    pub(crate) re: f64,
    pub(crate) a: f64,
    pub(crate) b: f64,
    pub(crate) ab: f64,
}

impl HyperDual {
    pub(crate) const fn new(re: f64, a: f64, b: f64, ab: f64) -> Self {
        Self { re, a, b, ab }
    }
    /// `g(re)` with first derivative `d1 = g'(re)` and second `d2 = g''(re)` (chain rule).
    fn chain(self, g: f64, d1: f64, d2: f64) -> Self {
        HyperDual::new(
            g,
            d1 * self.a,
            d1 * self.b,
            d1 * self.ab + d2 * self.a * self.b,
        )
    }
}

impl Add for HyperDual {
    type Output = HyperDual;
    fn add(self, o: HyperDual) -> HyperDual {
        HyperDual::new(self.re + o.re, self.a + o.a, self.b + o.b, self.ab + o.ab)
    }
}
impl Sub for HyperDual {
    type Output = HyperDual;
    fn sub(self, o: HyperDual) -> HyperDual {
        HyperDual::new(self.re - o.re, self.a - o.a, self.b - o.b, self.ab - o.ab)
    }
}
impl Mul for HyperDual {
    type Output = HyperDual;
    fn mul(self, o: HyperDual) -> HyperDual {
        HyperDual::new(
            self.re * o.re,
            self.a * o.re + self.re * o.a,
            self.b * o.re + self.re * o.b,
            self.ab * o.re + self.a * o.b + self.b * o.a + self.re * o.ab,
        )
    }
}
impl Div for HyperDual {
    type Output = HyperDual;
    fn div(self, o: HyperDual) -> HyperDual {
        let inv = 1.0 / o.re;
        let r = o.chain(inv, -inv * inv, 2.0 * inv * inv * inv);
        self * r
    }
}
impl Neg for HyperDual {
    type Output = HyperDual;
    fn neg(self) -> HyperDual {
        HyperDual::new(-self.re, -self.a, -self.b, -self.ab)
    }
}

impl Scalar for HyperDual {
    fn cst(value: f64) -> Self {
        HyperDual::new(value, 0.0, 0.0, 0.0)
    }
    fn value(self) -> f64 {
        self.re
    }
    fn sin(self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain(s, c, -s)
    }
    fn cos(self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain(c, -s, -c)
    }
    fn tan(self) -> Self {
        let t = self.re.tan();
        let d1 = 1.0 + t * t;
        self.chain(t, d1, 2.0 * t * d1)
    }
    fn sqrt(self) -> Self {
        let s = self.re.sqrt();
        self.chain(s, 0.5 / s, -0.25 / (s * self.re))
    }
    fn exp(self) -> Self {
        let e = self.re.exp();
        self.chain(e, e, e)
    }
    fn atan(self) -> Self {
        let d = 1.0 / (1.0 + self.re * self.re);
        self.chain(self.re.atan(), d, -2.0 * self.re * d * d)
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

    #[test]
    fn hyper_dual_second_derivatives_match_closed_forms() {
        // f(x, y) = sin(x y) / exp(x) + atan(tan(x)) y − sqrt(x) at (0.7, 1.3): ∂²f/∂x∂y and
        // ∂²f/∂x² against the closed forms.
        let f =
            |x: HyperDual, y: HyperDual| (x * y).sin() / x.exp() + x.tan().atan() * y - x.sqrt();
        let (x, y) = (0.7_f64, 1.3_f64);
        let fxy = f(
            HyperDual::new(x, 1.0, 0.0, 0.0),
            HyperDual::new(y, 0.0, 1.0, 0.0),
        )
        .ab;
        let fxx = f(HyperDual::new(x, 1.0, 1.0, 0.0), HyperDual::cst(y)).ab;
        let e = (-x).exp();
        let (s, c) = (x * y).sin_cos();
        let want_xy = e * (c - x * y * s) - e * x * c + 1.0;
        let want_xx = e * (-y * y * s) - 2.0 * e * y * c + e * s + 0.25 * x.powf(-1.5);
        assert!((fxy - want_xy).abs() < 1e-13, "{fxy} vs {want_xy}");
        assert!((fxx - want_xx).abs() < 1e-13, "{fxx} vs {want_xx}");
    }
}
