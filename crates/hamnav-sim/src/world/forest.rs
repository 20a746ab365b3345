//! A seeded procedural forest over a ground plane: the paper's Fig. 4 scenario.
//!
//! Trees are dart-thrown (uniform positions, rejected when a trunk comes closer than
//! `min_gap_m` to another one) until the target density is reached. A tree is a possibly
//! leaning trunk (a cylinder) carrying either a round crown (a sphere) or a conifer crown (a
//! cone). Crowns start at the top of the bare trunk, so below the lowest trunk height the
//! forest is a field of trunks at least `min_gap_m` apart: a flight band that always has a
//! way through. Clear zones keep the start and goal free.

use std::collections::HashMap;

use nalgebra::{Point3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::common::{Bounds, ClearZone, Shortfall, WorldError, check_positive, check_range, invalid};
use super::primitive::Primitive;

/// The procedural forest's parameters (the defaults are `configs/worlds/forest.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ForestConfig {
    /// Seed of the generator: the same seed and parameters give the same forest.
    pub seed: u64,
    /// The lowest x, y corner of the forest, metres.
    pub origin_m: Vector2<f64>,
    /// The forest's extent along x and y, metres.
    pub size_m: Vector2<f64>,
    /// Height of the ground plane, metres.
    pub ground_z_m: f64,
    /// Target number of trees per square metre (fewer when the gap rule runs out of room).
    pub density_per_m2: f64,
    /// Minimum clearance between the surfaces of two trunks, metres.
    pub min_gap_m: f64,
    /// Trunk radius range, metres.
    pub trunk_radius_m: [f64; 2],
    /// Range of the bare trunk's height, from the ground to the crown's bottom, metres.
    pub trunk_height_m: [f64; 2],
    /// Largest angle of a trunk from the vertical, radians.
    pub max_lean_rad: f64,
    /// Fraction of trees with a conifer (cone) crown; the others have a round (sphere) crown.
    pub conifer_fraction: f64,
    /// Crown radius range (sphere radius or cone base radius), metres.
    pub crown_radius_m: [f64; 2],
    /// Conifer crown height range, metres.
    pub conifer_height_m: [f64; 2],
    /// Columns kept free of trees (start and goal regions).
    pub clear_zones: Vec<ClearZone>,
}

impl Default for ForestConfig {
    fn default() -> Self {
        ForestConfig {
            seed: 1,
            origin_m: Vector2::zeros(),
            size_m: Vector2::new(80.0, 40.0),
            ground_z_m: 0.0,
            density_per_m2: 0.16,
            min_gap_m: 1.5,
            trunk_radius_m: [0.12, 0.35],
            trunk_height_m: [3.5, 6.0],
            max_lean_rad: 0.06,
            conifer_fraction: 0.4,
            crown_radius_m: [1.0, 2.2],
            conifer_height_m: [3.0, 6.0],
            clear_zones: vec![
                ClearZone { center_m: Point3::new(4.0, 20.0, 1.5), radius_m: 3.0 },
                ClearZone { center_m: Point3::new(76.0, 20.0, 1.5), radius_m: 3.0 },
            ],
        }
    }
}

