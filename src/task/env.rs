//! The whole-body loco-manipulation task as a [`VecEnv`]: the simulator, the command planner,
//! the feasible-state check (Algorithm 1 IK warm-started every control step for every env), the
//! Table I observations and the Table II rewards.

use super::config::{ArmAction, LocoManipConfig, SoftReward};
use super::observations::{ACTOR_ITEMS, CRITIC_ITEMS, ObsItem, ObsWriter, layout_dim};
use super::planner::{
    EeTrajectory, PlannerOptions, curriculum_level, proj_frame, sample_end_pose, toward_init,
    trunk_origin_in_proj, uniform_in,
};
use super::rewards::{
    RewardContext, Stream, Term, VelocityCommand, builtin_terms, soft_feasibility,
    soft_feasibility_value,
};
use crate::diffsim::SoftFeasibility;
use crate::error::{Error, Result};
use crate::kinematics::{ArmFeasibility, so3};
use crate::math::{NnReal, Pose, Real, Vec3};
use crate::rl::{EnvSpec, Observations, Step, VecEnv};
use crate::sim::{BatchSim, Readout, SimRobot};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::collections::VecDeque;

/// Sensor part of the actor observation (roll/pitch … EE pose), the part latency delays.
const SENSOR_DIM: usize = 2 + 18 + 18 + 6 + 6;

/// Per-env task state.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct EnvTask {
    rng: ChaCha8Rng,
    command: VelocityCommand,
    command_timer: Real,
    trajectory: EeTrajectory,
    trajectory_t: Real,
    hold_s: Real,
    ee_target: Pose,
    q_ideal: Vec<Real>,
    feasible: bool,
    last_actions: [Vec<Real>; 2],
    sensors: VecDeque<Vec<Real>>,
    latency: usize,
    steps: usize,
    term_sums: Vec<Real>,
    feasible_steps: usize,
    /// Warm start and minimiser `q*` of the soft feasibility term (arm joints, chain order).
    #[serde(default)]
    q_soft: Vec<Real>,
    /// `F_soft` at the current state and reference.
    #[serde(default)]
    soft_value: Real,
    /// `∂F_soft/∂(trunk pose)`, trunk frame, `(ω, v)`.
    #[serde(default)]
    soft_lean: [Real; 6],
}

/// The optional observation item: the soft feasibility term's trunk gradient.
const SOFT_LEAN: ObsItem = ObsItem {
    name: "soft_lean",
    dim: 6,
};

/// What one env's step produced.
struct EnvOutcome {
    rewards: [Real; 2],
    terminated: bool,
    truncated: bool,
}

/// The loco-manipulation environment.
pub struct LocoManip {
    cfg: LocoManipConfig,
    spec: EnvSpec,
    sim: BatchSim,
    robot: SimRobot,
    fs: ArmFeasibility,
    terms: Vec<Term>,
    tasks: Vec<EnvTask>,
    q_nominal: Vec<Real>,
    /// `action_scale` per joint (`arm_action_scale` on the arm joints).
    action_scales: Vec<Real>,
    arm: Vec<usize>,
    seed: u64,
    /// Target-distance curriculum level (see [`PlannerOptions::curriculum_iterations`]).
    target_level: Real,
    /// `F_soft` and its minimiser, where a soft feature is on.
    soft: Option<SoftFeasibility>,
    /// Observation layouts: Table I plus the optional items.
    actor_layout: Vec<ObsItem>,
    critic_layout: Vec<ObsItem>,
    /// Wall time per stage of `step`, summed since the last [`LocoManip::take_stage_times`].
    times: StageTimes,
}

/// Wall-clock seconds spent in each stage of [`LocoManip::step`] (all envs together), summed
/// over `steps` control steps: where a control step's time goes.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    /// Control steps summed.
    pub steps: usize,
    /// Actions → PD targets (clip, scale, IK prior).
    pub actuation: f64,
    /// [`BatchSim::step`]: the rapier substeps, PD, readouts, divergence checks.
    pub simulation: f64,
    /// Commands, planner references and `FS` by Algorithm 1 for every env.
    pub planner_fs: f64,
    /// The soft feasibility minimiser (`F_soft`, lean, `q*`; 0 when no soft option is on).
    pub soft: f64,
    /// Reward terms, terminations and time-outs.
    pub rewards: f64,
    /// Final critic observations, episode statistics and resets of the envs that ended.
    pub resets: f64,
    /// Actor and critic observations (noise, latency).
    pub observations: f64,
}

impl StageTimes {
    /// The sum of the stages \[s\].
    pub fn total(&self) -> f64 {
        self.actuation
            + self.simulation
            + self.planner_fs
            + self.soft
            + self.rewards
            + self.resets
            + self.observations
    }
}

impl LocoManip {
    /// Builds `num_envs` envs of the built-in Aliengo + Z1.
    pub fn new(cfg: LocoManipConfig, num_envs: usize) -> Result<Self> {
        Self::with_robot(
            cfg,
            num_envs,
            SimRobot::aliengo_z1(),
            ArmFeasibility::aliengo_z1(),
        )
    }

