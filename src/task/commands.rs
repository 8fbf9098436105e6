//! The commands of one env: the base-velocity command (drawn per `resample_s`) and the EE
//! reference trajectory (a cubic SE(3) path in {Proj}, drawn when the last one and its hold
//! ended).

use super::config::{CommandCurriculum, CommandOptions, GatedCommandCurriculum, LocoManipConfig};
use super::planner::{EeTrajectory, PlannerOptions, TargetSampler, proj_frame, uniform_in};
use super::rewards::VelocityCommand;
use super::state::EnvTask;
use crate::math::Real;
use crate::sim::Readout;
use rand::Rng;
use serde::{Deserialize, Serialize};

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
    /// Probability that a command draw is the zero command ([`zero_command_probability`]).
    pub zero_probability: Real,
}

impl DrawLevels {
    /// The levels after `iteration` training iterations; `target` as given (the env starts at
    /// 1 before the runner reports progress).
    pub fn at(cfg: &LocoManipConfig, iteration: usize, target: Real) -> DrawLevels {
        DrawLevels {
            target,
            commands: command_ranges(&cfg.commands, iteration),
            zero_probability: zero_command_probability(&cfg.commands, iteration),
        }
    }
}

/// The scheduled curriculum's level after `iteration` training iterations:
/// `λ = (iteration − s) / (e − s)` clamped to \[0, 1\] (0 without a curriculum; 1 from
/// `e = end_iteration` on, and at once where `e = s = start_iteration`).
fn schedule_level(c: &CommandCurriculum, iteration: usize) -> Real {
    if !c.enabled || iteration < c.start_iteration {
        0.0
    } else if iteration >= c.end_iteration {
        1.0
    } else {
        (iteration - c.start_iteration) as Real / (c.end_iteration - c.start_iteration) as Real
    }
}

/// The probability of the zero command after `iteration` training iterations: `options`'
/// `zero_probability` `p₀`, or, where the scheduled curriculum sets a final `p₁`,
/// `p₀ + λ (p₁ − p₀)` at the curriculum's level `λ` (the ranges' window).
pub fn zero_command_probability(options: &CommandOptions, iteration: usize) -> Real {
    let p0 = options.zero_probability;
    match options.curriculum.zero_probability {
        Some(p1) if options.curriculum.enabled => {
            let l = schedule_level(&options.curriculum, iteration);
            if l >= 1.0 { p1 } else { p0 + l * (p1 - p0) }
        }
        _ => p0,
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
    let l = schedule_level(c, iteration);
    let last = CommandRanges {
        vx: c.vx,
        vy: c.vy,
        wz: c.wz,
    };
    ranges_at_level(base, last, l)
}

/// The ranges of the gated curriculum at level `level` (those of `options` at 0, its final
/// ranges at 1).
pub fn gated_ranges(options: &CommandOptions, level: Real) -> CommandRanges {
    let g = &options.gated;
    ranges_at_level(
        CommandRanges {
            vx: options.vx,
            vy: options.vy,
            wz: options.wz,
        },
        CommandRanges {
            vx: g.vx,
            vy: g.vy,
            wz: g.wz,
        },
        level,
    )
}

/// The ranges at level `λ ∈ [0, 1]` between `base` and `last`, each end linear in `λ`.
pub fn ranges_at_level(base: CommandRanges, last: CommandRanges, level: Real) -> CommandRanges {
    let l = level.clamp(0.0, 1.0);
    let lerp = |a: [Real; 2], b: [Real; 2]| {
        if l >= 1.0 {
            b
        } else {
            [a[0] + l * (b[0] - a[0]), a[1] + l * (b[1] - a[1])]
        }
    };
    CommandRanges {
        vx: lerp(base.vx, last.vx),
        vy: lerp(base.vy, last.vy),
        wz: lerp(base.wz, last.wz),
    }
}

/// What the episodes that ended in one iteration tell the gated curriculum: the sum of their
/// per-step velocity-tracking rewards and their count.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GateTally {
    /// Σ over the ended episodes of their mean per-step velocity-tracking reward.
    pub sum: Real,
    /// Ended episodes.
    pub episodes: usize,
}

/// The gated curriculum's level after an iteration whose ended episodes are `tally`: `level +
/// step` (at most 1) when `iteration ≥ start_iteration`, at least `min_episodes` ended and
/// their mean reached `threshold`; `level` otherwise (it never falls).
pub fn gated_level(
    gate: &GatedCommandCurriculum,
    level: Real,
    tally: GateTally,
    iteration: usize,
) -> Real {
    let passed = iteration >= gate.start_iteration
        && tally.episodes >= gate.min_episodes.max(1)
        && tally.sum / tally.episodes as Real >= gate.threshold;
    if passed {
        let next = level + gate.step;
        // Ten steps of 0.1 sum to 0.999…9: within rounding of the end is the end.
        if next >= 1.0 - 1e-9 { 1.0 } else { next }
    } else {
        level
    }
}

/// The gated curriculum's state in an env: the level, the tally of the iteration in progress,
/// and the iteration it was last advanced for (so a repeated call changes nothing).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GateState {
    /// `λ ∈ [0, 1]`.
    pub level: Real,
    /// The ended episodes of the iteration in progress.
    pub tally: GateTally,
    /// The iteration whose progress was last reported.
    pub iteration: usize,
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
            self.command = sample_command(&levels.commands, levels.zero_probability, &mut self.rng);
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
