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

mod draw;
mod font;
mod line;
mod map;
mod notebook;
mod scale;
mod smoothing;

pub use font::{has_font, register_system_font};
pub use line::{LinePlot, MethodSeeds, Panel, SeedCurves, band_plot, line_plot, panels};
pub use map::{IK_LABEL, IK_TITLE, VEL_LABEL, VEL_TITLE, scatter_map, task_curves};
pub use notebook::{base64, show_png};
pub use smoothing::{
    Band, MIN_SMOOTH_POINTS, ROUGHNESS_THRESHOLD, Smoothing, auto_window, moving_average,
    seed_band, smooth,
};

// The helpers the files share, crate-private (each file reaches them through `super::*`).
use draw::{axes, draw_panel};
use font::{fitted, font};
use line::{Layer, layers};
use scale::{clip_polyline, data_ranges, tick_format};
use smoothing::finite;

/// Series colours, in order: matplotlib's "tab10" palette (distinguishable in print and for most
/// colour-blind readers).
pub(super) const PALETTE: [(u8, u8, u8); 8] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
];

pub(super) fn palette(i: usize) -> plotters::style::RGBColor {
    let (r, g, b) = PALETTE[i % PALETTE.len()];
    plotters::style::RGBColor(r, g, b)
}

pub(super) fn plot_err(path: &std::path::Path, e: impl std::fmt::Display) -> crate::Error {
    crate::Error::InvalidArgument {
        what: format!("plot {}", path.display()),
        message: e.to_string(),
    }
}

type Area<'a> =
    plotters::drawing::DrawingArea<plotters::prelude::BitMapBackend<'a>, plotters::coord::Shift>;

pub(super) const INK: plotters::style::RGBColor = plotters::style::RGBColor(30, 30, 30);
pub(super) const MUTED: plotters::style::RGBColor = plotters::style::RGBColor(100, 100, 100);
