//! The paper's evaluation (Sec. IV): target pose tracking at the 60th percentile over random
//! FK targets, velocity tracking errors over random commands, and the workspace map of tracking
//! accuracy (Fig. 6). Fixed seeds; results as JSON and as a markdown table.

use super::commands::HOLD_FOREVER;
use super::config::LocoManipConfig;
use super::env::LocoManip;
use super::planner::proj_frame;
use super::rewards::VelocityCommand;
use crate::error::Result;
use crate::kinematics::so3;
use crate::math::{NnReal, Pose, Real};
use crate::rl::{DeployedPolicy, VecEnv};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Seed salts of the evaluation's draws (`options.seed ^ salt`): the pose targets and the
/// velocity commands come from streams of their own.
const POSE_TARGET_SALT: u64 = 0x7a11;
const VELOCITY_COMMAND_SALT: u64 = 0x7e10;

/// What the evaluation runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalOptions {
    /// Target poses (paper: 5000), FK of uniform random arm configurations placed on the
    /// nominal trunk.
    pub targets: usize,
    /// Velocity commands (paper: 1000), uniform in `±command_range` on vx, vy, ω_z.
    pub commands: usize,
    /// Command range (paper: 1.3 m/s and rad/s).
    pub command_range: Real,
    /// Trajectory time to each target \[s\] (default 2).
    pub target_duration_s: Real,
    /// Time held at the target before measuring \[s\] (default 1).
    pub target_hold_s: Real,
    /// Time each command is run \[s\] (default 3).
    pub command_s: Real,
    /// Final part of that time over which the errors are averaged \[s\] (default 1.5).
    pub measure_s: Real,
    /// Seed of the env and of the draws (default 2024).
    pub seed: u64,
    /// What the robot meets during the evaluation (default [`EvalProtocol::Randomized`], the
    /// training conditions; reports written before this field were of that protocol).
    pub protocol: EvalProtocol,
}

/// The conditions an evaluation runs under. The paper does not say which it used.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EvalProtocol {
    /// The training conditions as configured: domain randomisation of masses, friction and motor
    /// strength, random pushes and EE/trunk wrenches, observation noise and latency (the run's
    /// `env` settings, of which only the episode length and the command resampling change).
    #[default]
    Randomized,
    /// The nominal robot: no domain randomisation, no pushes or wrenches, no observation noise,
    /// no latency (the reset noise of the initial state stays, so rounds still differ).
    Nominal,
}

impl EvalProtocol {
    /// The protocol's name as written in reports and file names (`randomized`, `nominal`).
    pub fn name(self) -> &'static str {
        match self {
            EvalProtocol::Randomized => "randomized",
            EvalProtocol::Nominal => "nominal",
        }
    }

    /// The task configuration an evaluation of a run trained with `cfg` runs: no time-outs, no
    /// command resampling inside a round ([`eval_env_config`]), and under
    /// [`EvalProtocol::Nominal`] no randomisation, perturbations, noise or latency.
    pub fn env_config(self, cfg: &LocoManipConfig) -> LocoManipConfig {
        let mut e = eval_env_config(cfg);
        if self == EvalProtocol::Nominal {
            e.sim.randomization.enabled = false;
            e.sim.perturbation.enabled = false;
            e.noise.enabled = false;
            e.latency_steps = [0, 0];
        }
        e
    }
}

impl std::str::FromStr for EvalProtocol {
    type Err = crate::error::Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "randomized" => Ok(EvalProtocol::Randomized),
            "nominal" => Ok(EvalProtocol::Nominal),
            other => Err(crate::error::Error::InvalidArgument {
                what: "evaluation protocol".into(),
                message: format!("`{other}` is not one of `randomized`, `nominal`"),
            }),
        }
    }
}

impl EvalOptions {
    /// The paper's protocol as this library runs it: 5000 targets, 1000 commands, seed 2024,
    /// the default timings, under the training conditions (the defaults).
    pub fn is_paper_protocol(&self) -> bool {
        *self == EvalOptions::default()
    }

