//! Your own robot from URDF files: the `[robot]` section on the Unitree Go2 with the Z1 on its
//! trunk (meshes as hulls and foot spheres, the stance, Table I's sizes), the vendor Aliengo +
//! Z1 with its missing gripper meshes, and one clear error per kind of bad input.

mod common;

use common::{quiet_task_cfg, vendor_file};
use pfg::config::TrainConfig;
use pfg::kinematics::MissingMeshes;
use pfg::math::Real;
use pfg::rl::VecEnv;
use pfg::sim::SimOptions;
use pfg::sim::checks::{quiet_batch_of, stance_of};
use pfg::task::robot::foot_positions;
use pfg::task::{LocoManip, RobotConfig};
use std::path::PathBuf;

/// The Go2 + Z1 of `configs/go2_z1.toml`, with the vendor paths found by `vendor_file`.
fn go2_z1(test: &str) -> Option<RobotConfig> {
    let base = vendor_file("go2/go2.urdf", test)?;
    let arm = vendor_file("z1/z1.urdf", test)?;
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/go2_z1.toml"))
        .unwrap();
    let mut cfg = TrainConfig::from_toml_str(&text, "configs/go2_z1.toml", &[]).unwrap();
    cfg.robot.base = Some(base);
    cfg.robot.arm = Some(arm);
    Some(cfg.robot)
}

fn err(r: &RobotConfig) -> String {
    match r.load() {
        Ok(_) => panic!("expected an error for {r:?}"),
        Err(e) => e.to_string(),
    }
}

