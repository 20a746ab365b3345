//! Zero-order-hold flights, the data-collection scheme of section 3.2: a controller runs at
//! a low rate (24 Hz in the paper's setting) and holds its output while the state is
//! sampled `N` times (at 120 Hz, `N = 5`), so each hold gives one window of `N + 1`
//! samples under one constant control `u`, as the dataset `D` of section 2 requires.

use hamnav_hamiltonian::{HamiltonianModel, Integrator, VelocityState};
use nalgebra::Vector6;

use crate::simulator::{SimError, Simulator, SimulatorConfig};

/// The timing of a zero-order-hold flight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HoldSchedule {
    control_rate_hz: f64,
    samples_per_hold: u32,
    physics_steps_per_sample: u32,
}

impl HoldSchedule {
    /// A schedule from the controller rate, the sample rate (an integer multiple `N` of the
    /// controller rate) and the number of physics steps per sample.
    pub fn from_rates(
        control_rate_hz: f64,
        sample_rate_hz: f64,
        physics_steps_per_sample: u32,
    ) -> Result<Self, SimError> {
        for (field, v) in [("control_rate_hz", control_rate_hz), ("sample_rate_hz", sample_rate_hz)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::InvalidParameter {
                    field,
                    value: format!("{v}"),
                    reason: "must be positive and finite",
                });
            }
        }
        let ratio = sample_rate_hz / control_rate_hz;
        let n = ratio.round();
        if n < 1.0 || (ratio - n).abs() > 1e-9 * ratio || n > u32::MAX as f64 {
            return Err(SimError::InvalidParameter {
                field: "sample_rate_hz",
                value: format!("{sample_rate_hz}"),
                reason: "must be a whole multiple (>= 1) of control_rate_hz",
            });
        }
        if physics_steps_per_sample == 0 {
            return Err(SimError::InvalidParameter {
                field: "physics_steps_per_sample",
                value: "0".into(),
                reason: "must be at least 1",
            });
        }
        Ok(Self { control_rate_hz, samples_per_hold: n as u32, physics_steps_per_sample })
    }

    /// The controller rate in Hz.
    pub fn control_rate_hz(&self) -> f64 {
        self.control_rate_hz
    }

    /// The number of sample intervals per hold, `N`.
    pub fn samples_per_hold(&self) -> u32 {
        self.samples_per_hold
    }

    /// Physics steps per sample interval.
    pub fn physics_steps_per_sample(&self) -> u32 {
        self.physics_steps_per_sample
    }

    /// The sample rate in Hz (`N` times the controller rate).
    pub fn sample_rate_hz(&self) -> f64 {
        self.control_rate_hz * self.samples_per_hold as f64
    }

    /// The physics rate in Hz.
    pub fn physics_rate_hz(&self) -> f64 {
        self.sample_rate_hz() * self.physics_steps_per_sample as f64
    }

    /// The hold (control period) in seconds.
    pub fn hold_s(&self) -> f64 {
        1.0 / self.control_rate_hz
    }

    /// Simulator settings with this schedule's physics rate.
    pub fn simulator_config(&self, integrator: Integrator) -> SimulatorConfig {
        SimulatorConfig { physics_rate_hz: self.physics_rate_hz(), integrator }
    }
}

/// A recorded zero-order-hold flight: `holds * N + 1` samples and one control per hold.
/// Hold `k` covers samples `k N ..= (k + 1) N`; its last sample is the first of hold `k + 1`.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedFlight {
    /// Sample intervals per hold, `N`.
    pub samples_per_hold: usize,
    /// Sample times (s), from the simulator's step counter.
    pub t_s: Vec<f64>,
    /// Sampled states.
    pub states: Vec<VelocityState>,
    /// The control held over each hold.
    pub controls: Vec<Vector6<f64>>,
}

impl RecordedFlight {
    /// The number of holds.
    pub fn holds(&self) -> usize {
        self.controls.len()
    }

    /// The sample indices of hold `k` (`N + 1` samples).
    pub fn hold_samples(&self, k: usize) -> std::ops::RangeInclusive<usize> {
        k * self.samples_per_hold..=(k + 1) * self.samples_per_hold
    }
}

/// Flies `holds` holds from the simulator's current state: at the start of each hold the
/// policy maps the state to a control, which is held for `N` samples of
/// `physics_steps_per_sample` physics steps each. The simulator's rate must match the
/// schedule's physics rate.
pub fn fly_holds<M, P>(
    sim: &mut Simulator<M>,
    schedule: &HoldSchedule,
    holds: usize,
    mut policy: P,
) -> Result<RecordedFlight, SimError>
where
    M: HamiltonianModel,
    P: FnMut(&VelocityState) -> Vector6<f64>,
{
    let want = schedule.physics_rate_hz();
    if (sim.physics_rate_hz() - want).abs() > 1e-12 * want {
        return Err(SimError::InvalidParameter {
            field: "physics_rate_hz",
            value: format!("{}", sim.physics_rate_hz()),
            reason: "must equal the hold schedule's physics rate",
        });
    }
    let n = schedule.samples_per_hold as usize;
    let mut t_s = Vec::with_capacity(holds * n + 1);
    let mut states = Vec::with_capacity(holds * n + 1);
    let mut controls = Vec::with_capacity(holds);
    t_s.push(sim.time_s());
    states.push(*sim.state());
    for _ in 0..holds {
        let u = policy(sim.state());
        sim.set_input(u.as_slice())?;
        controls.push(u);
        for _ in 0..n {
            sim.step_n(schedule.physics_steps_per_sample as u64);
            t_s.push(sim.time_s());
            states.push(*sim.state());
        }
    }
    Ok(RecordedFlight { samples_per_hold: n, t_s, states, controls })
}
