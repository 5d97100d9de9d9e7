//! `ProfiledPath`: the speed profile against its limits (proptest over random drivable
//! polylines), the geometry against closed forms, the preview against a numerical integration of
//! the profile, the stop/dwell state machine, and the closed loop on the paper's car with
//! actuator lags on a course with hairpins, a 90° turn and a mid-course stop — against today's
//! constant-speed `PolylineReference` on the same course.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::cell::RefCell;
use std::f64::consts::{FRAC_PI_2, PI};
use std::rc::Rc;

use nmpc::ControllerSetup;
use nmpc::reference::{
    ArrivalTolerance, PathState, PolylineReference, ProfiledPath, Reference, SpeedLimits,
};
use nmpc::{
    Controller, ControllerOptions, KinematicBicycle, Ocp, Preview, RiccatiSqp, paper_preset,
};
use proptest::prelude::*;

/// Builds polylines like the apps do: straights by their end points, arcs densified.
struct Turtle {
    pts: Vec<[f64; 2]>,
    psi: f64,
}

impl Turtle {
    fn new() -> Self {
        Self {
            pts: vec![[0.0, 0.0]],
            psi: 0.0,
        }
    }
    fn here(&self) -> [f64; 2] {
        self.pts[self.pts.len() - 1]
    }
    fn length(&self) -> f64 {
        self.pts
            .windows(2)
            .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
            .sum()
    }
    fn straight(&mut self, len: f64) -> &mut Self {
        let p = self.here();
        self.pts
            .push([p[0] + len * self.psi.cos(), p[1] + len * self.psi.sin()]);
        self
    }
    /// An arc of `radius` turning by `angle` (left positive), points every ≤ `spacing` m.
    fn arc(&mut self, radius: f64, angle: f64, spacing: f64) -> &mut Self {
        let p = self.here();
        let side = angle.signum();
        let c = [
            p[0] - side * radius * self.psi.sin(),
            p[1] + side * radius * self.psi.cos(),
        ];
        let n = (angle.abs() * radius / spacing).ceil().max(1.0) as usize;
        let a0 = self.psi - side * FRAC_PI_2;
        for i in 1..=n {
            let a = a0 + angle * i as f64 / n as f64;
            self.pts
                .push([c[0] + radius * a.cos(), c[1] + radius * a.sin()]);
        }
        self.psi += angle;
        self
    }
    fn corner(&mut self, angle: f64) -> &mut Self {
        self.psi += angle;
        self
    }
}

fn steering(l: &SpeedLimits, kappa: f64) -> f64 {
    (l.wheelbase * kappa)
        .atan()
        .clamp(-l.max_steering_angle, l.max_steering_angle)
}

