//! The left–right mirror of the loco-manipulation task, derived from the robot model: the
//! reflection `M = diag(1, −1, 1)` through the trunk's x–z plane.
//!
//! Under `M` a position or linear velocity `p` becomes `M p` (y negated), an angular quantity
//! (angular velocity, rotation vector, torque) `ω` becomes `−M ω` (x and z negated: it is a
//! pseudovector), a pose `T` becomes `M T M`. A revolute joint `k` whose axis is `a_k` at its
//! world position `p_k` (zero configuration) is mirrored by the joint `j` at `M p_k` whose axis
//! is `±(−M a_k)`: its angle is `q_j' = s q_k` with `s = a_j · (−M a_k)` — so joints about x or
//! z (hip abduction, arm yaw and roll) are negated and joints about y (thigh, calf, arm pitch)
//! kept, FL ↔ FR and RL ↔ RR, an arm on the plane onto itself. The feet pair by position the
//! same way. [`mirror_maps`] builds the actor's, the critic's and the action's maps item by item
//! from these ([`crate::rl::symmetry`]).

use super::actuation::ActionMapSpec;
use super::observations::ObsItem;
use crate::error::{Error, Result};
use crate::kinematics::ArmFeasibility;
use crate::math::{NnReal, Pose, Real, Vec3};
use crate::rl::{MirrorMaps, SignedPermutation};
use crate::sim::SimRobot;

/// How far a mirrored joint or foot may sit from its partner \[m\] (vendor URDFs round their
/// offsets to 0.1 mm).
const POSITION_TOLERANCE: Real = 2e-3;

/// `M p`.
pub fn mirror_point(p: &Vec3) -> Vec3 {
    Vec3::new(p.x, -p.y, p.z)
}

/// `−M ω`.
pub fn mirror_axial(w: &Vec3) -> Vec3 {
    Vec3::new(-w.x, w.y, -w.z)
}

/// `M T M`.
pub fn mirror_pose(t: &Pose) -> Pose {
    let m = nalgebra::Matrix3::from_diagonal(&Vec3::new(1.0, -1.0, 1.0));
    Pose::from_parts(
        nalgebra::Translation3::from(mirror_point(&t.translation.vector)),
        nalgebra::Rotation3::from_matrix_unchecked(m * t.rotation.matrix() * m),
    )
}

fn signs(s: &[NnReal]) -> SignedPermutation {
    permutation((0..s.len()).collect(), s.to_vec())
}

/// `(x, y, z)` of a position or linear velocity.
fn polar() -> SignedPermutation {
    signs(&[1.0, -1.0, 1.0])
}

/// `(x, y, z)` of an angular velocity, rotation vector or torque.
fn axial() -> SignedPermutation {
    signs(&[-1.0, 1.0, -1.0])
}

/// The mirror of the robot's actuated joints (joint order) and of its feet (foot order).
#[derive(Clone, Debug, PartialEq)]
pub struct RobotMirror {
    /// `q' = joints · q`.
    pub joints: SignedPermutation,
    /// Foot `i` of the mirror is foot `feet[i]` of the original.
    pub feet: Vec<usize>,
}

fn not_symmetric(robot: &SimRobot, message: String) -> Error {
    Error::InvalidModel {
        model: robot.name.clone(),
        message: format!("no left–right mirror (ppo.symmetry): {message}"),
    }
}

