//! The evaluation's outputs: one [`Row`] per flight in `eval.csv`, and `eval.md`, per family and
//! method the success, collision, timeout and other rates with 95% Wilson score intervals, the
//! time to goal (mean and 95th percentile over the successful flights), the least clearance,
//! and how many flights violated each premise of the safety certificate (`summary.json`'s
//! `premises`: the distance bound, the held input, the actuation), apart from the outcome, and
//! how tight the distance bound was (`dbar / d` at the premise's point: the medians over the
//! flights of each flight's median and 5th percentile).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result, bail};

use crate::navigate::Summary;

/// The columns of `eval.csv`, in order.
pub const COLUMNS: [&str; 18] = [
    "family",
    "seed",
    "method",
    "model",
    "status",
    "time_to_goal_s",
    "path_length_m",
    "min_clearance_m",
    "min_delta_e",
    "distance_premise_steps",
    "max_distance_excess_m",
    "hold_premise_steps",
    "max_hold_excess_m2",
    "actuation_premise_steps",
    "tightness_median",
    "tightness_p5",
    "control_us_per_step",
    "wall_s",
];

/// One flight of the evaluation.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// The world family.
    pub family: String,
    /// The world's seed.
    pub seed: u64,
    /// The method (`governor`, `direct`, `cbf-qp`).
    pub method: String,
    /// The model (`learned`, `true`).
    pub model: String,
    /// The flight's status (`summary.json`'s).
    pub status: String,
    /// Time to goal (empty unless reached), s.
    pub time_to_goal_s: Option<f64>,
    /// Flown length, m.
    pub path_length_m: f64,
    /// Least true distance less the robot radius, m.
    pub min_clearance_m: f64,
    /// Least `Delta E`, m^2.
    pub min_delta_e: f64,
    /// Control steps whose sensed bound exceeded the true distance at the premise's point
    /// (`summary.json`'s `premises.distance`).
    pub distance_premise_steps: u64,
    /// The largest excess `dbar - d` there (0 when none), m.
    pub max_distance_excess_m: f64,
    /// Control periods over which the certified quantity rose at a held reference.
    pub hold_premise_steps: u64,
    /// The largest rise beyond the bound charged for it in the margin (0 when none), m^2.
    pub max_hold_excess_m2: f64,
    /// Control steps whose applied wrench fell short of the law's (rotor limits).
    pub actuation_premise_steps: u64,
    /// The median over the flight's control steps of `dbar / d` at the premise's point, within
    /// the sensing range (`summary.json`'s `premises.tightness`; NaN without such a step).
    pub tightness_median: f64,
    /// Its 5th percentile.
    pub tightness_p5: f64,
    /// Controller and safety-method compute per control step, microseconds (measured; empty
    /// when timing is off).
    pub control_us_per_step: Option<f64>,
    /// Wall time of the flight, s (measured; empty when timing is off).
    pub wall_s: Option<f64>,
}

fn opt(v: Option<f64>) -> String {
    v.map_or(String::new(), |x| format!("{x}"))
}

impl Row {
    /// The row of a flown flight: its key (`method` names the row: `governor`, or a sweep's
    /// `governor-robust`), the outcome and the premise monitors from its summary, the timing
    /// columns only when `timing` is on.
    pub fn from_summary(
        family: &str,
        seed: u64,
        method: &str,
        model: &str,
        s: &Summary,
        timing: Timing,
    ) -> Self {
        let on = timing == Timing::On;
        let control_s = s.stage_seconds.control_s + s.stage_seconds.governor_s;
        Self {
            family: family.to_string(),
            seed,
            method: method.to_string(),
            model: model.to_string(),
            status: s.status.as_str().to_string(),
            time_to_goal_s: s.time_to_goal_s,
            path_length_m: s.path_length_m,
            min_clearance_m: s.min_clearance_m,
            min_delta_e: s.min_delta_e,
            distance_premise_steps: s.premises.distance.violations,
            max_distance_excess_m: s.premises.distance.worst,
            hold_premise_steps: s.premises.hold.violations,
            max_hold_excess_m2: s.premises.hold.worst,
            actuation_premise_steps: s.premises.actuation.violations,
            tightness_median: s.premises.tightness.median,
            tightness_p5: s.premises.tightness.p5,
            control_us_per_step: on.then(|| 1e6 * control_s / (s.control_steps.max(1) as f64)),
            wall_s: on.then_some(s.wall_s),
        }
    }

