//! Checkpoints of a training run, so that a learned model can be loaded by other crates and
//! tools and a run resumed bit for bit. A checkpoint is one set of files in the run folder:
//!
//! - `checkpoint.json`: the config, the dataset hash, the iteration, the loss history, Adam's
//!   step count, the name of the set's folder and the SHA-256 of both tensor files in it (a
//!   mismatch is reported as corruption);
//! - `checkpoint-<iteration>-<hash>/model.safetensors`: the weights (f64; `[out, in]`
//!   row-major, PyTorch's `Linear` layout);
//! - `checkpoint-<iteration>-<hash>/optimizer.safetensors`: Adam's moments `m`, `v`.
//!
//! The set is committed as a whole, so a run killed at any instant keeps a resumable
//! checkpoint: the tensor files are written into a fresh temporary folder, synced, and the
//! folder renamed to its final name (`<hash>` is of its contents); then `checkpoint.json`,
//! which names that folder, is written to a temporary name, synced and renamed over the old
//! one. That rename is the commit: before it the old set is complete and in use, after it the
//! new one. Only then are the folders no `checkpoint.json` names (the previous set, a set or
//! temporary folder left by a killed run) removed. The reader follows `checkpoint.json` only,
//! so it never sees a partial set; it bounds every read by what the configuration describes,
//! so corrupt or hostile files are errors, not huge allocations. Checkpoints of format 1
//! (the tensor files next to `checkpoint.json`) are still read.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::adam::Adam;
use crate::lm::LmState;
use crate::neural::NeuralHamiltonian;
use crate::train_error::TrainError;
use crate::trainer::{LossRecord, TrainConfig, Trainer, model_param_count};

/// File name of the metadata, the commit point of a checkpoint.
pub const CHECKPOINT_JSON: &str = "checkpoint.json";
/// File name of the weights (in the checkpoint's folder).
pub const MODEL_SAFETENSORS: &str = "model.safetensors";
/// File name of the optimizer moments (in the checkpoint's folder).
pub const OPTIMIZER_SAFETENSORS: &str = "optimizer.safetensors";
/// The format written: the tensors in the folder `checkpoint.json` names.
const FORMAT: u32 = 2;
/// The format of the first checkpoints: the tensors next to `checkpoint.json` (read only).
const FORMAT_FLAT: u32 = 1;
/// Committed sets are folders `checkpoint-<iteration>-<hash>`.
const SET_PREFIX: &str = "checkpoint-";
/// Sets being written are folders `.checkpoint-tmp-<pid>`.
const TMP_PREFIX: &str = ".checkpoint-tmp-";
/// The largest `checkpoint.json` read (the loss history of ~10^6 iterations).
const MAX_JSON_BYTES: u64 = 256 << 20;
/// What a tensor file may hold besides its values (the safetensors header).
const MAX_HEADER_BYTES: u64 = 1 << 20;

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
    /// The folder (in the run folder) holding this checkpoint's tensor files (format 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub files: Option<String>,
}

/// Where the files of a run's committed checkpoint are.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CheckpointFiles {
    /// `checkpoint.json`.
    pub json: PathBuf,
    /// The folder of the tensor files.
    pub dir: PathBuf,
    /// `model.safetensors`.
    pub model: PathBuf,
    /// `optimizer.safetensors`.
    pub optimizer: PathBuf,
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

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, synced, renamed,
/// and the folder synced (so the rename survives a power loss).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), TrainError> {
    let tmp = path.with_extension(format!("{}.tmp", path.extension().and_then(|e| e.to_str()).unwrap_or("")));
    write_synced(&tmp, bytes)?;
    std::fs::rename(&tmp, path).map_err(|e| TrainError::io(path, e))?;
    sync_dir(path.parent().unwrap_or(Path::new(".")))
}

/// Creates `path` with `bytes` and syncs it.
fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), TrainError> {
    use std::io::Write;
    let mut f = std::fs::File::create(path).map_err(|e| TrainError::io(path, e))?;
    f.write_all(bytes).map_err(|e| TrainError::io(path, e))?;
    f.sync_all().map_err(|e| TrainError::io(path, e))
}

