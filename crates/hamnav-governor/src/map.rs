//! A sparse 3D occupancy map built online from LiDAR point clouds (the map the paper's A*
//! replanning runs on, section 5).
//!
//! * Storage: chunks of 16^3 voxels in a hash map keyed by chunk coordinates, so only observed
//!   space costs memory (4 KiB of log-odds and four 512-byte bitmaps per chunk, plus 8 KiB of
//!   inflation counts for chunks near obstacles). Inside a chunk voxels are laid out linearly,
//!   `x + 16 y + 256 z`.
//! * Log-odds per voxel as `i8` fixed point (1/16 per step) with clamping, OctoMap-style:
//!   `l <- clamp(l + l_hit)` for a voxel with a return, `l <- clamp(l + l_miss)` for a voxel a ray
//!   passed through. A voxel never updated is *unknown*; otherwise it is *occupied* when
//!   `l > occupied_threshold` and *free* when not.
//! * Ray clearing: every ray from the sensor origin is walked with 3D DDA (Amanatides-Woo); the
//!   voxels it crosses before its endpoint are misses, the endpoint voxel is a hit. Clearing
//!   stops at `clear_range_m` from the origin (OctoMap's `maxrange`, but for clearing only: a
//!   return within `max_range_m` marks its voxel even when it lies farther); rays with no return
//!   (or beyond `max_range_m`) clear up to `min(no_return_clear_range_m, clear_range_m)`. Each
//!   voxel is updated at most once per scan (hits win over misses), as OctoMap does.
//! * Inflation for planning: every occupied voxel adds one to a count in all voxels whose centre
//!   lies within `robot_radius_m + inflation_margin_m` of its centre; counts change only when a
//!   voxel switches between occupied and not, so inflation is incremental.
//! * Obstacle distance (eq. dyO) from the map: see the `distance` module; the map keeps per chunk
//!   the list of its occupied voxels and, per voxel, the smallest range at which it received a
//!   return (one byte, rounded up; allocated with the chunk's first return), whose
//!   sample-spacing error `k' rho_v / (1 - k')` the distance subtracts for that voxel alone.
//! * Unknown-space distance (the `known_free` bound of eq. dyO): each chunk keeps a bitmap of
//!   its voxels observed at least once and one of the voxels a return ever fell in, with their
//!   counts, so [`OccupancyMap::uncarved_distance`] (the distance to the nearest voxel not
//!   carved free, where a surface the sensed-surface bounds miss can only be: unknown, or, with
//!   the default [`Carving::NeverHit`], once hit whatever its log-odds now) skips carved chunks
//!   and 16 x 4 x 1 blocks whole; [`OccupancyMap::assume_free_ball`] is the caller's prior of a
//!   free ball (the start).
//!
//! # Insertion speed
//!
//! Almost all of a scan's work is the DDA walk over voxels that a miss cannot change: in a map
//! that has seen the place before, nearly every voxel a ray crosses is already at the lower
//! clamp. The insertion is built around that (measured on the development machine, a loaded
//! 2-core AMD EPYC (Zen 1) VM, thread CPU time, `--example insert_profile`; a 16 x 360 forest
//! scan at 0.2 m with 30 m clearing went from 10.5-11.6 ms (13-15 ns per DDA step) to 3.4 ms
//! (4.2 ns), 2.1 ms with the default 10 m clearing; 32 x 1024 with 30 m clearing from 53 to
//! 17 ms at 0.2 m and from 123 to 33 ms at 0.1 m):
//!
//! * Each chunk keeps a bitmap of its voxels at the lower clamp. Per scan, the *scan window*
//!   (the box of chunks holding every walk) copies these bitmaps into one mask, chunk after
//!   chunk; a ray walks the mask with a DDA whose index moves by a constant within a chunk and by
//!   a branch-free jump across chunk boundaries, so a step is a compare-and-add and a bit test,
//!   and only voxels with a clear bit are looked up and updated (setting their bit, which is
//!   also the once-per-scan deduplication: no hash set, no per-scan stamps to clear). Walks that
//!   would leave the window (a box too large for one) go chunk by chunk through the chunks' own
//!   bits; a test checks that both give the same map.
//! * The axis choice of the DDA is a branch. A branch-free select (the textbook cure for the
//!   mispredictions) measured slower here: 3.75 ns against 2.25 ns per step over the rays of a
//!   forest scan, and 3.67 ns with two rays interleaved to hide its dependency chain (it is
//!   instruction-bound); the mispredicted branch (about a third of the steps, by cachegrind's
//!   model) is what is left of the step's cost.
//! * Leaving the inner loop at every chunk boundary (a mispredicted exit and a chunk lookup,
//!   some 80,000 times per 16 x 360 scan) cost a third of the time; a per-step lookup of the
//!   chunk instead cost more than it saved; hence the copied mask.
//! * The walk's length is counted exactly up front (`Dda::extent`, with a floating-point
//!   quotient corrected by integer products instead of 64-bit divisions), the per-ray setup
//!   uses one division per axis and no library `floor` (the x86-64 baseline has no `roundsd`):
//!   together a fifth of the steady-state time before.
//! * Inflation (a quarter of a scan into new space at 0.1 m): the ball kernel is applied as runs
//!   along x, consecutive counters updated as slices (10% faster on a fresh 0.1 m scan).
//! * Not kept, measured: prefetching a chunk's bitmap on entry, and an L1-resident mask in place
//!   of the real one, changed nothing (the walk is not memory-bound); a branch-free x/y choice
//!   with a branch only for the rare z steps was 7% faster in isolation and 2-5% slower in the
//!   map; applying a scan's occupancy transitions in space order (for cache reuse of
//!   overlapping inflation kernels) and a per-call table of the chunks around an inflated voxel
//!   were both slower than the plain loop (ray order already keeps neighbours together);
//!   skipping whole clamped-free chunks does not apply (with a +-15 degree field of view hardly
//!   any chunk is observed throughout: voxels above and below the beams stay unknown); a 4^3
//!   brick layout and per-voxel saturation checks (earlier attempts) did not help either.
//! * Work reduction with defined semantics: `clear_range_m` (default 10 m) bounds the clearing
//!   while returns up to `max_range_m` (30 m) are still marked. With the planner's default
//!   (unknown space free) clearing matters only to erase stale occupied voxels (spurious
//!   returns, things that moved), and those matter where the robot is about to fly; with
//!   unknown space blocked, raise it so that the planner sees free space far enough.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::distance::{ObstacleDistance, SensorResolution};
use crate::error::{GovernorError, finite_point, non_negative, positive};
use crate::grid::{Aabb, Dda, VoxelIndex, point_box_distance, voxel_center, voxel_of};

pub(crate) const CHUNK_BITS: i32 = 4;
const CHUNK_SIDE: i32 = 1 << CHUNK_BITS;
const CHUNK_MASK: i32 = CHUNK_SIDE - 1;
/// log2 of the super-chunk side in chunks.
const SUPER_BITS: i32 = 3;
pub(crate) const CHUNK_VOXELS: usize = 1 << (3 * CHUNK_BITS);
const WORDS: usize = CHUNK_VOXELS / 64;
const UNKNOWN: i8 = i8::MIN;
/// Log-odds fixed-point scale: one `i8` step is 1/16.
const LOG_ODDS_SCALE: f32 = 16.0;

/// The three states of a voxel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VoxelState {
    /// Never observed.
    Unknown,
    /// Observed, log-odds at or below the threshold.
    Free,
    /// Observed, log-odds above the threshold.
    Occupied,
}

/// The occupancy map's tuning: the parameters a user chooses, apart from those that follow from
/// the robot and the sensor ([`MapConfig`] adds them). Flattened into `MapConfig` (and into a
/// scenario's `[map]` section by the navigation crate), so its keys sit beside theirs in TOML.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MapTuning {
    /// Voxel edge length, metres.
    pub voxel_size_m: f64,
    /// Log-odds added for a return (> 0).
    pub log_odds_hit: f32,
    /// Log-odds added for a pass-through (< 0).
    pub log_odds_miss: f32,
    /// Lower clamp of the log-odds (< 0).
    pub log_odds_min: f32,
    /// Upper clamp of the log-odds (> 0).
    pub log_odds_max: f32,
    /// A voxel is occupied when its log-odds exceed this (in `[log_odds_min, log_odds_max)`).
    pub occupied_threshold: f32,
    /// How far rays with no return clear free space, metres (0 disables).
    pub no_return_clear_range_m: f64,
    /// Extra inflation margin beyond the robot radius, metres.
    pub inflation_margin_m: f64,
}

impl Default for MapTuning {
    fn default() -> Self {
        Self {
            voxel_size_m: 0.2,
            log_odds_hit: 0.85,
            log_odds_miss: -0.4,
            log_odds_min: -2.0,
            log_odds_max: 3.5,
            occupied_threshold: 0.0,
            no_return_clear_range_m: 30.0,
            inflation_margin_m: 0.15,
        }
    }
}

/// Parameters of the occupancy map: its [`MapTuning`] (flattened) and what follows from the
/// robot and the sensor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapConfig {
    /// The voxel size, the log-odds, the no-return clearing and the inflation margin.
    #[serde(flatten)]
    pub tuning: MapTuning,
    /// Returns farther than this from the origin are treated as no-returns, metres.
    pub max_range_m: f64,
    /// Free space is cleared along each ray only up to this distance from the origin, metres
    /// (OctoMap's `maxrange`, applied to clearing only): a return farther away (within
    /// `max_range_m`) still marks its voxel occupied, and the voxels between this range and the
    /// return are left as they are. 0 disables clearing. With unknown space blocked in the
    /// planner, this bounds how far ahead it sees free space.
    pub clear_range_m: f64,
    /// Robot radius for inflation, metres.
    pub robot_radius_m: f64,
    /// Optional world bounds: nothing outside is mapped and planning stays inside.
    pub bounds: Option<Aabb>,
    /// The sensor's angular resolution, for the obstacle-distance error bound.
    pub sensor: SensorResolution,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self {
            tuning: MapTuning::default(),
            max_range_m: 30.0,
            clear_range_m: 10.0,
            robot_radius_m: 0.15,
            bounds: None,
            sensor: SensorResolution::default(),
        }
    }
}