    /// Builds the task on another robot: `fs` must be the arm chain from the arm base to the
    /// simulator's EE link with its mount in the trunk frame.
    pub fn with_robot(
        cfg: LocoManipConfig,
        num_envs: usize,
        robot: SimRobot,
        fs: ArmFeasibility,
    ) -> Result<Self> {
        let arm = robot.arm_joint_indices();
        if robot.dof() != 18 || arm.len() != 6 || fs.chain().dof() != 6 {
            return Err(Error::InvalidModel {
                model: robot.name.clone(),
                message: format!(
                    "the task (Table I) needs 12 leg + 6 arm joints and a 6-DoF arm chain; got {} \
                     actuated joints, {} arm joints, a {}-DoF chain",
                    robot.dof(),
                    arm.len(),
                    fs.chain().dof()
                ),
            });
        }
        if cfg.episode_length_s <= 0.0 || cfg.action_scale <= 0.0 || cfg.arm_action_scale <= 0.0 {
            return Err(Error::InvalidArgument {
                what: "env".into(),
                message: "episode_length_s, action_scale and arm_action_scale must be positive"
                    .into(),
            });
        }
        let mut terms = builtin_terms(&cfg.rewards.weights)?;
        let soft_cfg = &cfg.soft_feasibility;
        if !(soft_cfg.weight.is_finite() && soft_cfg.gamma > 0.0 && soft_cfg.gamma <= 1.0) {
            return Err(Error::InvalidArgument {
                what: "env.soft_feasibility".into(),
                message: format!(
                    "weight must be finite and gamma in (0, 1]; got weight {}, gamma {}",
                    soft_cfg.weight, soft_cfg.gamma
                ),
            });
        }
        if soft_cfg.reward == SoftReward::Potential && cfg.rewards.only_positive {
            return Err(Error::InvalidArgument {
                what: "env.soft_feasibility.reward".into(),
                message: "\"potential\" with env.rewards.only_positive = true: clipping the step \
                          reward at zero breaks the potential-based shaping's invariance; use \
                          \"plain\" or turn only_positive off"
                    .into(),
            });
        }
        if soft_cfg.reward != SoftReward::Off {
            terms.push(Term {
                name: "soft_feasibility".into(),
                weight: soft_cfg.weight,
                stream: Stream::Arm,
                f: std::sync::Arc::new(soft_feasibility),
            });
        }
        let soft = if soft_cfg.needed(cfg.arm_action) {
            Some(SoftFeasibility::new(
                fs.chain().clone(),
                *fs.mount(),
                soft_cfg.options.clone(),
            )?)
        } else {
            None
        };
        let mut actor_layout = ACTOR_ITEMS.to_vec();
        let mut critic_layout = CRITIC_ITEMS.to_vec();
        if soft_cfg.actor_lean {
            actor_layout.push(SOFT_LEAN);
        }
        if soft_cfg.critic_lean {
            critic_layout.push(SOFT_LEAN);
        }
        let mut sim_cfg = cfg.sim.clone();
        sim_cfg.num_envs = num_envs;
        let sim = BatchSim::new(robot.clone(), sim_cfg)?;
        let q_nominal = sim.nominal_state().q.clone();
        let action_scales = (0..q_nominal.len())
            .map(|j| {
                if arm.contains(&j) {
                    cfg.arm_action_scale
                } else {
                    cfg.action_scale
                }
            })
            .collect();
        let max_steps = (cfg.episode_length_s / sim.options().sim.control_dt()).round() as usize;
        let streams = if cfg.rewards.split_streams {
            vec!["legs".to_string(), "arm".to_string()]
        } else {
            vec!["total".to_string()]
        };
        let spec = EnvSpec {
            num_envs,
            actor_obs: layout_dim(&actor_layout),
            critic_obs: layout_dim(&critic_layout),
            actions: 18,
            reward_streams: streams,
            max_episode_steps: max_steps,
        };
        let mut env = LocoManip {
            cfg,
            spec,
            sim,
            robot,
            fs,
            terms,
            tasks: Vec::new(),
            q_nominal,
            action_scales,
            arm,
            seed: 0,
            target_level: 1.0,
            soft,
            actor_layout,
            critic_layout,
            times: StageTimes::default(),
        };
        env.init_tasks(0)?;
        Ok(env)
    }

    /// The stage times summed since the last call (or construction), and restarts the sums.
    pub fn take_stage_times(&mut self) -> StageTimes {
        std::mem::take(&mut self.times)
    }

    /// Adds a reward term (prototype new shaping): logged under `name`, weighted by `weight`,
    /// feeding `stream`. Errors if the name is taken.
    pub fn add_reward_term(
        &mut self,
        name: &str,
        weight: Real,
        stream: Stream,
        f: impl Fn(&RewardContext) -> Real + Send + Sync + 'static,
    ) -> Result<()> {
        if self.terms.iter().any(|t| t.name == name) {
            return Err(Error::InvalidArgument {
                what: format!("reward term '{name}'"),
                message: "a term of that name exists".into(),
            });
        }
        self.terms.push(Term {
            name: name.to_string(),
            weight,
            stream,
            f: std::sync::Arc::new(f),
        });
        Ok(())
    }

    /// The terms, in log order.
    pub fn reward_terms(&self) -> &[Term] {
        &self.terms
    }

