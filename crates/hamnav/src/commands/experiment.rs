//! `hamnav experiment`: experiments behind the issues' claims that are too heavy for the test
//! suite.
//!
//! `learned-control` is the convergence test of section 4.1 (Lemma 1) with the *learned*
//! model in the controller and the *true* rigid body as the plant: from seeded random initial
//! states the IDA-PBC law of eq. (stab_ctrl_law), evaluated on `M_theta^-1`, `B_theta` and
//! `U_theta`, regulates the true hexarotor to random reference poses. It reports the final
//! position and attitude errors and whether `H_d` (with the learned model) decreased.
//!
//! For a robot that is not fully actuated (the quadrotor of `configs/quadrotor.urdf`) the
//! controller is the under-actuated energy-based law of `docs/quadrotor.md`
//! (`hamnav_control::UnderactuatedController`, gains from `configs/control-quadrotor.toml`),
//! the trials are `TrialDistribution::quadrotor()` (its start tilt replaced by
//! `--max-tilt-deg` when given), the reference's heading is regulated and its tilt ignored, and
//! the Lyapunov function reported is that law's `V`.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result, bail};
use hamnav_control::{
    ControlConfig, RegulationSettings, RegulationStatus, TrialDistribution, UnderactuatedConfig,
    UnderactuatedController,
};
use hamnav_hamiltonian::{NeuralHamiltonian, write_atomic};
use hamnav_sim::Multirotor;
use serde::Serialize;

use crate::shared::Exit;

/// Options of this command.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Which experiment.
    #[command(subcommand)]
    pub experiment: Experiment,
}

/// The experiments.
#[derive(Debug, clap::Subcommand)]
pub enum Experiment {
    /// The learned model's controller regulating the true robot from random states (IDA-PBC
    /// for the hexarotor, the under-actuated energy-based law for the quadrotor).
    LearnedControl(LearnedControlArgs),
}

/// Options of `learned-control` (also its resolved configuration, written beside the report).
#[derive(Debug, clap::Args, Serialize)]
pub struct LearnedControlArgs {
    /// The training run (or its checkpoint.json) whose model the controller uses.
    #[arg(long, value_name = "DIR", default_value = "runs/train")]
    pub checkpoint: PathBuf,
    /// The controller gains [default: configs/control.toml, or configs/control-quadrotor.toml
    /// for a robot that is not fully actuated].
    #[arg(long, value_name = "FILE")]
    pub control: Option<PathBuf>,
    /// The robot [default: configs/hexarotor.urdf].
    #[arg(long, value_name = "FILE")]
    pub robot: Option<PathBuf>,
    /// Number of random trials.
    #[arg(long, default_value_t = 200)]
    pub trials: u64,
    /// Seed of the trial stream.
    #[arg(long, default_value_t = 4)]
    pub seed: u64,
    /// Largest tilt of the start and reference orientations (degrees) [default: 60, the range
    /// of the generated hexarotor flights (every heading); 20 for a robot that is not fully
    /// actuated]; 180 draws orientations uniformly from SO(3).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_tilt_deg: Option<f64>,
    /// Length of every run (s).
    #[arg(long, default_value_t = 20.0)]
    pub duration_s: f64,
    /// Required final position error (m).
    #[arg(long, default_value_t = 0.01)]
    pub position_tolerance_m: f64,
    /// Required final attitude error (degrees).
    #[arg(long, default_value_t = 1.0)]
    pub attitude_tolerance_deg: f64,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Where to write the JSON report.
    #[arg(long, value_name = "FILE", default_value = "runs/experiments/learned-control.json")]
    pub out: PathBuf,
}

/// The JSON report of `learned-control`.
#[derive(Debug, Serialize)]
pub struct LearnedControlReport {
    /// The checkpoint used.
    pub checkpoint: String,
    /// The control law: `ida-pbc` (eq. stab_ctrl_law) or `underactuated-energy`
    /// (docs/quadrotor.md).
    pub controller: String,
    /// Number of trials.
    pub trials: u64,
    /// Trials that ended within both tolerances.
    pub converged: u64,
    /// Worst final position error (m).
    pub max_final_position_error_m: f64,
    /// Median final position error (m).
    pub median_final_position_error_m: f64,
    /// Worst final attitude error (degrees).
    pub max_final_attitude_error_deg: f64,
    /// Worst settling time of the converged trials (s).
    pub max_settling_time_s: f64,
    /// Largest increase of the law's Lyapunov function (the learned `H_d`, or `V` of
    /// docs/quadrotor.md) over one control step, relative to its start value.
    pub max_relative_hd_increase: f64,
    /// Trials that left the law's certified decrease domain at some step (always 0 for
    /// IDA-PBC).
    pub out_of_domain_trials: u64,
    /// Trials whose controller failed (e.g. an ill-conditioned learned `B`).
    pub control_failures: u64,
    /// Settings.
    pub max_tilt_deg: f64,
    /// Length of every run (s).
    pub duration_s: f64,
    /// Required final position error (m).
    pub position_tolerance_m: f64,
    /// Wall time (s).
    pub wall_s: f64,
}

