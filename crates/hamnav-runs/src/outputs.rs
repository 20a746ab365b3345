//! The paper's plots of section 5 (Figs. 3 and 4: top and side views with trajectory, path and
//! scans; `Delta E` with `2 H_d / k_p`; `d(p, O)`; heading along the path) as PNG and SVG, and
//! `summary.json`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use hamnav_navigation::{ControlSample, NavigationResult};
use hamnav_sim::{TriangleMesh, World};
use nalgebra::{Point3, Vector3};

use crate::plot::{Figure, Marker, Panel, Series};

/// Writes `summary.json`.
pub fn write_summary(dir: &Path, result: &NavigationResult) -> Result<PathBuf> {
    let path = dir.join("summary.json");
    let json = serde_json::to_vec_pretty(&result.summary)?;
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, json).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, &path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}

/// A polygon's vertices in plot coordinates.
type Polygon = Vec<(f64, f64)>;

/// The obstacles' cross-sections by the horizontal plane at `z_m`, at their true size: for
/// each primitive (all are convex) the convex hull of its tessellation's edges cut by the
/// plane (a disc for an upright cylinder, a rectangle for a box); for each mesh, the segments
/// of its triangles cut by the plane (drawn as outlines).
fn top_sections(world: &World, z_m: f64) -> (Vec<Polygon>, Vec<Polygon>) {
    let cut = |mesh: &TriangleMesh, tri: &[u32; 3]| -> Vec<(f64, f64)> {
        let mut pts = Vec::new();
        for k in 0..3 {
            let (a, b) = (mesh.vertices[tri[k] as usize], mesh.vertices[tri[(k + 1) % 3] as usize]);
            let (da, db) = (a.z - z_m, b.z - z_m);
            if da == 0.0 {
                pts.push((a.x, a.y));
            }
            if da * db < 0.0 {
                let t = da / (da - db);
                pts.push((a.x + t * (b.x - a.x), a.y + t * (b.y - a.y)));
            }
        }
        pts
    };
    let mut solids = Vec::new();
    for prim in world.primitives() {
        let (lo, hi) = prim.aabb();
        if !(lo.z..=hi.z).contains(&z_m) {
            continue;
        }
        let mesh = prim.tessellate(48);
        let pts: Vec<(f64, f64)> = mesh.triangles.iter().flat_map(|t| cut(&mesh, t)).collect();
        let hull = convex_hull(pts);
        if hull.len() >= 3 {
            solids.push(hull);
        }
    }
    let mut meshes = Vec::new();
    for m in world.meshes() {
        let mesh = m.to_triangle_mesh();
        meshes.extend(mesh.triangles.iter().map(|t| cut(&mesh, t)).filter(|p| p.len() >= 2));
    }
    (solids, meshes)
}

