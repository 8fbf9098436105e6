//! The on-policy training loop: rollout, update, log, checkpoint — and resume.
//!
//! The rollout loop is [`collect_rollout`] (as in rsl_rl, the runner owns it): the learner
//! acts ([`Ppo::act`]), the env steps, the learner stores the step ([`Ppo::process_step`]), and
//! at the end it computes the returns ([`Ppo::finish_rollout`]).
//!
//! Per iteration the runner appends a row to `<dir>/log.csv` (returns per stream, losses, KL,
//! learning rate, std, episodes, time split between simulation and update), shows a progress bar,
//! and every `checkpoint_every` iterations (and at the end) writes a checkpoint, and TensorBoard
//! scalars go to `<dir>/events.out.tfevents.*`. [`Runner::resume`] continues from the checkpoint:
//! bit for bit for an env whose [`VecEnv::save_state`] holds its whole state (the pendulum);
//! the loco-manipulation task restores every world's state but not rapier's contact caches
//! ([`crate::sim::BatchSim::snapshot`]), so its continuation starts from the same state and
//! learner and then leaves the uninterrupted run's trajectory (the learner's part is exact). At the
//! end of [`Runner::train`] the return curves are drawn to `<dir>/learning_curve.png`.
//!
//! **A checkpoint is one unit**: `<dir>/checkpoint.json` (configs, iteration, learner and
//! environment state, log) names its tensors file `<dir>/checkpoint-<generation>.safetensors`
//! (parameters and Adam moments), a new name at every save. The tensors are written first (to a
//! temporary name, synced, renamed), then the JSON the same way; the JSON's rename is the commit
//! point, and only after it are the previous tensors deleted. A crash at any moment leaves the
//! JSON naming a complete tensors file: the newest complete checkpoint. (Runs written before
//! this layout have `checkpoint.safetensors` and a JSON without the name; they load as before.)

use crate::error::{Error, Result};
use crate::rl::distributed::{Collective, check_agreement, rank_seed};
use crate::rl::env::{Observations, VecEnv};
use crate::rl::policy::PolicyConfig;
use crate::rl::ppo::{Ppo, UpdateStats};
use crate::rl::ppo_config::PpoConfig;
use crate::rl::storage::Rollout;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Runner settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunnerConfig {
    /// Output folder for the log, checkpoints and figures. Default `runs/default`.
    pub dir: PathBuf,
    /// Iterations between checkpoints (0: only at the end). Default 50.
    pub checkpoint_every: usize,
    /// Seed for the weights, the action noise and the environment resets. Default 1.
    pub seed: u64,
    /// Show a progress bar. Default true.
    pub progress: bool,
}

impl Default for RunnerConfig {
    fn default() -> Self {
        RunnerConfig {
            dir: PathBuf::from("runs/default"),
            checkpoint_every: 50,
            seed: 1,
            progress: true,
        }
    }
}

/// One logged iteration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    /// Iteration index (0-based).
    pub iteration: usize,
    /// Environment steps so far.
    pub env_steps: usize,
    /// Mean return per reward stream of the episodes finished in this rollout (`None` if none).
    pub mean_return: Vec<Option<f64>>,
    /// Episodes finished in this rollout.
    pub episodes: usize,
    /// The update's statistics.
    pub surrogate: f64,
    /// Value loss.
    pub value_loss: f64,
    /// Entropy.
    pub entropy: f64,
    /// KL(old ‖ new).
    pub kl: f64,
    /// Learning rate after the update.
    pub learning_rate: f64,
    /// Mean action std.
    pub std: f64,
    /// Minibatch steps skipped for non-finite losses or gradients.
    pub skipped_non_finite: usize,
    /// Env steps of the rollout whose simulation diverged and were reset (0 in logs written
    /// before the field existed).
    #[serde(default)]
    pub diverged: usize,
    /// Env steps whose action row was rejected as non-finite (0 in older logs).
    #[serde(default)]
    pub invalid_actions: usize,
    /// Observation rows replaced for a non-finite or out-of-limit entry (0 in older logs).
    #[serde(default)]
    pub bad_observations: usize,
    /// ROA regularisation term (0 without ROA).
    pub roa_regularization: f64,
    /// ROA history-encoder loss of the adaptation pass (0 when none ran).
    pub adaptation_loss: f64,
    /// Mean mirror loss of the update (0 without `ppo.symmetry` and in older logs).
    #[serde(default)]
    pub mirror_loss: f64,
    /// Mean per-term reward sums of the episodes that finished (`reward_terms/<name>` in
    /// TensorBoard).
    pub episode_terms: Vec<(String, f64)>,
}

