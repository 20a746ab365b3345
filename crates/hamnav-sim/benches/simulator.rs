//! Hot paths of the simulated flight loop: one physics step of the true model with each
//! integrator, one PID update, and one 24 Hz hold (one PID update and 20 physics steps).
//!
//! `cargo bench -p hamnav-sim --bench simulator`
#![allow(missing_docs)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use hamnav_hamiltonian::{Integrator, RigidBody, VelocityState};
use hamnav_lie::{Pose, so3_exp};
use hamnav_sim::{PidController, PidGains, Simulator, SimulatorConfig};
use nalgebra::Vector3;

fn start() -> VelocityState {
    VelocityState::from_pose(
        &Vector3::new(0.1, -0.2, 0.3),
        &so3_exp(&Vector3::new(0.3, -0.2, 0.5)),
        &Vector3::new(0.2, 0.1, -0.1),
        &Vector3::new(1.0, -0.5, 2.0),
    )
}

fn bench(c: &mut Criterion) {
    let body = RigidBody::paper_hexarotor();
    for (name, integrator) in [("lie_rk4", Integrator::LieRk4), ("rk4", Integrator::Rk4)] {
        let mut sim =
            Simulator::new(body.clone(), &SimulatorConfig { physics_rate_hz: 480.0, integrator }, &start())
                .unwrap();
        sim.set_input(&[0.01, -0.01, 0.27, 1e-5, -1e-5, 2e-5]).unwrap();
        c.bench_function(&format!("simulator_step_{name}"), |b| {
            b.iter(|| {
                sim.step();
                black_box(sim.state());
            })
        });
    }
    let mut pid = PidController::new(PidGains::default(), &body).unwrap();
    pid.set_target(&Pose::new(so3_exp(&Vector3::new(0.0, 0.0, 1.0)), Vector3::new(1.0, 0.5, 0.2))).unwrap();
    let x = start();
    c.bench_function("pid_update", |b| b.iter(|| black_box(pid.update(black_box(&x), 1.0 / 24.0))));
    let mut sim = Simulator::new(body.clone(), &SimulatorConfig::default(), &start()).unwrap();
    c.bench_function("hold_24hz_pid_plus_20_steps", |b| {
        b.iter(|| {
            let u = pid.update(sim.state(), 1.0 / 24.0);
            sim.set_input(u.as_slice()).unwrap();
            sim.step_n(20);
            if sim.time_s() > 100.0 {
                sim.reset(&start()).unwrap();
            }
            black_box(sim.state());
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
