//! MCAP logs that Foxglove opens with no setup: messages are JSON under Foxglove's published
//! JSON schemas (`foxglove.FrameTransform`, `foxglove.PoseInFrame`, `foxglove.PointCloud`,
//! `foxglove.SceneUpdate`, vendored in `crates/hamnav-navigation/schemas/foxglove/` and embedded as each
//! channel's schema), plus plain JSON time series with a schema of their own, so Foxglove's 3D
//! panel shows the true world, the robot model, the governor, the path, the scans and the map,
//! and its Plot panel plots the safety margins of eq. pbf. Log times are simulated time in
//! nanoseconds.
//!
//! The file is written to a temporary name and renamed on [`FoxgloveLog::finish`], so an
//! interrupted run never leaves a truncated log under the final name.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use hamnav_lie::Pose;
use nalgebra::{Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};
use serde::Serialize;
use serde_json::{Value, json};

/// Foxglove's published JSON schemas, `(name, schema)`, vendored from the npm package
/// `@foxglove/schemas` 2.1.0 (MIT; see `schemas/foxglove/README.md`).
pub const FOXGLOVE_SCHEMAS: [(&str, &str); 4] = [
    ("foxglove.FrameTransform", include_str!("../schemas/foxglove/FrameTransform.json")),
    ("foxglove.PoseInFrame", include_str!("../schemas/foxglove/PoseInFrame.json")),
    ("foxglove.PointCloud", include_str!("../schemas/foxglove/PointCloud.json")),
    ("foxglove.SceneUpdate", include_str!("../schemas/foxglove/SceneUpdate.json")),
];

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

/// A primitive of a `foxglove.SceneUpdate` entity. Poses are `frame_from_shape` in the
/// entity's frame; a primitive with a non-finite size or pose is left out of the message
/// (Foxglove's schemas have no place for NaN or infinity).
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
    /// A box with a pose.
    Box {
        /// `frame_from_box` (the box's centre and axes).
        pose: Pose,
        /// Full edge lengths along the box's axes, m.
        size_m: Vector3<f64>,
        /// Colour.
        color: Color,
    },
    /// A cylinder, or a cone or frustum, along the local z axis, centred on the pose.
    Cylinder {
        /// `frame_from_cylinder`.
        pose: Pose,
        /// Diameter at the bottom (local `z = -length_m / 2`) before `bottom_scale`, m.
        diameter_m: f64,
        /// Length along the axis, m.
        length_m: f64,
        /// Scale of the bottom face's diameter (1 for a cylinder).
        bottom_scale: f64,
        /// Scale of the top face's diameter (1 for a cylinder, 0 for a cone's apex).
        top_scale: f64,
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
    /// A triangle list: every three vertices are one triangle.
    Triangles {
        /// Vertices, three per triangle.
        points: Vec<Point3<f64>>,
        /// Colour.
        color: Color,
    },
}

impl Primitive {
    /// Whether every number of the primitive is finite (what Foxglove's schemas can carry).
    fn is_finite(&self) -> bool {
        let pose_ok = |p: &Pose| p.rotation.iter().chain(p.translation.iter()).all(|x| x.is_finite());
        let pts_ok = |v: &[Point3<f64>]| v.iter().all(|p| p.coords.iter().all(|x| x.is_finite()));
        match self {
            Primitive::Sphere { center, diameter_m, .. } => pts_ok(&[*center]) && diameter_m.is_finite(),
            Primitive::Cubes { centers, size_m, .. } => pts_ok(centers) && size_m.is_finite(),
            Primitive::Box { pose, size_m, .. } => pose_ok(pose) && size_m.iter().all(|x| x.is_finite()),
            Primitive::Cylinder { pose, diameter_m, length_m, bottom_scale, top_scale, .. } => {
                pose_ok(pose) && [diameter_m, length_m, bottom_scale, top_scale].iter().all(|x| x.is_finite())
            }
            Primitive::LineStrip { points, thickness_m, .. } => pts_ok(points) && thickness_m.is_finite(),
            Primitive::Arrow { tail, rotation, length_m, .. } => {
                pts_ok(&[*tail]) && rotation.iter().all(|x| x.is_finite()) && length_m.is_finite()
            }
            Primitive::Triangles { points, .. } => pts_ok(points),
        }
    }
}

