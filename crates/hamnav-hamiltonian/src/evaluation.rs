//! Evaluation of a learned model against the known truth (section 3.2): the learned
//! `J^-1(q)` and `B(q)` along held-out flights after the best scale (the scale ambiguity of
//! section 3.2), and open-loop rollouts of held-out flights under their recorded controls.
//!
//! Scale ambiguity, worked out: for the true rigid body (isotropic mass, `U = m g z`) the
//! angular equation is `w' = J^-1 (J w x w + B_w u)`, unchanged by `J^-1 -> g J^-1` with the
//! torque rows `B_w -> B_w / g`; the linear equation does not involve `J`. So with a known
//! mass only the angular block is ambiguous: we fit one `g_w` and compare `g_w J_theta^-1`
//! with `J^-1` and `B_theta` with rows 3..6 divided by `g_w` with `B`. When the linear block
//! is learned too, `g_v` does the same for the linear block and rows 0..3 (and the potential,
//! which the metrics do not compare). Each `g` minimizes the summed squared relative
//! Frobenius errors of its block and its rows of `B` over every test sample.
//!
//! Gauge-free forms: the products `J^-1 B_w` (angular acceleration per unit input) and
//! `A_v B_v` (linear) do not depend on `g`, so they need no fit; weighted on the right by
//! `S^(1/2)`, with `S = E[u u^T]` the second moment of the test flights' controls, their
//! relative error is `sqrt(E |dA u|^2 / E |A u|^2)`: the RMS error of the accelerations the
//! data's own controls produce. These are the headline numbers for `B`. An entry `B_ij`
//! moves the accelerations of its row's block by `(M^-1)_ii sigma_j` per unit (`sigma_j` the
//! RMS of input `j`); a fit that gets those accelerations to a fraction `eps` of their RMS
//! `a_i` (the truth's, from the test controls) pins `B_ij` only to `eps a_i / ((M^-1)_ii
//! sigma_j)`. Entries for which that exceeds the RMS entry of `B` at `eps =`
//! [`WEAK_ENTRY_RATIO`] (1%), i.e. `(M^-1)_ii sigma_j |B|_rms < eps a_i`, are named weakly
//! identified: the
//! data barely determine them (for the hexarotor, the force rows x torque columns);
//! `b_rel_err` includes them, `b_rel_err_identified` does not.
//!
//! Without a truth (real flight data), [`evaluate_rollouts_until`] gives the open-loop rollout
//! errors against the logged held-out flights only, beside a constant-velocity baseline.
//!
//! The truth is the caller's [`RigidBody`] with its own constant `B` (`B = I` for the paper's
//! hexarotor, the rotor map for a quadrotor); a model whose input count differs is refused.

use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{Dyn, Matrix3, OMatrix, U6, Vector3};
use serde::{Deserialize, Serialize};

use crate::dataset::Dataset;
use crate::dynamics::VelocityState;
use crate::model::HamiltonianModel;
use crate::neural::{MassHead, NeuralHamiltonian};
use crate::rigid_body::RigidBody;
use crate::rollout::{Flight, RolloutMethod, flights_from_windows, rollout, state_errors};
use crate::train_error::TrainError;

/// The relative accuracy of the accelerations assumed for naming weak entries of `B`: an entry
/// is weakly identified when a fit of its block's accelerations to this fraction of their RMS
/// pins it only to worse than the RMS entry of `B` (see the module docs).
pub const WEAK_ENTRY_RATIO: f64 = 1e-2;

/// Refuses a model whose input count differs from the truth's.
fn check_inputs(model: &NeuralHamiltonian, truth: &RigidBody) -> Result<(), TrainError> {
    if model.input_dim() != truth.input_dim() {
        return Err(TrainError::InputMismatch {
            what: "the evaluation's truth ([evaluation.truth], the columns of its B)".into(),
            model: model.input_dim(),
            other: truth.input_dim(),
        });
    }
    Ok(())
}

/// The fitted scales of the two blocks of `M^-1` (1 for a known block).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScaleFit {
    /// Scale of the linear block (`A_v -> g_v A_v`, force rows of `B` divided by `g_v`).
    pub linear: f64,
    /// Scale of the angular block (`J^-1 -> g_w J^-1`, torque rows of `B` divided by `g_w`).
    pub angular: f64,
}

impl ScaleFit {
    /// The scaled linear (0) or angular (1) block.
    pub fn block(&self, b: usize, a: &Matrix3<f64>) -> Matrix3<f64> {
        a * if b == 0 { self.linear } else { self.angular }
    }

