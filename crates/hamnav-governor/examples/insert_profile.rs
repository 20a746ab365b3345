//! Repeated scan insertion for profiling: `cargo run --release -p hamnav-governor --example
//! insert_profile` (16 x 360 rays, 30 m, 0.2 m voxels, synthetic forest).

use std::time::Instant;

use hamnav_governor::{LidarPattern, MapConfig, OccupancyMap, SyntheticForest};
use nalgebra::Point3;

/// CPU time of this thread, seconds (Linux `/proc/thread-self/schedstat`), so that the figure
/// does not count time the thread waited for a core on a shared machine.
fn cpu_time_s() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse::<f64>().ok()))
        .map_or(f64::NAN, |ns| ns * 1e-9)
}

fn main() -> Result<(), hamnav_governor::GovernorError> {
    let origin = Point3::new(0.0, 0.0, 2.0);
    let world = SyntheticForest::random(42, (-40.0, 90.0), (-40.0, 40.0), 0.04, &[origin], 1.5);
    let (hits, misses) = LidarPattern::vlp16().scan(&world, &origin);
    let mut map = OccupancyMap::new(MapConfig::default())?;
    map.insert_scan(&origin, &hits, &misses)?;
    let n = 200;
    let t = Instant::now();
    let c0 = cpu_time_s();
    let mut visits = 0;
    for _ in 0..n {
        visits += map.insert_scan(&origin, &hits, &misses)?.voxel_visits;
    }
    let dt = t.elapsed().as_secs_f64() / n as f64;
    let cpu = (cpu_time_s() - c0) / n as f64;
    println!(
        "{:.3} ms per scan wall, {:.3} ms CPU, {:.2} ns CPU per voxel visit ({} visits)",
        dt * 1e3,
        cpu * 1e3,
        cpu * 1e9 / (visits / n) as f64,
        visits / n
    );
    // The bare DDA walk over the same rays (no map access), for comparison.
    let c0 = cpu_time_s();
    let mut count = 0usize;
    for _ in 0..20 {
        for p in hits.iter().chain(misses.iter()) {
            count += hamnav_governor::segment_voxels(&origin, p, 0.2).len();
        }
    }
    let dt = (cpu_time_s() - c0) / 20.0;
    println!(
        "bare DDA (CPU): {:.3} ms per scan, {:.2} ns per voxel",
        dt * 1e3,
        dt * 1e9 / (count / 20) as f64
    );
    Ok(())
}
