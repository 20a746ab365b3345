//! The batched training engine of section 3.1: the rate of eqs. (Ham_sys_pf_nlin) +
//! (hamiltonian_zetadot) for a batch of states with the learned model, its exact reverse
//! (vector-Jacobian products in the state and the parameters), RK4 rollouts of the windows,
//! the loss `c = c_p + c_R + c_zeta` with `c_R = |log(R_pred R^T)^vee|^2` summed over the N
//! steps of every window, and its parameter gradient by back-propagation through RK4 or by the
//! adjoint method (a reverse-time ODE, as the paper describes).
//!
//! States are `y = [q (12), zeta (6)]`, stored column by column (`18 x n`). The networks run
//! in the scalar type `T` (f64 or f32); the rigid-body algebra between them runs in f64.

use nalgebra::{Matrix3, Vector3};

use crate::kernels::Scalar;
use crate::mlp::{Grad, Passes, Tape};
use crate::neural::{
    BHead, Heads, MassHead, NET_INPUT, PotHead, TRIL, lower_adjoint, lower_from, psd_block, rows_of,
    spd_inverse,
};

/// State width: `q` (12) and `zeta` (6).
pub(crate) const Y: usize = 18;

/// How the parameter gradient is computed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GradientMethod {
    /// Reverse-mode differentiation through the RK4 steps (exact gradient of the discrete
    /// loss).
    #[default]
    Backprop,
    /// The adjoint method: a reverse-time ODE for the adjoint state and the parameter
    /// gradient, re-integrating the state backwards from each sample (gradient of the
    /// continuous loss, exact as the step shrinks).
    Adjoint,
}

/// Per-sample quantities of one rate evaluation kept for its reverse.
#[derive(Clone, Debug, Default)]
struct Glue {
    a: [Matrix3<f64>; 2],
    a_inv: [Matrix3<f64>; 2],
    l: [Matrix3<f64>; 2],
    ldot: [Matrix3<f64>; 2],
    adot: [Matrix3<f64>; 2],
    p: [Vector3<f64>; 2],
    pdot: [Vector3<f64>; 2],
    g_r: [Vector3<f64>; 3],
    g_p: Vector3<f64>,
    // Adjoints carried between the phases of the reverse.
    p_hat: [Vector3<f64>; 2],
    a_hat: [Matrix3<f64>; 2],
    l_hat: [Matrix3<f64>; 2],
    q_hat: [f64; 12],
    z_hat: [f64; 6],
}

/// One rate evaluation of a batch: the network tapes and the per-sample algebra.
#[derive(Clone, Debug)]
pub(crate) struct StageTape<T> {
    n: usize,
    mass: [Option<Tape<T>>; 2],
    pot: Option<Tape<T>>,
    b: Option<Tape<T>>,
    glue: Vec<Glue>,
    y: Vec<f64>,
}

/// Scratch storage for the reverse of one evaluation (shared across evaluations).
#[derive(Clone, Debug)]
pub(crate) struct Scratch<T> {
    xbar_hat: Vec<T>,
    obar_hat: [Vec<T>; 2],
    out_hat: Vec<T>,
    out_dot_hat: [Vec<T>; 2],
    x_hat: Vec<T>,
    x_dot_hat: [Vec<T>; 2],
    b_hat: Vec<T>,
}

impl<T: Scalar> Scratch<T> {
    pub(crate) fn new(heads: &Heads, n: usize) -> Self {
        let bw = 6 * heads.inputs * n;
        Self {
            xbar_hat: vec![T::ZERO; NET_INPUT * n],
            obar_hat: [vec![T::ZERO; 6 * n], vec![T::ZERO; 6 * n]],
            out_hat: vec![T::ZERO; 6 * n],
            out_dot_hat: [vec![T::ZERO; 6 * n], vec![T::ZERO; 6 * n]],
            x_hat: vec![T::ZERO; NET_INPUT * n],
            x_dot_hat: [vec![T::ZERO; NET_INPUT * n], vec![T::ZERO; NET_INPUT * n]],
            b_hat: vec![T::ZERO; bw],
        }
    }
}

impl<T: Scalar> StageTape<T> {
    pub(crate) fn new(heads: &Heads, n: usize) -> Self {
        let mass_tape = |h: &MassHead| match h {
            MassHead::Learned { net, .. } => {
                Some(Tape::new(net, n, Passes { cotangent: true, tangent: true }))
            }
            MassHead::Known { .. } => None,
        };
        Self {
            n,
            mass: [mass_tape(&heads.mass[0]), mass_tape(&heads.mass[1])],
            pot: match &heads.pot {
                PotHead::Learned { net, .. } => {
                    Some(Tape::new(net, n, Passes { cotangent: true, tangent: false }))
                }
                PotHead::Linear { .. } => None,
            },
            b: match &heads.b {
                BHead::Learned { net, .. } => {
                    Some(Tape::new(net, n, Passes { cotangent: false, tangent: false }))
                }
                BHead::Known(_) => None,
            },
            glue: vec![Glue::default(); n],
            y: vec![0.0; Y * n],
        }
    }
}

#[inline]
fn v3(s: &[f64]) -> Vector3<f64> {
    Vector3::new(s[0], s[1], s[2])
}

#[inline]
fn rot_of(q: &[f64]) -> Matrix3<f64> {
    Matrix3::new(q[3], q[4], q[5], q[6], q[7], q[8], q[9], q[10], q[11])
}

