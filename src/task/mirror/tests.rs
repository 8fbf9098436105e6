//! The mirror maps' unit tests: involutions, joint signs, refused models and stances.

use super::*;
use crate::config::TrainConfig;
use crate::rl::VecEnv;
use crate::sim::{EnvState, WorldSnapshot};
use crate::task::observations::SENSOR_ITEMS;
use crate::task::planner::EeTrajectory;
use crate::task::state::EnvTask;
use crate::task::{LocoManip, LocoManipConfig};

/// The walk-first configuration's task (IK-prior arm actions, the soft lean item), without
/// randomisation, perturbations or sensor noise: a world and its mirror then follow the
/// same laws.
fn env_config() -> LocoManipConfig {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/unified_walk_first.toml"
    );
    let text = std::fs::read_to_string(path).unwrap();
    let mut e = TrainConfig::from_toml_str(&text, path, &[]).unwrap().env;
    e.sim.randomization.enabled = false;
    e.sim.perturbation.enabled = false;
    e.noise.enabled = false;
    e
}

fn apply64(p: &SignedPermutation, x: &[Real]) -> Vec<Real> {
    p.sources()
        .iter()
        .zip(p.signs())
        .map(|(&j, &s)| s as Real * x[j])
        .collect()
}

fn mirrored_state(s: &EnvState, joints: &SignedPermutation) -> EnvState {
    EnvState {
        trunk_pose: mirror_pose(&s.trunk_pose),
        trunk_lin_vel: mirror_point(&s.trunk_lin_vel),
        trunk_ang_vel: mirror_axial(&s.trunk_ang_vel),
        q: apply64(joints, &s.q),
        qd: apply64(joints, &s.qd),
    }
}

fn mirrored_task(t: &EnvTask, items: &ItemMirrors) -> EnvTask {
    let mut u = t.clone();
    u.command.vy = -t.command.vy;
    u.command.wz = -t.command.wz;
    u.trajectory = EeTrajectory::new(
        mirror_pose(&t.trajectory.init),
        mirror_pose(&t.trajectory.end),
        t.trajectory.duration,
    );
    u.ee_target = mirror_pose(&t.ee_target);
    u.q_ideal = apply64(&items.arm, &t.q_ideal);
    u.q_soft = apply64(&items.arm, &t.q_soft);
    u.q_prior = apply64(&items.arm, &t.q_prior);
    u.last_actions.current = apply64(&items.joints, &t.last_actions.current);
    u.last_actions.previous = apply64(&items.joints, &t.last_actions.previous);
    let sensors = items.layout(&SENSOR_ITEMS).unwrap();
    u.sensors = t.sensors.iter().map(|s| apply64(&sensors, s)).collect();
    let twist = SignedPermutation::concat(&[axial(), polar()]);
    u.soft_lean.copy_from_slice(&apply64(&twist, &t.soft_lean));
    u.arm_pending = t
        .arm_pending
        .iter()
        .map(|a| apply64(&items.arm, a))
        .collect();
    u
}

#[test]
fn aliengo_z1_mirror_pairs_the_legs_and_keeps_the_arm_on_its_plane() {
    let env = LocoManip::new(env_config(), 1).unwrap();
    let robot = env.sim.robot();
    let rm = RobotMirror::of(robot).unwrap();
    let name = |j: usize| robot.joints[j].name.as_str();
    for j in 0..robot.dof() {
        let (k, s) = (rm.joints.sources()[j], rm.joints.signs()[j]);
        let (nj, nk) = (name(j), name(k));
        let expected_sign =
            if nj.ends_with("_hip_joint") || ["joint1", "joint5", "joint6"].contains(&nj) {
                -1.0
            } else {
                1.0
            };
        assert_eq!(s, expected_sign, "{nj} ← {nk}");
        let side = |n: &str| {
            n.replacen("FL", "F?", 1)
                .replacen("FR", "F?", 1)
                .replacen("RL", "R?", 1)
                .replacen("RR", "R?", 1)
        };
        assert_eq!(side(nj), side(nk), "{nj} pairs with {nk}");
        if nj.starts_with("joint") {
            assert_eq!(nj, nk, "an arm joint on the plane maps onto itself");
        } else {
            assert_ne!(nj, nk, "a leg joint maps onto the other side's");
        }
    }
    assert_eq!(rm.feet, vec![1, 0, 3, 2], "FR ↔ FL, RR ↔ RL");
    let maps = env.mirror_maps().unwrap();
    maps.validate(
        env.spec().actor_obs,
        env.spec().critic_obs,
        env.spec().actions,
    )
    .unwrap();
    // Item by item, mirror ∘ mirror = identity.
    let items = ItemMirrors {
        arm: rm.restricted(&env.action_map.arm_joints, "arm").unwrap(),
        joints: rm.joints.clone(),
        robot: rm,
    };
    for it in env.actor_layout().iter().chain(env.critic_layout()) {
        assert!(items.item(it).unwrap().is_involution(), "{}", it.name);
    }
}

