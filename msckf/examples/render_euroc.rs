//! Makes a semi-real stereo-inertial sequence in the EuRoC folder layout (the `euroc` runner's
//! input): the REAL IMU stream and REAL ground-truth motion of a EuRoC sequence (by default the
//! shared V1_01: 145 s, 58 m), with the stereo images RENDERED along the ground truth by
//! `msckf::sim::StereoRenderer` through the sequence's real calibration and distortion, in a room
//! built around the flight and textured with crops of the sequence's own camera images.
//!
//! ```text
//! cargo run --release -p msckf --example render_euroc -- --out DIR [--euroc EUROC] [--start S] [--duration D] [--rate HZ] [--seed N] [--textures photo|procedural|sparse|repeated] [--exposure SECONDS [--exposure-samples N]]
//! ```
//!
//! `EUROC` is a EuRoC `mav0` folder or its parent (default: `../shared/data/euroc-v1-01` next to
//! the repository). Its ground truth must be at the camera times (the re-computed
//! `groundtruth/*.csv` of the shared folder: `ns, p, q_wb (w first), v, b_g, b_a`; or
//! `--ground-truth FILE`): each of its rows in the window is a stereo frame, rendered at
//! `T_world_cam_i = T_world_body(t) · T_BS_i`. `DIR/mav0/` gets `cam0/` and `cam1/` (`data.csv`,
//! `data/<ns>.png`, `sensor.yaml` written from the real calibration), `imu0/` (the real IMU rows
//! of the window, unchanged, and the real `sensor.yaml`) and
//! `state_groundtruth_estimate0/data.csv` (the ground-truth rows of the window, unchanged);
//! `DIR/groundtruth.tum` is the same ground truth as TUM. The room (walls, floor, ceiling, crates,
//! pillars, mats) is the same for every window; the tool refuses a room closer than 0.5 m to the
//! trajectory. Frame `k` of the ground truth gets noise index `k`, so a window's images equal the
//! full run's. `--exposure T` adds motion blur (each frame the mean of sub-frames along the
//! motion during `T` centred on its stamp); `--textures sparse` leaves the floor, ceiling and
//! walls plain and `--textures repeated` puts a checkerboard on the walls and floor (the
//! robustness runs). See `docs/msckf-sim.md`, "A semi-real EuRoC sequence".

#[path = "common/cli.rs"]
mod cli;
#[path = "common/euroc_out.rs"]
mod euroc_out;
#[path = "semi_real/photo.rs"]
mod photo;
#[path = "semi_real/room.rs"]
mod room;

use clap::{Parser, ValueEnum};
use cli::{Failure, stats_ms};
use euroc_out::{GROUND_TRUTH_HEADER, IMU_HEADER, StereoImages, create_mav0, sensor_yaml, write};
use indicatif::{ProgressBar, ProgressStyle};
use msckf::eval::Trajectory;
use msckf::rows::{BadRow, ReadError, Separator, for_each_row, numbers, stamp_ns};
use msckf::sim::{RenderConfig, StereoRenderer, SurfaceClass, TextureSet, interpolate_pose};
use msckf::{BadRowPolicy, EurocCamera, load_euroc_camera};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

/// The shared EuRoC V1_01 folder next to the repository.
const SHARED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data/euroc-v1-01");

/// Largest difference between a cam0 stamp and its ground-truth row, ns (the re-computed V1_01
/// ground truth went through f64 seconds: its stamps are the camera's to 256 ns).
const STAMP_TOLERANCE_NS: u64 = 1000;

/// The smallest distance the room may leave between the trajectory (body and camera centres)
/// and any surface, m.
const MIN_CLEARANCE: f64 = 0.5;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Textures {
    /// Crops of the sequence's own cam0/cam1 images (floor, mattresses, checkerboard, play mat).
    Photo,
    /// msckf's procedural car-park textures (`TextureSet::car_park`).
    Procedural,
    /// Few textures: the photographic set with the floor, ceiling and walls made plain (their
    /// contrast cut to `SPARSE_CONTRAST` around their mean), so only the crates, pillars and
    /// mats give features.
    Sparse,
    /// A repeated pattern: the photographic set with the walls and the floor replaced by a
    /// checkerboard of `REPEATED_SQUARE` squares (identical corners every 10 cm).
    Repeated,
}