/// The rate `y' = f(y)` of a batch for the learned model (eqs. Ham_sys_pf_nlin +
/// hamiltonian_zetadot), keeping in `tape` what [`stage_reverse`] needs.
/// `u` is `inputs x n`, `y` and `k` are `18 x n`.
pub(crate) fn stage_forward<T: Scalar>(
    heads: &Heads,
    params: &[T],
    params64: &[f64],
    tape: &mut StageTape<T>,
    y: &[f64],
    u: &[f64],
    k: &mut [f64],
) {
    let n = tape.n;
    let m = heads.inputs;
    tape.y.copy_from_slice(&y[..Y * n]);
    // Network inputs: r, and for the mass networks the tangent r_i' = r_i x w.
    for b in 0..2 {
        if let (Some(t), MassHead::Learned { net, .. }) = (&mut tape.mass[b], &heads.mass[b]) {
            let x = t.input_mut(net);
            for s in 0..n {
                for j in 0..NET_INPUT {
                    x[NET_INPUT * s + j] = T::from_f64(y[Y * s + 3 + j]);
                }
            }
            let xd = t.input_dot_mut(net);
            for s in 0..n {
                let ys = &y[Y * s..];
                let w = v3(&ys[15..18]);
                let rows = rows_of(ys);
                for i in 0..3 {
                    let rd = rows[i].cross(&w);
                    for j in 0..3 {
                        xd[NET_INPUT * s + 3 * i + j] = T::from_f64(rd[j]);
                    }
                }
            }
            t.forward(net, params);
        }
    }
    if let (Some(t), PotHead::Learned { net, .. }) = (&mut tape.pot, &heads.pot) {
        let x = t.input_mut(net);
        for s in 0..n {
            for j in 0..NET_INPUT {
                x[NET_INPUT * s + j] = T::from_f64(y[Y * s + 3 + j]);
            }
        }
        t.forward(net, params);
        let ones = vec![T::ONE; n];
        t.cotangent(net, params, &ones);
    }
    if let (Some(t), BHead::Learned { net, .. }) = (&mut tape.b, &heads.b) {
        let x = t.input_mut(net);
        for s in 0..n {
            for j in 0..NET_INPUT {
                x[NET_INPUT * s + j] = T::from_f64(y[Y * s + 3 + j]);
            }
        }
        t.forward(net, params);
    }
    // Phase A: mass blocks, momenta, and the cotangent seeds dT/dL = s p (L^T p)^T.
    for b in 0..2 {
        match &heads.mass[b] {
            MassHead::Known { a, a_inv } => {
                for s in 0..n {
                    let g = &mut tape.glue[s];
                    g.a[b] = *a;
                    g.a_inv[b] = *a_inv;
                    g.p[b] = a_inv * v3(&y[Y * s + 12 + 3 * b..]);
                    g.adot[b] = Matrix3::zeros();
                }
            }
            MassHead::Learned { net, scale, eps } => {
                let Some(t) = &mut tape.mass[b] else { continue };
                let mut seed = vec![T::ZERO; 6 * n];
                for s in 0..n {
                    let mut o = [0.0; 6];
                    for kk in 0..6 {
                        o[kk] = t.out[6 * s + kk].to_f64();
                    }
                    let g = &mut tape.glue[s];
                    g.l[b] = lower_from(&o);
                    g.a[b] = psd_block(&g.l[b], *scale, *eps);
                    g.a_inv[b] = spd_inverse(&g.a[b]);
                    g.p[b] = g.a_inv[b] * v3(&y[Y * s + 12 + 3 * b..]);
                    let gl = g.p[b] * (g.l[b].transpose() * g.p[b]).transpose() * *scale;
                    let mut ob = [0.0; 6];
                    lower_adjoint(&gl, &mut ob);
                    for kk in 0..6 {
                        seed[6 * s + kk] = T::from_f64(ob[kk]);
                    }
                }
                t.cotangent(net, params, &seed);
            }
        }
    }
    // Phase B: p', zeta', q'.
    for s in 0..n {
        let ys = &y[Y * s..Y * (s + 1)];
        let us = &u[m * s..m * (s + 1)];
        let g = &mut tape.glue[s];
        let rows = rows_of(ys);
        let r = rot_of(ys);
        let v = v3(&ys[12..15]);
        let w = v3(&ys[15..18]);
        let mut g_r = [Vector3::zeros(); 3];
        for b in 0..2 {
            if let (Some(t), MassHead::Learned { scale, .. }) = (&tape.mass[b], &heads.mass[b]) {
                for i in 0..3 {
                    for j in 0..3 {
                        g_r[i][j] += t.x_bar[NET_INPUT * s + 3 * i + j].to_f64();
                    }
                }
                let mut od = [0.0; 6];
                for kk in 0..6 {
                    od[kk] = t.out_dot[6 * s + kk].to_f64();
                }
                g.ldot[b] = lower_from(&od);
                g.adot[b] = (g.ldot[b] * g.l[b].transpose() + g.l[b] * g.ldot[b].transpose()) * *scale;
            }
        }
        let g_p = match &heads.pot {
            PotHead::Linear { grad_p } => *grad_p,
            PotHead::Learned { w_offset, scale, .. } => {
                if let Some(t) = &tape.pot {
                    for i in 0..3 {
                        for j in 0..3 {
                            g_r[i][j] += scale * t.x_bar[NET_INPUT * s + 3 * i + j].to_f64();
                        }
                    }
                }
                v3(&params64[*w_offset..])
            }
        };
        let mut f = [0.0; 6];
        match (&heads.b, &tape.b) {
            (BHead::Learned { entry_scale, .. }, Some(t)) => {
                for j in 0..m {
                    for i in 0..6 {
                        f[i] += entry_scale[i + 6 * j] * t.out[6 * m * s + i + 6 * j].to_f64() * us[j];
                    }
                }
            }
            (BHead::Known(bm), _) => {
                for j in 0..m {
                    for i in 0..6 {
                        f[i] += bm[i + 6 * j] * us[j];
                    }
                }
            }
            _ => {}
        }
        let (pv, pw) = (g.p[0], g.p[1]);
        let mut ang = Vector3::zeros();
        for i in 0..3 {
            ang += g_r[i].cross(&rows[i]);
        }
        let pdot_v = pv.cross(&w) - r.transpose() * g_p + v3(&f[0..3]);
        let pdot_w = pv.cross(&v) + pw.cross(&w) - ang + v3(&f[3..6]);
        g.pdot = [pdot_v, pdot_w];
        g.g_r = g_r;
        g.g_p = g_p;
        let ks = &mut k[Y * s..Y * (s + 1)];
        let pos_dot = r * v;
        ks[0..3].copy_from_slice(pos_dot.as_slice());
        for i in 0..3 {
            let rd = rows[i].cross(&w);
            ks[3 + 3 * i..6 + 3 * i].copy_from_slice(rd.as_slice());
        }
        for b in 0..2 {
            let zd = g.adot[b] * g.p[b] + g.a[b] * g.pdot[b];
            ks[12 + 3 * b..15 + 3 * b].copy_from_slice(zd.as_slice());
        }
    }
}