impl RobotMirror {
    /// Pairs the joints and feet of `robot` by their mirrored positions and axes at `q = 0`;
    /// errors naming a joint or foot without a partner.
    pub fn of(robot: &SimRobot) -> Result<RobotMirror> {
        let n = robot.dof();
        let poses = robot.body_poses(&vec![0.0; n]);
        let frames: Vec<(Vec3, Vec3)> = robot
            .joints
            .iter()
            .map(|j| {
                let p = &poses[j.child];
                (p.translation.vector, (p.rotation * j.axis).normalize())
            })
            .collect();
        let mut src = vec![usize::MAX; n];
        let mut sign = vec![0.0; n];
        for (k, (p, a)) in frames.iter().enumerate() {
            let jk = &robot.joints[k];
            let (p_m, a_m) = if jk.prismatic {
                (mirror_point(p), mirror_point(a))
            } else {
                (mirror_point(p), mirror_axial(a))
            };
            let partners: Vec<(usize, Real)> = frames
                .iter()
                .enumerate()
                .filter(|(j, (pj, aj))| {
                    robot.joints[*j].prismatic == jk.prismatic
                        && (pj - p_m).norm() < POSITION_TOLERANCE
                        && (aj.dot(&a_m).abs() - 1.0).abs() < 1e-6
                })
                .map(|(j, (_, aj))| (j, aj.dot(&a_m).signum()))
                .collect();
            let [(j, s)] = partners[..] else {
                return Err(not_symmetric(
                    robot,
                    format!(
                        "joint '{}' at {:?} (axis {:?}) has {} mirror partners (joints at {:?} \
                         with axis ±{:?}; one expected)",
                        jk.name,
                        p.as_slice(),
                        a.as_slice(),
                        partners.len(),
                        p_m.as_slice(),
                        a_m.as_slice()
                    ),
                ));
            };
            // q'_j = s q_k.
            src[j] = k;
            sign[j] = s as NnReal;
        }
        let joints = SignedPermutation::new(src, sign)
            .map_err(|e| not_symmetric(robot, format!("the joints do not pair one to one: {e}")))?;
        let centers: Vec<Vec3> = robot
            .feet
            .iter()
            .map(|f| (poses[f.body] * nalgebra::Point3::from(f.center)).coords)
            .collect();
        let mut feet = Vec::with_capacity(centers.len());
        for (i, c) in centers.iter().enumerate() {
            let c_m = mirror_point(c);
            match centers
                .iter()
                .position(|cj| (cj - c_m).norm() < POSITION_TOLERANCE)
            {
                Some(j) => feet.push(j),
                None => {
                    return Err(not_symmetric(
                        robot,
                        format!(
                            "foot '{}' at {:?} has no foot at its mirror {:?}",
                            robot.feet[i].link,
                            c.as_slice(),
                            c_m.as_slice()
                        ),
                    ));
                }
            }
        }
        // Foot i of the mirror is the original's foot at the mirrored place (an involution).
        Ok(RobotMirror { joints, feet })
    }

    /// The foot permutation of `dim` values per foot, each mirrored by `per_foot`.
    fn per_foot(&self, per_foot: &SignedPermutation) -> SignedPermutation {
        let d = per_foot.len();
        let mut src = Vec::with_capacity(d * self.feet.len());
        let mut sign = Vec::with_capacity(d * self.feet.len());
        for &f in &self.feet {
            for (c, s) in per_foot.sources().iter().zip(per_foot.signs()) {
                src.push(f * d + c);
                sign.push(*s);
            }
        }
        permutation(src, sign)
    }

    /// The joints map restricted to `subset` (indices into joint order; a subset that the map
    /// keeps, e.g. the arm's joints), in `subset`'s order.
    fn restricted(&self, subset: &[usize], what: &str) -> Result<SignedPermutation> {
        let mut src = Vec::with_capacity(subset.len());
        let mut sign = Vec::with_capacity(subset.len());
        for &j in subset {
            let k = self.joints.sources()[j];
            let Some(pos) = subset.iter().position(|&x| x == k) else {
                return Err(Error::InvalidArgument {
                    what: "ppo.symmetry".into(),
                    message: format!("the mirror takes {what} joint {j} outside the {what}"),
                });
            };
            src.push(pos);
            sign.push(self.joints.signs()[j]);
        }
        SignedPermutation::new(src, sign).map_err(|e| Error::InvalidArgument {
            what: "ppo.symmetry".into(),
            message: format!("the {what}'s joints do not mirror one to one: {e}"),
        })
    }
}