    /// The scaled input matrix.
    pub fn input_matrix(&self, b: &OMatrix<f64, U6, Dyn>) -> OMatrix<f64, U6, Dyn> {
        let mut s = b.clone();
        for i in 0..6 {
            let g = if i < 3 { self.linear } else { self.angular };
            for j in 0..s.ncols() {
                s[(i, j)] /= g;
            }
        }
        s
    }
}

/// Per held-out flight results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FlightEvaluation {
    /// The flight.
    pub flight: u32,
    /// Max over the flight's samples of `|g J_theta^-1 - J^-1|_F / |J^-1|_F`.
    pub j_inv_rel_err: f64,
    /// Max over the samples of `|B_theta scaled - B|_F / |B|_F`.
    pub b_rel_err: Option<f64>,
    /// Max over the samples of the gauge-free `|J_theta^-1 B_theta,w - J^-1 B_w|_F /
    /// |J^-1 B_w|_F` (no scale fitted).
    #[serde(default)]
    pub j_inv_b_rel_err: Option<f64>,
    /// Max position error of the open-loop rollout, m.
    pub rollout_pos_err_m: f64,
    /// Max attitude error of the open-loop rollout, degrees.
    pub rollout_att_err_deg: f64,
    /// Rollout length, s.
    pub rollout_s: f64,
}

/// The headline errors of a learned model against the truth over held-out flights: each the
/// maximum over every test flight (or sample) of its relative error after the fitted scale,
/// or gauge-free where said. Shared by [`Evaluation`] and the training's `metrics.json`,
/// which flatten it into their own fields.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelErrors {
    /// Max over every test flight of the relative Frobenius error of the scaled `J^-1`.
    pub j_inv_rel_err: f64,
    /// The same for the linear block `M_v^-1` (0 when it is known).
    pub m_inv_linear_rel_err: f64,
    /// Max over every test flight of the relative Frobenius error of the scaled `B`.
    pub b_rel_err: Option<f64>,
    /// The same for `B diag(sigma_u)` with `sigma_u` the RMS of each control on the test
    /// flights: the relative error of the wrench that typical controls produce (entries of
    /// `B` weighted by how much their input actually moves).
    pub b_rel_err_control_weighted: Option<f64>,
    /// The scaled `B`'s relative error over the entries that are not weakly identified
    /// ([`Self::weak_b_entries`] left out; equal to `b_rel_err` when there are none).
    #[serde(default)]
    pub b_rel_err_identified: Option<f64>,
    /// Gauge-free (no scale): max over every test sample of `|J_theta^-1 B_theta,w -
    /// J^-1 B_w|_F / |J^-1 B_w|_F`, the angular acceleration per unit input.
    #[serde(default)]
    pub j_inv_b_rel_err: Option<f64>,
    /// Gauge-free and control-weighted: max over the samples of `|dA S^(1/2)|_F /
    /// |A S^(1/2)|_F` for `A = J^-1 B_w`, `S = E[u u^T]` on the test flights: the relative RMS
    /// error of the angular accelerations the data's controls produce.
    #[serde(default)]
    pub j_inv_b_rel_err_control_weighted: Option<f64>,
    /// The same two for the linear block `A_v B_v` (the force rows): plain.
    #[serde(default)]
    pub m_inv_b_linear_rel_err: Option<f64>,
    /// And control-weighted.
    #[serde(default)]
    pub m_inv_b_linear_rel_err_control_weighted: Option<f64>,
    /// The entries `[row, column]` of `B` the data barely determine (see the module docs and
    /// [`WEAK_ENTRY_RATIO`]).
    #[serde(default)]
    pub weak_b_entries: Vec<[usize; 2]>,
    /// Max position error of the open-loop rollouts of the test flights, m.
    pub rollout_pos_err_m: f64,
    /// Max attitude error of those rollouts, degrees.
    pub rollout_att_err_deg: f64,
}

/// The evaluation of a learned model on held-out flights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// The fitted scales.
    pub scale: ScaleFit,
    /// The maxima over the flights (flattened: `evaluation.j_inv_rel_err` in JSON).
    #[serde(flatten)]
    pub errors: ModelErrors,
    /// The RMS of each input on the test flights.
    #[serde(default)]
    pub control_rms: Vec<f64>,
    /// Per flight.
    pub flights: Vec<FlightEvaluation>,
}

