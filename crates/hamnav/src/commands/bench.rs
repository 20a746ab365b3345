//! `hamnav bench`: performance experiments.
//!
//! `hamnav bench train` measures seconds per training iteration (full-batch loss and
//! gradient, the real code path of section 3.1's training) for the default and the
//! paper-sized configuration on the paper's dataset (432 windows, N = 5), the achieved
//! matrix-product GFLOP/s (FLOPs counted by [`hamnav_hamiltonian::matmul_flops`] for the
//! products the engine really runs) and the measured peak of a large matrix product on the
//! same machine in the same run; then the authors'-sized iteration (their quadrotor model,
//! 993k parameters, on 1728 windows of their data's shape) in both precisions, with the ratio
//! to their PyTorch code's time printed with where that time was measured (never as if
//! measured now). `hamnav bench navigate` measures the navigation loop ([`bench_navigate`]).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result};
use hamnav_hamiltonian::{
    Dataset, Dynamics, GradientMethod, InputMatrixConfig, Integrator, LossEvaluator, MassBlockConfig,
    ModelConfig, NeuralHamiltonian, PotentialConfig, Precision, RigidBody, TrainConfig, VelocityState,
    Window, matmul_flops, matmul_peak_gflops,
};

use crate::navigate::{
    NavigationStatus, RunOptions, Scenario, ScenarioConfig, load_scenario_assets, run_scenario,
};
use crate::shared::{Exit, check_range, find_upwards, stop_flag};
use crate::train::{DEFAULT_DATA, read_config};

/// What to benchmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum What {
    /// Seconds per training iteration and GFLOP/s of both training configurations.
    Train,
    /// The navigation loop on one thread: real-time factor and seconds per stage of the
    /// shipped forest and cluttered flights with the true model, no log.
    Navigate,
}

/// Options of this command.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The experiment.
    #[arg(value_enum)]
    pub what: What,
    /// The training dataset.
    #[arg(long, value_name = "FILE", default_value = DEFAULT_DATA)]
    pub data: PathBuf,
    /// Configurations to measure [default: configs/train.toml and configs/train-paper.toml].
    #[arg(long, value_name = "FILE")]
    pub config: Vec<PathBuf>,
    /// Minimum measured iterations per configuration.
    #[arg(long, default_value_t = 3)]
    pub iterations: usize,
    /// Minimum measuring time per configuration, s.
    #[arg(long, default_value_t = 5.0)]
    pub min_time_s: f64,
    /// Skip the authors'-sized rows (993k parameters on 1728 windows: about 5 GB of tapes in
    /// f64 and a minute or more per precision on 2 cores).
    #[arg(long)]
    pub no_authors: bool,
}

/// CPU time of this process so far, in seconds (the navigation loop's process clock, also
/// used by `eval.run.json`; `None` where it is not available).
fn process_cpu_s() -> Option<f64> {
    let s = hamnav_navigation::process_cpu_s();
    s.is_finite().then_some(s)
}

/// Runs the command; Ctrl-C (see [`crate::shared::stop_flag`]) stops it after the current
/// measurement (with status 130; it writes no files).
pub fn run(args: Args) -> Result<()> {
    check_range("--iterations", args.iterations as f64, 1.0, 1e6)?;
    check_range("--min-time-s", args.min_time_s, 0.0, 3600.0)?;
    match args.what {
        What::Train => match bench_train(&args, stop_flag()) {
            Err(e) if e.is::<Interrupted>() => Err(Exit::interrupted(
                "bench train: interrupted (Ctrl-C); the lines above are the measurements completed",
            )
            .into()),
            other => other,
        },
        What::Navigate => bench_navigate(),
    }
}

/// The error of a benchmark stopped by Ctrl-C.
#[derive(Debug, thiserror::Error)]
#[error("interrupted")]
pub struct Interrupted;

fn check(stop: &AtomicBool) -> Result<()> {
    if stop.load(Ordering::SeqCst) { Err(Interrupted.into()) } else { Ok(()) }
}

