//! The dataset file format: MCAP with one JSON message per window on the topic
//! [`WINDOW_TOPIC`] (schema [`WINDOW_SCHEMA_JSON`], encoding `jsonschema`), and one metadata
//! record [`DATASET_METADATA_NAME`] describing the file. JSON keeps the files readable by
//! other tools (Python's `mcap` package, Foxglove); serde_json prints the shortest decimal
//! that round-trips, so every f64 survives exactly. See `docs/dataset-format.md`.

use std::collections::BTreeMap;
use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use hamnav_lie::Vector12;
use mcap::records::{MessageHeader, Metadata, Record};
use nalgebra::{Vector3, Vector6};
use serde::Serialize;
use serde_json::Value;

use super::error::{DatasetError, RecordId};
use super::windows::{Dataset, DatasetMeta, ReadOptions, Window, check_consistent, validate_window};

/// The MCAP topic of the windows.
pub const WINDOW_TOPIC: &str = "/hamnav/dataset/window";
/// The schema name of a window message.
pub const WINDOW_SCHEMA_NAME: &str = "hamnav.DatasetWindow";
/// The name of the file-level metadata record.
pub const DATASET_METADATA_NAME: &str = "hamnav.dataset";
/// The format version written in the metadata (`format_version`).
pub const FORMAT_VERSION: &str = "1";

/// The JSON schema of one window message.
pub const WINDOW_SCHEMA_JSON: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "hamnav.DatasetWindow",
  "description": "One window of N + 1 samples recorded under one constant control u (hamnav dataset format 1). Positions are shifted so that the window starts at 0; the world position of sample k is q[k][0:3] + position_offset_m.",
  "type": "object",
  "required": ["flight", "index", "t_s", "q", "zeta", "u", "position_offset_m"],
  "properties": {
    "flight": {"type": "integer", "minimum": 0, "description": "flight the window comes from"},
    "index": {"type": "integer", "minimum": 0, "description": "position of the window within its flight, in time order"},
    "t_s": {"type": "array", "minItems": 2, "items": {"type": "number"}, "description": "N + 1 sample times in seconds, strictly increasing"},
    "q": {"type": "array", "minItems": 2, "items": {"type": "array", "minItems": 12, "maxItems": 12, "items": {"type": "number"}}, "description": "N + 1 generalized coordinates [p (m), r1, r2, r3]: position, then the rows of R = world_from_body"},
    "zeta": {"type": "array", "minItems": 2, "items": {"type": "array", "minItems": 6, "maxItems": 6, "items": {"type": "number"}}, "description": "N + 1 body-frame velocities [v (m/s), w (rad/s)]"},
    "u": {
      "description": "the control: m numbers held over the window, or N + 1 rows of m numbers (one per sample), which must then be constant",
      "oneOf": [
        {"type": "array", "minItems": 1, "items": {"type": "number"}},
        {"type": "array", "minItems": 2, "items": {"type": "array", "minItems": 1, "items": {"type": "number"}}}
      ]
    },
    "position_offset_m": {"type": "array", "minItems": 3, "maxItems": 3, "items": {"type": "number"}, "description": "the world position subtracted from every sample (m)"}
  }
}"#;

#[derive(Serialize)]
struct WindowMessage<'a> {
    flight: u32,
    index: u32,
    t_s: &'a [f64],
    q: Vec<&'a [f64]>,
    zeta: Vec<&'a [f64]>,
    u: &'a [f64],
    position_offset_m: &'a [f64],
}

fn metadata_map(ds: &Dataset, meta: &DatasetMeta) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("format".to_string(), DATASET_METADATA_NAME.to_string());
    m.insert("format_version".to_string(), FORMAT_VERSION.to_string());
    m.insert("robot".to_string(), meta.robot.clone());
    m.insert("split".to_string(), meta.split.clone());
    m.insert("source".to_string(), meta.source.clone());
    if let Some(seed) = meta.seed {
        m.insert("seed".to_string(), seed.to_string());
    }
    m.insert("config".to_string(), meta.config.clone());
    m.insert("steps".to_string(), ds.steps().to_string());
    m.insert("input_dim".to_string(), ds.input_dim().to_string());
    m.insert("windows".to_string(), ds.len().to_string());
    m.insert("flights".to_string(), ds.flight_ids().len().to_string());
    for (k, v) in &meta.extra {
        m.insert(format!("extra.{k}"), v.clone());
    }
    m
}

fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map_or_else(|| "dataset".into(), |n| n.to_string_lossy().into_owned());
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Writes `ds` (already validated) to `path` atomically.
pub(super) fn write(path: &Path, ds: &Dataset, meta: &DatasetMeta) -> Result<(), DatasetError> {
    let tmp = temp_path(path);
    let result = write_to(&tmp, ds, meta);
    match result {
        Ok(()) => fs::rename(&tmp, path).map_err(|source| {
            let _ = fs::remove_file(&tmp);
            DatasetError::Io {
                file: path.to_path_buf(),
                action: "rename the temporary file into place",
                source,
            }
        }),
        Err(e) => {
            let _ = fs::remove_file(&tmp);
            Err(match e {
                DatasetError::Io { action, source, .. } => {
                    DatasetError::Io { file: path.to_path_buf(), action, source }
                }
                DatasetError::Mcap { source, .. } => DatasetError::Mcap { file: path.to_path_buf(), source },
                other => other,
            })
        }
    }
}

fn write_to(tmp: &Path, ds: &Dataset, meta: &DatasetMeta) -> Result<(), DatasetError> {
    let io =
        |action: &'static str| move |source| DatasetError::Io { file: tmp.to_path_buf(), action, source };
    let mc = |source| DatasetError::Mcap { file: tmp.to_path_buf(), source };
    let file = fs::File::create(tmp).map_err(io("create"))?;
    // Single-threaded zstd: the compressed bytes must not depend on the machine's core count.
    let options = mcap::WriteOptions::new()
        .profile("hamnav")
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(3)
        .compression_threads(0);
    let mut writer = options.create(BufWriter::new(file)).map_err(mc)?;
    let schema =
        writer.add_schema(WINDOW_SCHEMA_NAME, "jsonschema", WINDOW_SCHEMA_JSON.as_bytes()).map_err(mc)?;
    let channel = writer.add_channel(schema, WINDOW_TOPIC, "json", &BTreeMap::new()).map_err(mc)?;
    let mut buf = Vec::new();
    for (i, w) in ds.windows.iter().enumerate() {
        buf.clear();
        let msg = WindowMessage {
            flight: w.flight,
            index: w.index,
            t_s: &w.t_s,
            q: w.q.iter().map(|q| q.as_slice()).collect(),
            zeta: w.zeta.iter().map(|z| z.as_slice()).collect(),
            u: &w.u,
            position_offset_m: w.position_offset_m.as_slice(),
        };
        serde_json::to_writer(&mut buf, &msg).map_err(|e| DatasetError::Record {
            file: tmp.to_path_buf(),
            record: RecordId { message: i, flight: Some(w.flight), index: Some(w.index) },
            field: "*".into(),
            reason: format!("cannot be encoded as JSON: {e}"),
        })?;
        let t0 = w.t_s[0] * 1e9;
        let log_time = if t0.is_finite() && t0 > 0.0 { t0.round().min(u64::MAX as f64) as u64 } else { 0 };
        let header = MessageHeader {
            channel_id: channel,
            sequence: u32::try_from(i).unwrap_or(u32::MAX),
            log_time,
            publish_time: log_time,
        };
        writer.write_to_known_channel(&header, &buf).map_err(mc)?;
    }
    writer
        .write_metadata(&Metadata {
            name: DATASET_METADATA_NAME.to_string(),
            metadata: metadata_map(ds, meta),
        })
        .map_err(mc)?;
    writer.finish().map_err(mc)?;
    let mut inner = writer.into_inner();
    inner.flush().map_err(io("write"))?;
    let file = inner.into_inner().map_err(|e| DatasetError::Io {
        file: tmp.to_path_buf(),
        action: "write",
        source: e.into_error(),
    })?;
    file.sync_all().map_err(io("sync"))?;
    Ok(())
}