/// One `foxglove.SceneEntity`: an id, the frame its primitives are in, and whether it moves
/// with that frame (`frame_locked`: a robot model in `base_link`).
#[derive(Clone, Debug, PartialEq)]
pub struct Entity<'a> {
    /// The entity id (a later message with the same id on the same topic replaces it).
    pub id: &'a str,
    /// The frame of the primitives' poses.
    pub frame_id: &'a str,
    /// Whether the entity follows its frame as the frame moves.
    pub frame_locked: bool,
    /// `key = value` pairs Foxglove shows when the entity is selected.
    pub metadata: &'a [(&'a str, &'a str)],
    /// The primitives.
    pub primitives: &'a [Primitive],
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

// The messages are written from typed, borrowed structs rather than `serde_json::Value` trees:
// a map log holds thousands of cubes, and building a tree of maps per cube cost more than the
// whole navigation step (issue 12's Foxglove logging made the default flight 2.4x slower).

#[derive(Serialize)]
struct Time {
    sec: u64,
    nsec: u64,
}

#[derive(Serialize)]
struct Xyz {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Serialize)]
struct Quat {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Serialize)]
struct PoseMsg {
    position: Xyz,
    orientation: Quat,
}

const IDENTITY_QUAT: Quat = Quat { x: 0.0, y: 0.0, z: 0.0, w: 1.0 };

/// An empty list of a field hamnav does not fill (`texts`, `models`, `colors`, ...).
type Empty = [(); 0];

fn time(t_s: f64) -> Time {
    let ns = to_ns(t_s);
    Time { sec: ns / 1_000_000_000, nsec: ns % 1_000_000_000 }
}

fn to_ns(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

fn vec3(v: &Vector3<f64>) -> Xyz {
    Xyz { x: v.x, y: v.y, z: v.z }
}

fn quat(r: &Matrix3<f64>) -> Quat {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    Quat { x: q.i, y: q.j, z: q.k, w: q.w }
}

fn pose(p: &Vector3<f64>, r: &Matrix3<f64>) -> PoseMsg {
    PoseMsg { position: vec3(p), orientation: quat(r) }
}

/// A pose at `p` with the identity rotation (no quaternion conversion).
fn position_pose(p: &Vector3<f64>) -> PoseMsg {
    PoseMsg { position: vec3(p), orientation: IDENTITY_QUAT }
}

fn pose_of(p: &Pose) -> PoseMsg {
    pose(&p.translation, &p.rotation)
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

/// The published schema of a Foxglove message (`FOXGLOVE_SCHEMAS`).
fn well_known_schema(name: &str) -> Result<&'static str> {
    FOXGLOVE_SCHEMAS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, s)| *s)
        .with_context(|| format!("no vendored Foxglove schema named {name}"))
}

/// The JSON schema of a plain JSON message, from its first value: every field required,
/// numbers `number` (or `null`: serde writes a NaN or an infinite value as `null`, e.g. the
/// sensed distance with nothing in range), arrays of numbers.
fn own_schema(schema_name: &str, value: &Value) -> Value {
    let mut props = serde_json::Map::new();
    let mut required = Vec::new();
    if let Some(o) = value.as_object() {
        for (k, v) in o {
            let ty = match v {
                Value::String(_) => json!({ "type": "string" }),
                Value::Bool(_) => json!({ "type": "boolean" }),
                Value::Object(_) => json!({ "type": "object" }),
                Value::Array(_) => json!({ "type": "array", "items": { "type": ["number", "null"] } }),
                _ => json!({ "type": ["number", "null"] }),
            };
            props.insert(k.clone(), ty);
            required.push(Value::String(k.clone()));
        }
    }
    json!({ "title": schema_name, "type": "object", "properties": props, "required": required })
}

/// A cube or a sphere of `foxglove.SceneEntity` (the same fields).
#[derive(Serialize)]
struct ShapeMsg<'a> {
    pose: PoseMsg,
    size: Xyz,
    color: &'a Color,
}

#[derive(Serialize)]
struct CylinderMsg<'a> {
    pose: PoseMsg,
    size: Xyz,
    bottom_scale: f64,
    top_scale: f64,
    color: &'a Color,
}