/// Minimizes `f(g) = sum |g A_k - A*|^2 / |A*|^2 + sum |C_k / g - C*|^2 / |C*|^2` over `g > 0`.
fn fit_scale(a: &[(Matrix3<f64>, Matrix3<f64>)], c: &[(Vec<f64>, Vec<f64>)]) -> f64 {
    let f = |g: f64| -> f64 {
        let fa: f64 = a.iter().map(|(ak, at)| (ak * g - at).norm_squared() / at.norm_squared()).sum();
        let fc: f64 = c
            .iter()
            .map(|(ck, ct)| {
                let n: f64 = ct.iter().map(|x| x * x).sum();
                let e: f64 = ck.iter().zip(ct).map(|(x, y)| (x / g - y).powi(2)).sum();
                if n > 0.0 { e / n } else { e }
            })
            .sum();
        fa + fc
    };
    // Start from the block-only least squares, then golden-section search on log g.
    let num: f64 = a.iter().map(|(ak, at)| ak.dot(at) / at.norm_squared()).sum();
    let den: f64 = a.iter().map(|(ak, at)| ak.norm_squared() / at.norm_squared()).sum();
    let g0 = if den > 0.0 && num > 0.0 { num / den } else { 1.0 };
    let (mut lo, mut hi) = ((g0 / 10.0).ln(), (g0 * 10.0).ln());
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    let mut x1 = hi - phi * (hi - lo);
    let mut x2 = lo + phi * (hi - lo);
    let (mut f1, mut f2) = (f(x1.exp()), f(x2.exp()));
    for _ in 0..200 {
        if f1 < f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - phi * (hi - lo);
            f1 = f(x1.exp());
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + phi * (hi - lo);
            f2 = f(x2.exp());
        }
    }
    (0.5 * (lo + hi)).exp()
}

/// The rows `rows` of `B` at a state, flattened.
fn rows_of_b(b: &OMatrix<f64, U6, Dyn>, rows: std::ops::Range<usize>) -> Vec<f64> {
    let mut v = Vec::new();
    for i in rows {
        for j in 0..b.ncols() {
            v.push(b[(i, j)]);
        }
    }
    v
}

/// Fits the scales of `model` against `truth` over the states of `flights`.
pub fn fit_scales(model: &NeuralHamiltonian, truth: &RigidBody, flights: &[Flight]) -> ScaleFit {
    let heads = model.heads();
    let t_minv = truth.m_inv();
    let t_b = truth.input_matrix();
    let same_inputs = model.input_dim() == truth.input_dim();
    let mut fit = ScaleFit { linear: 1.0, angular: 1.0 };
    for b in 0..2 {
        if !matches!(heads.mass[b], MassHead::Learned { .. }) {
            continue;
        }
        let at: Matrix3<f64> = t_minv.fixed_view::<3, 3>(3 * b, 3 * b).into_owned();
        let mut a = Vec::new();
        let mut c = Vec::new();
        for f in flights {
            for x in &f.states {
                let m = model.inverse_mass(&x.q);
                a.push((m.fixed_view::<3, 3>(3 * b, 3 * b).into_owned(), at));
                if same_inputs {
                    let bm = model.input_matrix(&x.q);
                    c.push((rows_of_b(&bm, 3 * b..3 * b + 3), rows_of_b(t_b, 3 * b..3 * b + 3)));
                }
            }
        }
        let g = fit_scale(&a, &c);
        if b == 0 {
            fit.linear = g;
        } else {
            fit.angular = g;
        }
    }
    fit
}

/// Evaluates `model` on the held-out flights of `test` against the true vehicle `truth` (with
/// its own `B`; a model with another number of inputs is refused with
/// [`TrainError::InputMismatch`]): scaled `J^-1`/`B` errors and the gauge-free ones along
/// every flight, and open-loop rollouts of `rollout_s` seconds with the recorded controls.
pub fn evaluate_model(
    model: &NeuralHamiltonian,
    truth: &RigidBody,
    test: &Dataset,
    rollout_s: f64,
    method: RolloutMethod,
) -> Result<Evaluation, TrainError> {
    let never = AtomicBool::new(false);
    evaluate_model_until(model, truth, test, rollout_s, method, &never)
        .map(|e| e.unwrap_or_else(|| unreachable!("the evaluation was not stopped")))
}

