//! Loader for EuRoC / Kalibr camera `sensor.yaml` files.

use super::{Camera, Equidistant, Intrinsics, PinholeCamera, RadialTangential};
use crate::error::CalibrationError;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use serde::Deserialize;
use std::path::Path;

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
    let doc: SensorYaml = crate::yaml::parse(text)
        .map_err(CalibrationError::Yaml)?
        .ok_or_else(|| CalibrationError::Yaml("empty document".into()))?;

    let model = required(doc.camera_model.as_deref(), "camera_model")?;
    if model != "pinhole" {
        return Err(CalibrationError::Unsupported {
            field: "camera_model",
            value: model.to_string(),
            supported: "pinhole",
        });
    }
    let k = float_list(doc.intrinsics.as_deref(), "intrinsics")?;
    let [fx, fy, cx, cy] = fixed::<4>(k, "intrinsics")?;
    let intrinsics = Intrinsics::new(fx, fy, cx, cy)?;
    let res = float_list(doc.resolution.as_deref(), "resolution")?;
    let [w, h] = fixed::<2>(res, "resolution")?;
    let (width, height) = (pixel_count(w)?, pixel_count(h)?);
    let coeffs = float_list(
        doc.distortion_coefficients.as_deref(),
        "distortion_coefficients",
    )?;
    let distortion_model = required(doc.distortion_model.as_deref(), "distortion_model")?;
    let camera = match distortion_model {
        "radial-tangential" | "radtan" | "plumb_bob" => {
            let d = match *coeffs {
                [k1, k2, p1, p2] => RadialTangential::new(k1, k2, p1, p2)?,
                [k1, k2, p1, p2, k3] => RadialTangential::with_k3(k1, k2, p1, p2, k3)?,
                _ => {
                    return Err(CalibrationError::BadField {
                        field: "distortion_coefficients",
                        reason: format!(
                            "radial-tangential needs 4 or 5 coefficients, got {}",
                            coeffs.len()
                        ),
                    });
                }
            };
            Camera::RadialTangential(PinholeCamera::new(intrinsics, d, width, height)?)
        }
        "equidistant" | "fisheye" => {
            let d = Equidistant::new(fixed::<4>(coeffs, "distortion_coefficients")?)?;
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
    let t_body_sensor = transform(doc.t_bs.as_ref())?;
    let rate_hz = match doc.rate_hz {
        None => 0.0,
        Some(r) if r.is_finite() => r,
        Some(r) => {
            return Err(CalibrationError::BadField {
                field: "rate_hz",
                reason: format!("{r} is not a finite number"),
            });
        }
    };
    Ok(EurocCamera {
        camera,
        t_body_sensor,
        rate_hz,
    })
}

/// The fields of a EuRoC / Kalibr camera `sensor.yaml` this loader reads (the others, such as
/// `sensor_type` and `comment`, are ignored); missing ones are reported by name.
#[derive(Debug, Deserialize)]
struct SensorYaml {
    camera_model: Option<String>,
    intrinsics: Option<Vec<f64>>,
    resolution: Option<Vec<f64>>,
    distortion_model: Option<String>,
    distortion_coefficients: Option<Vec<f64>>,
    #[serde(rename = "T_BS")]
    t_bs: Option<MatrixYaml>,
    rate_hz: Option<f64>,
}

/// An OpenCV/Kalibr matrix map: `{rows, cols, data}` (only `data` is read).
#[derive(Debug, Deserialize)]
struct MatrixYaml {
    data: Option<Vec<f64>>,
}

fn required<'a>(v: Option<&'a str>, field: &'static str) -> Result<&'a str, CalibrationError> {
    v.ok_or(CalibrationError::MissingField(field))
}

fn float_list<'a>(
    v: Option<&'a [f64]>,
    field: &'static str,
) -> Result<&'a [f64], CalibrationError> {
    let items = v.ok_or(CalibrationError::MissingField(field))?;
    match items.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(CalibrationError::BadField {
            field,
            reason: format!("element {i} is not a finite number"),
        }),
        None => Ok(items),
    }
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

fn transform(t_bs: Option<&MatrixYaml>) -> Result<Isometry3<f64>, CalibrationError> {
    const FIELD: &str = "T_BS";
    let node = t_bs.ok_or(CalibrationError::MissingField(FIELD))?;
    let data = float_list(node.data.as_deref(), "T_BS.data")?;
    let m = fixed::<16>(data, FIELD)?;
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
