use msckf::filter::{Filter, FilterConfig};
use msckf::sim::{SimConfig, Simulation};

#[test]
fn explore() {
    let t = std::time::Instant::now();
    let sc = SimConfig {
        duration: 40.0,
        camera_rate: 10.0,
        max_features_per_frame: 80,
        landmarks: 800,
        ..SimConfig::default()
    };
    let sim = Simulation::run(&sc).unwrap();
    eprintln!(
        "sim {:?} frames {} dist {:.1}",
        t.elapsed(),
        sim.frames.len(),
        sim.distance_travelled()
    );
    let nobs: usize = sim.frames.iter().map(|f| f.observations.len()).sum();
    eprintln!("mean obs {}", nobs as f64 / sim.frames.len() as f64);
    for oc in [true, false] {
        let t = std::time::Instant::now();
        let mut cfg = FilterConfig::default();
        cfg.max_clones = 10;
        cfg.observability_constraint = oc;
        cfg.t_body_cam0 = sim.t_body_cam0;
        cfg.t_cam1_cam0 = sim.t_cam1_cam0;
        let mut f = Filter::new(cfg).unwrap();
        f.initialize(sim.start_time, sim.initial_state).unwrap();
        let mut imu = sim.imu.iter().peekable();
        let (mut used, mut gated, mut untri) = (0, 0, 0);
        let mut nees_p = 0.0;
        let mut nees_q = 0.0;
        let mut n = 0.0;
        for (k, fr) in sim.frames.iter().enumerate() {
            while let Some(s) = imu.next_if(|s| s.timestamp <= fr.timestamp) {
                f.process_imu(s).unwrap();
            }
            let r = f.process_frame(fr).unwrap();
            used += r.features_used;
            gated += r.features_gated;
            untri += r.features_untriangulated;
            let gt = sim.ground_truth_at(f.timestamp()).unwrap();
            let p = f.imu_covariance();
            let dp = gt.position - f.position();
            let dq = (gt.orientation * f.orientation().inverse()).scaled_axis();
            let pp = p.fixed_view::<3, 3>(12, 12).into_owned();
            let pq = p.fixed_view::<3, 3>(0, 0).into_owned();
            let ep = dp.dot(&(pp.try_inverse().unwrap() * dp));
            let eq = dq.dot(&(pq.try_inverse().unwrap() * dq));
            nees_p += ep;
            nees_q += eq;
            n += 1.0;
            if k % 50 == 0 {
                eprintln!(
                    "k {k} err p {:.3} q {:.4} nees {:.2} {:.2} clones {} used {} gated {} untri {}",
                    dp.norm(),
                    dq.norm(),
                    ep,
                    eq,
                    r.clones,
                    r.features_used,
                    r.features_gated,
                    r.features_untriangulated
                );
            }
        }
        eprintln!(
            "oc {oc} filter {:?} used {used} gated {gated} untri {untri} nees p {:.2} q {:.2}",
            t.elapsed(),
            nees_p / n,
            nees_q / n
        );
    }
}
