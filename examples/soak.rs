//! Soak test with faults: trains the loco-manipulation task (`configs/aac_pfg.toml`) through a
//! [`FaultInjector`] that puts NaN into actions, pushes bases with 1e9 N and corrupts returned
//! observations at random steps, for a wall-clock budget; then checks that the run kept going,
//! that every fault was reported, and that the last checkpoint loads, acts and resumes.
//!
//! ```text
//! cargo run --release --example soak                 # 2 minutes
//! cargo run --release --example soak -- --minutes 20 # the reliability issue's soak
//! ```
//!
//! Writes `<dir>/soak.json` (injected and reported counts) beside the run's logs.

mod common;

use clap::Parser;
use pfg::config::TrainConfig;
use pfg::rl::envs::{FaultInjector, FaultOptions};
use pfg::rl::{DeployedPolicy, Runner, VecEnv, load_run};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser)]
struct Args {
    /// Wall-clock training budget [min].
    #[arg(long, default_value_t = 2.0)]
    minutes: f64,
    /// Parallel envs.
    #[arg(long, default_value_t = 64)]
    num_envs: usize,
    /// Run folder (overwritten).
    #[arg(long, default_value = "runs/soak")]
    dir: PathBuf,
    /// Probability per env and step of a NaN action entry.
    #[arg(long, default_value_t = 1e-3)]
    nan_action: f64,
    /// Probability per env and step of a 1e9 N push.
    #[arg(long, default_value_t = 5e-4)]
    push: f64,
    /// Probability per env and step of a corrupted observation.
    #[arg(long, default_value_t = 1e-3)]
    corrupt_observation: f64,
    /// Iterations between checkpoints.
    #[arg(long, default_value_t = 10)]
    checkpoint_every: usize,
}

fn main() {
    common::main_with(run);
}

fn run() -> pfg::Result<()> {
    let args = Args::parse();
    let sets = [
        format!("task.num_envs={}", args.num_envs),
        format!("runner.dir=\"{}\"", args.dir.display()),
        format!("runner.checkpoint_every={}", args.checkpoint_every),
        "runner.progress=false".to_string(),
    ];
    let cfg = TrainConfig::load(std::path::Path::new("configs/aac_pfg.toml"), &sets)?;
    let faults = FaultOptions {
        nan_action: args.nan_action,
        push: args.push,
        corrupt_observation: args.corrupt_observation,
        ..Default::default()
    };
    let env = FaultInjector::new(
        pfg::task::LocoManip::new(cfg.env.clone(), args.num_envs)?,
        faults.clone(),
    )?;
    let mut runner = Runner::new(env, cfg.ppo.clone(), cfg.policy.clone(), cfg.runner.clone())?;
    let budget = args.minutes * 60.0;
    let bar = indicatif::ProgressBar::new(budget.ceil() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "soak [{elapsed_precise}] {bar:30} {pos}/{len} s  {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < budget {
        runner.train(args.checkpoint_every.max(1))?;
        let c = runner.env().counts();
        let reported = reported(runner.history());
        bar.set_position(start.elapsed().as_secs_f64().min(budget) as u64);
        bar.set_message(format!(
            "it {}  injected nan/push/obs {}/{}/{}  reported invalid/diverged/bad {}/{}/{}",
            runner.history().len(),
            c.nan_actions,
            c.pushes,
            c.corrupted_observations,
            reported.0,
            reported.1,
            reported.2
        ));
    }
    bar.finish();
    let wall = start.elapsed().as_secs_f64();
    let injected = runner.env().counts();
    let (invalid, diverged, bad_obs) = reported(runner.history());
    let iterations = runner.history().len();
    let skipped: usize = runner.history().iter().map(|r| r.skipped_non_finite).sum();
    let spec = runner.env().spec().clone();
    drop(runner);

    // The last checkpoint: loads for deployment, acts finitely, and resumes training.
    let saved = load_run(&args.dir, &spec)?;
    let mut policy = DeployedPolicy::new(&saved.ppo, spec.num_envs, spec.actor_obs);
    let mut probe = pfg::task::LocoManip::new(cfg.env.clone(), spec.num_envs)?;
    let obs = probe.reset(11)?;
    let actions = policy.act(&obs.actor)?;
    let finite_actions = actions.iter().all(|a| a.is_finite());
    let mut resumed = Runner::resume(
        &args.dir,
        FaultInjector::new(
            pfg::task::LocoManip::new(cfg.env.clone(), args.num_envs)?,
            faults,
        )?,
    )?;
    resumed.set_reporting(0, false);
    resumed.train(1)?;
    let resumed_iterations = resumed.history().len();

    let summary = serde_json::json!({
        "minutes": wall / 60.0,
        "iterations": iterations,
        "env_steps": injected.steps * spec.num_envs,
        "injected": injected,
        "reported": {
            "invalid_actions": invalid,
            "diverged": diverged,
            "bad_observations": bad_obs,
            "skipped_non_finite_minibatches": skipped,
        },
        "checkpoint": {
            "iteration": saved.iteration,
            "deployed_actions_finite": finite_actions,
            "resumed_to_iteration": resumed_iterations,
        },
    });
    let path = args.dir.join("soak.json");
    let text = serde_json::to_string_pretty(&summary).map_err(|e| pfg::Error::InvalidArgument {
        what: "soak summary".into(),
        message: e.to_string(),
    })?;
    std::fs::write(&path, text + "\n").map_err(|source| pfg::Error::Io {
        path: path.clone(),
        source,
    })?;
    println!(
        "soak: {:.1} min, {iterations} iterations, {} env steps",
        wall / 60.0,
        injected.steps * spec.num_envs
    );
    println!("| fault | injected | reported |");
    println!("|---|---|---|");
    println!(
        "| NaN action entry | {} | {invalid} invalid action rows |",
        injected.nan_actions
    );
    println!(
        "| 1e9 N push | {} | {diverged} diverged env steps |",
        injected.pushes
    );
    println!(
        "| corrupted observation | {} | {bad_obs} replaced rows |",
        injected.corrupted_observations
    );
    println!(
        "checkpoint at iteration {} loads; deployed actions finite: {finite_actions}; resumed to iteration {resumed_iterations}; minibatches skipped as non-finite: {skipped}",
        saved.iteration
    );
    println!("summary {}", path.display());
    let ok = invalid == injected.nan_actions
        && bad_obs == injected.corrupted_observations
        && diverged >= injected.pushes
        && finite_actions
        && resumed_iterations == iterations + 1;
    if ok {
        Ok(())
    } else {
        Err(pfg::Error::InvalidArgument {
            what: "soak".into(),
            message: "reported counts do not match the injected faults (see the table)".into(),
        })
    }
}

/// `(invalid actions, diverged, bad observations)` summed over the logged iterations.
fn reported(history: &[pfg::rl::IterationRecord]) -> (usize, usize, usize) {
    history.iter().fold((0, 0, 0), |(a, d, o), r| {
        (
            a + r.invalid_actions,
            d + r.diverged,
            o + r.bad_observations,
        )
    })
}
