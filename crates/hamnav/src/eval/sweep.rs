//! `hamnav eval --sweep KIND` (`cargo xtask eval --sweep wind|state-noise|lidar-noise|mass|data`):
//! robustness sweeps beyond the paper (issue 10). Every method row flies the same seeded worlds
//! of the evaluation's families (`configs/sweep.toml` names the evaluation config, the worlds
//! per family and the sizes) at every size of one disturbance, and the sweep writes
//! `sweep.csv` (one row per flight), `sweep.md` (success, collision and timeout rates and the
//! time to goal per size and method) and `sweep.png` / `.svg` (the same against the size).
//!
//! The rows: `governor-nominal` (the paper's margin, eq. pbf), `governor-robust` (the
//! conservative margin of `hamnav_control::RobustMargin` designed for `robust_force_bound_n`),
//! `direct` and `cbf-qp`. Every row uses the true model except in the `data` sweep, whose rows
//! use models trained (with `configs/train.toml`) on the first fraction of the training
//! flights. The sizes:
//!
//! - `wind`: the norm `w` (N) of a wind whose constant part, `0.7 w`, blows along a seeded
//!   horizontal direction per world, plus gusts of `0.3 w` standard deviation per axis (1 s time
//!   constant), the whole force clipped to `w` (`max_force_n`): at most `w` at every step;
//! - `state-noise`: the position noise `s` (m) of the state the navigator sees, with attitude
//!   `s` rad, velocity `2 s` m/s, angular velocity `2 s` rad/s;
//! - `lidar-noise`: the LiDAR's range noise standard deviation (m); the margin's
//!   `3 sigma` range allowance follows it;
//! - `mass`: a payload (kg) attached at the start, its inertia the body's scaled by the mass
//!   ratio;
//! - `data`: the fraction of the training flights.
//!
//! Deterministic: a flight is a function of its size, family, world and row, and rows are
//! written in a fixed order.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use hamnav_hamiltonian::{Dataset, DatasetMeta, NeuralHamiltonian};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::config::{EvalConfig, MethodRow, world_scenario};
use super::flight::{Models, fly_scenario, seed_of};
use super::table::write_atomic;
use super::table::{Row, Timing, quantile, wilson_95};
use crate::navigate::{
    MarginChoice, MethodChoice, ModelChoice, PayloadConfig, RobotChoice, ScenarioConfig, StateNoiseConfig,
    WindConfig,
};
use crate::overrides::Override;
use crate::train::{RunOutcome, TrainRun, is_finished_run, run_training, test_path_for};
use hamnav_runs::{Figure, Panel, Series};

/// What a sweep varies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SweepKind {
    /// The wind's norm, N.
    Wind,
    /// The state estimate's position noise, m (the rest scaled with it).
    StateNoise,
    /// The LiDAR's range noise, m.
    LidarNoise,
    /// A payload's mass, kg.
    Mass,
    /// The fraction of the training flights the learned model saw.
    Data,
}

/// Every sweep kind, in the report's order.
pub const SWEEP_KINDS: [SweepKind; 5] =
    [SweepKind::Wind, SweepKind::StateNoise, SweepKind::LidarNoise, SweepKind::Mass, SweepKind::Data];

impl SweepKind {
    /// The name on the command line and in the outputs.
    pub fn name(self) -> &'static str {
        match self {
            Self::Wind => "wind",
            Self::StateNoise => "state-noise",
            Self::LidarNoise => "lidar-noise",
            Self::Mass => "mass",
            Self::Data => "data",
        }
    }

    /// The size's axis label.
    pub fn size_label(self) -> &'static str {
        match self {
            Self::Wind => "wind norm (N)",
            Self::StateNoise => "position noise std (m)",
            Self::LidarNoise => "LiDAR range noise std (m)",
            Self::Mass => "payload (kg)",
            Self::Data => "fraction of the training flights",
        }
    }
}

/// `configs/sweep.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepConfig {
    /// The evaluation config whose families and seed the sweeps fly (relative to this file).
    pub eval: PathBuf,
    /// Worlds per family (`--worlds` overrides).
    pub worlds: usize,
    /// The design bound of the `governor-robust` rows, N.
    pub robust_force_bound_n: f64,
    /// Wind norms, N.
    pub wind_n: Vec<f64>,
    /// Position noise standard deviations, m.
    pub state_noise_m: Vec<f64>,
    /// LiDAR range noise standard deviations, m.
    pub lidar_noise_m: Vec<f64>,
    /// Payload masses, kg.
    pub payload_kg: Vec<f64>,
    /// Fractions of the training flights, in (0, 1].
    pub data_fractions: Vec<f64>,
    /// The file, for error messages and relative paths.
    #[serde(skip)]
    pub source: PathBuf,
}

