//! A* replanning on the inflated occupancy map (section 5: "a reference path r is replanned
//! periodically using the A* algorithm to ensure that r(sigma) in int(F)"), then shortcutting
//! to a polyline by line-of-sight checks.
//!
//! * Graph: voxels of the map, 26-connected, step cost `s`, `sqrt(2) s` or `sqrt(3) s`. A voxel is
//!   traversable when it lies inside the search box (and the map bounds), is not inflated (no
//!   occupied voxel centre within `robot_radius_m + inflation_margin_m` of its centre) and, when
//!   unknown space is configured as blocked, is known. Diagonal moves may not cut corners: every
//!   voxel of the box spanned by the move must be traversable, so the straight segment between
//!   two consecutive voxel centres lies in the closed union of traversable voxels.
//! * Heuristic: the 3D octile distance `(sqrt(3) - sqrt(2)) d_min + (sqrt(2) - 1) d_mid + d_max`
//!   (times `s`), the exact obstacle-free 26-connected distance, hence admissible and consistent.
//! * Bounded search: the box spanned by start and goal grown by `search_margin_m` (cut to the map
//!   bounds) and a limit on expansions, so an unreachable goal in unknown-as-free space ends with
//!   [`PlanStatus::NoPath`] or [`PlanStatus::SearchLimit`].
//! * Start escape: when the start voxel is inflated but not occupied (the governor can sit within
//!   the inflation radius of an obstacle), the search may leave through inflated, non-occupied
//!   voxels until it reaches a traversable one; the plan says so.
//! * Shortcutting: from each kept point, the furthest following point of the raw path in line of
//!   sight (conservative supercover DDA through traversable voxels) is kept next.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::error::{GovernorError, finite_point, non_negative};
use crate::grid::{VoxelIndex, segment_supercover_clear};
use crate::map::{
    CHUNK_BITS, CHUNK_VOXELS, CellCache, KeyMap, OccupancyMap, VoxelState, chunk_of, local_of, pack_key,
    voxel_from,
};

/// How A* treats voxels never observed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnknownSpace {
    /// Optimistic: unknown voxels are traversable (the usual choice for exploration).
    #[default]
    Free,
    /// Pessimistic: unknown voxels are blocked.
    Blocked,
}

/// Parameters of the planner.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Treatment of unknown voxels.
    pub unknown: UnknownSpace,
    /// Largest number of node expansions before giving up with [`PlanStatus::SearchLimit`] (> 0).
    pub max_expansions: usize,
    /// The search box is the box spanned by start and goal grown by this much, metres.
    pub search_margin_m: f64,
    /// Shortcut the raw voxel path into a polyline.
    pub shortcut: bool,
    /// Let the search leave an inflated (not occupied) start voxel.
    pub start_escape: bool,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            unknown: UnknownSpace::Free,
            max_expansions: 1_000_000,
            search_margin_m: 10.0,
            shortcut: true,
            start_escape: true,
        }
    }
}

impl PlannerConfig {
    /// Checks every field; the error names the field and its value.
    pub fn validate(&self) -> Result<(), GovernorError> {
        if self.max_expansions == 0 {
            return Err(GovernorError::NotPositive { field: "max_expansions", value: 0.0 });
        }
        non_negative("search_margin_m", self.search_margin_m)?;
        Ok(())
    }
}

/// The outcome of a planning query.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum PlanStatus {
    /// A path was found.
    Found,
    /// The search box holds no path (the goal is unreachable within it).
    NoPath,
    /// The expansion limit was reached first.
    SearchLimit,
    /// The start voxel is occupied (or blocked and escape is off / not possible).
    StartBlocked,
    /// The goal voxel is not traversable.
    GoalBlocked,
}

/// A planning result. Paths are empty unless the status is [`PlanStatus::Found`].
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// What happened.
    pub status: PlanStatus,
    /// `start`, the voxel centres of the A* path, `goal`.
    pub raw_path: Vec<Point3<f64>>,
    /// The shortcut polyline from `start` to `goal` (the raw path when shortcutting is off).
    pub path: Vec<Point3<f64>>,
    /// Graph cost of the A* path from the start voxel to the goal voxel, metres.
    pub cost_m: f64,
    /// Nodes expanded.
    pub expansions: usize,
    /// Whether the path leaves the start through inflated voxels (start escape).
    pub start_escaped: bool,
}

