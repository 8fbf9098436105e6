//! A robot description as a tree of links and joints: what a URDF holds, minus visuals.
//!
//! [`RobotModel`] is the common input of the kinematics ([`RobotModel::chain`]) and of the
//! simulator (masses, inertias and collision shapes). It is built from a URDF
//! ([`RobotModel::from_urdf_file`]) or by the built-in models in [`crate::kinematics::robots`].

use crate::error::{Error, Result};
use crate::math::{Mat3, Pose, Real, Vec3};
use serde::{Deserialize, Serialize};

/// Mass properties of a rigid body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Inertial {
    /// Mass \[kg\].
    pub mass: Real,
    /// Centre of mass in the link frame \[m\].
    pub com: Vec3,
    /// Rotational inertia about the centre of mass, in link-frame axes [kg·m²].
    pub inertia: Mat3,
}

impl Inertial {
    /// Builds an inertial from the six URDF inertia entries, given in a frame rotated by `rot`
    /// relative to the link frame (URDF `<inertial><origin rpy>`): `I_link = R I Rᵀ`.
    pub fn from_urdf_entries(
        mass: Real,
        com: Vec3,
        rot: &Mat3,
        ixx_ixy_ixz_iyy_iyz_izz: [Real; 6],
    ) -> Self {
        let [ixx, ixy, ixz, iyy, iyz, izz] = ixx_ixy_ixz_iyy_iyz_izz;
        let i = Mat3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz);
        Inertial {
            mass,
            com,
            inertia: rot * i * rot.transpose(),
        }
    }

    /// This inertial expressed in a parent frame where the link frame sits at `t_parent_link`.
    pub fn transformed(&self, t_parent_link: &Pose) -> Inertial {
        let r = t_parent_link.rotation.matrix();
        Inertial {
            mass: self.mass,
            com: t_parent_link
                .transform_point(&nalgebra::Point3::from(self.com))
                .coords,
            inertia: r * self.inertia * r.transpose(),
        }
    }

    /// Combines two bodies given in the same frame: total mass, mass-weighted COM, and the
    /// inertia about the new COM by the parallel-axis theorem
    /// `I = Σ I_k + m_k (|d_k|² I - d_k d_kᵀ)`, `d_k = c_k - c`.
    pub fn combine(&self, other: &Inertial) -> Inertial {
        let m = self.mass + other.mass;
        if m <= 0.0 {
            return Inertial {
                mass: 0.0,
                com: Vec3::zeros(),
                inertia: self.inertia + other.inertia,
            };
        }
        let c = (self.com * self.mass + other.com * other.mass) / m;
        let shift = |b: &Inertial| {
            let d = b.com - c;
            b.inertia + (Mat3::identity() * d.norm_squared() - d * d.transpose()) * b.mass
        };
        Inertial {
            mass: m,
            com: c,
            inertia: shift(self) + shift(other),
        }
    }

    /// The rest of this body once `part` (given in the same frame) is taken out: the inverse
    /// of [`Inertial::combine`], `rest.combine(part) == self`. Mass `m − m_p`, COM
    /// `(m c − m_p c_p) / (m − m_p)`, inertia about that COM
    /// `I + m P(c − c′) − (I_p + m_p P(c_p − c′))` with `P(d) = |d|² I − d dᵀ`. `None` when the
    /// rest would not be a body: mass not positive or an inertia that is not positive definite.
    pub fn without(&self, part: &Inertial) -> Option<Inertial> {
        let m = self.mass - part.mass;
        if m.is_nan() || m <= 0.0 {
            return None;
        }
        let c = (self.com * self.mass - part.com * part.mass) / m;
        let p = |d: Vec3| Mat3::identity() * d.norm_squared() - d * d.transpose();
        let inertia = self.inertia + p(self.com - c) * self.mass
            - (part.inertia + p(part.com - c) * part.mass);
        let inertia = (inertia + inertia.transpose()) * 0.5;
        let positive = inertia
            .symmetric_eigenvalues()
            .iter()
            .all(|&e| e > 0.0 && e.is_finite());
        positive.then_some(Inertial {
            mass: m,
            com: c,
            inertia,
        })
    }
}

/// A collision primitive. Sizes in metres; cylinders and capsules lie along the local z axis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    /// Box with full side lengths `size`.
    Box {
        /// Full extents along x, y, z \[m\].
        size: Vec3,
    },
    /// Cylinder along z.
    Cylinder {
        /// Radius \[m\].
        radius: Real,
        /// Full length \[m\].
        length: Real,
    },
    /// Capsule along z (length of the cylindrical part).
    Capsule {
        /// Radius \[m\].
        radius: Real,
        /// Length of the cylindrical part \[m\].
        length: Real,
    },
    /// Sphere.
    Sphere {
        /// Radius \[m\].
        radius: Real,
    },
    /// A mesh file, kept by name as the description writes it. The simulator does not collide
    /// with it until [`RobotModel::with_resolved_meshes`] turns it into a
    /// [`Shape::ConvexHull`] (or a foot's sphere).
    Mesh {
        /// File name as written in the description.
        filename: String,
        /// The `<mesh scale>` per axis (default 1, 1, 1).
        #[serde(default = "unit_scale")]
        scale: Vec3,
    },
    /// The convex hull of a point set (a collision mesh's vertices, scaled), in the link frame
    /// \[m\]; parry builds the hull when the world is made.
    ConvexHull {
        /// The points (at least 4, not all on one plane).
        points: Vec<Vec3>,
    },
}