impl MapConfig {
    /// Checks every field; the error names the field and its value.
    pub fn validate(&self) -> Result<(), GovernorError> {
        positive("voxel_size_m", self.tuning.voxel_size_m)?;
        let lim = 127.0 / LOG_ODDS_SCALE;
        let check = |field, v: f32, ok: bool, reason| {
            if v.is_finite() && ok && v.abs() <= lim {
                Ok(())
            } else {
                Err(GovernorError::OutOfRange { field, value: v as f64, reason })
            }
        };
        check(
            "log_odds_hit",
            self.tuning.log_odds_hit,
            self.tuning.log_odds_hit > 0.0,
            "must be in (0, 7.9]",
        )?;
        check(
            "log_odds_miss",
            self.tuning.log_odds_miss,
            self.tuning.log_odds_miss < 0.0,
            "must be in [-7.9, 0)",
        )?;
        check(
            "log_odds_min",
            self.tuning.log_odds_min,
            self.tuning.log_odds_min < 0.0,
            "must be in [-7.9, 0)",
        )?;
        check(
            "log_odds_max",
            self.tuning.log_odds_max,
            self.tuning.log_odds_max > 0.0,
            "must be in (0, 7.9]",
        )?;
        check(
            "occupied_threshold",
            self.tuning.occupied_threshold,
            self.tuning.occupied_threshold >= self.tuning.log_odds_min
                && self.tuning.occupied_threshold < self.tuning.log_odds_max,
            "must be in [log_odds_min, log_odds_max)",
        )?;
        positive("max_range_m", self.max_range_m)?;
        non_negative("no_return_clear_range_m", self.tuning.no_return_clear_range_m)?;
        non_negative("clear_range_m", self.clear_range_m)?;
        non_negative("robot_radius_m", self.robot_radius_m)?;
        non_negative("inflation_margin_m", self.tuning.inflation_margin_m)?;
        if let Some(b) = &self.bounds {
            finite_point("bounds.min_m", &b.min_m)?;
            finite_point("bounds.max_m", &b.max_m)?;
            for k in 0..3 {
                if b.max_m[k] <= b.min_m[k] {
                    return Err(GovernorError::OutOfRange {
                        field: "bounds.max_m",
                        value: b.max_m[k],
                        reason: "each coordinate must exceed bounds.min_m",
                    });
                }
            }
        }
        self.sensor.validate()?;
        // What the voxel size makes of the other lengths, checked before anything is built:
        // the inflation kernel (every occupied voxel marks it), the DDA walk of one ray, and
        // the voxel keys (i32) across the bounds.
        let s = self.tuning.voxel_size_m;
        let n = self.inflation_radius_m() / s;
        let kernel = 4.0 / 3.0 * std::f64::consts::PI * (n + 1.0).powi(3);
        if n > MAX_INFLATION_VOXELS {
            return Err(GovernorError::TooLarge {
                field: "voxel_size_m",
                value: s,
                size: format!(
                    "an inflation kernel of about {kernel:.2e} voxels (radius {:.3} m = {n:.0} voxels)",
                    self.inflation_radius_m()
                ),
                limit: format!("a radius of {MAX_INFLATION_VOXELS} voxels"),
            });
        }
        let ray = self.max_range_m.max(self.tuning.no_return_clear_range_m).max(self.clear_range_m) / s;
        if ray > MAX_RAY_VOXELS {
            return Err(GovernorError::TooLarge {
                field: "voxel_size_m",
                value: s,
                size: format!("rays of {ray:.2e} voxels (range {:.1} m)", self.max_range_m),
                limit: format!("{MAX_RAY_VOXELS:.0e} voxels per ray"),
            });
        }
        if let Some(b) = &self.bounds {
            let cells = (0..3).map(|k| (b.max_m[k] - b.min_m[k]) / s).fold(0.0, f64::max);
            let reach = (0..3).map(|k| b.max_m[k].abs().max(b.min_m[k].abs()) / s).fold(0.0, f64::max);
            if reach > MAX_KEY_VOXELS {
                return Err(GovernorError::TooLarge {
                    field: "voxel_size_m",
                    value: s,
                    size: format!(
                        "map bounds {cells:.2e} voxels across, reaching {reach:.2e} voxels from the origin"
                    ),
                    limit: format!("{MAX_KEY_VOXELS:.0e} voxels from the origin"),
                });
            }
        }
        Ok(())
    }

    /// The inflation radius `robot_radius_m + inflation_margin_m`.
    pub fn inflation_radius_m(&self) -> f64 {
        self.robot_radius_m + self.tuning.inflation_margin_m
    }
}

/// The largest inflation radius, in voxels (a kernel of about 1.1 million voxels).
const MAX_INFLATION_VOXELS: f64 = 64.0;
/// The most voxels one ray may walk.
const MAX_RAY_VOXELS: f64 = 1e5;
/// The farthest a map voxel may lie from the origin, in voxels (well inside the i32 keys).
const MAX_KEY_VOXELS: f64 = 1e8;

/// Counts from one [`OccupancyMap::insert_scan`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct InsertStats {
    /// Rays that ended in a return inside range (and bounds).
    pub hits: usize,
    /// Rays traced only to clear free space (no return or beyond range).
    pub clearing_rays: usize,
    /// Points skipped: non-finite, at the origin, or absurdly far out.
    pub skipped: usize,
    /// DDA steps walked (voxel visits before deduplication).
    pub voxel_visits: usize,
    /// Distinct voxels updated.
    pub voxels_updated: usize,
    /// Voxels that became occupied.
    pub newly_occupied: usize,
    /// Voxels that stopped being occupied.
    pub newly_freed: usize,
}

/// A chunk's log-odds, cache-line aligned.
#[repr(C, align(64))]
struct LogOdds([i8; CHUNK_VOXELS]);

impl std::ops::Deref for LogOdds {
    type Target = [i8; CHUNK_VOXELS];
    fn deref(&self) -> &Self::Target {
        &self.0
    }
}

impl std::ops::DerefMut for LogOdds {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut self.0
    }
}

/// One bit per voxel of a chunk (bit `l % 64` of word `l / 64` for local index `l`, so that
/// word `w` holds the rows `y = 4 (w % 4) ..= 4 (w % 4) + 3` of layer `z = w / 4`, 16 bits
/// each), cache-line aligned.
#[repr(C, align(64))]
struct Bits([u64; WORDS]);

impl Bits {
    #[inline(always)]
    fn get(&self, l: usize) -> bool {
        self.0[l >> 6] & (1u64 << (l & 63)) != 0
    }
    #[inline(always)]
    fn set(&mut self, l: usize) {
        self.0[l >> 6] |= 1u64 << (l & 63);
    }
    #[inline(always)]
    fn unset(&mut self, l: usize) {
        self.0[l >> 6] &= !(1u64 << (l & 63));
    }
}

struct Chunk {
    key: [i32; 3],
    log_odds: Box<LogOdds>,
    inflation: Option<Box<[u16; CHUNK_VOXELS]>>,
    /// Local indices of the occupied voxels.
    occupied: Vec<u16>,
    /// Per voxel, the smallest range of a return that fell in it, quantized (see
    /// [`RangeCode`]); allocated with the chunk's first return.
    range_q: Option<Box<[u8; CHUNK_VOXELS]>>,
    /// An upper bound of `range_q` over the occupied voxels (for pruning distance queries).
    range_bound_q: u8,
    /// Voxels at the lower clamp: a miss changes none of them (the scan mask starts from these).
    at_min: Bits,
    /// Voxels observed at least once (no longer unknown): what the unknown-space distance reads.
    known: Bits,
    /// Voxels of the chunk still unknown (`CHUNK_VOXELS` minus the set bits of `known`).
    unknown_count: u16,
    /// Voxels that a return has ever fallen in (whatever their log-odds now).
    hit: Bits,
    /// The voxels of `hit` that are not occupied now: what the [`Carving::NeverHit`] distance
    /// reads (an occupied voxel is the map's sensed-surface bound's, lower at its box).
    hit_free: Bits,
    /// The set bits of `hit_free`.
    hit_free_count: u16,
    /// Voxels updated in the current scan by a hit (or by a miss, on the path without a scan
    /// mask); cleared after the scan.
    seen: Bits,
    /// Whether the chunk is in the current scan's list of chunks with `seen` bits.
    touched: bool,
    /// Whether the chunk is listed in its super-chunk's list of chunks with occupied voxels.
    indexed: bool,
}

impl Chunk {
    fn new(key: [i32; 3]) -> Self {
        Self {
            key,
            log_odds: Box::new(LogOdds([UNKNOWN; CHUNK_VOXELS])),
            inflation: None,
            occupied: Vec::new(),
            range_q: None,
            range_bound_q: 0,
            at_min: Bits([0; WORDS]),
            known: Bits([0; WORDS]),
            unknown_count: CHUNK_VOXELS as u16,
            hit: Bits([0; WORDS]),
            hit_free: Bits([0; WORDS]),
            hit_free_count: 0,
            seen: Bits([0; WORDS]),
            touched: false,
            indexed: false,
        }
    }

    /// Records that a return fell in local voxel `l`, which is now occupied or not.
    #[inline]
    fn mark_hit(&mut self, l: usize, occupied: bool) {
        self.hit.set(l);
        self.set_hit_free(l, !occupied);
    }

    /// Sets or clears local voxel `l`'s bit of `hit_free`, keeping the count.
    #[inline]
    fn set_hit_free(&mut self, l: usize, on: bool) {
        if self.hit_free.get(l) != on {
            if on {
                self.hit_free.set(l);
                self.hit_free_count += 1;
            } else {
                self.hit_free.unset(l);
                self.hit_free_count -= 1;
            }
        }
    }

    /// Writes log-odds `new` at local index `l`, keeping the lower-clamp bitmap in step.
    #[inline]
    fn write(&mut self, l: usize, new: i8, min_q: i8) {
        // (Every written value lies within the clamps, above UNKNOWN: a voxel once observed
        // stays known.)
        if self.log_odds[l] == UNKNOWN {
            self.known.set(l);
            self.unknown_count -= 1;
        }
        self.log_odds[l] = new;
        if new == min_q {
            self.at_min.set(l);
        } else {
            self.at_min.unset(l);
        }
    }
}

/// The per-voxel record of the obstacle-distance error bound: the smallest range at which a
/// voxel received a return, rounded *up* to a multiple of `max_range_m / 254` and stored in a
/// byte (1..=254), with the distance error `e(rho) = k' rho / (1 - k')` of each code
/// precomputed (see the `distance` module). Code 0 is exact (a prior from
/// [`OccupancyMap::set_voxel`]), 255 is "no return" (and costs the largest error if it is ever
/// read for an occupied voxel).
#[derive(Debug, Clone)]
struct RangeCode {
    inv_step: f64,
    error_m: Box<[f64; 256]>,
}

impl RangeCode {
    const NONE: u8 = 255;
    const EXACT: u8 = 0;
    const LARGEST: u8 = 254;

    fn new(max_range_m: f64, return_error_per_m: f64) -> Self {
        let step = max_range_m / Self::LARGEST as f64;
        let mut error_m = Box::new([0.0; 256]);
        for (q, e) in error_m.iter_mut().enumerate() {
            *e = return_error_per_m * step * q.min(Self::LARGEST as usize) as f64;
        }
        error_m[Self::NONE as usize] = return_error_per_m * max_range_m;
        Self { inv_step: 1.0 / step, error_m }
    }

    /// The code of a return at `range_m` (in `(0, max_range_m]`): rounded up, so that the
    /// decoded range is never below the true one.
    #[inline]
    fn encode(&self, range_m: f64) -> u8 {
        (range_m * self.inv_step * (1.0 + 1e-12)).ceil().clamp(1.0, Self::LARGEST as f64) as u8
    }

