//! IMU noise: white noise plus first-order Gauss–Markov bias drift.

use nalgebra::Vector3;
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;

const DEG: f64 = std::f64::consts::PI / 180.0;
/// Standard gravity, m/s².
pub const G: f64 = 9.80665;

/// Noise figures of an IMU. The defaults are the SBG Ellipse2-N's datasheet (NOTES):
/// gyro angle random walk 0.16 °/√h, in-run bias 8 °/h; accelerometer velocity random walk
/// 100 µg/√Hz (x, y) and 150 µg/√Hz (z), in-run bias 20 µg.
///
/// The datasheet gives no bias correlation time; [`bias_correlation_time`](Self::bias_correlation_time)
/// defaults to 100 s, an assumption.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct ImuNoise {
    /// Gyro white-noise density per axis, rad/s/√Hz (0.16 °/√h = 4.65e-5).
    pub gyro_noise_density: Vector3<f64>,
    /// Gyro bias instability (standard deviation of the Gauss–Markov bias), rad/s (8 °/h).
    pub gyro_bias_instability: f64,
    /// Accelerometer white-noise density per axis, m/s²/√Hz.
    pub accel_noise_density: Vector3<f64>,
    /// Accelerometer bias instability, m/s² (20 µg).
    pub accel_bias_instability: f64,
    /// Correlation time of the bias drift, s.
    pub bias_correlation_time: f64,
}

impl ImuNoise {
    /// The SBG Ellipse2-N figures.
    pub fn ellipse2_n() -> Self {
        let arw = 0.16 * DEG / 60.0; // °/√h → rad/s/√Hz
        let ug = 1e-6 * G;
        Self {
            gyro_noise_density: Vector3::repeat(arw),
            gyro_bias_instability: 8.0 * DEG / 3600.0,
            accel_noise_density: Vector3::new(100.0 * ug, 100.0 * ug, 150.0 * ug),
            accel_bias_instability: 20.0 * ug,
            bias_correlation_time: 100.0,
        }
    }

    /// No noise and no bias.
    pub fn none() -> Self {
        Self {
            gyro_noise_density: Vector3::zeros(),
            gyro_bias_instability: 0.0,
            accel_noise_density: Vector3::zeros(),
            accel_bias_instability: 0.0,
            bias_correlation_time: 100.0,
        }
    }

    pub(crate) fn validate(&self) -> Result<(), &'static str> {
        let all = self
            .gyro_noise_density
            .iter()
            .chain(self.accel_noise_density.iter())
            .chain([&self.gyro_bias_instability, &self.accel_bias_instability]);
        for v in all {
            if !(v.is_finite() && *v >= 0.0) {
                return Err("IMU noise figures must be finite and ≥ 0");
            }
        }
        if !(self.bias_correlation_time.is_finite() && self.bias_correlation_time > 0.0) {
            return Err("bias correlation time must be finite and > 0");
        }
        Ok(())
    }
}

impl Default for ImuNoise {
    fn default() -> Self {
        Self::ellipse2_n()
    }
}

/// The noise state of a simulated IMU sampled at a fixed period `dt`.
#[derive(Debug, Clone)]
pub(crate) struct ImuErrors {
    noise: ImuNoise,
    dt: f64,
    gyro_bias: [f64; 3],
    accel_bias: [f64; 3],
    gyro_offset: [f64; 3],
    accel_offset: [f64; 3],
    rng: Xoshiro256PlusPlus,
}

fn normal(rng: &mut Xoshiro256PlusPlus) -> f64 {
    StandardNormal.sample(rng)
}

impl ImuErrors {
    pub(crate) fn new(noise: ImuNoise, dt: f64, mut rng: Xoshiro256PlusPlus) -> Self {
        let gyro_bias = [(); 3].map(|()| noise.gyro_bias_instability * normal(&mut rng));
        let accel_bias = [(); 3].map(|()| noise.accel_bias_instability * normal(&mut rng));
        Self {
            noise,
            dt,
            gyro_bias,
            accel_bias,
            gyro_offset: [0.0; 3],
            accel_offset: [0.0; 3],
            rng,
        }
    }

