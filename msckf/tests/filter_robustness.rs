//! Bad input never panics or corrupts the filter: typed errors for NaN and out-of-order data,
//! documented safe behaviour for gaps, empty frames and bad observations; static
//! initialisation; and a property test that the covariance stays symmetric PSD and the state
//! finite under randomly corrupted input streams.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use msckf::filter::{ImuState, InitialStd, Msckf, MsckfConfig};
use msckf::sim::{Gaussian, Simulation, SimulationConfig};
use msckf::{FeatureFrame, FilterError, ImuSample, StereoObservation};
use nalgebra::{UnitQuaternion, Vector3};
use proptest::prelude::*;
use std::sync::OnceLock;

fn still_imu(
    seed: u64,
    tilt: UnitQuaternion<f64>,
    bias: Vector3<f64>,
    t0: f64,
    secs: f64,
) -> Vec<ImuSample> {
    let mut g = Gaussian::new(seed);
    let n = (secs * 200.0) as usize;
    let f = tilt.inverse() * Vector3::new(0.0, 0.0, 9.81);
    (0..n)
        .map(|k| {
            ImuSample::new(
                t0 + k as f64 / 200.0,
                bias + g.vector(1.6968e-4 * 200f64.sqrt()),
                f + g.vector(2.0e-3 * 200f64.sqrt()),
            )
        })
        .collect()
}

#[test]
fn static_initialisation_recovers_gravity_direction_and_gyro_bias() {
    let tilt = UnitQuaternion::from_euler_angles(0.2, -0.1, 0.7);
    let bias = Vector3::new(0.003, -0.002, 0.001);
    let samples = still_imu(3, tilt, bias, 10.0, 1.2);
    let mut f = Msckf::new(MsckfConfig::default()).expect("default config");
    f.initialize_static(&samples).expect("still data");
    assert!(f.is_initialized());
    // The estimated and true body "up" directions agree (yaw is arbitrary).
    let up_est = f.orientation().inverse() * Vector3::z();
    let up_true = tilt.inverse() * Vector3::z();
    assert!((up_est - up_true).norm() < 1e-3, "{up_est} vs {up_true}");
    assert!((f.gyro_bias() - bias).norm() < 1e-3);
    assert_eq!(f.stamp(), samples.last().expect("samples").stamp);
}

#[test]
fn static_initialisation_rejects_motion_and_short_windows() {
    let mut f = Msckf::new(MsckfConfig::default()).expect("default config");
    let mut moving = still_imu(4, UnitQuaternion::identity(), Vector3::zeros(), 0.0, 1.2);
    for (k, s) in moving.iter_mut().enumerate() {
        s.linear_acceleration.x += 2.0 * (k as f64 * 0.1).sin();
    }
    assert!(matches!(
        f.initialize_static(&moving),
        Err(FilterError::NotStatic { .. })
    ));
    let short = still_imu(4, UnitQuaternion::identity(), Vector3::zeros(), 0.0, 0.3);
    assert!(matches!(
        f.initialize_static(&short),
        Err(FilterError::NotEnoughImuData { .. })
    ));
    assert!(!f.is_initialized());
}

#[test]
fn automatic_static_initialisation_waits_for_a_still_window() {
    let mut f = Msckf::new(MsckfConfig::default()).expect("default config");
    let mut moving = still_imu(5, UnitQuaternion::identity(), Vector3::zeros(), 0.0, 0.8);
    for (k, s) in moving.iter_mut().enumerate() {
        s.angular_velocity.z += 0.5 * (k as f64 * 0.2).sin();
    }
    let still = still_imu(6, UnitQuaternion::identity(), Vector3::zeros(), 0.8, 1.5);
    for s in &moving {
        f.process_imu(s).expect("valid sample");
    }
    assert!(!f.is_initialized());
    // Frames before initialisation are ignored, not errors.
    let r = f
        .process_frame(&FeatureFrame {
            stamp: 0.5,
            observations: vec![],
        })
        .expect("ignored");
    assert!(!r.initialized);
    for s in &still {
        f.process_imu(s).expect("valid sample");
    }
    assert!(f.is_initialized());
    // The first window that is (almost entirely) still ends about 1 s after the motion.
    assert!(
        f.stamp() >= 1.6 && f.stamp() <= 2.3,
        "initialised at {}",
        f.stamp()
    );
}

fn initialized_filter() -> Msckf {
    let mut f = Msckf::new(MsckfConfig::default()).expect("default config");
    let samples = still_imu(7, UnitQuaternion::identity(), Vector3::zeros(), 0.0, 1.0);
    f.initialize_static(&samples).expect("still");
    f
}

