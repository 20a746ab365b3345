//! Training hot path: seconds per full-batch iteration (loss + gradient) of the engine on a
//! 432-window dataset for the paper's network sizes and a small network, f64 and f32.
//! (`cargo xtask bench train` reports the same with GFLOP/s against a measured matmul peak.)

use std::time::Instant;

use hamnav_hamiltonian::{
    Dataset, Dynamics, GradientMethod, Integrator, LossEvaluator, ModelConfig, NeuralHamiltonian, Precision,
    RigidBody, VelocityState, Window,
};
use hamnav_lie::nalgebra::{Vector3, Vector6};
use hamnav_lie::{coords_from_pose, so3_exp};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn dataset(windows: usize) -> Dataset {
    let body = RigidBody::paper_hexarotor();
    let mut dynamics = Dynamics::new(&body);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut out = Vec::new();
    for i in 0..windows {
        let mut r = || 2.0 * rng.random::<f64>() - 1.0;
        let rot = so3_exp(&Vector3::new(r(), r(), r()));
        let mut x = VelocityState {
            q: coords_from_pose(&Vector3::zeros(), &rot),
            zeta: Vector6::new(r(), r(), r(), 3.0 * r(), 3.0 * r(), 3.0 * r()),
        };
        let f = rot.transpose() * Vector3::new(0.0, 0.0, 0.027 * 9.80665);
        let u =
            vec![f.x + 0.05 * r(), f.y + 0.05 * r(), f.z + 0.05 * r(), 2e-5 * r(), 2e-5 * r(), 2e-5 * r()];
        let (mut t, mut q, mut z) = (vec![0.0], vec![x.q], vec![x.zeta]);
        for k in 1..=5 {
            x = dynamics.step_velocity(&x, &u, 1.0 / 120.0, Integrator::LieRk4).unwrap();
            t.push(k as f64 / 120.0);
            q.push(x.q);
            z.push(x.zeta);
        }
        out.push(Window {
            flight: (i / 24) as u32,
            index: (i % 24) as u32,
            t_s: t,
            q,
            zeta: z,
            u,
            position_offset_m: Vector3::zeros(),
        });
    }
    Dataset { windows: out }
}

fn main() {
    let d = dataset(432);
    let filter: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    for (name, config, chunk) in [
        ("paper 400x3 / 400x2", ModelConfig::hexarotor(0.027, vec![400, 400, 400], 1e4, vec![400, 400]), 216),
        ("small 32x2 / 32x2", ModelConfig::hexarotor(0.027, vec![32, 32], 1e4, vec![32, 32]), 108),
    ] {
        for precision in [Precision::F64, Precision::F32] {
            let label = format!("{name} {precision:?}");
            if !filter.is_empty() && !filter.iter().any(|f| label.contains(f.as_str())) {
                continue;
            }
            let model = NeuralHamiltonian::new(&config, 1).unwrap();
            let mut ev =
                LossEvaluator::new(&config, &d, 1, Some(GradientMethod::Backprop), precision, 2, chunk)
                    .unwrap();
            let mut g = vec![0.0; model.num_params()];
            ev.evaluate(&model, Some(&mut g));
            let start = Instant::now();
            let mut n = 0;
            while n < 3 || start.elapsed().as_secs_f64() < 3.0 {
                ev.evaluate(&model, Some(&mut g));
                n += 1;
            }
            println!(
                "{label:32} {:8.4} s/iteration ({} params)",
                start.elapsed().as_secs_f64() / n as f64,
                model.num_params()
            );
        }
    }
}
