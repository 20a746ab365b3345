//! Voxel indexing and 3D DDA ray traversal (Amanatides & Woo, "A fast voxel traversal algorithm
//! for ray tracing", 1987) on the map's regular grid: voxel `[i, j, k]` is the box
//! `[i s, (i+1) s) x [j s, (j+1) s) x [k s, (k+1) s)` for a voxel size `s`.
//!
//! [`segment_voxels`] visits the voxels a segment crosses; [`segment_supercover_clear`] is the
//! conservative variant used for line-of-sight checks: where the segment passes exactly through
//! a voxel edge or corner it also checks the voxels that touch it there.

use nalgebra::{Point3, Vector3};

/// Integer voxel coordinates `[i, j, k]`.
pub type VoxelIndex = [i32; 3];

/// Largest |voxel coordinate| the map accepts (points beyond are ignored as non-finite).
pub(crate) const MAX_VOXEL_COORD: f64 = (1u64 << 24) as f64;

/// The voxel containing `p` for `inv_voxel = 1 / voxel_size` (`None` if too far out).
#[inline]
pub(crate) fn voxel_of(p: &Point3<f64>, inv_voxel: f64) -> Option<VoxelIndex> {
    let x = (p.x * inv_voxel).floor();
    let y = (p.y * inv_voxel).floor();
    let z = (p.z * inv_voxel).floor();
    if x.abs() < MAX_VOXEL_COORD && y.abs() < MAX_VOXEL_COORD && z.abs() < MAX_VOXEL_COORD {
        Some([x as i32, y as i32, z as i32])
    } else {
        None
    }
}

/// The centre of voxel `v` for a voxel size `s`.
#[inline]
pub fn voxel_center(v: VoxelIndex, voxel_size_m: f64) -> Point3<f64> {
    Point3::new(
        (v[0] as f64 + 0.5) * voxel_size_m,
        (v[1] as f64 + 0.5) * voxel_size_m,
        (v[2] as f64 + 0.5) * voxel_size_m,
    )
}

/// Fixed-point scale of the DDA's ray parameter: `t = 1` is `T_ONE`.
pub(crate) const T_ONE: u64 = 1 << 50;
/// "Never": larger than any reachable parameter.
const T_NEVER: u64 = 1 << 62;

/// Amanatides-Woo DDA state for a segment `a -> b`. The ray parameters of the next boundary
/// crossing per axis are kept in 50-bit fixed point, so that the stepping loop is a chain of
/// integer compares, selects and adds (no floating-point latency, no branch on the axis).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Dda {
    pub idx: [i32; 3],
    pub step: [i32; 3],
    pub t: [u64; 3],
    pub dt: [u64; 3],
    pub steps_left: u64,
}

#[inline]
fn to_fixed(x: f64) -> u64 {
    if x >= 4.0 { T_NEVER } else { (x.max(0.0) * T_ONE as f64) as u64 }
}

impl Dda {
    /// `a`, `b` in world metres. Returns `None` if either is too far out.
    #[inline]
    pub fn new(a: &Point3<f64>, b: &Point3<f64>, inv_voxel: f64) -> Option<Self> {
        let start = voxel_of(a, inv_voxel)?;
        let end = voxel_of(b, inv_voxel)?;
        let a_v: Vector3<f64> = a.coords * inv_voxel;
        let d: Vector3<f64> = (b - a) * inv_voxel;
        let mut step = [0i32; 3];
        let mut t = [T_NEVER; 3];
        let mut dt = [0u64; 3];
        let mut steps = 0u64;
        for k in 0..3 {
            steps += (end[k] - start[k]).unsigned_abs() as u64;
            if d[k] > 0.0 {
                step[k] = 1;
                dt[k] = to_fixed(1.0 / d[k]);
                t[k] = to_fixed(((start[k] as f64 + 1.0) - a_v[k]) / d[k]);
            } else if d[k] < 0.0 {
                step[k] = -1;
                dt[k] = to_fixed(-1.0 / d[k]);
                t[k] = to_fixed((start[k] as f64 - a_v[k]) / d[k]);
            }
        }
        // Rounding can make the walk one step longer or shorter than the integer distance; the
        // bound only guards against runaway loops.
        Some(Self { idx: start, step, t, dt, steps_left: steps + 3 })
    }
}

/// One DDA step decision: which axis crosses next (ties: x before y before z... as
/// `x < y ? (x < z ? x : z) : (y < z ? y : z)`), as masks, and the crossing parameter.
#[inline(always)]
pub(crate) fn dda_select(t: &[u64; 3]) -> (bool, bool, bool, u64) {
    let xy = t[0] < t[1];
    let sx = xy & (t[0] < t[2]);
    let sy = !xy & (t[1] < t[2]);
    let sz = !(sx | sy);
    let m = if xy { t[0] } else { t[1] };
    (sx, sy, sz, m.min(t[2]))
}

/// Advances `dda` by the selected axis (masks from [`dda_select`]).
#[inline(always)]
pub(crate) fn dda_advance(dda: &mut Dda, sx: bool, sy: bool, sz: bool) {
    dda.t[0] += dda.dt[0] & (sx as u64).wrapping_neg();
    dda.t[1] += dda.dt[1] & (sy as u64).wrapping_neg();
    dda.t[2] += dda.dt[2] & (sz as u64).wrapping_neg();
    dda.idx[0] += dda.step[0] & (sx as i32).wrapping_neg();
    dda.idx[1] += dda.step[1] & (sy as i32).wrapping_neg();
    dda.idx[2] += dda.step[2] & (sz as i32).wrapping_neg();
}

