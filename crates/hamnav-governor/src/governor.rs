//! The reference governor of section 4.2: the first-order system `g' = -k_g (g - gbar)`
//! (eq. governor, with input `u_g = gbar`), the local safe set
//! `LS = {q : |q - g|^2 <= Delta E / (1 + eps)}`, the local projected goal `gbar` of
//! Definition 1 (eq. lpg) on a piecewise-linear path, and the lifting map
//! `x* = l(g, gbar)` of eq. (lift_funcs) with the orientation `R*(g, gbar)` of eq. (rotRg)
//! (or, beyond the paper, `Lifting::Level`: the heading of eq. rotRg without its pitch).
//!
//! Integration is exact for a held `gbar`: `g(t + dt) = gbar + (g(t) - gbar) e^{-k_g dt}`, so `g`
//! moves along the chord from `g` to `gbar`, which lies in the (convex) local safe set.
//! When `Delta E <= 0` the local safe set shrinks to `{g}` and the governor holds still, as in the
//! proof of Theorem 1.

use hamnav_lie::{Pose, Vector12, coords_from_pose};
use nalgebra::{Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{GovernorError, finite, finite_point, non_negative, positive};

/// What `R*` is when the direction `c1 = (gbar - g) / |gbar - g|` is parallel to `e3`
/// (the first case of eq. rotRg).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VerticalHeading {
    /// `R* = I`, as eq. (rotRg) states.
    #[default]
    Identity,
    /// Keep the last `R*` (avoids a heading jump on vertical path segments).
    KeepLast,
}

/// Which orientation the lifting map `l(g, gbar)` (eq. lift_funcs) gives the reference.
///
/// Proposition 1 holds for any fixed `R*`, so the choice does not change the guarantee; it
/// changes what the controller is asked to hold. The paper's `R*` points body x along
/// `gbar - g`, so it pitches (and rolls nothing) whenever the path climbs or descends: a
/// fully-actuated robot holds any attitude with unbounded rotors, but a hexarotor with
/// bounded, fixed-tilt rotors makes little force across its thrust axis, and a pitched thrust
/// axis has a horizontal part it must cancel with that force.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Lifting {
    /// `R*` of eq. (rotRg): body x along `gbar - g`.
    #[default]
    Paper,
    /// `R*` level (body z along `e3`) with the heading of eq. (rotRg): body x along the
    /// horizontal part of `gbar - g`. The paper's degenerate cases keep their meaning: `g =
    /// gbar` keeps the last `R*`, and a vertical `gbar - g` gives `I` or the last `R*` as
    /// [`VerticalHeading`] says.
    Level,
}

impl Lifting {
    /// `R*(g, gbar)` under this lifting: [`lifted_rotation`], or for [`Lifting::Level`] the
    /// paper's heading with no pitch ([`pitch_limited_rotation`] with a zero limit: `c1 = h /
    /// |h|`, `h` the horizontal part of `gbar - g`, `c2 = e3 x c1`, `c3 = e3`).
    pub fn rotation(
        self,
        g: &Point3<f64>,
        gbar: &Point3<f64>,
        previous: &Matrix3<f64>,
        heading_hold_distance_m: f64,
        vertical: VerticalHeading,
    ) -> Matrix3<f64> {
        match self {
            Self::Paper => lifted_rotation(g, gbar, previous, heading_hold_distance_m, vertical),
            Self::Level => pitch_limited_rotation(g, gbar, previous, heading_hold_distance_m, vertical, 0.0),
        }
    }
}