/// Syncs a folder's entries (its renames) to disk; a no-op where folders cannot be opened.
fn sync_dir(dir: &Path) -> Result<(), TrainError> {
    #[cfg(unix)]
    {
        let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
        let f = std::fs::File::open(dir).map_err(|e| TrainError::io(dir, e))?;
        f.sync_all().map_err(|e| TrainError::io(dir, e))?;
    }
    #[cfg(not(unix))]
    let _ = dir;
    Ok(())
}

/// Reads at most `max` bytes of `path`: a longer file is an error (checked before reading).
fn read_bounded(path: &Path, max: u64, what: &str) -> Result<Vec<u8>, TrainError> {
    let f = std::fs::File::open(path).map_err(|e| TrainError::io(path, e))?;
    let len = f.metadata().map_err(|e| TrainError::io(path, e))?.len();
    let too_big = || TrainError::Checkpoint {
        path: path.to_path_buf(),
        reason: format!("corrupt: more than {max} bytes ({what})"),
    };
    if len > max {
        return Err(too_big());
    }
    let mut bytes = Vec::with_capacity(len as usize);
    f.take(max + 1).read_to_end(&mut bytes).map_err(|e| TrainError::io(path, e))?;
    if bytes.len() as u64 > max {
        return Err(too_big());
    }
    Ok(bytes)
}

/// Whether `name` is a set's folder as [`save_checkpoint`] names them:
/// `checkpoint-<iteration, 8+ digits>-<16 hex digits>[-<digits>]` (never a path that leaves
/// the run folder, nor a folder of someone else's).
fn is_set_name(name: &str) -> bool {
    let Some(rest) = name.strip_prefix(SET_PREFIX) else { return false };
    let mut parts = rest.split('-');
    let digits = |s: &str, min: usize, max: usize| {
        (min..=max).contains(&s.len()) && s.bytes().all(|b| b.is_ascii_digit())
    };
    let (Some(it), Some(hash)) = (parts.next(), parts.next()) else { return false };
    let hex = hash.len() == 16 && hash.bytes().all(|b| b.is_ascii_hexdigit() && !b.is_ascii_uppercase());
    let suffix = match (parts.next(), parts.next()) {
        (None, _) => true,
        (Some(n), None) => digits(n, 1, 20),
        _ => false,
    };
    digits(it, 8, 20) && hex && suffix
}

/// The run folder for a path that is either the folder or its `checkpoint.json`.
fn checkpoint_dir(path: &Path) -> PathBuf {
    if path.is_dir() { path.to_path_buf() } else { path.parent().map(Path::to_path_buf).unwrap_or_default() }
}

/// Reads and checks `checkpoint.json` of the run at `path` (the folder or the file).
fn read_meta(path: &Path) -> Result<(CheckpointFiles, CheckpointMeta), TrainError> {
    let run = checkpoint_dir(path);
    let json = run.join(CHECKPOINT_JSON);
    let corrupt = |reason: String| TrainError::Checkpoint { path: json.clone(), reason };
    let bytes = read_bounded(&json, MAX_JSON_BYTES, "a checkpoint's metadata")?;
    let meta: CheckpointMeta =
        serde_json::from_slice(&bytes).map_err(|e| corrupt(format!("corrupt metadata: {e}")))?;
    let dir = match (meta.format, &meta.files) {
        (FORMAT, Some(name)) if is_set_name(name) => run.join(name),
        (FORMAT, Some(name)) => {
            return Err(corrupt(format!(
                "corrupt metadata: `files` = {name:?} is not a checkpoint folder name"
            )));
        }
        (FORMAT, None) => return Err(corrupt("corrupt metadata: `files` is missing".into())),
        (FORMAT_FLAT, None) => run.clone(),
        (FORMAT_FLAT, Some(_)) => {
            return Err(corrupt("corrupt metadata: `files` in a format-1 checkpoint".into()));
        }
        (f, _) => return Err(corrupt(format!("unknown format {f}"))),
    };
    let files = CheckpointFiles {
        json,
        model: dir.join(MODEL_SAFETENSORS),
        optimizer: dir.join(OPTIMIZER_SAFETENSORS),
        dir,
    };
    Ok((files, meta))
}

/// The files of the checkpoint committed in the run at `path` (the run folder or its
/// `checkpoint.json`), from its `checkpoint.json`.
pub fn checkpoint_files(path: impl AsRef<Path>) -> Result<CheckpointFiles, TrainError> {
    Ok(read_meta(path.as_ref())?.0)
}

