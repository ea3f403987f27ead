//! What every DLOGrasp process shares.
//!
//! * [`clock`]: the monotonic nanosecond clock every stamp comes from (`CLOCK_MONOTONIC`, the same
//!   in every process of the machine, so stamps from different processes compare directly).
//! * [`graph`]: the iceoryx2 node of a process on its graph's file prefix (one prefix per run, so
//!   two runs never share a service and a crashed run leaves nothing a new one trips over), the
//!   clean-up of a prefix, and the readiness line a launcher waits for.
//! * [`stop`]: one flag set by SIGINT/SIGTERM, polled by every loop.
//! * [`wake`]: the wake-up event of each service: a publisher notifies it after it sends, a
//!   reader waits on it between polls instead of sleeping.
//! * [`convert`]: exact conversions between `dlo-core` types and the `shm-schema` payloads — a
//!   pose or spline that travels through shared memory comes out bit for bit as it went in.
#![warn(missing_docs)]

pub mod clock;
pub mod convert;
pub mod graph;
pub mod stop;
pub mod wake;

pub use clock::{monotonic_ns, Deadline};
pub use graph::{GraphError, GraphNode};
pub use wake::{Notify, WakeOn, WakeOnAny, WakeSet};

/// The one-line error of a failed iceoryx2 port operation: `what: <iceoryx2's error>`, as every
/// process reports a port it cannot create or use.
pub fn port_error(what: &str, e: impl core::fmt::Debug) -> String {
    format!("{what}: {e:?}")
}
