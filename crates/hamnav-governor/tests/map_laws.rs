//! Laws of the occupancy map: 3D DDA against exact and dense-sampling references, log-odds
//! updates with per-scan deduplication and clamping, ray clearing, bounds, and incremental
//! inflation against a from-scratch recomputation.

use std::cell::Cell;
use std::collections::{BTreeSet, HashMap};

use hamnav_governor::{
    Aabb, Carving, LidarPattern, MapConfig, MapTuning, OccupancyMap, SyntheticForest, VoxelIndex, VoxelState,
    segment_voxels,
};
use nalgebra::{Point3, Vector3};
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

fn point(extent: f64) -> impl Strategy<Value = Point3<f64>> {
    (-extent..extent, -extent..extent, -extent..extent).prop_map(|(x, y, z)| Point3::new(x, y, z))
}

/// Length of the part of segment a -> b inside voxel v (exact slab clipping), metres.
fn overlap(a: &Point3<f64>, b: &Point3<f64>, v: VoxelIndex, s: f64) -> f64 {
    let lo = Point3::new(v[0] as f64 * s, v[1] as f64 * s, v[2] as f64 * s);
    let hi = lo + Vector3::repeat(s);
    match Aabb::new(lo, hi).clip_segment(a, b) {
        Some((t0, t1)) => (t1 - t0) * (b - a).norm(),
        None => -1.0,
    }
}

#[test]
fn dda_visits_exactly_the_voxels_the_segment_crosses() {
    run(300, (point(3.0), point(3.0), prop_oneof![Just(0.1), Just(0.2), Just(0.37)]), |(a, b, s)| {
        let visited = segment_voxels(&a, &b, s);
        let set: BTreeSet<VoxelIndex> = visited.iter().copied().collect();
        prop_assert_eq!(set.len(), visited.len(), "a voxel was visited twice");
        // Consecutive voxels share a face.
        for w in visited.windows(2) {
            let d: i32 = (0..3).map(|k| (w[1][k] - w[0][k]).abs()).sum();
            prop_assert_eq!(d, 1);
        }
        prop_assert_eq!(
            visited[0],
            [(a.x / s).floor() as i32, (a.y / s).floor() as i32, (a.z / s).floor() as i32]
        );
        // Dense sampling reference: every sampled voxel is visited.
        let n = (((b - a).norm() / s) * 200.0).ceil() as usize + 2;
        for i in 0..=n {
            let p = a + (b - a) * (i as f64 / n as f64);
            let v = [(p.x / s).floor() as i32, (p.y / s).floor() as i32, (p.z / s).floor() as i32];
            prop_assert!(set.contains(&v), "sampled voxel {:?} not visited", v);
        }
        // Exact reference: every voxel the segment crosses over a non-negligible length is visited,
        // and every visited voxel is touched by the segment.
        let lo: Vec<i32> = (0..3).map(|k| (a[k].min(b[k]) / s).floor() as i32 - 1).collect();
        let hi: Vec<i32> = (0..3).map(|k| (a[k].max(b[k]) / s).floor() as i32 + 1).collect();
        for x in lo[0]..=hi[0] {
            for y in lo[1]..=hi[1] {
                for z in lo[2]..=hi[2] {
                    let v = [x, y, z];
                    let len = overlap(&a, &b, v, s);
                    if len > 1e-9 * s {
                        prop_assert!(set.contains(&v), "crossed voxel {:?} (length {}) not visited", v, len);
                    }
                    if set.contains(&v) {
                        prop_assert!(len >= -1e-12, "visited voxel {:?} is not touched", v);
                    }
                }
            }
        }
        Ok(())
    });
}

/// Rays in these tests are up to 14 m long and cleared in full (the default clearing range is
/// 10 m; `clear_range_m` has its own test).
fn small_config(s: f64) -> MapConfig {
    MapConfig {
        tuning: MapTuning { voxel_size_m: s, inflation_margin_m: 0.1, ..MapTuning::default() },
        robot_radius_m: 0.2,
        clear_range_m: 30.0,
        ..MapConfig::default()
    }
}

#[test]
fn a_ray_frees_the_voxels_it_crosses_and_marks_its_end() {
    run(100, (point(4.0), point(4.0)), |(o, p)| {
        prop_assume!((p - o).norm() > 0.05);
        let mut map = OccupancyMap::new(small_config(0.2)).unwrap();
        let stats = map.insert_scan(&o, &[p], &[]).unwrap();
        prop_assert_eq!(stats.hits, 1);
        let ray = segment_voxels(&o, &p, 0.2);
        let end = map.voxel_index(&p).unwrap();
        prop_assert_eq!(map.state_at(end), VoxelState::Occupied);
        for v in &ray[..ray.len() - 1] {
            if *v != end {
                prop_assert_eq!(map.state_at(*v), VoxelState::Free);
                prop_assert!((map.log_odds_at(*v).unwrap() - (-0.375)).abs() < 1e-6);
            }
        }
        prop_assert_eq!(stats.voxels_updated, ray.len().max(1) - usize::from(*ray.last().unwrap() != end));
        // Nothing else was touched.
        let occupied = map.occupied_voxels();
        prop_assert_eq!(occupied, vec![end]);
        Ok(())
    });
}

