//! Laws of the obstacle distance (eq. dyO): the scan's nearest return (by a linear scan for the
//! first queries of a scan, then by its KD-tree) equals brute force, both paths bit for bit, and the conservative distances from the scan and from the map are lower bounds of the true
//! distance to the sensed surface (checked against a ten-times finer scan of the same world).

use std::cell::Cell;

use hamnav_governor::{
    LidarPattern, MapConfig, OccupancyMap, ScanDistanceField, SensorResolution, SyntheticForest,
};
use nalgebra::Point3;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

fn run<S: Strategy>(cases: u32, strategy: S, test: impl Fn(S::Value) -> Result<(), TestCaseError>) {
    let ran = Cell::new(0u32);
    // A fixed seed: CI runs the same examples every time (a failure reproduces exactly).
    let config = Config { cases, failure_persistence: None, ..Config::default() };
    let mut runner = TestRunner::new_with_rng(config, TestRng::deterministic_rng(RngAlgorithm::ChaCha));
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
fn the_linear_nearest_return_equals_the_tree_bit_for_bit() {
    // A field answers its first queries by a linear scan and builds its KD-tree later: the same
    // queries asked of a fresh field (linear) and again of a field past its linear queries
    // (tree) give the same squared distance, bit for bit, and the same distance.
    let world = SyntheticForest::random(7, (-15.0, 15.0), (-15.0, 15.0), 0.08, &[Point3::origin()], 1.5);
    let lidar = LidarPattern {
        beams: 32,
        min_elevation_rad: -0.78,
        max_elevation_rad: 0.78,
        ..LidarPattern::vlp16()
    };
    let o = Point3::new(0.3, -0.2, 1.5);
    let (hits, _) = lidar.scan(&world, &o);
    let sensor = resolution(&lidar);
    let tree = ScanDistanceField::new(&o, &hits, &sensor, lidar.range_m).unwrap();
    for k in 0..100 {
        tree.nearest(&Point3::new(0.1 * k as f64, 0.0, 1.0));
    }
    let coords = (-20.0..20.0f64, -20.0..20.0f64, -1.0..6.0f64);
    run(300, coords, |(x, y, z)| {
        let g = Point3::new(x, y, z);
        let linear = ScanDistanceField::new(&o, &hits, &sensor, lidar.range_m).unwrap();
        let (p, d2) = linear.nearest(&g).unwrap();
        let (q, e2) = tree.nearest(&g).unwrap();
        prop_assert_eq!(d2.to_bits(), e2.to_bits());
        prop_assert_eq!((p - g).norm_squared().to_bits(), (q - g).norm_squared().to_bits());
        let (a, b) = (linear.distance(&g, 10.0).unwrap(), tree.distance(&g, 10.0).unwrap());
        prop_assert_eq!(a.distance_m.to_bits(), b.distance_m.to_bits());
        // The linear path returns the first nearest return in scan order.
        let first = hits.iter().position(|h| (h - g).norm_squared() == d2);
        prop_assert_eq!(first.map(|i| hits[i]), Some(p));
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
    // sensed surface at some queries; the corrected one never does (asserted above), so the
    // correction is needed and the lower-bound assertions above are not vacuous.
    eprintln!(
        "raw nearest-return distance exceeded the sensed distance at {} of {} queries",
        raw_too_far.get(),
        queries.get()
    );
    assert!(queries.get() >= 48, "only {} queries outside the obstacles", queries.get());
    assert!(
        raw_too_far.get() > 0,
        "the raw nearest-return distance never exceeded the sensed distance ({} queries)",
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

/// The box distance from `g` to voxel `v`'s box.
fn box_distance(v: &hamnav_governor::VoxelIndex, s: f64, g: &Point3<f64>) -> f64 {
    let lo = [v[0] as f64 * s, v[1] as f64 * s, v[2] as f64 * s];
    (0..3).map(|k| (lo[k] - g[k]).max(g[k] - (lo[k] + s)).max(0.0).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn spacing_error_bounds_the_offset_between_a_surface_point_and_its_return() {
    // The triangle argument of the module docs, checked on random planar patches: `x` on a plane
    // whose normal makes at most phi_max with the ray o -> x, `y` where a ray at angle
    // alpha <= theta from o -> x meets the plane. Then |x - y| <= k' rho_x and
    // |x - y| <= k' rho_y / (1 - k') (the map's per-return error).
    let sensor = SensorResolution::default();
    let theta = sensor.half_cell_diagonal_rad();
    let k = sensor.spacing_error_per_m();
    let e = sensor.return_error_per_m();
    assert!(k > theta / sensor.max_incidence_rad.cos(), "k' is above the first-order value");
    let worst = Cell::new(0.0f64);
    let case =
        (1.0..30.0f64, 0.0..1.0f64, 0.0..std::f64::consts::TAU, 0.0..1.0f64, 0.0..std::f64::consts::TAU);
    run(2000, case, |(rho, inc, inc_az, off, off_az)| {
        // Ray o -> x along +z, x at range rho.
        let x = nalgebra::Vector3::new(0.0, 0.0, rho);
        let phi = inc * sensor.max_incidence_rad;
        // The normal faces the sensor, tilted by phi from the ray.
        let n = nalgebra::Vector3::new(phi.sin() * inc_az.cos(), phi.sin() * inc_az.sin(), -phi.cos());
        let alpha = off * theta;
        let dir = nalgebra::Vector3::new(alpha.sin() * off_az.cos(), alpha.sin() * off_az.sin(), alpha.cos());
        let t = n.dot(&x) / n.dot(&dir);
        prop_assert!(t > 0.0);
        let y = dir * t;
        let dist = (x - y).norm();
        worst.set(worst.get().max(dist / rho / k));
        prop_assert!(dist <= k * rho * (1.0 + 1e-12), "|x - y| = {dist} > k' rho = {}", k * rho);
        prop_assert!(dist <= e * y.norm() * (1.0 + 1e-12), "|x - y| = {dist} > e(rho_y) = {}", e * y.norm());
        Ok(())
    });
    assert!(worst.get() > 0.8, "worst random |x - y| / (k' rho) = {}", worst.get());
    // The first-order value theta / cos(phi_max) is not a bound at the extreme tilt.
    let phi = sensor.max_incidence_rad;
    let x = nalgebra::Vector3::new(0.0, 0.0, 10.0);
    let n = nalgebra::Vector3::new(phi.sin(), 0.0, -phi.cos());
    let dir = nalgebra::Vector3::new(theta.sin(), 0.0, theta.cos());
    let y = dir * (n.dot(&x) / n.dot(&dir));
    assert!((x - y).norm() > theta / phi.cos() * 10.0);
    // ... and k' is tight there (the extreme tilt and offset attain 99 % of it).
    assert!((x - y).norm() <= k * 10.0 * (1.0 + 1e-12));
    assert!((x - y).norm() > 0.99 * k * 10.0, "{} vs {}", (x - y).norm(), k * 10.0);
}

#[test]
fn map_distance_is_the_per_voxel_bound_of_brute_force() {
    // Several scans along a flight: the map's distance is exactly
    // clamp(min_v (d(g, B_v) - e_v), 0, beta) over its occupied voxels, e_v the error of v's
    // nearest return (the pruned search loses nothing).
    let world = SyntheticForest::random(5, (-20.0, 20.0), (-20.0, 20.0), 0.05, &[Point3::origin()], 1.5);
    let lidar = LidarPattern::vlp16();
    let sensor = resolution(&lidar);
    let mut map = OccupancyMap::new(MapConfig { sensor, ..MapConfig::default() }).unwrap();
    for i in 0..5 {
        let o = Point3::new(-6.0 + 3.0 * i as f64, 0.5 * i as f64, 1.5);
        let (hits, misses) = lidar.scan(&world, &o);
        map.insert_scan(&o, &hits, &misses).unwrap();
    }
    let s = map.voxel_size_m();
    let occupied = map.occupied_voxels();
    assert!(occupied.len() > 500, "{} occupied voxels", occupied.len());
    let errors: Vec<f64> = occupied.iter().map(|v| map.voxel_error_m(*v).unwrap()).collect();
    let e_max = sensor.return_error_per_m() * map.config().max_range_m;
    assert!(errors.iter().all(|e| (0.0..=e_max + 1e-12).contains(e)));
    run(150, (-20.0..20.0f64, -20.0..20.0f64, -1.0..8.0f64, 0.5..30.0f64), |(x, y, z, beta)| {
        let g = Point3::new(x, y, z);
        let best = occupied
            .iter()
            .zip(&errors)
            .map(|(v, e)| box_distance(v, s, &g) - e)
            .fold(f64::INFINITY, f64::min);
        let d = map.obstacle_distance(&g, beta).unwrap();
        let expected = best.clamp(0.0, beta);
        prop_assert!(
            (d.distance_m - expected).abs() <= 1e-9,
            "map {} != brute force {expected}",
            d.distance_m
        );
        if best < beta && best > 0.0 {
            // The reported voxel attains the minimum (ties aside).
            prop_assert!((d.nearest_sample_m - d.error_bound_m - best).abs() <= 1e-9);
        }
        Ok(())
    });
}

#[test]
fn voxel_error_follows_the_nearest_return() {
    let sensor = SensorResolution::default();
    let config = MapConfig { sensor, ..MapConfig::default() };
    let quantum = config.max_range_m / 254.0;
    let e = sensor.return_error_per_m();
    let mut map = OccupancyMap::new(config).unwrap();
    // A wall point P seen from 2 m, then the same voxel seen from 25 m, and a neighbour Q
    // (same 3.2 m chunk) seen only from 25 m.
    let p = Point3::new(10.1, 0.1, 1.1);
    let q = Point3::new(12.7, 0.1, 1.1);
    let near = Point3::new(8.1, 0.1, 1.1);
    let far = Point3::new(-14.9, 0.1, 1.1);
    map.insert_scan(&near, &[p], &[]).unwrap();
    let vp = map.voxel_index(&p).unwrap();
    let vq = map.voxel_index(&q).unwrap();
    let ep = map.voxel_error_m(vp).unwrap();
    assert!(ep >= e * 2.0 && ep <= e * (2.0 + quantum) + 1e-12, "e_P = {ep}");
    map.insert_scan(&far, &[p, q], &[]).unwrap();
    // The farther return does not raise P's error; Q gets the error of a 26 m return.
    assert_eq!(map.voxel_error_m(vp).unwrap(), ep);
    let eq = map.voxel_error_m(vq).unwrap();
    assert!(eq >= e * 27.6 - 1e-12 && eq <= e * (27.6 + quantum) + 1e-12, "e_Q = {eq}");
    // Next to P the distance loses only P's small error, not the chunk's largest (the previous
    // design's 27.6 m error, more than a metre, would pin it at zero).
    let g = Point3::new(10.1, 0.7, 1.1);
    let d = map.obstacle_distance(&g, 30.0).unwrap();
    let box_p = box_distance(&vp, map.voxel_size_m(), &g);
    assert!((d.distance_m - (box_p - ep)).abs() < 1e-12, "{} vs {}", d.distance_m, box_p - ep);
    assert!(d.distance_m > 0.35, "{}", d.distance_m);
    // A free voxel has no error; a prior is exact; clearing a voxel forgets its returns.
    assert_eq!(map.voxel_error_m(map.voxel_index(&g).unwrap()), None);
    let v = map.voxel_index(&Point3::new(0.1, 5.1, 1.1)).unwrap();
    map.set_voxel(v, true);
    assert_eq!(map.voxel_error_m(v), Some(0.0));
    map.set_voxel(vq, false);
    map.set_voxel(vq, true);
    assert_eq!(map.voxel_error_m(vq), Some(0.0));
}

#[test]
fn map_distance_is_a_lower_bound_along_a_flight() {
    // Assumption (M) of the module docs holds for a robot flying toward what it passes: over a
    // flight of scans 1 m apart, the map's distance never exceeds the distance to the surface
    // sensed (ten times finer) from any of the scan origins.
    let lidar = LidarPattern::vlp16();
    let fine = LidarPattern { beams: 151, azimuths: 3600, ..lidar };
    let sensor = resolution(&lidar);
    let start = Point3::new(-12.0, 0.0, 1.5);
    let world = SyntheticForest::random(21, (-20.0, 20.0), (-12.0, 12.0), 0.05, &[start], 1.8);
    let mut map = OccupancyMap::new(MapConfig { sensor, ..MapConfig::default() }).unwrap();
    let mut fine_hits = Vec::new();
    let mut origins = Vec::new();
    let mut o = start;
    for _ in 0..12 {
        if world.distance(&o) > 0.6 {
            let (hits, misses) = lidar.scan(&world, &o);
            map.insert_scan(&o, &hits, &misses).unwrap();
            fine_hits.extend(fine.scan(&world, &o).0);
            origins.push(o);
        }
        o.x += 1.0;
    }
    assert!(origins.len() >= 8);
    let mut checked = 0;
    for (i, o) in origins.iter().enumerate() {
        for j in 0..8 {
            let a = j as f64 * 0.785 + i as f64 * 0.3;
            let g = o + nalgebra::Vector3::new(0.8 * a.cos(), 0.8 * a.sin(), 0.3 * (j as f64 / 8.0 - 0.5));
            if world.distance(&g) < 0.05 {
                continue;
            }
            let sensed = fine_hits.iter().map(|h| (h - g).norm()).fold(f64::INFINITY, f64::min).min(30.0);
            let m = map.obstacle_distance(&g, 30.0).unwrap();
            assert!(m.distance_m <= sensed, "map {} > sensed {} at {g}", m.distance_m, sensed);
            checked += 1;
        }
    }
    assert!(checked >= 40);
}

#[test]
fn occupied_centers_within_a_radius_equal_brute_force() {
    let world = SyntheticForest::random(9, (-15.0, 15.0), (-15.0, 15.0), 0.05, &[Point3::origin()], 1.5);
    let lidar = LidarPattern::vlp16();
    let mut map =
        OccupancyMap::new(MapConfig { sensor: resolution(&lidar), ..MapConfig::default() }).unwrap();
    for o in [Point3::new(0.0, 0.0, 1.5), Point3::new(-4.0, 2.0, 1.0)] {
        let (hits, misses) = lidar.scan(&world, &o);
        map.insert_scan(&o, &hits, &misses).unwrap();
    }
    let centers: Vec<Point3<f64>> = map.occupied_voxels().into_iter().map(|v| map.voxel_center(v)).collect();
    let key = |p: &Point3<f64>| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
    run(60, (-20.0..20.0f64, -20.0..20.0f64, -2.0..6.0f64, 0.0..25.0f64), |(x, y, z, r)| {
        let p = Point3::new(x, y, z);
        let mut out = Vec::new();
        map.occupied_centers_within(&p, r, &mut out);
        let mut got: Vec<_> = out.iter().map(key).collect();
        let mut want: Vec<_> = centers.iter().filter(|c| (*c - p).norm_squared() <= r * r).map(key).collect();
        got.sort_unstable();
        want.sort_unstable();
        prop_assert_eq!(got, want);
        Ok(())
    });
    let mut out = vec![Point3::origin()];
    map.occupied_centers_within(&Point3::new(0.0, 0.0, 1.0), f64::NAN, &mut out);
    assert!(out.is_empty());
}
