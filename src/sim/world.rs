//! One rapier world holding one legged manipulator on flat ground: the [`World`] type, its
//! control step and its readout.
//!
//! Its concepts live beside it: building (`build.rs`), actuation (`actuation.rs`: the PD,
//! implicit or explicit, and the gravity feedforward), contacts (`contacts.rs`: groups, the foot
//! state machine, collision counts) and divergence (`divergence.rs`). Settings from the
//! prototype recorded in `shared/reference/rust-feasibility.md`: 1 solver iteration, 4 internal
//! PGS iterations, armature 0.01, contacts between jointed neighbours off.

use super::actuation::{JointDof, JointGains};
use super::articulation::Articulated;
use super::contacts::{FootMemory, advance_foot};
use super::convert::{from_gpose, from_gvec, to_gpose, to_gvec};
use super::divergence::{Divergence, check_readout};
use super::options::SimOptions;
use super::randomization::{Disturbance, EnvParams};
use super::robot::{BodyClass, SimRobot};
use super::state::{EnvState, FootReadout, Readout};
use crate::math::{Pose, Real, Vec3};
use rapier3d::prelude::*;
use std::sync::Arc;

/// One simulated robot in its own rapier world.
pub struct World {
    pub(super) robot: Arc<SimRobot>,
    pub(super) options: Arc<SimOptions>,
    pub(super) params: EnvParams,
    pub(super) physics: PhysicsWorld,
    pub(super) bodies: Vec<RigidBodyHandle>,
    pub(super) ground: ColliderHandle,
    pub(super) foot_colliders: Vec<ColliderHandle>,
    /// The multibodies (one, or one per limb: [`super::Articulation`]).
    pub(super) multibodies: Vec<Articulated>,
    /// Whether the trunk is a multibody's root (else a plain rigid body).
    pub(super) trunk_in_multibody: bool,
    /// The rapier trunk body's centre of mass in the trunk frame \[m\].
    pub(super) trunk_com: Vec3,
    /// The limbs' mount bodies (empty for one multibody).
    pub(super) mounts: Vec<RigidBodyHandle>,
    /// The body each joint's torque pair reacts on: its parent link, or the limb's mount.
    pub(super) joint_parents: Vec<RigidBodyHandle>,
    /// Each actuated joint's place in its multibody.
    pub(super) dofs: Vec<JointDof>,
    /// PD gains per joint.
    pub(super) gains: Vec<JointGains>,
    /// Gravity-compensated joints: `(joint, bodies it carries)` (empty when off).
    pub(super) gravity_subtrees: Vec<(usize, Vec<usize>)>,
    /// World centre of mass of each carried body this substep (`None`: not carried).
    pub(super) gravity_com: Vec<Option<Vec3>>,
    pub(super) targets: Vec<Real>,
    /// Torque applied on each joint in the last substep (PD + feedforward) [N·m or N].
    pub(super) tau: Vec<Real>,
    /// Joint positions and velocities after the last substep (scratch, refreshed each substep).
    pub(super) q: Vec<Real>,
    pub(super) qd: Vec<Real>,
    /// Gravity feedforward and explicitly applied torque of each joint this substep (scratch).
    pub(super) feedforward: Vec<Real>,
    pub(super) explicit: Vec<Real>,
    /// Whether the joint's PD runs as rapier's implicit spring-damper this substep.
    pub(super) implicit: Vec<bool>,
    pub(super) feet_memory: Vec<FootMemory>,
    pub(super) readout: Readout,
    pub(super) reset_position: Vec3,
    pub(super) steps: u64,
}

