//! The input-dimension sides of training (issue 14): a training configuration's model, a
//! dataset and the evaluation's truth, checked with [`check_inputs`] like the navigation
//! loop's model and robot. It also builds the evaluation's truth from a robot
//! ([`resolve_truth`]): the URDF's mass, inertia and the input matrix of its rotor layout
//! replace the explicit fields of `[evaluation.truth]` (kept in the checkpoint's config, so a
//! run evaluates the same way from any folder).

use std::path::Path;

use anyhow::{Context, Result};
use hamnav_hamiltonian::{Dataset, TrainConfig, TruthConfig};
pub use hamnav_navigation::{InputSide, check_inputs};
use hamnav_sim::Multirotor;

/// The sides of a training run, as [`InputSide`] constructors (`InputSide::dataset(..)` with
/// this trait in scope).
pub trait TrainingSides {
    /// The model a training configuration read from `source` describes (`model.inputs`).
    fn model_config(inputs: usize, source: impl AsRef<Path>) -> Self;

    /// A dataset read from `file` (its controls' length).
    fn dataset(data: &Dataset, file: impl AsRef<Path>) -> Self;

    /// The evaluation's truth of a training configuration read from `source`.
    fn truth(truth: &TruthConfig, source: impl AsRef<Path>) -> Self;
}

impl TrainingSides for InputSide {
    /// The model a training configuration read from `source` describes (`model.inputs`).
    fn model_config(inputs: usize, source: impl AsRef<Path>) -> Self {
        Self {
            what: format!("the model of {}", source.as_ref().display()),
            inputs,
            meaning: "its `model.inputs`".into(),
        }
    }

    /// A dataset read from `file` (its controls' length).
    fn dataset(data: &Dataset, file: impl AsRef<Path>) -> Self {
        Self {
            what: format!("the dataset {}", file.as_ref().display()),
            inputs: data.input_dim(),
            meaning: "entries of its controls u".into(),
        }
    }

    /// The evaluation's truth of a training configuration read from `source`.
    fn truth(truth: &TruthConfig, source: impl AsRef<Path>) -> Self {
        let meaning = match (&truth.robot, &truth.input_matrix) {
            (Some(r), _) => format!("the input matrix of the robot {}", r.display()),
            (None, Some(_)) => "columns of [evaluation.truth] input_matrix".into(),
            (None, None) => "[evaluation.truth] sets no input_matrix or robot, so B = I".into(),
        };
        Self {
            what: format!("the evaluation's truth in {}", source.as_ref().display()),
            inputs: truth.input_dim(),
            meaning,
        }
    }
}

/// When `[evaluation.truth] robot` is set, reads that URDF (relative to `config_file`'s folder
/// when not found as given) and sets the truth's mass, inertia and input matrix from it.
pub fn resolve_truth(config: &mut TrainConfig, config_file: &Path) -> Result<()> {
    let Some(robot) = config.evaluation.truth.robot.clone() else { return Ok(()) };
    let path = if robot.is_absolute() || robot.exists() {
        robot.clone()
    } else {
        config_file.parent().unwrap_or(Path::new(".")).join(&robot)
    };
    let body = Multirotor::from_urdf_file(&path).with_context(|| {
        format!("{}: [evaluation.truth] robot = {:?}", config_file.display(), robot.display().to_string())
    })?;
    let truth = &mut config.evaluation.truth;
    truth.mass_kg = body.mass_kg();
    let j = body.inertia_kg_m2();
    truth.inertia_kg_m2 = [
        [j[(0, 0)], j[(0, 1)], j[(0, 2)]],
        [j[(1, 0)], j[(1, 1)], j[(1, 2)]],
        [j[(2, 0)], j[(2, 1)], j[(2, 2)]],
    ];
    if body.is_fully_actuated() {
        truth.input_matrix = None;
    } else {
        truth.set_input_matrix(&body.input_matrix());
    }
    Ok(())
}
