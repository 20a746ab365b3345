//! The truncated obstacle distance `dbar(g, O) = min(d(g, O), beta)` of eq. (dyO), measured
//! from the current LiDAR scan (its nearest return, as in the paper's evaluation:
//! `dbar(g) ~ min_{y in P(t)} |g - y|`, by a linear scan and then a static KD-tree) or from the accumulated occupancy map, and made
//! *conservative*: the returned distance is a lower bound of the true distance to the sensed
//! surface (up to `beta`), so that the dynamic safety margin of eq. (pbf) built on it stays safe.
//!
//! # The error bound
//!
//! Let `o` be the sensor origin, `g` the query point, `P` the returns within range `R`, and let
//! the sensor sample azimuth in steps of `h` and elevation in steps of `v` (radians). Every
//! direction inside the field of view lies within the angle `theta = sqrt(h^2 + v^2) / 2` of a
//! beam (the centre of a cell of four neighbouring beams is the farthest from them; azimuth
//! steps shrink by `cos(elevation)` on the sphere, so this is an upper bound).
//!
//! 1. *Angular resolution.* The *sensed surface* `S` of a scan is the part of the obstacles'
//!    surface that is visible from `o`, inside the field of view and range, and satisfies
//!    assumption (A): within a beam cell the surface is one planar patch (smooth at the scale of
//!    the beam spacing: no edge, no obstacle thinner than the beam spacing), hit by the beam
//!    nearest to `x` (no occlusion in between), whose normal makes an angle of at most `phi_max`
//!    with the viewing ray (`max_incidence_rad`). Let `x` in `S` be at range `rho = |x - o|` and
//!    `y` the return of the nearest beam, at angle `alpha <= theta` from `x`. In the triangle
//!    `o x y` the angle at `x` lies within `phi_max` of a right angle (`x y` runs in the patch),
//!    so the angle at `y` is at least `pi/2 - phi_max - theta` and, by the law of sines,
//!    `|x - y| = rho sin(alpha) / sin(angle at y) <= k' rho` with
//!    `k' = sin(theta) / cos(phi_max + theta)` ([`SensorResolution::spacing_error_per_m`]; the
//!    first-order `theta / cos(phi_max)` is slightly smaller, hence not an upper bound).
//! 2. *From the nearest sample to the surface.* Let `d* = min_{y in P} |g - y|` and let the true
//!    distance `d = d(g, S)` be attained at `x`. If `d >= d*` there is nothing to show;
//!    otherwise `d* <= |g - y| <= d + k' rho` with `rho <= |g - o| + d < |g - o| + d*`, hence
//!    `d >= d* - k' (|g - o| + d*)`.
//! 3. *Range.* Only surfaces within `R` of `o` are sensed; every point within `R - |g - o|` of `g`
//!    is within `R` of `o`. So the scan distance is
//!    `dbar = min(max(0, d* - k' (|g - o| + d*)), R - |g - o|, beta)` (and `min(R - |g - o|, beta)`
//!    when there is no return). Under (A) this holds for every scan, with no further assumption.
//! 4. *Voxels.* The map keeps, per occupied voxel `v`, the smallest range `rho_v` at which `v`
//!    received a return (rounded up to a 1/254 of the map's `max_range_m`, in a byte). A return
//!    `y` at range `rho_y` covers the sensed points `x` of its beam cell within
//!    `|x - y| <= k' rho_x` and `rho_x <= rho_y + |x - y|`, so within
//!    `e(rho_y) = k' rho_y / (1 - k')` ([`SensorResolution::return_error_per_m`]). A voxel's
//!    box `B_v` holds its returns, so for a point `x` within `e_v = e(rho_v)` of `B_v`,
//!    `d(g, x) >= d(g, B_v) - e_v`; the map's distance is
//!    `dbar = clamp(min_v (d(g, B_v) - e_v), 0, beta)`, the box distance being at least
//!    `|g - c_v| - sqrt(3) s / 2` for the centre `c_v` and voxel edge `s`.
//!
//! What the map's bound covers, exactly: every surface point within `e_v` of an occupied box
//! `B_v`. By (A) that includes every point that the scan which gave `v` its nearest return
//! sensed next to that return. A point sensed only from farther away (its own covering return
//! lies in some voxel `v` with an error `e(rho) > e_v`) is covered only under assumption (M):
//! *over the flight, the surface around a voxel was sampled at least as densely as by the
//! voxel's nearest observation*. (M) holds where the nearer scans saw the surface around `v`,
//! which is the usual case for a robot flying toward what it passes (successive scans from
//! positions `delta` apart also fill the beam gaps to about `delta`); it can fail at the edges
//! of the nearer views (field-of-view boundary, occlusion boundaries), and there the bound
//! exceeds the distance to such a point by at most `e(rho_far) - e_v <= e(max_range_m) - e_v`
//! (a lower `max_range_m`, the returns that mark voxels, caps it). The previous design took
//! per 3.2 m chunk the largest error of any return in it: valid under (A) alone, but one grazing
//! 30 m ground return made every voxel of its chunk more than a metre "closer".
//!
//! Not covered (the caller must handle these): surfaces never sensed (outside the field of view
//! of every scan so far, occluded, beyond range): a 16-beam LiDAR sees +-15 degrees, so the
//! ground and box tops right below, and slabs right above, are known only from earlier scans
//! (the map), as in the paper, where `dbar` is the distance to the sensed points; surfaces that
//! break (A) (edges inside a beam cell, obstacles thinner than the beam spacing, incidence beyond
//! `phi_max`: a horizontal surface seen by a level +-15 degree LiDAR is always seen at 75 degrees
//! or more, so for the map it rests on (M) and on the voxel boxes alone); and range noise (add
//! its bound as a margin).

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::error::{GovernorError, finite_point, positive};

