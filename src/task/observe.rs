//! Writing the observations of Table I from the simulator readout and the task state: the
//! actor's (sensor noise, latency) and the critic's (exact, privileged), item by item through
//! [`ObsWriter`] in the layouts of [`super::observations`].

use super::config::LocoManipConfig;
use super::env::LocoManip;
use super::observations::{ObsItem, ObsWriter, SENSOR_ITEMS, item_range, layout_dim};
use super::state::EnvTask;
use crate::error::Result;
use crate::kinematics::{ArmFeasibility, so3};
use crate::math::{NnReal, Pose, Real, Vec3};
use crate::rl::Observations;
use crate::sim::{BatchSim, Readout};
use rand::Rng;
use rayon::prelude::*;

/// The optional observation item: the soft feasibility term's trunk gradient.
pub(super) const SOFT_LEAN: ObsItem = ObsItem {
    name: "soft_lean",
    dim: 6,
};

/// A pose as `(x, y, z, log R)`: translation \[m\], then the rotation vector \[rad\].
pub(super) fn pose6(p: &Pose) -> [Real; 6] {
    let t = p.translation.vector;
    let w = so3::log(&p.rotation);
    [t.x, t.y, t.z, w.x, w.y, w.z]
}

fn gauss<R: Rng + ?Sized>(rng: &mut R, sigma: Real) -> Real {
    if sigma > 0.0 {
        // Box–Muller.
        let u1: Real = 1.0 - rng.random::<Real>();
        let u2: Real = rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos() * sigma
    } else {
        0.0
    }
}

fn body(r: &Readout, v: &Vec3) -> Vec3 {
    r.trunk_pose.rotation.inverse() * v
}

/// The command item: `(v_x, v_y, ω_z)` and the planned EE pose in the body frame.
fn command_item(r: &Readout, t: &EnvTask) -> Vec<Real> {
    let target_body = r.trunk_pose.inverse() * t.ee_target;
    let mut command = vec![t.command.vx, t.command.vy, t.command.wz];
    command.extend(pose6(&target_body));
    command
}

/// The actor's observation of one env: draws the sensor noise and advances the latency buffer
/// (call once per control step).
pub(super) fn actor_one(
    cfg: &LocoManipConfig,
    layout: &[ObsItem],
    r: &Readout,
    t: &mut EnvTask,
    q_nom: &[Real],
) -> Result<Vec<NnReal>> {
    let command = command_item(r, t);
    // Sensors with noise, then latency.
    let nz = &cfg.noise;
    let on = nz.enabled;
    let mut s = Vec::with_capacity(layout_dim(&SENSOR_ITEMS));
    let rng = &mut t.rng;
    let mut noisy = |x: Real, sigma: Real| if on { x + gauss(rng, sigma) } else { x };
    s.push(noisy(r.roll, nz.roll_pitch));
    s.push(noisy(r.pitch, nz.roll_pitch));
    for (q, q0) in r.q.iter().zip(q_nom) {
        s.push(noisy(q - q0, nz.joint_pos));
    }
    for qd in &r.qd {
        s.push(noisy(*qd, nz.joint_vel));
    }
    for v in r.trunk_lin_vel_body.iter() {
        s.push(noisy(*v, nz.lin_vel));
    }
    for w in r.trunk_ang_vel_body.iter() {
        s.push(noisy(*w, nz.ang_vel));
    }
    for x in pose6(&r.ee_pose_body) {
        s.push(noisy(x, nz.ee_pose));
    }
    if t.sensors.is_empty() {
        for _ in 0..=t.latency {
            t.sensors.push_back(s.clone());
        }
    } else {
        t.sensors.push_back(s);
    }
    while t.sensors.len() > t.latency + 1 {
        t.sensors.pop_front();
    }
    let delayed = t.sensors.front().cloned().unwrap_or_default();

    let mut actor = Vec::with_capacity(layout_dim(layout));
    let mut w = ObsWriter::new(layout, &mut actor);
    w.push("command", &command)?;
    let mut k = 0;
    for item in &SENSOR_ITEMS {
        // The layout's size of the item (the joint items follow the robot's joint count).
        let dim = item_range(layout, item.name).map_or(item.dim, |r| r.len());
        w.push(item.name, &delayed[k..k + dim])?;
        k += dim;
    }
    w.push("last_action", &t.last_actions.current)?;
    if layout.contains(&SOFT_LEAN) {
        w.push(SOFT_LEAN.name, &t.soft_lean)?;
    }
    w.finish()?;
    Ok(actor)
}