impl Plan {
    fn outcome(status: PlanStatus, expansions: usize) -> Self {
        Self { status, raw_path: Vec::new(), path: Vec::new(), cost_m: 0.0, expansions, start_escaped: false }
    }
}

/// Length of a polyline, metres.
pub fn path_length_m(path: &[Point3<f64>]) -> f64 {
    path.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// Whether voxel `v` is traversable for the planner (ignoring the search box): inside the map
/// bounds, not inflated, and known unless `unknown` is [`UnknownSpace::Free`].
pub fn voxel_traversable(map: &OccupancyMap, v: VoxelIndex, unknown: UnknownSpace) -> bool {
    map.in_bounds(v)
        && !map.is_inflated_at(v)
        && (unknown == UnknownSpace::Free || map.state_at(v) != VoxelState::Unknown)
}

/// Whether the segment `a -> b` touches only traversable voxels (conservative supercover DDA).
pub fn segment_clear(map: &OccupancyMap, a: &Point3<f64>, b: &Point3<f64>, unknown: UnknownSpace) -> bool {
    if !a.iter().chain(b.iter()).all(|v| v.is_finite()) {
        return false;
    }
    let mut cache = CellCache::default();
    segment_supercover_clear(a, b, 1.0 / map.voxel_size_m(), |v| {
        let (state, inflated) = map.cell_cached(v, &mut cache);
        map.in_bounds(v) && !inflated && (unknown == UnknownSpace::Free || state != VoxelState::Unknown)
    })
}

/// Whether every segment of `path` is clear (see [`segment_clear`]); use it to decide when a
/// path must be replanned after map updates.
pub fn path_clear(map: &OccupancyMap, path: &[Point3<f64>], unknown: UnknownSpace) -> bool {
    path.windows(2).all(|w| segment_clear(map, &w[0], &w[1], unknown))
}

#[derive(Clone, Copy)]
struct Node {
    voxel: VoxelIndex,
    g: f64,
    parent: u32,
    closed: bool,
    escape: bool,
}

#[derive(Clone, Copy, PartialEq)]
struct OpenItem {
    f: f64,
    g: f64,
    node: u32,
}

impl Eq for OpenItem {}

impl Ord for OpenItem {
    fn cmp(&self, other: &Self) -> Ordering {
        // BinaryHeap is a max-heap: smallest f first, then largest g (deepest) first.
        other.f.total_cmp(&self.f).then_with(|| self.g.total_cmp(&other.g))
    }
}

impl PartialOrd for OpenItem {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The 26 moves, their unit costs and, for each, the bitmask of the moves whose voxels must
/// also be passable so that the move cuts no corner (its sub-moves).
struct Moves {
    offsets: [[i32; 3]; 26],
    cost: [f64; 26],
    required: [u32; 26],
}

impl Moves {
    fn new() -> Self {
        let mut offsets = [[0i32; 3]; 26];
        let mut n = 0;
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if (dx, dy, dz) != (0, 0, 0) {
                        offsets[n] = [dx, dy, dz];
                        n += 1;
                    }
                }
            }
        }
        let cost = offsets.map(|o| ((o[0] * o[0] + o[1] * o[1] + o[2] * o[2]) as f64).sqrt());
        let required = std::array::from_fn(|i| {
            let o = offsets[i];
            let mut req = 0u32;
            for (j, p) in offsets.iter().enumerate() {
                // p is a sub-move of o: every non-zero component of p equals o's, p != o.
                if j != i && (0..3).all(|k| p[k] == 0 || p[k] == o[k]) {
                    req |= 1 << j;
                }
            }
            req
        });
        Self { offsets, cost, required }
    }
}

#[inline]
fn octile(a: VoxelIndex, b: VoxelIndex) -> f64 {
    let mut d = [(a[0] - b[0]).unsigned_abs(), (a[1] - b[1]).unsigned_abs(), (a[2] - b[2]).unsigned_abs()];
    d.sort_unstable();
    const S3: f64 = 1.732_050_807_568_877_2;
    const S2: f64 = std::f64::consts::SQRT_2;
    (S3 - S2) * d[0] as f64 + (S2 - 1.0) * d[1] as f64 + d[2] as f64
}