/// Reads a tensor file of `values` f64 values and checks it against the SHA-256 recorded in
/// `checkpoint.json`.
fn read_tensor_file(path: &Path, values: usize, sha256: &str) -> Result<Tensors, TrainError> {
    let max = 8 * values as u64 + MAX_HEADER_BYTES;
    let bytes =
        read_bounded(path, max, &format!("{values} f64 values as the checkpoint's config describes"))?;
    if sha256_hex(&bytes) != sha256 {
        return Err(TrainError::Checkpoint {
            path: path.to_path_buf(),
            reason: format!("corrupt: its SHA-256 does not match the one recorded in {CHECKPOINT_JSON}"),
        });
    }
    deserialize(&bytes, path)
}

/// The model of a checkpoint: its tensors checked against the config's structure.
fn read_model(files: &CheckpointFiles, meta: &CheckpointMeta) -> Result<NeuralHamiltonian, TrainError> {
    let corrupt = |path: &Path, reason: String| TrainError::Checkpoint { path: path.to_path_buf(), reason };
    let params = model_param_count(&meta.config.model)
        .map_err(|e| corrupt(&files.json, format!("corrupt metadata: {e}")))?;
    if meta.params != params {
        return Err(corrupt(
            &files.json,
            format!("corrupt metadata: `params` = {} but the model structure has {params}", meta.params),
        ));
    }
    let tensors = read_tensor_file(&files.model, params, &meta.model_sha256)?;
    NeuralHamiltonian::from_tensors(&meta.config.model, &tensors)
        .map_err(|e| corrupt(&files.model, e.to_string()))
}

/// Saves the trainer's state into the run folder `dir` (created if needed) as one set,
/// committed by the rename of `checkpoint.json` (see the module documentation); removes the
/// sets and temporary folders no longer named by it.
pub fn save_checkpoint(dir: &Path, trainer: &Trainer) -> Result<(), TrainError> {
    std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
    let model_bytes = serialize(&trainer.model().tensors(), &dir.join(MODEL_SAFETENSORS))?;
    let adam = trainer.optimizer();
    let opt_bytes = serialize(
        &[
            ("m".to_string(), vec![adam.m.len()], adam.m.clone()),
            ("v".to_string(), vec![adam.v.len()], adam.v.clone()),
        ],
        &dir.join(OPTIMIZER_SAFETENSORS),
    )?;
    let (model_sha256, optimizer_sha256) = (sha256_hex(&model_bytes), sha256_hex(&opt_bytes));
    // The set's name depends only on its contents (and the iteration, for people): saving the
    // same state again (a resumed run at the same iteration) names the same folder, so the
    // metadata are those of an uninterrupted run.
    let content = sha256_hex(format!("{model_sha256}{optimizer_sha256}").as_bytes());
    let committed = read_meta(dir).ok().and_then(|(_, m)| m.files);
    let same = |set: &Path| {
        std::fs::read(set.join(MODEL_SAFETENSORS)).is_ok_and(|b| b == model_bytes)
            && std::fs::read(set.join(OPTIMIZER_SAFETENSORS)).is_ok_and(|b| b == opt_bytes)
    };
    let mut set = format!("{SET_PREFIX}{:08}-{}", trainer.iteration(), &content[..16]);
    let mut n = 0;
    // A committed folder of this name whose files were damaged since: publish under another.
    while committed.as_deref() == Some(set.as_str()) && !same(&dir.join(&set)) {
        n += 1;
        set = format!("{SET_PREFIX}{:08}-{}-{n}", trainer.iteration(), &content[..16]);
    }
    let set_dir = dir.join(&set);
    if committed.as_deref() != Some(set.as_str()) {
        let tmp = dir.join(format!("{TMP_PREFIX}{}", std::process::id()));
        remove_dir_if_exists(&tmp)?;
        std::fs::create_dir(&tmp).map_err(|e| TrainError::io(&tmp, e))?;
        write_synced(&tmp.join(MODEL_SAFETENSORS), &model_bytes)?;
        write_synced(&tmp.join(OPTIMIZER_SAFETENSORS), &opt_bytes)?;
        sync_dir(&tmp)?;
        // A folder of that name not committed was left by a run killed before its commit.
        remove_dir_if_exists(&set_dir)?;
        std::fs::rename(&tmp, &set_dir).map_err(|e| TrainError::io(&set_dir, e))?;
        sync_dir(dir)?;
    }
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
        model_sha256,
        optimizer_sha256,
        lm: trainer.lm_state(),
        files: Some(set.clone()),
    };
    let json_path = dir.join(CHECKPOINT_JSON);
    let json = serde_json::to_vec_pretty(&meta)
        .map_err(|e| TrainError::Checkpoint { path: json_path.clone(), reason: e.to_string() })?;
    // The commit.
    write_atomic(&json_path, &json)?;
    remove_stale_sets(dir)
}

