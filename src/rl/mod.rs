//! Reinforcement learning: the pieces of PPO as pure functions and small stateful types, in
//! four groups as rsl_rl splits them — [`nets`] (the networks and their kernels), [`algorithm`]
//! (PPO, its losses, ROA, symmetry, the learner's state), [`training`] (storage, GAE, the runner
//! and its logs) and [`export`] (deployment, ONNX) — beside the env interface and [`envs`].
//!
//! - [`VecEnv`]: batched envs with named observation groups and reward streams;
//! - [`envs::Pendulum`]: gymnasium's Pendulum-v1, vectorised;
//! - [`gae`]: advantages and returns with terminations and time-outs kept apart;
//! - [`loss`]: PPO's clipped surrogate and value losses, Gaussian log-probability, entropy, KL;
//!   [`fused_loss`]: the same per minibatch as two CPU ops with their backward written out;
//! - [`AdvantageMixing`] and [`RoaConfig`]: the DWBC baselines (advantage mixing, regularized
//!   online adaptation);
//! - [`storage`]: the rollout buffer, the minibatch gather, per-stream GAE assembly;
//! - [`symmetry`]: left–right mirror augmentation and the mirror loss;
//! - [`Runner`]: the training loop with logs, checkpoints and resume;
//! - [`RunningNormalizer`]: the observation normaliser that travels with the policy;
//! - [`distributed`]: data-parallel training over processes (feature `mpi`);
//! - [`onnx`]: ONNX export of the deployed policy (normaliser and ROA history encoder folded in).

pub mod algorithm;
pub mod distributed;
mod env;
pub mod envs;
pub mod export;
pub mod nets;
pub mod training;

// Each file at its flat path too (`rl::loss`, `rl::onnx`, …), as before the grouping.
pub use self::algorithm::{fused_loss, loss, roa, symmetry};
use self::algorithm::{learner_state, ppo, ppo_config};
use self::export::deploy;
pub use self::export::onnx;
#[cfg(feature = "onnx")]
pub use self::export::onnx_runtime;
use self::nets::{device, init, normalizer, policy};
pub use self::nets::{fused, optim};
use self::training::{gae, runner};
pub use self::training::{storage, tensorboard};

pub use self::deploy::{ActionSource, DeployedPolicy};
pub use self::device::ComputeDevice;
pub use self::env::{EnvSpec, Observations, Step, VecEnv};
pub use self::gae::{GaeInputs, gae};
pub use self::init::deterministic_init;
pub use self::learner_state::LearnerState;
pub use self::normalizer::{BatchMoments, RunningNormalizer, replace_bad_rows, rows_except};
pub use self::onnx::{OnnxOptions, OnnxSummary, export_onnx, onnx_bytes};
pub use self::policy::{ActorCritic, Mlp, MlpKernels, PolicyConfig, StdCeiling};
pub use self::ppo::{Ppo, UpdateStats};
pub use self::ppo_config::{AdvantageMixing, LateKlTarget, LrSchedule, PpoConfig};
pub use self::roa::{HistoryBuffer, RoaConfig, RoaNets};
pub use self::runner::{
    CheckpointSummary, IterationRecord, Runner, RunnerConfig, SavedRun, checkpoint_summary,
    collect_rollout, load_run,
};
pub use self::storage::{CollectTimes, FinalObservation, Rollout, RolloutBuffer};
pub use self::symmetry::{MirrorMaps, SignedPermutation, SymmetryConfig};
