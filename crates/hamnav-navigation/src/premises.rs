//! Monitors of the premises under which Theorem 1 (and the certificates behind it: Lemma 1,
//! Proposition 1, the robust margin, the quadrotor's cascade) promises that the robot never
//! collides. They read the true world, so they are measurements of a simulated flight, never
//! inputs to the navigator (which knows the world only through its LiDAR).
//!
//! - **Distance**: Proposition 1 needs `dbar(g, O) <= d(g, O)` (eq. dyO's sensed distance a
//!   lower bound of the true one) at the point the method's margin uses: the governor `g` for
//!   the reference governor, the robot for the baselines. A control step whose sensed bound
//!   there exceeds the true distance is a violation; the worst excess and its time are kept.
//! - **Hold**: the certificates are continuous-time, the loop holds its input over a control
//!   period. The margin is charged, at each step, a bound `B` on how much the certified
//!   quantity (`2 H_d / k_p` for IDA-PBC, the certified radius squared of the robust margin or
//!   the quadrotor's cascade: the law's `energy_m2`) can rise over the period its input is
//!   held (`docs/held-input.md`). Over one period at the same reference, with the same `dbar`,
//!   the quantity must not rise by more than that `B`: a period over which it did is a
//!   violation (of the bound's own premises: the model, the actuation, the integrator); the
//!   worst excess over `B` is kept.
//! - **Actuation**: Lemma 1's matching needs the applied wrench to be the law's. A step whose
//!   rotor allocation left a deficit beyond [`ACTUATION_TOLERANCE_N`] (force in N or torque in
//!   N m) is a violation.
//!
//! - **Start ball**: the `known_free` distance counts the ball of `[start] free_radius_m`
//!   around the start as observed free; it holds when the true distance from the start to the
//!   obstacles is at least that radius.
//!
//! A premise violation is reported apart from the outcome: a flight can collide with every
//! premise held (the certificate is wrong), violate one and not collide (luck), both, or
//! neither. [`PremiseSummary`] is `summary.json`'s `premises`.

use serde::Serialize;

/// A wrench deficit larger than this (N, or N m for the torque) breaks Lemma 1's matching.
pub const ACTUATION_TOLERANCE_N: f64 = 1e-6;

/// One premise over a run: how many control steps violated it, by how much at worst, and when.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PremiseMonitor {
    /// Control steps (or periods) that violated it.
    pub violations: u64,
    /// The largest violation (m for the distance, m^2 for the hold, N for the actuation); 0
    /// when none.
    pub worst: f64,
    /// When the worst happened, s (none without a violation).
    pub worst_time_s: Option<f64>,
    /// When the first happened, s.
    pub first_time_s: Option<f64>,
}

impl Default for PremiseMonitor {
    fn default() -> Self {
        Self { violations: 0, worst: 0.0, worst_time_s: None, first_time_s: None }
    }
}

impl PremiseMonitor {
    /// Counts `amount` at `t_s` as a violation when it is positive.
    pub fn observe(&mut self, t_s: f64, amount: f64) {
        if amount > 0.0 {
            self.violations += 1;
            self.first_time_s.get_or_insert(t_s);
            if amount > self.worst {
                self.worst = amount;
                self.worst_time_s = Some(t_s);
            }
        }
    }

    /// Whether the premise held throughout.
    pub fn held(&self) -> bool {
        self.violations == 0
    }
}

/// How tight the sensed bound was: `dbar / d` at the monitored point over the control steps
/// whose true distance lies within the sensing range (beyond it `dbar` is truncated at `beta`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Tightness {
    /// The steps counted.
    pub steps: u64,
    /// The median of `dbar / d` (NaN without steps).
    pub median: f64,
    /// Its 5th percentile (NaN without steps).
    pub p5: f64,
}

impl Tightness {
    /// The tightness of the ratios `dbar / d` (sorted in place).
    pub fn of(ratios: &mut [f64]) -> Self {
        ratios.sort_by(f64::total_cmp);
        let at = |q: f64| {
            if ratios.is_empty() {
                return f64::NAN;
            }
            let pos = q * (ratios.len() - 1) as f64;
            let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
            ratios[lo] + (ratios[hi] - ratios[lo]) * (pos - lo as f64)
        };
        Self { steps: ratios.len() as u64, median: at(0.5), p5: at(0.05) }
    }
}

/// The start-ball premise: the ball the map assumed free against the true clearance.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StartBall {
    /// The ball's radius, m (0: nothing assumed).
    pub radius_m: f64,
    /// The true distance from the start to the obstacles, m.
    pub clearance_m: f64,
    /// Whether `clearance_m >= radius_m`.
    pub held: bool,
}

/// `summary.json`'s `premises`: every premise's monitor over the run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PremiseSummary {
    /// Where the distance premise is checked: "governor" (the reference governor's `g`) or
    /// "robot" (the baselines).
    pub point: &'static str,
    /// `dbar > d` at the point, m.
    pub distance: PremiseMonitor,
    /// The certified quantity's rise over a held control period, m^2.
    pub hold: PremiseMonitor,
    /// The rotor allocation's force deficit beyond the tolerance, N.
    pub actuation: PremiseMonitor,
    /// [`ACTUATION_TOLERANCE_N`].
    pub actuation_tolerance_n: f64,
    /// The start ball assumed free.
    pub start_ball: StartBall,
    /// `dbar / d` at the point.
    pub tightness: Tightness,
    /// Whether every premise held on every step.
    pub held: bool,
}