    /// The distance error of code `q`, metres.
    #[inline(always)]
    fn error_m(&self, q: u8) -> f64 {
        self.error_m[q as usize]
    }
}

/// A multiplicative hash for packed chunk keys.
#[derive(Default)]
pub(crate) struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(b as u64);
        }
    }
    #[inline]
    fn write_u64(&mut self, x: u64) {
        let h = (self.0 ^ x).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        self.0 = h ^ (h >> 31);
    }
}

pub(crate) type KeyMap<V> = HashMap<u64, V, BuildHasherDefault<KeyHasher>>;

#[inline]
pub(crate) fn pack_key(c: [i32; 3]) -> u64 {
    const M: u64 = (1 << 21) - 1;
    ((c[0] as u64 & M) << 42) | ((c[1] as u64 & M) << 21) | (c[2] as u64 & M)
}

#[inline]
pub(crate) fn chunk_of(v: VoxelIndex) -> [i32; 3] {
    [v[0] >> CHUNK_BITS, v[1] >> CHUNK_BITS, v[2] >> CHUNK_BITS]
}

/// The local index of voxel `v` in its chunk: `x + 16 y + 256 z` for chunk-local coordinates
/// (linear, so that a row of 16 voxels along x is 16 consecutive bits of a bitmap).
#[inline]
pub(crate) fn local_of(v: VoxelIndex) -> usize {
    let m = CHUNK_MASK as usize;
    (v[0] as usize & m) | ((v[1] as usize & m) << CHUNK_BITS) | ((v[2] as usize & m) << (2 * CHUNK_BITS))
}

#[inline]
pub(crate) fn voxel_from(key: [i32; 3], local: usize) -> VoxelIndex {
    let l = local as i32;
    [
        (key[0] << CHUNK_BITS) | (l & CHUNK_MASK),
        (key[1] << CHUNK_BITS) | ((l >> CHUNK_BITS) & CHUNK_MASK),
        (key[2] << CHUNK_BITS) | (l >> (2 * CHUNK_BITS)),
    ]
}

#[derive(Default)]
struct ChunkStore {
    chunks: Vec<Chunk>,
    index: KeyMap<u32>,
}

impl ChunkStore {
    #[inline]
    fn find(&self, key: [i32; 3]) -> Option<u32> {
        self.index.get(&pack_key(key)).copied()
    }

    #[inline]
    fn get_or_create(&mut self, key: [i32; 3]) -> u32 {
        let n = self.chunks.len() as u32;
        let chunks = &mut self.chunks;
        *self.index.entry(pack_key(key)).or_insert_with(|| {
            chunks.push(Chunk::new(key));
            n
        })
    }
}

/// The scan window: the box of chunks that holds every walk and every hit of one scan, with
/// the slot of each chunk (a dense array instead of hashing) and the scan mask, one bit per
/// voxel of the box: set when a miss there is to be skipped, because the voxel is at the
/// lower clamp (a miss changes nothing) or was already updated in this scan (one update per
/// voxel per scan). The mask is built by copying the chunks' lower-clamp bitmaps; rays walk
/// it without chunk lookups, and only voxels with a clear bit take the update path, which
/// sets it.
#[derive(Default)]
struct ScanWindow {
    /// Lowest chunk of the box.
    lo: [i32; 3],
    /// Box size in chunks (all 0: no window).
    dims: [usize; 3],
    /// Per chunk of the box (x fastest), its slot in the store or `EMPTY`.
    slots: Vec<u32>,
    /// The scan mask, chunk by chunk: the 4096 bits of box chunk `s` (x fastest) from bit
    /// `4096 s`, each chunk's in the layout of [`local_of`].
    mask: Vec<u64>,
}

impl ScanWindow {
    const EMPTY: u32 = u32::MAX;
    /// At most this many mask bits (16 MiB); a larger box takes the path without a window.
    const MAX_BITS: u64 = 1 << 27;

    /// Covers chunks `lo ..= hi` and builds the slots and the mask from the store, or covers
    /// nothing when the box is larger than `max_bits` voxels. Returns whether it covers.
    fn cover(&mut self, lo: [i32; 3], hi: [i32; 3], store: &ChunkStore, max_bits: u64) -> bool {
        let dims: [i64; 3] = std::array::from_fn(|k| (hi[k] as i64 - lo[k] as i64 + 1).max(0));
        let chunks = dims.iter().product::<i64>() as u64;
        if chunks == 0 || chunks * CHUNK_VOXELS as u64 > max_bits {
            self.dims = [0; 3];
            return false;
        }
        self.lo = lo;
        self.dims = dims.map(|d| d as usize);
        self.slots.clear();
        self.slots.resize(chunks as usize, Self::EMPTY);
        let words = chunks as usize * WORDS;
        self.mask.clear();
        self.mask.resize(words, 0);
        for s in 0..self.slots.len() {
            let key = self.key_of(s);
            if let Some(ci) = store.find(key) {
                self.slots[s] = ci;
                self.mask[WORDS * s..WORDS * (s + 1)].copy_from_slice(&store.chunks[ci as usize].at_min.0);
            }
        }
        true
    }

    /// The chunk key of box chunk `s`.
    #[inline]
    fn key_of(&self, s: usize) -> [i32; 3] {
        box_key(self.lo, self.dims, s)
    }

    /// The box-relative coordinates of voxel `v`, if it lies in the box.
    #[inline]
    fn relative(&self, v: VoxelIndex) -> Option<[usize; 3]> {
        let mut r = [0usize; 3];
        for k in 0..3 {
            let d = v[k] as i64 - ((self.lo[k] as i64) << CHUNK_BITS);
            if d < 0 || d >= (self.dims[k] << CHUNK_BITS) as i64 {
                return None;
            }
            r[k] = d as usize;
        }
        Some(r)
    }

    /// The box chunk of box-relative voxel `r`.
    #[inline(always)]
    fn block(&self, r: [usize; 3]) -> usize {
        let b = CHUNK_BITS as usize;
        (r[0] >> b) + self.dims[0] * ((r[1] >> b) + self.dims[1] * (r[2] >> b))
    }

    /// The mask bit of box-relative voxel `r`.
    #[inline(always)]
    fn bit(&self, r: [usize; 3]) -> usize {
        let m = CHUNK_MASK as usize;
        CHUNK_VOXELS * self.block(r)
            + ((r[0] & m) | ((r[1] & m) << CHUNK_BITS) | ((r[2] & m) << (2 * CHUNK_BITS)))
    }

    /// The slot of the chunk holding box-relative voxel `r`, created in `store` if needed.
    #[inline(always)]
    fn chunk(&mut self, r: [usize; 3], store: &mut ChunkStore) -> u32 {
        let s = self.block(r);
        let ci = self.slots[s];
        if ci != Self::EMPTY {
            return ci;
        }
        let ci = store.get_or_create(self.key_of(s));
        self.slots[s] = ci;
        ci
    }
}

/// A kernel (offsets in `dz`, `dy`, `dx` order) as runs along x: `[dy, dz, first dx, last dx]`.
fn kernel_runs(kernel: &[[i32; 3]]) -> Vec<[i32; 4]> {
    let mut runs: Vec<[i32; 4]> = Vec::new();
    for o in kernel {
        match runs.last_mut() {
            Some(r) if r[0] == o[1] && r[1] == o[2] && r[3] + 1 == o[0] => r[3] = o[0],
            _ => runs.push([o[1], o[2], o[0], o[0]]),
        }
    }
    runs
}

/// The chunk key of chunk `s` (x fastest) of the box of `dims` chunks from chunk `lo`.
#[inline]
fn box_key(lo: [i32; 3], dims: [usize; 3], s: usize) -> [i32; 3] {
    let (d0, d1) = (dims[0], dims[1]);
    [lo[0] + (s % d0) as i32, lo[1] + (s / d0 % d1) as i32, lo[2] + (s / (d0 * d1)) as i32]
}

/// Parameters of a per-scan update, copied out of the map for the hot loops.
#[derive(Clone, Copy)]
struct UpdateParams {
    hit_q: i16,
    miss_q: i16,
    min_q: i16,
    max_q: i16,
    threshold_q: i16,
}

/// Applies one scan: each voxel at most once, hits first so that they win over misses,
/// misses fused into the DDA walk, and a miss on a voxel at the lower clamp skipped (it would
/// change nothing). With a scan window the walks test the window's mask; without one (a box
/// too large for it) they go chunk by chunk and test the chunks' `seen` and `at_min` bits.
struct Updater<'a> {
    store: &'a mut ChunkStore,
    window: &'a mut ScanWindow,
    touched: &'a mut Vec<u32>,
    transitions: &'a mut Vec<(VoxelIndex, bool)>,
    p: UpdateParams,
    visits: u64,
    updated: usize,
    /// The map-wide upper bound of the occupied voxels' range codes.
    range_bound_q: u8,
}

impl<'a> Updater<'a> {
    /// The chunk with key `key`, created if needed.
    #[inline]
    fn chunk_index(&mut self, key: [i32; 3]) -> u32 {
        let v = [key[0] << CHUNK_BITS, key[1] << CHUNK_BITS, key[2] << CHUNK_BITS];
        match self.window.relative(v) {
            Some(r) => self.window.chunk(r, self.store),
            None => self.store.get_or_create(key),
        }
    }

    /// Marks `chunk` as having `seen` bits to clear after the scan.
    #[inline]
    fn touch(touched: &mut Vec<u32>, chunk: &mut Chunk, ci: u32) {
        if !chunk.touched {
            chunk.touched = true;
            touched.push(ci);
        }
    }

    /// A return in voxel `v` at quantized range `range_q`.
    fn hit(&mut self, v: VoxelIndex, range_q: u8) {
        let ci = self.chunk_index(chunk_of(v));
        let p = self.p;
        let chunk = &mut self.store.chunks[ci as usize];
        let l = local_of(v);
        let ranges = chunk.range_q.get_or_insert_with(|| Box::new([RangeCode::NONE; CHUNK_VOXELS]));
        ranges[l] = ranges[l].min(range_q);
        let nearest_q = ranges[l];
        if chunk.seen.get(l) {
            // A second return in this voxel in this scan: the log-odds were updated once; if
            // the voxel is occupied, the bound already covers its (now smaller) range.
            return;
        }
        chunk.seen.set(l);
        Self::touch(self.touched, chunk, ci);
        // Misses skip this voxel from now on: hits win.
        if let Some(r) = self.window.relative(v) {
            let b = self.window.bit(r);
            self.window.mask[b >> 6] |= 1u64 << (b & 63);
        }
        let old = chunk.log_odds[l];
        let base = if old == UNKNOWN { 0 } else { old as i16 };
        let new = (base + p.hit_q).min(p.max_q);
        if new as i8 != old {
            self.updated += 1;
            chunk.write(l, new as i8, p.min_q as i8);
        }
        chunk.mark_hit(l, new > p.threshold_q);
        // UNKNOWN (-128) is below every threshold, so `old > threshold` means "was occupied".
        if (old as i16) <= p.threshold_q && new > p.threshold_q {
            chunk.occupied.push(l as u16);
            self.transitions.push((v, true));
        }
        if new > p.threshold_q && nearest_q > chunk.range_bound_q {
            chunk.range_bound_q = nearest_q;
            self.range_bound_q = self.range_bound_q.max(nearest_q);
        }
    }

