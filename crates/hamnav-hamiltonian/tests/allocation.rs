//! The learned model serves one state and a batch without allocating (the `HamiltonianModel`
//! contract; the controller and the navigation loop call it at 120 Hz and more): a global
//! allocator counts the allocations of the calling thread (the test harness's own threads
//! allocate at any time), with a positive control.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use hamnav_hamiltonian::{
    HamiltonianModel, InputMatrixConfig, MassBlockConfig, ModelConfig, NeuralHamiltonian, PotentialConfig,
    RigidBody,
};
use hamnav_lie::{Vector12, coords_from_pose, so3_exp};
use nalgebra::{Vector3, Vector6};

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

/// Every learned part: both mass blocks, the potential and a 6 x 4 `B`.
fn general_model() -> NeuralHamiltonian {
    let config = ModelConfig {
        inputs: 4,
        linear_mass: MassBlockConfig::Learned {
            hidden: vec![16, 16],
            scale: 40.0,
            epsilon: 0.01,
            init_output_gain: 0.3,
        },
        angular_mass: MassBlockConfig::Learned {
            hidden: vec![16, 16, 16],
            scale: 1e4,
            epsilon: 0.01,
            init_output_gain: 0.3,
        },
        potential: PotentialConfig::Learned { hidden: vec![16], scale: 0.3, init_output_gain: 0.3 },
        input_matrix: InputMatrixConfig::Learned {
            hidden: vec![16, 16],
            scale: 1.0,
            init_output_gain: 0.3,
            normalized: true,
            control_rms: Some(vec![0.3, 1e-4, 1e-4, 1e-4]),
        },
    };
    NeuralHamiltonian::new(&config, 5).unwrap()
}

fn states(n: usize) -> (Vec<Vector12>, Vec<Vector6<f64>>) {
    let q: Vec<Vector12> = (0..n)
        .map(|i| {
            let a = i as f64;
            let rot = so3_exp(&Vector3::new((0.7 * a).sin(), (1.3 * a).cos(), 0.5 * (0.3 * a).sin()));
            coords_from_pose(&Vector3::new(a, -a, 0.5 * a), &rot)
        })
        .collect();
    let p = (0..n).map(|i| Vector6::from_fn(|k, _| 0.01 * ((i * 6 + k) as f64).sin())).collect();
    (q, p)
}

/// Allocations of every entry point over `q`, after one warm-up call of each (the per-thread
/// scratch of the learned model is made by the first call on a thread).
fn count<M: HamiltonianModel>(model: &M, q: &[Vector12], p: &[Vector6<f64>]) -> usize {
    let mut terms = model.new_terms();
    let mut batch: Vec<_> = q.iter().map(|_| model.new_terms()).collect();
    let mut grads = vec![Vector12::zeros(); q.len()];
    let q_dot = Vector12::from_fn(|k, _| 0.1 * (k as f64).cos());
    let mut sum = 0.0;
    let mut round = |sum: &mut f64| {
        for (qi, pi) in q.iter().zip(p) {
            model.evaluate(qi, &mut terms);
            *sum += terms.b[(0, 0)] + terms.m_inv[(5, 5)] + terms.potential + terms.grad_potential[4];
            *sum += model.kinetic_gradient(qi, pi)[5];
            *sum += model.m_inv_rate(qi, &q_dot)[(4, 4)];
        }
        model.evaluate_batch(q, &mut batch);
        model.kinetic_gradient_batch(q, p, &mut grads);
        *sum += batch[q.len() - 1].b[(1, 1)] + grads[q.len() - 1][3];
    };
    round(&mut sum);
    let before = allocations();
    round(&mut sum);
    let after = allocations();
    assert!(sum.is_finite());
    after - before
}

#[test]
fn evaluating_the_learned_model_does_not_allocate() {
    let (q, p) = states(64);
    let hexarotor =
        NeuralHamiltonian::new(&ModelConfig::hexarotor(0.027, vec![32, 32], 1e4, vec![32, 32]), 1).unwrap();
    assert_eq!(count(&hexarotor, &q, &p), 0, "hexarotor model");
    assert_eq!(count(&general_model(), &q, &p), 0, "model with every part learned");
    assert_eq!(count(&RigidBody::paper_hexarotor(), &q, &p), 0, "rigid body");
    // Through references and boxes, as the controller and the simulator hold models.
    let boxed: Box<dyn HamiltonianModel> = Box::new(general_model());
    assert_eq!(count(&&boxed, &q, &p), 0, "boxed model");
}

#[test]
fn the_counter_sees_allocations() {
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 100]);
    assert!(allocations() > before && v.len() == 100);
    // `input_matrix` returns a fresh matrix by design (the allocation-free path is `evaluate`).
    let model = general_model();
    let (q, _) = states(1);
    let before = allocations();
    let b = model.input_matrix(&q[0]);
    assert!(allocations() > before && b.ncols() == 4);
}