/// Checks every property of the profile; returns a description of the first violation.
fn check_profile(path: &ProfiledPath) -> Result<(), String> {
    let l = *path.limits();
    let nodes: Vec<(f64, f64)> = path.profile().collect();
    let rel = 1e-9;
    let kappa: Vec<f64> = nodes.iter().map(|n| path.sample(n.0).curvature).collect();
    for (j, &(s, v)) in nodes.iter().enumerate() {
        if !(s.is_finite() && v.is_finite() && v >= 0.0) {
            return Err(format!("node {j}: s {s} v {v}"));
        }
        let lateral = (l.max_lateral_acceleration / kappa[j].abs()).sqrt();
        let mut cap = l.max_speed.min(lateral.max(l.min_speed));
        if l.stop_approach_time > 0.0 {
            let target = path
                .stops()
                .iter()
                .map(|p| p.arc_length)
                .find(|&a| a >= s)
                .unwrap_or(path.length());
            cap = cap.min((target - s) / l.stop_approach_time);
        }
        if v > cap * (1.0 + rel) {
            return Err(format!(
                "node {j} at {s}: v {v} above {cap} (κ {})",
                kappa[j]
            ));
        }
    }
    for j in 0..nodes.len() - 1 {
        let ((s0, v0), (s1, v1)) = (nodes[j], nodes[j + 1]);
        let ds = s1 - s0;
        if ds <= 0.0 {
            return Err(format!("nodes {j}: not increasing {s0} {s1}"));
        }
        let dv2 = v1 * v1 - v0 * v0;
        if dv2 > 2.0 * l.max_acceleration * ds * (1.0 + rel) + 1e-12 {
            return Err(format!("interval {j} at {s0}: accelerates {dv2} over {ds}"));
        }
        if -dv2 > 2.0 * l.max_deceleration * ds * (1.0 + rel) + 1e-12 {
            return Err(format!("interval {j} at {s0}: decelerates {dv2} over {ds}"));
        }
        let dd = (steering(&l, kappa[j + 1]) - steering(&l, kappa[j])).abs();
        let steer_cap = (l.max_steering_rate * ds / dd).max(l.min_speed);
        if v0.max(v1) > steer_cap * (1.0 + rel) {
            return Err(format!(
                "interval {j} at {s0}: v {v0}/{v1} above the steering-rate speed {steer_cap}"
            ));
        }
        // The same, as time: driving the interval at the profile's constant acceleration
        // leaves the wheel enough time (unless the creep speed is in force).
        if v0.max(v1) > l.min_speed * (1.0 + rel) && v0 + v1 > 0.0 {
            let dt = 2.0 * ds / (v0 + v1);
            if dt * l.max_steering_rate < dd * (1.0 - 1e-9) {
                return Err(format!("interval {j}: δ changes {dd} in {dt} s"));
            }
        }
    }
    for stop in path.stops() {
        let v = path.speed_at(stop.arc_length);
        if v > 1e-3 {
            return Err(format!("speed {v} at the stop {}", stop.arc_length));
        }
    }
    if path.speed_at(path.length()) != 0.0 {
        return Err("speed at the end is not 0".into());
    }
    // No deadlock: every node that is not pinned to zero is moving, and the schedule is finite.
    let pinned = |s: f64| {
        s == 0.0
            || s == path.length()
            || path
                .stops()
                .iter()
                .any(|p| (p.arc_length - s).abs() <= 1e-6 * path.length().max(1.0))
    };
    for &(s, v) in &nodes {
        if v <= 0.0 && !pinned(s) {
            return Err(format!("zero speed at {s}, not a stop"));
        }
    }
    if !path.drive_time().is_finite() {
        return Err(format!("drive time {}", path.drive_time()));
    }
    for i in 0..=200 {
        let p = path.sample(path.length() * i as f64 / 200.0);
        if ![p.x, p.y, p.psi, p.speed, p.curvature]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(format!("sample {i}: {p:?}"));
        }
    }
    Ok(())
}

#[derive(Debug, Clone)]
enum Piece {
    Straight(f64),
    Arc(f64, f64, f64),
    Corner(f64),
    Repeat,
}

fn piece() -> impl Strategy<Value = Piece> {
    prop_oneof![
        (0.05..15.0f64).prop_map(Piece::Straight),
        (1.46..10.0f64, -PI..PI, 0.05..0.3f64).prop_map(|(r, a, h)| Piece::Arc(r, a, h)),
        (-3.1..3.1f64).prop_map(Piece::Corner),
        Just(Piece::Repeat),
    ]
}

