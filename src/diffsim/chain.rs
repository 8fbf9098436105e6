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
//! So `E (n, B, 4, 4)` takes a handful of broadcast ops for all joints at once, and the tip pose
//! is the ordered batched product `E_1 ⋯ E_n`, with the tip offset folded into the last factor.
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
    /// `(4, n, 1, 16)`: `C0, C1, C2, C3` for every joint, rows flattened.
    coeffs: Tensor,
    /// Same with the tip offset folded into the last joint.
    coeffs_tip: Tensor,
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
        let mut c = vec![vec![0.0; n * 16]; 4];
        let mut c_tip = vec![vec![0.0; n * 16]; 4];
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
            for (k, m) in mats.iter().enumerate() {
                c[k][i * 16..(i + 1) * 16].copy_from_slice(&mat4_rows(m));
                let folded = if i + 1 == n { m * tip_h } else { *m };
                c_tip[k][i * 16..(i + 1) * 16].copy_from_slice(&mat4_rows(&folded));
            }
            links.extend(mat4_rows(&lj.link_offset.to_homogeneous()));
        }
        let flat = |v: Vec<Vec<f64>>| v.into_iter().flatten().collect::<Vec<f64>>();
        Ok(TensorChain {
            chain: chain.clone(),
            coeffs: tensor(flat(c), &[4, n, 1, 16], device, dtype)?,
            coeffs_tip: tensor(flat(c_tip), &[4, n, 1, 16], device, dtype)?,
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
        self.coeffs.device()
    }

    /// The dtype of the constants.
    pub fn dtype(&self) -> DType {
        self.coeffs.dtype()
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

    /// The per-joint factors `E (n, B, 4, 4)` from `coeffs (4, n, 1, 16)`.
    fn factors(&self, q: &Tensor, coeffs: &Tensor) -> Result<Tensor> {
        let b = q.dim(0)?;
        let n = self.chain.dof();
        let qt = q.t()?.unsqueeze(2)?; // (n, B, 1)
        let mut e = coeffs
            .get(0)?
            .broadcast_add(&qt.sin()?.broadcast_mul(&coeffs.get(1)?)?)?;
        e = (e + qt.cos()?.broadcast_mul(&coeffs.get(2)?)?)?;
        if self.prismatic {
            e = (e + qt.broadcast_mul(&coeffs.get(3)?)?)?;
        }
        Ok(e.reshape((n, b, 4, 4))?)
    }

    /// Tip poses `(B, 4, 4)` for joint vectors `q (B, n)`, differentiable in `q`.
    pub fn forward(&self, q: &Tensor) -> Result<Tensor> {
        let b = self.check_q(q)?;
        let n = self.chain.dof();
        if n == 0 {
            return Ok(self.tip_offset.unsqueeze(0)?.repeat((b, 1, 1))?);
        }
        let e = self.factors(q, &self.coeffs_tip)?;
        let mut t = e.get(0)?;
        for i in 1..n {
            t = t.matmul(&e.get(i)?)?;
        }
        Ok(t)
    }

    /// Poses of every moved link and then the tip, `(B, n + 1, 4, 4)` (as
    /// [`Chain::joint_frames`]).
    pub fn joint_frames(&self, q: &Tensor) -> Result<Tensor> {
        let b = self.check_q(q)?;
        let n = self.chain.dof();
        let e = self.factors(q, &self.coeffs)?;
        let mut frames = Vec::with_capacity(n + 1);
        let mut t: Option<Tensor> = None;
        for i in 0..n {
            let next = match &t {
                None => e.get(0)?,
                Some(t) => t.matmul(&e.get(i)?)?,
            };
            frames.push(next.broadcast_matmul(&self.link_offsets.get(i)?)?);
            t = Some(next);
        }
        let tip = match t {
            Some(t) => t.broadcast_matmul(&self.tip_offset)?,
            None => self.tip_offset.unsqueeze(0)?.repeat((b, 1, 1))?,
        };
        frames.push(tip);
        Ok(Tensor::stack(&frames, 1)?)
    }
}

/// Converts `(B, 4, 4)` tensors into poses (for tests and plotting).
pub fn poses_from_tensor(t: &Tensor) -> Result<Vec<Pose>> {
    let v: Vec<f64> = t.to_dtype(DType::F64)?.flatten_all()?.to_vec1()?;
    Ok(v.chunks(16)
        .map(|m| {
            let h = Mat4::from_row_slice(m);
            let r = h.fixed_view::<3, 3>(0, 0).into_owned();
            Pose::from_parts(
                nalgebra::Translation3::new(h[(0, 3)], h[(1, 3)], h[(2, 3)]),
                crate::math::Rot3::from_matrix_unchecked(r),
            )
        })
        .collect())
}

/// Converts poses into a `(B, 4, 4)` tensor.
pub fn poses_to_tensor(poses: &[Pose], device: &Device, dtype: DType) -> Result<Tensor> {
    let data: Vec<f64> = poses
        .iter()
        .flat_map(|p| mat4_rows(&p.to_homogeneous()))
        .collect();
    tensor(data, &[poses.len(), 4, 4], device, dtype)
}