#[derive(Serialize, Deserialize)]
struct CheckpointMeta {
    ppo: PpoConfig,
    policy: PolicyConfig,
    runner: RunnerConfig,
    iteration: usize,
    env_steps: usize,
    obs_actor: Vec<f32>,
    obs_critic: Vec<f32>,
    learner: serde_json::Value,
    env: serde_json::Value,
    history: Vec<IterationRecord>,
    /// The tensors file of this checkpoint, in the run folder.
    #[serde(default = "legacy_tensors")]
    tensors: String,
    /// Saves so far (names the tensors file; carried across resumes).
    #[serde(default)]
    generation: u64,
    /// Data-parallel runs: the own state of ranks 1, 2, … (rank 0's is the fields above); the
    /// run has `1 + ranks.len()` ranks. Absent for one process.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    ranks: Vec<RankCheckpoint>,
}

/// What a rank other than 0 keeps of its own in a data-parallel checkpoint: its learner state
/// (sampling RNG, per-env returns; the tensors are rank 0's, which every rank shares), its
/// env's state and its last observations.
#[derive(Serialize, Deserialize)]
struct RankCheckpoint {
    learner: serde_json::Value,
    env: serde_json::Value,
    obs_actor: Vec<f32>,
    obs_critic: Vec<f32>,
}

/// What a rank's rollout adds to the logged record of an iteration, pooled on rank 0.
#[derive(Serialize, Deserialize)]
struct RankTally {
    episodes: usize,
    /// Mean return per stream of the episodes that ended (`None`: none ended).
    returns: Vec<Option<f64>>,
    /// `(name, mean, episodes)` per reward term.
    terms: Vec<(String, f64, usize)>,
    diverged: usize,
    invalid_actions: usize,
    bad_observations: usize,
}

impl RankTally {
    fn of(r: &Rollout) -> Self {
        RankTally {
            episodes: r.episodes,
            returns: r
                .episode_returns
                .iter()
                .map(|v| v.is_finite().then_some(*v as f64))
                .collect(),
            terms: r
                .episode_terms
                .iter()
                .zip(
                    r.episode_term_counts
                        .iter()
                        .chain(std::iter::repeat(&r.episodes)),
                )
                .map(|((n, v), c)| (n.clone(), *v, *c))
                .collect(),
            diverged: r.diverged,
            invalid_actions: r.invalid_actions,
            bad_observations: r.bad_observations,
        }
    }

    /// The ranks' tallies as one: counts summed, means weighted by their episodes; the terms in
    /// the order they first appear.
    fn pooled(all: &[RankTally]) -> RankTally {
        let streams = all.iter().map(|t| t.returns.len()).max().unwrap_or(0);
        let returns = (0..streams)
            .map(|s| {
                let (mut sum, mut n) = (0.0, 0usize);
                for t in all {
                    if let Some(Some(v)) = t.returns.get(s) {
                        sum += v * t.episodes as f64;
                        n += t.episodes;
                    }
                }
                (n > 0).then(|| sum / n as f64)
            })
            .collect();
        let mut terms: Vec<(String, f64, usize)> = Vec::new();
        for t in all {
            for (name, mean, c) in &t.terms {
                match terms.iter_mut().find(|(m, _, _)| m == name) {
                    Some(e) => {
                        e.1 += mean * *c as f64;
                        e.2 += c;
                    }
                    None => terms.push((name.clone(), mean * *c as f64, *c)),
                }
            }
        }
        for e in &mut terms {
            e.1 /= e.2.max(1) as f64;
        }
        RankTally {
            episodes: all.iter().map(|t| t.episodes).sum(),
            returns,
            terms,
            diverged: all.iter().map(|t| t.diverged).sum(),
            invalid_actions: all.iter().map(|t| t.invalid_actions).sum(),
            bad_observations: all.iter().map(|t| t.bad_observations).sum(),
        }
    }
}

fn json_err(what: &str) -> impl FnOnce(serde_json::Error) -> Error + '_ {
    move |e| Error::InvalidArgument {
        what: what.into(),
        message: e.to_string(),
    }
}

fn legacy_tensors() -> String {
    "checkpoint.safetensors".into()
}

/// Reads `<dir>/checkpoint.json`, with errors naming the file.
fn read_meta(dir: &Path) -> Result<CheckpointMeta> {
    let meta_path = dir.join("checkpoint.json");
    let text = std::fs::read_to_string(&meta_path).map_err(io_err(&meta_path))?;
    serde_json::from_str(&text).map_err(|e| Error::InvalidArgument {
        what: meta_path.display().to_string(),
        message: e.to_string(),
    })
}