impl SweepConfig {
    /// Reads and checks a sweep config.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Self> {
        let mut c: Self =
            toml::from_str(text).with_context(|| format!("{}: invalid sweep config", file.display()))?;
        c.source = file.to_path_buf();
        c.validate().with_context(|| format!("{}: invalid sweep config", file.display()))?;
        Ok(c)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if self.worlds == 0 {
            bail!("`worlds` = 0: must be at least 1");
        }
        let b = self.robust_force_bound_n;
        if !(b.is_finite() && b > 0.0) {
            bail!("`robust_force_bound_n` = {b}: must be finite and > 0");
        }
        for (field, sizes) in [
            ("wind_n", &self.wind_n),
            ("state_noise_m", &self.state_noise_m),
            ("lidar_noise_m", &self.lidar_noise_m),
            ("payload_kg", &self.payload_kg),
        ] {
            if sizes.is_empty() {
                bail!("`{field}` is empty: list at least one size");
            }
            if let Some(x) = sizes.iter().find(|x| !(x.is_finite() && **x >= 0.0)) {
                bail!("`{field}` = {sizes:?}: every size must be finite and >= 0 (found {x})");
            }
        }
        if self.data_fractions.is_empty() {
            bail!("`data_fractions` is empty: list at least one fraction");
        }
        if let Some(x) = self.data_fractions.iter().find(|x| !(x.is_finite() && **x > 0.0 && **x <= 1.0)) {
            bail!(
                "`data_fractions` = {:?}: every fraction must be in (0, 1] (found {x})",
                self.data_fractions
            );
        }
        Ok(())
    }

    /// The sizes of `kind`.
    pub fn sizes(&self, kind: SweepKind) -> &[f64] {
        match kind {
            SweepKind::Wind => &self.wind_n,
            SweepKind::StateNoise => &self.state_noise_m,
            SweepKind::LidarNoise => &self.lidar_noise_m,
            SweepKind::Mass => &self.payload_kg,
            SweepKind::Data => &self.data_fractions,
        }
    }

    fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.source.parent().map_or_else(|| p.to_path_buf(), |d| d.join(p))
        }
    }
}

/// A method row of a sweep.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SweepRow {
    /// The name in the outputs.
    pub name: &'static str,
    /// The safety method.
    pub method: MethodChoice,
    /// Whether the governor uses the robust margin.
    pub robust: bool,
}

/// The rows every sweep flies, in order.
pub const SWEEP_ROWS: [SweepRow; 4] = [
    SweepRow { name: "governor-nominal", method: MethodChoice::Governor, robust: false },
    SweepRow { name: "governor-robust", method: MethodChoice::Governor, robust: true },
    SweepRow { name: "direct", method: MethodChoice::Direct, robust: false },
    SweepRow { name: "cbf-qp", method: MethodChoice::CbfQp, robust: false },
];

/// One flight of a sweep.
#[derive(Clone, Copy, Debug)]
struct SweepFlight {
    size: usize,
    family: usize,
    world: usize,
    row: SweepRow,
}

/// One row of `sweep.csv`: the disturbance and the flight's evaluation row (the columns of
/// `eval.csv`, the timing columns empty).
#[derive(Clone, Debug, PartialEq)]
pub struct SweepRecord {
    /// The sweep.
    pub kind: String,
    /// The disturbance's size.
    pub size: f64,
    /// The flight; its `method` is the sweep's row (`governor-nominal`, `governor-robust`,
    /// `direct`, `cbf-qp`), its `model` `true`, or `learned` in the `data` sweep.
    pub flight: Row,
}

/// The header of `sweep.csv`: `kind,size,` and the columns of `eval.csv`.
fn header() -> String {
    format!("kind,size,{}", super::table::header())
}

impl SweepRecord {
    fn to_csv(&self) -> String {
        format!("{},{},{}", self.kind, self.size, self.flight.to_csv())
    }