#[test]
fn each_voxel_is_updated_once_per_scan_and_hits_win() {
    let mut map = OccupancyMap::new(small_config(0.2)).unwrap();
    let o = Point3::new(0.1, 0.1, 0.1);
    // 100 rays along nearly the same line: the shared voxels get one miss each.
    let hits: Vec<Point3<f64>> = (0..100).map(|i| Point3::new(3.05, 0.1 + 1e-4 * i as f64, 0.1)).collect();
    // And a ray passing through the hit voxel of the others, in the same scan.
    let through = [Point3::new(5.05, 0.1, 0.1)];
    let all: Vec<Point3<f64>> = hits.iter().chain(through.iter()).copied().collect();
    map.insert_scan(&o, &all, &[]).unwrap();
    let mid = map.voxel_index(&Point3::new(1.5, 0.1, 0.1)).unwrap();
    assert!((map.log_odds_at(mid).unwrap() + 0.375).abs() < 1e-6);
    let end = map.voxel_index(&hits[0]).unwrap();
    assert!((map.log_odds_at(end).unwrap() - 0.875).abs() < 1e-6, "hit must win over miss");
    // Clamping.
    for _ in 0..20 {
        map.insert_scan(&o, &hits[..1], &[]).unwrap();
    }
    assert!((map.log_odds_at(end).unwrap() - 3.5).abs() < 1e-6);
    assert!((map.log_odds_at(mid).unwrap() + 2.0).abs() < 1e-6);
    // Enough misses free a voxel again.
    let beyond = [Point3::new(6.05, 0.1, 0.1)];
    let mut n = 0;
    while map.state_at(end) == VoxelState::Occupied {
        map.insert_scan(&o, &beyond, &[]).unwrap();
        n += 1;
        assert!(n < 100);
    }
    assert_eq!(n, 10, "3.5 / 0.375 -> 10 misses");
    assert!(!map.occupied_voxels().contains(&end));
}

#[test]
fn no_return_rays_clear_up_to_the_configured_range() {
    let cfg = MapConfig {
        tuning: MapTuning { no_return_clear_range_m: 5.0, ..small_config(0.2).tuning },
        ..small_config(0.2)
    };
    let mut map = OccupancyMap::new(cfg).unwrap();
    let o = Point3::new(0.1, 0.1, 0.1);
    let far = Point3::new(30.1, 0.1, 0.1);
    let stats = map.insert_scan(&o, &[], &[far]).unwrap();
    assert_eq!(stats.clearing_rays, 1);
    assert_eq!(map.state(&Point3::new(4.9, 0.1, 0.1)), VoxelState::Free);
    assert_eq!(map.state(&Point3::new(5.3, 0.1, 0.1)), VoxelState::Unknown);
    assert_eq!(map.occupied_count(), 0);
    // Returns beyond max range mark nothing and clear the same way.
    let cfg = MapConfig {
        tuning: MapTuning { no_return_clear_range_m: 30.0, ..small_config(0.2).tuning },
        max_range_m: 10.0,
        ..small_config(0.2)
    };
    let mut map = OccupancyMap::new(cfg).unwrap();
    map.insert_scan(&o, &[Point3::new(20.1, 0.1, 0.1)], &[]).unwrap();
    assert_eq!(map.occupied_count(), 0);
    assert_eq!(map.state(&Point3::new(9.9, 0.1, 0.1)), VoxelState::Free);
    assert_eq!(map.state(&Point3::new(10.3, 0.1, 0.1)), VoxelState::Unknown);
    // Non-finite points are skipped and counted.
    let stats = map
        .insert_scan(&o, &[Point3::new(f64::NAN, 0.0, 0.0)], &[Point3::new(0.0, f64::INFINITY, 0.0)])
        .unwrap();
    assert_eq!(stats.skipped, 2);
}

#[test]
fn nothing_outside_the_bounds_is_mapped() {
    let bounds = Aabb::new(Point3::new(-2.0, -2.0, -2.0), Point3::new(2.0, 2.0, 2.0));
    let cfg = MapConfig { bounds: Some(bounds), ..small_config(0.2) };
    let mut map = OccupancyMap::new(cfg).unwrap();
    let o = Point3::new(0.1, 0.1, 0.1);
    let (hits, misses) =
        LidarPattern::vlp16().scan(&SyntheticForest { ground: true, ..Default::default() }, &o);
    let mut pts = hits.clone();
    pts.push(Point3::new(1.05, 1.05, 1.05));
    map.insert_scan(&Point3::new(5.0, 0.1, 0.1), &pts, &misses).unwrap();
    map.insert_scan(&o, &pts, &misses).unwrap();
    for v in map.occupied_voxels() {
        assert!(bounds.contains(&map.voxel_center(v)), "{v:?} outside bounds");
    }
    assert_eq!(map.state(&Point3::new(1.05, 1.05, 1.05)), VoxelState::Occupied);
    assert_eq!(map.state(&Point3::new(2.5, 0.1, 0.1)), VoxelState::Unknown);
}

