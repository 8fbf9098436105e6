//! The task state of one env: its command, EE trajectory, FS result, soft-feasibility
//! minimiser, last actions, latency buffer and episode sums. Part of a checkpoint (serde).

use super::commands::{DrawLevels, next_trajectory, sample_command};
use super::config::LocoManipConfig;
use super::planner::EeTrajectory;
use super::planner::TargetSampler;
use super::rewards::VelocityCommand;
use crate::math::{Pose, Real};
use crate::sim::Readout;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;

/// The actions of the last two control steps (after clipping; 0 for a rejected row).
/// Serialised as `[current, previous]`, the form of earlier checkpoints.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(from = "[Vec<Real>; 2]", into = "[Vec<Real>; 2]")]
pub(super) struct LastActions {
    /// This step's action `a_t`.
    pub(super) current: Vec<Real>,
    /// The step before's, `a_{t−1}`.
    pub(super) previous: Vec<Real>,
}

impl LastActions {
    pub(super) fn zeros(n: usize) -> Self {
        LastActions {
            current: vec![0.0; n],
            previous: vec![0.0; n],
        }
    }

    /// Shifts `current` to `previous` and stores `a` as the current action.
    pub(super) fn push(&mut self, a: Vec<Real>) {
        self.previous = std::mem::replace(&mut self.current, a);
    }
}

impl From<[Vec<Real>; 2]> for LastActions {
    fn from([current, previous]: [Vec<Real>; 2]) -> Self {
        LastActions { current, previous }
    }
}

impl From<LastActions> for [Vec<Real>; 2] {
    fn from(a: LastActions) -> Self {
        [a.current, a.previous]
    }
}

/// Per-env task state.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub(super) struct EnvTask {
    pub(super) rng: ChaCha8Rng,
    pub(super) command: VelocityCommand,
    pub(super) command_timer: Real,
    pub(super) trajectory: EeTrajectory,
    pub(super) trajectory_t: Real,
    pub(super) hold_s: Real,
    pub(super) ee_target: Pose,
    pub(super) q_ideal: Vec<Real>,
    pub(super) feasible: bool,
    pub(super) last_actions: LastActions,
    pub(super) sensors: VecDeque<Vec<Real>>,
    pub(super) latency: usize,
    pub(super) steps: usize,
    pub(super) term_sums: Vec<Real>,
    pub(super) feasible_steps: usize,
    /// Warm start and minimiser `q*` of the soft feasibility term (arm joints, chain order).
    #[serde(default)]
    pub(super) q_soft: Vec<Real>,
    /// `F_soft` at the current state and reference.
    #[serde(default)]
    pub(super) soft_value: Real,
    /// `∂F_soft/∂(trunk pose)`, trunk frame, `(ω, v)`.
    #[serde(default)]
    pub(super) soft_lean: [Real; 6],
    /// The IK prior solved from the actor's view (`env.ik_prior_view = "actor"`; arm joints,
    /// chain order; empty in older checkpoints: warm-started from the measured arm).
    #[serde(default)]
    pub(super) q_prior: Vec<Real>,
    /// The arm actions chosen but not yet applied, oldest first (`env.arm_action_delay`).
    #[serde(default)]
    pub(super) arm_pending: VecDeque<Vec<Real>>,
    /// The episode's sum of the unweighted `linear_velocity` term (the velocity-tracking
    /// reward's numerator, whatever a blend does to the weight; `None` in older checkpoints).
    #[serde(default)]
    pub(super) velocity_sum: Option<Real>,
}

impl EnvTask {
    /// A fresh episode's task state from the world's readout `r` after a reset: draws the
    /// command, the first EE trajectory and the latency from `rng` (in that order), starts the
    /// IK and soft-minimiser warm starts at the measured arm joints `arm`.
    pub(super) fn fresh(
        r: &Readout,
        cfg: &LocoManipConfig,
        levels: &DrawLevels,
        targets: &TargetSampler,
        arm: &[usize],
        terms: usize,
        mut rng: ChaCha8Rng,
    ) -> EnvTask {
        let command = sample_command(&levels.commands, levels.zero_probability, &mut rng);
        let (trajectory, hold_s) =
            next_trajectory(r, &cfg.planner, targets, levels.target, &mut rng);
        let latency = if cfg.latency_steps[1] > cfg.latency_steps[0] {
            rng.random_range(cfg.latency_steps[0]..=cfg.latency_steps[1])
        } else {
            cfg.latency_steps[0]
        };
        let q_arm: Vec<Real> = arm.iter().map(|&j| r.q[j]).collect();
        EnvTask {
            command,
            command_timer: cfg.commands.resample_s,
            trajectory,
            trajectory_t: 0.0,
            hold_s,
            ee_target: r.ee_pose,
            q_soft: q_arm.clone(),
            q_prior: q_arm.clone(),
            soft_value: 0.0,
            soft_lean: [0.0; 6],
            arm_pending: VecDeque::new(),
            q_ideal: q_arm,
            feasible: false,
            last_actions: LastActions::zeros(r.q.len()),
            sensors: VecDeque::new(),
            latency,
            steps: 0,
            term_sums: vec![0.0; terms],
            feasible_steps: 0,
            velocity_sum: Some(0.0),
            rng,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::LastActions;

    #[test]
    fn last_actions_shift_and_keep_the_checkpoint_form() {
        let mut a = LastActions::zeros(2);
        a.push(vec![1.0, 2.0]);
        a.push(vec![3.0, 4.0]);
        assert_eq!(a.current, vec![3.0, 4.0]);
        assert_eq!(a.previous, vec![1.0, 2.0]);
        // Earlier checkpoints stored `[current, previous]`.
        let json = serde_json::to_string(&a).unwrap();
        assert_eq!(json, "[[3.0,4.0],[1.0,2.0]]");
        let back: LastActions = serde_json::from_str(&json).unwrap();
        assert_eq!(back, a);
    }
}
