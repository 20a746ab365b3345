//! Import of users' flight logs into the dataset of section 2, `D = {t_0:N, q_0:N,
//! zeta_0:N, u}`: per-sample arrays (CSV, NPY or NPZ) of time, position, rotation (row-major
//! matrix and/or quaternion), body velocities and control, grouped into flights, cut into
//! windows of constant control, and shifted to start at position 0 (section 3.1).
//!
//! Control timing ([`ControlTiming`]): by default sample `k`'s control is the command applied
//! from `t_k` until `t_(k+1)` (it *acts from its sample on*, as the generated data logs it);
//! logs that record with each sample the command that *produced* it (applied from `t_(k-1)`
//! to `t_k`) are shifted by one sample. A wrong guess imports silently but fits far worse, so
//! [`import_files`] also fits the one-step velocity changes `(zeta_(k+1) - zeta_k) / dt`
//! linearly in the rigid body's rate terms (`u`, `R^T e3`, `w x v`, `w_i w_j`, 1) under both
//! conventions and warns
//! ([`ImportReport::warnings`]) when the other one fits markedly better.
//!
//! A hold is a maximal run of samples with the same control; the window of a hold ends at the
//! sample that follows it (the first sample of the next hold), exactly as the generated data
//! does. NPZ archives may also hold per-window arrays (the paper's `(windows, N + 1, ...)`
//! layout, `t` of shape `(W, N + 1)`, controls `(W, m)`): each window is then its own flight.
//! The layouts and column names are documented in `docs/dataset-format.md`.
//!
//! PX4 ULog files ([`ImportFormat::Ulog`], `.ulg`) are converted to these per-sample arrays
//! first (frames, resampling onto one clock with the input held, segment selection: see the
//! `ulog` module and `docs/real-data.md`), each kept segment one flight. Their inputs change
//! at every actuator message, so they are usually cut into fixed windows whose control is
//! the first or the mean of the held inputs ([`WindowControl`]), with a warning saying how
//! much of the input's variation that holding loses. ROS 2 bags in MCAP ([`ImportFormat::Ros2`],
//! `.mcap`) go the same way (the `ros2` module).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Read, Seek};
use std::path::{Path, PathBuf};

use hamnav_lie::{Vector12, coords_from_pose, orthonormality_error, project_to_so3};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3, Vector6};

use crate::dataset::{Dataset, ReadOptions, Window};
use crate::ros2::{Ros2Options, read_ros2_samples};
pub use crate::samples::{ImportError, SampleTable};
use crate::ulog::{UlogOptions, UlogReport, read_ulog_samples};

/// An input file's layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImportFormat {
    /// Comma-separated values with a header row of column names.
    Csv,
    /// One 2-D NumPy array, one row per sample, columns named by [`ImportOptions::columns`].
    Npy,
    /// A NumPy `.npz` archive of named arrays (`t`, `p`, `R` and/or `quat_wxyz`/`quat_xyzw`,
    /// `v`, `w`, `u`, optionally `flight`).
    Npz,
    /// A PX4 ULog flight log (`.ulg`), read with [`ImportOptions::ulog`].
    Ulog,
    /// A ROS 2 bag in MCAP with CDR messages (`.mcap`), read with [`ImportOptions::ros2`].
    Ros2,
}

impl ImportFormat {
    /// The format of a file from its extension (`.csv`, `.npy`, `.npz`).
    pub fn from_path(path: &Path) -> Option<Self> {
        match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
            "csv" => Some(Self::Csv),
            "npy" => Some(Self::Npy),
            "npz" => Some(Self::Npz),
            "ulg" | "ulog" => Some(Self::Ulog),
            "mcap" => Some(Self::Ros2),
            _ => None,
        }
    }
}

/// The frame the logged linear and angular velocities are expressed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum VelocityFrame {
    /// Body frame (the dataset's frame).
    #[default]
    Body,
    /// World frame: converted with `v_body = R^T v_world`, `w_body = R^T w_world`.
    World,
}

/// Which interval a logged control acted on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ControlTiming {
    /// Sample `k`'s control acts from `t_k` until `t_(k+1)` (the default; the generated data).
    #[default]
    AppliesFromSample,
    /// Sample `k`'s control acted from `t_(k-1)` until `t_k`: it produced sample `k` (shifted
    /// one sample back on import; a flight's first control is then unused).
    ProducedSample,
}

impl ControlTiming {
    /// The other convention.
    pub fn other(self) -> Self {
        match self {
            Self::AppliesFromSample => Self::ProducedSample,
            Self::ProducedSample => Self::AppliesFromSample,
        }
    }

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Self::AppliesFromSample => "applies-from-sample",
            Self::ProducedSample => "produced-sample",
        }
    }
}

/// The other convention fits the one-step velocity changes with residuals at most this
/// fraction of the chosen one's: a warning.
pub const TIMING_WARNING_RATIO: f64 = 0.5;

/// The one-step fits of both control timings ([`ImportReport::timing_check`]).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct TimingCheck {
    /// RMS residual of the one-step fit of `(zeta_(k+1) - zeta_k) / dt` with the chosen timing,
    /// each component relative to its RMS (so 1 means the fit explains nothing).
    pub chosen_rms: f64,
    /// The same with the other timing.
    pub other_rms: f64,
    /// Intervals fitted.
    pub intervals: usize,
}

/// How samples are cut into windows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Windowing {
    /// From holds of constant control. Each hold of `h` steps gives `h / N` windows of `N`
    /// steps (the rest of the hold is dropped, as are holds shorter than `N`). `steps = None`
    /// takes `N` as the most common hold length.
    #[default]
    Holds,
    /// Consecutive windows of exactly `N` steps from each flight's first sample; the control
    /// must be constant within each unless [`ImportOptions::window_control`] says how to hold
    /// a varying one. A last partial window is dropped.
    Fixed,
}

/// The control of a fixed window whose logged control varies within it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum WindowControl {
    /// The control must be constant within each window (an error otherwise).
    #[default]
    Constant,
    /// The control at the window's first sample (a zero-order hold over the whole window).
    First,
    /// The mean of the controls acting on the window's `N` intervals (the constant control
    /// with the same impulse when the dynamics are affine in `u`).
    Mean,
}

impl WindowControl {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Constant => "constant",
            Self::First => "first",
            Self::Mean => "mean",
        }
    }
}

/// The within-window control residual ([`ImportReport::held_control_residual`]) above which
/// an import warns.
pub const HELD_CONTROL_WARNING: f64 = 0.25;

