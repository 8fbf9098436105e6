//! What a frame shows, as world-space primitives: the robot's collision shapes posed by the
//! tree FK, a checkerboard ground, the EE target frame, the planned EE path and the velocity
//! command as an arrow on the ground.

use crate::kinematics::Shape;
use crate::math::{Pose, Real, Vec3};
use crate::sim::{BodyClass, SimRobot};

/// An sRGB colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    /// The colour scaled by `k ∈ [0, 1]` (shading).
    pub fn shade(self, k: Real) -> Rgb {
        let s = |c: u8| (c as Real * k.clamp(0.0, 1.0)).round() as u8;
        Rgb(s(self.0), s(self.1), s(self.2))
    }
}

/// A world-space drawing primitive.
#[derive(Clone, Debug, PartialEq)]
pub enum Primitive {
    /// A planar convex polygon; `normal` (outward, unit) enables back-face culling and shading.
    Face {
        /// Corners in order around the polygon \[m, world\].
        points: Vec<Vec3>,
        /// Outward unit normal, `None` for two-sided faces (ground tiles).
        normal: Option<Vec3>,
        /// Base colour (shaded by the light).
        color: Rgb,
    },
    /// A sphere, drawn as a shaded disc.
    Ball {
        /// Centre \[m, world\].
        center: Vec3,
        /// Radius \[m\].
        radius: Real,
        /// Colour.
        color: Rgb,
    },
    /// A line segment of a pixel width.
    Segment {
        /// Start \[m, world\].
        a: Vec3,
        /// End \[m, world\].
        b: Vec3,
        /// Colour.
        color: Rgb,
        /// Width \[px\].
        width: u32,
    },
}

/// The primitives of one frame: `solids` are depth-sorted (far first), `overlay` (target
/// frame, path, arrow) is drawn on top so it stays visible, `hud` is text in the corner.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scene {
    /// Ground tiles, drawn first.
    pub ground: Vec<Primitive>,
    /// Robot shapes.
    pub solids: Vec<Primitive>,
    /// Markers drawn last.
    pub overlay: Vec<Primitive>,
    /// Lines of text (top left).
    pub hud: Vec<String>,
}

/// Trunk, leg and arm colours.
pub const TRUNK: Rgb = Rgb(70, 90, 130);
/// Leg links.
pub const LEG: Rgb = Rgb(150, 150, 160);
/// Arm links.
pub const ARM: Rgb = Rgb(235, 140, 40);

/// The 6 outward faces of a box of full extents `size` at `pose`.
pub fn box_faces(pose: &Pose, size: &Vec3, color: Rgb) -> Vec<Primitive> {
    let h = size / 2.0;
    let corner =
        |sx: Real, sy: Real, sz: Real| pose * nalgebra::Point3::new(sx * h.x, sy * h.y, sz * h.z);
    // Each face: the axis it faces and its corners counter-clockwise seen from outside.
    let faces: [([Real; 3], [[Real; 3]; 4]); 6] = [
        (
            [1.0, 0.0, 0.0],
            [[1., -1., -1.], [1., 1., -1.], [1., 1., 1.], [1., -1., 1.]],
        ),
        (
            [-1.0, 0.0, 0.0],
            [
                [-1., 1., -1.],
                [-1., -1., -1.],
                [-1., -1., 1.],
                [-1., 1., 1.],
            ],
        ),
        (
            [0.0, 1.0, 0.0],
            [[1., 1., -1.], [-1., 1., -1.], [-1., 1., 1.], [1., 1., 1.]],
        ),
        (
            [0.0, -1.0, 0.0],
            [
                [-1., -1., -1.],
                [1., -1., -1.],
                [1., -1., 1.],
                [-1., -1., 1.],
            ],
        ),
        (
            [0.0, 0.0, 1.0],
            [[-1., -1., 1.], [1., -1., 1.], [1., 1., 1.], [-1., 1., 1.]],
        ),
        (
            [0.0, 0.0, -1.0],
            [
                [-1., 1., -1.],
                [1., 1., -1.],
                [1., -1., -1.],
                [-1., -1., -1.],
            ],
        ),
    ];
    faces
        .iter()
        .map(|(n, cs)| Primitive::Face {
            points: cs.iter().map(|c| corner(c[0], c[1], c[2]).coords).collect(),
            normal: Some(pose.rotation * Vec3::new(n[0], n[1], n[2])),
            color,
        })
        .collect()
}

/// A closed `sides`-gon prism approximating a z-axis cylinder of `radius` and full `length`.
pub fn prism_faces(
    pose: &Pose,
    radius: Real,
    length: Real,
    sides: usize,
    color: Rgb,
) -> Vec<Primitive> {
    let sides = sides.max(3);
    let ring = |z: Real| -> Vec<Vec3> {
        (0..sides)
            .map(|k| {
                let a = std::f64::consts::TAU * k as Real / sides as Real;
                (pose * nalgebra::Point3::new(radius * a.cos(), radius * a.sin(), z)).coords
            })
            .collect()
    };
    let (lo, hi) = (ring(-length / 2.0), ring(length / 2.0));
    let mut out = Vec::with_capacity(sides + 2);
    for k in 0..sides {
        let j = (k + 1) % sides;
        let a = std::f64::consts::TAU * (k as Real + 0.5) / sides as Real;
        out.push(Primitive::Face {
            points: vec![lo[k], lo[j], hi[j], hi[k]],
            normal: Some(pose.rotation * Vec3::new(a.cos(), a.sin(), 0.0)),
            color,
        });
    }
    out.push(Primitive::Face {
        points: hi.clone(),
        normal: Some(pose.rotation * Vec3::z()),
        color,
    });
    out.push(Primitive::Face {
        points: lo.into_iter().rev().collect(),
        normal: Some(pose.rotation * -Vec3::z()),
        color,
    });
    out
}

