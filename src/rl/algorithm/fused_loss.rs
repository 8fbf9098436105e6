//! PPO's per-minibatch losses as two candle ops on the CPU, forward and backward written out,
//! in place of the ~100 small tensor ops of [`crate::rl::loss`] (each with its allocation and
//! autograd node). [`crate::rl::loss`] stays the reference: the tests hold these to its values
//! and gradients within float rounding.
//!
//! - [`ActorLoss`]: from the action means `μ (B, d)` and the std `σ (d,)`, the clipped
//!   surrogate over one or more groups of action dims (one group: the whole action; advantage
//!   mixing: the legs and the arm, each with its own log-probability and advantages), the
//!   entropy and its bonus, and the KL to the acting policy. Output `(6,)`: see [`ActorOut`].
//! - [`ValueLoss`]: from the values `V (B, k)`, the clipped value loss (a scalar).
//!
//! Equations, for a group `g` of dims `D`, sample `i` (advantages `A` already normalised):
//!
//! ```text
//! z_ij  = (a_ij − μ_ij)/σ_j
//! lp_i  = −½ Σ_{j∈D} z_ij² − Σ_{j∈D} ln σ_j − |D| ½ ln 2π
//! ρ_i   = exp(lp_i − lp_old,i)
//! S     = −(1/B) Σ_i min(ρ_i A_i, clip(ρ_i, 1 − ε, 1 + ε) A_i)          (summed over groups)
//! ∂S/∂lp_i = −(1/B) A_i ρ_i  where the unclipped term is the minimum (ties included), else 0
//! ∂lp_i/∂μ_ij = z_ij/σ_j,   ∂lp_i/∂σ_j = (z_ij² − 1)/σ_j
//! H     = Σ_j (½ + ½ ln 2π + ln σ_j),  bonus = Σ_j c_j (½ + ½ ln 2π + ln σ_j),  ∂/∂σ_j = c_j/σ_j
//! loss  = S − bonus
//! KL    = (1/B) Σ_i Σ_j [ln(σ_j/σ₀_j) + (σ₀_j² + (μ₀_ij − μ_ij)²)/(2σ_j²) − ½]   (no gradient)
//! V_clip = V_old + clip(V − V_old, −ε_v, ε_v)
//! L_V   = mean_{i,s} max((V − R)², (V_clip − R)²)
//! ∂L_V/∂V = 2(V − R)/n where the unclipped square is the larger (ties included), else
//!           2(V_clip − R)/n where |V − V_old| < ε_v, else 0       (n = B·k)
//! ```
//!
//! Numerics: the same `f32` quantities in a fixed sequential order, so a run is reproducible for
//! any thread count; the sums are ordered differently from candle's, so values differ from
//! [`crate::rl::loss`] by rounding (≤ 1e-5 relative in `tests/rl_math.rs`) — a purposeful change of
//! the faer path's numerics (2026-12-21). The `candle` kernels keep the tensor losses bit for bit.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Shape, Tensor};

const HALF_LOG_TWO_PI: f32 = 0.918_938_5;

/// One group of action dims with its own surrogate: `dims` (contiguous), the acting policy's
/// log-probabilities of the group's dims `(B,)` and the normalised advantages `(B,)`.
#[derive(Clone, Debug)]
pub struct SurrogateGroup {
    /// First dim of the group.
    pub start: usize,
    /// Number of dims.
    pub len: usize,
    /// `log π_old` of the group's dims, per sample.
    pub old_log_prob: Vec<f32>,
    /// Normalised advantages, per sample.
    pub advantages: Vec<f32>,
}

/// What [`ActorLoss`] needs besides `μ` and `σ`: the minibatch's actions `(B, d)`, its groups,
/// the clip `ε`, the entropy coefficient per dim `c (d,)`, and the acting policy's means
/// `(B, d)` and std `(d,)` (for the KL).
#[derive(Clone, Debug)]
pub struct ActorLoss {
    /// Actions `(B, d)`, row-major.
    pub actions: Vec<f32>,
    /// The surrogate's groups (their dims need not cover the action).
    pub groups: Vec<SurrogateGroup>,
    /// PPO's clip `ε`.
    pub clip: f32,
    /// Entropy coefficient per action dim `(d,)`.
    pub entropy_coefs: Vec<f32>,
    /// The acting policy's means `(B, d)`.
    pub old_mean: Vec<f32>,
    /// The acting policy's std `(d,)`.
    pub old_std: Vec<f32>,
}

/// The indices of [`ActorLoss`]'s `(6,)` output.
pub struct ActorOut;

impl ActorOut {
    /// `S − bonus` (differentiable).
    pub const LOSS: usize = 0;
    /// The clipped surrogate `S` (differentiable).
    pub const SURROGATE: usize = 1;
    /// The clip fraction: mean over groups of `mean_i(|ρ_i − 1| > ε)` (no gradient).
    pub const CLIP_FRACTION: usize = 2;
    /// The entropy `H` (differentiable).
    pub const ENTROPY: usize = 3;
    /// The entropy bonus (differentiable).
    pub const BONUS: usize = 4;
    /// The mean KL to the acting policy (no gradient).
    pub const KL: usize = 5;
}

