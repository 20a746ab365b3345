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

use std::path::Path;

use anyhow::Result;
pub use hamnav_navigation::{
    ACTUATION_TOLERANCE_N, ActuationConfig, ActuationSummary, BoundsSource, CarrotConfig, CbfConfig,
    ControlSample, DistanceSource, DisturbanceConfig, DisturbanceSummary, FoxgloveRecorder, GoalConfig,
    LawConfig, LoggingConfig, MAX_NEGATIVE_EVENTS, MapSection, MarginChoice, MethodChoice, NavigationResult,
    NavigationStatus, NegativeDeltaE, NoRecorder, PayloadConfig, PremiseSummary, Progress, RatesConfig,
    Recorder, RunConfig, RunOptions, SafetyConfig, ScenarioConfig, Stage, StageTimes, StartBall, StartConfig,
    StateNoiseConfig, StepStatus, Summary, WindConfig, load_scenario_assets, map_bounds, process_cpu_s,
    run_scenario, run_scenario_with,
};
pub use hamnav_runs::{RUN_OUTPUTS, figures, write_plots, write_summary, write_trajectory};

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
    /// The scenario's own `robot` and `control`, unchanged: in the shipped scenarios the
    /// paper's hexarotor with IDA-PBC, hence its name on the command line and in outputs
    /// (`--robot hexarotor`).
    #[default]
    #[value(name = "hexarotor")]
    #[serde(rename = "hexarotor")]
    ScenarioRobot,
    /// The Crazyflie-class quadrotor (`configs/quadrotor.urdf`, `configs/control-quadrotor.toml`,
    /// default model `runs/train-quadrotor`).
    Quadrotor,
}

/// The quadrotor's default training run (`--robot quadrotor`).
pub const QUADROTOR_CHECKPOINT: &str = "runs/train-quadrotor";

impl RobotChoice {
    /// Whether this is the scenarios' own robot (not written into a resolved config).
    pub fn is_scenario_default(&self) -> bool {
        *self == Self::ScenarioRobot
    }

    /// The name in outputs ("hexarotor", "quadrotor").
    pub fn name(self) -> &'static str {
        match self {
            Self::ScenarioRobot => "hexarotor",
            Self::Quadrotor => "quadrotor",
        }
    }

    /// The default checkpoint of the robot's learned model.
    pub fn default_checkpoint(self) -> &'static str {
        match self {
            Self::ScenarioRobot => DEFAULT_CHECKPOINT,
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

/// [`hamnav_runs::run_and_write`] with the progress bar of a run in simulated time when
/// `progress` (on a terminal).
pub fn run_and_write<M: hamnav_hamiltonian::HamiltonianModel>(
    config: &ScenarioConfig,
    model: M,
    options: RunOptions,
    out: &Path,
    no_log: bool,
    progress: bool,
) -> Result<NavigationResult> {
    let mut bar = ProgressBar::new(progress, config.run.timeout_s);
    hamnav_runs::run_and_write(config, model, options, out, no_log, &mut bar)
}
