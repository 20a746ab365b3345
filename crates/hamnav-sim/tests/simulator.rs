//! The simulator against the dynamics it steps: energy conservation with zero input, step
//! by step agreement with `Dynamics`, closed-form motions, exact time keeping, and input and
//! setting validation.

use hamnav_hamiltonian::{Dynamics, Integrator, RigidBody, STANDARD_GRAVITY_M_S2, VelocityState};
use hamnav_lie::{orthonormality_error, so3_exp};
use hamnav_sim::{SimError, Simulator, SimulatorConfig};
use nalgebra::{Matrix3, Vector3, Vector6};

fn tumbling() -> VelocityState {
    VelocityState::from_pose(
        &Vector3::new(0.3, -0.1, 1.0),
        &so3_exp(&Vector3::new(0.4, -0.9, 2.0)),
        &Vector3::new(0.5, -0.2, 0.3),
        &Vector3::new(3.0, -2.0, 5.0),
    )
}

fn config(rate: f64, integrator: Integrator) -> SimulatorConfig {
    SimulatorConfig { physics_rate_hz: rate, integrator }
}

#[test]
fn energy_is_conserved_with_zero_input() {
    let body = RigidBody::paper_hexarotor();
    for integrator in [Integrator::LieRk4, Integrator::Rk4] {
        let mut sim = Simulator::new(body.clone(), &config(480.0, integrator), &tumbling()).unwrap();
        // The energy written out, m |v|^2 / 2 + w^T J w / 2 + m g z, from the body-frame
        // velocity: not the simulator's (or the dynamics') own Hamiltonian.
        let energy = |sim: &Simulator<RigidBody>| {
            let (v, w) = (sim.zeta().fixed_rows::<3>(0), sim.zeta().fixed_rows::<3>(3));
            let kinetic = 0.5 * body.mass_kg() * v.norm_squared() + 0.5 * w.dot(&(body.inertia_kg_m2() * w));
            (kinetic, kinetic + body.mass_kg() * body.gravity_m_s2() * sim.position_m().z)
        };
        let h0 = energy(&sim).1;
        assert!((sim.energy_j() - h0).abs() <= 1e-12 * h0.abs(), "{} vs {h0}", sim.energy_j());
        let mut max_rel = 0.0f64;
        let mut max_kinetic = 0.0f64;
        for _ in 0..4800 {
            sim.step();
            let (kinetic, h) = energy(&sim);
            max_kinetic = max_kinetic.max(kinetic);
            max_rel = max_rel.max((h - h0).abs());
        }
        assert!((sim.energy_j() - energy(&sim).1).abs() <= 1e-12 * h0.abs());
        let rel = max_rel / max_kinetic;
        // Ten seconds of free fall and tumbling at 480 Hz: RK4's energy error is O(h^4).
        assert!(rel < 1e-8, "{integrator:?}: relative energy drift {rel:e}");
        if integrator == Integrator::LieRk4 {
            // Only rounding accumulates: a few ulps per step over 4800 steps.
            let drift = orthonormality_error(&sim.rotation());
            assert!(drift < 4.0 * f64::EPSILON * 4800.0, "LieRk4 rotation drift {drift:e}");
        }
    }
}

#[test]
fn matches_dynamics_stepping_exactly() {
    let body = RigidBody::paper_hexarotor();
    let u = [0.01, -0.02, 0.3, 1e-4, -2e-4, 5e-5];
    for integrator in [Integrator::LieRk4, Integrator::Rk4] {
        let mut sim = Simulator::new(body.clone(), &config(240.0, integrator), &tumbling()).unwrap();
        sim.set_input(&u).unwrap();
        let mut dynamics = Dynamics::new(&body);
        let mut x = dynamics.to_momentum(&tumbling()).unwrap();
        let mut xv = tumbling();
        for _ in 0..500 {
            sim.step();
            x = dynamics.step_momentum(&x, &u, 1.0 / 240.0, integrator);
            xv = dynamics.step_velocity(&xv, &u, 1.0 / 240.0, integrator).unwrap();
            assert_eq!(sim.momentum_state(), &x);
        }
        // The (q, zeta) form of the same step agrees to rounding (M is constant).
        assert!((sim.state().q - xv.q).amax() < 1e-12);
        assert!((sim.state().zeta - xv.zeta).amax() < 1e-9);
    }
}

