//! The LiDAR: its ray pattern, scans against analytic worlds (every return on a surface,
//! every no-return ray truly free), the mount, noise and dropout statistics, determinism,
//! buffer reuse, and configuration errors.

use hamnav_lie::Pose;
use hamnav_sim::{
    ClutteredConfig, ForestConfig, Lidar, LidarConfig, Primitive, Scan, SensorMount, World,
    brute_force_cast_ray,
};
use nalgebra::{Matrix3, Point3, Rotation3, Vector3};

fn pose(x: f64, y: f64, z: f64, roll: f64, pitch: f64, yaw: f64) -> Pose {
    let r: Matrix3<f64> = *Rotation3::from_euler_angles(roll, pitch, yaw).matrix();
    Pose::new(r, Vector3::new(x, y, z))
}

#[test]
fn the_default_is_a_vlp16_with_the_papers_range() {
    let config = LidarConfig::default();
    assert_eq!(config.rays_per_scan(), 5760);
    assert_eq!((config.beams, config.azimuths), (16, 360));
    assert_eq!(config.range_m, 30.0);
    assert_eq!(config.rate_hz, 10.0);
    assert!((config.period_s() - 0.1).abs() < 1e-15);
    assert!((config.horizontal_resolution_rad() - 1f64.to_radians()).abs() < 1e-15);
    assert!((config.vertical_resolution_rad() - 2f64.to_radians()).abs() < 1e-15);
    let lidar = Lidar::new(config).expect("lidar");
    let dirs = lidar.ray_directions();
    assert_eq!(dirs.len(), 5760);
    let mut elevations: Vec<f64> = dirs.iter().map(|d| d.z.asin().to_degrees()).collect();
    elevations.sort_by(f64::total_cmp);
    elevations.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    let expected: Vec<f64> = (0..16).map(|i| -15.0 + 2.0 * i as f64).collect();
    assert_eq!(elevations.len(), 16);
    for (e, x) in elevations.iter().zip(&expected) {
        assert!((e - x).abs() < 1e-9, "{e} vs {x}");
    }
    for d in dirs {
        assert!((d.norm() - 1.0).abs() < 1e-15);
    }
    // A partial field of view includes both ends.
    let front = Lidar::new(LidarConfig {
        azimuths: 91,
        horizontal_fov_rad: 90f64.to_radians(),
        ..LidarConfig::default()
    })
    .expect("front lidar");
    let az: Vec<f64> = front.ray_directions()[..91].iter().map(|d| d.y.atan2(d.x).to_degrees()).collect();
    assert!((az[0] + 45.0).abs() < 1e-9 && (az[90] - 45.0).abs() < 1e-9, "{} {}", az[0], az[90]);
}

#[test]
fn scans_of_a_sphere_over_the_ground_match_the_analytic_answer() {
    let sphere = Primitive::Sphere { position_m: Point3::new(6.0, 0.0, 2.0), radius_m: 1.5 };
    let world = World::new(Some(0.0), vec![sphere.clone()], Vec::new(), None).expect("world");
    let mut lidar = Lidar::new(LidarConfig::default()).expect("lidar");
    let at = pose(0.0, 0.0, 2.0, 0.0, 0.0, 0.0);
    let scan = lidar.scan(&world, &at, 1.25);
    assert_eq!(scan.time_s, 1.25);
    assert_eq!(scan.origin(), Point3::new(0.0, 0.0, 2.0));
    assert_eq!(scan.points.len() + scan.no_return_directions.len(), 5760);
    assert_eq!(scan.dropped, 0);
    let mut on_sphere = 0;
    let mut on_ground = 0;
    for p in &scan.points {
        if sphere.signed_distance(p).abs() < 1e-9 {
            on_sphere += 1;
        } else {
            assert!(p.z.abs() < 1e-9, "a return on neither surface: {p:?}");
            on_ground += 1;
        }
        assert!((p - scan.origin()).norm() <= 30.0 + 1e-9);
    }
    // The sphere subtends asin(1.5 / 6) = 14.5 degrees: about 29 azimuths over 15 beams.
    assert!(on_sphere > 200 && on_sphere < 600, "{on_sphere}");
    // Beams below -4 degrees reach the ground within 30 m (2 / tan(4 deg) = 28.6 m): 6 beams
    // (-15 .. -5) all around, minus the sphere's shadow.
    assert!(on_ground > 6 * 360 - 200 && on_ground <= 6 * 360, "{on_ground}");
    // Each ground return is where the beam's elevation puts it.
    for p in scan.points.iter().filter(|p| p.z.abs() < 1e-9) {
        let range = (p - scan.origin()).norm();
        let elevation = ((p.z - 2.0) / range).asin();
        assert!((range * elevation.sin() + 2.0).abs() < 1e-9);
    }
    // No-return rays are free to the full range (checked without the BVH).
    for d in &scan.no_return_directions {
        assert!(brute_force_cast_ray(&world, &scan.origin(), d, 30.0).is_none());
    }
    for e in scan.no_return_endpoints() {
        assert!(((e - scan.origin()).norm() - 30.0).abs() < 1e-9);
    }
    assert!((scan.angular_resolution_rad() - 2f64.to_radians()).abs() < 1e-15);
}

