//! `hamnav report`: regenerates `docs/results.md` (and its plots in `docs/results/`) from the
//! outputs of the long commands, so that every figure in it comes from a command a user can
//! run:
//! - the Monte Carlo evaluation (`cargo xtask eval`, `runs/eval`): the per family and method
//!   table exactly as `eval.md` has it, the same over all forests and over all cluttered rooms,
//!   the checks of the evaluation issue (no collision and at least 95 % success for the
//!   governor rows), how long the evaluation took, and the time-to-goal and clearance
//!   distributions;
//! - the default training (`cargo xtask train`, `runs/train`) and the paper's own protocol
//!   (`configs/train-paper.toml`, `runs/train-paper`, scored at its latest checkpoint when it
//!   has not finished): losses, `J^-1` and `B` errors, loss curves;
//! - both models scored on the test windows (the 1-s tails of the training flights) and on
//!   truly held-out flights (generated with another seed: new initial states and targets);
//! - comparisons with other implementations, each with its provenance.
//!
//! A missing input is reported as missing, with the command that makes it; nothing is made
//! up.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use hamnav_hamiltonian::{Dataset, write_atomic};

use crate::eval::{EvalConfig, FamilyKind, Row, RunRecord, read_rows, summary_markdown, wilson_95};
use crate::model_eval::{ModelScores, score_run};
use hamnav_runs::{Figure, Panel, Series};

/// Options of this command.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The evaluation folder (`cargo xtask eval --out`).
    #[arg(long, value_name = "DIR", default_value = "runs/eval")]
    pub eval: PathBuf,
    /// The robustness sweeps (`cargo xtask eval --sweep KIND` writes `<DIR>/<KIND>/sweep.csv`).
    #[arg(long, value_name = "DIR", default_value = "runs/sweep")]
    pub sweeps: PathBuf,
    /// The default training run.
    #[arg(long, value_name = "DIR", default_value = "runs/train")]
    pub train: PathBuf,
    /// The paper-protocol training run (`--config configs/train-paper.toml`).
    #[arg(long, value_name = "DIR", default_value = "runs/train-paper")]
    pub train_paper: PathBuf,
    /// The datasets the models were trained and tested on (`<name>-train.mcap`, `-test`).
    #[arg(long, value_name = "FILE", default_value = crate::train::DEFAULT_DATA)]
    pub data: PathBuf,
    /// The held-out flights: a `generate-data` output folder made with another seed (made
    /// here, with the seed of `configs/generate-data.toml` + 1, when missing).
    #[arg(long, value_name = "DIR", default_value = "datasets/held-out")]
    pub held_out: PathBuf,
    /// The report; its plots go to the folder `<stem>/` beside it.
    #[arg(long, value_name = "FILE", default_value = "docs/results.md")]
    pub out: PathBuf,
}

/// The training runs the report knows, with how they are made.
const TRAININGS: [(&str, &str); 2] = [
    ("default", "cargo xtask train"),
    ("paper protocol", "cargo xtask train --config configs/train-paper.toml --out runs/train-paper"),
];

/// Figures from other implementations, never measured by this command: (figure, provenance).
const EXTERNAL: [(&str, &str); 2] = [
    (
        "The authors' PyTorch code (SE3HamDL), paper-sized networks (width 400) on the 432 windows of this \
         hexarotor data, f64, adjoint gradients: 8.5 s per training iteration",
        "quoted in hamnav's training issue (filed 2026-12-13) as measured on a 2-core machine of this kind; not \
         re-measured by hamnav",
    ),
    (
        "The same code on its own quadrotor data: about 45 s per training step (hours per model)",
        "quoted in hamnav's project brief for machines of this kind (2 cores, no GPU); not re-measured by hamnav",
    ),
];

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let text = build(&args)?;
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    write_atomic(&args.out, text.as_bytes())?;
    println!("wrote {} (plots in {})", args.out.display(), plot_dir(&args.out).display());
    Ok(())
}

fn plot_dir(out: &Path) -> PathBuf {
    out.with_extension("")
}

/// The verdict on the target "0 collisions and at least 95% success" from the collisions
/// seen and the 95% Wilson interval `[lo, hi]` of the success rate: met only when the
/// interval's lower bound reaches 95%, missed when a flight collided or its upper bound is
/// below 95%, and otherwise not decided by this many flights.
fn success_verdict(collisions: usize, lo: f64, hi: f64) -> &'static str {
    if collisions > 0 || hi < 0.95 {
        "**misses the target**"
    } else if lo >= 0.95 {
        "meets the target"
    } else {
        "not shown: the interval straddles 95%, more flights would decide it"
    }
}

