//! The IDA-PBC energy-shaping controller of paper section 4.1 (eq. stab_ctrl_law) on a learned or
//! true model: the input `u`, the desired wrench, the desired Hamiltonian `H_d` (eq.
//! desired_hamiltonian) and the dynamic safety margin `Delta E = dbar^2 - 2 H_d / k_p` (eq. pbf).

use hamnav_control::{ControlConfig, Controller, ControllerOutput, Reference};
use hamnav_hamiltonian::{HamiltonianModel, VelocityState};
use nalgebra::Matrix3;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{array, batch_q, batch6, config_value, err, mat3, vec3};
use crate::model::{AnyModel, PyModel};

/// The controller's configuration from a TOML string or dict like `control.toml` (None: the
/// paper's gains).
pub fn control_config(gains: Option<&Bound<'_, PyAny>>) -> PyResult<ControlConfig> {
    let Some(g) = gains else { return Ok(ControlConfig::paper_hexarotor()) };
    let value = config_value(g, "the controller configuration")?;
    let t: toml::Value = serde_json::from_value(value).map_err(err)?;
    let text = toml::to_string(&t).map_err(err)?;
    ControlConfig::from_toml_str(&text, "<gains>").map_err(err)
}

/// The output as a dict of floats and arrays.
pub fn output_dict<'py>(py: Python<'py>, o: &ControllerOutput) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("u", array(py, o.u().to_vec(), &[o.u().len()])?)?;
    d.set_item("wrench", array(py, o.command.desired_wrench.as_slice().to_vec(), &[6])?)?;
    d.set_item("desired_hamiltonian_j", o.desired_hamiltonian_j)?;
    d.set_item("delta_e_m2", o.margin.safety_margin_m2)?;
    d.set_item("energy_radius_m", o.margin.energy_radius_m)?;
    d.set_item("obstacle_distance_m", o.margin.obstacle_distance_m)?;
    d.set_item("desired_hamiltonian_rate_w", o.desired_hamiltonian_rate_w)?;
    d.set_item("matching_residual", o.command.matching_residual)?;
    d.set_item("position_error_m", array(py, o.position_error_m.as_slice().to_vec(), &[3])?)?;
    d.set_item("attitude_error_rad", o.attitude_error_rad)?;
    d.set_item("input_condition_number", o.command.input_condition_number)?;
    Ok(d)
}

/// The IDA-PBC regulation controller on a model (learned or true).
///
/// gains: a TOML string or dict with the tables of `control.toml` ([gains], [input_matrix]);
/// default: the paper's gains (k_p = 0.25 N/m, K_R = 125 J, k_v = 0.125 N s/m, K_w = 10 J).
#[pyclass(module = "hamnav._core", name = "Controller")]
pub struct PyController {
    inner: Controller<AnyModel>,
}

#[pymethods]
impl PyController {
    #[new]
    #[pyo3(signature = (model, gains=None))]
    fn new(model: &PyModel, gains: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        Ok(Self { inner: Controller::new(model.inner.clone(), control_config(gains)?).map_err(err)? })
    }

    /// The position stiffness k_p, N/m.
    #[getter]
    fn k_p(&self) -> f64 {
        self.inner.gains().k_p()
    }

