//! The navigator's obstacle distance `dbar(g, O)` of eq. (dyO): the minimum of the current
//! scan's and the accumulated occupancy map's conservative lower bounds (or either alone) and,
//! for the default `known_free` source, of the distance to the nearest voxel not observed free
//! (unknown space may hold a surface no scan has sensed), truncated at `beta` and less a
//! range-noise margin. The navigator knows the world only through these: LiDAR points go in,
//! distances come out; the start ball (`[start] free_radius_m`) is its one prior.

use anyhow::Result;
use hamnav_governor::{ObstacleDistance, OccupancyMap, ScanDistanceField, SensorResolution};
use hamnav_sim::Scan;
use nalgebra::Point3;

use super::config::{DistanceSource, ScenarioConfig};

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
    /// ball, which the `known_free` source assumes free).
    pub(crate) fn new(config: &ScenarioConfig, mut map: OccupancyMap, first: &Scan) -> Result<Self> {
        if config.safety.distance == DistanceSource::KnownFree && config.start.free_radius_m > 0.0 {
            map.assume_free_ball(&Point3::from(config.start.position_m), config.start.free_radius_m)?;
        }
        let resolution = config.sensor_resolution();
        let field =
            ScanDistanceField::new(&first.origin(), &first.points, &resolution, config.lidar.range_m)?;
        let mut sensing = Self {
            map,
            field,
            resolution,
            source: config.safety.distance,
            beta_m: config.beta_m(),
            noise_margin_m: config.range_noise_margin_m(),
            range_m: config.lidar.range_m,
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
        if self.source == DistanceSource::KnownFree && d > 0.0 {
            d = d.min(self.map.unknown_distance(g, d)?.distance_m);
        }
        Ok((d - self.noise_margin_m).max(0.0))
    }

    /// The current scan's and the map's conservative distances at `g` (for the diagnostics of a
    /// negative margin).
    pub(crate) fn parts(&self, g: &Point3<f64>) -> Result<(ObstacleDistance, ObstacleDistance)> {
        Ok((self.field.distance(g, self.beta_m)?, self.map.obstacle_distance(g, self.beta_m)?))
    }

    /// The current scan's return nearest to `p` (a k-d tree query, no distance bound).
    pub(crate) fn scan_nearest(&self, p: &Point3<f64>) -> Option<Point3<f64>> {
        self.field.nearest(p).map(|(o, _)| o)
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
