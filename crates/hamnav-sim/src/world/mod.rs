//! Worlds: the unsafe set `O` of the paper's problem 1, as static obstacles in a BVH.
//!
//! A [`World`] holds analytic [`Primitive`]s (procedural forests and cluttered rooms, or a
//! user's list) and triangle meshes ([`MeshObstacle`], from STL or OBJ files), optionally
//! above a ground plane handled analytically. It answers ray casts (for the LiDAR) and the
//! true signed distance to `O` (for checking safety, `d(p, O)` of eq. (dyO); the navigator
//! never sees it: it only learns of the world through LiDAR points).

mod bvh;
mod cluttered;
mod common;
mod forest;
mod grid;
mod mesh;
mod primitive;

use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

pub use cluttered::ClutteredConfig;
pub use common::{Bounds, ClearZone, Shortfall, WorldError};
pub(crate) use common::{MAX_FILE_DEPTH, invalid};
pub use forest::ForestConfig;
pub use mesh::{MeshConfig, MeshObstacle, read_mesh_file};

use mesh::Triangle;
pub use primitive::{Primitive, TriangleMesh, rotation_from_rpy};

use bvh::Bvh;
pub(crate) use grid::{GridScratch, RayGrid};
use primitive::Solid;

/// A user world: a list of primitives and meshes, optionally over a ground plane.
///
/// ```toml
/// kind = "custom"
/// ground_z_m = 0.0
///
/// [[primitive]]
/// shape = "sphere"
/// position_m = [4.0, 0.0, 1.5]
/// radius_m = 0.5
///
/// [[mesh]]
/// path = "room.stl"
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CustomWorldConfig {
    /// Height of the ground plane (the half-space below it is an obstacle); none if unset.
    #[serde(default)]
    pub ground_z_m: Option<f64>,
    /// The world's extent for mapping and planning; by default the obstacles' bounding box.
    #[serde(default)]
    pub bounds: Option<Bounds>,
    /// Analytic obstacles (`[[primitive]]` tables).
    #[serde(default)]
    pub primitive: Vec<Primitive>,
    /// Mesh obstacles (`[[mesh]]` tables).
    #[serde(default)]
    pub mesh: Vec<MeshConfig>,
}

/// A world description, as a TOML table with a `kind`: `"forest"`, `"cluttered"`, `"custom"`
/// or `"file"` (`path = "..."`: a world TOML file, relative to the file that names it).
/// Embed it in a scenario as a `[world]` table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum WorldConfig {
    /// A seeded procedural forest (the paper's Fig. 4).
    Forest(ForestConfig),
    /// A seeded procedural cluttered indoor space (the paper's Fig. 3).
    Cluttered(ClutteredConfig),
    /// Primitives and meshes listed by the user.
    Custom(CustomWorldConfig),
    /// A reference to a world TOML file.
    File {
        /// The file, relative to the file that names it.
        path: PathBuf,
    },
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig::Forest(ForestConfig::default())
    }
}

impl WorldConfig {
    /// Parses a world description; `origin` names the text in errors (usually its file).
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<WorldConfig, WorldError> {
        toml::from_str(text)
            .map_err(|e| WorldError::Toml { path: origin.to_path_buf(), message: e.to_string() })
    }

    /// Reads a world description from a TOML file.
    pub fn load(path: &Path) -> Result<WorldConfig, WorldError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| WorldError::Read { path: path.to_path_buf(), source })?;
        WorldConfig::from_toml_str(&text, path)
    }

    /// The description as TOML text.
    pub fn to_toml_string(&self) -> String {
        // Every field is a number, string, array or table: serialization cannot fail.
        toml::to_string(self).unwrap_or_default()
    }
}

