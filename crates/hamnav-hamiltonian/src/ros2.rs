//! ROS 2 bags in MCAP (CDR messages) into the importer's per-sample arrays ([`SampleTable`]),
//! like the PX4 ULog conversion (`ulog`): the state from `nav_msgs/msg/Odometry`, or
//! `geometry_msgs/msg/PoseStamped` with `geometry_msgs/msg/TwistStamped`; the input from one
//! configurable topic (`px4_msgs/msg/ActuatorMotors`, `mavros_msgs/msg/RCOut`,
//! `geometry_msgs/msg/WrenchStamped`); converted into hamnav's frames (world ENU, body FLU,
//! `R = world_from_body`), resampled onto one clock with the input held, and cut into
//! segments that [`import_files`](crate::import_files) windows like any other format.
//!
//! **CDR.** Each message is XCDR1 (plain CDR): a 4-byte encapsulation header (`00 01` little
//! endian, `00 00` big endian, then 2 option bytes), then the fields in order, each aligned to
//! its own size counted from the end of the header; strings are a `u32` length (with the
//! terminating NUL) and the bytes, sequences a `u32` count and the elements, fixed arrays the
//! elements alone. The decoder is written here for the six message types above; a message that
//! ends early or holds an impossible length is an error naming the topic, the message and the
//! field (fuzzed in `tests/ros2_import.rs`).
//!
//! **Frames** (REP 103 / REP 105): a message's frames are named by its header. A pose's
//! `header.frame_id` is the world frame: ENU (`map`, `odom`, ...), or NED when the name ends in
//! `_ned` (`map_ned`, `odom_ned`, as PX4's ROS 2 bridge and MAVROS name them). Its body frame
//! (an odometry's `child_frame_id`) is FLU (`base_link`), or FRD when the name ends in `_frd`
//! (`base_link_frd`). With `T` (NED <-> ENU) and `F` (FRD <-> FLU) as for ULog:
//! `p = W p_raw`, `R = W R_raw B` with `W = T` for a NED world (else `I`) and `B = F` for an
//! FRD body (else `I`). An odometry's twist is in its `child_frame_id` (REP 147); a
//! `TwistStamped` in its `header.frame_id`: a world frame (the pose's, or `map`/`odom`/`world`/
//! `earth`, or `*_ned`/`*_enu`) gives world-frame velocities (`v = R^T W v_raw`), any other
//! name body velocities (`v = B v_raw`). A `WrenchStamped` in an `*_frd` frame is turned into
//! FLU (`F f`, `F tau`); other inputs are not converted.
//!
//! **Time.** Messages with a header are timed by `header.stamp`, `px4_msgs` (no header) by the
//! bag's `log_time`; [`Ros2Time::Log`] times every message by `log_time`. Times are seconds
//! since the earliest time used. The resampling, holding and segment rules are the ULog
//! conversion's (`docs/real-data.md`).

use std::collections::BTreeMap;
use std::path::Path;

use hamnav_lie::{Vector12, coords_from_pose};
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3, Vector6};

use crate::samples::{ImportError, SampleTable, check_resampling};
use crate::ulog::{
    Drop, Segments, Series, UlogReport, all_finite, enu_from_ned, flu_from_frd, into_segments,
    resampling_clock, slerp,
};

/// The schema of a ROS 2 odometry message.
pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
/// The schema of a ROS 2 stamped pose.
pub const POSE_STAMPED: &str = "geometry_msgs/msg/PoseStamped";
/// The schema of a ROS 2 stamped twist.
pub const TWIST_STAMPED: &str = "geometry_msgs/msg/TwistStamped";
/// The schema of PX4's motor commands over its ROS 2 bridge.
pub const ACTUATOR_MOTORS: &str = "px4_msgs/msg/ActuatorMotors";
/// The schema of MAVROS's RC outputs (PWM microseconds).
pub const RC_OUT: &str = "mavros_msgs/msg/RCOut";
/// The schema of a stamped wrench.
pub const WRENCH_STAMPED: &str = "geometry_msgs/msg/WrenchStamped";

/// The input message types read.
pub const INPUT_SCHEMAS: [&str; 3] = [ACTUATOR_MOTORS, RC_OUT, WRENCH_STAMPED];

/// How messages are timed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Ros2Time {
    /// `header.stamp` (the time of the measurement), the bag's `log_time` for messages with no
    /// header (`px4_msgs`).
    #[default]
    Header,
    /// The bag's `log_time` (when the recorder received the message) for every message.
    Log,
}

