//! The observation groups of the paper's Table I, as named items with fixed dimensions (the
//! built-in robot's; [`actor_items`] and [`critic_items`] size them for another joint count).
//!
//! An observation vector is written item by item through an [`ObsWriter`], which checks every
//! item's name and length against the layout, so nothing is sliced by magic offsets; readers
//! find an item with [`item_range`].

use crate::error::{Error, Result};
use crate::math::{NnReal, Real};

/// One named observation item.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ObsItem {
    /// Name, as in Table I.
    pub name: &'static str,
    /// Dimension.
    pub dim: usize,
}

const fn item(name: &'static str, dim: usize) -> ObsItem {
    ObsItem { name, dim }
}

/// The actor's sensor items (noise and latency applied), in the order the actor writes them
/// after `command`. Component orders: `roll_pitch` (roll, pitch) \[rad\]; `joint_pos` `q − q_nom`
/// and `joint_vel` `q̇` in actuated-joint order (the model's joint order: on the built-in robot
/// 12 legs FR, FL, RR, RL × hip, thigh, calf, then the arm's 6; a URDF robot's as its file lists
/// them, `robot.json`'s `joints`) \[rad, rad/s\]; `trunk_lin_vel` (vx, vy, vz) and `trunk_ang_vel` (ωx, ωy, ωz) in
/// the trunk frame \[m/s, rad/s\]; `ee_pose_body` (x, y, z, then the rotation vector `log R`) of
/// the EE in the trunk frame \[m, rad\].
pub const SENSOR_ITEMS: [ObsItem; 6] = [
    item("roll_pitch", 2),
    item("joint_pos", 18),
    item("joint_vel", 18),
    item("trunk_lin_vel", 3),
    item("trunk_ang_vel", 3),
    item("ee_pose_body", 6),
];

/// The actor's observations (Table I, 77 values; noise and latency applied): `command`
/// (vx, vy, ωz of the velocity command, then the planned EE pose in the trunk frame as
/// x, y, z, `log R`), the [`SENSOR_ITEMS`], and `last_action` (the 18 clipped actions of the
/// last step).
pub const ACTOR_ITEMS: [ObsItem; 8] = [
    item("command", 9),
    SENSOR_ITEMS[0],
    SENSOR_ITEMS[1],
    SENSOR_ITEMS[2],
    SENSOR_ITEMS[3],
    SENSOR_ITEMS[4],
    SENSOR_ITEMS[5],
    item("last_action", 18),
];

/// The critic's privileged observations (Table I, 230 values; exact, no noise or latency).
/// Component orders: `command` as the actor's; `joint_states` `q − q_nom`, `q̇`, `τ`, `τ̇` (18
/// each, actuated-joint order); `planned_ee_twist` the reference's body twist (ω, v);
/// `desired_arm_q` Algorithm 1's `^{ideal}q` (arm chain order); `ik_status` FS (1 or 0);
/// `trunk_lin_vel`, `trunk_ang_vel` (trunk frame); `action_history` `a_t`, `a_{t−1}`; the foot
/// items per foot FR, FL, RR, RL (`foot_position` x, y, z in the trunk frame); the
/// disturbances (force x, y, z, then torque x, y, z, trunk frame); `ee_pose_body` as the
/// actor's; `ee_lin_vel`, `ee_ang_vel` (the EE frame origin's velocity and the EE's angular
/// velocity, trunk frame); `arm_link_masses` (simulated, randomization applied);
/// `arm_jacobian` the arm's 6×6 space Jacobian, row-major, rows (ω, v) (6×n for an arm of n
/// joints, [`critic_items`]).
pub const CRITIC_ITEMS: [ObsItem; 20] = [
    item("command", 9),
    item("joint_states", 72),
    item("planned_ee_twist", 6),
    item("desired_arm_q", 6),
    item("ik_status", 1),
    item("trunk_lin_vel", 3),
    item("trunk_ang_vel", 3),
    item("action_history", 36),
    item("foot_clearance", 4),
    item("foot_period", 4),
    item("foot_position", 12),
    item("foot_slip", 4),
    item("foot_touchdown_impulse", 4),
    item("trunk_disturbance", 6),
    item("ee_pose_body", 6),
    item("ee_lin_vel", 3),
    item("ee_ang_vel", 3),
    item("ee_disturbance", 6),
    item("arm_link_masses", 6),
    item("arm_jacobian", 36),
];

/// The actor's items for a robot with `joints` actuated joints of which `arm` are the arm's:
/// [`ACTOR_ITEMS`] with the joint items (`joint_pos`, `joint_vel`, `last_action`) `joints`
/// long, so `23 + 3 · joints` values (77 for the Aliengo + Z1's 18).
pub fn actor_items(joints: usize, _arm: usize) -> Vec<ObsItem> {
    ACTOR_ITEMS
        .iter()
        .map(|it| match it.name {
            "joint_pos" | "joint_vel" | "last_action" => item(it.name, joints),
            _ => *it,
        })
        .collect()
}

