//! Actions to PD targets: each action row clipped and scaled around the nominal pose
//! (`q* = q_nom + k · a`), or under the IK prior the arm's targets around the soft minimiser
//! (`q* = q_ik + k · a`), the arm's targets clamped to its joint limits in both modes;
//! non-finite rows are rejected (applied as action 0) and named; the arm's part optionally
//! applied some steps late ([`delay_arm`]).
//!
//! The learner stores and trains on the sampled action, not on the clipped and clamped one:
//! the map from the Gaussian sample to the PD targets is part of the environment, so the
//! policy gradient of the sample's log-probability stays unbiased, while the clipped value has
//! no density under the Gaussian (its probability is a point mass at the bound). This is what
//! rsl_rl and legged_gym do; a policy whose means sit past a bound learns from the returns
//! that the bound gives them.

use super::config::{ArmAction, PriorView};
use crate::error::{Error, Result};
use crate::math::{NnReal, Real};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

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

/// How one action row becomes joint PD targets: every constant of the map, for the env and for
/// a deployed controller alike ([`super::Controller`]), written beside an exported policy
/// (`action_map.json`, and the ONNX metadata `pfg.action_map`). Joint order is the robot's
/// actuated-joint order (`joint_names`), which is also the action order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionMapSpec {
    /// How the arm's actions map ([`ArmAction`]): offsets around `q_nominal`, or residuals on
    /// the IK prior.
    pub mode: ArmAction,
    /// The actuated joints, in action order.
    pub joint_names: Vec<String>,
    /// Joint positions of action 0 \[rad\] (the nominal stance).
    pub q_nominal: Vec<Real>,
    /// Radians per action unit, per joint (`env.action_scale` on the legs,
    /// `env.arm_action_scale` on the arm).
    pub scales: Vec<Real>,
    /// Every action is clipped to `±clip` first (`env.action_clip`).
    pub clip: Real,
    /// The arm's joints (indices into the action row).
    pub arm_joints: Vec<usize>,
    /// The arm joints' lower and upper limits \[rad\], which clamp their targets.
    pub arm_lower: Vec<Real>,
    /// See `arm_lower`.
    pub arm_upper: Vec<Real>,
    /// The arm's actions act this many control steps late (`env.arm_action_delay`).
    pub arm_delay: usize,
    /// The control period \[s\] the policy was trained at.
    pub control_dt: Real,
    /// Under [`ArmAction::IkResidual`]: the options of the soft minimiser that gives the prior
    /// `q_ik` (`env.soft_feasibility.options`) on the robot's arm chain and mount.
    pub ik_prior: Option<crate::diffsim::SoftFeasibilityOptions>,
    /// Under [`ArmAction::IkResidual`]: the trunk pose the prior is solved from
    /// (`env.ik_prior_view`). Under [`PriorView::Actor`] a deployed controller passes
    /// [`super::estimated_trunk_in_proj`] of its own readings and the planner's reference in
    /// {Proj} to [`super::Controller::update_prior`]; under `Privileged`, its best trunk pose
    /// estimate and the reference in the world. Missing in older files: privileged.
    #[serde(default)]
    pub prior_view: PriorView,
}

impl ActionMapSpec {
    /// Checks the sizes agree (one scale and nominal position per joint, arm indices inside
    /// the row, one limit pair per arm joint, the prior's options under the IK prior).
    pub fn validate(&self) -> Result<()> {
        let n = self.joint_names.len();
        let bad = |m: String| {
            Err(Error::InvalidArgument {
                what: "action map".into(),
                message: m,
            })
        };
        if self.q_nominal.len() != n || self.scales.len() != n {
            return bad(format!(
                "{n} joints but {} nominal positions and {} scales",
                self.q_nominal.len(),
                self.scales.len()
            ));
        }
        if self.arm_joints.iter().any(|&j| j >= n)
            || self.arm_lower.len() != self.arm_joints.len()
            || self.arm_upper.len() != self.arm_joints.len()
        {
            return bad(format!(
                "arm joints {:?} and {} / {} limits do not fit {n} joints",
                self.arm_joints,
                self.arm_lower.len(),
                self.arm_upper.len()
            ));
        }
        if (self.mode == ArmAction::IkResidual) != self.ik_prior.is_some() {
            return bad(format!(
                "mode {:?} with{} IK prior options",
                self.mode,
                if self.ik_prior.is_some() { "" } else { "out" }
            ));
        }
        if !(self.clip.is_finite() && self.clip > 0.0) {
            return bad(format!("clip = {}: must be finite and positive", self.clip));
        }
        if let Some(j) =
            (0..n).find(|&j| !(self.q_nominal[j].is_finite() && self.scales[j].is_finite()))
        {
            return bad(format!(
                "joint {j} ({}): nominal position {} and scale {} must be finite",
                self.joint_names[j], self.q_nominal[j], self.scales[j]
            ));
        }
        if let Some(k) = (0..self.arm_joints.len()).find(|&k| {
            !(self.arm_lower[k].is_finite()
                && self.arm_upper[k].is_finite()
                && self.arm_lower[k] <= self.arm_upper[k])
        }) {
            return bad(format!(
                "arm joint {} ({}): limits [{}, {}] must be finite with lower <= upper",
                self.arm_joints[k],
                self.joint_names[self.arm_joints[k]],
                self.arm_lower[k],
                self.arm_upper[k]
            ));
        }
        if self.arm_delay > 100 {
            return bad(format!(
                "arm_delay = {}: at most 100 control steps",
                self.arm_delay
            ));
        }
        if !(self.control_dt.is_finite() && self.control_dt > 0.0) {
            return bad(format!(
                "control_dt = {}: must be finite and positive",
                self.control_dt
            ));
        }
        Ok(())
    }

