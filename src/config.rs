//! Typed training configuration, read from TOML with command-line overrides.
//!
//! ```toml
//! [task]
//! name = "pendulum"
//! num_envs = 16
//! iterations = 120
//!
//! [ppo]
//! gamma = 0.9
//!
//! [policy]
//! actor_hidden = [64, 64]
//!
//! [runner]
//! dir = "runs/pendulum"
//! ```
//!
//! Every section and field is optional (defaults are the documented ones) and unknown fields are
//! errors naming the field. `--set ppo.learning_rate=3e-4` style overrides are applied to the
//! TOML tree before it is checked, so they are validated the same way.

use crate::error::{Error, Result};
use crate::rl::{PolicyConfig, PpoConfig, RunnerConfig};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which task to train.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskName {
    /// Gymnasium's Pendulum-v1, vectorised (the trainer's reference task).
    Pendulum,
    /// The paper's whole-body loco-manipulation task on the Aliengo + Z1 (`[env]` section).
    LocoManip,
}

/// The `[task]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskConfig {
    /// The task. Default `pendulum`.
    pub name: TaskName,
    /// Parallel environments. Default 16.
    pub num_envs: usize,
    /// Training iterations. Default 120.
    pub iterations: usize,
    /// The processes of a data-parallel run (feature `mpi`: `mpirun -np N pfg train`), each
    /// with its own `num_envs` envs: set by the launch and recorded in the run's
    /// `config.toml`, so that a resume on another count is refused. Unset for one process (the
    /// default); a configuration that sets it must be launched on that many ranks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ranks: Option<usize>,
}

impl Default for TaskConfig {
    fn default() -> Self {
        TaskConfig {
            name: TaskName::Pendulum,
            num_envs: 16,
            iterations: 120,
            ranks: None,
        }
    }
}

/// A complete training configuration (the file `pfg train --config` reads; it is also stored in
/// every checkpoint).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Task selection and size.
    pub task: TaskConfig,
    /// PPO hyperparameters.
    pub ppo: PpoConfig,
    /// Network sizes and action noise.
    pub policy: PolicyConfig,
    /// Output folder, checkpoints, seed.
    pub runner: RunnerConfig,
    /// The loco-manipulation task (used when `task.name = "loco_manip"`).
    pub env: crate::task::LocoManipConfig,
    /// The robot of the loco-manipulation task (empty: the built-in Aliengo + Z1).
    pub robot: crate::task::RobotConfig,
}

/// One field where two configurations differ ([`TrainConfig::differences`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldDifference {
    /// Dotted path (`ppo.learning_rate`).
    pub path: String,
    /// The value in the configuration compared from (TOML notation).
    pub ours: String,
    /// The value in the other one.
    pub theirs: String,
}

/// The fields `pfg train --resume` takes from the command line; the rest come from the run.
pub const RESUMABLE_FIELDS: [&str; 3] = [
    "task.iterations",
    "runner.checkpoint_every",
    "runner.progress",
];

fn parse_err(origin: &str, e: impl std::fmt::Display) -> Error {
    Error::InvalidArgument {
        what: format!("config {origin}"),
        message: e.to_string(),
    }
}

