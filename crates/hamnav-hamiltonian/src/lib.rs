#![doc = include_str!("../README.md")]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

// Always: the model trait, the true rigid body, Hamilton's equations and their integrators.
mod dynamics;
mod error;
mod model;
mod rigid_body;

// `neural`: the learned model.
#[cfg(feature = "neural")]
mod kernels;
#[cfg(feature = "neural")]
mod mlp;
#[cfg(feature = "neural")]
mod neural;

// `data`: datasets, import, window rollouts.
#[cfg(feature = "data")]
mod dataset;
#[cfg(feature = "data")]
mod import;
#[cfg(feature = "data")]
mod rollout;
#[cfg(feature = "data")]
mod ros2;
#[cfg(feature = "data")]
mod samples;
#[cfg(feature = "data")]
mod ulog;

#[cfg(any(feature = "neural", feature = "data"))]
mod train_error;

// `training`: the engine, optimizers, checkpoints and the evaluation against the truth.
#[cfg(feature = "training")]
mod adam;
#[cfg(feature = "training")]
mod checkpoint;
#[cfg(feature = "training")]
mod engine;
#[cfg(feature = "training")]
mod evaluation;
#[cfg(feature = "training")]
mod lm;
#[cfg(feature = "training")]
mod trainer;

pub use dynamics::{Dynamics, Integrator, MomentumState, VelocityState, rk4, rkmk4};
pub use error::ModelError;
pub use model::{HamiltonianModel, ModelTerms};
pub use rigid_body::{MAX_RIGID_BODY_INPUTS, RigidBody, STANDARD_GRAVITY_M_S2};

#[cfg(feature = "neural")]
pub use kernels::{Scalar, matmul_peak_gflops};
#[cfg(feature = "neural")]
pub use mlp::MlpLayout;
#[cfg(feature = "neural")]
pub use neural::{InputMatrixConfig, MassBlockConfig, ModelConfig, NeuralHamiltonian, PotentialConfig};

#[cfg(feature = "data")]
pub use dataset::{
    DATASET_METADATA_NAME, Dataset, DatasetError, DatasetMeta, FORMAT_VERSION, FlightTrajectory, ReadOptions,
    RecordId, WINDOW_SCHEMA_JSON, WINDOW_SCHEMA_NAME, WINDOW_TOPIC, Window,
};
#[cfg(feature = "data")]
pub use import::{
    ControlTiming, DEFAULT_NPY_COLUMNS, HELD_CONTROL_WARNING, ImportError, ImportFormat, ImportOptions,
    ImportReport, SampleTable, TIMING_WARNING_RATIO, TimingCheck, VelocityFrame, WindowControl, Windowing,
    import_files, read_samples,
};
#[cfg(feature = "data")]
pub use rollout::{Flight, RolloutMethod, flights_from_windows, rollout, state_errors};
#[cfg(feature = "data")]
pub use ros2::{
    ACTUATOR_MOTORS, CdrReader, CdrWriter, Header as Ros2Header, INPUT_SCHEMAS, ODOMETRY, POSE_STAMPED,
    RC_OUT, Ros2Channel, Ros2Message, Ros2Options, Ros2Time, TWIST_STAMPED, WRENCH_STAMPED, decode_message,
    encode_message, read_ros2_samples, ros2_channels,
};
#[cfg(feature = "data")]
pub use ulog::{
    TopicStats, ULOG_MAGIC, UlogFile, UlogInput, UlogOptions, UlogPose, UlogReport, UlogSegment, UlogTopic,
    body_velocity_flu, enu_flu_from_ned_frd, enu_from_ned, flu_from_frd, ned_frd_from_enu_flu, read_ulog,
    read_ulog_samples,
};

#[cfg(any(feature = "neural", feature = "data"))]
pub use train_error::TrainError;

#[cfg(feature = "training")]
pub use adam::Adam;
#[cfg(feature = "training")]
pub use checkpoint::{
    CHECKPOINT_JSON, Checkpoint, CheckpointFiles, CheckpointMeta, MODEL_SAFETENSORS, OPTIMIZER_SAFETENSORS,
    checkpoint_files, load_checkpoint, remove_stale_sets, save_checkpoint, write_atomic,
};
#[cfg(feature = "training")]
pub use engine::GradientMethod;
#[cfg(feature = "training")]
pub use evaluation::{
    Evaluation, FlightEvaluation, FlightRollout, ModelErrors, RolloutEvaluation, RotationSweep, ScaleFit,
    Spread, WEAK_ENTRY_RATIO, evaluate_model, evaluate_model_until, evaluate_rollouts_until, fit_scales,
    rollout_pair, rotation_sweep, rotation_sweep_until,
};
#[cfg(feature = "training")]
pub use lm::{LmConfig, LmState};
#[cfg(feature = "training")]
pub use trainer::{
    EvaluationConfig, LossEvaluator, LossRecord, MAX_MODEL_PARAMS, Optimizer, Precision, Schedule,
    StepOutcome, TrainConfig, Trainer, TrainingConfig, TruthConfig, check_dataset, dataset_hash,
    matmul_flops, model_param_count,
};
