//! tanh multilayer perceptrons with explicitly written forward, input-JVP (tangent), input-VJP
//! (cotangent) passes and the exact reverse of all three, batched on matrix products.
//!
//! These give the learned model of section 3.1 its exact derivatives: the VJP is the gradient
//! of the kinetic or potential energy in `q` (eq. Ham_sys_pf_nlin), the JVP is `d/dt M^-1(q)`
//! along `q'` (eq. hamiltonian_zetadot), and the reverse of the three passes gives the
//! parameter gradient of the loss, second-order terms included.
//!
//! With layers `z_{l+1} = W_l a_l + b_l`, `a_{l+1} = tanh(z_{l+1})` (the last layer is linear)
//! and `s = 1 - a^2 = tanh'`:
//!
//! - tangent: `zdot_{l+1} = W_l adot_l`, `adot_{l+1} = s zdot_{l+1}`;
//! - cotangent: `g_l = W_l^T delta_{l+1}`, `delta_l = s g_l`, input gradient `g_0`;
//! - reverse of the cotangent pass (forward in `l`): `delta_hat_{l+1} = W_l g_hat_l`,
//!   `g_hat_{l+1} = s delta_hat_{l+1}`;
//! - reverse of the tangent and forward passes (backward in `l`):
//!   `[adot_hat_l | a_hat_l] = W_l^T [zdot_hat_{l+1} | z_hat_{l+1}]`, `zdot_hat = s adot_hat`,
//!   `z_hat = s a_hat - 2 a (adot adot_hat + delta delta_hat)` (the last term is `s'`);
//! - weights: `W_hat_l += [delta | zdot_hat | z_hat]_{l+1} [g_hat | adot | a]_l^T`, a single
//!   product over the three passes.

// The batched passes serve the training engine; with `neural` alone only the single-sample
// evaluation is used.
#![cfg_attr(not(feature = "training"), allow(dead_code))]

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::kernels::{
    Op, Scalar, bias_tanh, gemm, reverse_hidden, row_sums, slope_product, tanh_f64, times_slope,
};

/// The shape of one network and where its parameters sit in the model's flat parameter
/// vector: layer `l` stores `W_l` (`sizes[l+1] x sizes[l]`, column-major) then `b_l`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct MlpLayout {
    /// Layer widths, input first, output last.
    pub sizes: Vec<usize>,
    /// Offset of the first parameter in the flat vector.
    pub offset: usize,
}

impl MlpLayout {
    /// The number of linear layers.
    pub fn layers(&self) -> usize {
        self.sizes.len() - 1
    }

    /// Input width.
    pub fn input(&self) -> usize {
        self.sizes[0]
    }

    /// Output width.
    pub fn output(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }

    /// Total parameter count.
    pub fn num_params(&self) -> usize {
        self.sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
    }

    /// Offset of `W_l` in the flat vector.
    pub fn weight_offset(&self, l: usize) -> usize {
        self.offset + self.sizes[..=l].windows(2).take(l).map(|w| w[0] * w[1] + w[1]).sum::<usize>()
    }

    /// Offset of `b_l` in the flat vector.
    pub fn bias_offset(&self, l: usize) -> usize {
        self.weight_offset(l) + self.sizes[l] * self.sizes[l + 1]
    }

    /// Multiply-adds of one forward pass for one sample.
    pub fn macs(&self) -> usize {
        self.sizes.windows(2).map(|w| w[0] * w[1]).sum()
    }