/// Reads and validates a dataset file.
pub(super) fn read(path: &Path, options: &ReadOptions) -> Result<(Dataset, DatasetMeta), DatasetError> {
    let file = path.to_path_buf();
    let bytes =
        fs::read(path).map_err(|source| DatasetError::Io { file: file.clone(), action: "read", source })?;
    let mc = |source| DatasetError::Mcap { file: file.clone(), source };
    check_record_fields(&bytes).map_err(|what| DatasetError::File {
        file: file.clone(),
        what: format!("not a readable MCAP file (truncated or corrupt): {what}"),
    })?;

    // Pass 1: every record (this also checks the file's structure end to end).
    let mut meta_map: Option<BTreeMap<String, String>> = None;
    for record in mcap::read::LinearReader::new(&bytes).map_err(mc)? {
        if let Record::Metadata(m) = record.map_err(mc)?
            && m.name == DATASET_METADATA_NAME
        {
            if meta_map.is_some() {
                return Err(DatasetError::File {
                    file,
                    what: format!("has more than one `{DATASET_METADATA_NAME}` metadata record"),
                });
            }
            meta_map = Some(m.metadata);
        }
    }
    let Some(meta_map) = meta_map else {
        return Err(DatasetError::File {
            file,
            what: format!("has no `{DATASET_METADATA_NAME}` metadata record: not a hamnav dataset"),
        });
    };

    // Pass 2: the window messages, with chunk CRCs checked.
    let stream = mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::ValidateChunkCrcs.into())
        .map_err(mc)?;
    let mut windows: Vec<Window> = Vec::new();
    for (i, message) in stream.enumerate() {
        let message = message.map_err(mc)?;
        let record = RecordId { message: i, flight: None, index: None };
        let channel = &message.channel;
        if channel.topic != WINDOW_TOPIC {
            continue;
        }
        if channel.message_encoding != "json" {
            return Err(DatasetError::File {
                file,
                what: format!(
                    "channel `{WINDOW_TOPIC}` has message encoding `{}`, expected `json`",
                    channel.message_encoding
                ),
            });
        }
        match &channel.schema {
            Some(s) if s.name == WINDOW_SCHEMA_NAME && s.encoding == "jsonschema" => {}
            other => {
                return Err(DatasetError::File {
                    file,
                    what: format!(
                        "channel `{WINDOW_TOPIC}` has schema {:?}, expected `{WINDOW_SCHEMA_NAME}` (jsonschema)",
                        other.as_ref().map(|s| (&s.name, &s.encoding))
                    ),
                });
            }
        }
        let window = parse_window(&file, record, &message.data, options)?;
        windows.push(window);
    }

    // Per-window checks, then consistency across windows, then order.
    let (steps, input_dim) =
        (windows.first().map_or(0, Window::steps), windows.first().map_or(0, |w| w.u.len()));
    for (i, w) in windows.iter().enumerate() {
        let record = RecordId { message: i, flight: Some(w.flight), index: Some(w.index) };
        validate_window(&file, &record, w, options)?;
        check_consistent(&file, &record, w.steps(), w.u.len(), steps, input_dim)?;
    }
    let meta = check_metadata(&file, &meta_map, &windows)?;
    let mut order: Vec<usize> = (0..windows.len()).collect();
    order.sort_by_key(|&i| (windows[i].flight, windows[i].index, i));
    for pair in order.windows(2) {
        let (a, b) = (&windows[pair[0]], &windows[pair[1]]);
        if (a.flight, a.index) == (b.flight, b.index) {
            return Err(DatasetError::Record {
                file,
                record: RecordId { message: pair[1], flight: Some(b.flight), index: Some(b.index) },
                field: "flight/index".into(),
                reason: format!("duplicates window #{}", pair[0]),
            });
        }
    }
    let mut ds = Dataset { windows };
    ds.sort();
    if let Some(expected) = options.expected_input_dim
        && expected != input_dim
    {
        return Err(DatasetError::InputDim { file, expected, actual: input_dim });
    }
    Ok((ds, meta))
}

/// The most bytes the chunks of a file may decompress to, in total (8 GiB).
const MAX_UNCOMPRESSED_BYTES: u64 = 1 << 33;
/// The most a chunk may claim to expand when decompressed (plus 1 MiB): the mcap crate
/// reserves a record's claimed length inside a chunk before decompressing it. JSON numbers
/// compress a few times; zstd's own limit is far higher, but no dataset needs it.
const MAX_COMPRESSION_RATIO: u64 = 1024;

