//! A spinning multi-beam LiDAR: the point clouds `P(t) = {y_i(t)}` of the paper's section 5.
//!
//! The default is a VLP-16: 16 beams evenly spread over +-15 degrees of elevation, 360 azimuths
//! (1 degree), 10 Hz, range `beta = 30 m` (the paper's sensing range in eq. (dyO)). In worlds of
//! analytic obstacles the whole ray grid is cast at once, obstacle by obstacle, nearest first,
//! each against the rays of its angular footprint (exactly the ranges of a cast of every ray
//! against every obstacle); with meshes, rays go in packets through the world's BVH. A scan
//! is taken at one instant (no motion distortion). Ranges
//! can carry seeded Gaussian noise and returns can drop out. The scan's points are all that
//! the navigator learns of the world; rays with no return tell it where space is free up to
//! the range, and the angular resolution bounds how far an obstacle can hide between rays.

use hamnav_lie::Pose;
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::world::{GridScratch, RayGrid, World, rotation_from_rpy};

/// The sensor's pose on the robot: `body_from_sensor`. The sensor's x axis is azimuth 0,
/// its z axis the spin axis (elevation 90 degrees).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorMount {
    /// The sensor's origin in the body frame, metres.
    pub translation_m: Vector3<f64>,
    /// Roll, pitch, yaw of the sensor axes in the body frame, radians.
    pub rpy_rad: Vector3<f64>,
}

impl Default for SensorMount {
    fn default() -> Self {
        SensorMount { translation_m: Vector3::zeros(), rpy_rad: Vector3::zeros() }
    }
}

impl SensorMount {
    /// The mount as a transform.
    pub fn body_from_sensor(&self) -> Pose {
        Pose::new(rotation_from_rpy(&self.rpy_rad), self.translation_m)
    }
}

/// LiDAR parameters. The defaults are a Velodyne VLP-16 with the paper's 30 m range.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarConfig {
    /// Number of beams (rows), evenly spaced in elevation from `elevation_min_rad` to
    /// `elevation_max_rad` inclusive.
    pub beams: usize,
    /// Number of azimuths (columns) per scan: the horizontal resolution is
    /// `horizontal_fov_rad / azimuths` on a full turn.
    pub azimuths: usize,
    /// Horizontal field of view, radians: a full turn (`2 pi`) by default; a smaller value is
    /// centred on the sensor's x axis with its end azimuths included.
    pub horizontal_fov_rad: f64,
    /// Lowest beam elevation, radians.
    pub elevation_min_rad: f64,
    /// Highest beam elevation, radians.
    pub elevation_max_rad: f64,
    /// Scans per second.
    pub rate_hz: f64,
    /// Maximum range `beta`, metres: farther surfaces give no return.
    pub range_m: f64,
    /// Standard deviation of the Gaussian noise added to each measured range, metres.
    pub range_noise_std_m: f64,
    /// Probability that a return is lost (reported in neither list: a dropout says nothing).
    pub dropout_probability: f64,
    /// Seed of the noise and dropouts.
    pub seed: u64,
    /// Where the sensor sits on the robot.
    pub mount: SensorMount,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig {
            beams: 16,
            azimuths: 360,
            horizontal_fov_rad: std::f64::consts::TAU,
            elevation_min_rad: -15f64.to_radians(),
            elevation_max_rad: 15f64.to_radians(),
            rate_hz: 10.0,
            range_m: 30.0,
            range_noise_std_m: 0.0,
            dropout_probability: 0.0,
            seed: 0,
            mount: SensorMount::default(),
        }
    }
}

/// Why a LiDAR configuration is rejected: the field, its value and the rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid lidar config: `{field}` = {value}: {reason}")]
pub struct LidarError {
    /// The field.
    pub field: &'static str,
    /// Its value.
    pub value: String,
    /// What it must be.
    pub reason: &'static str,
}

fn lidar_error(field: &'static str, value: impl ToString, reason: &'static str) -> LidarError {
    LidarError { field, value: value.to_string(), reason }
}

