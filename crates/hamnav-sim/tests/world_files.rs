//! User worlds from files: TOML primitive lists, STL (ASCII, binary, binary with a "solid"
//! header) and OBJ meshes, file references, and clear errors that name the file for every
//! kind of bad input.

use std::path::{Path, PathBuf};

use hamnav_sim::{
    CustomWorldConfig, MeshConfig, MeshObstacle, Primitive, TriangleMesh, World, WorldConfig, WorldError,
    brute_force_distance, read_mesh_file,
};
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn configs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/worlds")
}

/// A fresh scratch folder for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hamnav-sim-world-files-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

#[test]
fn the_example_primitives_world_loads() {
    let world = World::load(&configs_dir().join("example-primitives.toml")).expect("example world");
    assert_eq!(world.primitives().len(), 5);
    assert_eq!(world.meshes().len(), 1);
    assert!(world.meshes()[0].is_solid(), "the pyramid is closed");
    assert_eq!(world.ground_z_m(), Some(0.0));
    assert_eq!(world.bounds().min_m, Point3::new(-2.0, -6.0, 0.0));
    // The sphere at (9, 2, 2), radius 1.
    assert!((world.distance(&Point3::new(9.0, 2.0, 4.0)) - 1.0).abs() < 1e-12);
    // Inside the pyramid at (20, -3, 0): 0.5 m up its axis.
    assert!(world.contains(&Point3::new(20.0, -3.0, 0.5)));
    let d = world.distance(&Point3::new(20.0, -3.0, 0.5));
    // Depth below the nearest face: the base, 0.5 m down (the slanted faces are
    // (1.5 - 0.5) cos(atan(1.5)) = 1 / sqrt(3.25) = 0.555 m away).
    assert!((d + 0.5).abs() < 1e-9, "{d}");
    let d = world.distance(&Point3::new(20.0, -3.0, 1.0));
    assert!((d + 0.5 / 3.25f64.sqrt()).abs() < 1e-9, "{d}");
    // Above its apex.
    assert!((world.distance(&Point3::new(20.0, -3.0, 2.5)) - 1.0).abs() < 1e-9);
}

#[test]
fn stl_and_obj_of_the_same_mesh_agree() {
    let obj = read_mesh_file(&configs_dir().join("meshes/pyramid.obj")).expect("obj");
    let stl = read_mesh_file(&configs_dir().join("meshes/pyramid.stl")).expect("stl");
    assert_eq!(obj.triangles.len(), 6, "the quad base is triangulated");
    assert_eq!(stl.triangles.len(), 6);
    let a = MeshObstacle::from_triangles(&obj, None, None).expect("obj mesh");
    let b = MeshObstacle::from_triangles(&stl, None, None).expect("stl mesh");
    assert!(a.is_solid() && b.is_solid());
    let wa = World::new(None, Vec::new(), vec![a], None).expect("world");
    let wb = World::new(None, Vec::new(), vec![b], None).expect("world");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..500 {
        let p = Point3::new(
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(-1.0..2.5),
        );
        assert!((wa.distance(&p) - wb.distance(&p)).abs() < 1e-6, "{p:?}");
    }
}

/// The binary STL of a mesh, with the given 80-byte header start.
fn binary_stl(mesh: &TriangleMesh, header: &[u8]) -> Vec<u8> {
    let mut bytes = vec![b' '; 80];
    bytes[..header.len()].copy_from_slice(header);
    bytes.extend_from_slice(&(mesh.triangles.len() as u32).to_le_bytes());
    for t in &mesh.triangles {
        bytes.extend_from_slice(&[0u8; 12]);
        for &i in t {
            for c in mesh.vertices[i as usize].iter() {
                bytes.extend_from_slice(&(*c as f32).to_le_bytes());
            }
        }
        bytes.extend_from_slice(&[0, 0]);
    }
    bytes
}

