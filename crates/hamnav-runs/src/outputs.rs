//! The paper's plots of section 5 (Figs. 3 and 4: top and side views with trajectory, path and
//! scans; `Delta E` with `2 H_d / k_p`; `d(p, O)`; heading along the path) as PNG and SVG, and
//! `summary.json`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use hamnav_navigation::{ControlSample, NavigationResult};
use hamnav_sim::World;
use nalgebra::{Point3, Vector3};

use crate::plot::{Figure, Panel, Series};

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
    let stem = dir.join("safety");
    save(Figure::new(vec![margins, distance, premise, speed], 1), stem, &mut written, &mut failed);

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