/// Contrast left on the plain surfaces of `--textures sparse`, as a fraction of the photo's.
const SPARSE_CONTRAST: f64 = 0.08;
/// Side of the checkerboard squares of `--textures repeated`, m.
const REPEATED_SQUARE: f64 = 0.05;
/// Depth at which `--exposure` measures the image motion to choose its number of sub-frames,
/// m (about the room's nearest approach to the trajectory).
const BLUR_DEPTH: f64 = 1.0;
/// Image motion between consecutive sub-frames of an exposure, at most, pixels.
const BLUR_STEP_PX: f64 = 1.0;
/// Most sub-frames of one exposure.
const MAX_SUB_FRAMES: usize = 64;

/// Renders a semi-real stereo-inertial sequence from a EuRoC sequence's IMU and ground truth.
#[derive(Parser, Debug)]
#[command(
    version,
    about = "Makes a semi-real stereo-inertial sequence: a EuRoC sequence's real IMU stream and \
ground-truth motion, with stereo images rendered along it through the real calibration, in the \
EuRoC folder layout.",
    long_about = "Makes a semi-real stereo-inertial sequence in the EuRoC folder layout: the real \
IMU stream and real ground-truth motion of a EuRoC sequence (by default the shared V1_01, 145 s, \
58 m), with stereo images rendered along the ground truth by msckf::sim::StereoRenderer through \
the real calibration and distortion, in a room built around the flight (walls 1.8 m outside its \
bounding box, floor, ceiling, crates and pillars at least 1 m from it, mats) textured with crops \
of the sequence's own camera images. Each ground-truth row in the window (the ground truth must \
be at the camera times) is a stereo frame rendered at T_world_cam = T_world_body(t) * T_BS.

Writes OUT/mav0 (cam0, cam1: data.csv, data/<ns>.png, sensor.yaml from the real calibration; \
imu0: the real IMU rows of the window, unchanged, and its sensor.yaml; \
state_groundtruth_estimate0/data.csv: the ground-truth rows of the window, unchanged) and \
OUT/groundtruth.tum. Prints the frames, the room, its clearance to the trajectory and the \
rendering time per frame. Bad CSV rows are reported on stderr and skipped, or stop the tool with \
exit code 2 under --strict.

Example:
  render_euroc --out /tmp/v101 && euroc /tmp/v101/mav0 --out est.tum && \
ate /tmp/v101/mav0/state_groundtruth_estimate0/data.csv est.tum"
)]
struct Args {
    /// A EuRoC `mav0` folder or its parent.
    #[arg(long, value_name = "DIR", default_value = SHARED)]
    euroc: PathBuf,
    /// Folder to write (`mav0/` and `groundtruth.tum` are created inside).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Ground truth at the camera times (EuRoC csv: ns, px, py, pz, qw, qx, qy, qz, ...).
    /// Default: the one `*.csv` of EUROC/groundtruth/, else mav0/state_groundtruth_estimate0/data.csv.
    #[arg(long, value_name = "FILE")]
    ground_truth: Option<PathBuf>,
    /// Start of the window, seconds after the ground truth's first row (V1_01 stands still
    /// for its first 5 s: the runner initialises from the first still second).
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    start: f64,
    /// Length of the window, seconds (default: to the end of the ground truth).
    #[arg(long, value_name = "D")]
    duration: Option<f64>,
    /// Frame rate, Hz: the ground truth's (20 Hz) divided by a whole number (default: all rows).
    #[arg(long, value_name = "HZ")]
    rate: Option<f64>,
    /// Seed of the room's obstacles, the texture crops and the image noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Textures of the room.
    #[arg(long, value_enum, default_value = "photo")]
    textures: Textures,
    /// Exposure time, seconds, centred on each frame's stamp: each frame is the mean of
    /// sub-frames rendered along the motion during the exposure (motion blur; poses
    /// interpolated between the ground-truth rows: linear translation, slerp rotation). 0: no
    /// blur (the images of earlier versions, byte for byte).
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0)]
    exposure: f64,
    /// Sub-frames per exposure (default: enough that cam0's image moves by at most 1 px between
    /// two at 1 m depth, at most 64).
    #[arg(long, value_name = "N")]
    exposure_samples: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Stop at the first bad CSV row (exit code 2) instead of skipping it.
    #[arg(long)]
    strict: bool,
}