/// A copy of a vendor file with `from` replaced by `to`, in a fresh temporary folder (so its
/// relative mesh paths find nothing, unless the test copies them too).
fn edited_copy(src: &PathBuf, name: &str, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(src).unwrap();
    assert!(text.contains(from), "{from} not in {}", src.display());
    let dir = std::env::temp_dir().join(format!("pfg_robot_{}_{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(src.file_name().unwrap());
    std::fs::write(&p, text.replacen(from, to, 1)).unwrap();
    p
}

#[test]
fn go2_z1_loads_its_meshes_as_hulls_and_foot_spheres_with_table_one_sizes() {
    let Some(r) = go2_z1("go2_z1_loads_its_meshes_as_hulls_and_foot_spheres_with_table_one_sizes")
    else {
        return;
    };
    let robot = r.load().unwrap().expect("a URDF robot");
    let m = &robot.report.meshes;
    assert!(m.dropped.is_empty(), "{:?}", m.dropped);
    assert_eq!(m.foot_spheres.len(), 4, "{:?}", m.foot_spheres);
    for (link, radius) in &m.foot_spheres {
        // The Go2's foot is a ball of about 2 cm radius.
        assert!((0.015..0.03).contains(radius), "{link}: {radius}");
    }
    // Base, the two rear hips (the front hips carry no collision), 4 thighs, 8 calf parts.
    assert_eq!(m.hulls.len(), 15, "{:?}", m.hulls);
    // The Go2 (16.085 kg with its rotors) and the Z1 without gripper (4.419 kg): the sums of the
    // URDFs' <mass> entries.
    let go2: Real = pfg::kinematics::RobotModel::from_urdf_file(r.base.as_ref().unwrap())
        .unwrap()
        .total_mass();
    let z1: Real = pfg::kinematics::RobotModel::from_urdf_file(r.arm.as_ref().unwrap())
        .unwrap()
        .total_mass();
    assert!((robot.report.mass - (go2 + z1)).abs() < 1e-9);
    assert!(
        (go2 - 16.085).abs() < 1e-9 && (z1 - 4.41872026).abs() < 1e-9,
        "{go2} {z1}"
    );
    // The Go2's leg efforts (23.7, 23.7, 45.43 N·m) against the Aliengo's (35.278, 35.278,
    // 44.4): the leg gains scale by their mean ratio; the arm is the Z1 on both.
    let ratio = (23.7 + 23.7 + 45.43) / (35.278 + 35.278 + 44.4);
    assert!((robot.report.leg_gains.kp - 80.0 * ratio).abs() < 1e-6);
    assert!((robot.report.arm_gains.kp - 40.0).abs() < 1e-9);

    let env = LocoManip::for_robot(quiet_task_cfg(), 2, &r).unwrap();
    assert_eq!(env.spec().actor_obs, 77);
    assert_eq!(env.spec().critic_obs, 230);
    assert_eq!(env.spec().actions, 18);
    assert_eq!(env.q_nominal(), &robot.report.nominal_q[..]);
    // The symmetry option's mirror maps come from this model: FL ↔ FR, RL ↔ RR, each an
    // involution of the right size.
    let maps = env.mirror_maps().unwrap();
    maps.validate(77, 230, 18).unwrap();
    let names = &env.action_map().joint_names;
    for (k, &src) in maps.actions.sources().iter().enumerate() {
        let (a, b) = (&names[k], &names[src]);
        let swapped = a.replace("FL_", "FR_").replace("RL_", "RR_");
        let swapped_back = a.replace("FR_", "FL_").replace("RR_", "RL_");
        assert!(b == a || *b == swapped || *b == swapped_back, "{a} ↔ {b}");
    }
    // FS runs on the URDF's chain, mounted where the config puts it.
    let fs = env.arm_feasibility();
    assert_eq!(
        fs.chain().joint_names(),
        ["joint1", "joint2", "joint3", "joint4", "joint5", "joint6"]
    );
    let mount = fs.mount().translation.vector;
    assert!(
        (mount - pfg::math::Vec3::new(0.08, 0.0, 0.057)).norm() < 1e-12,
        "{mount:?}"
    );
}

#[test]
fn go2_z1_stands_ten_seconds_within_a_centimetre_on_its_feet() {
    let Some(r) = go2_z1("go2_z1_stands_ten_seconds_within_a_centimetre_on_its_feet") else {
        return;
    };
    let robot = r.load().unwrap().unwrap();
    let mut sim = SimOptions::default();
    sim.pd.leg = robot.report.leg_gains;
    sim.pd.arm = robot.report.arm_gains;
    let batch = quiet_batch_of(
        robot.sim.clone(),
        Some(robot.report.nominal_q.clone()),
        &sim,
        1,
        0.005,
    )
    .unwrap();
    let s = stance_of(batch, 10.0).unwrap();
    // Held: the trunk within 1 cm (height and sideways) over the last 5 s, the feet planted,
    // nothing else touching, the feet carrying m·g within 5 %.
    assert!(s.height_drift < 0.01 && s.xy_drift < 0.01, "{s:?}");
    assert!((s.force_ratio - 1.0).abs() < 0.05, "{s:?}");
    assert!(s.feet_planted && s.collisions == 0, "{s:?}");
    // The PD sag under the robot's weight, against the built-in Aliengo + Z1 at its gains.
    let builtin = pfg::sim::checks::stance(&SimOptions::default(), 10.0).unwrap();
    let (sag, builtin_sag) = (
        s.nominal_height - s.height,
        builtin.nominal_height - builtin.height,
    );
    eprintln!("stance sag: Go2 + Z1 {sag:.4} m, Aliengo + Z1 {builtin_sag:.4} m");
    assert!(sag > 0.0 && sag < builtin_sag, "{s:?}");
}

#[test]
fn a_trunk_height_puts_every_foot_under_its_thigh_at_that_height() {
    let Some(mut r) = go2_z1("a_trunk_height_puts_every_foot_under_its_thigh_at_that_height")
    else {
        return;
    };
    r.trunk_height = Some(0.30);
    let robot = r.load().unwrap().unwrap();
    let q = &robot.report.nominal_q;
    let poses = robot.sim.body_poses(q);
    for (foot, p) in robot.sim.feet.iter().zip(foot_positions(&robot.sim, q)) {
        assert!(
            (p.z - foot.radius + 0.30).abs() < 1e-6,
            "{}: {p:?}",
            foot.link
        );
        // The thigh joint's body is the calf's parent.
        let calf_joint = robot.sim.bodies[foot.body].joint.unwrap();
        let thigh_body = robot.sim.joints[calf_joint].parent;
        assert!(
            (p.x - poses[thigh_body].translation.x).abs() < 1e-6,
            "{}",
            foot.link
        );
    }
    r.trunk_height = Some(0.9);
    let e = err(&r);
    assert!(
        e.contains("robot.trunk_height") && e.contains("not reachable"),
        "{e}"
    );
}

#[test]
fn the_vendor_aliengo_z1_names_its_missing_gripper_meshes_or_drops_them() {
    let Some(urdf) = vendor_file(
        "aliengo_z1/aliengo_z1.urdf",
        "the_vendor_aliengo_z1_names_its_missing_gripper_meshes_or_drops_them",
    ) else {
        return;
    };
    let mut r = RobotConfig {
        urdf: Some(urdf),
        frozen_joints: vec!["jointGripper".into()],
        ..RobotConfig::default()
    };
    let e = err(&r);
    assert!(
        e.contains("2 collision mesh file(s) not found")
            && e.contains("link 'gripperStator': 'package://z1_description/meshes/collision/z1_GripperStator.STL'")
            && e.contains("gripperMover")
            && e.contains("missing_meshes = \"drop\""),
        "{e}"
    );
    r.missing_meshes = MissingMeshes::Drop;
    let robot = r.load().unwrap().unwrap();
    let dropped: Vec<&str> = robot
        .report
        .meshes
        .dropped
        .iter()
        .map(|d| d.link.as_str())
        .collect();
    assert_eq!(dropped, ["gripperStator", "gripperMover"]);
    // The vendor file's stance and the built-in's agree joint by joint (the file lists the
    // arm's joints first).
    let builtin = LocoManip::new(quiet_task_cfg(), 1).unwrap();
    let names = &builtin.action_map().joint_names;
    assert_eq!(robot.report.joints.len(), 18);
    for (name, q) in robot.report.joints.iter().zip(&robot.report.nominal_q) {
        let k = names.iter().position(|n| n == name).unwrap();
        assert_eq!(*q, builtin.q_nominal()[k], "{name}");
    }
}

#[test]
fn an_empty_section_is_the_built_in_robot_step_for_step() {
    let mut a = LocoManip::new(quiet_task_cfg(), 2).unwrap();
    let mut b = LocoManip::for_robot(quiet_task_cfg(), 2, &RobotConfig::default()).unwrap();
    let (oa, ob) = (a.reset(7).unwrap(), b.reset(7).unwrap());
    assert_eq!(oa.actor, ob.actor);
    let act = vec![0.1; 2 * 18];
    for _ in 0..5 {
        let (sa, sb) = (a.step(&act).unwrap(), b.step(&act).unwrap());
        assert_eq!(sa.obs.critic, sb.obs.critic);
        assert_eq!(sa.rewards, sb.rewards);
    }
}

#[test]
fn unknown_names_and_layouts_the_task_cannot_map_are_named() {
    let Some(r) = go2_z1("unknown_names_and_layouts_the_task_cannot_map_are_named") else {
        return;
    };
    let with = |f: &dyn Fn(&mut RobotConfig)| {
        let mut c = r.clone();
        f(&mut c);
        err(&c)
    };
    let e = with(&|c| c.feet[1] = "FL_toe".into());
    assert!(
        e.contains("robot.feet") && e.contains("'FL_toe' is not a link"),
        "{e}"
    );
    let e = with(&|c| c.ee_link = "FL_calf".into());
    assert!(
        e.contains("robot.ee_link") && e.contains("does not reach 'FL_calf'"),
        "{e}"
    );
    let e = with(&|c| c.arm_base = "hand".into());
    assert!(
        e.contains("robot.arm_base") && e.contains("'hand' is not a link"),
        "{e}"
    );
    let e = with(&|c| c.frozen_joints = vec!["FL_calf_joint".into()]);
    assert!(
        e.contains("the leg of 'FL_foot' has 2 actuated joints (FL_hip_joint, FL_thigh_joint)"),
        "{e}"
    );
    let e = with(&|c| c.ee_link = "link05".into());
    assert!(
        e.contains("robot.ee_link") && e.contains("every arm joint must be on the chain"),
        "{e}"
    );
    let e = with(&|c| c.mount_link = "trunk".into());
    assert!(
        e.contains("the mount link 'trunk' is not a link of 'go2_description'"),
        "{e}"
    );
    let e = with(&|c| {
        c.stance.insert("FL_knee_joint".into(), 0.1);
    });
    assert!(
        e.contains("robot.stance") && e.contains("'FL_knee_joint'"),
        "{e}"
    );
    let e = with(&|c| c.base = Some("robots/none.urdf".into()));
    assert!(
        e.contains("robot.base") && e.contains("'robots/none.urdf' is not a file"),
        "{e}"
    );
}

#[test]
fn a_massless_moving_link_and_a_missing_mesh_are_errors_naming_the_link() {
    let Some(r) = go2_z1("a_massless_moving_link_and_a_missing_mesh_are_errors_naming_the_link")
    else {
        return;
    };
    let arm = r.arm.clone().unwrap();
    // link03's inertial zeroed: the elbow link moves and weighs nothing.
    let text = std::fs::read_to_string(&arm).unwrap();
    let start = text.find("<link name=\"link03\">").unwrap();
    let open = start + text[start..].find("<inertial>").unwrap();
    let close = open + text[open..].find("</inertial>").unwrap() + "</inertial>".len();
    let dir = std::env::temp_dir().join(format!("pfg_robot_{}_massless", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let massless = dir.join("z1.urdf");
    std::fs::write(&massless, format!("{}{}", &text[..open], &text[close..])).unwrap();
    let mut c = r.clone();
    c.arm = Some(massless);
    let e = err(&c);
    assert!(
        e.contains("link 'link03'") && e.contains("has no mass"),
        "{e}"
    );

    // The Go2 URDF copied away from its collision folder: each of its 19 meshes is named.
    let lone = edited_copy(r.base.as_ref().unwrap(), "lone", "<robot", "<robot");
    let mut c = r.clone();
    c.base = Some(lone);
    let e = err(&c);
    assert!(
        e.contains("19 collision mesh file(s) not found")
            && e.contains("link 'FL_foot': 'package://example-robot-data/robots/go2_description/collisions/foot_convex.stl'"),
        "{e}"
    );
}

#[test]
fn the_section_rejects_mixed_forms_built_in_overrides_and_unknown_fields() {
    // Checked when the config is read, before any file is opened.
    let parse = |toml: &str| {
        TrainConfig::from_toml_str(toml, "test.toml", &[])
            .map(|c| c.robot)
            .unwrap_err()
            .to_string()
    };
    let e = parse("[robot]\nurdf = \"a.urdf\"\nbase = \"b.urdf\"\narm = \"c.urdf\"\n");
    assert!(
        e.contains("robot.urdf") && e.contains("either one combined"),
        "{e}"
    );
    let e = parse("[robot]\nbase = \"b.urdf\"\n");
    assert!(e.contains("robot.arm") && e.contains("go together"), "{e}");
    let e = parse("[robot]\ntrunk_height = 0.3\n");
    assert!(
        e.contains("robot.trunk_height set without robot.urdf"),
        "{e}"
    );
    let e = parse("[robot]\nurdf = \"a.urdf\"\ntrunk_height = -0.3\n");
    assert!(
        e.contains("robot.trunk_height = -0.3: outside (0, 2]"),
        "{e}"
    );
    let e = parse("[robot]\nurdf_path = \"a.urdf\"\n");
    assert!(e.contains("urdf_path"), "{e}");
    let e = parse("[robot]\nurdf = \"a.urdf\"\nmissing_meshes = \"ignore\"\n");
    assert!(e.contains("ignore"), "{e}");
    // The built-in robot: nothing to load.
    assert!(RobotConfig::default().load().unwrap().is_none());
}

#[test]
fn go2_z1_steps_through_the_task_with_its_ik_prior_and_rewards() {
    let Some(r) = go2_z1("go2_z1_steps_through_the_task_with_its_ik_prior_and_rewards") else {
        return;
    };
    let cfg = pfg::task::LocoManipConfig {
        arm_action: pfg::task::ArmAction::IkResidual,
        ..Default::default()
    };
    let mut env = LocoManip::for_robot(cfg, 3, &r).unwrap();
    env.reset(3).unwrap();
    let zeros = vec![0.0; 3 * 18];
    let mut ended = 0;
    for _ in 0..100 {
        let s = env.step(&zeros).unwrap();
        assert!(s.rewards.iter().all(|x| x.is_finite()));
        assert!(s.obs.actor.iter().all(|x| x.is_finite()));
        ended += s.terminated.iter().filter(|&&t| t).count();
    }
    // Standing still under the IK prior for 2 s: nobody falls.
    assert_eq!(ended, 0);
}

#[test]
fn a_seven_joint_arm_sizes_table_one_from_its_joint_count() {
    let Some(urdf) = vendor_file(
        "aliengo_z1/aliengo_z1.urdf",
        "a_seven_joint_arm_sizes_table_one_from_its_joint_count",
    ) else {
        return;
    };
    // The vendor Aliengo + Z1 with its gripper joint driven: the arm chain to the gripper's
    // moving jaw has 7 joints, the robot 19.
    let r = RobotConfig {
        urdf: Some(urdf),
        ee_link: "gripperMover".into(),
        missing_meshes: MissingMeshes::Drop,
        ..RobotConfig::default()
    };
    let mut env = LocoManip::for_robot(quiet_task_cfg(), 2, &r).unwrap();
    assert_eq!(env.spec().actions, 19);
    assert_eq!(env.arm_feasibility().chain().dof(), 7);
    // Actor: 23 + 3 · 19; critic: 230 + 4 + 2 (joint states, action history) + 1 + 1 (desired
    // arm q, arm link masses) + 6 (one more Jacobian column).
    assert_eq!(env.spec().actor_obs, 23 + 3 * 19);
    assert_eq!(env.spec().critic_obs, 230 + 4 + 2 + 1 + 1 + 6);
    let len = |layout: &[pfg::task::ObsItem], name: &str| {
        pfg::task::observations::item_range(layout, name)
            .unwrap()
            .len()
    };
    for (name, n) in [("joint_pos", 19), ("joint_vel", 19), ("last_action", 19)] {
        assert_eq!(len(env.actor_layout(), name), n, "{name}");
    }
    for (name, n) in [
        ("joint_states", 76),
        ("action_history", 38),
        ("desired_arm_q", 7),
        ("arm_link_masses", 7),
        ("arm_jacobian", 42),
    ] {
        assert_eq!(len(env.critic_layout(), name), n, "{name}");
    }
    let maps = env.mirror_maps().unwrap();
    maps.validate(env.spec().actor_obs, env.spec().critic_obs, 19)
        .unwrap();
    env.reset(1).unwrap();
    let zeros = vec![0.0; 2 * 19];
    for _ in 0..20 {
        let s = env.step(&zeros).unwrap();
        assert!(
            s.obs
                .actor
                .iter()
                .chain(&s.obs.critic)
                .all(|x| x.is_finite())
        );
        assert_eq!(env.q_ideal(0).len(), 7);
    }
}

#[test]
fn the_built_in_model_with_its_gripper_driven_is_a_seven_joint_arm_without_files() {
    use pfg::kinematics::{ArmFeasibility, Chain, IkOptions, robots};
    use pfg::sim::{RobotOptions, SimRobot};
    let model = robots::aliengo_z1();
    let robot = SimRobot::new(
        &model,
        &RobotOptions {
            ee_link: "gripperMover".into(),
            frozen_joints: Vec::new(),
            ..RobotOptions::default()
        },
    )
    .unwrap();
    let chain = Chain::from_model(&model, "link00", "gripperMover").unwrap();
    let fs = ArmFeasibility::new(chain, robots::arm_mount(), IkOptions::default()).unwrap();
    let mut env = LocoManip::with_robot(quiet_task_cfg(), 2, robot.clone(), fs).unwrap();
    assert_eq!(
        (
            env.spec().actions,
            env.spec().actor_obs,
            env.spec().critic_obs
        ),
        (19, 80, 244)
    );
    env.reset(2).unwrap();
    let s = env.step(&[0.0; 2 * 19]).unwrap();
    assert!(s.obs.critic.iter().all(|x| x.is_finite()));
    // A chain whose joints are not the arm's, in order, is refused.
    let six = Chain::from_model(&model, "link00", "link06").unwrap();
    let fs6 = ArmFeasibility::new(six, robots::arm_mount(), IkOptions::default()).unwrap();
    let e = LocoManip::with_robot(quiet_task_cfg(), 1, robot, fs6)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("whose joints are its chain's, in order"), "{e}");
}
