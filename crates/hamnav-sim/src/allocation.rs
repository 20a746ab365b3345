//! Rotor thrust allocation under thrust bounds. The paper's hexarotor takes the body wrench
//! `u = [f, tau]` directly (`B = I` in eq. Ham_sys_pf_nlin); a real one makes it from six
//! bounded rotor thrusts `t`, `u = A t` with `A` the allocation matrix of
//! [`Multirotor::allocation_matrix`]. The wrench the controller asks for (eq. stab_ctrl_law) is
//! split into thrusts by the least-squares QP
//!
//! ```text
//! min_t |W (A t - u)|^2   subject to   t_min <= t_i <= t_max,
//! ```
//!
//! solved by clarabel, with `W = diag(w_1, .., w_6) diag(1, 1, 1, 1/L, 1/L, 1/L)` (`L` the arm
//! length) so a torque error counts as the force at the arm's end that would make it: both in
//! newtons. The priorities `w` default to [`DEFAULT_WRENCH_WEIGHTS`]: the body-z force (along the
//! rotors' mean thrust axis) and the torques count 10 times the lateral force, so when the
//! rotors cannot make the wrench the robot keeps its altitude and attitude and gives up lateral
//! force first (fixed-tilt rotors make lateral force only by thrust differences: about 0.05 N
//! at hover for `configs/hexarotor.urdf` with 0.15 N rotors).
//! When the unconstrained least-squares solution `A^+ u` is within the bounds it is the QP's
//! solution and is returned without calling the solver. The [`Allocation`] reports the thrusts,
//! the wrench `A t` they make, the wrench deficit `A t - u` and the rotors at a bound.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
use nalgebra::{DMatrix, DVector, Vector6};
use serde::{Deserialize, Serialize};

use crate::Multirotor;

/// The default priorities of the wrench's entries `[f_x, f_y, f_z, tau_x / L, tau_y / L,
/// tau_z / L]` in the allocation's least squares (body frame).
pub const DEFAULT_WRENCH_WEIGHTS: [f64; 6] = [1.0, 1.0, 10.0, 10.0, 10.0, 10.0];

/// Per-rotor thrust bounds, N (every rotor the same).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RotorLimits {
    /// Least thrust of a rotor, N (0: propellers that do not reverse).
    pub thrust_min_n: f64,
    /// Largest thrust of a rotor, N.
    pub thrust_max_n: f64,
}

impl Default for RotorLimits {
    /// A Crazyflie-class motor and propeller: 0 to 0.15 N per rotor (a Crazyflie 2.1's four
    /// motors lift about 60 g together). Six such rotors give the 27 g hexarotor a thrust to
    /// weight ratio of about 3 along its mean thrust axis.
    fn default() -> Self {
        Self { thrust_min_n: 0.0, thrust_max_n: 0.15 }
    }
}

impl RotorLimits {
    /// Checks the bounds; the error names the field and the value.
    pub fn validate(&self) -> Result<(), AllocationError> {
        let (lo, hi) = (self.thrust_min_n, self.thrust_max_n);
        if !lo.is_finite() {
            return Err(AllocationError::InvalidLimit {
                field: "thrust_min_n",
                value: lo,
                reason: "must be finite",
            });
        }
        if !(hi.is_finite() && hi > lo && hi > 0.0) {
            return Err(AllocationError::InvalidLimit {
                field: "thrust_max_n",
                value: hi,
                reason: "must be finite, positive and larger than thrust_min_n",
            });
        }
        Ok(())
    }
}

/// An allocation that cannot be set up or solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum AllocationError {
    /// A thrust bound is out of its domain.
    #[error("rotor limits: `{field}` = {value}: {reason}")]
    InvalidLimit {
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
        /// What it must satisfy.
        reason: &'static str,
    },
    /// A wrench weight is not positive and finite.
    #[error("rotor allocation: wrench weight {index} = {value}: must be positive and finite")]
    InvalidWeight {
        /// Which entry.
        index: usize,
        /// The value.
        value: f64,
    },
    /// The wrench asked for is not finite.
    #[error("the wrench to allocate is not finite: {0:?}")]
    NonFiniteWrench([f64; 6]),
    /// The QP solver failed (it should not: the bounds are feasible and the cost convex).
    #[error("the rotor allocation QP did not solve: {0}")]
    Solver(String),
}