fn permutation(src: Vec<usize>, sign: Vec<NnReal>) -> SignedPermutation {
    match SignedPermutation::new(src, sign) {
        Ok(p) => p,
        Err(e) => unreachable!("the task's item rules build signed permutations: {e}"),
    }
}

/// `times` copies of `p` side by side.
fn repeat(p: &SignedPermutation, times: usize) -> SignedPermutation {
    SignedPermutation::concat(&vec![p.clone(); times])
}

/// The item maps of the task (every name of [`super::ACTOR_ITEMS`], [`super::CRITIC_ITEMS`]
/// and the optional items).
struct ItemMirrors {
    joints: SignedPermutation,
    arm: SignedPermutation,
    robot: RobotMirror,
}

impl ItemMirrors {
    fn item(&self, item: &ObsItem) -> Result<SignedPermutation> {
        let (p, a) = (polar(), axial());
        let pose6 = SignedPermutation::concat(&[p.clone(), a.clone()]);
        let twist = SignedPermutation::concat(&[a.clone(), p.clone()]);
        let map = match item.name {
            // (vx, vy, ωz), then the planned EE pose (x, y, z, log R).
            "command" => SignedPermutation::concat(&[signs(&[1.0, -1.0, -1.0]), pose6]),
            "roll_pitch" => signs(&[-1.0, 1.0]),
            "joint_pos" | "joint_vel" | "last_action" => self.joints.clone(),
            "joint_states" => repeat(&self.joints, 4),
            "action_history" => repeat(&self.joints, 2),
            "trunk_lin_vel" | "ee_lin_vel" => p,
            "trunk_ang_vel" | "ee_ang_vel" => a,
            "ee_pose_body" => pose6,
            // (ω, v).
            "planned_ee_twist" | "soft_lean" => twist,
            // (force, torque).
            "trunk_disturbance" | "ee_disturbance" => pose6,
            "desired_arm_q" => self.arm.clone(),
            "ik_status" => SignedPermutation::identity(1),
            "foot_clearance" | "foot_period" | "foot_slip" | "foot_touchdown_impulse" => {
                self.robot.per_foot(&SignedPermutation::identity(1))
            }
            "foot_position" => self.robot.per_foot(&p),
            "arm_link_masses" => {
                if self.arm.sources().iter().enumerate().any(|(i, &s)| i != s) {
                    return Err(Error::InvalidArgument {
                        what: "ppo.symmetry".into(),
                        message: "the arm's joints mirror onto other arm joints: the arm is \
                                  not on the symmetry plane, which arm_link_masses assumes"
                            .into(),
                    });
                }
                SignedPermutation::identity(item.dim)
            }
            // The arm's 6×6 space Jacobian, row-major, rows (ω, v), one column per arm joint:
            // J'[r, c'] = d_r s_c J[r, c] with c' the partner of c.
            "arm_jacobian" => {
                let cols = self.arm.len();
                let d = twist.signs().to_vec();
                let mut src = vec![0; 6 * cols];
                let mut sign = vec![0.0; 6 * cols];
                for r in 0..6 {
                    for c_out in 0..cols {
                        let c = self.arm.sources()[c_out];
                        src[r * cols + c_out] = r * cols + c;
                        sign[r * cols + c_out] = d[r] * self.arm.signs()[c_out];
                    }
                }
                permutation(src, sign)
            }
            other => {
                return Err(Error::InvalidArgument {
                    what: "ppo.symmetry".into(),
                    message: format!(
                        "observation item '{other}' has no mirror rule (src/task/mirror.rs)"
                    ),
                });
            }
        };
        if map.len() != item.dim {
            return Err(Error::Shape {
                what: format!("mirror of observation item '{}'", item.name),
                expected: item.dim.to_string(),
                got: map.len().to_string(),
            });
        }
        Ok(map)
    }

    fn layout(&self, items: &[ObsItem]) -> Result<SignedPermutation> {
        let parts = items
            .iter()
            .map(|it| self.item(it))
            .collect::<Result<Vec<_>>>()?;
        Ok(SignedPermutation::concat(&parts))
    }
}

