//! Dense kernels of the training engine: the scalar type (`f64` or `f32`), a column-major
//! matrix product on faer, and the element-wise tanh-layer kernels, compiled for AVX2 + FMA
//! when the CPU has them (runtime dispatch) so that they vectorize.
//!
//! Matrices are plain slices in column-major order: entry `(i, j)` of an `r x c` matrix is
//! `s[i + j * r]`, so a block of consecutive columns is a contiguous sub-slice. The networks
//! store their activations as `features x batch` matrices (one column per sample).

// The batched passes serve the training engine; with `neural` alone only the single-sample
// evaluation is used.
#![cfg_attr(not(feature = "training"), allow(dead_code))]

use std::ops::{Add, AddAssign, Mul, MulAssign, Neg, Sub};

use faer::{Accum, MatMut, MatRef, Par};

/// The floating-point type the networks run in: `f64` (default) or `f32`.
pub trait Scalar:
    faer::traits::ComplexField
    + Copy
    + Default
    + Send
    + Sync
    + 'static
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + MulAssign
{
    /// Zero.
    const ZERO: Self;
    /// One.
    const ONE: Self;
    /// Conversion from `f64` (rounding for `f32`).
    fn from_f64(x: f64) -> Self;
    /// Conversion to `f64`.
    fn to_f64(self) -> f64;
}

impl Scalar for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    #[inline(always)]
    fn from_f64(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
}

impl Scalar for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    #[inline(always)]
    fn from_f64(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
}

/// How an operand of [`gemm`] enters the product.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Op {
    /// As stored.
    N,
    /// Transposed.
    T,
}

/// `dst (m x n) = [dst +] op(a) op(b)` for column-major slices; `a` is stored as
/// `a_rows x a_cols` and `b` as `b_rows x b_cols` (before `op`). Runs on the calling thread.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm<T: Scalar>(
    dst: &mut [T],
    m: usize,
    n: usize,
    accumulate: bool,
    a: &[T],
    a_rows: usize,
    a_cols: usize,
    op_a: Op,
    b: &[T],
    b_rows: usize,
    b_cols: usize,
    op_b: Op,
) {
    let am = MatRef::from_column_major_slice(&a[..a_rows * a_cols], a_rows, a_cols);
    let bm = MatRef::from_column_major_slice(&b[..b_rows * b_cols], b_rows, b_cols);
    let am = if op_a == Op::T { am.transpose() } else { am };
    let bm = if op_b == Op::T { bm.transpose() } else { bm };
    debug_assert_eq!((am.nrows(), bm.ncols(), am.ncols()), (m, n, bm.nrows()));
    let dm = MatMut::from_column_major_slice_mut(&mut dst[..m * n], m, n);
    let accum = if accumulate { Accum::Add } else { Accum::Replace };
    if m == 0 || n == 0 {
        return;
    }
    if am.ncols() == 0 {
        if !accumulate {
            dst[..m * n].fill(T::ZERO);
        }
        return;
    }
    faer::linalg::matmul::matmul(dm, accum, am, bm, T::ONE, Par::Seq);
    clear_upper_avx_state();
}

/// `dst (p x p) += g g^T` on the lower triangle (diagonal included) for a column-major
/// `p x n` matrix `g`: the Gauss-Newton matrix `J^T J` from per-sample Jacobian rows. Runs
/// on the calling thread.
pub(crate) fn syrk_lower(dst: &mut [f64], p: usize, g: &[f64], n: usize) {
    use faer::linalg::matmul::triangular::{BlockStructure, matmul};
    if p == 0 || n == 0 {
        return;
    }
    let gm = MatRef::from_column_major_slice(&g[..p * n], p, n);
    let dm = MatMut::from_column_major_slice_mut(&mut dst[..p * p], p, p);
    matmul(
        dm,
        BlockStructure::TriangularLower,
        Accum::Add,
        gm,
        BlockStructure::Rectangular,
        gm.transpose(),
        BlockStructure::Rectangular,
        1.0,
        Par::Seq,
    );
    clear_upper_avx_state();
}

/// faer's kernels may leave the upper halves of the AVX registers dirty, which makes the
/// following SSE-encoded scalar code (libm) pay state-transition penalties on some CPUs
/// (measured 17-34x on an AVX-512 Xeon); `vzeroupper` after each product avoids that.
#[inline]
fn clear_upper_avx_state() {
    #[cfg(target_arch = "x86_64")]
    {
        if has_avx2_fma() {
            // SAFETY: the CPU supports AVX (checked at run time); vzeroupper only clears the
            // upper halves of the vector registers, which no live Rust value occupies here.
            unsafe { core::arch::x86_64::_mm256_zeroupper() }
        }
    }
}

