//! A navigation run folder, what `hamnav navigate` (and Python's `navigate(out=...)`) writes
//! ([`run_and_write`]): the loop of `hamnav-navigation` (paper sections 4 and 5, Theorem 1)
//! with the Foxglove MCAP log `navigation.mcap`, then the `top_view`, `side_view`, `safety`
//! and `heading` plots (PNG and SVG), `trajectory.csv`, `summary.json`, `provenance.json` and
//! `config.resolved.toml`. `HAMNAV_NAVIGATE_TRACE=FILE` also writes one CSV line per control
//! step (robot, governor, `gbar`, `dbar`, true distance, `Delta E`, governor status), for
//! debugging a run.

use std::path::Path;

use anyhow::{Context, Result};
use hamnav_navigation::{
    FoxgloveRecorder, NavigationResult, NoRecorder, Recorder, RunOptions, ScenarioConfig,
    load_scenario_assets, run_scenario_with,
};

use crate::outputs::{write_plots, write_summary};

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
/// unless `no_log`, and `summary.json`), reporting to `progress` while it flies (a progress
/// display; [`NoRecorder`] for none). Returns the result with `outputs_s` filled in.
pub fn run_and_write<M: hamnav_hamiltonian::HamiltonianModel>(
    config: &ScenarioConfig,
    model: M,
    options: RunOptions,
    out: &Path,
    no_log: bool,
    progress: &mut dyn Recorder,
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
    let mut result = if no_log {
        run_scenario_with(config, model, &options, &mut (progress, NoRecorder))?
    } else {
        let log = FoxgloveRecorder::create(&out.join("navigation.mcap"))?;
        run_scenario_with(config, model, &options, &mut (log, progress))?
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
/// rise over the held period (m^2, NaN after a new scan), the bound on that rise over the
/// period after the step, charged in `delta_e_m2` (m^2), and the rotor allocation's force
/// deficit (N).
pub fn write_trajectory(path: &Path, result: &NavigationResult) -> Result<()> {
    use std::fmt::Write as _;
    let mut text = String::from(
        "t_s,x_m,y_m,z_m,qx,qy,qz,qw,speed_m_s,gx_m,gy_m,gz_m,delta_e_m2,energy_m2,sensed_distance_m,true_distance_m,\
         premise_sensed_m,premise_true_m,hold_rise_m2,hold_bound_m2,force_deficit_n\n",
    );
    for s in &result.samples {
        let q = nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(
            s.rotation,
        ));
        let (p, g) = (s.position_m, s.governor_m);
        let _ = writeln!(
            text,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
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
            s.hold_bound_m2,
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
