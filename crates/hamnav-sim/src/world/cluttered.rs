//! A seeded procedural cluttered indoor world: the paper's Fig. 3 scenario.
//!
//! A closed room (floor, walls, optional ceiling) is split along x by cross walls. Each cross
//! wall has doors (from the floor) or windows (high up); on some walls every opening is a
//! window, so that a path from one end to the other must climb and descend. The rooms hold
//! boxes on the floor, floor-to-ceiling pillars and floating overhangs (slabs at several
//! heights). Nothing is placed in front of an opening or in a clear zone, so the default
//! start and goal are connected.

use nalgebra::{Point3, Vector3};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::common::{Bounds, ClearZone, Shortfall, WorldError, check_positive, check_range, invalid};
use super::primitive::Primitive;

/// The cluttered world's parameters (the defaults are `configs/worlds/cluttered.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClutteredConfig {
    /// Seed of the generator: the same seed and parameters give the same world.
    pub seed: u64,
    /// Inside size of the room along x, y, z (from the floor at z = 0 and the corner at the
    /// origin), metres.
    pub size_m: Vector3<f64>,
    /// Thickness of walls and ceiling, metres.
    pub wall_thickness_m: f64,
    /// Whether the room has a ceiling (the LiDAR sees it).
    pub ceiling: bool,
    /// Number of walls across the room (perpendicular to x), evenly spaced.
    pub cross_walls: usize,
    /// Openings in each cross wall.
    pub openings_per_wall: usize,
    /// Number of cross walls whose openings are all windows.
    pub high_only_walls: usize,
    /// Probability that an opening of another wall is a window rather than a door.
    pub window_probability: f64,
    /// Door width range, metres.
    pub door_width_m: [f64; 2],
    /// Door height range, metres.
    pub door_height_m: [f64; 2],
    /// Window width range, metres.
    pub window_width_m: [f64; 2],
    /// Window height range, metres.
    pub window_height_m: [f64; 2],
    /// Window sill height range (above the floor), metres.
    pub window_sill_m: [f64; 2],
    /// Number of boxes on the floor.
    pub boxes: usize,
    /// Box footprint edge range, metres.
    pub box_size_m: [f64; 2],
    /// Box height range, metres.
    pub box_height_m: [f64; 2],
    /// Number of floor-to-ceiling pillars.
    pub pillars: usize,
    /// Pillar radius range, metres.
    pub pillar_radius_m: [f64; 2],
    /// Number of floating horizontal slabs.
    pub overhangs: usize,
    /// Overhang footprint edge range, metres.
    pub overhang_size_m: [f64; 2],
    /// Overhang thickness range, metres.
    pub overhang_thickness_m: [f64; 2],
    /// Range of the height of an overhang's underside, metres.
    pub overhang_height_m: [f64; 2],
    /// Distance in x from a cross wall within which nothing is placed in front of an opening.
    pub opening_clearance_m: f64,
    /// Balls kept free of obstacles (start and goal regions).
    pub clear_zones: Vec<ClearZone>,
}

impl Default for ClutteredConfig {
    fn default() -> Self {
        ClutteredConfig {
            seed: 1,
            size_m: Vector3::new(30.0, 20.0, 5.0),
            wall_thickness_m: 0.2,
            ceiling: true,
            cross_walls: 3,
            openings_per_wall: 2,
            high_only_walls: 1,
            window_probability: 0.3,
            door_width_m: [1.5, 2.2],
            door_height_m: [2.2, 2.8],
            window_width_m: [1.8, 2.6],
            window_height_m: [1.6, 2.0],
            window_sill_m: [2.0, 2.8],
            boxes: 24,
            box_size_m: [0.5, 2.0],
            box_height_m: [0.5, 2.5],
            pillars: 10,
            pillar_radius_m: [0.15, 0.4],
            overhangs: 8,
            overhang_size_m: [1.5, 4.0],
            overhang_thickness_m: [0.15, 0.4],
            overhang_height_m: [1.0, 3.0],
            opening_clearance_m: 1.5,
            clear_zones: vec![
                ClearZone { center_m: Point3::new(2.0, 10.0, 1.5), radius_m: 1.5 },
                ClearZone { center_m: Point3::new(28.0, 10.0, 1.5), radius_m: 1.5 },
            ],
        }
    }
}

