//! The observation layouts against the paper's Table I ("Observations"), transcribed here row
//! by row as the paper prints them: every row maps to the library item (or items) that carry
//! it, in order, dimension by dimension, so the layouts' totals follow from the table instead
//! of being restated.
//!
//! The library differs from the table in one way, named below ([`SPLIT_TWISTS`]): each of the
//! table's three 6-D twists is written as two 3-D items (linear and angular velocity). The
//! optional `soft_lean` item (the library's extension, off by default) is not in the table and
//! not in the default layouts.

use pfg::rl::VecEnv;
use pfg::task::observations::layout_dim;
use pfg::task::{ACTOR_ITEMS, CRITIC_ITEMS, LocoManip, ObsItem};

/// The actor's rows of Table I: (row as printed, dimension).
const PAPER_ACTOR: [(&str, usize); 7] = [
    ("command(body velocity and target pose in body frame)", 9),
    ("quadruped body's roll and pitch angles", 2),
    ("noisy joint position", 18),
    ("noisy joint velocity", 18),
    ("noisy quadruped body's twist", 6),
    ("noisy end-effector pose under body frame", 6),
    ("last output action", 18),
];

/// The critic's rows of Table I: (row as printed, dimension).
const PAPER_CRITIC: [(&str, usize); 18] = [
    ("command(body velocity and target pose in body frame)", 9),
    ("joint states(position, velocity, torque, torque rate)", 72),
    ("the planned end-effector twist", 6),
    ("the desired manipulator joint position", 6),
    ("inverse kinematics solver status", 1),
    ("quadruped body twist", 6),
    ("action history", 36),
    ("foot clearance", 4),
    ("foot period", 4),
    ("foot position", 12),
    ("foot slip", 4),
    ("foot touchdown impulse", 4),
    ("torso disturbance", 6),
    ("end-effector pose under body frame", 6),
    ("end-effector twist", 6),
    ("end-effector disturbance", 6),
    ("manipulator links' mass", 6),
    ("manipulator's jacobian matrix", 36),
];

/// Rows that are one library item each: (row, item name).
const ONE_TO_ONE: [(&str, &str); 21] = [
    (
        "command(body velocity and target pose in body frame)",
        "command",
    ),
    ("quadruped body's roll and pitch angles", "roll_pitch"),
    ("noisy joint position", "joint_pos"),
    ("noisy joint velocity", "joint_vel"),
    ("noisy end-effector pose under body frame", "ee_pose_body"),
    ("last output action", "last_action"),
    (
        "joint states(position, velocity, torque, torque rate)",
        "joint_states",
    ),
    ("the planned end-effector twist", "planned_ee_twist"),
    ("the desired manipulator joint position", "desired_arm_q"),
    ("inverse kinematics solver status", "ik_status"),
    ("action history", "action_history"),
    ("foot clearance", "foot_clearance"),
    ("foot period", "foot_period"),
    ("foot position", "foot_position"),
    ("foot slip", "foot_slip"),
    ("foot touchdown impulse", "foot_touchdown_impulse"),
    ("torso disturbance", "trunk_disturbance"),
    ("end-effector pose under body frame", "ee_pose_body"),
    ("end-effector disturbance", "ee_disturbance"),
    ("manipulator links' mass", "arm_link_masses"),
    ("manipulator's jacobian matrix", "arm_jacobian"),
];

/// Rows the library writes as several items, in this order (the documented difference from
/// the table): each twist of the table is two items, the linear velocity and then the angular
/// velocity, 3 values each. The planned EE twist stays one item (ordered ω, v).
const SPLIT_TWISTS: [(&str, [&str; 2]); 3] = [
    (
        "noisy quadruped body's twist",
        ["trunk_lin_vel", "trunk_ang_vel"],
    ),
    ("quadruped body twist", ["trunk_lin_vel", "trunk_ang_vel"]),
    ("end-effector twist", ["ee_lin_vel", "ee_ang_vel"]),
];

