//! Closed-loop regulation (Lemma 1, section 4.1): convergence from 200 random states with the
//! true model, `H_d` non-increasing between control steps up to the integrator's error (and
//! the zero-order hold's worst case quantified), the numerical `dH_d/dt` against
//! `-p^T M^-1 K_d M^-1 p` for the true model and for a model whose `M^-1(q)`, `B(q)` and `U(q)`
//! all vary with `q`, and the generic helper with a controller model that differs from the plant.

mod common;

use common::WarpedBody;
use hamnav_control::{
    ControlConfig, ControlHold, Controller, Reference, RegulationSettings, RegulationStatus,
    TrialDistribution, regulate, run_trials,
};
use hamnav_hamiltonian::{
    Dynamics, HamiltonianModel, Integrator, ModelConfig, MomentumState, NeuralHamiltonian, RigidBody,
    STANDARD_GRAVITY_M_S2, VelocityState, rkmk4,
};
use hamnav_lie::nalgebra::{Matrix6, Vector3, Vector6};
use hamnav_lie::{Vector12, q_cross, so3_exp};

const SEED: u64 = 20_220_101;
const EPS: f64 = f64::EPSILON;

#[test]
fn converges_from_200_random_states_with_the_true_model() {
    let body = RigidBody::paper_hexarotor();
    let config = ControlConfig::paper_hexarotor();
    // 20 s at a 2 ms physics step, the input computed at every step and held over it (a
    // 500 Hz digital controller, as the simulator applies it), RKMK4.
    let settings = RegulationSettings::paper_hexarotor();
    let start = std::time::Instant::now();
    let results =
        run_trials(&body, &body, &config, &TrialDistribution::paper_hexarotor(), SEED, 200, &settings, 2)
            .unwrap();
    let elapsed = start.elapsed();
    assert_eq!(results.len(), 200);
    let (mut worst_p, mut worst_r, mut worst_settle, mut worst_rel_increase) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (trial, out) in &results {
        assert_eq!(out.status, RegulationStatus::Converged, "trial {}: {out:?}", trial.index);
        worst_p = worst_p.max(out.final_position_error_m);
        worst_r = worst_r.max(out.final_attitude_error_rad);
        worst_settle = worst_settle.max(out.settling_time_s.unwrap());
        let rel = out.max_desired_hamiltonian_increase_j / out.initial_desired_hamiltonian_j;
        worst_rel_increase = worst_rel_increase.max(rel);
        // H_d never increases over a control step by more than rounding: stricter than "up to
        // the integrator's error" (whose one-step estimate is ~1e-11 J at this step size, see
        // every_increase_is_within_the_integrators_error).
        assert!(rel <= 8.0 * EPS, "trial {}: H_d rose by {rel:e} of H_d(0) in one step", trial.index);
    }
    println!(
        "200 runs in {elapsed:.2?}: worst final position error {worst_p:.3e} m, attitude {:.3e} deg, worst settling time {worst_settle:.2} s, max H_d increase per step {worst_rel_increase:.3e} of H_d(0)",
        worst_r.to_degrees()
    );
    assert!(worst_p < 1e-3 && worst_r < 0.1f64.to_radians() && worst_settle <= 20.0);
}

