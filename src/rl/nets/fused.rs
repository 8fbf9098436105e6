//! Fused CPU kernels for the MLPs.
//!
//! - [`linear`]: one dense layer `y = act(x Wᵀ + b)` as a single candle op, forward and backward,
//!   whose matrix products run on faer's matmul and whose bias and ELU are one parallel pass;
//!   the backward skips the input gradient of untracked inputs (the observations) and runs the
//!   input and weight gradients side by side, each on half the pool; every product is
//!   [`split_product`] (sequential faer blocks, one per thread). The default
//!   ([`crate::rl::MlpKernels::Faer`]).
//! - [`bias_elu`]: only the bias and ELU fused, after candle's matmul
//!   ([`crate::rl::MlpKernels::Candle`], the kernels of earlier releases, kept so their seeded
//!   runs reproduce bit for bit).
//!
//! Shapes: `x (B, k)`, `W (n, k)` (candle-nn's `Linear` layout), `b (n,)`, `y (B, n)`; `F32`, CPU,
//! contiguous (the MLP makes its inputs contiguous).
//!
//! Forward: `v = x Wᵀ + b`, `y = elu(v)` (`v` for `v > 0`, `eᵛ − 1` otherwise) or `y = v`.
//! Backward, with `g = ∂L/∂y`: `d = g ⊙ act'(v)` where `elu'(v) = 1` for `v > 0` and
//! `eᵛ = y + 1` otherwise (read from the output), then `∂L/∂x = d W (B, k)`,
//! `∂L/∂W = dᵀ x (n, k)`, `∂L/∂b = Σ_rows d (n,)`. Inputs that candle does not track (the
//! observations of the first layer) get no gradient, which saves that layer's `d W` product.
//!
//! Numerics: faer sums the products in its own order, and [`linear`]'s ELU takes `eᵛ` from a
//! polynomial ([`exp_nonpositive`], ≤ 3e-7 relative) rather than libm (the scalar `expf` was
//! a fifth of the update's time), so values differ from candle's ops by float rounding (≤ 1e-5
//! relative in `tests/rl_math.rs`). For one thread count a run is reproducible, and the
//! products are the same bits for any thread count ([`split_product`] splits the output, not
//! the sum); the bias gradient is reduced in a fixed chunk order; the vectorised passes do
//! the same IEEE operations on every CPU.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Storage, Tensor};
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

/// The activation after a fused dense layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// `y = v` (the output layer).
    Identity,
    /// `y = elu(v)` with `α = 1` (the hidden layers).
    Elu,
}

/// `act(x Wᵀ + b)` for `x (B, k)`, `w (n, k)`, `b (n,)`, `F32`, CPU; differentiable in all three.
pub fn linear(x: &Tensor, w: &Tensor, b: &Tensor, act: Activation) -> candle_core::Result<Tensor> {
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, Dense { act })
}

struct Dense {
    act: Activation,
}

/// Rows per parallel task of the elementwise passes (fixed, so the bias-gradient reduction order
/// does not depend on the thread pool).
const ROWS_PER_TASK: usize = 64;

/// Products below this many multiply-adds run on one thread (the rollout's 128-row inference):
/// spawning costs more than it saves there.
const PARALLEL_MIN_FLOPS: usize = 1 << 20;

/// Blocks of a split product keep at least this many rows or columns (faer's micro-kernels
/// lose their rate on thinner blocks).
const MIN_BLOCK: usize = 16;

/// How many blocks a product `(m × n) = (m × k)(k × n)` is split into on the current rayon
/// pool: one below [`PARALLEL_MIN_FLOPS`] or on a one-thread pool, else the thread count (at
/// most as many as keep [`MIN_BLOCK`] along the output's longer side).
fn blocks_for(m: usize, n: usize, k: usize) -> usize {
    if m.saturating_mul(n).saturating_mul(k) < PARALLEL_MIN_FLOPS {
        return 1;
    }
    rayon::current_num_threads().min((m.max(n) / MIN_BLOCK).max(1))
}

