//! `cbf-qp`: the IDA-PBC wrench (eq. stab_ctrl_law, tracking the same path carrot as `direct`)
//! filtered by a control-barrier-function QP solved with clarabel:
//!
//! ```text
//! min_u |u - u_nom|^2   s.t.   h_i'' + (a1 + a2) h_i' + a1 a2 h_i >= 0   for each constraint i
//! ```
//!
//! a high-order (exponential) CBF for the position, which has relative degree 2. The barrier
//! reads the same sensed bound as the governor, with the same error terms
//! (`Sensing::barrier_samples`): each sample `o_i` of `dbar` near the robot (every occupied
//! voxel of the map within `[cbf] influence_radius_m`, its box covered by the half voxel
//! diagonal plus the voxel's sample-spacing error `e_v`; the current scan's nearest return with
//! its spacing error `k' (|p - o| + |p - y|)`; and, for the default `known_free` source, the
//! nearest unknown voxel) gives `h_i = |p - o_i| - delta_i - r - margin_m - n_sigma`, with the
//! range-noise margin `n_sigma` that `dbar` subtracts. So `min_i h_i + r + margin_m` is a lower
//! bound of `dbar(p, O)` at the robot's own position, ball for box (a voxel's ball is up to
//! 0.07 m more cautious than its box at 0.2 m voxels). The spacing errors are taken as constant
//! in the derivatives below (they change with the range at `k' ~ 0.03` per metre). With `n_i`
//! the unit vector from `o_i` to `p`, `p' = R v` and `p'' = R (v' + w x v)`:
//!
//! ```text
//! h_i'  = n_i . p'
//! h_i'' = n_i . p'' + (|p'|^2 - (n_i . p')^2) / |p - o_i|
//! ```
//!
//! The body acceleration `v' = a_0(x) + A(x) u` comes from the controller's own model (learned
//! or true), evaluated at `u = 0` and at each unit input, so the constraints are linear in
//! `u`. With rotor limits (`[actuation] rotor_limits`) the QP also asks for a wrench the rotors
//! deliver, `u = A t` with `t_min <= t <= t_max` (`A` the rotors' unit wrenches), so the filter
//! never relies on a wrench the allocation would cut; without them the plant applies any wrench
//! (the paper's `B = I`). When `u_nom` satisfies every barrier constraint the QP is skipped (the
//! allocation then handles a `u_nom` beyond the rotors' reach, as for the other methods). An
//! infeasible QP (or one the solver cannot solve) ends the run with the status `qp_infeasible`:
//! an outcome, not a crash.
//! The gains `a1, a2 > 0` place the poles of `h'' + (a1 + a2) h' + a1 a2 h = 0` at `-a1` and
//! `-a2`: with exact dynamics, continuous time and `h >= 0`, `h' + a1 h >= 0` at the start, the
//! constraint keeps `h >= 0` (Xiao and Belta's high-order CBF). Sampled at the control rate,
//! with a learned model and sensed distances, it is a filter, not a certificate.

use std::ops::ControlFlow;

use anyhow::Result;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
};
use hamnav_control::Reference;
use hamnav_hamiltonian::{Dynamics, HamiltonianModel};
use hamnav_sim::RotorLimits;
use nalgebra::{Matrix3, Point3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use super::contract::{ReferenceStep, SafetyMethod, StepContext};
use super::direct::Carrot;
use crate::flow::{End, Flow};
use crate::input::Input;
use crate::record::{NavigationStatus, Stage};

/// `[cbf]`: the barrier and its gains.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CbfConfig {
    /// `a1` of the high-order barrier, 1/s.
    pub alpha1: f64,
    /// `a2` of the high-order barrier, 1/s.
    pub alpha2: f64,
    /// Clearance kept beyond the robot radius, m.
    pub margin_m: f64,
    /// Obstacle samples within this distance of the robot give constraints, m.
    pub influence_radius_m: f64,
    /// At most this many constraints (the nearest samples) [default: 512, the most allowed;
    /// within the default 2 m influence radius of a 0.2 m map fewer lie near the robot, so every
    /// sample there gives its constraint].
    pub max_constraints: usize,
}

