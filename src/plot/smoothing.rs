//! Smoothing of noisy series (a centred moving average, twice) and seed bands across runs.

/// Under [`Smoothing::Auto`], series with fewer points than this are drawn raw.
pub const MIN_SMOOTH_POINTS: usize = 20;

/// Under [`Smoothing::Auto`], a series is smoothed when its roughness (Σ|Δ²y| / Σ|Δy|, about 1.7
/// for white noise, about 0 for a densely sampled smooth curve) is at least this.
pub const ROUGHNESS_THRESHOLD: f64 = 0.5;

/// How [`LinePlot`](super::LinePlot) and [`band_plot`](super::band_plot) smooth a series: a centred moving average (no lag, so
/// curves of different runs stay aligned on x) of `window` points applied twice, i.e. triangular
/// weights over `2 · window − 1` points (one pass of a box leaves visible ripple). The windows
/// are truncated at the ends (the last point averages only the points before it), so the ends
/// are noisier and lean towards the interior.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Smoothing {
    /// The default: a centred moving average over [`auto_window`]`(n)` points for series of at
    /// least [`MIN_SMOOTH_POINTS`] points whose x never decreases and that look noisy (see
    /// [`ROUGHNESS_THRESHOLD`]); raw values otherwise (short series, smooth signals,
    /// trajectories such as x–z paths).
    #[default]
    Auto,
    /// Raw values only.
    None,
    /// A centred moving average over this many points, applied twice (made odd by adding one
    /// to an even number; 0 and 1 mean no smoothing), whatever the series.
    Window(usize),
}

impl Smoothing {
    /// The moving-average window this setting gives `points` (finite, in drawing order), or
    /// `None` when they are drawn raw.
    pub fn window_for(self, points: &[(f64, f64)]) -> Option<usize> {
        match self {
            Smoothing::None => None,
            Smoothing::Window(w) => (w >= 2 && points.len() >= 2).then_some(w | 1),
            Smoothing::Auto => {
                let increasing = points.windows(2).all(|w| w[1].0 >= w[0].0);
                (points.len() >= MIN_SMOOTH_POINTS
                    && increasing
                    && roughness(points) >= ROUGHNESS_THRESHOLD)
                    .then(|| auto_window(points.len()))
            }
        }
    }
}

/// The automatic moving-average window for a series of `n` points: about `n / 20` (odd, at
/// least 3), e.g. 15 points for 300 iterations and 101 for 2000 (applied twice, so each smoothed
/// value weighs about `n / 10` points).
pub fn auto_window(n: usize) -> usize {
    ((n as f64 / 20.0).round() as usize).max(3) | 1
}

/// Σ|Δ²y| / Σ|Δy| of the points in order (0 for a constant or a straight line).
pub(super) fn roughness(points: &[(f64, f64)]) -> f64 {
    let d1: f64 = points.windows(2).map(|w| (w[1].1 - w[0].1).abs()).sum();
    let d2: f64 = points
        .windows(3)
        .map(|w| (w[2].1 - 2.0 * w[1].1 + w[0].1).abs())
        .sum();
    if d1 > 0.0 { d2 / d1 } else { 0.0 }
}

/// The centred moving average of `values` over `window` points (`window / 2` on each side),
/// truncated at the ends; `window` ≤ 1 returns the values.
pub fn moving_average(values: &[f64], window: usize) -> Vec<f64> {
    let n = values.len();
    let h = window / 2;
    let mut prefix = Vec::with_capacity(n + 1);
    let mut acc = 0.0;
    prefix.push(acc);
    for v in values {
        acc += v;
        prefix.push(acc);
    }
    (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(h), (i + h + 1).min(n));
            (prefix[b] - prefix[a]) / (b - a) as f64
        })
        .collect()
}

/// `points` with their y replaced by [`moving_average`] over `window` points applied twice.
pub fn smooth(points: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    let ys: Vec<f64> = points.iter().map(|p| p.1).collect();
    points
        .iter()
        .zip(moving_average(&moving_average(&ys, window), window))
        .map(|(p, y)| (p.0, y))
        .collect()
}

pub(super) fn finite(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect()
}

/// What the shaded band of [`band_plot`](super::band_plot) spans at each x, across the seeds of one method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Band {
    /// The default: from the lowest to the highest seed (with the usual 2–5 seeds a standard
    /// deviation says little).
    #[default]
    MinMax,
    /// The mean ± one sample standard deviation (n − 1 in the denominator; 0 for one seed).
    Std,
}