/// The static obstacles of a simulated world, with ray casts and true distances.
///
/// Distances are signed: the Euclidean distance to the nearest obstacle outside, zero on a
/// surface, negative inside. Outside obstacles the value is exact; inside it is minus the
/// largest depth below the surface of any one obstacle (primitive, solid mesh or ground) that
/// contains the point. Open meshes have no inside (their distance is never negative).
#[derive(Clone)]
pub struct World {
    description: String,
    ground_z_m: Option<f64>,
    primitives: Vec<Primitive>,
    solids: Vec<Solid>,
    meshes: Vec<MeshObstacle>,
    /// The meshes' triangles, one by one, for ray casts.
    triangles: Vec<Triangle>,
    /// Ray casts: items `0..solids.len()` are the solids, the rest the triangles.
    ray_bvh: Bvh,
    /// Whole-scan casts: balls covering each solid (see `grid`).
    covers: Vec<grid::Cover>,
    pieces: Vec<grid::Piece>,
    /// Distances: items `0..solids.len()` are the solids, the rest whole meshes (their own
    /// parry BVH finds the nearest triangle and tells inside from outside).
    distance_bvh: Bvh,
    bounds: Bounds,
    /// What a generator was asked to place and could not (empty when it built everything).
    shortfalls: Vec<Shortfall>,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("description", &self.description)
            .field("ground_z_m", &self.ground_z_m)
            .field("primitives", &self.primitives.len())
            .field("meshes", &self.meshes)
            .field("bounds", &self.bounds)
            .finish()
    }
}

impl World {
    /// A world of the given obstacles. `bounds` defaults to their bounding box (down to the
    /// ground, if any). Each primitive is checked (finite pose, positive sizes).
    pub fn new(
        ground_z_m: Option<f64>,
        primitives: Vec<Primitive>,
        meshes: Vec<MeshObstacle>,
        bounds: Option<Bounds>,
    ) -> Result<World, WorldError> {
        if let Some(g) = ground_z_m
            && !g.is_finite()
        {
            return Err(invalid("ground_z_m", g, "must be finite"));
        }
        for (i, p) in primitives.iter().enumerate() {
            p.check().map_err(|(field, value, reason)| {
                invalid(format!("primitive[{i}].{field} ({})", p.shape_name()), value, reason)
            })?;
        }
        if let Some(b) = &bounds
            && !(0..3).all(|i| b.min_m[i].is_finite() && b.max_m[i].is_finite() && b.min_m[i] < b.max_m[i])
        {
            return Err(invalid(
                "bounds",
                format!("{:?} .. {:?}", b.min_m.coords.as_slice(), b.max_m.coords.as_slice()),
                "needs finite min_m < max_m on every axis",
            ));
        }
        let solids: Vec<Solid> = primitives.iter().map(Solid::new).collect();
        let mut boxes: Vec<(Vector3<f64>, Vector3<f64>)> = solids.iter().map(Solid::aabb).collect();
        boxes.extend(meshes.iter().map(MeshObstacle::aabb));
        let to_box = |(lo, hi): &(Vector3<f64>, Vector3<f64>)| ((*lo).into(), (*hi).into());
        let distance_bvh = Bvh::new(&boxes.iter().map(to_box).collect::<Vec<_>>());
        let triangles: Vec<Triangle> = meshes.iter().flat_map(|m| m.triangles()).collect();
        let ray_boxes: Vec<([f64; 3], [f64; 3])> = solids
            .iter()
            .map(|s| to_box(&s.aabb()))
            .chain(triangles.iter().map(|t| to_box(&t.aabb())))
            .collect();
        let ray_bvh = Bvh::new(&ray_boxes);
        let (covers, pieces) = grid::covers(&solids);
        let bounds = bounds.unwrap_or_else(|| {
            let mut lo = Vector3::repeat(f64::INFINITY);
            let mut hi = Vector3::repeat(f64::NEG_INFINITY);
            for (a, b) in &boxes {
                lo = lo.inf(a);
                hi = hi.sup(b);
            }
            if let Some(g) = ground_z_m {
                lo.z = g;
                hi.z = hi.z.max(g);
            }
            if boxes.is_empty() {
                // Only a ground (or nothing): a unit box on it.
                let g = ground_z_m.unwrap_or(0.0);
                lo = Vector3::new(-0.5, -0.5, g);
                hi = Vector3::new(0.5, 0.5, g + 1.0);
            }
            Bounds { min_m: lo.into(), max_m: hi.into() }
        });
        let description = format!(
            "{} primitives, {} meshes{}",
            primitives.len(),
            meshes.len(),
            if ground_z_m.is_some() { ", ground" } else { "" }
        );
        Ok(World {
            description,
            ground_z_m,
            primitives,
            solids,
            meshes,
            triangles,
            ray_bvh,
            covers,
            pieces,
            distance_bvh,
            bounds,
            shortfalls: Vec::new(),
        })
    }