#[derive(Serialize)]
struct LineMsg<'a> {
    #[serde(rename = "type")]
    kind: u8,
    pose: PoseMsg,
    thickness: f64,
    scale_invariant: bool,
    points: Vec<Xyz>,
    color: &'a Color,
    colors: Empty,
    indices: Empty,
}

#[derive(Serialize)]
struct ArrowMsg<'a> {
    pose: PoseMsg,
    shaft_length: f64,
    shaft_diameter: f64,
    head_length: f64,
    head_diameter: f64,
    color: &'a Color,
}

#[derive(Serialize)]
struct TrianglesMsg<'a> {
    pose: PoseMsg,
    points: Vec<Xyz>,
    color: &'a Color,
    colors: Empty,
    indices: Empty,
}

#[derive(Serialize)]
struct KeyValue<'a> {
    key: &'a str,
    value: &'a str,
}

#[derive(Serialize)]
struct EntityMsg<'a> {
    timestamp: Time,
    frame_id: &'a str,
    id: &'a str,
    lifetime: Time,
    frame_locked: bool,
    metadata: Vec<KeyValue<'a>>,
    arrows: Vec<ArrowMsg<'a>>,
    cubes: Vec<ShapeMsg<'a>>,
    spheres: Vec<ShapeMsg<'a>>,
    cylinders: Vec<CylinderMsg<'a>>,
    lines: Vec<LineMsg<'a>>,
    triangles: Vec<TrianglesMsg<'a>>,
    texts: Empty,
    models: Empty,
}

#[derive(Serialize)]
struct SceneUpdateMsg<'a> {
    deletions: Empty,
    entities: Vec<EntityMsg<'a>>,
}

fn points_msg(points: &[Point3<f64>]) -> Vec<Xyz> {
    points.iter().map(|q| vec3(&q.coords)).collect()
}