    fn from_csv(line: &str, file: &Path, number: usize) -> Result<Self> {
        let at = format!("{} line {number}", file.display());
        let mut f = line.splitn(3, ',');
        let (Some(kind), Some(size), Some(rest)) = (f.next(), f.next(), f.next()) else {
            bail!("{at}: fewer than 3 fields ({})", header());
        };
        let size = size.parse().with_context(|| format!("{at}: `size` = {size:?} is not a number"))?;
        Ok(Self { kind: kind.into(), size, flight: Row::from_csv(rest, &at)? })
    }
}

/// Reads a `sweep.csv`.
pub fn read_sweep(path: &Path) -> Result<Vec<SweepRecord>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header = header();
    if lines.next() != Some(header.as_str()) {
        bail!(
            "{}: not a sweep table of this hamnav (its first line is not `{header}`; a sweep written \
             before the sweep rows carried every column of eval.csv must be run again)",
            path.display()
        );
    }
    lines.enumerate().map(|(i, l)| SweepRecord::from_csv(l, path, i + 2)).collect()
}

/// The scenario of one flight: the world's, with the size of the disturbance and the row's
/// margin applied.
fn flight_scenario(
    sweep: &SweepConfig,
    eval: &EvalConfig,
    kind: SweepKind,
    flight: &SweepFlight,
) -> Result<ScenarioConfig> {
    let family = &eval.families[flight.family];
    let mut s = world_scenario(eval, family, flight.world)?;
    let size = sweep.sizes(kind)[flight.size];
    let seed = seed_of(eval, flight.world);
    s.disturbance.seed = seed;
    match kind {
        SweepKind::Wind if size > 0.0 => {
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0077_1dd5);
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            s.disturbance.wind = Some(WindConfig {
                force_n: [0.7 * size * a.cos(), 0.7 * size * a.sin(), 0.0],
                gust_std_n: 0.3 * size,
                gust_time_constant_s: 1.0,
                max_force_n: Some(size),
            });
        }
        SweepKind::StateNoise if size > 0.0 => {
            s.disturbance.state_noise = Some(StateNoiseConfig {
                position_std_m: size,
                attitude_std_rad: size,
                velocity_std_m_s: 2.0 * size,
                angular_velocity_std_rad_s: 2.0 * size,
            });
        }
        SweepKind::LidarNoise => {
            s.lidar.range_noise_std_m = size;
            s.lidar.seed = seed;
        }
        SweepKind::Mass if size > 0.0 => {
            let robot = hamnav_sim::Multirotor::from_urdf_file(s.resolve(&s.robot))
                .with_context(|| format!("{}: `robot`", s.source.display()))?;
            let body = robot.rigid_body();
            let ratio = size / body.mass_kg();
            let j = body.inertia_kg_m2();
            s.disturbance.payload = Some(PayloadConfig {
                time_s: 0.0,
                mass_kg: size,
                inertia_kg_m2: [j[(0, 0)] * ratio, j[(1, 1)] * ratio, j[(2, 2)] * ratio],
            });
        }
        _ => {}
    }
    if flight.row.robust {
        s.safety.margin = MarginChoice::Robust { force_bound_n: sweep.robust_force_bound_n };
    }
    s.name = format!("{}-{}-{}", s.name, kind.name(), flight.size);
    s.validate().with_context(|| format!("sweep {} size {size}: invalid scenario", kind.name()))?;
    Ok(s)
}

