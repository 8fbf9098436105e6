//! Actuation: the PD law of each joint ([`JointGains`]), the per-substep choice between rapier's
//! implicit spring-damper and an explicit torque ([`Drive`]), the joint-limit rows, and the arm's
//! gravity feedforward.
//!
//! Explicit torques are applied as an equal and opposite pair on child and parent — the
//! limb's mount for a limb's first joint, so both bodies are in the joint's multibody (it
//! projects the pair through `Jᵀ`, so it is exactly `τ` on the DoF).

use super::convert::{from_gpose, to_gvec};
use super::options::{PdIntegration, SimOptions};
use super::randomization::EnvParams;
use super::robot::SimRobot;
use super::world::World;
use crate::math::{Real, Vec3};
use rapier3d::prelude::*;

/// Where one actuated joint lives in its multibody.
#[derive(Clone, Copy, Debug)]
pub(super) struct JointDof {
    /// The multibody holding the joint.
    pub(super) multibody: MultibodyIndex,
    /// Multibody link id of the joint's child body.
    pub(super) link: usize,
    /// Index of the DoF in the multibody's generalized coordinates.
    pub(super) assembly: usize,
    /// The free axis in rapier's 6-D joint layout (0 = `LinX`, 3 = `AngX`).
    pub(super) axis: usize,
    /// rapier's own passive damping on the DoF (0.1 on angular DoFs).
    pub(super) base_damping: f32,
    /// Position limits `[lower, upper]`, where the model has finite ones.
    pub(super) limits: Option<[f32; 2]>,
}

/// PD law of one joint, motor strength folded in: `τ = clamp(Kp (q* − q) − Kd q̇ + τ_ff, ±τ_max)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointGains {
    /// Proportional gain \[N·m/rad or N/m\].
    pub kp: Real,
    /// Derivative gain \[N·m·s/rad or N·s/m\].
    pub kd: Real,
    /// Torque (force) limit \[N·m or N\].
    pub tau_max: Real,
}

/// How one joint's PD is applied in a substep (see [`PdIntegration`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drive {
    /// The PD runs as rapier's implicit spring-damper (inside the step).
    pub implicit: bool,
    /// The torque applied explicitly \[N·m or N\]: the feedforward alone when implicit, else
    /// the whole PD law clamped to `±τ_max`.
    pub explicit: Real,
}

impl JointGains {
    /// The unclamped PD law `Kp (q* − q) − Kd q̇ + τ_ff`.
    pub fn pd(&self, target: Real, q: Real, qd: Real, feedforward: Real) -> Real {
        self.kp * (target - q) - self.kd * qd + feedforward
    }

    /// Implicit when `implicit_mode` is on and the PD law stays inside the torque limit (an
    /// implicit spring cannot saturate); explicit and clamped otherwise.
    pub fn choose(
        &self,
        implicit_mode: bool,
        target: Real,
        q: Real,
        qd: Real,
        feedforward: Real,
    ) -> Drive {
        let t = self.pd(target, q, qd, feedforward);
        let implicit = implicit_mode && t.abs() < self.tau_max;
        Drive {
            implicit,
            explicit: if implicit {
                feedforward
            } else {
                t.clamp(-self.tau_max, self.tau_max)
            },
        }
    }
}

/// Each joint's gains: the per-joint override or the arm/leg default, times the motor
/// strength `params.motor_strength`; `τ_max` = effort × `effort_scale` × strength.
pub(super) fn joint_gains(
    robot: &SimRobot,
    options: &SimOptions,
    params: &EnvParams,
) -> Vec<JointGains> {
    robot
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
        .collect()
}

impl World {
    /// Chooses, per joint, how this substep's PD is applied (see [`PdIntegration`]) from the
    /// current `q`, `q̇` and feedforward, and writes rapier's joint springs and dampings.
    pub(super) fn set_drive(&mut self) {
        let implicit_mode = self.options.pd.integration == PdIntegration::Implicit;
        for k in 0..self.q.len() {
            let drive = self.gains[k].choose(
                implicit_mode,
                self.targets[k],
                self.q[k],
                self.qd[k],
                self.feedforward[k],
            );
            self.implicit[k] = drive.implicit;
            self.explicit[k] = drive.explicit;
            self.tau[k] = self.explicit[k];
        }
        let mbs = &mut self.physics.multibody_joints;
        // rapier's limit row only pushes while the step starts past a limit (its impulse
        // bounds are [0, 0] inside), yet costs a mass-matrix solve every step; so the row is
        // kept only where it can act: same dynamics, far fewer solves. With rapier substeps
        // (`solver_iterations > 1`) the rows are counted once per step but re-evaluated at
        // every substep, so there they all stay.
        let toggle_limits = self.options.solver_iterations == 1;
        for (k, d) in self.dofs.iter().enumerate() {
            let Some(mb) = mbs.get_multibody_mut(d.multibody) else {
                continue;
            };
            if let (Some([lo, hi]), Some(link)) = (d.limits, mb.link_mut(d.link)) {
                let mask = JointAxesMask::from_bits_truncate(1 << d.axis);
                let on = !toggle_limits || {
                    let x = link.joint.coords()[d.axis];
                    x < lo || x > hi
                };
                link.joint.data.limit_axes.set(mask, on);
            }
            if !implicit_mode {
                continue;
            }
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

    /// Applies this substep's explicit torques: `τ_k` about joint `k`'s world axis on its child
    /// and `−τ_k` on its parent (a force pair along the axis for a prismatic joint).
    pub(super) fn apply_explicit_torques(&mut self) {
        let robot = self.robot.clone();
        for (k, j) in robot.joints.iter().enumerate() {
            let (ph, ch) = (self.joint_parents[k], self.bodies[j.child]);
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
    }

    /// After a substep: the torque the implicit joints received, `Kp (q* − q⁺) − Kd q̇⁺ + τ_ff`
    /// (backward Euler evaluates the spring-damper at the end of rapier's last substep).
    pub(super) fn record_implicit_torques(&mut self) {
        for k in 0..self.q.len() {
            if self.implicit[k] {
                self.tau[k] =
                    self.gains[k].pd(self.targets[k], self.q[k], self.qd[k], self.feedforward[k]);
            }
        }
    }

    /// The torques that hold the gravity-compensated joints' subtrees against gravity in the
    /// current poses (zero elsewhere): `τ_k = −a_kᵀ Σ_b (c_b − p_k) × m_b g` for a revolute
    /// joint with world axis `a_k` at `p_k`, bodies `b` below it with model masses `m_b` and
    /// world centres of mass `c_b`; `−a_kᵀ Σ_b m_b g` for a prismatic one.
    pub(super) fn gravity_feedforward(&mut self, out: &mut [Real]) {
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
}

/// For every arm joint, the bodies whose pose it moves (its child and everything below).
pub(super) fn gravity_subtrees(robot: &SimRobot) -> Vec<(usize, Vec<usize>)> {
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
