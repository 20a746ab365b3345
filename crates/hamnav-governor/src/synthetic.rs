//! Synthetic worlds and LiDAR scans for tests, benchmarks and examples of this crate alone
//! (the simulator proper lives in hamnav-sim): a seeded forest of vertical cylinders (trunks)
//! and spheres (canopies) on the ground plane `z = 0`, analytic ray casts against it with a
//! spinning-LiDAR beam pattern, and the exact distance from a point to the forest.

use nalgebra::{Point3, Vector3};

/// A vertical solid cylinder standing on the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trunk {
    /// Axis position (x, y), metres.
    pub x_m: f64,
    /// Axis position y, metres.
    pub y_m: f64,
    /// Radius, metres.
    pub radius_m: f64,
    /// Height above the ground, metres.
    pub height_m: f64,
}

/// A solid sphere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Canopy {
    /// Centre, metres.
    pub center: Point3<f64>,
    /// Radius, metres.
    pub radius_m: f64,
}

/// A forest: ground plane `z = 0` (solid below), trunks and canopies.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SyntheticForest {
    /// The trunks.
    pub trunks: Vec<Trunk>,
    /// The canopies.
    pub canopies: Vec<Canopy>,
    /// Whether the ground plane `z = 0` is an obstacle.
    pub ground: bool,
}

/// SplitMix64: a tiny seeded generator, enough for synthetic scenes.
#[derive(Debug, Clone)]
struct SplitMix(u64);

impl SplitMix {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
}

impl SyntheticForest {
    /// A seeded forest on `[x0, x1] x [y0, y1]` with about `density_per_m2` trunks per square metre
    /// (radius 0.15-0.4 m, height 6-14 m, each with a canopy sphere on top), kept `clear_radius_m`
    /// away from every point of `keep_clear` (e.g. start and goal, at any height).
    pub fn random(
        seed: u64,
        x_range_m: (f64, f64),
        y_range_m: (f64, f64),
        density_per_m2: f64,
        keep_clear: &[Point3<f64>],
        clear_radius_m: f64,
    ) -> Self {
        let mut rng = SplitMix(seed);
        let area = (x_range_m.1 - x_range_m.0) * (y_range_m.1 - y_range_m.0);
        let n = (area * density_per_m2).round().max(0.0) as usize;
        let mut trunks = Vec::with_capacity(n);
        let mut canopies = Vec::with_capacity(n);
        let mut attempts = 0;
        while trunks.len() < n && attempts < 20 * n + 100 {
            attempts += 1;
            let x = rng.range(x_range_m.0, x_range_m.1);
            let y = rng.range(y_range_m.0, y_range_m.1);
            let r = rng.range(0.15, 0.4);
            let h = rng.range(6.0, 14.0);
            let canopy_r = rng.range(1.5, 3.0);
            let reach = r.max(canopy_r);
            if keep_clear.iter().any(|p| (p.x - x).hypot(p.y - y) < clear_radius_m + reach) {
                continue;
            }
            trunks.push(Trunk { x_m: x, y_m: y, radius_m: r, height_m: h });
            canopies.push(Canopy { center: Point3::new(x, y, h + 0.5 * canopy_r), radius_m: canopy_r });
        }
        Self { trunks, canopies, ground: true }
    }

    /// The first hit of the ray `origin + t dir` (`dir` unit) with `0 < t <= max_t`.
    pub fn ray_cast(&self, origin: &Point3<f64>, dir: &Vector3<f64>, max_t: f64) -> Option<f64> {
        let mut best = max_t;
        let mut hit = false;
        let mut take = |t: f64| {
            if t > 0.0 && t <= best {
                best = t;
                hit = true;
            }
        };
        if self.ground && dir.z < 0.0 && origin.z >= 0.0 {
            take(-origin.z / dir.z);
        }
        for tr in &self.trunks {
            if let Some(t) = ray_cylinder(origin, dir, tr) {
                take(t);
            }
        }
        for c in &self.canopies {
            if let Some(t) = ray_sphere(origin, dir, &c.center, c.radius_m) {
                take(t);
            }
        }
        hit.then_some(best)
    }

    /// The exact distance from `p` to the forest (0 inside an obstacle).
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        let mut d = f64::INFINITY;
        if self.ground {
            d = d.min(p.z.max(0.0));
        }
        for tr in &self.trunks {
            let radial = ((p.x - tr.x_m).hypot(p.y - tr.y_m) - tr.radius_m).max(0.0);
            let vertical = if p.z > tr.height_m {
                p.z - tr.height_m
            } else if p.z < 0.0 {
                -p.z
            } else {
                0.0
            };
            d = d.min(radial.hypot(vertical));
        }
        for c in &self.canopies {
            d = d.min(((p - c.center).norm() - c.radius_m).max(0.0));
        }
        d
    }

    /// Keeps only the obstacles that can matter within `radius_m` of `center` (for faster scans).
    pub fn near(&self, center: &Point3<f64>, radius_m: f64) -> SyntheticForest {
        SyntheticForest {
            trunks: self
                .trunks
                .iter()
                .filter(|t| (t.x_m - center.x).hypot(t.y_m - center.y) <= radius_m + t.radius_m)
                .copied()
                .collect(),
            canopies: self
                .canopies
                .iter()
                .filter(|c| (c.center - center).norm() <= radius_m + c.radius_m)
                .copied()
                .collect(),
            ground: self.ground,
        }
    }
}

