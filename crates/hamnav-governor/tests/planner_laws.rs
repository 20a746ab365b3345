//! Laws of the A* planner: optimal cost (equal to Dijkstra's on the same 26-connected,
//! no-corner-cutting graph, built from the test's own cells rather than the map), collision-free raw and shortcut paths, outcomes as statuses, and
//! bounded search.

use std::cell::Cell;
use std::collections::HashSet;

use hamnav_governor::{
    Aabb, GovernorError, LidarPattern, MapConfig, MapTuning, OccupancyMap, PlanStatus, Planner,
    PlannerConfig, SyntheticForest, UnknownSpace, VoxelIndex, path_clear, path_length_m, segment_clear,
    voxel_traversable,
};
use nalgebra::Point3;
use pathfinding::prelude::dijkstra;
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

const N: [i32; 3] = [12, 10, 4];
const S: f64 = 0.5;

/// The cells of a random grid as the test wrote them, and traversability from them alone
/// (not from the map): inside the grid, no occupied cell within `inflation_cells` voxels
/// (centre to centre) and, when unknown space is blocked, observed.
struct Cells {
    occupied: HashSet<VoxelIndex>,
    observed: HashSet<VoxelIndex>,
    inflation_cells: i32,
}

impl Cells {
    fn traversable(&self, v: VoxelIndex, unknown: UnknownSpace) -> bool {
        let inside = (0..3).all(|k| (0..N[k]).contains(&v[k]));
        let r = self.inflation_cells;
        let mut near_occupied = false;
        for dx in -r..=r {
            for dy in -r..=r {
                for dz in -r..=r {
                    if dx * dx + dy * dy + dz * dz <= r * r
                        && self.occupied.contains(&[v[0] + dx, v[1] + dy, v[2] + dz])
                    {
                        near_occupied = true;
                    }
                }
            }
        }
        inside && !near_occupied && (unknown == UnknownSpace::Free || self.observed.contains(&v))
    }
}

/// A random bounded grid: each voxel occupied with probability `density`, free or unknown
/// otherwise (`known` is the probability that a non-occupied voxel is observed free), inflated
/// by 0 or 1 voxel.
fn random_map(cells: &[u8], density: u8, known: u8, inflate: bool) -> (OccupancyMap, Cells) {
    let bounds = Aabb::new(Point3::origin(), Point3::new(N[0] as f64 * S, N[1] as f64 * S, N[2] as f64 * S));
    let cfg = MapConfig {
        tuning: MapTuning { voxel_size_m: S, inflation_margin_m: 0.0, ..MapTuning::default() },
        robot_radius_m: if inflate { S } else { 0.0 },
        bounds: Some(bounds),
        ..MapConfig::default()
    };
    let mut map = OccupancyMap::new(cfg).unwrap();
    let mut truth =
        Cells { occupied: HashSet::new(), observed: HashSet::new(), inflation_cells: i32::from(inflate) };
    let mut i = 0;
    for z in 0..N[2] {
        for y in 0..N[1] {
            for x in 0..N[0] {
                let c = cells[i % cells.len()];
                i += 1;
                if c < density {
                    map.set_voxel([x, y, z], true);
                    truth.occupied.insert([x, y, z]);
                    truth.observed.insert([x, y, z]);
                } else if c % 100 < known {
                    map.set_voxel([x, y, z], false);
                    truth.observed.insert([x, y, z]);
                }
            }
        }
    }
    (map, truth)
}

fn moves() -> Vec<[i32; 3]> {
    let mut m = Vec::new();
    for dz in -1..=1 {
        for dy in -1..=1 {
            for dx in -1..=1 {
                if (dx, dy, dz) != (0, 0, 0) {
                    m.push([dx, dy, dz]);
                }
            }
        }
    }
    m
}