impl Default for CbfConfig {
    fn default() -> Self {
        Self { alpha1: 1.0, alpha2: 2.0, margin_m: 0.05, influence_radius_m: 2.0, max_constraints: 512 }
    }
}

impl CbfConfig {
    /// Checks the values; errors name the field and the value.
    pub fn validate(&self) -> Result<()> {
        for (field, v) in [
            ("alpha1", self.alpha1),
            ("alpha2", self.alpha2),
            ("influence_radius_m", self.influence_radius_m),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1e3) {
                anyhow::bail!("`cbf.{field}` = {v}: must be finite, > 0 and at most 1000");
            }
        }
        if !(self.margin_m.is_finite() && (0.0..=10.0).contains(&self.margin_m)) {
            anyhow::bail!("`cbf.margin_m` = {}: must be in [0, 10]", self.margin_m);
        }
        if !(1..=512).contains(&self.max_constraints) {
            anyhow::bail!("`cbf.max_constraints` = {}: must be in 1..=512", self.max_constraints);
        }
        Ok(())
    }
}

/// One barrier constraint `g . u <= b`.
#[derive(Clone, Copy, Debug)]
struct Row {
    h_m: f64,
    g: [f64; 6],
    b: f64,
}

/// The `cbf-qp` method: the carrot, and the barrier QP on the wrench.
pub(crate) struct CbfMethod {
    carrot: Carrot,
    config: CbfConfig,
    centers: Vec<Point3<f64>>,
    samples: Vec<(Point3<f64>, f64)>,
    rows: Vec<Row>,
    /// The rotors' input set, read from the actuation on the first QP (it never changes).
    input_set: Option<Option<(Vec<Vector6<f64>>, RotorLimits)>>,
}

impl CbfMethod {
    pub(crate) fn new(carrot: Carrot, config: CbfConfig) -> Self {
        Self { carrot, config, centers: Vec::new(), samples: Vec::new(), rows: Vec::new(), input_set: None }
    }
}

impl<M: HamiltonianModel> SafetyMethod<M> for CbfMethod {
    fn reference(&self) -> &Reference {
        self.carrot.reference()
    }

    fn position(&self) -> Point3<f64> {
        self.carrot.position()
    }

    fn rotation(&self) -> Matrix3<f64> {
        self.carrot.rotation()
    }

    fn update_reference(&mut self, ctx: &mut StepContext<'_, M>) -> Result<Flow<ReferenceStep>> {
        self.carrot.step(ctx)
    }