    /// A miss on local voxel `l` of `chunk`, which is not at the lower clamp and was not
    /// updated in this scan.
    #[inline(always)]
    fn miss(chunk: &mut Chunk, l: usize, p: &UpdateParams, transitions: &mut Vec<(VoxelIndex, bool)>) {
        let old = chunk.log_odds[l];
        let base = if old == UNKNOWN { 0 } else { old as i16 };
        let new = (base + p.miss_q).max(p.min_q);
        chunk.write(l, new as i8, p.min_q as i8);
        if old as i16 > p.threshold_q && new <= p.threshold_q {
            freed(chunk, l, transitions);
        }
    }

    /// Misses along `walk`: every voxel it visits, but the last one unless `INCLUDE_LAST`.
    #[inline(always)]
    fn trace<const INCLUDE_LAST: bool>(&mut self, walk: &Walk) {
        self.visits += walk.steps + INCLUDE_LAST as u64;
        let inside = self.window.relative(walk.dda.idx).zip(self.window.relative(walk.far));
        match inside {
            Some((start, _)) => self.walk_mask::<INCLUDE_LAST>(walk, start),
            None => self.walk_chunks::<INCLUDE_LAST>(walk),
        }
    }

    /// [`Self::trace`] on the scan window's mask, from box-relative voxel `start` (the walk's
    /// box lies in the window). A step is the DDA's compare-and-add, a (branch-free) move of
    /// the mask index within or across chunks, and a bit test; only voxels with a clear bit go
    /// to their chunk.
    ///
    /// The axis choice is a plain branch, not a branch-free select: along a ray the pattern of
    /// axes is nearly periodic, the branch predictor learns much of it, and speculation then
    /// runs the steps without waiting for the compare chain. Measured on the development
    /// machine (AMD EPYC, Zen 1) over the rays of a 16 x 360 forest scan, with the per-voxel
    /// bit test: branchy 2.25 ns per step, branch-free 3.75 ns (instruction-bound: two rays
    /// interleaved gave 3.67 ns). Walking chunk by chunk instead (leaving the loop at every
    /// chunk boundary, some 80,000 times per scan) cost 5 ns per step in all.
    #[inline(never)]
    fn walk_mask<const INCLUDE_LAST: bool>(&mut self, walk: &Walk, start: [usize; 3]) {
        let dda = &walk.dda;
        let mut left = walk.steps;
        let dt = dda.dt;
        let mut t = dda.t;
        let p = self.p;
        // Per axis: the mask-index move of a step inside a chunk and of a step into the next
        // chunk (wrapping: a negative move is a large unsigned add), and the chunk-local
        // coordinate from which a step leaves the chunk.
        let dims = self.window.dims;
        let block = [1, dims[0], dims[0] * dims[1]].map(|b| b * CHUNK_VOXELS);
        let mv = |k: usize| {
            let inner = 1usize << (CHUNK_BITS as usize * k);
            let across = block[k] - CHUNK_MASK as usize * inner;
            if dda.step[k] < 0 {
                (inner.wrapping_neg(), across.wrapping_neg(), 0)
            } else {
                (inner, across, CHUNK_MASK as usize)
            }
        };
        let ((ix, jx, ex), (iy, jy, ey), (iz, jz, ez)) = (mv(0), mv(1), mv(2));
        let m = CHUNK_MASK as usize;
        let b = CHUNK_BITS as usize;
        let mut i = self.window.bit(start);
        let mut updated = 0usize;
        let window_lo = self.window.lo;
        let ScanWindow { slots, mask, .. } = &mut *self.window;
        loop {
            if (INCLUDE_LAST || left != 0) && mask[i >> 6] & (1u64 << (i & 63)) == 0 {
                mask[i >> 6] |= 1u64 << (i & 63);
                updated += 1;
                // Mask bit i: box chunk i / 4096, local index i % 4096.
                let s = i >> (3 * b);
                let mut ci = slots[s];
                if ci == ScanWindow::EMPTY {
                    ci = self.store.get_or_create(box_key(window_lo, dims, s));
                    slots[s] = ci;
                }
                Self::miss(&mut self.store.chunks[ci as usize], i & (CHUNK_VOXELS - 1), &p, self.transitions);
            }
            if left == 0 {
                break;
            }
            left -= 1;
            // Ties as in `dda_select`: z before y before x. The chunk-local coordinates are bit
            // fields of the mask index.
            if t[0] < t[1] && t[0] < t[2] {
                t[0] += dt[0];
                i = i.wrapping_add(if i & m == ex { jx } else { ix });
            } else if t[0] >= t[1] && t[1] < t[2] {
                t[1] += dt[1];
                i = i.wrapping_add(if (i >> b) & m == ey { jy } else { iy });
            } else {
                t[2] += dt[2];
                i = i.wrapping_add(if (i >> (2 * b)) & m == ez { jz } else { iz });
            }
        }
        self.updated += updated;
    }

    /// [`Self::trace`] without the window's mask: chunk by chunk, each looked up when the walk
    /// enters it, testing the chunk's `seen` and `at_min` bits (the reference the masked walk
    /// is tested against, and the path for a scan box too large for a window).
    #[inline(never)]
    fn walk_chunks<const INCLUDE_LAST: bool>(&mut self, walk: &Walk) {
        let dda = &walk.dda;
        let mut left = walk.steps;
        let dt = dda.dt;
        let mut t = dda.t;
        let mut idx = dda.idx;
        let p = self.p;
        'chunks: loop {
            let key = chunk_of(idx);
            let ci = self.chunk_index(key);
            let chunk = &mut self.store.chunks[ci as usize];
            let (mut x, mut y, mut z) = (idx[0] & CHUNK_MASK, idx[1] & CHUNK_MASK, idx[2] & CHUNK_MASK);
            loop {
                let l = (x | (y << CHUNK_BITS) | (z << (2 * CHUNK_BITS))) as usize;
                if (INCLUDE_LAST || left != 0) && !chunk.at_min.get(l) && !chunk.seen.get(l) {
                    chunk.seen.set(l);
                    Self::touch(self.touched, chunk, ci);
                    self.updated += 1;
                    Self::miss(chunk, l, &p, self.transitions);
                }
                if left == 0 {
                    break 'chunks;
                }
                left -= 1;
                if t[0] < t[1] && t[0] < t[2] {
                    t[0] += dt[0];
                    x += dda.step[0];
                } else if t[0] >= t[1] && t[1] < t[2] {
                    t[1] += dt[1];
                    y += dda.step[1];
                } else {
                    t[2] += dt[2];
                    z += dda.step[2];
                }
                if (x | y | z) as u32 > CHUNK_MASK as u32 {
                    break;
                }
            }
            idx = [(key[0] << CHUNK_BITS) + x, (key[1] << CHUNK_BITS) + y, (key[2] << CHUNK_BITS) + z];
        }
    }
}

/// Bookkeeping for a voxel that a miss turned from occupied to free (rare: kept out of the
/// walk's loop).
#[cold]
#[inline(never)]
fn freed(chunk: &mut Chunk, l: usize, transitions: &mut Vec<(VoxelIndex, bool)>) {
    if let Some(pos) = chunk.occupied.iter().position(|&x| x as usize == l) {
        chunk.occupied.swap_remove(pos);
    }
    // Its returns are stale (the space is free now): a later return starts afresh. For the
    // carving it stays a voxel that held a return.
    if let Some(r) = chunk.range_q.as_mut() {
        r[l] = RangeCode::NONE;
    }
    chunk.set_hit_free(l, chunk.hit.get(l));
    transitions.push((voxel_from(chunk.key, l), false));
}

/// A DDA walk with its number of steps and the far corner of its box (see [`Dda::extent`]).
struct Walk {
    dda: Dda,
    steps: u64,
    far: VoxelIndex,
}

/// Per-scan buffers, kept between scans to save the allocations.
#[derive(Default)]
struct ScanScratch {
    /// Hit voxels and the quantized ranges of their returns.
    hit_voxels: Vec<(VoxelIndex, u8)>,
    /// Walks up to a return (its voxel excluded).
    hit_walks: Vec<Walk>,
    /// Walks that only clear (their last voxel included).
    clear_walks: Vec<Walk>,
    /// Bounding box of the walks' boxes.
    lo: VoxelIndex,
    hi: VoxelIndex,
}

impl ScanScratch {
    fn clear(&mut self) {
        self.hit_voxels.clear();
        self.hit_walks.clear();
        self.clear_walks.clear();
        self.lo = [i32::MAX; 3];
        self.hi = [i32::MIN; 3];
    }
}

/// The occupancy map. See the module docs.
pub struct OccupancyMap {
    config: MapConfig,
    inv_voxel: f64,
    hit_q: i16,
    miss_q: i16,
    min_q: i16,
    max_q: i16,
    threshold_q: i16,
    store: ChunkStore,
    window: ScanWindow,
    /// Largest scan window, voxels (a knob for tests of the path without a window).
    max_window_bits: u64,
    scratch: ScanScratch,
    touched: Vec<u32>,
    transitions: Vec<(VoxelIndex, bool)>,
    kernel: Vec<[i32; 3]>,
    /// The kernel as runs along x: `[dy, dz, first dx, last dx]`.
    kernel_runs: Vec<[i32; 4]>,
    /// Super-chunks (8^3 chunks) -> chunks with occupied voxels, for distance queries.
    supers: KeyMap<Vec<u32>>,
    occupied_count: usize,
    /// The per-voxel range quantization and its distance errors.
    range_code: RangeCode,
    /// An upper bound of the range codes of all occupied voxels.
    range_bound_q: u8,
    scans: u64,
}

impl std::fmt::Debug for OccupancyMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OccupancyMap")
            .field("voxel_size_m", &self.config.tuning.voxel_size_m)
            .field("chunks", &self.store.chunks.len())
            .field("occupied_voxels", &self.occupied_count)
            .field("scans", &self.scans)
            .finish()
    }
}

