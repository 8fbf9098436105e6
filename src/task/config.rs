//! The `[env]` configuration of the loco-manipulation task, with the paper's values where it
//! gives them and documented choices where it does not.

use super::blend::RewardBlend;
use super::planner::PlannerOptions;
use super::rewards::{RewardParams, default_weights};
use crate::diffsim::SoftFeasibilityOptions;
use crate::math::Real;
use crate::sim::BatchSimOptions;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Velocity command sampling.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommandOptions {
    /// Forward speed range \[m/s\] (default [−1, 1]).
    pub vx: [Real; 2],
    /// Lateral speed range \[m/s\] (default [−0.5, 0.5]).
    pub vy: [Real; 2],
    /// Yaw-rate range \[rad/s\] (default [−1, 1]).
    pub wz: [Real; 2],
    /// Seconds between resamples within an episode (default 10).
    pub resample_s: Real,
    /// Probability that a draw is the zero command (standing; default 0.2).
    pub zero_probability: Real,
    /// Widening of the three ranges over training on a schedule of iterations (default: off).
    pub curriculum: CommandCurriculum,
    /// Widening of the three ranges gated on the velocity tracking (legged_gym's rule; default:
    /// off; not with `curriculum`).
    pub gated: GatedCommandCurriculum,
}

impl Default for CommandOptions {
    fn default() -> Self {
        CommandOptions {
            vx: [-1.0, 1.0],
            vy: [-0.5, 0.5],
            wz: [-1.0, 1.0],
            resample_s: 10.0,
            zero_probability: 0.2,
            curriculum: CommandCurriculum::default(),
            gated: GatedCommandCurriculum::default(),
        }
    }
}

/// A velocity-command curriculum gated on performance (legged_gym's rule): the ranges sit at a
/// level `λ ∈ [0, 1]` between those of [`CommandOptions`] (`λ = 0`) and this struct's final
/// ranges (`λ = 1`), each end linear in `λ`; before every iteration from `start_iteration` on,
/// `λ` grows by `step` when the episodes that ended in the iteration before (at least
/// `min_episodes` of them) tracked velocity well: their mean per-step velocity-tracking reward
/// `exp(−|v_cmd − v|/σ)` (the `linear_velocity` term unweighted, at most 1) reaches
/// `threshold`. `λ` never falls. It is logged per iteration (`command_level` in `terms.csv`)
/// and kept in the checkpoint, so a resumed run continues it. Only new draws use the ranges.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GatedCommandCurriculum {
    /// Master switch (default false).
    pub enabled: bool,
    /// The mean per-step velocity-tracking reward (of its maximum, 1) that widens the ranges
    /// (default 0.8, legged_gym's fraction).
    pub threshold: Real,
    /// How far one passed gate moves `λ` (default 0.1: ten passes to the final ranges).
    pub step: Real,
    /// Ended episodes an iteration needs for its gate to count (default 8).
    pub min_episodes: usize,
    /// No widening before this many iterations are done (default 0).
    pub start_iteration: usize,
    /// Final forward speed range \[m/s\] (default [−1.3, 1.3], the evaluation's).
    pub vx: [Real; 2],
    /// Final lateral speed range \[m/s\] (default [−1.3, 1.3]).
    pub vy: [Real; 2],
    /// Final yaw-rate range \[rad/s\] (default [−1.3, 1.3]).
    pub wz: [Real; 2],
}

impl Default for GatedCommandCurriculum {
    fn default() -> Self {
        GatedCommandCurriculum {
            enabled: false,
            threshold: 0.8,
            step: 0.1,
            min_episodes: 8,
            start_iteration: 0,
            vx: [-1.3, 1.3],
            vy: [-1.3, 1.3],
            wz: [-1.3, 1.3],
        }
    }
}

/// A velocity-command curriculum on a schedule of training iterations: the ranges of
/// [`CommandOptions`] until `start_iteration`, then each end moved linearly toward this
/// struct's ranges, reached at `end_iteration` and kept from then on
/// ([`super::commands::command_ranges`]). `start_iteration == end_iteration` is a step. Only
/// new draws use the widened ranges (a command runs until its `resample_s` is up). The level
/// follows from the iterations done, so a resumed run continues the schedule exactly. With
/// `zero_probability` set, the share of zero (standing) commands moves over the same window,
/// from [`CommandOptions::zero_probability`] to it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommandCurriculum {
    /// Master switch (default false).
    pub enabled: bool,
    /// Iterations done before the ranges start to widen (default 0).
    pub start_iteration: usize,
    /// Iterations done when the final ranges are reached (default 0; ≥ `start_iteration`).
    pub end_iteration: usize,
    /// Final forward speed range \[m/s\] (default [−1.3, 1.3], the evaluation's).
    pub vx: [Real; 2],
    /// Final lateral speed range \[m/s\] (default [−1.3, 1.3]).
    pub vy: [Real; 2],
    /// Final yaw-rate range \[rad/s\] (default [−1.3, 1.3]).
    pub wz: [Real; 2],
    /// Final probability of the zero command, in \[0, 1\] (default: none, the
    /// `zero_probability` of [`CommandOptions`] throughout). A higher share late in training
    /// spends more of it on the standing reach the pose evaluation scores.
    pub zero_probability: Option<Real>,
}

