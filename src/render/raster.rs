//! Draws a [`Scene`] through a [`Camera`] onto a plotters bitmap area (painter's algorithm).
//!
//! Ground tiles first, then the solids sorted far to near by the depth of their centroid (faces
//! whose outward normal points away from the eye are culled), then the overlay, then the text.
//! Faces are Lambert-shaded, `k = 0.45 + 0.55 max(0, n·l)`, with the light `l` from above and
//! behind the camera.

use super::camera::Camera;
use super::scene::{Primitive, Rgb, Scene};
use crate::error::{Error, Result};
use crate::math::{Real, Vec3};
use plotters::coord::Shift;
use plotters::prelude::*;

fn color(c: Rgb) -> RGBColor {
    RGBColor(c.0, c.1, c.2)
}

fn err(e: impl std::fmt::Display) -> Error {
    Error::InvalidArgument {
        what: "render".into(),
        message: e.to_string(),
    }
}

/// The depth used to order a primitive, or `None` when it is entirely behind the eye.
fn depth(p: &Primitive, cam: &Camera) -> Option<Real> {
    let (f, _, _) = cam.axes();
    let centroid = match p {
        Primitive::Face { points, .. } => {
            points.iter().fold(Vec3::zeros(), |a, b| a + b) / points.len().max(1) as Real
        }
        Primitive::Ball { center, .. } => *center,
        Primitive::Segment { a, b, .. } => (a + b) / 2.0,
    };
    let z = (centroid - cam.eye).dot(&f);
    (z > super::camera::NEAR).then_some(z)
}

/// Draws one primitive; what is behind the near plane is skipped.
fn draw_primitive<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    cam: &Camera,
    light: &Vec3,
    p: &Primitive,
) -> Result<()> {
    let px = |v: &Vec3| {
        cam.project(v)
            .map(|q| (q.x.round() as i32, q.y.round() as i32))
    };
    match p {
        Primitive::Face {
            points,
            normal,
            color: c,
        } => {
            if points.len() < 3 {
                return Ok(()); // nothing to fill
            }
            let centroid =
                points.iter().fold(Vec3::zeros(), |a, b| a + b) / points.len().max(1) as Real;
            let shade = match normal {
                Some(n) => {
                    if n.dot(&(centroid - cam.eye)) >= 0.0 {
                        return Ok(()); // back face
                    }
                    0.45 + 0.55 * n.dot(light).max(0.0)
                }
                None => 1.0,
            };
            let pts: Option<Vec<(i32, i32)>> = points.iter().map(px).collect();
            if let Some(pts) = pts {
                let fill = color(c.shade(shade));
                area.draw(&Polygon::new(pts.clone(), fill.filled()))
                    .map_err(err)?;
                if normal.is_some() {
                    let mut closed = pts;
                    closed.push(closed[0]);
                    area.draw(&PathElement::new(closed, color(c.shade(shade * 0.7))))
                        .map_err(err)?;
                }
            }
        }
        Primitive::Ball {
            center,
            radius,
            color: c,
        } => {
            if let Some(q) = cam.project(center) {
                let r = cam.pixel_radius(*radius, q.depth).round().max(1.0) as i32;
                let at = (q.x.round() as i32, q.y.round() as i32);
                area.draw(&Circle::new(at, r, color(c.shade(0.85)).filled()))
                    .map_err(err)?;
                area.draw(&Circle::new(at, r, color(c.shade(0.6))))
                    .map_err(err)?;
            }
        }
        Primitive::Segment {
            a,
            b,
            color: c,
            width,
        } => {
            if let (Some(pa), Some(pb)) = (px(a), px(b)) {
                area.draw(&PathElement::new(
                    vec![pa, pb],
                    color(*c).stroke_width(*width),
                ))
                .map_err(err)?;
            }
        }
    }
    Ok(())
}

/// Draws `items` far to near (painter's algorithm), skipping what is behind the eye.
fn draw_sorted<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    cam: &Camera,
    light: &Vec3,
    items: &[Primitive],
) -> Result<()> {
    let mut sorted: Vec<(Real, &Primitive)> = items
        .iter()
        .filter_map(|p| depth(p, cam).map(|d| (d, p)))
        .collect();
    sorted.sort_by(|a, b| b.0.total_cmp(&a.0));
    for (_, p) in sorted {
        draw_primitive(area, cam, light, p)?;
    }
    Ok(())
}

/// Fills `area` with a sky colour and draws `scene` seen by `cam`.
pub fn draw_scene<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    cam: &Camera,
    scene: &Scene,
) -> Result<()> {
    area.fill(&RGBColor(245, 247, 250)).map_err(err)?;
    let (f, r, u) = cam.axes();
    let light = (-f * 0.4 + r * 0.3 + u * 0.5 + Vec3::z()).normalize();
    draw_sorted(area, cam, &light, &scene.ground)?;
    draw_sorted(area, cam, &light, &scene.solids)?;
    for p in &scene.overlay {
        draw_primitive(area, cam, &light, p)?;
    }
    if crate::plot::has_font() {
        for (k, line) in scene.hud.iter().enumerate() {
            area.draw(&Text::new(
                line.clone(),
                (8, 6 + 16 * k as i32),
                ("sans-serif", 13).into_font().color(&BLACK),
            ))
            .map_err(err)?;
        }
    }
    Ok(())
}