fn limits() -> impl Strategy<Value = SpeedLimits> {
    (
        (0.3..2.0f64, 0.01..0.2f64, 0.1..3.0f64),
        (0.1..2.0f64, 0.1..2.0f64),
        (0.5..3.0f64, 0.2..1.2f64, 0.1..2.0f64),
        (
            0.1..1.5f64,
            0.02..0.2f64,
            prop_oneof![Just(0.0), 0.1..3.0f64],
        ),
    )
        .prop_map(
            |((v, vmin, lat), (acc, dec), (l, dmax, rate), (w, res, stop_t))| SpeedLimits {
                max_speed: v,
                min_speed: vmin.min(v),
                max_lateral_acceleration: lat,
                max_acceleration: acc,
                max_deceleration: dec,
                wheelbase: l,
                max_steering_angle: dmax,
                max_steering_rate: rate,
                curvature_window: w,
                resolution: res,
                stop_approach_time: stop_t,
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn profile_respects_every_limit(
        pieces in prop::collection::vec(piece(), 1..10),
        limits in limits(),
        stops in prop::collection::vec((0.0..=1.0f64, 0.0..5.0f64), 0..4),
        start in prop::option::of(0.0..2.0f64),
    ) {
        let mut t = Turtle::new();
        t.straight(1.0);
        for p in &pieces {
            match *p {
                Piece::Straight(l) => { t.straight(l); }
                Piece::Arc(r, a, h) => { t.arc(r, a, h); }
                Piece::Corner(a) => { t.corner(a).straight(0.5); }
                Piece::Repeat => { let q = t.here(); t.pts.push(q); }
            }
        }
        let mut path = ProfiledPath::new(&t.pts, limits).unwrap();
        if let Some(v) = start {
            path = path.with_start_speed(v).unwrap();
        }
        for &(f, dwell) in &stops {
            let s = f * path.length();
            path = path.with_stop(s, dwell).unwrap();
        }
        prop_assert_eq!(path.stops().len(), stops.len());
        if let Err(e) = check_profile(&path) {
            prop_assert!(false, "{}", e);
        }
    }
}

#[test]
fn densified_arcs_give_their_true_curvature_and_heading() {
    // Closed form: a circle of radius R has κ = 1/R and heading ψ0 + s/R; points every h.
    for (radius, h) in [(1.5, 0.2), (2.5, 0.1), (1.46, 0.25), (8.0, 0.25)] {
        let mut t = Turtle::new();
        t.straight(5.0).arc(radius, 1.5 * PI, h).straight(5.0);
        let path = ProfiledPath::new(&t.pts, SpeedLimits::paper()).unwrap();
        let w = path.limits().curvature_window;
        let arc_len = t.length() - 10.0; // the chords, ≈ 1.5 π R
        let mut worst_k = 0.0_f64;
        let mut worst_psi = 0.0_f64;
        let mut s = 5.0 + w + h;
        while s < 5.0 + arc_len - w - h {
            let p = path.sample(s);
            worst_k = worst_k.max((p.curvature * radius - 1.0).abs());
            // Heading of the circle at the point's angle around the centre (0, R).
            let a = (p.y - radius).atan2(p.x - 5.0) + FRAC_PI_2;
            let d = (p.psi - a).rem_euclid(2.0 * PI);
            worst_psi = worst_psi.max(d.min(2.0 * PI - d));
            s += 0.01;
        }
        assert!(
            worst_k < 0.01,
            "R {radius} h {h}: curvature error {worst_k}"
        );
        // A chord's direction differs from the tangent by up to half the vertex angle.
        assert!(
            worst_psi < 0.5 * h / radius + 1e-3,
            "R {radius}: heading {worst_psi}"
        );
        // Straights: no curvature beyond the kernel, heading exact.
        let p = path.sample(2.0);
        assert_eq!(p.curvature, 0.0);
        assert!(p.psi.abs() < 1e-12);
        let p = path.sample(path.length() - 1.0);
        assert_eq!(p.curvature, 0.0);
        let end_heading = (p.psi - 1.5 * PI).rem_euclid(2.0 * PI);
        assert!(end_heading.min(2.0 * PI - end_heading) < 1e-9, "{}", p.psi);
        // In the arc the lateral-acceleration limit sets the speed, √(a_lat R).
        let v = path.speed_at(5.0 + 0.5 * arc_len);
        let expect = (0.5 * radius).sqrt().min(1.0);
        assert!(
            (v - expect).abs() < 0.01 * expect,
            "R {radius}: {v} vs {expect}"
        );
    }
}

#[test]
fn sharp_corners_and_degenerate_polylines_slow_down_finitely() {
    let l = SpeedLimits::paper();
    let cases: Vec<Vec<[f64; 2]>> = vec![
        // 90° corner between long segments.
        vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]],
        // Reversal (180°), repeated points, a zig-zag.
        vec![[0.0, 0.0], [5.0, 0.0], [5.0, 0.0], [0.0, 0.0], [0.0, 0.0]],
        (0..60)
            .map(|i| [i as f64 * 0.05, if i % 2 == 0 { 0.0 } else { 0.05 }])
            .collect(),
        vec![[0.0, 0.0], [1e-6, 0.0], [1.0, 0.0]],
    ];
    for pts in cases {
        let path = ProfiledPath::new(&pts, l).unwrap();
        check_profile(&path).unwrap();
        let min_inner = path
            .profile()
            .filter(|&(s, _)| s > 0.5 && s < path.length() - 0.5)
            .map(|(_, v)| v)
            .fold(f64::INFINITY, f64::min);
        assert!(
            min_inner.is_infinite() || min_inner >= l.min_speed * (1.0 - 1e-12),
            "{min_inner}"
        );
        assert!(path.drive_time().is_finite() && path.drive_time() > 0.0);
    }
    // The 90° corner: slow there (the curvature ≈ 0.75 θ / w limits the speed at the corner,
    // the steering rate on the way in), at top speed between.
    let path = ProfiledPath::new(&[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]], l).unwrap();
    let corner = path.sample(10.0);
    let expect = (l.max_lateral_acceleration / (0.75 * FRAC_PI_2 / l.curvature_window)).sqrt();
    assert!(
        (corner.speed - expect).abs() < 0.05,
        "{corner:?} vs {expect}"
    );
    let slowest = path
        .profile()
        .filter(|&(s, _)| (s - 10.0).abs() < 2.0)
        .map(|(_, v)| v)
        .fold(f64::INFINITY, f64::min);
    assert!(
        slowest < 0.5 * corner.speed && slowest >= l.min_speed,
        "{slowest}"
    );
    assert!(path.speed_at(5.0) == 1.0 && path.speed_at(15.0) == 1.0);
}

