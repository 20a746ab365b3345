//! Laws of the obstacle distance (eq. dyO): the scan's KD-tree nearest return equals brute force,
//! and the conservative distances from the scan and from the map are lower bounds of the true
//! distance to the sensed surface (checked against a ten-times finer scan of the same world).

use std::cell::Cell;

use hamnav_governor::{
    LidarPattern, MapConfig, OccupancyMap, ScanDistanceField, SensorResolution, SyntheticForest,
};
use nalgebra::Point3;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

fn run<S: Strategy>(cases: u32, strategy: S, test: impl Fn(S::Value) -> Result<(), TestCaseError>) {
    let ran = Cell::new(0u32);
    let mut runner = TestRunner::new(Config { cases, failure_persistence: None, ..Config::default() });
    if let Err(e) = runner.run(&strategy, |v| {
        ran.set(ran.get() + 1);
        test(v)
    }) {
        panic!("{e}");
    }
    assert!(ran.get() >= 3, "the suite ran only {} examples", ran.get());
}

fn resolution(p: &LidarPattern) -> SensorResolution {
    SensorResolution::from_beams(
        p.azimuths,
        p.beams,
        p.max_elevation_rad - p.min_elevation_rad,
        SensorResolution::default().max_incidence_rad,
    )
    .unwrap()
}

#[test]
fn nearest_return_equals_brute_force() {
    let world = SyntheticForest::random(3, (-15.0, 15.0), (-15.0, 15.0), 0.05, &[Point3::origin()], 1.5);
    let lidar = LidarPattern::vlp16();
    let o = Point3::new(0.0, 0.0, 1.5);
    let (hits, _) = lidar.scan(&world, &o);
    let field = ScanDistanceField::new(&o, &hits, &resolution(&lidar), lidar.range_m).unwrap();
    assert_eq!(field.len(), hits.len());
    let coords = (-10.0..10.0f64, -10.0..10.0f64, 0.0..6.0f64);
    run(200, coords, |(x, y, z)| {
        let g = Point3::new(x, y, z);
        let (p, d2) = field.nearest(&g).unwrap();
        let brute = hits.iter().map(|h| (h - g).norm_squared()).fold(f64::INFINITY, f64::min);
        prop_assert!((d2 - brute).abs() <= 1e-12 * (1.0 + brute));
        prop_assert!(((p - g).norm_squared() - d2).abs() <= 1e-12 * (1.0 + d2));
        Ok(())
    });
}

#[test]
fn conservative_distances_are_lower_bounds_of_the_sensed_surface() {
    let lidar = LidarPattern::vlp16();
    let fine = LidarPattern { beams: 151, azimuths: 3600, ..lidar };
    let sensor = resolution(&lidar);
    let case = (0u64..10_000, 0.0..1.5f64, 0.0..std::f64::consts::TAU, -0.8..0.8f64);
    let raw_too_far = Cell::new(0usize);
    let queries = Cell::new(0usize);
    run(8, case, |(seed, offset, heading, dz)| {
        let o = Point3::new(0.0, 0.0, 1.5);
        let world = SyntheticForest::random(seed, (-25.0, 25.0), (-25.0, 25.0), 0.04, &[o], 1.8);
        let (hits, misses) = lidar.scan(&world, &o);
        let (fine_hits, _) = fine.scan(&world, &o);
        let field = ScanDistanceField::new(&o, &hits, &sensor, lidar.range_m).unwrap();
        let mut map = OccupancyMap::new(MapConfig { sensor, ..MapConfig::default() }).unwrap();
        map.insert_scan(&o, &hits, &misses).unwrap();
        let beta = 30.0;
        // Query points around the sensor, as the governor is around the robot.
        for i in 0..12 {
            let a = heading + i as f64 * 0.52;
            let g = o + nalgebra::Vector3::new(offset * a.cos(), offset * a.sin(), dz * (i as f64 / 12.0));
            if world.distance(&g) < 0.05 {
                continue;
            }
            let sensed = fine_hits.iter().map(|h| (h - g).norm()).fold(f64::INFINITY, f64::min).min(beta);
            queries.set(queries.get() + 1);
            if scan_raw(&field, &g) > sensed {
                raw_too_far.set(raw_too_far.get() + 1);
            }
            let scan = field.distance(&g, beta).unwrap();
            prop_assert!(scan.distance_m <= sensed, "scan {} > sensed {} at {g}", scan.distance_m, sensed);
            prop_assert!(scan.distance_m <= scan.nearest_sample_m);
            prop_assert!((0.0..=beta).contains(&scan.distance_m));
            let m = map.obstacle_distance(&g, beta).unwrap();
            prop_assert!(m.distance_m <= sensed, "map {} > sensed {} at {g}", m.distance_m, sensed);
        }
        Ok(())
    });
    // The uncorrected nearest-return distance of the paper overestimates the distance to the
    // sensed surface at some queries; the corrected one never does (asserted above).
    eprintln!(
        "raw nearest-return distance exceeded the sensed distance at {} of {} queries",
        raw_too_far.get(),
        queries.get()
    );
}

