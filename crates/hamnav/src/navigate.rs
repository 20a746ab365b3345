//! `hamnav navigate`: safe navigation of the hexarotor through an unknown world (paper sections 4
//! and 5, Theorem 1; the experiments of Figs. 3 and 4).
//!
//! The closed loop ([`run_scenario`]) flies the true hexarotor with the IDA-PBC controller of
//! eq. (stab_ctrl_law) built on the learned (or the true) Hamiltonian model, tracking the
//! reference `x* = l(g, gbar)` of a reference governor (eq. governor, Definition 1) that moves
//! along an A* path replanned on an occupancy map built from LiDAR scans, as fast as the dynamic
//! safety margin `Delta E = (dbar(g, O) - r)^2 - 2 H_d / k_p` (eq. pbf, with the robot radius `r`
//! subtracted so that Proposition 1 keeps the robot's sphere clear) allows. See the `runner`
//! module for the loop, the margin with a robot radius and the sampled-time guard.
//!
//! `hamnav navigate --scenario forest|cluttered [--model learned|true] [--checkpoint DIR]
//! [--config FILE] [--out DIR] [--no-log]` reads `configs/navigate-<scenario>.toml` (looked up in
//! the working directory and its parents), trains the default model first when the learned model
//! is asked for and no checkpoint exists (generating the data when it is missing), runs the loop
//! with a progress bar in simulated time, and writes into the run folder (default
//! `runs/navigate/<scenario>-<model>/`): `navigation.mcap` (Foxglove), `top_view`, `side_view`,
//! `safety` and `heading` plots (PNG and SVG), and `summary.json`. A run that ends because the
//! controller failed (e.g. a learned `B(q)` badly conditioned) has the status
//! `controller_error` and writes its outputs like any other. `HAMNAV_NAVIGATE_TRACE=FILE` also
//! writes one CSV line per control step (robot, governor, `gbar`, `dbar`, true distance,
//! `Delta E`, governor status), for debugging a run.

mod outputs;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use hamnav_hamiltonian::{CHECKPOINT_JSON, NeuralHamiltonian};
pub use hamnav_navigation::{
    ACTUATION_TOLERANCE_N, ActuationConfig, ActuationSummary, BoundsSource, CarrotConfig, CbfConfig,
    ControlSample, DistanceSource, DisturbanceConfig, DisturbanceSummary, FoxgloveRecorder, GoalConfig,
    LawConfig, LoggingConfig, MAX_NEGATIVE_EVENTS, MapSection, MarginChoice, MethodChoice, NavigationResult,
    NavigationStatus, NegativeDeltaE, NoRecorder, PayloadConfig, PremiseSummary, Progress, RatesConfig,
    Recorder, RunConfig, RunOptions, SafetyConfig, ScenarioConfig, Stage, StageTimes, StartBall, StartConfig,
    StateNoiseConfig, StepStatus, Summary, WindConfig, load_scenario_assets, map_bounds, process_cpu_s,
    run_scenario, run_scenario_with,
};
pub use outputs::{write_plots, write_summary};

/// The default checkpoint folder (the default `hamnav train` run).
pub const DEFAULT_CHECKPOINT: &str = "runs/train";

/// The two experiments of the paper.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Scenario {
    /// The forest of Fig. 4 (`configs/navigate-forest.toml`).
    Forest,
    /// The cluttered indoor world of Fig. 3 (`configs/navigate-cluttered.toml`).
    Cluttered,
}

impl ModelChoice {
    /// The model's name in every output.
    pub fn name(self) -> &'static str {
        match self {
            Self::Learned => "learned",
            Self::True => "true",
        }
    }
}

impl Scenario {
    /// The scenario's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Forest => "forest",
            Self::Cluttered => "cluttered",
        }
    }
}

