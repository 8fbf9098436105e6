//! Physics-constrained output layers: network outputs that obey the arm's kinematics.
//!
//! - [`JointLimitHead`]: squashes raw outputs into the joint ranges, `q = m + h·tanh(x)` with
//!   `m = (q_min + q_max)/2`, `h = (q_max - q_min)/2`; the output lies strictly inside
//!   `(q_min, q_max)` for every finite input and the map is smooth (continuous joints pass through).
//! - [`IkLayer`]: a network outputs an end-effector pose; the layer returns the arm joints reaching
//!   it (the Algorithm-1 iteration run as a converged minimiser, warm-started), and its backward
//!   pass gives the implicit-function gradient `dq* = J_b(q*)⁺ δ` for a body perturbation
//!   `x → x·exp(δ)` of the target (exact when the target is reached, Gauss–Newton otherwise).

use super::chain::pose_from_rows;
use crate::error::{Error, Result};
use crate::kinematics::{Chain, IkOptions, LimitColumns, MAX_DOF, ik};
use crate::math::{Mat6, Pose, Real, Twist};
use candle_core::{CpuStorage, CustomOp1, DType, Device, Layout, Shape, Tensor};
use rayon::prelude::*;
use std::sync::Arc;

/// Smooth squashing of `(B, n)` raw outputs into the joint limits of a chain.
#[derive(Clone, Debug)]
pub struct JointLimitHead {
    mid: Tensor,
    half: Tensor,
    bounded: Tensor,
}

impl JointLimitHead {
    /// The head for `chain`'s limits on `device`/`dtype`. Unbounded (continuous) joints are passed
    /// through unchanged.
    pub fn new(chain: &Chain, device: &Device, dtype: DType) -> Result<Self> {
        let n = chain.dof();
        let mut mid = Vec::with_capacity(n);
        let mut half = Vec::with_capacity(n);
        let mut bounded = Vec::with_capacity(n);
        for j in chain.joints() {
            let finite = j.limits.lower.is_finite() && j.limits.upper.is_finite();
            mid.push(if finite {
                0.5 * (j.limits.lower + j.limits.upper)
            } else {
                0.0
            });
            half.push(if finite {
                0.5 * (j.limits.upper - j.limits.lower)
            } else {
                1.0
            });
            bounded.push(if finite { 1u8 } else { 0u8 });
        }
        let t = |v: Vec<f64>| -> Result<Tensor> {
            Ok(Tensor::from_vec(v, (1, n), device)?.to_dtype(dtype)?)
        };
        Ok(JointLimitHead {
            mid: t(mid)?,
            half: t(half)?,
            bounded: Tensor::from_vec(bounded, (1, n), device)?,
        })
    }

    /// `q = m + h·tanh(x)` for bounded joints, `q = x` for unbounded ones; `x` is `(B, n)`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let n = self.mid.dim(1)?;
        if x.rank() != 2 || x.dim(1)? != n {
            return Err(Error::Shape {
                what: "JointLimitHead input".into(),
                expected: format!("(B, {n})"),
                got: format!("{:?}", x.dims()),
            });
        }
        let squashed = x
            .tanh()?
            .broadcast_mul(&self.half)?
            .broadcast_add(&self.mid)?;
        Ok(self
            .bounded
            .broadcast_as(x.shape())?
            .where_cond(&squashed, x)?)
    }
}

/// Damping of the pseudo-inverse in the IK layer's backward pass.
const BACKWARD_DAMPING: Real = 1e-10;

/// Differentiable inverse kinematics: target poses `(B, 4, 4)` in the arm base → joints `(B, n)`.
#[derive(Clone, Debug)]
pub struct IkLayer {
    chain: Arc<Chain>,
    options: IkOptions,
}

impl IkLayer {
    /// The layer for `chain`, with the minimiser form of Algorithm 1 (binding-set limit handling,
    /// Levenberg–Marquardt damping, at most `max_iterations` steps).
    pub fn new(chain: Chain, max_iterations: usize) -> Self {
        let options = IkOptions {
            max_iterations,
            error_damping: 0.0,
            limit_columns: LimitColumns::ZeroIfOutward,
            ..IkOptions::default()
        };
        IkLayer {
            chain: Arc::new(chain),
            options,
        }
    }

