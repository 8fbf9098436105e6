//! PPO on a vectorised Pendulum-v1 (gymnasium's dynamics and reward), the trainer's proof task.
//!
//! ```text
//! cargo run --release --example ppo_pendulum [-- --iterations 120 --seed 1 --dir runs/pendulum]
//! ```
//!
//! Trains with the [`Runner`] (progress bar, `log.csv`, atomic checkpoints in `--dir`), prints the
//! mean episode return against environment steps, and redraws the runner's `learning_curve.png`
//! there with the −250 reference level. The
//! settings are the Pendulum-specific ones below (shorter horizon γ = 0.9, as RL-Zoo uses for
//! Pendulum; 10 epochs × 8 minibatches of 4096-step rollouts; 64-64 networks); everything else is
//! the library default. `--resume` continues the run in `--dir`.

mod common;

use pfg::rl::envs::Pendulum;
use pfg::rl::{PolicyConfig, PpoConfig, Runner, RunnerConfig};

/// Command-line options (`--help` lists them).
#[derive(clap::Parser)]
struct Args {
    /// Training iterations.
    #[arg(long, default_value_t = 120)]
    iterations: usize,
    /// The seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The run folder.
    #[arg(long, default_value = "runs/pendulum")]
    dir: std::path::PathBuf,
    /// Continue the run in `--dir` from its checkpoint.
    #[arg(long)]
    resume: bool,
}

fn run() -> pfg::Result<()> {
    let args = <Args as clap::Parser>::parse();
    let iterations: usize = args.iterations;
    let seed: u64 = args.seed;
    let dir: std::path::PathBuf = args.dir.clone();
    let num_envs = 16;
    let cfg = PpoConfig {
        gamma: 0.9,
        lambda: 0.95,
        entropy_coef: 0.0,
        epochs: 10,
        minibatches: 8,
        steps_per_env: 256,
        ..PpoConfig::default()
    };
    let policy = PolicyConfig {
        actor_hidden: vec![64, 64],
        critic_hidden: vec![64, 64],
        ..PolicyConfig::default()
    };
    let mut runner = if args.resume {
        Runner::resume(&dir, Pendulum::new(num_envs))?
    } else {
        Runner::new(
            Pendulum::new(num_envs),
            cfg,
            policy,
            RunnerConfig {
                dir: dir.clone(),
                checkpoint_every: 20,
                seed,
                progress: true,
            },
        )?
    };
    runner.train(iterations)?;

    let curve = runner.return_curve(0);
    for (i, (s, r)) in curve.iter().enumerate() {
        if i % 4 == 0 || i + 1 == curve.len() {
            println!("env steps {s:>8.0}  mean episode return {r:>9.1}");
        }
    }
    let reached = curve
        .windows(3)
        .find(|w| w.iter().all(|(_, r)| *r >= -250.0))
        .map(|w| w[0].0);
    match reached {
        Some(s) => println!(
            "mean episode return >= -250 (three reports in a row) from {s:.0} environment steps"
        ),
        None => println!("mean episode return did not reach -250 in this run"),
    }
    // Redraw the runner's figure with the -250 reference level.
    let png = dir.join("learning_curve.png");
    pfg::plot::line_plot(
        &png,
        "PPO on Pendulum-v1",
        "environment steps",
        "mean episode return",
        &[("return", curve)],
        Some(-250.0),
    )?;
    println!(
        "wrote {} and {}",
        png.display(),
        dir.join("log.csv").display()
    );
    Ok(())
}

fn main() {
    common::main_with(run);
}
