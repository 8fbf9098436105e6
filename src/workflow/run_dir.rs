//! A run folder: its `config.toml`, training into it (fresh or resumed), and evaluating its
//! checkpointed policy with the paper's metrics.

use super::report::{EvalOutput, ReportFiles};
use crate::config::{TaskName, TrainConfig};
use crate::error::{Error, Result};
use crate::rl::distributed::Collective;
use crate::rl::envs::Pendulum;
use crate::rl::{DeployedPolicy, IterationRecord, Runner, SavedRun, VecEnv, load_run};
use crate::task::{EvalOptions, EvalReport, LocoManip};
use std::path::Path;
use std::sync::Arc;

pub(crate) fn io<T>(path: &Path, r: std::io::Result<T>) -> Result<T> {
    r.map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// The configuration of a loco-manipulation run folder (`<run>/config.toml`); an error names
/// the file if it is another task.
pub fn loco_manip_config(run: &Path) -> Result<TrainConfig> {
    let cfg = TrainConfig::load(&run.join("config.toml"), &[])?;
    if cfg.task.name != TaskName::LocoManip {
        return Err(Error::InvalidArgument {
            what: run.join("config.toml").display().to_string(),
            message: "eval and play need a loco_manip run".into(),
        });
    }
    Ok(cfg)
}

/// Creates the run folder and writes the configuration beside the run (`config.toml`), through
/// a temporary file and a rename (the other ranks of a resumed data-parallel run read it).
pub fn save_config(cfg: &TrainConfig) -> Result<()> {
    io(&cfg.runner.dir, std::fs::create_dir_all(&cfg.runner.dir))?;
    let path = cfg.runner.dir.join("config.toml");
    super::report::write_atomically(&path, cfg.to_toml()?.as_bytes())
}

/// Trains `cfg.task.iterations` iterations on `env` into `cfg.runner.dir`: a fresh run, or with
/// `resume` the checkpointed one continued for `cfg.task.iterations` *more* iterations (its
/// checkpoint interval and progress bar from `cfg`), written into `cfg.runner.dir` even if
/// the checkpoint was copied there from another folder. Returns the runner (its history,
/// returns and env).
pub fn train<E: VecEnv>(env: E, cfg: &TrainConfig, resume: bool) -> Result<Runner<E>> {
    train_on(env, cfg, resume, None)
}

/// [`train`] on one rank of data-parallel training over `comm` (`None`: one process); every
/// rank calls it with the same configuration.
pub fn train_on<E: VecEnv>(
    env: E,
    cfg: &TrainConfig,
    resume: bool,
    comm: Option<Arc<dyn Collective>>,
) -> Result<Runner<E>> {
    let mut runner = if resume {
        let mut r = Runner::resume_on(&cfg.runner.dir, env, comm)?;
        r.set_reporting(cfg.runner.checkpoint_every, cfg.runner.progress);
        r
    } else {
        let (ppo, policy, runner) = (cfg.ppo.clone(), cfg.policy.clone(), cfg.runner.clone());
        Runner::new_on(env, ppo, policy, runner, comm)?
    };
    runner.train(cfg.task.iterations)?;
    Ok(runner)
}

/// The configuration `pfg train` runs: the file `config` (or the defaults) with `overrides`
/// applied. With `resume` it is the run folder's own `config.toml` (the one it trained with),
/// of which the request may change only what does not touch the networks, learner or env
/// ([`TrainConfig::for_resume`] names any other field that differs).
pub fn train_config(
    config: Option<&Path>,
    overrides: &[String],
    resume: bool,
) -> Result<TrainConfig> {
    train_config_on(config, overrides, resume, None)
}

/// [`train_config`] for a launch on `ranks` processes (`None`: one process): `task.ranks` is
/// set to the launch's count, and a configuration that names another count is an error (so a
/// resume compares the count too).
pub fn train_config_on(
    config: Option<&Path>,
    overrides: &[String],
    resume: bool,
    ranks: Option<usize>,
) -> Result<TrainConfig> {
    let mut requested = match config {
        Some(p) => TrainConfig::load(p, overrides)?,
        None => TrainConfig::from_toml_str("", "<defaults>", overrides)?,
    };
    let launched = ranks.unwrap_or(1);
    match requested.task.ranks {
        Some(n) if n != launched && !resume => {
            return Err(Error::InvalidArgument {
                what: "task.ranks".into(),
                message: format!(
                    "the configuration asks for {n} rank(s) and was launched on {launched}; \
                     launch it with `mpirun -np {n} pfg train …` (feature `mpi`) or remove \
                     the field"
                ),
            });
        }
        _ => requested.task.ranks = ranks,
    }
    if !resume {
        return Ok(requested);
    }
    let saved = TrainConfig::load(&requested.runner.dir.join("config.toml"), &[])?;
    TrainConfig::for_resume(&saved, &requested)
}

/// A reward stream's mean episode return at the end of training.
#[derive(Clone, Debug, PartialEq)]
pub struct FinalReturn {
    /// The stream's name (`total`, or `legs` / `arm` under advantage mixing).
    pub stream: String,
    /// Env steps trained when it was logged.
    pub env_steps: f64,
    /// The mean episode return.
    pub value: f64,
}

/// `pfg train`: writes `config.toml` into the run folder, builds the configured task and trains
/// it ([`train`]; with `resume`, `task.iterations` more). Returns each reward stream's last
/// logged mean episode return (a stream that logged no episode is left out).
pub fn train_configured(cfg: &TrainConfig, resume: bool) -> Result<Vec<FinalReturn>> {
    train_configured_on(cfg, resume, None)
}

/// [`train_configured`] on one rank of data-parallel training over `comm` (`None`: one
/// process): rank 0 writes `config.toml` (and `robot.json`), every rank trains
/// ([`train_on`]).
pub fn train_configured_on(
    cfg: &TrainConfig,
    resume: bool,
    comm: Option<Arc<dyn Collective>>,
) -> Result<Vec<FinalReturn>> {
    let root = comm.as_ref().is_none_or(|c| c.rank() == 0);
    if root {
        save_config(cfg)?;
    }
    train_task_on(cfg, resume, comm)
}

/// Builds the task `cfg` names and trains it ([`train_on`]; the config file is the caller's).
pub(super) fn train_task_on(
    cfg: &TrainConfig,
    resume: bool,
    comm: Option<Arc<dyn Collective>>,
) -> Result<Vec<FinalReturn>> {
    let root = comm.as_ref().is_none_or(|c| c.rank() == 0);
    fn finals<E: VecEnv>(runner: &Runner<E>) -> Vec<FinalReturn> {
        let streams = &runner.env().spec().reward_streams;
        (0..streams.len())
            .filter_map(|s| {
                runner
                    .return_curve(s)
                    .last()
                    .map(|&(env_steps, value)| FinalReturn {
                        stream: streams[s].clone(),
                        env_steps,
                        value,
                    })
            })
            .collect()
    }
    Ok(match cfg.task.name {
        TaskName::Pendulum => finals(&train_on(
            Pendulum::new(cfg.task.num_envs),
            cfg,
            resume,
            comm,
        )?),
        TaskName::LocoManip => {
            let env = match root {
                true => robot_env(cfg, cfg.task.num_envs)?,
                false => LocoManip::for_robot(cfg.env.clone(), cfg.task.num_envs, &cfg.robot)?,
            };
            finals(&train_on(env, cfg, resume, comm)?)
        }
    })
}

/// The training env of `cfg` with `num_envs` envs; for a robot read from URDF files, what
/// loading it found and chose is kept in the run folder as `robot.json`.
pub(super) fn robot_env(cfg: &TrainConfig, num_envs: usize) -> Result<LocoManip> {
    let (env, report) = LocoManip::for_robot_reported(cfg.env.clone(), num_envs, &cfg.robot)?;
    if let Some(report) = report {
        write_robot_report(&cfg.runner.dir, &report)?;
    }
    Ok(env)
}

/// Keeps what loading a URDF robot found and chose (`robot.json`: mass, joints, stance, gains,
/// the meshes loaded, turned into foot spheres or dropped) in the run folder.
fn write_robot_report(dir: &Path, report: &crate::task::RobotReport) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let text = serde_json::to_string_pretty(report).map_err(|e| Error::InvalidArgument {
        what: "robot.json".into(),
        message: e.to_string(),
    })?;
    super::report::write_atomically(&dir.join("robot.json"), text.as_bytes())
}

