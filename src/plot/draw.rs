//! Drawing one panel of a line figure: frame, grid, ticks, legend strip, layers.

use super::*;
pub(super) fn draw_panel(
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
pub(super) fn axes<'a, 'b>(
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
