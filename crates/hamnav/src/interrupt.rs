//! Ctrl-C for the long commands that run the navigation loop (`navigate`, `eval`, `bench
//! navigate`): the process-wide stop flag of [`crate::cli::stop_flag`], whose handler the
//! command line installs. Long loops poll it and end cleanly with their outputs.

use std::sync::atomic::AtomicBool;

/// The stop flag (set by the first Ctrl-C once the command line installed its handler).
pub fn stop_flag() -> &'static AtomicBool {
    crate::cli::stop_flag()
}