    /// Builds the world a description names. Relative paths (meshes, referenced files) are
    /// relative to `base_dir`, the folder of the file holding the description.
    pub fn from_config(config: &WorldConfig, base_dir: &Path) -> Result<World, WorldError> {
        World::from_config_at_depth(config, base_dir, 0)
    }

    fn from_config_at_depth(
        config: &WorldConfig,
        base_dir: &Path,
        depth: usize,
    ) -> Result<World, WorldError> {
        match config {
            WorldConfig::Forest(c) => World::forest(c),
            WorldConfig::Cluttered(c) => World::cluttered(c),
            WorldConfig::Custom(c) => {
                let meshes =
                    c.mesh.iter().map(|m| mesh::load_mesh(m, base_dir)).collect::<Result<Vec<_>, _>>()?;
                let mut world = World::new(c.ground_z_m, c.primitive.clone(), meshes, c.bounds)?;
                world.description = format!("custom world: {}", world.description);
                Ok(world)
            }
            WorldConfig::File { path } => {
                let path = if path.is_absolute() { path.clone() } else { base_dir.join(path) };
                if depth >= MAX_FILE_DEPTH {
                    return Err(WorldError::TooDeep { path });
                }
                // Read and parse errors name this file already; later ones get it prefixed.
                let inner = WorldConfig::load(&path)?;
                let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
                World::from_config_at_depth(&inner, &dir, depth + 1)
                    .map_err(|e| WorldError::InFile { path: path.clone(), source: Box::new(e) })
            }
        }
    }

    /// Reads a world TOML file and builds it (paths in it are relative to its folder).
    pub fn load(path: &Path) -> Result<World, WorldError> {
        World::from_config(&WorldConfig::File { path: path.to_path_buf() }, Path::new(""))
    }

    /// A seeded procedural forest (see [`ForestConfig`]).
    pub fn forest(config: &ForestConfig) -> Result<World, WorldError> {
        let (primitives, bounds, shortfalls) = forest::generate(config)?;
        let mut world = World::new(Some(config.ground_z_m), primitives, Vec::new(), Some(bounds))?;
        world.description = format!("forest (seed {}): {}", config.seed, world.description);
        world.shortfalls = shortfalls;
        Ok(world)
    }

    /// A seeded procedural cluttered indoor world (see [`ClutteredConfig`]).
    pub fn cluttered(config: &ClutteredConfig) -> Result<World, WorldError> {
        let (primitives, bounds, shortfalls) = cluttered::generate(config)?;
        let mut world = World::new(Some(0.0), primitives, Vec::new(), Some(bounds))?;
        world.description = format!("cluttered (seed {}): {}", config.seed, world.description);
        world.shortfalls = shortfalls;
        Ok(world)
    }

    /// What the generator that made this world was asked to place and could not: one entry
    /// per kind of obstacle it placed fewer of (empty for a world built as asked, and for
    /// worlds from files).
    pub fn shortfalls(&self) -> &[Shortfall] {
        &self.shortfalls
    }

    /// A short human-readable description (kind, seed, obstacle counts).
    pub fn description(&self) -> &str {
        &self.description
    }

    /// The height of the ground plane, if there is one (everything below it is an obstacle).
    pub fn ground_z_m(&self) -> Option<f64> {
        self.ground_z_m
    }

    /// The analytic obstacles.
    pub fn primitives(&self) -> &[Primitive] {
        &self.primitives
    }

    /// The mesh obstacles.
    pub fn meshes(&self) -> &[MeshObstacle] {
        &self.meshes
    }

    /// The number of obstacles (primitives and meshes; the ground not counted).
    pub fn obstacle_count(&self) -> usize {
        self.primitives.len() + self.meshes.len()
    }

    /// The world's extent: every obstacle (and the generated area) is inside it, the ground
    /// plane extends beyond it. Mapping and planning stay inside it.
    pub fn bounds(&self) -> Bounds {
        self.bounds
    }

