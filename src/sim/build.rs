//! Building a world: the ground half-space, one dynamic body per link with its colliders and
//! collision groups, the reduced-coordinate multibody (floating trunk, one revolute or
//! prismatic DoF per actuated joint), the gains, and the initial state and readout.

use super::actuation::{JointDof, gravity_subtrees, joint_gains};
use super::articulation::{Articulated, mount_inertial, mount_plan, trunk_without_mounts};
use super::contacts::{
    CONTACT_DISTANCE, FootMemory, G_ARM, G_FOOT, G_GROUND, G_LEG, G_TRUNK, TAG_FOOT, TAG_GROUND,
};
use super::convert::{to_gmat, to_gpose, to_gvec};
use super::options::SimOptions;
use super::randomization::{Disturbance, EnvParams};
use super::robot::{BodyClass, SimRobot};
use super::state::{EnvState, Readout};
use super::world::World;
use crate::kinematics::Shape;
use crate::math::{Pose, Vec3};
use rapier3d::prelude::*;
use std::sync::Arc;

impl World {
    /// Builds a world in `state` with parameters `params`.
    pub fn new(
        robot: Arc<SimRobot>,
        options: Arc<SimOptions>,
        params: EnvParams,
        state: &EnvState,
    ) -> crate::Result<World> {
        options.validate()?;
        state.validate(robot.dof())?;
        if params.mass_scale.len() != robot.bodies.len() {
            return Err(crate::Error::len_mismatch(
                "EnvParams.mass_scale (one per body)",
                robot.bodies.len(),
                params.mass_scale.len(),
            ));
        }
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::new(0.0, 0.0, -options.gravity as f32);
        let ip = &mut physics.integration_parameters;
        ip.dt = options.dt as f32;
        ip.num_solver_iterations = options.solver_iterations;
        ip.num_internal_pgs_iterations = options.pgs_iterations;
        ip.normalized_prediction_distance = options.contact_prediction as f32;

        let ground = physics.insert_collider(
            // A half-space (z ≤ 0) rather than a large box: the same flat ground, and its
            // contacts with balls, boxes and cylinders are closed-form instead of GJK/polygon
            // clipping.
            ColliderBuilder::halfspace(nalgebra::Unit::new_unchecked(Vector::Z))
                .friction(params.friction as f32)
                .friction_combine_rule(CoefficientCombineRule::Multiply)
                .collision_groups(InteractionGroups::new(
                    G_GROUND,
                    G_TRUNK | G_LEG | G_ARM | G_FOOT,
                    InteractionTestMode::And,
                ))
                .user_data(TAG_GROUND)
                .enabled(options.ground),
            None,
        );

        // Bodies at their q = 0 poses relative to the trunk; the joint displacements are
        // applied afterwards (a multibody's coordinates are zero where its bodies start).
        let zero = vec![0.0; robot.dof()];
        let poses0 = robot.body_poses(&zero);
        let mounts = mount_plan(&robot, options.articulation);
        let mount_of = |ji: usize| mounts.iter().position(|m| m.joint == ji);
        // The rapier trunk body's own centre of mass (the mounts' mass taken out).
        let mut trunk_com = robot.bodies[0].inertial.com;
        let mut bodies = Vec::with_capacity(robot.bodies.len());
        let mut foot_colliders = vec![ColliderHandle::invalid(); robot.feet.len()];
        for (k, b) in robot.bodies.iter().enumerate() {
            let s = params.mass_scale[k];
            let scaled = crate::kinematics::Inertial {
                mass: b.inertial.mass * s,
                com: b.inertial.com,
                inertia: b.inertial.inertia * s,
            };
            let i = if k == 0 && !mounts.is_empty() {
                trunk_without_mounts(&scaled, &mounts).ok_or_else(|| {
                    crate::Error::InvalidModel {
                        model: robot.name.clone(),
                        message: format!(
                            "the trunk ({} kg) cannot give {} limb mounts of {} kg each \
                             (sim.articulation = {:?}); use \"whole\"",
                            scaled.mass,
                            mounts.len(),
                            super::articulation::MOUNT_MASS,
                            options.articulation
                        ),
                    }
                })?
            } else {
                scaled
            };
            if k == 0 {
                trunk_com = i.com;
            }
            let mprops = mass_properties(&i);
            let pose = state.trunk_pose * poses0[k];
            let soft_ccd = match b.class {
                BodyClass::Leg => options.leg_soft_ccd as f32,
                _ => 0.0,
            };
            let h = physics.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(to_gpose(&pose))
                    .additional_mass_properties(mprops)
                    .soft_ccd_prediction(soft_ccd)
                    .can_sleep(false),
            );
            bodies.push(h);
            let (member, mut filter) = match b.class {
                BodyClass::Trunk => (G_TRUNK, G_GROUND | G_ARM),
                BodyClass::Leg => (G_LEG, G_GROUND | G_ARM),
                BodyClass::Arm => (G_ARM, G_GROUND | G_TRUNK | G_LEG),
            };
            // A limb's first link and the trunk are joint neighbours, whose contacts the
            // multibody joint disables; with the limb in its own multibody they are not
            // rapier neighbours any more, so the groups keep them apart.
            let on_mount = b.joint.is_some_and(|ji| mount_of(ji).is_some());
            if on_mount {
                filter &= !G_TRUNK;
            }
            for (ci, (c_link, c)) in b.collisions.iter().enumerate() {
                let foot = robot
                    .feet
                    .iter()
                    .position(|f| f.body == k && f.collision == ci);
                let (m, f, tag) = match foot {
                    Some(_) => (G_FOOT, G_GROUND, TAG_FOOT | (k as u128 + 1)),
                    None => (member, filter, k as u128 + 1),
                };
                let (shape, fix) =
                    collider_for(&c.shape).ok_or_else(|| crate::Error::InvalidArgument {
                        what: format!("collision shape of link '{}'", c_link),
                        message: "a mesh reached the simulator; SimRobot::new leaves meshes out \
                                  (see dropped_mesh_collisions)"
                            .into(),
                    })?;
                let builder = shape
                    .position(to_gpose(&(c.origin * fix)))
                    .density(0.0)
                    .friction(1.0)
                    .friction_combine_rule(CoefficientCombineRule::Multiply)
                    .collision_groups(InteractionGroups::new(m, f, InteractionTestMode::And))
                    .user_data(tag);
                let ch = physics.insert_collider(builder, Some(h));
                if let Some(fi) = foot {
                    foot_colliders[fi] = ch;
                }
            }
        }

