//! The process's signals: a broken pipe ends the program quietly (as for any Unix filter), and
//! SIGINT or SIGTERM ask a long run to stop at its next control update, keeping what it did.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

/// Set by the handler; read by the runs.
static INTERRUPTED: OnceLock<Arc<AtomicBool>> = OnceLock::new();

extern "C" fn on_interrupt(_: libc::c_int) {
    if let Some(flag) = INTERRUPTED.get() {
        flag.store(true, Ordering::Relaxed);
    }
    // A second signal ends the process at once.
    // SAFETY: resetting a signal's disposition to the default is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, libc::SIG_DFL);
        libc::signal(libc::SIGTERM, libc::SIG_DFL);
    }
}

/// A write to a closed pipe ends the process with SIGPIPE, quietly, instead of an error on
/// every `println!`.
pub(crate) fn default_sigpipe() {
    // SAFETY: setting a signal's disposition at start-up, before any thread is spawned.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// The flag that SIGINT and SIGTERM set from now on.
pub(crate) fn interruption_flag() -> Arc<AtomicBool> {
    let flag = INTERRUPTED
        .get_or_init(|| Arc::new(AtomicBool::new(false)))
        .clone();
    let handler = on_interrupt as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores to an atomic and resets the dispositions.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
    flag
}
