//! Small helpers for the PNG figures the examples and the runner write (plotters, bitmap backend).
//!
//! Line figures ([`line_plot`], [`LinePlot`]) draw long noisy series (learning curves) as faint
//! raw values under a centred moving average ([`Smoothing`]), with a few formatted ticks, a light
//! major grid and the legend in a strip above the axes; [`band_plot`] draws, per method, the mean
//! over seeds of the smoothed curves over a band across the seeds ([`Band`]); [`panels`] puts
//! several such plots into one figure.
//!
//! Text needs a font: [`register_system_font`] loads a sans-serif TrueType file from the usual
//! system locations (DejaVu, Liberation, Noto) once per process. Without one, figures are still
//! written, with axes but without labels.

use std::path::PathBuf;
use std::sync::OnceLock;

const CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/noto/NotoSans-Regular.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
    "C:\\Windows\\Fonts\\arial.ttf",
];

/// Registers the first system font found as plotters' `"sans-serif"`; returns its path, or
/// `None` (figures then carry no text). Set `PFG_FONT` to choose a file.
pub fn register_system_font() -> Option<PathBuf> {
    static FONT: OnceLock<Option<PathBuf>> = OnceLock::new();
    FONT.get_or_init(|| {
        let env = std::env::var_os("PFG_FONT").map(PathBuf::from);
        let paths = env.into_iter().chain(CANDIDATES.iter().map(PathBuf::from));
        for p in paths {
            if let Ok(bytes) = std::fs::read(&p) {
                let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font(
                    "sans-serif",
                    plotters::style::FontStyle::Normal,
                    leaked,
                )
                .is_ok()
                {
                    return Some(p);
                }
            }
        }
        None
    })
    .clone()
}

/// Whether text can be drawn (a font was registered).
pub fn has_font() -> bool {
    register_system_font().is_some()
}

/// Series colours, in order: matplotlib's "tab10" palette (distinguishable in print and for most
/// colour-blind readers).
const PALETTE: [(u8, u8, u8); 8] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
];

fn palette(i: usize) -> plotters::style::RGBColor {
    let (r, g, b) = PALETTE[i % PALETTE.len()];
    plotters::style::RGBColor(r, g, b)
}

/// Under [`Smoothing::Auto`], series with fewer points than this are drawn raw.
pub const MIN_SMOOTH_POINTS: usize = 20;

/// Under [`Smoothing::Auto`], a series is smoothed when its roughness (Σ|Δ²y| / Σ|Δy|, about 1.7
/// for white noise, about 0 for a densely sampled smooth curve) is at least this.
pub const ROUGHNESS_THRESHOLD: f64 = 0.5;

