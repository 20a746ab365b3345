//! `hamnav generate-data`: simulated flights written as the train/test MCAP datasets
//! ([`crate::generate`], paper section 3.2); its options.

use std::path::PathBuf;

use anyhow::Result;

/// Options of this command.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// `--set SECTION.KEY=VALUE` overrides of the configuration.
    #[command(flatten)]
    pub overrides: crate::overrides::SetArgs,
    /// The configuration (TOML) [default: configs/generate-data.toml, looked up in the
    /// working directory and its parents].
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The built-in configuration of a robot: `hexarotor` (configs/generate-data.toml, the
    /// default: PID flights, body-wrench inputs) or `quadrotor`
    /// (configs/generate-data-quadrotor.toml: geometric-controller flights, rotor-thrust inputs).
    #[arg(long, value_name = "NAME", conflicts_with = "config")]
    pub robot: Option<String>,
    /// The folder the datasets are written to.
    #[arg(long, value_name = "DIR", default_value = "datasets")]
    pub out: PathBuf,
    /// Overrides the configuration's seed.
    #[arg(long)]
    pub seed: Option<u64>,
}

/// Runs the command. Ctrl-C (see [`crate::shared::stop_flag`]) stops it before the next flight
/// with status 130 and nothing written.
pub fn run(args: Args) -> Result<()> {
    let config = crate::generate::config_path(args.config.as_deref(), args.robot.as_deref())?;
    crate::generate::generate_datasets(
        &config,
        &args.overrides.set,
        args.seed,
        &args.out,
        crate::shared::stop_flag(),
    )
}
