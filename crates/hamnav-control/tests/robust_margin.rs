//! The conservative margin of `RobustMargin` as a property of the closed loop: the true
//! hexarotor under the IDA-PBC controller with the reference held, pushed by a force of norm up
//! to the design bound `delta` (constant in worst-case directions, pumping along the velocity,
//! pushing outwards along the position error, and seeded random gusts clipped to the bound),
//! flown as the navigation loop flies it (the input computed at 120 Hz and held over four
//! 480 Hz RKMK4 steps, the force changing at every physics step). Over every control period
//! the certified radius `rho^2` rises by no more than `HeldInput::robust_rise_m2`
//! (docs/held-input.md), so at every physics step `|p(t) - p*|^2 <= rho^2(t0)` plus the bounds
//! summed so far, and `rho^2(t)` is no larger than that either. A control group shows the
//! nominal radius `sqrt(2 H_d / k_p)` does not hold under the same disturbances (from rest it
//! is 0).

mod common;

use common::{CONTROL_PERIOD_S, SUBSTEPS};
use hamnav_control::{ControlConfig, Controller, HeldInput, MarginRule, Reference, RobustMargin};
use hamnav_hamiltonian::{Dynamics, Integrator, RigidBody, VelocityState};
use hamnav_lie::nalgebra::{Matrix3, Vector3, Vector6};
use hamnav_lie::so3_exp;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DURATION_S: f64 = 5.0;
const BOUND_N: f64 = 0.02;

#[derive(Clone, Copy, Debug)]
enum Push {
    /// A constant world-frame force along this unit direction.
    Constant([f64; 3]),
    /// Along the world velocity (pumps energy in at the largest rate the bound allows).
    AlongVelocity,
    /// Along the position error (pushes away from the reference).
    Outwards,
    /// Seeded gusts: a random walk of the force, clipped to the bound.
    Gusts(u64),
}

#[derive(Debug)]
struct Outcome {
    /// The largest `|p - p*|^2 / rho^2(t0)` over the run.
    worst_ratio: f64,
    /// The largest `rho^2(t) / rho^2(t0)`.
    worst_radius_growth: f64,
    /// The largest `|p - p*|^2 / (2 H_d(t0) / k_p)` (the nominal certificate).
    worst_nominal_ratio: f64,
    /// The largest rise of `rho^2` over a period less that period's bound, m^2 (must not be
    /// positive beyond rounding).
    worst_excess_m2: f64,
    /// Periods over which `rho^2` rose at some physics step, and the largest rise over its
    /// bound.
    rising_periods: usize,
    worst_rise_ratio: f64,
    /// The sum of the bounds over the run, m^2.
    allowance_m2: f64,
    /// The largest `|p - p*|^2 - rho^2(t0) - sum of the bounds so far`, and the same for
    /// `rho^2(t)`, m^2 (must not be positive beyond rounding).
    worst_sampled_m2: f64,
}

