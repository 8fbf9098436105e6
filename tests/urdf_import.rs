//! URDF import: the vendor files in `../shared/robots` (skipped with a message when absent), the
//! built-in models against them, and one distinct error per kind of malformed input.

mod common;

use common::{pose_diff, vendor_file};
use pfg::Error;
use pfg::kinematics::{Chain, JointKind, RobotModel, robots};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn assert_same_fk(builtin: &Chain, vendor: &Chain, seed: u64, what: &str) {
    assert_eq!(builtin.dof(), vendor.dof(), "{what}: dof");
    assert_eq!(
        builtin.joint_names(),
        vendor.joint_names(),
        "{what}: joint names"
    );
    assert_eq!(builtin.limits(), vendor.limits(), "{what}: limits");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut worst: f64 = 0.0;
    for _ in 0..1000 {
        let q = vendor.sample_uniform(&mut rng);
        let a = builtin.joint_frames(&q).unwrap();
        let b = vendor.joint_frames(&q).unwrap();
        for (x, y) in a.iter().zip(&b) {
            worst = worst.max(pose_diff(x, y));
        }
    }
    assert!(
        worst <= 1e-9,
        "{what}: built-in and vendor FK differ by {worst:e}"
    );
    for (a, b) in builtin.joints().iter().zip(vendor.joints()) {
        assert_eq!(
            (a.effort, a.velocity),
            (b.effort, b.velocity),
            "{what}: {} effort/velocity",
            a.name
        );
    }
}

/// Every link of the built-in model has the vendor's mass, COM and inertia.
fn assert_same_inertials(builtin: &RobotModel, vendor: &RobotModel) {
    for l in builtin.links() {
        let v = vendor.link(&l.name).unwrap_or_else(|e| panic!("{e}"));
        match (&l.inertial, &v.inertial) {
            (Some(a), Some(b)) => {
                assert!(
                    (a.mass - b.mass).abs() < 1e-12,
                    "{}: mass {} vs {}",
                    l.name,
                    a.mass,
                    b.mass
                );
                assert!((a.com - b.com).amax() < 1e-12, "{}: com", l.name);
                assert!(
                    (a.inertia - b.inertia).amax() < 1e-12,
                    "{}: inertia",
                    l.name
                );
            }
            (a, b) => assert_eq!(a.is_some(), b.is_some(), "{}: inertial presence", l.name),
        }
    }
}

#[test]
fn vendor_z1_matches_builtin() {
    let Some(p) = vendor_file("z1/z1.urdf", "vendor_z1_matches_builtin") else {
        return;
    };
    let vendor = RobotModel::from_urdf_file(&p).unwrap();
    assert_eq!(vendor.root(), "world");
    let vchain = Chain::from_model(&vendor, "link00", "link06").unwrap();
    assert_same_fk(&robots::z1_chain(), &vchain, 1, "z1");
    assert_same_inertials(&robots::z1(), &vendor);
    // The base link can also be the vendor's `world` (a fixed joint folded into the poses).
    let from_world = Chain::from_model(&vendor, "world", "link06").unwrap();
    assert_eq!(from_world.dof(), 6);
    let joint2 = vendor.joint("joint2").unwrap();
    assert_eq!((joint2.damping, joint2.friction), (2.0, 2.0));
}

#[test]
fn vendor_aliengo_feet_match_builtin() {
    let Some(p) = vendor_file("aliengo/aliengo.urdf", "vendor_aliengo_feet_match_builtin") else {
        return;
    };
    let vendor = RobotModel::from_urdf_file(&p).unwrap();
    let builtin = robots::aliengo();
    for (k, leg) in robots::LEGS.into_iter().enumerate() {
        let v = Chain::from_model(&vendor, "trunk", &leg.foot_link()).unwrap();
        assert_eq!(v.joints()[1].kind, JointKind::Continuous);
        assert_same_fk(&robots::leg_chain(leg), &v, 10 + k as u64, leg.prefix());
    }
    assert_same_inertials(&builtin, &vendor);
    assert!((vendor.total_mass() - builtin.total_mass()).abs() < 1e-9);
}

