//! Adam with decoupled weight decay (AdamW, Loshchilov & Hutter), whose state is explicit so a
//! checkpoint can save and restore it exactly (candle-nn's optimiser keeps its moments private).
//!
//! With `t` the step count: `θ ← θ (1 - η λ)`, `m ← β₁ m + (1 - β₁) g`, `v ← β₂ v + (1 - β₂) g²`,
//! `θ ← θ - η m̂ / (√v̂ + ε)` with `m̂ = m/(1 - β₁ᵗ)`, `v̂ = v/(1 - β₂ᵗ)`.

use crate::error::Result;
use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, Storage, Tensor, Var};

/// AdamW over a fixed list of variables.
pub struct Adam {
    vars: Vec<Var>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    /// Steps taken.
    pub step: u64,
    /// Learning rate `η`.
    pub lr: f64,
    /// `β₁`. Default 0.9.
    pub beta1: f64,
    /// `β₂`. Default 0.999.
    pub beta2: f64,
    /// `ε`. Default 1e-8.
    pub eps: f64,
    /// Decoupled weight decay `λ`.
    pub weight_decay: f64,
}

impl Adam {
    /// Zero moments for `vars`.
    pub fn new(vars: Vec<Var>, lr: f64, weight_decay: f64) -> Result<Self> {
        let m = vars
            .iter()
            .map(|v| v.as_tensor().zeros_like())
            .collect::<candle_core::Result<Vec<_>>>()?;
        let v = m.clone();
        Ok(Adam {
            vars,
            m,
            v,
            step: 0,
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay,
        })
    }

    /// One update from `grads` (variables without a gradient are left alone).
    ///
    /// Contiguous `F32` CPU variables take one plain pass per variable ([`adam_f32`]) that does
    /// the operations of the tensor path in the same order and precision, so both give the
    /// same bits (`adam_fast_path_is_bit_identical_to_the_tensor_ops` in `tests/gaps.rs`);
    /// other dtypes and devices take the tensor ops.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step_with(grads, true)
    }

    /// The same step on the tensor ops only (the reference of the fast path's test).
    #[doc(hidden)]
    pub fn step_reference(&mut self, grads: &GradStore) -> Result<()> {
        self.step_with(grads, false)
    }

    fn step_with(&mut self, grads: &GradStore, fast: bool) -> Result<()> {
        self.step += 1;
        let t = self.step as i32;
        let (b1, b2) = (self.beta1, self.beta2);
        let c = AdamConstants {
            b1,
            b2,
            c1: 1.0 / (1.0 - b1.powi(t)),
            c2: 1.0 / (1.0 - b2.powi(t)),
            eps: self.eps,
            lr: self.lr,
            decay: 1.0 - self.lr * self.weight_decay,
        };
        for ((var, m), v) in self
            .vars
            .iter()
            .zip(self.m.iter_mut())
            .zip(self.v.iter_mut())
        {
            let Some(g) = grads.get(var) else { continue };
            if fast {
                if let Some((m2, v2, theta)) = adam_f32_tensors(var.as_tensor(), g, m, v, &c)? {
                    *m = m2;
                    *v = v2;
                    var.set(&theta)?;
                    continue;
                }
            }
            *m = ((&*m * c.b1)? + (g * (1.0 - c.b1))?)?;
            *v = ((&*v * c.b2)? + (g.sqr()? * (1.0 - c.b2))?)?;
            let denom = (v.affine(c.c2, 0.0)?.sqrt()? + c.eps)?;
            let update = (m.affine(c.c1, 0.0)? / denom)?;
            let theta = (var.as_tensor() * c.decay)?;
            var.set(&(theta - (update * c.lr)?)?)?;
        }
        Ok(())
    }

    /// The first and second moments, in variable order.
    pub fn moments(&self) -> (&[Tensor], &[Tensor]) {
        (&self.m, &self.v)
    }

    /// Replaces the moments (from a checkpoint); shapes must match the variables.
    pub fn set_moments(&mut self, m: Vec<Tensor>, v: Vec<Tensor>) -> Result<()> {
        if m.len() != self.vars.len() || v.len() != self.vars.len() {
            return Err(crate::Error::InvalidArgument {
                what: "Adam moments".into(),
                message: format!(
                    "{} first and {} second moments for {} parameters",
                    m.len(),
                    v.len(),
                    self.vars.len()
                ),
            });
        }
        for (i, (a, b)) in m.iter().zip(&v).enumerate() {
            let want = self.vars[i].as_tensor().dims();
            if a.dims() != want || b.dims() != want {
                return Err(crate::Error::Shape {
                    what: format!("Adam moment {i}"),
                    expected: format!("{want:?}"),
                    got: format!("{:?} / {:?}", a.dims(), b.dims()),
                });
            }
        }
        self.m = m;
        self.v = v;
        Ok(())
    }
}

/// The step's scalars: `β₁`, `β₂`, the bias corrections `c₁ = 1/(1 − β₁ᵗ)`, `c₂ = 1/(1 − β₂ᵗ)`,
/// `ε`, `η` and the decay factor `1 − ηλ`.
#[derive(Clone, Copy, Debug)]
pub struct AdamConstants {
    /// `β₁`.
    pub b1: f64,
    /// `β₂`.
    pub b2: f64,
    /// `1/(1 − β₁ᵗ)`.
    pub c1: f64,
    /// `1/(1 − β₂ᵗ)`.
    pub c2: f64,
    /// `ε`.
    pub eps: f64,
    /// `η`.
    pub lr: f64,
    /// `1 − ηλ`.
    pub decay: f64,
}