#[test]
fn hover_wrench_holds_position_and_constant_force_gives_a_parabola() {
    let body = RigidBody::paper_hexarotor();
    let level = VelocityState::from_pose(
        &Vector3::new(1.0, 2.0, 3.0),
        &Matrix3::identity(),
        &Vector3::zeros(),
        &Vector3::zeros(),
    );
    let mut sim = Simulator::new(body.clone(), &SimulatorConfig::default(), &level).unwrap();
    let mg = body.mass_kg() * STANDARD_GRAVITY_M_S2;
    sim.set_input(&[0.0, 0.0, mg, 0.0, 0.0, 0.0]).unwrap();
    sim.step_n(4800);
    assert!((sim.position_m() - Vector3::new(1.0, 2.0, 3.0)).amax() < 1e-12);
    assert!(sim.zeta().amax() < 1e-12);

    // An extra 0.027 N along body x on a level body: p_x = a t^2 / 2 with a = 1 m/s^2.
    sim.reset(&level).unwrap();
    sim.set_input(&[0.027, 0.0, mg, 0.0, 0.0, 0.0]).unwrap();
    sim.step_n(960);
    assert_eq!(sim.time_s(), 2.0);
    assert!((sim.position_m().x - (1.0 + 0.5 * 4.0)).abs() < 1e-12, "{}", sim.position_m().x);
    assert!((sim.velocity_world_m_s().x - 2.0).abs() < 1e-12);
}

#[test]
fn constant_torque_about_a_principal_axis_spins_up_linearly() {
    let body = RigidBody::paper_hexarotor();
    let mut sim = Simulator::new(body.clone(), &SimulatorConfig::default(), &tumbling()).unwrap();
    let start = VelocityState::from_pose(
        &Vector3::zeros(),
        &Matrix3::identity(),
        &Vector3::zeros(),
        &Vector3::zeros(),
    );
    sim.reset(&start).unwrap();
    let mg = body.mass_kg() * STANDARD_GRAVITY_M_S2;
    // tau_z = 3.2e-5 N m gives w_z' = 1 rad/s^2 and yaw = t^2 / 2.
    sim.set_input(&[0.0, 0.0, mg, 0.0, 0.0, 3.2e-5]).unwrap();
    sim.step_n(480);
    assert!((sim.angular_velocity_body_rad_s() - Vector3::new(0.0, 0.0, 1.0)).amax() < 1e-12);
    let yaw = sim.rotation()[(1, 0)].atan2(sim.rotation()[(0, 0)]);
    assert!((yaw - 0.5).abs() < 1e-12, "{yaw}");
}

#[test]
fn time_is_the_step_counter_over_the_rate() {
    let mut sim =
        Simulator::new(RigidBody::paper_hexarotor(), &config(480.0, Integrator::LieRk4), &tumbling())
            .unwrap();
    for k in 1..=2400u64 {
        sim.step();
        assert_eq!(sim.time_s(), k as f64 / 480.0);
        if k % 4 == 0 {
            // Exactly on the 120 Hz sample grid.
            assert_eq!(sim.time_s(), (k / 4) as f64 / 120.0);
        }
    }
    assert_eq!(sim.step_count(), 2400);
    assert_eq!(sim.time_s(), 5.0);
    sim.reset(&tumbling()).unwrap();
    assert_eq!(sim.time_s(), 0.0);
}

#[test]
fn invalid_settings_inputs_and_states_are_rejected() {
    let body = RigidBody::paper_hexarotor();
    for rate in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let e = Simulator::new(body.clone(), &config(rate, Integrator::LieRk4), &tumbling()).err().unwrap();
        assert!(matches!(e, SimError::InvalidParameter { field: "physics_rate_hz", .. }), "{e}");
        assert!(e.to_string().contains("physics_rate_hz"));
    }
    let mut sim = Simulator::new(body.clone(), &SimulatorConfig::default(), &tumbling()).unwrap();
    let e = sim.set_input(&[0.0; 5]).unwrap_err();
    assert_eq!(e, SimError::WrongInputLength { actual: 5, expected: 6 });
    let e = sim.set_input(&[0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0]).unwrap_err();
    assert!(matches!(e, SimError::NonFiniteInput { index: 2, .. }), "{e}");
    let e = sim.set_input(&[0.0, 0.0, 0.0, 0.0, f64::INFINITY, 0.0]).unwrap_err();
    assert!(e.to_string().contains("u[4] = inf"), "{e}");
    // The held input is unchanged by a rejected one.
    assert_eq!(sim.input(), &[0.0; 6]);

    let mut bad = tumbling();
    bad.q[7] = f64::NAN;
    assert!(sim.reset(&bad).unwrap_err().to_string().contains("q[7]"));
    let mut bad = tumbling();
    bad.q[3] += 1e-3;
    assert!(sim.reset(&bad).unwrap_err().to_string().contains("not a rotation"));
    let mut bad = tumbling();
    bad.zeta = Vector6::new(0.0, 0.0, 0.0, f64::NAN, 0.0, 0.0);
    assert!(sim.reset(&bad).unwrap_err().to_string().contains("zeta[3]"));
    // A rotation off SO(3) by less than the tolerance is projected onto it.
    let mut near = tumbling();
    near.q[3] += 1e-8;
    sim.reset(&near).unwrap();
    let residual = orthonormality_error(&sim.rotation());
    assert!(residual < 16.0 * f64::EPSILON, "{residual:e}");
}
