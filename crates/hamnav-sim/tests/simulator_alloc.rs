//! Stepping the simulator and updating the PID controller do not allocate (they run in the
//! navigation loop at every physics step). Counted with a global allocator, in a test binary
//! of its own, on the test's thread only (the test harness may allocate on others).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use hamnav_hamiltonian::{Integrator, RigidBody, VelocityState};
use hamnav_lie::{Pose, so3_exp};
use hamnav_sim::{PidController, PidGains, Simulator, SimulatorConfig};
use nalgebra::Vector3;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn stepping_and_control_do_not_allocate() {
    // The counter sees this thread's allocations.
    COUNTING.with(|c| c.set(true));
    let probe = std::hint::black_box(vec![1u8; 16]);
    COUNTING.with(|c| c.set(false));
    drop(probe);
    assert!(ALLOCATIONS.swap(0, Ordering::SeqCst) >= 1, "the allocation counter does not count");

    let body = RigidBody::paper_hexarotor();
    let start = VelocityState::from_pose(
        &Vector3::new(0.1, 0.2, 0.3),
        &so3_exp(&Vector3::new(0.2, -0.1, 0.4)),
        &Vector3::new(0.1, 0.0, -0.1),
        &Vector3::new(1.0, -1.0, 0.5),
    );
    for integrator in [Integrator::LieRk4, Integrator::Rk4] {
        let mut sim =
            Simulator::new(body.clone(), &SimulatorConfig { physics_rate_hz: 480.0, integrator }, &start)
                .unwrap();
        let mut pid = PidController::new(PidGains::default(), &body).unwrap();
        pid.set_target(&Pose::new(so3_exp(&Vector3::new(0.0, 0.3, 0.0)), Vector3::new(1.0, 0.0, 0.0)))
            .unwrap();
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        COUNTING.with(|c| c.set(true));
        for _ in 0..200 {
            let u = pid.update(sim.state(), 1.0 / 24.0);
            sim.set_input(u.as_slice()).unwrap();
            sim.step_n(20);
        }
        COUNTING.with(|c| c.set(false));
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert_eq!(after - before, 0, "{integrator:?}: {} allocations in 4000 steps", after - before);
    }
}
