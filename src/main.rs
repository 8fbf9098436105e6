//! `pfg`: train and inspect policies from the command line.
//!
//! ```text
//! pfg train --config configs/pendulum.toml [--set ppo.learning_rate=3e-4 ...] [--resume]
//! pfg config                      # print the default configuration as TOML
//! ```

use clap::{Parser, Subcommand};
use pfg::config::{TaskName, TrainConfig};
use pfg::rl::Runner;
use pfg::rl::envs::Pendulum;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "pfg",
    about = "Physics-feasibility-guided RL for legged manipulators"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train a policy.
    Train {
        /// TOML configuration file (sections task, ppo, policy, runner; all optional).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Override a field, e.g. `--set ppo.gamma=0.95` (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Continue the run in the configured `runner.dir` from its checkpoint.
        #[arg(long)]
        resume: bool,
    },
    /// Print the default configuration as TOML.
    Config,
}

fn run(cli: Cli) -> pfg::Result<()> {
    match cli.command {
        Command::Config => {
            print!("{}", TrainConfig::default().to_toml()?);
            Ok(())
        }
        Command::Train {
            config,
            overrides,
            resume,
        } => {
            let cfg = match &config {
                Some(p) => TrainConfig::load(p, &overrides)?,
                None => TrainConfig::from_toml_str("", "<defaults>", &overrides)?,
            };
            std::fs::create_dir_all(&cfg.runner.dir).map_err(|source| pfg::Error::Io {
                path: cfg.runner.dir.clone(),
                source,
            })?;
            let cfg_path = cfg.runner.dir.join("config.toml");
            std::fs::write(&cfg_path, cfg.to_toml()?).map_err(|source| pfg::Error::Io {
                path: cfg_path.clone(),
                source,
            })?;
            match cfg.task.name {
                TaskName::Pendulum => {
                    let env = Pendulum::new(cfg.task.num_envs);
                    let mut runner = if resume {
                        Runner::resume(&cfg.runner.dir, env)?
                    } else {
                        Runner::new(env, cfg.ppo.clone(), cfg.policy.clone(), cfg.runner.clone())?
                    };
                    runner.train(cfg.task.iterations)?;
                    let curve: Vec<(f64, f64)> = runner
                        .history()
                        .iter()
                        .filter_map(|r| r.mean_return[0].map(|v| (r.env_steps as f64, v)))
                        .collect();
                    let png = cfg.runner.dir.join("learning_curve.png");
                    pfg::plot::line_plot(
                        &png,
                        "mean episode return",
                        "environment steps",
                        "return",
                        &[("return", curve.clone())],
                        None,
                    )?;
                    if let Some((s, r)) = curve.last() {
                        println!("final mean episode return {r:.1} after {s:.0} environment steps");
                    }
                    println!(
                        "log {}, checkpoint {}, curve {}",
                        cfg.runner.dir.join("log.csv").display(),
                        cfg.runner.dir.join("checkpoint.json").display(),
                        png.display()
                    );
                }
            }
            Ok(())
        }
    }
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
