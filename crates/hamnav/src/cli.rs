//! The `hamnav` command line: one subcommand per user command, each defined in its own module
//! of [`crate::commands`]. `cargo xtask <command>` runs the same subcommands from an optimised
//! build.

use clap::{Parser, Subcommand};

use crate::commands;
use crate::shared::EXIT_CODES;

/// Safe autonomous navigation with a learned SE(3) Hamiltonian model.
#[derive(Debug, Parser)]
#[command(name = "hamnav", version, about, after_help = EXIT_CODES)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The user commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Simulate PID flights and write the train/test MCAP datasets.
    GenerateData(commands::generate_data::Args),
    /// Import flight logs from CSV or NPY/NPZ arrays into the MCAP dataset format.
    ImportData(commands::import_data::Args),
    /// Train the SE(3) Hamiltonian neural ODE on a dataset.
    Train(commands::train::Args),
    /// Score a trained model on datasets (e.g. flights generated with another seed).
    EvaluateModel(commands::evaluate_model::Args),
    /// Fly the hexarotor safely through an unknown world (the main job).
    Navigate(commands::navigate::Args),
    /// The Monte Carlo evaluation: every method on the same seeded worlds (`configs/eval.toml`).
    Eval(commands::eval::Args),
    /// Regenerate docs/results.md from the evaluation and training outputs.
    Report(commands::report::Args),
    /// Performance experiments.
    Bench(commands::bench::Args),
    /// Experiments too heavy for the test suite (e.g. `experiment learned-control`).
    Experiment(commands::experiment::Args),
    /// List the built-in configurations, write copies to edit (`--out configs`) or print one.
    Configs(commands::configs::Args),
}

impl Command {
    /// Whether the command stops at a safe point on Ctrl-C (it polls
    /// [`crate::shared::stop_flag`]; the binary then makes Ctrl-C set the flag).
    pub fn stops_on_ctrl_c(&self) -> bool {
        matches!(
            self,
            Self::GenerateData(_)
                | Self::Train(_)
                | Self::EvaluateModel(_)
                | Self::Navigate(_)
                | Self::Eval(_)
                | Self::Bench(_)
                | Self::Experiment(_)
        )
    }
}

/// Runs a parsed command line. A command that ends other than by success or an error returns
/// a [`crate::shared::Exit`] for the binary to exit with.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::GenerateData(args) => commands::generate_data::run(args),
        Command::ImportData(args) => commands::import_data::run(args),
        Command::Train(args) => commands::train::run(args),
        Command::EvaluateModel(args) => commands::evaluate_model::run(args),
        Command::Navigate(args) => commands::navigate::run(args),
        Command::Eval(args) => commands::eval::run(args),
        Command::Report(args) => commands::report::run(args),
        Command::Bench(args) => commands::bench::run(args),
        Command::Experiment(args) => commands::experiment::run(args),
        Command::Configs(args) => commands::configs::run(args),
    }
}