/// Checks every length-prefixed field of every record (those inside chunks too, after
/// decompression) against the bytes its record holds, before the mcap crate parses them: it
/// reserves a string's or a chunk's claimed length before reading it, so a corrupt length
/// would allocate up to 4 GiB for a few bytes. Chunk headers are checked on the raw file
/// (they are parsed before their records are seen), and the chunks' declared uncompressed
/// sizes must add up to at most [`MAX_UNCOMPRESSED_BYTES`] (a bound on the work).
fn check_record_fields(bytes: &[u8]) -> Result<(), String> {
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    // The top-level records, framed by hand: opcode, u64 length, body.
    let mut at = mcap::MAGIC.len();
    let mut uncompressed = 0u64;
    let mut largest_chunk = 0u64;
    while at + 9 <= bytes.len() && bytes.get(..mcap::MAGIC.len()) == Some(mcap::MAGIC) {
        let opcode = bytes[at];
        let mut len = [0u8; 8];
        len.copy_from_slice(&bytes[at + 1..at + 9]);
        let len = u64::from_le_bytes(len);
        let body_start = at + 9;
        let Some(body) =
            usize::try_from(len).ok().and_then(|l| bytes.get(body_start..body_start.checked_add(l)?))
        else {
            break; // A truncated record: the mcap crate reports it.
        };
        check_fields(opcode, body).map_err(|e| format!("record at byte {at} (opcode {opcode:#04x}): {e}"))?;
        if opcode == mcap::records::op::CHUNK {
            // check_fields() found the fields: three u64, a u32, the compression, the records.
            let u64_at = |i: usize| u64::from_le_bytes(body[i..i + 8].try_into().unwrap_or_default());
            let size = u64_at(16);
            let name_len = u32::from_le_bytes(body[28..32].try_into().unwrap_or_default()) as usize;
            let compressed = u64_at(32 + name_len);
            let ratio_limit = compressed.saturating_mul(MAX_COMPRESSION_RATIO).saturating_add(1 << 20);
            if size > ratio_limit {
                return Err(format!(
                    "the chunk at byte {at} claims {size} bytes uncompressed from {compressed} compressed, \
                     more than {MAX_COMPRESSION_RATIO} times as many"
                ));
            }
            if name_len == 0 {
                // Uncompressed: the mcap crate subtracts each record's length from what is left
                // of the chunk unchecked (an overflow panic), so every record must fit.
                let start = 32 + name_len + 8;
                let records = &body[start..start + compressed as usize]; // checked to fit
                let mut k = 0;
                while k < records.len() {
                    let len = records
                        .get(k + 1..k + 9)
                        .map(|b| u64::from_le_bytes(b.try_into().unwrap_or_default()));
                    let left = (records.len() - k) as u64;
                    match len {
                        Some(len) if len <= left - 9 => k += 9 + len as usize, // len < records.len()
                        _ => {
                            return Err(format!(
                                "the uncompressed chunk at byte {at} holds a record at its byte {k} that \
                                 does not fit in the {left} bytes left of it"
                            ));
                        }
                    }
                }
            }
            largest_chunk = largest_chunk.max(size);
            uncompressed = uncompressed.saturating_add(size);
            if uncompressed > MAX_UNCOMPRESSED_BYTES {
                return Err(format!(
                    "its chunks claim more than {MAX_UNCOMPRESSED_BYTES} bytes uncompressed, the most read"
                ));
            }
        }
        if opcode == mcap::records::op::FOOTER {
            break;
        }
        at = body_start + body.len();
    }
    // Every record, chunks decompressed, as the mcap crate sees them.
    // No record is longer than the file or, inside a chunk, than the chunk uncompressed.
    let limit = usize::try_from(largest_chunk).unwrap_or(usize::MAX).max(bytes.len());
    let mut reader =
        LinearReader::new_with_options(LinearReaderOptions::default().with_record_length_limit(limit));
    let mut fed = 0;
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(n)) => {
                let n = n.min(bytes.len() - fed);
                reader.insert(n).copy_from_slice(&bytes[fed..fed + n]);
                reader.notify_read(n);
                fed += n;
            }
            Ok(LinearReadEvent::Record { data, opcode }) => {
                check_fields(opcode, data).map_err(|e| format!("record with opcode {opcode:#04x}: {e}"))?;
            }
            Err(e) => return Err(e.to_string()),
        }
    }
    Ok(())
}

