//! Fuzz targets for the file readers users feed: world TOML files (custom, forest,
//! cluttered, file references), STL and OBJ meshes, and the URDF robot. Every input, random
//! bytes or a valid file mutated (bit flips, overwrites with nasty integers, truncations,
//! insertions, splices, numbers replaced by NaN, infinities, huge or negative values), must
//! give a usable result or an error naming the file: never a panic, a hang or a giant
//! allocation (see the harness, `hamnav-hamiltonian/tests/fuzz/mod.rs`).
//!
//! A long run: `HAMNAV_FUZZ_CASES=20000 cargo test -p hamnav-sim --test fuzz_readers` (see
//! the crate README).

#[path = "../../hamnav-hamiltonian/tests/fuzz/mod.rs"]
mod fuzz;

use std::path::{Path, PathBuf};

use fuzz::{cases, mutated, names_file, random_bytes, run, work_dir};
use hamnav_sim::{MeshObstacle, Multirotor, World, read_mesh_file};
use nalgebra::{Point3, Vector3};
use proptest::prelude::*;

fn configs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Builds a world and queries it: distances and ray casts must not panic either.
fn use_world(world: &World) -> Result<(), String> {
    let b = world.bounds();
    let center = Point3::from((b.min_m.coords + b.max_m.coords) * 0.5);
    for p in [center, Point3::new(0.5, 0.5, 1.0), b.min_m, b.max_m] {
        let d = world.distance(&p);
        if d.is_nan() {
            return Err(format!("distance at {p:?} is NaN"));
        }
        let _ = world.truncated_distance(&p, 2.0);
        for dir in [Vector3::x(), -Vector3::z(), Vector3::new(0.6, 0.0, 0.8)] {
            let _ = world.cast_ray(&p, &dir, 30.0);
        }
    }
    Ok(())
}

fn check_world(path: &Path) -> Result<(), String> {
    match World::load(path) {
        Ok(world) => use_world(&world),
        Err(e) => names_file(&e.to_string(), path),
    }
}

fn check_mesh(path: &Path) -> Result<(), String> {
    let mesh = match read_mesh_file(path) {
        Ok(mesh) => mesh,
        Err(e) => return names_file(&e.to_string(), path),
    };
    match MeshObstacle::from_triangles(&mesh, None, Some(path)) {
        Ok(obstacle) => {
            let world = World::new(None, Vec::new(), vec![obstacle], None)
                .map_err(|e| format!("a mesh obstacle makes no world: {e}"))?;
            use_world(&world)
        }
        Err(e) => names_file(&e.to_string(), path),
    }
}

fn check_urdf(path: &Path) -> Result<(), String> {
    match Multirotor::from_urdf_file(path) {
        Ok(robot) => {
            let _ = robot.allocation_condition_number();
            if !(robot.mass_kg() > 0.0 && robot.mass_kg().is_finite()) {
                return Err(format!("accepted a robot of mass {}", robot.mass_kg()));
            }
            if !(robot.collision_radius_m() > 0.0 && robot.collision_radius_m().is_finite()) {
                return Err(format!("accepted a collision radius of {}", robot.collision_radius_m()));
            }
            Ok(())
        }
        Err(e) => names_file(&e.to_string(), path),
    }
}

/// Copies the example meshes next to the inputs, so that world files find them.
fn with_meshes(dir: &Path) {
    let meshes = dir.join("meshes");
    std::fs::create_dir_all(&meshes).unwrap();
    for name in ["pyramid.obj", "pyramid.stl"] {
        std::fs::copy(configs().join("worlds/meshes").join(name), meshes.join(name)).unwrap();
    }
}

/// A small custom world with every primitive, a mesh of each kind and a file reference.
const CUSTOM: &str = r#"kind = "custom"
ground_z_m = -0.5

[bounds]
min_m = [-3.0, -3.0, -0.5]
max_m = [3.0, 3.0, 4.0]

[[primitive]]
shape = "capsule"
position_m = [1.0, 0.0, 1.0]
rpy_rad = [0.3, 0.2, 0.1]
radius_m = 0.2
length_m = 1.0

[[primitive]]
shape = "box"
position_m = [-1.0, 1.0, 1.0]
size_m = [0.5, 0.25, 2.0]

[[mesh]]
path = "meshes/pyramid.stl"
scale = 0.5
position_m = [0.0, -2.0, 0.0]
rpy_rad = [0.0, 0.0, 0.7]
solid = true

