#![doc = include_str!("../README.md")]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

mod adam;
mod checkpoint;
mod dataset;
mod dynamics;
mod engine;
mod error;
mod evaluation;
mod import;
mod kernels;
mod lm;
mod mlp;
mod model;
mod neural;
mod rigid_body;
mod rollout;
mod train_error;
mod trainer;

pub use adam::Adam;
pub use checkpoint::{
    CHECKPOINT_JSON, Checkpoint, CheckpointFiles, CheckpointMeta, MODEL_SAFETENSORS, OPTIMIZER_SAFETENSORS,
    checkpoint_files, load_checkpoint, remove_stale_sets, save_checkpoint, write_atomic,
};
pub use dataset::{
    DATASET_METADATA_NAME, Dataset, DatasetError, DatasetMeta, FORMAT_VERSION, FlightTrajectory, ReadOptions,
    RecordId, WINDOW_SCHEMA_JSON, WINDOW_SCHEMA_NAME, WINDOW_TOPIC, Window,
};
pub use dynamics::{Dynamics, Integrator, MomentumState, VelocityState, rk4, rkmk4};
pub use engine::GradientMethod;
pub use error::ModelError;
pub use evaluation::{
    Evaluation, FlightEvaluation, RotationSweep, ScaleFit, Spread, WEAK_ENTRY_RATIO, evaluate_model,
    evaluate_model_until, fit_scales, rollout_pair, rotation_sweep, rotation_sweep_until,
};
pub use import::{
    ControlTiming, DEFAULT_NPY_COLUMNS, ImportError, ImportFormat, ImportOptions, ImportReport, SampleTable,
    TIMING_WARNING_RATIO, TimingCheck, VelocityFrame, Windowing, import_files, read_samples,
};
pub use kernels::{Scalar, matmul_peak_gflops};
pub use lm::{LmConfig, LmState};
pub use mlp::MlpLayout;
pub use model::{HamiltonianModel, ModelTerms};
pub use neural::{InputMatrixConfig, MassBlockConfig, ModelConfig, NeuralHamiltonian, PotentialConfig};
pub use rigid_body::{MAX_RIGID_BODY_INPUTS, RigidBody, STANDARD_GRAVITY_M_S2};
pub use rollout::{Flight, RolloutMethod, flights_from_windows, rollout, state_errors};
pub use train_error::TrainError;
pub use trainer::{
    EvaluationConfig, LossEvaluator, LossRecord, MAX_MODEL_PARAMS, Optimizer, Precision, Schedule,
    StepOutcome, TrainConfig, Trainer, TrainingConfig, TruthConfig, check_dataset, dataset_hash,
    matmul_flops, model_param_count,
};
