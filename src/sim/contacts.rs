//! Contacts: collision groups and collider tags, the foot state machine ([`advance_foot`], a
//! pure function), the feet's ground impulses and touching test, and the counts of undesired
//! collisions (trunk and links on the ground, the arm on the body).

use super::robot::BodyClass;
use super::state::CollisionCounts;
use super::world::World;
use crate::math::Real;
use rapier3d::prelude::*;

/// Collision group bits.
pub(super) const G_GROUND: Group = Group::GROUP_1;
pub(super) const G_TRUNK: Group = Group::GROUP_2;
pub(super) const G_LEG: Group = Group::GROUP_3;
pub(super) const G_ARM: Group = Group::GROUP_4;
pub(super) const G_FOOT: Group = Group::GROUP_5;

/// Collider tag stored in `user_data`: `body + 1` in the low bits, then the flags.
pub(super) const TAG_FOOT: u128 = 1 << 64;
pub(super) const TAG_GROUND: u128 = 1 << 65;

/// Per-foot bookkeeping across control steps.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FootMemory {
    /// In contact at the end of the last control step.
    pub contact: bool,
    /// Time since the last lift-off, 0 while in contact \[s\].
    pub air_time: Real,
    /// Time since the last touchdown, 0 while in the air \[s\].
    pub contact_time: Real,
}

/// One control step of the foot state machine.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FootStep {
    /// The memory after the step.
    pub memory: FootMemory,
    /// `Some(air time)` when the foot touched down in this step: the flight that just ended,
    /// this step included \[s\].
    pub touchdown: Option<Real>,
}

/// Advances the foot state machine by one control step of `dt` seconds given whether the foot
/// touches the ground at its end: in contact, the contact time grows and the air time is 0 (a
/// touchdown restarts the contact time and reports the flight's length); in the air, the air
/// time grows and the contact time is 0.
pub fn advance_foot(memory: FootMemory, touching: bool, dt: Real) -> FootStep {
    let mut m = memory;
    let mut touchdown = None;
    if touching {
        if !memory.contact {
            touchdown = Some(memory.air_time + dt);
            m.contact_time = 0.0;
        }
        m.contact_time += dt;
        m.air_time = 0.0;
    } else {
        m.air_time += dt;
        m.contact_time = 0.0;
    }
    m.contact = touching;
    FootStep {
        memory: m,
        touchdown,
    }
}

/// A contact point this close \[m\] (or pushing) counts as touching: a foot in contact, and a
/// foot that starts a world on the ground.
pub const CONTACT_DISTANCE: Real = 1e-3;

impl World {
    /// Adds this substep's ground impulses of each foot to `impulse` (one entry per foot).
    pub(super) fn add_foot_impulses(&self, impulse: &mut [Real]) {
        for (fi, &c) in self.foot_colliders.iter().enumerate() {
            if let Some(pair) = self.physics.narrow_phase.contact_pair(self.ground, c) {
                for m in pair.manifolds() {
                    for p in &m.points {
                        impulse[fi] += p.data.impulse as Real;
                    }
                }
            }
        }
    }

    /// Whether foot `fi` touches the ground: a contact point within [`CONTACT_DISTANCE`] or
    /// pushing.
    pub(super) fn foot_touching(&self, fi: usize) -> bool {
        let Some(pair) = self
            .physics
            .narrow_phase
            .contact_pair(self.ground, self.foot_colliders[fi])
        else {
            return false;
        };
        pair.manifolds().iter().any(|m| {
            m.points
                .iter()
                .any(|p| p.dist <= CONTACT_DISTANCE as f32 || p.data.impulse > 0.0)
        })
    }

    pub(super) fn collisions(&self) -> CollisionCounts {
        let depth = self.options.collision_depth as f32;
        let class = |c: ColliderHandle| -> Option<(bool, bool, BodyClass)> {
            let tag = self.physics.colliders.get(c)?.user_data;
            if tag & TAG_GROUND != 0 {
                return Some((true, false, BodyClass::Trunk));
            }
            let body = (tag & 0xffff_ffff) as usize;
            let cls = self.robot.bodies.get(body.checked_sub(1)?)?.class;
            Some((false, tag & TAG_FOOT != 0, cls))
        };
        let mut counts = CollisionCounts::default();
        for pair in self.physics.narrow_phase.contact_pairs() {
            let n: u32 = pair
                .manifolds()
                .iter()
                .map(|m| {
                    m.points
                        .iter()
                        .filter(|p| p.dist < -depth || p.data.impulse > 0.0)
                        .count() as u32
                })
                .sum();
            if n == 0 {
                continue;
            }
            let (Some(a), Some(b)) = (class(pair.collider1), class(pair.collider2)) else {
                continue;
            };
            let (ground_a, foot_a, ca) = a;
            let (ground_b, foot_b, cb) = b;
            if foot_a || foot_b {
                continue;
            }
            if ground_a || ground_b {
                let other = if ground_a { cb } else { ca };
                if other == BodyClass::Trunk {
                    counts.trunk_ground += n;
                } else {
                    counts.link_ground += n;
                }
            } else if ca == BodyClass::Arm || cb == BodyClass::Arm {
                counts.arm_body += n;
            }
        }
        counts
    }
}