impl ForestConfig {
    fn check(&self) -> Result<(), WorldError> {
        let finite2 = |v: &Vector2<f64>| v.iter().all(|c| c.is_finite());
        if !finite2(&self.origin_m) {
            return Err(invalid(
                "forest.origin_m",
                format!("{:?}", self.origin_m.as_slice()),
                "must be finite",
            ));
        }
        if !(finite2(&self.size_m) && self.size_m.min() > 0.0) {
            return Err(invalid(
                "forest.size_m",
                format!("{:?}", self.size_m.as_slice()),
                "must be finite and > 0",
            ));
        }
        if !self.ground_z_m.is_finite() {
            return Err(invalid("forest.ground_z_m", self.ground_z_m, "must be finite"));
        }
        if !(self.density_per_m2.is_finite() && self.density_per_m2 >= 0.0 && self.density_per_m2 <= 10.0) {
            return Err(invalid("forest.density_per_m2", self.density_per_m2, "must be in [0, 10]"));
        }
        if !(self.min_gap_m.is_finite() && self.min_gap_m >= 0.0) {
            return Err(invalid("forest.min_gap_m", self.min_gap_m, "must be finite and >= 0"));
        }
        check_range("forest.trunk_radius_m", self.trunk_radius_m, 1e-3)?;
        check_range("forest.trunk_height_m", self.trunk_height_m, 1e-3)?;
        check_range("forest.crown_radius_m", self.crown_radius_m, 1e-3)?;
        check_range("forest.conifer_height_m", self.conifer_height_m, 1e-3)?;
        if !(self.max_lean_rad.is_finite() && (0.0..=0.5).contains(&self.max_lean_rad)) {
            return Err(invalid("forest.max_lean_rad", self.max_lean_rad, "must be in [0, 0.5]"));
        }
        if !(0.0..=1.0).contains(&self.conifer_fraction) {
            return Err(invalid("forest.conifer_fraction", self.conifer_fraction, "must be in [0, 1]"));
        }
        for (i, z) in self.clear_zones.iter().enumerate() {
            check_positive(&format!("forest.clear_zones[{i}].radius_m"), z.radius_m)?;
        }
        let trees = self.target_trees();
        if trees.is_nan() || trees > MAX_TREES as f64 {
            return Err(invalid(
                "forest.density_per_m2 x size_m",
                format!("{} x {:?} = {trees} trees", self.density_per_m2, self.size_m.as_slice()),
                format!("a forest may hold at most {MAX_TREES} trees"),
            ));
        }
        Ok(())
    }

    /// The number of trees the density asks for over the area.
    fn target_trees(&self) -> f64 {
        (self.density_per_m2 * self.size_m.x * self.size_m.y).round()
    }
}

/// The most trees a forest may hold (the generator's work grows with their number).
const MAX_TREES: usize = 100_000;

fn uniform(rng: &mut ChaCha8Rng, [lo, hi]: [f64; 2]) -> f64 {
    if hi > lo { rng.random_range(lo..hi) } else { lo }
}

/// A placed trunk: its axis from `base` along `axis` for `height` (to the crown), radius.
struct Trunk {
    base: Vector3<f64>,
    axis: Vector3<f64>,
    height: f64,
    radius: f64,
}

impl Trunk {
    /// The horizontal position of the axis at height `h` above the base.
    fn at(&self, h: f64) -> Vector2<f64> {
        let p = self.base + self.axis * (h / self.axis.z);
        Vector2::new(p.x, p.y)
    }

    /// Whether the two trunks keep `gap` between their surfaces below the lower crown.
    fn clear_of(&self, other: &Trunk, gap: f64) -> bool {
        let top = self.height.min(other.height) * self.axis.z.min(other.axis.z);
        (0..=4).all(|k| {
            let h = top * k as f64 / 4.0;
            (self.at(h) - other.at(h)).norm() >= self.radius + other.radius + gap
        })
    }
}