#[test]
fn scans_agree_with_single_ray_casts_in_the_procedural_worlds() {
    let forest = World::forest(&ForestConfig::default()).expect("forest");
    let cluttered = World::cluttered(&ClutteredConfig::default()).expect("cluttered");
    let mut lidar = Lidar::new(LidarConfig::default()).expect("lidar");
    let mut scan = Scan::default();
    for (world, at) in
        [(&forest, pose(40.0, 20.3, 1.6, 0.05, -0.1, 0.4)), (&cluttered, pose(12.0, 9.0, 2.0, 0.0, 0.2, 2.0))]
    {
        assert!(world.distance(&Point3::from(at.translation)) > 0.2);
        lidar.scan_into(world, &at, 0.0, &mut scan);
        let o = scan.origin();
        // Every return is on an obstacle surface and the ray to it is free before it.
        for p in &scan.points {
            assert!(world.distance(p).abs() < 1e-9, "{p:?}: distance {}", world.distance(p));
            let d = (p - o).normalize();
            let t = brute_force_cast_ray(world, &o, &d, 30.0).expect("the ray hits");
            assert!((t - (p - o).norm()).abs() < 1e-9);
        }
        for d in &scan.no_return_directions {
            assert!(brute_force_cast_ray(world, &o, d, 30.0).is_none(), "{d:?}");
        }
        assert_eq!(scan.points.len() + scan.no_return_directions.len(), 5760);
    }
}

#[test]
fn the_mount_moves_and_turns_the_sensor() {
    // A wall at x = 5 and a one-beam sensor 0.5 m ahead of the body.
    let wall = Primitive::Box {
        position_m: Point3::new(5.5, 0.0, 0.0),
        rpy_rad: Vector3::zeros(),
        size_m: Vector3::new(1.0, 100.0, 100.0),
    };
    let world = World::new(None, vec![wall], Vec::new(), None).expect("world");
    let mount =
        SensorMount { translation_m: Vector3::new(0.5, 0.0, 0.0), rpy_rad: Vector3::new(0.0, 0.0, 0.0) };
    let config = LidarConfig {
        beams: 1,
        elevation_min_rad: 0.0,
        elevation_max_rad: 0.0,
        mount,
        ..LidarConfig::default()
    };
    let mut lidar = Lidar::new(config.clone()).expect("lidar");
    let body = pose(1.0, 2.0, 3.0, 0.0, 0.0, 0.0);
    let scan = lidar.scan(&world, &body, 0.0);
    assert_eq!(scan.origin(), Point3::new(1.5, 2.0, 3.0));
    // Azimuth 0 points along +x: 3.5 m to the wall.
    let nearest = scan.points.iter().map(|p| (p - scan.origin()).norm()).fold(f64::INFINITY, f64::min);
    assert!((nearest - 3.5).abs() < 1e-9, "{nearest}");
    // Rolled 90 degrees, the spin axis is the body's y axis: every ray lies in the world's
    // x-z plane through the sensor.
    let tilted = LidarConfig {
        mount: SensorMount {
            translation_m: Vector3::new(0.5, 0.0, 0.0),
            rpy_rad: Vector3::new(std::f64::consts::FRAC_PI_2, 0.0, 0.0),
        },
        ..config
    };
    let mut lidar = Lidar::new(tilted).expect("lidar");
    let scan = lidar.scan(&world, &body, 0.0);
    for p in &scan.points {
        assert!((p.y - 2.0).abs() < 1e-9, "{p:?}");
        assert!((p.x - 5.0).abs() < 1e-9);
    }
    // The rays of the half turn facing the wall that reach it within 30 m: 3.5 / cos(a) < 30.
    let reach = (-89..=89).filter(|a: &i32| 3.5 / (*a as f64).to_radians().cos() < 30.0).count();
    assert_eq!(scan.points.len(), reach);
}

