//! The one input-dimension check every command runs first (issue 14): a model drives, is
//! trained on or is scored against something only when both have the same number of inputs
//! (columns of `B` in eq. Ham_sys_pf_nlin). The navigation loop checks its model against the
//! robot before anything is set up; the app's commands (`train`, `experiment learned-control`,
//! `navigate`, `eval`, `evaluate-model`) call [`check_inputs`] with their datasets and truths
//! too, so a 4-input (quadrotor) model given to the 6-input hexarotor is refused up front with
//! one message naming both numbers and both files.

use std::path::Path;

use anyhow::{Result, bail};
use hamnav_sim::Multirotor;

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

    /// A robot (plant) read from `file`.
    pub fn robot(robot: &Multirotor, file: impl AsRef<Path>) -> Self {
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
