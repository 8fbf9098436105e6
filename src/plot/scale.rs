//! Axis ranges, ticks and clipping of the line figures.

use super::*;
/// The `q`-quantile (0 ≤ q ≤ 1, nearest rank) of `v`, or `None` when empty.
pub(super) fn quantile(v: &mut [f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let i = ((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    v.get(i).copied()
}

/// A range that is not empty: `(lo, hi)` widened when they coincide.
pub(super) fn nonempty(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        (0.0, 1.0)
    } else if hi - lo > 1e-12 * lo.abs().max(hi.abs()).max(1e-300) {
        (lo, hi)
    } else {
        let d = (lo.abs() * 0.05).max(0.5);
        (lo - d, hi + d)
    }
}

pub(super) fn data_ranges(plot: &LinePlot, layers: &[Layer]) -> ((f64, f64), (f64, f64)) {
    let x = plot.x_range.unwrap_or_else(|| {
        layers
            .iter()
            .flat_map(|l| l.raw.iter().chain(l.line.iter()).map(|p| p.0))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            })
    });
    let mut x = nonempty(x.0.min(x.1), x.0.max(x.1));
    // Logs that start at iteration 1 or after the first rollout start the axis at 0.
    if plot.x_range.is_none() && x.0 > 0.0 && x.0 <= 0.05 * (x.1 - x.0) {
        x.0 = 0.0;
    }
    let inside = |p: &(f64, f64)| p.0 >= x.0 && p.0 <= x.1;
    let y = plot.y_range.unwrap_or_else(|| {
        let mut ys: Vec<f64> = plot
            .hlines
            .iter()
            .map(|h| h.0)
            .filter(|v| v.is_finite())
            .collect();
        for l in layers {
            ys.extend(l.line.iter().filter(|p| inside(p)).map(|p| p.1));
            ys.extend(
                l.band
                    .iter()
                    .filter(|p| p.0 >= x.0 && p.0 <= x.1)
                    .flat_map(|p| [p.1, p.2]),
            );
            let mut raw: Vec<f64> = l.raw.iter().filter(|p| inside(p)).map(|p| p.1).collect();
            if l.window.is_some() {
                ys.extend(quantile(&mut raw, 0.005));
                ys.extend(quantile(&mut raw, 0.995));
            } else {
                ys.extend(raw);
            }
        }
        let (lo, hi) = ys
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(*v), b.max(*v))
            });
        let (lo, hi) = nonempty(lo, hi);
        let pad = 0.05 * (hi - lo);
        (lo - pad, hi + pad)
    });
    (x, nonempty(y.0.min(y.1), y.0.max(y.1)))
}

/// The tick labels plotters draws for `lo..hi` with at most `n` ticks, formatted alike: the
/// decimals the tick step needs, `k`/`M` for large values, scientific notation for tiny ones.
pub(super) fn tick_format(lo: f64, hi: f64, n: usize) -> impl Fn(&f64) -> String {
    use plotters::prelude::Ranged;
    let ticks = plotters::coord::types::RangedCoordf64::from(lo..hi).key_points(n);
    let step = ticks
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(f64::INFINITY, f64::min);
    let step = if step.is_finite() && step > 0.0 {
        step
    } else {
        (hi - lo).abs().max(1e-300)
    };
    let big = ticks.iter().fold(0.0f64, |m, t| m.max(t.abs()));
    let (scale, suffix, sci) = if big >= 1e6 {
        (1e6, "M", false)
    } else if big >= 1e4 {
        (1e3, "k", false)
    } else {
        (1.0, "", big > 0.0 && big < 1e-3)
    };
    let decimals = ((-(step / scale).log10() - 1e-6).ceil().max(0.0) as usize).min(9);
    move |v: &f64| {
        if v.abs() < step * 1e-6 {
            if suffix.is_empty() && !sci {
                format!("{:.*}", decimals, 0.0)
            } else {
                "0".to_string()
            }
        } else if sci {
            format!("{v:.1e}")
        } else {
            format!("{:.*}{suffix}", decimals, v / scale)
        }
    }
}

/// Splits `points` into the runs of segments inside `[x0, x1] × [y0, y1]` (Liang–Barsky), so
/// that nothing is drawn outside the frame.
pub(super) fn clip_polyline(
    points: &[(f64, f64)],
    x: (f64, f64),
    y: (f64, f64),
) -> Vec<Vec<(f64, f64)>> {
    let clip = |p: (f64, f64), q: (f64, f64)| {
        let (dx, dy) = (q.0 - p.0, q.1 - p.1);
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for (a, b) in [
            (-dx, p.0 - x.0),
            (dx, x.1 - p.0),
            (-dy, p.1 - y.0),
            (dy, y.1 - p.1),
        ] {
            if a == 0.0 {
                if b < 0.0 {
                    return None;
                }
            } else {
                let r = b / a;
                if a < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
                if t0 > t1 {
                    return None;
                }
            }
        }
        Some((
            (p.0 + t0 * dx, p.1 + t0 * dy),
            (p.0 + t1 * dx, p.1 + t1 * dy),
        ))
    };
    let mut out = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    for w in points.windows(2) {
        match clip(w[0], w[1]) {
            Some((a, b)) => {
                if cur.last() != Some(&a) {
                    if cur.len() >= 2 {
                        out.push(std::mem::take(&mut cur));
                    }
                    cur.clear();
                    cur.push(a);
                }
                cur.push(b);
            }
            None => {
                if cur.len() >= 2 {
                    out.push(std::mem::take(&mut cur));
                }
                cur.clear();
            }
        }
    }
    if cur.len() >= 2 {
        out.push(cur);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_formatted_alike() {
        let f = tick_format(0.0, 1.0, 6);
        assert_eq!(
            (f(&0.0), f(&0.2), f(&1.0)),
            ("0.0".into(), "0.2".into(), "1.0".into())
        );
        let f = tick_format(0.0, 6.2e6, 7);
        assert_eq!((f(&0.0), f(&2e6)), ("0".into(), "2M".into()));
        let f = tick_format(0.0, 2000.0, 5);
        assert_eq!(f(&500.0), "500");
    }

    #[test]
    fn polylines_are_clipped_at_the_frame() {
        let runs = clip_polyline(
            &[(0.0, 0.0), (1.0, 2.0), (2.0, 0.0), (3.0, 0.5)],
            (0.0, 3.0),
            (0.0, 1.0),
        );
        assert_eq!(runs.len(), 2);
        assert_eq!(runs[0], vec![(0.0, 0.0), (0.5, 1.0)]);
        assert_eq!(runs[1], vec![(1.5, 1.0), (2.0, 0.0), (3.0, 0.5)]);
    }
}