/// Dijkstra reference with integer costs (1e9 fixed point) on the cells' traversability.
fn reference_cost(cells: &Cells, s: VoxelIndex, g: VoxelIndex, unknown: UnknownSpace) -> Option<f64> {
    let moves = moves();
    let ok = |v: VoxelIndex| cells.traversable(v, unknown);
    let result = dijkstra(
        &s,
        |v: &VoxelIndex| {
            let v = *v;
            moves
                .iter()
                .filter(|o| {
                    // Every voxel of the box spanned by the move must be traversable.
                    let mut all = true;
                    for mask in 1u8..8 {
                        let mut w = v;
                        let mut valid = true;
                        for k in 0..3 {
                            if mask & (1 << k) != 0 {
                                if o[k] == 0 {
                                    valid = false;
                                }
                                w[k] += o[k];
                            }
                        }
                        if valid && !ok(w) {
                            all = false;
                        }
                    }
                    all
                })
                .map(|o| {
                    let n = o.iter().filter(|c| **c != 0).count();
                    let cost = [0u64, 1_000_000_000, 1_414_213_562, 1_732_050_808][n];
                    ([v[0] + o[0], v[1] + o[1], v[2] + o[2]], cost)
                })
                .collect::<Vec<_>>()
        },
        |v| *v == g,
    );
    result.map(|(_, c)| c as f64 * 1e-9 * S)
}

fn center(v: VoxelIndex) -> Point3<f64> {
    Point3::new((v[0] as f64 + 0.5) * S, (v[1] as f64 + 0.5) * S, (v[2] as f64 + 0.5) * S)
}

/// Dense-sampling check that a polyline stays in traversable voxels (of the cells).
fn densely_clear(cells: &Cells, path: &[Point3<f64>], unknown: UnknownSpace) -> bool {
    path.windows(2).all(|w| {
        let n = (((w[1] - w[0]).norm() / S) * 100.0).ceil() as usize + 1;
        (0..=n).all(|i| {
            let p = w[0] + (w[1] - w[0]) * (i as f64 / n as f64);
            let v = [(p.x / S).floor() as i32, (p.y / S).floor() as i32, (p.z / S).floor() as i32];
            cells.traversable(v, unknown)
        })
    })
}

fn grid_case() -> impl Strategy<Value = (Vec<u8>, u8, u8, bool, [i32; 6], bool)> {
    (
        prop::collection::vec(0u8..=255, 480),
        40u8..110,
        0u8..100,
        any::<bool>(),
        [0..N[0], 0..N[1], 0..N[2], 0..N[0], 0..N[1], 0..N[2]],
        any::<bool>(),
    )
}

#[test]
fn astar_cost_equals_dijkstra_and_paths_are_collision_free() {
    let found = Cell::new(0u32);
    run(160, grid_case(), |(cells, density, known, unknown_blocked, sg, inflate)| {
        let unknown = if unknown_blocked { UnknownSpace::Blocked } else { UnknownSpace::Free };
        let (map, truth) = random_map(&cells, density, known, inflate);
        // The map's traversability is the cells' (inside the grid and one voxel around it).
        for x in -1..=N[0] {
            for y in -1..=N[1] {
                for z in -1..=N[2] {
                    let v = [x, y, z];
                    prop_assert_eq!(
                        voxel_traversable(&map, v, unknown),
                        truth.traversable(v, unknown),
                        "{:?}",
                        v
                    );
                }
            }
        }
        let sv = [sg[0], sg[1], sg[2]];
        let gv = [sg[3], sg[4], sg[5]];
        let cfg = PlannerConfig {
            unknown,
            search_margin_m: 100.0,
            start_escape: false,
            ..PlannerConfig::default()
        };
        let mut planner = Planner::new(cfg).unwrap();
        let plan = planner.plan(&map, &center(sv), &center(gv)).unwrap();
        if !truth.traversable(sv, unknown) {
            prop_assert_eq!(plan.status, PlanStatus::StartBlocked);
            return Ok(());
        }
        if !truth.traversable(gv, unknown) {
            prop_assert_eq!(plan.status, PlanStatus::GoalBlocked);
            return Ok(());
        }
        match reference_cost(&truth, sv, gv, unknown) {
            None => prop_assert_eq!(plan.status, PlanStatus::NoPath),
            Some(cost) => {
                found.set(found.get() + 1);
                prop_assert_eq!(plan.status, PlanStatus::Found);
                prop_assert!((plan.cost_m - cost).abs() < 1e-6, "A* {} vs Dijkstra {}", plan.cost_m, cost);
                // The raw path's voxel-centre part has exactly that length.
                let centres = &plan.raw_path[1..plan.raw_path.len() - 1];
                prop_assert!((path_length_m(centres) - cost).abs() < 1e-6);
                for w in centres.windows(2) {
                    let d = w[1] - w[0];
                    prop_assert!(d.amax() <= S + 1e-9 && d.norm() > 0.0, "not 26-adjacent");
                }
                for path in [&plan.raw_path, &plan.path] {
                    prop_assert_eq!(path[0], center(sv));
                    prop_assert_eq!(*path.last().unwrap(), center(gv));
                    prop_assert!(densely_clear(&truth, path, unknown), "path through a blocked voxel");
                    prop_assert!(path_clear(&map, path, unknown), "supercover check failed");
                }
                prop_assert!(path_length_m(&plan.path) <= path_length_m(&plan.raw_path) + 1e-9);
            }
        }
        Ok(())
    });
    assert!(found.get() >= 3, "only {} cases had a path", found.get());
}

