//! `hamnav import-data`: flight logs from CSV or NPY/NPZ arrays into the MCAP dataset format,
//! so that users can train on their own flights. The windows are formed from holds of
//! constant control (or fixed-length windows), shifted to start at position 0 (paper
//! section 3.1) and checked like every dataset (see `docs/dataset-format.md`). The control
//! timing is explicit (`--control-timing`, with a warning when the data fit the other one
//! better); NPZ archives may hold per-window arrays; the test split may come from its own
//! files (`--test-input`).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use hamnav_hamiltonian::{
    ControlTiming, Dataset, DatasetMeta, ImportFormat, ImportOptions, VelocityFrame, Windowing, import_files,
};

/// The input layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FormatArg {
    /// Comma-separated values with a header row.
    Csv,
    /// One 2-D NumPy array (samples x columns).
    Npy,
    /// A NumPy archive of named arrays.
    Npz,
}

/// How windows are formed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum WindowingArg {
    /// From holds of constant control.
    Holds,
    /// Consecutive windows of exactly --steps steps (constant control required).
    Fixed,
}

/// The frame of the logged velocities.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FrameArg {
    /// Body frame.
    Body,
    /// World frame (converted to the body frame).
    World,
}

/// Which interval a logged control acted on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TimingArg {
    /// Sample k's control acts from t_k until t_(k+1) (what `generate-data` logs).
    AppliesFromSample,
    /// Sample k's control acted from t_(k-1) until t_k: it produced sample k (shifted back one
    /// sample on import).
    ProducedSample,
}

