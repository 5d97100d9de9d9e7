//! Writing a sequence in the EuRoC MAV folder layout (the `euroc` runner's input), shared by the
//! tools that make sequences (`sample_sequence`, `render_euroc`): the `mav0/` folders, camera
//! `sensor.yaml` files, the stereo image lists and the CSV headers.

#![allow(dead_code)] // each tool uses a part

use crate::cli::Failure;
use image::GrayImage;
use msckf::{Camera, CameraModel};
use nalgebra::Isometry3;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Header of `imu0/data.csv`, as EuRoC writes it.
pub const IMU_HEADER: &str = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],\
w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n";

/// Header of `state_groundtruth_estimate0/data.csv`, as EuRoC writes it: stamp (ns), position
/// (m), orientation `q_wb` (Hamilton, `w` first), velocity (m/s), gyro bias (rad/s) and
/// accelerometer bias (m/s²), world frame `z` up, body = IMU.
pub const GROUND_TRUTH_HEADER: &str = "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], \
q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], \
v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], \
b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n";

/// Writes `text` to `path`, an error naming the file.
pub fn write(path: &Path, text: &str) -> Result<(), Failure> {
    std::fs::write(path, text)
        .map_err(|e| Failure::Error(format!("cannot write {}: {e}", path.display())))
}

/// Creates `out/mav0/` with `cam0/data`, `cam1/data`, `imu0` and `state_groundtruth_estimate0`;
/// returns `out/mav0`.
pub fn create_mav0(out: &Path) -> Result<PathBuf, Failure> {
    let mav0 = out.join("mav0");
    for d in [
        "cam0/data",
        "cam1/data",
        "imu0",
        "state_groundtruth_estimate0",
    ] {
        let dir = mav0.join(d);
        std::fs::create_dir_all(&dir)
            .map_err(|e| Failure::Error(format!("cannot create {}: {e}", dir.display())))?;
    }
    Ok(mav0)
}

/// A EuRoC camera `sensor.yaml` (the loader `msckf::load_euroc_camera` reads it back): `T_BS`
/// (sensor to body) to 12 decimals, intrinsics and distortion exactly (shortest round-trip
/// form), `rate_hz`; `source` becomes a `#` comment line and `comment` the `comment:` field.
pub fn sensor_yaml(
    cam: &Camera,
    t_bs: &Isometry3<f64>,
    rate: f64,
    source: &str,
    comment: &str,
) -> String {
    let k = cam.intrinsics();
    let (w, h) = cam.resolution();
    let (model, coefficients) = match cam {
        Camera::RadialTangential(c) => {
            let d = c.distortion();
            let mut v = vec![d.k1, d.k2, d.p1, d.p2];
            if d.k3 != 0.0 {
                v.push(d.k3);
            }
            ("radial-tangential", v)
        }
        Camera::Equidistant(c) => ("equidistant", c.distortion().k.to_vec()),
    };
    let coefficients: Vec<String> = coefficients.iter().map(f64::to_string).collect();
    let m = t_bs.to_homogeneous();
    let rows: Vec<String> = (0..4)
        .map(|r| {
            (0..4)
                .map(|c| format!("{:.12}", m[(r, c)]))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .collect();
    format!(
        "%YAML:1.0\n# {source}\n\
         sensor_type: camera\ncomment: {comment}\n\
         T_BS:\n  cols: 4\n  rows: 4\n  data: [{}]\n\
         rate_hz: {rate}\nresolution: [{w}, {h}]\ncamera_model: pinhole\n\
         intrinsics: [{}, {}, {}, {}]\ndistortion_model: {model}\n\
         distortion_coefficients: [{}]\n",
        rows.join(",\n         "),
        k.fx,
        k.fy,
        k.cx,
        k.cy,
        coefficients.join(", ")
    )
}

/// The stereo images of a sequence: saved as `camN/data/<ns>.png` and listed in
/// `camN/data.csv` by [`StereoImages::finish`].
pub struct StereoImages {
    mav0: PathBuf,
    list: String,
}

impl StereoImages {
    /// Images of `mav0` (made by [`create_mav0`]).
    pub fn new(mav0: &Path) -> Self {
        Self {
            mav0: mav0.to_path_buf(),
            list: String::from("#timestamp [ns],filename\n"),
        }
    }

    /// Saves the pair taken at `ns`.
    pub fn save(&mut self, ns: u64, left: &GrayImage, right: &GrayImage) -> Result<(), Failure> {
        let name = format!("{ns}.png");
        for (cam, img) in [("cam0", left), ("cam1", right)] {
            let path = self.mav0.join(cam).join("data").join(&name);
            img.save(&path)
                .map_err(|e| Failure::Error(format!("cannot write {}: {e}", path.display())))?;
        }
        let _ = writeln!(self.list, "{ns},{name}");
        Ok(())
    }

    /// Writes `cam0/data.csv` and `cam1/data.csv`.
    pub fn finish(self) -> Result<(), Failure> {
        write(&self.mav0.join("cam0/data.csv"), &self.list)?;
        write(&self.mav0.join("cam1/data.csv"), &self.list)
    }
}
