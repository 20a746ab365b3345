//! Analytic obstacle primitives: spheres, boxes, cylinders, capsules and cones with poses.
//!
//! Each primitive answers two questions exactly, in closed form: where a ray first enters it
//! (the LiDAR model of the paper's section 5) and its signed distance, whose positive part is
//! the Euclidean distance `d(p, O) = inf_{a in O} ||p - a||` of the paper's eq. (dyO).
//! Procedural worlds are made of these rather than of triangles so that a 5760-ray scan costs
//! well under a millisecond.

use std::f64::consts::PI;

use hamnav_lie::Pose;
use nalgebra::{Matrix3, Point3, Rotation3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// One analytic obstacle with its pose in the world.
///
/// Every shape is centred on `position_m` and its own axis is the local z axis, turned by
/// `rpy_rad` (roll, pitch, yaw about x, y, z: `R = Rz(yaw) Ry(pitch) Rx(roll)`, as in URDF).
/// Sizes follow URDF: a box has its full `size_m`, a cylinder its `radius_m` and `length_m`.
///
/// In TOML (one `[[primitive]]` table each):
/// ```toml
/// [[primitive]]
/// shape = "box"
/// size_m = [1.0, 2.0, 3.0]
/// position_m = [5.0, 0.0, 1.5]
/// rpy_rad = [0.0, 0.0, 0.3]
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "snake_case", deny_unknown_fields)]
pub enum Primitive {
    /// A ball.
    Sphere {
        /// Centre, metres.
        position_m: Point3<f64>,
        /// Radius, metres.
        radius_m: f64,
    },
    /// A box (cuboid).
    Box {
        /// Centre, metres.
        position_m: Point3<f64>,
        /// Roll, pitch, yaw, radians.
        #[serde(default)]
        rpy_rad: Vector3<f64>,
        /// Full edge lengths along the local x, y, z axes, metres.
        size_m: Vector3<f64>,
    },
    /// A solid cylinder along the local z axis, centred on `position_m`.
    Cylinder {
        /// Centre, metres.
        position_m: Point3<f64>,
        /// Roll, pitch, yaw, radians.
        #[serde(default)]
        rpy_rad: Vector3<f64>,
        /// Radius, metres.
        radius_m: f64,
        /// Length along the axis, metres.
        length_m: f64,
    },
    /// A capsule: the points within `radius_m` of a segment of `length_m` along the local z axis.
    Capsule {
        /// Centre, metres.
        position_m: Point3<f64>,
        /// Roll, pitch, yaw, radians.
        #[serde(default)]
        rpy_rad: Vector3<f64>,
        /// Radius, metres.
        radius_m: f64,
        /// Length of the inner segment (the total length is `length_m + 2 radius_m`), metres.
        length_m: f64,
    },
    /// A solid right circular cone along the local z axis: base disk of `radius_m` at local
    /// `z = -length_m / 2`, apex at `z = +length_m / 2`.
    Cone {
        /// Centre (half-way between base and apex), metres.
        position_m: Point3<f64>,
        /// Roll, pitch, yaw, radians.
        #[serde(default)]
        rpy_rad: Vector3<f64>,
        /// Base radius, metres.
        radius_m: f64,
        /// Height from base to apex, metres.
        length_m: f64,
    },
}

