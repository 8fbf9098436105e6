//! Built-in robot models, written from the published figures of the Unitree Z1 arm and the
//! Unitree Aliengo quadruped (joint origins, axes, limits, efforts, velocities, masses, inertias
//! and primitive collision shapes as given in Unitree's public descriptions; no file is copied).
//!
//! - [`z1`]: the 6-DoF Z1 arm, `link00` (base) … `link06` (flange);
//! - [`z1_with_gripper`]: the Z1 with its gripper (`gripperStator` fixed on the flange,
//!   `jointGripper`, `gripperMover`);
//! - [`aliengo`]: the Aliengo trunk and four hip–thigh–calf legs down to the feet;
//! - [`aliengo_z1`]: the Aliengo with the gripper-equipped Z1 fixed on its trunk at
//!   [`ARM_MOUNT_XYZ`].
//!
//! Frames follow the vendor descriptions: x forward, y left, z up; the legs are named
//! `FR, FL, RR, RL` (front/rear, right/left).

mod aliengo;
mod z1;

pub use self::aliengo::{ALIENGO_STAND, LEGS, Leg, aliengo, leg_chain};
pub use self::z1::{Z1_HOME, z1, z1_chain, z1_with_gripper};

use super::chain::Chain;
use super::model::{Collision, Inertial, Joint, JointKind, Limits, Link, RobotModel};
use crate::error::Result;
use crate::math::{Mat3, Pose, Real, Vec3, pose_from_xyz_rpy};

/// Offset of the Z1 base (`link00`) in the Aliengo trunk frame \[m\] (the vendor's
/// `trunk_arm_joint`: 0.07 m behind the trunk's front edge, on its top face).
pub const ARM_MOUNT_XYZ: [Real; 3] = [0.2535, 0.0, 0.056];

/// The pose of the arm base in the trunk frame, from [`ARM_MOUNT_XYZ`].
pub fn arm_mount() -> Pose {
    pose_from_xyz_rpy(ARM_MOUNT_XYZ, [0.0; 3])
}

/// The Aliengo with the Z1 arm (and gripper) on its trunk; root link `trunk`.
pub fn aliengo_z1() -> RobotModel {
    let base = aliengo();
    let arm = z1_with_gripper();
    let mut links = base.links().to_vec();
    links.extend(arm.links().iter().cloned());
    let mut joints = base.joints().to_vec();
    joints.push(Joint::fixed(
        "trunk_arm_joint",
        "trunk",
        "link00",
        arm_mount(),
    ));
    joints.extend(arm.joints().iter().cloned());
    build("aliengo_z1", links, joints)
}

/// The arm chain of [`aliengo_z1`], from `link00` to the flange `link06` (the end effector of
/// the paper's IK; the mount offset is kept apart, see [`arm_mount`]).
pub fn aliengo_z1_arm_chain() -> Chain {
    chain(&aliengo_z1(), "link00", "link06")
}

pub(crate) fn build(name: &str, links: Vec<Link>, joints: Vec<Joint>) -> RobotModel {
    match RobotModel::new(name, links, joints) {
        Ok(m) => m,
        // The built-in tables are constants checked by the test suite.
        Err(e) => unreachable!("built-in model '{name}' is inconsistent: {e}"),
    }
}

pub(crate) fn chain(model: &RobotModel, base: &str, tip: &str) -> Chain {
    let c: Result<Chain> = Chain::from_model(model, base, tip);
    match c {
        Ok(c) => c,
        Err(e) => unreachable!(
            "built-in chain {base}->{tip} of '{}' is invalid: {e}",
            model.name()
        ),
    }
}

/// A link with mass properties given as URDF entries `[ixx, ixy, ixz, iyy, iyz, izz]` about a
/// COM at `com` (axes of the link frame), and its collision shapes.
pub(crate) fn link(
    name: &str,
    mass: Real,
    com: [Real; 3],
    inertia: [Real; 6],
    collisions: Vec<Collision>,
) -> Link {
    Link {
        name: name.into(),
        inertial: Some(Inertial::from_urdf_entries(
            mass,
            Vec3::from(com),
            &Mat3::identity(),
            inertia,
        )),
        collisions,
    }
}

/// A movable joint with zero-rpy origin `xyz` in the parent.
#[allow(clippy::too_many_arguments)]
pub(crate) fn joint(
    name: &str,
    kind: JointKind,
    parent: &str,
    child: &str,
    xyz: [Real; 3],
    axis: [Real; 3],
    limits: Limits,
    effort_velocity: [Real; 2],
    damping_friction: [Real; 2],
) -> Joint {
    Joint {
        name: name.into(),
        kind,
        parent: parent.into(),
        child: child.into(),
        origin: pose_from_xyz_rpy(xyz, [0.0; 3]),
        axis: Vec3::from(axis),
        limits,
        effort: effort_velocity[0],
        velocity: effort_velocity[1],
        damping: damping_friction[0],
        friction: damping_friction[1],
    }
}

/// A collision shape at `xyz`/`rpy` in its link.
pub(crate) fn collision(shape: super::model::Shape, xyz: [Real; 3], rpy: [Real; 3]) -> Collision {
    Collision {
        origin: pose_from_xyz_rpy(xyz, rpy),
        shape,
    }
}
