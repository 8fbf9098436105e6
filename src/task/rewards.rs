//! The reward terms of the paper's Table II, each a named pure function of a [`RewardContext`],
//! weighted from the configuration and logged per term.
//!
//! `r = Σ_i w_i r_i` per control step (the weights are the paper's; no `dt` scaling). Two
//! reading choices, documented here and in the config:
//!
//! - **Tracking terms decay.** Table II prints `e^{‖v_cmd − v‖}`, `e^{(ω_cmd − ω)²}` and
//!   `e^{‖T_cmd ⊖ T‖}`; with positive weights these must be *decaying* exponentials of the
//!   errors, so the library uses `exp(−‖e‖/σ)` (linear velocity, pose) and `exp(−e²/σ)` (yaw
//!   rate), the error forms of the table, with scales `σ` in [`RewardParams`].
//! - **Pose tracking is split by default.** `‖T_cmd ⊖ T‖` mixes metres and radians, and with
//!   uniform SO(3) targets the rotation part (up to π) swamps the position part, so
//!   `exp(−‖ξ‖/σ)` gives almost no gradient for moving the EE toward a target while the
//!   orientation is still far (its value is `≤ e^{−θ/σ}` whatever the position error).
//!   [`PoseError::Split`] (default) rewards the two parts separately,
//!   `½[exp(−‖Δp‖/σ_p) + exp(−θ/σ_θ)]` (`Δp` the position error, `θ` the geodesic rotation
//!   error); [`PoseError::Twist`] keeps the table's single norm.
//! - **Feasible-state reward** `max(exp(−Σ|q_ideal,i − q_i|), 0.2)`, given iff `FS = 1` (the
//!   table prints `e^{+Σ}`, which is ≥ 1 and would make the floor 0.2 meaningless).
//! - **Clearance** `Σ_i min(d_i, h)` over feet in the air (the paper's `Σ d_i` with a cap
//!   `h = clearance_target`, so a foot is not rewarded for going arbitrarily high), and **lift
//!   time** `Σ_i (t_air,i − t_target)` on each touchdown (legged_gym's `feet_air_time` form of
//!   the paper's `Σ t_i`); both only while the velocity command is non-zero.
//! - **Extension terms** ([`EXTENSION_TERMS`], not in Table II): off unless named in
//!   `rewards.weights`. `position_fine` = `exp(−‖Δp‖/σ_f)` with a small `σ_f` (default 5 cm),
//!   next to the coarse position part `½ exp(−‖Δp‖/σ_p)` of `pose_tracking` (`σ_p` = 0.3 m).
//!   The coarse part still pulls at 0.4 m (slope 0.44 m⁻¹ there) but pays little for the last
//!   centimetres (5 cm against 15 cm: 0.12 more); the fine kernel is six times steeper at the
//!   target (20 against 3.3 m⁻¹; 5 cm against 15 cm: 0.32 more) and flat beyond ~0.2 m: the
//!   coarse-plus-fine pair of legged reaching works.
//! - **Joint limit** counts joints outside the central 96 % of their range (`0.96 q_min/max`
//!   of the table read as the soft limits of legged_gym, which also work for asymmetric ranges).

use crate::math::{Pose, Real};
use crate::sim::{Readout, SimRobot};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Which value head a term feeds when rewards are split (advantage mixing).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stream {
    /// Locomotion (velocity tracking, gait and whole-body regularization).
    Legs,
    /// Manipulation (pose tracking, feasibility).
    Arm,
}

/// The velocity command `(v_x, v_y, ω_z)` in the trunk's heading frame [m/s, rad/s].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct VelocityCommand {
    /// Forward speed.
    pub vx: Real,
    /// Lateral speed.
    pub vy: Real,
    /// Yaw rate.
    pub wz: Real,
}

impl VelocityCommand {
    /// Whether the command asks the robot to move (norm above 0.1).
    pub fn is_moving(&self) -> bool {
        (self.vx * self.vx + self.vy * self.vy + self.wz * self.wz).sqrt() > 0.1
    }
}

