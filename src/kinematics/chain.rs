//! Serial chains in product-of-exponentials (PoE) form.
//!
//! A [`Chain`] from a base link to a tip link stores, for each movable joint `i`, its screw axis
//! `S_i = (ω_i, v_i)` in the base frame at `q = 0`, the home pose `M_i` of the link it moves, and
//! the home pose `M` of the tip, so that (Lynch & Park, *Modern Robotics*, eq. 4.14)
//!
//! `T_tip(q) = e^{[S_1] q_1} · … · e^{[S_n] q_n} · M`,  `T_i(q) = e^{[S_1] q_1} · … · e^{[S_i] q_i} · M_i`.
//!
//! A chain is an immutable value; configurations are passed in, so FK, Jacobians and IK are pure
//! functions of `(chain, q)`.
//!
//! Evaluation. Writing each screw as `e^{[S_i] θ} = G_i · Rot(a_i, θ) · G_i⁻¹`, with `G_i` a frame
//! on the joint axis and `a_i` the axis in that frame, the same product reads
//! `T(q) = (G_0⁻¹G_1) Rot(a_1, q_1) (G_1⁻¹G_2) Rot(a_2, q_2) ⋯ Rot(a_n, q_n) (G_n⁻¹ M)`.
//! The kernels evaluate this form: when `a_i` is a coordinate axis (every joint of the built-in
//! robots) a joint rotation changes only two columns of the running rotation. The literal
//! space-form product is [`Chain::forward_poe`]; the tests check both agree.

use super::model::{Inertial, JointKind, Limits, RobotModel};
use super::so3;
use crate::error::{Error, Result};
use crate::math::{Mat3, Pose, Real, Twist, Vec3};
use serde::{Deserialize, Serialize};

/// The largest number of movable joints a chain may have. The FK, Jacobian and IK kernels keep
/// their workspaces on the stack at this size, so they never allocate.
pub const MAX_DOF: usize = 16;

/// A movable joint of a chain, with what the simulator needs to actuate it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChainJoint {
    /// Joint name from the model.
    pub name: String,
    /// Revolute, continuous or prismatic.
    pub kind: JointKind,
    /// Position limits [rad or m] ([`Limits::UNBOUNDED`] for continuous joints).
    pub limits: Limits,
    /// Effort limit [N·m or N].
    pub effort: Real,
    /// Velocity limit [rad/s or m/s].
    pub velocity: Real,
    /// Viscous damping [N·m·s/rad].
    pub damping: Real,
    /// Coulomb friction [N·m].
    pub friction: Real,
    /// Name of the link this joint moves.
    pub child_link: String,
    /// Mass properties of the rigid body this joint moves (its child link and every link fixed
    /// to it), in the child link frame.
    pub body: Option<Inertial>,
}

/// How a joint's local rotation is applied by the FK kernel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum LocalAxis {
    /// Rotation by `sign · q` about local coordinate axis `k` (0 = x, 1 = y, 2 = z): only two
    /// columns of the accumulated rotation change.
    Coordinate { k: usize, sign: Real },
    /// Rotation about a general unit axis: `R = I + sin q [a] + (1 - cos q)[a]²`.
    General { a: Vec3, a_hat: Mat3, a_hat2: Mat3 },
    /// Translation by `q · a` (prismatic).
    Translation { a: Vec3 },
}

/// One joint of the local-frame evaluation of the PoE product (see [`Chain`]'s docs).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct LocalJoint {
    /// `G_{i-1}⁻¹ G_i`: the joint frame in the previous joint frame at `q = 0`.
    pub rel: Pose,
    /// Whether `rel` has an identity rotation (then only its translation is applied).
    pub rel_pure_translation: bool,
    /// The joint's motion in its own frame `G_i`.
    pub axis: LocalAxis,
    /// `G_i⁻¹ M_i`: the moved link's frame in the joint frame (identity for URDF models).
    pub link_offset: Pose,
}

