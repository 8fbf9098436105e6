//! Branching a run: a new run folder that starts from another run's checkpoint and trains on
//! under a changed environment configuration (`pfg train --config NEW --branch-from RUN`).
//!
//! A staged schedule (the walk-and-reach issue's stage 1, the legs, then stage 2, the reach)
//! makes most experiments a question about stage 2 only. Trained from scratch, every variant
//! pays for stage 1 again (2000 of 3400 iterations in `configs/unified_symmetric_early.toml`);
//! branched, the variants share one stage 1 and each pays for its own iterations. The checkpoint
//! carries the learner (weights, Adam moments, learning rate, normalisers, sampling RNG) and
//! every env's state (simulation, commands, RNG streams), so the branch continues from the
//! source's state under the new configuration. Where the env's saved state is its whole state
//! (the pendulum) a branch with an unchanged configuration is the uninterrupted run row for row
//! and tensor for tensor; the loco-manipulation simulator restores its worlds without rapier's
//! contact caches ([`crate::sim::BatchSim::snapshot`]), so there a branch starts from the same
//! state and learner without retracing the uninterrupted run, and two branches of one source and
//! configuration are one run (`tests/branch.rs`).
//!
//! What may differ from the source run: anything under `[env]` that keeps the observation and
//! action layouts and the reward terms and streams (reward weights and blends, curricula,
//! command ranges, randomisation, the planner; checked by loading the checkpoint into the new
//! env before anything is written), `task.iterations` (the branch ends at that many iterations *in total*, as the
//! configuration trained from scratch would) and the runner's folder, checkpoint interval
//! and progress bar, and the learner's schedules: the exploration-noise ceiling
//! `[policy.std_ceiling]` and the learning-rate rule `[ppo.schedule]` (written into the branch's
//! checkpoint). The rest of the learner (`[ppo]`), the networks (`[policy]`), the task, its env
//! count, the robot and the seed are the checkpoint's, and a difference there is an error naming
//! each field with both values.
//!
//! The branch folder gets the source's checkpoint, its `log.csv` and `terms.csv` rows up to the
//! branch point (so the curves are the whole run's), the new `config.toml` and `branch.json`
//! (the source folder, the iteration and the configuration differences).

use super::run_dir::{io, save_config, train_task_on};
use crate::config::{FieldDifference, TaskName, TrainConfig};
use crate::error::{Error, Result};
use crate::rl::envs::Pendulum;
use crate::rl::{Runner, VecEnv, checkpoint_summary};
use crate::task::LocoManip;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Fields outside `[env]` a branch may change.
pub const BRANCHABLE_FIELDS: [&str; 4] = [
    "task.iterations",
    "runner.dir",
    "runner.checkpoint_every",
    "runner.progress",
];

/// A branch's provenance, kept in the branch folder as `branch.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BranchRecord {
    /// The run folder branched from, as given.
    pub from: PathBuf,
    /// Iterations the source had trained (the branch point).
    pub iteration: usize,
    /// Environment steps at the branch point.
    pub env_steps: usize,
    /// The configuration fields that differ from the source's, as `path: source → branch`.
    pub differences: Vec<String>,
}

/// The learner settings a branch may change besides `[env]`: schedules over the training (the
/// std ceiling, the learning-rate rule), not the networks or the optimiser's state (the
/// branch's value replaces the checkpoint's, and a resume of the branch keeps it; the learning
/// rate itself continues from the checkpoint's).
pub const BRANCHABLE_PREFIXES: [&str; 2] = ["policy.std_ceiling.", "ppo.schedule."];

/// Whether a branch may change `path`.
fn branchable(path: &str) -> bool {
    path.starts_with("env.")
        || BRANCHABLE_PREFIXES.iter().any(|p| path.starts_with(p))
        || BRANCHABLE_FIELDS.contains(&path)
}

fn refuse(what: impl Into<String>, message: impl Into<String>) -> Error {
    Error::InvalidArgument {
        what: what.into(),
        message: message.into(),
    }
}