#[test]
fn bad_imu_samples_are_typed_errors_and_leave_the_state_unchanged() {
    let mut f = initialized_filter();
    let t = f.stamp();
    let good = ImuSample::new(t + 0.005, Vector3::zeros(), Vector3::new(0.0, 0.0, 9.81));
    f.process_imu(&good).expect("good sample");
    let before = *f.state();
    let mut nan = good;
    nan.stamp += 0.005;
    nan.angular_velocity.y = f64::NAN;
    assert!(matches!(
        f.process_imu(&nan),
        Err(FilterError::NonFinite { .. })
    ));
    let mut inf = nan;
    inf.angular_velocity.y = 0.0;
    inf.linear_acceleration.x = f64::INFINITY;
    assert!(matches!(
        f.process_imu(&inf),
        Err(FilterError::NonFinite { .. })
    ));
    assert!(
        matches!(f.process_imu(&good), Err(FilterError::ImuOutOfOrder { .. })),
        "duplicate"
    );
    let mut older = good;
    older.stamp -= 0.001;
    assert!(matches!(
        f.process_imu(&older),
        Err(FilterError::ImuOutOfOrder { .. })
    ));
    assert_eq!(*f.state(), before);
}

#[test]
fn bad_frames_are_typed_errors_and_bad_observations_are_skipped() {
    let mut f = initialized_filter();
    let t = f.stamp();
    for k in 1..=20 {
        f.process_imu(&ImuSample::new(
            t + k as f64 * 0.005,
            Vector3::zeros(),
            Vector3::new(0.0, 0.0, 9.81),
        ))
        .expect("good");
    }
    let obs = |id, u| StereoObservation {
        id,
        u0: u,
        v0: 0.1,
        u1: u - 0.02,
        v1: 0.1,
    };
    let frame = FeatureFrame {
        stamp: t + 0.05,
        observations: vec![obs(1, 0.1), obs(1, 0.2), obs(2, f64::NAN), obs(3, 0.3)],
    };
    let r = f.process_frame(&frame).expect("valid frame");
    assert_eq!((r.observations, r.observations_rejected), (2, 2));
    let before = *f.state();
    let p_before = f.covariance().into_owned();
    assert!(matches!(
        f.process_frame(&FeatureFrame {
            stamp: f64::NAN,
            observations: vec![]
        }),
        Err(FilterError::NonFinite { .. })
    ));
    assert!(matches!(
        f.process_frame(&frame),
        Err(FilterError::FrameOutOfOrder { .. })
    ));
    assert!(matches!(
        f.process_frame(&FeatureFrame {
            stamp: t + 0.01,
            observations: vec![]
        }),
        Err(FilterError::FrameOutOfOrder { .. })
    ));
    assert_eq!(*f.state(), before);
    assert_eq!(f.covariance().into_owned(), p_before);
}

#[test]
fn gaps_and_empty_frames_propagate_on_the_imu_alone() {
    let mut f = initialized_filter();
    let t = f.stamp();
    let up = Vector3::new(0.0, 0.0, 9.81);
    f.process_imu(&ImuSample::new(t + 0.005, Vector3::zeros(), up))
        .expect("good");
    // A 0.5 s gap.
    f.process_imu(&ImuSample::new(t + 0.505, Vector3::zeros(), up))
        .expect("gap accepted");
    let p0 = f.covariance()[(12, 12)];
    let r = f
        .process_frame(&FeatureFrame {
            stamp: t + 0.6,
            observations: vec![],
        })
        .expect("empty frame");
    assert_eq!(r.updates, 0);
    assert!((f.stamp() - (t + 0.6)).abs() < 1e-12);
    assert!(f.covariance()[(12, 12)] > p0);
    assert!(f.state().is_finite());
    // Frames with no IMU at all hold the last reading.
    f.process_frame(&FeatureFrame {
        stamp: t + 1.0,
        observations: vec![],
    })
    .expect("no IMU since");
    assert!(
        f.position().norm() < 1e-3,
        "a still sensor stays put: {}",
        f.position()
    );
}

#[test]
fn online_reset_when_position_uncertainty_exceeds_the_bound() {
    let cfg = MsckfConfig {
        position_std_threshold: 0.05,
        ..MsckfConfig::default()
    };
    let mut f = Msckf::new(cfg).expect("config");
    f.initialize(0.0, ImuState::default()).expect("init");
    let mut reset = false;
    for k in 1..=200 {
        let t = k as f64 * 0.05;
        let r = f
            .process_frame(&FeatureFrame {
                stamp: t,
                observations: vec![],
            })
            .expect("frame");
        reset |= r.online_reset;
        assert!(f.covariance()[(12, 12)].sqrt() <= 0.05 + 1e-9 || r.online_reset);
    }
    assert!(
        reset,
        "the IMU-only uncertainty must have crossed 5 cm in 10 s"
    );
    assert!(f.clones().len() < 200);
}