/// A ground-truth row: stamp, pose `T_world_body`, and its fields as read.
struct TruthRow {
    ns: u64,
    pose: Isometry3<f64>,
    text: String,
}

/// The error of a CSV file: a bad row (exit code 2 under `--strict`) or an unreadable file.
fn csv_failure(path: &Path, e: ReadError) -> Failure {
    match e {
        ReadError::Bad(b) => Failure::BadRow(b.to_string()),
        e => Failure::Error(format!("cannot read {}: {e}", path.display())),
    }
}

/// The rows of a EuRoC ground-truth csv (`ns, px, py, pz, qw, qx, qy, qz`, then any numbers).
fn read_truth(
    path: &Path,
    policy: BadRowPolicy,
    skipped: &mut Vec<BadRow>,
) -> Result<Vec<TruthRow>, Failure> {
    let mut rows: Vec<TruthRow> = Vec::new();
    for_each_row(path, Separator::Comma, policy, skipped, |f| {
        if f.len() < 8 {
            return Err(format!(
                "expected at least 8 columns (ns, px, py, pz, qw, qx, qy, qz), got {}",
                f.len()
            ));
        }
        let ns = stamp_ns(f[0], rows.last().map(|r| r.ns))?;
        let [x, y, z, qw, qx, qy, qz] = numbers::<7>(&f[1..])?;
        if f.len() > 8 {
            for (k, v) in f.iter().enumerate().skip(8) {
                if !v.parse::<f64>().is_ok_and(f64::is_finite) {
                    return Err(format!("column {}: `{v}` is not a finite number", k + 1));
                }
            }
        }
        let q = Quaternion::new(qw, qx, qy, qz);
        if q.norm() <= 1e-6 {
            return Err(format!("quaternion norm {} cannot be normalised", q.norm()));
        }
        rows.push(TruthRow {
            ns,
            pose: Isometry3::from_parts(
                Translation3::new(x, y, z),
                UnitQuaternion::from_quaternion(q),
            ),
            text: f.join(","),
        });
        Ok(())
    })
    .map_err(|e| csv_failure(path, e))?;
    Ok(rows)
}

/// The rows of `imu0/data.csv` with stamps in `[from, to]`, as read.
fn read_imu(
    path: &Path,
    (from, to): (u64, u64),
    policy: BadRowPolicy,
    skipped: &mut Vec<BadRow>,
) -> Result<Vec<String>, Failure> {
    let mut rows = Vec::new();
    let mut last = None;
    for_each_row(path, Separator::Comma, policy, skipped, |f| {
        if f.len() != 7 {
            return Err(format!("expected 7 columns, got {}", f.len()));
        }
        let t = stamp_ns(f[0], last)?;
        numbers::<6>(&f[1..])?;
        last = Some(t);
        if (from..=to).contains(&t) {
            rows.push(f.join(","));
        }
        Ok(())
    })
    .map_err(|e| csv_failure(path, e))?;
    Ok(rows)
}

