//! χ² quantiles against published table values (NIST/SEMATECH e-Handbook, Table 1.3.6.7.4;
//! values to 3–4 decimals) and the CDF/quantile round trip.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use msckf::filter::chi2::{chi2_cdf, chi2_quantile, ln_gamma};

#[test]
fn quantiles_match_table_values() {
    // (dof, p, tabulated quantile)
    let table = [
        (1, 0.95, 3.841f64),
        (2, 0.95, 5.991),
        (3, 0.95, 7.815),
        (4, 0.95, 9.488),
        (10, 0.95, 18.307),
        (20, 0.95, 31.410),
        (30, 0.95, 43.773),
        (100, 0.95, 124.342),
        (1, 0.05, 0.00393),
        (10, 0.05, 3.940),
        (30, 0.05, 18.493),
        (100, 0.05, 77.929),
        (60, 0.025, 40.482),
        (60, 0.975, 83.298),
        (20, 0.025, 9.591),
        (20, 0.975, 34.170),
        (5, 0.99, 15.086),
    ];
    for (k, p, q) in table {
        let got = chi2_quantile(p, k);
        let tol = 6e-4 * q.max(1.0);
        assert!(
            (got - q).abs() < tol,
            "χ²({k}) quantile {p}: {got} vs table {q}"
        );
    }
}

#[test]
fn large_dof_quantiles_agree_with_the_cdf_and_wilson_hilferty() {
    for k in [150usize, 300, 500, 800] {
        let q = chi2_quantile(0.95, k);
        assert!((chi2_cdf(q, k) - 0.95).abs() < 1e-10, "dof {k}");
        // Wilson–Hilferty is accurate to ~1e-4 relative at these dof.
        let z = 1.6448536269514722;
        let s = 2.0 / (9.0 * k as f64);
        let wh = k as f64 * (1.0 - s + z * s.sqrt()).powi(3);
        assert!((q - wh).abs() / q < 2e-4, "dof {k}: {q} vs WH {wh}");
    }
}

#[test]
fn cdf_closed_forms_and_gamma_values() {
    // χ²(2) CDF is 1 − e^{−x/2}.
    for x in [0.1, 1.0, 3.0, 10.0, 40.0] {
        assert!((chi2_cdf(x, 2) - (1.0 - (-x / 2.0f64).exp())).abs() < 1e-13);
    }
    // Γ(5) = 24, Γ(1/2) = √π.
    assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-13);
    assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-13);
    assert!(chi2_quantile(0.95, 0).is_nan());
    assert!(chi2_quantile(1.5, 3).is_nan());
}