/// The seed band of one method: `(x, mean, low, high)` of the seeds' smoothed curves. Each seed
/// is sorted by x and smoothed on its own (`smoothing` resolved per seed), then every seed is
/// linearly interpolated at the union of the seeds' x values inside the range that all seeds
/// cover (for iteration-indexed logs: every logged iteration). Non-finite points and empty seeds
/// are dropped; no seeds give an empty band.
pub fn seed_band(
    seeds: &[Vec<(f64, f64)>],
    smoothing: Smoothing,
    band: Band,
) -> Vec<(f64, f64, f64, f64)> {
    let curves: Vec<Vec<(f64, f64)>> = seeds
        .iter()
        .map(|s| {
            let mut p = finite(s);
            p.sort_by(|a, b| a.0.total_cmp(&b.0));
            match smoothing.window_for(&p) {
                Some(w) => smooth(&p, w),
                None => p,
            }
        })
        .filter(|c| !c.is_empty())
        .collect();
    let lo = curves
        .iter()
        .filter_map(|c| c.first().map(|p| p.0))
        .fold(f64::NEG_INFINITY, f64::max);
    let hi = curves
        .iter()
        .filter_map(|c| c.last().map(|p| p.0))
        .fold(f64::INFINITY, f64::min);
    let mut xs: Vec<f64> = curves
        .iter()
        .flat_map(|c| c.iter().map(|p| p.0))
        .filter(|x| *x >= lo && *x <= hi)
        .collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let n = curves.len() as f64;
    xs.into_iter()
        .map(|x| {
            let v: Vec<f64> = curves.iter().map(|c| interpolate(c, x)).collect();
            let mean = v.iter().sum::<f64>() / n;
            let (l, h) = match band {
                Band::MinMax => (
                    v.iter().copied().fold(f64::INFINITY, f64::min),
                    v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                ),
                Band::Std => {
                    let sd = if v.len() > 1 {
                        (v.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
                    } else {
                        0.0
                    };
                    (mean - sd, mean + sd)
                }
            };
            (x, mean, l, h)
        })
        .collect()
}

/// `c` (sorted by x, not empty) linearly interpolated at `x`, held constant outside its range.
pub(super) fn interpolate(c: &[(f64, f64)], x: f64) -> f64 {
    let i = c.partition_point(|p| p.0 < x);
    match (i.checked_sub(1).and_then(|j| c.get(j)), c.get(i)) {
        (_, Some(b)) if b.0 == x => b.1,
        (Some(a), Some(b)) if b.0 > a.0 => a.1 + (b.1 - a.1) * (x - a.0) / (b.0 - a.0),
        (Some(a), _) => a.1,
        (None, Some(b)) => b.1,
        (None, None) => f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_average_is_centred_and_truncated_at_the_ends() {
        let v = [0.0, 3.0, 6.0, 9.0, 12.0];
        assert_eq!(moving_average(&v, 3), vec![1.5, 3.0, 6.0, 9.0, 10.5]);
        assert_eq!(moving_average(&v, 1), v.to_vec());
        assert!(moving_average(&[], 5).is_empty());
    }

    #[test]
    fn auto_smoothing_skips_short_smooth_and_non_monotone_series() {
        let noisy: Vec<(f64, f64)> = (0..300)
            .map(|i| (i as f64, if i % 2 == 0 { 1.0 } else { -1.0 }))
            .collect();
        assert_eq!(Smoothing::Auto.window_for(&noisy), Some(15));
        assert_eq!(Smoothing::Auto.window_for(&noisy[..10]), None);
        let smooth: Vec<(f64, f64)> = (0..300)
            .map(|i| (i as f64, (i as f64 * 0.01).sin()))
            .collect();
        assert_eq!(Smoothing::Auto.window_for(&smooth), None);
        let back: Vec<(f64, f64)> = noisy.iter().rev().copied().collect();
        assert_eq!(Smoothing::Auto.window_for(&back), None);
        assert_eq!(Smoothing::Window(4).window_for(&noisy[..5]), Some(5));
        assert_eq!(Smoothing::None.window_for(&noisy), None);
        assert_eq!(auto_window(2000), 101);
    }

    #[test]
    fn seed_band_aligns_seeds_on_the_common_x() {
        let a = vec![(0.0, 0.0), (1.0, 1.0), (2.0, 2.0), (3.0, 3.0)];
        let b = vec![(1.0, 3.0), (3.0, 5.0), (4.0, 9.0)];
        let band = seed_band(&[a.clone(), b.clone()], Smoothing::None, Band::MinMax);
        assert_eq!(
            band,
            vec![
                (1.0, 2.0, 1.0, 3.0),
                (2.0, 3.0, 2.0, 4.0),
                (3.0, 4.0, 3.0, 5.0)
            ]
        );
        let sd = seed_band(&[a, b], Smoothing::None, Band::Std);
        let s = 2f64.sqrt();
        assert!((sd[0].2 - (2.0 - s)).abs() < 1e-12 && (sd[0].3 - (2.0 + s)).abs() < 1e-12);
        assert!(seed_band(&[], Smoothing::Auto, Band::MinMax).is_empty());
    }
}
