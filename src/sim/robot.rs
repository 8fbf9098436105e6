//! The simulator's view of a robot: rigid bodies (links merged across fixed joints), the
//! actuated joints in a fixed order, the feet, the end effector and the collision classes.
//!
//! Built once from a [`RobotModel`] (built-in or URDF) and shared by every world.

use crate::error::{Error, Result};
use crate::kinematics::{Chain, Collision, Inertial, JointKind, Limits, RobotModel, Shape};
use crate::math::{Pose, Real, Vec3};
use serde::{Deserialize, Serialize};

/// Which robot part a body belongs to; decides its collision filter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum BodyClass {
    /// The floating base.
    Trunk,
    /// A leg link (hip, thigh, calf) other than the foot collider.
    Leg,
    /// An arm link (below the arm base).
    Arm,
}

/// Names that tell the simulator how to read a model. Defaults fit
/// [`crate::kinematics::robots::aliengo_z1`] and the vendor Aliengo+Z1 URDF.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotOptions {
    /// Foot links, in the order the readouts use (default `FR_foot, FL_foot, RR_foot, RL_foot`).
    /// Each must carry (or be merged into a body carrying) one sphere collision.
    pub feet: Vec<String>,
    /// End-effector link (default `link06`, the Z1 flange).
    pub ee_link: String,
    /// First link of the arm; it and every link below it are [`BodyClass::Arm`] unless it is
    /// welded to the trunk (default `link00`).
    pub arm_base: String,
    /// Movable joints welded at `q = 0` (default `jointGripper`: the paper drives 18 joints).
    pub frozen_joints: Vec<String>,
    /// Names of the arm joints among the actuated ones, for the arm/leg split of gains and
    /// readouts (default: the actuated joints below `arm_base`).
    pub arm_joints: Option<Vec<String>>,
}

impl Default for RobotOptions {
    fn default() -> Self {
        RobotOptions {
            feet: ["FR_foot", "FL_foot", "RR_foot", "RL_foot"]
                .iter()
                .map(|s| s.to_string())
                .collect(),
            ee_link: "link06".into(),
            arm_base: "link00".into(),
            frozen_joints: vec!["jointGripper".into()],
            arm_joints: None,
        }
    }
}

/// An actuated one-DoF joint between two simulated bodies.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimJoint {
    /// Joint name from the model.
    pub name: String,
    /// Revolute (or continuous) or prismatic.
    pub prismatic: bool,
    /// Index of the parent body in [`SimRobot::bodies`].
    pub parent: usize,
    /// Index of the child body.
    pub child: usize,
    /// Joint frame in the parent body frame at `q = 0`.
    pub origin: Pose,
    /// Unit axis in the joint frame.
    pub axis: Vec3,
    /// Position limits.
    pub limits: Limits,
    /// Effort (torque) limit [N·m].
    pub effort: Real,
    /// Whether the joint belongs to the arm.
    pub is_arm: bool,
}

/// One rigid body of the simulation: a link with every link welded to it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimBody {
    /// Name of the link whose frame is the body frame.
    pub link: String,
    /// Index of the joint (in [`SimRobot::joints`]) that moves this body; `None` for the trunk.
    pub joint: Option<usize>,
    /// Merged mass properties in the body frame.
    pub inertial: Inertial,
    /// Collision primitives in the body frame, with the link each came from (unresolved meshes
    /// are left out and listed in [`SimRobot::dropped_mesh_collisions`]).
    pub collisions: Vec<(String, Collision)>,
    /// Collision class.
    pub class: BodyClass,
}

/// A foot: a sphere collider on some body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimFoot {
    /// Foot link name.
    pub link: String,
    /// Body carrying it.
    pub body: usize,
    /// Index into that body's collisions.
    pub collision: usize,
    /// Sphere centre in the body frame.
    pub center: Vec3,
    /// Sphere radius \[m\].
    pub radius: Real,
}