/// Inflation counts recomputed from scratch from the occupied voxels and the definition alone
/// (not the map's kernel): voxel `w` counts every occupied voxel `v` whose centre lies within
/// `robot_radius_m + inflation_margin_m` of `w`'s centre, centres `(i + 1/2) s` compared in
/// metres over a box of voxels around each `v` that is wider than the radius.
fn brute_inflation(map: &OccupancyMap) -> HashMap<VoxelIndex, u16> {
    let cfg = map.config();
    let s = cfg.tuning.voxel_size_m;
    let r = cfg.robot_radius_m + cfg.tuning.inflation_margin_m;
    let reach = (r / s).ceil() as i32 + 1;
    let centre =
        |v: [i32; 3]| Point3::new((v[0] as f64 + 0.5) * s, (v[1] as f64 + 0.5) * s, (v[2] as f64 + 0.5) * s);
    let mut counts = HashMap::new();
    for v in map.occupied_voxels() {
        let cv = centre(v);
        for x in v[0] - reach..=v[0] + reach {
            for y in v[1] - reach..=v[1] + reach {
                for z in v[2] - reach..=v[2] + reach {
                    // The closed ball: a centre at exactly the radius (e.g. radius = voxel
                    // size) is within it, whatever the rounding of the centres.
                    if (centre([x, y, z]) - cv).norm() <= r * (1.0 + 1e-9) {
                        *counts.entry([x, y, z]).or_insert(0u16) += 1;
                    }
                }
            }
        }
    }
    counts
}

#[test]
fn incremental_inflation_equals_recomputation() {
    run(12, (0u64..1000, 0.1..0.4f64), |(seed, radius)| {
        let world = SyntheticForest::random(seed, (-6.0, 6.0), (-6.0, 6.0), 0.08, &[Point3::origin()], 1.0);
        let cfg = MapConfig { robot_radius_m: radius, ..small_config(0.2) };
        let mut map = OccupancyMap::new(cfg).unwrap();
        let lidar = LidarPattern { range_m: 10.0, azimuths: 180, beams: 8, ..LidarPattern::vlp16() };
        let mut freed = 0;
        for (i, o) in [Point3::new(0.0, 0.0, 1.5), Point3::new(2.0, 1.0, 2.5), Point3::new(-1.0, 2.0, 1.0)]
            .iter()
            .enumerate()
        {
            let (hits, misses) = lidar.scan(&world, o);
            // A few spurious returns that later scans clear.
            let mut hits = hits;
            if i == 0 {
                hits.push(Point3::new(1.0, 0.2, 1.5));
            }
            freed += map.insert_scan(o, &hits, &misses).unwrap().newly_freed;
        }
        // A spurious return in the clearing around the first origin (one hit), then three
        // scans whose only ray passes through it without a return: it is freed again, so the
        // decrements of inflation are exercised too.
        let o = Point3::new(0.0, 0.0, 1.5);
        let ghost = Point3::new(0.6, 0.2, 1.5);
        map.insert_scan(&o, &[ghost], &[]).unwrap();
        prop_assert_eq!(map.state(&ghost), VoxelState::Occupied);
        for _ in 0..3 {
            freed += map.insert_scan(&o, &[], &[o + (ghost - o) * 10.0]).unwrap().newly_freed;
        }
        prop_assert!(map.state(&ghost) != VoxelState::Occupied && freed > 0, "the ghost was not freed");
        let brute = brute_inflation(&map);
        for (v, &n) in &brute {
            prop_assert_eq!(map.inflation_count_at(*v), n, "voxel {:?}", v);
        }
        // And nothing is inflated that should not be.
        let occupied = map.occupied_voxels();
        if let (Some(lo), Some(hi)) = (occupied.first(), occupied.last()) {
            for x in (lo[0] - 3)..=(hi[0] + 3) {
                for y in [-40, -20, 0, 20, 40] {
                    for z in -3..20 {
                        let v = [x, y, z];
                        prop_assert_eq!(map.inflation_count_at(v), brute.get(&v).copied().unwrap_or(0));
                    }
                }
            }
        }
        Ok(())
    });
}

#[test]
fn spurious_returns_are_cleared_and_deflated() {
    let mut map = OccupancyMap::new(small_config(0.2)).unwrap();
    let o = Point3::new(0.1, 0.1, 0.1);
    let ghost = Point3::new(2.05, 0.1, 0.1);
    map.insert_scan(&o, &[ghost], &[]).unwrap();
    let gv = map.voxel_index(&ghost).unwrap();
    assert!(map.is_inflated_at([gv[0] - 1, gv[1], gv[2]]));
    let d = map.obstacle_distance(&o, 10.0).unwrap();
    assert!(d.distance_m < 2.0 && d.nearest_point.is_some());
    // 0.875 of one hit takes three misses of 0.375.
    let mut freed = 0;
    for i in 0..3 {
        assert_eq!(map.occupied_count(), 1, "after {i} misses");
        freed += map.insert_scan(&o, &[], &[Point3::new(10.0, 0.1, 0.1)]).unwrap().newly_freed;
    }
    assert_eq!(freed, 1);
    assert_eq!(map.occupied_count(), 0);
    assert!(!map.is_inflated_at([gv[0] - 1, gv[1], gv[2]]));
    assert!(brute_inflation(&map).is_empty());
    // The distance index forgot it too.
    let d = map.obstacle_distance(&o, 10.0).unwrap();
    assert_eq!(d.distance_m, 10.0);
    assert!(d.nearest_point.is_none());
}

