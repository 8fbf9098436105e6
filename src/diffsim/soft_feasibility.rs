//! A soft, differentiable feasibility term `F_soft(trunk pose, target) ∈ (0, 1]` next to the
//! binary `FS` of the paper.
//!
//! # Formula
//!
//! With `x = ᴮT = (ᵂT_trunk · mount)⁻¹ ᵂT` the target in the arm base,
//!
//! `q*(x) = argmin_{q ∈ Θ_arm} ½ e(q, x)ᵀ W e(q, x)`,  `e(q, x) = x ⊖ FK(q) = log(FK(q)⁻¹ x)`,
//!
//! `ρ(x)² = e(q*, x)ᵀ W e(q*, x)` (the weighted distance from the target to the arm's reachable
//! set, in exponential coordinates), and
//!
//! `F_soft(x) = exp(-(√(ρ² + κ²) - κ) / σ)`.
//!
//! `q*` is found by the Algorithm-1 iteration run as a box-constrained Levenberg–Marquardt
//! minimiser ([`ik::minimize_batch`]: `λ = ½δ`, active-set column zeroing, clamping), warm-started
//! from the previous solution. The gradient then needs no unrolling: by the envelope theorem
//! `∇ₓ ρ²(x) = ∂ₓ [eᵀWe](q*, x)` at fixed `q*`, so `F_soft` is evaluated with tensor ops on `x`
//! and a constant `FK(q*)`, and candle's autograd carries the gradient to whatever produced `x`
//! (trunk height, pitch, target…).
//!
//! # When the gradient is exact
//!
//! Exactly where the minimiser's final iterate is a stationary point of the box-constrained
//! problem: every joint off its bounds has zero gradient `gᵢ = ((J_l(e)⁻¹ J_b)ᵀ W e)ᵢ` (the step
//! uses the exact residual Jacobian, `dexp⁻¹` included, so such fixed points are true stationary
//! points even when `e ≠ 0`), and every joint on a bound is held there by its own gradient. Then
//! the gradient matches central differences of `F_soft` to `1e-9 + 1e-6·|fd|` at any distance
//! from the reachable set (34 of 40 random cases at offsets 0–0.6 m, 8 of them far outside it:
//! `lean_gradient_matches_finite_differences_at_offsets_up_to_60_cm`). The iteration can also
//! *stall*: a joint on a bound whose gradient points inward is freed, the coupled
//! Levenberg–Marquardt step pushes it outward, the clamp puts it back, and the joints off the
//! bound stop with a nonzero gradient. There `q*` still moves smoothly with `x`, and the
//! envelope gradient misses `∂f/∂q · dq*/dx` (5 of the 40 cases, errors up to the gradient's own
//! size). Stalls need joints on their bounds, which is why they are met away from the reachable
//! set.
//!
//! # Why this form
//!
//! - It separates `FS = 1` from `FS = 0` by construction: `FS = 1` needs `½ρ² ≤ 10⁻³` (a reachable
//!   target), and `F_soft` decreases monotonically in `ρ`.
//! - The pseudo-Huber distance `√(ρ² + κ²) - κ` is smooth at `ρ = 0` (zero, finite gradient at zero
//!   error) and linear for `ρ ≫ κ`, so `F_soft` decays like `exp(-ρ/σ)`: far targets still get a
//!   useful gradient, unlike `exp(-ρ²/σ²)`.
//! - `κ = √(2·10⁻³) ≈ 0.0447` is the radius of the paper's IK tolerance; `σ = 0.1` makes `F_soft`
//!   fall to `e⁻¹` about 14 cm (or 0.14 rad) outside the reachable set.
//! - The inner solve is the same kernel as `FS`, so a reward term costs one warm-started IK per env.

use crate::diffsim::lie;
use crate::diffsim::{poses_from_tensor, poses_to_tensor};
use crate::error::{Error, Result};
use crate::kinematics::se3;
use crate::kinematics::{Chain, IkOptions, IkReport, LimitColumns, ik};
use crate::math::{Pose, Real, Twist};
use candle_core::{DType, Tensor};
use serde::{Deserialize, Serialize};

