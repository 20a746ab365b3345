//! The under-actuated energy-based law (`UnderactuatedController`, docs/quadrotor.md) on the
//! true Crazyflie-class quadrotor (mass, inertia and the 6 x 4 rotor map of
//! configs/quadrotor.urdf, written out here: this crate's tests do not use hamnav-sim):
//! 200 seeded regulation trials converge; the Lyapunov function `V` does not rise over any
//! control step of any run (beyond rounding); the attitude energy `E_R` follows its
//! closed-loop rate `-k_w |e_W|^2` (which checks the feed-forward `Omega_d`, `Omega_d'`).

mod common;

use common::{CONTROL_PERIOD_S, SUBSTEPS};
use hamnav_control::{
    ControlError, HeldInput, Reference, RegulationSettings, RegulationStatus, TrialDistribution,
    UnderactuatedConfig, UnderactuatedController, run_law_trials,
};
use hamnav_hamiltonian::{Dynamics, MomentumState, RigidBody, STANDARD_GRAVITY_M_S2, VelocityState, rkmk4};
use hamnav_lie::nalgebra::{Dyn, Matrix3, OMatrix, U6, Vector3, Vector6};
use hamnav_lie::{Vector12, so3_exp};
use rayon::prelude::*;
use std::sync::atomic::AtomicBool;

const SEED: u64 = 20_261_218;

/// The quadrotor of configs/quadrotor.urdf: 0.027 kg, J = diag(1.4e-5, 1.4e-5, 2.17e-5),
/// four rotors in an X at 0.046 m, spins + - + -, drag ratio 0.0251 m.
fn quadrotor() -> RigidBody {
    let a = 0.046 / 2f64.sqrt();
    let rotors = [(a, a, 1.0), (-a, a, -1.0), (-a, -a, 1.0), (a, -a, -1.0)];
    let k = 0.0251;
    let b = OMatrix::<f64, U6, Dyn>::from_fn_generic(U6, Dyn(4), |i, j| {
        let (x, y, s) = rotors[j];
        let torque = Vector3::new(x, y, 0.0).cross(&Vector3::z()) - Vector3::z() * (s * k);
        match i {
            0 | 1 => 0.0,
            2 => 1.0,
            _ => torque[i - 3],
        }
    });
    RigidBody::new(
        0.027,
        Matrix3::from_diagonal(&Vector3::new(1.4e-5, 1.4e-5, 2.17e-5)),
        STANDARD_GRAVITY_M_S2,
    )
    .unwrap()
    .with_input_matrix(b)
    .unwrap()
}

#[test]
fn converges_from_200_random_states_and_v_never_rises() {
    let body = quadrotor();
    let config = UnderactuatedConfig::crazyflie();
    let make = || UnderactuatedController::new(&body, config.clone());
    // 15 s at a 2 ms physics step, the input computed at every step and held over it (a
    // 500 Hz digital controller, as the simulator applies it), RKMK4.
    let settings = RegulationSettings {
        duration_s: 15.0,
        position_tolerance_m: 1e-3,
        attitude_tolerance_rad: 0.1f64.to_radians(),
        ..RegulationSettings::paper_hexarotor()
    };
    let start = std::time::Instant::now();
    let results = run_law_trials(
        &body,
        &make,
        &TrialDistribution::quadrotor(),
        SEED,
        200,
        &settings,
        2,
        &AtomicBool::new(false),
        &|| {},
    )
    .unwrap()
    .unwrap();
    assert_eq!(results.len(), 200);
    let (mut worst_p, mut worst_r, mut worst_settle, mut worst_rel, mut left_domain) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0);
    for (trial, out) in &results {
        assert_eq!(out.status, RegulationStatus::Converged, "trial {}: {out:?}", trial.index);
        worst_p = worst_p.max(out.final_position_error_m);
        worst_r = worst_r.max(out.final_attitude_error_rad);
        worst_settle = worst_settle.max(out.settling_time_s.unwrap());
        left_domain += usize::from(out.out_of_domain_steps > 0);
        // V does not rise over a control step by more than rounding (V is a sum of terms up to
        // V(0) of ~100 operations; the hold's and the integrator's errors are below it here).
        let rel = out.max_desired_hamiltonian_increase_j / out.initial_desired_hamiltonian_j;
        worst_rel = worst_rel.max(rel);
        assert!(rel <= 1e-12, "trial {}: V rose by {rel:e} of V(0) in one step", trial.index);
        assert!(out.final_desired_hamiltonian_j < 1e-9 * out.initial_desired_hamiltonian_j);
    }
    println!(
        "200 runs in {:.2?}: worst final error {worst_p:.3e} m, {:.3e} deg, settling {worst_settle:.2} s, max V rise per step {worst_rel:.2e} of V(0); {left_domain} runs left the certified domain",
        start.elapsed(),
        worst_r.to_degrees()
    );
}

