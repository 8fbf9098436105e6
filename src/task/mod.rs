//! The paper's task: whole-body loco-manipulation of a quadruped with an arm, trained as one
//! policy with the physical-feasibility-guided (PFG) reward.
//!
//! - [`planner`]: the {Proj} frame and cubic SE(3) reference trajectories (Sec. III-D);
//! - [`observations`]: Table I as named items ([`ACTOR_ITEMS`], [`CRITIC_ITEMS`]);
//! - [`rewards`]: Table II as named pure functions with their weights;
//! - [`LocoManip`]: the [`crate::rl::VecEnv`] tying simulator, planner, FS and rewards;
//! - [`LocoManipConfig`]: its configuration.

mod actuation;
mod blend;
mod commands;
mod config;
mod controller;
mod env;
mod episode;
pub mod eval;
mod feasibility;
pub mod mirror;
pub mod observations;
mod observe;
pub mod planner;
pub mod rewards;
pub mod robot;
mod state;
mod step;
pub mod terminations;
mod trunk_estimate;

pub use actuation::{ActionMapSpec, delay_arm, invalid_action_rows};
pub use blend::RewardBlend;
pub use commands::{
    CommandRanges, DrawLevels, GateState, GateTally, HOLD_FOREVER, command_ranges, gated_level,
    gated_ranges, ranges_at_level, zero_command_probability,
};
pub use config::{
    ArmAction, CommandCurriculum, CommandOptions, GatedCommandCurriculum, LocoManipConfig,
    NoiseOptions, PriorView, RewardOptions, SoftFeasibilityTerm, SoftReward, TerminationOptions,
};
pub use controller::{Controller, IkPrior};
pub use env::{LocoManip, StageTimes};
pub use eval::{
    EvalOptions, EvalProtocol, EvalReport, evaluate_pose_tracking, evaluate_velocity_tracking,
};
pub use observations::{ACTOR_ITEMS, CRITIC_ITEMS, ObsItem};
pub use rewards::{PoseError, RewardContext, RewardParams, RewardSet, Stream, VelocityCommand};
pub use robot::{RobotConfig, RobotGains, RobotReport, TaskRobot};
pub use trunk_estimate::estimated_trunk_in_proj;