fn unit_scale() -> Vec3 {
    Vec3::repeat(1.0)
}

/// A collision shape placed in its link's frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Collision {
    /// Pose of the shape in the link frame.
    pub origin: Pose,
    /// The primitive.
    pub shape: Shape,
}

/// A rigid link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Link {
    /// Unique link name.
    pub name: String,
    /// Mass properties; `None` for massless frames.
    pub inertial: Option<Inertial>,
    /// Collision shapes.
    pub collisions: Vec<Collision>,
}

/// Joint types. Chains accept the first four; the rest are kept so a chain through them can
/// be refused with a clear error.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum JointKind {
    /// Rigid connection.
    Fixed,
    /// Rotation about `axis` within limits.
    Revolute,
    /// Rotation about `axis` without limits.
    Continuous,
    /// Translation along `axis` within limits.
    Prismatic,
    /// URDF floating joint (6 DoF).
    Floating,
    /// URDF planar joint.
    Planar,
    /// URDF spherical joint.
    Spherical,
}

impl JointKind {
    /// The URDF spelling of the type.
    pub fn as_str(&self) -> &'static str {
        match self {
            JointKind::Fixed => "fixed",
            JointKind::Revolute => "revolute",
            JointKind::Continuous => "continuous",
            JointKind::Prismatic => "prismatic",
            JointKind::Floating => "floating",
            JointKind::Planar => "planar",
            JointKind::Spherical => "spherical",
        }
    }
}

/// Position limits of a joint [rad or m].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// Lower bound.
    pub lower: Real,
    /// Upper bound.
    pub upper: Real,
}

impl Limits {
    /// No position limit (continuous joints).
    pub const UNBOUNDED: Limits = Limits {
        lower: Real::NEG_INFINITY,
        upper: Real::INFINITY,
    };

    /// Clamps `q` into `[lower, upper]`.
    #[inline]
    pub fn clamp(&self, q: Real) -> Real {
        q.max(self.lower).min(self.upper)
    }

    /// Whether `lower ≤ q ≤ upper`.
    #[inline]
    pub fn contains(&self, q: Real) -> bool {
        q >= self.lower && q <= self.upper
    }
}

/// A joint between two links.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Joint {
    /// Unique joint name.
    pub name: String,
    /// Joint type.
    pub kind: JointKind,
    /// Parent link name.
    pub parent: String,
    /// Child link name.
    pub child: String,
    /// Pose of the joint (and child link) frame in the parent link frame at `q = 0`.
    pub origin: Pose,
    /// Unit axis in the joint frame.
    pub axis: Vec3,
    /// Position limits ([`Limits::UNBOUNDED`] for continuous joints).
    pub limits: Limits,
    /// Effort limit [N·m or N].
    pub effort: Real,
    /// Velocity limit [rad/s or m/s].
    pub velocity: Real,
    /// Viscous damping [N·m·s/rad].
    pub damping: Real,
    /// Coulomb friction [N·m].
    pub friction: Real,
}

impl Joint {
    /// A fixed joint placing `child` at `origin` in `parent`.
    pub fn fixed(name: &str, parent: &str, child: &str, origin: Pose) -> Joint {
        Joint {
            name: name.into(),
            kind: JointKind::Fixed,
            parent: parent.into(),
            child: child.into(),
            origin,
            axis: Vec3::z(),
            limits: Limits {
                lower: 0.0,
                upper: 0.0,
            },
            effort: 0.0,
            velocity: 0.0,
            damping: 0.0,
            friction: 0.0,
        }
    }

    /// Whether the joint has one degree of freedom a chain can represent.
    pub fn is_movable(&self) -> bool {
        matches!(
            self.kind,
            JointKind::Revolute | JointKind::Continuous | JointKind::Prismatic
        )
    }
}

/// A validated tree of links and joints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotModel {
    name: String,
    links: Vec<Link>,
    joints: Vec<Joint>,
}