/// `bench train`; stops with [`Interrupted`] at the first check of `stop` after it is set
/// (between measurements and between iterations).
pub fn bench_train(args: &Args, stop: &AtomicBool) -> Result<()> {
    let configs: Vec<PathBuf> = if args.config.is_empty() {
        ["configs/train.toml", "configs/train-paper.toml"]
            .iter()
            .map(|c| find_upwards(c).with_context(|| format!("{c} not found (pass --config)")))
            .collect::<Result<_>>()?
    } else {
        args.config.clone()
    };
    let data = Dataset::read(&args.data).with_context(|| {
        format!("reading {} (run `cargo xtask generate-data` first)", args.data.display())
    })?;
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("dataset {}: {} windows, N = {}", args.data.display(), data.len(), data.steps());
    println!(
        "load average before the run: {}",
        load.split_whitespace().take(3).collect::<Vec<_>>().join(" ")
    );
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    check(stop)?;
    let peak1 = matmul_peak_gflops(1024, 1, false, 5);
    check(stop)?;
    // Under contention a two-thread product can measure below one thread: take the better
    // of the two-thread measurement and the one-thread peak times the threads as the peak.
    let peak = matmul_peak_gflops(1024, threads, false, 5).max(peak1 * threads as f64);
    check(stop)?;
    let peak32_1 = matmul_peak_gflops(1024, 1, true, 5);
    check(stop)?;
    let peak32 = matmul_peak_gflops(1024, threads, true, 5).max(peak32_1 * threads as f64);
    check(stop)?;
    println!(
        "matmul peak (faer, 1024^3, best of 5; on {threads} threads the better of the measured product and {threads} x one thread): \
         f64 {peak1:.1} GFLOP/s on 1 thread, {peak:.1} GFLOP/s on {threads} threads; f32 {peak32:.1} GFLOP/s on {threads} threads"
    );
    // Every core running its own one-thread product at the same time: what the cores deliver
    // together when all are busy (shared caches, memory and the host's scheduling included),
    // which the one-thread peak times the threads can overstate.
    let concurrent = concurrent_peak_gflops(threads, false);
    check(stop)?;
    let concurrent32 = concurrent_peak_gflops(threads, true);
    check(stop)?;
    println!(
        "matmul peak with all {threads} cores busy at once (one 1024^3 product per core, summed): f64 {concurrent:.1} GFLOP/s \
         ({:.1} per core), f32 {concurrent32:.1} GFLOP/s",
        concurrent / threads as f64
    );
    println!(
        "{:<34} {:>9} {:>8} {:>11} {:>12} {:>10} {:>9} {:>8} {:>12} {:>13}",
        "config",
        "precision",
        "params",
        "s/iteration",
        "CPU s/iter",
        "GFLOP/iter",
        "GFLOP/s",
        "of peak",
        "GFLOP/CPU-s",
        "of 1-core pk"
    );
    let peaks = Peaks { peak, peak1, peak32, peak32_1, concurrent, concurrent32, threads };
    for path in &configs {
        let config = read_config(path)?;
        let t = &config.training;
        let mut precisions = vec![t.precision];
        let other = if t.precision == Precision::F64 { Precision::F32 } else { Precision::F64 };
        precisions.push(other);
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("?");
        for precision in precisions {
            let tag = if precision == t.precision { "" } else { " (alt)" };
            let row = Row {
                label: format!("{name}{tag}"),
                model: &config.model,
                seed: config.seed,
                data: &data,
                substeps: t.substeps,
                gradient: t.gradient,
                threads: t.threads,
                chunk_windows: t.chunk_windows,
            };
            measure(args, &row, precision, &peaks, stop)?;
        }
        if t.lm.is_some() {
            check(stop)?;
            lm_products(args, path, &config, &data, stop)?;
        }
    }
    if !args.no_authors {
        authors_size(args, &peaks, stop)?;
    }
    println!(
        "CPU s/iter is the process CPU time per iteration ({} threads): on an otherwise idle machine s/iteration \
         approaches CPU s/iter / threads; a load average above {} means other processes share the cores. \
         GFLOP/CPU-s is the engine's product rate per busy core, against the one-core product peak",
        threads, threads
    );
    Ok(())
}

