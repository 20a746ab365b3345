//! Navigation from Python (paper sections 4 and 5, Theorem 1): runs a scenario with the navigation
//! crate's loop (`hamnav_navigation::run_scenario`; LiDAR, occupancy map, A*, the safety method,
//! the IDA-PBC controller, the true hexarotor) and returns its summary and trajectory.

use std::path::{Path, PathBuf};

use hamnav_navigation::{MethodChoice, NoRecorder, RunOptions, ScenarioConfig, run_scenario};
use hamnav_runs::run_and_write;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{anyhow_err, array, config_value, err, json_to_py};
use crate::model::{AnyModel, PyModel};

/// A scenario from a name ("forest", "cluttered": the shipped ones), a file path, or a dict
/// of the scenario's tables (relative paths in it resolve against `base_dir`, default the
/// shipped configuration folder).
pub fn scenario(obj: &Bound<'_, PyAny>, base_dir: Option<PathBuf>) -> PyResult<ScenarioConfig> {
    if let Ok(s) = obj.extract::<String>()
        && matches!(s.as_str(), "forest" | "cluttered")
    {
        let path = crate::configs::config_dir()?.join(format!("navigate-{s}.toml"));
        return ScenarioConfig::from_file(&path).map_err(|e| anyhow_err(&e));
    }
    if obj.is_instance_of::<pyo3::types::PyDict>() {
        let value = config_value(obj, "the scenario")?;
        let t: toml::Value = serde_json::from_value(value).map_err(err)?;
        let text = toml::to_string(&t).map_err(err)?;
        let dir = match base_dir {
            Some(d) => d,
            None => crate::configs::config_dir()?,
        };
        return ScenarioConfig::from_toml_str(&text, &dir.join("<dict>.toml")).map_err(|e| anyhow_err(&e));
    }
    let path: PathBuf = obj.extract().map_err(|_| {
        pyo3::exceptions::PyTypeError::new_err(
            "`scenario` must be \"forest\", \"cluttered\", a path or a dict",
        )
    })?;
    ScenarioConfig::from_file(&path).map_err(|e| anyhow_err(&e))
}

/// The scenario as a dict (parsed TOML) to edit and pass back to `navigate`.
#[pyfunction]
pub fn scenario_config<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    let text = crate::configs::config_text(&format!("navigate-{name}.toml"))?;
    let table: toml::Table = toml::from_str(&text).map_err(err)?;
    json_to_py(py, &serde_json::to_value(table).map_err(err)?)
}

pub fn method(name: &str) -> PyResult<MethodChoice> {
    name.parse()
        .map_err(|e: hamnav_navigation::UnknownMethod| PyValueError::new_err(format!("`method`: {e}")))
}

/// The model a run's controller uses: "true" (the scenario's rigid body), a Model, or a path
/// to a training run.
pub fn controller_model(obj: &Bound<'_, PyAny>, config: &ScenarioConfig) -> PyResult<(AnyModel, String)> {
    if let Ok(m) = obj.extract::<PyModel>() {
        let label = match m.inner {
            AnyModel::Neural(_) => "learned",
            AnyModel::Rigid(_) => "true",
        };
        return Ok((m.inner, label.to_string()));
    }
    if let Ok(s) = obj.extract::<String>()
        && s == "true"
    {
        let (robot, _, _) = hamnav_navigation::load_scenario_assets(config).map_err(|e| anyhow_err(&e))?;
        return Ok((AnyModel::Rigid(robot.rigid_body().clone()), "true".into()));
    }
    let path: PathBuf = obj.extract().map_err(|_| {
        pyo3::exceptions::PyTypeError::new_err("`model` must be \"true\", a Model or a training run's folder")
    })?;
    let m = hamnav_hamiltonian::NeuralHamiltonian::load(&path).map_err(err)?;
    Ok((AnyModel::Neural(m), "learned".into()))
}