/// The local joint frames `G_i` of a PoE chain: orientation of `M_i`, origin on the joint axis
/// nearest to `M_i`'s origin (revolute) or at `M_i` (prismatic).
fn local_joints(screws: &[Twist], joint_home: &[Pose], home: &Pose) -> (Vec<LocalJoint>, Pose) {
    let mut prev = Pose::identity();
    let mut out = Vec::with_capacity(screws.len());
    for (s, m) in screws.iter().zip(joint_home) {
        let w = Vec3::new(s[0], s[1], s[2]);
        let v = Vec3::new(s[3], s[4], s[5]);
        let rot = m.rotation;
        let (origin, axis) = if w.norm_squared() > 0.0 {
            let on_axis = w.cross(&v); // the axis point closest to the base origin
            let p = on_axis + w * w.dot(&(m.translation.vector - on_axis));
            let a = rot.inverse_transform_vector(&w);
            let k = a.iamax();
            let axis = if (a[k].abs() - 1.0).abs() < 1e-12
                && (0..3).all(|j| j == k || a[j].abs() < 1e-12)
            {
                LocalAxis::Coordinate {
                    k,
                    sign: a[k].signum(),
                }
            } else {
                let a_hat = so3::hat(&a);
                LocalAxis::General {
                    a,
                    a_hat,
                    a_hat2: a_hat * a_hat,
                }
            };
            (p, axis)
        } else {
            (
                m.translation.vector,
                LocalAxis::Translation {
                    a: rot.inverse_transform_vector(&v),
                },
            )
        };
        let g = Pose::from_parts(nalgebra::Translation3::from(origin), rot);
        let rel = prev.inverse() * g;
        out.push(LocalJoint {
            rel_pure_translation: rel.rotation == crate::math::Rot3::identity(),
            rel,
            axis,
            link_offset: g.inverse() * m,
        });
        prev = g;
    }
    (out, prev.inverse() * home)
}

/// An immutable serial chain in PoE form. Build it with [`Chain::from_model`] (URDF or built-in
/// robot) or [`Chain::from_screws`]. Serialises as its PoE data; the kernel terms are rebuilt on
/// load.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "ChainData", into = "ChainData")]
pub struct Chain {
    data: ChainData,
    local: Vec<LocalJoint>,
    tip_offset: Pose,
}

/// The defining (serialised) fields of a [`Chain`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct ChainData {
    model: String,
    base: String,
    tip: String,
    joints: Vec<ChainJoint>,
    screws: Vec<Twist>,
    joint_home: Vec<Pose>,
    home: Pose,
}

impl From<ChainData> for Chain {
    fn from(data: ChainData) -> Chain {
        let (local, tip_offset) = local_joints(&data.screws, &data.joint_home, &data.home);
        Chain {
            data,
            local,
            tip_offset,
        }
    }
}

impl From<Chain> for ChainData {
    fn from(c: Chain) -> ChainData {
        c.data
    }
}