    /// The stem of this evaluation's report files: `eval` for the paper's protocol
    /// ([`EvalOptions::is_paper_protocol`]), else
    /// `eval_<protocol>_<targets>t_<commands>c_seed<seed>` (with `_custom` when a timing or the
    /// command range differs from the default too), so a look with another protocol never
    /// replaces the paper-protocol files.
    pub fn file_stem(&self) -> String {
        if self.is_paper_protocol() {
            return "eval".into();
        }
        let d = EvalOptions::default();
        let custom = self.command_range != d.command_range
            || self.target_duration_s != d.target_duration_s
            || self.target_hold_s != d.target_hold_s
            || self.command_s != d.command_s
            || self.measure_s != d.measure_s;
        format!(
            "eval_{}_{}t_{}c_seed{}{}",
            self.protocol.name(),
            self.targets,
            self.commands,
            self.seed,
            if custom { "_custom" } else { "" }
        )
    }

    /// Refuses options that cannot give a result, before any work: zero targets or commands,
    /// a non-finite or non-positive duration or command range, a measuring window longer than
    /// the command ([`EvalOptions::validate_pose`] and [`EvalOptions::validate_velocity`]).
    pub fn validate(&self) -> Result<()> {
        self.validate_pose()?;
        self.validate_velocity()
    }

    /// The pose-tracking part of [`EvalOptions::validate`]: at least one target, finite
    /// positive trajectory time, finite non-negative hold.
    pub fn validate_pose(&self) -> Result<()> {
        if self.targets == 0 {
            return invalid_options(
                "targets = 0: the pose-tracking evaluation needs at least one target".into(),
            );
        }
        positive("target_duration_s", self.target_duration_s)?;
        if !(self.target_hold_s.is_finite() && self.target_hold_s >= 0.0) {
            return invalid_options(format!(
                "target_hold_s = {}: must be finite and non-negative",
                self.target_hold_s
            ));
        }
        Ok(())
    }

    /// The velocity-tracking part of [`EvalOptions::validate`]: at least one command, a finite
    /// non-negative range (0: standing commands only), finite positive times, the measuring
    /// window within the command's time.
    pub fn validate_velocity(&self) -> Result<()> {
        if self.commands == 0 {
            return invalid_options(
                "commands = 0: the velocity-tracking evaluation needs at least one command".into(),
            );
        }
        if !(self.command_range.is_finite() && self.command_range >= 0.0) {
            return invalid_options(format!(
                "command_range = {}: must be finite and non-negative",
                self.command_range
            ));
        }
        positive("command_s", self.command_s)?;
        positive("measure_s", self.measure_s)?;
        if self.measure_s > self.command_s {
            return invalid_options(format!(
                "measure_s = {} is longer than command_s = {}",
                self.measure_s, self.command_s
            ));
        }
        Ok(())
    }

    /// Control steps of one pose-tracking round: trajectory plus hold, at control period `cdt`.
    pub fn pose_round_steps(&self, cdt: Real) -> usize {
        ((self.target_duration_s + self.target_hold_s) / cdt).round() as usize
    }
}

fn invalid_options(message: String) -> Result<()> {
    Err(crate::error::Error::InvalidArgument {
        what: "evaluation options".into(),
        message,
    })
}

fn positive(name: &str, v: Real) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        invalid_options(format!("{name} = {v}: must be finite and positive"))
    }
}

/// The task configuration the evaluation runs `cfg` with under [`EvalProtocol::Randomized`]:
/// no time-outs (only falls end an env's round) and no command resampling inside a round;
/// everything else (randomisation, perturbations, noise, latency) as trained.
pub fn eval_env_config(cfg: &LocoManipConfig) -> LocoManipConfig {
    let mut e = cfg.clone();
    e.episode_length_s = 1e6;
    e.commands.resample_s = HOLD_FOREVER;
    e
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            targets: 5000,
            commands: 1000,
            command_range: 1.3,
            target_duration_s: 2.0,
            target_hold_s: 1.0,
            command_s: 3.0,
            measure_s: 1.5,
            seed: 2024,
            protocol: EvalProtocol::Randomized,
        }
    }
}