/// Checks the length-prefixed fields of one record body (see the MCAP specification's
/// record layouts): every string, map and byte array must fit in what is left of the body.
fn check_fields(opcode: u8, body: &[u8]) -> Result<(), String> {
    use mcap::records::op;
    struct Cursor<'a> {
        body: &'a [u8],
        at: usize,
    }
    impl Cursor<'_> {
        fn skip(&mut self, n: u64, what: &str) -> Result<(), String> {
            let left = (self.body.len() - self.at) as u64;
            if n > left {
                return Err(format!("{what} claims {n} bytes, but only {left} are left in the record"));
            }
            self.at += n as usize; // n <= left, a usize
            Ok(())
        }
        fn int(&mut self, width: usize, what: &str) -> Result<u64, String> {
            let Some(b) = self.body.get(self.at..self.at + width) else {
                return Err(format!("the record ends inside {what}"));
            };
            let mut v = [0u8; 8];
            v[..width].copy_from_slice(b);
            self.at += width;
            Ok(u64::from_le_bytes(v))
        }
        fn string(&mut self, what: &str) -> Result<(), String> {
            let n = self.int(4, what)?;
            self.skip(n, what)
        }
        fn bytes64(&mut self, what: &str) -> Result<(), String> {
            let n = self.int(8, what)?;
            self.skip(n, what)
        }
        fn string_map(&mut self, what: &str) -> Result<(), String> {
            let n = self.int(4, what)?;
            let start = self.at;
            while ((self.at - start) as u64) < n {
                self.string(&format!("a key of {what}"))?;
                self.string(&format!("a value of {what}"))?;
            }
            Ok(())
        }
    }
    let mut c = Cursor { body, at: 0 };
    match opcode {
        op::HEADER => {
            c.string("the profile")?;
            c.string("the library")?;
        }
        op::SCHEMA => {
            c.int(2, "the schema id")?;
            c.string("the schema name")?;
            c.string("the schema encoding")?;
            let n = c.int(4, "the schema data")?;
            c.skip(n, "the schema data")?;
        }
        op::CHANNEL => {
            c.int(2, "the channel id")?;
            c.int(2, "the schema id")?;
            c.string("the topic")?;
            c.string("the message encoding")?;
            c.string_map("the channel metadata")?;
        }
        op::CHUNK => {
            c.int(8, "the start time")?;
            c.int(8, "the end time")?;
            c.int(8, "the uncompressed size")?;
            c.int(4, "the uncompressed CRC")?;
            c.string("the compression")?;
            c.bytes64("the chunk records")?;
        }
        op::CHUNK_INDEX => {
            for what in ["the start time", "the end time", "the chunk offset", "the chunk length"] {
                c.int(8, what)?;
            }
            let n = c.int(4, "the message index offsets")?;
            c.skip(n, "the message index offsets")?;
            c.int(8, "the message index length")?;
            c.string("the compression")?;
        }
        op::ATTACHMENT => {
            c.int(8, "the log time")?;
            c.int(8, "the create time")?;
            c.string("the attachment name")?;
            c.string("the media type")?;
            c.bytes64("the attachment data")?;
        }
        op::ATTACHMENT_INDEX => {
            for what in ["the offset", "the length", "the log time", "the create time", "the data size"] {
                c.int(8, what)?;
            }
            c.string("the attachment name")?;
            c.string("the media type")?;
        }
        op::METADATA => {
            c.string("the metadata name")?;
            c.string_map("the metadata")?;
        }
        op::METADATA_INDEX => {
            c.int(8, "the offset")?;
            c.int(8, "the length")?;
            c.string("the metadata name")?;
        }
        _ => {}
    }
    Ok(())
}