    /// Glorot-uniform hidden weights (suited to tanh), output weights scaled by
    /// `output_gain`, zero biases; `output_bias` (if given) sets the last bias.
    pub fn initialize<R: Rng + ?Sized>(
        &self,
        params: &mut [f64],
        output_gain: f64,
        output_bias: Option<&[f64]>,
        rng: &mut R,
    ) {
        for l in 0..self.layers() {
            let (fan_in, fan_out) = (self.sizes[l], self.sizes[l + 1]);
            let limit = (6.0 / (fan_in + fan_out) as f64).sqrt();
            let gain = if l + 1 == self.layers() { output_gain } else { 1.0 };
            let w0 = self.weight_offset(l);
            for v in &mut params[w0..w0 + fan_in * fan_out] {
                *v = gain * limit * (2.0 * rng.random::<f64>() - 1.0);
            }
            let b0 = self.bias_offset(l);
            params[b0..b0 + fan_out].fill(0.0);
        }
        if let Some(bias) = output_bias {
            let b0 = self.bias_offset(self.layers() - 1);
            params[b0..b0 + bias.len()].copy_from_slice(bias);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// One sample, f64 (the `HamiltonianModel` path).
// ---------------------------------------------------------------------------------------------

/// Activations of one sample: `a_0 = x`, hidden `a_1 .. a_{L-1}` concatenated.
#[derive(Clone, Debug, Default)]
pub(crate) struct SingleActs {
    acts: Vec<f64>,
    tmp: Vec<f64>,
    tmp2: Vec<f64>,
}

impl MlpLayout {
    /// Forward pass of one sample; keeps the activations in `acts` for the derivative passes.
    /// Allocates only when `acts` is smaller than this network needs (the first call).
    pub(crate) fn forward_single(&self, params: &[f64], x: &[f64], acts: &mut SingleActs, out: &mut [f64]) {
        let layers = self.layers();
        let total: usize = self.sizes[..layers].iter().sum();
        if acts.acts.len() < total {
            acts.acts.resize(total, 0.0);
        }
        acts.acts[..self.input()].copy_from_slice(x);
        let mut off = 0;
        for l in 0..layers {
            let (ni, no) = (self.sizes[l], self.sizes[l + 1]);
            let w = &params[self.weight_offset(l)..][..ni * no];
            let b = &params[self.bias_offset(l)..][..no];
            let last = l + 1 == layers;
            let (inp, rest) = acts.acts.split_at_mut(off + ni);
            let a_in = &inp[off..];
            for i in 0..no {
                let mut s = b[i];
                for j in 0..ni {
                    s += w[i + j * no] * a_in[j];
                }
                if last {
                    out[i] = s;
                } else {
                    rest[i] = tanh_f64(s);
                }
            }
            off += ni;
        }
    }

    /// Makes sure the scratch vectors hold `n` entries (allocating only the first time).
    fn scratch(v: &mut Vec<f64>, n: usize) -> &mut [f64] {
        if v.len() < n {
            v.resize(n, 0.0);
        }
        &mut v[..n]
    }

    /// The JVP `(d out / dx) x_dot` at the sample of the last [`Self::forward_single`].
    pub(crate) fn tangent_single(
        &self,
        params: &[f64],
        acts: &mut SingleActs,
        x_dot: &[f64],
        out_dot: &mut [f64],
    ) {
        let maxw = self.sizes.iter().copied().max().unwrap_or(0);
        let SingleActs { acts, tmp, tmp2 } = acts;
        let mut cur = Self::scratch(tmp, maxw);
        let mut next = Self::scratch(tmp2, maxw);
        cur[..x_dot.len()].copy_from_slice(x_dot);
        let mut off = 0;
        for l in 0..self.layers() {
            let (ni, no) = (self.sizes[l], self.sizes[l + 1]);
            let w = &params[self.weight_offset(l)..][..ni * no];
            let last = l + 1 == self.layers();
            let nx = &mut next[..no];
            nx.fill(0.0);
            for j in 0..ni {
                let t = cur[j];
                for i in 0..no {
                    nx[i] += w[i + j * no] * t;
                }
            }
            off += ni;
            if last {
                out_dot.copy_from_slice(nx);
            } else {
                let a = &acts[off..][..no];
                for i in 0..no {
                    nx[i] *= 1.0 - a[i] * a[i];
                }
                std::mem::swap(&mut cur, &mut next);
            }
        }
    }

    /// The VJP `(d out / dx)^T out_bar` at the sample of the last [`Self::forward_single`].
    pub(crate) fn cotangent_single(
        &self,
        params: &[f64],
        acts: &mut SingleActs,
        out_bar: &[f64],
        x_bar: &mut [f64],
    ) {
        let maxw = self.sizes.iter().copied().max().unwrap_or(0);
        let SingleActs { acts, tmp, tmp2 } = acts;
        let mut cur = Self::scratch(tmp, maxw);
        let mut next = Self::scratch(tmp2, maxw);
        cur[..out_bar.len()].copy_from_slice(out_bar);
        // Offset of a_l in `acts`: the sum of the widths below layer l.
        let mut off: usize = self.sizes[..self.layers()].iter().sum();
        for l in (0..self.layers()).rev() {
            let (ni, no) = (self.sizes[l], self.sizes[l + 1]);
            let w = &params[self.weight_offset(l)..][..ni * no];
            off -= ni;
            let nx = &mut next[..ni];
            for j in 0..ni {
                let mut s = 0.0;
                for i in 0..no {
                    s += w[i + j * no] * cur[i];
                }
                nx[j] = s;
            }
            if l == 0 {
                x_bar.copy_from_slice(nx);
            } else {
                let a = &acts[off..][..ni];
                for j in 0..ni {
                    nx[j] *= 1.0 - a[j] * a[j];
                }
                std::mem::swap(&mut cur, &mut next);
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Batches (the training path).
// ---------------------------------------------------------------------------------------------

/// Which derivative passes a network runs besides the forward pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Passes {
    /// The input VJP (cotangent) pass.
    pub cotangent: bool,
    /// The input JVP (tangent) pass.
    pub tangent: bool,
}

/// Where a reverse pass puts the parameter gradient: summed over the batch (training), or
/// per sample (the rows of the Jacobian that the Gauss-Newton phase needs), sample `s`'s
/// gradient at `[s * params, (s + 1) * params)` of a `params x n` column-major buffer.
pub(crate) enum Grad<'a, T> {
    /// `grad += sum over samples` (layout of the parameters).
    Sum(&'a mut [T]),
    /// Per-sample gradients, `n` contiguous parameter vectors.
    PerSample(&'a mut [T]),
}

impl<T> Grad<'_, T> {
    /// A shorter-lived handle on the same storage.
    pub(crate) fn reborrow(&mut self) -> Grad<'_, T> {
        match self {
            Grad::Sum(g) => Grad::Sum(g),
            Grad::PerSample(g) => Grad::PerSample(g),
        }
    }

    /// Adds `value` to parameter `index` of sample `s` (of `n`).
    #[inline]
    pub(crate) fn add(&mut self, s: usize, n: usize, index: usize, value: T)
    where
        T: Scalar,
    {
        match self {
            Grad::Sum(g) => g[index] += value,
            Grad::PerSample(g) => {
                let p = g.len() / n;
                g[s * p + index] += value;
            }
        }
    }
}

/// Everything one batched evaluation of a network keeps for its reverse pass. Column blocks
/// of `right[l]` (inputs of layer `l`) are `[g_hat | adot | a]` and of `left[l]` (outputs of
/// layer `l`) `[delta | zdot_hat | z_hat]`, each `n` columns wide, absent passes omitted.
#[derive(Clone, Debug)]
pub(crate) struct Tape<T> {
    n: usize,
    passes: Passes,
    right: Vec<Vec<T>>,
    left: Vec<Vec<T>>,
    extra: Vec<Vec<T>>,
    /// The outputs `o` (`out x n`).
    pub out: Vec<T>,
    /// The JVP outputs `o_dot` (`out x n`), if the tangent pass runs.
    pub out_dot: Vec<T>,
    /// The VJP result `x_bar` (`in x n`), if the cotangent pass runs.
    pub x_bar: Vec<T>,
    tmp: Vec<T>,
}

impl<T: Scalar> Tape<T> {
    /// Storage for `n` samples of `layout` running `passes`.
    pub(crate) fn new(layout: &MlpLayout, n: usize, passes: Passes) -> Self {
        let nb = 1 + passes.cotangent as usize + passes.tangent as usize;
        let layers = layout.layers();
        let maxw = layout.sizes.iter().copied().max().unwrap_or(0);
        Self {
            n,
            passes,
            right: (0..layers).map(|l| vec![T::ZERO; layout.sizes[l] * nb * n]).collect(),
            left: (0..layers).map(|l| vec![T::ZERO; layout.sizes[l + 1] * nb * n]).collect(),
            extra: (0..layers)
                .map(|l| if passes.cotangent { vec![T::ZERO; layout.sizes[l + 1] * n] } else { Vec::new() })
                .collect(),
            out: vec![T::ZERO; layout.output() * n],
            out_dot: if passes.tangent { vec![T::ZERO; layout.output() * n] } else { Vec::new() },
            x_bar: if passes.cotangent { vec![T::ZERO; layout.input() * n] } else { Vec::new() },
            tmp: vec![T::ZERO; maxw * 2 * n],
        }
    }

    /// Column-block index of the value `a` (the last block).
    fn fwd_block(&self) -> usize {
        self.passes.cotangent as usize + self.passes.tangent as usize
    }

    /// First block of `[adot | a]` (or `[a]`).
    fn tf_block(&self) -> usize {
        self.passes.cotangent as usize
    }

    /// Mutable input `x` (`in x n`), to be filled before [`Self::forward`].
    pub(crate) fn input_mut(&mut self, layout: &MlpLayout) -> &mut [T] {
        let (ni, n, b) = (layout.input(), self.n, self.fwd_block());
        &mut self.right[0][b * ni * n..(b + 1) * ni * n]
    }

    /// Mutable input tangent `x_dot` (`in x n`), to be filled before [`Self::forward`] when
    /// the tangent pass runs.
    pub(crate) fn input_dot_mut(&mut self, layout: &MlpLayout) -> &mut [T] {
        let (ni, n, b) = (layout.input(), self.n, self.tf_block());
        &mut self.right[0][b * ni * n..(b + 1) * ni * n]
    }

    /// Forward pass (and tangent pass when enabled) from the inputs set with
    /// [`Self::input_mut`] / [`Self::input_dot_mut`].
    pub(crate) fn forward(&mut self, layout: &MlpLayout, params: &[T]) {
        let n = self.n;
        let ntf = 1 + self.passes.tangent as usize; // blocks in [adot | a]
        let tf = self.tf_block();
        let layers = layout.layers();
        for l in 0..layers {
            let (ni, no) = (layout.sizes[l], layout.sizes[l + 1]);
            let w = &params[layout.weight_offset(l)..][..ni * no];
            let b = &params[layout.bias_offset(l)..][..no];
            if l + 1 < layers {
                let (lo, hi) = self.right.split_at_mut(l + 1);
                let src = &lo[l][tf * ni * n..(tf + ntf) * ni * n];
                let dst = &mut hi[0][tf * no * n..(tf + ntf) * no * n];
                gemm(dst, no, ntf * n, false, w, no, ni, Op::N, src, ni, ntf * n, Op::N);
                let (dot, val) = dst.split_at_mut((ntf - 1) * no * n);
                bias_tanh(val, no, b);
                if self.passes.tangent {
                    times_slope(dot, val);
                }
            } else {
                let src = &self.right[l][tf * ni * n..(tf + ntf) * ni * n];
                let tmp = &mut self.tmp[..no * ntf * n];
                gemm(tmp, no, ntf * n, false, w, no, ni, Op::N, src, ni, ntf * n, Op::N);
                let (dot, val) = tmp.split_at((ntf - 1) * no * n);
                self.out.copy_from_slice(val);
                crate::kernels::add_bias(&mut self.out, no, b);
                if self.passes.tangent {
                    self.out_dot.copy_from_slice(dot);
                }
            }
        }
    }

    /// The cotangent (input VJP) pass for output cotangents `out_bar` (`out x n`); the result
    /// goes to [`Self::x_bar`].
    pub(crate) fn cotangent(&mut self, layout: &MlpLayout, params: &[T], out_bar: &[T]) {
        debug_assert!(self.passes.cotangent);
        let n = self.n;
        let layers = layout.layers();
        let fwd = self.fwd_block();
        let no_last = layout.output();
        self.left[layers - 1][..no_last * n].copy_from_slice(out_bar);
        for l in (0..layers).rev() {
            let (ni, no) = (layout.sizes[l], layout.sizes[l + 1]);
            let w = &params[layout.weight_offset(l)..][..ni * no];
            if l == 0 {
                let delta = &self.left[0][..no * n];
                gemm(&mut self.x_bar, ni, n, false, w, no, ni, Op::T, delta, no, n, Op::N);
            } else {
                let (lo, hi) = self.left.split_at_mut(l);
                let delta = &hi[0][..no * n];
                let g = &mut lo[l - 1][..ni * n];
                gemm(g, ni, n, false, w, no, ni, Op::T, delta, no, n, Op::N);
                let a = &self.right[l][fwd * ni * n..(fwd + 1) * ni * n];
                times_slope(g, a);
            }
        }
    }

    /// Reverse of the cotangent pass for the adjoint `x_bar_hat` of [`Self::x_bar`]; returns
    /// (in `out_bar_hat`, `out x n`) the adjoint of the output cotangent, and keeps what the
    /// reverse of the forward pass needs.
    pub(crate) fn reverse_cotangent(
        &mut self,
        layout: &MlpLayout,
        params: &[T],
        x_bar_hat: &[T],
        out_bar_hat: &mut [T],
    ) {
        debug_assert!(self.passes.cotangent);
        let n = self.n;
        let layers = layout.layers();
        let fwd = self.fwd_block();
        self.right[0][..layout.input() * n].copy_from_slice(x_bar_hat);
        for l in 0..layers {
            let (ni, no) = (layout.sizes[l], layout.sizes[l + 1]);
            let w = &params[layout.weight_offset(l)..][..ni * no];
            let g_hat = &self.right[l][..ni * n];
            if l + 1 == layers {
                gemm(out_bar_hat, no, n, false, w, no, ni, Op::N, g_hat, ni, n, Op::N);
            } else {
                let dh = &mut self.tmp[..no * n];
                gemm(dh, no, n, false, w, no, ni, Op::N, g_hat, ni, n, Op::N);
                let (lo, hi) = self.right.split_at_mut(l + 1);
                let _ = lo;
                let next = &mut hi[0];
                let (g_next, rest) = next.split_at_mut(no * n);
                let a = &rest[(fwd - 1) * no * n..fwd * no * n];
                let delta = &self.left[l][..no * n];
                slope_product(g_next, &mut self.extra[l], a, delta, dh);
            }
        }
    }

    /// Reverse of the forward and tangent passes, given the adjoints of the outputs
    /// (`out_hat`) and of the JVP outputs (`out_dot_hat`, when the tangent pass ran); must run
    /// after [`Self::reverse_cotangent`] when the cotangent pass ran. Accumulates the
    /// parameter gradient into `grad` (same layout as the parameters) and writes the adjoints
    /// of the input (`x_hat`) and of the input tangent (`x_dot_hat`, when the tangent pass ran).
    pub(crate) fn reverse(
        &mut self,
        layout: &MlpLayout,
        params: &[T],
        out_hat: &[T],
        out_dot_hat: &[T],
        mut grad: Grad<'_, T>,
        x_hat: &mut [T],
        x_dot_hat: &mut [T],
    ) {
        let n = self.n;
        let layers = layout.layers();
        let nb = self.fwd_block() + 1;
        let tf = self.tf_block();
        let ntf = 1 + self.passes.tangent as usize;
        let fwd = self.fwd_block();
        {
            let no = layout.output();
            let top = &mut self.left[layers - 1];
            top[fwd * no * n..(fwd + 1) * no * n].copy_from_slice(out_hat);
            if self.passes.tangent {
                top[tf * no * n..(tf + 1) * no * n].copy_from_slice(out_dot_hat);
            }
        }
        for l in (0..layers).rev() {
            let (ni, no) = (layout.sizes[l], layout.sizes[l + 1]);
            let w = &params[layout.weight_offset(l)..][..ni * no];
            // Adjoints of this layer's inputs: [adot_hat | a_hat] = W^T [zdot_hat | z_hat].
            {
                let src = &self.left[l][tf * no * n..(tf + ntf) * no * n];
                let tmp = &mut self.tmp[..ni * ntf * n];
                gemm(tmp, ni, ntf * n, false, w, no, ni, Op::T, src, no, ntf * n, Op::N);
            }
            // Weight and bias gradients of this layer.
            match grad.reborrow() {
                Grad::Sum(grad) => {
                    let gw = &mut grad[layout.weight_offset(l)..][..ni * no];
                    gemm(
                        gw,
                        no,
                        ni,
                        true,
                        &self.left[l],
                        no,
                        nb * n,
                        Op::N,
                        &self.right[l],
                        ni,
                        nb * n,
                        Op::T,
                    );
                    let gb = &mut grad[layout.bias_offset(l)..][..no];
                    row_sums(gb, &self.left[l][fwd * no * n..(fwd + 1) * no * n], no);
                }
                Grad::PerSample(grad) => {
                    per_sample_outer(
                        grad,
                        n,
                        nb,
                        fwd,
                        &self.left[l],
                        &self.right[l],
                        no,
                        ni,
                        layout.weight_offset(l),
                        layout.bias_offset(l),
                    );
                }
            }
            let tmp = &self.tmp[..ni * ntf * n];
            let (adot_hat, a_hat) = tmp.split_at((ntf - 1) * ni * n);
            if l == 0 {
                x_hat.copy_from_slice(a_hat);
                if self.passes.tangent {
                    x_dot_hat.copy_from_slice(adot_hat);
                }
            } else {
                let right = &self.right[l];
                let a = &right[fwd * ni * n..(fwd + 1) * ni * n];
                let adot: &[T] =
                    if self.passes.tangent { &right[tf * ni * n..(tf + 1) * ni * n] } else { &[] };
                let extra: &[T] = &self.extra[l - 1];
                let below = &mut self.left[l - 1];
                let (head, z_hat) = below.split_at_mut(fwd * ni * n);
                let zdot_hat: &mut [T] = if self.passes.tangent { &mut head[tf * ni * n..] } else { &mut [] };
                reverse_hidden(zdot_hat, z_hat, a, adot, extra, adot_hat, a_hat);
            }
        }
    }
}

/// The per-sample weight and bias gradients of one layer: for sample `s`,
/// `W_hat_s += sum_b left[:, b n + s] right[:, b n + s]^T` and `b_hat_s += left[:, fwd n + s]`.
#[allow(clippy::too_many_arguments)]
fn per_sample_outer<T: Scalar>(
    grad: &mut [T],
    n: usize,
    blocks: usize,
    fwd: usize,
    left: &[T],
    right: &[T],
    no: usize,
    ni: usize,
    w_offset: usize,
    b_offset: usize,
) {
    let p = grad.len() / n;
    for s in 0..n {
        let gs = &mut grad[s * p..(s + 1) * p];
        for b in 0..blocks {
            let lc = &left[(b * n + s) * no..][..no];
            let rc = &right[(b * n + s) * ni..][..ni];
            let gw = &mut gs[w_offset..w_offset + ni * no];
            for (col, &r) in gw.chunks_exact_mut(no).zip(rc) {
                for (g, &l) in col.iter_mut().zip(lc) {
                    *g += l * r;
                }
            }
        }
        let lc = &left[(fwd * n + s) * no..][..no];
        for (g, &l) in gs[b_offset..b_offset + no].iter_mut().zip(lc) {
            *g += l;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn net() -> (MlpLayout, Vec<f64>) {
        let layout = MlpLayout { sizes: vec![4, 7, 5, 3], offset: 0 };
        let mut p = vec![0.0; layout.num_params()];
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        layout.initialize(&mut p, 1.0, None, &mut rng);
        for v in p.iter_mut() {
            *v += 0.1 * (rng.random::<f64>() - 0.5);
        }
        (layout, p)
    }

    /// Scalar objective of all three passes: <c1, o> + <c2, o_dot> + <c3, x_bar(o_bar)>.
    fn objective(layout: &MlpLayout, p: &[f64], x: &[f64], xd: &[f64], ob: &[f64], c: &[f64]) -> f64 {
        let mut acts = SingleActs::default();
        let mut o = vec![0.0; 3];
        let mut od = vec![0.0; 3];
        let mut xb = vec![0.0; 4];
        layout.forward_single(p, x, &mut acts, &mut o);
        layout.tangent_single(p, &mut acts, xd, &mut od);
        layout.cotangent_single(p, &mut acts, ob, &mut xb);
        (0..3).map(|i| c[i] * o[i] + c[3 + i] * od[i]).sum::<f64>()
            + (0..4).map(|i| c[6 + i] * xb[i]).sum::<f64>()
    }

    #[test]
    fn batched_passes_match_single_and_reverse_matches_finite_differences() {
        let (layout, p) = net();
        let n = 3;
        let passes = Passes { cotangent: true, tangent: true };
        let mut tape = Tape::<f64>::new(&layout, n, passes);
        let x: Vec<f64> = (0..4 * n).map(|i| (i as f64 * 0.7).sin()).collect();
        let xd: Vec<f64> = (0..4 * n).map(|i| (i as f64 * 0.3).cos()).collect();
        let ob: Vec<f64> = (0..3 * n).map(|i| (i as f64 * 0.9).sin()).collect();
        let c: Vec<f64> = (0..10).map(|i| 0.5 + (i as f64).cos()).collect();
        tape.input_mut(&layout).copy_from_slice(&x);
        tape.input_dot_mut(&layout).copy_from_slice(&xd);
        tape.forward(&layout, &p);
        tape.cotangent(&layout, &p, &ob);
        // Single-sample agreement.
        for s in 0..n {
            let mut acts = SingleActs::default();
            let mut o = vec![0.0; 3];
            let mut od = vec![0.0; 3];
            let mut xb = vec![0.0; 4];
            layout.forward_single(&p, &x[4 * s..4 * s + 4], &mut acts, &mut o);
            layout.tangent_single(&p, &mut acts, &xd[4 * s..4 * s + 4], &mut od);
            layout.cotangent_single(&p, &mut acts, &ob[3 * s..3 * s + 3], &mut xb);
            for i in 0..3 {
                assert!((o[i] - tape.out[3 * s + i]).abs() < 1e-14);
                assert!((od[i] - tape.out_dot[3 * s + i]).abs() < 1e-14);
            }
            for i in 0..4 {
                assert!((xb[i] - tape.x_bar[4 * s + i]).abs() < 1e-14);
            }
        }
        // Reverse with adjoints c (same for every sample).
        let xbh: Vec<f64> = (0..4 * n).map(|i| c[6 + i % 4]).collect();
        let oh: Vec<f64> = (0..3 * n).map(|i| c[i % 3]).collect();
        let odh: Vec<f64> = (0..3 * n).map(|i| c[3 + i % 3]).collect();
        let mut obh = vec![0.0; 3 * n];
        tape.reverse_cotangent(&layout, &p, &xbh, &mut obh);
        let mut grad = vec![0.0; layout.num_params()];
        let mut xh = vec![0.0; 4 * n];
        let mut xdh = vec![0.0; 4 * n];
        tape.reverse(&layout, &p, &oh, &odh, Grad::Sum(&mut grad), &mut xh, &mut xdh);
        let total = |p: &[f64], x: &[f64], xd: &[f64], ob: &[f64]| -> f64 {
            (0..n)
                .map(|s| objective(&layout, p, &x[4 * s..][..4], &xd[4 * s..][..4], &ob[3 * s..][..3], &c))
                .sum()
        };
        let h = 1e-6;
        for k in 0..layout.num_params() {
            let mut pp = p.clone();
            pp[k] += h;
            let fp = total(&pp, &x, &xd, &ob);
            pp[k] -= 2.0 * h;
            let fm = total(&pp, &x, &xd, &ob);
            let fd = (fp - fm) / (2.0 * h);
            assert!((fd - grad[k]).abs() < 1e-7 * (1.0 + fd.abs()), "param {k}: fd {fd} vs {}", grad[k]);
        }
        for (v, name, adj) in [(0, "x", &xh), (1, "x_dot", &xdh), (2, "o_bar", &obh)] {
            let len = adj.len();
            for k in 0..len {
                let mut vs = [x.clone(), xd.clone(), ob.clone()];
                vs[v][k] += h;
                let fp = total(&p, &vs[0], &vs[1], &vs[2]);
                vs[v][k] -= 2.0 * h;
                let fm = total(&p, &vs[0], &vs[1], &vs[2]);
                let fd = (fp - fm) / (2.0 * h);
                assert!((fd - adj[k]).abs() < 1e-7 * (1.0 + fd.abs()), "{name} {k}: fd {fd} vs {}", adj[k]);
            }
        }
    }
}
