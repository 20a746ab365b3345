//! Casting a spinning LiDAR's whole regular grid of rays from one origin at once (the point
//! clouds `P(t)` of the paper's section 5), obstacle by obstacle instead of ray by ray.
//!
//! Every analytic obstacle is covered by a few balls (pieces) at world construction. For a
//! scan, the obstacles within range are taken nearest first; each piece's ball, seen from the
//! sensor, is a cone of directions, whose elevation and azimuth extents pick a rectangle of
//! the ray grid (beams by azimuths). Only the rays of that rectangle that point into the cone
//! and whose closest hit so far is farther than the ball are cast against the obstacle, with
//! its exact test. A ray's answer is the least entry distance over the obstacles (and the
//! ground), whatever the order: the culling is conservative (padded), so the ranges are the
//! same, bit for bit, as a cast of each ray against every obstacle.

use nalgebra::{Matrix3, Vector3};

use super::primitive::Solid;

/// A ball covering part of an obstacle (radius padded).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Piece {
    c: Vector3<f64>,
    r: f64,
}

/// An obstacle's covering: a ball around all of it and its pieces.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Cover {
    c: Vector3<f64>,
    r: f64,
    first: u32,
    count: u32,
}

/// Largest number of pieces per obstacle.
const MAX_PIECES: usize = 6;
/// Padding of the balls' radii, metres, and of the cone tests (far above the rounding).
const PAD_M: f64 = 1e-6;
/// Padding of the angular extents, radians.
const PAD_RAD: f64 = 1e-7;

/// The balls covering each solid: the solid lies in a cylinder (segment and radius), cut
/// along its segment into pieces about as long as they are wide; a piece of half length `s`
/// lies in the ball of radius `sqrt(r^2 + s^2)` around its centre.
pub(crate) fn covers(solids: &[Solid]) -> (Vec<Cover>, Vec<Piece>) {
    let mut covers = Vec::with_capacity(solids.len());
    let mut pieces = Vec::new();
    for s in solids {
        let (a, b, r) = s.bounding_cylinder();
        let len = (b - a).norm();
        let k = if r > 0.0 { ((len / (2.0 * r)).ceil() as usize).clamp(1, MAX_PIECES) } else { MAX_PIECES };
        let half = len / (2.0 * k as f64);
        let pr = (r * r + half * half).sqrt() * (1.0 + 1e-12) + PAD_M;
        let first = pieces.len() as u32;
        for i in 0..k {
            let f = (2 * i + 1) as f64 / (2 * k) as f64;
            pieces.push(Piece { c: a + (b - a) * f, r: pr });
        }
        covers.push(Cover {
            c: (a + b) * 0.5,
            r: (0.5 * len + r) * (1.0 + 1e-12) + PAD_M,
            first,
            count: k as u32,
        });
    }
    (covers, pieces)
}

/// A LiDAR's ray grid in its own frame: beam `i` at `elevations_rad[i]` (ascending), azimuth
/// `j` at `azimuth_start_rad + azimuth_step_rad * j`; ray `i * azimuths + j`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RayGrid<'a> {
    pub(crate) elevations_rad: &'a [f64],
    pub(crate) azimuth_start_rad: f64,
    pub(crate) azimuth_step_rad: f64,
    pub(crate) azimuths: usize,
}

/// Buffers of [`cast_grid`], reused from scan to scan.
#[derive(Clone, Debug, Default)]
pub(crate) struct GridScratch {
    order: Vec<u64>,
    stamp: Vec<u32>,
}

impl GridScratch {
    pub(crate) fn reserve(&mut self, obstacles: usize, rays: usize) {
        self.order.reserve(obstacles);
        self.stamp.reserve(rays);
    }
}

