//! Hamiltonian models for Python (paper section 3.1, eqs. hamiltonian_def, Ham_sys_pf_nlin and
//! hamiltonian_zetadot): the learned neural model of a checkpoint or the true rigid body, with
//! batched `M^-1(q)`, `B(q)`, `U(q)`, the dynamics `(q', zeta')` and rollouts under
//! piecewise-constant controls.

use std::path::PathBuf;

use hamnav_hamiltonian::{
    Dynamics, HamiltonianModel, ModelTerms, NeuralHamiltonian, RigidBody, RolloutMethod, VelocityState,
    rollout,
};
use hamnav_lie::Vector12;
use nalgebra::{Matrix3, Matrix6, Vector6};
use numpy::{PyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{ArrPair, array, as_f64, batch_q, batch_rows, batch6, err, mat3, shape_str};

/// The learned model or the true rigid body, behind one type. Not boxed: the controller and
/// the batched calls hold it by value and evaluate it in their inner loops.
#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum AnyModel {
    /// A learned SE(3) Hamiltonian model.
    Neural(NeuralHamiltonian),
    /// The true rigid body.
    Rigid(RigidBody),
}

impl HamiltonianModel for AnyModel {
    fn input_dim(&self) -> usize {
        match self {
            Self::Neural(m) => m.input_dim(),
            Self::Rigid(m) => m.input_dim(),
        }
    }
    fn evaluate(&self, q: &Vector12, out: &mut ModelTerms) {
        match self {
            Self::Neural(m) => m.evaluate(q, out),
            Self::Rigid(m) => m.evaluate(q, out),
        }
    }
    fn kinetic_gradient(&self, q: &Vector12, p: &Vector6<f64>) -> Vector12 {
        match self {
            Self::Neural(m) => m.kinetic_gradient(q, p),
            Self::Rigid(m) => m.kinetic_gradient(q, p),
        }
    }
    fn m_inv_rate(&self, q: &Vector12, q_dot: &Vector12) -> Matrix6<f64> {
        match self {
            Self::Neural(m) => m.m_inv_rate(q, q_dot),
            Self::Rigid(m) => m.m_inv_rate(q, q_dot),
        }
    }
    fn evaluate_batch(&self, q: &[Vector12], out: &mut [ModelTerms]) {
        match self {
            Self::Neural(m) => m.evaluate_batch(q, out),
            Self::Rigid(m) => m.evaluate_batch(q, out),
        }
    }
    fn kinetic_gradient_batch(&self, q: &[Vector12], p: &[Vector6<f64>], out: &mut [Vector12]) {
        match self {
            Self::Neural(m) => m.kinetic_gradient_batch(q, p, out),
            Self::Rigid(m) => m.kinetic_gradient_batch(q, p, out),
        }
    }
}

/// `(q', zeta')` of every state, in order: the loop the Python call and its Rust reference
/// (`_dynamics_seconds_rust`) both run.
pub fn dynamics_batch(
    model: &AnyModel,
    q: &[Vector12],
    zeta: &[Vector6<f64>],
    u: &[Vec<f64>],
    q_dot: &mut Vec<f64>,
    zeta_dot: &mut Vec<f64>,
) -> Result<(), hamnav_hamiltonian::ModelError> {
    let mut dynamics = Dynamics::new(model);
    q_dot.clear();
    zeta_dot.clear();
    for i in 0..q.len() {
        let ui = if u.len() == 1 { &u[0] } else { &u[i] };
        dynamics.check_input(ui)?;
        let (qd, zd) = dynamics.velocity_rate(&VelocityState { q: q[i], zeta: zeta[i] }, ui)?;
        q_dot.extend_from_slice(qd.as_slice());
        zeta_dot.extend_from_slice(zd.as_slice());
    }
    Ok(())
}

/// A Hamiltonian model of the hexarotor: learned (`Model.load`) or the true rigid body
/// (`Model.rigid_body`, `Model.hexarotor`).
///
/// States use q = [p (m), r1, r2, r3] (12; r_i the rows of the rotation R = world_from_body)
/// and zeta = [v (m/s), w (rad/s)] (6, body frame). Every method takes a batch (B, ...) or a
/// single state and returns arrays of the same leading shape.
#[pyclass(module = "hamnav._core", name = "Model", from_py_object)]
#[derive(Clone)]
pub struct PyModel {
    pub(crate) inner: AnyModel,
}

fn pick<'py>(
    py: Python<'py>,
    data: Vec<f64>,
    b: usize,
    tail: &[usize],
    single: bool,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let mut shape = if single { Vec::new() } else { vec![b] };
    shape.extend_from_slice(tail);
    array(py, data, &shape)
}

fn parse_rollout(method: &str, substeps: usize, rtol: f64, atol: f64) -> PyResult<RolloutMethod> {
    Ok(match method {
        "rk4" => RolloutMethod::Rk4 { substeps },
        "lie-rk4" => RolloutMethod::LieRk4 { substeps },
        "dormand-prince" => RolloutMethod::DormandPrince { rtol, atol },
        other => {
            return Err(PyValueError::new_err(format!(
                "`method` = {other:?}: expected \"rk4\", \"lie-rk4\" or \"dormand-prince\""
            )));
        }
    })
}