/// A robot prepared for simulation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimRobot {
    /// Model name.
    pub name: String,
    /// Bodies in tree order (parents before children); body 0 is the trunk.
    pub bodies: Vec<SimBody>,
    /// Actuated joints in model order: the order of every joint vector of the simulator.
    pub joints: Vec<SimJoint>,
    /// Feet in [`RobotOptions::feet`] order.
    pub feet: Vec<SimFoot>,
    /// Body carrying the end effector and the EE link frame in that body's frame.
    pub ee_body: usize,
    /// EE link frame in [`Self::ee_body`]'s frame.
    pub ee_offset: Pose,
    /// The kinematic chain trunk → EE (its joints are a subset of [`Self::joints`]).
    pub ee_chain: Chain,
    /// For each joint of `ee_chain`, its index in [`Self::joints`].
    pub ee_chain_joints: Vec<usize>,
    /// Total mass \[kg\].
    pub total_mass: Real,
    /// The mesh collision shapes left out of the simulation, as `(link, mesh file)`: meshes
    /// still unresolved in the model (the simulator reads no files; resolve them first with
    /// [`RobotModel::with_resolved_meshes`], as the task's `[robot]` section does). Empty for
    /// the built-in robot.
    #[serde(default)]
    pub dropped_mesh_collisions: Vec<(String, String)>,
}