/// The reverse of [`stage_forward`]: for adjoints `k_hat` of the rate, writes
/// `(df/dy)^T k_hat` into `y_hat` and adds `(df/dtheta)^T k_hat` to `grad` (layout of the
/// parameters).
pub(crate) fn stage_reverse<T: Scalar>(
    heads: &Heads,
    params: &[T],
    tape: &mut StageTape<T>,
    u: &[f64],
    k_hat: &[f64],
    y_hat: &mut [f64],
    mut grad: Grad<'_, T>,
    sc: &mut Scratch<T>,
) {
    let n = tape.n;
    let m = heads.inputs;
    let y = &tape.y;
    // Reverse of phase B.
    for s in 0..n {
        let ys = &y[Y * s..Y * (s + 1)];
        let kh = &k_hat[Y * s..Y * (s + 1)];
        let us = &u[m * s..m * (s + 1)];
        let g = &mut tape.glue[s];
        let rows = rows_of(ys);
        let r = rot_of(ys);
        let v = v3(&ys[12..15]);
        let w = v3(&ys[15..18]);
        let mut r_hat = Matrix3::zeros();
        let mut rows_hat = [Vector3::zeros(); 3];
        let mut v_hat = Vector3::zeros();
        let mut w_hat = Vector3::zeros();
        let mut pdot_hat = [Vector3::zeros(); 2];
        for b in 0..2 {
            let zh = v3(&kh[12 + 3 * b..]);
            let adot_hat = zh * g.p[b].transpose();
            g.p_hat[b] = g.adot[b] * zh;
            g.a_hat[b] = zh * g.pdot[b].transpose();
            pdot_hat[b] = g.a[b] * zh;
            g.l_hat[b] = Matrix3::zeros();
            if let MassHead::Learned { scale, .. } = &heads.mass[b] {
                let sym = (adot_hat + adot_hat.transpose()) * *scale;
                let ldot_hat = sym * g.l[b];
                g.l_hat[b] = sym * g.ldot[b];
                let mut od = [0.0; 6];
                lower_adjoint(&ldot_hat, &mut od);
                for kk in 0..6 {
                    sc.out_dot_hat[b][6 * s + kk] = T::from_f64(od[kk]);
                }
            }
        }
        let (pv, pw) = (g.p[0], g.p[1]);
        // p_w' = p_v x v + p_w x w - sum g_i x r_i + F_w.
        let ph = pdot_hat[1];
        g.p_hat[0] += v.cross(&ph);
        v_hat += ph.cross(&pv);
        g.p_hat[1] += w.cross(&ph);
        w_hat += ph.cross(&pw);
        let mut g_r_hat = [Vector3::zeros(); 3];
        for i in 0..3 {
            g_r_hat[i] = -rows[i].cross(&ph);
            rows_hat[i] -= ph.cross(&g.g_r[i]);
        }
        // p_v' = p_v x w - R^T g_p + F_v.
        let pvh = pdot_hat[0];
        g.p_hat[0] += w.cross(&pvh);
        w_hat += pvh.cross(&pv);
        let g_p_hat = -(r * pvh);
        r_hat -= g.g_p * pvh.transpose();
        let f_hat = [pvh[0], pvh[1], pvh[2], ph[0], ph[1], ph[2]];
        if let BHead::Learned { entry_scale, .. } = &heads.b {
            for j in 0..m {
                for i in 0..6 {
                    sc.b_hat[6 * m * s + i + 6 * j] = T::from_f64(entry_scale[i + 6 * j] * f_hat[i] * us[j]);
                }
            }
        }
        if let PotHead::Learned { w_offset, .. } = &heads.pot {
            for i in 0..3 {
                grad.add(s, n, w_offset + i, T::from_f64(g_p_hat[i]));
            }
        }
        for i in 0..3 {
            for j in 0..3 {
                sc.xbar_hat[NET_INPUT * s + 3 * i + j] = T::from_f64(g_r_hat[i][j]);
            }
        }
        // q' = [R v, r_i x w].
        let qp = v3(&kh[0..3]);
        r_hat += qp * v.transpose();
        v_hat += r.transpose() * qp;
        for i in 0..3 {
            let qr = v3(&kh[3 + 3 * i..]);
            rows_hat[i] += w.cross(&qr);
            w_hat += qr.cross(&rows[i]);
        }
        let mut qh = [0.0; 12];
        for i in 0..3 {
            for j in 0..3 {
                qh[3 + 3 * i + j] = r_hat[(i, j)] + rows_hat[i][j];
            }
        }
        g.q_hat = qh;
        g.z_hat = [v_hat[0], v_hat[1], v_hat[2], w_hat[0], w_hat[1], w_hat[2]];
    }
    // Reverse of the cotangent passes: adjoints of the seeds.
    for b in 0..2 {
        if let (Some(t), MassHead::Learned { net, .. }) = (&mut tape.mass[b], &heads.mass[b]) {
            t.reverse_cotangent(net, params, &sc.xbar_hat, &mut sc.obar_hat[b]);
        }
    }
    if let (Some(t), PotHead::Learned { net, scale, .. }) = (&mut tape.pot, &heads.pot) {
        let xb: Vec<T> = sc.xbar_hat.iter().map(|x| T::from_f64(x.to_f64() * scale)).collect();
        let mut discard = vec![T::ZERO; n];
        t.reverse_cotangent(net, params, &xb, &mut discard);
    }
    // Reverse of phase A, then of the mass networks' forward and tangent passes.
    for b in 0..2 {
        match &heads.mass[b] {
            MassHead::Known { .. } => {
                for s in 0..n {
                    let g = &mut tape.glue[s];
                    let zb = g.a_inv[b] * g.p_hat[b];
                    for i in 0..3 {
                        g.z_hat[3 * b + i] += zb[i];
                    }
                }
            }
            MassHead::Learned { net, scale, .. } => {
                let scale = *scale;
                for s in 0..n {
                    let g = &mut tape.glue[s];
                    let mut gh = Matrix3::zeros();
                    for (kk, &(i, j)) in TRIL.iter().enumerate() {
                        gh[(i, j)] = sc.obar_hat[b][6 * s + kk].to_f64();
                    }
                    let p = g.p[b];
                    let l = g.l[b];
                    g.l_hat[b] += p * p.transpose() * gh * scale;
                    g.p_hat[b] += (gh * (l.transpose() * p) + l * (gh.transpose() * p)) * scale;
                    let zb = g.a_inv[b] * g.p_hat[b];
                    g.a_hat[b] -= zb * p.transpose();
                    for i in 0..3 {
                        g.z_hat[3 * b + i] += zb[i];
                    }
                    let ah = g.a_hat[b];
                    g.l_hat[b] += (ah + ah.transpose()) * l * scale;
                    let mut oh = [0.0; 6];
                    lower_adjoint(&g.l_hat[b], &mut oh);
                    for kk in 0..6 {
                        sc.out_hat[6 * s + kk] = T::from_f64(oh[kk]);
                    }
                }
                if let Some(t) = &mut tape.mass[b] {
                    t.reverse(
                        net,
                        params,
                        &sc.out_hat,
                        &sc.out_dot_hat[b],
                        grad.reborrow(),
                        &mut sc.x_hat,
                        &mut sc.x_dot_hat[b],
                    );
                }
                for s in 0..n {
                    for j in 0..NET_INPUT {
                        tape.glue[s].q_hat[3 + j] += sc.x_hat[NET_INPUT * s + j].to_f64();
                    }
                }
            }
        }
    }
    if let (Some(t), PotHead::Learned { net, .. }) = (&mut tape.pot, &heads.pot) {
        let zero = vec![T::ZERO; n];
        let mut xdh: [T; 0] = [];
        t.reverse(net, params, &zero, &[], grad.reborrow(), &mut sc.x_hat, &mut xdh);
        for s in 0..n {
            for j in 0..NET_INPUT {
                tape.glue[s].q_hat[3 + j] += sc.x_hat[NET_INPUT * s + j].to_f64();
            }
        }
    }
    if let (Some(t), BHead::Learned { net, .. }) = (&mut tape.b, &heads.b) {
        let mut xdh: [T; 0] = [];
        t.reverse(net, params, &sc.b_hat, &[], grad.reborrow(), &mut sc.x_hat, &mut xdh);
        for s in 0..n {
            for j in 0..NET_INPUT {
                tape.glue[s].q_hat[3 + j] += sc.x_hat[NET_INPUT * s + j].to_f64();
            }
        }
    }
    // Reverse of the tangent seeds r_i' = r_i x w, and output.
    for s in 0..n {
        let ys = &y[Y * s..Y * (s + 1)];
        let rows = rows_of(ys);
        let w = v3(&ys[15..18]);
        let g = &mut tape.glue[s];
        let mut w_hat = Vector3::zeros();
        for b in 0..2 {
            if matches!(heads.mass[b], MassHead::Learned { .. }) {
                for i in 0..3 {
                    let rdh = Vector3::new(
                        sc.x_dot_hat[b][NET_INPUT * s + 3 * i].to_f64(),
                        sc.x_dot_hat[b][NET_INPUT * s + 3 * i + 1].to_f64(),
                        sc.x_dot_hat[b][NET_INPUT * s + 3 * i + 2].to_f64(),
                    );
                    let rh = w.cross(&rdh);
                    for j in 0..3 {
                        g.q_hat[3 + 3 * i + j] += rh[j];
                    }
                    w_hat += rdh.cross(&rows[i]);
                }
            }
        }
        for i in 0..3 {
            g.z_hat[3 + i] += w_hat[i];
        }
        let out = &mut y_hat[Y * s..Y * (s + 1)];
        out[..12].copy_from_slice(&g.q_hat);
        out[12..].copy_from_slice(&g.z_hat);
    }
}

