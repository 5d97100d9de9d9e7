//! The odometer against closed-form answers: circles, straight lines, turns on the spot,
//! retraced paths.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use approx::assert_relative_eq;
use common::{TICK, TRACK, circle_end, drive, odometer, on_the_circle};
use core::f64::consts::PI;
use wheel_odom::{Odometer, OdometerConfig, TickSample};

#[test]
fn constant_curvature_lands_on_the_analytic_circle_for_any_number_of_steps() {
    // Left/right tick ratios giving several radii, both turn directions, forwards and back.
    for &(nl, nr) in &[(2, 3), (3, 2), (1, 5), (-2, -3), (7, 11), (0, 4), (-1, 3)] {
        for &steps in &[1usize, 2, 7, 100, 1000, 5000] {
            let mut odom = odometer();
            drive(&mut odom, &vec![(nl, nr); steps]);
            let (total_l, total_r) = (nl * steps as i64, nr * steps as i64);
            let (x, y, yaw) = circle_end(total_l, total_r);
            let p = odom.pose();
            assert!(
                on_the_circle(p.x, p.y, total_l, total_r),
                "({nl}, {nr}) × {steps}: ({}, {}) vs ({x}, {y})",
                p.x,
                p.y
            );
            assert_relative_eq!(odom.yaw_unwrapped(), yaw, epsilon = 1e-12);
        }
    }
}

#[test]
fn one_step_or_a_thousand_give_the_same_pose() {
    let mut one = odometer();
    drive(&mut one, &[(3000, 4000)]);
    let mut many = odometer();
    drive(&mut many, &vec![(3, 4); 1000]);
    let (a, b) = (one.pose(), many.pose());
    assert!((a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9);
    assert_relative_eq!(a.yaw, b.yaw, epsilon = 1e-12);
}

#[test]
fn every_intermediate_pose_stays_on_the_circle() {
    let mut odom = odometer();
    odom.update(TickSample::new(0.0, 0, 0)).unwrap();
    let rc = TRACK / 2.0 * 5.0; // ticks (2, 3) per step
    for k in 1..=2000i64 {
        odom.update(TickSample::new(k as f64, 2 * k, 3 * k))
            .unwrap();
        let p = odom.pose();
        let r = (p.x * p.x + (p.y - rc) * (p.y - rc)).sqrt();
        assert!((r - rc).abs() < 1e-9, "step {k}: radius {r}");
    }
}

#[test]
fn straight_line_distance_is_exact() {
    for &n in &[1i64, 3, -2, 17] {
        let mut odom = odometer();
        drive(&mut odom, &vec![(n, n); 500]);
        let p = odom.pose();
        assert_relative_eq!(p.x, 500.0 * n as f64 * TICK, max_relative = 1e-14);
        assert_eq!(p.y, 0.0);
        assert_eq!(p.yaw, 0.0);
    }
}

#[test]
fn straight_line_follows_the_initial_heading() {
    let mut odom = Odometer::new(OdometerConfig {
        max_wheel_speed: f64::INFINITY,
        initial_pose: wheel_odom::Pose2::new(1.0, -2.0, 2.0),
        ..OdometerConfig::default()
    })
    .unwrap();
    drive(&mut odom, &vec![(4, 4); 250]);
    let d = 1000.0 * TICK;
    let p = odom.pose();
    assert_relative_eq!(p.x, 1.0 + d * 2.0f64.cos(), epsilon = 1e-12);
    assert_relative_eq!(p.y, -2.0 + d * 2.0f64.sin(), epsilon = 1e-12);
}

#[test]
fn turning_on_the_spot_keeps_the_position() {
    let mut odom = odometer();
    drive(&mut odom, &vec![(-3, 3); 400]);
    let p = odom.pose();
    assert_eq!((p.x, p.y), (0.0, 0.0));
    let yaw = 400.0 * 6.0 * TICK / TRACK;
    assert_relative_eq!(odom.yaw_unwrapped(), yaw, epsilon = 1e-12);
    // Wrapped into (−π, π] and equal modulo 2π.
    assert!(p.yaw > -PI && p.yaw <= PI);
    assert_relative_eq!((yaw - p.yaw).rem_euclid(2.0 * PI), 0.0, epsilon = 1e-9);
}

#[test]
fn driving_a_path_then_reversing_it_returns_to_the_start() {
    // A made-up path: straights, both turn directions, pivots, reversing.
    let path: Vec<(i64, i64)> = (0..3000)
        .map(|k| match (k / 250) % 6 {
            0 => (3, 3),
            1 => (2, 4),
            2 => (5, 1),
            3 => (-2, 2),
            4 => (-3, -1),
            _ => (1, 0),
        })
        .collect();
    let back: Vec<(i64, i64)> = path.iter().rev().map(|&(l, r)| (-l, -r)).collect();
    let mut odom = odometer();
    let mut all = path.clone();
    all.extend(back);
    drive(&mut odom, &all);
    let p = odom.pose();
    assert!(p.x.abs() < 1e-9 && p.y.abs() < 1e-9, "({}, {})", p.x, p.y);
    assert!(odom.yaw_unwrapped().abs() < 1e-12);
}

#[test]
fn the_same_circle_in_single_precision() {
    let mut odom: Odometer<f32> = Odometer::new(OdometerConfig {
        max_wheel_speed: f64::INFINITY,
        ..OdometerConfig::default()
    })
    .unwrap();
    odom.update(TickSample::new(0.0, 0, 0)).unwrap();
    for k in 1..=90i64 {
        odom.update(TickSample::new(k as f64, 2 * k, 3 * k))
            .unwrap();
    }
    let (x, y, _) = circle_end(180, 270);
    let p = odom.pose();
    assert!((f64::from(p.x) - x).abs() < 1e-5 && (f64::from(p.y) - y).abs() < 1e-5);
}

#[test]
fn velocity_over_the_window_recovers_a_constant_speed() {
    // 1 m/s on both wheels sampled every 5 ms: about 0.29 ticks per sample.
    let mut odom = odometer();
    odom.update(TickSample::new(0.0, 0, 0)).unwrap();
    for k in 1..=400 {
        let t = k as f64 * 0.005;
        let ticks = (1.0 * t / TICK).floor() as i64;
        odom.update(TickSample::new(t, ticks, ticks)).unwrap();
    }
    let tw = odom.twist();
    assert!(tw.baseline >= 0.25 - 1e-9);
    // Quantisation: at most one tick over the baseline.
    assert!(
        (tw.v - 1.0).abs() <= TICK / tw.baseline + 1e-12,
        "v = {}",
        tw.v
    );
    assert_eq!(tw.omega, 0.0);
    // The reported standard deviation is of the order of the quantisation error.
    let sd = tw.covariance[(0, 0)].sqrt();
    assert!(
        sd > 0.2 * TICK / tw.baseline && sd < TICK / tw.baseline,
        "sd = {sd}"
    );
}