/// Writes `bytes` to the JSON file `path` through a synced `<path>.tmp` and a rename.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("json.tmp");
    let mut f = std::fs::File::create(&tmp).map_err(io_err(&tmp))?;
    f.write_all(bytes).map_err(io_err(&tmp))?;
    f.sync_all().map_err(io_err(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io_err(path))
}

/// What a run folder's checkpoint says of itself, without loading its tensors: how far it
/// trained, with which learner and networks, on how many ranks (what branching a run from it,
/// `workflow::branch`, checks first).
#[derive(Clone, Debug, PartialEq)]
pub struct CheckpointSummary {
    /// Iterations trained.
    pub iteration: usize,
    /// Environment steps trained.
    pub env_steps: usize,
    /// The learner's configuration it trained with.
    pub ppo: PpoConfig,
    /// The networks it trained.
    pub policy: PolicyConfig,
    /// Its runner settings (its seed, and the folder it was written in).
    pub runner: RunnerConfig,
    /// The tensors file it names, in its folder.
    pub tensors: String,
    /// Ranks of data-parallel training it was saved from (1: one process).
    pub ranks: usize,
}

/// Reads `<dir>/checkpoint.json` into a [`CheckpointSummary`]; a missing or malformed file is
/// an error naming it.
pub fn checkpoint_summary(dir: &Path) -> Result<CheckpointSummary> {
    let meta = read_meta(dir)?;
    Ok(CheckpointSummary {
        iteration: meta.iteration,
        env_steps: meta.env_steps,
        ppo: meta.ppo,
        policy: meta.policy,
        runner: meta.runner,
        tensors: meta.tensors,
        ranks: 1 + meta.ranks.len(),
    })
}

/// A trained learner read back from a run folder (for evaluation and deployment).
pub struct SavedRun {
    /// The learner (policy, normalisers, ROA encoders) as checkpointed.
    pub ppo: Ppo,
    /// Iterations trained.
    pub iteration: usize,
    /// Environment steps trained.
    pub env_steps: usize,
    /// The logged iterations.
    pub history: Vec<IterationRecord>,
    /// The network configuration the checkpoint was trained with (what was loaded, whatever a
    /// run folder's `config.toml` says now).
    pub policy: PolicyConfig,
}

/// Loads the learner checkpointed in `dir` (`checkpoint.json` + `checkpoint.safetensors`) for
/// an environment of `spec`'s sizes (the number of envs may differ from training). A missing or
/// mismatched checkpoint is an error naming the file.
pub fn load_run(dir: &Path, spec: &crate::rl::EnvSpec) -> Result<SavedRun> {
    let meta = read_meta(dir)?;
    let mut ppo = Ppo::new(meta.ppo.clone(), &meta.policy, spec, meta.runner.seed)?;
    ppo.load_learner(&dir.join(&meta.tensors), &meta.learner)?;
    Ok(SavedRun {
        ppo,
        iteration: meta.iteration,
        env_steps: meta.env_steps,
        history: meta.history,
        policy: meta.policy,
    })
}

/// One `log.csv` row: the iteration's record and its two timings.
struct LogRow<'a> {
    rec: &'a IterationRecord,
    sim_seconds: f64,
    update_seconds: f64,
}

/// A `log.csv` cell of a row.
type LogCell = fn(&LogRow<'_>) -> String;

/// The `log.csv` columns after `iteration,env_steps,return_<stream>…`, each with its cell's
/// formatting: the header and every row come from this one list, so they cannot drift apart.
const LOG_COLUMNS: &[(&str, LogCell)] = &[
    ("episodes", |r| r.rec.episodes.to_string()),
    ("surrogate", |r| r.rec.surrogate.to_string()),
    ("value_loss", |r| r.rec.value_loss.to_string()),
    ("entropy", |r| r.rec.entropy.to_string()),
    ("kl", |r| r.rec.kl.to_string()),
    ("learning_rate", |r| r.rec.learning_rate.to_string()),
    ("std", |r| r.rec.std.to_string()),
    ("skipped_non_finite", |r| {
        r.rec.skipped_non_finite.to_string()
    }),
    ("roa_regularization", |r| {
        r.rec.roa_regularization.to_string()
    }),
    ("adaptation_loss", |r| r.rec.adaptation_loss.to_string()),
    ("sim_seconds", |r| format!("{:.4}", r.sim_seconds)),
    ("update_seconds", |r| format!("{:.4}", r.update_seconds)),
    ("diverged", |r| r.rec.diverged.to_string()),
    ("invalid_actions", |r| r.rec.invalid_actions.to_string()),
    ("bad_observations", |r| r.rec.bad_observations.to_string()),
    ("mirror_loss", |r| r.rec.mirror_loss.to_string()),
];

/// The timings and gradient norm of an iteration, logged beside its record.
struct LogTiming {
    sim_seconds: f64,
    update_seconds: f64,
    grad_norm: f64,
}

/// The files a run appends to every iteration: `log.csv`, `terms.csv` (per-term episode sums;
/// the names are known only once episodes end, and a resumed run keeps the header it started
/// with) and the TensorBoard events.
struct RunLogs {
    csv: std::fs::File,
    csv_path: PathBuf,
    columns: Vec<&'static (&'static str, LogCell)>,
    terms_path: PathBuf,
    term_names: Option<Vec<String>>,
    events: crate::rl::tensorboard::EventWriter,
}

