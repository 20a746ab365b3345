//! `hamnav train`: training the SE(3) Hamiltonian neural ODE of paper section 3 on a dataset
//! ([`crate::train`]); its options and the lines it prints.

use std::path::PathBuf;

use anyhow::{Result, bail};

use crate::shared::Exit;
use crate::train::{DEFAULT_DATA, RunOutcome, TrainRun, run_training};

/// Options of this command.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// `--set SECTION.KEY=VALUE` overrides of the configuration.
    #[command(flatten)]
    pub overrides: crate::overrides::SetArgs,
    /// The configuration (TOML) [default: configs/train.toml, looked up in the working
    /// directory and its parents; with --resume, the checkpoint's own].
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The training dataset; the test dataset is the same path with `-train` replaced by
    /// `-test` (or --test-data).
    #[arg(long, value_name = "FILE", default_value = DEFAULT_DATA)]
    pub data: PathBuf,
    /// The test dataset [default: --data with `-train` replaced by `-test`].
    #[arg(long, value_name = "FILE")]
    pub test_data: Option<PathBuf>,
    /// The run folder.
    #[arg(long, value_name = "DIR", default_value = "runs/train")]
    pub out: PathBuf,
    /// Continue the run in --out from its checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Stop (with a checkpoint, as Ctrl-C does) after this many iterations of this
    /// invocation.
    #[arg(long, value_name = "N")]
    pub stop_after: Option<u64>,
    /// No progress bar (also when stderr is not a terminal).
    #[arg(long)]
    pub quiet: bool,
}

impl Args {
    /// The training run these options ask for.
    fn into_run(self) -> TrainRun {
        TrainRun {
            overrides: self.overrides.set,
            config: self.config,
            data: self.data,
            test_data: self.test_data,
            out: self.out,
            resume: self.resume,
            stop_after: self.stop_after,
            quiet: self.quiet,
        }
    }
}

/// Runs the command; Ctrl-C (see [`crate::shared::stop_flag`]) finishes the current iteration,
/// saves a checkpoint and exits with status 130 ([`Exit`], with nothing more to say).
pub fn run(args: Args) -> Result<()> {
    let out = args.out.clone();
    match run_training(&args.into_run(), crate::shared::stop_flag())? {
        RunOutcome::Finished(m) => {
            let pct = |x: Option<f64>| x.map_or("n/a".to_string(), |b| format!("{:.2}%", 100.0 * b));
            println!(
                "trained {} iterations ({} params) in {:.1} s ({:.4} s/iteration)\n\
                 final loss: train {:.4e}, test {:.4e}\n\
                 scaled J^-1 error {:.3}%, B error {} (control-weighted {}), gamma {:.4e}\n\
                 {:.1}-s open-loop rollouts of the {} test flights (held-out tails of the training flights): position {:.2} mm, attitude {:.3} deg (max)\n\
                 away from the data (tilts up to {:.0} deg, every heading): over random orientations tilted <= 90 deg, \
                 J^-1 error {:.2}% and B error {} at most, cond(B) <= {:.3}; over all of SO(3), \
                 J^-1 error {:.2}% (p99) / {:.2}% (max), B error {} (p99) / {} (max), cond(B) {:.3} (p99) / {:.3} (max)\n\
                 results in {}",
                m.iterations,
                m.params,
                m.wall_s,
                m.s_per_iter,
                m.final_train_loss,
                m.final_test_loss,
                100.0 * m.errors.j_inv_rel_err,
                m.errors.b_rel_err.map_or("n/a".to_string(), |b| format!("{:.3}%", 100.0 * b)),
                m.evaluation
                    .errors
                    .b_rel_err_control_weighted
                    .map_or("n/a".to_string(), |b| format!("{:.3}%", 100.0 * b)),
                m.gamma_angular,
                m.rollout_s,
                m.evaluation.flights.len(),
                1e3 * m.errors.rollout_pos_err_m,
                m.errors.rollout_att_err_deg,
                m.data_max_tilt_deg,
                100.0 * m.tilt90_j_inv_rel_err_max,
                pct(m.tilt90_b_rel_err_max),
                m.tilt90_b_cond_max,
                100.0 * m.so3_j_inv_rel_err_p99,
                100.0 * m.so3_j_inv_rel_err_max,
                pct(m.so3_b_rel_err_p99),
                pct(m.so3_b_rel_err_max),
                m.so3_b_cond_p99,
                m.so3_b_cond_max,
                out.display()
            );
            Ok(())
        }
        RunOutcome::FinishedWithoutTruth(m) => {
            println!(
                "trained {} iterations ({} params) in {:.1} s ({:.4} s/iteration), no truth given\n\
                 final loss: train {:.4e}, test {:.4e}\n\
                 {:.1}-s open-loop rollouts of the {} test flights against the logged ones: position {:.3} m, \
                 attitude {:.2} deg (max); constant-velocity baseline {:.3} m, {:.2} deg\n\
                 results in {}",
                m.iterations,
                m.params,
                m.wall_s,
                m.s_per_iter,
                m.final_train_loss,
                m.final_test_loss,
                m.rollout_s,
                m.evaluation.flights.len(),
                m.rollout_pos_err_m,
                m.rollout_att_err_deg,
                m.constant_velocity_pos_err_m,
                m.constant_velocity_att_err_deg,
                out.display()
            );
            Ok(())
        }
        RunOutcome::Stopped { .. } => Err(Exit::interrupted("").into()),
        RunOutcome::NonFinite { iteration, .. } => {
            bail!("training diverged at iteration {iteration} (non-finite loss or gradient)")
        }
    }
}
