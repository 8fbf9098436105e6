//! Terminations and time-outs, as pure functions of the readout and the episode length.

use super::config::TerminationOptions;
use crate::sim::Readout;

/// The robot fell: |roll| or |pitch| past its bound, the trunk below `min_height`, or (when
/// `trunk_contact`) the trunk touching the ground. Ends the episode as terminal.
pub fn fell(r: &Readout, t: &TerminationOptions) -> bool {
    r.roll.abs() > t.max_roll
        || r.pitch.abs() > t.max_pitch
        || r.trunk_pose.translation.z < t.min_height
        || (t.trunk_contact && r.collisions.trunk_ground > 0)
}

/// The episode reached its length (`max_steps` control steps; 0: no limit) without a fall:
/// a truncation, which the learner bootstraps from the final observation.
pub fn timed_out(fell: bool, steps: usize, max_steps: usize) -> bool {
    !fell && max_steps > 0 && steps >= max_steps
}
