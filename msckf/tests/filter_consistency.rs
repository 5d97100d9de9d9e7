//! Consistency of the filter over seeded simulated runs: the averaged NEES of position and
//! orientation lies inside the two-sided 95 % χ² bounds with the OC-EKF.
//!
//! With `MSCKF_COMPARE_OC=1` the same runs are repeated with the constraint off and both sets
//! of averages are printed (the difference is not asserted here: with the nearly known initial
//! heading of these runs it is within the run-to-run scatter; `filter_oc_vs_ekf.rs` asserts it
//! on a scenario where it is measurable, see `docs/msckf.md`).

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{config_for, run_filter};
use msckf::sim::{Simulation, SimulationConfig};

const RUNS: usize = 20;

/// One seed's runs: OC on, and OC off when compared.
type Pair = (common::RunResult, Option<common::RunResult>);

fn sim_config(seed: u64) -> SimulationConfig {
    SimulationConfig {
        seed,
        duration: 20.0,
        camera_rate: 10.0,
        max_features_per_frame: 50,
        landmarks: 500,
        ..SimulationConfig::default()
    }
}

struct Averages {
    position: f64,
    orientation: f64,
    yaw: f64,
    gated_fraction: f64,
}

/// Runs all seeds (two threads) with OC on and off; returns the time-averaged ANEES.
fn run_all(compare: bool) -> (Averages, Option<Averages>) {
    let seeds: Vec<u64> = (0..RUNS as u64).map(|k| 1000 + k).collect();
    let results = common::on_two_threads(&seeds, |seed| {
        let sc = sim_config(seed);
        let sim = Simulation::run(&sc).expect("valid simulation");
        let on = run_filter(&sim, config_for(&sim, &sc, true), seed);
        let off = compare.then(|| run_filter(&sim, config_for(&sim, &sc, false), seed));
        (on, off)
    });
    let avg = |pick: &dyn Fn(&Pair) -> &common::RunResult,
               field: &dyn Fn(&common::RunResult) -> &Vec<f64>| {
        let k = field(pick(&results[0])).len();
        // ANEES at each frame (mean over runs), then its mean over the frames.
        (0..k)
            .map(|i| results.iter().map(|r| field(pick(r))[i]).sum::<f64>() / RUNS as f64)
            .sum::<f64>()
            / k as f64
    };
    let summarize = |pick: &dyn Fn(&Pair) -> &common::RunResult| {
        let used: usize = results.iter().map(|r| pick(r).used).sum();
        let gated: usize = results.iter().map(|r| pick(r).gated).sum();
        Averages {
            position: avg(pick, &|r| &r.nees_position),
            orientation: avg(pick, &|r| &r.nees_orientation),
            yaw: avg(pick, &|r| &r.nees_yaw),
            gated_fraction: gated as f64 / (used + gated) as f64,
        }
    };
    let on = summarize(&|r| &r.0);
    let off = compare.then(|| summarize(&|r| r.1.as_ref().expect("compared run")));
    (on, off)
}

#[test]
fn averaged_nees_of_position_and_orientation_inside_chi2_bounds_with_oc() {
    let compare = std::env::var("MSCKF_COMPARE_OC").is_ok_and(|v| v == "1");
    let (on, off) = run_all(compare);
    let ((lo3, hi3), (lo1, hi1)) = common::anees_bounds(RUNS);
    eprintln!(
        "OC on : ANEES position {:.3} orientation {:.3} yaw {:.3} (gated {:.1} %)",
        on.position,
        on.orientation,
        on.yaw,
        100.0 * on.gated_fraction
    );
    if let Some(off) = off {
        eprintln!(
            "OC off: ANEES position {:.3} orientation {:.3} yaw {:.3} (gated {:.1} %)",
            off.position,
            off.orientation,
            off.yaw,
            100.0 * off.gated_fraction
        );
    }
    eprintln!("bounds 3 dof [{lo3:.3}, {hi3:.3}], 1 dof [{lo1:.3}, {hi1:.3}]");
    assert!(
        (lo3..=hi3).contains(&on.position),
        "position ANEES {} outside [{lo3}, {hi3}]",
        on.position
    );
    assert!(
        (lo3..=hi3).contains(&on.orientation),
        "orientation ANEES {} outside [{lo3}, {hi3}]",
        on.orientation
    );
}
