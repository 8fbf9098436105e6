//! URDF import (through the `urdf-rs` crate) into a [`RobotModel`].
//!
//! Kept: links with their `<inertial>` (mass, COM, inertia rotated into the link frame) and
//! `<collision>` shapes; joints with type, origin (xyz and rpy), axis, limits, effort, velocity,
//! damping and friction.
//!
//! Limitations: `<visual>`, `<material>`, `<transmission>`, `<gazebo>`, `<mimic>`, `<calibration>`
//! and `<safety_controller>` are ignored. A link whose inertial has zero mass and zero inertia is
//! treated as massless.

use super::model::{Collision, Inertial, Joint, JointKind, Limits, Link, RobotModel, Shape};
use crate::error::{Error, Result};
use crate::math::{Real, Vec3, pose_from_xyz_rpy};
use std::path::Path;

impl RobotModel {
    /// Parses a URDF document. `origin` names the source in error messages.
    pub fn from_urdf_str(text: &str, origin: &str) -> Result<RobotModel> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| Error::UrdfParse {
            origin: origin.into(),
            message: e.to_string(),
        })?;
        from_urdf_robot(&robot).map_err(|e| match e {
            // Name the file too, not only the robot.
            Error::InvalidModel { model, message } => Error::InvalidModel {
                model: format!("{model}' in '{origin}"),
                message,
            },
            other => other,
        })
    }

    /// Reads and parses a URDF file.
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<RobotModel> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?;
        RobotModel::from_urdf_str(&text, &path.display().to_string())
    }
}

fn joint_kind(t: &urdf_rs::JointType) -> JointKind {
    match t {
        urdf_rs::JointType::Revolute => JointKind::Revolute,
        urdf_rs::JointType::Continuous => JointKind::Continuous,
        urdf_rs::JointType::Prismatic => JointKind::Prismatic,
        urdf_rs::JointType::Fixed => JointKind::Fixed,
        urdf_rs::JointType::Floating => JointKind::Floating,
        urdf_rs::JointType::Planar => JointKind::Planar,
        urdf_rs::JointType::Spherical => JointKind::Spherical,
    }
}

fn shape(g: &urdf_rs::Geometry) -> Shape {
    match g {
        urdf_rs::Geometry::Box { size } => Shape::Box {
            size: Vec3::new(size[0], size[1], size[2]),
        },
        urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder {
            radius: *radius,
            length: *length,
        },
        urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule {
            radius: *radius,
            length: *length,
        },
        urdf_rs::Geometry::Sphere { radius } => Shape::Sphere { radius: *radius },
        urdf_rs::Geometry::Mesh { filename, scale } => Shape::Mesh {
            filename: filename.clone(),
            scale: scale.map_or(Vec3::repeat(1.0), |s| Vec3::new(s[0], s[1], s[2])),
        },
    }
}

fn inertial(i: &urdf_rs::Inertial) -> Option<Inertial> {
    let it = &i.inertia;
    let entries: [Real; 6] = [it.ixx, it.ixy, it.ixz, it.iyy, it.iyz, it.izz];
    if i.mass.value == 0.0 && entries.iter().all(|&x| x == 0.0) {
        return None;
    }
    let o = pose_from_xyz_rpy(*i.origin.xyz, *i.origin.rpy);
    Some(Inertial::from_urdf_entries(
        i.mass.value,
        o.translation.vector,
        o.rotation.matrix(),
        entries,
    ))
}

fn from_urdf_robot(r: &urdf_rs::Robot) -> Result<RobotModel> {
    for l in &r.links {
        let i = &l.inertial;
        let it = &i.inertia;
        let finite = [it.ixx, it.ixy, it.ixz, it.iyy, it.iyz, it.izz, i.mass.value]
            .iter()
            .chain(i.origin.xyz.iter())
            .chain(i.origin.rpy.iter())
            .all(|v| v.is_finite());
        if !finite || i.mass.value < 0.0 || it.ixx < 0.0 || it.iyy < 0.0 || it.izz < 0.0 {
            return Err(Error::InvalidModel {
                model: r.name.clone(),
                message: format!(
                    "link '{}': the inertial needs a finite mass >= 0 and finite inertia with \
                     non-negative diagonal, got mass {} and (ixx, iyy, izz) = ({}, {}, {})",
                    l.name, i.mass.value, it.ixx, it.iyy, it.izz
                ),
            });
        }
    }
    let links = r
        .links
        .iter()
        .map(|l| Link {
            name: l.name.clone(),
            inertial: inertial(&l.inertial),
            collisions: l
                .collision
                .iter()
                .map(|c| Collision {
                    origin: pose_from_xyz_rpy(*c.origin.xyz, *c.origin.rpy),
                    shape: shape(&c.geometry),
                })
                .collect(),
        })
        .collect();
    let joints = r
        .joints
        .iter()
        .map(|j| {
            let kind = joint_kind(&j.joint_type);
            let limits = if kind == JointKind::Continuous {
                Limits::UNBOUNDED
            } else {
                Limits {
                    lower: j.limit.lower,
                    upper: j.limit.upper,
                }
            };
            let (damping, friction) = j
                .dynamics
                .as_ref()
                .map(|d| (d.damping, d.friction))
                .unwrap_or((0.0, 0.0));
            Joint {
                name: j.name.clone(),
                kind,
                parent: j.parent.link.clone(),
                child: j.child.link.clone(),
                origin: pose_from_xyz_rpy(*j.origin.xyz, *j.origin.rpy),
                axis: Vec3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]),
                limits,
                effort: j.limit.effort,
                velocity: j.limit.velocity,
                damping,
                friction,
            }
        })
        .collect();
    RobotModel::new(r.name.clone(), links, joints)
}
