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
        let b = self.batch_moments(batch)?;
        self.merge(&b)
    }

    /// The moments of a batch `(rows, dim)` row-major, checked as [`RunningNormalizer::update`]
    /// checks it (what data-parallel training pools across processes before merging).
    pub fn batch_moments(&self, batch: &[NnReal]) -> Result<BatchMoments> {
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
        let mut b = BatchMoments::empty(d);
        if rows == 0 {
            return Ok(b);
        }
        let nb = rows as f64;
        b.count = nb;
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
            b.mean[j] = mean_b;
            b.m2[j] = m2_b;
        }
        Ok(b)
    }

    /// Merges a batch's moments (Chan's update, as in the module docs); a batch of no rows
    /// changes nothing.
    pub fn merge(&mut self, b: &BatchMoments) -> Result<()> {
        if b.dim() != self.dim() {
            return Err(Error::len_mismatch(
                "normaliser batch moments",
                self.dim(),
                b.dim(),
            ));
        }
        if b.count == 0.0 {
            return Ok(());
        }
        let nb = b.count;
        for j in 0..self.dim() {
            let n = self.count + nb;
            let delta = b.mean[j] - self.mean[j];
            self.mean[j] += delta * nb / n;
            self.m2[j] += b.m2[j] + delta * delta * self.count * nb / n;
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

/// The count, mean and sum of squared deviations `M2` of one batch, per feature.
#[derive(Clone, Debug, PartialEq)]
pub struct BatchMoments {
    /// Rows.
    pub count: f64,
    /// Per-feature mean.
    pub mean: Vec<f64>,
    /// Per-feature `Σ (x − μ)²`.
    pub m2: Vec<f64>,
}

impl BatchMoments {
    /// No rows, `dim` features.
    pub fn empty(dim: usize) -> Self {
        BatchMoments {
            count: 0.0,
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
        }
    }

    /// Number of features.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// The moments of the two batches together (Chan's rule; `self` first).
    pub fn combine(&self, other: &BatchMoments) -> BatchMoments {
        if other.count == 0.0 {
            return self.clone();
        }
        if self.count == 0.0 {
            return other.clone();
        }
        let n = self.count + other.count;
        let mut out = BatchMoments::empty(self.dim());
        out.count = n;
        for j in 0..self.dim() {
            let delta = other.mean[j] - self.mean[j];
            out.mean[j] = self.mean[j] + delta * other.count / n;
            out.m2[j] = self.m2[j] + other.m2[j] + delta * delta * self.count * other.count / n;
        }
        out
    }

    /// `[count, mean…, M2…]`.
    pub fn to_flat(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(1 + 2 * self.dim());
        v.push(self.count);
        v.extend(&self.mean);
        v.extend(&self.m2);
        v
    }

    /// The inverse of [`BatchMoments::to_flat`] for `dim` features.
    pub fn from_flat(flat: &[f64], dim: usize) -> Result<Self> {
        if flat.len() != 1 + 2 * dim {
            return Err(Error::len_mismatch(
                "batch moments",
                1 + 2 * dim,
                flat.len(),
            ));
        }
        Ok(BatchMoments {
            count: flat[0],
            mean: flat[1..1 + dim].to_vec(),
            m2: flat[1 + dim..].to_vec(),
        })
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

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(rows: usize, dim: usize, shift: f32) -> Vec<NnReal> {
        (0..rows * dim)
            .map(|i| ((i * 7919) % 101) as f32 * 0.1 + shift * (i % dim) as f32)
            .collect()
    }

    #[test]
    fn combined_moments_of_a_split_batch_are_the_whole_batch_moments() {
        let (d, whole) = (3, batch(23, 3, 2.0));
        let n = RunningNormalizer::new(d);
        let all = n.batch_moments(&whole).unwrap();
        let (a, b) = whole.split_at(9 * d);
        let parts = n
            .batch_moments(a)
            .unwrap()
            .combine(&n.batch_moments(b).unwrap());
        assert_eq!(parts.count, all.count);
        for j in 0..d {
            assert!((parts.mean[j] - all.mean[j]).abs() < 1e-12);
            assert!((parts.m2[j] - all.m2[j]).abs() < 1e-9 * all.m2[j].max(1.0));
        }
        // An empty batch is the identity on either side.
        let empty = BatchMoments::empty(d);
        assert_eq!(empty.combine(&all), all);
        assert_eq!(all.combine(&empty), all);
        let flat = all.to_flat();
        assert_eq!(BatchMoments::from_flat(&flat, d).unwrap(), all);
        assert!(BatchMoments::from_flat(&flat[1..], d).is_err());
    }

    #[test]
    fn update_is_the_merge_of_the_batch_moments() {
        let d = 4;
        let (mut by_update, mut by_merge) = (RunningNormalizer::new(d), RunningNormalizer::new(d));
        for k in 0..3 {
            let b = batch(5 + k, d, k as f32);
            by_update.update(&b).unwrap();
            let m = by_merge.batch_moments(&b).unwrap();
            by_merge.merge(&m).unwrap();
        }
        assert_eq!(by_update, by_merge);
        by_merge.merge(&BatchMoments::empty(d)).unwrap();
        assert_eq!(by_update, by_merge);
        assert!(by_merge.merge(&BatchMoments::empty(d + 1)).is_err());
    }
}
