//! PX4 ULog flight logs into the importer's per-sample arrays ([`SampleTable`]): the pose,
//! body velocities and input topics read with the `px4-ulog` parser, converted from PX4's
//! frames (world NED, body FRD) to hamnav's (world ENU, body FLU, `R = world_from_body`),
//! resampled onto one clock, and cut into segments (one flight label each) that
//! [`import_files`](crate::import_files) then windows like any other format.
//!
//! Topics (instance 0 of each):
//! - pose: `vehicle_attitude` (`q[4]`, Hamilton `w x y z`, `world_from_body` NED from FRD) with
//!   `vehicle_local_position` (`x y z`, `vx vy vz`, NED), or `vehicle_odometry` (`position`,
//!   `q`, `velocity`, `angular_velocity`) when those are missing or asked for;
//! - body rates: `vehicle_angular_velocity` (`xyz`, FRD), else the odometry's, else the
//!   attitude's derivative `log(R_i^T R_(i+1)) / dt`;
//! - input ([`UlogInput`]): `actuator_motors.control[12]`, `actuator_controls_0.control[8]`
//!   or `actuator_outputs.output[16]`;
//! - airborne flag: `vehicle_land_detected.landed`, when present.
//!
//! State topics are timed by `timestamp_sample` when they have it (the time of the
//! measurement), the input by `timestamp` (when the command was published); times are seconds
//! since the log's start (the ULog header's timestamp).
//!
//! Resampling: the clock is the attitude's (or odometry's) times, or a uniform grid
//! ([`UlogOptions::rate_hz`]). Position and velocities are interpolated linearly, the attitude
//! is slerped, and the input is *held*: a sample's control is the last command published at
//! or before it, so it acts from its sample on ([`ControlTiming::AppliesFromSample`](crate::ControlTiming)).
//! A clock sample is dropped (and the segment split there) when a topic is silent around it
//! for longer than the gap threshold, when it lies outside a topic's span, the time range,
//! the airborne part or below the minimum speed, or when the held input is not finite (PX4
//! logs NaN for stopped motors). Everything is counted in [`UlogReport`].

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use hamnav_lie::{Vector12, coords_from_pose, so3_log};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3, Vector6};
use px4_ulog::stream_parser::model::{Completeness, FlattenedFieldType};
use px4_ulog::stream_parser::{Message, SimpleCallbackResult, read_file_with_simple_callback};

use crate::samples::{ImportError, SampleTable, check_resampling};

/// The most samples a uniform clock may have (5.5 hours at 1 kHz).
const MAX_CLOCK_SAMPLES: usize = 20_000_000;

/// The ULog header's magic bytes (`ULog`, then `0x01 0x12 0x35`).
pub const ULOG_MAGIC: [u8; 7] = [0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35];

/// Which actuator topic gives the model's input `u`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum UlogInput {
    /// `actuator_motors.control[12]`: normalised motor thrust commands (PX4 1.13 and later).
    #[default]
    Motors,
    /// `actuator_controls_0.control[8]`: normalised roll, pitch, yaw torque and thrust
    /// setpoints (PX4 before 1.14).
    Controls,
    /// `actuator_outputs.output[16]`: the mixer's outputs (PWM or normalised, per airframe).
    Outputs,
}

impl UlogInput {
    /// The topic.
    pub fn topic(self) -> &'static str {
        match self {
            Self::Motors => "actuator_motors",
            Self::Controls => "actuator_controls_0",
            Self::Outputs => "actuator_outputs",
        }
    }

    /// The array field holding the channels.
    pub fn field(self) -> &'static str {
        match self {
            Self::Motors | Self::Controls => "control",
            Self::Outputs => "output",
        }
    }

    /// The number of channels PX4 logs.
    pub fn channels(self) -> usize {
        match self {
            Self::Motors => 12,
            Self::Controls => 8,
            Self::Outputs => 16,
        }
    }

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Motors => "motors",
            Self::Controls => "controls",
            Self::Outputs => "outputs",
        }
    }

    /// What the channels mean (written to the dataset's metadata).
    pub fn meaning(self) -> &'static str {
        match self {
            Self::Motors => {
                "normalised motor thrust commands (0 = stopped, 1 = full thrust) in PX4's motor order, from \
                 actuator_motors.control"
            }
            Self::Controls => {
                "normalised torque and thrust setpoints from actuator_controls_0.control (0 roll, 1 pitch, 2 yaw \
                 about PX4's FRD body axes, in [-1, 1]; 3 thrust in [0, 1]; not converted to FLU: the learned B \
                 absorbs the signs)"
            }
            Self::Outputs => {
                "the mixer's outputs (PWM microseconds or normalised, per airframe) from actuator_outputs.output"
            }
        }
    }
}

/// Where the pose comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum UlogPose {
    /// `vehicle_attitude` and `vehicle_local_position` when both are logged, else
    /// `vehicle_odometry`.
    #[default]
    Auto,
    /// `vehicle_attitude` and `vehicle_local_position`.
    AttitudeLocalPosition,
    /// `vehicle_odometry` (`pose_frame` NED; `velocity_frame` NED or body FRD).
    Odometry,
}

