//! `configs/eval.toml`: the world families of the Monte Carlo evaluation (seeded forests at
//! several densities, seeded cluttered rooms, mesh worlds the user lists), the methods that
//! fly every world, and the scenario each family's flights start from. Every field is checked
//! before the first flight; errors name the file, the field and the value.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use hamnav_governor::Aabb;
use hamnav_sim::{ClearZone, ClutteredConfig, ForestConfig, WorldConfig};
use nalgebra::{Point3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::navigate::{MethodChoice, ModelChoice, RobotChoice, ScenarioConfig};

/// A method row of the evaluation: a safety method flown with a model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MethodRow {
    /// The safety method.
    pub method: MethodChoice,
    /// The model its controller is built on.
    pub model: ModelChoice,
}

impl MethodRow {
    /// The row's name in every output: `governor-learned`, `governor-true`, `direct`,
    /// `direct-true`, `cbf-qp`, `cbf-qp-true` (the baselines use the learned model unless
    /// named otherwise).
    pub fn name(self) -> String {
        match (self.method, self.model) {
            (MethodChoice::Governor, m) => format!("governor-{}", m.name()),
            (m, ModelChoice::Learned) => m.name().to_string(),
            (m, ModelChoice::True) => format!("{}-true", m.name()),
        }
    }

    /// Parses a row name (see [`Self::name`]).
    pub fn parse(text: &str) -> Result<Self> {
        let all = [
            (MethodChoice::Governor, ModelChoice::Learned),
            (MethodChoice::Governor, ModelChoice::True),
            (MethodChoice::Direct, ModelChoice::Learned),
            (MethodChoice::Direct, ModelChoice::True),
            (MethodChoice::CbfQp, ModelChoice::Learned),
            (MethodChoice::CbfQp, ModelChoice::True),
        ];
        for (method, model) in all {
            let row = Self { method, model };
            if row.name() == text {
                return Ok(row);
            }
        }
        let names: Vec<String> =
            all.iter().map(|(method, model)| Self { method: *method, model: *model }.name()).collect();
        bail!("unknown method {text:?}: expected one of {}", names.join(", "))
    }
}

/// What kind of worlds a family generates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum FamilyKind {
    /// Seeded forests: trunks at `density_per_m2`, at least `min_gap_m` apart, in a
    /// `size_m` area; start and goal on opposite short sides at random lateral offsets.
    Forest {
        /// Extent along x (the flight direction) and y, metres.
        size_m: [f64; 2],
        /// Target trees per square metre.
        density_per_m2: f64,
        /// Clearance between trunk surfaces, metres.
        min_gap_m: f64,
        /// Flight height, metres.
        #[serde(default = "default_flight_height")]
        height_m: f64,
    },
    /// Seeded cluttered rooms (walls with doors and windows, boxes, pillars, slabs).
    Cluttered {
        /// Inside of the room, metres.
        size_m: [f64; 3],
        /// Cross walls.
        #[serde(default = "default_cross_walls")]
        cross_walls: usize,
        /// Floor boxes.
        #[serde(default = "default_boxes")]
        boxes: usize,
        /// Pillars.
        #[serde(default = "default_pillars")]
        pillars: usize,
        /// Floating slabs.
        #[serde(default = "default_overhangs")]
        overhangs: usize,
    },
    /// A world file (meshes or primitives) the user lists, flown from `start_m` to `goal_m`
    /// with seeded offsets of up to `jitter_m` (each checked free in the true world).
    File {
        /// The world TOML, relative to the evaluation config.
        path: PathBuf,
        /// Nominal start, metres.
        start_m: [f64; 3],
        /// Nominal goal, metres.
        goal_m: [f64; 3],
        /// Largest horizontal offset of start and goal, metres.
        #[serde(default)]
        jitter_m: f64,
        /// Mapping and planning bounds (the arena the robot may use).
        bounds: Aabb,
    },
}

fn default_flight_height() -> f64 {
    1.5
}
fn default_cross_walls() -> usize {
    2
}
fn default_boxes() -> usize {
    10
}
fn default_pillars() -> usize {
    5
}
fn default_overhangs() -> usize {
    3
}

