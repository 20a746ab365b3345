//! The `hamnav` binary: parses the command line, makes Ctrl-C stop the long commands at a safe
//! point, runs the command and exits with its status. The only place that exits the process.

use std::process::ExitCode;
use std::sync::atomic::Ordering;

use anyhow::Context;
use clap::Parser;
use hamnav::shared::{Exit, INTERRUPTED_EXIT_CODE, stop_flag};

fn main() -> ExitCode {
    let cli = hamnav::cli::Cli::parse();
    // The first Ctrl-C sets the flag the command polls (it then stops at its next check and
    // returns an `Exit`); a second one exits at once. Either way nothing is left half-written:
    // every output is written to a temporary name and renamed into place.
    let handler = || {
        ctrlc::set_handler(|| {
            if stop_flag().swap(true, Ordering::SeqCst) {
                eprintln!("interrupted again: exiting now");
                std::process::exit(INTERRUPTED_EXIT_CODE.into());
            }
            eprintln!("interrupted: stopping at the next safe point (Ctrl-C again to exit at once)");
        })
        .context("installing the Ctrl-C handler")
    };
    let result = if cli.command.stops_on_ctrl_c() { handler() } else { Ok(()) };
    match result.and_then(|()| hamnav::cli::run(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => match Exit::of(&e) {
            Some(exit) => {
                if !exit.message.is_empty() {
                    eprintln!("{}", exit.message);
                }
                ExitCode::from(exit.code)
            }
            None => {
                eprintln!("error: {e:#}");
                ExitCode::FAILURE
            }
        },
    }
}