    /// The flight's key: family, seed, method, model.
    pub fn key(&self) -> (String, u64, String, String) {
        (self.family.clone(), self.seed, self.method.clone(), self.model.clone())
    }

    /// The row's CSV line (without the newline). Floats use Rust's shortest round-trip form,
    /// so the same flight gives the same bytes.
    pub fn to_csv(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.family,
            self.seed,
            self.method,
            self.model,
            self.status,
            opt(self.time_to_goal_s),
            self.path_length_m,
            self.min_clearance_m,
            self.min_delta_e,
            self.distance_premise_steps,
            self.max_distance_excess_m,
            self.hold_premise_steps,
            self.max_hold_excess_m2,
            self.actuation_premise_steps,
            self.tightness_median,
            self.tightness_p5,
            opt(self.control_us_per_step),
            opt(self.wall_s)
        )
    }

    /// Parses a CSV line written by [`Self::to_csv`]; `at` names the file and line in errors.
    pub fn from_csv(line: &str, at: &str) -> Result<Self> {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != COLUMNS.len() {
            bail!("{at}: {} fields, expected {} ({})", f.len(), COLUMNS.len(), COLUMNS.join(","));
        }
        let num = |i: usize| -> Result<f64> {
            f[i].parse::<f64>()
                .with_context(|| format!("{at}: `{}` = {:?} is not a number", COLUMNS[i], f[i]))
        };
        let int = |i: usize| -> Result<u64> {
            f[i].parse::<u64>().with_context(|| format!("{at}: `{}` = {:?} is not a count", COLUMNS[i], f[i]))
        };
        let opt_num =
            |i: usize| -> Result<Option<f64>> { if f[i].is_empty() { Ok(None) } else { num(i).map(Some) } };
        Ok(Self {
            family: f[0].to_string(),
            seed: f[1].parse().with_context(|| format!("{at}: `seed` = {:?} is not an integer", f[1]))?,
            method: f[2].to_string(),
            model: f[3].to_string(),
            status: f[4].to_string(),
            time_to_goal_s: opt_num(5)?,
            path_length_m: num(6)?,
            min_clearance_m: num(7)?,
            min_delta_e: num(8)?,
            distance_premise_steps: int(9)?,
            max_distance_excess_m: num(10)?,
            hold_premise_steps: int(11)?,
            max_hold_excess_m2: num(12)?,
            actuation_premise_steps: int(13)?,
            tightness_median: num(14)?,
            tightness_p5: num(15)?,
            control_us_per_step: opt_num(16)?,
            wall_s: opt_num(17)?,
        })
    }
}

/// The CSV header line.
pub fn header() -> String {
    COLUMNS.join(",")
}

/// Reads the rows of an `eval.csv` (or its partial file). A last line cut short by an
/// interruption is dropped when `allow_torn_tail`.
pub fn read_rows(path: &Path, allow_torn_tail: bool) -> Result<Vec<Row>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines: Vec<&str> = text.split('\n').collect();
    let complete = text.ends_with('\n');
    if complete {
        lines.pop();
    }
    let Some(first) = lines.first() else {
        bail!("{}: empty, expected the header {}", path.display(), header())
    };
    if *first != header() {
        bail!("{}: the first line is {first:?}, expected the header {:?}", path.display(), header());
    }
    let n = lines.len();
    let mut rows = Vec::with_capacity(n);
    for (i, line) in lines.iter().enumerate().skip(1) {
        let at = format!("{} line {}", path.display(), i + 1);
        match Row::from_csv(line, &at) {
            Ok(r) => rows.push(r),
            Err(_) if allow_torn_tail && !complete && i + 1 == n => break,
            Err(e) => return Err(e),
        }
    }
    Ok(rows)
}

/// The whole CSV text of `rows` (in the order given).
pub fn csv_text(rows: &[Row]) -> String {
    let mut s = header();
    s.push('\n');
    for r in rows {
        s.push_str(&r.to_csv());
        s.push('\n');
    }
    s
}

/// The 95% Wilson score interval of `k` successes in `n` trials.
pub fn wilson_95(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let (n, p) = (n as f64, k as f64 / n as f64);
    let denom = 1.0 + z * z / n;
    let center = (p + z * z / (2.0 * n)) / denom;
    let half = z / denom * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    ((center - half).max(0.0), (center + half).min(1.0))
}

