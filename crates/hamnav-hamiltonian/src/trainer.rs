//! The training loop of section 3.1: full-batch Adam on the loss summed over every window of
//! the dataset, its gradient from the batched engine run on a fixed set of window chunks in
//! parallel (fixed chunking and a reduction in chunk order, so results do not depend on the
//! thread count or scheduling), a learning-rate schedule, a non-finite stop, and the state
//! needed to resume exactly.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::adam::Adam;
use crate::dataset::Dataset;
use crate::engine::{
    Batch, GradientMethod, LossOptions, Workspace, Y, gauss_newton_products, loss_and_gradient,
};
use crate::kernels::Scalar;
use crate::lm::{DampedSystem, LmConfig, LmState};
use crate::neural::{Heads, ModelConfig, NeuralHamiltonian};
use crate::rollout::RolloutMethod;
use crate::train_error::TrainError;

fn default_threads() -> usize {
    2
}
fn default_chunk() -> usize {
    108
}
fn default_beta1() -> f64 {
    0.9
}
fn default_beta2() -> f64 {
    0.999
}
fn default_adam_eps() -> f64 {
    1e-8
}
fn default_substeps() -> usize {
    1
}
fn default_eval_every() -> u64 {
    10
}
fn default_checkpoint_every() -> u64 {
    500
}
fn default_rollout_s() -> f64 {
    1.0
}
fn default_rotation_samples() -> usize {
    4096
}

/// The floating-point type of the networks (`[training] precision`, `"f64"` or `"f32"`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Precision {
    /// f64 everywhere (default).
    #[default]
    F64,
    /// Mixed: the networks in f32 (their weights rounded from the f64 master copy each
    /// iteration; forward, tangent and cotangent passes, their reverse and the weight-gradient
    /// products, whose sums over a chunk's samples and RK4 stages accumulate in f32), at twice
    /// the product rate. In f64: the network inputs before rounding, the rigid-body algebra
    /// between the networks (momenta, PSD blocks and their adjoints), the RK4 states, the
    /// loss, the sum of the chunks' gradients, Adam's moments and the master weights, the
    /// Levenberg-Marquardt phase (always f64) and the evaluation. `tests/precision.rs` holds
    /// a small model's errors within 2x of f64's; `docs/architecture.md` has the measurements
    /// of the shipped configurations.
    F32,
}

/// How the learning rate moves from `learning_rate` to `final_learning_rate`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Schedule {
    /// Constant `learning_rate`.
    #[default]
    Constant,
    /// Half a cosine from `learning_rate` down to `final_learning_rate`.
    Cosine,
    /// Geometric decay from `learning_rate` to `final_learning_rate`.
    Exponential,
}

/// The optimizer schedule.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Optimizer {
    /// Full-batch Adam for `iterations` (the paper's).
    #[default]
    Adam,
    /// Adam for `iterations`, then Levenberg-Marquardt on the same loss for
    /// `lm.iterations` (see [`LmConfig`]).
    AdamThenLm,
}

/// Optimization settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingConfig {
    /// Number of Adam iterations (full batch).
    pub iterations: u64,
    /// The optimizer schedule.
    #[serde(default)]
    pub optimizer: Optimizer,
    /// The Levenberg-Marquardt phase of `optimizer = "adam-then-lm"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lm: Option<LmConfig>,
    /// Initial learning rate.
    pub learning_rate: f64,
    /// Learning-rate schedule.
    #[serde(default)]
    pub schedule: Schedule,
    /// Final learning rate of a decaying schedule.
    #[serde(default)]
    pub final_learning_rate: Option<f64>,
    /// Adam's beta1.
    #[serde(default = "default_beta1")]
    pub beta1: f64,
    /// Adam's beta2.
    #[serde(default = "default_beta2")]
    pub beta2: f64,
    /// Adam's epsilon.
    #[serde(default = "default_adam_eps")]
    pub adam_epsilon: f64,
    /// Decoupled (AdamW) weight decay of the weight matrices (not the biases): a prior
    /// towards simple functions of `q`.
    #[serde(default)]
    pub weight_decay: f64,
    /// Coupled L2 (ridge) penalty `l2 / 2 |theta|^2` on every network parameter, added to the
    /// loss before Adam: it resolves the directions that closed-loop data leave undetermined
    /// (e.g. the force response to the small torques, correlated with the force commands of a
    /// PID controller) towards zero while leaving the well-determined ones unchanged.
    #[serde(default)]
    pub l2: f64,
    /// RK4 steps per sample interval in the loss.
    #[serde(default = "default_substeps")]
    pub substeps: usize,
    /// Gradient method.
    #[serde(default)]
    pub gradient: GradientMethod,
    /// Network precision.
    #[serde(default)]
    pub precision: Precision,
    /// Worker threads (results do not depend on it).
    #[serde(default = "default_threads")]
    pub threads: usize,
    /// Windows per chunk: the unit of parallel work (results depend on it only through the
    /// order of floating-point sums).
    #[serde(default = "default_chunk")]
    pub chunk_windows: usize,
    /// Test loss every this many iterations (and at the end).
    #[serde(default = "default_eval_every")]
    pub eval_every: u64,
    /// Checkpoint every this many iterations (and at the end).
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: u64,
}

