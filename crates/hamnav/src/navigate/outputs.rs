//! The outputs of a navigation run: the Foxglove MCAP log written during the loop (the true
//! world on `/world/ground_truth`, the robot model from the URDF's visuals on `/robot/model`,
//! robot pose and TF, governor `g`, local projected goal `gbar`, local safe set and
//! obstacle-distance spheres, the path, LiDAR points, occupied voxels as cubes, and the time
//! series of `Delta E`, `2 H_d / k_p`, `d(p, O)` and speed; the topics are listed in
//! `docs/foxglove.md`), the paper's plots of section 5 (Figs. 3 and 4: top and side views with
//! trajectory, path and scans; `Delta E` with `2 H_d / k_p`; `d(p, O)`; heading along the path)
//! as PNG and SVG, and `summary.json`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use hamnav_governor::OccupancyMap;
use hamnav_lie::Pose;
use hamnav_sim::{Hexarotor, VisualGeometry, World};
use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use serde::Serialize;

use super::record::{ControlSample, NavigationResult};
use crate::foxglove::{Color, Entity, FoxgloveLog, Primitive};
use crate::plot::{Figure, Panel, Series};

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

/// The MCAP log written while the loop runs.
pub struct LiveLog {
    log: FoxgloveLog,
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

impl LiveLog {
    /// Starts the log at `path`.
    pub fn create(path: &Path) -> Result<Self> {
        Ok(Self { log: FoxgloveLog::create(path)? })
    }

    /// The true world (`/world/ground_truth`, once, at `t_s`): the simulator's obstacles, which
    /// the navigator never sees, as Foxglove primitives (spheres, boxes, cylinders, cones;
    /// capsules as a cylinder and two spheres), meshes as triangle lists, and the ground plane
    /// as a thin box under the world's bounds grown by 5 m. Each entity's metadata says it is
    /// the ground truth.
    pub fn world(&mut self, t_s: f64, world: &World) -> Result<()> {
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
        self.log.scene_entities("/world/ground_truth", t_s, &entities)
    }

    /// The robot model (`/robot/model`, once, at `t_s`): the URDF's visuals in `base_link`
    /// (the body frame at the centre of mass, which `/tf` moves), frame-locked so the model
    /// follows the robot, and an arm (a thin cylinder) from the centre to each rotor. Mesh
    /// visuals are not drawn (their files are not read); the metadata counts them.
    pub fn robot(&mut self, t_s: f64, robot: &Hexarotor) -> Result<()> {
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
        self.log.scene_entities("/robot/model", t_s, &[entity])
    }

    /// A LiDAR scan's returns (`/lidar/points`).
    pub fn scan(&mut self, t_s: f64, points: &[Point3<f64>]) -> Result<()> {
        self.log.point_cloud("/lidar/points", t_s, WORLD, points)
    }

    /// A new path (`/path`).
    pub fn path(&mut self, t_s: f64, path: &[Point3<f64>]) -> Result<()> {
        self.log.scene(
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
    pub fn control(&mut self, s: &ControlSample, robot_radius_m: f64) -> Result<()> {
        let t = s.t_s;
        self.log.frame_transform("/tf", t, WORLD, BODY, &s.position_m.coords, &s.rotation)?;
        self.log.pose("/robot/pose", t, WORLD, &s.position_m.coords, &s.rotation)?;
        self.log.pose("/governor/reference", t, WORLD, &s.governor_m.coords, &s.reference_rotation)?;
        let heading = s.rotation;
        self.log.scene(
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
        self.log.json("/safety", "hamnav.Safety", t, &sample)
    }

    /// The rotor thrusts and the wrench deficit of a control step (`/actuation`, with rotor
    /// limits on).
    pub fn actuation(&mut self, t_s: f64, a: &hamnav_sim::Allocation) -> Result<()> {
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
        self.log.json("/actuation", "hamnav.Actuation", t_s, &sample)
    }

    /// Occupied voxels within `radius_m` of `p` (`/map/occupied_local`, one cube per voxel,
    /// sorted so the log is the same from run to run).
    pub fn voxels(&mut self, t_s: f64, map: &OccupancyMap, p: &Point3<f64>, radius_m: f64) -> Result<()> {
        let mut pts = Vec::new();
        map.occupied_centers_within(p, radius_m, &mut pts);
        pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)).then(a.z.total_cmp(&b.z)));
        let cubes = [Primitive::Cubes { centers: pts, size_m: map.voxel_size_m(), color: VOXEL_COLOR }];
        self.log.scene("/map/occupied_local", t_s, WORLD, "occupied", &cubes)
    }