/// Options of [`import_files`].
#[derive(Clone, Debug, PartialEq)]
pub struct ImportOptions {
    /// The layout; `None` takes it from each file's extension.
    pub format: Option<ImportFormat>,
    /// How windows are formed.
    pub windowing: Windowing,
    /// The number of steps `N` per window (required for [`Windowing::Fixed`]).
    pub steps: Option<usize>,
    /// The frame of the logged velocities.
    pub velocity_frame: VelocityFrame,
    /// Largest accepted `max |R^T R - I|` of a rotation matrix, `| |q| - 1 |` of a
    /// quaternion, and `max |R - R(q)|` when both are given. Accepted rotations are then
    /// projected exactly onto SO(3).
    pub rotation_tolerance: f64,
    /// Controls closer than this (relative to `max(1, |u|)`, entrywise) count as equal.
    pub control_tolerance: f64,
    /// Column names of an NPY array, in order; `None` uses [`DEFAULT_NPY_COLUMNS`] followed
    /// by `u0, u1, ...` for the remaining columns.
    pub columns: Option<Vec<String>>,
    /// The control dimension the dataset must have, if any.
    pub expected_input_dim: Option<usize>,
    /// Which interval a logged control acted on.
    pub control_timing: ControlTiming,
    /// The control of a fixed window whose logged control varies within it.
    pub window_control: WindowControl,
    /// How PX4 ULog files are read.
    pub ulog: UlogOptions,
    /// How ROS 2 bags are read.
    pub ros2: Ros2Options,
}

impl Default for ImportOptions {
    fn default() -> Self {
        Self {
            format: None,
            windowing: Windowing::Holds,
            steps: None,
            velocity_frame: VelocityFrame::Body,
            rotation_tolerance: 1e-6,
            control_tolerance: 1e-9,
            columns: None,
            expected_input_dim: None,
            control_timing: ControlTiming::AppliesFromSample,
            window_control: WindowControl::Constant,
            ulog: UlogOptions::default(),
            ros2: Ros2Options::default(),
        }
    }
}

/// The default NPY column order (then `u0, u1, ...` for every remaining column).
pub const DEFAULT_NPY_COLUMNS: [&str; 19] = [
    "t", "px", "py", "pz", "r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33", "vx", "vy", "vz",
    "wx", "wy", "wz",
];

/// What an import produced.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ImportReport {
    /// Samples read.
    pub samples: usize,
    /// Flights found.
    pub flights: usize,
    /// Windows formed.
    pub windows: usize,
    /// Steps per window `N`.
    pub steps: usize,
    /// Control dimension.
    pub input_dim: usize,
    /// Holds that gave no window (shorter than `N`, e.g. a flight's first or last).
    pub dropped_holds: usize,
    /// Sample intervals left out of every window (hold remainders and dropped holds).
    pub dropped_intervals: usize,
    /// The one-step fits under both control timings (absent with too few intervals).
    pub timing_check: Option<TimingCheck>,
    /// Fixed windows whose logged control varied within them (held as
    /// [`ImportOptions::window_control`] says).
    pub varying_control_windows: usize,
    /// How much of the controls' variation the windows' held controls lose: the RMS of
    /// `u_k - u_window` over every window interval, over the RMS of `u_k - mean(u)` (0 when
    /// the control is constant within each window, about 1 when the windows keep none of its
    /// variation). Absent when the controls never vary.
    pub held_control_residual: Option<f64>,
    /// What the conversion of each PX4 ULog file or ROS 2 bag did (topics, rates, gaps,
    /// dropped samples, segments, frames).
    pub ulog: Vec<UlogReport>,
    /// Warnings: the data imported, but look unlike what the options say.
    pub warnings: Vec<String>,
}

/// Raw named columns of one file before interpretation.
struct Columns {
    file: PathBuf,
    row_label: &'static str,
    rows: Vec<usize>,
    /// Column name -> values (one per sample).
    data: BTreeMap<String, Vec<f64>>,
}

impl Columns {
    fn len(&self) -> usize {
        self.rows.len()
    }

    fn found(&self) -> String {
        self.data.keys().cloned().collect::<Vec<_>>().join(", ")
    }

    fn get_any(&self, names: &[&str]) -> Option<(&str, &[f64])> {
        names.iter().find_map(|n| self.data.get_key_value(*n).map(|(k, v)| (k.as_str(), v.as_slice())))
    }

    fn require(&self, names: &[&str]) -> Result<(&str, &[f64]), ImportError> {
        self.get_any(names).ok_or_else(|| ImportError::MissingColumn {
            file: self.file.clone(),
            column: names.join("` or `"),
            found: self.found(),
        })
    }

    fn value_err(&self, i: usize, column: &str, reason: String) -> ImportError {
        ImportError::Value {
            file: self.file.clone(),
            location: format!("{} {}", self.row_label, self.rows[i]),
            column: column.to_string(),
            reason,
        }
    }
}

/// Reads one file into per-sample arrays, checking every value (finite, rotations on SO(3)
/// within tolerance, whole-number flight labels).
pub fn read_samples(path: &Path, options: &ImportOptions) -> Result<SampleTable, ImportError> {
    read_table(path, options).map(|(table, _)| table)
}

/// [`read_samples`], with the ULog conversion's report for a ULog file.
fn read_table(
    path: &Path,
    options: &ImportOptions,
) -> Result<(SampleTable, Option<UlogReport>), ImportError> {
    let format = match options.format.or_else(|| ImportFormat::from_path(path)) {
        Some(f) => f,
        None => {
            return Err(ImportError::Format {
                file: path.to_path_buf(),
                reason: "unknown format: use a .csv, .npy, .npz, .ulg or .mcap (ROS 2 bag) file, or name the format"
                    .into(),
            });
        }
    };
    let columns = match format {
        ImportFormat::Csv => read_csv(path)?,
        ImportFormat::Npy => read_npy_table(path, options.columns.as_deref())?,
        ImportFormat::Npz => read_npz(path)?,
        ImportFormat::Ulog => {
            let (table, report) = read_ulog_samples(path, &options.ulog)?;
            return Ok((table, Some(report)));
        }
        ImportFormat::Ros2 => {
            let (table, report) = read_ros2_samples(path, &options.ros2)?;
            return Ok((table, Some(report)));
        }
    };
    interpret(columns, options).map(|t| (t, None))
}

