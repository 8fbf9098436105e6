//! The commands of one env: the base-velocity command (drawn per `resample_s`) and the EE
//! reference trajectory (a cubic SE(3) path in {Proj}, drawn when the last one and its hold
//! ended).

use super::config::{CommandOptions, LocoManipConfig};
use super::planner::{EeTrajectory, PlannerOptions, TargetSampler, proj_frame, uniform_in};
use super::rewards::VelocityCommand;
use super::state::EnvTask;
use crate::math::Real;
use crate::sim::Readout;
use rand::Rng;

/// A hold time \[s\] that never runs out in practice (about 32 years of simulated time): a
/// command or EE goal set by hand with it stays until it is replaced.
pub const HOLD_FOREVER: Real = 1e9;

/// The ranges new velocity commands are drawn from \[m/s, m/s, rad/s\].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandRanges {
    /// Forward speed.
    pub vx: [Real; 2],
    /// Lateral speed.
    pub vy: [Real; 2],
    /// Yaw rate.
    pub wz: [Real; 2],
}

/// What the training schedules set for the draws of new commands and EE targets, from the
/// iterations done ([`super::LocoManip`]'s `set_training_progress`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DrawLevels {
    /// Target-distance curriculum level ([`super::planner::curriculum_level`]; 1: the paper's).
    pub target: Real,
    /// Velocity-command ranges ([`command_ranges`]).
    pub commands: CommandRanges,
}

impl DrawLevels {
    /// The levels after `iteration` training iterations; `target` as given (the env starts at
    /// 1 before the runner reports progress).
    pub fn at(cfg: &LocoManipConfig, iteration: usize, target: Real) -> DrawLevels {
        DrawLevels {
            target,
            commands: command_ranges(&cfg.commands, iteration),
        }
    }
}

/// The command ranges after `iteration` training iterations. Without a curriculum, or before
/// its `start_iteration` s, those of `options`; then each end moves linearly,
/// `lo = lo₀ + λ (lo₁ − lo₀)` with `λ = (iteration − s) / (e − s)` clamped to \[0, 1\]
/// (`λ = 1` from `e = end_iteration` on, and at once where `e = s`).
pub fn command_ranges(options: &CommandOptions, iteration: usize) -> CommandRanges {
    let base = CommandRanges {
        vx: options.vx,
        vy: options.vy,
        wz: options.wz,
    };
    let c = &options.curriculum;
    if !c.enabled || iteration < c.start_iteration {
        return base;
    }
    let l = if iteration >= c.end_iteration {
        1.0
    } else {
        (iteration - c.start_iteration) as Real / (c.end_iteration - c.start_iteration) as Real
    };
    let lerp = |a: [Real; 2], b: [Real; 2]| {
        if l >= 1.0 {
            b
        } else {
            [a[0] + l * (b[0] - a[0]), a[1] + l * (b[1] - a[1])]
        }
    };
    CommandRanges {
        vx: lerp(base.vx, c.vx),
        vy: lerp(base.vy, c.vy),
        wz: lerp(base.wz, c.wz),
    }
}

/// A velocity command: zero with probability `zero_probability`, else uniform in `ranges`.
pub(super) fn sample_command<R: Rng + ?Sized>(
    ranges: &CommandRanges,
    zero_probability: Real,
    rng: &mut R,
) -> VelocityCommand {
    if rng.random::<Real>() < zero_probability {
        return VelocityCommand::default();
    }
    VelocityCommand {
        vx: uniform_in(rng, ranges.vx),
        vy: uniform_in(rng, ranges.vy),
        wz: uniform_in(rng, ranges.wz),
    }
}

/// The next EE reference: from the current EE pose in {Proj} to a pose drawn by `targets`
/// (pulled toward the start at curriculum `level`), with its duration and the hold after it
/// (draws in that order).
pub(super) fn next_trajectory<R: Rng + ?Sized>(
    r: &Readout,
    planner: &PlannerOptions,
    targets: &TargetSampler,
    level: Real,
    rng: &mut R,
) -> (EeTrajectory, Real) {
    let init = proj_frame(&r.trunk_pose).inverse() * r.ee_pose;
    let end = targets.sample_for_path(rng, &init, &r.trunk_pose, planner, level);
    let duration = uniform_in(rng, planner.duration_s);
    let hold_s = uniform_in(rng, planner.hold_s);
    (EeTrajectory::new(init, end, duration), hold_s)
}

impl EnvTask {
    /// Advances the command timer and the trajectory clock by one control step of `cdt`
    /// seconds; redraws the command or the trajectory (from readout `r`, at `levels`) where it
    /// expired.
    pub(super) fn advance_commands(
        &mut self,
        r: &Readout,
        cfg: &LocoManipConfig,
        levels: &DrawLevels,
        targets: &TargetSampler,
        cdt: Real,
    ) {
        self.command_timer -= cdt;
        if self.command_timer <= 0.0 {
            self.command = sample_command(
                &levels.commands,
                cfg.commands.zero_probability,
                &mut self.rng,
            );
            self.command_timer = cfg.commands.resample_s;
        }
        self.trajectory_t += cdt;
        if self.trajectory_t >= self.trajectory.duration + self.hold_s {
            (self.trajectory, self.hold_s) =
                next_trajectory(r, &cfg.planner, targets, levels.target, &mut self.rng);
            self.trajectory_t = 0.0;
        }
    }
}
