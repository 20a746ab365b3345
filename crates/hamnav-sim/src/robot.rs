//! The robot of section 3.2 read from a URDF file: the rigid body `M = diag(m I, J)` of the
//! true model (eq. Ham_sys_pf_nlin with `B = I`), the radius of the sphere that bounds the
//! whole robot (the paper's point robot grown to the robot's true size), and the rotor geometry
//! (for plotting and for the force/torque allocation of the fully-actuated hexarotor).
//!
//! Reading rules (documented in `configs/hexarotor.urdf`):
//! - the root link (the one that is no joint's child) is the body; the mass and inertia of
//!   every link in the tree are combined into one rigid body about the combined centre of
//!   mass (parallel-axis theorem), with the axes of the root link. Joints are taken at their
//!   zero position: propellers on `continuous` joints are still rigidly placed;
//! - every link whose name contains `rotor` or `prop` (any case) is a rotor: its frame
//!   origin is the rotor centre and its z axis the thrust direction;
//! - a rotor's propeller radius is the radius of a `<cylinder>` in the rotor link's visual or
//!   collision geometry (the disc the propeller sweeps);
//! - the collision radius is the radius of the sphere about the centre of mass that bounds
//!   every link's `<collision>` geometry (spheres, boxes, cylinders and capsules, exactly) and
//!   every rotor disc. A rotor disc of propeller radius `r_i` centred at `c_i` is bounded by
//!   `|c_i| + r_i` (the sphere of radius `r_i` about the hub holds the disc whatever its tilt
//!   or blade flapping; for the tilted discs of `configs/hexarotor.urdf` the furthest disc point
//!   is 0.0623 m, the bound 0.0625 m). A rotor without a cylinder counts as its centre. Mesh
//!   collision geometry is refused (it cannot be bounded without reading the mesh).
//!   [`Multirotor::collision_radius_source`] names the geometry that sets the radius;
//! - a rotor on a `continuous` joint spins about its joint `<axis>`: an axis along `+z` of the
//!   rotor frame is counter-clockwise about the thrust axis, `-z` clockwise (any other axis
//!   is refused). Its propeller drag torque on the body is `-s k T a` for spin sign `s`,
//!   thrust `T` along axis `a`, with the torque-to-thrust ratio `k` (m) of the robot-level
//!   element `<rotor_drag torque_per_thrust_m="..."/>` (0 when absent; urdf-rs ignores the
//!   element, it is read from the text). Rotors on `fixed` joints have no drag torque;
//! - the input of the true model ([`Multirotor::input_matrix`]): the 6-D body wrench (`B = I`,
//!   the paper's hexarotor) when the rotors span every wrench, otherwise the rotor thrusts
//!   in N, with `B` the rotor map ([`Multirotor::allocation_matrix`]): `6 x 4` for a quadrotor
//!   (under-actuated: every thrust along body z).

use std::path::{Path, PathBuf};

use hamnav_hamiltonian::{HamiltonianModel, RigidBody, STANDARD_GRAVITY_M_S2};
use hamnav_lie::Pose;
use nalgebra::{Matrix3, Rotation3, Vector3};

/// An error reading a robot description; each names the file and the offending element.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RobotError {
    /// The file could not be read or is not valid URDF XML.
    #[error("{file}: cannot read the URDF: {reason}")]
    Unreadable {
        /// The file.
        file: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The link/joint tree is not a single tree.
    #[error("{file}: {what}")]
    Structure {
        /// The file.
        file: PathBuf,
        /// What is wrong with the tree.
        what: String,
    },
    /// The root link carries no `<inertial>` element.
    #[error(
        "{file}: root link `{link}` has no <inertial> element; it must carry the robot's mass and inertia"
    )]
    MissingInertial {
        /// The file.
        file: PathBuf,
        /// The root link's name.
        link: String,
    },
    /// A number in the file is out of its domain.
    #[error("{file}: {field} = {value}: {reason}")]
    InvalidValue {
        /// The file.
        file: PathBuf,
        /// Which element and attribute, e.g. ``link `base_link` <mass value>``.
        field: String,
        /// The offending value.
        value: String,
        /// What it must satisfy.
        reason: &'static str,
    },
    /// A collision element is a mesh, which the bounding sphere cannot bound.
    #[error(
        "{file}: link `{link}` has a <mesh> collision geometry ({filename}); the collision radius needs \
         primitive collision shapes (sphere, box, cylinder, capsule)"
    )]
    MeshCollision {
        /// The file.
        file: PathBuf,
        /// The link.
        link: String,
        /// The mesh file named.
        filename: String,
    },
    /// No link is a rotor.
    #[error("{file}: no rotor links: a hexarotor needs links whose names contain `rotor` or `prop`")]
    NoRotors {
        /// The file.
        file: PathBuf,
    },
}