/// Flies a start with the input held over `substeps` physics steps of 1/480 s (4: the shipped
/// hold) and the bound taken for one control period.
fn fly(start: &VelocityState, reference: &Reference, push: Push, substeps: usize) -> Outcome {
    let body = RigidBody::paper_hexarotor();
    let config = ControlConfig::paper_hexarotor();
    let robust = RobustMargin::new(BOUND_N, body.mass_kg(), body.inertia_kg_m2(), &config.gains).unwrap();
    let rule = MarginRule::Robust(robust);
    let (trace_k_r, k_p) = (config.gains.k_r().trace(), config.gains.k_p());
    let mut controller = Controller::new(&body, config.clone()).unwrap().with_margin(rule.clone());
    let mut checker = Controller::new(&body, config).unwrap().with_margin(rule);
    let held = HeldInput::for_body(&body).unwrap();
    let mut plant = Dynamics::new(&body);
    let mut x = plant.to_momentum(start).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(match push {
        Push::Gusts(s) => s,
        _ => 0,
    });
    let mut gust = Vector3::zeros();
    let dt = CONTROL_PERIOD_S / SUBSTEPS as f64;
    let periods = (DURATION_S / (dt * substeps as f64)).round() as usize;
    let (mut rho0_m2, mut nominal0_m2) = (0.0, 0.0);
    let mut out = Outcome {
        worst_ratio: 0.0,
        worst_radius_growth: 0.0,
        worst_nominal_ratio: 0.0,
        worst_excess_m2: f64::NEG_INFINITY,
        rising_periods: 0,
        worst_rise_ratio: 0.0,
        allowance_m2: 0.0,
        worst_sampled_m2: f64::NEG_INFINITY,
    };
    for k in 0..periods {
        let seen = plant.to_velocity(&x);
        // dbar does not enter the certified radius; 10 m keeps the margin positive.
        let c = controller.compute(&seen, reference, 10.0).unwrap();
        let rho_m2 = c.margin.certified_radius_m * c.margin.certified_radius_m;
        if k == 0 {
            rho0_m2 = rho_m2;
            nominal0_m2 = c.margin.energy_radius_m * c.margin.energy_radius_m;
        }
        let bound = controller.held_rise_m2(&held, &seen, &c, CONTROL_PERIOD_S).unwrap();
        out.allowance_m2 += bound;
        // H_R's attitude term is a difference of traces of size tr(K_R) (rounding a few eps
        // tr(K_R)).
        let round = 64.0 * f64::EPSILON * (rho0_m2 + 2.0 * trace_k_r / k_p);
        let mut rise = f64::NEG_INFINITY;
        let u = c.u();
        for _ in 0..substeps {
            let now = plant.to_velocity(&x);
            let r = now.rotation();
            let v_world = r * now.zeta.fixed_rows::<3>(0);
            let along =
                |u: Vector3<f64>| if u.norm() > 1e-12 { u.normalize() * BOUND_N } else { Vector3::zeros() };
            let f_world = match push {
                Push::Constant(d) => Vector3::from(d).normalize() * BOUND_N,
                Push::AlongVelocity => along(v_world),
                Push::Outwards => along(now.position() - reference.position_m()),
                Push::Gusts(_) => {
                    let kick = Vector3::new(rng.random::<f64>(), rng.random::<f64>(), rng.random::<f64>())
                        .map(|u| 2.0 * u - 1.0);
                    gust += kick * (0.2 * BOUND_N);
                    if gust.norm() > BOUND_N {
                        gust *= BOUND_N / gust.norm();
                    }
                    gust
                }
            };
            let f_body = r.transpose() * f_world;
            let wrench = Vector6::new(u[0] + f_body.x, u[1] + f_body.y, u[2] + f_body.z, u[3], u[4], u[5]);
            x = plant.step_momentum(&x, wrench.as_slice(), dt, Integrator::LieRk4);
            let after = checker.compute(&plant.to_velocity(&x), reference, 10.0).unwrap();
            let now_m2 = after.margin.certified_radius_m * after.margin.certified_radius_m;
            rise = rise.max(now_m2 - rho_m2);
            let e2 = after.position_error_m.norm_squared();
            out.worst_ratio = out.worst_ratio.max(e2 / rho0_m2);
            out.worst_radius_growth = out.worst_radius_growth.max(now_m2 / rho0_m2);
            out.worst_nominal_ratio = out.worst_nominal_ratio.max(e2 / nominal0_m2);
            out.worst_sampled_m2 =
                out.worst_sampled_m2.max(e2.max(now_m2) - rho0_m2 - out.allowance_m2 - round);
        }
        out.worst_excess_m2 = out.worst_excess_m2.max(rise - bound - round);
        if rise > round {
            out.rising_periods += 1;
            out.worst_rise_ratio = out.worst_rise_ratio.max(rise / bound);
        }
    }
    out
}

