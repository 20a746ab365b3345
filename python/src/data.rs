//! Datasets (paper section 3.2): windows `{t_0:N, q_0:N, zeta_0:N, u}` under a constant control,
//! built from NumPy arrays, read from and written to hamnav's MCAP format
//! (`docs/dataset-format.md`), and imported from CSV/NPY/NPZ flight logs as `hamnav import-data`
//! does.

use std::collections::BTreeMap;
use std::path::PathBuf;

use hamnav_hamiltonian::{
    Dataset, DatasetMeta, ImportFormat, ImportOptions, ReadOptions, VelocityFrame, Window, Windowing,
    import_files,
};
use hamnav_lie::Vector12;
use nalgebra::Vector6;
use numpy::{PyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{array, as_f64, err, shape_str};

/// A hamnav dataset: windows of `N + 1` samples, each under one constant control `u`.
///
/// Every window's positions start at 0 (the shift is kept as `position_offset_m`), as the
/// translation-equivariant model expects.
#[pyclass(module = "hamnav._core", name = "Dataset", from_py_object)]
#[derive(Clone)]
pub struct PyDataset {
    pub(crate) inner: Dataset,
}

/// The arrays of `Dataset.from_arrays`, checked and flattened (C order).
struct WindowArrays {
    t: Vec<f64>,
    q: Vec<f64>,
    zeta: Vec<f64>,
    u: Vec<f64>,
    windows: usize,
    samples: usize,
    inputs: usize,
}

fn window_arrays(
    t: &Bound<'_, PyAny>,
    q: &Bound<'_, PyAny>,
    zeta: &Bound<'_, PyAny>,
    u: &Bound<'_, PyAny>,
) -> PyResult<WindowArrays> {
    let (t, q, zeta, u) = (as_f64(t)?, as_f64(q)?, as_f64(zeta)?, as_f64(u)?);
    let ts = t.shape().to_vec();
    if ts.len() != 2 || ts[1] < 2 {
        return Err(PyValueError::new_err(format!(
            "`t` has shape {}, expected (W, N + 1) with N >= 1: sample times in s per window",
            shape_str(&ts)
        )));
    }
    let (w, n1) = (ts[0], ts[1]);
    if q.shape() != [w, n1, 12] {
        return Err(PyValueError::new_err(format!(
            "`q` has shape {}, expected ({w}, {n1}, 12) like `t`: q = [p (m), r1, r2, r3] (rows of R)",
            shape_str(q.shape())
        )));
    }
    if zeta.shape() != [w, n1, 6] {
        return Err(PyValueError::new_err(format!(
            "`zeta` has shape {}, expected ({w}, {n1}, 6): body velocities [v (m/s), w (rad/s)]",
            shape_str(zeta.shape())
        )));
    }
    let us = u.shape().to_vec();
    if us.len() != 2 || us[0] != w {
        return Err(PyValueError::new_err(format!(
            "`u` has shape {}, expected ({w}, m): the control held over each window",
            shape_str(&us)
        )));
    }
    Ok(WindowArrays {
        t: t.as_slice()?.to_vec(),
        q: q.as_slice()?.to_vec(),
        zeta: zeta.as_slice()?.to_vec(),
        u: u.as_slice()?.to_vec(),
        windows: w,
        samples: n1,
        inputs: us[1],
    })
}

fn ints(obj: Option<&Bound<'_, PyAny>>, name: &str, w: usize) -> PyResult<Option<Vec<u32>>> {
    let Some(obj) = obj else { return Ok(None) };
    let v: Vec<i64> = obj
        .py()
        .import("numpy")?
        .getattr("asarray")?
        .call1((obj, "int64"))?
        .call_method0("tolist")?
        .extract()?;
    if v.len() != w {
        return Err(PyValueError::new_err(format!(
            "`{name}` has {} entries, expected one per window ({w})",
            v.len()
        )));
    }
    v.into_iter()
        .map(|x| {
            u32::try_from(x)
                .map_err(|_| PyValueError::new_err(format!("`{name}` holds {x}: must be in [0, 2^32)")))
        })
        .collect::<PyResult<Vec<u32>>>()
        .map(Some)
}

fn parse_format(s: Option<&str>) -> PyResult<Option<ImportFormat>> {
    Ok(match s {
        None => None,
        Some("csv") => Some(ImportFormat::Csv),
        Some("npy") => Some(ImportFormat::Npy),
        Some("npz") => Some(ImportFormat::Npz),
        Some(other) => {
            return Err(PyValueError::new_err(format!(
                "`format` = {other:?}: expected \"csv\", \"npy\" or \"npz\""
            )));
        }
    })
}

#[pymethods]
impl PyDataset {
    /// Builds a dataset from arrays, one row per window.
    ///
    /// t: (W, N + 1) sample times, s, strictly increasing in each window.
    /// q: (W, N + 1, 12) world coordinates q = [p (m), r1, r2, r3] (r_i the rows of R).
    /// zeta: (W, N + 1, 6) body velocities [v (m/s), w (rad/s)].
    /// u: (W, m) the control held over each window.
    /// flight, index: (W,) optional flight ids and window indices (default: flight 0,
    /// windows numbered in order).
    /// Positions are shifted so that each window starts at 0; the dataset is validated
    /// (rotations, times, controls) and the error names the window and field.
    #[staticmethod]
    #[pyo3(signature = (t, q, zeta, u, flight=None, index=None))]
    fn from_arrays(
        t: &Bound<'_, PyAny>,
        q: &Bound<'_, PyAny>,
        zeta: &Bound<'_, PyAny>,
        u: &Bound<'_, PyAny>,
        flight: Option<&Bound<'_, PyAny>>,
        index: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let WindowArrays { t, q, zeta, u, windows: w, samples: n1, inputs: m } =
            window_arrays(t, q, zeta, u)?;
        let flight = ints(flight, "flight", w)?;
        let index = ints(index, "index", w)?;
        let mut windows = Vec::with_capacity(w);
        for i in 0..w {
            let qs: Vec<Vector12> =
                q[i * n1 * 12..(i + 1) * n1 * 12].chunks_exact(12).map(Vector12::from_column_slice).collect();
            let zs: Vec<Vector6<f64>> =
                zeta[i * n1 * 6..(i + 1) * n1 * 6].chunks_exact(6).map(Vector6::from_column_slice).collect();
            let f = flight.as_ref().map_or(0, |f| f[i]);
            let k = index.as_ref().map_or(i as u32, |x| x[i]);
            windows.push(Window::from_world_samples(
                f,
                k,
                t[i * n1..(i + 1) * n1].to_vec(),
                &qs,
                zs,
                u[i * m..(i + 1) * m].to_vec(),
            ));
        }
        let mut inner = Dataset { windows };
        inner.sort();
        inner.validate(&ReadOptions::default()).map_err(err)?;
        Ok(Self { inner })
    }

    /// Reads a dataset file (MCAP, `docs/dataset-format.md`), validating it.
    /// Returns the dataset; `Dataset.read_metadata(path)` gives its metadata.
    #[staticmethod]
    fn read(path: PathBuf) -> PyResult<Self> {
        Ok(Self { inner: Dataset::read(&path).map_err(err)? })
    }

    /// The metadata of a dataset file as a dict (robot, split, source, seed, config, extra).
    #[staticmethod]
    fn read_metadata<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
        let (_, meta) = Dataset::read_with(&path, &ReadOptions::default()).map_err(err)?;
        let d = PyDict::new(py);
        d.set_item("robot", meta.robot)?;
        d.set_item("split", meta.split)?;
        d.set_item("source", meta.source)?;
        d.set_item("seed", meta.seed)?;
        d.set_item("config", meta.config)?;
        d.set_item("extra", meta.extra)?;
        Ok(d)
    }

    /// Writes the dataset to `path` (MCAP) with its metadata.
    #[pyo3(signature = (path, robot="hexarotor", split="train", source="python", seed=None, config="", extra=None))]
    fn write(
        &self,
        path: PathBuf,
        robot: &str,
        split: &str,
        source: &str,
        seed: Option<u64>,
        config: &str,
        extra: Option<BTreeMap<String, String>>,
    ) -> PyResult<()> {
        let meta = DatasetMeta {
            robot: robot.into(),
            split: split.into(),
            source: source.into(),
            seed,
            config: config.into(),
            extra: extra.unwrap_or_default(),
        };
        self.inner.write(&path, &meta).map_err(err)
    }

    /// Imports flight logs (CSV, NPY, NPZ; the layout of `docs/dataset-format.md`), as
    /// `hamnav import-data` does. Returns `(dataset, report)` with the report a dict
    /// (samples, flights, windows, steps, input_dim, dropped_holds, dropped_intervals, warnings).
    ///
    /// windowing: "holds" (one window per constant-control hold, N the most common hold
    /// length) or "fixed" (windows of exactly `steps` steps). velocity_frame: "body" or
    /// "world" (the logged linear velocity's frame). columns: the column names of an NPY array.
    /// control_timing: "applies-from-sample" (sample k's control acts from t_k on; default) or
    /// "produced-sample" (it acted until t_k); `warnings` names a timing the data fit better.
    #[staticmethod]
    #[pyo3(signature = (paths, format=None, windowing="holds", steps=None, velocity_frame="body", columns=None, rotation_tolerance=1e-6, control_tolerance=1e-9, expected_input_dim=None, control_timing="applies-from-sample"))]
    fn import_logs<'py>(
        py: Python<'py>,
        paths: Vec<PathBuf>,
        format: Option<&str>,
        windowing: &str,
        steps: Option<usize>,
        velocity_frame: &str,
        columns: Option<Vec<String>>,
        rotation_tolerance: f64,
        control_tolerance: f64,
        expected_input_dim: Option<usize>,
        control_timing: &str,
    ) -> PyResult<(Self, Bound<'py, PyDict>)> {
        let control_timing = match control_timing {
            "applies-from-sample" => hamnav_hamiltonian::ControlTiming::AppliesFromSample,
            "produced-sample" => hamnav_hamiltonian::ControlTiming::ProducedSample,
            other => {
                return Err(PyValueError::new_err(format!(
                    "`control_timing` = {other:?}: expected \"applies-from-sample\" or \"produced-sample\""
                )));
            }
        };
        let windowing = match windowing {
            "holds" => Windowing::Holds,
            "fixed" => Windowing::Fixed,
            other => {
                return Err(PyValueError::new_err(format!(
                    "`windowing` = {other:?}: expected \"holds\" or \"fixed\""
                )));
            }
        };
        let velocity_frame = match velocity_frame {
            "body" => VelocityFrame::Body,
            "world" => VelocityFrame::World,
            other => {
                return Err(PyValueError::new_err(format!(
                    "`velocity_frame` = {other:?}: expected \"body\" or \"world\""
                )));
            }
        };
        let options = ImportOptions {
            format: parse_format(format)?,
            windowing,
            steps,
            velocity_frame,
            rotation_tolerance,
            control_tolerance,
            columns,
            expected_input_dim,
            control_timing,
            ..ImportOptions::default()
        };
        let (inner, r) = import_files(&paths, &options).map_err(err)?;
        let d = PyDict::new(py);
        d.set_item("samples", r.samples)?;
        d.set_item("flights", r.flights)?;
        d.set_item("windows", r.windows)?;
        d.set_item("steps", r.steps)?;
        d.set_item("input_dim", r.input_dim)?;
        d.set_item("dropped_holds", r.dropped_holds)?;
        d.set_item("dropped_intervals", r.dropped_intervals)?;
        d.set_item("warnings", r.warnings.clone())?;
        Ok((Self { inner }, d))
    }

    /// The number of windows W.
    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Dataset(windows={}, steps={}, input_dim={}, flights={})",
            self.inner.len(),
            self.inner.steps(),
            self.inner.input_dim(),
            self.inner.flight_ids().len()
        )
    }

    /// The number of steps N of every window.
    #[getter]
    fn steps(&self) -> usize {
        self.inner.steps()
    }

    /// The control dimension m.
    #[getter]
    fn input_dim(&self) -> usize {
        self.inner.input_dim()
    }

    /// (W, N + 1) sample times, s.
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let n1 = self.inner.steps() + 1;
        let data: Vec<f64> = self.inner.windows.iter().flat_map(|w| w.t_s.iter().copied()).collect();
        array(py, data, &[self.inner.len(), n1])
    }

    /// (W, N + 1, 12) coordinates q = [p (m), r1, r2, r3], positions shifted to start at 0
    /// in each window (add `position_offset_m` for the world positions).
    #[getter]
    fn q<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let n1 = self.inner.steps() + 1;
        let data: Vec<f64> =
            self.inner.windows.iter().flat_map(|w| w.q.iter().flat_map(|q| q.iter().copied())).collect();
        array(py, data, &[self.inner.len(), n1, 12])
    }

    /// (W, N + 1, 6) body velocities [v (m/s), w (rad/s)].
    #[getter]
    fn zeta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let n1 = self.inner.steps() + 1;
        let data: Vec<f64> =
            self.inner.windows.iter().flat_map(|w| w.zeta.iter().flat_map(|z| z.iter().copied())).collect();
        array(py, data, &[self.inner.len(), n1, 6])
    }

    /// (W, m) the control held over each window.
    #[getter]
    fn u<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let data: Vec<f64> = self.inner.windows.iter().flat_map(|w| w.u.iter().copied()).collect();
        array(py, data, &[self.inner.len(), self.inner.input_dim()])
    }

    /// (W, 3) the shift subtracted from each window's positions, m.
    #[getter]
    fn position_offset_m<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let data: Vec<f64> =
            self.inner.windows.iter().flat_map(|w| w.position_offset_m.iter().copied()).collect();
        array(py, data, &[self.inner.len(), 3])
    }

    /// (W,) flight ids.
    #[getter]
    fn flight(&self) -> Vec<u32> {
        self.inner.windows.iter().map(|w| w.flight).collect()
    }

    /// (W,) window indices within their flight.
    #[getter]
    fn index(&self) -> Vec<u32> {
        self.inner.windows.iter().map(|w| w.index).collect()
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }
}
