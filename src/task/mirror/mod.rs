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
mod tests;
