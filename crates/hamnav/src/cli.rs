//! The `hamnav` command line: one subcommand per user command. `cargo xtask <command>` runs
//! the same subcommands from an optimised build.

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
    GenerateData,
    /// Import flight logs from CSV or NPY/NPZ arrays into the MCAP dataset format.
    ImportData,
    /// Train the SE(3) Hamiltonian neural ODE on a dataset.
    Train,
    /// Fly the hexarotor safely through an unknown world (the main job).
    Navigate,
    /// Performance experiments.
    Bench,
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::GenerateData | Command::ImportData | Command::Train | Command::Navigate | Command::Bench => {
            anyhow::bail!("this command is not implemented yet")
        }
    }
}