/// Options of the ULog conversion ([`ImportOptions::ulog`](crate::ImportOptions)).
#[derive(Clone, Debug, PartialEq)]
pub struct UlogOptions {
    /// The input topic.
    pub input: UlogInput,
    /// The number of input channels used (channels `0..n`); `None` takes every channel that
    /// is finite and non-zero in at least one message (4 for a quadrotor's motors).
    pub input_channels: Option<usize>,
    /// The pose topics.
    pub pose: UlogPose,
    /// The clock: `None` takes the attitude's (or odometry's) times, else a uniform grid at
    /// this rate (Hz).
    pub rate_hz: Option<f64>,
    /// Keep only samples where `vehicle_land_detected.landed` is false (when it is logged).
    pub airborne_only: bool,
    /// Keep only samples in `[start, end]` seconds since the log's start.
    pub time_range_s: Option<(f64, f64)>,
    /// Keep only samples whose speed `|v|` is at least this (m/s).
    pub min_speed_m_s: f64,
    /// A topic silent for longer than this (s) around a sample drops the sample; `None`
    /// takes 5 times each topic's median message interval.
    pub max_gap_s: Option<f64>,
    /// Drop `vehicle_local_position` messages whose `xy_valid`, `z_valid`, `v_xy_valid` or
    /// `v_z_valid` is false (the estimator's own verdict).
    pub require_valid_position: bool,
}

impl Default for UlogOptions {
    fn default() -> Self {
        Self {
            input: UlogInput::Motors,
            input_channels: None,
            pose: UlogPose::Auto,
            rate_hz: None,
            airborne_only: true,
            time_range_s: None,
            min_speed_m_s: 0.0,
            max_gap_s: None,
            require_valid_position: true,
        }
    }
}

/// A topic's timing, as the import used it.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct TopicStats {
    /// The topic (instance 0).
    pub topic: String,
    /// Messages used (after dropping invalid, duplicate or out-of-order ones).
    pub messages: usize,
    /// Messages dropped: duplicate or out-of-order times, or invalid values (non-finite,
    /// a quaternion far from unit norm, PX4's valid flags false).
    pub dropped_messages: usize,
    /// The mean message rate (Hz) over the topic's span.
    pub rate_hz: f64,
    /// The median interval between messages (s).
    pub median_interval_s: f64,
    /// The longest interval between messages (s).
    pub max_interval_s: f64,
    /// The gap threshold used for this topic (s).
    pub gap_threshold_s: f64,
    /// Intervals longer than the gap threshold.
    pub gaps: usize,
}

/// A kept run of consecutive clock samples (one flight of the imported data).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct UlogSegment {
    /// The first sample's time (s since the log's start).
    pub start_s: f64,
    /// The last sample's time (s).
    pub end_s: f64,
    /// Samples.
    pub samples: usize,
}

/// What the ULog conversion of one file did.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct UlogReport {
    /// The file.
    pub file: PathBuf,
    /// The log's format, as printed: `PX4 ULog` or `ROS 2 bag (MCAP, CDR)` (the ROS 2
    /// conversion, `read_ros2_samples`, reports in the same form).
    pub source: String,
    /// The frames read and how they were converted.
    pub frames: String,
    /// The log's length: the last message time of the topics used (s since the start).
    pub duration_s: f64,
    /// The topics used, with their rates and gaps.
    pub topics: Vec<TopicStats>,
    /// Where the body rates came from.
    pub body_rates: String,
    /// The clock: `vehicle_attitude` times or a uniform rate.
    pub clock: String,
    /// Clock samples considered.
    pub clock_samples: usize,
    /// Samples kept (in segments of at least 2 samples).
    pub kept_samples: usize,
    /// Samples dropped, by reason.
    pub dropped: BTreeMap<String, usize>,
    /// The kept segments.
    pub segments: Vec<UlogSegment>,
    /// The input topic.
    pub input_topic: String,
    /// The input channels used (indices into the topic's array).
    pub input_channels: Vec<usize>,
    /// What the input means.
    pub input_meaning: String,
    /// Dropout messages in the log (the logger lost data) and their total length (ms).
    pub dropouts: usize,
    /// The dropouts' total length (ms).
    pub dropout_total_ms: u64,
    /// How the log ended, when not cleanly (truncated or a malformed record).
    pub incomplete: Option<String>,
    /// Warnings.
    pub warnings: Vec<String>,
}

/// One topic's messages as columns of numbers (booleans as 0/1), by flattened field name
/// (`q[0]`, `xyz[2]`, `timestamp`).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct UlogTopic {
    /// The topic.
    pub name: String,
    /// The instance.
    pub multi_id: u8,
    /// Field name -> one value per message.
    pub fields: BTreeMap<String, Vec<f64>>,
}

impl UlogTopic {
    /// The number of messages.
    pub fn len(&self) -> usize {
        self.fields.values().next().map_or(0, Vec::len)
    }

    /// No messages.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A field's values.
    pub fn field(&self, name: &str) -> Option<&[f64]> {
        self.fields.get(name).map(Vec::as_slice)
    }
}

/// The parts of a ULog file the importer reads.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct UlogFile {
    /// The file.
    pub file: PathBuf,
    /// The format version (the header's byte 7).
    pub version: u8,
    /// The log's start (the header's timestamp, microseconds).
    pub start_us: u64,
    /// The wanted topics that were logged (every instance).
    pub topics: Vec<UlogTopic>,
    /// Messages per topic, for every topic in the log.
    pub message_counts: BTreeMap<String, usize>,
    /// Dropout messages.
    pub dropouts: usize,
    /// Their total length (ms).
    pub dropout_total_ms: u64,
    /// How the data section ended, when not cleanly.
    pub incomplete: Option<String>,
}

impl UlogFile {
    /// A topic's instance, if logged.
    pub fn topic(&self, name: &str, multi_id: u8) -> Option<&UlogTopic> {
        self.topics.iter().find(|t| t.name == name && t.multi_id == multi_id)
    }
}

