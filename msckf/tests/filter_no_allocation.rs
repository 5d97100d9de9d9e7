//! The filter's hot path (IMU samples, frames with propagation, augmentation, triangulation,
//! updates and pruning) allocates nothing after set-up: a counting global allocator (test-only)
//! wraps the system allocator.

use msckf::filter::{Msckf, MsckfConfig};
use msckf::sim::{Simulation, SimulationConfig};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: `unsafe` is needed to implement `GlobalAlloc` (a test-only allocator, not part of the
// library, which forbids unsafe code). Every call is forwarded unchanged to `System`, which
// upholds the trait's contract; the wrapper only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        // SAFETY: same layout, forwarded to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_allocation();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

thread_local! {
    /// Set on the thread under test only: the test harness's own threads allocate meanwhile.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn count_allocation() {
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn imu_and_frame_processing_do_not_allocate_after_set_up() {
    let sim = Simulation::run(&SimulationConfig {
        duration: 8.0,
        camera_rate: 10.0,
        max_features_per_frame: 60,
        landmarks: 500,
        ..SimulationConfig::default()
    })
    .expect("simulation");
    let cfg = MsckfConfig {
        t_body_cam0: sim.t_body_cam0,
        t_cam1_cam0: sim.t_cam1_cam0,
        max_clones: 10,
        ..MsckfConfig::default()
    };
    let mut f = Msckf::new(cfg).expect("config");
    f.initialize(sim.start_time, sim.initial_state)
        .expect("init");
    COUNTING.with(|c| c.set(true));
    let mut imu = sim.imu.iter().peekable();
    let (mut updates, mut checked) = (0, 0);
    for (k, fr) in sim.frames.iter().enumerate() {
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        while let Some(s) = imu.next_if(|s| s.stamp <= fr.stamp) {
            f.process_imu(s).expect("valid");
        }
        let r = f.process_frame(fr).expect("valid");
        let after = ALLOCATIONS.load(Ordering::Relaxed);
        assert_eq!(after - before, 0, "frame {k} allocated ({r:?})");
        checked += 1;
        updates += r.updates;
    }
    COUNTING.with(|c| c.set(false));
    assert!(
        checked > 60 && updates > 60,
        "{checked} frames, {updates} updates"
    );
}