fn scan_raw(field: &ScanDistanceField, g: &Point3<f64>) -> f64 {
    field.nearest(g).map_or(f64::INFINITY, |(_, d2)| d2.sqrt())
}

#[test]
fn map_distance_matches_brute_force_over_occupied_boxes() {
    let world = SyntheticForest::random(11, (-12.0, 12.0), (-12.0, 12.0), 0.05, &[Point3::origin()], 1.5);
    let lidar = LidarPattern::vlp16();
    let sensor = resolution(&lidar);
    let mut map = OccupancyMap::new(MapConfig { sensor, ..MapConfig::default() }).unwrap();
    for o in [Point3::new(0.0, 0.0, 1.5), Point3::new(3.0, 1.0, 2.0)] {
        let (hits, misses) = lidar.scan(&world, &o);
        map.insert_scan(&o, &hits, &misses).unwrap();
    }
    let s = map.voxel_size_m();
    let occupied = map.occupied_voxels();
    let max_err = sensor.spacing_error_per_m() * lidar.range_m;
    run(100, (-15.0..15.0f64, -15.0..15.0f64, -1.0..8.0f64, 1.0..30.0f64), |(x, y, z, beta)| {
        let g = Point3::new(x, y, z);
        let brute = occupied
            .iter()
            .map(|v| {
                let lo = Point3::new(v[0] as f64 * s, v[1] as f64 * s, v[2] as f64 * s);
                (0..3).map(|k| (lo[k] - g[k]).max(g[k] - (lo[k] + s)).max(0.0).powi(2)).sum::<f64>().sqrt()
            })
            .fold(f64::INFINITY, f64::min);
        let d = map.obstacle_distance(&g, beta).unwrap();
        prop_assert!(d.distance_m <= brute.min(beta) + 1e-12, "{} > box distance {}", d.distance_m, brute);
        prop_assert!(d.distance_m >= (brute - max_err).clamp(0.0, beta) - 1e-12);
        prop_assert!(d.nearest_sample_m >= brute - 1e-12);
        Ok(())
    });
}

#[test]
fn empty_scans_and_bad_inputs() {
    let o = Point3::new(0.0, 0.0, 1.0);
    let field = ScanDistanceField::new(&o, &[], &SensorResolution::default(), 30.0).unwrap();
    assert!(field.is_empty());
    let d = field.distance(&Point3::new(2.0, 0.0, 1.0), 10.0).unwrap();
    assert_eq!(d.distance_m, 10.0);
    // Far from the sensor, only what it could see counts: R - |g - o|.
    let d = field.distance(&Point3::new(25.0, 0.0, 1.0), 10.0).unwrap();
    assert!((d.distance_m - 5.0).abs() < 1e-12);
    assert!(field.distance(&Point3::new(f64::NAN, 0.0, 0.0), 10.0).is_err());
    let e = field.distance(&o, 0.0).unwrap_err();
    assert!(e.to_string().contains("beta_m"), "{e}");
    let e = ScanDistanceField::new(
        &o,
        &[],
        &SensorResolution { horizontal_step_rad: 0.0, ..Default::default() },
        30.0,
    )
    .unwrap_err();
    assert!(e.to_string().contains("horizontal_step_rad"), "{e}");
    let map = OccupancyMap::new(MapConfig::default()).unwrap();
    assert_eq!(map.obstacle_distance(&o, 7.0).unwrap().distance_m, 7.0);
}