    /// The control at a state (q (12,), zeta (6,)) regulating to the reference pose
    /// (reference_position_m (3,), reference_rotation (3, 3), default identity), with the
    /// obstacle distance dbar(p*, O) in m of the reference (default inf: no obstacles).
    ///
    /// Returns a dict: u (m,) the input, wrench (6,) the desired body wrench [N, N m] that
    /// B u matches, desired_hamiltonian_j (H_d, J), delta_e_m2 (Delta E = dbar^2 - 2 H_d / k_p,
    /// m^2), energy_radius_m (sqrt(2 H_d / k_p)), position_error_m (3,), attitude_error_rad,
    /// matching_residual, desired_hamiltonian_rate_w, input_condition_number,
    /// obstacle_distance_m.
    #[pyo3(signature = (q, zeta, reference_position_m, reference_rotation=None, obstacle_distance_m=f64::INFINITY))]
    fn compute<'py>(
        &mut self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        zeta: &Bound<'py, PyAny>,
        reference_position_m: &Bound<'py, PyAny>,
        reference_rotation: Option<&Bound<'py, PyAny>>,
        obstacle_distance_m: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (qs, s1) = batch_q(q, "q")?;
        let (zs, s2) = batch6(zeta, "zeta", "(6,): zeta = [v (m/s), w (rad/s)]")?;
        if !(s1 && s2) {
            return Err(PyValueError::new_err(
                "`q` and `zeta` must be single states, shapes (12,) and (6,); use compute_batch for batches",
            ));
        }
        let reference = reference(reference_position_m, reference_rotation)?;
        let x = VelocityState { q: qs[0], zeta: zs[0] };
        let o = self.inner.compute(&x, &reference, obstacle_distance_m).map_err(err)?;
        output_dict(py, &o)
    }

    /// compute for a batch: q (B, 12), zeta (B, 6), one reference, obstacle distances (B,) or
    /// one. Returns a dict of arrays: u (B, m), wrench (B, 6), desired_hamiltonian_j (B,),
    /// delta_e_m2 (B,).
    #[pyo3(signature = (q, zeta, reference_position_m, reference_rotation=None, obstacle_distance_m=None))]
    fn compute_batch<'py>(
        &mut self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        zeta: &Bound<'py, PyAny>,
        reference_position_m: &Bound<'py, PyAny>,
        reference_rotation: Option<&Bound<'py, PyAny>>,
        obstacle_distance_m: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (qs, _) = batch_q(q, "q")?;
        let (zs, _) = batch6(zeta, "zeta", "(B, 6) like q")?;
        if qs.len() != zs.len() {
            return Err(PyValueError::new_err(format!("`zeta` has {} states, `q` {}", zs.len(), qs.len())));
        }
        let b = qs.len();
        let d: Vec<f64> = match obstacle_distance_m {
            None => vec![f64::INFINITY; b],
            Some(obj) => {
                let arr = crate::convert::as_f64(obj)?;
                let v = arr.as_slice()?.to_vec();
                match v.len() {
                    1 => vec![v[0]; b],
                    n if n == b => v,
                    n => {
                        return Err(PyValueError::new_err(format!(
                            "`obstacle_distance_m` has {n} entries, expected 1 or {b}"
                        )));
                    }
                }
            }
        };
        let reference = reference(reference_position_m, reference_rotation)?;
        let m = self.inner.model().input_dim();
        let (mut u, mut w, mut h, mut de) = (
            Vec::with_capacity(b * m),
            Vec::with_capacity(b * 6),
            Vec::with_capacity(b),
            Vec::with_capacity(b),
        );
        for i in 0..b {
            let x = VelocityState { q: qs[i], zeta: zs[i] };
            let o = self.inner.compute(&x, &reference, d[i]).map_err(|e| err(format!("state {i}: {e}")))?;
            u.extend_from_slice(o.u());
            w.extend_from_slice(o.command.desired_wrench.as_slice());
            h.push(o.desired_hamiltonian_j);
            de.push(o.margin.safety_margin_m2);
        }
        let out = PyDict::new(py);
        out.set_item("u", array(py, u, &[b, m])?)?;
        out.set_item("wrench", array(py, w, &[b, 6])?)?;
        out.set_item("desired_hamiltonian_j", array(py, h, &[b])?)?;
        out.set_item("delta_e_m2", array(py, de, &[b])?)?;
        Ok(out)
    }
}

/// A reference pose from a position and an optional rotation (identity by default).
pub fn reference(position: &Bound<'_, PyAny>, rotation: Option<&Bound<'_, PyAny>>) -> PyResult<Reference> {
    let p = vec3(position, "reference_position_m")?;
    let r = match rotation {
        Some(r) => mat3(r, "reference_rotation")?,
        None => Matrix3::identity(),
    };
    Reference::new(p, r).map_err(err)
}
