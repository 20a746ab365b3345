//! A sparse 3D occupancy map built online from LiDAR point clouds (the map the paper's A*
//! replanning runs on, section 5).
//!
//! * Storage: chunks of 16^3 voxels in a hash map keyed by chunk coordinates, so only observed
//!   space costs memory (4 KiB of log-odds per chunk, plus 8 KiB of inflation counts for chunks
//!   near obstacles).
//! * Log-odds per voxel as `i8` fixed point (1/16 per step) with clamping, OctoMap-style:
//!   `l <- clamp(l + l_hit)` for a voxel with a return, `l <- clamp(l + l_miss)` for a voxel a ray
//!   passed through. A voxel never updated is *unknown*; otherwise it is *occupied* when
//!   `l > occupied_threshold` and *free* when not.
//! * Ray clearing: every ray from the sensor origin is walked with 3D DDA (Amanatides-Woo); the
//!   voxels it crosses before its endpoint are misses, the endpoint voxel is a hit. Rays with no
//!   return (or beyond `max_range_m`) clear up to `no_return_clear_range_m`. Each voxel is updated
//!   at most once per scan (hits win over misses), through per-chunk bitsets, as OctoMap does.
//! * Inflation for planning: every occupied voxel adds one to a count in all voxels whose centre
//!   lies within `robot_radius_m + inflation_margin_m` of its centre; counts change only when a
//!   voxel switches between occupied and not, so inflation is incremental.
//! * Obstacle distance (eq. dyO) from the map: see the `distance` module; the map keeps per chunk
//!   the list of its occupied voxels and the largest sample-spacing error of the hits that fell
//!   in it.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::distance::{ObstacleDistance, SensorResolution};
use crate::error::{GovernorError, finite_point, non_negative, positive};
use crate::grid::{
    Aabb, Dda, T_ONE, VoxelIndex, dda_advance, dda_select, point_box_distance, voxel_center, voxel_of,
};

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

/// Parameters of the occupancy map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapConfig {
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
    /// Returns farther than this from the origin are treated as no-returns, metres.
    pub max_range_m: f64,
    /// How far rays with no return clear free space, metres (0 disables).
    pub no_return_clear_range_m: f64,
    /// Robot radius for inflation, metres.
    pub robot_radius_m: f64,
    /// Extra inflation margin, metres.
    pub inflation_margin_m: f64,
    /// Optional world bounds: nothing outside is mapped and planning stays inside.
    pub bounds: Option<Aabb>,
    /// The sensor's angular resolution, for the obstacle-distance error bound.
    pub sensor: SensorResolution,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self {
            voxel_size_m: 0.2,
            log_odds_hit: 0.85,
            log_odds_miss: -0.4,
            log_odds_min: -2.0,
            log_odds_max: 3.5,
            occupied_threshold: 0.0,
            max_range_m: 30.0,
            no_return_clear_range_m: 30.0,
            robot_radius_m: 0.15,
            inflation_margin_m: 0.15,
            bounds: None,
            sensor: SensorResolution::default(),
        }
    }
}

impl MapConfig {
    /// Checks every field; the error names the field and its value.
    pub fn validate(&self) -> Result<(), GovernorError> {
        positive("voxel_size_m", self.voxel_size_m)?;
        let lim = 127.0 / LOG_ODDS_SCALE;
        let check = |field, v: f32, ok: bool, reason| {
            if v.is_finite() && ok && v.abs() <= lim {
                Ok(())
            } else {
                Err(GovernorError::OutOfRange { field, value: v as f64, reason })
            }
        };
        check("log_odds_hit", self.log_odds_hit, self.log_odds_hit > 0.0, "must be in (0, 7.9]")?;
        check("log_odds_miss", self.log_odds_miss, self.log_odds_miss < 0.0, "must be in [-7.9, 0)")?;
        check("log_odds_min", self.log_odds_min, self.log_odds_min < 0.0, "must be in [-7.9, 0)")?;
        check("log_odds_max", self.log_odds_max, self.log_odds_max > 0.0, "must be in (0, 7.9]")?;
        check(
            "occupied_threshold",
            self.occupied_threshold,
            self.occupied_threshold >= self.log_odds_min && self.occupied_threshold < self.log_odds_max,
            "must be in [log_odds_min, log_odds_max)",
        )?;
        positive("max_range_m", self.max_range_m)?;
        non_negative("no_return_clear_range_m", self.no_return_clear_range_m)?;
        non_negative("robot_radius_m", self.robot_radius_m)?;
        non_negative("inflation_margin_m", self.inflation_margin_m)?;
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
        Ok(())
    }