/// The rotation loss `c_R = |log(R_pred R^T)^vee|^2 = theta^2` and its gradient in `R_pred`.
/// For `X = R_pred R^T` (not exactly a rotation under RK4), `theta = atan2(|vee X|, (tr X - 1)/2)`
/// as in [`hamnav_lie::so3_log`].
pub(crate) fn rotation_loss(r_pred: &Matrix3<f64>, r: &Matrix3<f64>) -> (f64, Matrix3<f64>) {
    let RotationAngle { v, c, s, theta, kappa, denom } = RotationAngle::new(r_pred, r);
    let gx = (hamnav_lie::hat(&v) * (c * kappa) - Matrix3::identity() * (theta * s)) / denom;
    (theta * theta, gx * r)
}

/// The angle of `X = R_pred R^T` and the quantities its derivatives share: `v = vee(X)`,
/// `c = (tr X - 1) / 2`, `s = |v|`, `theta = atan2(s, c)`, `kappa = theta / s` (`1 / c` at
/// `s = 0`) and `denom = s^2 + c^2`.
struct RotationAngle {
    v: Vector3<f64>,
    c: f64,
    s: f64,
    theta: f64,
    kappa: f64,
    denom: f64,
}

impl RotationAngle {
    #[inline]
    fn new(r_pred: &Matrix3<f64>, r: &Matrix3<f64>) -> Self {
        let x = r_pred * r.transpose();
        let v = hamnav_lie::vee(&x);
        let c = (x.trace() - 1.0) * 0.5;
        let s = v.norm();
        let theta = s.atan2(c);
        let kappa = if s > 1e-150 { theta / s } else { 1.0 / c };
        Self { v, c, s, theta, kappa, denom: s * s + c * c }
    }
}

