//! `hamnav navigate`: safe navigation in an unknown world (paper sections 4 and 5).

/// Options of this command.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the command.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("this command is not implemented yet")
}