/// Options of the ROS 2 bag conversion ([`ImportOptions::ros2`](crate::ImportOptions)).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Ros2Options {
    /// The `nav_msgs/msg/Odometry` topic; `None`: the bag's only odometry topic, if it has one
    /// and no pose topic is named.
    pub odometry_topic: Option<String>,
    /// The `geometry_msgs/msg/PoseStamped` topic (with [`Self::twist_topic`]).
    pub pose_topic: Option<String>,
    /// The `geometry_msgs/msg/TwistStamped` topic (with [`Self::pose_topic`]).
    pub twist_topic: Option<String>,
    /// The input topic (one of [`INPUT_SCHEMAS`]); `None`: the bag's only such topic.
    pub input_topic: Option<String>,
    /// The number of input channels used (channels `0..n`); `None` takes every channel that
    /// is finite and non-zero in at least one message.
    pub input_channels: Option<usize>,
    /// How messages are timed.
    pub time: Ros2Time,
    /// The clock: `None` takes the pose topic's times, else a uniform grid at this rate (Hz).
    pub rate_hz: Option<f64>,
    /// Keep only samples in `[start, end]` seconds since the earliest message.
    pub time_range_s: Option<(f64, f64)>,
    /// Keep only samples whose speed `|v|` is at least this (m/s).
    pub min_speed_m_s: f64,
    /// A topic silent for longer than this (s) around a sample drops the sample; `None`
    /// takes 5 times each topic's median message interval.
    pub max_gap_s: Option<f64>,
}

// ---------------------------------------------------------------------------------------
// CDR

/// A reader of one XCDR1 message: the position counts from the end of the 4-byte
/// encapsulation header, against which every field is aligned.
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> CdrReader<'a> {
    /// A reader of `data`, checking its encapsulation header (plain CDR, either byte order).
    pub fn new(data: &'a [u8]) -> Result<Self, String> {
        let Some(head) = data.get(..4) else {
            return Err(format!("{} bytes: shorter than the 4-byte CDR encapsulation header", data.len()));
        };
        let little = match (head[0], head[1]) {
            (0, 1) => true,
            (0, 0) => false,
            (a, b) => {
                return Err(format!(
                    "encapsulation kind {a:02x} {b:02x}: not plain CDR (00 01 little endian, 00 00 big endian)"
                ));
            }
        };
        Ok(Self { body: &data[4..], pos: 0, little })
    }

    fn take(&mut self, n: usize, align: usize, field: &str) -> Result<&'a [u8], String> {
        let start = self.pos.div_ceil(align) * align;
        let end = start.checked_add(n).filter(|&e| e <= self.body.len()).ok_or_else(|| {
            format!(
                "field `{field}`: the message ends at byte {} of its body, {n} more bytes needed at byte {start}",
                self.body.len()
            )
        })?;
        self.pos = end;
        let body = self.body;
        Ok(&body[start..end])
    }

    fn array<const N: usize>(&mut self, field: &str) -> Result<[u8; N], String> {
        let b = self.take(N, N, field)?;
        let mut a = [0u8; N];
        a.copy_from_slice(b);
        if !self.little {
            a.reverse();
        }
        Ok(a)
    }

    /// A `float64`.
    pub fn f64(&mut self, field: &str) -> Result<f64, String> {
        Ok(f64::from_le_bytes(self.array::<8>(field)?))
    }

    /// A `float32`.
    pub fn f32(&mut self, field: &str) -> Result<f32, String> {
        Ok(f32::from_le_bytes(self.array::<4>(field)?))
    }

    /// A `uint64`.
    pub fn u64(&mut self, field: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.array::<8>(field)?))
    }

    /// A `uint32`.
    pub fn u32(&mut self, field: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.array::<4>(field)?))
    }

    /// An `int32`.
    pub fn i32(&mut self, field: &str) -> Result<i32, String> {
        Ok(i32::from_le_bytes(self.array::<4>(field)?))
    }

    /// A `uint16`.
    pub fn u16(&mut self, field: &str) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.array::<2>(field)?))
    }

    /// A sequence's element count, checked against the bytes left (`elem` bytes each).
    pub fn sequence_len(&mut self, elem: usize, field: &str) -> Result<usize, String> {
        let n = self.u32(field)? as usize;
        let left = self.body.len() - self.pos;
        if n.saturating_mul(elem) > left {
            return Err(format!("field `{field}`: a length of {n} elements, but only {left} bytes are left"));
        }
        Ok(n)
    }

    /// A `string`: its length with the terminating NUL, the bytes, the NUL.
    pub fn string(&mut self, field: &str) -> Result<String, String> {
        let n = self.sequence_len(1, field)?;
        let bytes = self.take(n, 1, field)?;
        let text = match bytes.split_last() {
            None => &[][..],
            Some((&0, text)) => text,
            Some(_) => return Err(format!("field `{field}`: a string of {n} bytes with no terminating NUL")),
        };
        String::from_utf8(text.to_vec()).map_err(|_| format!("field `{field}`: a string that is not UTF-8"))
    }

    fn vector3(&mut self, field: &str) -> Result<Vector3<f64>, String> {
        Ok(Vector3::new(
            self.f64(&format!("{field}.x"))?,
            self.f64(&format!("{field}.y"))?,
            self.f64(&format!("{field}.z"))?,
        ))
    }
}

