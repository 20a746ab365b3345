//! `hamnav._core`: the Python extension module of the `hamnav` package (pyo3), built on the
//! library crates: datasets (`data`), the learned and true Hamiltonian models of paper section
//! 3.1 (`model`), training (`learn`), the IDA-PBC controller of section 4.1 (`control`),
//! navigation with the reference governor of section 4.2 (`nav`) and the step-wise environment
//! behind the Gymnasium wrapper (`env`). NumPy arrays in and out, float64; errors are
//! `hamnav.HamnavError` carrying the Rust message.
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

use pyo3::prelude::*;

mod configs;
mod control;
mod convert;
mod data;
mod env;
mod interrupt;
mod learn;
mod model;
mod nav;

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
