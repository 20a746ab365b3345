//! `hamnav navigate`: one flight through an unknown world (paper sections 4 and 5, Theorem 1;
//! the experiments of Figs. 3 and 4), written into a run folder by [`crate::navigate`], the
//! default model trained first when it is missing ([`crate::ensure::default_model`]). The
//! options, the sentence it prints, and its exit status: 0 when the goal was reached, 3
//! ([`Exit::not_reached`]) when not, 130 when interrupted.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use hamnav_hamiltonian::NeuralHamiltonian;

use crate::navigate::{
    MethodChoice, ModelChoice, NavigationResult, NavigationStatus, RobotChoice, RunOptions, Scenario,
    ScenarioConfig, load_scenario_assets, run_and_write,
};
use crate::shared::Exit;

/// `--method`: the names of [`MethodChoice::ALL`] (listed with their meaning in `--help`),
/// parsed by `MethodChoice`'s `FromStr`.
pub fn method_parser() -> impl clap::builder::TypedValueParser<Value = MethodChoice> {
    use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
    PossibleValuesParser::new(MethodChoice::ALL.map(|m| PossibleValue::new(m.name()).help(m.help())))
        // Only the possible values get here, and each parses.
        .map(|name| name.parse::<MethodChoice>().unwrap_or_default())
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

/// Runs the command: exits 3 ([`Exit::not_reached`]) when the flight did not reach the goal,
/// 130 when it was interrupted, after writing its outputs either way.
pub fn run(args: Args) -> Result<()> {
    let config_path = match &args.config {
        Some(p) => p.clone(),
        None => {
            let rel = format!("configs/navigate-{}.toml", args.scenario.name());
            crate::shared::default_config(&rel)?
        }
    };
    let mut config = ScenarioConfig::from_toml_str(&args.overrides.read(&config_path)?, &config_path)?;
    args.robot.apply(&mut config)?;
    let model_name = args.model.name();
    let robot_part = match args.robot {
        RobotChoice::ScenarioRobot => String::new(),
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
        stop: Some(crate::shared::stop_flag()),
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
            if args.checkpoint.is_none() {
                crate::ensure::default_model(args.robot, &checkpoint, args.quiet)?;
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
    match result.summary.status {
        NavigationStatus::Reached => Ok(()),
        NavigationStatus::Interrupted => {
            Err(Exit::interrupted(format!("navigate: {}", result.summary.message)).into())
        }
        _ => Err(Exit::not_reached(format!("navigate: {}", result.summary.message)).into()),
    }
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