/// The robot of a run (`--robot`): the scenario's own (the paper's hexarotor in the shipped
/// scenarios), or the quadrotor of `configs/quadrotor.urdf` with the energy-based law of
/// `configs/control-quadrotor.toml` in the same world.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum RobotChoice {
    /// The scenario's `robot` and `control` (the hexarotor and IDA-PBC in the shipped ones).
    #[default]
    Hexarotor,
    /// The Crazyflie-class quadrotor (`configs/quadrotor.urdf`, `configs/control-quadrotor.toml`,
    /// default model `runs/train-quadrotor`).
    Quadrotor,
}

/// The quadrotor's default training run (`--robot quadrotor`).
pub const QUADROTOR_CHECKPOINT: &str = "runs/train-quadrotor";

impl RobotChoice {
    /// Whether this is the scenarios' own robot (not written into a resolved config).
    pub fn is_scenario_default(&self) -> bool {
        *self == Self::Hexarotor
    }

    /// The name in outputs ("hexarotor", "quadrotor").
    pub fn name(self) -> &'static str {
        match self {
            Self::Hexarotor => "hexarotor",
            Self::Quadrotor => "quadrotor",
        }
    }

    /// The default checkpoint of the robot's learned model.
    pub fn default_checkpoint(self) -> &'static str {
        match self {
            Self::Hexarotor => DEFAULT_CHECKPOINT,
            Self::Quadrotor => QUADROTOR_CHECKPOINT,
        }
    }

    /// Puts the robot into a scenario: the quadrotor replaces `robot` and `control` by the
    /// built-in (or the checkout's) `configs/quadrotor.urdf` and `configs/control-quadrotor.toml`.
    pub fn apply(self, config: &mut ScenarioConfig) -> Result<()> {
        if self == Self::Quadrotor {
            config.robot = std::path::absolute(crate::builtin::default_config("configs/quadrotor.urdf")?)?;
            config.control =
                Some(std::path::absolute(crate::builtin::default_config("configs/control-quadrotor.toml")?)?);
        }
        Ok(())
    }
}

/// Which model the controller is built on (the plant is always the true robot of the scenario).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelChoice {
    /// The learned SE(3) Hamiltonian model of a training run.
    Learned,
    /// The true rigid body of the scenario's URDF.
    True,
}

/// `--method`: the names of [`MethodChoice::ALL`] (listed with their meaning in `--help`),
/// parsed by `MethodChoice`'s `FromStr`.
pub fn method_parser() -> impl clap::builder::TypedValueParser<Value = MethodChoice> {
    use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
    PossibleValuesParser::new(MethodChoice::ALL.map(|m| PossibleValue::new(m.name()).help(m.help())))
        // Only the possible values get here, and each parses.
        .map(|name| name.parse::<MethodChoice>().unwrap_or_default())
}

/// The progress bar of a run in simulated time (shown only on a terminal), as a [`Recorder`].
pub struct ProgressBar {
    bar: indicatif::ProgressBar,
}

impl ProgressBar {
    /// A bar over `timeout_s` of simulated time, hidden unless `show` and stderr is a terminal.
    pub fn new(show: bool, timeout_s: f64) -> Self {
        let visible = show && std::io::IsTerminal::is_terminal(&std::io::stderr());
        let bar = if visible {
            indicatif::ProgressBar::new((timeout_s * 10.0).ceil() as u64)
        } else {
            indicatif::ProgressBar::hidden()
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "navigate {bar:30} sim {pos:>5}/{len} ds  {msg}  [{elapsed_precise}]",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Self { bar }
    }
}

impl Recorder for ProgressBar {
    fn progress(&mut self, p: &Progress) {
        self.bar.set_position((p.t_s * 10.0) as u64);
        self.bar.set_message(format!(
            "{:6.1} m to goal  dE {:8.4} m^2  {:4.2} m/s",
            p.to_goal_m, p.delta_e_m2, p.speed_m_s
        ));
    }