/// Checks what the mirror of the actions needs of the action map: partners share their scale,
/// the nominal stance is its own mirror, mirrored arm joints have mirrored limits.
fn check_action_map(map: &ActionMapSpec, joints: &SignedPermutation) -> Result<()> {
    let bad = |m: String| {
        Err(Error::InvalidArgument {
            what: "ppo.symmetry".into(),
            message: m,
        })
    };
    for (j, (&k, &s)) in joints.sources().iter().zip(joints.signs()).enumerate() {
        let s = s as Real;
        let (nj, nk) = (&map.joint_names[j], &map.joint_names[k]);
        if (map.scales[j] - map.scales[k]).abs() > 1e-12 {
            return bad(format!(
                "joints '{nj}' and '{nk}' mirror each other but their action scales differ \
                 ({} and {})",
                map.scales[j], map.scales[k]
            ));
        }
        if (map.q_nominal[j] - s * map.q_nominal[k]).abs() > 1e-9 {
            return bad(format!(
                "the nominal stance is not its own mirror: '{nj}' = {} but the mirror of \
                 '{nk}' = {} gives {}",
                map.q_nominal[j],
                map.q_nominal[k],
                s * map.q_nominal[k]
            ));
        }
    }
    for (a, &j) in map.arm_joints.iter().enumerate() {
        let k = joints.sources()[j];
        let s = joints.signs()[j] as Real;
        let Some(b) = map.arm_joints.iter().position(|&x| x == k) else {
            return bad(format!(
                "arm joint '{}' mirrors onto a leg joint",
                map.joint_names[j]
            ));
        };
        let (lo, hi) = if s > 0.0 {
            (map.arm_lower[b], map.arm_upper[b])
        } else {
            (-map.arm_upper[b], -map.arm_lower[b])
        };
        if (lo - map.arm_lower[a]).abs() > 1e-9 || (hi - map.arm_upper[a]).abs() > 1e-9 {
            return bad(format!(
                "arm joint '{}' has limits [{}, {}], its mirror [{lo}, {hi}]: the clamped \
                 targets would not mirror",
                map.joint_names[j], map.arm_lower[a], map.arm_upper[a]
            ));
        }
    }
    Ok(())
}

/// The mirror maps of the task's actor observation (`actor_layout`), critic observation
/// (`critic_layout`) and actions on `robot` with the arm of `fs` and the action map `map`.
/// Errors where the robot is not left–right symmetric, an item has no mirror rule, the arm's
/// mount is off the plane, or the action map breaks the mirror (partners with different action
/// scales, a nominal stance or arm limits that are not their own mirror).
pub fn mirror_maps(
    robot: &SimRobot,
    fs: &ArmFeasibility,
    map: &ActionMapSpec,
    actor_layout: &[ObsItem],
    critic_layout: &[ObsItem],
) -> Result<MirrorMaps> {
    let rm = RobotMirror::of(robot)?;
    let mount = fs.mount();
    let mm = mirror_pose(mount);
    if (mm.translation.vector - mount.translation.vector).norm() > POSITION_TOLERANCE
        || mm.rotation.angle_to(&mount.rotation) > 1e-6
    {
        return Err(not_symmetric(
            robot,
            "the arm's mount is not on the trunk's x–z plane (the Jacobian and desired_arm_q \
             items are in its frame)"
                .into(),
        ));
    }
    // Both arm modes act per joint (an offset on q_nominal, or a residual on the IK prior,
    // which mirrors with the state), so the action map is the joints'.
    check_action_map(map, &rm.joints)?;
    let items = ItemMirrors {
        arm: rm.restricted(&map.arm_joints, "arm")?,
        joints: rm.joints.clone(),
        robot: rm,
    };
    Ok(MirrorMaps {
        actor: items.layout(actor_layout)?,
        critic: items.layout(critic_layout)?,
        actions: items.joints.clone(),
    })
}

#[cfg(test)]
mod tests {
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
}
