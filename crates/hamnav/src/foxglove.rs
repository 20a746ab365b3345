//! MCAP logs that Foxglove opens: messages are JSON with Foxglove's well-known schemas
//! (`foxglove.FrameTransform`, `foxglove.PoseInFrame`, `foxglove.PointCloud`,
//! `foxglove.SceneUpdate`) plus plain JSON time series with their own schema, so Foxglove's
//! 3D panel shows the robot, the governor, the path, the scans and the map, and its Plot panel
//! plots the safety margins. Log times are simulated time in nanoseconds.
//!
//! The file is written to a temporary name and renamed on [`FoxgloveLog::finish`], so an
//! interrupted run never leaves a truncated log under the final name.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use nalgebra::{Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};
use serde::Serialize;
use serde_json::{Value, json};

/// An RGBA colour with channels in [0, 1].
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Color {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Opacity.
    pub a: f64,
}

impl Color {
    /// A colour from its channels.
    pub const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Self {
        Self { r, g, b, a }
    }
}

/// A primitive of a `foxglove.SceneUpdate` entity.
#[derive(Clone, Debug, PartialEq)]
pub enum Primitive {
    /// A sphere of the given diameter.
    Sphere {
        /// Centre.
        center: Point3<f64>,
        /// Diameter in metres.
        diameter_m: f64,
        /// Colour.
        color: Color,
    },
    /// Axis-aligned cubes of one size and colour (e.g. occupied voxels).
    Cubes {
        /// Centres.
        centers: Vec<Point3<f64>>,
        /// Edge length in metres.
        size_m: f64,
        /// Colour.
        color: Color,
    },
    /// A polyline.
    LineStrip {
        /// Vertices.
        points: Vec<Point3<f64>>,
        /// Thickness in metres.
        thickness_m: f64,
        /// Colour.
        color: Color,
    },
    /// An arrow from `tail` along the x axis of `rotation`.
    Arrow {
        /// Tail position.
        tail: Point3<f64>,
        /// Orientation (x axis = arrow direction).
        rotation: Matrix3<f64>,
        /// Total length in metres.
        length_m: f64,
        /// Colour.
        color: Color,
    },
}

/// Writes a Foxglove-compatible MCAP log.
pub struct FoxgloveLog {
    writer: mcap::Writer<BufWriter<File>>,
    schemas: BTreeMap<String, u16>,
    channels: BTreeMap<String, u16>,
    sequence: u32,
    tmp_path: PathBuf,
    path: PathBuf,
    // Declared after `writer`, so dropped after it: removes the temporary file of a log that
    // was never finished (a run that failed), so no `.mcap.tmp` is left behind.
    cleanup: RemoveOnDrop,
}

/// Removes a file when dropped, unless disarmed.
struct RemoveOnDrop {
    path: Option<PathBuf>,
}

impl Drop for RemoveOnDrop {
    fn drop(&mut self) {
        if let Some(p) = self.path.take() {
            let _ = std::fs::remove_file(p);
        }
    }
}