/// Thrusts for a wrench, and how far the wrench they make is from the one asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct Allocation {
    /// One thrust per rotor (in [`Multirotor::rotors`] order), N.
    pub thrusts_n: Vec<f64>,
    /// The body wrench `A t` the thrusts make, `[N, N m]`.
    pub wrench: Vector6<f64>,
    /// `|f(A t) - f|`, N.
    pub force_deficit_n: f64,
    /// `|tau(A t) - tau|`, N m.
    pub torque_deficit_n_m: f64,
    /// Rotors at a bound (within 1e-9 of the range).
    pub saturated_rotors: usize,
    /// Whether the QP was solved (false: the unconstrained solution was within the bounds).
    pub solved_qp: bool,
}

impl Allocation {
    /// Whether any rotor is at a bound.
    pub fn is_saturated(&self) -> bool {
        self.saturated_rotors > 0
    }
}

/// Splits body wrenches into bounded rotor thrusts (see the module docs).
#[derive(Clone, Debug)]
pub struct RotorAllocator {
    a: DMatrix<f64>,
    a_pinv: DMatrix<f64>,
    weights: [f64; 6],
    limits: RotorLimits,
}

impl RotorAllocator {
    /// An allocator for `robot`'s rotors with `limits` and [`DEFAULT_WRENCH_WEIGHTS`].
    pub fn new(robot: &Multirotor, limits: RotorLimits) -> Result<Self, AllocationError> {
        Self::with_weights(robot, limits, DEFAULT_WRENCH_WEIGHTS)
    }

    /// An allocator with the priorities `weights` of `[f_x, f_y, f_z, tau_x / L, tau_y / L,
    /// tau_z / L]`.
    pub fn with_weights(
        robot: &Multirotor,
        limits: RotorLimits,
        weights: [f64; 6],
    ) -> Result<Self, AllocationError> {
        if let Some((index, &value)) = weights.iter().enumerate().find(|(_, w)| !(w.is_finite() && **w > 0.0))
        {
            return Err(AllocationError::InvalidWeight { index, value });
        }
        limits.validate()?;
        let a = robot.allocation_matrix();
        let a_pinv = a
            .clone()
            .pseudo_inverse(1e-12)
            .map_err(|e| AllocationError::Solver(format!("pseudo-inverse of the allocation matrix: {e}")))?;
        let l = robot.arm_length_m();
        let mut w = weights;
        for x in &mut w[3..] {
            *x /= l;
        }
        Ok(Self { a, a_pinv, weights: w, limits })
    }

    /// The weights of the least squares, torque entries divided by the arm length.
    pub fn weights(&self) -> [f64; 6] {
        self.weights
    }

    /// The thrust bounds.
    pub fn limits(&self) -> RotorLimits {
        self.limits
    }

    /// The number of rotors.
    pub fn rotors(&self) -> usize {
        self.a.ncols()
    }

    /// The wrench `A t` of thrusts `t`.
    pub fn wrench_of(&self, thrusts_n: &[f64]) -> Vector6<f64> {
        let w = &self.a * DVector::from_column_slice(thrusts_n);
        Vector6::from_iterator(w.iter().copied())
    }

    /// The unconstrained least-squares thrusts `A^+ u` (they may break the bounds).
    pub fn unconstrained(&self, wrench: &Vector6<f64>) -> Vec<f64> {
        (&self.a_pinv * DVector::from_column_slice(wrench.as_slice())).iter().copied().collect()
    }

    /// Allocates `wrench`: `A^+ u` when it is within the bounds, the QP's solution otherwise.
    pub fn allocate(&self, wrench: &Vector6<f64>) -> Result<Allocation, AllocationError> {
        check_finite(wrench)?;
        let t = self.unconstrained(wrench);
        let (lo, hi) = (self.limits.thrust_min_n, self.limits.thrust_max_n);
        if t.iter().all(|&x| (lo..=hi).contains(&x)) {
            return Ok(self.report(wrench, t, false));
        }
        self.allocate_qp(wrench)
    }