impl RobotModel {
    /// Builds and validates a model: unique link and joint names, joints between existing
    /// links, at most one parent per link, exactly one root, finite numbers, unit axes.
    pub fn new(name: impl Into<String>, links: Vec<Link>, mut joints: Vec<Joint>) -> Result<Self> {
        let name = name.into();
        let bad = |message: String| Error::InvalidModel {
            model: name.clone(),
            message,
        };
        let mut seen = std::collections::HashSet::new();
        for l in &links {
            if !seen.insert(l.name.as_str()) {
                return Err(bad(format!("duplicate link name '{}'", l.name)));
            }
        }
        let mut jseen = std::collections::HashSet::new();
        let mut has_parent = std::collections::HashSet::new();
        for j in joints.iter_mut() {
            if !jseen.insert(j.name.clone()) {
                return Err(bad(format!("duplicate joint name '{}'", j.name)));
            }
            for (role, l) in [("parent", &j.parent), ("child", &j.child)] {
                if !seen.contains(l.as_str()) {
                    return Err(bad(format!(
                        "joint '{}' names {role} link '{l}', which does not exist",
                        j.name
                    )));
                }
            }
            if !has_parent.insert(j.child.clone()) {
                return Err(bad(format!(
                    "link '{}' is the child of more than one joint",
                    j.child
                )));
            }
            let o = j.origin.to_homogeneous();
            if o.iter().any(|x| !x.is_finite()) || !j.axis.iter().all(|x| x.is_finite()) {
                return Err(bad(format!(
                    "joint '{}' has a non-finite origin or axis",
                    j.name
                )));
            }
            if j.is_movable() {
                let n = j.axis.norm();
                if n < 1e-9 {
                    return Err(bad(format!("joint '{}' has a zero axis", j.name)));
                }
                j.axis /= n;
            }
            if j.limits.lower.is_nan() || j.limits.upper.is_nan() {
                return Err(bad(format!("joint '{}' has NaN limits", j.name)));
            }
        }
        let roots: Vec<&str> = links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| !has_parent.contains(*n))
            .collect();
        if roots.len() != 1 {
            return Err(bad(format!(
                "expected exactly one root link, found {}: [{}]",
                roots.len(),
                roots.join(", ")
            )));
        }
        Ok(RobotModel {
            name,
            links,
            joints,
        })
    }

    /// The model's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// All links.
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// All joints.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// The root link (the one that is no joint's child).
    pub fn root(&self) -> &str {
        self.links
            .iter()
            .map(|l| l.name.as_str())
            .find(|n| self.joints.iter().all(|j| j.child != *n))
            .unwrap_or("")
    }

    /// Looks a link up by name.
    pub fn link(&self, name: &str) -> Result<&Link> {
        self.links
            .iter()
            .find(|l| l.name == name)
            .ok_or_else(|| self.unknown_link(name))
    }

    /// Looks a joint up by name.
    pub fn joint(&self, name: &str) -> Option<&Joint> {
        self.joints.iter().find(|j| j.name == name)
    }

    /// The joint whose child is `link`, if any.
    pub fn parent_joint(&self, link: &str) -> Option<&Joint> {
        self.joints.iter().find(|j| j.child == link)
    }

    /// Joints whose parent is `link`.
    pub fn child_joints<'a>(&'a self, link: &'a str) -> impl Iterator<Item = &'a Joint> + 'a {
        self.joints.iter().filter(move |j| j.parent == link)
    }

    pub(crate) fn unknown_link(&self, name: &str) -> Error {
        Error::UnknownLink {
            model: self.name.clone(),
            link: name.into(),
            available: self
                .links
                .iter()
                .map(|l| l.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        }
    }

    /// The joints from `base` down to `tip`, in order, or [`Error::NoPath`].
    pub fn path(&self, base: &str, tip: &str) -> Result<Vec<&Joint>> {
        self.link(base)?;
        self.link(tip)?;
        let mut path = Vec::new();
        let mut cur = tip;
        while cur != base {
            match self.parent_joint(cur) {
                Some(j) => {
                    path.push(j);
                    cur = &j.parent;
                }
                None => {
                    return Err(Error::NoPath {
                        model: self.name.clone(),
                        base: base.into(),
                        tip: tip.into(),
                    });
                }
            }
        }
        path.reverse();
        Ok(path)
    }

    /// The mass properties of `link` together with every link hanging below it through fixed
    /// joints only, expressed in `link`'s frame. `None` when all of them are massless.
    pub fn rigid_body_inertial(&self, link: &str) -> Result<Option<Inertial>> {
        let mut acc: Option<Inertial> = None;
        let mut stack = vec![(link.to_string(), Pose::identity())];
        while let Some((name, t)) = stack.pop() {
            if let Some(i) = &self.link(&name)?.inertial {
                let it = i.transformed(&t);
                acc = Some(match acc {
                    Some(a) => a.combine(&it),
                    None => it,
                });
            }
            for j in self.child_joints(&name) {
                if j.kind == JointKind::Fixed {
                    stack.push((j.child.clone(), t * j.origin));
                }
            }
        }
        Ok(acc)
    }

    /// Total mass of all links \[kg\].
    pub fn total_mass(&self) -> Real {
        self.links
            .iter()
            .filter_map(|l| l.inertial.as_ref())
            .map(|i| i.mass)
            .sum()
    }

    /// Pose of every link at `q = 0` relative to the root, in link order.
    pub fn home_link_poses(&self) -> Vec<(String, Pose)> {
        let mut out = vec![(self.root().to_string(), Pose::identity())];
        let mut i = 0;
        while i < out.len() {
            let (parent, t) = out[i].clone();
            for j in self.child_joints(&parent) {
                out.push((j.child.clone(), t * j.origin));
            }
            i += 1;
        }
        out
    }
}