/// A path as the report shows it: relative to the report's folder when it can be.
fn link(out: &Path, target: &Path) -> String {
    let base = out.parent().unwrap_or(Path::new(""));
    target.strip_prefix(base).unwrap_or(target).display().to_string()
}

/// Builds the report's text (and writes its plots).
pub fn build(args: &Args) -> Result<String> {
    let plots = plot_dir(&args.out);
    std::fs::create_dir_all(&plots).with_context(|| format!("cannot create {}", plots.display()))?;
    let mut s = String::new();
    let _ = writeln!(s, "# Results\n");
    let _ = writeln!(
        s,
        "Generated by `cargo xtask report` on {} from hamnav {} (commit {}), on {}. Do not edit by hand: \
         rerun the commands named in each section and then `cargo xtask report`. Numbers measured by another \
         run or machine are marked with where they come from.\n",
        utc_now(),
        env!("CARGO_PKG_VERSION"),
        git_commit(),
        machine()
    );
    eval_section(&mut s, args, &plots)?;
    sweep_section(&mut s, args, &plots)?;
    training_section(&mut s, args, &plots)?;
    external_section(&mut s);
    Ok(s)
}

fn eval_section(s: &mut String, args: &Args, plots: &Path) -> Result<()> {
    let _ = writeln!(s, "## Monte Carlo evaluation\n");
    let csv = args.eval.join("eval.csv");
    let copy = args.eval.join("eval.config.toml");
    if !csv.exists() || !copy.exists() {
        let _ = writeln!(
            s,
            "Not run yet: `cargo xtask eval` writes {} (and `eval.config.toml`).\n",
            csv.display()
        );
        return Ok(());
    }
    let text = std::fs::read_to_string(&copy).with_context(|| format!("cannot read {}", copy.display()))?;
    let config: EvalConfig =
        toml::from_str(&text).with_context(|| format!("{}: not an evaluation config", copy.display()))?;
    let rows = read_rows(&csv, false)?;
    let families: Vec<String> = config.families.iter().map(|f| f.name.clone()).collect();
    let methods: Vec<(String, String, String)> = config
        .method_rows()?
        .iter()
        .map(|m| (m.name(), m.method.name().to_string(), m.model.name().to_string()))
        .collect();
    let _ = writeln!(
        s,
        "From `{}` ({} flights: {} worlds in {} families x {} method rows, seed {}; made by `cargo xtask eval`). \
         Every method row flies the same worlds, starts and goals with the same sensing, mapping, planning, \
         physics and truth check. Rates with 95% Wilson score intervals; time to goal over the successful \
         flights; least clearance = least true distance less the robot radius over every physics step.\n",
        csv.display(),
        rows.len(),
        config.total_worlds(),
        config.families.len(),
        methods.len(),
        config.seed
    );
    let record_path = args.eval.join(crate::eval::RUN_RECORD);
    if let Ok(text) = std::fs::read_to_string(&record_path) {
        let r: RunRecord = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a run record", record_path.display()))?;
        let load = |l: Option<[f64; 3]>| l.map_or("unknown".to_string(), |l| format!("{:.1}", l[0]));
        let _ = writeln!(
            s,
            "Compute: the invocation that finished it flew {} of the {} flights on {} threads in {:.1} min wall \
             and {:.1} CPU-min ({:.1} min on two otherwise idle cores at that CPU time), with the 1-minute load \
             average at {} when it started and {} when it finished (other jobs sharing the cores slow the wall \
             time, not the CPU time much).\n",
            r.flown_now,
            r.flights,
            r.threads,
            r.wall_s / 60.0,
            r.process_cpu_s / 60.0,
            r.process_cpu_s / 120.0,
            load(r.load_average_start),
            load(r.load_average_end)
        );
    }
    let _ = writeln!(s, "### Per family and method (as `eval.md`)\n");
    let _ = writeln!(s, "{}", summary_markdown(&rows, &families, &methods)?);

    // The same over groups: every forest family, every cluttered family, each file family.
    let group_of = |family: &str| -> String {
        match config.families.iter().find(|f| f.name == family).map(|f| &f.kind) {
            Some(FamilyKind::Forest { .. }) => "all forests".to_string(),
            Some(FamilyKind::Cluttered { .. }) => "all cluttered rooms".to_string(),
            _ => family.to_string(),
        }
    };
    let grouped: Vec<Row> = rows.iter().map(|r| Row { family: group_of(&r.family), ..r.clone() }).collect();
    let mut groups: Vec<String> = Vec::new();
    for f in &families {
        let g = group_of(f);
        if !groups.contains(&g) {
            groups.push(g);
        }
    }
    let _ = writeln!(s, "### Over all forests and all cluttered rooms\n");
    let _ = writeln!(s, "{}", summary_markdown(&grouped, &groups, &methods)?);

    let _ = writeln!(s, "### Checks\n");
    for group in &groups {
        for (label, method, model) in &methods {
            if method != "governor" {
                continue;
            }
            let sel: Vec<&Row> = grouped
                .iter()
                .filter(|r| &r.family == group && &r.method == method && &r.model == model)
                .collect();
            let worlds = sel.len();
            let collisions = sel.iter().filter(|r| r.status == "collision").count();
            let reached = sel.iter().filter(|r| r.status == "reached").count();
            let (lo, hi) = wilson_95(reached, worlds);
            let (_, collision_hi) = wilson_95(collisions, worlds);
            let verdict = success_verdict(collisions, lo, hi);
            let _ = writeln!(
                s,
                "- {group}, `{label}`: {collisions} collisions (95% CI of the rate up to {:.1}%) and \
                 {reached}/{worlds} reached ({:.1}%, 95% CI [{:.1}, {:.1}]): {verdict} (0 collisions and at \
                 least 95% success, judged by the interval's bounds)",
                100.0 * collision_hi,
                100.0 * reached as f64 / worlds.max(1) as f64,
                100.0 * lo,
                100.0 * hi,
            );
        }
    }
    let _ = writeln!(s);

    // Distributions.
    let mut time_panels = Vec::new();
    let mut clearance_panels = Vec::new();
    for family in &families {
        let mut times = Vec::new();
        let mut clear = Vec::new();
        for (k, (label, method, model)) in methods.iter().enumerate() {
            let sel: Vec<&Row> = rows
                .iter()
                .filter(|r| &r.family == family && &r.method == method && &r.model == model)
                .collect();
            if sel.is_empty() {
                continue;
            }
            let n = sel.len() as f64;
            let mut t: Vec<f64> = sel.iter().filter_map(|r| r.time_to_goal_s).collect();
            t.sort_by(f64::total_cmp);
            times.push(Series::cycled(
                label.clone(),
                k,
                t.iter().enumerate().map(|(i, &x)| (x, (i + 1) as f64 / n)).collect(),
            ));
            let mut c: Vec<f64> = sel.iter().map(|r| r.min_clearance_m).collect();
            c.sort_by(f64::total_cmp);
            clear.push(Series::cycled(
                label.clone(),
                k,
                c.iter().enumerate().map(|(i, &x)| (x, (i + 1) as f64 / n)).collect(),
            ));
        }
        time_panels.push(Panel {
            title: format!("{family}: flights that reached the goal by t"),
            x_label: "time to goal (s)".into(),
            y_label: "fraction of flights".into(),
            series: times,
            y_range: Some((0.0, 1.02)),
            ..Default::default()
        });
        clearance_panels.push(Panel {
            title: format!("{family}: least clearance per flight (CDF)"),
            x_label: "least clearance (m)".into(),
            y_label: "fraction of flights".into(),
            series: clear,
            y_range: Some((0.0, 1.02)),
            ..Default::default()
        });
    }
    let time_plot = save_png(Figure::new(time_panels, 2), plots, "eval-time-to-goal")?;
    let clear_plot = save_png(Figure::new(clearance_panels, 2), plots, "eval-clearance")?;
    let _ = writeln!(
        s,
        "Time to goal (each curve ends at the method's success rate) and least clearance per flight:\n\n\
         ![time to goal]({})\n\n![least clearance]({})\n",
        link(&args.out, &time_plot),
        link(&args.out, &clear_plot)
    );
    Ok(())
}

