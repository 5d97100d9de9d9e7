//! Runs the stereo VIO (front end + MSCKF) on a EuRoC MAV folder and writes the body (IMU)
//! trajectory as TUM.
//!
//! ```text
//! cargo run --release -p msckf --example euroc -- path/to/mav0 --out traj.tum [--config msckf.yaml] [--max-frames N]
//! ```
//!
//! Reads `cam0/`, `cam1/`, `imu0/` and the two `sensor.yaml`. The filter initialises itself
//! from the first still second of IMU data; poses are written from then on, one per stereo
//! frame (`t x y z qx qy qz qw`, world z up). Prints the per-frame time (median, p99) of the
//! front end and of the filter and the mean number of tracked features.
//!
//! `--config` takes a YAML file with an optional `frontend:` map (see
//! `FrontEndConfig::from_yaml_str`) and an optional `filter:` map (see
//! `FilterConfig::from_yaml_str`); a file with neither is read as a filter configuration. The
//! camera–IMU extrinsics always come from the `sensor.yaml` files.
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use msckf::dataset::load_euroc_sequence;
use msckf::{Filter, FilterConfig, FrontEnd, FrontEndConfig, StereoRig, Vio};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;
use yaml_rust2::{Yaml, YamlEmitter, YamlLoader};

/// Stereo VIO on a EuRoC sequence.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// The `mav0` folder.
    mav0: PathBuf,
    /// Output trajectory (TUM).
    #[arg(long)]
    out: PathBuf,
    /// YAML configuration (`frontend:` and `filter:` sections).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Process at most this many stereo frames.
    #[arg(long)]
    max_frames: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// The YAML text of a sub-map.
fn emit(y: &Yaml) -> Result<String, String> {
    let mut s = String::new();
    YamlEmitter::new(&mut s)
        .dump(y)
        .map_err(|e| e.to_string())?;
    Ok(s)
}

fn configs(path: Option<&PathBuf>) -> Result<(FrontEndConfig, FilterConfig), String> {
    let Some(path) = path else {
        return Ok((FrontEndConfig::default(), FilterConfig::default()));
    };
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let docs = YamlLoader::load_from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let doc = docs.first().cloned().unwrap_or(Yaml::Null);
    let (fe, fi) = (&doc["frontend"], &doc["filter"]);
    if fe.is_badvalue() && fi.is_badvalue() {
        let filter = FilterConfig::from_yaml_str(&text).map_err(|e| e.to_string())?;
        return Ok((FrontEndConfig::default(), filter));
    }
    if let Yaml::Hash(h) = &doc
        && let Some(k) = h
            .keys()
            .find(|k| !matches!(k.as_str(), Some("frontend" | "filter")))
    {
        return Err(format!("{}: unknown section {k:?}", path.display()));
    }
    let frontend = if fe.is_badvalue() {
        FrontEndConfig::default()
    } else {
        FrontEndConfig::from_yaml_str(&emit(fe)?).map_err(|e| e.to_string())?
    };
    let filter = if fi.is_badvalue() {
        FilterConfig::default()
    } else {
        FilterConfig::from_yaml_str(&emit(fi)?).map_err(|e| e.to_string())?
    };
    Ok((frontend, filter))
}

/// `(median, p99)` of a sample, milliseconds.
fn stats(v: &mut [f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize] * 1e3;
    (at(0.5), at(0.99))
}