const UNCLASSIFIED: u8 = 0;
const FREE: u8 = 1;
const ESCAPE: u8 = 2;
const BLOCKED: u8 = 3;
const NO_NODE: u32 = u32::MAX;

/// Search state of one map chunk's worth of voxels (same keys and local layout as the map):
/// lazily classified cells and the node index of each cell, so that neighbour lookups need no
/// hashing inside a block.
struct SearchBlock {
    key: [i32; 3],
    map_slot: Option<u32>,
    /// Whether some cell of the block may lie outside the search box or the map bounds.
    edge: bool,
    cell: Box<[u8; CHUNK_VOXELS]>,
    node: Box<[u32; CHUNK_VOXELS]>,
}

/// Everything a search reads: map, box, policy.
struct SearchSpace<'m> {
    map: &'m OccupancyMap,
    lo: [i32; 3],
    hi: [i32; 3],
    unknown: UnknownSpace,
}

impl SearchSpace<'_> {
    #[inline]
    fn classify(&self, block: &SearchBlock, l: usize) -> u8 {
        if block.edge {
            let v = voxel_from(block.key, l);
            if (0..3).any(|k| v[k] < self.lo[k] || v[k] > self.hi[k]) || !self.map.in_bounds(v) {
                return BLOCKED;
            }
        }
        let (state, inflated) = match block.map_slot {
            Some(slot) => self.map.chunk_cell(slot, l),
            None => (VoxelState::Unknown, false),
        };
        if state == VoxelState::Occupied
            || (self.unknown == UnknownSpace::Blocked && state == VoxelState::Unknown)
        {
            BLOCKED
        } else if inflated {
            ESCAPE
        } else {
            FREE
        }
    }
}

/// An A* planner with reusable buffers.
pub struct Planner {
    config: PlannerConfig,
    moves: Moves,
    nodes: Vec<Node>,
    blocks: Vec<SearchBlock>,
    blocks_used: usize,
    block_index: KeyMap<u32>,
    open: BinaryHeap<OpenItem>,
}

impl std::fmt::Debug for Planner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Planner").field("config", &self.config).finish()
    }
}

impl Planner {
    /// A planner with the given parameters.
    pub fn new(config: PlannerConfig) -> Result<Self, GovernorError> {
        config.validate()?;
        Ok(Self {
            config,
            moves: Moves::new(),
            nodes: Vec::new(),
            blocks: Vec::new(),
            blocks_used: 0,
            block_index: KeyMap::default(),
            open: BinaryHeap::new(),
        })
    }

    /// The parameters.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// The block holding chunk `key`, created (or recycled) on first use.
    fn block(&mut self, space: &SearchSpace<'_>, key: [i32; 3]) -> u32 {
        if let Some(&b) = self.block_index.get(&pack_key(key)) {
            return b;
        }
        let side = 1i32 << CHUNK_BITS;
        let bl = [key[0] * side, key[1] * side, key[2] * side];
        let inside_box = (0..3).all(|k| bl[k] >= space.lo[k] && bl[k] + side - 1 <= space.hi[k]);
        let inside_bounds = space.map.config().bounds.is_none_or(|b| {
            let s = space.map.voxel_size_m();
            (0..3).all(|k| bl[k] as f64 * s >= b.min_m[k] && (bl[k] + side) as f64 * s <= b.max_m[k])
        });
        let map_slot = space.map.chunk_slot(key);
        let edge = !(inside_box && inside_bounds);
        let b = self.blocks_used;
        if b < self.blocks.len() {
            let blk = &mut self.blocks[b];
            blk.key = key;
            blk.map_slot = map_slot;
            blk.edge = edge;
            blk.cell.fill(UNCLASSIFIED);
            blk.node.fill(NO_NODE);
        } else {
            self.blocks.push(SearchBlock {
                key,
                map_slot,
                edge,
                cell: Box::new([UNCLASSIFIED; CHUNK_VOXELS]),
                node: Box::new([NO_NODE; CHUNK_VOXELS]),
            });
        }
        self.blocks_used += 1;
        self.block_index.insert(pack_key(key), b as u32);
        b as u32
    }

