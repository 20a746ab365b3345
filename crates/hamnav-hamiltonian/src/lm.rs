//! Levenberg-Marquardt on the paper's loss (section 3.1): the second-order phase that follows
//! Adam in the default training.
//!
//! The loss `c_p + c_R + c_zeta` summed over the N steps of every window is a sum of squares
//! `|r|^2` of 12 residuals per window and step (position error, `log(R_pred R^T)^vee`,
//! velocity error), so Gauss-Newton applies to it exactly. Each iteration builds
//! `H = J^T J` and `g = J^T r` from the exact Jacobian of the residuals in the parameters
//! (the engine's reverse sweeps with per-window gradients) and solves
//! `(H + lambda D) delta = -g` with Marquardt's scaling `D = diag(H)` (floored), trying
//! larger `lambda` until the loss decreases; `lambda` follows Nielsen's rule (gain ratio
//! `rho` of the actual to the predicted decrease). Full batch and deterministic.
//!
//! Adam stalls where the loss surface is badly conditioned (for the hexarotor, the entries
//! of `B` that map the ~1e-4 N m torques to forces move the loss 1e4-1e6 times less than
//! the others); Gauss-Newton rescales every direction by its curvature and reaches the
//! noise-free data's loss floor in tens of iterations.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

fn default_initial_damping() -> f64 {
    1e-3
}
fn default_max_trials() -> u32 {
    12
}
fn default_max_params() -> usize {
    5000
}

/// Settings of the Levenberg-Marquardt phase (`[training.lm]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LmConfig {
    /// Iterations; each computes one Jacobian and accepts one step (or stops the phase
    /// when no damping of up to `max_trials` tries decreases the loss).
    pub iterations: u64,
    /// Initial damping `lambda` (relative to the diagonal of `J^T J`).
    #[serde(default = "default_initial_damping")]
    pub initial_damping: f64,
    /// Damped solves per iteration before the phase is declared converged.
    #[serde(default = "default_max_trials")]
    pub max_trials: u32,
    /// The largest model the phase accepts: `J^T J` has `params^2` entries.
    #[serde(default = "default_max_params")]
    pub max_params: usize,
    /// Ridge `l2 |w|^2` on the networks' weights (not biases) added to the loss in this
    /// phase. The weights only shape how the outputs vary with the orientation; the ridge
    /// keeps the learned `J^-1(R)` and `B(R)` from fitting the last, integrator-sized
    /// residuals with orientation-dependent wiggles that do not hold on unseen orientations.
    #[serde(default)]
    pub l2: f64,
}

/// The state of the Levenberg-Marquardt phase (checkpointed, so that a resumed run
/// continues exactly).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LmState {
    /// The damping `lambda` of the next step.
    pub damping: f64,
    /// Nielsen's growth factor of `lambda` after a rejected step.
    pub growth: f64,
    /// No damping decreased the loss: the phase is over.
    pub converged: bool,
}

impl LmState {
    /// The state before the first step.
    pub fn new(config: &LmConfig) -> Self {
        Self { damping: config.initial_damping, growth: 2.0, converged: false }
    }

    /// Nielsen's update after a step with gain ratio `rho` (actual over predicted decrease).
    pub(crate) fn update(&mut self, rho: f64) {
        if rho > 0.0 {
            self.damping *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
            self.damping = self.damping.max(1e-15);
            self.growth = 2.0;
        } else {
            self.damping *= self.growth;
            self.growth *= 2.0;
        }
    }
}

/// The symmetric `J^T J` (column-major `p x p`) with Marquardt's
/// scaling: its diagonal `D`, floored at `1e-12` of the largest entry so that parameters the
/// data do not move still get damped.
pub(crate) struct DampedSystem {
    p: usize,
    h: DMatrix<f64>,
    diag: Vec<f64>,
}

impl DampedSystem {
    pub(crate) fn new(jtj: &[f64], p: usize) -> Self {
        let h = DMatrix::from_column_slice(p, p, &jtj[..p * p]);
        let dmax = (0..p).map(|i| h[(i, i)]).fold(0.0f64, f64::max);
        let floor = (1e-12 * dmax).max(f64::MIN_POSITIVE);
        let diag = (0..p).map(|i| h[(i, i)].max(floor)).collect();
        Self { p, h, diag }
    }

    /// Solves `(H + lambda D) delta = -g` by Cholesky (sequential, so deterministic; None
    /// when the factorization fails).
    pub(crate) fn solve(&self, g: &[f64], lambda: f64) -> Option<Vec<f64>> {
        let mut a = self.h.clone();
        for i in 0..self.p {
            a[(i, i)] += lambda * self.diag[i];
        }
        let chol = a.cholesky()?;
        let d = chol.solve(&DVector::from_iterator(self.p, g.iter().map(|x| -x)));
        d.iter().all(|x| x.is_finite()).then(|| d.as_slice().to_vec())
    }

    /// The decrease of the loss `|r|^2` that the linear model predicts for step `delta`:
    /// `-(2 g^T delta + delta^T H delta)`.
    pub(crate) fn predicted_decrease(&self, g: &[f64], delta: &[f64]) -> f64 {
        let mut quad = 0.0;
        for j in 0..self.p {
            let mut hd = 0.0;
            for i in 0..self.p {
                hd += self.h[(i, j)] * delta[i];
            }
            quad += delta[j] * hd;
        }
        let lin: f64 = g.iter().zip(delta).map(|(a, b)| a * b).sum();
        -(2.0 * lin + quad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn damped_solve_approaches_the_gauss_newton_step() {
        // H = J^T J for J = [[1, 0], [1, 1], [0, 2]], g = J^T r for r = [1, 2, 3].
        let jtj = [2.0, 1.0, 1.0, 5.0];
        let g = [3.0, 8.0];
        let sys = DampedSystem::new(&jtj, 2);
        let d = sys.solve(&g, 1e-12).unwrap();
        // Exact: H^-1 (-g) with H = [[2, 1], [1, 5]].
        let det = 2.0 * 5.0 - 1.0;
        let exact = [-(5.0 * 3.0 - 8.0) / det, -(2.0 * 8.0 - 3.0) / det];
        assert!((d[0] - exact[0]).abs() < 1e-9 && (d[1] - exact[1]).abs() < 1e-9, "{d:?}");
        // Predicted decrease of the full step = g^T H^-1 g.
        let pred = sys.predicted_decrease(&g, &d);
        assert!((pred - (-(3.0 * exact[0] + 8.0 * exact[1]))).abs() < 1e-9);
        // Heavy damping: a short step along -D^-1 g.
        let d = sys.solve(&g, 1e6).unwrap();
        assert!((d[0] + 3.0 / 2e6).abs() < 1e-9 && (d[1] + 8.0 / 5e6).abs() < 1e-9);
    }

    #[test]
    fn nielsen_update_shrinks_on_good_steps_and_grows_on_rejections() {
        let mut s = LmState::new(&LmConfig {
            iterations: 1,
            initial_damping: 1.0,
            max_trials: 3,
            max_params: 10,
            l2: 0.0,
        });
        s.update(1.0);
        assert!((s.damping - 1.0 / 3.0).abs() < 1e-15);
        s.update(-1.0);
        s.update(-1.0);
        assert!((s.damping - 1.0 / 3.0 * 2.0 * 4.0).abs() < 1e-12 && s.growth == 8.0);
        s.update(0.5);
        assert!(s.growth == 2.0);
    }
}