/// `(A − mean A)/(std A + 1e-8)` with the population std, in `f32` (as
/// [`crate::rl::loss::normalize_advantages`]).
pub fn normalize(adv: &[f32]) -> Vec<f32> {
    let n = adv.len().max(1) as f32;
    let mean = adv.iter().sum::<f32>() / n;
    let var = adv.iter().map(|a| (a - mean) * (a - mean)).sum::<f32>() / n;
    let std = var.sqrt() + 1e-8;
    adv.iter().map(|a| (a - mean) / std).collect()
}

impl ActorLoss {
    /// The `(6,)` output (see [`ActorOut`]) for means `(B, d)` and std `(d,)`,
    /// differentiable in both.
    pub fn apply(self, mean: &Tensor, std: &Tensor) -> candle_core::Result<Tensor> {
        mean.contiguous()?.apply_op2(&std.contiguous()?, self)
    }

    /// Per group and sample `∂S/∂lp` (scaled by `1/B`, sign included), the surrogate, the clip
    /// fraction; and `z`. `b` rows, `d` dims.
    fn surrogate(&self, mu: &[f32], sigma: &[f32], b: usize, d: usize) -> Surrogate {
        let mut z = vec![0f32; b * d];
        for i in 0..b {
            for j in 0..d {
                z[i * d + j] = (self.actions[i * d + j] - mu[i * d + j]) / sigma[j];
            }
        }
        let inv_b = 1.0 / b.max(1) as f32;
        let mut dlp = Vec::with_capacity(self.groups.len());
        let (mut s_total, mut frac_total) = (0f32, 0f32);
        for g in &self.groups {
            let log_det: f32 = sigma[g.start..g.start + g.len].iter().map(|s| s.ln()).sum();
            let constant = g.len as f32 * HALF_LOG_TWO_PI;
            let (mut s, mut clipped) = (0f32, 0usize);
            let mut dg = vec![0f32; b];
            for i in 0..b {
                let row = &z[i * d + g.start..i * d + g.start + g.len];
                let quad: f32 = row.iter().map(|v| v * v).sum::<f32>() * -0.5;
                let lp = quad - log_det - constant;
                let ratio = (lp - g.old_log_prob[i]).exp();
                let a = g.advantages[i];
                let unclipped = ratio * a;
                let c = ratio.clamp(1.0 - self.clip, 1.0 + self.clip) * a;
                s += unclipped.min(c);
                if (ratio - 1.0).abs() > self.clip {
                    clipped += 1;
                }
                if unclipped <= c {
                    dg[i] = -inv_b * a * ratio;
                }
            }
            s_total += -s * inv_b;
            frac_total += clipped as f32 * inv_b;
            dlp.push(dg);
        }
        Surrogate {
            z,
            dlp,
            value: s_total,
            clip_fraction: frac_total / self.groups.len().max(1) as f32,
        }
    }
}

struct Surrogate {
    z: Vec<f32>,
    dlp: Vec<Vec<f32>>,
    value: f32,
    clip_fraction: f32,
}

fn f32s<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> candle_core::Result<&'a [f32]> {
    crate::rl::fused::f32_slice(s, l, "fused PPO loss", what)
}

/// The contiguous `F32` CPU values of `t`.
fn values(t: &Tensor) -> candle_core::Result<Vec<f32>> {
    t.flatten_all()?.to_vec1::<f32>()
}

