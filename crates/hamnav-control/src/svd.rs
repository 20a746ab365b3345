//! A one-sided Jacobi (Hestenes) singular value decomposition of a 6 x m input matrix
//! (m <= 6), for the condition number of `B(q)` and the pseudo-inverse
//! `B^dagger = (B^T B)^-1 B^T` of eq. (stab_ctrl_law).
//!
//! Plane rotations `V` orthogonalize the columns of `A = B V`; then `sigma_k = |a_k|`,
//! `u_k = a_k / sigma_k` and `B = U diag(sigma) V^T`, so `B^dagger w = sum_k v_k (a_k . w) /
//! sigma_k^2`. Jacobi computes small singular values to high relative accuracy. It converges
//! quadratically: one sweep (no rotation) for an orthogonal `B` such as the true model's
//! `B = I`, six or seven (of 15 rotations each) for the matrices measured, a perturbed identity
//! and a learned model's `B_theta` at its random initialization. Fixed-size storage: no
//! allocation.

use nalgebra::{Dyn, OMatrix, U6, Vector6};

/// Sweeps after which the iteration counts as failed (it converges quadratically; a few
/// sweeps suffice for any finite matrix of this size).
const MAX_SWEEPS: usize = 60;

/// The decomposition `B = U diag(sigma) V^T` of a 6 x m matrix, stored as `A = B V`
/// (columns `sigma_k u_k`) and `V`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SmallSvd {
    a: [[f64; 6]; 6],
    v: [[f64; 6]; 6],
    sigma: [f64; 6],
    m: usize,
}

/// The column pairs of one sweep. For six columns, a round-robin order in which the three
/// pairs of each round touch disjoint columns, so that their rotations overlap in the CPU
/// (the iteration is latency bound); otherwise row-cyclic.
fn pair_order(m: usize) -> &'static [(usize, usize)] {
    #[rustfmt::skip]
    const SIX: [(usize, usize); 15] = [
        (0, 1), (2, 3), (4, 5),
        (0, 2), (1, 4), (3, 5),
        (0, 3), (1, 5), (2, 4),
        (0, 4), (1, 3), (2, 5),
        (0, 5), (1, 2), (3, 4),
    ];
    const FIVE: [(usize, usize); 10] =
        [(0, 1), (0, 2), (0, 3), (0, 4), (1, 2), (1, 3), (1, 4), (2, 3), (2, 4), (3, 4)];
    const FOUR: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
    const THREE: [(usize, usize); 3] = [(0, 1), (0, 2), (1, 2)];
    const TWO: [(usize, usize); 1] = [(0, 1)];
    match m {
        6 => &SIX,
        5 => &FIVE,
        4 => &FOUR,
        3 => &THREE,
        2 => &TWO,
        _ => &[],
    }
}

#[inline]
fn dot(x: &[f64; 6], y: &[f64; 6]) -> f64 {
    x[0] * y[0] + x[1] * y[1] + x[2] * y[2] + x[3] * y[3] + x[4] * y[4] + x[5] * y[5]
}

#[inline]
fn rotate(x: &mut [f64; 6], y: &mut [f64; 6], c: f64, s: f64, len: usize) {
    for k in 0..len {
        let (xk, yk) = (x[k], y[k]);
        x[k] = c * xk - s * yk;
        y[k] = s * xk + c * yk;
    }
}

impl SmallSvd {
    /// The decomposition of `b` (6 x m, 1 <= m <= 6, finite entries), iterated until every
    /// pair of columns of `A` has `|a_i . a_j| <= m eps |a_i| |a_j|`. `None` if the iteration
    /// does not converge (it does for every finite matrix; `None` signals NaN or infinity).
    pub(crate) fn new(b: &OMatrix<f64, U6, Dyn>) -> Option<Self> {
        let m = b.ncols().min(6);
        let mut a = [[0.0; 6]; 6];
        let mut v = [[0.0; 6]; 6];
        for j in 0..m {
            for i in 0..6 {
                a[j][i] = b[(i, j)];
            }
            v[j][j] = 1.0;
        }
        let tol = f64::EPSILON * m as f64;
        let tol2 = tol * tol;
        let pairs = pair_order(m);
        let mut norms = [0.0; 6];
        let mut converged = false;
        for _ in 0..MAX_SWEEPS {
            // Squared column norms, refreshed every sweep and updated by each rotation.
            for k in 0..m {
                norms[k] = dot(&a[k], &a[k]);
            }
            let mut rotated = false;
            for &(i, j) in pairs {
                let (alpha, beta) = (norms[i], norms[j]);
                let gamma = dot(&a[i], &a[j]);
                if gamma.is_nan() || gamma * gamma <= tol2 * alpha * beta {
                    continue;
                }
                rotated = true;
                // The rotation that zeroes the (i, j) entry of A^T A.
                let zeta = (beta - alpha) / (2.0 * gamma);
                let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                let c = 1.0 / (1.0 + t * t).sqrt();
                let s = c * t;
                norms[i] = alpha - t * gamma;
                norms[j] = beta + t * gamma;
                let (left, right) = a.split_at_mut(j);
                rotate(&mut left[i], &mut right[0], c, s, 6);
                let (left, right) = v.split_at_mut(j);
                rotate(&mut left[i], &mut right[0], c, s, m);
            }
            if !rotated {
                converged = true;
                break;
            }
        }
        if !converged {
            return None;
        }
        let mut sigma = [0.0; 6];
        for k in 0..m {
            sigma[k] = dot(&a[k], &a[k]).sqrt();
        }
        if !sigma.iter().all(|s| s.is_finite()) {
            return None;
        }
        Some(Self { a, v, sigma, m })
    }

