//! The paper's car: its geometry, where its sensors sit, and the errors its wheels make.
//!
//! Frames (REP-103/105): `base_link` is the middle of the rear axle at wheel-centre height
//! (0.27 m above the floor), x forward, y left, z up. The IMU (SBG Ellipse2-N) sits at
//! `base_link`. The ZED stereo camera looks forward from the front of the car, 1.2 m above the
//! floor, pitched 5° down; its left camera `cam0` is the reference, the right one `cam1` is
//! 120 mm to its right. Camera frames: x right, y down, z forward.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use vehicle_hal::sim::{EncoderErrors, VehicleParams};

/// Height of `base_link` (the rear axle) above the floor, m: the wheel radius.
pub const AXLE_HEIGHT: f64 = 0.27;

/// Height of the camera above the floor, m.
pub const CAMERA_HEIGHT: f64 = 1.2;

/// Camera position ahead of the rear axle, m (the front axle is at the 1.0 m wheelbase).
pub const CAMERA_FORWARD: f64 = 1.1;

/// Camera pitch below the horizon, rad (5°).
pub const CAMERA_PITCH: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// Stereo baseline, m.
pub const STEREO_BASELINE: f64 = 0.12;

/// `T_base_cam0`: maps cam0 points into `base_link`.
///
/// `R = R_y(pitch) · R_base`, where `R_base` takes camera axes to body axes (camera z → body x,
/// camera x → body −y, camera y → body −z) and a positive rotation about body y tilts the
/// optical axis down. The translation puts cam0 `CAMERA_FORWARD` ahead of the axle, half the
/// baseline to the left, and `CAMERA_HEIGHT − AXLE_HEIGHT` above it.
pub fn camera_mount() -> Isometry3<f64> {
    let r_base = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    let pitch = Rotation3::from_axis_angle(&Vector3::y_axis(), CAMERA_PITCH);
    let r = pitch * Rotation3::from_matrix_unchecked(r_base);
    Isometry3::from_parts(
        Translation3::new(
            CAMERA_FORWARD,
            0.5 * STEREO_BASELINE,
            CAMERA_HEIGHT - AXLE_HEIGHT,
        ),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// `T_cam1_cam0`: maps cam0 points into cam1 (parallel cameras, cam1 to the right).
pub fn stereo_extrinsics() -> Isometry3<f64> {
    Isometry3::translation(-STEREO_BASELINE, 0.0, 0.0)
}

/// The car's physical parameters (vehicle-hal's defaults are this car's numbers).
pub fn vehicle_params() -> VehicleParams {
    VehicleParams::default()
}

/// The wheels' errors in the simulation: each rear wheel's true radius differs from the
/// nominal 0.27 m by a few tenths of a millimetre (a calibration error of 0.1 % between the
/// two, which turns the wheel odometry's heading by about 1 mrad per metre driven), and each
/// wheel's travel has a random error of 2 mm per √m (tyre deformation, floor roughness).
pub fn encoder_errors() -> EncoderErrors {
    EncoderErrors {
        slip_left: 0.0015,
        slip_right: 0.0005,
        distance_noise: 0.002,
    }
}

/// The odometer's geometry: the nominal wheel radii, the track and the encoders' resolution —
/// what the host knows, not the true (slightly different) radii.
///
/// # Errors
/// Never for vehicle-hal's valid parameters; as [`wheel_odom::Geometry::try_from`] otherwise.
pub fn odometer_geometry(p: &VehicleParams) -> Result<wheel_odom::Geometry, wheel_odom::Error> {
    wheel_odom::Geometry::try_from(wheel_odom::GeometryParams {
        left_radius: p.wheel_radius,
        right_radius: p.wheel_radius,
        track_width: p.track,
        ticks_per_rev: p.counts_per_rev,
        gear_ratio: 1.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn the_camera_looks_forward_and_slightly_down_from_the_front() {
        let t = camera_mount();
        // The optical axis (camera z) in base_link: forward, 5° below the horizon.
        let axis = t.rotation * Vector3::z();
        assert!((axis.x - CAMERA_PITCH.cos()).abs() < 1e-12);
        assert!((axis.z + CAMERA_PITCH.sin()).abs() < 1e-12);
        assert!(axis.y.abs() < 1e-12);
        // Camera x (right) is body −y; a point 10 m ahead on the optical axis.
        let right = t.rotation * Vector3::x();
        assert!((right - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
        let p = t * Point3::new(0.0, 0.0, 10.0);
        assert!((p.z - (CAMERA_HEIGHT - AXLE_HEIGHT - 10.0 * CAMERA_PITCH.sin())).abs() < 1e-9);
        // cam1 sits 12 cm to the right of cam0: its centre in cam0 coordinates is +x.
        let c1 = stereo_extrinsics().inverse() * Point3::origin();
        assert!((c1.x - STEREO_BASELINE).abs() < 1e-12);
        assert!((t.rotation.to_rotation_matrix().matrix().determinant() - 1.0).abs() < 1e-12);
    }
}