/// A writer of little-endian XCDR1 messages, the inverse of [`CdrReader`] (for tests, fixtures
/// and tools that write bags).
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// A message with its encapsulation header (`00 01 00 00`: plain CDR, little endian).
    pub fn new() -> Self {
        Self { buf: vec![0, 1, 0, 0] }
    }

    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }

    /// A `float64`.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `float32`.
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `uint64`.
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `uint32`.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// An `int32`.
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `uint16`.
    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.align(2);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `string` (its length with the NUL, the bytes, the NUL).
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        self
    }

    /// The message.
    pub fn finish(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.buf)
    }
}

/// Encodes a message as its schema's CDR (the inverse of [`decode_message`]; covariances are
/// written as zeros, an `ActuatorMotors`'s timestamps as its header's stamp in microseconds).
pub fn encode_message(schema: &str, message: &Ros2Message) -> Result<Vec<u8>, String> {
    let mut w = CdrWriter::new();
    let header = |w: &mut CdrWriter, h: &Header| {
        let sec = h.stamp_ns.div_euclid(1_000_000_000);
        w.i32(sec as i32).u32(h.stamp_ns.rem_euclid(1_000_000_000) as u32).string(&h.frame_id);
    };
    let v3 = |w: &mut CdrWriter, v: &Vector3<f64>| {
        w.f64(v.x).f64(v.y).f64(v.z);
    };
    let pose = |w: &mut CdrWriter, p: &Vector3<f64>, q: &[f64; 4]| {
        v3(w, p);
        w.f64(q[1]).f64(q[2]).f64(q[3]).f64(q[0]);
    };
    match (schema_name(schema), message) {
        (
            ODOMETRY,
            Ros2Message::Odometry { header: h, child_frame_id, position, orientation_wxyz, linear, angular },
        ) => {
            header(&mut w, h);
            w.string(child_frame_id);
            pose(&mut w, position, orientation_wxyz);
            for _ in 0..36 {
                w.f64(0.0);
            }
            v3(&mut w, linear);
            v3(&mut w, angular);
            for _ in 0..36 {
                w.f64(0.0);
            }
        }
        (POSE_STAMPED, Ros2Message::Pose { header: h, position, orientation_wxyz }) => {
            header(&mut w, h);
            pose(&mut w, position, orientation_wxyz);
        }
        (TWIST_STAMPED, Ros2Message::Twist { header: h, linear, angular }) => {
            header(&mut w, h);
            v3(&mut w, linear);
            v3(&mut w, angular);
        }
        (ACTUATOR_MOTORS, Ros2Message::Input { header: h, channels }) if channels.len() <= 12 => {
            let us = h.as_ref().map_or(0, |h| (h.stamp_ns / 1000).max(0) as u64);
            w.u64(us).u64(us).u16(0);
            for k in 0..12 {
                w.f32(channels.get(k).map_or(f32::NAN, |&c| c as f32));
            }
        }
        (RC_OUT, Ros2Message::Input { header: Some(h), channels }) => {
            header(&mut w, h);
            w.u32(channels.len() as u32);
            for &c in channels {
                w.u16(c.clamp(0.0, f64::from(u16::MAX)) as u16);
            }
        }
        (WRENCH_STAMPED, Ros2Message::Input { header: Some(h), channels }) if channels.len() == 6 => {
            header(&mut w, h);
            for &c in channels {
                w.f64(c);
            }
        }
        (name, _) => return Err(format!("the message does not fit the schema `{name}`")),
    }
    Ok(w.finish())
}

/// A `std_msgs/Header`: its stamp (ns) and frame.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Header {
    /// `stamp.sec * 1e9 + stamp.nanosec`.
    pub stamp_ns: i128,
    /// `frame_id`.
    pub frame_id: String,
}

fn header(c: &mut CdrReader<'_>) -> Result<Header, String> {
    let sec = c.i32("header.stamp.sec")?;
    let nanosec = c.u32("header.stamp.nanosec")?;
    let frame_id = c.string("header.frame_id")?;
    Ok(Header { stamp_ns: i128::from(sec) * 1_000_000_000 + i128::from(nanosec), frame_id })
}

/// A pose: position and the quaternion `(w, x, y, z)` (ROS orders it `x y z w`).
fn pose(c: &mut CdrReader<'_>, field: &str) -> Result<(Vector3<f64>, [f64; 4]), String> {
    let p = c.vector3(&format!("{field}.position"))?;
    let x = c.f64(&format!("{field}.orientation.x"))?;
    let y = c.f64(&format!("{field}.orientation.y"))?;
    let z = c.f64(&format!("{field}.orientation.z"))?;
    let w = c.f64(&format!("{field}.orientation.w"))?;
    Ok((p, [w, x, y, z]))
}