/// A triangle mesh: vertices and counter-clockwise (outward) triangles.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriangleMesh {
    /// Vertex positions, metres.
    pub vertices: Vec<Point3<f64>>,
    /// Vertex indices of each triangle, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl TriangleMesh {
    /// Appends another mesh.
    pub fn append(&mut self, other: &TriangleMesh) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.triangles.extend(other.triangles.iter().map(|t| [t[0] + base, t[1] + base, t[2] + base]));
    }

    /// Writes the mesh as a binary STL file.
    pub fn write_stl(&self, path: &std::path::Path) -> std::io::Result<()> {
        let mut bytes = Vec::with_capacity(84 + 50 * self.triangles.len());
        let mut header = [b' '; 80];
        header[..16].copy_from_slice(b"hamnav-sim world");
        bytes.extend_from_slice(&header);
        bytes.extend_from_slice(&(self.triangles.len() as u32).to_le_bytes());
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.vertices[i as usize]);
            let n = (b - a).cross(&(c - a)).try_normalize(0.0).unwrap_or_else(Vector3::z);
            for v in [n.x, n.y, n.z, a.x, a.y, a.z, b.x, b.y, b.z, c.x, c.y, c.z] {
                bytes.extend_from_slice(&(v as f32).to_le_bytes());
            }
            bytes.extend_from_slice(&[0, 0]);
        }
        std::fs::write(path, bytes)
    }
}

/// The rotation `R = Rz(yaw) Ry(pitch) Rx(roll)` of a roll-pitch-yaw triple.
pub fn rotation_from_rpy(rpy_rad: &Vector3<f64>) -> Matrix3<f64> {
    *Rotation3::from_euler_angles(rpy_rad.x, rpy_rad.y, rpy_rad.z).matrix()
}

impl Primitive {
    /// The centre of the primitive, metres.
    pub fn position_m(&self) -> Point3<f64> {
        match self {
            Primitive::Sphere { position_m, .. }
            | Primitive::Box { position_m, .. }
            | Primitive::Cylinder { position_m, .. }
            | Primitive::Capsule { position_m, .. }
            | Primitive::Cone { position_m, .. } => *position_m,
        }
    }

    /// The roll-pitch-yaw of the primitive (zero for a sphere), radians.
    pub fn rpy_rad(&self) -> Vector3<f64> {
        match self {
            Primitive::Sphere { .. } => Vector3::zeros(),
            Primitive::Box { rpy_rad, .. }
            | Primitive::Cylinder { rpy_rad, .. }
            | Primitive::Capsule { rpy_rad, .. }
            | Primitive::Cone { rpy_rad, .. } => *rpy_rad,
        }
    }

    /// The pose of the shape's own frame in the world (`world_from_shape`).
    pub fn world_from_shape(&self) -> Pose {
        Pose::new(rotation_from_rpy(&self.rpy_rad()), self.position_m().coords)
    }