/// The stamps listed in `cam0/data.csv`, if it exists.
fn camera_stamps(
    mav0: &Path,
    policy: BadRowPolicy,
    skipped: &mut Vec<BadRow>,
) -> Result<Option<Vec<u64>>, Failure> {
    let path = mav0.join("cam0/data.csv");
    if !path.is_file() {
        return Ok(None);
    }
    let mut stamps: Vec<u64> = Vec::new();
    for_each_row(&path, Separator::Comma, policy, skipped, |f| {
        stamps.push(stamp_ns(f[0], stamps.last().copied())?);
        Ok(())
    })
    .map_err(|e| csv_failure(&path, e))?;
    Ok(Some(stamps))
}

/// `(mav0, its parent)` of `dir`, a `mav0` folder or its parent.
fn locate(dir: &Path) -> Result<(PathBuf, PathBuf), Failure> {
    // `../shared/...` shown without the `..`.
    let dir = &std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
    if dir.join("imu0/data.csv").is_file() {
        let parent = dir
            .parent()
            .map_or_else(|| dir.join(".."), Path::to_path_buf);
        return Ok((dir.to_path_buf(), parent));
    }
    if dir.join("mav0/imu0/data.csv").is_file() {
        return Ok((dir.join("mav0"), dir.to_path_buf()));
    }
    Err(Failure::Error(format!(
        "{} is neither a EuRoC mav0 folder nor its parent (no imu0/data.csv in it or in its mav0/)",
        dir.display()
    )))
}

/// The ground truth to use: `--ground-truth`, else the one `*.csv` of `root/groundtruth/`, else
/// `mav0/state_groundtruth_estimate0/data.csv`.
fn ground_truth_path(args: &Args, mav0: &Path, root: &Path) -> Result<PathBuf, Failure> {
    if let Some(p) = &args.ground_truth {
        return Ok(p.clone());
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir(root.join("groundtruth"))
        .map(|entries| {
            entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("csv")))
                .collect()
        })
        .unwrap_or_default();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => {
            let p = mav0.join("state_groundtruth_estimate0/data.csv");
            if p.is_file() {
                Ok(p)
            } else {
                Err(Failure::Error(format!(
                    "no ground truth: neither {}/groundtruth/*.csv nor {} (give --ground-truth FILE)",
                    root.display(),
                    p.display()
                )))
            }
        }
        _ => Err(Failure::Error(format!(
            "{}/groundtruth holds {} csv files: choose one with --ground-truth",
            root.display(),
            found.len()
        ))),
    }
}

/// Checks that the ground truth is at the camera times: every stamp of `cam0/data.csv` it spans
/// is one of its rows, and every row between the first and last of those stamps is one of them
/// (to `STAMP_TOLERANCE_NS`): a ground truth at a higher rate (EuRoC's 200 Hz estimate, whose
/// rows may include the camera's stamps) is refused.
fn check_camera_times(
    truth: &[TruthRow],
    truth_path: &Path,
    mav0: &Path,
    policy: BadRowPolicy,
    skipped: &mut Vec<BadRow>,
) -> Result<(), Failure> {
    let (Some(first), Some(last)) = (truth.first(), truth.last()) else {
        return Ok(());
    };
    let Some(stamps) = camera_stamps(mav0, policy, skipped)? else {
        return Ok(());
    };
    let spanned: Vec<u64> = stamps
        .into_iter()
        .filter(|t| (first.ns..=last.ns).contains(t))
        .collect();
    // Whether `t` is within the tolerance of an entry of the sorted `sorted`.
    let listed = |sorted: &[u64], t: u64| {
        let k = sorted.partition_point(|&s| s < t);
        let near = |j: usize| {
            sorted
                .get(j)
                .is_some_and(|s| s.abs_diff(t) <= STAMP_TOLERANCE_NS)
        };
        near(k) || k.checked_sub(1).is_some_and(near)
    };
    let rows: Vec<u64> = truth.iter().map(|r| r.ns).collect();
    let off = spanned.iter().filter(|&&t| !listed(&rows, t)).count();
    let between = match (spanned.first(), spanned.last()) {
        (Some(&a), Some(&b)) => rows
            .iter()
            .filter(|&&t| (a..=b).contains(&t) && !listed(&spanned, t))
            .count(),
        _ => 0,
    };
    if between > 0 {
        return Err(format!(
            "{}: {between} of its rows fall between the {} cam0 stamps they span: the ground \
             truth must be at the camera times (e.g. the re-computed groundtruth/*.csv, not \
             EuRoC's 200 Hz estimate); give one with --ground-truth",
            truth_path.display(),
            spanned.len()
        )
        .into());
    }
    if off > 0 {
        return Err(format!(
            "{}: {off} of the {} cam0 stamps it spans are not among its rows: the ground truth \
             must be at the camera times (e.g. the re-computed groundtruth/*.csv, not EuRoC's \
             200 Hz estimate); give one with --ground-truth",
            truth_path.display(),
            spanned.len()
        )
        .into());
    }
    Ok(())
}

