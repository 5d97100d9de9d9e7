//! Properties that must hold for every input (proptest).

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::TICK;
use nalgebra::Matrix3;
use proptest::prelude::*;
use wheel_odom::{CounterWidth, Odometer, OdometerConfig, TickSample};

fn config(counter: CounterWidth) -> OdometerConfig {
    OdometerConfig {
        counter,
        max_wheel_speed: f64::INFINITY,
        ..OdometerConfig::default()
    }
}

/// Feeds cumulative samples built from per-step deltas, 1 s apart, starting at `start`.
fn feed(odom: &mut Odometer, start: (i64, i64), deltas: &[(i64, i64)]) {
    let (mut l, mut r) = start;
    odom.update(TickSample::new(0.0, l, r)).unwrap();
    for (k, &(dl, dr)) in deltas.iter().enumerate() {
        l += dl;
        r += dr;
        odom.update(TickSample::new((k + 1) as f64, l, r)).unwrap();
    }
}

/// Constant-curvature segments: a per-step delta and how many steps it lasts.
fn segments() -> impl Strategy<Value = Vec<((i64, i64), usize)>> {
    prop::collection::vec(((-6i64..=6, -6i64..=6), 1usize..40), 1..12)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// A constant-curvature segment split into chunks of any sizes gives the same pose as
    /// feeding it one elementary step at a time.
    #[test]
    fn any_chunking_of_constant_curvature_segments_gives_the_same_pose(
        segs in segments(),
        cuts in prop::collection::vec(1usize..12, 64),
    ) {
        let fine: Vec<(i64, i64)> = segs
            .iter()
            .flat_map(|&(d, n)| std::iter::repeat_n(d, n))
            .collect();
        let mut coarse = Vec::new();
        let mut c = cuts.iter().cycle();
        for &((dl, dr), n) in &segs {
            let mut left = n;
            while left > 0 {
                let k = (*c.next().unwrap()).min(left);
                coarse.push((dl * k as i64, dr * k as i64));
                left -= k;
            }
        }
        let mut a = Odometer::new(config(CounterWidth::BITS_32)).unwrap();
        feed(&mut a, (0, 0), &fine);
        let mut b = Odometer::new(config(CounterWidth::BITS_32)).unwrap();
        feed(&mut b, (0, 0), &coarse);
        let (pa, pb) = (a.pose(), b.pose());
        prop_assert!((pa.x - pb.x).abs() < 1e-9, "x {} vs {}", pa.x, pb.x);
        prop_assert!((pa.y - pb.y).abs() < 1e-9, "y {} vs {}", pa.y, pb.y);
        prop_assert!((a.yaw_unwrapped() - b.yaw_unwrapped()).abs() < 1e-12);
    }

    /// The covariance stays symmetric positive semi-definite and never shrinks: no step
    /// removes uncertainty, i.e. `P' − F P Fᵀ ⪰ 0` with `F` the exact Jacobian of the step
    /// computed here from the observed pose change (`x' = x + Δx`, `∂x'/∂ψ = −Δy`,
    /// `∂y'/∂ψ = Δx`); consequently the yaw variance and `det P` never decrease.
    #[test]
    fn covariance_is_symmetric_psd_and_never_shrinks(
        deltas in prop::collection::vec((-40i64..=40, -40i64..=40), 1..150),
    ) {
        let mut odom = Odometer::new(config(CounterWidth::BITS_32)).unwrap();
        odom.update(TickSample::new(0.0, 0, 0)).unwrap();
        let (mut l, mut r) = (0, 0);
        for (k, &(dl, dr)) in deltas.iter().enumerate() {
            let (p0, before) = (odom.pose(), odom.covariance());
            l += dl;
            r += dr;
            odom.update(TickSample::new((k + 1) as f64, l, r)).unwrap();
            let (p1, after) = (odom.pose(), odom.covariance());
            prop_assert_eq!(after, after.transpose());
            let scale = 1.0 + after.amax();
            let min_eig = after.symmetric_eigenvalues().min();
            prop_assert!(min_eig >= -1e-12 * scale, "eigenvalue {}", min_eig);
            let f = Matrix3::new(1.0, 0.0, -(p1.y - p0.y), 0.0, 1.0, p1.x - p0.x, 0.0, 0.0, 1.0);
            let added = after - f * before * f.transpose();
            let added = (added + added.transpose()) * 0.5;
            let min_added = added.symmetric_eigenvalues().min();
            prop_assert!(min_added >= -1e-10 * scale, "step removed uncertainty: {}", min_added);
            prop_assert!(after[(2, 2)] >= before[(2, 2)]);
            prop_assert!(after.determinant() >= before.determinant() - 1e-12 * scale.powi(3));
        }
    }

    /// Counts that wrap at the 16-bit boundary give the same result as the unwrapped counts.
    #[test]
    fn wraparound_matches_unwrapped_counts(
        start in (0i64..65_536, 0i64..65_536),
        deltas in prop::collection::vec((-3000i64..=3000, -3000i64..=3000), 1..80),
        signed in any::<bool>(),
    ) {
        let mut wide = Odometer::new(config(CounterWidth::BITS_64)).unwrap();
        feed(&mut wide, start, &deltas);
        let mut narrow = Odometer::new(config(CounterWidth::BITS_16)).unwrap();
        let (mut l, mut r) = start;
        // As the counter would report them: unsigned 0..65536, or signed two's complement.
        let wrap = |c: i64| if signed { c as i16 as i64 } else { c.rem_euclid(65_536) };
        narrow.update(TickSample::new(0.0, wrap(l), wrap(r))).unwrap();
        for (k, &(dl, dr)) in deltas.iter().enumerate() {
            l += dl;
            r += dr;
            narrow.update(TickSample::new((k + 1) as f64, wrap(l), wrap(r))).unwrap();
        }
        prop_assert_eq!(wide.pose(), narrow.pose());
        prop_assert_eq!(wide.covariance(), narrow.covariance());
        prop_assert_eq!(wide.twist(), narrow.twist());
    }

    /// No input sequence makes it panic; outputs stay finite and a refused sample changes
    /// nothing — in `f64` and in `f32`.
    #[test]
    fn no_input_sequence_panics(
        bits in 2u32..=64,
        max_speed in prop_oneof![Just(f64::INFINITY), 0.001f64..100.0],
        samples in prop::collection::vec(
            (
                prop_oneof![
                    4 => -10.0f64..10.0,
                    1 => Just(f64::NAN),
                    1 => Just(f64::INFINITY),
                    1 => Just(f64::NEG_INFINITY),
                    1 => any::<f64>(),
                ],
                prop_oneof![3 => -100i64..100, 1 => any::<i64>(), 1 => Just(i64::MIN), 1 => Just(i64::MAX)],
                prop_oneof![3 => -100i64..100, 1 => any::<i64>(), 1 => Just(i64::MIN), 1 => Just(i64::MAX)],
            ),
            0..60,
        ),
    ) {
        check_never_panics::<f64>(bits, max_speed, &samples)?;
        check_never_panics::<f32>(bits, max_speed, &samples)?;
    }
}