/// The default gains file for a fully actuated robot (IDA-PBC) or not (the under-actuated law).
fn control_default(fully_actuated: bool) -> &'static str {
    if fully_actuated { "configs/control.toml" } else { "configs/control-quadrotor.toml" }
}

fn default_file(given: &Option<PathBuf>, rel: &str) -> Result<PathBuf> {
    match given {
        Some(p) => Ok(p.clone()),
        None => crate::shared::default_config(rel),
    }
}

/// Runs `learned-control` and returns its report.
pub fn learned_control(args: &LearnedControlArgs) -> Result<LearnedControlReport> {
    Ok(learned_control_until(args, &AtomicBool::new(false))?
        .unwrap_or_else(|| unreachable!("learned-control was not stopped")))
}

/// [`learned_control`] that stops once `stop` is set (checked before every trial): `None`
/// then.
pub fn learned_control_until(
    args: &LearnedControlArgs,
    stop: &AtomicBool,
) -> Result<Option<LearnedControlReport>> {
    use crate::shared::check_range;
    check_range("--trials", args.trials as f64, 1.0, 1e6)?;
    check_range("--duration-s", args.duration_s, 1e-3, 3600.0)?;
    if let Some(tilt) = args.max_tilt_deg {
        check_range("--max-tilt-deg", tilt, 0.0, 180.0)?;
    }
    // A tolerance of 0 can never be met; one past these bounds accepts any run.
    check_range("--position-tolerance-m", args.position_tolerance_m, 1e-9, 10.0)?;
    check_range("--attitude-tolerance-deg", args.attitude_tolerance_deg, 1e-9, 180.0)?;
    check_range("--threads", args.threads as f64, 1.0, 1024.0)?;
    let start = std::time::Instant::now();
    let model = NeuralHamiltonian::load(&args.checkpoint).with_context(|| {
        format!(
            "cannot load the learned model from {} (run `cargo xtask train` first)",
            args.checkpoint.display()
        )
    })?;
    let robot_file = default_file(&args.robot, "configs/hexarotor.urdf")?;
    let robot = Multirotor::from_urdf_file(&robot_file)?;
    {
        use crate::inputs::{InputSide, check_inputs};
        use hamnav_hamiltonian::HamiltonianModel;
        check_inputs(&[
            InputSide::model(model.input_dim(), &args.checkpoint),
            InputSide::robot(&robot, &robot_file),
        ])?;
    }
    let fully_actuated = robot.is_fully_actuated();
    let control_file = default_file(&args.control, control_default(fully_actuated))?;
    let base =
        if fully_actuated { TrialDistribution::paper_hexarotor() } else { TrialDistribution::quadrotor() };
    let default_tilt_deg = if fully_actuated { 60.0 } else { base.max_tilt_rad.to_degrees() };
    let max_tilt_deg = args.max_tilt_deg.unwrap_or(default_tilt_deg);
    let distribution = TrialDistribution { max_tilt_rad: max_tilt_deg.to_radians(), ..base };
    let settings = RegulationSettings {
        duration_s: args.duration_s,
        position_tolerance_m: args.position_tolerance_m,
        attitude_tolerance_rad: args.attitude_tolerance_deg.to_radians(),
        ..RegulationSettings::paper_hexarotor()
    };
    let bar = if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        indicatif::ProgressBar::new(args.trials)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "learned-control {bar:30} {pos}/{len} trials  [{elapsed_precise}, eta {eta}]",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let results = if fully_actuated {
        let control = ControlConfig::from_toml_file(&control_file)?;
        let make = || hamnav_control::Controller::new(&model, control.clone());
        hamnav_control::run_law_trials(
            robot.rigid_body(),
            &make,
            &distribution,
            args.seed,
            args.trials,
            &settings,
            args.threads,
            stop,
            &|| bar.inc(1),
        )
    } else {
        let control = UnderactuatedConfig::from_toml_file(&control_file)?;
        let make = || UnderactuatedController::new(&model, control.clone());
        hamnav_control::run_law_trials(
            robot.rigid_body(),
            &make,
            &distribution,
            args.seed,
            args.trials,
            &settings,
            args.threads,
            stop,
            &|| bar.inc(1),
        )
    };
    bar.finish_and_clear();
    let Some(results) = results? else {
        return Ok(None);
    };
    let mut position_errors: Vec<f64> = results.iter().map(|(_, o)| o.final_position_error_m).collect();
    position_errors.sort_by(f64::total_cmp);
    let converged = results.iter().filter(|(_, o)| o.status == RegulationStatus::Converged).count() as u64;
    let control_failures =
        results.iter().filter(|(_, o)| matches!(o.status, RegulationStatus::ControlFailed { .. })).count()
            as u64;
    let max_of = |f: &dyn Fn(&hamnav_control::RegulationOutcome) -> f64| {
        hamnav_navigation::max_or_nan(results.iter().map(|(_, o)| f(o)))
    };
    let out_of_domain_trials = results.iter().filter(|(_, o)| o.out_of_domain_steps > 0).count() as u64;
    Ok(Some(LearnedControlReport {
        checkpoint: args.checkpoint.display().to_string(),
        controller: if fully_actuated { "ida-pbc" } else { "underactuated-energy" }.into(),
        trials: args.trials,
        converged,
        max_final_position_error_m: max_of(&|o| o.final_position_error_m),
        median_final_position_error_m: position_errors[position_errors.len() / 2],
        max_final_attitude_error_deg: max_of(&|o| o.final_attitude_error_rad).to_degrees(),
        max_settling_time_s: max_of(&|o| o.settling_time_s.unwrap_or(0.0)),
        max_relative_hd_increase: max_of(&|o| {
            o.max_desired_hamiltonian_increase_j / o.initial_desired_hamiltonian_j.max(f64::MIN_POSITIVE)
        }),
        out_of_domain_trials,
        control_failures,
        max_tilt_deg,
        duration_s: args.duration_s,
        position_tolerance_m: args.position_tolerance_m,
        wall_s: start.elapsed().as_secs_f64(),
    }))
}