fn starts() -> Vec<(&'static str, VelocityState, Reference)> {
    let reference =
        Reference::new(Vector3::new(0.5, -0.2, 1.0), so3_exp(&Vector3::new(0.0, 0.0, 0.4))).unwrap();
    let at = |p: Vector3<f64>, r: Matrix3<f64>, v: Vector3<f64>, w: Vector3<f64>| {
        VelocityState::from_pose(&p, &r, &v, &w)
    };
    vec![
        (
            "at rest at the reference",
            at(*reference.position_m(), *reference.rotation(), Vector3::zeros(), Vector3::zeros()),
            reference,
        ),
        (
            "moving away",
            at(*reference.position_m(), *reference.rotation(), Vector3::new(0.4, 0.1, 0.0), Vector3::zeros()),
            reference,
        ),
        (
            "offset at rest",
            at(
                reference.position_m() + Vector3::new(0.0, 0.3, 0.0),
                *reference.rotation(),
                Vector3::zeros(),
                Vector3::zeros(),
            ),
            reference,
        ),
        (
            "turning and moving",
            at(
                reference.position_m() + Vector3::new(0.05, 0.0, -0.05),
                so3_exp(&Vector3::new(0.2, -0.1, -0.3)),
                Vector3::new(0.0, 0.15, 0.1),
                Vector3::new(1.0, -2.0, 3.0),
            ),
            reference,
        ),
    ]
}

const PUSHES: [Push; 7] = [
    Push::Constant([1.0, 0.0, 0.0]),
    Push::Constant([0.0, 1.0, 0.0]),
    Push::Constant([0.0, 0.0, -1.0]),
    Push::AlongVelocity,
    Push::Outwards,
    Push::Gusts(1),
    Push::Gusts(2),
];

#[test]
fn the_certified_set_holds_under_forces_up_to_the_bound() {
    let start = std::time::Instant::now();
    let runs: Vec<(&str, Push, Outcome)> = starts()
        .into_iter()
        .flat_map(|(name, start, reference)| {
            PUSHES.map(|push| (name, push, fly(&start, &reference, push, SUBSTEPS)))
        })
        .collect();
    let (mut nominal_broken, mut rising, mut worst_rise_ratio) = (0, 0, 0.0f64);
    let (mut left, mut grew, mut worst_ratio, mut worst_growth, mut worst_allowance) =
        (0, 0, 0.0f64, 0.0f64, 0.0f64);
    for (name, push, o) in &runs {
        assert!(
            o.worst_excess_m2 <= 0.0,
            "{name}, {push:?}: rho^2 rose {:e} m^2 above the held-input bound",
            o.worst_excess_m2
        );
        assert!(
            o.worst_sampled_m2 <= 0.0,
            "{name}, {push:?}: |p - p*|^2 or rho^2 exceeded rho^2(t0) plus the bounds by {:e} m^2",
            o.worst_sampled_m2
        );
        nominal_broken += usize::from(o.worst_nominal_ratio > 1.0);
        rising += o.rising_periods;
        worst_rise_ratio = worst_rise_ratio.max(o.worst_rise_ratio);
        left += usize::from(o.worst_ratio > 1.0);
        grew += usize::from(o.worst_radius_growth > 1.0);
        worst_ratio = worst_ratio.max(o.worst_ratio);
        worst_growth = worst_growth.max(o.worst_radius_growth);
        worst_allowance = worst_allowance.max(o.allowance_m2);
    }
    println!(
        "{} runs with the shipped hold in {:.2?}: rho^2 rose over {rising} periods, by at most {worst_rise_ratio:.3e} of the bound; largest sum of bounds over a run {worst_allowance:.3e} m^2; max |p - p*|^2 / rho^2(t0) {worst_ratio:.4} ({left} runs above 1), max rho^2(t) / rho^2(t0) {worst_growth:.12} ({grew} runs above 1)",
        runs.len(),
        start.elapsed()
    );
    // The nominal certificate assumes no force: it fails at least in the five runs that start
    // at rest at the reference and are pushed (its radius is 0 there); the energetic starts
    // have room to spare within 5 s.
    assert!(nominal_broken >= 5, "the nominal radius was exceeded in only {nominal_broken} runs");
}

