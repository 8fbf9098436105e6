//! Where a run's velocity-tracking errors come from: the paper's velocity protocol (commands
//! uniform in ±1.3 on vx, vy, ω_z, each 3 s, the last 1.5 s measured, the arm holding its pose)
//! on a trained run, with each command's yaw-rate error split into its **bias** (|mean ω_z −
//! c_ωz| over the measured steps: the rate the policy settles at is off) and its **wobble**
//! (mean |ω_z − mean ω_z|: the gait rocks the trunk about z), and the same for the planar linear
//! velocity, binned by the command's |c_ωz| and planar speed.
//!
//! ```text
//! cargo run --release --example velocity_breakdown -- --run results/unified_symmetric_early [--commands 200]
//! ```
//!
//! AVTE (the mean of |ω_z − c_ωz|) is at least the bias and at most bias + wobble; the table says
//! which of the two a change to training has to remove.
//!
//! Then the same for the trunk while the arm reaches (the pose protocol's first `--targets`
//! targets under the zero velocity command): the mean |ω_z| over each round and the trunk's net
//! yaw turn [rad] at its end, against the final EE position error (the targets live in the
//! body-projected frame, which turns with the trunk) — how much the trunk turns while the arm
//! reaches, which the yaw-rate term charges for.

mod common;

use clap::Parser;
use pfg::math::Real;
use pfg::rl::{DeployedPolicy, VecEnv};
use pfg::task::eval::{
    EvalOptions, ee_errors, pose_targets, run_round, start_pose_round, velocity_commands,
};
use pfg::task::{HOLD_FOREVER, VelocityCommand};

#[derive(Parser, Debug)]
#[command(about = "Splits a run's velocity-tracking errors into bias and wobble")]
struct Args {
    /// The run folder (config.toml + checkpoint).
    #[arg(long)]
    run: std::path::PathBuf,
    /// Velocity commands (the paper: 1000).
    #[arg(long, default_value_t = 200)]
    commands: usize,
    /// Parallel envs.
    #[arg(long, default_value_t = 200)]
    num_envs: usize,
    /// Seed of the commands and targets.
    #[arg(long, default_value_t = 2024)]
    seed: u64,
    /// Pose targets of the reaching section (0: skip it).
    #[arg(long, default_value_t = 400)]
    targets: usize,
}

/// One command's measured figures.
#[derive(Clone, Copy, Debug, Default)]
struct CommandFigures {
    command: VelocityCommand,
    /// mean |ω_z − c| [rad/s] (what AVTE averages).
    yaw_error: Real,
    /// |mean ω_z − c| [rad/s].
    yaw_bias: Real,
    /// mean |ω_z − mean ω_z| [rad/s].
    yaw_wobble: Real,
    /// mean ‖v − c‖ [m/s] (what LVTE averages).
    lin_error: Real,
    /// ‖mean v − c‖ [m/s].
    lin_bias: Real,
}

fn mean(xs: &[Real]) -> Real {
    xs.iter().sum::<Real>() / xs.len().max(1) as Real
}

