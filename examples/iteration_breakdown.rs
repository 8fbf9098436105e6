//! Where one training iteration's time goes: `configs/aac_pfg.toml` (128 envs × 24 steps by
//! default), stage by stage — the task step's stages (actuation, simulation, planner + FS, soft
//! term, rewards, resets, observations), the learner's rollout stages (normalisation, inference,
//! sampling, bookkeeping, GAE) and the PPO update — as medians over iterations after a warm-up.
//!
//! ```text
//! cargo run --release --example iteration_breakdown                    # 5 iterations (~10 s)
//! cargo run --release --example iteration_breakdown -- --iterations 20 --config configs/aac_pfg_soft.toml
//! ```

mod common;

use clap::Parser;
use pfg::config::TrainConfig;
use pfg::rl::{Ppo, VecEnv};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser)]
struct Args {
    /// Training configuration (a loco_manip one).
    #[arg(long, default_value = "configs/aac_pfg.toml")]
    config: PathBuf,
    /// Timed iterations (after one warm-up iteration).
    #[arg(long, default_value_t = 5)]
    iterations: usize,
    /// Override a field, e.g. `--set task.num_envs=64` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Appends `v` to the row named `name` (created on first use, in order).
fn push(name: &'static str, v: f64, rows: &mut Vec<(&'static str, Vec<f64>)>) {
    match rows.iter_mut().find(|(n, _)| *n == name) {
        Some((_, vals)) => vals.push(v),
        None => rows.push((name, vec![v])),
    }
}

fn run() -> pfg::Result<()> {
    let args = Args::parse();
    if args.iterations == 0 {
        return Err(pfg::Error::InvalidArgument {
            what: "--iterations".into(),
            message: "0: needs ≥ 1".into(),
        });
    }
    let cfg = TrainConfig::load(&args.config, &args.overrides)?;
    let mut env = pfg::task::LocoManip::new(cfg.env.clone(), cfg.task.num_envs)?;
    let mut ppo = Ppo::new(cfg.ppo.clone(), &cfg.policy, env.spec(), cfg.runner.seed)?;
    let mut obs = env.reset(cfg.runner.seed)?;
    let threads = rayon::current_num_threads();
    println!(
        "{}: {} envs × {} steps, networks {:?} / {:?}, {threads} threads; 1 warm-up + {} timed iterations",
        args.config.display(),
        cfg.task.num_envs,
        cfg.ppo.steps_per_env,
        cfg.policy.actor_hidden,
        cfg.policy.critic_hidden,
        args.iterations
    );
    // (stage name, per-iteration seconds)
    let mut rows: Vec<(&'static str, Vec<f64>)> = Vec::new();
    let bar = indicatif::ProgressBar::new(args.iterations as u64 + 1);
    for it in 0..=args.iterations {
        env.take_stage_times();
        let t0 = Instant::now();
        let rollout = pfg::rl::collect_rollout(&mut ppo, &mut env, &mut obs)?;
        let t1 = Instant::now();
        ppo.update(&rollout)?;
        let t2 = Instant::now();
        bar.inc(1);
        if it == 0 {
            continue; // warm-up
        }
        let s = env.take_stage_times();
        let c = rollout.times;
        for (name, v) in [
            ("task: actuation", s.actuation),
            ("task: simulation (rapier)", s.simulation),
            ("task: planner + FS (Algorithm 1)", s.planner_fs),
            ("task: soft feasibility", s.soft),
            ("task: rewards + terminations", s.rewards),
            ("task: final obs + resets", s.resets),
            ("task: observations", s.observations),
            ("learner: normalisation", c.normalization),
            ("learner: inference (actor, critic)", c.policy),
            ("learner: sampling", c.sampling),
            ("learner: bookkeeping", c.bookkeeping),
            ("learner: bootstrap + GAE", c.gae),
            ("PPO update", (t2 - t1).as_secs_f64()),
        ] {
            push(name, v, &mut rows);
        }
        push("rollout (collect)", (t1 - t0).as_secs_f64(), &mut rows);
        push(
            "rollout without the simulation",
            (t1 - t0).as_secs_f64() - s.simulation,
            &mut rows,
        );
        push("iteration", (t2 - t0).as_secs_f64(), &mut rows);
    }
    bar.finish_and_clear();
    let total = median(
        rows.iter()
            .find(|(n, _)| *n == "iteration")
            .map(|(_, v)| v.clone())
            .unwrap_or_default(),
    );
    println!("| stage | median s / iteration | share |");
    println!("|---|---|---|");
    for (name, v) in &rows {
        let m = median(v.clone());
        println!("| {name} | {m:.4} | {:.1} % |", 100.0 * m / total);
    }
    Ok(())
}

fn main() {
    common::main_with(run);
}
