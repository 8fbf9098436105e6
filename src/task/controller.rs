//! The trained controller as deployed: from the robot's actor observation (and, under the IK
//! prior, its trunk pose and EE reference) to the joint PD targets, for every action mode, with
//! the policy's network from the checkpoint ([`crate::rl::DeployedPolicy`]) or from the
//! exported ONNX file ([`crate::rl::onnx_runtime::OnnxPolicy`]).
//!
//! The env's order, which the controller must follow to give the env's targets:
//!
//! 0. At the start, and whenever a robot's episode restarts: `controller.reset_env(i, &q_arm)`
//!    with its measured arm joints (the warm start of the prior; it also clears the robot's ROA
//!    history and pending delayed actions), **then** `controller.update_prior(&trunks, &refs)`
//!    before the next `pd_targets`, as the env solves the prior right after every reset.
//! 1. Every control step: `targets = controller.pd_targets(&actor_obs)?`: the policy's actions,
//!    clipped, the arm's part delayed by `arm_delay` steps, mapped by the [`ActionMapSpec`]
//!    around the nominal pose or the IK prior, the arm within its limits. Send them to the
//!    joint PD controllers.
//! 2. After the step, under [`ArmAction::IkResidual`]: `controller.update_prior(&trunks, &refs)`
//!    with the trunk pose and the planner's EE reference (world frame) of each robot, as the env
//!    does after every step: the prior `q_ik` is the soft minimiser of the reference from the
//!    trunk, warm-started from the previous one (an iterative solve, which is why it runs here,
//!    beside the ONNX network, and not in the file). Robots that restarted: step 0 first.
//!    Under `ActionMapSpec::prior_view = Actor` (`env.ik_prior_view = "actor"`) pass instead
//!    what the robot knows, after every observation: [`super::estimated_trunk_in_proj`] of
//!    the observation's roll, pitch and joints, and the planner's reference in {Proj} (the
//!    prior depends only on the reference relative to the trunk, so any common frame serves).

use super::actuation::{ActionMapSpec, delay_arm};
use super::config::ArmAction;
use crate::diffsim::SoftFeasibility;
use crate::error::{Error, Result};
use crate::math::{NnReal, Pose, Real};
use crate::rl::ActionSource;
use std::collections::VecDeque;

/// The IK prior of [`ArmAction::IkResidual`] for `N` robots: the soft minimiser `q_ik` of each
/// robot's EE reference from its trunk pose, warm-started from its previous value.
pub struct IkPrior {
    soft: SoftFeasibility,
    /// `(N, arm dof)` row-major.
    q: Vec<Real>,
    dof: usize,
}

impl IkPrior {
    /// The prior of `soft` (the robot's arm chain, mount and options) for `num_envs` robots,
    /// each warm-started from `q_arm` (the arm's joints at the start).
    pub fn new(soft: SoftFeasibility, num_envs: usize, q_arm: &[Real]) -> Result<Self> {
        let dof = soft.chain().dof();
        if q_arm.len() != dof {
            return Err(Error::len_mismatch(
                "IkPrior start joints",
                dof,
                q_arm.len(),
            ));
        }
        let q = (0..num_envs).flat_map(|_| q_arm.iter().copied()).collect();
        Ok(IkPrior { soft, q, dof })
    }

    /// Solves the prior of every robot from its trunk pose and EE reference (world frame).
    pub fn update(&mut self, trunks: &[Pose], references: &[Pose]) -> Result<()> {
        let n = self.q.len() / self.dof.max(1);
        if trunks.len() != n || references.len() != n {
            return Err(Error::Shape {
                what: "IkPrior::update trunks and references".into(),
                expected: format!("{n} each"),
                got: format!("{} and {}", trunks.len(), references.len()),
            });
        }
        self.soft
            .evaluate_with_lean(trunks, references, &mut self.q)
            .map(|_| ())
    }

    /// Warm-starts robot `i`'s prior from `q_arm` (after a reset).
    pub fn reset_env(&mut self, i: usize, q_arm: &[Real]) -> Result<()> {
        let d = self.dof;
        let row = self
            .q
            .get_mut(i * d..(i + 1) * d)
            .ok_or_else(|| Error::InvalidArgument {
                what: "IkPrior::reset_env".into(),
                message: format!("no robot {i}"),
            })?;
        if q_arm.len() != d {
            return Err(Error::len_mismatch("IkPrior reset joints", d, q_arm.len()));
        }
        row.copy_from_slice(q_arm);
        Ok(())
    }

    /// Robot `i`'s prior `q_ik` (arm joints, chain order); empty for a robot it does not have.
    pub fn q(&self, i: usize) -> &[Real] {
        self.q.get(i * self.dof..(i + 1) * self.dof).unwrap_or(&[])
    }