/// The measured matrix-product peaks of this run (GFLOP/s).
struct Peaks {
    peak: f64,
    peak1: f64,
    peak32: f64,
    peak32_1: f64,
    concurrent: f64,
    concurrent32: f64,
    threads: usize,
}

/// One measured configuration: a model structure on a dataset with the engine's settings.
struct Row<'a> {
    label: String,
    model: &'a ModelConfig,
    seed: u64,
    data: &'a Dataset,
    substeps: usize,
    gradient: GradientMethod,
    threads: usize,
    chunk_windows: usize,
}

/// Times full-batch iterations (loss and gradient, the training path) of `row` in
/// `precision`, prints its line of the table, and returns the seconds per iteration.
fn measure(
    args: &Args,
    row: &Row<'_>,
    precision: Precision,
    peaks: &Peaks,
    stop: &AtomicBool,
) -> Result<f64> {
    check(stop)?;
    let model = NeuralHamiltonian::new(row.model, row.seed)?;
    let mut ev = LossEvaluator::new(
        row.model,
        row.data,
        row.substeps,
        Some(row.gradient),
        precision,
        row.threads,
        row.chunk_windows,
    )?;
    let mut g = vec![0.0; model.num_params()];
    ev.evaluate(&model, Some(&mut g));
    let cpu0 = process_cpu_s();
    let start = Instant::now();
    let mut n = 0;
    while n < args.iterations || start.elapsed().as_secs_f64() < args.min_time_s {
        check(stop)?;
        ev.evaluate(&model, Some(&mut g));
        n += 1;
    }
    let s = start.elapsed().as_secs_f64() / n as f64;
    let cpu_s = match (cpu0, process_cpu_s()) {
        (Some(a), Some(b)) if b > a => Some((b - a) / n as f64),
        _ => None,
    };
    let cpu = cpu_s.map_or("-".to_string(), |c| format!("{c:.3}"));
    let flops = matmul_flops(row.model, row.data.len(), row.data.steps(), row.substeps, Some(row.gradient))?;
    let achieved = flops / s / 1e9;
    let f32_ = precision == Precision::F32;
    let p = if f32_ { peaks.peak32 } else { peaks.peak };
    let p1 = if f32_ { peaks.peak32_1 } else { peaks.peak1 };
    let per_cpu = cpu_s.map(|c| flops / c / 1e9);
    println!(
        "{:<34} {:>9} {:>8} {:>11.4} {:>12} {:>10.2} {:>9.1} {:>7.0}% {:>12} {:>13}",
        row.label,
        format!("{precision:?}").to_lowercase(),
        model.num_params(),
        s,
        cpu,
        flops / 1e9,
        achieved,
        100.0 * achieved / p,
        per_cpu.map_or("-".to_string(), |g| format!("{g:.1}")),
        per_cpu.map_or("-".to_string(), |g| format!("{:.0}%", 100.0 * g / p1)),
    );
    let busy = if f32_ { peaks.concurrent32 } else { peaks.concurrent };
    if busy > 0.0 && row.threads == peaks.threads {
        println!(
            "{:<34} the products alone need {:.3} s/iteration at the all-cores-busy peak ({:.0}% of it achieved)",
            "",
            flops / busy / 1e9,
            100.0 * achieved / busy
        );
    }
    Ok(s)
}

/// The authors' PyTorch code (SE3HamDL) on their quadrotor data at their size, per iteration:
/// a reference measured once, not by this command (see [`AUTHORS_PROVENANCE`]).
const AUTHORS_S_PER_ITERATION: (f64, f64) = (42.9, 50.1);

/// Where and when [`AUTHORS_S_PER_ITERATION`] was measured.
const AUTHORS_PROVENANCE: &str = "their code (SE3HamDL's PyTorch training script, which runs in f32 with torchdiffeq's \
     adjoint and a test-set forward pass in every step) on their quadrotor data (1728 windows, 993k parameters), \
     2-core AMD EPYC, measured side by side with hamnav by an earlier session and quoted in issue 22 (before this run); \
     not measured by this run";