fn decode(ty: &FlattenedFieldType, data: &[u8], offset: usize) -> Option<f64> {
    macro_rules! le {
        ($t:ty) => {{
            let n = std::mem::size_of::<$t>();
            let b = data.get(offset..offset.checked_add(n)?)?;
            <$t>::from_le_bytes(b.try_into().ok()?)
        }};
    }
    Some(match ty {
        FlattenedFieldType::Int8 => f64::from(le!(i8)),
        FlattenedFieldType::UInt8 => f64::from(le!(u8)),
        FlattenedFieldType::Int16 => f64::from(le!(i16)),
        FlattenedFieldType::UInt16 => f64::from(le!(u16)),
        FlattenedFieldType::Int32 => f64::from(le!(i32)),
        FlattenedFieldType::UInt32 => f64::from(le!(u32)),
        FlattenedFieldType::Int64 => le!(i64) as f64,
        FlattenedFieldType::UInt64 => le!(u64) as f64,
        FlattenedFieldType::Float => f64::from(le!(f32)),
        FlattenedFieldType::Double => le!(f64),
        FlattenedFieldType::Bool | FlattenedFieldType::Char => f64::from(*data.get(offset)?),
    })
}

/// Reads the messages of the named topics (every instance) of a ULog file, with the log's
/// header, message counts, dropouts and how it ended. A log cut off in its data section
/// (power loss, a corrupt record) gives the messages before the cut, with
/// [`UlogFile::incomplete`] saying so; a file that is no ULog, or whose header or
/// definitions are broken, is an error naming the file.
pub fn read_ulog(path: &Path, topics: &[&str]) -> Result<UlogFile, ImportError> {
    let io = |source| ImportError::Io { file: path.to_path_buf(), source };
    let format = |reason: String| ImportError::Format { file: path.to_path_buf(), reason };
    let mut header = [0u8; 16];
    let mut f = std::fs::File::open(path).map_err(io)?;
    let mut got = 0;
    while got < header.len() {
        let n = f.read(&mut header[got..]).map_err(io)?;
        if n == 0 {
            break;
        }
        got += n;
    }
    drop(f);
    if got < 16 || header[..7] != ULOG_MAGIC {
        return Err(format(format!(
            "not a ULog file: offset 0 holds {:02x?}, a ULog starts with the 16-byte header `ULog\\x01\\x12\\x35`, \
             version, timestamp",
            &header[..got.min(8)]
        )));
    }
    let version = header[7];
    let start_us = u64::from_le_bytes([
        header[8], header[9], header[10], header[11], header[12], header[13], header[14], header[15],
    ]);
    let Some(path_str) = path.to_str() else {
        return Err(format("the ULog reader needs a UTF-8 file name".into()));
    };
    let mut out = UlogFile { file: path.to_path_buf(), version, start_us, ..UlogFile::default() };
    // msg_id -> the index into out.topics and the fields read (name, type, offset), or None
    // for a topic not wanted.
    type Layout = Option<(usize, Vec<(String, FlattenedFieldType, usize)>)>;
    let mut layouts: BTreeMap<u16, Layout> = BTreeMap::new();
    let mut callback = |msg: &Message<'_>| {
        match msg {
            Message::Data(d) => {
                let format = d.flattened_format;
                *out.message_counts.entry(format.message_name().to_string()).or_default() += 1;
                let layout = layouts.entry(d.msg_id).or_insert_with(|| {
                    if !topics.contains(&format.message_name()) {
                        return None;
                    }
                    let mut count: BTreeMap<&str, usize> = BTreeMap::new();
                    for field in format.field_iter() {
                        *count.entry(field.flattened_field_name.as_str()).or_default() += 1;
                    }
                    // A repeated name cannot be told apart: not read.
                    let fields: Vec<(String, FlattenedFieldType, usize)> = format
                        .field_iter()
                        .filter(|f| count.get(f.flattened_field_name.as_str()) == Some(&1))
                        .map(|f| {
                            (f.flattened_field_name.clone(), f.field_type.clone(), usize::from(f.offset))
                        })
                        .collect();
                    out.topics.push(UlogTopic {
                        name: format.message_name().to_string(),
                        multi_id: d.multi_id.value(),
                        fields: fields.iter().map(|(n, _, _)| (n.clone(), Vec::new())).collect(),
                    });
                    Some((out.topics.len() - 1, fields))
                });
                if let Some((ti, fields)) = layout {
                    let topic = &mut out.topics[*ti];
                    for (name, ty, offset) in fields.iter() {
                        if let Some(col) = topic.fields.get_mut(name) {
                            col.push(decode(ty, d.data, *offset).unwrap_or(f64::NAN));
                        }
                    }
                }
            }
            Message::DropoutMessage(drop) => {
                out.dropouts += 1;
                out.dropout_total_ms += u64::from(drop.duration_ms);
            }
            _ => {}
        }
        SimpleCallbackResult::KeepReading
    };
    check_messages(path)?;
    // px4-ulog 0.6.1 indexes some messages unchecked; `check_messages` refuses the ones known
    // to make it panic, and a panic it still has is caught and reported as an error.
    let parsed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        read_file_with_simple_callback(path_str, &mut callback)
    }));
    let completeness = match parsed {
        Ok(r) => {
            r.map_err(|e| format(format!("not a readable ULog file (header or format definitions): {e}")))?
        }
        Err(_) => {
            return Err(format(
                "not a readable ULog file: a malformed message makes the ULog parser (px4-ulog) fail".into(),
            ));
        }
    };
    out.incomplete = match completeness {
        Completeness::Complete => None,
        Completeness::Truncated => Some("truncated: the file ends inside a message".into()),
        Completeness::MalformedRecord(m) => Some(format!("a malformed message ends the data: {m}")),
    };
    Ok(out)
}

/// The smallest payload of each ULog message type that px4-ulog reads without checking, and
/// for the types with a key, the byte holding the key's length and the bytes before the key.
fn min_payload(kind: u8) -> (usize, Option<(usize, usize)>) {
    match kind {
        b'B' => (40, None),
        b'A' => (3, None),
        b'D' | b'O' | b'R' => (2, None),
        b'L' => (9, None),
        b'C' => (11, None),
        b'S' => (8, None),
        b'I' | b'P' => (1, Some((0, 1))),
        b'M' | b'Q' => (2, Some((1, 2))),
        _ => (0, None),
    }
}

