//! The dataset in memory: [`Window`]s of section 2, the [`Dataset`] with its validation
//! ([`ReadOptions`]) and metadata ([`DatasetMeta`]), and a flight's windows reassembled into
//! one trajectory ([`FlightTrajectory`]). The files are `mcap_io.rs`'s.

use std::collections::BTreeMap;
use std::path::Path;

use hamnav_lie::{Vector12, orthonormality_error, pose_from_coords};
use nalgebra::{Vector3, Vector6};

use super::error::{DatasetError, RecordId};

/// One window of the dataset: `N + 1` samples under a constant control `u`.
#[derive(Clone, Debug, PartialEq)]
pub struct Window {
    /// Index of the flight this window comes from.
    pub flight: u32,
    /// Index of the window within its flight (in time order).
    pub index: u32,
    /// Sample times in seconds, strictly increasing (`N + 1`).
    pub t_s: Vec<f64>,
    /// Generalized coordinates `q = [p, r1, r2, r3]` (`N + 1`); positions start at 0.
    pub q: Vec<Vector12>,
    /// Body-frame generalized velocities `zeta = [v, w]` (`N + 1`).
    pub zeta: Vec<Vector6<f64>>,
    /// The constant control held over the window.
    pub u: Vec<f64>,
    /// The shift that was subtracted from every position of the window: the world position
    /// of sample `k` is `q[k][0..3] + position_offset_m`.
    pub position_offset_m: Vector3<f64>,
}

impl Window {
    /// The number of steps `N` (samples minus one).
    pub fn steps(&self) -> usize {
        self.t_s.len().saturating_sub(1)
    }

    /// A window from samples in world coordinates, shifted so that its first position is 0
    /// (the shift is kept in [`Window::position_offset_m`]).
    pub fn from_world_samples(
        flight: u32,
        index: u32,
        t_s: Vec<f64>,
        q_world: &[Vector12],
        zeta: Vec<Vector6<f64>>,
        u: Vec<f64>,
    ) -> Self {
        let offset = q_world.first().map_or_else(Vector3::zeros, |q| Vector3::new(q[0], q[1], q[2]));
        let q = q_world
            .iter()
            .map(|qk| {
                let mut s = *qk;
                for i in 0..3 {
                    s[i] -= offset[i];
                }
                s
            })
            .collect();
        Self { flight, index, t_s, q, zeta, u, position_offset_m: offset }
    }

    /// Sample `k`'s coordinates in the world frame (the shift added back).
    pub fn world_q(&self, k: usize) -> Vector12 {
        let mut q = self.q[k];
        for i in 0..3 {
            q[i] += self.position_offset_m[i];
        }
        q
    }
}

/// A set of windows with a common control dimension and number of steps.
///
/// ```
/// use hamnav_hamiltonian::{Dataset, DatasetMeta, ReadOptions, Window};
/// use hamnav_lie::{Vector12, coords_from_pose};
/// use nalgebra::{Matrix3, Vector3, Vector6};
///
/// // One window of N = 2 steps: a body drifting along x at 1 m/s, starting at x = 5 m.
/// let q: Vec<Vector12> =
///     (0..3).map(|k| coords_from_pose(&Vector3::new(5.0 + 0.1 * k as f64, 0.0, 1.0), &Matrix3::identity())).collect();
/// let zeta = vec![Vector6::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0); 3];
/// let u = vec![0.0, 0.0, 0.27, 0.0, 0.0, 0.0];
/// let window = Window::from_world_samples(0, 0, vec![0.0, 0.1, 0.2], &q, zeta, u);
/// assert!((window.q[2][0] - 0.2).abs() < 1e-12); // shifted to start at 0
/// assert_eq!(window.position_offset_m, Vector3::new(5.0, 0.0, 1.0));
///
/// let dataset = Dataset { windows: vec![window] };
/// let path = std::env::temp_dir().join(format!("hamnav-doc-{}.mcap", std::process::id()));
/// dataset.write(&path, &DatasetMeta { robot: "box".into(), split: "train".into(), ..Default::default() })?;
/// let (back, meta) = Dataset::read_with(&path, &ReadOptions::expecting_input_dim(6))?;
/// assert_eq!(back, dataset);
/// assert_eq!(meta.robot, "box");
/// // A model with another input dimension gets a clear error.
/// let err = Dataset::read_with(&path, &ReadOptions::expecting_input_dim(4)).unwrap_err();
/// assert!(err.to_string().contains("6 control inputs (u), but 4 are expected"));
/// # std::fs::remove_file(&path)?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Dataset {
    /// The windows, sorted by `(flight, index)`.
    pub windows: Vec<Window>,
}

