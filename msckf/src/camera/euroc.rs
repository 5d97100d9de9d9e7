//! Loader for EuRoC / Kalibr camera `sensor.yaml` files.

use super::{Camera, Equidistant, Intrinsics, PinholeCamera, RadialTangential};
use crate::error::CalibrationError;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use std::path::Path;
use yaml_rust2::Yaml;

/// A camera from a EuRoC `sensor.yaml`: the model and its pose in the body (IMU) frame.
#[derive(Debug, Clone, PartialEq)]
pub struct EurocCamera {
    /// The camera model.
    pub camera: Camera,
    /// `T_BS`: maps points from the sensor (camera) frame to the body (IMU) frame.
    pub t_body_sensor: Isometry3<f64>,
    /// Frame rate, Hz.
    pub rate_hz: f64,
}

/// Reads and parses a EuRoC camera `sensor.yaml`.
///
/// # Errors
/// [`CalibrationError::Io`] when the file cannot be read, otherwise as [`parse_euroc_camera`].
pub fn load_euroc_camera(path: impl AsRef<Path>) -> Result<EurocCamera, CalibrationError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Io {
        path: path.display().to_string(),
        source,
    })?;
    parse_euroc_camera(&text)
}

/// Parses the text of a EuRoC camera `sensor.yaml` (`camera_model: pinhole`, distortion
/// `radial-tangential` with 4 or 5 coefficients or `equidistant` with 4).
///
/// The OpenCV-style `%YAML:1.0` first line is accepted. The rotation of `T_BS` must be
/// orthonormal to 1e-6; it is re-orthonormalised.
///
/// # Errors
/// [`CalibrationError::Yaml`] for malformed YAML, [`CalibrationError::MissingField`],
/// [`CalibrationError::BadField`], [`CalibrationError::Unsupported`] and
/// [`CalibrationError::Camera`] for missing, malformed or invalid values.
pub fn parse_euroc_camera(text: &str) -> Result<EurocCamera, CalibrationError> {
    let docs = crate::yaml::load(text).map_err(CalibrationError::Yaml)?;
    let doc = docs
        .first()
        .ok_or_else(|| CalibrationError::Yaml("empty document".into()))?;

    let model = string_field(doc, "camera_model")?;
    if model != "pinhole" {
        return Err(CalibrationError::Unsupported {
            field: "camera_model",
            value: model.to_string(),
            supported: "pinhole",
        });
    }
    let k = float_list(doc, "intrinsics")?;
    let [fx, fy, cx, cy] = fixed::<4>(&k, "intrinsics")?;
    let intrinsics = Intrinsics::new(fx, fy, cx, cy)?;
    let res = float_list(doc, "resolution")?;
    let [w, h] = fixed::<2>(&res, "resolution")?;
    let (width, height) = (pixel_count(w)?, pixel_count(h)?);
    let coeffs = float_list(doc, "distortion_coefficients")?;
    let distortion_model = string_field(doc, "distortion_model")?;
    let camera = match distortion_model {
        "radial-tangential" | "radtan" | "plumb_bob" => {
            let d = match coeffs.len() {
                4 => RadialTangential::new(coeffs[0], coeffs[1], coeffs[2], coeffs[3])?,
                5 => RadialTangential::with_k3(
                    coeffs[0], coeffs[1], coeffs[2], coeffs[3], coeffs[4],
                )?,
                n => {
                    return Err(CalibrationError::BadField {
                        field: "distortion_coefficients",
                        reason: format!("radial-tangential needs 4 or 5 coefficients, got {n}"),
                    });
                }
            };
            Camera::RadialTangential(PinholeCamera::new(intrinsics, d, width, height)?)
        }
        "equidistant" | "fisheye" => {
            let d = Equidistant::new(fixed::<4>(&coeffs, "distortion_coefficients")?)?;
            Camera::Equidistant(PinholeCamera::new(intrinsics, d, width, height)?)
        }
        other => {
            return Err(CalibrationError::Unsupported {
                field: "distortion_model",
                value: other.to_string(),
                supported: "radial-tangential, equidistant",
            });
        }
    };
    let t_body_sensor = transform(doc)?;
    let rate_hz = match &doc["rate_hz"] {
        Yaml::BadValue => 0.0,
        v => number(v).ok_or_else(|| CalibrationError::BadField {
            field: "rate_hz",
            reason: "not a number".into(),
        })?,
    };
    Ok(EurocCamera {
        camera,
        t_body_sensor,
        rate_hz,
    })
}

fn string_field<'a>(doc: &'a Yaml, field: &'static str) -> Result<&'a str, CalibrationError> {
    match &doc[field] {
        Yaml::BadValue => Err(CalibrationError::MissingField(field)),
        v => v.as_str().ok_or_else(|| CalibrationError::BadField {
            field,
            reason: "not a string".into(),
        }),
    }
}

fn number(v: &Yaml) -> Option<f64> {
    match v {
        Yaml::Real(_) => v.as_f64(),
        Yaml::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

fn float_list_of(v: &Yaml, field: &'static str) -> Result<Vec<f64>, CalibrationError> {
    let items = match v {
        Yaml::BadValue => return Err(CalibrationError::MissingField(field)),
        Yaml::Array(items) => items,
        _ => {
            return Err(CalibrationError::BadField {
                field,
                reason: "not a list".into(),
            });
        }
    };
    items
        .iter()
        .enumerate()
        .map(|(i, item)| match number(item) {
            Some(x) if x.is_finite() => Ok(x),
            _ => Err(CalibrationError::BadField {
                field,
                reason: format!("element {i} is not a finite number"),
            }),
        })
        .collect()
}

fn float_list(doc: &Yaml, field: &'static str) -> Result<Vec<f64>, CalibrationError> {
    float_list_of(&doc[field], field)
}

fn fixed<const N: usize>(v: &[f64], field: &'static str) -> Result<[f64; N], CalibrationError> {
    v.try_into().map_err(|_| CalibrationError::BadField {
        field,
        reason: format!("expected {N} numbers, got {}", v.len()),
    })
}

fn pixel_count(v: f64) -> Result<u32, CalibrationError> {
    if v >= 1.0 && v <= f64::from(u32::MAX) && v.fract() == 0.0 {
        Ok(v as u32)
    } else {
        Err(CalibrationError::BadField {
            field: "resolution",
            reason: format!("{v} is not a positive whole number of pixels"),
        })
    }
}

fn transform(doc: &Yaml) -> Result<Isometry3<f64>, CalibrationError> {
    const FIELD: &str = "T_BS";
    let node = &doc[FIELD];
    if let Yaml::BadValue = node {
        return Err(CalibrationError::MissingField(FIELD));
    }
    let data = float_list_of(&node["data"], "T_BS.data")?;
    let m = fixed::<16>(&data, FIELD)?;
    let bad = |reason: String| CalibrationError::BadField {
        field: FIELD,
        reason,
    };
    if m[12..16] != [0.0, 0.0, 0.0, 1.0] {
        return Err(bad("the last row must be [0, 0, 0, 1]".into()));
    }
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let ortho = (r.transpose() * r - Matrix3::identity()).abs().max();
    if ortho > 1e-6 || r.determinant() <= 0.0 {
        return Err(bad(format!(
            "the rotation block is not a rotation (‖RᵀR − I‖max = {ortho:.3e}, det = {:.6})",
            r.determinant()
        )));
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_eps(
        &r,
        1e-12,
        100,
        Rotation3::identity(),
    ));
    Ok(Isometry3::from_parts(
        Translation3::new(m[3], m[7], m[11]),
        rotation,
    ))
}