/// Step doubling estimates the integrator's one-step error in `H_d`; every increase of `H_d`
/// over a step stays within it (plus rounding), with the input held (the simulator's way) and
/// with the input recomputed at every stage (the closed-loop ODE itself).
#[test]
fn every_increase_is_within_the_integrators_error() {
    let body = RigidBody::paper_hexarotor();
    let config = ControlConfig::paper_hexarotor();
    for hold in [ControlHold::ZeroOrderHold, ControlHold::Continuous] {
        for integrator in [Integrator::LieRk4, Integrator::Rk4] {
            let settings = RegulationSettings {
                dt_s: 4e-3,
                duration_s: 8.0,
                hold,
                integrator,
                estimate_step_error: true,
                ..RegulationSettings::paper_hexarotor()
            };
            let results = run_trials(
                &body,
                &body,
                &config,
                &TrialDistribution::paper_hexarotor(),
                SEED + 1,
                24,
                &settings,
                2,
            )
            .unwrap();
            let (mut inc, mut est, mut beyond) = (0.0f64, 0.0f64, f64::NEG_INFINITY);
            for (trial, o) in &results {
                let h0 = o.initial_desired_hamiltonian_j;
                let b = o.max_increase_beyond_estimate_j.unwrap();
                assert!(
                    b <= 8.0 * EPS * h0,
                    "{hold:?} {integrator:?} trial {}: rose {b:e} J beyond the estimate",
                    trial.index
                );
                inc = inc.max(o.max_desired_hamiltonian_increase_j / h0);
                est = est.max(o.max_step_error_estimate_j.unwrap() / h0);
                beyond = beyond.max(b / h0);
            }
            println!(
                "{hold:?} {integrator:?} dt 4 ms: max H_d increase per step {inc:.3e}, max one-step error estimate {est:.3e}, max (increase - estimate) {beyond:.3e} (all relative to H_d(0))"
            );
            // The estimate is an RK4 step-doubling error at 4 ms (4e-10 to 1.3e-9 of H_d(0)
            // here), neither zero nor so large that "within the estimate" says nothing.
            assert!(est > 0.0 && est < 1e-8, "{hold:?} {integrator:?}: one-step error estimate {est:e}");
            assert!(inc <= est, "{hold:?} {integrator:?}: increase {inc:e} > estimate {est:e}");
        }
    }
}

/// The closed-loop acceleration `zeta'` at `(q, zeta)` with the input computed there.
fn closed_loop_acceleration(body: &RigidBody, x: &VelocityState, reference: &Reference) -> Vector6<f64> {
    let mut controller = Controller::new(body, ControlConfig::paper_hexarotor()).unwrap();
    let mut dynamics = Dynamics::new(body);
    let u = controller.compute(x, reference, f64::INFINITY).unwrap();
    dynamics.velocity_rate(x, u.u()).unwrap().1
}

/// The worst case of the zero-order hold. Over a held step
/// `dH_d/dt = -zeta^T K_d zeta + zeta^T B (u_k - pi(x(t)))` and, to leading order,
/// `u_k - pi(x(t)) = K_d (zeta(t) - zeta_k)`, so a step from `zeta_k` with acceleration `a`
/// changes `H_d` by `-h zeta_k^T K_d zeta_k - h^2/2 a^T K_d zeta_k`, whose maximum over `zeta_k`
/// (at `zeta_k = -h a / 4`, just before the velocity passes through zero) is
/// `h^3 a^T K_d a / 16`. This checks the bound at that state and its `h^3` order, and that with
/// the input recomputed at every stage the same step does not raise `H_d` beyond rounding.
#[test]
fn zero_order_hold_worst_case_is_h_cubed() {
    let body = RigidBody::paper_hexarotor();
    let config = ControlConfig::paper_hexarotor();
    let k_d = config.gains.damping();
    let mut controller = Controller::new(&body, config.clone()).unwrap();
    let mut dynamics = Dynamics::new(&body);
    let reference =
        Reference::new(Vector3::new(0.5, -0.3, 1.0), so3_exp(&Vector3::new(0.2, 0.1, -0.4))).unwrap();
    let rest = VelocityState::from_pose(
        &Vector3::new(-1.0, 0.8, 0.2),
        &so3_exp(&Vector3::new(-0.5, 0.3, 0.6)),
        &Vector3::zeros(),
        &Vector3::zeros(),
    );
    let a = closed_loop_acceleration(&body, &rest, &reference);
    let mut increases = Vec::new();
    for h in [4e-3, 2e-3, 1e-3] {
        let x = VelocityState { q: rest.q, zeta: -a * (h / 4.0) };
        let out = controller.compute(&x, &reference, f64::INFINITY).unwrap();
        let xm = dynamics.to_momentum(&x).unwrap();
        let next = dynamics.step_momentum(&xm, out.u(), h, Integrator::LieRk4);
        let h_next = controller.desired_energy(&dynamics.to_velocity(&next), &reference).unwrap().total_j();
        let increase = h_next - out.desired_hamiltonian_j;
        let predicted = h.powi(3) * a.dot(&(k_d * a)) / 16.0;
        println!(
            "hold, h = {h}: H_d rose by {increase:.4e} J, predicted h^3 a^T K_d a / 16 = {predicted:.4e} J ({:.4e} of H_d)",
            increase / out.desired_hamiltonian_j
        );
        assert!((increase / predicted - 1.0).abs() < 0.1, "h {h}: {increase:e} vs {predicted:e}");
        increases.push(increase);

        // The same step with the input recomputed at every stage.
        let mut rate = |q: &Vector12, p: &Vector6<f64>| {
            let xs = MomentumState { q: *q, p: *p };
            let u = controller.compute_momentum(&xs, &reference, f64::INFINITY).unwrap();
            dynamics.momentum_rate(&xs, u.u())
        };
        let (q1, p1) = rkmk4(&xm.q, &xm.p, h, &mut rate);
        let h_cont = controller
            .desired_energy_momentum(&MomentumState { q: q1, p: p1 }, &reference)
            .unwrap()
            .total_j();
        assert!(h_cont - out.desired_hamiltonian_j <= 8.0 * EPS * out.desired_hamiltonian_j);
    }
    for w in increases.windows(2) {
        let order = (w[0] / w[1]).log2();
        assert!((order - 3.0).abs() < 0.2, "observed order {order}");
    }
}

