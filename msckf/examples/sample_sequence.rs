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
#[path = "common/euroc_out.rs"]
mod euroc_out;

use clap::Parser;
use cli::Failure;
use euroc_out::{GROUND_TRUTH_HEADER, IMU_HEADER, StereoImages, create_mav0, sensor_yaml, write};
use msckf::Camera;
use msckf::sim::{
    BSplineTrajectory, CorridorConfig, Gaussian, RenderConfig, Scene, StereoRenderer,
    zed_vga_cameras,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector2, Vector3};
use std::fmt::Write as _;
use std::path::PathBuf;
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

fn run(args: &Args) -> Result<(), Failure> {
    if args.frames < 2 || !args.rate.is_finite() || args.rate <= 0.0 {
        return Err("need at least 2 frames and a positive rate".into());
    }
    let err = |e: &dyn std::fmt::Display| Failure::Error(e.to_string());
    let mav0 = create_mav0(&args.out)?;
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
    for (cam, model, t_bs) in [("cam0", cam0, t_body_cam0), ("cam1", cam1, t_body_cam1)] {
        let yaml = sensor_yaml(
            &Camera::RadialTangential(model),
            &t_bs,
            args.rate,
            "Rendered by msckf's sample_sequence (msckf::sim::zed_vga_cameras).",
            "simulated ZED-like VGA camera",
        );
        write(&mav0.join(cam).join("sensor.yaml"), &yaml)?;
    }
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
    let mut images = StereoImages::new(&mav0);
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
        images.save(ns(t), &left, &right)?;
    }
    images.finish()?;
    // IMU and ground truth at 200 Hz from 0 to 0.2 s past the last frame.
    let mut noise = Gaussian::new(args.seed);
    let mut imu = String::from(IMU_HEADER);
    let mut truth = String::from(GROUND_TRUTH_HEADER);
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
