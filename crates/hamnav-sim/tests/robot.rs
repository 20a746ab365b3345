//! The robot read from URDF: the paper's hexarotor from `configs/hexarotor.urdf`, the
//! composite rigid body of several links, and every bad-input case named in the error.

use hamnav_sim::{Multirotor, RobotError};
use nalgebra::{Matrix3, Vector3};

fn urdf_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/hexarotor.urdf")
}

#[test]
fn paper_hexarotor_from_the_config_urdf() {
    let robot = Multirotor::from_urdf_file(urdf_path()).unwrap();
    assert_eq!(robot.name(), "hexarotor");
    assert_eq!(robot.mass_kg(), 0.027);
    let j = Matrix3::from_diagonal(&Vector3::new(2.4e-5, 2.4e-5, 3.2e-5));
    assert!((robot.inertia_kg_m2() - j).amax() < 1e-20, "{}", robot.inertia_kg_m2());
    assert_eq!(robot.rotors().len(), 6);
    // The arm length, from the joint origins.
    assert!((robot.arm_length_m() - 0.04).abs() < 1e-15, "{}", robot.arm_length_m());
    // The collision radius bounds the rotor discs: arm 0.04 m + propeller 0.0225 m (the
    // base's collision sphere, 0.04 m, is inside), set by a rotor disc.
    assert!((robot.collision_radius_m() - 0.0625).abs() < 1e-15, "{}", robot.collision_radius_m());
    let source = robot.collision_radius_source();
    assert_eq!(source.geometry, "rotor disc");
    assert!(source.link.starts_with("rotor_"), "{source}");
    assert_eq!(source.radius_m, robot.collision_radius_m());
    for r in robot.rotors() {
        assert!((r.position_m.norm() - 0.04).abs() < 1e-15);
        assert!((r.thrust_axis.norm() - 1.0).abs() < 1e-15);
        assert_eq!(r.radius_m, Some(0.0225));
        // Tilted by 20 degrees about the arm and 10 degrees outward.
        assert!((r.thrust_axis.z - 20f64.to_radians().cos() * 10f64.to_radians().cos()).abs() < 1e-12);
        assert!(
            (r.thrust_axis.dot(&r.position_m.normalize())
                - 20f64.to_radians().cos() * 10f64.to_radians().sin())
            .abs()
                < 1e-12
        );
    }
    // Fixed-tilt rotors pointing in different directions: the six thrust axes are distinct
    // and the allocation matrix has full rank (the robot is fully actuated, B = I).
    for (i, a) in robot.rotors().iter().enumerate() {
        for b in &robot.rotors()[i + 1..] {
            assert!(a.thrust_axis.dot(&b.thrust_axis) < 0.999, "{} and {} are parallel", a.name, b.name);
        }
    }
    let cond = robot.allocation_condition_number();
    assert!(cond.is_finite() && cond < 200.0, "allocation condition number {cond}");
    assert_eq!(robot.rigid_body(), &hamnav_hamiltonian::RigidBody::paper_hexarotor());
}

