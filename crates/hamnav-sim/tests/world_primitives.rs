//! The analytic primitives as math: ray casts against closed-form answers and against sphere
//! tracing of the signed distance, signed distances against closed forms, dense surface
//! sampling and the eikonal equation, bounding boxes, and tessellations.

use std::f64::consts::PI;

use hamnav_sim::{Primitive, World};
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

fn random_point(rng: &mut ChaCha8Rng, half: f64) -> Point3<f64> {
    Point3::new(rng.random_range(-half..half), rng.random_range(-half..half), rng.random_range(-half..half))
}

fn rpy(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(rng.random_range(-PI..PI), rng.random_range(-PI / 2.0..PI / 2.0), rng.random_range(-PI..PI))
}

/// A random primitive of each kind, with random size and pose, near the origin.
fn random_primitives(rng: &mut ChaCha8Rng) -> Vec<Primitive> {
    let c = random_point(rng, 0.5);
    let mut r = |lo: f64, hi: f64| rng.random_range(lo..hi);
    let (a, b, d, e) = (r(0.3, 1.5), r(0.3, 1.5), r(0.3, 1.5), r(0.0, 1.0));
    let angles = rpy(rng);
    vec![
        Primitive::Sphere { position_m: c, radius_m: a },
        Primitive::Box { position_m: c, rpy_rad: angles, size_m: Vector3::new(a, b, d) * 2.0 },
        Primitive::Box { position_m: c, rpy_rad: Vector3::zeros(), size_m: Vector3::new(a, b, d) },
        Primitive::Cylinder { position_m: c, rpy_rad: angles, radius_m: a, length_m: b * 2.0 },
        Primitive::Capsule { position_m: c, rpy_rad: angles, radius_m: a, length_m: e * 2.0 },
        Primitive::Cone { position_m: c, rpy_rad: angles, radius_m: a, length_m: b * 2.0 },
    ]
}

/// Sphere tracing with the signed distance: the first `t` where the ray meets the surface,
/// independently of the analytic ray casts (exact SDFs never overshoot).
fn sphere_trace(p: &Primitive, o: &Point3<f64>, d: &Vector3<f64>, max_t: f64) -> Option<f64> {
    let mut t = 0.0;
    for _ in 0..20_000 {
        let s = p.signed_distance(&(o + d * t));
        if s < 1e-10 {
            return Some(t);
        }
        t += s;
        if t >= max_t {
            return None;
        }
    }
    None
}