    /// Robots (rows).
    pub fn num_envs(&self) -> usize {
        self.q.len() / self.dof.max(1)
    }

    /// Arm joints per robot.
    pub fn dof(&self) -> usize {
        self.dof
    }
}

/// A deployed controller for `N` robots: the policy's actions through the action map.
pub struct Controller<P: ActionSource> {
    policy: P,
    map: ActionMapSpec,
    prior: Option<IkPrior>,
    pending: Vec<VecDeque<Vec<Real>>>,
    last_actions: Vec<NnReal>,
}

impl<P: ActionSource> Controller<P> {
    /// A controller of `policy` with the action map `map` for `num_envs` robots; `prior` is
    /// required under [`ArmAction::IkResidual`] and refused otherwise.
    pub fn new(
        policy: P,
        map: ActionMapSpec,
        num_envs: usize,
        prior: Option<IkPrior>,
    ) -> Result<Self> {
        map.validate()?;
        if (map.mode == ArmAction::IkResidual) != prior.is_some() {
            return Err(Error::InvalidArgument {
                what: "Controller".into(),
                message: format!(
                    "action mode {:?} {} an IK prior",
                    map.mode,
                    if prior.is_some() {
                        "does not use"
                    } else {
                        "needs"
                    }
                ),
            });
        }
        if let Some(p) = &prior
            && (p.num_envs() != num_envs || p.dof() != map.arm_joints.len())
        {
            return Err(Error::InvalidArgument {
                what: "Controller".into(),
                message: format!(
                    "the IK prior has {} robots of {} arm joints, the controller {num_envs} of {}",
                    p.num_envs(),
                    p.dof(),
                    map.arm_joints.len()
                ),
            });
        }
        Ok(Controller {
            policy,
            map,
            prior,
            pending: vec![VecDeque::new(); num_envs],
            last_actions: Vec::new(),
        })
    }

    /// The joint PD targets `(N, joints)` \[rad\] for raw actor observations `(N, actor_dim)`.
    /// A row of actions with a NaN or infinity is applied as action 0 (the env's rule).
    pub fn pd_targets(&mut self, actor_obs: &[NnReal]) -> Result<Vec<Real>> {
        let actions = self.policy.actions(actor_obs)?;
        let na = self.map.actions();
        let n = self.pending.len();
        if actions.len() != n * na {
            return Err(Error::len_mismatch(
                "controller actions",
                n * na,
                actions.len(),
            ));
        }
        let mut targets = Vec::with_capacity(n * na);
        for (e, pending) in self.pending.iter_mut().enumerate() {
            let row = &actions[e * na..(e + 1) * na];
            let a = self.map.clipped(row, row.iter().any(|x| !x.is_finite()));
            let applied = delay_arm(&a, &self.map.arm_joints, pending, self.map.arm_delay);
            let q_prior = self.prior.as_ref().map(|p| p.q(e)).unwrap_or(&[]);
            self.map.check_row(&applied, q_prior)?;
            self.map.targets(&applied, q_prior, &mut targets);
        }
        self.last_actions = actions;
        Ok(targets)
    }

    /// The policy's action rows `(N, actions)` of the last [`Controller::pd_targets`] call, as
    /// the network gave them (before the clip). The robot's next observation holds them as its
    /// last actions clipped to `±clip` (a row with a NaN as zeros), as
    /// [`super::LocoManip::step_with_targets`] stores them.
    pub fn last_actions(&self) -> &[NnReal] {
        &self.last_actions
    }

    /// Under the IK prior, solves it from each robot's trunk pose and EE reference (world
    /// frame), after the control step (the env's order); nothing otherwise.
    pub fn update_prior(&mut self, trunks: &[Pose], references: &[Pose]) -> Result<()> {
        match self.prior.as_mut() {
            Some(p) => p.update(trunks, references),
            None => Ok(()),
        }
    }

    /// Robot `i`'s episode restarts: its policy history and pending arm actions are cleared and
    /// its prior is warm-started from its measured arm joints `q_arm`.
    pub fn reset_env(&mut self, i: usize, q_arm: &[Real]) -> Result<()> {
        let n = self.pending.len();
        let Some(q) = self.pending.get_mut(i) else {
            return Err(Error::InvalidArgument {
                what: "Controller::reset_env".into(),
                message: format!("no robot {i} (the controller has {n})"),
            });
        };
        q.clear();
        self.policy.reset_envs(&[i]);
        match self.prior.as_mut() {
            Some(p) => p.reset_env(i, q_arm),
            None => Ok(()),
        }
    }

    /// The action map.
    pub fn action_map(&self) -> &ActionMapSpec {
        &self.map
    }

    /// The IK prior, under [`ArmAction::IkResidual`].
    pub fn prior(&self) -> Option<&IkPrior> {
        self.prior.as_ref()
    }
}