    fn finish(&mut self, _t_end_s: f64, _map: &hamnav_governor::OccupancyMap) -> Result<()> {
        self.bar.finish_and_clear();
        Ok(())
    }
}

/// Options of this command.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// `--set SECTION.KEY=VALUE` overrides of the configuration.
    #[command(flatten)]
    pub overrides: crate::overrides::SetArgs,
    /// The experiment (`configs/navigate-<scenario>.toml`).
    #[arg(long, value_enum, default_value = "forest")]
    pub scenario: Scenario,
    /// A scenario file instead of the experiment's default.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The model the controller is built on.
    #[arg(long, value_enum, default_value = "learned")]
    pub model: ModelChoice,
    /// The robot: the scenario's (the hexarotor), or the quadrotor with its energy-based law
    /// (docs/quadrotor.md) in the same world.
    #[arg(long, value_enum, default_value = "hexarotor")]
    pub robot: RobotChoice,
    /// The safety method: the paper's reference governor, the controller tracking a carrot
    /// along the path with no safety layer, or the carrot with a control-barrier QP filter.
    #[arg(long, default_value = "governor", value_parser = method_parser())]
    pub method: MethodChoice,
    /// The training run (folder or its checkpoint.json) of the learned model [default:
    /// runs/train, or runs/train-quadrotor with --robot quadrotor; trained first if missing].
    #[arg(long, value_name = "PATH")]
    pub checkpoint: Option<PathBuf>,
    /// The run folder (default: `runs/navigate/<scenario>-<model>` for the governor,
    /// `runs/navigate/<scenario>-<method>-<model>` otherwise).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// No MCAP log and no plots (summary.json only): to measure the loop without logging.
    #[arg(long)]
    pub no_log: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Generates the robot's default dataset (if missing) and trains its default model into
/// `checkpoint`, calling the `generate-data` and `train` commands' code: for the hexarotor
/// `datasets/hexarotor-train.mcap` and `configs/train.toml`, for the quadrotor `generate-data
/// --robot quadrotor` (`datasets/quadrotor-train.mcap`) and `configs/train-quadrotor.toml`.
pub fn train_robot_model(robot: RobotChoice, checkpoint: &Path, quiet: bool) -> Result<()> {
    let (data, robot_name, train_config) = match robot {
        RobotChoice::Hexarotor => (PathBuf::from(crate::train::DEFAULT_DATA), None, None),
        RobotChoice::Quadrotor => (
            PathBuf::from("datasets/quadrotor-train.mcap"),
            Some("quadrotor".to_string()),
            Some(crate::builtin::default_config("configs/train-quadrotor.toml")?),
        ),
    };
    if !data.exists() {
        eprintln!(
            "navigate: no trained model in {} and no dataset {}: generating the data first",
            checkpoint.display(),
            data.display()
        );
        let out = data.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("datasets"));
        crate::generate::run(crate::generate::Args {
            config: None,
            robot: robot_name,
            out,
            seed: None,
            overrides: Default::default(),
        })
        .context("generating the default dataset")?;
    }
    eprintln!(
        "navigate: no trained model in {}: training the default model ({})",
        checkpoint.display(),
        train_config.as_deref().map_or("configs/train.toml".to_string(), |p| p.display().to_string())
    );
    let args = crate::train::Args {
        overrides: Default::default(),
        config: train_config,
        data,
        test_data: None,
        out: checkpoint.to_path_buf(),
        resume: checkpoint.join(CHECKPOINT_JSON).exists(),
        stop_after: None,
        quiet,
    };
    // Ctrl-C (once the command line installed its handler) stops the training with a
    // checkpoint; the next `navigate` resumes it.
    match crate::train::run_training(&args, crate::cli::stop_flag())? {
        crate::train::RunOutcome::Finished(m) => {
            eprintln!(
                "navigate: trained {} iterations in {:.1} s into {}",
                m.iterations,
                m.wall_s,
                checkpoint.display()
            );
            Ok(())
        }
        other => bail!("training the default model did not finish: {other:?}"),
    }
}