fn ray_sphere(o: &Point3<f64>, d: &Vector3<f64>, c: &Point3<f64>, r: f64) -> Option<f64> {
    let f = o - c;
    let b = f.dot(d);
    let cc = f.norm_squared() - r * r;
    let disc = b * b - cc;
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    let t0 = -b - sq;
    let t1 = -b + sq;
    if t0 > 0.0 {
        Some(t0)
    } else if t1 > 0.0 && cc > 0.0 {
        Some(t1)
    } else {
        None
    }
}

fn ray_cylinder(o: &Point3<f64>, d: &Vector3<f64>, tr: &Trunk) -> Option<f64> {
    let mut best: Option<f64> = None;
    let mut take = |t: f64| {
        if t > 0.0 && best.is_none_or(|b| t < b) {
            best = Some(t);
        }
    };
    let fx = o.x - tr.x_m;
    let fy = o.y - tr.y_m;
    let a = d.x * d.x + d.y * d.y;
    if a > 0.0 {
        let b = fx * d.x + fy * d.y;
        let c = fx * fx + fy * fy - tr.radius_m * tr.radius_m;
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let t = (-b - disc.sqrt()) / a;
            let z = o.z + t * d.z;
            if (0.0..=tr.height_m).contains(&z) {
                take(t);
            }
        }
    }
    // Top cap.
    if d.z != 0.0 {
        let t = (tr.height_m - o.z) / d.z;
        let x = o.x + t * d.x - tr.x_m;
        let y = o.y + t * d.y - tr.y_m;
        if x * x + y * y <= tr.radius_m * tr.radius_m {
            take(t);
        }
    }
    best
}

/// A spinning LiDAR's beam pattern.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarPattern {
    /// Number of beams (elevations), evenly spread over the vertical field of view.
    pub beams: usize,
    /// Number of azimuths over 360 degrees.
    pub azimuths: usize,
    /// Lowest elevation, radians.
    pub min_elevation_rad: f64,
    /// Highest elevation, radians.
    pub max_elevation_rad: f64,
    /// Maximum range, metres.
    pub range_m: f64,
}

impl LidarPattern {
    /// 16 beams x 360 azimuths over +-15 degrees, 30 m (the navigation loop's default sensor).
    pub fn vlp16() -> Self {
        Self {
            beams: 16,
            azimuths: 360,
            min_elevation_rad: -15f64.to_radians(),
            max_elevation_rad: 15f64.to_radians(),
            range_m: 30.0,
        }
    }

    /// 32 beams x 1024 azimuths over -22.5..+22.5 degrees, 30 m (an OS1-32-like sensor).
    pub fn os1_32() -> Self {
        Self {
            beams: 32,
            azimuths: 1024,
            min_elevation_rad: -22.5f64.to_radians(),
            max_elevation_rad: 22.5f64.to_radians(),
            range_m: 30.0,
        }
    }

    /// The unit beam directions (body = world axes), beam-major.
    pub fn directions(&self) -> Vec<Vector3<f64>> {
        let mut out = Vec::with_capacity(self.beams * self.azimuths);
        for b in 0..self.beams {
            let el = if self.beams > 1 {
                self.min_elevation_rad
                    + (self.max_elevation_rad - self.min_elevation_rad) * b as f64 / (self.beams - 1) as f64
            } else {
                0.5 * (self.min_elevation_rad + self.max_elevation_rad)
            };
            for a in 0..self.azimuths {
                let az = std::f64::consts::TAU * a as f64 / self.azimuths as f64;
                out.push(Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()));
            }
        }
        out
    }

    /// A scan of `world` from `origin`: the returns, and the max-range endpoints of the rays
    /// with no return.
    pub fn scan(
        &self,
        world: &SyntheticForest,
        origin: &Point3<f64>,
    ) -> (Vec<Point3<f64>>, Vec<Point3<f64>>) {
        let local = world.near(origin, self.range_m);
        let mut hits = Vec::new();
        let mut misses = Vec::new();
        for d in self.directions() {
            match local.ray_cast(origin, &d, self.range_m) {
                Some(t) => hits.push(origin + d * t),
                None => misses.push(origin + d * self.range_m),
            }
        }
        (hits, misses)
    }
}
