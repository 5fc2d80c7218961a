//! SIGINT and SIGTERM for processes of this transport, which have no iceoryx2 node to catch
//! them: a flag that loops read, so a terminated actor ends as one that was asked to stop.

use std::sync::Arc;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

fn flag() -> &'static Arc<AtomicBool> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            // Registration fails only for signals that cannot be caught; these two can.
            let _ = signal_hook::flag::register(signal, flag.clone());
        }
        flag
    })
}

/// Installs the handlers (call it at start: a signal before the first look is then caught too).
pub fn install() {
    flag();
}

/// Whether SIGINT or SIGTERM has arrived.
pub fn termination_requested() -> bool {
    flag().load(Ordering::Relaxed)
}