impl Default for CommandCurriculum {
    fn default() -> Self {
        CommandCurriculum {
            enabled: false,
            start_iteration: 0,
            end_iteration: 0,
            vx: [-1.3, 1.3],
            vy: [-1.3, 1.3],
            wz: [-1.3, 1.3],
            zero_probability: None,
        }
    }
}

/// Gaussian noise (standard deviations) on the actor's observations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseOptions {
    /// Master switch (default true).
    pub enabled: bool,
    /// Roll and pitch \[rad\] (default 0.05).
    pub roll_pitch: Real,
    /// Joint positions \[rad\] (default 0.01, legged_gym).
    pub joint_pos: Real,
    /// Joint velocities [rad/s] (default 1.5, legged_gym).
    pub joint_vel: Real,
    /// Trunk linear velocity [m/s] (default 0.1).
    pub lin_vel: Real,
    /// Trunk angular velocity [rad/s] (default 0.2).
    pub ang_vel: Real,
    /// EE pose in the body frame (position \[m\] and rotation vector \[rad\]; default 0.01).
    pub ee_pose: Real,
}

impl Default for NoiseOptions {
    fn default() -> Self {
        NoiseOptions {
            enabled: true,
            roll_pitch: 0.05,
            joint_pos: 0.01,
            joint_vel: 1.5,
            lin_vel: 0.1,
            ang_vel: 0.2,
            ee_pose: 0.01,
        }
    }
}

/// When an episode ends early.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TerminationOptions {
    /// Largest |roll| \[rad\] (default 1.0).
    pub max_roll: Real,
    /// Largest |pitch| \[rad\] (default 1.0).
    pub max_pitch: Real,
    /// Lowest trunk height \[m\] (default 0.15).
    pub min_height: Real,
    /// End the episode when the trunk touches the ground (default true).
    pub trunk_contact: bool,
}

impl Default for TerminationOptions {
    fn default() -> Self {
        TerminationOptions {
            max_roll: 1.0,
            max_pitch: 1.0,
            min_height: 0.15,
            trunk_contact: true,
        }
    }
}

/// Reward weights (by term name; Table II defaults), shapes, and the stream split.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardOptions {
    /// `w_i` by term name; missing names keep the paper's weight, unknown names are errors.
    pub weights: BTreeMap<String, Real>,
    /// Shape parameters.
    pub params: RewardParams,
    /// Two reward streams (`legs`, `arm`) instead of one (`total`); advantage mixing needs it.
    pub split_streams: bool,
    /// Clip each stream's step reward at zero from below, `r ← max(r, 0)` (legged_gym's
    /// `only_positive_rewards`). The paper is silent; without it a stream whose penalties
    /// outweigh its rewards pays the policy to end episodes early. Per-term logs stay unclipped.
    pub only_positive: bool,
    /// A smooth blend of some terms' scales over training ([`RewardBlend`]; off by default).
    pub blend: RewardBlend,
}

impl Default for RewardOptions {
    fn default() -> Self {
        RewardOptions {
            weights: default_weights(),
            params: RewardParams::default(),
            split_streams: false,
            only_positive: false,
            blend: RewardBlend::default(),
        }
    }
}

/// How the arm's six actions become joint targets.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmAction {
    /// `q* = q_nominal + arm_action_scale · a`, as the legs (the paper), clamped to the arm's
    /// joint limits.
    #[default]
    JointOffset,
    /// An IK prior (a physics-constrained output, the library's extension):
    /// `q* = clamp(q_ik + arm_action_scale · a, q_min, q_max)`, `q_ik` the minimiser of
    /// [`crate::diffsim::SoftFeasibility`] for the current reference pose from the current trunk
    /// pose (warm-started every control step): an IK solution where `FS = 1`, the closest
    /// reachable configuration where not. Zero actions track the planner.
    IkResidual,
}

/// The trunk pose the IK prior of [`ArmAction::IkResidual`] is solved from. The prior depends
/// only on the EE reference relative to the arm's base, i.e. on the trunk's pose in {Proj}
/// (roll, pitch, height) against the planner's reference in {Proj}.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PriorView {
    /// The simulator's exact trunk pose (the default; privileged: a robot does not have it).
    #[default]
    Privileged,
    /// What the actor observes: roll and pitch from its noisy, delayed `roll_pitch` item, the
    /// height from leg kinematics of its noisy, delayed `joint_pos`
    /// ([`super::estimated_trunk_in_proj`]: the actor has no height reading), solved after
    /// each observation for the next action, as a deployed controller would. `F_soft`, its
    /// reward and its lean item stay privileged (they are the critic's and the reward's).
    Actor,
}

