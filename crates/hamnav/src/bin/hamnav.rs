//! The `hamnav` binary.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = hamnav::cli::Cli::parse();
    match hamnav::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