#[test]
fn start_escape_leaves_the_inflation_zone() {
    let cfg = MapConfig {
        tuning: MapTuning { voxel_size_m: 0.2, inflation_margin_m: 0.2, ..MapTuning::default() },
        robot_radius_m: 0.3,
        ..MapConfig::default()
    };
    let mut map = OccupancyMap::new(cfg).unwrap();
    // A wall at x = 1 m with the start 0.3 m in front of it.
    for y in -10..10 {
        for z in -10..10 {
            map.set_voxel([5, y, z], true);
        }
    }
    let start = Point3::new(0.75, 0.1, 0.1);
    let goal = Point3::new(-3.0, 0.1, 0.1);
    assert!(map.is_inflated(&start));
    let mut planner = Planner::new(PlannerConfig::default()).unwrap();
    let plan = planner.plan(&map, &start, &goal).unwrap();
    assert_eq!(plan.status, PlanStatus::Found);
    assert!(plan.start_escaped);
    // Once out of the inflation zone the path stays clear.
    let first_clear = plan.path.iter().position(|p| !map.is_inflated(p)).unwrap();
    assert!(path_clear(&map, &plan.path[first_clear..], UnknownSpace::Free));
    let no_escape = PlannerConfig { start_escape: false, ..PlannerConfig::default() };
    let plan = Planner::new(no_escape).unwrap().plan(&map, &start, &goal).unwrap();
    assert_eq!(plan.status, PlanStatus::StartBlocked);
    // Inside the wall itself there is no escape.
    let plan = planner.plan(&map, &Point3::new(1.1, 0.1, 0.1), &goal).unwrap();
    assert_eq!(plan.status, PlanStatus::StartBlocked);
}