#[test]
fn vendor_aliengo_z1_matches_builtin() {
    let Some(p) = vendor_file(
        "aliengo_z1/aliengo_z1_nomesh.urdf",
        "vendor_aliengo_z1_matches_builtin",
    ) else {
        return;
    };
    let vendor = RobotModel::from_urdf_file(&p).unwrap();
    let builtin = robots::aliengo_z1();
    // Arm seen from the trunk: mount offset plus the six joints.
    let v = Chain::from_model(&vendor, "trunk", "link06").unwrap();
    let b = Chain::from_model(&builtin, "trunk", "link06").unwrap();
    assert_same_fk(&b, &v, 20, "aliengo_z1 arm");
    let vg = Chain::from_model(&vendor, "trunk", "gripperMover").unwrap();
    let bg = Chain::from_model(&builtin, "trunk", "gripperMover").unwrap();
    assert_same_fk(&bg, &vg, 21, "aliengo_z1 gripper");
    for leg in robots::LEGS {
        let v = Chain::from_model(&vendor, "trunk", &leg.foot_link()).unwrap();
        let b = Chain::from_model(&builtin, "trunk", &leg.foot_link()).unwrap();
        assert_same_fk(&b, &v, 22, leg.prefix());
    }
    assert_same_inertials(&builtin, &vendor);
    assert!(
        (vendor.total_mass() - builtin.total_mass()).abs() < 1e-9,
        "{} vs {}",
        vendor.total_mass(),
        builtin.total_mass()
    );
    // The mesh-carrying vendor file parses too (meshes are kept by name).
    if let Some(full) = vendor_file(
        "aliengo_z1/aliengo_z1.urdf",
        "vendor_aliengo_z1_matches_builtin (mesh file)",
    ) {
        let m = RobotModel::from_urdf_file(full).unwrap();
        assert!(
            m.links()
                .iter()
                .flat_map(|l| &l.collisions)
                .any(|c| matches!(c.shape, pfg::kinematics::Shape::Mesh { .. }))
        );
        // The simulator leaves the mesh collisions out and says which (no zero-size stand-ins).
        let sim = pfg::sim::SimRobot::new(&m, &pfg::sim::RobotOptions::default()).unwrap();
        assert!(!sim.dropped_mesh_collisions.is_empty());
        for (link, file) in &sim.dropped_mesh_collisions {
            assert!(m.link(link).is_ok(), "{link}");
            assert!(file.contains("."), "{file}");
        }
        assert!(
            pfg::sim::SimRobot::aliengo_z1()
                .dropped_mesh_collisions
                .is_empty()
        );
        assert!(
            pfg::sim::SimRobot::new(&vendor, &pfg::sim::RobotOptions::default())
                .unwrap()
                .dropped_mesh_collisions
                .is_empty()
        );
    }
}

const TWO_LINK: &str = r#"<robot name="two">
  <link name="base"/>
  <link name="a"><inertial><origin xyz="0.1 0 0" rpy="0 0 1.5707963267948966"/><mass value="2"/>
    <inertia ixx="1" ixy="0" ixz="0" iyy="2" iyz="0" izz="3"/></inertial></link>
  <link name="b"/>
  <link name="side"/>
  <joint name="j1" type="revolute"><origin xyz="0 0 0.5" rpy="0.3 -0.2 0.1"/><parent link="base"/><child link="a"/>
    <axis xyz="0 0 2"/><limit lower="-1" upper="1" effort="10" velocity="2"/></joint>
  <joint name="j2" type="JTYPE"><origin xyz="0.4 0 0"/><parent link="a"/><child link="b"/>
    <axis xyz="0 1 0"/>LIMIT</joint>
  <joint name="j3" type="fixed"><parent link="base"/><child link="side"/></joint>
</robot>"#;

fn two_link(jtype: &str, limit: &str) -> String {
    TWO_LINK.replace("JTYPE", jtype).replace("LIMIT", limit)
}

const LIM: &str = r#"<limit lower="-2" upper="2" effort="5" velocity="1"/>"#;

#[test]
fn small_urdf_imports_with_rpy_axes_and_rotated_inertia() {
    let m = RobotModel::from_urdf_str(&two_link("revolute", LIM), "<test>").unwrap();
    let c = Chain::from_model(&m, "base", "b").unwrap();
    assert_eq!(c.dof(), 2);
    // The axis is normalised and expressed in the base frame through the rpy origin.
    let r = pfg::math::pose_from_xyz_rpy([0.0; 3], [0.3, -0.2, 0.1]).rotation;
    let w = pfg::kinematics::se3::angular(&c.screws()[0]);
    assert!((w - r * pfg::math::Vec3::z()).norm() < 1e-15);
    // Inertia given in a frame yawed by 90°: ixx and iyy swap in the link frame.
    let i = m.link("a").unwrap().inertial.as_ref().unwrap();
    assert!((i.inertia[(0, 0)] - 2.0).abs() < 1e-12 && (i.inertia[(1, 1)] - 1.0).abs() < 1e-12);
    assert_eq!(c.joints()[0].effort, 10.0);
}