/// The critic's items for a robot with `joints` actuated joints of which `arm` are the arm's:
/// [`CRITIC_ITEMS`] with `joint_states` `4 · joints`, `action_history` `2 · joints`,
/// `desired_arm_q` and `arm_link_masses` `arm`, `arm_jacobian` `6 · arm` long (230 for the
/// Aliengo + Z1's 18 and 6).
pub fn critic_items(joints: usize, arm: usize) -> Vec<ObsItem> {
    CRITIC_ITEMS
        .iter()
        .map(|it| match it.name {
            "joint_states" => item(it.name, 4 * joints),
            "action_history" => item(it.name, 2 * joints),
            "desired_arm_q" | "arm_link_masses" => item(it.name, arm),
            "arm_jacobian" => item(it.name, 6 * arm),
            _ => *it,
        })
        .collect()
}

/// Total dimension of a layout.
pub const fn layout_dim(items: &[ObsItem]) -> usize {
    let mut n = 0;
    let mut i = 0;
    while i < items.len() {
        n += items[i].dim;
        i += 1;
    }
    n
}

/// The index range of item `name` in a layout.
pub fn item_range(items: &[ObsItem], name: &str) -> Option<std::ops::Range<usize>> {
    let mut start = 0;
    for it in items {
        if it.name == name {
            return Some(start..start + it.dim);
        }
        start += it.dim;
    }
    None
}

/// Appends the items of one layout, in order, to an observation buffer.
pub struct ObsWriter<'a> {
    items: &'a [ObsItem],
    out: &'a mut Vec<NnReal>,
    next: usize,
    start_len: usize,
}

impl<'a> ObsWriter<'a> {
    /// A writer appending to `out`.
    pub fn new(items: &'a [ObsItem], out: &'a mut Vec<NnReal>) -> Self {
        let start_len = out.len();
        ObsWriter {
            items,
            out,
            next: 0,
            start_len,
        }
    }

    /// Writes the next item; its name and length must match the layout.
    pub fn push(&mut self, name: &str, values: &[Real]) -> Result<()> {
        let Some(expected) = self.items.get(self.next) else {
            return Err(Error::InvalidArgument {
                what: format!("observation item '{name}'"),
                message: "the layout has no more items".into(),
            });
        };
        if expected.name != name {
            return Err(Error::InvalidArgument {
                what: format!("observation item '{name}'"),
                message: format!("the layout expects '{}' here", expected.name),
            });
        }
        if values.len() != expected.dim {
            return Err(Error::len_mismatch(
                format!("observation item '{name}'"),
                expected.dim,
                values.len(),
            ));
        }
        self.out.extend(values.iter().map(|&v| v as NnReal));
        self.next += 1;
        Ok(())
    }

    /// Checks that every item was written.
    pub fn finish(self) -> Result<()> {
        if self.next != self.items.len() {
            return Err(Error::InvalidArgument {
                what: "observation".into(),
                message: format!(
                    "only {} of {} items written (next: '{}')",
                    self.next,
                    self.items.len(),
                    self.items[self.next].name
                ),
            });
        }
        debug_assert_eq!(self.out.len() - self.start_len, layout_dim(self.items));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_sized_layouts_of_the_built_in_counts_are_table_one() {
        assert_eq!(super::actor_items(18, 6), super::ACTOR_ITEMS.to_vec());
        assert_eq!(super::critic_items(18, 6), super::CRITIC_ITEMS.to_vec());
    }

    use super::*;

    #[test]
    fn table_one_dimensions() {
        assert_eq!(layout_dim(&ACTOR_ITEMS), 77);
        assert_eq!(layout_dim(&CRITIC_ITEMS), 230);
        assert_eq!(item_range(&ACTOR_ITEMS, "last_action"), Some(59..77));
        assert_eq!(item_range(&CRITIC_ITEMS, "arm_jacobian"), Some(194..230));
        assert_eq!(item_range(&ACTOR_ITEMS, "roll_pitch"), Some(9..11));
        assert_eq!(item_range(&ACTOR_ITEMS, "ee_pose_body"), Some(53..59));
    }

    #[test]
    fn writer_checks_names_and_lengths() {
        let mut v = Vec::new();
        let mut w = ObsWriter::new(&ACTOR_ITEMS, &mut v);
        assert!(w.push("roll_pitch", &[0.0; 2]).is_err());
        assert!(w.push("command", &[0.0; 8]).is_err());
        w.push("command", &[0.0; 9]).unwrap();
        assert!(w.finish().is_err());
    }
}
