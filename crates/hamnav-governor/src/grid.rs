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
    let x = (p.x * inv_voxel, p.y * inv_voxel, p.z * inv_voxel);
    // (NaN fails the first comparison.)
    if x.0.abs() < 2.0 * MAX_VOXEL_COORD
        && x.1.abs() < 2.0 * MAX_VOXEL_COORD
        && x.2.abs() < 2.0 * MAX_VOXEL_COORD
    {
        let v = [floor_small(x.0), floor_small(x.1), floor_small(x.2)];
        if v.iter().all(|&c| (c as f64).abs() < MAX_VOXEL_COORD) {
            return Some(v);
        }
    }
    None
}

/// `x.floor() as i32` for `|x| < 2^31`, without the library call that `f64::floor` is on the
/// x86-64 baseline (no SSE4.1 `roundsd`): a third of the per-ray setup.
#[inline(always)]
fn floor_small(x: f64) -> i32 {
    let i = x as i32;
    if (i as f64) > x { i - 1 } else { i }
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
    if x >= 4.0 { T_NEVER } else { (x.max(0.0) * T_ONE as f64) as i64 as u64 }
}

impl Dda {
    /// `a`, `b` in world metres. Returns `None` if either is too far out.
    #[inline]
    pub fn new(a: &Point3<f64>, b: &Point3<f64>, inv_voxel: f64) -> Option<Self> {
        let start = voxel_of(a, inv_voxel)?;
        let end = voxel_of(b, inv_voxel)?;
        let a_v: Vector3<f64> = a.coords * inv_voxel;
        let start_f = start.map(|c| c as f64);
        let d: Vector3<f64> = (b - a) * inv_voxel;
        let mut step = [0i32; 3];
        let mut t = [T_NEVER; 3];
        let mut dt = [0u64; 3];
        let mut steps = 0u64;
        for k in 0..3 {
            steps += (end[k] - start[k]).unsigned_abs() as u64;
            // One division per axis: the per-ray setup is a fifth of a scan's insertion.
            if d[k] > 0.0 {
                let inv = 1.0 / d[k];
                step[k] = 1;
                dt[k] = to_fixed(inv);
                t[k] = to_fixed(((start_f[k] + 1.0) - a_v[k]) * inv);
            } else if d[k] < 0.0 {
                let inv = -1.0 / d[k];
                step[k] = -1;
                dt[k] = to_fixed(inv);
                t[k] = to_fixed((a_v[k] - start_f[k]) * inv);
            }
        }
        // Rounding can make the walk one step longer or shorter than the integer distance; the
        // bound only guards against runaway loops.
        Some(Self { idx: start, step, t, dt, steps_left: steps + 3 })
    }

    /// The number of steps the walk takes before it stops, and a voxel `far` such that every
    /// voxel of the walk lies in the box spanned by the start voxel `idx` and `far` (the walk
    /// is monotone along each axis). Steps: every boundary crossing with ray parameter
    /// `t <= 1` (`T_ONE`), at most `steps_left`: exactly the number of [`dda_advance`]s of the
    /// loop "visit, stop if `min t > T_ONE` or `steps_left == 0`, advance" (the crossings are
    /// taken in increasing `t`, so that loop stops right after the last crossing with
    /// `t <= T_ONE`), so that a walk can count down instead of comparing.
    #[inline]
    pub fn extent(&self) -> (u64, VoxelIndex) {
        let mut n = 0u64;
        let mut far = self.idx;
        for k in 0..3 {
            if self.t[k] <= T_ONE {
                let c = crossings(T_ONE - self.t[k], self.dt[k]).min(self.steps_left);
                n += c;
                far[k] += self.step[k] * c as i32;
            }
        }
        (n.min(self.steps_left), far)
    }

    /// The number of steps of the walk (see [`Self::extent`]).
    #[inline]
    pub fn advances(&self) -> u64 {
        self.extent().0
    }
}

