//! Adam (Kingma & Ba 2015) with bias correction, full batch, as the paper's optimizer for the
//! network parameters of section 3.1; its whole state is plain data so that a checkpoint
//! resumes it exactly.

use serde::{Deserialize, Serialize};

/// The Adam optimizer state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    /// Exponential decay of the first moment.
    pub beta1: f64,
    /// Exponential decay of the second moment.
    pub beta2: f64,
    /// Denominator floor.
    pub epsilon: f64,
    /// Steps taken.
    pub t: u64,
    /// First moment estimate.
    pub m: Vec<f64>,
    /// Second moment estimate.
    pub v: Vec<f64>,
}

impl Adam {
    /// A fresh optimizer for `n` parameters.
    pub fn new(n: usize, beta1: f64, beta2: f64, epsilon: f64) -> Self {
        Self { beta1, beta2, epsilon, t: 0, m: vec![0.0; n], v: vec![0.0; n] }
    }

    /// One step `params -= lr * m_hat / (sqrt(v_hat) + eps)` for gradient `grad`.
    pub fn step(&mut self, params: &mut [f64], grad: &[f64], lr: f64) {
        self.step_decayed(params, grad, lr, 0.0, &[]);
    }

    /// One AdamW step: the Adam step plus decoupled weight decay `params -= lr * decay *
    /// params` on the entries where `mask` is true (all when `mask` is empty).
    pub fn step_decayed(&mut self, params: &mut [f64], grad: &[f64], lr: f64, decay: f64, mask: &[bool]) {
        self.t += 1;
        let t = self.t as i32;
        let c1 = 1.0 - self.beta1.powi(t);
        let c2 = 1.0 - self.beta2.powi(t);
        for i in 0..params.len() {
            self.m[i] = self.beta1 * self.m[i] + (1.0 - self.beta1) * grad[i];
            self.v[i] = self.beta2 * self.v[i] + (1.0 - self.beta2) * grad[i] * grad[i];
            let mh = self.m[i] / c1;
            let vh = self.v[i] / c2;
            let wd = if decay != 0.0 && (mask.is_empty() || mask[i]) { decay * params[i] } else { 0.0 };
            params[i] -= lr * (mh / (vh.sqrt() + self.epsilon) + wd);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimizes_a_quadratic() {
        let mut x = vec![3.0, -2.0];
        let mut adam = Adam::new(2, 0.9, 0.999, 1e-8);
        for _ in 0..2000 {
            let g = vec![2.0 * x[0], 20.0 * x[1]];
            adam.step(&mut x, &g, 1e-2);
        }
        assert!(x[0].abs() < 1e-3 && x[1].abs() < 1e-3, "{x:?}");
    }
}