fn entity_msg<'a>(t_s: f64, e: &Entity<'a>) -> EntityMsg<'a> {
    let mut m = EntityMsg {
        timestamp: time(t_s),
        frame_id: e.frame_id,
        id: e.id,
        lifetime: Time { sec: 0, nsec: 0 },
        frame_locked: e.frame_locked,
        metadata: e.metadata.iter().map(|(key, value)| KeyValue { key, value }).collect(),
        arrows: vec![],
        cubes: vec![],
        spheres: vec![],
        cylinders: vec![],
        lines: vec![],
        triangles: vec![],
        texts: [],
        models: [],
    };
    for p in e.primitives.iter().filter(|p| p.is_finite()) {
        match p {
            Primitive::Sphere { center, diameter_m, color } => m.spheres.push(ShapeMsg {
                pose: position_pose(&center.coords),
                size: vec3(&Vector3::repeat(*diameter_m)),
                color,
            }),
            Primitive::Cubes { centers, size_m, color } => {
                m.cubes.extend(centers.iter().map(|c| ShapeMsg {
                    pose: position_pose(&c.coords),
                    size: vec3(&Vector3::repeat(*size_m)),
                    color,
                }));
            }
            Primitive::Box { pose, size_m, color } => {
                m.cubes.push(ShapeMsg { pose: pose_of(pose), size: vec3(size_m), color })
            }
            Primitive::Cylinder { pose, diameter_m, length_m, bottom_scale, top_scale, color } => {
                m.cylinders.push(CylinderMsg {
                    pose: pose_of(pose),
                    size: vec3(&Vector3::new(*diameter_m, *diameter_m, *length_m)),
                    bottom_scale: *bottom_scale,
                    top_scale: *top_scale,
                    color,
                })
            }
            Primitive::LineStrip { points, thickness_m, color } => m.lines.push(LineMsg {
                kind: 0,
                pose: position_pose(&Vector3::zeros()),
                thickness: *thickness_m,
                scale_invariant: false,
                points: points_msg(points),
                color,
                colors: [],
                indices: [],
            }),
            Primitive::Arrow { tail, rotation, length_m, color } => m.arrows.push(ArrowMsg {
                pose: pose(&tail.coords, rotation),
                shaft_length: 0.7 * length_m,
                shaft_diameter: 0.08 * length_m,
                head_length: 0.3 * length_m,
                head_diameter: 0.2 * length_m,
                color,
            }),
            Primitive::Triangles { points, color } => m.triangles.push(TrianglesMsg {
                pose: position_pose(&Vector3::zeros()),
                points: points_msg(points),
                color,
                colors: [],
                indices: [],
            }),
        }
    }
    m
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

    fn channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema: impl FnOnce() -> Result<Vec<u8>>,
    ) -> Result<u16> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let schema_id = match self.schemas.get(schema_name) {
            Some(&id) => id,
            None => {
                let data = schema()?;
                let id = self.writer.add_schema(schema_name, "jsonschema", &data)?;
                self.schemas.insert(schema_name.to_string(), id);
                id
            }
        };
        let id = self.writer.add_channel(schema_id, topic, "json", &BTreeMap::new())?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write(&mut self, channel_id: u16, t_s: f64, message: &impl Serialize) -> Result<()> {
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

    fn well_known(
        &mut self,
        topic: &str,
        schema_name: &str,
        t_s: f64,
        message: &impl Serialize,
    ) -> Result<()> {
        let id =
            self.channel(topic, schema_name, || Ok(well_known_schema(schema_name)?.as_bytes().to_vec()))?;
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
        #[derive(Serialize)]
        struct FrameTransformMsg<'a> {
            timestamp: Time,
            parent_frame_id: &'a str,
            child_frame_id: &'a str,
            translation: Xyz,
            rotation: Quat,
        }
        let msg = FrameTransformMsg {
            timestamp: time(t_s),
            parent_frame_id: parent,
            child_frame_id: child,
            translation: vec3(translation),
            rotation: quat(rotation),
        };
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
        #[derive(Serialize)]
        struct PoseInFrameMsg<'a> {
            timestamp: Time,
            frame_id: &'a str,
            pose: PoseMsg,
        }
        let msg = PoseInFrameMsg { timestamp: time(t_s), frame_id: frame, pose: pose(position, rotation) };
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
        #[derive(Serialize)]
        struct FieldMsg {
            name: &'static str,
            offset: u32,
            #[serde(rename = "type")]
            kind: u8,
        }
        #[derive(Serialize)]
        struct PointCloudMsg<'a> {
            timestamp: Time,
            frame_id: &'a str,
            pose: PoseMsg,
            point_stride: u32,
            fields: [FieldMsg; 3],
            data: String,
        }
        // Type 7 is FLOAT32 in foxglove.NumericType.
        let field = |name, offset| FieldMsg { name, offset, kind: 7 };
        let msg = PointCloudMsg {
            timestamp: time(t_s),
            frame_id: frame,
            pose: position_pose(&Vector3::zeros()),
            point_stride: 12,
            fields: [field("x", 0), field("y", 4), field("z", 8)],
            data: base64(&bytes),
        };
        self.well_known(topic, "foxglove.PointCloud", t_s, &msg)
    }

    /// A `foxglove.SceneUpdate` replacing the entity `id` on `topic` with `primitives` (in
    /// `frame`, not frame-locked).
    pub fn scene(
        &mut self,
        topic: &str,
        t_s: f64,
        frame: &str,
        id: &str,
        primitives: &[Primitive],
    ) -> Result<()> {
        let entity = Entity { id, frame_id: frame, frame_locked: false, metadata: &[], primitives };
        self.scene_entities(topic, t_s, &[entity])
    }

    /// A `foxglove.SceneUpdate` adding or replacing `entities` on `topic`; each stays until it
    /// is replaced (lifetime 0).
    pub fn scene_entities(&mut self, topic: &str, t_s: f64, entities: &[Entity<'_>]) -> Result<()> {
        let msg =
            SceneUpdateMsg { deletions: [], entities: entities.iter().map(|e| entity_msg(t_s, e)).collect() };
        self.well_known(topic, "foxglove.SceneUpdate", t_s, &msg)
    }

    /// A plain JSON message (e.g. a time series sample) with a schema named `schema_name`
    /// derived from the first message's fields (every field required; see `own_schema`).
    pub fn json<T: Serialize>(
        &mut self,
        topic: &str,
        schema_name: &str,
        t_s: f64,
        message: &T,
    ) -> Result<()> {
        let id = self.channel(topic, schema_name, || {
            Ok(serde_json::to_vec(&own_schema(schema_name, &serde_json::to_value(message)?))?)
        })?;
        self.write(id, t_s, message)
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
