//! The Foxglove MCAP log of a navigation run (sections 4 and 5, Figs. 3 and 4), a [`Recorder`]
//! written during the loop: the true world on `/world/ground_truth`, the robot model from the
//! URDF's visuals on `/robot/model`, robot pose and TF, governor `g`, local projected goal
//! `gbar`, local safe set and obstacle-distance spheres, the path, LiDAR points, occupied voxels
//! as cubes, and the time series of `Delta E`, `2 H_d / k_p`, `d(p, O)` and speed; the topics
//! are listed in `docs/foxglove.md`. Behind the `foxglove` feature.

use std::path::{Path, PathBuf};

use anyhow::Result;
use hamnav_governor::OccupancyMap;
use hamnav_lie::Pose;
use hamnav_sim::{Multirotor, VisualGeometry, World};
use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use serde::Serialize;

use crate::foxglove::{Color, Entity, FoxgloveLog, Primitive};
use crate::record::ControlSample;
use crate::recorder::Recorder;

/// The world frame's name in the log.
const WORLD: &str = "world";
/// The robot's body frame (origin at the centre of mass), child of [`WORLD`] on `/tf`.
const BODY: &str = "base_link";
/// The colour of the true world's obstacles.
const TRUTH_COLOR: Color = Color::rgba(0.55, 0.42, 0.3, 0.85);
/// The colour of occupied voxels.
const VOXEL_COLOR: Color = Color::rgba(0.84, 0.15, 0.16, 0.55);

/// The primitives of an analytic obstacle (a capsule is a cylinder and two spheres).
fn obstacle_primitives(p: &hamnav_sim::Primitive, color: Color, out: &mut Vec<Primitive>) {
    let pose = p.world_from_shape();
    let cylinder = |radius_m: f64, length_m: f64, top_scale: f64| Primitive::Cylinder {
        pose,
        diameter_m: 2.0 * radius_m,
        length_m,
        bottom_scale: 1.0,
        top_scale,
        color,
    };
    match p {
        hamnav_sim::Primitive::Sphere { position_m, radius_m } => {
            out.push(Primitive::Sphere { center: *position_m, diameter_m: 2.0 * radius_m, color })
        }
        hamnav_sim::Primitive::Box { size_m, .. } => {
            out.push(Primitive::Box { pose, size_m: *size_m, color })
        }
        hamnav_sim::Primitive::Cylinder { radius_m, length_m, .. } => {
            out.push(cylinder(*radius_m, *length_m, 1.0))
        }
        // Base disc at local z = -length / 2, apex at +length / 2: the top face shrinks to 0.
        hamnav_sim::Primitive::Cone { radius_m, length_m, .. } => {
            out.push(cylinder(*radius_m, *length_m, 0.0))
        }
        hamnav_sim::Primitive::Capsule { radius_m, length_m, .. } => {
            out.push(cylinder(*radius_m, *length_m, 1.0));
            for side in [-0.5, 0.5] {
                let c = pose.translation + pose.rotation * Vector3::new(0.0, 0.0, side * length_m);
                out.push(Primitive::Sphere { center: Point3::from(c), diameter_m: 2.0 * radius_m, color });
            }
        }
    }
}