/// Describes a dataset file: where the data came from and what it is for. Written as the
/// MCAP metadata record [`DATASET_METADATA_NAME`](crate::DATASET_METADATA_NAME) together with the number of steps `N`,
/// the input dimension and the window and flight counts, which the reader checks.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct DatasetMeta {
    /// The robot (e.g. `hexarotor`).
    pub robot: String,
    /// The split: `train`, `test`, or anything else the producer chooses.
    pub split: String,
    /// The program that produced the file (e.g. `hamnav generate-data 0.1.0`).
    pub source: String,
    /// The random seed, for generated data.
    pub seed: Option<u64>,
    /// The producer's configuration (TOML text), so that the file can be reproduced.
    pub config: String,
    /// Further producer-specific entries (sorted by key).
    pub extra: BTreeMap<String, String>,
}

/// Checks applied when reading or validating a dataset.
#[derive(Clone, Debug, PartialEq)]
pub struct ReadOptions {
    /// The control dimension the consumer (e.g. a model) needs; `None` accepts any.
    pub expected_input_dim: Option<usize>,
    /// Largest accepted `max |R^T R - I|` of every sample's rotation.
    pub rotation_tolerance: f64,
    /// Largest accepted variation of a per-sample control within a window, relative to
    /// `max(1, |u|)` entrywise.
    pub control_tolerance: f64,
    /// Largest accepted norm of a window's first position (windows start at 0), metres.
    pub origin_tolerance_m: f64,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            expected_input_dim: None,
            rotation_tolerance: 1e-6,
            control_tolerance: 1e-9,
            origin_tolerance_m: 1e-9,
        }
    }
}

impl ReadOptions {
    /// Default checks plus a required control dimension.
    pub fn expecting_input_dim(input_dim: usize) -> Self {
        Self { expected_input_dim: Some(input_dim), ..Self::default() }
    }
}

/// A flight reassembled from its contiguous windows: `K N + 1` samples in world coordinates
/// and the `K` controls, control `k` held over samples `k N ..= (k + 1) N`.
#[derive(Clone, Debug, PartialEq)]
pub struct FlightTrajectory {
    /// The flight.
    pub flight: u32,
    /// Steps per window, `N`.
    pub steps: usize,
    /// Sample times (s).
    pub t_s: Vec<f64>,
    /// World-frame coordinates `q` (the window shifts added back).
    pub q: Vec<Vector12>,
    /// Body-frame velocities.
    pub zeta: Vec<Vector6<f64>>,
    /// One control per window.
    pub controls: Vec<Vec<f64>>,
    /// The index of the first window.
    pub first_index: u32,
}

impl Dataset {
    /// The control dimension (0 for an empty dataset).
    pub fn input_dim(&self) -> usize {
        self.windows.first().map_or(0, |w| w.u.len())
    }

    /// The number of steps `N` per window (0 for an empty dataset).
    pub fn steps(&self) -> usize {
        self.windows.first().map_or(0, Window::steps)
    }

    /// The number of windows `D`.
    pub fn len(&self) -> usize {
        self.windows.len()
    }

    /// Whether there are no windows.
    pub fn is_empty(&self) -> bool {
        self.windows.is_empty()
    }

    /// Sorts the windows by `(flight, index)`.
    pub fn sort(&mut self) {
        self.windows.sort_by_key(|w| (w.flight, w.index));
    }

    /// The distinct flight ids, ascending.
    pub fn flight_ids(&self) -> Vec<u32> {
        let mut ids: Vec<u32> = self.windows.iter().map(|w| w.flight).collect();
        ids.sort_unstable();
        ids.dedup();
        ids
    }

