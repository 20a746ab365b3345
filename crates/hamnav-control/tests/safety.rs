//! Proposition 1 as a test: whenever `Delta E(x0, x*) >= 0`, the closed loop keeps
//! `|p(t) - p*| <= dbar(p*, O)` at every step of the run, over many random cases, many of them
//! at or within rounding of `Delta E = 0`, and cases built to push the position error towards
//! the bound (all the energy kinetic, or all of it in the position error). A control group with
//! `Delta E(x0) < 0` shows that the check can fail.
//!
//! With the navigation loop's hold (the input computed at 120 Hz and held over four 480 Hz
//! RKMK4 steps, docs/held-input.md): over every period `2 H_d / k_p` rises by no more than
//! `HeldInput::energy_rise_m2`, and the position stays within `dbar^2` plus the bounds summed
//! so far; the bound is within a factor 2 of the rise at the zero-order hold's worst case, and
//! a hold four times longer than the bound's period is caught.

mod common;

use common::{CONTROL_PERIOD_S, SUBSTEPS, hold_period};
use hamnav_control::{
    ControlConfig, ControlHold, Controller, HeldInput, Reference, RegulationOutcome, RegulationSettings,
    Trial, TrialDistribution, energy_radius_m, regulate,
};
use hamnav_hamiltonian::{Dynamics, MomentumState, RigidBody, VelocityState};
use hamnav_lie::nalgebra::{Vector3, Vector6};
use hamnav_lie::so3_exp;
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

/// What one run with a held input measured (m^2 throughout).
#[derive(Debug, Default)]
struct Held {
    periods: usize,
    /// Periods over which `2 H_d / k_p` rose above its start value at some physics step by more
    /// than rounding.
    rising_periods: usize,
    /// The largest rise over a period divided by the bound of that period.
    worst_ratio: f64,
    /// The largest `rise - bound` (must not be positive beyond rounding).
    worst_excess_m2: f64,
    /// The largest bound of a period, and their sum over the run.
    max_bound_m2: f64,
    allowance_m2: f64,
    /// `max_t |p - p*|^2 - dbar^2`: Proposition 1 for the continuous loop says `<= 0`.
    max_bound_violation_m2: f64,
    /// `max_t |p - p*|^2 - dbar^2 - sum of the bounds so far` (must not be positive).
    max_sampled_violation_m2: f64,
    /// `min_k Delta E(x_k)` and `min_k Delta E(x_k) + sum_{j<k} bound_j`.
    min_margin_m2: f64,
    min_margin_with_allowance_m2: f64,
    /// The rounding allowance of the run.
    round_m2: f64,
}

/// The case flown as the navigation loop flies it: the input computed every
/// `substeps / 480` s and held over `substeps` physics steps of 1/480 s, the bound taken for
/// `CONTROL_PERIOD_S` (so `substeps = 4` is the shipped hold and 16 a hold four times too long
/// for its bound).
fn fly_held(body: &RigidBody, case: &Case, duration_s: f64, substeps: usize) -> (f64, Held) {
    let config = ControlConfig::paper_hexarotor();
    let k_p = config.gains.k_p();
    let plant = HeldInput::for_body(body).unwrap();
    let mut controller = Controller::new(body, config.clone()).unwrap();
    let h0 = controller.desired_energy(&case.start, &case.reference).unwrap().total_j();
    let dbar = energy_radius_m(h0, k_p) * case.ratio;
    // Rounding: H_d's attitude term is a difference of traces of size tr(K_R), so its rounding
    // error is a few eps tr(K_R) whatever H_d is.
    let round = 64.0 * f64::EPSILON * (dbar * dbar + 2.0 * config.gains.k_r().trace() / k_p);
    let mut dynamics = Dynamics::new(body);
    let mut x = dynamics.to_momentum(&case.start).unwrap();
    let period_s = CONTROL_PERIOD_S * substeps as f64 / SUBSTEPS as f64;
    let mut held = Held {
        worst_excess_m2: f64::NEG_INFINITY,
        max_bound_violation_m2: f64::NEG_INFINITY,
        max_sampled_violation_m2: f64::NEG_INFINITY,
        min_margin_m2: f64::INFINITY,
        min_margin_with_allowance_m2: f64::INFINITY,
        ..Held::default()
    };
    held.round_m2 = round;
    let periods = (duration_s / period_s).round() as usize;
    let mut states: Vec<MomentumState> = Vec::with_capacity(substeps);
    for _ in 0..periods {
        let seen = dynamics.to_velocity(&x);
        let out = controller.compute(&seen, &case.reference, dbar).unwrap();
        let start_m2 = 2.0 * out.desired_hamiltonian_j / k_p;
        let bound = controller.held_rise_m2(&plant, &seen, &out, CONTROL_PERIOD_S).unwrap();
        held.min_margin_m2 = held.min_margin_m2.min(out.margin.safety_margin_m2);
        held.min_margin_with_allowance_m2 =
            held.min_margin_with_allowance_m2.min(out.margin.safety_margin_m2 + held.allowance_m2);
        held.allowance_m2 += bound;
        held.max_bound_m2 = held.max_bound_m2.max(bound);
        states.clear();
        x = hold_period(&mut dynamics, &x, out.u(), period_s, substeps, |s| states.push(*s));
        let mut rise = f64::NEG_INFINITY;
        for s in &states {
            let v = dynamics.to_velocity(s);
            let now_m2 = 2.0 * controller.desired_energy(&v, &case.reference).unwrap().total_j() / k_p;
            rise = rise.max(now_m2 - start_m2);
            let e2 = (v.position() - case.reference.position_m()).norm_squared();
            held.max_bound_violation_m2 = held.max_bound_violation_m2.max(e2 - dbar * dbar);
            held.max_sampled_violation_m2 =
                held.max_sampled_violation_m2.max(e2 - dbar * dbar - held.allowance_m2 - round);
        }
        held.periods += 1;
        held.worst_excess_m2 = held.worst_excess_m2.max(rise - bound - round);
        if rise > round {
            held.rising_periods += 1;
            held.worst_ratio = held.worst_ratio.max(rise / bound);
        }
    }
    (dbar, held)
}