impl OccupancyMap {
    /// An empty map (everything unknown).
    pub fn new(config: MapConfig) -> Result<Self, GovernorError> {
        config.validate()?;
        let q = |v: f32| (v * LOG_ODDS_SCALE).round() as i16;
        let s = config.tuning.voxel_size_m;
        let r = config.inflation_radius_m();
        let n = (r / s).floor() as i32;
        let mut kernel = Vec::new();
        for dz in -n..=n {
            for dy in -n..=n {
                for dx in -n..=n {
                    let d2 = ((dx * dx + dy * dy + dz * dz) as f64) * s * s;
                    if d2 <= r * r * (1.0 + 1e-12) {
                        kernel.push([dx, dy, dz]);
                    }
                }
            }
        }
        let range_code = RangeCode::new(config.max_range_m, config.sensor.return_error_per_m());
        Ok(Self {
            inv_voxel: 1.0 / s,
            hit_q: q(config.tuning.log_odds_hit).max(1),
            miss_q: q(config.tuning.log_odds_miss).min(-1),
            min_q: q(config.tuning.log_odds_min),
            max_q: q(config.tuning.log_odds_max),
            threshold_q: q(config.tuning.occupied_threshold),
            config,
            store: ChunkStore::default(),
            window: ScanWindow::default(),
            max_window_bits: ScanWindow::MAX_BITS,
            scratch: ScanScratch::default(),
            touched: Vec::new(),
            transitions: Vec::new(),
            kernel_runs: kernel_runs(&kernel),
            kernel,
            supers: KeyMap::default(),
            occupied_count: 0,
            range_code,
            range_bound_q: 0,
            scans: 0,
        })
    }

    /// The parameters.
    pub fn config(&self) -> &MapConfig {
        &self.config
    }

    /// Voxel edge length, metres.
    pub fn voxel_size_m(&self) -> f64 {
        self.config.tuning.voxel_size_m
    }

    /// The voxel containing `p` (`None` if `p` is non-finite or absurdly far out).
    pub fn voxel_index(&self, p: &Point3<f64>) -> Option<VoxelIndex> {
        if p.iter().all(|v| v.is_finite()) { voxel_of(p, self.inv_voxel) } else { None }
    }

    /// The centre of voxel `v`, metres.
    pub fn voxel_center(&self, v: VoxelIndex) -> Point3<f64> {
        voxel_center(v, self.config.tuning.voxel_size_m)
    }

    /// Whether voxel `v`'s centre lies inside the configured bounds (always true without bounds).
    pub fn in_bounds(&self, v: VoxelIndex) -> bool {
        self.config.bounds.is_none_or(|b| b.contains(&self.voxel_center(v)))
    }

    /// Scans inserted so far.
    pub fn scans_inserted(&self) -> u64 {
        self.scans
    }

    /// Number of occupied voxels.
    pub fn occupied_count(&self) -> usize {
        self.occupied_count
    }

    /// Number of allocated chunks (16^3 voxels each).
    pub fn chunk_count(&self) -> usize {
        self.store.chunks.len()
    }

    /// Heap memory held by the map, bytes (chunks, inflation counts, lists, index and scratch).
    pub fn memory_bytes(&self) -> usize {
        let mut total = self.store.chunks.capacity() * std::mem::size_of::<Chunk>();
        for c in &self.store.chunks {
            total += CHUNK_VOXELS;
            if c.inflation.is_some() {
                total += CHUNK_VOXELS * 2;
            }
            if c.range_q.is_some() {
                total += CHUNK_VOXELS;
            }
            total += c.occupied.capacity() * 2;
        }
        total += self.store.index.capacity() * (8 + 4 + 1);
        total
    }

    /// The state of voxel `v`.
    pub fn state_at(&self, v: VoxelIndex) -> VoxelState {
        match self.store.find(chunk_of(v)) {
            Some(ci) => self.classify(self.store.chunks[ci as usize].log_odds[local_of(v)]),
            None => VoxelState::Unknown,
        }
    }

    /// The state of the voxel containing `p` (unknown for non-finite `p`).
    pub fn state(&self, p: &Point3<f64>) -> VoxelState {
        self.voxel_index(p).map_or(VoxelState::Unknown, |v| self.state_at(v))
    }

    /// Log-odds of voxel `v` (`None` if unknown).
    pub fn log_odds_at(&self, v: VoxelIndex) -> Option<f32> {
        let ci = self.store.find(chunk_of(v))?;
        let l = self.store.chunks[ci as usize].log_odds[local_of(v)];
        (l != UNKNOWN).then(|| l as f32 / LOG_ODDS_SCALE)
    }

    /// Whether a return has ever fallen in voxel `v` (whatever its state now).
    pub fn ever_hit_at(&self, v: VoxelIndex) -> bool {
        self.store.find(chunk_of(v)).is_some_and(|ci| self.store.chunks[ci as usize].hit.get(local_of(v)))
    }

    /// Whether voxel `v` lies within the inflation radius of an occupied voxel (centre to centre).
    pub fn is_inflated_at(&self, v: VoxelIndex) -> bool {
        match self.store.find(chunk_of(v)) {
            Some(ci) => {
                self.store.chunks[ci as usize].inflation.as_ref().is_some_and(|inf| inf[local_of(v)] > 0)
            }
            None => false,
        }
    }

    /// Whether the voxel containing `p` is inflated.
    pub fn is_inflated(&self, p: &Point3<f64>) -> bool {
        self.voxel_index(p).is_some_and(|v| self.is_inflated_at(v))
    }

    /// State and inflation of voxel `v`, using and updating a one-chunk cache (for tight loops).
    #[inline]
    pub(crate) fn cell_cached(&self, v: VoxelIndex, cache: &mut CellCache) -> (VoxelState, bool) {
        let key = chunk_of(v);
        if key != cache.key {
            cache.key = key;
            cache.chunk = self.store.find(key);
        }
        match cache.chunk {
            Some(ci) => {
                let c = &self.store.chunks[ci as usize];
                let l = local_of(v);
                (self.classify(c.log_odds[l]), c.inflation.as_ref().is_some_and(|inf| inf[l] > 0))
            }
            None => (VoxelState::Unknown, false),
        }
    }

    /// Index of the chunk with key `key`, if allocated (for the planner's block cache).
    #[inline]
    pub(crate) fn chunk_slot(&self, key: [i32; 3]) -> Option<u32> {
        self.store.find(key)
    }

    /// State and inflation of local voxel `l` of chunk `slot` (from [`Self::chunk_slot`]).
    #[inline]
    pub(crate) fn chunk_cell(&self, slot: u32, l: usize) -> (VoxelState, bool) {
        let c = &self.store.chunks[slot as usize];
        (self.classify(c.log_odds[l]), c.inflation.as_ref().is_some_and(|inf| inf[l] > 0))
    }

    #[inline]
    fn classify(&self, l: i8) -> VoxelState {
        if l == UNKNOWN {
            VoxelState::Unknown
        } else if l as i16 > self.threshold_q {
            VoxelState::Occupied
        } else {
            VoxelState::Free
        }
    }

    /// All occupied voxels, sorted.
    pub fn occupied_voxels(&self) -> Vec<VoxelIndex> {
        let mut out = Vec::with_capacity(self.occupied_count);
        for c in &self.store.chunks {
            out.extend(c.occupied.iter().map(|&l| voxel_from(c.key, l as usize)));
        }
        out.sort_unstable();
        out
    }

    /// Inserts one scan taken from `origin` (world frame): `hits` are returns, `no_returns` are
    /// points along rays that returned nothing (e.g. the ray's endpoint at maximum range; only
    /// their direction matters). Free space is cleared along every ray up to `clear_range_m`
    /// from the origin: a return within that range clears its whole ray, a farther one (up to
    /// `max_range_m`) clears the first `clear_range_m` and still marks its voxel. Rays with no
    /// return, and returns beyond `max_range_m` (they mark nothing), clear
    /// `min(no_return_clear_range_m, clear_range_m, max_range_m)`. Non-finite points are
    /// skipped and counted (LiDAR drivers report no-returns as NaN). Errors only for a
    /// non-finite `origin`.
    pub fn insert_scan(
        &mut self,
        origin: &Point3<f64>,
        hits: &[Point3<f64>],
        no_returns: &[Point3<f64>],
    ) -> Result<InsertStats, GovernorError> {
        finite_point("origin", origin)?;
        let mut stats = InsertStats::default();
        let inv = self.inv_voxel;
        let max_range = self.config.max_range_m;
        let clear_range = self.config.clear_range_m.min(max_range);
        let no_return_range = self.config.tuning.no_return_clear_range_m.min(clear_range);
        let bounds = self.config.bounds;
        let range_code = &self.range_code;
        // The part of the ray origin + s d, s in [0, 1], inside the bounds, as parameters.
        let clip = |d: &nalgebra::Vector3<f64>| -> Option<(f64, f64)> {
            match &bounds {
                None => Some((0.0, 1.0)),
                Some(bx) => bx.clip_segment(origin, &(origin + d)),
            }
        };
        let mut scratch = std::mem::take(&mut self.scratch);
        scratch.clear();
        let ScanScratch { hit_voxels, hit_walks, clear_walks, lo, hi } = &mut scratch;
        // The walk along the ray origin + s d for s in [s0, s1] (`end` for s1 = 1, so that a
        // walk to a return ends exactly at the return).
        let mut walk =
            |s0: f64, s1: f64, d: &nalgebra::Vector3<f64>, end: &Point3<f64>, out: &mut Vec<Walk>| {
                let a = if s0 == 0.0 { *origin } else { origin + d * s0 };
                let b = if s1 == 1.0 { *end } else { origin + d * s1 };
                if let Some(dda) = Dda::new(&a, &b, inv) {
                    let (steps, far) = dda.extent();
                    for k in 0..3 {
                        lo[k] = lo[k].min(dda.idx[k]).min(far[k]);
                        hi[k] = hi[k].max(dda.idx[k]).max(far[k]);
                    }
                    out.push(Walk { dda, steps, far });
                }
            };
        for p in hits {
            if !p.iter().all(|v| v.is_finite()) {
                stats.skipped += 1;
                continue;
            }
            let d = p - origin;
            let range = d.norm();
            if range.is_nan() || range <= 0.0 {
                stats.skipped += 1;
                continue;
            }
            if range > max_range {
                let d = d * (no_return_range / range);
                if no_return_range > 0.0
                    && let Some((s0, s1)) = clip(&d)
                {
                    walk(s0, s1, &d, &(origin + d), clear_walks);
                }
                stats.clearing_rays += 1;
                continue;
            }
            let Some((s0, s1)) = clip(&d) else {
                stats.skipped += 1;
                continue;
            };
            // Clearing stops at clear_range from the origin (parameter sc along the ray).
            let sc = clear_range / range;
            match voxel_of(p, inv) {
                Some(v) if s1 >= 1.0 => {
                    hit_voxels.push((v, range_code.encode(range)));
                    stats.hits += 1;
                    if sc >= 1.0 {
                        walk(s0, 1.0, &d, p, hit_walks);
                    } else if s0 < sc {
                        walk(s0, sc, &d, p, clear_walks);
                    }
                }
                Some(_) => {
                    if s0 < s1.min(sc) {
                        walk(s0, s1.min(sc), &d, p, clear_walks);
                    }
                    stats.clearing_rays += 1;
                }
                None => stats.skipped += 1,
            }
        }
        if no_return_range > 0.0 {
            for p in no_returns {
                if !p.iter().all(|v| v.is_finite()) {
                    stats.skipped += 1;
                    continue;
                }
                let d = p - origin;
                let len = d.norm();
                if len.is_nan() || len <= 0.0 {
                    stats.skipped += 1;
                    continue;
                }
                let d = d * (no_return_range / len);
                if let Some((s0, s1)) = clip(&d) {
                    walk(s0, s1, &d, &(origin + d), clear_walks);
                    stats.clearing_rays += 1;
                }
            }
        }
        // The scan window: the box of every walk's box. (A hit outside it is looked up by
        // hashing; no walk reaches it, so it needs no mask bit to win over misses.)
        if lo[0] <= hi[0] {
            self.window.cover(chunk_of(*lo), chunk_of(*hi), &self.store, self.max_window_bits);
        }
        let params = UpdateParams {
            hit_q: self.hit_q,
            miss_q: self.miss_q,
            min_q: self.min_q,
            max_q: self.max_q,
            threshold_q: self.threshold_q,
        };
        let mut touched = std::mem::take(&mut self.touched);
        let mut transitions = std::mem::take(&mut self.transitions);
        {
            let mut up = Updater {
                store: &mut self.store,
                window: &mut self.window,
                touched: &mut touched,
                transitions: &mut transitions,
                p: params,
                visits: 0,
                updated: 0,
                range_bound_q: self.range_bound_q,
            };
            // Hits first, so that a voxel with a return is not also counted as a miss.
            for &(v, range_q) in hit_voxels.iter() {
                up.hit(v, range_q);
            }
            for w in hit_walks.iter() {
                up.trace::<false>(w);
            }
            for w in clear_walks.iter() {
                up.trace::<true>(w);
            }
            stats.voxel_visits = up.visits as usize + hit_voxels.len();
            stats.voxels_updated = up.updated;
            self.range_bound_q = up.range_bound_q;
        }
        self.window.dims = [0; 3];
        for &ci in &touched {
            let chunk = &mut self.store.chunks[ci as usize];
            chunk.seen = Bits([0; WORDS]);
            chunk.touched = false;
        }
        touched.clear();
        self.touched = touched;
        self.scratch = scratch;
        for &(v, now_occ) in &transitions {
            self.reindex(chunk_of(v));
            if now_occ {
                self.occupied_count += 1;
                stats.newly_occupied += 1;
            } else {
                self.occupied_count -= 1;
                stats.newly_freed += 1;
            }
            self.inflate(v, now_occ);
        }
        transitions.clear();
        self.transitions = transitions;
        self.scans += 1;
        Ok(stats)
    }