impl ClutteredConfig {
    fn check(&self) -> Result<(), WorldError> {
        if !(self.size_m.iter().all(|v| v.is_finite()) && self.size_m.min() >= 1.0) {
            return Err(invalid(
                "cluttered.size_m",
                format!("{:?}", self.size_m.as_slice()),
                "must be finite and >= 1",
            ));
        }
        check_positive("cluttered.wall_thickness_m", self.wall_thickness_m)?;
        for (field, range) in [
            ("cluttered.door_width_m", self.door_width_m),
            ("cluttered.door_height_m", self.door_height_m),
            ("cluttered.window_width_m", self.window_width_m),
            ("cluttered.window_height_m", self.window_height_m),
            ("cluttered.box_size_m", self.box_size_m),
            ("cluttered.box_height_m", self.box_height_m),
            ("cluttered.pillar_radius_m", self.pillar_radius_m),
            ("cluttered.overhang_size_m", self.overhang_size_m),
            ("cluttered.overhang_thickness_m", self.overhang_thickness_m),
        ] {
            check_range(field, range, 1e-3)?;
        }
        check_range("cluttered.window_sill_m", self.window_sill_m, 0.0)?;
        check_range("cluttered.overhang_height_m", self.overhang_height_m, 0.0)?;
        let height = self.size_m.z;
        if self.door_height_m[1] >= height {
            return Err(invalid(
                "cluttered.door_height_m",
                self.door_height_m[1],
                "must be below the room's height",
            ));
        }
        if self.window_sill_m[1] + self.window_height_m[1] >= height {
            return Err(invalid(
                "cluttered.window_sill_m",
                format!("{:?} (+ window_height_m {:?})", self.window_sill_m, self.window_height_m),
                "windows must end below the room's height",
            ));
        }
        let widest = self.door_width_m[1].max(self.window_width_m[1]);
        if widest + 1.0 > self.size_m.y {
            return Err(invalid(
                "cluttered.size_m",
                self.size_m.y,
                "the room is too narrow for its openings",
            ));
        }
        for (field, count, limit) in [
            ("cluttered.cross_walls", self.cross_walls, MAX_CROSS_WALLS),
            ("cluttered.openings_per_wall", self.openings_per_wall, MAX_OPENINGS_PER_WALL),
            ("cluttered.boxes", self.boxes, MAX_CLUTTER),
            ("cluttered.pillars", self.pillars, MAX_CLUTTER),
            ("cluttered.overhangs", self.overhangs, MAX_CLUTTER),
        ] {
            if count > limit {
                return Err(invalid(field, count, format!("must be at most {limit}")));
            }
        }
        if self.cross_walls > 0 && self.openings_per_wall == 0 {
            return Err(invalid("cluttered.openings_per_wall", 0, "cross walls need at least one opening"));
        }
        if self.high_only_walls > self.cross_walls {
            return Err(invalid("cluttered.high_only_walls", self.high_only_walls, "exceeds cross_walls"));
        }
        if !(0.0..=1.0).contains(&self.window_probability) {
            return Err(invalid(
                "cluttered.window_probability",
                self.window_probability,
                "must be in [0, 1]",
            ));
        }
        if !(self.opening_clearance_m.is_finite() && self.opening_clearance_m >= 0.0) {
            return Err(invalid("cluttered.opening_clearance_m", self.opening_clearance_m, "must be >= 0"));
        }
        for (i, z) in self.clear_zones.iter().enumerate() {
            check_positive(&format!("cluttered.clear_zones[{i}].radius_m"), z.radius_m)?;
        }
        Ok(())
    }
}

