//! Samples to a solved Pendulum-v1 with SB3's protocol: after every rollout the deterministic
//! policy (the action means) plays 10 fresh episodes and their mean return is the score; a run
//! needs the first environment-step count at which the score reaches −250. Variants of
//! `configs/pendulum.toml`'s learner, several seeds each, one table (the peer figures of the
//! learner issue: SB3's RL-Zoo PPO needs 66–94k steps on this protocol).
//!
//! ```text
//! cargo run --release --example pendulum_samples                       # 3 seeds × 2 variants, 200k steps (~4–6 min)
//! cargo run --release --example pendulum_samples -- --seeds 1,2,3,4,5 --max-steps 300000 --variants all
//! # any learner variant as config overrides (`NAME: KEY=VALUE; KEY=VALUE`), without recompiling
//! # (`configs/pendulum_sb3.toml`: 70–86k steps on seeds 1–6):
//! cargo run --release --example pendulum_samples -- --variants none \
//!     --variant 'scaled, fixed lr: ppo.reward_scaling=true; ppo.schedule={kind="fixed"}'
//! ```
//!
//! Columns: steps to −250 (the first score ≥ −250), the lowest score after that (does it stay
//! solved?), the final score, and the wall time of the run.

use clap::Parser;
use pfg::math::NnReal;
use pfg::rl::envs::{PENDULUM_EPISODE_STEPS, Pendulum};
use pfg::rl::{PolicyConfig, Ppo, PpoConfig, VecEnv};
use std::time::Instant;

#[derive(Parser)]
struct Args {
    /// Seeds, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = vec![1u64, 2, 3])]
    seeds: Vec<u64>,
    /// Environment steps per run.
    #[arg(long, default_value_t = 200_000)]
    max_steps: usize,
    /// `default` (the config and `+ reward scaling`), `all` (also 64 minibatches) or `none`
    /// (only the `--variant`s).
    #[arg(long, default_value = "default")]
    variants: String,
    /// A further variant, `NAME: KEY=VALUE; KEY=VALUE` (overrides of the config, as `pfg train
    /// --set`, e.g. `ppo.reward_scaling=true` or `task.num_envs=4`); repeatable.
    #[arg(long)]
    variant: Vec<String>,
    /// The Pendulum training configuration whose learner is varied.
    #[arg(long, default_value = "configs/pendulum.toml")]
    config: std::path::PathBuf,
}

/// The learner of `--config` (default `configs/pendulum.toml`: 16 envs × 256 steps, γ = 0.9,
/// 10 epochs × 8 minibatches, no entropy bonus, 64-64 networks) with `overrides`.
fn base(path: &std::path::Path, overrides: &[String]) -> pfg::Result<pfg::config::TrainConfig> {
    pfg::config::TrainConfig::load(path, overrides)
}

/// One variant of the command line: `NAME: KEY=VALUE; KEY=VALUE`.
struct Variant {
    name: String,
    ppo: PpoConfig,
    policy: PolicyConfig,
    num_envs: usize,
}

fn parse_variant(path: &std::path::Path, text: &str) -> pfg::Result<Variant> {
    let Some((name, sets)) = text.split_once(':') else {
        return Err(pfg::Error::InvalidArgument {
            what: format!("--variant '{text}'"),
            message: "expected 'NAME: KEY=VALUE; KEY=VALUE'".into(),
        });
    };
    let overrides: Vec<String> = sets
        .split(';')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect();
    let t = base(path, &overrides)?;
    Ok(Variant {
        name: name.trim().to_string(),
        ppo: t.ppo,
        policy: t.policy,
        num_envs: t.task.num_envs,
    })
}

/// Mean return of 10 deterministic episodes from fresh starts (seeded by `seed`).
fn score(ppo: &Ppo, seed: u64) -> pfg::Result<f64> {
    let mut env = Pendulum::new(10);
    let mut obs = env.reset(seed)?;
    let mut total = [0.0f64; 10];
    for _ in 0..PENDULUM_EPISODE_STEPS {
        let actions: Vec<NnReal> = ppo.act_deterministic(&obs.actor)?;
        let step = env.step(&actions)?;
        for (t, r) in total.iter_mut().zip(&step.rewards) {
            *t += *r as f64;
        }
        obs = step.obs;
    }
    Ok(total.iter().sum::<f64>() / 10.0)
}