    /// The current total biases (gyro rad/s, accel m/s²): Gauss–Markov plus offset.
    pub(crate) fn biases(&self) -> ([f64; 3], [f64; 3]) {
        let add = |a: [f64; 3], b: [f64; 3]| [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
        (
            add(self.gyro_bias, self.gyro_offset),
            add(self.accel_bias, self.accel_offset),
        )
    }

    /// Sets the constant offset added on top of the Gauss–Markov biases.
    pub(crate) fn set_offset(&mut self, gyro: [f64; 3], accel: [f64; 3]) {
        self.gyro_offset = gyro;
        self.accel_offset = accel;
    }

    /// The constant offset.
    pub(crate) fn offset(&self) -> ([f64; 3], [f64; 3]) {
        (self.gyro_offset, self.accel_offset)
    }

    /// Adds noise to one true sample and advances the biases by one period:
    /// `y = x + b + b₀ + σ_d/√Δt · w` (`b₀` the offset), `b ← φ b + σ_b √(1 − φ²) · w'`, `φ = e^{−Δt/τ}`.
    pub(crate) fn corrupt(&mut self, gyro: [f64; 3], accel: [f64; 3]) -> ([f64; 3], [f64; 3]) {
        let n = self.noise;
        let rate = (1.0 / self.dt).sqrt();
        let mut g = [0.0; 3];
        let mut a = [0.0; 3];
        for i in 0..3 {
            g[i] = gyro[i]
                + self.gyro_bias[i]
                + self.gyro_offset[i]
                + n.gyro_noise_density[i] * rate * normal(&mut self.rng);
            a[i] = accel[i]
                + self.accel_bias[i]
                + self.accel_offset[i]
                + n.accel_noise_density[i] * rate * normal(&mut self.rng);
        }
        let phi = (-self.dt / n.bias_correlation_time).exp();
        let q = (1.0 - phi * phi).sqrt();
        for i in 0..3 {
            self.gyro_bias[i] =
                phi * self.gyro_bias[i] + n.gyro_bias_instability * q * normal(&mut self.rng);
            self.accel_bias[i] =
                phi * self.accel_bias[i] + n.accel_bias_instability * q * normal(&mut self.rng);
        }
        (g, a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;

    #[test]
    fn the_bias_is_a_stationary_gauss_markov_process() {
        // Bias only, τ = 1 s, sampled at 100 Hz for 2000 τ: the stationary standard deviation is
        // σ_b and the lag-1 autocorrelation is e^{−Δt/τ}.
        let noise = ImuNoise {
            gyro_noise_density: Vector3::zeros(),
            accel_noise_density: Vector3::zeros(),
            gyro_bias_instability: 1e-3,
            accel_bias_instability: 0.0,
            bias_correlation_time: 1.0,
        };
        let mut e = ImuErrors::new(noise, 0.01, Xoshiro256PlusPlus::seed_from_u64(3));
        let n = 200_000;
        let mut xs = Vec::with_capacity(n);
        for _ in 0..n {
            let (g, a) = e.corrupt([0.0; 3], [0.0; 3]);
            assert_eq!(a, [0.0; 3]);
            xs.push(g[2]);
        }
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        let cov1 = xs
            .windows(2)
            .map(|w| (w[0] - mean) * (w[1] - mean))
            .sum::<f64>()
            / (n - 1) as f64;
        // ~1000 independent samples: 5 % on σ, 0.005 on ρ.
        assert!((var.sqrt() / 1e-3 - 1.0).abs() < 0.05, "σ = {}", var.sqrt());
        assert!(
            (cov1 / var - (-0.01f64).exp()).abs() < 0.005,
            "ρ = {}",
            cov1 / var
        );
    }
}
