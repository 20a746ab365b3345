//! The navigator's obstacle distance `dbar(g, O)` of eq. (dyO): the minimum of the current
//! scan's and the accumulated occupancy map's conservative lower bounds (or either alone) and,
//! for the default `known_free` source, of the distance to the nearest voxel not carved free
//! (unknown space, and any voxel a return ever fell in, may hold a surface the sensed-surface
//! bounds miss: `hamnav_governor::Carving`), truncated at `beta` and less a range-noise
//! margin. The navigator knows the world only through these: LiDAR points go in,
//! distances come out; the start ball (`[start] free_radius_m`) is its one prior.

use anyhow::Result;
use hamnav_governor::{Carving, ObstacleDistance, OccupancyMap, ScanDistanceField, SensorResolution};
use hamnav_sim::Scan;
use nalgebra::Point3;

use serde::{Deserialize, Serialize};

/// Which sensed distances make up `dbar(g, O)`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistanceSource {
    /// `scan_and_map`, and at most the distance to the nearest voxel not carved free: unknown,
    /// or one that a return ever fell in, whatever its log-odds now (`Carving::NeverHit`).
    /// Sound for surfaces that no scan has sensed, under the start ball of `[start]
    /// free_radius_m` and premise (V'): a voxel that rays crossed and that no return ever fell
    /// in holds no surface the sensed-surface bounds miss (docs/premises.md).
    #[default]
    KnownFree,
    /// `known_free` with every voxel a ray crossed carved, hits or not (`Carving::Crossed`, the
    /// `known_free` of before): under premise (V), *a voxel that a ray crossed holds no surface
    /// the sensed-surface bounds miss*, which fails for a surface clipping a voxel that grazing
    /// rays freed after a return (docs/premises.md).
    KnownFreeCrossed,
    /// `known_free` eroded by a voxel: a voxel is carved only with its 26 neighbours
    /// (`Carving::NeverHitEroded`); it covers also a surface in a never-hit crossed voxel next
    /// to a return or to the unknown inside of its obstacle, at up to a voxel diagonal of the
    /// bound.
    KnownFreeEroded,
    /// The minimum of the current scan's and the accumulated map's conservative distances:
    /// lower bounds of the distance to the *sensed* surfaces only (an unseen surface is not in
    /// it).
    ScanAndMap,
    /// The current scan only (the paper's `dbar(g) ~ min_y |g - y|`, made conservative).
    Scan,
    /// The accumulated map only.
    Map,
}

impl DistanceSource {
    /// The carving of the unknown-space distance, for the `known_free` sources (`None`: the
    /// sensed-surface bounds alone).
    pub fn carving(self) -> Option<Carving> {
        match self {
            Self::KnownFree => Some(Carving::NeverHit),
            Self::KnownFreeCrossed => Some(Carving::Crossed),
            Self::KnownFreeEroded => Some(Carving::NeverHitEroded),
            Self::ScanAndMap | Self::Scan | Self::Map => None,
        }
    }
}

/// What the sensing is built from: the `[safety]`, `[lidar]` and `[start]` settings it reads.
#[derive(Clone, Debug)]
pub(crate) struct SensingSetup {
    /// Which sensed distances make up `dbar`.
    pub(crate) source: DistanceSource,
    /// The LiDAR's resolution, for the conservative distance's error terms.
    pub(crate) resolution: SensorResolution,
    /// The truncation `beta` of eq. (dyO), m.
    pub(crate) beta_m: f64,
    /// The range-noise margin subtracted from `dbar`, m.
    pub(crate) noise_margin_m: f64,
    /// The LiDAR's range, m.
    pub(crate) range_m: f64,
    /// The start ball assumed free by the `known_free` sources: its centre and radius (m).
    pub(crate) free_ball: (Point3<f64>, f64),
}

/// The map, the current scan's distance field and how they make up `dbar`.
pub(crate) struct Sensing {
    pub(crate) map: OccupancyMap,
    field: ScanDistanceField,
    resolution: SensorResolution,
    source: DistanceSource,
    beta_m: f64,
    noise_margin_m: f64,
    range_m: f64,
    no_returns: Vec<Point3<f64>>,
}

impl Sensing {
    /// Sensing that starts from `map` and the first scan (inserted into the map after the start
    /// ball, which the `known_free` sources assume free).
    pub(crate) fn new(setup: SensingSetup, mut map: OccupancyMap, first: &Scan) -> Result<Self> {
        let (center, radius_m) = setup.free_ball;
        if setup.source.carving().is_some() && radius_m > 0.0 {
            map.assume_free_ball(&center, radius_m)?;
        }
        let field = ScanDistanceField::new(&first.origin(), &first.points, &setup.resolution, setup.range_m)?;
        let mut sensing = Self {
            map,
            field,
            resolution: setup.resolution,
            source: setup.source,
            beta_m: setup.beta_m,
            noise_margin_m: setup.noise_margin_m,
            range_m: setup.range_m,
            no_returns: Vec::with_capacity(first.no_return_directions.len()),
        };
        sensing.insert(first)?;
        Ok(sensing)
    }