fn interpret(c: Columns, options: &ImportOptions) -> Result<SampleTable, ImportError> {
    let n = c.len();
    if n == 0 {
        return Err(ImportError::Format { file: c.file.clone(), reason: "has no samples".into() });
    }
    // Every value must be finite.
    for (name, values) in &c.data {
        if let Some(i) = values.iter().position(|x| !x.is_finite()) {
            return Err(c.value_err(i, name, format!("{} is not finite", values[i])));
        }
    }
    let (_, t) = c.require(&["t", "t_s", "time"])?;
    let pos: Vec<&[f64]> = [["px", "x"], ["py", "y"], ["pz", "z"]]
        .iter()
        .map(|names| c.require(names).map(|(_, v)| v))
        .collect::<Result<_, _>>()?;
    const R_NAMES: [&str; 9] = ["r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33"];
    const Q_NAMES: [&str; 4] = ["qw", "qx", "qy", "qz"];
    let has_r = R_NAMES.iter().any(|k| c.data.contains_key(*k));
    let has_q = Q_NAMES.iter().any(|k| c.data.contains_key(*k));
    if !has_r && !has_q {
        return Err(ImportError::MissingColumn {
            file: c.file.clone(),
            column: "r11..r33 (rotation matrix, row-major) or qw, qx, qy, qz (quaternion)".into(),
            found: c.found(),
        });
    }
    let r_cols: Option<Vec<&[f64]>> = if has_r {
        Some(R_NAMES.iter().map(|k| c.require(&[k]).map(|(_, v)| v)).collect::<Result<_, _>>()?)
    } else {
        None
    };
    let q_cols: Option<Vec<&[f64]>> = if has_q {
        Some(Q_NAMES.iter().map(|k| c.require(&[k]).map(|(_, v)| v)).collect::<Result<_, _>>()?)
    } else {
        None
    };
    let vel: Vec<&[f64]> = ["vx", "vy", "vz", "wx", "wy", "wz"]
        .iter()
        .map(|k| c.require(&[k]).map(|(_, v)| v))
        .collect::<Result<_, _>>()?;
    let mut u_cols: Vec<&[f64]> = Vec::new();
    while let Some(v) = c.data.get(&format!("u{}", u_cols.len())) {
        u_cols.push(v);
    }
    if u_cols.is_empty() {
        return Err(ImportError::MissingColumn {
            file: c.file.clone(),
            column: "u0".into(),
            found: c.found(),
        });
    }
    let flight = match c.get_any(&["flight", "segment"]) {
        None => None,
        Some((name, v)) => {
            let mut labels = Vec::with_capacity(n);
            for (i, x) in v.iter().enumerate() {
                if x.fract() != 0.0 || x.abs() > 9.0e15 {
                    return Err(c.value_err(i, name, format!("{x} is not a whole number (flight label)")));
                }
                labels.push(*x as i64);
            }
            Some(labels)
        }
    };

    let tol = options.rotation_tolerance;
    let mut q = Vec::with_capacity(n);
    let mut zeta = Vec::with_capacity(n);
    let mut u = Vec::with_capacity(n);
    for i in 0..n {
        let from_q = match &q_cols {
            None => None,
            Some(qc) => {
                let quat = Quaternion::new(qc[0][i], qc[1][i], qc[2][i], qc[3][i]);
                let norm = quat.norm();
                if (norm - 1.0).abs() > tol {
                    return Err(c.value_err(
                        i,
                        "qw, qx, qy, qz",
                        format!("quaternion norm {norm} is not 1 within the rotation tolerance {tol:e}"),
                    ));
                }
                Some(UnitQuaternion::from_quaternion(quat).to_rotation_matrix().into_inner())
            }
        };
        let rot = match &r_cols {
            Some(rc) => {
                let r = Matrix3::from_fn(|a, b| rc[3 * a + b][i]);
                let e = orthonormality_error(&r);
                if e > tol || r.determinant() <= 0.0 {
                    return Err(c.value_err(
                        i,
                        "r11..r33",
                        format!(
                            "R is not a rotation: max |R^T R - I| = {e:e} (tolerance {tol:e}), det R = {}",
                            r.determinant()
                        ),
                    ));
                }
                if let Some(rq) = from_q {
                    let d = (r - rq).amax();
                    if d > tol.max(1e-9) * 4.0 {
                        return Err(c.value_err(
                            i,
                            "qw, qx, qy, qz",
                            format!("the quaternion disagrees with r11..r33 by {d:e} (max entry difference)"),
                        ));
                    }
                }
                r
            }
            None => from_q.unwrap_or_else(Matrix3::identity),
        };
        let rot = if orthonormality_error(&rot) > 1e-12 { project_to_so3(&rot).unwrap_or(rot) } else { rot };
        let p = Vector3::new(pos[0][i], pos[1][i], pos[2][i]);
        let mut v = Vector3::new(vel[0][i], vel[1][i], vel[2][i]);
        let mut w = Vector3::new(vel[3][i], vel[4][i], vel[5][i]);
        if options.velocity_frame == VelocityFrame::World {
            v = rot.transpose() * v;
            w = rot.transpose() * w;
        }
        q.push(coords_from_pose(&p, &rot));
        zeta.push(Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z));
        u.push(u_cols.iter().map(|col| col[i]).collect());
    }
    let t_s = t.to_vec();
    Ok(SampleTable { file: c.file, row_label: c.row_label, rows: c.rows, t_s, q, zeta, u, flight })
}