    /// Allocates `wrench` by the QP, whatever `A^+ u` is.
    pub fn allocate_qp(&self, wrench: &Vector6<f64>) -> Result<Allocation, AllocationError> {
        check_finite(wrench)?;
        let n = self.a.ncols();
        // The weighted matrix and wrench.
        let mut aw = self.a.clone();
        for (i, w) in self.weights.iter().enumerate() {
            aw.row_mut(i).scale_mut(*w);
        }
        let uw = DVector::from_iterator(6, wrench.iter().zip(self.weights).map(|(u, w)| u * w));
        // |Aw t - uw|^2 = t^T (Aw^T Aw) t - 2 (Aw^T uw)^T t + const: P = 2 Aw^T Aw, q = -2 Aw^T uw.
        let h = aw.transpose() * &aw * 2.0;
        let q: Vec<f64> = (aw.transpose() * &uw * -2.0).iter().copied().collect();
        // P's upper triangle in compressed-column form.
        let mut colptr = vec![0usize];
        let (mut rowval, mut nzval) = (Vec::new(), Vec::new());
        for j in 0..n {
            for i in 0..=j {
                rowval.push(i);
                nzval.push(h[(i, j)]);
            }
            colptr.push(rowval.len());
        }
        let p = CscMatrix::new(n, n, colptr, rowval, nzval);
        // t <= t_max and -t <= -t_min: [I; -I] t + s = [t_max; -t_min], s >= 0.
        let colptr: Vec<usize> = (0..=n).map(|j| 2 * j).collect();
        let rowval: Vec<usize> = (0..n).flat_map(|j| [j, n + j]).collect();
        let nzval: Vec<f64> = (0..n).flat_map(|_| [1.0, -1.0]).collect();
        let g = CscMatrix::new(2 * n, n, colptr, rowval, nzval);
        let b: Vec<f64> = (0..2 * n)
            .map(|i| if i < n { self.limits.thrust_max_n } else { -self.limits.thrust_min_n })
            .collect();
        let cones = [NonnegativeConeT(2 * n)];
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(100)
            .tol_gap_abs(1e-12)
            .tol_gap_rel(1e-10)
            .tol_feas(1e-10)
            .build()
            .map_err(|e| AllocationError::Solver(format!("settings: {e}")))?;
        let mut solver = DefaultSolver::new(&p, &q, &g, &b, &cones, settings)
            .map_err(|e| AllocationError::Solver(format!("{e:?}")))?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let (lo, hi) = (self.limits.thrust_min_n, self.limits.thrust_max_n);
                // The interior-point solution is within the bounds to the solver's tolerance;
                // clamp the last ulps so the plant never gets more than a rotor can give.
                let t = solver.solution.x[..n].iter().map(|x| x.clamp(lo, hi)).collect();
                Ok(self.report(wrench, t, true))
            }
            s => Err(AllocationError::Solver(format!("{s:?}"))),
        }
    }

    fn report(&self, wrench: &Vector6<f64>, thrusts_n: Vec<f64>, solved_qp: bool) -> Allocation {
        let made = self.wrench_of(&thrusts_n);
        let d = made - wrench;
        let (lo, hi) = (self.limits.thrust_min_n, self.limits.thrust_max_n);
        let tol = 1e-9 * (hi - lo);
        Allocation {
            saturated_rotors: thrusts_n.iter().filter(|&&x| x <= lo + tol || x >= hi - tol).count(),
            thrusts_n,
            wrench: made,
            force_deficit_n: d.fixed_rows::<3>(0).norm(),
            torque_deficit_n_m: d.fixed_rows::<3>(3).norm(),
            solved_qp,
        }
    }
}

fn check_finite(w: &Vector6<f64>) -> Result<(), AllocationError> {
    if w.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        let mut a = [0.0; 6];
        a.copy_from_slice(w.as_slice());
        Err(AllocationError::NonFiniteWrench(a))
    }
}