fn check_metadata(
    file: &Path,
    map: &BTreeMap<String, String>,
    windows: &[Window],
) -> Result<DatasetMeta, DatasetError> {
    let bad = |key: &str, reason: String| DatasetError::Metadata {
        file: file.to_path_buf(),
        key: key.to_string(),
        value: map.get(key).cloned().unwrap_or_default(),
        reason,
    };
    let get = |key: &str| map.get(key).ok_or_else(|| bad(key, "is missing".into()));
    let format = get("format")?;
    if format != DATASET_METADATA_NAME {
        return Err(bad("format", format!("expected `{DATASET_METADATA_NAME}`")));
    }
    let version = get("format_version")?;
    if version != FORMAT_VERSION {
        return Err(bad(
            "format_version",
            format!("unsupported version; this reader reads version {FORMAT_VERSION}"),
        ));
    }
    let count = |key: &str| -> Result<usize, DatasetError> {
        get(key)?.parse::<usize>().map_err(|e| bad(key, format!("is not a whole number ({e})")))
    };
    let steps = count("steps")?;
    let input_dim = count("input_dim")?;
    let n_windows = count("windows")?;
    if windows.is_empty() {
        return Err(DatasetError::File {
            file: file.to_path_buf(),
            what: format!("contains no windows on topic `{WINDOW_TOPIC}`"),
        });
    }
    if n_windows != windows.len() {
        return Err(bad(
            "windows",
            format!("the file holds {} window messages (missing or extra messages)", windows.len()),
        ));
    }
    if steps != windows[0].steps() {
        return Err(bad("steps", format!("window #0 has N = {} steps", windows[0].steps())));
    }
    if input_dim != windows[0].u.len() {
        return Err(bad("input_dim", format!("window #0 has {} control inputs", windows[0].u.len())));
    }
    let seed = match map.get("seed") {
        None => None,
        Some(s) => {
            Some(s.parse::<u64>().map_err(|e| bad("seed", format!("is not an unsigned integer ({e})")))?)
        }
    };
    let text = |key: &str| map.get(key).cloned().unwrap_or_default();
    let extra = map
        .iter()
        .filter_map(|(k, v)| k.strip_prefix("extra.").map(|k| (k.to_string(), v.clone())))
        .collect();
    Ok(DatasetMeta {
        robot: text("robot"),
        split: text("split"),
        source: text("source"),
        seed,
        config: text("config"),
        extra,
    })
}

/// Reads one window message, with errors naming the field.
fn parse_window(
    file: &Path,
    mut record: RecordId,
    data: &[u8],
    options: &ReadOptions,
) -> Result<Window, DatasetError> {
    let value: Value = serde_json::from_slice(data).map_err(|e| DatasetError::Record {
        file: file.to_path_buf(),
        record: record.clone(),
        field: "*".into(),
        reason: format!("is not valid JSON: {e}"),
    })?;
    let Value::Object(obj) = value else {
        return Err(DatasetError::Record {
            file: file.to_path_buf(),
            record,
            field: "*".into(),
            reason: "the message is not a JSON object".into(),
        });
    };
    // Flight and index first, so later errors can name them.
    let id = |key: &str, record: &RecordId| -> Result<u32, DatasetError> {
        let err = |reason: String| DatasetError::Record {
            file: file.to_path_buf(),
            record: record.clone(),
            field: key.to_string(),
            reason,
        };
        let v = obj.get(key).ok_or_else(|| err("is missing".into()))?;
        v.as_u64()
            .and_then(|x| u32::try_from(x).ok())
            .ok_or_else(|| err(format!("must be a whole number in 0..=4294967295, got {v}")))
    };
    record.flight = Some(id("flight", &record)?);
    record.index = Some(id("index", &record)?);
    let p = Parser { file, record: &record };
    let t_s = p.numbers(p.field(&obj, "t_s")?, "t_s", None)?;
    let n1 = t_s.len();
    let q = p.rows::<12>(p.field(&obj, "q")?, "q", n1)?;
    let zeta = p.rows::<6>(p.field(&obj, "zeta")?, "zeta", n1)?;
    let u_value = p.field(&obj, "u")?;
    let u = match u_value {
        Value::Array(items) if items.first().is_some_and(Value::is_array) => {
            // One row per sample: accepted when constant.
            if items.len() != n1 {
                return Err(p.err(
                    "u",
                    format!("has {} rows; per-sample controls need one per sample ({n1})", items.len()),
                ));
            }
            let rows: Vec<Vec<f64>> = items
                .iter()
                .enumerate()
                .map(|(k, row)| p.numbers(row, &format!("u[{k}]"), None))
                .collect::<Result<_, _>>()?;
            let m = rows[0].len();
            for (k, row) in rows.iter().enumerate() {
                if row.len() != m {
                    return Err(p.err(&format!("u[{k}]"), format!("has {} entries, u[0] has {m}", row.len())));
                }
                for j in 0..m {
                    let scale = rows[0][j].abs().max(1.0);
                    if (row[j] - rows[0][j]).abs() > options.control_tolerance * scale {
                        return Err(p.err(
                            &format!("u[{k}][{j}]"),
                            format!(
                                "the control varies within the window ({} vs u[0][{j}] = {}, tolerance {:e}); \
                                 a window needs one constant control",
                                row[j], rows[0][j], options.control_tolerance
                            ),
                        ));
                    }
                }
            }
            rows.into_iter().next().unwrap_or_default()
        }
        other => p.numbers(other, "u", None)?,
    };
    let offset = p.numbers(p.field(&obj, "position_offset_m")?, "position_offset_m", Some(3))?;
    let to6 = |r: [f64; 6]| Vector6::from_row_slice(&r);
    Ok(Window {
        flight: record.flight.unwrap_or(0),
        index: record.index.unwrap_or(0),
        t_s,
        q: q.into_iter().map(|r| Vector12::from_row_slice(&r)).collect(),
        zeta: zeta.into_iter().map(to6).collect(),
        u,
        position_offset_m: Vector3::new(offset[0], offset[1], offset[2]),
    })
}

