//! The flights of the evaluation: every (family, world, method row) of a config in a fixed
//! order, the models they share, and one flight flown into its `eval.csv` row.

use anyhow::{Context, Result};
use hamnav_hamiltonian::NeuralHamiltonian;

use super::config::{EvalConfig, MethodRow, world_scenario};
use super::table::{Row, Timing};
use crate::navigate::{
    ModelChoice, NavigationResult, RunOptions, ScenarioConfig, load_scenario_assets, run_scenario,
};

/// One flight to fly.
#[derive(Clone, Debug)]
pub struct Flight {
    /// Index of the family in the config.
    pub family: usize,
    /// World index within the family.
    pub world: usize,
    /// The method row.
    pub row: MethodRow,
}

/// Every flight of a config in the canonical order (family, world, method).
pub fn flights(config: &EvalConfig) -> Result<Vec<Flight>> {
    let rows = config.method_rows()?;
    let mut out = Vec::new();
    for (family, f) in config.families.iter().enumerate() {
        for world in 0..config.worlds_of(f) {
            for row in &rows {
                out.push(Flight { family, world, row: *row });
            }
        }
    }
    Ok(out)
}

/// The models the flights need, loaded once and shared by every thread.
pub struct Models {
    /// The learned model, when a flight needs it.
    pub learned: Option<NeuralHamiltonian>,
}

/// The seed of world `world` of every family.
pub fn seed_of(config: &EvalConfig, world: usize) -> u64 {
    config.seed.wrapping_add(world as u64)
}

/// Flies one flight and returns its row.
pub fn fly(config: &EvalConfig, flight: &Flight, models: &Models, timing: Timing) -> Result<Row> {
    let family = &config.families[flight.family];
    let scenario = world_scenario(config, family, flight.world)?;
    let result = fly_scenario(&scenario, flight.row, models)?;
    Ok(Row::from_summary(
        &family.name,
        seed_of(config, flight.world),
        flight.row.method.name(),
        flight.row.model.name(),
        &result.summary,
        timing,
    ))
}

/// Flies a scenario with the model and method of `row` (no stop flag, no recorder).
pub fn fly_scenario(scenario: &ScenarioConfig, row: MethodRow, models: &Models) -> Result<NavigationResult> {
    // No stop flag: a flight is short, and an interrupted flight must not become a row.
    let options =
        RunOptions { model_label: row.model.name().to_string(), method: row.method, ..Default::default() };
    match row.model {
        ModelChoice::True => {
            let (robot, _, _) = load_scenario_assets(scenario)?;
            run_scenario(scenario, robot.rigid_body().clone(), &options)
        }
        ModelChoice::Learned => {
            let model = models.learned.as_ref().context("the learned model was not loaded")?;
            run_scenario(scenario, model, &options)
        }
    }
}