#[test]
fn unparseable_xml_is_a_parse_error() {
    let e = RobotModel::from_urdf_str("<robot name='x'><link name='a'></robot>", "broken.urdf")
        .unwrap_err();
    assert!(
        matches!(&e, Error::UrdfParse { origin, .. } if origin == "broken.urdf"),
        "{e}"
    );
}

#[test]
fn missing_file_is_an_io_error_naming_the_path() {
    let e = RobotModel::from_urdf_file("/nonexistent/robot.urdf").unwrap_err();
    assert!(
        matches!(e, Error::Io { .. }) && e.to_string().contains("/nonexistent/robot.urdf"),
        "{e}"
    );
}

#[test]
fn missing_base_or_tip_link_is_named() {
    let m = RobotModel::from_urdf_str(&two_link("revolute", LIM), "<test>").unwrap();
    let e = Chain::from_model(&m, "nope", "b").unwrap_err();
    assert!(
        matches!(&e, Error::UnknownLink { link, .. } if link == "nope"),
        "{e}"
    );
    let e = Chain::from_model(&m, "base", "tool0").unwrap_err();
    assert!(
        matches!(&e, Error::UnknownLink { link, .. } if link == "tool0"),
        "{e}"
    );
    assert!(e.to_string().contains("base, a, b, side"), "{e}");
}

#[test]
fn no_path_between_links_is_reported() {
    let m = RobotModel::from_urdf_str(&two_link("revolute", LIM), "<test>").unwrap();
    let e = Chain::from_model(&m, "side", "b").unwrap_err();
    assert!(matches!(e, Error::NoPath { .. }), "{e}");
    let e = Chain::from_model(&m, "b", "base").unwrap_err();
    assert!(matches!(e, Error::NoPath { .. }), "{e}");
}

#[test]
fn unsupported_joint_type_on_the_path_is_reported() {
    let m = RobotModel::from_urdf_str(&two_link("floating", ""), "<test>").unwrap();
    let e = Chain::from_model(&m, "base", "b").unwrap_err();
    assert!(
        matches!(&e, Error::UnsupportedJoint { joint, kind } if joint == "j2" && kind == "floating"),
        "{e}"
    );
    // Off the path it does not matter.
    assert!(Chain::from_model(&m, "base", "a").is_ok());
}

#[test]
fn revolute_without_limits_is_reported() {
    let m = RobotModel::from_urdf_str(&two_link("revolute", ""), "<test>").unwrap();
    let e = Chain::from_model(&m, "base", "b").unwrap_err();
    assert!(
        matches!(&e, Error::MissingLimits { joint, .. } if joint == "j2"),
        "{e}"
    );
    // The same joint declared continuous is fine.
    let m = RobotModel::from_urdf_str(&two_link("continuous", ""), "<test>").unwrap();
    assert!(Chain::from_model(&m, "base", "b").is_ok());
}

#[test]
fn structural_errors_are_invalid_model() {
    let dangling = TWO_LINK
        .replace(r#"<child link="side"/>"#, r#"<child link="ghost"/>"#)
        .replace("JTYPE", "fixed")
        .replace("LIMIT", "");
    let e = RobotModel::from_urdf_str(&dangling, "<test>").unwrap_err();
    assert!(
        matches!(e, Error::InvalidModel { .. }) && e.to_string().contains("ghost"),
        "{e}"
    );
    let two_parents =
        two_link("fixed", "").replace(r#"<child link="side"/>"#, r#"<child link="b"/>"#);
    let e = RobotModel::from_urdf_str(&two_parents, "<test>").unwrap_err();
    assert!(e.to_string().contains("more than one joint"), "{e}");
}

/// The home pose of every link (q = 0) composes the joint origins from the root: the Aliengo +
/// Z1's arm base is the mount, its flange `link06` the mount times the arm chain's home FK,
/// and every link appears once, the root first at the identity.
#[test]
fn home_link_poses_compose_the_joint_origins_to_the_arm_home_pose() {
    let model = robots::aliengo_z1();
    let poses = model.home_link_poses();
    assert_eq!(poses.len(), model.links().len());
    assert_eq!(poses[0].0, "trunk");
    assert!(pose_diff(&poses[0].1, &pfg::math::Pose::identity()) < 1e-15);
    let mut names: Vec<&str> = poses.iter().map(|(n, _)| n.as_str()).collect();
    names.sort();
    names.dedup();
    assert_eq!(names.len(), poses.len(), "every link once");
    let at = |link: &str| poses.iter().find(|(n, _)| n == link).unwrap().1;
    assert!(pose_diff(&at("link00"), &robots::arm_mount()) < 1e-12);
    let home = robots::aliengo_z1_arm_chain().forward(&[0.0; 6]).unwrap();
    assert!(pose_diff(&at("link06"), &(robots::arm_mount() * home)) < 1e-12);
}