fn check_never_panics<T: nalgebra::RealField + Copy>(
    bits: u32,
    max_speed: f64,
    samples: &[(f64, i64, i64)],
) -> Result<(), TestCaseError> {
    let mut odom: Odometer<T> = Odometer::new(OdometerConfig {
        counter: CounterWidth::new(bits).unwrap(),
        max_wheel_speed: max_speed,
        ..OdometerConfig::default()
    })
    .unwrap();
    for &(t, l, r) in samples {
        let before = format!("{odom:?}");
        if odom.update(TickSample::new(t, l, r)).is_err() {
            prop_assert_eq!(&before, &format!("{odom:?}"));
        }
        let p = odom.pose();
        prop_assert!(p.x.is_finite() && p.y.is_finite() && p.yaw.is_finite());
        prop_assert!(p.yaw > -T::pi() && p.yaw <= T::pi());
        prop_assert!(odom.covariance().iter().all(|v| v.is_finite()));
        let tw = odom.twist();
        prop_assert!(tw.v.is_finite() && tw.omega.is_finite());
        prop_assert!(tw.covariance.iter().all(|v| v.is_finite()));
        let f = odom.odometry();
        prop_assert!(
            f.pose_covariance
                .iter()
                .chain(f.twist_covariance.iter())
                .all(|v| v.is_finite())
        );
    }
    Ok(())
}

#[test]
fn a_tick_is_what_the_geometry_says() {
    let g = wheel_odom::Geometry::<f64>::paper_vehicle();
    assert!((g.left_metres_per_tick() - TICK).abs() < 1e-15);
    assert!((g.left_metres_per_tick() - 0.016_965).abs() < 1e-6);
}