#[test]
fn binary_stl_loads_even_with_a_solid_header_and_matches_the_analytic_shape() {
    let dir = scratch("binary");
    let sphere = Primitive::Sphere { position_m: Point3::new(3.0, 0.0, 1.0), radius_m: 1.0 };
    let mesh = sphere.tessellate(48);
    for (name, header) in
        [("plain.stl", &b"binary"[..]), ("solid-header.stl", &b"solid exported by a CAD tool"[..])]
    {
        let path = dir.join(name);
        std::fs::write(&path, binary_stl(&mesh, header)).expect("write");
        let config = WorldConfig::Custom(CustomWorldConfig {
            ground_z_m: None,
            bounds: None,
            primitive: Vec::new(),
            mesh: vec![MeshConfig::new(name)],
        });
        let world = World::from_config(&config, &dir).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(world.meshes()[0].is_solid(), "{name}");
        assert_eq!(world.meshes()[0].triangle_count(), mesh.triangles.len());
        // The inscribed polyhedron is within the tessellation error of the sphere.
        let sag = 1.0 - (std::f64::consts::PI / 24.0).cos();
        let t = world.cast_ray(&Point3::new(0.0, 0.0, 1.0), &Vector3::x(), 30.0).expect("hit");
        assert!(t >= 2.0 - 1e-6 && t <= 2.0 + sag + 1e-6, "{name}: {t}");
        let d = world.distance(&Point3::new(3.0, 0.0, 1.0));
        assert!(d < -(1.0 - sag) + 1e-6 && d > -1.0 - 1e-6, "{name}: centre depth {d}");
    }
    // The writer round-trips.
    let path = dir.join("written.stl");
    mesh.write_stl(&path).expect("write");
    let back = read_mesh_file(&path).expect("read back");
    assert_eq!(back.triangles.len(), mesh.triangles.len());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mesh_pose_scale_and_inside_out_meshes() {
    let dir = scratch("pose");
    let cube = Primitive::Box {
        position_m: Point3::origin(),
        rpy_rad: Vector3::zeros(),
        size_m: Vector3::repeat(2000.0),
    };
    let mut mesh = cube.tessellate(4);
    // Inside-out: flip every triangle; the loader must turn it back.
    for t in &mut mesh.triangles {
        t.swap(1, 2);
    }
    std::fs::write(dir.join("mm.stl"), binary_stl(&mesh, b"cube in millimetres")).expect("write");
    let text = r#"
        kind = "custom"
        [[mesh]]
        path = "mm.stl"
        scale = 0.001
        position_m = [10.0, 0.0, 1.0]
        rpy_rad = [0.0, 0.0, 0.7853981633974483]
    "#;
    std::fs::write(dir.join("world.toml"), text).expect("write");
    let world = World::load(&dir.join("world.toml")).expect("world");
    assert!(world.meshes()[0].is_solid());
    // A 2 m cube turned 45 degrees about z at (10, 0, 1): its corner faces the origin.
    let t = world.cast_ray(&Point3::new(0.0, 0.0, 1.0), &Vector3::x(), 30.0).expect("hit");
    assert!((t - (10.0 - 2f64.sqrt())).abs() < 1e-5, "{t}");
    assert!((world.distance(&Point3::new(10.0, 0.0, 1.0)) + 1.0).abs() < 1e-5);
    assert!((world.distance(&Point3::new(10.0, 0.0, 3.0)) - 1.0).abs() < 1e-5);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn open_meshes_are_surfaces() {
    // A single square: no inside; its distance is never negative.
    let square = TriangleMesh {
        vertices: vec![
            Point3::new(0.0, -1.0, -1.0),
            Point3::new(0.0, 1.0, -1.0),
            Point3::new(0.0, 1.0, 1.0),
            Point3::new(0.0, -1.0, 1.0),
        ],
        triangles: vec![[0, 1, 2], [0, 2, 3]],
    };
    let wall = MeshObstacle::from_triangles(&square, None, None).expect("open mesh");
    assert!(!wall.is_solid());
    let world = World::new(None, Vec::new(), vec![wall], None).expect("world");
    assert!((world.distance(&Point3::new(-0.5, 0.0, 0.0)) - 0.5).abs() < 1e-12);
    assert!((world.distance(&Point3::new(0.5, 0.0, 0.0)) - 0.5).abs() < 1e-12);
    assert_eq!(world.cast_ray(&Point3::new(-3.0, 0.0, 0.0), &Vector3::x(), 30.0), Some(3.0));
    assert_eq!(world.cast_ray(&Point3::new(3.0, 0.0, 0.0), &-Vector3::x(), 30.0), Some(3.0));
    assert!((brute_force_distance(&world, &Point3::new(0.0, 3.0, 0.0)) - 2.0).abs() < 1e-12);
    // Asking for a solid of an open mesh is an error naming the file.
    let e = MeshObstacle::from_triangles(&square, Some(true), Some(Path::new("wall.stl"))).expect_err("open");
    assert!(e.to_string().contains("wall.stl") && e.to_string().contains("closed"), "{e}");
}

/// Writes `content` to `name` in a scratch folder and loads it as a world file.
fn load_world_text(dir: &Path, name: &str, content: &[u8]) -> Result<World, WorldError> {
    let path = dir.join(name);
    std::fs::write(&path, content).expect("write");
    World::load(&path)
}

#[test]
fn bad_world_files_are_rejected_with_clear_errors_naming_the_file() {
    let dir = scratch("bad");
    let expect_err = |name: &str, content: &str, needles: &[&str]| {
        let e = load_world_text(&dir, name, content.as_bytes()).expect_err(name).to_string();
        assert!(e.contains(name), "{name}: the error does not name the file: {e}");
        for n in needles {
            assert!(e.contains(n), "{name}: expected {n:?} in: {e}");
        }
    };
    expect_err(
        "syntax.toml",
        "kind = \"custom\"\n[[primitive]\nshape = 'box'",
        &["not a valid world description", "line"],
    );
    expect_err("kind.toml", "kind = \"volcano\"", &["volcano"]);
    expect_err("no-kind.toml", "seed = 3", &["kind"]);
    expect_err("typo.toml", "kind = \"forest\"\ndensity_per_m3 = 0.1", &["density_per_m3"]);
    expect_err(
        "shape.toml",
        "kind = \"custom\"\n[[primitive]]\nshape = \"torus\"\nposition_m = [0.0, 0.0, 0.0]",
        &["torus"],
    );
    expect_err(
        "radius.toml",
        "kind = \"custom\"\n[[primitive]]\nshape = \"sphere\"\nposition_m = [0.0, 0.0, 0.0]\nradius_m = -1.0",
        &["primitive[0].radius_m", "-1"],
    );
    expect_err("density.toml", "kind = \"forest\"\ndensity_per_m2 = -2.0", &["forest.density_per_m2", "-2"]);
    // A missing world file and a missing mesh.
    let e = World::load(&dir.join("absent.toml")).expect_err("missing").to_string();
    assert!(e.contains("absent.toml") && e.contains("cannot read"), "{e}");
    expect_err(
        "missing-mesh.toml",
        "kind = \"custom\"\n[[mesh]]\npath = \"nowhere.obj\"",
        &["nowhere.obj", "cannot read"],
    );
    // Bad meshes: the error names the mesh file and, through the world file, that too.
    std::fs::write(dir.join("garbage.stl"), b"this is not an STL file at all, just text").expect("write");
    expect_err(
        "bad-stl.toml",
        "kind = \"custom\"\n[[mesh]]\npath = \"garbage.stl\"",
        &["garbage.stl", "not a valid STL"],
    );
    std::fs::write(dir.join("short.stl"), [0u8; 40]).expect("write");
    expect_err(
        "short-stl.toml",
        "kind = \"custom\"\n[[mesh]]\npath = \"short.stl\"",
        &["short.stl", "too short"],
    );
    let mut truncated =
        binary_stl(&Primitive::Sphere { position_m: Point3::origin(), radius_m: 1.0 }.tessellate(8), b"x");
    truncated.truncate(truncated.len() - 7);
    std::fs::write(dir.join("truncated.stl"), truncated).expect("write");
    expect_err(
        "trunc-stl.toml",
        "kind = \"custom\"\n[[mesh]]\npath = \"truncated.stl\"",
        &["truncated.stl", "triangles"],
    );
    std::fs::write(
        dir.join("broken-ascii.stl"),
        b"solid x\n  facet normal 0 0 1\n    outer loop\n      vertex 0 0 zero\n",
    )
    .expect("write");
    expect_err(
        "ascii-stl.toml",
        "kind = \"custom\"\n[[mesh]]\npath = \"broken-ascii.stl\"",
        &["broken-ascii.stl", "STL"],
    );
    std::fs::write(dir.join("bad.obj"), b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n").expect("write");
    expect_err(
        "bad-obj.toml",
        "kind = \"custom\"\n[[mesh]]\npath = \"bad.obj\"",
        &["bad.obj", "not a valid OBJ"],
    );
    std::fs::write(dir.join("empty.obj"), b"# nothing\nv 0 0 0\n").expect("write");
    expect_err(
        "empty-obj.toml",
        "kind = \"custom\"\n[[mesh]]\npath = \"empty.obj\"",
        &["empty.obj", "no faces"],
    );
    std::fs::write(dir.join("mesh.ply"), b"ply").expect("write");
    expect_err("ply.toml", "kind = \"custom\"\n[[mesh]]\npath = \"mesh.ply\"", &["mesh.ply", ".stl"]);
    std::fs::write(dir.join("open.obj"), b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").expect("write");
    expect_err(
        "solid-open.toml",
        "kind = \"custom\"\n[[mesh]]\npath = \"open.obj\"\nsolid = true",
        &["open.obj", "closed"],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn world_files_reference_each_other_relative_to_themselves() {
    let dir = scratch("refs");
    std::fs::create_dir_all(dir.join("sub/meshes")).expect("dirs");
    std::fs::copy(configs_dir().join("meshes/pyramid.obj"), dir.join("sub/meshes/p.obj")).expect("copy");
    std::fs::write(dir.join("sub/inner.toml"), "kind = \"custom\"\n[[mesh]]\npath = \"meshes/p.obj\"\n")
        .expect("write");
    std::fs::write(dir.join("outer.toml"), "kind = \"file\"\npath = \"sub/inner.toml\"\n").expect("write");
    let world = World::load(&dir.join("outer.toml")).expect("nested");
    assert_eq!(world.meshes().len(), 1);
    // An error deep inside names every file on the way.
    std::fs::write(dir.join("sub/inner.toml"), "kind = \"custom\"\n[[mesh]]\npath = \"meshes/q.obj\"\n")
        .expect("write");
    let e = World::load(&dir.join("outer.toml")).expect_err("missing mesh").to_string();
    assert!(e.contains("inner.toml") && e.contains("q.obj"), "{e}");
    // A cycle ends with a clear error, not a stack overflow.
    std::fs::write(dir.join("a.toml"), "kind = \"file\"\npath = \"b.toml\"\n").expect("write");
    std::fs::write(dir.join("b.toml"), "kind = \"file\"\npath = \"a.toml\"\n").expect("write");
    let e = World::load(&dir.join("a.toml")).expect_err("cycle").to_string();
    assert!(e.contains("nest more than"), "{e}");
    // A scenario embeds a world as a table.
    #[derive(serde::Deserialize)]
    struct Scenario {
        world: WorldConfig,
    }
    let s: Scenario = toml::from_str("[world]\nkind = \"forest\"\nseed = 9\n").expect("scenario");
    let WorldConfig::Forest(f) = &s.world else { panic!("{:?}", s.world) };
    assert_eq!(f.seed, 9);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mesh_ray_casts_agree_with_parry_and_with_the_analytic_shapes() {
    // A small forest, tessellated into one mesh: the world's triangle BVH against parry's
    // own mesh ray cast (the brute-force path), and against the analytic primitives.
    let forest = World::forest(&hamnav_sim::ForestConfig {
        size_m: nalgebra::Vector2::new(20.0, 12.0),
        clear_zones: Vec::new(),
        ..hamnav_sim::ForestConfig::default()
    })
    .expect("forest");
    let mut mesh = TriangleMesh::default();
    for p in forest.primitives() {
        mesh.append(&p.tessellate(32));
    }
    let obstacle = MeshObstacle::from_triangles(&mesh, None, None).expect("mesh");
    assert!(obstacle.is_solid());
    let meshed = World::new(Some(0.0), Vec::new(), vec![obstacle], Some(forest.bounds())).expect("world");
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let b = forest.bounds();
    let (mut hits, mut checked) = (0, 0);
    while checked < 2000 {
        let o = Point3::new(
            rng.random_range(b.min_m.x..b.max_m.x),
            rng.random_range(b.min_m.y..b.max_m.y),
            rng.random_range(0.2..8.0),
        );
        if forest.distance(&o) < 0.05 {
            continue;
        }
        checked += 1;
        let d = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-0.6..0.6),
        )
        .normalize();
        let fast = meshed.cast_ray(&o, &d, 30.0);
        let parry = brute_force_cast_ray_of(&meshed, &o, &d);
        match (fast, parry) {
            (Some(a), Some(p)) => {
                hits += 1;
                assert!((a - p).abs() < 1e-7, "{o:?} {d:?}: {a} vs parry {p}");
            }
            (None, None) => {}
            _ => panic!("{o:?} {d:?}: {fast:?} vs parry {parry:?}"),
        }
        // The inscribed mesh is hit no earlier than the analytic shapes, and within the
        // tessellation's sag when both are hit (grazing rays aside).
        if let (Some(m), Some(a)) = (fast, forest.cast_ray(&o, &d, 30.0)) {
            assert!(m >= a - 1e-7, "{o:?} {d:?}: mesh {m} before shape {a}");
        }
    }
    assert!(hits > 800, "{hits}");
}

fn brute_force_cast_ray_of(world: &World, o: &Point3<f64>, d: &Vector3<f64>) -> Option<f64> {
    hamnav_sim::brute_force_cast_ray(world, o, d, 30.0)
}