#[test]
fn range_noise_and_dropouts_have_the_configured_statistics() {
    // Looking straight down at the ground from 10 m: every ray's true range is known.
    let world = World::new(Some(0.0), Vec::new(), Vec::new(), None).expect("ground");
    let config = LidarConfig {
        beams: 4,
        elevation_min_rad: -80f64.to_radians(),
        elevation_max_rad: -50f64.to_radians(),
        range_noise_std_m: 0.05,
        dropout_probability: 0.2,
        seed: 42,
        ..LidarConfig::default()
    };
    let mut lidar = Lidar::new(config.clone()).expect("lidar");
    let at = pose(0.0, 0.0, 10.0, 0.0, 0.0, 0.0);
    let mut errors = Vec::new();
    let mut dropped = 0;
    let scans = 20;
    for k in 0..scans {
        let scan = lidar.scan(&world, &at, k as f64 * 0.1);
        assert!(scan.no_return_directions.is_empty(), "dropouts are not no-return rays");
        dropped += scan.dropped;
        for p in &scan.points {
            let measured = (p - scan.origin()).norm();
            let d = (p - scan.origin()) / measured;
            let truth = 10.0 / -d.z;
            errors.push(measured - truth);
        }
    }
    let rays = (scans * config.rays_per_scan()) as f64;
    let p_hat = dropped as f64 / rays;
    // Binomial: 5 standard deviations.
    let sd = (0.2 * 0.8 / rays).sqrt();
    assert!((p_hat - 0.2).abs() < 5.0 * sd, "dropout rate {p_hat}");
    let n = errors.len() as f64;
    let mean = errors.iter().sum::<f64>() / n;
    let var = errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1.0);
    assert!(mean.abs() < 5.0 * 0.05 / n.sqrt(), "noise mean {mean}");
    // The sample variance of n normals has relative standard deviation sqrt(2 / (n - 1)).
    assert!((var / 0.0025 - 1.0).abs() < 5.0 * (2.0 / (n - 1.0)).sqrt(), "noise variance {var}");
    // About 68 % within one sigma.
    let within = errors.iter().filter(|e| e.abs() < 0.05).count() as f64 / n;
    assert!((within - 0.6827).abs() < 0.02, "{within}");

    // The same seed gives the same scans; another seed does not.
    let mut a = Lidar::new(config.clone()).expect("lidar");
    let mut b = Lidar::new(config.clone()).expect("lidar");
    let mut c = Lidar::new(LidarConfig { seed: 43, ..config }).expect("lidar");
    for _ in 0..3 {
        let (sa, sb, sc) = (a.scan(&world, &at, 0.0), b.scan(&world, &at, 0.0), c.scan(&world, &at, 0.0));
        assert_eq!(sa, sb);
        assert_ne!(sa.points, sc.points);
    }
}