/// `(iteration, value)` of a logged per-episode diagnostic (`ik_solution_rate`, …).
pub fn term_curve(history: &[IterationRecord], key: &str) -> Vec<(f64, f64)> {
    history
        .iter()
        .filter_map(|r| {
            r.episode_terms
                .iter()
                .find(|(n, _)| n == key)
                .map(|(_, v)| (r.iteration as f64, *v))
        })
        .collect()
}

/// `<run>/training_curves.png`: the IK solution rate and the velocity-tracking reward over
/// training (the two quantities of the paper's Fig. 5).
pub fn write_task_curves(run: &Path, history: &[IterationRecord]) -> Result<()> {
    write_task_curves_to(&run.join("training_curves.png"), run, history)
}

/// The figure of [`write_task_curves`] at `path`, titled with the run folder `run`.
fn write_task_curves_to(path: &Path, run: &Path, history: &[IterationRecord]) -> Result<()> {
    crate::plot::task_curves(
        path,
        &format!(
            "{}: per-episode diagnostics, mean over each iteration's episodes",
            run.display()
        ),
        &term_curve(history, "ik_solution_rate"),
        &term_curve(history, "velocity_tracking_reward"),
    )
}

/// Refuses a run folder whose `config.toml` describes other networks than its checkpoint holds
/// (hidden sizes, the ROA encoders, the observation normaliser): the checkpoint is what was
/// trained and what would be loaded, so such a folder was edited or mixed up. The error names
/// each field with both values.
pub fn check_config_matches_checkpoint(
    run: &Path,
    cfg: &TrainConfig,
    saved: &SavedRun,
) -> Result<()> {
    let ppo = saved.ppo.config();
    let roa = |r: &Option<crate::rl::RoaConfig>| {
        r.as_ref().map(|r| {
            format!(
                "history_len {}, latent_dim {}, privileged_hidden {:?}, history_hidden {:?}",
                r.history_len, r.latent_dim, r.privileged_hidden, r.history_hidden
            )
        })
    };
    let pairs = [
        (
            "policy.actor_hidden",
            format!("{:?}", cfg.policy.actor_hidden),
            format!("{:?}", saved.policy.actor_hidden),
        ),
        (
            "policy.critic_hidden",
            format!("{:?}", cfg.policy.critic_hidden),
            format!("{:?}", saved.policy.critic_hidden),
        ),
        (
            "ppo.roa",
            format!("{:?}", roa(&cfg.ppo.roa)),
            format!("{:?}", roa(&ppo.roa)),
        ),
        (
            "ppo.normalize_observations",
            cfg.ppo.normalize_observations.to_string(),
            ppo.normalize_observations.to_string(),
        ),
        (
            "ppo.observation_limit",
            cfg.ppo.observation_limit.to_string(),
            ppo.observation_limit.to_string(),
        ),
    ];
    let diff: Vec<String> = pairs
        .iter()
        .filter(|(_, a, b)| a != b)
        .map(|(f, a, b)| format!("{f}: config.toml {a}, checkpoint {b}"))
        .collect();
    if diff.is_empty() {
        return Ok(());
    }
    Err(Error::InvalidArgument {
        what: run.join("config.toml").display().to_string(),
        message: format!(
            "describes other networks than {} holds ({}); the checkpoint is what was trained: \
             restore the run's config.toml or point --run at the folder it belongs to",
            run.join("checkpoint.json").display(),
            diff.join("; ")
        ),
    })
}