/// Runs a navigation scenario and returns `(summary, trajectory)`.
///
/// scenario: "forest", "cluttered", a scenario file or a dict (see `scenario_config`).
/// model: "true" (the scenario's rigid body), a Model, or a training run's folder.
/// method: the safety method, "governor" (the paper's reference governor), "direct" (a carrot
/// along the path, no safety layer) or "cbf-qp" (the carrot with a control-barrier QP).
/// out: a folder for the run's outputs (summary.json, and unless no_log the MCAP log and the
/// plots); None writes nothing.
/// Ctrl-C stops the run (KeyboardInterrupt).
///
/// summary: the dict of summary.json (status, time_to_goal_s, path_length_m,
/// min_clearance_m, min_delta_e, ...). trajectory: a dict of arrays, one row per control
/// step: t_s (K,), position_m (K, 3), rotation (K, 3, 3) (world_from_body), speed_m_s (K,),
/// governor_m (K, 3) (the reference in force), projected_goal_m (K, 3),
/// sensed_distance_m (K,) (dbar), delta_e_m2 (K,), energy_m2 (K,) (2 H_d / k_p),
/// true_distance_m (K,), status (list of K str).
#[pyfunction]
#[pyo3(signature = (scenario, model=None, method="governor", out=None, no_log=true, base_dir=None))]
pub fn navigate<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    model: Option<&Bound<'py, PyAny>>,
    method: &str,
    out: Option<PathBuf>,
    no_log: bool,
    base_dir: Option<PathBuf>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
    let config = self::scenario(scenario, base_dir)?;
    let (model, label) = match model {
        None => controller_model(&pyo3::types::PyString::new(py, "true").into_any(), &config)?,
        Some(m) => controller_model(m, &config)?,
    };
    let options = RunOptions {
        model_label: label,
        method: self::method(method)?,
        stop: Some(&crate::interrupt::STOP),
        checkpoint: None,
    };
    let result = crate::interrupt::run_interruptibly(py, move || match out {
        Some(dir) => run_and_write(&config, model, options, Path::new(&dir), no_log, &mut NoRecorder),
        None => run_scenario(&config, model, &options),
    })?
    .map_err(|e| anyhow_err(&e))?;
    let summary = json_to_py(py, &serde_json::to_value(&result.summary).map_err(err)?)?;
    let s = &result.samples;
    let k = s.len();
    let v3 = |f: &dyn Fn(&hamnav_navigation::ControlSample) -> [f64; 3]| -> Vec<f64> {
        s.iter().flat_map(f).collect()
    };
    let t = PyDict::new(py);
    t.set_item("t_s", array(py, s.iter().map(|x| x.t_s).collect(), &[k])?)?;
    t.set_item("position_m", array(py, v3(&|x| x.position_m.into()), &[k, 3])?)?;
    let rot: Vec<f64> =
        s.iter().flat_map(|x| (0..3).flat_map(move |i| (0..3).map(move |j| x.rotation[(i, j)]))).collect();
    t.set_item("rotation", array(py, rot, &[k, 3, 3])?)?;
    t.set_item("speed_m_s", array(py, s.iter().map(|x| x.speed_m_s).collect(), &[k])?)?;
    t.set_item("governor_m", array(py, v3(&|x| x.governor_m.into()), &[k, 3])?)?;
    t.set_item("projected_goal_m", array(py, v3(&|x| x.projected_goal_m.into()), &[k, 3])?)?;
    t.set_item("sensed_distance_m", array(py, s.iter().map(|x| x.sensed_distance_m).collect(), &[k])?)?;
    t.set_item("delta_e_m2", array(py, s.iter().map(|x| x.delta_e_m2).collect(), &[k])?)?;
    t.set_item("energy_m2", array(py, s.iter().map(|x| x.energy_m2).collect(), &[k])?)?;
    t.set_item("true_distance_m", array(py, s.iter().map(|x| x.true_distance_m).collect(), &[k])?)?;
    t.set_item("status", s.iter().map(|x| x.status.as_str()).collect::<Vec<_>>())?;
    Ok((summary, t))
}