/// How `F_soft` enters the reward (the `soft_feasibility` term).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SoftReward {
    /// No term (default: the paper's reward).
    #[default]
    Off,
    /// `r = F_soft(s′)` each control step.
    Plain,
    /// Potential-based shaping `r = γ Φ(s′) − Φ(s)`, `Φ = F_soft`, `Φ = 0` after a
    /// termination (Ng, Harada & Russell 1999: the optimal policy is unchanged, and a positive
    /// per-step term does not double as a survival bonus).
    Potential,
}

/// The soft feasibility term on the training path (the library's extensions; all off by
/// default): `F_soft(trunk pose, reference EE pose)` of [`crate::diffsim::SoftFeasibility`] for
/// every env every control step, batched and warm-started.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SoftFeasibilityTerm {
    /// Reward form (default [`SoftReward::Off`]).
    pub reward: SoftReward,
    /// Weight of the `soft_feasibility` term (default 0.3; stream `arm`).
    pub weight: Real,
    /// `γ` of the potential form (default 0.99, the PPO discount; a training config whose
    /// `ppo.gamma` differs is refused at load, since the shaping keeps the optimal policy only
    /// under the learner's own discount).
    pub gamma: Real,
    /// Adds `soft_lean`, `∂F_soft/∂(trunk pose)` in the trunk frame `(ω, v)`, to the critic's
    /// observation (default false).
    pub critic_lean: bool,
    /// Adds `soft_lean` to the actor's observation (default false; computed from the exact
    /// state, without noise or latency).
    pub actor_lean: bool,
    /// The inner minimiser and the shape of `F_soft`.
    pub options: SoftFeasibilityOptions,
}

impl Default for SoftFeasibilityTerm {
    fn default() -> Self {
        SoftFeasibilityTerm {
            reward: SoftReward::Off,
            weight: 0.3,
            gamma: 0.99,
            critic_lean: false,
            actor_lean: false,
            options: SoftFeasibilityOptions::default(),
        }
    }
}

impl SoftFeasibilityTerm {
    /// Whether anything asks for `F_soft` each step.
    pub fn needed(&self, arm_action: ArmAction) -> bool {
        self.reward != SoftReward::Off
            || self.critic_lean
            || self.actor_lean
            || arm_action == ArmAction::IkResidual
    }
}

/// The whole task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocoManipConfig {
    /// Episode length \[s\] (default 20).
    pub episode_length_s: Real,
    /// Leg joint targets are `q_nominal + action_scale · a` (default 0.25, legged_gym).
    pub action_scale: Real,
    /// Arm joint targets are `q_nominal + arm_action_scale · a` (default 0.5: the Z1's joints
    /// travel 2.6–5.4 rad, so reaching a target often needs offsets over 1 rad from the
    /// nominal pose).
    pub arm_action_scale: Real,
    /// How the arm actions map to joint targets (default [`ArmAction::JointOffset`]).
    pub arm_action: ArmAction,
    /// Under [`ArmAction::IkResidual`]: from which trunk pose the IK prior is solved (default
    /// [`PriorView::Privileged`], what every run before this option used; new configurations
    /// name `"actor"`).
    pub ik_prior_view: PriorView,
    /// The arm's actions are applied this many control steps late (default 0: at once): the
    /// arm's PD targets at step `t` come from the action chosen at `t − d` (action 0, i.e. the
    /// nominal pose or the IK prior, for the first `d` steps of an episode); the legs act at
    /// once. The observed last actions stay the policy's own, undelayed.
    pub arm_action_delay: usize,
    /// The soft feasibility term, lean item and IK prior (off by default).
    pub soft_feasibility: SoftFeasibilityTerm,
    /// Actions are clipped to `±action_clip` first (default 10).
    pub action_clip: Real,
    /// Actor observation latency in control steps, drawn per episode in `[lo, hi]` (default
    /// [0, 1]: up to 20 ms).
    pub latency_steps: [usize; 2],
    /// Velocity commands.
    pub commands: CommandOptions,
    /// EE reference trajectories.
    pub planner: PlannerOptions,
    /// Observation noise.
    pub noise: NoiseOptions,
    /// Rewards.
    pub rewards: RewardOptions,
    /// Early terminations.
    pub termination: TerminationOptions,
    /// The simulator (its `num_envs` is the task's `num_envs`).
    pub sim: BatchSimOptions,
}

impl Default for LocoManipConfig {
    fn default() -> Self {
        LocoManipConfig {
            episode_length_s: 20.0,
            action_scale: 0.25,
            arm_action_scale: 0.5,
            arm_action: ArmAction::JointOffset,
            ik_prior_view: PriorView::Privileged,
            arm_action_delay: 0,
            soft_feasibility: SoftFeasibilityTerm::default(),
            action_clip: 10.0,
            latency_steps: [0, 1],
            commands: CommandOptions::default(),
            planner: PlannerOptions::default(),
            noise: NoiseOptions::default(),
            rewards: RewardOptions::default(),
            termination: TerminationOptions::default(),
            sim: BatchSimOptions::default(),
        }
    }
}
