//! Renders a small moving stereo-inertial sequence in the EuRoC folder layout (the `euroc`
//! runner's input): a car-park scene around a straight drive, the ZED-like VGA stereo pair of
//! `msckf::sim::zed_vga_cameras`, a 200 Hz IMU with datasheet-like noise, and the ground truth.
//!
//! ```text
//! cargo run --release -p msckf --example sample_sequence -- --out DIR [--frames 12] [--rate 10]
//! ```
//!
//! `DIR/mav0/` gets `cam0/` and `cam1/` (`data.csv`, `data/*.png`, `sensor.yaml`), `imu0/`
//! (`data.csv`, `sensor.yaml`) and `state_groundtruth_estimate0/data.csv`. The IMU starts 1.5 s
//! before the first frame with the platform still (the filter's static initialisation), then the
//! platform drives off along `x`. The committed `msckf/examples/data/sim/mav0` is this tool's
//! output with the defaults.

#[path = "common/cli.rs"]
mod cli;

use clap::Parser;
use cli::Failure;
use msckf::sim::{
    BSplineTrajectory, CorridorConfig, Gaussian, RenderConfig, Scene, StereoRenderer,
    zed_vga_cameras,
};
use msckf::{CameraModel, PinholeCamera, RadialTangential};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector2, Vector3};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Renders a small moving stereo-inertial sequence in the EuRoC folder layout.
#[derive(Parser, Debug)]
#[command(
    version,
    about = "Renders a small moving stereo-inertial sequence (images, IMU, ground truth) in the EuRoC folder layout.",
    long_about = "Renders a small moving stereo-inertial sequence in the EuRoC folder layout \
(DIR/mav0/cam0, cam1, imu0, state_groundtruth_estimate0): a car-park scene around a straight \
drive, a ZED-like VGA stereo pair, a 200 Hz IMU that starts 1.5 s still before the first \
frame, and the ground truth. The euroc runner reads it as a EuRoC sequence.

Example:
  sample_sequence --out /tmp/sim --frames 40 && euroc /tmp/sim/mav0 --out traj.tum"
)]
struct Args {
    /// Folder to write (`mav0/` is created inside).
    #[arg(long)]
    out: PathBuf,
    /// Stereo frames.
    #[arg(long, default_value_t = 12)]
    frames: usize,
    /// Frame rate, Hz.
    #[arg(long, default_value_t = 10.0)]
    rate: f64,
    /// Seed of the scene and the IMU noise.
    #[arg(long, default_value_t = 7)]
    seed: u64,
}

/// Seconds of still IMU data before the first frame.
const STILL: f64 = 1.5;
/// IMU rate, Hz.
const IMU_RATE: f64 = 200.0;
/// Control-point spacing of the trajectory, s.
const KNOT: f64 = 0.25;
/// The first stamp, ns (EuRoC-like epoch times).
const T0_NS: u64 = 1_400_000_000_000_000_000;
/// IMU white noise: gyro rad/s, accelerometer m/s² per sample.
const GYRO_SIGMA: f64 = 2e-4;
const ACCEL_SIGMA: f64 = 2e-3;

fn write(path: &Path, text: &str) -> Result<(), Failure> {
    std::fs::write(path, text)
        .map_err(|e| Failure::Error(format!("cannot write {}: {e}", path.display())))
}

fn sensor_yaml(cam: &PinholeCamera<RadialTangential>, t_bs: &Isometry3<f64>, rate: f64) -> String {
    let k = cam.intrinsics();
    let d = cam.distortion();
    let (w, h) = cam.resolution();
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
        "%YAML:1.0\n# Rendered by msckf's sample_sequence (msckf::sim::zed_vga_cameras).\n\
         sensor_type: camera\ncomment: simulated ZED-like VGA camera\n\
         T_BS:\n  cols: 4\n  rows: 4\n  data: [{}]\n\
         rate_hz: {rate}\nresolution: [{w}, {h}]\ncamera_model: pinhole\n\
         intrinsics: [{}, {}, {}, {}]\ndistortion_model: radial-tangential\n\
         distortion_coefficients: [{}, {}, {}, {}]\n",
        rows.join(",\n         "),
        k.fx,
        k.fy,
        k.cx,
        k.cy,
        d.k1,
        d.k2,
        d.p1,
        d.p2
    )
}