#[test]
fn bad_input_is_rejected() {
    let pts = [[0.0, 0.0], [10.0, 0.0]];
    let mut l = SpeedLimits::paper();
    assert!(ProfiledPath::new(&pts, l).is_ok());
    l.max_speed = f64::NAN;
    assert!(ProfiledPath::new(&pts, l).is_err());
    l = SpeedLimits::paper();
    l.min_speed = 0.0;
    assert!(ProfiledPath::new(&pts, l).is_err());
    l = SpeedLimits::paper();
    l.max_steering_angle = 1.6;
    assert!(ProfiledPath::new(&pts, l).is_err());
    l = SpeedLimits::paper();
    l.max_deceleration = -1.0;
    assert!(ProfiledPath::new(&pts, l).is_err());
    l = SpeedLimits::paper();
    l.max_acceleration = f64::INFINITY;
    l.max_steering_rate = f64::INFINITY;
    check_profile(&ProfiledPath::new(&pts, l).unwrap()).unwrap();
    l = SpeedLimits::paper();
    l.resolution = 1e-9;
    assert!(ProfiledPath::new(&pts, l).is_err(), "too many nodes");
    let l = SpeedLimits::paper();
    assert!(ProfiledPath::new(&[[0.0, 0.0], [0.0, 0.0]], l).is_err());
    assert!(ProfiledPath::new(&[[0.0, 0.0], [f64::NAN, 0.0]], l).is_err());
    let path = ProfiledPath::new(&pts, l).unwrap();
    assert!(path.clone().with_stop(-0.1, 1.0).is_err());
    assert!(path.clone().with_stop(10.1, 1.0).is_err());
    assert!(path.clone().with_stop(f64::NAN, 1.0).is_err());
    assert!(path.clone().with_stop(5.0, f64::INFINITY).is_err());
    assert!(path.clone().with_start_speed(-1.0).is_err());
    assert!(
        path.clone()
            .with_arrival_tolerance(ArrivalTolerance {
                distance: 0.1,
                speed: 0.0
            })
            .is_err()
    );
    assert!(SpeedLimits::from_ocp(&paper_preset()).unwrap() == l);

    // fill: bad time or pose is an error and leaves the path's state alone.
    let ocp = paper_preset();
    let model = *ocp.model();
    let mut preview = Preview::for_ocp(&ocp);
    let mut path = path;
    path.fill(&model, 1.0, &[3.0, 0.0, 0.0], 0.1, &mut preview)
        .unwrap();
    let before = (path.progress(), path.state(), path.reference_point());
    assert!(
        path.fill(&model, 0.5, &[4.0, 0.0, 0.0], 0.1, &mut preview)
            .is_err()
    );
    assert!(
        path.fill(&model, f64::NAN, &[4.0, 0.0, 0.0], 0.1, &mut preview)
            .is_err()
    );
    assert!(
        path.fill(&model, 2.0, &[f64::NAN, 0.0, 0.0], 0.1, &mut preview)
            .is_err()
    );
    assert!(
        path.fill(&model, 2.0, &[4.0, 0.0], 0.1, &mut preview)
            .is_err()
    );
    assert_eq!(
        before,
        (path.progress(), path.state(), path.reference_point())
    );
}