    /// Sets voxel `v` to occupied (log-odds at the upper clamp) or free (the lower clamp),
    /// keeping inflation and the distance index up to date: for priors from a known map, tests
    /// and tools. Ignored outside the map bounds.
    pub fn set_voxel(&mut self, v: VoxelIndex, occupied: bool) {
        if !self.in_bounds(v) {
            return;
        }
        let ci = self.store.get_or_create(chunk_of(v));
        let chunk = &mut self.store.chunks[ci as usize];
        let l = local_of(v);
        let old = chunk.log_odds[l];
        let new = if occupied { self.max_q } else { self.min_q };
        chunk.write(l, new as i8, self.min_q as i8);
        // A prior is exact (no sample-spacing error); a voxel set free forgets its returns.
        let ranges = chunk.range_q.get_or_insert_with(|| Box::new([RangeCode::NONE; CHUNK_VOXELS]));
        ranges[l] = if occupied { RangeCode::EXACT } else { RangeCode::NONE };
        // For the carving too: a prior surface counts as a return, a prior free voxel has none.
        if occupied {
            chunk.mark_hit(l, true);
        } else {
            chunk.hit.unset(l);
            chunk.set_hit_free(l, false);
        }
        let was_occ = old != UNKNOWN && old as i16 > self.threshold_q;
        let now_occ = new > self.threshold_q;
        if was_occ != now_occ {
            if now_occ {
                chunk.occupied.push(l as u16);
                self.occupied_count += 1;
            } else {
                if let Some(pos) = chunk.occupied.iter().position(|&x| x as usize == l) {
                    chunk.occupied.swap_remove(pos);
                }
                self.occupied_count -= 1;
            }
            self.inflate(v, now_occ);
            self.reindex(chunk_of(v));
        }
    }

    /// Keeps the super-chunk list in step with whether chunk `key` has occupied voxels.
    fn reindex(&mut self, key: [i32; 3]) {
        let Some(ci) = self.store.find(key) else { return };
        let chunk = &mut self.store.chunks[ci as usize];
        let want = !chunk.occupied.is_empty();
        if want == chunk.indexed {
            return;
        }
        chunk.indexed = want;
        let skey = pack_key([key[0] >> SUPER_BITS, key[1] >> SUPER_BITS, key[2] >> SUPER_BITS]);
        let list = self.supers.entry(skey).or_default();
        if want {
            list.push(ci);
        } else if let Some(pos) = list.iter().position(|&c| c == ci) {
            list.swap_remove(pos);
        }
    }

    /// Inflation count of voxel `v`: the number of occupied voxels whose centre lies within the
    /// inflation radius of its centre.
    pub fn inflation_count_at(&self, v: VoxelIndex) -> u16 {
        match self.store.find(chunk_of(v)) {
            Some(ci) => self.store.chunks[ci as usize].inflation.as_ref().map_or(0, |inf| inf[local_of(v)]),
            None => 0,
        }
    }

    /// The inflation kernel: voxel offsets whose centres lie within the inflation radius.
    pub fn inflation_kernel(&self) -> &[[i32; 3]] {
        &self.kernel
    }

    /// Adds (or removes) occupied voxel `v`'s contribution to the inflation counts, run by run
    /// of the kernel (consecutive counters in the linear layout, updated as slices).
    fn inflate(&mut self, v: VoxelIndex, add: bool) {
        let Self { kernel_runs, store, .. } = self;
        let mut cached_key = [i32::MIN; 3];
        let mut cached = 0u32;
        for &[dy, dz, x0, x1] in kernel_runs.iter() {
            let (ty, tz) = (v[1] + dy, v[2] + dz);
            let mut x = v[0] + x0;
            while x <= v[0] + x1 {
                // The part of the run inside one chunk.
                let end = (v[0] + x1).min(x | CHUNK_MASK);
                let key = chunk_of([x, ty, tz]);
                if key != cached_key {
                    cached_key = key;
                    cached = store.get_or_create(key);
                }
                let inf = store.chunks[cached as usize]
                    .inflation
                    .get_or_insert_with(|| Box::new([0u16; CHUNK_VOXELS]));
                let l = local_of([x, ty, tz]);
                let run = &mut inf[l..=l + (end - x) as usize];
                if add {
                    run.iter_mut().for_each(|c| *c = c.saturating_add(1));
                } else {
                    run.iter_mut().for_each(|c| *c = c.saturating_sub(1));
                }
                x = end + 1;
            }
        }
    }