struct RunResult {
    reached: Option<usize>,
    lowest_after: f64,
    last: f64,
    seconds: f64,
}

fn run_one(
    cfg: &PpoConfig,
    pol: &PolicyConfig,
    num_envs: usize,
    seed: u64,
    max_steps: usize,
) -> pfg::Result<RunResult> {
    let mut env = Pendulum::new(num_envs);
    let mut ppo = Ppo::new(cfg.clone(), pol, env.spec(), seed)?;
    let mut obs = env.reset(seed)?;
    let per_rollout = num_envs * cfg.steps_per_env;
    let (mut steps, mut reached, mut lowest_after, mut last) = (0, None, f64::INFINITY, f64::NAN);
    let t0 = Instant::now();
    let mut eval_seed = 10_000 + seed * 1000;
    while steps < max_steps {
        let r = pfg::rl::collect_rollout(&mut ppo, &mut env, &mut obs)?;
        ppo.update(&r)?;
        steps += per_rollout;
        eval_seed += 1;
        last = score(&ppo, eval_seed)?;
        if reached.is_none() && last >= -250.0 {
            reached = Some(steps);
        }
        if reached.is_some() {
            lowest_after = lowest_after.min(last);
        }
    }
    Ok(RunResult {
        reached,
        lowest_after,
        last,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

fn run() -> pfg::Result<()> {
    let args = Args::parse();
    let train = base(&args.config, &[])?;
    let (cfg, pol, num_envs) = (train.ppo, train.policy, train.task.num_envs);
    let preset = |name: &str, ppo: PpoConfig| Variant {
        name: name.into(),
        ppo,
        policy: pol.clone(),
        num_envs,
    };
    let mut variants = Vec::new();
    match args.variants.as_str() {
        "default" | "all" => {
            variants.push(preset("the config", cfg.clone()));
            variants.push(preset(
                "+ reward scaling",
                PpoConfig {
                    reward_scaling: true,
                    ..cfg.clone()
                },
            ));
            if args.variants == "all" {
                variants.push(preset(
                    "+ reward scaling, 64 minibatches",
                    PpoConfig {
                        reward_scaling: true,
                        minibatches: 64,
                        ..cfg.clone()
                    },
                ));
            }
        }
        "none" => {}
        other => {
            return Err(pfg::Error::InvalidArgument {
                what: format!("--variants '{other}'"),
                message: "expected default, all or none".into(),
            });
        }
    }
    for v in &args.variant {
        variants.push(parse_variant(&args.config, v)?);
    }
    println!(
        "Pendulum-v1, SB3 protocol (deterministic 10-episode score after each rollout; the config's is {} steps), {} steps, {} rayon threads",
        num_envs * cfg.steps_per_env,
        args.max_steps,
        rayon::current_num_threads()
    );
    println!("| variant | seed | steps to −250 | lowest score after | final score | wall [s] |");
    println!("|---|---|---|---|---|---|");
    for v in &variants {
        let name = &v.name;
        let mut reached = Vec::new();
        for &seed in &args.seeds {
            let r = run_one(&v.ppo, &v.policy, v.num_envs, seed, args.max_steps)?;
            println!(
                "| {name} | {seed} | {} | {} | {:.1} | {:.1} |",
                r.reached
                    .map(|s| s.to_string())
                    .unwrap_or_else(|| "–".into()),
                if r.reached.is_some() {
                    format!("{:.1}", r.lowest_after)
                } else {
                    "–".into()
                },
                r.last,
                r.seconds
            );
            reached.push(r.reached);
        }
        let got: Vec<f64> = reached.iter().flatten().map(|s| *s as f64).collect();
        if !got.is_empty() {
            let mean = got.iter().sum::<f64>() / got.len() as f64;
            println!(
                "| {name} | mean of the {} of {} seeds that reached | {mean:.0} | | | |",
                got.len(),
                reached.len()
            );
        }
    }
    Ok(())
}

fn main() {
    // SAFETY: first thing in main, before any other thread exists.
    unsafe { pfg::use_cpu_process_settings() }
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