#[test]
fn crazyflie_class_quadrotor_from_the_config_urdf() {
    let path = urdf_path().with_file_name("quadrotor.urdf");
    let robot = Multirotor::from_urdf_file(&path).unwrap();
    assert_eq!(robot.name(), "quadrotor");
    assert_eq!(robot.mass_kg(), 0.027);
    let j = Matrix3::from_diagonal(&Vector3::new(1.4e-5, 1.4e-5, 2.17e-5));
    assert!((robot.inertia_kg_m2() - j).amax() < 1e-20);
    assert_eq!(robot.rotors().len(), 4);
    assert!((robot.arm_length_m() - 0.046).abs() < 1e-15);
    assert!((robot.collision_radius_m() - (0.046 + 0.0231)).abs() < 1e-12);
    assert_eq!(robot.drag_torque_per_thrust_m(), 0.0251);
    // Every thrust along body z, spins alternating: under-actuated, driven by the thrusts.
    assert!(!robot.is_fully_actuated());
    assert_eq!(robot.input_dim(), 4);
    let b = robot.input_matrix();
    assert_eq!((b.nrows(), b.ncols()), (6, 4));
    let k = 0.0251;
    for (i, r) in robot.rotors().iter().enumerate() {
        assert!((r.thrust_axis - Vector3::z()).norm() < 1e-15);
        assert_eq!(r.spin, if i % 2 == 0 { 1.0 } else { -1.0 });
        // Column i: [e3; r_i x e3 - s_i k e3].
        let torque = r.position_m.cross(&Vector3::z()) - Vector3::z() * (r.spin * k);
        for row in 0..3 {
            assert_eq!(b[(row, i)], if row == 2 { 1.0 } else { 0.0 });
            assert!((b[(3 + row, i)] - torque[row]).abs() < 1e-15);
        }
    }
    // Rank 4: collective thrust and three torques are reachable, lateral forces are not.
    let sv = b.clone().svd(false, false).singular_values;
    assert!(sv.iter().all(|s| *s > 1e-3), "{sv}");
    // The true model is driven through this B.
    assert_eq!(robot.rigid_body().input_matrix(), &b);
    // The hexarotor keeps B = I.
    let hex = Multirotor::from_urdf_file(urdf_path()).unwrap();
    assert!(hex.is_fully_actuated());
    assert_eq!(hex.input_dim(), 6);
}

#[test]
fn a_rotor_spinning_about_another_axis_is_refused() {
    let text = std::fs::read_to_string(urdf_path().with_file_name("quadrotor.urdf")).unwrap().replacen(
        "<axis xyz=\"0 0 1\"/>",
        "<axis xyz=\"1 0 0\"/>",
        1,
    );
    let e = Multirotor::from_urdf_str(&text, "q.urdf").unwrap_err().to_string();
    assert!(e.contains("q.urdf") && e.contains("arm_0") && e.contains("<axis xyz>"), "{e}");
    let bad = std::fs::read_to_string(urdf_path().with_file_name("quadrotor.urdf"))
        .unwrap()
        .replace("torque_per_thrust_m=\"0.0251\"", "torque_per_thrust_m=\"-1\"");
    let e = Multirotor::from_urdf_str(&bad, "q.urdf").unwrap_err().to_string();
    assert!(e.contains("rotor_drag") && e.contains("-1"), "{e}");
}

const COMPOSITE: &str = r#"<?xml version="1.0"?>
<robot name="quad">
  <link name="body">
    <inertial>
      <origin xyz="0 0 0.01"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/>
    </inertial>
  </link>
  <link name="prop_a"><inertial><mass value="0.5"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.002"/></inertial></link>
  <link name="prop_b"><inertial><mass value="0.5"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.002"/></inertial></link>
  <link name="camera"/>
  <joint name="ja" type="fixed"><parent link="body"/><child link="prop_a"/><origin xyz="0.2 0 0.01" rpy="0 0 1.5707963267948966"/></joint>
  <joint name="jb" type="continuous"><parent link="body"/><child link="prop_b"/><origin xyz="-0.2 0 0.01"/><axis xyz="0 0 1"/></joint>
  <joint name="jc" type="fixed"><parent link="prop_b"/><child link="camera"/><origin xyz="0 0 0.05"/></joint>
</robot>"#;

#[test]
fn composite_body_uses_parallel_axes_and_measures_arms_from_the_centre_of_mass() {
    let robot = Multirotor::from_urdf_str(COMPOSITE, "composite.urdf").unwrap();
    assert_eq!(robot.mass_kg(), 2.0);
    // Every mass sits at z = 0.01, so the centre of mass is (0, 0, 0.01).
    assert!((robot.com_in_root_m() - Vector3::new(0.0, 0.0, 0.01)).amax() < 1e-15);
    // Parallel axes: two 0.5 kg rotors at x = +-0.2 add 2 * 0.5 * 0.04 to iyy and izz; prop_a
    // is yawed by 90 degrees, which swaps its (equal) ixx and iyy.
    let want = Matrix3::from_diagonal(&Vector3::new(0.01 + 0.002, 0.02 + 0.002 + 0.04, 0.03 + 0.004 + 0.04));
    assert!((robot.inertia_kg_m2() - want).amax() < 1e-15, "{}", robot.inertia_kg_m2());
    assert_eq!(robot.rotors().len(), 2);
    // No collision geometry and no propeller cylinders: the rotor centres bound the robot.
    assert!((robot.collision_radius_m() - 0.2).abs() < 1e-15);
    assert!((robot.arm_length_m() - 0.2).abs() < 1e-15);
    assert!((robot.rotors()[0].position_m - Vector3::new(0.2, 0.0, 0.0)).amax() < 1e-15);
    // Two rotors cannot produce every wrench.
    assert!(robot.allocation_condition_number().is_infinite());
}