fn run(args: &Args) -> Result<(), Failure> {
    if args.frames < 2 || !args.rate.is_finite() || args.rate <= 0.0 {
        return Err("need at least 2 frames and a positive rate".into());
    }
    let err = |e: &dyn std::fmt::Display| Failure::Error(e.to_string());
    let mav0 = args.out.join("mav0");
    for d in [
        "cam0/data",
        "cam1/data",
        "imu0",
        "state_groundtruth_estimate0",
    ] {
        std::fs::create_dir_all(mav0.join(d)).map_err(|e| err(&e))?;
    }
    // Still for STILL seconds, then accelerating gently along x (≈ 1 m/s after 2 s).
    let duration = STILL + args.frames as f64 / args.rate + 0.5;
    let n_knots = (duration / KNOT).ceil() as usize + 6;
    let still_knots = (STILL / KNOT).round() as usize + 3;
    let positions: Vec<Vector3<f64>> = (0..n_knots)
        .map(|k| {
            let m = k.saturating_sub(still_knots) as f64;
            Vector3::new(0.03 * m * m, 0.0, 1.0)
        })
        .collect();
    let angles = vec![Vector3::zeros(); n_knots];
    let trajectory =
        BSplineTrajectory::new(-KNOT, KNOT, positions, angles, UnitQuaternion::identity())
            .map_err(|e| err(&e))?;
    // The camera looks along the body's x, 5° nose-down, 10 cm ahead of the IMU.
    let base = UnitQuaternion::from_basis_unchecked(&[-Vector3::y(), -Vector3::z(), Vector3::x()]);
    let pitch = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 5f64.to_radians());
    let t_body_cam0 = Isometry3::from_parts(Translation3::new(0.1, 0.06, 0.0), pitch * base);
    let (cam0, cam1, t_cam1_cam0) = zed_vga_cameras().map_err(|e| err(&e))?;
    let t_body_cam1 = t_body_cam0 * t_cam1_cam0.inverse();
    write(
        &mav0.join("cam0/sensor.yaml"),
        &sensor_yaml(&cam0, &t_body_cam0, args.rate),
    )?;
    write(
        &mav0.join("cam1/sensor.yaml"),
        &sensor_yaml(&cam1, &t_body_cam1, args.rate),
    )?;
    write(
        &mav0.join("imu0/sensor.yaml"),
        &format!(
            "%YAML:1.0\nsensor_type: imu\ncomment: simulated IMU\nrate_hz: {IMU_RATE}\n\
             gyroscope_noise_density: {}\naccelerometer_noise_density: {}\n",
            GYRO_SIGMA / IMU_RATE.sqrt(),
            ACCEL_SIGMA / IMU_RATE.sqrt()
        ),
    )?;
    // The scene around the drive, from 5 m behind to 10 m past its end.
    let end = trajectory.kinematics(duration).position;
    let path = [Vector2::new(-5.0, 0.0), Vector2::new(end.x + 10.0, 0.0)];
    let scene =
        Scene::around_path(&path, &CorridorConfig::default(), args.seed).map_err(|e| err(&e))?;
    let render = RenderConfig {
        noise_sigma: 1.0,
        seed: args.seed,
        ..RenderConfig::default()
    };
    let mut renderer = StereoRenderer::new(cam0, cam1, t_cam1_cam0, render).map_err(|e| err(&e))?;
    let (mut left, mut right) = renderer.new_images();
    let ns = |t: f64| T0_NS + (t * 1e9).round() as u64;
    let mut lists = [String::from("#timestamp [ns],filename\n"), String::new()];
    lists[1] = lists[0].clone();
    for k in 0..args.frames {
        let t = STILL + k as f64 / args.rate;
        let kin = trajectory.kinematics(t);
        let t_world_body = Isometry3::from_parts(kin.position.into(), kin.orientation);
        renderer
            .render(
                &scene,
                &(t_world_body * t_body_cam0),
                k as u64,
                &mut left,
                &mut right,
            )
            .map_err(|e| err(&e))?;
        let name = format!("{}.png", ns(t));
        for (cam, img) in [("cam0", &left), ("cam1", &right)] {
            let path = mav0.join(cam).join("data").join(&name);
            img.save(&path)
                .map_err(|e| Failure::Error(format!("cannot write {}: {e}", path.display())))?;
        }
        for list in &mut lists {
            let _ = writeln!(list, "{},{name}", ns(t));
        }
    }
    write(&mav0.join("cam0/data.csv"), &lists[0])?;
    write(&mav0.join("cam1/data.csv"), &lists[1])?;
    // IMU and ground truth at 200 Hz from 0 to 0.2 s past the last frame.
    let mut noise = Gaussian::new(args.seed);
    let mut imu = String::from(
        "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],\
         a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n",
    );
    let mut truth = String::from(
        "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], \
         q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], \
         b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], \
         b_a_RS_S_z [m s^-2]\n",
    );
    let last = STILL + (args.frames - 1) as f64 / args.rate + 0.2;
    let gravity = Vector3::new(0.0, 0.0, -9.81);
    for i in 0..=(last * IMU_RATE).round() as usize {
        let t = i as f64 / IMU_RATE;
        let kin = trajectory.kinematics(t);
        let w = kin.angular_velocity + noise.vector(GYRO_SIGMA);
        let a =
            kin.orientation.inverse() * (kin.acceleration - gravity) + noise.vector(ACCEL_SIGMA);
        let _ = writeln!(
            imu,
            "{},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9}",
            ns(t),
            w.x,
            w.y,
            w.z,
            a.x,
            a.y,
            a.z
        );
        let (p, q, v) = (kin.position, kin.orientation, kin.velocity);
        let _ = writeln!(
            truth,
            "{},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},0,0,0,0,0,0",
            ns(t),
            p.x,
            p.y,
            p.z,
            q.w,
            q.i,
            q.j,
            q.k,
            v.x,
            v.y,
            v.z
        );
    }
    write(&mav0.join("imu0/data.csv"), &imu)?;
    write(&mav0.join("state_groundtruth_estimate0/data.csv"), &truth)?;
    eprintln!(
        "sample_sequence: {} stereo frames and {} s of IMU in {}",
        args.frames,
        last,
        mav0.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    cli::finish("sample_sequence", run(&args))
}