/// Parameters of [`SoftFeasibility`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SoftFeasibilityOptions {
    /// Decay length `σ` of `F_soft` in weighted exponential coordinates. Default 0.1.
    pub sigma: Real,
    /// Smoothing radius `κ` of the pseudo-Huber distance. Default `√(2·10⁻³)` (the FS tolerance).
    pub kappa: Real,
    /// Diagonal of `W`, ordered `(ω, v)`. Default all ones (as the FS IK).
    pub weights: [Real; 6],
    /// Iterations of the inner minimiser (it stops early once a step moves no joint by 1e-12).
    /// Default 100.
    pub max_iterations: usize,
    /// Levenberg–Marquardt damping offset `δ` (damping `½δ`). Default 2e-3.
    pub delta: Real,
}

impl Default for SoftFeasibilityOptions {
    fn default() -> Self {
        SoftFeasibilityOptions {
            sigma: 0.1,
            kappa: (2e-3f64).sqrt(),
            weights: [1.0; 6],
            max_iterations: 100,
            delta: 2e-3,
        }
    }
}

impl SoftFeasibilityOptions {
    fn ik_options(&self) -> IkOptions {
        IkOptions {
            max_iterations: self.max_iterations,
            weights: self.weights,
            delta: self.delta,
            error_damping: 0.0,
            limit_columns: LimitColumns::ZeroIfOutward,
            clamp_to_limits: true,
            ..IkOptions::default()
        }
    }
}

/// `F_soft` of one (trunk, target) pair and its gradient with respect to the trunk pose, from
/// [`SoftFeasibility::evaluate_with_lean`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SoftPoint {
    /// `F_soft ∈ (0, 1]`.
    pub value: Real,
    /// `ρ²`, the weighted squared distance to the reachable set.
    pub rho2: Real,
    /// `∂F_soft/∂δ` for a body-frame trunk perturbation `ᵂT_trunk → ᵂT_trunk · exp(δ)`,
    /// ordered `(ω, v)`: the direction the trunk should lean or move, in its own frame, to make
    /// the target more reachable ("lean direction").
    pub trunk_gradient: Twist,
}

/// The soft feasibility term for one arm on a trunk.
#[derive(Clone, Debug)]
pub struct SoftFeasibility {
    chain: Chain,
    mount: Pose,
    options: SoftFeasibilityOptions,
}

impl SoftFeasibility {
    /// `chain`: the arm from its base to the end effector; `mount`: the arm base in the trunk frame.
    pub fn new(chain: Chain, mount: Pose, options: SoftFeasibilityOptions) -> Result<Self> {
        if !(options.sigma > 0.0 && options.kappa > 0.0) {
            return Err(Error::InvalidArgument {
                what: "SoftFeasibilityOptions".into(),
                message: format!(
                    "sigma and kappa must be > 0, got {} and {}",
                    options.sigma, options.kappa
                ),
            });
        }
        options.ik_options().validate()?;
        Ok(SoftFeasibility {
            chain,
            mount,
            options,
        })
    }

    /// The built-in Aliengo + Z1 with default options.
    pub fn aliengo_z1() -> Self {
        SoftFeasibility {
            chain: crate::kinematics::robots::aliengo_z1_arm_chain(),
            mount: crate::kinematics::robots::arm_mount(),
            options: SoftFeasibilityOptions::default(),
        }
    }

    /// The arm chain.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// The arm base in the trunk frame.
    pub fn mount(&self) -> &Pose {
        &self.mount
    }

    /// The parameters `σ`, `κ`, `W` and the inner minimiser's.
    pub fn options(&self) -> &SoftFeasibilityOptions {
        &self.options
    }

    /// `x = (ᵂT_trunk · mount)⁻¹ · ᵂT` on tensors: trunk poses and targets `(B, 4, 4)`.
    pub fn target_in_arm_base(
        &self,
        trunk_world: &Tensor,
        target_world: &Tensor,
    ) -> Result<Tensor> {
        let m = poses_to_tensor(&[self.mount], trunk_world.device(), trunk_world.dtype())?;
        let base = trunk_world.broadcast_matmul(&m)?;
        Ok(lie::pose_inverse(&base)?.matmul(target_world)?)
    }

    /// Inner solve: `q*` for each arm-base target (values only). `q_warm` `(B, n)` holds the warm
    /// starts on entry and `q*` on exit.
    pub fn solve(&self, targets_base: &[Pose], q_warm: &mut [Real]) -> Result<Vec<IkReport>> {
        let start = q_warm.to_vec();
        ik::minimize_batch(
            &self.chain,
            targets_base,
            &start,
            &self.options.ik_options(),
            q_warm,
        )
    }

