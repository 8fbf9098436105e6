//! A run folder: its `config.toml`, training into it (fresh or resumed), and evaluating its
//! checkpointed policy with the paper's metrics.

use crate::config::{TaskName, TrainConfig};
use crate::error::{Error, Result};
use crate::rl::{DeployedPolicy, IterationRecord, Runner, VecEnv, load_run};
use crate::task::{
    EvalOptions, EvalReport, LocoManip, eval::eval_env_config, evaluate_pose_tracking,
    evaluate_velocity_tracking,
};
use std::path::Path;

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

/// Creates the run folder and writes the configuration beside the run (`config.toml`).
pub fn save_config(cfg: &TrainConfig) -> Result<()> {
    io(&cfg.runner.dir, std::fs::create_dir_all(&cfg.runner.dir))?;
    let path = cfg.runner.dir.join("config.toml");
    io(&path, std::fs::write(&path, cfg.to_toml()?))
}

/// Trains `cfg.task.iterations` iterations on `env` into `cfg.runner.dir`: a fresh run, or with
/// `resume` the checkpointed one continued for `cfg.task.iterations` *more* iterations (its
/// checkpoint interval and progress bar from `cfg`), written into `cfg.runner.dir` even if
/// the checkpoint was copied there from another folder. Returns the runner (its history,
/// returns and env).
pub fn train<E: VecEnv>(env: E, cfg: &TrainConfig, resume: bool) -> Result<Runner<E>> {
    let mut runner = if resume {
        let mut r = Runner::resume(&cfg.runner.dir, env)?;
        r.set_reporting(cfg.runner.checkpoint_every, cfg.runner.progress);
        r
    } else {
        Runner::new(env, cfg.ppo.clone(), cfg.policy.clone(), cfg.runner.clone())?
    };
    runner.train(cfg.task.iterations)?;
    Ok(runner)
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
    crate::plot::task_curves(
        &run.join("training_curves.png"),
        &format!(
            "{}: per-episode diagnostics, mean over each iteration's episodes",
            run.display()
        ),
        &term_curve(history, "ik_solution_rate"),
        &term_curve(history, "velocity_tracking_reward"),
    )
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
/// velocity tracking, `options`); with `curves`, also writes `<run>/training_curves.png`.
pub fn evaluate_run(
    run: &Path,
    name: &str,
    options: &EvalOptions,
    num_envs: usize,
    curves: bool,
) -> Result<EvaluatedRun> {
    let cfg = loco_manip_config(run)?;
    let mut env = LocoManip::new(eval_env_config(&cfg.env), num_envs)?;
    let saved = load_run(run, env.spec())?;
    if curves {
        write_task_curves(run, &saved.history)?;
    }
    let mut policy = DeployedPolicy::new(&saved.ppo, num_envs, env.spec().actor_obs);
    let started = std::time::Instant::now();
    let pose = evaluate_pose_tracking(&mut env, &mut policy, options)?;
    let velocity = evaluate_velocity_tracking(&mut env, &mut policy, options)?;
    Ok(EvaluatedRun {
        report: EvalReport {
            name: name.to_string(),
            iterations: saved.iteration,
            env_steps: saved.env_steps,
            eval_envs: num_envs,
            pose,
            velocity,
            options: options.clone(),
        },
        seconds: started.elapsed().as_secs_f64(),
    })
}