/// Trains (or reuses) the models of the `data` sweep: one per fraction, on the first
/// `ceil(fraction x flights)` training flights, tested on the full test set.
fn data_models(sweep: &SweepConfig, out: &Path, quiet: bool) -> Result<Vec<NeuralHamiltonian>> {
    let data = crate::ensure::default_dataset(RobotChoice::ScenarioRobot, |data| {
        format!("sweep data: no {}: generating the default dataset first", data.display())
    })?;
    let full = Dataset::read(&data).with_context(|| format!("reading {}", data.display()))?;
    let ids = full.flight_ids();
    let test = test_path_for(&data);
    let mut models = Vec::new();
    for &fraction in &sweep.data_fractions {
        let keep = ((fraction * ids.len() as f64).ceil() as usize).clamp(1, ids.len());
        let dir = out.join(format!("model-{keep}-of-{}", ids.len()));
        if !is_finished_run(&dir) {
            let keep_ids: std::collections::BTreeSet<u32> = ids[..keep].iter().copied().collect();
            let subset = Dataset {
                windows: full.windows.iter().filter(|w| keep_ids.contains(&w.flight)).cloned().collect(),
            };
            std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
            let file = out.join(format!("train-{keep}-of-{}.mcap", ids.len()));
            let meta = DatasetMeta {
                robot: "hexarotor".into(),
                split: "train".into(),
                source: format!(
                    "hamnav eval --sweep data: the first {keep} of the {} flights of {}",
                    ids.len(),
                    data.display()
                ),
                seed: None,
                config: String::new(),
                extra: Default::default(),
            };
            subset.write(&file, &meta).with_context(|| format!("writing {}", file.display()))?;
            let run = TrainRun {
                data: file,
                test_data: Some(test.clone()),
                out: dir.clone(),
                resume: dir.join(hamnav_hamiltonian::CHECKPOINT_JSON).exists(),
                quiet,
                ..TrainRun::default()
            };
            match run_training(&run, crate::shared::stop_flag())? {
                RunOutcome::Finished(m) => eprintln!(
                    "sweep data: trained on {keep} of {} flights ({} iterations, {:.1} s) into {}",
                    ids.len(),
                    m.iterations,
                    m.wall_s,
                    dir.display()
                ),
                other => bail!("training on {keep} of {} flights did not finish: {other:?}", ids.len()),
            }
        }
        models.push(NeuralHamiltonian::load(&dir).with_context(|| format!("loading {}", dir.display()))?);
    }
    Ok(models)
}