/// Generates the forest's primitives and bounds.
pub(crate) fn generate(c: &ForestConfig) -> Result<(Vec<Primitive>, Bounds, Vec<Shortfall>), WorldError> {
    c.check()?;
    let mut rng = ChaCha8Rng::seed_from_u64(c.seed);
    // At most MAX_TREES (checked).
    let target = c.target_trees() as usize;
    let max_attempts = 50 * target + 100;
    // Lean moves a trunk's axis by at most trunk_height * tan(lean) near the crown.
    let drift = c.trunk_height_m[1] * c.max_lean_rad.tan();
    let cell = (2.0 * c.trunk_radius_m[1] + c.min_gap_m + 2.0 * drift).max(0.5);
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    let mut trunks: Vec<Trunk> = Vec::new();
    let mut primitives = Vec::new();
    let key = |p: Vector2<f64>| ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64);
    let mut attempts = 0;
    while trunks.len() < target && attempts < max_attempts {
        attempts += 1;
        // Draw every number of the tree before any rejection so that the stream stays aligned.
        let x = c.origin_m.x + rng.random::<f64>() * c.size_m.x;
        let y = c.origin_m.y + rng.random::<f64>() * c.size_m.y;
        let radius = uniform(&mut rng, c.trunk_radius_m);
        let height = uniform(&mut rng, c.trunk_height_m);
        let lean = rng.random::<f64>().sqrt() * c.max_lean_rad;
        let azimuth = rng.random::<f64>() * std::f64::consts::TAU;
        let conifer = rng.random::<f64>() < c.conifer_fraction;
        let crown_radius = uniform(&mut rng, c.crown_radius_m);
        let crown_height = uniform(&mut rng, c.conifer_height_m);

        let axis = Vector3::new(lean.sin() * azimuth.cos(), lean.sin() * azimuth.sin(), lean.cos());
        // The trunk starts a little below the ground so that no ray slips under it.
        let sink = 0.1;
        let base = Vector3::new(x, y, c.ground_z_m - sink);
        let trunk = Trunk { base, axis, height: height + sink, radius };
        let k = key(Vector2::new(x, y));
        let crowded = (-1..=1).any(|i| {
            (-1..=1).any(|j| {
                // Saturating: far from the origin (|x| / cell beyond i64) the keys saturate.
                grid.get(&(k.0.saturating_add(i), k.1.saturating_add(j)))
                    .is_some_and(|ids| ids.iter().any(|&id| !trunk.clear_of(&trunks[id], c.min_gap_m)))
            })
        });
        if crowded {
            continue;
        }
        let rpy = Vector3::new(0.0, lean, azimuth);
        let crown_base = base + axis * (height + sink);
        let (trunk_length, crown) = if conifer {
            let cone = Primitive::Cone {
                position_m: Point3::from(crown_base + axis * (crown_height * 0.5)),
                rpy_rad: rpy,
                radius_m: crown_radius,
                length_m: crown_height,
            };
            (height + sink + 0.3 * crown_height, cone)
        } else {
            let ball = Primitive::Sphere {
                position_m: Point3::from(crown_base + axis * crown_radius),
                radius_m: crown_radius,
            };
            (height + sink + crown_radius, ball)
        };
        let stem = Primitive::Cylinder {
            position_m: Point3::from(base + axis * (trunk_length * 0.5)),
            rpy_rad: rpy,
            radius_m: radius,
            length_m: trunk_length,
        };
        let in_zone = c.clear_zones.iter().any(|z| {
            [&stem, &crown].iter().any(|p| {
                let (lo, hi) = p.aabb();
                let dx = (z.center_m.x - z.center_m.x.clamp(lo.x, hi.x)).abs();
                let dy = (z.center_m.y - z.center_m.y.clamp(lo.y, hi.y)).abs();
                dx.hypot(dy) < z.radius_m
            })
        });
        if in_zone {
            continue;
        }
        grid.entry(k).or_default().push(trunks.len());
        trunks.push(trunk);
        primitives.push(stem);
        primitives.push(crown);
    }
    let mut lo = Vector3::new(c.origin_m.x, c.origin_m.y, c.ground_z_m);
    let mut hi = Vector3::new(c.origin_m.x + c.size_m.x, c.origin_m.y + c.size_m.y, c.ground_z_m + 1.0);
    for p in &primitives {
        let (a, b) = p.aabb();
        lo = lo.inf(&a.coords);
        hi = hi.sup(&b.coords);
    }
    lo.z = c.ground_z_m;
    // Room to fly over the tallest crown.
    hi.z += 1.0;
    let shortfalls = if trunks.len() < target {
        vec![Shortfall { what: "trees".into(), asked: target, built: trunks.len() }]
    } else {
        Vec::new()
    };
    Ok((primitives, Bounds { min_m: lo.into(), max_m: hi.into() }, shortfalls))
}