    #[inline]
    fn cell(&mut self, space: &SearchSpace<'_>, b: u32, l: usize) -> u8 {
        let blk = &mut self.blocks[b as usize];
        let c = blk.cell[l];
        if c != UNCLASSIFIED {
            return c;
        }
        let c = space.classify(blk, l);
        blk.cell[l] = c;
        c
    }

    /// Plans from `start` to `goal` (world metres) on `map`. Errors for non-finite points and for
    /// a start or goal outside the map bounds; every other outcome is a [`PlanStatus`].
    pub fn plan(
        &mut self,
        map: &OccupancyMap,
        start: &Point3<f64>,
        goal: &Point3<f64>,
    ) -> Result<Plan, GovernorError> {
        finite_point("start", start)?;
        finite_point("goal", goal)?;
        if let Some(b) = &map.config().bounds {
            for (field, p) in [("start", start), ("goal", goal)] {
                if !b.contains(p) {
                    return Err(GovernorError::OutsideBounds {
                        field,
                        x: p.x,
                        y: p.y,
                        z: p.z,
                        bounds: b.to_string(),
                    });
                }
            }
        }
        let far = |field: &'static str, p: &Point3<f64>| GovernorError::OutOfRange {
            field,
            value: p.coords.amax(),
            reason: "point too far from the map origin",
        };
        let sv = map.voxel_index(start).ok_or_else(|| far("start", start))?;
        let gv = map.voxel_index(goal).ok_or_else(|| far("goal", goal))?;
        let s = map.voxel_size_m();
        let margin = (self.config.search_margin_m / s).ceil() as i64;
        let mut lo = [0i32; 3];
        let mut hi = [0i32; 3];
        for k in 0..3 {
            lo[k] = (sv[k].min(gv[k]) as i64 - margin).max(-(1 << 22)) as i32;
            hi[k] = (sv[k].max(gv[k]) as i64 + margin).min(1 << 22) as i32;
        }
        let space = SearchSpace { map, lo, hi, unknown: self.config.unknown };
        self.nodes.clear();
        self.block_index.clear();
        self.blocks_used = 0;
        self.open.clear();