/// How `pose_tracking` measures `T_cmd ⊖ T` (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseError {
    /// `½[exp(−‖Δp‖/σ_p) + exp(−θ/σ_θ)]`: position and rotation rewarded separately.
    #[default]
    Split,
    /// `exp(−‖log(T_cmd⁻¹T)‖/σ)`: the norm of the SE(3) twist, as Table II prints it.
    Twist,
}

/// Shape parameters of the terms (the paper leaves them open).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardParams {
    /// `σ` of `exp(−‖v_cmd − v‖/σ)` \[m/s\] (default 0.25).
    pub lin_vel_sigma: Real,
    /// `σ` of `exp(−(ω_cmd − ω)²/σ)` [rad²/s²] (default 0.25).
    pub ang_vel_sigma: Real,
    /// Form of the pose-tracking error (default [`PoseError::Split`]).
    pub pose_error: PoseError,
    /// `σ` of `exp(−‖T_cmd ⊖ T‖/σ)` in the [`PoseError::Twist`] form (default 0.5; the twist
    /// norm mixes rad and m).
    pub pose_sigma: Real,
    /// `σ_p` of the position part in the [`PoseError::Split`] form \[m\] (default 0.3).
    pub pose_position_sigma: Real,
    /// `σ_θ` of the rotation part in the [`PoseError::Split`] form \[rad\] (default 1.0).
    pub pose_rotation_sigma: Real,
    /// `σ_f` of the `position_fine` extension term `exp(−‖Δp‖/σ_f)` \[m\] (default 0.05).
    pub pose_position_fine_sigma: Real,
    /// Floor of the feasible-state reward (paper: 0.2).
    pub kinematics_floor: Real,
    /// Clearance cap `h` \[m\] (default 0.08).
    pub clearance_target: Real,
    /// Air-time target of the lift-time term \[s\] (default 0.3).
    pub air_time_target: Real,
    /// Soft joint-limit fraction (paper: 0.96).
    pub soft_limit: Real,
}

impl Default for RewardParams {
    fn default() -> Self {
        RewardParams {
            lin_vel_sigma: 0.25,
            ang_vel_sigma: 0.25,
            pose_error: PoseError::Split,
            pose_sigma: 0.5,
            pose_position_sigma: 0.3,
            pose_rotation_sigma: 1.0,
            pose_position_fine_sigma: 0.05,
            kinematics_floor: 0.2,
            clearance_target: 0.08,
            air_time_target: 0.3,
            soft_limit: 0.96,
        }
    }
}

/// Everything a reward term may read for one env at one control step.
pub struct RewardContext<'a> {
    /// The simulator readout after the step.
    pub readout: &'a Readout,
    /// The robot (joint limits, arm indices).
    pub robot: &'a SimRobot,
    /// The velocity command.
    pub command: &'a VelocityCommand,
    /// The planned EE pose `T_cmd` (world frame).
    pub ee_target: &'a Pose,
    /// `FS(s_torso, ᵂT)` for the planned pose.
    pub feasible: bool,
    /// `^{ideal}q` of the arm joints from the IK.
    pub q_ideal_arm: &'a [Real],
    /// Indices of the arm joints in the joint vectors.
    pub arm_joints: &'a [usize],
    /// Shape parameters.
    pub params: &'a RewardParams,
    /// The `soft_feasibility` term's value this step ([`soft_feasibility_value`]), where the
    /// task computes `F_soft`; `None` otherwise.
    pub soft_feasibility: Option<Real>,
}

/// A reward term: name, value head and the pure function.
#[derive(Clone, Copy)]
pub struct BuiltinTerm {
    /// Name used in the config and the logs.
    pub name: &'static str,
    /// Paper weight (Table II).
    pub weight: Real,
    /// Value head.
    pub stream: Stream,
    /// `r_i(context)`.
    pub f: fn(&RewardContext) -> Real,
}

/// `max(exp(−Σ|q_ideal,i − q_i|), floor)` if FS = 1, else 0.
pub fn kinematics(c: &RewardContext) -> Real {
    if !c.feasible {
        return 0.0;
    }
    let d: Real = c
        .arm_joints
        .iter()
        .zip(c.q_ideal_arm)
        .map(|(&j, qi)| (qi - c.readout.q[j]).abs())
        .sum();
    (-d).exp().max(c.params.kinematics_floor)
}