/// Walks a ULog file's messages (16-byte header, then `u16 size, u8 type, payload`) and refuses
/// one too short for its type (or whose key runs past its end), naming the file, the offset
/// and the message. A message running past the end of the file (a truncated log) ends the
/// walk: the parser reads what comes before it.
fn check_messages(path: &Path) -> Result<(), ImportError> {
    let io = |source| ImportError::Io { file: path.to_path_buf(), source };
    let mut r = std::io::BufReader::new(std::fs::File::open(path).map_err(io)?);
    let mut skip = [0u8; 16];
    r.read_exact(&mut skip).map_err(io)?;
    let mut offset: u64 = 16;
    let mut payload = vec![0u8; usize::from(u16::MAX)];
    loop {
        let mut head = [0u8; 3];
        match r.read_exact(&mut head) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(()),
            Err(e) => return Err(io(e)),
        }
        let size = usize::from(u16::from_le_bytes([head[0], head[1]]));
        let kind = head[2];
        let body = &mut payload[..size];
        match r.read_exact(body) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(()),
            Err(e) => return Err(io(e)),
        }
        let (min, key) = min_payload(kind);
        let bad = |reason: String| ImportError::Format {
            file: path.to_path_buf(),
            reason: format!(
                "offset {offset}: message '{}' of {size} bytes: {reason}",
                char::from(kind).escape_default()
            ),
        };
        if size < min {
            return Err(bad(format!("shorter than the {min} bytes of its type")));
        }
        if let Some((len_at, before)) = key {
            let key_len = usize::from(body[len_at]);
            if before + key_len > size {
                return Err(bad(format!("its key of {key_len} bytes runs past its end")));
            }
        }
        offset += 3 + size as u64;
    }
}

// ---------------------------------------------------------------------------------------
// Frames

/// `T`: swaps x and y and negates z, mapping NED to ENU (and back: `T = T^T = T^-1`).
pub fn enu_from_ned() -> Matrix3<f64> {
    Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0)
}

/// `F = diag(1, -1, -1)`: maps FRD body axes to FLU (and back).
pub fn flu_from_frd() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))
}

/// hamnav's attitude `world_from_body` (ENU from FLU) from PX4's (NED from FRD):
/// `R_enu_flu = T R_ned_frd F`.
pub fn enu_flu_from_ned_frd(world_from_body_ned_frd: &Matrix3<f64>) -> Matrix3<f64> {
    enu_from_ned() * world_from_body_ned_frd * flu_from_frd()
}

/// The inverse of [`enu_flu_from_ned_frd`]: `R_ned_frd = T R_enu_flu F`.
pub fn ned_frd_from_enu_flu(world_from_body_enu_flu: &Matrix3<f64>) -> Matrix3<f64> {
    enu_from_ned() * world_from_body_enu_flu * flu_from_frd()
}

/// hamnav's body velocities `[v, w]` (FLU) from PX4's world-frame NED velocity, FRD body
/// rates and attitude `R_ned_frd`: `v = F R_ned_frd^T v_ned`, `w = F w_frd`.
pub fn body_velocity_flu(
    world_from_body_ned_frd: &Matrix3<f64>,
    v_ned: &Vector3<f64>,
    w_frd: &Vector3<f64>,
) -> Vector6<f64> {
    let f = flu_from_frd();
    let v = f * (world_from_body_ned_frd.transpose() * v_ned);
    let w = f * w_frd;
    Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z)
}

// ---------------------------------------------------------------------------------------
// Resampling

/// One topic's valid messages in time order: times (s since the log's start) and the
/// values of the fields asked for (shared with the ROS 2 bag conversion, `ros2`).
pub(crate) struct Series {
    pub(crate) topic: String,
    pub(crate) t_s: Vec<f64>,
    pub(crate) values: Vec<Vec<f64>>,
    pub(crate) dropped: usize,
    pub(crate) gap_s: f64,
}

impl Series {
    /// A topic's messages `(time s, values)` in any order: sorted by time, with the ones at a
    /// repeated time, with a non-finite time or refused by `valid` dropped (and counted).
    pub(crate) fn from_rows(
        topic: &str,
        mut rows: Vec<(f64, Vec<f64>)>,
        valid: impl Fn(&[f64]) -> bool,
    ) -> Self {
        rows.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut s = Series { topic: topic.to_string(), t_s: vec![], values: vec![], dropped: 0, gap_s: 0.0 };
        for (t, row) in rows {
            if !t.is_finite() || s.t_s.last().is_some_and(|&last| t <= last) || !valid(&row) {
                s.dropped += 1;
                continue;
            }
            s.t_s.push(t);
            s.values.push(row);
        }
        s
    }

