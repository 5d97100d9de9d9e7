//! `Odometer::update` allocates nothing after construction: this test binary installs a global
//! allocator that counts, and drives a long stream (moving, idle, refused samples, resyncs)
//! through an odometer built beforehand. It holds a single test so that no other thread
//! allocates while it counts.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use wheel_odom::{Odometer, OdometerConfig, TickSample};

#[test]
fn updates_allocate_nothing_after_construction() {
    // The counter is live in this binary.
    assert_eq!(
        allocation_counter::measure(|| drop(std::hint::black_box(vec![0u8; 16]))).count_total,
        1
    );
    let mut odom: Odometer = Odometer::new(OdometerConfig {
        velocity_capacity: 64,
        ..OdometerConfig::default()
    })
    .expect("valid configuration");
    let (mut l, mut r) = (0i64, 0i64);
    let mut refused = 0;
    let info = allocation_counter::measure(|| {
        for k in 0..20_000u32 {
            let t = f64::from(k) * 0.005;
            // Curves, straights and idle samples; every 1000th sample a glitch, then a resync.
            l += i64::from(k % 3 == 0);
            r += i64::from(k % 2 == 0);
            if k % 1000 == 999 {
                refused += usize::from(odom.update(TickSample::new(t, l + 500, r)).is_err());
                odom.resync(TickSample::new(t, l, r)).expect("valid sample");
                continue;
            }
            odom.update(TickSample::new(t, l, r)).expect("valid sample");
            let _ = (odom.pose(), odom.twist(), odom.odometry());
        }
    });
    assert_eq!(refused, 20);
    assert_eq!(info.count_total, 0, "the update path allocated");
}
