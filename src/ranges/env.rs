//! The ranges of the loco-manipulation env's section (`env.*`): episode, actions, rewards,
//! planner, commands and their curricula, noise, soft feasibility, the simulator.

use super::{Checker, Interval};
use crate::math::Real;

pub(super) fn to_reals(v: &[crate::math::NnReal]) -> Vec<Real> {
    v.iter().map(|x| *x as Real).collect()
}

pub(super) fn check_env(e: &crate::task::LocoManipConfig, c: &mut Checker) {
    use Interval as I;
    c.real("env.episode_length_s", e.episode_length_s, I::POSITIVE);
    c.real("env.action_scale", e.action_scale, I::POSITIVE);
    c.real("env.arm_action_scale", e.arm_action_scale, I::POSITIVE);
    c.real("env.action_clip", e.action_clip, I::POSITIVE);
    c.int(
        "env.arm_action_delay",
        e.arm_action_delay as u64,
        I::closed(0.0, 100.0),
    );
    c.ints("env.latency_steps", &e.latency_steps, I::closed(0.0, 100.0));
    c.require(e.latency_steps[0] <= e.latency_steps[1], || {
        format!(
            "env.latency_steps = {:?}: the low end exceeds the high end",
            e.latency_steps
        )
    });

    let s = &e.soft_feasibility;
    c.real("env.soft_feasibility.weight", s.weight, I::FINITE);
    c.real(
        "env.soft_feasibility.gamma",
        s.gamma,
        I::open_closed(0.0, 1.0),
    );
    let o = &s.options;
    c.real("env.soft_feasibility.options.sigma", o.sigma, I::POSITIVE);
    c.real("env.soft_feasibility.options.kappa", o.kappa, I::POSITIVE);
    c.reals(
        "env.soft_feasibility.options.weights",
        &o.weights,
        I::NON_NEGATIVE,
    );
    c.int(
        "env.soft_feasibility.options.max_iterations",
        o.max_iterations as u64,
        I::at_least(1.0),
    );
    c.real("env.soft_feasibility.options.delta", o.delta, I::POSITIVE);

    let cm = &e.commands;
    c.real_pair("env.commands.vx", cm.vx, I::FINITE);
    c.real_pair("env.commands.vy", cm.vy, I::FINITE);
    c.real_pair("env.commands.wz", cm.wz, I::FINITE);
    c.real("env.commands.resample_s", cm.resample_s, I::POSITIVE);
    c.real(
        "env.commands.zero_probability",
        cm.zero_probability,
        I::UNIT,
    );
    let cc = &cm.curriculum;
    c.int(
        "env.commands.curriculum.start_iteration",
        cc.start_iteration as u64,
        I::NON_NEGATIVE,
    );
    c.int(
        "env.commands.curriculum.end_iteration",
        cc.end_iteration as u64,
        I::NON_NEGATIVE,
    );
    c.require(cc.end_iteration >= cc.start_iteration, || {
        format!(
            "env.commands.curriculum.end_iteration = {} is before start_iteration = {}",
            cc.end_iteration, cc.start_iteration
        )
    });
    c.real_pair("env.commands.curriculum.vx", cc.vx, I::FINITE);
    c.real_pair("env.commands.curriculum.vy", cc.vy, I::FINITE);
    c.real_pair("env.commands.curriculum.wz", cc.wz, I::FINITE);
    if let Some(p) = cc.zero_probability {
        c.real("env.commands.curriculum.zero_probability", p, I::UNIT);
    }
    let g = &cm.gated;
    c.real(
        "env.commands.gated.threshold",
        g.threshold,
        I::open_closed(0.0, 1.0),
    );
    c.real("env.commands.gated.step", g.step, I::open_closed(0.0, 1.0));
    c.int(
        "env.commands.gated.min_episodes",
        g.min_episodes as u64,
        I::at_least(1.0),
    );
    c.int(
        "env.commands.gated.start_iteration",
        g.start_iteration as u64,
        I::NON_NEGATIVE,
    );
    c.real_pair("env.commands.gated.vx", g.vx, I::FINITE);
    c.real_pair("env.commands.gated.vy", g.vy, I::FINITE);
    c.real_pair("env.commands.gated.wz", g.wz, I::FINITE);
    c.require(!(g.enabled && cc.enabled), || {
        "env.commands.gated and env.commands.curriculum are both enabled: the ranges follow one \
         curriculum, gated on performance or scheduled by iteration"
            .to_string()
    });

    let pl = &e.planner;
    c.real("env.planner.radius", pl.radius, I::POSITIVE);
    c.real("env.planner.min_height", pl.min_height, I::FINITE);
    c.real(
        "env.planner.path_clearance",
        pl.path_clearance,
        I::NON_NEGATIVE,
    );
    c.real_pair("env.planner.duration_s", pl.duration_s, I::POSITIVE);
    c.real_pair("env.planner.hold_s", pl.hold_s, I::NON_NEGATIVE);
    c.int(
        "env.planner.curriculum_iterations",
        pl.curriculum_iterations as u64,
        I::NON_NEGATIVE,
    );
    c.real(
        "env.planner.curriculum_start",
        pl.curriculum_start,
        I::open_closed(0.0, 1.0),
    );

    let n = &e.noise;
    for (name, v) in [
        ("roll_pitch", n.roll_pitch),
        ("joint_pos", n.joint_pos),
        ("joint_vel", n.joint_vel),
        ("lin_vel", n.lin_vel),
        ("ang_vel", n.ang_vel),
        ("ee_pose", n.ee_pose),
    ] {
        c.real(&format!("env.noise.{name}"), v, I::NON_NEGATIVE);
    }

    for (name, w) in &e.rewards.weights {
        c.real(&format!("env.rewards.weights.{name}"), *w, I::FINITE);
    }
    let rp = &e.rewards.params;
    for (name, v) in [
        ("lin_vel_sigma", rp.lin_vel_sigma),
        ("ang_vel_sigma", rp.ang_vel_sigma),
        ("pose_sigma", rp.pose_sigma),
        ("pose_position_sigma", rp.pose_position_sigma),
        ("pose_rotation_sigma", rp.pose_rotation_sigma),
        ("pose_position_fine_sigma", rp.pose_position_fine_sigma),
        ("clearance_target", rp.clearance_target),
    ] {
        c.real(&format!("env.rewards.params.{name}"), v, I::POSITIVE);
    }
    c.real(
        "env.rewards.params.kinematics_floor",
        rp.kinematics_floor,
        I::UNIT,
    );
    c.real(
        "env.rewards.params.air_time_target",
        rp.air_time_target,
        I::NON_NEGATIVE,
    );
    c.real(
        "env.rewards.params.soft_limit",
        rp.soft_limit,
        I::open_closed(0.0, 1.0),
    );
    let b = &e.rewards.blend;
    c.real("env.rewards.blend.from", b.from, I::NON_NEGATIVE);
    c.real("env.rewards.blend.to", b.to, I::NON_NEGATIVE);
    for (name, to) in &b.to_by_term {
        c.real(
            &format!("env.rewards.blend.to_by_term.{name}"),
            *to,
            I::NON_NEGATIVE,
        );
    }
    c.int(
        "env.rewards.blend.start_iteration",
        b.start_iteration as u64,
        I::NON_NEGATIVE,
    );
    c.int(
        "env.rewards.blend.end_iteration",
        b.end_iteration as u64,
        I::NON_NEGATIVE,
    );
    c.require(b.end_iteration >= b.start_iteration, || {
        format!(
            "env.rewards.blend: end_iteration = {} is before start_iteration = {}",
            b.end_iteration, b.start_iteration
        )
    });

    let te = &e.termination;
    let pi = std::f64::consts::PI;
    c.real(
        "env.termination.max_roll",
        te.max_roll,
        I::open_closed(0.0, pi),
    );
    c.real(
        "env.termination.max_pitch",
        te.max_pitch,
        I::open_closed(0.0, pi),
    );
    c.real("env.termination.min_height", te.min_height, I::FINITE);

    let b = &e.sim;
    c.int("env.sim.num_envs", b.num_envs as u64, I::at_least(1.0));
    c.int("env.sim.seed", b.seed, I::NON_NEGATIVE);
    c.real("env.sim.drop_height", b.drop_height, I::NON_NEGATIVE);
    if let Some(q) = &b.nominal_q {
        c.reals("env.sim.nominal_q", q, I::FINITE);
    }
    b.sim.check(c, "env.sim.sim");
    let d = &b.randomization;
    c.real_pair(
        "env.sim.randomization.trunk_mass_scale",
        d.trunk_mass_scale.into(),
        I::POSITIVE,
    );
    c.real_pair(
        "env.sim.randomization.leg_mass_scale",
        d.leg_mass_scale.into(),
        I::POSITIVE,
    );
    c.real_pair(
        "env.sim.randomization.arm_mass_scale",
        d.arm_mass_scale.into(),
        I::POSITIVE,
    );
    c.real_pair(
        "env.sim.randomization.friction",
        d.friction.into(),
        I::NON_NEGATIVE,
    );
    c.real_pair(
        "env.sim.randomization.motor_strength",
        d.motor_strength.into(),
        I::POSITIVE,
    );
    let pe = &b.perturbation;
    c.real(
        "env.sim.perturbation.push_interval_s",
        pe.push_interval_s,
        I::POSITIVE,
    );
    c.real_pair(
        "env.sim.perturbation.wrench_interval_s",
        pe.wrench_interval_s.into(),
        I::POSITIVE,
    );
    for (name, v) in [
        ("push_max_dv", pe.push_max_dv),
        ("ee_force_max", pe.ee_force_max),
        ("ee_torque_max", pe.ee_torque_max),
        ("trunk_force_max", pe.trunk_force_max),
        ("trunk_torque_max", pe.trunk_torque_max),
    ] {
        c.real(&format!("env.sim.perturbation.{name}"), v, I::NON_NEGATIVE);
    }
    let rn = &b.reset_noise;
    for (name, v) in [
        ("joint_pos", rn.joint_pos),
        ("joint_vel", rn.joint_vel),
        ("yaw", rn.yaw),
        ("xy", rn.xy),
        ("lin_vel", rn.lin_vel),
        ("ang_vel", rn.ang_vel),
    ] {
        c.real(&format!("env.sim.reset_noise.{name}"), v, I::NON_NEGATIVE);
    }
}

