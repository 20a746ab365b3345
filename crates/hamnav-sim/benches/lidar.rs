//! Criterion benchmarks of the LiDAR (5760-ray VLP-16 scans, 30 m) and the true distance, in
//! the default forest, the default cluttered world and a mesh world (the forest tessellated,
//! written to a binary STL file and loaded back).
//!
//! `cargo bench -p hamnav-sim --bench lidar`
#![allow(missing_docs)]

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use hamnav_lie::Pose;
use hamnav_sim::{
    ClutteredConfig, CustomWorldConfig, ForestConfig, Lidar, LidarConfig, MeshConfig, Scan, World,
    WorldConfig,
};
use nalgebra::{Matrix3, Point3, Rotation3};

/// Robot poses along the scenario's straight line from `a` to `b`, each moved to a spot at
/// least 0.5 m from any obstacle, with varied headings.
fn poses(world: &World, a: Point3<f64>, b: Point3<f64>, count: usize) -> Vec<Pose> {
    (0..count)
        .map(|i| {
            let mut p = a + (b - a) * (i as f64 + 0.5) / count as f64;
            let mut k = 0;
            while world.distance(&p) < 0.5 && k < 1000 {
                p.y += 0.05 * if k % 2 == 0 { k as f64 } else { -(k as f64) };
                k += 1;
            }
            let yaw = 0.7 * i as f64;
            let rotation: Matrix3<f64> = *Rotation3::from_euler_angles(0.05, -0.03, yaw).matrix();
            Pose::new(rotation, p.coords)
        })
        .collect()
}

/// This process's CPU time in nanoseconds (Linux), which, unlike wall time, does not count
/// the time other processes hold the core on a shared machine.
fn cpu_time_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/self/schedstat").ok()?.split_whitespace().next()?.parse().ok()
}

fn bench_world(c: &mut Criterion, name: &str, world: &World, poses: &[Pose]) {
    let mut lidar = Lidar::new(LidarConfig::default()).expect("default lidar");
    let rays = lidar.config().rays_per_scan();
    let mut scan = Scan::with_capacity(rays);
    // CPU time per scan over 20 passes along the poses, as a load-independent companion of
    // criterion's wall-clock figures.
    if let Some(start) = cpu_time_ns() {
        let passes = 20;
        for _ in 0..passes {
            for pose in poses {
                lidar.scan_into(world, pose, 0.0, &mut scan);
            }
        }
        if let Some(end) = cpu_time_ns() {
            let ms = (end - start) as f64 * 1e-6 / (passes * poses.len()) as f64;
            eprintln!(
                "{name}: {ms:.3} ms of CPU per {rays}-ray scan ({:.2} M rays/s)",
                rays as f64 / ms * 1e-3
            );
        }
    }
    let mut group = c.benchmark_group(format!("lidar_{name}"));
    group.throughput(Throughput::Elements(rays as u64));
    let mut i = 0;
    group.bench_function("scan_5760_rays_30m", |b| {
        b.iter(|| {
            i = (i + 1) % poses.len();
            lidar.scan_into(black_box(world), &poses[i], 0.0, &mut scan);
            black_box(scan.points.len())
        })
    });
    group.finish();
    let mut group = c.benchmark_group(format!("distance_{name}"));
    group.throughput(Throughput::Elements(1));
    let mut j = 0;
    group.bench_function("true_distance", |b| {
        b.iter(|| {
            j = (j + 1) % poses.len();
            black_box(world.distance(&Point3::from(poses[j].translation)))
        })
    });
    group.finish();
}

fn bench(c: &mut Criterion) {
    let forest_config = ForestConfig::default();
    let forest = World::forest(&forest_config).expect("default forest");
    let line = |w: &World, a: [f64; 3], b: [f64; 3]| poses(w, Point3::from(a), Point3::from(b), 16);
    let forest_poses = line(&forest, [6.0, 20.0, 1.5], [74.0, 20.0, 1.5]);
    bench_world(c, "forest", &forest, &forest_poses);

    let cluttered = World::cluttered(&ClutteredConfig::default()).expect("default cluttered world");
    let cluttered_poses = line(&cluttered, [2.0, 10.0, 1.5], [28.0, 10.0, 1.5]);
    bench_world(c, "cluttered", &cluttered, &cluttered_poses);

    // The forest as one triangle mesh, through the STL loader.
    let dir = std::env::temp_dir().join(format!("hamnav-sim-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let stl = dir.join("forest.stl");
    let mut mesh = hamnav_sim::TriangleMesh::default();
    for p in forest.primitives() {
        mesh.append(&p.tessellate(16));
    }
    mesh.write_stl(&stl).expect("write stl");
    let config = WorldConfig::Custom(CustomWorldConfig {
        ground_z_m: Some(forest_config.ground_z_m),
        bounds: Some(forest.bounds()),
        primitive: Vec::new(),
        mesh: vec![MeshConfig::new(&stl)],
    });
    let mesh_world = World::from_config(&config, &dir).expect("mesh world");
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!(
        "mesh world: {} triangles (solid: {})",
        mesh_world.meshes()[0].triangle_count(),
        mesh_world.meshes()[0].is_solid()
    );
    bench_world(c, "forest_mesh", &mesh_world, &forest_poses);
}

criterion_group!(benches, bench);
criterion_main!(benches);
