//! User obstacles from triangle meshes: STL (binary or ASCII) and Wavefront OBJ files.
//!
//! A mesh becomes one obstacle with its own BVH of triangles (parry's `TriMesh`). A closed,
//! consistently oriented mesh is a solid: the signed distance is negative inside it, as
//! `d(p, O)` of the paper's eq. (dyO) needs. An open mesh (a terrain, a single wall) is a
//! surface: its distance is never negative.

use std::collections::HashMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};
use parry3d_f64::math::Vector;
use parry3d_f64::query::{PointQueryWithLocation, Ray, RayCast};
use parry3d_f64::shape::{TriMesh, TriMeshFlags};
use serde::{Deserialize, Serialize};

use super::common::WorldError;
use super::primitive::{TriangleMesh, rotation_from_rpy};

/// A mesh file placed in the world.
///
/// In TOML (one `[[mesh]]` table each; `path` is relative to the TOML file):
/// ```toml
/// [[mesh]]
/// path = "meshes/warehouse.stl"
/// scale = 1.0
/// position_m = [0.0, 0.0, 0.0]
/// rpy_rad = [0.0, 0.0, 0.0]
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshConfig {
    /// The `.stl` or `.obj` file (relative paths are relative to the file that names them).
    pub path: PathBuf,
    /// Uniform scale applied to the file's coordinates (e.g. 0.001 for millimetres).
    #[serde(default = "one")]
    pub scale: f64,
    /// Where the file's origin goes in the world, metres.
    #[serde(default)]
    pub position_m: Point3<f64>,
    /// Roll, pitch, yaw of the file's axes in the world, radians.
    #[serde(default)]
    pub rpy_rad: Vector3<f64>,
    /// `true`: the mesh must be closed (an error otherwise) and its inside is an obstacle;
    /// `false`: only its surface is; unset: solid when it is closed.
    #[serde(default)]
    pub solid: Option<bool>,
}

fn one() -> f64 {
    1.0
}

impl MeshConfig {
    /// A mesh file at the world origin, unscaled.
    pub fn new(path: impl Into<PathBuf>) -> MeshConfig {
        MeshConfig {
            path: path.into(),
            scale: 1.0,
            position_m: Point3::origin(),
            rpy_rad: Vector3::zeros(),
            solid: None,
        }
    }
}

/// A triangle-mesh obstacle in world coordinates.
#[derive(Clone)]
pub struct MeshObstacle {
    source: Option<PathBuf>,
    solid: bool,
    mesh: TriMesh,
}

impl std::fmt::Debug for MeshObstacle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MeshObstacle")
            .field("source", &self.source)
            .field("solid", &self.solid)
            .field("triangles", &self.mesh.indices().len())
            .finish()
    }
}