/// `out = a b` (`Accum::Replace`) or `out += a b` (`Accum::Add`) as `blocks` sequential faer
/// products side by side: the output is halved along its longer side (rows of `a` or columns
/// of `b`) until each part has one block, and the halves run under `rayon::join`.
///
/// Why not faer's own `Par::rayon`: at the MLP's shapes (768-row minibatches, widths 64–256)
/// it often keeps one thread busy or splits unevenly; two sequential halves run 1.1–1.9× its
/// rate on 2 threads (768×256×77: 156 against 88 GFLOP/s; `examples/gemm_rate`). faer sums
/// every output element over `k` in the same order whatever block it lands in, so the result
/// is bit for bit that of one sequential product, for every block count and thread count
/// (test `split_products_are_bit_identical_to_one_product`).
pub fn split_product(
    out: MatMut<'_, f32>,
    accum: Accum,
    a: MatRef<'_, f32>,
    b: MatRef<'_, f32>,
    blocks: usize,
) {
    if blocks <= 1 {
        matmul(out, accum, a, b, 1.0f32, Par::Seq);
        return;
    }
    let half = blocks / 2;
    let (m, n) = (out.nrows(), out.ncols());
    if m >= n {
        let at = m * half / blocks;
        let (o1, o2) = out.split_at_row_mut(at);
        let (a1, a2) = a.split_at_row(at);
        rayon::join(
            || split_product(o1, accum, a1, b, half),
            || split_product(o2, accum, a2, b, blocks - half),
        );
    } else {
        let at = n * half / blocks;
        let (o1, o2) = out.split_at_col_mut(at);
        let (b1, b2) = b.split_at_col(at);
        rayon::join(
            || split_product(o1, accum, a, b1, half),
            || split_product(o2, accum, a, b2, blocks - half),
        );
    }
}

fn f32s<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> candle_core::Result<&'a [f32]> {
    f32_slice(s, l, "fused linear", what)
}

/// The contiguous `F32` data of a custom op's input, or an error naming the op and the input.
pub(crate) fn f32_slice<'a>(
    s: &'a CpuStorage,
    l: &Layout,
    op: &str,
    what: &str,
) -> candle_core::Result<&'a [f32]> {
    let (start, end) = l
        .contiguous_offsets()
        .ok_or_else(|| candle_core::Error::Msg(format!("{op}: {what} must be contiguous")))?;
    match s {
        CpuStorage::F32(v) => Ok(&v[start..end]),
        _ => candle_core::bail!("{op} supports F32, {what} is {:?}", s.dtype()),
    }
}

/// Runs `f` on the contiguous `F32` CPU data of `t`.
fn with_data<R>(
    t: &Tensor,
    what: &str,
    f: impl FnOnce(&[f32]) -> candle_core::Result<R>,
) -> candle_core::Result<R> {
    let (storage, layout) = t.storage_and_layout();
    match &*storage {
        Storage::Cpu(s) => f(f32s(s, layout, what)?),
        _ => candle_core::bail!("fused linear runs on the CPU, {what} is not on it"),
    }
}

/// `(rows, cols)` of a 2-D layout, with an error naming the argument otherwise.
fn dims2(l: &Layout, what: &str) -> candle_core::Result<(usize, usize)> {
    match l.shape().dims() {
        [r, c] => Ok((*r, *c)),
        d => candle_core::bail!("fused linear: {what} must be 2-D, has shape {d:?}"),
    }
}