#[test]
fn ray_casts_match_closed_forms() {
    let sphere = Primitive::Sphere { position_m: Point3::new(5.0, 0.0, 0.0), radius_m: 1.5 };
    let t = sphere.cast_ray(&Point3::origin(), &Vector3::x(), 30.0).expect("hit");
    assert!((t - 3.5).abs() < 1e-12, "{t}");
    // Off-axis: the ray y = 1 meets the sphere at x = 5 - sqrt(1.5^2 - 1).
    let t = sphere.cast_ray(&Point3::new(0.0, 1.0, 0.0), &Vector3::x(), 30.0).expect("hit");
    assert!((t - (5.0 - (1.25f64).sqrt())).abs() < 1e-12, "{t}");
    assert!(sphere.cast_ray(&Point3::new(0.0, 1.6, 0.0), &Vector3::x(), 30.0).is_none());
    assert!(sphere.cast_ray(&Point3::origin(), &-Vector3::x(), 30.0).is_none(), "behind the ray");
    assert!(sphere.cast_ray(&Point3::origin(), &Vector3::x(), 3.4).is_none(), "beyond the range");
    assert_eq!(sphere.cast_ray(&Point3::new(5.0, 0.5, 0.0), &Vector3::y(), 30.0), Some(0.0), "inside");

    // A box turned by 45 degrees about z: its corner at x = 10 - sqrt(2).
    let cube = Primitive::Box {
        position_m: Point3::new(10.0, 0.0, 0.0),
        rpy_rad: Vector3::new(0.0, 0.0, PI / 4.0),
        size_m: Vector3::new(2.0, 2.0, 2.0),
    };
    let t = cube.cast_ray(&Point3::origin(), &Vector3::x(), 30.0).expect("hit");
    assert!((t - (10.0 - 2f64.sqrt())).abs() < 1e-12, "{t}");
    // Axis-aligned: the face at x = 9.
    let aligned = Primitive::Box {
        position_m: Point3::new(10.0, 0.0, 0.0),
        rpy_rad: Vector3::zeros(),
        size_m: Vector3::new(2.0, 4.0, 2.0),
    };
    let d = Vector3::new(1.0, 0.1, 0.0).normalize();
    let t = aligned.cast_ray(&Point3::origin(), &d, 30.0).expect("hit");
    assert!((t * d.x - 9.0).abs() < 1e-12, "{t}");

    // A vertical cylinder: a horizontal ray meets its side, a vertical one its top.
    let trunk = Primitive::Cylinder {
        position_m: Point3::new(3.0, 0.0, 2.0),
        rpy_rad: Vector3::zeros(),
        radius_m: 0.5,
        length_m: 4.0,
    };
    let t = trunk.cast_ray(&Point3::new(0.0, 0.0, 1.0), &Vector3::x(), 30.0).expect("hit");
    assert!((t - 2.5).abs() < 1e-12, "{t}");
    let t = trunk.cast_ray(&Point3::new(3.2, 0.0, 10.0), &-Vector3::z(), 30.0).expect("hit");
    assert!((t - 6.0).abs() < 1e-12, "{t}");
    assert!(trunk.cast_ray(&Point3::new(0.0, 0.0, 4.5), &Vector3::x(), 30.0).is_none(), "over the top");

    // A cone with apex up: a horizontal ray at half height meets the side at radius r / 2.
    let cone = Primitive::Cone {
        position_m: Point3::new(4.0, 0.0, 1.0),
        rpy_rad: Vector3::zeros(),
        radius_m: 1.0,
        length_m: 2.0,
    };
    let t = cone.cast_ray(&Point3::new(0.0, 0.0, 1.0), &Vector3::x(), 30.0).expect("hit");
    assert!((t - 3.5).abs() < 1e-12, "{t}");
    let t = cone.cast_ray(&Point3::new(4.0, 0.0, 5.0), &-Vector3::z(), 30.0).expect("hit");
    assert!((t - 3.0).abs() < 1e-12, "apex {t}");
    let t = cone.cast_ray(&Point3::new(4.5, 0.0, -3.0), &Vector3::z(), 30.0).expect("hit");
    assert!((t - 3.0).abs() < 1e-12, "base {t}");

    // A capsule lying along x: its round end.
    let capsule = Primitive::Capsule {
        position_m: Point3::new(0.0, 0.0, 5.0),
        rpy_rad: Vector3::new(0.0, PI / 2.0, 0.0),
        radius_m: 0.5,
        length_m: 2.0,
    };
    let t = capsule.cast_ray(&Point3::new(-10.0, 0.0, 5.0), &Vector3::x(), 30.0).expect("hit");
    assert!((t - 8.5).abs() < 1e-12, "{t}");
    let t = capsule.cast_ray(&Point3::new(0.5, 0.0, 0.0), &Vector3::z(), 30.0).expect("hit");
    assert!((t - 4.5).abs() < 1e-12, "{t}");
}

#[test]
fn ground_plane_ray_casts_and_distance() {
    let world = World::new(Some(0.5), Vec::new(), Vec::new(), None).expect("world");
    let o = Point3::new(1.0, 2.0, 2.5);
    for deg in [1.0f64, 5.0, 15.0, 45.0, 90.0] {
        let el = -deg.to_radians();
        let d = Vector3::new(el.cos(), 0.0, el.sin());
        let expected = 2.0 / deg.to_radians().sin();
        match world.cast_ray(&o, &d, 30.0) {
            Some(t) => assert!((t - expected).abs() < 1e-12 * expected, "{deg}: {t} vs {expected}"),
            None => assert!(expected >= 30.0, "{deg}: no hit but the ground is {expected} m away"),
        }
    }
    assert!(world.cast_ray(&o, &Vector3::x(), 30.0).is_none(), "horizontal rays never meet the ground");
    assert!(world.cast_ray(&o, &Vector3::z(), 30.0).is_none());
    assert_eq!(world.distance(&o), 2.0);
    assert_eq!(world.distance(&Point3::new(0.0, 0.0, 0.0)), -0.5);
    assert!(world.contains(&Point3::new(0.0, 0.0, 0.5)));
    assert!(!world.contains(&Point3::new(0.0, 0.0, 0.51)));
}