/// `exp(−‖v_cmd − v_xy‖/σ)`, `v` in the trunk frame.
pub fn linear_velocity(c: &RewardContext) -> Real {
    let v = c.readout.trunk_lin_vel_body;
    let e = ((c.command.vx - v.x).powi(2) + (c.command.vy - v.y).powi(2)).sqrt();
    (-e / c.params.lin_vel_sigma).exp()
}

/// `exp(−(ω_cmd − ω_z)²/σ)`, `ω_z` in the trunk frame.
pub fn angular_velocity(c: &RewardContext) -> Real {
    let e = c.command.wz - c.readout.trunk_ang_vel_body.z;
    (-(e * e) / c.params.ang_vel_sigma).exp()
}

/// `½[exp(−‖Δp‖/σ_p) + exp(−θ/σ_θ)]` ([`PoseError::Split`]) or `exp(−‖T_cmd ⊖ T‖/σ)`
/// ([`PoseError::Twist`]), with the EE pose `T` from the kinematics.
pub fn pose_tracking(c: &RewardContext) -> Real {
    let (target, ee) = (c.ee_target, &c.readout.ee_pose);
    match c.params.pose_error {
        PoseError::Split => {
            let dp = (target.translation.vector - ee.translation.vector).norm();
            let theta = crate::kinematics::so3::geodesic_distance(&target.rotation, &ee.rotation);
            0.5 * ((-dp / c.params.pose_position_sigma).exp()
                + (-theta / c.params.pose_rotation_sigma).exp())
        }
        PoseError::Twist => {
            let e = crate::kinematics::se3::ominus(target, ee);
            (-e.norm() / c.params.pose_sigma).exp()
        }
    }
}

/// `exp(−‖Δp‖/σ_f)`: the EE position error on a fine scale (extension term `position_fine`).
pub fn position_fine(c: &RewardContext) -> Real {
    let dp = (c.ee_target.translation.vector - c.readout.ee_pose.translation.vector).norm();
    (-dp / c.params.pose_position_fine_sigma).exp()
}

/// `Σ τ_i²` [N²·m²].
pub fn torque(c: &RewardContext) -> Real {
    c.readout.tau.iter().map(|t| t * t).sum()
}

/// `√(Σ τ̇_i²)` [N·m/s].
pub fn torque_smooth(c: &RewardContext) -> Real {
    c.readout.tau_dot.iter().map(|t| t * t).sum::<Real>().sqrt()
}

/// `Σ q̈_i²` [rad²/s⁴].
pub fn joint_acceleration(c: &RewardContext) -> Real {
    c.readout.qdd.iter().map(|a| a * a).sum()
}

/// Number of joints outside the central `soft_limit` fraction of their range.
pub fn joint_limit(c: &RewardContext) -> Real {
    c.robot
        .joints
        .iter()
        .zip(&c.readout.q)
        .filter(|(j, q)| {
            let (lo, hi) = (j.limits.lower, j.limits.upper);
            if !(lo.is_finite() && hi.is_finite()) {
                return false;
            }
            let mid = 0.5 * (lo + hi);
            let half = 0.5 * (hi - lo) * c.params.soft_limit;
            **q < mid - half || **q > mid + half
        })
        .count() as Real
}

/// Non-foot contact points (arm–body, trunk–ground, link–ground).
pub fn collision(c: &RewardContext) -> Real {
    c.readout.collisions.total() as Real
}

/// `Σ min(d_i, h)` over feet in the air, while the command moves.
pub fn clearance(c: &RewardContext) -> Real {
    if !c.command.is_moving() {
        return 0.0;
    }
    c.readout
        .feet
        .iter()
        .filter(|f| !f.contact)
        .map(|f| f.clearance.clamp(0.0, c.params.clearance_target))
        .sum()
}

/// `Σ (t_air,i − t_target)` over feet touching down this step, while the command moves.
pub fn lift_time(c: &RewardContext) -> Real {
    if !c.command.is_moving() {
        return 0.0;
    }
    c.readout
        .feet
        .iter()
        .filter(|f| f.touchdown_air_time > 0.0)
        .map(|f| f.touchdown_air_time - c.params.air_time_target)
        .sum()
}

