//! `hamnav import-data`: flight logs from CSV, NPY/NPZ arrays, PX4 ULog or ROS 2 bags into the MCAP dataset format,
//! so that users can train on their own flights. The windows are formed from holds of
//! constant control (or fixed-length windows), shifted to start at position 0 (paper
//! section 3.1) and checked like every dataset (see `docs/dataset-format.md`). The control
//! timing is explicit (`--control-timing`, with a warning when the data fit the other one
//! better); NPZ archives may hold per-window arrays; the test split may come from its own
//! files (`--test-input`). PX4 ULog files are converted to hamnav's frames and resampled onto
//! one clock first (`--ulog-*`, `--rate-hz`, `--time-range`, ...; see `docs/real-data.md`), and so
//! are ROS 2 bags in MCAP with CDR messages (`--ros2-*`, the same clock and segment flags),
//! and the conversion's report (topics, rates, gaps, dropped samples, segments) is printed.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use hamnav_hamiltonian::{
    ControlTiming, Dataset, DatasetMeta, ImportFormat, ImportOptions, ImportReport, Ros2Options, Ros2Time,
    UlogInput, UlogOptions, UlogPose, VelocityFrame, WindowControl, Windowing, import_files,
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
    /// A PX4 ULog flight log (.ulg).
    Ulog,
    /// A ROS 2 bag in MCAP with CDR messages (.mcap).
    Ros2,
}

/// The control of a fixed window whose logged control varies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum WindowControlArg {
    /// The control must be constant within each window.
    Constant,
    /// The window's first control.
    First,
    /// The mean of the controls over the window's intervals.
    Mean,
}

/// The PX4 actuator topic giving the input.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum UlogInputArg {
    /// `actuator_motors.control[12]`: normalised motor commands.
    Motors,
    /// `actuator_controls_0.control[8]`: normalised torque and thrust setpoints.
    Controls,
    /// `actuator_outputs.output[16]`: the mixer's outputs.
    Outputs,
}

/// The PX4 pose topics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum UlogPoseArg {
    /// vehicle_attitude + vehicle_local_position when logged, else vehicle_odometry.
    Auto,
    /// vehicle_attitude + vehicle_local_position.
    Attitude,
    /// vehicle_odometry.
    Odometry,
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
    /// With fixed windows, the control of a window whose logged control varies within it
    /// [default: mean for ULog files, constant otherwise].
    #[arg(long, value_enum)]
    pub window_control: Option<WindowControlArg>,
    /// ULog: the actuator topic giving the input.
    #[arg(long, value_enum, default_value = "motors")]
    pub ulog_input: UlogInputArg,
    /// ULog: use input channels 0..N [default: every channel finite and non-zero somewhere].
    #[arg(long, value_name = "N")]
    pub ulog_input_channels: Option<usize>,
    /// ULog: the pose topics.
    #[arg(long, value_enum, default_value = "auto")]
    pub ulog_pose: UlogPoseArg,
    /// ULog: resample onto a uniform clock at this rate [default: the attitude's times].
    #[arg(long, value_name = "HZ")]
    pub rate_hz: Option<f64>,
    /// ULog: keep samples on the ground too (by default only those where
    /// vehicle_land_detected.landed is false are kept).
    #[arg(long)]
    pub include_ground: bool,
    /// ULog: keep only samples in START:END seconds since the log's start.
    #[arg(long, value_name = "START:END", value_parser = parse_time_range)]
    pub time_range: Option<(f64, f64)>,
    /// ULog: keep only samples at least this fast (m/s).
    #[arg(long, value_name = "M_S", default_value_t = 0.0)]
    pub min_speed: f64,
    /// ULog: a topic silent longer than this (s) drops the samples around the gap [default:
    /// 5 times each topic's median interval].
    #[arg(long, value_name = "S")]
    pub max_gap: Option<f64>,
    /// ULog: the test split from the same files (or --test-input) cut to START:END seconds,
    /// e.g. the last seconds of a single flight.
    #[arg(long, value_name = "START:END", value_parser = parse_time_range, conflicts_with = "test_flights")]
    pub test_time_range: Option<(f64, f64)>,
    /// ULog: keep vehicle_local_position messages that PX4 marks invalid (xy/z/v_xy/v_z_valid
    /// false, e.g. no GPS fix yet).
    #[arg(long)]
    pub ignore_position_validity: bool,
    /// ROS 2: the nav_msgs/msg/Odometry topic giving the state [default: the bag's only one].
    #[arg(long, value_name = "TOPIC")]
    pub ros2_odometry: Option<String>,
    /// ROS 2: a geometry_msgs/msg/PoseStamped topic giving the pose (with --ros2-twist).
    #[arg(long, value_name = "TOPIC")]
    pub ros2_pose: Option<String>,
    /// ROS 2: a geometry_msgs/msg/TwistStamped topic giving the velocities (with --ros2-pose).
    #[arg(long, value_name = "TOPIC")]
    pub ros2_twist: Option<String>,
    /// ROS 2: the input topic (px4_msgs/msg/ActuatorMotors, mavros_msgs/msg/RCOut or
    /// geometry_msgs/msg/WrenchStamped) [default: the bag's only one].
    #[arg(long, value_name = "TOPIC")]
    pub ros2_input: Option<String>,
    /// ROS 2: use input channels 0..N [default: every channel finite and non-zero somewhere].
    #[arg(long, value_name = "N")]
    pub ros2_input_channels: Option<usize>,
    /// ROS 2: time messages by their header stamps (the bag's log time for px4_msgs) or every
    /// message by the bag's log time.
    #[arg(long, value_enum, default_value = "header")]
    pub ros2_time: Ros2TimeArg,
}