/// Along the closed loop (input recomputed at every stage) the attitude error dynamics are
/// `e_W' = -k_r e_R - k_w e_W`, whatever the position does, so `E_R' = -k_w |e_W|^2`; and
/// `V' < 0`. Checked by central differences of exact closed-loop steps.
#[test]
fn attitude_energy_follows_its_closed_loop_rate() {
    let body = quadrotor();
    let config = UnderactuatedConfig::crazyflie();
    let mut controller = UnderactuatedController::new(&body, config.clone()).unwrap();
    let mut plant = Dynamics::new(&body);
    let reference =
        Reference::new(Vector3::new(0.6, -0.4, 0.3), so3_exp(&Vector3::new(0.0, 0.0, 0.5))).unwrap();
    let start = VelocityState::from_pose(
        &Vector3::new(-0.3, 0.2, -0.2),
        &so3_exp(&Vector3::new(0.15, -0.1, 0.3)),
        &Vector3::new(0.2, -0.1, 0.3),
        &Vector3::new(0.4, -0.3, 0.2),
    );
    let x0 = plant.to_momentum(&start).unwrap();
    let mut step = |x: &MomentumState, h: f64| -> MomentumState {
        let mut rate = |q: &Vector12, p: &Vector6<f64>| {
            let xs = MomentumState { q: *q, p: *p };
            let vel = plant.to_velocity(&xs);
            let out = controller.compute(&vel, &reference, f64::INFINITY).unwrap();
            plant.momentum_rate(&xs, out.u())
        };
        let (q, p) = rkmk4(&x.q, &x.p, h, &mut rate);
        MomentumState { q, p }
    };
    let mut c = UnderactuatedController::new(&body, config.clone()).unwrap();
    let mut plant2 = Dynamics::new(&body);
    let mut eval = |x: &MomentumState| c.compute(&plant2.to_velocity(x), &reference, f64::INFINITY).unwrap();
    // Central differences, Richardson-extrapolated (error O(h^4); the plain central difference
    // at h = 1e-4 is off by 3e-6 relative, converging as h^2 to the rate below).
    let h = 1e-3;
    let mut central = |h: f64| {
        let (a, b) = (eval(&step(&x0, h)), eval(&step(&x0, -h)));
        ((a.attitude_energy - b.attitude_energy) / (2.0 * h), (a.lyapunov_j - b.lyapunov_j) / (2.0 * h))
    };
    let (coarse, fine) = (central(h), central(0.5 * h));
    let rate = (4.0 * fine.0 - coarse.0) / 3.0;
    let v_rate = (4.0 * fine.1 - coarse.1) / 3.0;
    let now = eval(&x0);
    let expected = -config.gains.k_w * now.angular_velocity_error.norm_squared();
    println!("dE_R/dt {rate:.12e}, -k_w |e_W|^2 {expected:.12e}, dV/dt {v_rate:.6e}");
    assert!((rate - expected).abs() <= 1e-8 * expected.abs(), "{rate:e} vs {expected:e}");
    assert!(now.in_domain && v_rate < 0.0, "V' = {v_rate:e} in domain {}", now.in_domain);
    // The input makes the desired wrench [f e3; tau]; what it leaves out is the lateral force
    // |F_d| sin angle(b3, b3_d).
    assert!(
        now.command.matching_residual <= 1e-12 * now.desired_force_n.norm(),
        "{}",
        now.command.matching_residual
    );
    // b3 = R e3, the third column of R (q holds the rows of R).
    let b3 = Vector3::new(x0.q[5], x0.q[8], x0.q[11]);
    let tilt = now.desired_force_n.normalize().dot(&b3).acos();
    assert!((now.lateral_force_n - now.desired_force_n.norm() * tilt.sin()).abs() <= 1e-12);
}