    /// The name of the shape (`"sphere"`, `"box"`, ...), as written in TOML.
    pub fn shape_name(&self) -> &'static str {
        match self {
            Primitive::Sphere { .. } => "sphere",
            Primitive::Box { .. } => "box",
            Primitive::Cylinder { .. } => "cylinder",
            Primitive::Capsule { .. } => "capsule",
            Primitive::Cone { .. } => "cone",
        }
    }

    /// Checks that every size is finite and positive and every pose finite.
    /// Returns the offending field name, its value and the reason.
    pub(crate) fn check(&self) -> Result<(), (&'static str, String, &'static str)> {
        let p = self.position_m();
        if !p.coords.iter().all(|v| v.is_finite()) {
            return Err(("position_m", format!("{:?}", p.coords.as_slice()), "must be finite"));
        }
        let rpy = self.rpy_rad();
        if !rpy.iter().all(|v| v.is_finite()) {
            return Err(("rpy_rad", format!("{:?}", rpy.as_slice()), "must be finite"));
        }
        let positive = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err((name, v.to_string(), "must be finite and > 0"))
            }
        };
        match self {
            Primitive::Sphere { radius_m, .. } => positive("radius_m", *radius_m),
            Primitive::Box { size_m, .. } => {
                if size_m.iter().all(|v| v.is_finite() && *v > 0.0) {
                    Ok(())
                } else {
                    Err(("size_m", format!("{:?}", size_m.as_slice()), "every edge must be finite and > 0"))
                }
            }
            Primitive::Cylinder { radius_m, length_m, .. } | Primitive::Cone { radius_m, length_m, .. } => {
                positive("radius_m", *radius_m)?;
                positive("length_m", *length_m)
            }
            Primitive::Capsule { radius_m, length_m, .. } => {
                positive("radius_m", *radius_m)?;
                if length_m.is_finite() && *length_m >= 0.0 {
                    Ok(())
                } else {
                    Err(("length_m", length_m.to_string(), "must be finite and >= 0"))
                }
            }
        }
    }

    /// The signed distance from `point` to the primitive, metres: the Euclidean distance
    /// outside, zero on the surface, minus the depth below the surface inside.
    pub fn signed_distance(&self, point: &Point3<f64>) -> f64 {
        Solid::new(self).signed_distance(point)
    }

    /// Where the ray `origin + t direction` (unit `direction`, `0 <= t < max_range_m`) first
    /// meets the primitive: `Some(t)`, or `Some(0)` if `origin` is inside.
    pub fn cast_ray(&self, origin: &Point3<f64>, direction: &Vector3<f64>, max_range_m: f64) -> Option<f64> {
        Solid::new(self).cast_ray(&origin.coords, direction, max_range_m)
    }

    /// The axis-aligned bounding box `(min, max)` of the primitive.
    pub fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        let (lo, hi) = Solid::new(self).aabb();
        (Point3::from(lo), Point3::from(hi))
    }

    /// A closed, outward-oriented triangle mesh of the primitive, with `segments` (at least 3)
    /// around each circle. Its vertices lie on the surface (the mesh is inscribed).
    pub fn tessellate(&self, segments: usize) -> TriangleMesh {
        let n = segments.max(3);
        let local = match self {
            Primitive::Sphere { radius_m, .. } => {
                lathe(&arc(*radius_m, 0.0, -PI / 2.0, PI / 2.0, (n / 2).max(2) + 1), n)
            }
            Primitive::Box { size_m, .. } => box_mesh(&(size_m * 0.5)),
            Primitive::Cylinder { radius_m, length_m, .. } => {
                let h = length_m * 0.5;
                lathe(
                    &[
                        Vector2::new(0.0, -h),
                        Vector2::new(*radius_m, -h),
                        Vector2::new(*radius_m, h),
                        Vector2::new(0.0, h),
                    ],
                    n,
                )
            }
            Primitive::Capsule { radius_m, length_m, .. } => {
                let h = length_m * 0.5;
                let m = n / 4 + 1;
                let mut profile = arc(*radius_m, -h, -PI / 2.0, 0.0, m);
                // With no inner segment the two equators coincide: keep one.
                let skip = usize::from(h <= 0.0);
                profile.extend(arc(*radius_m, h, 0.0, PI / 2.0, m).into_iter().skip(skip));
                lathe(&profile, n)
            }
            Primitive::Cone { radius_m, length_m, .. } => {
                let h = length_m * 0.5;
                lathe(&[Vector2::new(0.0, -h), Vector2::new(*radius_m, -h), Vector2::new(0.0, h)], n)
            }
        };
        let pose = self.world_from_shape();
        TriangleMesh {
            vertices: local
                .vertices
                .iter()
                .map(|v| Point3::from(pose.rotation * v.coords + pose.translation))
                .collect(),
            triangles: local.triangles,
        }
    }
}

/// Points `(rho, z)` on a circle arc of `radius` centred on `(0, z0)` from `from` to `to`
/// (elevation angles), `count` points.
fn arc(radius: f64, z0: f64, from: f64, to: f64, count: usize) -> Vec<Vector2<f64>> {
    let count = count.max(2);
    (0..count)
        .map(|i| {
            let a = from + (to - from) * i as f64 / (count - 1) as f64;
            let on_axis = (i == 0 && from <= -PI / 2.0) || (i + 1 == count && to >= PI / 2.0);
            let rho = if on_axis { 0.0 } else { radius * a.cos() };
            Vector2::new(rho, z0 + radius * a.sin())
        })
        .collect()
}

