//! Differentiable kinematics on candle tensors, the soft feasibility term, and
//! physics-constrained output layers.
//!
//! - [`TensorChain`]: batched PoE FK from tensor ops (any device, `F32`/`F64`);
//! - [`lie`]: batched SE(3) log, `⊖`, inverses and the 6-D rotation map;
//! - [`FkOp`]: the same FK as a candle `CustomOp` whose forward and backward run the nalgebra
//!   kernels of [`crate::kinematics`] in parallel (CPU);
//! - [`JointLimitHead`], [`IkLayer`]: output layers whose results respect the joint limits and the
//!   arm's kinematics (the paper's future work on physics-obeying network outputs);
//! - [`SoftFeasibility`]: `F_soft(trunk, target) ∈ (0, 1]`, a gradient-providing companion of `FS`;

mod chain;
mod fk_op;
mod layers;
pub mod lie;
mod soft_feasibility;

pub use self::chain::{TensorChain, poses_from_tensor, poses_to_tensor};
pub use self::fk_op::FkOp;
pub use self::layers::{IkLayer, JointLimitHead};
pub use self::soft_feasibility::{RhoSquaredOp, SoftFeasibility, SoftFeasibilityOptions};
