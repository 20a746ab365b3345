//! The true rigid body under Hamilton's equations: energy conservation at the integrators'
//! order, SO(3) drift of each integrator, and agreement of the (q, p) and (q, zeta) forms.

use hamnav_hamiltonian::{Dynamics, Integrator, MomentumState, RigidBody, VelocityState};
use hamnav_lie::nalgebra::{Matrix3, Vector3};
use hamnav_lie::{orthonormality_error, pose_from_coords, so3_exp};

fn tumbling_start() -> VelocityState {
    VelocityState::from_pose(
        &Vector3::new(0.5, -0.2, 1.0),
        &so3_exp(&Vector3::new(0.3, -0.4, 1.2)),
        &Vector3::new(0.4, -0.3, 0.2),
        &Vector3::new(6.0, -3.0, 12.0),
    )
}

fn asymmetric_body() -> RigidBody {
    RigidBody::new(0.027, Matrix3::from_diagonal(&Vector3::new(1.4e-5, 2.4e-5, 3.2e-5)), 9.81).unwrap()
}

/// Runs `steps` steps of `dt_s` with u = 0 and returns (max |H - H0| / T_max, max |R^T R - I|),
/// the energy error relative to the largest kinetic energy reached (the body falls freely).
fn run(body: &RigidBody, integrator: Integrator, dt_s: f64, steps: usize) -> (f64, f64) {
    let mut dynamics = Dynamics::new(body);
    let mut x = dynamics.to_momentum(&tumbling_start()).unwrap();
    let h0 = dynamics.hamiltonian(&x);
    let (mut max_dh, mut max_orth, mut max_t) = (0.0f64, 0.0f64, 0.0f64);
    let u = [0.0; 6];
    for _ in 0..steps {
        x = dynamics.step_momentum(&x, &u, dt_s, integrator);
        let terms = dynamics.terms(&x.q);
        max_t = max_t.max(terms.kinetic_energy(&x.p));
        max_dh = max_dh.max((dynamics.hamiltonian(&x) - h0).abs());
        max_orth = max_orth.max(orthonormality_error(&pose_from_coords(&x.q).1));
    }
    (max_dh / max_t, max_orth)
}

#[test]
fn energy_is_conserved_at_fourth_order_over_10k_steps() {
    for body in [RigidBody::paper_hexarotor(), asymmetric_body()] {
        for integrator in [Integrator::Rk4, Integrator::LieRk4] {
            let steps = 10_000;
            let dt = 2e-3;
            let (dh_coarse, orth_coarse) = run(&body, integrator, dt, steps);
            let (dh_fine, orth_fine) = run(&body, integrator, dt / 2.0, 2 * steps);
            let order = (dh_coarse / dh_fine).log2();
            println!(
                "{integrator:?}: |dH|/T = {dh_coarse:.3e} (dt {dt}) and {dh_fine:.3e} (dt {}), observed order {order:.2}; max |R^T R - I| = {orth_coarse:.3e} / {orth_fine:.3e}",
                dt / 2.0
            );
            // The energy error shrinks at the method's order (4), within the usual spread.
            assert!(order > 3.5, "{integrator:?} observed order {order}");
            // And is small relative to the energy scale.
            assert!(dh_coarse < 1e-8, "{integrator:?} relative energy drift {dh_coarse}");
            match integrator {
                // Machine precision per step: only rounding accumulates (no truncation error),
                // so the drift does not depend on the step size.
                Integrator::LieRk4 => assert!(
                    orth_coarse < 4.0 * f64::EPSILON * steps as f64
                        && orth_fine < 8.0 * f64::EPSILON * steps as f64,
                    "RKMK drift {orth_coarse}"
                ),
                Integrator::Rk4 => {
                    assert!(orth_coarse > 1e-12 && orth_coarse < 1e-4, "RK4 drift {orth_coarse}")
                }
            }
        }
    }
}

#[test]
fn momentum_and_velocity_forms_agree() {
    let body = asymmetric_body();
    let mut dynamics = Dynamics::new(&body);
    let start = tumbling_start();
    let mut xv = start;
    let mut xp = dynamics.to_momentum(&start).unwrap();
    let u = [0.01, -0.02, 0.3, 1e-5, -2e-5, 3e-6];
    for integrator in [Integrator::Rk4, Integrator::LieRk4] {
        // Rates agree exactly at one state.
        let (qd_p, _) = dynamics.momentum_rate(&xp, &u);
        let (qd_v, _) = dynamics.velocity_rate(&xv, &u).unwrap();
        assert!((qd_p - qd_v).norm() < 1e-12);
        for _ in 0..2000 {
            xv = dynamics.step_velocity(&xv, &u, 1e-3, integrator).unwrap();
            xp = dynamics.step_momentum(&xp, &u, 1e-3, integrator);
        }
        let back = dynamics.to_velocity(&xp);
        let dq = (back.q - xv.q).amax();
        let dz = (back.zeta - xv.zeta).amax();
        println!("{integrator:?}: after 2 s, |q_p - q_zeta| = {dq:.2e}, |zeta_p - zeta_zeta| = {dz:.2e}");
        assert!(dq < 1e-9 && dz < 1e-7, "{integrator:?}: {dq} {dz}");
    }
}

#[test]
fn hover_wrench_holds_still() {
    let body = RigidBody::paper_hexarotor();
    let mut dynamics = Dynamics::new(&body);
    let rotation = so3_exp(&Vector3::new(0.4, 0.1, -0.3));
    let start = VelocityState::from_pose(&Vector3::zeros(), &rotation, &Vector3::zeros(), &Vector3::zeros());
    // Body-frame force that cancels gravity.
    let f = rotation.transpose() * Vector3::new(0.0, 0.0, body.mass_kg() * body.gravity_m_s2());
    let u = [f.x, f.y, f.z, 0.0, 0.0, 0.0];
    let mut x = dynamics.to_momentum(&start).unwrap();
    for _ in 0..1000 {
        x = dynamics.step_momentum(&x, &u, 1e-3, Integrator::LieRk4);
    }
    assert!(x.position().norm() < 1e-12 && x.p.norm() < 1e-12);
    assert!((x.rotation() - rotation).amax() < 1e-14);
}

#[test]
fn bad_parameters_are_rejected_by_name() {
    let e = RigidBody::new(-1.0, Matrix3::identity(), 9.81).unwrap_err();
    assert!(e.to_string().contains("mass_kg = -1"), "{e}");
    let e = RigidBody::new(1.0, -Matrix3::identity(), 9.81).unwrap_err();
    assert!(e.to_string().contains("inertia_kg_m2"), "{e}");
    let dynamics = Dynamics::new(RigidBody::paper_hexarotor());
    assert!(dynamics.check_input(&[0.0; 4]).unwrap_err().to_string().contains("u has length 4, expected 6"));
    let _ = MomentumState { q: Default::default(), p: Default::default() };
}