/// [`evaluate_model`] that gives up once `stop` is set (checked before every flight's
/// rollout, e.g. by a Ctrl-C handler): `Ok(None)` then.
pub fn evaluate_model_until(
    model: &NeuralHamiltonian,
    truth: &RigidBody,
    test: &Dataset,
    rollout_s: f64,
    method: RolloutMethod,
    stop: &AtomicBool,
) -> Result<Option<Evaluation>, TrainError> {
    let flights = flights_from_windows(test)?;
    if flights.is_empty() {
        return Err(TrainError::Dataset {
            what: "test".into(),
            reason: "has no flight with two samples".into(),
        });
    }
    check_inputs(model, truth)?;
    let scale = fit_scales(model, truth, &flights);
    let t_minv = truth.m_inv();
    let t_j: Matrix3<f64> = t_minv.fixed_view::<3, 3>(3, 3).into_owned();
    let t_v: Matrix3<f64> = t_minv.fixed_view::<3, 3>(0, 0).into_owned();
    let t_b = truth.input_matrix().clone();
    let m_in = model.input_dim();
    // The controls' second moment S = E[u u^T], their RMS and S^(1/2).
    let mut second = nalgebra::DMatrix::<f64>::zeros(m_in, m_in);
    let mut count = 0usize;
    for f in &flights {
        for u in &f.controls {
            let u =
                nalgebra::DVector::from_iterator(m_in, (0..m_in).map(|j| u.get(j).copied().unwrap_or(0.0)));
            second += &u * u.transpose();
            count += 1;
        }
    }
    second /= count.max(1) as f64;
    let weights: Vec<f64> = (0..m_in).map(|j| second[(j, j)].max(0.0).sqrt()).collect();
    let sqrt_second = {
        let eig = nalgebra::SymmetricEigen::new(second.clone());
        let d = eig.eigenvalues.map(|l| l.max(0.0).sqrt());
        &eig.eigenvectors * nalgebra::DMatrix::from_diagonal(&d) * eig.eigenvectors.transpose()
    };
    let weigh = |b: &OMatrix<f64, U6, Dyn>| {
        let mut w = b.clone();
        for j in 0..w.ncols() {
            for i in 0..6 {
                w[(i, j)] *= weights[j];
            }
        }
        w
    };
    // The weak entries: a fit of the accelerations of row i's block to a fraction eps of
    // their RMS a_i (the truth's accelerations from the test controls, M^-1 B S^(1/2)) pins
    // B_ij to about eps a_i / ((M^-1)_ii sigma_j); an entry is weak when that exceeds the RMS
    // entry of B at eps = WEAK_ENTRY_RATIO.
    let block_rms = |r0: usize| -> f64 {
        let rows_b = nalgebra::DMatrix::from_fn(3, m_in, |i, j| t_b[(r0 + i, j)]);
        let a = t_minv.fixed_view::<3, 3>(r0, r0).into_owned();
        let a = nalgebra::DMatrix::from_fn(3, 3, |i, j| a[(i, j)]);
        (a * rows_b * &sqrt_second).norm() / 3f64.sqrt()
    };
    let (a_lin, a_ang) = (block_rms(0), block_rms(3));
    let b_rms = t_b.norm() / ((6 * m_in) as f64).sqrt();
    let weak: Vec<[usize; 2]> = (0..6)
        .flat_map(|i| (0..m_in).map(move |j| (i, j)))
        .filter(|&(i, j)| {
            let a = if i < 3 { a_lin } else { a_ang };
            let sensitivity = t_minv[(i, i)].abs() * weights[j] * b_rms;
            a > 0.0 && sensitivity < WEAK_ENTRY_RATIO * a
        })
        .map(|(i, j)| [i, j])
        .collect();
    let mask = |b: &OMatrix<f64, U6, Dyn>| {
        let mut w = b.clone();
        for [i, j] in &weak {
            w[(*i, *j)] = 0.0;
        }
        w
    };
    let rows = |b: &OMatrix<f64, U6, Dyn>, r0: usize| -> nalgebra::DMatrix<f64> {
        nalgebra::DMatrix::from_fn(3, b.ncols(), |i, j| b[(r0 + i, j)])
    };
    let t_ang = t_j * rows(&t_b, 3);
    let t_lin = t_v * rows(&t_b, 0);
    let t_ang_w = &t_ang * &sqrt_second;
    let t_lin_w = &t_lin * &sqrt_second;
    let t_bw = weigh(&t_b);
    let t_b_id = mask(&t_b);
    // A non-finite error (a model that outputs NaN) counts as infinite, not as 0
    // (`f64::max` would drop a NaN).
    let worst = |acc: f64, e: f64| acc.max(if e.is_nan() { f64::INFINITY } else { e });
    let rel = |d: f64, n: f64| if n > 0.0 { Some(d / n) } else { None };
    let (mut bw_err, mut bid_err, mut lin_err): (f64, f64, f64) = (0.0, 0.0, 0.0);
    let (mut ang_err, mut ang_w_err, mut lv_err, mut lv_w_err): (f64, f64, f64, f64) = (0.0, 0.0, 0.0, 0.0);
    let mut out = Vec::new();
    for f in &flights {
        let (mut je, mut be, mut ge): (f64, f64, f64) = (0.0, 0.0, 0.0);
        for x in &f.states {
            let m = model.inverse_mass(&x.q);
            let raw_b = model.input_matrix(&x.q);
            let j_raw: Matrix3<f64> = m.fixed_view::<3, 3>(3, 3).into_owned();
            let v_raw: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
            let j = scale.block(1, &j_raw);
            je = worst(je, (j - t_j).norm() / t_j.norm());
            let v = scale.block(0, &v_raw);
            lin_err = worst(lin_err, (v - t_v).norm() / t_v.norm());
            let b = scale.input_matrix(&raw_b);
            be = worst(be, (&b - &t_b).norm() / t_b.norm());
            if t_bw.norm() > 0.0 {
                bw_err = worst(bw_err, (weigh(&b) - &t_bw).norm() / t_bw.norm());
            }
            if t_b_id.norm() > 0.0 {
                bid_err = worst(bid_err, (mask(&b) - &t_b_id).norm() / t_b_id.norm());
            }
            let ang = j_raw * rows(&raw_b, 3);
            let lin = v_raw * rows(&raw_b, 0);
            if let Some(e) = rel((&ang - &t_ang).norm(), t_ang.norm()) {
                ge = worst(ge, e);
                ang_err = worst(ang_err, e);
            }
            if let Some(e) = rel(((&ang - &t_ang) * &sqrt_second).norm(), t_ang_w.norm()) {
                ang_w_err = worst(ang_w_err, e);
            }
            if let Some(e) = rel((&lin - &t_lin).norm(), t_lin.norm()) {
                lv_err = worst(lv_err, e);
            }
            if let Some(e) = rel(((&lin - &t_lin) * &sqrt_second).norm(), t_lin_w.norm()) {
                lv_w_err = worst(lv_w_err, e);
            }
        }
        if stop.load(Ordering::SeqCst) {
            return Ok(None);
        }
        let pre = f.prefix(rollout_s);
        let states = rollout(model, &pre.states[0], &pre.t_s, &pre.controls, method)?;
        let (mut pe, mut ae): (f64, f64) = (0.0, 0.0);
        for (a, b) in states.iter().zip(&pre.states) {
            let (dp, da) = state_errors(a, b);
            pe = pe.max(if dp.is_finite() { dp } else { f64::INFINITY });
            ae = ae.max(if da.is_finite() { da.to_degrees() } else { f64::INFINITY });
        }
        out.push(FlightEvaluation {
            flight: f.flight,
            j_inv_rel_err: je,
            b_rel_err: Some(be),
            j_inv_b_rel_err: (t_ang.norm() > 0.0).then_some(ge),
            rollout_pos_err_m: pe,
            rollout_att_err_deg: ae,
            rollout_s: pre.t_s[pre.t_s.len() - 1] - pre.t_s[0],
        });
    }
    // A NaN error (a flight the model cannot evaluate) is the maximum, never dropped.
    let max = |f: &dyn Fn(&FlightEvaluation) -> f64| {
        out.iter().map(f).fold(0.0f64, |m, x| if m.is_nan() || x.is_nan() { f64::NAN } else { m.max(x) })
    };
    Ok(Some(Evaluation {
        scale,
        errors: ModelErrors {
            j_inv_rel_err: max(&|f| f.j_inv_rel_err),
            m_inv_linear_rel_err: lin_err,
            b_rel_err: Some(max(&|f| f.b_rel_err.unwrap_or(0.0))),
            // Undefined when no control ever moves (the weighted truth is 0).
            b_rel_err_control_weighted: (t_bw.norm() > 0.0).then_some(bw_err),
            b_rel_err_identified: (t_b_id.norm() > 0.0).then_some(bid_err),
            j_inv_b_rel_err: (t_ang.norm() > 0.0).then_some(ang_err),
            j_inv_b_rel_err_control_weighted: (t_ang_w.norm() > 0.0).then_some(ang_w_err),
            m_inv_b_linear_rel_err: (t_lin.norm() > 0.0).then_some(lv_err),
            m_inv_b_linear_rel_err_control_weighted: (t_lin_w.norm() > 0.0).then_some(lv_w_err),
            weak_b_entries: weak,
            rollout_pos_err_m: max(&|f| f.rollout_pos_err_m),
            rollout_att_err_deg: max(&|f| f.rollout_att_err_deg),
        },
        control_rms: weights,
        flights: out,
    }))
}

