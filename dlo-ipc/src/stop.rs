//! Clean shutdown: SIGINT (Ctrl-C) and SIGTERM set one process-wide flag that every loop polls,
//! so a process leaves its loop, drops its iceoryx2 ports and node (which removes its shared
//! memory) and exits with status 0.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::OnceLock;

static STOP: AtomicBool = AtomicBool::new(false);
static INSTALLED: OnceLock<Result<(), String>> = OnceLock::new();

/// Installs the SIGINT/SIGTERM handler (once per process; later calls return the first result).
pub fn install() -> Result<(), String> {
    INSTALLED
        .get_or_init(|| {
            ctrlc::set_handler(|| STOP.store(true, Ordering::SeqCst))
                .map_err(|e| format!("cannot install the SIGINT/SIGTERM handler: {e}"))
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