[[mesh]]
path = "meshes/pyramid.obj"
solid = false
"#;

fn world_seeds(dir: &Path) -> Vec<Vec<u8>> {
    with_meshes(dir);
    let small_forest = String::from_utf8(read(&configs().join("worlds/forest.toml")))
        .unwrap()
        .replace("[80.0, 40.0]", "[12.0, 8.0]");
    let seeds = vec![
        read(&configs().join("worlds/example-primitives.toml")),
        read(&configs().join("worlds/cluttered.toml")),
        small_forest.into_bytes(),
        CUSTOM.as_bytes().to_vec(),
        b"kind = \"file\"\npath = \"seed-1.toml\"\n".to_vec(),
    ];
    for (i, s) in seeds.iter().enumerate() {
        let path = dir.join(format!("seed-{i}.toml"));
        std::fs::write(&path, s).unwrap();
    }
    for i in 0..seeds.len() {
        let path = dir.join(format!("seed-{i}.toml"));
        World::load(&path).unwrap_or_else(|e| panic!("seed {i} does not load: {e}"));
    }
    seeds
}

#[test]
fn world_toml_mutated() {
    let dir = work_dir("world-toml");
    let seeds = world_seeds(&dir);
    run("world-toml", cases(400), &dir.join("input.toml"), mutated(seeds), check_world);
}

#[test]
fn world_toml_random_bytes() {
    let dir = work_dir("world-random");
    with_meshes(&dir);
    let strategy = prop_oneof![random_bytes(b"", 256), random_bytes(b"kind = \"custom\"\n", 512)];
    run("world-random", cases(300), &dir.join("input.toml"), strategy, check_world);
}

/// A binary STL of the ASCII pyramid, with a header that starts with `solid` (as many
/// exporters write).
fn binary_stl() -> Vec<u8> {
    let mesh = read_mesh_file(&configs().join("worlds/meshes/pyramid.stl")).unwrap();
    let mut out = b"solid pyramid (binary)".to_vec();
    out.resize(80, b' ');
    out.extend((mesh.triangles.len() as u32).to_le_bytes());
    for t in &mesh.triangles {
        out.extend([0f32; 3].iter().flat_map(|x| x.to_le_bytes()));
        for &i in t {
            let v = mesh.vertices[i as usize];
            out.extend([v.x as f32, v.y as f32, v.z as f32].iter().flat_map(|x| x.to_le_bytes()));
        }
        out.extend([0u8; 2]);
    }
    out
}

const OBJ_EXTRA: &str = "# groups, normals, texture coordinates, negative indices\n\
o cube\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n\
vt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\n\
g bottom\nf 1/1/1 4/2/1 3/3/1 2/1/1\ng top\nf 5//1 6//1 7//1 8//1\n\
f -8 -7 -3 -4\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n";

fn mesh_seeds(ext: &str) -> Vec<Vec<u8>> {
    match ext {
        "stl" => vec![read(&configs().join("worlds/meshes/pyramid.stl")), binary_stl()],
        _ => vec![read(&configs().join("worlds/meshes/pyramid.obj")), OBJ_EXTRA.as_bytes().to_vec()],
    }
}

fn mesh_target(ext: &'static str, target: &'static str) {
    let dir = work_dir(target);
    let seeds = mesh_seeds(ext);
    for s in &seeds {
        let path = dir.join(format!("seed.{ext}"));
        std::fs::write(&path, s).unwrap();
        check_mesh(&path).unwrap();
        read_mesh_file(&path).unwrap_or_else(|e| panic!("a seed does not read: {e}"));
    }
    run(target, cases(600), &dir.join(format!("input.{ext}")), mutated(seeds), check_mesh);
}

#[test]
fn stl_mutated() {
    mesh_target("stl", "stl");
}

#[test]
fn obj_mutated() {
    mesh_target("obj", "obj");
}

#[test]
fn mesh_random_bytes() {
    for (ext, target, prefix) in [
        ("stl", "random-stl", &b"solid x\n facet normal 0 0 1\n  outer loop\n"[..]),
        ("obj", "random-obj", b"v 0 0 0\n"),
    ] {
        let dir = work_dir(target);
        let strategy = prop_oneof![random_bytes(b"", 300), random_bytes(prefix, 600)];
        run(target, cases(200), &dir.join(format!("input.{ext}")), strategy, check_mesh);
    }
}

