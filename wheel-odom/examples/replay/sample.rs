//! The built-in sample: a synthetic drive of the paper's vehicle, sampled as its encoder board
//! would (every 5 ms, cumulative 32-bit counts starting just below the wrap).
//!
//! The path is a rounded rectangle driven counter-clockwise at 0.8 m/s — 10 m and 6 m
//! straights joined by four quarter circles of 2 m radius, so it closes on itself by
//! construction — followed by a 360° turn on the spot and 3 m in reverse. Its true end pose is
//! therefore known without integrating anything: (−3 m, 0 m, 0 rad), heading unwrapped 4π.

/// One piece of the drive: duration (s), speed (m/s) and yaw rate (rad/s), both constant.
struct Segment {
    duration: f64,
    v: f64,
    omega: f64,
}

/// Where the drive ends by construction, and its total heading change.
pub const EXPECTED_END: (f64, f64, f64) = (-3.0, 0.0, 0.0);
/// The total heading change of the drive, rad.
pub const EXPECTED_YAW_UNWRAPPED: f64 = 4.0 * std::f64::consts::PI;

fn segments() -> Vec<Segment> {
    let (v, radius, pivot_rate) = (0.8, 2.0, 0.5);
    let quarter = Segment {
        duration: std::f64::consts::FRAC_PI_2 * radius / v,
        v,
        omega: v / radius,
    };
    let straight = |length: f64| Segment {
        duration: length / v,
        v,
        omega: 0.0,
    };
    let mut s = Vec::new();
    for length in [10.0, 6.0, 10.0, 6.0] {
        s.push(straight(length));
        s.push(Segment { ..quarter });
    }
    s.push(Segment {
        duration: 2.0 * std::f64::consts::PI / pivot_rate,
        v: 0.0,
        omega: pivot_rate,
    });
    s.push(Segment {
        duration: 3.0 / v,
        v: -v,
        omega: 0.0,
    });
    s
}

/// The drive as `(t, left, right)` rows: counts are the floor of the distance each wheel has
/// rolled in ticks, offset so that the 32-bit counters wrap during the first straight.
pub fn ticks(track_width: f64, metres_per_tick: (f64, f64)) -> Vec<(f64, i64, i64)> {
    const PERIOD: f64 = 0.005;
    const OFFSET: i64 = (1i64 << 32) - 200;
    let mut rows = Vec::new();
    let (mut t, mut s_l, mut s_r) = (0.0, 0.0, 0.0);
    let mut k = 0u64;
    let wrap = |s: f64, q: f64| (OFFSET + (s / q).floor() as i64).rem_euclid(1i64 << 32);
    rows.push((
        0.0,
        wrap(0.0, metres_per_tick.0),
        wrap(0.0, metres_per_tick.1),
    ));
    for seg in segments() {
        let v_l = seg.v - seg.omega * track_width / 2.0;
        let v_r = seg.v + seg.omega * track_width / 2.0;
        let end = t + seg.duration;
        // Sample at the board's fixed period; segment boundaries fall between samples.
        loop {
            let next = (k + 1) as f64 * PERIOD;
            if next > end {
                // Advance the wheel distances to the segment's end, then go on.
                s_l += v_l * (end - t);
                s_r += v_r * (end - t);
                t = end;
                break;
            }
            s_l += v_l * (next - t);
            s_r += v_r * (next - t);
            t = next;
            k += 1;
            rows.push((
                t,
                wrap(s_l, metres_per_tick.0),
                wrap(s_r, metres_per_tick.1),
            ));
        }
    }
    rows
}
