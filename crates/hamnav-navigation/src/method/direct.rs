//! `direct`: the baseline without a safety layer. The same IDA-PBC controller (eq.
//! stab_ctrl_law) tracks a carrot that moves along the A* path at a fixed nominal speed
//! (`[direct] speed_m_s`), facing along the path (eq. rotRg with the point `lookahead_m` ahead
//! as `gbar`). The carrot ignores `Delta E`: nothing keeps the robot's energy within the sensed
//! distance, so this row shows what the governor buys.

use std::ops::ControlFlow;

use anyhow::Result;
use hamnav_control::Reference;
use hamnav_governor::{GovernorConfig, GovernorStatus};
use hamnav_hamiltonian::HamiltonianModel;
use nalgebra::{Matrix3, Point3};
use serde::{Deserialize, Serialize};

use super::contract::{ReferenceStep, SafetyMethod, StepContext};
use crate::flow::Flow;

/// `[direct]`: the carrot of the `direct` and `cbf-qp` methods.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CarrotConfig {
    /// The carrot's speed along the path, m/s [default: 0.5, about the governor's mean speed in
    /// the shipped forest and cluttered flights (0.50 and 0.36 m/s)].
    pub speed_m_s: f64,
    /// The point ahead on the path that sets the carrot's heading, m.
    pub lookahead_m: f64,
    /// The `cbf-qp` carrot waits while it is more than this ahead of the robot (a leash, so a
    /// robot the barrier holds back is not left with a reference far beyond the obstacle), m.
    /// The `direct` carrot has none: it moves at its speed whatever the robot does.
    pub cbf_max_lead_m: f64,
}

impl Default for CarrotConfig {
    fn default() -> Self {
        Self { speed_m_s: 0.5, lookahead_m: 0.5, cbf_max_lead_m: 1.0 }
    }
}

impl CarrotConfig {
    /// Checks the values; errors name the field and the value.
    pub fn validate(&self, section: &str) -> Result<()> {
        for (field, v) in [
            ("speed_m_s", self.speed_m_s),
            ("lookahead_m", self.lookahead_m),
            ("cbf_max_lead_m", self.cbf_max_lead_m),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 100.0) {
                anyhow::bail!("`{section}.{field}` = {v}: must be finite, > 0 and at most 100");
            }
        }
        Ok(())
    }
}

/// The point at arc length `s_m` along `path` (clamped to its ends).
pub(crate) fn point_at(path: &[Point3<f64>], s_m: f64) -> Point3<f64> {
    let mut left = s_m.max(0.0);
    for w in path.windows(2) {
        let d = (w[1] - w[0]).norm();
        if left <= d && d > 0.0 {
            return w[0] + (w[1] - w[0]) * (left / d);
        }
        left -= d;
    }
    path.last().copied().unwrap_or_else(Point3::origin)
}

/// The arc length of the point of `path` closest to `p`; of points within 1 mm of the closest
/// distance, the farthest along (a path planned from `p` may first step back to a voxel centre
/// and then pass through `p` again: the carrot must not go back with it).
pub(crate) fn closest_arc_length(path: &[Point3<f64>], p: &Point3<f64>) -> f64 {
    let mut candidates = Vec::with_capacity(path.len());
    let mut s0 = 0.0;
    for w in path.windows(2) {
        let d = w[1] - w[0];
        let len = d.norm();
        let t = if len > 0.0 { ((p - w[0]).dot(&d) / (len * len)).clamp(0.0, 1.0) } else { 0.0 };
        candidates.push(((w[0] + d * t - p).norm(), s0 + t * len));
        s0 += len;
    }
    let best = candidates.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
    candidates.iter().filter(|c| c.0 <= best + 1e-3).map(|c| c.1).fold(0.0, f64::max)
}

/// A reference point moving along the path at a fixed speed.
#[derive(Clone, Debug)]
pub(crate) struct Carrot {
    config: CarrotConfig,
    max_lead_m: f64,
    heading: GovernorConfig,
    s_m: f64,
    path_id: u64,
    position: Point3<f64>,
    rotation: Matrix3<f64>,
    reference: Reference,
}

