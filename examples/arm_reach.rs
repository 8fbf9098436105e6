//! How far a trained policy moves each arm joint, against what the targets ask for: the
//! per-joint view behind the pose-tracking numbers of `pfg eval`.
//!
//! ```text
//! cargo run --release --example arm_reach [-- --run results/aac_pfg --targets 256]
//! ```
//!
//! Runs the evaluation's targets (same seed, trajectory and hold as `pfg eval`) with the run's
//! deterministic policy and prints, per arm joint, over the robots that stayed up: the median
//! distance of the final joint angle from the home pose, of Algorithm 1's warm-started solution
//! from the home pose (where FS = 1 at the end), and between the two; then the policy's action
//! standard deviation per dim. A joint that moves far less than its IK solution, with a std that
//! grew during training, is one the policy has not learned to use.

mod common;
use common::main_with;

use pfg::rl::VecEnv;
use pfg::task::{LocoManip, eval};

/// Command-line options (`--help` lists them).
#[derive(clap::Parser)]
struct Args {
    /// The run folder.
    #[arg(long, default_value = "results/aac_pfg")]
    run: String,
    /// Evaluation targets.
    #[arg(long, default_value_t = 256)]
    targets: usize,
    /// Parallel envs.
    #[arg(long, default_value_t = 128)]
    num_envs: usize,
}

fn run() -> pfg::Result<()> {
    let args = <Args as clap::Parser>::parse();
    let dir = std::path::PathBuf::from(args.run.clone());
    let n_targets: usize = args.targets;
    let num_envs: usize = args.num_envs;
    let train = pfg::config::TrainConfig::load(&dir.join("config.toml"), &[])?;
    let cfg = eval::eval_env_config(&train.env);
    let options = eval::EvalOptions {
        targets: n_targets,
        ..Default::default()
    };
    let mut env = LocoManip::new(cfg, num_envs)?;
    let saved = pfg::rl::load_run(&dir, env.spec())?;
    let mut policy = pfg::rl::DeployedPolicy::new(&saved.ppo, num_envs, env.spec().actor_obs);
    let cdt = env.sim().options().sim.control_dt();
    env.reset(options.seed)?;
    let targets = eval::pose_targets(
        env.arm_feasibility(),
        &env.sim().nominal_state().trunk_pose,
        &options,
    );
    let steps = options.pose_round_steps(cdt);
    let arm = env.sim().robot().arm_joint_indices().to_vec();
    let q_home = env.q_nominal().to_vec();
    // Per arm joint: |q − q_home|, |q_ideal − q_home|, |q_ideal − q|.
    let mut moved = vec![Vec::new(); arm.len()];
    let mut asked = vec![Vec::new(); arm.len()];
    let mut gap = vec![Vec::new(); arm.len()];
    let mut falls = 0;
    for chunk in targets.chunks(num_envs) {
        eval::start_pose_round(&mut env, chunk, &options);
        let fell = eval::run_round(&mut env, &mut policy, steps, |_, _| {})?;
        for (i, &fallen) in fell.iter().enumerate().take(chunk.len()) {
            if fallen {
                falls += 1;
                continue;
            }
            let q = &env.sim().readout(i).q;
            let feasible = env.ee_target(i).1;
            for (k, &j) in arm.iter().enumerate() {
                moved[k].push((q[j] - q_home[j]).abs());
                if feasible {
                    asked[k].push((env.q_ideal(i)[k] - q_home[j]).abs());
                    gap[k].push((env.q_ideal(i)[k] - q[j]).abs());
                }
            }
        }
    }
    let std: Vec<f32> = saved.ppo.policy().std()?.to_vec1()?;
    println!(
        "{} targets, {falls} falls, FS = 1 at the end for {} of the others",
        targets.len(),
        asked[0].len()
    );
    println!("joint  |q − q_home|  |q_ideal − q_home|  |q_ideal − q|  action std   (medians, rad)");
    for (k, &j) in arm.iter().enumerate() {
        println!(
            "arm {}  {:>11.3}  {:>18.3}  {:>13.3}  {:>10.2}",
            k + 1,
            eval::percentile(&moved[k], 50.0),
            eval::percentile(&asked[k], 50.0),
            eval::percentile(&gap[k], 50.0),
            std[j]
        );
    }
    let legs: Vec<String> = (0..std.len())
        .filter(|j| !arm.contains(j))
        .map(|j| format!("{:.2}", std[j]))
        .collect();
    println!("leg action std: {}", legs.join(" "));
    Ok(())
}

fn main() {
    main_with(run);
}