    /// Joints reaching `targets (B, 4, 4)` from the warm starts `q_start (B·n)`; differentiable
    /// in `targets` (CPU tensors, `F32` or `F64`).
    pub fn forward(&self, targets: &Tensor, q_start: &[Real]) -> Result<Tensor> {
        let n = self.chain.dof();
        let dims = targets.dims();
        if dims.len() != 3 || dims[1] != 4 || dims[2] != 4 {
            return Err(Error::Shape {
                what: "IkLayer targets".into(),
                expected: "(B, 4, 4)".into(),
                got: format!("{dims:?}"),
            });
        }
        if q_start.len() != dims[0] * n {
            return Err(Error::len_mismatch(
                "IkLayer q_start (B x n)",
                dims[0] * n,
                q_start.len(),
            ));
        }
        let op = IkOp {
            layer: self.clone(),
            q_start: Arc::new(q_start.to_vec()),
        };
        Ok(targets.contiguous()?.apply_op1(op)?)
    }
}

#[derive(Clone)]
struct IkOp {
    layer: IkLayer,
    q_start: Arc<Vec<Real>>,
}

impl CustomOp1 for IkOp {
    fn name(&self) -> &'static str {
        "pfg-ik-layer"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (start, end) = layout
            .contiguous_offsets()
            .ok_or_else(|| candle_core::Error::Msg("IkLayer needs contiguous targets".into()))?;
        let data: Vec<f64> = match storage {
            CpuStorage::F64(v) => v[start..end].to_vec(),
            CpuStorage::F32(v) => v[start..end].iter().map(|&x| x as f64).collect(),
            _ => candle_core::bail!("IkLayer supports F32 and F64 targets"),
        };
        let targets: Vec<Pose> = data.chunks(16).map(pose_from_rows).collect();
        let n = self.layer.chain.dof();
        let mut q = vec![0.0; targets.len() * n];
        ik::minimize_batch(
            &self.layer.chain,
            &targets,
            &self.q_start,
            &self.layer.options,
            &mut q,
        )
        .map_err(|e| candle_core::Error::Msg(e.to_string()))?;
        let out = match storage {
            CpuStorage::F32(_) => CpuStorage::F32(q.into_iter().map(|x| x as f32).collect()),
            _ => CpuStorage::F64(q),
        };
        Ok((out, Shape::from((targets.len(), n))))
    }

    /// `g_δ = (J Jᵀ + εI)⁻¹ J g_q` (so `dq = J⁺δ` ⇒ `g_δ = J⁺ᵀ g_q`), then the matrix gradient
    /// `G = x⁻ᵀ [[½[g_ω], g_v], [0, 0]]`, for which `⟨G, x·[δ]⟩ = g_δ · δ`.
    fn bwd(
        &self,
        arg: &Tensor,
        res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let x: Vec<f64> = arg.to_dtype(DType::F64)?.flatten_all()?.to_vec1()?;
        let q: Vec<f64> = res.to_dtype(DType::F64)?.flatten_all()?.to_vec1()?;
        let g: Vec<f64> = grad_res.to_dtype(DType::F64)?.flatten_all()?.to_vec1()?;
        let chain = &self.layer.chain;
        let n = chain.dof().max(1);
        let mut out = vec![0.0; x.len()];
        out.par_chunks_mut(16).enumerate().for_each(|(k, o)| {
            let mut cols = [Twist::zeros(); MAX_DOF];
            chain.forward_body_jacobian_into(&q[k * n..(k + 1) * n], &mut cols);
            let mut a = Mat6::identity() * BACKWARD_DAMPING;
            let mut jg = Twist::zeros();
            for (c, gi) in cols[..n].iter().zip(&g[k * n..(k + 1) * n]) {
                a.ger(1.0, c, c, 1.0);
                jg += c * *gi;
            }
            let gd = a
                .cholesky()
                .map(|ch| ch.solve(&jg))
                .unwrap_or_else(Twist::zeros);
            let gm = super::tangent_grad_to_matrix(&pose_from_rows(&x[16 * k..16 * (k + 1)]), &gd);
            for r in 0..4 {
                for c in 0..4 {
                    o[4 * r + c] = gm[(r, c)];
                }
            }
        });
        Ok(Some(
            Tensor::from_vec(out, arg.shape(), arg.device())?.to_dtype(arg.dtype())?,
        ))
    }
}