#[test]
fn noise_free_scans_are_exact_and_reuse_their_buffers() {
    let world = World::forest(&ForestConfig::default()).expect("forest");
    let mut lidar = Lidar::new(LidarConfig::default()).expect("lidar");
    let mut scan = Scan::with_capacity(5760);
    let (points, misses) = (scan.points.as_ptr(), scan.no_return_directions.as_ptr());
    for k in 0..5 {
        lidar.scan_into(
            &world,
            &pose(10.0 + 10.0 * k as f64, 20.5, 1.5, 0.0, 0.0, 0.3 * k as f64),
            0.1 * k as f64,
            &mut scan,
        );
        assert_eq!(scan.points.as_ptr(), points, "the points buffer was reallocated");
        assert_eq!(scan.no_return_directions.as_ptr(), misses, "the no-return buffer was reallocated");
        assert!(scan.points.len() > 1000);
    }
    // Scanning the same pose twice gives the same scan.
    let at = pose(40.0, 20.5, 1.5, 0.0, 0.0, 0.0);
    assert_eq!(lidar.scan(&world, &at, 0.0), lidar.scan(&world, &at, 0.0));
}

#[test]
fn bad_lidar_configs_are_rejected_with_the_field() {
    let cases: Vec<(LidarConfig, &str)> = vec![
        (LidarConfig { beams: 0, ..LidarConfig::default() }, "beams"),
        (LidarConfig { azimuths: 0, ..LidarConfig::default() }, "azimuths"),
        (LidarConfig { range_m: -1.0, ..LidarConfig::default() }, "range_m"),
        (LidarConfig { rate_hz: 0.0, ..LidarConfig::default() }, "rate_hz"),
        (
            LidarConfig { elevation_min_rad: 0.3, elevation_max_rad: 0.1, ..LidarConfig::default() },
            "elevation_max_rad",
        ),
        (LidarConfig { elevation_min_rad: -2.0, ..LidarConfig::default() }, "elevation_min_rad"),
        (LidarConfig { dropout_probability: 1.5, ..LidarConfig::default() }, "dropout_probability"),
        (LidarConfig { range_noise_std_m: f64::NAN, ..LidarConfig::default() }, "range_noise_std_m"),
        (LidarConfig { horizontal_fov_rad: 7.0, ..LidarConfig::default() }, "horizontal_fov_rad"),
    ];
    for (config, field) in cases {
        let e = Lidar::new(config).expect_err(field);
        assert_eq!(e.field, field);
        assert!(e.to_string().contains(field), "{e}");
    }
    // From TOML, unknown fields are errors and the rest defaults.
    let c: LidarConfig = toml::from_str("beams = 32\nrange_m = 50.0").expect("toml");
    assert_eq!((c.beams, c.range_m, c.azimuths), (32, 50.0, 360));
    assert!(toml::from_str::<LidarConfig>("beam = 32").is_err());
}

/// The scan a cast of every ray against every obstacle (no culling, no BVH) gives, in the
/// order `scan_into` lists it: the reference of the whole-grid cast, compared bit for bit.
fn brute_force_scan(
    world: &World,
    lidar: &Lidar,
    world_from_body: &Pose,
) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
    let world_from_sensor = world_from_body.compose(&lidar.config().mount.body_from_sensor());
    let o = Point3::from(world_from_sensor.translation);
    let (mut points, mut misses) = (Vec::new(), Vec::new());
    for d in lidar.ray_directions() {
        let d = world_from_sensor.rotation * d;
        match brute_force_cast_ray(world, &o, &d, lidar.config().range_m) {
            Some(t) => points.push(Point3::from(o.coords + d * t)),
            None => misses.push(d),
        }
    }
    (points, misses)
}

