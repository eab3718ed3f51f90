//! Cooperative cancellation: the CLI's Ctrl-C handler sets the flag, the solver loops
//! check it between kernel passes and return [`crate::Error::Interrupted`].

use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Asks every running solve to stop at its next check.
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// True once [`request`] was called.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}

/// Withdraws a request, so that the next solve runs: for a host process that goes on after
/// an interrupted solve (the Python package, after it raised `KeyboardInterrupt`).
pub fn clear() {
    REQUESTED.store(false, Ordering::SeqCst);
}
