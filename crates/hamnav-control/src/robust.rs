//! A conservative dynamic safety margin for a bounded disturbance force (issue 10, beyond the
//! paper): the variant of eq. (pbf) that still certifies `|p(t) - p*| <= dbar` when a force
//! `f(t)` with `|f(t)| <= delta` (any direction, any time variation; the Euclidean norm, so the
//! same bound in the world and the body frame) acts on the robot's centre of mass, e.g. wind.
//!
//! The derivation, step by step, is in `docs/robustness.md` ("A margin that holds under a
//! bounded disturbance"). In short, for the rigid body `M = diag(m I, J)` with `B = I` and the
//! controller's model equal to the plant, with the reference `x*` held:
//!
//! 1. The attitude loop `J w' = -e_R - K_w w` does not see a force through the centre of mass,
//!    so `H_R = tr(K_R (I - R*^T R)) / 2 + w^T J w / 2` does not increase and
//!    `|w(t)| <= Omega = sqrt(2 H_R(t0) / lambda_min(J))` for all `t >= t0`.
//! 2. The translation, world frame, `e = p - p*`, `v = R v_body`:
//!    `e' = v`, `m v' = m (R w) x v - k_p e - k_v v + f` (the IDA-PBC law cancels `p^x zeta` in
//!    the body frame, which leaves the workless gyroscopic term `m (R w) x v` in the world one).
//! 3. `V_eps = k_p |e|^2 / 2 + m |v|^2 / 2 + eps m e.v` (`0 < eps < sqrt(k_p / m)`) has
//!    `V_eps' <= -eps k_p |e|^2 - (k_v - eps m) |v|^2 + eps (k_v + m Omega) |e| |v|
//!    + delta (|v| + eps |e|)`, negative outside a bounded set `D` of `(|e|, |v|)`. With
//!    `V_inf = sup_D (k_p |e|^2 + m |v|^2 + 2 eps m |e| |v|) / 2`, the set
//!    `{V_eps <= max(V_eps(t0), V_inf)}` is forward invariant.
//! 4. `V_eps >= (k_p - eps^2 m) |e|^2 / 2`, so for all `t >= t0`
//!    `|e(t)|^2 <= rho^2 = min_eps 2 max(V_eps(t0), V_inf(eps, Omega)) / (k_p - eps^2 m)`;
//!    the certified radius adds `2 H_R / k_p` (so that it is the nominal `2 H_d / k_p` as
//!    `delta -> 0`), and the robust margin is `Delta E_delta = dbar^2 - rho^2 - 2 H_R / k_p`.
//!
//! Every factor of `rho^2` does not increase along the closed loop with `x*` held (`V_eps` stays
//! below its bound, `H_R` and so `Omega` decrease), so `{Delta E_delta >= 0}` is forward
//! invariant, which is what the governor's argument (Theorem 1) needs. `V_inf` is computed once
//! per bound on a grid of `eps` and `Omega` (`Omega` rounded up to the grid, which only
//! enlarges `V_inf`) with a rigorous upper bound of the supremum over `D` (endpoint values plus
//! Lipschitz constants on every sub-interval of the direction angle). Not covered: a torque
//! disturbance, a model that differs from the plant, the zero-order hold, state noise.

use nalgebra::{Matrix3, Vector3};

use crate::error::ControlError;
use crate::gains::Gains;

/// Values of `kappa = eps / sqrt(k_p / m)` tried (geometric from 1e-3 to 0.95).
const KAPPA_STEPS: usize = 28;
/// The `Omega` grid: `OMEGA_FIRST_RAD_S * OMEGA_RATIO^k`. Its first point is not 0, so that
/// the rounding error of `H_R ~ 0` (at rest at the reference attitude) never moves a state to
/// the next grid point.
const OMEGA_STEPS: usize = 100;
const OMEGA_FIRST_RAD_S: f64 = 0.01;
const OMEGA_RATIO: f64 = 1.1;
/// Sub-intervals of the direction angle `phi` in `[0, pi / 2]` for the supremum over `D`.
const PHI_INTERVALS: usize = 256;
/// Sub-intervals of an interval whose coarse bound exceeds the sampled maximum.
const REFINE: usize = 64;
/// The parts `theta` of `V_eps`'s decrease tried against the held input's error
/// ([`RobustMargin::certify_raised`]).
const THETAS: [f64; 9] = [0.5, 0.2, 0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001];

