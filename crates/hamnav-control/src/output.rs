//! What every control law here hands to the loop: the input it commands with the wrench it
//! asked for ([`LawCommand`]), and the safety margin it certifies ([`CertifiedMargin`]):
//! `Delta E = dbar^2 - r^2` of eq. (pbf), with `r` the radius that the law's certificate bounds
//! `|p(t) - p*|` by (the energy radius of Proposition 1 for IDA-PBC, the robust or cascade
//! radius otherwise). [`crate::ControllerOutput`] and [`crate::UnderactuatedOutput`] both
//! carry them.

use nalgebra::Vector6;

/// The input a law commands and the wrench it was solved for. Fixed-size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LawCommand {
    input: Vector6<f64>,
    input_dim: usize,
    /// The desired body wrench `w_d` (body frame) the input was solved for.
    pub desired_wrench: Vector6<f64>,
    /// `|B u - w_d|`: zero up to rounding when `B` reaches `w_d` (an invertible `B`, or the
    /// true quadrotor's `[f e3; tau]`), positive when it cannot (no exact matching).
    pub matching_residual: f64,
    /// The condition number `sigma_max / sigma_min` of `B(q)`.
    pub input_condition_number: f64,
}

impl LawCommand {
    /// The command `u` = the first `input_dim` entries of `input`, solved for `desired_wrench`.
    pub(crate) fn new(
        input: Vector6<f64>,
        input_dim: usize,
        desired_wrench: Vector6<f64>,
        matching_residual: f64,
        input_condition_number: f64,
    ) -> Self {
        Self { input, input_dim: input_dim.min(6), desired_wrench, matching_residual, input_condition_number }
    }

    /// The control input `u` (one entry per model input).
    pub fn u(&self) -> &[f64] {
        &self.input.as_slice()[..self.input_dim]
    }
}

/// The dynamic safety margin a law certifies at one state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CertifiedMargin {
    /// The truncated obstacle distance `dbar(p*, O)` the margin was computed with (m).
    pub obstacle_distance_m: f64,
    /// The radius the margin certifies (m): the closed loop keeps `|p(t) - p*|` below it for a
    /// reference held from now on; infinite when no certificate holds.
    pub certified_radius_m: f64,
    /// The radius of the law's energy alone (m): `sqrt(2 H_d / k_p)` for IDA-PBC,
    /// `sqrt(V / lambda_e)` for the under-actuated law.
    pub energy_radius_m: f64,
    /// `Delta E = dbar^2 - certified_radius_m^2` (m^2), `-inf` when no certificate holds.
    pub safety_margin_m2: f64,
}

impl CertifiedMargin {
    /// Whether `Delta E >= 0`: the state lies in the certified safe set.
    pub fn is_safe(&self) -> bool {
        self.safety_margin_m2 >= 0.0
    }
}