/// Whether the CPU has AVX2 and FMA (cached by the standard library).
#[inline]
pub(crate) fn has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Defines `pub(crate) fn $name` that runs the generic body `$imp` compiled with AVX2 + FMA
/// when available and as baseline code otherwise. Both produce identical results (no FMA
/// contraction is introduced: Rust does not fuse `a * b + c`).
macro_rules! dispatch {
    ($(#[$m:meta])* fn $name:ident<T>($($arg:ident: $ty:ty),*) => $imp:ident) => {
        $(#[$m])*
        pub(crate) fn $name<T: Scalar>($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma")]
                fn fast<T: Scalar>($($arg: $ty),*) {
                    $imp($($arg),*)
                }
                if has_avx2_fma() {
                    // SAFETY: the CPU supports the enabled features (checked at run time).
                    return unsafe { fast($($arg),*) };
                }
            }
            $imp($($arg),*)
        }
    };
}

/// `tanh` accurate to about 1e-16 absolute, written so that it vectorizes:
/// `tanh|x| = (1 - e) / (1 + e)` with `e = exp(-2|x|)` from a degree-12 Taylor polynomial on
/// `[-ln2/2, ln2/2]` and an exponent built from bits.
#[inline(always)]
pub(crate) fn tanh_f64(x: f64) -> f64 {
    const LN2_HI: f64 = 0.693_147_180_369_123_8;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    let ax = x.abs().min(20.0);
    let y = -2.0 * ax; // in [-40, 0]
    let k = (y * LOG2E + 0.5).floor();
    let r = (y - k * LN2_HI) - k * LN2_LO;
    // exp(r), |r| <= ln2/2.
    let mut p = 1.0 / 479_001_600.0;
    p = p * r + 1.0 / 39_916_800.0;
    p = p * r + 1.0 / 3_628_800.0;
    p = p * r + 1.0 / 362_880.0;
    p = p * r + 1.0 / 40_320.0;
    p = p * r + 1.0 / 5_040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    // 2^k for k in [-58, 0]: k + 1023 sits in the low mantissa bits of k + 1023 + 2^52.
    let bits = (k + (1023.0 + 4_503_599_627_370_496.0)).to_bits() << 52;
    let e = p * f64::from_bits(bits);
    let t = (1.0 - e) / (1.0 + e);
    if x < 0.0 { -t } else { t }
}

#[inline(always)]
fn bias_tanh_imp<T: Scalar>(z: &mut [T], rows: usize, bias: &[T]) {
    for col in z.chunks_exact_mut(rows) {
        for (v, b) in col.iter_mut().zip(bias) {
            *v = T::from_f64(tanh_f64((*v + *b).to_f64()));
        }
    }
}

dispatch!(
    /// `a = tanh(z + b)` in place for a `rows x n` matrix and a bias of length `rows`.
    fn bias_tanh<T>(z: &mut [T], rows: usize, bias: &[T]) => bias_tanh_imp
);

#[inline(always)]
fn add_bias_imp<T: Scalar>(z: &mut [T], rows: usize, bias: &[T]) {
    for col in z.chunks_exact_mut(rows) {
        for (v, b) in col.iter_mut().zip(bias) {
            *v += *b;
        }
    }
}

dispatch!(
    /// `z += b` column by column.
    fn add_bias<T>(z: &mut [T], rows: usize, bias: &[T]) => add_bias_imp
);

#[inline(always)]
fn times_slope_imp<T: Scalar>(v: &mut [T], a: &[T]) {
    for (x, a) in v.iter_mut().zip(a) {
        *x *= T::ONE - *a * *a;
    }
}

dispatch!(
    /// `v = (1 - a^2) * v` element-wise (multiplying by tanh's slope at `a = tanh(z)`).
    fn times_slope<T>(v: &mut [T], a: &[T]) => times_slope_imp
);

#[inline(always)]
fn slope_product_imp<T: Scalar>(out: &mut [T], extra: &mut [T], a: &[T], delta: &[T], delta_hat: &[T]) {
    for i in 0..out.len() {
        let s = T::ONE - a[i] * a[i];
        out[i] = s * delta_hat[i];
        extra[i] = delta[i] * delta_hat[i];
    }
}

dispatch!(
    /// The reverse of the cotangent pass at a hidden layer: `g_hat = s * delta_hat`,
    /// `extra = delta * delta_hat` (kept for the second-order term of the forward reverse).
    fn slope_product<T>(out: &mut [T], extra: &mut [T], a: &[T], delta: &[T], delta_hat: &[T]) => slope_product_imp
);

#[inline(always)]
fn reverse_hidden_imp<T: Scalar>(
    zdot_hat: &mut [T],
    z_hat: &mut [T],
    a: &[T],
    adot: &[T],
    extra: &[T],
    adot_hat: &[T],
    a_hat: &[T],
) {
    let two = T::ONE + T::ONE;
    for i in 0..z_hat.len() {
        let s = T::ONE - a[i] * a[i];
        let ah = if adot_hat.is_empty() { T::ZERO } else { adot_hat[i] };
        let ad = if adot.is_empty() { T::ZERO } else { adot[i] };
        let ex = if extra.is_empty() { T::ZERO } else { extra[i] };
        if !zdot_hat.is_empty() {
            zdot_hat[i] = s * ah;
        }
        z_hat[i] = s * a_hat[i] - two * a[i] * (ad * ah + ex);
    }
}

dispatch!(
    /// The reverse of the forward and tangent passes at a hidden layer `a = tanh(z)`,
    /// `adot = s zdot` with `s = 1 - a^2`, `s' = -2 a s`:
    /// `zdot_hat = s adot_hat` and `z_hat = s a_hat - 2 a (adot adot_hat + delta delta_hat)`.
    /// Empty slices stand for passes that were not run.
    fn reverse_hidden<T>(
        zdot_hat: &mut [T],
        z_hat: &mut [T],
        a: &[T],
        adot: &[T],
        extra: &[T],
        adot_hat: &[T],
        a_hat: &[T]
    ) => reverse_hidden_imp
);

#[inline(always)]
fn row_sums_imp<T: Scalar>(out: &mut [T], m: &[T], rows: usize) {
    for col in m.chunks_exact(rows) {
        for (o, v) in out.iter_mut().zip(col) {
            *o += *v;
        }
    }
}

dispatch!(
    /// `out += sum over columns of m` (a `rows x n` matrix).
    fn row_sums<T>(out: &mut [T], m: &[T], rows: usize) => row_sums_imp
);

/// The best GFLOP/s of an `n x n x n` f64 (or f32, `f32_`) product with faer over `reps` runs
/// on `threads` threads: the machine's practical matmul peak, for benchmarks.
pub fn matmul_peak_gflops(n: usize, threads: usize, f32_: bool, reps: usize) -> f64 {
    use faer::{Mat, linalg::matmul::matmul};
    let par = if threads > 1 { Par::rayon(threads) } else { Par::Seq };
    let flops = 2.0 * (n * n * n) as f64;
    let mut best = f64::INFINITY;
    if f32_ {
        let a = Mat::<f32>::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f32 * 0.1);
        let b = Mat::<f32>::from_fn(n, n, |i, j| ((i * 5 + j) % 13) as f32 * 0.1);
        let mut c = Mat::<f32>::zeros(n, n);
        for _ in 0..reps {
            let t = std::time::Instant::now();
            matmul(c.as_mut(), Accum::Replace, a.as_ref(), b.as_ref(), 1.0, par);
            best = best.min(t.elapsed().as_secs_f64());
        }
    } else {
        let a = Mat::<f64>::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f64 * 0.1);
        let b = Mat::<f64>::from_fn(n, n, |i, j| ((i * 5 + j) % 13) as f64 * 0.1);
        let mut c = Mat::<f64>::zeros(n, n);
        for _ in 0..reps {
            let t = std::time::Instant::now();
            matmul(c.as_mut(), Accum::Replace, a.as_ref(), b.as_ref(), 1.0, par);
            best = best.min(t.elapsed().as_secs_f64());
        }
    }
    flops / best / 1e9
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_tanh_matches_libm() {
        let mut worst = 0.0f64;
        for i in -200_000..=200_000 {
            let x = i as f64 * 1e-4;
            worst = worst.max((tanh_f64(x) - x.tanh()).abs());
        }
        for x in [1e-12, -1e-9, 25.0, -40.0, 1e3] {
            worst = worst.max((tanh_f64(x) - x.tanh()).abs());
        }
        assert!(worst < 4e-16, "{worst}");
        assert_eq!(tanh_f64(0.0), 0.0);
    }

    #[test]
    fn gemm_matches_naive() {
        let (m, k, n) = (5, 7, 3);
        let a: Vec<f64> = (0..m * k).map(|i| (i as f64 * 0.37).sin()).collect();
        let b: Vec<f64> = (0..k * n).map(|i| (i as f64 * 0.11).cos()).collect();
        let mut c = vec![1.0; m * n];
        gemm(&mut c, m, n, true, &a, m, k, Op::N, &b, k, n, Op::N);
        // a^T stored as k x m.
        let mut at = vec![0.0; m * k];
        for i in 0..m {
            for j in 0..k {
                at[j + i * k] = a[i + j * m];
            }
        }
        let mut c2 = vec![0.0; m * n];
        gemm(&mut c2, m, n, false, &at, k, m, Op::T, &b, k, n, Op::N);
        for i in 0..m {
            for j in 0..n {
                let s: f64 = (0..k).map(|l| a[i + l * m] * b[l + j * k]).sum();
                assert!((c[i + j * m] - 1.0 - s).abs() < 1e-12);
                assert!((c2[i + j * m] - s).abs() < 1e-12);
            }
        }
    }
}