/// `Σ s_i`: horizontal speed of the feet in contact \[m/s\].
pub fn slip(c: &RewardContext) -> Real {
    c.readout.feet.iter().map(|f| f.slip_speed).sum()
}

/// The `soft_feasibility` term: `F_soft(s′)` (plain form) or `γ Φ(s′) − Φ(s)` with `Φ = F_soft`
/// and `Φ(s′) = 0` when the step ended the episode by a termination (potential form).
pub fn soft_feasibility_value(
    form: crate::task::SoftReward,
    gamma: Real,
    previous: Real,
    next: Real,
    terminated: bool,
) -> Real {
    use crate::task::SoftReward;
    match form {
        SoftReward::Off => 0.0,
        SoftReward::Plain => next,
        SoftReward::Potential => gamma * if terminated { 0.0 } else { next } - previous,
    }
}

/// The library's `soft_feasibility` term as a reward function: the value the task put into
/// the context.
pub fn soft_feasibility(c: &RewardContext) -> Real {
    c.soft_feasibility.unwrap_or(0.0)
}

/// Every term of Table II with the paper's weight (X20-Z1 column) and its value head.
pub const TABLE_II: [BuiltinTerm; 12] = [
    BuiltinTerm {
        name: "kinematics",
        weight: 0.16,
        stream: Stream::Arm,
        f: kinematics,
    },
    BuiltinTerm {
        name: "linear_velocity",
        weight: 0.5,
        stream: Stream::Legs,
        f: linear_velocity,
    },
    BuiltinTerm {
        name: "angular_velocity",
        weight: 0.3,
        stream: Stream::Legs,
        f: angular_velocity,
    },
    BuiltinTerm {
        name: "pose_tracking",
        weight: 0.6,
        stream: Stream::Arm,
        f: pose_tracking,
    },
    BuiltinTerm {
        name: "torque",
        weight: -1.2e-5,
        stream: Stream::Legs,
        f: torque,
    },
    BuiltinTerm {
        name: "torque_smooth",
        weight: -1.5e-6,
        stream: Stream::Legs,
        f: torque_smooth,
    },
    BuiltinTerm {
        name: "joint_acceleration",
        weight: -1.0e-7,
        stream: Stream::Legs,
        f: joint_acceleration,
    },
    BuiltinTerm {
        name: "joint_limit",
        weight: -0.1,
        stream: Stream::Legs,
        f: joint_limit,
    },
    BuiltinTerm {
        name: "collision",
        weight: -0.4,
        stream: Stream::Legs,
        f: collision,
    },
    BuiltinTerm {
        name: "clearance",
        weight: 3.0,
        stream: Stream::Legs,
        f: clearance,
    },
    BuiltinTerm {
        name: "lift_time",
        weight: 0.35,
        stream: Stream::Legs,
        f: lift_time,
    },
    BuiltinTerm {
        name: "slip",
        weight: -0.15,
        stream: Stream::Legs,
        f: slip,
    },
];

/// The library's terms beyond Table II: in the reward (and the logs) only when their name is
/// given a weight in `rewards.weights`, so the paper's reward stays the default. `weight` is
/// unused (the configured one applies).
pub const EXTENSION_TERMS: [BuiltinTerm; 1] = [BuiltinTerm {
    name: "position_fine",
    weight: 0.0,
    stream: Stream::Arm,
    f: position_fine,
}];

/// The Table II weights by name (the `[rewards.weights]` defaults).
pub fn default_weights() -> BTreeMap<String, Real> {
    TABLE_II
        .iter()
        .map(|t| (t.name.to_string(), t.weight))
        .collect()
}

/// A user-defined term: prototype new reward shaping without touching the library.
pub type CustomTermFn = dyn Fn(&RewardContext) -> Real + Send + Sync;

/// A term as the task evaluates it.
pub struct Term {
    /// Name (config key and log column).
    pub name: String,
    /// Weight `w_i`.
    pub weight: Real,
    /// Value head.
    pub stream: Stream,
    /// The function.
    pub f: std::sync::Arc<CustomTermFn>,
}