/// Starting from rest the held input does more work than the continuous law: with
/// `zeta(t) = a t`, `dH_d/dt = zeta^T (c(q_k) - c(q(t)))` for `c(q) = q^x^T dU/dq - e(q)`, so the
/// first step raises `H_d` by `-h^4 a^T Dc[q^x a] / 8` (order 4); with the input recomputed at
/// every stage it does not rise.
#[test]
fn zero_order_hold_from_rest_is_h_to_the_4() {
    let body = RigidBody::paper_hexarotor();
    let config = ControlConfig::paper_hexarotor();
    let mut controller = Controller::new(&body, config.clone()).unwrap();
    let mut dynamics = Dynamics::new(&body);
    let reference =
        Reference::new(Vector3::new(0.5, -0.3, 1.0), so3_exp(&Vector3::new(0.2, 0.1, -0.4))).unwrap();
    let rest = VelocityState::from_pose(
        &Vector3::new(-1.0, 0.8, 0.2),
        &so3_exp(&Vector3::new(-0.5, 0.3, 0.6)),
        &Vector3::zeros(),
        &Vector3::zeros(),
    );
    let a = closed_loop_acceleration(&body, &rest, &reference);
    // c(q) = q^x^T dU/dq - e(q) is the input at rest (B = I): its derivative along q^x a.
    let c = |q: &Vector12, controller: &mut Controller<&RigidBody>| {
        let x = VelocityState { q: *q, zeta: Vector6::zeros() };
        Vector6::from_column_slice(controller.compute(&x, &reference, f64::INFINITY).unwrap().u())
    };
    let dq = q_cross(&rest.q) * a;
    let d = 1e-6;
    let dc = (c(&(rest.q + dq * d), &mut controller) - c(&(rest.q - dq * d), &mut controller)) / (2.0 * d);
    let mut increases = Vec::new();
    for h in [4e-3, 2e-3, 1e-3] {
        let out = controller.compute(&rest, &reference, f64::INFINITY).unwrap();
        let xm = dynamics.to_momentum(&rest).unwrap();
        let next = dynamics.step_momentum(&xm, out.u(), h, Integrator::LieRk4);
        let h_next = controller.desired_energy(&dynamics.to_velocity(&next), &reference).unwrap().total_j();
        let increase = h_next - out.desired_hamiltonian_j;
        let predicted = -h.powi(4) * a.dot(&dc) / 8.0;
        println!(
            "hold from rest, h = {h}: H_d rose by {increase:.4e} J, predicted -h^4 a^T Dc a / 8 = {predicted:.4e} J ({:.4e} of H_d)",
            increase / out.desired_hamiltonian_j
        );
        assert!((increase / predicted - 1.0).abs() < 0.1, "h {h}: {increase:e} vs {predicted:e}");
        increases.push(increase);
        let mut rate = |q: &Vector12, p: &Vector6<f64>| {
            let xs = MomentumState { q: *q, p: *p };
            let u = controller.compute_momentum(&xs, &reference, f64::INFINITY).unwrap();
            dynamics.momentum_rate(&xs, u.u())
        };
        let (q1, p1) = rkmk4(&xm.q, &xm.p, h, &mut rate);
        let h_cont = controller
            .desired_energy_momentum(&MomentumState { q: q1, p: p1 }, &reference)
            .unwrap()
            .total_j();
        assert!(h_cont - out.desired_hamiltonian_j <= 8.0 * EPS * out.desired_hamiltonian_j);
    }
    for w in increases.windows(2) {
        let order = (w[0] / w[1]).log2();
        assert!((order - 4.0).abs() < 0.2, "observed order {order}");
    }
}

