//! Chi-square quantiles for the measurement gate and for consistency bounds.
//!
//! The quantile `q` with `P(χ²_k ≤ q) = p` solves `P(k/2, q/2) = p`, where `P(a, x)` is the
//! regularised lower incomplete gamma function. The Wilson–Hilferty cube-root normal
//! approximation gives a starting point, which Newton's method on `P` refines to machine
//! precision (the derivative is the χ² density).

/// Natural logarithm of the gamma function for `x > 0` (Lanczos approximation, g = 7, n = 9;
/// relative error below 1e-15 for the arguments used here).
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection formula.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + G + 0.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Regularised lower incomplete gamma function `P(a, x)` for `a > 0`, `x ≥ 0`: the series for
/// `x < a + 1`, the Lentz continued fraction for `Q = 1 − P` otherwise.
pub fn regularized_gamma_p(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let ln_prefactor = a * x.ln() - x - ln_gamma(a);
    if x < a + 1.0 {
        let mut term = 1.0 / a;
        let mut sum = term;
        let mut n = a;
        for _ in 0..10_000 {
            n += 1.0;
            term *= x / n;
            sum += term;
            if term.abs() < sum.abs() * 1e-17 {
                break;
            }
        }
        (sum.ln() + ln_prefactor).exp().min(1.0)
    } else {
        const TINY: f64 = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / TINY;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < TINY {
                d = TINY;
            }
            c = b + an / c;
            if c.abs() < TINY {
                c = TINY;
            }
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (1.0 - (ln_prefactor.exp() * h)).max(0.0)
    }
}

/// Chi-square cumulative distribution `P(χ²_dof ≤ x)`.
pub fn chi2_cdf(x: f64, dof: usize) -> f64 {
    regularized_gamma_p(dof as f64 / 2.0, x / 2.0)
}

/// Standard normal quantile (Acklam's rational approximation, relative error < 1.2e-9),
/// used only as the starting point of the χ² Newton iteration.
fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let lo = 0.02425;
    if p < lo {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p > 1.0 - lo {
        -normal_quantile(1.0 - p)
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// The `p`-quantile of the chi-square distribution with `dof` degrees of freedom.
///
/// Returns NaN when `dof == 0` or `p` is outside `(0, 1)`.
pub fn chi2_quantile(p: f64, dof: usize) -> f64 {
    if dof == 0 || !(p > 0.0 && p < 1.0) {
        return f64::NAN;
    }
    let k = dof as f64;
    // Wilson–Hilferty: (X/k)^(1/3) ≈ N(1 − 2/(9k), 2/(9k)).
    let z = normal_quantile(p);
    let s = 2.0 / (9.0 * k);
    let mut x = (k * (1.0 - s + z * s.sqrt()).powi(3)).max(1e-8);
    let a = k / 2.0;
    let ln_norm = -a * 2f64.ln() - ln_gamma(a);
    for _ in 0..50 {
        let f = chi2_cdf(x, dof) - p;
        // χ² density at x.
        let pdf = (ln_norm + (a - 1.0) * x.ln() - x / 2.0).exp();
        if pdf <= 0.0 || !pdf.is_finite() {
            break;
        }
        let mut step = f / pdf;
        // Keep the iterate positive.
        if x - step <= 0.0 {
            step = x / 2.0;
        }
        x -= step;
        if step.abs() <= 1e-14 * x {
            break;
        }
    }
    x
}