/// Sets `path = value` (dotted path, TOML scalar or array literal) in a TOML table.
pub fn apply_override(root: &mut toml::Table, assignment: &str) -> Result<()> {
    let (path, raw) = assignment
        .split_once('=')
        .ok_or_else(|| parse_err("override", format!("'{assignment}' is not key=value")))?;
    let value: toml::Value = match format!("v = {raw}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(raw.into())),
        Err(_) => toml::Value::String(raw.trim().into()),
    };
    let keys: Vec<&str> = path.trim().split('.').collect();
    let mut table = root;
    for (i, k) in keys.iter().enumerate() {
        if i + 1 == keys.len() {
            table.insert((*k).into(), value);
            return Ok(());
        }
        let entry = table
            .entry(k.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        table = entry
            .as_table_mut()
            .ok_or_else(|| parse_err("override", format!("'{k}' in '{path}' is not a section")))?;
    }
    Err(parse_err(
        "override",
        format!("empty key in '{assignment}'"),
    ))
}

impl TrainConfig {
    /// Parses TOML text (`origin` names it in errors) and applies `overrides`.
    pub fn from_toml_str(text: &str, origin: &str, overrides: &[String]) -> Result<Self> {
        let mut table: toml::Table = text.parse().map_err(|e| parse_err(origin, e))?;
        for o in overrides {
            apply_override(&mut table, o)?;
        }
        let cfg: TrainConfig = toml::Value::Table(table)
            .try_into()
            .map_err(|e| parse_err(origin, e))?;
        let mut c = crate::ranges::Checker::new();
        crate::ranges::check_train_config(&cfg, &mut c);
        c.finish(&format!("config {origin}"))?;
        Ok(cfg)
    }

    /// Checks every numeric field against its range and the conditions between fields
    /// ([`crate::ranges::check_train_config`]); the error lists each bad field with its value
    /// and range. [`TrainConfig::from_toml_str`] and [`TrainConfig::load`] call it.
    pub fn validate(&self) -> Result<()> {
        let mut c = crate::ranges::Checker::new();
        crate::ranges::check_train_config(self, &mut c);
        c.finish("config")
    }

    /// Every field that is not a section, by dotted path (`ppo.learning_rate`), as serialised
    /// (a list is one leaf; optional sections that are off are absent).
    pub fn leaves(&self) -> Result<std::collections::BTreeMap<String, toml::Value>> {
        fn walk(
            prefix: &str,
            v: toml::Value,
            out: &mut std::collections::BTreeMap<String, toml::Value>,
        ) {
            match v {
                toml::Value::Table(t) => {
                    for (k, x) in t {
                        let p = if prefix.is_empty() {
                            k
                        } else {
                            format!("{prefix}.{k}")
                        };
                        walk(&p, x, out);
                    }
                }
                leaf => {
                    out.insert(prefix.into(), leaf);
                }
            }
        }
        let v: toml::Value =
            toml::from_str(&self.to_toml()?).map_err(|e| parse_err("serialisation", e))?;
        let mut out = std::collections::BTreeMap::new();
        walk("", v, &mut out);
        Ok(out)
    }

    /// The fields where `other` differs from `self`, as `(dotted path, self's value, other's
    /// value)` in TOML notation (a field only one side has shows `-` on the other).
    pub fn differences(&self, other: &TrainConfig) -> Result<Vec<FieldDifference>> {
        let tree = |c: &TrainConfig| -> Result<std::collections::BTreeMap<String, String>> {
            Ok(c.leaves()?
                .into_iter()
                .map(|(k, v)| (k, v.to_string()))
                .collect())
        };
        let (a, b) = (tree(self)?, tree(other)?);
        let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
        keys.sort();
        keys.dedup();
        let dash = || "-".to_string();
        Ok(keys
            .into_iter()
            .filter(|k| a.get(*k) != b.get(*k))
            .map(|k| FieldDifference {
                path: k.clone(),
                ours: a.get(k).cloned().unwrap_or_else(dash),
                theirs: b.get(k).cloned().unwrap_or_else(dash),
            })
            .collect())
    }

    /// The configuration a resumed run continues with: `saved` (the run's `config.toml`) with
    /// the fields a resume may change taken from `requested` ([`RESUMABLE_FIELDS`]: how many
    /// more iterations, the checkpoint interval, the progress bar). Any other difference would
    /// change the trained networks, the learner or the environment, and is an error naming
    /// each field with both values.
    pub fn for_resume(saved: &TrainConfig, requested: &TrainConfig) -> Result<TrainConfig> {
        let mut cfg = saved.clone();
        cfg.task.iterations = requested.task.iterations;
        cfg.runner.checkpoint_every = requested.runner.checkpoint_every;
        cfg.runner.progress = requested.runner.progress;
        let diff = cfg.differences(requested)?;
        if diff.is_empty() {
            return Ok(cfg);
        }
        let list: Vec<String> = diff
            .iter()
            .map(|d| format!("{} = {} in the run, {} requested", d.path, d.ours, d.theirs))
            .collect();
        Err(Error::InvalidArgument {
            what: "--resume".into(),
            message: format!(
                "the run continues with the configuration it was trained with; these fields \
                 differ: {}. Only {} may change on resume",
                list.join("; "),
                RESUMABLE_FIELDS.join(", ")
            ),
        })
    }

    /// Reads a TOML file and applies `overrides`.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?;
        TrainConfig::from_toml_str(&text, &path.display().to_string(), overrides)
    }

    /// The configuration as TOML (what a run saves beside its log).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| parse_err("serialisation", e))
    }
}