/// One rotor of the robot, in the body frame (origin at the centre of mass).
#[derive(Clone, Debug, PartialEq)]
pub struct Rotor {
    /// The rotor link's name.
    pub name: String,
    /// The rotor centre in the body frame, metres from the centre of mass.
    pub position_m: Vector3<f64>,
    /// The unit thrust direction (the rotor frame's z axis) in the body frame.
    pub thrust_axis: Vector3<f64>,
    /// The propeller radius in metres, when the rotor link has a cylinder visual or collision.
    pub radius_m: Option<f64>,
    /// The spin about the thrust axis: `1` counter-clockwise, `-1` clockwise, `0` not
    /// declared (a `fixed` joint: no drag torque).
    pub spin: f64,
}

/// Which geometry sets the collision radius: the element of the robot whose bounding distance
/// from the centre of mass is largest.
#[derive(Clone, Debug, PartialEq)]
pub struct CollisionRadiusSource {
    /// The link the geometry belongs to.
    pub link: String,
    /// `"rotor disc"`, or the `<collision>` shape: `"sphere"`, `"box"`, `"cylinder"`,
    /// `"capsule"`.
    pub geometry: &'static str,
    /// The bounding distance of that geometry from the centre of mass (the collision radius), m.
    pub radius_m: f64,
}

impl std::fmt::Display for CollisionRadiusSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} of link `{}` ({:.4} m from the centre of mass)",
            self.geometry, self.link, self.radius_m
        )
    }
}

/// The shape of a URDF `<visual>` (sizes as in URDF: a box's full edge lengths, a cylinder's
/// or capsule's radius and length along its local z axis).
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum VisualGeometry {
    /// A ball.
    Sphere {
        /// Radius, m.
        radius_m: f64,
    },
    /// A box.
    Box {
        /// Full edge lengths along the local x, y, z axes, m.
        size_m: Vector3<f64>,
    },
    /// A cylinder along the local z axis.
    Cylinder {
        /// Radius, m.
        radius_m: f64,
        /// Length, m.
        length_m: f64,
    },
    /// A capsule along the local z axis (`length_m` between the centres of its end caps).
    Capsule {
        /// Radius, m.
        radius_m: f64,
        /// Length of the inner segment, m.
        length_m: f64,
    },
    /// A mesh file, as named in the URDF (not read here).
    Mesh {
        /// The `filename` attribute.
        filename: String,
        /// The `scale` attribute (1 when absent).
        scale: Vector3<f64>,
    },
}

/// One `<visual>` element of the URDF placed in the body frame (origin at the centre of mass,
/// axes of the root link), with its material's colour: what a viewer draws for the robot
/// (the Foxglove log's `/robot/model`). Visuals play no part in the dynamics.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct Visual {
    /// The link the visual belongs to.
    pub link: String,
    /// The visual's frame in the body frame (`body_from_visual`).
    pub body_from_visual: Pose,
    /// Its shape.
    pub geometry: VisualGeometry,
    /// The material's colour (red, green, blue, alpha in [0, 1]): the visual's own
    /// `<material><color>`, else the robot-level `<material>` of that name; none when neither
    /// gives one.
    pub rgba: Option<[f64; 4]>,
}

/// A multirotor read from URDF: the true rigid-body model, its rotors and collision radius.
#[derive(Clone, Debug, PartialEq)]
pub struct Multirotor {
    name: String,
    body: RigidBody,
    rotors: Vec<Rotor>,
    drag_torque_per_thrust_m: f64,
    arm_length_m: f64,
    collision: CollisionRadiusSource,
    com_in_root_m: Vector3<f64>,
    visuals: Vec<Visual>,
}

/// The URDF of the paper's hexarotor (section 3.2), built into the crate: the file
/// `robots/hexarotor.urdf` of hamnav-sim (`configs/hexarotor.urdf` of the repository links to it).
pub const PAPER_HEXAROTOR_URDF: &str = include_str!("../robots/hexarotor.urdf");

impl Multirotor {
    /// The paper's hexarotor from the built-in [`PAPER_HEXAROTOR_URDF`]: no file needed.
    pub fn paper() -> Self {
        // The built-in file is checked by the tests (`paper_hexarotor_is_the_file`), so this
        // cannot fail at run time.
        #[allow(clippy::expect_used)]
        Self::from_urdf_str(PAPER_HEXAROTOR_URDF, "hamnav-sim/robots/hexarotor.urdf (built in)")
            .expect("the built-in hexarotor URDF is valid")
    }

