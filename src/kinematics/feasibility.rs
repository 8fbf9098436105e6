//! The paper's feasible-state function `FS(s_torso, ᵂT)` (eq. (1)–(2)).
//!
//! `FS = 1` iff some `q_arm ∈ Θ_arm` has `FK_arm(q_arm) = ᴮT(s_torso)`, where the world-frame target
//! is moved into the arm-base frame through the trunk pose and the mount offset:
//!
//! `ᴮT = (ᵂT_trunk · ᵀʳᵘⁿᵏT_armbase)⁻¹ · ᵂT`.
//!
//! Existence is decided by the Algorithm-1 IK ([`super::ik`]), warm-started from the previous
//! solution; the IK's `q` is the "ideal" arm configuration the PFG reward compares against.

use super::chain::Chain;
use super::ik::{self, IkOptions, IkReport};
use crate::error::{Error, Result};
use crate::math::{Pose, Real};
use serde::{Deserialize, Serialize};

/// Result of one feasibility check.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Feasibility {
    /// `FS(s_torso, ᵂT) ∈ {0, 1}` as a boolean.
    pub feasible: bool,
    /// `^{ideal}q_arm`: the IK solution when feasible, `q_real` otherwise (Algorithm 1).
    pub q_ideal: Vec<Real>,
    /// The IK diagnostics.
    pub report: IkReport,
}

/// The arm chain, where it sits on the trunk, and the IK options: everything `FS` needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArmFeasibility {
    chain: Chain,
    mount: Pose,
    options: IkOptions,
}

impl ArmFeasibility {
    /// `chain` is the arm from its base to the end effector; `mount` the pose of the arm base in
    /// the trunk frame.
    pub fn new(chain: Chain, mount: Pose, options: IkOptions) -> Result<Self> {
        options.validate()?;
        Ok(ArmFeasibility {
            chain,
            mount,
            options,
        })
    }

    /// The built-in Aliengo + Z1 with the paper's IK options.
    pub fn aliengo_z1() -> Self {
        ArmFeasibility {
            chain: super::robots::aliengo_z1_arm_chain(),
            mount: super::robots::arm_mount(),
            options: IkOptions::default(),
        }
    }

    /// The arm chain.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// Pose of the arm base in the trunk frame.
    pub fn mount(&self) -> &Pose {
        &self.mount
    }

    /// The IK options.
    pub fn options(&self) -> &IkOptions {
        &self.options
    }

    /// `ᴮT = (ᵂT_trunk · mount)⁻¹ · ᵂT`: the world-frame target in the arm-base frame.
    #[inline]
    pub fn target_in_arm_base(&self, trunk_world: &Pose, target_world: &Pose) -> Pose {
        (trunk_world * self.mount).inverse() * target_world
    }

    /// Evaluates `FS(s_torso, ᵂT)` for one robot: `trunk_world` is the torso pose `ᵂT_trunk`,
    /// `q_ideal_prev` the previous step's ideal arm joints (the warm start), `q_real` the measured
    /// arm joints.
    pub fn check(
        &self,
        trunk_world: &Pose,
        target_world: &Pose,
        q_ideal_prev: &[Real],
        q_real: &[Real],
    ) -> Result<Feasibility> {
        let target = self.target_in_arm_base(trunk_world, target_world);
        let sol = ik::solve(&self.chain, &target, q_ideal_prev, q_real, &self.options)?;
        Ok(Feasibility {
            feasible: sol.report.success,
            q_ideal: sol.q,
            report: sol.report,
        })
    }

    /// Evaluates `FS` for `N` robots in parallel, as the PFG reward does every control step.
    /// `q_ideal` is an `(N, n)` buffer holding the previous ideal joints on entry and the new
    /// ones on exit (so it is the warm-start state across steps); `q_real` is `(N, n)`.
    pub fn check_batch(
        &self,
        trunks_world: &[Pose],
        targets_world: &[Pose],
        q_ideal: &mut [Real],
        q_real: &[Real],
    ) -> Result<Vec<IkReport>> {
        if trunks_world.len() != targets_world.len() {
            return Err(Error::len_mismatch(
                "FS trunk poses (one per target)",
                targets_world.len(),
                trunks_world.len(),
            ));
        }
        let local: Vec<Pose> = trunks_world
            .iter()
            .zip(targets_world)
            .map(|(tr, tg)| self.target_in_arm_base(tr, tg))
            .collect();
        let warm = q_ideal.to_vec();
        ik::solve_batch(&self.chain, &local, &warm, q_real, &self.options, q_ideal)
    }
}
