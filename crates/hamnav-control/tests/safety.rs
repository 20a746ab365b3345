//! Proposition 1 as a test: whenever `Delta E(x0, x*) >= 0`, the closed loop keeps
//! `|p(t) - p*| <= dbar(p*, O)` at every step of the run, over many random cases, many of them
//! at or within rounding of `Delta E = 0`, and cases built to push the position error towards
//! the bound (all the energy kinetic, or all of it in the position error). A control group with
//! `Delta E(x0) < 0` shows that the check can fail.

use hamnav_control::{
    ControlConfig, ControlHold, Controller, Reference, RegulationOutcome, RegulationSettings, Trial,
    TrialDistribution, energy_radius_m, regulate,
};
use hamnav_hamiltonian::{Dynamics, RigidBody, VelocityState};
use hamnav_lie::nalgebra::{Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

const SEED: u64 = 7_001;

/// A case: a start, a reference and the obstacle distance `dbar` of the reference position.
struct Case {
    name: &'static str,
    start: VelocityState,
    reference: Reference,
    /// `dbar / sqrt(2 H_d(x0) / k_p)`: 1 is `Delta E(x0) = 0`.
    ratio: f64,
}

fn run(body: &RigidBody, case: &Case, settings: &RegulationSettings) -> (f64, RegulationOutcome) {
    let config = ControlConfig::paper_hexarotor();
    let mut controller = Controller::new(body, config.clone()).unwrap();
    let h0 = controller.desired_energy(&case.start, &case.reference).unwrap().total_j();
    let dbar = energy_radius_m(h0, config.gains.k_p()) * case.ratio;
    let settings = RegulationSettings { obstacle_distance_m: dbar, ..settings.clone() };
    let mut dynamics = Dynamics::new(body);
    (dbar, regulate(&mut dynamics, &mut controller, &case.start, &case.reference, &settings).unwrap())
}

fn cases(count: u64) -> Vec<Case> {
    let dist = TrialDistribution::paper_hexarotor();
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let mut out = Vec::new();
    for i in 0..count {
        let Trial { start, reference, .. } = dist.sample(SEED, i);
        let ratio = match i % 4 {
            0 => 1.0,
            1 => 1.0 + 1e-9,
            2 => 1.0 + 1e-3 * rng.random::<f64>(),
            _ => 1.0 + rng.random::<f64>(),
        };
        out.push(Case { name: "random", start, reference, ratio });
        // All the energy kinetic: at the reference pose, moving fast (up to 2 m/s, 4 rad/s).
        let v = Vector3::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5)
            .normalize()
            * (2.0 * rng.random::<f64>());
        let w = Vector3::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5)
            * 4.0;
        let kinetic = VelocityState::from_pose(reference.position_m(), reference.rotation(), &v, &w);
        out.push(Case {
            name: "kinetic",
            start: kinetic,
            reference,
            ratio: if i % 2 == 0 { 1.0 } else { 1.0 + 1e-9 },
        });
        // All the energy in the position error: at rest, at the reference attitude; the bound is
        // touched at t = 0 when Delta E(x0) = 0.
        let at_rest = VelocityState {
            q: hamnav_lie::coords_from_pose(&start.position(), reference.rotation()),
            zeta: Vector6::zeros(),
        };
        out.push(Case { name: "position", start: at_rest, reference, ratio: 1.0 });
    }
    out
}

/// Runs every case; returns, per case, (name, dbar, outcome).
fn run_all<'a>(all: &'a [Case], settings: &RegulationSettings) -> Vec<(&'a Case, f64, RegulationOutcome)> {
    let body = RigidBody::paper_hexarotor();
    all.par_iter()
        .map(|c| {
            let (dbar, out) = run(&body, c, settings);
            (c, dbar, out)
        })
        .collect()
}