impl LidarConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), LidarError> {
        if self.beams == 0 || self.beams > 4096 {
            return Err(lidar_error("beams", self.beams, "must be in 1..=4096"));
        }
        if self.azimuths == 0 || self.azimuths > 1 << 16 {
            return Err(lidar_error("azimuths", self.azimuths, "must be in 1..=65536"));
        }
        let fov = self.horizontal_fov_rad;
        if !(fov.is_finite() && fov > 0.0 && fov <= std::f64::consts::TAU + 1e-9) {
            return Err(lidar_error("horizontal_fov_rad", fov, "must be in (0, 2 pi]"));
        }
        let (lo, hi) = (self.elevation_min_rad, self.elevation_max_rad);
        let right = std::f64::consts::FRAC_PI_2;
        if !(lo.is_finite() && lo >= -right) {
            return Err(lidar_error("elevation_min_rad", lo, "must be in [-pi/2, elevation_max_rad]"));
        }
        if !(hi.is_finite() && hi <= right && hi >= lo) {
            return Err(lidar_error("elevation_max_rad", hi, "must be in [elevation_min_rad, pi/2]"));
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return Err(lidar_error("rate_hz", self.rate_hz, "must be finite and > 0"));
        }
        if !(self.range_m.is_finite() && self.range_m > 0.0) {
            return Err(lidar_error("range_m", self.range_m, "must be finite and > 0"));
        }
        if !(self.range_noise_std_m.is_finite() && self.range_noise_std_m >= 0.0) {
            return Err(lidar_error("range_noise_std_m", self.range_noise_std_m, "must be finite and >= 0"));
        }
        if !(0.0..=1.0).contains(&self.dropout_probability) {
            return Err(lidar_error("dropout_probability", self.dropout_probability, "must be in [0, 1]"));
        }
        let m = &self.mount;
        if !(m.translation_m.iter().chain(m.rpy_rad.iter()).all(|v| v.is_finite())) {
            return Err(lidar_error("mount", format!("{m:?}"), "must be finite"));
        }
        Ok(())
    }

    /// Rays per scan (`beams * azimuths`).
    pub fn rays_per_scan(&self) -> usize {
        self.beams * self.azimuths
    }

    /// Seconds between scans.
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    fn full_turn(&self) -> bool {
        self.horizontal_fov_rad >= std::f64::consts::TAU - 1e-9
    }

    /// Angle between neighbouring azimuths, radians.
    pub fn horizontal_resolution_rad(&self) -> f64 {
        if self.full_turn() {
            self.horizontal_fov_rad / self.azimuths as f64
        } else if self.azimuths > 1 {
            self.horizontal_fov_rad / (self.azimuths - 1) as f64
        } else {
            0.0
        }
    }

    /// Angle between neighbouring beams, radians (0 for one beam).
    pub fn vertical_resolution_rad(&self) -> f64 {
        if self.beams > 1 {
            (self.elevation_max_rad - self.elevation_min_rad) / (self.beams - 1) as f64
        } else {
            0.0
        }
    }
}

/// One scan, in the world frame. Reuse one across calls of [`Lidar::scan_into`]: after the
/// first scan it does not allocate.
#[derive(Clone, Debug, PartialEq)]
pub struct Scan {
    /// When the scan was taken, seconds.
    pub time_s: f64,
    /// The sensor's pose in the world (`world_from_sensor`).
    pub world_from_sensor: Pose,
    /// The returns: surface points in the world frame (with noise, if configured).
    pub points: Vec<Point3<f64>>,
    /// Unit directions in the world frame of the rays that met nothing within `range_m`:
    /// the space from `origin()` to `origin() + range_m * direction` is free.
    pub no_return_directions: Vec<Vector3<f64>>,
    /// Returns lost to dropouts (in neither list).
    pub dropped: usize,
    /// The maximum range `beta`, metres.
    pub range_m: f64,
    /// Angle between neighbouring azimuths, radians.
    pub horizontal_resolution_rad: f64,
    /// Angle between neighbouring beams, radians.
    pub vertical_resolution_rad: f64,
}