    /// The world as one triangle mesh (for export or display): primitives tessellated with
    /// `segments` around each circle, meshes as they are, and the ground (if any) as a
    /// square under the bounds grown by `ground_margin_m`.
    pub fn to_triangle_mesh(&self, segments: usize, ground_margin_m: f64) -> TriangleMesh {
        let mut out = TriangleMesh::default();
        for p in &self.primitives {
            out.append(&p.tessellate(segments));
        }
        for m in &self.meshes {
            out.append(&m.to_triangle_mesh());
        }
        if let Some(g) = self.ground_z_m {
            let (lo, hi) = (
                self.bounds.min_m.coords.add_scalar(-ground_margin_m),
                self.bounds.max_m.coords.add_scalar(ground_margin_m),
            );
            let base = out.vertices.len() as u32;
            out.vertices.extend([
                Point3::new(lo.x, lo.y, g),
                Point3::new(hi.x, lo.y, g),
                Point3::new(hi.x, hi.y, g),
                Point3::new(lo.x, hi.y, g),
            ]);
            out.triangles.extend([[base, base + 1, base + 2], [base, base + 2, base + 3]]);
        }
        out
    }

    /// Where the ray from `origin` along the unit vector `direction` first meets an obstacle,
    /// if before `max_range_m`: the distance along the ray (0 if `origin` is inside a
    /// primitive or below the ground; from inside a mesh, where the ray leaves it).
    #[inline]
    pub fn cast_ray(&self, origin: &Point3<f64>, direction: &Vector3<f64>, max_range_m: f64) -> Option<f64> {
        self.cast_ray_coords(&origin.coords, direction, max_range_m)
    }

    #[inline]
    pub(crate) fn cast_ray_coords(&self, o: &Vector3<f64>, d: &Vector3<f64>, max_t: f64) -> Option<f64> {
        let mut limit = max_t;
        let mut hit = None;
        if let Some(g) = self.ground_z_m {
            if o.z <= g {
                return Some(0.0);
            }
            if d.z < 0.0 {
                let t = (g - o.z) / d.z;
                if t < limit {
                    limit = t;
                    hit = Some(t);
                }
            }
        }
        let n = self.solids.len() as u32;
        let found = self.ray_bvh.cast_ray((*o).into(), (*d).into(), limit, |item, best| {
            if item < n {
                self.solids[item as usize].cast_ray(o, d, best)
            } else {
                self.triangles[(item - n) as usize].cast_ray(o, d, best)
            }
        });
        found.or(hit)
    }

    /// Casts `P` rays from one origin at once (directions `d[axis][ray]`, unit): for each,
    /// the distance along it to its first hit before `max_t`, as [`World::cast_ray`].
    #[inline]
    pub(crate) fn cast_packet<const P: usize>(
        &self,
        o: &Vector3<f64>,
        d: &[[f64; P]; 3],
        max_t: f64,
    ) -> [Option<f64>; P] {
        let mut best = [max_t; P];
        let mut ground_hit = [false; P];
        if let Some(g) = self.ground_z_m {
            if o.z <= g {
                return [Some(0.0); P];
            }
            for r in 0..P {
                if d[2][r] < 0.0 {
                    let t = (g - o.z) / d[2][r];
                    if t < best[r] {
                        best[r] = t;
                        ground_hit[r] = true;
                    }
                }
            }
        }
        let n = self.solids.len() as u32;
        let found = self.ray_bvh.cast_packet((*o).into(), d, &mut best, |item, r, b| {
            let dr = Vector3::new(d[0][r], d[1][r], d[2][r]);
            if item < n {
                self.solids[item as usize].cast_ray(o, &dr, b)
            } else {
                self.triangles[(item - n) as usize].cast_ray(o, &dr, b)
            }
        });
        std::array::from_fn(|r| (found[r] || ground_hit[r]).then_some(best[r]))
    }

