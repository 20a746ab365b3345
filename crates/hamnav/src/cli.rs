//! The `hamnav` command line: one subcommand per user command, each defined in its own
//! module. `cargo xtask <command>` runs the same subcommands from an optimised build.

use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Parser, Subcommand};

/// Safe autonomous navigation with a learned SE(3) Hamiltonian model.
#[derive(Debug, Parser)]
#[command(name = "hamnav", version, about, after_help = EXIT_CODES)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The exit codes of every command (also in the README).
pub const EXIT_CODES: &str = "Exit codes:
  0    success (navigate: the goal was reached)
  1    error: bad input (the message names the file, field and value) or a failed step
  2    bad command line (unknown option, missing value)
  3    navigate: the flight ended without reaching the goal (collision, timeout, no path, ...);
       its outputs are written and summary.json says why
  130  interrupted (Ctrl-C): long commands stop at a safe point and keep their checkpoints";

/// The user commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Simulate PID flights and write the train/test MCAP datasets.
    GenerateData(crate::generate::Args),
    /// Import flight logs from CSV or NPY/NPZ arrays into the MCAP dataset format.
    ImportData(crate::import::Args),
    /// Train the SE(3) Hamiltonian neural ODE on a dataset.
    Train(crate::train::Args),
    /// Score a trained model on datasets (e.g. flights generated with another seed).
    EvaluateModel(crate::model_eval::Args),
    /// Fly the hexarotor safely through an unknown world (the main job).
    Navigate(crate::navigate::Args),
    /// The Monte Carlo evaluation: every method on the same seeded worlds (`configs/eval.toml`).
    Eval(crate::eval::Args),
    /// Regenerate docs/results.md from the evaluation and training outputs.
    Report(crate::report::Args),
    /// Performance experiments.
    Bench(crate::bench::Args),
    /// Experiments too heavy for the test suite (e.g. `experiment learned-control`).
    Experiment(crate::experiment::Args),
    /// List the built-in configurations, write copies to edit (`--out configs`) or print one.
    Configs(crate::builtin::Args),
}

/// The exit status of a command stopped by Ctrl-C (128 + SIGINT, as shells report it).
pub const INTERRUPTED_EXIT_CODE: i32 = 130;

static STOP: AtomicBool = AtomicBool::new(false);

/// The Ctrl-C flag the long loops of every long command poll (`train`, `generate-data`,
/// `navigate`, `eval`, `bench`, `experiment`). It is set only once [`install_stop_handler`]
/// ran (their command lines do); library callers that install no handler keep Ctrl-C's
/// default effect.
pub fn stop_flag() -> &'static AtomicBool {
    &STOP
}

/// Makes the first Ctrl-C set [`stop_flag`] (the command then stops at its next check and
/// exits with [`INTERRUPTED_EXIT_CODE`]); a second Ctrl-C exits at once with that status.
/// Either way nothing is left half-written: every output is written to a temporary name and
/// renamed into place.
pub fn install_stop_handler() -> anyhow::Result<()> {
    use anyhow::Context;
    ctrlc::set_handler(|| {
        if STOP.swap(true, Ordering::SeqCst) {
            eprintln!("interrupted again: exiting now");
            std::process::exit(INTERRUPTED_EXIT_CODE);
        }
        eprintln!("interrupted: stopping at the next safe point (Ctrl-C again to exit at once)");
    })
    .context("installing the Ctrl-C handler")
}

/// Prints `message` and exits with [`INTERRUPTED_EXIT_CODE`]: the end of a command stopped by
/// Ctrl-C.
pub fn exit_interrupted(message: impl std::fmt::Display) -> ! {
    eprintln!("{message}");
    std::process::exit(INTERRUPTED_EXIT_CODE)
}

/// Checks a number given on the command line: finite and within `[min, max]`, or an error
/// naming the option, its value and the range.
pub fn check_range(option: &str, value: f64, min: f64, max: f64) -> anyhow::Result<()> {
    if !(value.is_finite() && value >= min && value <= max) {
        anyhow::bail!("{option} = {value}: must be finite and in [{min}, {max}]");
    }
    Ok(())
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    if matches!(
        cli.command,
        Command::GenerateData(_)
            | Command::Train(_)
            | Command::EvaluateModel(_)
            | Command::Navigate(_)
            | Command::Eval(_)
            | Command::Bench(_)
            | Command::Experiment(_)
    ) {
        install_stop_handler()?;
    }
    match cli.command {
        Command::GenerateData(args) => crate::generate::run(args),
        Command::ImportData(args) => crate::import::run(args),
        Command::Train(args) => crate::train::run(args),
        Command::EvaluateModel(args) => crate::model_eval::run(args),
        Command::Navigate(args) => crate::navigate::run(args),
        Command::Eval(args) => crate::eval::run(args),
        Command::Report(args) => crate::report::run(args),
        Command::Bench(args) => crate::bench::run(args),
        Command::Experiment(args) => crate::experiment::run(args),
        Command::Configs(args) => crate::builtin::run(args),
    }
}