/// Reads the files (one flight each, or split by their `flight` column), forms windows and
/// validates the dataset. Flights are numbered from 0 in order of appearance.
pub fn import_files(
    paths: &[PathBuf],
    options: &ImportOptions,
) -> Result<(Dataset, ImportReport), ImportError> {
    let Some(first) = paths.first() else {
        return Err(ImportError::Windowing {
            file: PathBuf::from("<no input>"),
            reason: "no input files".into(),
        });
    };
    if options.windowing == Windowing::Fixed && options.steps.is_none() {
        return Err(ImportError::Windowing {
            file: first.clone(),
            reason: "fixed-length windows need the number of steps N".into(),
        });
    }
    if options.steps == Some(0) {
        return Err(ImportError::Windowing {
            file: first.clone(),
            reason: "the number of steps N must be at least 1".into(),
        });
    }
    let mut tables = Vec::with_capacity(paths.len());
    let mut report = ImportReport::default();
    for path in paths {
        let (table, ulog) = read_table(path, options)?;
        tables.push(table);
        if let Some(u) = ulog {
            report.warnings.extend(u.warnings.iter().map(|w| format!("{}: {w}", u.file.display())));
            report.ulog.push(u);
        }
    }
    let flights_of = |tables: &[SampleTable]| -> Vec<(usize, Vec<usize>)> {
        let mut flights = Vec::new();
        for (ti, table) in tables.iter().enumerate() {
            match &table.flight {
                None => flights.push((ti, (0..table.t_s.len()).collect())),
                Some(labels) => {
                    let mut order: Vec<i64> = Vec::new();
                    let mut groups: BTreeMap<i64, Vec<usize>> = BTreeMap::new();
                    for (i, l) in labels.iter().enumerate() {
                        let g = groups.entry(*l).or_default();
                        if g.is_empty() {
                            order.push(*l);
                        }
                        g.push(i);
                    }
                    for l in order {
                        flights.push((ti, groups.remove(&l).unwrap_or_default()));
                    }
                }
            }
        }
        flights
    };
    // Flights: (table, sample indices), in order of appearance.
    let flights = flights_of(&tables);
    report.samples = tables.iter().map(|t| t.t_s.len()).sum();
    // Times strictly increasing within each flight.
    for (ti, idx) in &flights {
        let tab = &tables[*ti];
        for pair in idx.windows(2) {
            if tab.t_s[pair[1]] <= tab.t_s[pair[0]] {
                return Err(ImportError::Value {
                    file: tab.file.clone(),
                    location: format!("{} {}", tab.row_label, tab.rows[pair[1]]),
                    column: "t".into(),
                    reason: format!(
                        "times must be strictly increasing within a flight: {} follows {} ({} {})",
                        tab.t_s[pair[1]], tab.t_s[pair[0]], tab.row_label, tab.rows[pair[0]]
                    ),
                });
            }
        }
    }
    // The one-step fits under both timings (before shifting: the fit shifts itself), then the
    // controls moved to the intervals they acted on.
    report.timing_check = timing_check(&tables, &flights, options.control_timing);
    if let Some(c) = report.timing_check
        && c.other_rms < TIMING_WARNING_RATIO * c.chosen_rms
    {
        report.warnings.push(format!(
            "the controls look like they follow the other timing: with --control-timing {} the one-step velocity \
             changes fit with an RMS residual of {:.3e}, {:.1}x smaller than with {} ({:.3e}, {} intervals); check \
             whether each logged control acts from its sample on or produced it",
            options.control_timing.other().name(),
            c.other_rms,
            c.chosen_rms / c.other_rms.max(f64::MIN_POSITIVE),
            options.control_timing.name(),
            c.chosen_rms,
            c.intervals
        ));
    }
    if options.control_timing == ControlTiming::ProducedSample {
        for (ti, idx) in &flights {
            shift_produced(&mut tables[*ti].u, idx);
        }
    }
    let input_dim = tables[0].u.first().map_or(0, Vec::len);
    for tab in &tables {
        let m = tab.u.first().map_or(0, Vec::len);
        if m != input_dim {
            return Err(ImportError::Format {
                file: tab.file.clone(),
                reason: format!("has {m} control columns, {} has {input_dim}", tables[0].file.display()),
            });
        }
    }
    let same = |a: &[f64], b: &[f64]| {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= options.control_tolerance * y.abs().max(1.0))
    };

    // Runs of constant control per flight, as (start, end) sample indices into the flight,
    // the run's steps ending at `end` (the first sample after the run, or the flight's last).
    let mut runs: Vec<Vec<(usize, usize)>> = Vec::with_capacity(flights.len());
    for (ti, idx) in &flights {
        let tab = &tables[*ti];
        let mut r = Vec::new();
        let mut a = 0;
        for k in 1..idx.len() {
            if !same(&tab.u[idx[k]], &tab.u[idx[a]]) {
                r.push((a, k));
                a = k;
            }
        }
        if idx.len() - 1 > a {
            r.push((a, idx.len() - 1));
        }
        runs.push(r);
    }
    let steps = match (options.windowing, options.steps) {
        (_, Some(n)) => n,
        (_, None) => {
            let mut counts: BTreeMap<usize, usize> = BTreeMap::new();
            for r in &runs {
                for (a, b) in r {
                    *counts.entry(b - a).or_default() += 1;
                }
            }
            // The most common hold length (the longer one on ties).
            match counts.iter().max_by_key(|(len, c)| (**c, **len)) {
                Some((len, _)) => *len,
                None => {
                    return Err(ImportError::Windowing {
                        file: first.clone(),
                        reason: "no flight has two samples: no window can be formed".into(),
                    });
                }
            }
        }
    };

    let mut windows = Vec::new();
    // Sums for the held-control residual: squared deviations from the window's control and
    // from the mean control, over every window interval.
    let mut held_sq = 0.0;
    let mut intervals_used: Vec<&[f64]> = Vec::new();
    for (fi, ((ti, idx), flight_runs)) in flights.iter().zip(&runs).enumerate() {
        let tab = &tables[*ti];
        let flight = u32::try_from(fi).unwrap_or(u32::MAX);
        let mut index = 0u32;
        let mut push = |a: usize, control: Vec<f64>, windows: &mut Vec<Window>| {
            let samples = &idx[a..=a + steps];
            let q: Vec<Vector12> = samples.iter().map(|&i| tab.q[i]).collect();
            windows.push(Window::from_world_samples(
                flight,
                index,
                samples.iter().map(|&i| tab.t_s[i]).collect(),
                &q,
                samples.iter().map(|&i| tab.zeta[i]).collect(),
                control,
            ));
            index += 1;
        };
        match options.windowing {
            Windowing::Holds => {
                for &(a, b) in flight_runs {
                    let h = b - a;
                    let count = h / steps;
                    if count == 0 {
                        report.dropped_holds += 1;
                    }
                    report.dropped_intervals += h - count * steps;
                    for j in 0..count {
                        let a = a + j * steps;
                        intervals_used.extend((a..a + steps).map(|k| tab.u[idx[k]].as_slice()));
                        push(a, tab.u[idx[a]].clone(), &mut windows);
                    }
                }
            }
            Windowing::Fixed => {
                let count = (idx.len() - 1) / steps;
                report.dropped_intervals += (idx.len() - 1) - count * steps;
                for j in 0..count {
                    let a = j * steps;
                    let acting: Vec<&[f64]> = (a..a + steps).map(|k| tab.u[idx[k]].as_slice()).collect();
                    intervals_used.extend(acting.iter().copied());
                    let varies = acting.iter().any(|c| !same(c, acting[0]));
                    if varies && options.window_control != WindowControl::Constant {
                        report.varying_control_windows += 1;
                        let control: Vec<f64> = match options.window_control {
                            WindowControl::Mean => (0..input_dim)
                                .map(|m| acting.iter().map(|c| c[m]).sum::<f64>() / steps as f64)
                                .collect(),
                            _ => acting[0].to_vec(),
                        };
                        held_sq += acting
                            .iter()
                            .map(|c| c.iter().zip(&control).map(|(x, y)| (x - y) * (x - y)).sum::<f64>())
                            .sum::<f64>();
                        push(a, control, &mut windows);
                        continue;
                    }
                    for k in a + 1..a + steps {
                        if !same(&tab.u[idx[k]], &tab.u[idx[a]]) {
                            let col = (0..input_dim)
                                .find(|&m| {
                                    (tab.u[idx[k]][m] - tab.u[idx[a]][m]).abs()
                                        > options.control_tolerance * tab.u[idx[a]][m].abs().max(1.0)
                                })
                                .unwrap_or(0);
                            return Err(ImportError::Value {
                                file: tab.file.clone(),
                                location: format!("{} {}", tab.row_label, tab.rows[idx[k]]),
                                column: format!("u{col}"),
                                reason: format!(
                                    "the control changes inside window {j} of flight {fi} (which starts at {} {}), \
                                     but a window needs one constant control; use hold windowing, another N, or \
                                     hold the window's first or mean control",
                                    tab.row_label, tab.rows[idx[a]]
                                ),
                            });
                        }
                    }
                    push(a, tab.u[idx[a]].clone(), &mut windows);
                }
            }
        }
    }
    // The held-control residual, relative to the controls' spread about their mean.
    if !intervals_used.is_empty() && input_dim > 0 {
        let n = intervals_used.len() as f64;
        let mean: Vec<f64> =
            (0..input_dim).map(|m| intervals_used.iter().map(|c| c[m]).sum::<f64>() / n).collect();
        let spread_sq: f64 = intervals_used
            .iter()
            .map(|c| c.iter().zip(&mean).map(|(x, y)| (x - y) * (x - y)).sum::<f64>())
            .sum();
        if spread_sq > 0.0 {
            let residual = (held_sq / spread_sq).sqrt();
            report.held_control_residual = Some(residual);
            if residual > HELD_CONTROL_WARNING {
                report.warnings.push(format!(
                    "the control varies within the windows: holding the {} control of each ({} of {} windows \
                     varied) loses {:.0}% of its variation (RMS about the held control over RMS about the mean); \
                     use fewer steps per window",
                    options.window_control.name(),
                    report.varying_control_windows,
                    windows.len(),
                    100.0 * residual
                ));
            }
        }
    }
    if windows.is_empty() {
        return Err(ImportError::Windowing {
            file: first.clone(),
            reason: format!("no window of N = {steps} steps could be formed"),
        });
    }
    let ds = Dataset { windows };
    let read_options = ReadOptions {
        expected_input_dim: options.expected_input_dim,
        rotation_tolerance: 1e-9,
        control_tolerance: options.control_tolerance,
        ..ReadOptions::default()
    };
    let label = if paths.len() == 1 {
        first.clone()
    } else {
        PathBuf::from(format!("{} (and {} more)", first.display(), paths.len() - 1))
    };
    ds.validate_as(&label, &read_options)?;
    report.flights = flights.len();
    report.windows = ds.len();
    report.steps = steps;
    report.input_dim = input_dim;
    Ok((ds, report))
}

