//! `train` on flight data with no true model (`[evaluation] truth_known = false`, real
//! flights imported from a PX4 log): no `J^-1`, `B` or orientation-sweep errors can be
//! computed, so `metrics.json` holds the losses and the open-loop rollout errors of the
//! held-out flights against their logged states, beside a constant-velocity baseline, and
//! says that no truth was given. The plots are the loss curve and the rollouts against the
//! logged flights.

use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use anyhow::{Context, Result};
use hamnav_hamiltonian::{
    Dataset, LossRecord, RolloutEvaluation, Trainer, evaluate_rollouts_until, flights_from_windows, rollout,
    write_atomic,
};
use serde::Serialize;

use hamnav_runs::{Figure, Panel, Series};

/// What [`RolloutMetrics::truth`] says.
pub const NO_TRUTH: &str = "none: no true model was given ([evaluation] truth_known = false); every error is \
                            against the logged held-out flights";

/// `metrics.json` of a run without a truth.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct RolloutMetrics {
    /// [`NO_TRUTH`].
    pub truth: String,
    /// Always `false`: no true model was given.
    pub truth_given: bool,
    /// Iterations completed.
    pub iterations: u64,
    /// Training loss at the final parameters (sum over windows and steps).
    pub final_train_loss: f64,
    /// Test loss at the final parameters.
    pub final_test_loss: f64,
    /// Max position error of the open-loop rollouts of the test flights against the logged
    /// positions, m.
    pub rollout_pos_err_m: f64,
    /// Max attitude error of those rollouts, degrees.
    pub rollout_att_err_deg: f64,
    /// The constant-velocity baseline's max position error over the same rollouts, m.
    pub constant_velocity_pos_err_m: f64,
    /// Its max attitude error, degrees.
    pub constant_velocity_att_err_deg: f64,
    /// Rollout length asked for, s.
    pub rollout_s: f64,
    /// Wall time of this invocation, s.
    pub wall_s: f64,
    /// Training wall time per iteration in this invocation, s.
    pub s_per_iter: f64,
    /// Learned parameters.
    pub params: usize,
    /// Windows in the training set.
    pub train_windows: usize,
    /// Windows in the test set.
    pub test_windows: usize,
    /// SHA-256 of the train and test data.
    pub dataset_hash: String,
    /// Largest tilt in the train and test data, degrees.
    pub data_max_tilt_deg: f64,
    /// The rollouts, per flight.
    pub evaluation: RolloutEvaluation,
}

/// The end of a run without a truth, once the training is done: the evaluation, the plots
/// (`loss`, the training's loss curve, and the rollouts) and `metrics.json`. `None` when `stop`
/// was set during the evaluation (the trained model is saved; nothing of this is written).
/// `timing` is when the invocation started, its training seconds and iterations.
pub(super) fn finish(
    out: &Path,
    trainer: &Trainer,
    (train, test): (&Dataset, &Dataset),
    final_rec: LossRecord,
    (started, train_s, iterations_run): (Instant, f64, u64),
    loss: Figure,
    stop: &AtomicBool,
) -> Result<Option<Box<RolloutMetrics>>> {
    let config = trainer.config();
    let e = &config.evaluation;
    let Some(evaluation) = evaluate_rollouts_until(trainer.model(), test, e.rollout_s, e.rollout, stop)
        .context("the open-loop rollouts of the test flights")?
    else {
        eprintln!("stopped during the final evaluation; the trained model is saved (--resume redoes it)");
        return Ok(None);
    };
    plots(out, trainer, test, loss)?;
    let data_max_tilt_deg = hamnav_navigation::max_or_nan(
        train
            .windows
            .iter()
            .chain(&test.windows)
            .flat_map(|w| w.q.iter())
            .map(|q| q[11].clamp(-1.0, 1.0).acos().to_degrees()),
    );
    let metrics = RolloutMetrics {
        truth: NO_TRUTH.to_string(),
        truth_given: false,
        iterations: trainer.iteration(),
        final_train_loss: final_rec.train_loss,
        final_test_loss: final_rec.test_loss.unwrap_or(f64::NAN),
        rollout_pos_err_m: evaluation.rollout_pos_err_m,
        rollout_att_err_deg: evaluation.rollout_att_err_deg,
        constant_velocity_pos_err_m: evaluation.constant_velocity_pos_err_m,
        constant_velocity_att_err_deg: evaluation.constant_velocity_att_err_deg,
        rollout_s: e.rollout_s,
        wall_s: started.elapsed().as_secs_f64(),
        s_per_iter: if iterations_run > 0 { train_s / iterations_run as f64 } else { 0.0 },
        params: trainer.model().num_params(),
        train_windows: train.len(),
        test_windows: test.len(),
        dataset_hash: trainer.dataset_hash().to_string(),
        data_max_tilt_deg,
        evaluation,
    };
    write_atomic(&out.join("metrics.json"), &serde_json::to_vec_pretty(&metrics)?)?;
    Ok(Some(Box::new(metrics)))
}

/// The loss curve and the rollouts of the first three test flights against the logged ones.
fn plots(out: &Path, trainer: &Trainer, test: &Dataset, loss: Figure) -> Result<()> {
    loss.save(&out.join("loss"))?;
    let config = trainer.config();
    let mut panels = Vec::new();
    for f in flights_from_windows(test)?.iter().take(3) {
        let pre = f.prefix(config.evaluation.rollout_s);
        let learned =
            rollout(trainer.model(), &pre.states[0], &pre.t_s, &pre.controls, config.evaluation.rollout)?;
        let t0 = pre.t_s[0];
        let (mut pos, mut att) = (Vec::new(), Vec::new());
        for (k, axis) in ["x", "y", "z"].iter().enumerate() {
            let p = |s: &[hamnav_hamiltonian::VelocityState]| -> Vec<(f64, f64)> {
                pre.t_s.iter().zip(s).map(|(t, x)| (t - t0, x.q[k])).collect()
            };
            let r = |s: &[hamnav_hamiltonian::VelocityState]| -> Vec<(f64, f64)> {
                pre.t_s
                    .iter()
                    .zip(s)
                    .map(|(t, x)| {
                        let m = hamnav_lie::project_to_so3(&x.rotation()).unwrap_or_else(|| x.rotation());
                        (t - t0, hamnav_lie::so3_log(&m)[k].to_degrees())
                    })
                    .collect()
            };
            pos.push(Series::line(format!("{axis} learned"), k, p(&learned)));
            pos.push(Series::dashed(format!("{axis} logged"), k, p(&pre.states)));
            att.push(Series::line(format!("{axis} learned"), k, r(&learned)));
            att.push(Series::dashed(format!("{axis} logged"), k, r(&pre.states)));
        }
        panels.push(Panel {
            title: format!("Flight {}: position (ENU), open loop vs logged", pre.flight),
            x_label: "t (s)".into(),
            y_label: "m".into(),
            series: pos,
            ..Default::default()
        });
        panels.push(Panel {
            title: format!("Flight {}: rotation vector log(R), open loop vs logged", pre.flight),
            x_label: "t (s)".into(),
            y_label: "deg".into(),
            series: att,
            ..Default::default()
        });
    }
    if !panels.is_empty() {
        Figure::new(panels, 2).save(&out.join("rollouts"))?;
    }
    Ok(())
}
