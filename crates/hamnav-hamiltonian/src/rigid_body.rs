//! The true model of section 3.2: a rigid body with `M = diag(m I, J)`, potential
//! `U = m g e3^T p` and a constant input matrix `B`: `B = I` for the paper's fully-actuated
//! hexarotor (the input is the 6-D body wrench `[force, torque]`), or any constant `6 x m`
//! matrix ([`RigidBody::with_input_matrix`]), e.g. the `6 x 4` map from a quadrotor's rotor
//! thrusts to the body wrench (eq. Ham_sys_pf_nlin with an under-actuated `B`).

use hamnav_lie::Vector12;
use nalgebra::{Dyn, Matrix3, Matrix6, OMatrix, U6, Vector6};

use crate::error::ModelError;
use crate::model::{HamiltonianModel, ModelTerms};

/// Standard gravity in m/s^2.
pub const STANDARD_GRAVITY_M_S2: f64 = 9.80665;

/// A rigid body under gravity driven by a body-frame wrench: the ground-truth model.
#[derive(Clone, Debug, PartialEq)]
pub struct RigidBody {
    mass_kg: f64,
    inertia_kg_m2: Matrix3<f64>,
    gravity_m_s2: f64,
    m_inv: Matrix6<f64>,
    input_matrix: OMatrix<f64, U6, Dyn>,
}

/// The most inputs a rigid body's input matrix may have (a sanity bound on user input).
pub const MAX_RIGID_BODY_INPUTS: usize = 64;

impl RigidBody {
    /// A rigid body of mass `mass_kg`, body-frame inertia `inertia_kg_m2` about its centre of
    /// mass, under gravity `gravity_m_s2` along `-e3` of the world frame.
    ///
    /// Errors when the mass is not positive and finite, the inertia is not symmetric positive
    /// definite, or gravity is not finite.
    pub fn new(mass_kg: f64, inertia_kg_m2: Matrix3<f64>, gravity_m_s2: f64) -> Result<Self, ModelError> {
        if !(mass_kg.is_finite() && mass_kg > 0.0) {
            return Err(ModelError::InvalidParameter {
                field: "mass_kg",
                value: format!("{mass_kg}"),
                reason: "must be positive and finite",
            });
        }
        if !gravity_m_s2.is_finite() {
            return Err(ModelError::InvalidParameter {
                field: "gravity_m_s2",
                value: format!("{gravity_m_s2}"),
                reason: "must be finite",
            });
        }
        let sym_err = (inertia_kg_m2 - inertia_kg_m2.transpose()).amax();
        let chol = inertia_kg_m2.cholesky();
        if !inertia_kg_m2.iter().all(|x| x.is_finite())
            || sym_err > 1e-12 * inertia_kg_m2.amax()
            || chol.is_none()
        {
            return Err(ModelError::InvalidParameter {
                field: "inertia_kg_m2",
                value: format!("{:?}", inertia_kg_m2.as_slice()),
                reason: "must be symmetric positive definite",
            });
        }
        let j_inv = chol.map(|c| c.inverse()).unwrap_or_else(Matrix3::zeros);
        let mut m_inv = Matrix6::zeros();
        m_inv.fixed_view_mut::<3, 3>(0, 0).fill_diagonal(1.0 / mass_kg);
        m_inv.fixed_view_mut::<3, 3>(3, 3).copy_from(&j_inv);
        let input_matrix = OMatrix::<f64, U6, Dyn>::identity_generic(U6, Dyn(6));
        Ok(Self { mass_kg, inertia_kg_m2, gravity_m_s2, m_inv, input_matrix })
    }

    /// The same body driven through the constant input matrix `b` (`6 x m`, `1 <= m <=`
    /// [`MAX_RIGID_BODY_INPUTS`]): the body wrench is `B u`. Errors when an entry is not
    /// finite or the size is out of range.
    pub fn with_input_matrix(mut self, b: OMatrix<f64, U6, Dyn>) -> Result<Self, ModelError> {
        if b.ncols() == 0 || b.ncols() > MAX_RIGID_BODY_INPUTS {
            return Err(ModelError::InvalidParameter {
                field: "input_matrix",
                value: format!("6 x {}", b.ncols()),
                reason: "must have between 1 and 64 columns",
            });
        }
        if !b.iter().all(|x| x.is_finite()) {
            return Err(ModelError::InvalidParameter {
                field: "input_matrix",
                value: format!("{:?}", b.as_slice()),
                reason: "must be finite",
            });
        }
        self.input_matrix = b;
        Ok(self)
    }

    /// The constant input matrix `B` (`6 x` [`HamiltonianModel::input_dim`]).
    pub fn input_matrix(&self) -> &OMatrix<f64, U6, Dyn> {
        &self.input_matrix
    }

    /// The paper's hexarotor: `m = 0.027 kg`, `J = 1e-5 diag(2.4, 2.4, 3.2) kg m^2`.
    pub fn paper_hexarotor() -> Self {
        let j = Matrix3::from_diagonal(&nalgebra::Vector3::new(2.4e-5, 2.4e-5, 3.2e-5));
        match Self::new(0.027, j, STANDARD_GRAVITY_M_S2) {
            Ok(b) => b,
            Err(e) => unreachable!("the paper's constants are valid: {e}"),
        }
    }

    /// Mass in kg.
    pub fn mass_kg(&self) -> f64 {
        self.mass_kg
    }

    /// Body-frame inertia in kg m^2.
    pub fn inertia_kg_m2(&self) -> &Matrix3<f64> {
        &self.inertia_kg_m2
    }

    /// Gravity in m/s^2.
    pub fn gravity_m_s2(&self) -> f64 {
        self.gravity_m_s2
    }

    /// The generalized mass matrix `M = diag(m I, J)`.
    pub fn mass_matrix(&self) -> Matrix6<f64> {
        let mut m = Matrix6::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).fill_diagonal(self.mass_kg);
        m.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.inertia_kg_m2);
        m
    }

    /// The constant inverse mass matrix `diag(I / m, J^-1)`.
    pub fn m_inv(&self) -> &Matrix6<f64> {
        &self.m_inv
    }
}

impl HamiltonianModel for RigidBody {
    fn input_dim(&self) -> usize {
        self.input_matrix.ncols()
    }

    fn evaluate(&self, q: &Vector12, out: &mut ModelTerms) {
        out.m_inv = self.m_inv;
        out.b.fill(0.0);
        let m = out.b.ncols().min(self.input_matrix.ncols());
        out.b.columns_mut(0, m).copy_from(&self.input_matrix.columns(0, m));
        let mg = self.mass_kg * self.gravity_m_s2;
        out.potential = mg * q[2];
        out.grad_potential = Vector12::zeros();
        out.grad_potential[2] = mg;
    }

    fn kinetic_gradient(&self, _q: &Vector12, _p: &Vector6<f64>) -> Vector12 {
        Vector12::zeros()
    }

    fn m_inv_rate(&self, _q: &Vector12, _q_dot: &Vector12) -> Matrix6<f64> {
        Matrix6::zeros()
    }
}
