//! Procedural worlds: determinism for a seed, the generator's rules (trunk gaps, clear zones,
//! openings), solvability of the default scenarios, the shipped TOML files, and the BVH
//! queries against brute force.

use std::collections::VecDeque;
use std::path::Path;

use hamnav_sim::{
    ClutteredConfig, ForestConfig, Primitive, World, WorldConfig, brute_force_cast_ray, brute_force_distance,
};
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn configs_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/worlds")
}

#[test]
fn generation_is_deterministic_for_a_seed() {
    let a = World::forest(&ForestConfig::default()).expect("forest");
    let b = World::forest(&ForestConfig::default()).expect("forest");
    assert_eq!(a.primitives(), b.primitives());
    assert_eq!(a.bounds(), b.bounds());
    let c = World::forest(&ForestConfig { seed: 2, ..ForestConfig::default() }).expect("forest");
    assert_ne!(a.primitives(), c.primitives());

    let a = World::cluttered(&ClutteredConfig::default()).expect("cluttered");
    let b = World::cluttered(&ClutteredConfig::default()).expect("cluttered");
    assert_eq!(a.primitives(), b.primitives());
    let c = World::cluttered(&ClutteredConfig { seed: 2, ..ClutteredConfig::default() }).expect("cluttered");
    assert_ne!(a.primitives(), c.primitives());
}

#[test]
fn shipped_world_files_are_the_defaults() {
    let forest = WorldConfig::load(&configs_dir().join("forest.toml")).expect("forest.toml");
    assert_eq!(forest, WorldConfig::Forest(ForestConfig::default()));
    let cluttered = WorldConfig::load(&configs_dir().join("cluttered.toml")).expect("cluttered.toml");
    assert_eq!(cluttered, WorldConfig::Cluttered(ClutteredConfig::default()));
    // And descriptions survive a TOML round trip.
    for config in [forest, cluttered] {
        let text = config.to_toml_string();
        assert_eq!(
            WorldConfig::from_toml_str(&text, Path::new("<roundtrip>")).expect("parse"),
            config,
            "{text}"
        );
    }
}

/// Trunk cylinders and crowns of a forest, paired.
fn trees(world: &World) -> Vec<(&Primitive, &Primitive)> {
    world.primitives().chunks(2).map(|c| (&c[0], &c[1])).collect()
}

#[test]
fn forest_follows_its_rules() {
    let config = ForestConfig::default();
    let world = World::forest(&config).expect("forest");
    let trees = trees(&world);
    let area = config.size_m.x * config.size_m.y;
    let target = (config.density_per_m2 * area).round() as usize;
    assert_eq!(trees.len(), target, "the default density is reached");
    let conifers = trees.iter().filter(|(_, c)| matches!(c, Primitive::Cone { .. })).count();
    let fraction = conifers as f64 / trees.len() as f64;
    assert!((fraction - config.conifer_fraction).abs() < 0.12, "conifer fraction {fraction}");
    let ground = config.ground_z_m;
    for (i, (trunk, _)) in trees.iter().enumerate() {
        let Primitive::Cylinder { radius_m, .. } = trunk else { panic!("tree {i}: trunk {trunk:?}") };
        assert!((config.trunk_radius_m[0]..=config.trunk_radius_m[1]).contains(radius_m));
        // Standing on the ground: the trunk reaches below it.
        assert!(trunk.aabb().0.z < ground, "tree {i} floats");
    }
    // Below the lowest crown, trunks keep the gap: check with the true distance between
    // trunk surfaces on horizontal slices.
    let band_top = config.trunk_height_m[0] - 0.1;
    for z in [0.2, 1.0, 2.0, band_top] {
        for (i, (a, _)) in trees.iter().enumerate() {
            for (b, _) in trees.iter().skip(i + 1) {
                let (pa, pb) = (a.position_m(), b.position_m());
                if (pa.xy() - pb.xy()).norm() > 6.0 {
                    continue;
                }
                // The axis points at height z and the surfaces' distance there.
                let axis_at = |p: &Primitive| {
                    let pose = p.world_from_shape();
                    let u = pose.rotation.column(2).into_owned();
                    let c = pose.translation;
                    c + u * ((z - c.z) / u.z)
                };
                let (ca, cb) = (axis_at(a), axis_at(b));
                let (Primitive::Cylinder { radius_m: ra, .. }, Primitive::Cylinder { radius_m: rb, .. }) =
                    (a, b)
                else {
                    unreachable!()
                };
                let gap = (ca.xy() - cb.xy()).norm() - ra - rb;
                assert!(gap >= config.min_gap_m - 0.02, "trunks {i} at z = {z}: gap {gap}");
            }
        }
    }
    // Clear zones: no obstacle over the start and goal disks, at any height up to the bounds.
    for zone in &config.clear_zones {
        for h in [0.5, 1.5, 3.0, 6.0, 10.0] {
            let p = Point3::new(zone.center_m.x, zone.center_m.y, ground + h);
            assert!(
                world.distance(&p) > zone.radius_m * 0.99 || world.distance(&p) >= h - 1e-9,
                "zone at {p:?}"
            );
        }
    }
    let b = world.bounds();
    assert!(b.min_m.x <= config.origin_m.x && b.max_m.x >= config.origin_m.x + config.size_m.x);
    assert_eq!(b.min_m.z, ground);
}