fn time(t_s: f64) -> Value {
    let ns = to_ns(t_s);
    json!({ "sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000 })
}

fn to_ns(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

fn vec3(v: &Vector3<f64>) -> Value {
    json!({ "x": v.x, "y": v.y, "z": v.z })
}

fn quat(r: &Matrix3<f64>) -> Value {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    json!({ "x": q.i, "y": q.j, "z": q.k, "w": q.w })
}

fn pose(p: &Vector3<f64>, r: &Matrix3<f64>) -> Value {
    json!({ "position": vec3(p), "orientation": quat(r) })
}

/// Standard base64 (RFC 4648) with padding, for the `bytes` fields of Foxglove JSON messages.
fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        out.push(ALPHABET[(n >> 18) as usize & 63] as char);
        out.push(ALPHABET[(n >> 12) as usize & 63] as char);
        out.push(if chunk.len() > 1 { ALPHABET[(n >> 6) as usize & 63] as char } else { '=' });
        out.push(if chunk.len() > 2 { ALPHABET[n as usize & 63] as char } else { '=' });
    }
    out
}

/// JSON schemas of the well-known Foxglove messages used here (the fields this log writes).
fn well_known_schema(name: &str) -> Value {
    let num = json!({ "type": "number" });
    let time = json!({ "type": "object", "title": "time", "properties": {
        "sec": { "type": "integer", "minimum": 0 }, "nsec": { "type": "integer", "minimum": 0 } } });
    let vector3 = json!({ "title": "foxglove.Vector3", "type": "object",
        "properties": { "x": num, "y": num, "z": num } });
    let quaternion = json!({ "title": "foxglove.Quaternion", "type": "object",
        "properties": { "x": num, "y": num, "z": num, "w": num } });
    let pose = json!({ "title": "foxglove.Pose", "type": "object",
        "properties": { "position": vector3, "orientation": quaternion } });
    let color = json!({ "title": "foxglove.Color", "type": "object",
        "properties": { "r": num, "g": num, "b": num, "a": num } });
    let body = match name {
        "foxglove.FrameTransform" => json!({ "properties": {
            "timestamp": time, "parent_frame_id": { "type": "string" },
            "child_frame_id": { "type": "string" }, "translation": vector3, "rotation": quaternion } }),
        "foxglove.PoseInFrame" => json!({ "properties": {
            "timestamp": time, "frame_id": { "type": "string" }, "pose": pose } }),
        "foxglove.PointCloud" => json!({ "properties": {
            "timestamp": time, "frame_id": { "type": "string" }, "pose": pose,
            "point_stride": { "type": "integer", "minimum": 0 },
            "fields": { "type": "array", "items": { "title": "foxglove.PackedElementField", "type": "object",
                "properties": { "name": { "type": "string" }, "offset": { "type": "integer", "minimum": 0 },
                    "type": { "title": "foxglove.NumericType", "type": "integer" } } } },
            "data": { "type": "string", "contentEncoding": "base64" } } }),
        _ => {
            // foxglove.SceneUpdate
            let entity = json!({ "title": "foxglove.SceneEntity", "type": "object", "properties": {
                "timestamp": time, "frame_id": { "type": "string" }, "id": { "type": "string" },
                "lifetime": { "type": "object", "title": "duration", "properties": {
                    "sec": { "type": "integer" }, "nsec": { "type": "integer", "minimum": 0 } } },
                "frame_locked": { "type": "boolean" },
                "spheres": { "type": "array", "items": { "title": "foxglove.SpherePrimitive", "type": "object",
                    "properties": { "pose": pose, "size": vector3, "color": color } } },
                "cubes": { "type": "array", "items": { "title": "foxglove.CubePrimitive", "type": "object",
                    "properties": { "pose": pose, "size": vector3, "color": color } } },
                "arrows": { "type": "array", "items": { "title": "foxglove.ArrowPrimitive", "type": "object",
                    "properties": { "pose": pose, "shaft_length": num, "shaft_diameter": num,
                        "head_length": num, "head_diameter": num, "color": color } } },
                "lines": { "type": "array", "items": { "title": "foxglove.LinePrimitive", "type": "object",
                    "properties": { "type": { "type": "integer" }, "pose": pose, "thickness": num,
                        "scale_invariant": { "type": "boolean" },
                        "points": { "type": "array", "items": { "title": "foxglove.Point3", "type": "object",
                            "properties": { "x": num, "y": num, "z": num } } },
                        "color": color, "colors": { "type": "array", "items": color },
                        "indices": { "type": "array", "items": { "type": "integer", "minimum": 0 } } } } } } });
            json!({ "properties": {
                "deletions": { "type": "array", "items": { "title": "foxglove.SceneEntityDeletion", "type": "object",
                    "properties": { "timestamp": time, "type": { "type": "integer" }, "id": { "type": "string" } } } },
                "entities": { "type": "array", "items": entity } } })
        }
    };
    let mut schema = json!({ "title": name, "type": "object" });
    if let (Some(obj), Some(props)) = (schema.as_object_mut(), body.get("properties")) {
        obj.insert("properties".into(), props.clone());
    }
    schema
}

impl FoxgloveLog {
    /// Starts a log that will be written to `path` (via a temporary file) on [`Self::finish`].
    pub fn create(path: &Path) -> Result<Self> {
        let tmp_path = path.with_extension("mcap.tmp");
        let file =
            File::create(&tmp_path).with_context(|| format!("cannot create {}", tmp_path.display()))?;
        let cleanup = RemoveOnDrop { path: Some(tmp_path.clone()) };
        let options = mcap::WriteOptions::new().library("hamnav").compression(Some(mcap::Compression::Zstd));
        let writer = options
            .create(BufWriter::new(file))
            .with_context(|| format!("cannot start MCAP {}", tmp_path.display()))?;
        Ok(Self {
            writer,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            sequence: 0,
            tmp_path,
            path: path.to_path_buf(),
            cleanup,
        })
    }

    fn channel(&mut self, topic: &str, schema_name: &str, schema: impl FnOnce() -> Value) -> Result<u16> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let schema_id = match self.schemas.get(schema_name) {
            Some(&id) => id,
            None => {
                let data = serde_json::to_vec(&schema())?;
                let id = self.writer.add_schema(schema_name, "jsonschema", &data)?;
                self.schemas.insert(schema_name.to_string(), id);
                id
            }
        };
        let id = self.writer.add_channel(schema_id, topic, "json", &BTreeMap::new())?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write(&mut self, channel_id: u16, t_s: f64, message: &Value) -> Result<()> {
        let data = serde_json::to_vec(message)?;
        let ns = to_ns(t_s);
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence: self.sequence,
                log_time: ns,
                publish_time: ns,
            },
            &data,
        )?;
        Ok(())
    }

    fn well_known(&mut self, topic: &str, schema_name: &str, t_s: f64, message: &Value) -> Result<()> {
        let id = self.channel(topic, schema_name, || well_known_schema(schema_name))?;
        self.write(id, t_s, message)
    }

    /// A `foxglove.FrameTransform` from `parent` to `child` (`parent_from_child`).
    pub fn frame_transform(
        &mut self,
        topic: &str,
        t_s: f64,
        parent: &str,
        child: &str,
        translation: &Vector3<f64>,
        rotation: &Matrix3<f64>,
    ) -> Result<()> {
        let msg = json!({ "timestamp": time(t_s), "parent_frame_id": parent, "child_frame_id": child,
            "translation": vec3(translation), "rotation": quat(rotation) });
        self.well_known(topic, "foxglove.FrameTransform", t_s, &msg)
    }

    /// A `foxglove.PoseInFrame`.
    pub fn pose(
        &mut self,
        topic: &str,
        t_s: f64,
        frame: &str,
        position: &Vector3<f64>,
        rotation: &Matrix3<f64>,
    ) -> Result<()> {
        let msg = json!({ "timestamp": time(t_s), "frame_id": frame, "pose": pose(position, rotation) });
        self.well_known(topic, "foxglove.PoseInFrame", t_s, &msg)
    }

    /// A `foxglove.PointCloud` of xyz points (float32) in `frame`.
    pub fn point_cloud(&mut self, topic: &str, t_s: f64, frame: &str, points: &[Point3<f64>]) -> Result<()> {
        let mut bytes = Vec::with_capacity(points.len() * 12);
        for p in points {
            for c in [p.x, p.y, p.z] {
                bytes.extend_from_slice(&(c as f32).to_le_bytes());
            }
        }
        let msg = json!({
            "timestamp": time(t_s), "frame_id": frame, "pose": pose(&Vector3::zeros(), &Matrix3::identity()),
            "point_stride": 12,
            "fields": [ { "name": "x", "offset": 0, "type": 7 }, { "name": "y", "offset": 4, "type": 7 },
                        { "name": "z", "offset": 8, "type": 7 } ],
            "data": base64(&bytes),
        });
        self.well_known(topic, "foxglove.PointCloud", t_s, &msg)
    }

    /// A `foxglove.SceneUpdate` replacing the entity `id` on `topic` with `primitives`.
    pub fn scene(
        &mut self,
        topic: &str,
        t_s: f64,
        frame: &str,
        id: &str,
        primitives: &[Primitive],
    ) -> Result<()> {
        let (mut spheres, mut cubes, mut lines, mut arrows) = (vec![], vec![], vec![], vec![]);
        let identity = Matrix3::identity();
        for p in primitives {
            match p {
                Primitive::Sphere { center, diameter_m, color } => spheres.push(json!({
                    "pose": pose(&center.coords, &identity),
                    "size": vec3(&Vector3::repeat(*diameter_m)), "color": color })),
                Primitive::Cubes { centers, size_m, color } => {
                    for c in centers {
                        cubes.push(json!({ "pose": pose(&c.coords, &identity),
                            "size": vec3(&Vector3::repeat(*size_m)), "color": color }));
                    }
                }
                Primitive::LineStrip { points, thickness_m, color } => lines.push(json!({
                    "type": 0, "pose": pose(&Vector3::zeros(), &identity), "thickness": thickness_m,
                    "scale_invariant": false,
                    "points": points.iter().map(|q| vec3(&q.coords)).collect::<Vec<_>>(),
                    "color": color, "colors": [], "indices": [] })),
                Primitive::Arrow { tail, rotation, length_m, color } => arrows.push(json!({
                    "pose": pose(&tail.coords, rotation), "shaft_length": 0.7 * length_m,
                    "shaft_diameter": 0.08 * length_m, "head_length": 0.3 * length_m,
                    "head_diameter": 0.2 * length_m, "color": color })),
            }
        }
        let msg = json!({ "deletions": [], "entities": [ {
            "timestamp": time(t_s), "frame_id": frame, "id": id,
            "lifetime": { "sec": 0, "nsec": 0 }, "frame_locked": false,
            "spheres": spheres, "cubes": cubes, "lines": lines, "arrows": arrows } ] });
        self.well_known(topic, "foxglove.SceneUpdate", t_s, &msg)
    }

    /// A plain JSON message (e.g. a time series sample) with a schema named `schema_name`
    /// derived from the message's own fields (all numbers).
    pub fn json<T: Serialize>(
        &mut self,
        topic: &str,
        schema_name: &str,
        t_s: f64,
        message: &T,
    ) -> Result<()> {
        let value = serde_json::to_value(message)?;
        let id = self.channel(topic, schema_name, || {
            let props: serde_json::Map<String, Value> = value
                .as_object()
                .map(|o| {
                    o.iter()
                        .map(|(k, v)| {
                            let ty = match v {
                                Value::String(_) => "string",
                                Value::Bool(_) => "boolean",
                                Value::Object(_) => "object",
                                Value::Array(_) => "array",
                                _ => "number",
                            };
                            (k.clone(), json!({ "type": ty }))
                        })
                        .collect()
                })
                .unwrap_or_default();
            json!({ "title": schema_name, "type": "object", "properties": props })
        })?;
        self.write(id, t_s, &value)
    }

    /// Finishes the file and moves it to its final name.
    pub fn finish(mut self) -> Result<PathBuf> {
        self.writer.finish().with_context(|| format!("cannot finish {}", self.tmp_path.display()))?;
        drop(self.writer);
        std::fs::rename(&self.tmp_path, &self.path).with_context(|| {
            format!("cannot rename {} to {}", self.tmp_path.display(), self.path.display())
        })?;
        self.cleanup.path = None;
        Ok(self.path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (input, expected) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(input.as_bytes()), expected);
        }
    }

    #[test]
    fn log_round_trips_through_the_mcap_reader() {
        let dir = std::env::temp_dir().join(format!("hamnav-foxglove-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("log.mcap");
        let mut log = FoxgloveLog::create(&path).unwrap();
        let r = Matrix3::identity();
        log.frame_transform("/tf", 0.1, "world", "base_link", &Vector3::new(1.0, 2.0, 3.0), &r).unwrap();
        log.pose("/robot/pose", 0.1, "world", &Vector3::new(1.0, 2.0, 3.0), &r).unwrap();
        log.point_cloud("/lidar", 0.1, "world", &[Point3::new(1.0, 0.0, 0.0), Point3::new(0.0, 1.0, 0.0)])
            .unwrap();
        let color = Color::rgba(1.0, 0.0, 0.0, 0.5);
        log.scene(
            "/governor",
            0.2,
            "world",
            "g",
            &[Primitive::Sphere { center: Point3::origin(), diameter_m: 1.0, color }],
        )
        .unwrap();
        #[derive(Serialize)]
        struct Sample {
            delta_e: f64,
        }
        log.json("/safety", "hamnav.Safety", 0.2, &Sample { delta_e: 1.5 }).unwrap();
        let written = log.finish().unwrap();
        let bytes = std::fs::read(&written).unwrap();
        let messages: Vec<_> = mcap::MessageStream::new(&bytes).unwrap().map(|m| m.unwrap()).collect();
        assert_eq!(messages.len(), 5);
        let topics: Vec<_> = messages.iter().map(|m| m.channel.topic.clone()).collect();
        assert_eq!(topics, ["/tf", "/robot/pose", "/lidar", "/governor", "/safety"]);
        let pc: Value = serde_json::from_slice(&messages[2].data).unwrap();
        assert_eq!(pc["point_stride"], 12);
        assert_eq!(messages[2].channel.schema.as_ref().unwrap().name, "foxglove.PointCloud");
        assert_eq!(messages[4].log_time, 200_000_000);
        assert!(!dir.join("log.mcap.tmp").exists());
        // A log dropped unfinished (a failed run) leaves no temporary file behind.
        let unfinished = FoxgloveLog::create(&dir.join("failed.mcap")).unwrap();
        assert!(dir.join("failed.mcap.tmp").exists());
        drop(unfinished);
        assert!(!dir.join("failed.mcap.tmp").exists() && !dir.join("failed.mcap").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