/// The property with the shipped hold (1/120 s over four RKMK4 steps): over every period the
/// rise of `2 H_d / k_p` at every physics step is within `HeldInput::energy_rise_m2`; the
/// position stays within `dbar^2` plus the bounds so far, and `Delta E(x_k)` plus the bounds
/// so far never goes negative (the sampled Proposition 1 of docs/held-input.md).
#[test]
fn proposition_1_with_the_shipped_hold() {
    let body = RigidBody::paper_hexarotor();
    let all = cases(60);
    let start = std::time::Instant::now();
    let results: Vec<(&Case, f64, Held)> = all
        .par_iter()
        .map(|c| {
            let (dbar, h) = fly_held(&body, c, 8.0, SUBSTEPS);
            (c, dbar, h)
        })
        .collect();
    let (mut periods, mut rising, mut worst_ratio, mut max_bound) = (0, 0, 0.0f64, 0.0f64);
    let (mut left_ball, mut worst_left, mut negative, mut worst_negative) = (0, 0.0f64, 0, 0.0f64);
    let mut worst_allowance_rel = 0.0f64;
    for (case, dbar, h) in &results {
        let d2 = dbar * dbar;
        assert!(
            h.worst_excess_m2 <= 0.0,
            "{} case: 2 H_d / k_p rose {:e} m^2 above the held-input bound: {h:?}",
            case.name,
            h.worst_excess_m2
        );
        assert!(
            h.max_sampled_violation_m2 <= 0.0,
            "{} case: |p - p*|^2 exceeded dbar^2 plus the bounds by {:e} m^2",
            case.name,
            h.max_sampled_violation_m2
        );
        assert!(
            h.min_margin_with_allowance_m2 >= -h.round_m2,
            "{} case: Delta E plus the bounds reached {:e} m^2",
            case.name,
            h.min_margin_with_allowance_m2
        );
        periods += h.periods;
        rising += h.rising_periods;
        worst_ratio = worst_ratio.max(h.worst_ratio);
        max_bound = max_bound.max(h.max_bound_m2 / d2);
        worst_allowance_rel = worst_allowance_rel.max(h.allowance_m2 / d2);
        if h.max_bound_violation_m2 > 0.0 {
            left_ball += 1;
            worst_left = worst_left.max(h.max_bound_violation_m2 / d2);
        }
        if h.min_margin_m2 < 0.0 {
            negative += 1;
            worst_negative = worst_negative.min(h.min_margin_m2 / d2);
        }
    }
    println!(
        "shipped hold, {} runs ({periods} periods) in {:.2?}: 2 H_d / k_p rose over {rising} periods, by at most {worst_ratio:.3} of the bound; largest bound {max_bound:.2e} dbar^2, largest sum of bounds over a run {worst_allowance_rel:.2e} dbar^2; |p - p*| > dbar in {left_ball} runs (by at most {worst_left:.2e} dbar^2); Delta E(x_k) < 0 in {negative} runs (at least {worst_negative:.2e} dbar^2)",
        results.len(),
        start.elapsed()
    );
    // The hold does raise the energy (so the bound is exercised), and the worst rise is a
    // sizeable part of its bound somewhere.
    assert!(rising > 0 && worst_ratio > 0.01, "{rising} rising periods, worst ratio {worst_ratio}");
}