/// Whether `dir` holds a finished training run.
pub fn is_finished_run(dir: &Path) -> bool {
    // A finished run has its metrics; a checkpoint alone may be a stopped run.
    dir.join(CHECKPOINT_JSON).exists() && dir.join("metrics.json").exists()
}

/// The files a navigation run writes into its folder.
pub const RUN_OUTPUTS: [&str; 13] = [
    "summary.json",
    "trajectory.csv",
    crate::provenance::PROVENANCE_FILE,
    crate::provenance::RESOLVED_CONFIG_FILE,
    "navigation.mcap",
    "top_view.png",
    "top_view.svg",
    "side_view.png",
    "side_view.svg",
    "safety.png",
    "safety.svg",
    "heading.png",
    "heading.svg",
];

/// Runs a scenario and writes every output into `out` (the MCAP log unless `no_log`, the plots
/// unless `no_log`, and `summary.json`), with a progress bar when `progress`. Returns the
/// result with `outputs_s` filled in.
pub fn run_and_write<M: hamnav_hamiltonian::HamiltonianModel>(
    config: &ScenarioConfig,
    model: M,
    options: RunOptions,
    out: &Path,
    no_log: bool,
    progress: bool,
) -> Result<NavigationResult> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    // A run replaces every output of an earlier run in the folder: nothing of it (a log or a
    // plot a `--no-log` run would not rewrite) may sit beside the new summary.
    for name in RUN_OUTPUTS {
        let p = out.join(name);
        if p.exists() {
            std::fs::remove_file(&p).with_context(|| format!("cannot replace {}", p.display()))?;
        }
    }
    write_provenance(config, &options, out)?;
    let bar = ProgressBar::new(progress, config.run.timeout_s);
    let mut result = if no_log {
        run_scenario_with(config, model, &options, &mut (bar, NoRecorder))?
    } else {
        let log = FoxgloveRecorder::create(&out.join("navigation.mcap"))?;
        run_scenario_with(config, model, &options, &mut (log, bar))?
    };
    write_trajectory(&out.join("trajectory.csv"), &result)?;
    let t = std::time::Instant::now();
    // The plots and the trace are optional: one that cannot be written is named in the summary
    // and on stderr, and loses none of the others.
    let mut errors = Vec::new();
    if !no_log {
        let (_, _, world) = load_scenario_assets(config)?;
        if let Err(e) = write_plots(out, &world, &result, &config.start_m(), &config.goal_m()) {
            errors.push(format!("plots: {e:#}"));
        }
    }
    if let Some(trace) = std::env::var_os("HAMNAV_NAVIGATE_TRACE")
        && let Err(e) = write_trace(Path::new(&trace), &result)
    {
        errors.push(format!("trace {}: {e:#}", Path::new(&trace).display()));
    }
    for e in &errors {
        eprintln!("navigate: warning: could not write {e}");
    }
    result.summary.output_errors = errors;
    result.summary.outputs_s = t.elapsed().as_secs_f64();
    write_summary(out, &result)?;
    Ok(result)
}

/// Writes the run's `config.resolved.toml` (the scenario with every default filled in) and
/// `provenance.json` (the code version, the scenario's seeds, and the hashes of the robot, the
/// gains file and the learned model's checkpoint): before the flight, so an interrupted run
/// has them too.
fn write_provenance(config: &ScenarioConfig, options: &RunOptions, out: &Path) -> Result<()> {
    use crate::provenance::{Provenance, RESOLVED_CONFIG_FILE, checkpoint_files, write_resolved_config};
    // The copy names its files by absolute paths, so that it runs from the run folder too.
    let absolute = |p: &Path| std::path::absolute(config.resolve(p)).unwrap_or_else(|_| config.resolve(p));
    let mut resolved = config.clone();
    resolved.robot = absolute(&config.robot);
    resolved.control = config.control.as_deref().map(absolute);
    match &mut resolved.world {
        hamnav_sim::WorldConfig::File { path } => *path = absolute(path),
        hamnav_sim::WorldConfig::Custom(c) => {
            for m in &mut c.mesh {
                m.path = absolute(&m.path);
            }
        }
        _ => {}
    }
    write_resolved_config(out, RESOLVED_CONFIG_FILE, "navigate", &resolved)?;
    let mut record = Provenance::new("navigate", &resolved, RESOLVED_CONFIG_FILE)?;
    if !config.source.as_os_str().is_empty() {
        record = record.source(&config.source);
    }
    let robot = config.resolve(&config.robot);
    record = record.input_file("robot", &robot)?;
    if let Some(c) = &config.control {
        record = record.input_file("control", &config.resolve(c))?;
    }
    if let Some(ckpt) = &options.checkpoint {
        for f in checkpoint_files(ckpt)? {
            record = record.input(f);
        }
    }
    record.write(out)?;
    Ok(())
}

