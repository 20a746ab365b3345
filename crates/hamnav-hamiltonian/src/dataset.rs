//! Trajectory datasets `D = {t_0:N, q_0:N, zeta_0:N, u}` of section 2: windows of `N + 1`
//! samples recorded under one constant control, shifted to start at position 0 (section 3.1).
//!
//! The on-disk format (MCAP) is documented in `docs/dataset-format.md`.

use hamnav_lie::Vector12;
use nalgebra::{Vector3, Vector6};

/// One window of the dataset: `N + 1` samples under a constant control `u`.
#[derive(Clone, Debug, PartialEq)]
pub struct Window {
    /// Index of the flight this window comes from.
    pub flight: u32,
    /// Index of the window within its flight (in time order).
    pub index: u32,
    /// Sample times in seconds, strictly increasing (`N + 1`).
    pub t_s: Vec<f64>,
    /// Generalized coordinates `q = [p, r1, r2, r3]` (`N + 1`); positions start at 0.
    pub q: Vec<Vector12>,
    /// Body-frame generalized velocities `zeta = [v, w]` (`N + 1`).
    pub zeta: Vec<Vector6<f64>>,
    /// The constant control held over the window.
    pub u: Vec<f64>,
    /// The shift that was subtracted from every position of the window: the world position
    /// of sample `k` is `q[k][0..3] + position_offset_m`.
    pub position_offset_m: Vector3<f64>,
}

impl Window {
    /// The number of steps `N` (samples minus one).
    pub fn steps(&self) -> usize {
        self.t_s.len().saturating_sub(1)
    }
}

/// A set of windows with a common control dimension and number of steps.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Dataset {
    /// The windows, sorted by `(flight, index)`.
    pub windows: Vec<Window>,
}

impl Dataset {
    /// The control dimension (0 for an empty dataset).
    pub fn input_dim(&self) -> usize {
        self.windows.first().map_or(0, |w| w.u.len())
    }

    /// The number of steps `N` per window (0 for an empty dataset).
    pub fn steps(&self) -> usize {
        self.windows.first().map_or(0, Window::steps)
    }

    /// The number of windows `D`.
    pub fn len(&self) -> usize {
        self.windows.len()
    }

    /// Whether there are no windows.
    pub fn is_empty(&self) -> bool {
        self.windows.is_empty()
    }
}
