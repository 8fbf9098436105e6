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
//! - [`feasible_trunk_pose`]: the trunk height, roll and pitch that make a target reachable
//!   (argmin's L-BFGS on `−log F_soft`);

mod chain;
mod fk_op;
mod layers;
pub mod lie;
mod soft_feasibility;
mod trunk_search;

pub use self::chain::{TensorChain, pose_from_rows, poses_from_tensor, poses_to_tensor};
pub use self::fk_op::FkOp;
pub use self::layers::{IkLayer, JointLimitHead};
pub use self::soft_feasibility::{
    RhoSquaredOp, SoftFeasibility, SoftFeasibilityOptions, SoftPoint,
};
pub use self::trunk_search::{
    PathRecorder, TrunkSearch, TrunkSearchOptions, TrunkSearchPoint, TrunkSearchState,
    feasible_trunk_pose, feasible_trunk_pose_observed, trunk_cost,
};

/// The matrix gradient `G = P⁻ᵀ [[½[g_ω], g_v], [0, 0]]` of a scalar whose derivative along the
/// body perturbations `P → P·exp(δ)` is `g · δ`: then `⟨G, P·[δ]⟩ = g · δ` for every tangent
/// direction, so candle's autograd can carry `g` to whatever produced `P` (which stays on SE(3)).
pub(crate) fn tangent_grad_to_matrix(
    p: &crate::math::Pose,
    g: &crate::math::Twist,
) -> crate::math::Mat4 {
    use crate::kinematics::{se3, so3};
    let mut h = crate::math::Mat4::zeros();
    h.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(so3::hat(&se3::angular(g)) * 0.5));
    h.fixed_view_mut::<3, 1>(0, 3).copy_from(&se3::linear(g));
    p.inverse().to_homogeneous().transpose() * h
}
