//! Laws of the reference governor (section 4.2): the local projected goal of Definition 1, the
//! lifting map of eq. (rotRg) (and its level variant), and the exact integration of eq. (governor).

use std::cell::Cell;

use hamnav_governor::{
    Governor, GovernorConfig, GovernorError, GovernorStatus, Lifting, VerticalHeading, lifted_rotation,
    local_projected_goal, pitch_limited_rotation,
};
use hamnav_lie::is_rotation;
use nalgebra::{Matrix3, Point3, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

fn point() -> impl Strategy<Value = Point3<f64>> {
    (-5.0..5.0f64, -5.0..5.0f64, -5.0..5.0f64).prop_map(|(x, y, z)| Point3::new(x, y, z))
}

fn polyline() -> impl Strategy<Value = Vec<Point3<f64>>> {
    prop::collection::vec(point(), 1..8)
}

fn run<S: Strategy>(cases: u32, strategy: S, test: impl Fn(S::Value) -> Result<(), TestCaseError>) {
    let ran = Cell::new(0u32);
    // A fixed seed: CI runs the same examples every time (a failure reproduces exactly).
    let config = Config { cases, failure_persistence: None, ..Config::default() };
    let mut runner = TestRunner::new_with_rng(config, TestRng::deterministic_rng(RngAlgorithm::ChaCha));
    let result = runner.run(&strategy, |v| {
        ran.set(ran.get() + 1);
        test(v)
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    assert!(ran.get() >= 3, "the suite ran only {} examples", ran.get());
}

/// Dense samples `(sigma, point)` of a polyline by arc length.
fn dense(path: &[Point3<f64>], per_segment: usize) -> Vec<(f64, Point3<f64>)> {
    let total: f64 = path.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    let mut out = Vec::new();
    let mut acc = 0.0;
    for w in path.windows(2) {
        let len = (w[1] - w[0]).norm();
        for i in 0..=per_segment {
            let t = i as f64 / per_segment as f64;
            out.push(((acc + t * len) / total, w[0] + (w[1] - w[0]) * t));
        }
        acc += len;
    }
    out
}

#[test]
fn projected_goal_is_in_the_safe_set_and_furthest_along_the_path() {
    run(256, (polyline(), point(), 0.0..4.0f64), |(path, center, radius)| {
        let r2 = radius * radius;
        let found = local_projected_goal(&path, &center, radius);
        let samples = if path.len() > 1 { dense(&path, 2000) } else { vec![(1.0, path[0])] };
        match found {
            Some(goal) => {
                prop_assert!((goal.point - center).norm_squared() <= r2, "gbar outside LS");
                prop_assert!((0.0..=1.0).contains(&goal.sigma));
                // The point is on the path where it says.
                if path.len() > 1 {
                    let a = path[goal.segment];
                    let b = path[goal.segment + 1];
                    prop_assert!((a + (b - a) * goal.t - goal.point).norm() < 1e-9);
                }
                // No sampled point with a larger sigma is inside LS (up to a rounding margin on
                // the boundary).
                for (sigma, p) in &samples {
                    if *sigma > goal.sigma + 1e-9 {
                        prop_assert!(
                            (p - center).norm_squared() > r2 - 1e-9 * (1.0 + r2),
                            "sample at sigma {sigma} > {} is inside LS",
                            goal.sigma
                        );
                    }
                }
            }
            None => {
                for (_, p) in &samples {
                    prop_assert!(
                        (p - center).norm_squared() > r2 - 1e-9 * (1.0 + r2),
                        "missed a path point in LS"
                    );
                }
            }
        }
        Ok(())
    });
}

#[test]
fn projected_goal_is_the_last_crossing_not_the_first() {
    // A path that leaves the ball and comes back: gbar must be on the return leg.
    let path = [Point3::new(0.0, 0.0, 0.0), Point3::new(5.0, 0.0, 0.0), Point3::new(0.5, 0.5, 0.0)];
    let g = local_projected_goal(&path, &Point3::origin(), 1.0).unwrap();
    assert_eq!(g.segment, 1);
    assert!((g.point - Point3::new(0.5, 0.5, 0.0)).norm() < 1e-12);
    assert!((g.sigma - 1.0).abs() < 1e-12);
    // Tangent-free exit through the sphere on the first leg only.
    let g = local_projected_goal(&path[..2], &Point3::origin(), 1.0).unwrap();
    assert!((g.point - Point3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
}

#[test]
fn lifted_rotation_is_always_a_rotation() {
    let vertical = prop_oneof![Just(VerticalHeading::Identity), Just(VerticalHeading::KeepLast)];
    // Mix generic directions with exactly vertical and coincident ones.
    let case = (point(), point(), 0..4u8, vertical, point());
    run(512, case, |(g, gbar, kind, vertical, axis)| {
        let gbar = match kind {
            0 => gbar,
            1 => Point3::new(g.x, g.y, gbar.z),
            2 => g,
            _ => g + Vector3::new(1e-13, -1e-13, 1.0),
        };
        let previous = hamnav_lie::so3_exp(&(axis.coords * 0.3));
        let r = lifted_rotation(&g, &gbar, &previous, 1e-6, vertical);
        prop_assert!(is_rotation(&r, 1e-9), "not a rotation: {r}");
        let d = gbar - g;
        if d.norm() > 1e-6 && d.x.hypot(d.y) > 1e-9 * d.norm() {
            // c1 points at gbar, c2 is horizontal.
            prop_assert!((r.column(0) - d / d.norm()).norm() < 1e-9);
            prop_assert!(r[(2, 1)].abs() < 1e-12);
        } else if d.norm() <= 1e-6 {
            prop_assert_eq!(r, previous);
        }
        Ok(())
    });
}

#[test]
fn lifted_rotation_degenerate_cases() {
    let prev = hamnav_lie::so3_exp(&Vector3::new(0.1, 0.2, 0.3));
    let g = Point3::new(1.0, 2.0, 3.0);
    let up = Point3::new(1.0, 2.0, 5.0);
    assert_eq!(lifted_rotation(&g, &up, &prev, 1e-6, VerticalHeading::Identity), Matrix3::identity());
    assert_eq!(lifted_rotation(&g, &up, &prev, 1e-6, VerticalHeading::KeepLast), prev);
    assert_eq!(lifted_rotation(&g, &g, &prev, 1e-6, VerticalHeading::Identity), prev);
    // Heading along +x gives the identity (c1 = e1, c2 = e2, c3 = e3).
    let ahead = Point3::new(2.0, 2.0, 3.0);
    assert!(
        (lifted_rotation(&g, &ahead, &prev, 1e-6, VerticalHeading::Identity) - Matrix3::identity()).norm()
            < 1e-15
    );
}

#[test]
fn level_lifting_keeps_the_heading_and_drops_the_pitch() {
    let vertical = prop_oneof![Just(VerticalHeading::Identity), Just(VerticalHeading::KeepLast)];
    let case = (point(), point(), 0..4u8, vertical, point());
    run(512, case, |(g, gbar, kind, vertical, axis)| {
        let gbar = match kind {
            0 => gbar,
            1 => Point3::new(g.x, g.y, gbar.z),
            2 => g,
            _ => g + Vector3::new(1e-13, -1e-13, 1.0),
        };
        let previous = hamnav_lie::so3_exp(&(axis.coords * 0.3));
        let r = Lifting::Level.rotation(&g, &gbar, &previous, 1e-6, vertical);
        prop_assert!(is_rotation(&r, 1e-9), "not a rotation: {r}");
        let d = gbar - g;
        let paper = lifted_rotation(&g, &gbar, &previous, 1e-6, vertical);
        if d.norm() > 1e-6 && d.x.hypot(d.y) > 1e-9 * d.norm() {
            // Level (c3 = e3) with the paper's heading: c1 the horizontal direction to gbar,
            // c2 the paper's c2.
            prop_assert!((r.column(2) - Vector3::z()).norm() < 1e-12);
            let h = Vector3::new(d.x, d.y, 0.0);
            prop_assert!((r.column(0) - h / h.norm()).norm() < 1e-9);
            prop_assert!((r.column(1) - paper.column(1)).norm() < 1e-9);
        } else {
            // The degenerate cases are the paper's.
            prop_assert_eq!(r, paper);
        }
        Ok(())
    });
}

#[test]
fn the_pitch_limit_clamps_only_steep_directions() {
    let vertical = prop_oneof![Just(VerticalHeading::Identity), Just(VerticalHeading::KeepLast)];
    let case = (point(), point(), 0..4u8, vertical, point(), 0.0..1.6f64);
    run(512, case, |(g, gbar, kind, vertical, axis, max_pitch)| {
        let gbar = match kind {
            0 => gbar,
            1 => Point3::new(g.x, g.y, gbar.z),
            2 => g,
            _ => g + Vector3::new(1e-13, -1e-13, 1.0),
        };
        let previous = hamnav_lie::so3_exp(&(axis.coords * 0.3));
        let r = pitch_limited_rotation(&g, &gbar, &previous, 1e-6, vertical, max_pitch);
        prop_assert!(is_rotation(&r, 1e-9), "not a rotation: {r}");
        let paper = lifted_rotation(&g, &gbar, &previous, 1e-6, vertical);
        let d = gbar - g;
        let h = d.x.hypot(d.y);
        if d.norm() > 1e-6 && h > 1e-9 * d.norm() {
            let elevation = d.z.atan2(h);
            if elevation.abs() <= max_pitch {
                prop_assert_eq!(r, paper);
            } else {
                // The pitch is the limit, the heading and c2 are the paper's.
                prop_assert!((r[(2, 0)].asin().abs() - max_pitch).abs() < 1e-9, "{r}");
                prop_assert!(r[(2, 0)] * d.z >= 0.0);
                prop_assert!((r.column(1) - paper.column(1)).norm() < 1e-9);
            }
        } else {
            prop_assert_eq!(r, paper);
        }
        Ok(())
    });
    // Through the config: pi/2 is the paper's, 0 the level one, anything above pi/2 refused.
    let (g, gbar) = (Point3::new(0.0, 0.0, 1.0), Point3::new(1.0, 0.5, 3.0));
    let prev = Matrix3::identity();
    let paper = GovernorConfig::default();
    assert_eq!(
        paper.lift(&g, &gbar, &prev),
        lifted_rotation(&g, &gbar, &prev, 1e-6, VerticalHeading::Identity)
    );
    let flat = GovernorConfig { max_pitch_rad: 0.0, ..paper };
    let level = Lifting::Level.rotation(&g, &gbar, &prev, 1e-6, VerticalHeading::Identity);
    assert!((flat.lift(&g, &gbar, &prev) - level).norm() < 1e-12);
    let bad = GovernorConfig { max_pitch_rad: 2.0, ..paper };
    assert!(bad.validate().unwrap_err().to_string().contains("max_pitch_rad"));
    let bad = GovernorConfig { max_pitch_rad: -0.1, ..paper };
    assert!(bad.validate().unwrap_err().to_string().contains("max_pitch_rad"));
}

#[test]
fn level_lifting_moves_the_governor_as_the_paper_does() {
    // The lifting changes only R*: g and gbar are the same for either.
    let path = [Point3::new(0.0, 0.0, 1.0), Point3::new(1.0, 0.0, 2.0), Point3::new(3.0, 1.0, 2.0)];
    let paper = GovernorConfig::default();
    let level = GovernorConfig { lifting: Lifting::Level, ..paper };
    let mut a = Governor::new(paper, path[0], Matrix3::identity()).unwrap();
    let mut b = Governor::new(level, path[0], Matrix3::identity()).unwrap();
    for _ in 0..50 {
        let sa = a.step(&path, 0.5, 0.05).unwrap();
        let sb = b.step(&path, 0.5, 0.05).unwrap();
        assert_eq!(sa.position, sb.position);
        assert_eq!(sa.projected_goal, sb.projected_goal);
        assert!((sb.reference.rotation.column(2) - Vector3::z()).norm() < 1e-12);
    }
    // The first leg climbs at 45 degrees: the paper pitched R* there, the level one did not.
    let mut a = Governor::new(paper, path[0], Matrix3::identity()).unwrap();
    let sa = a.step(&path, 0.1, 0.05).unwrap();
    assert!(sa.reference.rotation[(2, 0)] > 0.7, "{}", sa.reference.rotation);
}

#[test]
fn governor_integrates_exactly_and_stays_in_the_local_safe_set() {
    let case = (polyline(), 0.01..3.0f64, 0.001..0.5f64, 0.1..3.0f64, 0.01..1.0f64);
    run(256, case, |(mut path, delta_e, dt, k_g, eps)| {
        let g0 = path[0];
        path.push(Point3::new(9.0, 9.0, 9.0));
        let cfg = GovernorConfig { k_g, eps, ..GovernorConfig::default() };
        let mut gov = Governor::new(cfg, g0, Matrix3::identity()).unwrap();
        let step = gov.step(&path, delta_e, dt).unwrap();
        let radius = (delta_e / (1.0 + eps)).sqrt();
        prop_assert!((step.local_safe_radius_m - radius).abs() < 1e-12);
        prop_assert!(!step.status.is_holding(), "path starts at g, so gbar exists: {:?}", step.status);
        let gbar = step.projected_goal;
        prop_assert!((gbar - g0).norm() <= radius * (1.0 + 1e-12));
        // Closed form of g' = -k_g (g - gbar) with gbar held.
        let expected = gbar + (g0 - gbar) * (-k_g * dt).exp();
        prop_assert!((step.position - expected).norm() < 1e-12);
        // The new g lies on the chord from g0 to gbar, hence in LS(g0).
        prop_assert!((step.position - g0).norm() <= (gbar - g0).norm() + 1e-12);
        prop_assert!(is_rotation(&step.reference.rotation, 1e-9));
        prop_assert_eq!(step.reference.translation, step.position.coords);
        // Two `step`s of dt / 2 equal one of dt (exactness / semigroup property) while gbar is
        // held: on the path shrunk into LS(g0) gbar is the path's end for both half steps (g
        // moves toward it, so it stays in reach), and the governor's own state carries g from
        // the first half step to the second.
        let shrink = 0.9 * radius / path.iter().map(|p| (p - g0).norm()).fold(1e-300, f64::max);
        let short: Vec<Point3<f64>> = path.iter().map(|p| g0 + (p - g0) * shrink.min(1.0)).collect();
        let end = short[short.len() - 1];
        let mut full = Governor::new(cfg, g0, Matrix3::identity()).unwrap();
        let mut halves = Governor::new(cfg, g0, Matrix3::identity()).unwrap();
        let one = full.step(&short, delta_e, dt).unwrap();
        let first = halves.step(&short, delta_e, dt / 2.0).unwrap();
        prop_assert_eq!(halves.position(), first.position);
        let second = halves.step(&short, delta_e, dt / 2.0).unwrap();
        for s in [&one, &first, &second] {
            prop_assert_eq!(s.status, GovernorStatus::PathEndInReach);
            prop_assert!((s.projected_goal - end).norm() < 1e-12);
        }
        prop_assert!(first.position != one.position, "half a step went as far as a whole one");
        prop_assert!(
            (second.position - one.position).norm() <= 1e-12 * (1.0 + (g0 - end).norm()),
            "two half steps {} vs one step {}",
            second.position,
            one.position
        );
        prop_assert!((one.position - (end + (g0 - end) * (-k_g * dt).exp())).norm() < 1e-12);
        Ok(())
    });
}

#[test]
fn governor_holds_still_without_margin_or_reachable_path() {
    let g0 = Point3::new(0.0, 0.0, 1.0);
    let path = vec![g0, Point3::new(10.0, 0.0, 1.0)];
    let mut gov = Governor::new(GovernorConfig::default(), g0, Matrix3::identity()).unwrap();
    for de in [0.0, -1.0, -1e-300] {
        let s = gov.step(&path, de, 0.1).unwrap();
        assert_eq!(s.status, GovernorStatus::HoldingNoMargin);
        assert_eq!(s.position, g0);
        assert_eq!(s.projected_goal, g0);
    }
    let far = vec![Point3::new(5.0, 5.0, 5.0), Point3::new(6.0, 5.0, 5.0)];
    let s = gov.step(&far, 1.0, 0.1).unwrap();
    assert_eq!(s.status, GovernorStatus::HoldingPathOutOfReach);
    assert_eq!(s.position, g0);
    assert_eq!(gov.step(&[], 1.0, 0.1).unwrap().status, GovernorStatus::HoldingNoPath);
    // A goal inside the safe set is reported and approached.
    let near = vec![g0, Point3::new(0.5, 0.0, 1.0)];
    let s = gov.step(&near, 4.0, 0.1).unwrap();
    assert_eq!(s.status, GovernorStatus::PathEndInReach);
    assert!(s.position.x > 0.0 && s.position.x < 0.5);
}

#[test]
fn governor_converges_to_the_goal_along_the_path() {
    let path = vec![Point3::new(0.0, 0.0, 1.0), Point3::new(4.0, 0.0, 1.0), Point3::new(4.0, 3.0, 2.0)];
    let mut gov = Governor::new(GovernorConfig::default(), path[0], Matrix3::identity()).unwrap();
    let mut last_sigma = 0.0;
    for _ in 0..2000 {
        let s = gov.step(&path, 0.25, 0.01).unwrap();
        let sigma = s.sigma.unwrap();
        assert!(sigma >= last_sigma - 1e-12, "sigma went back: {sigma} < {last_sigma}");
        last_sigma = sigma;
    }
    assert!((gov.position() - path[2]).norm() < 1e-3, "g = {}", gov.position());
}

#[test]
fn bad_parameters_and_inputs_are_errors_naming_the_field() {
    let g0 = Point3::origin();
    let id = Matrix3::identity();
    for (cfg, field) in [
        (GovernorConfig { k_g: 0.0, ..Default::default() }, "k_g"),
        (GovernorConfig { k_g: -1.0, ..Default::default() }, "k_g"),
        (GovernorConfig { k_g: f64::NAN, ..Default::default() }, "k_g"),
        (GovernorConfig { eps: 0.0, ..Default::default() }, "eps"),
        (GovernorConfig { heading_hold_distance_m: -1.0, ..Default::default() }, "heading_hold_distance_m"),
    ] {
        let e = Governor::new(cfg, g0, id).unwrap_err();
        assert!(e.to_string().contains(field), "{e}");
    }
    let mut gov = Governor::new(GovernorConfig::default(), g0, id).unwrap();
    let path = [g0, Point3::new(1.0, 0.0, 0.0)];
    let e = gov.step(&path, f64::NAN, 0.1).unwrap_err();
    assert!(matches!(e, GovernorError::NonFinite { ref field, .. } if field == "delta_e"), "{e}");
    let e = gov.step(&path, 1.0, -0.1).unwrap_err();
    assert!(e.to_string().contains("dt_s"), "{e}");
    let e = gov.step(&[g0, Point3::new(0.0, f64::INFINITY, 0.0)], 1.0, 0.1).unwrap_err();
    assert!(e.to_string().contains("path[1].y"), "{e}");
    assert!(Governor::new(GovernorConfig::default(), Point3::new(f64::NAN, 0.0, 0.0), id).is_err());
}
