//! The `HamiltonianModel` trait: the three unknowns of the paper's section 3, `M^-1(q)`,
//! `B(q)` and `U(q)`, with the derivatives that Hamilton's equations (eq. Ham_sys_pf_nlin)
//! and the velocity form (eq. hamiltonian_zetadot) need. The true rigid body and the learned
//! neural model both implement it, and the controller works with either.

use hamnav_lie::Vector12;
use nalgebra::{Dyn, Matrix6, OMatrix, U6, Vector6};

/// The configuration-dependent terms of a Hamiltonian model at one `q`. Create one with
/// [`ModelTerms::new`] (or [`HamiltonianModel::new_terms`]) and reuse it: evaluating into it
/// does not allocate.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelTerms {
    /// The inverse generalized mass matrix `M^-1(q)` (6 x 6, symmetric positive definite).
    pub m_inv: Matrix6<f64>,
    /// The input matrix `B(q)` (6 x number of inputs).
    pub b: OMatrix<f64, U6, Dyn>,
    /// The potential energy `U(q)` in joules.
    pub potential: f64,
    /// The gradient `dU/dq` (12), treating the nine entries of `R` in `q` as independent.
    pub grad_potential: Vector12,
}

impl ModelTerms {
    /// Zeroed terms for a model with `input_dim` control inputs.
    pub fn new(input_dim: usize) -> Self {
        Self {
            m_inv: Matrix6::zeros(),
            b: OMatrix::<f64, U6, Dyn>::zeros(input_dim),
            potential: 0.0,
            grad_potential: Vector12::zeros(),
        }
    }

    /// The number of control inputs (columns of `B`).
    pub fn input_dim(&self) -> usize {
        self.b.ncols()
    }

    /// The kinetic energy `T = p^T M^-1 p / 2` for momentum `p`.
    pub fn kinetic_energy(&self, p: &Vector6<f64>) -> f64 {
        0.5 * p.dot(&(self.m_inv * p))
    }

    /// `B u` for an input `u` of length [`Self::input_dim`].
    pub fn input_wrench(&self, u: &[f64]) -> Vector6<f64> {
        let mut w = Vector6::zeros();
        for (j, uj) in u.iter().enumerate().take(self.b.ncols()) {
            w += self.b.column(j) * *uj;
        }
        w
    }
}

/// A Hamiltonian model of a rigid body on SE(3): `H(q, p) = p^T M^-1(q) p / 2 + U(q)` with
/// input matrix `B(q)` (eqs. hamiltonian_def and Ham_sys_pf_nlin).
///
/// `q = [p, r1, r2, r3]` is the generalized coordinate of [`hamnav_lie::coords_from_pose`] and
/// `p` is the generalized momentum `M zeta`. Every method writes into caller-owned storage or
/// returns fixed-size values, so no call allocates.
pub trait HamiltonianModel: Send + Sync {
    /// The number of control inputs (columns of `B`).
    fn input_dim(&self) -> usize;

    /// Evaluates `M^-1(q)`, `B(q)`, `U(q)` and `dU/dq` at one configuration into `out`
    /// (whose `b` has [`Self::input_dim`] columns).
    fn evaluate(&self, q: &Vector12, out: &mut ModelTerms);

    /// The gradient in `q` of the kinetic energy `T(q, p) = p^T M^-1(q) p / 2` at fixed `p`.
    fn kinetic_gradient(&self, q: &Vector12, p: &Vector6<f64>) -> Vector12;

    /// The rate `d/dt M^-1(q(t))` along a coordinate velocity `q_dot` (eq. hamiltonian_zetadot),
    /// that is `sum_k dM^-1/dq_k q_dot_k`.
    fn m_inv_rate(&self, q: &Vector12, q_dot: &Vector12) -> Matrix6<f64>;

    /// Fresh storage for [`Self::evaluate`].
    fn new_terms(&self) -> ModelTerms {
        ModelTerms::new(self.input_dim())
    }

    /// [`Self::evaluate`] for a batch of configurations, `out[i]` for `q[i]`. Implementations
    /// may override it with a batched computation; the default evaluates one by one.
    fn evaluate_batch(&self, q: &[Vector12], out: &mut [ModelTerms]) {
        for (qi, oi) in q.iter().zip(out.iter_mut()) {
            self.evaluate(qi, oi);
        }
    }

    /// [`Self::kinetic_gradient`] for a batch of states, `out[i]` for `(q[i], p[i])`.
    fn kinetic_gradient_batch(&self, q: &[Vector12], p: &[Vector6<f64>], out: &mut [Vector12]) {
        for ((qi, pi), oi) in q.iter().zip(p).zip(out.iter_mut()) {
            *oi = self.kinetic_gradient(qi, pi);
        }
    }
}

impl<M: HamiltonianModel + ?Sized> HamiltonianModel for &M {
    fn input_dim(&self) -> usize {
        (**self).input_dim()
    }
    fn evaluate(&self, q: &Vector12, out: &mut ModelTerms) {
        (**self).evaluate(q, out)
    }
    fn kinetic_gradient(&self, q: &Vector12, p: &Vector6<f64>) -> Vector12 {
        (**self).kinetic_gradient(q, p)
    }
    fn m_inv_rate(&self, q: &Vector12, q_dot: &Vector12) -> Matrix6<f64> {
        (**self).m_inv_rate(q, q_dot)
    }
    fn evaluate_batch(&self, q: &[Vector12], out: &mut [ModelTerms]) {
        (**self).evaluate_batch(q, out)
    }
    fn kinetic_gradient_batch(&self, q: &[Vector12], p: &[Vector6<f64>], out: &mut [Vector12]) {
        (**self).kinetic_gradient_batch(q, p, out)
    }
}

impl<M: HamiltonianModel + ?Sized> HamiltonianModel for Box<M> {
    fn input_dim(&self) -> usize {
        (**self).input_dim()
    }
    fn evaluate(&self, q: &Vector12, out: &mut ModelTerms) {
        (**self).evaluate(q, out)
    }
    fn kinetic_gradient(&self, q: &Vector12, p: &Vector6<f64>) -> Vector12 {
        (**self).kinetic_gradient(q, p)
    }
    fn m_inv_rate(&self, q: &Vector12, q_dot: &Vector12) -> Matrix6<f64> {
        (**self).m_inv_rate(q, q_dot)
    }
    fn evaluate_batch(&self, q: &[Vector12], out: &mut [ModelTerms]) {
        (**self).evaluate_batch(q, out)
    }
    fn kinetic_gradient_batch(&self, q: &[Vector12], p: &[Vector6<f64>], out: &mut [Vector12]) {
        (**self).kinetic_gradient_batch(q, p, out)
    }
}