#[test]
fn refuses_states_and_settings_without_a_desired_attitude() {
    let body = quadrotor();
    // A position gain so stiff that a 2 m error could ask for a downward thrust.
    let mut stiff = UnderactuatedConfig::crazyflie();
    stiff.gains.k_p = 0.2;
    let err = UnderactuatedController::new(&body, stiff).err().unwrap();
    assert!(err.to_string().contains("max_position_error_m"), "{err}");
    // At m g / k_p above the reference and at rest, F_d = m g e3 - k_p e_p vanishes.
    let config = UnderactuatedConfig::crazyflie();
    let mut controller = UnderactuatedController::new(&body, config.clone()).unwrap();
    let weight = 0.027 * STANDARD_GRAVITY_M_S2;
    let reference = Reference::new(Vector3::zeros(), Matrix3::identity()).unwrap();
    let at = VelocityState::from_pose(
        &Vector3::new(0.0, 0.0, weight / config.gains.k_p),
        &Matrix3::identity(),
        &Vector3::zeros(),
        &Vector3::zeros(),
    );
    let err = controller.compute(&at, &reference, f64::INFINITY).err().unwrap();
    assert!(matches!(err, ControlError::NoDesiredAttitude { .. }), "{err}");
    // A reference whose x axis is vertical gives no heading.
    let up = Reference::new(Vector3::zeros(), so3_exp(&Vector3::new(0.0, -std::f64::consts::FRAC_PI_2, 0.0)))
        .unwrap();
    let hover = VelocityState::from_pose(
        &Vector3::zeros(),
        &Matrix3::identity(),
        &Vector3::zeros(),
        &Vector3::zeros(),
    );
    assert!(controller.compute(&hover, &up, f64::INFINITY).is_err());
    // Bad TOML names the field.
    let err = UnderactuatedConfig::from_toml_str("[gains]\nk_w = -1.0\n", "quad.toml").err().unwrap();
    assert!(err.to_string().contains("quad.toml") && err.to_string().contains("gains.k_w"), "{err}");
    assert!(UnderactuatedConfig::from_toml_str("[gains]\nk_q = 1.0\n", "quad.toml").is_err());
}

/// One run of the cascade property with a held input (m^2 throughout).
#[derive(Debug, Default)]
struct CascadeRun {
    /// The radius certified at the start (m), and `max_t |e_p(t)|` (m).
    radius_m: f64,
    worst_m: f64,
    periods: usize,
    /// Periods over which the cascade radius squared rose at some physics step.
    rising_periods: usize,
    /// The largest rise over a period divided by that period's bound.
    worst_rise_ratio: f64,
    /// The largest `rise - bound` of the cascade radius squared (must not be positive beyond
    /// rounding).
    worst_excess_m2: f64,
    /// The same for the certified radius squared against `held_rise_m2`.
    worst_certified_excess_m2: f64,
    /// The sum of the cascade bounds, and the largest.
    allowance_m2: f64,
    max_bound_m2: f64,
    /// The largest `|e_p(t)|^2 - rho_c(t0)^2 - sum of the bounds so far` (must not be
    /// positive beyond rounding).
    worst_sampled_m2: f64,
    /// `|e_p|` at the end (m).
    final_m: f64,
}

/// The seeded starts near the reference of the cascade property: tilts up to 5 degrees, rates
/// up to 0.2 rad/s, speeds up to 0.1 m/s, positions in 0.1 m balls, heading within 0.05 rad.
fn cascade_starts(count: usize) -> Vec<(VelocityState, Reference)> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(SEED);
    let ball = |rng: &mut rand_chacha::ChaCha8Rng, r: f64| loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        if v.norm() <= 1.0 {
            break v * r;
        }
    };
    (0..count)
        .map(|_| {
            let yaw = rng.random_range(-3.0..3.0);
            let tilt_axis =
                Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), 0.0).normalize();
            let tilt = rng.random_range(0.0..5f64.to_radians());
            let r0 = so3_exp(&Vector3::new(0.0, 0.0, yaw)) * so3_exp(&(tilt_axis * tilt));
            let start = VelocityState::from_pose(
                &ball(&mut rng, 0.1),
                &r0,
                &ball(&mut rng, 0.1),
                &ball(&mut rng, 0.2),
            );
            let reference = Reference::new(
                ball(&mut rng, 0.1),
                so3_exp(&Vector3::new(0.0, 0.0, yaw + rng.random_range(-0.05..0.05))),
            )
            .unwrap();
            (start, reference)
        })
        .collect()
}

