//! The innovation-consistency monitor: is the filter still in agreement with each sensor?
//!
//! For a consistent filter the squared Mahalanobis distance `d² = νᵀ S⁻¹ ν` of a fused part with
//! `m` measured variables is χ²(m)-distributed, so over the last `W` fused parts of a sensor the
//! normalised innovation squared
//!
//! ```text
//! NIS = Σ d² / Σ m        (≈ 1 when the covariances are right)
//! ```
//!
//! stays below `χ²₀.₉₉₉(Σ m) / Σ m` (Wilson–Hilferty's approximation of the quantile) with
//! probability 0.999. A sensor is judged ([`SensorHealth`]) on its window of recent parts — does
//! the filter agree with *this sensor*?
//!
//! * **Diverged** — more than [`HealthConfig::diverged_rejections`] of its parts refused or
//!   gated, or `NIS > `[`HealthConfig::diverged_nis`];
//! * **Degraded** — more than [`HealthConfig::degraded_rejections`] refused or gated, or NIS
//!   above the 0.999 quantile: innovations larger than the covariances claim;
//! * **Healthy** otherwise, and until [`HealthConfig::min_samples`] parts have been seen.
//!
//! The estimate's [`crate::Estimate::health`] answers another question — can the estimate be
//! trusted? One sensor the gates keep out (a slipping wheel while VIO and the gyro agree) is the
//! gate working, not a divergence. So the estimate is
//!
//! * **Diverged** when a sensor's NIS exceeds [`HealthConfig::diverged_nis`] (absurd innovations
//!   were fused), when the pose parts of a pose sensor are mostly refused or gated (only they can
//!   check the position and orientation, and an estimate driven off gates every honest pose that
//!   follows), or when every sensor that sent data is mostly refused or gated;
//! * **Degraded** when any sensor is not healthy;
//! * **Healthy** otherwise.
//!
//! [`crate::Estimator::health`] also latches `Diverged` once a part with an absurd innovation has
//! been fused, until the estimator is reset.

use crate::config::HealthConfig;

/// How well the filter agrees with its sensors (ordered: `Healthy < Degraded < Diverged`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
#[non_exhaustive]
pub enum Health {
    /// Innovations consistent with their covariances, few refusals.
    #[default]
    Healthy,
    /// Innovations larger than their covariances claim, or a share of parts refused.
    Degraded,
    /// Most parts refused or innovations far outside their covariance: do not trust the
    /// estimate; reset it (for example with [`crate::Estimator::reset_to_pose`]).
    Diverged,
}

/// The monitor's view of one sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorHealth {
    /// The verdict.
    pub health: Health,
    /// Parts in the window.
    pub samples: usize,
    /// Share of them refused (an error) or gated.
    pub rejected_share: f64,
    /// `Σ d² / Σ m` over the fused parts of the window (0 when none was fused).
    pub normalised_nis: f64,
    /// The 0.999 quantile of `NIS` for the window's degrees of freedom.
    pub nis_bound: f64,
    /// Pose (position/orientation) parts in the window.
    pub pose_samples: usize,
    /// Share of them refused or gated.
    pub pose_rejected_share: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Sample {
    /// `d²` of a fused part (0 for a rejected one).
    d2: f64,
    /// Measured variables fused (0: rejected).
    dof: u8,
    /// A pose (position/orientation) part.
    pose: bool,
}

/// A ring buffer of a sensor's recent parts, allocated once.
#[derive(Debug, Clone)]
pub(crate) struct Monitor {
    samples: Vec<Sample>,
    next: usize,
    len: usize,
    /// The sensor sends absolute poses (its pose parts check the filter's pose).
    pose_sensor: bool,
}

impl Monitor {
    pub fn new(window: usize, pose_sensor: bool) -> Self {
        Self {
            samples: vec![Sample::default(); window.max(1)],
            next: 0,
            len: 0,
            pose_sensor,
        }
    }

    fn push(&mut self, s: Sample) {
        let w = self.samples.len();
        self.samples[self.next] = s;
        self.next = if self.next + 1 == w { 0 } else { self.next + 1 };
        self.len = (self.len + 1).min(w);
    }

    /// A fused part with `dof` variables and distance `d2`; `pose_part`: the message's pose
    /// part.
    pub fn fused(&mut self, d2: f64, dof: usize, pose_part: bool) {
        let pose = pose_part && self.pose_sensor;
        if dof > 0 {
            let d2 = if d2.is_finite() { d2 } else { f64::MAX };
            self.push(Sample {
                d2,
                dof: dof.min(15) as u8,
                pose,
            });
        }
    }

    /// A refused or gated part; `pose_part`: the message's pose part.
    pub fn rejected(&mut self, pose_part: bool) {
        let pose = pose_part && self.pose_sensor;
        self.push(Sample {
            d2: 0.0,
            dof: 0,
            pose,
        });
    }

    /// A whole message refused (its time, its sensor): a pose rejection for a pose sensor.
    pub fn rejected_message(&mut self) {
        self.rejected(true);
    }

    pub fn clear(&mut self) {
        self.len = 0;
        self.next = 0;
    }