#[test]
fn bad_map_parameters_are_errors_naming_the_field() {
    for (cfg, field) in [
        (
            MapConfig {
                tuning: MapTuning { voxel_size_m: 0.0, ..MapTuning::default() },
                ..Default::default()
            },
            "voxel_size_m",
        ),
        (
            MapConfig {
                tuning: MapTuning { voxel_size_m: f64::NAN, ..MapTuning::default() },
                ..Default::default()
            },
            "voxel_size_m",
        ),
        (
            MapConfig {
                tuning: MapTuning { log_odds_hit: -0.1, ..MapTuning::default() },
                ..Default::default()
            },
            "log_odds_hit",
        ),
        (
            MapConfig {
                tuning: MapTuning { log_odds_miss: 0.1, ..MapTuning::default() },
                ..Default::default()
            },
            "log_odds_miss",
        ),
        (
            MapConfig {
                tuning: MapTuning { log_odds_max: 100.0, ..MapTuning::default() },
                ..Default::default()
            },
            "log_odds_max",
        ),
        (MapConfig { max_range_m: 0.0, ..Default::default() }, "max_range_m"),
        (MapConfig { robot_radius_m: -1.0, ..Default::default() }, "robot_radius_m"),
        (
            MapConfig {
                bounds: Some(Aabb::new(Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, -1.0, 1.0))),
                ..Default::default()
            },
            "bounds.max_m",
        ),
    ] {
        let e = OccupancyMap::new(cfg).unwrap_err();
        assert!(e.to_string().contains(field), "{e}");
    }
    // Sizes the voxel makes of the other lengths are refused before anything is allocated,
    // with what they would make and the limit.
    for (cfg, made) in [
        (
            MapConfig {
                tuning: MapTuning { voxel_size_m: 1e-4, ..MapTuning::default() },
                ..Default::default()
            },
            "an inflation kernel of about",
        ),
        (
            MapConfig {
                tuning: MapTuning { voxel_size_m: 0.05, inflation_margin_m: 100.0, ..MapTuning::default() },
                ..Default::default()
            },
            "an inflation kernel",
        ),
        (MapConfig { max_range_m: 1e5, ..Default::default() }, "rays of"),
        (
            MapConfig {
                bounds: Some(Aabb::new(Point3::new(0.0, 0.0, 0.0), Point3::new(1e9, 1.0, 1.0))),
                ..Default::default()
            },
            "map bounds",
        ),
    ] {
        let e = OccupancyMap::new(cfg).unwrap_err().to_string();
        assert!(e.contains("`voxel_size_m` = ") && e.contains(made) && e.contains("at most"), "{e}");
    }
    let mut map = OccupancyMap::new(MapConfig::default()).unwrap();
    let e = map.insert_scan(&Point3::new(f64::NAN, 0.0, 0.0), &[], &[]).unwrap_err();
    assert!(e.to_string().contains("origin.x"), "{e}");
}

#[test]
fn a_forest_scan_maps_trunks_and_ground() {
    let world = SyntheticForest::random(7, (-20.0, 20.0), (-20.0, 20.0), 0.03, &[Point3::origin()], 2.0);
    let mut map = OccupancyMap::new(MapConfig::default()).unwrap();
    let o = Point3::new(0.0, 0.0, 2.0);
    let (hits, misses) = LidarPattern::vlp16().scan(&world, &o);
    let stats = map.insert_scan(&o, &hits, &misses).unwrap();
    assert_eq!(stats.hits, hits.len());
    // Every return's voxel is occupied; the sensor's own voxel is free.
    for h in &hits {
        assert_eq!(map.state(h), VoxelState::Occupied, "{h}");
    }
    assert_eq!(map.state(&o), VoxelState::Free);
    assert!(map.memory_bytes() > 0 && map.chunk_count() > 0);
}

/// The update rules of `insert_scan` written out literally (no bounds): the voxel of every
/// return within `max_range_m` gets one hit; every voxel the walks cross gets one miss, unless
/// it got a hit in the same scan; walks end at the return (excluded) when it lies within
/// `clear_range_m`, else at `clear_range_m` (included); rays without a return and returns
/// beyond `max_range_m` walk `min(no_return_clear_range_m, clear_range_m, max_range_m)`. Log-odds
/// in 1/16 steps, clamped. Returns the voxels whose log-odds changed.
struct Reference {
    q: HashMap<VoxelIndex, i32>,
    hit: i32,
    miss: i32,
    min: i32,
    max: i32,
}

impl Reference {
    fn new(cfg: &MapConfig) -> Self {
        let q = |v: f32| (v * 16.0).round() as i32;
        Self {
            q: HashMap::new(),
            hit: q(cfg.tuning.log_odds_hit),
            miss: q(cfg.tuning.log_odds_miss),
            min: q(cfg.tuning.log_odds_min),
            max: q(cfg.tuning.log_odds_max),
        }
    }