impl Chain {
    /// Extracts the serial chain from link `base` to link `tip` of a model: fixed joints are
    /// folded into the poses, each revolute, continuous or prismatic joint becomes a screw axis.
    ///
    /// Errors: an unknown link ([`Error::UnknownLink`]), no path ([`Error::NoPath`]), a floating,
    /// planar or spherical joint on the path ([`Error::UnsupportedJoint`]), a revolute or
    /// prismatic joint without a usable range ([`Error::MissingLimits`]), more than
    /// [`MAX_DOF`] movable joints ([`Error::TooManyJoints`]).
    pub fn from_model(model: &RobotModel, base: &str, tip: &str) -> Result<Chain> {
        let path = model.path(base, tip)?;
        let mut t = Pose::identity();
        let mut joints = Vec::new();
        let mut screws = Vec::new();
        let mut joint_home = Vec::new();
        for j in path {
            t *= j.origin;
            let limits = match j.kind {
                JointKind::Fixed => continue,
                JointKind::Floating | JointKind::Planar | JointKind::Spherical => {
                    return Err(Error::UnsupportedJoint {
                        joint: j.name.clone(),
                        kind: j.kind.as_str().into(),
                    });
                }
                JointKind::Continuous => Limits::UNBOUNDED,
                JointKind::Revolute | JointKind::Prismatic => {
                    let l = j.limits;
                    if !(l.lower.is_finite() && l.upper.is_finite() && l.lower < l.upper) {
                        return Err(Error::MissingLimits {
                            joint: j.name.clone(),
                            kind: j.kind.as_str().into(),
                            lower: l.lower,
                            upper: l.upper,
                        });
                    }
                    l
                }
            };
            let axis = t.rotation * j.axis;
            let p = t.translation.vector;
            let s = match j.kind {
                JointKind::Prismatic => crate::kinematics::se3::twist(&Vec3::zeros(), &axis),
                _ => crate::kinematics::se3::twist(&axis, &(-axis.cross(&p))),
            };
            screws.push(s);
            joint_home.push(t);
            joints.push(ChainJoint {
                name: j.name.clone(),
                kind: j.kind,
                limits,
                effort: j.effort,
                velocity: j.velocity,
                damping: j.damping,
                friction: j.friction,
                child_link: j.child.clone(),
                body: model.rigid_body_inertial(&j.child)?,
            });
        }
        if joints.len() > MAX_DOF {
            return Err(Error::TooManyJoints {
                chain: format!("{}:{base}->{tip}", model.name()),
                dof: joints.len(),
                max: MAX_DOF,
            });
        }
        Ok(Chain::assemble(
            model.name().into(),
            base.into(),
            tip.into(),
            joints,
            screws,
            joint_home,
            t,
        ))
    }

    /// Builds a chain directly from PoE data: screw axes `S_i` in the base frame (`|ω| = 1`, or
    /// `ω = 0` and `|v| = 1` for prismatic joints), the home poses `M_i` of the moved links, the
    /// tip home pose `M`, and the joint limits.
    pub fn from_screws(
        name: &str,
        screws: Vec<Twist>,
        joint_home: Vec<Pose>,
        home: Pose,
        limits: Vec<Limits>,
    ) -> Result<Chain> {
        let n = screws.len();
        if joint_home.len() != n {
            return Err(Error::len_mismatch(
                "joint_home (one pose per screw)",
                n,
                joint_home.len(),
            ));
        }
        if limits.len() != n {
            return Err(Error::len_mismatch(
                "limits (one per screw)",
                n,
                limits.len(),
            ));
        }
        if n > MAX_DOF {
            return Err(Error::TooManyJoints {
                chain: name.into(),
                dof: n,
                max: MAX_DOF,
            });
        }
        let mut joints = Vec::with_capacity(n);
        for (i, s) in screws.iter().enumerate() {
            let w = s.fixed_rows::<3>(0).norm();
            let v = s.fixed_rows::<3>(3).norm();
            let kind = if (w - 1.0).abs() < 1e-9 {
                if limits[i].lower.is_finite() || limits[i].upper.is_finite() {
                    JointKind::Revolute
                } else {
                    JointKind::Continuous
                }
            } else if w == 0.0 && (v - 1.0).abs() < 1e-9 {
                JointKind::Prismatic
            } else {
                return Err(Error::InvalidArgument {
                    what: format!("screw {i} of chain '{name}'"),
                    message: format!("|ω| = {w}, |v| = {v}; need |ω| = 1, or ω = 0 and |v| = 1"),
                });
            };
            if limits[i].lower.is_nan()
                || limits[i].upper.is_nan()
                || limits[i].lower > limits[i].upper
            {
                return Err(Error::InvalidArgument {
                    what: format!("limits of joint {i} of chain '{name}'"),
                    message: format!("lower {} > upper {}", limits[i].lower, limits[i].upper),
                });
            }
            joints.push(ChainJoint {
                name: format!("joint{}", i + 1),
                kind,
                limits: limits[i],
                effort: Real::INFINITY,
                velocity: Real::INFINITY,
                damping: 0.0,
                friction: 0.0,
                child_link: format!("link{}", i + 1),
                body: None,
            });
        }
        Ok(Chain::assemble(
            name.into(),
            "base".into(),
            "tip".into(),
            joints,
            screws,
            joint_home,
            home,
        ))
    }