/// How much the held input can add to `V_eps` over one control period (`docs/held-input.md`,
/// section 2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct HeldGrowth {
    /// The period `h` (s).
    pub(crate) period_s: f64,
    /// `V >= |v(t)|` over the period (m/s).
    pub(crate) speed_max_m_s: f64,
    /// `E >= |e(t)|` over the period (m).
    pub(crate) error_max_m: f64,
    /// `L_f h^2 / 2 >= int_0^h |Delta_f(t)| dt` (N s).
    pub(crate) first_order_n_s: f64,
    /// `L_f^2 h^3 / 3 >= int_0^h |Delta_f(t)|^2 dt` (N^2 s).
    pub(crate) second_order_n2_s: f64,
}

/// How the dynamic safety margin is evaluated (`[safety] margin` of a scenario).
#[derive(Clone, Debug, Default, PartialEq)]
pub enum MarginRule {
    /// The paper's `Delta E = dbar^2 - 2 H_d / k_p` (eq. pbf): no disturbance.
    #[default]
    Nominal,
    /// The conservative margin for a disturbance force bounded by
    /// [`RobustMargin::force_bound_n`].
    Robust(RobustMargin),
}

/// The conservative margin for `|f| <= delta` (module docs), precomputed for one bound, one
/// robot and one set of gains.
#[derive(Clone, Debug, PartialEq)]
pub struct RobustMargin {
    force_bound_n: f64,
    mass_kg: f64,
    inertia_kg_m2: Matrix3<f64>,
    inertia_min_kg_m2: f64,
    k_p: f64,
    /// `eps` (1/s) per `kappa` step.
    eps: Vec<f64>,
    /// `k_p - eps^2 m` per `kappa` step.
    denominator: Vec<f64>,
    /// The `Omega` grid, rad/s, increasing.
    omega_rad_s: Vec<f64>,
    /// `V_inf(eps_i, Omega_j)` at `i * OMEGA_STEPS + j`, J (infinite: no certificate).
    ultimate_j: Vec<f64>,
}

/// The certified bound at a state (see [`RobustMargin::certify`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobustCertificate {
    /// `rho^2 + 2 H_R / k_p`, m^2: `|p(t) - p*|^2` stays below it while `x*` is held.
    pub radius_m2: f64,
    /// The bound `Omega` on `|w|` (rad/s), before rounding up to the grid.
    pub angular_speed_bound_rad_s: f64,
    /// The `eps` (1/s) that gave the smallest radius (0 when nothing is certified).
    pub eps_per_s: f64,
}

