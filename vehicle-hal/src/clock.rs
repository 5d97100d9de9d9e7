//! Injected time.
//!
//! Every watchdog, heartbeat and timeout in this crate reads time through the [`Clock`] trait.
//! Production code uses [`MonotonicClock`]; tests use [`ManualClock`], which only moves when the
//! test advances it, so timeout tests are exact and never sleep.
//!
//! Points in time are `f64` seconds since the clock's epoch, like every stamp in the crate. The
//! drivers round them to whole nanoseconds ([`to_duration`]) before they compare deadlines, so a
//! [`ManualClock`] advanced in whole nanoseconds gives exactly the same timeouts as integer
//! arithmetic would.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A monotonic time source. `now()` never decreases.
pub trait Clock {
    /// Time elapsed since the clock's own epoch, s.
    fn now(&self) -> f64;
}

impl<C: Clock + ?Sized> Clock for &C {
    fn now(&self) -> f64 {
        (**self).now()
    }
}

/// A time in seconds as a [`Duration`], rounded to the nearest nanosecond: NaN and negative
/// times become zero, times beyond `Duration::MAX` saturate.
///
/// The crate's drivers, emulators and the simulated vehicle keep their deadlines in whole
/// nanoseconds through this, so `0.21 s − 0.01 s` is exactly 200 ms.
pub fn to_duration(seconds: f64) -> Duration {
    match Duration::try_from_secs_f64(seconds) {
        Ok(d) => d,
        Err(_) if seconds > 0.0 => Duration::MAX,
        Err(_) => Duration::ZERO,
    }
}

/// The clock's time as a [`Duration`] (see [`to_duration`]).
pub(crate) fn now_duration<C: Clock + ?Sized>(clock: &C) -> Duration {
    to_duration(clock.now())
}

/// The operating system's monotonic clock (`std::time::Instant`), with its epoch at creation.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    epoch: Instant,
}

impl MonotonicClock {
    /// A clock whose epoch is now.
    pub fn new() -> Self {
        Self {
            epoch: Instant::now(),
        }
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }
}

/// A clock that moves only when told to. Clones share the same time, so a test can hand one
/// clone to a driver and keep another to advance it.
#[derive(Debug, Clone, Default)]
pub struct ManualClock {
    nanos: Arc<AtomicU64>,
}

impl ManualClock {
    /// A clock at time zero.
    pub fn new() -> Self {
        Self::default()
    }

    /// Moves the clock forward by `dt` (saturating at about 584 years).
    pub fn advance(&self, dt: Duration) {
        let dt = u64::try_from(dt.as_nanos()).unwrap_or(u64::MAX);
        let _ = self
            .nanos
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |t| {
                Some(t.saturating_add(dt))
            });
    }

    /// Sets the clock to `t` if `t` is not earlier than the current time; returns whether it
    /// moved (a clock never goes back).
    pub fn set(&self, t: Duration) -> bool {
        let t = u64::try_from(t.as_nanos()).unwrap_or(u64::MAX);
        self.nanos
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |now| {
                (t >= now).then_some(t)
            })
            .is_ok()
    }
}

impl ManualClock {
    /// The clock's time as a [`Duration`] (whole nanoseconds, no rounding).
    pub fn elapsed(&self) -> Duration {
        Duration::from_nanos(self.nanos.load(Ordering::SeqCst))
    }
}

impl Clock for ManualClock {
    fn now(&self) -> f64 {
        self.elapsed().as_secs_f64()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manual_clock_is_shared_and_never_goes_back() {
        let a = ManualClock::new();
        let b = a.clone();
        a.advance(Duration::from_millis(5));
        assert_eq!(b.now(), 0.005);
        assert!(!b.set(Duration::from_millis(4)));
        assert!(b.set(Duration::from_millis(7)));
        assert_eq!(a.now(), 0.007);
        assert_eq!(a.elapsed(), Duration::from_millis(7));
    }

    #[test]
    fn whole_nanoseconds_survive_the_round_trip_through_seconds() {
        // Up to 8 days of nanoseconds (far below the 2⁵¹ ns where it would stop), f64 seconds round back to the same integer.
        let mut n: u64 = 1;
        while n < 100_000_000_000_000 {
            for k in [n, n + 1, n * 3 + 7, n * 7 - 1] {
                let c = ManualClock::new();
                c.advance(Duration::from_nanos(k));
                assert_eq!(now_duration(&c), Duration::from_nanos(k), "{k} ns");
            }
            n *= 10;
        }
        assert_eq!(
            to_duration(0.21) - to_duration(0.01),
            Duration::from_millis(200)
        );
        assert_eq!(to_duration(f64::NAN), Duration::ZERO);
        assert_eq!(to_duration(-1.0), Duration::ZERO);
        assert_eq!(to_duration(f64::INFINITY), Duration::MAX);
    }

    #[test]
    fn monotonic_clock_does_not_decrease() {
        let c = MonotonicClock::new();
        let t0 = c.now();
        assert!(c.now() >= t0);
    }
}