    /// Reads a robot from a URDF file (standard gravity).
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Self, RobotError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|e| RobotError::Unreadable { file: path.to_path_buf(), reason: e.to_string() })?;
        Self::from_urdf_str(&text, path)
    }

    /// Reads a robot from URDF text; `file` is only used to name the source in errors.
    pub fn from_urdf_str(text: &str, file: impl AsRef<Path>) -> Result<Self, RobotError> {
        let file = file.as_ref().to_path_buf();
        if let Err(line) = check_xml_depth(text, MAX_XML_DEPTH) {
            return Err(RobotError::Unreadable {
                file,
                reason: format!("line {line}: elements nest more than {MAX_XML_DEPTH} deep"),
            });
        }
        let robot = urdf_rs::read_from_string(text)
            .map_err(|e| RobotError::Unreadable { file: file.clone(), reason: e.to_string() })?;
        build(&robot, text, file)
    }

    /// The robot's name (the `<robot name>` attribute).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The true model `M = diag(m I, J)`, `U = m g z`, with [`Self::input_matrix`] as `B`.
    pub fn rigid_body(&self) -> &RigidBody {
        &self.body
    }

    /// Total mass in kg.
    pub fn mass_kg(&self) -> f64 {
        self.body.mass_kg()
    }

    /// Inertia about the centre of mass in the body frame, kg m^2.
    pub fn inertia_kg_m2(&self) -> &Matrix3<f64> {
        self.body.inertia_kg_m2()
    }

    /// The rotors, in file order.
    pub fn rotors(&self) -> &[Rotor] {
        &self.rotors
    }

    /// The arm length: the largest distance from the centre of mass to a rotor centre (m).
    pub fn arm_length_m(&self) -> f64 {
        self.arm_length_m
    }

    /// The radius of the sphere about the centre of mass used for collision checks (m): it
    /// bounds every collision geometry and every rotor disc (see the module docs).
    pub fn collision_radius_m(&self) -> f64 {
        self.collision.radius_m
    }

    /// The geometry that sets [`Self::collision_radius_m`].
    pub fn collision_radius_source(&self) -> &CollisionRadiusSource {
        &self.collision
    }

    /// The centre of mass in the root link's frame (m).
    pub fn com_in_root_m(&self) -> &Vector3<f64> {
        &self.com_in_root_m
    }

    /// Every `<visual>` of the links attached to the root, in the body frame (for drawing the
    /// robot; file order).
    pub fn visuals(&self) -> &[Visual] {
        &self.visuals
    }

    /// The torque-to-thrust ratio `k` of the propellers' drag torque, m (0 when the file
    /// declares none).
    pub fn drag_torque_per_thrust_m(&self) -> f64 {
        self.drag_torque_per_thrust_m
    }

    /// Whether the rotors span every body wrench (the allocation matrix has rank 6): the
    /// robot is then driven by the wrench, `B = I`.
    pub fn is_fully_actuated(&self) -> bool {
        self.allocation_condition_number().is_finite()
    }

    /// The input matrix `B` of the true model: `B = I` (6 inputs, the body wrench) for a
    /// fully-actuated robot, the rotor map [`Self::allocation_matrix`] (one input per rotor,
    /// its thrust in N) otherwise.
    pub fn input_matrix(&self) -> nalgebra::OMatrix<f64, nalgebra::U6, nalgebra::Dyn> {
        input_matrix_of(&self.rotors, self.drag_torque_per_thrust_m)
    }

    /// The number of inputs of the true model (the columns of [`Self::input_matrix`]).
    pub fn input_dim(&self) -> usize {
        self.body.input_dim()
    }

    /// The map from rotor thrusts (N, one column per rotor) to the body wrench
    /// `[force, torque]`: column `i` is `[a_i, r_i x a_i - s_i k a_i]` for thrust axis `a_i`
    /// at `r_i`, spin `s_i` and drag ratio `k` (the drag term is 0 for rotors without a
    /// declared spin). Full rank means the rotors can produce any wrench (full actuation, as
    /// `B = I` of the paper assumes).
    pub fn allocation_matrix(&self) -> nalgebra::DMatrix<f64> {
        allocation_of(&self.rotors, self.drag_torque_per_thrust_m)
    }

    /// The condition number (largest over smallest singular value) of
    /// [`Self::allocation_matrix`]; infinite when the rotors cannot produce every wrench.
    pub fn allocation_condition_number(&self) -> f64 {
        let a = self.allocation_matrix();
        if a.ncols() < 6 {
            return f64::INFINITY;
        }
        let s = a.svd(false, false).singular_values;
        let max = s.iter().copied().fold(0.0, f64::max);
        let min = s.iter().copied().fold(f64::INFINITY, f64::min);
        if min > 0.0 { max / min } else { f64::INFINITY }
    }
}