impl RobustMargin {
    /// The margin for a disturbance force of norm at most `force_bound_n` (N) on a rigid body
    /// of mass `mass_kg` and inertia `inertia_kg_m2` (body frame, about the centre of mass)
    /// under `gains`. A zero bound gives the nominal margin. Errors, naming the field and the
    /// value, when the bound is negative or not finite, the mass is not positive, or the
    /// inertia is not symmetric positive definite.
    pub fn new(
        force_bound_n: f64,
        mass_kg: f64,
        inertia_kg_m2: &Matrix3<f64>,
        gains: &Gains,
    ) -> Result<Self, ControlError> {
        let bad = |field: &str, value: String, reason: &str| ControlError::InvalidParameter {
            field: field.into(),
            value,
            reason: reason.into(),
        };
        if !(force_bound_n.is_finite() && force_bound_n >= 0.0) {
            return Err(bad(
                "margin.robust.force_bound_n",
                format!("{force_bound_n}"),
                "must be finite and >= 0",
            ));
        }
        if !(mass_kg.is_finite() && mass_kg > 0.0) {
            return Err(bad("margin.robust.mass_kg", format!("{mass_kg}"), "must be positive and finite"));
        }
        let sym = (inertia_kg_m2 + inertia_kg_m2.transpose()) * 0.5;
        let inertia_min_kg_m2 = sym.symmetric_eigenvalues().min();
        if !(inertia_kg_m2.iter().all(|x| x.is_finite())
            && (inertia_kg_m2 - inertia_kg_m2.transpose()).amax() <= 1e-12 * inertia_kg_m2.amax()
            && inertia_min_kg_m2 > 0.0)
        {
            return Err(bad(
                "margin.robust.inertia_kg_m2",
                format!("{:?}", inertia_kg_m2.as_slice()),
                "must be symmetric positive definite",
            ));
        }
        let (k_p, k_v) = (gains.k_p(), gains.k_v());
        let omega_n = (k_p / mass_kg).sqrt();
        let ratio = (0.95f64 / 1e-3).powf(1.0 / (KAPPA_STEPS - 1) as f64);
        let eps: Vec<f64> = (0..KAPPA_STEPS).map(|i| 1e-3 * ratio.powi(i as i32) * omega_n).collect();
        let denominator = eps.iter().map(|e| k_p - e * e * mass_kg).collect();
        let omega_rad_s: Vec<f64> =
            (0..OMEGA_STEPS).map(|j| OMEGA_FIRST_RAD_S * OMEGA_RATIO.powi(j as i32)).collect();
        let mut ultimate_j = Vec::with_capacity(KAPPA_STEPS * OMEGA_STEPS);
        for &e in &eps {
            for &w in &omega_rad_s {
                ultimate_j.push(ultimate_energy_j(force_bound_n, mass_kg, k_p, k_v, e, w));
            }
        }
        Ok(Self {
            force_bound_n,
            mass_kg,
            inertia_kg_m2: sym,
            inertia_min_kg_m2,
            k_p,
            eps,
            denominator,
            omega_rad_s,
            ultimate_j,
        })
    }

    /// The bound `delta` on the disturbance force's norm, N.
    pub fn force_bound_n(&self) -> f64 {
        self.force_bound_n
    }

    /// The mass the margin was derived for, kg.
    pub fn mass_kg(&self) -> f64 {
        self.mass_kg
    }

    /// The inertia the margin was derived for, kg m^2.
    pub fn inertia_kg_m2(&self) -> &Matrix3<f64> {
        &self.inertia_kg_m2
    }

    /// The attitude energy `H_R = tr(K_R (I - R*^T R)) / 2 + w^T J w / 2` (J) for the attitude
    /// term of `H_d` (`rotation_energy_j`) and the body angular velocity `w` (rad/s).
    pub fn attitude_energy_j(&self, rotation_energy_j: f64, angular_velocity_rad_s: &Vector3<f64>) -> f64 {
        rotation_energy_j + 0.5 * angular_velocity_rad_s.dot(&(self.inertia_kg_m2 * angular_velocity_rad_s))
    }