/// The rotation residual `phi = log(R_pred R^T)^vee` (so that `c_R = |phi|^2`, the same
/// `theta` as [`rotation_loss`]) and the gradient of each component in `R_pred`.
///
/// With `v = vee(X)`, `c = (tr X - 1) / 2`, `s = |v|`, `theta = atan2(s, c)` and
/// `kappa = theta / s`: `phi = kappa v` and
/// `d phi_k = kappa dv_k + v_k (beta v.dv - dc / (s^2 + c^2))` with
/// `beta = c / (s^2 (s^2 + c^2)) - theta / s^3` (a series for small `s`, where the two terms
/// cancel: `beta = -2/(3 c^3) + 4 s^2/(5 c^5) + O(s^4)`).
pub(crate) fn rotation_residual(
    r_pred: &Matrix3<f64>,
    r: &Matrix3<f64>,
) -> (Vector3<f64>, [Matrix3<f64>; 3]) {
    let RotationAngle { v, c, s, theta, kappa, denom } = RotationAngle::new(r_pred, r);
    let beta = if s < 1e-3 && c > 0.0 {
        let c2 = c * c;
        -2.0 / (3.0 * c2 * c) + 4.0 * s * s / (5.0 * c2 * c2 * c)
    } else {
        c / (s * s * denom) - theta / (s * s * s)
    };
    let mut grads = [Matrix3::zeros(); 3];
    for (k, g) in grads.iter_mut().enumerate() {
        let mut a = v * (v[k] * beta);
        a[k] += kappa;
        let gx = (hamnav_lie::hat(&a) - Matrix3::identity() * (v[k] / denom)) * 0.5;
        *g = gx * r;
    }
    (v * kappa, grads)
}

/// Residuals per predicted sample: position (3), rotation log (3), velocity (6).
pub(crate) const RESIDUALS: usize = 12;

/// The residuals `r` (12) of one predicted sample against the data, with
/// `|r|^2 = c_p + c_R + c_zeta`, and their gradients in the predicted state (`12 x 18`, row
/// `k` at `seed[18 k..18 (k + 1)]`). Returns `|r|^2`.
pub(crate) fn sample_residuals(pred: &[f64], data: &[f64], r: &mut [f64], seed: &mut [f64]) -> f64 {
    seed[..RESIDUALS * Y].fill(0.0);
    for i in 0..3 {
        r[i] = pred[i] - data[i];
        seed[Y * i + i] = 1.0;
    }
    for i in 0..6 {
        r[6 + i] = pred[12 + i] - data[12 + i];
        seed[Y * (6 + i) + 12 + i] = 1.0;
    }
    let (phi, grads) = rotation_residual(&rot_of(pred), &rot_of(data));
    for k in 0..3 {
        r[3 + k] = phi[k];
        for i in 0..3 {
            for j in 0..3 {
                seed[Y * (3 + k) + 3 + 3 * i + j] = grads[k][(i, j)];
            }
        }
    }
    r[..RESIDUALS].iter().map(|x| x * x).sum()
}