impl Default for Scan {
    fn default() -> Self {
        Scan::with_capacity(0)
    }
}

impl Scan {
    /// An empty scan with room for `rays` rays.
    pub fn with_capacity(rays: usize) -> Scan {
        Scan {
            time_s: 0.0,
            world_from_sensor: Pose::identity(),
            points: Vec::with_capacity(rays),
            no_return_directions: Vec::with_capacity(rays),
            dropped: 0,
            range_m: 0.0,
            horizontal_resolution_rad: 0.0,
            vertical_resolution_rad: 0.0,
        }
    }

    /// The sensor's origin in the world frame.
    pub fn origin(&self) -> Point3<f64> {
        Point3::from(self.world_from_sensor.translation)
    }

    /// The far ends (at `range_m`) of the rays with no return.
    pub fn no_return_endpoints(&self) -> impl Iterator<Item = Point3<f64>> + '_ {
        let o = self.origin();
        self.no_return_directions.iter().map(move |d| o + d * self.range_m)
    }

    /// The largest angle between neighbouring rays, radians: an obstacle seen from range `r`
    /// can hide between rays only if it is narrower than about `r` times this.
    pub fn angular_resolution_rad(&self) -> f64 {
        self.horizontal_resolution_rad.max(self.vertical_resolution_rad)
    }
}

/// A simulated LiDAR: its configuration, precomputed ray directions and noise generator.
#[derive(Clone, Debug)]
pub struct Lidar {
    config: LidarConfig,
    body_from_sensor: Pose,
    directions: Vec<Vector3<f64>>,
    /// Beam elevations (ascending), first azimuth and azimuth step of the ray grid, radians.
    elevations_rad: Vec<f64>,
    azimuth_start_rad: f64,
    azimuth_step_rad: f64,
    rng: ChaCha8Rng,
    /// Reused buffers of a whole-grid cast: world directions, closest hits, hit flags.
    world_directions: Vec<Vector3<f64>>,
    best: Vec<f64>,
    found: Vec<bool>,
    scratch: GridScratch,
}