/// One target of the pose-tracking evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetResult {
    /// Target position in the nominal trunk frame \[m\].
    pub position_body: [Real; 3],
    /// Final position error \[m\] (infinite if the robot fell).
    #[serde(with = "crate::json_real")]
    pub position_error: Real,
    /// Final rotation error (SO(3) geodesic) \[rad\] (infinite if the robot fell).
    #[serde(with = "crate::json_real")]
    pub rotation_error: Real,
    /// Position error when the trajectory to this target started \[m\]: what an arm that
    /// stayed put would score.
    #[serde(with = "crate::json_real")]
    pub start_position_error: Real,
    /// Rotation error when the trajectory started \[rad\].
    #[serde(with = "crate::json_real")]
    pub start_rotation_error: Real,
}

/// Pose-tracking summary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseTracking {
    /// Targets evaluated.
    pub targets: usize,
    /// 60th-percentile position error \[m\].
    #[serde(with = "crate::json_real")]
    pub position_p60: Real,
    /// 60th-percentile rotation error \[rad\].
    #[serde(with = "crate::json_real")]
    pub rotation_p60: Real,
    /// 60th-percentile position error at the trajectories' starts \[m\] (the arm-stays-put
    /// baseline).
    #[serde(with = "crate::json_real")]
    pub start_position_p60: Real,
    /// 60th-percentile rotation error at the starts \[rad\].
    #[serde(with = "crate::json_real")]
    pub start_rotation_p60: Real,
    /// Fraction of targets whose final position error is below the start error (a fall counts
    /// as not closer).
    #[serde(with = "crate::json_real")]
    pub position_closer_fraction: Real,
    /// Fraction of targets whose final rotation error is below the start error.
    #[serde(with = "crate::json_real")]
    pub rotation_closer_fraction: Real,
    /// Fraction of control steps with FS = 1 for the current target.
    #[serde(with = "crate::json_real")]
    pub ik_solution_rate: Real,
    /// Episodes that ended (falls) during a target.
    pub falls: usize,
    /// Every target.
    pub samples: Vec<TargetResult>,
}

/// One step's velocity-tracking errors of a readout against a command: the planar linear error
/// `‖(v_x − c_x, v_y − c_y)‖` \[m/s\] and the yaw-rate error `|ω_z − c_ωz|` \[rad/s\], body frame
/// (LVTE and AVTE average them over a command's measured steps).
pub fn velocity_errors(r: &crate::sim::Readout, command: &VelocityCommand) -> (Real, Real) {
    let v = r.trunk_lin_vel_body;
    let linear = ((v.x - command.vx).powi(2) + (v.y - command.vy).powi(2)).sqrt();
    let angular = (r.trunk_ang_vel_body.z - command.wz).abs();
    (linear, angular)
}

/// Velocity-tracking summary (LVTE, AVTE: mean ± std over commands).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VelocityTracking {
    /// Commands evaluated (falls excluded from the errors).
    pub commands: usize,
    /// Mean linear velocity tracking error ‖v_xy − v_cmd‖ [m/s].
    #[serde(with = "crate::json_real")]
    pub lvte_mean: Real,
    /// Its standard deviation.
    #[serde(with = "crate::json_real")]
    pub lvte_std: Real,
    /// Mean angular velocity tracking error |ω_z − ω_cmd| [rad/s].
    #[serde(with = "crate::json_real")]
    pub avte_mean: Real,
    /// Its standard deviation.
    #[serde(with = "crate::json_real")]
    pub avte_std: Real,
    /// Mean linear-velocity reward term value `exp(−‖e‖/σ)` over the measured steps.
    #[serde(with = "crate::json_real")]
    pub velocity_reward: Real,
    /// Commands during which the robot fell.
    pub falls: usize,
}

/// Both evaluations of one policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Name (method or run).
    pub name: String,
    /// Iterations the policy was trained.
    pub iterations: usize,
    /// Environment steps it was trained.
    pub env_steps: usize,
    /// Parallel envs the evaluation ran on (its results depend on it: each env meets its
    /// targets in turn); 0 in reports written before this field.
    #[serde(default)]
    pub eval_envs: usize,
    /// Target pose tracking.
    pub pose: PoseTracking,
    /// Velocity tracking.
    pub velocity: VelocityTracking,
    /// The options used.
    pub options: EvalOptions,
}