/// The convex hull of points (Andrew's monotone chain), counter-clockwise.
fn convex_hull(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.retain(|(x, y)| x.is_finite() && y.is_finite());
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross =
        |o: (f64, f64), a: (f64, f64), b: (f64, f64)| (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> =
            if pass == 0 { Box::new(pts.iter()) } else { Box::new(pts.iter().rev()) };
        for &p in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// The obstacles' cross-sections by the vertical "curtain" under and over the flown
/// trajectory (side view: along-track distance against height), at their true size: at
/// columns `step_m` apart along the track, each primitive's vertical extent over the column
/// (rays cast down and up through it; exact for convex shapes), joined into one polygon per
/// run of columns (a rectangle for an upright cylinder or box). Meshes (not convex) give the
/// grid points inside them instead (the second list).
fn curtain_sections(
    world: &World,
    result: &NavigationResult,
    step_m: f64,
) -> (Vec<Polygon>, Vec<(f64, f64)>) {
    // The columns: (s, x, y) every step_m along the track, and the track's last point.
    let mut columns: Vec<(f64, f64, f64)> = Vec::new();
    let mut s_along = 0.0;
    let mut last: Option<Point3<f64>> = None;
    for smp in &result.samples {
        let p = smp.position_m;
        if let Some(l) = last
            && (p.xy() - l.xy()).norm() > 0.0
        {
            let d = (p.xy() - l.xy()).norm();
            let mut next = columns.last().map_or(0.0, |c| c.0 + step_m);
            while next < s_along + d {
                let a = (next - s_along) / d;
                columns.push((next, l.x + a * (p.x - l.x), l.y + a * (p.y - l.y)));
                next += step_m;
            }
            s_along += d;
        } else if last.is_none() {
            columns.push((0.0, p.x, p.y));
        }
        last = Some(p);
    }
    if let Some(l) = last {
        columns.push((s_along, l.x, l.y));
    }
    let down = Vector3::new(0.0, 0.0, -1.0);
    let up = Vector3::new(0.0, 0.0, 1.0);
    let mut polygons = Vec::new();
    for prim in world.primitives() {
        let (lo, hi) = prim.aabb();
        let reach = hi.z - lo.z + 2.0;
        let mut upper: Vec<(f64, f64)> = Vec::new();
        let mut lower: Vec<(f64, f64)> = Vec::new();
        let mut close = |upper: &mut Vec<(f64, f64)>, lower: &mut Vec<(f64, f64)>| {
            if !upper.is_empty() {
                let mut poly = std::mem::take(upper);
                poly.extend(lower.drain(..).rev());
                polygons.push(poly);
            }
        };
        for &(s, x, y) in &columns {
            let inside_box = (lo.x..=hi.x).contains(&x) && (lo.y..=hi.y).contains(&y);
            let hit = inside_box
                .then(|| {
                    let top = prim.cast_ray(&Point3::new(x, y, hi.z + 1.0), &down, reach)?;
                    let bottom = prim.cast_ray(&Point3::new(x, y, lo.z - 1.0), &up, reach)?;
                    Some((hi.z + 1.0 - top, lo.z - 1.0 + bottom))
                })
                .flatten();
            match hit {
                Some((z_hi, z_lo)) if z_hi >= z_lo => {
                    upper.push((s, z_hi));
                    lower.push((s, z_lo));
                }
                _ => close(&mut upper, &mut lower),
            }
        }
        close(&mut upper, &mut lower);
    }
    let mut mesh_points = Vec::new();
    if !world.meshes().is_empty() {
        let b = &result.bounds;
        let nz = ((b.max_m.z - b.min_m.z) / step_m).ceil() as usize;
        for &(s, x, y) in &columns {
            for k in 0..=nz {
                let p = Point3::new(x, y, b.min_m.z + k as f64 * step_m);
                let in_primitive = world.primitives().iter().any(|prim| prim.signed_distance(&p) <= 0.0);
                let above_ground = world.ground_z_m().is_none_or(|g| p.z > g);
                if above_ground && !in_primitive && world.distance(&p) <= 0.0 {
                    mesh_points.push((s, p.z));
                }
            }
        }
    }
    (polygons, mesh_points)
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

/// Writes the paper's plots (PNG and SVG) into `dir` (`top_view`, `side_view`, `safety`,
/// `heading`; [`figures`]); returns the stems written.
pub fn write_plots(
    dir: &Path,
    world: &World,
    result: &NavigationResult,
    start: &Point3<f64>,
    goal: &Point3<f64>,
) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let mut failed = Vec::new();
    for (name, figure) in figures(world, result, start, goal) {
        save(figure, dir.join(name), &mut written, &mut failed);
    }
    if failed.is_empty() {
        Ok(written)
    } else {
        // Each plot was tried: the ones drawn are kept, the error names every one that failed.
        anyhow::bail!("{}", failed.join("; "))
    }
}

/// The paper's plots of a run, as data (file stem, figure), before anything is drawn: the top
/// view (true obstacles cut at the start's height, LiDAR returns, the first and last plan, the
/// trajectory, start and goal), the side view along the trajectory, the safety margins and
/// distances over time, and the heading along the path. Every legend entry of each has its
/// own glyph and colour ([`Figure::legend_clashes`] is empty; tested).
pub fn figures(
    world: &World,
    result: &NavigationResult,
    start: &Point3<f64>,
    goal: &Point3<f64>,
) -> Vec<(&'static str, Figure)> {
    // Colours (palette indices), one per meaning across the figures.
    const TRUE_WORLD: usize = 7; // grey
    const MESHES: usize = 5; // brown
    const SCANS: usize = 1; // orange
    const FIRST_PLAN: usize = 4; // purple
    const LAST_PLAN: usize = 0; // blue
    const TRAJECTORY: usize = 3; // red
    const START: usize = 2; // green
    const GOAL: usize = 8; // olive
    const HEADING: usize = 9; // cyan
    let mut out = Vec::new();
    let b = result.bounds;
    let traj: Vec<Point3<f64>> = result.samples.iter().map(|s| s.position_m).collect();
    let last_path: Vec<Point3<f64>> = result.plans.last().map(|(_, p)| p.clone()).unwrap_or_default();
    let first_path: Vec<Point3<f64>> = result.plans.first().map(|(_, p)| p.clone()).unwrap_or_default();
    let z_fly = start.z;
    // Scan points near the flight height (top view), subsampled.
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
    let xy = |pts: &[Point3<f64>]| pts.iter().map(|p| (p.x, p.y)).collect::<Vec<_>>();

    // Top view: true obstacles cut at the start height, scans, planned paths, trajectory.
    let (solids, mesh_cuts) = top_sections(world, z_fly);
    let mut obstacles =
        vec![Series::filled(format!("obstacles at z = {z_fly:.1} m (true world)"), TRUE_WORLD, solids)];
    if !mesh_cuts.is_empty() {
        obstacles.push(Series::filled(
            format!("mesh obstacles at z = {z_fly:.1} m (true world)"),
            MESHES,
            mesh_cuts,
        ));
    }
    let markers = vec![
        Series::marker("start", START, Marker::Triangle, vec![(start.x, start.y)]),
        Series::marker("goal", GOAL, Marker::Star, vec![(goal.x, goal.y)]),
    ];
    let mut series = obstacles.clone();
    // The plans over the trajectory: the last one, often short, would hide under it.
    series.extend([
        Series::dots("LiDAR returns near flight height", SCANS, scans_top),
        Series::line("trajectory", TRAJECTORY, xy(&traj)),
        Series::dashed("first plan", FIRST_PLAN, xy(&first_path)),
        Series::line("last plan", LAST_PLAN, xy(&last_path)),
    ]);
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
        legend_outside: true,
        ..Default::default()
    };
    let mut fig = Figure::new(vec![top], 1);
    fig.panel_size = (width_px + LEGEND_PX, top_h);
    out.push(("top_view", fig));

    // Side view: along-track distance against height, with the obstacles under and over the
    // trajectory.
    let s_traj = along_track(&traj);
    let s_max = s_traj.last().copied().unwrap_or(1.0).max(1.0);
    let (cuts, mesh_points) = curtain_sections(world, result, (s_max / 1500.0).max(0.02));
    let s_path = along_track(&last_path);
    // The last plan starts at the governor when it was planned: place it there along the track.
    let t_plan = result.plans.last().map_or(0.0, |(t, _)| *t);
    let i_plan = result.samples.iter().position(|s| s.t_s >= t_plan).unwrap_or(0);
    let s_plan0 = s_traj.get(i_plan).copied().unwrap_or(0.0);
    // Up to the highest obstacle over the track (a canopy above the map), at most twice the
    // map's height; the shapes are cut to the axes.
    let top = cuts.iter().flatten().map(|p| p.1).fold(b.max_m.z, f64::max);
    let mut z_range = (b.min_m.z, top.min(b.max_m.z + (b.max_m.z - b.min_m.z)));
    let cuts: Vec<Vec<(f64, f64)>> = cuts
        .into_iter()
        .map(|p| p.into_iter().map(|(s, z)| (s, z.clamp(z_range.0, z_range.1))).collect::<Vec<_>>())
        .filter(|p| p.iter().any(|q| q.1 != p[0].1))
        .collect();
    let mut side_series = vec![Series::filled("obstacles (true world)", TRUE_WORLD, cuts)];
    if let Some(g) = world.ground_z_m() {
        // The ground as a band below its surface.
        let band = 0.04 * (z_range.1 - z_range.0).max(0.5);
        z_range.0 = z_range.0.min(g - band);
        side_series.push(Series::filled(
            "ground",
            MESHES,
            vec![vec![(0.0, z_range.0), (s_max, z_range.0), (s_max, g), (0.0, g)]],
        ));
    }
    if !mesh_points.is_empty() {
        side_series.push(Series::dots("mesh obstacles (true world)", MESHES, mesh_points));
    }
    side_series.extend([
        Series::line("trajectory", TRAJECTORY, s_traj.iter().zip(&traj).map(|(s, p)| (*s, p.z)).collect()),
        Series::dashed(
            "last plan",
            LAST_PLAN,
            s_path.iter().zip(&last_path).map(|(s, p)| (*s + s_plan0, p.z)).collect(),
        ),
    ]);
    let side = Panel {
        title: "Side view along the trajectory (obstacles under and over it)".into(),
        x_label: "along-track distance (m)".into(),
        y_label: "z (m)".into(),
        series: side_series,
        x_range: Some((0.0, s_max)),
        y_range: Some(z_range),
        legend_outside: true,
        ..Default::default()
    };
    let mut fig = Figure::new(vec![side], 1);
    let side_h = (((width_px as f64) * ((z_range.1 - z_range.0) / s_max)).clamp(200.0, 700.0)) as u32 + 80;
    fig.panel_size = (width_px + LEGEND_PX, side_h);
    out.push(("side_view", fig));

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
            Series::dashed("robot radius", 3, vec![(0.0, r), (t_end, r)]),
        ],
        ..Default::default()
    };
    // Proposition 1's premise, at the one point where the method's margin uses it: the sensed
    // bound must stay below the true distance there.
    let at = if result.summary.premises.point == "governor" { "g" } else { "p" };
    let premise = Panel {
        title: format!("Distance premise at {at}: dbar({at}, O) <= d({at}, O)"),
        x_label: "t (s)".into(),
        y_label: "m".into(),
        series: vec![
            Series::line(format!("true d({at}, O)"), 2, t(&|s| s.premise_true_m)),
            Series::line(format!("sensed dbar({at}, O)"), 0, t(&|s| s.premise_sensed_m)),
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
    out.push(("safety", Figure::new(vec![margins, distance, premise, speed], 1)));

    // Heading along the path: the robot's x axis, every ~ 1/40 of the trajectory.
    let mut heading = obstacles;
    heading.extend([
        Series::line("trajectory", TRAJECTORY, xy(&traj)),
        Series::line("last plan", LAST_PLAN, xy(&last_path)),
    ]);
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
            HEADING,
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
        legend_outside: true,
        ..Default::default()
    };
    let mut fig = Figure::new(vec![panel], 1);
    fig.panel_size = (width_px + LEGEND_PX, top_h);
    out.push(("heading", fig));
    out
}

/// The width added to the map figures for their legend, right of the axes.
const LEGEND_PX: u32 = 300;

/// Saves one figure, recording its stem or why it failed (a failed plot must not stop the
/// others).
fn save(figure: Figure, stem: PathBuf, written: &mut Vec<PathBuf>, failed: &mut Vec<String>) {
    match figure.save(&stem) {
        Ok(_) => written.push(stem),
        Err(e) => failed.push(format!("{}: {e:#}", stem.display())),
    }
}
