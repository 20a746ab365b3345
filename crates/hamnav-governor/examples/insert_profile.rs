//! Scan insertion timed in thread CPU time (so that the figures do not count time the thread
//! waited for a core on a shared machine), on a synthetic forest:
//!
//! 1. 16 x 360 rays (VLP-16-like), 30 m, the `MapConfig` defaults (`configs/mapping.toml`:
//!    clearing 10 m), and clearing the whole 30 m, the same scan inserted again and again
//!    (steady state);
//! 2. the same sensor with the navigation loop's map settings (`configs/navigate-forest.toml`:
//!    0.4 m inflation margin, returns beyond 10 m only clear, bounds below the crowns), on a
//!    40 m flight with a scan every 0.2 m (2 m/s at 10 Hz), from an empty map;
//! 3. 32 x 1024 rays (OS1-32-like), 30 m, at 0.2 m and 0.1 m voxels, the defaults and clearing
//!    the whole 30 m: steady state, and a flight with a scan every 1 m (10 m/s at 10 Hz,
//!    KITTI-like motion) from an empty map;
//! 4. the bare DDA walk over the rays of scan 1 (no map access), for comparison.
//!
//! `cargo run --release -p hamnav-governor --example insert_profile [-- --quick]`

use hamnav_governor::{
    Aabb, GovernorError, LidarPattern, MapConfig, MapTuning, OccupancyMap, SensorResolution, SyntheticForest,
};
use nalgebra::{Point3, Vector3};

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

type Scan = (Point3<f64>, Vec<Point3<f64>>, Vec<Point3<f64>>);

fn sensor_of(p: &LidarPattern) -> SensorResolution {
    SensorResolution::from_beams(p.azimuths, p.beams, p.max_elevation_rad - p.min_elevation_rad, 1.0)
        .unwrap_or_default()
}

/// Steady state: `scan` inserted `n` times into a map that already holds it once. Returns
/// (ms CPU per scan, DDA visits per scan, distinct voxels updated per scan).
fn steady(cfg: MapConfig, scan: &Scan, n: usize) -> Result<(f64, usize, usize), GovernorError> {
    let (o, hits, misses) = scan;
    let mut map = OccupancyMap::new(cfg)?;
    map.insert_scan(o, hits, misses)?;
    let mut best = f64::INFINITY;
    let mut stats = map.insert_scan(o, hits, misses)?;
    // Best of 5 rounds: the least disturbed by other jobs on the machine.
    for _ in 0..5 {
        let c0 = cpu_time_s();
        for _ in 0..n {
            stats = map.insert_scan(o, hits, misses)?;
        }
        best = best.min((cpu_time_s() - c0) / n as f64);
    }
    Ok((best * 1e3, stats.voxel_visits, stats.voxels_updated))
}

/// A flight from an empty map: every scan inserted once, in order. Returns (ms CPU per scan,
/// mean DDA visits per scan), best of 3 rounds.
fn flight(cfg: MapConfig, scans: &[Scan]) -> Result<(f64, usize), GovernorError> {
    let mut best = f64::INFINITY;
    let mut visits = 0;
    for _ in 0..3 {
        let mut map = OccupancyMap::new(cfg)?;
        visits = 0;
        let c0 = cpu_time_s();
        for (o, hits, misses) in scans {
            visits += map.insert_scan(o, hits, misses)?.voxel_visits;
        }
        best = best.min((cpu_time_s() - c0) / scans.len() as f64);
    }
    Ok((best * 1e3, visits / scans.len().max(1)))
}

/// Scans along the x axis from `from` every `step_m` over `length_m`, skipping origins within
/// 0.5 m of an obstacle.
fn flight_scans(
    world: &SyntheticForest,
    lidar: &LidarPattern,
    from: Point3<f64>,
    length_m: f64,
    step_m: f64,
) -> Vec<Scan> {
    let n = (length_m / step_m).round() as usize;
    (0..=n)
        .map(|k| from + Vector3::new(k as f64 * step_m, 0.0, 0.0))
        .filter(|o| world.distance(o) > 0.5)
        .map(|o| {
            let (h, m) = lidar.scan(world, &o);
            (o, h, m)
        })
        .collect()
}

