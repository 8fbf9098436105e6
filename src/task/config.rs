//! The `[env]` configuration of the loco-manipulation task, with the paper's values where it
//! gives them and documented choices where it does not.

use super::planner::PlannerOptions;
use super::rewards::{RewardParams, default_weights};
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
}

impl Default for CommandOptions {
    fn default() -> Self {
        CommandOptions {
            vx: [-1.0, 1.0],
            vy: [-0.5, 0.5],
            wz: [-1.0, 1.0],
            resample_s: 10.0,
            zero_probability: 0.2,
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
}

impl Default for RewardOptions {
    fn default() -> Self {
        RewardOptions {
            weights: default_weights(),
            params: RewardParams::default(),
            split_streams: false,
            only_positive: false,
        }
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