    /// The configuration.
    pub fn config(&self) -> &LocoManipConfig {
        &self.cfg
    }

    /// The simulator.
    pub fn sim(&self) -> &BatchSim {
        &self.sim
    }

    /// The nominal joint positions the actions are offsets from.
    pub fn q_nominal(&self) -> &[Real] {
        &self.q_nominal
    }

    /// The current velocity command of env `i`.
    pub fn command(&self, i: usize) -> VelocityCommand {
        self.tasks[i].command
    }

    /// The planned EE pose of env `i` (world frame) and whether it is feasible (FS).
    pub fn ee_target(&self, i: usize) -> (Pose, bool) {
        (self.tasks[i].ee_target, self.tasks[i].feasible)
    }

    /// Env `i`'s planned EE positions (world frame) from now to the end of its current cubic
    /// trajectory, `samples` of them evenly in time (the first is the current reference), each
    /// mapped through the current body-projected frame {Proj} as the planner does.
    pub fn ee_plan(&self, i: usize, samples: usize) -> Vec<Vec3> {
        let t = &self.tasks[i];
        let proj = proj_frame(&self.sim.readout(i).trunk_pose);
        let (t0, t1) = (t.trajectory_t, t.trajectory.duration.max(t.trajectory_t));
        let n = samples.max(2);
        (0..n)
            .map(|k| {
                let s = t0 + (t1 - t0) * k as Real / (n - 1) as Real;
                (proj * t.trajectory.pose(s)).translation.vector
            })
            .collect()
    }

    /// Env `i`'s Algorithm 1 solution `^{ideal}q` for its current target (arm joints, chain
    /// order) \[rad\]; meaningful where [`Self::ee_target`] says feasible.
    pub fn q_ideal(&self, i: usize) -> &[Real] {
        &self.tasks[i].q_ideal
    }

    /// Env `i`'s `F_soft` for its current state and reference and the trunk gradient (trunk
    /// frame, `(ω, v)`); `None` unless a soft feasibility option is on.
    pub fn soft_feasibility(&self, i: usize) -> Option<(Real, [Real; 6])> {
        self.soft
            .as_ref()
            .map(|_| (self.tasks[i].soft_value, self.tasks[i].soft_lean))
    }

    /// The actor's observation layout (Table I, then the optional items).
    pub fn actor_layout(&self) -> &[ObsItem] {
        &self.actor_layout
    }

    /// The critic's observation layout (Table I, then the optional items).
    pub fn critic_layout(&self) -> &[ObsItem] {
        &self.critic_layout
    }

    /// The target-distance curriculum level in use (1: the paper's target distribution).
    pub fn target_level(&self) -> Real {
        self.target_level
    }

    /// Overrides env `i`'s velocity command; `hold_s` keeps it for that long.
    pub fn set_command(&mut self, i: usize, command: VelocityCommand, hold_s: Real) {
        let t = &mut self.tasks[i];
        t.command = command;
        t.command_timer = hold_s;
    }

    /// Starts a trajectory of env `i` from the current EE pose to `end` (in {Proj}) lasting
    /// `duration` seconds, then holding it for `hold` seconds.
    pub fn set_ee_goal(&mut self, i: usize, end: Pose, duration: Real, hold: Real) {
        let r = self.sim.readout(i);
        let init = proj_frame(&r.trunk_pose).inverse() * r.ee_pose;
        let t = &mut self.tasks[i];
        t.trajectory = EeTrajectory::new(init, end, duration);
        t.trajectory_t = 0.0;
        t.hold_s = hold;
    }

    /// Makes env `i` hold its current EE pose in {Proj} for `hold` seconds.
    pub fn hold_ee(&mut self, i: usize, hold: Real) {
        let r = self.sim.readout(i);
        let init = proj_frame(&r.trunk_pose).inverse() * r.ee_pose;
        let t = &mut self.tasks[i];
        t.trajectory = EeTrajectory::hold(init);
        t.trajectory_t = 0.0;
        t.hold_s = hold;
    }

    /// The observations of every env in the current state (after goals or commands were set
    /// by hand). Like a step, it draws observation noise and advances the actor's latency
    /// buffer by one entry.
    pub fn observations(&mut self) -> Result<Observations> {
        self.update_targets_and_ik()?;
        self.observe()
    }

