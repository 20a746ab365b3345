//! The Monte Carlo evaluation of `hamnav eval` (`cargo xtask eval`). Every method row
//! (`governor-learned`, `governor-true`, `direct`, `cbf-qp`, ...) flies the same seeded worlds
//! of every family (`configs/eval.toml`) with the same sensing, planning, physics and safety
//! check (the navigation loop of sections 4 and 5), flights in parallel. It writes `eval.csv`
//! (one row per flight) and `eval.md` (rates with 95% Wilson intervals, time to goal, least
//! clearance).
//!
//! Deterministic: a flight is a pure function of its family, seed and method, and the rows are
//! written in a fixed order, so with `--timing off` the same config gives the same bytes for any
//! thread count and any sharding (the timing columns are measurements and differ from run to
//! run). Interrupted runs resume from `eval.partial.csv`, one line per finished flight.
//! `--shard K/N` flies every N-th flight from the K-th; `--merge DIR...` merges shard folders
//! into what one unsharded run writes.

mod config;
mod flight;
mod sweep;
mod table;

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, bail};
use hamnav_hamiltonian::NeuralHamiltonian;
use rayon::prelude::*;

pub use config::{EvalConfig, Family, FamilyKind, MethodRow, check_world, world_scenario};
pub use flight::{Flight, Models, flights, fly, fly_scenario, seed_of};
pub use sweep::{
    SWEEP_KINDS, SWEEP_ROWS, SweepConfig, SweepKind, SweepRecord, SweepRow, read_sweep, read_sweep_config,
    run_sweep, sweep_figure, sweep_markdown,
};
use table::write_atomic;
pub use table::{Row, Timing, csv_text, quantile, read_rows, summary_markdown, wilson_95};

use crate::navigate::ModelChoice;

/// Parses `K/N` (1 <= K <= N).
pub fn parse_shard(text: &str) -> Result<(usize, usize)> {
    let bad = || format!("`--shard` = {text:?}: expected K/N with 1 <= K <= N, e.g. 1/4");
    let (k, n) = text.split_once('/').with_context(bad)?;
    let (k, n): (usize, usize) = (k.trim().parse().with_context(bad)?, n.trim().parse().with_context(bad)?);
    if k == 0 || n == 0 || k > n {
        bail!(bad());
    }
    Ok((k, n))
}

const PARTIAL: &str = "eval.partial.csv";
/// How the last invocation that finished the evaluation in a folder ran (wall and CPU time,
/// threads, load): measured, so not part of the deterministic outputs.
pub const RUN_RECORD: &str = "eval.run.json";

/// `eval.run.json`: how the invocation that finished an evaluation ran.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct RunRecord {
    /// Flights in `eval.csv`.
    pub flights: usize,
    /// Flights flown by this invocation (the rest were resumed from an earlier one).
    pub flown_now: usize,
    /// The shard, `K/N`, if one.
    pub shard: Option<String>,
    /// Flight threads.
    pub threads: usize,
    /// Wall time of this invocation, s.
    pub wall_s: f64,
    /// CPU time of this invocation over every thread, s (NaN where not measurable).
    pub process_cpu_s: f64,
    /// The 1-, 5- and 15-minute load averages when it started (`/proc/loadavg`; other jobs
    /// sharing the cores show here).
    pub load_average_start: Option<[f64; 3]>,
    /// The load averages when it finished.
    pub load_average_end: Option<[f64; 3]>,
    /// When it finished, seconds since the Unix epoch.
    pub finished_unix_s: u64,
}

/// The load averages of `/proc/loadavg`, where there is one.
pub fn load_average() -> Option<[f64; 3]> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut it = text.split_whitespace().map(|w| w.parse::<f64>().ok());
    Some([it.next()??, it.next()??, it.next()??])
}
const CONFIG_COPY: &str = "eval.config.toml";

/// The resolved evaluation (the config with the command line applied), as written next to the
/// outputs so that a resumed or merged run can check it is the same evaluation.
fn resolved_text(config: &EvalConfig, timing: Timing) -> Result<String> {
    let mut text = toml::to_string(config).context("serializing the evaluation config")?;
    text.push_str(&format!("# timing = {timing:?}\n"));
    Ok(text)
}

/// Sorts rows into the canonical order of the config (family, seed, method row).
fn canonical(config: &EvalConfig, rows: &mut [Row]) -> Result<()> {
    let families: BTreeMap<&str, usize> =
        config.families.iter().enumerate().map(|(i, f)| (f.name.as_str(), i)).collect();
    let methods = config.method_rows()?;
    let method_index = |r: &Row| {
        methods
            .iter()
            .position(|m| m.method.name() == r.method && m.model.name() == r.model)
            .unwrap_or(usize::MAX)
    };
    rows.sort_by_key(|r| {
        (families.get(r.family.as_str()).copied().unwrap_or(usize::MAX), r.seed, method_index(r))
    });
    Ok(())
}