/// A family of worlds (unknown fields are refused by [`FamilyKind`], which takes the fields
/// this struct does not).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Family {
    /// The family's name in every output.
    pub name: String,
    /// The scenario (rates, LiDAR, map, governor, safety, ...) its flights start from, relative
    /// to the evaluation config; its world, start, goal, map bounds and timeout are replaced.
    pub scenario: PathBuf,
    /// Simulated seconds before a flight ends with `timeout`.
    pub timeout_s: f64,
    /// This family's number of worlds [default: the config's `worlds`; `--worlds` sets every
    /// family's].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub worlds: Option<usize>,
    /// How the worlds are made.
    #[serde(flatten)]
    pub kind: FamilyKind,
}

/// `configs/eval.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// Seed of the world generators (world `i` of a family uses `seed + i`).
    pub seed: u64,
    /// Worlds per family, unless a family sets its own `worlds` (`--worlds` sets every
    /// family's).
    pub worlds: usize,
    /// The method rows (`--methods`), e.g. `["governor-learned", "governor-true", "direct",
    /// "cbf-qp"]`.
    pub methods: Vec<String>,
    /// The families.
    #[serde(rename = "family")]
    pub families: Vec<Family>,
    /// The robot every flight flies (`--robot`): the families' scenarios' own (the hexarotor),
    /// or `"quadrotor"` in the same worlds.
    #[serde(default, skip_serializing_if = "RobotChoice::is_scenario_default")]
    pub robot: RobotChoice,
    /// The folder relative paths are resolved against.
    #[serde(skip)]
    pub base_dir: PathBuf,
    /// The file, for error messages.
    #[serde(skip)]
    pub source: PathBuf,
}

/// Most flights one evaluation may hold (families x worlds x methods).
pub const MAX_FLIGHTS: usize = 1_000_000;

impl EvalConfig {
    /// Reads and checks an evaluation config.
    pub fn from_file(file: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
        Self::from_toml_str(&text, file)
    }

