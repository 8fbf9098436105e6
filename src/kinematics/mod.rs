//! Kinematics of the legged manipulator: Lie groups, PoE chains, URDF import, built-in robots,
//! the paper's Algorithm-1 IK and the feasible-state function `FS`.
//!
//! Data flow: [`RobotModel`] (URDF or [`robots`]) → [`Chain`] (PoE screws) → FK / Jacobians →
//! [`ik`] → [`ArmFeasibility`]. Twists are ordered `(ω, v)` everywhere (see [`se3`]).

pub(crate) mod chain;
mod compose;
mod feasibility;
mod fk;
pub mod ik;
mod jacobian;
pub mod mesh;
mod model;
pub mod robots;
mod sampling;
pub mod se3;
pub mod so3;
mod urdf;

pub use self::chain::{Chain, ChainJoint, MAX_DOF};
pub use self::feasibility::{ArmFeasibility, Feasibility};
pub use self::ik::{IkOptions, IkReport, IkSolution, LimitColumns};
pub use self::mesh::{DroppedMesh, MeshReport, MeshResolver, MissingMeshes};
pub use self::model::{Collision, Inertial, Joint, JointKind, Limits, Link, RobotModel, Shape};
pub use self::sampling::FkTargets;