/// `floor(span / dt) + 1`, the number of `n >= 0` with `n dt <= span` (`u64::MAX` for
/// `dt = 0`), for `span < 2^51` and `dt <= T_NEVER = 2^62`: a floating-point quotient
/// corrected by exact integer products (a 64-bit integer division costs some 40 cycles). The
/// products stay below `span + 2 dt < 2^64`.
#[inline]
fn crossings(span: u64, dt: u64) -> u64 {
    if dt == 0 {
        return u64::MAX;
    }
    let mut q = (span as i64 as f64 / dt as i64 as f64) as i64 as u64;
    while q > 0 && q * dt > span {
        q -= 1;
    }
    while (q + 1) * dt <= span {
        q += 1;
    }
    q + 1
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
    let n = dda.advances();
    out.reserve(n as usize + 1);
    out.push(dda.idx);
    for _ in 0..n {
        let (sx, sy, sz, _) = dda_select(&dda.t);
        dda_advance(&mut dda, sx, sy, sz);
        out.push(dda.idx);
    }
    out
}

/// [`segment_voxels`] by the literal Amanatides-Woo loop (compare the next crossing with the
/// segment's end at every step), the reference that [`Dda::advances`] is tested against.
#[cfg(test)]
pub(crate) fn segment_voxels_reference(
    a: &Point3<f64>,
    b: &Point3<f64>,
    voxel_size_m: f64,
) -> Vec<VoxelIndex> {
    let mut out = Vec::new();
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A SplitMix64 stream of floats in [0, 1).
    fn uniform(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn crossings_is_the_exact_quotient() {
        let mut u = uniform(1);
        for i in 0..20_000 {
            let span = (u() * (1u64 << 51) as f64) as u64 >> (i % 40);
            let dt = match i % 4 {
                0 => 1 + (u() * 1000.0) as u64,
                1 => (u() * (1u64 << 52) as f64) as u64 + 1,
                2 => T_NEVER,
                _ => span.max(1) / (1 + (u() * 8.0) as u64).max(1),
            };
            assert_eq!(crossings(span, dt), span / dt + 1, "span {span}, dt {dt}");
        }
        assert_eq!(crossings(5, 0), u64::MAX);
        assert_eq!(crossings(0, 7), 1);
    }

    #[test]
    fn the_counted_walk_equals_the_compare_loop() {
        // Random segments, segments along the axes and diagonals (exact ties), segments from
        // voxel corners and of zero length: the walk that counts its steps down visits exactly
        // the voxels of the loop that compares each crossing with the segment's end.
        let mut u = uniform(7);
        let mut segments = Vec::new();
        for _ in 0..3000 {
            let p =
                |u: &mut dyn FnMut() -> f64| Point3::new(8.0 * u() - 4.0, 8.0 * u() - 4.0, 8.0 * u() - 4.0);
            let a = p(&mut u);
            let b = p(&mut u);
            segments.push((a, b));
            // Snapped to the voxel grid: corners, faces and axis-aligned or diagonal directions.
            let snap = |q: Point3<f64>| q.map(|c| (c * 5.0).round() / 5.0);
            segments.push((snap(a), snap(b)));
            segments.push((snap(a), Point3::new(snap(b).x, snap(a).y, snap(a).z)));
            let k = (u() * 20.0).round() * 0.2;
            segments.push((snap(a), snap(a) + nalgebra::Vector3::new(k, k, k)));
            segments.push((a, a));
        }
        for (a, b) in &segments {
            for s in [0.2, 0.1, 0.37] {
                assert_eq!(segment_voxels(a, b, s), segment_voxels_reference(a, b, s), "{a} -> {b} at {s}");
                let dda = Dda::new(a, b, 1.0 / s).unwrap();
                let (steps, far) = dda.extent();
                let walk = segment_voxels(a, b, s);
                assert_eq!(steps as usize + 1, walk.len());
                // Every voxel lies in the box of the start voxel and `far`.
                for v in &walk {
                    for k in 0..3 {
                        let (lo, hi) = (dda.idx[k].min(far[k]), dda.idx[k].max(far[k]));
                        assert!(v[k] >= lo && v[k] <= hi, "{v:?} outside [{:?}, {far:?}]", dda.idx);
                    }
                }
            }
        }
    }
}
