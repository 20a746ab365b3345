//! Shared helpers of the learned-model tests: small models and in-memory datasets simulated
//! with the true rigid body (windows of constant control, positions shifted to 0).
#![allow(dead_code)]

use hamnav_hamiltonian::{
    Dataset, Dynamics, InputMatrixConfig, Integrator, MassBlockConfig, ModelConfig, NeuralHamiltonian,
    PotentialConfig, RigidBody, VelocityState, Window,
};
use hamnav_lie::nalgebra::{Vector3, Vector6};
use hamnav_lie::{coords_from_pose, so3_exp};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The paper's hexarotor structure with tiny networks.
pub fn hexarotor_config(hidden: usize) -> ModelConfig {
    ModelConfig::hexarotor(0.027, vec![hidden, hidden], 1e4, vec![hidden])
}

/// The general structure: both mass blocks, the potential and a 6 x `inputs` B learned.
pub fn general_config(inputs: usize) -> ModelConfig {
    ModelConfig {
        inputs,
        linear_mass: MassBlockConfig::Learned {
            hidden: vec![5, 4],
            scale: 2.0,
            epsilon: 0.05,
            init_output_gain: 0.5,
        },
        angular_mass: MassBlockConfig::Learned {
            hidden: vec![6],
            scale: 3.0,
            epsilon: 0.02,
            init_output_gain: 0.5,
        },
        potential: PotentialConfig::Learned { hidden: vec![4, 3], scale: 0.5, init_output_gain: 0.5 },
        input_matrix: InputMatrixConfig::Learned {
            hidden: vec![5],
            scale: 1.5,
            init_output_gain: 0.5,
            normalized: true,
            control_rms: Some((0..inputs).map(|j| 0.1 + 0.05 * j as f64).collect()),
        },
    }
}

/// A model with its parameters perturbed away from the initialization, so that every term
/// (including the potential's `w` and off-diagonal entries of `L`) is non-trivial.
pub fn perturbed(config: &ModelConfig, seed: u64, amount: f64) -> NeuralHamiltonian {
    let mut m = NeuralHamiltonian::new(config, seed).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
    for p in m.params_mut() {
        *p += amount * (2.0 * rng.random::<f64>() - 1.0);
    }
    m
}

/// A random state near hover.
pub fn random_state(rng: &mut ChaCha8Rng, scale: f64) -> VelocityState {
    let mut r = || 2.0 * rng.random::<f64>() - 1.0;
    let rot = so3_exp(&Vector3::new(r(), r(), r()));
    let pos = Vector3::new(r(), r(), r()) * 3.0;
    let v = Vector3::new(r(), r(), r()) * scale;
    let w = Vector3::new(r(), r(), r()) * 3.0 * scale;
    VelocityState { q: coords_from_pose(&pos, &rot), zeta: Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z) }
}

/// `flights` simulated flights of `windows_per_flight` contiguous windows of `steps` samples
/// at `rate_hz`, each window under a constant random control near hover (6 inputs).
pub fn simulated_dataset(
    flights: u32,
    windows_per_flight: u32,
    steps: usize,
    rate_hz: f64,
    seed: u64,
) -> Dataset {
    let body = RigidBody::paper_hexarotor();
    let mut dynamics = Dynamics::new(&body);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dt = 1.0 / rate_hz;
    let mut windows = Vec::new();
    for f in 0..flights {
        let mut x = random_state(&mut rng, 0.5);
        let mut t = 0.0;
        for i in 0..windows_per_flight {
            let (_, rot) = hamnav_lie::pose_from_coords(&x.q);
            let hover = rot.transpose() * Vector3::new(0.0, 0.0, body.mass_kg() * body.gravity_m_s2());
            let mut r = || 2.0 * rng.random::<f64>() - 1.0;
            let u = vec![
                hover.x + 0.05 * r(),
                hover.y + 0.05 * r(),
                hover.z + 0.05 * r(),
                2e-5 * r(),
                2e-5 * r(),
                2e-5 * r(),
            ];
            let mut ts = vec![t];
            let mut qs = vec![x.q];
            let mut zs = vec![x.zeta];
            for _ in 0..steps {
                for _ in 0..10 {
                    x = dynamics.step_velocity(&x, &u, dt / 10.0, Integrator::LieRk4).unwrap();
                }
                t += dt;
                ts.push(t);
                qs.push(x.q);
                zs.push(x.zeta);
            }
            let offset = Vector3::new(qs[0][0], qs[0][1], qs[0][2]);
            let q = qs
                .iter()
                .map(|q| {
                    let mut q = *q;
                    for j in 0..3 {
                        q[j] -= offset[j];
                    }
                    q
                })
                .collect();
            windows.push(Window { flight: f, index: i, t_s: ts, q, zeta: zs, u, position_offset_m: offset });
        }
    }
    Dataset { windows }
}