/// The 60th percentile by nearest rank (infinite values count as the largest).
pub fn percentile(values: &[Real], p: Real) -> Real {
    if values.is_empty() {
        return Real::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(|a, b| a.total_cmp(b));
    let k = ((p / 100.0) * v.len() as Real).ceil() as usize;
    v[k.saturating_sub(1).min(v.len() - 1)]
}

fn mean_std(v: &[Real]) -> (Real, Real) {
    if v.is_empty() {
        return (Real::NAN, Real::NAN);
    }
    let m = v.iter().sum::<Real>() / v.len() as Real;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<Real>() / v.len() as Real;
    (m, var.sqrt())
}

/// Position \[m\] and geodesic rotation \[rad\] errors of the EE against a target given in
/// the current {Proj} frame.
pub fn ee_errors(r: &crate::sim::Readout, target_proj: &Pose) -> (Real, Real) {
    let world = proj_frame(&r.trunk_pose) * target_proj;
    (
        (world.translation.vector - r.ee_pose.translation.vector).norm(),
        so3::geodesic_distance(&world.rotation, &r.ee_pose.rotation),
    )
}

/// Runs `steps` control steps of `policy` in `env`, calling `each_step(env, step)` after each;
/// returns which envs ended (fell or diverged) during the round.
pub fn run_round(
    env: &mut LocoManip,
    policy: &mut DeployedPolicy,
    steps: usize,
    mut each_step: impl FnMut(&LocoManip, usize),
) -> Result<Vec<bool>> {
    let n = env.spec().num_envs;
    let mut fell = vec![false; n];
    let mut obs = env.observations()?;
    for s in 0..steps {
        let a: Vec<NnReal> = policy.act(&obs.actor)?;
        let step = env.step(&a)?;
        let ended: Vec<usize> = (0..n)
            .filter(|&i| step.terminated[i] || step.truncated[i])
            .collect();
        for &i in &ended {
            fell[i] = true;
        }
        policy.reset_envs(&ended);
        each_step(env, s);
        obs = step.obs;
    }
    Ok(fell)
}

/// The pose-tracking targets in {Proj}: FK of `options.targets` uniform random configurations
/// of `fs`'s arm chain (within its joint limits) placed on the `nominal` trunk, drawn from
/// `options.seed`.
pub fn pose_targets(
    fs: &crate::kinematics::ArmFeasibility,
    nominal: &Pose,
    options: &EvalOptions,
) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed ^ POSE_TARGET_SALT);
    let (chain, mount) = (fs.chain(), *fs.mount());
    let proj_trunk = proj_frame(nominal).inverse() * nominal;
    (0..options.targets)
        .map(|_| {
            let q = chain.sample_uniform(&mut rng);
            proj_trunk * mount * chain.forward_unchecked(&q)
        })
        .collect()
}

/// Starts one round of the pose-tracking evaluation: every env gets the zero velocity command
/// and env `i` the trajectory to `chunk[i]` (`target_duration_s`, then held); envs beyond the
/// chunk hold their EE pose.
pub fn start_pose_round(env: &mut LocoManip, chunk: &[Pose], options: &EvalOptions) {
    for i in 0..env.spec().num_envs {
        env.set_command(i, VelocityCommand::default(), HOLD_FOREVER);
        match chunk.get(i) {
            Some(t) => env.set_ee_goal(i, *t, options.target_duration_s, HOLD_FOREVER),
            None => env.hold_ee(i, HOLD_FOREVER),
        }
    }
}