    fn init_tasks(&mut self, seed: u64) -> Result<()> {
        self.seed = seed;
        let mut sim_cfg = self.sim.options().clone();
        sim_cfg.seed = seed;
        self.sim = BatchSim::new(self.robot.clone(), sim_cfg)?;
        let n = self.spec.num_envs;
        self.tasks = (0..n)
            .map(|i| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7a5c_0000_0000_0001);
                rng.set_stream(i as u64);
                self.fresh_task(i, rng)
            })
            .collect();
        Ok(())
    }

    fn fresh_task(&self, i: usize, mut rng: ChaCha8Rng) -> EnvTask {
        let r = self.sim.readout(i);
        let command = sample_command(&self.cfg, &mut rng);
        let (trajectory, hold_s) =
            next_trajectory(r, &self.cfg.planner, self.target_level, &mut rng);
        let latency = if self.cfg.latency_steps[1] > self.cfg.latency_steps[0] {
            rng.random_range(self.cfg.latency_steps[0]..=self.cfg.latency_steps[1])
        } else {
            self.cfg.latency_steps[0]
        };
        let q_arm: Vec<Real> = self.arm.iter().map(|&j| r.q[j]).collect();
        EnvTask {
            command,
            command_timer: self.cfg.commands.resample_s,
            trajectory,
            trajectory_t: 0.0,
            hold_s,
            ee_target: r.ee_pose,
            q_soft: q_arm.clone(),
            soft_value: 0.0,
            soft_lean: [0.0; 6],
            q_ideal: q_arm,
            feasible: false,
            last_actions: [vec![0.0; 18], vec![0.0; 18]],
            sensors: VecDeque::new(),
            latency,
            steps: 0,
            term_sums: vec![0.0; self.terms.len()],
            feasible_steps: 0,
            rng,
        }
    }

    /// Writes the observations of every env.
    fn observe(&mut self) -> Result<Observations> {
        let n = self.spec.num_envs;
        let sim = &self.sim;
        let (cfg, arm, q_nom, fs) = (&self.cfg, &self.arm, &self.q_nominal, &self.fs);
        let (al, cl) = (&self.actor_layout, &self.critic_layout);
        let rows: Vec<Result<(Vec<NnReal>, Vec<NnReal>)>> = self
            .tasks
            .par_iter_mut()
            .enumerate()
            .map(|(i, t)| {
                let r = sim.readout(i);
                let actor = actor_one(cfg, al, r, t, q_nom)?;
                Ok((actor, critic_one(cl, r, sim, i, t, arm, q_nom, fs)?))
            })
            .collect();
        let mut obs = Observations {
            actor: Vec::with_capacity(n * self.spec.actor_obs),
            critic: Vec::with_capacity(n * self.spec.critic_obs),
        };
        for r in rows {
            let (a, c) = r?;
            obs.actor.extend(a);
            obs.critic.extend(c);
        }
        Ok(obs)
    }
}

/// The env rows of `actions` (row-major `N × na`) holding a NaN or infinite entry, each with
/// the first such entry named: `(env, "action k = NaN")`.
pub fn invalid_action_rows(actions: &[NnReal], na: usize) -> Vec<(usize, String)> {
    actions
        .chunks(na.max(1))
        .enumerate()
        .filter_map(|(e, row)| {
            row.iter()
                .position(|a| !a.is_finite())
                .map(|k| (e, format!("action {k} = {}", row[k])))
        })
        .collect()
}

fn sample_command<R: Rng + ?Sized>(cfg: &LocoManipConfig, rng: &mut R) -> VelocityCommand {
    let c = &cfg.commands;
    if rng.random::<Real>() < c.zero_probability {
        return VelocityCommand::default();
    }
    VelocityCommand {
        vx: uniform_in(rng, c.vx),
        vy: uniform_in(rng, c.vy),
        wz: uniform_in(rng, c.wz),
    }
}

fn pose6(p: &Pose) -> [Real; 6] {
    let t = p.translation.vector;
    let w = so3::log(&p.rotation);
    [t.x, t.y, t.z, w.x, w.y, w.z]
}

/// The next EE reference: from the current EE pose in {Proj} to a pose drawn in the ball around
/// the trunk, with its duration and the hold after it (draws in that order).
fn next_trajectory<R: Rng + ?Sized>(
    r: &Readout,
    planner: &PlannerOptions,
    level: Real,
    rng: &mut R,
) -> (EeTrajectory, Real) {
    let init = proj_frame(&r.trunk_pose).inverse() * r.ee_pose;
    let drawn = sample_end_pose(rng, &trunk_origin_in_proj(&r.trunk_pose), planner);
    let end = toward_init(&init, &drawn, level);
    let duration = uniform_in(rng, planner.duration_s);
    let hold_s = uniform_in(rng, planner.hold_s);
    (EeTrajectory::new(init, end, duration), hold_s)
}

fn gauss<R: Rng + ?Sized>(rng: &mut R, sigma: Real) -> Real {
    if sigma > 0.0 {
        // Box–Muller.
        let u1: Real = 1.0 - rng.random::<Real>();
        let u2: Real = rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos() * sigma
    } else {
        0.0
    }
}

fn body(r: &Readout, v: &Vec3) -> Vec3 {
    r.trunk_pose.rotation.inverse() * v
}

/// The command item: `(v_x, v_y, ω_z)` and the planned EE pose in the body frame.
fn command_item(r: &Readout, t: &EnvTask) -> Vec<Real> {
    let target_body = r.trunk_pose.inverse() * t.ee_target;
    let mut command = vec![t.command.vx, t.command.vy, t.command.wz];
    command.extend(pose6(&target_body));
    command
}