fn main() -> Result<(), GovernorError> {
    let quick = std::env::args().any(|a| a == "--quick");
    let origin = Point3::new(0.0, 0.0, 2.0);
    let world = SyntheticForest::random(
        42,
        (-40.0, 90.0),
        (-40.0, 40.0),
        0.04,
        &[origin, Point3::new(50.0, 0.0, 2.0)],
        1.5,
    );
    let vlp = LidarPattern::vlp16();
    let (hits, misses) = vlp.scan(&world, &origin);
    let scan = (origin, hits, misses);

    // 1. The MapConfig defaults, steady state.
    let (ms, visits, updated) = steady(MapConfig::default(), &scan, if quick { 20 } else { 100 })?;
    println!(
        "16x360 @ 0.2 m, MapConfig defaults, steady:        {ms:7.3} ms CPU per scan, {visits} DDA visits \
         ({:.2} ns per visit), {updated} voxels updated",
        ms * 1e6 / visits.max(1) as f64
    );
    // Same, all rays cleared over their whole length (the previous default, for comparison).
    let full = MapConfig { clear_range_m: 30.0, ..MapConfig::default() };
    let (ms, visits, _) = steady(full, &scan, if quick { 20 } else { 100 })?;
    println!(
        "16x360 @ 0.2 m, clearing 30 m, steady:             {ms:7.3} ms CPU per scan, {visits} DDA visits \
         ({:.2} ns per visit)",
        ms * 1e6 / visits.max(1) as f64
    );

    // 2. The navigation loop's map settings on a 40 m flight.
    let nav = MapConfig {
        tuning: MapTuning { inflation_margin_m: 0.4, ..MapTuning::default() },
        max_range_m: 10.0,
        bounds: Some(Aabb::new(Point3::new(-31.0, -31.0, -0.5), Point3::new(81.0, 31.0, 3.3))),
        sensor: sensor_of(&vlp),
        ..MapConfig::default()
    };
    let scans = flight_scans(&world, &vlp, origin, if quick { 8.0 } else { 40.0 }, 0.2);
    let (ms, visits) = flight(nav, &scans)?;
    println!(
        "16x360 @ 0.2 m, navigation settings, flight:       {ms:7.3} ms CPU per scan ({} scans, {visits} DDA \
         visits per scan)",
        scans.len()
    );
    let (ms, visits, _) = steady(nav, &scan, if quick { 20 } else { 200 })?;
    println!(
        "16x360 @ 0.2 m, navigation settings, steady:       {ms:7.3} ms CPU per scan ({visits} DDA visits)"
    );

    // 3. 32 x 1024.
    let os1 = LidarPattern::os1_32();
    let (h, m) = os1.scan(&world, &origin);
    let big = (origin, h, m);
    let fscans = flight_scans(&world, &os1, origin, if quick { 5.0 } else { 30.0 }, 1.0);
    for voxel in [0.2, 0.1] {
        let cfg = MapConfig {
            tuning: MapTuning { voxel_size_m: voxel, ..MapTuning::default() },
            sensor: sensor_of(&os1),
            ..MapConfig::default()
        };
        let (ms, visits, _) = steady(cfg, &big, if quick { 3 } else { 10 })?;
        println!(
            "32x1024 @ {voxel} m, MapConfig defaults, steady:      {ms:7.3} ms CPU per scan ({visits} DDA visits, \
             {:.2} ns per visit)",
            ms * 1e6 / visits.max(1) as f64
        );
        let (ms, visits) = flight(cfg, &fscans)?;
        println!(
            "32x1024 @ {voxel} m, MapConfig defaults, flight:      {ms:7.3} ms CPU per scan ({} scans 1 m apart, \
             {visits} DDA visits per scan)",
            fscans.len()
        );
        let full = MapConfig { clear_range_m: 30.0, ..cfg };
        let (ms, visits, _) = steady(full, &big, if quick { 3 } else { 10 })?;
        println!(
            "32x1024 @ {voxel} m, clearing 30 m, steady:           {ms:7.3} ms CPU per scan ({visits} DDA visits, \
             {:.2} ns per visit)",
            ms * 1e6 / visits.max(1) as f64
        );
        let (ms, visits) = flight(full, &fscans)?;
        println!(
            "32x1024 @ {voxel} m, clearing 30 m, flight:           {ms:7.3} ms CPU per scan ({} scans 1 m apart, \
             {visits} DDA visits per scan)",
            fscans.len()
        );
    }

    // 4. The bare DDA walk over the rays of scan 1 (no map access).
    let (o, hits, misses) = &scan;
    let c0 = cpu_time_s();
    let mut count = 0usize;
    let rounds = if quick { 5 } else { 20 };
    for _ in 0..rounds {
        for p in hits.iter().chain(misses.iter()) {
            count += hamnav_governor::segment_voxels(o, p, 0.2).len();
        }
    }
    let dt = (cpu_time_s() - c0) / rounds as f64;
    println!(
        "bare DDA (segment_voxels, allocates):              {:7.3} ms per scan, {:.2} ns per voxel",
        dt * 1e3,
        dt * 1e9 / (count / rounds) as f64
    );
    Ok(())
}
