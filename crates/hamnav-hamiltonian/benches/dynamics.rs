//! Criterion benchmarks: one RK4 step and one Lie-group (RKMK4) step of the true model.
#![allow(missing_docs)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use hamnav_hamiltonian::{Dynamics, Integrator, RigidBody, VelocityState};
use hamnav_lie::nalgebra::Vector3;
use hamnav_lie::so3_exp;

fn bench(c: &mut Criterion) {
    let body = RigidBody::paper_hexarotor();
    let mut dynamics = Dynamics::new(&body);
    let start = VelocityState::from_pose(
        &Vector3::new(0.1, 0.2, 0.3),
        &so3_exp(&Vector3::new(0.3, -0.2, 0.5)),
        &Vector3::new(0.5, 0.0, -0.2),
        &Vector3::new(1.0, 2.0, -0.5),
    );
    let x = dynamics.to_momentum(&start).expect("valid start");
    let u = [0.01, 0.0, 0.27, 1e-6, 0.0, -1e-6];
    for (name, integrator) in
        [("true_model_rk4_step", Integrator::Rk4), ("true_model_lie_rk4_step", Integrator::LieRk4)]
    {
        c.bench_function(name, |b| {
            b.iter(|| dynamics.step_momentum(black_box(&x), black_box(&u), 1e-3, integrator))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