    /// `F_soft (B,)` for arm-base targets `x (B, 4, 4)` at the minimisers `q_star (B, n)`;
    /// differentiable in `x` (envelope theorem). On the CPU `ρ²` and its gradient come from the
    /// nalgebra kernels ([`RhoSquaredOp`]); on other devices from tensor ops
    /// ([`SoftFeasibility::value_at_tensor_ops`]).
    pub fn value_at(&self, x: &Tensor, q_star: &[Real]) -> Result<Tensor> {
        if !x.device().is_cpu() {
            return self.value_at_tensor_ops(x, q_star);
        }
        let reached = self.reached_poses(x.dim(0)?, q_star)?;
        let op = RhoSquaredOp {
            reached: std::sync::Arc::new(reached),
            weights: self.options.weights,
        };
        let rho2 = x.contiguous()?.apply_op1(op)?;
        self.squash(&rho2)
    }

    /// `FK(q*)` for `b` minimisers given row-major in `q_star`.
    fn reached_poses(&self, b: usize, q_star: &[Real]) -> Result<Vec<Pose>> {
        let n = self.chain.dof();
        if q_star.len() != b * n {
            return Err(Error::len_mismatch(
                "soft feasibility q_star (B x n)",
                b * n,
                q_star.len(),
            ));
        }
        Ok(q_star
            .chunks(n.max(1))
            .map(|q| self.chain.forward_unchecked(q))
            .collect())
    }

    fn squash(&self, rho2: &Tensor) -> Result<Tensor> {
        let k = self.options.kappa;
        let dist = rho2.affine(1.0, k * k)?.sqrt()?.affine(1.0, -k)?;
        Ok(dist.affine(-1.0 / self.options.sigma, 0.0)?.exp()?)
    }

    /// [`SoftFeasibility::value_at`] built from candle tensor ops only (any device).
    pub fn value_at_tensor_ops(&self, x: &Tensor, q_star: &[Real]) -> Result<Tensor> {
        let reached = self.reached_poses(x.dim(0)?, q_star)?;
        let reached = poses_to_tensor(&reached, x.device(), x.dtype())?;
        let e = lie::ominus(x, &reached)?;
        let w = Tensor::new(&self.options.weights, x.device())?
            .to_dtype(x.dtype())?
            .reshape((1, 6))?;
        let rho2 = e.sqr()?.broadcast_mul(&w)?.sum(1)?;
        self.squash(&rho2)
    }

    /// `F_soft` and its trunk gradient for world-frame trunk poses and targets, batched with
    /// rayon and without tensors (the training path). `q_warm` `(B, n)` holds the warm starts on
    /// entry and the minimisers `q*` on exit. The gradient is the envelope-theorem one the
    /// candle path differentiates ([`SoftFeasibility::evaluate`]'s backward, same kernel):
    /// `∂F/∂δ = F'(ρ²) · (−Ad_{(M x)⁻¹})ᵀ ∂ρ²/∂δₓ`, `F'(ρ²) = −F / (2σ√(ρ² + κ²))`.
    pub fn evaluate_with_lean(
        &self,
        trunks_world: &[Pose],
        targets_world: &[Pose],
        q_warm: &mut [Real],
    ) -> Result<Vec<SoftPoint>> {
        if trunks_world.len() != targets_world.len() {
            return Err(Error::len_mismatch(
                "soft feasibility trunk poses (one per target)",
                targets_world.len(),
                trunks_world.len(),
            ));
        }
        let xs: Vec<Pose> = trunks_world
            .iter()
            .zip(targets_world)
            .map(|(a, g)| (a * self.mount).inverse() * g)
            .collect();
        self.solve(&xs, q_warm)?;
        let reached = self.reached_poses(xs.len(), q_warm)?;
        let w = Twist::from_column_slice(&self.options.weights);
        let (k, sigma) = (self.options.kappa, self.options.sigma);
        Ok(xs
            .iter()
            .zip(&reached)
            .map(|(x, t)| {
                let (rho2, gx) = rho2_and_tangent_grad(x, t, &w);
                let root = (rho2 + k * k).sqrt();
                let value = (-(root - k) / sigma).exp();
                let d_rho2 = -value / (2.0 * sigma * root);
                let g_trunk = -(se3::adjoint(&(self.mount * x).inverse()).transpose() * gx);
                SoftPoint {
                    value,
                    rho2,
                    trunk_gradient: g_trunk * d_rho2,
                }
            })
            .collect())
    }

