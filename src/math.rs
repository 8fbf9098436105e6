//! Numeric aliases used across the crate, defined in one place.
//!
//! Every public signature uses these names instead of bare `f64` or nalgebra generics, so the
//! scalar type and the pose representation can be read (and changed) here.
//!
//! Conventions:
//! - lengths in metres, angles in radians, masses in kilograms, torques in N·m;
//! - a [`Pose`] `T_ab` maps coordinates in frame `b` to frame `a` (`p_a = T_ab · p_b`);
//! - a [`Twist`] is ordered **angular first**: `ξ = (ω, v)` (see [`crate::kinematics::se3`]).

use nalgebra as na;

/// Scalar type of the kinematics, simulator state and rewards.
pub type Real = f64;
/// A 3-vector (position, axis, angular velocity…).
pub type Vec3 = na::Vector3<Real>;
/// A 3×3 matrix.
pub type Mat3 = na::Matrix3<Real>;
/// A 4×4 homogeneous matrix.
pub type Mat4 = na::Matrix4<Real>;
/// A 6×6 matrix (adjoints, damped normal matrices).
pub type Mat6 = na::Matrix6<Real>;
/// An element of SO(3) stored as a rotation matrix.
pub type Rot3 = na::Rotation3<Real>;
/// An element of SE(3): rotation matrix plus translation.
pub type Pose = na::IsometryMatrix3<Real>;
/// A twist or an element of se(3) in exponential coordinates, ordered `(ω, v)`.
pub type Twist = na::Vector6<Real>;
/// A 6×n geometric Jacobian; column `i` is the twist of joint `i` (ordering `(ω, v)`).
pub type Jacobian = na::Matrix6xX<Real>;
/// Scalar type of the neural networks, rollout buffers and PPO statistics (`src/rl`).
pub type NnReal = f32;
/// A dynamically sized vector (joint configurations).
pub type DVec = na::DVector<Real>;

/// Builds a [`Pose`] from a translation and URDF roll-pitch-yaw angles
/// (`R = Rz(yaw) · Ry(pitch) · Rx(roll)`, the URDF `<origin rpy>` convention).
pub fn pose_from_xyz_rpy(xyz: [Real; 3], rpy: [Real; 3]) -> Pose {
    Pose::from_parts(
        na::Translation3::new(xyz[0], xyz[1], xyz[2]),
        Rot3::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}