/// The known truth used by the evaluation (the simulated vehicle): `M = diag(m I, J)`,
/// `U = m g z` and a constant input matrix `B`.
///
/// Either explicit (`mass_kg`, `inertia_kg_m2`, `input_matrix`), or `robot`: a URDF that the
/// app (`hamnav train`) reads with `hamnav-sim` and replaces these fields with (its mass,
/// inertia and the input matrix of its rotor layout), keeping the path as provenance. The
/// library itself never reads `robot`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruthConfig {
    /// Mass in kg.
    #[serde(default = "default_truth_mass_kg")]
    pub mass_kg: f64,
    /// Inertia in kg m^2 (rows).
    #[serde(default = "default_truth_inertia_kg_m2")]
    pub inertia_kg_m2: [[f64; 3]; 3],
    /// The input matrix `B`, six rows of `m` entries each (`[force; torque]` per unit input);
    /// absent means `B = I` (six inputs: the body wrench, the paper's hexarotor).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_matrix: Option<Vec<Vec<f64>>>,
    /// The robot's URDF the app builds the truth from (relative to the configuration file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<std::path::PathBuf>,
}

fn default_truth_mass_kg() -> f64 {
    0.027
}

fn default_truth_inertia_kg_m2() -> [[f64; 3]; 3] {
    [[2.4e-5, 0.0, 0.0], [0.0, 2.4e-5, 0.0], [0.0, 0.0, 3.2e-5]]
}

impl TruthConfig {
    /// The number of inputs of the truth (the columns of `B`).
    pub fn input_dim(&self) -> usize {
        self.input_matrix.as_ref().and_then(|rows| rows.first()).map_or(6, Vec::len)
    }

    /// The input matrix `B` (6 x [`Self::input_dim`]), checked.
    pub fn input_matrix(&self) -> Result<nalgebra::OMatrix<f64, nalgebra::U6, nalgebra::Dyn>, TrainError> {
        use nalgebra::{Dyn, OMatrix, U6};
        let Some(rows) = &self.input_matrix else {
            return Ok(OMatrix::<f64, U6, Dyn>::identity_generic(U6, Dyn(6)));
        };
        let m = self.input_dim();
        if rows.len() != 6 || m == 0 || rows.iter().any(|r| r.len() != m) {
            let shape: Vec<usize> = rows.iter().map(Vec::len).collect();
            return Err(TrainError::config(
                "evaluation.truth.input_matrix",
                format!("rows of lengths {shape:?}"),
                "must be 6 rows of the same positive length (one entry per input)",
            ));
        }
        Ok(OMatrix::<f64, U6, Dyn>::from_fn_generic(U6, Dyn(m), |i, j| rows[i][j]))
    }

    /// Sets `B` from a matrix (e.g. the one of a robot's rotor layout).
    pub fn set_input_matrix(&mut self, b: &nalgebra::OMatrix<f64, nalgebra::U6, nalgebra::Dyn>) {
        self.input_matrix = Some((0..6).map(|i| (0..b.ncols()).map(|j| b[(i, j)]).collect()).collect());
    }

    /// The true rigid body (standard gravity) with its input matrix.
    pub fn rigid_body(&self) -> Result<crate::rigid_body::RigidBody, TrainError> {
        let j = nalgebra::Matrix3::from_fn(|i, k| self.inertia_kg_m2[i][k]);
        let body =
            crate::rigid_body::RigidBody::new(self.mass_kg, j, crate::rigid_body::STANDARD_GRAVITY_M_S2)?;
        Ok(body.with_input_matrix(self.input_matrix()?)?)
    }
}

impl Default for TruthConfig {
    fn default() -> Self {
        Self {
            mass_kg: default_truth_mass_kg(),
            inertia_kg_m2: default_truth_inertia_kg_m2(),
            input_matrix: None,
            robot: None,
        }
    }
}

/// Evaluation settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluationConfig {
    /// Length of the open-loop rollouts of held-out flights, in seconds.
    #[serde(default = "default_rollout_s")]
    pub rollout_s: f64,
    /// Integrator of the rollouts.
    #[serde(default)]
    pub rollout: RolloutMethod,
    /// The true vehicle (`M`, `U = m g z`, `B`; `B = I` unless set).
    #[serde(default)]
    pub truth: TruthConfig,
    /// Random orientations of the extrapolation check (`metrics.json`'s `so3_*` and
    /// `tilt90_*` fields, [`crate::rotation_sweep`]), per set.
    #[serde(default = "default_rotation_samples")]
    pub rotation_samples: usize,
    /// Seed of those orientations.
    #[serde(default)]
    pub rotation_seed: u64,
    /// Whether [`Self::truth`] is the vehicle that flew the data. `false` for real flight
    /// data: `train` then skips every comparison with the truth and scores the model by its
    /// open-loop rollouts of the held-out flights alone (written only when `false`).
    #[serde(default = "default_truth_known", skip_serializing_if = "is_true")]
    pub truth_known: bool,
}

fn default_truth_known() -> bool {
    true
}

fn is_true(b: &bool) -> bool {
    *b
}

impl Default for EvaluationConfig {
    fn default() -> Self {
        Self {
            rollout_s: default_rollout_s(),
            rollout: RolloutMethod::default(),
            truth: TruthConfig::default(),
            rotation_samples: default_rotation_samples(),
            rotation_seed: 0,
            truth_known: true,
        }
    }
}

/// A whole training configuration (the TOML files in `configs/`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Seed of the parameter initialization.
    pub seed: u64,
    /// The model structure.
    pub model: ModelConfig,
    /// Optimization.
    pub training: TrainingConfig,
    /// Evaluation.
    #[serde(default)]
    pub evaluation: EvaluationConfig,
}