    /// `F_soft (B,)` for trunk poses and world targets `(B, 4, 4)`: moves the targets into the arm
    /// base, solves for `q*` (warm start in `q_warm`, updated), and returns the differentiable value.
    /// On the CPU the whole residual is one custom op; elsewhere tensor ops are used.
    pub fn evaluate(
        &self,
        trunk_world: &Tensor,
        target_world: &Tensor,
        q_warm: &mut [Real],
    ) -> Result<Tensor> {
        if trunk_world.dims() != target_world.dims()
            || trunk_world.rank() != 3
            || trunk_world.dims()[1..] != [4, 4]
        {
            return Err(Error::Shape {
                what: "soft feasibility trunk/target tensors".into(),
                expected: "two (B, 4, 4) tensors".into(),
                got: format!("{:?} and {:?}", trunk_world.dims(), target_world.dims()),
            });
        }
        let n = self.chain.dof();
        let b = trunk_world.dim(0)?;
        if q_warm.len() != b * n {
            return Err(Error::len_mismatch(
                "soft feasibility q_warm (B x n)",
                b * n,
                q_warm.len(),
            ));
        }
        if !trunk_world.device().is_cpu() {
            let x = self.target_in_arm_base(trunk_world, target_world)?;
            let xs = poses_from_tensor(&x.detach().to_dtype(DType::F64)?)?;
            self.solve(&xs, q_warm)?;
            return self.value_at_tensor_ops(&x, q_warm);
        }
        let trunks = tensor_poses(trunk_world)?;
        let targets = tensor_poses(target_world)?;
        let xs: Vec<Pose> = trunks
            .iter()
            .zip(&targets)
            .map(|(a, g)| (a * self.mount).inverse() * g)
            .collect();
        self.solve(&xs, q_warm)?;
        let reached = self.reached_poses(b, q_warm)?;
        let op = TrunkTargetRhoSquaredOp {
            reached: std::sync::Arc::new(reached),
            mount: self.mount,
            weights: self.options.weights,
        };
        let rho2 = trunk_world
            .contiguous()?
            .apply_op2(&target_world.contiguous()?, op)?;
        self.squash(&rho2)
    }
}

/// `ρ² = eᵀWe` and its tangent gradient `∂ρ²/∂δ = 2 J_l(-e)⁻ᵀ W e` for a body perturbation
/// `x → x·exp(δ)` (`e → e + J_r(e)⁻¹ δ`, `J_r(e) = J_l(-e)`), with `e = log(T*⁻¹ x)`.
fn rho2_and_tangent_grad(x: &Pose, reached: &Pose, w: &Twist) -> (Real, Twist) {
    let e = se3::ominus(x, reached);
    let we = e.component_mul(w);
    (
        e.dot(&we),
        se3::left_jacobian_inverse(&(-e)).transpose() * we * 2.0,
    )
}

/// Reads a contiguous `F32`/`F64` CPU storage of `(B, 4, 4)` row-major poses.
fn read_poses(
    storage: &candle_core::CpuStorage,
    layout: &candle_core::Layout,
) -> candle_core::Result<Vec<Pose>> {
    use candle_core::CpuStorage;
    let (start, end) = layout
        .contiguous_offsets()
        .ok_or_else(|| candle_core::Error::Msg("pose tensor must be contiguous".into()))?;
    let data: Vec<f64> = match storage {
        CpuStorage::F64(v) => v[start..end].to_vec(),
        CpuStorage::F32(v) => v[start..end].iter().map(|&x| x as f64).collect(),
        _ => candle_core::bail!("pose tensors must be F32 or F64"),
    };
    Ok(data.chunks(16).map(super::chain::pose_from_rows).collect())
}

fn tensor_poses(t: &Tensor) -> candle_core::Result<Vec<Pose>> {
    let v: Vec<f64> = t.to_dtype(DType::F64)?.flatten_all()?.to_vec1()?;
    Ok(v.chunks(16).map(super::chain::pose_from_rows).collect())
}

fn storage_like(values: Vec<f64>, like: &candle_core::CpuStorage) -> candle_core::CpuStorage {
    match like {
        candle_core::CpuStorage::F32(_) => {
            candle_core::CpuStorage::F32(values.into_iter().map(|x| x as f32).collect())
        }
        _ => candle_core::CpuStorage::F64(values),
    }
}

fn matrix_grads(poses: &[Pose], tangent: &[Twist], like: &Tensor) -> candle_core::Result<Tensor> {
    let mut out = Vec::with_capacity(poses.len() * 16);
    for (p, g) in poses.iter().zip(tangent) {
        let m = super::tangent_grad_to_matrix(p, g);
        for r in 0..4 {
            for c in 0..4 {
                out.push(m[(r, c)]);
            }
        }
    }
    Tensor::from_vec(out, like.shape(), like.device())?.to_dtype(like.dtype())
}