#[test]
fn unreachable_goals_end_with_a_status_in_unbounded_unknown_space() {
    let mut map = OccupancyMap::new(MapConfig {
        tuning: MapTuning { voxel_size_m: 0.2, inflation_margin_m: 0.0, ..MapTuning::default() },
        robot_radius_m: 0.0,
        ..MapConfig::default()
    })
    .unwrap();
    // A closed shell around the goal voxel [50, 0, 0].
    for dx in -2..=2i32 {
        for dy in -2..=2i32 {
            for dz in -2..=2i32 {
                if dx.abs().max(dy.abs()).max(dz.abs()) == 2 {
                    map.set_voxel([50 + dx, dy, dz], true);
                }
            }
        }
    }
    let start = Point3::new(0.1, 0.1, 0.1);
    let goal = Point3::new(10.1, 0.1, 0.1);
    let t = std::time::Instant::now();
    let plan = Planner::new(PlannerConfig { search_margin_m: 2.0, ..PlannerConfig::default() })
        .unwrap()
        .plan(&map, &start, &goal)
        .unwrap();
    assert_eq!(plan.status, PlanStatus::NoPath);
    assert!(plan.path.is_empty());
    let plan = Planner::new(PlannerConfig {
        search_margin_m: 1e4,
        max_expansions: 20_000,
        ..PlannerConfig::default()
    })
    .unwrap()
    .plan(&map, &start, &goal)
    .unwrap();
    assert_eq!(plan.status, PlanStatus::SearchLimit);
    assert_eq!(plan.expansions, 20_000);
    assert!(t.elapsed().as_secs_f64() < 10.0);
    // A goal inside the wall is blocked.
    let plan = Planner::new(PlannerConfig::default())
        .unwrap()
        .plan(&map, &start, &Point3::new(9.7, 0.1, 0.1))
        .unwrap();
    assert_eq!(plan.status, PlanStatus::GoalBlocked);
}

#[test]
fn goals_outside_bounds_and_bad_parameters_are_errors() {
    let bounds = Aabb::new(Point3::new(-5.0, -5.0, 0.0), Point3::new(5.0, 5.0, 3.0));
    let map = OccupancyMap::new(MapConfig { bounds: Some(bounds), ..MapConfig::default() }).unwrap();
    let mut planner = Planner::new(PlannerConfig::default()).unwrap();
    let e = planner.plan(&map, &Point3::new(0.0, 0.0, 1.0), &Point3::new(6.0, 0.0, 1.0)).unwrap_err();
    assert!(matches!(e, GovernorError::OutsideBounds { field: "goal", .. }), "{e}");
    assert!(e.to_string().contains("goal"));
    let e = planner.plan(&map, &Point3::new(f64::NAN, 0.0, 1.0), &Point3::new(1.0, 0.0, 1.0)).unwrap_err();
    assert!(e.to_string().contains("start.x"), "{e}");
    let e = Planner::new(PlannerConfig { max_expansions: 0, ..Default::default() }).unwrap_err();
    assert!(e.to_string().contains("max_expansions"));
    let e = Planner::new(PlannerConfig { search_margin_m: -1.0, ..Default::default() }).unwrap_err();
    assert!(e.to_string().contains("search_margin_m"));
}

#[test]
fn plans_through_a_mapped_forest() {
    let start = Point3::new(0.0, 0.0, 2.0);
    let goal = Point3::new(40.0, 3.0, 2.0);
    let world = SyntheticForest::random(5, (-5.0, 45.0), (-15.0, 15.0), 0.06, &[start, goal], 1.5);
    let mut map = OccupancyMap::new(MapConfig::default()).unwrap();
    let lidar = LidarPattern::vlp16();
    for i in 0..9 {
        let o = start + (goal - start) * (i as f64 / 8.0);
        let (hits, misses) = lidar.scan(&world, &o);
        map.insert_scan(&o, &hits, &misses).unwrap();
    }
    let mut planner = Planner::new(PlannerConfig::default()).unwrap();
    let plan = planner.plan(&map, &start, &goal).unwrap();
    assert_eq!(plan.status, PlanStatus::Found);
    assert!(path_clear(&map, &plan.path, UnknownSpace::Free));
    assert!(path_clear(&map, &plan.raw_path, UnknownSpace::Free));
    assert!(plan.path.len() <= plan.raw_path.len());
    // Every shortcut point keeps the robot's inflation radius from the true trunks (the map
    // saw them), and segments too, densely sampled.
    for w in plan.path.windows(2) {
        for i in 0..=50 {
            let p = w[0] + (w[1] - w[0]) * (i as f64 / 50.0);
            assert!(world.distance(&p) > 0.15, "path within the robot radius of an obstacle at {p}");
        }
        assert!(segment_clear(&map, &w[0], &w[1], UnknownSpace::Free));
    }
}