/// The loss of one predicted sample against the data: `c_p + c_R + c_zeta`, and its
/// gradient in the predicted state.
pub(crate) fn sample_loss(pred: &[f64], data: &[f64], grad: &mut [f64]) -> f64 {
    let mut c = 0.0;
    for i in 0..3 {
        let d = pred[i] - data[i];
        c += d * d;
        grad[i] = 2.0 * d;
    }
    for i in 12..18 {
        let d = pred[i] - data[i];
        c += d * d;
        grad[i] = 2.0 * d;
    }
    let (cr, gr) = rotation_loss(&rot_of(pred), &rot_of(data));
    for i in 0..3 {
        for j in 0..3 {
            grad[3 + 3 * i + j] = gr[(i, j)];
        }
    }
    c + cr
}

/// A batch of windows in the engine's layout.
#[derive(Clone, Debug)]
pub(crate) struct Batch {
    pub n: usize,
    pub steps: usize,
    /// Sample intervals `(steps x n)`: `dt[step * n + s]`.
    pub dt: Vec<f64>,
    /// Data states `((steps + 1) x 18 x n)`: sample `k` of window `s` at `(k * n + s) * 18`.
    pub data: Vec<f64>,
    /// Controls `(inputs x n)`.
    pub u: Vec<f64>,
}

impl Batch {
    fn state(&self, k: usize) -> &[f64] {
        &self.data[k * self.n * Y..(k + 1) * self.n * Y]
    }
}

/// The workspace of one batch: stage tapes for every RK4 stage, reused across iterations.
#[derive(Clone, Debug)]
pub(crate) struct Workspace<T> {
    tapes: Vec<StageTape<T>>,
    scratch: Scratch<T>,
    y: Vec<f64>,
    stage_y: Vec<f64>,
    k: [Vec<f64>; 4],
    kh: [Vec<f64>; 4],
    yh: Vec<f64>,
    tmp: Vec<f64>,
    dloss: Vec<f64>,
    /// The parameter gradient of the last [`loss_and_gradient`].
    pub grad: Vec<T>,
    /// Per-sample parameter gradients (`params x n`), allocated by the first
    /// [`gauss_newton_products`].
    grad_ps: Vec<T>,
    /// Residuals `(steps x n x 12)` and their gradients in the predicted state
    /// `(steps x n x 12 x 18)` of the last [`gauss_newton_products`].
    res: Vec<f64>,
    res_seed: Vec<f64>,
}

impl<T: Scalar> Workspace<T> {
    /// Storage for `batch` with `substeps` RK4 steps per sample interval; `keep_tapes`
    /// keeps every stage's tape (back-propagation) instead of four (adjoint, loss only).
    pub(crate) fn new(heads: &Heads, batch: &Batch, substeps: usize, keep_tapes: bool) -> Self {
        let n = batch.n;
        let count = if keep_tapes { 4 * substeps * batch.steps } else { 4 };
        Self {
            tapes: (0..count).map(|_| StageTape::new(heads, n)).collect(),
            scratch: Scratch::new(heads, n),
            y: vec![0.0; Y * n],
            stage_y: vec![0.0; Y * n],
            k: std::array::from_fn(|_| vec![0.0; Y * n]),
            kh: std::array::from_fn(|_| vec![0.0; Y * n]),
            yh: vec![0.0; Y * n],
            tmp: vec![0.0; Y * n],
            dloss: vec![0.0; Y * n * batch.steps],
            grad: vec![T::ZERO; heads.num_params],
            grad_ps: Vec::new(),
            res: Vec::new(),
            res_seed: Vec::new(),
        }
    }

    fn keeps_tapes(&self) -> usize {
        self.tapes.len()
    }
}

/// `out = y + c h k` column by column (per-sample step `h`).
fn axpy(out: &mut [f64], y: &[f64], k: &[f64], h: &[f64], c: f64) {
    for (s, hs) in h.iter().enumerate() {
        for i in 0..Y {
            let j = Y * s + i;
            out[j] = y[j] + c * hs * k[j];
        }
    }
}

/// Options of the rollout inside the loss.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LossOptions {
    pub substeps: usize,
    pub gradient: Option<GradientMethod>,
}

/// One RK4 step of size `h` (per sample) from `ws.y`, using tapes `base .. base + 4`.
fn rk4_step<T: Scalar>(
    heads: &Heads,
    params: &[T],
    params64: &[f64],
    ws: &mut Workspace<T>,
    u: &[f64],
    h: &[f64],
    base: usize,
) {
    let Workspace { tapes, y, stage_y, k, tmp, .. } = ws;
    stage_forward(heads, params, params64, &mut tapes[base], y, u, &mut k[0]);
    axpy(stage_y, y, &k[0], h, 0.5);
    stage_forward(heads, params, params64, &mut tapes[base + 1], stage_y, u, &mut k[1]);
    axpy(stage_y, y, &k[1], h, 0.5);
    stage_forward(heads, params, params64, &mut tapes[base + 2], stage_y, u, &mut k[2]);
    axpy(stage_y, y, &k[2], h, 1.0);
    stage_forward(heads, params, params64, &mut tapes[base + 3], stage_y, u, &mut k[3]);
    tmp.copy_from_slice(y);
    for (s, hs) in h.iter().enumerate() {
        for i in 0..Y {
            let j = Y * s + i;
            y[j] = tmp[j] + hs / 6.0 * (k[0][j] + 2.0 * k[1][j] + 2.0 * k[2][j] + k[3][j]);
        }
    }
}

