//! Safe navigation of the hexarotor through an unknown world (paper sections 4 and 5, Theorem
//! 1; the experiments of Figs. 3 and 4), as the app flies it.
//!
//! The closed loop ([`run_scenario`]) flies the true hexarotor with the IDA-PBC controller of
//! eq. (stab_ctrl_law) built on the learned (or the true) Hamiltonian model, tracking the
//! reference `x* = l(g, gbar)` of a reference governor (eq. governor, Definition 1) that moves
//! along an A* path replanned on an occupancy map built from LiDAR scans, as fast as the dynamic
//! safety margin `Delta E = (dbar(g, O) - r)^2 - 2 H_d / k_p` (eq. pbf, with the robot radius `r`
//! subtracted so that Proposition 1 keeps the robot's sphere clear) allows. See the `runner`
//! module for the loop, the margin with a robot radius and the sampled-time guard.
//!
//! A navigation run folder (what `hamnav navigate` writes, [`run_and_write`]): it runs the loop
//! with a progress bar in simulated time and writes `navigation.mcap` (Foxglove), `top_view`,
//! `side_view`, `safety` and `heading` plots (PNG and SVG; `outputs.rs`), `trajectory.csv`,
//! `summary.json`, `provenance.json` and `config.resolved.toml`. A run that ends because the
//! controller failed (e.g. a learned `B(q)` badly conditioned) has the status
//! `controller_error` and writes its outputs like any other. `HAMNAV_NAVIGATE_TRACE=FILE` also
//! writes one CSV line per control step (robot, governor, `gbar`, `dbar`, true distance,
//! `Delta E`, governor status), for debugging a run. Also the choices every flight of the app
//! is made of: the scenario, the robot, the model (re-exporting the navigation crate's types).

mod outputs;

use std::path::Path;

use anyhow::{Context, Result};
pub use hamnav_navigation::{
    ACTUATION_TOLERANCE_N, ActuationConfig, ActuationSummary, BoundsSource, CarrotConfig, CbfConfig,
    ControlSample, DistanceSource, DisturbanceConfig, DisturbanceSummary, FoxgloveRecorder, GoalConfig,
    LawConfig, LoggingConfig, MAX_NEGATIVE_EVENTS, MapSection, MarginChoice, MethodChoice, NavigationResult,
    NavigationStatus, NegativeDeltaE, NoRecorder, PayloadConfig, PremiseSummary, Progress, RatesConfig,
    Recorder, RunConfig, RunOptions, SafetyConfig, ScenarioConfig, Stage, StageTimes, StartBall, StartConfig,
    StateNoiseConfig, StepStatus, Summary, WindConfig, load_scenario_assets, map_bounds, process_cpu_s,
    run_scenario, run_scenario_with,
};
pub use outputs::{figures, write_plots, write_summary};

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
            config.robot = std::path::absolute(crate::shared::default_config("configs/quadrotor.urdf")?)?;
            config.control =
                Some(std::path::absolute(crate::shared::default_config("configs/control-quadrotor.toml")?)?);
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
