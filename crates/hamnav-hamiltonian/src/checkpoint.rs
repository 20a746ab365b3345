//! Checkpoints of a training run, so that a learned model can be loaded by other crates and
//! tools and a run resumed bit for bit:
//!
//! - `model.safetensors`: the weights (f64; `[out, in]` row-major, PyTorch's `Linear` layout);
//! - `optimizer.safetensors`: Adam's moments `m`, `v`;
//! - `checkpoint.json`: the config, the dataset hash, the iteration, the loss history, Adam's
//!   step count and the SHA-256 of both tensor files (a mismatch is reported as corruption).
//!
//! Every file is written to a temporary name and renamed into place, `checkpoint.json` last.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::adam::Adam;
use crate::lm::LmState;
use crate::neural::NeuralHamiltonian;
use crate::train_error::TrainError;
use crate::trainer::{LossRecord, TrainConfig, Trainer};

/// File name of the metadata.
pub const CHECKPOINT_JSON: &str = "checkpoint.json";
/// File name of the weights.
pub const MODEL_SAFETENSORS: &str = "model.safetensors";
/// File name of the optimizer moments.
pub const OPTIMIZER_SAFETENSORS: &str = "optimizer.safetensors";
const FORMAT: u32 = 1;

/// The metadata of a checkpoint (`checkpoint.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Format version.
    pub format: u32,
    /// The training configuration.
    pub config: TrainConfig,
    /// SHA-256 of the train and test data ([`crate::dataset_hash`]).
    pub dataset_hash: String,
    /// Iterations completed.
    pub iteration: u64,
    /// The loss history up to `iteration`.
    pub history: Vec<LossRecord>,
    /// Number of learned parameters.
    pub params: usize,
    /// Adam's step count and constants (its moments are in `optimizer.safetensors`).
    pub adam_t: u64,
    /// Adam's beta1.
    pub adam_beta1: f64,
    /// Adam's beta2.
    pub adam_beta2: f64,
    /// Adam's epsilon.
    pub adam_epsilon: f64,
    /// SHA-256 of `model.safetensors`.
    pub model_sha256: String,
    /// SHA-256 of `optimizer.safetensors`.
    pub optimizer_sha256: String,
    /// The Levenberg-Marquardt state (schedules with that phase).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lm: Option<LmState>,
}