/// The rotor map of [`Multirotor::allocation_matrix`].
fn allocation_of(rotors: &[Rotor], drag_m: f64) -> nalgebra::DMatrix<f64> {
    let mut a = nalgebra::DMatrix::zeros(6, rotors.len());
    for (i, r) in rotors.iter().enumerate() {
        let m = r.position_m.cross(&r.thrust_axis) - r.thrust_axis * (r.spin * drag_m);
        for k in 0..3 {
            a[(k, i)] = r.thrust_axis[k];
            a[(3 + k, i)] = m[k];
        }
    }
    a
}

/// The input matrix of [`Multirotor::input_matrix`].
fn input_matrix_of(rotors: &[Rotor], drag_m: f64) -> nalgebra::OMatrix<f64, nalgebra::U6, nalgebra::Dyn> {
    use nalgebra::{Dyn, OMatrix, U6};
    let a = allocation_of(rotors, drag_m);
    let full = a.ncols() >= 6 && a.clone().svd(false, false).singular_values.iter().all(|s| *s > 1e-9);
    if full {
        OMatrix::<f64, U6, Dyn>::identity_generic(U6, Dyn(6))
    } else {
        OMatrix::<f64, U6, Dyn>::from_fn_generic(U6, Dyn(a.ncols()), |i, j| a[(i, j)])
    }
}

/// The `torque_per_thrust_m` attribute of a robot-level `<rotor_drag>` element (0 when
/// absent).
fn rotor_drag_from_text(text: &str, file: &Path) -> Result<f64, RobotError> {
    let Some(pos) = text.find("<rotor_drag") else { return Ok(0.0) };
    let rest = &text[pos..];
    let tag = &rest[..rest.find('>').unwrap_or(rest.len())];
    let invalid = |value: String| RobotError::InvalidValue {
        file: file.to_path_buf(),
        field: "<rotor_drag torque_per_thrust_m>".into(),
        value,
        reason: "must be a finite, non-negative number of metres",
    };
    let Some(a) = tag.find("torque_per_thrust_m=") else { return Err(invalid("missing".into())) };
    let v = &tag[a + "torque_per_thrust_m=".len()..];
    let quote = v.chars().next().unwrap_or('"');
    let v = v.trim_start_matches(quote);
    let v = &v[..v.find(quote).unwrap_or(v.len())];
    match v.trim().parse::<f64>() {
        Ok(k) if k.is_finite() && k >= 0.0 => Ok(k),
        _ => Err(invalid(v.to_string())),
    }
}

/// The deepest nesting of XML elements read. urdf-rs builds (and drops) an element tree
/// recursively, so a file of a million nested elements would overflow the stack; a URDF
/// nests a few levels deep.
const MAX_XML_DEPTH: usize = 100;

/// Checks that the elements of an XML text nest at most `limit` deep (comments, CDATA,
/// processing instructions and declarations skipped; quoted attribute values may hold
/// `>`); the error is the line of the first element too deep.
fn check_xml_depth(text: &str, limit: usize) -> Result<(), usize> {
    let b = text.as_bytes();
    let find =
        |from: usize, what: &[u8]| b[from..].windows(what.len()).position(|w| w == what).map(|p| from + p);
    let mut depth = 0usize;
    let mut i = 0;
    while let Some(p) = b[i..].iter().position(|&c| c == b'<') {
        let start = i + p;
        let rest = &b[start..];
        let skip_to = |end: &[u8]| find(start, end).map(|e| e + end.len());
        let next = if rest.starts_with(b"<!--") {
            skip_to(b"-->")
        } else if rest.starts_with(b"<![CDATA[") {
            skip_to(b"]]>")
        } else if rest.starts_with(b"<?") {
            skip_to(b"?>")
        } else if rest.starts_with(b"<!") {
            skip_to(b">")
        } else if rest.starts_with(b"</") {
            depth = depth.saturating_sub(1);
            skip_to(b">")
        } else {
            // A start tag: up to its `>`, outside quoted attribute values.
            let mut quote = None;
            let mut j = start + 1;
            while j < b.len() {
                match (quote, b[j]) {
                    (Some(q), c) if c == q => quote = None,
                    (None, c @ (b'"' | b'\'')) => quote = Some(c),
                    (None, b'>') => break,
                    _ => {}
                }
                j += 1;
            }
            if j < b.len() && b[j - 1] != b'/' {
                depth += 1;
                if depth > limit {
                    return Err(1 + b[..start].iter().filter(|&&c| c == b'\n').count());
                }
            }
            Some(j + 1)
        };
        match next {
            Some(n) if n < b.len() => i = n,
            _ => break,
        }
    }
    Ok(())
}

