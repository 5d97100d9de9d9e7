//! Conversions between the generic scalar and `f64` (timestamps and error reports are `f64`),
//! and the range checks of configuration values.

use nalgebra::RealField;

use crate::Error;

/// Converts an `f64` into the scalar type.
pub(crate) fn to_scalar<T: RealField + Copy>(v: f64) -> T {
    nalgebra::convert(v)
}

/// Converts the scalar type into `f64` (for reports and checks).
pub(crate) fn to_f64<T: RealField + Copy>(v: T) -> f64 {
    nalgebra::try_convert(v).unwrap_or(f64::NAN)
}

/// `value` if it is finite and greater than zero.
pub(crate) fn positive_finite<T: RealField + Copy>(
    parameter: &'static str,
    value: T,
) -> Result<T, Error> {
    checked(parameter, value, false)
}

/// `value` if it is finite and not negative.
pub(crate) fn non_negative_finite<T: RealField + Copy>(
    parameter: &'static str,
    value: T,
) -> Result<T, Error> {
    checked(parameter, value, true)
}

fn checked<T: RealField + Copy>(
    parameter: &'static str,
    value: T,
    zero_allowed: bool,
) -> Result<T, Error> {
    let v = to_f64(value);
    let reason = if !v.is_finite() {
        "must be finite"
    } else if v < 0.0 || (v == 0.0 && !zero_allowed) {
        if zero_allowed {
            "must not be negative"
        } else {
            "must be greater than zero"
        }
    } else {
        return Ok(value);
    };
    Err(Error::InvalidParameter {
        parameter,
        value: v,
        reason,
    })
}
