//! When a world is declared diverged: non-finite state, or a speed or distance past its
//! [`ExplosionLimits`] bound. The batch resets a diverged world.

use super::options::ExplosionLimits;
use super::state::Readout;
use crate::math::{Real, Vec3};

/// Why a world was declared diverged.
#[derive(Clone, Debug, PartialEq)]
pub enum Divergence {
    /// A state entry is NaN or infinite.
    NonFinite(&'static str),
    /// A speed or distance passed its [`ExplosionLimits`] bound.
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

/// Checks a readout: every state entry finite, speeds and the trunk's distance from
/// `reset_position` within `limits`. A pure function of its arguments.
pub fn check_readout(
    r: &Readout,
    limits: &ExplosionLimits,
    reset_position: &Vec3,
) -> std::result::Result<(), Divergence> {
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
    let lim = limits;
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
            (r.trunk_pose.translation.vector - reset_position).norm(),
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