/// Parameters of the governor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GovernorConfig {
    /// Governor gain `k_g > 0` of eq. (governor), 1/s (paper: 1.0).
    pub k_g: f64,
    /// `eps > 0` of the local safe set: radius^2 = Delta E / (1 + eps).
    pub eps: f64,
    /// When `|gbar - g|` is at most this many metres, `R*` keeps its last value (the `g = gbar`
    /// case of eq. rotRg). Must be >= 0.
    pub heading_hold_distance_m: f64,
    /// `R*` when `c1` is parallel to `e3`.
    pub vertical_heading: VerticalHeading,
    /// The orientation of the lifted reference: `paper` (eq. rotRg) or `level` (its heading,
    /// no pitch).
    pub lifting: Lifting,
    /// With `lifting = "paper"`: the largest pitch of `R*`, rad, in `[0, pi/2]`; a steeper
    /// `gbar - g` gets the paper's heading pitched by this much (`pi/2`, the default: no limit,
    /// eq. rotRg as it is; 0: the level `R*`). For bounded rotors, which hold only a small pitch
    /// against gravity (docs/robustness.md).
    pub max_pitch_rad: f64,
}

impl Default for GovernorConfig {
    fn default() -> Self {
        Self {
            k_g: 1.0,
            eps: 0.1,
            heading_hold_distance_m: 1e-6,
            vertical_heading: VerticalHeading::Identity,
            lifting: Lifting::Paper,
            max_pitch_rad: std::f64::consts::FRAC_PI_2,
        }
    }
}

impl GovernorConfig {
    /// Checks every field; the error names the field and its value.
    pub fn validate(&self) -> Result<(), GovernorError> {
        positive("k_g", self.k_g)?;
        positive("eps", self.eps)?;
        non_negative("heading_hold_distance_m", self.heading_hold_distance_m)?;
        non_negative("max_pitch_rad", self.max_pitch_rad)?;
        if self.max_pitch_rad > std::f64::consts::FRAC_PI_2 {
            return Err(GovernorError::OutOfRange {
                field: "max_pitch_rad",
                value: self.max_pitch_rad,
                reason: "must be at most pi/2 (no limit)",
            });
        }
        Ok(())
    }

    /// `R*(g, gbar)` of this configuration: the lifting, its degenerate cases and the pitch
    /// limit ([`Lifting::rotation`], [`pitch_limited_rotation`]).
    pub fn lift(&self, g: &Point3<f64>, gbar: &Point3<f64>, previous: &Matrix3<f64>) -> Matrix3<f64> {
        let (hold, vertical) = (self.heading_hold_distance_m, self.vertical_heading);
        match self.lifting {
            Lifting::Paper if self.max_pitch_rad < std::f64::consts::FRAC_PI_2 => {
                pitch_limited_rotation(g, gbar, previous, hold, vertical, self.max_pitch_rad)
            }
            lifting => lifting.rotation(g, gbar, previous, hold, vertical),
        }
    }
}

/// The local projected goal of Definition 1 on a polyline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectedGoal {
    /// The point `gbar = r(sigma*)`.
    pub point: Point3<f64>,
    /// Index `i` of the segment `path[i] -> path[i + 1]` it lies on (0 for a one-point path).
    pub segment: usize,
    /// Its parameter on that segment, in `[0, 1]`.
    pub t: f64,
    /// Its arc-length parameter `sigma* in [0, 1]` along the whole path (1 for a path of zero
    /// length).
    pub sigma: f64,
}