/// Reverse of the RK4 step that used tapes `base .. base + 4`, for the adjoint `ws.yh` of its
/// result; leaves the adjoint of its start in `ws.yh`.
fn rk4_reverse<T: Scalar>(
    heads: &Heads,
    params: &[T],
    ws: &mut Workspace<T>,
    u: &[f64],
    h: &[f64],
    base: usize,
    per_sample: Option<usize>,
) {
    let Workspace { tapes, scratch, kh, yh, tmp, grad, grad_ps, .. } = ws;
    let n = h.len();
    for s in 0..n {
        for i in 0..Y {
            let j = Y * s + i;
            kh[0][j] = h[s] / 6.0 * yh[j];
            kh[1][j] = h[s] / 3.0 * yh[j];
            kh[2][j] = h[s] / 3.0 * yh[j];
            kh[3][j] = h[s] / 6.0 * yh[j];
        }
    }
    for stage in (0..4).rev() {
        let sink = match per_sample {
            // Block `c` of the per-sample gradients: `params x n` at `c params n`.
            Some(c) => {
                let len = grad.len() * n;
                Grad::PerSample(&mut grad_ps[c * len..(c + 1) * len])
            }
            None => Grad::Sum(&mut grad[..]),
        };
        stage_reverse(heads, params, &mut tapes[base + stage], u, &kh[stage], tmp, sink, scratch);
        for s in 0..n {
            let c = match stage {
                3 => h[s],
                2 | 1 => 0.5 * h[s],
                _ => 0.0,
            };
            for i in 0..Y {
                let j = Y * s + i;
                yh[j] += tmp[j];
                if stage > 0 {
                    kh[stage - 1][j] += c * tmp[j];
                }
            }
        }
    }
}

/// The loss of `batch` (sum over windows and steps) and, if asked, its parameter gradient in
/// `ws.grad` (zeroed first).
pub(crate) fn loss_and_gradient<T: Scalar>(
    heads: &Heads,
    params: &[T],
    params64: &[f64],
    batch: &Batch,
    ws: &mut Workspace<T>,
    opts: LossOptions,
) -> f64 {
    let n = batch.n;
    let sub = opts.substeps.max(1);
    let backprop = opts.gradient == Some(GradientMethod::Backprop);
    debug_assert!(!backprop || ws.keeps_tapes() >= 4 * sub * batch.steps);
    ws.grad.fill(T::ZERO);
    ws.y.copy_from_slice(batch.state(0));
    let mut h = vec![0.0; n];
    let mut loss = 0.0;
    let mut g = [0.0; Y];
    let mut finals: Vec<Vec<f64>> = Vec::new();
    for step in 0..batch.steps {
        for s in 0..n {
            h[s] = batch.dt[step * n + s] / sub as f64;
        }
        for i in 0..sub {
            let base = if backprop { 4 * (step * sub + i) } else { 0 };
            rk4_step(heads, params, params64, ws, &batch.u, &h, base);
        }
        let data = batch.state(step + 1);
        for s in 0..n {
            loss += sample_loss(&ws.y[Y * s..Y * (s + 1)], &data[Y * s..Y * (s + 1)], &mut g);
            ws.dloss[(step * n + s) * Y..(step * n + s + 1) * Y].copy_from_slice(&g);
        }
        if opts.gradient == Some(GradientMethod::Adjoint) {
            finals.push(ws.y.clone());
        }
    }
    match opts.gradient {
        None => {}
        Some(GradientMethod::Backprop) => {
            ws.yh.fill(0.0);
            for step in (0..batch.steps).rev() {
                for j in 0..Y * n {
                    ws.yh[j] += ws.dloss[step * n * Y + j];
                }
                for s in 0..n {
                    h[s] = batch.dt[step * n + s] / sub as f64;
                }
                for i in (0..sub).rev() {
                    rk4_reverse(heads, params, ws, &batch.u, &h, 4 * (step * sub + i), None);
                }
            }
        }
        Some(GradientMethod::Adjoint) => {
            // Augmented reverse-time ODE: y' = f(y), a' = -(df/dy)^T a, theta_hat' = -(df/dtheta)^T a,
            // integrated from t_N down to t_0 with the same RK4 steps; at every sample the state
            // is reset to the forward solution and the loss gradient is added to a.
            let mut a = vec![0.0; Y * n];
            let mut ya = vec![0.0; Y * n];
            let mut stage_y = vec![0.0; Y * n];
            let mut stage_a = vec![0.0; Y * n];
            let mut ky: [Vec<f64>; 4] = std::array::from_fn(|_| vec![0.0; Y * n]);
            let mut ka: [Vec<f64>; 4] = std::array::from_fn(|_| vec![0.0; Y * n]);
            let mut scaled = vec![0.0; Y * n];
            for step in (0..batch.steps).rev() {
                ya.copy_from_slice(&finals[step]);
                for j in 0..Y * n {
                    a[j] += ws.dloss[step * n * Y + j];
                }
                for s in 0..n {
                    h[s] = batch.dt[step * n + s] / sub as f64;
                }
                for _ in 0..sub {
                    for stage in 0..4 {
                        let (c, wgt) = match stage {
                            0 => (0.0, 1.0 / 6.0),
                            1 => (0.5, 1.0 / 3.0),
                            2 => (0.5, 1.0 / 3.0),
                            _ => (1.0, 1.0 / 6.0),
                        };
                        // Stage state z + c h K_{stage-1}, with K = -F (reverse time).
                        for s in 0..n {
                            for i in 0..Y {
                                let j = Y * s + i;
                                let (dy, da) = if stage == 0 {
                                    (0.0, 0.0)
                                } else {
                                    (ky[stage - 1][j], ka[stage - 1][j])
                                };
                                stage_y[j] = ya[j] + c * h[s] * dy;
                                stage_a[j] = a[j] + c * h[s] * da;
                            }
                        }
                        let tape = &mut ws.tapes[0];
                        stage_forward(heads, params, params64, tape, &stage_y, &batch.u, &mut ky[stage]);
                        for s in 0..n {
                            let wh = wgt * h[s];
                            for i in 0..Y {
                                scaled[Y * s + i] = wh * stage_a[Y * s + i];
                                ky[stage][Y * s + i] = -ky[stage][Y * s + i];
                            }
                        }
                        stage_reverse(
                            heads,
                            params,
                            &mut ws.tapes[0],
                            &batch.u,
                            &scaled,
                            &mut ka[stage],
                            Grad::Sum(&mut ws.grad),
                            &mut ws.scratch,
                        );
                        for s in 0..n {
                            let wh = wgt * h[s];
                            for i in 0..Y {
                                ka[stage][Y * s + i] /= wh;
                            }
                        }
                    }
                    for s in 0..n {
                        for i in 0..Y {
                            let j = Y * s + i;
                            ya[j] += h[s] / 6.0 * (ky[0][j] + 2.0 * ky[1][j] + 2.0 * ky[2][j] + ky[3][j]);
                            a[j] += h[s] / 6.0 * (ka[0][j] + 2.0 * ka[1][j] + 2.0 * ka[2][j] + ka[3][j]);
                        }
                    }
                }
            }
        }
    }
    loss
}