/// `robot` with every body's inertia averaged with its mirror partner's mirrored one (the
/// vendor Z1's links carry their centres of mass 0.5–11 mm off the plane, the trunk 3.5
/// mm): the model of which the mirror is exact, so that what remains is the simulator's.
fn symmetrized(robot: &SimRobot) -> SimRobot {
    let rm = RobotMirror::of(robot).unwrap();
    let poses = robot.body_poses(&vec![0.0; robot.dof()]);
    let m = nalgebra::Matrix3::from_diagonal(&Vec3::new(1.0, -1.0, 1.0));
    let mut out = robot.clone();
    for (b, body) in robot.bodies.iter().enumerate() {
        let pb = match body.joint {
            None => b,
            Some(j) => {
                let p = (0..robot.dof())
                    .position(|p| rm.joints.sources()[p] == j)
                    .unwrap();
                robot
                    .bodies
                    .iter()
                    .position(|x| x.joint == Some(p))
                    .unwrap()
            }
        };
        let (own, other) = (&body.inertial, &robot.bodies[pb].inertial);
        assert!((own.mass - other.mass).abs() < 1e-9, "{}", body.link);
        let com_w = poses[pb] * nalgebra::Point3::from(other.com);
        let com = poses[b].inverse() * nalgebra::Point3::from(mirror_point(&com_w.coords));
        let (rb, rp) = (poses[b].rotation.matrix(), poses[pb].rotation.matrix());
        let inertia = rb.transpose() * m * (rp * other.inertia * rp.transpose()) * m * rb;
        let i = &mut out.bodies[b].inertial;
        i.com = (own.com + com.coords) * 0.5;
        i.inertia = (own.inertia + inertia) * 0.5;
    }
    out
}