/// The local projected goal (eq. lpg): the point of the polyline `path` with the largest
/// arc-length parameter `sigma` inside the closed ball of `radius_m` around `center`, computed
/// exactly from sphere-segment intersections. `None` if no point of the path lies in the ball
/// (or the path is empty). The returned point is guaranteed to satisfy
/// `|point - center|^2 <= radius_m^2` in floating point.
pub fn local_projected_goal(
    path: &[Point3<f64>],
    center: &Point3<f64>,
    radius_m: f64,
) -> Option<ProjectedGoal> {
    if path.is_empty() || radius_m.is_nan() || radius_m < 0.0 {
        return None;
    }
    let r2 = radius_m * radius_m;
    let inside = |p: &Point3<f64>| (p - center).norm_squared() <= r2;
    if path.len() == 1 {
        return inside(&path[0]).then_some(ProjectedGoal { point: path[0], segment: 0, t: 1.0, sigma: 1.0 });
    }
    // Cumulative arc length, for sigma.
    let mut cumulative = Vec::with_capacity(path.len());
    let mut total = 0.0;
    cumulative.push(0.0);
    for w in path.windows(2) {
        total += (w[1] - w[0]).norm();
        cumulative.push(total);
    }
    let sigma_of = |seg: usize, t: f64| {
        if total > 0.0 {
            ((cumulative[seg] + t * (cumulative[seg + 1] - cumulative[seg])) / total).min(1.0)
        } else {
            1.0
        }
    };
    for seg in (0..path.len() - 1).rev() {
        let a = path[seg];
        let d = path[seg + 1] - a;
        let f = a - center;
        let qa = d.norm_squared();
        let qc = f.norm_squared() - r2;
        if qa == 0.0 {
            if qc <= 0.0 {
                return Some(ProjectedGoal {
                    point: path[seg + 1],
                    segment: seg,
                    t: 1.0,
                    sigma: sigma_of(seg, 1.0),
                });
            }
            continue;
        }
        let half_b = f.dot(&d);
        let disc = half_b * half_b - qa * qc;
        if disc < 0.0 {
            continue;
        }
        let sq = disc.sqrt();
        // Numerically stable roots of qa t^2 + 2 half_b t + qc = 0.
        let q = -(half_b + half_b.signum() * sq);
        // q == 0 only when half_b == 0 and disc == 0, i.e. qc == 0: tangent at t = 0.
        let (mut t0, mut t1) = if q != 0.0 { (q / qa, qc / q) } else { (0.0, 0.0) };
        if t0 > t1 {
            std::mem::swap(&mut t0, &mut t1);
        }
        if t1 < 0.0 || t0 > 1.0 {
            continue;
        }
        let lo = t0.max(0.0);
        let hi = t1.min(1.0);
        let at = |t: f64| if t >= 1.0 { path[seg + 1] } else { a + d * t };
        if inside(&at(hi)) {
            return Some(ProjectedGoal { point: at(hi), segment: seg, t: hi, sigma: sigma_of(seg, hi) });
        }
        // Rounding put the exact crossing a hair outside: bisect towards the point of the
        // interval closest to the centre, which is inside unless the segment only grazes the
        // sphere within rounding error.
        let mut t_in = (-half_b / qa).clamp(lo, hi);
        if !inside(&at(t_in)) {
            if inside(&at(lo)) {
                t_in = lo;
            } else {
                continue;
            }
        }
        let mut t_out = hi;
        for _ in 0..64 {
            let mid = 0.5 * (t_in + t_out);
            if mid <= t_in || mid >= t_out {
                break;
            }
            if inside(&at(mid)) {
                t_in = mid;
            } else {
                t_out = mid;
            }
        }
        return Some(ProjectedGoal { point: at(t_in), segment: seg, t: t_in, sigma: sigma_of(seg, t_in) });
    }
    None
}

/// `R*(g, gbar)` of eq. (rotRg): columns `c1 = (gbar - g)/|gbar - g|`,
/// `c2 = e3 x c1 / |e3 x c1|`, `c3 = c1 x c2 / |c1 x c2|`. When `|gbar - g| <=
/// heading_hold_distance_m` it returns `previous` (the paper's "most recent backup"); when `c1`
/// is parallel to `e3` it returns `I` or `previous` as `vertical` says.
pub fn lifted_rotation(
    g: &Point3<f64>,
    gbar: &Point3<f64>,
    previous: &Matrix3<f64>,
    heading_hold_distance_m: f64,
    vertical: VerticalHeading,
) -> Matrix3<f64> {
    let d = gbar - g;
    let n = d.norm();
    if n.is_nan() || n <= heading_hold_distance_m || n == 0.0 {
        return *previous;
    }
    let c1 = d / n;
    let e3_cross = Vector3::new(-c1.y, c1.x, 0.0);
    let m = e3_cross.norm();
    if m <= 1e-12 {
        return match vertical {
            VerticalHeading::Identity => Matrix3::identity(),
            VerticalHeading::KeepLast => *previous,
        };
    }
    let c2 = e3_cross / m;
    let c3 = c1.cross(&c2);
    let c3 = c3 / c3.norm();
    Matrix3::from_columns(&[c1, c2, c3])
}