/// How the messages of a ROS 2 bag are timed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Ros2TimeArg {
    /// By `header.stamp` (px4_msgs, which have no header, by the bag's log time).
    Header,
    /// Every message by the bag's log time.
    Log,
}

fn parse_time_range(s: &str) -> std::result::Result<(f64, f64), String> {
    let (a, b) = s.split_once(':').ok_or_else(|| format!("`{s}`: expected START:END in seconds"))?;
    let a: f64 = a.trim().parse().map_err(|_| format!("`{a}`: START is not a number"))?;
    let b: f64 = b.trim().parse().map_err(|_| format!("`{b}`: END is not a number"))?;
    if !(a.is_finite() && b.is_finite() && a < b) {
        return Err(format!("`{s}`: START must be less than END"));
    }
    Ok((a, b))
}

/// Prints what the ULog conversions did.
fn print_ulog_report(report: &ImportReport) {
    for u in &report.ulog {
        println!(
            "{}: {}, {:.1} s; clock: {} ({} samples); body rates: {}",
            u.file.display(),
            u.source,
            u.duration_s,
            u.clock,
            u.clock_samples,
            u.body_rates
        );
        println!(
            "  {:<26} {:>8} {:>8} {:>8} {:>11} {:>9} {:>9} {:>5}",
            "topic", "messages", "dropped", "rate_hz", "median_dt_s", "max_dt_s", "gap_s", "gaps"
        );
        for t in &u.topics {
            println!(
                "  {:<26} {:>8} {:>8} {:>8.1} {:>11.4} {:>9.4} {:>9.4} {:>5}",
                t.topic,
                t.messages,
                t.dropped_messages,
                t.rate_hz,
                t.median_interval_s,
                t.max_interval_s,
                t.gap_threshold_s,
                t.gaps
            );
        }
        println!("  input: {} channels {:?}: {}", u.input_topic, u.input_channels, u.input_meaning);
        println!("  frames: {}", u.frames);
        let segments: Vec<String> =
            u.segments.iter().map(|s| format!("{:.2}-{:.2} s ({})", s.start_s, s.end_s, s.samples)).collect();
        println!(
            "  kept {} of {} samples in {} segment(s): {}",
            u.kept_samples,
            u.clock_samples,
            u.segments.len(),
            segments.join(", ")
        );
        if !u.dropped.is_empty() {
            let dropped: Vec<String> = u.dropped.iter().map(|(k, v)| format!("{v} {k}")).collect();
            println!("  dropped: {}", dropped.join(", "));
        }
        if u.source == "PX4 ULog" {
            println!("  logger dropouts: {} ({} ms)", u.dropouts, u.dropout_total_ms);
        }
    }
    if !report.ulog.is_empty() {
        match report.held_control_residual {
            Some(r) => println!(
                "  held input: {} of {} windows had a varying input; residual {:.3} (0: constant within windows)",
                report.varying_control_windows, report.windows, r
            ),
            None => println!("  held input: constant"),
        }
    }
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    // Past 1e-2 a "rotation" may be 1% off orthonormal, and controls that change by 10% within
    // a hold would count as one constant control: such data is not what it claims to be.
    crate::shared::check_range("--rotation-tolerance", args.rotation_tolerance, 0.0, 1e-2)?;
    crate::shared::check_range("--control-tolerance", args.control_tolerance, 0.0, 0.1)?;
    if let Some((a, b)) = args.test_time_range {
        match args.time_range {
            Some((c, d)) if d <= a || b <= c => {}
            _ => bail!(
                "--test-time-range {a}:{b}: the training split must not hold the test samples; give it a \
                 --time-range that does not overlap"
            ),
        }
    }
    // Logs whose input changes at every actuator message: fixed windows hold its mean.
    let is_log = match args.format {
        Some(f) => matches!(f, FormatArg::Ulog | FormatArg::Ros2),
        None => args
            .input
            .iter()
            .any(|p| matches!(ImportFormat::from_path(p), Some(ImportFormat::Ulog | ImportFormat::Ros2))),
    };
    let options = ImportOptions {
        format: args.format.map(|f| match f {
            FormatArg::Csv => ImportFormat::Csv,
            FormatArg::Npy => ImportFormat::Npy,
            FormatArg::Npz => ImportFormat::Npz,
            FormatArg::Ulog => ImportFormat::Ulog,
            FormatArg::Ros2 => ImportFormat::Ros2,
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
        window_control: match args.window_control {
            Some(WindowControlArg::Constant) => WindowControl::Constant,
            Some(WindowControlArg::First) => WindowControl::First,
            Some(WindowControlArg::Mean) => WindowControl::Mean,
            None if is_log => WindowControl::Mean,
            None => WindowControl::Constant,
        },
        ulog: UlogOptions {
            input: match args.ulog_input {
                UlogInputArg::Motors => UlogInput::Motors,
                UlogInputArg::Controls => UlogInput::Controls,
                UlogInputArg::Outputs => UlogInput::Outputs,
            },
            input_channels: args.ulog_input_channels,
            pose: match args.ulog_pose {
                UlogPoseArg::Auto => UlogPose::Auto,
                UlogPoseArg::Attitude => UlogPose::AttitudeLocalPosition,
                UlogPoseArg::Odometry => UlogPose::Odometry,
            },
            rate_hz: args.rate_hz,
            airborne_only: !args.include_ground,
            time_range_s: args.time_range,
            min_speed_m_s: args.min_speed,
            max_gap_s: args.max_gap,
            require_valid_position: !args.ignore_position_validity,
        },
        ros2: Ros2Options {
            odometry_topic: args.ros2_odometry.clone(),
            pose_topic: args.ros2_pose.clone(),
            twist_topic: args.ros2_twist.clone(),
            input_topic: args.ros2_input.clone(),
            input_channels: args.ros2_input_channels,
            time: match args.ros2_time {
                Ros2TimeArg::Header => Ros2Time::Header,
                Ros2TimeArg::Log => Ros2Time::Log,
            },
            rate_hz: args.rate_hz,
            time_range_s: args.time_range,
            min_speed_m_s: args.min_speed,
            max_gap_s: args.max_gap,
        },
    };
    let (dataset, report) = import_files(&args.input, &options)?;
    print_ulog_report(&report);
    for w in &report.warnings {
        eprintln!("import-data: warning: {}: {w}", args.input[0].display());
    }
    // A separate test split: the same options, the training split's N and inputs.
    let separate_test = if args.test_input.is_empty() && args.test_time_range.is_none() {
        None
    } else {
        let mut test_options = ImportOptions {
            steps: Some(report.steps),
            expected_input_dim: Some(report.input_dim),
            ..options.clone()
        };
        if let Some(range) = args.test_time_range {
            test_options.ulog.time_range_s = Some(range);
            test_options.ros2.time_range_s = Some(range);
        }
        let test_files = if args.test_input.is_empty() { &args.input } else { &args.test_input };
        let (test, test_report) = import_files(test_files, &test_options)
            .with_context(|| "--test-input / --test-time-range: importing the test split".to_string())?;
        print_ulog_report(&test_report);
        for w in &test_report.warnings {
            eprintln!("import-data: warning: {}: {w}", test_files[0].display());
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
    let mut config = format!(
        "inputs = {:?}\ntest_inputs = {:?}\ncontrol_timing = {:?}\nwindowing = {:?}\nsteps = {}\nvelocity_frame = {:?}\nrotation_tolerance = {:e}\ncontrol_tolerance = {:e}\ntest_flights = {}\nwindow_control = {:?}\n",
        args.input.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        args.test_input.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        options.control_timing.name(),
        format!("{:?}", args.windowing).to_lowercase(),
        report.steps,
        format!("{:?}", args.velocity_frame).to_lowercase(),
        args.rotation_tolerance,
        args.control_tolerance,
        args.test_flights,
        options.window_control.name()
    );
    // What a ULog or ROS 2 import read, for the metadata: the options, the input and the frames.
    let mut extra = std::collections::BTreeMap::new();
    let ros2 = report.ulog.first().filter(|u| u.source != "PX4 ULog");
    if let Some(u) = ros2 {
        let o = &options.ros2;
        config.push_str(&format!(
            "ros2_odometry = {:?}\nros2_pose = {:?}\nros2_twist = {:?}\nros2_input = {:?}\nros2_input_channels = {:?}\n\
             ros2_time = {:?}\nrate_hz = {}\ntime_range_s = {}\ntest_time_range_s = {}\nmin_speed_m_s = {:e}\nmax_gap_s = {}\n",
            o.odometry_topic.as_deref().unwrap_or(""),
            o.pose_topic.as_deref().unwrap_or(""),
            o.twist_topic.as_deref().unwrap_or(""),
            u.input_topic,
            u.input_channels,
            format!("{:?}", args.ros2_time).to_lowercase(),
            o.rate_hz.map_or("\"pose\"".to_string(), |r| format!("{r:e}")),
            o.time_range_s.map_or("\"all\"".to_string(), |(a, b)| format!("[{a:e}, {b:e}]")),
            args.test_time_range.map_or("\"none\"".to_string(), |(a, b)| format!("[{a:e}, {b:e}]")),
            o.min_speed_m_s,
            o.max_gap_s.map_or("\"5 median intervals\"".to_string(), |g| format!("{g:e}")),
        ));
        extra.insert("source_format".to_string(), "ros2-mcap-cdr".to_string());
        extra.insert("frames".to_string(), u.frames.clone());
    }
    if let Some(u) = report.ulog.first().filter(|u| u.source == "PX4 ULog") {
        let o = &options.ulog;
        config.push_str(&format!(
            "ulog_input = {:?}\nulog_input_channels = {:?}\nulog_pose = {:?}\nrate_hz = {}\nairborne_only = {}\n\
             time_range_s = {}\ntest_time_range_s = {}\nmin_speed_m_s = {:e}\nmax_gap_s = {}\nrequire_valid_position = {}\n",
            o.input.name(),
            u.input_channels,
            format!("{:?}", args.ulog_pose).to_lowercase(),
            o.rate_hz.map_or("\"attitude\"".to_string(), |r| format!("{r:e}")),
            o.airborne_only,
            o.time_range_s.map_or("\"all\"".to_string(), |(a, b)| format!("[{a:e}, {b:e}]")),
            args.test_time_range.map_or("\"none\"".to_string(), |(a, b)| format!("[{a:e}, {b:e}]")),
            o.min_speed_m_s,
            o.max_gap_s.map_or("\"5 median intervals\"".to_string(), |g| format!("{g:e}")),
            o.require_valid_position,
        ));
        extra.insert("source_format".to_string(), "px4-ulog".to_string());
        extra.insert(
            "frames".to_string(),
            "world ENU, body FLU, R = world_from_body (converted from PX4's NED / FRD)".to_string(),
        );
    }
    if let Some(u) = report.ulog.first() {
        extra.insert(
            "input".to_string(),
            format!("{} {:?}: {}", u.input_topic, u.input_channels, u.input_meaning),
        );
        extra.insert("input_topic".to_string(), u.input_topic.clone());
        extra.insert(
            "input_channels".to_string(),
            u.input_channels.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(","),
        );
    }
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
            extra: extra.clone(),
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