/// A run folder's configuration and checkpoint, loaded and checked against each other, with the
/// env an evaluation of `options` runs (its protocol's conditions) on `num_envs` envs.
pub fn load_for_evaluation(
    run: &Path,
    options: &EvalOptions,
    num_envs: usize,
) -> Result<(TrainConfig, LocoManip, SavedRun)> {
    options.validate()?;
    let cfg = loco_manip_config(run)?;
    let env = LocoManip::for_robot(options.protocol.env_config(&cfg.env), num_envs, &cfg.robot)?;
    let saved = load_run(run, env.spec())?;
    check_config_matches_checkpoint(run, &cfg, &saved)?;
    Ok((cfg, env, saved))
}

/// An evaluated run: the report and the evaluation's wall time.
#[derive(Clone, Debug)]
pub struct EvaluatedRun {
    /// The paper's metrics.
    pub report: EvalReport,
    /// Wall-clock seconds of the evaluation.
    pub seconds: f64,
}

/// Evaluates the policy checkpointed in `run` on `num_envs` parallel envs (pose tracking, then
/// velocity tracking, `options`, under `options.protocol`); with `curves`, also writes
/// `<run>/training_curves.png`. Invalid options and a `config.toml` that disagrees with the
/// checkpoint are refused before any step ([`load_for_evaluation`]).
pub fn evaluate_run(
    run: &Path,
    name: &str,
    options: &EvalOptions,
    num_envs: usize,
    curves: bool,
) -> Result<EvaluatedRun> {
    let (_, env, saved) = load_for_evaluation(run, options, num_envs)?;
    if curves {
        write_task_curves(run, &saved.history)?;
    }
    evaluate_loaded(env, &saved, name, options)
}

