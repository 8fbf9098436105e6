//! Forward kinematics as a candle `CustomOp1` running the nalgebra kernels of
//! [`crate::kinematics`] on the CPU, batched with rayon.
//!
//! Forward: `q (B, n) → T (B, 4, 4)` by [`Chain::forward_unchecked`]. Backward: with
//! `G = ∂L/∂T` and the space Jacobian columns `S_i = (ω_i, v_i)`, `∂T/∂q_i = [S_i] T`, so
//!
//! `∂L/∂q_i = ⟨G Tᵀ, [S_i]⟩ = ω_i · (M₂₁ - M₁₂, M₀₂ - M₂₀, M₁₀ - M₀₁) + v_i · (M₀₃, M₁₃, M₂₃)`,
//! `M = G Tᵀ` — one FK-with-Jacobian pass per sample, no tape.

use crate::kinematics::{Chain, MAX_DOF};
use crate::math::{Mat4, Twist};
use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp1, DType, Layout, Shape, Tensor};
use rayon::prelude::*;
use std::borrow::Cow;
use std::sync::Arc;

/// The FK custom op for one chain. Apply with [`FkOp::forward`].
#[derive(Clone, Debug)]
pub struct FkOp {
    chain: Arc<Chain>,
}

impl FkOp {
    /// Wraps a chain.
    pub fn new(chain: Chain) -> Self {
        FkOp {
            chain: Arc::new(chain),
        }
    }

    /// Tip poses `(B, 4, 4)` for `q (B, n)` (`F32` or `F64`, CPU), differentiable through
    /// candle's autograd with the analytic backward above.
    pub fn forward(&self, q: &Tensor) -> crate::Result<Tensor> {
        let n = self.chain.dof();
        let dims = q.dims();
        if dims.len() != 2 || dims[1] != n {
            return Err(crate::Error::Shape {
                what: "FkOp joint tensor q".into(),
                expected: format!("(B, {n})"),
                got: format!("{dims:?}"),
            });
        }
        Ok(q.apply_op1(self.clone())?)
    }
}

fn as_f64<'a>(storage: &'a CpuStorage, layout: &Layout) -> candle_core::Result<Cow<'a, [f64]>> {
    let (start, end) = layout
        .contiguous_offsets()
        .ok_or_else(|| candle_core::Error::Msg("FkOp needs a contiguous q".into()))?;
    Ok(match storage {
        CpuStorage::F64(v) => Cow::Borrowed(&v[start..end]),
        CpuStorage::F32(v) => Cow::Owned(v[start..end].iter().map(|&x| x as f64).collect()),
        _ => candle_core::bail!("FkOp supports F32 and F64, got {:?}", storage.dtype()),
    })
}

/// Runs `f` on the tensor's values as `f64`, borrowing the storage of a contiguous `F64` CPU
/// tensor instead of copying it.
pub(crate) fn with_f64<R>(t: &Tensor, f: impl FnOnce(&[f64]) -> R) -> candle_core::Result<R> {
    if t.dtype() == DType::F64 && t.is_contiguous() {
        let (storage, layout) = t.storage_and_layout();
        if let candle_core::Storage::Cpu(CpuStorage::F64(v)) = &*storage {
            let start = layout.start_offset();
            return Ok(f(&v[start..start + t.elem_count()]));
        }
    }
    let v: Vec<f64> = t.to_dtype(DType::F64)?.flatten_all()?.to_vec1()?;
    Ok(f(&v))
}

fn to_storage(v: Vec<f64>, dtype: DType) -> CpuStorage {
    match dtype {
        DType::F32 => CpuStorage::F32(v.into_iter().map(|x| x as f32).collect()),
        _ => CpuStorage::F64(v),
    }
}

impl FkOp {
    /// `∂L/∂q` from `q (B·n)`, `T (B·16)` and `G = ∂L/∂T (B·16)`, row-major.
    fn backward_kernel(&self, q: &[f64], t: &[f64], g: &[f64], grad: &mut [f64]) {
        let n = self.chain.dof();
        grad.par_chunks_mut(n.max(1))
            .enumerate()
            .with_min_len(64)
            .for_each(|(k, out)| {
                let mut cols = [Twist::zeros(); MAX_DOF];
                self.chain
                    .forward_space_jacobian_into(&q[k * n..(k + 1) * n], &mut cols);
                let tm = Mat4::from_row_slice(&t[16 * k..16 * (k + 1)]);
                let gm = Mat4::from_row_slice(&g[16 * k..16 * (k + 1)]);
                let m = gm * tm.transpose();
                let wdual = [
                    m[(2, 1)] - m[(1, 2)],
                    m[(0, 2)] - m[(2, 0)],
                    m[(1, 0)] - m[(0, 1)],
                ];
                let vdual = [m[(0, 3)], m[(1, 3)], m[(2, 3)]];
                for (o, s) in out.iter_mut().zip(&cols[..n]) {
                    *o = s[0] * wdual[0]
                        + s[1] * wdual[1]
                        + s[2] * wdual[2]
                        + s[3] * vdual[0]
                        + s[4] * vdual[1]
                        + s[5] * vdual[2];
                }
            });
    }
}

impl CustomOp1 for FkOp {
    fn name(&self) -> &'static str {
        "pfg-fk"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let n = self.chain.dof();
        let q = as_f64(storage, layout)?;
        let b = q.len() / n.max(1);
        let mut out = vec![0.0; b * 16];
        out.par_chunks_mut(16)
            .enumerate()
            .with_min_len(64)
            .for_each(|(k, o)| {
                let t = self
                    .chain
                    .forward_unchecked(&q[k * n..(k + 1) * n])
                    .to_homogeneous();
                for r in 0..4 {
                    for c in 0..4 {
                        o[4 * r + c] = t[(r, c)];
                    }
                }
            });
        Ok((to_storage(out, storage.dtype()), Shape::from((b, 4, 4))))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let n = self.chain.dof();
        let b = arg.dim(0)?;
        let mut grad = vec![0.0; b * n];
        with_f64(arg, |q| {
            with_f64(res, |t| {
                with_f64(grad_res, |g| self.backward_kernel(q, t, g, &mut grad))
            })
        })???;
        Ok(Some(
            Tensor::from_vec(grad, (b, n), arg.device())?.to_dtype(arg.dtype())?,
        ))
    }
}
