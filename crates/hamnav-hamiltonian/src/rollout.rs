//! Open-loop rollouts of any [`HamiltonianModel`] under piecewise-constant controls in the
//! (q, zeta) form of eqs. (Ham_sys_pf_nlin) + (hamiltonian_zetadot): fixed-step RK4 or RKMK4
//! with substeps, or adaptive Dormand-Prince 5(4); and the reassembly of a dataset's
//! consecutive windows into flights, used to evaluate learned models on held-out flights.

use std::collections::BTreeMap;

use hamnav_lie::{Vector12, pose_from_coords, so3_log};
use nalgebra::{Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::dataset::Dataset;
use crate::dynamics::{Dynamics, Integrator, VelocityState};
use crate::error::ModelError;
use crate::model::HamiltonianModel;
use crate::train_error::TrainError;

/// How a rollout integrates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum RolloutMethod {
    /// Fixed-step classical RK4 (`substeps` per sample interval).
    Rk4 {
        /// Steps per sample interval.
        substeps: usize,
    },
    /// Fixed-step RKMK4 on SO(3) (`substeps` per sample interval).
    LieRk4 {
        /// Steps per sample interval.
        substeps: usize,
    },
    /// Adaptive Dormand-Prince 5(4) with error control `|err_i| <= atol + rtol |y_i|`.
    DormandPrince {
        /// Relative tolerance.
        rtol: f64,
        /// Absolute tolerance.
        atol: f64,
    },
}

impl Default for RolloutMethod {
    fn default() -> Self {
        Self::DormandPrince { rtol: 1e-9, atol: 1e-12 }
    }
}

/// The states at `times_s[k]` of a rollout from `x0` at `times_s[0]` with `controls[k]` held
/// over `[times_s[k], times_s[k + 1])`.
pub fn rollout<M: HamiltonianModel>(
    model: &M,
    x0: &VelocityState,
    times_s: &[f64],
    controls: &[Vec<f64>],
    method: RolloutMethod,
) -> Result<Vec<VelocityState>, ModelError> {
    if controls.len() + 1 < times_s.len() {
        return Err(ModelError::WrongLength {
            field: "controls",
            actual: controls.len(),
            expected: times_s.len() - 1,
        });
    }
    let mut dynamics = Dynamics::new(model);
    let mut out = Vec::with_capacity(times_s.len());
    let mut x = *x0;
    out.push(x);
    for k in 0..times_s.len().saturating_sub(1) {
        let dt = times_s[k + 1] - times_s[k];
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ModelError::InvalidParameter {
                field: "times_s",
                value: format!("{dt}"),
                reason: "must increase",
            });
        }
        dynamics.check_input(&controls[k])?;
        x = match method {
            RolloutMethod::Rk4 { substeps } | RolloutMethod::LieRk4 { substeps } => {
                let integrator = if matches!(method, RolloutMethod::Rk4 { .. }) {
                    Integrator::Rk4
                } else {
                    Integrator::LieRk4
                };
                let s = substeps.max(1);
                let mut y = x;
                for _ in 0..s {
                    y = dynamics.step_velocity(&y, &controls[k], dt / s as f64, integrator)?;
                }
                y
            }
            RolloutMethod::DormandPrince { rtol, atol } => {
                dopri5(&mut dynamics, &x, &controls[k], dt, rtol, atol)?
            }
        };
        out.push(x);
    }
    Ok(out)
}

type Y18 = nalgebra::SVector<f64, 18>;

fn pack(x: &VelocityState) -> Y18 {
    let mut y = Y18::zeros();
    y.fixed_rows_mut::<12>(0).copy_from(&x.q);
    y.fixed_rows_mut::<6>(12).copy_from(&x.zeta);
    y
}

fn unpack(y: &Y18) -> VelocityState {
    VelocityState {
        q: Vector12::from_iterator(y.iter().take(12).copied()),
        zeta: Vector6::from_iterator(y.iter().skip(12).copied()),
    }
}

fn rate<M: HamiltonianModel>(d: &mut Dynamics<M>, y: &Y18, u: &[f64]) -> Result<Y18, ModelError> {
    let (qd, zd) = d.velocity_rate(&unpack(y), u)?;
    let mut k = Y18::zeros();
    k.fixed_rows_mut::<12>(0).copy_from(&qd);
    k.fixed_rows_mut::<6>(12).copy_from(&zd);
    Ok(k)
}

