//! Exporting a run folder's policy as ONNX (`pfg export`): the deterministic actor with its
//! observation normaliser (and the ROA history encoder) folded in, see [`crate::rl::onnx`].

use crate::config::{TaskName, TrainConfig};
use crate::error::Result;
use crate::rl::envs::Pendulum;
use crate::rl::onnx::{OnnxOptions, OnnxSummary, export_onnx_with};
use crate::rl::{VecEnv, load_run};
use crate::task::{LocoManip, eval::eval_env_config};
use crate::workflow::check_config_matches_checkpoint;
use std::path::Path;

/// Writes the policy checkpointed in `run` (any task) to the ONNX file `onnx`.
pub fn export_run(run: &Path, onnx: &Path, options: &OnnxOptions) -> Result<OnnxSummary> {
    let cfg = TrainConfig::load(&run.join("config.toml"), &[])?;
    let spec = match cfg.task.name {
        TaskName::Pendulum => Pendulum::new(1).spec().clone(),
        TaskName::LocoManip => LocoManip::new(eval_env_config(&cfg.env), 1)?.spec().clone(),
    };
    let saved = load_run(run, &spec)?;
    check_config_matches_checkpoint(run, &cfg, &saved)?;
    export_onnx_with(&saved.ppo, spec.actor_obs, onnx, options)
}
