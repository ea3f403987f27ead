//! The latency the adapter adds per cycle, recorded by [`crate::node`]: from an image's
//! receipt (the subscription's callback) to its frame in shared memory, and from a motion
//! command's receipt from shared memory to its hand goal on ROS. Each sample is one cycle's,
//! in nanoseconds of the monotonic clock; the exit line reports p50 and max.
//!
//! ```
//! use ros_adapter::latency::Latencies;
//!
//! let mut l = Latencies::default();
//! for ns in [3_000, 1_000, 2_000] {
//!     l.record(ns);
//! }
//! assert_eq!((l.count(), l.quantile_ns(0.5), l.max_ns()), (3, Some(2_000), Some(3_000)));
//! assert_eq!(l.to_string(), "3 cycles, p50 0.002 ms, max 0.003 ms");
//! ```

use std::fmt;

/// The samples of one kind of latency, in the order they were recorded.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Latencies {
    samples_ns: Vec<u64>,
}

impl Latencies {
    /// Room for `n` samples before the first allocation in the cycle.
    pub fn with_capacity(n: usize) -> Self {
        Latencies {
            samples_ns: Vec::with_capacity(n),
        }
    }

    /// Records one cycle's latency.
    pub fn record(&mut self, ns: u64) {
        self.samples_ns.push(ns);
    }

    /// How many cycles were recorded.
    pub fn count(&self) -> usize {
        self.samples_ns.len()
    }

    /// The samples, in the order recorded (ns).
    pub fn samples_ns(&self) -> &[u64] {
        &self.samples_ns
    }

    /// The `q` quantile (0 to 1, nearest rank), `None` without samples.
    pub fn quantile_ns(&self, q: f64) -> Option<u64> {
        let mut sorted = self.samples_ns.clone();
        sorted.sort_unstable();
        let last = sorted.len().checked_sub(1)?;
        let rank = (q.clamp(0.0, 1.0) * last as f64).round() as usize;
        sorted.get(rank).copied()
    }

    /// The largest sample.
    pub fn max_ns(&self) -> Option<u64> {
        self.samples_ns.iter().copied().max()
    }
}

impl fmt::Display for Latencies {
    /// `N cycles, p50 X ms, max Y ms`, or `no cycles`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.quantile_ns(0.5), self.max_ns()) {
            (Some(p50), Some(max)) => write!(
                f,
                "{} cycles, p50 {:.3} ms, max {:.3} ms",
                self.count(),
                p50 as f64 / 1e6,
                max as f64 / 1e6
            ),
            _ => f.write_str("no cycles"),
        }
    }
}