/// The slices of one AdamW step: the inputs `θ, g, m, v` and the outputs `m′, v′, θ′`, all of
/// one length.
pub struct AdamSlices<'a> {
    /// Parameters `θ`.
    pub theta: &'a [f32],
    /// Gradient `g`.
    pub g: &'a [f32],
    /// First moment `m`.
    pub m: &'a [f32],
    /// Second moment `v`.
    pub v: &'a [f32],
    /// `m′` (written).
    pub m_out: &'a mut [f32],
    /// `v′` (written).
    pub v_out: &'a mut [f32],
    /// `θ′` (written).
    pub theta_out: &'a mut [f32],
}

/// One AdamW step on plain `f32` slices. Each line is one tensor op of [`Adam::step`]'s tensor
/// path (`x * a` there is candle's `affine(a, 0)`, i.e. `x·a + 0` in `f32` with `a` rounded to
/// `f32`), so the results are bit-identical: `m′ = (m·β₁ + 0) + (g·(1−β₁) + 0)`,
/// `v′ = (v·β₂ + 0) + (g²·(1−β₂) + 0)`,
/// `θ′ = (θ·(1−ηλ) + 0) − ((m′·c₁ + 0) / (√(v′·c₂ + 0)·1 + ε)·η + 0)`. Dispatched at run time
/// to AVX-512 or AVX2 code where the CPU has it (the same IEEE operations on every path).
pub fn adam_f32(io: AdamSlices<'_>, c: &AdamConstants) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has the features the function is compiled for.
            unsafe { adam_avx512(io, c) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: as above.
            unsafe { adam_avx2(io, c) };
            return;
        }
    }
    adam_portable(io, c);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn adam_avx512(io: AdamSlices<'_>, c: &AdamConstants) {
    adam_portable(io, c)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn adam_avx2(io: AdamSlices<'_>, c: &AdamConstants) {
    adam_portable(io, c)
}

#[inline(always)]
fn adam_portable(io: AdamSlices<'_>, c: &AdamConstants) {
    let f = |x: f64| x as f32;
    let (b1, nb1, b2, nb2) = (f(c.b1), f(1.0 - c.b1), f(c.b2), f(1.0 - c.b2));
    let (c1, c2, eps, lr, decay) = (f(c.c1), f(c.c2), f(c.eps), f(c.lr), f(c.decay));
    let n = io.theta.len();
    let (theta, g, m, v) = (io.theta, &io.g[..n], &io.m[..n], &io.v[..n]);
    let (m2, v2, theta2) = (
        &mut io.m_out[..n],
        &mut io.v_out[..n],
        &mut io.theta_out[..n],
    );
    for i in 0..n {
        let gi = g[i];
        let mi = (m[i] * b1 + 0.0) + (gi * nb1 + 0.0);
        let vi = (v[i] * b2 + 0.0) + ((gi * gi) * nb2 + 0.0);
        let denom = (vi * c2 + 0.0).sqrt() * 1.0 + eps;
        let update = (mi * c1 + 0.0) / denom;
        theta2[i] = (theta[i] * decay + 0.0) - (update * lr + 0.0);
        m2[i] = mi;
        v2[i] = vi;
    }
}

/// Runs `f` on the contiguous `F32` CPU data of `t`; `None` for any other tensor.
fn with_f32<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> Option<R> {
    let (storage, layout) = t.storage_and_layout();
    let (start, end) = layout.contiguous_offsets()?;
    match &*storage {
        Storage::Cpu(CpuStorage::F32(d)) => Some(f(&d[start..end])),
        _ => None,
    }
}

/// [`adam_f32`] on tensors when all four are contiguous `F32` on the CPU with one shape;
/// `None` otherwise (the caller then takes the tensor ops).
fn adam_f32_tensors(
    theta: &Tensor,
    g: &Tensor,
    m: &Tensor,
    v: &Tensor,
    c: &AdamConstants,
) -> Result<Option<(Tensor, Tensor, Tensor)>> {
    let shape = theta.shape();
    if [g, m, v].iter().any(|t| t.shape() != shape) {
        return Ok(None);
    }
    let n = shape.elem_count();
    let (mut m2, mut v2, mut t2) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
    let done = with_f32(theta, |th| {
        with_f32(g, |gv| {
            with_f32(m, |mv| {
                with_f32(v, |vv| {
                    adam_f32(
                        AdamSlices {
                            theta: th,
                            g: gv,
                            m: mv,
                            v: vv,
                            m_out: &mut m2,
                            v_out: &mut v2,
                            theta_out: &mut t2,
                        },
                        c,
                    )
                })
            })
        })
    });
    if !matches!(done, Some(Some(Some(Some(()))))) {
        return Ok(None);
    }
    let dev = theta.device();
    Ok(Some((
        Tensor::from_vec(m2, shape, dev)?,
        Tensor::from_vec(v2, shape, dev)?,
        Tensor::from_vec(t2, shape, dev)?,
    )))
}
