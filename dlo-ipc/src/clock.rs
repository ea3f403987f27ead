//! The monotonic clock of every stamp, and deadlines on it.

use std::time::Duration;

/// `CLOCK_MONOTONIC` in nanoseconds. Shared by all processes on the machine (unlike
/// [`std::time::Instant`], whose origin is private), never jumps, and does not allocate.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC is always available on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0);
    // Both fields are non-negative for CLOCK_MONOTONIC.
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

/// A point in monotonic time by which something must have happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Deadline {
    /// Monotonic nanoseconds.
    pub at_ns: u64,
}

impl Deadline {
    /// `after` from now.
    pub fn after(after: Duration) -> Self {
        Self::after_ns(after.as_nanos().min(u64::MAX as u128) as u64)
    }

    /// `ns` nanoseconds from now.
    pub fn after_ns(ns: u64) -> Self {
        Deadline {
            at_ns: monotonic_ns().saturating_add(ns),
        }
    }

    /// Whether it has passed.
    pub fn passed(&self) -> bool {
        monotonic_ns() >= self.at_ns
    }

    /// Nanoseconds left (0 once passed).
    pub fn remaining_ns(&self) -> u64 {
        self.at_ns.saturating_sub(monotonic_ns())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_is_monotonic_and_in_nanoseconds() {
        let a = monotonic_ns();
        std::thread::sleep(Duration::from_millis(5));
        let b = monotonic_ns();
        assert!(b > a);
        assert!(b - a >= 5_000_000, "{}", b - a);
        assert!(b - a < 5_000_000_000);
    }

    #[test]
    fn deadlines_pass() {
        let d = Deadline::after(Duration::from_millis(2));
        assert!(!d.passed());
        assert!(d.remaining_ns() <= 2_000_000);
        std::thread::sleep(Duration::from_millis(3));
        assert!(d.passed());
        assert_eq!(d.remaining_ns(), 0);
    }
}