/// Rollouts of a flight prefix with the learned and the true model, for plots.
pub fn rollout_pair(
    model: &NeuralHamiltonian,
    truth: &RigidBody,
    flight: &Flight,
    rollout_s: f64,
    method: RolloutMethod,
) -> Result<(Flight, Vec<VelocityState>, Vec<VelocityState>), TrainError> {
    check_inputs(model, truth)?;
    let pre = flight.prefix(rollout_s);
    let learned = rollout(model, &pre.states[0], &pre.t_s, &pre.controls, method)?;
    let true_states = rollout(truth, &pre.states[0], &pre.t_s, &pre.controls, method)?;
    Ok((pre, learned, true_states))
}

/// Percentiles of a set of values (nearest rank).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest value.
    pub max: f64,
}

impl Spread {
    /// The spread of `values` (NaN counts as the largest; all NaN for an empty set).
    pub fn of(values: &mut [f64]) -> Self {
        if values.is_empty() {
            return Self { p50: f64::NAN, p90: f64::NAN, p99: f64::NAN, max: f64::NAN };
        }
        values.sort_by(|a, b| a.total_cmp(b));
        let rank =
            |p: f64| values[(((p * values.len() as f64).ceil() as usize).max(1) - 1).min(values.len() - 1)];
        Self { p50: rank(0.5), p90: rank(0.9), p99: rank(0.99), max: values[values.len() - 1] }
    }
}