/// The margin is tight to within its conservatism: a constant force at the bound drives the
/// robot, from rest at the reference, to `delta / k_p` at least (its steady offset), which is
/// a sizeable part of the certified radius.
#[test]
fn the_certified_radius_is_not_vacuous() {
    let (name, start, reference) = starts().remove(0);
    let o = fly(&start, &reference, Push::Constant([1.0, 0.0, 0.0]), SUBSTEPS);
    // (delta / k_p)^2 / rho^2 with rho about 9.7 delta: about 0.17.
    assert!(o.worst_ratio > 0.15, "{name}: {}", o.worst_ratio);
}

/// The zero-order hold's worst case (closed_loop.rs, safety.rs) for the robust radius. Its
/// translational rows fall wherever the cross term `eps m e . v` works, so the radius rises
/// under the hold through the attitude term `2 H_R / k_p`: at the reference position, at rest,
/// with an attitude error and the angular velocity `-h alpha / 4` (`alpha` the closed-loop
/// angular acceleration at rest), no force. There the held period raises `rho^2` by more than
/// half of `HeldInput::robust_rise_m2` (so the bound halved fails) and not beyond it; the same
/// input held four times longer raises it above the bound.
#[test]
fn the_held_robust_bound_is_tight_and_breaks_are_caught() {
    let body = RigidBody::paper_hexarotor();
    let config = ControlConfig::paper_hexarotor();
    let robust = RobustMargin::new(BOUND_N, body.mass_kg(), body.inertia_kg_m2(), &config.gains).unwrap();
    let mut controller =
        Controller::new(&body, config.clone()).unwrap().with_margin(MarginRule::Robust(robust));
    let held = HeldInput::for_body(&body).unwrap();
    let mut plant = Dynamics::new(&body);
    let h = CONTROL_PERIOD_S;
    let reference =
        Reference::new(Vector3::new(0.5, -0.3, 1.0), so3_exp(&Vector3::new(0.0, 0.0, 0.4))).unwrap();
    let rest = VelocityState::from_pose(
        reference.position_m(),
        &so3_exp(&Vector3::new(0.3, -0.2, 0.5)),
        &Vector3::zeros(),
        &Vector3::zeros(),
    );
    let at_rest = controller.compute(&rest, &reference, 10.0).unwrap();
    let a = plant.velocity_rate(&rest, at_rest.u()).unwrap().1;
    let x = VelocityState { q: rest.q, zeta: -a * (h / 4.0) };
    let out = controller.compute(&x, &reference, 10.0).unwrap();
    let start_m2 = out.margin.certified_radius_m * out.margin.certified_radius_m;
    let bound = controller.held_rise_m2(&held, &x, &out, h).unwrap();
    let xm = plant.to_momentum(&x).unwrap();
    let mut rise_over = |substeps: usize, controller: &mut Controller<&RigidBody>| {
        let mut states = Vec::new();
        common::hold_period(&mut plant, &xm, out.u(), h * substeps as f64 / SUBSTEPS as f64, substeps, |s| {
            states.push(*s)
        });
        states
            .iter()
            .map(|s| {
                let c = controller.compute(&Dynamics::new(&body).to_velocity(s), &reference, 10.0).unwrap();
                c.margin.certified_radius_m * c.margin.certified_radius_m - start_m2
            })
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let rise = rise_over(SUBSTEPS, &mut controller);
    let long = rise_over(4 * SUBSTEPS, &mut controller);
    println!(
        "robust worst case at h = 1/120 s: rho^2 = {start_m2:.4e} m^2 rose {rise:.4e} m^2, bound {bound:.4e} m^2 ({:.3} of it); held 4x longer it rose {long:.4e} m^2",
        rise / bound
    );
    assert!(rise <= bound, "{rise:e} > {bound:e}");
    assert!(rise > 0.5 * bound, "the bound is loose here: {rise:e} vs {bound:e}");
    assert!(long > bound, "a hold 4x longer went unnoticed: {long:e} <= {bound:e}");
}
