//! Conversions between the generic scalar and `f64` (timestamps and error reports are `f64`).

use nalgebra::RealField;

/// Converts an `f64` into the scalar type.
pub(crate) fn to_scalar<T: RealField + Copy>(v: f64) -> T {
    nalgebra::convert(v)
}

/// Converts the scalar type into `f64` (for reports and checks).
pub(crate) fn to_f64<T: RealField + Copy>(v: T) -> f64 {
    nalgebra::try_convert(v).unwrap_or(f64::NAN)
}