#[test]
fn ray_casts_agree_with_sphere_tracing() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut hits = 0;
    let mut misses = 0;
    for _ in 0..150 {
        for p in random_primitives(&mut rng) {
            let o = random_point(&mut rng, 4.0);
            // Aim near the primitive half of the time so that most rays hit.
            let d = if rng.random::<bool>() {
                (p.position_m() + random_point(&mut rng, 1.0).coords - o).normalize()
            } else {
                random_unit(&mut rng)
            };
            let analytic = p.cast_ray(&o, &d, 30.0);
            let traced = sphere_trace(&p, &o, &d, 30.0);
            match (analytic, traced) {
                (Some(a), Some(s)) => {
                    hits += 1;
                    // Sphere tracing stops within 1e-10 of the surface; grazing rays converge
                    // slowly, so compare the hit points' signed distances as well.
                    assert!(
                        (a - s).abs() < 1e-6 || p.signed_distance(&(o + d * a)).abs() < 1e-9,
                        "{p:?} from {o:?} along {d:?}: analytic {a}, traced {s}"
                    );
                    if a > 0.0 {
                        assert!(
                            p.signed_distance(&(o + d * a)).abs() < 1e-9,
                            "{p:?}: hit point off the surface"
                        );
                    }
                }
                (None, None) => misses += 1,
                (Some(a), None) => {
                    // A graze that tracing could not resolve: the hit must touch the surface.
                    assert!(
                        p.signed_distance(&(o + d * a)).abs() < 1e-7,
                        "{p:?} {o:?} {d:?}: analytic {a}, untraced"
                    );
                }
                (None, Some(s)) => {
                    let closest = (0..=1000)
                        .map(|k| p.signed_distance(&(o + d * (s * k as f64 / 1000.0 + 1e-3))))
                        .fold(f64::INFINITY, f64::min);
                    assert!(closest > -1e-6, "{p:?} {o:?} {d:?}: missed a hit at {s} (depth {closest})");
                }
            }
        }
    }
    assert!(hits > 300 && misses > 50, "hits {hits}, misses {misses}");
}

/// Points on the surface of a primitive, about `spacing` apart, from its parameterization
/// (independent of the tessellation and of the distance code).
fn surface_samples(p: &Primitive, spacing: f64) -> Vec<Point3<f64>> {
    let mut local: Vec<Vector3<f64>> = Vec::new();
    let steps = |len: f64| ((len / spacing).ceil() as usize).max(2);
    let lerp = |a: f64, b: f64, i: usize, n: usize| a + (b - a) * i as f64 / n as f64;
    // A disk of radius r at height z, and a surface of revolution rho(z) for z in [z0, z1].
    let disk = |out: &mut Vec<Vector3<f64>>, r: f64, z: f64| {
        let nr = steps(r);
        for i in 0..=nr {
            let rho = lerp(0.0, r, i, nr);
            let na = steps(2.0 * PI * rho).max(1);
            for j in 0..na {
                let a = 2.0 * PI * j as f64 / na as f64;
                out.push(Vector3::new(rho * a.cos(), rho * a.sin(), z));
            }
        }
    };
    let revolve = |out: &mut Vec<Vector3<f64>>, rho: &dyn Fn(f64) -> f64, z0: f64, z1: f64, max_rho: f64| {
        let nz = steps((z1 - z0).abs().max(max_rho));
        let na = steps(2.0 * PI * max_rho);
        for i in 0..=nz {
            let z = lerp(z0, z1, i, nz);
            for j in 0..na {
                let a = 2.0 * PI * j as f64 / na as f64;
                out.push(Vector3::new(rho(z) * a.cos(), rho(z) * a.sin(), z));
            }
        }
    };
    match *p {
        Primitive::Sphere { radius_m: r, .. } => {
            revolve(&mut local, &|z: f64| (r * r - z * z).max(0.0).sqrt(), -r, r, r);
            let n = steps(PI * r);
            for i in 0..=n {
                let el = lerp(-PI / 2.0, PI / 2.0, i, n);
                for j in 0..steps(2.0 * PI * r) {
                    let a = 2.0 * PI * j as f64 / steps(2.0 * PI * r) as f64;
                    local.push(Vector3::new(r * el.cos() * a.cos(), r * el.cos() * a.sin(), r * el.sin()));
                }
            }
        }
        Primitive::Box { size_m, .. } => {
            let h = size_m * 0.5;
            for axis in 0..3 {
                let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                let (nu, nv) = (steps(size_m[u]), steps(size_m[v]));
                for side in [-1.0, 1.0] {
                    for i in 0..=nu {
                        for j in 0..=nv {
                            let mut q = Vector3::zeros();
                            q[axis] = side * h[axis];
                            q[u] = lerp(-h[u], h[u], i, nu);
                            q[v] = lerp(-h[v], h[v], j, nv);
                            local.push(q);
                        }
                    }
                }
            }
        }
        Primitive::Cylinder { radius_m: r, length_m: l, .. } => {
            revolve(&mut local, &|_| r, -l / 2.0, l / 2.0, r);
            disk(&mut local, r, -l / 2.0);
            disk(&mut local, r, l / 2.0);
        }
        Primitive::Capsule { radius_m: r, length_m: l, .. } => {
            let h = l / 2.0;
            revolve(&mut local, &|_| r, -h, h, r);
            revolve(&mut local, &|z: f64| (r * r - (z - h) * (z - h)).max(0.0).sqrt(), h, h + r, r);
            revolve(&mut local, &|z: f64| (r * r - (z + h) * (z + h)).max(0.0).sqrt(), -h - r, -h, r);
        }
        Primitive::Cone { radius_m: r, length_m: l, .. } => {
            revolve(&mut local, &|z: f64| r * (l / 2.0 - z) / l, -l / 2.0, l / 2.0, r);
            disk(&mut local, r, -l / 2.0);
        }
    }
    let pose = p.world_from_shape();
    local.iter().map(|q| Point3::from(pose.rotation * q + pose.translation)).collect()
}