/// The actor's observation of one env: draws the sensor noise and advances the latency buffer
/// (call once per control step).
fn actor_one(
    cfg: &LocoManipConfig,
    layout: &[ObsItem],
    r: &Readout,
    t: &mut EnvTask,
    q_nom: &[Real],
) -> Result<Vec<NnReal>> {
    let command = command_item(r, t);
    // Sensors with noise, then latency.
    let nz = &cfg.noise;
    let on = nz.enabled;
    let mut s = Vec::with_capacity(SENSOR_DIM);
    let rng = &mut t.rng;
    let mut noisy = |x: Real, sigma: Real| if on { x + gauss(rng, sigma) } else { x };
    s.push(noisy(r.roll, nz.roll_pitch));
    s.push(noisy(r.pitch, nz.roll_pitch));
    for (q, q0) in r.q.iter().zip(q_nom) {
        s.push(noisy(q - q0, nz.joint_pos));
    }
    for qd in &r.qd {
        s.push(noisy(*qd, nz.joint_vel));
    }
    for v in r.trunk_lin_vel_body.iter() {
        s.push(noisy(*v, nz.lin_vel));
    }
    for w in r.trunk_ang_vel_body.iter() {
        s.push(noisy(*w, nz.ang_vel));
    }
    for x in pose6(&r.ee_pose_body) {
        s.push(noisy(x, nz.ee_pose));
    }
    if t.sensors.is_empty() {
        for _ in 0..=t.latency {
            t.sensors.push_back(s.clone());
        }
    } else {
        t.sensors.push_back(s);
    }
    while t.sensors.len() > t.latency + 1 {
        t.sensors.pop_front();
    }
    let delayed = t.sensors.front().cloned().unwrap_or_default();

    let mut actor = Vec::with_capacity(layout_dim(layout));
    let mut w = ObsWriter::new(layout, &mut actor);
    w.push("command", &command)?;
    let mut k = 0;
    for item in &ACTOR_ITEMS[1..6] {
        w.push(item.name, &delayed[k..k + item.dim])?;
        k += item.dim;
    }
    w.push("last_action", &t.last_actions[0])?;
    if layout.contains(&SOFT_LEAN) {
        w.push(SOFT_LEAN.name, &t.soft_lean)?;
    }
    w.finish()?;
    Ok(actor)
}

/// The critic's (exact, privileged) observation of one env; reads only.
#[allow(clippy::too_many_arguments)]
fn critic_one(
    layout: &[ObsItem],
    r: &Readout,
    sim: &BatchSim,
    i: usize,
    t: &EnvTask,
    arm: &[usize],
    q_nom: &[Real],
    fs: &ArmFeasibility,
) -> Result<Vec<NnReal>> {
    let trunk_inv = r.trunk_pose.inverse();
    let mut critic = Vec::with_capacity(layout_dim(layout));
    let mut w = ObsWriter::new(layout, &mut critic);
    w.push("command", &command_item(r, t))?;
    let mut joints = Vec::with_capacity(72);
    joints.extend(r.q.iter().zip(q_nom).map(|(q, q0)| q - q0));
    joints.extend(&r.qd);
    joints.extend(&r.tau);
    joints.extend(&r.tau_dot);
    w.push("joint_states", &joints)?;
    let tw = t.trajectory.body_twist(t.trajectory_t);
    w.push("planned_ee_twist", tw.as_slice())?;
    w.push("desired_arm_q", &t.q_ideal)?;
    w.push("ik_status", &[if t.feasible { 1.0 } else { 0.0 }])?;
    let mut twist = r.trunk_lin_vel_body.as_slice().to_vec();
    twist.extend(r.trunk_ang_vel_body.iter());
    w.push("trunk_twist", &twist)?;
    let mut hist = t.last_actions[0].clone();
    hist.extend(&t.last_actions[1]);
    w.push("action_history", &hist)?;
    w.push(
        "foot_clearance",
        &r.feet.iter().map(|f| f.clearance).collect::<Vec<_>>(),
    )?;
    w.push(
        "foot_period",
        &r.feet
            .iter()
            .map(|f| f.air_time - f.contact_time)
            .collect::<Vec<_>>(),
    )?;
    let mut feet = Vec::with_capacity(12);
    for f in &r.feet {
        let p = trunk_inv * nalgebra::Point3::from(f.position);
        feet.extend(p.coords.iter());
    }
    w.push("foot_position", &feet)?;
    w.push(
        "foot_slip",
        &r.feet.iter().map(|f| f.slip_speed).collect::<Vec<_>>(),
    )?;
    w.push(
        "foot_touchdown_impulse",
        &r.feet
            .iter()
            .map(|f| f.touchdown_impulse)
            .collect::<Vec<_>>(),
    )?;
    let d = &r.disturbance;
    let mut td = body(r, &d.trunk_force).as_slice().to_vec();
    td.extend(body(r, &d.trunk_torque).iter());
    w.push("trunk_disturbance", &td)?;
    w.push("ee_pose_body", &pose6(&r.ee_pose_body))?;
    let mut et = body(r, &r.ee_lin_vel).as_slice().to_vec();
    et.extend(body(r, &r.ee_ang_vel).iter());
    w.push("ee_twist", &et)?;
    let mut ed = body(r, &d.ee_force).as_slice().to_vec();
    ed.extend(body(r, &d.ee_torque).iter());
    w.push("ee_disturbance", &ed)?;
    w.push("arm_link_masses", &sim.world(i).arm_link_masses())?;
    let q_arm: Vec<Real> = arm.iter().map(|&j| r.q[j]).collect();
    let jac = fs.chain().space_jacobian(&q_arm)?;
    let mut jv = Vec::with_capacity(36);
    for row in 0..6 {
        for col in 0..6 {
            jv.push(jac[(row, col)]);
        }
    }
    w.push("arm_jacobian", &jv)?;
    if layout.contains(&SOFT_LEAN) {
        w.push(SOFT_LEAN.name, &t.soft_lean)?;
    }
    w.finish()?;
    Ok(critic)
}

