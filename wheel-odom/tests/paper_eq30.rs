//! The paper's printed eq. (30) has a sign error: this shows the circle check catches it,
//! while the corrected integration passes the same check.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{TICK, TRACK, drive, odometer, on_the_circle};

/// One step of the paper's eqs. (26)–(33) exactly as printed.
fn paper_step(pose: (f64, f64, f64), dl: f64, dr: f64) -> (f64, f64, f64) {
    let (x, y, psi) = pose;
    let rc = TRACK / 2.0 * (dr + dl) / (dr - dl); // eq. (26)
    let dpsi = (dr - dl) / TRACK; // eq. (28)
    let dx = rc * (psi.cos() * dpsi.sin() - psi.sin() * (1.0 - dpsi.cos())); // eq. (29)
    let dy = rc * (psi.sin() * dpsi.sin() - psi.cos() * (1.0 - dpsi.cos())); // eq. (30), as printed
    (x + dx, y + dy, psi + dpsi)
}

#[test]
fn printed_eq30_misses_the_quarter_circle_and_the_corrected_form_does_not() {
    // Left 2, right 3 ticks per step: R_c = 2.4375 m; 90 steps turn ≈ 1.566 rad.
    let steps: i64 = 90;
    let rc = TRACK / 2.0 * 5.0;
    let mut paper = (0.0, 0.0, 0.0);
    for _ in 0..steps {
        paper = paper_step(paper, 2.0 * TICK, 3.0 * TICK);
    }
    let (total_l, total_r) = (2 * steps, 3 * steps);
    // The very check the analytic tests apply fails for the printed equation …
    assert!(!on_the_circle(paper.0, paper.1, total_l, total_r));
    // … and by a lot: NOTES item 1 says about 4.3 cm after a quarter circle.
    let yaw = steps as f64 * TICK / TRACK;
    let (x, y) = (rc * yaw.sin(), rc * (1.0 - yaw.cos()));
    let paper_error = ((paper.0 - x).powi(2) + (paper.1 - y).powi(2)).sqrt();
    assert!(
        paper_error > 0.04,
        "the printed eq. 30 is only {paper_error} m off"
    );

    let mut odom = odometer();
    drive(&mut odom, &vec![(2, 3); steps as usize]);
    let p = odom.pose();
    assert!(on_the_circle(p.x, p.y, total_l, total_r));
}
