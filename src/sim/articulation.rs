//! How a world's bodies are grouped into rapier multibodies (see [`Articulation`]): the one
//! multibody of the whole robot, or one per limb rooted at a mount body held to the trunk by a
//! fixed impulse joint.

use super::options::Articulation;
use super::robot::SimRobot;
use crate::kinematics::Inertial;
use crate::math::{Mat3, Pose, Real, Vec3};
use rapier3d::prelude::*;

/// Mass of each limb's mount body \[kg\] (taken out of the trunk, so the total is unchanged).
pub(super) const MOUNT_MASS: Real = 0.1;
/// Rotational inertia of a mount about its centre \[kg·m²\] (a 5 cm ball of `MOUNT_MASS`).
pub(super) const MOUNT_INERTIA: Real = 0.4 * MOUNT_MASS * 0.05 * 0.05;

/// One rapier multibody of a world and where its root body sits.
#[derive(Clone, Debug)]
pub(super) struct Articulated {
    /// The multibody.
    pub(super) index: MultibodyIndex,
    /// Its root: the trunk ([`Articulation::Whole`]) or the limb's mount.
    pub(super) root: RigidBodyHandle,
    /// The root's frame in the trunk frame (identity for the trunk itself).
    pub(super) root_in_trunk: Pose,
    /// The root's centre of mass in its own frame \[m\] (rapier's free root joint moves with
    /// the velocity of this point).
    pub(super) root_com: Vec3,
}

/// A limb's mount: the trunk joint that starts the limb, and the mount's frame in the trunk
/// frame (that joint's frame, so the limb's first multibody joint sits at the mount origin).
#[derive(Clone, Debug, PartialEq)]
pub(super) struct MountPlan {
    /// Index of the limb's first joint in [`SimRobot::joints`].
    pub(super) joint: usize,
    /// The mount frame in the trunk frame.
    pub(super) in_trunk: Pose,
}

/// The mounts `articulation` asks for: none for [`Articulation::Whole`], one per joint whose
/// parent is the trunk for [`Articulation::Limbs`], the same but leg joints only for
/// [`Articulation::Legs`].
pub(super) fn mount_plan(robot: &SimRobot, articulation: Articulation) -> Vec<MountPlan> {
    let mounted = |is_arm: bool| match articulation {
        Articulation::Whole => false,
        Articulation::Legs => !is_arm,
        Articulation::Limbs => true,
    };
    robot
        .joints
        .iter()
        .enumerate()
        .filter(|(_, j)| j.parent == 0 && mounted(j.is_arm))
        .map(|(k, j)| MountPlan {
            joint: k,
            in_trunk: j.origin,
        })
        .collect()
}

/// A mount's inertial in its own frame: `MOUNT_MASS` at the origin.
pub(super) fn mount_inertial() -> Inertial {
    Inertial {
        mass: MOUNT_MASS,
        com: Vec3::zeros(),
        inertia: Mat3::identity() * MOUNT_INERTIA,
    }
}

/// The trunk's own inertial once the mounts' mass is taken out of `trunk` (both in the trunk
/// frame): the rigid composite of the result and the mounts is `trunk` exactly.
pub(super) fn trunk_without_mounts(trunk: &Inertial, mounts: &[MountPlan]) -> Option<Inertial> {
    mounts.iter().try_fold(trunk.clone(), |rest, m| {
        rest.without(&mount_inertial().transformed(&m.in_trunk))
    })
}

/// How far the limb mounts are from where the trunk holds them: the largest translation \[m\]
/// and rotation \[rad\] between a mount's pose and the trunk pose composed with the mount's
/// frame (0, 0 with one multibody). rapier solves the fixed joints iteratively, so this is
/// the residual the readout's kinematics do not see.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MountResidual {
    /// Largest position error \[m\].
    pub translation: Real,
    /// Largest orientation error \[rad\].
    pub rotation: Real,
}

impl super::world::World {
    /// The limb mounts' residual ([`MountResidual`]) in the current state.
    pub fn mount_residual(&self) -> MountResidual {
        let trunk = self.body_pose(0);
        let mut r = MountResidual::default();
        for a in self.multibodies.iter().filter(|a| a.root != self.bodies[0]) {
            let held = trunk * a.root_in_trunk;
            let actual = super::convert::from_gpose(self.physics.bodies[a.root].position());
            let d = held.inverse() * actual;
            r.translation = r.translation.max(d.translation.vector.norm());
            r.rotation = r.rotation.max(d.rotation.angle());
        }
        r
    }
}