/// `elu(v) = v` for `v > 0`, `eᵛ − 1` otherwise, in place, with a branch-free polynomial `eᵛ`
/// that the compiler vectorises ([`exp_nonpositive`]); dispatched at run time to AVX-512 or
/// AVX2 code where the CPU has it. Every path does the same IEEE operations in the same order
/// (no fused multiply-adds), so the result does not depend on the CPU.
pub fn elu_in_place(v: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has the features the function is compiled for.
            unsafe { elu_avx512(v) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: as above.
            unsafe { elu_avx2(v) };
            return;
        }
    }
    elu_portable(v);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn elu_avx512(v: &mut [f32]) {
    elu_portable(v)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn elu_avx2(v: &mut [f32]) {
    elu_portable(v)
}

#[inline(always)]
fn elu_portable(v: &mut [f32]) {
    for x in v.iter_mut() {
        let e = exp_nonpositive(x.min(0.0)) - 1.0;
        *x = if *x > 0.0 { *x } else { e };
    }
}

/// `eˣ` for `x ≤ 0` (Cephes' `expf` scheme): `x = n ln 2 + r` with `n = ⌊x log₂e + ½⌋` and `ln 2`
/// split in two constants, a degree-5 polynomial for `(eʳ − 1 − r)/r²` on `|r| ≤ ½ ln 2`, and
/// `2ⁿ` built in the exponent bits. Relative error ≤ 2e-7 against `f32::exp` down to
/// `x = −87` (`tests/rl_math.rs`); below that (`eˣ < 1.6e-38`) it returns 0 where `f32::exp`
/// gives a subnormal, which `elu` then rounds to `−1` either way.
#[inline(always)]
pub fn exp_nonpositive(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const C1: f32 = 0.693_359_4;
    const C2: f32 = -2.121_944_4e-4;
    let x = x.max(-87.0);
    let n = (x * LOG2E + 0.5).floor();
    let r = (x - n * C1) - n * C2;
    let mut p = 1.987_569_1e-4_f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5; // Cephes: 5.0000001e-1, which rounds to 0.5 in f32
    let er = p * (r * r) + r + 1.0;
    // 2ⁿ for n in [-126, 0]: the biased exponent n + 127 in bits 23..31. Adding 2²³ puts the
    // integer n + 127 in the low mantissa bits (exact, as 2²³ ≤ n + 127 + 2²³ < 2²⁴), which
    // keeps the loop free of the scalar saturating float → int cast.
    let biased = (n + (127.0 + 8_388_608.0)).to_bits() & 0x007f_ffff;
    let two_n = f32::from_bits(biased << 23);
    er * two_n
}

impl CustomOp3 for Dense {
    fn name(&self) -> &'static str {
        "pfg-dense"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (rows, k) = dims2(l1, "x")?;
        let (n, kw) = dims2(l2, "weight")?;
        let (x, w, b) = (
            f32s(s1, l1, "x")?,
            f32s(s2, l2, "weight")?,
            f32s(s3, l3, "bias")?,
        );
        if kw != k || b.len() != n {
            candle_core::bail!(
                "fused linear: x is ({rows}, {k}), weight ({n}, {kw}), bias ({}): need weight \
                 (n, {k}) and bias (n)",
                b.len()
            );
        }
        // v = b broadcast over the rows, then v += x Wᵀ.
        let mut out: Vec<f32> = Vec::with_capacity(rows * n);
        for _ in 0..rows {
            out.extend_from_slice(b);
        }
        if rows > 0 && n > 0 && k > 0 {
            split_product(
                MatMut::from_row_major_slice_mut(&mut out, rows, n),
                Accum::Add,
                MatRef::from_row_major_slice(x, rows, k),
                MatRef::from_row_major_slice(w, n, k).transpose(),
                blocks_for(rows, n, k),
            );
        }
        if self.act == Activation::Elu && n > 0 {
            out.par_chunks_mut(n * ROWS_PER_TASK).for_each(elu_in_place);
        }
        Ok((CpuStorage::F32(out), Shape::from((rows, n))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (rows, n) = res.dims2()?;
        let k = x.dim(1)?;
        let grad = grad.contiguous()?;
        // d = g ⊙ act'(v), and per task of ROWS_PER_TASK rows the partial bias gradient Σ d.
        let chunk = n.max(1) * ROWS_PER_TASK;
        let (d, partial): (Vec<f32>, Vec<Vec<f32>>) = with_data(&grad, "gradient", |g| {
            let mut d = vec![0f32; g.len()];
            let partial = match self.act {
                Activation::Identity => {
                    d.copy_from_slice(g);
                    d.par_chunks(chunk).map(|dc| column_sums(dc, n)).collect()
                }
                Activation::Elu => with_data(res, "output", |y| {
                    Ok(d.par_chunks_mut(chunk)
                        .zip(g.par_chunks(chunk))
                        .zip(y.par_chunks(chunk))
                        .map(|((dc, gc), yc)| {
                            for ((dv, &gv), &yv) in dc.iter_mut().zip(gc).zip(yc) {
                                *dv = if yv > 0.0 { gv } else { gv * (yv + 1.0) };
                            }
                            column_sums(dc, n)
                        })
                        .collect())
                })?,
            };
            Ok((d, partial))
        })?;
        let d_ref = MatRef::from_row_major_slice(&d, rows, n);

        // ∂L/∂x = d W and ∂L/∂W = dᵀ x have the same multiply-add count: when both are wanted
        // they run side by side, each on half the pool, rather than one after the other (one
        // fork-join instead of two split products).
        let want_x = x.track_op();
        let want_w = w.track_op();
        let dx = |blocks: usize| -> candle_core::Result<Vec<f32>> {
            let mut gx = vec![0f32; rows * k];
            with_data(w, "weight", |wv| {
                split_product(
                    MatMut::from_row_major_slice_mut(&mut gx, rows, k),
                    Accum::Replace,
                    d_ref,
                    MatRef::from_row_major_slice(wv, n, k),
                    blocks,
                );
                Ok(())
            })?;
            Ok(gx)
        };
        let dw = |blocks: usize| -> candle_core::Result<Vec<f32>> {
            let mut gw = vec![0f32; n * k];
            with_data(x, "x", |xv| {
                split_product(
                    MatMut::from_row_major_slice_mut(&mut gw, n, k),
                    Accum::Replace,
                    d_ref.transpose(),
                    MatRef::from_row_major_slice(xv, rows, k),
                    blocks,
                );
                Ok(())
            })?;
            Ok(gw)
        };
        let threads = rayon::current_num_threads();
        let (gx, gw) = match (want_x, want_w) {
            (true, true) if threads > 1 => {
                let (a, b) = rayon::join(
                    || dx((threads / 2).min(blocks_for(rows, k, n))),
                    || dw((threads - threads / 2).min(blocks_for(n, k, rows))),
                );
                (Some(a?), Some(b?))
            }
            (wx, ww) => (
                if wx {
                    Some(dx(blocks_for(rows, k, n))?)
                } else {
                    None
                },
                if ww {
                    Some(dw(blocks_for(n, k, rows))?)
                } else {
                    None
                },
            ),
        };
        let gx = gx
            .map(|v| Tensor::from_vec(v, (rows, k), x.device()))
            .transpose()?;
        let gw = gw
            .map(|v| Tensor::from_vec(v, w.shape(), w.device()))
            .transpose()?;

        let gb = if b.track_op() && n > 0 {
            // Fixed-order reduction of the per-task partial sums.
            let mut gb = vec![0f32; n];
            for p in &partial {
                gb.iter_mut().zip(p).for_each(|(a, v)| *a += v);
            }
            Some(Tensor::from_vec(gb, b.shape(), b.device())?)
        } else {
            None
        };
        Ok((gx, gw, gb))
    }
}

/// `Σ_rows` of a row-major block with `n` columns (in row order).
fn column_sums(block: &[f32], n: usize) -> Vec<f32> {
    let mut s = vec![0f32; n];
    if n > 0 {
        for row in block.chunks(n) {
            s.iter_mut().zip(row).for_each(|(a, v)| *a += v);
        }
    }
    s
}

/// `elu(h + b)` for `h (B, n)` and `b (n,)`, `F32`, CPU. Backward: `elu'(v) = 1` for `v > 0`,
/// `eᵛ = y + 1` otherwise, so `∂L/∂h = g ⊙ elu'` and `∂L/∂b = Σ_rows g ⊙ elu'`.
pub fn bias_elu(h: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    h.contiguous()?.apply_op2(&b.contiguous()?, BiasElu)
}

struct BiasElu;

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
        let h = f32s(s1, l1, "activations")?;
        let b = f32s(s2, l2, "bias")?;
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