fn remove_dir_if_exists(path: &Path) -> Result<(), TrainError> {
    match std::fs::remove_dir_all(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(TrainError::io(path, e)),
        _ => Ok(()),
    }
}

/// Removes from the run folder `dir` what its `checkpoint.json` does not name: the sets of
/// earlier checkpoints, sets and temporary folders of killed runs, the tensor files of a
/// format-1 checkpoint, and a temporary `checkpoint.json.tmp`. Without a readable
/// `checkpoint.json` only the temporary folders and files go.
pub fn remove_stale_sets(dir: &Path) -> Result<(), TrainError> {
    let meta = read_meta(dir).ok();
    let keep = meta.as_ref().and_then(|(_, m)| m.files.clone());
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(TrainError::io(dir, e)),
    };
    for entry in entries {
        let entry = entry.map_err(|e| TrainError::io(dir, e))?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        let path = entry.path();
        let is_dir = entry.file_type().is_ok_and(|t| t.is_dir());
        let stale = if is_dir {
            name.starts_with(TMP_PREFIX)
                || (meta.is_some() && is_set_name(name) && keep.as_deref() != Some(name))
        } else {
            name == format!("{CHECKPOINT_JSON}.tmp")
                || (keep.is_some() && (name == MODEL_SAFETENSORS || name == OPTIMIZER_SAFETENSORS))
        };
        if stale {
            if is_dir {
                remove_dir_if_exists(&path)?;
            } else if let Err(e) = std::fs::remove_file(&path)
                && e.kind() != std::io::ErrorKind::NotFound
            {
                return Err(TrainError::io(&path, e));
            }
        }
    }
    sync_dir(dir)
}

/// Loads the checkpoint committed in a run folder (or its `checkpoint.json`). Errors name
/// the file that is missing or corrupt.
pub fn load_checkpoint(path: impl AsRef<Path>) -> Result<Checkpoint, TrainError> {
    let (files, meta) = read_meta(path.as_ref())?;
    let model = read_model(&files, &meta)?;
    let p = model.num_params();
    let opt = read_tensor_file(&files.optimizer, 2 * p, &meta.optimizer_sha256)?;
    let opt_path = &files.optimizer;
    let get = |name: &str| -> Result<Vec<f64>, TrainError> {
        let t = opt.iter().find(|t| t.0 == name).ok_or_else(|| TrainError::Checkpoint {
            path: opt_path.clone(),
            reason: format!("tensor `{name}` is missing"),
        })?;
        if t.2.len() != p {
            return Err(TrainError::Checkpoint {
                path: opt_path.clone(),
                reason: format!("tensor `{name}` has {} entries, expected {p}", t.2.len()),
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
        let (files, meta) = read_meta(path.as_ref())?;
        read_model(&files, &meta)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_names_are_exactly_the_saved_ones() {
        for ok in ["checkpoint-00000050-0123456789abcdef", "checkpoint-123456789-0123456789abcdef-2"] {
            assert!(is_set_name(ok), "{ok}");
        }
        for bad in [
            "checkpoint-",
            "checkpoint-50-0123456789abcdef",
            "checkpoint-00000050-0123456789ABCDEF",
            "checkpoint-00000050-0123456789abcde",
            "checkpoint-00000050-0123456789abcdef-",
            "checkpoint-00000050-0123456789abcdef-1-2",
            "checkpoint-00000050-0123456789abcdef/..",
            "../checkpoint-00000050-0123456789abcdef",
            ".checkpoint-tmp-1",
            "checkpoint-old",
        ] {
            assert!(!is_set_name(bad), "{bad}");
        }
    }
}
