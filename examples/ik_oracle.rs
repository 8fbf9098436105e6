//! The pose-tracking floor of the simulator: how close the EE gets to the evaluation's targets
//! when the arm is commanded straight to Algorithm 1's IK solution and the legs hold the stand.
//!
//! ```text
//! cargo run --release --example ik_oracle [-- --targets 5000 --arm-kp 40 --arm-kd 1 --no-compensation]
//! ```
//!
//! Same targets as `pfg eval` (FK of uniform random Z1 configurations on the nominal trunk, seed
//! 2024), same trajectory (2 s) and hold (1 s). Each control step the arm's joint targets are
//! the env's warm-started `^{ideal}q` where FS = 1 (else the last feasible one); no policy is
//! involved. What remains is PD tracking under gravity and the trunk's sway, plus the targets
//! that no configuration reaches without collisions. A learned policy's errors are best read
//! against these numbers.

mod common;
use common::main_with;

use pfg::math::{NnReal, Real};
use pfg::rl::VecEnv;
use pfg::task::{LocoManip, LocoManipConfig, eval};

/// Command-line options (`--help` lists them).
#[derive(clap::Parser)]
struct Args {
    /// Evaluation targets.
    #[arg(long, default_value_t = 5000)]
    targets: usize,
    /// Parallel envs.
    #[arg(long, default_value_t = 128)]
    num_envs: usize,
    /// Arm Kp (default: the simulator's).
    #[arg(long)]
    arm_kp: Option<Real>,
    /// Arm Kd (default: the simulator's).
    #[arg(long)]
    arm_kd: Option<Real>,
    /// Turn the arm's gravity compensation off.
    #[arg(long)]
    no_compensation: bool,
}

fn run() -> pfg::Result<()> {
    let args = <Args as clap::Parser>::parse();
    let n_targets: usize = args.targets;
    let num_envs: usize = args.num_envs;
    let mut cfg = LocoManipConfig {
        // As in `pfg eval`: no time-outs, so only falls end an env's round.
        episode_length_s: 1e6,
        ..LocoManipConfig::default()
    };
    if let Some(kp) = args.arm_kp {
        cfg.sim.sim.pd.arm.kp = kp;
    }
    if let Some(kd) = args.arm_kd {
        cfg.sim.sim.pd.arm.kd = kd;
    }
    cfg.sim.sim.pd.arm_gravity_compensation = !args.no_compensation;
    let options = eval::EvalOptions {
        targets: n_targets,
        ..Default::default()
    };
    let mut env = LocoManip::new(cfg.clone(), num_envs)?;
    let cdt = env.sim().options().sim.control_dt();
    env.reset(options.seed)?;
    let targets = eval::pose_targets(
        env.arm_feasibility(),
        &env.sim().nominal_state().trunk_pose,
        &options,
    );
    let steps = options.pose_round_steps(cdt);
    let arm = env.sim().robot().arm_joint_indices();
    let q_nom = env.q_nominal().to_vec();
    let scale = cfg.arm_action_scale;
    let na = env.spec().actions;
    let mut last_ok: Vec<Vec<Real>> = (0..num_envs)
        .map(|_| arm.iter().map(|&j| q_nom[j]).collect())
        .collect();
    let (mut pos, mut rot, mut start_pos) = (Vec::new(), Vec::new(), Vec::new());
    let (mut falls, mut feasible, mut counted, mut final_ok) = (0, 0, 0, 0);
    let bar = indicatif::ProgressBar::new(targets.len() as u64);
    for chunk in targets.chunks(num_envs) {
        bar.inc(chunk.len() as u64);
        eval::start_pose_round(&mut env, chunk, &options);
        for (i, t) in chunk.iter().enumerate() {
            start_pos.push(eval::ee_errors(env.sim().readout(i), t).0);
        }
        let mut fell = vec![false; num_envs];
        env.observations()?;
        for _ in 0..steps {
            let mut actions = vec![0.0 as NnReal; num_envs * na];
            for i in 0..num_envs {
                let (_, ok) = env.ee_target(i);
                if i < chunk.len() {
                    counted += 1;
                    feasible += ok as usize;
                }
                if ok {
                    last_ok[i] = env.q_ideal(i).to_vec();
                }
                for (k, &j) in arm.iter().enumerate() {
                    actions[i * na + j] = ((last_ok[i][k] - q_nom[j]) / scale) as NnReal;
                }
            }
            let step = env.step(&actions)?;
            for i in 0..num_envs {
                if step.terminated[i] || step.truncated[i] {
                    fell[i] = true;
                    last_ok[i] = arm.iter().map(|&j| q_nom[j]).collect();
                }
            }
        }
        for (i, t) in chunk.iter().enumerate() {
            final_ok += env.ee_target(i).1 as usize;
            if fell[i] {
                falls += 1;
                pos.push(Real::INFINITY);
                rot.push(Real::INFINITY);
            } else {
                let (p, r) = eval::ee_errors(env.sim().readout(i), t);
                pos.push(p);
                rot.push(r);
            }
        }
    }
    bar.finish_and_clear();
    let standing: Vec<Real> = pos.iter().copied().filter(|p| p.is_finite()).collect();
    println!(
        "  standing: {} targets, position median {:.3} m, within 5 cm {:.0} %; final FS {:.0} %",
        standing.len(),
        eval::percentile(&standing, 50.0),
        100.0 * standing.iter().filter(|p| **p < 0.05).count() as Real
            / standing.len().max(1) as Real,
        100.0 * final_ok as Real / pos.len().max(1) as Real
    );
    let closer = pos.iter().zip(&start_pos).filter(|(a, b)| a < b).count();
    println!(
        "IK oracle (arm Kp {}, Kd {}, gravity compensation {}), {} targets: FS rate {:.3}, position p60 {:.3} m (start {:.3}), \
         rotation p60 {:.3} rad, position closer {:.0} %, within 5 cm {:.0} %, falls {falls}",
        cfg.sim.sim.pd.arm.kp,
        cfg.sim.sim.pd.arm.kd,
        if cfg.sim.sim.pd.arm_gravity_compensation {
            "on"
        } else {
            "off"
        },
        pos.len(),
        feasible as Real / counted.max(1) as Real,
        eval::percentile(&pos, 60.0),
        eval::percentile(&start_pos, 60.0),
        eval::percentile(&rot, 60.0),
        100.0 * closer as Real / pos.len().max(1) as Real,
        100.0 * pos.iter().filter(|p| **p < 0.05).count() as Real / pos.len().max(1) as Real,
    );
    Ok(())
}

fn main() {
    main_with(run);
}
