//! One rapier world holding one legged manipulator on flat ground.
//!
//! The robot is a reduced-coordinate multibody (floating trunk, one revolute/prismatic DoF per
//! actuated joint) driven by an explicit PD torque each substep, applied as an equal and
//! opposite torque pair on child and parent (the multibody projects it through `Jᵀ`, so it is
//! exactly `τ` on the DoF). Settings from the prototype recorded in
//! `shared/reference/rust-feasibility.md`: 1 solver iteration, 4 internal PGS iterations,
//! armature 0.01, contacts between jointed neighbours off.

use super::convert::{from_gpose, from_gvec, to_gmat, to_gpose, to_gvec};
use super::options::{PdIntegration, SimOptions};
use super::randomization::{Disturbance, EnvParams};
use super::robot::{BodyClass, SimRobot};
use super::state::{CollisionCounts, EnvState, FootReadout, Readout};
use crate::kinematics::Shape;
use crate::math::{Pose, Real, Vec3};
use rapier3d::prelude::*;
use std::sync::Arc;

/// Collision group bits.
const G_GROUND: Group = Group::GROUP_1;
const G_TRUNK: Group = Group::GROUP_2;
const G_LEG: Group = Group::GROUP_3;
const G_ARM: Group = Group::GROUP_4;
const G_FOOT: Group = Group::GROUP_5;

/// Collider tag stored in `user_data`: `body + 1` in the low bits, then the flags.
const TAG_FOOT: u128 = 1 << 64;
const TAG_GROUND: u128 = 1 << 65;

/// Why a world was declared diverged.
#[derive(Clone, Debug, PartialEq)]
pub enum Divergence {
    /// A state entry is NaN or infinite.
    NonFinite(&'static str),
    /// A speed or distance passed its [`super::ExplosionLimits`] bound.
    Limit {
        /// What passed its bound.
        what: &'static str,
        /// The value.
        value: Real,
        /// The bound.
        limit: Real,
    },
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Divergence::NonFinite(w) => write!(f, "non-finite {w}"),
            Divergence::Limit { what, value, limit } => {
                write!(f, "{what} = {value:.3} exceeds {limit}")
            }
        }
    }
}

/// Per-foot bookkeeping across control steps.
#[derive(Clone, Copy, Debug, Default)]
struct FootMemory {
    contact: bool,
    air_time: Real,
    contact_time: Real,
}

/// Where one actuated joint lives in the multibody.
#[derive(Clone, Copy, Debug)]
struct JointDof {
    /// Multibody link id of the joint's child body.
    link: usize,
    /// Index of the DoF in the multibody's generalized coordinates.
    assembly: usize,
    /// The free axis in rapier's 6-D joint layout (0 = `LinX`, 3 = `AngX`).
    axis: usize,
    /// rapier's own passive damping on the DoF (0.1 on angular DoFs).
    base_damping: f32,
    /// Position limits `[lower, upper]`, where the model has finite ones.
    limits: Option<[f32; 2]>,
}

/// PD law of one joint, motor strength folded in: `τ = clamp(Kp (q* − q) − Kd q̇ + τ_ff, ±τ_max)`.
#[derive(Clone, Copy, Debug)]
struct JointGains {
    kp: Real,
    kd: Real,
    tau_max: Real,
}