    fn insert(
        &mut self,
        cfg: &MapConfig,
        o: &Point3<f64>,
        hits: &[Point3<f64>],
        no_returns: &[Point3<f64>],
    ) -> usize {
        let s = cfg.tuning.voxel_size_m;
        let vox =
            |p: &Point3<f64>| [(p.x / s).floor() as i32, (p.y / s).floor() as i32, (p.z / s).floor() as i32];
        let clear = cfg.clear_range_m.min(cfg.max_range_m);
        let no_return = cfg.tuning.no_return_clear_range_m.min(clear);
        let mut hit_set = BTreeSet::new();
        let mut miss_set = BTreeSet::new();
        let mut walk = |a: &Point3<f64>, b: &Point3<f64>, include_last: bool| {
            let w = segment_voxels(a, b, s);
            let n = if include_last { w.len() } else { w.len().saturating_sub(1) };
            miss_set.extend(w[..n].iter().copied());
        };
        for p in hits.iter().filter(|p| p.iter().all(|c| c.is_finite())) {
            let d = p - o;
            let range = d.norm();
            if range <= 0.0 {
                continue;
            }
            if range > cfg.max_range_m {
                if no_return > 0.0 {
                    walk(o, &(o + d * (no_return / range)), true);
                }
                continue;
            }
            hit_set.insert(vox(p));
            let sc = clear / range;
            if sc >= 1.0 {
                walk(o, p, false);
            } else if sc > 0.0 {
                walk(o, &(o + d * sc), true);
            }
        }
        if no_return > 0.0 {
            for p in no_returns.iter().filter(|p| p.iter().all(|c| c.is_finite())) {
                let d = p - o;
                let len = d.norm();
                if len > 0.0 {
                    let d = d * (no_return / len);
                    walk(o, &(o + d), true);
                }
            }
        }
        let mut changed = 0;
        for v in &hit_set {
            let old = self.q.get(v).copied();
            let new = (old.unwrap_or(0) + self.hit).min(self.max);
            changed += usize::from(old != Some(new));
            self.q.insert(*v, new);
        }
        for v in miss_set.difference(&hit_set) {
            let old = self.q.get(v).copied();
            let new = (old.unwrap_or(0) + self.miss).max(self.min);
            changed += usize::from(old != Some(new));
            self.q.insert(*v, new);
        }
        changed
    }

    fn occupied(&self, threshold: f32) -> Vec<VoxelIndex> {
        let t = (threshold * 16.0).round() as i32;
        let mut v: Vec<VoxelIndex> = self.q.iter().filter(|(_, q)| **q > t).map(|(v, _)| *v).collect();
        v.sort_unstable();
        v
    }
}

#[test]
fn the_map_follows_the_update_rules_exactly() {
    // Forest scans from a moving sensor (some from the same place, as in a hover), spurious and
    // out-of-range returns, NaN points; clearing ranges shorter and longer than the returns.
    run(
        16,
        (0u64..1000, prop_oneof![Just(0.2), Just(0.37)], prop_oneof![Just(2.5), Just(6.0), Just(40.0)]),
        |(seed, s, clear)| {
            let world = SyntheticForest::random(
                seed,
                (-8.0, 8.0),
                (-8.0, 8.0),
                0.06,
                &[Point3::new(0.0, 0.0, 1.5)],
                1.0,
            );
            let cfg = MapConfig {
                tuning: MapTuning { voxel_size_m: s, no_return_clear_range_m: 7.0, ..small_config(s).tuning },
                max_range_m: 9.0,
                clear_range_m: clear,
                ..small_config(s)
            };
            let mut map = OccupancyMap::new(cfg).unwrap();
            let mut reference = Reference::new(&cfg);
            let lidar = LidarPattern { range_m: 12.0, azimuths: 120, beams: 8, ..LidarPattern::vlp16() };
            let origins = [
                Point3::new(0.0, 0.0, 1.5),
                Point3::new(0.0, 0.0, 1.5),
                Point3::new(0.7, -0.3, 1.6),
                Point3::new(1.9, 0.4, 2.2),
                Point3::new(1.9, 0.4, 2.2),
                Point3::new(-1.2, 1.1, 1.2),
            ];
            for (i, o) in origins.iter().enumerate() {
                let (mut hits, misses) = lidar.scan(&world, o);
                hits.push(o + Vector3::new(1.3, 0.4 * i as f64, 0.1));
                hits.push(Point3::new(f64::NAN, 0.0, 0.0));
                let stats = map.insert_scan(o, &hits, &misses).unwrap();
                let changed = reference.insert(&cfg, o, &hits, &misses);
                prop_assert_eq!(stats.voxels_updated, changed, "scan {}", i);
                prop_assert_eq!(
                    map.occupied_voxels(),
                    reference.occupied(cfg.tuning.occupied_threshold),
                    "scan {}",
                    i
                );
            }
            for (v, q) in &reference.q {
                prop_assert_eq!(map.log_odds_at(*v), Some(*q as f32 / 16.0), "voxel {:?}", v);
            }
            // Nothing else was observed.
            let (lo, hi) = (
                map.voxel_index(&Point3::new(-13.0, -13.0, -1.0)).unwrap(),
                map.voxel_index(&Point3::new(13.0, 13.0, 6.0)).unwrap(),
            );
            let mut known = 0;
            for x in lo[0]..=hi[0] {
                for y in lo[1]..=hi[1] {
                    for z in lo[2]..=hi[2] {
                        known += usize::from(map.log_odds_at([x, y, z]).is_some());
                    }
                }
            }
            prop_assert_eq!(known, reference.q.len());
            // Inflation still equals a recomputation.
            for (v, n) in brute_inflation(&map) {
                prop_assert_eq!(map.inflation_count_at(v), n, "voxel {:?}", v);
            }
            Ok(())
        },
    );
}