/// The Gauss-Newton products of `batch` for the residuals of [`sample_residuals`] (12 per
/// window and step, `loss = |r|^2`, the paper's loss exactly): adds `J^T J` (lower triangle
/// of a `params x params` column-major matrix) to `jtj` and `J^T r` to `jtr`, and returns the
/// loss. The rows of `J` come from one reverse sweep per residual component and step through
/// the kept RK4 tapes, with per-window parameter gradients.
pub(crate) fn gauss_newton_products(
    heads: &Heads,
    params: &[f64],
    batch: &Batch,
    ws: &mut Workspace<f64>,
    substeps: usize,
    jtj: &mut [f64],
    jtr: &mut [f64],
) -> f64 {
    let n = batch.n;
    let steps = batch.steps;
    let np = heads.num_params;
    let sub = substeps.max(1);
    debug_assert!(ws.keeps_tapes() >= 4 * sub * steps);
    if ws.grad_ps.len() != RESIDUALS * np * n {
        ws.grad_ps = vec![0.0; RESIDUALS * np * n];
    }
    ws.res.resize(steps * n * RESIDUALS, 0.0);
    ws.res_seed.resize(steps * n * RESIDUALS * Y, 0.0);
    ws.y.copy_from_slice(batch.state(0));
    let mut h = vec![0.0; n];
    let mut loss = 0.0;
    for step in 0..steps {
        for s in 0..n {
            h[s] = batch.dt[step * n + s] / sub as f64;
        }
        for i in 0..sub {
            rk4_step(heads, params, params, ws, &batch.u, &h, 4 * (step * sub + i));
        }
        let data = batch.state(step + 1);
        for s in 0..n {
            let at = step * n + s;
            loss += sample_residuals(
                &ws.y[Y * s..Y * (s + 1)],
                &data[Y * s..Y * (s + 1)],
                &mut ws.res[at * RESIDUALS..(at + 1) * RESIDUALS],
                &mut ws.res_seed[at * RESIDUALS * Y..(at + 1) * RESIDUALS * Y],
            );
        }
    }
    // The Jacobian rows of one step, `params x (12 n)` (component-major: column `c n + s`),
    // and the matching residuals: one `syrk` with a 12n-wide inner dimension per step (the
    // `params x params` accumulator is read and written once per step, not once per row block).
    let mut rk = vec![0.0; RESIDUALS * n];
    for step in 0..steps {
        ws.grad_ps.fill(0.0);
        for c in 0..RESIDUALS {
            for s in 0..n {
                let at = step * n + s;
                ws.yh[Y * s..Y * (s + 1)]
                    .copy_from_slice(&ws.res_seed[(at * RESIDUALS + c) * Y..(at * RESIDUALS + c + 1) * Y]);
                rk[c * n + s] = ws.res[at * RESIDUALS + c];
            }
            for st in (0..=step).rev() {
                for s in 0..n {
                    h[s] = batch.dt[st * n + s] / sub as f64;
                }
                for i in (0..sub).rev() {
                    rk4_reverse(heads, params, ws, &batch.u, &h, 4 * (st * sub + i), Some(c));
                }
            }
        }
        let cols = RESIDUALS * n;
        crate::kernels::syrk_lower(jtj, np, &ws.grad_ps, cols);
        crate::kernels::gemm(
            jtr,
            np,
            1,
            true,
            &ws.grad_ps,
            np,
            cols,
            crate::kernels::Op::N,
            &rk,
            cols,
            1,
            crate::kernels::Op::N,
        );
    }
    loss
}