/// A minimal robot: a body and two rotors, one on a chain of joints.
const SMALL_URDF: &str = r#"<?xml version="1.0"?>
<robot name='small'>
  <link name='body'>
    <inertial>
      <origin xyz='0 0 0.01' rpy='0 0 0'/>
      <mass value='1.5'/>
      <inertia ixx='0.01' ixy='0' ixz='0' iyy='0.01' iyz='0' izz='0.02'/>
    </inertial>
  </link>
  <link name='arm'>
    <inertial><mass value='0.1'/><inertia ixx='1e-4' ixy='0' ixz='0' iyy='1e-4' iyz='0' izz='1e-4'/></inertial>
  </link>
  <link name='rotor_a'><visual><geometry><cylinder radius='0.05' length='0.01'/></geometry></visual></link>
  <link name='PROP_b'/>
  <joint name='j_arm' type='fixed'><parent link='body'/><child link='arm'/><origin xyz='0.2 0 0' rpy='0 0.1 0'/></joint>
  <joint name='j_a' type='continuous'><parent link='arm'/><child link='rotor_a'/><origin xyz='0.1 0 0'/><axis xyz='0 0 1'/></joint>
  <joint name='j_b' type='fixed'><parent link='body'/><child link='PROP_b'/><origin xyz='-0.3 0 0' rpy='0.2 0 3.14'/></joint>
</robot>
"#;

#[test]
fn urdf_mutated() {
    let dir = work_dir("urdf");
    let seeds = vec![read(&configs().join("hexarotor.urdf")), SMALL_URDF.as_bytes().to_vec()];
    for s in &seeds {
        let path = dir.join("seed.urdf");
        std::fs::write(&path, s).unwrap();
        check_urdf(&path).unwrap();
        Multirotor::from_urdf_file(&path).unwrap_or_else(|e| panic!("a seed does not read: {e}"));
    }
    run("urdf", cases(500), &dir.join("input.urdf"), mutated(seeds), check_urdf);
}

#[test]
fn urdf_random_bytes() {
    let dir = work_dir("urdf-random");
    let strategy = prop_oneof![random_bytes(b"", 256), random_bytes(b"<robot name=\"r\"><link name=\"", 512)];
    run("urdf-random", cases(200), &dir.join("input.urdf"), strategy, check_urdf);
}

// ---------------------------------------------------------------------------------------
// Regressions: the inputs the targets found, and the claims they were guarding against.

/// Reads `bytes` as the file `name` with `read` and returns the error it must give (naming
/// the file), checking that no allocation on the way came near the claimed sizes.
fn refused<T, E: std::fmt::Display>(
    name: &str,
    bytes: &[u8],
    read: impl FnOnce(&Path) -> Result<T, E>,
) -> String {
    let dir = work_dir("regressions");
    with_meshes(&dir);
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    let (result, largest) = fuzz::largest_allocation(|| read(&path));
    assert!(largest < 64 << 20, "{name}: allocated {largest} bytes at once");
    let message = match result {
        Ok(_) => panic!("{name}: accepted"),
        Err(e) => e.to_string(),
    };
    names_file(&message, &path).unwrap();
    message
}