fn err(text: &str) -> String {
    let e = Multirotor::from_urdf_str(text, "bad.urdf").unwrap_err();
    let msg = e.to_string();
    assert!(msg.starts_with("bad.urdf: "), "error does not name the file: {msg}");
    msg
}

fn hexa_with_base(base_inertial: &str) -> String {
    format!(
        r#"<robot name="h"><link name="base_link">{base_inertial}</link><link name="rotor_0"/>
        <joint name="a0" type="fixed"><parent link="base_link"/><child link="rotor_0"/><origin xyz="0.04 0 0"/></joint></robot>"#
    )
}

#[test]
fn missing_inertial_is_named() {
    let msg = err(&hexa_with_base(""));
    assert!(msg.contains("`base_link`") && msg.contains("<inertial>"), "{msg}");
    let self_closing = r#"<robot name="h"><link name="base_link"/><link name="rotor_0"/>
        <joint name="a0" type="fixed"><parent link="base_link"/><child link="rotor_0"/><origin xyz="0.04 0 0"/></joint></robot>"#;
    let e = Multirotor::from_urdf_str(self_closing, "bad.urdf").unwrap_err();
    assert!(matches!(e, RobotError::MissingInertial { .. }), "{e}");
}

#[test]
fn non_positive_mass_is_named_with_its_value() {
    for (mass, shown) in [("0", "= 0"), ("-0.5", "= -0.5")] {
        let msg = err(&hexa_with_base(&format!(
            r#"<inertial><mass value="{mass}"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>"#
        )));
        assert!(msg.contains("`base_link` <mass value>") && msg.contains(shown), "{msg}");
    }
}

#[test]
fn non_spd_inertia_is_named_with_its_values() {
    let msg = err(&hexa_with_base(
        r#"<inertial><mass value="0.027"/><inertia ixx="-2.4e-5" ixy="0" ixz="0" iyy="2.4e-5" iyz="0" izz="3.2e-5"/></inertial>"#,
    ));
    assert!(
        msg.contains("<inertia>") && msg.contains("ixx=-0.000024") && msg.contains("positive definite"),
        "{msg}"
    );
    let msg = err(&hexa_with_base(
        r#"<inertial><mass value="0.027"/><inertia ixx="1e-5" ixy="2e-5" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>"#,
    ));
    assert!(msg.contains("positive definite"), "{msg}");
}

#[test]
fn no_rotors_is_rejected() {
    let text = r#"<robot name="h"><link name="base_link"><inertial><mass value="1"/>
        <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link></robot>"#;
    let msg = err(text);
    assert!(msg.contains("no rotor links"), "{msg}");
}

#[test]
fn unparsable_and_missing_files_are_named() {
    let msg = err("<robot name=\"h\"><link name=");
    assert!(msg.contains("cannot read the URDF"), "{msg}");
    let e = Multirotor::from_urdf_file("/nonexistent/robot.urdf").unwrap_err();
    assert!(e.to_string().starts_with("/nonexistent/robot.urdf: "), "{e}");
}

#[test]
fn bad_trees_and_numbers_are_named() {
    let two_roots = r#"<robot name="h"><link name="a"><inertial><mass value="1"/>
        <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link><link name="rotor_0"/></robot>"#;
    assert!(err(two_roots).contains("one root link"));
    let unknown = r#"<robot name="h"><link name="a"/><joint name="j" type="fixed"><parent link="a"/><child link="nope"/></joint></robot>"#;
    assert!(err(unknown).contains("unknown child link `nope`"));
    let nan = hexa_with_base(
        r#"<inertial><origin xyz="nan 0 0"/><mass value="0.027"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>"#,
    );
    let msg = err(&nan);
    assert!(msg.contains("<inertial><origin xyz>") && msg.contains("finite"), "{msg}");
}