    /// The certified bound for the world-frame position error `e = p - p*` (m), world-frame
    /// velocity `v` (m/s) and attitude energy `H_R` (J, [`Self::attitude_energy_j`]): while the
    /// reference is held and `|f| <= delta`, `|e(t)|^2 <= radius_m2` for all later `t`, and the
    /// radius at later states is no larger. Infinite when `Omega` is beyond the grid (100 rad/s).
    pub fn certify(
        &self,
        position_error_m: &Vector3<f64>,
        velocity_m_s: &Vector3<f64>,
        attitude_energy_j: f64,
    ) -> RobustCertificate {
        let h_r = attitude_energy_j.max(0.0);
        let omega = (2.0 * h_r / self.inertia_min_kg_m2).sqrt();
        let mut out =
            RobustCertificate { radius_m2: f64::INFINITY, angular_speed_bound_rad_s: omega, eps_per_s: 0.0 };
        let j = self.omega_rad_s.partition_point(|&w| w < omega);
        if j >= OMEGA_STEPS {
            return out;
        }
        let h_t =
            0.5 * (self.k_p * position_error_m.norm_squared() + self.mass_kg * velocity_m_s.norm_squared());
        let cross = self.mass_kg * position_error_m.dot(velocity_m_s);
        for (i, (&e, &den)) in self.eps.iter().zip(&self.denominator).enumerate() {
            let v = (h_t + e * cross).max(self.ultimate_j[i * OMEGA_STEPS + j]);
            let r2 = 2.0 * v / den;
            if r2 < out.radius_m2 {
                out.radius_m2 = r2;
                out.eps_per_s = e;
            }
        }
        out.radius_m2 += 2.0 * h_r / self.k_p;
        out
    }

    /// An upper bound of the certified `rho^2 + 2 H_R / k_p` (m^2) at every state of one held
    /// control period (`docs/held-input.md`, section 2): the radius of [`Self::certify`] with
    /// `H_R` raised to `attitude_energy_max_j` (whose `Omega+` picks the `V_inf` column) and,
    /// for each `eps`, `max(V_eps, V_inf)` raised to `max(V_inf, min(A, B, C))`, three upper
    /// bounds of `V_eps` over the period (`Q` the quadratic form of `V_eps'`, `l = (eps, 1)`,
    /// `G1 >= int_0^h |Delta_f| dt`, `G2 >= int_0^h |Delta_f|^2 dt`):
    ///
    /// - `A = max(V_eps, V_inf) + (V + eps E) G1` (the decrease outside `D`);
    /// - `B = max(V_eps, V_inf / (1 - theta)^2) + l^T Q^-1 l G2 / (4 theta)` for a few `theta`
    ///   in `(0, 1)` (Young's inequality against a part `theta` of the decrease);
    /// - `C = V_eps + l^T Q^-1 l (h delta^2 + 2 delta G1 + G2) / 4` (the largest growth the
    ///   force and the held input's error can give in `h`).
    ///
    /// `k_v` is the damping of the gains the margin was built for. Infinite when `Omega+` is
    /// beyond the grid.
    pub(crate) fn certify_raised(
        &self,
        position_error_m: &Vector3<f64>,
        velocity_m_s: &Vector3<f64>,
        attitude_energy_max_j: f64,
        growth: &HeldGrowth,
        k_v: f64,
    ) -> f64 {
        let h_r = attitude_energy_max_j.max(0.0);
        let omega = (2.0 * h_r / self.inertia_min_kg_m2).sqrt();
        let j = self.omega_rad_s.partition_point(|&w| w < omega);
        if j >= OMEGA_STEPS || !(growth.first_order_n_s.is_finite() && growth.second_order_n2_s.is_finite()) {
            return f64::INFINITY;
        }
        let omega = self.omega_rad_s[j];
        let (m, k_p) = (self.mass_kg, self.k_p);
        let h_t = 0.5 * (k_p * position_error_m.norm_squared() + m * velocity_m_s.norm_squared());
        let cross = m * position_error_m.dot(velocity_m_s);
        let mut radius_m2 = f64::INFINITY;
        for (i, (&e, &den)) in self.eps.iter().zip(&self.denominator).enumerate() {
            let v_eps = h_t + e * cross;
            let v_inf = self.ultimate_j[i * OMEGA_STEPS + j];
            let mut raised =
                v_eps.max(v_inf) + (growth.speed_max_m_s + e * growth.error_max_m) * growth.first_order_n_s;
            let (q11, q22, q12) = (e * k_p, k_v - e * m, -0.5 * e * (k_v + m * omega));
            let det = q11 * q22 - q12 * q12;
            if q11 > 0.0 && det > 0.0 && v_inf.is_finite() {
                let lql = (q22 * e * e - 2.0 * q12 * e + q11) / det;
                let delta = self.force_bound_n;
                let pushed = growth.period_s * delta * delta
                    + 2.0 * delta * growth.first_order_n_s
                    + growth.second_order_n2_s;
                raised = raised.min(v_eps + 0.25 * lql * pushed);
                let balanced = if v_eps > v_inf { 1.0 - (v_inf / v_eps).sqrt() } else { 0.0 };
                for theta in std::iter::once(balanced).chain(THETAS) {
                    if theta > 0.0 && theta < 1.0 {
                        let young = v_eps.max(v_inf / (1.0 - theta).powi(2))
                            + lql / (4.0 * theta) * growth.second_order_n2_s;
                        raised = raised.min(young);
                    }
                }
            }
            radius_m2 = radius_m2.min(2.0 * raised.max(v_inf) / den);
        }
        radius_m2 + 2.0 * h_r / self.k_p
    }