/// `dH_d/dt` along the closed-loop vector field by central differences of `H_d`, against
/// Lemma 1's `-zeta^T K_d zeta`, with the input `u` of the controller (or `u + extra`).
fn lemma1_check<M: HamiltonianModel>(model: &M, seed: u64, count: u64) -> (f64, Vec<(f64, f64, f64)>) {
    let config = ControlConfig::paper_hexarotor();
    let mut controller = Controller::new(model, config).unwrap();
    let mut dynamics = Dynamics::new(model);
    let dist = TrialDistribution::paper_hexarotor();
    let mut worst = 0.0f64;
    let mut wrong = Vec::new();
    for i in 0..count {
        let trial = dist.sample(seed, i);
        let x = dynamics.to_momentum(&trial.start).unwrap();
        let out = controller.compute_momentum(&x, &trial.reference, f64::INFINITY).unwrap();
        let expected = out.desired_hamiltonian_rate_w;
        let mut fd = |u: &[f64]| {
            let (q_dot, p_dot) = dynamics.momentum_rate(&x, u);
            let d = 1e-6;
            let at = |s: f64| MomentumState { q: x.q + q_dot * s, p: x.p + p_dot * s };
            let hp = controller.desired_energy_momentum(&at(d), &trial.reference).unwrap().total_j();
            let hm = controller.desired_energy_momentum(&at(-d), &trial.reference).unwrap().total_j();
            (hp - hm) / (2.0 * d)
        };
        let numerical = fd(out.u());
        worst = worst.max((numerical - expected).abs() / expected.abs());

        // The law that also cancels q^x^T dT/dq (u + B^-1 q^x^T dT/dq): dH_d/dt picks up
        // (dT/dq)^T q^x zeta.
        let mut terms = model.new_terms();
        model.evaluate(&x.q, &mut terms);
        let grad_t = model.kinetic_gradient(&x.q, &x.p);
        let qx = q_cross(&x.q);
        let b = Matrix6::from_fn(|r, c| terms.b[(r, c)]);
        let extra = b.lu().solve(&(qx.transpose() * grad_t)).unwrap();
        let u_wrong: Vec<f64> = out.u().iter().zip(extra.iter()).map(|(a, b)| a + b).collect();
        let zeta = terms.m_inv * x.p;
        let predicted_extra = grad_t.dot(&(qx * zeta));
        wrong.push((fd(&u_wrong), expected, predicted_extra));
    }
    (worst, wrong)
}

#[test]
fn lemma1_rate_matches_dissipation_for_the_true_model() {
    let body = RigidBody::paper_hexarotor();
    let (worst, _) = lemma1_check(&body, SEED + 2, 300);
    println!("true model: max relative error of the numerical dH_d/dt against -zeta^T K_d zeta: {worst:.3e}");
    assert!(worst < 0.01);
}

#[test]
fn lemma1_rate_matches_dissipation_for_a_configuration_dependent_model() {
    let model = WarpedBody::new(3, 0.02);
    let (worst, _) = lemma1_check(&model, SEED + 3, 300);
    println!(
        "M^-1(q), B(q), U(q) model: max relative error of dH_d/dt against -zeta^T K_d zeta: {worst:.3e}"
    );
    assert!(worst < 0.01);
    // A model whose M^-1 varies by tens of percent over the workspace: the law still matches,
    // and cancelling q^x^T dT/dq as well breaks Lemma 1 by exactly (dT/dq)^T q^x zeta.
    let strongly_warped = WarpedBody::new(3, 0.5);
    let (worst, wrong) = lemma1_check(&strongly_warped, SEED + 3, 300);
    println!("strongly configuration-dependent model: max relative error of dH_d/dt: {worst:.3e}");
    assert!(worst < 0.01);
    let mut broken = 0;
    for (numerical, expected, extra) in &wrong {
        assert!((numerical - expected - extra).abs() <= 1e-4 * (expected.abs() + extra.abs()));
        if extra.abs() > 0.01 * expected.abs() {
            broken += 1;
        }
    }
    println!("cancelling q^x^T dT/dq too: dH_d/dt off by more than 1% at {broken} of {} states", wrong.len());
    assert!(broken > wrong.len() / 2);
}