#[test]
fn signed_distances_match_dense_surface_sampling() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..6 {
        for p in random_primitives(&mut rng) {
            let samples = surface_samples(&p, 0.02);
            for s in &samples {
                assert!(p.signed_distance(s).abs() < 1e-9, "{p:?}: sample {s:?} off the surface");
            }
            for _ in 0..40 {
                let q = p.position_m() + random_point(&mut rng, 2.5).coords;
                let sd = p.signed_distance(&q);
                let nearest = samples.iter().map(|s| (s - q).norm()).fold(f64::INFINITY, f64::min);
                // The samples lie on the surface, so the true distance is at most the nearest
                // sample's, and a dense sampling is within its spacing of the truth.
                assert!(sd.abs() <= nearest + 1e-9, "{p:?} at {q:?}: |sd| {} > sampled {nearest}", sd.abs());
                assert!(nearest - sd.abs() < 0.06, "{p:?} at {q:?}: sd {sd}, sampled {nearest}");
            }
        }
    }
}

#[test]
fn signed_distances_match_closed_forms_and_are_eikonal() {
    let sphere = Primitive::Sphere { position_m: Point3::new(1.0, 2.0, 3.0), radius_m: 2.0 };
    assert!((sphere.signed_distance(&Point3::new(1.0, 2.0, 8.0)) - 3.0).abs() < 1e-12);
    assert!((sphere.signed_distance(&Point3::new(1.0, 2.5, 3.0)) + 1.5).abs() < 1e-12);
    let cube = Primitive::Box {
        position_m: Point3::origin(),
        rpy_rad: Vector3::zeros(),
        size_m: Vector3::new(2.0, 4.0, 6.0),
    };
    assert!((cube.signed_distance(&Point3::new(4.0, 0.0, 0.0)) - 3.0).abs() < 1e-12, "face");
    assert!((cube.signed_distance(&Point3::new(2.0, 3.0, 0.0)) - 2f64.sqrt()).abs() < 1e-12, "edge");
    assert!((cube.signed_distance(&Point3::new(2.0, 3.0, 4.0)) - 3f64.sqrt()).abs() < 1e-12, "corner");
    assert!((cube.signed_distance(&Point3::new(0.5, 0.0, 0.0)) + 0.5).abs() < 1e-12, "inside");
    let cyl = Primitive::Cylinder {
        position_m: Point3::origin(),
        rpy_rad: Vector3::zeros(),
        radius_m: 1.0,
        length_m: 2.0,
    };
    assert!((cyl.signed_distance(&Point3::new(3.0, 0.0, 0.0)) - 2.0).abs() < 1e-12);
    assert!((cyl.signed_distance(&Point3::new(0.0, 0.0, 3.0)) - 2.0).abs() < 1e-12);
    assert!((cyl.signed_distance(&Point3::new(4.0, 0.0, 5.0)) - 5.0).abs() < 1e-12, "rim");
    assert!((cyl.signed_distance(&Point3::new(0.0, 0.0, 0.2)) + 0.8).abs() < 1e-12);
    let cone = Primitive::Cone {
        position_m: Point3::origin(),
        rpy_rad: Vector3::zeros(),
        radius_m: 1.0,
        length_m: 2.0,
    };
    // Apex at z = 1: a point above it is nearest to the apex.
    assert!((cone.signed_distance(&Point3::new(0.0, 0.0, 3.0)) - 2.0).abs() < 1e-12);
    // Beside the slant, at the foot of the perpendicular: distance along the normal.
    let normal = Vector3::new(2.0, 0.0, 1.0).normalize();
    let on_slant = Point3::new(0.5, 0.0, 0.0);
    assert!((cone.signed_distance(&(on_slant + normal * 0.7)) - 0.7).abs() < 1e-12);
    assert!((cone.signed_distance(&(on_slant - normal * 0.1)) + 0.1).abs() < 1e-12);

    // |grad sd| = 1 away from the medial axis, by central differences.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let h = 1e-6;
    let mut checked = 0;
    for _ in 0..40 {
        for p in random_primitives(&mut rng) {
            let q = p.position_m() + random_point(&mut rng, 3.0).coords;
            let g = Vector3::from_fn(|i, _| {
                let mut e = Vector3::zeros();
                e[i] = h;
                (p.signed_distance(&(q + e)) - p.signed_distance(&(q - e))) / (2.0 * h)
            });
            // Inside, points with several nearest features have a kink; skip those.
            if p.signed_distance(&q) > 0.0 {
                assert!((g.norm() - 1.0).abs() < 1e-5, "{p:?} at {q:?}: |grad| = {}", g.norm());
                checked += 1;
            }
        }
    }
    assert!(checked > 150, "{checked}");
}