/// The surface of revolution about z of a profile `(rho, z)` going from bottom to top; the
/// first and last points are on the axis (`rho = 0`) and there is at least one point between.
/// Closed and outward-oriented.
fn lathe(profile: &[Vector2<f64>], segments: usize) -> TriangleMesh {
    let last = profile.len() - 1;
    let mut mesh = TriangleMesh::default();
    mesh.vertices.push(Point3::new(0.0, 0.0, profile[0].y));
    for p in &profile[1..last] {
        for j in 0..segments {
            let a = 2.0 * PI * j as f64 / segments as f64;
            mesh.vertices.push(Point3::new(p.x * a.cos(), p.x * a.sin(), p.y));
        }
    }
    let top = mesh.vertices.len() as u32;
    mesh.vertices.push(Point3::new(0.0, 0.0, profile[last].y));
    let ring = |i: usize, j: usize| (1 + (i - 1) * segments + j % segments) as u32;
    for j in 0..segments {
        mesh.triangles.push([0, ring(1, j + 1), ring(1, j)]);
    }
    for i in 1..last - 1 {
        for j in 0..segments {
            mesh.triangles.push([ring(i, j), ring(i, j + 1), ring(i + 1, j)]);
            mesh.triangles.push([ring(i, j + 1), ring(i + 1, j + 1), ring(i + 1, j)]);
        }
    }
    for j in 0..segments {
        mesh.triangles.push([ring(last - 1, j), ring(last - 1, j + 1), top]);
    }
    mesh
}

fn box_mesh(h: &Vector3<f64>) -> TriangleMesh {
    let mut mesh = TriangleMesh::default();
    for i in 0..8u32 {
        let s = |bit: u32| if i & bit != 0 { 1.0 } else { -1.0 };
        mesh.vertices.push(Point3::new(s(1) * h.x, s(2) * h.y, s(4) * h.z));
    }
    // Faces as (outward normal) quads, counter-clockwise seen from outside.
    let quads: [[u32; 4]; 6] =
        [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    for q in quads {
        mesh.triangles.push([q[0], q[1], q[2]]);
        mesh.triangles.push([q[0], q[2], q[3]]);
    }
    mesh
}

/// A primitive in the form the queries use: world-frame centre, axis and sizes precomputed.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Solid {
    Sphere {
        c: Vector3<f64>,
        r: f64,
    },
    /// `rot` is `world_from_shape`; `aligned` when it is the identity.
    Box {
        c: Vector3<f64>,
        rot: Matrix3<f64>,
        h: Vector3<f64>,
        aligned: bool,
    },
    /// `u` is the unit axis, `h` the half length.
    Cylinder {
        c: Vector3<f64>,
        u: Vector3<f64>,
        h: f64,
        r: f64,
    },
    /// The segment from `a` to `b`, radius `r`.
    Capsule {
        a: Vector3<f64>,
        b: Vector3<f64>,
        r: f64,
    },
    /// Base centre `b`, unit axis `u` towards the apex, height `h`, base radius `r`.
    Cone {
        b: Vector3<f64>,
        u: Vector3<f64>,
        h: f64,
        r: f64,
    },
}

/// Interval of ray parameters `[t0, t1]`.
type Interval = (f64, f64);

const EPS: f64 = 1e-12;

/// The parameters where `s0 + t ds` lies in `[lo, hi]`, or `None`.
#[inline]
fn slab(s0: f64, ds: f64, lo: f64, hi: f64) -> Option<Interval> {
    if ds.abs() < EPS {
        if s0 < lo || s0 > hi { None } else { Some((f64::NEG_INFINITY, f64::INFINITY)) }
    } else {
        let inv = 1.0 / ds;
        let (a, b) = ((lo - s0) * inv, (hi - s0) * inv);
        Some(if a < b { (a, b) } else { (b, a) })
    }
}