/// The `[robot]` section: the mount, the stance height and angles, the gains, its shape
/// ([`crate::task::RobotConfig::validate_shape`]: one of its three forms), and no stance or gains
/// in `env.sim` beside a URDF robot (whose own come from the section).
pub(super) fn check_robot(cfg: &crate::config::TrainConfig, c: &mut Checker) {
    use Interval as I;
    let r = &cfg.robot;
    if !r.is_builtin() {
        let pd = crate::sim::PdOptions::default();
        let sim = &cfg.env.sim;
        for (field, set, instead) in [
            (
                "env.sim.nominal_q",
                sim.nominal_q.is_some(),
                "robot.stance or robot.trunk_height",
            ),
            (
                "env.sim.sim.pd.leg",
                sim.sim.pd.leg != pd.leg,
                "robot.gains.leg",
            ),
            (
                "env.sim.sim.pd.arm",
                sim.sim.pd.arm != pd.arm,
                "robot.gains.arm",
            ),
        ] {
            c.require(!set, || {
                format!(
                    "{field} set beside a robot read from URDF files: its stance and gains come \
                     from the [robot] section; use {instead}"
                )
            });
        }
    }
    use std::f64::consts::PI;
    c.reals("robot.mount_xyz", &r.mount_xyz, I::closed(-2.0, 2.0));
    c.reals("robot.mount_rpy", &r.mount_rpy, I::closed(-PI, PI));
    if let Some(h) = r.trunk_height {
        c.real("robot.trunk_height", h, I::open_closed(0.0, 2.0));
    }
    for (name, &q) in &r.stance {
        c.real(&format!("robot.stance.{name}"), q, I::FINITE);
    }
    for (group, g) in [("leg", &r.gains.leg), ("arm", &r.gains.arm)] {
        if let Some(g) = g {
            c.real(&format!("robot.gains.{group}.kp"), g.kp, I::NON_NEGATIVE);
            c.real(&format!("robot.gains.{group}.kd"), g.kd, I::NON_NEGATIVE);
        }
    }
    // The values are the ranges above; the section's form is checked here.
    let shape = r.validate_shape();
    c.require(shape.is_ok(), || {
        shape.err().map(|e| e.to_string()).unwrap_or_default()
    });
}
