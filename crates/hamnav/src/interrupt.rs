//! Ctrl-C for the long commands (`navigate`, `eval`): one process-wide stop flag, set by a
//! handler installed once. Long loops poll it and end cleanly with their outputs.

use std::sync::OnceLock;
use std::sync::atomic::AtomicBool;

static STOP: AtomicBool = AtomicBool::new(false);
static INSTALLED: OnceLock<Result<(), String>> = OnceLock::new();

/// The stop flag, with the Ctrl-C handler that sets it installed (once per process).
pub fn stop_flag() -> anyhow::Result<&'static AtomicBool> {
    let installed = INSTALLED.get_or_init(|| {
        ctrlc::set_handler(|| STOP.store(true, std::sync::atomic::Ordering::SeqCst))
            .map_err(|e| e.to_string())
    });
    match installed {
        Ok(()) => Ok(&STOP),
        Err(e) => anyhow::bail!("installing the Ctrl-C handler: {e}"),
    }
}