/// The robustness sweeps found under `args.sweeps`: each one's table and plot.
fn sweep_section(s: &mut String, args: &Args, plots: &Path) -> Result<()> {
    let _ = writeln!(
        s,
        "## Robustness sweeps
"
    );
    let found: Vec<_> = crate::eval::SWEEP_KINDS
        .iter()
        .map(|k| (*k, args.sweeps.join(k.name()).join("sweep.csv")))
        .filter(|(_, p)| p.is_file())
        .collect();
    if found.is_empty() {
        let _ = writeln!(
            s,
            "Not run yet: `cargo xtask eval --sweep wind|state-noise|lidar-noise|mass|data` writes {}/KIND/sweep.csv.\n",
            args.sweeps.display()
        );
        return Ok(());
    }
    let _ = writeln!(
        s,
        "Made by `cargo xtask eval --sweep KIND` (`configs/sweep.toml`): every row flies the same seeded worlds of \
         the evaluation's families at every size of one disturbance; governor-robust is the conservative margin of \
         `[safety] margin = {{ robust = ... }}` (docs/robustness.md); every row uses the true model except in the \
         data sweep. Rates with 95% Wilson intervals; median time to goal over the flights that reached it; least \
         clearance over every flight of the cell.\n"
    );
    for (kind, csv) in found {
        let records = crate::eval::read_sweep(&csv)?;
        let copy = csv.with_file_name("sweep.config.toml");
        let text =
            std::fs::read_to_string(&copy).with_context(|| format!("cannot read {}", copy.display()))?;
        let bound = crate::eval::SweepConfig::from_toml_str(&text, &copy)?.robust_force_bound_n;
        let _ = writeln!(s, "### {} (`{}`)\n", kind.name(), link(&args.out, &csv));
        let _ = writeln!(s, "{}", crate::eval::sweep_markdown(kind, &records, bound)?);
        let plot =
            save_png(crate::eval::sweep_figure(kind, &records)?, plots, &format!("sweep-{}", kind.name()))?;
        let _ = writeln!(s, "![{} sweep]({})\n", kind.name(), link(&args.out, &plot));
    }
    Ok(())
}