/// The frame of a segment from the origin to `tip`: centred on its middle, z axis along it.
fn segment_pose(tip: &Vector3<f64>) -> Pose {
    let z = tip.normalize();
    let rotation = Rotation3::rotation_between(&Vector3::z(), &z)
        .unwrap_or_else(|| Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
    Pose::new(rotation.into_inner(), tip * 0.5)
}

/// The MCAP log written while the loop runs: complete once [`Recorder::finish`] returned.
pub struct FoxgloveRecorder {
    log: Option<FoxgloveLog>,
    path: PathBuf,
}

#[derive(Serialize)]
struct SafetySample {
    delta_e_m2: f64,
    energy_m2: f64,
    sensed_distance_m: f64,
    local_safe_radius_m: f64,
    true_distance_m: f64,
    clearance_m: f64,
    speed_m_s: f64,
    governor_speed_limit_m_s: f64,
    move_accepted: bool,
}

/// The premise monitors of a control step (`/premises`): the sensed bound and the true distance
/// at the distance premise's point, their difference (positive: the premise failed), the
/// certified quantity's rise over the held period (null after a new scan), the bound on the
/// rise over the period that follows (charged in the margin) and the allocation's force
/// deficit.
#[derive(Serialize)]
struct PremiseSample {
    sensed_m: f64,
    true_m: f64,
    distance_excess_m: f64,
    hold_rise_m2: Option<f64>,
    hold_bound_m2: f64,
    force_deficit_n: f64,
}

impl FoxgloveRecorder {
    /// Starts the log at `path`.
    pub fn create(path: &Path) -> Result<Self> {
        Ok(Self { log: Some(FoxgloveLog::create(path)?), path: path.to_path_buf() })
    }

    /// The log's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The open log (none once finished).
    fn log(&mut self) -> Result<&mut FoxgloveLog> {
        self.log
            .as_mut()
            .ok_or_else(|| anyhow::anyhow!("{}: the log is already finished", self.path.display()))
    }

    /// The true world (`/world/ground_truth`, once, at `t_s`): the simulator's obstacles, which
    /// the navigator never sees, as Foxglove primitives (spheres, boxes, cylinders, cones;
    /// capsules as a cylinder and two spheres), meshes as triangle lists, and the ground plane
    /// as a thin box under the world's bounds grown by 5 m. Each entity's metadata says it is
    /// the ground truth.
    fn world(&mut self, t_s: f64, world: &World) -> Result<()> {
        let truth = "ground truth: the simulated world, not what the navigator knows";
        let description = world.description().to_string();
        let metadata = [("source", truth), ("world", description.as_str())];
        let mut obstacles = Vec::new();
        for p in world.primitives() {
            obstacle_primitives(p, TRUTH_COLOR, &mut obstacles);
        }
        let meshes: Vec<Primitive> = world
            .meshes()
            .iter()
            .map(|m| {
                let mesh = m.to_triangle_mesh();
                let points =
                    mesh.triangles.iter().flat_map(|t| t.map(|i| mesh.vertices[i as usize])).collect();
                Primitive::Triangles { points, color: Color::rgba(0.6, 0.6, 0.62, 0.9) }
            })
            .collect();
        let mut ground = Vec::new();
        if let Some(z) = world.ground_z_m() {
            let b = world.bounds();
            let (lo, hi) = (b.min_m.coords.add_scalar(-5.0), b.max_m.coords.add_scalar(5.0));
            let thickness_m = 0.02;
            let center = Vector3::new(0.5 * (lo.x + hi.x), 0.5 * (lo.y + hi.y), z - 0.5 * thickness_m);
            ground.push(Primitive::Box {
                pose: Pose::new(Matrix3::identity(), center),
                size_m: Vector3::new(hi.x - lo.x, hi.y - lo.y, thickness_m),
                color: Color::rgba(0.35, 0.45, 0.3, 0.6),
            });
        }
        let entities: Vec<Entity<'_>> = [("obstacles", &obstacles), ("meshes", &meshes), ("ground", &ground)]
            .into_iter()
            .map(|(id, primitives)| Entity {
                id,
                frame_id: WORLD,
                frame_locked: false,
                metadata: &metadata,
                primitives: primitives.as_slice(),
            })
            .collect();
        self.log()?.scene_entities("/world/ground_truth", t_s, &entities)
    }

    /// The robot model (`/robot/model`, once, at `t_s`): the URDF's visuals in `base_link`
    /// (the body frame at the centre of mass, which `/tf` moves), frame-locked so the model
    /// follows the robot, and an arm (a thin cylinder) from the centre to each rotor. Mesh
    /// visuals are not drawn (their files are not read); the metadata counts them.
    fn robot(&mut self, t_s: f64, robot: &Multirotor) -> Result<()> {
        let grey = [0.6, 0.6, 0.6, 1.0];
        let mut primitives = Vec::new();
        let mut meshes = 0usize;
        for v in robot.visuals() {
            let [r, g, b, a] = v.rgba.unwrap_or(grey);
            let color = Color::rgba(r, g, b, a);
            let pose = v.body_from_visual;
            let cylinder = |radius_m: f64, length_m: f64| Primitive::Cylinder {
                pose,
                diameter_m: 2.0 * radius_m,
                length_m,
                bottom_scale: 1.0,
                top_scale: 1.0,
                color,
            };
            match &v.geometry {
                VisualGeometry::Sphere { radius_m } => primitives.push(Primitive::Sphere {
                    center: Point3::from(pose.translation),
                    diameter_m: 2.0 * radius_m,
                    color,
                }),
                VisualGeometry::Box { size_m } => {
                    primitives.push(Primitive::Box { pose, size_m: *size_m, color })
                }
                VisualGeometry::Cylinder { radius_m, length_m } => {
                    primitives.push(cylinder(*radius_m, *length_m))
                }
                VisualGeometry::Capsule { radius_m, length_m } => {
                    primitives.push(cylinder(*radius_m, *length_m));
                    for side in [-0.5, 0.5] {
                        let c = pose.translation + pose.rotation * Vector3::new(0.0, 0.0, side * length_m);
                        primitives.push(Primitive::Sphere {
                            center: Point3::from(c),
                            diameter_m: 2.0 * radius_m,
                            color,
                        });
                    }
                }
                // A mesh, or a shape this code does not know yet: not drawn, counted.
                _ => meshes += 1,
            }
        }
        for rotor in robot.rotors() {
            let length_m = rotor.position_m.norm();
            if length_m > 0.0 {
                primitives.push(Primitive::Cylinder {
                    pose: segment_pose(&rotor.position_m),
                    diameter_m: 0.1 * robot.arm_length_m(),
                    length_m,
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: Color::rgba(0.25, 0.25, 0.25, 1.0),
                });
            }
        }
        let skipped = meshes.to_string();
        let metadata = [("robot", robot.name()), ("visuals_not_drawn", skipped.as_str())];
        let entity = Entity {
            id: "robot",
            frame_id: BODY,
            frame_locked: true,
            metadata: &metadata,
            primitives: &primitives,
        };
        self.log()?.scene_entities("/robot/model", t_s, &[entity])
    }
}

impl Recorder for FoxgloveRecorder {
    fn logs(&self) -> bool {
        true
    }

    /// The true world and the robot model, at t = 0.
    fn start(&mut self, world: &World, robot: &Multirotor) -> Result<()> {
        self.world(0.0, world)?;
        self.robot(0.0, robot)
    }

    /// A LiDAR scan's returns (`/lidar/points`).
    fn scan(&mut self, t_s: f64, points: &[Point3<f64>]) -> Result<()> {
        self.log()?.point_cloud("/lidar/points", t_s, WORLD, points)
    }

    /// A new path (`/path`).
    fn path(&mut self, t_s: f64, path: &[Point3<f64>]) -> Result<()> {
        self.log()?.scene(
            "/path",
            t_s,
            WORLD,
            "path",
            &[Primitive::LineStrip {
                points: path.to_vec(),
                thickness_m: 0.05,
                color: Color::rgba(0.12, 0.47, 0.71, 1.0),
            }],
        )
    }

    /// One control step: TF, poses, governor spheres and the safety time series.
    fn control(&mut self, s: &ControlSample, robot_radius_m: f64) -> Result<()> {
        let t = s.t_s;
        let log = self.log()?;
        log.frame_transform("/tf", t, WORLD, BODY, &s.position_m.coords, &s.rotation)?;
        log.pose("/robot/pose", t, WORLD, &s.position_m.coords, &s.rotation)?;
        log.pose("/governor/reference", t, WORLD, &s.governor_m.coords, &s.reference_rotation)?;
        let heading = s.rotation;
        log.scene(
            "/governor/scene",
            t,
            WORLD,
            "governor",
            &[
                Primitive::Sphere {
                    center: s.position_m,
                    diameter_m: 2.0 * robot_radius_m,
                    color: Color::rgba(0.17, 0.63, 0.17, 1.0),
                },
                Primitive::Arrow {
                    tail: s.position_m,
                    rotation: heading,
                    length_m: 0.5,
                    color: Color::rgba(0.58, 0.4, 0.74, 1.0),
                },
                Primitive::Sphere {
                    center: s.governor_m,
                    diameter_m: 0.12,
                    color: Color::rgba(0.12, 0.47, 0.71, 1.0),
                },
                Primitive::Sphere {
                    center: s.projected_goal_m,
                    diameter_m: 0.12,
                    color: Color::rgba(0.58, 0.4, 0.74, 1.0),
                },
                Primitive::Sphere {
                    center: s.governor_m,
                    diameter_m: 2.0 * s.local_safe_radius_m,
                    color: Color::rgba(1.0, 0.85, 0.1, 0.3),
                },
                Primitive::Sphere {
                    center: s.governor_m,
                    diameter_m: 2.0 * s.sensed_distance_m,
                    color: Color::rgba(0.5, 0.5, 0.5, 0.15),
                },
            ],
        )?;
        let sample = SafetySample {
            delta_e_m2: s.delta_e_m2,
            energy_m2: s.energy_m2,
            sensed_distance_m: s.sensed_distance_m,
            local_safe_radius_m: s.local_safe_radius_m,
            true_distance_m: s.true_distance_m,
            clearance_m: s.true_distance_m - robot_radius_m,
            speed_m_s: s.speed_m_s,
            governor_speed_limit_m_s: s.local_safe_radius_m,
            move_accepted: s.move_accepted,
        };
        log.json("/safety", "hamnav.Safety", t, &sample)?;
        let premises = PremiseSample {
            sensed_m: s.premise_sensed_m,
            true_m: s.premise_true_m,
            distance_excess_m: s.premise_sensed_m - s.premise_true_m,
            hold_rise_m2: s.hold_rise_m2,
            hold_bound_m2: s.hold_bound_m2,
            force_deficit_n: s.force_deficit_n,
        };
        log.json("/premises", "hamnav.Premises", t, &premises)
    }

    /// The rotor thrusts and the wrench deficit of a control step (`/actuation`, with rotor
    /// limits on).
    fn actuation(&mut self, t_s: f64, a: &hamnav_sim::Allocation) -> Result<()> {
        #[derive(Serialize)]
        struct ActuationSample<'a> {
            thrusts_n: &'a [f64],
            saturated_rotors: usize,
            force_deficit_n: f64,
            torque_deficit_n_m: f64,
            wrench_made: [f64; 6],
            solved_qp: bool,
        }
        let mut made = [0.0; 6];
        made.copy_from_slice(a.wrench.as_slice());
        let sample = ActuationSample {
            thrusts_n: &a.thrusts_n,
            saturated_rotors: a.saturated_rotors,
            force_deficit_n: a.force_deficit_n,
            torque_deficit_n_m: a.torque_deficit_n_m,
            wrench_made: made,
            solved_qp: a.solved_qp,
        };
        self.log()?.json("/actuation", "hamnav.Actuation", t_s, &sample)
    }

    /// Occupied voxels within `radius_m` of `p` (`/map/occupied_local`, one cube per voxel,
    /// sorted so the log is the same from run to run).
    fn voxels(&mut self, t_s: f64, map: &OccupancyMap, p: &Point3<f64>, radius_m: f64) -> Result<()> {
        let mut pts = Vec::new();
        map.occupied_centers_within(p, radius_m, &mut pts);
        pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)).then(a.z.total_cmp(&b.z)));
        let cubes = [Primitive::Cubes { centers: pts, size_m: map.voxel_size_m(), color: VOXEL_COLOR }];
        self.log()?.scene("/map/occupied_local", t_s, WORLD, "occupied", &cubes)
    }

    /// Logs the whole final map (`/map/occupied`, one cube per occupied voxel) at `t_end_s`,
    /// the time the map was complete, and closes the file.
    fn finish(&mut self, t_end_s: f64, map: &OccupancyMap) -> Result<()> {
        let mut pts: Vec<Point3<f64>> =
            map.occupied_voxels().into_iter().map(|v| map.voxel_center(v)).collect();
        pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)).then(a.z.total_cmp(&b.z)));
        let cubes = [Primitive::Cubes { centers: pts, size_m: map.voxel_size_m(), color: VOXEL_COLOR }];
        let mut log = self
            .log
            .take()
            .ok_or_else(|| anyhow::anyhow!("{}: the log is already finished", self.path.display()))?;
        log.scene("/map/occupied", t_end_s, WORLD, "occupied", &cubes)?;
        log.finish()?;
        Ok(())
    }
}