/// A decoded state or input message.
#[derive(Clone, Debug, PartialEq)]
pub enum Ros2Message {
    /// `nav_msgs/msg/Odometry`.
    Odometry {
        /// The header (the pose's frame).
        header: Header,
        /// The body frame (the twist's frame).
        child_frame_id: String,
        /// Position.
        position: Vector3<f64>,
        /// Orientation `(w, x, y, z)`.
        orientation_wxyz: [f64; 4],
        /// Linear velocity.
        linear: Vector3<f64>,
        /// Angular velocity.
        angular: Vector3<f64>,
    },
    /// `geometry_msgs/msg/PoseStamped`.
    Pose {
        /// The header.
        header: Header,
        /// Position.
        position: Vector3<f64>,
        /// Orientation `(w, x, y, z)`.
        orientation_wxyz: [f64; 4],
    },
    /// `geometry_msgs/msg/TwistStamped`.
    Twist {
        /// The header.
        header: Header,
        /// Linear velocity.
        linear: Vector3<f64>,
        /// Angular velocity.
        angular: Vector3<f64>,
    },
    /// An input: its header (none for `px4_msgs`) and channels.
    Input {
        /// The header, when the message has one.
        header: Option<Header>,
        /// The channels (`NaN` where PX4 marks a motor unused).
        channels: Vec<f64>,
    },
}

/// Decodes one CDR message of the schema `schema` (one of the six types read).
pub fn decode_message(schema: &str, data: &[u8]) -> Result<Ros2Message, String> {
    let mut c = CdrReader::new(data)?;
    let c = &mut c;
    match schema_name(schema) {
        ODOMETRY => {
            let header = header(c)?;
            let child_frame_id = c.string("child_frame_id")?;
            let (position, orientation_wxyz) = pose(c, "pose.pose")?;
            for k in 0..36 {
                c.f64(&format!("pose.covariance[{k}]"))?;
            }
            let linear = c.vector3("twist.twist.linear")?;
            let angular = c.vector3("twist.twist.angular")?;
            for k in 0..36 {
                c.f64(&format!("twist.covariance[{k}]"))?;
            }
            Ok(Ros2Message::Odometry { header, child_frame_id, position, orientation_wxyz, linear, angular })
        }
        POSE_STAMPED => {
            let header = header(c)?;
            let (position, orientation_wxyz) = pose(c, "pose")?;
            Ok(Ros2Message::Pose { header, position, orientation_wxyz })
        }
        TWIST_STAMPED => {
            let header = header(c)?;
            let linear = c.vector3("twist.linear")?;
            let angular = c.vector3("twist.angular")?;
            Ok(Ros2Message::Twist { header, linear, angular })
        }
        ACTUATOR_MOTORS => {
            c.u64("timestamp")?;
            c.u64("timestamp_sample")?;
            c.u16("reversible_flags")?;
            let channels = (0..12)
                .map(|k| c.f32(&format!("control[{k}]")).map(f64::from))
                .collect::<Result<Vec<_>, _>>()?;
            Ok(Ros2Message::Input { header: None, channels })
        }
        RC_OUT => {
            let header = header(c)?;
            let n = c.sequence_len(2, "channels")?;
            let channels = (0..n)
                .map(|k| c.u16(&format!("channels[{k}]")).map(f64::from))
                .collect::<Result<Vec<_>, _>>()?;
            Ok(Ros2Message::Input { header: Some(header), channels })
        }
        WRENCH_STAMPED => {
            let header = header(c)?;
            let f = c.vector3("wrench.force")?;
            let t = c.vector3("wrench.torque")?;
            Ok(Ros2Message::Input { header: Some(header), channels: vec![f.x, f.y, f.z, t.x, t.y, t.z] })
        }
        other => Err(format!("schema `{other}` is not one the importer reads")),
    }
}

/// A schema name in ROS 2's `pkg/msg/Type` form (`pkg/Type` is accepted too).
fn schema_name(name: &str) -> &str {
    const ALL: [&str; 6] = [ODOMETRY, POSE_STAMPED, TWIST_STAMPED, ACTUATOR_MOTORS, RC_OUT, WRENCH_STAMPED];
    ALL.iter().copied().find(|full| *full == name || full.replacen("/msg/", "/", 1) == name).unwrap_or(name)
}

// ---------------------------------------------------------------------------------------
// Frames

/// A world frame named `*_ned` (or `ned`) is NED, any other ENU.
fn world_is_ned(frame: &str) -> bool {
    let f = frame.trim_start_matches('/').to_ascii_lowercase();
    f == "ned" || f.ends_with("_ned")
}

/// A body frame named `*_frd` (or `frd`) is FRD, any other FLU.
fn body_is_frd(frame: &str) -> bool {
    let f = frame.trim_start_matches('/').to_ascii_lowercase();
    f == "frd" || f.ends_with("_frd")
}

/// A frame name that is a world frame (for a twist's frame): the pose's world frame, REP 105's
/// `map`, `odom`, `earth`, `world`, or one ending in `_ned` / `_enu`.
fn is_world_frame(frame: &str, pose_world: &str) -> bool {
    let f = frame.trim_start_matches('/').to_ascii_lowercase();
    f == pose_world.trim_start_matches('/').to_ascii_lowercase()
        || ["map", "odom", "earth", "world", "ned", "enu"].contains(&f.as_str())
        || f.ends_with("_ned")
        || f.ends_with("_enu")
}

