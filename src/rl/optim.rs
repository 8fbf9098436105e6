//! Adam with decoupled weight decay (AdamW, Loshchilov & Hutter), whose state is explicit so a
//! checkpoint can save and restore it exactly (candle-nn's optimiser keeps its moments private).
//!
//! With `t` the step count: `θ ← θ (1 - η λ)`, `m ← β₁ m + (1 - β₁) g`, `v ← β₂ v + (1 - β₂) g²`,
//! `θ ← θ - η m̂ / (√v̂ + ε)` with `m̂ = m/(1 - β₁ᵗ)`, `v̂ = v/(1 - β₂ᵗ)`.

use crate::error::Result;
use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};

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
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let t = self.step as i32;
        let (b1, b2) = (self.beta1, self.beta2);
        let c1 = 1.0 / (1.0 - b1.powi(t));
        let c2 = 1.0 / (1.0 - b2.powi(t));
        for ((var, m), v) in self
            .vars
            .iter()
            .zip(self.m.iter_mut())
            .zip(self.v.iter_mut())
        {
            let Some(g) = grads.get(var) else { continue };
            *m = ((&*m * b1)? + (g * (1.0 - b1))?)?;
            *v = ((&*v * b2)? + (g.sqr()? * (1.0 - b2))?)?;
            let denom = (v.affine(c2, 0.0)?.sqrt()? + self.eps)?;
            let update = (m.affine(c1, 0.0)? / denom)?;
            let theta = (var.as_tensor() * (1.0 - self.lr * self.weight_decay))?;
            var.set(&(theta - (update * self.lr)?)?)?;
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
