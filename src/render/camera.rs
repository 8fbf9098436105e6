//! A pinhole camera: world points to pixels.
//!
//! With the eye `e`, the look-at point `c` and the world up `ẑ`, the camera axes are
//! `f = (c − e)/‖c − e‖` (forward), `r = f × ẑ / ‖f × ẑ‖` (right), `u = r × f` (up). A world
//! point `p` has camera coordinates `(x, y, z) = ((p − e)·r, (p − e)·u, (p − e)·f)` and, for
//! `z > near`, lands on pixel `(W/2 + k x/z, H/2 − k y/z)` with `k = (H/2) / tan(fov/2)`.

use crate::math::{Real, Vec3};

/// A perspective camera looking from `eye` at `target` (z up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Eye position \[m, world\].
    pub eye: Vec3,
    /// Look-at point \[m, world\].
    pub target: Vec3,
    /// Vertical field of view \[rad\].
    pub fov: Real,
    /// Image width \[px\].
    pub width: u32,
    /// Image height \[px\].
    pub height: u32,
}

/// A projected point: pixel coordinates and the depth along the view axis \[m\].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pixel {
    /// Column \[px\], left to right.
    pub x: Real,
    /// Row \[px\], top to bottom.
    pub y: Real,
    /// Distance along the forward axis \[m\].
    pub depth: Real,
}

/// Points closer than this to the eye plane are not drawn \[m\].
pub const NEAR: Real = 0.05;

impl Camera {
    /// A camera that follows `subject` from a fixed world direction: `distance` metres away
    /// along the horizontal azimuth `azimuth` (rad from +x, the direction *from* the subject to
    /// the eye) and `elevation` (rad above the horizon), looking at the subject.
    pub fn follow(
        subject: Vec3,
        azimuth: Real,
        elevation: Real,
        distance: Real,
        (width, height): (u32, u32),
    ) -> Camera {
        let dir = Vec3::new(
            azimuth.cos() * elevation.cos(),
            azimuth.sin() * elevation.cos(),
            elevation.sin(),
        );
        Camera {
            eye: subject + dir * distance,
            target: subject,
            fov: 50f64.to_radians(),
            width,
            height,
        }
    }

    /// `(forward, right, up)` unit axes.
    pub fn axes(&self) -> (Vec3, Vec3, Vec3) {
        let f = (self.target - self.eye).normalize();
        let r = f.cross(&Vec3::z());
        let r = if r.norm() < 1e-9 {
            Vec3::x()
        } else {
            r.normalize()
        };
        (f, r, r.cross(&f))
    }

    /// The pixel of world point `p`, or `None` behind the near plane.
    pub fn project(&self, p: &Vec3) -> Option<Pixel> {
        let (f, r, u) = self.axes();
        let d = p - self.eye;
        let z = d.dot(&f);
        if z < NEAR {
            return None;
        }
        let k = (self.height as Real / 2.0) / (self.fov / 2.0).tan();
        Some(Pixel {
            x: self.width as Real / 2.0 + k * d.dot(&r) / z,
            y: self.height as Real / 2.0 - k * d.dot(&u) / z,
            depth: z,
        })
    }

    /// The pixel radius of a sphere of radius `radius` at depth `depth`.
    pub fn pixel_radius(&self, radius: Real, depth: Real) -> Real {
        let k = (self.height as Real / 2.0) / (self.fov / 2.0).tan();
        k * radius / depth.max(NEAR)
    }
}
