#![doc = include_str!("../README.md")]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

pub mod bench;
pub mod builtin;
pub mod cli;
pub mod eval;
pub mod experiment;
pub mod generate;
pub mod import;
pub mod inputs;
pub mod model_eval;
pub mod navigate;
pub mod overrides;
pub mod plot;
pub mod provenance;
pub mod report;
pub mod train;