/// One simulated robot in its own rapier world.
pub struct World {
    robot: Arc<SimRobot>,
    options: Arc<SimOptions>,
    params: EnvParams,
    physics: PhysicsWorld,
    bodies: Vec<RigidBodyHandle>,
    ground: ColliderHandle,
    foot_colliders: Vec<ColliderHandle>,
    multibody: MultibodyIndex,
    /// Each actuated joint's place in the multibody.
    dofs: Vec<JointDof>,
    /// PD gains per joint.
    gains: Vec<JointGains>,
    /// Gravity-compensated joints: `(joint, bodies it carries)` (empty when off).
    gravity_subtrees: Vec<(usize, Vec<usize>)>,
    /// World centre of mass of each carried body this substep (`None`: not carried).
    gravity_com: Vec<Option<Vec3>>,
    targets: Vec<Real>,
    /// Torque applied on each joint in the last substep (PD + feedforward) [N·m or N].
    tau: Vec<Real>,
    /// Joint positions and velocities after the last substep (scratch, refreshed each substep).
    q: Vec<Real>,
    qd: Vec<Real>,
    /// Gravity feedforward and explicitly applied torque of each joint this substep (scratch).
    feedforward: Vec<Real>,
    explicit: Vec<Real>,
    /// Whether the joint's PD runs as rapier's implicit spring-damper this substep.
    implicit: Vec<bool>,
    feet_memory: Vec<FootMemory>,
    readout: Readout,
    reset_position: Vec3,
    steps: u64,
}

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
        let mut bodies = Vec::with_capacity(robot.bodies.len());
        let mut foot_colliders = vec![ColliderHandle::invalid(); robot.feet.len()];
        for (k, b) in robot.bodies.iter().enumerate() {
            let s = params.mass_scale[k];
            let i = &b.inertial;
            let mprops = MassProperties::with_inertia_matrix(
                to_gvec(&i.com),
                (i.mass * s) as f32,
                to_gmat(&(i.inertia * s)),
            );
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
            let (member, filter) = match b.class {
                BodyClass::Trunk => (G_TRUNK, G_GROUND | G_ARM),
                BodyClass::Leg => (G_LEG, G_GROUND | G_ARM),
                BodyClass::Arm => (G_ARM, G_GROUND | G_TRUNK | G_LEG),
            };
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

        // Joints, parents before children.
        let mut joint_handles = vec![None; robot.dof()];
        for (k, b) in robot.bodies.iter().enumerate().skip(1) {
            let Some(ji) = b.joint else { continue };
            let j = &robot.joints[ji];
            let align = align_x_to(&j.axis);
            let frame1 = j.origin * align;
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
            let h = physics.insert_multibody_joint(bodies[j.parent], bodies[k], builder.build());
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
        let multibody = match physics.multibody_joints.rigid_body_link(bodies[0]) {
            Some(l) => l.multibody,
            None => {
                return Err(crate::Error::InvalidModel {
                    model: robot.name.clone(),
                    message: "the robot has no actuated joint; nothing to simulate".into(),
                });
            }
        };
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

        let gains = robot
            .joints
            .iter()
            .map(|j| {
                let g = options
                    .pd
                    .overrides
                    .get(&j.name)
                    .copied()
                    .unwrap_or(if j.is_arm {
                        options.pd.arm
                    } else {
                        options.pd.leg
                    });
                let m = params.motor_strength;
                JointGains {
                    kp: g.kp * m,
                    kd: g.kd * m,
                    tau_max: j.effort * options.pd.effort_scale * m,
                }
            })
            .collect();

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
            multibody,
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
                contact: f.clearance <= 1e-3,
                ..Default::default()
            })
            .collect();
        Ok(world)
    }

    /// Writes joint coordinates and velocities of `state` into the multibody.
    fn set_coordinates(&mut self, state: &EnvState) {
        let robot = self.robot.clone();
        let Some(mb) = self
            .physics
            .multibody_joints
            .get_multibody_mut(self.multibody)
        else {
            return;
        };
        let mut disp = vec![0.0f32; mb.ndofs()];
        for (k, d) in self.dofs.iter().enumerate() {
            disp[d.assembly] = state.q[k] as f32;
        }
        mb.apply_displacements(&disp);
        for i in 6..mb.ndofs() {
            mb.armature_mut()[i] = self.options.armature as f32;
        }
        // Root velocity: rapier's free joint takes the COM's linear velocity.
        let com = state.trunk_pose * nalgebra::Point3::from(robot.bodies[0].inertial.com);
        let v_com = state.trunk_lin_vel
            + state
                .trunk_ang_vel
                .cross(&(com.coords - state.trunk_pose.translation.vector));
        {
            let mut vel = mb.generalized_velocity_mut();
            for a in 0..3 {
                vel[a] = v_com[a] as f32;
                vel[3 + a] = state.trunk_ang_vel[a] as f32;
            }
        }
        {
            let mut vel = mb.generalized_velocity_mut();
            for (k, d) in self.dofs.iter().enumerate() {
                vel[d.assembly] = state.qd[k] as f32;
            }
        }
        mb.forward_kinematics(&self.physics.bodies, true);
        mb.update_rigid_bodies(&mut self.physics.bodies, true);
    }

    /// The robot description.
    pub fn robot(&self) -> &SimRobot {
        &self.robot
    }

    /// The parameters this world was built with.
    pub fn params(&self) -> &EnvParams {
        &self.params
    }

    /// The readout of the last control step (or of the build).
    pub fn readout(&self) -> &Readout {
        &self.readout
    }

    /// Control steps since the build.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The current PD targets.
    pub fn targets(&self) -> &[Real] {
        &self.targets
    }

    /// The pose of a simulated body's frame (rapier's own), by body index.
    pub fn body_pose(&self, body: usize) -> Pose {
        from_gpose(self.physics.bodies[self.bodies[body]].position())
    }

    /// Masses of every body as simulated (randomization applied) [kg], body order.
    pub fn body_masses(&self) -> Vec<Real> {
        self.robot
            .bodies
            .iter()
            .zip(&self.params.mass_scale)
            .map(|(b, s)| b.inertial.mass * s)
            .collect()
    }

    /// Masses of the arm bodies [kg] (the paper's critic observes them).
    pub fn arm_link_masses(&self) -> Vec<Real> {
        let m = self.body_masses();
        self.robot
            .bodies
            .iter()
            .zip(m)
            .filter(|(b, _)| b.class == BodyClass::Arm)
            .map(|(_, m)| m)
            .collect()
    }

    /// Centre of mass of the whole robot, world frame \[m\], and its velocity \[m/s\].
    pub fn center_of_mass(&self) -> (Vec3, Vec3) {
        let (mut m, mut c, mut v) = (0.0, Vec3::zeros(), Vec3::zeros());
        for ((b, &h), mi) in self
            .robot
            .bodies
            .iter()
            .zip(&self.bodies)
            .zip(self.body_masses())
        {
            let rb = &self.physics.bodies[h];
            let ci = from_gpose(rb.position()) * nalgebra::Point3::from(b.inertial.com);
            m += mi;
            c += ci.coords * mi;
            v += from_gvec(rb.velocity_at_point(to_gvec(&ci.coords))) * mi;
        }
        (c / m, v / m)
    }

    /// Rapier's own EE twist: the angular velocity of the EE body and the velocity of the EE
    /// frame origin, world frame (a check on the kinematic twist of the readout).
    pub fn ee_twist_rapier(&self) -> (Vec3, Vec3) {
        let rb = &self.physics.bodies[self.bodies[self.robot.ee_body]];
        let p = self.ee_pose_rapier().translation.vector;
        (
            from_gvec(rb.angvel()),
            from_gvec(rb.velocity_at_point(to_gvec(&p))),
        )
    }

    /// Rapier's pose of the end-effector link frame (body pose × fixed offset).
    pub fn ee_pose_rapier(&self) -> Pose {
        self.body_pose(self.robot.ee_body) * self.robot.ee_offset
    }

    /// The current state (trunk, joints), e.g. to rebuild an identical world later.
    pub fn state(&self) -> EnvState {
        let r = &self.readout;
        EnvState {
            trunk_pose: r.trunk_pose,
            trunk_lin_vel: r.trunk_lin_vel,
            trunk_ang_vel: r.trunk_ang_vel,
            q: r.q.clone(),
            qd: r.qd.clone(),
        }
    }

    /// The trunk's world twist from the multibody's generalized velocities (current after the
    /// last substep; rapier's rigid-body velocities lag one substep behind): `(ω, v at the trunk
    /// origin)`.
    fn trunk_twist(&self, trunk_pose: &Pose) -> (Vec3, Vec3) {
        let Some(mb) = self.physics.multibody_joints.get_multibody(self.multibody) else {
            return (Vec3::zeros(), Vec3::zeros());
        };
        let g = mb.generalized_velocity();
        let v_com = Vec3::new(g[0] as Real, g[1] as Real, g[2] as Real);
        let w = Vec3::new(g[3] as Real, g[4] as Real, g[5] as Real);
        let com = trunk_pose * nalgebra::Point3::from(self.robot.bodies[0].inertial.com);
        let v = v_com + w.cross(&(trunk_pose.translation.vector - com.coords));
        (w, v)
    }

    /// Reads the joint positions and velocities of the multibody into `self.q`, `self.qd`.
    fn read_joints(&mut self) {
        let Some(mb) = self.physics.multibody_joints.get_multibody(self.multibody) else {
            return;
        };
        let vel = mb.generalized_velocity();
        for (k, d) in self.dofs.iter().enumerate() {
            if let Some(link) = mb.link(d.link) {
                self.q[k] = link.joint.coords()[d.axis] as Real;
                self.qd[k] = vel[d.assembly] as Real;
            }
        }
    }

    /// Chooses, per joint, how this substep's PD is applied (see [`PdIntegration`]) from the
    /// current `q`, `q̇` and feedforward, and writes rapier's joint springs and dampings.
    fn set_drive(&mut self) {
        let implicit_mode = self.options.pd.integration == PdIntegration::Implicit;
        for k in 0..self.q.len() {
            let g = self.gains[k];
            let t = g.kp * (self.targets[k] - self.q[k]) - g.kd * self.qd[k] + self.feedforward[k];
            self.implicit[k] = implicit_mode && t.abs() < g.tau_max;
            self.explicit[k] = if self.implicit[k] {
                self.feedforward[k]
            } else {
                t.clamp(-g.tau_max, g.tau_max)
            };
            self.tau[k] = self.explicit[k];
        }
        let Some(mb) = self
            .physics
            .multibody_joints
            .get_multibody_mut(self.multibody)
        else {
            return;
        };
        // rapier's limit row only pushes while the step starts past a limit (its impulse
        // bounds are [0, 0] inside), yet costs a mass-matrix solve every step; so the row is
        // kept only where it can act: same dynamics, far fewer solves. With rapier substeps
        // (`solver_iterations > 1`) the rows are counted once per step but re-evaluated at
        // every substep, so there they all stay.
        let toggle_limits = self.options.solver_iterations == 1;
        for d in self.dofs.iter().filter(|_| toggle_limits) {
            let (Some([lo, hi]), Some(link)) = (d.limits, mb.link_mut(d.link)) else {
                continue;
            };
            let x = link.joint.coords()[d.axis];
            let mask = JointAxesMask::from_bits_truncate(1 << d.axis);
            link.joint.data.limit_axes.set(mask, x < lo || x > hi);
        }
        if !toggle_limits {
            for d in self.dofs.iter().filter(|d| d.limits.is_some()) {
                if let Some(link) = mb.link_mut(d.link) {
                    let mask = JointAxesMask::from_bits_truncate(1 << d.axis);
                    link.joint.data.limit_axes.insert(mask);
                }
            }
        }
        if !implicit_mode {
            return;
        }
        for (k, d) in self.dofs.iter().enumerate() {
            let g = self.gains[k];
            let (kp, kd) = if self.implicit[k] {
                (g.kp as f32, g.kd as f32)
            } else {
                (0.0, 0.0)
            };
            mb.damping_mut()[d.assembly] = d.base_damping + kd;
            if let Some(link) = mb.link_mut(d.link) {
                link.joint.set_spring(d.axis, kp, self.targets[k] as f32);
            }
        }
    }

    /// After a substep: the torque the implicit joints received, `Kp (q* − q⁺) − Kd q̇⁺ + τ_ff`
    /// (backward Euler evaluates the spring-damper at the end of rapier's last substep).
    fn record_implicit_torques(&mut self) {
        for k in 0..self.q.len() {
            if self.implicit[k] {
                let g = self.gains[k];
                self.tau[k] =
                    g.kp * (self.targets[k] - self.q[k]) - g.kd * self.qd[k] + self.feedforward[k];
            }
        }
    }

    /// The torques that hold the gravity-compensated joints' subtrees against gravity in the
    /// current poses (zero elsewhere): `τ_k = −a_kᵀ Σ_b (c_b − p_k) × m_b g` for a revolute
    /// joint with world axis `a_k` at `p_k`, bodies `b` below it with model masses `m_b` and
    /// world centres of mass `c_b`; `−a_kᵀ Σ_b m_b g` for a prismatic one.
    fn gravity_feedforward(&mut self, out: &mut [Real]) {
        out.iter_mut().for_each(|t| *t = 0.0);
        let g = Vec3::new(0.0, 0.0, -self.options.gravity);
        // World centres of mass of the carried bodies, each computed once.
        for (b, c) in self.gravity_com.iter_mut().enumerate() {
            if let Some(c) = c {
                let pose = from_gpose(self.physics.bodies[self.bodies[b]].position());
                *c = (pose * nalgebra::Point3::from(self.robot.bodies[b].inertial.com)).coords;
            }
        }
        for (k, below) in &self.gravity_subtrees {
            let j = &self.robot.joints[*k];
            let child = from_gpose(self.physics.bodies[self.bodies[j.child]].position());
            let axis = child.rotation * j.axis;
            let p = child.translation.vector;
            let mut load = Vec3::zeros();
            for &b in below {
                let c = self.gravity_com[b].unwrap_or(p);
                let w = g * self.robot.bodies[b].inertial.mass;
                load += if j.prismatic { w } else { (c - p).cross(&w) };
            }
            out[*k] = -axis.dot(&load);
        }
    }

    /// Advances one control step (`decimation` substeps) toward PD `targets` under
    /// `disturbance`; returns the readout, or why the world diverged (its state is then
    /// unusable and the caller resets it).
    pub fn step(
        &mut self,
        targets: &[Real],
        disturbance: &Disturbance,
    ) -> std::result::Result<&Readout, Divergence> {
        if targets.iter().any(|t| !t.is_finite()) {
            return Err(Divergence::NonFinite("PD target"));
        }
        if !disturbance.is_finite() {
            return Err(Divergence::NonFinite("disturbance"));
        }
        self.targets.clear();
        self.targets.extend_from_slice(targets);
        let nfeet = self.robot.feet.len();
        let mut impulse = vec![0.0; nfeet];
        let robot = self.robot.clone();
        self.read_joints();
        for _ in 0..self.options.decimation {
            let mut feedforward = std::mem::take(&mut self.feedforward);
            self.gravity_feedforward(&mut feedforward);
            self.feedforward = feedforward;
            self.set_drive();
            for &h in &self.bodies {
                let b = &mut self.physics.bodies[h];
                b.reset_forces(false);
                b.reset_torques(false);
            }
            for (k, j) in robot.joints.iter().enumerate() {
                let (ph, ch) = (self.bodies[j.parent], self.bodies[j.child]);
                let child = &self.physics.bodies[ch];
                let axis_w = *child.rotation() * to_gvec(&j.axis);
                let tau = self.explicit[k] as f32;
                if j.prismatic {
                    let at = child.position().translation;
                    self.physics.bodies[ch].add_force_at_point(axis_w * tau, at, false);
                    self.physics.bodies[ph].add_force_at_point(-axis_w * tau, at, false);
                } else {
                    self.physics.bodies[ch].add_torque(axis_w * tau, false);
                    self.physics.bodies[ph].add_torque(-axis_w * tau, false);
                }
            }
            self.apply_disturbance(disturbance);
            self.physics.step();
            for (fi, &c) in self.foot_colliders.iter().enumerate() {
                if let Some(pair) = self.physics.narrow_phase.contact_pair(self.ground, c) {
                    for m in pair.manifolds() {
                        for p in &m.points {
                            impulse[fi] += p.data.impulse as Real;
                        }
                    }
                }
            }
            self.read_joints();
            self.record_implicit_torques();
        }
        self.steps += 1;
        let readout = self.read(disturbance, Some(&impulse));
        self.check(&readout)?;
        self.readout = readout;
        Ok(&self.readout)
    }

    fn apply_disturbance(&mut self, d: &Disturbance) {
        if *d == Disturbance::default() {
            return;
        }
        let trunk = self.bodies[0];
        let origin = self.physics.bodies[trunk].position().translation;
        let b = &mut self.physics.bodies[trunk];
        b.add_force_at_point(to_gvec(&d.trunk_force), origin, false);
        b.add_torque(to_gvec(&d.trunk_torque), false);
        let ee = self.ee_pose_rapier().translation.vector;
        let b = &mut self.physics.bodies[self.bodies[self.robot.ee_body]];
        b.add_force_at_point(to_gvec(&d.ee_force), to_gvec(&ee), false);
        b.add_torque(to_gvec(&d.ee_torque), false);
    }

    fn read(&mut self, disturbance: &Disturbance, impulse: Option<&[Real]>) -> Readout {
        let cdt = self.options.control_dt();
        // `self.q`, `self.qd` are current: the last substep (or the build) read them.
        let robot = self.robot.clone();
        let (q, qd) = (self.q.clone(), self.qd.clone());
        let trunk_rb = &self.physics.bodies[self.bodies[0]];
        let trunk_pose = from_gpose(trunk_rb.position());
        let (trunk_ang_vel, trunk_lin_vel) = self.trunk_twist(&trunk_pose);
        let twists = robot.body_twists(&trunk_pose, (trunk_ang_vel, trunk_lin_vel), &q, &qd);
        let rt = trunk_pose.rotation.inverse();
        let projected_gravity = rt * Vec3::new(0.0, 0.0, -1.0);
        let (roll, pitch, _) = trunk_pose.rotation.euler_angles();

        let prev = &self.readout;
        let first = impulse.is_none();
        let qdd = if first {
            vec![0.0; q.len()]
        } else {
            qd.iter()
                .zip(&prev.qd)
                .map(|(a, b)| (a - b) / cdt)
                .collect()
        };
        let tau_dot = if first {
            vec![0.0; q.len()]
        } else {
            self.tau
                .iter()
                .zip(&prev.tau)
                .map(|(a, b)| (a - b) / cdt)
                .collect()
        };

        let qc: Vec<Real> = robot.ee_chain_joints.iter().map(|&k| q[k]).collect();
        let ee_pose_body = robot.ee_chain.forward_unchecked(&qc);
        let ee_pose = trunk_pose * ee_pose_body;
        // EE twist from the same tree propagation as every body: the EE body's twist moved
        // to the EE frame origin, v = v_body + ω × (p_ee − o_body).
        let (ee_ang_vel, v_body) = twists[robot.ee_body];
        let o_body = (ee_pose * robot.ee_offset.inverse()).translation.vector;
        let ee_lin_vel = v_body + ee_ang_vel.cross(&(ee_pose.translation.vector - o_body));

        let mut feet = Vec::with_capacity(robot.feet.len());
        for (fi, f) in robot.feet.iter().enumerate() {
            let rb = &self.physics.bodies[self.bodies[f.body]];
            let body_pose = from_gpose(rb.position());
            let centre = body_pose * nalgebra::Point3::from(f.center);
            let (wb, vb) = twists[f.body];
            let v = vb + wb.cross(&(centre.coords - body_pose.translation.vector));
            let mut touching = false;
            if let Some(pair) = self
                .physics
                .narrow_phase
                .contact_pair(self.ground, self.foot_colliders[fi])
            {
                touching = pair.manifolds().iter().any(|m| {
                    m.points
                        .iter()
                        .any(|p| p.dist <= 1e-3 || p.data.impulse > 0.0)
                });
            }
            let imp = impulse.map(|i| i[fi]).unwrap_or(0.0);
            let mem = self.feet_memory.get(fi).copied().unwrap_or_default();
            let mut out = FootReadout {
                contact: touching,
                normal_force: imp / cdt,
                position: centre.coords,
                clearance: centre.z - f.radius,
                ..Default::default()
            };
            if !first {
                let mut m = mem;
                if touching {
                    if !mem.contact {
                        out.touchdown_impulse = imp;
                        out.touchdown_air_time = mem.air_time + cdt;
                        m.contact_time = 0.0;
                    }
                    m.contact_time += cdt;
                    m.air_time = 0.0;
                    out.slip_speed = (v.x * v.x + v.y * v.y).sqrt();
                } else {
                    m.air_time += cdt;
                    m.contact_time = 0.0;
                }
                m.contact = touching;
                out.air_time = m.air_time;
                out.contact_time = m.contact_time;
                if let Some(slot) = self.feet_memory.get_mut(fi) {
                    *slot = m;
                }
            }
            feet.push(out);
        }

        Readout {
            trunk_pose,
            trunk_lin_vel,
            trunk_ang_vel,
            trunk_lin_vel_body: rt * trunk_lin_vel,
            trunk_ang_vel_body: rt * trunk_ang_vel,
            projected_gravity,
            roll,
            pitch,
            q,
            qd,
            qdd,
            tau: self.tau.clone(),
            tau_dot,
            ee_pose,
            ee_pose_body,
            ee_lin_vel,
            ee_ang_vel,
            feet,
            collisions: self.collisions(),
            disturbance: *disturbance,
        }
    }

    fn collisions(&self) -> CollisionCounts {
        let depth = self.options.collision_depth as f32;
        let class = |c: ColliderHandle| -> Option<(bool, bool, BodyClass)> {
            let tag = self.physics.colliders.get(c)?.user_data;
            if tag & TAG_GROUND != 0 {
                return Some((true, false, BodyClass::Trunk));
            }
            let body = (tag & 0xffff_ffff) as usize;
            let cls = self.robot.bodies.get(body.checked_sub(1)?)?.class;
            Some((false, tag & TAG_FOOT != 0, cls))
        };
        let mut counts = CollisionCounts::default();
        for pair in self.physics.narrow_phase.contact_pairs() {
            let n: u32 = pair
                .manifolds()
                .iter()
                .map(|m| {
                    m.points
                        .iter()
                        .filter(|p| p.dist < -depth || p.data.impulse > 0.0)
                        .count() as u32
                })
                .sum();
            if n == 0 {
                continue;
            }
            let (Some(a), Some(b)) = (class(pair.collider1), class(pair.collider2)) else {
                continue;
            };
            let (ground_a, foot_a, ca) = a;
            let (ground_b, foot_b, cb) = b;
            if foot_a || foot_b {
                continue;
            }
            if ground_a || ground_b {
                let other = if ground_a { cb } else { ca };
                if other == BodyClass::Trunk {
                    counts.trunk_ground += n;
                } else {
                    counts.link_ground += n;
                }
            } else if ca == BodyClass::Arm || cb == BodyClass::Arm {
                counts.arm_body += n;
            }
        }
        counts
    }

    fn check(&self, r: &Readout) -> std::result::Result<(), Divergence> {
        let finite = |v: &[Real]| v.iter().all(|x| x.is_finite());
        if !r.trunk_pose.to_homogeneous().iter().all(|x| x.is_finite()) {
            return Err(Divergence::NonFinite("trunk pose"));
        }
        if !finite(r.trunk_lin_vel.as_slice()) || !finite(r.trunk_ang_vel.as_slice()) {
            return Err(Divergence::NonFinite("trunk velocity"));
        }
        if !finite(&r.q) || !finite(&r.qd) {
            return Err(Divergence::NonFinite("joint state"));
        }
        if !finite(&r.tau) {
            return Err(Divergence::NonFinite("joint torque"));
        }
        let lim = &self.options.explosion;
        let checks = [
            (
                "trunk linear speed",
                r.trunk_lin_vel.norm(),
                lim.max_linear_speed,
            ),
            (
                "trunk angular speed",
                r.trunk_ang_vel.norm(),
                lim.max_angular_speed,
            ),
            (
                "joint speed",
                r.qd.iter().fold(0.0, |m: Real, x| m.max(x.abs())),
                lim.max_joint_speed,
            ),
            (
                "trunk distance from its reset position",
                (r.trunk_pose.translation.vector - self.reset_position).norm(),
                lim.max_distance,
            ),
        ];
        for (what, value, limit) in checks {
            if value > limit {
                return Err(Divergence::Limit { what, value, limit });
            }
        }
        Ok(())
    }
}

