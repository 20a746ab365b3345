//! Ctrl-C for the library calls that run long (`navigate`, `generate_data`): they run on a
//! worker thread while the calling thread waits without the GIL and watches Python's signals.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use pyo3::prelude::*;

use crate::convert;

/// The stop flag of the library calls that run on a worker thread (`navigate`,
/// `generate_data`): set when Python sees Ctrl-C, polled by the library's loops.
pub(crate) static STOP: AtomicBool = AtomicBool::new(false);

/// Runs `f` on a worker thread while this thread waits without the GIL and checks for Ctrl-C
/// every 20 ms: on Ctrl-C it sets [`STOP`] (which the library's loops poll), waits for `f` to
/// stop and raises the `KeyboardInterrupt`.
pub(crate) fn run_interruptibly<T: Send + 'static>(
    py: Python<'_>,
    f: impl FnOnce() -> T + Send + 'static,
) -> PyResult<T> {
    STOP.store(false, Ordering::SeqCst);
    let handle = std::thread::Builder::new()
        .name("hamnav-worker".into())
        .spawn(f)
        .map_err(|e| convert::err(format!("cannot start a worker thread: {e}")))?;
    while !handle.is_finished() {
        py.detach(|| std::thread::sleep(Duration::from_millis(20)));
        if let Err(e) = py.check_signals() {
            STOP.store(true, Ordering::SeqCst);
            // The loop stops at its next check; its partial result is dropped.
            let _ = py.detach(|| handle.join());
            STOP.store(false, Ordering::SeqCst);
            return Err(e);
        }
    }
    handle.join().map_err(|_| convert::err("the hamnav worker thread panicked"))
}
