//! Speed over a time window.
//!
//! One tick of the paper's vehicle is 1.7 cm, so at 1 m/s a wheel gives about 0.3 ticks per
//! 5 ms sample: the delta of a single sample says nothing about speed. The odometer therefore
//! differences the cumulative counts over a window of at least `window` seconds.

use std::collections::VecDeque;

/// The shortest baseline, s, over which a speed is estimated at all: below it a difference
/// quotient says nothing and its variance would overflow.
pub(crate) const MIN_BASELINE: f64 = 1e-6;

/// A cumulative reading kept for the velocity estimate: time (s) and unwrapped tick totals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct WindowSample {
    pub t: f64,
    pub left: i64,
    pub right: i64,
}

/// The differences between the newest sample and the oldest one of the window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct WindowDelta {
    pub dt: f64,
    pub left: i64,
    pub right: i64,
}

/// A bounded history of cumulative counts, allocated once.
#[derive(Debug, Clone)]
pub(crate) struct VelocityWindow {
    window: f64,
    capacity: usize,
    samples: VecDeque<WindowSample>,
}

impl VelocityWindow {
    /// A window of `window` seconds holding at most `capacity` (≥ 2) samples.
    pub fn new(window: f64, capacity: usize) -> Self {
        Self {
            window,
            capacity,
            samples: VecDeque::with_capacity(capacity),
        }
    }

    /// Adds the newest sample. Keeps, as the oldest, the newest sample that is at least
    /// `window` seconds older than this one, so the baseline is never shorter than the window
    /// once enough history exists (or than the capacity allows). Never allocates.
    pub fn push(&mut self, sample: WindowSample) {
        while self.samples.len() >= 2 && self.samples[1].t <= sample.t - self.window {
            self.samples.pop_front();
        }
        if self.samples.len() >= self.capacity {
            self.samples.pop_front();
        }
        self.samples.push_back(sample);
    }

    /// Forgets all samples.
    pub fn clear(&mut self) {
        self.samples.clear();
    }

    /// Newest minus oldest, or `None` until two samples at least [`MIN_BASELINE`] apart exist.
    pub fn delta(&self) -> Option<WindowDelta> {
        let (first, last) = (self.samples.front()?, self.samples.back()?);
        let dt = last.t - first.t;
        (dt >= MIN_BASELINE).then(|| WindowDelta {
            dt,
            left: last.left.wrapping_sub(first.left),
            right: last.right.wrapping_sub(first.right),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(t: f64, left: i64) -> WindowSample {
        WindowSample {
            t,
            left,
            right: left,
        }
    }

    #[test]
    fn baseline_is_at_least_the_window() {
        let mut w = VelocityWindow::new(0.1, 64);
        for i in 0..100 {
            w.push(s(i as f64 * 0.005, i));
        }
        let d = w.delta().unwrap();
        // Newest at 0.495 s; oldest kept is the newest at or before 0.395 s.
        assert!((d.dt - 0.1).abs() < 1e-9, "dt = {}", d.dt);
        assert_eq!(d.left, 20);
    }

    #[test]
    fn capacity_bounds_the_history_without_growing() {
        let mut w = VelocityWindow::new(10.0, 4);
        for i in 0..10 {
            w.push(s(i as f64, i));
        }
        assert_eq!(w.samples.len(), 4);
        assert!(w.samples.capacity() >= 4);
        assert_eq!(w.delta().unwrap().dt, 3.0);
    }

    #[test]
    fn a_single_sample_gives_no_estimate() {
        let mut w = VelocityWindow::new(0.1, 8);
        assert!(w.delta().is_none());
        w.push(s(1.0, 0));
        assert!(w.delta().is_none());
    }
}
