use msckf::filter::{Filter, FilterConfig};
use msckf::sim::{SimConfig, Simulation};

#[test]
fn explore2() {
    let sc = SimConfig {
        duration: 40.0,
        camera_rate: 10.0,
        max_features_per_frame: 80,
        landmarks: 800,
        ..SimConfig::default()
    };
    let sim = Simulation::run(&sc).unwrap();
    let mut cfg = FilterConfig::default();
    cfg.max_clones = 10;
    let mut f = Filter::new(cfg).unwrap();
    f.initialize(sim.start_time, sim.initial_state).unwrap();
    let t = std::time::Instant::now();
    for s in &sim.imu {
        f.process_imu(s).unwrap();
    }
    f.propagate_buffered();
    eprintln!("imu only {:?}", t.elapsed());
    let t = std::time::Instant::now();
    for _ in 0..8000 {
        let _ = msckf::filter::propagation::rk4_step(
            &sim.initial_state,
            &nalgebra::Vector3::new(0., 0., -9.81),
            &msckf::filter::propagation::ImuInterval {
                dt: 0.005,
                gyro0: sim.imu[0].gyro,
                gyro1: sim.imu[1].gyro,
                accel0: sim.imu[0].accel,
                accel1: sim.imu[1].accel,
            },
        );
    }
    eprintln!("rk4 only {:?}", t.elapsed());
    let (c0, _c1) = msckf::sim::euroc_cameras().unwrap();
    use msckf::CameraModel;
    let t = std::time::Instant::now();
    for i in 0..10000 {
        let _ = c0.project(&nalgebra::Vector3::new(0.1 + i as f64 * 1e-5, 0.2, 3.0));
    }
    eprintln!("10k project {:?}", t.elapsed());
    let t = std::time::Instant::now();
    for i in 0..10000 {
        let _ = c0.pixel_to_normalized(&nalgebra::Vector2::new(100.0 + i as f64 * 1e-3, 200.0));
    }
    eprintln!("10k unproject {:?}", t.elapsed());
    for px in [(367.0, 248.0), (100.0, 100.0), (20.0, 20.0), (700.0, 400.0)] {
        let (_, j) = c0
            .pixel_to_normalized_with_jacobian(&nalgebra::Vector2::new(px.0, px.1))
            .unwrap();
        eprintln!(
            "{px:?} noise amplification {:?}",
            (j * 458.0).norm() / 2f64.sqrt()
        );
    }
}
