//! A running observation normaliser, saved and exported with the policy.
//!
//! Per feature it keeps the count, mean and sum of squared deviations `M2`, merged batch by batch
//! with Chan et al.'s parallel update (numerically stable, order-independent up to rounding):
//!
//! `n = n_a + n_b`, `δ = μ_b - μ_a`, `μ = μ_a + δ n_b / n`, `M2 = M2_a + M2_b + δ² n_a n_b / n`,
//!
//! and normalises `x̂ = clip((x - μ) / √(σ² + ε), -c, c)` with `σ² = M2 / n`.

use crate::error::{Error, Result};
use crate::math::NnReal;
use serde::{Deserialize, Serialize};

/// Running mean and variance of `dim` features.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunningNormalizer {
    count: f64,
    mean: Vec<f64>,
    m2: Vec<f64>,
    /// Added to the variance before the square root. Default 1e-8.
    pub epsilon: f64,
    /// Normalised values are clipped to `[-clip, clip]`. Default 5 (legged_gym's `clip_observations` is 100; rsl_rl's normaliser uses none).
    pub clip: f64,
}

impl RunningNormalizer {
    /// An empty normaliser for `dim` features (identity until the first update).
    pub fn new(dim: usize) -> Self {
        RunningNormalizer {
            count: 0.0,
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
            epsilon: 1e-8,
            clip: 5.0,
        }
    }

    /// Checks a deserialised normaliser: `mean` and `M2` of one length, finite, `count ≥ 0`.
    pub fn check(&self, what: &str) -> crate::Result<()> {
        let ok = self.mean.len() == self.m2.len()
            && self.count >= 0.0
            && self.count.is_finite()
            && self.mean.iter().chain(&self.m2).all(|v| v.is_finite());
        if ok {
            Ok(())
        } else {
            Err(crate::Error::InvalidArgument {
                what: what.into(),
                message: format!(
                    "inconsistent normaliser: {} means, {} second moments, count {}",
                    self.mean.len(),
                    self.m2.len(),
                    self.count
                ),
            })
        }
    }

    /// Number of features.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Samples seen.
    pub fn count(&self) -> f64 {
        self.count
    }

    /// Per-feature mean.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// Per-feature (population) variance `M2 / n` (zeros before any sample).
    pub fn variance(&self) -> Vec<f64> {
        self.m2
            .iter()
            .map(|m| {
                if self.count > 0.0 {
                    m / self.count
                } else {
                    0.0
                }
            })
            .collect()
    }

    /// Merges a batch `(rows, dim)` row-major. Errors on a shape mismatch or non-finite values
    /// (naming the first offending row and feature), leaving the statistics unchanged.
    pub fn update(&mut self, batch: &[NnReal]) -> Result<()> {
        let d = self.dim();
        if d == 0 || batch.len() % d != 0 {
            return Err(Error::Shape {
                what: "normaliser batch".into(),
                expected: format!("(rows, {d})"),
                got: format!("{} values", batch.len()),
            });
        }
        if let Some(i) = batch.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                what: format!("observation row {} feature {}", i / d, i % d),
                value: batch[i].to_string(),
            });
        }
        let rows = batch.len() / d;
        if rows == 0 {
            return Ok(());
        }
        let nb = rows as f64;
        for j in 0..d {
            let mut mean_b = 0.0;
            for r in 0..rows {
                mean_b += batch[r * d + j] as f64;
            }
            mean_b /= nb;
            let mut m2_b = 0.0;
            for r in 0..rows {
                let e = batch[r * d + j] as f64 - mean_b;
                m2_b += e * e;
            }
            let n = self.count + nb;
            let delta = mean_b - self.mean[j];
            self.mean[j] += delta * nb / n;
            self.m2[j] += m2_b + delta * delta * self.count * nb / n;
        }
        self.count += nb;
        Ok(())
    }

    /// Normalises `(rows, dim)` values in place.
    pub fn normalize(&self, x: &mut [NnReal]) -> Result<()> {
        let d = self.dim();
        if d == 0 || x.len() % d != 0 {
            return Err(Error::Shape {
                what: "normaliser input".into(),
                expected: format!("(rows, {d})"),
                got: format!("{} values", x.len()),
            });
        }
        let var = self.variance();
        let inv: Vec<f64> = var
            .iter()
            .map(|v| 1.0 / (v + self.epsilon).sqrt())
            .collect();
        for (i, v) in x.iter_mut().enumerate() {
            let j = i % d;
            *v = (((*v as f64) - self.mean[j]) * inv[j]).clamp(-self.clip, self.clip) as NnReal;
        }
        Ok(())
    }
}

/// Overwrites every row of `x` (row-major, `replacement.len()` wide) that holds a NaN, an
/// infinity or an entry beyond `limit` in magnitude with `replacement` (e.g. the normaliser's
/// mean, which normalises to 0), and returns those rows' indices. Corrupted observations would
/// otherwise poison the running statistics for the rest of the run.
pub fn replace_bad_rows(x: &mut [NnReal], limit: f64, replacement: &[f64]) -> Vec<usize> {
    let d = replacement.len();
    if d == 0 {
        return Vec::new();
    }
    let mut bad = Vec::new();
    for (i, row) in x.chunks_mut(d).enumerate() {
        if row
            .iter()
            .any(|v| !v.is_finite() || (*v as f64).abs() > limit)
        {
            for (v, r) in row.iter_mut().zip(replacement) {
                *v = *r as NnReal;
            }
            bad.push(i);
        }
    }
    bad
}

/// The rows of `x` (row-major, `dim` wide) not listed in `skip` (sorted), copied.
pub fn rows_except(x: &[NnReal], dim: usize, skip: &[usize]) -> Vec<NnReal> {
    if skip.is_empty() || dim == 0 {
        return x.to_vec();
    }
    x.chunks(dim)
        .enumerate()
        .filter(|(i, _)| skip.binary_search(i).is_err())
        .flat_map(|(_, r)| r.iter().copied())
        .collect()
}
