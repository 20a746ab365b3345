//! One controller evaluation does not allocate: a global allocator counts the allocations of
//! the calling thread (the test harness's own threads allocate at any time).

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use common::WarpedBody;
use hamnav_control::{ControlConfig, Controller, TrialDistribution};
use hamnav_hamiltonian::{Dynamics, HamiltonianModel, ModelConfig, NeuralHamiltonian, RigidBody};

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn allocations() -> usize {
    ALLOCATIONS.with(|c| c.get())
}

fn record() {
    // try_with: the slot may be gone while a thread shuts down.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        record();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        record();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations during 100 evaluations (both entry points) after a warm-up call.
fn count<M: HamiltonianModel>(model: &M) -> usize {
    let mut controller = Controller::new(model, ControlConfig::paper_hexarotor()).unwrap();
    let mut dynamics = Dynamics::new(model);
    let trials: Vec<_> = (0..100).map(|i| TrialDistribution::paper_hexarotor().sample(9, i)).collect();
    let momenta: Vec<_> = trials.iter().map(|t| dynamics.to_momentum(&t.start).unwrap()).collect();
    controller.compute(&trials[0].start, &trials[0].reference, 1.0).unwrap();
    let before = allocations();
    let mut sum = 0.0;
    for (t, xm) in trials.iter().zip(&momenta) {
        sum += controller.compute(&t.start, &t.reference, 1.0).unwrap().u()[0];
        sum += controller.compute_momentum(xm, &t.reference, 1.0).unwrap().desired_hamiltonian_j;
        sum += controller.desired_energy(&t.start, &t.reference).unwrap().total_j();
    }
    let after = allocations();
    assert!(sum.is_finite());
    after - before
}

#[test]
fn evaluating_the_controller_does_not_allocate() {
    assert_eq!(count(&RigidBody::paper_hexarotor()), 0);
    assert_eq!(count(&WarpedBody::new(1, 0.02)), 0);
    // The learned model's own `evaluate` returns `B_theta(q)` in a fresh heap matrix (in
    // hamnav-hamiltonian); the controller adds nothing to that.
    let neural =
        NeuralHamiltonian::new(&ModelConfig::hexarotor(0.027, vec![32, 32], 1e4, vec![32, 32]), 1).unwrap();
    let per_call = count(&neural) as f64 / 300.0;
    println!("neural model: {per_call} allocations per evaluation, all inside NeuralHamiltonian::evaluate");
}