/// A body with collision shapes of every kind away from the centre of mass: the collision
/// radius is the furthest point of the furthest shape, computed here by hand.
fn with_collision(geometry: &str, origin: &str) -> String {
    format!(
        r#"<robot name="h"><link name="base_link">
        <inertial><mass value="1"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>
        <collision><origin {origin}/><geometry>{geometry}</geometry></collision></link>
        <link name="rotor_0"><visual><geometry><cylinder radius="0.01" length="0.002"/></geometry></visual></link>
        <joint name="a0" type="fixed"><parent link="base_link"/><child link="rotor_0"/><origin xyz="0.04 0 0"/></joint></robot>"#
    )
}

#[test]
fn collision_radius_bounds_every_collision_shape_and_names_it() {
    let cases = [
        // A sphere of 0.1 m at (0.3, 0, 0): 0.4.
        (r#"<sphere radius="0.1"/>"#, r#"xyz="0.3 0 0""#, "sphere", 0.4),
        // A 0.2 x 0.4 x 0.6 box at (0, 0, 1): the corner (0.1, 0.2, 1.3).
        (r#"<box size="0.2 0.4 0.6"/>"#, r#"xyz="0 0 1""#, "box", (0.01f64 + 0.04 + 1.69).sqrt()),
        // A vertical cylinder (radius 0.5, length 2) at (1, 0, 0): the rim point (1.5, 0, 1).
        (r#"<cylinder radius="0.5" length="2"/>"#, r#"xyz="1 0 0""#, "cylinder", (2.25f64 + 1.0).sqrt()),
        // The same cylinder laid along x (pitched 90 degrees): its end face's rim at (2, 0.5, 0).
        (
            r#"<cylinder radius="0.5" length="2"/>"#,
            r#"xyz="1 0 0" rpy="0 1.5707963267948966 0""#,
            "cylinder",
            (4.0f64 + 0.25).sqrt(),
        ),
        // A capsule along z (radius 0.1, length 1) at (0, 0.2, 0): end centre (0, 0.2, 0.5) + 0.1.
        (
            r#"<capsule radius="0.1" length="1"/>"#,
            r#"xyz="0 0.2 0""#,
            "capsule",
            (0.04f64 + 0.25).sqrt() + 0.1,
        ),
    ];
    for (geometry, origin, kind, want) in cases {
        let robot = Multirotor::from_urdf_str(&with_collision(geometry, origin), "c.urdf").unwrap();
        let source = robot.collision_radius_source();
        assert_eq!((source.link.as_str(), source.geometry), ("base_link", kind), "{geometry}");
        assert!(
            (robot.collision_radius_m() - want).abs() < 1e-12,
            "{geometry}: {} != {want}",
            robot.collision_radius_m()
        );
        assert!(source.to_string().contains("base_link"), "{source}");
    }
    // A small shape inside the rotor disc's reach (0.04 + 0.01): the rotor disc sets it.
    let robot =
        Multirotor::from_urdf_str(&with_collision(r#"<sphere radius="0.02"/>"#, r#"xyz="0 0 0""#), "c.urdf")
            .unwrap();
    assert_eq!(robot.collision_radius_source().geometry, "rotor disc");
    assert!((robot.collision_radius_m() - 0.05).abs() < 1e-15);
    // A mesh cannot be bounded without reading it: refused, naming the link and file.
    let msg = err(&with_collision(r#"<mesh filename="body.stl"/>"#, r#"xyz="0 0 0""#));
    assert!(msg.contains("`base_link`") && msg.contains("body.stl"), "{msg}");
    let msg = err(&with_collision(r#"<sphere radius="-1"/>"#, r#"xyz="0 0 0""#));
    assert!(msg.contains("<sphere radius>") && msg.contains("-1"), "{msg}");
}

#[test]
fn paper_hexarotor_is_the_file() {
    // The built-in URDF is the repository's configs/hexarotor.urdf (a link to the crate's file).
    let text = std::fs::read_to_string(urdf_path()).unwrap();
    assert_eq!(text, hamnav_sim::PAPER_HEXAROTOR_URDF);
    let built_in = Multirotor::paper();
    let from_file = Multirotor::from_urdf_file(urdf_path()).unwrap();
    assert_eq!(built_in.mass_kg(), from_file.mass_kg());
    assert_eq!(built_in.inertia_kg_m2(), from_file.inertia_kg_m2());
    assert_eq!(built_in.allocation_matrix(), from_file.allocation_matrix());
    assert_eq!(built_in.collision_radius_m(), from_file.collision_radius_m());
}

#[test]
fn visuals_of_the_paper_hexarotor_sit_on_the_rotors_with_their_colours() {
    use hamnav_sim::VisualGeometry;
    let robot = Multirotor::from_urdf_file(urdf_path()).unwrap();
    let visuals = robot.visuals();
    // base_link's hub and one disc per rotor.
    assert_eq!(visuals.len(), 7);
    assert_eq!(visuals[0].link, "base_link");
    assert_eq!(visuals[0].geometry, VisualGeometry::Cylinder { radius_m: 0.015, length_m: 0.01 });
    // The centre of mass is the base's origin, so the hub sits at the body origin.
    assert!(visuals[0].body_from_visual.translation.amax() < 1e-15);
    // Colours come from the robot-level materials the visuals name.
    assert_eq!(visuals[0].rgba, Some([0.6, 0.6, 0.6, 1.0]));
    for (v, r) in visuals[1..].iter().zip(robot.rotors()) {
        assert_eq!(v.link, r.name);
        assert_eq!(v.geometry, VisualGeometry::Cylinder { radius_m: 0.0225, length_m: 0.004 });
        assert_eq!(v.rgba, Some([0.2, 0.2, 0.2, 0.6]));
        // The disc is centred on the rotor and its axis is the thrust axis.
        assert!((v.body_from_visual.translation - r.position_m).amax() < 1e-15);
        assert!((v.body_from_visual.rotation.column(2) - r.thrust_axis).amax() < 1e-15);
    }
}

#[test]
fn visuals_follow_the_centre_of_mass_and_name_bad_sizes() {
    use hamnav_sim::VisualGeometry;
    // COMPOSITE's centre of mass is at z = 0.01; a visual box on prop_b (x = -0.2, z = 0.01 in
    // the root frame) with an inline colour and an offset of 0.03 along z.
    let text = COMPOSITE.replace(
        r#"<link name="prop_b">"#,
        r#"<link name="prop_b"><visual><origin xyz="0 0 0.03"/><geometry><box size="0.1 0.2 0.3"/></geometry>
           <material name="red"><color rgba="1 0 0 1"/></material></visual>"#,
    );
    let robot = Multirotor::from_urdf_str(&text, "composite.urdf").unwrap();
    let v = robot.visuals().iter().find(|v| v.link == "prop_b").unwrap();
    assert_eq!(v.geometry, VisualGeometry::Box { size_m: Vector3::new(0.1, 0.2, 0.3) });
    assert_eq!(v.rgba, Some([1.0, 0.0, 0.0, 1.0]));
    assert!((v.body_from_visual.translation - Vector3::new(-0.2, 0.0, 0.03)).amax() < 1e-15);
    let bad = text.replace(r#"size="0.1 0.2 0.3""#, r#"size="0.1 -0.2 0.3""#);
    let msg = err(&bad);
    assert!(msg.contains("link `prop_b` <visual> 0 <box size>") && msg.contains("-0.2"), "{msg}");
}

/// The former name still compiles, for one release, and names the same type.
#[test]
#[allow(deprecated)]
fn the_former_name_hexarotor_is_a_deprecated_alias() {
    let robot: hamnav_sim::Hexarotor = Multirotor::paper();
    assert_eq!(robot, hamnav_sim::Hexarotor::paper());
}
