//! False tracks of the front end on a rendered EuRoC folder (`render_euroc`), measured against
//! the ground truth: every feature observed in frame `k` is triangulated from its stereo
//! observation, moved with the ground-truth poses into frame `k + gap` and projected; its
//! distance to where the front end tracked it there is its reprojection error. A track that
//! followed the wrong point (a false temporal track or a false stereo match) lands pixels away.
//!
//! ```text
//! cargo run --release -p msckf --example track_check -- /tmp/v101/mav0 [--config fast.yaml] [--gap 5] [--max-frames 1200]
//! ```
//!
//! The front end gets the true rotation between frames as its gyro prediction (so only the
//! tracker is measured), and the folder's `state_groundtruth_estimate0/data.csv` must hold a row
//! at every camera stamp (as `render_euroc` writes it; the real EuRoC's 200 Hz estimate does not
//! give exact poses at the images). Prints the number of reprojections, their median, 90th and
//! 99th percentiles, and the share beyond 2 and 5 pixels.

#[path = "common/cli.rs"]
mod cli;

use clap::Parser;
use cli::Failure;
use msckf::dataset::load_euroc_sequence;
use msckf::{CameraModel, FrontEnd, StereoRig};
use nalgebra::{Isometry3, Point3, Vector2};
use std::collections::HashMap;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// False tracks of the front end against a rendered sequence's ground truth.
#[derive(Parser, Debug)]
#[command(
    version,
    about = "False tracks of the stereo front end on a rendered EuRoC folder, measured with its \
ground truth (stereo-triangulated features moved into a later frame and compared with their tracks).",
    long_about = "False tracks of the stereo front end on a rendered EuRoC folder (render_euroc), \
measured with its ground truth: every feature observed in frame k is triangulated from its stereo \
observation, moved with the true poses into frame k + GAP and projected; the distance to its track \
there is its reprojection error. The front end's gyro prediction is the true rotation. The ground \
truth (mav0/state_groundtruth_estimate0/data.csv) must hold a row at every camera stamp.

Example:
  render_euroc --out /tmp/w --duration 20 && track_check /tmp/w/mav0 --config fast.yaml"
)]
struct Args {
    /// The `mav0` folder of a rendered sequence.
    mav0: PathBuf,
    /// YAML configuration (its `frontend:` section is used).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Frames between the observation and the tracked position compared with it.
    #[arg(long, default_value_t = 5)]
    gap: usize,
    /// Use at most this many frames.
    #[arg(long)]
    max_frames: Option<usize>,
}

fn run(args: &Args) -> Result<(), Failure> {
    if args.gap == 0 {
        return Err("--gap 0: give at least 1 frame".into());
    }
    let (frontend_cfg, _) = cli::vio_config(args.config.as_deref())?;
    let seq = load_euroc_sequence(&args.mav0).map_err(|e| e.to_string())?;
    let truth_path = args.mav0.join("state_groundtruth_estimate0/data.csv");
    let truth = cli::load_trajectory("track_check", &truth_path, false)?;
    let t_c1_c0 = seq.cam1.t_body_sensor.inverse() * seq.cam0.t_body_sensor;
    let rig =
        StereoRig::new(seq.cam0.camera, seq.cam1.camera, t_c1_c0).map_err(|e| e.to_string())?;
    let mut front = FrontEnd::new(rig.clone(), frontend_cfg).map_err(|e| e.to_string())?;
    let n = seq.frames.len().min(args.max_frames.unwrap_or(usize::MAX));
    let mut poses: Vec<Isometry3<f64>> = Vec::with_capacity(n);
    let mut observed = Vec::with_capacity(n);
    let mut tracked: Vec<HashMap<u64, (f32, f32)>> = Vec::with_capacity(n);
    for frame in seq.frames.iter().take(n) {
        let t = frame.stamp();
        let ts = truth.timestamps();
        let k = ts.partition_point(|&s| s < t - 1e-6);
        let Some(pose) = ts
            .get(k)
            .filter(|&&s| (s - t).abs() <= 1e-6)
            .map(|_| truth.poses()[k] * seq.cam0.t_body_sensor)
        else {
            return Err(format!(
                "{}: no ground-truth row at the camera stamp {t:.6} s (a rendered folder's ground truth is at the camera times)",
                truth_path.display()
            )
            .into());
        };
        let load = |p: &PathBuf| {
            image::open(p)
                .map(|i| i.into_luma8())
                .map_err(|e| format!("cannot read {}: {e}", p.display()))
        };
        let r_cur_prev = poses
            .last()
            .map(|prev| (pose.rotation.inverse() * prev.rotation).to_rotation_matrix());
        let obs = front
            .process(
                t,
                &load(&frame.left)?,
                &load(&frame.right)?,
                r_cur_prev.as_ref(),
            )
            .map_err(|e| e.to_string())?;
        tracked.push(front.features().iter().map(|f| (f.id, f.px0)).collect());
        observed.push(obs);
        poses.push(pose);
    }
    let mut errors = Vec::new();
    for k in 0..poses.len().saturating_sub(args.gap) {
        let (t_w_k, t_later_w) = (poses[k], poses[k + args.gap].inverse());
        for o in &observed[k].observations {
            let (Some(&(u, v)), Ok(p)) = (
                tracked[k + args.gap].get(&o.id),
                rig.triangulate(&Vector2::new(o.u0, o.v0), &Vector2::new(o.u1, o.v1)),
            ) else {
                continue;
            };
            let q = t_later_w * (t_w_k * Point3::from(p));
            if let Ok(px) = seq.cam0.camera.project(&q.coords) {
                errors.push((px - Vector2::new(f64::from(u), f64::from(v))).norm());
            }
        }
    }
    if errors.is_empty() {
        return Err("no feature was tracked over the gap".into());
    }
    errors.sort_by(f64::total_cmp);
    let q = |p: f64| errors[((errors.len() - 1) as f64 * p) as usize];
    let beyond =
        |px: f64| 100.0 * errors.iter().filter(|&&e| e > px).count() as f64 / errors.len() as f64;
    let features = observed.iter().map(|o| o.observations.len()).sum::<usize>() / n.max(1);
    let mut o = cli::stdout();
    writeln!(o, "frames          {n}, {features} features per frame")?;
    writeln!(
        o,
        "reprojections   {} over {} frames: median {:.3} px, p90 {:.3} px, p99 {:.3} px",
        errors.len(),
        args.gap,
        q(0.5),
        q(0.9),
        q(0.99)
    )?;
    writeln!(
        o,
        "beyond          2 px: {:.2} %, 5 px: {:.2} %",
        beyond(2.0),
        beyond(5.0)
    )?;
    cli::flush(&mut o)
}

fn main() -> ExitCode {
    let args = Args::parse();
    cli::finish("track_check", run(&args))
}
