//! A [`Chain`] placed on a candle device: batched, differentiable PoE forward kinematics built
//! from tensor ops (CPU, or GPU with the `cuda` feature).
//!
//! Each joint's factor of the local-frame product (see [`crate::kinematics::Chain`]) is affine
//! in `(1, sin qᵢ, cos qᵢ, qᵢ)`:
//!
//! - revolute about unit `a`: `(G_{i-1}⁻¹G_i)·Rot(a, q) = C0 + sin q·C1 + cos q·C2` with
//!   `C0 = Rel(I + [a]²)`, `C1 = Rel[a]`, `C2 = -Rel[a]²`;
//! - prismatic along `a`: `Rel·Trans(a q) = C0 + q·C3`, `C0 = Rel`, `C3 = Rel·[[0, a], [0, 0]]`.
//!
//! So `T_i = T_{i-1} E_i = Σ_m w_m (T_{i-1} C_m)` with `w = (1, sin qᵢ, cos qᵢ, qᵢ)`: one GEMM of
//! the stacked `(4B, 4)` rows of `T_{i-1}` against the constant `(4, 16)` block `[C0 C1 C2 C3]`
//! and a weighted sum per joint, instead of `B` tiny 4×4 products; the tip offset is folded into
//! the last joint's blocks.
//! `sin` and `cos` are smooth, so gradients are finite everywhere, `q = 0` included.

use crate::error::{Error, Result};
use crate::kinematics::Chain;
use crate::kinematics::chain::LocalAxis;
use crate::kinematics::so3;
use crate::math::{Mat4, Pose, Vec3};
use candle_core::{DType, Device, Tensor};

/// A chain's constant tensors on one device and dtype (`F32` or `F64`).
#[derive(Clone, Debug)]
pub struct TensorChain {
    chain: Chain,
    /// `(n, 4, 4, 4)`: `C_m` of joint `i` at `[i, m]`.
    blocks: Tensor,
    /// `(4, 4, 4)`: the last joint's `C_m` with the tip offset folded in.
    last_with_tip: Tensor,
    /// `(n, 4, 4)`: `G_i⁻¹ M_i`, the moved link in its joint frame.
    link_offsets: Tensor,
    /// `(4, 4)`: `G_n⁻¹ M`.
    tip_offset: Tensor,
    prismatic: bool,
}

fn mat4_rows(m: &Mat4) -> Vec<f64> {
    let mut v = Vec::with_capacity(16);
    for r in 0..4 {
        for c in 0..4 {
            v.push(m[(r, c)]);
        }
    }
    v
}

fn tensor(data: Vec<f64>, shape: &[usize], device: &Device, dtype: DType) -> Result<Tensor> {
    Ok(Tensor::from_vec(data, shape, device)?.to_dtype(dtype)?)
}