    /// Messages of `topic` with every one of `fields` read; `valid` refuses messages (the
    /// values in `fields` order). Times from `timestamp_sample` when `sample_time` and the
    /// topic has it, else `timestamp`.
    fn new(
        file: &Path,
        topic: &UlogTopic,
        start_us: u64,
        fields: &[String],
        sample_time: bool,
        valid: impl Fn(&[f64]) -> bool,
    ) -> Result<Self, ImportError> {
        let missing = |column: &str| ImportError::MissingColumn {
            file: file.to_path_buf(),
            column: format!("{}.{column}", topic.name),
            found: topic.fields.keys().cloned().collect::<Vec<_>>().join(", "),
        };
        let time = match (sample_time, topic.field("timestamp_sample")) {
            (true, Some(ts)) if ts.iter().all(|&t| t > 0.0) => ts,
            _ => topic.field("timestamp").ok_or_else(|| missing("timestamp"))?,
        };
        let cols: Vec<&[f64]> =
            fields.iter().map(|f| topic.field(f).ok_or_else(|| missing(f))).collect::<Result<_, _>>()?;
        let mut order: Vec<usize> = (0..time.len()).collect();
        order.sort_by(|&a, &b| time[a].total_cmp(&time[b]));
        let mut s = Series { topic: topic.name.clone(), t_s: vec![], values: vec![], dropped: 0, gap_s: 0.0 };
        let start = start_us as f64;
        for i in order {
            let row: Vec<f64> = cols.iter().map(|c| c[i]).collect();
            let t = (time[i] - start) * 1e-6;
            if !t.is_finite() || s.t_s.last().is_some_and(|&last| t <= last) || !valid(&row) {
                s.dropped += 1;
                continue;
            }
            s.t_s.push(t);
            s.values.push(row);
        }
        Ok(s)
    }

    pub(crate) fn median_interval_s(&self) -> f64 {
        let mut d: Vec<f64> = self.t_s.windows(2).map(|w| w[1] - w[0]).collect();
        if d.is_empty() {
            return 0.0;
        }
        d.sort_by(f64::total_cmp);
        d[d.len() / 2]
    }

    pub(crate) fn stats(&self) -> TopicStats {
        let n = self.t_s.len();
        let span = if n >= 2 { self.t_s[n - 1] - self.t_s[0] } else { 0.0 };
        let intervals = self.t_s.windows(2).map(|w| w[1] - w[0]);
        TopicStats {
            topic: self.topic.clone(),
            messages: n,
            dropped_messages: self.dropped,
            rate_hz: if span > 0.0 { (n - 1) as f64 / span } else { 0.0 },
            median_interval_s: self.median_interval_s(),
            max_interval_s: intervals.clone().fold(0.0, f64::max),
            gap_threshold_s: self.gap_s,
            gaps: intervals.filter(|&d| d > self.gap_s).count(),
        }
    }

    /// The bracketing messages of `t`: `(i, j, alpha)` with `t = (1 - alpha) t_i + alpha t_j`
    /// (`i = j` when a message is at `t`); `Err` names why not (outside the span, or a gap).
    pub(crate) fn bracket(&self, t: f64) -> Result<(usize, usize, f64), Drop> {
        let n = self.t_s.len();
        let j = self.t_s.partition_point(|&x| x <= t);
        if j == 0 {
            return Err(Drop::Outside);
        }
        let i = j - 1;
        if self.t_s[i] == t {
            return Ok((i, i, 0.0));
        }
        if j == n {
            return Err(Drop::Outside);
        }
        let dt = self.t_s[j] - self.t_s[i];
        if dt > self.gap_s {
            return Err(Drop::Gap);
        }
        Ok((i, j, (t - self.t_s[i]) / dt))
    }

    pub(crate) fn lerp(&self, t: f64) -> Result<Vec<f64>, Drop> {
        let (i, j, a) = self.bracket(t)?;
        Ok(self.values[i].iter().zip(&self.values[j]).map(|(x, y)| x + a * (y - x)).collect())
    }

    /// The last message at or before `t` (a zero-order hold); `Err` before the first
    /// message, or when the last one is older than the gap threshold.
    pub(crate) fn held(&self, t: f64) -> Result<&[f64], Drop> {
        let j = self.t_s.partition_point(|&x| x <= t);
        if j == 0 {
            return Err(Drop::Outside);
        }
        if t - self.t_s[j - 1] > self.gap_s {
            return Err(Drop::Gap);
        }
        Ok(&self.values[j - 1])
    }
}

/// Why a clock sample is dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Drop {
    Outside,
    Gap,
}

fn quat(v: &[f64]) -> Option<UnitQuaternion<f64>> {
    let q = Quaternion::new(v[0], v[1], v[2], v[3]);
    let norm = q.norm();
    // PX4 logs f32 unit quaternions: anything far from unit norm is corrupt.
    (norm.is_finite() && (norm - 1.0).abs() < 1e-2).then(|| UnitQuaternion::from_quaternion(q))
}

pub(crate) fn slerp(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>, alpha: f64) -> UnitQuaternion<f64> {
    // The same hemisphere, so that the two are never antipodal.
    let b = if a.coords.dot(&b.coords) < 0.0 { UnitQuaternion::new_unchecked(-b.into_inner()) } else { *b };
    let q = a.try_slerp(&b, alpha, 1e-12).unwrap_or(*a);
    // Slerp of nearly equal quaternions loses unit norm to about 1e-9: normalised again.
    UnitQuaternion::new_normalize(q.into_inner())
}

fn fields(prefix: &str, n: usize) -> Vec<String> {
    (0..n).map(|k| format!("{prefix}[{k}]")).collect()
}

