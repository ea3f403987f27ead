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
//! * [`PortError`]: a port that could not be created or used, naming the service, with
//!   iceoryx2's error as its source.
//! * [`handoff`]: the two-process iceoryx2 frame hand-off that the benchmarks measure (dlo-ipc's
//!   `handoff`, the ros-adapter's `transport`), in one place so that both measure the same.
//! * [`memory`]: the C allocator kept from returning freed buffers to the kernel, so that a
//!   process working frame by frame does not fault its image buffers in again each time.
//! * [`convert`]: exact conversions between `dlo-core` types and the `shm-schema` payloads — a
//!   pose or spline that travels through shared memory comes out bit for bit as it went in.
#![warn(missing_docs)]

pub mod clock;
pub mod convert;
mod error;
pub mod graph;
pub mod handoff;
pub mod memory;
pub mod stop;
pub mod wake;

pub use clock::{monotonic_ns, Deadline};
pub use error::{Iceoryx2Error, PortError};
pub use graph::{GraphError, GraphNode};
pub use stop::SignalError;
pub use wake::{Notify, WakeError, WakeOn, WakeOnAny, WakeSet};
