//! The whole-body loco-manipulation task as a [`VecEnv`]: the simulator, the command planner,
//! the feasible-state check (Algorithm 1 IK warm-started every control step for every env), the
//! Table I observations and the Table II rewards.
//!
//! A control step ([`LocoManip`]'s `VecEnv::step`) runs named stages, each in the file of its
//! concept: actions → PD targets (`actuation.rs`), the simulator, commands and trajectories
//! (`commands.rs`), planner references and FS (`feasibility.rs`), rewards ([`RewardSet`]) and
//! terminations (`terminations.rs`), the envs that ended (their statistics in `episode.rs`,
//! final critic observations and resets in `finish_episodes`), and the observations
//! (`observe.rs`); the step itself, stage by stage, is `step.rs`. The per-env task state is
//! `state.rs`. This file builds the env and answers what it holds.

use super::actuation::ActionMapSpec;
use super::commands::{CommandRanges, DrawLevels, GateState};
use super::config::{ArmAction, LocoManipConfig, PriorView, SoftReward};
use super::observations::{ObsItem, actor_items, critic_items, layout_dim};
use super::observe::SOFT_LEAN;
use super::planner::{EeTrajectory, TargetSampler, proj_frame};
use super::rewards::{
    RewardContext, RewardSet, Stream, Term, VelocityCommand, builtin_terms, soft_feasibility,
};
use super::state::EnvTask;
use crate::diffsim::SoftFeasibility;
use crate::error::{Error, Result};
use crate::kinematics::ArmFeasibility;
use crate::math::{Pose, Real, Vec3};
use crate::rl::{EnvSpec, Observations};
use crate::sim::{BatchSim, SimRobot};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Salt of the task streams' seed (`seed ^ TASK_SEED_SALT`, stream = env index), so they
/// differ from the simulator's streams of the same seed.
const TASK_SEED_SALT: u64 = 0x7a5c_0000_0000_0001;

/// The loco-manipulation environment.
pub struct LocoManip {
    pub(super) cfg: LocoManipConfig,
    pub(super) spec: EnvSpec,
    pub(super) sim: BatchSim,
    pub(super) robot: SimRobot,
    pub(super) fs: ArmFeasibility,
    pub(super) rewards: RewardSet,
    pub(super) tasks: Vec<EnvTask>,
    /// Actions to PD targets: every constant of the map (nominal pose, scales, clip, arm limits);
    /// the nominal joint positions live here only.
    pub(super) action_map: ActionMapSpec,
    pub(super) arm: Vec<usize>,
    pub(super) seed: u64,
    /// The curricula's levels for new draws: target distance (see
    /// [`super::planner::PlannerOptions::curriculum_iterations`]) and command ranges (see
    /// [`super::config::CommandCurriculum`]).
    pub(super) levels: DrawLevels,
    /// The gated command curriculum's level and tally ([`super::config::GatedCommandCurriculum`]).
    pub(super) gate: GateState,
    /// The blended reward terms (`env.rewards.blend`): index and configured weight.
    pub(super) blend: Vec<(usize, Real)>,
    /// The blend's current scale (1 when off).
    pub(super) blend_scale: Real,
    /// Where training's EE targets come from ([`super::planner::PlannerOptions::targets`]).
    pub(super) targets: TargetSampler,
    /// `F_soft` and its minimiser, where a soft feature is on.
    pub(super) soft: Option<SoftFeasibility>,
    /// Observation layouts: Table I plus the optional items.
    pub(super) actor_layout: Vec<ObsItem>,
    pub(super) critic_layout: Vec<ObsItem>,
    /// Wall time per stage of `step`, summed since the last [`LocoManip::take_stage_times`].
    pub(super) times: StageTimes,
}