    /// The inflation radius `robot_radius_m + inflation_margin_m`.
    pub fn inflation_radius_m(&self) -> f64 {
        self.robot_radius_m + self.inflation_margin_m
    }
}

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

/// Per-scan update flags of a chunk, cache-line aligned.
#[repr(C, align(64))]
struct Seen([u64; WORDS]);

struct Chunk {
    key: [i32; 3],
    log_odds: Box<LogOdds>,
    inflation: Option<Box<[u16; CHUNK_VOXELS]>>,
    /// Local indices of the occupied voxels.
    occupied: Vec<u16>,
    /// Largest sample-spacing error (metres) of the hits that fell in this chunk.
    spacing_error_m: f32,
    /// Voxels updated in the current scan (cleared after it).
    seen: Seen,
    /// Whether the chunk is in the current scan's touched list.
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
            spacing_error_m: 0.0,
            seen: Seen([0; WORDS]),
            touched: false,
            indexed: false,
        }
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

#[inline]
pub(crate) fn local_of(v: VoxelIndex) -> usize {
    // Blocked layout: 4^3 bricks of 64 voxels (one cache line of log-odds, one word of `seen`),
    // 4^3 bricks per chunk, so that a ray touches few cache lines.
    let (x, y, z) = (v[0] & CHUNK_MASK, v[1] & CHUNK_MASK, v[2] & CHUNK_MASK);
    (((x >> 2) << 6) | ((y >> 2) << 8) | ((z >> 2) << 10) | (x & 3) | ((y & 3) << 2) | ((z & 3) << 4))
        as usize
}

#[inline]
pub(crate) fn voxel_from(key: [i32; 3], local: usize) -> VoxelIndex {
    let l = local as i32;
    let x = (((l >> 6) & 3) << 2) | (l & 3);
    let y = (((l >> 8) & 3) << 2) | ((l >> 2) & 3);
    let z = (((l >> 10) & 3) << 2) | ((l >> 4) & 3);
    [(key[0] << CHUNK_BITS) | x, (key[1] << CHUNK_BITS) | y, (key[2] << CHUNK_BITS) | z]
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

/// Parameters of a per-scan update, copied out of the map for the hot loops.
#[derive(Clone, Copy)]
struct UpdateParams {
    hit_q: i16,
    miss_q: i16,
    min_q: i16,
    max_q: i16,
    threshold_q: i16,
}

/// Applies one scan: each voxel at most once (a per-chunk `seen` bitset, cleared after the
/// scan), hits first so that they win over misses, misses fused into the DDA walk.
struct Updater<'a> {
    store: &'a mut ChunkStore,
    touched: &'a mut Vec<u32>,
    transitions: &'a mut Vec<(VoxelIndex, bool)>,
    p: UpdateParams,
    visits: usize,
    updated: usize,
}

impl<'a> Updater<'a> {
    #[inline]
    fn chunk_index(&mut self, key: [i32; 3]) -> u32 {
        let ci = self.store.get_or_create(key);
        let chunk = &mut self.store.chunks[ci as usize];
        if !chunk.touched {
            chunk.touched = true;
            self.touched.push(ci);
        }
        ci
    }

    /// A return in voxel `v`.
    fn hit(&mut self, v: VoxelIndex, spacing_error_m: f32) {
        let ci = self.chunk_index(chunk_of(v));
        let chunk = &mut self.store.chunks[ci as usize];
        chunk.spacing_error_m = chunk.spacing_error_m.max(spacing_error_m);
        let l = local_of(v);
        let (w, bit) = (l >> 6, 1u64 << (l & 63));
        if chunk.seen.0[w] & bit != 0 {
            return;
        }
        chunk.seen.0[w] |= bit;
        self.updated += 1;
        let old = chunk.log_odds[l];
        let base = if old == UNKNOWN { 0 } else { old as i16 };
        let new = (base + self.p.hit_q).min(self.p.max_q);
        chunk.log_odds[l] = new as i8;
        // UNKNOWN (-128) is below every threshold, so `old > threshold` means "was occupied".
        if (old as i16) <= self.p.threshold_q && new > self.p.threshold_q {
            chunk.occupied.push(l as u16);
            self.transitions.push((v, true));
        }
    }