/// The parameters where `|w + t d|^2 <= r^2` for perpendicular components `w`, `d`.
#[inline]
fn disk(w: &Vector3<f64>, d: &Vector3<f64>, r: f64) -> Option<Interval> {
    let a = d.norm_squared();
    let c = w.norm_squared() - r * r;
    if a < EPS {
        return if c > 0.0 { None } else { Some((f64::NEG_INFINITY, f64::INFINITY)) };
    }
    let b = w.dot(d);
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    let s = disc.sqrt();
    Some(((-b - s) / a, (-b + s) / a))
}

/// The first parameter in `[0, max_t)` of an interval, if any.
#[inline]
fn entry(iv: Interval, max_t: f64) -> Option<f64> {
    let (t0, t1) = iv;
    if t0 > t1 || t1 < 0.0 {
        return None;
    }
    let t = t0.max(0.0);
    (t < max_t).then_some(t)
}

#[inline]
fn meet(a: Interval, b: Interval) -> Interval {
    (a.0.max(b.0), a.1.min(b.1))
}

#[inline]
fn sphere_ray(c: &Vector3<f64>, r: f64, o: &Vector3<f64>, d: &Vector3<f64>, max_t: f64) -> Option<f64> {
    let oc = o - c;
    let cc = oc.norm_squared() - r * r;
    if cc <= 0.0 {
        return Some(0.0);
    }
    let b = oc.dot(d);
    if b >= 0.0 {
        return None;
    }
    let disc = b * b - cc;
    if disc < 0.0 {
        return None;
    }
    let t = -b - disc.sqrt();
    (t < max_t).then_some(t.max(0.0))
}

/// Distance from point `(x, y)` to the segment from `a` to `b` in the plane.
#[inline]
fn segment_distance_2d(p: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
    (p - a - ab * t).norm()
}

impl Solid {
    pub(crate) fn new(p: &Primitive) -> Solid {
        let pose = p.world_from_shape();
        let c = pose.translation;
        let axis = pose.rotation.column(2).into_owned();
        match *p {
            Primitive::Sphere { radius_m, .. } => Solid::Sphere { c, r: radius_m },
            Primitive::Box { size_m, .. } => Solid::Box {
                c,
                rot: pose.rotation,
                h: size_m * 0.5,
                aligned: (pose.rotation - Matrix3::identity()).amax() < 1e-15,
            },
            Primitive::Cylinder { radius_m, length_m, .. } => {
                Solid::Cylinder { c, u: axis, h: length_m * 0.5, r: radius_m }
            }
            Primitive::Capsule { radius_m, length_m, .. } => {
                Solid::Capsule { a: c - axis * (length_m * 0.5), b: c + axis * (length_m * 0.5), r: radius_m }
            }
            Primitive::Cone { radius_m, length_m, .. } => {
                Solid::Cone { b: c - axis * (length_m * 0.5), u: axis, h: length_m, r: radius_m }
            }
        }
    }

    /// A cylinder containing the solid: the points `s + v` with `s` on the segment from `a`
    /// to `b` and `v` perpendicular to it, `|v| <= r` (a ball of radius `r` if `a == b`).
    pub(crate) fn bounding_cylinder(&self) -> (Vector3<f64>, Vector3<f64>, f64) {
        match *self {
            Solid::Sphere { c, r } => (c, c, r),
            Solid::Box { c, rot, h, .. } => {
                let k = if h.x >= h.y && h.x >= h.z {
                    0
                } else if h.y >= h.z {
                    1
                } else {
                    2
                };
                let axis = rot.column(k) * h[k];
                let r = (h.norm_squared() - h[k] * h[k]).max(0.0).sqrt();
                (c - axis, c + axis, r)
            }
            Solid::Cylinder { c, u, h, r } => (c - u * h, c + u * h, r),
            Solid::Capsule { a, b, r } => {
                // The end caps reach `r` beyond the segment's ends.
                let ab = b - a;
                let len = ab.norm();
                let e = if len > 0.0 { ab / len } else { Vector3::z() };
                (a - e * r, b + e * r, r)
            }
            Solid::Cone { b, u, h, r } => (b, b + u * h, r),
        }
    }

