//! Benchmarks of the hot paths: scan insertion (32 x 1024 rays at 0.2 m and 0.1 m voxels, 16 x 360
//! rays at 0.2 m, 30 m range, in a synthetic forest, clearing the whole 30 m and with the default
//! clearing range; steady state and a 10-scan flight from an empty map), obstacle-distance
//! queries (scan KD-tree and map), unknown-space (uncarved) distance queries under each
//! `Carving` rule, A* on a 50 m forest path, and one governor step.

use std::hint::black_box;

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use hamnav_governor::{
    Carving, Governor, GovernorConfig, LidarPattern, MapConfig, MapTuning, OccupancyMap, Planner,
    PlannerConfig, ScanDistanceField, SensorResolution, SyntheticForest,
};
use nalgebra::{Matrix3, Point3};

fn forest() -> SyntheticForest {
    SyntheticForest::random(
        42,
        (-40.0, 90.0),
        (-40.0, 40.0),
        0.04,
        &[Point3::new(0.0, 0.0, 2.0), Point3::new(50.0, 0.0, 2.0)],
        1.5,
    )
}

fn sensor_of(p: &LidarPattern) -> SensorResolution {
    SensorResolution::from_beams(p.azimuths, p.beams, p.max_elevation_rad - p.min_elevation_rad, 1.0).unwrap()
}

fn insertion(c: &mut Criterion) {
    let world = forest();
    let origin = Point3::new(0.0, 0.0, 2.0);
    for (name, pattern, voxels) in
        [("32x1024", LidarPattern::os1_32(), &[0.2, 0.1][..]), ("16x360", LidarPattern::vlp16(), &[0.2][..])]
    {
        let (hits, misses) = pattern.scan(&world, &origin);
        let rays = (hits.len() + misses.len()) as u64;
        eprintln!("{name}: {} returns, {} no-returns", hits.len(), misses.len());
        // A flight from an empty map: 10 scans 1 m apart (10 m/s at 10 Hz, KITTI-like motion).
        let flight: Vec<_> = (0..10)
            .map(|k| origin + nalgebra::Vector3::new(k as f64, 0.0, 0.0))
            .filter(|o| world.distance(o) > 0.5)
            .map(|o| {
                let (h, m) = pattern.scan(&world, &o);
                (o, h, m)
            })
            .collect();
        let flight_rays: u64 = flight.iter().map(|(_, h, m)| (h.len() + m.len()) as u64).sum();
        let mut group = c.benchmark_group(format!("insert_scan_{name}"));
        group.sample_size(20);
        for &voxel in voxels {
            // Clearing the whole 30 m (the benchmark), and the default clearing range.
            for (clear, label) in [(30.0, "clear30m"), (MapConfig::default().clear_range_m, "default")] {
                let cfg = MapConfig {
                    tuning: MapTuning { voxel_size_m: voxel, ..MapTuning::default() },
                    clear_range_m: clear,
                    sensor: sensor_of(&pattern),
                    ..MapConfig::default()
                };
                // Steady state: the map already holds this neighbourhood (misses reach the lower
                // clamp after five scans).
                let mut map = OccupancyMap::new(cfg).unwrap();
                for _ in 0..8 {
                    map.insert_scan(&origin, &hits, &misses).unwrap();
                }
                let stats = map.insert_scan(&origin, &hits, &misses).unwrap();
                eprintln!(
                    "{name} @ {voxel} m, {label}: {} DDA visits, {} voxels changed per steady scan",
                    stats.voxel_visits, stats.voxels_updated
                );
                group.throughput(Throughput::Elements(rays));
                group.bench_function(format!("steady_{voxel}m_{label}"), |b| {
                    b.iter(|| black_box(map.insert_scan(&origin, &hits, &misses).unwrap()))
                });
                group.throughput(Throughput::Elements(flight_rays));
                group.bench_function(format!("flight_{}_scans_{voxel}m_{label}", flight.len()), |b| {
                    b.iter_batched(
                        || OccupancyMap::new(cfg).unwrap(),
                        |mut m| {
                            for (o, h, ms) in &flight {
                                m.insert_scan(o, h, ms).unwrap();
                            }
                            m
                        },
                        BatchSize::LargeInput,
                    )
                });
            }
        }
        group.finish();
    }
}