/// A link's pose in the root frame.
#[derive(Clone, Copy)]
struct Frame {
    rotation: Matrix3<f64>,
    translation: Vector3<f64>,
}

fn rpy_rotation(rpy: &[f64; 3]) -> Matrix3<f64> {
    Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).into_inner()
}

fn finite3(file: &Path, field: String, v: &[f64; 3]) -> Result<Vector3<f64>, RobotError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(Vector3::new(v[0], v[1], v[2]))
    } else {
        Err(RobotError::InvalidValue {
            file: file.to_path_buf(),
            field,
            value: format!("{v:?}"),
            reason: "must be finite",
        })
    }
}

/// Whether the raw text has an `<inertial>` element inside the link named `name` (urdf-rs
/// fills a missing one with zeros, so the XML itself is checked).
fn link_has_inertial(text: &str, name: &str) -> bool {
    let needles = [format!("name=\"{name}\""), format!("name='{name}'")];
    let mut from = 0;
    while let Some(pos) = text[from..].find("<link") {
        let start = from + pos;
        let rest = &text[start..];
        let tag_end = rest.find('>').unwrap_or(rest.len());
        let tag = &rest[..tag_end];
        if needles.iter().any(|n| tag.contains(n.as_str())) {
            if tag.ends_with('/') {
                return false;
            }
            let body_end = rest.find("</link>").unwrap_or(rest.len());
            return rest[..body_end].contains("<inertial");
        }
        from = start + 5;
    }
    false
}