/// The critic's (exact, privileged) observation of one env; reads only.
#[allow(clippy::too_many_arguments)]
pub(super) fn critic_one(
    layout: &[ObsItem],
    r: &Readout,
    sim: &BatchSim,
    i: usize,
    t: &EnvTask,
    arm: &[usize],
    q_nom: &[Real],
    fs: &ArmFeasibility,
) -> Result<Vec<NnReal>> {
    let trunk_inv = r.trunk_pose.inverse();
    let mut critic = Vec::with_capacity(layout_dim(layout));
    let mut w = ObsWriter::new(layout, &mut critic);
    w.push("command", &command_item(r, t))?;
    let mut joints = Vec::with_capacity(72);
    joints.extend(r.q.iter().zip(q_nom).map(|(q, q0)| q - q0));
    joints.extend(&r.qd);
    joints.extend(&r.tau);
    joints.extend(&r.tau_dot);
    w.push("joint_states", &joints)?;
    let tw = t.trajectory.body_twist(t.trajectory_t);
    w.push("planned_ee_twist", tw.as_slice())?;
    w.push("desired_arm_q", &t.q_ideal)?;
    w.push("ik_status", &[if t.feasible { 1.0 } else { 0.0 }])?;
    w.push("trunk_lin_vel", r.trunk_lin_vel_body.as_slice())?;
    w.push("trunk_ang_vel", r.trunk_ang_vel_body.as_slice())?;
    let mut hist = t.last_actions.current.clone();
    hist.extend(&t.last_actions.previous);
    w.push("action_history", &hist)?;
    w.push(
        "foot_clearance",
        &r.feet.iter().map(|f| f.clearance).collect::<Vec<_>>(),
    )?;
    w.push(
        "foot_period",
        &r.feet
            .iter()
            .map(|f| f.air_time - f.contact_time)
            .collect::<Vec<_>>(),
    )?;
    let mut feet = Vec::with_capacity(12);
    for f in &r.feet {
        let p = trunk_inv * nalgebra::Point3::from(f.position);
        feet.extend(p.coords.iter());
    }
    w.push("foot_position", &feet)?;
    w.push(
        "foot_slip",
        &r.feet.iter().map(|f| f.slip_speed).collect::<Vec<_>>(),
    )?;
    w.push(
        "foot_touchdown_impulse",
        &r.feet
            .iter()
            .map(|f| f.touchdown_impulse)
            .collect::<Vec<_>>(),
    )?;
    let d = &r.disturbance;
    let mut td = body(r, &d.trunk_force).as_slice().to_vec();
    td.extend(body(r, &d.trunk_torque).iter());
    w.push("trunk_disturbance", &td)?;
    w.push("ee_pose_body", &pose6(&r.ee_pose_body))?;
    w.push("ee_lin_vel", body(r, &r.ee_lin_vel).as_slice())?;
    w.push("ee_ang_vel", body(r, &r.ee_ang_vel).as_slice())?;
    let mut ed = body(r, &d.ee_force).as_slice().to_vec();
    ed.extend(body(r, &d.ee_torque).iter());
    w.push("ee_disturbance", &ed)?;
    w.push("arm_link_masses", &sim.world(i).arm_link_masses())?;
    let q_arm: Vec<Real> = arm.iter().map(|&j| r.q[j]).collect();
    let jac = fs.chain().space_jacobian(&q_arm)?;
    let mut jv = Vec::with_capacity(6 * q_arm.len());
    for row in 0..6 {
        for col in 0..q_arm.len() {
            jv.push(jac[(row, col)]);
        }
    }
    w.push("arm_jacobian", &jv)?;
    if layout.contains(&SOFT_LEAN) {
        w.push(SOFT_LEAN.name, &t.soft_lean)?;
    }
    w.finish()?;
    Ok(critic)
}

impl LocoManip {
    /// Writes the observations of every env.
    pub(super) fn observe(&mut self) -> Result<Observations> {
        let n = self.spec.num_envs;
        let sim = &self.sim;
        let (cfg, arm, q_nom, fs) = (&self.cfg, &self.arm, &self.action_map.q_nominal, &self.fs);
        let (al, cl) = (&self.actor_layout, &self.critic_layout);
        let rows: Vec<Result<(Vec<NnReal>, Vec<NnReal>)>> = self
            .tasks
            .par_iter_mut()
            .enumerate()
            .map(|(i, t)| {
                let r = sim.readout(i);
                let actor = actor_one(cfg, al, r, t, q_nom)?;
                Ok((actor, critic_one(cl, r, sim, i, t, arm, q_nom, fs)?))
            })
            .collect();
        let mut obs = Observations {
            actor: Vec::with_capacity(n * self.spec.actor_obs),
            critic: Vec::with_capacity(n * self.spec.critic_obs),
        };
        for r in rows {
            let (a, c) = r?;
            obs.actor.extend(a);
            obs.critic.extend(c);
        }
        // The prior of the next action, from what the actor just observed (where asked).
        self.update_actor_prior(&obs)?;
        Ok(obs)
    }
}
