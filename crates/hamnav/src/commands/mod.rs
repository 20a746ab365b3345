//! The user commands, one module each: its options (a clap `Args`), its `run` and what only it
//! uses. Commands are leaves: none is imported by another module but the dispatcher
//! (`crate::cli`); what two commands share sits below them (`crate::shared`, `crate::ensure`
//! and the libraries of the app: `generate`, `train`, `model_eval`, `navigate`, `eval`, ...).
//! A command ends with `Ok`, an error (exit status 1) or a [`crate::shared::Exit`] (another
//! status), and never exits itself.

pub mod bench;
pub mod configs;
pub mod eval;
pub mod evaluate_model;
pub mod experiment;
pub mod generate_data;
pub mod import_data;
pub mod navigate;
pub mod report;
pub mod train;
