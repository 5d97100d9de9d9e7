//! A 10 s camera outage in simulation (the IMU keeps coming, no frames): when the images
//! return, the first updates move the state by far more than in normal running, and the
//! OC-EKF's first estimates go stale (`docs/msckf.md`, *Stale first estimates*): the filter
//! moves them to the current estimates (never with `relinearize_distance: .inf`). With this
//! noisy IMU it also moves them in normal running, and stays consistent there. (After the
//! outage this simulated filter is not consistent, with or without the move — position ANEES
//! 19–24, orientation 10–11, printed, not asserted: the OC-EKF's propagation constraint takes
//! the first updates' large corrections into one step's `Φ`, `docs/benchmarks.md`, *Stale
//! first estimates*. On the real V1_01 runs the move is what restores the attitude.)
//! (The guard against moving them where that would add yaw information is exercised by
//! `filter_oc_vs_ekf.rs`, where it refuses thousands of moves.)

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{anees_bounds, config_for, nees3, perturbed_initial};
use msckf::filter::{ImuNoise, Msckf};
use msckf::sim::{Simulation, SimulationConfig};

const RUNS: usize = 10;
const FIRST_SEED: u64 = 4100;
const OUTAGE: (f64, f64) = (15.0, 25.0);
/// The start transient is over (in the first seconds the velocity prior's corrections can
/// move the first estimates too, legitimately: they lie along directions known to decimetres).
const SETTLED: f64 = 5.0;
/// The images are back; the NEES is averaged from here to the end.
const AFTER: f64 = 25.0;

/// One run: whether the first estimates moved after the images' return, and whether they moved
/// between `SETTLED` and the outage (or, without one, after `SETTLED`), and the position and orientation NEES per frame from `AFTER` on.
struct Outcome {
    moved_after_return: bool,
    moved_elsewhere: bool,
    nees: Vec<(f64, f64)>,
}

/// One run's outcomes: with the outage, without it, with the outage and `.inf`.
type Runs = (Outcome, Outcome, Outcome);
/// Which of a run's outcomes a line reports.
type Pick = fn(&Runs) -> &Outcome;

fn run(seed: u64, outage: bool, never_move: bool) -> Outcome {
    let sc = SimulationConfig {
        seed,
        duration: 35.0,
        camera_rate: 10.0,
        max_features_per_frame: 50,
        landmarks: 500,
        // A consumer-grade IMU (the datasheet densities × 30): 10 s of dead reckoning then drift
        // by decimetres, and the first updates back move the state by as much.
        noise: ImuNoise::default().scaled(30.0),
        ..SimulationConfig::default()
    };
    let sim = Simulation::run(&sc).unwrap();
    let mut cfg = config_for(&sim, &sc, true);
    // The default has no online reset: the outage's dead reckoning passes 8 m of position σ,
    // where msckf_vio's reset would restart the covariance at 1 cm around a pose metres off.
    assert_eq!(cfg.position_std_threshold, 0.0);
    if never_move {
        cfg.relinearize_distance = f64::INFINITY;
    }
    let init = perturbed_initial(&sim, &cfg, seed);
    let mut f = Msckf::new(cfg).unwrap();
    f.initialize(sim.start_time, init).unwrap();
    let t0 = sim.start_time;
    let mut imu = sim.imu.iter().peekable();
    let mut out = Outcome {
        moved_after_return: false,
        moved_elsewhere: false,
        nees: Vec::new(),
    };
    for fr in &sim.frames {
        while let Some(s) = imu.next_if(|s| s.stamp <= fr.stamp) {
            f.process_imu(s).unwrap();
        }
        let t = fr.stamp - t0;
        if outage && t >= OUTAGE.0 && t < OUTAGE.1 {
            continue;
        }
        // A front end loses every track in 10 s without images: the features after the
        // outage are new ones (ids of their own).
        let mut frame = fr.clone();
        if outage && t >= OUTAGE.1 {
            for o in &mut frame.observations {
                o.id += 1 << 40;
            }
        }
        let r = f.process_frame(&frame).unwrap();
        if r.relinearized {
            if outage && t >= OUTAGE.1 {
                out.moved_after_return = true;
            } else if t >= SETTLED {
                out.moved_elsewhere = true;
            }
        }
        if t >= AFTER {
            let gt = sim.ground_truth_at(f.stamp()).unwrap();
            let p = f.imu_covariance();
            let dp = gt.position - f.position();
            let dq = (gt.orientation * f.orientation().inverse()).scaled_axis();
            out.nees.push((
                nees3(&dp, &p.fixed_view::<3, 3>(12, 12).into_owned()),
                nees3(&dq, &p.fixed_view::<3, 3>(0, 0).into_owned()),
            ));
        }
    }
    out
}

#[test]
fn first_estimates_move_after_an_outage_and_the_guard_keeps_normal_running_consistent() {
    let seeds: Vec<u64> = (0..RUNS as u64).map(|k| FIRST_SEED + k).collect();
    let runs = common::on_two_threads(&seeds, |seed| {
        (
            run(seed, true, false),
            run(seed, false, false),
            run(seed, true, true),
        )
    });
    let returned = runs.iter().filter(|(o, _, _)| o.moved_after_return).count();
    eprintln!("first estimates moved on the images' return in {returned} of {RUNS} runs");
    // The outage makes them stale in most runs; `.inf` never moves them. (With this noisy IMU
    // corrections beyond 5 cm also happen in normal running, and the guard lets some moves
    // through there too: on the real V1_01 runs, with no outage, none happened.)
    assert!(2 * returned > RUNS, "moved in {returned} of {RUNS} runs");
    for (k, (_, _, never)) in runs.iter().enumerate() {
        assert!(
            !never.moved_after_return && !never.moved_elsewhere,
            "run {k}: moved with .inf"
        );
    }
    // ANEES over the runs, frame by frame from the return, then averaged over the frames.
    let ((_, upper), _) = anees_bounds(RUNS);
    let which: [(&str, Pick); 3] = [
        ("never moved", |r| &r.2),
        ("after the outage", |r| &r.0),
        ("without one", |r| &r.1),
    ];
    for (name, of) in which {
        let anees = |pick: fn(&(f64, f64)) -> f64| -> f64 {
            let frames = of(&runs[0]).nees.len();
            (0..frames)
                .map(|i| runs.iter().map(|r| pick(&of(r).nees[i])).sum::<f64>() / RUNS as f64)
                .sum::<f64>()
                / frames as f64
        };
        let (position, orientation) = (anees(|n| n.0), anees(|n| n.1));
        eprintln!(
            "{name}: ANEES position {position:.2}, orientation {orientation:.2} from {AFTER} s (upper bound {upper:.2})"
        );
        if name == "without one" {
            assert!(position < upper && orientation < upper, "{name}");
        }
    }
}