/// Checks that `cfg` can branch from the run in `from` and fills `cfg.runner.dir` with the
/// source's checkpoint and its logs up to the branch point, the new `config.toml` and
/// `branch.json`. Refused, before anything is written: a `from` without a checkpoint or
/// `config.toml`, a source of several ranks, a branch folder that is the source or already
/// holds a checkpoint, `task.iterations` not beyond the branch point, any difference outside
/// `[env]` and [`BRANCHABLE_FIELDS`] (the learner and network fields compared against what the
/// checkpoint trained), and an `[env]` the checkpoint does not load into (other observation or
/// action layouts, reward terms or streams: the checkpoint is loaded into the new env first).
pub fn prepare_branch(from: &Path, cfg: &TrainConfig) -> Result<BranchRecord> {
    let dest = &cfg.runner.dir;
    let summary = checkpoint_summary(from)?;
    let mut source = TrainConfig::load(&from.join("config.toml"), &[])?;
    // What the checkpoint trained is what continues, whatever the file says now.
    source.ppo = summary.ppo.clone();
    source.policy = summary.policy.clone();
    if summary.ranks != 1 {
        return Err(refuse(
            "--branch-from",
            format!(
                "{} was trained on {} ranks; a branch starts from a one-process run",
                from.display(),
                summary.ranks
            ),
        ));
    }
    let same_folder = match (std::fs::canonicalize(from), std::fs::canonicalize(dest)) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same_folder {
        return Err(refuse(
            "runner.dir",
            format!(
                "{} is the run branched from; give the branch its own folder \
                 (`--set runner.dir=…`), or continue the run itself with --resume",
                dest.display()
            ),
        ));
    }
    if dest.join("checkpoint.json").exists() {
        return Err(Error::WouldOverwrite {
            path: dest.join("checkpoint.json"),
            message: "the branch folder already holds a run; continue it with --resume or \
                      branch into another runner.dir"
                .into(),
        });
    }
    if cfg.task.iterations <= summary.iteration {
        return Err(refuse(
            "task.iterations",
            format!(
                "{} is not beyond the branch point: {} has trained {} iterations, and a branch \
                 trains to task.iterations in total",
                cfg.task.iterations,
                from.display(),
                summary.iteration
            ),
        ));
    }
    let differences = source.differences(cfg)?;
    let fixed: Vec<&FieldDifference> = differences
        .iter()
        .filter(|d| !branchable(&d.path))
        .collect();
    if !fixed.is_empty() {
        let list: Vec<String> = fixed
            .iter()
            .map(|d| {
                format!(
                    "{} = {} in the source, {} requested",
                    d.path, d.ours, d.theirs
                )
            })
            .collect();
        return Err(refuse(
            "--branch-from",
            format!(
                "a branch continues the source's learner, networks, task and seed; these fields \
                 differ: {}. A branch may change [env], [policy.std_ceiling], [ppo.schedule] and {}",
                list.join("; "),
                BRANCHABLE_FIELDS.join(", ")
            ),
        ));
    }
    // The checkpoint must load into the branch's env (observation and action layouts, reward
    // terms and streams): tried on the source folder, which loading does not write to.
    check_loads(from, cfg).map_err(|e| {
        refuse(
            "--branch-from",
            format!(
                "{}'s checkpoint does not load into the branch's env ({e}); a branch may change \
                 [env] only where the observations, actions and reward terms stay the same",
                from.display()
            ),
        )
    })?;
    io(dest, std::fs::create_dir_all(dest))?;
    copy_atomically(&from.join(&summary.tensors), &dest.join(&summary.tensors))?;
    for log in ["log.csv", "terms.csv"] {
        let path = from.join(log);
        if path.exists() {
            let text = io(&path, std::fs::read_to_string(&path))?;
            let kept = rows_before(&text, summary.iteration, &path)?;
            super::report::write_atomically(&dest.join(log), kept.as_bytes())?;
        } else if dest.join(log).exists() {
            io(&dest.join(log), std::fs::remove_file(dest.join(log)))?;
        }
    }
    save_config(cfg)?;
    let record = BranchRecord {
        from: from.to_path_buf(),
        iteration: summary.iteration,
        env_steps: summary.env_steps,
        differences: differences
            .iter()
            .filter(|d| d.path != "runner.dir")
            .map(|d| format!("{}: {} → {}", d.path, d.ours, d.theirs))
            .collect(),
    };
    let text =
        serde_json::to_string_pretty(&record).map_err(|e| refuse("branch.json", e.to_string()))?;
    super::report::write_atomically(&dest.join("branch.json"), text.as_bytes())?;
    // The checkpoint JSON last: its presence makes the folder a run. A changed learner schedule
    // is written into it, so the branch (and any resume of it) learns under the new one.
    let changed = changed_schedules(cfg, &summary)?;
    if changed.is_empty() {
        copy_atomically(&from.join("checkpoint.json"), &dest.join("checkpoint.json"))?;
    } else {
        let path = from.join("checkpoint.json");
        let text = io(&path, std::fs::read_to_string(&path))?;
        let mut meta: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| refuse(path.display().to_string(), e.to_string()))?;
        for (section, field, value) in changed {
            match meta.get_mut(section).and_then(|p| p.as_object_mut()) {
                Some(s) => {
                    s.insert(field.into(), value);
                }
                None => {
                    return Err(refuse(
                        path.display().to_string(),
                        format!(
                            "no {section} section to write the branch's {section}.{field} into"
                        ),
                    ));
                }
            }
        }
        let text =
            serde_json::to_string(&meta).map_err(|e| refuse("checkpoint.json", e.to_string()))?;
        super::report::write_atomically(&dest.join("checkpoint.json"), text.as_bytes())?;
    }
    Ok(record)
}