/// The window's ground-truth rows and, every `stride`-th of them, its frames (indices into
/// `truth`), and the frame rate.
struct Window {
    rows: Vec<usize>,
    frames: Vec<usize>,
    rate: f64,
    /// First and last stamp of the window (for the IMU rows), ns.
    from: u64,
    to: u64,
}

fn window(args: &Args, truth: &[TruthRow]) -> Result<Window, Failure> {
    let (Some(first), Some(last)) = (truth.first().map(|r| r.ns), truth.last().map(|r| r.ns))
    else {
        return Err("no ground-truth rows".into());
    };
    let mut gaps: Vec<u64> = truth.windows(2).map(|w| w[1].ns - w[0].ns).collect();
    gaps.sort_unstable();
    let truth_rate = 1e9 / gaps.get(gaps.len() / 2).copied().unwrap_or(1).max(1) as f64;
    let stride = match args.rate {
        None => 1,
        Some(r) => {
            let k = (truth_rate / r).round();
            if !(r.is_finite() && r > 0.0 && k >= 1.0 && (truth_rate / k - r).abs() <= 0.01 * r) {
                return Err(format!(
                    "--rate {r}: the ground truth (the camera times) is at {truth_rate:.3} Hz; \
                     give it divided by a whole number"
                )
                .into());
            }
            k as usize
        }
    };
    let from = first.saturating_add((args.start * 1e9).round() as u64);
    let to = args
        .duration
        .map_or(last, |d| from.saturating_add((d * 1e9).round() as u64))
        .min(last);
    let rows: Vec<usize> = (0..truth.len())
        .filter(|&k| (from..=to).contains(&truth[k].ns))
        .collect();
    let frames: Vec<usize> = rows.iter().copied().step_by(stride).collect();
    if frames.len() < 2 {
        return Err(format!(
            "the window from {} s for {} holds {} frames (the ground truth spans {:.3} s): at \
             least 2 needed",
            args.start,
            args.duration
                .map_or_else(|| "the rest".to_string(), |d| format!("{d} s")),
            frames.len(),
            (last - first) as f64 * 1e-9
        )
        .into());
    }
    Ok(Window {
        rows,
        frames,
        rate: (truth_rate / stride as f64 * 1e3).round() / 1e3,
        from,
        to,
    })
}

fn calibration(mav0: &Path, cam: &str) -> Result<EurocCamera, Failure> {
    let path = mav0.join(cam).join("sensor.yaml");
    load_euroc_camera(&path)
        .map_err(|e| Failure::Error(format!("calibration {}: {e}", path.display())))
}