/// One training run's numbers.
struct TrainingRun {
    name: &'static str,
    command: &'static str,
    dir: PathBuf,
    metrics: Option<crate::train::Metrics>,
    history: Vec<(f64, f64, Option<f64>)>,
}

fn read_loss_log(path: &Path) -> Result<Vec<(f64, f64, Option<f64>)>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let num = |k: usize| -> Result<Option<f64>> {
            match f.get(k).map(|x| x.trim()) {
                None | Some("") => Ok(None),
                Some(x) => x
                    .parse::<f64>()
                    .map(Some)
                    .with_context(|| format!("{} line {}: column {k} = {x:?}", path.display(), i + 1)),
            }
        };
        let (Some(it), Some(train)) = (num(0)?, num(1)?) else {
            bail!("{} line {}: no iteration or train loss", path.display(), i + 1);
        };
        out.push((it, train, num(2)?));
    }
    Ok(out)
}

fn training_section(s: &mut String, args: &Args, plots: &Path) -> Result<()> {
    let _ = writeln!(s, "## Training\n");
    let dirs = [args.train.clone(), args.train_paper.clone()];
    let mut runs = Vec::new();
    for ((name, command), dir) in TRAININGS.iter().zip(dirs) {
        let metrics_path = dir.join("metrics.json");
        let metrics = match std::fs::read_to_string(&metrics_path) {
            Ok(text) => Some(
                serde_json::from_str::<crate::train::Metrics>(&text)
                    .with_context(|| format!("{}: not a training run's metrics", metrics_path.display()))?,
            ),
            Err(_) => None,
        };
        let log = dir.join("loss_log.csv");
        let history = if log.exists() { read_loss_log(&log)? } else { Vec::new() };
        runs.push(TrainingRun { name, command, dir, metrics, history });
    }
    let _ = writeln!(
        s,
        "| run | made by | iterations | s/iteration (wall) | final train loss | final test loss | J^-1 error | B error \
         | B error, control-weighted | 1-s rollout, position / attitude (max) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
    for r in &runs {
        match (&r.metrics, r.history.last()) {
            (Some(m), _) => {
                let _ = writeln!(
                    s,
                    "| {} (`{}`) | `{}` | {} | {:.3} | {:.3e} | {:.3e} | {} | {} | {} | {:.3} mm / {:.4} deg |",
                    r.name,
                    r.dir.display(),
                    r.command,
                    m.iterations,
                    m.s_per_iter,
                    m.final_train_loss,
                    m.final_test_loss,
                    pct(Some(m.errors.j_inv_rel_err)),
                    pct(m.errors.b_rel_err),
                    pct(m.errors.b_rel_err_control_weighted),
                    1e3 * m.errors.rollout_pos_err_m,
                    m.errors.rollout_att_err_deg
                );
            }
            (None, Some(&(it, train, _))) => {
                // The log's last record is the loss before update `it + 1`: `it + 1` are done.
                let _ = writeln!(
                    s,
                    "| {} (`{}`) | `{}` | {} so far (not finished; `--resume` continues it) | - | {train:.3e} | - | see \
                     below | see below | see below | see below |",
                    r.name,
                    r.dir.display(),
                    r.command,
                    it + 1.0
                );
            }
            (None, None) => {
                let _ = writeln!(s, "| {} | `{}` | not run yet | | | | | | | |", r.name, r.command);
            }
        }
    }
    let _ = writeln!(
        s,
        "\nErrors after the best scale of `J^-1` (the data fix it only up to a factor), maxima over the test \
         flights; losses are the paper's (sum over the 432 windows and their steps). s/iteration is wall time \
         on the machine and load of that run.\n"
    );
    let mut panels = Vec::new();
    let mut series = Vec::new();
    for (k, r) in runs.iter().enumerate() {
        if r.history.is_empty() {
            continue;
        }
        // One colour per run: its train loss solid, its test loss dashed.
        series.push(Series::line(
            format!("{} train", r.name),
            k,
            r.history.iter().map(|h| (h.0, h.1)).collect(),
        ));
        let test: Vec<(f64, f64)> = r.history.iter().filter_map(|h| h.2.map(|t| (h.0, t))).collect();
        if !test.is_empty() {
            series.push(Series::dashed(format!("{} test", r.name), k, test));
        }
    }
    if !series.is_empty() {
        panels.push(Panel {
            title: "Training loss".into(),
            x_label: "iteration".into(),
            y_label: "loss".into(),
            series,
            log_y: true,
            ..Default::default()
        });
        let plot = save_png(Figure::new(panels, 1), plots, "training-loss")?;
        let _ = writeln!(s, "![training loss]({})\n", link(&args.out, &plot));
    }

    // Held-out flights.
    let _ = writeln!(s, "### Test windows and truly held-out flights\n");
    let test_path = crate::train::test_path_for(&args.data);
    let held_train = args.held_out.join(file_name(&args.data)?);
    let held_test = args.held_out.join(file_name(&test_path)?);
    let seed = ensure_held_out(args, &held_train, &held_test)?;
    let mut datasets: Vec<(String, Dataset)> = Vec::new();
    for (label, path) in [
        ("test windows: 1-s tails of the training flights", &test_path),
        ("held-out flights, first second", &held_train),
        ("held-out flights, second second", &held_test),
    ] {
        if !path.exists() {
            let _ = writeln!(s, "Missing {}: `cargo xtask generate-data` makes it.\n", path.display());
            return Ok(());
        }
        datasets.push((label.to_string(), crate::model_eval::read_dataset(path)?));
    }
    let _ = writeln!(
        s,
        "The held-out flights are {} and {}, made (when missing) by `cargo xtask generate-data --seed {seed} \
         --out {}`: flights from other initial states toward other targets than the training flights of \
         `configs/generate-data.toml` (seed {}), cut into windows the same way. Each model is scored as \
         `hamnav evaluate-model` scores it (loss per window, the paper's loss; errors as above).\n",
        held_train.display(),
        held_test.display(),
        args.held_out.display(),
        seed.wrapping_sub(1)
    );
    let _ = writeln!(
        s,
        "| run | at iteration | data | windows | loss per window | J^-1 error | B error | B error, \
         control-weighted | rollout position / attitude (max) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    let never = std::sync::atomic::AtomicBool::new(false);
    for r in &runs {
        if !r.dir.join(hamnav_hamiltonian::CHECKPOINT_JSON).exists() {
            continue;
        }
        let Some(scores): Option<ModelScores> = score_run(&r.dir, &datasets, None, &never)? else {
            continue;
        };
        for d in &scores.datasets {
            let _ = writeln!(
                s,
                "| {} | {}{} | {} | {} | {:.3e} | {} | {} | {} | {:.3} mm / {:.4} deg |",
                r.name,
                scores.iteration,
                if scores.finished { "" } else { " (unfinished)" },
                d.dataset,
                d.windows,
                d.loss_per_window,
                pct(Some(d.j_inv_rel_err)),
                pct(d.b_rel_err),
                pct(d.b_rel_err_control_weighted),
                1e3 * d.rollout_pos_err_m,
                d.rollout_att_err_deg
            );
        }
    }
    let _ = writeln!(s);
    Ok(())
}

fn external_section(s: &mut String) {
    let _ = writeln!(s, "## Other implementations (not measured here)\n");
    for (figure, provenance) in EXTERNAL {
        let _ = writeln!(s, "- {figure}. Provenance: {provenance}.");
    }
    let _ = writeln!(
        s,
        "\nhamnav's own per-iteration time at the paper's size is `cargo xtask bench train` (measured on the \
         machine it runs on) and the paper-protocol row above.\n"
    );
}

fn pct(x: Option<f64>) -> String {
    match x {
        Some(v) if v < 1e-4 => format!("{:.2e}%", 100.0 * v),
        Some(v) => format!("{:.3}%", 100.0 * v),
        None => "n/a".to_string(),
    }
}

fn file_name(p: &Path) -> Result<&std::ffi::OsStr> {
    p.file_name().with_context(|| format!("{}: not a file path", p.display()))
}

/// Makes the held-out datasets when they are missing; returns the seed they were made with.
fn ensure_held_out(args: &Args, train: &Path, test: &Path) -> Result<u64> {
    let config_path = crate::shared::find_upwards(crate::generate::DEFAULT_CONFIG)
        .with_context(|| format!("{} not found", crate::generate::DEFAULT_CONFIG))?;
    let config = crate::generate::GenerateConfig::from_file(&config_path)?;
    let seed = config.seed.wrapping_add(1);
    crate::ensure::datasets(&[train, test], (Some(&config_path), None), Some(seed), &args.held_out, || {
        format!(
            "report: making the held-out flights (generate-data --seed {seed} --out {})",
            args.held_out.display()
        )
    })?;
    Ok(seed)
}

/// Saves a figure as PNG only (the report links PNGs).
fn save_png(figure: Figure, dir: &Path, stem: &str) -> Result<PathBuf> {
    let (png, svg) = figure.save(&dir.join(stem))?;
    std::fs::remove_file(&svg).with_context(|| format!("cannot remove {}", svg.display()))?;
    Ok(png)
}

fn git_commit() -> String {
    let run = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match run(&["rev-parse", "--short=12", "HEAD"]) {
        Some(hash) => {
            let dirty =
                run(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
            if dirty { format!("{hash}, with uncommitted changes") } else { hash }
        }
        None => "unknown".to_string(),
    }
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "an unknown CPU".to_string());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let mem = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("MemTotal:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<f64>().ok())
        })
        .map_or("unknown memory".to_string(), |kb| format!("{:.0} GiB", kb / 1024.0 / 1024.0));
    format!("{cpu}, {cores} cores, {mem}")
}

/// The current UTC date and time, `YYYY-MM-DD HH:MM UTC`.
fn utc_now() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let days = (secs / 86_400) as i64;
    let (h, m) = ((secs % 86_400) / 3600, (secs % 3600) / 60);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let mo = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(mo <= 2);
    format!("{y:04}-{mo:02}-{d:02} {h:02}:{m:02} UTC")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_target_is_judged_by_the_interval_not_the_point_estimate() {
        // 98 of 100 (98%) has a lower bound of 93.0%: not shown, though the point estimate
        // exceeds 95%.
        let (lo, hi) = wilson_95(98, 100);
        assert!((lo - 0.930).abs() < 1e-3 && hi > 0.95, "{lo} {hi}");
        assert!(success_verdict(0, lo, hi).starts_with("not shown"));
        // 100 of 100 reaches a lower bound of 96.3%: met.
        let (lo, hi) = wilson_95(100, 100);
        assert_eq!(success_verdict(0, lo, hi), "meets the target");
        // 85 of 100 is below 95% even at its upper bound, and any collision misses.
        let (lo, hi) = wilson_95(85, 100);
        assert_eq!(success_verdict(0, lo, hi), "**misses the target**");
        let (lo, hi) = wilson_95(100, 100);
        assert_eq!(success_verdict(1, lo, hi), "**misses the target**");
    }
}