impl TrainConfig {
    /// Checks the settings, naming the offending field.
    pub fn validate(&self) -> Result<(), TrainError> {
        // First, before anything sizes a buffer from the model structure: a parameter count
        // that overflows or is implausibly large (a typo, or a corrupt checkpoint's config).
        model_param_count(&self.model)?;
        let t = &self.training;
        let pos = |f: &str, x: f64| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(TrainError::config(f, x, "must be positive and finite"))
            }
        };
        pos("training.learning_rate", t.learning_rate)?;
        if let Some(f) = t.final_learning_rate {
            pos("training.final_learning_rate", f)?;
        }
        if !(0.0..1.0).contains(&t.beta1) {
            return Err(TrainError::config("training.beta1", t.beta1, "must be in [0, 1)"));
        }
        if !(0.0..1.0).contains(&t.beta2) {
            return Err(TrainError::config("training.beta2", t.beta2, "must be in [0, 1)"));
        }
        pos("training.adam_epsilon", t.adam_epsilon)?;
        if !(t.l2.is_finite() && t.l2 >= 0.0) {
            return Err(TrainError::config("training.l2", t.l2, "must be non-negative"));
        }
        if !(t.weight_decay.is_finite() && t.weight_decay >= 0.0) {
            return Err(TrainError::config("training.weight_decay", t.weight_decay, "must be non-negative"));
        }
        for (f, v) in [
            ("training.substeps", t.substeps),
            ("training.threads", t.threads),
            ("training.chunk_windows", t.chunk_windows),
        ] {
            if v == 0 {
                return Err(TrainError::config(f, v, "must be at least 1"));
            }
        }
        for (f, v, max) in
            [("training.substeps", t.substeps, MAX_SUBSTEPS), ("training.threads", t.threads, MAX_THREADS)]
        {
            if v > max {
                return Err(TrainError::config(f, v, format!("must be at most {max}")));
            }
        }
        if self.evaluation.rotation_samples > MAX_ROTATION_SAMPLES {
            return Err(TrainError::config(
                "evaluation.rotation_samples",
                self.evaluation.rotation_samples,
                format!("must be at most {MAX_ROTATION_SAMPLES}"),
            ));
        }
        if t.eval_every == 0 {
            return Err(TrainError::config("training.eval_every", 0, "must be at least 1"));
        }
        if t.checkpoint_every == 0 {
            return Err(TrainError::config("training.checkpoint_every", 0, "must be at least 1"));
        }
        match (t.optimizer, &t.lm) {
            (Optimizer::Adam, Some(_)) => {
                return Err(TrainError::config(
                    "training.lm",
                    "(table)",
                    "is only used with optimizer = \"adam-then-lm\"",
                ));
            }
            (Optimizer::AdamThenLm, None) => {
                return Err(TrainError::config(
                    "training.optimizer",
                    "adam-then-lm",
                    "needs a [training.lm] table (at least `iterations`)",
                ));
            }
            (Optimizer::AdamThenLm, Some(lm)) => {
                pos("training.lm.initial_damping", lm.initial_damping)?;
                if !(lm.l2.is_finite() && lm.l2 >= 0.0) {
                    return Err(TrainError::config("training.lm.l2", lm.l2, "must be non-negative"));
                }
                if lm.max_trials == 0 {
                    return Err(TrainError::config("training.lm.max_trials", 0, "must be at least 1"));
                }
                let p = Heads::resolve(&self.model)?.num_params;
                if p > lm.max_params {
                    return Err(TrainError::config(
                        "training.lm.max_params",
                        lm.max_params,
                        format!(
                            "the model has {p} parameters: Levenberg-Marquardt needs a {p} x {p} J^T J \
                             (raise max_params or use optimizer = \"adam\")"
                        ),
                    ));
                }
                if t.gradient != GradientMethod::Backprop {
                    return Err(TrainError::config(
                        "training.gradient",
                        "adjoint",
                        "the Levenberg-Marquardt phase differentiates through the solver (backprop)",
                    ));
                }
            }
            (Optimizer::Adam, None) => {}
        }
        pos("evaluation.rollout_s", self.evaluation.rollout_s)?;
        Heads::resolve(&self.model)?;
        Ok(())
    }

    /// This config with the data-derived normalizations filled in from the training data
    /// (see [`ModelConfig::with_control_rms_from`]).
    pub fn resolved_for(&self, train: &Dataset) -> Self {
        let controls: Vec<&[f64]> = train.windows.iter().map(|w| w.u.as_slice()).collect();
        Self { model: self.model.with_control_rms_from(&controls), ..self.clone() }
    }

    /// The learning rate of iteration `it` (0-based).
    pub fn learning_rate(&self, it: u64) -> f64 {
        let t = &self.training;
        let lr0 = t.learning_rate;
        let lr1 = t.final_learning_rate.unwrap_or(lr0);
        let x = (it as f64 / t.iterations.max(1) as f64).min(1.0);
        match t.schedule {
            Schedule::Constant => lr0,
            Schedule::Cosine => lr1 + 0.5 * (lr0 - lr1) * (1.0 + (std::f64::consts::PI * x).cos()),
            Schedule::Exponential => lr0 * (lr1 / lr0).powf(x),
        }
    }
}