/// The learned `J^-1(R)` and `B(R)` over random orientations, against the (constant) truth
/// after the scale fitted on the test flights: how far from the orientations of the data the
/// model can be trusted.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RotationSweep {
    /// Orientations evaluated.
    pub samples: usize,
    /// The largest tilt (angle between the body and world z axes) of the sampled set, degrees
    /// (180 for the whole of SO(3)).
    pub max_tilt_deg: f64,
    /// The seed of the orientations.
    pub seed: u64,
    /// Relative Frobenius error of the scaled `J^-1`.
    pub j_inv_rel_err: Spread,
    /// Relative Frobenius error of the scaled `B` (None when the model's and the truth's
    /// input counts differ).
    pub b_rel_err: Option<Spread>,
    /// Condition number of the scaled `B` (its largest over its smallest singular value;
    /// infinite when rank deficient).
    pub b_cond: Spread,
}

/// Below this fraction of SO(3) (the tilts up to ~20 degrees) the tilt-limited sweep draws
/// its rotations directly instead of by rejection, which would need ever more draws (and
/// never end for flights that never tilt).
const MIN_REJECTION_ACCEPTANCE: f64 = 1.0 / 64.0;

/// A rotation drawn uniformly (Haar measure) from those whose tilt (the angle between the
/// body and world z axes) is at most `max_tilt_rad`: the body z axis uniform on that cap of
/// the sphere, reached from `e3` by the shortest rotation, after a uniform heading.
fn random_tilted_rotation<R: rand::Rng>(rng: &mut R, max_tilt_rad: f64) -> Matrix3<f64> {
    let cos_tilt = 1.0 - rng.random::<f64>() * (1.0 - max_tilt_rad.cos());
    let tilt = cos_tilt.clamp(-1.0, 1.0).acos();
    let azimuth = std::f64::consts::TAU * rng.random::<f64>();
    let heading = std::f64::consts::TAU * rng.random::<f64>();
    // e3 x n for the body z axis n at `azimuth`, normalized.
    let axis = Vector3::new(-azimuth.sin(), azimuth.cos(), 0.0);
    hamnav_lie::so3_exp(&(axis * tilt)) * hamnav_lie::so3_exp(&(Vector3::z() * heading))
}

/// Evaluates `model` at `samples` orientations drawn uniformly (Haar measure) from the
/// rotations whose tilt is at most `max_tilt_deg` (rejection sampling with
/// [`hamnav_lie::random_rotation`], seeded by `seed`, or for tilts below ~20 degrees a direct
/// draw; 180 degrees is the whole of SO(3)), scaled by `scale` (from [`fit_scales`] on the
/// test flights), against `truth` with its `B` (the `B` errors are absent when the input
/// counts differ).
pub fn rotation_sweep(
    model: &NeuralHamiltonian,
    truth: &RigidBody,
    scale: &ScaleFit,
    samples: usize,
    max_tilt_deg: f64,
    seed: u64,
) -> RotationSweep {
    let never = AtomicBool::new(false);
    rotation_sweep_until(model, truth, scale, samples, max_tilt_deg, seed, &never)
        .unwrap_or_else(|| unreachable!("the sweep was not stopped"))
}