/// Flies a start for `duration_s` with the input computed every `substeps / 480` s and held
/// over `substeps` RKMK4 steps of 1/480 s (4: the shipped hold), the held-input bound taken
/// for one control period scaled by `bound_scale`; `None` when the start is not certified.
fn fly_cascade(
    start: &VelocityState,
    reference: &Reference,
    duration_s: f64,
    substeps: usize,
    bound_scale: f64,
) -> Option<CascadeRun> {
    let body = quadrotor();
    let config = UnderactuatedConfig::crazyflie();
    let mut controller = UnderactuatedController::new(&body, config.clone()).unwrap();
    let mut checker = UnderactuatedController::new(&body, config.clone()).unwrap();
    let k = *controller.constants();
    let held = HeldInput::for_body(&body).unwrap();
    let mut plant = Dynamics::new(&body);
    let first = controller.compute(start, reference, f64::INFINITY).unwrap();
    let radius = first.cascade_radius_m?;
    let mut run = CascadeRun {
        radius_m: radius,
        worst_m: first.position_error_m.norm(),
        worst_excess_m2: f64::NEG_INFINITY,
        worst_certified_excess_m2: f64::NEG_INFINITY,
        worst_sampled_m2: f64::NEG_INFINITY,
        ..CascadeRun::default()
    };
    let radius0_m2 = radius * radius;
    let round = 64.0 * f64::EPSILON * radius0_m2;
    let dt = CONTROL_PERIOD_S / SUBSTEPS as f64;
    let mut x = plant.to_momentum(start).unwrap();
    let mut states = Vec::with_capacity(substeps);
    for _ in 0..(duration_s / (dt * substeps as f64)).round() as usize {
        let seen = plant.to_velocity(&x);
        let out = controller.compute(&seen, reference, f64::INFINITY).unwrap();
        let cascade_m2 = out.cascade_radius_m.map_or(f64::INFINITY, |c| c * c);
        let certified_m2 = out.margin.certified_radius_m * out.margin.certified_radius_m;
        let bound = bound_scale
            * held.cascade_rise_m2(&config, &k, &seen, reference, &out, CONTROL_PERIOD_S).unwrap();
        let certified_bound =
            bound_scale * controller.held_rise_m2(&held, &seen, reference, &out, CONTROL_PERIOD_S).unwrap();
        assert!(bound.is_finite(), "no held-input bound at {seen:?}: {out:?}");
        run.allowance_m2 += bound;
        run.max_bound_m2 = run.max_bound_m2.max(bound);
        states.clear();
        x = common::hold_period(&mut plant, &x, out.u(), dt * substeps as f64, substeps, |s| states.push(*s));
        let mut rise = f64::NEG_INFINITY;
        for s in &states {
            let now = checker.compute(&plant.to_velocity(s), reference, f64::INFINITY).unwrap();
            let cascade = now.cascade_radius_m.unwrap_or(f64::INFINITY);
            rise = rise.max(cascade * cascade - cascade_m2);
            let certified_rise = now.margin.certified_radius_m.powi(2) - certified_m2;
            run.worst_certified_excess_m2 =
                run.worst_certified_excess_m2.max(certified_rise - certified_bound - round);
            let e2 = now.position_error_m.norm_squared();
            run.worst_m = run.worst_m.max(e2.sqrt());
            run.worst_sampled_m2 = run.worst_sampled_m2.max(e2 - radius0_m2 - run.allowance_m2 - round);
            run.final_m = e2.sqrt();
        }
        run.periods += 1;
        run.worst_excess_m2 = run.worst_excess_m2.max(rise - bound - round);
        if rise > round {
            run.rising_periods += 1;
            run.worst_rise_ratio = run.worst_rise_ratio.max(rise / bound);
        }
    }
    Some(run)
}