/// The learned model of hamnav-hamiltonian (random initial weights, default sizes): its
/// `J_theta^-1(q)` and `B_theta(q)` vary with the attitude, and Lemma 1 holds for it too.
#[test]
fn lemma1_rate_matches_dissipation_for_the_neural_model() {
    let config = ModelConfig::hexarotor(0.027, vec![32, 32], 1e4, vec![32, 32]);
    let model = NeuralHamiltonian::new(&config, 2).unwrap();
    let (worst, wrong) = lemma1_check(&model, SEED + 4, 100);
    let extra = wrong.iter().map(|(_, e, x)| (x / e).abs()).fold(0.0, f64::max);
    println!(
        "neural model: max relative error of dH_d/dt against -zeta^T K_d zeta: {worst:.3e} (the q^x^T dT/dq term is up to {extra:.1e} of it)"
    );
    assert!(worst < 0.01);
}

/// Along integrated closed-loop trajectories (input recomputed at every stage, 1 ms RKMK4
/// steps): the central difference of `H_d` over two steps against `-zeta^T K_d zeta` at the
/// middle, and `H_d(t) - H_d(0)` against the integrated dissipation.
#[test]
fn lemma1_holds_along_trajectories() {
    let body = RigidBody::paper_hexarotor();
    let warped = WarpedBody::new(4, 0.02);
    let models: [(&str, &dyn HamiltonianModel); 2] = [("true", &body), ("M^-1(q), B(q), U(q)", &warped)];
    for (name, model) in models {
        let mut controller = Controller::new(model, ControlConfig::paper_hexarotor()).unwrap();
        let mut dynamics = Dynamics::new(model);
        let dist = TrialDistribution::paper_hexarotor();
        let (mut worst_point, mut worst_integral) = (0.0f64, 0.0f64);
        for i in 0..12 {
            let trial = dist.sample(SEED + 5, i);
            let reference = trial.reference;
            let mut x = dynamics.to_momentum(&trial.start).unwrap();
            let h = 1e-3;
            let (mut hs, mut rates) = (Vec::new(), Vec::new());
            for _ in 0..3000 {
                let out = controller.compute_momentum(&x, &reference, f64::INFINITY).unwrap();
                hs.push(out.desired_hamiltonian_j);
                rates.push(out.desired_hamiltonian_rate_w);
                let mut rate = |q: &Vector12, p: &Vector6<f64>| {
                    let xs = MomentumState { q: *q, p: *p };
                    let u = controller.compute_momentum(&xs, &reference, f64::INFINITY).unwrap();
                    dynamics.momentum_rate(&xs, u.u())
                };
                let (q, p) = rkmk4(&x.q, &x.p, h, &mut rate);
                x = MomentumState { q, p };
            }
            let scale = rates.iter().fold(0.0f64, |m, r| m.max(r.abs()));
            let mut integral = 0.0;
            for k in 1..hs.len() - 1 {
                let numerical = (hs[k + 1] - hs[k - 1]) / (2.0 * h);
                let err = (numerical - rates[k]).abs() / (rates[k].abs() + 1e-6 * scale);
                worst_point = worst_point.max(err);
            }
            for k in 1..hs.len() {
                integral += 0.5 * h * (rates[k] + rates[k - 1]);
                let err = (hs[k] - hs[0] - integral).abs() / (hs[0] - hs[k]).abs().max(1e-9 * hs[0]);
                if k > 10 {
                    worst_integral = worst_integral.max(err);
                }
            }
        }
        println!(
            "{name} model along trajectories: max relative error of the central-difference dH_d/dt {worst_point:.3e}, of H_d(t) - H_d(0) vs the integrated dissipation {worst_integral:.3e}"
        );
        assert!(worst_point < 0.01 && worst_integral < 0.01);
    }
}

