//! `Odometer::update` allocates nothing after construction: this test binary installs a global
//! allocator that counts, and drives a long stream (moving, idle, refused samples, resyncs)
//! through an odometer built beforehand. It holds a single test so that no other thread
//! allocates while it counts.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use wheel_odom::{Odometer, OdometerConfig, TickSample};

/// Forwards to the system allocator and counts allocations.
struct CountingAllocator;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: implementing `GlobalAlloc` is `unsafe` by definition. This test-only wrapper forwards
// every call unchanged to `System`, which upholds the trait's contract, and only counts; the
// library itself keeps `#![forbid(unsafe_code)]`.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        // SAFETY: the caller's layout, passed on unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_allocation();
        // SAFETY: the caller's arguments, passed on unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

thread_local! {
    /// Set on the thread under test only: the test harness's own threads allocate meanwhile.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

/// Counts an allocation if it happens on the thread under test (a const-initialised
/// thread-local without destructor: reading it allocates nothing).
fn count_allocation() {
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn updates_allocate_nothing_after_construction() {
    COUNTING.with(|c| c.set(true));
    let mut odom: Odometer = Odometer::new(OdometerConfig {
        velocity_capacity: 64,
        ..OdometerConfig::default()
    })
    .expect("valid configuration");
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let (mut l, mut r) = (0i64, 0i64);
    let mut refused = 0;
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
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    assert_eq!(refused, 20);
    assert_eq!(after - before, 0, "the update path allocated");
}