/// [`rotation_sweep`] that gives up once `stop` is set (checked every 64 orientations):
/// `None` then.
pub fn rotation_sweep_until(
    model: &NeuralHamiltonian,
    truth: &RigidBody,
    scale: &ScaleFit,
    samples: usize,
    max_tilt_deg: f64,
    seed: u64,
    stop: &AtomicBool,
) -> Option<RotationSweep> {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let t_j: Matrix3<f64> = truth.m_inv().fixed_view::<3, 3>(3, 3).into_owned();
    let m = model.input_dim();
    let t_b = truth.input_matrix();
    let same_inputs = m == truth.input_dim();
    let min_cos = max_tilt_deg.to_radians().cos();
    let direct = max_tilt_deg < 180.0 && 0.5 * (1.0 - min_cos) < MIN_REJECTION_ACCEPTANCE;
    let (mut je, mut be, mut cond) = (Vec::new(), Vec::new(), Vec::new());
    let mut terms = crate::model::ModelTerms::new(m);
    while je.len() < samples {
        if je.len() % 64 == 0 && stop.load(Ordering::SeqCst) {
            return None;
        }
        let r = if direct {
            random_tilted_rotation(&mut rng, max_tilt_deg.max(0.0).to_radians())
        } else {
            hamnav_lie::random_rotation(&mut rng)
        };
        if !direct && max_tilt_deg < 180.0 && r[(2, 2)] < min_cos {
            continue;
        }
        let q = hamnav_lie::coords_from_pose(&nalgebra::Vector3::zeros(), &r);
        model.evaluate(&q, &mut terms);
        let j = scale.block(1, &terms.m_inv.fixed_view::<3, 3>(3, 3).into_owned());
        je.push((j - t_j).norm() / t_j.norm());
        let b = scale.input_matrix(&terms.b);
        if same_inputs {
            be.push((&b - t_b).norm() / t_b.norm());
        }
        let sv = b.clone().svd(false, false).singular_values;
        let (hi, lo) = sv.iter().fold((0.0f64, f64::INFINITY), |(h, l), s| (h.max(*s), l.min(*s)));
        cond.push(if lo > 0.0 { hi / lo } else { f64::INFINITY });
    }
    Some(RotationSweep {
        samples,
        max_tilt_deg,
        seed,
        j_inv_rel_err: Spread::of(&mut je),
        b_rel_err: same_inputs.then(|| Spread::of(&mut be)),
        b_cond: Spread::of(&mut cond),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn the_direct_tilted_draw_covers_the_cap_uniformly() {
        // The body z axis of a Haar rotation conditioned on a tilt <= t is uniform on that
        // cap: cos(tilt) uniform in [cos t, 1], its azimuth and the heading uniform.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let t = 15f64.to_radians();
        let n = 40_000;
        let (mut mean_cos, mut mean_x, mut mean_y) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let r = random_tilted_rotation(&mut rng, t);
            assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12 && r.determinant() > 0.0);
            assert!(r[(2, 2)] >= t.cos() - 1e-12, "{}", r[(2, 2)]);
            mean_cos += r[(2, 2)] / n as f64;
            // The body x axis' heading, uniform: its mean direction is 0.
            mean_x += r[(0, 0)] / n as f64;
            mean_y += r[(1, 0)] / n as f64;
        }
        assert!((mean_cos - 0.5 * (1.0 + t.cos())).abs() < 2e-4, "{mean_cos}");
        assert!(mean_x.abs() < 0.02 && mean_y.abs() < 0.02, "{mean_x} {mean_y}");
        // No tilt at all: headings only.
        let r = random_tilted_rotation(&mut rng, 0.0);
        assert!((r[(2, 2)] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn a_sweep_of_level_orientations_ends() {
        let config = crate::neural::ModelConfig::hexarotor(0.027, vec![4], 1e4, vec![4]);
        let model = NeuralHamiltonian::new(&config, 1).unwrap();
        let truth = RigidBody::paper_hexarotor();
        let scale = ScaleFit { linear: 1.0, angular: 1.0 };
        // Flights that never tilt: the sweep "tilt <= the data's" is over headings only (it
        // used to draw rotations until one was exactly level, forever).
        let s = rotation_sweep(&model, &truth, &scale, 100, 0.0, 1);
        assert_eq!(s.samples, 100);
        assert!(s.j_inv_rel_err.max.is_finite());
        // A set stopped at once gives nothing.
        assert!(rotation_sweep_until(&model, &truth, &scale, 100, 30.0, 1, &AtomicBool::new(true)).is_none());
    }
}

/// One held-out flight's open-loop rollout against its logged states, with no truth
/// ([`evaluate_rollouts_until`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FlightRollout {
    /// The flight.
    pub flight: u32,
    /// Rollout length, s.
    pub rollout_s: f64,
    /// Max position error of the learned model's rollout against the logged positions, m.
    pub rollout_pos_err_m: f64,
    /// Max attitude error of that rollout, degrees.
    pub rollout_att_err_deg: f64,
    /// The same for the constant-velocity prediction (the first sample's world-frame
    /// velocity and body rates held): the baseline a model must beat to have learned
    /// anything about the forces.
    pub constant_velocity_pos_err_m: f64,
    /// Its attitude error, degrees.
    pub constant_velocity_att_err_deg: f64,
}

/// Open-loop rollouts of held-out flights against their logged states when no true model
/// is known (real flight data): per flight and the maxima over flights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RolloutEvaluation {
    /// Max over the flights of [`FlightRollout::rollout_pos_err_m`].
    pub rollout_pos_err_m: f64,
    /// Max over the flights of [`FlightRollout::rollout_att_err_deg`].
    pub rollout_att_err_deg: f64,
    /// Max over the flights of the constant-velocity baseline's position error, m.
    pub constant_velocity_pos_err_m: f64,
    /// Max over the flights of its attitude error, degrees.
    pub constant_velocity_att_err_deg: f64,
    /// Per flight.
    pub flights: Vec<FlightRollout>,
}

/// The open-loop rollouts of [`RolloutEvaluation`] (the first `rollout_s` seconds of each
/// flight of `test` under its logged controls), giving up with `Ok(None)` once `stop` is set.
pub fn evaluate_rollouts_until<M: HamiltonianModel>(
    model: &M,
    test: &Dataset,
    rollout_s: f64,
    method: RolloutMethod,
    stop: &AtomicBool,
) -> Result<Option<RolloutEvaluation>, TrainError> {
    let flights = flights_from_windows(test)?;
    if flights.is_empty() {
        return Err(TrainError::Dataset {
            what: "test".into(),
            reason: "has no flight with two samples".into(),
        });
    }
    let worst = |acc: f64, e: f64| acc.max(if e.is_finite() { e } else { f64::INFINITY });
    let mut out = Vec::new();
    for f in &flights {
        if stop.load(Ordering::SeqCst) {
            return Ok(None);
        }
        let pre = f.prefix(rollout_s);
        let states = rollout(model, &pre.states[0], &pre.t_s, &pre.controls, method)?;
        let x0 = &pre.states[0];
        let (p0, r0) = hamnav_lie::pose_from_coords(&x0.q);
        let v_world = r0 * Vector3::new(x0.zeta[0], x0.zeta[1], x0.zeta[2]);
        let w0 = Vector3::new(x0.zeta[3], x0.zeta[4], x0.zeta[5]);
        let (mut pe, mut ae, mut cpe, mut cae): (f64, f64, f64, f64) = (0.0, 0.0, 0.0, 0.0);
        for ((a, b), t) in states.iter().zip(&pre.states).zip(&pre.t_s) {
            let (dp, da) = state_errors(a, b);
            pe = worst(pe, dp);
            ae = worst(ae, da.to_degrees());
            let dt = t - pre.t_s[0];
            let r = r0 * hamnav_lie::so3_exp(&(w0 * dt));
            let constant =
                VelocityState { q: hamnav_lie::coords_from_pose(&(p0 + v_world * dt), &r), zeta: x0.zeta };
            let (dp, da) = state_errors(&constant, b);
            cpe = worst(cpe, dp);
            cae = worst(cae, da.to_degrees());
        }
        out.push(FlightRollout {
            flight: f.flight,
            rollout_s: pre.t_s[pre.t_s.len() - 1] - pre.t_s[0],
            rollout_pos_err_m: pe,
            rollout_att_err_deg: ae,
            constant_velocity_pos_err_m: cpe,
            constant_velocity_att_err_deg: cae,
        });
    }
    let max = |g: &dyn Fn(&FlightRollout) -> f64| out.iter().map(g).fold(0.0, worst);
    Ok(Some(RolloutEvaluation {
        rollout_pos_err_m: max(&|f| f.rollout_pos_err_m),
        rollout_att_err_deg: max(&|f| f.rollout_att_err_deg),
        constant_velocity_pos_err_m: max(&|f| f.constant_velocity_pos_err_m),
        constant_velocity_att_err_deg: max(&|f| f.constant_velocity_att_err_deg),
        flights: out,
    }))
}