/// Runs sweep `kind` of `sweep` into `out` (`sweep.csv`, `sweep.md`, `sweep.png`); returns a
/// sentence about it.
pub fn run_sweep(
    sweep: &SweepConfig,
    kind: SweepKind,
    out: &Path,
    threads: Option<usize>,
    quiet: bool,
) -> Result<String> {
    let started = std::time::Instant::now();
    let eval_path = sweep.resolve(&sweep.eval);
    let mut eval = EvalConfig::from_file(&eval_path)?;
    eval.set_worlds(sweep.worlds);
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let learned: Vec<Models> = if kind == SweepKind::Data {
        data_models(sweep, out, quiet)?.into_iter().map(|m| Models { learned: Some(m) }).collect()
    } else {
        Vec::new()
    };
    let mut flights = Vec::new();
    for size in 0..sweep.sizes(kind).len() {
        for family in 0..eval.families.len() {
            for world in 0..sweep.worlds {
                for row in SWEEP_ROWS {
                    flights.push(SweepFlight { size, family, world, row });
                }
            }
        }
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .context("cannot start the flight threads")?;
    let no_models = Models { learned: None };
    let records: Vec<Result<SweepRecord>> = pool.install(|| {
        flights
            .par_iter()
            .map(|f| {
                let scenario = flight_scenario(sweep, &eval, kind, f)?;
                let model = if kind == SweepKind::Data { ModelChoice::Learned } else { ModelChoice::True };
                let row = MethodRow { method: f.row.method, model };
                let models = if kind == SweepKind::Data { &learned[f.size] } else { &no_models };
                let result = fly_scenario(&scenario, row, models)?;
                let flight = Row::from_summary(
                    &eval.families[f.family].name,
                    seed_of(&eval, f.world),
                    f.row.name,
                    model.name(),
                    &result.summary,
                    Timing::Off,
                );
                Ok(SweepRecord { kind: kind.name().into(), size: sweep.sizes(kind)[f.size], flight })
            })
            .collect()
    });
    let records: Vec<SweepRecord> = records.into_iter().collect::<Result<_>>()?;
    let resolved = toml::to_string(sweep).context("serializing the sweep config")?;
    write_atomic(&out.join("sweep.config.toml"), resolved.as_bytes())?;
    let mut csv = format!("{}\n", header());
    for r in &records {
        let _ = writeln!(csv, "{}", r.to_csv());
    }
    write_atomic(&out.join("sweep.csv"), csv.as_bytes())?;
    let plot = sweep_figure(kind, &records)?.save(&out.join("sweep"))?;
    let md = format!(
        "# Sweep: {}\n\n{} flights ({} sizes x {} worlds in {} families x {} rows, seed {}) from `{}` in {:.1} min \
         wall on {} threads. Plot: `{}`.\n\n{}",
        kind.name(),
        records.len(),
        sweep.sizes(kind).len(),
        sweep.worlds,
        eval.families.len(),
        SWEEP_ROWS.len(),
        eval.seed,
        sweep.source.display(),
        started.elapsed().as_secs_f64() / 60.0,
        pool.current_num_threads(),
        plot.0.display(),
        sweep_markdown(kind, &records, sweep.robust_force_bound_n)?
    );
    write_atomic(&out.join("sweep.md"), md.as_bytes())?;
    Ok(format!(
        "sweep {}: {} flights in {:.1} min into {} (sweep.csv, sweep.md, sweep.png)",
        kind.name(),
        records.len(),
        started.elapsed().as_secs_f64() / 60.0,
        out.display()
    ))
}

/// Per size and row: (flights, reached, collisions, timeouts, median time to goal).
struct Cell {
    n: usize,
    reached: usize,
    collisions: usize,
    timeouts: usize,
    /// The other statuses (e.g. `controller_error`) and their counts.
    others: std::collections::BTreeMap<String, usize>,
    median_time_s: Option<f64>,
    min_clearance_m: f64,
}

fn sizes_of(records: &[SweepRecord]) -> Vec<f64> {
    let mut sizes: Vec<f64> = records.iter().map(|r| r.size).collect();
    sizes.sort_by(f64::total_cmp);
    sizes.dedup();
    sizes
}

fn cell(records: &[SweepRecord], size: f64, method: &str) -> Result<Cell> {
    let sel: Vec<&SweepRecord> =
        records.iter().filter(|r| r.size == size && r.flight.method == method).collect();
    let times: Vec<f64> = sel.iter().filter_map(|r| r.flight.time_to_goal_s).collect();
    Ok(Cell {
        n: sel.len(),
        reached: sel.iter().filter(|r| r.flight.status == "reached").count(),
        collisions: sel.iter().filter(|r| r.flight.status == "collision").count(),
        timeouts: sel.iter().filter(|r| r.flight.status == "timeout").count(),
        others: sel
            .iter()
            .filter(|r| !["reached", "collision", "timeout"].contains(&r.flight.status.as_str()))
            .fold(std::collections::BTreeMap::new(), |mut m, r| {
                *m.entry(r.flight.status.clone()).or_insert(0) += 1;
                m
            }),
        median_time_s: if times.is_empty() { None } else { Some(quantile(&times, 0.5)?) },
        min_clearance_m: sel.iter().map(|r| r.flight.min_clearance_m).fold(f64::INFINITY, f64::min),
    })
}

fn rate(k: usize, n: usize) -> String {
    if n == 0 {
        return "-".into();
    }
    let (lo, hi) = wilson_95(k, n);
    format!("{:.0}% ({k}/{n}; {:.0}-{:.0})", 100.0 * k as f64 / n as f64, 100.0 * lo, 100.0 * hi)
}

/// The sweep's table (per size and row), and what it shows about the two margins.
pub fn sweep_markdown(kind: SweepKind, records: &[SweepRecord], design_bound_n: f64) -> Result<String> {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| {} | method | success | collision | timeout | other | median time to goal | least clearance | premise violated: distance / hold / actuation (flights) |\n|---|---|---|---|---|---|---|---|---|",
        kind.size_label()
    );
    for size in sizes_of(records) {
        for row in SWEEP_ROWS {
            let c = cell(records, size, row.name)?;
            if c.n == 0 {
                continue;
            }
            let others = if c.others.is_empty() {
                "-".to_string()
            } else {
                c.others.iter().map(|(k, v)| format!("{v} {k}")).collect::<Vec<_>>().join(", ")
            };
            let sel: Vec<&SweepRecord> =
                records.iter().filter(|r| r.size == size && r.flight.method == row.name).collect();
            let with = |f: &dyn Fn(&SweepRecord) -> u64| sel.iter().filter(|r| f(r) > 0).count();
            let premises = format!(
                "{} / {} / {}",
                with(&|r| r.flight.distance_premise_steps),
                with(&|r| r.flight.hold_premise_steps),
                with(&|r| r.flight.actuation_premise_steps)
            );
            let _ = writeln!(
                s,
                "| {size} | {} | {} | {} | {} | {others} | {} | {:.3} m | {premises} |",
                row.name,
                rate(c.reached, c.n),
                rate(c.collisions, c.n),
                rate(c.timeouts, c.n),
                c.median_time_s.map_or("-".into(), |t| format!("{t:.1} s")),
                c.min_clearance_m
            );
        }
    }
    // What the sweep shows about the two margins: collisions of each, and the robust margin's
    // cost in time to goal over the worlds both reached.
    let _ = writeln!(s);
    let within: Vec<&SweepRecord> = records
        .iter()
        .filter(|r| kind != SweepKind::Wind || r.size <= design_bound_n * (1.0 + 1e-12))
        .collect();
    let count = |m: &str, rs: &[&SweepRecord]| -> (usize, usize) {
        let sel: Vec<_> = rs.iter().filter(|r| r.flight.method == m).collect();
        (sel.iter().filter(|r| r.flight.status == "collision").count(), sel.len())
    };
    let (rc, rn) = count("governor-robust", &within);
    let (nc, nn) = count("governor-nominal", &within);
    let scope = if kind == SweepKind::Wind {
        format!("up to its design bound ({design_bound_n} N)")
    } else {
        format!("(designed for a {design_bound_n} N force; this sweep is outside that assumption)")
    };
    let _ = writeln!(
        s,
        "Collisions {scope}: governor-robust {rc} of {rn} flights, governor-nominal {nc} of {nn}."
    );
    let mut ratios = Vec::new();
    for r in records.iter().filter(|r| r.flight.method == "governor-robust") {
        let nominal = records.iter().find(|o| {
            o.flight.method == "governor-nominal"
                && o.size == r.size
                && o.flight.family == r.flight.family
                && o.flight.seed == r.flight.seed
        });
        if let (Some(t_r), Some(t_n)) =
            (r.flight.time_to_goal_s, nominal.and_then(|o| o.flight.time_to_goal_s))
        {
            ratios.push(t_r / t_n);
        }
    }
    if !ratios.is_empty() {
        let _ = writeln!(
            s,
            "Time to goal, robust over nominal, on the {} flights both reached: median {:.2}x (quartiles {:.2}-{:.2}).",
            ratios.len(),
            quantile(&ratios, 0.5)?,
            quantile(&ratios, 0.25)?,
            quantile(&ratios, 0.75)?
        );
    }
    let beyond: Vec<&SweepRecord> = records
        .iter()
        .filter(|r| kind == SweepKind::Wind && r.size > design_bound_n * (1.0 + 1e-12))
        .collect();
    if !beyond.is_empty() {
        let (rc, rn) = count("governor-robust", &beyond);
        let (nc, nn) = count("governor-nominal", &beyond);
        let _ = writeln!(
            s,
            "Beyond the design bound: governor-robust {rc} collisions of {rn} flights, governor-nominal {nc} of {nn}."
        );
    }
    Ok(s)
}