impl RunLogs {
    /// Opens the logs of the run in `dir` at iteration `iteration` (0: fresh files).
    fn open(dir: &Path, iteration: usize, spec: &crate::rl::EnvSpec) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let csv_path = dir.join("log.csv");
        let fresh = !csv_path.exists() || iteration == 0;
        // A resumed run keeps the columns its log started with (a log written before a column
        // was added goes on without it).
        let columns: Vec<&(&str, LogCell)> = if fresh {
            LOG_COLUMNS.iter().collect()
        } else {
            let text = std::fs::read_to_string(&csv_path).map_err(io_err(&csv_path))?;
            let header: Vec<&str> = text.lines().next().unwrap_or("").split(',').collect();
            LOG_COLUMNS
                .iter()
                .filter(|(name, _)| header.contains(name))
                .collect()
        };
        let mut csv = std::fs::OpenOptions::new()
            .create(true)
            .append(!fresh)
            .write(true)
            .truncate(fresh)
            .open(&csv_path)
            .map_err(io_err(&csv_path))?;
        if fresh {
            let streams = spec
                .reward_streams
                .iter()
                .map(|s| format!("return_{s}"))
                .collect::<Vec<_>>()
                .join(",");
            let names: Vec<&str> = LOG_COLUMNS.iter().map(|(name, _)| *name).collect();
            writeln!(csv, "iteration,env_steps,{streams},{}", names.join(","))
                .map_err(io_err(&csv_path))?;
        }
        let terms_path = dir.join("terms.csv");
        let term_names: Option<Vec<String>> = if fresh {
            None
        } else {
            std::fs::read_to_string(&terms_path).ok().and_then(|t| {
                t.lines()
                    .next()
                    .map(|h| h.split(',').skip(1).map(String::from).collect())
            })
        };
        if fresh {
            let _ = std::fs::remove_file(&terms_path);
        }
        Ok(RunLogs {
            csv,
            csv_path,
            columns,
            terms_path,
            term_names,
            events: crate::rl::tensorboard::EventWriter::create(dir)?,
        })
    }

    /// Appends the iteration to every log; returns the formatted returns (for the progress bar).
    fn write(
        &mut self,
        rec: &IterationRecord,
        timing: &LogTiming,
        spec: &crate::rl::EnvSpec,
    ) -> Result<String> {
        let rets = rec
            .mean_return
            .iter()
            .map(|r| r.map(|v| format!("{v:.3}")).unwrap_or_default())
            .collect::<Vec<_>>()
            .join(",");
        let row = LogRow {
            rec,
            sim_seconds: timing.sim_seconds,
            update_seconds: timing.update_seconds,
        };
        let cells: Vec<String> = self.columns.iter().map(|(_, cell)| cell(&row)).collect();
        writeln!(
            self.csv,
            "{},{},{rets},{}",
            rec.iteration,
            rec.env_steps,
            cells.join(",")
        )
        .map_err(io_err(&self.csv_path))?;
        if !rec.episode_terms.is_empty() {
            let path = &self.terms_path;
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .map_err(io_err(path))?;
            let names = self
                .term_names
                .get_or_insert_with(|| rec.episode_terms.iter().map(|(n, _)| n.clone()).collect());
            if f.metadata().map(|m| m.len() == 0).unwrap_or(true) {
                writeln!(f, "iteration,{}", names.join(",")).map_err(io_err(path))?;
            }
            let row: Vec<String> = names
                .iter()
                .map(|n| {
                    rec.episode_terms
                        .iter()
                        .find(|(m, _)| m == n)
                        .map(|(_, v)| format!("{v:.5}"))
                        .unwrap_or_default()
                })
                .collect();
            writeln!(f, "{},{}", rec.iteration, row.join(",")).map_err(io_err(path))?;
        }
        let mut scalars: Vec<(String, f64)> = spec
            .reward_streams
            .iter()
            .zip(&rec.mean_return)
            .filter_map(|(n, r)| r.map(|v| (format!("return/{n}"), v)))
            .collect();
        scalars.extend([
            ("loss/surrogate".to_string(), rec.surrogate),
            ("loss/value".to_string(), rec.value_loss),
            ("policy/entropy".to_string(), rec.entropy),
            ("policy/kl".to_string(), rec.kl),
            ("policy/learning_rate".to_string(), rec.learning_rate),
            ("policy/std".to_string(), rec.std),
            ("time/sim_seconds".to_string(), timing.sim_seconds),
            ("time/update_seconds".to_string(), timing.update_seconds),
            ("policy/grad_norm".to_string(), timing.grad_norm),
            ("faults/diverged".to_string(), rec.diverged as f64),
            (
                "faults/invalid_actions".to_string(),
                rec.invalid_actions as f64,
            ),
            (
                "faults/bad_observations".to_string(),
                rec.bad_observations as f64,
            ),
        ]);
        scalars.extend(
            rec.episode_terms
                .iter()
                .map(|(n, v)| (format!("reward_terms/{n}"), *v)),
        );
        let refs: Vec<(&str, f64)> = scalars.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        self.events.scalars(rec.iteration as i64, &refs)?;
        Ok(rets)
    }
}