    /// Axis-aligned bounding box.
    pub(crate) fn aabb(&self) -> (Vector3<f64>, Vector3<f64>) {
        match *self {
            Solid::Sphere { c, r } => (c.add_scalar(-r), c.add_scalar(r)),
            Solid::Box { c, rot, h, .. } => {
                let e = rot.abs() * h;
                (c - e, c + e)
            }
            Solid::Cylinder { c, u, h, r } => {
                // The disk of radius r perpendicular to u spans r sqrt(1 - u_i^2) along axis i.
                let e = u.abs() * h + u.map(|ui| r * (1.0 - ui * ui).max(0.0).sqrt());
                (c - e, c + e)
            }
            Solid::Capsule { a, b, r } => (a.inf(&b).add_scalar(-r), a.sup(&b).add_scalar(r)),
            Solid::Cone { b, u, h, r } => {
                let apex = b + u * h;
                let e = u.map(|ui| r * (1.0 - ui * ui).max(0.0).sqrt());
                ((b - e).inf(&apex), (b + e).sup(&apex))
            }
        }
    }

    /// First entry parameter in `[0, max_t)` of the ray `o + t d` (unit `d`).
    ///
    /// Never inlined: inlined into the packet walk of the BVH, this large match made the
    /// walk's code 40 % slower (measured), and whether LLVM inlines it changed with unrelated
    /// code elsewhere in the crate.
    #[inline(never)]
    pub(crate) fn cast_ray(&self, o: &Vector3<f64>, d: &Vector3<f64>, max_t: f64) -> Option<f64> {
        self.cast_ray_inlined(o, d, max_t)
    }