/// How [`LinePlot`] and [`band_plot`] smooth a series: a centred moving average (no lag, so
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
fn roughness(points: &[(f64, f64)]) -> f64 {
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

fn finite(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect()
}

/// What the shaded band of [`band_plot`] spans at each x, across the seeds of one method.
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
fn interpolate(c: &[(f64, f64)], x: f64) -> f64 {
    let i = c.partition_point(|p| p.0 < x);
    match (i.checked_sub(1).and_then(|j| c.get(j)), c.get(i)) {
        (_, Some(b)) if b.0 == x => b.1,
        (Some(a), Some(b)) if b.0 > a.0 => a.1 + (b.1 - a.1) * (x - a.0) / (b.0 - a.0),
        (Some(a), _) => a.1,
        (None, Some(b)) => b.1,
        (None, None) => f64::NAN,
    }
}

/// Options of a line or band figure, with documented defaults ([`LinePlot::new`]).
#[derive(Clone, Debug, PartialEq)]
pub struct LinePlot {
    /// Title above the axes (empty: none).
    pub title: String,
    /// x-axis label; give the unit, e.g. `"time [s]"`, `"iteration"`.
    pub x_label: String,
    /// y-axis label; give the unit, e.g. `"IK solution rate (fraction of steps)"`.
    pub y_label: String,
    /// Default [`Smoothing::Auto`]. Smoothed series are drawn as their raw values (thin, light)
    /// under the moving average (thick); a note under the legend gives the window.
    pub smoothing: Smoothing,
    /// Default `None`: the range of the data.
    pub x_range: Option<(f64, f64)>,
    /// Default `None`: the range of the smoothed curves (and bands), of the raw values of
    /// unsmoothed series, of the 0.5–99.5 % quantiles of the raw values of smoothed series and
    /// of `hlines`, padded by 5 %; lines are clipped at the frame, so a few raw outliers can
    /// leave it. Give a range (e.g. `(0.0, 1.0)` for a rate) to fix it.
    pub y_range: Option<(f64, f64)>,
    /// Dashed horizontal reference levels, each with a label drawn at its right end (empty:
    /// none). Default none.
    pub hlines: Vec<(f64, String)>,
    /// What the shaded band of [`band_plot`] spans. Default [`Band::MinMax`].
    pub band: Band,
    /// Whether to draw the legend (a strip above the axes, so it never covers data; drawn when
    /// there are two or more series, or bands). Default `true`.
    pub legend: bool,
    /// Image size in pixels (width, height) when the plot is a figure of its own. Default
    /// 900 × 500.
    pub size: (u32, u32),
}

impl Default for LinePlot {
    fn default() -> Self {
        Self {
            title: String::new(),
            x_label: String::new(),
            y_label: String::new(),
            smoothing: Smoothing::Auto,
            x_range: None,
            y_range: None,
            hlines: Vec::new(),
            band: Band::MinMax,
            legend: true,
            size: (900, 500),
        }
    }
}

impl LinePlot {
    /// A plot with this title and axis labels and the defaults of the fields.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            ..Self::default()
        }
    }

    /// Writes a PNG of the named `(x, y)` series (non-finite points are skipped).
    pub fn write(
        &self,
        path: &std::path::Path,
        series: &[(&str, Vec<(f64, f64)>)],
    ) -> crate::Result<()> {
        render(
            path,
            self.size,
            &self.title,
            &[Panel::Lines(self, series)],
            1,
        )
    }
}

/// Writes a PNG line plot of one or more `(x, y)` series with axis labels (when a font is
/// available), e.g. learning curves: [`LinePlot::new`]`(title, x_label, y_label)` with its
/// defaults (automatic smoothing of long noisy series, legend above the axes) and `hline` as a
/// dashed reference level.
pub fn line_plot(
    path: &std::path::Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(&str, Vec<(f64, f64)>)],
    hline: Option<f64>,
) -> crate::Result<()> {
    let mut plot = LinePlot::new(title, x_label, y_label);
    plot.hlines.extend(hline.map(|h| (h, String::new())));
    plot.write(path, series)
}

/// Writes a PNG of seed bands: per method (a name and its seeds' `(x, y)` curves, e.g.
/// `(iteration, value)`), the across-seed mean of the smoothed curves as a line over a shaded
/// band ([`seed_band`] with `plot.smoothing` and `plot.band`). The legend gives each method's
/// number of seeds, and a note says what the line and the band are.
pub fn band_plot(
    path: &std::path::Path,
    plot: &LinePlot,
    methods: &[MethodSeeds<'_>],
) -> crate::Result<()> {
    render(
        path,
        plot.size,
        &plot.title,
        &[Panel::Bands(plot, methods)],
        1,
    )
}

/// One method's curves, one `(x, y)` series per seed.
pub type SeedCurves = Vec<Vec<(f64, f64)>>;

/// A named method with its seeds' curves (for [`band_plot`] and [`Panel::Bands`]).
pub type MethodSeeds<'a> = (&'a str, SeedCurves);