/// The note under the table of a quadrotor evaluation with `cbf-qp` rows.
const QUADROTOR_CBF_CAVEAT: &str = "\n(*) The quadrotor's `cbf-qp` is not a safety filter: its position barrier has \
relative degree 2 only along the thrust axis (the inputs are the collective thrust and three torques), and 4 across it, \
through the attitude; the high-order barrier of relative degree 2 can only act on the thrust, so it cannot stop lateral \
motion towards an obstacle, and its QP can drive the robot to divergence (the `diverged` status). Its rows are kept for \
comparison (docs/quadrotor.md).\n";

/// Writes `eval.csv` and `eval.md` for `rows` (already complete for the flights asked).
fn write_outputs(config: &EvalConfig, out: &Path, rows: &mut [Row], note: &str) -> Result<()> {
    canonical(config, rows)?;
    write_atomic(&out.join("eval.csv"), csv_text(rows).as_bytes())?;
    let families: Vec<String> = config.families.iter().map(|f| f.name.clone()).collect();
    // The quadrotor's barrier rows carry their caveat in the table itself.
    let quadrotor = config.robot == crate::navigate::RobotChoice::Quadrotor;
    let caveat = |m: &MethodRow| quadrotor && m.method == hamnav_navigation::MethodChoice::CbfQp;
    let rows_of_config = config.method_rows()?;
    let methods: Vec<(String, String, String)> = rows_of_config
        .iter()
        .map(|m| {
            let label = if caveat(m) { format!("{} (*)", m.name()) } else { m.name() };
            (label, m.method.name().to_string(), m.model.name().to_string())
        })
        .collect();
    let mut table = summary_markdown(rows, &families, &methods)?;
    if rows_of_config.iter().any(caveat) {
        table.push_str(QUADROTOR_CBF_CAVEAT);
    }
    let md = format!(
        "# Evaluation\n\n{} flights ({} worlds in {} families x {} methods{note}), from `{}`. Rates with 95% Wilson score \
         intervals; time to goal over the successful flights; least clearance = least true distance less the robot \
         radius over every physics step of every flight.\n\n{table}",
        rows.len(),
        config.total_worlds(),
        config.families.len(),
        config.methods.len(),
        config.source.display()
    );
    write_atomic(&out.join("eval.md"), md.as_bytes())
}

/// The scenario TOML of `FAMILY/INDEX`, with its file paths made absolute.
pub fn scenario_text(config: &EvalConfig, which: &str) -> Result<String> {
    let bad = || format!("`--print-scenario` = {which:?}: expected FAMILY/INDEX, e.g. forest-dense/7");
    let (name, index) = which.rsplit_once('/').with_context(bad)?;
    let index: usize = index.parse().with_context(bad)?;
    let family = config
        .families
        .iter()
        .find(|f| f.name == name)
        .with_context(|| format!("{}: no family named {name:?}", config.source.display()))?;
    let mut s = world_scenario(config, family, index)?;
    s.robot = s.resolve(&s.robot);
    s.control = s.control.as_ref().map(|c| s.resolve(c));
    if let hamnav_sim::WorldConfig::File { path } = &s.world {
        s.world = hamnav_sim::WorldConfig::File { path: s.resolve(path) };
    }
    let text = toml::to_string(&s).context("serializing the scenario")?;
    Ok(format!(
        "# {} world {index} of {} (seed {})\n{text}",
        family.name,
        config.source.display(),
        seed_of(config, index)
    ))
}