/// The primitives of one collision shape at world pose `pose`.
pub fn shape_primitives(pose: &Pose, shape: &Shape, color: Rgb) -> Vec<Primitive> {
    match shape {
        Shape::Box { size } => box_faces(pose, size, color),
        Shape::Cylinder { radius, length } => prism_faces(pose, *radius, *length, 10, color),
        Shape::Capsule { radius, length } => {
            let mut v = prism_faces(pose, *radius, *length, 10, color);
            for s in [-0.5, 0.5] {
                v.push(Primitive::Ball {
                    center: (pose * nalgebra::Point3::new(0.0, 0.0, s * length)).coords,
                    radius: *radius,
                    color,
                });
            }
            v
        }
        Shape::Sphere { radius } => vec![Primitive::Ball {
            center: pose.translation.vector,
            radius: *radius,
            color,
        }],
        Shape::ConvexHull { points } => {
            let (center, size) = crate::kinematics::mesh::bounding_box(points);
            box_faces(
                &(pose * Pose::translation(center.x, center.y, center.z)),
                &size,
                color,
            )
        }
        Shape::Mesh { .. } => Vec::new(),
    }
}

/// The robot's collision shapes for the trunk pose `trunk` (world) and joints `q`, coloured by
/// part (trunk, legs, arm), and its skeleton: a dark segment from each body's origin to each
/// child joint (outside the trunk), so links whose collision shapes leave gaps (the vendor Z1 forearm) read as
/// connected.
pub fn robot_primitives(robot: &SimRobot, trunk: &Pose, q: &[Real]) -> Vec<Primitive> {
    let poses = robot.body_poses(q);
    let mut out = Vec::new();
    for j in &robot.joints {
        if robot.bodies[j.parent].class == BodyClass::Trunk {
            continue; // inside the trunk box
        }
        out.push(Primitive::Segment {
            a: (trunk * poses[j.parent]).translation.vector,
            b: (trunk * poses[j.child]).translation.vector,
            color: Rgb(60, 60, 60),
            width: 3,
        });
    }
    for (body, local) in robot.bodies.iter().zip(&poses) {
        let color = match body.class {
            BodyClass::Trunk => TRUNK,
            BodyClass::Leg => LEG,
            BodyClass::Arm => ARM,
        };
        for (_, c) in &body.collisions {
            out.extend(shape_primitives(
                &(trunk * local * c.origin),
                &c.shape,
                color,
            ));
        }
    }
    out
}

/// A checkerboard of `tile`-metre squares on `z = 0` covering `±half` around `center` (x, y),
/// aligned to the world grid so the ground moves past a walking robot.
pub fn ground_tiles(center: &Vec3, half: Real, tile: Real) -> Vec<Primitive> {
    let n = (half / tile).ceil() as i64;
    let (cx, cy) = (
        (center.x / tile).floor() as i64,
        (center.y / tile).floor() as i64,
    );
    let mut out = Vec::new();
    for i in (cx - n)..=(cx + n) {
        for j in (cy - n)..=(cy + n) {
            let (x, y) = (i as Real * tile, j as Real * tile);
            let color = if (i + j).rem_euclid(2) == 0 {
                Rgb(225, 225, 220)
            } else {
                Rgb(200, 200, 195)
            };
            out.push(Primitive::Face {
                points: vec![
                    Vec3::new(x, y, 0.0),
                    Vec3::new(x + tile, y, 0.0),
                    Vec3::new(x + tile, y + tile, 0.0),
                    Vec3::new(x, y + tile, 0.0),
                ],
                normal: None,
                color,
            });
        }
    }
    out
}

/// The x (red), y (green) and z (blue) axes of `pose`, `length` metres long.
pub fn frame_axes(pose: &Pose, length: Real, width: u32) -> Vec<Primitive> {
    let o = pose.translation.vector;
    [
        (Vec3::x(), Rgb(220, 30, 30)),
        (Vec3::y(), Rgb(30, 170, 30)),
        (Vec3::z(), Rgb(30, 60, 220)),
    ]
    .into_iter()
    .map(|(axis, color)| Primitive::Segment {
        a: o,
        b: o + pose.rotation * axis * length,
        color,
        width,
    })
    .collect()
}

/// A polyline through `points`.
pub fn polyline(points: &[Vec3], color: Rgb, width: u32) -> Vec<Primitive> {
    points
        .windows(2)
        .map(|w| Primitive::Segment {
            a: w[0],
            b: w[1],
            color,
            width,
        })
        .collect()
}

/// An arrow from `from` to `to` with a head of 20 % of its length (in the plane of the arrow
/// and `z`).
pub fn arrow(from: &Vec3, to: &Vec3, color: Rgb, width: u32) -> Vec<Primitive> {
    let d = to - from;
    let len = d.norm();
    if len < 1e-6 {
        return Vec::new();
    }
    let side = d.cross(&Vec3::z());
    let side = if side.norm() < 1e-9 {
        Vec3::x()
    } else {
        side.normalize()
    };
    let back = -d / len * (0.2 * len).max(0.04);
    let wing = side * (0.1 * len).max(0.02);
    let mut v = vec![Primitive::Segment {
        a: *from,
        b: *to,
        color,
        width,
    }];
    for s in [1.0, -1.0] {
        v.push(Primitive::Segment {
            a: *to,
            b: to + back + wing * s,
            color,
            width,
        });
    }
    v
}