/// Wall-clock seconds spent in each stage of [`VecEnv::step`](crate::rl::VecEnv::step) (all envs together), summed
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
        let arm_names: Vec<&str> = arm.iter().map(|&k| robot.joints[k].name.as_str()).collect();
        if robot.dof() != arm.len() + 12 || arm.is_empty() || arm_names != fs.chain().joint_names()
        {
            return Err(Error::InvalidModel {
                model: robot.name.clone(),
                message: format!(
                    "the task (Table I) needs 12 leg joints and an arm whose joints are its \
                     chain's, in order; got {} actuated joints, the arm's {:?}, the chain's {:?}",
                    robot.dof(),
                    arm_names,
                    fs.chain().joint_names()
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
        if cfg.ik_prior_view == PriorView::Actor && cfg.arm_action != ArmAction::IkResidual {
            return Err(Error::InvalidArgument {
                what: "env.ik_prior_view".into(),
                message: "\"actor\" chooses where the IK prior is solved from, and only \
                          env.arm_action = \"ik_residual\" has a prior"
                    .into(),
            });
        }
        let gated = &cfg.commands.gated;
        if gated.enabled && cfg.commands.curriculum.enabled {
            return Err(Error::InvalidArgument {
                what: "env.commands.gated".into(),
                message: "enabled beside env.commands.curriculum: the ranges follow one \
                          curriculum, gated on performance or scheduled by iteration"
                    .into(),
            });
        }
        if gated.enabled
            && !terms
                .iter()
                .any(|t| t.name == "linear_velocity" && t.weight != 0.0)
        {
            return Err(Error::InvalidArgument {
                what: "env.commands.gated".into(),
                message: "enabled without a weighted linear_velocity term: the gate reads the \
                          velocity tracking from it and would never pass"
                    .into(),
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
        let mut actor_layout = actor_items(robot.dof(), arm.len());
        let mut critic_layout = critic_items(robot.dof(), arm.len());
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
        let arm_limits = |f: fn(&crate::sim::SimJoint) -> Real| -> Vec<Real> {
            arm.iter().map(|&j| f(&robot.joints[j])).collect()
        };
        let action_map = ActionMapSpec {
            mode: cfg.arm_action,
            joint_names: robot.joints.iter().map(|j| j.name.clone()).collect(),
            q_nominal,
            scales: action_scales,
            clip: cfg.action_clip,
            arm_joints: arm.clone(),
            arm_lower: arm_limits(|j| j.limits.lower),
            arm_upper: arm_limits(|j| j.limits.upper),
            arm_delay: cfg.arm_action_delay,
            control_dt: sim.options().sim.control_dt(),
            ik_prior: (cfg.arm_action == ArmAction::IkResidual).then(|| soft_cfg.options.clone()),
            prior_view: cfg.ik_prior_view,
        };
        action_map.validate()?;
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
            actions: robot.dof(),
            reward_streams: streams,
            max_episode_steps: max_steps,
        };
        let mut rewards =
            RewardSet::new(terms, cfg.rewards.split_streams, cfg.rewards.only_positive)?;
        let blend = if cfg.rewards.blend.enabled {
            let names: Vec<&str> = rewards.terms().iter().map(|t| t.name.as_str()).collect();
            let ks = cfg.rewards.blend.validate(&names)?;
            ks.into_iter()
                .map(|k| (k, rewards.terms()[k].weight))
                .collect()
        } else {
            Vec::new()
        };
        let blend_scale = cfg.rewards.blend.apply(&mut rewards, &blend, 0);
        let levels = DrawLevels::at(&cfg, 0, 1.0);
        let targets = TargetSampler::new(
            cfg.planner.targets,
            fs.chain(),
            fs.mount(),
            &sim.nominal_state().trunk_pose,
        )
        .with_trunk_boxes(super::planner::trunk_collision_boxes(&robot));
        let mut env = LocoManip {
            cfg,
            spec,
            sim,
            robot,
            fs,
            rewards,
            tasks: Vec::new(),
            action_map,
            arm,
            seed: 0,
            levels,
            gate: GateState::default(),
            blend,
            blend_scale,
            targets,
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
        self.rewards.add(Term {
            name: name.to_string(),
            weight,
            stream,
            f: std::sync::Arc::new(f),
        })
    }

    /// The terms, in log order.
    pub fn reward_terms(&self) -> &[Term] {
        self.rewards.terms()
    }

    /// The configuration.
    pub fn config(&self) -> &LocoManipConfig {
        &self.cfg
    }

    /// `FS`: the robot's arm chain, its mount on the trunk and the IK options.
    pub fn arm_feasibility(&self) -> &ArmFeasibility {
        &self.fs
    }

    /// The simulator.
    pub fn sim(&self) -> &BatchSim {
        &self.sim
    }

    /// The nominal joint positions the actions are offsets from.
    pub fn q_nominal(&self) -> &[Real] {
        &self.action_map.q_nominal
    }

    /// How this env's action rows become joint PD targets (what a deployed controller needs).
    pub fn action_map(&self) -> &ActionMapSpec {
        &self.action_map
    }

    /// The soft minimiser behind the IK prior and the soft term (the arm chain and mount of the
    /// robot, the configured options), where one is on.
    pub fn soft_model(&self) -> Option<&SoftFeasibility> {
        self.soft.as_ref()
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
        self.levels.target
    }

    /// The ranges new velocity commands are drawn from (the command curriculum's, where on).
    pub fn command_ranges(&self) -> CommandRanges {
        self.levels.commands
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

    pub(super) fn init_tasks(&mut self, seed: u64) -> Result<()> {
        self.seed = seed;
        let mut sim_cfg = self.sim.options().clone();
        sim_cfg.seed = seed;
        self.sim = BatchSim::new(self.robot.clone(), sim_cfg)?;
        let n = self.spec.num_envs;
        self.tasks = (0..n)
            .map(|i| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed ^ TASK_SEED_SALT);
                rng.set_stream(i as u64);
                self.fresh_task(i, rng)
            })
            .collect();
        Ok(())
    }

    /// Env `i`'s task state for a new episode (see [`EnvTask::fresh`]).
    pub(super) fn fresh_task(&self, i: usize, rng: ChaCha8Rng) -> EnvTask {
        EnvTask::fresh(
            self.sim.readout(i),
            &self.cfg,
            &self.levels,
            &self.targets,
            &self.arm,
            self.rewards.terms().len(),
            rng,
        )
    }
}
