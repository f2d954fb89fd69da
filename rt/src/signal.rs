//! SIGINT, SIGTERM and SIGHUP as a request to stop: the first sets a flag that the loop (or
//! the emulated drives' runner) reads every cycle and stops gracefully on; a second one while
//! the flag is still set ends the process at once (exit 1), so that a stop always works, even
//! when the graceful one does not come.

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, OnceLock};

/// Registers the handlers (once per process; later calls return the same flag) and returns
/// the flag they set.
pub fn stop_on_signals() -> std::io::Result<&'static AtomicBool> {
    static STOP: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    let flag = STOP.get_or_init(Arc::default);
    for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
        // The conditional exit first: it sees the flag as the previous signal left it.
        signal_hook::flag::register_conditional_shutdown(sig, 1, flag.clone())?;
        signal_hook::flag::register(sig, flag.clone())?;
    }
    Ok(flag)
}
