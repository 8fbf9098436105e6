//! What one world reads out after a control step, and the state a world is reset to.

use super::randomization::Disturbance;
use crate::error::{Error, Result};
use crate::math::{Pose, Real, Vec3};
use serde::{Deserialize, Serialize};

/// The state a world is (re)built in: floating base and joints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvState {
    /// Trunk pose in the world (z up).
    pub trunk_pose: Pose,
    /// Trunk linear velocity of the trunk frame origin, world frame \[m/s\].
    pub trunk_lin_vel: Vec3,
    /// Trunk angular velocity, world frame \[rad/s\].
    pub trunk_ang_vel: Vec3,
    /// Joint positions, [`super::SimRobot::joints`] order [rad or m].
    pub q: Vec<Real>,
    /// Joint velocities [rad/s or m/s].
    pub qd: Vec<Real>,
}

impl EnvState {
    /// Checks lengths against `dof` and finiteness; the error names the field.
    pub fn validate(&self, dof: usize) -> Result<()> {
        if self.q.len() != dof || self.qd.len() != dof {
            return Err(Error::Shape {
                what: "EnvState q / qd".into(),
                expected: format!("{dof} entries each (the actuated joints)"),
                got: format!("{} / {}", self.q.len(), self.qd.len()),
            });
        }
        let pose_ok = self
            .trunk_pose
            .to_homogeneous()
            .iter()
            .all(|x| x.is_finite());
        let finite = |v: &[Real]| v.iter().all(|x| x.is_finite());
        for (name, ok) in [
            ("trunk_pose", pose_ok),
            ("trunk_lin_vel", finite(self.trunk_lin_vel.as_slice())),
            ("trunk_ang_vel", finite(self.trunk_ang_vel.as_slice())),
            ("q", finite(&self.q)),
            ("qd", finite(&self.qd)),
        ] {
            if !ok {
                return Err(Error::NonFinite {
                    what: format!("EnvState.{name}"),
                    value: "NaN or infinite entry".into(),
                });
            }
        }
        Ok(())
    }
}

/// Per-foot contact readout.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FootReadout {
    /// In contact with the ground at the end of the control step.
    pub contact: bool,
    /// Mean normal force over the control step \[N\].
    pub normal_force: Real,
    /// Normal impulse over the control step in which the foot touched down [N·s]; 0 otherwise.
    pub touchdown_impulse: Real,
    /// Horizontal speed of the foot while in contact \[m/s\]; 0 in the air.
    pub slip_speed: Real,
    /// Height of the foot sphere's lowest point above the ground \[m\].
    pub clearance: Real,
    /// Seconds since the foot left the ground (0 while in contact).
    pub air_time: Real,
    /// Duration of the last completed swing, reported on the touchdown step \[s\]; 0 otherwise.
    pub touchdown_air_time: Real,
    /// Seconds since the foot touched down (0 in the air).
    pub contact_time: Real,
    /// Foot sphere centre, world frame \[m\].
    pub position: Vec3,
}

/// Contacts other than the feet on the ground, counted as penetrating contact points.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CollisionCounts {
    /// Arm link against trunk or leg.
    pub arm_body: u32,
    /// Trunk against the ground.
    pub trunk_ground: u32,
    /// Leg or arm link (not a foot) against the ground.
    pub link_ground: u32,
}

impl CollisionCounts {
    /// All non-foot contact points (the paper's `Σ c_i`).
    pub fn total(&self) -> u32 {
        self.arm_body + self.trunk_ground + self.link_ground
    }
}

/// Everything one world reports after a control step. Vectors are world frame unless the
/// name says `body` (trunk frame).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Readout {
    /// Trunk pose.
    pub trunk_pose: Pose,
    /// Linear velocity of the trunk frame origin, world frame.
    pub trunk_lin_vel: Vec3,
    /// Angular velocity, world frame.
    pub trunk_ang_vel: Vec3,
    /// Linear velocity in the trunk frame.
    pub trunk_lin_vel_body: Vec3,
    /// Angular velocity in the trunk frame.
    pub trunk_ang_vel_body: Vec3,
    /// Gravity direction in the trunk frame, `Rᵀ (0, 0, −1)`.
    pub projected_gravity: Vec3,
    /// Roll \[rad\] (x-y-z extrinsic Euler angles of the trunk).
    pub roll: Real,
    /// Pitch \[rad\].
    pub pitch: Real,
    /// Joint positions.
    pub q: Vec<Real>,
    /// Joint velocities.
    pub qd: Vec<Real>,
    /// Joint accelerations, `(q̇_t − q̇_{t−1}) / T_control`.
    pub qdd: Vec<Real>,
    /// Applied joint torques of the last substep [N·m].
    pub tau: Vec<Real>,
    /// Torque rate, `(τ_t − τ_{t−1}) / T_control` [N·m/s].
    pub tau_dot: Vec<Real>,
    /// End-effector pose from the kinematics (trunk pose × arm FK of `q`).
    pub ee_pose: Pose,
    /// End-effector pose in the trunk frame.
    pub ee_pose_body: Pose,
    /// Linear velocity of the EE frame origin (kinematics: the trunk twist propagated through
    /// `q̇`, [`super::SimRobot::body_twists`]).
    pub ee_lin_vel: Vec3,
    /// Angular velocity of the EE (kinematics).
    pub ee_ang_vel: Vec3,
    /// Feet in [`super::SimRobot::feet`] order.
    pub feet: Vec<FootReadout>,
    /// Non-foot contacts.
    pub collisions: CollisionCounts,
    /// The external wrenches applied during the step.
    pub disturbance: Disturbance,
}
