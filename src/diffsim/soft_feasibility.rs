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
//! `∇ₓ ρ²(x) = ∂ₓ [eᵀWe](q*, x)` at fixed `q*` (exact at a converged minimiser, active joint
//! bounds included), so `F_soft` is evaluated with tensor ops on `x` and a constant `FK(q*)`, and
//! candle's autograd carries the gradient to whatever produced `x` (trunk height, pitch, target…).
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
use crate::kinematics::{Chain, IkOptions, IkReport, LimitColumns, ik};
use crate::math::{Pose, Real};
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
        let n = self.chain.dof();
        let b = x.dim(0)?;
        if q_star.len() != b * n {
            return Err(Error::len_mismatch(
                "soft feasibility q_star (B x n)",
                b * n,
                q_star.len(),
            ));
        }
        let reached: Vec<Pose> = q_star
            .chunks(n.max(1))
            .map(|q| self.chain.forward_unchecked(q))
            .collect();
        let op = RhoSquaredOp {
            reached: std::sync::Arc::new(reached),
            weights: self.options.weights,
        };
        let rho2 = x.contiguous()?.apply_op1(op)?;
        self.squash(&rho2)
    }

    fn squash(&self, rho2: &Tensor) -> Result<Tensor> {
        let k = self.options.kappa;
        let dist = rho2.affine(1.0, k * k)?.sqrt()?.affine(1.0, -k)?;
        Ok(dist.affine(-1.0 / self.options.sigma, 0.0)?.exp()?)
    }

    /// [`SoftFeasibility::value_at`] built from candle tensor ops only (any device).
    pub fn value_at_tensor_ops(&self, x: &Tensor, q_star: &[Real]) -> Result<Tensor> {
        let n = self.chain.dof();
        let b = x.dim(0)?;
        if q_star.len() != b * n {
            return Err(Error::len_mismatch(
                "soft feasibility q_star (B x n)",
                b * n,
                q_star.len(),
            ));
        }
        let reached: Vec<Pose> = q_star
            .chunks(n.max(1))
            .map(|q| self.chain.forward_unchecked(q))
            .collect();
        let reached = poses_to_tensor(&reached, x.device(), x.dtype())?;
        let e = lie::ominus(x, &reached)?;
        let w = Tensor::new(&self.options.weights, x.device())?
            .to_dtype(x.dtype())?
            .reshape((1, 6))?;
        let rho2 = e.sqr()?.broadcast_mul(&w)?.sum(1)?;
        self.squash(&rho2)
    }

    /// `F_soft (B,)` for trunk poses and world targets `(B, 4, 4)`: moves the targets into the arm
    /// base, solves for `q*` (warm start in `q_warm`, updated), and returns the differentiable value.
    pub fn evaluate(
        &self,
        trunk_world: &Tensor,
        target_world: &Tensor,
        q_warm: &mut [Real],
    ) -> Result<Tensor> {
        if trunk_world.dims() != target_world.dims() || trunk_world.rank() != 3 {
            return Err(Error::Shape {
                what: "soft feasibility trunk/target tensors".into(),
                expected: "two (B, 4, 4) tensors".into(),
                got: format!("{:?} and {:?}", trunk_world.dims(), target_world.dims()),
            });
        }
        let x = self.target_in_arm_base(trunk_world, target_world)?;
        let xs = poses_from_tensor(&x.detach().to_dtype(DType::F64)?)?;
        self.solve(&xs, q_warm)?;
        self.value_at(&x, q_warm)
    }
}

/// `ρ²(x) = e(x)ᵀ W e(x)`, `e = log(T*⁻¹ x)` at fixed reached poses `T*`, as a CPU custom op.
///
/// Backward: for `x → x·exp(δ)`, `e → e + J_r(e)⁻¹ δ` with `J_r(e) = J_l(-e)`, so
/// `∂ρ²/∂δ = 2 J_l(-e)⁻ᵀ W e`; the matrix gradient is `G = x⁻ᵀ [[½[g_ω], g_v], [0, 0]]`.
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
        use candle_core::CpuStorage;
        let (start, end) = layout
            .contiguous_offsets()
            .ok_or_else(|| candle_core::Error::Msg("rho-squared needs contiguous poses".into()))?;
        let data: Vec<f64> = match storage {
            CpuStorage::F64(v) => v[start..end].to_vec(),
            CpuStorage::F32(v) => v[start..end].iter().map(|&x| x as f64).collect(),
            _ => candle_core::bail!("rho-squared supports F32 and F64"),
        };
        let w = crate::math::Twist::from_column_slice(&self.weights);
        let out: Vec<f64> = data
            .chunks(16)
            .zip(self.reached.iter())
            .map(|(m, t)| {
                let e = crate::kinematics::se3::ominus(&pose_from_rows(m), t);
                e.component_mul(&e).dot(&w)
            })
            .collect();
        let b = out.len();
        let st = match storage {
            CpuStorage::F32(_) => CpuStorage::F32(out.into_iter().map(|x| x as f32).collect()),
            _ => CpuStorage::F64(out),
        };
        Ok((st, candle_core::Shape::from((b,))))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        use crate::kinematics::{se3, so3};
        let x: Vec<f64> = arg.to_dtype(DType::F64)?.flatten_all()?.to_vec1()?;
        let g: Vec<f64> = grad_res.to_dtype(DType::F64)?.flatten_all()?.to_vec1()?;
        let w = crate::math::Twist::from_column_slice(&self.weights);
        let mut out = vec![0.0; x.len()];
        for (k, o) in out.chunks_mut(16).enumerate() {
            let xp = pose_from_rows(&x[16 * k..16 * (k + 1)]);
            let e = se3::ominus(&xp, &self.reached[k]);
            let gd =
                se3::left_jacobian_inverse(&(-e)).transpose() * e.component_mul(&w) * (2.0 * g[k]);
            let mut h = crate::math::Mat4::zeros();
            h.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&(so3::hat(&se3::angular(&gd)) * 0.5));
            h.fixed_view_mut::<3, 1>(0, 3).copy_from(&se3::linear(&gd));
            let gm = xp.inverse().to_homogeneous().transpose() * h;
            for r in 0..4 {
                for c in 0..4 {
                    o[4 * r + c] = gm[(r, c)];
                }
            }
        }
        Ok(Some(
            Tensor::from_vec(out, arg.shape(), arg.device())?.to_dtype(arg.dtype())?,
        ))
    }
}

fn pose_from_rows(m: &[f64]) -> Pose {
    let h = crate::math::Mat4::from_row_slice(m);
    Pose::from_parts(
        nalgebra::Translation3::new(h[(0, 3)], h[(1, 3)], h[(2, 3)]),
        crate::math::Rot3::from_matrix_unchecked(h.fixed_view::<3, 3>(0, 0).into_owned()),
    )
}