impl Carrot {
    /// A carrot at `p0` facing `r0`, waiting while it leads the robot by more than
    /// `max_lead_m` (infinite: never).
    pub(crate) fn new(
        config: CarrotConfig,
        heading: GovernorConfig,
        p0: Point3<f64>,
        r0: Matrix3<f64>,
        max_lead_m: f64,
    ) -> Result<Self> {
        let reference = Reference::new(p0.coords, r0)?;
        Ok(Self {
            config,
            max_lead_m,
            heading,
            s_m: 0.0,
            path_id: u64::MAX,
            position: p0,
            rotation: r0,
            reference,
        })
    }

    /// The reference in force.
    pub(crate) fn reference(&self) -> &Reference {
        &self.reference
    }

    /// The carrot's position.
    pub(crate) fn position(&self) -> Point3<f64> {
        self.position
    }

    /// The carrot's rotation.
    pub(crate) fn rotation(&self) -> Matrix3<f64> {
        self.rotation
    }

    /// Moves the carrot `speed dt` along the path (on a new path, which the loop plans from the
    /// carrot's position, from the carrot's closest point). Returns the status and the heading
    /// point.
    pub(crate) fn advance(
        &mut self,
        path: &[Point3<f64>],
        path_id: u64,
        dt_s: f64,
        robot_m: &Point3<f64>,
    ) -> Result<(GovernorStatus, Point3<f64>)> {
        if path.is_empty() {
            return Ok((GovernorStatus::HoldingNoPath, self.position));
        }
        if path_id != self.path_id {
            // A new path (planned from near the carrot: its first point may be a snapped voxel
            // centre): continue from the carrot's closest point on it, not from its start, so
            // replanning never moves the carrot backwards.
            self.path_id = path_id;
            self.s_m = closest_arc_length(path, &self.position);
        }
        let length = hamnav_governor::path_length_m(path);
        if (self.position - robot_m).norm() <= self.max_lead_m {
            self.s_m = (self.s_m + self.config.speed_m_s * dt_s).min(length);
        }
        let p = point_at(path, self.s_m);
        let ahead = point_at(path, self.s_m + self.config.lookahead_m);
        self.rotation = self.heading.lift(&p, &ahead, &self.rotation);
        self.position = p;
        self.reference = Reference::new(p.coords, self.rotation)?;
        let status =
            if self.s_m >= length { GovernorStatus::PathEndInReach } else { GovernorStatus::Tracking };
        Ok((status, ahead))
    }

    /// Moves the carrot and evaluates the controller there (`Delta E` at the carrot, for the
    /// record).
    pub(crate) fn step<M: HamiltonianModel>(
        &mut self,
        ctx: &mut StepContext<'_, M>,
    ) -> Result<Flow<ReferenceStep>> {
        let robot = Point3::from(ctx.x.position());
        let (status, ahead) = self.advance(ctx.path, ctx.path_id, ctx.dt_s, &robot)?;
        let reference = self.reference;
        let dbar = ctx.sensed_m(&self.position)?;
        let applied = match ctx.control(&reference, dbar, "carrot") {
            ControlFlow::Continue(o) => o,
            ControlFlow::Break(end) => return Ok(ControlFlow::Break(end)),
        };
        Ok(ControlFlow::Continue(ReferenceStep {
            applied,
            projected_goal_m: ahead,
            local_safe_radius_m: 0.0,
            status: status.into(),
            accepted: true,
            shortened: false,
        }))
    }
}

/// The `direct` method: the carrot alone.
pub(crate) struct DirectMethod {
    carrot: Carrot,
}

impl DirectMethod {
    pub(crate) fn new(carrot: Carrot) -> Self {
        Self { carrot }
    }
}

impl<M: HamiltonianModel> SafetyMethod<M> for DirectMethod {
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
}