impl VecEnv for LocoManip {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// The worlds (state, parameters, random streams) and the task state of every env. A
    /// restored run continues from the saved states; see [`BatchSim::snapshot`] for why it is
    /// not bit-identical to an uninterrupted one (the learner's part of a checkpoint is).
    fn save_state(&self) -> Result<serde_json::Value> {
        self.snapshot_json()
    }

    fn load_state(&mut self, state: &serde_json::Value) -> Result<()> {
        let times = self.times;
        let r = self.restore_json(state);
        self.times = times;
        r
    }

    /// Sets the target-distance curriculum level from the iterations done.
    fn set_training_progress(&mut self, iteration: usize) {
        self.target_level = curriculum_level(&self.cfg.planner, iteration);
    }

    /// Adds the force to env `env`'s trunk during the next control step (world frame, on top
    /// of the randomized perturbations); see [`BatchSim::add_trunk_force`].
    fn push_trunk(&mut self, env: usize, force: [Real; 3]) -> Result<()> {
        self.sim.add_trunk_force(env, Vec3::from(force))
    }

    fn reset(&mut self, seed: u64) -> Result<Observations> {
        // Stage times count control steps only.
        let times = self.times;
        self.init_tasks(seed)?;
        self.update_targets_and_ik()?;
        self.times = times;
        self.observe()
    }