    /// Casts a LiDAR's whole ray grid from `o` (see `grid`): `dirs` are the rays in the
    /// world frame, `rot` turns the grid's frame into the world. `hits[k]` is ray `k`'s
    /// first hit before `max_t`, as [`World::cast_ray`]. Returns `false`, touching nothing,
    /// for worlds with meshes (their triangles are cast by packets).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn cast_grid(
        &self,
        o: &Vector3<f64>,
        rot: &nalgebra::Matrix3<f64>,
        grid: &RayGrid<'_>,
        dirs: &[Vector3<f64>],
        max_t: f64,
        best: &mut Vec<f64>,
        found: &mut Vec<bool>,
        scratch: &mut GridScratch,
    ) -> bool {
        if !self.triangles.is_empty() {
            return false;
        }
        best.clear();
        found.clear();
        best.resize(dirs.len(), max_t);
        found.resize(dirs.len(), false);
        if let Some(g) = self.ground_z_m {
            if o.z <= g {
                best.fill(0.0);
                found.fill(true);
                return true;
            }
            for (k, d) in dirs.iter().enumerate() {
                if d.z < 0.0 {
                    let t = (g - o.z) / d.z;
                    if t < best[k] {
                        best[k] = t;
                        found[k] = true;
                    }
                }
            }
        }
        grid::cast_grid(&self.solids, &self.covers, &self.pieces, o, rot, grid, dirs, best, found, scratch);
        true
    }

    /// The signed distance from `point` to the obstacles, metres (see the type's docs): for
    /// checking safety only, never for the navigator.
    pub fn distance(&self, point: &Point3<f64>) -> f64 {
        self.distance_below(point, f64::INFINITY).unwrap_or(f64::INFINITY)
    }

    /// The truncated distance `min(d(p, O), beta)` of the paper's eq. (dyO).
    pub fn truncated_distance(&self, point: &Point3<f64>, beta_m: f64) -> f64 {
        self.distance_below(point, beta_m).unwrap_or(beta_m).min(beta_m)
    }

    /// Whether `point` is inside an obstacle or on its surface (`distance <= 0`).
    pub fn contains(&self, point: &Point3<f64>) -> bool {
        self.distance_below(point, f64::MIN_POSITIVE).is_some()
    }

    /// Whether the closed ball of `radius_m` around `center` touches an obstacle
    /// (`distance <= radius_m`).
    pub fn intersects_ball(&self, center: &Point3<f64>, radius_m: f64) -> bool {
        self.distance_below(center, radius_m.next_up()).is_some()
    }

    /// The signed distance if it is below `limit`, else `None`.
    fn distance_below(&self, p: &Point3<f64>, limit: f64) -> Option<f64> {
        let ground = self.ground_z_m.map(|g| p.z - g).filter(|d| *d < limit);
        let n = self.solids.len() as u32;
        let found = self.distance_bvh.min_distance(p.coords.into(), ground.unwrap_or(limit), |item, best| {
            if item < n {
                Some(self.solids[item as usize].signed_distance(p))
            } else {
                self.meshes[(item - n) as usize].signed_distance(p, best)
            }
        });
        found.or(ground)
    }
}

/// Brute-force versions of the queries (no BVH), for tests of the BVH paths.
#[doc(hidden)]
pub fn brute_force_cast_ray(world: &World, o: &Point3<f64>, d: &Vector3<f64>, max_t: f64) -> Option<f64> {
    let mut best: Option<f64> = None;
    if let Some(g) = world.ground_z_m {
        if o.z <= g {
            return Some(0.0);
        }
        if d.z < 0.0 {
            let t = (g - o.z) / d.z;
            if t < max_t {
                best = Some(t);
            }
        }
    }
    for s in &world.solids {
        if let Some(t) = s.cast_ray(&o.coords, d, best.unwrap_or(max_t)) {
            best = Some(t);
        }
    }
    for m in &world.meshes {
        if let Some(t) = m.cast_ray(&o.coords, d, best.unwrap_or(max_t)) {
            best = Some(t);
        }
    }
    best
}

/// Brute-force signed distance (no BVH), for tests of the BVH paths.
#[doc(hidden)]
pub fn brute_force_distance(world: &World, p: &Point3<f64>) -> f64 {
    let mut best = world.ground_z_m.map_or(f64::INFINITY, |g| p.z - g);
    for s in &world.solids {
        best = best.min(s.signed_distance(p));
    }
    for m in &world.meshes {
        if let Some(d) = m.signed_distance(p, f64::INFINITY) {
            best = best.min(d);
        }
    }
    best
}