/// A LiDAR's angular resolution and the surface-incidence assumption of the error bound.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorResolution {
    /// Azimuth step between neighbouring beams, radians (> 0).
    pub horizontal_step_rad: f64,
    /// Elevation step between neighbouring beams, radians (> 0).
    pub vertical_step_rad: f64,
    /// Largest angle between a surface normal and the viewing ray assumed by the bound, radians
    /// (in `[0, pi/2)`).
    pub max_incidence_rad: f64,
}

impl Default for SensorResolution {
    /// A VLP-16-like sensor: 360 azimuths (1 degree), 16 beams over +-15 degrees (2 degrees),
    /// incidence up to 60 degrees.
    fn default() -> Self {
        Self {
            horizontal_step_rad: 1f64.to_radians(),
            vertical_step_rad: 2f64.to_radians(),
            max_incidence_rad: 60f64.to_radians(),
        }
    }
}

impl SensorResolution {
    /// A resolution from beam counts: `azimuths` over 360 degrees and `beams` over a vertical field
    /// of view `vertical_fov_rad` (`beams >= 2`).
    pub fn from_beams(
        azimuths: usize,
        beams: usize,
        vertical_fov_rad: f64,
        max_incidence_rad: f64,
    ) -> Result<Self, GovernorError> {
        if azimuths == 0 {
            return Err(GovernorError::NotPositive { field: "azimuths", value: 0.0 });
        }
        if beams < 2 {
            return Err(GovernorError::OutOfRange {
                field: "beams",
                value: beams as f64,
                reason: "must be >= 2",
            });
        }
        let s = Self {
            horizontal_step_rad: std::f64::consts::TAU / azimuths as f64,
            vertical_step_rad: vertical_fov_rad / (beams - 1) as f64,
            max_incidence_rad,
        };
        s.validate()?;
        Ok(s)
    }

