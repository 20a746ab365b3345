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
use crate::map::{CellCache, KeyMap, OccupancyMap, VoxelState};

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

#[inline]
fn pack_voxel(v: VoxelIndex) -> u64 {
    const M: u64 = (1 << 21) - 1;
    ((v[0] as u64 & M) << 42) | ((v[1] as u64 & M) << 21) | (v[2] as u64 & M)
}

/// The 26 moves, their unit costs and, for each, the indices (into the move table) of the
/// moves whose voxels must also be free so that the move cuts no corner.
struct Moves {
    offsets: [[i32; 3]; 26],
    cost: [f64; 26],
    required: [Vec<usize>; 26],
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
            let mut req = Vec::new();
            for (j, p) in offsets.iter().enumerate() {
                // p is a sub-move of o: every non-zero component of p equals o's, p != o.
                if j != i && (0..3).all(|k| p[k] == 0 || p[k] == o[k]) {
                    req.push(j);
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

/// An A* planner with reusable buffers.
pub struct Planner {
    config: PlannerConfig,
    moves: Moves,
    nodes: Vec<Node>,
    index: KeyMap<u32>,
    open: BinaryHeap<OpenItem>,
}

impl std::fmt::Debug for Planner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Planner").field("config", &self.config).finish()
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Cell {
    Free,
    /// Inflated but not occupied (passable only during a start escape).
    Escape,
    Blocked,
}

impl Planner {
    /// A planner with the given parameters.
    pub fn new(config: PlannerConfig) -> Result<Self, GovernorError> {
        config.validate()?;
        Ok(Self {
            config,
            moves: Moves::new(),
            nodes: Vec::new(),
            index: KeyMap::default(),
            open: BinaryHeap::new(),
        })
    }

    /// The parameters.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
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
        let unknown = self.config.unknown;
        let margin = (self.config.search_margin_m / s).ceil() as i64;
        let mut lo = [0i32; 3];
        let mut hi = [0i32; 3];
        for k in 0..3 {
            lo[k] = (sv[k].min(gv[k]) as i64 - margin).max(i32::MIN as i64 / 2) as i32;
            hi[k] = (sv[k].max(gv[k]) as i64 + margin).min(i32::MAX as i64 / 2) as i32;
        }
        let mut cache = CellCache::default();
        let mut classify = |v: VoxelIndex| -> Cell {
            if (0..3).any(|k| v[k] < lo[k] || v[k] > hi[k]) || !map.in_bounds(v) {
                return Cell::Blocked;
            }
            let (state, inflated) = map.cell_cached(v, &mut cache);
            if state == VoxelState::Occupied
                || (unknown == UnknownSpace::Blocked && state == VoxelState::Unknown)
            {
                Cell::Blocked
            } else if inflated {
                Cell::Escape
            } else {
                Cell::Free
            }
        };
        let start_cell = classify(sv);
        let escaping = match start_cell {
            Cell::Free => false,
            Cell::Escape if self.config.start_escape => true,
            _ => return Ok(Plan::outcome(PlanStatus::StartBlocked, 0)),
        };
        if classify(gv) != Cell::Free {
            return Ok(Plan::outcome(PlanStatus::GoalBlocked, 0));
        }

        self.nodes.clear();
        self.index.clear();
        self.open.clear();
        self.nodes.push(Node { voxel: sv, g: 0.0, parent: u32::MAX, closed: false, escape: escaping });
        self.index.insert(pack_voxel(sv), 0);
        self.open.push(OpenItem { f: octile(sv, gv), g: 0.0, node: 0 });
        let mut expansions = 0usize;
        let mut found: Option<u32> = None;
        let mut status = PlanStatus::NoPath;
        let mut cells = [Cell::Blocked; 26];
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
            for (m, o) in self.moves.offsets.iter().enumerate() {
                cells[m] = classify([node.voxel[0] + o[0], node.voxel[1] + o[1], node.voxel[2] + o[2]]);
            }
            let passable = |c: Cell| c == Cell::Free || (node.escape && c == Cell::Escape);
            for m in 0..26 {
                if !passable(cells[m]) || !self.moves.required[m].iter().all(|&j| passable(cells[j])) {
                    continue;
                }
                let o = self.moves.offsets[m];
                let v = [node.voxel[0] + o[0], node.voxel[1] + o[1], node.voxel[2] + o[2]];
                let g = node.g + self.moves.cost[m];
                let escape = cells[m] == Cell::Escape;
                let key = pack_voxel(v);
                let idx = match self.index.get(&key) {
                    Some(&idx) => {
                        let n = &mut self.nodes[idx as usize];
                        if n.closed || g >= n.g {
                            continue;
                        }
                        n.g = g;
                        n.parent = item.node;
                        n.escape = escape;
                        idx
                    }
                    None => {
                        let idx = self.nodes.len() as u32;
                        self.nodes.push(Node { voxel: v, g, parent: item.node, closed: false, escape });
                        self.index.insert(key, idx);
                        idx
                    }
                };
                self.open.push(OpenItem { f: g + octile(v, gv), g, node: idx });
            }
        }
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
        let escape_len = voxels
            .iter()
            .take_while(|v| {
                let (_, inflated) = map.cell_cached(**v, &mut cache);
                inflated
            })
            .count();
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

/// Greedy line-of-sight shortcutting: from each kept point, keep the furthest following point
/// reachable by walking forward while the segment stays clear.
fn shortcut(map: &OccupancyMap, raw: &[Point3<f64>], unknown: UnknownSpace) -> Vec<Point3<f64>> {
    if raw.len() <= 2 {
        return raw.to_vec();
    }
    let mut out = vec![raw[0]];
    let mut i = 0;
    while i < raw.len() - 1 {
        let mut j = i + 1;
        while j + 1 < raw.len() && segment_clear(map, &raw[i], &raw[j + 1], unknown) {
            j += 1;
        }
        out.push(raw[j]);
        i = j;
    }
    out
}