pub(crate) fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Reads a ULog file into per-sample arrays in hamnav's frames, one flight label per kept
/// segment, with the report of what was used and dropped.
pub fn read_ulog_samples(
    path: &Path,
    options: &UlogOptions,
) -> Result<(SampleTable, UlogReport), ImportError> {
    let file = path.to_path_buf();
    let bad_option = |reason: String| ImportError::Windowing { file: file.clone(), reason };
    check_resampling(path, options.rate_hz, options.max_gap_s, options.time_range_s, options.min_speed_m_s)?;
    let input = options.input;
    let wanted = [
        "vehicle_attitude",
        "vehicle_local_position",
        "vehicle_odometry",
        "vehicle_angular_velocity",
        "vehicle_land_detected",
        input.topic(),
    ];
    let log = read_ulog(path, &wanted)?;
    let mut report = UlogReport {
        file: file.clone(),
        source: "PX4 ULog".into(),
        frames: "world NED, body FRD (PX4); converted to world ENU, body FLU, R = world_from_body".into(),
        input_topic: input.topic().to_string(),
        input_meaning: input.meaning().to_string(),
        dropouts: log.dropouts,
        dropout_total_ms: log.dropout_total_ms,
        incomplete: log.incomplete.clone(),
        ..UlogReport::default()
    };
    if let Some(why) = &log.incomplete {
        report.warnings.push(format!("the log is incomplete ({why}); the messages before that were read"));
    }
    if log.dropouts > 0 {
        report.warnings.push(format!(
            "the logger dropped data {} times ({} ms in all): topics have gaps there",
            log.dropouts, log.dropout_total_ms
        ));
    }
    let missing_topic = |topic: &str| {
        let found: Vec<String> = log.message_counts.keys().cloned().collect();
        ImportError::MissingColumn { file: file.clone(), column: topic.to_string(), found: found.join(", ") }
    };
    let topic = |name: &str| log.topic(name, 0).filter(|t| !t.is_empty());
    let use_odometry = match options.pose {
        UlogPose::Odometry => true,
        UlogPose::AttitudeLocalPosition => false,
        UlogPose::Auto => {
            (topic("vehicle_attitude").is_none() || topic("vehicle_local_position").is_none())
                && topic("vehicle_odometry").is_some()
        }
    };
    let start = log.start_us;

    // Pose series: attitude (q), position and velocity (NED), body rates (FRD) or None.
    let (att, pos, mut rates, velocity_in_body) = if use_odometry {
        let odo = topic("vehicle_odometry").ok_or_else(|| missing_topic("vehicle_odometry"))?;
        if let Some(frame) = odo.field("pose_frame")
            && let Some(&f) = frame.iter().find(|&&f| f != 1.0)
        {
            return Err(ImportError::Value {
                file: file.clone(),
                location: "topic vehicle_odometry".into(),
                column: "pose_frame".into(),
                reason: format!("is {f}; only NED (1) poses are read"),
            });
        }
        let body = match odo.field("velocity_frame") {
            None => false,
            Some(v) => match v.first().copied() {
                Some(f) if v.iter().any(|&g| g != f) => {
                    return Err(ImportError::Value {
                        file: file.clone(),
                        location: "topic vehicle_odometry".into(),
                        column: "velocity_frame".into(),
                        reason: "changes within the log".into(),
                    });
                }
                Some(1.0) | None => false,
                Some(3.0) => true,
                Some(f) => {
                    return Err(ImportError::Value {
                        file: file.clone(),
                        location: "topic vehicle_odometry".into(),
                        column: "velocity_frame".into(),
                        reason: format!("is {f}; only NED (1) and body FRD (3) velocities are read"),
                    });
                }
            },
        };
        let att = Series::new(path, odo, start, &fields("q", 4), true, |v| quat(v).is_some())?;
        let mut f = fields("position", 3);
        f.extend(fields("velocity", 3));
        let pos = Series::new(path, odo, start, &f, true, all_finite)?;
        let rates = Series::new(path, odo, start, &fields("angular_velocity", 3), true, all_finite)?;
        (att, pos, Some(rates), body)
    } else {
        let att_t = topic("vehicle_attitude").ok_or_else(|| missing_topic("vehicle_attitude"))?;
        let lp = topic("vehicle_local_position").ok_or_else(|| missing_topic("vehicle_local_position"))?;
        let att = Series::new(path, att_t, start, &fields("q", 4), true, |v| quat(v).is_some())?;
        let mut f: Vec<String> = ["x", "y", "z", "vx", "vy", "vz"].iter().map(|s| s.to_string()).collect();
        let flags: Vec<&str> = ["xy_valid", "z_valid", "v_xy_valid", "v_z_valid"]
            .into_iter()
            .filter(|k| options.require_valid_position && lp.field(k).is_some())
            .collect();
        f.extend(flags.iter().map(|s| s.to_string()));
        let pos =
            Series::new(path, lp, start, &f, true, |v| all_finite(v) && v[6..].iter().all(|&x| x != 0.0))?;
        (att, pos, None, false)
    };
    if let Some(av) = topic("vehicle_angular_velocity") {
        rates = Some(Series::new(path, av, start, &fields("xyz", 3), true, all_finite)?);
    }
    report.body_rates = match &rates {
        Some(s) => format!(
            "{}.{}",
            s.topic,
            if use_odometry && s.topic == "vehicle_odometry" { "angular_velocity" } else { "xyz" }
        ),
        None => "the attitude's derivative log(R_i^T R_(i+1)) / dt".to_string(),
    };

    // The input: its channels.
    let input_topic = topic(input.topic()).ok_or_else(|| missing_topic(input.topic()))?;
    let present: Vec<usize> = (0..input.channels())
        .filter(|&k| input_topic.field(&format!("{}[{k}]", input.field())).is_some())
        .collect();
    let channels: Vec<usize> = match options.input_channels {
        Some(0) => return Err(bad_option("the number of input channels must be at least 1".into())),
        Some(n) => {
            if let Some(k) = (0..n).find(|k| !present.contains(k)) {
                return Err(ImportError::MissingColumn {
                    file: file.clone(),
                    column: format!("{}.{}[{k}]", input.topic(), input.field()),
                    found: format!("{} channels", present.len()),
                });
            }
            (0..n).collect()
        }
        None => present
            .iter()
            .copied()
            .filter(|&k| {
                input_topic
                    .field(&format!("{}[{k}]", input.field()))
                    .is_some_and(|v| v.iter().any(|x| x.is_finite() && *x != 0.0))
            })
            .collect(),
    };
    if channels.is_empty() {
        return Err(ImportError::Value {
            file: file.clone(),
            location: format!("topic {}", input.topic()),
            column: format!("{}[0..{}]", input.field(), input.channels()),
            reason:
                "no channel is ever finite and non-zero: nothing was commanded (name the channels with the \
                     number of input channels)"
                    .into(),
        });
    }
    report.input_channels = channels.clone();
    let names: Vec<String> = channels.iter().map(|k| format!("{}[{k}]", input.field())).collect();
    // Non-finite inputs (stopped motors) are kept as messages and drop the samples they hold.
    let inputs = Series::new(path, input_topic, start, &names, false, |_| true)?;
    let land = match topic("vehicle_land_detected") {
        Some(t) if options.airborne_only => {
            let mut s = Series::new(path, t, start, &["landed".to_string()], false, |_| true)?;
            // Published on change: its last message holds until the next, however old.
            s.gap_s = f64::INFINITY;
            Some(s)
        }
        _ => None,
    };
    if options.airborne_only && land.is_none() {
        report.warnings.push(
            "no vehicle_land_detected in the log: every sample counts as airborne (use a time range to cut the \
             ground phases)"
                .into(),
        );
    }

    // Gap thresholds.
    let mut series: Vec<&mut Series> = vec![];
    let mut att = att;
    let mut pos = pos;
    let mut inputs = inputs;
    series.push(&mut att);
    series.push(&mut pos);
    if let Some(r) = rates.as_mut() {
        series.push(r);
    }
    series.push(&mut inputs);
    for s in series {
        if s.t_s.len() < 2 {
            return Err(ImportError::Value {
                file: file.clone(),
                location: format!("topic {}", s.topic),
                column: "timestamp".into(),
                reason: format!(
                    "has {} valid message(s) of {} (the others have repeated times or invalid values: non-finite, \
                     or for vehicle_local_position PX4's xy/z/v_xy/v_z_valid flags false); at least 2 are needed",
                    s.t_s.len(),
                    s.t_s.len() + s.dropped
                ),
            });
        }
        s.gap_s = options.max_gap_s.unwrap_or(5.0 * s.median_interval_s());
    }
    let mut used = vec![att.stats(), pos.stats()];
    if let Some(r) = &rates
        && r.topic != att.topic
    {
        used.push(r.stats());
    }
    used.push(inputs.stats());
    if let Some(l) = &land {
        let mut s = l.stats();
        s.gap_threshold_s = f64::INFINITY;
        s.gaps = 0;
        used.push(s);
    }
    // Odometry gives the pose, velocity and perhaps rates from one topic: report it once.
    used.dedup_by(|a, b| a.topic == b.topic);
    report.topics = used;
    report.duration_s =
        [&att, &pos, &inputs].iter().filter_map(|s| s.t_s.last().copied()).fold(0.0, f64::max);

    // The clock.
    let clock = resampling_clock(path, options.rate_hz, &att, &pos, &mut report)?;

    let mut t_s = Vec::new();
    let mut q: Vec<Vector12> = Vec::new();
    let mut zeta = Vec::new();
    let mut u = Vec::new();
    let mut segments = Segments::default();
    let why = |s: &Series, d: Drop| match d {
        Drop::Outside => format!("outside {}'s span", s.topic),
        Drop::Gap => format!("gap in {}", s.topic),
    };
    for &t in &clock {
        let kept = (|| -> Result<(), String> {
            if let Some((a, b)) = options.time_range_s
                && !(a..=b).contains(&t)
            {
                return Err("outside the time range".into());
            }
            let (i, j, a) = att.bracket(t).map_err(|d| why(&att, d))?;
            let qi = quat(&att.values[i]).ok_or("invalid quaternion")?;
            let qj = quat(&att.values[j]).ok_or("invalid quaternion")?;
            let r_ned = slerp(&qi, &qj, a).to_rotation_matrix().into_inner();
            let pv = pos.lerp(t).map_err(|d| why(&pos, d))?;
            let w_frd = match &rates {
                Some(r) => {
                    let w = r.lerp(t).map_err(|d| why(r, d))?;
                    Vector3::new(w[0], w[1], w[2])
                }
                None => {
                    // At an attitude sample: the rate over the interval that follows it (over the
                    // one before it at the last sample).
                    let last = att.t_s.len() - 1;
                    let (i, j) = match (i == j, i < last) {
                        (true, true) => (i, i + 1),
                        (true, false) => (i.saturating_sub(1), i),
                        (false, _) => (i, j),
                    };
                    let dt = att.t_s[j] - att.t_s[i];
                    let ri =
                        quat(&att.values[i]).ok_or("invalid quaternion")?.to_rotation_matrix().into_inner();
                    let rj =
                        quat(&att.values[j]).ok_or("invalid quaternion")?.to_rotation_matrix().into_inner();
                    if dt <= 0.0 {
                        return Err("no attitude interval for the body rates".into());
                    }
                    so3_log(&(ri.transpose() * rj)) / dt
                }
            };
            let held = inputs.held(t).map_err(|d| why(&inputs, d))?;
            if !all_finite(held) {
                return Err(format!("{} not finite (stopped motors)", input.topic()));
            }
            if let Some(l) = &land {
                // Before the first message: its value.
                let landed = l.held(t).map(|v| v[0]).unwrap_or(l.values[0][0]);
                if landed != 0.0 {
                    return Err("landed".into());
                }
            }
            let v_raw = Vector3::new(pv[3], pv[4], pv[5]);
            let v_ned = if velocity_in_body { r_ned * v_raw } else { v_raw };
            if v_ned.norm() < options.min_speed_m_s {
                return Err("below the minimum speed".into());
            }
            let p_ned = Vector3::new(pv[0], pv[1], pv[2]);
            let p = enu_from_ned() * p_ned;
            let rot = enu_flu_from_ned_frd(&r_ned);
            if !(all_finite(p.as_slice()) && all_finite(rot.as_slice()) && all_finite(w_frd.as_slice())) {
                return Err("not finite".into());
            }
            t_s.push(t);
            q.push(coords_from_pose(&p, &rot));
            zeta.push(body_velocity_flu(&r_ned, &v_ned, &w_frd));
            u.push(held.to_vec());
            Ok(())
        })();
        segments.record(kept, &mut report.dropped);
    }
    let table = into_segments(file, t_s, q, zeta, u, segments.of, &mut report)?;
    Ok((table, report))
}