/// Writes `trajectory.csv`: one line per control step, the time, the robot's position (m) and
/// attitude (unit quaternion `world_from_body`, x y z w), its speed, the governor `g` (m),
/// `Delta E` and `2 H_d / k_p` (m^2), the sensed `dbar(g, O)` and the true `d(p, O)` (m), and
/// the premise monitors: the sensed bound and the true distance at the distance premise's
/// point (`g` for the governor, the robot for the baselines; m), the certified quantity's
/// rise over the held period (m^2, NaN after a new scan) and the rotor allocation's force
/// deficit (N).
pub fn write_trajectory(path: &Path, result: &NavigationResult) -> Result<()> {
    use std::fmt::Write as _;
    let mut text = String::from(
        "t_s,x_m,y_m,z_m,qx,qy,qz,qw,speed_m_s,gx_m,gy_m,gz_m,delta_e_m2,energy_m2,sensed_distance_m,true_distance_m,\
         premise_sensed_m,premise_true_m,hold_rise_m2,force_deficit_n\n",
    );
    for s in &result.samples {
        let q = nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(
            s.rotation,
        ));
        let (p, g) = (s.position_m, s.governor_m);
        let _ = writeln!(
            text,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            s.t_s,
            p.x,
            p.y,
            p.z,
            q.i,
            q.j,
            q.k,
            q.w,
            s.speed_m_s,
            g.x,
            g.y,
            g.z,
            s.delta_e_m2,
            s.energy_m2,
            s.sensed_distance_m,
            s.true_distance_m,
            s.premise_sensed_m,
            s.premise_true_m,
            s.hold_rise_m2.unwrap_or(f64::NAN),
            s.force_deficit_n
        );
    }
    let tmp = path.with_extension("csv.tmp");
    std::fs::write(&tmp, text).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