/// PPO on one environment.
pub struct Runner<E: VecEnv> {
    env: E,
    ppo: Ppo,
    obs: Observations,
    ppo_cfg: PpoConfig,
    policy_cfg: PolicyConfig,
    cfg: RunnerConfig,
    iteration: usize,
    env_steps: usize,
    history: Vec<IterationRecord>,
    /// Checkpoints written so far, this run and the runs it resumed.
    generation: u64,
    /// The ranks of data-parallel training (`None`: one process).
    comm: Option<Arc<dyn Collective>>,
}

/// One rollout of `ppo`'s `steps_per_env` steps on `env` from `obs` (updated in place): the
/// loop rsl_rl's runner owns — act, step the env, process the step — then the returns.
pub fn collect_rollout<E: VecEnv>(
    ppo: &mut Ppo,
    env: &mut E,
    obs: &mut Observations,
) -> Result<Rollout> {
    let mut buf = ppo.begin_rollout(env.spec(), obs);
    for _ in 0..ppo.config().steps_per_env {
        let actions = ppo.act(obs, &mut buf)?;
        let step = env.step(&actions)?;
        buf.lap(|t| &mut t.env);
        *obs = ppo.process_step(step, &mut buf)?;
    }
    ppo.finish_rollout(buf, obs)
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.into(),
        source,
    }
}

impl<E: VecEnv> Runner<E> {
    /// A fresh run: builds the learner and resets the environment from `cfg.seed`.
    pub fn new(
        env: E,
        ppo_cfg: PpoConfig,
        policy_cfg: PolicyConfig,
        cfg: RunnerConfig,
    ) -> Result<Self> {
        Self::new_on(env, ppo_cfg, policy_cfg, cfg, None)
    }

    /// A fresh run on one rank of data-parallel training over `comm`
    /// ([`crate::rl::distributed`]; `None`: one process, as [`Runner::new`]). Every rank
    /// draws the weights from `cfg.seed`; rank `r` resets its envs and samples its actions
    /// from [`rank_seed`]`(cfg.seed, r)`. Only rank 0 writes files and shows progress.
    pub fn new_on(
        mut env: E,
        ppo_cfg: PpoConfig,
        policy_cfg: PolicyConfig,
        cfg: RunnerConfig,
        comm: Option<Arc<dyn Collective>>,
    ) -> Result<Self> {
        let rank = comm.as_ref().map_or(0, |c| c.rank());
        let seed = rank_seed(cfg.seed, rank);
        let mut ppo = Ppo::new(ppo_cfg.clone(), &policy_cfg, env.spec(), cfg.seed)?;
        if rank > 0 {
            ppo.reseed_sampling(seed);
        }
        if let Some(c) = &comm {
            ppo.set_collective(c.clone())?;
        }
        if ppo_cfg.symmetry.is_some() {
            ppo.set_mirror_maps(env.mirror_maps()?)?;
        }
        let obs = env.reset(seed)?;
        Ok(Runner {
            env,
            ppo,
            obs,
            ppo_cfg,
            policy_cfg,
            cfg,
            iteration: 0,
            env_steps: 0,
            history: Vec::new(),
            generation: 0,
            comm,
        })
    }