impl SimRobot {
    /// Prepares `model` for simulation.
    ///
    /// Errors name what is missing: an unknown foot, EE or frozen joint, a foot without a
    /// sphere, a floating/planar/spherical joint inside the tree, a massless moving body.
    pub fn new(model: &RobotModel, options: &RobotOptions) -> Result<SimRobot> {
        let bad = |message: String| Error::InvalidModel {
            model: model.name().to_string(),
            message,
        };
        // A frozen joint the model lacks is accepted: the default names the Z1 gripper,
        // which gripperless models do not have.
        for f in &options.feet {
            model.link(f)?;
        }
        model.link(&options.ee_link)?;

        // Tree walk from the root; `owner[link] = (body index, pose of link in body)`.
        let root = model.root().to_string();
        let mut bodies: Vec<SimBody> = Vec::new();
        let mut joints: Vec<SimJoint> = Vec::new();
        let mut owner: std::collections::HashMap<String, (usize, Pose)> = Default::default();
        let mut stack: Vec<(String, bool)> = vec![(root.clone(), false)];
        bodies.push(SimBody {
            link: root.clone(),
            joint: None,
            inertial: zero_inertial(),
            collisions: Vec::new(),
            class: BodyClass::Trunk,
        });
        owner.insert(root.clone(), (0, Pose::identity()));
        let mut dropped_mesh_collisions = Vec::new();
        while let Some((link_name, in_arm)) = stack.pop() {
            let (body, pose_in_body) = owner[&link_name];
            let link = model.link(&link_name)?;
            if let Some(i) = &link.inertial {
                let moved = i.transformed(&pose_in_body);
                bodies[body].inertial = bodies[body].inertial.combine(&moved);
            }
            for c in &link.collisions {
                if let Shape::Mesh { filename, .. } = &c.shape {
                    dropped_mesh_collisions.push((link_name.clone(), filename.clone()));
                    continue;
                }
                if matches!(c.shape, Shape::ConvexHull { .. })
                    && super::build::collider_for(&c.shape).is_none()
                {
                    return Err(bad(format!(
                        "link '{link_name}': the collision mesh's points span no volume (all on \
                         one plane); parry cannot build its convex hull"
                    )));
                }
                bodies[body].collisions.push((
                    link_name.clone(),
                    Collision {
                        origin: pose_in_body * c.origin,
                        shape: c.shape.clone(),
                    },
                ));
            }
            let children: Vec<_> = model.child_joints(&link_name).cloned().collect();
            for j in children.into_iter().rev() {
                let child_in_arm = in_arm || j.child == options.arm_base;
                let welded = j.kind == JointKind::Fixed
                    || (j.is_movable() && options.frozen_joints.contains(&j.name));
                if welded {
                    owner.insert(j.child.clone(), (body, pose_in_body * j.origin));
                } else if j.is_movable() {
                    let child_body = bodies.len();
                    let class = if child_in_arm {
                        BodyClass::Arm
                    } else {
                        BodyClass::Leg
                    };
                    bodies.push(SimBody {
                        link: j.child.clone(),
                        joint: Some(joints.len()),
                        inertial: zero_inertial(),
                        collisions: Vec::new(),
                        class,
                    });
                    joints.push(SimJoint {
                        name: j.name.clone(),
                        prismatic: j.kind == JointKind::Prismatic,
                        parent: body,
                        child: child_body,
                        origin: pose_in_body * j.origin,
                        axis: j.axis,
                        limits: j.limits,
                        effort: j.effort,
                        is_arm: child_in_arm,
                    });
                    owner.insert(j.child.clone(), (child_body, Pose::identity()));
                } else {
                    return Err(bad(format!(
                        "joint '{}' is {}; the simulator supports fixed, revolute, continuous \
                         and prismatic joints below the floating trunk",
                        j.name,
                        j.kind.as_str()
                    )));
                }
                stack.push((j.child.clone(), child_in_arm));
            }
        }
        // Bodies were pushed parents-first, but joints in DFS order: re-sort joints into model
        // order (the order users see), keeping body indices.
        let model_order: Vec<&str> = model.joints().iter().map(|j| j.name.as_str()).collect();
        let mut perm: Vec<usize> = (0..joints.len()).collect();
        perm.sort_by_key(|&k| {
            model_order
                .iter()
                .position(|n| *n == joints[k].name)
                .unwrap_or(usize::MAX)
        });
        let mut new_index = vec![0; joints.len()];
        for (new, &old) in perm.iter().enumerate() {
            new_index[old] = new;
        }
        let joints: Vec<SimJoint> = perm.iter().map(|&k| joints[k].clone()).collect();
        for b in bodies.iter_mut() {
            if let Some(j) = b.joint.as_mut() {
                *j = new_index[*j];
            }
        }
        if let Some(arm) = &options.arm_joints {
            for n in arm {
                if !joints.iter().any(|j| &j.name == n) {
                    return Err(bad(format!("arm joint '{n}' is not an actuated joint")));
                }
            }
        }
        let joints: Vec<SimJoint> = joints
            .into_iter()
            .map(|mut j| {
                if let Some(arm) = &options.arm_joints {
                    j.is_arm = arm.contains(&j.name);
                }
                j
            })
            .collect();
        for (k, b) in bodies.iter().enumerate() {
            if b.inertial.mass <= 0.0 {
                return Err(bad(format!(
                    "body {k} (link '{}') has no mass; give it an <inertial>",
                    b.link
                )));
            }
        }

        let mut feet = Vec::new();
        for f in &options.feet {
            let body = owner[f].0;
            let sphere = bodies[body]
                .collisions
                .iter()
                .position(|(src, c)| src == f && matches!(c.shape, Shape::Sphere { .. }));
            let Some(ci) = sphere else {
                return Err(bad(format!(
                    "foot link '{f}' has no sphere collision (the simulator needs one per foot)"
                )));
            };
            let (_, c) = &bodies[body].collisions[ci];
            let radius = match c.shape {
                Shape::Sphere { radius } => radius,
                _ => unreachable!("checked to be a sphere above"),
            };
            feet.push(SimFoot {
                link: f.clone(),
                body,
                collision: ci,
                center: c.origin.translation.vector,
                radius,
            });
        }
        let (ee_body, ee_offset) = owner[&options.ee_link];
        let ee_chain = Chain::from_model(model, &root, &options.ee_link)?;
        let mut ee_chain_joints = Vec::new();
        for cj in ee_chain.joint_names() {
            match joints.iter().position(|j| j.name == cj) {
                Some(k) => ee_chain_joints.push(k),
                None => {
                    return Err(bad(format!(
                        "joint '{cj}' on the path to the end effector is frozen; unfreeze it or \
                         pick another EE link"
                    )));
                }
            }
        }
        let total_mass = bodies.iter().map(|b| b.inertial.mass).sum();
        Ok(SimRobot {
            name: model.name().to_string(),
            bodies,
            joints,
            feet,
            ee_body,
            ee_offset,
            ee_chain,
            ee_chain_joints,
            total_mass,
            dropped_mesh_collisions,
        })
    }