    /// The number of actions (and joints).
    pub fn actions(&self) -> usize {
        self.joint_names.len()
    }

    /// Refuses an action row or an IK prior of the wrong size for [`ActionMapSpec::targets`].
    pub fn check_row(&self, a: &[Real], q_prior: &[Real]) -> Result<()> {
        if a.len() != self.actions() {
            return Err(Error::len_mismatch("action row", self.actions(), a.len()));
        }
        if self.mode == ArmAction::IkResidual && q_prior.len() != self.arm_joints.len() {
            return Err(Error::len_mismatch(
                "IK prior (arm joints)",
                self.arm_joints.len(),
                q_prior.len(),
            ));
        }
        Ok(())
    }

    /// The action row as applied: each entry clipped to `±clip`, zeros for a rejected row.
    pub fn clipped(&self, row: &[NnReal], rejected: bool) -> Vec<Real> {
        let clip = self.clip;
        row.iter()
            .map(|&x| {
                if rejected {
                    0.0
                } else {
                    (x as Real).clamp(-clip, clip)
                }
            })
            .collect()
    }

    /// The PD targets of a clipped action `a` (one entry per joint), appended to `targets`.
    /// `q_prior` is the IK prior (arm joints, in `arm_joints` order), read under
    /// [`ArmAction::IkResidual`]. The sizes are the caller's to check
    /// ([`ActionMapSpec::check_row`]); the map itself is assumed validated.
    pub fn targets(&self, a: &[Real], q_prior: &[Real], targets: &mut Vec<Real>) {
        let start = targets.len();
        targets.extend(
            a.iter()
                .zip(&self.q_nominal)
                .zip(&self.scales)
                .map(|((a, q0), k)| q0 + k * a),
        );
        let ik_prior = self.mode == ArmAction::IkResidual;
        // The arm's targets within its joint limits in both modes: q* = clamp(q_nom + k·a)
        // (joint offsets) or clamp(q_ik + k·a) (the IK prior). A target past a limit is never
        // reached and only drives the joint into its stop at full torque.
        for (k, &j) in self.arm_joints.iter().enumerate() {
            let q = if ik_prior {
                q_prior[k] + self.scales[j] * a[j]
            } else {
                targets[start + j]
            };
            targets[start + j] = q.clamp(self.arm_lower[k], self.arm_upper[k]);
        }
    }
}

/// The action applied this step when the arm's part acts `delay` steps late: `a` with its arm
/// entries (`arm`: action indices) replaced by those chosen `delay` steps ago, which leave
/// `pending` (oldest first) as `a`'s arm entries join it. An episode starts with `delay` rows
/// of action 0 pending (an empty queue is filled so; one left longer by a change of `delay`
/// is cut to it). `delay = 0` returns `a`. Arm indices outside `a` are skipped.
pub fn delay_arm(
    a: &[Real],
    arm: &[usize],
    pending: &mut VecDeque<Vec<Real>>,
    delay: usize,
) -> Vec<Real> {
    while pending.len() > delay {
        pending.pop_front();
    }
    while pending.len() < delay {
        pending.push_front(vec![0.0; arm.len()]);
    }
    let mut applied = a.to_vec();
    if delay == 0 {
        return applied;
    }
    pending.push_back(
        arm.iter()
            .map(|&j| a.get(j).copied().unwrap_or(0.0))
            .collect(),
    );
    if let Some(old) = pending.pop_front() {
        for (&j, x) in arm.iter().zip(old) {
            if let Some(slot) = applied.get_mut(j) {
                *slot = x;
            }
        }
    }
    applied
}