/// The largest model [`TrainConfig::validate`] accepts (and a checkpoint may describe):
/// 2^30 parameters, 8 GiB of f64 weights (the paper-sized model has 0.4 million).
pub const MAX_MODEL_PARAMS: usize = 1 << 30;
/// The most RK4 steps per sample interval a configuration may ask for.
const MAX_SUBSTEPS: usize = 1 << 12;
/// The most worker threads a configuration may ask for.
const MAX_THREADS: usize = 1 << 10;
/// The most orientations per set of the extrapolation check.
const MAX_ROTATION_SAMPLES: usize = 1 << 24;

/// The number of learned parameters of `model`, computed with checked arithmetic from the
/// layer sizes (`9 -> hidden -> outputs` per network, as [`NeuralHamiltonian`] lays them
/// out) so that an absurd structure is an error, not an overflow or a huge allocation.
pub fn model_param_count(model: &ModelConfig) -> Result<usize, TrainError> {
    use crate::neural::{InputMatrixConfig, MassBlockConfig, PotentialConfig};
    let too_big = |field: &str, what: String| {
        TrainError::config(
            field,
            what,
            format!("the model would have more than {MAX_MODEL_PARAMS} parameters"),
        )
    };
    let net = |field: &str, hidden: &[usize], out: u128| -> Result<u128, TrainError> {
        let mut sizes = vec![9u128];
        sizes.extend(hidden.iter().map(|&h| h as u128));
        sizes.push(out);
        let mut n: u128 = 0;
        for w in sizes.windows(2) {
            // Every factor is below 2^64, so each product fits; the running sum is capped.
            n = n.saturating_add(w[0].saturating_mul(w[1]).saturating_add(w[1]));
            if n > MAX_MODEL_PARAMS as u128 {
                return Err(too_big(field, format!("{hidden:?}")));
            }
        }
        Ok(n)
    };
    let mass = |field: &str, c: &MassBlockConfig| -> Result<u128, TrainError> {
        match c {
            MassBlockConfig::Learned { hidden, .. } => net(field, hidden, 6),
            _ => Ok(0),
        }
    };
    let mut n = mass("model.linear_mass.hidden", &model.linear_mass)?
        + mass("model.angular_mass.hidden", &model.angular_mass)?;
    if let PotentialConfig::Learned { hidden, .. } = &model.potential {
        n += 3 + net("model.potential.hidden", hidden, 1)?;
    }
    if model.inputs > MAX_MODEL_PARAMS {
        return Err(too_big("model.inputs", model.inputs.to_string()));
    }
    if let InputMatrixConfig::Learned { hidden, .. } = &model.input_matrix {
        n += net("model.input_matrix.hidden", hidden, 6 * model.inputs as u128)?;
    }
    if n > MAX_MODEL_PARAMS as u128 {
        return Err(too_big("model", format!("{n} parameters")));
    }
    Ok(n as usize)
}

/// One logged point of the loss curve.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LossRecord {
    /// Iterations completed when the losses were measured.
    pub iteration: u64,
    /// Training loss (sum over windows and steps) at those parameters.
    pub train_loss: f64,
    /// Test loss at those parameters, when it was measured.
    pub test_loss: Option<f64>,
    /// Learning rate of the step that followed (0 for a Levenberg-Marquardt step).
    pub learning_rate: f64,
    /// Damping `lambda` of the Levenberg-Marquardt step that followed (None for Adam).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping: Option<f64>,
    /// The objective the Levenberg-Marquardt step decreases at those parameters: the training
    /// loss plus `lm.l2 |w|^2` (None for Adam).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub objective: Option<f64>,
}

/// The outcome of one iteration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StepOutcome {
    /// The parameters were updated; the loss before the update.
    Updated {
        /// Training loss before the update.
        train_loss: f64,
    },
    /// The loss or its gradient was not finite: the parameters were left unchanged.
    NonFinite {
        /// The offending training loss.
        train_loss: f64,
        /// Number of non-finite gradient entries.
        bad_gradients: usize,
    },
}