    /// The built-in Aliengo + Z1 with the default options.
    pub fn aliengo_z1() -> SimRobot {
        match SimRobot::new(
            &crate::kinematics::robots::aliengo_z1(),
            &RobotOptions::default(),
        ) {
            Ok(r) => r,
            Err(e) => unreachable!("built-in aliengo_z1 is not simulable: {e}"),
        }
    }

    /// Number of actuated joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Indices of the arm joints, in joint order.
    pub fn arm_joint_indices(&self) -> Vec<usize> {
        (0..self.joints.len())
            .filter(|&k| self.joints[k].is_arm)
            .collect()
    }

    /// Indices of the leg joints, in joint order.
    pub fn leg_joint_indices(&self) -> Vec<usize> {
        (0..self.joints.len())
            .filter(|&k| !self.joints[k].is_arm)
            .collect()
    }

    /// Index of a joint by name.
    pub fn joint_index(&self, name: &str) -> Result<usize> {
        self.joints
            .iter()
            .position(|j| j.name == name)
            .ok_or_else(|| Error::InvalidArgument {
                what: "joint name".into(),
                message: format!(
                    "'{name}' is not an actuated joint of '{}' (actuated: {})",
                    self.name,
                    self.joints
                        .iter()
                        .map(|j| j.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            })
    }

    /// World-frame twists of every body, `(ω_k, v_k)` with `v_k` the velocity of body `k`'s
    /// frame origin, from the trunk twist (`v_0` at the trunk origin) and `q, q̇`, propagated
    /// down the tree: `ω_k = ω_p + â_k q̇_j`, `v_k = v_p + ω_p × (o_k − o_p)` (+ `â_k q̇_j`
    /// for a prismatic joint), with `â_k` the joint axis in world axes.
    pub fn body_twists(
        &self,
        trunk_world: &Pose,
        trunk_twist: (Vec3, Vec3),
        q: &[Real],
        qd: &[Real],
    ) -> Vec<(Vec3, Vec3)> {
        let poses = self.body_poses(q);
        let world: Vec<Pose> = poses.iter().map(|p| trunk_world * p).collect();
        let mut tw = vec![(Vec3::zeros(), Vec3::zeros()); self.bodies.len()];
        tw[0] = trunk_twist;
        for (k, b) in self.bodies.iter().enumerate().skip(1) {
            let Some(ji) = b.joint else { continue };
            let j = &self.joints[ji];
            let (wp, vp) = tw[j.parent];
            let axis = world[k].rotation * j.axis;
            let r = world[k].translation.vector - world[j.parent].translation.vector;
            let mut v = vp + wp.cross(&r);
            let mut w = wp;
            if j.prismatic {
                v += axis * qd[ji];
            } else {
                w += axis * qd[ji];
            }
            tw[k] = (w, v);
        }
        tw
    }

    /// Poses of every body in the trunk frame for joint positions `q` (f64 tree FK).
    pub fn body_poses(&self, q: &[Real]) -> Vec<Pose> {
        let mut poses = vec![Pose::identity(); self.bodies.len()];
        for (k, b) in self.bodies.iter().enumerate().skip(1) {
            let Some(ji) = b.joint else { continue };
            let j = &self.joints[ji];
            let motion = if j.prismatic {
                Pose::from_parts(
                    nalgebra::Translation3::from(j.axis * q[ji]),
                    nalgebra::Rotation3::identity(),
                )
            } else {
                Pose::from_parts(
                    nalgebra::Translation3::identity(),
                    nalgebra::Rotation3::from_axis_angle(
                        &nalgebra::Unit::new_normalize(j.axis),
                        q[ji],
                    ),
                )
            };
            poses[k] = poses[j.parent] * j.origin * motion;
        }
        poses
    }
}

fn zero_inertial() -> Inertial {
    Inertial {
        mass: 0.0,
        com: Vec3::zeros(),
        inertia: crate::math::Mat3::zeros(),
    }
}