impl TensorChain {
    /// Uploads the chain's constants. `dtype` must be `F32` or `F64`.
    pub fn new(chain: &Chain, device: &Device, dtype: DType) -> Result<Self> {
        if !matches!(dtype, DType::F32 | DType::F64) {
            return Err(Error::InvalidArgument {
                what: "TensorChain dtype".into(),
                message: format!("{dtype:?}; use F32 or F64"),
            });
        }
        let (local, tip) = chain.local();
        let n = chain.dof();
        let tip_h = tip.to_homogeneous();
        let mut blocks = vec![0.0; n * 64];
        let mut last_with_tip = vec![0.0; 64];
        let mut links = Vec::with_capacity(n * 16);
        let mut prismatic = false;
        for (i, lj) in local.iter().enumerate() {
            let rel = lj.rel.to_homogeneous();
            let rotation = |a: Vec3| -> [Mat4; 4] {
                let mut kh = Mat4::zeros();
                kh.fixed_view_mut::<3, 3>(0, 0).copy_from(&so3::hat(&a));
                let k2h = kh * kh;
                [
                    rel * (Mat4::identity() + k2h),
                    rel * kh,
                    -(rel * k2h),
                    Mat4::zeros(),
                ]
            };
            let mats: [Mat4; 4] = match &lj.axis {
                LocalAxis::Coordinate { k, sign } => rotation(Vec3::ith(*k, *sign)),
                LocalAxis::General { a, .. } => rotation(*a),
                LocalAxis::Translation { a } => {
                    prismatic = true;
                    let mut nh = Mat4::zeros();
                    nh.fixed_view_mut::<3, 1>(0, 3).copy_from(a);
                    [rel, Mat4::zeros(), Mat4::zeros(), rel * nh]
                }
            };
            for (m, c) in mats.iter().enumerate() {
                let folded = c * tip_h;
                for k in 0..4 {
                    for col in 0..4 {
                        blocks[i * 64 + m * 16 + k * 4 + col] = c[(k, col)];
                        if i + 1 == n {
                            last_with_tip[m * 16 + k * 4 + col] = folded[(k, col)];
                        }
                    }
                }
            }
            links.extend(mat4_rows(&lj.link_offset.to_homogeneous()));
        }
        Ok(TensorChain {
            chain: chain.clone(),
            blocks: tensor(blocks, &[n, 4, 4, 4], device, dtype)?,
            last_with_tip: tensor(last_with_tip, &[4, 4, 4], device, dtype)?,
            link_offsets: tensor(links, &[n, 4, 4], device, dtype)?,
            tip_offset: tensor(mat4_rows(&tip_h), &[4, 4], device, dtype)?,
            prismatic,
        })
    }
    /// The kinematic chain.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// The device the constants live on.
    pub fn device(&self) -> &Device {
        self.blocks.device()
    }

    /// The dtype of the constants.
    pub fn dtype(&self) -> DType {
        self.blocks.dtype()
    }

    /// Checks `q`: shape `(B, n)`, this chain's dtype and device.
    pub fn check_q(&self, q: &Tensor) -> Result<usize> {
        let n = self.chain.dof();
        let dims = q.dims();
        if dims.len() != 2 || dims[1] != n {
            return Err(Error::Shape {
                what: "joint tensor q".into(),
                expected: format!("(B, {n})"),
                got: format!("{dims:?}"),
            });
        }
        if q.dtype() != self.dtype() {
            return Err(Error::InvalidArgument {
                what: "joint tensor q dtype".into(),
                message: format!("{:?}, chain uses {:?}", q.dtype(), self.dtype()),
            });
        }
        if !q.device().same_device(self.device()) {
            return Err(Error::InvalidArgument {
                what: "joint tensor q device".into(),
                message: "q is not on the chain's device".into(),
            });
        }
        Ok(dims[0])
    }

    /// The ordered products `T_i = E_1 ⋯ E_i`, each `(B, 4, 4)`:
    /// `T_i = Y_0 + sin qᵢ ⊙ Y_1 + cos qᵢ ⊙ Y_2 (+ qᵢ ⊙ Y_3)` with `Y_m = T_{i-1} C_m` computed as one
    /// GEMM of the stacked `(4B, 4)` rows of `T_{i-1}` against the constant `C_m`. Only contiguous
    /// same-shape ops and last-axis broadcasts are used: candle's CPU kernels are fast on those and
    /// slow on batched 4×4 matmuls and middle-axis reductions. The tip fold applies to the last
    /// factor when `with_tip`.
    fn prefixes(&self, q: &Tensor, with_tip: bool) -> Result<Vec<Tensor>> {
        let b = q.dim(0)?;
        let n = self.chain.dof();
        let sin = q.sin()?.t()?.contiguous()?; // (n, B)
        let cos = q.cos()?.t()?.contiguous()?;
        let lin = q.t()?.contiguous()?;
        let mut out: Vec<Tensor> = Vec::with_capacity(n);
        for i in 0..n {
            let blocks = if with_tip && i + 1 == n {
                self.last_with_tip.clone()
            } else {
                self.blocks.get(i)?
            };
            let Some(prev) = out.last() else {
                // First factor: E_1 = [1, sin q₁, cos q₁, q₁] · [C0; C1; C2; C3], one (B, 4)·(4, 16) GEMM.
                let basis = Tensor::stack(
                    &[
                        &q.narrow(1, 0, 1)?.ones_like()?.squeeze(1)?,
                        &sin.get(0)?,
                        &cos.get(0)?,
                        &lin.get(0)?,
                    ],
                    1,
                )?;
                out.push(basis.matmul(&blocks.reshape((4, 16))?)?);
                continue;
            };
            let prev = prev.reshape((b * 4, 4))?;
            let y = |m: usize| -> Result<Tensor> {
                Ok(prev.matmul(&blocks.get(m)?)?.reshape((b, 16))?)
            };
            let col = |t: &Tensor| t.get(i)?.reshape((b, 1));
            let mut t = ((y(0)? + y(1)?.broadcast_mul(&col(&sin)?)?)?
                + y(2)?.broadcast_mul(&col(&cos)?)?)?;
            if self.prismatic {
                t = (t + y(3)?.broadcast_mul(&col(&lin)?)?)?;
            }
            out.push(t);
        }
        out.into_iter().map(|t| Ok(t.reshape((b, 4, 4))?)).collect()
    }