fn run() -> pfg::Result<()> {
    let args = Args::parse();
    let options = EvalOptions {
        commands: args.commands,
        targets: args.targets.max(1),
        seed: args.seed,
        ..EvalOptions::default()
    };
    let (_, mut env, saved) =
        pfg::workflow::load_for_evaluation(&args.run, &options, args.num_envs)?;
    let n = env.spec().num_envs;
    let mut policy = DeployedPolicy::new(&saved.ppo, n, env.spec().actor_obs);
    let cdt = env.sim().options().sim.control_dt();
    let steps = (options.command_s / cdt).round() as usize;
    let measure_from = steps.saturating_sub((options.measure_s / cdt).round() as usize);
    // The evaluation's own commands (`pfg eval --seed` draws the same set).
    let commands = velocity_commands(&options);
    env.reset(args.seed.wrapping_add(1))?;
    let mut figures = Vec::new();
    let mut falls = 0;
    for chunk in commands.chunks(n) {
        for i in 0..n {
            env.set_command(i, chunk.get(i).copied().unwrap_or_default(), HOLD_FOREVER);
            env.hold_ee(i, HOLD_FOREVER);
        }
        // Per env: the measured (ω_z, v_x, v_y) samples.
        let mut samples: Vec<Vec<(Real, Real, Real)>> = vec![Vec::new(); chunk.len()];
        let fell = run_round(&mut env, &mut policy, steps, |e, s| {
            if s < measure_from {
                return;
            }
            for (i, v) in samples.iter_mut().enumerate() {
                let r = e.sim().readout(i);
                v.push((
                    r.trunk_ang_vel_body.z,
                    r.trunk_lin_vel_body.x,
                    r.trunk_lin_vel_body.y,
                ));
            }
        })?;
        for (i, s) in samples.iter().enumerate() {
            if fell[i] {
                falls += 1;
                continue;
            }
            let cmd = chunk[i];
            let wz: Vec<Real> = s.iter().map(|x| x.0).collect();
            let mw = mean(&wz);
            let (mvx, mvy) = (
                mean(&s.iter().map(|x| x.1).collect::<Vec<_>>()),
                mean(&s.iter().map(|x| x.2).collect::<Vec<_>>()),
            );
            figures.push(CommandFigures {
                command: cmd,
                yaw_error: mean(&wz.iter().map(|w| (w - cmd.wz).abs()).collect::<Vec<_>>()),
                yaw_bias: (mw - cmd.wz).abs(),
                yaw_wobble: mean(&wz.iter().map(|w| (w - mw).abs()).collect::<Vec<_>>()),
                lin_error: mean(
                    &s.iter()
                        .map(|x| ((x.1 - cmd.vx).powi(2) + (x.2 - cmd.vy).powi(2)).sqrt())
                        .collect::<Vec<_>>(),
                ),
                lin_bias: ((mvx - cmd.vx).powi(2) + (mvy - cmd.vy).powi(2)).sqrt(),
            });
        }
    }
    let row = |label: &str, f: &[&CommandFigures]| {
        let m = |g: fn(&CommandFigures) -> Real| mean(&f.iter().map(|x| g(x)).collect::<Vec<_>>());
        println!(
            "| {label} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            f.len(),
            m(|x| x.yaw_error),
            m(|x| x.yaw_bias),
            m(|x| x.yaw_wobble),
            m(|x| x.lin_error),
            m(|x| x.lin_bias),
        );
    };
    println!(
        "{} commands, {falls} fell; run {}",
        commands.len(),
        args.run.display()
    );
    println!("| commands | n | AVTE | yaw bias | yaw wobble | LVTE | lin. bias |");
    println!("|---|---|---|---|---|---|---|");
    row("all", &figures.iter().collect::<Vec<_>>());
    for (lo, hi) in [(0.0, 0.4), (0.4, 0.8), (0.8, 1.3)] {
        let f: Vec<&CommandFigures> = figures
            .iter()
            .filter(|x| (lo..hi).contains(&x.command.wz.abs()))
            .collect();
        row(&format!("|c_ωz| in [{lo}, {hi})"), &f);
    }
    for (lo, hi) in [(0.0, 0.8), (0.8, 1.4), (1.4, 1.9)] {
        let f: Vec<&CommandFigures> = figures
            .iter()
            .filter(|x| (lo..hi).contains(&x.command.vx.hypot(x.command.vy)))
            .collect();
        row(&format!("|c_v| in [{lo}, {hi})"), &f);
    }
    if args.targets > 0 {
        reaching(&mut env, &mut policy, &options)?;
    }
    Ok(())
}

/// The trunk's yaw while the arm reaches: per target round the mean |ω_z| and the net yaw turn.
fn reaching(
    env: &mut pfg::task::LocoManip,
    policy: &mut DeployedPolicy,
    options: &EvalOptions,
) -> pfg::Result<()> {
    let n = env.spec().num_envs;
    let cdt = env.sim().options().sim.control_dt();
    env.reset(options.seed)?;
    let nominal = env.sim().nominal_state().trunk_pose;
    let targets = pose_targets(env.arm_feasibility(), &nominal, options);
    let steps = options.pose_round_steps(cdt);
    // Per target: (mean |ω_z|, |net yaw turn|, final position error).
    let mut rows: Vec<(Real, Real, Real)> = Vec::new();
    let mut falls = 0;
    for chunk in targets.chunks(n) {
        start_pose_round(env, chunk, options);
        let yaw0: Vec<Real> = (0..chunk.len())
            .map(|i| env.sim().readout(i).trunk_pose.rotation.euler_angles().2)
            .collect();
        let mut abs_wz = vec![0.0; chunk.len()];
        let fell = run_round(env, policy, steps, |e, _| {
            for (i, a) in abs_wz.iter_mut().enumerate() {
                *a += e.sim().readout(i).trunk_ang_vel_body.z.abs() / steps as Real;
            }
        })?;
        for (i, t) in chunk.iter().enumerate() {
            if fell[i] {
                falls += 1;
                continue;
            }
            let r = env.sim().readout(i);
            let turn = r.trunk_pose.rotation.euler_angles().2 - yaw0[i];
            let turn = (turn + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
                - std::f64::consts::PI;
            let err = ee_errors(r, t).0;
            rows.push((abs_wz[i], turn.abs(), err));
        }
    }
    let m = |f: fn(&(Real, Real, Real)) -> Real, sel: &[&(Real, Real, Real)]| {
        mean(&sel.iter().map(|x| f(x)).collect::<Vec<_>>())
    };
    println!();
    println!(
        "{} targets, {falls} fell: the trunk while the arm reaches",
        targets.len()
    );
    println!("| targets | n | mean abs(ω_z) [rad/s] | net yaw turn [rad] | final pos. error [m] |");
    println!("|---|---|---|---|---|");
    let mut sorted: Vec<&(Real, Real, Real)> = rows.iter().collect();
    sorted.sort_by(|a, b| a.1.total_cmp(&b.1));
    let half = sorted.len() / 2;
    for (label, sel) in [
        ("all", &sorted[..]),
        ("the half that turned less", &sorted[..half]),
        ("the half that turned more", &sorted[half..]),
    ] {
        println!(
            "| {label} | {} | {:.3} | {:.3} | {:.3} |",
            sel.len(),
            m(|x| x.0, sel),
            m(|x| x.1, sel),
            m(|x| x.2, sel)
        );
    }
    Ok(())
}

fn main() {
    common::main_with(run);
}
