//! `hamnav eval` (`cargo xtask eval`): the Monte Carlo evaluation ([`crate::eval`]), a
//! robustness sweep (`--sweep KIND`), the merge of shards (`--merge`) or one world's scenario
//! (`--print-scenario`); its options. Ctrl-C keeps the flights flown and exits with 130.

use std::path::PathBuf;
use std::sync::atomic::Ordering;

use anyhow::{Context, Result};

use crate::eval::{
    EvalConfig, SweepKind, Timing, evaluate, merge, parse_shard, read_sweep_config, run_sweep, scenario_text,
};
use crate::navigate::RobotChoice;
use crate::shared::Exit;

/// Options of this command.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// `--set SECTION.KEY=VALUE` overrides of the configuration.
    #[command(flatten)]
    pub overrides: crate::overrides::SetArgs,
    /// The evaluation config [configs/eval.toml].
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Worlds per family (overrides the config's `worlds`).
    #[arg(long, value_name = "N")]
    pub worlds: Option<usize>,
    /// Method rows, comma-separated (overrides the config's `methods`), e.g.
    /// `governor-learned,governor-true,direct,cbf-qp`.
    #[arg(long, value_name = "LIST", value_delimiter = ',')]
    pub methods: Option<Vec<String>>,
    /// The output folder [runs/eval, or runs/eval-quadrotor with --robot quadrotor].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// The robot of every flight (overrides the config's `robot`): the scenarios' hexarotor,
    /// or the quadrotor with its energy-based law in the same worlds.
    #[arg(long, value_enum)]
    pub robot: Option<RobotChoice>,
    /// The learned model's training run [runs/train, or runs/train-quadrotor for the
    /// quadrotor; trained first if missing].
    #[arg(long, value_name = "PATH")]
    pub checkpoint: Option<PathBuf>,
    /// Flights in parallel [default: all cores].
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Fly only the K-th of N deterministic slices (`1/2`, `2/2`).
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Merge the outputs of shard folders into `--out` instead of flying.
    #[arg(long, value_name = "DIR", num_args = 1.., conflicts_with = "shard")]
    pub merge: Option<Vec<PathBuf>>,
    /// Write the measured timing columns.
    #[arg(long, value_enum, default_value = "on")]
    pub timing: Timing,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Run a robustness sweep instead of the evaluation: every method row at every size of one
    /// disturbance (`configs/sweep.toml`), into `--out` [runs/sweep/KIND].
    #[arg(long, value_enum, value_name = "KIND")]
    pub sweep: Option<SweepKind>,
    /// The sweep config [configs/sweep.toml].
    #[arg(long, value_name = "FILE", requires = "sweep")]
    pub sweep_config: Option<PathBuf>,
    /// Print the scenario TOML of one world (`FAMILY/INDEX`, e.g. `forest-dense/7`) instead of
    /// flying: `hamnav navigate --config FILE --method M` then replays that flight with its
    /// outputs (log, plots).
    #[arg(long, value_name = "FAMILY/INDEX")]
    pub print_scenario: Option<String>,
}

fn find_config(path: &Option<PathBuf>) -> Result<PathBuf> {
    match path {
        Some(p) => Ok(p.clone()),
        None => crate::shared::default_config("configs/eval.toml"),
    }
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    if let Some(kind) = args.sweep {
        let mut sweep = read_sweep_config(args.sweep_config.as_deref(), &args.overrides.set)?;
        if let Some(n) = args.worlds {
            sweep.worlds = n;
        }
        sweep.validate().with_context(|| format!("{}: with the command line", sweep.source.display()))?;
        let out = args.out.clone().unwrap_or_else(|| PathBuf::from("runs/sweep").join(kind.name()));
        println!("{}", run_sweep(&sweep, kind, &out, args.threads, args.quiet)?);
        return Ok(());
    }
    let config_path = find_config(&args.config)?;
    let mut config = EvalConfig::from_toml_str(&args.overrides.read(&config_path)?, &config_path)?;
    if let Some(n) = args.worlds {
        config.set_worlds(n);
    }
    if let Some(m) = &args.methods {
        config.methods = m.clone();
    }
    if let Some(r) = args.robot {
        config.robot = r;
    }
    config.validate().with_context(|| format!("{}: with the command line", config.source.display()))?;
    if let Some(which) = &args.print_scenario {
        print!("{}", scenario_text(&config, which)?);
        return Ok(());
    }
    let out = args.out.clone().unwrap_or_else(|| match config.robot {
        RobotChoice::ScenarioRobot => PathBuf::from("runs/eval"),
        r => PathBuf::from(format!("runs/eval-{}", r.name())),
    });
    if let Some(dirs) = &args.merge {
        return merge(&config, dirs, &out, args.timing);
    }
    let shard = args.shard.as_deref().map(parse_shard).transpose()?;
    let stop = crate::shared::stop_flag();
    let outcome =
        evaluate(&config, &out, shard, args.threads, args.timing, stop, !args.quiet, &args.checkpoint);
    match outcome {
        Ok(outcome) => println!("{outcome}"),
        // Ctrl-C: the rows flown so far are kept; exit as an interrupted command does.
        // (An interruption that already says how it ended, e.g. of the data generation, as it is.)
        Err(e) if stop.load(Ordering::SeqCst) && Exit::of(&e).is_none() => {
            return Err(Exit::interrupted(format!("eval: {e:#}")).into());
        }
        Err(e) => return Err(e),
    }
    Ok(())
}