/// Flies every flight of the config (or of one shard) not yet in `out`'s partial file, then
/// writes `eval.csv` and `eval.md`. Returns a sentence about what was done.
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    config: &EvalConfig,
    out: &Path,
    shard: Option<(usize, usize)>,
    threads: Option<usize>,
    timing: Timing,
    stop: &AtomicBool,
    progress: bool,
    checkpoint: &Option<PathBuf>,
) -> Result<String> {
    let started = std::time::Instant::now();
    let cpu_start_s = hamnav_navigation::process_cpu_s();
    let load_start = load_average();
    let all = flights(config)?;
    let mine: Vec<Flight> = match shard {
        Some((k, n)) => all.into_iter().enumerate().filter(|(i, _)| i % n == k - 1).map(|(_, f)| f).collect(),
        None => all,
    };
    // Every world is built before the first flight, so a bad family fails now.
    for family in &config.families {
        // Per kind of obstacle: worlds short of it, asked in all, built in all.
        let mut short: BTreeMap<String, (usize, usize, usize)> = BTreeMap::new();
        for w in 0..config.worlds_of(family) {
            for s in check_world(&world_scenario(config, family, w)?, family, w)? {
                let e = short.entry(s.what.clone()).or_default();
                *e = (e.0 + 1, e.1 + s.asked, e.2 + s.built);
            }
        }
        for (what, (worlds, asked, built)) in short {
            eprintln!(
                "eval: warning: {}: {worlds} of {} worlds hold fewer {what} than asked ({built} placed of {asked} \
                 asked over them); `--print-scenario {}/INDEX` and `navigate` show one",
                family.name,
                config.worlds_of(family),
                family.name
            );
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let resolved = resolved_text(config, timing)?;
    let copy = out.join(CONFIG_COPY);
    let partial = out.join(PARTIAL);
    let mut done: Vec<Row> = Vec::new();
    if copy.exists() {
        let previous =
            std::fs::read_to_string(&copy).with_context(|| format!("cannot read {}", copy.display()))?;
        if previous != resolved {
            bail!(
                "{} holds another evaluation ({} differs from this config and command line): pass another --out, or \
                 remove the folder",
                out.display(),
                copy.display()
            );
        }
        if partial.exists() {
            done = read_rows(&partial, true)?;
        } else if out.join("eval.csv").exists() {
            done = read_rows(&out.join("eval.csv"), false)?;
        }
    } else {
        for stale in ["eval.csv", "eval.md", PARTIAL] {
            let p = out.join(stale);
            if p.exists() {
                bail!(
                    "{} exists without {CONFIG_COPY}: not an evaluation folder this command wrote; pass another --out",
                    p.display()
                );
            }
        }
        write_atomic(&copy, resolved.as_bytes())?;
    }
    let key = |f: &Flight| {
        (
            config.families[f.family].name.clone(),
            seed_of(config, f.world),
            f.row.method.name().to_string(),
            f.row.model.name().to_string(),
        )
    };
    let done_keys: std::collections::BTreeSet<_> = done.iter().map(Row::key).collect();
    let todo: Vec<&Flight> = mine.iter().filter(|f| !done_keys.contains(&key(f))).collect();
    // Rewrite the partial file with the rows kept (drops a torn last line).
    write_atomic(&partial, csv_text(&done).as_bytes())?;

    let needs_learned = todo.iter().any(|f| f.row.model == ModelChoice::Learned);
    let models = Models {
        learned: if needs_learned {
            let ckpt = checkpoint.clone().unwrap_or_else(|| PathBuf::from(config.robot.default_checkpoint()));
            if checkpoint.is_none() {
                crate::ensure::default_model(config.robot, &ckpt, !progress)?;
            }
            let model = NeuralHamiltonian::load(&ckpt)
                .with_context(|| format!("loading the learned model from {}", ckpt.display()))?;
            // The model must drive every family's robot: checked before any flight.
            for family in &config.families {
                let s = world_scenario(config, family, 0)?;
                let robot_file = s.resolve(&s.robot);
                let robot = hamnav_sim::Multirotor::from_urdf_file(&robot_file)
                    .with_context(|| format!("family {:?}: `robot`", family.name))?;
                use crate::inputs::{InputSide, check_inputs};
                use hamnav_hamiltonian::HamiltonianModel;
                check_inputs(&[
                    InputSide::model(model.input_dim(), &ckpt),
                    InputSide::robot(&robot, &robot_file),
                ])
                .with_context(|| format!("family {:?}", family.name))?;
            }
            Some(model)
        } else {
            None
        },
    };
    // What this evaluation is made of: the resolved config (eval.config.toml), the code, the
    // seeds, the learned model's checkpoint.
    let mut record = hamnav_runs::Provenance::new("eval", config, CONFIG_COPY)?.source(&config.source);
    let ckpt = checkpoint.clone().unwrap_or_else(|| PathBuf::from(config.robot.default_checkpoint()));
    let have_ckpt = ckpt.is_file() || crate::train::is_finished_run(&ckpt);
    if have_ckpt && mine.iter().any(|f| f.row.model == ModelChoice::Learned) {
        for f in hamnav_runs::checkpoint_files(&ckpt)? {
            record = record.input(f);
        }
    }
    record.write(out)?;
    let bar = if progress && std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        indicatif::ProgressBar::new(todo.len() as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "eval {bar:30} {pos}/{len} flights  {msg}  [{elapsed_precise}, eta {eta}]",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let file = std::fs::OpenOptions::new()
        .append(true)
        .open(&partial)
        .with_context(|| format!("cannot open {}", partial.display()))?;
    let sink = Mutex::new((file, done));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .context("cannot start the flight threads")?;
    let failures: Mutex<Vec<String>> = Mutex::new(Vec::new());
    // A flight that cannot run stops the others (the Ctrl-C flag stays Ctrl-C's).
    let abort = AtomicBool::new(false);
    pool.install(|| {
        todo.par_iter().for_each(|f| {
            if stop.load(Ordering::Relaxed) || abort.load(Ordering::Relaxed) {
                return;
            }
            match fly(config, f, &models, timing) {
                Ok(row) => {
                    let mut guard = sink.lock().unwrap_or_else(|e| e.into_inner());
                    let line = format!("{}\n", row.to_csv());
                    let written = guard.0.write_all(line.as_bytes()).and_then(|_| guard.0.flush());
                    if let Err(e) = written {
                        failures
                            .lock()
                            .unwrap_or_else(|e| e.into_inner())
                            .push(format!("{}: {e}", partial.display()));
                        abort.store(true, Ordering::Relaxed);
                    }
                    bar.set_message(format!("{} {} {}", row.family, f.row.name(), row.status));
                    guard.1.push(row);
                }
                Err(e) => {
                    let family = &config.families[f.family].name;
                    failures.lock().unwrap_or_else(|e| e.into_inner()).push(format!(
                        "{family} world {} {}: {e:#}",
                        f.world,
                        f.row.name()
                    ));
                    abort.store(true, Ordering::Relaxed);
                }
            }
            bar.inc(1);
        });
    });
    bar.finish_and_clear();
    let failures = failures.into_inner().unwrap_or_else(|e| e.into_inner());
    if !failures.is_empty() {
        bail!(
            "{} flight(s) could not run (the rows already written are kept for a rerun):\n{}",
            failures.len(),
            failures.join("\n")
        );
    }
    let (_, mut rows) = sink.into_inner().unwrap_or_else(|e| e.into_inner());
    if stop.load(Ordering::Relaxed) {
        bail!(
            "interrupted: {} of {} flights written to {}; run the same command again to resume",
            rows.len(),
            mine.len(),
            partial.display()
        );
    }
    let note = match shard {
        Some((k, n)) => format!("; shard {k}/{n}: {} of them", mine.len()),
        None => String::new(),
    };
    write_outputs(config, out, &mut rows, &note)?;
    let record = RunRecord {
        flights: rows.len(),
        flown_now: todo.len(),
        shard: shard.map(|(k, n)| format!("{k}/{n}")),
        threads: pool.current_num_threads(),
        wall_s: started.elapsed().as_secs_f64(),
        process_cpu_s: hamnav_navigation::process_cpu_s() - cpu_start_s,
        load_average_start: load_start,
        load_average_end: load_average(),
        finished_unix_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
    };
    // A rerun with nothing left to fly keeps the record of the run that flew the flights.
    if !todo.is_empty() || !out.join(RUN_RECORD).exists() {
        write_atomic(&out.join(RUN_RECORD), &serde_json::to_vec_pretty(&record)?)?;
    }
    std::fs::remove_file(&partial).with_context(|| format!("cannot remove {}", partial.display()))?;
    Ok(format!(
        "eval: {} flights ({} flown now) into {} (eval.csv, eval.md)",
        rows.len(),
        todo.len(),
        out.display()
    ))
}

/// Merges shard folders into `out`: exactly what one unsharded run writes.
pub fn merge(config: &EvalConfig, dirs: &[PathBuf], out: &Path, timing: Timing) -> Result<()> {
    let resolved = resolved_text(config, timing)?;
    let mut rows = Vec::new();
    for d in dirs {
        let copy = d.join(CONFIG_COPY);
        let text =
            std::fs::read_to_string(&copy).with_context(|| format!("cannot read {}", copy.display()))?;
        if text != resolved {
            bail!(
                "{}: a shard of another evaluation (its {CONFIG_COPY} differs from this config)",
                d.display()
            );
        }
        let csv = d.join("eval.csv");
        if !csv.exists() {
            bail!("{}: no eval.csv (is the shard finished?)", d.display());
        }
        rows.extend(read_rows(&csv, false)?);
    }
    let expected: std::collections::BTreeSet<_> = flights(config)?
        .iter()
        .map(|f| {
            (
                config.families[f.family].name.clone(),
                seed_of(config, f.world),
                f.row.method.name().to_string(),
                f.row.model.name().to_string(),
            )
        })
        .collect();
    let mut seen = std::collections::BTreeSet::new();
    for r in &rows {
        if !expected.contains(&r.key()) {
            bail!("a row for {:?} that this evaluation does not have", r.key());
        }
        if !seen.insert(r.key()) {
            bail!("the flight {:?} is in two shards", r.key());
        }
    }
    if seen.len() != expected.len() {
        bail!("the shards hold {} of {} flights: some shard is missing", seen.len(), expected.len());
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    write_atomic(&out.join(CONFIG_COPY), resolved.as_bytes())?;
    write_outputs(config, out, &mut rows, "")?;
    println!("eval: merged {} flights from {} folders into {}", rows.len(), dirs.len(), out.display());
    Ok(())
}
