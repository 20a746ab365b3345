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
    // The learned model evaluates into the controller's reused `ModelTerms` (its per-thread
    // scratch is made by the warm-up call), so a control step with it does not allocate either.
    let neural =
        NeuralHamiltonian::new(&ModelConfig::hexarotor(0.027, vec![32, 32], 1e4, vec![32, 32]), 1).unwrap();
    assert_eq!(count(&neural), 0, "neural model");
}

#[test]
fn the_counter_sees_allocations() {
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 100]);
    assert!(allocations() > before && v.len() == 100);
    // An allocating model is seen through the controller: `B(q)` in a fresh matrix per call.
    struct Allocating(RigidBody);
    impl HamiltonianModel for Allocating {
        fn input_dim(&self) -> usize {
            6
        }
        fn evaluate(&self, q: &hamnav_lie::Vector12, out: &mut hamnav_hamiltonian::ModelTerms) {
            self.0.evaluate(q, out);
            out.b = std::hint::black_box(out.b.clone());
        }
        fn kinetic_gradient(
            &self,
            q: &hamnav_lie::Vector12,
            p: &hamnav_lie::nalgebra::Vector6<f64>,
        ) -> hamnav_lie::Vector12 {
            self.0.kinetic_gradient(q, p)
        }
        fn m_inv_rate(
            &self,
            q: &hamnav_lie::Vector12,
            q_dot: &hamnav_lie::Vector12,
        ) -> hamnav_lie::nalgebra::Matrix6<f64> {
            self.0.m_inv_rate(q, q_dot)
        }
    }
    assert!(count(&Allocating(RigidBody::paper_hexarotor())) >= 300);
}