impl Lidar {
    /// A LiDAR with this configuration (checked).
    pub fn new(config: LidarConfig) -> Result<Lidar, LidarError> {
        config.validate()?;
        let elevations: Vec<f64> = (0..config.beams)
            .map(|i| {
                if config.beams > 1 {
                    config.elevation_min_rad + config.vertical_resolution_rad() * i as f64
                } else {
                    0.5 * (config.elevation_min_rad + config.elevation_max_rad)
                }
            })
            .collect();
        let step = config.horizontal_resolution_rad();
        let start =
            if config.full_turn() || config.azimuths == 1 { 0.0 } else { -0.5 * config.horizontal_fov_rad };
        // Beam-major (row by row, like a range image): neighbouring rays of a row are cast
        // together as a packet, which shares the BVH walk between them.
        let mut directions = Vec::with_capacity(config.rays_per_scan());
        for &el in &elevations {
            let (se, ce) = el.sin_cos();
            for j in 0..config.azimuths {
                let (sa, ca) = (start + step * j as f64).sin_cos();
                directions.push(Vector3::new(ce * ca, ce * sa, se));
            }
        }
        let rays = directions.len();
        let mut scratch = GridScratch::default();
        scratch.reserve(4096, rays);
        Ok(Lidar {
            body_from_sensor: config.mount.body_from_sensor(),
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            config,
            directions,
            elevations_rad: elevations,
            azimuth_start_rad: start,
            azimuth_step_rad: step,
            world_directions: Vec::with_capacity(rays),
            best: Vec::with_capacity(rays),
            found: Vec::with_capacity(rays),
            scratch,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &LidarConfig {
        &self.config
    }

    /// The unit ray directions in the sensor frame, beam-major (every azimuth of the lowest
    /// beam, then of the next beam up, ...): the order of a range image's rows.
    pub fn ray_directions(&self) -> &[Vector3<f64>] {
        &self.directions
    }

    /// Takes a scan of `world` with the robot at `world_from_body` at `time_s`.
    pub fn scan(&mut self, world: &World, world_from_body: &Pose, time_s: f64) -> Scan {
        let mut scan = Scan::with_capacity(self.directions.len());
        self.scan_into(world, world_from_body, time_s, &mut scan);
        scan
    }

    /// Takes a scan into `scan`, reusing its buffers (no allocation once they are large enough).
    pub fn scan_into(&mut self, world: &World, world_from_body: &Pose, time_s: f64, scan: &mut Scan) {
        let world_from_sensor = world_from_body.compose(&self.body_from_sensor);
        let rot = world_from_sensor.rotation;
        let origin = world_from_sensor.translation;
        let range = self.config.range_m;
        let noise = self.config.range_noise_std_m;
        let dropout = self.config.dropout_probability;
        scan.time_s = time_s;
        scan.world_from_sensor = world_from_sensor;
        scan.points.clear();
        scan.no_return_directions.clear();
        scan.dropped = 0;
        scan.range_m = range;
        scan.horizontal_resolution_rad = self.config.horizontal_resolution_rad();
        scan.vertical_resolution_rad = self.config.vertical_resolution_rad();
        // The whole grid at once (worlds of analytic obstacles), else packets of rays.
        self.world_directions.clear();
        self.world_directions.extend(self.directions.iter().map(|d| rot * d));
        let grid = RayGrid {
            elevations_rad: &self.elevations_rad,
            azimuth_start_rad: self.azimuth_start_rad,
            azimuth_step_rad: self.azimuth_step_rad,
            azimuths: self.config.azimuths,
        };
        if world.cast_grid(
            &origin,
            &rot,
            &grid,
            &self.world_directions,
            range,
            &mut self.best,
            &mut self.found,
            &mut self.scratch,
        ) {
            for (k, dir) in self.world_directions.iter().enumerate() {
                let hit = self.found[k].then_some(self.best[k]);
                record(scan, &mut self.rng, &origin, dir, hit, noise, dropout);
            }
            return;
        }
        for row in self.directions.chunks(self.config.azimuths) {
            for packet in row.chunks(PACKET) {
                // Rotate into the world; a short last packet repeats its last ray.
                let mut d = [[0.0; PACKET]; 3];
                for r in 0..PACKET {
                    let v = rot * packet[r.min(packet.len() - 1)];
                    for a in 0..3 {
                        d[a][r] = v[a];
                    }
                }
                let hits = world.cast_packet(&origin, &d, range);
                for (r, hit) in hits.iter().enumerate().take(packet.len()) {
                    let dir = Vector3::new(d[0][r], d[1][r], d[2][r]);
                    record(scan, &mut self.rng, &origin, &dir, *hit, noise, dropout);
                }
            }
        }
    }
}

/// Records one ray of a scan: a return at range `hit` (subject to dropout and range noise,
/// clamped to `[0, scan.range_m]`), or a no-return direction.
fn record(
    scan: &mut Scan,
    rng: &mut ChaCha8Rng,
    origin: &Vector3<f64>,
    dir: &Vector3<f64>,
    hit: Option<f64>,
    noise: f64,
    dropout: f64,
) {
    let Some(t) = hit else {
        scan.no_return_directions.push(*dir);
        return;
    };
    if dropout > 0.0 && rng.random::<f64>() < dropout {
        scan.dropped += 1;
        return;
    }
    let t = if noise > 0.0 { (t + noise * standard_normal(rng)).clamp(0.0, scan.range_m) } else { t };
    scan.points.push(Point3::from(origin + dir * t));
}

/// Rays cast together (neighbouring azimuths of one beam).
const PACKET: usize = 8;

/// A standard normal sample (Box-Muller).
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    // 1 - u is in (0, 1], so the log is finite.
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
