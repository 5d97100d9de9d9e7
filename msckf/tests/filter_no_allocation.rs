//! The filter's hot path (IMU samples, frames with propagation, augmentation, triangulation,
//! updates and pruning) allocates nothing after set-up: a test-only counting allocator
//! (`allocation-counter`, per thread) around each frame.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use msckf::filter::{Msckf, MsckfConfig};
use msckf::sim::{Simulation, SimulationConfig};
#[test]
fn imu_and_frame_processing_do_not_allocate_after_set_up() {
    // The counter is live in this binary.
    assert_eq!(
        allocation_counter::measure(|| drop(std::hint::black_box(vec![0u8; 16]))).count_total,
        1
    );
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
    let mut imu = sim.imu.iter().peekable();
    let (mut updates, mut checked) = (0, 0);
    for (k, fr) in sim.frames.iter().enumerate() {
        let mut report = None;
        let info = allocation_counter::measure(|| {
            while let Some(s) = imu.next_if(|s| s.stamp <= fr.stamp) {
                f.process_imu(s).expect("valid");
            }
            report = Some(f.process_frame(fr).expect("valid"));
        });
        let r = report.expect("the frame was processed");
        assert_eq!(info.count_total, 0, "frame {k} allocated ({r:?})");
        checked += 1;
        updates += r.updates;
    }
    assert!(
        checked > 60 && updates > 60,
        "{checked} frames, {updates} updates"
    );
}