#[test]
fn clearing_stops_at_the_clearing_range_and_farther_returns_still_mark() {
    let cfg = MapConfig {
        tuning: MapTuning { no_return_clear_range_m: 30.0, ..small_config(0.2).tuning },
        clear_range_m: 5.0,
        max_range_m: 20.0,
        ..small_config(0.2)
    };
    let o = Point3::new(0.1, 0.1, 0.1);
    let mut map = OccupancyMap::new(cfg).unwrap();
    // A return at 8 m: cleared up to 5 m, unknown from 5 m to the return, the return occupied.
    let far = Point3::new(8.05, 0.1, 0.1);
    let stats = map.insert_scan(&o, &[far], &[]).unwrap();
    assert_eq!((stats.hits, stats.clearing_rays, stats.newly_occupied), (1, 0, 1));
    assert_eq!(map.state(&Point3::new(4.9, 0.1, 0.1)), VoxelState::Free);
    assert_eq!(map.state(&Point3::new(5.3, 0.1, 0.1)), VoxelState::Unknown);
    assert_eq!(map.state(&Point3::new(7.9, 0.1, 0.1)), VoxelState::Unknown);
    assert_eq!(map.state(&far), VoxelState::Occupied);
    // A return within range clears its whole ray and marks its voxel.
    let near = Point3::new(0.1, 3.05, 0.1);
    map.insert_scan(&o, &[near], &[]).unwrap();
    assert_eq!(map.state(&Point3::new(0.1, 2.9, 0.1)), VoxelState::Free);
    assert_eq!(map.state(&near), VoxelState::Occupied);
    // A ray without a return clears min(no_return_clear_range_m, clear_range_m).
    map.insert_scan(&o, &[], &[Point3::new(0.1, 0.1, 25.0)]).unwrap();
    assert_eq!(map.state(&Point3::new(0.1, 0.1, 4.9)), VoxelState::Free);
    assert_eq!(map.state(&Point3::new(0.1, 0.1, 5.3)), VoxelState::Unknown);
    // A stale occupied voxel beyond the clearing range stays; within it, misses clear it.
    let ghost = Point3::new(6.05, 0.1, 0.1);
    map.set_voxel(map.voxel_index(&ghost).unwrap(), true);
    for _ in 0..20 {
        map.insert_scan(&o, &[far], &[]).unwrap();
    }
    assert_eq!(map.state(&ghost), VoxelState::Occupied);
    let mut near_cfg = cfg;
    near_cfg.clear_range_m = 30.0;
    let mut full = OccupancyMap::new(near_cfg).unwrap();
    full.set_voxel(full.voxel_index(&ghost).unwrap(), true);
    for _ in 0..20 {
        full.insert_scan(&o, &[far], &[]).unwrap();
    }
    assert_eq!(full.state(&ghost), VoxelState::Free);
    // Clearing disabled: only returns are marked.
    let mut none = OccupancyMap::new(MapConfig { clear_range_m: 0.0, ..cfg }).unwrap();
    let stats = none.insert_scan(&o, &[far, near], &[Point3::new(0.1, 0.1, 25.0)]).unwrap();
    assert_eq!((stats.voxels_updated, stats.voxel_visits), (2, 2));
    assert_eq!(none.state(&Point3::new(4.9, 0.1, 0.1)), VoxelState::Unknown);
}

/// The distance from `p` to the nearest unknown voxel box, or to the outside of the map bounds,
/// by brute force over every voxel within `limit_m` (capped at `limit_m`).
fn brute_unknown_distance(map: &OccupancyMap, p: &Point3<f64>, limit_m: f64) -> f64 {
    let s = map.voxel_size_m();
    let n = (limit_m / s).ceil() as i32 + 1;
    let c = map.voxel_index(p).unwrap();
    let mut best = limit_m;
    if let Some(b) = &map.config().bounds {
        for k in 0..3 {
            best = best.min((p[k] - b.min_m[k]).max(0.0)).min((b.max_m[k] - p[k]).max(0.0));
        }
    }
    for dz in -n..=n {
        for dy in -n..=n {
            for dx in -n..=n {
                let v = [c[0] + dx, c[1] + dy, c[2] + dz];
                if map.state_at(v) != VoxelState::Unknown {
                    continue;
                }
                let lo = Point3::new(v[0] as f64 * s, v[1] as f64 * s, v[2] as f64 * s);
                let d2: f64 = (0..3)
                    .map(|k| {
                        let t = (lo[k] - p[k]).max(p[k] - lo[k] - s).max(0.0);
                        t * t
                    })
                    .sum();
                best = best.min(d2.sqrt());
            }
        }
    }
    best
}

#[test]
fn the_unknown_distance_is_the_distance_to_the_nearest_unobserved_voxel() {
    let world = SyntheticForest::random(11, (-12.0, 12.0), (-12.0, 12.0), 0.05, &[Point3::origin()], 2.0);
    let mut map = OccupancyMap::new(MapConfig {
        bounds: Some(Aabb::new(Point3::new(-15.0, -15.0, 0.0), Point3::new(15.0, 15.0, 3.3))),
        ..MapConfig::default()
    })
    .unwrap();
    // An empty map: everything is unknown.
    assert_eq!(map.unknown_distance(&Point3::new(0.3, 0.2, 1.0), 5.0).unwrap().distance_m, 0.0);
    for o in [Point3::new(0.0, 0.0, 1.5), Point3::new(2.0, 1.0, 1.5), Point3::new(4.0, 0.5, 1.4)] {
        let (hits, misses) = LidarPattern::vlp16().scan(&world, &o);
        map.insert_scan(&o, &hits, &misses).unwrap();
    }
    run(200, (point(6.0), prop_oneof![Just(0.5), Just(1.5), Just(4.0)]), |(q, limit)| {
        let q = Point3::new(q.x, q.y, 1.5 + q.z / 6.0);
        let got = map.unknown_distance(&q, limit).unwrap();
        let want = brute_unknown_distance(&map, &q, limit);
        prop_assert!((got.distance_m - want).abs() < 1e-9, "{q}: {} against {want}", got.distance_m);
        prop_assert!(got.distance_m <= limit);
        if let Some(v) = got.nearest_voxel {
            prop_assert_eq!(map.state_at(v), VoxelState::Unknown);
        }
        // Never beyond the bounds' faces (the bottom is the ground's plane here).
        prop_assert!(got.distance_m <= q.z && got.distance_m <= 3.3 - q.z + 1e-12);
        Ok(())
    });
    // Outside the bounds nothing is mapped: just above the top the distance is 0.
    assert_eq!(map.unknown_distance(&Point3::new(0.0, 0.0, 3.5), 2.0).unwrap().distance_m, 0.0);
    assert!(map.unknown_distance(&Point3::new(0.0, 0.0, f64::NAN), 1.0).is_err());
    assert!(map.unknown_distance(&Point3::origin(), 0.0).is_err());
}

