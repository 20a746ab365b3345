//! `hamnav evaluate-model`: a training run scored on any datasets ([`crate::model_eval`]); its
//! options and what it prints and writes.

use std::path::PathBuf;

use anyhow::{Result, bail};
use hamnav_hamiltonian::{Dataset, write_atomic};

use crate::model_eval::{read_dataset, score_run};
use crate::shared::Exit;

/// Options of this command.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The training run folder (its checkpoint and configuration).
    #[arg(long, value_name = "DIR", default_value = "runs/train")]
    pub run: PathBuf,
    /// A dataset to score the model on (repeatable).
    #[arg(long, value_name = "FILE", required = true)]
    pub data: Vec<PathBuf>,
    /// Where the scores go (JSON) [default: print only].
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Threads of the loss evaluation [default: the run's `training.threads`].
    #[arg(long)]
    pub threads: Option<usize>,
}
/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    if args.threads == Some(0) || args.threads.is_some_and(|t| t > 1024) {
        bail!("--threads {}: must be in 1..=1024", args.threads.unwrap_or(0));
    }
    if let Some(out) = &args.out
        && out.is_dir()
    {
        bail!("--out {}: is a folder; give a file name", out.display());
    }
    let datasets: Vec<(String, Dataset)> =
        args.data.iter().map(|p| Ok((p.display().to_string(), read_dataset(p)?))).collect::<Result<_>>()?;
    let Some(scores) = score_run(&args.run, &datasets, args.threads, crate::shared::stop_flag())? else {
        return Err(Exit::interrupted("evaluate-model: interrupted (Ctrl-C); nothing written").into());
    };
    println!(
        "{} at iteration {}{}:",
        scores.run,
        scores.iteration,
        if scores.finished { "" } else { " (unfinished run)" }
    );
    let pct = |x: Option<f64>| x.map_or("n/a".to_string(), |b| format!("{:.3}%", 100.0 * b));
    for d in &scores.datasets {
        println!(
            "  {}: {} windows, {} flights: loss {:.4e} per window, J^-1 error {:.3}%, B error {} \
             (control-weighted {}), {:.1}-s rollouts: position {:.3} mm, attitude {:.4} deg (max)",
            d.dataset,
            d.windows,
            d.flights,
            d.loss_per_window,
            100.0 * d.j_inv_rel_err,
            pct(d.b_rel_err),
            pct(d.b_rel_err_control_weighted),
            d.rollout_s,
            1e3 * d.rollout_pos_err_m,
            d.rollout_att_err_deg
        );
    }
    if let Some(out) = &args.out {
        write_atomic(out, &serde_json::to_vec_pretty(&scores)?)?;
        println!("wrote {}", out.display());
    }
    Ok(())
}
