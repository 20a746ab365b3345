//! The reference pose `x* = (q*, 0)`, the desired Hamiltonian `H_d(x, x*)` of
//! eq. (desired_hamiltonian), the coordinate error `e(q, q*)` of eq. (coordinate_error), and the
//! dynamic safety margin `Delta E = dbar^2(p*, O) - 2 H_d / k_p` of eq. (pbf).
//!
//! With a 3 x 3 attitude gain `K_R` (symmetric positive definite) the attitude term is
//! `tr(K_R (I - R*^T R)) / 2` and its error is `e_R = (K_R R*^T R - R^T R* K_R)^vee / 2`, which
//! are the paper's `k_R tr(I - R*^T R) / 2` and `k_R (R*^T R - R^T R*)^vee / 2` for
//! `K_R = k_R I`. The pair is consistent: along `R' = R hat(w)`,
//! `d/dt tr(K_R (I - R*^T R)) / 2 = -tr(K_R R*^T R hat(w)) / 2 = e_R^T w`, which is the step the
//! proof of Lemma 1 needs (crate docs).
//!
//! `Delta E >= 0` is `H_d <= k_p dbar^2 / 2`, i.e. the energy radius `sqrt(2 H_d / k_p)` is at
//! most `dbar` (Appendix B writes the set as `H_d <= 2 dbar^2 / k_p`, a slip: eq. (pbf) and the
//! chain of inequalities in the same proof give `k_p dbar^2 / 2`).

use hamnav_lie::{Vector12, is_rotation, pose_from_coords, vee};
use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

use crate::error::ControlError;
use crate::gains::Gains;

/// How far from orthonormal (entrywise `|R^T R - I|`) a reference rotation may be.
pub const REFERENCE_ROTATION_TOLERANCE: f64 = 1e-9;

/// A reference pose `q* = (p*, R*)` with zero reference momentum, the equilibrium
/// `x* = (q*, 0)` of section 4.1. `rotation` is `world_from_desired_body`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reference {
    position_m: Vector3<f64>,
    rotation: Matrix3<f64>,
}

impl Reference {
    /// A reference pose. Errors when the position is not finite or the rotation is not in SO(3)
    /// (within [`REFERENCE_ROTATION_TOLERANCE`]).
    pub fn new(position_m: Vector3<f64>, rotation: Matrix3<f64>) -> Result<Self, ControlError> {
        if !position_m.iter().all(|x| x.is_finite()) {
            return Err(ControlError::InvalidParameter {
                field: "reference.position_m".into(),
                value: format!("{:?}", position_m.as_slice()),
                reason: "must be finite".into(),
            });
        }
        if !is_rotation(&rotation, REFERENCE_ROTATION_TOLERANCE) {
            return Err(ControlError::InvalidParameter {
                field: "reference.rotation".into(),
                value: format!("{:?}", rotation.transpose().as_slice()),
                reason: format!(
                    "must be a rotation matrix (|R^T R - I| <= {REFERENCE_ROTATION_TOLERANCE:e}, det R > 0)"
                ),
            });
        }
        Ok(Self { position_m, rotation })
    }

    /// The reference from coordinates `q* = [p*, r1*, r2*, r3*]`.
    pub fn from_coords(q_star: &Vector12) -> Result<Self, ControlError> {
        let (p, r) = pose_from_coords(q_star);
        Self::new(p, r)
    }

    /// The reference position `p*` in metres.
    pub fn position_m(&self) -> &Vector3<f64> {
        &self.position_m
    }

    /// The reference rotation `R*` (`world_from_desired_body`).
    pub fn rotation(&self) -> &Matrix3<f64> {
        &self.rotation
    }

    /// The coordinates `q* = [p*, r1*, r2*, r3*]`.
    pub fn coords(&self) -> Vector12 {
        hamnav_lie::coords_from_pose(&self.position_m, &self.rotation)
    }
}