    fn filter_input(&mut self, ctx: &mut StepContext<'_, M>, nominal: &Input) -> Result<Flow<Input>> {
        let x = ctx.x;
        let p = Point3::from(x.position());
        let r_wb = x.rotation();
        let v = Vector3::new(x.zeta[0], x.zeta[1], x.zeta[2]);
        let w = Vector3::new(x.zeta[3], x.zeta[4], x.zeta[5]);
        let p_dot = r_wb * v;
        // The samples that make up the sensed bound near the robot, each with the error its
        // part of `dbar` subtracts; the noise margin on top, as in `dbar`.
        let cfg = &self.config;
        let extra = ctx.robot_radius_m + cfg.margin_m + ctx.sensing.noise_margin_m();
        let reach = cfg.influence_radius_m + extra;
        let sensing = ctx.sensing;
        let (centers, samples) = (&mut self.centers, &mut self.samples);
        ctx.times.measure(Stage::Distance, || sensing.barrier_samples(&p, reach, centers, samples))?;
        self.rows.clear();
        if self.samples.iter().all(|(o, d)| (p - o).norm() - d - extra > cfg.influence_radius_m) {
            return Ok(ControlFlow::Continue(*nominal));
        }
        // v' = a0 + A u from the controller's model.
        let m = nominal.len;
        let mut dynamics = Dynamics::new(ctx.controller.model());
        let model_error = |e| End {
            status: NavigationStatus::ControllerError,
            message: format!("the barrier filter could not evaluate the model at t = {:.3} s: {e}", ctx.t_s),
        };
        let zeros = [0.0; 6];
        let a0 = match dynamics.velocity_rate(x, &zeros[..m]) {
            Ok((_, z)) => z,
            Err(e) => return Ok(ControlFlow::Break(model_error(e))),
        };
        let mut a_cols = [Vector3::zeros(); 6];
        for (j, col) in a_cols.iter_mut().enumerate().take(m) {
            let mut e = [0.0; 6];
            e[j] = 1.0;
            match dynamics.velocity_rate(x, &e[..m]) {
                Ok((_, z)) => *col = Vector3::new(z[0] - a0[0], z[1] - a0[1], z[2] - a0[2]),
                Err(e) => return Ok(ControlFlow::Break(model_error(e))),
            }
        }
        let drift_world = r_wb * (Vector3::new(a0[0], a0[1], a0[2]) + w.cross(&v));
        let (a1, a2) = (cfg.alpha1, cfg.alpha2);
        for &(o, delta) in &self.samples {
            let d = p - o;
            let rho = d.norm();
            if rho <= 1e-9 {
                continue;
            }
            let h = rho - delta - extra;
            if h > cfg.influence_radius_m {
                continue;
            }
            let n = d / rho;
            let h_dot = n.dot(&p_dot);
            let curvature = (p_dot.norm_squared() - h_dot * h_dot).max(0.0) / rho;
            let nr = r_wb.transpose() * n;
            let mut g = [0.0; 6];
            for j in 0..m {
                g[j] = -nr.dot(&a_cols[j]);
            }
            let b = n.dot(&drift_world) + curvature + (a1 + a2) * h_dot + a1 * a2 * h;
            self.rows.push(Row { h_m: h, g, b });
        }
        if self.rows.len() > cfg.max_constraints {
            // The nearest constraints only (every one within the influence radius unless more
            // than `max_constraints` lie there).
            self.rows.sort_by(|x, y| x.h_m.total_cmp(&y.h_m));
            self.rows.truncate(cfg.max_constraints);
        }
        let violated = |u: &[f64]| {
            self.rows.iter().any(|row| row.g[..m].iter().zip(u).map(|(g, u)| g * u).sum::<f64>() > row.b)
        };
        if !violated(nominal.as_slice()) {
            return Ok(ControlFlow::Continue(*nominal));
        }
        let input_set = self.input_set.get_or_insert_with(|| ctx.actuation.input_set());
        Ok(match solve_qp(nominal, &self.rows, input_set.as_ref()) {
            Ok(u) => ControlFlow::Continue(u),
            Err(status) => ControlFlow::Break(End {
                status: NavigationStatus::QpInfeasible,
                message: format!(
                    "the barrier QP has no solution at t = {:.3} s ({} constraints, nearest h = {:.3} m; solver: {status})",
                    ctx.t_s,
                    self.rows.len(),
                    self.rows.first().map_or(f64::NAN, |r| r.h_m)
                ),
            }),
        })
    }
}