/// Target pose tracking: for each target (in {Proj}, FK of a random arm configuration on the
/// nominal trunk), zero velocity command, a `target_duration_s` trajectory and `target_hold_s`
/// hold; the errors are measured at the end.
pub fn evaluate_pose_tracking(
    env: &mut LocoManip,
    policy: &mut DeployedPolicy,
    options: &EvalOptions,
) -> Result<PoseTracking> {
    options.validate_pose()?;
    let n = env.spec().num_envs;
    let cdt = env.sim().options().sim.control_dt();
    env.reset(options.seed)?;
    let nominal = env.sim().nominal_state().trunk_pose;
    let proj_trunk = proj_frame(&nominal).inverse() * nominal;
    let targets = pose_targets(env.arm_feasibility(), &nominal, options);
    let steps = options.pose_round_steps(cdt);
    let mut samples = Vec::with_capacity(targets.len());
    let (mut feasible, mut counted, mut falls) = (0usize, 0usize, 0usize);
    for chunk in targets.chunks(n) {
        start_pose_round(env, chunk, options);
        let active = chunk.len();
        let start: Vec<(Real, Real)> = chunk
            .iter()
            .enumerate()
            .map(|(i, t)| ee_errors(env.sim().readout(i), t))
            .collect();
        let fell = run_round(env, policy, steps, |e, _| {
            for i in 0..active {
                counted += 1;
                if e.ee_target(i).1 {
                    feasible += 1;
                }
            }
        })?;
        for (i, t) in chunk.iter().enumerate() {
            let p = (proj_trunk.inverse() * t).translation.vector;
            if fell[i] {
                falls += 1;
                samples.push(TargetResult {
                    position_body: [p.x, p.y, p.z],
                    position_error: Real::INFINITY,
                    rotation_error: Real::INFINITY,
                    start_position_error: start[i].0,
                    start_rotation_error: start[i].1,
                });
                continue;
            }
            let (position_error, rotation_error) = ee_errors(env.sim().readout(i), t);
            samples.push(TargetResult {
                position_body: [p.x, p.y, p.z],
                position_error,
                rotation_error,
                start_position_error: start[i].0,
                start_rotation_error: start[i].1,
            });
        }
    }
    let pick = |f: fn(&TargetResult) -> Real| samples.iter().map(f).collect::<Vec<Real>>();
    let fraction = |f: fn(&TargetResult) -> bool| {
        samples.iter().filter(|s| f(s)).count() as Real / samples.len().max(1) as Real
    };
    Ok(PoseTracking {
        targets: samples.len(),
        position_p60: percentile(&pick(|s| s.position_error), 60.0),
        rotation_p60: percentile(&pick(|s| s.rotation_error), 60.0),
        start_position_p60: percentile(&pick(|s| s.start_position_error), 60.0),
        start_rotation_p60: percentile(&pick(|s| s.start_rotation_error), 60.0),
        position_closer_fraction: fraction(|s| s.position_error < s.start_position_error),
        rotation_closer_fraction: fraction(|s| s.rotation_error < s.start_rotation_error),
        ik_solution_rate: feasible as Real / counted.max(1) as Real,
        falls,
        samples,
    })
}

/// The velocity-tracking commands: `options.commands` draws uniform in `±command_range` on vx,
/// vy and ω_z, from `options.seed` (the same set for every run evaluated with the same options).
pub fn velocity_commands(options: &EvalOptions) -> Vec<VelocityCommand> {
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed ^ VELOCITY_COMMAND_SALT);
    let c = options.command_range;
    (0..options.commands)
        .map(|_| VelocityCommand {
            vx: rng.random_range(-c..=c),
            vy: rng.random_range(-c..=c),
            wz: rng.random_range(-c..=c),
        })
        .collect()
}

/// Velocity tracking: each command (uniform in `±command_range` on vx, vy, ω_z) is run for
/// `command_s` with the arm holding its pose; errors are averaged over the last `measure_s`.
pub fn evaluate_velocity_tracking(
    env: &mut LocoManip,
    policy: &mut DeployedPolicy,
    options: &EvalOptions,
) -> Result<VelocityTracking> {
    options.validate_velocity()?;
    let n = env.spec().num_envs;
    let cdt = env.sim().options().sim.control_dt();
    let sigma = env.config().rewards.params.lin_vel_sigma;
    env.reset(options.seed.wrapping_add(1))?;
    let commands = velocity_commands(options);
    let steps = (options.command_s / cdt).round() as usize;
    let measure_from = steps.saturating_sub((options.measure_s / cdt).round() as usize);
    let (mut lin, mut ang, mut rew) = (Vec::new(), Vec::new(), Vec::new());
    let mut falls = 0;
    for chunk in commands.chunks(n) {
        for i in 0..n {
            let cmd = chunk.get(i).copied().unwrap_or_default();
            env.set_command(i, cmd, HOLD_FOREVER);
            env.hold_ee(i, HOLD_FOREVER);
        }
        let active = chunk.len();
        let mut acc = vec![(0.0, 0.0, 0.0, 0usize); active];
        let fell = run_round(env, policy, steps, |e, s| {
            if s < measure_from {
                return;
            }
            for (i, a) in acc.iter_mut().enumerate() {
                let r = e.sim().readout(i);
                let cmd = e.command(i);
                let (el, ea) = velocity_errors(r, &cmd);
                *a = (a.0 + el, a.1 + ea, a.2 + (-el / sigma).exp(), a.3 + 1);
            }
        })?;
        for (i, a) in acc.iter().enumerate() {
            if fell[i] {
                falls += 1;
                continue;
            }
            let k = a.3.max(1) as Real;
            lin.push(a.0 / k);
            ang.push(a.1 / k);
            rew.push(a.2 / k);
        }
    }
    let (lm, ls) = mean_std(&lin);
    let (am, as_) = mean_std(&ang);
    Ok(VelocityTracking {
        commands: commands.len(),
        lvte_mean: lm,
        lvte_std: ls,
        avte_mean: am,
        avte_std: as_,
        velocity_reward: mean_std(&rew).0,
        falls,
    })
}

