//! Test models: a rigid body whose `M^-1(q)`, `B(q)` and `U(q)` all depend on the
//! configuration (as a learned model's do), with exact derivatives, to check that the control
//! law matches for general [`HamiltonianModel`]s and not only for the constant-mass true model.
#![allow(dead_code)]

use hamnav_hamiltonian::{HamiltonianModel, ModelTerms};
use hamnav_lie::Vector12;
use hamnav_lie::nalgebra::{Dyn, Matrix6, OMatrix, U6, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `M^-1(q) = L(q) L(q)^T + delta I` with `L(q) = L0 + sum_k q_k A_k`,
/// `B(q) = I + sum_k sin(q_k) C_k`, `U(q) = m g z + sum_k (a_k q_k + s_k q_k^2 / 2)`.
pub struct WarpedBody {
    l0: Matrix6<f64>,
    a: Vec<Matrix6<f64>>,
    c: Vec<Matrix6<f64>>,
    lin: Vector12,
    quad: Vector12,
    delta: f64,
    mg: f64,
}

impl WarpedBody {
    /// A body around the paper's hexarotor (`m = 0.027`, `J = 1e-5 diag(2.4, 2.4, 3.2)`),
    /// with `M^-1` varying by about `warp` (relative) per unit of `q`.
    pub fn new(seed: u64, warp: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let diag: [f64; 6] =
            [1.0 / 0.027, 1.0 / 0.027, 1.0 / 0.027, 1.0 / 2.4e-5, 1.0 / 2.4e-5, 1.0 / 3.2e-5];
        let l0 = Matrix6::from_fn(|i, j| if i == j { diag[i].sqrt() } else { 0.0 });
        let mut sym = |scale: f64| Matrix6::from_fn(|_, _| (rng.random::<f64>() - 0.5) * scale);
        let a = (0..12).map(|_| l0 * sym(warp)).collect();
        let c = (0..12).map(|_| sym(0.05)).collect();
        let lin = Vector12::from_fn(|_, _| (rng.random::<f64>() - 0.5) * 0.01);
        let quad = Vector12::from_fn(|_, _| rng.random::<f64>() * 0.01);
        Self { l0, a, c, lin, quad, delta: 1.0, mg: 0.027 * 9.81 }
    }

    fn l(&self, q: &Vector12) -> Matrix6<f64> {
        let mut l = self.l0;
        for k in 0..12 {
            l += self.a[k] * q[k];
        }
        l
    }
}

impl HamiltonianModel for WarpedBody {
    fn input_dim(&self) -> usize {
        6
    }

    fn evaluate(&self, q: &Vector12, out: &mut ModelTerms) {
        let l = self.l(q);
        out.m_inv = l * l.transpose() + Matrix6::identity() * self.delta;
        out.b.fill_with_identity();
        for k in 0..12 {
            let s = q[k].sin();
            for i in 0..6 {
                for j in 0..out.b.ncols() {
                    out.b[(i, j)] += s * self.c[k][(i, j)];
                }
            }
        }
        out.potential = self.mg * q[2];
        out.grad_potential = Vector12::zeros();
        out.grad_potential[2] = self.mg;
        for k in 0..12 {
            out.potential += self.lin[k] * q[k] + 0.5 * self.quad[k] * q[k] * q[k];
            out.grad_potential[k] += self.lin[k] + self.quad[k] * q[k];
        }
    }

    fn kinetic_gradient(&self, q: &Vector12, p: &Vector6<f64>) -> Vector12 {
        // d/dq_k p^T (L L^T) p / 2 = (A_k^T p) . (L^T p).
        let lt_p = self.l(q).transpose() * p;
        Vector12::from_fn(|k, _| (self.a[k].transpose() * p).dot(&lt_p))
    }

    fn m_inv_rate(&self, q: &Vector12, q_dot: &Vector12) -> Matrix6<f64> {
        let l = self.l(q);
        let mut l_dot = Matrix6::zeros();
        for k in 0..12 {
            l_dot += self.a[k] * q_dot[k];
        }
        l_dot * l.transpose() + l * l_dot.transpose()
    }
}

/// A model with a constant input matrix `b` (6 x m) around the paper's hexarotor.
pub struct ConstantInput {
    pub b: OMatrix<f64, U6, Dyn>,
    pub m_inv: Matrix6<f64>,
}

impl ConstantInput {
    pub fn new(b: OMatrix<f64, U6, Dyn>) -> Self {
        let m_inv = Matrix6::from_diagonal(&Vector6::new(
            1.0 / 0.027,
            1.0 / 0.027,
            1.0 / 0.027,
            1.0 / 2.4e-5,
            1.0 / 2.4e-5,
            1.0 / 3.2e-5,
        ));
        Self { b, m_inv }
    }
}

impl HamiltonianModel for ConstantInput {
    fn input_dim(&self) -> usize {
        self.b.ncols()
    }
    fn evaluate(&self, q: &Vector12, out: &mut ModelTerms) {
        out.m_inv = self.m_inv;
        out.b.copy_from(&self.b);
        out.potential = 0.027 * 9.81 * q[2];
        out.grad_potential = Vector12::zeros();
        out.grad_potential[2] = 0.027 * 9.81;
    }
    fn kinetic_gradient(&self, _q: &Vector12, _p: &Vector6<f64>) -> Vector12 {
        Vector12::zeros()
    }
    fn m_inv_rate(&self, _q: &Vector12, _q_dot: &Vector12) -> Matrix6<f64> {
        Matrix6::zeros()
    }
}

/// The navigation loop's control period (`[rates] control_hz = 120` of
/// configs/navigate-*.toml), s.
pub const CONTROL_PERIOD_S: f64 = 1.0 / 120.0;

/// Physics steps per control period (`physics_hz = 480`).
pub const SUBSTEPS: usize = 4;

/// One control period as the navigation loop flies it (hamnav-navigation's `physics`: the
/// simulator's input set once, then `substeps` Lie-group RK4 steps of `period_s / substeps`):
/// the input `u` held while the plant moves. `each` sees the state after every physics step;
/// returns the last.
pub fn hold_period<P: hamnav_hamiltonian::HamiltonianModel>(
    plant: &mut hamnav_hamiltonian::Dynamics<P>,
    x: &hamnav_hamiltonian::MomentumState,
    u: &[f64],
    period_s: f64,
    substeps: usize,
    mut each: impl FnMut(&hamnav_hamiltonian::MomentumState),
) -> hamnav_hamiltonian::MomentumState {
    let dt = period_s / substeps as f64;
    let mut x = *x;
    for _ in 0..substeps {
        x = plant.step_momentum(&x, u, dt, hamnav_hamiltonian::Integrator::LieRk4);
        each(&x);
    }
    x
}
