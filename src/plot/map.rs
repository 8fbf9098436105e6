//! Scatter maps (the workspace map) and the task's training-curve figure.

use super::*;

/// Axis label of the per-episode IK solution rate.
pub const IK_LABEL: &str = "IK solution rate (fraction of steps)";
/// Axis label of the per-episode velocity-tracking reward.
pub const VEL_LABEL: &str = "velocity-tracking reward (per-step mean, 0–1)";
/// Panel title of the IK solution rate.
pub const IK_TITLE: &str = "IK solution rate: steps with FS = 1 / episode steps";
/// Panel title of the velocity-tracking reward.
pub const VEL_TITLE: &str = "velocity-tracking reward exp(−|v_cmd − v| / σ)";
/// A colour for `t ∈ [0, 1]` on a blue → green → yellow → red ramp.
pub(super) fn ramp(t: f64) -> plotters::style::RGBColor {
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