fn build(robot: &urdf_rs::Robot, text: &str, file: PathBuf) -> Result<Multirotor, RobotError> {
    if robot.links.is_empty() {
        return Err(RobotError::Structure { file, what: "the robot has no links".into() });
    }
    let index_of = |name: &str| robot.links.iter().position(|l| l.name == name);
    let mut parent_joint: Vec<Option<usize>> = vec![None; robot.links.len()];
    for (j, joint) in robot.joints.iter().enumerate() {
        let Some(child) = index_of(&joint.child.link) else {
            return Err(RobotError::Structure {
                file,
                what: format!("joint `{}` names an unknown child link `{}`", joint.name, joint.child.link),
            });
        };
        if index_of(&joint.parent.link).is_none() {
            return Err(RobotError::Structure {
                file,
                what: format!("joint `{}` names an unknown parent link `{}`", joint.name, joint.parent.link),
            });
        }
        if parent_joint[child].is_some() {
            return Err(RobotError::Structure {
                file,
                what: format!("link `{}` is the child of more than one joint", joint.child.link),
            });
        }
        parent_joint[child] = Some(j);
    }
    let roots: Vec<usize> = (0..robot.links.len()).filter(|&i| parent_joint[i].is_none()).collect();
    if roots.len() != 1 {
        let names: Vec<&str> = roots.iter().map(|&i| robot.links[i].name.as_str()).collect();
        return Err(RobotError::Structure {
            file,
            what: format!("expected one root link, found {}: {names:?}", roots.len()),
        });
    }
    let root = roots[0];

    // Pose of every link in the root frame, following parent joints (with a cycle guard).
    let mut frames: Vec<Option<Frame>> = vec![None; robot.links.len()];
    frames[root] = Some(Frame { rotation: Matrix3::identity(), translation: Vector3::zeros() });
    for start in 0..robot.links.len() {
        let mut chain = Vec::new();
        let mut cur = start;
        while frames[cur].is_none() {
            if chain.len() > robot.links.len() {
                return Err(RobotError::Structure {
                    file,
                    what: format!("the joints around link `{}` form a cycle", robot.links[start].name),
                });
            }
            let Some(j) = parent_joint[cur] else { break };
            chain.push((cur, j));
            cur = index_of(&robot.joints[j].parent.link).unwrap_or(root);
        }
        for &(link, j) in chain.iter().rev() {
            let joint = &robot.joints[j];
            let parent = index_of(&joint.parent.link).unwrap_or(root);
            let Some(pf) = frames[parent] else { continue };
            let xyz = finite3(&file, format!("joint `{}` <origin xyz>", joint.name), &joint.origin.xyz)?;
            let rpy = finite3(&file, format!("joint `{}` <origin rpy>", joint.name), &joint.origin.rpy)?;
            let r = rpy_rotation(&[rpy.x, rpy.y, rpy.z]);
            frames[link] =
                Some(Frame { rotation: pf.rotation * r, translation: pf.translation + pf.rotation * xyz });
        }
    }

    // Composite mass, centre of mass and inertia in the root frame.
    let root_link = &robot.links[root];
    if !link_has_inertial(text, &root_link.name) {
        return Err(RobotError::MissingInertial { file, link: root_link.name.clone() });
    }
    let mut parts = Vec::new();
    let mut total_mass = 0.0;
    let mut moment = Vector3::zeros();
    for (i, link) in robot.links.iter().enumerate() {
        let Some(frame) = frames[i] else { continue };
        let inertial = &link.inertial;
        let m = inertial.mass.value;
        if !m.is_finite() || m < 0.0 {
            return Err(RobotError::InvalidValue {
                file,
                field: format!("link `{}` <mass value>", link.name),
                value: format!("{m}"),
                reason: "must be finite and not negative",
            });
        }
        if i == root && m <= 0.0 {
            return Err(RobotError::InvalidValue {
                file,
                field: format!("link `{}` <mass value>", link.name),
                value: format!("{m}"),
                reason: "the root link's mass must be positive",
            });
        }
        let ine = &inertial.inertia;
        let j = Matrix3::new(
            ine.ixx, ine.ixy, ine.ixz, //
            ine.ixy, ine.iyy, ine.iyz, //
            ine.ixz, ine.iyz, ine.izz,
        );
        let field = || format!("link `{}` <inertia>", link.name);
        let value = || {
            format!(
                "ixx={} ixy={} ixz={} iyy={} iyz={} izz={}",
                ine.ixx, ine.ixy, ine.ixz, ine.iyy, ine.iyz, ine.izz
            )
        };
        if !j.iter().all(|x| x.is_finite()) {
            return Err(RobotError::InvalidValue {
                file,
                field: field(),
                value: value(),
                reason: "must be finite",
            });
        }
        if m > 0.0 && j.cholesky().is_none() {
            return Err(RobotError::InvalidValue {
                file,
                field: field(),
                value: value(),
                reason: "must be symmetric positive definite",
            });
        }
        let xyz =
            finite3(&file, format!("link `{}` <inertial><origin xyz>", link.name), &inertial.origin.xyz)?;
        let rpy =
            finite3(&file, format!("link `{}` <inertial><origin rpy>", link.name), &inertial.origin.rpy)?;
        let r_in = frame.rotation * rpy_rotation(&[rpy.x, rpy.y, rpy.z]);
        let c = frame.translation + frame.rotation * xyz;
        total_mass += m;
        moment += c * m;
        parts.push((m, c, r_in * j * r_in.transpose()));
    }
    let com = moment / total_mass;
    let mut inertia = Matrix3::zeros();
    for (m, c, j) in &parts {
        let d = c - com;
        inertia += j + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * *m;
    }
    // Symmetrize away the rounding of the sums so the SPD check sees the true matrix.
    let inertia = (inertia + inertia.transpose()) * 0.5;
    let body =
        RigidBody::new(total_mass, inertia, STANDARD_GRAVITY_M_S2).map_err(|e| RobotError::InvalidValue {
            file: file.clone(),
            field: "combined inertia of all links about the centre of mass".into(),
            value: format!("{:?}", inertia.as_slice()),
            reason: match e {
                hamnav_hamiltonian::ModelError::InvalidParameter { reason, .. } => reason,
                _ => "invalid rigid body",
            },
        })?;

    // Rotors.
    let mut rotors = Vec::new();
    for (i, link) in robot.links.iter().enumerate() {
        let lower = link.name.to_ascii_lowercase();
        if !(lower.contains("rotor") || lower.contains("prop")) {
            continue;
        }
        let Some(frame) = frames[i] else { continue };
        let radius_m = link
            .visual
            .iter()
            .map(|v| &v.geometry)
            .chain(link.collision.iter().map(|c| &c.geometry))
            .find_map(|g| match g {
                urdf_rs::Geometry::Cylinder { radius, .. } if radius.is_finite() && *radius > 0.0 => {
                    Some(*radius)
                }
                _ => None,
            });
        let joint = parent_joint[i].map(|j| &robot.joints[j]);
        let spin = match joint {
            Some(j) if matches!(j.joint_type, urdf_rs::JointType::Continuous) => {
                let axis = finite3(&file, format!("joint `{}` <axis xyz>", j.name), &j.axis.xyz)?;
                let n = axis.norm();
                if n > 0.0 && (axis.x.abs() + axis.y.abs()) <= 1e-9 * n {
                    axis.z.signum()
                } else {
                    return Err(RobotError::InvalidValue {
                        file,
                        field: format!("joint `{}` <axis xyz>", j.name),
                        value: format!("{:?}", j.axis.xyz.0),
                        reason: "a rotor's continuous joint must spin about its z axis (0 0 1 or 0 0 -1)",
                    });
                }
            }
            _ => 0.0,
        };
        rotors.push(Rotor {
            name: link.name.clone(),
            position_m: frame.translation - com,
            thrust_axis: frame.rotation.column(2).into_owned(),
            radius_m,
            spin,
        });
    }
    if rotors.is_empty() {
        return Err(RobotError::NoRotors { file });
    }
    let arm_length_m = rotors.iter().map(|r| r.position_m.norm()).fold(0.0, f64::max);
    if arm_length_m <= 0.0 {
        return Err(RobotError::InvalidValue {
            file,
            field: "rotor joint origins (arm length)".into(),
            value: "0".into(),
            reason: "at least one rotor must be away from the centre of mass",
        });
    }
    let collision = bounding_sphere(robot, &frames, &com, &rotors, &file)?;
    let visuals = visuals(robot, &frames, &com, &file)?;
    let drag_torque_per_thrust_m = rotor_drag_from_text(text, &file)?;
    let body = body.with_input_matrix(input_matrix_of(&rotors, drag_torque_per_thrust_m)).map_err(|e| {
        RobotError::InvalidValue {
            file: file.clone(),
            field: "the rotors' input matrix".into(),
            value: e.to_string(),
            reason: "must be finite with 1 to 64 rotors",
        }
    })?;
    Ok(Multirotor {
        name: robot.name.clone(),
        body,
        rotors,
        drag_torque_per_thrust_m,
        arm_length_m,
        collision,
        com_in_root_m: com,
        visuals,
    })
}

