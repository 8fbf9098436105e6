//! Line figures: [`LinePlot`], one or several panels, raw values under their smoothed curve, into a PNG.

use super::*;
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

pub(super) fn render(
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
pub(super) struct Layer {
    pub(super) name: String,
    pub(super) color: plotters::style::RGBColor,
    pub(super) raw: Vec<(f64, f64)>,
    pub(super) window: Option<usize>,
    pub(super) line: Vec<(f64, f64)>,
    pub(super) band: Vec<(f64, f64, f64)>,
    pub(super) seeds: Option<usize>,
}

pub(super) fn layers<'a>(panel: &Panel<'a>) -> (&'a LinePlot, Vec<Layer>) {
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