/// The most cross walls, openings per wall, and boxes, pillars and overhangs (each): every
/// piece of clutter is placed by rejection against every opening, so the generator's work
/// grows with their product.
const MAX_CROSS_WALLS: usize = 100;
const MAX_OPENINGS_PER_WALL: usize = 10;
const MAX_CLUTTER: usize = 1000;

fn uniform(rng: &mut ChaCha8Rng, [lo, hi]: [f64; 2]) -> f64 {
    if hi > lo { rng.random_range(lo..hi) } else { lo }
}

fn axis_box(lo: Vector3<f64>, hi: Vector3<f64>) -> Primitive {
    Primitive::Box { position_m: Point3::from((lo + hi) * 0.5), rpy_rad: Vector3::zeros(), size_m: hi - lo }
}

/// An axis-aligned box region `(lo, hi)`.
type Region = (Vector3<f64>, Vector3<f64>);

fn overlaps(a: &Region, b: &Region) -> bool {
    (0..3).all(|i| a.0[i] < b.1[i] && b.0[i] < a.1[i])
}

/// Generates the world's primitives and bounds.
pub(crate) fn generate(c: &ClutteredConfig) -> Result<(Vec<Primitive>, Bounds, Vec<Shortfall>), WorldError> {
    c.check()?;
    let mut rng = ChaCha8Rng::seed_from_u64(c.seed);
    let (lx, ly, h) = (c.size_m.x, c.size_m.y, c.size_m.z);
    let t = c.wall_thickness_m;
    // The shell: four walls and a ceiling (the floor is the ground plane).
    let mut out = vec![
        axis_box(Vector3::new(-t, -t, 0.0), Vector3::new(0.0, ly + t, h)),
        axis_box(Vector3::new(lx, -t, 0.0), Vector3::new(lx + t, ly + t, h)),
        axis_box(Vector3::new(0.0, -t, 0.0), Vector3::new(lx, 0.0, h)),
        axis_box(Vector3::new(0.0, ly, 0.0), Vector3::new(lx, ly + t, h)),
    ];
    if c.ceiling {
        out.push(axis_box(Vector3::new(-t, -t, h), Vector3::new(lx + t, ly + t, h + t)));
    }

    // Cross walls with their openings; what lies in front of an opening is kept free.
    let mut keep_out: Vec<Region> = Vec::new();
    let mut high_only: Vec<bool> = (0..c.cross_walls).map(|i| i < c.high_only_walls).collect();
    high_only.shuffle(&mut rng);
    for (w, &high) in high_only.iter().enumerate() {
        let x = lx * (w + 1) as f64 / (c.cross_walls + 1) as f64;
        let (x0, x1) = (x - t * 0.5, x + t * 0.5);
        keep_out.push((Vector3::new(x0 - 0.3, -1.0, -1.0), Vector3::new(x1 + 0.3, ly + 1.0, h + 1.0)));
        let mut openings: Vec<[f64; 4]> = Vec::new(); // [y0, y1, z0, z1]
        for _ in 0..c.openings_per_wall {
            let window = high || rng.random::<f64>() < c.window_probability;
            let (width, z0, z1) = if window {
                let sill = uniform(&mut rng, c.window_sill_m);
                (uniform(&mut rng, c.window_width_m), sill, sill + uniform(&mut rng, c.window_height_m))
            } else {
                (uniform(&mut rng, c.door_width_m), 0.0, uniform(&mut rng, c.door_height_m))
            };
            let margin = 0.5;
            for _ in 0..100 {
                let y0 = margin + rng.random::<f64>() * (ly - 2.0 * margin - width).max(0.0);
                let y1 = y0 + width;
                if openings.iter().all(|o| y1 + margin <= o[0] || y0 >= o[1] + margin) {
                    openings.push([y0, y1, z0, z1]);
                    break;
                }
            }
        }
        openings.sort_by(|a, b| a[0].total_cmp(&b[0]));
        let mut y = 0.0;
        for &[y0, y1, z0, z1] in &openings {
            if y0 > y {
                out.push(axis_box(Vector3::new(x0, y, 0.0), Vector3::new(x1, y0, h)));
            }
            if z0 > 0.0 {
                out.push(axis_box(Vector3::new(x0, y0, 0.0), Vector3::new(x1, y1, z0)));
            }
            out.push(axis_box(Vector3::new(x0, y0, z1), Vector3::new(x1, y1, h)));
            let clear = c.opening_clearance_m;
            keep_out.push((
                Vector3::new(x0 - clear, y0 - 0.3, -1.0),
                Vector3::new(x1 + clear, y1 + 0.3, h + 1.0),
            ));
            y = y1;
        }
        if y < ly {
            out.push(axis_box(Vector3::new(x0, y, 0.0), Vector3::new(x1, ly, h)));
        }
    }

    // Clutter, placed by rejection: inside the room, off the walls and openings, out of the
    // clear zones.
    let room: Region = (Vector3::new(0.2, 0.2, -0.01), Vector3::new(lx - 0.2, ly - 0.2, h + 0.01));
    let mut place = |rng: &mut ChaCha8Rng, make: &dyn Fn(&mut ChaCha8Rng, f64, f64) -> Primitive| {
        for _ in 0..100 {
            let (px, py) = (rng.random::<f64>() * lx, rng.random::<f64>() * ly);
            let p = make(rng, px, py);
            let (lo, hi) = p.aabb();
            let region = (lo.coords, hi.coords);
            let inside = (0..3).all(|i| lo[i] >= room.0[i] && hi[i] <= room.1[i]);
            if !inside || keep_out.iter().any(|k| overlaps(k, &region)) {
                continue;
            }
            if c.clear_zones.iter().any(|z| p.signed_distance(&z.center_m) < z.radius_m) {
                continue;
            }
            out.push(p);
            return true;
        }
        false
    };
    let mut placed = [0usize; 3];
    for _ in 0..c.boxes {
        placed[0] += usize::from(place(&mut rng, &|rng, x, y| {
            let size = Vector3::new(
                uniform(rng, c.box_size_m),
                uniform(rng, c.box_size_m),
                uniform(rng, c.box_height_m),
            );
            let yaw = rng.random::<f64>() * std::f64::consts::PI;
            Primitive::Box {
                position_m: Point3::new(x, y, size.z * 0.5),
                rpy_rad: Vector3::new(0.0, 0.0, yaw),
                size_m: size,
            }
        }));
    }
    for _ in 0..c.pillars {
        placed[1] += usize::from(place(&mut rng, &|rng, x, y| Primitive::Cylinder {
            position_m: Point3::new(x, y, h * 0.5),
            rpy_rad: Vector3::zeros(),
            radius_m: uniform(rng, c.pillar_radius_m),
            length_m: h,
        }));
    }
    for _ in 0..c.overhangs {
        placed[2] += usize::from(place(&mut rng, &|rng, x, y| {
            let thickness = uniform(rng, c.overhang_thickness_m);
            let bottom = uniform(rng, c.overhang_height_m);
            let size =
                Vector3::new(uniform(rng, c.overhang_size_m), uniform(rng, c.overhang_size_m), thickness);
            let yaw = rng.random::<f64>() * std::f64::consts::PI;
            Primitive::Box {
                position_m: Point3::new(x, y, bottom + thickness * 0.5),
                rpy_rad: Vector3::new(0.0, 0.0, yaw),
                size_m: size,
            }
        }));
    }
    let top = if c.ceiling { h + t } else { h };
    let bounds = Bounds { min_m: Point3::new(-t, -t, 0.0), max_m: Point3::new(lx + t, ly + t, top) };
    let shortfalls = [("boxes", c.boxes), ("pillars", c.pillars), ("overhangs", c.overhangs)]
        .into_iter()
        .zip(placed)
        .filter(|((_, asked), built)| built < asked)
        .map(|((what, asked), built)| Shortfall { what: what.into(), asked, built })
        .collect();
    Ok((out, bounds, shortfalls))
}