/// The kept samples (each with its run number `seg_of`) as a table with one flight label per
/// run of at least 2 samples (a run of one sample gives no interval and is dropped), the runs
/// recorded in the report (shared with the ROS 2 bag conversion).
pub(crate) fn into_segments(
    file: PathBuf,
    t_s: Vec<f64>,
    q: Vec<Vector12>,
    zeta: Vec<Vector6<f64>>,
    u: Vec<Vec<f64>>,
    seg_of: Vec<i64>,
    report: &mut UlogReport,
) -> Result<SampleTable, ImportError> {
    let drop = |why: String, report: &mut UlogReport| {
        *report.dropped.entry(why).or_default() += 1;
    };
    // Segments of one sample give no interval: dropped.
    let mut keep = vec![true; t_s.len()];
    let mut k = 0;
    let mut label = 0i64;
    let mut flight = Vec::new();
    while k < t_s.len() {
        let mut e = k;
        while e + 1 < t_s.len() && seg_of[e + 1] == seg_of[k] {
            e += 1;
        }
        if e == k {
            keep[k] = false;
            drop("a segment of one sample".into(), report);
        } else {
            report.segments.push(UlogSegment { start_s: t_s[k], end_s: t_s[e], samples: e - k + 1 });
            flight.extend(std::iter::repeat_n(label, e - k + 1));
            label += 1;
        }
        k = e + 1;
    }
    fn kept<T>(v: Vec<T>, keep: &[bool]) -> Vec<T> {
        v.into_iter().zip(keep).filter(|(_, k)| **k).map(|(x, _)| x).collect()
    }
    let t_s = kept(t_s, &keep);
    let q = kept(q, &keep);
    let zeta = kept(zeta, &keep);
    let u = kept(u, &keep);
    report.kept_samples = t_s.len();
    if t_s.is_empty() {
        let reasons: Vec<String> = report.dropped.iter().map(|(k, v)| format!("{v} {k}")).collect();
        return Err(ImportError::Windowing {
            file,
            reason: format!(
                "no sample is left of the {} clock samples ({})",
                report.clock_samples,
                reasons.join(", ")
            ),
        });
    }
    let table = SampleTable {
        file,
        row_label: "sample",
        rows: (0..t_s.len()).collect(),
        t_s,
        q,
        zeta,
        u,
        flight: Some(flight),
    };
    Ok(table)
}