#[test]
fn preview_follows_the_integrated_profile() {
    // Independent check of the schedule: integrate ds/dt = v(s) with small RK4 steps from the
    // vehicle's nearest point and compare with the preview's positions.
    let mut t = Turtle::new();
    t.straight(3.0).arc(1.5, PI, 0.2).straight(6.0);
    let path = ProfiledPath::new(&t.pts, SpeedLimits::paper())
        .unwrap()
        .with_start_speed(0.4)
        .unwrap();
    let ocp = paper_preset();
    let model = *ocp.model();
    let mut preview = Preview::for_ocp(&ocp);
    for s_start in [0.0, 1.0, 2.7, 4.0, 6.0, path.length() - 3.0] {
        // Progress is searched near the previous one: walk the vehicle there.
        let mut p = path.clone();
        let mut s_walk = 0.0_f64;
        let mut time = 0.0;
        loop {
            s_walk = (s_walk + 1.0).min(s_start);
            let at = p.sample(s_walk);
            p.fill(&model, time, &[at.x, at.y, at.psi], 0.1, &mut preview)
                .unwrap();
            time += 0.1;
            if s_walk >= s_start {
                break;
            }
        }
        assert!((p.progress() - s_start).abs() < 1e-6);
        let mut s = s_start;
        let h = 1e-3;
        for k in 0..=10 {
            let r = path.sample(s);
            let got = preview.state(k);
            let err = (got[0] - r.x).hypot(got[1] - r.y);
            assert!(err < 2e-3, "start {s_start}, k {k}: {err}");
            assert!(
                (preview.input(k.min(9))[0] - path.speed_at(s)).abs() < 0.02 || k == 10,
                "u_ref speed"
            );
            for _ in 0..100 {
                let f = |s: f64| path.speed_at(s);
                let k1 = f(s);
                let k2 = f(s + 0.5 * h * k1);
                let k3 = f(s + 0.5 * h * k2);
                let k4 = f(s + h * k3);
                s += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            }
        }
    }
}

/// A vehicle that lands exactly on the preview's next point every step (no dynamics): checks
/// the stop state machine alone.
#[test]
fn stops_hold_for_their_dwell_then_continue() {
    let pts = [[0.0, 0.0], [20.0, 0.0]];
    let path = ProfiledPath::new(&pts, SpeedLimits::paper())
        .unwrap()
        .with_stop(8.0, 3.0)
        .unwrap()
        .with_stop(8.0, 1.0)
        .unwrap()
        .with_stop(12.0, 0.0)
        .unwrap();
    assert!(path.travel_time() > path.drive_time() + 3.99);
    let ocp = paper_preset();
    let model = *ocp.model();
    let mut preview = Preview::for_ocp(&ocp);
    let mut p = path;
    let mut x = [0.0, 0.0, 0.0];
    let mut dwell_steps = [0usize; 3];
    let mut finished_at = None;
    let mut passed_12_without_stopping = false;
    let mut last_x = 0.0;
    for j in 0..600 {
        let time = j as f64 * 0.1;
        p.fill(&model, time, &x, 0.1, &mut preview).unwrap();
        if let PathState::Dwelling { stop, .. } = p.state() {
            dwell_steps[stop] += 1;
            assert_eq!(p.reference_point().speed, 0.0);
        }
        if p.is_finished() && finished_at.is_none() {
            finished_at = Some(time);
        }
        let next = preview.state(1);
        if last_x < 12.0 && next[0] > 12.0 && p.next_stop() == 2 {
            passed_12_without_stopping = true;
        }
        last_x = x[0];
        x = [next[0], next[1], next[2]];
    }
    // Arrival needs one still step (speed estimate ≤ 0.01 m/s), then exactly the dwell.
    assert_eq!(dwell_steps[0], 30, "{dwell_steps:?}");
    assert_eq!(dwell_steps[1], 10, "{dwell_steps:?}");
    assert!(!passed_12_without_stopping);
    assert!(finished_at.is_some());
    // Finished within the arrival speed's distance of the end (v ≤ d / T_stop).
    assert!((x[0] - 20.0).abs() < 0.02, "{}", x[0]);
}

#[test]
fn a_shared_handle_reads_the_state_and_a_held_borrow_is_an_error() {
    let ocp = paper_preset();
    let model = *ocp.model();
    let mut preview = Preview::for_ocp(&ocp);
    let path = ProfiledPath::new(&[[0.0, 0.0], [10.0, 0.0]], SpeedLimits::paper()).unwrap();
    let mut shared = Rc::new(RefCell::new(path));
    let handle = Rc::clone(&shared);
    shared
        .fill(&model, 0.0, &[1.0, 0.0, 0.0], 0.1, &mut preview)
        .unwrap();
    assert!((handle.borrow().progress() - 1.0).abs() < 1e-12);
    let held = handle.borrow();
    assert!(
        shared
            .fill(&model, 0.1, &[1.0, 0.0, 0.0], 0.1, &mut preview)
            .is_err()
    );
    drop(held);
}