        // Limb mounts: a small body at each limb's first joint frame, held to the trunk by a
        // fixed impulse joint (the root of the limb's multibody).
        let mut mount_bodies = Vec::with_capacity(mounts.len());
        for m in &mounts {
            let h = physics.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(to_gpose(&(state.trunk_pose * m.in_trunk)))
                    .additional_mass_properties(mass_properties(&mount_inertial()))
                    .can_sleep(false),
            );
            physics.insert_impulse_joint(
                bodies[0],
                h,
                FixedJointBuilder::new()
                    .local_frame1(to_gpose(&m.in_trunk))
                    .contacts_enabled(false)
                    .build(),
            );
            mount_bodies.push(h);
        }

        // Joints, parents before children.
        let mut joint_handles = vec![None; robot.dof()];
        let mut joint_parents = vec![RigidBodyHandle::invalid(); robot.dof()];
        for (k, b) in robot.bodies.iter().enumerate().skip(1) {
            let Some(ji) = b.joint else { continue };
            let j = &robot.joints[ji];
            let align = align_x_to(&j.axis);
            // On a mount the joint frame is the mount's own frame.
            let (parent, frame1) = match mount_of(ji) {
                Some(mi) => (mount_bodies[mi], align),
                None => (bodies[j.parent], j.origin * align),
            };
            joint_parents[ji] = parent;
            let (locked, axis) = if j.prismatic {
                (JointAxesMask::LOCKED_PRISMATIC_AXES, JointAxis::LinX)
            } else {
                (JointAxesMask::LOCKED_REVOLUTE_AXES, JointAxis::AngX)
            };
            let mut builder = GenericJointBuilder::new(locked)
                .local_frame1(to_gpose(&frame1))
                .local_frame2(to_gpose(&align))
                .contacts_enabled(false);
            if j.limits.lower.is_finite() && j.limits.upper.is_finite() {
                builder = builder.limits(axis, [j.limits.lower as f32, j.limits.upper as f32]);
            }
            let h = physics.insert_multibody_joint(parent, bodies[k], builder.build());
            match h {
                Some(h) => joint_handles[ji] = Some(h),
                None => {
                    return Err(crate::Error::InvalidModel {
                        model: robot.name.clone(),
                        message: format!("rapier refused the multibody joint '{}'", j.name),
                    });
                }
            }
        }
        // The trunk roots a multibody when a joint hangs on it directly; the mounts root the
        // others. The trunk's comes first (`World::trunk_twist` reads it).
        let trunk_in_multibody = robot
            .joints
            .iter()
            .enumerate()
            .any(|(k, j)| j.parent == 0 && mount_of(k).is_none());
        let mut roots: Vec<(RigidBodyHandle, Pose, Vec3)> = Vec::new();
        if trunk_in_multibody {
            roots.push((bodies[0], Pose::identity(), trunk_com));
        }
        roots.extend(
            mounts
                .iter()
                .zip(&mount_bodies)
                .map(|(m, &h)| (h, m.in_trunk, mount_inertial().com)),
        );
        let mut multibodies = Vec::with_capacity(roots.len());
        for (root, root_in_trunk, root_com) in roots {
            match physics.multibody_joints.rigid_body_link(root) {
                Some(l) => multibodies.push(Articulated {
                    index: l.multibody,
                    root,
                    root_in_trunk,
                    root_com,
                }),
                None => {
                    return Err(crate::Error::InvalidModel {
                        model: robot.name.clone(),
                        message: "the robot has no actuated joint; nothing to simulate".into(),
                    });
                }
            }
        }

        let mut dofs = Vec::with_capacity(robot.dof());
        for j in &robot.joints {
            let found = physics
                .multibody_joints
                .rigid_body_link(bodies[j.child])
                .and_then(|l| {
                    let mb = physics.multibody_joints.get_multibody(l.multibody)?;
                    let link = mb.link(l.id)?;
                    let assembly = link.assembly_id();
                    Some(JointDof {
                        multibody: l.multibody,
                        link: l.id,
                        assembly,
                        axis: if j.prismatic { 0 } else { 3 },
                        base_damping: *mb.damping().get(assembly)?,
                        limits: (j.limits.lower.is_finite() && j.limits.upper.is_finite())
                            .then_some([j.limits.lower as f32, j.limits.upper as f32]),
                    })
                });
            match found {
                Some(d) => dofs.push(d),
                None => {
                    return Err(crate::Error::InvalidModel {
                        model: robot.name.clone(),
                        message: format!(
                            "joint '{}' has no degree of freedom in rapier's multibody",
                            j.name
                        ),
                    });
                }
            }
        }

        let gains = joint_gains(&robot, &options, &params);

        let gravity_subtrees = if options.pd.arm_gravity_compensation {
            gravity_subtrees(&robot)
        } else {
            Vec::new()
        };
        let mut gravity_com = vec![None; robot.bodies.len()];
        for (_, below) in &gravity_subtrees {
            for &b in below {
                gravity_com[b] = Some(Vec3::zeros());
            }
        }
        let n = robot.dof();
        let mut world = World {
            q: vec![0.0; n],
            qd: vec![0.0; n],
            feedforward: vec![0.0; n],
            explicit: vec![0.0; n],
            implicit: vec![false; n],
            gravity_subtrees,
            gravity_com,
            robot,
            options,
            params,
            physics,
            bodies,
            ground,
            foot_colliders,
            multibodies,
            trunk_in_multibody,
            trunk_com,
            mounts: mount_bodies,
            joint_parents,
            dofs,
            gains,
            targets: state.q.clone(),
            tau: vec![0.0; state.q.len()],
            feet_memory: Vec::new(),
            readout: Readout::default(),
            reset_position: state.trunk_pose.translation.vector,
            steps: 0,
        };
        world.set_coordinates(state);
        world.read_joints();
        world.readout = world.read(&Disturbance::default(), None);
        world.feet_memory = world
            .readout
            .feet
            .iter()
            .map(|f| FootMemory {
                contact: f.clearance <= CONTACT_DISTANCE,
                ..Default::default()
            })
            .collect();
        Ok(world)
    }
}

