//! Open-loop rollouts under held controls: adaptive Dormand-Prince against fine fixed-step
//! RKMK4, flights reassembled from windows reproduce the simulated data, and the evaluation
//! of a model equal to the truth reports zero error with scale 1.

mod common;

use common::*;
use hamnav_hamiltonian::{
    InputMatrixConfig, MassBlockConfig, ModelConfig, NeuralHamiltonian, PotentialConfig, RigidBody,
    RolloutMethod, STANDARD_GRAVITY_M_S2, evaluate_model, flights_from_windows, rollout, state_errors,
};

#[test]
fn dormand_prince_matches_fine_fixed_steps_and_reassembled_flights_match_the_data() {
    let data = simulated_dataset(3, 6, 5, 120.0, 31);
    let flights = flights_from_windows(&data).unwrap();
    assert_eq!(flights.len(), 3);
    let body = RigidBody::paper_hexarotor();
    for f in &flights {
        assert_eq!(f.t_s.len(), 6 * 5 + 1);
        assert_eq!(f.controls.len(), 30);
        let dp = rollout(
            &body,
            &f.states[0],
            &f.t_s,
            &f.controls,
            RolloutMethod::DormandPrince { rtol: 1e-11, atol: 1e-13 },
        )
        .unwrap();
        let fine = rollout(&body, &f.states[0], &f.t_s, &f.controls, RolloutMethod::LieRk4 { substeps: 40 })
            .unwrap();
        for ((a, b), d) in dp.iter().zip(&fine).zip(&f.states) {
            let (dp_m, da) = state_errors(a, b);
            assert!(dp_m < 1e-9 && da < 1e-9, "{dp_m} {da}");
            // The data were simulated with RKMK4 at 10 steps per sample: same trajectory.
            let (dp_m, da) = state_errors(a, d);
            assert!(dp_m < 1e-7 && da < 1e-7, "{dp_m} {da}");
        }
    }
    // A gap in a flight is an error naming it.
    let mut broken = data.clone();
    broken.windows.remove(2);
    let e = flights_from_windows(&broken).unwrap_err().to_string();
    assert!(e.contains("flight 0") && e.contains("window 3"), "{e}");
}

#[test]
fn a_model_equal_to_the_truth_evaluates_to_zero_error() {
    let data = simulated_dataset(2, 6, 5, 120.0, 32);
    let exact = ModelConfig {
        inputs: 6,
        linear_mass: MassBlockConfig::KnownMass { mass_kg: 0.027 },
        angular_mass: MassBlockConfig::KnownInertia {
            inertia_kg_m2: [[2.4e-5, 0.0, 0.0], [0.0, 2.4e-5, 0.0], [0.0, 0.0, 3.2e-5]],
        },
        potential: PotentialConfig::Gravity { mass_kg: 0.027, gravity_m_s2: STANDARD_GRAVITY_M_S2 },
        input_matrix: InputMatrixConfig::Identity,
    };
    let model = NeuralHamiltonian::new(&exact, 0).unwrap();
    assert_eq!(model.num_params(), 0);
    let e =
        evaluate_model(&model, &RigidBody::paper_hexarotor(), &data, 1.0, RolloutMethod::default()).unwrap();
    assert_eq!((e.scale.linear, e.scale.angular), (1.0, 1.0));
    assert!(e.errors.j_inv_rel_err < 1e-12 && e.errors.b_rel_err.unwrap() < 1e-12);
    assert!(e.errors.rollout_pos_err_m < 1e-7 && e.errors.rollout_att_err_deg < 1e-5, "{e:?}");
    // A learned model scaled by gamma in the angular block (J^-1 / gamma, torque rows of B
    // times gamma: the same dynamics) is recognized as the truth: the fitted scale is gamma,
    // and after it J^-1, B and the rollouts agree with the truth.
    let hexa = hexarotor_config(4);
    for gamma in [2.5, 0.4] {
        let m = truth_model_scaled(&hexa, gamma);
        let e = evaluate_model(
            &m,
            &RigidBody::paper_hexarotor(),
            &data,
            0.2,
            RolloutMethod::LieRk4 { substeps: 2 },
        )
        .unwrap();
        assert!(e.scale.angular > 0.0 && e.errors.j_inv_rel_err.is_finite());
        assert_eq!(e.scale.linear, 1.0, "the mass is known");
        assert!((e.scale.angular / gamma - 1.0).abs() < 1e-6, "gamma {gamma}: fitted {:?}", e.scale);
        let b = e.errors.b_rel_err.unwrap();
        assert!(
            e.errors.j_inv_rel_err < 1e-6 && b < 1e-6,
            "gamma {gamma}: J^-1 {} B {b}",
            e.errors.j_inv_rel_err
        );
        assert!(
            e.errors.b_rel_err_control_weighted.unwrap() < 1e-6 && e.errors.m_inv_linear_rel_err < 1e-12,
            "{e:?}"
        );
        assert!(
            e.errors.rollout_pos_err_m < 1e-7 && e.errors.rollout_att_err_deg < 1e-5,
            "gamma {gamma}: {e:?}"
        );
        // Unscaled, the same model is far from the truth: the fit is what recognizes it.
        let raw_j = (m.inverse_mass(&data.windows[0].q[0]) - *RigidBody::paper_hexarotor().m_inv()).norm()
            / RigidBody::paper_hexarotor().m_inv().norm();
        assert!(raw_j > 0.1, "gamma {gamma}: unscaled J^-1 error {raw_j}");
    }
}