#[pymethods]
impl PyModel {
    /// Loads the learned model of a training run (its folder or its checkpoint.json).
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Ok(Self { inner: AnyModel::Neural(NeuralHamiltonian::load(&path).map_err(err)?) })
    }

    /// The true rigid body: mass (kg), inertia (3, 3) kg m^2 and gravity (m/s^2), with
    /// B = I (u is the body wrench [f (N), tau (N m)]) and U = m g z.
    #[staticmethod]
    #[pyo3(signature = (mass_kg, inertia_kg_m2, gravity_m_s2=hamnav_hamiltonian::STANDARD_GRAVITY_M_S2))]
    fn rigid_body(mass_kg: f64, inertia_kg_m2: &Bound<'_, PyAny>, gravity_m_s2: f64) -> PyResult<Self> {
        let j: Matrix3<f64> = mat3(inertia_kg_m2, "inertia_kg_m2")?;
        Ok(Self { inner: AnyModel::Rigid(RigidBody::new(mass_kg, j, gravity_m_s2).map_err(err)?) })
    }

    /// The true hexarotor of a URDF file (default: the package's `hexarotor.urdf`).
    #[staticmethod]
    #[pyo3(signature = (urdf=None))]
    fn hexarotor(urdf: Option<PathBuf>) -> PyResult<Self> {
        let path = match urdf {
            Some(p) => p,
            None => crate::configs::config_dir()?.join("hexarotor.urdf"),
        };
        let robot = hamnav_sim::Multirotor::from_urdf_file(&path).map_err(err)?;
        Ok(Self { inner: AnyModel::Rigid(robot.rigid_body().clone()) })
    }

    /// "neural" or "rigid-body".
    #[getter]
    fn kind(&self) -> &'static str {
        match self.inner {
            AnyModel::Neural(_) => "neural",
            AnyModel::Rigid(_) => "rigid-body",
        }
    }

    /// The number of control inputs m (columns of B).
    #[getter]
    fn input_dim(&self) -> usize {
        self.inner.input_dim()
    }

    /// The number of learned parameters (0 for the rigid body).
    #[getter]
    fn num_params(&self) -> usize {
        match &self.inner {
            AnyModel::Neural(m) => m.num_params(),
            AnyModel::Rigid(_) => 0,
        }
    }

    /// The learned model's configuration (the `[model]` table) as a dict; None for the rigid body.
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        match &self.inner {
            AnyModel::Neural(m) => {
                let v = serde_json::to_value(m.config()).map_err(err)?;
                Ok(Some(crate::convert::json_to_py(py, &v)?))
            }
            AnyModel::Rigid(_) => Ok(None),
        }
    }

    /// The learned networks' tensors as {name: float64 array}, the names and shapes of the
    /// checkpoint's model.safetensors (empty for the rigid body).
    fn tensors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        if let AnyModel::Neural(m) = &self.inner {
            for (name, shape, data) in m.tensors() {
                d.set_item(name, array(py, data, &shape)?)?;
            }
        }
        Ok(d)
    }

    /// M^-1(q): (B, 6, 6) (or (6, 6)) inverse generalized mass, blocks [1/kg, 1/(kg m^2)].
    fn inverse_mass<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (qs, single) = batch_q(q, "q")?;
        let mut terms = vec![self.inner.new_terms(); qs.len()];
        py.detach(|| self.inner.evaluate_batch(&qs, &mut terms));
        let mut data = Vec::with_capacity(qs.len() * 36);
        for t in &terms {
            for i in 0..6 {
                for j in 0..6 {
                    data.push(t.m_inv[(i, j)]);
                }
            }
        }
        pick(py, data, qs.len(), &[6, 6], single)
    }

    /// B(q): (B, 6, m) (or (6, m)) input matrix: the body wrench is B(q) u.
    fn input_matrix<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (qs, single) = batch_q(q, "q")?;
        let m = self.inner.input_dim();
        let mut terms = vec![self.inner.new_terms(); qs.len()];
        py.detach(|| self.inner.evaluate_batch(&qs, &mut terms));
        let mut data = Vec::with_capacity(qs.len() * 6 * m);
        for t in &terms {
            for i in 0..6 {
                for j in 0..m {
                    data.push(t.b[(i, j)]);
                }
            }
        }
        pick(py, data, qs.len(), &[6, m], single)
    }

    /// U(q): (B,) (or a 0-d array) potential energy, J.
    fn potential<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (qs, single) = batch_q(q, "q")?;
        let mut terms = vec![self.inner.new_terms(); qs.len()];
        py.detach(|| self.inner.evaluate_batch(&qs, &mut terms));
        pick(py, terms.iter().map(|t| t.potential).collect(), qs.len(), &[], single)
    }

    /// The dynamics (eqs. Ham_sys_pf_nlin + hamiltonian_zetadot): returns (q_dot, zeta_dot)
    /// of shapes (B, 12) and (B, 6) for q (B, 12), zeta (B, 6) and u (B, m) or one (m,)
    /// control for every state. zeta_dot is in m/s^2 and rad/s^2 (body frame).
    fn dynamics<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        zeta: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<ArrPair<'py>> {
        let (qs, single) = batch_q(q, "q")?;
        let (zs, _) = batch6(zeta, "zeta", "(B, 6) or (6,) like q: zeta = [v (m/s), w (rad/s)]")?;
        let (us, u_single) = batch_rows(u, "u", self.inner.input_dim())?;
        if zs.len() != qs.len() {
            return Err(PyValueError::new_err(format!("`zeta` has {} states, `q` {}", zs.len(), qs.len())));
        }
        if !u_single && us.len() != qs.len() {
            return Err(PyValueError::new_err(format!(
                "`u` has {} rows, expected {} (one per state) or a single (m,) control",
                us.len(),
                qs.len()
            )));
        }
        let (mut qd, mut zd) = (Vec::new(), Vec::new());
        py.detach(|| dynamics_batch(&self.inner, &qs, &zs, &us, &mut qd, &mut zd)).map_err(err)?;
        Ok((pick(py, qd, qs.len(), &[12], single)?, pick(py, zd, qs.len(), &[6], single)?))
    }

    /// Rolls the model out from (q0 (12,), zeta0 (6,)) at times t (K,) s with u[k] (K - 1, m)
    /// held over [t[k], t[k + 1]). Returns (q (K, 12), zeta (K, 6)). method: "rk4" or "lie-rk4"
    /// (with `substeps` per interval) or "dormand-prince" (adaptive, rtol/atol).
    #[pyo3(signature = (q0, zeta0, t, u, method="rk4", substeps=1, rtol=1e-9, atol=1e-12))]
    fn rollout<'py>(
        &self,
        py: Python<'py>,
        q0: &Bound<'py, PyAny>,
        zeta0: &Bound<'py, PyAny>,
        t: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
        method: &str,
        substeps: usize,
        rtol: f64,
        atol: f64,
    ) -> PyResult<ArrPair<'py>> {
        let (q0, s1) = batch_q(q0, "q0")?;
        let (z0, s2) = batch6(zeta0, "zeta0", "(6,): zeta = [v (m/s), w (rad/s)]")?;
        if !(s1 && s2) {
            return Err(PyValueError::new_err(
                "`q0` and `zeta0` must be single states, shapes (12,) and (6,)",
            ));
        }
        let t = as_f64(t)?;
        if t.shape().len() != 1 || t.shape()[0] < 1 {
            return Err(PyValueError::new_err(format!(
                "`t` has shape {}, expected (K,) times in s",
                shape_str(t.shape())
            )));
        }
        let times = t.as_slice()?.to_vec();
        let m = self.inner.input_dim();
        let (us, _) = batch_rows(u, "u", m)?;
        if us.len() + 1 != times.len() {
            return Err(PyValueError::new_err(format!(
                "`u` has {} rows, expected len(t) - 1 = {} (one control per interval)",
                us.len(),
                times.len() - 1
            )));
        }
        let method = parse_rollout(method, substeps, rtol, atol)?;
        let x0 = VelocityState { q: q0[0], zeta: z0[0] };
        let states = py.detach(|| rollout(&self.inner, &x0, &times, &us, method)).map_err(err)?;
        let k = states.len();
        let q: Vec<f64> = states.iter().flat_map(|s| s.q.iter().copied()).collect();
        let z: Vec<f64> = states.iter().flat_map(|s| s.zeta.iter().copied()).collect();
        Ok((array(py, q, &[k, 12])?, array(py, z, &[k, 6])?))
    }

    fn __repr__(&self) -> String {
        format!("Model(kind={:?}, input_dim={}, params={})", self.kind(), self.input_dim(), self.num_params())
    }
}

/// The seconds the Rust loop behind `Model.dynamics` takes for these states, best of
/// `repeats` (for the Python-overhead benchmark: same states, same code, no NumPy).
#[pyfunction]
#[pyo3(signature = (model, q, zeta, u, repeats=5))]
pub fn _dynamics_seconds_rust(
    py: Python<'_>,
    model: &PyModel,
    q: &Bound<'_, PyAny>,
    zeta: &Bound<'_, PyAny>,
    u: &Bound<'_, PyAny>,
    repeats: usize,
) -> PyResult<f64> {
    let (qs, _) = batch_q(q, "q")?;
    let (zs, _) = batch6(zeta, "zeta", "(B, 6)")?;
    let (us, _) = batch_rows(u, "u", model.inner.input_dim())?;
    let mut best = f64::INFINITY;
    let (mut qd, mut zd) = (Vec::new(), Vec::new());
    for _ in 0..repeats.max(1) {
        let start = std::time::Instant::now();
        py.detach(|| dynamics_batch(&model.inner, &qs, &zs, &us, &mut qd, &mut zd)).map_err(err)?;
        best = best.min(start.elapsed().as_secs_f64());
    }
    Ok(best)
}