#[test]
fn regression_obj_face_indices_out_of_range() {
    // tobj computes 2 vt + 1 and 3 vn + 2 unchecked: index 0 or a relative index before the
    // first element became usize::MAX and overflowed (a panic in debug builds, a wrapped
    // index in release ones).
    let head = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\n";
    for (face, expected) in [
        (
            "f 1/1/-5 2/1/1 3/1/1",
            "line 6: index -5 in `1/1/-5` is out of range: there are 1 normals before it",
        ),
        ("f 1/-3 2/1 3/1", "index -3 in `1/-3` is out of range: there are 1 texture coordinates before it"),
        ("f 1/0 2/1 3/1", "index 0 in `1/0` is out of range: there are 1 texture coordinates in the file"),
        ("f 1 2 9223372036854775807", "there are 3 vertices in the file"),
        ("f -9223372036854775808 2 3", "there are 3 vertices before it"),
    ] {
        let e = refused("faces.obj", format!("{head}{face}\n").as_bytes(), read_mesh_file);
        assert!(e.contains(expected), "{face}: {e}");
    }
    // Texture and normal indices are ignored when the file has none, as tobj does.
    let mesh = {
        let dir = work_dir("regressions");
        let path = dir.join("no-vt.obj");
        std::fs::write(&path, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/7 2/7 3/7\n").unwrap();
        read_mesh_file(&path).unwrap()
    };
    assert_eq!(mesh.triangles.len(), 1);
}

#[test]
fn regression_cluttered_counts_beyond_the_limits() {
    // `cross_walls = 10^18` allocated a flag per wall (a capacity overflow); a billion boxes
    // would run forever.
    for (field, value) in
        [("cross_walls", "1000000000000000000"), ("boxes", "1000000000"), ("openings_per_wall", "11")]
    {
        let text = String::from_utf8(read(&configs().join("worlds/cluttered.toml"))).unwrap();
        let text = text.lines().map(|l| {
            if l.starts_with(&format!("{field} ")) { format!("{field} = {value}") } else { l.to_string() }
        });
        let text = text.collect::<Vec<_>>().join("\n");
        let e = refused("cluttered.toml", text.as_bytes(), World::load);
        assert!(e.contains(&format!("cluttered.{field}` = {value}: must be at most")), "{e}");
    }
}

#[test]
fn regression_forest_with_too_many_trees() {
    // size_m = [1e300, 1e300]: the tree count was usize::MAX and `50 * target + 100`
    // overflowed (a panic); [1e5, 1e5] asked for 1.6e9 trees (a hang).
    for size in ["[1e300, 1e300]", "[1e5, 1e5]"] {
        let text = format!("kind = \"forest\"\nsize_m = {size}\nclear_zones = []\n");
        let e = refused("forest.toml", text.as_bytes(), World::load);
        assert!(e.contains("a forest may hold at most 100000 trees"), "{e}");
    }
}

#[test]
fn regression_forest_far_from_the_origin() {
    // Found by a long run of `world-toml` (case 11553 of 15000): origin_m = [1e308, 0.0]
    // saturated the trees' grid keys at i64::MAX and the neighbour lookup overflowed them
    // ("attempt to add with overflow").
    let dir = work_dir("regressions");
    let path = dir.join("far-forest.toml");
    let text = String::from_utf8(read(&configs().join("worlds/forest.toml"))).unwrap();
    let text = text
        .replace("[80.0, 40.0]", "[12.0, 8.0]")
        .replace("origin_m = [0.0, 0.0]", "origin_m = [1e308, 0.0]");
    assert!(text.contains("[1e308, 0.0]"));
    std::fs::write(&path, text).unwrap();
    check_world(&path).unwrap();
}

#[test]
fn regression_urdf_collision_out_of_reach() {
    // Found by a long run of `urdf` (seed 3, case 3656 of 20000): a <collision> origin at
    // xyz = "1e308 0 0" is finite, but its distance from the centre of mass overflows, and the
    // robot was accepted with an infinite collision radius.
    let text = String::from_utf8(read(&configs().join("hexarotor.urdf"))).unwrap();
    let far = text.replacen(
        "<origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>\n      <geometry><sphere",
        "<origin xyz=\"1e308 1e308 0\" rpy=\"0 0 0\"/>\n      <geometry><sphere",
        1,
    );
    assert_ne!(far, text);
    let e = refused("far.urdf", far.as_bytes(), |p| Multirotor::from_urdf_file(p));
    assert!(e.contains("link `base_link` <collision> 0 <origin xyz>") && e.contains("1e308"), "{e}");
}

#[test]
fn regression_urdf_nested_too_deep() {
    // urdf-rs builds and drops its element tree recursively: 200000 nested elements
    // overflowed the stack.
    let n = 200_000;
    let text = format!("<robot name='r'>\n{}{}</robot>\n", "<a>".repeat(n), "</a>".repeat(n));
    let e = refused("deep.urdf", text.as_bytes(), |p| Multirotor::from_urdf_file(p));
    assert!(e.contains("line 2: elements nest more than 100 deep"), "{e}");
    // Comments, declarations and quoted `>` do not count as elements.
    let ok = format!(
        "<?xml version='1.0'?>\n<!-- {} -->\n<robot name='a>b'>{}</robot>",
        "<x>".repeat(200),
        "<![CDATA[<y>]]>".repeat(200)
    );
    let e = refused("shallow.urdf", ok.as_bytes(), |p| Multirotor::from_urdf_file(p));
    assert!(!e.contains("nest"), "{e}");
}