/// Evaluates a run loaded by [`load_for_evaluation`].
pub fn evaluate_loaded(
    mut env: LocoManip,
    saved: &SavedRun,
    name: &str,
    options: &EvalOptions,
) -> Result<EvaluatedRun> {
    let num_envs = env.spec().num_envs;
    let mut policy = DeployedPolicy::new(&saved.ppo, num_envs, env.spec().actor_obs);
    let started = std::time::Instant::now();
    let report = EvalReport::measure(name, &mut env, &mut policy, saved, options)?;
    Ok(EvaluatedRun {
        report,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// `pfg eval`: evaluates the policy checkpointed in `run` with `options` on `num_envs` envs
/// and writes the report where `output` says, named by the protocol. Everything that would be
/// refused is refused before the first step: invalid options, a `config.toml` that disagrees
/// with the checkpoint, and a report on file of another protocol, checkpoint or env count
/// ([`EvalOutput::check`]). `training_curves.png` is drawn into `output.out` where missing or
/// where the report on file was of another evaluation (redrawn with
/// [`EvalOutput::redraw_figures`]).
pub fn evaluate_into(
    run: &Path,
    name: &str,
    options: &EvalOptions,
    num_envs: usize,
    output: &EvalOutput,
) -> Result<(EvaluatedRun, ReportFiles)> {
    let (_, env, saved) = load_for_evaluation(run, options, num_envs)?;
    let trained = super::report::Trained {
        iterations: saved.iteration,
        env_steps: saved.env_steps,
    };
    let held = output.check(options, trained, num_envs)?;
    let evaluated = evaluate_loaded(env, &saved, name, options)?;
    let curves = output.out.join("training_curves.png");
    // The curves come from the log, whatever the protocol: redrawn where missing, asked, or
    // where a report of another evaluation was replaced.
    if output.redraw_figures || held == super::report::Held::Other || !curves.exists() {
        io(&output.out, std::fs::create_dir_all(&output.out))?;
        write_task_curves_to(&curves, run, &saved.history)?;
    }
    let files = output.write(evaluated.report.clone())?;
    Ok((evaluated, files))
}