    /// Misses along `a -> b` (the last voxel too when `include_last`), walking chunk by chunk.
    fn trace(&mut self, a: &Point3<f64>, b: &Point3<f64>, inv_voxel: f64, include_last: bool) {
        let Some(mut dda) = Dda::new(a, b, inv_voxel) else {
            return;
        };
        let p = self.p;
        // Counters in locals (not through `self`), so that they stay in registers.
        let mut visits = 0usize;
        let mut updated = 0usize;
        loop {
            let key = chunk_of(dda.idx);
            let ci = self.chunk_index(key);
            let chunk = &mut self.store.chunks[ci as usize];
            loop {
                let (sx, sy, sz, t) = dda_select(&dda.t);
                let last = t > T_ONE || dda.steps_left == 0;
                if !last || include_last {
                    visits += 1;
                    let l = local_of(dda.idx);
                    let (w, bit) = (l >> 6, 1u64 << (l & 63));
                    if chunk.seen.0[w] & bit == 0 {
                        chunk.seen.0[w] |= bit;
                        updated += 1;
                        let old = chunk.log_odds[l];
                        let base = if old == UNKNOWN { 0 } else { old as i16 };
                        let new = (base + p.miss_q).max(p.min_q);
                        chunk.log_odds[l] = new as i8;
                        if old as i16 > p.threshold_q && new <= p.threshold_q {
                            if let Some(pos) = chunk.occupied.iter().position(|&x| x as usize == l) {
                                chunk.occupied.swap_remove(pos);
                            }
                            self.transitions.push((dda.idx, false));
                        }
                    }
                }
                if last {
                    self.visits += visits;
                    self.updated += updated;
                    return;
                }
                dda.steps_left -= 1;
                dda_advance(&mut dda, sx, sy, sz);
                if chunk_of(dda.idx) != key {
                    break;
                }
            }
        }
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
    touched: Vec<u32>,
    transitions: Vec<(VoxelIndex, bool)>,
    kernel: Vec<[i32; 3]>,
    /// Super-chunks (8^3 chunks) -> chunks with occupied voxels, for distance queries.
    supers: KeyMap<Vec<u32>>,
    occupied_count: usize,
    max_spacing_error_m: f32,
    scans: u64,
}

impl std::fmt::Debug for OccupancyMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OccupancyMap")
            .field("voxel_size_m", &self.config.voxel_size_m)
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
        let s = config.voxel_size_m;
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
        Ok(Self {
            inv_voxel: 1.0 / s,
            hit_q: q(config.log_odds_hit).max(1),
            miss_q: q(config.log_odds_miss).min(-1),
            min_q: q(config.log_odds_min),
            max_q: q(config.log_odds_max),
            threshold_q: q(config.occupied_threshold),
            config,
            store: ChunkStore::default(),
            touched: Vec::new(),
            transitions: Vec::new(),
            kernel,
            supers: KeyMap::default(),
            occupied_count: 0,
            max_spacing_error_m: 0.0,
            scans: 0,
        })
    }

    /// The parameters.
    pub fn config(&self) -> &MapConfig {
        &self.config
    }

    /// Voxel edge length, metres.
    pub fn voxel_size_m(&self) -> f64 {
        self.config.voxel_size_m
    }

    /// The voxel containing `p` (`None` if `p` is non-finite or absurdly far out).
    pub fn voxel_index(&self, p: &Point3<f64>) -> Option<VoxelIndex> {
        if p.iter().all(|v| v.is_finite()) { voxel_of(p, self.inv_voxel) } else { None }
    }

    /// The centre of voxel `v`, metres.
    pub fn voxel_center(&self, v: VoxelIndex) -> Point3<f64> {
        voxel_center(v, self.config.voxel_size_m)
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
    /// their direction matters: each such ray clears `min(no_return_clear_range_m, max_range_m)`).
    /// Returns beyond `max_range_m` clear the same length and mark nothing. Non-finite points
    /// are skipped and counted (LiDAR drivers report no-returns as NaN). Errors only for a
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
        let clear_range = self.config.no_return_clear_range_m.min(max_range);
        let bounds = self.config.bounds;
        let spacing_per_m = self.config.sensor.spacing_error_per_m() as f32;
        let clip = |a: &Point3<f64>, b: &Point3<f64>| -> Option<(Point3<f64>, Point3<f64>, bool)> {
            match &bounds {
                None => Some((*a, *b, true)),
                Some(bx) => {
                    let (t0, t1) = bx.clip_segment(a, b)?;
                    let d = b - a;
                    Some((a + d * t0, a + d * t1, t1 >= 1.0))
                }
            }
        };
        // Classify the rays first: returns (inside range and bounds) and clearing-only rays.
        let mut hit_rays: Vec<(Point3<f64>, Point3<f64>, VoxelIndex, f32)> = Vec::with_capacity(hits.len());
        let mut clear_rays: Vec<(Point3<f64>, Point3<f64>)> = Vec::with_capacity(no_returns.len());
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
                if clear_range > 0.0
                    && let Some((a, b, _)) = clip(origin, &(origin + d * (clear_range / range)))
                {
                    clear_rays.push((a, b));
                }
                stats.clearing_rays += 1;
                continue;
            }
            let Some((a, b, reaches_end)) = clip(origin, p) else {
                stats.skipped += 1;
                continue;
            };
            match voxel_of(p, inv) {
                Some(v) if reaches_end => {
                    hit_rays.push((a, b, v, spacing_per_m * range as f32));
                    stats.hits += 1;
                }
                Some(_) => {
                    clear_rays.push((a, b));
                    stats.clearing_rays += 1;
                }
                None => stats.skipped += 1,
            }
        }
        if clear_range > 0.0 {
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
                if let Some((a, b, _)) = clip(origin, &(origin + d * (clear_range / len))) {
                    clear_rays.push((a, b));
                    stats.clearing_rays += 1;
                }
            }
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
                touched: &mut touched,
                transitions: &mut transitions,
                p: params,
                visits: 0,
                updated: 0,
            };
            // Hits first, so that a voxel with a return is not also counted as a miss.
            for &(_, _, v, err) in &hit_rays {
                up.hit(v, err);
            }
            for (a, b, _, _) in &hit_rays {
                up.trace(a, b, inv, false);
            }
            for (a, b) in &clear_rays {
                up.trace(a, b, inv, true);
            }
            stats.voxel_visits = up.visits + hit_rays.len();
            stats.voxels_updated = up.updated;
        }
        for &ci in &touched {
            let chunk = &mut self.store.chunks[ci as usize];
            chunk.seen = Seen([0; WORDS]);
            chunk.touched = false;
        }
        touched.clear();
        self.touched = touched;
        for &(_, _, _, err) in &hit_rays {
            self.max_spacing_error_m = self.max_spacing_error_m.max(err);
        }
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
        chunk.log_odds[l] = new as i8;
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

    fn inflate(&mut self, v: VoxelIndex, add: bool) {
        let mut cached_key = [i32::MIN; 3];
        let mut cached = 0u32;
        for o in &self.kernel {
            let t = [v[0] + o[0], v[1] + o[1], v[2] + o[2]];
            let key = chunk_of(t);
            if key != cached_key {
                cached_key = key;
                cached = self.store.get_or_create(key);
            }
            let chunk = &mut self.store.chunks[cached as usize];
            let inf = chunk.inflation.get_or_insert_with(|| Box::new([0u16; CHUNK_VOXELS]));
            let l = local_of(t);
            inf[l] = if add { inf[l].saturating_add(1) } else { inf[l].saturating_sub(1) };
        }
    }

    /// The obstacle distance `dbar(p, O) = min(d, beta_m)` (eq. dyO) from the occupied voxels of
    /// the map, made conservative: the distance to the nearest occupied voxel's *box* (a lower
    /// bound for any surface inside it), less the largest sample-spacing error of the hits in that
    /// voxel's chunk (a surface between LiDAR samples can lie in voxels no ray hit). See the
    /// `distance` module for the derivation. `beta_m` must be > 0.
    pub fn obstacle_distance(&self, p: &Point3<f64>, beta_m: f64) -> Result<ObstacleDistance, GovernorError> {
        finite_point("p", p)?;
        positive("beta_m", beta_m)?;
        let s = self.config.voxel_size_m;
        let cs = s * CHUNK_SIDE as f64;
        let Some(pv) = voxel_of(p, self.inv_voxel) else {
            return Ok(ObstacleDistance::none(beta_m));
        };
        let pc = chunk_of(pv);
        let ps = [pc[0] >> SUPER_BITS, pc[1] >> SUPER_BITS, pc[2] >> SUPER_BITS];
        let ss = cs * (1 << SUPER_BITS) as f64;
        let max_err = self.max_spacing_error_m as f64;
        let mut best_cons = f64::INFINITY;
        let mut best_raw = f64::INFINITY;
        let mut best_err = 0.0;
        let mut best_voxel: Option<VoxelIndex> = None;
        let max_ring = ((beta_m + max_err) / ss).ceil() as i32 + 1;
        let mut visit_chunk = |ci: u32, best_cons: &mut f64| {
            let c = &self.store.chunks[ci as usize];
            let err = c.spacing_error_m as f64;
            let key = c.key;
            let lo = Point3::new(key[0] as f64 * cs, key[1] as f64 * cs, key[2] as f64 * cs);
            let hi = lo + nalgebra::Vector3::repeat(cs);
            if point_box_distance(p, &lo, &hi) - err >= *best_cons {
                return;
            }
            for &l in &c.occupied {
                let v = voxel_from(key, l as usize);
                let vlo = Point3::new(v[0] as f64 * s, v[1] as f64 * s, v[2] as f64 * s);
                let vhi = vlo + nalgebra::Vector3::repeat(s);
                let d = point_box_distance(p, &vlo, &vhi);
                if d - err < *best_cons {
                    *best_cons = d - err;
                    best_raw = d;
                    best_err = err;
                    best_voxel = Some(v);
                }
            }
        };
        // Stage 1: the chunks within two chunk rings (most queries end here); stage 2: the
        // super-chunk lists, pruned by the best distance so far.
        const NEAR_RINGS: i32 = 2;
        for k in 0..=NEAR_RINGS {
            for dz in -k..=k {
                for dy in -k..=k {
                    for dx in -k..=k {
                        if dx.abs().max(dy.abs()).max(dz.abs()) == k
                            && let Some(ci) = self.store.find([pc[0] + dx, pc[1] + dy, pc[2] + dz])
                            && !self.store.chunks[ci as usize].occupied.is_empty()
                        {
                            visit_chunk(ci, &mut best_cons);
                        }
                    }
                }
            }
        }
        let near_done = NEAR_RINGS as f64 * cs - max_err >= best_cons.min(beta_m);
        let mut visit_super = |sk: [i32; 3], best_cons: &mut f64| {
            let Some(list) = self.supers.get(&pack_key(sk)) else { return };
            let lo = Point3::new(sk[0] as f64 * ss, sk[1] as f64 * ss, sk[2] as f64 * ss);
            let hi = lo + nalgebra::Vector3::repeat(ss);
            if point_box_distance(p, &lo, &hi) - max_err >= *best_cons {
                return;
            }
            for &ci in list {
                visit_chunk(ci, best_cons);
            }
        };
        for k in 0..=if near_done { -1 } else { max_ring } {
            let lower = (k - 1).max(0) as f64 * ss - max_err;
            if lower >= best_cons.min(beta_m) {
                break;
            }
            for dz in -k..=k {
                for dy in -k..=k {
                    let on_face = dz.abs() == k || dy.abs() == k;
                    if on_face {
                        for dx in -k..=k {
                            visit_super([ps[0] + dx, ps[1] + dy, ps[2] + dz], &mut best_cons);
                        }
                    } else {
                        visit_super([ps[0] - k, ps[1] + dy, ps[2] + dz], &mut best_cons);
                        if k != 0 {
                            visit_super([ps[0] + k, ps[1] + dy, ps[2] + dz], &mut best_cons);
                        }
                    }
                }
            }
        }
        Ok(match best_voxel {
            None => ObstacleDistance::none(beta_m),
            Some(v) => ObstacleDistance {
                distance_m: best_cons.clamp(0.0, beta_m),
                nearest_sample_m: best_raw,
                error_bound_m: best_err,
                nearest_point: Some(self.voxel_center(v)),
            },
        })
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
