//! The plant's actuators (beyond the paper, which applies the controller's wrench `u` of
//! eq. stab_ctrl_law whatever it asks, `B = I`): with `[actuation] rotor_limits = true` the
//! wrench is split into bounded rotor thrusts by the least-squares QP of
//! `hamnav_sim::RotorAllocator`, and the plant gets the wrench those thrusts make. Every
//! control step records whether a rotor was at a bound and the wrench deficit; the summary
//! counts the saturated steps and keeps the worst deficit. Off by default: the plant then
//! applies `u` exactly, as before. A failure of the allocation QP is an outcome, not an error:
//! the run ends with `actuator_error` and its outputs ([`ActuatorFailure`]).

use anyhow::{Result, bail};
use hamnav_sim::{Allocation, Multirotor, RotorAllocator, RotorLimits};
use nalgebra::Vector6;
use serde::{Deserialize, Serialize};

use crate::input::Input;

/// `[actuation]` of the scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuationConfig {
    /// Allocate the controller's wrench to bounded rotor thrusts (false: the plant applies the
    /// wrench exactly, the paper's `B = I`).
    pub rotor_limits: bool,
    /// Least thrust of each rotor, N.
    pub thrust_min_n: f64,
    /// Largest thrust of each rotor, N.
    pub thrust_max_n: f64,
    /// Priorities of `[f_x, f_y, f_z, tau_x / L, tau_y / L, tau_z / L]` (body frame, `L` the arm
    /// length) in the allocation's least squares [default: `hamnav_sim::DEFAULT_WRENCH_WEIGHTS`,
    /// the thrust-axis force and the torques before the lateral force].
    pub wrench_weights: [f64; 6],
}

impl Default for ActuationConfig {
    /// Off, with a Crazyflie-class motor's bounds (0 to 0.15 N per rotor) for when it is on.
    fn default() -> Self {
        let l = RotorLimits::default();
        Self {
            rotor_limits: false,
            thrust_min_n: l.thrust_min_n,
            thrust_max_n: l.thrust_max_n,
            wrench_weights: hamnav_sim::DEFAULT_WRENCH_WEIGHTS,
        }
    }
}

impl ActuationConfig {
    /// The bounds.
    pub fn limits(&self) -> RotorLimits {
        RotorLimits { thrust_min_n: self.thrust_min_n, thrust_max_n: self.thrust_max_n }
    }

    /// Checks the bounds (whether or not they are used); errors name the field and the value.
    pub fn validate(&self) -> Result<()> {
        if let Err(hamnav_sim::AllocationError::InvalidLimit { field, value, reason }) =
            self.limits().validate()
        {
            bail!("`actuation.{field}` = {value}: {reason}");
        }
        if let Some(w) = self.wrench_weights.iter().find(|w| !(w.is_finite() && **w > 0.0)) {
            bail!(
                "`actuation.wrench_weights` = {:?}: every weight must be positive and finite (found {w})",
                self.wrench_weights
            );
        }
        Ok(())
    }
}

/// What the actuators did over a run (`summary.json`'s `actuation`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ActuationSummary {
    /// Whether the wrench was allocated to bounded rotor thrusts.
    pub rotor_limits: bool,
    /// The bounds, N.
    pub thrust_min_n: f64,
    /// The bounds, N.
    pub thrust_max_n: f64,
    /// Control steps with at least one rotor at a bound.
    pub saturated_steps: u64,
    /// The first of them, s.
    pub first_saturated_s: Option<f64>,
    /// The largest force deficit `|f(A t) - f|`, N.
    pub max_force_deficit_n: f64,
    /// When it happened, s.
    pub max_force_deficit_s: Option<f64>,
    /// The largest torque deficit `|tau(A t) - tau|`, N m.
    pub max_torque_deficit_n_m: f64,
    /// When it happened, s.
    pub max_torque_deficit_s: Option<f64>,
    /// The largest rotor thrust used, N.
    pub max_thrust_n: f64,
}

/// The allocation QP failed for the controller's wrench: the run ends there with the outcome
/// `actuator_error` (`Actuation::apply` returns it inside its `anyhow::Error`, so the navigator
/// tells it from a real error with [`failure_message`]).
#[derive(Debug, thiserror::Error)]
#[error(
    "the rotor allocation failed at t = {t_s:.3} s for the wanted body wrench {wrench} \
     (force N, torque N m): {source}; stopped there",
    wrench = wrench_text(.wanted)
)]
pub(crate) struct ActuatorFailure {
    /// When, s.
    t_s: f64,
    /// The controller's wrench `[f_x, f_y, f_z, tau_x, tau_y, tau_z]`, body frame.
    wanted: Vec<f64>,
    /// What the allocator said.
    source: hamnav_sim::AllocationError,
}

