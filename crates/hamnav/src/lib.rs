#![doc = include_str!("../README.md")]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

pub mod cli;
pub mod commands;
pub mod ensure;
pub mod eval;
pub mod generate;
pub mod inputs;
pub mod model_eval;
pub mod navigate;
pub mod overrides;
pub mod shared;
pub mod train;