    /// `(B, 4, 4) · (4, 4)` as one GEMM on `(4B, 4)` rows.
    fn right_mul(t: &Tensor, m: &Tensor) -> Result<Tensor> {
        let b = t.dim(0)?;
        Ok(t.reshape((b * 4, 4))?.matmul(m)?.reshape((b, 4, 4))?)
    }

    /// Tip poses `(B, 4, 4)` for joint vectors `q (B, n)`, differentiable in `q`.
    pub fn forward(&self, q: &Tensor) -> Result<Tensor> {
        let b = self.check_q(q)?;
        match self.prefixes(q, true)?.pop() {
            Some(t) => Ok(t),
            None => Ok(self.tip_offset.unsqueeze(0)?.repeat((b, 1, 1))?),
        }
    }

    /// Poses of every moved link and then the tip, `(B, n + 1, 4, 4)` (as
    /// [`Chain::joint_frames`]).
    pub fn joint_frames(&self, q: &Tensor) -> Result<Tensor> {
        let b = self.check_q(q)?;
        let prefixes = self.prefixes(q, false)?;
        let mut frames = Vec::with_capacity(prefixes.len() + 1);
        for (i, t) in prefixes.iter().enumerate() {
            frames.push(Self::right_mul(t, &self.link_offsets.get(i)?)?);
        }
        frames.push(match prefixes.last() {
            Some(t) => Self::right_mul(t, &self.tip_offset)?,
            None => self.tip_offset.unsqueeze(0)?.repeat((b, 1, 1))?,
        });
        Ok(Tensor::stack(&frames, 1)?)
    }
}

/// A row-major homogeneous 4×4 matrix (16 values) as a pose: the translation column and the
/// rotation block as they are (no re-orthonormalisation). The one conversion the tensor paths
/// use to leave candle.
pub fn pose_from_rows(m: &[f64]) -> Pose {
    let h = Mat4::from_row_slice(m);
    Pose::from_parts(
        nalgebra::Translation3::new(h[(0, 3)], h[(1, 3)], h[(2, 3)]),
        crate::math::Rot3::from_matrix_unchecked(h.fixed_view::<3, 3>(0, 0).into_owned()),
    )
}

/// Converts `(B, 4, 4)` tensors into poses (for tests and plotting).
pub fn poses_from_tensor(t: &Tensor) -> Result<Vec<Pose>> {
    let v: Vec<f64> = t.to_dtype(DType::F64)?.flatten_all()?.to_vec1()?;
    Ok(v.chunks(16).map(pose_from_rows).collect())
}

/// Converts poses into a `(B, 4, 4)` tensor.
pub fn poses_to_tensor(poses: &[Pose], device: &Device, dtype: DType) -> Result<Tensor> {
    let data: Vec<f64> = poses
        .iter()
        .flat_map(|p| mat4_rows(&p.to_homogeneous()))
        .collect();
    tensor(data, &[poses.len(), 4, 4], device, dtype)
}
