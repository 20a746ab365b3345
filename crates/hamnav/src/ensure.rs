//! The datasets and the default model a command needs, made when missing: the one place where
//! `navigate`, `eval` (and its data sweep) and `report` run the data generation of
//! `generate-data` ([`crate::generate::generate_datasets`]) and the training of `train`
//! ([`crate::train::run_training`]), with plain values, never through another command's
//! command line. Ctrl-C ([`crate::shared::stop_flag`]) stops either as it stops the command.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use hamnav_hamiltonian::CHECKPOINT_JSON;

use crate::navigate::RobotChoice;
use crate::shared::stop_flag;
use crate::train::{RunOutcome, TrainRun, is_finished_run, run_training};

/// The robot's default training dataset, as `generate-data [--robot quadrotor]` writes it (the
/// test dataset is its `-test` twin).
pub fn default_dataset_path(robot: RobotChoice) -> PathBuf {
    match robot {
        RobotChoice::ScenarioRobot => PathBuf::from(crate::train::DEFAULT_DATA),
        RobotChoice::Quadrotor => PathBuf::from("datasets/quadrotor-train.mcap"),
    }
}

/// Generates the datasets of `config` (or, when `None`, of `robot`'s default configuration,
/// see [`crate::generate::config_path`]), with `seed` when given, into `out`, unless every file
/// of `files` exists; `note` is printed on stderr first. Returns whether it generated.
pub fn datasets(
    files: &[&Path],
    (config, robot): (Option<&Path>, Option<&str>),
    seed: Option<u64>,
    out: &Path,
    note: impl FnOnce() -> String,
) -> Result<bool> {
    if files.iter().all(|f| f.exists()) {
        return Ok(false);
    }
    eprintln!("{}", note());
    let config = crate::generate::config_path(config, robot)?;
    crate::generate::generate_datasets(&config, &[], seed, out, stop_flag())?;
    Ok(true)
}

/// `robot`'s default training dataset ([`default_dataset_path`]), generated first into its
/// folder when it is missing (`note`, given the dataset's path, says why on stderr).
pub fn default_dataset(robot: RobotChoice, note: impl FnOnce(&Path) -> String) -> Result<PathBuf> {
    let data = default_dataset_path(robot);
    let out = data.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("datasets"));
    datasets(&[&data], (None, Some(robot.name())), None, &out, || note(&data))
        .context("generating the default dataset")?;
    Ok(data)
}

/// Trains `robot`'s default model into `checkpoint` unless it holds a finished run (resuming a
/// stopped one): for the hexarotor on `datasets/hexarotor-train.mcap` with
/// `configs/train.toml`, for the quadrotor on `datasets/quadrotor-train.mcap` with
/// `configs/train-quadrotor.toml`, generating the dataset first when it is missing.
pub fn default_model(robot: RobotChoice, checkpoint: &Path, quiet: bool) -> Result<()> {
    if is_finished_run(checkpoint) {
        return Ok(());
    }
    let config = match robot {
        RobotChoice::ScenarioRobot => None,
        RobotChoice::Quadrotor => Some(crate::shared::default_config("configs/train-quadrotor.toml")?),
    };
    let data = default_dataset(robot, |data| {
        format!(
            "navigate: no trained model in {} and no dataset {}: generating the data first",
            checkpoint.display(),
            data.display()
        )
    })?;
    eprintln!(
        "navigate: no trained model in {}: training the default model ({})",
        checkpoint.display(),
        config.as_deref().map_or("configs/train.toml".to_string(), |p| p.display().to_string())
    );
    let run = TrainRun {
        config,
        data,
        out: checkpoint.to_path_buf(),
        resume: checkpoint.join(CHECKPOINT_JSON).exists(),
        quiet,
        ..TrainRun::default()
    };
    // Ctrl-C (once the binary installed its handler) stops the training with a checkpoint;
    // the next run resumes it.
    match run_training(&run, stop_flag())? {
        RunOutcome::Finished(m) => {
            eprintln!(
                "navigate: trained {} iterations in {:.1} s into {}",
                m.iterations,
                m.wall_s,
                checkpoint.display()
            );
            Ok(())
        }
        other => bail!("training the default model did not finish: {other:?}"),
    }
}