impl Default for PremiseSummary {
    fn default() -> Self {
        Self {
            point: "governor",
            distance: PremiseMonitor::default(),
            hold: PremiseMonitor::default(),
            actuation: PremiseMonitor::default(),
            actuation_tolerance_n: ACTUATION_TOLERANCE_N,
            start_ball: StartBall { radius_m: 0.0, clearance_m: f64::INFINITY, held: true },
            tightness: Tightness::of(&mut []),
            held: true,
        }
    }
}

/// The monitors while a run goes on.
#[derive(Clone, Debug)]
pub(crate) struct Premises {
    point: &'static str,
    distance: PremiseMonitor,
    hold: PremiseMonitor,
    actuation: PremiseMonitor,
    ratios: Vec<f64>,
    beta_m: f64,
    start_ball: StartBall,
}

impl Premises {
    /// Monitors for a run whose distance premise is checked at `point` ("governor" or "robot"),
    /// with sensing range `beta_m`, that assumed a free ball of `start_radius_m` around a start
    /// whose true clearance is `start_clearance_m`.
    pub(crate) fn new(point: &'static str, beta_m: f64, start_radius_m: f64, start_clearance_m: f64) -> Self {
        Self {
            start_ball: StartBall {
                radius_m: start_radius_m,
                clearance_m: start_clearance_m,
                held: start_clearance_m >= start_radius_m,
            },
            point,
            distance: PremiseMonitor::default(),
            hold: PremiseMonitor::default(),
            actuation: PremiseMonitor::default(),
            ratios: Vec::new(),
            beta_m,
        }
    }

    /// The distance premise at a control step: `sensed_m` (`dbar`, before the robot radius)
    /// against the true `true_m` at the same point.
    pub(crate) fn distance(&mut self, t_s: f64, sensed_m: f64, true_m: f64) {
        self.distance.observe(t_s, sensed_m - true_m);
        if true_m > 0.0 && true_m < self.beta_m {
            self.ratios.push(sensed_m / true_m);
        }
    }

    /// The hold premise over the period ending at `t_s`: the certified quantity's rise beyond
    /// the bound the margin was charged for it, `excess_m2`.
    pub(crate) fn hold(&mut self, t_s: f64, excess_m2: f64) {
        self.hold.observe(t_s, excess_m2);
    }

    /// The actuation premise at a control step: the allocation's deficits.
    pub(crate) fn actuation(&mut self, t_s: f64, force_deficit_n: f64, torque_deficit_n_m: f64) {
        if force_deficit_n > ACTUATION_TOLERANCE_N || torque_deficit_n_m > ACTUATION_TOLERANCE_N {
            self.actuation.observe(t_s, force_deficit_n.max(f64::MIN_POSITIVE));
        }
    }

    /// The summary.
    pub(crate) fn summary(mut self) -> PremiseSummary {
        let held = self.distance.held() && self.hold.held() && self.actuation.held() && self.start_ball.held;
        PremiseSummary {
            point: self.point,
            distance: self.distance,
            hold: self.hold,
            actuation: self.actuation,
            actuation_tolerance_n: ACTUATION_TOLERANCE_N,
            start_ball: self.start_ball,
            tightness: Tightness::of(&mut self.ratios),
            held,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_monitor_counts_positive_amounts_and_keeps_the_worst() {
        let mut m = PremiseMonitor::default();
        for (t, a) in [(0.0, -1.0), (1.0, 0.0), (2.0, 0.5), (3.0, 0.2), (4.0, 0.7), (5.0, -0.1)] {
            m.observe(t, a);
        }
        assert_eq!(m.violations, 3);
        assert_eq!((m.worst, m.worst_time_s, m.first_time_s), (0.7, Some(4.0), Some(2.0)));
        assert!(!m.held());
        assert!(PremiseMonitor::default().held());
    }

    #[test]
    fn tightness_is_the_median_and_fifth_percentile_within_range() {
        let mut p = Premises::new("governor", 10.0, 0.0, 1.0);
        for (i, d) in (1..=21).map(|i| (i, f64::from(i) * 0.4)) {
            // dbar = d * i / 21 for d < beta; the last steps are beyond the range.
            p.distance(f64::from(i), d * f64::from(i) / 21.0, d);
        }
        let s = p.summary();
        assert!(s.held && s.distance.held());
        // d = 0.4 i < 10 for i <= 24: every step counts, the ratios are i / 21.
        assert_eq!(s.tightness.steps, 21);
        assert!((s.tightness.median - 11.0 / 21.0).abs() < 1e-12);
        assert!((s.tightness.p5 - 2.0 / 21.0).abs() < 1e-12);
    }

    #[test]
    fn a_sensed_distance_beyond_the_truth_and_a_deficit_are_violations() {
        let mut p = Premises::new("robot", 30.0, 0.0, 1.0);
        p.distance(1.0, 0.5, 0.6);
        p.distance(2.0, 0.7, 0.6);
        p.hold(2.0, -1e-6);
        p.hold(3.0, 2e-7);
        p.actuation(3.0, 1e-7, 0.0);
        p.actuation(4.0, 0.2, 0.0);
        let s = p.summary();
        assert!(!s.held);
        assert_eq!((s.distance.violations, s.distance.worst_time_s), (1, Some(2.0)));
        assert!((s.distance.worst - 0.1).abs() < 1e-12);
        assert_eq!((s.hold.violations, s.hold.worst), (1, 2e-7));
        assert_eq!((s.actuation.violations, s.actuation.worst), (1, 0.2));
    }

    #[test]
    fn a_start_ball_larger_than_the_clearance_is_a_violation() {
        assert!(Premises::new("governor", 30.0, 1.0, 1.0).summary().held);
        let s = Premises::new("governor", 30.0, 1.0, 0.8).summary();
        assert!(!s.held && !s.start_ball.held);
        assert!(s.distance.held() && s.hold.held() && s.actuation.held());
    }
}