    pub fn judge(&self, cfg: &HealthConfig) -> SensorHealth {
        let w = self.samples.len();
        let (mut rejected, mut sum_d2, mut dof) = (0usize, 0.0f64, 0usize);
        let (mut pose, mut pose_rejected) = (0usize, 0usize);
        for k in 0..self.len {
            let s = self.samples[(self.next + w - 1 - k) % w];
            if s.dof == 0 {
                rejected += 1;
            } else {
                sum_d2 += s.d2;
                dof += s.dof as usize;
            }
            if s.pose {
                pose += 1;
                pose_rejected += usize::from(s.dof == 0);
            }
        }
        let share = if self.len == 0 {
            0.0
        } else {
            rejected as f64 / self.len as f64
        };
        let nis = if dof == 0 { 0.0 } else { sum_d2 / dof as f64 };
        let bound = if dof == 0 {
            f64::INFINITY
        } else {
            chi2_quantile_999(dof as f64) / dof as f64
        };
        let health = if self.len < cfg.min_samples {
            Health::Healthy
        } else if share > cfg.diverged_rejections || nis > cfg.diverged_nis {
            Health::Diverged
        } else if share > cfg.degraded_rejections || nis > bound {
            Health::Degraded
        } else {
            Health::Healthy
        };
        SensorHealth {
            health,
            samples: self.len,
            rejected_share: share,
            normalised_nis: nis,
            nis_bound: bound,
            pose_samples: pose,
            pose_rejected_share: if pose == 0 {
                0.0
            } else {
                pose_rejected as f64 / pose as f64
            },
        }
    }
}

/// The estimate's health from its sensors' (see the module docs).
pub(crate) fn overall(sensors: impl Iterator<Item = SensorHealth>, cfg: &HealthConfig) -> Health {
    let (mut any, mut all_rejecting, mut worst) = (false, true, Health::Healthy);
    for h in sensors.filter(|h| h.samples > 0) {
        any = true;
        let judged = h.samples >= cfg.min_samples;
        if judged && h.normalised_nis > cfg.diverged_nis {
            return Health::Diverged;
        }
        if h.pose_samples >= cfg.min_samples && h.pose_rejected_share > cfg.diverged_rejections {
            return Health::Diverged;
        }
        all_rejecting &= judged && h.rejected_share > cfg.diverged_rejections;
        worst = worst.max(h.health);
    }
    if any && all_rejecting {
        Health::Diverged
    } else {
        worst.min(Health::Degraded)
    }
}

/// The 0.999 quantile of χ²(k), Wilson–Hilferty: `k (1 − 2/(9k) + z √(2/(9k)))³`, z = 3.0902.
/// Slightly above the exact value: by 3.1 % at k = 1, 1.8 % at k = 3, under 1 % from k = 6.
pub fn chi2_quantile_999(k: f64) -> f64 {
    const Z: f64 = 3.090_232_306;
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + Z * a.sqrt()).powi(3)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against tabulated χ² quantiles (0.999): k = 1 → 10.828, 3 → 16.266, 6 → 22.458,
    /// 50 → 86.661, 300 → 381.425.
    #[test]
    fn quantile_matches_tables() {
        for (k, q, tol) in [
            (1.0, 10.828, 0.035),
            (3.0, 16.266, 0.02),
            (6.0, 22.458, 0.01),
            (50.0, 86.661, 0.002),
            (300.0, 381.425, 0.001),
        ] {
            let got = chi2_quantile_999(k);
            assert!((got - q).abs() / q < tol, "k = {k}: {got} vs {q}");
        }
    }

    #[test]
    fn verdicts() {
        let cfg = HealthConfig::default();
        let mut m = Monitor::new(cfg.window, true);
        for _ in 0..5 {
            m.rejected(false);
        }
        assert_eq!(m.judge(&cfg).health, Health::Healthy, "too few samples");
        for _ in 0..40 {
            m.fused(3.0, 3, false);
        }
        // 5 of 45 rejected (11 %), NIS 1.
        let h = m.judge(&cfg);
        assert_eq!(h.health, Health::Healthy, "{h:?}");
        for _ in 0..10 {
            m.fused(30.0, 3, false);
        }
        let h = m.judge(&cfg);
        assert_eq!(h.health, Health::Degraded, "{h:?}");
        for _ in 0..30 {
            m.rejected(false);
        }
        let h = m.judge(&cfg);
        assert_eq!(h.health, Health::Diverged, "{h:?}");
        assert_eq!(h.samples, 50);
        m.clear();
        assert_eq!(m.judge(&cfg).samples, 0);
    }

    /// One sensor kept out by its gate degrades the estimate; pose parts kept out, absurd fused
    /// innovations, or every sensor kept out make it diverged.
    #[test]
    fn estimate_verdicts() {
        let cfg = HealthConfig::default();
        let judge = |fill: &dyn Fn(&mut Monitor)| {
            let mut m = Monitor::new(cfg.window, true);
            fill(&mut m);
            m.judge(&cfg)
        };
        let good = judge(&|m| (0..50).for_each(|_| m.fused(1.0, 2, false)));
        let slipping = judge(&|m| (0..50).for_each(|_| m.rejected(false)));
        let pose_out = judge(&|m| (0..50).for_each(|_| m.rejected(true)));
        let absurd = judge(&|m| {
            (0..49).for_each(|_| m.fused(1.0, 2, false));
            m.fused(1e15, 2, false);
        });
        assert_eq!(good.health, Health::Healthy);
        assert_eq!(slipping.health, Health::Diverged);
        assert_eq!(overall([good].into_iter(), &cfg), Health::Healthy);
        assert_eq!(
            overall([good, slipping].into_iter(), &cfg),
            Health::Degraded
        );
        assert_eq!(overall([slipping].into_iter(), &cfg), Health::Diverged);
        assert_eq!(
            overall([good, pose_out].into_iter(), &cfg),
            Health::Diverged
        );
        assert_eq!(overall([good, absurd].into_iter(), &cfg), Health::Diverged);
        assert_eq!(overall(std::iter::empty(), &cfg), Health::Healthy);
    }
}
