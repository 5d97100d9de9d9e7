//! The sliding window: state augmentation with a clone per frame, feature ingestion, pruning
//! of redundant clones and the online-reset check.

use super::*;

impl Msckf {
    /// Adds a clone of the IMU pose (eqs. 16–18 with the clone Jacobian selecting δθ and δp).
    pub(super) fn augment(&mut self) {
        let n = self.dim;
        let src = [THETA, THETA + 1, THETA + 2, POS, POS + 1, POS + 2];
        let ld = self.cov.nrows();
        let p = self.cov.as_mut_slice();
        for (a, &sa) in src.iter().enumerate() {
            for j in 0..n {
                let v = p[j + sa * ld];
                p[n + a + j * ld] = v;
                p[j + (n + a) * ld] = v;
            }
        }
        for (a, &sa) in src.iter().enumerate() {
            for (b, &sb) in src.iter().enumerate() {
                self.cov[(n + a, n + b)] = self.cov[(sa, sb)];
            }
        }
        self.dim = n + CLONE_DIM;
        self.frame_count += 1;
        self.clones.push(CloneState {
            id: self.frame_count,
            stamp: self.time,
            orientation: self.state.orientation,
            position: self.state.position,
            position_null: self.state.position,
        });
    }

    pub(super) fn ingest(&mut self, frame: &FeatureFrame, report: &mut UpdateReport) {
        let clone = self.frame_count;
        for tr in &mut self.tracks {
            tr.seen = false;
        }
        let (mut tracked, mut valid) = (0usize, 0usize);
        for o in &frame.observations {
            if !o.is_finite() {
                report.observations_rejected += 1;
                continue;
            }
            let obs = Obs {
                clone,
                z: [o.u0, o.v0, o.u1, o.v1],
            };
            match self.index.get(&o.id) {
                Some(&k) => {
                    let tr = &mut self.tracks[k];
                    if tr.seen {
                        report.observations_rejected += 1;
                        continue;
                    }
                    tr.obs.push(obs);
                    tr.seen = true;
                    tracked += 1;
                    valid += 1;
                }
                None => {
                    if self.tracks.len() >= self.cfg.max_features {
                        report.observations_rejected += 1;
                        continue;
                    }
                    let mut v = self
                        .spare
                        .pop()
                        .unwrap_or_else(|| Vec::with_capacity(self.cfg.max_clones + 2));
                    v.push(obs);
                    self.index.insert(o.id, self.tracks.len());
                    self.tracks.push(Track {
                        id: o.id,
                        obs: v,
                        seen: true,
                    });
                    valid += 1;
                }
            }
        }
        report.observations = valid;
        self.tracking_rate = if valid > 0 {
            tracked as f64 / valid as f64
        } else {
            0.0
        };
    }

    pub(super) fn clone_index(&self, id: u64) -> Option<usize> {
        self.clones.binary_search_by_key(&id, |c| c.id).ok()
    }

    /// Picks two clones to drop (S-MSCKF rule): the two after the key clone (fourth newest)
    /// go if they are close to it in rotation and translation while tracking is good;
    /// otherwise the oldest clones go.
    pub(super) fn select_redundant(&mut self) {
        let n = self.clones.len();
        self.ws.removed.clear();
        if n < 5 {
            return;
        }
        let key = &self.clones[n - 4];
        let mut oldest = 0;
        for c in [n - 3, n - 2] {
            let cl = &self.clones[c];
            let angle = key.orientation.angle_to(&cl.orientation);
            let dist = (key.position - cl.position).norm();
            if angle < self.cfg.rotation_threshold
                && dist < self.cfg.translation_threshold
                && self.tracking_rate > self.cfg.tracking_rate_threshold
            {
                self.ws.removed.push(cl.id);
            } else {
                self.ws.removed.push(self.clones[oldest].id);
                oldest += 1;
            }
        }
        self.ws.removed.sort_unstable();
        self.ws.removed.dedup();
    }

    pub(super) fn prune(&mut self, report: &mut UpdateReport) {
        self.select_redundant();
        let removed = std::mem::take(&mut self.ws.removed);
        let mut cand = std::mem::take(&mut self.ws.candidates);
        cand.clear();
        for (i, tr) in self.tracks.iter().enumerate() {
            let involved = tr.obs.iter().filter(|o| removed.contains(&o.clone)).count();
            if involved >= 2 {
                cand.push(i);
            }
        }
        self.ws.removed = removed;
        let stats = self.update_features(&cand, true);
        self.ws.candidates = cand;
        self.add_stats(report, &stats);
        let removed = std::mem::take(&mut self.ws.removed);
        for tr in &mut self.tracks {
            tr.obs.retain(|o| !removed.contains(&o.clone));
        }
        // Remove clones from the newest to the oldest so indices stay valid.
        for &id in removed.iter().rev() {
            if let Some(ci) = self.clone_index(id) {
                let start = self.imu_dim + CLONE_DIM * ci;
                remove_block(&mut self.cov, self.dim, start, CLONE_DIM);
                self.dim -= CLONE_DIM;
                self.clones.remove(ci);
            }
        }
        self.ws.removed = removed;
        let mut i = 0;
        while i < self.tracks.len() {
            if self.tracks[i].obs.is_empty() {
                self.remove_track(i);
            } else {
                i += 1;
            }
        }
    }

    pub(super) fn check_reset(&mut self) -> bool {
        let thr = self.cfg.position_std_threshold;
        if thr <= 0.0 {
            return false;
        }
        let worst = (0..3)
            .map(|k| self.cov[(POS + k, POS + k)])
            .fold(0.0f64, f64::max)
            .sqrt();
        if worst <= thr {
            return false;
        }
        self.clones.clear();
        self.clear_tracks();
        self.reset_covariance();
        self.reset_first_estimates();
        true
    }
}