fn distance(c: &mut Criterion) {
    let world = forest();
    let origin = Point3::new(0.0, 0.0, 2.0);
    let pattern = LidarPattern::vlp16();
    let sensor = sensor_of(&pattern);
    let (hits, _) = pattern.scan(&world, &origin);
    let mut group = c.benchmark_group("distance");
    group.bench_function("scan_tree_build_16x360", |b| {
        b.iter(|| black_box(ScanDistanceField::new(&origin, &hits, &sensor, 30.0).unwrap()))
    });
    let field = ScanDistanceField::new(&origin, &hits, &sensor, 30.0).unwrap();
    let queries: Vec<Point3<f64>> = (0..64)
        .map(|i| origin + nalgebra::Vector3::new((i as f64 * 0.7).sin(), (i as f64 * 1.3).cos(), 0.2))
        .collect();
    group.bench_function("scan_query", |b| {
        let mut i = 0;
        b.iter(|| {
            i = (i + 1) % queries.len();
            black_box(field.distance(&queries[i], 30.0).unwrap())
        })
    });
    for voxel in [0.2, 0.1] {
        let mut map = OccupancyMap::new(MapConfig {
            tuning: MapTuning { voxel_size_m: voxel, ..MapTuning::default() },
            sensor,
            ..MapConfig::default()
        })
        .unwrap();
        for k in 0..10 {
            let o = origin + nalgebra::Vector3::new(5.0 * k as f64, 0.0, 0.0);
            let (h, m) = pattern.scan(&world, &o);
            map.insert_scan(&o, &h, &m).unwrap();
        }
        group.bench_function(format!("map_query_{voxel}m"), |b| {
            let mut i = 0;
            b.iter(|| {
                i = (i + 1) % queries.len();
                black_box(map.obstacle_distance(&queries[i], 30.0).unwrap())
            })
        });
        // High above the forest: nothing within several chunks.
        let high = Point3::new(20.0, 0.0, 25.0);
        group.bench_function(format!("map_query_far_{voxel}m"), |b| {
            b.iter(|| black_box(map.obstacle_distance(&high, 30.0).unwrap()))
        });
    }
    group.finish();
}

/// The unknown-space distance of the `known_free` bound: a +-45 degree 32 x 360 LiDAR flown
/// 20 scans along a forest path, queried around the path with the limit the navigation loop
/// passes (the sensed-surface bound there), under each carving rule.
fn uncarved(c: &mut Criterion) {
    let world = forest();
    let pattern = LidarPattern {
        beams: 32,
        azimuths: 360,
        min_elevation_rad: -45f64.to_radians(),
        max_elevation_rad: 45f64.to_radians(),
        range_m: 30.0,
    };
    let sensor = sensor_of(&pattern);
    let mut map = OccupancyMap::new(MapConfig { sensor, ..MapConfig::default() }).unwrap();
    let path: Vec<Point3<f64>> =
        (0..20).map(|k| Point3::new(0.5 * k as f64, 0.0, 2.0)).filter(|o| world.distance(o) > 0.5).collect();
    for o in &path {
        let (h, m) = pattern.scan(&world, o);
        map.insert_scan(o, &h, &m).unwrap();
    }
    let queries: Vec<(Point3<f64>, f64)> = (0..64)
        .map(|i| {
            let q = path[i % path.len()]
                + nalgebra::Vector3::new(
                    (i as f64 * 0.7).sin(),
                    (i as f64 * 1.3).cos(),
                    0.3 * (i as f64).sin(),
                );
            (q, map.obstacle_distance(&q, 30.0).unwrap().distance_m.max(0.05))
        })
        .collect();
    let mut group = c.benchmark_group("uncarved");
    for carving in [Carving::Crossed, Carving::NeverHit, Carving::NeverHitEroded] {
        group.bench_function(format!("query_{carving:?}"), |b| {
            let mut i = 0;
            b.iter(|| {
                i = (i + 1) % queries.len();
                let (q, limit) = &queries[i];
                black_box(map.uncarved_distance(q, *limit, carving).unwrap())
            })
        });
    }
    group.finish();
}

fn planning(c: &mut Criterion) {
    let world = forest();
    let start = Point3::new(0.0, 0.0, 2.0);
    let goal = Point3::new(50.0, 0.0, 2.0);
    let pattern = LidarPattern::vlp16();
    let mut group = c.benchmark_group("astar_50m_forest");
    group.sample_size(20);
    for voxel in [0.2, 0.1] {
        let mut map = OccupancyMap::new(MapConfig {
            tuning: MapTuning { voxel_size_m: voxel, ..MapTuning::default() },
            sensor: sensor_of(&pattern),
            ..MapConfig::default()
        })
        .unwrap();
        for k in 0..=25 {
            let o = start + (goal - start) * (k as f64 / 25.0);
            let (h, m) = pattern.scan(&world, &o);
            map.insert_scan(&o, &h, &m).unwrap();
        }
        let mut planner = Planner::new(PlannerConfig::default()).unwrap();
        let plan = planner.plan(&map, &start, &goal).unwrap();
        eprintln!(
            "{voxel} m: status {:?}, {} expansions, raw {} points / {:.1} m, shortcut {} points / {:.1} m",
            plan.status,
            plan.expansions,
            plan.raw_path.len(),
            hamnav_governor::path_length_m(&plan.raw_path),
            plan.path.len(),
            hamnav_governor::path_length_m(&plan.path)
        );
        group.bench_function(format!("plan_{voxel}m"), |b| {
            b.iter(|| black_box(planner.plan(&map, &start, &goal).unwrap()))
        });
    }
    group.finish();
}

fn governor(c: &mut Criterion) {
    let path: Vec<Point3<f64>> =
        (0..20).map(|i| Point3::new(i as f64 * 2.5, (i as f64).sin(), 2.0)).collect();
    let mut gov = Governor::new(GovernorConfig::default(), path[0], Matrix3::identity()).unwrap();
    c.bench_function("governor_step_20_segments", |b| {
        b.iter(|| {
            let s = gov.step(black_box(&path), 0.5, 0.002).unwrap();
            if s.status == hamnav_governor::GovernorStatus::PathEndInReach {
                gov.set_position(path[0]).unwrap();
            }
            black_box(s)
        })
    });
}

criterion_group!(benches, insertion, distance, uncarved, planning, governor);
criterion_main!(benches);