    /// The radius (m) the margin certifies at rest at the reference (`e = 0`, `v = 0`,
    /// `H_R = 0`): the least `dbar - r` at which the governor can move at all.
    pub fn rest_radius_m(&self) -> f64 {
        self.certify(&Vector3::zeros(), &Vector3::zeros(), 0.0).radius_m2.sqrt()
    }
}

/// `V_inf(eps, Omega)` of the module docs, J: a rigorous upper bound of
/// `sup_D (k_p a^2 + m b^2 + 2 eps m a b) / 2` over the set `D` of `(a, b) = (|e|, |v|)` where
/// the bound of `V_eps'` is not negative; infinite when `D` is not bounded (`eps` too large
/// for `Omega`).
///
/// In energy units `a' = sqrt(k_p) |e|`, `b' = sqrt(m) |v|`, `(a', b') = s (cos phi, sin phi)`:
/// `V_eps' <= -s^2 q(phi) + s (delta / sqrt(m)) (sin phi + kappa cos phi)` with
/// `q = eps c^2 + (gamma - eps) s^2 - beta s c`, `gamma = k_v / m`, `omega_n = sqrt(k_p / m)`,
/// `kappa = eps / omega_n`, `beta = eps (gamma + Omega) / omega_n`, and `V_eps <= s^2 (1 + kappa
/// sin 2 phi) / 2`. So `V_inf = (delta^2 / m) max_phi N(phi) / (2 q(phi)^2)` with
/// `N = (sin phi + kappa cos phi)^2 (1 + kappa sin 2 phi)`.
pub(crate) fn ultimate_energy_j(delta_n: f64, mass_kg: f64, k_p: f64, k_v: f64, eps: f64, omega: f64) -> f64 {
    let omega_n = (k_p / mass_kg).sqrt();
    let gamma = k_v / mass_kg;
    let kappa = eps / omega_n;
    if !(eps > 0.0 && kappa < 1.0) {
        return f64::INFINITY;
    }
    let beta = eps * (gamma + omega) / omega_n;
    let num = |phi: f64| {
        let (s, c) = phi.sin_cos();
        (s + kappa * c).powi(2) * (1.0 + kappa * (2.0 * phi).sin())
    };
    let q = |phi: f64| {
        let (s, c) = phi.sin_cos();
        eps * c * c + (gamma - eps) * s * s - beta * s * c
    };
    // |dN/dphi| <= 2 (1 + kappa^2) (1 + 2 kappa); |dq/dphi| = |(gamma - 2 eps) sin 2 phi
    // - beta cos 2 phi| <= sqrt((gamma - 2 eps)^2 + beta^2). On an interval of width h a
    // function with Lipschitz constant L is within L h / 2 of its larger endpoint value.
    let lip_n = 2.0 * (1.0 + kappa * kappa) * (1.0 + 2.0 * kappa);
    let lip_q = ((gamma - 2.0 * eps).powi(2) + beta * beta).sqrt();
    // The upper bound of N / (2 q^2) on [a, a + h] from its endpoint values (infinite when
    // the lower bound of q is not positive).
    let bound = |n0: f64, q0: f64, n1: f64, q1: f64, h: f64| {
        let q_lo = q0.min(q1) - 0.5 * lip_q * h;
        if q_lo <= 0.0 { f64::INFINITY } else { (n0.max(n1) + 0.5 * lip_n * h) / (2.0 * q_lo * q_lo) }
    };
    let h = std::f64::consts::FRAC_PI_2 / PHI_INTERVALS as f64;
    let ends: Vec<(f64, f64)> = (0..=PHI_INTERVALS).map(|k| (num(k as f64 * h), q(k as f64 * h))).collect();
    // The largest sampled value, a lower bound of the supremum.
    let sampled = ends
        .iter()
        .map(|&(n, q)| if q > 0.0 { n / (2.0 * q * q) } else { f64::INFINITY })
        .fold(0.0, f64::max);
    if !sampled.is_finite() {
        return f64::INFINITY;
    }
    // Intervals whose coarse bound exceeds the sampled maximum are refined, so the bound is
    // rigorous everywhere and tight where the supremum is.
    let mut worst = sampled;
    for k in 0..PHI_INTERVALS {
        let ((n0, q0), (n1, q1)) = (ends[k], ends[k + 1]);
        if bound(n0, q0, n1, q1, h) <= worst {
            continue;
        }
        let (a, hs) = (k as f64 * h, h / REFINE as f64);
        let (mut n_a, mut q_a) = (n0, q0);
        for j in 1..=REFINE {
            let (n_b, q_b) =
                if j == REFINE { (n1, q1) } else { (num(a + j as f64 * hs), q(a + j as f64 * hs)) };
            worst = worst.max(bound(n_a, q_a, n_b, q_b, hs));
            (n_a, q_a) = (n_b, q_b);
        }
        if !worst.is_finite() {
            return f64::INFINITY;
        }
    }
    delta_n * delta_n / mass_kg * worst
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> (f64, Matrix3<f64>, Gains) {
        (0.027, crate::paper_hexarotor_inertia_kg_m2(), Gains::paper_hexarotor())
    }

    /// The interval bound is an upper bound of the supremum, and close to it: compared with a
    /// dense sampling of the direction angle.
    #[test]
    fn ultimate_energy_bounds_the_sampled_supremum() {
        let (m, k_p, k_v): (f64, f64, f64) = (0.027, 0.25, 0.125);
        let omega_n = (k_p / m).sqrt();
        let gamma = k_v / m;
        for &(eps, omega) in &[(0.45, 0.0), (0.2, 5.0), (1.5, 0.0), (0.05, 30.0)] {
            let bound = ultimate_energy_j(1.0, m, k_p, k_v, eps, omega);
            let (kappa, beta) = (eps / omega_n, eps * (gamma + omega) / omega_n);
            let mut sampled: f64 = 0.0;
            for k in 0..=200_000 {
                let phi = std::f64::consts::FRAC_PI_2 * k as f64 / 200_000.0;
                let (s, c) = phi.sin_cos();
                let q = eps * c * c + (gamma - eps) * s * s - beta * s * c;
                let n = (s + kappa * c).powi(2) * (1.0 + kappa * (2.0 * phi).sin());
                sampled = sampled.max(n / (2.0 * q * q));
            }
            sampled /= m;
            assert!(bound >= sampled, "eps {eps}, Omega {omega}: bound {bound} < sampled {sampled}");
            assert!(bound <= 1.03 * sampled, "eps {eps}, Omega {omega}: bound {bound} vs sampled {sampled}");
        }
    }

    /// `V_inf` scales with `delta^2`, grows with `Omega`, and is infinite when `eps` is too
    /// large for the damping.
    #[test]
    fn ultimate_energy_scales_and_grows() {
        let (m, k_p, k_v) = (0.027, 0.25, 0.125);
        let a = ultimate_energy_j(0.01, m, k_p, k_v, 0.5, 2.0);
        let b = ultimate_energy_j(0.02, m, k_p, k_v, 0.5, 2.0);
        assert!((b / a - 4.0).abs() < 1e-12);
        let mut last = 0.0;
        for omega in [0.0, 0.5, 1.0, 2.0, 4.0, 8.0] {
            let v = ultimate_energy_j(0.01, m, k_p, k_v, 0.3, omega);
            assert!(v > last);
            last = v;
        }
        assert!(ultimate_energy_j(0.01, m, k_p, k_v, 3.0, 0.0).is_infinite());
        // Without a disturbance V_inf is 0 where V_eps decreases, and still infinite where not.
        assert_eq!(ultimate_energy_j(0.0, m, k_p, k_v, 0.3, 1.0), 0.0);
        assert!(ultimate_energy_j(0.0, m, k_p, k_v, 3.0, 0.0).is_infinite());
    }

    /// At rest the certified radius is proportional to the bound: about 9.7 m/N times `delta`
    /// for the paper's hexarotor (the steady offset of a constant force is `delta / k_p` =
    /// 4 m/N, the worst peak of the linear part 4.2 m/N). With no disturbance the certificate
    /// is at most the nominal one and never less than the position error.
    #[test]
    fn rest_radius_and_energy_radius() {
        let (m, j, gains) = paper();
        let r1 = RobustMargin::new(0.01, m, &j, &gains).expect("valid").rest_radius_m();
        let r2 = RobustMargin::new(0.02, m, &j, &gains).expect("valid").rest_radius_m();
        assert!((r2 / r1 - 2.0).abs() < 1e-9, "{r1} {r2}");
        assert!((9.6..9.9).contains(&(r1 / 0.01)), "{r1}");
        let margin = RobustMargin::new(0.01, m, &j, &gains).expect("valid");
        let e = Vector3::new(0.3, -0.1, 0.2);
        let v = Vector3::new(-0.2, 0.4, 0.1);
        let c = margin.certify(&e, &v, 1e-5);
        assert!(c.radius_m2 >= e.norm_squared());
        let zero = RobustMargin::new(0.0, m, &j, &gains).expect("valid");
        let h_t = 0.5 * (gains.k_p() * e.norm_squared() + m * v.norm_squared());
        let c0 = zero.certify(&e, &v, 1e-5);
        // The smallest eps alone gives 2 H_d / k_p to within its cross term; a larger one may
        // certify less (here e.v < 0).
        let nominal = 2.0 * (h_t + 1e-5) / gains.k_p();
        assert!(c0.radius_m2 <= nominal * (1.0 + 1e-4), "{} vs {nominal}", c0.radius_m2);
        assert!(c0.radius_m2 >= e.norm_squared(), "{}", c0.radius_m2);
    }

    #[test]
    fn bad_inputs_name_the_field() {
        let (m, j, gains) = paper();
        let e = RobustMargin::new(-1.0, m, &j, &gains).expect_err("negative bound");
        assert!(e.to_string().contains("margin.robust.force_bound_n"), "{e}");
        let e = RobustMargin::new(f64::NAN, m, &j, &gains).expect_err("NaN bound");
        assert!(e.to_string().contains("force_bound_n"), "{e}");
        let e = RobustMargin::new(0.01, 0.0, &j, &gains).expect_err("zero mass");
        assert!(e.to_string().contains("mass_kg"), "{e}");
        let e = RobustMargin::new(0.01, m, &(-j), &gains).expect_err("negative inertia");
        assert!(e.to_string().contains("inertia_kg_m2"), "{e}");
    }
}