fn run(args: &Args) -> Result<(), String> {
    let (frontend_cfg, mut filter_cfg) = configs(args.config.as_ref())?;
    let seq = load_euroc_sequence(&args.mav0).map_err(|e| e.to_string())?;
    let t_c1_c0 = seq.cam1.t_body_sensor.inverse() * seq.cam0.t_body_sensor;
    filter_cfg.t_body_cam0 = seq.cam0.t_body_sensor;
    filter_cfg.t_cam1_cam0 = t_c1_c0;
    let rig =
        StereoRig::new(seq.cam0.camera, seq.cam1.camera, t_c1_c0).map_err(|e| e.to_string())?;
    let frontend = FrontEnd::new(rig, frontend_cfg).map_err(|e| e.to_string())?;
    let filter = Filter::new(filter_cfg).map_err(|e| e.to_string())?;
    let mut vio = Vio::new(frontend, filter);
    let frames = &seq.frames[..seq.frames.len().min(args.max_frames.unwrap_or(usize::MAX))];
    if seq.missing_images > 0 {
        eprintln!(
            "note: {} listed images are missing; skipped",
            seq.missing_images
        );
    }
    let file = std::fs::File::create(&args.out)
        .map_err(|e| format!("cannot create {}: {e}", args.out.display()))?;
    let mut out = std::io::BufWriter::new(file);
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(frames.len() as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames {elapsed} {msg}")
            .map_err(|e| e.to_string())?,
    );
    let (mut t_front, mut t_filter) = (Vec::new(), Vec::new());
    let (mut features, mut written) = (0usize, 0usize);
    let mut imu = seq.imu.iter().peekable();
    for frame in frames {
        let t = frame.timestamp();
        while let Some(s) = imu.next_if(|s| s.timestamp <= t) {
            if let Err(e) = vio.process_imu(s) {
                bar.suspend(|| eprintln!("IMU sample at {:.6} s skipped: {e}", s.timestamp));
            }
        }
        let read = |p: &PathBuf| {
            image::open(p)
                .map(|i| i.into_luma8())
                .map_err(|e| format!("cannot read {}: {e}", p.display()))
        };
        let (left, right) = (read(&frame.left)?, read(&frame.right)?);
        let start = Instant::now();
        let obs = match vio.track(t, &left, &right) {
            Ok(obs) => obs,
            Err(e) => {
                bar.suspend(|| eprintln!("frame {} skipped: {e}", frame.timestamp_ns));
                bar.inc(1);
                continue;
            }
        };
        let mid = Instant::now();
        let report = vio.update(&obs);
        t_front.push((mid - start).as_secs_f64());
        t_filter.push(mid.elapsed().as_secs_f64());
        features += obs.observations.len();
        match report {
            Ok(r) if r.filter.initialized => {
                let p = vio.filter().pose();
                let (v, q) = (p.translation.vector, p.rotation.coords);
                writeln!(
                    out,
                    "{t:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
                    v.x, v.y, v.z, q.x, q.y, q.z, q.w
                )
                .map_err(|e| format!("cannot write {}: {e}", args.out.display()))?;
                written += 1;
            }
            Ok(_) => {}
            Err(e) => bar.suspend(|| eprintln!("frame {} not fused: {e}", frame.timestamp_ns)),
        }
        bar.set_message(format!("{} features", obs.observations.len()));
        bar.inc(1);
    }
    bar.finish_and_clear();
    out.flush()
        .map_err(|e| format!("cannot write {}: {e}", args.out.display()))?;
    let n = t_front.len();
    let (fm, f99) = stats(&mut t_front);
    let (km, k99) = stats(&mut t_filter);
    println!(
        "frames          {n} processed, {written} poses written to {}",
        args.out.display()
    );
    println!("front end       median {fm:.2} ms, p99 {f99:.2} ms");
    println!("filter          median {km:.2} ms, p99 {k99:.2} ms");
    println!(
        "features        {:.1} tracked per frame (mean)",
        features as f64 / n.max(1) as f64
    );
    let f = vio.filter();
    if f.is_initialized() {
        let (p, bg) = (f.position(), f.gyro_bias());
        println!("final position  {:.4} {:.4} {:.4} m", p.x, p.y, p.z);
        println!("gyro bias       {:.5} {:.5} {:.5} rad/s", bg.x, bg.y, bg.z);
    } else {
        println!("the filter never initialised (no still second of IMU data)");
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("euroc: {e}");
            ExitCode::FAILURE
        }
    }
}
