//! The checkpoint reader on damaged and hostile checkpoints: a valid checkpoint of a small run
//! is mutated (bit flips, truncations, random bytes, safetensors headers with wrong or huge
//! shapes, offsets and dtypes, NaN values, `checkpoint.json` fields set to huge, negative,
//! mistyped or path-escaping values), with the SHA-256 in `checkpoint.json` recomputed or
//! not, and `NeuralHamiltonian::load`, `load_checkpoint` and resuming a trainer from what it
//! loads must return (an error naming a file, or a model) without panicking and without any
//! allocation larger than 64 MiB (the checkpoint is a few KiB; a global allocator records the
//! largest request).
//!
//! A fixed proptest seed: the same cases every run. `HAMNAV_FUZZ_CASES` sets the number of
//! cases (default 160) for longer runs.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use hamnav_hamiltonian::{
    CHECKPOINT_JSON, CheckpointFiles, Dataset, NeuralHamiltonian, TrainConfig, Trainer, checkpoint_files,
    load_checkpoint, save_checkpoint,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use sha2::{Digest, Sha256};

/// The largest allocation a case may make.
const HUGE: usize = 64 << 20;

struct Largest;

static LARGEST: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Largest {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        if layout.size() > 1 << 40 {
            // Would abort the process: fail the allocation visibly instead (alloc_error).
            return std::ptr::null_mut();
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        if new_size > 1 << 40 {
            return std::ptr::null_mut();
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Largest = Largest;

const CONFIG: &str = r#"
seed = 5
[model]
inputs = 6
[model.linear_mass]
kind = "learned"
hidden = [4]
scale = 40.0
[model.angular_mass]
kind = "learned"
hidden = [5, 3]
scale = 1e4
[model.potential]
kind = "learned"
hidden = [3]
[model.input_matrix]
kind = "learned"
hidden = [4]
[training]
iterations = 2
optimizer = "adam-then-lm"
lm = { iterations = 1 }
learning_rate = 1e-3
threads = 1
chunk_windows = 4
eval_every = 1
checkpoint_every = 1
"#;

fn data() -> (Dataset, Dataset) {
    (common::simulated_dataset(2, 3, 5, 120.0, 1), common::simulated_dataset(1, 2, 5, 120.0, 2))
}

/// The three files of a checkpoint: `checkpoint.json`, the weights, the optimizer state.
#[derive(Clone)]
struct Files {
    json: Vec<u8>,
    model: Vec<u8>,
    optimizer: Vec<u8>,
}

/// A hostile edit of one file.
#[derive(Clone, Debug)]
enum Edit {
    /// Flip bit `bit` of the byte at `at` (a fraction of the length).
    Flip { file: u8, at: Vec<(f64, u8)> },
    /// Keep the first fraction of the file.
    Truncate { file: u8, keep: f64 },
    /// Overwrite from a fraction of the length on with these bytes.
    Splice { file: u8, at: f64, bytes: Vec<u8> },
    /// Replace the whole file.
    Replace { file: u8, bytes: Vec<u8> },
    /// Rewrite a tensor file's header (the first 8 bytes are its length) with tensor `k`'s
    /// entry changed.
    Header { file: u8, tensor: usize, change: HeaderChange },
    /// Set the 8-byte header length of a tensor file.
    HeaderLength { file: u8, n: u64 },
    /// Set the f64 value `k` (modulo their number) of a tensor file to a special value.
    Value { file: u8, k: usize, value: f64 },
    /// Set a field of `checkpoint.json` (a JSON pointer) to a hostile value.
    Json { pointer: &'static str, value: Hostile },
}

#[derive(Clone, Debug)]
enum HeaderChange {
    Shape(Vec<u64>),
    Offsets(u64, u64),
    Dtype(&'static str),
    Remove,
}

#[derive(Clone, Debug)]
enum Hostile {
    U(u64),
    I(i64),
    F(f64),
    Str(&'static str),
    Null,
    EmptyArray,
    Array(Vec<u64>),
}

impl Hostile {
    fn json(&self) -> serde_json::Value {
        match self {
            Hostile::U(x) => (*x).into(),
            Hostile::I(x) => (*x).into(),
            Hostile::F(x) => serde_json::Number::from_f64(*x).map_or(serde_json::Value::Null, Into::into),
            Hostile::Str(s) => (*s).into(),
            Hostile::Null => serde_json::Value::Null,
            Hostile::EmptyArray => serde_json::Value::Array(vec![]),
            Hostile::Array(v) => v.clone().into(),
        }
    }
}

const POINTERS: &[&str] = &[
    "/format",
    "/files",
    "/params",
    "/iteration",
    "/adam_t",
    "/adam_beta1",
    "/history",
    "/history/0/iteration",
    "/lm/damping",
    "/config/model/inputs",
    "/config/model/angular_mass/hidden",
    "/config/model/angular_mass/hidden/0",
    "/config/model/linear_mass/hidden/0",
    "/config/model/linear_mass/kind",
    "/config/model/potential/hidden",
    "/config/model/input_matrix/hidden/0",
    "/config/model/input_matrix/control_rms",
    "/config/model/input_matrix/control_rms/0",
    "/config/model/angular_mass/scale",
    "/config/training/threads",
    "/config/training/substeps",
    "/config/training/chunk_windows",
    "/config/training/iterations",
    "/config/training/eval_every",
    "/config/training/lm/max_params",
    "/config/training/lm/max_trials",
    "/config/evaluation/rotation_samples",
    "/model_sha256",
];

fn hostile() -> impl Strategy<Value = Hostile> {
    prop_oneof![
        prop_oneof![
            Just(u64::MAX),
            Just(1u64 << 62),
            Just(1u64 << 40),
            Just(1u64 << 31),
            Just(1u64 << 20),
            Just(0u64),
            Just(1u64),
            Just(7u64)
        ]
        .prop_map(Hostile::U),
        prop_oneof![Just(-1i64), Just(i64::MIN)].prop_map(Hostile::I),
        prop_oneof![Just(1e308), Just(-1e308), Just(0.0), Just(-0.0), Just(5e-324)].prop_map(Hostile::F),
        prop_oneof![
            Just("../../etc"),
            Just("checkpoint-1/../../x"),
            Just("/tmp"),
            Just(""),
            Just("checkpoint-"),
            Just("learned"),
            Just("zzz")
        ]
        .prop_map(Hostile::Str),
        Just(Hostile::Null),
        Just(Hostile::EmptyArray),
        prop::collection::vec(prop_oneof![Just(u64::MAX), Just(1u64 << 33), Just(0u64), Just(3u64)], 1..4)
            .prop_map(Hostile::Array),
    ]
}

fn edit() -> impl Strategy<Value = Edit> {
    let file = 0u8..3;
    let tensor_file = 1u8..3;
    prop_oneof![
        (file.clone(), prop::collection::vec((0.0..1.0f64, 0u8..8), 1..6))
            .prop_map(|(file, at)| Edit::Flip { file, at }),
        (file.clone(), 0.0..1.0f64).prop_map(|(file, keep)| Edit::Truncate { file, keep }),
        (file.clone(), 0.0..1.0f64, prop::collection::vec(any::<u8>(), 1..64))
            .prop_map(|(file, at, bytes)| Edit::Splice { file, at, bytes }),
        (file.clone(), prop::collection::vec(any::<u8>(), 0..256))
            .prop_map(|(file, bytes)| Edit::Replace { file, bytes }),
        (
            tensor_file.clone(),
            0usize..20,
            prop_oneof![
                prop::collection::vec(
                    prop_oneof![Just(u64::MAX), Just(1u64 << 40), Just(1u64 << 20), Just(0u64), 0u64..64],
                    0..4
                )
                .prop_map(HeaderChange::Shape),
                (
                    prop_oneof![Just(0u64), Just(u64::MAX), 0u64..4096],
                    prop_oneof![Just(0u64), Just(u64::MAX), 0u64..4096]
                )
                    .prop_map(|(a, b)| HeaderChange::Offsets(a, b)),
                prop_oneof![Just("F32"), Just("U8"), Just("BOOL"), Just("F64"), Just("X")]
                    .prop_map(HeaderChange::Dtype),
                Just(HeaderChange::Remove),
            ]
        )
            .prop_map(|(file, tensor, change)| Edit::Header { file, tensor, change }),
        (
            tensor_file.clone(),
            prop_oneof![Just(0u64), Just(7u64), Just(u64::MAX), Just(100_000_001u64), 0u64..100_000]
        )
            .prop_map(|(file, n)| Edit::HeaderLength { file, n }),
        (
            tensor_file,
            any::<usize>(),
            prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(-f64::INFINITY), Just(1e300)]
        )
            .prop_map(|(file, k, value)| Edit::Value { file, k, value }),
        (prop::sample::select(POINTERS), hostile())
            .prop_map(|(pointer, value)| Edit::Json { pointer, value }),
    ]
}

fn pick(files: &mut Files, file: u8) -> &mut Vec<u8> {
    match file {
        0 => &mut files.json,
        1 => &mut files.model,
        _ => &mut files.optimizer,
    }
}

fn index(len: usize, at: f64) -> usize {
    ((len as f64 * at) as usize).min(len.saturating_sub(1))
}

/// The header length, the header JSON and the data of a safetensors file (None if it has no
/// valid header).
fn split(bytes: &[u8]) -> Option<(serde_json::Map<String, serde_json::Value>, Vec<u8>)> {
    let n = u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?) as usize;
    let header = bytes.get(8..8usize.checked_add(n)?)?;
    let json: serde_json::Value = serde_json::from_slice(header).ok()?;
    Some((json.as_object()?.clone(), bytes[8 + n..].to_vec()))
}

fn join(header: &serde_json::Map<String, serde_json::Value>, data: &[u8]) -> Vec<u8> {
    let h = serde_json::to_vec(header).unwrap();
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend(h);
    out.extend(data);
    out
}

fn apply(files: &mut Files, e: &Edit) {
    match e {
        Edit::Flip { file, at } => {
            let b = pick(files, *file);
            for (a, bit) in at {
                if !b.is_empty() {
                    let i = index(b.len(), *a);
                    b[i] ^= 1 << bit;
                }
            }
        }
        Edit::Truncate { file, keep } => {
            let b = pick(files, *file);
            let n = (b.len() as f64 * keep) as usize;
            b.truncate(n);
        }
        Edit::Splice { file, at, bytes } => {
            let b = pick(files, *file);
            let i = index(b.len(), *at);
            for (k, x) in bytes.iter().enumerate() {
                if i + k < b.len() {
                    b[i + k] = *x;
                } else {
                    b.push(*x);
                }
            }
        }
        Edit::Replace { file, bytes } => *pick(files, *file) = bytes.clone(),
        Edit::Header { file, tensor, change } => {
            let b = pick(files, *file);
            let Some((mut header, data)) = split(b) else { return };
            let names: Vec<String> = header.keys().filter(|k| *k != "__metadata__").cloned().collect();
            let name = &names[tensor % names.len()];
            match change {
                HeaderChange::Remove => {
                    header.remove(name);
                }
                HeaderChange::Shape(s) => header[name]["shape"] = s.clone().into(),
                HeaderChange::Offsets(a, c) => header[name]["data_offsets"] = vec![*a, *c].into(),
                HeaderChange::Dtype(d) => header[name]["dtype"] = (*d).into(),
            }
            *b = join(&header, &data);
        }
        Edit::HeaderLength { file, n } => {
            let b = pick(files, *file);
            if b.len() >= 8 {
                b[..8].copy_from_slice(&n.to_le_bytes());
            }
        }
        Edit::Value { file, k, value } => {
            let b = pick(files, *file);
            let Some((header, data)) = split(b) else { return };
            let mut data = data;
            let count = data.len() / 8;
            if count > 0 {
                let i = k % count;
                data[8 * i..8 * i + 8].copy_from_slice(&value.to_le_bytes());
            }
            *b = join(&header, &data);
        }
        Edit::Json { pointer, value } => {
            let Ok(mut json) = serde_json::from_slice::<serde_json::Value>(&files.json) else { return };
            if let Some(slot) = json.pointer_mut(pointer) {
                *slot = value.json();
            }
            files.json = serde_json::to_vec_pretty(&json).unwrap();
        }
    }
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Records the files' SHA-256 in `checkpoint.json` (when it parses), so that the edits reach
/// the tensor parser instead of stopping at the checksum.
fn resign(files: &mut Files) {
    let Ok(mut json) = serde_json::from_slice::<serde_json::Value>(&files.json) else { return };
    if let Some(o) = json.as_object_mut() {
        o.insert("model_sha256".into(), sha256_hex(&files.model).into());
        o.insert("optimizer_sha256".into(), sha256_hex(&files.optimizer).into());
    }
    files.json = serde_json::to_vec_pretty(&json).unwrap();
}

/// Writes the files where the intact checkpoint's are.
fn write(dir: &Path, set: &CheckpointFiles, files: &Files) {
    std::fs::write(dir.join(CHECKPOINT_JSON), &files.json).unwrap();
    std::fs::write(&set.model, &files.model).unwrap();
    std::fs::write(&set.optimizer, &files.optimizer).unwrap();
}

#[test]
fn damaged_checkpoints_are_errors_not_panics_or_huge_allocations() {
    let (train, test) = data();
    let config: TrainConfig = toml::from_str(CONFIG).unwrap();
    let mut trainer = Trainer::new(config, &train, &test).unwrap();
    trainer.step();
    trainer.step();
    let dir = std::env::temp_dir().join(format!("hamnav-checkpoint-fuzz-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    save_checkpoint(&dir, &trainer).unwrap();
    let set = checkpoint_files(&dir).unwrap();
    let good = Files {
        json: std::fs::read(dir.join(CHECKPOINT_JSON)).unwrap(),
        model: std::fs::read(&set.model).unwrap(),
        optimizer: std::fs::read(&set.optimizer).unwrap(),
    };
    // The intact checkpoint loads and resumes.
    let ckpt = load_checkpoint(&dir).unwrap();
    Trainer::from_checkpoint(ckpt.meta.config.clone(), ckpt, &train, &test).unwrap();

    let cases = std::env::var("HAMNAV_FUZZ_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(160);
    let config = Config { cases, failure_persistence: None, ..Config::default() };
    let mut runner = TestRunner::new_with_rng(config, TestRng::deterministic_rng(RngAlgorithm::ChaCha));
    let count = std::cell::Cell::new(0usize);
    let loaded = std::cell::Cell::new(0usize);
    let strategy = (prop::collection::vec(edit(), 1..4), any::<bool>());
    let result = runner.run(&strategy, |(edits, resigned)| {
        count.set(count.get() + 1);
        let mut files = good.clone();
        for e in &edits {
            apply(&mut files, e);
        }
        if resigned {
            resign(&mut files);
        }
        write(&dir, &set, &files);
        LARGEST.store(0, Ordering::Relaxed);
        let model = NeuralHamiltonian::load(&dir);
        let ckpt = load_checkpoint(&dir);
        if let Err(e) = &ckpt {
            // Errors name the file.
            let msg = e.to_string();
            prop_assert!(
                msg.contains(".json") || msg.contains(".safetensors") || msg.contains("checkpoint"),
                "an error that names no file: {msg}"
            );
        }
        if let Ok(ckpt) = ckpt {
            loaded.set(loaded.get() + 1);
            prop_assert!(model.is_ok(), "load_checkpoint succeeded but NeuralHamiltonian::load failed");
            let _ = Trainer::from_checkpoint(ckpt.meta.config.clone(), ckpt, &train, &test);
        }
        let largest = LARGEST.load(Ordering::Relaxed);
        prop_assert!(largest <= HUGE, "an allocation of {largest} bytes");
        Ok(())
    });
    // Restore for the next run's sake and clean up.
    std::fs::remove_dir_all(&dir).unwrap();
    if let Err(e) = result {
        panic!("checkpoint fuzzing failed: {e}");
    }
    assert!(count.get() >= 3, "only {} cases ran", count.get());
    eprintln!("{} damaged checkpoints, {} of them still loaded", count.get(), loaded.get());
}