/// Options of this command.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input file(s); each is one flight unless it has a `flight` column or array.
    #[arg(long, value_name = "FILE", required = true, num_args = 1..)]
    pub input: Vec<PathBuf>,
    /// The input layout [default: from the file extension].
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
    /// The folder the dataset is written to.
    #[arg(long, value_name = "DIR", default_value = "datasets")]
    pub out: PathBuf,
    /// Output name: writes `<NAME>-train.mcap` (and `<NAME>-test.mcap` with --test-flights)
    /// [default: the first input's file stem].
    #[arg(long)]
    pub name: Option<String>,
    /// The robot named in the metadata.
    #[arg(long, default_value = "robot")]
    pub robot: String,
    /// How windows are formed.
    #[arg(long, value_enum, default_value = "holds")]
    pub windowing: WindowingArg,
    /// Steps N per window [default with holds: the most common hold length].
    #[arg(long)]
    pub steps: Option<usize>,
    /// The frame of the logged linear and angular velocities.
    #[arg(long, value_enum, default_value = "body")]
    pub velocity_frame: FrameArg,
    /// Largest accepted max |R^T R - I| (and quaternion norm error); rotations are then
    /// projected onto SO(3).
    #[arg(long, default_value_t = 1e-6)]
    pub rotation_tolerance: f64,
    /// Controls closer than this (relative to max(1, |u|)) count as one hold.
    #[arg(long, default_value_t = 1e-9)]
    pub control_tolerance: f64,
    /// Column names of an NPY array, comma-separated [default:
    /// t,px,py,pz,r11,...,r33,vx,vy,vz,wx,wy,wz,u0,u1,...].
    #[arg(long, value_delimiter = ',')]
    pub columns: Option<Vec<String>>,
    /// Required control dimension (e.g. the model's input dimension).
    #[arg(long)]
    pub input_dim: Option<usize>,
    /// Put the last K flights in `<NAME>-test.mcap`.
    #[arg(long, default_value_t = 0)]
    pub test_flights: usize,
    /// The test split from separate file(s), imported with the same options and N, into
    /// `<NAME>-test.mcap` (instead of --test-flights).
    #[arg(long, value_name = "FILE", num_args = 1.., conflicts_with = "test_flights")]
    pub test_input: Vec<PathBuf>,
    /// Which interval a logged control acted on [default: applies-from-sample]. A warning is
    /// printed when the data fit the other timing markedly better (one-step fits of both).
    #[arg(long, value_enum, default_value = "applies-from-sample")]
    pub control_timing: TimingArg,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    // Past 1e-2 a "rotation" may be 1% off orthonormal, and controls that change by 10% within
    // a hold would count as one constant control: such data is not what it claims to be.
    crate::cli::check_range("--rotation-tolerance", args.rotation_tolerance, 0.0, 1e-2)?;
    crate::cli::check_range("--control-tolerance", args.control_tolerance, 0.0, 0.1)?;
    let options = ImportOptions {
        format: args.format.map(|f| match f {
            FormatArg::Csv => ImportFormat::Csv,
            FormatArg::Npy => ImportFormat::Npy,
            FormatArg::Npz => ImportFormat::Npz,
        }),
        windowing: match args.windowing {
            WindowingArg::Holds => Windowing::Holds,
            WindowingArg::Fixed => Windowing::Fixed,
        },
        steps: args.steps,
        velocity_frame: match args.velocity_frame {
            FrameArg::Body => VelocityFrame::Body,
            FrameArg::World => VelocityFrame::World,
        },
        rotation_tolerance: args.rotation_tolerance,
        control_tolerance: args.control_tolerance,
        columns: args.columns.clone(),
        expected_input_dim: args.input_dim,
        control_timing: match args.control_timing {
            TimingArg::AppliesFromSample => ControlTiming::AppliesFromSample,
            TimingArg::ProducedSample => ControlTiming::ProducedSample,
        },
    };
    let (dataset, report) = import_files(&args.input, &options)?;
    for w in &report.warnings {
        eprintln!("import-data: warning: {}: {w}", args.input[0].display());
    }
    // A separate test split: the same options, the training split's N and inputs.
    let separate_test = if args.test_input.is_empty() {
        None
    } else {
        let test_options = ImportOptions {
            steps: Some(report.steps),
            expected_input_dim: Some(report.input_dim),
            ..options.clone()
        };
        let (test, test_report) = import_files(&args.test_input, &test_options)
            .with_context(|| "--test-input: importing the test split".to_string())?;
        for w in &test_report.warnings {
            eprintln!("import-data: warning: {}: {w}", args.test_input[0].display());
        }
        Some(test)
    };
    let name = match &args.name {
        Some(n) => n.clone(),
        None => args.input[0]
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "imported".to_string()),
    };
    if name.is_empty() || name.contains(['/', '\\']) {
        bail!("--name {name:?}: must be a non-empty file name without separators");
    }
    let flights = dataset.flight_ids();
    if args.test_flights >= flights.len() && args.test_flights > 0 {
        bail!(
            "--test-flights {}: the input has only {} flights; at least one must stay for training",
            args.test_flights,
            flights.len()
        );
    }
    let first_test = flights[flights.len() - args.test_flights..].first().copied().unwrap_or(u32::MAX);
    let (test, train): (Vec<_>, Vec<_>) = dataset.windows.into_iter().partition(|w| w.flight >= first_test);
    let test = match separate_test {
        Some(t) => t.windows,
        None => test,
    };
    let config = format!(
        "inputs = {:?}\ntest_inputs = {:?}\ncontrol_timing = {:?}\nwindowing = {:?}\nsteps = {}\nvelocity_frame = {:?}\nrotation_tolerance = {:e}\ncontrol_tolerance = {:e}\ntest_flights = {}\n",
        args.input.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        args.test_input.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        options.control_timing.name(),
        format!("{:?}", args.windowing).to_lowercase(),
        report.steps,
        format!("{:?}", args.velocity_frame).to_lowercase(),
        args.rotation_tolerance,
        args.control_tolerance,
        args.test_flights
    );
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    println!(
        "read {} samples in {} flights: {} windows of N = {} steps, {} inputs ({} holds and {} sample intervals left out)",
        report.samples,
        report.flights,
        report.windows,
        report.steps,
        report.input_dim,
        report.dropped_holds,
        report.dropped_intervals
    );
    // Both splits are written under temporary names and renamed into place together; a test
    // split this import does not make is removed, so that no test split of an earlier import
    // sits beside the new training split (`train` would evaluate on it).
    let path = |split: &str| args.out.join(format!("{name}-{split}.mcap"));
    let partial = |split: &str| args.out.join(format!(".{name}-{split}.mcap.partial"));
    let mut written = Vec::new();
    for (split, windows) in [("train", train), ("test", test)] {
        if windows.is_empty() {
            continue;
        }
        let ds = Dataset { windows };
        let meta = DatasetMeta {
            robot: args.robot.clone(),
            split: split.to_string(),
            source: format!("hamnav import-data {}", env!("CARGO_PKG_VERSION")),
            seed: None,
            config: config.clone(),
            extra: Default::default(),
        };
        ds.write(partial(split), &meta)?;
        written.push((split, ds.len(), ds.flight_ids().len()));
    }
    for &(split, windows, flights) in &written {
        std::fs::rename(partial(split), path(split))
            .with_context(|| format!("cannot write {}", path(split).display()))?;
        println!("wrote {}: {windows} {split} windows in {flights} flights", path(split).display());
    }
    if !written.iter().any(|w| w.0 == "test") && path("test").exists() {
        std::fs::remove_file(path("test"))
            .with_context(|| format!("cannot remove the earlier test split {}", path("test").display()))?;
        println!(
            "removed {}: a test split of an earlier import (this one has none; --test-flights K makes one)",
            path("test").display()
        );
    }
    Ok(())
}
