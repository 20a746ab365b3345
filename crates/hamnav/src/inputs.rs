//! The one input-dimension check every command runs first (issue 14): a model drives, is
//! trained on or is scored against something only when both have the same number of inputs
//! (columns of `B` in eq. Ham_sys_pf_nlin). `train`, `experiment learned-control`,
//! `navigate`, `eval` and `evaluate-model` call [`check_inputs`] before any work, so a
//! 4-input (quadrotor) model given to the 6-input hexarotor is refused up front with one
//! message naming both numbers and both files.
//!
//! It also builds the evaluation's truth from a robot ([`resolve_truth`]): the URDF's mass,
//! inertia and the input matrix of its rotor layout replace the explicit fields of
//! `[evaluation.truth]` (kept in the checkpoint's config, so a run evaluates the same way
//! from any folder).

use std::path::Path;

use anyhow::{Context, Result, bail};
use hamnav_hamiltonian::{Dataset, TrainConfig, TruthConfig};
use hamnav_sim::Hexarotor;

/// One side of an input-dimension check: what it is (with its file) and its input count.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InputSide {
    /// E.g. "the model in runs/train" or "the robot configs/hexarotor.urdf".
    pub what: String,
    /// Its number of inputs.
    pub inputs: usize,
    /// What its inputs are (e.g. "the body wrench, B = I"), for the message.
    pub meaning: String,
}

impl InputSide {
    /// A model (learned or from a configuration) read from `source`.
    pub fn model(inputs: usize, source: impl AsRef<Path>) -> Self {
        Self {
            what: format!("the model {}", source.as_ref().display()),
            inputs,
            meaning: "columns of its B".into(),
        }
    }

    /// The model a training configuration read from `source` describes (`model.inputs`).
    pub fn model_config(inputs: usize, source: impl AsRef<Path>) -> Self {
        Self {
            what: format!("the model of {}", source.as_ref().display()),
            inputs,
            meaning: "its `model.inputs`".into(),
        }
    }

    /// A robot (plant) read from `file`.
    pub fn robot(robot: &Hexarotor, file: impl AsRef<Path>) -> Self {
        let meaning = if robot.is_fully_actuated() {
            "the body wrench, B = I: a fully-actuated robot".to_string()
        } else {
            format!(
                "one thrust per rotor: {} rotors, B = its 6 x {} rotor map",
                robot.rotors().len(),
                robot.input_dim()
            )
        };
        Self { what: format!("the robot {}", file.as_ref().display()), inputs: robot.input_dim(), meaning }
    }

    /// A dataset read from `file` (its controls' length).
    pub fn dataset(data: &Dataset, file: impl AsRef<Path>) -> Self {
        Self {
            what: format!("the dataset {}", file.as_ref().display()),
            inputs: data.input_dim(),
            meaning: "entries of its controls u".into(),
        }
    }

    /// The evaluation's truth of a training configuration read from `source`.
    pub fn truth(truth: &TruthConfig, source: impl AsRef<Path>) -> Self {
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

/// Refuses the pairing unless every side has the inputs of the first (empty datasets, with no
/// controls, are skipped). The message names both numbers and both sources.
pub fn check_inputs(sides: &[InputSide]) -> Result<()> {
    let Some(first) = sides.first() else { return Ok(()) };
    for other in &sides[1..] {
        if other.inputs == 0 {
            continue;
        }
        if other.inputs != first.inputs {
            bail!(
                "input dimension mismatch: {} has {} inputs ({}) but {} has {} ({}); a model drives, trains on and \
                 is scored against only the same number of inputs: use the robot, data and model of one platform \
                 (e.g. configs/quadrotor.urdf with a model trained on quadrotor data)",
                first.what,
                first.inputs,
                first.meaning,
                other.what,
                other.inputs,
                other.meaning
            );
        }
    }
    Ok(())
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
    let body = Hexarotor::from_urdf_file(&path).with_context(|| {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mismatch_names_both_numbers_and_both_sources() {
        let sides = [
            InputSide { what: "the model m.json".into(), inputs: 4, meaning: "columns of its B".into() },
            InputSide { what: "the dataset d.mcap".into(), inputs: 0, meaning: "empty".into() },
            InputSide { what: "the robot hex.urdf".into(), inputs: 6, meaning: "the body wrench".into() },
        ];
        let e = check_inputs(&sides).unwrap_err().to_string();
        assert!(e.contains("m.json has 4 inputs") && e.contains("hex.urdf has 6"), "{e}");
        assert!(check_inputs(&sides[..2]).is_ok());
        assert!(check_inputs(&[]).is_ok());
    }
}