/// Writes `<report>.config.toml` (the resolved options) and `<report>.provenance.json` beside
/// the report (`hamnav_runs::Provenance`): the code version, the seed, and the hashes of the
/// checkpoint, the robot and the gains.
fn write_learned_control_provenance(args: &LearnedControlArgs) -> Result<()> {
    let stem = args.out.file_stem().map_or("learned-control".into(), |s| s.to_string_lossy().into_owned());
    let dir = args.out.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
    let config_name = format!("{stem}.config.toml");
    hamnav_runs::write_resolved_config(dir, &config_name, "experiment learned-control", args)?;
    let mut record = hamnav_runs::Provenance::new("experiment learned-control", args, &config_name)?;
    for input in hamnav_runs::checkpoint_files(&args.checkpoint)? {
        record = record.input(input);
    }
    let robot_file = default_file(&args.robot, "configs/hexarotor.urdf")?;
    let fully_actuated = Multirotor::from_urdf_file(&robot_file)?.is_fully_actuated();
    let record = record
        .input_file("robot", &robot_file)?
        .input_file("control", &default_file(&args.control, control_default(fully_actuated))?)?;
    record.write_as(&dir.join(format!("{stem}.provenance.json")))?;
    Ok(())
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    match args.experiment {
        Experiment::LearnedControl(args) => {
            let Some(report) = learned_control_until(&args, crate::shared::stop_flag())? else {
                return Err(Exit::interrupted(format!(
                    "learned-control: interrupted (Ctrl-C) before all {} trials ran; no report written ({} unchanged)",
                    args.trials,
                    args.out.display()
                ))
                .into());
            };
            if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
            }
            // Atomically: a report is either the old one or the whole new one.
            write_atomic(&args.out, serde_json::to_string_pretty(&report)?.as_bytes())
                .with_context(|| format!("cannot write {}", args.out.display()))?;
            write_learned_control_provenance(&args)?;
            println!(
                "learned-control ({}): {}/{} trials converged within {:.1} mm and {:.2} deg in {:.0} s \
                 (worst final error {:.3} mm, {:.4} deg; median {:.3} mm; {} controller failures; \
                 max Lyapunov rise per step {:.1e} of its start; {} trials left the certified domain); \
                 {:.1} s wall; report in {}",
                report.controller,
                report.converged,
                report.trials,
                args.position_tolerance_m * 1e3,
                args.attitude_tolerance_deg,
                args.duration_s,
                report.max_final_position_error_m * 1e3,
                report.max_final_attitude_error_deg,
                report.median_final_position_error_m * 1e3,
                report.control_failures,
                report.max_relative_hd_increase,
                report.out_of_domain_trials,
                report.wall_s,
                args.out.display()
            );
            if report.converged < report.trials {
                bail!("{} of {} trials did not converge", report.trials - report.converged, report.trials);
            }
            Ok(())
        }
    }
}