    fn assemble(
        model: String,
        base: String,
        tip: String,
        joints: Vec<ChainJoint>,
        screws: Vec<Twist>,
        joint_home: Vec<Pose>,
        home: Pose,
    ) -> Chain {
        Chain::from(ChainData {
            model,
            base,
            tip,
            joints,
            screws,
            joint_home,
            home,
        })
    }

    /// Number of movable joints `n`.
    #[inline]
    pub fn dof(&self) -> usize {
        self.data.joints.len()
    }

    /// Name of the model the chain was taken from.
    pub fn model_name(&self) -> &str {
        &self.data.model
    }

    /// Base link name (the frame FK is expressed in).
    pub fn base_link(&self) -> &str {
        &self.data.base
    }

    /// Tip link name (the end effector).
    pub fn tip_link(&self) -> &str {
        &self.data.tip
    }

    /// The movable joints, base to tip.
    pub fn joints(&self) -> &[ChainJoint] {
        &self.data.joints
    }

    /// Joint names, base to tip.
    pub fn joint_names(&self) -> Vec<&str> {
        self.data.joints.iter().map(|j| j.name.as_str()).collect()
    }

    /// Space-frame screw axes `S_i = (ω_i, v_i)` at `q = 0`.
    pub fn screws(&self) -> &[Twist] {
        &self.data.screws
    }

    /// Home poses `M_i` of the links moved by each joint, in the base frame.
    pub fn joint_home_poses(&self) -> &[Pose] {
        &self.data.joint_home
    }

    /// Home pose `M` of the tip in the base frame.
    pub fn home(&self) -> &Pose {
        &self.data.home
    }

    /// Position limits, base to tip.
    pub fn limits(&self) -> Vec<Limits> {
        self.data.joints.iter().map(|j| j.limits).collect()
    }

    /// The configuration closest to `q = 0` within the limits.
    pub fn neutral(&self) -> Vec<Real> {
        self.data
            .joints
            .iter()
            .map(|j| j.limits.clamp(0.0))
            .collect()
    }

    /// A configuration drawn uniformly within the limits (continuous joints in `[-π, π)`).
    pub fn sample_uniform<R: rand::Rng + ?Sized>(&self, rng: &mut R) -> Vec<Real> {
        use std::f64::consts::PI;
        self.data
            .joints
            .iter()
            .map(|j| {
                let lo = if j.limits.lower.is_finite() {
                    j.limits.lower
                } else {
                    -PI
                };
                let hi = if j.limits.upper.is_finite() {
                    j.limits.upper
                } else {
                    PI
                };
                lo + (hi - lo) * rng.random::<Real>()
            })
            .collect()
    }

    /// Clamps every coordinate of `q` into its joint's limits (in place).
    pub fn clamp_to_limits(&self, q: &mut [Real]) {
        for (qi, j) in q.iter_mut().zip(&self.data.joints) {
            *qi = j.limits.clamp(*qi);
        }
    }

    /// Whether every coordinate of `q` lies within its limits.
    pub fn within_limits(&self, q: &[Real]) -> bool {
        q.len() == self.dof()
            && q.iter()
                .zip(&self.data.joints)
                .all(|(qi, j)| j.limits.contains(*qi))
    }

    /// Total mass of the moved bodies \[kg\] (base body excluded).
    pub fn moving_mass(&self) -> Real {
        self.data
            .joints
            .iter()
            .filter_map(|j| j.body.as_ref())
            .map(|b| b.mass)
            .sum()
    }

    /// Checks that `q` has one finite entry per joint.
    pub fn check_q(&self, q: &[Real]) -> Result<()> {
        if q.len() != self.dof() {
            return Err(Error::len_mismatch(
                format!(
                    "joint vector for chain {}->{}",
                    self.data.base, self.data.tip
                ),
                self.dof(),
                q.len(),
            ));
        }
        if let Some((i, v)) = q.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(Error::NonFinite {
                what: format!("q[{i}] ({})", self.data.joints[i].name),
                value: v.to_string(),
            });
        }
        Ok(())
    }

    #[inline(always)]
    pub(crate) fn local(&self) -> (&[LocalJoint], &Pose) {
        (&self.local, &self.tip_offset)
    }
}