#[test]
fn converges_with_a_configuration_dependent_model() {
    let model = WarpedBody::new(5, 0.02);
    let settings = RegulationSettings::paper_hexarotor();
    let results = run_trials(
        &model,
        &model,
        &ControlConfig::paper_hexarotor(),
        &TrialDistribution::paper_hexarotor(),
        SEED + 6,
        16,
        &settings,
        2,
    )
    .unwrap();
    for (trial, out) in &results {
        assert_eq!(out.status, RegulationStatus::Converged, "trial {}: {out:?}", trial.index);
        assert!(out.max_desired_hamiltonian_increase_j <= 8.0 * EPS * out.initial_desired_hamiltonian_j);
    }
}

/// The generic helper with a controller model that differs from the plant (as the learned
/// model will): a model whose mass is 0.4% heavy over-compensates gravity, and the closed loop
/// settles where the position error balances it, `k_p |p - p*| = dm g`, about 4.2 mm above
/// the reference (outside the 1 mm tolerance).
#[test]
fn mismatched_model_settles_at_the_predicted_offset() {
    let plant = RigidBody::paper_hexarotor();
    let heavy_kg = plant.mass_kg() * 1.004;
    let model = RigidBody::new(heavy_kg, *plant.inertia_kg_m2(), STANDARD_GRAVITY_M_S2).unwrap();
    let config = ControlConfig::paper_hexarotor();
    let predicted_m = (heavy_kg - plant.mass_kg()) * STANDARD_GRAVITY_M_S2 / config.gains.k_p();
    let mut dynamics = Dynamics::new(&plant);
    let mut controller = Controller::new(&model, config).unwrap();
    let trial = TrialDistribution::paper_hexarotor().sample(SEED + 7, 0);
    let out = regulate(
        &mut dynamics,
        &mut controller,
        &trial.start,
        &trial.reference,
        &RegulationSettings::paper_hexarotor(),
    )
    .unwrap();
    println!(
        "0.4% heavy model: final position error {:.4e} m, predicted {predicted_m:.4e} m",
        out.final_position_error_m
    );
    assert_eq!(out.status, RegulationStatus::NotConverged);
    assert!((out.final_position_error_m / predicted_m - 1.0).abs() < 1e-3);
    assert!(out.final_attitude_error_rad < 1e-6);
}

#[test]
fn trials_do_not_depend_on_threads() {
    let body = RigidBody::paper_hexarotor();
    let settings = RegulationSettings { duration_s: 1.0, ..RegulationSettings::paper_hexarotor() };
    let config = ControlConfig::paper_hexarotor();
    let dist = TrialDistribution::paper_hexarotor();
    let one = run_trials(&body, &body, &config, &dist, SEED, 6, &settings, 1).unwrap();
    let two = run_trials(&body, &body, &config, &dist, SEED, 6, &settings, 2).unwrap();
    assert_eq!(one, two);
    // A different seed gives different trials; the same (seed, index) the same trial.
    assert_ne!(dist.sample(SEED, 3), dist.sample(SEED + 1, 3));
    assert_eq!(dist.sample(SEED, 3), one[3].0);
    let t = dist.sample(SEED, 3);
    assert!(t.start.position().norm() <= 2.0 && t.reference.position_m().norm() <= 2.0);
    assert!(t.start.zeta.fixed_rows::<3>(0).norm() <= 1.0 && t.start.zeta.fixed_rows::<3>(3).norm() <= 2.0);
}

#[test]
fn reporting_trials_calls_back_once_per_trial_and_changes_nothing() {
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
    let body = RigidBody::paper_hexarotor();
    let settings = RegulationSettings { duration_s: 0.5, ..RegulationSettings::paper_hexarotor() };
    let config = ControlConfig::paper_hexarotor();
    let dist = TrialDistribution::paper_hexarotor();
    let plain = run_trials(&body, &body, &config, &dist, SEED, 4, &settings, 2).unwrap();
    let done = AtomicU64::new(0);
    let stop = AtomicBool::new(false);
    let make = || hamnav_control::Controller::new(&body, config.clone());
    let reported = hamnav_control::run_law_trials(&body, &make, &dist, SEED, 4, &settings, 2, &stop, &|| {
        done.fetch_add(1, Ordering::SeqCst);
    })
    .unwrap()
    .unwrap();
    assert_eq!(reported, plain);
    assert_eq!(done.load(Ordering::SeqCst), 4);
}