    fn step(&mut self, actions: &[NnReal]) -> Result<Step> {
        let n = self.spec.num_envs;
        let na = self.spec.actions;
        if actions.len() != n * na {
            return Err(Error::len_mismatch(
                "actions (row-major num_envs × 18)",
                n * na,
                actions.len(),
            ));
        }
        let mut laps = crate::laps::Laps::start();
        // A non-finite action row is not applied: that env acts as with action 0 for the step
        // (the nominal pose; under `ik_residual` the arm follows its IK prior), and the
        // rejection is reported in `Step::invalid_actions`. The learner stores the sampled
        // action, so such a step trains on an action that was not applied (rare by design).
        let invalid_actions = invalid_action_rows(actions, na);
        let clip = self.cfg.action_clip;
        let scale = &self.action_scales;
        let ik_prior = self.cfg.arm_action == ArmAction::IkResidual;
        let mut targets = Vec::with_capacity(n * na);
        for (e, t) in self.tasks.iter_mut().enumerate() {
            let rejected = invalid_actions.iter().any(|(i, _)| *i == e);
            let a: Vec<Real> = actions[e * na..(e + 1) * na]
                .iter()
                .map(|&x| {
                    if rejected {
                        0.0
                    } else {
                        (x as Real).clamp(-clip, clip)
                    }
                })
                .collect();
            let start = targets.len();
            targets.extend(
                a.iter()
                    .zip(&self.q_nominal)
                    .zip(scale)
                    .map(|((a, q0), k)| q0 + k * a),
            );
            if ik_prior {
                // q* = clamp(q_ik + scale · a) on the arm joints.
                for (k, &j) in self.arm.iter().enumerate() {
                    let lim = &self.robot.joints[j].limits;
                    let q = t.q_soft[k] + scale[j] * a[j];
                    targets[start + j] = q.clamp(lim.lower, lim.upper);
                }
            }
            t.last_actions.swap(0, 1);
            t.last_actions[0] = a;
        }
        let mut times = self.times;
        laps.add_to(&mut times.actuation);
        let report = self.sim.step(&targets)?;
        laps.add_to(&mut times.simulation);
        let diverged: Vec<usize> = report.diverged.iter().map(|(i, _)| *i).collect();
        self.advance_commands_and_planner();
        // Φ(s) of the potential form, before the update below overwrites it.
        let soft_prev: Vec<Real> = if self.cfg.soft_feasibility.reward == SoftReward::Potential {
            self.tasks.iter().map(|t| t.soft_value).collect()
        } else {
            Vec::new()
        };
        let soft_before = self.times.soft;
        self.update_targets_and_ik()?;
        laps.add_to(&mut times.planner_fs);
        let soft = self.times.soft - soft_before;
        times.planner_fs -= soft;
        times.soft += soft;

        // Rewards and terminations.
        let split = self.cfg.rewards.split_streams;
        let max_steps = self.spec.max_episode_steps;
        let (sim, terms, robot, arm, cfg) =
            (&self.sim, &self.terms, &self.robot, &self.arm, &self.cfg);
        let soft_form = cfg.soft_feasibility.reward;
        let diverged_set = &diverged;
        let outcomes: Vec<EnvOutcome> = self
            .tasks
            .par_iter_mut()
            .enumerate()
            .map(|(i, t)| {
                let r = sim.readout(i);
                let tc = &cfg.termination;
                let fell = r.roll.abs() > tc.max_roll
                    || r.pitch.abs() > tc.max_pitch
                    || r.trunk_pose.translation.z < tc.min_height
                    || (tc.trunk_contact && r.collisions.trunk_ground > 0);
                let soft = (soft_form != SoftReward::Off).then(|| {
                    soft_feasibility_value(
                        soft_form,
                        cfg.soft_feasibility.gamma,
                        soft_prev.get(i).copied().unwrap_or(0.0),
                        t.soft_value,
                        fell || diverged_set.contains(&i),
                    )
                });
                let ctx = RewardContext {
                    readout: r,
                    robot,
                    command: &t.command,
                    ee_target: &t.ee_target,
                    feasible: t.feasible,
                    q_ideal_arm: &t.q_ideal,
                    arm_joints: arm,
                    params: &cfg.rewards.params,
                    soft_feasibility: soft,
                };
                let mut rewards = [0.0; 2];
                for (k, term) in terms.iter().enumerate() {
                    let v = (term.f)(&ctx);
                    let wv = if v.is_finite() { term.weight * v } else { 0.0 };
                    t.term_sums[k] += wv;
                    let s = if split && term.stream == Stream::Arm {
                        1
                    } else {
                        0
                    };
                    rewards[s] += wv;
                }
                if cfg.rewards.only_positive {
                    rewards = rewards.map(|r| r.max(0.0));
                }
                t.steps += 1;
                if t.feasible {
                    t.feasible_steps += 1;
                }
                EnvOutcome {
                    rewards,
                    terminated: fell,
                    truncated: !fell && max_steps > 0 && t.steps >= max_steps,
                }
            })
            .collect();

        let streams = self.spec.reward_streams.len();
        let mut step = Step {
            rewards: Vec::with_capacity(n * streams),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            diverged: report
                .diverged
                .iter()
                .map(|(i, d)| (*i, d.to_string()))
                .collect(),
            invalid_actions,
            ..Default::default()
        };
        let mut done = Vec::new();
        for (i, o) in outcomes.iter().enumerate() {
            let term = o.terminated || diverged.contains(&i);
            for s in 0..streams {
                step.rewards.push(o.rewards[s] as NnReal);
            }
            step.terminated.push(term);
            step.truncated.push(!term && o.truncated);
            if term || o.truncated {
                done.push(i);
            }
        }
        laps.add_to(&mut times.rewards);
        if !done.is_empty() {
            // Final critic observations before the reset (for time-out bootstrapping).
            for &i in &done {
                let c = critic_one(
                    &self.critic_layout,
                    self.sim.readout(i),
                    &self.sim,
                    i,
                    &self.tasks[i],
                    &self.arm,
                    &self.q_nominal,
                    &self.fs,
                )?;
                step.final_critic_obs.push((i, c));
            }
            let mut sums = vec![0.0; self.terms.len()];
            let (mut rate, mut vel) = (0.0, 0.0);
            let lin = self.terms.iter().position(|t| t.name == "linear_velocity");
            for &i in &done {
                let t = &self.tasks[i];
                for (k, v) in t.term_sums.iter().enumerate() {
                    sums[k] += v;
                }
                rate += t.feasible_steps as Real / t.steps.max(1) as Real;
                if let Some(l) = lin {
                    let w = self.terms[l].weight;
                    if w != 0.0 {
                        vel += t.term_sums[l] / w / t.steps.max(1) as Real;
                    }
                }
            }
            let m = done.len() as Real;
            step.episode_terms = self
                .terms
                .iter()
                .zip(&sums)
                .map(|(t, s)| (t.name.clone(), (s / m) as NnReal))
                .collect();
            step.episode_terms
                .push(("ik_solution_rate".into(), (rate / m) as NnReal));
            step.episode_terms
                .push(("velocity_tracking_reward".into(), (vel / m) as NnReal));
            self.sim.reset(&done)?;
            for &i in &done {
                let rng = self.tasks[i].rng.clone();
                self.tasks[i] = self.fresh_task(i, rng);
            }
            let soft_before = self.times.soft;
            self.update_targets_and_ik_of(&done)?;
            let soft = self.times.soft - soft_before;
            times.soft += soft;
            times.resets -= soft;
        }
        laps.add_to(&mut times.resets);
        step.obs = self.observe()?;
        laps.add_to(&mut times.observations);
        times.steps += 1;
        self.times = times;
        Ok(step)
    }
}

impl LocoManip {
    fn snapshot_json(&self) -> Result<serde_json::Value> {
        let v = serde_json::json!({
            "kind": "loco_manip",
            "seed": self.seed,
            "worlds": self.sim.snapshot(),
            "tasks": self.tasks,
        });
        Ok(v)
    }