    /// Logs the whole final map (`/map/occupied`, one cube per occupied voxel) at `t_end_s`,
    /// the time the map was complete, and closes the file.
    pub fn finish(mut self, t_end_s: f64, map: &OccupancyMap) -> Result<PathBuf> {
        let mut pts: Vec<Point3<f64>> =
            map.occupied_voxels().into_iter().map(|v| map.voxel_center(v)).collect();
        pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)).then(a.z.total_cmp(&b.z)));
        let cubes = [Primitive::Cubes { centers: pts, size_m: map.voxel_size_m(), color: VOXEL_COLOR }];
        self.log.scene("/map/occupied", t_end_s, WORLD, "occupied", &cubes)?;
        self.log.finish()
    }
}

/// Writes `summary.json`.
pub fn write_summary(dir: &Path, result: &NavigationResult) -> Result<PathBuf> {
    let path = dir.join("summary.json");
    let json = serde_json::to_vec_pretty(&result.summary)?;
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, json).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, &path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}

/// A slice of the true world: the points of a grid at height `z_m` (top view) that lie inside
/// obstacles, for drawing them.
fn top_slice(world: &World, result: &NavigationResult, z_m: f64, step_m: f64) -> Vec<(f64, f64)> {
    let b = &result.bounds;
    let nx = ((b.max_m.x - b.min_m.x) / step_m).ceil() as usize;
    let ny = ((b.max_m.y - b.min_m.y) / step_m).ceil() as usize;
    let mut out = Vec::new();
    for i in 0..=nx {
        for j in 0..=ny {
            let p = Point3::new(b.min_m.x + i as f64 * step_m, b.min_m.y + j as f64 * step_m, z_m);
            if world.distance(&p) <= 0.0 {
                out.push((p.x, p.y));
            }
        }
    }
    out
}

/// The obstacles in the vertical "curtain" under and over the flown trajectory (side view:
/// along-track distance against height).
fn curtain_slice(world: &World, result: &NavigationResult, step_m: f64) -> Vec<(f64, f64)> {
    let b = &result.bounds;
    let mut out = Vec::new();
    let mut s_along = 0.0;
    let mut last: Option<Point3<f64>> = None;
    let mut next_s = 0.0;
    for smp in &result.samples {
        if let Some(l) = last {
            s_along += (smp.position_m.xy() - l.xy()).norm();
        }
        last = Some(smp.position_m);
        if s_along < next_s {
            continue;
        }
        next_s = s_along + step_m;
        let nz = ((b.max_m.z - b.min_m.z) / step_m).ceil() as usize;
        for k in 0..=nz {
            let z = b.min_m.z + k as f64 * step_m;
            let p = Point3::new(smp.position_m.x, smp.position_m.y, z);
            if world.distance(&p) <= 0.0 {
                out.push((s_along, z));
            }
        }
    }
    out
}

fn along_track(points: &[Point3<f64>]) -> Vec<f64> {
    let mut s = Vec::with_capacity(points.len());
    let mut acc = 0.0;
    for (i, p) in points.iter().enumerate() {
        if i > 0 {
            acc += (p.xy() - points[i - 1].xy()).norm();
        }
        s.push(acc);
    }
    s
}