/// Dormand-Prince 5(4) over `[0, dt]` with the input held.
fn dopri5<M: HamiltonianModel>(
    d: &mut Dynamics<M>,
    x: &VelocityState,
    u: &[f64],
    dt: f64,
    rtol: f64,
    atol: f64,
) -> Result<VelocityState, ModelError> {
    const C: [f64; 7] = [0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0];
    const A: [[f64; 6]; 7] = [
        [0.0; 6],
        [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
        [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
        [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
        [19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0, 0.0, 0.0],
        [9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0, 0.0],
        [35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0],
    ];
    const B5: [f64; 7] =
        [35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0, 0.0];
    const B4: [f64; 7] = [
        5179.0 / 57600.0,
        0.0,
        7571.0 / 16695.0,
        393.0 / 640.0,
        -92097.0 / 339200.0,
        187.0 / 2100.0,
        1.0 / 40.0,
    ];
    let _ = C;
    let mut y = pack(x);
    let mut t = 0.0;
    let mut h = dt;
    let mut steps = 0usize;
    while t < dt * (1.0 - 1e-14) {
        h = h.min(dt - t);
        let mut k = [Y18::zeros(); 7];
        k[0] = rate(d, &y, u)?;
        for i in 1..7 {
            let mut yi = y;
            for j in 0..i {
                yi += k[j] * (h * A[i][j]);
            }
            k[i] = rate(d, &yi, u)?;
        }
        let mut y5 = y;
        let mut y4 = y;
        for i in 0..7 {
            y5 += k[i] * (h * B5[i]);
            y4 += k[i] * (h * B4[i]);
        }
        let mut err: f64 = 0.0;
        for i in 0..18 {
            let sc = atol + rtol * y[i].abs().max(y5[i].abs());
            err = err.max((y5[i] - y4[i]).abs() / sc);
        }
        if !err.is_finite() {
            return Err(ModelError::InvalidParameter {
                field: "state",
                value: "non-finite".into(),
                reason: "the rollout diverged",
            });
        }
        if err <= 1.0 {
            t += h;
            y = y5;
        }
        h *= (0.9 * err.max(1e-10).powf(-0.2)).clamp(0.2, 5.0);
        steps += 1;
        if steps > 1_000_000 {
            return Err(ModelError::InvalidParameter {
                field: "step",
                value: format!("{h}"),
                reason: "Dormand-Prince step size underflow",
            });
        }
    }
    Ok(unpack(&y))
}

/// A flight reassembled from consecutive windows: world-frame states at the sample times and
/// the control held over each interval.
#[derive(Clone, Debug, PartialEq)]
pub struct Flight {
    /// The flight's index in the dataset.
    pub flight: u32,
    /// Sample times in seconds.
    pub t_s: Vec<f64>,
    /// States at the sample times (world positions: window offsets added back).
    pub states: Vec<VelocityState>,
    /// `controls[k]` is held over `[t_s[k], t_s[k + 1])`.
    pub controls: Vec<Vec<f64>>,
}

impl Flight {
    /// The longest prefix spanning at most `duration_s` (at least two samples).
    pub fn prefix(&self, duration_s: f64) -> Flight {
        let t0 = self.t_s[0];
        let mut end = self.t_s.iter().take_while(|t| **t - t0 <= duration_s + 1e-9).count();
        end = end.clamp(2.min(self.t_s.len()), self.t_s.len());
        Flight {
            flight: self.flight,
            t_s: self.t_s[..end].to_vec(),
            states: self.states[..end].to_vec(),
            controls: self.controls[..end.saturating_sub(1)].to_vec(),
        }
    }
}

/// Reassembles each flight of `dataset` from its windows in `index` order, adding back each
/// window's `position_offset_m`. Windows may share their boundary samples (or overlap); a
/// gap in time is an error naming the flight and window.
pub fn flights_from_windows(dataset: &Dataset) -> Result<Vec<Flight>, TrainError> {
    let mut by_flight: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (i, w) in dataset.windows.iter().enumerate() {
        by_flight.entry(w.flight).or_default().push(i);
    }
    let mut flights = Vec::new();
    for (flight, mut idx) in by_flight {
        idx.sort_by_key(|&i| dataset.windows[i].index);
        let mut f = Flight { flight, t_s: Vec::new(), states: Vec::new(), controls: Vec::new() };
        for &i in &idx {
            let w = &dataset.windows[i];
            for k in 0..w.t_s.len() {
                let t = w.t_s[k];
                if let Some(&last) = f.t_s.last() {
                    if t <= last + 1e-9 {
                        continue;
                    }
                    if k == 0 || w.t_s[k - 1] < last - 1e-9 {
                        return Err(TrainError::Dataset {
                            what: format!("flight {flight}"),
                            reason: format!(
                                "window {} does not continue the previous window (gap at t = {t} s)",
                                w.index
                            ),
                        });
                    }
                    f.controls.push(w.u.clone());
                }
                let mut q = w.q[k];
                for j in 0..3 {
                    q[j] += w.position_offset_m[j];
                }
                f.t_s.push(t);
                f.states.push(VelocityState { q, zeta: w.zeta[k] });
            }
        }
        if f.t_s.len() >= 2 {
            flights.push(f);
        }
    }
    Ok(flights)
}

/// Position (m) and attitude (rad) errors between two states.
pub fn state_errors(a: &VelocityState, b: &VelocityState) -> (f64, f64) {
    let (pa, ra) = pose_from_coords(&a.q);
    let (pb, rb) = pose_from_coords(&b.q);
    let dp: Vector3<f64> = pa - pb;
    let r = hamnav_lie::project_to_so3(&(ra.transpose() * rb)).unwrap_or(ra.transpose() * rb);
    (dp.norm(), so3_log(&r).norm())
}