fn to_parry(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

fn from_parry(v: Vector) -> Point3<f64> {
    Point3::new(v.x, v.y, v.z)
}

fn mesh_error(path: &Path, message: impl Into<String>) -> WorldError {
    WorldError::Mesh { path: path.to_path_buf(), message: message.into() }
}

impl MeshObstacle {
    /// Builds an obstacle from a triangle mesh in world coordinates. `solid` as in
    /// [`MeshConfig::solid`]; `source` names the file in errors.
    pub fn from_triangles(
        mesh: &TriangleMesh,
        solid: Option<bool>,
        source: Option<&Path>,
    ) -> Result<MeshObstacle, WorldError> {
        let name = source.unwrap_or(Path::new("<mesh>"));
        if mesh.triangles.is_empty() {
            return Err(mesh_error(name, "the mesh has no triangles"));
        }
        if let Some(v) = mesh.vertices.iter().find(|v| !v.coords.iter().all(|c| c.is_finite())) {
            return Err(mesh_error(name, format!("vertex {:?} is not finite", v.coords.as_slice())));
        }
        let n = mesh.vertices.len() as u32;
        if let Some((i, t)) = mesh.triangles.iter().enumerate().find(|(_, t)| t.iter().any(|&k| k >= n)) {
            return Err(mesh_error(name, format!("triangle {i} {t:?} indexes past the {n} vertices")));
        }
        let (vertices, mut triangles) = weld(mesh);
        if triangles.is_empty() {
            return Err(mesh_error(name, "every triangle is degenerate (repeated vertices)"));
        }
        let closed = boundary_edges(&triangles);
        let volume = signed_volume(&vertices, &triangles);
        let is_solid = match solid {
            Some(false) => false,
            Some(true) => {
                if closed != 0 {
                    return Err(mesh_error(
                        name,
                        format!(
                            "`solid = true` needs a closed, consistently oriented mesh, but {closed} edges are \
                             not shared by exactly two oppositely oriented triangles"
                        ),
                    ));
                }
                if volume.abs() < 1e-12 {
                    return Err(mesh_error(name, "`solid = true` but the closed mesh encloses no volume"));
                }
                true
            }
            None => closed == 0 && volume.abs() >= 1e-12,
        };
        if is_solid && volume < 0.0 {
            // Inside-out: flip every triangle so that normals point outward.
            for t in &mut triangles {
                t.swap(1, 2);
            }
        }
        let flags = if is_solid { TriMeshFlags::ORIENTED } else { TriMeshFlags::empty() };
        let points: Vec<Vector> = vertices.iter().map(|p| to_parry(&p.coords)).collect();
        let mesh = TriMesh::with_flags(points, triangles, flags)
            .map_err(|e| mesh_error(name, format!("cannot build the triangle mesh: {e}")))?;
        Ok(MeshObstacle { source: source.map(Path::to_path_buf), solid: is_solid, mesh })
    }

    /// The file the mesh came from, if any.
    pub fn source(&self) -> Option<&Path> {
        self.source.as_deref()
    }

    /// Whether the inside of the mesh is an obstacle (a closed mesh) or only its surface.
    pub fn is_solid(&self) -> bool {
        self.solid
    }

    /// The number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.mesh.indices().len()
    }

    /// The mesh in world coordinates (welded vertices, outward triangles when solid).
    pub fn to_triangle_mesh(&self) -> TriangleMesh {
        TriangleMesh {
            vertices: self.mesh.vertices().iter().map(|v| from_parry(*v)).collect(),
            triangles: self.mesh.indices().to_vec(),
        }
    }

    /// The triangles, for the world's ray-cast hierarchy.
    pub(crate) fn triangles(&self) -> impl Iterator<Item = Triangle> + '_ {
        let v = self.mesh.vertices();
        self.mesh.indices().iter().map(move |t| {
            let [a, b, c] = t.map(|i| Vector3::new(v[i as usize].x, v[i as usize].y, v[i as usize].z));
            Triangle { a, e1: b - a, e2: c - a }
        })
    }

    pub(crate) fn aabb(&self) -> (Vector3<f64>, Vector3<f64>) {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for v in self.mesh.vertices() {
            let v = Vector3::new(v.x, v.y, v.z);
            lo = lo.inf(&v);
            hi = hi.sup(&v);
        }
        (lo, hi)
    }

    #[inline]
    pub(crate) fn cast_ray(&self, o: &Vector3<f64>, d: &Vector3<f64>, max_t: f64) -> Option<f64> {
        let ray = Ray::new(to_parry(o), to_parry(d));
        self.mesh.cast_local_ray(&ray, max_t, self.solid).filter(|t| *t < max_t)
    }

    /// Signed distance if it is below `max_dist`, else `None`. A solid mesh is always
    /// searched in full, so that a point deep inside is never missed.
    pub(crate) fn signed_distance(&self, p: &Point3<f64>, max_dist: f64) -> Option<f64> {
        let q = to_parry(&p.coords);
        let max_dist = if self.solid { f64::INFINITY } else { max_dist };
        let (proj, _) = self.mesh.project_local_point_and_get_location_with_max_dist(q, false, max_dist)?;
        let d = (proj.point - q).length();
        Some(if self.solid && proj.is_inside { -d } else { d })
    }
}

/// A triangle as its first corner and the two edges from it, for ray casts.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Triangle {
    a: Vector3<f64>,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
}

impl Triangle {
    pub(crate) fn aabb(&self) -> (Vector3<f64>, Vector3<f64>) {
        let (b, c) = (self.a + self.e1, self.a + self.e2);
        (self.a.inf(&b).inf(&c), self.a.sup(&b).sup(&c))
    }

    /// Where the ray `o + t d` crosses the triangle (either side), if `0 <= t < max_t`
    /// (Moller-Trumbore). Edges are slightly inclusive so that rays do not slip between
    /// neighbouring triangles. Not inlined, like `Solid::cast_ray`, to keep the BVH walk compact.
    #[inline(never)]
    pub(crate) fn cast_ray(&self, o: &Vector3<f64>, d: &Vector3<f64>, max_t: f64) -> Option<f64> {
        const EDGE: f64 = 1e-12;
        let p = d.cross(&self.e2);
        let det = self.e1.dot(&p);
        if det.abs() < 1e-300 {
            return None;
        }
        let inv = 1.0 / det;
        let s = o - self.a;
        let u = s.dot(&p) * inv;
        if !(-EDGE..=1.0 + EDGE).contains(&u) {
            return None;
        }
        let q = s.cross(&self.e1);
        let v = d.dot(&q) * inv;
        if v < -EDGE || u + v > 1.0 + EDGE {
            return None;
        }
        let t = self.e2.dot(&q) * inv;
        (t >= 0.0 && t < max_t).then_some(t)
    }
}