/// `R*` of eq. (rotRg) with its pitch limited to `max_pitch_rad`: when the elevation of
/// `gbar - g` above the horizontal is within `+-max_pitch_rad` this is [`lifted_rotation`]
/// exactly; otherwise `c1 = cos(a) h / |h| + sin(a) e3` with `a` the elevation clamped to the
/// limit, `c2 = e3 x c1 / |e3 x c1|` (eq. rotRg's), `c3 = c1 x c2`. The degenerate cases are
/// the paper's.
pub fn pitch_limited_rotation(
    g: &Point3<f64>,
    gbar: &Point3<f64>,
    previous: &Matrix3<f64>,
    heading_hold_distance_m: f64,
    vertical: VerticalHeading,
    max_pitch_rad: f64,
) -> Matrix3<f64> {
    let d = gbar - g;
    let m = d.x.hypot(d.y);
    let elevation = d.z.atan2(m);
    if elevation.is_nan() || elevation.abs() <= max_pitch_rad {
        return lifted_rotation(g, gbar, previous, heading_hold_distance_m, vertical);
    }
    let n = d.norm();
    if n <= heading_hold_distance_m || n == 0.0 || m / n <= 1e-12 {
        // The paper's degenerate cases (g = gbar, vertical).
        return lifted_rotation(g, gbar, previous, heading_hold_distance_m, vertical);
    }
    let a = elevation.clamp(-max_pitch_rad, max_pitch_rad);
    let h = Vector3::new(d.x / m, d.y / m, 0.0);
    let c1 = h * a.cos() + Vector3::z() * a.sin();
    let c2 = Vector3::new(-h.y, h.x, 0.0);
    let c3 = c1.cross(&c2);
    Matrix3::from_columns(&[c1, c2, c3 / c3.norm()])
}

/// What the governor did in one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GovernorStatus {
    /// `gbar` is an interior point of the path and `g` moved towards it.
    Tracking,
    /// `gbar` is the path's last point (the goal is inside the local safe set).
    PathEndInReach,
    /// `Delta E <= 0`: the local safe set is `{g}`; `g` held still.
    HoldingNoMargin,
    /// No point of the path lies in the local safe set; `g` held still.
    HoldingPathOutOfReach,
    /// The path is empty; `g` held still.
    HoldingNoPath,
}

impl GovernorStatus {
    /// Whether `g` held still this step.
    pub fn is_holding(self) -> bool {
        matches!(self, Self::HoldingNoMargin | Self::HoldingPathOutOfReach | Self::HoldingNoPath)
    }
}

/// The result of [`Governor::step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GovernorStep {
    /// The local projected goal `gbar` used as the governor input (equal to the old `g` when
    /// holding).
    pub projected_goal: Point3<f64>,
    /// Arc-length parameter of `gbar` on the path (`None` when holding).
    pub sigma: Option<f64>,
    /// Radius of the local safe set, `sqrt(max(Delta E, 0) / (1 + eps))`, metres.
    pub local_safe_radius_m: f64,
    /// The governor state after the step.
    pub position: Point3<f64>,
    /// The lifted reference `x* = l(g, gbar)` (eq. lift_funcs): `p* = g`, `R*` of eq. (rotRg);
    /// its momentum is zero.
    pub reference: Pose,
    /// What happened.
    pub status: GovernorStatus,
}

impl GovernorStep {
    /// The reference generalized coordinates `q* = [p*, r1*, r2*, r3*]` (rows of `R*`).
    pub fn reference_coords(&self) -> Vector12 {
        coords_from_pose(&self.reference.translation, &self.reference.rotation)
    }
}

/// The governor: state `g`, the last `R*` and the parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Governor {
    config: GovernorConfig,
    position: Point3<f64>,
    rotation: Matrix3<f64>,
}