fn report(label: &str, results: &[(&Case, f64, RegulationOutcome)]) -> f64 {
    let mut tightest: Vec<(f64, &str)> = Vec::new();
    let mut min_margin_rel = f64::INFINITY;
    for (case, dbar, out) in results {
        // Every step: |p(t) - p*| - dbar <= 0, up to the rounding of dbar itself.
        assert!(
            out.max_bound_violation_m <= 4.0 * f64::EPSILON * dbar,
            "{label}: {} case, dbar {dbar}: |p - p*| exceeded dbar by {:e} m",
            case.name,
            out.max_bound_violation_m
        );
        assert!(out.initial_safety_margin_m2 >= -4.0 * f64::EPSILON * dbar * dbar);
        min_margin_rel = min_margin_rel.min(out.min_safety_margin_m2 / (dbar * dbar));
        tightest.push((-out.max_bound_violation_m / dbar, case.name));
    }
    tightest.sort_by(|a, b| a.0.total_cmp(&b.0));
    let near: Vec<String> = tightest.iter().take(4).map(|(s, n)| format!("{n} {s:.1e}")).collect();
    let touching = tightest.iter().filter(|(s, _)| *s < 1e-6).count();
    println!(
        "{label}: {} runs with Delta E(x0) >= 0, |p - p*| <= dbar at every step; smallest slacks (dbar - max |p - p*|) / dbar: {}; {touching} runs within 1e-6 dbar of the bound; min over runs of min_t Delta E / dbar^2 = {min_margin_rel:.2e}",
        results.len(),
        near.join(", ")
    );
    // The cases reach the boundary, so the check is not vacuous.
    assert!(touching > 10);
    // A kinetic case is, in position, a damped oscillator (omega_n = sqrt(k_p / m), damping
    // ratio z = k_v / (2 sqrt(k_p m)) = 0.76) launched from p*, whose largest excursion is
    // exp(-z phi / sqrt(1 - z^2)), phi = atan(sqrt(1 - z^2) / z), about 0.44 of the energy
    // radius sqrt(2 T / k_p): a slack of about 0.56.
    let kinetic_slack = tightest.iter().filter(|(_, n)| *n == "kinetic").map(|(s, _)| *s).fold(1.0, f64::min);
    let random_slack = tightest.iter().filter(|(_, n)| *n == "random").map(|(s, _)| *s).fold(1.0, f64::min);
    println!(
        "{label}: smallest slack of a kinetic case {kinetic_slack:.3}, of a random case {random_slack:.3}"
    );
    assert!(
        kinetic_slack < 0.6,
        "kinetic cases should travel a good part of the way to dbar: {kinetic_slack}"
    );
    min_margin_rel
}

/// The closed loop of eq. (cls_nln) itself (the input recomputed at every integrator stage):
/// the position bound holds at every step and the safe set `{Delta E >= 0}` is forward
/// invariant up to rounding.
#[test]
fn proposition_1_holds_for_the_closed_loop() {
    let settings = RegulationSettings {
        duration_s: 8.0,
        hold: ControlHold::Continuous,
        ..RegulationSettings::paper_hexarotor()
    };
    let all = cases(60);
    let results = run_all(&all, &settings);
    let min_margin_rel = report("closed loop", &results);
    assert!(min_margin_rel >= -8.0 * f64::EPSILON, "{min_margin_rel:e}");
}

/// The simulator's loop (the input computed every 2 ms and held): the position bound holds at
/// every step. The sampled loop is not exactly the closed loop, and `Delta E` can dip below
/// zero by the hold's `O(h^4)` rise of `H_d` from rest (`zero_order_hold_from_rest_is_h_to_the_4`
/// in closed_loop.rs; about 3e-10 dbar^2 here), so a governor sampling at this rate should keep
/// a margin of that order (the paper's `(1 + eps)^-1`).
#[test]
fn proposition_1_holds_for_the_sampled_loop() {
    // 8 s: the largest excursions happen in the first second; afterwards H_d, and with it the
    // bound sqrt(2 H_d / k_p), keeps shrinking.
    let settings = RegulationSettings { duration_s: 8.0, ..RegulationSettings::paper_hexarotor() };
    let all = cases(120);
    let results = run_all(&all, &settings);
    let min_margin_rel = report("input held over 2 ms", &results);
    assert!(min_margin_rel >= -1e-9, "{min_margin_rel:e}");
}

/// The control group: with `Delta E(x0) < 0` (dbar well below the energy radius) the position
/// does leave the ball of radius dbar in many runs.
#[test]
fn without_a_non_negative_margin_the_bound_can_fail() {
    let body = RigidBody::paper_hexarotor();
    let settings = RegulationSettings { duration_s: 4.0, ..RegulationSettings::paper_hexarotor() };
    let all: Vec<Case> =
        cases(20).into_iter().filter(|c| c.name == "kinetic").map(|c| Case { ratio: 0.3, ..c }).collect();
    let violated = all.par_iter().filter(|c| run(&body, c, &settings).1.max_bound_violation_m > 0.0).count();
    println!(
        "Delta E(x0) < 0 (dbar = 0.3 of the energy radius): {violated} of {} runs left the ball",
        all.len()
    );
    assert!(violated > all.len() / 2);
}