/// Moves each control of a flight (sample indices `idx`) from the sample it produced to the
/// sample its interval starts at: `u[idx[k]] = u[idx[k + 1]]`; the last sample keeps the
/// control before it (it starts no interval).
fn shift_produced(u: &mut [Vec<f64>], idx: &[usize]) {
    for k in 0..idx.len().saturating_sub(1) {
        u[idx[k]] = u[idx[k + 1]].clone();
    }
    if idx.len() >= 2 {
        u[idx[idx.len() - 1]] = u[idx[idx.len() - 2]].clone();
    }
}

/// The RMS residual of the least-squares fit of `(zeta_(k+1) - zeta_k) / dt` over every
/// interval, per component, linear in `[c_k, R^T e3, w x v, w_i w_j, 1]` (the rigid body's
/// rate: control, gravity in the body frame, the transport and gyroscopic terms, each at the
/// interval's midpoint) with `c_k` the control acting on interval `k` under `timing` (`u_k`
/// applied from the sample, `u_(k+1)` produced). The columns are scaled to unit RMS.
fn one_step_rms(
    tables: &[SampleTable],
    flights: &[(usize, Vec<usize>)],
    timing: ControlTiming,
) -> Option<(f64, usize)> {
    let m = tables.first()?.u.first()?.len();
    let cols = m + 13;
    let mut rows: Vec<f64> = Vec::new();
    let mut targets: Vec<f64> = Vec::new();
    for (ti, idx) in flights {
        let tab = &tables[*ti];
        for k in 0..idx.len().saturating_sub(1) {
            let (a, b) = (idx[k], idx[k + 1]);
            let dt = tab.t_s[b] - tab.t_s[a];
            if dt <= 0.0 {
                continue;
            }
            let c = match timing {
                ControlTiming::AppliesFromSample => &tab.u[a],
                ControlTiming::ProducedSample => &tab.u[b],
            };
            if c.len() != m {
                return None;
            }
            let mid_z = (tab.zeta[a] + tab.zeta[b]) * 0.5;
            let v = Vector3::new(mid_z[0], mid_z[1], mid_z[2]);
            let w = Vector3::new(mid_z[3], mid_z[4], mid_z[5]);
            let wv = w.cross(&v);
            rows.extend_from_slice(c);
            // R^T e3 is the third row of R: q[9..12].
            for j in 9..12 {
                rows.push(0.5 * (tab.q[a][j] + tab.q[b][j]));
            }
            rows.extend_from_slice(&[wv.x, wv.y, wv.z]);
            rows.extend_from_slice(&[w.x * w.x, w.y * w.y, w.z * w.z, w.x * w.y, w.x * w.z, w.y * w.z, 1.0]);
            let d = (tab.zeta[b] - tab.zeta[a]) / dt;
            targets.extend(d.iter());
        }
    }
    let n = rows.len() / cols;
    if n < 4 * cols {
        return None;
    }
    let x = nalgebra::DMatrix::from_row_slice(n, cols, &rows);
    let y = nalgebra::DMatrix::from_row_slice(n, 6, &targets);
    let scale: Vec<f64> = (0..cols)
        .map(|j| {
            let s = (x.column(j).norm_squared() / n as f64).sqrt();
            if s > 0.0 { 1.0 / s } else { 0.0 }
        })
        .collect();
    let xs = nalgebra::DMatrix::from_fn(n, cols, |i, j| x[(i, j)] * scale[j]);
    // Each output component scaled to unit RMS too, so linear and angular rates weigh alike.
    let yscale: Vec<f64> = (0..6)
        .map(|j| {
            let s = (y.column(j).norm_squared() / n as f64).sqrt();
            if s > 0.0 { 1.0 / s } else { 0.0 }
        })
        .collect();
    let ys = nalgebra::DMatrix::from_fn(n, 6, |i, j| y[(i, j)] * yscale[j]);
    let svd = xs.clone().svd(true, true);
    let beta = svd.solve(&ys, 1e-10).ok()?;
    let r = &ys - &xs * beta;
    Some(((r.norm_squared() / (6 * n) as f64).sqrt(), n))
}

/// [`TimingCheck`] of `timing` against the other timing.
fn timing_check(
    tables: &[SampleTable],
    flights: &[(usize, Vec<usize>)],
    timing: ControlTiming,
) -> Option<TimingCheck> {
    let (chosen_rms, intervals) = one_step_rms(tables, flights, timing)?;
    let (other_rms, _) = one_step_rms(tables, flights, timing.other())?;
    Some(TimingCheck { chosen_rms, other_rms, intervals })
}

// ---------------------------------------------------------------------------------------
// CSV