    /// [`Solid::cast_ray`], inlined (for the whole-grid cast, whose loop over one obstacle's
    /// rays keeps the match's branch predictable).
    #[inline(always)]
    pub(crate) fn cast_ray_inlined(&self, o: &Vector3<f64>, d: &Vector3<f64>, max_t: f64) -> Option<f64> {
        match self {
            Solid::Sphere { c, r } => sphere_ray(c, *r, o, d, max_t),
            Solid::Box { c, rot, h, aligned } => {
                let (ol, dl) = if *aligned { (o - c, *d) } else { (rot.tr_mul(&(o - c)), rot.tr_mul(d)) };
                let mut iv = (f64::NEG_INFINITY, f64::INFINITY);
                for i in 0..3 {
                    iv = meet(iv, slab(ol[i], dl[i], -h[i], h[i])?);
                    if iv.0 > iv.1 {
                        return None;
                    }
                }
                entry(iv, max_t)
            }
            Solid::Cylinder { c, u, h, r } => {
                let w = o - c;
                let (ws, ds) = (w.dot(u), d.dot(u));
                let axial = slab(ws, ds, -h, *h)?;
                let radial = disk(&(w - u * ws), &(d - u * ds), *r)?;
                entry(meet(axial, radial), max_t)
            }
            Solid::Capsule { a, b, r } => {
                let ab = b - a;
                let len = ab.norm();
                let mut best: Option<f64> = None;
                let mut limit = max_t;
                if len > EPS {
                    let u = ab / len;
                    let w = o - a;
                    let (ws, ds) = (w.dot(&u), d.dot(&u));
                    if let (Some(axial), Some(radial)) =
                        (slab(ws, ds, 0.0, len), disk(&(w - u * ws), &(d - u * ds), *r))
                        && let Some(t) = entry(meet(axial, radial), limit)
                    {
                        best = Some(t);
                        limit = t;
                    }
                }
                for c in [a, b] {
                    if let Some(t) = sphere_ray(c, *r, o, d, limit) {
                        best = Some(t);
                        limit = t;
                    }
                }
                best
            }
            Solid::Cone { b, u, h, r } => {
                let w = o - b;
                let (ws, ds) = (w.dot(u), d.dot(u));
                let axial = slab(ws, ds, 0.0, *h)?;
                let (wp, dp) = (w - u * ws, d - u * ds);
                let k2 = (r / h) * (r / h);
                // rho(t)^2 - k^2 (h - s(t))^2 <= 0, a quadratic A t^2 + 2 B t + C.
                let e = h - ws;
                let a_ = dp.norm_squared() - k2 * ds * ds;
                let b_ = wp.dot(&dp) + k2 * e * ds;
                let c_ = wp.norm_squared() - k2 * e * e;
                let pieces: [Option<Interval>; 2] = if a_.abs() < EPS {
                    // Linear: 2 B t + C <= 0.
                    if b_.abs() < EPS {
                        [(c_ <= 0.0).then_some((f64::NEG_INFINITY, f64::INFINITY)), None]
                    } else if b_ > 0.0 {
                        [Some((f64::NEG_INFINITY, -c_ / (2.0 * b_))), None]
                    } else {
                        [Some((-c_ / (2.0 * b_), f64::INFINITY)), None]
                    }
                } else {
                    let disc = b_ * b_ - a_ * c_;
                    if a_ > 0.0 {
                        if disc < 0.0 {
                            return None;
                        }
                        let s = disc.sqrt();
                        [Some(((-b_ - s) / a_, (-b_ + s) / a_)), None]
                    } else if disc < 0.0 {
                        [Some((f64::NEG_INFINITY, f64::INFINITY)), None]
                    } else {
                        let s = disc.sqrt();
                        let (t1, t2) = ((-b_ + s) / a_, (-b_ - s) / a_);
                        let (t1, t2) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
                        [Some((f64::NEG_INFINITY, t1)), Some((t2, f64::INFINITY))]
                    }
                };
                let mut best: Option<f64> = None;
                for iv in pieces.into_iter().flatten() {
                    let iv = meet(iv, axial);
                    // Keep only the nappe below the apex: s(t) <= h on the whole piece is
                    // guaranteed by `axial`; a piece that only touches the apex is a point.
                    if let Some(t) = entry(iv, best.unwrap_or(max_t)) {
                        best = Some(t);
                    }
                }
                best
            }
        }
    }

    /// Signed distance (exact for every shape, inside and outside).
    #[inline]
    pub(crate) fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let p = p.coords;
        match self {
            Solid::Sphere { c, r } => (p - c).norm() - r,
            Solid::Box { c, rot, h, aligned } => {
                let pl = if *aligned { p - c } else { rot.tr_mul(&(p - c)) };
                let q = pl.abs() - h;
                let outside = q.sup(&Vector3::zeros()).norm();
                outside + q.max().min(0.0)
            }
            Solid::Cylinder { c, u, h, r } => {
                let w = p - c;
                let s = w.dot(u);
                let rho = (w - u * s).norm();
                let (dx, dy) = (rho - r, s.abs() - h);
                dx.max(dy).min(0.0) + Vector2::new(dx.max(0.0), dy.max(0.0)).norm()
            }
            Solid::Capsule { a, b, r } => {
                let ab = b - a;
                let l2 = ab.norm_squared();
                let t = if l2 > 0.0 { ((p - a).dot(&ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
                (p - a - ab * t).norm() - r
            }
            Solid::Cone { b, u, h, r } => {
                let w = p - b;
                let s = w.dot(u);
                let rho = (w - u * s).norm();
                let q = Vector2::new(rho, s);
                let d_base = segment_distance_2d(q, Vector2::zeros(), Vector2::new(*r, 0.0));
                let d_slant = segment_distance_2d(q, Vector2::new(*r, 0.0), Vector2::new(0.0, *h));
                let d = d_base.min(d_slant);
                let inside = s >= 0.0 && rho * h <= r * (h - s);
                if inside { -d } else { d }
            }
        }
    }
}