/// The zero-order hold's worst case (closed_loop.rs, `zero_order_hold_worst_case_is_h_cubed`)
/// at the shipped period: at rest at the reference attitude, offset in position, with the
/// velocity `zeta_k = -h a / 4` (`a` the closed-loop acceleration at rest), the held period
/// raises `2 H_d / k_p` by about `h^3 a^T K_d a / (8 k_p)`. The bound holds and is within a
/// factor 2 of it, so the bound halved fails there; and the property test of
/// `proposition_1_with_the_shipped_hold` run with a hold four times longer than the bound's
/// period reports rises above the bound.
#[test]
fn the_held_energy_bound_is_tight_and_breaks_are_caught() {
    let body = RigidBody::paper_hexarotor();
    let config = ControlConfig::paper_hexarotor();
    let k_p = config.gains.k_p();
    let plant = HeldInput::for_body(&body).unwrap();
    let mut controller = Controller::new(&body, config.clone()).unwrap();
    let mut dynamics = Dynamics::new(&body);
    let h = CONTROL_PERIOD_S;
    let rotation = so3_exp(&Vector3::new(0.2, 0.1, -0.4));
    let reference = Reference::new(Vector3::new(0.5, -0.3, 1.0), rotation).unwrap();
    let rest = VelocityState::from_pose(
        &Vector3::new(-0.5, 0.4, 0.6),
        &rotation,
        &Vector3::zeros(),
        &Vector3::zeros(),
    );
    let at_rest = controller.compute(&rest, &reference, f64::INFINITY).unwrap();
    let a = dynamics.velocity_rate(&rest, at_rest.u()).unwrap().1;
    let x = VelocityState { q: rest.q, zeta: -a * (h / 4.0) };
    let out = controller.compute(&x, &reference, f64::INFINITY).unwrap();
    let bound = controller.held_rise_m2(&plant, &x, &out, h).unwrap();
    let xm = dynamics.to_momentum(&x).unwrap();
    let mut states = Vec::new();
    hold_period(&mut dynamics, &xm, out.u(), h, SUBSTEPS, |s| states.push(*s));
    let rise = states
        .iter()
        .map(|s| {
            2.0 * controller.desired_energy(&dynamics.to_velocity(s), &reference).unwrap().total_j() / k_p
                - 2.0 * out.desired_hamiltonian_j / k_p
        })
        .fold(f64::NEG_INFINITY, f64::max);
    let predicted = h.powi(3) * a.dot(&(config.gains.damping() * a)) / (8.0 * k_p);
    println!(
        "worst case at h = 1/120 s: 2 H_d / k_p rose {rise:.4e} m^2 (predicted {predicted:.4e}), bound {bound:.4e} m^2 ({:.3} of it)",
        rise / bound
    );
    assert!(rise <= bound, "{rise:e} > {bound:e}");
    assert!(rise > 0.5 * bound, "the bound is loose here: {rise:e} vs {bound:e}");

    // At rest at the reference nothing moves and the bound is 0 (but for the rounding of the
    // gravity compensation).
    let hover =
        VelocityState::from_pose(reference.position_m(), &rotation, &Vector3::zeros(), &Vector3::zeros());
    let out = controller.compute(&hover, &reference, f64::INFINITY).unwrap();
    let at_hover = controller.held_rise_m2(&plant, &hover, &out, h).unwrap();
    assert!(at_hover <= 1e-30, "{at_hover:e}");

    // A hold four times longer than the period the bound is taken for.
    let all: Vec<Case> = cases(4);
    let excess: Vec<f64> =
        all.par_iter().map(|c| fly_held(&body, c, 2.0, 4 * SUBSTEPS).1.worst_excess_m2).collect();
    let caught = excess.iter().filter(|e| **e > 0.0).count();
    println!(
        "hold 4x longer than the bound's period: {caught} of {} runs rose above the bound (by up to {:.3e} m^2)",
        all.len(),
        excess.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    );
    assert!(caught > 0, "the property test misses a hold 4x too long for its bound");
}