fn read_csv(path: &Path) -> Result<Columns, ImportError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| ImportError::Io { file: path.to_path_buf(), source })?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let mut header: Option<Vec<String>> = None;
    let mut values: Vec<Vec<f64>> = Vec::new();
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        let trimmed = line.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = trimmed.split(',').map(str::trim).collect();
        match &header {
            None => {
                let names: Vec<String> = fields
                    .iter()
                    .map(|f| f.trim_matches('"').trim_matches('\'').trim().to_string())
                    .collect();
                let mut seen = std::collections::BTreeSet::new();
                for name in &names {
                    if name.is_empty() || !seen.insert(name.clone()) {
                        return Err(ImportError::Format {
                            file: path.to_path_buf(),
                            reason: format!(
                                "line {line_no}: the header has an empty or repeated column name `{name}`"
                            ),
                        });
                    }
                }
                values = vec![Vec::new(); names.len()];
                header = Some(names);
            }
            Some(names) => {
                if fields.len() != names.len() {
                    return Err(ImportError::Value {
                        file: path.to_path_buf(),
                        location: format!("line {line_no}"),
                        column: "*".into(),
                        reason: format!("has {} fields, the header has {}", fields.len(), names.len()),
                    });
                }
                for (j, f) in fields.iter().enumerate() {
                    let x: f64 = f.parse().map_err(|_| ImportError::Value {
                        file: path.to_path_buf(),
                        location: format!("line {line_no}"),
                        column: names[j].clone(),
                        reason: format!("`{f}` is not a number"),
                    })?;
                    values[j].push(x);
                }
                rows.push(line_no);
            }
        }
    }
    let Some(names) = header else {
        return Err(ImportError::Format {
            file: path.to_path_buf(),
            reason: "is empty: no header row".into(),
        });
    };
    Ok(Columns {
        file: path.to_path_buf(),
        row_label: "line",
        rows,
        data: names.into_iter().zip(values).collect(),
    })
}

// ---------------------------------------------------------------------------------------
// NPY / NPZ

/// An NPY array read as f64: its shape and values in C (row-major) order.
struct Array {
    shape: Vec<usize>,
    values: Vec<f64>,
}

/// The most values one array may hold (2^28, 2 GiB as f64): a header that claims more is
/// refused before anything is allocated for it.
const MAX_ARRAY_VALUES: u64 = 1 << 28;
/// The largest NPY file (or NPZ entry) read: the values at 8 bytes each, plus the header.
const MAX_NPY_BYTES: u64 = MAX_ARRAY_VALUES * 8 + (1 << 20);

/// The dtypes read (as a descr's kind and size): float64, float32 and the integer types.
fn supported_item_size(descr: &str) -> Option<u64> {
    let ty = descr.strip_prefix(['<', '>', '|', '=']).unwrap_or(descr);
    match ty {
        "f8" | "i8" | "u8" => Some(8),
        "f4" | "i4" | "u4" => Some(4),
        "i2" | "u2" => Some(2),
        "i1" | "u1" => Some(1),
        _ => None,
    }
}

/// The header dict of an NPY array: `descr`, `fortran_order` and `shape`.
struct NpyHeader {
    descr: String,
    shape: Vec<u64>,
}

/// Parses an NPY header, a Python dict literal such as
/// `{'descr': '<f8', 'fortran_order': False, 'shape': (3, 4), }`. Only what NumPy writes
/// is accepted: string, boolean and tuple-of-integer values, each key once.
fn parse_npy_dict(text: &str) -> Result<NpyHeader, String> {
    let s = text.as_bytes();
    let mut i = 0;
    let skip_ws = |i: &mut usize| {
        while *i < s.len() && s[*i].is_ascii_whitespace() {
            *i += 1;
        }
    };
    let expect = |i: &mut usize, c: u8| -> Result<(), String> {
        skip_ws(i);
        if s.get(*i) == Some(&c) {
            *i += 1;
            Ok(())
        } else {
            Err(format!("the header is not a dict literal: expected `{}` at byte {}", c as char, *i))
        }
    };
    let string = |i: &mut usize| -> Result<String, String> {
        skip_ws(i);
        let q = match s.get(*i) {
            Some(&q @ (b'\'' | b'"')) => q,
            _ => return Err(format!("the header is not a dict literal: expected a string at byte {}", *i)),
        };
        let start = *i + 1;
        let len = s[start..]
            .iter()
            .position(|&b| b == q || b == b'\\')
            .ok_or("the header has an unterminated string")?;
        if s[start + len] != q {
            return Err("the header has an escaped string (not written by NumPy)".into());
        }
        *i = start + len + 1;
        Ok(text[start..start + len].to_string())
    };
    expect(&mut i, b'{')?;
    let (mut descr, mut fortran, mut shape) = (None, None, None);
    loop {
        skip_ws(&mut i);
        if s.get(i) == Some(&b'}') {
            i += 1;
            break;
        }
        let key = string(&mut i)?;
        expect(&mut i, b':')?;
        skip_ws(&mut i);
        let duplicate = || format!("the header has the key `{key}` twice");
        match s.get(i) {
            Some(b'\'' | b'"') => {
                let v = string(&mut i)?;
                if key == "descr" && descr.replace(v).is_some() {
                    return Err(duplicate());
                }
            }
            Some(b'T' | b'F') => {
                let v = if text[i..].starts_with("True") {
                    true
                } else if text[i..].starts_with("False") {
                    false
                } else {
                    return Err(format!("the header has an unknown value at byte {i}"));
                };
                i += if v { 4 } else { 5 };
                if key == "fortran_order" && fortran.replace(v).is_some() {
                    return Err(duplicate());
                }
            }
            Some(b'(') => {
                i += 1;
                let mut dims = Vec::new();
                loop {
                    skip_ws(&mut i);
                    if s.get(i) == Some(&b')') {
                        i += 1;
                        break;
                    }
                    let start = i;
                    while i < s.len() && s[i].is_ascii_digit() {
                        i += 1;
                    }
                    let dim: u64 = text[start..i].parse().map_err(|_| {
                        let found: String = text[start..].chars().take(12).collect();
                        format!("the header's `{key}` holds `{found}`, not a tuple of dimensions")
                    })?;
                    dims.push(dim);
                    skip_ws(&mut i);
                    match s.get(i) {
                        Some(b',') => i += 1,
                        Some(b')') => {}
                        _ => return Err(format!("the header's `{key}` is not a tuple of dimensions")),
                    }
                }
                if key == "shape" && shape.replace(dims).is_some() {
                    return Err(duplicate());
                }
            }
            Some(b'[') if key == "descr" => {
                return Err(
                    "unsupported dtype (a structured array); use float64, float32 or an integer type".into(),
                );
            }
            _ => return Err(format!("the header has an unsupported value for `{key}` at byte {i}")),
        }
        skip_ws(&mut i);
        match s.get(i) {
            Some(b',') => i += 1,
            Some(b'}') => {}
            _ => return Err(format!("the header is not a dict literal: expected `,` or `}}` at byte {i}")),
        }
    }
    if !text[i..].trim().is_empty() {
        return Err("the header has text after its dict".into());
    }
    let missing = |k: &str| format!("the header has no `{k}`");
    let _fortran: bool = fortran.ok_or_else(|| missing("fortran_order"))?;
    Ok(NpyHeader {
        descr: descr.ok_or_else(|| missing("descr"))?,
        shape: shape.ok_or_else(|| missing("shape"))?,
    })
}

