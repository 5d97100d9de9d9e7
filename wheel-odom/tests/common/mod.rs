//! Helpers shared by the integration tests.
#![allow(dead_code)]

use wheel_odom::{Odometer, OdometerConfig, TickSample};

/// Metres per tick of the paper's vehicle: 2π · 0.27 m / 100.
pub const TICK: f64 = 2.0 * core::f64::consts::PI * 0.27 / 100.0;
/// The paper's track width, m.
pub const TRACK: f64 = 0.975;

/// The paper's vehicle with the speed check off, so that test steps can be arbitrarily long.
pub fn odometer() -> Odometer {
    Odometer::new(OdometerConfig {
        max_wheel_speed: f64::INFINITY,
        ..OdometerConfig::default()
    })
    .expect("valid configuration")
}

/// Feeds per-step tick deltas (starting from counts 0 at t = 0, 1 s per step).
pub fn drive(odom: &mut Odometer, deltas: &[(i64, i64)]) {
    let (mut l, mut r) = (0i64, 0i64);
    odom.update(TickSample::new(0.0, 0, 0)).expect("reference");
    for (k, &(dl, dr)) in deltas.iter().enumerate() {
        l += dl;
        r += dr;
        odom.update(TickSample::new((k + 1) as f64, l, r))
            .expect("valid sample");
    }
}

/// The end pose of a constant-curvature arc of `total_l`, `total_r` ticks from the origin: on
/// the circle of radius R_c centred at (0, R_c).
pub fn circle_end(total_l: i64, total_r: i64) -> (f64, f64, f64) {
    let (dl, dr) = (total_l as f64 * TICK, total_r as f64 * TICK);
    let yaw = (dr - dl) / TRACK;
    let rc = TRACK / 2.0 * (dr + dl) / (dr - dl);
    (rc * yaw.sin(), rc * (1.0 - yaw.cos()), yaw)
}

/// The circle check of the analytic tests: within 1e-9 m of the analytic end point.
pub fn on_the_circle(x: f64, y: f64, total_l: i64, total_r: i64) -> bool {
    let (cx, cy, _) = circle_end(total_l, total_r);
    (x - cx).abs() < 1e-9 && (y - cy).abs() < 1e-9
}
