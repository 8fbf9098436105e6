//! PPO's losses and the diagonal-Gaussian quantities they need, as pure functions on candle
//! tensors (so they differentiate and test without a policy or an environment).
//!
//! Shapes: actions and means `(B, d)`, standard deviations `(d,)` (state-independent) or `(B, d)`,
//! per-sample quantities `(B,)`. Losses are scalars (rank-0 tensors), to be minimised.

use candle_core::{Result, Tensor};

const HALF_LOG_TWO_PI: f64 = 0.918_938_533_204_672_8;

/// `log N(a; μ, diag σ²) = -½ Σ_j ((a_j - μ_j)/σ_j)² - Σ_j log σ_j - (d/2) log 2π`, shape `(B,)`.
pub fn gaussian_log_prob(actions: &Tensor, mean: &Tensor, std: &Tensor) -> Result<Tensor> {
    let d = actions.dim(1)? as f64;
    let z = (actions - mean)?.broadcast_div(std)?;
    let quad = (z.sqr()?.sum(1)? * -0.5)?;
    let log_det = std.log()?.broadcast_as(actions.shape())?.sum(1)?;
    (quad - log_det)?.affine(1.0, -d * HALF_LOG_TWO_PI)
}

/// Entropy of a diagonal Gaussian, `Σ_j (½ + ½ log 2π + log σ_j)`, per sample `(B,)` when `std`
/// is `(B, d)` or a scalar when it is `(d,)`.
pub fn gaussian_entropy(std: &Tensor) -> Result<Tensor> {
    let d = std.dim(std.rank() - 1)? as f64;
    std.log()?
        .sum(std.rank() - 1)?
        .affine(1.0, d * (0.5 + HALF_LOG_TWO_PI))
}

/// The entropy bonus with a coefficient per action dim, `Σ_j c_j (½ + ½ log 2π + log σ_j)` for
/// a state-independent `std (d,)` and `coefs (d,)`; a scalar. With every `c_j = c` it is
/// `c ·` [`gaussian_entropy`].
pub fn weighted_gaussian_entropy(std: &Tensor, coefs: &[f64]) -> Result<Tensor> {
    let d = std.dim(0)?;
    if coefs.len() != d || std.rank() != 1 {
        candle_core::bail!(
            "weighted entropy: std must be (d,) with d = {} coefficients, has shape {:?}",
            coefs.len(),
            std.dims()
        );
    }
    let c: Vec<f32> = coefs.iter().map(|c| *c as f32).collect();
    let c = Tensor::new(c.as_slice(), std.device())?.to_dtype(std.dtype())?;
    let constant = coefs.iter().sum::<f64>() * (0.5 + HALF_LOG_TWO_PI);
    (std.log()? * c)?.sum_all()?.affine(1.0, constant)
}

/// `KL(N(μ₀, σ₀²) ‖ N(μ₁, σ₁²)) = Σ_j log(σ₁/σ₀) + (σ₀² + (μ₀ - μ₁)²)/(2σ₁²) - ½`, shape `(B,)`:
/// the statistic rsl_rl's adaptive learning rate follows.
pub fn gaussian_kl(
    old_mean: &Tensor,
    old_std: &Tensor,
    new_mean: &Tensor,
    new_std: &Tensor,
) -> Result<Tensor> {
    let shape = old_mean.shape();
    let (s0, s1) = (old_std.broadcast_as(shape)?, new_std.broadcast_as(shape)?);
    let log_ratio = (s1.log()? - s0.log()?)?;
    let num = (s0.sqr()? + (old_mean - new_mean)?.sqr()?)?;
    let frac = (num / (s1.sqr()? * 2.0)?)?;
    (log_ratio + frac)?.affine(1.0, -0.5)?.sum(1)
}

/// PPO's clipped surrogate, `-mean(min(ρ A, clip(ρ, 1 - ε, 1 + ε) A))` with
/// `ρ = exp(log π - log π_old)`; also returns the clip fraction `mean(|ρ - 1| > ε)`.
pub fn surrogate_loss(
    log_prob: &Tensor,
    old_log_prob: &Tensor,
    advantages: &Tensor,
    clip: f64,
) -> Result<(Tensor, Tensor)> {
    let ratio = (log_prob - old_log_prob)?.exp()?;
    let unclipped = (&ratio * advantages)?;
    let clipped = (ratio.clamp(1.0 - clip, 1.0 + clip)? * advantages)?;
    let loss = unclipped.minimum(&clipped)?.mean_all()?.neg()?;
    let frac = ratio
        .affine(1.0, -1.0)?
        .abs()?
        .gt(clip)?
        .to_dtype(ratio.dtype())?
        .mean_all()?;
    Ok((loss, frac))
}

/// PPO's clipped value loss, `mean(max((V - R)², (V_old + clip(V - V_old, -ε, ε) - R)²))`.
/// (rsl_rl's `use_clipped_value_loss`; value-loss coefficient applied by the caller.)
pub fn clipped_value_loss(
    values: &Tensor,
    old_values: &Tensor,
    returns: &Tensor,
    clip: f64,
) -> Result<Tensor> {
    let unclipped = (values - returns)?.sqr()?;
    let v_clip = (old_values + (values - old_values)?.clamp(-clip, clip)?)?;
    let clipped = (v_clip - returns)?.sqr()?;
    unclipped.maximum(&clipped)?.mean_all()
}

/// Normalises advantages to zero mean and unit standard deviation, `(A - mean)/(std + 1e-8)`.
pub fn normalize_advantages(adv: &Tensor) -> Result<Tensor> {
    let mean = adv.mean_all()?;
    let centred = adv.broadcast_sub(&mean)?;
    let std = centred.sqr()?.mean_all()?.sqrt()?.affine(1.0, 1e-8)?;
    centred.broadcast_div(&std)
}

/// Advantage mixing (Fu et al. 2022): `(A_leg + β A_arm, A_arm + β A_leg)`.
pub fn mix_advantages(a_leg: &Tensor, a_arm: &Tensor, beta: f64) -> Result<(Tensor, Tensor)> {
    Ok(((a_leg + (a_arm * beta)?)?, (a_arm + (a_leg * beta)?)?))
}