/// Writes the paper's plots (PNG and SVG) into `dir`; returns the stems written.
pub fn write_plots(
    dir: &Path,
    world: &World,
    result: &NavigationResult,
    start: &Point3<f64>,
    goal: &Point3<f64>,
) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let mut failed = Vec::new();
    let b = result.bounds;
    let traj: Vec<Point3<f64>> = result.samples.iter().map(|s| s.position_m).collect();
    let last_path: Vec<Point3<f64>> = result.plans.last().map(|(_, p)| p.clone()).unwrap_or_default();
    let first_path: Vec<Point3<f64>> = result.plans.first().map(|(_, p)| p.clone()).unwrap_or_default();
    let z_fly = start.z;
    // Scan points near the flight height (top view) and all of them (side view), subsampled.
    let cap = |v: Vec<(f64, f64)>, n: usize| -> Vec<(f64, f64)> {
        let step = v.len().div_ceil(n).max(1);
        v.into_iter().step_by(step).collect()
    };
    let scans_top = cap(
        result.scan_points.iter().filter(|p| (p.z - z_fly).abs() < 0.75).map(|p| (p.x, p.y)).collect(),
        15_000,
    );
    let size = b.max_m - b.min_m;
    let width_px = 1100u32;
    let aspect = (size.y / size.x).clamp(0.2, 2.0);
    let top_h = ((width_px as f64) * aspect) as u32 + 80;

    // Top view: true obstacles at the start height, scans, planned paths, trajectory.
    let obstacles = top_slice(world, result, z_fly, (size.x.max(size.y) / 400.0).max(0.05));
    let xy = |pts: &[Point3<f64>]| pts.iter().map(|p| (p.x, p.y)).collect::<Vec<_>>();
    let markers = vec![
        Series::scatter("start", 3, vec![(start.x, start.y)]),
        Series::scatter("goal", 2, vec![(goal.x, goal.y)]),
    ];
    let mut series = vec![
        Series::dots(format!("obstacles at z = {z_fly:.1} m (true world)"), 7, obstacles),
        Series::dots("LiDAR returns near flight height", 3, scans_top),
        Series::dashed("first plan", 0, xy(&first_path)),
        Series::line("last plan", 0, xy(&last_path)),
        Series::line("trajectory", 2, xy(&traj)),
    ];
    series.extend(markers.clone());
    let top = Panel {
        title: format!(
            "{}: top view ({}; {})",
            result.summary.scenario,
            result.summary.model,
            result.summary.status.as_str()
        ),
        x_label: "x (m)".into(),
        y_label: "y (m)".into(),
        series,
        x_range: Some((b.min_m.x, b.max_m.x)),
        y_range: Some((b.min_m.y, b.max_m.y)),
        ..Default::default()
    };
    let mut fig = Figure::new(vec![top], 1);
    fig.panel_size = (width_px, top_h);
    let stem = dir.join("top_view");
    save(fig, stem, &mut written, &mut failed);

    // Side view: along-track distance against height, with the obstacles under and over the
    // trajectory.
    let s_traj = along_track(&traj);
    let s_max = s_traj.last().copied().unwrap_or(1.0).max(1.0);
    let curtain = curtain_slice(world, result, (s_max / 500.0).max(0.05));
    let s_path = along_track(&last_path);
    // The last plan starts at the governor when it was planned: place it there along the track.
    let t_plan = result.plans.last().map_or(0.0, |(t, _)| *t);
    let i_plan = result.samples.iter().position(|s| s.t_s >= t_plan).unwrap_or(0);
    let s_plan0 = s_traj.get(i_plan).copied().unwrap_or(0.0);
    let side = Panel {
        title: "Side view along the trajectory (obstacles under and over it)".into(),
        x_label: "along-track distance (m)".into(),
        y_label: "z (m)".into(),
        series: vec![
            Series::dots("obstacles (true world)", 7, curtain),
            Series::line("trajectory", 2, s_traj.iter().zip(&traj).map(|(s, p)| (*s, p.z)).collect()),
            Series::dashed(
                "last plan",
                0,
                s_path.iter().zip(&last_path).map(|(s, p)| (*s + s_plan0, p.z)).collect(),
            ),
        ],
        x_range: Some((0.0, s_max)),
        y_range: Some((b.min_m.z, b.max_m.z)),
        ..Default::default()
    };
    let mut fig = Figure::new(vec![side], 1);
    let side_h = (((width_px as f64) * (size.z / s_max)).clamp(200.0, 700.0)) as u32 + 80;
    fig.panel_size = (width_px, side_h);
    let stem = dir.join("side_view");
    save(fig, stem, &mut written, &mut failed);

    // Delta E with 2 H_d / k_p, and d(p, O), over time (Figs. 3 and 4, right / bottom).
    let t =
        |f: &dyn Fn(&ControlSample) -> f64| result.samples.iter().map(|s| (s.t_s, f(s))).collect::<Vec<_>>();
    let r = result.summary.robot_radius_m;
    let t_end = result.samples.last().map_or(1.0, |s| s.t_s);
    let margins = Panel {
        title: "Dynamic safety margin".into(),
        x_label: "t (s)".into(),
        y_label: "m^2".into(),
        series: vec![
            Series::line("Delta E", 0, t(&|s| s.delta_e_m2)),
            Series::line("2 H_d / k_p", 1, t(&|s| s.energy_m2)),
            Series::dashed("0", 7, vec![(0.0, 0.0), (t_end, 0.0)]),
        ],
        ..Default::default()
    };
    let distance = Panel {
        title: "Distance to the obstacles (true world)".into(),
        x_label: "t (s)".into(),
        y_label: "m".into(),
        series: vec![
            Series::line("d(p, O)", 2, t(&|s| s.min_true_distance_next_m.min(s.true_distance_m))),
            Series::line("sensed dbar(g, O)", 0, t(&|s| s.sensed_distance_m)),
            Series::dashed("robot radius", 3, vec![(0.0, r), (t_end, r)]),
        ],
        ..Default::default()
    };
    let speed = Panel {
        title: "Speed".into(),
        x_label: "t (s)".into(),
        y_label: "m/s".into(),
        series: vec![Series::line("|v|", 4, t(&|s| s.speed_m_s))],
        ..Default::default()
    };
    let stem = dir.join("safety");
    save(Figure::new(vec![margins, distance, speed], 1), stem, &mut written, &mut failed);

    // Heading along the path: the robot's x axis, every ~ 1/40 of the trajectory.
    let mut heading =
        vec![Series::line("trajectory", 2, xy(&traj)), Series::dashed("last plan", 0, xy(&last_path))];
    let arrow_len = (size.x.max(size.y) / 40.0).max(0.2);
    let every = (result.samples.len() / 40).max(1);
    for (i, s) in result.samples.iter().step_by(every).enumerate() {
        let d = s.rotation * Vector3::x();
        let tail = s.position_m;
        let tip = tail + d * arrow_len;
        let left = tip - (d * 0.3 + Vector3::new(-d.y, d.x, 0.0) * 0.15) * arrow_len;
        let right = tip - (d * 0.3 - Vector3::new(-d.y, d.x, 0.0) * 0.15) * arrow_len;
        heading.push(Series::line(
            if i == 0 { "heading (body x axis)" } else { "" },
            4,
            vec![(tail.x, tail.y), (tip.x, tip.y), (left.x, left.y), (tip.x, tip.y), (right.x, right.y)],
        ));
    }
    heading.extend(markers);
    let panel = Panel {
        title: "Heading along the path".into(),
        x_label: "x (m)".into(),
        y_label: "y (m)".into(),
        series: heading,
        x_range: Some((b.min_m.x, b.max_m.x)),
        y_range: Some((b.min_m.y, b.max_m.y)),
        ..Default::default()
    };
    let mut fig = Figure::new(vec![panel], 1);
    fig.panel_size = (width_px, top_h);
    let stem = dir.join("heading");
    save(fig, stem, &mut written, &mut failed);
    if failed.is_empty() {
        Ok(written)
    } else {
        // Each plot was tried: the ones drawn are kept, the error names every one that failed.
        anyhow::bail!("{}", failed.join("; "))
    }
}

/// Saves one figure, recording its stem or why it failed (a failed plot must not stop the
/// others).
fn save(figure: Figure, stem: PathBuf, written: &mut Vec<PathBuf>, failed: &mut Vec<String>) {
    match figure.save(&stem) {
        Ok(_) => written.push(stem),
        Err(e) => failed.push(format!("{}: {e:#}", stem.display())),
    }
}