// ---------------------------------------------------------------------------------------------
// Closed loop.

/// The real car's actuators: a first-order speed loop (τ = 0.5 s) and the 0.42 rad/s steering
/// rate limit on the commanded δ; kinematic bicycle integrated at 1 ms.
struct Plant {
    x: [f64; 3],
    v: f64,
    delta: f64,
}

impl Plant {
    fn step(&mut self, cmd: &[f64], dt: f64) {
        let h = 1e-3;
        let n = (dt / h).round() as usize;
        for _ in 0..n {
            self.v += (cmd[0] - self.v) * (1.0 - (-h / 0.5_f64).exp());
            let dd = (cmd[1] - self.delta).clamp(-0.42 * h, 0.42 * h);
            self.delta += dd;
            let psi_mid = self.x[2] + 0.5 * h * self.v * self.delta.tan();
            self.x[0] += h * self.v * psi_mid.cos();
            self.x[1] += h * self.v * psi_mid.sin();
            self.x[2] += h * self.v * self.delta.tan();
        }
    }
}

/// Cross-track error: distance from `p` to the polyline extended by 10 m straight beyond each
/// end (so running past the end is not counted as lateral error); brute force over every
/// segment.
fn cross_track(pts: &[[f64; 2]], p: [f64; 2]) -> f64 {
    let extend = |a: [f64; 2], b: [f64; 2]| {
        let l = (b[0] - a[0]).hypot(b[1] - a[1]);
        [
            b[0] + 10.0 * (b[0] - a[0]) / l,
            b[1] + 10.0 * (b[1] - a[1]) / l,
        ]
    };
    let n = pts.len();
    let mut ext = Vec::with_capacity(n + 2);
    ext.push(extend(pts[1], pts[0]));
    ext.extend_from_slice(pts);
    ext.push(extend(pts[n - 2], pts[n - 1]));
    ext.windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let l2 = dx * dx + dy * dy;
            let f = if l2 > 0.0 {
                (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (a[0] + f * dx - p[0]).hypot(a[1] + f * dy - p[1])
        })
        .fold(f64::INFINITY, f64::min)
}

/// The course: 30 m straight, 90° left at 2.5 m, 20 m, hairpin right at 1.5 m, 30 m (stop in
/// its middle), 90° left at 2.5 m, 20 m, hairpin left at 1.5 m, 16 m. Returns the waypoints and
/// the stop's arc length.
fn course() -> (Vec<[f64; 2]>, f64) {
    let mut t = Turtle::new();
    t.straight(30.0)
        .arc(2.5, FRAC_PI_2, 0.2)
        .straight(20.0)
        .arc(1.5, -PI, 0.2)
        .straight(15.0);
    let stop = t.length();
    t.straight(15.0)
        .arc(2.5, FRAC_PI_2, 0.2)
        .straight(20.0)
        .arc(1.5, PI, 0.2)
        .straight(16.0);
    (t.pts, stop)
}

struct Lap {
    rmse: f64,
    max: f64,
    longest_still_near_stop: f64,
    end_distance: f64,
    finished: bool,
    time: f64,
}

