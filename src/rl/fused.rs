//! Fused CPU kernels for the MLPs: bias addition and ELU in one parallel pass, forward and
//! backward, replacing candle's separate broadcast-add, ELU and their backward ops (each a
//! single-threaded pass over the activations).
//!
//! Forward: `y = elu(h + b)`, `elu(v) = v` for `v > 0`, `eᵛ - 1` otherwise.
//! Backward: `elu'(v) = 1` for `v > 0`, `eᵛ = y + 1` otherwise (read from the output), so
//! `∂L/∂h = g ⊙ elu'`, `∂L/∂b = Σ_rows g ⊙ elu'`.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor};
use rayon::prelude::*;

/// `elu(h + b)` for `h (B, n)` and `b (n,)`, `F32`, CPU.
pub fn bias_elu(h: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    h.contiguous()?.apply_op2(&b.contiguous()?, BiasElu)
}

struct BiasElu;

fn f32s<'a>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [f32]> {
    let (start, end) = l
        .contiguous_offsets()
        .ok_or_else(|| candle_core::Error::Msg("bias_elu needs contiguous inputs".into()))?;
    match s {
        CpuStorage::F32(v) => Ok(&v[start..end]),
        _ => candle_core::bail!("bias_elu supports F32, got {:?}", s.dtype()),
    }
}

const ROWS_PER_TASK: usize = 64;

impl CustomOp2 for BiasElu {
    fn name(&self) -> &'static str {
        "pfg-bias-elu"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let h = f32s(s1, l1)?;
        let b = f32s(s2, l2)?;
        let n = b.len();
        if n == 0 || h.len() % n != 0 {
            candle_core::bail!(
                "bias_elu: {} activations do not match {} biases",
                h.len(),
                n
            );
        }
        let mut out = vec![0f32; h.len()];
        out.par_chunks_mut(n * ROWS_PER_TASK)
            .zip(h.par_chunks(n * ROWS_PER_TASK))
            .for_each(|(o, x)| {
                for (orow, xrow) in o.chunks_mut(n).zip(x.chunks(n)) {
                    for ((y, &v), &bj) in orow.iter_mut().zip(xrow).zip(b) {
                        let v = v + bj;
                        *y = if v > 0.0 { v } else { v.exp() - 1.0 };
                    }
                }
            });
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        h: &Tensor,
        b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let n = b.elem_count();
        let y: Vec<f32> = res.flatten_all()?.to_vec1()?;
        let g: Vec<f32> = grad.contiguous()?.flatten_all()?.to_vec1()?;
        let mut gh = vec![0f32; y.len()];
        let partial: Vec<Vec<f32>> = gh
            .par_chunks_mut(n * ROWS_PER_TASK)
            .zip(
                y.par_chunks(n * ROWS_PER_TASK)
                    .zip(g.par_chunks(n * ROWS_PER_TASK)),
            )
            .map(|(o, (yc, gc))| {
                let mut gb = vec![0f32; n];
                for ((orow, yrow), grow) in o.chunks_mut(n).zip(yc.chunks(n)).zip(gc.chunks(n)) {
                    for (j, ((out, &yv), &gv)) in orow.iter_mut().zip(yrow).zip(grow).enumerate() {
                        let d = if yv > 0.0 { 1.0 } else { yv + 1.0 };
                        *out = gv * d;
                        gb[j] += *out;
                    }
                }
                gb
            })
            .collect();
        // Fixed-order reduction of the per-task partial sums (deterministic for a thread count
        // and a batch size, as the chunking does not depend on the pool).
        let mut gb = vec![0f32; n];
        for p in &partial {
            for (a, v) in gb.iter_mut().zip(p) {
                *a += v;
            }
        }
        Ok((
            Some(Tensor::from_vec(gh, h.shape(), h.device())?),
            Some(Tensor::from_vec(gb, b.shape(), b.device())?),
        ))
    }
}