/// A loaded checkpoint.
#[derive(Clone, Debug)]
pub struct Checkpoint {
    /// Its metadata.
    pub meta: CheckpointMeta,
    /// The model.
    pub model: NeuralHamiltonian,
    /// The optimizer.
    pub adam: Adam,
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

fn f64_bytes(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn serialize(tensors: &[(String, Vec<usize>, Vec<f64>)], path: &Path) -> Result<Vec<u8>, TrainError> {
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> =
        tensors.iter().map(|(n, s, v)| (n.clone(), s.clone(), f64_bytes(v))).collect();
    let mut views = Vec::new();
    for (n, s, b) in &bytes {
        let view = TensorView::new(Dtype::F64, s.clone(), b)
            .map_err(|e| TrainError::Checkpoint { path: path.to_path_buf(), reason: e.to_string() })?;
        views.push((n.clone(), view));
    }
    let mut info = HashMap::new();
    info.insert("format".to_string(), "hamnav".to_string());
    safetensors::serialize(views, Some(info))
        .map_err(|e| TrainError::Checkpoint { path: path.to_path_buf(), reason: e.to_string() })
}

/// Named tensors `(name, shape, values)`.
type Tensors = Vec<(String, Vec<usize>, Vec<f64>)>;

fn deserialize(bytes: &[u8], path: &Path) -> Result<Tensors, TrainError> {
    let corrupt = |reason: String| TrainError::Checkpoint { path: path.to_path_buf(), reason };
    let st =
        SafeTensors::deserialize(bytes).map_err(|e| corrupt(format!("not a valid safetensors file: {e}")))?;
    let mut out = Vec::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F64 {
            return Err(corrupt(format!("tensor `{name}` has dtype {:?}, expected F64", view.dtype())));
        }
        let v: Vec<f64> = view
            .data()
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect();
        out.push((name, view.shape().to_vec(), v));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, synced, renamed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), TrainError> {
    use std::io::Write;
    let tmp = path.with_extension(format!("{}.tmp", path.extension().and_then(|e| e.to_str()).unwrap_or("")));
    let mut f = std::fs::File::create(&tmp).map_err(|e| TrainError::io(&tmp, e))?;
    f.write_all(bytes).map_err(|e| TrainError::io(&tmp, e))?;
    f.sync_all().map_err(|e| TrainError::io(&tmp, e))?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(|e| TrainError::io(path, e))
}

/// Saves the trainer's state into folder `dir` (created if needed).
pub fn save_checkpoint(dir: &Path, trainer: &Trainer) -> Result<(), TrainError> {
    std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
    let model_path = dir.join(MODEL_SAFETENSORS);
    let opt_path = dir.join(OPTIMIZER_SAFETENSORS);
    let model_bytes = serialize(&trainer.model().tensors(), &model_path)?;
    let adam = trainer.optimizer();
    let opt_bytes = serialize(
        &[
            ("m".to_string(), vec![adam.m.len()], adam.m.clone()),
            ("v".to_string(), vec![adam.v.len()], adam.v.clone()),
        ],
        &opt_path,
    )?;
    let meta = CheckpointMeta {
        format: FORMAT,
        config: trainer.config().clone(),
        dataset_hash: trainer.dataset_hash().to_string(),
        iteration: trainer.iteration(),
        history: trainer.history().to_vec(),
        params: trainer.model().num_params(),
        adam_t: adam.t,
        adam_beta1: adam.beta1,
        adam_beta2: adam.beta2,
        adam_epsilon: adam.epsilon,
        model_sha256: sha256_hex(&model_bytes),
        optimizer_sha256: sha256_hex(&opt_bytes),
        lm: trainer.lm_state(),
    };
    let json_path = dir.join(CHECKPOINT_JSON);
    let json = serde_json::to_vec_pretty(&meta)
        .map_err(|e| TrainError::Checkpoint { path: json_path.clone(), reason: e.to_string() })?;
    write_atomic(&model_path, &model_bytes)?;
    write_atomic(&opt_path, &opt_bytes)?;
    write_atomic(&json_path, &json)
}

/// The checkpoint folder for a path that is either the folder or its `checkpoint.json`.
fn checkpoint_dir(path: &Path) -> PathBuf {
    if path.is_dir() { path.to_path_buf() } else { path.parent().map(Path::to_path_buf).unwrap_or_default() }
}

/// Loads a checkpoint from its folder (or its `checkpoint.json`). Errors name the file that
/// is missing or corrupt.
pub fn load_checkpoint(path: impl AsRef<Path>) -> Result<Checkpoint, TrainError> {
    let dir = checkpoint_dir(path.as_ref());
    let json_path = dir.join(CHECKPOINT_JSON);
    let read = |p: &Path| std::fs::read(p).map_err(|e| TrainError::io(p, e));
    let json = read(&json_path)?;
    let meta: CheckpointMeta = serde_json::from_slice(&json).map_err(|e| TrainError::Checkpoint {
        path: json_path.clone(),
        reason: format!("corrupt metadata: {e}"),
    })?;
    if meta.format != FORMAT {
        return Err(TrainError::Checkpoint {
            path: json_path,
            reason: format!("unknown format {}", meta.format),
        });
    }
    let model_path = dir.join(MODEL_SAFETENSORS);
    let model_bytes = read(&model_path)?;
    if sha256_hex(&model_bytes) != meta.model_sha256 {
        return Err(TrainError::Checkpoint {
            path: model_path,
            reason: format!("corrupt: its SHA-256 does not match the one recorded in {CHECKPOINT_JSON}"),
        });
    }
    let tensors = deserialize(&model_bytes, &model_path)?;
    let model = NeuralHamiltonian::from_tensors(&meta.config.model, &tensors)
        .map_err(|e| TrainError::Checkpoint { path: model_path.clone(), reason: e.to_string() })?;
    let opt_path = dir.join(OPTIMIZER_SAFETENSORS);
    let opt_bytes = read(&opt_path)?;
    if sha256_hex(&opt_bytes) != meta.optimizer_sha256 {
        return Err(TrainError::Checkpoint {
            path: opt_path,
            reason: format!("corrupt: its SHA-256 does not match the one recorded in {CHECKPOINT_JSON}"),
        });
    }
    let opt = deserialize(&opt_bytes, &opt_path)?;
    let get = |name: &str| -> Result<Vec<f64>, TrainError> {
        let t = opt.iter().find(|t| t.0 == name).ok_or_else(|| TrainError::Checkpoint {
            path: opt_path.clone(),
            reason: format!("tensor `{name}` is missing"),
        })?;
        if t.2.len() != model.num_params() {
            return Err(TrainError::Checkpoint {
                path: opt_path.clone(),
                reason: format!("tensor `{name}` has {} entries, expected {}", t.2.len(), model.num_params()),
            });
        }
        Ok(t.2.clone())
    };
    let adam = Adam {
        beta1: meta.adam_beta1,
        beta2: meta.adam_beta2,
        epsilon: meta.adam_epsilon,
        t: meta.adam_t,
        m: get("m")?,
        v: get("v")?,
    };
    Ok(Checkpoint { meta, model, adam })
}

impl NeuralHamiltonian {
    /// Loads the learned model of a training run from its folder (or its `checkpoint.json`).
    pub fn load(path: impl AsRef<Path>) -> Result<Self, TrainError> {
        let dir = checkpoint_dir(path.as_ref());
        let json_path = dir.join(CHECKPOINT_JSON);
        let json = std::fs::read(&json_path).map_err(|e| TrainError::io(&json_path, e))?;
        let meta: CheckpointMeta = serde_json::from_slice(&json).map_err(|e| TrainError::Checkpoint {
            path: json_path.clone(),
            reason: format!("corrupt metadata: {e}"),
        })?;
        let model_path = dir.join(MODEL_SAFETENSORS);
        let bytes = std::fs::read(&model_path).map_err(|e| TrainError::io(&model_path, e))?;
        if sha256_hex(&bytes) != meta.model_sha256 {
            return Err(TrainError::Checkpoint {
                path: model_path,
                reason: format!("corrupt: its SHA-256 does not match the one recorded in {CHECKPOINT_JSON}"),
            });
        }
        let tensors = deserialize(&bytes, &model_path)?;
        NeuralHamiltonian::from_tensors(&meta.config.model, &tensors)
            .map_err(|e| TrainError::Checkpoint { path: model_path, reason: e.to_string() })
    }
}

impl Trainer {
    /// Resumes the run saved in checkpoint `ckpt` with `config` (whose model structure must be
    /// the checkpoint's) on the same data.
    pub fn from_checkpoint(
        config: TrainConfig,
        ckpt: Checkpoint,
        train: &crate::dataset::Dataset,
        test: &crate::dataset::Dataset,
    ) -> Result<Self, TrainError> {
        let Checkpoint { meta, model, adam } = ckpt;
        let mut t = Trainer::resume(
            config,
            model,
            adam,
            meta.iteration,
            meta.history,
            &meta.dataset_hash,
            train,
            test,
        )?;
        if t.lm.is_some()
            && let Some(state) = meta.lm
        {
            t.lm = Some(state);
        }
        Ok(t)
    }
}