/// The authors' quadrotor model structure (SE3HamDL's `SE3HamNODE` for 4 inputs): both blocks
/// of `M^-1` learned by width-400 networks with 4 linear layers, `V` and the 6 x 4 `B` by
/// width-400 networks with 3 (993,240 parameters here: their networks' 993,237 and the
/// potential's linear term `w`).
fn authors_model() -> ModelConfig {
    ModelConfig {
        inputs: 4,
        linear_mass: MassBlockConfig::Learned {
            hidden: vec![400, 400, 400],
            scale: 1.0 / 0.027,
            epsilon: 0.01,
            init_output_gain: 0.01,
        },
        angular_mass: MassBlockConfig::Learned {
            hidden: vec![400, 400, 400],
            scale: 1e4,
            epsilon: 0.01,
            init_output_gain: 0.01,
        },
        potential: PotentialConfig::Learned { hidden: vec![400, 400], scale: 0.27, init_output_gain: 0.01 },
        input_matrix: InputMatrixConfig::Learned {
            hidden: vec![400, 400],
            scale: 1.0,
            init_output_gain: 0.01,
            normalized: true,
            control_rms: None,
        },
    }
}

/// Windows of the authors' dataset's shape (SE3HamDL's quadrotor data arranged with 5 points:
/// 18 flights x 96 windows, N = 4 steps at 240 Hz, 4 rotor thrusts held per window),
/// simulated with the true quadrotor of `configs/quadrotor.urdf` from seeded random states
/// near hover (their data are not shipped; an iteration's cost depends on the shapes only).
fn authors_shaped_data(body: &RigidBody) -> Result<Dataset> {
    use hamnav_lie::nalgebra::{Vector3, Vector6};
    use rand::{Rng, SeedableRng};
    let mut dynamics = Dynamics::new(body);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2021);
    let hover = body.mass_kg() * body.gravity_m_s2() / 4.0;
    let dt = 1.0 / 240.0;
    let mut windows = Vec::with_capacity(18 * 96);
    for i in 0..18 * 96 {
        let mut r = || 2.0 * rng.random::<f64>() - 1.0;
        let rot = hamnav_lie::so3_exp(&Vector3::new(0.5 * r(), 0.5 * r(), 3.0 * r()));
        let mut x = VelocityState {
            q: hamnav_lie::coords_from_pose(&Vector3::zeros(), &rot),
            zeta: Vector6::new(0.5 * r(), 0.5 * r(), 0.5 * r(), r(), r(), r()),
        };
        let u: Vec<f64> = (0..4).map(|_| hover * (1.0 + 0.1 * r())).collect();
        let (mut t, mut q, mut zeta) = (vec![0.0], vec![x.q], vec![x.zeta]);
        for k in 1..=4 {
            x = dynamics.step_velocity(&x, &u, dt, Integrator::LieRk4)?;
            t.push(k as f64 * dt);
            q.push(x.q);
            zeta.push(x.zeta);
        }
        windows.push(Window {
            flight: (i / 96) as u32,
            index: (i % 96) as u32,
            t_s: t,
            q,
            zeta,
            u,
            position_offset_m: Vector3::zeros(),
        });
    }
    Ok(Dataset { windows })
}