/// The cascade certificate (docs/quadrotor.md, *A sharper margin*) as a property, with the
/// navigation loop's hold: from 60 seeded states near the reference (the certified ones among
/// them), with the reference held and the input computed at 120 Hz and held over four 480 Hz
/// RKMK4 steps, the cascade radius squared rises over no period by more than
/// `HeldInput::cascade_rise_m2` (docs/held-input.md), so the robot never leaves the radius
/// certified at the start plus the bounds summed so far. With a perfect attitude the radius is
/// Proposition 1's `sqrt(2 E_p / k_p)`; near hover it certifies attitude errors the Lyapunov
/// function `V` cannot.
#[test]
fn cascade_radius_bounds_every_future_position() {
    let body = quadrotor();
    let config = UnderactuatedConfig::crazyflie();
    let mut controller = UnderactuatedController::new(&body, config.clone()).unwrap();
    let k = *controller.constants();
    let started = std::time::Instant::now();
    let starts = cascade_starts(60);
    let runs: Vec<Option<CascadeRun>> = starts
        .par_iter()
        .map(|(start, reference)| fly_cascade(start, reference, 8.0, SUBSTEPS, 1.0))
        .collect();
    let (mut worst_ratio, mut tightest, mut uncertified) = (0.0f64, f64::INFINITY, 0);
    let (mut periods, mut rising, mut worst_rise_ratio, mut worst_allowance, mut max_bound) =
        (0, 0, 0.0f64, 0.0f64, 0.0f64);
    let mut left = 0;
    for (trial, run) in runs.iter().enumerate() {
        let Some(run) = run else {
            // States outside the premises (an attitude error that lets the bound reach the
            // horizontal thrust) certify nothing; most of these do.
            uncertified += 1;
            continue;
        };
        assert!(
            run.worst_excess_m2 <= 0.0,
            "trial {trial}: the cascade radius squared rose {:e} m^2 above the held-input bound",
            run.worst_excess_m2
        );
        assert!(
            run.worst_certified_excess_m2 <= 0.0,
            "trial {trial}: the certified radius squared rose {:e} m^2 above the held-input bound",
            run.worst_certified_excess_m2
        );
        assert!(
            run.worst_sampled_m2 <= 0.0,
            "trial {trial}: |e_p|^2 exceeded the certified radius squared plus the bounds by {:e} m^2",
            run.worst_sampled_m2
        );
        assert!(run.final_m < 1e-2, "trial {trial} did not settle: |e_p| = {} m", run.final_m);
        periods += run.periods;
        rising += run.rising_periods;
        worst_rise_ratio = worst_rise_ratio.max(run.worst_rise_ratio);
        worst_allowance = worst_allowance.max(run.allowance_m2 / (run.radius_m * run.radius_m));
        max_bound = max_bound.max(run.max_bound_m2 / (run.radius_m * run.radius_m));
        left += usize::from(run.worst_m > run.radius_m);
        worst_ratio = worst_ratio.max(run.worst_m / run.radius_m);
        tightest = tightest.min(run.radius_m / run.worst_m);
    }
    println!(
        "{} certified runs of 60 ({periods} periods, shipped hold) in {:.2?}: max_t |e_p| / certified radius at most {worst_ratio:.3} (the bound is at least {tightest:.2}x the excursion; {left} runs beyond it); the cascade radius squared rose over {rising} periods, by at most {worst_rise_ratio:.3e} of its bound; largest cascade bound {max_bound:.3e} and largest sum of cascade bounds over a run {worst_allowance:.3e} of the radius squared at the start",
        60 - uncertified,
        started.elapsed()
    );
    assert!(uncertified <= 10, "{uncertified} of 60 starts not certified");

    // A perfect attitude (R = R_d, w = R^T R_d Omega_d): Proposition 1's radius
    // sqrt(2 E_p / k_p) (E_p without a cross term).
    let (k_p, m) = (config.gains.k_p, k.mass_kg);
    let (e_p, v) = (Vector3::new(0.3f64, -0.2, 0.1), Vector3::new(0.1f64, 0.05, -0.1));
    let position_energy = 0.5 * k_p * e_p.norm_squared() + 0.5 * m * v.norm_squared();
    let zero = Vector3::zeros();
    let got = k.cascade_radius_m(&config.gains, 0.25, position_energy, 0.0, &zero, &zero).unwrap();
    let expected = (2.0 * position_energy / k_p).sqrt();
    assert!((got - expected).abs() <= 1e-12 * expected, "{got} vs {expected}");

    let level = Reference::new(Vector3::zeros(), Matrix3::identity()).unwrap();
    // At the reference, at rest, tilted by 3 degrees: V's certified set is left (about 0.3
    // degrees at hover), the cascade certifies a radius well below a metre.
    let tilted = so3_exp(&Vector3::new(3f64.to_radians(), 0.0, 0.0));
    let hover = controller
        .compute(
            &VelocityState::from_pose(&Vector3::zeros(), &tilted, &Vector3::zeros(), &Vector3::zeros()),
            &level,
            1.0,
        )
        .unwrap();
    println!(
        "3 deg at hover: V certified {}, cascade radius {:?} m (beta {:.3} 1/s, c_a {:.3} 1/s)",
        hover.certified, hover.cascade_radius_m, k.attitude_decay_per_s, k.cascade_c2
    );
    assert!(!hover.certified);
    let r = hover.cascade_radius_m.unwrap();
    assert!(r > 0.0 && r < 0.5, "{r}");
    assert_eq!(hover.margin.certified_radius_m, r);
    assert!((hover.margin.safety_margin_m2 - (1.0 - r * r)).abs() <= 1e-15);
}