fn world_matrix(ned: bool) -> Matrix3<f64> {
    if ned { enu_from_ned() } else { Matrix3::identity() }
}

fn body_matrix(frd: bool) -> Matrix3<f64> {
    if frd { flu_from_frd() } else { Matrix3::identity() }
}

// ---------------------------------------------------------------------------------------
// The bag

/// One channel of the bag.
#[derive(Clone, Debug, PartialEq)]
pub struct Ros2Channel {
    /// The topic.
    pub topic: String,
    /// The schema name (`nav_msgs/msg/Odometry`).
    pub schema: String,
    /// The schema encoding (`ros2msg`).
    pub schema_encoding: String,
    /// The message encoding (`cdr`).
    pub message_encoding: String,
    /// Messages.
    pub messages: usize,
}

/// One message of a topic read: its times and decoded content.
struct Timed {
    log_time_ns: u64,
    index: usize,
    message: Ros2Message,
}

/// The decoded messages of some topics, by topic.
type Messages = BTreeMap<String, Vec<Timed>>;

/// The channels of a bag and the messages of the wanted topics, decoded.
fn read_bag(path: &Path, wanted: &[&str]) -> Result<(Vec<Ros2Channel>, Messages), ImportError> {
    let file = path.to_path_buf();
    let bytes = std::fs::read(path).map_err(|source| ImportError::Io { file: file.clone(), source })?;
    let format = |reason: String| ImportError::Format { file: file.clone(), reason };
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| {
        format(format!("not a readable MCAP file (a ROS 2 bag recorded with `-s mcap`): {e}"))
    })?;
    let mut channels: BTreeMap<u16, Ros2Channel> = BTreeMap::new();
    let mut out: BTreeMap<String, Vec<Timed>> = BTreeMap::new();
    for message in stream {
        let m = message.map_err(|e| format(format!("a malformed MCAP record: {e}")))?;
        let ch = &m.channel;
        let entry = channels.entry(ch.id).or_insert_with(|| Ros2Channel {
            topic: ch.topic.clone(),
            schema: ch.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
            schema_encoding: ch.schema.as_ref().map(|s| s.encoding.clone()).unwrap_or_default(),
            message_encoding: ch.message_encoding.clone(),
            messages: 0,
        });
        let index = entry.messages;
        entry.messages += 1;
        if !wanted.contains(&ch.topic.as_str()) {
            continue;
        }
        if ch.message_encoding != "cdr" {
            return Err(ImportError::Value {
                file: file.clone(),
                location: format!("topic {}", ch.topic),
                column: "message_encoding".into(),
                reason: format!("is `{}`; a ROS 2 bag's messages are `cdr`", ch.message_encoding),
            });
        }
        let message = decode_message(&entry.schema, &m.data).map_err(|reason| ImportError::Value {
            file: file.clone(),
            location: format!("topic {}, message {index} (log_time {} ns)", ch.topic, m.log_time),
            column: entry.schema.clone(),
            reason,
        })?;
        out.entry(ch.topic.clone()).or_default().push(Timed { log_time_ns: m.log_time, index, message });
    }
    Ok((channels.into_values().collect(), out))
}

/// Lists the channels of a bag (topic, schema, encodings, message counts) without decoding.
pub fn ros2_channels(path: &Path) -> Result<Vec<Ros2Channel>, ImportError> {
    read_bag(path, &[]).map(|(c, _)| c)
}

/// What an input schema's channels mean (written to the dataset's metadata).
fn input_meaning(schema: &str, frd: bool) -> String {
    match schema_name(schema) {
        ACTUATOR_MOTORS => {
            "normalised motor thrust commands (0 = stopped, 1 = full thrust) in PX4's motor order, \
                            from px4_msgs/msg/ActuatorMotors.control"
                .into()
        }
        RC_OUT => "RC / PWM outputs in microseconds, from mavros_msgs/msg/RCOut.channels".into(),
        _ => format!(
            "the commanded body wrench [force x y z (N), torque x y z (N m)] about FLU axes{}, from \
             geometry_msgs/msg/WrenchStamped.wrench",
            if frd { " (converted from its FRD frame)" } else { "" }
        ),
    }
}