/// The links' `<visual>` elements in the body frame (origin at `com`), with their colours.
fn visuals(
    robot: &urdf_rs::Robot,
    frames: &[Option<Frame>],
    com: &Vector3<f64>,
    file: &Path,
) -> Result<Vec<Visual>, RobotError> {
    let mut out = Vec::new();
    for (i, link) in robot.links.iter().enumerate() {
        let Some(frame) = frames[i] else { continue };
        for (k, v) in link.visual.iter().enumerate() {
            let field = |what: &str| format!("link `{}` <visual> {k} {what}", link.name);
            let xyz = finite3(file, field("<origin xyz>"), &v.origin.xyz)?;
            let rpy = finite3(file, field("<origin rpy>"), &v.origin.rpy)?;
            let positive = |what: &str, x: f64| {
                if x.is_finite() && x > 0.0 {
                    Ok(x)
                } else {
                    Err(RobotError::InvalidValue {
                        file: file.to_path_buf(),
                        field: field(what),
                        value: format!("{x}"),
                        reason: "must be finite and > 0",
                    })
                }
            };
            let geometry = match &v.geometry {
                urdf_rs::Geometry::Sphere { radius } => {
                    VisualGeometry::Sphere { radius_m: positive("<sphere radius>", *radius)? }
                }
                urdf_rs::Geometry::Box { size } => {
                    let s = finite3(file, field("<box size>"), size)?;
                    for x in s.iter() {
                        positive("<box size>", *x)?;
                    }
                    VisualGeometry::Box { size_m: s }
                }
                urdf_rs::Geometry::Cylinder { radius, length } => VisualGeometry::Cylinder {
                    radius_m: positive("<cylinder radius>", *radius)?,
                    length_m: positive("<cylinder length>", *length)?,
                },
                urdf_rs::Geometry::Capsule { radius, length } => VisualGeometry::Capsule {
                    radius_m: positive("<capsule radius>", *radius)?,
                    length_m: positive("<capsule length>", *length)?,
                },
                urdf_rs::Geometry::Mesh { filename, scale } => VisualGeometry::Mesh {
                    filename: filename.clone(),
                    scale: match scale {
                        Some(s) => finite3(file, field("<mesh scale>"), s)?,
                        None => Vector3::repeat(1.0),
                    },
                },
            };
            let color_of = |m: &urdf_rs::Material| m.color.as_ref().map(|c| c.rgba.0);
            let rgba = v.material.as_ref().and_then(|m| {
                color_of(m).or_else(|| robot.materials.iter().find(|g| g.name == m.name).and_then(color_of))
            });
            let rotation = frame.rotation * rpy_rotation(&[rpy.x, rpy.y, rpy.z]);
            out.push(Visual {
                link: link.name.clone(),
                body_from_visual: Pose::new(rotation, frame.translation + frame.rotation * xyz - com),
                geometry,
                rgba: rgba.filter(|c| c.iter().all(|x| x.is_finite())),
            });
        }
    }
    Ok(out)
}