struct Parser<'a> {
    file: &'a Path,
    record: &'a RecordId,
}

impl Parser<'_> {
    fn err(&self, field: &str, reason: String) -> DatasetError {
        DatasetError::Record {
            file: self.file.to_path_buf(),
            record: self.record.clone(),
            field: field.to_string(),
            reason,
        }
    }

    fn field<'v>(
        &self,
        obj: &'v serde_json::Map<String, Value>,
        key: &str,
    ) -> Result<&'v Value, DatasetError> {
        obj.get(key).ok_or_else(|| self.err(key, "is missing".into()))
    }

    /// An array of numbers (`null`, which serde_json writes for NaN and infinities, is
    /// reported as not finite).
    fn numbers(&self, v: &Value, name: &str, len: Option<usize>) -> Result<Vec<f64>, DatasetError> {
        let Value::Array(items) = v else {
            return Err(self.err(name, format!("must be an array of numbers, got {}", kind(v))));
        };
        if let Some(len) = len
            && items.len() != len
        {
            return Err(self.err(name, format!("has {} entries, expected {len}", items.len())));
        }
        items
            .iter()
            .enumerate()
            .map(|(j, x)| match x {
                Value::Number(n) => n
                    .as_f64()
                    .ok_or_else(|| self.err(&format!("{name}[{j}]"), format!("{n} is not a number"))),
                Value::Null => {
                    Err(self.err(&format!("{name}[{j}]"), "is null (NaN or infinite when written)".into()))
                }
                other => {
                    Err(self.err(&format!("{name}[{j}]"), format!("must be a number, got {}", kind(other))))
                }
            })
            .collect()
    }

    /// `n` rows of `K` numbers.
    fn rows<const K: usize>(&self, v: &Value, name: &str, n: usize) -> Result<Vec<[f64; K]>, DatasetError> {
        let Value::Array(items) = v else {
            return Err(self.err(name, format!("must be an array of {n} rows, got {}", kind(v))));
        };
        if items.len() != n {
            return Err(self.err(name, format!("has {} rows, t_s has {n} samples", items.len())));
        }
        items
            .iter()
            .enumerate()
            .map(|(k, row)| {
                let r = self.numbers(row, &format!("{name}[{k}]"), Some(K))?;
                let mut a = [0.0; K];
                a.copy_from_slice(&r);
                Ok(a)
            })
            .collect()
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}