/// The `q`-quantile (0..=1) of `values` by linear interpolation between order statistics;
/// NaN for an empty list. NaN values are an error, never dropped.
pub fn quantile(values: &[f64], q: f64) -> Result<f64> {
    if values.iter().any(|v| v.is_nan()) {
        bail!("a NaN among {} values", values.len());
    }
    if values.is_empty() {
        return Ok(f64::NAN);
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    Ok(v[lo] + (v[hi] - v[lo]) * (pos - lo as f64))
}

fn rate(k: usize, n: usize) -> String {
    let (lo, hi) = wilson_95(k, n);
    format!("{:.1}% [{:.1}, {:.1}]", 100.0 * k as f64 / n.max(1) as f64, 100.0 * lo, 100.0 * hi)
}

/// The per-family, per-method table of `eval.md` (families and methods in the order given).
pub fn summary_markdown(
    rows: &[Row],
    families: &[String],
    methods: &[(String, String, String)],
) -> Result<String> {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| family | method | flights | success | collision | timeout | other | time to goal mean / p95 (s) | least clearance (m) | premise violated: distance / hold / actuation (flights) | worst dbar - d (m) | dbar / d median / p5 | control (us/step) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for family in families {
        for (label, method, model) in methods {
            let sel: Vec<&Row> = rows
                .iter()
                .filter(|r| &r.family == family && &r.method == method && &r.model == model)
                .collect();
            if sel.is_empty() {
                continue;
            }
            let n = sel.len();
            let count = |st: &str| sel.iter().filter(|r| r.status == st).count();
            let (ok, col, to) = (count("reached"), count("collision"), count("timeout"));
            let other = n - ok - col - to;
            let times: Vec<f64> = sel.iter().filter_map(|r| r.time_to_goal_s).collect();
            let mean =
                if times.is_empty() { f64::NAN } else { times.iter().sum::<f64>() / times.len() as f64 };
            let p95 = quantile(&times, 0.95).with_context(|| format!("{family} {label}: time to goal"))?;
            let clearances: Vec<f64> = sel.iter().map(|r| r.min_clearance_m).collect();
            if clearances.iter().any(|c| c.is_nan()) {
                bail!("{family} {label}: a NaN least clearance");
            }
            let least = clearances.iter().copied().fold(f64::INFINITY, f64::min);
            let flights_with = |f: &dyn Fn(&Row) -> u64| sel.iter().filter(|r| f(r) > 0).count();
            let premises = format!(
                "{} / {} / {}",
                flights_with(&|r| r.distance_premise_steps),
                flights_with(&|r| r.hold_premise_steps),
                flights_with(&|r| r.actuation_premise_steps)
            );
            let worst_excess = sel.iter().map(|r| r.max_distance_excess_m).fold(0.0, f64::max);
            // The medians over the flights of each flight's median and 5th percentile (flights
            // with no step within the sensing range have none).
            let of = |f: &dyn Fn(&Row) -> f64| -> Vec<f64> {
                sel.iter().map(|r| f(r)).filter(|v| !v.is_nan()).collect()
            };
            let tight_median = quantile(&of(&|r| r.tightness_median), 0.5)?;
            let tight_p5 = quantile(&of(&|r| r.tightness_p5), 0.5)?;
            let control: Vec<f64> = sel.iter().filter_map(|r| r.control_us_per_step).collect();
            let control = if control.is_empty() {
                "-".to_string()
            } else {
                format!("{:.1}", control.iter().sum::<f64>() / control.len() as f64)
            };
            let _ = writeln!(
                s,
                "| {family} | {label} | {n} | {} | {} | {} | {} | {mean:.1} / {p95:.1} | {least:.3} | {premises} | {worst_excess:.3} | {tight_median:.2} / {tight_p5:.2} | {control} |",
                rate(ok, n),
                rate(col, n),
                rate(to, n),
                rate(other, n)
            );
        }
    }
    Ok(s)
}

/// Whether the timing columns are written.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Timing {
    /// Measured `control_us_per_step` and `wall_s`.
    On,
    /// Empty timing columns: the CSV is then byte-identical from run to run.
    Off,
}

/// Writes `bytes` to `path` through a temporary file renamed into place.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}
