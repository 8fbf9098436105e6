//! Exporting a run folder's policy as ONNX (`pfg export`): the deterministic actor with its
//! observation normaliser (and the ROA history encoder) folded in, see [`crate::rl::onnx`]; for
//! a loco-manipulation run, the action map that turns its outputs into joint PD targets
//! ([`crate::task::ActionMapSpec`]) in the file's metadata (`pfg.action_mode`, `pfg.action_map`)
//! and in the run folder (`action_map.json`).

use super::run_dir::io;
use crate::config::{TaskName, TrainConfig};
use crate::error::{Error, Result};
use crate::rl::envs::Pendulum;
use crate::rl::onnx::{OnnxOptions, OnnxSummary, export_onnx_with_metadata};
use crate::rl::{VecEnv, load_run};
use crate::task::{ActionMapSpec, ArmAction, LocoManip, eval::eval_env_config};
use crate::workflow::check_config_matches_checkpoint;
use std::path::{Path, PathBuf};

/// What [`export_run`] wrote.
#[derive(Clone, Debug)]
pub struct ExportedRun {
    /// The ONNX file's inputs, outputs and sizes.
    pub summary: OnnxSummary,
    /// The action map (loco-manipulation runs): its mode and `<run>/action_map.json`.
    pub action_map: Option<(ArmAction, PathBuf)>,
}

/// The metadata key of the action map's JSON in an exported file.
pub const ACTION_MAP_KEY: &str = "pfg.action_map";

/// The action map of an exported loco-manipulation policy, read from the file's metadata.
pub fn action_map_from_metadata(meta: &[(String, String)], what: &str) -> Result<ActionMapSpec> {
    let text = meta
        .iter()
        .find(|(k, _)| k == ACTION_MAP_KEY)
        .map(|(_, v)| v)
        .ok_or_else(|| Error::InvalidArgument {
            what: what.into(),
            message: format!(
                "no {ACTION_MAP_KEY} in the metadata: export the run again with this pfg"
            ),
        })?;
    let map: ActionMapSpec = serde_json::from_str(text).map_err(|e| Error::InvalidArgument {
        what: format!("{what} metadata {ACTION_MAP_KEY}"),
        message: e.to_string(),
    })?;
    map.validate()?;
    Ok(map)
}

/// Writes the policy checkpointed in `run` (any task) to the ONNX file `onnx`; for a
/// loco-manipulation run, with its action map in the metadata and `<run>/action_map.json`.
pub fn export_run(run: &Path, onnx: &Path, options: &OnnxOptions) -> Result<ExportedRun> {
    let cfg = TrainConfig::load(&run.join("config.toml"), &[])?;
    let (spec, map) = match cfg.task.name {
        TaskName::Pendulum => (Pendulum::new(1).spec().clone(), None),
        TaskName::LocoManip => {
            let env = LocoManip::for_robot(eval_env_config(&cfg.env), 1, &cfg.robot)?;
            (env.spec().clone(), Some(env.action_map().clone()))
        }
    };
    let saved = load_run(run, &spec)?;
    check_config_matches_checkpoint(run, &cfg, &saved)?;
    let mut extra = Vec::new();
    let mut written = None;
    if let Some(map) = &map {
        let json = serde_json::to_string_pretty(map).map_err(|e| Error::InvalidArgument {
            what: "action map".into(),
            message: e.to_string(),
        })?;
        let mode = serde_json::to_value(map.mode)
            .ok()
            .and_then(|v| v.as_str().map(String::from))
            .unwrap_or_default();
        extra.push(("pfg.action_mode".to_string(), mode));
        extra.push((ACTION_MAP_KEY.to_string(), json.clone()));
        written = Some((map.mode, run.join("action_map.json"), json));
    }
    let summary = export_onnx_with_metadata(&saved.ppo, spec.actor_obs, onnx, options, &extra)?;
    // The run folder's copy only once the file exists: a failed export changes nothing.
    let written = match written {
        Some((mode, path, json)) => {
            let tmp = run.join("action_map.json.tmp");
            io(&tmp, std::fs::write(&tmp, json + "\n"))?;
            io(&path, std::fs::rename(&tmp, &path))?;
            Some((mode, path))
        }
        None => None,
    };
    Ok(ExportedRun {
        summary,
        action_map: written,
    })
}
