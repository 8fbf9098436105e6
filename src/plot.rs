//! Small helpers for the PNG figures the examples and the runner write (plotters, bitmap backend).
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

/// Writes a PNG line plot of one or more `(x, y)` series with axis labels (when a font is
/// available), e.g. learning curves. `hline` draws a dashed reference level.
pub fn line_plot(
    path: &std::path::Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(&str, Vec<(f64, f64)>)],
    hline: Option<f64>,
) -> crate::Result<()> {
    use plotters::prelude::*;
    let err = |e: String| crate::Error::InvalidArgument {
        what: format!("plot {}", path.display()),
        message: e,
    };
    let text = has_font();
    let pts = series
        .iter()
        .flat_map(|(_, s)| s.iter())
        .filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in pts {
        x0 = x0.min(*x);
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    if let Some(h) = hline {
        y0 = y0.min(h);
        y1 = y1.max(h);
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let pad = ((y1 - y0) * 0.05).max(1e-9);
    let root = BitMapBackend::new(path, (760, 440)).into_drawing_area();
    let mut chart = axes(
        &root,
        path,
        title,
        20,
        (x_label, y_label),
        x0..x1.max(x0 + 1e-9),
        (y0 - pad)..(y1 + pad),
        70,
    )?;
    let colors = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    for (i, (name, s)) in series.iter().enumerate() {
        let c = colors[i % colors.len()];
        let drawn = chart
            .draw_series(LineSeries::new(
                s.iter()
                    .copied()
                    .filter(|(x, y)| x.is_finite() && y.is_finite()),
                c.stroke_width(2),
            ))
            .map_err(|e| err(e.to_string()))?;
        if text {
            drawn.label(*name).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
            });
        }
    }
    if let Some(h) = hline {
        chart
            .draw_series(DashedLineSeries::new(
                [(x0, h), (x1, h)],
                6,
                4,
                BLACK.stroke_width(1),
            ))
            .map_err(|e| err(e.to_string()))?;
    }
    if text && series.len() > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))
}

/// Axes with labels (when a font is available) and a mesh on a white `root`: the frame every
/// figure of this module shares. Errors name the file.
#[allow(clippy::too_many_arguments)]
fn axes<'a, 'b>(
    root: &'b plotters::drawing::DrawingArea<
        plotters::prelude::BitMapBackend<'a>,
        plotters::coord::Shift,
    >,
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
    let err = |e: String| crate::Error::InvalidArgument {
        what: format!("plot {}", path.display()),
        message: e,
    };
    let text = has_font();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let mut b = ChartBuilder::on(root);
    b.margin(20)
        .x_label_area_size(if text { 40 } else { 10 })
        .y_label_area_size(if text { y_label_area } else { 10 });
    if text {
        b.caption(title, ("sans-serif", title_size));
    }
    let mut chart = b.build_cartesian_2d(x, y).map_err(|e| err(e.to_string()))?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc(labels.0).y_desc(labels.1);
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

#[cfg(test)]
mod tests {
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