/// Success rate, collision rate and median time to goal against the size, one series per row.
pub fn sweep_figure(kind: SweepKind, records: &[SweepRecord]) -> Result<Figure> {
    let sizes = sizes_of(records);
    let mut panels = vec![
        Panel {
            title: format!("{}: success rate", kind.name()),
            x_label: kind.size_label().into(),
            y_label: "reached (fraction)".into(),
            y_range: Some((0.0, 1.02)),
            ..Default::default()
        },
        Panel {
            title: format!("{}: collision rate", kind.name()),
            x_label: kind.size_label().into(),
            y_label: "collisions (fraction)".into(),
            y_range: Some((0.0, 1.02)),
            ..Default::default()
        },
        Panel {
            title: format!("{}: median time to goal", kind.name()),
            x_label: kind.size_label().into(),
            y_label: "time to goal (s)".into(),
            ..Default::default()
        },
    ];
    for (k, row) in SWEEP_ROWS.iter().enumerate() {
        let mut success = Vec::new();
        let mut collision = Vec::new();
        let mut time = Vec::new();
        for &size in &sizes {
            let c = cell(records, size, row.name)?;
            if c.n == 0 {
                continue;
            }
            success.push((size, c.reached as f64 / c.n as f64));
            collision.push((size, c.collisions as f64 / c.n as f64));
            if let Some(t) = c.median_time_s {
                time.push((size, t));
            }
        }
        panels[0].series.push(Series::cycled(row.name, k, success));
        panels[1].series.push(Series::cycled(row.name, k, collision));
        panels[2].series.push(Series::cycled(row.name, k, time));
    }
    Ok(Figure::new(panels, 3))
}

/// Reads `configs/sweep.toml` (or `path`) with `overrides` applied.
pub fn read_sweep_config(path: Option<&Path>, overrides: &[Override]) -> Result<SweepConfig> {
    let file = match path {
        Some(p) => p.to_path_buf(),
        None => crate::shared::default_config("configs/sweep.toml")?,
    };
    SweepConfig::from_toml_str(&crate::overrides::read(&file, overrides)?, &file)
}