#[test]
fn a_free_ball_marks_only_unknown_voxels_inside_it_free() {
    let mut map = OccupancyMap::new(small_config(0.2)).unwrap();
    let c = Point3::new(0.05, -0.1, 1.5);
    let occupied = map.voxel_index(&Point3::new(0.45, -0.1, 1.5)).unwrap();
    map.set_voxel(occupied, true);
    let marked = map.assume_free_ball(&c, 1.0).unwrap();
    assert!(marked > 300, "{marked}");
    // The occupied voxel stays occupied; every voxel whose box lies inside the ball is known;
    // the nearest unknown voxel is at most a voxel diagonal inside the radius.
    assert_eq!(map.state_at(occupied), VoxelState::Occupied);
    let d = map.unknown_distance(&c, 5.0).unwrap().distance_m;
    assert!(d <= 1.0 && d > 1.0 - 0.2 * 3f64.sqrt(), "{d}");
    // (The same distance, computed in voxel units and in metres: rounding apart.)
    assert!((d - brute_unknown_distance(&map, &c, 5.0)).abs() < 1e-12);
    // Free voxels are one miss, so a single return marks them occupied again.
    let v = map.voxel_index(&c).unwrap();
    assert_eq!(map.state_at(v), VoxelState::Free);
    assert!((map.log_odds_at(v).unwrap() - (-0.375)).abs() < 1e-6);
    assert!(map.assume_free_ball(&c, -1.0).is_err());
}

/// The `cluttered/5` case of docs/premises.md, built ray by ray: a box top at z = 1.758 m lies
/// 4.2 cm into the voxel layer 1.6-1.8 m. A scan from above lands returns on it (the layer's
/// voxels turn occupied); then rays grazing the top at z = 1.79 m, which end on a wall 3 m
/// away, cross that layer six times and free it again. Above the top the true distance is
/// 0.252 m; the map's sensed-surface bound and the distance to unknown space
/// (`Carving::Crossed`, premise (V)) both exceed it, while `Carving::NeverHit`, which keeps
/// every voxel a return fell in uncarved, does not.
#[test]
fn a_surface_clipping_a_crossed_voxel_stays_within_the_never_hit_bound() {
    let top_m = 1.758;
    let mut map = OccupancyMap::new(MapConfig::default()).unwrap();
    let above = Point3::new(1.1, 1.1, 2.6);
    let grid: Vec<f64> = (0..=24).map(|i| 0.5 + 0.05 * i as f64).collect();
    let top: Vec<Point3<f64>> =
        grid.iter().flat_map(|&x| grid.iter().map(move |&y| Point3::new(x, y, top_m))).collect();
    map.insert_scan(&above, &top, &[]).unwrap();
    let v = map.voxel_index(&Point3::new(1.1, 1.1, top_m)).unwrap();
    assert_eq!(map.state_at(v), VoxelState::Occupied);
    for _ in 0..6 {
        for &y in &grid {
            let o = Point3::new(-1.0, y, 1.79);
            map.insert_scan(&o, &[Point3::new(4.0, y, 1.79)], &[]).unwrap();
        }
    }
    assert_eq!(map.state_at(v), VoxelState::Free);
    assert!(map.ever_hit_at(v));
    let g = Point3::new(1.1, 1.1, 2.01);
    let truth_m = g.z - top_m;
    let sensed_m = map.obstacle_distance(&g, 5.0).unwrap().distance_m;
    let crossed = map.uncarved_distance(&g, 5.0, Carving::Crossed).unwrap();
    assert_eq!(crossed, map.unknown_distance(&g, 5.0).unwrap());
    let never_hit = map.uncarved_distance(&g, 5.0, Carving::NeverHit).unwrap();
    let eroded = map.uncarved_distance(&g, 5.0, Carving::NeverHitEroded).unwrap();
    // Without the rule the bound is not a lower bound (premise (V) fails here).
    assert!(sensed_m.min(crossed.distance_m) > truth_m + 0.1, "{sensed_m} {crossed:?}");
    // With it, it is: the nearest uncarved voxel is the freed one below `g`, at its box.
    assert!(never_hit.distance_m <= truth_m, "{never_hit:?}");
    assert_eq!(never_hit.nearest_voxel, Some(v));
    assert!((never_hit.distance_m - (g.z - 1.8)).abs() < 1e-9);
    assert!(eroded.distance_m <= never_hit.distance_m);
    // A prior free voxel forgets its returns; a prior obstacle counts as one.
    map.set_voxel(v, false);
    assert!(!map.ever_hit_at(v));
    map.set_voxel(v, true);
    assert!(map.ever_hit_at(v));
}