impl EvalReport {
    /// Evaluates `policy` on `env` (pose tracking, then velocity tracking, with `options`) and
    /// reports it under `name`, with the training budget of `trained` (the run the policy was
    /// loaded from) and the number of envs `env` runs. `env` should be built with
    /// [`EvalProtocol::env_config`] of `options.protocol` (no time-outs, no command resampling,
    /// and the protocol's conditions), as `pfg eval` does. Refuses invalid options
    /// ([`EvalOptions::validate`]) before any step.
    pub fn measure(
        name: &str,
        env: &mut LocoManip,
        policy: &mut DeployedPolicy,
        trained: &crate::rl::SavedRun,
        options: &EvalOptions,
    ) -> Result<EvalReport> {
        options.validate()?;
        let pose = evaluate_pose_tracking(env, policy, options)?;
        let velocity = evaluate_velocity_tracking(env, policy, options)?;
        Ok(EvalReport {
            name: name.to_string(),
            iterations: trained.iteration,
            env_steps: trained.env_steps,
            eval_envs: env.spec().num_envs,
            pose,
            velocity,
            options: options.clone(),
        })
    }

    /// A markdown table of reports (the paper's Table III columns).
    pub fn markdown_table(reports: &[EvalReport]) -> String {
        let mut s = String::from(
            "| method | iterations | env steps | IK solution rate | pos. error p60 [m] (at start) | rot. error p60 [rad] (at start) | pos. / rot. closer | falls (pose) | LVTE [m/s] | AVTE [rad/s] | falls (vel.) |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
        );
        for r in reports {
            s.push_str(&format!(
                "| {} | {} | {} | {:.3} | {:.3} ({:.3}) | {:.3} ({:.3}) | {:.0} % / {:.0} % | {}/{} | {:.3} ± {:.3} | {:.3} ± {:.3} | {}/{} |\n",
                r.name,
                r.iterations,
                r.env_steps,
                r.pose.ik_solution_rate,
                r.pose.position_p60,
                r.pose.start_position_p60,
                r.pose.rotation_p60,
                r.pose.start_rotation_p60,
                100.0 * r.pose.position_closer_fraction,
                100.0 * r.pose.rotation_closer_fraction,
                r.pose.falls,
                r.pose.targets,
                r.velocity.lvte_mean,
                r.velocity.lvte_std,
                r.velocity.avte_mean,
                r.velocity.avte_std,
                r.velocity.falls,
                r.velocity.commands
            ));
        }
        s
    }

    /// The workspace map (Fig. 6): target positions in the trunk's x–z plane coloured by the
    /// final position error (0 → `vmax` m).
    pub fn workspace_map(&self, path: &std::path::Path, vmax: Real) -> Result<()> {
        let pts: Vec<(f64, f64, f64)> = self
            .pose
            .samples
            .iter()
            .map(|s| (s.position_body[0], s.position_body[2], s.position_error))
            .collect();
        crate::plot::scatter_map(
            path,
            &format!(
                "{}: EE position error over the targets (blue 0 → red ≥ {vmax} m, black: fell)",
                self.name
            ),
            "target x in the trunk frame [m]",
            "target z [m]",
            &pts,
            vmax,
        )
    }
}
