//! Memory and insertion time of a 100 m x 100 m forest map built by a lawnmower flight with a
//! 16 x 360 LiDAR (30 m range), at 0.2 m and 0.1 m voxels.
//!
//! `cargo run --release -p hamnav-governor --example map_memory`

use std::time::Instant;

use hamnav_governor::{LidarPattern, MapConfig, MapTuning, OccupancyMap, SyntheticForest};
use nalgebra::Point3;

/// CPU time of this thread, seconds (`clock_gettime(CLOCK_THREAD_CPUTIME_ID)`), so that the
/// figures do not count time the thread waited for a core on a shared machine. (Not
/// `/proc/thread-self/schedstat`: the kernel refreshes it for a running thread only at
/// scheduler ticks, 4 ms here.)
fn cpu_time_s() -> f64 {
    #[repr(C)]
    struct Timespec {
        tv_sec: i64,
        tv_nsec: i64,
    }
    unsafe extern "C" {
        fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
    }
    const CLOCK_THREAD_CPUTIME_ID: i32 = 3;
    let mut ts = Timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec (64-bit Linux layout); libc is linked by std.
    if unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut ts) } == 0 {
        ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
    } else {
        f64::NAN
    }
}

fn main() -> Result<(), hamnav_governor::GovernorError> {
    let world = SyntheticForest::random(9, (0.0, 100.0), (0.0, 100.0), 0.04, &[], 0.0);
    let lidar = LidarPattern::vlp16();
    // Rows 10 m apart, a scan every 2 m, at 2 m altitude (flying between the trunks: the
    // synthetic forest has no clear rows, so the sensor simply passes through them).
    let mut origins = Vec::new();
    for row in 0..=10 {
        let y = row as f64 * 10.0;
        for k in 0..=50 {
            let x = if row % 2 == 0 { k as f64 * 2.0 } else { 100.0 - k as f64 * 2.0 };
            origins.push(Point3::new(x, y, 2.0));
        }
    }
    let scans: Vec<_> = origins.iter().map(|o| lidar.scan(&world, o)).collect();
    println!("{} trunks, {} scans of {} rays", world.trunks.len(), scans.len(), lidar.beams * lidar.azimuths);
    for (voxel, clear) in [(0.2, 30.0), (0.2, 10.0), (0.1, 30.0)] {
        let cfg = MapConfig {
            tuning: MapTuning { voxel_size_m: voxel, ..MapTuning::default() },
            clear_range_m: clear,
            ..MapConfig::default()
        };
        let mut map = OccupancyMap::new(cfg)?;
        let t = Instant::now();
        let c0 = cpu_time_s();
        for (o, (hits, misses)) in origins.iter().zip(&scans) {
            map.insert_scan(o, hits, misses)?;
        }
        let cpu = cpu_time_s() - c0;
        let dt = t.elapsed().as_secs_f64();
        println!(
            "{voxel} m voxels, clearing {clear} m: {} chunks, {} occupied voxels, {:.1} MiB, \
             {:.2} ms per scan ({:.2} ms CPU)",
            map.chunk_count(),
            map.occupied_count(),
            map.memory_bytes() as f64 / (1024.0 * 1024.0),
            1e3 * dt / scans.len() as f64,
            1e3 * cpu / scans.len() as f64
        );
    }
    Ok(())
}
