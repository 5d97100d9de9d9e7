//! Shared helpers of the filter tests: run the filter on a simulation and collect errors.
#![allow(dead_code)]

use msckf::filter::chi2::chi2_quantile;
use msckf::filter::{ImuState, InitialStd, Msckf, MsckfConfig, UpdateReport};
use msckf::sim::{Gaussian, Simulation, SimulationConfig};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// Errors and covariances of one run at every frame.
pub struct RunResult {
    /// Position NEES (3 dof) per frame.
    pub nees_position: Vec<f64>,
    /// Orientation NEES (3 dof) per frame.
    pub nees_orientation: Vec<f64>,
    /// Yaw NEES (1 dof, world z component of the orientation error) per frame.
    pub nees_yaw: Vec<f64>,
    /// The filter's yaw variance per frame: the world z diagonal entry of the orientation
    /// block of `P`, rad² (truth-free).
    pub yaw_variance: Vec<f64>,
    /// Estimated positions per frame.
    pub est: Vec<Vector3<f64>>,
    /// True positions per frame.
    pub truth: Vec<Vector3<f64>>,
    /// Features used / gated over the run.
    pub used: usize,
    /// Features rejected by the gate.
    pub gated: usize,
}

/// `eᵀ P⁻¹ e` of a 3-vector error against its 3 × 3 covariance.
pub fn nees3(e: &Vector3<f64>, p: &Matrix3<f64>) -> f64 {
    let ch = p
        .cholesky()
        .expect("covariance block must be positive definite");
    e.dot(&ch.solve(e))
}

/// The filter configuration matching a simulation (extrinsics, initial uncertainty).
pub fn config_for(sim: &Simulation, sc: &SimulationConfig, oc: bool) -> MsckfConfig {
    MsckfConfig {
        t_body_cam0: sim.t_body_cam0,
        t_cam1_cam0: sim.t_cam1_cam0,
        observability_constraint: oc,
        noise: sc.noise,
        initial_std: InitialStd {
            gyro_bias: sc.initial_gyro_bias_std,
            accel_bias: sc.initial_accel_bias_std,
            velocity: 0.05,
            roll_pitch: 0.005,
            // The initial yaw error is unobservable and never corrected: a large draw would
            // dominate the time-averaged NEES of every run, so the world heading starts
            // nearly known.
            yaw: 1e-3,
            position: 0.01,
            ..InitialStd::default()
        },
        // EuRoC's strong barrel distortion stretches 1 px of noise up to ~1.6× in normalised
        // coordinates towards the image border (measured from the camera Jacobian); 1.3 px is
        // about the RMS over the image.
        observation_sigma: 1.3 * sc.pixel_sigma / 458.0,
        ..MsckfConfig::default()
    }
}

/// The initial state drawn from the filter's initial distribution around the truth.
pub fn perturbed_initial(sim: &Simulation, cfg: &MsckfConfig, seed: u64) -> ImuState {
    let mut g = Gaussian::new(seed ^ 0x5151);
    let s = &cfg.initial_std;
    let t = sim.initial_state;
    let dth = Vector3::new(
        g.normal() * s.roll_pitch,
        g.normal() * s.roll_pitch,
        g.normal() * s.yaw,
    );
    ImuState {
        orientation: UnitQuaternion::from_scaled_axis(dth) * t.orientation,
        gyro_bias: Vector3::zeros(),
        velocity: t.velocity + g.vector(s.velocity),
        accel_bias: Vector3::zeros(),
        position: t.position + g.vector(s.position),
    }
}

/// `f(seed)` for every seed, on two threads, in the order of `seeds`.
pub fn on_two_threads<T: Send>(seeds: &[u64], f: impl Fn(u64) -> T + Sync) -> Vec<T> {
    let f = &f;
    std::thread::scope(|s| {
        let handles: Vec<_> = seeds
            .chunks(seeds.len().div_ceil(2).max(1))
            .map(|chunk| s.spawn(move || chunk.iter().map(|&seed| f(seed)).collect::<Vec<_>>()))
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("run thread"))
            .collect()
    })
}

/// Two-sided 95 % bounds of the ANEES averaged over `runs` runs: `(lo, hi)` for 3 and for 1
/// degree of freedom.
pub fn anees_bounds(runs: usize) -> ((f64, f64), (f64, f64)) {
    let b = |dof: usize| {
        (
            chi2_quantile(0.025, dof * runs) / runs as f64,
            chi2_quantile(0.975, dof * runs) / runs as f64,
        )
    };
    (b(3), b(1))
}

/// Runs the filter from `init` over the simulation's IMU samples and frames, calling
/// `per_frame` after each frame; returns the filter.
pub fn drive(
    sim: &Simulation,
    cfg: MsckfConfig,
    init: ImuState,
    mut per_frame: impl FnMut(&Msckf, &UpdateReport),
) -> Msckf {
    let mut f = Msckf::new(cfg).expect("valid configuration");
    f.initialize(sim.start_time, init)
        .expect("finite initial state");
    let mut imu = sim.imu.iter().peekable();
    for fr in &sim.frames {
        while let Some(s) = imu.next_if(|s| s.stamp <= fr.stamp) {
            f.process_imu(s).expect("simulated IMU is valid");
        }
        let r = f.process_frame(fr).expect("simulated frame is valid");
        per_frame(&f, &r);
    }
    f
}

/// Runs the filter over the simulation from the initial state drawn for `seed`.
pub fn run_filter(sim: &Simulation, cfg: MsckfConfig, seed: u64) -> RunResult {
    let init = perturbed_initial(sim, &cfg, seed);
    let mut out = RunResult {
        nees_position: Vec::new(),
        nees_orientation: Vec::new(),
        nees_yaw: Vec::new(),
        yaw_variance: Vec::new(),
        est: Vec::new(),
        truth: Vec::new(),
        used: 0,
        gated: 0,
    };
    drive(sim, cfg, init, |f, r| {
        out.used += r.features_used;
        out.gated += r.features_gated;
        let gt = sim.ground_truth_at(f.stamp()).expect("inside the run");
        let p = f.imu_covariance();
        let dp = gt.position - f.position();
        let dq = (gt.orientation * f.orientation().inverse()).scaled_axis();
        out.nees_position
            .push(nees3(&dp, &p.fixed_view::<3, 3>(12, 12).into_owned()));
        out.nees_orientation
            .push(nees3(&dq, &p.fixed_view::<3, 3>(0, 0).into_owned()));
        out.nees_yaw.push(dq.z * dq.z / p[(2, 2)]);
        out.yaw_variance.push(p[(2, 2)]);
        out.est.push(f.position());
        out.truth.push(gt.position);
    });
    out
}
