//! `hamnav generate-data`: simulated PID flights written as the train/test MCAP datasets (paper section 3.2).

/// Options of this command.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the command.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("this command is not implemented yet")
}
