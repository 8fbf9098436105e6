//! PPO on a vectorised Pendulum-v1 (gymnasium's dynamics and reward), the trainer's proof task.
//!
//! ```text
//! cargo run --release --example ppo_pendulum [-- --iterations 120 --seed 1 --out ppo_pendulum.png]
//! ```
//!
//! Prints mean episode return against environment steps and writes the learning curve. The
//! settings are the Pendulum-specific ones below (shorter horizon γ = 0.9, as RL-Zoo uses for
//! Pendulum; 10 epochs × 8 minibatches of 4096-step rollouts; small networks); everything else is
//! the library default.

use pfg::rl::envs::Pendulum;
use pfg::rl::{LrSchedule, PolicyConfig, Ppo, PpoConfig, VecEnv};
use plotters::prelude::*;
use std::time::Instant;

fn arg<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::args()
        .skip_while(|a| a != name)
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn run() -> pfg::Result<()> {
    let iterations: usize = arg("--iterations", 120);
    let seed: u64 = arg("--seed", 1);
    let out: String = arg("--out", "ppo_pendulum.png".to_string());
    let num_envs = 16;
    let mut env = Pendulum::new(num_envs);
    let cfg = PpoConfig {
        gamma: 0.9,
        lambda: 0.95,
        entropy_coef: 0.0,
        epochs: 10,
        minibatches: 8,
        steps_per_env: 256,
        schedule: LrSchedule::Adaptive {
            kl_target: 0.01,
            factor: 1.5,
            min: 1e-5,
            max: 1e-2,
        },
        ..PpoConfig::default()
    };
    let policy = PolicyConfig {
        actor_hidden: vec![64, 64],
        critic_hidden: vec![64, 64],
        init_std: 1.0,
        min_std: 0.05,
        max_std: 5.0,
    };
    let mut ppo = Ppo::new(cfg.clone(), &policy, env.spec(), seed)?;
    let mut obs = env.reset(seed)?;
    let mut curve: Vec<(usize, f64)> = Vec::new();
    let start = Instant::now();
    let mut steps = 0usize;
    let mut reached = None;
    for it in 0..iterations {
        let rollout = ppo.collect(&mut env, &mut obs)?;
        steps += num_envs * cfg.steps_per_env;
        let stats = ppo.update(&rollout)?;
        if rollout.episodes > 0 {
            let ret = rollout.episode_returns[0] as f64;
            curve.push((steps, ret));
            if reached.is_none()
                && curve.len() >= 3
                && curve[curve.len() - 3..].iter().all(|(_, r)| *r >= -250.0)
            {
                reached = Some(steps);
            }
        }
        if it % 5 == 0 || it + 1 == iterations {
            let last = curve.last().map(|c| c.1).unwrap_or(f64::NAN);
            println!(
                "iter {it:>4}  steps {steps:>8}  mean return {last:>9.1}  std {:.3}  lr {:.2e}  kl {:.4}  value loss {:.3}  {:.1} s",
                stats.std,
                stats.learning_rate,
                stats.kl,
                stats.value,
                start.elapsed().as_secs_f64()
            );
        }
    }
    match reached {
        Some(s) => println!(
            "mean episode return >= -250 (three reports in a row) after {s} environment steps"
        ),
        None => println!("mean episode return did not reach -250 within {steps} steps"),
    }

    let text = pfg::plot::has_font();
    let root = BitMapBackend::new(&out, (720, 420)).into_drawing_area();
    let e = |x: String| pfg::Error::InvalidArgument {
        what: "plot".into(),
        message: x,
    };
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let mut b = ChartBuilder::on(&root);
    b.margin(20)
        .x_label_area_size(if text { 40 } else { 10 })
        .y_label_area_size(if text { 60 } else { 10 });
    if text {
        b.caption("PPO on Pendulum-v1", ("sans-serif", 20));
    }
    let mut chart = b
        .build_cartesian_2d(0..steps.max(1), -1700.0..0.0)
        .map_err(|x| e(x.to_string()))?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("environment steps")
            .y_desc("mean episode return");
    } else {
        mesh.disable_x_axis().disable_y_axis();
    }
    mesh.draw().map_err(|x| e(x.to_string()))?;
    chart
        .draw_series(LineSeries::new(curve.iter().copied(), BLUE.stroke_width(2)))
        .map_err(|x| e(x.to_string()))?;
    chart
        .draw_series(LineSeries::new(
            [(0, -250.0), (steps, -250.0)],
            RED.stroke_width(1),
        ))
        .map_err(|x| e(x.to_string()))?;
    root.present().map_err(|x| e(x.to_string()))?;
    println!("wrote {out}");
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