    /// The windows of one flight (a contiguous run, since windows are sorted).
    pub fn flight(&self, flight: u32) -> &[Window] {
        let start = self.windows.partition_point(|w| w.flight < flight);
        let end = self.windows.partition_point(|w| w.flight <= flight);
        &self.windows[start..end]
    }

    /// Checks every window (see [`ReadOptions`]) and that windows are sorted by
    /// `(flight, index)` without duplicates; errors name the window and field.
    pub fn validate(&self, options: &ReadOptions) -> Result<(), DatasetError> {
        self.validate_as(Path::new("<in-memory dataset>"), options)
    }

    /// [`Self::validate`] with errors naming `file`.
    pub(crate) fn validate_as(&self, file: &Path, options: &ReadOptions) -> Result<(), DatasetError> {
        let Some(first) = self.windows.first() else {
            return Err(DatasetError::File { file: file.to_path_buf(), what: "contains no windows".into() });
        };
        let steps = first.steps();
        let input_dim = first.u.len();
        for (i, w) in self.windows.iter().enumerate() {
            let record = RecordId { message: i, flight: Some(w.flight), index: Some(w.index) };
            validate_window(file, &record, w, options)?;
            check_consistent(file, &record, w.steps(), w.u.len(), steps, input_dim)?;
            if i > 0 {
                let prev = &self.windows[i - 1];
                if (prev.flight, prev.index) >= (w.flight, w.index) {
                    return Err(DatasetError::Record {
                        file: file.to_path_buf(),
                        record,
                        field: "flight/index".into(),
                        reason: format!(
                            "windows must be sorted by (flight, index) without duplicates; the previous \
                             window is (flight {}, index {})",
                            prev.flight, prev.index
                        ),
                    });
                }
            }
        }
        if let Some(expected) = options.expected_input_dim
            && expected != input_dim
        {
            return Err(DatasetError::InputDim { file: file.to_path_buf(), expected, actual: input_dim });
        }
        Ok(())
    }

    /// Reassembles one flight from its windows, which must be contiguous: consecutive
    /// indices, and each window's last sample equal (within `tolerance` in time, world
    /// position, rotation and velocity) to the next window's first sample.
    pub fn flight_trajectory(&self, flight: u32, tolerance: f64) -> Result<FlightTrajectory, DatasetError> {
        let file = Path::new("<in-memory dataset>");
        let windows = self.flight(flight);
        let Some(first) = windows.first() else {
            return Err(DatasetError::File {
                file: file.to_path_buf(),
                what: format!("has no flight {flight}"),
            });
        };
        let steps = first.steps();
        let mut traj = FlightTrajectory {
            flight,
            steps,
            t_s: vec![first.t_s[0]],
            q: vec![first.world_q(0)],
            zeta: vec![first.zeta[0]],
            controls: Vec::with_capacity(windows.len()),
            first_index: first.index,
        };
        for (k, w) in windows.iter().enumerate() {
            let record = RecordId { message: k, flight: Some(w.flight), index: Some(w.index) };
            if w.index != first.index + k as u32 {
                return Err(DatasetError::Record {
                    file: file.to_path_buf(),
                    record,
                    field: "index".into(),
                    reason: format!("flight is not contiguous: expected index {}", first.index + k as u32),
                });
            }
            if k > 0 {
                let last = traj.q.len() - 1;
                let dt = (traj.t_s[last] - w.t_s[0]).abs();
                let dq = (traj.q[last] - w.world_q(0)).amax();
                let dz = (traj.zeta[last] - w.zeta[0]).amax();
                if dt > tolerance || dq > tolerance || dz > tolerance {
                    return Err(DatasetError::Record {
                        file: file.to_path_buf(),
                        record,
                        field: "t_s[0]/q[0]/zeta[0]".into(),
                        reason: format!(
                            "does not continue the previous window (differences: t {dt:e} s, q {dq:e}, \
                             zeta {dz:e})"
                        ),
                    });
                }
            }
            for s in 1..=w.steps() {
                traj.t_s.push(w.t_s[s]);
                traj.q.push(w.world_q(s));
                traj.zeta.push(w.zeta[s]);
            }
            traj.controls.push(w.u.clone());
        }
        Ok(traj)
    }
}