#[test]
fn by_default_no_reset_shrinks_a_growing_position_uncertainty() {
    // A velocity known to 2 m/s: 10 s without features take the position σ past msckf_vio's
    // 8 m reset bound; the default filter keeps the honest, growing σ.
    let cfg = MsckfConfig {
        initial_std: InitialStd {
            velocity: 2.0,
            ..InitialStd::default()
        },
        ..MsckfConfig::default()
    };
    let mut f = Msckf::new(cfg).expect("config");
    f.initialize(0.0, ImuState::default()).expect("init");
    let mut previous = 0.0;
    for k in 1..=200 {
        let r = f
            .process_frame(&FeatureFrame {
                stamp: k as f64 * 0.05,
                observations: vec![],
            })
            .expect("frame");
        assert!(!r.online_reset);
        let sd = f.covariance()[(12, 12)].sqrt();
        assert!(sd >= previous, "frame {k}: σ {sd} m after {previous} m");
        previous = sd;
    }
    assert!(previous > 8.0, "σ {previous} m");
}

fn short_sim() -> &'static Simulation {
    static SIM: OnceLock<Simulation> = OnceLock::new();
    SIM.get_or_init(|| {
        Simulation::run(&SimulationConfig {
            seed: 9,
            duration: 4.0,
            camera_rate: 5.0,
            max_features_per_frame: 30,
            landmarks: 400,
            ..SimulationConfig::default()
        })
        .expect("simulation")
    })
}

fn check_covariance(f: &Msckf) {
    let p = f.covariance().into_owned();
    assert!(p.iter().all(|x| x.is_finite()), "non-finite covariance");
    assert!(
        (&p - p.transpose()).abs().max() == 0.0,
        "covariance not symmetric"
    );
    let eig = p.symmetric_eigenvalues();
    let scale = p.diagonal().max().max(1e-300);
    assert!(
        eig.min() >= -1e-9 * scale,
        "covariance not PSD: min eig {}",
        eig.min()
    );
    assert!(f.state().is_finite());
}

#[derive(Debug, Clone)]
enum Corruption {
    None,
    NanGyro,
    Repeat,
    Earlier,
    Drop,
    NanObservation,
    JunkObservation(f64),
    EmptyFrame,
}

fn corruption() -> impl Strategy<Value = Corruption> {
    prop_oneof![
        6 => Just(Corruption::None),
        1 => Just(Corruption::NanGyro),
        1 => Just(Corruption::Repeat),
        1 => Just(Corruption::Earlier),
        1 => Just(Corruption::Drop),
        1 => Just(Corruption::NanObservation),
        1 => (-5.0f64..5.0).prop_map(Corruption::JunkObservation),
        1 => Just(Corruption::EmptyFrame),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]
    #[test]
    fn covariance_stays_symmetric_psd_under_corrupted_streams(
        imu_bad in proptest::collection::vec(corruption(), 64),
        frame_bad in proptest::collection::vec(corruption(), 20),
    ) {
        let sim = short_sim();
        let cfg = MsckfConfig {
            t_body_cam0: sim.t_body_cam0,
            t_cam1_cam0: sim.t_cam1_cam0,
            max_clones: 6,
            ..MsckfConfig::default()
        };
        let mut f = Msckf::new(cfg).expect("config");
        f.initialize(sim.start_time, sim.initial_state).expect("init");
        let mut imu = sim.imu.iter().enumerate().peekable();
        for (k, fr) in sim.frames.iter().enumerate() {
            while let Some((i, s)) = imu.next_if(|(_, s)| s.stamp <= fr.stamp) {
                let mut s = *s;
                match imu_bad[i % imu_bad.len()] {
                    Corruption::NanGyro => s.angular_velocity.x = f64::NAN,
                    Corruption::Repeat => { let _ = f.process_imu(&s); }
                    Corruption::Earlier => s.stamp -= 0.05,
                    Corruption::Drop => continue,
                    _ => {}
                }
                let _ = f.process_imu(&s);
            }
            let mut fr = fr.clone();
            match &frame_bad[k % frame_bad.len()] {
                Corruption::NanObservation => if let Some(o) = fr.observations.first_mut() { o.v1 = f64::NAN },
                Corruption::JunkObservation(x) => for o in fr.observations.iter_mut().step_by(3) { o.u0 += x; o.v1 -= x; },
                Corruption::EmptyFrame => fr.observations.clear(),
                Corruption::Earlier => fr.stamp -= 0.5,
                _ => {}
            }
            let _ = f.process_frame(&fr);
            check_covariance(&f);
        }
    }
}