        let sb = self.block(&space, chunk_of(sv));
        let sl = local_of(sv);
        let escaping = match self.cell(&space, sb, sl) {
            FREE => false,
            ESCAPE if self.config.start_escape => true,
            _ => return Ok(Plan::outcome(PlanStatus::StartBlocked, 0)),
        };
        let gb = self.block(&space, chunk_of(gv));
        if self.cell(&space, gb, local_of(gv)) != FREE {
            return Ok(Plan::outcome(PlanStatus::GoalBlocked, 0));
        }
        self.nodes.push(Node { voxel: sv, g: 0.0, parent: u32::MAX, closed: false, escape: escaping });
        self.blocks[sb as usize].node[sl] = 0;
        self.open.push(OpenItem { f: octile(sv, gv), g: 0.0, node: 0 });
        let mut expansions = 0usize;
        let mut found: Option<u32> = None;
        let mut status = PlanStatus::NoPath;
        let mut cell_of = [BLOCKED; 26];
        let mut where_of = [(0u32, 0usize); 26];
        while let Some(item) = self.open.pop() {
            let ni = item.node as usize;
            if self.nodes[ni].closed || item.g > self.nodes[ni].g {
                continue;
            }
            self.nodes[ni].closed = true;
            let node = self.nodes[ni];
            if node.voxel == gv {
                found = Some(item.node);
                break;
            }
            if expansions >= self.config.max_expansions {
                status = PlanStatus::SearchLimit;
                break;
            }
            expansions += 1;
            let home_key = chunk_of(node.voxel);
            let home = self.block(&space, home_key);
            let mut other_key = [i32::MIN; 3];
            let mut other = 0u32;
            let mut passable = 0u32;
            for m in 0..26 {
                let o = self.moves.offsets[m];
                let v = [node.voxel[0] + o[0], node.voxel[1] + o[1], node.voxel[2] + o[2]];
                let key = chunk_of(v);
                let b = if key == home_key {
                    home
                } else if key == other_key {
                    other
                } else {
                    other_key = key;
                    other = self.block(&space, key);
                    other
                };
                let l = local_of(v);
                let c = self.cell(&space, b, l);
                cell_of[m] = c;
                where_of[m] = (b, l);
                if c == FREE || (node.escape && c == ESCAPE) {
                    passable |= 1 << m;
                }
            }
            for m in 0..26 {
                if passable & (1 << m) == 0 || self.moves.required[m] & !passable != 0 {
                    continue;
                }
                let (b, l) = where_of[m];
                let o = self.moves.offsets[m];
                let v = [node.voxel[0] + o[0], node.voxel[1] + o[1], node.voxel[2] + o[2]];
                let g = node.g + self.moves.cost[m];
                let escape = cell_of[m] == ESCAPE;
                let existing = self.blocks[b as usize].node[l];
                let idx = if existing != NO_NODE {
                    let n = &mut self.nodes[existing as usize];
                    if n.closed || g >= n.g {
                        continue;
                    }
                    n.g = g;
                    n.parent = item.node;
                    n.escape = escape;
                    existing
                } else {
                    let idx = self.nodes.len() as u32;
                    self.nodes.push(Node { voxel: v, g, parent: item.node, closed: false, escape });
                    self.blocks[b as usize].node[l] = idx;
                    idx
                };
                self.open.push(OpenItem { f: g + octile(v, gv), g, node: idx });
            }
        }
        let unknown = self.config.unknown;
        let Some(goal_node) = found else {
            return Ok(Plan::outcome(status, expansions));
        };
        let mut voxels = Vec::new();
        let mut cur = goal_node;
        while cur != u32::MAX {
            let n = &self.nodes[cur as usize];
            voxels.push(n.voxel);
            cur = n.parent;
        }
        voxels.reverse();
        let escape_len = voxels.iter().take_while(|v| map.is_inflated_at(**v)).count();
        let mut raw_path = Vec::with_capacity(voxels.len() + 2);
        raw_path.push(*start);
        raw_path.extend(voxels.iter().map(|v| map.voxel_center(*v)));
        raw_path.push(*goal);
        let cost_m = self.nodes[goal_node as usize].g * s;
        let path = if self.config.shortcut {
            // Keep the escape prefix as it is (it runs through inflated voxels), shortcut the rest.
            let keep = escape_len.min(raw_path.len() - 1);
            let mut out: Vec<Point3<f64>> = raw_path[..keep].to_vec();
            out.extend(shortcut(map, &raw_path[keep..], unknown));
            out
        } else {
            raw_path.clone()
        };
        Ok(Plan {
            status: PlanStatus::Found,
            raw_path,
            path,
            cost_m,
            expansions,
            start_escaped: escape_len > 0,
        })
    }
}

/// Line-of-sight shortcutting: from each kept point `i`, probe the following points at
/// `i + 1, i + 2, i + 4, ...` while the segment from `i` stays clear, then bisect between the last
/// clear and the first blocked probe; keep the furthest clear one found. Every kept segment is
/// checked clear, and `O(log n)` checks per kept point keep long raw paths cheap.
fn shortcut(map: &OccupancyMap, raw: &[Point3<f64>], unknown: UnknownSpace) -> Vec<Point3<f64>> {
    if raw.len() <= 2 {
        return raw.to_vec();
    }
    let last = raw.len() - 1;
    let mut out = vec![raw[0]];
    let mut i = 0;
    while i < last {
        // raw[i] -> raw[i + 1] is a move of the raw path (clear by construction).
        let mut good = i + 1;
        let mut step = 1;
        let mut bad = None;
        while good < last {
            let probe = (i + 2 * step).min(last);
            if segment_clear(map, &raw[i], &raw[probe], unknown) {
                good = probe;
                step *= 2;
            } else {
                bad = Some(probe);
                break;
            }
        }
        if let Some(mut hi) = bad {
            while hi - good > 1 {
                let mid = good + (hi - good) / 2;
                if segment_clear(map, &raw[i], &raw[mid], unknown) {
                    good = mid;
                } else {
                    hi = mid;
                }
            }
        }
        out.push(raw[good]);
        i = good;
    }
    out
}