/// The furthest distance from the origin of a circle of radius `r` centred at `c` in the plane
/// normal to the unit vector `a`: `sqrt((c.a)^2 + (|c - (c.a) a| + r)^2)`.
fn circle_reach(c: &Vector3<f64>, a: &Vector3<f64>, r: f64) -> f64 {
    let along = c.dot(a);
    let across = (c - a * along).norm();
    (along * along + (across + r).powi(2)).sqrt()
}

/// The collision radius and its source: the largest bounding distance from the centre of mass
/// over every link's `<collision>` elements and every rotor disc (first found wins ties).
fn bounding_sphere(
    robot: &urdf_rs::Robot,
    frames: &[Option<Frame>],
    com: &Vector3<f64>,
    rotors: &[Rotor],
    file: &Path,
) -> Result<CollisionRadiusSource, RobotError> {
    let mut best = CollisionRadiusSource { link: String::new(), geometry: "rotor disc", radius_m: 0.0 };
    let mut consider = |link: &str, geometry: &'static str, reach: f64| {
        if reach > best.radius_m {
            best = CollisionRadiusSource { link: link.to_string(), geometry, radius_m: reach };
        }
    };
    for (i, link) in robot.links.iter().enumerate() {
        let Some(frame) = frames[i] else { continue };
        for (k, c) in link.collision.iter().enumerate() {
            let field = |what: &str| format!("link `{}` <collision> {k} {what}", link.name);
            let xyz = finite3(file, field("<origin xyz>"), &c.origin.xyz)?;
            let rpy = finite3(file, field("<origin rpy>"), &c.origin.rpy)?;
            let rot = frame.rotation * rpy_rotation(&[rpy.x, rpy.y, rpy.z]);
            let centre = frame.translation + frame.rotation * xyz - com;
            let axis = rot.column(2).into_owned();
            let dims = |what: &str, v: &[f64]| {
                if v.iter().all(|x| x.is_finite() && *x >= 0.0) {
                    Ok(())
                } else {
                    Err(RobotError::InvalidValue {
                        file: file.to_path_buf(),
                        field: field(what),
                        value: format!("{v:?}"),
                        reason: "must be finite and not negative",
                    })
                }
            };
            let (geometry, reach) = match &c.geometry {
                urdf_rs::Geometry::Sphere { radius } => {
                    dims("<sphere radius>", &[*radius])?;
                    ("sphere", centre.norm() + radius)
                }
                urdf_rs::Geometry::Box { size } => {
                    dims("<box size>", &size.0)?;
                    let half = Vector3::new(size[0], size[1], size[2]) * 0.5;
                    let mut reach: f64 = 0.0;
                    for corner in 0..8 {
                        let s = |bit: usize| if corner & (1 << bit) == 0 { -1.0 } else { 1.0 };
                        let local = Vector3::new(s(0) * half.x, s(1) * half.y, s(2) * half.z);
                        reach = reach.max((centre + rot * local).norm());
                    }
                    ("box", reach)
                }
                urdf_rs::Geometry::Cylinder { radius, length } => {
                    dims("<cylinder radius length>", &[*radius, *length])?;
                    let h = axis * (length * 0.5);
                    let reach = circle_reach(&(centre + h), &axis, *radius).max(circle_reach(
                        &(centre - h),
                        &axis,
                        *radius,
                    ));
                    ("cylinder", reach)
                }
                urdf_rs::Geometry::Capsule { radius, length } => {
                    dims("<capsule radius length>", &[*radius, *length])?;
                    let h = axis * (length * 0.5);
                    ("capsule", (centre + h).norm().max((centre - h).norm()) + radius)
                }
                urdf_rs::Geometry::Mesh { filename, .. } => {
                    return Err(RobotError::MeshCollision {
                        file: file.to_path_buf(),
                        link: link.name.clone(),
                        filename: filename.clone(),
                    });
                }
            };
            // Finite inputs can still overflow (an origin at 1e308 m): no finite sphere bounds it.
            if !reach.is_finite() {
                return Err(RobotError::InvalidValue {
                    file: file.to_path_buf(),
                    field: field("<origin xyz>"),
                    value: format!("{:?}", [xyz.x, xyz.y, xyz.z]),
                    reason: "puts the shape further from the centre of mass than a finite radius reaches",
                });
            }
            consider(&link.name, geometry, reach);
        }
    }
    for r in rotors {
        let reach = r.position_m.norm() + r.radius_m.unwrap_or(0.0);
        if !reach.is_finite() {
            return Err(RobotError::InvalidValue {
                file: file.to_path_buf(),
                field: format!("rotor `{}` position", r.name),
                value: format!("{:?}", r.position_m.as_slice()),
                reason: "puts the rotor disc further from the centre of mass than a finite radius reaches",
            });
        }
        consider(&r.name, "rotor disc", reach);
    }
    Ok(best)
}