/// Merges vertices at identical positions and drops degenerate triangles.
fn weld(mesh: &TriangleMesh) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
    let mut index: HashMap<[u64; 3], u32> = HashMap::new();
    let mut vertices = Vec::new();
    let remap: Vec<u32> = mesh
        .vertices
        .iter()
        .map(|v| {
            // +0.0 and -0.0 are the same position.
            let key = [v.x + 0.0, v.y + 0.0, v.z + 0.0].map(f64::to_bits);
            *index.entry(key).or_insert_with(|| {
                vertices.push(*v);
                (vertices.len() - 1) as u32
            })
        })
        .collect();
    let triangles = mesh
        .triangles
        .iter()
        .map(|t| t.map(|i| remap[i as usize]))
        .filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2])
        .collect();
    (vertices, triangles)
}

/// The number of directed edges without exactly one opposite twin (0 for a closed,
/// consistently oriented manifold).
fn boundary_edges(triangles: &[[u32; 3]]) -> usize {
    let mut count: HashMap<(u32, u32), i32> = HashMap::new();
    for t in triangles {
        for k in 0..3 {
            *count.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
        }
    }
    count.iter().filter(|&(&(a, b), &c)| c != 1 || count.get(&(b, a)).copied() != Some(1)).count()
}

fn signed_volume(vertices: &[Point3<f64>], triangles: &[[u32; 3]]) -> f64 {
    let c = vertices.iter().fold(Vector3::zeros(), |s, v| s + v.coords) / vertices.len() as f64;
    triangles
        .iter()
        .map(|t| {
            let [a, b, d] = t.map(|i| vertices[i as usize].coords - c);
            a.dot(&b.cross(&d)) / 6.0
        })
        .sum()
}

/// Reads a mesh file (`.stl` or `.obj`, by extension) in its own coordinates.
pub fn read_mesh_file(path: &Path) -> Result<TriangleMesh, WorldError> {
    let bytes =
        std::fs::read(path).map_err(|source| WorldError::Read { path: path.to_path_buf(), source })?;
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("stl") => read_stl(path, bytes),
        Some("obj") => read_obj(path, &bytes),
        _ => Err(mesh_error(path, "unknown mesh format: expected a `.stl` or `.obj` file")),
    }
}

fn read_stl(path: &Path, mut bytes: Vec<u8>) -> Result<TriangleMesh, WorldError> {
    let stl_error = |message: String| WorldError::Stl { path: path.to_path_buf(), message };
    // stl_io takes any file starting with "solid " for ASCII, but many exporters write that
    // into binary headers too. A file with the exact length of the binary layout (80-byte
    // header, u32 count, 50 bytes a triangle) and bytes that are not text after the header
    // is binary: blank the word so that stl_io reads it as such.
    let declared = (bytes.len() >= 84)
        .then(|| u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize);
    let text = |b: &u8| b.is_ascii_graphic() || b.is_ascii_whitespace();
    let binary_layout = declared.is_some_and(|n| bytes.len() == 84 + 50 * n);
    let looks_binary = binary_layout && !bytes[80..].iter().all(text);
    let ascii = bytes.starts_with(b"solid") && !looks_binary;
    if !ascii {
        let Some(count) = declared else {
            return Err(stl_error(format!(
                "{} bytes is too short for binary STL and it is not ASCII STL",
                bytes.len()
            )));
        };
        if bytes.len() != 84 + 50 * count {
            return Err(stl_error(format!(
                "not ASCII STL, and as binary STL its header says {count} triangles ({} bytes) but the file has {} bytes",
                84 + 50 * count,
                bytes.len()
            )));
        }
        if bytes.starts_with(b"solid") {
            bytes[..5].copy_from_slice(b"     ");
        }
    } else if matches!(bytes.get(5), Some(b'\n' | b'\r') | None) {
        // An unnamed solid ("solid" alone on its line): stl_io wants "solid <name>".
        bytes.splice(5..5, b" unnamed".iter().copied());
    }
    let mesh = stl_io::read_stl(&mut Cursor::new(bytes))
        .map_err(|e| WorldError::Stl { path: path.to_path_buf(), message: e.to_string() })?;
    Ok(TriangleMesh {
        vertices: mesh.vertices.iter().map(|v| Point3::new(v[0] as f64, v[1] as f64, v[2] as f64)).collect(),
        triangles: mesh.faces.iter().map(|f| f.vertices.map(|i| i as u32)).collect(),
    })
}