/// Writes one CSV line per control step (a debugging aid: `HAMNAV_NAVIGATE_TRACE=FILE`).
fn write_trace(path: &Path, result: &NavigationResult) -> Result<()> {
    use std::fmt::Write as _;
    let mut text = String::from(
        "t_s,x_m,y_m,z_m,gx_m,gy_m,gz_m,gbar_x_m,gbar_y_m,gbar_z_m,speed_m_s,dbar_m,d_true_m,delta_e_m2,energy_m2,status,accepted\n",
    );
    for s in &result.samples {
        let _ = writeln!(
            text,
            "{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.6},{:.6},{:?},{}",
            s.t_s,
            s.position_m.x,
            s.position_m.y,
            s.position_m.z,
            s.governor_m.x,
            s.governor_m.y,
            s.governor_m.z,
            s.projected_goal_m.x,
            s.projected_goal_m.y,
            s.projected_goal_m.z,
            s.speed_m_s,
            s.sensed_distance_m,
            s.true_distance_m,
            s.delta_e_m2,
            s.energy_m2,
            s.status,
            s.move_accepted
        );
    }
    let _ = writeln!(
        text,
        "# last plan: {:?}",
        result.plans.last().map(|(t, p)| (t, p.iter().take(8).map(|q| [q.x, q.y, q.z]).collect::<Vec<_>>()))
    );
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// The premise monitors in a sentence.
fn premises_text(p: &hamnav_navigation::PremiseSummary) -> String {
    let one = |name: &str, m: &hamnav_navigation::PremiseMonitor, unit: &str| {
        if m.held() {
            format!("{name} held")
        } else {
            format!(
                "{name} violated on {} steps (worst {:.3e} {unit} at t = {:.2} s)",
                m.violations,
                m.worst,
                m.worst_time_s.unwrap_or(f64::NAN)
            )
        }
    };
    let ball = &p.start_ball;
    let start = if ball.radius_m == 0.0 {
        String::new()
    } else if ball.held {
        format!(", start ball ({} m) held", ball.radius_m)
    } else {
        format!(
            ", start ball violated ({} m assumed free, true clearance {:.3} m)",
            ball.radius_m, ball.clearance_m
        )
    };
    format!(
        "{} (dbar <= d at the {}; dbar/d median {:.2}, 5th percentile {:.2}), {}, {}{start}",
        one("distance", &p.distance, "m"),
        p.point,
        p.tightness.median,
        p.tightness.p5,
        one("hold", &p.hold, "m^2"),
        one("actuation", &p.actuation, "N")
    )
}

fn describe(result: &NavigationResult, out: &Path) -> String {
    let s = &result.summary;
    let st = &s.stage_seconds;
    let budget = format!(
        "lidar {:.2} s, mapping {:.2} s, distance {:.2} s, planning {:.2} s, governor {:.2} s, control {:.2} s, \
         physics {:.2} s, truth check {:.2} s, logging {:.2} s",
        st.lidar_s,
        st.mapping_s,
        st.distance_s,
        st.planning_s,
        st.governor_s,
        st.control_s,
        st.physics_s,
        st.truth_check_s,
        st.logging_s
    );
    format!(
        "{} ({}) with the {} model: {} ({}). Flew {:.1} m (straight line {:.1} m) in {:.1} s of simulated time; \
         least clearance {:.3} m beyond the robot radius {:.3} m; least Delta E {:.4} m^2 at t = {:.1} s \
         ({} control steps with Delta E < 0); premises: {}; {} scans, {} plans ({} without a path). Loop wall time {:.2} s: \
         {:.1}x real time ({:.1}x without logging; {:.1}x in the loop's CPU time, {:.2} s). Compute per stage: {budget}. Results in {}",
        s.scenario,
        s.method,
        s.model,
        s.status.as_str(),
        s.message,
        s.path_length_m,
        s.straight_line_m,
        s.sim_time_s,
        s.min_clearance_m,
        s.robot_radius_m,
        s.min_delta_e,
        s.min_delta_e_time_s,
        s.negative_delta_e_steps,
        premises_text(&s.premises),
        s.scans,
        s.plans,
        s.plan_failures,
        s.wall_s,
        s.real_time_factor,
        s.real_time_factor_without_logging,
        s.real_time_factor_cpu,
        s.cpu_s,
        out.display()
    )
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let config_path = match &args.config {
        Some(p) => p.clone(),
        None => {
            let rel = format!("configs/navigate-{}.toml", args.scenario.name());
            crate::builtin::default_config(&rel)?
        }
    };
    let mut config = ScenarioConfig::from_toml_str(&args.overrides.read(&config_path)?, &config_path)?;
    args.robot.apply(&mut config)?;
    let model_name = args.model.name();
    let robot_part = match args.robot {
        RobotChoice::Hexarotor => String::new(),
        RobotChoice::Quadrotor => "-quadrotor".to_string(),
    };
    let out = args.out.clone().unwrap_or_else(|| match args.method {
        MethodChoice::Governor => {
            PathBuf::from(format!("runs/navigate/{}{robot_part}-{model_name}", config.name))
        }
        m => PathBuf::from(format!("runs/navigate/{}{robot_part}-{}-{model_name}", config.name, m.name())),
    });
    let options = RunOptions {
        model_label: model_name.to_string(),
        method: args.method,
        stop: Some(crate::cli::stop_flag()),
        checkpoint: None,
    };
    let result = match args.model {
        ModelChoice::True => {
            let (robot, _, _) = load_scenario_assets(&config)?;
            run_and_write(&config, robot.rigid_body().clone(), options, &out, args.no_log, !args.quiet)?
        }
        ModelChoice::Learned => {
            let checkpoint =
                args.checkpoint.clone().unwrap_or_else(|| PathBuf::from(args.robot.default_checkpoint()));
            if args.checkpoint.is_none() && !is_finished_run(&checkpoint) {
                train_robot_model(args.robot, &checkpoint, args.quiet)?;
            }
            let model = NeuralHamiltonian::load(&checkpoint)
                .with_context(|| format!("loading the learned model from {}", checkpoint.display()))?;
            // Before the run folder is touched: the model must drive the scenario's robot.
            let robot_file = config.resolve(&config.robot);
            let (robot, _, _) = load_scenario_assets(&config)?;
            crate::inputs::check_inputs(&[
                crate::inputs::InputSide::model(
                    hamnav_hamiltonian::HamiltonianModel::input_dim(&model),
                    &checkpoint,
                ),
                crate::inputs::InputSide::robot(&robot, &robot_file),
            ])?;
            let options = RunOptions { checkpoint: Some(checkpoint), ..options };
            run_and_write(&config, model, options, &out, args.no_log, !args.quiet)?
        }
    };
    println!("{}", describe(&result, &out));
    for short in &result.summary.world_shortfalls {
        eprintln!(
            "navigate: warning: the world generator placed {short} (recorded in summary.json's world_shortfalls)"
        );
    }
    if result.summary.status == NavigationStatus::Interrupted {
        eprintln!("navigate: {}", result.summary.message);
        std::process::exit(130);
    }
    if result.summary.status != NavigationStatus::Reached {
        eprintln!("navigate: {}", result.summary.message);
        std::process::exit(3);
    }
    Ok(())
}

/// `hamnav bench navigate`: the shipped forest and cluttered flights with the true model and
/// the governor, no log, on this thread; prints the real-time factor (simulated over wall and
/// over the thread's CPU time) and the seconds of each stage.
pub fn bench() -> Result<()> {
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("bench navigate: one thread, true model, governor, no log (load average {})", load.trim());
    for scenario in [Scenario::Forest, Scenario::Cluttered] {
        let rel = format!("configs/navigate-{}.toml", scenario.name());
        let path = crate::train::find_upwards(&rel).with_context(|| format!("{rel} not found"))?;
        let config = ScenarioConfig::from_file(&path)?;
        let (robot, _, _) = load_scenario_assets(&config)?;
        let options = RunOptions {
            model_label: "true".into(),
            stop: Some(crate::cli::stop_flag()),
            ..Default::default()
        };
        let r = run_scenario(&config, robot.rigid_body().clone(), &options)?;
        let s = &r.summary;
        let st = &s.stage_seconds;
        println!(
            "{:<9} {}: {:.1} s simulated in {:.2} s wall ({:.1}x real time), {:.2} s CPU ({:.1}x); per stage (s): \
             lidar {:.2}, mapping {:.2}, distance {:.2}, planning {:.2}, governor {:.2}, control {:.2}, physics {:.2}, \
             truth check {:.2}",
            scenario.name(),
            s.status.as_str(),
            s.sim_time_s,
            s.wall_s,
            s.real_time_factor,
            s.cpu_s,
            s.real_time_factor_cpu,
            st.lidar_s,
            st.mapping_s,
            st.distance_s,
            st.planning_s,
            st.governor_s,
            st.control_s,
            st.physics_s,
            st.truth_check_s
        );
        if s.status == NavigationStatus::Interrupted {
            break;
        }
    }
    Ok(())
}