/// The SHA-256 (hex) of a dataset's numeric content (flight, index, times, states, controls,
/// offsets), used to tie checkpoints to their data.
pub fn dataset_hash(datasets: &[&Dataset]) -> String {
    let mut h = Sha256::new();
    for d in datasets {
        h.update((d.windows.len() as u64).to_le_bytes());
        for w in &d.windows {
            h.update(w.flight.to_le_bytes());
            h.update(w.index.to_le_bytes());
            h.update((w.t_s.len() as u64).to_le_bytes());
            for t in &w.t_s {
                h.update(t.to_le_bytes());
            }
            for q in &w.q {
                for x in q.iter() {
                    h.update(x.to_le_bytes());
                }
            }
            for z in &w.zeta {
                for x in z.iter() {
                    h.update(x.to_le_bytes());
                }
            }
            h.update((w.u.len() as u64).to_le_bytes());
            for x in &w.u {
                h.update(x.to_le_bytes());
            }
            for x in w.position_offset_m.iter() {
                h.update(x.to_le_bytes());
            }
        }
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// Checks that `dataset` fits `model` (control dimension, equal window lengths, finite values).
pub fn check_dataset(what: &str, dataset: &Dataset, model: &ModelConfig) -> Result<(), TrainError> {
    let err = |reason: String| TrainError::Dataset { what: what.to_string(), reason };
    if dataset.is_empty() {
        return Err(err("has no windows".into()));
    }
    let steps = dataset.steps();
    if steps == 0 {
        return Err(err("windows have a single sample (need N >= 1 steps)".into()));
    }
    for w in &dataset.windows {
        let at = format!("window (flight {}, index {})", w.flight, w.index);
        if w.u.len() != model.inputs {
            return Err(err(format!(
                "{at} has {} control inputs, but the model has {} (model.inputs)",
                w.u.len(),
                model.inputs
            )));
        }
        if w.t_s.len() != steps + 1 || w.q.len() != steps + 1 || w.zeta.len() != steps + 1 {
            return Err(err(format!("{at} has {} samples, expected {}", w.t_s.len(), steps + 1)));
        }
        if w.t_s.windows(2).any(|t| t[1].partial_cmp(&t[0]) != Some(std::cmp::Ordering::Greater)) {
            return Err(err(format!("{at}: sample times must strictly increase")));
        }
        let finite = w.t_s.iter().chain(w.u.iter()).all(|x| x.is_finite())
            && w.q.iter().all(|q| q.iter().all(|x| x.is_finite()))
            && w.zeta.iter().all(|z| z.iter().all(|x| x.is_finite()));
        if !finite {
            return Err(err(format!("{at} has a non-finite value")));
        }
    }
    Ok(())
}

/// Windows `[start, start + n)` of `dataset` as an engine batch.
pub(crate) fn make_batch(dataset: &Dataset, range: std::ops::Range<usize>) -> Batch {
    let ws = &dataset.windows[range];
    let n = ws.len();
    let steps = dataset.steps();
    let m = dataset.input_dim();
    let mut b = Batch {
        n,
        steps,
        dt: vec![0.0; steps * n],
        data: vec![0.0; (steps + 1) * n * Y],
        u: vec![0.0; m * n],
    };
    for (s, w) in ws.iter().enumerate() {
        for k in 0..steps {
            b.dt[k * n + s] = w.t_s[k + 1] - w.t_s[k];
        }
        for k in 0..=steps {
            let d = &mut b.data[(k * n + s) * Y..(k * n + s + 1) * Y];
            d[..12].copy_from_slice(w.q[k].as_slice());
            d[12..].copy_from_slice(w.zeta[k].as_slice());
        }
        b.u[m * s..m * (s + 1)].copy_from_slice(&w.u);
    }
    b
}

fn chunks(dataset: &Dataset, chunk: usize) -> Vec<Batch> {
    (0..dataset.len())
        .step_by(chunk)
        .map(|s| make_batch(dataset, s..(s + chunk).min(dataset.len())))
        .collect()
}

/// The chunked engine in one precision.
struct Chunked<T> {
    batches: Vec<Batch>,
    work: Vec<Workspace<T>>,
    params: Vec<T>,
}

impl<T: Scalar> Chunked<T> {
    fn new(heads: &Heads, batches: Vec<Batch>, substeps: usize, keep_tapes: bool) -> Self {
        let work = batches.iter().map(|b| Workspace::new(heads, b, substeps, keep_tapes)).collect();
        Self { batches, work, params: vec![T::ZERO; heads.num_params] }
    }

    fn run(
        &mut self,
        pool: &rayon::ThreadPool,
        heads: &Heads,
        params64: &[f64],
        opts: LossOptions,
        grad: Option<&mut [f64]>,
    ) -> f64 {
        for (p, q) in self.params.iter_mut().zip(params64) {
            *p = T::from_f64(*q);
        }
        let params = &self.params;
        let losses: Vec<f64> = pool.install(|| {
            use rayon::prelude::*;
            self.work
                .par_iter_mut()
                .zip(self.batches.par_iter())
                .map(|(ws, b)| loss_and_gradient(heads, params, params64, b, ws, opts))
                .collect()
        });
        if let Some(g) = grad {
            g.fill(0.0);
            for ws in &self.work {
                for (gi, wi) in g.iter_mut().zip(&ws.grad) {
                    *gi += wi.to_f64();
                }
            }
        }
        losses.iter().sum()
    }
}

enum Engine {
    F64(Chunked<f64>),
    F32(Chunked<f32>),
}

impl Engine {
    fn new(
        heads: &Heads,
        batches: Vec<Batch>,
        precision: Precision,
        substeps: usize,
        keep_tapes: bool,
    ) -> Self {
        match precision {
            Precision::F64 => Self::F64(Chunked::new(heads, batches, substeps, keep_tapes)),
            Precision::F32 => Self::F32(Chunked::new(heads, batches, substeps, keep_tapes)),
        }
    }

    fn run(
        &mut self,
        pool: &rayon::ThreadPool,
        heads: &Heads,
        params: &[f64],
        opts: LossOptions,
        grad: Option<&mut [f64]>,
    ) -> f64 {
        match self {
            Self::F64(e) => e.run(pool, heads, params, opts, grad),
            Self::F32(e) => e.run(pool, heads, params, opts, grad),
        }
    }
}

/// The loss and gradient of a model on a dataset, computed by the batched engine (the
/// training path), for tests, benchmarks and tools.
pub struct LossEvaluator {
    heads: Heads,
    engine: Engine,
    pool: rayon::ThreadPool,
    opts: LossOptions,
    /// Each chunk's share of `J^T J` and `J^T r` (Gauss-Newton), made on first use.
    gn_parts: Vec<(Vec<f64>, Vec<f64>)>,
}

impl LossEvaluator {
    /// An evaluator of `dataset` for models of structure `model`.
    pub fn new(
        model: &ModelConfig,
        dataset: &Dataset,
        substeps: usize,
        gradient: Option<GradientMethod>,
        precision: Precision,
        threads: usize,
        chunk_windows: usize,
    ) -> Result<Self, TrainError> {
        check_dataset("dataset", dataset, model)?;
        let heads = Heads::resolve(model)?;
        let keep = gradient == Some(GradientMethod::Backprop);
        let engine =
            Engine::new(&heads, chunks(dataset, chunk_windows.max(1)), precision, substeps.max(1), keep);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .build()
            .map_err(|e| TrainError::config("training.threads", threads, e.to_string()))?;
        Ok(Self {
            heads,
            engine,
            pool,
            opts: LossOptions { substeps: substeps.max(1), gradient },
            gn_parts: Vec::new(),
        })
    }

    /// The Gauss-Newton products of the loss, which is the sum of squares `|r|^2` of 12
    /// residuals per window and step (position error, `log(R_pred R^T)^vee`, velocity error):
    /// writes `J^T J` (`params x params`, column-major, symmetric) into `jtj` and `J^T r`
    /// (half the loss gradient) into `jtr`, and returns the loss. `J` is the exact Jacobian
    /// of the residuals in the parameters (back-propagation through the solver). None when
    /// the evaluator was not made for f64 back-propagation.
    pub fn gauss_newton(
        &mut self,
        model: &NeuralHamiltonian,
        jtj: &mut [f64],
        jtr: &mut [f64],
    ) -> Option<f64> {
        let Engine::F64(chunked) = &mut self.engine else { return None };
        if self.opts.gradient != Some(GradientMethod::Backprop) {
            return None;
        }
        let p = self.heads.num_params;
        if self.gn_parts.len() != chunked.batches.len() {
            self.gn_parts = chunked.batches.iter().map(|_| (vec![0.0; p * p], vec![0.0; p])).collect();
        }
        let (heads, sub, params) = (&self.heads, self.opts.substeps, model.params());
        let Chunked { batches, work, .. } = chunked;
        let parts = &mut self.gn_parts;
        let losses: Vec<f64> = self.pool.install(|| {
            use rayon::prelude::*;
            work.par_iter_mut()
                .zip(batches.par_iter())
                .zip(parts.par_iter_mut())
                .map(|((ws, b), (h, g))| {
                    h.fill(0.0);
                    g.fill(0.0);
                    gauss_newton_products(heads, params, b, ws, sub, h, g)
                })
                .collect()
        });
        jtj[..p * p].fill(0.0);
        jtr[..p].fill(0.0);
        for (h, g) in &self.gn_parts {
            for (a, b) in jtj.iter_mut().zip(h) {
                *a += b;
            }
            for (a, b) in jtr.iter_mut().zip(g) {
                *a += b;
            }
        }
        // Mirror the lower triangle.
        for j in 0..p {
            for i in 0..j {
                jtj[i + j * p] = jtj[j + i * p];
            }
        }
        Some(losses.iter().sum())
    }

    /// The loss at `model`'s parameters, and the gradient into `grad` when one was asked for.
    pub fn evaluate(&mut self, model: &NeuralHamiltonian, grad: Option<&mut [f64]>) -> f64 {
        let opts =
            LossOptions { gradient: if grad.is_some() { self.opts.gradient } else { None }, ..self.opts };
        self.engine.run(&self.pool, &self.heads, model.params(), opts, grad)
    }
}

/// The training state: model, optimizer, iteration and loss history.
pub struct Trainer {
    config: TrainConfig,
    model: NeuralHamiltonian,
    adam: Adam,
    iteration: u64,
    history: Vec<LossRecord>,
    dataset_hash: String,
    train: LossEvaluator,
    test: LossEvaluator,
    grad: Vec<f64>,
    decay_mask: Vec<bool>,
    net_mask: Vec<bool>,
    /// The Levenberg-Marquardt state and its engine.
    pub(crate) lm: Option<LmState>,
    gn: Option<LossEvaluator>,
}

impl Trainer {
    /// A fresh training run of `config` on `train`, with `test` for the test loss.
    pub fn new(config: TrainConfig, train: &Dataset, test: &Dataset) -> Result<Self, TrainError> {
        let config = config.resolved_for(train);
        config.validate()?;
        let model = NeuralHamiltonian::new(&config.model, config.seed)?;
        let t = &config.training;
        let adam = Adam::new(model.num_params(), t.beta1, t.beta2, t.adam_epsilon);
        Self::assemble(config, model, adam, 0, Vec::new(), train, test)
    }

    /// Continues a run from its checkpointed state; the data must be the checkpoint's.
    pub fn resume(
        config: TrainConfig,
        model: NeuralHamiltonian,
        adam: Adam,
        iteration: u64,
        history: Vec<LossRecord>,
        expected_dataset_hash: &str,
        train: &Dataset,
        test: &Dataset,
    ) -> Result<Self, TrainError> {
        let config = config.resolved_for(train);
        config.validate()?;
        if model.config() != &config.model {
            return Err(TrainError::config(
                "model",
                "(checkpoint)",
                "the checkpoint's model structure differs from the config's",
            ));
        }
        if adam.m.len() != model.num_params() || adam.v.len() != model.num_params() {
            return Err(TrainError::config(
                "optimizer",
                adam.m.len(),
                "optimizer state does not match the parameter count",
            ));
        }
        let s = Self::assemble(config, model, adam, iteration, history, train, test)?;
        if s.dataset_hash != expected_dataset_hash {
            return Err(TrainError::Dataset {
                what: "train/test".into(),
                reason: format!(
                    "differs from the data the checkpoint was trained on (sha256 {} vs {})",
                    s.dataset_hash, expected_dataset_hash
                ),
            });
        }
        Ok(s)
    }

    fn assemble(
        config: TrainConfig,
        model: NeuralHamiltonian,
        adam: Adam,
        iteration: u64,
        history: Vec<LossRecord>,
        train: &Dataset,
        test: &Dataset,
    ) -> Result<Self, TrainError> {
        check_dataset("train", train, &config.model)?;
        check_dataset("test", test, &config.model)?;
        let t = &config.training;
        let trainer_eval = LossEvaluator::new(
            &config.model,
            train,
            t.substeps,
            Some(t.gradient),
            t.precision,
            t.threads,
            t.chunk_windows,
        )?;
        let test_eval = LossEvaluator::new(
            &config.model,
            test,
            t.substeps,
            None,
            t.precision,
            t.threads,
            t.chunk_windows,
        )?;
        let grad = vec![0.0; model.num_params()];
        let lm = config.training.lm.as_ref().map(LmState::new);
        let gn = match &config.training.lm {
            Some(_) => Some(LossEvaluator::new(
                &config.model,
                train,
                t.substeps,
                Some(GradientMethod::Backprop),
                Precision::F64,
                t.threads,
                t.chunk_windows,
            )?),
            None => None,
        };
        let decay_mask = model.weight_mask();
        let net_mask = model.network_mask();
        Ok(Self {
            decay_mask,
            net_mask,
            dataset_hash: dataset_hash(&[train, test]),
            config,
            model,
            adam,
            iteration,
            history,
            lm,
            train: trainer_eval,
            test: test_eval,
            grad,
            gn,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// The current model.
    pub fn model(&self) -> &NeuralHamiltonian {
        &self.model
    }

    /// The optimizer state.
    pub fn optimizer(&self) -> &Adam {
        &self.adam
    }

    /// Iterations completed.
    pub fn iteration(&self) -> u64 {
        self.iteration
    }

    /// All iterations of the schedule: Adam's plus the Levenberg-Marquardt phase's.
    pub fn total_iterations(&self) -> u64 {
        let t = &self.config.training;
        t.iterations + t.lm.as_ref().map_or(0, |lm| lm.iterations)
    }

    /// Whether all configured iterations are done (or the Levenberg-Marquardt phase found no
    /// further decrease).
    pub fn finished(&self) -> bool {
        self.iteration >= self.total_iterations() || self.lm.is_some_and(|s| s.converged)
    }

    /// The Levenberg-Marquardt state, when the schedule has that phase.
    pub fn lm_state(&self) -> Option<LmState> {
        self.lm
    }

    /// The loss history.
    pub fn history(&self) -> &[LossRecord] {
        &self.history
    }

    /// The SHA-256 of the train and test data.
    pub fn dataset_hash(&self) -> &str {
        &self.dataset_hash
    }

    /// The test loss at the current parameters.
    pub fn test_loss(&mut self) -> f64 {
        self.test.evaluate(&self.model, None)
    }

    /// The training loss at the current parameters.
    pub fn train_loss(&mut self) -> f64 {
        self.train.evaluate(&self.model, None)
    }

    /// One iteration of the schedule: full-batch Adam for the first `iterations`, then one
    /// Levenberg-Marquardt step. The test loss is measured (at the parameters before the
    /// update) every `eval_every` Adam iterations and at every Levenberg-Marquardt step, and
    /// recorded with the training loss.
    pub fn step(&mut self) -> StepOutcome {
        if self.iteration >= self.config.training.iterations && self.lm.is_some() {
            return self.lm_step();
        }
        self.adam_step()
    }

    fn adam_step(&mut self) -> StepOutcome {
        let mut loss = self.train.evaluate(&self.model, Some(&mut self.grad));
        let l2 = self.config.training.l2;
        if l2 > 0.0 {
            let params = self.model.params();
            for (i, g) in self.grad.iter_mut().enumerate() {
                if self.net_mask[i] {
                    *g += l2 * params[i];
                    loss += 0.5 * l2 * params[i] * params[i];
                }
            }
        }
        let bad = self.grad.iter().filter(|g| !g.is_finite()).count();
        if !loss.is_finite() || bad > 0 {
            return StepOutcome::NonFinite { train_loss: loss, bad_gradients: bad };
        }
        let lr = self.config.learning_rate(self.iteration);
        let test_loss = if self.iteration.is_multiple_of(self.config.training.eval_every) {
            Some(self.test_loss())
        } else {
            None
        };
        self.history.push(LossRecord {
            iteration: self.iteration,
            train_loss: loss,
            test_loss,
            learning_rate: lr,
            damping: None,
            objective: None,
        });
        let decay = self.config.training.weight_decay;
        self.adam.step_decayed(self.model.params_mut(), &self.grad, lr, decay, &self.decay_mask);
        self.iteration += 1;
        StepOutcome::Updated { train_loss: loss }
    }

    /// One Levenberg-Marquardt step on the paper's loss plus `lm.l2 |w|^2` on the network
    /// weights (not the Adam phase's `l2`): the exact `J^T J` and `J^T r`, then damped
    /// solves until that objective decreases.
    fn lm_step(&mut self) -> StepOutcome {
        let (Some(mut state), Some(lm)) = (self.lm, self.config.training.lm.clone()) else {
            return self.adam_step();
        };
        let Some(gn) = self.gn.as_mut() else { return self.adam_step() };
        let p = self.model.num_params();
        let mut jtj = vec![0.0; p * p];
        let mut jtr = vec![0.0; p];
        let Some(data_loss) = gn.gauss_newton(&self.model, &mut jtj, &mut jtr) else {
            return self.adam_step();
        };
        let mut loss = data_loss;
        // The ridge on the network weights: residuals sqrt(l2) w, so `l2 |w|^2` in the
        // objective, `l2 w` in `J^T r` and `l2` on the diagonal of `J^T J`.
        let ridge = |model: &NeuralHamiltonian, mask: &[bool]| -> f64 {
            model.params().iter().zip(mask).filter(|(_, m)| **m).map(|(w, _)| lm.l2 * w * w).sum()
        };
        if lm.l2 > 0.0 {
            for (i, w) in self.model.params().iter().enumerate() {
                if self.decay_mask[i] {
                    jtj[i + i * p] += lm.l2;
                    jtr[i] += lm.l2 * w;
                }
            }
            loss += ridge(&self.model, &self.decay_mask);
        }
        let bad =
            jtr.iter().filter(|g| !g.is_finite()).count() + usize::from(jtj.iter().any(|x| !x.is_finite()));
        if !loss.is_finite() || bad > 0 {
            return StepOutcome::NonFinite { train_loss: loss, bad_gradients: bad };
        }
        let test_loss = Some(self.test_loss());
        self.history.push(LossRecord {
            iteration: self.iteration,
            train_loss: data_loss,
            test_loss,
            learning_rate: 0.0,
            damping: Some(state.damping),
            objective: Some(loss),
        });
        let system = DampedSystem::new(&jtj, p);
        let Some(gn) = self.gn.as_mut() else { return self.adam_step() };
        let mut accepted = None;
        for _ in 0..lm.max_trials {
            let Some(delta) = system.solve(&jtr, state.damping) else {
                state.update(-1.0);
                continue;
            };
            let mut trial = self.model.clone();
            for (a, d) in trial.params_mut().iter_mut().zip(&delta) {
                *a += d;
            }
            let new_loss = gn.evaluate(&trial, None) + ridge(&trial, &self.decay_mask);
            let predicted = system.predicted_decrease(&jtr, &delta);
            let rho = if predicted > 0.0 { (loss - new_loss) / predicted } else { -1.0 };
            if new_loss.is_finite() && new_loss < loss {
                state.update(rho.max(1e-12));
                accepted = Some(trial);
                break;
            }
            state.update(-1.0);
        }
        match accepted {
            Some(trial) => self.model = trial,
            None => state.converged = true,
        }
        self.lm = Some(state);
        self.iteration += 1;
        StepOutcome::Updated { train_loss: data_loss }
    }

    /// Records the losses at the final parameters (after the last update).
    pub fn record_final(&mut self) -> LossRecord {
        let train_loss = self.train_loss();
        let test_loss = Some(self.test_loss());
        let rec = LossRecord {
            iteration: self.iteration,
            train_loss,
            test_loss,
            learning_rate: self.config.learning_rate(self.iteration),
            damping: None,
            objective: None,
        };
        if self.history.last().map(|r| r.iteration) == Some(self.iteration) {
            self.history.pop();
        }
        self.history.push(rec);
        rec
    }
}

/// Floating-point operations of the matrix products of one loss (and gradient) evaluation
/// on `windows` windows of `steps` steps with `substeps` RK4 steps each: the FLOPs of the
/// real code path's products (2 per multiply-add), element-wise work excluded.
///
/// Per rate evaluation and sample, in units of a network's forward multiply-adds: a mass
/// network runs forward + tangent (2) and cotangent (1), its reverse the cotangent reverse
/// (1), `W^T [zdot_hat | z_hat]` (2) and the weight gradient over three passes (3); `B` runs
/// 1 + 1 + 1; a learned potential 2 + 1 + 1 + 2.
pub fn matmul_flops(
    model: &ModelConfig,
    windows: usize,
    steps: usize,
    substeps: usize,
    gradient: Option<GradientMethod>,
) -> Result<f64, TrainError> {
    let heads = Heads::resolve(model)?;
    let (mut fwd, mut rev) = (0usize, 0usize);
    for b in 0..2 {
        if let crate::neural::MassHead::Learned { net, .. } = &heads.mass[b] {
            fwd += 3 * net.macs();
            rev += 6 * net.macs();
        }
    }
    if let crate::neural::PotHead::Learned { net, .. } = &heads.pot {
        fwd += 2 * net.macs();
        rev += 4 * net.macs();
    }
    if let crate::neural::BHead::Learned { net, .. } = &heads.b {
        fwd += net.macs();
        rev += 2 * net.macs();
    }
    let stages = (4 * substeps.max(1) * steps * windows) as f64;
    let per_stage = match gradient {
        None => fwd,
        Some(GradientMethod::Backprop) => fwd + rev,
        Some(GradientMethod::Adjoint) => 2 * fwd + rev,
    };
    Ok(2.0 * per_stage as f64 * stages)
}