fn run(args: &Args) -> Result<(), Failure> {
    if !(args.start.is_finite() && args.start >= 0.0) {
        return Err(format!(
            "--start {} must be a non-negative number of seconds",
            args.start
        )
        .into());
    }
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        return Err(format!("--duration {d} must be a positive number of seconds").into());
    }
    if !(args.exposure.is_finite() && (0.0..=1.0).contains(&args.exposure)) {
        return Err(format!(
            "--exposure {} must be a number of seconds from 0 to 1",
            args.exposure
        )
        .into());
    }
    if let Some(n) = args.exposure_samples
        && !(1..=1024).contains(&n)
    {
        return Err(format!("--exposure-samples {n} must be from 1 to 1024").into());
    }
    let policy = cli::policy(args.strict);
    let mut skipped = Vec::new();
    let (mav0, root) = locate(&args.euroc)?;
    let truth_path = ground_truth_path(args, &mav0, &root)?;
    let truth = read_truth(&truth_path, policy, &mut skipped)?;
    cli::report_skipped("render_euroc", &skipped);
    if truth.len() < 2 {
        return Err(format!(
            "{}: {} usable ground-truth rows ({} skipped), at least 2 needed",
            truth_path.display(),
            truth.len(),
            skipped.len()
        )
        .into());
    }
    skipped.clear();
    check_camera_times(&truth, &truth_path, &mav0, policy, &mut skipped)?;
    let Window {
        rows: window,
        frames,
        rate,
        from,
        to,
    } = window(args, &truth)?;
    let (t_from, t_to) = (truth[frames[0]].ns, truth[frames[frames.len() - 1]].ns);
    let imu = read_imu(
        &mav0.join("imu0/data.csv"),
        (from, to),
        policy,
        &mut skipped,
    )?;
    cli::report_skipped("render_euroc", &skipped);
    if imu.len() < 2 {
        return Err(format!(
            "{}: {} IMU rows in the window, at least 2 needed",
            mav0.join("imu0/data.csv").display(),
            imu.len()
        )
        .into());
    }

    // The cameras and the room (built around the whole trajectory, so every window shares it).
    let (cam0, cam1) = (calibration(&mav0, "cam0")?, calibration(&mav0, "cam1")?);
    let centres: Vec<Vector3<f64>> = truth
        .iter()
        .flat_map(|r| {
            [
                r.pose.translation.vector,
                (r.pose * cam0.t_body_sensor).translation.vector,
                (r.pose * cam1.t_body_sensor).translation.vector,
            ]
        })
        .collect();
    let mut room = room::build(&centres, args.seed)?;
    let (clearance, at) = room::clearance(&room.scene, &centres);
    if clearance < MIN_CLEARANCE {
        return Err(format!(
            "the room comes {clearance:.3} m from the trajectory at ground-truth row {} (at \
             least {MIN_CLEARANCE} m needed)",
            at / 3 + 1
        )
        .into());
    }
    match args.textures {
        Textures::Photo => room
            .scene
            .set_textures(Arc::new(photo::photo_textures(&mav0, args.seed)?)),
        Textures::Procedural => room
            .scene
            .set_textures(Arc::new(TextureSet::car_park(args.seed))),
        Textures::Sparse => {
            let mut set = photo::photo_textures(&mav0, args.seed)?;
            for class in [
                SurfaceClass::Floor,
                SurfaceClass::Ceiling,
                SurfaceClass::Wall,
            ] {
                let plain = photo::low_contrast(set.get(class), SPARSE_CONTRAST)?;
                set.set(class, plain);
            }
            room.scene.set_textures(Arc::new(set));
        }
        Textures::Repeated => {
            let mut set = photo::photo_textures(&mav0, args.seed)?;
            let checker = TextureSet::checkerboard(REPEATED_SQUARE).map_err(|e| e.to_string())?;
            for class in [SurfaceClass::Floor, SurfaceClass::Wall] {
                set.set(class, checker.get(class).clone());
            }
            room.scene.set_textures(Arc::new(set));
        }
    }

    // The output folder, the calibration, IMU and ground truth.
    let out = create_mav0(&args.out)?;
    for (name, cam) in [("cam0", &cam0), ("cam1", &cam1)] {
        let yaml = sensor_yaml(
            &cam.camera,
            &cam.t_body_sensor,
            rate,
            &format!(
                "The real calibration of {}; images rendered by msckf's render_euroc.",
                mav0.join(name).join("sensor.yaml").display()
            ),
            &format!("{name}, rendered (real calibration)"),
        );
        write(&out.join(name).join("sensor.yaml"), &yaml)?;
    }
    let imu_yaml = mav0.join("imu0/sensor.yaml");
    if imu_yaml.is_file() {
        std::fs::copy(&imu_yaml, out.join("imu0/sensor.yaml"))
            .map_err(|e| Failure::Error(format!("cannot copy {}: {e}", imu_yaml.display())))?;
    }
    write(
        &out.join("imu0/data.csv"),
        &(String::from(IMU_HEADER) + &imu.join("\n") + "\n"),
    )?;
    let rows: Vec<&TruthRow> = window.iter().map(|&k| &truth[k]).collect();
    write(
        &out.join("state_groundtruth_estimate0/data.csv"),
        &rows
            .iter()
            .fold(String::from(GROUND_TRUTH_HEADER), |s, r| s + &r.text + "\n"),
    )?;
    let tum = Trajectory::new(
        rows.iter().map(|r| r.ns as f64 * 1e-9).collect(),
        rows.iter().map(|r| r.pose).collect(),
    )
    .map_err(|e| e.to_string())?;
    let tum_path = args.out.join("groundtruth.tum");
    write(&tum_path, &tum.to_tum_string())?;

    // The images.
    let t_cam1_cam0 = cam1.t_body_sensor.inverse() * cam0.t_body_sensor;
    let config = RenderConfig {
        noise_sigma: 1.0,
        seed: args.seed,
        ..RenderConfig::default()
    };
    let mut renderer = StereoRenderer::new(cam0.camera, cam1.camera, t_cam1_cam0, config)
        .map_err(|e| e.to_string())?;
    let (mut left, mut right) = renderer.new_images();
    let (w, h) = left.dimensions();
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(frames.len() as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames {elapsed} eta {eta}")
            .map_err(|e| e.to_string())?,
    );
    let mut images = StereoImages::new(&out);
    let (mut t_render, mut t_save) = (Vec::new(), Vec::new());
    let mut sub_frames: Vec<usize> = Vec::new();
    let mut poses: Vec<Isometry3<f64>> = Vec::new();
    for &k in &frames {
        let row = &truth[k];
        let clock = Instant::now();
        if args.exposure > 0.0 {
            // The exposure [t − T/2, t + T/2] in `n` equal parts, a sub-frame at each middle.
            // Times relative to the frame's stamp, ns (f64 holds them exactly enough).
            let half = 0.5 * args.exposure * 1e9;
            let at = |dt: f64| pose_at(&truth, k, dt) * cam0.t_body_sensor;
            let (first, last) = (at(-half), at(half));
            let n = match args.exposure_samples {
                Some(n) => n,
                None => {
                    let motion = renderer
                        .pixel_motion(&first, &last, BLUR_DEPTH)
                        .map_err(|e| e.to_string())?;
                    ((motion / BLUR_STEP_PX).ceil() as usize).clamp(1, MAX_SUB_FRAMES)
                }
            };
            poses.clear();
            poses.extend((0..n).map(|i| at(-half + 2.0 * half * (i as f64 + 0.5) / n as f64)));
            sub_frames.push(n);
            renderer
                .render_exposure(&room.scene, &poses, k as u64, &mut left, &mut right)
                .map_err(|e| e.to_string())?;
        } else {
            renderer
                .render(
                    &room.scene,
                    &(row.pose * cam0.t_body_sensor),
                    k as u64,
                    &mut left,
                    &mut right,
                )
                .map_err(|e| e.to_string())?;
        }
        t_render.push(clock.elapsed().as_secs_f64());
        let clock = Instant::now();
        images.save(row.ns, &left, &right)?;
        t_save.push(clock.elapsed().as_secs_f64());
        bar.inc(1);
    }
    bar.finish_and_clear();
    images.finish()?;

    let distance: f64 = frames
        .windows(2)
        .map(|w| (truth[w[1]].pose.translation.vector - truth[w[0]].pose.translation.vector).norm())
        .sum();
    let (rm, r99) = stats_ms(&mut t_render);
    let (sm, s99) = stats_ms(&mut t_save);
    let mut o = cli::stdout();
    writeln!(
        o,
        "frames      {} stereo pairs of {w} x {h} at {rate} Hz from {t_from} ns: {:.3} s, {distance:.2} m",
        frames.len(),
        (t_to - t_from) as f64 * 1e-9
    )?;
    writeln!(
        o,
        "imu         {} rows of {} (unchanged)",
        imu.len(),
        mav0.join("imu0/data.csv").display()
    )?;
    writeln!(
        o,
        "truth       {} rows of {} (unchanged) and {}",
        rows.len(),
        truth_path.display(),
        tum_path.display()
    )?;
    writeln!(
        o,
        "room        x {:.2} .. {:.2}, y {:.2} .. {:.2}, z {:.1} .. {:.1} m: 4 walls, {} crates, \
         {} pillars, {} mats, {} textures",
        room.min.x,
        room.max.x,
        room.min.y,
        room.max.y,
        room.floor,
        room.ceiling,
        room.crates,
        room.pillars,
        room.mats,
        match args.textures {
            Textures::Photo => "photographic",
            Textures::Procedural => "procedural",
            Textures::Sparse => "sparse (plain floor, ceiling and walls)",
            Textures::Repeated => "repeated (checkerboard walls and floor)",
        }
    )?;
    if args.exposure > 0.0 {
        sub_frames.sort_unstable();
        writeln!(
            o,
            "exposure    {:.1} ms: {} to {} sub-frames per frame, median {}",
            args.exposure * 1e3,
            sub_frames.first().copied().unwrap_or(0),
            sub_frames.last().copied().unwrap_or(0),
            sub_frames.get(sub_frames.len() / 2).copied().unwrap_or(0)
        )?;
    }
    writeln!(
        o,
        "clearance   {clearance:.3} m from the trajectory (body and camera centres) to the nearest surface"
    )?;
    writeln!(
        o,
        "render      median {rm:.1} ms, p99 {r99:.1} ms per stereo pair; png {sm:.1} ms, p99 {s99:.1} ms"
    )?;
    writeln!(o, "wrote       {}", out.display())?;
    cli::flush(&mut o)
}