/// `ρ²(x) = e(x)ᵀ W e(x)`, `e = log(T*⁻¹ x)` at fixed reached poses `T*`, as a CPU custom op on
/// arm-base targets `x (B, 4, 4)`; backward `∂ρ²/∂δ = 2 J_l(-e)⁻ᵀ W e` mapped to a matrix gradient.
#[derive(Clone)]
pub struct RhoSquaredOp {
    reached: std::sync::Arc<Vec<Pose>>,
    weights: [Real; 6],
}

impl candle_core::CustomOp1 for RhoSquaredOp {
    fn name(&self) -> &'static str {
        "pfg-rho-squared"
    }

    fn cpu_fwd(
        &self,
        storage: &candle_core::CpuStorage,
        layout: &candle_core::Layout,
    ) -> candle_core::Result<(candle_core::CpuStorage, candle_core::Shape)> {
        let w = Twist::from_column_slice(&self.weights);
        let out: Vec<f64> = read_poses(storage, layout)?
            .iter()
            .zip(self.reached.iter())
            .map(|(x, t)| rho2_and_tangent_grad(x, t, &w).0)
            .collect();
        let b = out.len();
        Ok((storage_like(out, storage), candle_core::Shape::from((b,))))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let w = Twist::from_column_slice(&self.weights);
        let xs = tensor_poses(arg)?;
        let g: Vec<f64> = grad_res.to_dtype(DType::F64)?.to_vec1()?;
        let tangent: Vec<Twist> = xs
            .iter()
            .zip(self.reached.iter())
            .zip(&g)
            .map(|((x, t), gk)| rho2_and_tangent_grad(x, t, &w).1 * *gk)
            .collect();
        Ok(Some(matrix_grads(&xs, &tangent, arg)?))
    }
}

/// `ρ²` from world-frame trunk poses `A` and targets `G` (both `(B, 4, 4)`) in one CPU op, with
/// `x = M⁻¹ A⁻¹ G` (`M` the mount). Backward: a target perturbation `G → G exp(δ)` moves `x` by
/// `δ`; a trunk perturbation `A → A exp(δ)` moves it by `-Ad_{(M x)⁻¹} δ`.
#[derive(Clone)]
struct TrunkTargetRhoSquaredOp {
    reached: std::sync::Arc<Vec<Pose>>,
    mount: Pose,
    weights: [Real; 6],
}

impl candle_core::CustomOp2 for TrunkTargetRhoSquaredOp {
    fn name(&self) -> &'static str {
        "pfg-trunk-target-rho-squared"
    }

    fn cpu_fwd(
        &self,
        s1: &candle_core::CpuStorage,
        l1: &candle_core::Layout,
        s2: &candle_core::CpuStorage,
        l2: &candle_core::Layout,
    ) -> candle_core::Result<(candle_core::CpuStorage, candle_core::Shape)> {
        let w = Twist::from_column_slice(&self.weights);
        let trunks = read_poses(s1, l1)?;
        let targets = read_poses(s2, l2)?;
        let out: Vec<f64> = trunks
            .iter()
            .zip(&targets)
            .zip(self.reached.iter())
            .map(|((a, g), t)| rho2_and_tangent_grad(&((a * self.mount).inverse() * g), t, &w).0)
            .collect();
        let b = out.len();
        Ok((storage_like(out, s1), candle_core::Shape::from((b,))))
    }

    fn bwd(
        &self,
        trunk: &Tensor,
        target: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let w = Twist::from_column_slice(&self.weights);
        let trunks = tensor_poses(trunk)?;
        let targets = tensor_poses(target)?;
        let g: Vec<f64> = grad_res.to_dtype(DType::F64)?.to_vec1()?;
        let mut gt = Vec::with_capacity(g.len());
        let mut ga = Vec::with_capacity(g.len());
        for k in 0..g.len() {
            let x = (trunks[k] * self.mount).inverse() * targets[k];
            let gx = rho2_and_tangent_grad(&x, &self.reached[k], &w).1 * g[k];
            gt.push(gx);
            ga.push(-(se3::adjoint(&(self.mount * x).inverse()).transpose() * gx));
        }
        Ok((
            Some(matrix_grads(&trunks, &ga, trunk)?),
            Some(matrix_grads(&targets, &gt, target)?),
        ))
    }
}