    /// Continues the run saved in `dir` (its `checkpoint.json` and the tensors file it names) on
    /// `env`, which must be built like the original (same number of envs). The continued run
    /// writes into `dir`, whatever folder the checkpoint was first written in: a copied run
    /// folder continues in the copy and leaves the original alone.
    pub fn resume(dir: &Path, env: E) -> Result<Self> {
        Self::resume_on(dir, env, None)
    }

    /// [`Runner::resume`] on one rank of data-parallel training: a run of `N` ranks continues
    /// on `N` ranks (anything else is an error naming both counts), each rank from its own
    /// state in the checkpoint.
    pub fn resume_on(dir: &Path, mut env: E, comm: Option<Arc<dyn Collective>>) -> Result<Self> {
        let mut meta = read_meta(dir)?;
        let (rank, size) = comm.as_ref().map_or((0, 1), |c| (c.rank(), c.size()));
        let trained_on = 1 + meta.ranks.len();
        if trained_on != size {
            return Err(Error::InvalidArgument {
                what: dir.join("checkpoint.json").display().to_string(),
                message: format!(
                    "the run was trained on {trained_on} rank(s) and is resumed on {size}; \
                     continue it with the same number of ranks (`mpirun -np {trained_on} \
                     pfg train --resume …`{})",
                    if trained_on == 1 {
                        ", or without mpirun"
                    } else {
                        ""
                    }
                ),
            });
        }
        let mut ppo = Ppo::new(meta.ppo.clone(), &meta.policy, env.spec(), meta.runner.seed)?;
        let own = if rank == 0 {
            RankCheckpoint {
                learner: std::mem::take(&mut meta.learner),
                env: std::mem::take(&mut meta.env),
                obs_actor: std::mem::take(&mut meta.obs_actor),
                obs_critic: std::mem::take(&mut meta.obs_critic),
            }
        } else {
            meta.ranks.remove(rank - 1)
        };
        meta.ranks.clear();
        ppo.load_state(&dir.join(&meta.tensors), &own.learner)?;
        if let Some(c) = &comm {
            ppo.set_collective(c.clone())?;
        }
        if meta.ppo.symmetry.is_some() {
            ppo.set_mirror_maps(env.mirror_maps()?)?;
        }
        env.load_state(&own.env)?;
        let obs = Observations {
            actor: own.obs_actor,
            critic: own.obs_critic,
        };
        Ok(Runner {
            env,
            ppo,
            obs,
            ppo_cfg: meta.ppo,
            policy_cfg: meta.policy,
            cfg: RunnerConfig {
                dir: dir.to_path_buf(),
                ..meta.runner
            },
            iteration: meta.iteration,
            env_steps: meta.env_steps,
            history: meta.history,
            generation: meta.generation,
            comm,
        })
    }

    /// Whether this process writes the run's files: rank 0, or the only process.
    fn is_root(&self) -> bool {
        self.comm.as_ref().is_none_or(|c| c.rank() == 0)
    }

    /// The ranks of data-parallel training this runner is one of.
    pub fn collective(&self) -> Option<&Arc<dyn Collective>> {
        self.comm.as_ref()
    }

    /// Sets how often checkpoints are written and whether a progress bar is shown (what a
    /// resumed run may change; everything else comes from its checkpoint).
    pub fn set_reporting(&mut self, checkpoint_every: usize, progress: bool) {
        self.cfg.checkpoint_every = checkpoint_every;
        self.cfg.progress = progress;
    }

    /// The learner.
    pub fn ppo(&self) -> &Ppo {
        &self.ppo
    }

    /// The logged iterations.
    pub fn history(&self) -> &[IterationRecord] {
        &self.history
    }

    /// The environment.
    pub fn env(&self) -> &E {
        &self.env
    }