#[test]
fn bounding_boxes_contain_their_primitives_tightly() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..20 {
        for p in random_primitives(&mut rng) {
            let (lo, hi) = p.aabb();
            let samples = surface_samples(&p, 0.02);
            let mut seen_lo = Vector3::repeat(f64::INFINITY);
            let mut seen_hi = Vector3::repeat(f64::NEG_INFINITY);
            for s in &samples {
                for i in 0..3 {
                    assert!(
                        s[i] >= lo[i] - 1e-9 && s[i] <= hi[i] + 1e-9,
                        "{p:?}: {s:?} outside {lo:?}..{hi:?}"
                    );
                }
                seen_lo = seen_lo.inf(&s.coords);
                seen_hi = seen_hi.sup(&s.coords);
            }
            // Tight: the samples reach close to every face of the box.
            assert!(
                (seen_lo - lo.coords).amax() < 0.05 && (hi.coords - seen_hi).amax() < 0.05,
                "{p:?} loose box"
            );
        }
    }
}

#[test]
fn tessellations_are_closed_outward_and_inscribed() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for p in random_primitives(&mut rng) {
        let mesh = p.tessellate(24);
        // Closed and consistently oriented: each directed edge has exactly one twin.
        let mut edges = std::collections::HashMap::new();
        for t in &mesh.triangles {
            for k in 0..3 {
                *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        for (&(a, b), &n) in &edges {
            assert_eq!(n, 1, "{p:?}: edge {a}-{b} used {n} times");
            assert_eq!(edges.get(&(b, a)), Some(&1), "{p:?}: edge {a}-{b} has no twin");
        }
        // Outward: positive volume (divergence theorem), below the shape's own volume.
        let volume: f64 = mesh
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| mesh.vertices[i as usize].coords);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum();
        let exact = match &p {
            Primitive::Sphere { radius_m: r, .. } => 4.0 / 3.0 * PI * r.powi(3),
            Primitive::Box { size_m, .. } => size_m.product(),
            Primitive::Cylinder { radius_m: r, length_m: l, .. } => PI * r * r * l,
            Primitive::Capsule { radius_m: r, length_m: l, .. } => {
                PI * r * r * l + 4.0 / 3.0 * PI * r.powi(3)
            }
            Primitive::Cone { radius_m: r, length_m: l, .. } => PI * r * r * l / 3.0,
        };
        assert!(volume > 0.0 && volume <= exact * (1.0 + 1e-9), "{p:?}: volume {volume} vs {exact}");
        assert!(volume > 0.9 * exact, "{p:?}: volume {volume} vs {exact}");
        for v in &mesh.vertices {
            assert!(p.signed_distance(v).abs() < 1e-9, "{p:?}: vertex off the surface");
        }
    }
}