impl World {
    /// Writes the trunk state and the joint coordinates and velocities of `state` into the
    /// multibodies (and the trunk body, when it is no multibody's root).
    pub(super) fn set_coordinates(&mut self, state: &EnvState) {
        let w = state.trunk_ang_vel;
        let origin = state.trunk_pose.translation.vector;
        // The velocity of a point rigidly attached to the trunk.
        let at = |p: Vec3| state.trunk_lin_vel + w.cross(&(p - origin));
        if !self.trunk_in_multibody {
            let com = (state.trunk_pose * nalgebra::Point3::from(self.trunk_com)).coords;
            let rb = &mut self.physics.bodies[self.bodies[0]];
            rb.set_position(to_gpose(&state.trunk_pose), true);
            rb.set_linvel(to_gvec(&at(com)), true);
            rb.set_angvel(to_gvec(&w), true);
        }
        for a in &self.multibodies {
            let Some(mb) = self.physics.multibody_joints.get_multibody_mut(a.index) else {
                continue;
            };
            let mut disp = vec![0.0f32; mb.ndofs()];
            for (k, d) in self.dofs.iter().enumerate() {
                if d.multibody == a.index {
                    disp[d.assembly] = state.q[k] as f32;
                }
            }
            mb.apply_displacements(&disp);
            for i in 6..mb.ndofs() {
                mb.armature_mut()[i] = self.options.armature as f32;
            }
            // Root velocity: rapier's free joint takes the root COM's linear velocity.
            let com = state.trunk_pose * a.root_in_trunk * nalgebra::Point3::from(a.root_com);
            let v_com = at(com.coords);
            let mut vel = mb.generalized_velocity_mut();
            for i in 0..3 {
                vel[i] = v_com[i] as f32;
                vel[3 + i] = w[i] as f32;
            }
            for (k, d) in self.dofs.iter().enumerate() {
                if d.multibody == a.index {
                    vel[d.assembly] = state.qd[k] as f32;
                }
            }
        }
        for a in &self.multibodies {
            if let Some(mb) = self.physics.multibody_joints.get_multibody_mut(a.index) {
                mb.forward_kinematics(&self.physics.bodies, true);
                mb.update_rigid_bodies(&mut self.physics.bodies, true);
            }
        }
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

    /// Masses of every body as simulated (randomization applied) \[kg\], body order.
    pub fn body_masses(&self) -> Vec<Real> {
        self.robot
            .bodies
            .iter()
            .zip(&self.params.mass_scale)
            .map(|(b, s)| b.inertial.mass * s)
            .collect()
    }

    /// Masses of the arm bodies \[kg\] (the paper's critic observes them).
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

    /// Total mass \[kg\] and world centre of mass \[m\] of every body rapier simulates
    /// (limb mounts included): a check that the simulated bodies carry the model's mass where
    /// [`World::center_of_mass`] puts it.
    pub fn simulated_mass_and_com(&self) -> (Real, Vec3) {
        let (mut m, mut c) = (0.0, Vec3::zeros());
        for (_, rb) in self.physics.bodies.iter() {
            // rapier folds a body's mass properties in at the next step; a copy brought up to
            // date answers from the build on without touching the world.
            let mut rb = rb.clone();
            rb.recompute_mass_properties_from_colliders(&self.physics.colliders);
            let mi = rb.mass() as Real;
            m += mi;
            c += from_gvec(rb.center_of_mass()) * mi;
        }
        (m, c / m)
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

    /// The trunk's world twist `(ω, v at the trunk origin)`: from the multibody's generalized
    /// velocities when the trunk is its root (current after the last substep; rapier's
    /// rigid-body velocities of multibody links lag one substep behind), else from the trunk
    /// body's own velocity.
    fn trunk_twist(&self, trunk_pose: &Pose) -> (Vec3, Vec3) {
        let origin = trunk_pose.translation.vector;
        let com = (trunk_pose * nalgebra::Point3::from(self.trunk_com)).coords;
        if !self.trunk_in_multibody {
            // From the COM velocity and our own COM: rapier's cached world COM (which
            // `velocity_at_point` uses) is stale until the first step after a build.
            let rb = &self.physics.bodies[self.bodies[0]];
            let w = from_gvec(rb.angvel());
            return (w, from_gvec(rb.linvel()) + w.cross(&(origin - com)));
        }
        let Some(mb) = self
            .multibodies
            .first()
            .and_then(|a| self.physics.multibody_joints.get_multibody(a.index))
        else {
            return (Vec3::zeros(), Vec3::zeros());
        };
        let g = mb.generalized_velocity();
        let v_com = Vec3::new(g[0] as Real, g[1] as Real, g[2] as Real);
        let w = Vec3::new(g[3] as Real, g[4] as Real, g[5] as Real);
        let v = v_com + w.cross(&(origin - com));
        (w, v)
    }

    /// Reads the joint positions and velocities of the multibodies into `self.q`, `self.qd`.
    pub(super) fn read_joints(&mut self) {
        let mbs = &self.physics.multibody_joints;
        for (k, d) in self.dofs.iter().enumerate() {
            let Some(mb) = mbs.get_multibody(d.multibody) else {
                continue;
            };
            if let Some(link) = mb.link(d.link) {
                self.q[k] = link.joint.coords()[d.axis] as Real;
                self.qd[k] = mb.generalized_velocity()[d.assembly] as Real;
            }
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
        self.read_joints();
        for _ in 0..self.options.decimation {
            let mut feedforward = std::mem::take(&mut self.feedforward);
            self.gravity_feedforward(&mut feedforward);
            self.feedforward = feedforward;
            self.set_drive();
            for &h in self.bodies.iter().chain(&self.mounts) {
                let b = &mut self.physics.bodies[h];
                b.reset_forces(false);
                b.reset_torques(false);
            }
            self.apply_explicit_torques();
            self.apply_disturbance(disturbance);
            self.physics.step();
            self.add_foot_impulses(&mut impulse);
            self.read_joints();
            self.record_implicit_torques();
        }
        self.steps += 1;
        let readout = self.read(disturbance, Some(&impulse));
        check_readout(&readout, &self.options.explosion, &self.reset_position)?;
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

    pub(super) fn read(&mut self, disturbance: &Disturbance, impulse: Option<&[Real]>) -> Readout {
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
            let touching = self.foot_touching(fi);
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
                let s = advance_foot(mem, touching, cdt);
                if let Some(air) = s.touchdown {
                    out.touchdown_impulse = imp;
                    out.touchdown_air_time = air;
                }
                if touching {
                    out.slip_speed = (v.x * v.x + v.y * v.y).sqrt();
                }
                out.air_time = s.memory.air_time;
                out.contact_time = s.memory.contact_time;
                if let Some(slot) = self.feet_memory.get_mut(fi) {
                    *slot = s.memory;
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
}