/// The weighted terms of a task and how their values become the stream rewards: one per step
/// `r = Σ_i w_i f_i(s)` over the terms (non-finite values count 0), split by [`Stream`] into
/// (legs, arm) when `split_streams`, each stream clipped at zero when `only_positive`.
#[derive(Clone)]
pub struct RewardSet {
    terms: Vec<Term>,
    /// Two streams (legs, arm) instead of one total.
    pub split_streams: bool,
    /// Clip each stream's step reward at zero (legged_gym's `only_positive_rewards`).
    pub only_positive: bool,
}

impl RewardSet {
    /// A set of `terms` (names must be distinct).
    pub fn new(terms: Vec<Term>, split_streams: bool, only_positive: bool) -> crate::Result<Self> {
        let mut set = RewardSet {
            terms: Vec::with_capacity(terms.len()),
            split_streams,
            only_positive,
        };
        for t in terms {
            set.add(t)?;
        }
        Ok(set)
    }

    /// Adds a term at the end of the log order; errors if its name is taken.
    pub fn add(&mut self, term: Term) -> crate::Result<()> {
        if self.terms.iter().any(|t| t.name == term.name) {
            return Err(crate::Error::InvalidArgument {
                what: format!("reward term '{}'", term.name),
                message: "a term of that name exists".into(),
            });
        }
        self.terms.push(term);
        Ok(())
    }

    /// The terms, in log order.
    pub fn terms(&self) -> &[Term] {
        &self.terms
    }

    /// Sets term `k`'s weight (a schedule's, e.g. [`super::RewardBlend`]).
    pub(crate) fn set_weight(&mut self, k: usize, weight: Real) {
        if let Some(t) = self.terms.get_mut(k) {
            t.weight = weight;
        }
    }

    /// The step reward per stream (`[total, 0]` unsplit, `[legs, arm]` split) for `ctx`; adds
    /// each term's weighted value to `sums` (one entry per term, log order).
    pub fn evaluate(&self, ctx: &RewardContext, sums: &mut [Real]) -> [Real; 2] {
        let mut rewards = [0.0; 2];
        for (k, term) in self.terms.iter().enumerate() {
            let v = (term.f)(ctx);
            let wv = if v.is_finite() { term.weight * v } else { 0.0 };
            sums[k] += wv;
            let s = if self.split_streams && term.stream == Stream::Arm {
                1
            } else {
                0
            };
            rewards[s] += wv;
        }
        if self.only_positive {
            rewards = rewards.map(|r| r.max(0.0));
        }
        rewards
    }
}

impl Clone for Term {
    fn clone(&self) -> Self {
        Term {
            name: self.name.clone(),
            weight: self.weight,
            stream: self.stream,
            f: self.f.clone(),
        }
    }
}

impl std::fmt::Debug for Term {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Term({}, w = {}, {:?})",
            self.name, self.weight, self.stream
        )
    }
}

/// The built-in terms with weights from `weights`: every Table II term (the paper's weight
/// where `weights` has none), then the [`EXTENSION_TERMS`] that `weights` names. Unknown names
/// are an error naming them and the known ones. A weight of 0 keeps a term logged but out of
/// the reward.
pub fn builtin_terms(weights: &BTreeMap<String, Real>) -> crate::Result<Vec<Term>> {
    let known = || TABLE_II.iter().chain(EXTENSION_TERMS.iter());
    for k in weights.keys() {
        if !known().any(|t| t.name == k) {
            return Err(crate::Error::InvalidArgument {
                what: format!("rewards.weights.{k}"),
                message: format!(
                    "unknown reward term; known: {}",
                    known().map(|t| t.name).collect::<Vec<_>>().join(", ")
                ),
            });
        }
    }
    let term = |t: &BuiltinTerm, weight: Real| Term {
        name: t.name.to_string(),
        weight,
        stream: t.stream,
        f: std::sync::Arc::new(t.f),
    };
    Ok(TABLE_II
        .iter()
        .map(|t| term(t, weights.get(t.name).copied().unwrap_or(t.weight)))
        .chain(
            EXTENSION_TERMS
                .iter()
                .filter_map(|t| weights.get(t.name).map(|&w| term(t, w))),
        )
        .collect())
}