    /// Runs `iterations` more iterations, logging, checkpointing and showing progress.
    ///
    /// Data-parallel: every rank runs the same iterations; rank 0 pools the ranks' episode
    /// statistics into the logged record and alone writes the logs, the checkpoints and the
    /// figures and shows the progress bar.
    pub fn train(&mut self, iterations: usize) -> Result<()> {
        let root = self.is_root();
        let mut logs = if root {
            Some(RunLogs::open(
                &self.cfg.dir,
                self.iteration,
                self.env.spec(),
            )?)
        } else {
            None
        };
        let bar = if self.cfg.progress && root {
            indicatif::ProgressBar::new(iterations as u64)
        } else {
            indicatif::ProgressBar::hidden()
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} it  {elapsed_precise} < {eta_precise}  {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let spec = self.env.spec().clone();
        let ranks = self.comm.as_ref().map_or(1, |c| c.size());
        for _ in 0..iterations {
            let t0 = Instant::now();
            self.env.set_training_progress(self.iteration);
            let rollout = collect_rollout(&mut self.ppo, &mut self.env, &mut self.obs)?;
            let t1 = Instant::now();
            let stats: UpdateStats = self.ppo.update(&rollout)?;
            let t2 = Instant::now();
            self.env_steps += spec.num_envs * self.ppo_cfg.steps_per_env * ranks;
            // This rank's tally, or on rank 0 of a data-parallel run every rank's pooled.
            let own = RankTally::of(&rollout);
            let tally = match &self.comm {
                Some(c) => {
                    let bytes = serde_json::to_vec(&own).map_err(json_err("rank tally"))?;
                    match c.gather_bytes(&bytes)? {
                        Some(all) => {
                            let all: Vec<RankTally> = all
                                .iter()
                                .map(|b| serde_json::from_slice(b).map_err(json_err("rank tally")))
                                .collect::<Result<_>>()?;
                            RankTally::pooled(&all)
                        }
                        None => own,
                    }
                }
                None => own,
            };
            let rec = IterationRecord {
                iteration: self.iteration,
                env_steps: self.env_steps,
                mean_return: tally.returns,
                episodes: tally.episodes,
                surrogate: stats.surrogate,
                value_loss: stats.value,
                entropy: stats.entropy,
                kl: stats.kl,
                learning_rate: stats.learning_rate,
                std: stats.std,
                skipped_non_finite: stats.skipped_non_finite,
                diverged: tally.diverged,
                invalid_actions: tally.invalid_actions,
                bad_observations: tally.bad_observations,
                roa_regularization: stats.roa_regularization,
                adaptation_loss: stats.adaptation_loss,
                mirror_loss: stats.mirror_loss,
                episode_terms: tally.terms.into_iter().map(|(n, v, _)| (n, v)).collect(),
            };
            let timing = LogTiming {
                sim_seconds: (t1 - t0).as_secs_f64(),
                update_seconds: (t2 - t1).as_secs_f64(),
                grad_norm: stats.grad_norm,
            };
            if let Some(logs) = logs.as_mut() {
                let rets = logs.write(&rec, &timing, &spec)?;
                let sps = (spec.num_envs * self.ppo_cfg.steps_per_env * ranks) as f64
                    / timing.sim_seconds.max(1e-9);
                let mut faults = String::new();
                for (name, count) in [
                    ("diverged", rec.diverged),
                    ("invalid actions", rec.invalid_actions),
                    ("bad observations", rec.bad_observations),
                ] {
                    if count > 0 {
                        faults.push_str(&format!("  {name} {count}"));
                    }
                }
                bar.set_message(format!("return {rets}  lr {:.1e}  kl {:.4}  std {:.3}  value {:.3}  sim {sps:.0} steps/s, update {:.2} s{faults}", rec.learning_rate, rec.kl, rec.std, rec.value_loss, timing.update_seconds));
            }
            bar.inc(1);
            self.history.push(rec);
            self.iteration += 1;
            if self.cfg.checkpoint_every > 0 && self.iteration % self.cfg.checkpoint_every == 0 {
                self.save_checkpoint()?;
            }
        }
        bar.finish();
        self.save_checkpoint()?;
        if root {
            self.plot_learning_curve()?;
        }
        Ok(())
    }

    /// `(env steps, mean episode return)` of stream `s` over the logged iterations that finished
    /// episodes.
    pub fn return_curve(&self, s: usize) -> Vec<(f64, f64)> {
        self.history
            .iter()
            .filter_map(|r| {
                r.mean_return
                    .get(s)
                    .copied()
                    .flatten()
                    .map(|v| (r.env_steps as f64, v))
            })
            .collect()
    }

    /// Writes `<dir>/learning_curve.png`: the mean episode return of every reward stream against
    /// environment steps.
    pub fn plot_learning_curve(&self) -> Result<()> {
        let streams = &self.env.spec().reward_streams;
        let series: Vec<(&str, Vec<(f64, f64)>)> = streams
            .iter()
            .enumerate()
            .map(|(s, name)| (name.as_str(), self.return_curve(s)))
            .collect();
        crate::plot::line_plot(
            &self.cfg.dir.join("learning_curve.png"),
            "mean episode return over training",
            "environment steps",
            "mean episode return (Σ weighted reward terms)",
            &series,
            None,
        )
    }

    /// Writes a checkpoint into the run folder as one unit (see the module docs): the tensors
    /// under a new name, then the JSON naming them, then the previous tensors are removed.
    ///
    /// Data-parallel: every rank calls it at the same iterations; the ranks first check that
    /// their parameters still agree, each hands rank 0 its own state, and rank 0 writes the one
    /// checkpoint of the run.
    pub fn save_checkpoint(&mut self) -> Result<()> {
        self.generation += 1;
        let mut ranks = Vec::new();
        if let Some(c) = &self.comm {
            check_agreement(
                &**c,
                "the parameters (Σp, Σp²)",
                &self.ppo.parameter_sums()?,
            )?;
            let own = RankCheckpoint {
                learner: serde_json::to_value(self.ppo.learner_state())
                    .map_err(json_err("learner state"))?,
                env: self.env.save_state()?,
                obs_actor: self.obs.actor.clone(),
                obs_critic: self.obs.critic.clone(),
            };
            let bytes = serde_json::to_vec(&own).map_err(json_err("rank checkpoint"))?;
            match c.gather_bytes(&bytes)? {
                None => return Ok(()),
                Some(all) => {
                    for b in &all[1..] {
                        ranks.push(serde_json::from_slice(b).map_err(json_err("rank checkpoint"))?);
                    }
                }
            }
        }
        let dir = self.cfg.dir.clone();
        std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
        let tensors = format!("checkpoint-{:06}.safetensors", self.generation);
        let learner = self.ppo.save_state(&dir.join(&tensors))?;
        let meta = CheckpointMeta {
            ppo: self.ppo_cfg.clone(),
            policy: self.policy_cfg.clone(),
            runner: self.cfg.clone(),
            iteration: self.iteration,
            env_steps: self.env_steps,
            obs_actor: self.obs.actor.clone(),
            obs_critic: self.obs.critic.clone(),
            learner,
            env: self.env.save_state()?,
            history: self.history.clone(),
            tensors: tensors.clone(),
            generation: self.generation,
            ranks,
        };
        let text = serde_json::to_string(&meta).map_err(|e| Error::InvalidArgument {
            what: "checkpoint".into(),
            message: e.to_string(),
        })?;
        write_atomically(&dir.join("checkpoint.json"), text.as_bytes())?;
        // Committed: the older tensors files (and temporaries of interrupted saves) can go.
        for entry in std::fs::read_dir(&dir).map_err(io_err(&dir))?.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            let ours = name == "checkpoint.safetensors"
                || name == "checkpoint.json.tmp"
                || (name.starts_with("checkpoint-")
                    && (name.ends_with(".safetensors") || name.ends_with(".safetensors.tmp")));
            let stale = ours && name != tensors;
            if stale {
                let _ = std::fs::remove_file(entry.path());
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tally(episodes: usize, ret: Option<f64>, terms: &[(&str, f64, usize)]) -> RankTally {
        RankTally {
            episodes,
            returns: vec![ret],
            terms: terms
                .iter()
                .map(|(n, v, c)| (n.to_string(), *v, *c))
                .collect(),
            diverged: 1,
            invalid_actions: 2,
            bad_observations: episodes,
        }
    }

    #[test]
    fn pooled_tallies_weigh_each_rank_by_its_episodes() {
        let all = [
            tally(3, Some(10.0), &[("a", 1.0, 3), ("b", 4.0, 3)]),
            tally(0, None, &[]),
            tally(1, Some(-2.0), &[("b", 0.0, 1), ("c", 5.0, 1)]),
        ];
        let p = RankTally::pooled(&all);
        assert_eq!(p.episodes, 4);
        // (3·10 − 2) / 4.
        assert_eq!(p.returns, vec![Some(7.0)]);
        let terms: Vec<(&str, f64, usize)> = p
            .terms
            .iter()
            .map(|(n, v, c)| (n.as_str(), *v, *c))
            .collect();
        assert_eq!(terms, vec![("a", 1.0, 3), ("b", 3.0, 4), ("c", 5.0, 1)]);
        assert_eq!(
            (p.diverged, p.invalid_actions, p.bad_observations),
            (3, 6, 4)
        );
        let none = RankTally::pooled(&[tally(0, None, &[])]);
        assert_eq!(none.returns, vec![None]);
    }
}