/// rapier's mass properties of an inertial (given in the body frame).
pub fn mass_properties(i: &crate::kinematics::Inertial) -> MassProperties {
    MassProperties::with_inertia_matrix(to_gvec(&i.com), i.mass as f32, to_gmat(&i.inertia))
}

/// A rapier collider for a primitive and the pose correction to compose on the right of the
/// shape's origin: URDF cylinders and capsules lie along local z, rapier's cylinder along y.
/// `None` for an unresolved mesh (see [`crate::kinematics::RobotModel::with_resolved_meshes`])
/// and for a degenerate hull (points on one plane).
pub fn collider_for(shape: &Shape) -> Option<(ColliderBuilder, Pose)> {
    let id = Pose::identity();
    Some(match *shape {
        Shape::Box { size } => (
            ColliderBuilder::cuboid(
                size.x as f32 / 2.0,
                size.y as f32 / 2.0,
                size.z as f32 / 2.0,
            ),
            id,
        ),
        Shape::Sphere { radius } => (ColliderBuilder::ball(radius as f32), id),
        Shape::Capsule { radius, length } => (
            ColliderBuilder::capsule_z(length as f32 / 2.0, radius as f32),
            id,
        ),
        Shape::Cylinder { radius, length } => (
            ColliderBuilder::cylinder(length as f32 / 2.0, radius as f32),
            // Rx(+90°) takes y to z.
            crate::math::pose_from_xyz_rpy([0.0; 3], [std::f64::consts::FRAC_PI_2, 0.0, 0.0]),
        ),
        Shape::ConvexHull { ref points } => {
            let pts: Vec<_> = points.iter().map(to_gvec).collect();
            (ColliderBuilder::convex_hull(&pts)?, id)
        }
        Shape::Mesh { .. } => return None,
    })
}

/// A rotation taking the x axis to `axis` (the joint frame rapier's revolute DoF uses).
pub fn align_x_to(axis: &Vec3) -> Pose {
    let x = Vec3::x();
    let r = nalgebra::Rotation3::rotation_between(&x, axis).unwrap_or_else(|| {
        nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), std::f64::consts::PI)
    });
    Pose::from_parts(nalgebra::Translation3::identity(), r)
}