pub(super) fn check_consistent(
    file: &Path,
    record: &RecordId,
    steps: usize,
    input_dim: usize,
    want_steps: usize,
    want_input_dim: usize,
) -> Result<(), DatasetError> {
    if steps != want_steps {
        return Err(DatasetError::Record {
            file: file.to_path_buf(),
            record: record.clone(),
            field: "t_s".into(),
            reason: format!("has N = {steps} steps, but the dataset's windows have N = {want_steps}"),
        });
    }
    if input_dim != want_input_dim {
        return Err(DatasetError::Record {
            file: file.to_path_buf(),
            record: record.clone(),
            field: "u".into(),
            reason: format!(
                "has {input_dim} control inputs, but the dataset's windows have {want_input_dim}"
            ),
        });
    }
    Ok(())
}

/// The checks of one window that do not depend on the others.
pub(crate) fn validate_window(
    file: &Path,
    record: &RecordId,
    w: &Window,
    options: &ReadOptions,
) -> Result<(), DatasetError> {
    let err = |field: String, reason: String| DatasetError::Record {
        file: file.to_path_buf(),
        record: record.clone(),
        field,
        reason,
    };
    let n1 = w.t_s.len();
    if n1 < 2 {
        return Err(err("t_s".into(), format!("has {n1} samples; a window needs at least 2 (N >= 1)")));
    }
    if w.q.len() != n1 {
        return Err(err("q".into(), format!("has {} samples, t_s has {n1}", w.q.len())));
    }
    if w.zeta.len() != n1 {
        return Err(err("zeta".into(), format!("has {} samples, t_s has {n1}", w.zeta.len())));
    }
    if w.u.is_empty() {
        return Err(err("u".into(), "is empty; a window needs at least one control input".into()));
    }
    for (k, t) in w.t_s.iter().enumerate() {
        if !t.is_finite() {
            return Err(err(format!("t_s[{k}]"), format!("{t} is not finite")));
        }
        if k > 0 && *t <= w.t_s[k - 1] {
            return Err(err(
                format!("t_s[{k}]"),
                format!("times must be strictly increasing: {t} follows {}", w.t_s[k - 1]),
            ));
        }
    }
    for (k, q) in w.q.iter().enumerate() {
        if let Some(j) = q.iter().position(|x| !x.is_finite()) {
            return Err(err(format!("q[{k}][{j}]"), format!("{} is not finite", q[j])));
        }
        let (_, r) = pose_from_coords(q);
        let e = orthonormality_error(&r);
        if e > options.rotation_tolerance || r.determinant() <= 0.0 {
            return Err(err(
                format!("q[{k}][3..12]"),
                format!(
                    "R is not a rotation: max |R^T R - I| = {e:e} (tolerance {:e}), det R = {}",
                    options.rotation_tolerance,
                    r.determinant()
                ),
            ));
        }
    }
    let p0 = Vector3::new(w.q[0][0], w.q[0][1], w.q[0][2]);
    if p0.norm() > options.origin_tolerance_m {
        return Err(err(
            "q[0][0..3]".into(),
            format!(
                "the window must start at position 0 (shifted by position_offset_m), got {:?}",
                p0.as_slice()
            ),
        ));
    }
    for (k, z) in w.zeta.iter().enumerate() {
        if let Some(j) = z.iter().position(|x| !x.is_finite()) {
            return Err(err(format!("zeta[{k}][{j}]"), format!("{} is not finite", z[j])));
        }
    }
    if let Some(j) = w.u.iter().position(|x| !x.is_finite()) {
        return Err(err(format!("u[{j}]"), format!("{} is not finite", w.u[j])));
    }
    if let Some(j) = w.position_offset_m.iter().position(|x| !x.is_finite()) {
        return Err(err(
            format!("position_offset_m[{j}]"),
            format!("{} is not finite", w.position_offset_m[j]),
        ));
    }
    Ok(())
}
