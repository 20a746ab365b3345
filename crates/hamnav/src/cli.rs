//! The `hamnav` command line: one subcommand per user command, each defined in its own
//! module. `cargo xtask <command>` runs the same subcommands from an optimised build.

use clap::{Parser, Subcommand};

/// Safe autonomous navigation with a learned SE(3) Hamiltonian model.
#[derive(Debug, Parser)]
#[command(name = "hamnav", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The user commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Simulate PID flights and write the train/test MCAP datasets.
    GenerateData(crate::generate::Args),
    /// Import flight logs from CSV or NPY/NPZ arrays into the MCAP dataset format.
    ImportData(crate::import::Args),
    /// Train the SE(3) Hamiltonian neural ODE on a dataset.
    Train(crate::train::Args),
    /// Fly the hexarotor safely through an unknown world (the main job).
    Navigate(crate::navigate::Args),
    /// The Monte Carlo evaluation: every method on the same seeded worlds (`configs/eval.toml`).
    Eval(crate::eval::Args),
    /// Performance experiments.
    Bench(crate::bench::Args),
    /// Experiments too heavy for the test suite (e.g. `experiment learned-control`).
    Experiment(crate::experiment::Args),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::GenerateData(args) => crate::generate::run(args),
        Command::ImportData(args) => crate::import::run(args),
        Command::Train(args) => crate::train::run(args),
        Command::Navigate(args) => crate::navigate::run(args),
        Command::Eval(args) => crate::eval::run(args),
        Command::Bench(args) => crate::bench::run(args),
        Command::Experiment(args) => crate::experiment::run(args),
    }
}