/// The flight labels of the kept clock samples: a run of kept samples is one segment, and a
/// dropped sample ends it (shared by the ULog and ROS 2 readers).
#[derive(Default)]
pub(crate) struct Segments {
    /// The label of every kept sample, in order.
    pub(crate) of: Vec<i64>,
    current: i64,
    previous_kept: bool,
}

impl Segments {
    /// A kept sample: in the current segment, or the first of a new one after a drop.
    pub(crate) fn keep(&mut self) {
        if !self.previous_kept {
            self.current += 1;
        }
        self.of.push(self.current);
        self.previous_kept = true;
    }

    /// A dropped sample: the next kept one starts a new segment.
    pub(crate) fn end(&mut self) {
        self.previous_kept = false;
    }

    /// One clock sample's verdict: kept, or dropped with its reason counted in `dropped`.
    pub(crate) fn record(&mut self, kept: Result<(), String>, dropped: &mut BTreeMap<String, usize>) {
        match kept {
            Ok(()) => self.keep(),
            Err(reason) => {
                *dropped.entry(reason).or_default() += 1;
                self.end();
            }
        }
    }
}

/// The clock every topic is resampled onto: `primary`'s own times, or with `rate_hz` a
/// uniform clock over the span both `primary` and `secondary` cover; recorded in `report`.
/// Errors (naming `path`) when the span asks for more than [`MAX_CLOCK_SAMPLES`] samples, as
/// corrupt stamps would.
pub(crate) fn resampling_clock(
    path: &Path,
    rate_hz: Option<f64>,
    primary: &Series,
    secondary: &Series,
    report: &mut UlogReport,
) -> Result<Vec<f64>, ImportError> {
    let clock: Vec<f64> = match rate_hz {
        None => {
            report.clock = format!("{} times", primary.topic);
            primary.t_s.clone()
        }
        Some(rate) => {
            let (p, s) = (&primary.t_s, &secondary.t_s);
            let t0 = p[0].max(s[0]);
            let t1 = p[p.len() - 1].min(s[s.len() - 1]);
            report.clock = format!("uniform {rate} Hz");
            let n = if t1 > t0 { ((t1 - t0) * rate).floor() as usize + 1 } else { 0 };
            // A bound on what a corrupt timestamp could ask for.
            if n > MAX_CLOCK_SAMPLES {
                return Err(ImportError::Windowing {
                    file: path.to_path_buf(),
                    reason: format!(
                        "{rate} Hz over {t0}..{t1} s gives {n} samples, more than {MAX_CLOCK_SAMPLES}: the \
                         timestamps look corrupt (or cut the log with a time range)"
                    ),
                });
            }
            (0..n).map(|k| t0 + k as f64 / rate).collect()
        }
    };
    report.clock_samples = clock.len();
    Ok(clock)
}