/// Checks every face index of an OBJ file before tobj resolves them: tobj computes
/// `3 vn + 2` and `2 vt + 1` unchecked (an overflow panic, or a wrapped index, for a huge
/// or a too-negative relative index), so each index must be nonzero and within the number
/// of vertices, texture coordinates or normals (the ones before it, for a relative index).
fn check_obj_indices(path: &Path, bytes: &[u8]) -> Result<(), WorldError> {
    let obj_error = |message: String| WorldError::Obj { path: path.to_path_buf(), message };
    let text = std::str::from_utf8(bytes).map_err(|e| obj_error(format!("not UTF-8 text: {e}")))?;
    const KINDS: [(&str, &str); 3] = [("v", "vertices"), ("vt", "texture coordinates"), ("vn", "normals")];
    let mut total = [0usize; 3];
    for line in text.lines() {
        if let Some(k) = line.split_whitespace().next().and_then(|w| KINDS.iter().position(|(n, _)| *n == w))
        {
            total[k] += 1;
        }
    }
    let mut before = [0usize; 3];
    for (l, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        let first = words.next();
        if let Some(k) = first.and_then(|w| KINDS.iter().position(|(n, _)| *n == w)) {
            before[k] += 1;
            continue;
        }
        if !matches!(first, Some("f" | "l" | "p")) {
            continue;
        }
        for word in words {
            for (k, part) in word.split('/').enumerate().take(3) {
                let Ok(x) = part.parse::<i64>() else { continue };
                // tobj ignores texture and normal indices when the file has none.
                if k > 0 && total[k] == 0 {
                    continue;
                }
                let (count, within) =
                    if x < 0 { (before[k], "before it") } else { (total[k], "in the file") };
                if x == 0 || x.unsigned_abs() > count as u64 {
                    return Err(obj_error(format!(
                        "line {}: index {x} in `{word}` is out of range: there are {count} {} {within}",
                        l + 1,
                        KINDS[k].1
                    )));
                }
            }
        }
    }
    Ok(())
}

fn read_obj(path: &Path, bytes: &[u8]) -> Result<TriangleMesh, WorldError> {
    check_obj_indices(path, bytes)?;
    // Other fields exist when tobj features are enabled elsewhere in the build.
    #[allow(clippy::needless_update)]
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
        ..Default::default()
    };
    let (models, _materials) = tobj::load_obj_buf(&mut Cursor::new(bytes), &options, |_| {
        // Materials do not matter for geometry; do not open .mtl files.
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| WorldError::Obj { path: path.to_path_buf(), message: e.to_string() })?;
    let mut out = TriangleMesh::default();
    for model in &models {
        let m = &model.mesh;
        let part = TriangleMesh {
            vertices: m.positions.chunks_exact(3).map(|p| Point3::new(p[0], p[1], p[2])).collect(),
            triangles: m.indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
        };
        out.append(&part);
    }
    if out.triangles.is_empty() {
        return Err(WorldError::Obj {
            path: path.to_path_buf(),
            message: "no faces (`f` lines) found".into(),
        });
    }
    Ok(out)
}

/// Loads a mesh obstacle from its config, resolving a relative path against `base_dir`.
pub(crate) fn load_mesh(config: &MeshConfig, base_dir: &Path) -> Result<MeshObstacle, WorldError> {
    let path = if config.path.is_absolute() { config.path.clone() } else { base_dir.join(&config.path) };
    if !(config.scale.is_finite() && config.scale > 0.0) {
        return Err(WorldError::Invalid {
            field: "mesh.scale".into(),
            value: config.scale.to_string(),
            reason: format!("must be finite and > 0 (mesh {})", path.display()),
        });
    }
    let mut mesh = read_mesh_file(&path)?;
    let rot = rotation_from_rpy(&config.rpy_rad);
    for v in &mut mesh.vertices {
        *v = Point3::from(rot * (v.coords * config.scale) + config.position_m.coords);
    }
    MeshObstacle::from_triangles(&mesh, config.solid, Some(&path))
}