#[test]
fn an_unknown_observation_item_has_no_mirror_rule() {
    let env = LocoManip::new(env_config(), 1).unwrap();
    let mut layout = env.actor_layout().to_vec();
    layout.push(ObsItem {
        name: "gait_clock",
        dim: 2,
    });
    let e = mirror_maps(
        env.sim.robot(),
        &env.fs,
        &env.action_map,
        &layout,
        env.critic_layout(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("'gait_clock' has no mirror rule"), "{e}");
}

#[test]
fn an_asymmetric_nominal_stance_is_refused_by_name() {
    let env = LocoManip::new(env_config(), 1).unwrap();
    let mut map = env.action_map.clone();
    map.q_nominal[0] = 0.1; // FR hip only
    let e = mirror_maps(
        env.sim.robot(),
        &env.fs,
        &map,
        env.actor_layout(),
        env.critic_layout(),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("nominal stance is not its own mirror") && e.contains("hip"),
        "{e}"
    );
}

/// From a world and its mirror image, with mirrored actions, the simulator and the task
/// stay each other's mirror: 50 control steps (1 s) of the full task (PD, contacts, the IK
/// prior, FS, the soft term, latency) give observations within the tolerance below.
#[test]
fn a_mirrored_env_observes_the_mirror_of_its_twin_for_50_steps() {
    let robot = symmetrized(&crate::sim::SimRobot::aliengo_z1());
    let fs = ArmFeasibility::aliengo_z1();
    let mut env = LocoManip::with_robot(env_config(), 2, robot, fs).unwrap();
    env.reset(7).unwrap();
    let maps = env.mirror_maps().unwrap();
    let rm = RobotMirror::of(env.sim.robot()).unwrap();
    let items = ItemMirrors {
        arm: rm.restricted(&env.action_map.arm_joints, "arm").unwrap(),
        joints: rm.joints.clone(),
        robot: rm,
    };
    // Env 0 from a pose with some sideways tilt and twist, so nothing is symmetric in
    // itself; env 1 its mirror. Commands and targets held for the test.
    let mut snaps = env.sim.snapshot();
    let mut s = snaps[0].state.clone();
    s.trunk_ang_vel = Vec3::new(0.3, -0.2, 0.4);
    s.trunk_lin_vel = Vec3::new(0.2, 0.3, 0.0);
    for (j, q) in s.q.iter_mut().enumerate() {
        *q += 0.05 * ((j as Real) * 0.7).sin();
    }
    snaps[0].state = s.clone();
    snaps[1] = WorldSnapshot {
        state: mirrored_state(&s, &items.joints),
        ..snaps[0].clone()
    };
    env.sim.restore(&snaps).unwrap();
    env.set_command(
        0,
        crate::task::VelocityCommand {
            vx: 0.4,
            vy: 0.3,
            wz: 0.5,
        },
        100.0,
    );
    let goal = Pose::from_parts(
        nalgebra::Translation3::new(0.55, 0.2, 0.45),
        nalgebra::Rotation3::from_euler_angles(0.3, 0.2, 0.4),
    );
    env.set_ee_goal(0, goal, 2.0, 100.0);
    env.tasks[1] = mirrored_task(&env.tasks[0], &items);
    let mut obs = env.observations().unwrap();
    let (da, dc, na) = (
        env.spec().actor_obs,
        env.spec().critic_obs,
        env.spec().actions,
    );
    let mut worst: Vec<(Real, &str, usize)> = Vec::new();
    for step in 0..=50 {
        for (rows, width, map, layout) in [
            (&obs.actor, da, &maps.actor, env.actor_layout()),
            (&obs.critic, dc, &maps.critic, env.critic_layout()),
        ] {
            let want = map.apply(&rows[..width]);
            let got = &rows[width..2 * width];
            let mut start = 0;
            for it in layout {
                for i in start..start + it.dim {
                    // Absolute for small values, relative for large (torque rates).
                    let err =
                        (got[i] - want[i]).abs() as Real / (1.0 + 0.01 * want[i].abs() as Real);
                    worst.push((err, it.name, step));
                }
                start += it.dim;
            }
        }
        if step == 50 {
            break;
        }
        let a0: Vec<NnReal> = (0..na)
            .map(|j| 0.4 * ((step as NnReal) * 0.3 + j as NnReal).sin())
            .collect();
        let mut actions = a0.clone();
        actions.extend(maps.actions.apply(&a0));
        let out = env.step(&actions).unwrap();
        assert!(
            out.terminated.iter().chain(&out.truncated).all(|e| !e),
            "an episode ended at step {step}"
        );
        obs = out.obs;
    }
    // The first step is exact but for rounding; after it, the contact solver's order
    // (rapier resolves the feet in an order the mirror does not reverse) makes the twins
    // drift apart: slowly in the configuration, faster in the velocities, and at contact
    // events in the torques, their rates and the per-foot contact items, which are
    // bounded only on the first step.
    let configuration = [
        "command",
        "roll_pitch",
        "joint_pos",
        "ee_pose_body",
        "last_action",
        "desired_arm_q",
        "ik_status",
        "action_history",
        "foot_position",
        "arm_jacobian",
    ];
    let velocity = [
        "joint_vel",
        "trunk_lin_vel",
        "trunk_ang_vel",
        "ee_lin_vel",
        "ee_ang_vel",
        "planned_ee_twist",
        // The soft term's gradient, a derivative of the configuration.
        "soft_lean",
    ];
    for &(err, item, step) in &worst {
        let bound = if step <= 1 {
            1e-4
        } else if configuration.contains(&item) {
            1e-2
        } else if velocity.contains(&item) {
            1.0
        } else {
            continue;
        };
        assert!(
            err < bound,
            "observation item '{item}' left the mirror by {err:.2e} at step {step} (bound \
             {bound:.0e})"
        );
    }
}