    /// Checks every field; the error names the field and its value.
    pub fn validate(&self) -> Result<(), GovernorError> {
        positive("sensor.horizontal_step_rad", self.horizontal_step_rad)?;
        positive("sensor.vertical_step_rad", self.vertical_step_rad)?;
        let a = self.max_incidence_rad;
        if !(a.is_finite() && (0.0..std::f64::consts::FRAC_PI_2 - 1e-6).contains(&a)) {
            return Err(GovernorError::OutOfRange {
                field: "sensor.max_incidence_rad",
                value: a,
                reason: "must be in [0, pi/2)",
            });
        }
        let k = self.spacing_error_per_m();
        if !(k.is_finite() && k < 0.5) {
            return Err(GovernorError::OutOfRange {
                field: "sensor.max_incidence_rad",
                value: a,
                reason: "with half the beam-cell diagonal it must stay well below pi/2 (the spacing error \
                         sin(theta) / cos(phi_max + theta) must be below 0.5 m per metre of range)",
            });
        }
        Ok(())
    }

    /// The worst angle between a direction in the field of view and the nearest beam,
    /// `theta = sqrt(h^2 + v^2) / 2`, radians.
    pub fn half_cell_diagonal_rad(&self) -> f64 {
        0.5 * self.horizontal_step_rad.hypot(self.vertical_step_rad)
    }

    /// `k' = sin(theta) / cos(phi_max + theta)`: a sensed surface point at range `rho` lies
    /// within `k' rho` of a return (see the module docs). Infinite when `phi_max + theta >= pi/2`.
    pub fn spacing_error_per_m(&self) -> f64 {
        let theta = self.half_cell_diagonal_rad();
        let c = (self.max_incidence_rad + theta).cos();
        if c > 0.0 { theta.sin() / c } else { f64::INFINITY }
    }

    /// `k' / (1 - k')`: the sensed surface points that a return at range `rho` covers lie within
    /// `rho k' / (1 - k')` of it (the map's per-voxel error; see the module docs).
    pub fn return_error_per_m(&self) -> f64 {
        let k = self.spacing_error_per_m();
        if k < 1.0 { k / (1.0 - k) } else { f64::INFINITY }
    }
}

/// A conservative obstacle distance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObstacleDistance {
    /// `dbar`, the conservative truncated distance in `[0, beta]`, metres.
    pub distance_m: f64,
    /// Distance to the nearest sample (return or occupied voxel box), infinite if none, metres.
    pub nearest_sample_m: f64,
    /// The error subtracted from `nearest_sample_m` (before clamping), metres.
    pub error_bound_m: f64,
    /// The nearest return (or occupied voxel centre), if any.
    pub nearest_point: Option<Point3<f64>>,
}

impl ObstacleDistance {
    pub(crate) fn none(beta_m: f64) -> Self {
        Self { distance_m: beta_m, nearest_sample_m: f64::INFINITY, error_bound_m: 0.0, nearest_point: None }
    }
}

/// Leaf size of the scan KD-tree.
const LEAF: usize = 8;

/// A static, implicit KD-tree: the points are reordered so that each range `[lo, hi)` longer
/// than a leaf is split at its middle element on the axis of largest extent (stored at the
/// middle index). Built once per scan in `O(n log n)` with no allocation beyond the two arrays.
#[derive(Debug, Clone, Default)]
struct KdTree {
    points: Vec<[f64; 3]>,
    axes: Vec<u8>,
}

impl KdTree {
    fn new(points: Vec<[f64; 3]>) -> Self {
        let mut tree = Self { axes: vec![0; points.len()], points };
        let n = tree.points.len();
        tree.build(0, n);
        tree
    }

    fn build(&mut self, lo: usize, hi: usize) {
        if hi - lo <= LEAF {
            return;
        }
        let mut min = [f64::INFINITY; 3];
        let mut max = [f64::NEG_INFINITY; 3];
        for p in &self.points[lo..hi] {
            for k in 0..3 {
                min[k] = min[k].min(p[k]);
                max[k] = max[k].max(p[k]);
            }
        }
        let ext = [max[0] - min[0], max[1] - min[1], max[2] - min[2]];
        let axis = if ext[0] >= ext[1] && ext[0] >= ext[2] {
            0
        } else if ext[1] >= ext[2] {
            1
        } else {
            2
        };
        let mid = lo + (hi - lo) / 2;
        self.points[lo..hi].select_nth_unstable_by(mid - lo, |a, b| a[axis].total_cmp(&b[axis]));
        self.axes[mid] = axis as u8;
        self.build(lo, mid);
        self.build(mid + 1, hi);
    }