/// One panel of [`panels`]: a plot's options with its series (as [`LinePlot::write`]) or its
/// methods' seed curves (as [`band_plot`]).
#[derive(Clone, Copy, Debug)]
pub enum Panel<'a> {
    /// Named `(x, y)` series.
    Lines(&'a LinePlot, &'a [(&'a str, Vec<(f64, f64)>)]),
    /// Named methods, each with its seeds' `(x, y)` curves.
    Bands(&'a LinePlot, &'a [MethodSeeds<'a>]),
}

/// Writes a PNG of several panels on a grid of `columns` columns (filled row by row) under one
/// `title`, `size` pixels in all; each panel keeps its own title (drawn smaller, when not empty),
/// labels, ranges and legend, and ignores its `size`.
pub fn panels(
    path: &std::path::Path,
    title: &str,
    panels: &[Panel<'_>],
    columns: usize,
    size: (u32, u32),
) -> crate::Result<()> {
    render(path, size, title, panels, columns.max(1))
}

fn plot_err(path: &std::path::Path, e: impl std::fmt::Display) -> crate::Error {
    crate::Error::InvalidArgument {
        what: format!("plot {}", path.display()),
        message: e.to_string(),
    }
}

type Area<'a> =
    plotters::drawing::DrawingArea<plotters::prelude::BitMapBackend<'a>, plotters::coord::Shift>;

fn font(size: u32, color: plotters::style::RGBColor) -> plotters::style::TextStyle<'static> {
    use plotters::style::{Color, IntoFont};
    ("sans-serif", size).into_font().color(&color.to_rgba())
}

/// The font of `size` px, or smaller (down to 11 px) until `text` fits the width of `area`.
fn fitted(area: &Area<'_>, text: &str, size: u32) -> plotters::style::TextStyle<'static> {
    let width = area.dim_in_pixel().0.saturating_sub(16);
    let mut size = size;
    while size > 11
        && area
            .estimate_text_size(text, &font(size, INK))
            .is_ok_and(|(w, _)| w > width)
    {
        size -= 1;
    }
    font(size, INK)
}

const INK: plotters::style::RGBColor = plotters::style::RGBColor(30, 30, 30);
const MUTED: plotters::style::RGBColor = plotters::style::RGBColor(100, 100, 100);

fn render(
    path: &std::path::Path,
    size: (u32, u32),
    title: &str,
    panels: &[Panel<'_>],
    columns: usize,
) -> crate::Result<()> {
    use plotters::prelude::*;
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    if size.0 < 200 || size.1 < 150 || size.0 > 10_000 || size.1 > 10_000 {
        return Err(plot_err(
            path,
            format!(
                "image size {} × {} is outside 200 × 150 … 10000 × 10000",
                size.0, size.1
            ),
        ));
    }
    if panels.is_empty() {
        return Err(plot_err(path, "no panels to draw"));
    }
    let rows = panels.len().div_ceil(columns);
    if size.0 as usize / columns < 160 || (size.1 as usize).saturating_sub(36) / rows < 120 {
        return Err(plot_err(
            path,
            format!(
                "{} panels on {columns} columns leave less than 160 × 120 px each in {} × {}",
                panels.len(),
                size.0,
                size.1
            ),
        ));
    }
    let text = has_font();
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let body = if text && !title.is_empty() {
        let (top, body) = root.split_vertically(36);
        top.draw(&Text::new(
            title.to_string(),
            (size.0 as i32 / 2, 10),
            fitted(&top, title, 18).pos(Pos::new(HPos::Center, VPos::Top)),
        ))
        .map_err(|e| plot_err(path, e))?;
        body
    } else {
        root.clone()
    };
    let cells = body.split_evenly((rows, columns));
    let own_titles = panels.len() > 1;
    for (panel, cell) in panels.iter().zip(cells.iter()) {
        draw_panel(cell, path, panel, text, own_titles)?;
    }
    root.present().map_err(|e| plot_err(path, e))
}

/// A series or a method as drawn: its colour, raw points and smoothed curve (lines) or band.
struct Layer {
    name: String,
    color: plotters::style::RGBColor,
    raw: Vec<(f64, f64)>,
    window: Option<usize>,
    line: Vec<(f64, f64)>,
    band: Vec<(f64, f64, f64)>,
    seeds: Option<usize>,
}

fn layers<'a>(panel: &Panel<'a>) -> (&'a LinePlot, Vec<Layer>) {
    match panel {
        Panel::Lines(plot, series) => (
            plot,
            series
                .iter()
                .enumerate()
                .map(|(i, (name, s))| {
                    let raw = finite(s);
                    let window = plot.smoothing.window_for(&raw);
                    let line = window.map(|w| smooth(&raw, w)).unwrap_or_default();
                    Layer {
                        name: name.to_string(),
                        color: palette(i),
                        raw,
                        window,
                        line,
                        band: Vec::new(),
                        seeds: None,
                    }
                })
                .collect(),
        ),
        Panel::Bands(plot, methods) => (
            plot,
            methods
                .iter()
                .enumerate()
                .map(|(i, (name, seeds))| {
                    let b = seed_band(seeds, plot.smoothing, plot.band);
                    let mut windows = seeds.iter().filter_map(|s| {
                        let mut p = finite(s);
                        p.sort_by(|a, b| a.0.total_cmp(&b.0));
                        plot.smoothing.window_for(&p)
                    });
                    Layer {
                        name: name.to_string(),
                        color: palette(i),
                        raw: Vec::new(),
                        window: windows.next(),
                        line: b.iter().map(|p| (p.0, p.1)).collect(),
                        band: b.iter().map(|p| (p.0, p.2, p.3)).collect(),
                        seeds: Some(seeds.iter().filter(|s| !finite(s).is_empty()).count()),
                    }
                })
                .collect(),
        ),
    }
}

/// The `q`-quantile (0 ≤ q ≤ 1, nearest rank) of `v`, or `None` when empty.
fn quantile(v: &mut [f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let i = ((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    v.get(i).copied()
}

/// A range that is not empty: `(lo, hi)` widened when they coincide.
fn nonempty(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        (0.0, 1.0)
    } else if hi - lo > 1e-12 * lo.abs().max(hi.abs()).max(1e-300) {
        (lo, hi)
    } else {
        let d = (lo.abs() * 0.05).max(0.5);
        (lo - d, hi + d)
    }
}

fn data_ranges(plot: &LinePlot, layers: &[Layer]) -> ((f64, f64), (f64, f64)) {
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
fn tick_format(lo: f64, hi: f64, n: usize) -> impl Fn(&f64) -> String {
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
fn clip_polyline(points: &[(f64, f64)], x: (f64, f64), y: (f64, f64)) -> Vec<Vec<(f64, f64)>> {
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

fn draw_panel(
    area: &Area<'_>,
    path: &std::path::Path,
    panel: &Panel<'_>,
    text: bool,
    own_title: bool,
) -> crate::Result<()> {
    use plotters::prelude::*;
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    let err = |e: DrawingAreaErrorKind<_>| plot_err(path, e);
    let (plot, layers) = layers(panel);
    let ((x0, x1), (y0, y1)) = data_ranges(plot, &layers);
    let (w, _) = area.dim_in_pixel();
    let mut area = area.clone();

    if text && own_title && !plot.title.is_empty() {
        let (top, rest) = area.split_vertically(26);
        top.draw(&Text::new(
            plot.title.clone(),
            (w as i32 / 2, 6),
            fitted(&top, &plot.title, 15).pos(Pos::new(HPos::Center, VPos::Top)),
        ))
        .map_err(err)?;
        area = rest;
    }

    // The legend strip: entries in rows, then a note on what the lines and bands are.
    let bands = layers.iter().any(|l| l.seeds.is_some());
    let mut windows: Vec<usize> = layers.iter().filter_map(|l| l.window).collect();
    windows.sort_unstable();
    windows.dedup();
    let points = match windows.as_slice() {
        [] => None,
        [w] => Some(format!("window {w}, two passes")),
        ws => Some(format!(
            "windows {}, two passes",
            ws.iter()
                .map(|w| w.to_string())
                .collect::<Vec<_>>()
                .join(" / ")
        )),
    };
    let note = match (bands, &points) {
        (true, p) => Some(format!(
            "line: mean over seeds{}; band: {}",
            p.as_ref()
                .map(|p| format!(" of each seed's centred moving average ({p})"))
                .unwrap_or_default(),
            match plot.band {
                Band::MinMax => "min–max over seeds",
                Band::Std => "mean ± 1 std over seeds",
            }
        )),
        (false, Some(p)) => Some(format!(
            "thin: raw values; thick: centred moving average ({p})"
        )),
        (false, None) => None,
    };
    let entries: Vec<(String, RGBColor)> = if plot.legend && (layers.len() > 1 || bands) {
        layers
            .iter()
            .map(|l| {
                let name = match l.seeds {
                    Some(1) => format!("{} (1 seed)", l.name),
                    Some(n) => format!("{} ({n} seeds)", l.name),
                    None => l.name.clone(),
                };
                (name, l.color)
            })
            .collect()
    } else {
        Vec::new()
    };
    let legend_font = font(13, INK);
    let note_font = font(12, MUTED);
    let (left, swatch, row_h) = (16i32, 26i32, 20i32);
    let mut placed = Vec::new();
    if text {
        let (mut cx, mut row) = (left, 0i32);
        for (name, c) in &entries {
            let tw = area.estimate_text_size(name, &legend_font).map_err(err)?.0 as i32;
            let ew = swatch + 6 + tw + 22;
            if cx > left && cx + ew > w as i32 - left {
                cx = left;
                row += 1;
            }
            placed.push((cx, row, name.clone(), *c));
            cx += ew;
        }
    }
    let legend_rows = placed.last().map(|p| p.1 + 1).unwrap_or(0);
    let note_h = if text && note.is_some() { 18 } else { 0 };
    let strip = legend_rows * row_h + note_h + if legend_rows + note_h > 0 { 6 } else { 0 };
    if strip > 0 {
        let (top, rest) = area.split_vertically(strip);
        for (cx, row, name, c) in &placed {
            let cy = row * row_h + row_h / 2 + 2;
            if bands {
                top.draw(&Rectangle::new(
                    [(*cx, cy - 6), (cx + swatch, cy + 6)],
                    c.mix(0.2).filled(),
                ))
                .map_err(err)?;
            }
            top.draw(&PathElement::new(
                vec![(*cx, cy), (cx + swatch, cy)],
                c.stroke_width(3),
            ))
            .map_err(err)?;
            top.draw(&Text::new(
                name.clone(),
                (cx + swatch + 6, cy),
                legend_font.pos(Pos::new(HPos::Left, VPos::Center)),
            ))
            .map_err(err)?;
        }
        if let (true, Some(n)) = (text, &note) {
            top.draw(&Text::new(
                n.clone(),
                (left, legend_rows * row_h + 4),
                note_font.pos(Pos::new(HPos::Left, VPos::Top)),
            ))
            .map_err(err)?;
        }
        area = rest;
    }

    // Axes: a few formatted ticks, a light major grid only.
    let (_, ah) = area.dim_in_pixel();
    let nx = ((w as usize).saturating_sub(100) / 110).clamp(3, 8);
    let ny = ((ah as usize).saturating_sub(40) / 35).clamp(4, 10);
    let fx = tick_format(x0, x1, nx);
    let fy = tick_format(y0, y1, ny);
    let tick_font = font(13, INK);
    let y_area = if text {
        use plotters::prelude::Ranged;
        let widest = plotters::coord::types::RangedCoordf64::from(y0..y1)
            .key_points(ny)
            .iter()
            .map(|v| {
                area.estimate_text_size(&fy(v), &tick_font)
                    .map(|s| s.0)
                    .unwrap_or(0)
            })
            .max()
            .unwrap_or(0);
        widest + 40
    } else {
        10
    };
    let mut chart = ChartBuilder::on(&area)
        .margin_top(8)
        .margin_right(24)
        .margin_left(6)
        .margin_bottom(6)
        .x_label_area_size(if text { 46 } else { 10 })
        .y_label_area_size(y_area)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    let mut mesh = chart.configure_mesh();
    mesh.x_labels(nx)
        .y_labels(ny)
        .max_light_lines(0)
        .light_line_style(TRANSPARENT)
        .bold_line_style(BLACK.mix(0.09))
        .axis_style(BLACK.mix(0.55));
    if text {
        mesh.label_style(tick_font.clone())
            .axis_desc_style(font(14, INK))
            .x_label_formatter(&fx)
            .y_label_formatter(&fy)
            .x_desc(plot.x_label.as_str())
            .y_desc(plot.y_label.as_str());
    } else {
        mesh.disable_x_axis().disable_y_axis();
    }
    mesh.draw().map_err(err)?;

    // Bands, reference levels, raw values, then the smoothed curves on top.
    for l in &layers {
        let b: Vec<(f64, f64, f64)> = l
            .band
            .iter()
            .copied()
            .filter(|p| p.0 >= x0 && p.0 <= x1)
            .map(|(x, lo, hi)| (x, lo.clamp(y0, y1), hi.clamp(y0, y1)))
            .collect();
        if b.len() >= 2 {
            let poly: Vec<(f64, f64)> = b
                .iter()
                .map(|p| (p.0, p.2))
                .chain(b.iter().rev().map(|p| (p.0, p.1)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(
                    poly,
                    l.color.mix(0.18).filled(),
                )))
                .map_err(err)?;
            for edge in [
                b.iter().map(|p| (p.0, p.1)).collect::<Vec<_>>(),
                b.iter().map(|p| (p.0, p.2)).collect(),
            ] {
                chart
                    .draw_series(std::iter::once(PathElement::new(edge, l.color.mix(0.35))))
                    .map_err(err)?;
            }
        }
    }
    for (v, label) in &plot.hlines {
        if !(v.is_finite() && *v >= y0 && *v <= y1) {
            continue;
        }
        chart
            .draw_series(DashedLineSeries::new(
                [(x0, *v), (x1, *v)],
                6,
                4,
                BLACK.mix(0.6).stroke_width(1),
            ))
            .map_err(err)?;
        if text && !label.is_empty() {
            chart
                .draw_series(std::iter::once(Text::new(
                    label.clone(),
                    (x1, *v),
                    font(12, MUTED).pos(Pos::new(HPos::Right, VPos::Bottom)),
                )))
                .map_err(err)?;
        }
    }
    for l in &layers {
        let style = if l.window.is_some() {
            l.color.mix(0.28).stroke_width(1)
        } else {
            l.color.stroke_width(2)
        };
        if let [p] = l.raw.as_slice() {
            if p.0 >= x0 && p.0 <= x1 && p.1 >= y0 && p.1 <= y1 {
                chart
                    .draw_series(std::iter::once(Circle::new(*p, 3, l.color.filled())))
                    .map_err(err)?;
            }
        }
        for run in clip_polyline(&l.raw, (x0, x1), (y0, y1)) {
            chart
                .draw_series(std::iter::once(PathElement::new(run, style)))
                .map_err(err)?;
        }
    }
    for l in &layers {
        for run in clip_polyline(&l.line, (x0, x1), (y0, y1)) {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    run,
                    l.color.stroke_width(2),
                )))
                .map_err(err)?;
        }
    }
    Ok(())
}

/// Axes with labels (when a font is available) and a light major grid with formatted ticks on a
/// white `root`: the frame of [`scatter_map`]. Errors name the file.
#[allow(clippy::too_many_arguments)]
fn axes<'a, 'b>(
    root: &'b Area<'a>,
    path: &std::path::Path,
    title: &str,
    title_size: u32,
    labels: (&str, &str),
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
    y_label_area: u32,
) -> crate::Result<
    plotters::prelude::ChartContext<
        'b,
        plotters::prelude::BitMapBackend<'a>,
        plotters::prelude::Cartesian2d<
            plotters::coord::types::RangedCoordf64,
            plotters::coord::types::RangedCoordf64,
        >,
    >,
> {
    use plotters::prelude::*;
    let err = |e: String| plot_err(path, e);
    let text = has_font();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let mut b = ChartBuilder::on(root);
    b.margin(20)
        .x_label_area_size(if text { 44 } else { 10 })
        .y_label_area_size(if text { y_label_area } else { 10 });
    if text {
        b.caption(title, fitted(root, title, title_size));
    }
    let (fx, fy) = (
        tick_format(x.start, x.end, 7),
        tick_format(y.start, y.end, 7),
    );
    let mut chart = b.build_cartesian_2d(x, y).map_err(|e| err(e.to_string()))?;
    let mut mesh = chart.configure_mesh();
    mesh.x_labels(7)
        .y_labels(7)
        .max_light_lines(0)
        .light_line_style(TRANSPARENT)
        .bold_line_style(BLACK.mix(0.09))
        .axis_style(BLACK.mix(0.55));
    if text {
        mesh.label_style(font(13, INK))
            .axis_desc_style(font(14, INK))
            .x_label_formatter(&fx)
            .y_label_formatter(&fy)
            .x_desc(labels.0)
            .y_desc(labels.1);
    } else {
        mesh.disable_x_axis().disable_y_axis();
    }
    mesh.draw().map_err(|e| err(e.to_string()))?;
    Ok(chart)
}

/// A colour for `t ∈ [0, 1]` on a blue → green → yellow → red ramp.
fn ramp(t: f64) -> plotters::style::RGBColor {
    let t = t.clamp(0.0, 1.0);
    let stops = [
        (0.0, (40.0, 60.0, 200.0)),
        (0.35, (30.0, 170.0, 120.0)),
        (0.65, (240.0, 200.0, 40.0)),
        (1.0, (210.0, 40.0, 30.0)),
    ];
    for w in stops.windows(2) {
        let ((a, ca), (b, cb)) = (w[0], w[1]);
        if t <= b {
            let u = (t - a) / (b - a);
            let mix = |x: f64, y: f64| (x + (y - x) * u) as u8;
            return plotters::style::RGBColor(mix(ca.0, cb.0), mix(ca.1, cb.1), mix(ca.2, cb.2));
        }
    }
    plotters::style::RGBColor(210, 40, 30)
}

/// Writes a PNG scatter of `(x, y, value)` points coloured by `value` on `[0, vmax]` (blue low,
/// red high; values above `vmax` are red), e.g. tracking error over the workspace. The title
/// should state the colour scale.
pub fn scatter_map(
    path: &std::path::Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    points: &[(f64, f64, f64)],
    vmax: f64,
) -> crate::Result<()> {
    use plotters::prelude::*;
    let err = |e: String| crate::Error::InvalidArgument {
        what: format!("plot {}", path.display()),
        message: e,
    };
    let finite: Vec<&(f64, f64, f64)> = points
        .iter()
        .filter(|(x, y, _)| x.is_finite() && y.is_finite())
        .collect();
    let (mut x0, mut x1, mut y0, mut y1) = (-1.0f64, 1.0f64, -1.0f64, 1.0f64);
    if !finite.is_empty() {
        x0 = finite.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
        x1 = finite.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
        y0 = finite.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        y1 = finite.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    }
    let pad = 0.05 * ((x1 - x0).max(y1 - y0)).max(1e-6);
    let root = BitMapBackend::new(path, (640, 560)).into_drawing_area();
    let mut chart = axes(
        &root,
        path,
        title,
        18,
        (x_label, y_label),
        (x0 - pad)..(x1 + pad),
        (y0 - pad)..(y1 + pad),
        60,
    )?;
    let vmax = if vmax > 0.0 { vmax } else { 1.0 };
    chart
        .draw_series(finite.iter().map(|(x, y, v)| {
            let c = if v.is_finite() {
                ramp(v / vmax)
            } else {
                RGBColor(0, 0, 0)
            };
            Circle::new((*x, *y), 3, c.filled())
        }))
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))
}

/// Standard base64 (RFC 4648, with padding).
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let n = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            if k <= c.len() {
                out.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// Shows a PNG inline in an evcxr Jupyter notebook (prints evcxr's content block; in a plain
/// REPL or program it prints the block's text). Errors name the file.
pub fn show_png(path: &std::path::Path) -> crate::Result<()> {
    let bytes = std::fs::read(path).map_err(|source| crate::Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    println!(
        "EVCXR_BEGIN_CONTENT image/png\n{}\nEVCXR_END_CONTENT",
        base64(&bytes)
    );
    Ok(())
}

/// Axis label of the per-episode IK solution rate.
pub const IK_LABEL: &str = "IK solution rate (fraction of steps)";
/// Axis label of the per-episode velocity-tracking reward.
pub const VEL_LABEL: &str = "velocity-tracking reward (per-step mean, 0–1)";
/// Panel title of the IK solution rate.
pub const IK_TITLE: &str = "IK solution rate: steps with FS = 1 / episode steps";
/// Panel title of the velocity-tracking reward.
pub const VEL_TITLE: &str = "velocity-tracking reward exp(−|v_cmd − v| / σ)";

/// The paper's Fig. 5 quantities of one run, two panels against iteration: the per-episode IK
/// solution rate (y in [0, 1]) and velocity-tracking reward, each raw under its smoothed line.
pub fn task_curves(
    path: &std::path::Path,
    title: &str,
    ik: &[(f64, f64)],
    velocity: &[(f64, f64)],
) -> crate::Result<()> {
    let ik = [("IK solution rate", ik.to_vec())];
    let vel = [("velocity-tracking reward", velocity.to_vec())];
    let ik_plot = LinePlot {
        y_range: Some((0.0, 1.0)),
        ..LinePlot::new(IK_TITLE, "iteration", IK_LABEL)
    };
    let vel_plot = LinePlot::new(VEL_TITLE, "iteration", VEL_LABEL);
    panels(
        path,
        title,
        &[Panel::Lines(&ik_plot, &ik), Panel::Lines(&vel_plot, &vel)],
        1,
        (900, 760),
    )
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

    #[test]
    fn figures_are_written_and_bad_sizes_refused() {
        let dir = std::env::temp_dir().join(format!("pfg_plot_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let s: Vec<(f64, f64)> = (0..100).map(|i| (i as f64, (i % 7) as f64)).collect();
        line_plot(
            &dir.join("l.png"),
            "t",
            "x",
            "y",
            &[("a", s.clone()), ("b", vec![])],
            Some(3.0),
        )
        .unwrap();
        let plot = LinePlot::new("t", "iteration", "y");
        band_plot(
            &dir.join("b.png"),
            &plot,
            &[("m", vec![s.clone(), s.clone()])],
        )
        .unwrap();
        let small = LinePlot {
            size: (10, 10),
            ..plot
        };
        assert!(small.write(&dir.join("s.png"), &[("a", s)]).is_err());
        assert!(panels(&dir.join("p.png"), "t", &[], 1, (800, 600)).is_err());
        assert!(!dir.join("s.png").exists() && !dir.join("p.png").exists());
        assert!(std::fs::metadata(dir.join("l.png")).unwrap().len() > 0);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (i, o) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(super::base64(i.as_bytes()), o);
        }
    }
}