/// The three terms of the desired Hamiltonian of eq. (desired_hamiltonian), in joules.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DesiredEnergy {
    /// `k_p |p - p*|^2 / 2`.
    pub position_j: f64,
    /// `tr(K_R (I - R*^T R)) / 2` (non-negative for `R` in SO(3)).
    pub rotation_j: f64,
    /// `p^T M^-1(q) p / 2` with the model's `M^-1`.
    pub kinetic_j: f64,
}

impl DesiredEnergy {
    /// `H_d`, the sum of the three terms.
    pub fn total_j(&self) -> f64 {
        self.position_j + self.rotation_j + self.kinetic_j
    }
}

/// The desired Hamiltonian of eq. (desired_hamiltonian) at `x = (q, p)` for the reference
/// `x* = (q*, 0)`, with the model's `M^-1(q)` (`m_inv`).
pub fn desired_energy(
    gains: &Gains,
    q: &Vector12,
    p: &Vector6<f64>,
    m_inv: &Matrix6<f64>,
    reference: &Reference,
) -> DesiredEnergy {
    let (pos, r) = pose_from_coords(q);
    let dp = pos - reference.position_m;
    let r_e = reference.rotation.transpose() * r;
    let k_r = gains.k_r();
    DesiredEnergy {
        position_j: 0.5 * gains.k_p() * dp.norm_squared(),
        rotation_j: 0.5 * (k_r.trace() - (k_r * r_e).trace()),
        kinetic_j: 0.5 * p.dot(&(m_inv * p)),
    }
}

/// The coordinate error `e(q, q*) = [k_p R^T (p - p*); (K_R R*^T R - R^T R* K_R)^vee / 2]` of
/// eq. (coordinate_error) (body frame; the paper's for `K_R = k_R I`).
pub fn coordinate_error(gains: &Gains, q: &Vector12, reference: &Reference) -> Vector6<f64> {
    let (pos, r) = pose_from_coords(q);
    let e_p = r.transpose() * (pos - reference.position_m) * gains.k_p();
    // hamnav_lie::vee takes the vee of the skew part, (A - A^T)^vee / 2, and
    // (K_R R_e)^T = R_e^T K_R since K_R is symmetric.
    let e_r = vee(&(gains.k_r() * reference.rotation.transpose() * r));
    Vector6::new(e_p.x, e_p.y, e_p.z, e_r.x, e_r.y, e_r.z)
}

/// The geodesic attitude error `|log(R*^T R)|` in radians, in `[0, pi]`.
pub fn attitude_error_rad(rotation: &Matrix3<f64>, reference: &Reference) -> f64 {
    let r_e = reference.rotation.transpose() * rotation;
    let s = vee(&r_e).norm();
    let c = 0.5 * (r_e.trace() - 1.0);
    s.atan2(c)
}

/// The dynamic safety margin of eq. (pbf), `Delta E = dbar^2 - 2 H_d / k_p`, in m^2, for the
/// truncated obstacle distance `dbar = dbar(p*, O)` of the reference position (m) and the
/// desired Hamiltonian `H_d` (J). `dbar` must be non-negative ([`crate::Controller`] checks it).
#[inline]
pub fn safety_margin_m2(obstacle_distance_m: f64, desired_hamiltonian_j: f64, k_p: f64) -> f64 {
    obstacle_distance_m * obstacle_distance_m - 2.0 * desired_hamiltonian_j / k_p
}

/// The radius `sqrt(2 H_d / k_p)` (m) that bounds the position error `|p(t) - p*|` for all
/// future times of the closed loop (proof of Proposition 1): `H_d` does not increase and is at
/// least `k_p |p - p*|^2 / 2`. `Delta E >= 0` is `energy_radius_m <= dbar`.
#[inline]
pub fn energy_radius_m(desired_hamiltonian_j: f64, k_p: f64) -> f64 {
    (2.0 * desired_hamiltonian_j.max(0.0) / k_p).sqrt()
}