    /// `dbar(g, O)` before subtracting the robot radius.
    pub(crate) fn sensed(&self, g: &Point3<f64>) -> Result<f64> {
        let mut d = self.beta_m;
        if self.source != DistanceSource::Map {
            d = d.min(self.field.distance(g, self.beta_m)?.distance_m);
        }
        if self.source != DistanceSource::Scan {
            d = d.min(self.map.obstacle_distance(g, self.beta_m)?.distance_m);
        }
        if let Some(carving) = self.source.carving()
            && d > 0.0
        {
            d = d.min(self.map.uncarved_distance(g, d, carving)?.distance_m);
        }
        Ok((d - self.noise_margin_m).max(0.0))
    }

    /// The current scan's and the map's conservative distances at `g` (for the diagnostics of a
    /// negative margin).
    pub(crate) fn parts(&self, g: &Point3<f64>) -> Result<(ObstacleDistance, ObstacleDistance)> {
        Ok((self.field.distance(g, self.beta_m)?, self.map.obstacle_distance(g, self.beta_m)?))
    }

    /// The obstacle samples that make up [`Self::sensed`] near `p`, for a barrier with one
    /// constraint per sample: `(o_i, delta_i)` with `|p - o_i| - delta_i` a lower bound of the
    /// distance from `p` to the surfaces that sample stands for, before the noise margin
    /// ([`Self::noise_margin_m`]), the same error terms as `dbar`:
    /// - every occupied voxel whose ball (below) comes within `reach_m` of `p`: its centre,
    ///   `delta` its half diagonal (a ball holding its box) plus its sample-spacing error `e_v`
    ///   (for the `map`, `scan_and_map` and `known_free` sources; voxels whose error exceeds
    ///   `reach_m`, seen only from far away, are searched for within `2 reach_m + s sqrt(3) / 2`
    ///   only);
    /// - the current scan's return nearest to `p`, `delta = k' (|p - o| + |p - y|)` (for
    ///   `scan`, `scan_and_map`, `known_free`);
    /// - for the `known_free` sources, the voxel nearest to `p` within `reach_m` that the
    ///   source's carving leaves uncarved (its centre, its half diagonal; three times that for
    ///   the eroded rule's block): unknown space as the obstacle it may hold. The faces of the
    ///   map bounds, which `dbar` also counts as unknown, give no sample.
    ///
    /// `out` is cleared first.
    pub(crate) fn barrier_samples(
        &self,
        p: &Point3<f64>,
        reach_m: f64,
        centers: &mut Vec<Point3<f64>>,
        out: &mut Vec<(Point3<f64>, f64)>,
    ) -> Result<()> {
        out.clear();
        let half = 0.5 * 3f64.sqrt() * self.map.voxel_size_m();
        if self.source != DistanceSource::Scan {
            // A voxel's error is at most that of a return at the map's largest hit range, so
            // every voxel whose ball reaches within `reach_m` of `p` has its centre within
            // `reach_m + half + e_max`.
            let e_max = self.resolution.return_error_per_m() * self.map.config().max_range_m;
            self.map.occupied_centers_within(p, reach_m + half + e_max.min(reach_m), centers);
            for c in centers.iter() {
                let e_v = self.map.voxel_index(c).and_then(|v| self.map.voxel_error_m(v)).unwrap_or(0.0);
                if (p - c).norm() - half - e_v <= reach_m {
                    out.push((*c, half + e_v));
                }
            }
        }
        if self.source != DistanceSource::Map
            && let Some((y, d2)) = self.field.nearest(p)
        {
            let s = (p - self.field.origin()).norm();
            out.push((y, self.resolution.spacing_error_per_m() * (s + d2.sqrt())));
        }
        if let Some(carving) = self.source.carving()
            && let Some(v) = self.map.uncarved_distance(p, reach_m, carving)?.nearest_voxel
        {
            // The eroded rule keeps the 3 x 3 x 3 block around the voxel: three times the ball.
            let radius = if carving == Carving::NeverHitEroded { 3.0 * half } else { half };
            out.push((self.map.voxel_center(v), radius));
        }
        Ok(())
    }

    /// The range-noise margin subtracted from `dbar`, m.
    pub(crate) fn noise_margin_m(&self) -> f64 {
        self.noise_margin_m
    }

    /// `max(dbar - r, 0)`, the distance the safety margin uses.
    pub(crate) fn margin_distance(sensed_m: f64, robot_radius_m: f64) -> f64 {
        (sensed_m - robot_radius_m).max(0.0)
    }

    /// Inserts a scan into the map and makes it the current scan.
    pub(crate) fn insert(&mut self, scan: &Scan) -> Result<()> {
        self.no_returns.clear();
        self.no_returns.extend(scan.no_return_endpoints());
        let origin = scan.origin();
        self.map.insert_scan(&origin, &scan.points, &self.no_returns)?;
        self.field = ScanDistanceField::new(&origin, &scan.points, &self.resolution, self.range_m)?;
        Ok(())
    }
}