#[test]
fn cluttered_world_follows_its_rules() {
    let config = ClutteredConfig::default();
    let world = World::cluttered(&config).expect("cluttered");
    let (lx, ly, h) = (config.size_m.x, config.size_m.y, config.size_m.z);
    // Every cross wall blocks the low band except at its doors, and at least one wall has no
    // door at all: crossing it means climbing.
    let mut walls_without_doors = 0;
    for w in 0..config.cross_walls {
        let x = lx * (w + 1) as f64 / (config.cross_walls + 1) as f64;
        let low_free = (0..400).any(|k| {
            let y = ly * (k as f64 + 0.5) / 400.0;
            world.distance(&Point3::new(x, y, 0.5)) > 0.0
        });
        let high_free = (0..400).any(|k| {
            let y = ly * (k as f64 + 0.5) / 400.0;
            (0..40).any(|j| world.distance(&Point3::new(x, y, h * (j as f64 + 0.5) / 40.0)) > 0.0)
        });
        assert!(high_free, "wall {w} has no opening");
        if !low_free {
            walls_without_doors += 1;
        }
    }
    assert!(walls_without_doors >= config.high_only_walls, "{walls_without_doors}");
    // Obstacles at several heights: floating overhangs exist (their underside is above the floor).
    let floating = world
        .primitives()
        .iter()
        .filter(|p| {
            let (lo, hi) = p.aabb();
            lo.z > 0.5 && hi.z < h - 0.5
        })
        .count();
    assert!(floating >= config.overhangs / 2, "{floating} floating obstacles");
    for zone in &config.clear_zones {
        assert!(world.distance(&zone.center_m) >= zone.radius_m, "clear zone {zone:?}");
    }
    // Closed room: a ray from inside never escapes.
    let o = config.clear_zones[0].center_m;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..500 {
        let d = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        assert!(world.cast_ray(&o, &d.normalize(), 100.0).is_some());
    }
}

/// Breadth-first search over a grid of free cells (true distance above `clearance`) from
/// `start` to `goal`, 26-connected, inside the world's bounds up to `top_z`.
fn connected(
    world: &World,
    start: Point3<f64>,
    goal: Point3<f64>,
    cell: f64,
    clearance: f64,
    top_z: f64,
) -> bool {
    let mut b = world.bounds();
    b.max_m.z = b.max_m.z.min(top_z);
    let n = ((b.max_m - b.min_m) / cell).map(|v| v.ceil() as i64);
    let index = |p: &Point3<f64>| ((p - b.min_m) / cell).map(|v| v.floor() as i64);
    let center = |i: &Vector3<i64>| b.min_m + i.map(|v| (v as f64 + 0.5) * cell);
    let inside = |i: &Vector3<i64>| (0..3).all(|k| i[k] >= 0 && i[k] < n[k]);
    let flat = |i: &Vector3<i64>| ((i.x * n.y + i.y) * n.z + i.z) as usize;
    let mut seen = vec![false; (n.x * n.y * n.z) as usize];
    let (s, g) = (index(&start), index(&goal));
    let mut queue = VecDeque::from([s]);
    seen[flat(&s)] = true;
    while let Some(c) = queue.pop_front() {
        if c == g {
            return true;
        }
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let next = c + Vector3::new(dx, dy, dz);
                    if !inside(&next) || seen[flat(&next)] {
                        continue;
                    }
                    seen[flat(&next)] = true;
                    if world.distance(&center(&next)) > clearance {
                        queue.push_back(next);
                    }
                }
            }
        }
    }
    false
}

#[test]
fn default_scenarios_are_solvable() {
    // A 0.25 m robot on a 0.25 m grid: cell centres with clearance 0.25 + half a cell
    // diagonal are joined by segments that keep 0.25 m from every obstacle.
    let cell = 0.25;
    let clearance = 0.25 + 0.5 * 3f64.sqrt() * cell;
    let forest = World::forest(&ForestConfig::default()).expect("forest");
    assert!(connected(
        &forest,
        Point3::new(4.0, 20.0, 1.5),
        Point3::new(76.0, 20.0, 1.5),
        cell,
        clearance,
        3.0
    ));
    for seed in [1, 2, 3] {
        let world =
            World::cluttered(&ClutteredConfig { seed, ..ClutteredConfig::default() }).expect("cluttered");
        assert!(
            connected(
                &world,
                Point3::new(2.0, 10.0, 1.5),
                Point3::new(28.0, 10.0, 1.5),
                cell,
                clearance,
                10.0
            ),
            "cluttered seed {seed}"
        );
    }
}