/// `T_world_body` at `dt` ns after row `k`'s stamp: interpolated between the two ground-truth
/// rows around that time ([`interpolate_pose`]; exactly row `k`'s pose at `dt = 0`), the first
/// or last row's pose beyond them.
fn pose_at(truth: &[TruthRow], k: usize, dt: f64) -> Isometry3<f64> {
    let Some(base) = truth.get(k).map(|r| r.ns) else {
        return Isometry3::identity();
    };
    // Row j's stamp relative to row k's, ns.
    let rel = |j: usize| {
        let ns = truth[j].ns;
        if ns >= base {
            (ns - base) as f64
        } else {
            -((base - ns) as f64)
        }
    };
    // The last row at or before dt (row 0 if none).
    let mut j = k;
    while j + 1 < truth.len() && rel(j + 1) <= dt {
        j += 1;
    }
    while j > 0 && rel(j) > dt {
        j -= 1;
    }
    if rel(j) > dt || j + 1 >= truth.len() {
        return truth[j].pose;
    }
    let s = (dt - rel(j)) / (rel(j + 1) - rel(j));
    interpolate_pose(&truth[j].pose, &truth[j + 1].pose, s)
}

fn main() -> ExitCode {
    let args = Args::parse();
    cli::finish("render_euroc", run(&args))
}