    /// Parses and checks an evaluation config; `file` names it in errors and its folder
    /// resolves relative paths.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Self> {
        let mut config: Self =
            toml::from_str(text).with_context(|| format!("{}: invalid evaluation config", file.display()))?;
        config.base_dir = file.parent().map(Path::to_path_buf).unwrap_or_default();
        config.source = file.to_path_buf();
        config.validate().with_context(|| format!("{}: invalid evaluation config", file.display()))?;
        Ok(config)
    }

    /// The number of worlds of `family`.
    pub fn worlds_of(&self, family: &Family) -> usize {
        family.worlds.unwrap_or(self.worlds)
    }

    /// The number of worlds over every family.
    pub fn total_worlds(&self) -> usize {
        self.families.iter().fold(0usize, |n, f| n.saturating_add(self.worlds_of(f)))
    }

    /// Gives every family `n` worlds (`--worlds`).
    pub fn set_worlds(&mut self, n: usize) {
        self.worlds = n;
        for f in &mut self.families {
            f.worlds = None;
        }
    }

    /// The method rows, in the config's order.
    pub fn method_rows(&self) -> Result<Vec<MethodRow>> {
        self.methods.iter().map(|m| MethodRow::parse(m)).collect()
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if self.worlds == 0 {
            bail!("`worlds` = 0: must be at least 1");
        }
        if self.methods.is_empty() {
            bail!("`methods` is empty: list at least one of governor-learned, governor-true, direct, cbf-qp");
        }
        let rows = self.method_rows().context("`methods`")?;
        for (i, r) in rows.iter().enumerate() {
            if rows[..i].contains(r) {
                bail!("`methods` lists {:?} twice", r.name());
            }
        }
        if self.families.is_empty() {
            bail!("no `[[family]]`: list at least one world family");
        }
        for (i, f) in self.families.iter().enumerate() {
            if f.worlds == Some(0) {
                bail!("`family[{i}].worlds` ({:?}) = 0: must be at least 1", f.name);
            }
        }
        let flights = self.total_worlds().saturating_mul(rows.len());
        if flights > MAX_FLIGHTS {
            bail!(
                "{} worlds ({} families) x {} methods = {flights} flights: at most {MAX_FLIGHTS}",
                self.total_worlds(),
                self.families.len(),
                rows.len()
            );
        }
        for (i, f) in self.families.iter().enumerate() {
            let at = |field: &str| format!("`family[{i}].{field}` ({:?})", f.name);
            if f.name.is_empty() || !f.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
            {
                bail!("{} = {:?}: must be a non-empty name of letters, digits, - and _", at("name"), f.name);
            }
            if self.families[..i].iter().any(|g| g.name == f.name) {
                bail!("{}: two families are named {:?}", at("name"), f.name);
            }
            if !(f.timeout_s.is_finite() && f.timeout_s > 0.0 && f.timeout_s <= 36_000.0) {
                bail!("{} = {}: must be in (0, 36000] s", at("timeout_s"), f.timeout_s);
            }
            let positive = |field: &str, v: f64, max: f64| -> Result<()> {
                if !(v.is_finite() && v > 0.0 && v <= max) {
                    bail!("{} = {v}: must be finite, > 0 and at most {max}", at(field));
                }
                Ok(())
            };
            match &f.kind {
                FamilyKind::Forest { size_m, density_per_m2, min_gap_m, height_m } => {
                    positive("size_m[0]", size_m[0], 2000.0)?;
                    positive("size_m[1]", size_m[1], 2000.0)?;
                    if size_m[0] < 10.0 || size_m[1] < 6.0 {
                        bail!(
                            "{} = {size_m:?}: must be at least [10, 6] m (start and goal zones)",
                            at("size_m")
                        );
                    }
                    positive("density_per_m2", *density_per_m2, 2.0)?;
                    positive("min_gap_m", *min_gap_m, 50.0)?;
                    positive("height_m", *height_m, 3.0)?;
                }
                FamilyKind::Cluttered { size_m, .. } => {
                    for (k, v) in size_m.iter().enumerate() {
                        positive(&format!("size_m[{k}]"), *v, 500.0)?;
                    }
                    if size_m[0] < 8.0 || size_m[1] < 4.0 || size_m[2] < 2.5 {
                        bail!("{} = {size_m:?}: must be at least [8, 4, 2.5] m", at("size_m"));
                    }
                }
                FamilyKind::File { start_m, goal_m, jitter_m, bounds, .. } => {
                    if !(jitter_m.is_finite() && (0.0..=100.0).contains(jitter_m)) {
                        bail!("{} = {jitter_m}: must be in [0, 100] m", at("jitter_m"));
                    }
                    for (field, p) in [("start_m", start_m), ("goal_m", goal_m)] {
                        if !p.iter().all(|c| c.is_finite()) || !bounds.contains(&Point3::from(*p)) {
                            bail!("{} = {p:?}: must be finite and inside `bounds`", at(field));
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// A path relative to the config file.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() { p.to_path_buf() } else { self.base_dir.join(p) }
    }
}

/// One world of a family: its scenario (world, start, goal, bounds, timeout set).
pub fn world_scenario(config: &EvalConfig, family: &Family, index: usize) -> Result<ScenarioConfig> {
    let base_path = config.resolve(&family.scenario);
    let mut s = ScenarioConfig::from_file(&base_path)
        .with_context(|| format!("{}: family {:?}: `scenario`", config.source.display(), family.name))?;
    let seed = config.seed.wrapping_add(index as u64);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_e7a1);
    s.name = format!("{}-{index:04}", family.name);
    s.run.timeout_s = family.timeout_s;
    match &family.kind {
        FamilyKind::Forest { size_m, density_per_m2, min_gap_m, height_m } => {
            let (lx, ly) = (size_m[0], size_m[1]);
            let y0 = rng.random_range(0.3 * ly..0.7 * ly);
            let y1 = rng.random_range(0.3 * ly..0.7 * ly);
            let start = Point3::new(2.5, y0, *height_m);
            let goal = Point3::new(lx - 2.5, y1, *height_m);
            let forest = ForestConfig {
                seed,
                origin_m: Vector2::zeros(),
                size_m: Vector2::new(lx, ly),
                density_per_m2: *density_per_m2,
                min_gap_m: *min_gap_m,
                clear_zones: vec![
                    ClearZone { center_m: start, radius_m: 2.0 },
                    ClearZone { center_m: goal, radius_m: 2.0 },
                ],
                ..ForestConfig::default()
            };
            // Below the crowns (bare trunks are at least 3.5 m high), not below the ground.
            let top = forest.trunk_height_m[0] - 0.2;
            s.world = WorldConfig::Forest(forest);
            s.map.bounds =
                Some(Aabb::new(Point3::new(-1.0, -1.0, 0.0), Point3::new(lx + 1.0, ly + 1.0, top)));
            s.start.position_m = start.coords.into();
            s.goal.position_m = goal.coords.into();
        }
        FamilyKind::Cluttered { size_m, cross_walls, boxes, pillars, overhangs } => {
            let (lx, ly, lz) = (size_m[0], size_m[1], size_m[2]);
            let y0 = rng.random_range(0.3 * ly..0.7 * ly);
            let y1 = rng.random_range(0.3 * ly..0.7 * ly);
            let start = Point3::new(1.5, y0, 1.5f64.min(0.5 * lz));
            let goal = Point3::new(lx - 1.5, y1, 1.5f64.min(0.5 * lz));
            let room = ClutteredConfig {
                seed,
                size_m: Vector3::new(lx, ly, lz),
                cross_walls: *cross_walls,
                high_only_walls: 0,
                boxes: *boxes,
                pillars: *pillars,
                overhangs: *overhangs,
                // Windows and doors scaled to the room's height.
                window_sill_m: [0.3 * lz, 0.45 * lz],
                window_height_m: [0.25 * lz, 0.35 * lz],
                door_height_m: [0.55 * lz, 0.7 * lz],
                overhang_height_m: [0.25 * lz, 0.75 * lz],
                clear_zones: vec![
                    ClearZone { center_m: start, radius_m: 1.2 },
                    ClearZone { center_m: goal, radius_m: 1.2 },
                ],
                ..ClutteredConfig::default()
            };
            s.world = WorldConfig::Cluttered(room);
            s.map.bounds = Some(Aabb::new(Point3::origin(), Point3::new(lx, ly, lz)));
            s.start.position_m = start.coords.into();
            s.goal.position_m = goal.coords.into();
        }
        FamilyKind::File { path, start_m, goal_m, jitter_m, bounds } => {
            let mut jitter = |p: &[f64; 3]| {
                let a = rng.random_range(0.0..std::f64::consts::TAU);
                let r = jitter_m * rng.random_range(0.0f64..1.0).sqrt();
                [p[0] + r * a.cos(), p[1] + r * a.sin(), p[2]]
            };
            s.start.position_m = jitter(start_m);
            s.goal.position_m = jitter(goal_m);
            s.world = WorldConfig::File {
                path: config.resolve(path).canonicalize().unwrap_or(config.resolve(path)),
            };
            s.map.bounds = Some(*bounds);
        }
    }
    config.robot.apply(&mut s)?;
    s.validate().with_context(|| format!("family {:?} world {index}: invalid scenario", family.name))?;
    Ok(s)
}

/// Builds a world of a family (to check it before the first flight): the world, and what its
/// generator built against what was asked.
pub fn check_world(
    scenario: &ScenarioConfig,
    family: &Family,
    index: usize,
) -> Result<Vec<hamnav_sim::Shortfall>> {
    let (robot, _, world) = crate::navigate::load_scenario_assets(scenario)
        .with_context(|| format!("family {:?} world {index}", family.name))?;
    let r = robot.collision_radius_m();
    for (what, p) in [("start", scenario.start_m()), ("goal", scenario.goal_m())] {
        let d = world.distance(&p);
        if d <= r {
            bail!(
                "family {:?} world {index}: the {what} [{:.2}, {:.2}, {:.2}] is {d:.3} m from an obstacle (robot radius {r:.3} m)",
                family.name,
                p.x,
                p.y,
                p.z
            );
        }
    }
    Ok(world.shortfalls().to_vec())
}