#[test]
fn bvh_queries_match_brute_force() {
    let forest = World::forest(&ForestConfig {
        size_m: nalgebra::Vector2::new(30.0, 20.0),
        ..ForestConfig::default()
    })
    .expect("forest");
    let cluttered = World::cluttered(&ClutteredConfig::default()).expect("cluttered");
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for world in [&forest, &cluttered] {
        let b = world.bounds();
        let mut hits = 0;
        for _ in 0..3000 {
            let o = Point3::from(b.min_m.coords.zip_map(&b.max_m.coords, |lo, hi| rng.random_range(lo..hi)));
            let d = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-0.5..0.5),
            )
            .normalize();
            let fast = world.cast_ray(&o, &d, 30.0);
            let slow = brute_force_cast_ray(world, &o, &d, 30.0);
            match (fast, slow) {
                (Some(a), Some(s)) => {
                    hits += 1;
                    assert!((a - s).abs() < 1e-9, "{o:?} {d:?}: {a} vs {s}");
                }
                (None, None) => {}
                _ => panic!("{o:?} {d:?}: {fast:?} vs {slow:?}"),
            }
            let (fast, slow) = (world.distance(&o), brute_force_distance(world, &o));
            assert!((fast - slow).abs() < 1e-12, "{o:?}: {fast} vs {slow}");
            for beta in [0.3, 2.0] {
                assert!((world.truncated_distance(&o, beta) - slow.min(beta)).abs() < 1e-12);
            }
            assert_eq!(world.contains(&o), slow <= 0.0);
            assert_eq!(world.intersects_ball(&o, 0.4), slow <= 0.4);
        }
        assert!(hits > 1000, "{hits}");
    }
}

#[test]
fn a_point_inside_an_obstacle_is_detected() {
    let world = World::forest(&ForestConfig::default()).expect("forest");
    let mut inside = 0;
    for p in world.primitives() {
        let c = p.position_m();
        // The centre of every primitive is inside it, at the depth of its nearest face.
        let d = world.distance(&c);
        assert!(d < 0.0 && world.contains(&c), "{p:?}: distance {d} at its centre");
        assert!(d <= p.signed_distance(&c) + 1e-12);
        inside += 1;
        // Just outside its surface along +z over a sphere crown: positive.
        if let Primitive::Sphere { position_m, radius_m } = p {
            let above = position_m + Vector3::z() * (radius_m + 0.01);
            assert!(world.distance(&above) <= 0.01 + 1e-12);
        }
    }
    assert_eq!(inside, world.obstacle_count());
    // Below the ground.
    assert!(world.contains(&Point3::new(40.0, 20.0, -0.2)));
    assert!(
        (world.distance(&Point3::new(40.0, 20.0, -0.2)) - -0.2).abs() < 1e-12
            || world.distance(&Point3::new(40.0, 20.0, -0.2)) < -0.2
    );
}

#[test]
fn bad_procedural_parameters_are_rejected_with_the_field() {
    let bad = ForestConfig { trunk_radius_m: [0.5, 0.2], ..ForestConfig::default() };
    let e = World::forest(&bad).expect_err("min > max").to_string();
    assert!(e.contains("forest.trunk_radius_m") && e.contains("[0.5, 0.2]"), "{e}");
    let bad = ForestConfig { density_per_m2: f64::NAN, ..ForestConfig::default() };
    assert!(World::forest(&bad).expect_err("nan").to_string().contains("density_per_m2"));
    let bad = ClutteredConfig { window_sill_m: [3.0, 4.0], ..ClutteredConfig::default() };
    let e = World::cluttered(&bad).expect_err("windows above the ceiling").to_string();
    assert!(e.contains("cluttered.window_sill_m"), "{e}");
    let bad = ClutteredConfig { high_only_walls: 4, ..ClutteredConfig::default() };
    assert!(World::cluttered(&bad).expect_err("too many").to_string().contains("high_only_walls"));
}

#[test]
fn a_generator_that_cannot_place_what_was_asked_says_what_it_built() {
    // As asked: no shortfall.
    assert!(World::forest(&ForestConfig::default()).unwrap().shortfalls().is_empty());
    assert!(World::cluttered(&ClutteredConfig::default()).unwrap().shortfalls().is_empty());
    // 0.3 trees/m^2 with 1.5 m gaps cannot be placed: the forest says how many trees it holds.
    let dense = ForestConfig { density_per_m2: 0.3, ..ForestConfig::default() };
    let world = World::forest(&dense).unwrap();
    let asked = (dense.density_per_m2 * dense.size_m.x * dense.size_m.y).round() as usize;
    let [short] = world.shortfalls() else { panic!("{:?}", world.shortfalls()) };
    assert_eq!((short.what.as_str(), short.asked), ("trees", asked));
    assert_eq!(short.built, trees(&world).len());
    assert!(short.built < asked, "{short}");
    assert!(short.to_string().starts_with(&format!("{} of the {asked} trees", short.built)));
    // Boxes wider than the room is deep do not fit: none is placed, and the room says so.
    let wide = ClutteredConfig { box_size_m: [25.0, 26.0], ..ClutteredConfig::default() };
    let world = World::cluttered(&wide).unwrap();
    let short = world.shortfalls().iter().find(|s| s.what == "boxes").expect("boxes short");
    assert_eq!((short.asked, short.built), (wide.boxes, 0), "{short}");
}