fn wrench_text(w: &[f64]) -> String {
    let parts: Vec<String> = w.iter().map(|x| format!("{x:.6}")).collect();
    format!("[{}]", parts.join(", "))
}

/// The outcome's message when `e` is an [`ActuatorFailure`]; `e` itself otherwise.
pub(crate) fn failure_message(e: anyhow::Error) -> Result<String> {
    e.downcast::<ActuatorFailure>().map(|f| f.to_string())
}

/// The actuators of the plant: the allocator when rotor limits are on, and their record.
pub(crate) struct Actuation {
    allocator: Option<RotorAllocator>,
    summary: ActuationSummary,
    last: Option<Allocation>,
}

impl Actuation {
    /// The actuators of `robot` as `config` sets them.
    pub(crate) fn new(config: &ActuationConfig, robot: &Multirotor) -> Result<Self> {
        config.validate()?;
        let allocator = if config.rotor_limits {
            Some(RotorAllocator::with_weights(robot, config.limits(), config.wrench_weights)?)
        } else {
            None
        };
        Ok(Self {
            allocator,
            summary: ActuationSummary {
                rotor_limits: config.rotor_limits,
                thrust_min_n: config.thrust_min_n,
                thrust_max_n: config.thrust_max_n,
                ..ActuationSummary::default()
            },
            last: None,
        })
    }

    /// The wrench the plant gets for the controller's `wanted` wrench at `t_s`: `wanted` itself
    /// without rotor limits, else the wrench of the allocated thrusts (recorded). A failed
    /// allocation is an [`ActuatorFailure`] (see [`failure_message`]).
    pub(crate) fn apply(&mut self, t_s: f64, wanted: &Input) -> Result<Input> {
        let Some(allocator) = &self.allocator else { return Ok(*wanted) };
        // Rotor limits are refused up front for a robot not driven by its wrench.
        if wanted.len != 6 {
            bail!("rotor limits need a wrench-driven robot (6 inputs), the controller gave {}", wanted.len);
        }
        let w = Vector6::from_column_slice(wanted.as_slice());
        let a = allocator.allocate(&w).map_err(|source| ActuatorFailure {
            t_s,
            wanted: wanted.as_slice().to_vec(),
            source,
        })?;
        let s = &mut self.summary;
        if a.is_saturated() {
            s.saturated_steps += 1;
            s.first_saturated_s.get_or_insert(t_s);
        }
        if a.force_deficit_n > s.max_force_deficit_n {
            s.max_force_deficit_n = a.force_deficit_n;
            s.max_force_deficit_s = Some(t_s);
        }
        if a.torque_deficit_n_m > s.max_torque_deficit_n_m {
            s.max_torque_deficit_n_m = a.torque_deficit_n_m;
            s.max_torque_deficit_s = Some(t_s);
        }
        s.max_thrust_n = a.thrusts_n.iter().copied().fold(s.max_thrust_n, f64::max);
        let made = Input::from_slice(a.wrench.as_slice());
        self.last = Some(a);
        Ok(made)
    }

    /// Whether the plant would get less than `wanted` (a force or torque deficit of the
    /// allocation beyond [`crate::ACTUATION_TOLERANCE_N`]), without recording anything: the
    /// governor's check of a move's input. Always false without rotor limits; a failed
    /// allocation counts as a deficit.
    pub(crate) fn falls_short(&self, wanted: &Input) -> bool {
        let Some(allocator) = &self.allocator else { return false };
        if wanted.len != 6 {
            return true;
        }
        let w = Vector6::from_column_slice(wanted.as_slice());
        allocator.allocate(&w).map_or(true, |a| {
            a.force_deficit_n > crate::ACTUATION_TOLERANCE_N
                || a.torque_deficit_n_m > crate::ACTUATION_TOLERANCE_N
        })
    }

    /// With rotor limits, the wrench of each rotor at unit thrust (the columns of the mixing
    /// matrix `A`, wrench `= A t`) and the thrust bounds: the input set the plant can deliver,
    /// `{A t : t_min <= t <= t_max}`. `None` without rotor limits (any wrench is delivered).
    pub(crate) fn input_set(&self) -> Option<(Vec<Vector6<f64>>, RotorLimits)> {
        let allocator = self.allocator.as_ref()?;
        let n = allocator.rotors();
        let columns = (0..n)
            .map(|j| {
                let mut t = vec![0.0; n];
                t[j] = 1.0;
                allocator.wrench_of(&t)
            })
            .collect();
        Some((columns, allocator.limits()))
    }

    /// The allocation of the last step (none without rotor limits).
    pub(crate) fn last(&self) -> Option<&Allocation> {
        self.last.as_ref()
    }

    /// The record of the run.
    pub(crate) fn summary(&self) -> ActuationSummary {
        self.summary.clone()
    }
}
