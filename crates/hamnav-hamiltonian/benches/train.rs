//! Training hot path (criterion): one full-batch iteration (loss + gradient by back-propagation
//! through RK4) of the engine on a 432-window dataset, for small, medium and the paper's
//! network sizes, f64 and f32.
//! (`cargo xtask bench train` reports the same with GFLOP/s against a measured matmul peak.)

use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};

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

fn bench(c: &mut Criterion) {
    let d = dataset(432);
    let mut group = c.benchmark_group("train_iteration_432_windows");
    group.sample_size(10).measurement_time(Duration::from_secs(10));
    for (name, config, chunk) in [
        ("small_8x8", ModelConfig::hexarotor(0.027, vec![8, 8], 1e4, vec![8, 8]), 108),
        ("medium_32x32", ModelConfig::hexarotor(0.027, vec![32, 32], 1e4, vec![32, 32]), 108),
        ("paper_400", ModelConfig::hexarotor(0.027, vec![400, 400, 400], 1e4, vec![400, 400]), 216),
    ] {
        for precision in [Precision::F64, Precision::F32] {
            let model = NeuralHamiltonian::new(&config, 1).unwrap();
            let mut ev =
                LossEvaluator::new(&config, &d, 1, Some(GradientMethod::Backprop), precision, 2, chunk)
                    .unwrap();
            let mut g = vec![0.0; model.num_params()];
            group.bench_function(format!("{name}_{precision:?}"), |b| {
                b.iter(|| ev.evaluate(&model, Some(&mut g)))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