/// A random world of every primitive shape (turned, some long and thin, some large) around
/// the origin, over a ground plane.
fn random_world(rng: &mut impl rand::Rng) -> World {
    let mut primitives = Vec::new();
    for k in 0..60 {
        let position_m = Point3::new(
            rng.random_range(-25.0..25.0),
            rng.random_range(-25.0..25.0),
            rng.random_range(-2.0..8.0),
        );
        let rpy_rad = Vector3::new(
            rng.random_range(-3.2..3.2),
            rng.random_range(-1.6..1.6),
            rng.random_range(-3.2..3.2),
        );
        let radius_m = rng.random_range(0.05..2.0);
        let length_m = rng.random_range(0.1..12.0);
        primitives.push(match k % 5 {
            0 => Primitive::Sphere { position_m, radius_m },
            1 => Primitive::Box {
                position_m,
                rpy_rad,
                size_m: Vector3::new(
                    rng.random_range(0.05..15.0),
                    rng.random_range(0.05..3.0),
                    rng.random_range(0.05..6.0),
                ),
            },
            2 => Primitive::Cylinder { position_m, rpy_rad, radius_m, length_m },
            3 => Primitive::Capsule { position_m, rpy_rad, radius_m, length_m },
            _ => Primitive::Cone { position_m, rpy_rad, radius_m, length_m },
        });
    }
    World::new(Some(-3.0), primitives, Vec::new(), None).expect("random world")
}

#[test]
fn whole_scans_equal_a_brute_force_cast_bit_for_bit() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let forest = World::forest(&ForestConfig::default()).expect("forest");
    let cluttered = World::cluttered(&ClutteredConfig::default()).expect("cluttered");
    let configs = [
        LidarConfig::default(),
        // A coarse, wide, tilted sensor with a partial field of view and a long range.
        LidarConfig {
            beams: 7,
            azimuths: 97,
            horizontal_fov_rad: 200f64.to_radians(),
            elevation_min_rad: -80f64.to_radians(),
            elevation_max_rad: 85f64.to_radians(),
            range_m: 60.0,
            mount: SensorMount {
                translation_m: Vector3::new(0.1, -0.05, 0.2),
                rpy_rad: Vector3::new(0.3, -0.7, 1.0),
            },
            ..LidarConfig::default()
        },
        // Straight up and down, one azimuth; one beam.
        LidarConfig {
            beams: 3,
            azimuths: 1,
            horizontal_fov_rad: 1.0,
            elevation_min_rad: -std::f64::consts::FRAC_PI_2,
            elevation_max_rad: std::f64::consts::FRAC_PI_2,
            ..LidarConfig::default()
        },
        LidarConfig { beams: 1, azimuths: 720, range_m: 10.0, ..LidarConfig::default() },
    ];
    let mut scan = Scan::default();
    let mut compared = 0;
    for (c, config) in configs.iter().enumerate() {
        let mut lidar = Lidar::new(config.clone()).expect("lidar");
        let scans = if c == 0 { 6 } else { 4 };
        for _ in 0..scans {
            let mut cases = Vec::new();
            for world in [&forest, &cluttered] {
                let b = world.bounds();
                let at = pose(
                    rng.random_range(b.min_m.x..b.max_m.x),
                    rng.random_range(b.min_m.y..b.max_m.y),
                    rng.random_range(0.3..4.0),
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-3.2..3.2),
                );
                cases.push((world.clone(), at));
            }
            let at = pose(
                rng.random_range(-10.0..10.0),
                rng.random_range(-10.0..10.0),
                rng.random_range(-1.0..5.0),
                rng.random_range(-3.2..3.2),
                rng.random_range(-1.6..1.6),
                rng.random_range(-3.2..3.2),
            );
            cases.push((random_world(&mut rng), at));
            for (world, at) in &cases {
                lidar.scan_into(world, at, 0.0, &mut scan);
                let (points, misses) = brute_force_scan(world, &lidar, at);
                let same = scan.points == points && scan.no_return_directions == misses;
                if !same {
                    let first = scan.points.iter().zip(&points).position(|(a, b)| a != b);
                    let p = first.map(|i| (scan.points[i], points[i]));
                    panic!(
                        "{} at {at:?}, config {c}: {} vs {} returns; first differing: {p:?}",
                        world.description(),
                        scan.points.len(),
                        points.len()
                    );
                }
                compared += points.len() + misses.len();
            }
        }
    }
    assert!(compared > 100_000, "{compared}");
}