impl CustomOp2 for ActorLoss {
    fn name(&self) -> &'static str {
        "pfg-ppo-actor-loss"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (b, d) = match l1.shape().dims() {
            [b, d] => (*b, *d),
            dims => candle_core::bail!("fused PPO loss: means must be (B, d), are {dims:?}"),
        };
        let (mu, sigma) = (f32s(s1, l1, "means")?, f32s(s2, l2, "std")?);
        let groups_fit = self
            .groups
            .iter()
            .all(|g| g.start + g.len <= d && g.old_log_prob.len() == b && g.advantages.len() == b);
        if sigma.len() != d
            || self.actions.len() != b * d
            || self.old_mean.len() != b * d
            || self.old_std.len() != d
            || self.entropy_coefs.len() != d
            || !groups_fit
        {
            candle_core::bail!(
                "fused PPO loss: means ({b}, {d}), std ({}), actions {}, old means {}, old std \
                 {}, entropy coefficients {}: sizes disagree (or a group lies outside the dims)",
                sigma.len(),
                self.actions.len(),
                self.old_mean.len(),
                self.old_std.len(),
                self.entropy_coefs.len()
            );
        }
        let sur = self.surrogate(mu, sigma, b, d);
        let log_sigma: Vec<f32> = sigma.iter().map(|s| s.ln()).collect();
        let entropy = log_sigma.iter().sum::<f32>() + d as f32 * (0.5 + HALF_LOG_TWO_PI);
        let bonus: f32 = log_sigma
            .iter()
            .zip(&self.entropy_coefs)
            .map(|(l, c)| c * (0.5 + HALF_LOG_TWO_PI + l))
            .sum();
        let mut kl = 0f32;
        for i in 0..b {
            for j in 0..d {
                let (s0, s1) = (self.old_std[j], sigma[j]);
                let dm = self.old_mean[i * d + j] - mu[i * d + j];
                kl += (log_sigma[j] - s0.ln()) + (s0 * s0 + dm * dm) / (2.0 * s1 * s1) - 0.5;
            }
        }
        kl /= b.max(1) as f32;
        let out = vec![
            sur.value - bonus,
            sur.value,
            sur.clip_fraction,
            entropy,
            bonus,
            kl,
        ];
        Ok((CpuStorage::F32(out), Shape::from(6)))
    }

    fn bwd(
        &self,
        mean: &Tensor,
        std: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (b, d) = mean.dims2()?;
        let (mu, sigma, g) = (values(mean)?, values(std)?, values(grad)?);
        // Upstream weights of ∂S, ∂H and ∂bonus.
        let w_s = g[ActorOut::LOSS] + g[ActorOut::SURROGATE];
        let w_h = g[ActorOut::ENTROPY];
        let w_bonus = g[ActorOut::BONUS] - g[ActorOut::LOSS];
        let sur = self.surrogate(&mu, &sigma, b, d);
        let mut g_mu = vec![0f32; b * d];
        let mut g_sigma: Vec<f32> = (0..d)
            .map(|j| (w_h + w_bonus * self.entropy_coefs[j]) / sigma[j])
            .collect();
        for (grp, dlp) in self.groups.iter().zip(&sur.dlp) {
            for j in grp.start..grp.start + grp.len {
                let inv_s = 1.0 / sigma[j];
                let mut acc = 0f32;
                for i in 0..b {
                    let (zij, gi) = (sur.z[i * d + j], w_s * dlp[i]);
                    g_mu[i * d + j] = gi * zij * inv_s;
                    acc += gi * (zij * zij - 1.0);
                }
                g_sigma[j] += acc * inv_s;
            }
        }
        Ok((
            Some(Tensor::from_vec(g_mu, (b, d), mean.device())?),
            Some(Tensor::from_vec(g_sigma, d, std.device())?),
        ))
    }
}

/// PPO's clipped value loss for values `V (B, k)` (see the module's equations): the old values
/// and the returns `(B, k)` row-major, the clip `ε_v`.
#[derive(Clone, Debug)]
pub struct ValueLoss {
    /// `V_old (B, k)`.
    pub old_values: Vec<f32>,
    /// `R (B, k)`.
    pub returns: Vec<f32>,
    /// `ε_v`.
    pub clip: f32,
}

impl ValueLoss {
    /// The loss, a scalar, differentiable in `values`.
    pub fn apply(self, values: &Tensor) -> candle_core::Result<Tensor> {
        values.contiguous()?.apply_op1(self)
    }
}

impl CustomOp1 for ValueLoss {
    fn name(&self) -> &'static str {
        "pfg-ppo-value-loss"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let v = f32s(s, l, "values")?;
        if v.len() != self.old_values.len() || v.len() != self.returns.len() {
            candle_core::bail!(
                "fused value loss: {} values, {} old values, {} returns",
                v.len(),
                self.old_values.len(),
                self.returns.len()
            );
        }
        let mut sum = 0f32;
        for ((&vi, &vo), &r) in v.iter().zip(&self.old_values).zip(&self.returns) {
            let u = (vi - r) * (vi - r);
            let vc = vo + (vi - vo).clamp(-self.clip, self.clip);
            let c = (vc - r) * (vc - r);
            sum += u.max(c);
        }
        let out = sum / v.len().max(1) as f32;
        Ok((CpuStorage::F32(vec![out]), Shape::from(())))
    }

    fn bwd(
        &self,
        values_t: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let v = values(values_t)?;
        let up = grad.flatten_all()?.to_vec1::<f32>()?[0];
        let scale = 2.0 * up / v.len().max(1) as f32;
        let g: Vec<f32> = v
            .iter()
            .zip(&self.old_values)
            .zip(&self.returns)
            .map(|((&vi, &vo), &r)| {
                let u = (vi - r) * (vi - r);
                let dv = vi - vo;
                let vc = vo + dv.clamp(-self.clip, self.clip);
                let c = (vc - r) * (vc - r);
                if u >= c {
                    scale * (vi - r)
                } else if dv.abs() < self.clip {
                    scale * (vc - r)
                } else {
                    0.0
                }
            })
            .collect();
        Ok(Some(Tensor::from_vec(
            g,
            values_t.shape(),
            values_t.device(),
        )?))
    }
}