/// The cascade radius under the hold at the state where it rises most among those tried: at
/// rest (velocity `-h a / 4`, `a` the acceleration at rest) with a position error and a
/// perfect attitude (`R = R_d`, `w = Omega_d`), where the continuous loop's `Phi' = 0` and
/// the held input's torque and thrust errors start an attitude error. The radius squared rises
/// over the shipped period (so the continuous-time premise, a bound of 0, is broken there)
/// and stays within `HeldInput::cascade_rise_m2`; the same input held four times longer rises
/// above that bound.
#[test]
fn cascade_held_bound_breaks_are_caught() {
    let body = quadrotor();
    let config = UnderactuatedConfig::crazyflie();
    let mut c = UnderactuatedController::new(&body, config.clone()).unwrap();
    let k = *c.constants();
    let held = HeldInput::for_body(&body).unwrap();
    let mut plant = Dynamics::new(&body);
    let h = CONTROL_PERIOD_S;
    let reference = Reference::new(Vector3::zeros(), so3_exp(&Vector3::new(0.0, 0.0, 0.3))).unwrap();
    let e_p = Vector3::new(0.3, -0.2, 0.1);
    let weight = Vector3::new(0.0, 0.0, 0.027 * STANDARD_GRAVITY_M_S2);
    let (mut x, mut e_v) = (
        VelocityState::from_pose(&e_p, &Matrix3::identity(), &Vector3::zeros(), &Vector3::zeros()),
        Vector3::zeros(),
    );
    // R_d depends on the position and velocity errors, Omega_d also on R: a few passes settle
    // the perfect attitude at the worst-case velocity.
    for _ in 0..4 {
        let o = c.compute(&x, &reference, f64::INFINITY).unwrap();
        let r_d = o.desired_rotation;
        let y = VelocityState::from_pose(&e_p, &r_d, &(r_d.transpose() * e_v), &Vector3::zeros());
        let o = c.compute(&y, &reference, f64::INFINITY).unwrap();
        x = VelocityState::from_pose(&e_p, &r_d, &(r_d.transpose() * e_v), &o.desired_angular_velocity);
        e_v = -(o.desired_force_n - weight) / 0.027 * (h / 4.0);
    }
    let out = c.compute(&x, &reference, f64::INFINITY).unwrap();
    assert!(out.attitude_psi < 1e-12 && out.angular_velocity_error.norm() < 1e-9, "{out:?}");
    let start_m2 = out.cascade_radius_m.unwrap().powi(2);
    let bound = held.cascade_rise_m2(&config, &k, &x, &reference, &out, h).unwrap();
    let xm = plant.to_momentum(&x).unwrap();
    let mut rise_over = |substeps: usize| {
        let mut states = Vec::new();
        common::hold_period(&mut plant, &xm, out.u(), h * substeps as f64 / SUBSTEPS as f64, substeps, |s| {
            states.push(*s)
        });
        let mut checker = UnderactuatedController::new(&body, config.clone()).unwrap();
        states
            .iter()
            .map(|s| {
                let o =
                    checker.compute(&Dynamics::new(&body).to_velocity(s), &reference, f64::INFINITY).unwrap();
                o.cascade_radius_m.unwrap().powi(2) - start_m2
            })
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let rise = rise_over(SUBSTEPS);
    let long = rise_over(4 * SUBSTEPS);
    println!(
        "cascade at a perfect attitude, at rest, h = 1/120 s: rho_c^2 = {start_m2:.4e} m^2 rose {rise:.4e} m^2, bound {bound:.4e} m^2 ({:.3} of it); held 4x longer it rose {long:.4e} m^2",
        rise / bound
    );
    assert!(rise > 0.0, "the hold did not raise the radius here");
    assert!(rise <= bound, "{rise:e} > {bound:e}");
    assert!(long > bound, "a hold 4x longer went unnoticed: {long:e} <= {bound:e}");
}