/// A rapier collider for a primitive and the pose correction to compose on the right of the
/// shape's origin: URDF cylinders and capsules lie along local z, rapier's cylinder along y.
/// `None` for a mesh, which the simulator does not load.
fn collider_for(shape: &Shape) -> Option<(ColliderBuilder, Pose)> {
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
        Shape::Mesh { .. } => return None,
    })
}

/// A rotation taking the x axis to `axis` (the joint frame rapier's revolute DoF uses).
fn align_x_to(axis: &Vec3) -> Pose {
    let x = Vec3::x();
    let r = nalgebra::Rotation3::rotation_between(&x, axis).unwrap_or_else(|| {
        nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), std::f64::consts::PI)
    });
    Pose::from_parts(nalgebra::Translation3::identity(), r)
}

/// For every arm joint, the bodies whose pose it moves (its child and everything below).
fn gravity_subtrees(robot: &SimRobot) -> Vec<(usize, Vec<usize>)> {
    // The joints above body `b`, walking parent links up to the trunk.
    let above = |b: usize| {
        let mut joints = Vec::new();
        let mut body = b;
        while let Some(j) = robot.bodies[body].joint {
            joints.push(j);
            body = robot.joints[j].parent;
            if joints.len() > robot.joints.len() {
                break;
            }
        }
        joints
    };
    robot
        .joints
        .iter()
        .enumerate()
        .filter(|(_, j)| j.is_arm)
        .map(|(k, _)| {
            let below = (0..robot.bodies.len())
                .filter(|&b| above(b).contains(&k))
                .collect();
            (k, below)
        })
        .collect()
}