/// The distance from `p` to the nearest box of a voxel that `carving` leaves uncarved (grown
/// by a voxel on each side for the eroded rule), or to the bounds' faces (moved in by a voxel
/// for the eroded rule), by brute force over every voxel within `limit_m`.
fn brute_uncarved_distance(map: &OccupancyMap, p: &Point3<f64>, limit_m: f64, carving: Carving) -> f64 {
    brute_uncarved(map, p, limit_m, carving, false)
}

/// [`brute_uncarved_distance`], with the occupied voxels that a return fell in counted too when
/// `occupied` is set.
fn brute_uncarved(
    map: &OccupancyMap,
    p: &Point3<f64>,
    limit_m: f64,
    carving: Carving,
    occupied: bool,
) -> f64 {
    let s = map.voxel_size_m();
    let grow = if carving == Carving::NeverHitEroded { 1.0 } else { 0.0 };
    let n = (limit_m / s).ceil() as i32 + 2;
    let c = map.voxel_index(p).unwrap();
    let mut best = limit_m;
    if let Some(b) = &map.config().bounds {
        for k in 0..3 {
            best = best
                .min((p[k] - b.min_m[k] - grow * s).max(0.0))
                .min((b.max_m[k] - p[k] - grow * s).max(0.0));
        }
    }
    for dz in -n..=n {
        for dy in -n..=n {
            for dx in -n..=n {
                let v = [c[0] + dx, c[1] + dy, c[2] + dz];
                // (An occupied voxel is the map bound's: `obstacle_distance` is lower at its box.)
                let uncarved = map.state_at(v) == VoxelState::Unknown
                    || (carving != Carving::Crossed
                        && map.ever_hit_at(v)
                        && (occupied || map.state_at(v) == VoxelState::Free));
                if !uncarved {
                    continue;
                }
                let d2: f64 = (0..3)
                    .map(|k| {
                        let lo = (v[k] as f64 - grow) * s;
                        let hi = (v[k] as f64 + 1.0 + grow) * s;
                        let t = (lo - p[k]).max(p[k] - hi).max(0.0);
                        t * t
                    })
                    .sum();
                best = best.min(d2.sqrt());
            }
        }
    }
    best
}

#[test]
fn the_uncarved_distance_is_the_distance_to_the_nearest_uncarved_voxel() {
    let world = SyntheticForest::random(11, (-12.0, 12.0), (-12.0, 12.0), 0.05, &[Point3::origin()], 2.0);
    let mut map = OccupancyMap::new(MapConfig {
        bounds: Some(Aabb::new(Point3::new(-15.0, -15.0, 0.0), Point3::new(15.0, 15.0, 3.3))),
        ..MapConfig::default()
    })
    .unwrap();
    for o in [Point3::new(0.0, 0.0, 1.5), Point3::new(2.0, 1.0, 1.5), Point3::new(4.0, 0.5, 1.4)] {
        let (hits, misses) = LidarPattern::os1_32().scan(&world, &o);
        map.insert_scan(&o, &hits, &misses).unwrap();
    }
    for carving in [Carving::Crossed, Carving::NeverHit, Carving::NeverHitEroded] {
        run(120, (point(6.0), prop_oneof![Just(0.5), Just(1.5), Just(4.0)]), |(q, limit)| {
            let q = Point3::new(q.x, q.y, 1.5 + q.z / 6.0);
            let got = map.uncarved_distance(&q, limit, carving).unwrap();
            let want = brute_uncarved_distance(&map, &q, limit, carving);
            prop_assert!(
                (got.distance_m - want).abs() < 1e-9,
                "{carving:?} {q}: {} against {want}",
                got.distance_m
            );
            if let Some(v) = got.nearest_voxel {
                prop_assert!(
                    map.state_at(v) == VoxelState::Unknown
                        || (map.ever_hit_at(v) && map.state_at(v) == VoxelState::Free)
                );
            }
            Ok(())
        });
    }
    // Leaving the occupied voxels to the map's bound changes nothing in the minimum of both.
    run(120, (point(6.0), prop_oneof![Just(0.5), Just(1.5), Just(4.0)]), |(q, limit)| {
        let q = Point3::new(q.x, q.y, 1.5 + q.z / 6.0);
        let sensed = map.obstacle_distance(&q, limit).unwrap().distance_m;
        let got = sensed.min(map.uncarved_distance(&q, limit, Carving::NeverHit).unwrap().distance_m);
        let all = sensed.min(brute_uncarved(&map, &q, limit, Carving::NeverHit, true));
        prop_assert!((got - all).abs() < 1e-9, "{q}: {got} against {all}");
        Ok(())
    });
    // The rules are ordered: each counts at least the voxels of the one before.
    run(120, point(6.0), |q| {
        let q = Point3::new(q.x, q.y, 1.5 + q.z / 6.0);
        let d = |c| map.uncarved_distance(&q, 4.0, c).unwrap().distance_m;
        prop_assert!(d(Carving::NeverHitEroded) <= d(Carving::NeverHit));
        prop_assert!(d(Carving::NeverHit) <= d(Carving::Crossed));
        Ok(())
    });
}
