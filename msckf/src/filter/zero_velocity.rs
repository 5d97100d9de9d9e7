//! Zero-velocity and zero-motion pseudo-measurement updates.

use super::*;

impl Msckf {
    /// Zero-velocity update: the measurement `v = 0` with standard deviation `sigma` (m/s) per
    /// axis, for when the platform is known to stand still (a parked vehicle; the front end's
    /// features not moving). Gated by χ² (3 dof) at the configured probability: a rejected
    /// measurement — the platform was moving after all — changes nothing and returns
    /// `Ok(false)`. Before initialisation it does nothing. As after an MSCKF update, stale
    /// OC-EKF first estimates may then move ([`MsckfConfig::relinearize_distance`]).
    ///
    /// # Errors
    /// [`FilterError::InvalidConfig`] for a `sigma` that is not positive and finite,
    /// [`FilterError::NonFiniteUpdate`] when the update would make the state non-finite
    /// (nothing is changed).
    pub fn zero_velocity_update(&mut self, sigma: f64) -> Result<bool, FilterError> {
        positive("zero-velocity sigma", sigma)?;
        let r = -self.state.velocity;
        self.selection_update([VEL, VEL + 1, VEL + 2], r, Vector3::repeat(sigma * sigma))
    }

    /// Zero-motion update of a platform standing still: `v = 0` (standard deviation
    /// `velocity_sigma`, m/s) and, since the body does not turn, the gyro reads its bias:
    /// `ω̄ = b_g` for the mean rate `mean_gyro` of the interval, with standard deviation
    /// `gyro_sigma` (rad/s per axis — the standard error of that mean, which on a vibrating
    /// platform is far above the datasheet's white noise). Gated by χ² (6 dof); a rejected
    /// measurement changes nothing and returns `Ok(false)`.
    ///
    /// # Errors
    /// As [`Msckf::zero_velocity_update`], and for non-finite `mean_gyro` or a non-positive
    /// `gyro_sigma`.
    pub fn zero_motion_update(
        &mut self,
        velocity_sigma: f64,
        mean_gyro: &Vector3<f64>,
        gyro_sigma: &Vector3<f64>,
    ) -> Result<bool, FilterError> {
        positive("zero-velocity sigma", velocity_sigma)?;
        for k in 0..3 {
            positive("zero-rate sigma", gyro_sigma[k])?;
            if !mean_gyro[k].is_finite() {
                return Err(FilterError::NonFinite {
                    what: "mean gyro rate",
                });
            }
        }
        let v = -self.state.velocity;
        let g = mean_gyro - self.state.gyro_bias;
        let var_v = velocity_sigma * velocity_sigma;
        self.selection_update(
            [VEL, VEL + 1, VEL + 2, BG, BG + 1, BG + 2],
            SVector::<f64, 6>::new(v.x, v.y, v.z, g.x, g.y, g.z),
            SVector::<f64, 6>::new(
                var_v,
                var_v,
                var_v,
                gyro_sigma.x.powi(2),
                gyro_sigma.y.powi(2),
                gyro_sigma.z.powi(2),
            ),
        )
    }

    /// EKF update with a measurement that selects `K` state entries: `H = [e_cols]`, residual
    /// `r`, independent noise variances `var`. `S = P_cc + diag(var)`, `K = P[:, c] S⁻¹`,
    /// `δx = K r`, `P ← P − K P[c, :]`, symmetrised; χ² gate with `K` dof.
    pub(super) fn selection_update<const K: usize>(
        &mut self,
        cols: [usize; K],
        r: SVector<f64, K>,
        var: SVector<f64, K>,
    ) -> Result<bool, FilterError> {
        if !self.initialized {
            return Ok(false);
        }
        self.flush_covariance();
        let n = self.dim;
        let s = SMatrix::<f64, K, K>::from_fn(|i, j| self.cov[(cols[i], cols[j])])
            + SMatrix::<f64, K, K>::from_diagonal(&var);
        let Some(chol) = s.cholesky() else {
            return Err(FilterError::NonFiniteUpdate {
                what: "innovation covariance",
            });
        };
        let m = r.dot(&chol.solve(&r));
        let limit = self.chi2_table.get(K).copied().unwrap_or(f64::INFINITY);
        if m.is_nan() || m > limit {
            return Ok(false);
        }
        let s_inv = chol.inverse();
        let alpha = s_inv * r;
        // ws.w holds K = P[:, c] S⁻¹ (n × K) and ws.wt the rows P[c, :].
        let ws = &mut self.ws;
        for i in 0..n {
            let pc = SVector::<f64, K>::from_fn(|c, _| self.cov[(i, cols[c])]);
            let k = s_inv * pc;
            ws.dx[i] = pc.dot(&alpha);
            for c in 0..K {
                ws.w[(i, c)] = k[c];
                ws.wt[(c, i)] = pc[c];
            }
        }
        if !ws.dx[..n].iter().all(|x| x.is_finite()) {
            return Err(FilterError::NonFiniteUpdate { what: "state" });
        }
        for j in 0..n {
            for i in 0..n {
                let mut acc = 0.0;
                for c in 0..K {
                    acc += ws.w[(i, c)] * ws.wt[(c, j)];
                }
                self.cov[(i, j)] -= acc;
            }
        }
        symmetrize(&mut self.cov, n);
        self.inject();
        self.relinearize_if_stale();
        Ok(true)
    }
}

/// `Ok` for a positive finite parameter, else [`FilterError::InvalidConfig`].
pub(super) fn positive(name: &'static str, value: f64) -> Result<(), FilterError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(FilterError::InvalidConfig {
            name,
            value,
            reason: "must be positive and finite",
        })
    }
}