impl Governor {
    /// A governor at `g0` (Theorem 1 asks for `g0 = r(0) = p(t0)`) with `R* = initial_rotation`
    /// (used until `g` and `gbar` first differ; pass the robot's attitude or `I`).
    pub fn new(
        config: GovernorConfig,
        g0: Point3<f64>,
        initial_rotation: Matrix3<f64>,
    ) -> Result<Self, GovernorError> {
        config.validate()?;
        finite_point("g0", &g0)?;
        for v in initial_rotation.iter() {
            finite(|| "initial_rotation".to_string(), *v)?;
        }
        Ok(Self { config, position: g0, rotation: initial_rotation })
    }

    /// The parameters.
    pub fn config(&self) -> &GovernorConfig {
        &self.config
    }

    /// The governor state `g`.
    pub fn position(&self) -> Point3<f64> {
        self.position
    }

    /// The last `R*`.
    pub fn rotation(&self) -> Matrix3<f64> {
        self.rotation
    }

    /// The current reference pose `(p* = g, R*)`.
    pub fn reference(&self) -> Pose {
        Pose::new(self.rotation, self.position.coords)
    }

    /// One step of `dt_s` seconds: computes the local safe set from `delta_e` (the dynamic safety
    /// margin of eq. pbf, evaluated by the caller), the local projected goal on `path`, integrates
    /// eq. (governor) exactly with `gbar` held, and lifts the new `g` with `l(g, gbar)`.
    /// Errors only for non-finite `delta_e`, path points, or a negative / non-finite `dt_s`.
    pub fn step(
        &mut self,
        path: &[Point3<f64>],
        delta_e: f64,
        dt_s: f64,
    ) -> Result<GovernorStep, GovernorError> {
        finite(|| "delta_e".to_string(), delta_e)?;
        non_negative("dt_s", dt_s)?;
        for (i, p) in path.iter().enumerate() {
            for (axis, v) in ["x", "y", "z"].iter().zip(p.iter()) {
                finite(|| format!("path[{i}].{axis}"), *v)?;
            }
        }
        let g = self.position;
        let hold = |this: &Self, status, radius| GovernorStep {
            projected_goal: g,
            sigma: None,
            local_safe_radius_m: radius,
            position: g,
            reference: this.reference(),
            status,
        };
        if delta_e <= 0.0 {
            return Ok(hold(self, GovernorStatus::HoldingNoMargin, 0.0));
        }
        let radius = (delta_e / (1.0 + self.config.eps)).sqrt();
        if path.is_empty() {
            return Ok(hold(self, GovernorStatus::HoldingNoPath, radius));
        }
        let Some(goal) = local_projected_goal(path, &g, radius) else {
            return Ok(hold(self, GovernorStatus::HoldingPathOutOfReach, radius));
        };
        let gbar = goal.point;
        let decay = (-self.config.k_g * dt_s).exp();
        let new_g = gbar + (g - gbar) * decay;
        self.rotation = self.config.lift(&new_g, &gbar, &self.rotation);
        self.position = new_g;
        let at_end = goal.segment + 2 >= path.len() && goal.t >= 1.0;
        Ok(GovernorStep {
            projected_goal: gbar,
            sigma: Some(goal.sigma),
            local_safe_radius_m: radius,
            position: new_g,
            reference: self.reference(),
            status: if at_end { GovernorStatus::PathEndInReach } else { GovernorStatus::Tracking },
        })
    }

    /// Sets the last `R*` (e.g. a rotation part-way to the lifted one, for a shortened step).
    /// Errors unless `rotation` is finite.
    pub fn set_rotation(&mut self, rotation: Matrix3<f64>) -> Result<(), GovernorError> {
        for v in rotation.iter() {
            finite(|| "rotation".to_string(), *v)?;
        }
        self.rotation = rotation;
        Ok(())
    }

    /// Moves the governor to `g` (e.g. after a reset), keeping `R*`.
    pub fn set_position(&mut self, g: Point3<f64>) -> Result<(), GovernorError> {
        self.position = finite_point("g", &g)?;
        Ok(())
    }
}
