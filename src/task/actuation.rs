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

use crate::math::{NnReal, Real};
use crate::sim::SimJoint;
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

/// How one action row becomes PD targets (the env's fixed part).
pub(super) struct ActionMap<'a> {
    /// Joint positions of action 0 \[rad\].
    pub(super) q_nominal: &'a [Real],
    /// Radians per action unit, per joint.
    pub(super) scales: &'a [Real],
    /// Actions are clipped to `±clip` first.
    pub(super) clip: Real,
    /// Arm joint indices (in actuated-joint order) and the robot's joints, for the arm's
    /// limits; `ik_prior` switches the IK prior on.
    pub(super) arm: &'a [usize],
    pub(super) joints: &'a [SimJoint],
    pub(super) ik_prior: bool,
}

impl ActionMap<'_> {
    /// The action row as applied: each entry clipped to `±clip`, zeros for a rejected row.
    pub(super) fn clipped(&self, row: &[NnReal], rejected: bool) -> Vec<Real> {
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

    /// The PD targets of a clipped action `a`, appended to `targets`. `q_soft` is the env's
    /// soft minimiser (arm joints, chain order), read under the IK prior.
    pub(super) fn targets(&self, a: &[Real], q_soft: &[Real], targets: &mut Vec<Real>) {
        let start = targets.len();
        targets.extend(
            a.iter()
                .zip(self.q_nominal)
                .zip(self.scales)
                .map(|((a, q0), k)| q0 + k * a),
        );
        // The arm's targets within its joint limits in both modes: q* = clamp(q_nom + k·a)
        // (joint offsets) or clamp(q_ik + k·a) (the IK prior). A target past a limit is never
        // reached and only drives the joint into its stop at full torque.
        for (k, &j) in self.arm.iter().enumerate() {
            let lim = &self.joints[j].limits;
            let q = if self.ik_prior {
                q_soft[k] + self.scales[j] * a[j]
            } else {
                targets[start + j]
            };
            targets[start + j] = q.clamp(lim.lower, lim.upper);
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