    /// The singular values (the first `m` entries; unordered).
    pub(crate) fn singular_values(&self) -> &[f64] {
        &self.sigma[..self.m]
    }

    /// The largest singular value.
    pub(crate) fn largest(&self) -> f64 {
        self.singular_values().iter().copied().fold(0.0, f64::max)
    }

    /// The smallest singular value.
    pub(crate) fn smallest(&self) -> f64 {
        self.singular_values().iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// `B^dagger w = V diag(sigma)^-1 U^T w`, padded with zeros to six entries. Requires every
    /// singular value to be positive (full column rank).
    pub(crate) fn solve(&self, w: &Vector6<f64>) -> Vector6<f64> {
        let w = [w[0], w[1], w[2], w[3], w[4], w[5]];
        let mut u = Vector6::zeros();
        for k in 0..self.m {
            let coeff = dot(&self.a[k], &w) / (self.sigma[k] * self.sigma[k]);
            for i in 0..self.m {
                u[i] += self.v[k][i] * coeff;
            }
        }
        u
    }

    /// The left singular vectors' matrix times the singular values, `A = B V` (test use).
    #[cfg(test)]
    pub(crate) fn reconstruct(&self) -> nalgebra::Matrix6<f64> {
        // B = A V^T.
        let mut b = nalgebra::Matrix6::zeros();
        for i in 0..6 {
            for j in 0..self.m {
                let mut s = 0.0;
                for k in 0..self.m {
                    s += self.a[k][i] * self.v[k][j];
                }
                b[(i, j)] = s;
            }
        }
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, Matrix6};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_b(rng: &mut ChaCha8Rng, m: usize, scale_spread: f64) -> OMatrix<f64, U6, Dyn> {
        let mut b = OMatrix::<f64, U6, Dyn>::zeros(m);
        for j in 0..m {
            let scale = scale_spread.powf(rng.random::<f64>());
            for i in 0..6 {
                b[(i, j)] = (rng.random::<f64>() - 0.5) * scale;
            }
        }
        b
    }

    #[test]
    fn matches_nalgebra_svd_and_reconstructs() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for case in 0..2000 {
            let m = 1 + case % 6;
            let b = random_b(&mut rng, m, if case % 3 == 0 { 1e4 } else { 10.0 });
            let svd = SmallSvd::new(&b).expect("finite");
            let reference = DMatrix::from_fn(6, m, |i, j| b[(i, j)]).svd(false, false).singular_values;
            let mut ours: Vec<f64> = svd.singular_values().to_vec();
            ours.sort_by(|x, y| y.total_cmp(x));
            for (s, r) in ours.iter().zip(reference.iter()) {
                assert!((s - r).abs() <= 1e-12 * reference[0], "case {case}: {s} vs {r}");
            }
            let rec = svd.reconstruct();
            let mut err: f64 = 0.0;
            for i in 0..6 {
                for j in 0..m {
                    err = err.max((rec[(i, j)] - b[(i, j)]).abs());
                }
            }
            assert!(err <= 1e-13 * reference[0], "case {case}: reconstruction error {err}");
        }
    }

    #[test]
    fn solve_is_the_least_squares_pseudo_inverse() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for case in 0..2000 {
            let m = 1 + case % 6;
            let b = random_b(&mut rng, m, 100.0);
            let w = Vector6::from_fn(|_, _| rng.random::<f64>() - 0.5);
            let u = SmallSvd::new(&b).expect("finite").solve(&w);
            // Normal equations: B^T (B u - w) = 0, and the unused entries are zero.
            let mut bu = Vector6::zeros();
            for j in 0..m {
                bu += b.column(j) * u[j];
            }
            let res = bu - w;
            for j in 0..m {
                assert!(b.column(j).dot(&res).abs() < 1e-10 * (1.0 + u.norm()), "case {case}");
            }
            for k in m..6 {
                assert_eq!(u[k], 0.0);
            }
            if m == 6 {
                let bm = Matrix6::from_fn(|i, j| b[(i, j)]);
                let exact = bm.lu().solve(&w).expect("invertible");
                assert!((u - exact).norm() <= 1e-9 * exact.norm(), "case {case}");
            }
        }
    }

    #[test]
    fn every_pair_is_visited_once_per_sweep() {
        for m in 1..=6 {
            let mut seen: Vec<(usize, usize)> = pair_order(m).to_vec();
            seen.sort();
            let all: Vec<(usize, usize)> = (0..m).flat_map(|i| ((i + 1)..m).map(move |j| (i, j))).collect();
            assert_eq!(seen, all, "m = {m}");
        }
    }

    #[test]
    fn rank_deficient_and_identity() {
        let mut b = OMatrix::<f64, U6, Dyn>::zeros(6);
        b.fill_with_identity();
        let svd = SmallSvd::new(&b).expect("finite");
        assert_eq!(svd.singular_values(), &[1.0; 6]);
        // Two equal columns: rank 5, smallest singular value 0 (to rounding).
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut b = random_b(&mut rng, 6, 1.0);
        let c0 = b.column(0).into_owned();
        b.set_column(3, &c0);
        let svd = SmallSvd::new(&b).expect("finite");
        assert!(svd.smallest() <= 1e-15 * svd.largest());
        // NaN fails.
        b[(0, 0)] = f64::NAN;
        assert!(SmallSvd::new(&b).is_none());
    }
}