/// `min |u - u_nom|^2` subject to `G u <= b` and, with rotor limits (`input_set`: the rotors'
/// unit wrenches `A` and their bounds), `u = A t` for thrusts `t_min <= t <= t_max`: the
/// filtered wrench is one the rotors deliver. The solver's status when it does not solve.
fn solve_qp(
    nominal: &Input,
    rows: &[Row],
    input_set: Option<&(Vec<Vector6<f64>>, RotorLimits)>,
) -> std::result::Result<Input, String> {
    let m = nominal.len;
    // Variables [u (m), t (n rotors)]; rotors only with limits and a wrench-driven robot.
    let rotors = input_set.filter(|_| m == 6);
    let n = rotors.map_or(0, |(a, _)| a.len());
    let k = rows.len();
    let mut p_diag: Vec<f64> = vec![1.0; m];
    p_diag.extend(std::iter::repeat_n(0.0, n));
    let p = CscMatrix::new(
        m + n,
        m + n,
        (0..=m + n).map(|j| j.min(m)).collect(),
        (0..m).collect(),
        p_diag[..m].to_vec(),
    );
    let mut q: Vec<f64> = nominal.as_slice().iter().map(|u| -u).collect();
    q.extend(std::iter::repeat_n(0.0, n));
    // Constraint rows: first the m equalities u - A t = 0 (zero cone), then the k barrier rows
    // G u <= b and the 2 n thrust bounds t <= t_max, -t <= -t_min (nonnegative cone). Built
    // dense, column by column (the matrix is tiny).
    let eq = if n > 0 { m } else { 0 };
    let total = eq + k + 2 * n;
    let mut dense = vec![vec![0.0; m + n]; total];
    let mut b = vec![0.0; total];
    if let Some((a, limits)) = rotors {
        for i in 0..m {
            dense[i][i] = 1.0;
            for (j, col) in a.iter().enumerate() {
                dense[i][m + j] = -col[i];
            }
        }
        for j in 0..n {
            dense[eq + k + j][m + j] = 1.0;
            b[eq + k + j] = limits.thrust_max_n;
            dense[eq + k + n + j][m + j] = -1.0;
            b[eq + k + n + j] = -limits.thrust_min_n;
        }
    }
    for (r, row) in rows.iter().enumerate() {
        dense[eq + r][..m].copy_from_slice(&row.g[..m]);
        b[eq + r] = row.b;
    }
    let (mut colptr, mut rowval, mut nzval) = (vec![0], Vec::new(), Vec::new());
    for j in 0..m + n {
        for (i, line) in dense.iter().enumerate() {
            if line[j] != 0.0 {
                rowval.push(i);
                nzval.push(line[j]);
            }
        }
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(total, m + n, colptr, rowval, nzval);
    let mut cones = Vec::new();
    if eq > 0 {
        cones.push(ZeroConeT(eq));
    }
    cones.push(NonnegativeConeT(k + 2 * n));
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(100)
        .build()
        .map_err(|e| format!("settings: {e}"))?;
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).map_err(|e| format!("{e:?}"))?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            let mut out = *nominal;
            out.values[..m].copy_from_slice(&solver.solution.x[..m]);
            Ok(out)
        }
        s => Err(format!("{s:?}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// With rotor limits the filtered wrench is one the rotors deliver: a barrier row and the
    /// thrust bounds both bind, and without the input set only the barrier does.
    #[test]
    fn the_qp_keeps_the_wrench_within_the_rotors_reach() {
        // Six "rotors", each making one wrench component, thrusts in [0, 1].
        let columns: Vec<Vector6<f64>> = (0..6)
            .map(|j| {
                let mut c = Vector6::zeros();
                c[j] = 1.0;
                c
            })
            .collect();
        let limits = RotorLimits { thrust_min_n: 0.0, thrust_max_n: 1.0 };
        let nominal = Input::from_slice(&[2.0, -1.0, 0.5, 0.3, 3.0, 0.6]);
        // u_0 <= 0.8.
        let rows = [Row { h_m: 0.1, g: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0], b: 0.8 }];
        let bounded = solve_qp(&nominal, &rows, Some(&(columns, limits))).unwrap();
        let want = [0.8, 0.0, 0.5, 0.3, 1.0, 0.6];
        for (u, w) in bounded.as_slice().iter().zip(want) {
            assert!((u - w).abs() < 1e-6, "{:?} != {want:?}", bounded.as_slice());
        }
        let free = solve_qp(&nominal, &rows, None).unwrap();
        let want = [0.8, -1.0, 0.5, 0.3, 3.0, 0.6];
        for (u, w) in free.as_slice().iter().zip(want) {
            assert!((u - w).abs() < 1e-6, "{:?} != {want:?}", free.as_slice());
        }
    }
}