/// The learner schedules (`BRANCHABLE_PREFIXES`) `cfg` sets otherwise than the checkpoint
/// `summary` of: `(checkpoint section, field, the branch's value)`.
fn changed_schedules(
    cfg: &TrainConfig,
    summary: &crate::rl::CheckpointSummary,
) -> Result<Vec<(&'static str, &'static str, serde_json::Value)>> {
    let json = |what: &str, v: std::result::Result<serde_json::Value, serde_json::Error>| {
        v.map_err(|e| refuse(what, e.to_string()))
    };
    let mut changed = Vec::new();
    if cfg.policy.std_ceiling != summary.policy.std_ceiling {
        let v = json(
            "policy.std_ceiling",
            serde_json::to_value(&cfg.policy.std_ceiling),
        )?;
        changed.push(("policy", "std_ceiling", v));
    }
    if cfg.ppo.schedule != summary.ppo.schedule {
        let v = json("ppo.schedule", serde_json::to_value(&cfg.ppo.schedule))?;
        changed.push(("ppo", "schedule", v));
    }
    Ok(changed)
}

/// `pfg train --branch-from FROM`: [`prepare_branch`], then trains the branch to
/// `cfg.task.iterations` iterations in total. Returns each reward stream's last logged mean
/// episode return.
pub fn train_branched(from: &Path, cfg: &TrainConfig) -> Result<Vec<super::FinalReturn>> {
    let record = prepare_branch(from, cfg)?;
    let mut leg = cfg.clone();
    leg.task.iterations = cfg.task.iterations - record.iteration;
    train_task_on(&leg, true, None)
}

/// Loads the checkpoint in `from` into the env `cfg` builds, writing nothing; checks the
/// branch's policy settings (its std ceiling against the env's actions).
fn check_loads(from: &Path, cfg: &TrainConfig) -> Result<()> {
    let actions = match cfg.task.name {
        TaskName::Pendulum => resumed_actions(from, Pendulum::new(cfg.task.num_envs))?,
        TaskName::LocoManip => resumed_actions(
            from,
            LocoManip::for_robot(cfg.env.clone(), cfg.task.num_envs, &cfg.robot)?,
        )?,
    };
    cfg.policy.validate()?;
    cfg.policy.std_ceiling.check_actions(actions)
}

/// Resumes the checkpoint in `from` into `env`; returns the env's action count.
fn resumed_actions<E: VecEnv>(from: &Path, env: E) -> Result<usize> {
    let actions = env.spec().actions;
    Runner::resume(from, env)?;
    Ok(actions)
}

/// Copies `from` to `to` through `<to>.tmp` and a rename.
fn copy_atomically(from: &Path, to: &Path) -> Result<()> {
    let mut tmp = to.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    io(from, std::fs::copy(from, &tmp))?;
    io(to, std::fs::rename(&tmp, to))
}

/// The header and the rows of a run log (`log.csv`, `terms.csv`: the iteration first) whose
/// iteration is below `iteration`.
fn rows_before(text: &str, iteration: usize, path: &Path) -> Result<String> {
    let mut out = String::new();
    for (n, line) in text.lines().enumerate() {
        if n > 0 {
            let first = line.split(',').next().unwrap_or("");
            let it: usize = first.parse().map_err(|_| {
                refuse(
                    path.display().to_string(),
                    format!("line {}: '{first}' is not an iteration", n + 1),
                )
            })?;
            if it >= iteration {
                continue;
            }
        }
        out.push_str(line);
        out.push('\n');
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_logs_keep_the_header_and_the_rows_before_the_branch_point() {
        let text = "iteration,a\n0,1\n1,2\n3,4\n5,6\n";
        let kept = rows_before(text, 4, Path::new("log.csv")).unwrap();
        assert_eq!(kept, "iteration,a\n0,1\n1,2\n3,4\n");
        assert!(rows_before("iteration,a\nx,1\n", 4, Path::new("log.csv")).is_err());
    }

    #[test]
    fn only_env_and_the_runner_s_reporting_may_differ() {
        assert!(branchable("env.rewards.weights.angular_velocity"));
        assert!(branchable("task.iterations"));
        assert!(branchable("policy.std_ceiling.to_per_action"));
        assert!(branchable("ppo.schedule.kl_target"));
        for fixed in [
            "ppo.learning_rate",
            "policy.actor_hidden",
            "runner.seed",
            "task.num_envs",
        ] {
            assert!(!branchable(fixed), "{fixed}");
        }
    }
}