/// Reads a ROS 2 bag (MCAP, CDR) into per-sample arrays in hamnav's frames, one flight label
/// per kept segment, with the report of what was used and dropped.
pub fn read_ros2_samples(
    path: &Path,
    options: &Ros2Options,
) -> Result<(SampleTable, UlogReport), ImportError> {
    let file = path.to_path_buf();
    let bad_option = |reason: String| ImportError::Windowing { file: file.clone(), reason };
    check_resampling(path, options.rate_hz, options.max_gap_s, options.time_range_s, options.min_speed_m_s)?;
    if options.input_channels == Some(0) {
        return Err(bad_option("the number of input channels must be at least 1".into()));
    }
    // The topics: from the options, else the bag's only one of each kind.
    let channels = ros2_channels(path)?;
    let listing =
        || channels.iter().map(|c| format!("{} ({})", c.topic, c.schema)).collect::<Vec<_>>().join(", ");
    let of_schema = |schemas: &[&str]| -> Vec<&Ros2Channel> {
        channels.iter().filter(|c| schemas.contains(&schema_name(&c.schema))).collect()
    };
    let pick = |named: &Option<String>,
                schemas: &[&str],
                what: &str|
     -> Result<Option<Ros2Channel>, ImportError> {
        match named {
            Some(t) => match channels.iter().find(|c| &c.topic == t) {
                Some(c) if schemas.contains(&schema_name(&c.schema)) => Ok(Some(c.clone())),
                Some(c) => Err(ImportError::Value {
                    file: file.clone(),
                    location: format!("topic {t}"),
                    column: "schema".into(),
                    reason: format!("is `{}`; the {what} must be one of {}", c.schema, schemas.join(", ")),
                }),
                None => Err(ImportError::MissingColumn {
                    file: file.clone(),
                    column: format!("topic {t}"),
                    found: listing(),
                }),
            },
            None => Ok(match of_schema(schemas).as_slice() {
                [one] => Some((*one).clone()),
                _ => None,
            }),
        }
    };
    let odometry = if options.pose_topic.is_some() || options.twist_topic.is_some() {
        None
    } else {
        pick(&options.odometry_topic, &[ODOMETRY], "odometry topic")?
    };
    let (pose_ch, twist_ch) = match &odometry {
        Some(o) => (o.clone(), o.clone()),
        None => {
            let p = pick(&options.pose_topic, &[POSE_STAMPED], "pose topic")?;
            let t = pick(&options.twist_topic, &[TWIST_STAMPED], "twist topic")?;
            match (p, t) {
                (Some(p), Some(t)) => (p, t),
                _ => {
                    return Err(ImportError::MissingColumn {
                        file: file.clone(),
                        column: format!(
                            "the state: one {ODOMETRY} topic, or a {POSE_STAMPED} and a {TWIST_STAMPED} topic (name \
                             them when the bag has several)"
                        ),
                        found: listing(),
                    });
                }
            }
        }
    };
    let Some(input_ch) = pick(&options.input_topic, &INPUT_SCHEMAS, "input topic")? else {
        return Err(ImportError::MissingColumn {
            file: file.clone(),
            column: format!(
                "the input: one topic of {} (name it when the bag has several)",
                INPUT_SCHEMAS.join(", ")
            ),
            found: listing(),
        });
    };
    let wanted = [pose_ch.topic.as_str(), twist_ch.topic.as_str(), input_ch.topic.as_str()];
    let (_, mut messages) = read_bag(path, &wanted)?;
    let take =
        |topic: &str, messages: &mut BTreeMap<String, Vec<Timed>>| messages.remove(topic).unwrap_or_default();
    let pose_msgs = take(&pose_ch.topic, &mut messages);
    let twist_msgs =
        if twist_ch.topic == pose_ch.topic { Vec::new() } else { take(&twist_ch.topic, &mut messages) };
    let input_msgs = take(&input_ch.topic, &mut messages);

    // Times (ns), and the frames of each topic, which must not change within the bag.
    let stamp = |m: &Timed| -> i128 {
        let header = match &m.message {
            Ros2Message::Odometry { header, .. }
            | Ros2Message::Pose { header, .. }
            | Ros2Message::Twist { header, .. } => Some(header),
            Ros2Message::Input { header, .. } => header.as_ref(),
        };
        match (options.time, header) {
            (Ros2Time::Header, Some(h)) => h.stamp_ns,
            _ => i128::from(m.log_time_ns),
        }
    };
    let t0 = pose_msgs.iter().chain(&twist_msgs).chain(&input_msgs).map(stamp).min().unwrap_or(0);
    let secs = |m: &Timed| (stamp(m) - t0) as f64 * 1e-9;
    let frame_of = |topic: &str,
                    msgs: &[Timed],
                    get: &dyn Fn(&Ros2Message) -> Option<String>,
                    field: &str| {
        let mut frame: Option<String> = None;
        for m in msgs {
            if let Some(f) = get(&m.message) {
                match &frame {
                    None => frame = Some(f),
                    Some(g) if *g != f => {
                        return Err(ImportError::Value {
                            file: file.clone(),
                            location: format!("topic {topic}, message {}", m.index),
                            column: field.to_string(),
                            reason: format!("is `{f}`, but `{g}` before: the frame changes within the bag"),
                        });
                    }
                    Some(_) => {}
                }
            }
        }
        Ok(frame.unwrap_or_default())
    };
    let header_frame = |m: &Ros2Message| match m {
        Ros2Message::Odometry { header, .. }
        | Ros2Message::Pose { header, .. }
        | Ros2Message::Twist { header, .. } => Some(header.frame_id.clone()),
        Ros2Message::Input { header, .. } => header.as_ref().map(|h| h.frame_id.clone()),
    };
    let world = frame_of(&pose_ch.topic, &pose_msgs, &header_frame, "header.frame_id")?;
    let body = match &odometry {
        Some(o) => frame_of(
            &o.topic,
            &pose_msgs,
            &|m| match m {
                Ros2Message::Odometry { child_frame_id, .. } => Some(child_frame_id.clone()),
                _ => None,
            },
            "child_frame_id",
        )?,
        None => "base_link".to_string(),
    };
    let twist_frame = match &odometry {
        Some(_) => body.clone(),
        None => frame_of(&twist_ch.topic, &twist_msgs, &header_frame, "header.frame_id")?,
    };
    let input_frame = frame_of(&input_ch.topic, &input_msgs, &header_frame, "header.frame_id")?;
    let ned = world_is_ned(&world);
    let frd = body_is_frd(&body);
    let twist_in_world = is_world_frame(&twist_frame, &world);
    let twist_frd = !twist_in_world && body_is_frd(&twist_frame);
    let input_frd = schema_name(&input_ch.schema) == WRENCH_STAMPED && body_is_frd(&input_frame);
    let (w_m, b_m) = (world_matrix(ned), body_matrix(frd));
    let tw_m = if twist_in_world { world_matrix(world_is_ned(&twist_frame)) } else { body_matrix(twist_frd) };

    // The series: pose [p (ENU), q (w x y z) of R_enu_flu], twist [v, w] (ENU world or FLU
    // body, as `twist_in_world` says), input channels.
    let pose_rows: Vec<(f64, Vec<f64>)> = pose_msgs
        .iter()
        .filter_map(|m| {
            let (p, q) = match &m.message {
                Ros2Message::Odometry { position, orientation_wxyz, .. }
                | Ros2Message::Pose { position, orientation_wxyz, .. } => (position, orientation_wxyz),
                _ => return None,
            };
            let raw = Quaternion::new(q[0], q[1], q[2], q[3]);
            let norm = raw.norm();
            let mut row = vec![f64::NAN; 7];
            if norm.is_finite() && (norm - 1.0).abs() < 1e-2 {
                let r_raw = UnitQuaternion::from_quaternion(raw).to_rotation_matrix().into_inner();
                let r = w_m * r_raw * b_m;
                let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
                let pe = w_m * p;
                row = vec![pe.x, pe.y, pe.z, q.w, q.i, q.j, q.k];
            }
            Some((secs(m), row))
        })
        .collect();
    let twist_rows: Vec<(f64, Vec<f64>)> = if odometry.is_some() { &pose_msgs } else { &twist_msgs }
        .iter()
        .filter_map(|m| {
            let (l, a) = match &m.message {
                Ros2Message::Odometry { linear, angular, .. }
                | Ros2Message::Twist { linear, angular, .. } => (linear, angular),
                _ => return None,
            };
            let (l, a) = (tw_m * l, tw_m * a);
            Some((secs(m), vec![l.x, l.y, l.z, a.x, a.y, a.z]))
        })
        .collect();
    let f = flu_from_frd();
    let input_rows: Vec<(f64, Vec<f64>)> = input_msgs
        .iter()
        .filter_map(|m| match &m.message {
            Ros2Message::Input { channels, .. } => {
                let mut c = channels.clone();
                if input_frd && c.len() == 6 {
                    let (fo, to) = (f * Vector3::new(c[0], c[1], c[2]), f * Vector3::new(c[3], c[4], c[5]));
                    c = vec![fo.x, fo.y, fo.z, to.x, to.y, to.z];
                }
                Some((secs(m), c))
            }
            _ => None,
        })
        .collect();
    // The input's channels.
    let width = input_rows.iter().map(|(_, c)| c.len()).max().unwrap_or(0);
    let chosen: Vec<usize> = match options.input_channels {
        Some(n) => {
            if n > width {
                return Err(ImportError::MissingColumn {
                    file: file.clone(),
                    column: format!("{} channel {}", input_ch.topic, width),
                    found: format!("{width} channels"),
                });
            }
            (0..n).collect()
        }
        None => (0..width)
            .filter(|&k| input_rows.iter().any(|(_, c)| c.get(k).is_some_and(|x| x.is_finite() && *x != 0.0)))
            .collect(),
    };
    if chosen.is_empty() {
        return Err(ImportError::Value {
            file: file.clone(),
            location: format!("topic {}", input_ch.topic),
            column: "channels".into(),
            reason:
                "no channel is ever finite and non-zero: nothing was commanded (name the channels with the \
                     number of input channels)"
                    .into(),
        });
    }
    let input_rows: Vec<(f64, Vec<f64>)> = input_rows
        .into_iter()
        .map(|(t, c)| (t, chosen.iter().map(|&k| c.get(k).copied().unwrap_or(f64::NAN)).collect()))
        .collect();
    let mut pose = Series::from_rows(&pose_ch.topic, pose_rows, all_finite);
    let mut twist = Series::from_rows(&twist_ch.topic, twist_rows, all_finite);
    // Non-finite inputs are kept as messages and drop the samples they hold.
    let mut inputs = Series::from_rows(&input_ch.topic, input_rows, |_| true);
    for s in [&mut pose, &mut twist, &mut inputs] {
        if s.t_s.len() < 2 {
            return Err(ImportError::Value {
                file: file.clone(),
                location: format!("topic {}", s.topic),
                column: "header.stamp".into(),
                reason: format!(
                    "has {} valid message(s) of {} (the others have repeated times or invalid values: non-finite, \
                     or a quaternion far from unit norm); at least 2 are needed",
                    s.t_s.len(),
                    s.t_s.len() + s.dropped
                ),
            });
        }
        s.gap_s = options.max_gap_s.unwrap_or(5.0 * s.median_interval_s());
    }
    let overlap =
        |a: &Series, b: &Series| a.t_s[0] <= b.t_s[b.t_s.len() - 1] && b.t_s[0] <= a.t_s[a.t_s.len() - 1];
    let mut report = UlogReport {
        file: file.clone(),
        source: "ROS 2 bag (MCAP, CDR)".into(),
        input_topic: input_ch.topic.clone(),
        input_channels: chosen.clone(),
        input_meaning: input_meaning(&input_ch.schema, input_frd),
        body_rates: format!(
            "{}.{}",
            twist_ch.topic,
            if odometry.is_some() { "twist.twist.angular" } else { "twist.angular" }
        ),
        frames: format!(
            "world `{world}` ({}), body `{body}` ({}), twist in `{twist_frame}` ({}){}; converted to world ENU, body \
             FLU, R = world_from_body",
            if ned { "NED" } else { "ENU" },
            if frd { "FRD" } else { "FLU" },
            if twist_in_world {
                "world"
            } else if twist_frd {
                "body FRD"
            } else {
                "body FLU"
            },
            if input_frd { format!(", input wrench in `{input_frame}` (FRD)") } else { String::new() }
        ),
        ..UlogReport::default()
    };
    if !overlap(&pose, &inputs) {
        report.warnings.push(format!(
            "{} and {} do not overlap in time: their clocks differ (header stamps against the bag's log time?); \
             time every message by the log time",
            pose.topic, inputs.topic
        ));
    }
    let mut used = vec![pose.stats(), twist.stats(), inputs.stats()];
    used.dedup_by(|a, b| a.topic == b.topic);
    report.topics = used;
    report.duration_s =
        [&pose, &twist, &inputs].iter().filter_map(|s| s.t_s.last().copied()).fold(0.0, f64::max);
    let clock = resampling_clock(path, options.rate_hz, &pose, &twist, &mut report)?;
    let (mut t_s, mut q, mut zeta, mut u) = (Vec::new(), Vec::<Vector12>::new(), Vec::new(), Vec::new());
    let mut segments = Segments::default();
    let why = |s: &Series, d: Drop| match d {
        Drop::Outside => format!("outside {}'s span", s.topic),
        Drop::Gap => format!("gap in {}", s.topic),
    };
    let unit = |v: &[f64]| UnitQuaternion::from_quaternion(Quaternion::new(v[3], v[4], v[5], v[6]));
    for &t in &clock {
        let kept = (|| -> Result<(), String> {
            if let Some((a, b)) = options.time_range_s
                && !(a..=b).contains(&t)
            {
                return Err("outside the time range".into());
            }
            let (i, j, a) = pose.bracket(t).map_err(|d| why(&pose, d))?;
            let rot =
                slerp(&unit(&pose.values[i]), &unit(&pose.values[j]), a).to_rotation_matrix().into_inner();
            let (pi, pj) = (&pose.values[i], &pose.values[j]);
            let p = Vector3::new(
                pi[0] + a * (pj[0] - pi[0]),
                pi[1] + a * (pj[1] - pi[1]),
                pi[2] + a * (pj[2] - pi[2]),
            );
            let tw = twist.lerp(t).map_err(|d| why(&twist, d))?;
            let (mut v, mut w) = (Vector3::new(tw[0], tw[1], tw[2]), Vector3::new(tw[3], tw[4], tw[5]));
            if twist_in_world {
                v = rot.transpose() * v;
                w = rot.transpose() * w;
            }
            let held = inputs.held(t).map_err(|d| why(&inputs, d))?;
            if !all_finite(held) {
                return Err(format!("{} not finite (unused or stopped channels)", inputs.topic));
            }
            if v.norm() < options.min_speed_m_s {
                return Err("below the minimum speed".into());
            }
            if !(all_finite(p.as_slice())
                && all_finite(rot.as_slice())
                && all_finite(v.as_slice())
                && all_finite(w.as_slice()))
            {
                return Err("not finite".into());
            }
            t_s.push(t);
            q.push(coords_from_pose(&p, &rot));
            zeta.push(Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z));
            u.push(held.to_vec());
            Ok(())
        })();
        segments.record(kept, &mut report.dropped);
    }
    let table = into_segments(file, t_s, q, zeta, u, segments.of, &mut report)?;
    Ok((table, report))
}