/// The same windows with `u` restricted or padded to `inputs` entries.
pub fn with_inputs(d: &Dataset, inputs: usize) -> Dataset {
    let mut d = d.clone();
    for w in &mut d.windows {
        w.u.resize(inputs, 0.0);
    }
    d
}

/// A model of structure `config` (a hexarotor structure: known mass, learned `J^-1` and 6 x 6
/// `B`) that equals the true rigid body: the output layers' weights are zero and their biases
/// give `J^-1` and `B = I`.
pub fn truth_model(config: &ModelConfig) -> NeuralHamiltonian {
    truth_model_scaled(config, 1.0)
}

/// [`truth_model`] with the scale ambiguity of section 3.2 applied: `J^-1 / gamma` and the
/// torque rows of `B` times `gamma` (`B = diag(I, gamma I)`), which gives the same
/// trajectories as the truth for every control.
pub fn truth_model_scaled(config: &ModelConfig, gamma: f64) -> NeuralHamiltonian {
    let model = NeuralHamiltonian::new(config, 1).unwrap();
    let body = RigidBody::paper_hexarotor();
    let (
        MassBlockConfig::Learned { hidden: jh, scale: js, epsilon, .. },
        InputMatrixConfig::Learned { hidden: bh, .. },
    ) = (&config.angular_mass, &config.input_matrix)
    else {
        panic!("truth_model needs a learned J^-1 and B");
    };
    let j_inv = body.m_inv();
    let b_last = format!("input_matrix.{}", bh.len());
    let j_last = format!("angular_mass.{}", jh.len());
    let mut tensors = model.tensors();
    for (name, _, v) in tensors.iter_mut() {
        if *name == format!("{j_last}.weight") || *name == format!("{b_last}.weight") {
            v.fill(0.0);
        } else if *name == format!("{j_last}.bias") {
            v.fill(0.0);
            for k in 0..3 {
                v[k] = (j_inv[(3 + k, 3 + k)] / (gamma * js) - epsilon).sqrt();
            }
        } else if *name == format!("{b_last}.bias") {
            v.fill(0.0);
            for i in 0..6 {
                v[i + 6 * i] = 1.0;
            }
        }
    }
    let m = NeuralHamiltonian::from_tensors(config, &tensors).unwrap();
    // Scale the B outputs so that B = diag(I, gamma I) exactly (B_ii = entry_scale * o_ii).
    let q = coords_from_pose(&Vector3::zeros(), &so3_exp(&Vector3::new(0.1, 0.2, 0.3)));
    let b = m.input_matrix(&q);
    for (name, _, v) in tensors.iter_mut() {
        if *name == format!("{b_last}.bias") {
            for i in 0..6 {
                v[i + 6 * i] /= b[(i, i)];
                if i >= 3 {
                    v[i + 6 * i] *= gamma;
                }
            }
        }
    }
    NeuralHamiltonian::from_tensors(config, &tensors).unwrap()
}