fn drive(
    ocp: Ocp<KinematicBicycle>,
    reference: Box<dyn Reference<KinematicBicycle>>,
    pts: &[[f64; 2]],
    stop: [f64; 2],
    max_time: f64,
    done: &dyn Fn(&Plant) -> bool,
) -> Lap {
    let solver = RiccatiSqp::new(&ocp).unwrap();
    let dt = ocp.dt();
    let mut ctrl = Controller::new(ControllerSetup {
        ocp,
        solver: Box::new(solver),
        reference,
        initial_input: vec![0.0, 0.0],
        options: ControllerOptions::default(),
    })
    .unwrap();
    let mut plant = Plant {
        x: [pts[0][0], pts[0][1], 0.0],
        v: 0.0,
        delta: 0.0,
    };
    let (mut sq, mut max, mut count) = (0.0, 0.0_f64, 0usize);
    let mut worst_at = [0.0; 2];
    let (mut still, mut longest) = (0.0_f64, 0.0_f64);
    let mut j = 0;
    let mut finished = false;
    while (j as f64) * dt < max_time {
        let time = j as f64 * dt;
        let cmd = ctrl.step(&plant.x, time).unwrap();
        let u = [cmd.input()[0], cmd.input()[1]];
        plant.step(&u, dt);
        j += 1;
        let e = cross_track(pts, [plant.x[0], plant.x[1]]);
        sq += e * e;
        if e > max {
            max = e;
            worst_at = [plant.x[0], plant.x[1]];
        }
        count += 1;
        let near_stop = (plant.x[0] - stop[0]).hypot(plant.x[1] - stop[1]) < 0.5;
        if near_stop && plant.v < 0.01 {
            still += dt;
            longest = longest.max(still);
        } else {
            still = 0.0;
        }
        if done(&plant) {
            finished = true;
            break;
        }
    }
    let end = pts[pts.len() - 1];
    eprintln!("worst cross-track error at {worst_at:?}");
    Lap {
        rmse: (sq / count as f64).sqrt(),
        max,
        longest_still_near_stop: longest,
        end_distance: (plant.x[0] - end[0]).hypot(plant.x[1] - end[1]),
        finished,
        time: j as f64 * dt,
    }
}

#[test]
fn closed_loop_course_with_stop_on_the_paper_car() {
    let (pts, stop_s) = course();
    let dwell = 3.0;
    let path = ProfiledPath::new(&pts, SpeedLimits::from_ocp(&paper_preset()).unwrap())
        .unwrap()
        .with_stop(stop_s, dwell)
        .unwrap();
    let stop_p = path.sample(stop_s);
    let stop_xy = [stop_p.x, stop_p.y];
    let end = pts[pts.len() - 1];
    let max_time = path.travel_time() + 30.0;
    eprintln!(
        "course {:.1} m, drive time {:.1} s, with dwell {:.1} s",
        path.length(),
        path.drive_time(),
        path.travel_time()
    );
    // The controller owns one handle, the test reads the path's state through the other.
    let run_profiled = |ocp: Ocp<KinematicBicycle>| {
        let shared = Rc::new(RefCell::new(path.clone()));
        let handle = Rc::clone(&shared);
        let lap = drive(ocp, Box::new(shared), &pts, stop_xy, max_time, &|_| {
            handle.borrow().is_finished()
        });
        assert_eq!(handle.borrow().next_stop(), 1, "the stop was visited");
        lap
    };
    let profiled = run_profiled(paper_preset());
    let feedforward = run_profiled(
        Ocp::new(
            KinematicBicycle::paper().with_steering_feedforward(true),
            paper_preset().config().clone(),
        )
        .unwrap(),
    );
    // Constant speed cannot stop mid-course: done when at rest near the end.
    let at_end = |p: &Plant| (p.x[0] - end[0]).hypot(p.x[1] - end[1]) < 0.3 && p.v < 1e-3;
    let constant = drive(
        paper_preset(),
        Box::new(PolylineReference::new(&pts, 1.0).unwrap()),
        &pts,
        stop_xy,
        max_time,
        &at_end,
    );
    for (name, lap) in [
        ("profiled", &profiled),
        ("profiled, steering feedforward", &feedforward),
        ("constant 1 m/s", &constant),
    ] {
        eprintln!(
            "{name}: cross-track rmse {:.4} m, max {:.4} m, still at the stop {:.1} s, \
             end {:.3} m from the last waypoint, {} after {:.1} s",
            lap.rmse,
            lap.max,
            lap.longest_still_near_stop,
            lap.end_distance,
            if lap.finished {
                "finished"
            } else {
                "not at rest at the end"
            },
            lap.time
        );
    }
    for lap in [&profiled, &feedforward] {
        assert!(lap.finished, "did not finish in {max_time} s");
        assert!(lap.rmse <= 0.10, "rmse {}", lap.rmse);
        assert!(lap.max <= 0.3, "max {}", lap.max);
        assert!(
            lap.longest_still_near_stop >= dwell,
            "still {}",
            lap.longest_still_near_stop
        );
        assert!(lap.end_distance <= 0.2, "end {}", lap.end_distance);
    }
    // Today's constant-speed reference on the same course: larger errors, no stop, and it runs
    // past the end.
    assert!(profiled.max < constant.max && profiled.rmse < constant.rmse);
    assert!(constant.longest_still_near_stop < 1.0);
    assert!(constant.end_distance > profiled.end_distance);
}