/// The authors'-sized iteration in both precisions, with the ratio to their figure (printed
/// with its provenance).
fn authors_size(args: &Args, peaks: &Peaks, stop: &AtomicBool) -> Result<()> {
    check(stop)?;
    let quad = find_upwards("configs/train-quadrotor.toml")
        .context("configs/train-quadrotor.toml not found (the quadrotor truth of the authors'-sized rows)")?;
    let body = read_config(&quad)?.evaluation.truth.rigid_body()?;
    let data = authors_shaped_data(&body)?;
    let model = authors_model()
        .with_control_rms_from(&data.windows.iter().map(|w| w.u.as_slice()).collect::<Vec<_>>());
    let threads = peaks.threads;
    println!(
        "authors' size: their quadrotor model structure ({} parameters) on {} windows of their data's shape (N = {}, \
         240 Hz, simulated), back-propagation, {threads} threads, one chunk per thread",
        NeuralHamiltonian::new(&model, 1)?.num_params(),
        data.len(),
        data.steps()
    );
    let mut times = Vec::new();
    for precision in [Precision::F64, Precision::F32] {
        let row = Row {
            label: "authors' size (quadrotor, 1728 w)".to_string(),
            model: &model,
            seed: 1,
            data: &data,
            substeps: 1,
            gradient: GradientMethod::Backprop,
            threads,
            chunk_windows: data.len().div_ceil(threads),
        };
        times.push((precision, measure(args, &row, precision, peaks, stop)?));
    }
    let (lo, hi) = AUTHORS_S_PER_ITERATION;
    println!("reference: {lo}-{hi} s per iteration, {AUTHORS_PROVENANCE}");
    for (precision, s) in times {
        println!(
            "  hamnav {} {s:.3} s per iteration (measured now): {:.1}-{:.1}x faster than that reference",
            format!("{precision:?}").to_lowercase(),
            lo / s,
            hi / s
        );
    }
    Ok(())
}

/// Times the Gauss-Newton products of a configuration with a Levenberg-Marquardt phase: one
/// `J^T J` and `J^T r` over the whole dataset, the cost of one step of that phase (the damped
/// solves and trial losses come on top).
/// The summed rate of `threads` one-thread products running at the same time.
fn concurrent_peak_gflops(threads: usize, f32_: bool) -> f64 {
    std::thread::scope(|scope| {
        let handles: Vec<_> =
            (0..threads).map(|_| scope.spawn(move || matmul_peak_gflops(1024, 1, f32_, 5))).collect();
        handles.into_iter().map(|h| h.join().unwrap_or(0.0)).sum()
    })
}

fn lm_products(
    args: &Args,
    path: &std::path::Path,
    config: &TrainConfig,
    data: &Dataset,
    stop: &AtomicBool,
) -> Result<()> {
    let t = &config.training;
    let model = NeuralHamiltonian::new(&config.model, config.seed)?;
    let mut ev = LossEvaluator::new(
        &config.model,
        data,
        t.substeps,
        Some(GradientMethod::Backprop),
        Precision::F64,
        t.threads,
        t.chunk_windows,
    )?;
    let p = model.num_params();
    let (mut jtj, mut jtr) = (vec![0.0; p * p], vec![0.0; p]);
    ev.gauss_newton(&model, &mut jtj, &mut jtr).context("Gauss-Newton products need f64 back-propagation")?;
    let cpu0 = process_cpu_s();
    let start = Instant::now();
    let mut n = 0;
    while n < args.iterations || start.elapsed().as_secs_f64() < args.min_time_s {
        check(stop)?;
        ev.gauss_newton(&model, &mut jtj, &mut jtr);
        n += 1;
    }
    let s = start.elapsed().as_secs_f64() / n as f64;
    let cpu = match (cpu0, process_cpu_s()) {
        (Some(a), Some(b)) if b > a => format!("{:.3}", (b - a) / n as f64),
        _ => "-".to_string(),
    };
    let rows = 12 * data.len() * data.steps();
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("?");
    println!(
        "{name}: Levenberg-Marquardt products J^T J and J^T r ({rows} residuals x {p} params) in {s:.4} s \
         ({cpu} CPU s) per step"
    );
    Ok(())
}

/// `hamnav bench navigate`: the shipped forest and cluttered flights with the true model and
/// the governor, no log, on this thread; prints the real-time factor (simulated over wall and
/// over the thread's CPU time) and the seconds of each stage.
pub fn bench_navigate() -> Result<()> {
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("bench navigate: one thread, true model, governor, no log (load average {})", load.trim());
    for scenario in [Scenario::Forest, Scenario::Cluttered] {
        let rel = format!("configs/navigate-{}.toml", scenario.name());
        let path = find_upwards(&rel).with_context(|| format!("{rel} not found"))?;
        let config = ScenarioConfig::from_file(&path)?;
        let (robot, _, _) = load_scenario_assets(&config)?;
        let options =
            RunOptions { model_label: "true".into(), stop: Some(stop_flag()), ..Default::default() };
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
