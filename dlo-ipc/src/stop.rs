//! Clean shutdown: SIGINT (Ctrl-C) and SIGTERM set one process-wide flag that every loop polls,
//! so a process leaves its loop, drops its iceoryx2 ports and node (which removes its shared
//! memory) and exits with status 0.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

static STOP: AtomicBool = AtomicBool::new(false);
static INSTALLED: OnceLock<Result<(), SignalError>> = OnceLock::new();

/// The SIGINT/SIGTERM handler could not be installed (another handler is installed already, or
/// the OS refused): a process without it cannot stop cleanly, so it does not start.
#[derive(Debug, Clone, thiserror::Error)]
#[error("cannot install the SIGINT/SIGTERM handler")]
pub struct SignalError(#[source] Arc<ctrlc::Error>);

/// Installs the SIGINT/SIGTERM handler (once per process; later calls return the first result).
pub fn install() -> Result<(), SignalError> {
    INSTALLED
        .get_or_init(|| {
            ctrlc::set_handler(|| STOP.store(true, Ordering::SeqCst))
                .map_err(|e| SignalError(Arc::new(e)))
        })
        .clone()
}

/// Whether a stop was requested (by a signal or [`request`]).
pub fn requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// Requests a stop from inside the process.
pub fn request() {
    STOP.store(true, Ordering::SeqCst);
}
