//! The conservative margin of `RobustMargin` as a property of the closed loop: the true
//! hexarotor under the IDA-PBC controller with the reference held, pushed by a force of norm up
//! to the design bound `delta` (constant in worst-case directions, pumping along the velocity,
//! pushing outwards along the position error, and seeded random gusts clipped to the bound),
//! never leaves the set the margin certified at the start: at every step
//! `|p(t) - p*|^2 <= rho^2(t0)` and the certified radius `rho(t)` is no larger than `rho(t0)`.
//! A control group shows the nominal radius `sqrt(2 H_d / k_p)` does not hold under the same
//! disturbances (from rest it is 0).

use hamnav_control::{ControlConfig, Controller, MarginRule, Reference, RobustMargin};
use hamnav_hamiltonian::{Dynamics, Integrator, RigidBody, VelocityState};
use hamnav_lie::nalgebra::{Matrix3, Vector3, Vector6};
use hamnav_lie::so3_exp;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DT_S: f64 = 1e-3;
const STEPS: usize = 5_000;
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

struct Outcome {
    /// The largest `|p - p*|^2 / rho^2(t0)` over the run.
    worst_ratio: f64,
    /// The largest `rho^2(t) / rho^2(t0)`.
    worst_radius_growth: f64,
    /// The largest `|p - p*|^2 / (2 H_d(t0) / k_p)` (the nominal certificate).
    worst_nominal_ratio: f64,
}

fn fly(start: &VelocityState, reference: &Reference, push: Push) -> Outcome {
    let body = RigidBody::paper_hexarotor();
    let config = ControlConfig::paper_hexarotor();
    let robust = RobustMargin::new(BOUND_N, body.mass_kg(), body.inertia_kg_m2(), &config.gains).unwrap();
    let mut controller = Controller::new(&body, config).unwrap().with_margin(MarginRule::Robust(robust));
    let mut plant = Dynamics::new(&body);
    let mut x = plant.to_momentum(start).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(match push {
        Push::Gusts(s) => s,
        _ => 0,
    });
    let mut gust = Vector3::zeros();
    let (mut rho0_m2, mut nominal0_m2) = (0.0, 0.0);
    let mut out = Outcome { worst_ratio: 0.0, worst_radius_growth: 0.0, worst_nominal_ratio: 0.0 };
    for k in 0..STEPS {
        let seen = plant.to_velocity(&x);
        // dbar does not enter the certified radius; 10 m keeps the margin positive.
        let c = controller.compute(&seen, reference, 10.0).unwrap();
        let rho_m2 = c.certified_radius_m * c.certified_radius_m;
        if k == 0 {
            rho0_m2 = rho_m2;
            nominal0_m2 = c.energy_radius_m * c.energy_radius_m;
        }
        let e2 = c.position_error_m.norm_squared();
        out.worst_ratio = out.worst_ratio.max(e2 / rho0_m2);
        out.worst_radius_growth = out.worst_radius_growth.max(rho_m2 / rho0_m2);
        out.worst_nominal_ratio = out.worst_nominal_ratio.max(e2 / nominal0_m2);
        let r = seen.rotation();
        let v_world = r * seen.zeta.fixed_rows::<3>(0);
        let along =
            |u: Vector3<f64>| if u.norm() > 1e-12 { u.normalize() * BOUND_N } else { Vector3::zeros() };
        let f_world = match push {
            Push::Constant(d) => Vector3::from(d).normalize() * BOUND_N,
            Push::AlongVelocity => along(v_world),
            Push::Outwards => along(c.position_error_m),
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
        let u = c.u();
        let wrench = Vector6::new(u[0] + f_body.x, u[1] + f_body.y, u[2] + f_body.z, u[3], u[4], u[5]);
        x = plant.step_momentum(&x, wrench.as_slice(), DT_S, Integrator::LieRk4);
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

#[test]
fn the_certified_set_holds_under_forces_up_to_the_bound() {
    let pushes = [
        Push::Constant([1.0, 0.0, 0.0]),
        Push::Constant([0.0, 1.0, 0.0]),
        Push::Constant([0.0, 0.0, -1.0]),
        Push::AlongVelocity,
        Push::Outwards,
        Push::Gusts(1),
        Push::Gusts(2),
    ];
    let mut nominal_broken = 0;
    for (name, start, reference) in starts() {
        for push in pushes {
            let o = fly(&start, &reference, push);
            assert!(
                o.worst_ratio <= 1.0,
                "{name}, {push:?}: |p - p*|^2 reached {} of rho^2(t0)",
                o.worst_ratio
            );
            assert!(
                o.worst_radius_growth <= 1.0 + 1e-9,
                "{name}, {push:?}: the certified radius grew by {}",
                o.worst_radius_growth - 1.0
            );
            nominal_broken += usize::from(o.worst_nominal_ratio > 1.0);
        }
    }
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
    let o = fly(&start, &reference, Push::Constant([1.0, 0.0, 0.0]));
    // (delta / k_p)^2 / rho^2 with rho about 9.7 delta: about 0.17.
    assert!(o.worst_ratio > 0.15, "{name}: {}", o.worst_ratio);
}