/// Checks an NPY array's header against the bytes that follow it, before npyz reads it:
/// the header length, a supported dtype, and a shape whose values fit the limit and the data
/// present (so that no claim in a header is ever allocated for).
fn check_npy(bytes: &[u8]) -> Result<(), String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("not an NPY array (no \\x93NUMPY magic)".into());
    }
    let (len, start) = match bytes[6] {
        1 => (u64::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10u64),
        2 | 3 if bytes.len() >= 12 => {
            (u64::from(u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]])), 12)
        }
        2 | 3 => return Err("truncated NPY header".into()),
        v => return Err(format!("unsupported NPY format version {v}")),
    };
    let total = bytes.len() as u64;
    let end = start + len;
    if end > total {
        return Err(format!("the header claims {len} bytes, but only {} follow the preamble", total - start));
    }
    // Both bounds are at most bytes.len(), so they fit usize.
    let text = std::str::from_utf8(&bytes[start as usize..end as usize])
        .map_err(|_| "the header is not UTF-8 text".to_string())?;
    let header = parse_npy_dict(text)?;
    let Some(item) = supported_item_size(&header.descr) else {
        return Err(format!("unsupported dtype {}; use float64, float32 or an integer type", header.descr));
    };
    let values = header.shape.iter().try_fold(1u64, |acc, &d| acc.checked_mul(d));
    let values = match values {
        Some(v) if v <= MAX_ARRAY_VALUES => v,
        _ => {
            return Err(format!(
                "its shape {:?} holds more than {MAX_ARRAY_VALUES} values, the most an array may hold",
                header.shape
            ));
        }
    };
    let need = values * item;
    let have = total - end;
    if need > have {
        return Err(format!(
            "truncated: its shape {:?} of {} needs {need} bytes of data, but {have} follow the header",
            header.shape, header.descr
        ));
    }
    Ok(())
}

fn read_npy(bytes: &[u8], file: &Path, name: &str) -> Result<Array, ImportError> {
    let bad = |reason: String| ImportError::Format {
        file: file.to_path_buf(),
        reason: format!("array `{name}`: {reason}"),
    };
    check_npy(bytes).map_err(|e| bad(format!("not a readable NPY array: {e}")))?;
    let npy = npyz::NpyFile::new(bytes).map_err(|e| bad(format!("not a readable NPY array: {e}")))?;
    let shape: Vec<usize> = npy.shape().iter().map(|&s| s as usize).collect();
    let order = npy.order();
    let dtype = npy.dtype().descr();
    macro_rules! try_types {
        ($npy:expr, $($t:ty),*) => {{
            let npy = $npy;
            $(
                let npy = match npy.try_data::<$t>() {
                    Ok(reader) => {
                        let v: Vec<$t> = reader.collect::<std::io::Result<_>>().map_err(|e| bad(format!("truncated or corrupt data: {e}")))?;
                        #[allow(clippy::unnecessary_cast)]
                        let v: Vec<f64> = v.into_iter().map(|x| x as f64).collect();
                        return finish(shape, order, v, &bad);
                    }
                    Err(npy) => npy,
                };
            )*
            drop(npy);
            Err(bad(format!("unsupported dtype {dtype}; use float64, float32 or an integer type")))
        }};
    }
    fn finish(
        shape: Vec<usize>,
        order: npyz::Order,
        values: Vec<f64>,
        bad: &dyn Fn(String) -> ImportError,
    ) -> Result<Array, ImportError> {
        let total = shape.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d));
        let Some(total) = total.filter(|&t| t == values.len()) else {
            return Err(bad(format!("holds {} values, but its shape is {shape:?}", values.len())));
        };
        if order == npyz::Order::Fortran && shape.len() > 1 {
            // Fortran order: the first index is fastest. Reorder to C order.
            let mut c = vec![0.0; total];
            let mut idx = vec![0usize; shape.len()];
            for &v in &values {
                let mut off = 0;
                for (d, &i) in idx.iter().enumerate() {
                    off = off * shape[d] + i;
                }
                c[off] = v;
                for d in 0..shape.len() {
                    idx[d] += 1;
                    if idx[d] < shape[d] {
                        break;
                    }
                    idx[d] = 0;
                }
            }
            return Ok(Array { shape, values: c });
        }
        Ok(Array { shape, values })
    }
    try_types!(npy, f64, f32, i64, i32, i16, i8, u64, u32, u16, u8)
}

fn read_npy_table(path: &Path, columns: Option<&[String]>) -> Result<Columns, ImportError> {
    let f = File::open(path).map_err(|source| ImportError::Io { file: path.to_path_buf(), source })?;
    let mut bytes = Vec::new();
    f.take(MAX_NPY_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|source| ImportError::Io { file: path.to_path_buf(), source })?;
    if bytes.len() as u64 > MAX_NPY_BYTES {
        return Err(ImportError::Format {
            file: path.to_path_buf(),
            reason: format!("is larger than {MAX_NPY_BYTES} bytes, the largest array read"),
        });
    }
    let a = read_npy(&bytes, path, "(the .npy file)")?;
    if a.shape.len() != 2 {
        return Err(ImportError::Format {
            file: path.to_path_buf(),
            reason: format!("must hold a 2-D array (samples x columns), got shape {:?}", a.shape),
        });
    }
    let (n, m) = (a.shape[0], a.shape[1]);
    let names: Vec<String> = match columns {
        Some(c) => c.to_vec(),
        None => {
            if m <= DEFAULT_NPY_COLUMNS.len() {
                return Err(ImportError::Format {
                    file: path.to_path_buf(),
                    reason: format!(
                        "has {m} columns; the default layout needs {} ({}) plus at least one control column, \
                         or name the columns",
                        DEFAULT_NPY_COLUMNS.len(),
                        DEFAULT_NPY_COLUMNS.join(",")
                    ),
                });
            }
            DEFAULT_NPY_COLUMNS
                .iter()
                .map(|s| s.to_string())
                .chain((0..m - DEFAULT_NPY_COLUMNS.len()).map(|k| format!("u{k}")))
                .collect()
        }
    };
    if names.len() != m {
        return Err(ImportError::Format {
            file: path.to_path_buf(),
            reason: format!("has {m} columns but {} column names were given", names.len()),
        });
    }
    let mut data = BTreeMap::new();
    for (j, name) in names.iter().enumerate() {
        if data.insert(name.clone(), (0..n).map(|i| a.values[i * m + j]).collect()).is_some() {
            return Err(ImportError::Format {
                file: path.to_path_buf(),
                reason: format!("column name `{name}` is given twice"),
            });
        }
    }
    Ok(Columns { file: path.to_path_buf(), row_label: "row", rows: (0..n).collect(), data })
}