    /// The nearest point to `q` and its squared distance.
    fn nearest(&self, q: &[f64; 3]) -> Option<(usize, f64)> {
        if self.points.is_empty() {
            return None;
        }
        let mut best = (0usize, f64::INFINITY);
        let mut off = [0.0f64; 3];
        self.search(q, 0, self.points.len(), 0.0, &mut off, &mut best);
        Some(best)
    }

    /// Depth-first search with the incremental cell distance of Arya and Mount: `rd` is the
    /// squared distance from `q` to the cell of `[lo, hi)`, `off` its per-axis offsets.
    fn search(
        &self,
        q: &[f64; 3],
        lo: usize,
        hi: usize,
        rd: f64,
        off: &mut [f64; 3],
        best: &mut (usize, f64),
    ) {
        let d2 = |p: &[f64; 3]| dist2(p, q);
        if hi - lo <= LEAF {
            for i in lo..hi {
                let d = d2(&self.points[i]);
                if d < best.1 {
                    *best = (i, d);
                }
            }
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let axis = self.axes[mid] as usize;
        let p = &self.points[mid];
        let d = d2(p);
        if d < best.1 {
            *best = (mid, d);
        }
        let diff = q[axis] - p[axis];
        let (first, second) =
            if diff < 0.0 { ((lo, mid), (mid + 1, hi)) } else { ((mid + 1, hi), (lo, mid)) };
        self.search(q, first.0, first.1, rd, off, best);
        let old = off[axis];
        let far_rd = rd - old * old + diff * diff;
        if far_rd < best.1 {
            off[axis] = diff;
            self.search(q, second.0, second.1, far_rd, off, best);
            off[axis] = old;
        }
    }
}

/// The squared distance from `q` to `p`, as the KD-tree computes it.
#[inline(always)]
fn dist2(p: &[f64; 3], q: &[f64; 3]) -> f64 {
    (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)
}

/// The first of the points nearest to `q` and its squared distance, by a linear scan in blocks
/// of [`BLOCK`] points: a block's least squared distance over four interleaved lanes (a
/// minimum is exact, so the lanes' order does not change it), the first block that attains
/// the least of all, and in it the first point that does.
fn nearest_linear(points: &[[f64; 3]], q: &[f64; 3]) -> Option<(usize, f64)> {
    if points.is_empty() {
        return None;
    }
    let min = |a: f64, b: f64| if b < a { b } else { a };
    let block_min = |block: &[[f64; 3]]| {
        let mut lanes = [f64::INFINITY; 4];
        let mut quads = block.chunks_exact(4);
        for quad in &mut quads {
            for (lane, p) in lanes.iter_mut().zip(quad) {
                *lane = min(*lane, dist2(p, q));
            }
        }
        let tail = quads.remainder().iter().fold(f64::INFINITY, |m, p| min(m, dist2(p, q)));
        lanes.iter().fold(tail, |m, &d| min(m, d))
    };
    let (mut least, mut first_block) = (f64::INFINITY, 0);
    for (b, block) in points.chunks(BLOCK).enumerate() {
        let d = block_min(block);
        if d < least {
            (least, first_block) = (d, b);
        }
    }
    // (A NaN distance never wins; with none below infinity, as the tree: the first point.)
    let start = first_block * BLOCK;
    let i = points[start..].iter().position(|p| dist2(p, q) == least).map_or(0, |i| start + i);
    Some((i, least))
}

/// Points per block of [`nearest_linear`].
const BLOCK: usize = 64;

/// Queries answered by a linear scan over the returns before the KD-tree is built (see
/// [`ScanDistanceField`]).
const LINEAR_QUERIES: u32 = 32;

/// Nearest-return queries on one scan: a linear scan over its returns for the first
/// `LINEAR_QUERIES` (32) queries, then a KD-tree built on demand.
///
/// The navigation loop asks about a dozen queries of a scan (one per control step between two
/// scans), and building the tree (`O(n log n)` partitioning of some 10^4 returns) cost more
/// than all of them done linearly: measured on the development machine (2-core AMD EPYC, the
/// default forest flight) the build was a fifth of the loop's CPU time. Both paths compute the
/// same squared distance `(x - qx)^2 + (y - qy)^2 + (z - qz)^2` of the same points, so the
/// distance is bit for bit the same either way (on an exact tie the linear scan returns the
/// first of the nearest returns in scan order, the tree any of them).
pub struct ScanDistanceField {
    origin: Point3<f64>,
    /// The returns, in scan order.
    points: Vec<[f64; 3]>,
    /// The KD-tree, built at the first query past [`LINEAR_QUERIES`].
    tree: std::sync::OnceLock<KdTree>,
    /// Queries answered so far (saturating).
    queries: std::sync::atomic::AtomicU32,
    range_m: f64,
    spacing_per_m: f64,
}

impl std::fmt::Debug for ScanDistanceField {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ScanDistanceField")
            .field("origin", &self.origin)
            .field("returns", &self.points.len())
            .field("range_m", &self.range_m)
            .finish()
    }
}