    fn restore_json(&mut self, v: &serde_json::Value) -> Result<()> {
        let bad = |m: String| Error::InvalidArgument {
            what: "loco_manip checkpoint".into(),
            message: m,
        };
        if v.get("kind").and_then(|k| k.as_str()) != Some("loco_manip") {
            return Err(bad("not a loco_manip environment state".into()));
        }
        let worlds: Vec<crate::sim::WorldSnapshot> =
            serde_json::from_value(v["worlds"].clone()).map_err(|e| bad(e.to_string()))?;
        let tasks: Vec<EnvTask> =
            serde_json::from_value(v["tasks"].clone()).map_err(|e| bad(e.to_string()))?;
        if tasks.len() != self.spec.num_envs {
            return Err(Error::len_mismatch(
                "loco_manip checkpoint envs",
                self.spec.num_envs,
                tasks.len(),
            ));
        }
        if tasks.iter().any(|t| t.term_sums.len() != self.terms.len()) {
            return Err(bad(format!(
                "the checkpoint logs a different set of reward terms (this env has {})",
                self.terms.len()
            )));
        }
        self.sim.restore(&worlds)?;
        self.tasks = tasks;
        self.seed = v["seed"].as_u64().unwrap_or(0);
        // A checkpoint written without the soft options holds no minimisers: compute them now,
        // before a step reads them.
        let missing: Vec<usize> = (0..self.tasks.len())
            .filter(|&i| self.tasks[i].q_soft.len() != 6)
            .collect();
        self.update_soft_of(&missing)
    }

    /// Advances command timers and trajectories by one control step; resamples what expired.
    fn advance_commands_and_planner(&mut self) {
        let cdt = self.sim.options().sim.control_dt();
        let cfg = &self.cfg;
        let level = self.target_level;
        for (i, t) in self.tasks.iter_mut().enumerate() {
            t.command_timer -= cdt;
            if t.command_timer <= 0.0 {
                t.command = sample_command(cfg, &mut t.rng);
                t.command_timer = cfg.commands.resample_s;
            }
            t.trajectory_t += cdt;
            if t.trajectory_t >= t.trajectory.duration + t.hold_s {
                (t.trajectory, t.hold_s) =
                    next_trajectory(self.sim.readout(i), &cfg.planner, level, &mut t.rng);
                t.trajectory_t = 0.0;
            }
        }
    }

    /// World-frame EE targets from the planner and `FS` by Algorithm 1 for every env, warm
    /// started from each env's previous `^{ideal}q`.
    fn update_targets_and_ik(&mut self) -> Result<()> {
        let all: Vec<usize> = (0..self.spec.num_envs).collect();
        self.update_targets_and_ik_of(&all)
    }

    /// [`Self::update_targets_and_ik`] for the listed envs only (after resets).
    fn update_targets_and_ik_of(&mut self, ids: &[usize]) -> Result<()> {
        let n = ids.len();
        let mut trunks = Vec::with_capacity(n);
        let mut targets = Vec::with_capacity(n);
        let mut q_ideal = Vec::with_capacity(n * 6);
        let mut q_real = Vec::with_capacity(n * 6);
        for &i in ids {
            let r = self.sim.readout(i);
            let t = &mut self.tasks[i];
            t.ee_target = proj_frame(&r.trunk_pose) * t.trajectory.pose(t.trajectory_t);
            trunks.push(r.trunk_pose);
            targets.push(t.ee_target);
            q_ideal.extend(&t.q_ideal);
            q_real.extend(self.arm.iter().map(|&j| r.q[j]));
        }
        let reports = self
            .fs
            .check_batch(&trunks, &targets, &mut q_ideal, &q_real)?;
        for (k, &i) in ids.iter().enumerate() {
            let t = &mut self.tasks[i];
            t.feasible = reports[k].success;
            t.q_ideal.copy_from_slice(&q_ideal[k * 6..(k + 1) * 6]);
        }
        self.update_soft_of(ids)
    }

    /// `F_soft`, its trunk gradient and the minimiser `q*` for the listed envs' current state
    /// and reference (nothing where no soft option is on). Warm-started from each env's last
    /// minimiser, or from the measured arm where it has none (a fresh env, or a checkpoint
    /// written without the soft options).
    fn update_soft_of(&mut self, ids: &[usize]) -> Result<()> {
        let started = std::time::Instant::now();
        let r = self.update_soft_of_untimed(ids);
        self.times.soft += started.elapsed().as_secs_f64();
        r
    }

    fn update_soft_of_untimed(&mut self, ids: &[usize]) -> Result<()> {
        let Some(sf) = &self.soft else {
            return Ok(());
        };
        let n = ids.len();
        let mut trunks = Vec::with_capacity(n);
        let mut targets = Vec::with_capacity(n);
        let mut q_soft = Vec::with_capacity(n * 6);
        for &i in ids {
            let (r, t) = (self.sim.readout(i), &self.tasks[i]);
            trunks.push(r.trunk_pose);
            targets.push(t.ee_target);
            if t.q_soft.len() == 6 {
                q_soft.extend(&t.q_soft);
            } else {
                q_soft.extend(self.arm.iter().map(|&j| r.q[j]));
            }
        }
        let points = sf.evaluate_with_lean(&trunks, &targets, &mut q_soft)?;
        for (k, &i) in ids.iter().enumerate() {
            let t = &mut self.tasks[i];
            t.q_soft = q_soft[k * 6..(k + 1) * 6].to_vec();
            t.soft_value = points[k].value;
            t.soft_lean
                .copy_from_slice(points[k].trunk_gradient.as_slice());
        }
        Ok(())
    }
}