fn read_npz(path: &Path) -> Result<Columns, ImportError> {
    let f = File::open(path).map_err(|source| ImportError::Io { file: path.to_path_buf(), source })?;
    let mut zip = zip::ZipArchive::new(BufReader::new(f)).map_err(|e| ImportError::Format {
        file: path.to_path_buf(),
        reason: format!("not a readable NPZ (zip) archive: {e}"),
    })?;
    let names: Vec<String> = zip
        .file_names()
        .filter_map(|n| n.ok().and_then(|n| n.strip_suffix(".npy").map(str::to_string)))
        .collect();
    let found = {
        let mut s = names.clone();
        s.sort();
        s.join(", ")
    };
    let missing = |column: &str| ImportError::MissingColumn {
        file: path.to_path_buf(),
        column: column.to_string(),
        found: found.clone(),
    };
    fn array<R: Read + Seek>(
        zip: &mut zip::ZipArchive<R>,
        path: &Path,
        name: &str,
    ) -> Result<Option<Array>, ImportError> {
        let entry = format!("{name}.npy");
        let mut file = match zip.by_name(&entry) {
            Ok(f) => f,
            Err(zip::result::ZipError::FileNotFound) => return Ok(None),
            Err(e) => {
                return Err(ImportError::Format {
                    file: path.to_path_buf(),
                    reason: format!("array `{name}`: cannot be read from the archive: {e}"),
                });
            }
        };
        let bad = |reason: String| ImportError::Format {
            file: path.to_path_buf(),
            reason: format!("array `{name}`: {reason}"),
        };
        if file.size() > MAX_NPY_BYTES {
            return Err(bad(format!(
                "its entry claims {} bytes, more than {MAX_NPY_BYTES}, the largest array read",
                file.size()
            )));
        }
        // Never more than the limit, whatever the entry claims (a deflate bomb).
        let mut bytes = Vec::new();
        (&mut file)
            .take(MAX_NPY_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| bad(format!("cannot be read from the archive: {e}")))?;
        if bytes.len() as u64 > MAX_NPY_BYTES {
            return Err(bad(format!("is larger than {MAX_NPY_BYTES} bytes, the largest array read")));
        }
        read_npy(&bytes, path, name).map(Some)
    }
    let t = array(&mut zip, path, "t")?.ok_or_else(|| missing("t"))?;
    let n = t.values.len();
    // Per-sample arrays (`t` of shape (n,)) or per-window ones (`t` of shape (W, S), S = N + 1
    // samples per window; every other array then starts with (W, S), the controls with (W,)).
    let per_window = match t.shape.as_slice() {
        [_] => None,
        [w, s] if *s >= 2 => Some((*w, *s)),
        _ => None,
    };
    let want_t = "(n,) per sample, or (W, N + 1) per window";
    let shape_err = |name: &str, shape: &[usize], want: &str| ImportError::Format {
        file: path.to_path_buf(),
        reason: format!("array `{name}` has shape {shape:?}, expected {want} (n = {n} samples, from `t`)"),
    };
    if t.shape.len() != 1 && per_window.is_none() {
        return Err(shape_err("t", &t.shape, want_t));
    }
    // The leading dimensions every per-sample array must have: [n] or [W, S].
    let lead: Vec<usize> = match per_window {
        None => vec![n],
        Some((w, s)) => vec![w, s],
    };
    let lead_text = if per_window.is_some() { "(W, N + 1" } else { "(n" };
    let mut data = BTreeMap::new();
    data.insert("t".to_string(), t.values);
    // (lead..., k) arrays, or (lead...) when k = 1; `R` may also be (lead..., 3, 3).
    let mut columns =
        |name: &str, cols: &[&str], data: &mut BTreeMap<String, Vec<f64>>| -> Result<bool, ImportError> {
            let Some(a) = array(&mut zip, path, name)? else { return Ok(false) };
            let k = cols.len();
            let ok = a.shape.len() >= lead.len() && a.shape[..lead.len()] == lead[..] && {
                let rest = &a.shape[lead.len()..];
                match rest {
                    [] => k == 1,
                    [c] => *c == k,
                    [3, 3] => k == 9,
                    _ => false,
                }
            };
            if !ok {
                let want = if k == 9 {
                    format!("{lead_text}, 3, 3) or {lead_text}, 9)")
                } else {
                    format!("{lead_text}, {k})")
                };
                return Err(shape_err(name, &a.shape, &want));
            }
            for (j, c) in cols.iter().enumerate() {
                data.insert(c.to_string(), (0..n).map(|i| a.values[i * k + j]).collect());
            }
            Ok(true)
        };
    if !columns("p", &["px", "py", "pz"], &mut data)? {
        return Err(missing("p"));
    }
    let has_r = columns("R", &["r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33"], &mut data)?;
    let has_wxyz = columns("quat_wxyz", &["qw", "qx", "qy", "qz"], &mut data)?;
    let has_xyzw = columns("quat_xyzw", &["qx", "qy", "qz", "qw"], &mut data)?;
    if has_wxyz && has_xyzw {
        return Err(ImportError::Format {
            file: path.to_path_buf(),
            reason: "has both `quat_wxyz` and `quat_xyzw`; keep one".into(),
        });
    }
    if !(has_r || has_wxyz || has_xyzw) {
        return Err(missing("R (or quat_wxyz / quat_xyzw)"));
    }
    if !columns("v", &["vx", "vy", "vz"], &mut data)? {
        return Err(missing("v"));
    }
    if !columns("w", &["wx", "wy", "wz"], &mut data)? {
        return Err(missing("w"));
    }
    let Some(u) = array(&mut zip, path, "u")? else { return Err(missing("u")) };
    match per_window {
        None => {
            let m = match u.shape.as_slice() {
                [rows] if *rows == n => 1,
                [rows, m] if *rows == n && *m >= 1 => *m,
                _ => return Err(shape_err("u", &u.shape, "(n, m) or (n,)")),
            };
            for j in 0..m {
                data.insert(format!("u{j}"), (0..n).map(|i| u.values[i * m + j]).collect());
            }
        }
        Some((w, s)) => {
            // (W, m): one control per window, on every sample of it; or (W, N + 1, m).
            let (m, per_sample) = match u.shape.as_slice() {
                [rows] if *rows == w => (1, false),
                [rows, m] if *rows == w && *m >= 1 => (*m, false),
                [rows, ss, m] if *rows == w && *ss == s && *m >= 1 => (*m, true),
                _ => return Err(shape_err("u", &u.shape, "(W, m), (W,) or (W, N + 1, m) per window")),
            };
            for j in 0..m {
                let col = (0..n)
                    .map(|i| if per_sample { u.values[i * m + j] } else { u.values[(i / s) * m + j] })
                    .collect();
                data.insert(format!("u{j}"), col);
            }
        }
    }
    match (array(&mut zip, path, "flight")?, per_window) {
        (Some(fl), None) => {
            if fl.shape != [n] {
                return Err(shape_err("flight", &fl.shape, "(n,)"));
            }
            data.insert("flight".to_string(), fl.values);
        }
        (Some(_), Some(_)) => {
            return Err(ImportError::Format {
                file: path.to_path_buf(),
                reason:
                    "per-window arrays (`t` of shape (W, N + 1)) take no `flight` array: each window is its \
                         own flight"
                        .into(),
            });
        }
        (None, Some((_, s))) => {
            data.insert("flight".to_string(), (0..n).map(|i| (i / s) as f64).collect());
        }
        (None, None) => {}
    }
    Ok(Columns { file: path.to_path_buf(), row_label: "row", rows: (0..n).collect(), data })
}
