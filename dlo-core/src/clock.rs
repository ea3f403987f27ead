//! Time for the method's stage timings: one trait, one monotonic implementation.
//!
//! The method never reads the wall clock itself: the caller passes a [`Clock`], so that a replay
//! (or a test) can pass a logical clock and get results that do not depend on when it ran.

use std::cell::Cell;
use std::time::Instant;

/// A monotonic nanosecond clock.
pub trait Clock {
    /// Nanoseconds since an arbitrary fixed origin.
    fn now_ns(&self) -> u64;
}

/// The process's monotonic clock ([`Instant`]); its origin is when it was made.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock(Instant);

impl MonotonicClock {
    /// A clock whose origin is now.
    pub fn new() -> Self {
        Self(Instant::now())
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        u64::try_from(self.0.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }
}

/// A logical clock that advances by a fixed step on every reading (`step_ns = 0`: always zero),
/// for replays and tests whose timings must not depend on the machine.
#[derive(Debug, Clone, Default)]
pub struct StepClock {
    now: Cell<u64>,
    step_ns: u64,
}

impl StepClock {
    /// A clock at zero that advances `step_ns` per reading.
    pub fn new(step_ns: u64) -> Self {
        Self {
            now: Cell::new(0),
            step_ns,
        }
    }
}

impl Clock for StepClock {
    fn now_ns(&self) -> u64 {
        let t = self.now.get().saturating_add(self.step_ns);
        self.now.set(t);
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_step_clock_advances_by_its_step_and_the_monotonic_one_never_goes_back() {
        let c = StepClock::new(1000);
        assert_eq!((c.now_ns(), c.now_ns()), (1000, 2000));
        assert_eq!(StepClock::new(0).now_ns(), 0);
        let m = MonotonicClock::new();
        let (a, b) = (m.now_ns(), m.now_ns());
        assert!(b >= a);
    }
}
