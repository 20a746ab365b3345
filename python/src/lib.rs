//! `hamnav._core`: the Python extension module of the `hamnav` package (pyo3), built on the
//! library crates: datasets (`data`), the learned and true Hamiltonian models of paper section
//! 3.1 (`model`), training (`learn`), the IDA-PBC controller of section 4.1 (`control`),
//! navigation with the reference governor of section 4.2 (`nav`) and the step-wise environment
//! behind the Gymnasium wrapper (`env`). NumPy arrays in and out, float64; errors are
//! `hamnav.HamnavError` carrying the Rust message.
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use pyo3::prelude::*;

mod configs;
mod control;
mod convert;
mod data;
mod env;
mod learn;
mod model;
mod nav;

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

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("HamnavError", m.py().get_type::<convert::HamnavError>())?;
    m.add_class::<data::PyDataset>()?;
    m.add_class::<model::PyModel>()?;
    m.add_class::<control::PyController>()?;
    m.add_class::<env::EnvCore>()?;
    m.add_function(wrap_pyfunction!(model::_dynamics_seconds_rust, m)?)?;
    m.add_function(wrap_pyfunction!(learn::train, m)?)?;
    m.add_function(wrap_pyfunction!(learn::generate_data, m)?)?;
    m.add_function(wrap_pyfunction!(nav::navigate, m)?)?;
    m.add_function(wrap_pyfunction!(nav::scenario_config, m)?)?;
    m.add_function(wrap_pyfunction!(configs::py_config_dir, m)?)?;
    m.add_function(wrap_pyfunction!(configs::config_text, m)?)?;
    Ok(())
}