/// Casts the rays `dirs` (world frame, unit; `rot` turns the grid's frame into the world)
/// from `o` against `solids`: on entry `best[k]` is ray `k`'s limit, on return its closest
/// hit, with `found[k]` set if a solid was hit before the limit.
#[allow(clippy::too_many_arguments)]
pub(crate) fn cast_grid(
    solids: &[Solid],
    covers: &[Cover],
    pieces: &[Piece],
    o: &Vector3<f64>,
    rot: &Matrix3<f64>,
    grid: &RayGrid<'_>,
    dirs: &[Vector3<f64>],
    best: &mut [f64],
    found: &mut [bool],
    scratch: &mut GridScratch,
) {
    let rays = dirs.len();
    let widest = best.iter().fold(0.0f64, |m, &b| m.max(b));
    // The obstacles in reach, nearest first.
    scratch.order.clear();
    for (i, cv) in covers.iter().enumerate() {
        let lb = (cv.c - o).norm() - cv.r;
        if lb < widest {
            let key = (lb.max(0.0) as f32).to_bits() as u64;
            scratch.order.push((key << 32) | i as u64);
        }
    }
    scratch.order.sort_unstable();
    scratch.stamp.clear();
    scratch.stamp.resize(rays, u32::MAX);
    let els = grid.elevations_rad;
    let (el_lo, el_hi) = (els[0], els[els.len() - 1]);
    let n_az = grid.azimuths;
    let tau = std::f64::consts::TAU;
    for &entry in &scratch.order {
        let id = (entry & 0xffff_ffff) as u32;
        let cv = &covers[id as usize];
        let solid = &solids[id as usize];
        for piece in &pieces[cv.first as usize..(cv.first + cv.count) as usize] {
            let w = piece.c - o;
            let dist = w.norm();
            let lb = dist - piece.r;
            if lb >= widest {
                continue;
            }
            // The rays pointing into the ball: d . w >= sqrt(dist^2 - r^2) (padded).
            let (cos_limit, beams, columns) = if lb <= PAD_M {
                (f64::NEG_INFINITY, 0..els.len(), [(0, n_az), (0, 0), (0, 0)])
            } else {
                let q = rot.tr_mul(&w);
                let elevation = (q.z / dist).clamp(-1.0, 1.0).asin();
                let alpha = (piece.r / dist).min(1.0).asin() + PAD_RAD;
                let (lo, hi) = (elevation - alpha, elevation + alpha);
                if hi < el_lo || lo > el_hi {
                    continue;
                }
                let first = els.partition_point(|&e| e < lo);
                let end = els.partition_point(|&e| e <= hi);
                if first >= end {
                    continue;
                }
                let pole = std::f64::consts::FRAC_PI_2 - elevation.abs();
                let columns = if alpha >= pole - PAD_RAD || grid.azimuths == 1 || grid.azimuth_step_rad <= 0.0
                {
                    [(0, n_az), (0, 0), (0, 0)]
                } else {
                    let spread = (alpha.sin() / elevation.cos()).min(1.0).asin() + PAD_RAD;
                    let azimuth = q.y.atan2(q.x);
                    let mut out = [(0usize, 0usize); 3];
                    for (k, shift) in [-tau, 0.0, tau].into_iter().enumerate() {
                        let a = (azimuth - spread + shift - grid.azimuth_start_rad) / grid.azimuth_step_rad;
                        let b = (azimuth + spread + shift - grid.azimuth_start_rad) / grid.azimuth_step_rad;
                        // The columns in [a, b] (the padded spread covers the rounding).
                        let j0 = a.ceil().max(0.0);
                        let j1 = (b.floor() + 1.0).min(n_az as f64);
                        if j0 < j1 {
                            out[k] = (j0 as usize, j1 as usize);
                        }
                    }
                    out
                };
                let cos_limit = (dist * dist - piece.r * piece.r).max(0.0).sqrt() - PAD_M;
                (cos_limit, first..end, columns)
            };
            let cut = lb - PAD_M;
            for i in beams {
                let row = i * n_az;
                for &(j0, j1) in &columns {
                    for k in row + j0..row + j1 {
                        if scratch.stamp[k] == id || best[k] <= cut {
                            continue;
                        }
                        let d = &dirs[k];
                        if d.dot(&w) < cos_limit {
                            continue;
                        }
                        scratch.stamp[k] = id;
                        if let Some(t) = solid.cast_ray_inlined(o, d, best[k]) {
                            best[k] = t;
                            found[k] = true;
                        }
                    }
                }
            }
        }
    }
}