impl ScanDistanceField {
    /// Builds the field from a scan taken at `origin` with returns `hits` (world frame) by a
    /// sensor of resolution `sensor` and maximum range `range_m`. Non-finite returns and returns
    /// beyond `range_m` are dropped.
    pub fn new(
        origin: &Point3<f64>,
        hits: &[Point3<f64>],
        sensor: &SensorResolution,
        range_m: f64,
    ) -> Result<Self, GovernorError> {
        finite_point("origin", origin)?;
        positive("range_m", range_m)?;
        sensor.validate()?;
        let points: Vec<[f64; 3]> = hits
            .iter()
            .filter(|p| p.iter().all(|v| v.is_finite()) && (*p - origin).norm() <= range_m)
            .map(|p| [p.x, p.y, p.z])
            .collect();
        Ok(Self {
            origin: *origin,
            points,
            tree: std::sync::OnceLock::new(),
            queries: std::sync::atomic::AtomicU32::new(0),
            range_m,
            spacing_per_m: sensor.spacing_error_per_m(),
        })
    }

    /// Number of returns in the field.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the scan had no usable return.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The sensor origin.
    pub fn origin(&self) -> Point3<f64> {
        self.origin
    }

    /// The nearest return to `g` and its squared distance (exact; `None` for an empty scan).
    pub fn nearest(&self, g: &Point3<f64>) -> Option<(Point3<f64>, f64)> {
        use std::sync::atomic::Ordering::Relaxed;
        let q = [g.x, g.y, g.z];
        let p = if let Some(tree) = self.tree.get() {
            let best = tree.nearest(&q)?;
            (tree.points.get(best.0)?, best.1)
        } else if self.queries.load(Relaxed) < LINEAR_QUERIES {
            self.queries.fetch_add(1, Relaxed);
            let best = nearest_linear(&self.points, &q)?;
            (self.points.get(best.0)?, best.1)
        } else {
            let tree = self.tree.get_or_init(|| KdTree::new(self.points.clone()));
            let best = tree.nearest(&q)?;
            (tree.points.get(best.0)?, best.1)
        };
        Some((Point3::new(p.0[0], p.0[1], p.0[2]), p.1))
    }

    /// The conservative truncated distance `dbar(g, O)` of the module docs.
    pub fn distance(&self, g: &Point3<f64>, beta_m: f64) -> Result<ObstacleDistance, GovernorError> {
        finite_point("g", g)?;
        positive("beta_m", beta_m)?;
        let s = (g - self.origin).norm();
        let cap = beta_m.min((self.range_m - s).max(0.0));
        Ok(match self.nearest(g) {
            None => ObstacleDistance { distance_m: cap, ..ObstacleDistance::none(beta_m) },
            Some((p, d2)) => {
                let d = d2.sqrt();
                let err = self.spacing_per_m * (s + d);
                ObstacleDistance {
                    distance_m: (d - err).max(0.0).min(cap),
                    nearest_sample_m: d,
                    error_bound_m: err,
                    nearest_point: Some(p),
                }
            }
        })
    }
}