/// The library items a row maps to.
fn library_items(row: &str) -> Vec<&'static str> {
    if let Some((_, name)) = ONE_TO_ONE.iter().find(|(r, _)| *r == row) {
        return vec![name];
    }
    if let Some((_, names)) = SPLIT_TWISTS.iter().find(|(r, _)| *r == row) {
        return names.to_vec();
    }
    panic!("Table I row '{row}' has no mapping");
}

/// Walks `items` along the table's `rows`: each row's items must come next, in order, with
/// their dimensions adding up to the row's; split rows must be 3 + 3. Returns the number of
/// rows that were split.
fn check_against_table(table: &str, rows: &[(&str, usize)], items: &[ObsItem]) -> usize {
    let mut next = 0;
    let mut split = 0;
    for &(row, dim) in rows {
        let names = library_items(row);
        let got = &items[next..(next + names.len()).min(items.len())];
        assert_eq!(
            got.iter().map(|i| i.name).collect::<Vec<_>>(),
            names,
            "{table} row '{row}': the library has {got:?} here"
        );
        assert_eq!(
            got.iter().map(|i| i.dim).sum::<usize>(),
            dim,
            "{table} row '{row}' is {dim}-D, the library's {got:?}"
        );
        if names.len() > 1 {
            assert!(
                got.iter().all(|i| i.dim == 3),
                "{table} row '{row}': a twist splits into 3 + 3, got {got:?}"
            );
            split += 1;
        }
        next += names.len();
    }
    assert_eq!(
        next,
        items.len(),
        "{table}: items beyond Table I: {:?}",
        &items[next..]
    );
    split
}

#[test]
fn actor_items_are_table_one_row_by_row() {
    let split = check_against_table("actor", &PAPER_ACTOR, &ACTOR_ITEMS);
    assert_eq!(split, 1, "only the body twist is split");
    let paper: usize = PAPER_ACTOR.iter().map(|r| r.1).sum();
    assert_eq!(layout_dim(&ACTOR_ITEMS), paper, "Table I's actor total");
}

#[test]
fn critic_items_are_table_one_row_by_row() {
    let split = check_against_table("critic", &PAPER_CRITIC, &CRITIC_ITEMS);
    assert_eq!(split, 2, "only the body and EE twists are split");
    let paper: usize = PAPER_CRITIC.iter().map(|r| r.1).sum();
    assert_eq!(layout_dim(&CRITIC_ITEMS), paper, "Table I's critic total");
}

#[test]
fn every_mapping_is_used_and_the_table_has_its_printed_row_counts() {
    // The table's multirow spans: 7 actor rows, 18 critic rows.
    assert_eq!((PAPER_ACTOR.len(), PAPER_CRITIC.len()), (7, 18));
    let rows: Vec<&str> = PAPER_ACTOR
        .iter()
        .chain(&PAPER_CRITIC)
        .map(|r| r.0)
        .collect();
    for (row, _) in &ONE_TO_ONE {
        assert!(
            rows.contains(row),
            "mapping for a row not in the table: {row}"
        );
    }
    for (row, _) in &SPLIT_TWISTS {
        assert!(rows.contains(row), "split of a row not in the table: {row}");
    }
}

#[test]
fn default_env_observes_exactly_table_one() {
    let mut env = LocoManip::new(pfg::task::LocoManipConfig::default(), 2).unwrap();
    assert_eq!(env.actor_layout(), ACTOR_ITEMS);
    assert_eq!(env.critic_layout(), CRITIC_ITEMS);
    let actor: usize = PAPER_ACTOR.iter().map(|r| r.1).sum();
    let critic: usize = PAPER_CRITIC.iter().map(|r| r.1).sum();
    assert_eq!(
        (env.spec().actor_obs, env.spec().critic_obs),
        (actor, critic)
    );
    let obs = env.reset(0).unwrap();
    assert_eq!((obs.actor.len(), obs.critic.len()), (2 * actor, 2 * critic));
}