/// The voxels the segment `a -> b` crosses, in order from `a`'s voxel to `b`'s (Amanatides-Woo;
/// the same walk the map uses to clear free space). Empty if a coordinate is non-finite or too
/// far out.
pub fn segment_voxels(a: &Point3<f64>, b: &Point3<f64>, voxel_size_m: f64) -> Vec<VoxelIndex> {
    let mut out = Vec::new();
    if voxel_size_m.is_nan() || voxel_size_m <= 0.0 || !a.iter().chain(b.iter()).all(|v| v.is_finite()) {
        return out;
    }
    let Some(mut dda) = Dda::new(a, b, 1.0 / voxel_size_m) else {
        return out;
    };
    loop {
        out.push(dda.idx);
        let (sx, sy, sz, t) = dda_select(&dda.t);
        if t > T_ONE || dda.steps_left == 0 {
            break;
        }
        dda.steps_left -= 1;
        dda_advance(&mut dda, sx, sy, sz);
    }
    out
}

/// Whether every voxel the segment `a -> b` touches satisfies `clear` (conservative
/// supercover: at a crossing through an edge or corner, within a relative tolerance, the
/// voxels sharing that edge or corner are checked too). Stops at the first blocked voxel.
pub(crate) fn segment_supercover_clear(
    a: &Point3<f64>,
    b: &Point3<f64>,
    inv_voxel: f64,
    mut clear: impl FnMut(VoxelIndex) -> bool,
) -> bool {
    let Some(mut dda) = Dda::new(a, b, inv_voxel) else {
        return false;
    };
    // Ties within about 1e-9 of the ray parameter count as simultaneous crossings.
    const TIE: u64 = T_ONE >> 30;
    loop {
        if !clear(dda.idx) {
            return false;
        }
        let (_, _, _, t) = dda_select(&dda.t);
        if t > T_ONE || dda.steps_left == 0 {
            return true;
        }
        let mut axes = [false; 3];
        let mut n = 0;
        for k in 0..3 {
            if dda.t[k] <= t.saturating_add(TIE) {
                axes[k] = true;
                n += 1;
            }
        }
        if n > 1 {
            // Intermediate voxels: step any proper, non-empty subset of the tied axes.
            for mask in 1u8..7 {
                let mut sub = 0;
                let mut v = dda.idx;
                let mut valid = true;
                for k in 0..3 {
                    if mask & (1 << k) != 0 {
                        if !axes[k] {
                            valid = false;
                            break;
                        }
                        v[k] += dda.step[k];
                        sub += 1;
                    }
                }
                if valid && sub < n && !clear(v) {
                    return false;
                }
            }
        }
        dda.steps_left = dda.steps_left.saturating_sub(n as u64);
        for k in 0..3 {
            if axes[k] {
                dda.idx[k] += dda.step[k];
                dda.t[k] += dda.dt[k];
            }
        }
    }
}

/// Distance from `p` to the closed box `[lo, hi]`.
#[inline]
pub(crate) fn point_box_distance(p: &Point3<f64>, lo: &Point3<f64>, hi: &Point3<f64>) -> f64 {
    let mut s = 0.0;
    for k in 0..3 {
        let d = if p[k] < lo[k] {
            lo[k] - p[k]
        } else if p[k] > hi[k] {
            p[k] - hi[k]
        } else {
            0.0
        };
        s += d * d;
    }
    s.sqrt()
}

/// An axis-aligned box in world metres.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Aabb {
    /// Minimum corner, metres.
    pub min_m: Point3<f64>,
    /// Maximum corner, metres.
    pub max_m: Point3<f64>,
}

impl Aabb {
    /// A box from its corners.
    pub fn new(min_m: Point3<f64>, max_m: Point3<f64>) -> Self {
        Self { min_m, max_m }
    }

    /// Whether `p` lies in the closed box.
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        (0..3).all(|k| p[k] >= self.min_m[k] && p[k] <= self.max_m[k])
    }

    /// The part of segment `a -> b` inside the box as parameters `(t0, t1)` in `[0, 1]`
    /// (Liang-Barsky slab clipping), or `None` if it misses the box.
    pub fn clip_segment(&self, a: &Point3<f64>, b: &Point3<f64>) -> Option<(f64, f64)> {
        let d = b - a;
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for k in 0..3 {
            if d[k] == 0.0 {
                if a[k] < self.min_m[k] || a[k] > self.max_m[k] {
                    return None;
                }
            } else {
                let inv = 1.0 / d[k];
                let (mut ta, mut tb) = ((self.min_m[k] - a[k]) * inv, (self.max_m[k] - a[k]) * inv);
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                }
                t0 = t0.max(ta);
                t1 = t1.min(tb);
                if t0 > t1 {
                    return None;
                }
            }
        }
        Some((t0, t1))
    }
}

impl std::fmt::Display for Aabb {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "[({}, {}, {}), ({}, {}, {})]",
            self.min_m.x, self.min_m.y, self.min_m.z, self.max_m.x, self.max_m.y, self.max_m.z
        )
    }
}