    /// The obstacle distance `dbar(p, O) = min(d, beta_m)` (eq. dyO) from the occupied voxels of
    /// the map, made conservative voxel by voxel: `min_v (d(p, B_v) - e_v)` clamped to
    /// `[0, beta_m]`, with `d(p, B_v)` the distance to voxel `v`'s box (a lower bound for any
    /// surface point inside it) and `e_v = k' rho_v / (1 - k')` the sample-spacing error of the
    /// nearest return `v` received (range `rho_v`, rounded up to the 1/254 of `max_range_m`):
    /// the surface next to `v` that the sensor saw from there lies within `e_v` of the box. See
    /// the `distance` module for the derivation and its assumptions. `beta_m` must be > 0.
    ///
    /// The search visits the chunks around `p`, then super-chunks ring by ring, pruning with the
    /// chunks' (and the map's) largest `e_v`, and stops as soon as no unvisited voxel can beat
    /// the best value (or it reaches 0).
    pub fn obstacle_distance(&self, p: &Point3<f64>, beta_m: f64) -> Result<ObstacleDistance, GovernorError> {
        finite_point("p", p)?;
        positive("beta_m", beta_m)?;
        let s = self.config.tuning.voxel_size_m;
        let cs = s * CHUNK_SIDE as f64;
        let Some(pv) = voxel_of(p, self.inv_voxel) else {
            return Ok(ObstacleDistance::none(beta_m));
        };
        let pc = chunk_of(pv);
        let ps = [pc[0] >> SUPER_BITS, pc[1] >> SUPER_BITS, pc[2] >> SUPER_BITS];
        let ss = cs * (1 << SUPER_BITS) as f64;
        let codes = &self.range_code;
        let max_err = codes.error_m(self.range_bound_q);
        let mut best = BestVoxel::default();
        let max_ring = ((beta_m + max_err) / ss).ceil() as i32 + 1;
        let visit_chunk = |ci: u32, best: &mut BestVoxel| {
            let c = &self.store.chunks[ci as usize];
            let key = c.key;
            let lo = Point3::new(key[0] as f64 * cs, key[1] as f64 * cs, key[2] as f64 * cs);
            let hi = lo + nalgebra::Vector3::repeat(cs);
            if point_box_distance(p, &lo, &hi) - codes.error_m(c.range_bound_q) >= best.value_m {
                return;
            }
            // The query relative to the chunk's corner, in voxels.
            let rel = (p - lo) / s;
            let ranges = c.range_q.as_deref();
            for &l in &c.occupied {
                let l = l as usize;
                let e = codes.error_m(ranges.map_or(RangeCode::NONE, |r| r[l]));
                let limit = best.value_m + e;
                if limit <= 0.0 {
                    continue;
                }
                let m = CHUNK_MASK as usize;
                let b = CHUNK_BITS as usize;
                let cell = [(l & m) as f64, ((l >> b) & m) as f64, (l >> (2 * b)) as f64];
                let mut d2 = 0.0;
                for k in 0..3 {
                    let t = (cell[k] - rel[k]).max(rel[k] - cell[k] - 1.0).max(0.0);
                    d2 += t * t;
                }
                let d2 = d2 * s * s;
                if d2 < limit * limit {
                    let d = d2.sqrt();
                    if d - e < best.value_m {
                        *best = BestVoxel {
                            value_m: d - e,
                            box_m: d,
                            error_m: e,
                            voxel: Some(voxel_from(key, l)),
                        };
                    }
                }
            }
        };
        // Stage 1: the chunks within two chunk rings (most queries end here); stage 2: the
        // super-chunk lists, pruned by the best value so far.
        const NEAR_RINGS: i32 = 2;
        'near: for k in 0..=NEAR_RINGS {
            for dz in -k..=k {
                for dy in -k..=k {
                    for dx in -k..=k {
                        if dx.abs().max(dy.abs()).max(dz.abs()) == k
                            && let Some(ci) = self.store.find([pc[0] + dx, pc[1] + dy, pc[2] + dz])
                            && !self.store.chunks[ci as usize].occupied.is_empty()
                        {
                            visit_chunk(ci, &mut best);
                            if best.value_m <= 0.0 {
                                break 'near;
                            }
                        }
                    }
                }
            }
        }
        let near_done = best.value_m <= 0.0 || NEAR_RINGS as f64 * cs - max_err >= best.value_m.min(beta_m);
        let visit_super = |sk: [i32; 3], best: &mut BestVoxel| {
            let Some(list) = self.supers.get(&pack_key(sk)) else { return };
            let lo = Point3::new(sk[0] as f64 * ss, sk[1] as f64 * ss, sk[2] as f64 * ss);
            let hi = lo + nalgebra::Vector3::repeat(ss);
            if point_box_distance(p, &lo, &hi) - max_err >= best.value_m {
                return;
            }
            for &ci in list {
                visit_chunk(ci, best);
            }
        };
        for k in 0..=if near_done { -1 } else { max_ring } {
            let lower = (k - 1).max(0) as f64 * ss - max_err;
            if lower >= best.value_m.min(beta_m) || best.value_m <= 0.0 {
                break;
            }
            for dz in -k..=k {
                for dy in -k..=k {
                    let on_face = dz.abs() == k || dy.abs() == k;
                    if on_face {
                        for dx in -k..=k {
                            visit_super([ps[0] + dx, ps[1] + dy, ps[2] + dz], &mut best);
                        }
                    } else {
                        visit_super([ps[0] - k, ps[1] + dy, ps[2] + dz], &mut best);
                        if k != 0 {
                            visit_super([ps[0] + k, ps[1] + dy, ps[2] + dz], &mut best);
                        }
                    }
                }
            }
        }
        Ok(match best.voxel {
            None => ObstacleDistance::none(beta_m),
            Some(v) => ObstacleDistance {
                distance_m: best.value_m.clamp(0.0, beta_m),
                nearest_sample_m: best.box_m,
                error_bound_m: best.error_m,
                nearest_point: Some(self.voxel_center(v)),
            },
        })
    }

    /// The distance from `p` to the nearest voxel box that is *unknown* (never observed: no ray
    /// crossed it and no return fell in it, including chunks never allocated) or to the outside
    /// of the map bounds (never mapped), capped at `limit_m` (> 0), with that voxel (none when
    /// the bounds are nearer); 0 when `p`'s own voxel is unknown or `p` lies outside the
    /// bounds. This is [`Self::uncarved_distance`] with [`Carving::Crossed`].
    ///
    /// Every surface point lies in a voxel that is occupied or unknown if a ray that crosses a
    /// voxel before its endpoint passes through free space only, so this distance, together with
    /// the occupied voxels' [`Self::obstacle_distance`], bounds the distance to surfaces that no
    /// scan has sensed, which the sensed-surface bounds of the `distance` module do not cover.
    /// It rests on the premise that a voxel a ray has crossed holds no surface that those bounds
    /// miss, which fails for a surface clipping a voxel beside the rays that freed it (a box top
    /// 4 cm inside a voxel that grazing rays crossed above it): [`Carving::NeverHit`] keeps such
    /// a voxel uncarved once a return fell in it.
    pub fn unknown_distance(&self, p: &Point3<f64>, limit_m: f64) -> Result<UnknownDistance, GovernorError> {
        self.uncarved_distance(p, limit_m, Carving::Crossed)
    }

    /// The distance from `p` to the nearest voxel box that `carving` does not count as carved
    /// free (see [`Carving`]: the unknown voxels, and for [`Carving::NeverHit`] every voxel a
    /// return ever fell in that is not occupied now; an occupied voxel is in the map's bound
    /// [`Self::obstacle_distance`], which is at most its box distance, so the caller takes the
    /// minimum of both), or to the outside of the map bounds (never mapped), capped at
    /// `limit_m` (> 0), with that voxel (none when the bounds are nearer); 0 when `p`'s own voxel
    /// is uncarved or `p` lies outside the bounds. With [`Carving::NeverHitEroded`] it is the
    /// distance to the 3 x 3 x 3 voxel block around each uncarved voxel (and the bounds' faces
    /// moved in by a voxel).
    ///
    /// The bound it gives, with the sensed-surface bounds of the `distance` module (the
    /// `known_free` distance of the navigation loop): every surface point `x` lies in some voxel
    /// `V` (boxes are closed, so a point on a face lies in both voxels), and `d(p, x) >=
    /// d(p, B_V)`. If `V` is uncarved, `d(p, B_V)` is at least this distance. If `V` is carved,
    /// the surface at `x` must be one the sensed-surface bounds cover: that is the carving's
    /// premise, stated at each variant.
    ///
    /// The search visits chunks ring by ring around `p` and stops once no unvisited chunk can
    /// be nearer than the best so far; within a chunk it skips every 16 x 4 x 1 block with no
    /// uncarved voxel through the chunk's bitmaps of observed and of hit-and-not-occupied voxels,
    /// and it skips a chunk with neither through their counts.
    pub fn uncarved_distance(
        &self,
        p: &Point3<f64>,
        limit_m: f64,
        carving: Carving,
    ) -> Result<UnknownDistance, GovernorError> {
        finite_point("p", p)?;
        positive("limit_m", limit_m)?;
        let Some(pv) = voxel_of(p, self.inv_voxel) else {
            return Ok(UnknownDistance { distance_m: 0.0, nearest_voxel: None });
        };
        let s = self.config.tuning.voxel_size_m;
        let cs = s * CHUNK_SIDE as f64;
        let (hits, grow) = match carving {
            Carving::Crossed => (false, 0),
            Carving::NeverHit => (true, 0),
            Carving::NeverHitEroded => (true, 1),
        };
        let grow_m = grow as f64 * s;
        let pc = chunk_of(pv);
        let mut best = UnknownDistance { distance_m: limit_m, nearest_voxel: None };
        // Nothing outside the bounds is mapped: it is unknown from the bounds' faces on (voxels
        // that a walk clipped at a face touched do not count as observed beyond it).
        if let Some(b) = &self.config.bounds {
            let inside =
                (0..3).map(|k| (p[k] - b.min_m[k]).min(b.max_m[k] - p[k])).fold(f64::INFINITY, f64::min);
            if inside - grow_m < best.distance_m {
                best = UnknownDistance { distance_m: (inside - grow_m).max(0.0), nearest_voxel: None };
                if best.distance_m <= 0.0 {
                    return Ok(best);
                }
            }
        }
        let search = ChunkSearch { p, pv, hits, grow: grow as f64 };
        let mut k: i32 = 0;
        while ((k - 1).max(0) as f64) * cs - grow_m < best.distance_m {
            for dz in -k..=k {
                for dy in -k..=k {
                    let on_face = dz.abs() == k || dy.abs() == k;
                    let mut dx = -k;
                    while dx <= k {
                        self.uncarved_in_chunk(&search, [pc[0] + dx, pc[1] + dy, pc[2] + dz], &mut best);
                        if best.distance_m <= 0.0 {
                            return Ok(best);
                        }
                        // Inside the shell's faces only its two x ends belong to the ring.
                        dx += if on_face || k == 0 { 1 } else { 2 * k };
                    }
                }
            }
            k += 1;
        }
        Ok(best)
    }

    /// Lowers `best` to the distance from the query to the nearest uncarved voxel of chunk `key`
    /// (the whole chunk when it was never allocated), each voxel's box grown by `search.grow`
    /// voxels.
    fn uncarved_in_chunk(&self, search: &ChunkSearch<'_>, key: [i32; 3], best: &mut UnknownDistance) {
        let ChunkSearch { p, pv, hits, grow } = *search;
        let s = self.config.tuning.voxel_size_m;
        let cs = s * CHUNK_SIDE as f64;
        let lo = Point3::new(key[0] as f64 * cs, key[1] as f64 * cs, key[2] as f64 * cs);
        let hi = lo + nalgebra::Vector3::repeat(cs);
        let margin = nalgebra::Vector3::repeat(grow * s);
        let d_chunk = point_box_distance(p, &(lo - margin), &(hi + margin));
        if d_chunk >= best.distance_m {
            return;
        }
        let Some(ci) = self.store.find(key) else {
            // Never allocated: every voxel unknown; the nearest is `pv` clamped into the chunk.
            let v = std::array::from_fn(|k| {
                pv[k].clamp(key[k] << CHUNK_BITS, (key[k] << CHUNK_BITS) + CHUNK_MASK)
            });
            *best = UnknownDistance { distance_m: d_chunk, nearest_voxel: Some(v) };
            return;
        };
        let c = &self.store.chunks[ci as usize];
        if c.unknown_count == 0 && (!hits || c.hit_free_count == 0) {
            return;
        }
        // The query relative to the chunk's corner, in voxels.
        let rel = (p - lo) / s;
        let box_distance = |lo: [f64; 3], hi: [f64; 3]| {
            let mut d2 = 0.0;
            for k in 0..3 {
                let t = (lo[k] - grow - rel[k]).max(rel[k] - hi[k] - grow).max(0.0);
                d2 += t * t;
            }
            d2.sqrt() * s
        };
        let hit_words = if hits { Some(&c.hit_free.0) } else { None };
        // The query's column of the chunk along x, clamped into it.
        let column = rel[0].floor().clamp(0.0, CHUNK_MASK as f64) as u32;
        for (w, &known) in c.known.0.iter().enumerate() {
            let uncarved = !known | hit_words.map_or(0, |h| h[w]);
            if uncarved == 0 {
                continue;
            }
            // Word `w` holds x in 0..16, y in 4 (w % 4) .. +4, z = w / 4.
            let (y0, z0) = ((4 * (w % 4)) as f64, (w / 4) as f64);
            if box_distance([0.0, y0, z0], [16.0, y0 + 4.0, z0 + 1.0]) >= best.distance_m {
                continue;
            }
            // Per row of 16 voxels along x (fixed y and z) the box distance grows with the x gap
            // to the query, so only the nearest uncarved voxel at or above the query's column
            // and the nearest at or below it can be the row's nearest.
            for r in 0..4 {
                let row = ((uncarved >> (16 * r)) & 0xFFFF) as u32;
                if row == 0 {
                    continue;
                }
                let y = y0 + r as f64;
                let up = row >> column;
                let down = row & ((2u32 << column) - 1);
                let above = (up != 0).then(|| column + up.trailing_zeros());
                let below = (down != 0).then(|| 31 - down.leading_zeros());
                for x in [above, below].into_iter().flatten() {
                    let d = box_distance([x as f64, y, z0], [x as f64 + 1.0, y + 1.0, z0 + 1.0]);
                    if d < best.distance_m {
                        let l = w * 64 + 16 * r + x as usize;
                        *best = UnknownDistance { distance_m: d, nearest_voxel: Some(voxel_from(key, l)) };
                    }
                }
            }
        }
    }

    /// Marks as free (one miss) every unknown voxel inside the map bounds whose box lies within
    /// `radius_m` of `center`: the caller's assumption that this ball is free of obstacles
    /// (a navigator's start ball, before its first scan). Observed voxels are left as they are.
    /// Returns how many voxels it marked.
    pub fn assume_free_ball(&mut self, center: &Point3<f64>, radius_m: f64) -> Result<usize, GovernorError> {
        finite_point("center", center)?;
        non_negative("radius_m", radius_m)?;
        let s = self.config.tuning.voxel_size_m;
        let (Some(lo), Some(hi)) = (
            voxel_of(&(center - nalgebra::Vector3::repeat(radius_m)), self.inv_voxel),
            voxel_of(&(center + nalgebra::Vector3::repeat(radius_m)), self.inv_voxel),
        ) else {
            return Err(GovernorError::OutOfRange {
                field: "radius_m",
                value: radius_m,
                reason: "the ball must lie within the map's voxel index range",
            });
        };
        let r2 = radius_m * radius_m;
        let mut marked = 0;
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                for x in lo[0]..=hi[0] {
                    let v = [x, y, z];
                    // The box's corner farthest from the centre.
                    let far2: f64 = (0..3)
                        .map(|k| {
                            let a = v[k] as f64 * s - center[k];
                            let t = a.abs().max((a + s).abs());
                            t * t
                        })
                        .sum();
                    if far2 > r2 || !self.in_bounds(v) || self.state_at(v) != VoxelState::Unknown {
                        continue;
                    }
                    let ci = self.store.get_or_create(chunk_of(v));
                    let new = self.miss_q.max(self.min_q);
                    self.store.chunks[ci as usize].write(local_of(v), new as i8, self.min_q as i8);
                    marked += 1;
                }
            }
        }
        Ok(marked)
    }

    /// The sample-spacing error `e_v` that [`Self::obstacle_distance`] subtracts for voxel `v`
    /// (metres; `None` unless `v` is occupied): from the smallest range at which `v` received a
    /// return (rounded up to the map's range quantum), 0 for a prior set by [`Self::set_voxel`].
    pub fn voxel_error_m(&self, v: VoxelIndex) -> Option<f64> {
        let ci = self.store.find(chunk_of(v))?;
        let c = &self.store.chunks[ci as usize];
        let l = local_of(v);
        if self.classify(c.log_odds[l]) != VoxelState::Occupied {
            return None;
        }
        Some(self.range_code.error_m(c.range_q.as_ref().map_or(RangeCode::NONE, |r| r[l])))
    }

    /// The centres of the occupied voxels whose centre lies within `radius_m` of `p` (unsorted;
    /// found through the distance index, so the cost grows with the voxels nearby, not with the
    /// map). `out` is cleared first; nothing is found for a non-finite `p` or a negative or NaN
    /// radius.
    pub fn occupied_centers_within(&self, p: &Point3<f64>, radius_m: f64, out: &mut Vec<Point3<f64>>) {
        out.clear();
        if radius_m.is_nan() || radius_m < 0.0 || !p.iter().all(|v| v.is_finite()) {
            return;
        }
        let s = self.config.tuning.voxel_size_m;
        let ss = s * (CHUNK_SIDE << SUPER_BITS) as f64;
        let r2 = radius_m * radius_m;
        let lo = (p - nalgebra::Vector3::repeat(radius_m)) / ss;
        let hi = (p + nalgebra::Vector3::repeat(radius_m)) / ss;
        let (lo, hi) = (lo.map(|v| v.floor() as i32), hi.map(|v| v.floor() as i32));
        for sz in lo.z..=hi.z {
            for sy in lo.y..=hi.y {
                for sx in lo.x..=hi.x {
                    let Some(list) = self.supers.get(&pack_key([sx, sy, sz])) else { continue };
                    for &ci in list {
                        let c = &self.store.chunks[ci as usize];
                        for &l in &c.occupied {
                            let center = self.voxel_center(voxel_from(c.key, l as usize));
                            if (center - p).norm_squared() <= r2 {
                                out.push(center);
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The distance from a point to the nearest unknown voxel ([`OccupancyMap::unknown_distance`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UnknownDistance {
    /// The distance to the nearest unknown voxel's box, at most the query's limit, metres.
    pub distance_m: f64,
    /// That voxel (`None` when none lies within the limit, or for a point outside the index
    /// range, whose distance is 0).
    pub nearest_voxel: Option<VoxelIndex>,
}

/// Which observed voxels [`OccupancyMap::uncarved_distance`] counts as *carved*: observed free,
/// so that a surface in them is left to the sensed-surface bounds of the `distance` module.
/// Every other voxel (unknown, and with the rules below also the voxels a return fell in)
/// counts as possibly holding a surface no scan sensed, at the distance to its box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Carving {
    /// Every observed voxel is carved (a ray crossed it or a return fell in it; an occupied
    /// voxel is in the map's sensed-surface bound): [`OccupancyMap::unknown_distance`]. Premise
    /// (V): *a voxel that a ray crossed holds no surface that the sensed-surface bounds miss*.
    /// It fails for a surface that clips a voxel beside the rays crossing it: a box top 4 cm
    /// into a voxel, which returns marked occupied and grazing rays above the top freed again.
    Crossed,
    /// A voxel is carved when it was observed and no return ever fell in it, whatever its
    /// log-odds now: a voxel freed after a return keeps counting (one bit per voxel, set by
    /// every return; [`OccupancyMap::set_voxel`] sets it for a prior obstacle and clears it for a
    /// prior free voxel). The search reads only such voxels that are not occupied now: an
    /// occupied one is in the map's sensed-surface bound, which is lower at its box, and the
    /// `known_free` bound takes the minimum of both. Premise (V'): *a voxel that rays crossed and that no return ever fell
    /// in holds no surface that the sensed-surface bounds miss*; it fails only for a surface
    /// that no beam of any scan hit inside that voxel (thinner than the beam spacing there, or
    /// never in view while rays crossed the voxel beside it). In a static world a voxel with a
    /// return holds a surface point, up to range noise, so this costs the bound little; a
    /// spurious return (or a moved obstacle) keeps its voxel uncarved for good.
    #[default]
    NeverHit,
    /// [`Carving::NeverHit`], eroded by one voxel: a voxel is carved only when it and its 26
    /// neighbours are (the distance is to the 3 x 3 x 3 block around each uncarved voxel, and to
    /// the bounds' faces less a voxel). It covers a surface in a never-hit crossed voxel whenever
    /// its obstacle has a return or a whole voxel of its solid (unknown: no ray enters a solid)
    /// in a neighbouring voxel; left is an obstacle smaller than that which no beam hit. It costs
    /// up to a voxel diagonal of the bound wherever unknown space or a surface is nearest.
    NeverHitEroded,
}

/// A query of [`OccupancyMap::uncarved_distance`], for its per-chunk search.
#[derive(Debug, Clone, Copy)]
struct ChunkSearch<'a> {
    /// The query point.
    p: &'a Point3<f64>,
    /// Its voxel.
    pv: VoxelIndex,
    /// Whether voxels with a return count as uncarved.
    hits: bool,
    /// How many voxels each uncarved voxel's box grows by (0 or 1).
    grow: f64,
}

/// The best voxel of a distance query so far.
#[derive(Debug, Clone, Copy)]
struct BestVoxel {
    /// `d(p, B_v) - e_v`.
    value_m: f64,
    /// `d(p, B_v)`.
    box_m: f64,
    /// `e_v`.
    error_m: f64,
    voxel: Option<VoxelIndex>,
}

impl Default for BestVoxel {
    fn default() -> Self {
        Self { value_m: f64::INFINITY, box_m: f64::INFINITY, error_m: 0.0, voxel: None }
    }
}

/// A one-chunk lookup cache for [`OccupancyMap`] queries in tight loops.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CellCache {
    key: [i32; 3],
    chunk: Option<u32>,
}

impl Default for CellCache {
    fn default() -> Self {
        Self { key: [i32::MIN; 3], chunk: None }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{LidarPattern, SyntheticForest};

    /// Every chunk's log-odds and occupied list, by key.
    fn contents(map: &OccupancyMap) -> std::collections::BTreeMap<[i32; 3], (Vec<i8>, Vec<u16>)> {
        map.store
            .chunks
            .iter()
            .map(|c| {
                let mut occ = c.occupied.clone();
                occ.sort_unstable();
                (c.key, (c.log_odds.to_vec(), occ))
            })
            .collect()
    }

    #[test]
    fn the_scan_mask_walk_equals_the_chunk_walk() {
        // The same scans through the scan window's mask and, with the window disabled, chunk by
        // chunk through the chunks' own bits: the same map, the same statistics.
        let world = SyntheticForest::random(
            3,
            (-12.0, 12.0),
            (-12.0, 12.0),
            0.05,
            &[Point3::new(0.0, 0.0, 1.5)],
            1.0,
        );
        let lidar = LidarPattern { range_m: 15.0, azimuths: 180, beams: 12, ..LidarPattern::vlp16() };
        let bounds = Aabb::new(Point3::new(-9.0, -9.0, -0.3), Point3::new(9.0, 9.0, 3.0));
        for (cfg, label) in [
            (MapConfig { clear_range_m: 30.0, ..MapConfig::default() }, "full clearing"),
            (
                MapConfig {
                    tuning: MapTuning { voxel_size_m: 0.1, ..MapTuning::default() },
                    clear_range_m: 4.0,
                    max_range_m: 12.0,
                    ..MapConfig::default()
                },
                "short",
            ),
            (MapConfig { bounds: Some(bounds), ..MapConfig::default() }, "bounds"),
        ] {
            let mut masked = OccupancyMap::new(cfg).unwrap();
            let mut chunked = OccupancyMap::new(cfg).unwrap();
            chunked.max_window_bits = 0;
            for k in 0..8 {
                let o = Point3::new(-3.0 + 0.8 * k as f64, 0.3 * (k % 3) as f64, 1.5 + 0.1 * k as f64);
                let (mut hits, misses) = lidar.scan(&world, &o);
                hits.push(o + nalgebra::Vector3::new(0.9, -0.4, 0.2));
                let a = masked.insert_scan(&o, &hits, &misses).unwrap();
                assert!(!masked.window.slots.is_empty(), "{label}: the window was not used");
                let b = chunked.insert_scan(&o, &hits, &misses).unwrap();
                assert_eq!(a, b, "{label}, scan {k}");
                assert!(a.voxels_updated > 0 && a.voxel_visits > a.voxels_updated);
            }
            assert_eq!(contents(&masked), contents(&chunked), "{label}");
            assert_eq!(masked.occupied_voxels(), chunked.occupied_voxels(), "{label}");
            for c in &masked.store.chunks {
                // The lower-clamp bits are exactly the voxels at the lower clamp.
                for l in 0..CHUNK_VOXELS {
                    assert_eq!(c.at_min.get(l), c.log_odds[l] as i16 == masked.min_q, "{label}");
                    assert!(!c.seen.get(l) && !c.touched, "{label}: per-scan flags left set");
                }
            }
        }
    }
}
