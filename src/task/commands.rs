//! The commands of one env: the base-velocity command (drawn per `resample_s`) and the EE
//! reference trajectory (a cubic SE(3) path in {Proj}, drawn when the last one and its hold
//! ended).

use super::config::LocoManipConfig;
use super::planner::{
    EeTrajectory, PlannerOptions, proj_frame, sample_end_pose, toward_init, trunk_origin_in_proj,
    uniform_in,
};
use super::rewards::VelocityCommand;
use super::state::EnvTask;
use crate::math::Real;
use crate::sim::Readout;
use rand::Rng;

/// A hold time \[s\] that never runs out in practice (about 32 years of simulated time): a
/// command or EE goal set by hand with it stays until it is replaced.
pub const HOLD_FOREVER: Real = 1e9;

/// A velocity command: zero with probability `zero_probability`, else uniform in the ranges.
pub(super) fn sample_command<R: Rng + ?Sized>(
    cfg: &LocoManipConfig,
    rng: &mut R,
) -> VelocityCommand {
    let c = &cfg.commands;
    if rng.random::<Real>() < c.zero_probability {
        return VelocityCommand::default();
    }
    VelocityCommand {
        vx: uniform_in(rng, c.vx),
        vy: uniform_in(rng, c.vy),
        wz: uniform_in(rng, c.wz),
    }
}

/// The next EE reference: from the current EE pose in {Proj} to a pose drawn in the ball around
/// the trunk, with its duration and the hold after it (draws in that order).
pub(super) fn next_trajectory<R: Rng + ?Sized>(
    r: &Readout,
    planner: &PlannerOptions,
    level: Real,
    rng: &mut R,
) -> (EeTrajectory, Real) {
    let init = proj_frame(&r.trunk_pose).inverse() * r.ee_pose;
    let drawn = sample_end_pose(rng, &trunk_origin_in_proj(&r.trunk_pose), planner);
    let end = toward_init(&init, &drawn, level);
    let duration = uniform_in(rng, planner.duration_s);
    let hold_s = uniform_in(rng, planner.hold_s);
    (EeTrajectory::new(init, end, duration), hold_s)
}

impl EnvTask {
    /// Advances the command timer and the trajectory clock by one control step of `cdt`
    /// seconds; redraws the command or the trajectory (from readout `r`) where it expired.
    pub(super) fn advance_commands(
        &mut self,
        r: &Readout,
        cfg: &LocoManipConfig,
        target_level: Real,
        cdt: Real,
    ) {
        self.command_timer -= cdt;
        if self.command_timer <= 0.0 {
            self.command = sample_command(cfg, &mut self.rng);
            self.command_timer = cfg.commands.resample_s;
        }
        self.trajectory_t += cdt;
        if self.trajectory_t >= self.trajectory.duration + self.hold_s {
            (self.trajectory, self.hold_s) =
                next_trajectory(r, &cfg.planner, target_level, &mut self.rng);
            self.trajectory_t = 0.0;
        }
    }
}
